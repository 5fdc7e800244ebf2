//! Bodies placed in the domain and their exact area fractions on the grid.

mod area;
pub mod lattice;
pub mod rng;

pub use area::circle_rect_area;

use crate::grid::{MacGrid, YBoundary};
use ndarray::Array2;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cylinder {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}

impl Cylinder {
    /// The gap between this cylinder's surface and `other`'s, across the nearest periodic image
    /// (x periodic over `lx`; y over `ly` too when `periodic_y`); negative where they overlap.
    pub fn gap(&self, other: &Cylinder, lx: f64, ly: f64, periodic_y: bool) -> f64 {
        let wrap = |d: f64, l: f64| d - l * (d / l).round();
        let ey = if periodic_y {
            wrap(self.y - other.y, ly)
        } else {
            self.y - other.y
        };
        wrap(self.x - other.x, lx).hypot(ey) - self.radius - other.radius
    }
}

/// The share of a domain of `area` that `cylinders` leave open (overlaps and walls ignored).
pub fn open_fraction(cylinders: &[Cylinder], area: f64) -> f64 {
    let covered: f64 = cylinders
        .iter()
        .map(|c| std::f64::consts::PI * c.radius * c.radius)
        .sum();
    1.0 - covered / area
}

/// The Kozeny-Carman permeability of `cylinders` in a domain of `area`: k = d^2 e^3 /
/// (180 (1 - e)^2), d their mean diameter, e the area they leave (`open_fraction`). An estimate
/// good to a factor of about 1.5 in the beds softbed builds (rigid 8 x 9 bed: 5.7e-5 against
/// 4.07e-5 measured at 34 cells per D), which is all the Darcy part of a Schur preconditioner
/// needs. None without cylinders.
pub fn kozeny_carman(cylinders: &[Cylinder], area: f64) -> Option<f64> {
    let n = cylinders.len() as f64;
    let d = 2.0 * cylinders.iter().map(|c| c.radius).sum::<f64>() / n;
    let e = open_fraction(cylinders, area);
    Some(d * d * e.powi(3) / (180.0 * (1.0 - e).powi(2))).filter(|k| k.is_finite() && *k > 0.0)
}

/// The wall a layer is bonded to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wall {
    /// y = 0.
    Bottom,
    /// y = domain.height.
    Top,
}

/// A soft layer of uniform thickness bonded to a wall over the whole length of the domain.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layer {
    pub wall: Wall,
    pub thickness: f64,
}

impl Layer {
    /// The layer's extent [y0, y1] in a channel of height `height`.
    pub fn span(&self, height: f64) -> (f64, f64) {
        match self.wall {
            Wall::Bottom => (0.0, self.thickness),
            Wall::Top => (height - self.thickness, height),
        }
    }

    /// Signed distance of height y from the layer's free surface (negative inside).
    pub fn level(&self, y: f64, height: f64) -> f64 {
        match self.wall {
            Wall::Bottom => y - self.thickness,
            Wall::Top => (height - self.thickness) - y,
        }
    }
}

/// Where on the staggered grid a fraction is wanted: the control volume of a cell, of an x-face
/// (centred on u) or of a y-face (centred on v). All have the cell's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stagger {
    Cell,
    XFace,
    YFace,
}

/// Solid area fraction of every control volume of kind `at`: the exact area of the union of the
/// cylinders (and their periodic images) inside it, over its area, clipped to 1 where bodies overlap.
pub fn solid_fraction(grid: &MacGrid, cylinders: &[Cylinder], at: Stagger) -> Array2<f64> {
    let mut s = grid.zeros();
    let (ox, oy) = match at {
        Stagger::Cell => (0.5, 0.5),
        Stagger::XFace => (0.0, 0.5),
        Stagger::YFace => (0.5, 0.0),
    };
    let (nx, ny) = (grid.nx as i64, grid.ny as i64);
    let cell_area = grid.dx * grid.dy;
    let y_images: &[f64] = match grid.y_boundary {
        YBoundary::Periodic => &[-1.0, 0.0, 1.0],
        YBoundary::Walls => &[0.0],
    };
    for c in cylinders {
        for &kx in &[-1.0, 0.0, 1.0] {
            for &ky in y_images {
                let (cx, cy) = (c.x + kx * grid.lx, c.y + ky * grid.ly);
                // Control volume (i, j) spans x in [(i + ox - 1/2) dx, (i + ox + 1/2) dx].
                let i0 = ((cx - c.radius) / grid.dx - ox - 0.5).floor() as i64;
                let i1 = ((cx + c.radius) / grid.dx - ox + 0.5).ceil() as i64;
                let j0 = ((cy - c.radius) / grid.dy - oy - 0.5).floor() as i64;
                let j1 = ((cy + c.radius) / grid.dy - oy + 0.5).ceil() as i64;
                for j in j0.max(0)..=j1.min(ny - 1) {
                    for i in i0.max(0)..=i1.min(nx - 1) {
                        let x0 = (i as f64 + ox - 0.5) * grid.dx;
                        let y0 = (j as f64 + oy - 0.5) * grid.dy;
                        let a =
                            circle_rect_area(cx, cy, c.radius, x0, x0 + grid.dx, y0, y0 + grid.dy);
                        if a > 0.0 {
                            s[[i as usize, j as usize]] += a / cell_area;
                        }
                    }
                }
            }
        }
    }
    s.mapv_inplace(|v| v.min(1.0));
    s
}

/// Solid area fraction of every cell: the cylinders' (as [`solid_fraction`]) and the layers'
/// (the share of the cell's height inside each layer), clipped to 1.
pub fn bodies_fraction(grid: &MacGrid, cylinders: &[Cylinder], layers: &[Layer]) -> Array2<f64> {
    let mut s = solid_fraction(grid, cylinders, Stagger::Cell);
    for layer in layers {
        let (y0, y1) = layer.span(grid.ly);
        for ((_, j), v) in s.indexed_iter_mut() {
            let (c0, c1) = (j as f64 * grid.dy, (j + 1) as f64 * grid.dy);
            let inside = (c1.min(y1) - c0.max(y0)).max(0.0) / grid.dy;
            *v = (*v + inside).min(1.0);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn fractions_sum_to_the_circle_area_across_the_periodic_seam() {
        let g = MacGrid::new(40, 30, 2.0, 1.5, YBoundary::Periodic);
        // Centred near a corner: the circle wraps in x and in y.
        let cyl = [Cylinder {
            x: 0.05,
            y: 1.48,
            radius: 0.3,
        }];
        for at in [Stagger::Cell, Stagger::XFace, Stagger::YFace] {
            let s = solid_fraction(&g, &cyl, at);
            let area: f64 = s.sum() * g.dx * g.dy;
            assert_relative_eq!(area, std::f64::consts::PI * 0.09, max_relative = 1e-12);
            assert!(s.iter().all(|&v| (0.0..=1.0).contains(&v)));
        }
    }

    #[test]
    fn a_layer_covers_its_thickness_on_either_wall() {
        let g = MacGrid::new(4, 10, 1.0, 1.0, YBoundary::Walls);
        for wall in [Wall::Bottom, Wall::Top] {
            let layer = Layer {
                wall,
                thickness: 0.25,
            };
            let s = bodies_fraction(&g, &[], &[layer]);
            assert_relative_eq!(s.sum() * g.dx * g.dy, 0.25, max_relative = 1e-12);
            // The cell cut by the surface (y from 0.2 to 0.3) is half solid.
            let cut = if wall == Wall::Bottom { 2 } else { 7 };
            assert_relative_eq!(s[[1, cut]], 0.5, max_relative = 1e-12);
            assert_relative_eq!(layer.level(0.5, 1.0), 0.25);
        }
    }
}
