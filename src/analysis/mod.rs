//! Scalars measured on a flow: Darcy flux, permeability, porosity, and checks of the solve; and the
//! in-run diagnostics (surfaces, sub-domains). The figures are in src/figures/.

pub mod subdomains;
pub mod surface;

use crate::grid::MacGrid;
use crate::physics::stokes::Flow;
use ndarray::Array2;

#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FlowMeasures {
    /// Superficial mean velocity q = Q / Ly (Q: the section flux, averaged over columns).
    pub darcy_flux: f64,
    /// (max Q_i - min Q_i) / |mean Q_i| over the x-face columns i: zero for an exactly
    /// divergence-free flow between walls.
    pub flux_spread: f64,
    /// max |div u| Lx / max |u|.
    pub max_divergence: f64,
    /// Mean fluid fraction.
    pub porosity: f64,
}

/// Section fluxes Q_i = sum_j u[i, j] dy of every x-face column.
pub fn section_fluxes(grid: &MacGrid, u: &Array2<f64>) -> Vec<f64> {
    (0..grid.nx)
        .map(|i| u.index_axis(ndarray::Axis(0), i).sum() * grid.dy)
        .collect()
}

pub fn measure(grid: &MacGrid, flow: &Flow, phi: &Array2<f64>) -> FlowMeasures {
    measure_with_porosity(grid, flow, phi.mean().unwrap_or(1.0))
}

/// The measures of `flow`, with a porosity found elsewhere.
pub fn measure_with_porosity(grid: &MacGrid, flow: &Flow, porosity: f64) -> FlowMeasures {
    let q = section_fluxes(grid, &flow.u);
    let umax = flow
        .u
        .iter()
        .chain(flow.v.iter())
        .fold(0.0f64, |m, x| m.max(x.abs()));
    let div = max_divergence(grid, flow, 0..grid.ny);
    measures_from(grid, &q, umax, div, porosity)
}

/// max |div u| over the cell rows `rows` of `flow` on `grid`.
pub fn max_divergence(grid: &MacGrid, flow: &Flow, rows: std::ops::Range<usize>) -> f64 {
    let mut div = 0.0f64;
    for j in rows {
        let vn = |i: usize| grid.north(j).map_or(0.0, |jn| flow.v[[i, jn]]);
        for i in 0..grid.nx {
            let d = (flow.u[[grid.east(i), j]] - flow.u[[i, j]]) / grid.dx
                + (vn(i) - flow.v[[i, j]]) / grid.dy;
            div = div.max(d.abs());
        }
    }
    div
}

/// The measures from their parts: the section fluxes `q` of every x-face column, the largest
/// |u| or |v| and |div u| of the whole grid `grid`, the porosity.
pub fn measures_from(
    grid: &MacGrid,
    q: &[f64],
    umax: f64,
    div: f64,
    porosity: f64,
) -> FlowMeasures {
    let mean = q.iter().sum::<f64>() / q.len() as f64;
    let (lo, hi) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    FlowMeasures {
        darcy_flux: mean / grid.ly,
        flux_spread: if mean != 0.0 {
            (hi - lo) / mean.abs()
        } else {
            0.0
        },
        max_divergence: if umax > 0.0 {
            div * grid.lx / umax
        } else {
            0.0
        },
        porosity,
    }
}

/// Darcy permeability k = mu q Lx / Delta P.
pub fn permeability(darcy_flux: f64, viscosity: f64, length: f64, pressure_drop: f64) -> f64 {
    viscosity * darcy_flux * length / pressure_drop
}

/// Connected solid bodies: 4-connected groups of cells with solid fraction at least 1/2, with the
/// grid's periodic wraps. Fewer bodies than cylinders means some have merged.
pub fn solid_bodies(grid: &MacGrid, phi: &Array2<f64>) -> usize {
    let solid = phi.mapv(|p| 1.0 - p >= 0.5);
    let mut seen = grid.zeros().mapv(|_| false);
    let mut bodies = 0;
    for j0 in 0..grid.ny {
        for i0 in 0..grid.nx {
            if !solid[[i0, j0]] || seen[[i0, j0]] {
                continue;
            }
            bodies += 1;
            let mut stack = vec![(i0, j0)];
            seen[[i0, j0]] = true;
            while let Some((i, j)) = stack.pop() {
                for (a, b) in grid.sides(i, j) {
                    if solid[[a, b]] && !seen[[a, b]] {
                        seen[[a, b]] = true;
                        stack.push((a, b));
                    }
                }
            }
        }
    }
    bodies
}
