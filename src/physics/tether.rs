//! The elastic tether: a restoring body force f = -kappa s (x - X) on the solid, X the rest
//! position of the material now at x (the 2-D section of a pillar clamped at its base, whose
//! bending resists the section's displacement).
//!
//! The reference map carries d = x - X, and D d / Dt = u, so over a step
//! d^{n+1} = d^n + dt u^{n+1} along the material and the force at the new time level is
//!
//!     f^{n+1} = -kappa s d^n - kappa s dt u^{n+1}:
//!
//! an explicit force and a drag of coefficient kappa s dt on the new velocity (backward Euler,
//! stable at any kappa dt). Both live at the faces, s and d averaged from the two cells beside.
//!
//! Outside the solid interior (a face's s below `transport::INTERIOR`) the mixture moves even in a
//! steady flow, the fluid slipping past the diffuse surface: there the drag's product with the old
//! velocity is added back (`band_u`, `band_v`), so that the drag acts on u^{n+1} - u^n alone and
//! the steady state does not depend on dt. (Taken whole, it left the tethered cylinder at beta = 5
//! with q 8.4e-4 higher after one step of 0.11 mu/G among steps of 0.29.)

use crate::grid::MacGrid;
use crate::physics::refmap::{ReferenceMap, Sheet};
use ndarray::Array2;

/// A step's tether terms at the x-faces (u) and y-faces (v).
pub struct Tether {
    pub drag_u: Array2<f64>,
    pub drag_v: Array2<f64>,
    pub force_u: Array2<f64>,
    pub force_v: Array2<f64>,
    /// The drag at the faces outside the solid interior, taken back on the old velocity.
    pub band_u: Array2<f64>,
    pub band_v: Array2<f64>,
}

impl Tether {
    /// No tether: terms that only contact fills (src/physics/contact.rs).
    pub fn zero(grid: &MacGrid) -> Self {
        Tether {
            drag_u: grid.zeros(),
            drag_v: grid.zeros(),
            force_u: grid.zeros(),
            force_v: grid.zeros(),
            band_u: grid.zeros(),
            band_v: grid.zeros(),
        }
    }

    /// The terms of stiffness `kappa` over a step of `dt`, from the map and the solid fraction at
    /// the step's start: the drag on the mixture's solid, the force the sum over the bodies of
    /// each one's -kappa s_k d_k.
    pub fn new(
        grid: &MacGrid,
        map: &ReferenceMap,
        solid: &Array2<f64>,
        kappa: f64,
        dt: f64,
    ) -> Self {
        let mut t = Tether::zero(grid);
        let band = |s: f64| s < crate::physics::transport::INTERIOR;
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                // x-face (i, j) between cells (i - 1, j) and (i, j).
                let s = 0.5 * (solid[[grid.west(i), j]] + solid[[i, j]]);
                if s > 0.0 {
                    t.drag_u[[i, j]] = kappa * s * dt;
                    if band(s) {
                        t.band_u[[i, j]] = kappa * s * dt;
                    }
                }
                // y-face (i, j) between cells (i, j - 1) and (i, j); none on the bottom wall.
                if let Some(js) = grid.south(j) {
                    let s = 0.5 * (solid[[i, js]] + solid[[i, j]]);
                    if s > 0.0 {
                        t.drag_v[[i, j]] = kappa * s * dt;
                        if band(s) {
                            t.band_v[[i, j]] = kappa * s * dt;
                        }
                    }
                }
            }
        }
        for (sheet, s) in map.weighted(solid) {
            t.add_force(grid, sheet, s, kappa);
        }
        t
    }

    /// -kappa s d of one sheet's bodies at the faces.
    fn add_force(&mut self, grid: &MacGrid, sheet: &Sheet, solid: &Array2<f64>, kappa: f64) {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let w = grid.west(i);
                let s = 0.5 * (solid[[w, j]] + solid[[i, j]]);
                if s > 0.0 {
                    let d = face_mean(sheet.dx[[w, j]], sheet.dx[[i, j]]);
                    self.force_u[[i, j]] -= kappa * s * d;
                }
                if let Some(js) = grid.south(j) {
                    let s = 0.5 * (solid[[i, js]] + solid[[i, j]]);
                    if s > 0.0 {
                        let d = face_mean(sheet.dy[[i, js]], sheet.dy[[i, j]]);
                        self.force_v[[i, j]] -= kappa * s * d;
                    }
                }
            }
        }
    }
}

/// The mean of two cells' displacements, or the one that is defined (the map is NaN far in the
/// fluid, where the solid fraction is 0 anyway).
fn face_mean(a: f64, b: f64) -> f64 {
    match (a.is_finite(), b.is_finite()) {
        (true, true) => 0.5 * (a + b),
        (true, false) => a,
        (false, true) => b,
        (false, false) => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Cylinder;
    use crate::grid::YBoundary;
    use crate::physics::refmap::{Bodies, MapSharing};

    #[test]
    fn a_uniformly_displaced_solid_is_pulled_back_in_proportion() {
        let grid = MacGrid::new(16, 16, 1.0, 1.0, YBoundary::Walls);
        let cylinders = [Cylinder {
            x: 0.5,
            y: 0.5,
            radius: 0.3,
        }];
        let bodies = Bodies::new(&grid, &cylinders, &[], 0.0, MapSharing::PerBody);
        let mut map = ReferenceMap::at_rest(&grid, &bodies);
        let sheet = &mut map.sheets[0];
        sheet
            .dx
            .mapv_inplace(|d| if d.is_finite() { 0.01 } else { d });
        sheet
            .dy
            .mapv_inplace(|d| if d.is_finite() { -0.02 } else { d });
        let solid = map.solid_fraction();
        let t = Tether::new(&grid, &map, &solid, 3.0, 0.5);
        // Inside the solid (s = 1 at both cells of the face) f = -kappa d, drag = kappa dt.
        assert!((t.force_u[[8, 8]] + 0.03).abs() < 1e-15);
        assert!((t.force_v[[8, 8]] - 0.06).abs() < 1e-15);
        assert!((t.drag_u[[8, 8]] - 1.5).abs() < 1e-15);
        // Far in the fluid there is none.
        assert_eq!(t.force_u[[0, 0]], 0.0);
        assert_eq!(t.drag_v[[0, 1]], 0.0);
    }
}
