//! Figure 3 of the paper: porosity and permeability of L x L sub-domains.
//!
//! The domain is tiled by boxes of L x L from the bottom-left corner (partial boxes at the top or
//! right are dropped). In each box: Phi_L is the mean fluid fraction; q_L the mean of u over the
//! box's x-faces (a superficial velocity); the driving gradient G_L = Delta P / Lx - dp/dx, with
//! dp/dx from the mean pressure of the fluid cells (phi > 1/2) of the box's first and last columns
//! (the pressure inside bodies is not defined); and K_L = mu q_L / G_L.

use crate::grid::MacGrid;
use crate::physics::stokes::Flow;
use ndarray::Array2;

#[derive(Debug, Clone, serde::Serialize)]
pub struct SubDomain {
    pub box_x: usize,
    pub box_y: usize,
    pub porosity: f64,
    pub darcy_flux: f64,
    pub gradient: f64,
    pub permeability: f64,
}

pub fn subdomains(
    grid: &MacGrid,
    flow: &Flow,
    phi: &Array2<f64>,
    box_cells: usize,
    viscosity: f64,
    body_force: f64,
) -> Vec<SubDomain> {
    let (bx, by) = (grid.nx / box_cells, grid.ny / box_cells);
    let mut out = Vec::with_capacity(bx * by);
    for jb in 0..by {
        for ib in 0..bx {
            let (i0, j0) = (ib * box_cells, jb * box_cells);
            let (i1, j1) = (i0 + box_cells, j0 + box_cells);
            let cells = (box_cells * box_cells) as f64;
            let mut porosity = 0.0;
            let mut flux = 0.0;
            for j in j0..j1 {
                for i in i0..i1 {
                    porosity += phi[[i, j]];
                    flux += flow.u[[i, j]];
                }
            }
            let column_pressure = |i: usize| {
                let (mut s, mut n) = (0.0, 0.0);
                for j in j0..j1 {
                    if phi[[i, j]] > 0.5 {
                        s += flow.p[[i, j]];
                        n += 1.0;
                    }
                }
                if n > 0.0 {
                    Some(s / n)
                } else {
                    None
                }
            };
            let gradient = match (column_pressure(i0), column_pressure(i1 - 1)) {
                (Some(a), Some(b)) if i1 - 1 > i0 => {
                    body_force - (b - a) / ((i1 - 1 - i0) as f64 * grid.dx)
                }
                _ => f64::NAN,
            };
            let q = flux / cells;
            out.push(SubDomain {
                box_x: ib,
                box_y: jb,
                porosity: porosity / cells,
                darcy_flux: q,
                gradient,
                permeability: viscosity * q / gradient,
            });
        }
    }
    out
}

/// Mean and standard deviation of the sub-domain porosities (the Gaussian fit of P(Phi_L)).
pub fn gaussian_fit(s: &[SubDomain]) -> (f64, f64) {
    let n = s.len() as f64;
    let mean = s.iter().map(|x| x.porosity).sum::<f64>() / n;
    let var = s.iter().map(|x| (x.porosity - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// The harmonic mean of the sub-domain permeabilities (their series combination along the flow).
pub fn harmonic_mean(s: &[SubDomain]) -> f64 {
    let finite: Vec<f64> = s
        .iter()
        .map(|x| x.permeability)
        .filter(|k| k.is_finite() && *k > 0.0)
        .collect();
    finite.len() as f64 / finite.iter().map(|k| 1.0 / k).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::YBoundary;

    #[test]
    fn uniform_darcy_flow_gives_its_permeability_in_every_box() {
        // u = 2 everywhere, p = -3 x (gradient -3), body force 1: G = 1 + 3 = 4, K = mu u / G.
        let g = MacGrid::new(20, 10, 2.0, 1.0, YBoundary::Periodic);
        let mut p = g.zeros();
        for ((i, _), v) in p.indexed_iter_mut() {
            *v = -3.0 * g.x_centre(i);
        }
        let flow = Flow {
            u: g.filled(2.0),
            v: g.zeros(),
            p,
        };
        let s = subdomains(&g, &flow, &g.filled(0.5 + 1e-9), 5, 1.5, 1.0);
        assert_eq!(s.len(), 8);
        for b in &s {
            assert!((b.permeability - 1.5 * 2.0 / 4.0).abs() < 1e-12, "{b:?}");
        }
        assert!((harmonic_mean(&s) - 0.75).abs() < 1e-12);
    }
}
