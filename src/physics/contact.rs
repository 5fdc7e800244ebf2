//! Contact between bodies: where the solid of one body comes within `RANGE` cells of another
//! body's surface, a repulsive body force pushes it away along the other's outward normal,
//!
//!     f = sum over bodies a, b != a of  K s_a w(phi_b) n_b,   w(phi) = min(1 - phi / delta, 2)
//!
//! for phi_b < delta = RANGE h, with phi_b the distance from b's surface (negative inside b),
//! n_b = grad phi_b its outward normal and K = k_c G / h (`solid.contact_stiffness` = k_c). The
//! force on a is the reaction of b's (exactly so for bodies that mirror each other on the grid),
//! and the fluid between two bodies pressed together keeps a film of about `RANGE` cells.
//!
//! Taken explicitly its stiffness K / delta would bound the step at about mu / (k_c G); a drag
//! of the same stiffness, c = K s_a dt / delta, on u^{n+1} - u^n (the old velocity's product
//! taken back, as the tether's outside the solid interior) removes that bound and leaves the
//! steady state alone.

use crate::grid::MacGrid;
use crate::physics::refmap::{ReferenceMap, Sheet};
use crate::physics::tether::Tether;
use ndarray::Array2;

/// The reach of the repulsion from a body's surface, in cells.
pub const RANGE: f64 = 2.0;

/// A step's contact terms at the x-faces (u) and y-faces (v).
pub struct Contact {
    pub force_u: Array2<f64>,
    pub force_v: Array2<f64>,
    pub drag_u: Array2<f64>,
    pub drag_v: Array2<f64>,
    /// Faces where a body's solid is within reach of another body.
    pub faces: usize,
}

impl Contact {
    /// The terms of stiffness `k_c` (force density k_c G / h at the other body's surface) over a
    /// step of `dt`, from the map at the step's start; None with a single sheet, or where no
    /// body comes within reach of another.
    pub fn new(grid: &MacGrid, map: &ReferenceMap, g_mod: f64, k_c: f64, dt: f64) -> Option<Self> {
        if map.sheets.len() < 2 || k_c <= 0.0 {
            return None;
        }
        let h = grid.dx.max(grid.dy);
        let delta = RANGE * h;
        let stiffness = k_c * g_mod / h;
        let mut c = Contact {
            force_u: grid.zeros(),
            force_v: grid.zeros(),
            drag_u: grid.zeros(),
            drag_v: grid.zeros(),
            faces: 0,
        };
        for (a, body) in map.sheets.iter().enumerate() {
            let others = map.sheets.iter().enumerate().filter(|(b, _)| *b != a);
            for (_, other) in others {
                c.faces += c.add_pair(grid, body, other, (stiffness, delta, dt));
            }
        }
        (c.faces > 0).then_some(c)
    }

    /// The repulsion of `other` on the solid of `body` at every face, `(K, delta, dt)`; the number
    /// of faces it acts on.
    fn add_pair(
        &mut self,
        grid: &MacGrid,
        body: &Sheet,
        other: &Sheet,
        (stiffness, delta, dt): (f64, f64, f64),
    ) -> usize {
        let mut faces = 0;
        // The face's share of the body's solid, the other's distance there and the normal's
        // component across the face, from the two cells beside it.
        let at_face = |s: (f64, f64), phi: (f64, f64), h: f64| -> Option<(f64, f64)> {
            let s = 0.5 * (s.0 + s.1);
            let mean = 0.5 * (phi.0 + phi.1);
            (s > 0.0 && mean.is_finite() && mean < delta).then(|| {
                let w = (1.0 - mean / delta).min(2.0);
                let n = ((phi.1 - phi.0) / h).clamp(-1.0, 1.0);
                (stiffness * s * w * n, stiffness * s * dt / delta)
            })
        };
        let (s, phi) = (&body.fraction, &other.distance);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let w = grid.west(i);
                let across_x = at_face((s[[w, j]], s[[i, j]]), (phi[[w, j]], phi[[i, j]]), grid.dx);
                if let Some((f, drag)) = across_x {
                    self.force_u[[i, j]] += f;
                    self.drag_u[[i, j]] += drag;
                    faces += 1;
                }
                let Some(js) = grid.south(j) else { continue };
                let across_y = at_face(
                    (s[[i, js]], s[[i, j]]),
                    (phi[[i, js]], phi[[i, j]]),
                    grid.dy,
                );
                if let Some((f, drag)) = across_y {
                    self.force_v[[i, j]] += f;
                    self.drag_v[[i, j]] += drag;
                    faces += 1;
                }
            }
        }
        faces
    }

    /// The force and the drag on u^{n+1} - u^n into a step's tether terms (src/stepper/step.rs
    /// `add_tether` puts them into the system).
    pub fn add_to(&self, t: &mut Tether) {
        t.force_u += &self.force_u;
        t.force_v += &self.force_v;
        t.drag_u += &self.drag_u;
        t.drag_v += &self.drag_v;
        t.band_u += &self.drag_u;
        t.band_v += &self.drag_v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Cylinder;
    use crate::grid::YBoundary;
    use crate::physics::refmap::{Bodies, MapSharing};

    fn pair(gap_cells: f64) -> (MacGrid, ReferenceMap) {
        let grid = MacGrid::new(96, 48, 2.0, 1.0, YBoundary::Walls);
        // Mirror images about the face at x = 1.
        let (r, half_gap) = (0.3, 0.5 * gap_cells * grid.dx);
        let cylinders = [
            Cylinder {
                x: 1.0 - r - half_gap,
                y: 0.5,
                radius: r,
            },
            Cylinder {
                x: 1.0 + r + half_gap,
                y: 0.5,
                radius: r,
            },
        ];
        let bodies = Bodies::new(&grid, &cylinders, &[], 0.0, MapSharing::PerBody);
        let map = ReferenceMap::at_rest(&grid, &bodies);
        (grid, map)
    }

    #[test]
    fn bodies_within_reach_push_each_other_apart_with_no_net_force() {
        let (grid, map) = pair(1.0);
        let c = Contact::new(&grid, &map, 2.0, 1.0, 0.1).expect("the two are within reach");
        // The left body is pushed left, the right one right, equally (the two mirror each
        // other about the face at x = 1, face column nx / 2, which lies between them).
        let mid = grid.nx / 2;
        let left: f64 = c.force_u.slice(ndarray::s![..mid, ..]).sum();
        let right: f64 = c.force_u.slice(ndarray::s![mid + 1.., ..]).sum();
        assert!(left < 0.0 && right > 0.0, "{left} {right}");
        approx::assert_relative_eq!(-left, right, max_relative = 1e-12);
        // Symmetric about the line of centres: no force across it.
        approx::assert_abs_diff_eq!(c.force_v.sum(), 0.0, epsilon = 1e-9 * right);
        // Far apart, none.
        let (grid, map) = pair(4.0);
        assert!(Contact::new(&grid, &map, 2.0, 1.0, 0.1).is_none());
    }

    #[test]
    fn the_repulsion_grows_as_the_bodies_close() {
        let push = |gap: f64| {
            let (grid, map) = pair(gap);
            Contact::new(&grid, &map, 1.0, 1.0, 0.1)
                .map_or(0.0, |c| c.force_u.iter().map(|f| f.abs()).sum::<f64>())
        };
        let (far, near, touching) = (push(1.5), push(0.75), push(0.0));
        assert!(far < near && near < touching, "{far} {near} {touching}");
    }
}
