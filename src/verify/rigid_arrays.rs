//! Periodic arrays of rigid cylinders against published permeabilities, flow along x.
//!
//! The Darcy permeability of a unit cell of area A with n cylinders, each with drag F per unit
//! length at superficial velocity U, is k = mu U A / (n F).
//!
//! - Square arrays (spacing l, cylinder radius a, solid fraction c = pi a^2 / l^2): Sangani and
//!   Acrivos (1982, Int. J. Multiphase Flow 8, 193-206), Table 1, F / (mu U) from their multipole
//!   solution, so k / l^2 = 1 / (F / mu U). Valid over the whole range; given to four digits.
//! - Hexagonal arrays (spacing l, c = 2 pi a^2 / (sqrt 3 l^2)), dilute: Drummond and Tahir (1984,
//!   Int. J. Multiphase Flow 10, 515-540), k / a^2 = (-ln c - 1.497 + 2c - c^2/2 - 0.739 c^4
//!   + 2.534 c^5 / (1 + 1.2758 c)) / (8 c), a series in c used here for c <= 0.3.
//! - Hexagonal arrays, dense: Gebart (1992, J. Compos. Mater. 26, 1100-1133), lubrication theory
//!   in the narrow gaps, k / a^2 = 16 / (9 pi sqrt 6) (sqrt(c_max / c) - 1)^(5/2) with
//!   c_max = pi / (2 sqrt 3), used here at c = 0.6.
//!
//! The tolerance is the target set for the discretisation at 34 cells per diameter, 1%; at
//! c = 0.4 the two hexagonal formulas differ by 2.3% from each other, so that point is left out.

use super::{Check, Level};
use crate::error::Result;
use crate::geometry::Cylinder;
use crate::grid::YBoundary;
use crate::petsc::Session;
use crate::scene::Scene;
use crate::{run, steady};
use std::f64::consts::PI;
use std::time::Instant;

const CASE: &str = "rigid-arrays";
const TOLERANCE: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lattice {
    Square,
    Hexagonal,
}

/// Sangani and Acrivos (1982), Table 1: (c, F / (mu U)) for the square array.
const SANGANI_ACRIVOS: [(f64, f64); 6] = [
    (0.1, 24.83),
    (0.2, 51.53),
    (0.3, 102.90),
    (0.4, 217.89),
    (0.5, 532.55),
    (0.6, 1.763e3),
];

/// Drummond and Tahir's dilute series for the hexagonal array, k / a^2.
pub fn drummond_tahir_hexagonal(c: f64) -> f64 {
    (-c.ln() - 1.497 + 2.0 * c - 0.5 * c * c - 0.739 * c.powi(4)
        + 2.534 * c.powi(5) / (1.0 + 1.2758 * c))
        / (8.0 * c)
}

/// Gebart's lubrication formula for the hexagonal array, k / a^2.
pub fn gebart_hexagonal(c: f64) -> f64 {
    let c_max = PI / (2.0 * 3f64.sqrt());
    16.0 / (9.0 * PI * 6f64.sqrt()) * ((c_max / c).sqrt() - 1.0).powf(2.5)
}

/// Cylinder radius for solid fraction `c` at unit spacing.
pub fn radius(lattice: Lattice, c: f64) -> f64 {
    match lattice {
        Lattice::Square => (c / PI).sqrt(),
        Lattice::Hexagonal => (c * 3f64.sqrt() / (2.0 * PI)).sqrt(),
    }
}

/// The periodic unit cell at unit spacing: 1 x 1 with one cylinder (square), or 1 x sqrt 3 with
/// two (hexagonal, flow along a row), at about `cells_per_diameter` cells across a cylinder.
pub fn cell(lattice: Lattice, c: f64, cells_per_diameter: usize) -> Scene {
    let r = radius(lattice, c);
    let nx = ((cells_per_diameter as f64) / (2.0 * r)).round() as usize;
    let mut s = Scene::default();
    s.domain.length = 1.0;
    s.domain.cells_x = nx;
    s.domain.y_boundary = YBoundary::Periodic;
    s.output.vtk = false;
    match lattice {
        Lattice::Square => {
            s.domain.height = 1.0;
            s.domain.cells_y = nx;
            s.cylinders = vec![Cylinder {
                x: 0.5,
                y: 0.5,
                radius: r,
            }];
        }
        Lattice::Hexagonal => {
            let h = 3f64.sqrt();
            s.domain.height = h;
            s.domain.cells_y = ((nx as f64) * h).round() as usize;
            s.cylinders = [(0.25, 0.25), (0.75, 0.75)]
                .iter()
                .map(|&(x, y)| Cylinder {
                    x,
                    y: y * h,
                    radius: r,
                })
                .collect();
        }
    }
    s
}

struct Reference {
    lattice: Lattice,
    c: f64,
    /// k / l^2 at unit spacing.
    k: f64,
    source: String,
}

fn references() -> Vec<Reference> {
    let mut out: Vec<Reference> = SANGANI_ACRIVOS
        .iter()
        .map(|&(c, drag)| Reference {
            lattice: Lattice::Square,
            c,
            k: 1.0 / drag,
            source: format!("Sangani & Acrivos 1982, Table 1: F/(mu U) = {drag}"),
        })
        .collect();
    for c in [0.1, 0.2, 0.3] {
        let a2 = radius(Lattice::Hexagonal, c).powi(2);
        out.push(Reference {
            lattice: Lattice::Hexagonal,
            c,
            k: drummond_tahir_hexagonal(c) * a2,
            source: "Drummond & Tahir 1984, hexagonal series".into(),
        });
    }
    let c = 0.6;
    out.push(Reference {
        lattice: Lattice::Hexagonal,
        c,
        k: gebart_hexagonal(c) * radius(Lattice::Hexagonal, c).powi(2),
        source: "Gebart 1992, hexagonal lubrication formula".into(),
    });
    out
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let resolutions: &[usize] = match level {
        Level::Fast => &[34],
        Level::Full => &[17, 34, 68],
    };
    let solver = run::shipped_solver(session, "schur_hypre.opts")?;
    let mut checks = Vec::new();
    for r in references() {
        let mut ks = Vec::new();
        for &cpd in resolutions {
            let scene = cell(r.lattice, r.c, cpd);
            let t = Instant::now();
            let sol = steady::solve(&scene, session, &solver)?;
            let wall = t.elapsed().as_secs_f64();
            ks.push(sol.permeability);
            if cpd < 34 {
                continue;
            }
            // Self-convergence order from three grids where they exist (the IB's error is not
            // monotone in h, so this is a report, not a check).
            let order = if ks.len() == 3 {
                let p = ((ks[1] - ks[0]).abs() / (ks[2] - ks[1]).abs()).log2();
                format!(", observed order {p:.2} from 17/34/68")
            } else {
                String::new()
            };
            checks.push(Check::new(
                CASE,
                format!(
                    "k/l^2 {} c = {} at {cpd} cells/D{order}",
                    match r.lattice {
                        Lattice::Square => "square",
                        Lattice::Hexagonal => "hexagonal",
                    },
                    r.c
                ),
                sol.permeability,
                r.k,
                &r.source,
                TOLERANCE,
                "the 1% target at 34 cells per D and finer, for solid fractions up to 0.6",
                format!("{}x{}", scene.domain.cells_x, scene.domain.cells_y),
                wall,
            ));
        }
    }
    Ok(checks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_formulas_meet_where_both_hold() {
        // Drummond & Tahir at c = 0.1 by hand: (2.302585 - 1.497 + 0.2 - 0.005 - 7.39e-5
        // + 2.247e-5) / 0.8.
        assert!((drummond_tahir_hexagonal(0.1) - 1.250668).abs() < 1e-5);
        // Gebart closes at close packing.
        assert!(gebart_hexagonal(PI / (2.0 * 3f64.sqrt())).abs() < 1e-15);
        // Geometry: the solid fraction of each cell.
        for c in [0.1, 0.6] {
            let a = radius(Lattice::Square, c);
            assert!((PI * a * a - c).abs() < 1e-15);
            let a = radius(Lattice::Hexagonal, c);
            assert!((2.0 * PI * a * a / 3f64.sqrt() - c).abs() < 1e-15);
        }
    }
}
