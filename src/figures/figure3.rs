//! Figure 3 of the paper for one run: sub-domain porosity and permeability, the porosity map, the
//! Gaussian fit of P(Phi_L), and the harmonic-mean estimate of k against the measured k.

use crate::analysis::subdomains::{self, SubDomain};
use crate::error::{Error, Result};
use crate::io::{self, plot};
use crate::theory::{channel, homogenisation};
use std::path::Path;

#[derive(Debug, Clone, serde::Serialize)]
pub struct Figure3 {
    pub box_diameters: f64,
    pub boxes: Vec<SubDomain>,
    pub mean_porosity: f64,
    pub sd_porosity: f64,
    /// Harmonic mean of the measured K_L.
    pub k_harmonic_of_boxes: f64,
    /// The theory's whole-domain estimate: the harmonic mean of C D^2 Phi^3 f(beta) over the
    /// Gaussian fit, C as published.
    pub k_theory_harmonic: f64,
    pub k_measured: f64,
}

/// One line of figure3.csv: a box.
#[derive(serde::Serialize)]
struct Figure3Row {
    box_x: usize,
    box_y: usize,
    porosity: f64,
    darcy_flux: f64,
    gradient: f64,
    permeability: f64,
    k_over_c_d2: f64,
    porosity_cubed: f64,
}

/// Fewer boxes than this and figure 3 says its fit and mean rest on too few.
const MIN_BOXES: usize = 4;

/// Analyses the run in `dir` (its checkpoint.json and summary.json) with boxes of `box_d` D.
pub fn analyze(dir: &Path, box_d: f64) -> Result<Figure3> {
    let (text, state, _) = crate::outputs::read_checkpoint(&dir.join("checkpoint.json"))?;
    let loaded = crate::scene::parse(&text, Some(&dir.join("checkpoint.json")), &[])?;
    let s = &loaded.scene;
    let grid = s.grid();
    let diameter = s.cylinders.first().map_or(1.0, |c| 2.0 * c.radius);
    // The lattice spacing D is in the scene's comment only; the cylinders carry D (1 - gap), so
    // the box is set in cylinder diameters of the scene as run.
    let box_cells = ((box_d * diameter / grid.dx).round() as usize).max(2);
    if box_cells > grid.nx.min(grid.ny) {
        return Err(Error::Usage(format!(
            "--box {box_d}: a box of {box_cells} cells does not fit in {} x {} cells",
            grid.nx, grid.ny
        )));
    }
    let body_force = s.drive.pressure_drop / s.domain.length;
    let boxes = subdomains::subdomains(
        &grid,
        &state.flow,
        &state.phi,
        box_cells,
        s.fluid.viscosity,
        body_force,
    );
    // A fit of P(Phi_L) and a mean over boxes want several boxes.
    if boxes.len() < MIN_BOXES {
        eprintln!(
            "warning: {} box(es) of {box_d} D fit in this run: the Gaussian fit of P(Phi_L) and the \
             boxes' harmonic mean rest on too few (at least {MIN_BOXES}: a smaller --box)",
            boxes.len()
        );
    }
    let (mean, sd) = subdomains::gaussian_fit(&boxes);
    let beta = s
        .solid
        .constitutive()
        .map_or(0.0, |m| s.drive.pressure_drop / m.shear_modulus());
    let c = homogenisation::C_AS_PUBLISHED;
    let summary = crate::outputs::read_summary(dir)?;
    let fig = Figure3 {
        box_diameters: box_d,
        k_harmonic_of_boxes: subdomains::harmonic_mean(&boxes),
        k_theory_harmonic: homogenisation::harmonic_mean(c, diameter, mean, sd, beta, 4000),
        k_measured: summary.permeability,
        mean_porosity: mean,
        sd_porosity: sd,
        boxes,
    };
    let rows = fig.boxes.iter().map(|b| Figure3Row {
        box_x: b.box_x,
        box_y: b.box_y,
        porosity: b.porosity,
        darcy_flux: b.darcy_flux,
        gradient: b.gradient,
        permeability: b.permeability,
        k_over_c_d2: b.permeability / (c * diameter * diameter),
        porosity_cubed: b.porosity.powi(3),
    });
    let csv = io::csv_bytes(rows, None, &dir.join("figure3.csv"))?;
    io::write_atomic(&dir.join("figure3.csv"), &csv)?;
    io::write_json(&dir.join("figure3.json"), &fig)?;
    let pts: Vec<(f64, f64)> = fig
        .boxes
        .iter()
        .map(|b| (b.porosity, b.permeability / (c * diameter * diameter)))
        .collect();
    let (lo, hi) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let theory: Vec<(f64, f64)> = (0..=40)
        .map(|k| lo + (hi - lo) * k as f64 / 40.0)
        .map(|x| (x, x.powi(3) * channel::f(beta)))
        .collect();
    plot::png(
        &dir.join("figure3.png"),
        &plot::Figure {
            title: "Sub-domain permeability against porosity",
            x_label: "Phi_L",
            y_label: "K_L / (C D^2)",
            log_x: false,
            // The theory's f(beta) may lie decades above the boxes of a soft bed.
            log_y: true,
        },
        &[
            plot::Series {
                name: "sub-domains",
                points: pts,
                style: plot::Style::Points,
            },
            plot::Series {
                name: "theory Phi^3 f(beta)",
                points: theory,
                style: plot::Style::Line,
            },
        ],
    )?;
    let (bx, by) = (grid.nx / box_cells, grid.ny / box_cells);
    let boxes = crate::grid::MacGrid::new(
        bx,
        by,
        bx as f64 * box_cells as f64 * grid.dx,
        by as f64 * box_cells as f64 * grid.dy,
        crate::grid::YBoundary::Walls,
    );
    let values = ndarray::Array2::from_shape_fn((bx, by), |(i, j)| fig.boxes[j * bx + i].porosity);
    crate::io::fieldplot::png(
        &dir.join("porosity_map.png"),
        &boxes,
        &crate::io::fieldplot::FieldPicture {
            title: &format!("Sub-domain porosity Phi_L, boxes of {box_d} D"),
            label: "Phi_L",
            values: &values,
            solid: None,
        },
    )?;
    Ok(fig)
}
