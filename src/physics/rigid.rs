//! Rigid bodies as a sharp immersed boundary on the MAC grid.
//!
//! A face whose centre lies inside a body is held at zero velocity and eliminated from the system.
//! A free face next to one sees, in its viscous stencil, the ghost value u (1 - 1/theta) that is
//! linear through zero at the body surface, theta being where the surface cuts the grid line (exact
//! for circles). Only the diagonal changes, so the matrix stays symmetric; the no-slip wall ghost
//! u_ghost = -u is the case theta = 1/2. Measured convergence (`softbed bench accuracy`, hexagonal
//! array at solid fraction 0.4): k differs from its 136-cells-per-D value by 6.1e-3, 4.7e-3 and
//! 2.0e-3 at 17, 34 and 68 cells per D, an irregular, roughly first-order approach.

use crate::geometry::Cylinder;
use crate::grid::{MacGrid, YBoundary};
use crate::physics::stokes::{BoundaryDistance, Component, StokesProblem};
use ndarray::Array2;

/// theta is kept above this so that a surface passing through a face centre does not make the
/// diagonal unbounded; the error it allows is a shift of 1e-3 cells.
const THETA_MIN: f64 = 1e-3;

/// Walls y = c +- h(x)/2 of a channel whose width varies as h(x) = h0 (1 + e sin(2 pi x / lambda)):
/// solid where |y - c| > h(x)/2 (the lubrication verification case).
#[derive(Debug, Clone, Copy)]
pub struct WavyChannel {
    pub centre: f64,
    pub h0: f64,
    pub amplitude: f64,
    pub wavelength: f64,
}

impl WavyChannel {
    pub fn width(&self, x: f64) -> f64 {
        self.h0 * (1.0 + self.amplitude * (2.0 * std::f64::consts::PI * x / self.wavelength).sin())
    }
    /// Positive in the solid, negative in the channel.
    fn level(&self, x: f64, y: f64) -> f64 {
        (y - self.centre).abs() - 0.5 * self.width(x)
    }
}

pub struct RigidBodies<'a> {
    grid: &'a MacGrid,
    /// The cylinders and their periodic images.
    images: Vec<Cylinder>,
    channel: Option<WavyChannel>,
    pub fixed_u: Array2<bool>,
    pub fixed_v: Array2<bool>,
}

impl<'a> RigidBodies<'a> {
    pub fn new(grid: &'a MacGrid, cylinders: &[Cylinder]) -> Self {
        Self::with_channel(grid, cylinders, None)
    }

    /// Cylinders and, optionally, the walls of a wavy channel.
    pub fn with_channel(
        grid: &'a MacGrid,
        cylinders: &[Cylinder],
        channel: Option<WavyChannel>,
    ) -> Self {
        let mut images = Vec::with_capacity(9 * cylinders.len());
        let ky: &[f64] = match grid.y_boundary {
            YBoundary::Periodic => &[-1.0, 0.0, 1.0],
            YBoundary::Walls => &[0.0],
        };
        for c in cylinders {
            for kx in [-1.0, 0.0, 1.0] {
                for &k in ky {
                    images.push(Cylinder {
                        x: c.x + kx * grid.lx,
                        y: c.y + k * grid.ly,
                        radius: c.radius,
                    });
                }
            }
        }
        let mut bodies = RigidBodies {
            grid,
            images,
            channel,
            fixed_u: grid.zeros().mapv(|_| false),
            fixed_v: grid.zeros().mapv(|_| false),
        };
        bodies.mark_fixed();
        bodies
    }

    /// The same bodies with every free face that a surface passes closer than `theta_fixed` cells
    /// to (along the grid line to a fixed neighbour) held fixed as well: the surface is then taken
    /// to pass through that face, at most `theta_fixed` cells from where it is, and the ghosts
    /// left couple no face more strongly than mu / (theta_fixed h^2).
    pub fn with_near_faces_fixed(mut self, theta_fixed: f64) -> Self {
        let g = self.grid;
        for c in [Component::U, Component::V] {
            let fixed = self.fixed(c);
            let mut near = Vec::new();
            for j in 0..g.ny {
                for i in 0..g.nx {
                    if fixed[[i, j]] {
                        continue;
                    }
                    if g.sides(i, j)
                        .any(|n| fixed[n] && self.theta(c, (i, j), n) < theta_fixed)
                    {
                        near.push((i, j));
                    }
                }
            }
            for f in near {
                self.fixed_mut(c)[f] = true;
            }
        }
        self
    }

    /// Marks the faces whose centres are inside a body (`inside`): for each cylinder image only
    /// the faces of its bounding box (a bed of 300 cylinders on a million faces would otherwise
    /// test every face against every image), for the channel every face.
    fn mark_fixed(&mut self) {
        let g = self.grid;
        if let Some(w) = self.channel {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    for c in [Component::U, Component::V] {
                        let (x, y) = self.face_centre(c, (i, j));
                        if w.level(x, y) > 0.0 {
                            self.fixed_mut(c)[[i, j]] = true;
                        }
                    }
                }
            }
        }
        // Face indices whose centres may lie within [lo, hi] along an axis of spacing h, with
        // faces at (k + offset) h, clipped to 0..n: one index of margin on either side.
        let span = |lo: f64, hi: f64, h: f64, offset: f64, n: usize| {
            let first = ((lo / h - offset).floor() - 1.0).max(0.0);
            let last = ((hi / h - offset).ceil() + 1.0).min(n as f64 - 1.0);
            if last < first {
                0..0
            } else {
                first as usize..last as usize + 1
            }
        };
        for k in 0..self.images.len() {
            let c = self.images[k];
            let (x0, x1, y0, y1) = (
                c.x - c.radius,
                c.x + c.radius,
                c.y - c.radius,
                c.y + c.radius,
            );
            for (comp, ox, oy) in [(Component::U, 0.0, 0.5), (Component::V, 0.5, 0.0)] {
                for j in span(y0, y1, g.dy, oy, g.ny) {
                    for i in span(x0, x1, g.dx, ox, g.nx) {
                        if strictly_inside(&c, self.face_centre(comp, (i, j))) {
                            self.fixed_mut(comp)[[i, j]] = true;
                        }
                    }
                }
            }
        }
    }

    fn fixed(&self, c: Component) -> &Array2<bool> {
        match c {
            Component::U => &self.fixed_u,
            Component::V => &self.fixed_v,
        }
    }

    fn fixed_mut(&mut self, c: Component) -> &mut Array2<bool> {
        match c {
            Component::U => &mut self.fixed_u,
            Component::V => &mut self.fixed_v,
        }
    }

    fn face_centre(&self, c: Component, (i, j): (usize, usize)) -> (f64, f64) {
        let g = self.grid;
        match c {
            Component::U => (i as f64 * g.dx, (j as f64 + 0.5) * g.dy),
            Component::V => ((i as f64 + 0.5) * g.dx, j as f64 * g.dy),
        }
    }

    /// Strictly inside a body (`strictly_inside`): what `mark_fixed` marks, face by face.
    #[cfg(test)]
    fn inside(&self, p: (f64, f64)) -> bool {
        self.channel.is_some_and(|w| w.level(p.0, p.1) > 0.0)
            || self.images.iter().any(|c| strictly_inside(c, p))
    }

    /// The neighbour's position unwrapped to lie next to `from` across a periodic seam.
    fn unwrap(&self, from: (f64, f64), to: (f64, f64)) -> (f64, f64) {
        let g = self.grid;
        let near = |a: f64, b: f64, l: f64| {
            if b - a > 0.5 * l {
                b - l
            } else if a - b > 0.5 * l {
                b + l
            } else {
                b
            }
        };
        (near(from.0, to.0, g.lx), near(from.1, to.1, g.ly))
    }
}

/// Strictly inside cylinder `c`. A point on the surface to within rounding (lattice beds put
/// surfaces through face centres exactly) counts as outside, whatever the rounding of the
/// cylinder's position, so a shifted copy of a bed gives the same discrete problem.
fn strictly_inside(c: &Cylinder, (x, y): (f64, f64)) -> bool {
    (x - c.x).powi(2) + (y - c.y).powi(2) < c.radius * c.radius * (1.0 - 1e-10)
}

impl RigidBodies<'_> {
    /// The Stokes-type problem with these bodies held fixed and no drag terms.
    pub fn stokes_problem<'a>(
        &'a self,
        viscosity: &'a Array2<f64>,
        mass: f64,
        body_force: [f64; 2],
        force_u: Option<&'a Array2<f64>>,
        force_v: Option<&'a Array2<f64>>,
        viscosity_scale: f64,
    ) -> StokesProblem<'a> {
        StokesProblem {
            grid: self.grid,
            viscosity,
            mass,
            penalty_u: None,
            penalty_v: None,
            fixed_u: Some(&self.fixed_u),
            fixed_v: Some(&self.fixed_v),
            boundary: Some(self),
            body_force,
            force_u,
            force_v,
            viscosity_scale,
            anisotropic: None,
            form: None,
        }
    }
}

impl BoundaryDistance for RigidBodies<'_> {
    fn theta(&self, component: Component, from: (usize, usize), to: (usize, usize)) -> f64 {
        let a = self.face_centre(component, from);
        let b = self.unwrap(a, self.face_centre(component, to));
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        // First entry of the segment a + t (b - a), t in [0, 1], into any body.
        let mut t_hit = 1.0f64;
        for c in &self.images {
            let (fx, fy) = (a.0 - c.x, a.1 - c.y);
            let qa = dx * dx + dy * dy;
            let qb = 2.0 * (fx * dx + fy * dy);
            let qc = fx * fx + fy * fy - c.radius * c.radius;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let t = (-qb - disc.sqrt()) / (2.0 * qa);
                // A free face on the surface (see `inside`) starts the segment at t = 0 up to
                // rounding: the crossing is there, not at the far end.
                if (-1e-9..=1.0).contains(&t) {
                    t_hit = t_hit.min(t.max(0.0));
                }
            }
        }
        if let Some(w) = self.channel {
            // The level function is negative at `a` (free) and positive at `b` (fixed): bisect.
            let level = |t: f64| w.level(a.0 + t * dx, a.1 + t * dy);
            if level(1.0) > 0.0 && level(0.0) <= 0.0 {
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if level(mid) > 0.0 {
                        hi = mid
                    } else {
                        lo = mid
                    }
                }
                t_hit = t_hit.min(0.5 * (lo + hi));
            }
        }
        t_hit.max(THETA_MIN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn theta_is_the_exact_crossing_across_the_seam() {
        // A cylinder at the left edge: its right part is in column 0, its image wraps to the end.
        let g = MacGrid::new(10, 10, 1.0, 1.0, YBoundary::Walls);
        let b = RigidBodies::new(
            &g,
            &[Cylinder {
                x: 0.0,
                y: 0.55,
                radius: 0.23,
            }],
        );
        // u-face (2, 5) is at (0.2, 0.55): inside. u-face (3, 5) at (0.3, 0.55): free, 0.07 from the
        // surface along x, i.e. theta = 0.7.
        assert!(b.fixed_u[[2, 5]] && !b.fixed_u[[3, 5]]);
        assert!((b.theta(Component::U, (3, 5), (2, 5)) - 0.7).abs() < 1e-12);
        // The image on the right: u-face (8, 5) at x = 0.8 is inside the image centred at x = 1.0,
        // whose surface is 0.07 from u-face (7, 5).
        assert!(b.fixed_u[[8, 5]] && !b.fixed_u[[7, 5]]);
        assert!((b.theta(Component::U, (7, 5), (8, 5)) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn faces_the_surface_nearly_touches_are_held_with_it() {
        // A cylinder whose surface passes 0.02 cells from u-face (5, 5) along x (and no face closer
        // than 0.1 otherwise along that line): with 0.1 the face is held, and the next face out
        // sees the surface through it (theta = 1, the fixed neighbour's own position).
        let g = MacGrid::new(10, 10, 1.0, 1.0, YBoundary::Walls);
        let near = [Cylinder {
            x: 0.75,
            y: 0.55,
            radius: 0.248,
        }];
        let sharp = RigidBodies::new(&g, &near);
        assert!(sharp.fixed_u[[6, 5]] && !sharp.fixed_u[[5, 5]]);
        assert!((sharp.theta(Component::U, (5, 5), (6, 5)) - 0.02).abs() < 1e-12);
        let held = RigidBodies::new(&g, &near).with_near_faces_fixed(0.1);
        assert!(held.fixed_u[[5, 5]]);
        assert_eq!(held.theta(Component::U, (4, 5), (5, 5)), 1.0);
        // Every face the sharp bodies hold stays held, and a free face is added exactly when the
        // surface crosses the line to one of its held neighbours closer than 0.1 cells.
        for c in [Component::U, Component::V] {
            let (a, b) = (sharp.fixed(c), held.fixed(c));
            for ((i, j), &was) in a.indexed_iter() {
                if was {
                    assert!(b[[i, j]]);
                    continue;
                }
                let closest = g
                    .sides(i, j)
                    .filter(|&n| a[n])
                    .map(|n| sharp.theta(c, (i, j), n))
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(b[[i, j]], closest < 0.1, "{c:?} face ({i}, {j}): {closest}");
            }
        }
    }

    #[test]
    fn the_fixed_faces_are_those_inside_a_body() {
        // Cylinders across both seams, on a surface through face centres, and one larger than a
        // cell; with walls and periodic in y: the marks of the bounding boxes equal `inside` at
        // every face.
        let cylinders = [
            Cylinder {
                x: 0.02,
                y: 0.97,
                radius: 0.11,
            },
            Cylinder {
                x: 0.5,
                y: 0.5,
                radius: 0.25,
            },
            Cylinder {
                x: 0.9,
                y: 0.05,
                radius: 0.013,
            },
        ];
        for yb in [YBoundary::Walls, YBoundary::Periodic] {
            let g = MacGrid::new(40, 32, 1.0, 0.8, yb);
            let b = RigidBodies::new(&g, &cylinders);
            let mut marked = 0;
            for j in 0..g.ny {
                for i in 0..g.nx {
                    for (c, fixed) in [(Component::U, &b.fixed_u), (Component::V, &b.fixed_v)] {
                        let inside = b.inside(b.face_centre(c, (i, j)));
                        assert_eq!(fixed[[i, j]], inside, "{yb:?} {c:?} ({i}, {j})");
                        marked += usize::from(inside);
                    }
                }
            }
            assert!(marked > 200, "{marked} faces inside");
        }
    }
}
