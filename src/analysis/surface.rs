//! How far the solid's surface is compressed along itself.
//!
//! A neo-Hookean surface compressed along itself is stable only down to a stretch of about 0.65:
//! below it the surface folds into creases (Hong, Zhao & Suo, Appl. Phys. Lett. 95, 111901, 2009:
//! a compressive strain of 0.35 in plane strain; wrinkles follow at Biot's 0.544). A crease has no
//! length of its own, so on the grid it forms at the scale of the cells. In plane strain I1 = I2,
//! so Mooney-Rivlin's energy is neo-Hookean's with G = 2 (c1 + c2) and the threshold is the same.
//!
//! The surface here is the solid interior's outermost ring: cells of solid fraction at least
//! `INTERIOR` with a side neighbour below it. Its tangent is normal to the gradient of the solid
//! fraction taken over five cells each way (the ring is a staircase, and the nearest neighbours
//! see its steps), and the tangential stretch is lambda_t = sqrt(t . B t).

use crate::grid::MacGrid;
use crate::physics::solid::BField;
use crate::physics::transport::INTERIOR;
use ndarray::Array2;

/// The tangential stretch below which a neo-Hookean surface creases (see the module's text).
pub const CREASE_STRETCH: f64 = 0.65;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SurfaceStretch {
    /// Cells of the solid interior's outermost ring.
    pub cells: usize,
    /// The smallest tangential stretch over them (None without a ring).
    pub min: Option<f64>,
    /// Ring cells compressed along the surface below `CREASE_STRETCH`.
    pub past_crease: usize,
}

/// Cell index `d` cells away in y, stopping at a wall.
fn row(grid: &MacGrid, j: usize, d: i64) -> usize {
    let mut k = j;
    for _ in 0..d.unsigned_abs() {
        let next = if d > 0 { grid.north(k) } else { grid.south(k) };
        match next {
            Some(n) => k = n,
            None => break,
        }
    }
    k
}

/// Cell index `d` cells away in x (periodic).
fn column(grid: &MacGrid, i: usize, d: i64) -> usize {
    (i as i64 + d).rem_euclid(grid.nx as i64) as usize
}

/// The tangential stretch of the solid's surface (`solid`: the solid fraction 1 - phi).
pub fn surface_stretch(grid: &MacGrid, b: &BField, solid: &Array2<f64>) -> SurfaceStretch {
    surface_stretch_in(grid, b, solid, 0..grid.ny)
}

/// `surface_stretch` over the cell rows `rows` alone (a slab's own rows; the stencil reaches two
/// rows beyond them).
pub fn surface_stretch_in(
    grid: &MacGrid,
    b: &BField,
    solid: &Array2<f64>,
    rows: std::ops::Range<usize>,
) -> SurfaceStretch {
    let mut out = SurfaceStretch {
        cells: 0,
        min: None,
        past_crease: 0,
    };
    for j in rows {
        for i in 0..grid.nx {
            if solid[[i, j]] < INTERIOR || grid.sides(i, j).all(|c| solid[c] >= INTERIOR) {
                continue;
            }
            let (mut nx, mut ny) = (0.0, 0.0);
            for d in -2..=2 {
                let (jd, id) = (row(grid, j, d), column(grid, i, d));
                nx += solid[[column(grid, i, 2), jd]] - solid[[column(grid, i, -2), jd]];
                ny += solid[[id, row(grid, j, 2)]] - solid[[id, row(grid, j, -2)]];
            }
            let (nx, ny) = (nx / grid.dx, ny / grid.dy);
            let norm = nx.hypot(ny);
            if norm == 0.0 {
                continue;
            }
            let (tx, ty) = (-ny / norm, nx / norm);
            let c = b.at(i, j);
            let stretch = (tx * tx * c.xx + 2.0 * tx * ty * c.xy + ty * ty * c.yy).sqrt();
            out.cells += 1;
            out.min = Some(out.min.map_or(stretch, |m: f64| m.min(stretch)));
            out.past_crease += usize::from(stretch < CREASE_STRETCH);
        }
    }
    out
}

impl SurfaceStretch {
    /// A clause for a run that did not settle, when its surface is past the creasing threshold:
    /// the crease, a fold at the scale of the cells, can keep the shape from settling.
    pub fn creasing_note(&self) -> Option<String> {
        let min = self.min?;
        (self.past_crease > 0).then(|| {
            format!(
                "the solid's surface is compressed along itself to a stretch of {min:.3} ({} of \
                 {} surface cells below {CREASE_STRETCH}, the stretch at which a neo-Hookean \
                 surface creases)",
                self.past_crease, self.cells
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::YBoundary;
    use crate::physics::solid::Sym2;

    /// B = diag(a, 1 / a) everywhere: stretched by sqrt(a) along x.
    fn uniform(grid: &MacGrid, a: f64) -> BField {
        let mut b = BField::identity_centred(grid);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                b.set(
                    i,
                    j,
                    Sym2 {
                        xx: a,
                        xy: 0.0,
                        yy: 1.0 / a,
                    },
                );
            }
        }
        b
    }

    #[test]
    fn a_flat_surface_reads_the_stretch_along_itself() {
        let g = MacGrid::new(16, 16, 1.0, 1.0, YBoundary::Walls);
        let b = uniform(&g, 0.36);
        // Solid below y = 0.5 (rows 0-7), a two-cell band above: the surface runs along x.
        let along_x = Array2::from_shape_fn((16, 16), |(_, j)| match j {
            0..=7 => 1.0,
            8 => 0.6,
            9 => 0.1,
            _ => 0.0,
        });
        let s = surface_stretch(&g, &b, &along_x);
        assert_eq!(s.cells, 16);
        assert!((s.min.unwrap() - 0.6).abs() < 1e-12, "{s:?}");
        assert_eq!(s.past_crease, 16);
        // The same solid turned by 90 degrees (solid at x < 0.5): the surface runs along y.
        let along_y = along_x.t().to_owned();
        let s = surface_stretch(&g, &b, &along_y);
        // Periodic in x: the solid has two surfaces, at x = 0.5 and at the seam.
        assert_eq!(s.cells, 32);
        assert!((s.min.unwrap() - 1.0 / 0.6).abs() < 1e-12, "{s:?}");
        assert_eq!(s.past_crease, 0);
        assert!(s.creasing_note().is_none());
    }

    #[test]
    fn a_disc_at_rest_is_not_stretched_anywhere() {
        let g = MacGrid::new(32, 32, 1.0, 1.0, YBoundary::Walls);
        let disc = Array2::from_shape_fn((32, 32), |(i, j)| {
            let r = ((i as f64 + 0.5) / 32.0 - 0.5).hypot((j as f64 + 0.5) / 32.0 - 0.5);
            (0.5 - (r - 0.3) * 32.0).clamp(0.0, 1.0)
        });
        let s = surface_stretch(&g, &BField::identity(&g), &disc);
        assert!(s.cells > 40, "{s:?}");
        assert!((s.min.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(s.past_crease, 0);
    }
}
