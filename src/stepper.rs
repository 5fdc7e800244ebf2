//! Time stepping of soft scenes to a true steady state: the one place that orders the steps.
//!
//! One step, from (u^n, B^n, phi^n):
//! 1. the elastic force f_e = div(s tau(B^n)), s = 1 - phi^n;
//! 2. the elastic viscosity eta = s G dt max(1, lambda_max(B^n)) is added to mu implicitly and its
//!    action on u^n is added to the right-hand side: (A_mu + A_eta) u^{n+1} + grad p = f + A_eta u^n,
//!    which removes the explicit-stress limit dt < 2 mu / G and cancels at steady state;
//!    with `fluid.inertia` the mass term rho/dt is added the same way (rho/dt (u^{n+1} - u^n));
//! 3. one implicit Stokes-type solve through the options-file solver, from u^n as initial guess;
//!    each cylinder's rigid core (radius core_radius_fraction R) is held by the sharp immersed boundary;
//! 4. B <- F B F^T with F = I + dt grad u^{n+1}, then B is advected by u^{n+1} and phi by u^{n+1}
//!    with the interface band moving with the solid (`solid.interface_velocity`,
//!    src/physics/interface.rs).
//!
//! B and phi are carried in sub-steps (at most `time.transport_substeps`) with the step's flow
//! held: each sub-step keeps the Courant number of the velocity that carries phi below cfl on
//! cells with at least `transport::INTERFACE_SOLID` of solid and below 1 on cells with a trace of
//! it (down to `transport::COURANT_TRACE`), where THINC is bounded. The band's outer fringe,
//! where that velocity is fast and the solid's weight small, then leaves the flow's step alone:
//! dt "auto" = min(time.dt_max (mu / G by default), shape_cfl h / u_shape, substeps x the sub-step
//! bound), at most 1.5 x the previous step, where u_shape is the largest face speed next to cells
//! with at least `SHAPE_SOLID` of solid (with one sub-step: the sub-step bound alone). That bound
//! is read from the last step's flow (the first step, from rest, has none: it tries 0.1 mu / G);
//! a step whose own flow exceeds it by more than `RETAKE` is taken again with its own flow's
//! bound, up to `MAX_RETAKES` times (a fixed dt is bounded alike). Once q has
//! changed by less than `SETTLED_CHANGE` over the last 2 mu / G, `time.dt_max_settled` (when
//! given) takes the place of dt_max: the slow creep that follows the loading transient is
//! followed in longer steps than the transient needs. A failed
//! solve, a NaN, a B that is no longer positive definite or (without inertia) an elastic energy
//! that grew by more than the drive's work restores the step's starting state and retries with
//! dt / 4, at most four times and never below 1e-6 of the largest step; then the run stops,
//! keeping a checkpoint of the last good state. Steady: the relative change of q over a window of
//! 2 mu / G below `steady_tol` in two consecutive windows, and the solid's speed (the largest
//! face speed between two cells of solid interior) below steady_tol times the mean interstitial
//! speed.

use crate::analysis::surface::{self, SurfaceStretch};
use crate::analysis::{self, FlowMeasures};
use crate::error::{Error, Result};
use crate::geometry::{bodies_fraction, Cylinder};
use crate::grid::MacGrid;
use crate::petsc::{
    Partition, Reduce, SaddlePointSolver, SaddlePointSystem, Session, SolveReport, SolverSetup,
    SparseRows,
};
use crate::physics::interface::{self, Streamfunction};
use crate::physics::refmap::{self, ReferenceMap};
use crate::physics::rigid::RigidBodies;
use crate::physics::slab::{Decomposition, Slab};
use crate::physics::solid::{
    elastic_force, AnisotropicFields, BField, Constitutive, Interior, StressIncrement, Sym2,
};
use crate::physics::stokes::{self, Flow, Layout, ViscousForm};
use crate::physics::tether::Tether;
use crate::physics::transport;
use crate::scene::{BandTreatment, InterfaceVelocity, Scene, StressStep, TimeStep};
use ndarray::Array2;
use std::borrow::Cow;
use std::ops::Range;
use std::time::Instant;

/// The flow counts as settled, and the automatic dt may grow to `time.dt_max_settled`, once q
/// has changed by less than this fraction over the last window of 2 mu / G.
const SETTLED_CHANGE: f64 = 0.01;

/// A free face that a rigid core's surface passes closer than this many cells to is held with the
/// core. The ghost of the sharp boundary couples such a face to the core by mu / (theta h^2),
/// where the elastic stress couples it by about G / h^2, so the face relaxes in about
/// mu / (theta G): up to 1000 mu / G at the boundary's floor of theta = 1e-3. The soft cylinder of
/// configs/soft_cylinder.toml (core 0.5 R on 68 cells: the core's surface passes through face
/// centres) then crept for 600 mu / G at beta = 0.01; holding the faces closer than 0.1 (the
/// surface moves out by at most a tenth of a cell there) it is steady at 164 mu / G, and no face
/// takes longer than about 10 mu / G (README "Soft solids", docs/soft_solids.md "Steady state").
const CORE_THETA_FIXED: f64 = 0.1;

/// A retry is refused below this fraction of the largest step (mu / G or the fixed dt).
const MIN_DT_FRACTION: f64 = 1e-6;

/// A step whose own flow moved the interface (or the shape) more than this many times the bound
/// its dt was read from is taken again: up to it, a step without sub-steps at the default cfl
/// 0.25 stays within THINC's Courant bound 1/2 (1.5 is also the most the automatic step grows
/// from one step to the next). The first step from rest at beta = 3 on the soft
/// channel was 4.7 times its own flow's bound on 64 cells: it scarred the throat's surface, and
/// on 128 cells at beta = 2 the half-cylinders shed two fragments (docs/soft_solids.md "The time step").
const RETAKE: f64 = 1.5;

/// Retakes of one step at most: a flow that keeps outrunning its step is then taken as it comes.
const MAX_RETAKES: usize = 3;

/// With transport sub-steps, cells with at least this much solid are the solid's shape, whose
/// motion bounds the flow's dt: the band's outer fringe, where the carrier is fast and the stress
/// weight small, is left to the sub-steps.
const SHAPE_SOLID: f64 = 0.1;

/// One row of history.csv.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct HistoryRow {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub darcy_flux: f64,
    pub max_solid_speed: f64,
    pub min_eig_b: f64,
    pub det_b_min: f64,
    pub det_b_max: f64,
    pub elastic_energy: f64,
    pub ksp_iterations: usize,
    /// Transport sub-steps the step took (`time.transport_substeps`; 1 in older checkpoints).
    #[serde(default = "one")]
    pub transport_substeps: usize,
    /// Seconds of time stepping from the start of the run to the end of this step, summed over
    /// restarts (0 in older checkpoints).
    #[serde(default)]
    pub wall_seconds: f64,
    /// Cells and nodes that joined or left the solid interior in the step's transport
    /// (`transport::interior_changes`; 0 in older checkpoints).
    #[serde(default)]
    pub interior_changes: usize,
    /// The solid surface's smallest stretch along itself after the step (src/analysis/surface.rs;
    /// empty without a surface and in older checkpoints).
    #[serde(default)]
    pub min_surface_stretch: Option<f64>,
}

fn one() -> usize {
    1
}

/// The state that a checkpoint holds. During a run on several ranks (a slab each, see
/// src/physics/slab.rs) the flow, phi and B hold the rank's window of rows; a state handed out
/// (to an observer, in a [`SoftSolution`]) is always whole.
#[derive(Debug, Clone)]
pub struct State {
    pub t: f64,
    pub step: usize,
    pub dt: f64,
    pub flow: Flow,
    pub phi: Array2<f64>,
    pub b: BField,
    /// The displacement field when `solid.band = "reference-map"` (phi and B derive from it).
    pub map: Option<ReferenceMap>,
}

/// What ended a soft run (summary.json `stopped_by`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// q steady over two windows with the solid at rest, or no flow at all.
    Steady,
    /// `time.max_time` reached: not steady.
    MaxTime,
    /// `time.max_steps` reached before `time.max_time`: not steady, a transient.
    MaxSteps,
}

pub struct SoftSolution {
    pub grid: MacGrid,
    pub state: State,
    pub stop: Stop,
    /// Why the run ended, in words.
    pub reason: String,
    pub measures: FlowMeasures,
    pub permeability: f64,
    pub history: Vec<HistoryRow>,
    pub last_report: Option<SolveReport>,
    pub shear_modulus: f64,
    pub min_eig_b: f64,
    pub max_det_b_error: f64,
    pub retries: usize,
    /// Steps taken again because their own flow outran the bound their dt was read from.
    pub steps_retaken: usize,
    /// The tangential stretch of the solid's surface at the end (src/analysis/surface.rs).
    pub surface: SurfaceStretch,
    /// |q(t) - q(t - 2 mu/G)| / |q(t)| at the end: how far from steady (None before one window).
    pub q_change: Option<f64>,
    /// The solid interior's largest face speed over the mean interstitial speed after the last
    /// step (the steady test asks for at most `time.steady_tol`; None before two windows).
    pub solid_speed_ratio: Option<f64>,
    /// Seconds of this process's time stepping.
    pub wall_seconds: f64,
    /// Seconds of time stepping before the restart this process continued from (0 for a fresh run).
    pub earlier_wall_seconds: f64,
    /// Where the time went, summed over this process's steps.
    pub timings: StepTimings,
    /// Krylov iterations of the whole run, over restarts (with this process's retried solves).
    pub total_ksp_iterations: usize,
    /// Preconditioner set-ups over the run (`-softbed_pc_lag` keeps one for several steps).
    pub preconditioner_setups: usize,
}

impl SoftSolution {
    pub fn steady(&self) -> bool {
        self.stop == Stop::Steady
    }
}

/// Seconds spent per part of a step, summed over the steps run.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct StepTimings {
    /// Elastic force, viscosity, both assemblies and the explicit half of the stabilisation.
    pub assembly: f64,
    /// Matrix values into PETSc and the preconditioner rebuilt (KSPSetUp).
    pub setup: f64,
    /// KSPSolve.
    pub solve: f64,
    /// B and phi (or the reference map) advanced, health checks.
    pub transport: f64,
    /// Diagnostics, snapshots and checkpoints (the observer).
    pub output: f64,
}

impl StepTimings {
    fn add(&mut self, o: &StepTimings) {
        self.assembly += o.assembly;
        self.setup += o.setup;
        self.solve += o.solve;
        self.transport += o.transport;
        self.output += o.output;
    }
}

/// What the stepper reports as it goes (progress, snapshots, checkpoints).
pub trait Observer {
    /// Whether `step` needs the state (a snapshot, a checkpoint): on several ranks it is then
    /// gathered whole, which every rank must agree on.
    fn wants_state(&self, _step: usize) -> bool {
        false
    }
    /// After every step; `state` is the whole state when `wants_state` asked for it (on several
    /// ranks on rank 0 alone, which writes; None on the others).
    fn step(
        &mut self,
        _row: &HistoryRow,
        _state: Option<&State>,
        _grid: &MacGrid,
        _max_time: f64,
    ) -> Result<()> {
        Ok(())
    }
    /// Called with the last good state when the run cannot go on, before the error is returned.
    fn failed(&mut self, _state: &State, _grid: &MacGrid) -> Result<()> {
        Ok(())
    }
    /// Asked after every step: true stops the run (after `failed` has kept the state).
    fn interrupted(&self) -> Result<bool> {
        Ok(false)
    }
}

impl Observer for () {}

/// The surface's stretch along itself (collective on several ranks: each measures its own rows).
fn surface_over_ranks(
    grid: &MacGrid,
    b: &BField,
    solid: &Array2<f64>,
    slab: Option<&Decomposition>,
) -> Result<SurfaceStretch> {
    let Some(d) = slab else {
        return Ok(surface::surface_stretch(grid, b, solid));
    };
    let own = surface::surface_stretch_in(&d.slab.grid, b, solid, d.slab.own_in_window());
    let mut least = [own.min.unwrap_or(f64::INFINITY)];
    crate::petsc::reduce_over_ranks(&mut least, Reduce::Min)?;
    let mut counts = [own.cells as f64, own.past_crease as f64];
    crate::petsc::reduce_over_ranks(&mut counts, Reduce::Sum)?;
    Ok(SurfaceStretch {
        cells: counts[0] as usize,
        min: least[0].is_finite().then_some(least[0]),
        past_crease: counts[1] as usize,
    })
}

/// Cell-wise B diagnostics where the solid fraction is at least 1/2: smallest eigenvalue, det B
/// range, elastic energy; on a slab over every rank's own rows (collective).
fn b_diagnostics(
    b: &BField,
    solid: &Array2<f64>,
    model: &Constitutive,
    area: f64,
    slab: Option<&Decomposition>,
) -> Result<(f64, f64, f64, f64)> {
    let (nx, ny) = solid.dim();
    let rows = slab.map_or(0..ny, |d| d.slab.own_in_window());
    let (mut min_eig, mut dmin, mut dmax, mut energy) =
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, 0.0);
    for i in 0..nx {
        for j in rows.clone() {
            let s = solid[[i, j]];
            let bij = b.at(i, j);
            energy += s * model.energy(bij) * area;
            if s >= 0.5 {
                min_eig = min_eig.min(bij.eigenvalues().0);
                let d = bij.det();
                dmin = dmin.min(d);
                dmax = dmax.max(d);
            }
        }
    }
    if slab.is_some() {
        let mut small = [min_eig, dmin, -dmax];
        crate::petsc::reduce_over_ranks(&mut small, Reduce::Min)?;
        let mut sum = [energy];
        crate::petsc::reduce_over_ranks(&mut sum, Reduce::Sum)?;
        (min_eig, dmin, dmax, energy) = (small[0], small[1], -small[2], sum[0]);
    }
    Ok(if !min_eig.is_finite() {
        (1.0, 1.0, 1.0, energy)
    } else {
        (min_eig, dmin, dmax, energy)
    })
}

/// The flow's measures and the porosity of phi (on a slab: the window's, over every rank's own
/// rows, collective).
fn step_measures(
    grid: &MacGrid,
    flow: &Flow,
    phi: &Array2<f64>,
    slab: Option<&Decomposition>,
) -> Result<FlowMeasures> {
    let Some(d) = slab else {
        return Ok(analysis::measure(grid, flow, phi));
    };
    let (sl, nx) = (&d.slab, grid.nx);
    let own = sl.own_in_window();
    // Each column's u summed over the own rows, and phi.
    let mut sums: Vec<f64> = (0..nx)
        .map(|i| own.clone().map(|j| flow.u[[i, j]]).sum())
        .collect();
    sums.push(phi.slice(ndarray::s![.., own.clone()]).sum());
    crate::petsc::reduce_over_ranks(&mut sums, Reduce::Sum)?;
    let own_flow = |a: &Array2<f64>| {
        a.slice(ndarray::s![.., own.clone()])
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let mut largest = [
        own_flow(&flow.u).max(own_flow(&flow.v)),
        analysis::max_divergence(&sl.grid, flow, own.clone()),
    ];
    crate::petsc::reduce_over_ranks(&mut largest, Reduce::Max)?;
    let q: Vec<f64> = sums[..nx].iter().map(|s| s * grid.dy).collect();
    let porosity = sums[nx] / (grid.nx * grid.ny) as f64;
    Ok(analysis::measures_from(
        grid, &q, largest[0], largest[1], porosity,
    ))
}

/// The state as it is handed out: whole (on a slab gathered, collective).
fn handed_out<'s>(state: &'s State, slab: Option<&Decomposition>) -> Result<Cow<'s, State>> {
    match slab {
        None => Ok(Cow::Borrowed(state)),
        Some(d) => whole_state(state, d).map(Cow::Owned),
    }
}

/// The whole state from a slab's (collective): phi and B gathered from every rank's own rows.
fn whole_state(state: &State, d: &Decomposition) -> Result<State> {
    Ok(gathered_state(state, d, false)?.expect("every rank receives"))
}

/// The whole state on rank 0 alone (collective; None on the others).
fn whole_state_on_root(state: &State, d: &Decomposition) -> Result<Option<State>> {
    gathered_state(state, d, true)
}

fn gathered_state(state: &State, d: &Decomposition, to_root: bool) -> Result<Option<State>> {
    let (f, b) = (&state.flow, &state.b);
    let mut nodes: Vec<&Array2<f64>> = b.node_xy.iter().collect();
    let mut cells = vec![&f.u, &f.v, &f.p, &state.phi, &b.xx, &b.xy, &b.yy];
    if let Some(h) = &b.interior {
        cells.push(&h.cells);
        nodes.push(&h.nodes);
    }
    let gathered = if to_root {
        d.slab.gather_to_root(&cells, &nodes)?
    } else {
        Some(d.slab.gather(&cells, &nodes)?)
    };
    let Some((cells, nodes)) = gathered else {
        return Ok(None);
    };
    let mut cells = cells.into_iter();
    let mut next = || cells.next().expect("the cell fields gathered");
    let (flow, phi, xx, xy, yy) = (
        Flow {
            u: next(),
            v: next(),
            p: next(),
        },
        next(),
        next(),
        next(),
        next(),
    );
    let held = b.interior.is_some().then(&mut next);
    let mut nodes = nodes.into_iter();
    let node_xy = b.node_xy.is_some().then(|| nodes.next()).flatten();
    let interior = held.map(|cells| Interior {
        cells,
        nodes: nodes.next().expect("the interior's nodes gathered"),
    });
    Ok(Some(State {
        flow,
        phi,
        b: BField {
            xx,
            xy,
            yy,
            node_xy,
            interior,
        },
        map: state.map.clone(),
        ..*state
    }))
}

/// The velocity that carries phi (`solid.interface_velocity`): the flow itself, or built from it
/// (on a slab, from the whole grid's streamfunction `stream`).
fn phi_carrier<'f>(
    scene: &Scene,
    grid: &MacGrid,
    flow: &'f Flow,
    solid: &Array2<f64>,
    stream: Option<&Streamfunction>,
) -> Cow<'f, Flow> {
    match (scene.solid.interface_velocity, stream) {
        (InterfaceVelocity::Solid, None) => {
            Cow::Owned(interface::interface_velocity(grid, flow, solid))
        }
        (InterfaceVelocity::Solid, Some(stream)) => Cow::Owned(interface::interface_velocity_from(
            grid, flow, solid, stream,
        )),
        (InterfaceVelocity::Mixture, _) => Cow::Borrowed(flow),
    }
}

/// B and phi carried over one (sub-)step by `flow` (B stretched and advected, phi advected by
/// `carrier`), and with `extend` the band's B extended from the solid. The extension is run
/// once per flow step, after its last sub-step: run after each of 16 sub-steps it let B's
/// smallest eigenvalue in the soft channel at beta = 3 fall from 0.09 to 0.006 in six steps.
#[allow(clippy::too_many_arguments)]
fn carry(
    scene: &Scene,
    grid: &MacGrid,
    flow: &Flow,
    carrier: &Flow,
    b: &BField,
    phi: &Array2<f64>,
    solid: &Array2<f64>,
    dt: f64,
    x_first: bool,
    extend: bool,
) -> (Array2<f64>, BField) {
    let mut b = b.clone();
    transport::advance_b(grid, flow, &mut b, solid, dt, scene.solid.b_reset_below);
    let mut phi = phi.clone();
    transport::advect_phi(grid, carrier, &mut phi, dt, 2.0, x_first);
    if extend && scene.solid.band == BandTreatment::Extrapolate {
        let new_solid = phi.mapv(|p| 1.0 - p);
        transport::extrapolate_band(grid, &mut b, &new_solid, scene.solid.b_reset_below, 3);
    }
    (phi, b)
}

/// How a step's transport is cut into sub-steps.
#[derive(Debug, Clone, Copy)]
struct Substeps {
    /// At most this many per step (`time.transport_substeps`); 1 carries B and phi in one go.
    most: usize,
    /// The interface's Courant number per sub-step (a trace's is 1).
    courant: f64,
    /// With sub-steps: the solid shape's Courant number per flow step (`time.shape_cfl`).
    shape_courant: f64,
}

/// The next sub-step out of `left` of the step: the rest cut into equal parts that keep
/// `speeds` within the transport's bound, and whether it is the last.
fn next_substep(left: f64, speeds: &Speeds, h: f64, cuts: Substeps) -> (f64, bool) {
    let parts = (left / motion_limit(speeds, h, cuts.courant)).ceil();
    if parts <= 1.0 {
        (left, true)
    } else {
        (left / parts, false)
    }
}

/// This rank's part of the grid for the updates that need no solve: the slab's window, with the
/// whole grid's streamfunction on its rows, or the whole grid; `flow` is the part's.
struct Part<'a> {
    grid: &'a MacGrid,
    window: Option<(&'a Decomposition, Streamfunction)>,
    flow: &'a Flow,
}

impl<'a> Part<'a> {
    /// Collective on a slab.
    fn new(grid: &'a MacGrid, slab: Option<&'a Decomposition>, flow: &'a Flow) -> Result<Self> {
        let window = match slab {
            Some(d) => Some((d, d.stream(flow)?)),
            None => None,
        };
        Ok(Part { grid, window, flow })
    }

    /// The grid the part's fields live on.
    fn grid(&self) -> &MacGrid {
        self.window
            .as_ref()
            .map_or(self.grid, |(d, ..)| &d.slab.grid)
    }

    /// The flow on the part.
    fn flow(&self) -> &Flow {
        self.flow
    }

    /// The velocity that carries phi on the part, for its solid fraction `solid`.
    fn carrier<'s>(&'s self, scene: &Scene, solid: &Array2<f64>) -> Cow<'s, Flow> {
        let stream = self.window.as_ref().map(|(_, st)| st);
        phi_carrier(scene, self.grid(), self.flow(), solid, stream)
    }

    /// The speeds of `carrier` on this rank's own rows, the largest over the ranks on a slab
    /// (collective).
    fn speeds(&self, carrier: &Flow, solid: &Array2<f64>) -> Result<Speeds> {
        speeds_over_ranks(
            self.grid,
            self.window.as_ref().map(|(d, _)| *d),
            carrier,
            solid,
        )
    }

    /// The part's phi and B with their halo rows from the ranks that own them (on a slab,
    /// collective; on the whole grid as they are).
    fn exchange(&self, mut phi: Array2<f64>, mut b: BField) -> Result<(Array2<f64>, BField)> {
        if let Some((d, ..)) = &self.window {
            let mut cells = vec![&mut phi, &mut b.xx, &mut b.xy, &mut b.yy];
            let mut nodes: Vec<&mut Array2<f64>> = b.node_xy.iter_mut().collect();
            if let Some(h) = b.interior.as_mut() {
                cells.push(&mut h.cells);
                nodes.push(&mut h.nodes);
            }
            d.exchange(&mut cells, &mut nodes)?;
        }
        Ok((phi, b))
    }
}

/// B and phi carried over one step by `flow`, in sub-steps of the transport's bound when
/// `cuts.most` > 1 (the flow held): on this rank's slab (`phi`, `b` and the result its window),
/// the halo rows exchanged after each sub-step (collective), or on the whole grid. Also the
/// number of sub-steps.
#[allow(clippy::too_many_arguments)]
fn carry_shared(
    scene: &Scene,
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    b: &BField,
    phi: &Array2<f64>,
    dt: f64,
    x_first: bool,
    cuts: Substeps,
) -> Result<(Array2<f64>, BField, usize)> {
    let h = grid.dx.min(grid.dy);
    // The flow, its window and the whole grid's streamfunction are the same for every sub-step.
    let part = Part::new(grid, slab, flow)?;
    let (mut part_phi, mut part_b) = (Cow::Borrowed(phi), Cow::Borrowed(b));
    let (mut left, mut taken) = (dt, 0usize);
    loop {
        let solid = part_phi.mapv(|p| 1.0 - p);
        let carrier = part.carrier(scene, &solid);
        let (sub, last) = if cuts.most == 1 {
            (left, true)
        } else {
            next_substep(left, &part.speeds(&carrier, &solid)?, h, cuts)
        };
        let sweep_x = x_first == taken.is_multiple_of(2);
        let (p, bb) = carry(
            scene,
            part.grid(),
            part.flow(),
            &carrier,
            &part_b,
            &part_phi,
            &solid,
            sub,
            sweep_x,
            last,
        );
        taken += 1;
        left -= sub;
        let (p, bb) = part.exchange(p, bb)?;
        if last {
            return Ok((p, bb, taken));
        }
        (part_phi, part_b) = (Cow::Owned(p), Cow::Owned(bb));
        if taken >= 2 * cuts.most {
            return Err(Error::Usage(format!(
                "the transport needed more than {} sub-steps (time.transport_substeps = {}): \
                 the flow has sped up within the step",
                2 * cuts.most,
                cuts.most
            )));
        }
    }
}

/// Without inertia the elastic energy grows at most by the drive's work, Delta P L_y q per unit
/// time, less what viscosity dissipates. The transport's resets and band extrapolation move it by
/// a few per cent of itself per step either way (on a coarse soft cylinder 4% at any dt), so a
/// step fails only if it gains more than the work plus `ENERGY_JUMP` of the energy it started
/// with: energy the discretisation created at once. (At beta = 100 on the 8 x 9 bed at 34 cells
/// per D the energy doubled in one step once the smallest eigenvalue of B was below 1e-3, the
/// solid ring of 8 cells squeezed to a fraction of one; a healthy bed stores at most 0.9 of the
/// work.) `scale` bounds the round-off (the energy at the start plus G times the domain's area).
fn within_energy_budget(
    gain: f64,
    work: f64,
    before: f64,
    scale: f64,
    min_eig_b: f64,
) -> Result<()> {
    if gain > work + ENERGY_JUMP * before.abs() + 1e-9 * scale {
        return Err(Error::Usage(format!(
            "the elastic energy jumped by {gain:.3e} in the step, more than the drive's work \
             {work:.3e} (Delta P L_y q dt) plus {ENERGY_JUMP} of its {before:.3e}: the \
             discretisation created energy (smallest eigenvalue of B {min_eig_b:.2e})"
        )));
    }
    Ok(())
}

/// The share of the elastic energy a step may gain beyond the drive's work.
const ENERGY_JUMP: f64 = 0.1;

/// The speeds of the interface carried by `flow` (the velocity that carries phi, built from it),
/// for the next dt, over the solid fraction `solid`: on this rank's slab (`solid` its window's)
/// and then the largest over the ranks (collective), or on the whole grid.
fn interface_speeds(
    scene: &Scene,
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    solid: &Array2<f64>,
) -> Result<Speeds> {
    let part = Part::new(grid, slab, flow)?;
    part.speeds(&part.carrier(scene, solid), solid)
}

/// The speeds of the velocity `flow` over the solid fraction `solid` (on a slab, both the
/// window's, over the own rows; then the largest over the ranks, collective).
fn speeds_over_ranks(
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    solid: &Array2<f64>,
) -> Result<Speeds> {
    match slab {
        None => Ok(speeds(grid, flow, solid, 0..grid.ny)),
        Some(d) => {
            let sl = &d.slab;
            largest_over_ranks(speeds(&sl.grid, flow, solid, sl.own_in_window()))
        }
    }
}

/// Each speed's largest value over the ranks (collective).
fn largest_over_ranks(own: Speeds) -> Result<Speeds> {
    Ok(Speeds {
        body: crate::petsc::max_over_ranks(own.body)?,
        shape: crate::petsc::max_over_ranks(own.shape)?,
        interface: crate::petsc::max_over_ranks(own.interface)?,
        trace: crate::petsc::max_over_ranks(own.trace)?,
    })
}

/// The speeds that bound dt.
#[derive(Clone, Copy)]
struct Speeds {
    /// Largest speed on the faces between two solid-interior cells.
    body: f64,
    /// Largest face speed next to a cell with at least `SHAPE_SOLID` of solid.
    shape: f64,
    /// Largest face speed next to a cell with at least `transport::INTERFACE_SOLID` of solid.
    interface: f64,
    /// Largest face speed next to a cell with a trace of solid (`transport::COURANT_TRACE` up to
    /// `INTERFACE_SOLID`).
    trace: f64,
}

/// The speeds over the cell rows `rows`.
fn speeds(grid: &MacGrid, flow: &Flow, solid: &Array2<f64>, rows: Range<usize>) -> Speeds {
    let mut out = Speeds {
        body: 0.0,
        shape: 0.0,
        interface: 0.0,
        trace: 0.0,
    };
    for j in rows {
        for i in 0..grid.nx {
            let s = solid[[i, j]];
            if s <= transport::COURANT_TRACE {
                continue;
            }
            let vn = grid.north(j).map_or(0.0, |jn| flow.v[[i, jn]]);
            let (ue, uw, vs) = (flow.u[[grid.east(i), j]], flow.u[[i, j]], flow.v[[i, j]]);
            let face = ue.abs().max(uw.abs()).max(vs.abs()).max(vn.abs());
            if s >= SHAPE_SOLID {
                out.shape = out.shape.max(face);
            }
            if s >= transport::INTERFACE_SOLID {
                out.interface = out.interface.max(face);
            } else {
                out.trace = out.trace.max(face);
            }
            // The solid's own motion: the faces between two solid-interior cells. A centre
            // velocity of the outermost interior ring averages in a face on the band, which
            // carries the fluid's slip past the solid whether the solid moves or not.
            if s >= transport::INTERIOR {
                let east = grid.east(i);
                if solid[[east, j]] >= transport::INTERIOR {
                    out.body = out.body.max(ue.abs());
                }
                if let Some(jn) = grid
                    .north(j)
                    .filter(|&jn| solid[[i, jn]] >= transport::INTERIOR)
                {
                    out.body = out.body.max(flow.v[[i, jn]].abs());
                }
            }
        }
    }
    out
}

/// dt for which a face of speed `speed` carries `courant` cells.
fn courant_limit(speed: f64, h: f64, courant: f64) -> f64 {
    if speed > 0.0 {
        courant * h / speed
    } else {
        f64::INFINITY
    }
}

/// The largest dt for which the interface moves at most `courant` cells and a trace at most one:
/// the bound of one transport step.
fn motion_limit(speeds: &Speeds, h: f64, courant: f64) -> f64 {
    courant_limit(speeds.interface, h, courant).min(courant_limit(speeds.trace, h, 1.0))
}

/// The largest flow step: the transport's bound with one transport step per flow step, or with
/// `cuts.most` sub-steps, the solid's shape (`SHAPE_SOLID`) moving at most `cuts.shape_courant`
/// cells and the transport's bound `cuts.most` times over.
fn flow_limit(speeds: &Speeds, h: f64, cuts: Substeps) -> f64 {
    let one = motion_limit(speeds, h, cuts.courant);
    if cuts.most == 1 {
        one
    } else {
        courant_limit(speeds.shape, h, cuts.shape_courant).min(cuts.most as f64 * one)
    }
}

/// Adds (A_main - A_mu) u^n, the explicit half of the elastic viscosity (and, with inertia, the
/// old-time mass term), to the forces `f` (whole-grid fields), on the velocity rows this rank
/// holds: `main` and `a_mu` are this rank's rows of the explicit operator and of the fluid's
/// alone (None: nothing to take off), from global row `first_row`, and only those rows of the
/// right-hand side are read. `flow` holds
/// the cell rows from `first_cell` on (the whole grid, or a slab's window, which holds every row
/// the rank's rows reach).
fn add_explicit_viscosity(
    main: &SparseRows,
    a_mu: Option<&SparseRows>,
    first_row: usize,
    lay: &Layout,
    flow: &Flow,
    first_cell: usize,
    f: (&mut Array2<f64>, &mut Array2<f64>),
) {
    if let Some(a_mu) = a_mu {
        assert_eq!(
            main.rows(),
            a_mu.rows(),
            "both operators hold the same rows"
        );
    }
    let (nx, rows) = flow.u.dim();
    // x = (u, v, p = 0) of the flow's cells, the unknowns from those of cell row `first_cell` on.
    let mut x = Vec::with_capacity(3 * nx * rows);
    for j in 0..rows {
        for i in 0..nx {
            x.extend([flow.u[[i, j]], flow.v[[i, j]], 0.0]);
        }
    }
    let offset = lay.u(0, first_cell);
    let main_u = main.mul_window(&x, offset);
    let fluid_u = a_mu.map_or_else(|| vec![0.0; main_u.len()], |a| a.mul_window(&x, offset));
    let held = first_row..first_row + main.rows();
    let (fu, fv) = f;
    for j in first_cell..first_cell + rows {
        for i in 0..nx {
            for (row, force) in [(lay.u(i, j), &mut *fu), (lay.v(i, j), &mut *fv)] {
                if held.contains(&row) {
                    let k = row - first_row;
                    force[[i, j]] += main_u[k] - fluid_u[k];
                }
            }
        }
    }
}

/// `now + ratio (now - before)`: the flow one step of `ratio` times the last step's length ahead.
fn extrapolate(now: &Flow, before: &Flow, ratio: f64) -> Flow {
    let ahead = |a: &Array2<f64>, b: &Array2<f64>| a + &((a - b) * ratio);
    Flow {
        u: ahead(&now.u, &before.u),
        v: ahead(&now.v, &before.v),
        p: ahead(&now.p, &before.p),
    }
}

/// The quantities of the steady test after a step: q now and at the ends of the two windows
/// before, and the solid interior's speed against the mean interstitial speed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Steadiness {
    q: f64,
    /// q one window ago.
    q1: f64,
    /// q two windows ago.
    q2: f64,
    body_speed: f64,
    interstitial: f64,
    /// Cells and nodes that crossed the solid interior's level in the steps of the last window.
    interior_changes: usize,
}

impl Steadiness {
    /// From the history up to and including the last step (None before two windows): the q of
    /// the last rows at or before one and two windows back.
    fn of(history: &[HistoryRow], window: f64, porosity: f64) -> Option<Self> {
        let last = history.last()?;
        if last.t < 2.0 * window {
            return None;
        }
        let q = last.darcy_flux;
        Some(Steadiness {
            q,
            q1: flux_at(history, last.t - window)?,
            q2: flux_at(history, last.t - 2.0 * window)?,
            body_speed: last.max_solid_speed,
            interstitial: q.abs() / porosity.max(1e-12),
            interior_changes: history
                .iter()
                .rev()
                .take_while(|r| r.t > last.t - window + 1e-12)
                .map(|r| r.interior_changes)
                .sum(),
        })
    }

    /// The relative changes of q over the last window and the one before it.
    fn changes(&self) -> (f64, f64) {
        let scale = self.q.abs().max(f64::MIN_POSITIVE);
        (
            (self.q - self.q1).abs() / scale,
            (self.q1 - self.q2).abs() / scale,
        )
    }

    fn solid_speed_ratio(&self) -> f64 {
        self.body_speed / self.interstitial.max(f64::MIN_POSITIVE)
    }

    fn q_steady(&self, tol: f64) -> bool {
        let tol = tol * self.q.abs().max(f64::MIN_POSITIVE);
        (self.q - self.q1).abs() <= tol && (self.q1 - self.q2).abs() <= tol
    }

    fn solid_at_rest(&self, tol: f64) -> bool {
        self.body_speed <= tol * self.interstitial.max(f64::MIN_POSITIVE)
    }

    fn steady(&self, tol: f64) -> bool {
        self.q_steady(tol) && self.solid_at_rest(tol)
    }

    /// Each test's measure and whether it is met, in words.
    fn describe(&self, tol: f64) -> String {
        let met = |ok: bool| if ok { "met" } else { "not met" };
        let (recent, older) = self.changes();
        format!(
            "q changed by {recent:.2e} over the last 2 mu/G and {older:.2e} over the 2 before \
             (steady_tol {tol:e}: {}), the solid interior's fastest face moves at {:.2e} of the \
             interstitial speed (at most {tol:e}: {}); {} cells and nodes joined or left the \
             solid interior over the last 2 mu/G",
            met(self.q_steady(tol)),
            self.solid_speed_ratio(),
            met(self.solid_at_rest(tol)),
            self.interior_changes,
        )
    }
}

/// q of the last row at or before time t (None if every row is later).
fn flux_at(rows: &[HistoryRow], t: f64) -> Option<f64> {
    rows.iter()
        .rev()
        .find(|r| r.t <= t + 1e-12)
        .map(|r| r.darcy_flux)
}

/// The relative change of q over the last `window` of the history (None if it is shorter).
fn last_window_change(history: &[HistoryRow], window: f64) -> Option<f64> {
    let (last, earlier) = history.split_last()?;
    window_change(earlier, last, window)
}

/// The largest automatic step after the step of `last` (the rows `earlier` before it):
/// `dt_settled` once q has changed by less than `SETTLED_CHANGE` over the last `window`, else
/// `dt_max`.
fn step_cap(
    earlier: &[HistoryRow],
    last: &HistoryRow,
    window: f64,
    dt_max: f64,
    dt_settled: f64,
) -> f64 {
    match window_change(earlier, last, window) {
        Some(c) if c < SETTLED_CHANGE => dt_settled,
        _ => dt_max,
    }
}

/// The relative change of q from the rows `earlier` to `last` over the last `window` (None if
/// they span less).
fn window_change(earlier: &[HistoryRow], last: &HistoryRow, window: f64) -> Option<f64> {
    let then = flux_at(earlier, last.t - window)?;
    Some((last.darcy_flux - then).abs() / last.darcy_flux.abs().max(f64::MIN_POSITIVE))
}

/// Runs from rest, or from `resume`: a checkpointed state and the history up to it.
pub fn run(
    scene: &Scene,
    session: &Session,
    setup: &SolverSetup,
    observer: &mut dyn Observer,
    resume: Option<(State, Vec<HistoryRow>)>,
) -> Result<SoftSolution> {
    let start = Instant::now();
    let model = scene
        .solid
        .constitutive()
        .ok_or_else(|| Error::Usage("the stepper needs a soft solid model".into()))?;
    let g_mod = model.shear_modulus();
    let mu = scene.fluid.viscosity;
    let grid = scene.grid();
    let lay = Layout::new(&grid);
    // No cores where the tether alone holds the cylinders (core_radius_fraction = 0).
    let cores: Vec<Cylinder> = scene
        .cylinders
        .iter()
        .filter(|_| scene.solid.core_radius_fraction > 0.0)
        .map(|c| Cylinder {
            radius: c.radius * scene.solid.core_radius_fraction,
            ..*c
        })
        .collect();
    let bodies = RigidBodies::new(&grid, &cores).with_near_faces_fixed(CORE_THETA_FIXED);
    let relax = mu / g_mod;
    let max_time = scene.time.max_time.at(relax);
    let dt_max = match scene.time.dt {
        TimeStep::Fixed(dt) => dt,
        TimeStep::Auto => scene.time.dt_max.at(relax),
    };
    let dt_settled = match (scene.time.dt, scene.time.dt_max_settled) {
        (TimeStep::Auto, Some(m)) => m.at(relax),
        _ => dt_max,
    };
    let h = grid.dx.min(grid.dy);
    let area = grid.dx * grid.dy;
    let body_force = [scene.drive.pressure_drop / scene.domain.length, 0.0];
    // The reference map is carried in one step, which its transport's bound then limits.
    let courant = match scene.time.dt {
        TimeStep::Auto => scene.time.cfl,
        TimeStep::Fixed(_) => 0.45,
    };
    let cuts = Substeps {
        most: match scene.solid.band {
            BandTreatment::ReferenceMap => 1,
            _ => scene.time.transport_substeps,
        },
        courant,
        shape_courant: scene.time.shape_cfl.unwrap_or(courant),
    };

    // A_mu: the viscous operator of the fluid alone, for the explicit half of the stabilisation.
    let op = Operator {
        grid: &grid,
        part: stokes::partition(session, &grid)?,
        bodies: &bodies,
        body_force,
        mu,
        form: std::cell::Cell::new(None),
    };
    // Only its rows are kept: the rest of the system (a whole right-hand side) is not read.
    let fluid = grid.filled(mu);
    let a_mu = op
        .assemble(
            Coefficients {
                viscosity: &fluid,
                mass: 0.0,
                drag: None,
                anisotropic: None,
            },
            None,
            None,
            false,
        )
        .system
        .matrix;
    // With several ranks, each holds the flow, B and phi on its own rows of the Stokes system and
    // a halo, exchanged after each solve and transport sub-step (src/physics/slab.rs); the
    // reference map is carried whole.
    let slab = if scene.solid.band == BandTreatment::ReferenceMap {
        None
    } else {
        Slab::new(
            &grid,
            stokes::cell_rows_of_ranks(&grid)?,
            crate::petsc::rank(),
        )
        .map(Decomposition::new)
    };

    let rest = refmap::Bodies {
        cylinders: &scene.cylinders,
        layers: &scene.layers,
        core_radius_fraction: scene.solid.core_radius_fraction,
    };
    let map0 = (scene.solid.band == BandTreatment::ReferenceMap)
        .then(|| ReferenceMap::at_rest(&grid, &rest));
    let phi0 = match &map0 {
        Some(m) => m.solid_fraction(&grid, &rest).mapv(|s| 1.0 - s),
        None => bodies_fraction(&grid, &scene.cylinders, &scene.layers).mapv(|s| 1.0 - s),
    };
    let fresh = State {
        t: 0.0,
        step: 0,
        dt: if scene.time.dt == TimeStep::Auto {
            0.1 * relax
        } else {
            dt_max
        },
        flow: Flow {
            u: grid.zeros(),
            v: grid.zeros(),
            p: grid.zeros(),
        },
        phi: phi0,
        b: match map0 {
            Some(_) => BField::identity_centred(&grid),
            None => BField::identity(&grid),
        },
        map: map0,
    };
    let (mut state, resumed_history) = match resume {
        Some((s, h)) => {
            if (s.phi.dim(), s.b.xx.dim()) != ((grid.nx, grid.ny), (grid.nx, grid.ny)) {
                return Err(Error::Usage(format!(
                    "the checkpoint's grid {:?} is not the scene's {} x {}",
                    s.phi.dim(),
                    grid.nx,
                    grid.ny
                )));
            }
            if (scene.solid.band == BandTreatment::ReferenceMap) != s.map.is_some() {
                return Err(Error::Usage(
                    "the checkpoint's solid.band does not match the scene's (the reference map is either in both or in neither)".into(),
                ));
            }
            (s, h)
        }
        None => (fresh, Vec::new()),
    };
    if state.map.is_none() {
        // A checkpoint from before the shear moved to the nodes.
        state.b.stagger(&grid);
    }
    // On a slab the flow, phi and B are held as the window's rows from here on.
    if let Some(d) = &slab {
        state.flow = d.slab.flow(&state.flow);
        state.phi = d.slab.cells(&state.phi);
        state.b = d.slab.b(&state.b);
    }
    let slab = slab.as_ref();
    let mut solver: Option<SaddlePointSolver> = None;
    let earlier_wall = resumed_history.last().map_or(0.0, |r| r.wall_seconds);
    let earlier_its: usize = resumed_history.iter().map(|r| r.ksp_iterations).sum();
    let mut history: Vec<HistoryRow> = resumed_history;
    let mut last_report = None;
    let (mut retries, mut total_its, mut steps_retaken) = (0usize, 0usize, 0usize);
    let mut timings = StepTimings::default();
    let window = 2.0 * relax;
    // The flow before the last step and that step's length: the next solve starts from the linear
    // extrapolation in time of the last two solutions.
    let mut previous: Option<(f64, Flow)> = None;
    let mut darcy_wanted = session
        .options()
        .flag(&format!("-{}{DARCY_OPTION}", setup.prefix))?;
    let mut steadiness: Option<Steadiness> = None;
    let (stop, reason) = loop {
        // The options may ask for the Darcy part while a later options file replaced the
        // composite Schur preconditioner that takes it: then it is left out, once and loudly.
        if darcy_wanted && solver.as_ref().is_some_and(|s| !s.takes_darcy) {
            darcy_wanted = false;
            if crate::petsc::rank() == 0 {
                eprintln!(
                    "warning: -{}{DARCY_OPTION} is set, but the Schur preconditioner is not composite \
                     with two parts (-{}fieldsplit_p_pc_type composite): the Darcy part is not used",
                    setup.prefix, setup.prefix
                );
            }
        }
        let darcy = darcy_wanted
            .then(|| operator_permeability(&history, scene, &cores))
            .flatten();
        if scene.time.max_steps > 0 && state.step >= scene.time.max_steps {
            break (
                Stop::MaxSteps,
                format!(
                    "not steady: reached time.max_steps = {}",
                    scene.time.max_steps
                ),
            );
        }
        if state.t >= max_time * (1.0 - 1e-12) {
            break (
                Stop::MaxTime,
                format!(
                    "not steady: reached time.max_time = {} (t = {max_time:.6e})",
                    scene.time.max_time
                ),
            );
        }
        // The state is left as it is until a step has passed every check, so a retry starts
        // from it again without a copy.
        let first_dt = state.dt;
        let (energy_before, q_before) = match history.last() {
            Some(r) => (r.elastic_energy, r.darcy_flux),
            None => {
                let solid = state.phi.mapv(|p| 1.0 - p);
                (b_diagnostics(&state.b, &solid, &model, area, slab)?.3, 0.0)
            }
        };
        let (mut attempt, mut retaken) = (0, 0);
        let (report, measures, diagnostics, body_speed, by_motion, surface) = loop {
            let dt = state.dt.min(max_time - state.t);
            let guess = previous
                .as_ref()
                .map(|(dt0, f0): &(f64, Flow)| extrapolate(&state.flow, f0, dt / dt0));
            match advance(
                scene,
                &op,
                &lay,
                &model,
                &a_mu,
                &mut solver,
                session,
                setup,
                &state,
                dt,
                g_mod,
                &rest,
                guess.as_ref(),
                darcy,
                slab,
                cuts,
            )
            .and_then(|(next, r)| {
                let measures = step_measures(&grid, &next.flow, &next.phi, slab)?;
                let solid = next.phi.mapv(|p| 1.0 - p);
                let diagnostics = b_diagnostics(&next.b, &solid, &model, area, slab)?;
                if !scene.fluid.inertia {
                    let q = measures.darcy_flux.abs().max(q_before.abs());
                    let work = scene.drive.pressure_drop * scene.domain.height * q * dt;
                    let scale =
                        energy_before.abs() + g_mod * scene.domain.length * scene.domain.height;
                    within_energy_budget(
                        diagnostics.3 - energy_before,
                        work,
                        energy_before,
                        scale,
                        diagnostics.0,
                    )?;
                }
                Ok((next, (r, measures, solid, diagnostics)))
            }) {
                Ok((next, (r, measures, solid, diagnostics))) => {
                    let t_speeds = Instant::now();
                    let mixture = speeds_over_ranks(&grid, slab, &next.flow, &solid)?;
                    // The interface moves with the velocity that carries phi (the map's: the
                    // mixture's).
                    let moving = match (&next.map, scene.solid.interface_velocity) {
                        (None, InterfaceVelocity::Solid) => {
                            interface_speeds(scene, &grid, slab, &next.flow, &solid)?
                        }
                        _ => mixture,
                    };
                    timings.output += t_speeds.elapsed().as_secs_f64();
                    let bound = flow_limit(&moving, h, cuts);
                    if dt > RETAKE * bound && retaken < MAX_RETAKES {
                        // The attempt's work still counts in the timings and iterations.
                        timings.add(&r.1);
                        total_its += r.0.iterations;
                        retaken += 1;
                        steps_retaken += 1;
                        state.dt = bound;
                        continue;
                    }
                    let before = std::mem::replace(&mut state.flow, next.flow);
                    (state.phi, state.b, state.map) = (next.phi, next.b, next.map);
                    // Not across the first step: the start from rest is no straight line.
                    previous = (state.step > 0).then_some((dt, before));
                    state.t += dt;
                    state.step += 1;
                    // Of the new state, with the solid fraction the step's checks used.
                    let surface = surface_over_ranks(&grid, &state.b, &solid, slab)?;
                    break (r, measures, diagnostics, mixture.body, bound, surface);
                }
                // A step that keeps failing at ever smaller dt is not an accuracy problem.
                Err(e) if attempt < 4 && dt / 4.0 >= MIN_DT_FRACTION * dt_max => {
                    attempt += 1;
                    retries += 1;
                    if crate::petsc::rank() == 0 {
                        eprintln!("warning: step {} (t = {:.4e}, dt = {:.3e}) failed: {e}; retrying with dt / 4", state.step + 1, state.t, dt);
                    }
                    state.dt = dt / 4.0;
                }
                Err(e) => {
                    state.dt = first_dt;
                    let whole = handed_out(&state, slab)?;
                    observer.failed(&whole, &grid)?;
                    let why = if attempt < 4 {
                        format!("dt = {dt:.3e} is already below {MIN_DT_FRACTION:e} of its largest value")
                    } else {
                        format!("after {attempt} retries with smaller steps")
                    };
                    let solid = whole.phi.mapv(|p| 1.0 - p);
                    let surface = surface::surface_stretch(&grid, &whole.b, &solid);
                    let note = surface
                        .creasing_note()
                        .map_or(String::new(), |n| format!("; {n}"));
                    return Err(Error::Usage(format!(
                        "the run stopped at step {} (t = {:.4e}), {why}: {e}{note}",
                        state.step, state.t
                    )));
                }
            }
        };
        timings.add(&report.1);
        total_its += report.0.iterations;
        let t_out = Instant::now();
        let (min_eig, dmin, dmax, energy) = diagnostics;
        let row = HistoryRow {
            step: state.step,
            t: state.t,
            dt: state.dt,
            darcy_flux: measures.darcy_flux,
            max_solid_speed: body_speed,
            min_eig_b: min_eig,
            det_b_min: dmin,
            det_b_max: dmax,
            elastic_energy: energy,
            ksp_iterations: report.0.iterations,
            transport_substeps: report.2,
            wall_seconds: earlier_wall + start.elapsed().as_secs_f64(),
            interior_changes: report.3,
            min_surface_stretch: surface.min,
        };
        // Next dt (bound by this step's flow), before the observer sees the state, so that a
        // checkpoint carries it.
        if scene.time.dt == TimeStep::Auto {
            let cap = step_cap(&history, &row, window, dt_max, dt_settled);
            state.dt = cap.min(by_motion).min(1.5 * state.dt);
        } else {
            state.dt = dt_max
                .min(by_motion)
                .min(if attempt > 0 { state.dt * 2.0 } else { dt_max });
        }
        // Gathered to rank 0 alone, which writes.
        let wanted = match (observer.wants_state(row.step), slab) {
            (false, _) => None,
            (true, None) => Some(Cow::Borrowed(&state)),
            (true, Some(d)) => whole_state_on_root(&state, d)?.map(Cow::Owned),
        };
        observer.step(&row, wanted.as_deref(), &grid, max_time)?;
        drop(wanted);
        timings.output += t_out.elapsed().as_secs_f64();
        history.push(row);
        last_report = Some(report.0);
        if observer.interrupted()? {
            observer.failed(&*handed_out(&state, slab)?, &grid)?;
            return Err(Error::Usage(format!(
                "interrupted at step {} (t = {:.4e}); restart with --restart",
                state.step, state.t
            )));
        }

        // Steady over two consecutive windows, with the solid at rest.
        steadiness = Steadiness::of(&history, window, measures.porosity);
        if steadiness.is_some_and(|st| st.steady(scene.time.steady_tol)) {
            break (
                Stop::Steady,
                format!(
                    "steady: q changed by less than {} over two windows of 2 mu/G = {window:.4e}",
                    scene.time.steady_tol
                ),
            );
        }
        if measures.darcy_flux == 0.0 && body_speed == 0.0 && state.t >= 2.0 * window {
            break (Stop::Steady, "steady: no flow and the solid at rest".into());
        }
    };
    // A run that ran out of time says how far it is from each of the steady tests.
    let reason = match (&steadiness, stop) {
        (Some(st), Stop::MaxTime | Stop::MaxSteps) => {
            format!("{reason}; {}", st.describe(scene.time.steady_tol))
        }
        _ => reason,
    };
    let q_change = last_window_change(&history, window);
    let solid_speed_ratio = steadiness.as_ref().map(Steadiness::solid_speed_ratio);
    // The solver, the operator's rows and the last flow go before the state is gathered whole.
    let preconditioner_setups = solver.as_ref().map_or(0, |s| s.setups);
    drop((solver, a_mu, previous));
    let state = match slab {
        Some(d) => whole_state(&state, d)?,
        None => state,
    };
    let solid = state.phi.mapv(|p| 1.0 - p);
    let (min_eig, dmin, dmax, _) =
        b_diagnostics(&state.b, &solid, &model, grid.dx * grid.dy, None)?;
    let surface = surface::surface_stretch(&grid, &state.b, &solid);
    // A run that did not settle says when its surface is past the creasing threshold.
    let reason = match (stop, surface.creasing_note()) {
        (Stop::MaxTime, Some(note)) => format!("{reason}; {note}"),
        _ => reason,
    };
    let measures = analysis::measure(&grid, &state.flow, &state.phi);
    let permeability = analysis::permeability(
        measures.darcy_flux,
        mu,
        scene.domain.length,
        scene.drive.pressure_drop,
    );
    Ok(SoftSolution {
        grid,
        state,
        stop,
        reason,
        measures,
        permeability,
        history,
        last_report,
        shear_modulus: g_mod,
        min_eig_b: min_eig,
        max_det_b_error: (dmax - 1.0).abs().max((1.0 - dmin).abs()),
        retries,
        steps_retaken,
        surface,
        q_change,
        solid_speed_ratio,
        wall_seconds: start.elapsed().as_secs_f64(),
        earlier_wall_seconds: earlier_wall,
        timings,
        total_ksp_iterations: earlier_its + total_its,
        preconditioner_setups,
    })
}

/// The Stokes-type operator of a soft scene: grid, rigid cores and drive fixed, coefficients per step;
/// assembled for this rank's rows.
struct Operator<'a> {
    grid: &'a MacGrid,
    part: Partition,
    bodies: &'a RigidBodies<'a>,
    body_force: [f64; 2],
    mu: f64,
    /// The viscous form every rank assembles this step (None: from the viscosity, which is then
    /// whole); set by the step.
    form: std::cell::Cell<Option<ViscousForm>>,
}

impl Operator<'_> {
    /// The step's problem: this scene's cores and drive with the given coefficients and forces.
    fn problem<'p>(
        &'p self,
        coef: Coefficients<'p>,
        fu: Option<&'p Array2<f64>>,
        fv: Option<&'p Array2<f64>>,
    ) -> stokes::StokesProblem<'p> {
        let pb =
            self.bodies
                .stokes_problem(coef.viscosity, coef.mass, self.body_force, fu, fv, self.mu);
        stokes::StokesProblem {
            form: self.form.get(),
            penalty_u: coef.drag.map(|d| d.0),
            penalty_v: coef.drag.map(|d| d.1),
            anisotropic: coef.anisotropic,
            ..pb
        }
    }

    fn assemble(
        &self,
        coef: Coefficients,
        fu: Option<&Array2<f64>>,
        fv: Option<&Array2<f64>>,
        with_pc: bool,
    ) -> stokes::AssembledStokes {
        stokes::assemble_part(&self.problem(coef, fu, fv), with_pc, &self.part)
    }

    /// Puts the right-hand side of the forces `fu`, `fv` into `system` (assembled with the same
    /// viscosity and mass).
    fn refill_right_hand_side(
        &self,
        coef: Coefficients,
        fu: &Array2<f64>,
        fv: &Array2<f64>,
        system: &mut SaddlePointSystem,
    ) {
        stokes::refill_right_hand_side(&self.problem(coef, Some(fu), Some(fv)), system);
    }

    /// This rank's rows of the preconditioner's matrix (`stokes::preconditioner_part`).
    fn preconditioner(&self, coef: Coefficients) -> Option<SparseRows> {
        stokes::preconditioner_part(&self.problem(coef, None, None), &self.part)
    }

    /// This rank's rows of the Darcy operator of permeability `permeability` (`stokes::darcy_part`).
    fn darcy(&self, coef: Coefficients, permeability: f64) -> SparseRows {
        stokes::darcy_part(&self.problem(coef, None, None), &self.part, permeability)
    }
}

/// The step operator's coefficients: the viscosity at cell centres, rho / dt (0 without
/// inertia), the drag at the x- and y-faces (the tether's, src/physics/tether.rs), and the
/// stress increment's anisotropic viscosity (`solid::stress_increment`).
#[derive(Clone, Copy)]
struct Coefficients<'a> {
    viscosity: &'a Array2<f64>,
    mass: f64,
    drag: Option<(&'a Array2<f64>, &'a Array2<f64>)>,
    anisotropic: Option<stokes::Anisotropic<'a>>,
}

/// The options-database flag that gives the Schur preconditioner's second part a Darcy operator.
pub const DARCY_OPTION: &str = "softbed_schur_darcy";

/// The permeability of the step operator, for the Darcy part of the Schur preconditioner: the
/// first step starts from rest with B = I, so its solve is the operator's response to the drive
/// alone, and k = mu q L / Delta P. Before that step (or without a drive), the Kozeny-Carman
/// estimate of the rigid cores `cores`, which the soft solid, at a viscosity near the fluid's on
/// that step, does not obstruct: k = d^2 e^3 / (180 (1 - e)^2), d the cores' mean diameter, e the
/// area they leave (on the soft 8 x 9 bed 31 h^2 at 34 cells per D, against 27 h^2 measured).
/// None without cores.
fn operator_permeability(history: &[HistoryRow], scene: &Scene, cores: &[Cylinder]) -> Option<f64> {
    let valid = |k: &f64| k.is_finite() && *k > 0.0;
    let measured = history.first().filter(|r| r.step == 1).map(|first| {
        scene.fluid.viscosity * first.darcy_flux * scene.domain.length / scene.drive.pressure_drop
    });
    measured.filter(valid).or_else(|| {
        let n = cores.len() as f64;
        let area: f64 = cores
            .iter()
            .map(|c| std::f64::consts::PI * c.radius * c.radius)
            .sum();
        let d = 2.0 * cores.iter().map(|c| c.radius).sum::<f64>() / n;
        let e = 1.0 - area / (scene.domain.length * scene.domain.height);
        Some(d * d * e.powi(3) / (180.0 * (1.0 - e).powi(2))).filter(valid)
    })
}

/// The step operator's viscosity: the fluid's plus, where there is solid, the elastic viscosity
/// s G dt lambda_max(B) of the stabilisation (added implicitly, its explicit half on the right).
fn step_viscosity(
    grid: &MacGrid,
    solid: &Array2<f64>,
    b: &BField,
    mu: f64,
    g_mod: f64,
    dt: f64,
) -> Array2<f64> {
    let mut viscosity = grid.filled(mu);
    for ((i, j), v) in viscosity.indexed_iter_mut() {
        let s = solid[[i, j]];
        if s > 0.0 {
            *v += s * g_mod * dt * b.at(i, j).eigenvalues().1.max(1.0);
        }
    }
    viscosity
}

/// One step of length dt from `state`: the new time level's fields (the state itself is not changed).
#[allow(clippy::too_many_arguments)]
fn advance<'s>(
    scene: &Scene,
    op: &Operator,
    lay: &Layout,
    model: &Constitutive,
    a_mu: &SparseRows,
    solver: &mut Option<SaddlePointSolver<'s>>,
    session: &'s Session,
    setup: &SolverSetup,
    state: &State,
    dt: f64,
    g_mod: f64,
    rest: &refmap::Bodies,
    guess: Option<&Flow>,
    darcy: Option<f64>,
    slab: Option<&Decomposition>,
    cuts: Substeps,
) -> Result<(Fields, (SolveReport, StepTimings, usize, usize))> {
    let mut times = StepTimings::default();
    let mut substeps = 1;
    let t = Instant::now();
    let (grid, mu) = (op.grid, scene.fluid.viscosity);
    let solid = state.phi.mapv(|p| 1.0 - p);
    // The elastic force, the step's viscosity and (linearised) the stress increment's
    // anisotropic viscosity, on this rank's slab (the assembly reads its own rows and the next
    // ones) or on the whole grid.
    let stress_step = scene.solid.stress_step;
    let own = |g: &MacGrid| {
        let (fu, fv) = elastic_force(g, model, &solid, &state.b);
        let (viscosity, increment) = match stress_step {
            StressStep::Stabilised => (step_viscosity(g, &solid, &state.b, mu, g_mod, dt), None),
            StressStep::Linearised => (
                g.filled(mu),
                Some(StressIncrement::new(g, &solid, &state.b, g_mod, dt)),
            ),
        };
        (fu, fv, viscosity, increment)
    };
    let (mut fu, mut fv, viscosity, increment) = match slab.map(|d| &d.slab) {
        None => own(grid),
        Some(sl) => {
            let (fu, fv, viscosity, increment) = own(&sl.grid);
            (
                sl.embed(&fu, 0.0),
                sl.embed(&fv, 0.0),
                sl.embed(&viscosity, mu),
                increment.map(|inc| {
                    let embed = |f: &AnisotropicFields| {
                        f.map(|a| sl.embed(a, 0.0), |a| sl.embed_nodes(a, 0.0))
                    };
                    StressIncrement {
                        whole: embed(&inc.whole),
                        band: embed(&inc.band),
                    }
                }),
            )
        }
    };
    // On a slab the viscosity is known near the rank's rows only (mu elsewhere): the full form
    // wherever any rank's window holds solid, so that every rank assembles the same operator (a
    // rank whose window held none took the Laplacian form and, without the preconditioner's
    // second matrix the others built, left them waiting).
    op.form.set(match slab {
        None => None,
        Some(_) => Some(
            if crate::petsc::any_rank(viscosity.iter().any(|&m| m != mu))? {
                ViscousForm::Full
            } else {
                ViscousForm::Laplacian
            },
        ),
    });
    let mass = if scene.fluid.inertia {
        scene.fluid.density / dt
    } else {
        0.0
    };
    // Right-hand side: body force and elastic force, plus (A_main - A_mu) u^n, which is the
    // explicit half of the elastic viscosity and, with inertia, the old-time mass term.
    // The tether's force and drag (taken implicitly: its drag's explicit half is taken out of the
    // right-hand side again below).
    let tether = match (&state.map, scene.solid.tether_stiffness) {
        (Some(map), kappa) if kappa > 0.0 => Some(Tether::new(grid, map, &solid, kappa, dt)),
        _ => None,
    };
    let coef = Coefficients {
        viscosity: &viscosity,
        mass,
        drag: tether.as_ref().map(|t| (&t.drag_u, &t.drag_v)),
        anisotropic: increment.as_ref().map(|inc| inc.whole.view()),
    };
    // The preconditioner's own matrices only when it is rebuilt (`-softbed_pc_lag`); for an
    // existing solver they are assembled after the operator's rows went to PETSc (below).
    let rebuild = solver.as_ref().is_none_or(|s| s.will_rebuild());
    let mut assembled = op.assemble(coef, None, None, solver.is_none());
    // The right-hand side is formed again below with the step's forces, and only a new solver
    // reads the null space: neither is kept through the explicit part's products.
    assembled.system.rhs = Vec::new();
    if solver.is_some() {
        assembled.system.null_space = None;
    }
    // The explicit half: (A_main - A_mu) u^n, stabilised; linearised, the mass term's old-time
    // half and the increment's band part (`StressIncrement`), an operator of their own.
    let first_cell = slab.map_or(0, |d| d.slab.window.start);
    let explicit = increment.as_ref().map(|inc| {
        let none = grid.zeros();
        let band = Coefficients {
            viscosity: &none,
            mass,
            drag: None,
            anisotropic: Some(inc.band.view()),
        };
        op.assemble(band, None, None, false).system.matrix
    });
    add_explicit_viscosity(
        explicit.as_ref().unwrap_or(&assembled.system.matrix),
        explicit.is_none().then_some(a_mu),
        assembled.system.first_row,
        lay,
        &state.flow,
        first_cell,
        (&mut fu, &mut fv),
    );
    drop(explicit);
    if let Some(t) = &tether {
        // f = -kappa s d^n, and (stabilised) the drag's product with u^n that the explicit part
        // added undone.
        let undo = f64::from(u8::from(stress_step == StressStep::Stabilised));
        for (f, force, drag, u) in [
            (&mut fu, &t.force_u, &t.drag_u, &state.flow.u),
            (&mut fv, &t.force_v, &t.drag_v, &state.flow.v),
        ] {
            ndarray::Zip::from(f)
                .and(force)
                .and(drag)
                .and(u)
                .for_each(|f, &g, &k, &u| *f += g - undo * k * u);
        }
    }
    op.refill_right_hand_side(coef, &fu, &fv, &mut assembled.system);
    assembled.system.darcy = darcy.filter(|_| rebuild).map(|k| op.darcy(coef, k));
    // The step's forces are in the system now; the memory goes back before the solve.
    drop((fu, fv, solid));
    times.assembly = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // Matrix creation (first step), or value transfer and then the preconditioner: PETSc holds
    // the operator's rows once they are transferred, so they (the largest thing this rank
    // assembled) are let go before the preconditioner's rows are assembled and the solve; of
    // the system only the right-hand side is read below.
    let mut pc_assembly = 0.0;
    let rhs = match solver.as_mut() {
        None => {
            *solver = Some(SaddlePointSolver::new(session, &assembled.system, setup)?);
            std::mem::take(&mut assembled.system).rhs
        }
        Some(s) => {
            s.set_matrix(&assembled.system)?;
            let SaddlePointSystem {
                rhs,
                schur_diagonal,
                darcy,
                ..
            } = std::mem::take(&mut assembled.system);
            let t_pc = Instant::now();
            let preconditioner = rebuild.then(|| op.preconditioner(coef)).flatten();
            pc_assembly = t_pc.elapsed().as_secs_f64();
            s.set_up(preconditioner.as_ref(), &schur_diagonal, darcy.as_ref())?;
            rhs
        }
    };
    drop((viscosity, increment, tether));
    let solver = solver.as_mut().expect("solver built above");
    // The preconditioner's rows count as assembly, not set-up.
    times.assembly += pc_assembly;
    times.setup = t.elapsed().as_secs_f64() - pc_assembly;
    let (guess, scale) = (guess.unwrap_or(&state.flow), assembled.pressure_scale);
    let guess = match slab {
        None => stokes::pack(grid, guess, scale),
        Some(d) => stokes::pack_rows(grid, guess, d.slab.own_in_window(), scale),
    };
    let t = Instant::now();
    // A rank's own rows are all a slab needs, and on one process they are the whole solution.
    let (x, report) = if slab.is_some() || crate::petsc::size() == 1 {
        solver.solve_own(&rhs, Some(&guess))?
    } else {
        solver.solve(&rhs, Some(&guess))?
    };
    drop((rhs, guess));
    times.solve = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let not_finite = x.iter().any(|v| !v.is_finite());
    let not_finite = match slab {
        None => not_finite,
        Some(_) => crate::petsc::any_rank(not_finite)?,
    };
    if not_finite {
        return Err(Error::Usage("the solution has NaN or Inf".into()));
    }
    let flow = match slab {
        None => stokes::unpack(grid, &x, &assembled),
        Some(d) => window_flow(grid, d, &x, &assembled)?,
    };
    drop(x);
    let (phi, b, new_solid, map) = if let Some(map) = &state.map {
        let mut map = map.clone();
        map.advance(grid, &flow, rest, dt);
        let new_solid = map.solid_fraction(grid, rest);
        let b = map
            .left_cauchy_green(grid, &new_solid)
            .map_err(Error::Usage)?;
        (new_solid.mapv(|s| 1.0 - s), b, new_solid, Some(map))
    } else {
        let (phi, b, taken) = carry_shared(
            scene,
            grid,
            slab,
            &flow,
            &state.b,
            &state.phi,
            dt,
            state.step.is_multiple_of(2),
            cuts,
        )?;
        substeps = taken;
        let new_solid = phi.mapv(|p| 1.0 - p);
        (phi, b, new_solid, None)
    };
    check_b(&b, &new_solid, scene.solid.b_reset_below, slab)?;
    let part = slab.map_or(grid, |d| &d.slab.grid);
    let before = transport::held_interior(part, &state.b, || state.phi.mapv(|p| 1.0 - p));
    let after = transport::held_interior(part, &b, || new_solid);
    let changes = interior_changes_over_ranks(grid, slab, &before, &after)?;
    times.transport = t.elapsed().as_secs_f64();
    Ok((
        Fields { flow, phi, b, map },
        (report, times, substeps, changes),
    ))
}

/// `transport::interior_changes` over the whole grid: each rank counts its own rows (the last
/// rank also the wall's row of nodes) of its window (collective).
fn interior_changes_over_ranks(
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    before: &Interior,
    after: &Interior,
) -> Result<usize> {
    let walls = grid.y_boundary == crate::grid::YBoundary::Walls;
    Ok(match slab {
        None => transport::interior_changes(before, after, 0..grid.ny, walls),
        Some(d) => {
            let sl = &d.slab;
            let top = walls && sl.own.end == sl.whole_rows();
            let own = transport::interior_changes(before, after, sl.own_in_window(), top);
            let mut n = [own as f64];
            crate::petsc::reduce_over_ranks(&mut n, crate::petsc::Reduce::Sum)?;
            n[0].round() as usize
        }
    })
}

/// The window's flow from this rank's rows `own` of the solution (collective), its pressure
/// with the mean over every rank's own free cells taken out, as [`stokes::unpack`] does.
fn window_flow(
    grid: &MacGrid,
    d: &Decomposition,
    own: &[f64],
    assembled: &stokes::AssembledStokes,
) -> Result<Flow> {
    let sl = &d.slab;
    let x = d.window_unknowns(own)?;
    let mut flow = stokes::unpack_window(grid, sl.window.clone(), &x, assembled);
    drop(x);
    let (sum, count) =
        stokes::free_pressure(grid, &flow, sl.window.start, sl.own_in_window(), assembled);
    let mut totals = [sum, count as f64];
    crate::petsc::reduce_over_ranks(&mut totals, Reduce::Sum)?;
    let mean = if totals[1] > 0.0 {
        totals[0] / totals[1]
    } else {
        0.0
    };
    stokes::shift_pressure(grid, &mut flow, sl.window.start, mean, assembled);
    Ok(flow)
}

/// Fails if B is not finite anywhere, or not positive definite where the solid fraction is at
/// least `reset_below`; on a slab over every rank's own rows, the same on every rank
/// (collective).
fn check_b(
    b: &BField,
    solid: &Array2<f64>,
    reset_below: f64,
    slab: Option<&Decomposition>,
) -> Result<()> {
    let (nx, ny) = solid.dim();
    let rows = slab.map_or(0..ny, |d| d.slab.own_in_window());
    let shift = slab.map_or(0, |d| d.slab.window.start);
    // The first bad cell, in the order of one process's scan, and whether B is not finite there.
    let mut first: Option<(usize, usize, bool)> = None;
    'scan: for i in 0..nx {
        for j in rows.clone() {
            let bij = b.at(i, j);
            let finite = bij.xx.is_finite() && bij.xy.is_finite() && bij.yy.is_finite();
            if !finite || (solid[[i, j]] >= reset_below && bij.eigenvalues().0 <= 0.0) {
                first = Some((i, j, !finite));
                break 'scan;
            }
        }
    }
    let describe = |i: usize, j: usize, not_finite: bool, b: Option<Sym2>| match (not_finite, b) {
        (true, _) => format!("B is not finite in cell ({i}, {j})"),
        (false, Some(bij)) => format!("B lost positive definiteness in cell ({i}, {j}): {bij:?}"),
        (false, None) => format!("B lost positive definiteness in cell ({i}, {j})"),
    };
    let Some(d) = slab else {
        return match first {
            Some((i, j, nf)) => Err(Error::Usage(describe(i, j, nf, Some(b.at(i, j))))),
            None => Ok(()),
        };
    };
    // The first over the ranks: the smallest of (i ny + j) 2 + not finite.
    let code = |(i, j, nf): (usize, usize, bool)| {
        (((i * d.slab.whole_rows() + j + shift) * 2) + usize::from(nf)) as f64
    };
    let mut smallest = [first.map_or(f64::INFINITY, code)];
    crate::petsc::reduce_over_ranks(&mut smallest, Reduce::Min)?;
    if !smallest[0].is_finite() {
        return Ok(());
    }
    let c = smallest[0] as usize;
    let (cell, nf) = (c / 2, c % 2 == 1);
    let (i, j) = (cell / d.slab.whole_rows(), cell % d.slab.whole_rows());
    let mine = first.is_some_and(|f| code(f) == smallest[0]);
    let values = mine.then(|| b.at(i, j - shift));
    Err(Error::Usage(describe(i, j, nf, values)))
}

/// A step's new fields, before the caller's checks take them into the state.
struct Fields {
    flow: Flow,
    phi: Array2<f64>,
    b: BField,
    map: Option<ReferenceMap>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{solid_fraction, Stagger};

    /// The soft 8 x 9 bed at 20 cells per D (160 x 180 cells) with its cylinders smeared over a
    /// cell and a divergence-free flow through and around them (from a streamfunction that is
    /// constant on the walls), B stretched where there is solid: a state with an interface
    /// everywhere the band's extension and phi's sweeps can reach a slab's edge.
    fn bed_state() -> (Scene, MacGrid, Flow, BField, Array2<f64>) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/bed_8x9.toml");
        let sets = vec!["lattice.cells_per_diameter=20".to_string()];
        let scene = crate::scene::load(Some(std::path::Path::new(path)), &sets)
            .unwrap()
            .scene;
        let grid = scene.grid();
        let solid = solid_fraction(&grid, &scene.cylinders, Stagger::Cell);
        let phi = solid.mapv(|s| 1.0 - s);
        let (lx, ly) = (grid.lx, grid.ly);
        let psi = |x: f64, y: f64| {
            let walls = (y * (ly - y) / (ly * ly)).powi(2);
            walls * (1.0 + 0.5 * (2.0 * std::f64::consts::PI * x / lx).sin() + 3.0 * y / ly)
        };
        let flow = Flow::from_streamfunction(&grid, psi);
        let mut b = BField::identity(&grid);
        for ((i, j), &s) in solid.indexed_iter() {
            let a = 1.0 + 0.2 * s * ((i + 2 * j) as f64 * 0.1).sin();
            b.xx[[i, j]] = a;
            b.yy[[i, j]] = 1.0 / a;
        }
        if let Some(node) = b.node_xy.as_mut() {
            for ((i, j), v) in node.indexed_iter_mut() {
                *v = 0.05 * ((3 * i + j) as f64 * 0.07).cos();
            }
        }
        b.sync_centres(&grid);
        (scene, grid, flow, b, phi)
    }

    /// A history row at time t with flux q and solid speed `speed`, the rest at rest values.
    fn history_row(t: f64, q: f64, speed: f64) -> HistoryRow {
        HistoryRow {
            step: 0,
            t,
            dt: 1.0,
            darcy_flux: q,
            max_solid_speed: speed,
            min_eig_b: 1.0,
            det_b_min: 1.0,
            det_b_max: 1.0,
            elastic_energy: 0.0,
            ksp_iterations: 1,
            transport_substeps: 1,
            wall_seconds: 0.0,
            interior_changes: 0,
            min_surface_stretch: None,
        }
    }

    #[test]
    fn longer_steps_only_once_q_has_settled_over_a_window() {
        let row = |t: f64, q: f64| history_row(t, q, 0.0);
        let earlier = [row(1.0, 1.10), row(2.0, 1.05), row(3.0, 1.02)];
        // q changed by 5% over the last window of 2: dt_max.
        assert_eq!(step_cap(&earlier, &row(4.0, 1.0), 2.0, 1.0, 2.0), 1.0);
        // By 0.5% over it: the settled cap.
        assert_eq!(step_cap(&earlier, &row(4.0, 1.055), 2.0, 1.0, 2.0), 2.0);
        // A history shorter than the window: dt_max.
        assert_eq!(step_cap(&earlier, &row(2.5, 1.05), 2.0, 1.0, 2.0), 1.0);
    }

    #[test]
    fn the_steady_test_reads_two_windows_and_the_solid_speed_and_says_which_fails() {
        let row = history_row;
        // Windows of 2; porosity 0.5, so the interstitial speed is 2 q = 2.
        let mut history = vec![
            row(1.0, 1.0003, 0.0),
            row(2.0, 1.0001, 0.0),
            row(3.0, 1.00005, 0.0),
        ];
        // t = 3 spans less than two windows.
        assert_eq!(Steadiness::of(&history, 2.0, 0.5), None);
        // At t = 4 no row is at or before t = 0.
        history.push(row(4.0, 1.0, 1e-4));
        assert_eq!(Steadiness::of(&history, 2.0, 0.5), None);
        history.insert(0, row(0.0, 1.0004, 0.0));
        // Crossings in the steps after t = 2 count (3 and 4), the one at t = 2 does not.
        for (k, n) in [(2, 5), (3, 1), (4, 2)] {
            history[k].interior_changes = n;
        }
        let st = Steadiness::of(&history, 2.0, 0.5).expect("two windows");
        assert_eq!(st.interior_changes, 3);
        // q at t = 4 and at the last rows at or before t = 2 and t = 0.
        assert_eq!((st.q, st.q1, st.q2), (1.0, 1.0001, 1.0004));
        let (recent, older) = st.changes();
        assert!((recent - 1e-4).abs() < 1e-12 && (older - 3e-4).abs() < 1e-12);
        assert!((st.solid_speed_ratio() - 5e-5).abs() < 1e-18);
        // The older window changed by 3e-4: q is not steady at 1e-4, the solid is at rest.
        assert!(!st.q_steady(1e-4) && st.solid_at_rest(1e-4) && !st.steady(1e-4));
        assert!(st.steady(4e-4));
        // A solid at 5e-5 of the interstitial speed is not at rest at 1e-5.
        assert!(!st.solid_at_rest(1e-5));
        assert_eq!(
            st.describe(1e-4),
            "q changed by 1.00e-4 over the last 2 mu/G and 3.00e-4 over the 2 before \
             (steady_tol 1e-4: not met), the solid interior's fastest face moves at 5.00e-5 of \
             the interstitial speed (at most 1e-4: met); 3 cells and nodes joined or left the \
             solid interior over the last 2 mu/G"
        );
    }

    #[test]
    fn a_step_may_store_the_drives_work_but_not_more() {
        // Up to the work plus a tenth of the energy at the start.
        assert!(within_energy_budget(1.9, 1.0, 10.0, 20.0, 0.5).is_ok());
        assert!(within_energy_budget(-3.0, 0.0, 10.0, 20.0, 0.5).is_ok());
        // Round-off of an energy that stays zero (no drive) is not a gain.
        assert!(within_energy_budget(1e-14, 0.0, 0.0, 10.0, 1.0).is_ok());
        let e = within_energy_budget(2.1, 1.0, 10.0, 20.0, 7.5e-4)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("more than the drive's work") && e.contains("7.50e-4"),
            "{e}"
        );
    }

    #[test]
    fn the_solid_speed_is_taken_inside_the_solid_not_from_the_slip_past_it() {
        // A block of solid interior (columns 2-5, rows 2-5 of 8 x 8) at rest, a band column (6,
        // half solid) to its right, and the fluid crossing the band: u = 1 on the faces of column
        // 6, among them the faces between the block's last column and the band. Those cells'
        // centre speed is 0.5, but no face between two interior cells moves: the body speed is 0.
        let grid = MacGrid::new(8, 8, 1.0, 1.0, crate::grid::YBoundary::Walls);
        let mut solid = grid.zeros();
        for j in 2..6 {
            for i in 2..6 {
                solid[[i, j]] = 1.0;
            }
            solid[[6, j]] = 0.5;
        }
        let mut flow = Flow {
            u: grid.zeros(),
            v: grid.zeros(),
            p: grid.zeros(),
        };
        for j in 2..6 {
            flow.u[[6, j]] = 1.0;
            flow.u[[7, j]] = 1.0;
        }
        assert_eq!(flow.centre_velocity(&grid, 5, 3), (0.5, 0.0));
        let at_rest = speeds(&grid, &flow, &solid, 0..8);
        assert_eq!(at_rest.body, 0.0);
        // The band's faces still bound the interface's speed.
        assert_eq!(at_rest.interface, 1.0);
        // u-face (4, 3) lies between interior cells (3, 3) and (4, 3), v-face (3, 4) between
        // (3, 3) and (3, 4): caught; u-face (2, 3), between the fluid cell (1, 3) and (2, 3), is not.
        for (face, speed) in [((4, 3), 0.25), ((2, 3), 0.0)] {
            let mut moving = flow.clone();
            moving.u[face] = 0.25;
            assert_eq!(speeds(&grid, &moving, &solid, 0..8).body, speed);
        }
        let mut moving = flow.clone();
        moving.v[[3, 4]] = -0.125;
        assert_eq!(speeds(&grid, &moving, &solid, 0..8).body, 0.125);
    }

    #[test]
    fn sub_steps_carry_phi_bounded_and_conserved_over_a_step_past_the_transport_bound() {
        let (scene, grid, flow, b, phi) = bed_state();
        let solid = phi.mapv(|p| 1.0 - p);
        let h = grid.dx.min(grid.dy);
        let cuts = Substeps {
            most: 16,
            courant: scene.time.cfl,
            shape_courant: 4.0 * scene.time.cfl,
        };
        let carrier = phi_carrier(&scene, &grid, &flow, &solid, None);
        let sp = speeds(&grid, &carrier, &solid, 0..grid.ny);
        let one = motion_limit(&sp, h, cuts.courant);
        // The flow's bound: the shape's motion, or 16 transport steps.
        let flow_dt = flow_limit(&sp, h, cuts);
        assert_eq!(
            flow_dt,
            (cuts.shape_courant * h / sp.shape).min(16.0 * one),
            "shape speed {:e}, transport bound {one:e}",
            sp.shape
        );
        assert_eq!(flow_limit(&sp, h, Substeps { most: 1, ..cuts }), one);
        let dt = 6.5 * one;
        let (phi_n, b_n, taken) =
            carry_shared(&scene, &grid, None, &flow, &b, &phi, dt, true, cuts).unwrap();
        assert!((7..=32).contains(&taken), "{taken} sub-steps");
        let (before, after) = (phi.sum(), phi_n.sum());
        assert!(
            (after - before).abs() <= 1e-12 * before,
            "phi summed {before:e} before, {after:e} after"
        );
        let (lo, hi) = phi_n
            .iter()
            .fold((1.0f64, 0.0f64), |(l, u), &p| (l.min(p), u.max(p)));
        assert!(lo >= -1e-12 && hi <= 1.0 + 1e-12, "phi in [{lo:e}, {hi}]");
        let moved = phi_n.iter().zip(phi.iter()).filter(|(a, b)| a != b).count();
        assert!(moved > 1000, "{moved} cells of phi changed");
        for ((i, j), &p) in phi_n.indexed_iter() {
            if 1.0 - p >= scene.solid.b_reset_below {
                let e = b_n.at(i, j).eigenvalues().0;
                assert!(e > 0.0, "B at ({i}, {j}): smallest eigenvalue {e:e}");
            }
        }
    }

    #[test]
    fn a_slab_updates_its_rows_as_the_whole_grid_does() {
        let (scene, grid, flow, b, phi) = bed_state();
        let solid = phi.mapv(|p| 1.0 - p);
        let top = flow.u.iter().fold(0.0f64, |m, &u| m.max(u.abs()));
        let dt = 0.4 * grid.dx / top;
        // Three ranks: the middle one has a cut on either side.
        let owners = vec![0..50, 50..110, 110..grid.ny];
        let whole_carrier = phi_carrier(&scene, &grid, &flow, &solid, None);
        let whole_speeds = speeds(&grid, &whole_carrier, &solid, 0..grid.ny);
        let (mut largest_interface, mut largest_shape): (f64, f64) = (0.0, 0.0);
        for x_first in [true, false] {
            let (phi_w, b_w) = carry(
                &scene,
                &grid,
                &flow,
                &whole_carrier,
                &b,
                &phi,
                &solid,
                dt,
                x_first,
                true,
            );
            // The band's extension must have reached a slab's edge for the test to mean anything.
            let changed = phi_w.iter().zip(phi.iter()).filter(|(a, b)| a != b).count();
            assert!(changed > 1000, "{changed} cells of phi changed");
            for (rank, own) in owners.iter().enumerate() {
                let sl = Slab::new(&grid, owners.clone(), rank).unwrap();
                let stream = sl.stream(&Streamfunction::of(&grid, &flow));
                let (window_solid, window_flow) = (sl.cells(&solid), sl.flow(&flow));
                let carrier =
                    phi_carrier(&scene, &sl.grid, &window_flow, &window_solid, Some(&stream));
                let (phi_s, b_s) = carry(
                    &scene,
                    &sl.grid,
                    &window_flow,
                    &carrier,
                    &sl.b(&b),
                    &sl.cells(&phi),
                    &window_solid,
                    dt,
                    x_first,
                    true,
                );
                let shift = sl.window.start;
                for j in own.clone() {
                    for i in 0..grid.nx {
                        let (w, s) = ((i, j), (i, j - shift));
                        assert_eq!(phi_w[w].to_bits(), phi_s[s].to_bits(), "phi {w:?}");
                        assert_eq!(b_w.xx[w].to_bits(), b_s.xx[s].to_bits(), "Bxx {w:?}");
                        assert_eq!(b_w.xy[w].to_bits(), b_s.xy[s].to_bits(), "Bxy {w:?}");
                        assert_eq!(b_w.yy[w].to_bits(), b_s.yy[s].to_bits(), "Byy {w:?}");
                    }
                }
                let (node_w, node_s) = (b_w.node_xy.as_ref(), b_s.node_xy.as_ref());
                let (node_w, node_s) = (node_w.unwrap(), node_s.unwrap());
                for j in sl.own_nodes(own) {
                    for i in 0..grid.nx {
                        let (w, s) = ((i, j), (i, j - shift));
                        assert_eq!(node_w[w].to_bits(), node_s[s].to_bits(), "node {w:?}");
                    }
                }
                // The interface's speeds on the own rows, for the next dt.
                let own_speeds = speeds(&sl.grid, &carrier, &window_solid, sl.own_in_window());
                largest_interface = largest_interface.max(own_speeds.interface);
                largest_shape = largest_shape.max(own_speeds.shape);
            }
        }
        assert_eq!(largest_interface, whole_speeds.interface);
        assert_eq!(largest_shape, whole_speeds.shape);
    }
}
