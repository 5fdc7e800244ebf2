//! The uniform MAC (staggered) grid.
//!
//! `cells_x` x `cells_y` cells of `dx` x `dy`, x periodic, y bounded by walls or periodic.
//! Cell (i, j) has its centre at ((i + 1/2) dx, (j + 1/2) dy) and holds p and phi; its left x-face
//! (x = i dx) holds u[i, j], its bottom y-face (y = j dy) holds v[i, j]. With walls, v[i, 0] is the
//! bottom wall (zero) and the top wall face j = cells_y is not stored. Fields are `ndarray` arrays
//! of shape (cells_x, cells_y) in column-major order, so that i runs fastest in memory, as in the
//! unknown numbering: a later split of the grid into slabs of rows j is a contiguous split.

use ndarray::{Array2, ShapeBuilder};

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum YBoundary {
    /// No-slip, no-penetration rigid walls at y = 0 and y = Ly.
    Walls,
    Periodic,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MacGrid {
    pub nx: usize,
    pub ny: usize,
    pub lx: f64,
    pub ly: f64,
    pub dx: f64,
    pub dy: f64,
    pub y_boundary: YBoundary,
}

impl MacGrid {
    pub fn new(nx: usize, ny: usize, lx: f64, ly: f64, y_boundary: YBoundary) -> Self {
        MacGrid {
            nx,
            ny,
            lx,
            ly,
            dx: lx / nx as f64,
            dy: ly / ny as f64,
            y_boundary,
        }
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }

    /// A zero field on the grid's (cells_x, cells_y) index space, i fastest in memory.
    pub fn zeros(&self) -> Array2<f64> {
        Array2::zeros((self.nx, self.ny).f())
    }

    pub fn filled(&self, value: f64) -> Array2<f64> {
        Array2::from_elem((self.nx, self.ny).f(), value)
    }

    /// Cell index i + 1 / i - 1 with the periodic wrap in x.
    #[inline]
    pub fn east(&self, i: usize) -> usize {
        if i + 1 == self.nx {
            0
        } else {
            i + 1
        }
    }
    #[inline]
    pub fn west(&self, i: usize) -> usize {
        if i == 0 {
            self.nx - 1
        } else {
            i - 1
        }
    }
    /// Cell j + 1 / j - 1 in y: wrapped when periodic, `None` past a wall.
    #[inline]
    pub fn north(&self, j: usize) -> Option<usize> {
        match (self.y_boundary, j + 1 == self.ny) {
            (_, false) => Some(j + 1),
            (YBoundary::Periodic, true) => Some(0),
            (YBoundary::Walls, true) => None,
        }
    }
    #[inline]
    pub fn south(&self, j: usize) -> Option<usize> {
        match (self.y_boundary, j == 0) {
            (_, false) => Some(j - 1),
            (YBoundary::Periodic, true) => Some(self.ny - 1),
            (YBoundary::Walls, true) => None,
        }
    }

    /// The index pairs that share a side with (i, j): east, west, north, south, without those past
    /// a wall.
    pub fn sides(&self, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> {
        [
            Some((self.east(i), j)),
            Some((self.west(i), j)),
            self.north(j).map(|n| (i, n)),
            self.south(j).map(|s| (i, s)),
        ]
        .into_iter()
        .flatten()
    }

    /// Whether the y-face v[i, j] is a wall (its value is fixed at zero).
    #[inline]
    pub fn v_on_wall(&self, j: usize) -> bool {
        self.y_boundary == YBoundary::Walls && j == 0
    }

    /// The cells around node (i, j), the corner at (i dx, j dy), j in 0..=ny: four, or the two
    /// that exist at a wall.
    pub fn node_cells(&self, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> {
        let iw = self.west(i);
        let (above, below) = self.rows_around_node(j);
        [above, below]
            .into_iter()
            .flatten()
            .flat_map(move |jj| [(i, jj), (iw, jj)])
    }

    /// The cell rows above and below node row j (0..=ny); None beyond a wall (across the seam
    /// when y is periodic).
    pub fn rows_around_node(&self, j: usize) -> (Option<usize>, Option<usize>) {
        let above = if j < self.ny {
            Some(j)
        } else {
            self.north(j - 1)
        };
        let below = if j > 0 { Some(j - 1) } else { self.south(0) };
        (above, below)
    }

    /// `node_mean` of a cell field at every node, rows 0 to ny.
    pub fn node_means(&self, a: &Array2<f64>) -> Array2<f64> {
        Array2::from_shape_fn((self.nx, self.ny + 1), |(i, j)| self.node_mean(a, i, j))
    }

    /// Mean of a cell field at node (i, j) over the cells around it (`node_cells`, which come in
    /// pairs along x; each pair is summed first).
    pub fn node_mean(&self, a: &Array2<f64>, i: usize, j: usize) -> f64 {
        if j > 0 && j < self.ny {
            // Four cells, no wall or seam in y: the sum below in the same order.
            let iw = self.west(i);
            let sum = 0.0 + (a[[i, j]] + a[[iw, j]]) + (a[[i, j - 1]] + a[[iw, j - 1]]);
            return sum / 4.0;
        }
        let (mut sum, mut n) = (0.0, 0.0);
        let mut cells = self.node_cells(i, j);
        while let (Some(c), Some(d)) = (cells.next(), cells.next()) {
            sum += a[c] + a[d];
            n += 2.0;
        }
        sum / n
    }

    /// The rows of nodes that hold their own values: 0..=ny between walls, 0..ny when y is
    /// periodic (row ny is row 0 again).
    pub fn node_rows(&self) -> usize {
        match self.y_boundary {
            YBoundary::Periodic => self.ny,
            YBoundary::Walls => self.ny + 1,
        }
    }

    /// Copies node row 0 of a node field to row ny when y is periodic (they are the same nodes).
    pub fn repeat_first_node_row(&self, a: &mut Array2<f64>) {
        if self.y_boundary == YBoundary::Periodic {
            for i in 0..self.nx {
                a[[i, self.ny]] = a[[i, 0]];
            }
        }
    }

    pub fn x_centre(&self, i: usize) -> f64 {
        (i as f64 + 0.5) * self.dx
    }
    pub fn y_centre(&self, j: usize) -> f64 {
        (j as f64 + 0.5) * self.dy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_wrap_in_x_and_stop_at_walls() {
        let g = MacGrid::new(4, 3, 1.0, 1.0, YBoundary::Walls);
        assert_eq!((g.east(3), g.west(0)), (0, 3));
        assert_eq!((g.north(2), g.south(0)), (None, None));
        let p = MacGrid::new(4, 3, 1.0, 1.0, YBoundary::Periodic);
        assert_eq!((p.north(2), p.south(0)), (Some(0), Some(2)));
        assert_eq!(g.sides(0, 0).collect::<Vec<_>>(), [(1, 0), (3, 0), (0, 1)]);
        assert_eq!(
            p.sides(3, 2).collect::<Vec<_>>(),
            [(0, 2), (2, 2), (3, 0), (3, 1)]
        );
        // i runs fastest in memory, as in the unknown numbering.
        let f = g.zeros();
        assert_eq!(f.strides(), &[1, 4]);
    }
}
