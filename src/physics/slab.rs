//! A rank's share of the field updates that need no solve (the transport of phi and B, the
//! interface's speed): its own slab of cell rows, the rows of its share of the Stokes system,
//! widened by `HALO` rows on either side and cut out as a grid of its own with walls at both ends.
//! The updates run there unchanged, with the whole grid's streamfunction (an integral from the
//! bottom wall). The cut's artificial walls change only the rows within a few stencils of them
//! (the band's streamfunction extension reaches 12 rows, phi's two sweeps 4 more, B's band
//! extension 5 more), which are dropped; every rank then gets every rank's own rows back
//! (MPI_Allgatherv), so the fields stay whole on every rank, as the solve and the outputs need.
//! Between the sub-steps of one step's transport only the windows' halo rows are exchanged
//! ([`Decomposition::exchange`], PETSc's scatter), the whole fields gathered after the last.
//! Its own rows come out as on the whole grid, to the bit (the stepper's test
//! `a_slab_updates_its_rows_as_the_whole_grid_does`). Where y is periodic the fields are updated
//! whole on every rank.

use crate::grid::{MacGrid, YBoundary};
use crate::petsc::{self, Result, RowScatter, Session};
use crate::physics::interface::Streamfunction;
use crate::physics::solid::BField;
use crate::physics::stokes::Flow;
use ndarray::{s, Array2, ShapeBuilder};
use std::ops::Range;

/// Rows added on either side of a rank's own rows.
pub const HALO: usize = 24;

/// Whole cell fields and whole node fields, in the order they were given.
pub type Gathered = (Vec<Array2<f64>>, Vec<Array2<f64>>);

/// This rank's window of the grid.
#[derive(Debug, Clone)]
pub struct Slab {
    /// This rank's cell rows of the whole grid.
    pub own: Range<usize>,
    /// The rows cut out: `own` widened by `HALO`, clipped at the walls.
    pub window: Range<usize>,
    /// Every rank's own rows, in rank order.
    owners: Vec<Range<usize>>,
    /// The window as a grid of its own, walls at both ends.
    pub grid: MacGrid,
    /// The whole grid's rows.
    ny: usize,
}

impl Slab {
    /// The slab of `rank` when each rank owns the cell rows `owners[rank]` of `grid`; None for one
    /// rank, or where y is periodic (the fields are then updated whole on every rank).
    pub fn new(grid: &MacGrid, owners: Vec<Range<usize>>, rank: usize) -> Option<Slab> {
        if owners.len() < 2 || grid.y_boundary == YBoundary::Periodic {
            return None;
        }
        let own = owners[rank].clone();
        let window = own.start.saturating_sub(HALO)..(own.end + HALO).min(grid.ny);
        let rows = window.len();
        Some(Slab {
            own,
            grid: MacGrid {
                ny: rows,
                ly: rows as f64 * grid.dy,
                y_boundary: YBoundary::Walls,
                ..grid.clone()
            },
            window,
            owners,
            ny: grid.ny,
        })
    }

    /// The whole grid's cell rows.
    pub fn whole_rows(&self) -> usize {
        self.ny
    }

    /// This rank's own rows in the window's numbering.
    pub fn own_in_window(&self) -> Range<usize> {
        self.own.start - self.window.start..self.own.end - self.window.start
    }

    /// The window's rows of a cell field.
    pub fn cells(&self, a: &Array2<f64>) -> Array2<f64> {
        let mut out = Array2::zeros((a.dim().0, self.window.len()).f());
        out.assign(&a.slice(s![.., self.window.clone()]));
        out
    }

    /// The window's rows of a node field (node row j is the bottom edge of cell row j).
    pub fn nodes(&self, a: &Array2<f64>) -> Array2<f64> {
        a.slice(s![.., self.window.start..=self.window.end])
            .to_owned()
    }

    /// A whole cell field holding a window's field on the window's rows and `fill` elsewhere
    /// (for a consumer that reads only this rank's rows and their neighbours).
    pub fn embed(&self, part: &Array2<f64>, fill: f64) -> Array2<f64> {
        let mut out = Array2::from_elem((part.dim().0, self.ny).f(), fill);
        out.slice_mut(s![.., self.window.clone()]).assign(part);
        out
    }

    pub fn flow(&self, f: &Flow) -> Flow {
        Flow {
            u: self.cells(&f.u),
            v: self.cells(&f.v),
            p: self.cells(&f.p),
        }
    }

    /// The window's rows of the whole grid's streamfunction.
    pub fn stream(&self, whole: &Streamfunction) -> Streamfunction {
        Streamfunction {
            psi: self.nodes(&whole.psi),
            ..*whole
        }
    }

    pub fn b(&self, b: &BField) -> BField {
        BField {
            xx: self.cells(&b.xx),
            xy: self.cells(&b.xy),
            yy: self.cells(&b.yy),
            node_xy: b.node_xy.as_ref().map(|n| self.nodes(n)),
        }
    }

    /// Node rows owned by the rank that owns cell rows `own`: those rows, and the top wall's
    /// node row for the topmost rank.
    pub fn own_nodes(&self, own: &Range<usize>) -> Range<usize> {
        own.start..if own.end == self.ny {
            own.end + 1
        } else {
            own.end
        }
    }

    /// The whole fields from every rank's own rows of its window's fields (collective): cell
    /// fields `cells` and node fields `nodes`, each of the window's shape, come back whole, in
    /// the same order.
    pub fn gather(&self, cells: &[&Array2<f64>], nodes: &[&Array2<f64>]) -> Result<Gathered> {
        let nx = self.grid.nx;
        let per_rank = |own: &Range<usize>| {
            nx * (cells.len() * own.len() + nodes.len() * self.own_nodes(own).len())
        };
        let mut send = Vec::with_capacity(per_rank(&self.own));
        let shift = self.window.start;
        for c in cells {
            for j in self.own.clone() {
                send.extend((0..nx).map(|i| c[[i, j - shift]]));
            }
        }
        for n in nodes {
            for j in self.own_nodes(&self.own) {
                send.extend((0..nx).map(|i| n[[i, j - shift]]));
            }
        }
        let counts: Vec<usize> = self.owners.iter().map(per_rank).collect();
        let all = petsc::all_gather(&send, &counts)?;
        let mut whole_cells = vec![Array2::zeros((nx, self.ny).f()); cells.len()];
        let mut whole_nodes = vec![Array2::zeros((nx, self.ny + 1)); nodes.len()];
        let mut k = 0;
        for own in &self.owners {
            for c in whole_cells.iter_mut() {
                for j in own.clone() {
                    for i in 0..nx {
                        c[[i, j]] = all[k];
                        k += 1;
                    }
                }
            }
            for n in whole_nodes.iter_mut() {
                for j in self.own_nodes(own) {
                    for i in 0..nx {
                        n[[i, j]] = all[k];
                        k += 1;
                    }
                }
            }
        }
        Ok((whole_cells, whole_nodes))
    }
}

/// The cell fields a step's transport carries: phi and B's three components.
const CARRIED_CELLS: usize = 4;

/// A rank's slab and the scatters that fill its window's halo rows from the ranks that own them
/// (PETSc's VecScatter, which sends each rank only the rows of its window that others own; a
/// vector of rows in rank order is how PETSc already lays out the Stokes system by cell rows).
pub struct Decomposition<'s> {
    pub slab: Slab,
    cells: RowScatter<'s>,
    nodes: RowScatter<'s>,
}

impl<'s> Decomposition<'s> {
    /// The scatters for `slab` (collective).
    pub fn new(session: &'s Session, slab: Slab) -> Result<Self> {
        let nx = slab.grid.nx;
        let cells = RowScatter::new(
            session,
            CARRIED_CELLS * nx,
            slab.own.clone(),
            slab.window.clone(),
        )?;
        let nodes = RowScatter::new(
            session,
            nx,
            slab.own_nodes(&slab.own),
            slab.window.start..slab.window.end + 1,
        )?;
        Ok(Decomposition { slab, cells, nodes })
    }

    /// Fills the halo rows of the window's phi and B (`cells`: phi, Bxx, Bxy, Byy; `node`: B's
    /// node shear) with their owners' rows (collective: every rank passes a node field or none).
    pub fn exchange(
        &self,
        mut cells: [&mut Array2<f64>; CARRIED_CELLS],
        node: Option<&mut Array2<f64>>,
    ) -> Result<()> {
        let sl = &self.slab;
        let nx = sl.grid.nx;
        let own = sl.own_in_window();
        let mut send = Vec::with_capacity(CARRIED_CELLS * nx * own.len());
        for j in own {
            for c in &cells {
                send.extend((0..nx).map(|i| c[[i, j]]));
            }
        }
        let got = self.cells.scatter(&send)?;
        let mut k = 0;
        for j in 0..sl.window.len() {
            for c in cells.iter_mut() {
                for i in 0..nx {
                    c[[i, j]] = got[k];
                    k += 1;
                }
            }
        }
        if let Some(n) = node {
            let shift = sl.window.start;
            let send: Vec<f64> = sl
                .own_nodes(&sl.own)
                .flat_map(|j| (0..nx).map(move |i| (i, j - shift)))
                .map(|ij| n[ij])
                .collect();
            let got = self.nodes.scatter(&send)?;
            for (k, v) in got.into_iter().enumerate() {
                n[[k % nx, k / nx]] = v;
            }
        }
        Ok(())
    }
}
