//! Assembly of the implicit velocity-pressure system on the MAC grid.
//!
//! Momentum and continuity, with mu(x) the effective viscosity at cell centres:
//!
//!   m u + c(x) u - div(2 mu D(u)) + grad p = f,        -div u = 0,
//!
//! where m = rho/dt is an optional mass term, c(x) >= 0 a penalisation (drag) coefficient that drives
//! u to zero inside rigid bodies, and f the driving body force plus any explicit force field.
//! The viscous term is the full `div(2 mu D(u))` (not mu Lap u), discretised as the gradient of the
//! discrete dissipation sum_cells 2mu (du/dx^2 + dv/dy^2) + sum_nodes mu (du/dy + dv/dx)^2, so the
//! matrix is symmetric for any mu; node viscosities are the mean of the surrounding cells.
//! Walls are no-slip through ghost values (u_ghost = -u) and v = 0 on the wall face.
//! Faces wholly inside a rigid body are fixed at zero like wall faces: their rows are K_b u = 0 and
//! their columns are dropped, which keeps the matrix symmetric. A cell whose four faces are all fixed
//! has no velocity coupling; its pressure is meaningless and is pinned (row -K_b p = 0), which keeps
//! the Schur complement a viscous mass-like operator instead of a Laplacian over the body interior.
//!
//! Scaling as in PETSc's DMStag ex4: the pressure unknown is p / K_c and continuity rows are
//! multiplied by K_c = mu_ref * 2 / (dx + dy), wall rows carry K_b = K_c * 2 / (dx + dy); the
//! scaling is symmetric, so the matrix stays symmetric.
//!
//! Unknowns are numbered per cell, (u, v, p) of cell (i, j) at 3 (j nx + i) + {0, 1, 2}.

use crate::error::{Error, Result};
use crate::geometry::{self, Cylinder};
use crate::grid::MacGrid;
use crate::petsc::{Partition, SaddlePointSystem, Session, SparseRows};
use ndarray::{Array2, ShapeBuilder};
use std::ops::Range;

/// Coefficients of one Stokes-type solve.
pub struct StokesProblem<'a> {
    pub grid: &'a MacGrid,
    /// Effective viscosity at cell centres.
    pub viscosity: &'a Array2<f64>,
    /// rho / dt, or 0 for a steady (or inertia-free) solve.
    pub mass: f64,
    /// Penalisation coefficient at x-faces and y-faces (added to the velocity diagonal).
    pub penalty_u: Option<&'a Array2<f64>>,
    pub penalty_v: Option<&'a Array2<f64>>,
    /// Faces held at zero velocity (inside a rigid body).
    pub fixed_u: Option<&'a Array2<bool>>,
    pub fixed_v: Option<&'a Array2<bool>>,
    /// Where the body surface cuts the grid line between a free face and a fixed neighbour of the
    /// same component: the fraction theta in (0, 1] of the spacing from the free face. The
    /// neighbour's value in the viscous stencil becomes the ghost u (1 - 1/theta), linear through
    /// zero at the surface (the walls' ghost value -u is theta = 1/2). `None`: theta = 1/2.
    pub boundary: Option<&'a dyn BoundaryDistance>,
    /// Uniform body force (the drive Delta P / Lx in x).
    pub body_force: [f64; 2],
    /// Explicit force density at x-faces and y-faces (elastic stress, old-time mass term, ...).
    pub force_u: Option<&'a Array2<f64>>,
    pub force_v: Option<&'a Array2<f64>>,
    /// An anisotropic viscosity added to each velocity component's own stencil (the elastic
    /// stress's increment over a step, src/physics/solid.rs `StressIncrement`).
    pub anisotropic: Option<Anisotropic<'a>>,
    /// Reference viscosity of the row scaling.
    pub viscosity_scale: f64,
    /// The viscous operator's form; None: from `viscosity` ([`viscous_form`]). A rank that holds
    /// the viscosity only near its own rows takes the form all ranks agreed on, so that every
    /// rank assembles the same operator.
    pub form: Option<ViscousForm>,
}

/// The operator -div(A grad u_k) on each velocity component k, A = diag(a_x, a_y): a symmetric,
/// positive stencil of the component alone, added to the viscous one. The x-differences of u take
/// a_x at the cell centres (`cell_x`), its y-differences a_y at the nodes (`node_y`); those of v
/// a_y at the centres (`cell_y`) and a_x at the nodes (`node_x`). Node fields are (nx, ny + 1).
#[derive(Clone, Copy)]
pub struct Anisotropic<'a> {
    pub cell_x: &'a Array2<f64>,
    pub cell_y: &'a Array2<f64>,
    pub node_x: &'a Array2<f64>,
    pub node_y: &'a Array2<f64>,
}

impl StokesProblem<'_> {
    /// The form of the viscous operator this problem assembles.
    pub fn form(&self) -> ViscousForm {
        self.form.unwrap_or_else(|| viscous_form(self.viscosity))
    }
}

/// Velocity component of a face.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Component {
    U,
    V,
}

/// Distance from a free face to a body surface along a grid line, as a fraction of the spacing.
pub trait BoundaryDistance {
    /// `from` is the free face (i, j), `to` the fixed neighbour of the same component (wrapped
    /// indices); returns theta in (0, 1].
    fn theta(&self, component: Component, from: (usize, usize), to: (usize, usize)) -> f64;
}

/// Unknown numbering of the monolithic system.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    nx: usize,
}

impl Layout {
    pub fn new(grid: &MacGrid) -> Self {
        Layout { nx: grid.nx }
    }
    #[inline]
    pub fn u(&self, i: usize, j: usize) -> usize {
        3 * (j * self.nx + i)
    }
    #[inline]
    pub fn v(&self, i: usize, j: usize) -> usize {
        3 * (j * self.nx + i) + 1
    }
    #[inline]
    pub fn p(&self, i: usize, j: usize) -> usize {
        3 * (j * self.nx + i) + 2
    }
}

/// The assembled system and the scale that turns its pressure unknowns back into pressure.
pub struct AssembledStokes {
    pub system: SaddlePointSystem,
    pub pressure_scale: f64,
    /// Cells (in unknown order) whose pressure is pinned: enclosed by fixed faces.
    pub pinned_pressure: Vec<bool>,
}

/// Velocity and pressure on the grid.
#[derive(Debug, Clone)]
pub struct Flow {
    pub u: Array2<f64>,
    pub v: Array2<f64>,
    pub p: Array2<f64>,
}

impl Flow {
    /// The discretely divergence-free flow of the streamfunction `psi(x, y)` taken at the nodes
    /// (u = d psi/dy, v = -d psi/dx, differences across each face; v zero on the walls), for tests.
    #[cfg(test)]
    pub fn from_streamfunction(g: &MacGrid, psi: impl Fn(f64, f64) -> f64) -> Flow {
        let mut flow = Flow {
            u: g.zeros(),
            v: g.zeros(),
            p: g.zeros(),
        };
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (x, y) = (i as f64 * g.dx, j as f64 * g.dy);
                flow.u[[i, j]] = (psi(x, y + g.dy) - psi(x, y)) / g.dy;
                if !g.v_on_wall(j) {
                    flow.v[[i, j]] = -(psi(x + g.dx, y) - psi(x, y)) / g.dx;
                }
            }
        }
        flow
    }

    /// The largest component of the centre velocity over `cells` (0 over none).
    pub fn fastest_centre(
        &self,
        grid: &MacGrid,
        cells: impl IntoIterator<Item = (usize, usize)>,
    ) -> f64 {
        cells.into_iter().fold(0.0f64, |most, (i, j)| {
            let (uc, vc) = self.centre_velocity(grid, i, j);
            most.max(uc.abs()).max(vc.abs())
        })
    }

    /// Velocity at the centre of cell (i, j): the mean of its two faces in each direction (the
    /// top wall face, not stored, is zero).
    pub fn centre_velocity(&self, grid: &MacGrid, i: usize, j: usize) -> (f64, f64) {
        let vn = grid.north(j).map_or(0.0, |jn| self.v[[i, jn]]);
        (
            0.5 * (self.u[[i, j]] + self.u[[grid.east(i), j]]),
            0.5 * (self.v[[i, j]] + vn),
        )
    }
}

/// Which unknowns are fixed: wall faces, faces inside rigid bodies, and pressures of cells whose
/// faces are all fixed.
fn fixed_unknowns(pb: &StokesProblem, lay: &Layout) -> Vec<bool> {
    let g = pb.grid;
    let flag = |a: Option<&Array2<bool>>, i: usize, j: usize| a.is_some_and(|a| a[[i, j]]);
    let mut fixed = vec![false; 3 * g.cells()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            fixed[lay.u(i, j)] = flag(pb.fixed_u, i, j);
            fixed[lay.v(i, j)] = g.v_on_wall(j) || flag(pb.fixed_v, i, j);
        }
    }
    for j in 0..g.ny {
        for i in 0..g.nx {
            let top = g.north(j).is_none_or(|jn| fixed[lay.v(i, jn)]);
            fixed[lay.p(i, j)] =
                fixed[lay.u(i, j)] && fixed[lay.u(g.east(i), j)] && fixed[lay.v(i, j)] && top;
        }
    }
    fixed
}

/// The viscous operator of the velocity rows.
///
/// For uniform viscosity the operator itself is the Laplacian form: div(2 mu D(u)) = mu Lap u on
/// divergence-free fields, and next to a rigid body every neighbour in the Laplacian stencil is of
/// the row's own component, so the ghost value through the exact surface crossing closes every
/// term. The full form also couples the other component's faces inside the body, which the
/// sharp boundary can only hold at zero: against Sangani and Acrivos' square-array drags it is
/// 0.2-1.1% low at 34 cells per D where the Laplacian form is within 0.1-0.4%
/// (`softbed verify rigid-arrays`). Variable viscosity (soft solids) needs the full form.
pub fn viscous_form(viscosity: &Array2<f64>) -> ViscousForm {
    let first = viscosity.first().copied().unwrap_or(0.0);
    if viscosity.iter().all(|&m| m == first) {
        ViscousForm::Laplacian
    } else {
        ViscousForm::Full
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViscousForm {
    /// div(2 mu D(u)): the operator of the equations.
    Full,
    /// div(mu grad u) per component: equal to the full form on divergence-free fields for constant
    /// mu, with no u-v coupling, so that algebraic multigrid sees two scalar problems: the operator
    /// for uniform viscosity, and the velocity-block preconditioner's matrix otherwise.
    Laplacian,
}

struct Assembler<'a> {
    pb: &'a StokesProblem<'a>,
    lay: Layout,
    fixed: Vec<bool>,
    kc: f64,
    kb: f64,
}

impl<'a> Assembler<'a> {
    /// Scaling as in the module notes: K_c = mu_ref * 2 / (dx + dy), wall rows K_b = K_c * 2 / (dx + dy).
    fn new(pb: &'a StokesProblem<'a>) -> Self {
        let g = pb.grid;
        let lay = Layout::new(g);
        let kc = pb.viscosity_scale * 2.0 / (g.dx + g.dy);
        Assembler {
            pb,
            lay,
            fixed: fixed_unknowns(pb, &lay),
            kc,
            kb: kc * 2.0 / (g.dx + g.dy),
        }
    }

    fn drag(&self, a: Option<&Array2<f64>>, i: usize, j: usize) -> f64 {
        a.map_or(0.0, |a| a[[i, j]])
    }

    /// x-momentum at the x-face (i, j), before fixed columns are dropped.
    fn momentum_u(&self, i: usize, j: usize, form: ViscousForm, e: &mut Vec<(usize, f64)>) {
        let (g, lay, mu) = (self.pb.grid, self.lay, self.pb.viscosity);
        let (dx, dy) = (g.dx, g.dy);
        let (ie, iw) = (g.east(i), g.west(i));
        let full = form == ViscousForm::Full;
        let cxx = if full { 2.0 } else { 1.0 } / (dx * dx);
        let cxy = 1.0 / (dx * dy);
        let (mut m_e, mut m_w) = (cxx * mu[[i, j]], cxx * mu[[iw, j]]);
        let (mut mt, mut mb) = (g.node_mean(mu, i, j + 1), g.node_mean(mu, i, j));
        // The anisotropic part adds to the same differences (without the full form's cross terms).
        let (mut at, mut ab) = (0.0, 0.0);
        if let Some(a) = self.pb.anisotropic {
            m_e += a.cell_x[[i, j]] / (dx * dx);
            m_w += a.cell_x[[iw, j]] / (dx * dx);
            (at, ab) = (a.node_y[[i, j + 1]], a.node_y[[i, j]]);
        }
        e.push((lay.u(ie, j), -m_e));
        e.push((lay.u(iw, j), -m_w));
        e.push((
            lay.u(i, j),
            m_e + m_w + self.pb.mass + self.drag(self.pb.penalty_u, i, j),
        ));
        match g.north(j) {
            Some(jn) => {
                if full {
                    e.push((lay.v(i, jn), -mt * cxy));
                    e.push((lay.v(iw, jn), mt * cxy));
                }
                mt += at;
                e.push((lay.u(i, jn), -mt / (dy * dy)));
                e.push((lay.u(i, j), mt / (dy * dy)));
            }
            None => e.push((lay.u(i, j), 2.0 * (mt + at) / (dy * dy))),
        }
        match g.south(j) {
            Some(js) => {
                if full {
                    e.push((lay.v(i, j), mb * cxy));
                    e.push((lay.v(iw, j), -mb * cxy));
                }
                mb += ab;
                e.push((lay.u(i, j), mb / (dy * dy)));
                e.push((lay.u(i, js), -mb / (dy * dy)));
            }
            None => e.push((lay.u(i, j), 2.0 * (mb + ab) / (dy * dy))),
        }
        e.push((lay.p(i, j), self.kc / dx));
        e.push((lay.p(iw, j), -self.kc / dx));
    }

    /// y-momentum at the interior y-face (i, j), before fixed columns are dropped.
    fn momentum_v(&self, i: usize, j: usize, form: ViscousForm, e: &mut Vec<(usize, f64)>) {
        let (g, lay, mu) = (self.pb.grid, self.lay, self.pb.viscosity);
        let (dx, dy) = (g.dx, g.dy);
        let (ie, iw) = (g.east(i), g.west(i));
        let js = g.south(j).expect("an interior y-face has a cell below");
        let full = form == ViscousForm::Full;
        let cyy = if full { 2.0 } else { 1.0 } / (dy * dy);
        let cxy = 1.0 / (dx * dy);
        let (mut m_n, mut m_s) = (cyy * mu[[i, j]], cyy * mu[[i, js]]);
        let (me, mw) = (g.node_mean(mu, ie, j), g.node_mean(mu, i, j));
        let (mut ae, mut aw) = (me, mw);
        if let Some(a) = self.pb.anisotropic {
            m_n += a.cell_y[[i, j]] / (dy * dy);
            m_s += a.cell_y[[i, js]] / (dy * dy);
            ae += a.node_x[[ie, j]];
            aw += a.node_x[[i, j]];
        }
        e.push((
            lay.v(i, j),
            m_n + m_s + self.pb.mass + self.drag(self.pb.penalty_v, i, j),
        ));
        if let Some(jn) = g.north(j) {
            e.push((lay.v(i, jn), -m_n));
        }
        e.push((lay.v(i, js), -m_s));
        if full {
            e.push((lay.u(ie, j), -me * cxy));
            e.push((lay.u(ie, js), me * cxy));
            e.push((lay.u(i, j), mw * cxy));
            e.push((lay.u(i, js), -mw * cxy));
        }
        e.push((lay.v(ie, j), -ae / (dx * dx)));
        e.push((lay.v(i, j), ae / (dx * dx)));
        e.push((lay.v(i, j), aw / (dx * dx)));
        e.push((lay.v(iw, j), -aw / (dx * dx)));
        e.push((lay.p(i, j), self.kc / dy));
        e.push((lay.p(i, js), -self.kc / dy));
    }

    /// Continuity of cell (i, j), scaled by K_c: -K_c div u = 0.
    fn continuity(&self, i: usize, j: usize, e: &mut Vec<(usize, f64)>) {
        let (g, lay) = (self.pb.grid, self.lay);
        e.push((lay.u(g.east(i), j), -self.kc / g.dx));
        e.push((lay.u(i, j), self.kc / g.dx));
        if let Some(jn) = g.north(j) {
            e.push((lay.v(i, jn), -self.kc / g.dy));
        }
        e.push((lay.v(i, j), self.kc / g.dy));
    }

    /// Drops the columns of fixed unknowns (they are zero), except the diagonal of a fixed row. A
    /// fixed neighbour of the same component inside a body enters through its ghost value
    /// u_row (1 - 1/theta): its coefficient moves to the diagonal.
    fn close_row(&self, row: usize, e: &mut Vec<(usize, f64)>) {
        let (g, fixed) = (self.pb.grid, &self.fixed);
        let cell_of = |dof: usize| ((dof / 3) % g.nx, dof / 3 / g.nx);
        if !fixed[row] && row % 3 != 2 {
            let comp = if row.is_multiple_of(3) {
                Component::U
            } else {
                Component::V
            };
            let mut to_diagonal = 0.0;
            for &(c, a) in e.iter() {
                let wall = comp == Component::V && g.v_on_wall(cell_of(c).1);
                if c != row && c % 3 == row % 3 && fixed[c] && !wall {
                    let theta = self
                        .pb
                        .boundary
                        .map_or(0.5, |b| b.theta(comp, cell_of(row), cell_of(c)));
                    to_diagonal += a * (1.0 - 1.0 / theta);
                }
            }
            if to_diagonal != 0.0 {
                e.push((row, to_diagonal));
            }
        }
        e.retain(|&(c, _)| c == row || !fixed[c]);
    }

    /// Most entries of one cell's three rows: a momentum row couples its own component at five
    /// faces, the other at four and two pressures (11); continuity four velocities. Reserved up
    /// front, so that the rows are never reallocated (which would double them).
    const ENTRIES_PER_CELL: usize = 11 + 11 + 4;

    /// The rows of the cell rows `cells` (all their unknowns), with velocity rows of the given
    /// form, and the diagonal of those rows and of the next cell row (which the Schur estimate of
    /// the last row needs); other diagonal entries are zero.
    fn matrix(&self, form: ViscousForm, cells: Range<usize>) -> Result<(SparseRows, Diagonal)> {
        let g = self.pb.grid;
        let lay = self.lay;
        let local = 3 * g.nx * cells.len();
        let entries = Self::ENTRIES_PER_CELL * local / 3;
        let mut rows = reserved_rows(local, entries, "the Stokes matrix")?;
        // The rows' cells and the next cell row, whose faces the Schur estimate reads.
        let window = cells.start..(cells.end + 1).min(g.ny);
        let mut diagonal = Diagonal {
            first: 3 * g.nx * window.start,
            values: vec![0.0; 3 * g.nx * window.len()],
        };
        let mut e: Vec<(usize, f64)> = Vec::with_capacity(16);
        for j in cells.start..(cells.end + 1).min(g.ny) {
            for i in 0..g.nx {
                for row in [lay.u(i, j), lay.v(i, j), lay.p(i, j)] {
                    e.clear();
                    if self.fixed[row] {
                        // Held at zero; a pinned pressure gets the sign of the Schur complement.
                        e.push((row, if row % 3 == 2 { -self.kb } else { self.kb }));
                    } else {
                        match row % 3 {
                            0 => self.momentum_u(i, j, form, &mut e),
                            1 => self.momentum_v(i, j, form, &mut e),
                            _ => self.continuity(i, j, &mut e),
                        }
                    }
                    self.close_row(row, &mut e);
                    diagonal.values[row - diagonal.first] =
                        e.iter().filter(|c| c.0 == row).map(|c| c.1).sum();
                    if j < cells.end {
                        rows.push_row(&mut e);
                    }
                }
            }
        }
        Ok((rows, diagonal))
    }

    /// Schur complement S = -B A^-1 B^T. In the fluid it is spectrally close to the viscous pressure
    /// mass matrix -K_c^2 / mu. Near bodies and walls, and wherever drag or mass stiffens the velocity
    /// rows, it is smaller: there the diagonal of B diag(A)^-1 B^T says by how much. The estimate is
    /// -K_c^2 / mu times the ratio of that diagonal to its value for the cell's unobstructed viscous
    /// stencil, so it is exactly the mass matrix in the open fluid.
    /// One entry per cell, in unknown order; set for the cell rows `cells`, zero elsewhere.
    fn schur_diagonal(&self, diagonal: &Diagonal, cells: Range<usize>) -> Vec<f64> {
        let (g, lay, mu, kc) = (self.pb.grid, self.lay, self.pb.viscosity, self.kc);
        let (dx, dy) = (g.dx, g.dy);
        let mut out = vec![0.0; g.cells()];
        for j in cells {
            for i in 0..g.nx {
                let out = &mut out[j * g.nx + i];
                if self.fixed[lay.p(i, j)] {
                    *out = -self.kb;
                    continue;
                }
                let m = mu[[i, j]];
                let (ref_u, ref_v) = (
                    4.0 * m / (dx * dx) + 2.0 * m / (dy * dy),
                    2.0 * m / (dx * dx) + 4.0 * m / (dy * dy),
                );
                let faces = [
                    (Some(lay.u(i, j)), kc / dx, ref_u),
                    (Some(lay.u(g.east(i), j)), kc / dx, ref_u),
                    (Some(lay.v(i, j)), kc / dy, ref_v),
                    (g.north(j).map(|jn| lay.v(i, jn)), kc / dy, ref_v),
                ];
                let (mut actual, mut reference) = (0.0, 0.0);
                for (f, b, a_ref) in faces {
                    reference += b * b / a_ref;
                    if let Some(f) = f.filter(|&f| !self.fixed[f]) {
                        actual += b * b / diagonal.values[f - diagonal.first];
                    }
                }
                *out = -kc * kc / m * (actual / reference).max(1e-12);
            }
        }
        out
    }

    /// A Darcy operator on the pressure cells, -K_c^2 (k / mu) Lap_h with no flux through fixed
    /// faces and walls, plus `shift` times the viscous mass matrix so that it is definite.
    /// Rows for the cells `cells`, numbered like the Schur diagonal (one per cell).
    fn darcy_rows(&self, cells: Range<usize>, permeability: f64, shift: f64) -> Result<SparseRows> {
        let (g, lay, mu, kc) = (self.pb.grid, self.lay, self.pb.viscosity, self.kc);
        let n = cells.len() * g.nx;
        let mut rows = reserved_rows(n, 5 * n, "the Darcy operator")?;
        let cell = |i: usize, j: usize| j * g.nx + i;
        for j in cells {
            for i in 0..g.nx {
                if self.fixed[lay.p(i, j)] {
                    rows.push_row(&mut [(cell(i, j), -self.kb)]);
                    continue;
                }
                let m = mu[[i, j]];
                let mut e = vec![(cell(i, j), -shift * kc * kc / m)];
                let mut link = |f: usize, ni: usize, nj: usize, h: f64| {
                    if !self.fixed[f] {
                        let c = kc * kc * permeability / (0.5 * (m + mu[[ni, nj]]) * h * h);
                        e.push((cell(ni, nj), c));
                        e.push((cell(i, j), -c));
                    }
                };
                link(lay.u(i, j), g.west(i), j, g.dx);
                link(lay.u(g.east(i), j), g.east(i), j, g.dx);
                if let Some(js) = g.south(j) {
                    link(lay.v(i, j), i, js, g.dy);
                }
                if let Some(jn) = g.north(j) {
                    link(lay.v(i, jn), i, jn, g.dy);
                }
                rows.push_row(&mut e);
            }
        }
        Ok(rows)
    }
}

/// Room for `rows` rows of `entries` entries in all of the matrix `what`, or the error that says
/// how much memory it could not have.
fn reserved_rows(rows: usize, entries: usize, what: &str) -> Result<SparseRows> {
    SparseRows::try_with_capacity(rows, entries).map_err(|bytes| Error::OutOfMemory {
        what: format!("{what}'s {rows} rows"),
        bytes,
    })
}

/// Assembles the system; with `preconditioner`, also the Laplacian-form matrix from which the
/// velocity-block preconditioner is built (used by fieldsplit recipes only).
pub fn assemble(pb: &StokesProblem, preconditioner: bool) -> Result<AssembledStokes> {
    assemble_form(pb, pb.form(), preconditioner, 0..pb.grid.ny)
}

/// The rows of the system that one rank owns, in whole cell rows (see [`partition`]), with their
/// right-hand side and null space; the split lists stay whole. `assemble` is the one-rank case.
pub fn assemble_part(
    pb: &StokesProblem,
    preconditioner: bool,
    part: &Partition,
) -> Result<AssembledStokes> {
    let cells = cell_rows(pb.grid, part.rows.clone());
    assemble_form(pb, pb.form(), preconditioner, cells)
}

/// The cell rows of the unknowns `rows` (whole cell rows, three unknowns per cell).
fn cell_rows(grid: &MacGrid, rows: Range<usize>) -> Range<usize> {
    let block = 3 * grid.nx;
    rows.start / block..rows.end / block
}

/// This rank's rows of the preconditioner's matrix that `assemble_part` builds with
/// `preconditioner` (the Laplacian form of the viscous operator), on their own: None where the
/// operator is that form already.
pub fn preconditioner_part(pb: &StokesProblem, part: &Partition) -> Result<Option<SparseRows>> {
    let cells = cell_rows(pb.grid, part.rows.clone());
    (pb.form() == ViscousForm::Full)
        .then(|| {
            Assembler::new(pb)
                .matrix(ViscousForm::Laplacian, cells)
                .map(|m| m.0)
        })
        .transpose()
}

/// This rank's rows (the cells of its slab) of a Darcy operator on the pressure unknowns,
/// -K_c^2 (k / mu) Lap_h with no flux through fixed faces and walls, mu the mean of the two cells'
/// viscosities at each face: on pressure modes that vary slowly over many pores the Schur
/// complement behaves like it, with k the permeability of the operator itself; the viscous mass
/// matrix, which the diagonal Schur estimate is, holds only on the modes of the scale of a pore.
/// `DARCY_SHIFT` times that mass matrix is added, so that the operator is definite.
pub fn darcy_part(pb: &StokesProblem, part: &Partition, permeability: f64) -> Result<SparseRows> {
    let g = pb.grid;
    let asm = Assembler::new(pb);
    asm.darcy_rows(cell_rows(g, part.rows.clone()), permeability, DARCY_SHIFT)
}

/// The permeability to give `darcy_part` so that on the scale of the bed it conducts like a
/// medium of permeability k: k the permeability `measured` when it is a positive number, else the
/// Kozeny-Carman estimate of `bodies` in a domain of `area` (`geometry::kozeny_carman`). The
/// Darcy operator passes flux only between open cells, so on that scale it is a medium of
/// permeability k_op with impermeable inclusions of the bodies' shape, whose effective
/// permeability for cylinders at open fraction e is Maxwell's k_op e / (2 - e): k_op = k (2 - e) /
/// e. On the rigid 8 x 9 bed (e = 0.42, a factor 3.8) this takes the iterations at 34, 68 and 136
/// cells per D from 33, 35 and 46 to 28, 32 and 34. None without either.
pub fn darcy_operator_permeability(
    measured: Option<f64>,
    bodies: &[Cylinder],
    area: f64,
) -> Option<f64> {
    let k = measured
        .filter(|k| k.is_finite() && *k > 0.0)
        .or_else(|| geometry::kozeny_carman(bodies, area))?;
    let open = geometry::open_fraction(bodies, area);
    Some(k * (2.0 - open) / open)
}

/// The share of the viscous mass matrix in `darcy_part`: it makes the operator definite (constant
/// pressure is in the null space of the Laplacian) while staying below the Darcy part on every
/// other mode. The smoothest mode of a bed of n cells across, at k ~ h^2, is ~ (2 pi / n)^2 of the
/// mass matrix: 3e-5 on the 32 x 36 bed at 34 cells per D. There 1e-2 hid the Darcy part of the
/// largest modes (rigid beds at 34 cells per D: 54, 123 and 221 iterations on the 8 x 9, 16 x 18
/// and 32 x 36 beds); 1e-5 and 1e-8 both give 33, 37 and 51.
pub const DARCY_SHIFT: f64 = 1e-8;

/// How the Stokes unknowns of `grid` are shared among the ranks: slabs of whole cell rows.
pub fn partition(session: &Session, grid: &MacGrid) -> crate::petsc::Result<Partition> {
    Partition::new(session, 3 * grid.cells(), 3 * grid.nx)
}

/// The cell rows each rank's share of the Stokes system covers (`partition`), in rank order.
pub fn cell_rows_of_ranks(grid: &MacGrid) -> crate::petsc::Result<Vec<Range<usize>>> {
    let size = crate::petsc::size();
    (0..size)
        .map(|r| {
            let p = Partition::for_rank(3 * grid.cells(), 3 * grid.nx, r, size)?;
            Ok(p.rows.start / (3 * grid.nx)..p.rows.end / (3 * grid.nx))
        })
        .collect()
}

/// Assembles the system with the given operator form; the Laplacian-form preconditioner matrix is
/// built only when the operator is the full form.
fn assemble_form(
    pb: &StokesProblem,
    form: ViscousForm,
    preconditioner: bool,
    cells: Range<usize>,
) -> Result<AssembledStokes> {
    let g = pb.grid;
    let asm = Assembler::new(pb);
    let (lay, kc) = (asm.lay, asm.kc);
    let (matrix, diagonal) = asm.matrix(form, cells.clone())?;
    let schur_diagonal = asm.schur_diagonal(&diagonal, cells.clone());
    let first_row = 3 * g.nx * cells.start;
    let n = 3 * g.cells();
    let rhs = right_hand_side(pb, &asm.fixed, cells.clone());
    let mut null_space = vec![0.0; 3 * g.nx * cells.len()];
    let (mut velocity_rows, mut pressure_rows) = (
        Vec::with_capacity(2 * g.cells()),
        Vec::with_capacity(g.cells()),
    );
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (u, v, p) = (lay.u(i, j), lay.v(i, j), lay.p(i, j));
            if !asm.fixed[p] && cells.contains(&j) {
                null_space[p - first_row] = 1.0;
            }
            velocity_rows.extend([u as i32, v as i32]);
            pressure_rows.push(p as i32);
        }
    }
    // With the Laplacian form as the operator, the preconditioner's matrix is the operator itself.
    let preconditioner = (preconditioner && form == ViscousForm::Full)
        .then(|| asm.matrix(ViscousForm::Laplacian, cells).map(|m| m.0))
        .transpose()?;
    Ok(AssembledStokes {
        system: SaddlePointSystem {
            matrix,
            preconditioner,
            rhs,
            velocity_rows,
            pressure_rows,
            schur_diagonal,
            darcy: None,
            null_space: Some(null_space),
            // One row of cells: each rank owns a slab of the grid in y.
            row_block: 3 * g.nx,
            first_row,
            global_rows: n,
        },
        pressure_scale: kc,
        pinned_pressure: (0..g.cells()).map(|c| asm.fixed[3 * c + 2]).collect(),
    })
}

/// The right-hand side on the rows of the cell rows `cells` (from the first of them): the body
/// force plus the explicit force on every free velocity row, zero on fixed rows and continuity
/// rows. `fixed` as from `fixed_unknowns`.
fn right_hand_side(pb: &StokesProblem, fixed: &[bool], cells: Range<usize>) -> Vec<f64> {
    let g = pb.grid;
    let lay = Layout::new(g);
    let first = 3 * g.nx * cells.start;
    let mut rhs = vec![0.0; 3 * g.nx * cells.len()];
    let at = |a: Option<&Array2<f64>>, i: usize, j: usize| a.map_or(0.0, |a| a[[i, j]]);
    for j in cells {
        for i in 0..g.nx {
            let (u, v) = (lay.u(i, j), lay.v(i, j));
            if !fixed[u] {
                rhs[u - first] = pb.body_force[0] + at(pb.force_u, i, j);
            }
            if !fixed[v] {
                rhs[v - first] = pb.body_force[1] + at(pb.force_v, i, j);
            }
        }
    }
    rhs
}

/// Replaces the right-hand side of `system`, assembled for `pb` with other forces, by the one of
/// `pb` on the same rows: the matrix does not depend on the forces, so a new force needs no new
/// assembly.
pub fn refill_right_hand_side(pb: &StokesProblem, system: &mut SaddlePointSystem) {
    let cells = cell_rows(
        pb.grid,
        system.first_row..system.first_row + system.matrix.rows(),
    );
    system.rhs = right_hand_side(pb, &fixed_unknowns(pb, &Layout::new(pb.grid)), cells);
}

/// The diagonal of the assembled rows and of the cell row after them (which the Schur estimate
/// reads), from global row `first`.
struct Diagonal {
    first: usize,
    values: Vec<f64>,
}

/// Reads u, v and p back from a solution vector.
pub fn unpack(grid: &MacGrid, x: &[f64], assembled: &AssembledStokes) -> Flow {
    let pressure_scale = assembled.pressure_scale;
    let lay = Layout::new(grid);
    let (mut u, mut v, mut p) = (grid.zeros(), grid.zeros(), grid.zeros());
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            u[[i, j]] = x[lay.u(i, j)];
            v[[i, j]] = if grid.v_on_wall(j) {
                0.0
            } else {
                x[lay.v(i, j)]
            };
            p[[i, j]] = pressure_scale * x[lay.p(i, j)];
        }
    }
    // The pressure is defined up to a constant: report it with zero mean over the cells where it is
    // defined, and zero where it is pinned (inside bodies).
    let pinned = &assembled.pinned_pressure;
    let free: Vec<f64> = p
        .t()
        .iter()
        .zip(pinned)
        .filter(|(_, &k)| !k)
        .map(|(&q, _)| q)
        .collect();
    let mean = if free.is_empty() {
        0.0
    } else {
        free.iter().sum::<f64>() / free.len() as f64
    };
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            p[[i, j]] = if pinned[j * grid.nx + i] {
                0.0
            } else {
                p[[i, j]] - mean
            };
        }
    }
    Flow { u, v, p }
}

/// As [`unpack`] for the unknowns `x` of the cell rows `window` of `grid` (its cells' rows
/// `window.start..`, in the layout's order), on a grid of those rows; the pressure is scaled but
/// keeps the constant the solve left in it ([`free_pressure`], [`shift_pressure`] take it out).
pub fn unpack_window(
    grid: &MacGrid,
    window: Range<usize>,
    x: &[f64],
    assembled: &AssembledStokes,
) -> Flow {
    let (nx, rows) = (grid.nx, window.len());
    let lay = Layout::new(grid);
    let shape = (nx, rows).f();
    let (mut u, mut v, mut p) = (
        Array2::zeros(shape),
        Array2::zeros(shape),
        Array2::zeros(shape),
    );
    for jw in 0..rows {
        let j = jw + window.start;
        for i in 0..nx {
            u[[i, jw]] = x[lay.u(i, jw)];
            v[[i, jw]] = if grid.v_on_wall(j) {
                0.0
            } else {
                x[lay.v(i, jw)]
            };
            p[[i, jw]] = assembled.pressure_scale * x[lay.p(i, jw)];
        }
    }
    Flow { u, v, p }
}

/// The sum of the pressure over the cells where it is free (not pinned inside bodies), and their
/// number, over rows `rows` of a window's flow whose row 0 is the grid's cell row `first`.
pub fn free_pressure(
    grid: &MacGrid,
    flow: &Flow,
    first: usize,
    rows: Range<usize>,
    assembled: &AssembledStokes,
) -> (f64, usize) {
    let pinned = &assembled.pinned_pressure;
    let (mut sum, mut count) = (0.0, 0usize);
    for jw in rows {
        for i in 0..grid.nx {
            if !pinned[(jw + first) * grid.nx + i] {
                sum += flow.p[[i, jw]];
                count += 1;
            }
        }
    }
    (sum, count)
}

/// The pressure of a window's flow (row 0 the grid's cell row `first`) less `mean`, and zero
/// where it is pinned, as [`unpack`] reports it.
pub fn shift_pressure(
    grid: &MacGrid,
    flow: &mut Flow,
    first: usize,
    mean: f64,
    assembled: &AssembledStokes,
) {
    let pinned = &assembled.pinned_pressure;
    for ((i, jw), p) in flow.p.indexed_iter_mut() {
        *p = if pinned[(jw + first) * grid.nx + i] {
            0.0
        } else {
            *p - mean
        };
    }
}

/// Packs the cell rows `rows` of a flow into their unknowns (a rank's share of the initial guess).
pub fn pack_rows(grid: &MacGrid, flow: &Flow, rows: Range<usize>, pressure_scale: f64) -> Vec<f64> {
    let mut x = Vec::with_capacity(3 * grid.nx * rows.len());
    for j in rows {
        for i in 0..grid.nx {
            x.extend([
                flow.u[[i, j]],
                flow.v[[i, j]],
                flow.p[[i, j]] / pressure_scale,
            ]);
        }
    }
    x
}

/// Packs a flow into a solution vector (the initial guess of the next solve).
pub fn pack(grid: &MacGrid, flow: &Flow, pressure_scale: f64) -> Vec<f64> {
    let lay = Layout::new(grid);
    let mut x = vec![0.0; 3 * grid.cells()];
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            x[lay.u(i, j)] = flow.u[[i, j]];
            x[lay.v(i, j)] = flow.v[[i, j]];
            x[lay.p(i, j)] = flow.p[[i, j]] / pressure_scale;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::YBoundary;

    /// No mass, drag, bodies or forces; the row scaling from the first cell's viscosity.
    fn unforced<'a>(g: &'a MacGrid, mu: &'a Array2<f64>) -> StokesProblem<'a> {
        StokesProblem {
            grid: g,
            viscosity: mu,
            mass: 0.0,
            penalty_u: None,
            penalty_v: None,
            fixed_u: None,
            fixed_v: None,
            boundary: None,
            body_force: [0.0, 0.0],
            force_u: None,
            force_v: None,
            viscosity_scale: mu[[0, 0]],
            anisotropic: None,
            form: None,
        }
    }

    fn problem_matrix(g: &MacGrid, mu: &Array2<f64>, pen: &Array2<f64>) -> AssembledStokes {
        assemble(
            &StokesProblem {
                mass: 3.0,
                penalty_u: Some(pen),
                penalty_v: Some(pen),
                body_force: [1.0, 0.0],
                viscosity_scale: 1.0,
                ..unforced(g, mu)
            },
            true,
        )
        .unwrap()
    }

    #[test]
    fn the_darcy_operator_is_symmetric_and_passes_nothing_through_fixed_faces() {
        // A 6 x 5 grid with walls, variable viscosity, and the x-faces of column 2 fixed (a wall
        // across the periodic direction): the operator couples no cells across them, its rows
        // sum to the shift's mass term, and it is symmetric. Two ranks' rows make up the whole.
        let g = MacGrid::new(6, 5, 1.2, 1.0, YBoundary::Walls);
        let mut mu = g.zeros();
        for ((i, j), m) in mu.indexed_iter_mut() {
            *m = 1.0 + 0.3 * i as f64 + 0.1 * j as f64;
        }
        let mut fixed_u = Array2::from_elem((g.nx, g.ny), false);
        for j in 0..g.ny {
            fixed_u[[2, j]] = true;
        }
        let pb = StokesProblem {
            fixed_u: Some(&fixed_u),
            viscosity_scale: 1.0,
            ..unforced(&g, &mu)
        };
        let k = 0.05;
        let whole = darcy_part(
            &pb,
            &Partition::for_rank(3 * g.cells(), 3 * g.nx, 0, 1).unwrap(),
            k,
        )
        .unwrap();
        let halves: Vec<SparseRows> = (0..2)
            .map(|r| {
                darcy_part(
                    &pb,
                    &Partition::for_rank(3 * g.cells(), 3 * g.nx, r, 2).unwrap(),
                    k,
                )
                .unwrap()
            })
            .collect();
        assert_eq!(halves[0].rows() + halves[1].rows(), whole.rows());
        for r in 0..whole.rows() {
            let (h, local) = if r < halves[0].rows() {
                (&halves[0], r)
            } else {
                (&halves[1], r - halves[0].rows())
            };
            assert_eq!(h.row(local), whole.row(r), "row {r}");
        }
        let at = |r: usize, c: usize| {
            let (cols, vals) = whole.row(r);
            cols.iter()
                .zip(vals)
                .find(|(&cc, _)| cc as usize == c)
                .map_or(0.0, |(_, &v)| v)
        };
        let kc = 2.0 / (g.dx + g.dy);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let r = j * g.nx + i;
                let (cols, vals) = whole.row(r);
                let sum: f64 = vals.iter().sum();
                let shift = -DARCY_SHIFT * kc * kc / mu[[i, j]];
                assert!(
                    (sum - shift).abs()
                        <= 1e-12 * vals[cols.iter().position(|&c| c as usize == r).unwrap()].abs(),
                    "row sum {sum} at ({i}, {j})"
                );
                for &c in cols {
                    let c = c as usize;
                    assert!(
                        (at(r, c) - at(c, r)).abs() <= 1e-12 * at(r, r).abs(),
                        "asymmetric at ({r}, {c})"
                    );
                }
            }
            // Across the fixed faces of column 2 (between cells 1 and 2): nothing.
            assert_eq!(at(j * g.nx + 1, j * g.nx + 2), 0.0);
            // An open x-face: k / mu_face / dx^2, scaled by K_c^2.
            let face = 0.5 * (mu[[3, j]] + mu[[4, j]]);
            let expected = kc * kc * k / (face * g.dx * g.dx);
            assert!((at(j * g.nx + 3, j * g.nx + 4) - expected).abs() <= 1e-12 * expected);
        }
        // Nothing through the wall: cell (0, 0) couples to itself, east, west (periodic) and north.
        let n = g.nx as i32;
        assert_eq!(whole.row(0).0, &[0, 1, n - 1, n][..]);
    }

    #[test]
    fn assembly_is_symmetric_for_variable_viscosity() {
        for yb in [YBoundary::Walls, YBoundary::Periodic] {
            let g = MacGrid::new(7, 5, 1.3, 0.9, yb);
            let mut mu = g.zeros();
            let mut pen = g.zeros();
            for ((i, j), m) in mu.indexed_iter_mut() {
                *m = 1.0 + (i * 3 + j * 7) as f64 % 5.0;
                pen[[i, j]] = if (i + j) % 3 == 0 { 50.0 } else { 0.0 };
            }
            let a = problem_matrix(&g, &mu, &pen);
            // The rows fit the space reserved for them.
            let m = &a.system.matrix;
            let most = (0..m.rows()).map(|r| m.row(r).0.len()).max().unwrap();
            assert_eq!(most, 11, "{yb:?}");
            assert!(m.cols.len() <= Assembler::ENTRIES_PER_CELL * g.cells());
            assert_eq!(m.cols.capacity(), Assembler::ENTRIES_PER_CELL * g.cells());
            assert!(
                a.system.matrix.asymmetry() < 1e-14,
                "{yb:?}: {}",
                a.system.matrix.asymmetry()
            );
            let p = a.system.preconditioner.unwrap();
            assert!(p.asymmetry() < 1e-14, "{yb:?}: {}", p.asymmetry());
        }
    }

    #[test]
    fn constant_pressure_and_rigid_translation_in_the_kernel() {
        // Constant pressure is in the null space; with periodic y, no mass and no penalty, so is a
        // uniform velocity (the full-form viscous term has no effect on rigid translations).
        let g = MacGrid::new(6, 4, 1.0, 1.0, YBoundary::Periodic);
        let mu = g.filled(2.0);
        let a = assemble(&unforced(&g, &mu), false).unwrap();
        let lay = Layout::new(&g);
        let mut x = vec![0.0; 3 * g.cells()];
        for j in 0..g.ny {
            for i in 0..g.nx {
                x[lay.u(i, j)] = 0.7;
                x[lay.v(i, j)] = -0.4;
                x[lay.p(i, j)] = 1.0;
            }
        }
        let r = a.system.matrix.mul(&x);
        assert!(
            r.iter().all(|v| v.abs() < 1e-9),
            "{:?}",
            r.iter().cloned().fold(0.0f64, |m, v| m.max(v.abs()))
        );
    }

    #[test]
    fn rigid_bodies_keep_the_matrix_symmetric() {
        use crate::geometry::Cylinder;
        use crate::physics::rigid::RigidBodies;
        let g = MacGrid::new(24, 16, 1.5, 1.0, YBoundary::Walls);
        let bodies = RigidBodies::new(
            &g,
            &[
                Cylinder {
                    x: 0.1,
                    y: 0.45,
                    radius: 0.27,
                },
                Cylinder {
                    x: 0.9,
                    y: 0.6,
                    radius: 0.2,
                },
            ],
        );
        let mu = g.filled(1.5);
        let a = assemble_form(
            &bodies.stokes_problem(&mu, 0.0, [1.0, 0.0], None, None, 1.5),
            ViscousForm::Full,
            true,
            0..g.ny,
        )
        .unwrap();
        assert!(a.pinned_pressure.iter().any(|&p| p));
        assert!(
            a.system.matrix.asymmetry() < 1e-14,
            "{}",
            a.system.matrix.asymmetry()
        );
        assert!(a.system.preconditioner.unwrap().asymmetry() < 1e-14);
    }

    #[test]
    fn laplacian_form_equals_full_form_on_divergence_free_fields() {
        // u = d psi/dy, v = -d psi/dx from a streamfunction at the nodes is discretely
        // divergence-free; for constant mu the two forms then give the same velocity rows.
        let g = MacGrid::new(12, 10, 1.0, 0.8, YBoundary::Periodic);
        let mu = g.filled(0.7);
        let a = assemble_form(&unforced(&g, &mu), ViscousForm::Full, true, 0..g.ny).unwrap();
        let psi = |i: usize, j: usize| {
            let (x, y) = (i as f64 * g.dx, j as f64 * g.dy);
            (2.0 * std::f64::consts::PI * x).sin() * (2.0 * std::f64::consts::PI * y / 0.8).cos()
                + (x + 0.3 * y).cos().powi(0)
        };
        let lay = Layout::new(&g);
        let mut x = vec![0.0; 3 * g.cells()];
        for j in 0..g.ny {
            for i in 0..g.nx {
                let jn = g.north(j).unwrap();
                x[lay.u(i, j)] = (psi(i, jn) - psi(i, j)) / g.dy;
                x[lay.v(i, j)] = -(psi(g.east(i), j) - psi(i, j)) / g.dx;
            }
        }
        let (full, lap) = (
            a.system.matrix.mul(&x),
            a.system.preconditioner.unwrap().mul(&x),
        );
        let scale = full.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for r in a.system.velocity_rows.iter().map(|&r| r as usize) {
            assert!(
                (full[r] - lap[r]).abs() <= 1e-12 * scale,
                "row {r}: {} vs {}",
                full[r],
                lap[r]
            );
        }
    }

    #[test]
    fn the_anisotropic_part_is_symmetric_and_isotropic_where_its_two_coefficients_agree() {
        // Variable A = diag(a_x, a_y) on top of variable mu: the matrix stays symmetric. With
        // a_x = a_y = c everywhere and mu uniform, the operator is the Laplacian form of mu + c.
        for yb in [YBoundary::Walls, YBoundary::Periodic] {
            let g = MacGrid::new(7, 5, 1.3, 0.9, yb);
            let (mut mu, mut ax, mut ay) = (g.zeros(), g.zeros(), g.zeros());
            for ((i, j), m) in mu.indexed_iter_mut() {
                *m = 1.0 + (i * 3 + j * 7) as f64 % 5.0;
                ax[[i, j]] = 40.0 * ((i + 2 * j) % 3) as f64;
                ay[[i, j]] = 3.0 * ((2 * i + j) % 4) as f64;
            }
            let pen = g.zeros();
            let with = |mu: &Array2<f64>, ax: &Array2<f64>, ay: &Array2<f64>| {
                let (nx, ny) = (g.node_means(ax), g.node_means(ay));
                assemble(
                    &StokesProblem {
                        anisotropic: Some(Anisotropic {
                            cell_x: ax,
                            cell_y: ay,
                            node_x: &nx,
                            node_y: &ny,
                        }),
                        penalty_u: Some(&pen),
                        viscosity_scale: 1.0,
                        ..unforced(&g, mu)
                    },
                    true,
                )
                .unwrap()
            };
            let a = with(&mu, &ax, &ay);
            assert!(a.system.matrix.asymmetry() < 1e-14, "{yb:?}");
            assert!(
                a.system.preconditioner.unwrap().asymmetry() < 1e-14,
                "{yb:?}"
            );
            let c = g.filled(2.5);
            let lhs = with(&g.filled(1.5), &c, &c).system.matrix;
            let rhs = assemble(
                &StokesProblem {
                    penalty_u: Some(&pen),
                    viscosity_scale: 1.0,
                    ..unforced(&g, &g.filled(4.0))
                },
                false,
            )
            .unwrap()
            .system
            .matrix;
            let x: Vec<f64> = (0..3 * g.cells())
                .map(|k| ((k * 7919) % 13) as f64)
                .collect();
            let (l, r) = (lhs.mul(&x), rhs.mul(&x));
            for k in a.system.velocity_rows.iter().map(|&r| r as usize) {
                assert!(
                    (l[k] - r[k]).abs() <= 1e-12 * r[k].abs().max(1.0),
                    "{yb:?} row {k}"
                );
            }
        }
    }

    #[test]
    fn uniform_viscosity_assembles_the_laplacian_form_alone() {
        let g = MacGrid::new(7, 5, 1.3, 0.9, YBoundary::Walls);
        let (uniform, mut varying) = (g.filled(2.0), g.filled(2.0));
        varying[[3, 2]] = 2.5;
        assert_eq!(viscous_form(&uniform), ViscousForm::Laplacian);
        assert_eq!(viscous_form(&varying), ViscousForm::Full);
        let pen = g.zeros();
        let a = problem_matrix(&g, &uniform, &pen);
        assert!(a.system.preconditioner.is_none());
        // No u-v coupling in the velocity rows of the Laplacian form.
        let lay = Layout::new(&g);
        let mut x = vec![0.0; 3 * g.cells()];
        x[lay.v(3, 2)] = 1.0;
        let r = a.system.matrix.mul(&x);
        for j in 0..g.ny {
            for i in 0..g.nx {
                assert_eq!(r[lay.u(i, j)], 0.0);
            }
        }
        assert!(problem_matrix(&g, &varying, &pen)
            .system
            .preconditioner
            .is_some());
    }

    #[test]
    fn slabs_assembled_apart_make_the_whole_system() {
        let g = MacGrid::new(10, 9, 1.0, 0.9, YBoundary::Walls);
        let mut mu = g.filled(1.0);
        for ((i, j), m) in mu.indexed_iter_mut() {
            *m += 0.3 * (i as f64 * 0.7 + j as f64 * 0.4).sin().abs();
        }
        let pb = unforced(&g, &mu);
        let whole = assemble(&pb, true).unwrap();
        for ranks in [2, 3, 4] {
            let (mut rows, mut pc, mut schur) = (0, 0, vec![0.0; g.cells()]);
            for r in 0..ranks {
                let part = Partition::for_rank(3 * g.cells(), 3 * g.nx, r, ranks).unwrap();
                let a = assemble_part(&pb, true, &part).unwrap();
                assert_eq!(a.system.first_row, part.rows.start);
                assert_eq!(a.system.matrix.rows(), part.len());
                for k in 0..part.len() {
                    assert_eq!(a.system.matrix.row(k), whole.system.matrix.row(rows + k));
                    let p = a.system.preconditioner.as_ref().unwrap();
                    assert_eq!(
                        p.row(k),
                        whole.system.preconditioner.as_ref().unwrap().row(pc + k)
                    );
                }
                rows += part.len();
                pc += part.len();
                for (c, &d) in a.system.schur_diagonal.iter().enumerate() {
                    if part.owns(3 * c + 2) {
                        schur[c] = d;
                    }
                }
            }
            assert_eq!(rows, 3 * g.cells());
            assert_eq!(schur, whole.system.schur_diagonal, "{ranks} ranks");
        }
    }
}
