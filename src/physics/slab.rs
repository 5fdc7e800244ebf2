//! A rank's share of the fields and of the updates that need no solve (the transport of phi and
//! B, the interface's speed): its own slab of cell rows, the rows of its share of the Stokes
//! system, widened by `HALO` rows on either side and cut out as a grid of its own with walls at
//! both ends. On several ranks the stepper holds the flow, phi and B as these windows only. The
//! updates run there unchanged, with the whole grid's streamfunction (an integral from the bottom
//! wall, started where the ranks below end it). The cut's artificial walls change only the rows
//! within a few stencils of them (the band's streamfunction extension reaches 12 rows, phi's two
//! sweeps 4 more, B's band extension 5 more); after each transport sub-step the halo rows are
//! filled again from their owners ([`Decomposition::exchange`]), and after each solve the
//! window's unknowns come from their owners' rows of the solution
//! ([`Decomposition::window_unknowns`]). Its own rows come out as on the whole grid, to the bit
//! (the stepper's test `a_slab_updates_its_rows_as_the_whole_grid_does`). The fields are
//! gathered whole only to be written: to rank 0 for a snapshot or a checkpoint
//! ([`Slab::gather_to_root`]), to every rank ([`Slab::gather`]) at a failure and the end. Where y is
//! periodic the fields are updated whole on every rank.

use crate::grid::{MacGrid, YBoundary};
use crate::petsc::{self, Result};
use crate::physics::interface::Streamfunction;
use crate::physics::solid::{BField, Interior};
use crate::physics::stokes::Flow;
use ndarray::{s, Array2, ShapeBuilder};
use std::ops::Range;

/// Rows added on either side of a rank's own rows.
pub const HALO: usize = 24;

/// The window of the own rows `own` of a grid of `ny` cell rows: widened by `HALO`, clipped at
/// the walls.
fn window_of(own: &Range<usize>, ny: usize) -> Range<usize> {
    own.start.saturating_sub(HALO)..(own.end + HALO).min(ny)
}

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
    /// This rank.
    rank: usize,
    /// The window as a grid of its own, walls at both ends.
    pub grid: MacGrid,
    /// The whole grid's rows.
    ny: usize,
    /// The ranks, for the collective calls.
    pub comm: petsc::Comm,
}

impl Slab {
    /// The slab of `rank` when each rank owns the cell rows `owners[rank]` of `grid`; None for one
    /// rank, or where y is periodic (the fields are then updated whole on every rank).
    pub fn new(
        grid: &MacGrid,
        owners: Vec<Range<usize>>,
        rank: usize,
        comm: petsc::Comm,
    ) -> Option<Slab> {
        if owners.len() < 2 || grid.y_boundary == YBoundary::Periodic {
            return None;
        }
        let own = owners[rank].clone();
        let window = window_of(&own, grid.ny);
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
            rank,
            ny: grid.ny,
            comm,
        })
    }

    /// The rows `rows` (the whole grid's numbering) of a window's field, row by row.
    fn rows_of(&self, a: &Array2<f64>, rows: Range<usize>) -> Vec<f64> {
        let (nx, shift) = (self.grid.nx, self.window.start);
        rows.flat_map(|j| (0..nx).map(move |i| a[[i, j - shift]]))
            .collect()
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

    /// `embed` of a node field: the window's node rows, `fill` elsewhere.
    pub fn embed_nodes(&self, part: &Array2<f64>, fill: f64) -> Array2<f64> {
        let mut out = Array2::from_elem((part.dim().0, self.ny + 1), fill);
        out.slice_mut(s![.., self.window.start..=self.window.end])
            .assign(part);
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
            interior: b.interior.as_ref().map(|h| Interior {
                cells: self.cells(&h.cells),
                nodes: self.nodes(&h.nodes),
            }),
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
    /// the same order. One field at a time, each cell field received straight into its array
    /// (its column-major memory is the ranks' rows in order).
    pub fn gather(&self, cells: &[&Array2<f64>], nodes: &[&Array2<f64>]) -> Result<Gathered> {
        Ok(self
            .gather_fields(cells, nodes, false)?
            .expect("every rank receives"))
    }

    /// As [`Self::gather`], on rank 0 alone (None on the others).
    pub fn gather_to_root(
        &self,
        cells: &[&Array2<f64>],
        nodes: &[&Array2<f64>],
    ) -> Result<Option<Gathered>> {
        self.gather_fields(cells, nodes, true)
    }

    fn gather_fields(
        &self,
        cells: &[&Array2<f64>],
        nodes: &[&Array2<f64>],
        to_root: bool,
    ) -> Result<Option<Gathered>> {
        let nx = self.grid.nx;
        let receives = !to_root || self.rank == 0;
        let gather = |send: &[f64], counts: &[usize], recv: &mut [f64]| {
            if to_root {
                self.comm.gather_to_root_into(send, counts, recv)
            } else {
                self.comm.all_gather_into(send, counts, recv)
            }
        };
        let cell_counts: Vec<usize> = self.owners.iter().map(|o| nx * o.len()).collect();
        let mut whole_cells = Vec::with_capacity(cells.len());
        for c in cells {
            let send = self.rows_of(c, self.own.clone());
            if receives {
                let mut whole = Array2::zeros((nx, self.ny).f());
                let memory = whole
                    .as_slice_memory_order_mut()
                    .expect("a new array is contiguous");
                gather(&send, &cell_counts, memory)?;
                whole_cells.push(whole);
            } else {
                gather(&send, &cell_counts, &mut [])?;
            }
        }
        let node_counts: Vec<usize> = self
            .owners
            .iter()
            .map(|o| nx * self.own_nodes(o).len())
            .collect();
        let mut whole_nodes = Vec::with_capacity(nodes.len());
        for n in nodes {
            let send = self.rows_of(n, self.own_nodes(&self.own));
            let mut all = if receives {
                vec![0.0; node_counts.iter().sum()]
            } else {
                Vec::new()
            };
            gather(&send, &node_counts, &mut all)?;
            if receives {
                let mut whole = Array2::zeros((nx, self.ny + 1));
                for (k, v) in all.into_iter().enumerate() {
                    whole[[k % nx, k / nx]] = v;
                }
                whole_nodes.push(whole);
            }
        }
        Ok(receives.then_some((whole_cells, whole_nodes)))
    }
}

/// A rank's slab and every rank's window: what the exchanges of halo rows need (MPI_Alltoallv,
/// [`petsc::exchange_rows`]: each rank sends another only the rows of its window it owns, from
/// buffers of those rows alone; PETSc's VecScatter does the same but keeps index arrays of every
/// window entry, 34 MiB per rank on the soft 16 x 18 bed at 34 cells per D on two ranks).
pub struct Decomposition {
    pub slab: Slab,
    /// Every rank's window of cell rows.
    windows: Vec<Range<usize>>,
}

impl Decomposition {
    pub fn new(slab: Slab) -> Self {
        let windows = slab.owners.iter().map(|o| window_of(o, slab.ny)).collect();
        Decomposition { slab, windows }
    }

    /// Rows of `width` values, owned by cell rows, from the own rows `own` to the window.
    fn cell_rows(&self, width: usize, own: &[f64]) -> Result<Vec<f64>> {
        self.slab
            .comm
            .exchange_rows(width, &self.slab.owners, &self.windows, own)
    }

    /// The window's unknowns (u, v, p of every cell, row by row) from this rank's own rows of a
    /// solution (collective).
    pub fn window_unknowns(&self, own: &[f64]) -> Result<Vec<f64>> {
        self.cell_rows(3 * self.slab.grid.nx, own)
    }

    /// The whole grid's streamfunction ([`Streamfunction::of`]: zero on the bottom wall, up each
    /// column from u) on the window's node rows, from the window's flow (collective: each rank's
    /// flux across its own rows, to start the window's columns where the ranks below end them).
    pub fn stream(&self, flow: &Flow) -> Result<Streamfunction> {
        let sl = &self.slab;
        let (nx, dy) = (sl.grid.nx, sl.grid.dy);
        let own = sl.own_in_window();
        let column = |i: usize, rows: Range<usize>| rows.map(|j| flow.u[[i, j]] * dy).sum::<f64>();
        let mine: Vec<f64> = (0..nx).map(|i| column(i, own.clone())).collect();
        let all = sl.comm.all_gather(&mine, &vec![nx; sl.owners.len()])?;
        let mut psi = Array2::zeros((nx, sl.window.len() + 1));
        for i in 0..nx {
            let below: f64 = (0..sl.rank).map(|r| all[r * nx + i]).sum();
            psi[[i, 0]] = below - column(i, 0..own.start);
            for j in 0..sl.window.len() {
                psi[[i, j + 1]] = psi[[i, j]] + flow.u[[i, j]] * dy;
            }
        }
        Ok(Streamfunction {
            psi,
            // Walls in y (a slab has them): nothing crosses the bottom row of y-faces.
            x_gain: 0.0,
            y_gain: (0..sl.owners.len()).map(|r| all[r * nx]).sum(),
        })
    }

    /// Fills the halo rows of the window's phi and B (`cells`: phi, Bxx, Bxy, Byy and the held
    /// interior's cells; `nodes`: B's node shear and the interior's nodes) with their owners' rows
    /// (collective: every rank passes the same fields).
    pub fn exchange(
        &self,
        cells: &mut [&mut Array2<f64>],
        nodes: &mut [&mut Array2<f64>],
    ) -> Result<()> {
        let sl = &self.slab;
        let nx = sl.grid.nx;
        let own = sl.own_in_window();
        let carried = cells.len();
        let mut send = Vec::with_capacity(carried * nx * own.len());
        for j in own {
            for c in cells.iter() {
                send.extend((0..nx).map(|i| c[[i, j]]));
            }
        }
        let got = self.cell_rows(carried * nx, &send)?;
        let mut k = 0;
        for j in 0..sl.window.len() {
            for c in cells.iter_mut() {
                for i in 0..nx {
                    c[[i, j]] = got[k];
                    k += 1;
                }
            }
        }
        for n in nodes.iter_mut() {
            let send = sl.rows_of(n, sl.own_nodes(&sl.own));
            let owners: Vec<Range<usize>> = sl.owners.iter().map(|o| sl.own_nodes(o)).collect();
            let windows: Vec<Range<usize>> =
                self.windows.iter().map(|w| w.start..w.end + 1).collect();
            let got = sl.comm.exchange_rows(nx, &owners, &windows, &send)?;
            for (k, v) in got.into_iter().enumerate() {
                n[[k % nx, k / nx]] = v;
            }
        }
        Ok(())
    }
}
