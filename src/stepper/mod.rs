//! Time stepping of soft scenes to a true steady state: the one place that orders the steps.
//!
//! `run` sets the scene's fixed parts up and marches: each step is taken (`retry.rs`: retries
//! and retakes around the step), recorded (history, next dt, observer) and tested for steadiness
//! (`steady.rs`). The step itself is a sequence of stages (`step.rs`: stress, assemble, solve,
//! carry the solids, check) on the step's operator (`operator.rs`); the paper's shared phi/B
//! transport is carried in `carry.rs`, the reference map in src/physics/refmap.rs.
//!
//! dt (`dt.rs`): "auto" = min(time.dt_max (mu / G by default), shape_cfl h / u_shape, substeps x
//! the transport's bound), at most 1.5 x the previous step. B and phi are carried in sub-steps
//! (at most `time.transport_substeps`) with the step's flow held: each sub-step keeps the
//! Courant number of the velocity that carries phi below cfl on cells with at least
//! `transport::INTERFACE_SOLID` of solid and below 1 on cells with a trace of it (down to
//! `transport::COURANT_TRACE`), where THINC is bounded. u_shape is the largest face speed next to
//! cells with at least `SHAPE_SOLID` of solid (with one sub-step: the sub-step bound alone). That
//! bound is read from the last step's flow (the first step, from rest, has none: it tries
//! 0.1 mu / G); a step whose own flow exceeds it by more than `RETAKE` is taken again with its own
//! flow's bound, up to `MAX_RETAKES` times (a fixed dt is bounded alike). Once q has changed by
//! less than `SETTLED_CHANGE` over the last 2 mu / G, `time.dt_max_settled` (when given) takes
//! the place of dt_max.
//!
//! Steady: the relative change of q over a window of 2 mu / G below `steady_tol` in two
//! consecutive windows, and the solid's speed (the largest face speed between two cells of solid
//! interior) below steady_tol times the mean interstitial speed.
//!
//! On several ranks each holds its slab of rows (`slabs.rs`, src/physics/slab.rs); the state
//! handed out and checkpointed is whole (`state.rs`).

use crate::analysis::surface::{self, SurfaceStretch};
use crate::analysis::{self, FlowMeasures};
use crate::error::{Error, Failure, Result};
use crate::geometry::{bodies_fraction, Cylinder};
use crate::grid::MacGrid;
use crate::petsc::{
    Partition, Reduce, SaddlePointSolver, SaddlePointSystem, Session, SolveReport, SolverSetup,
    SparseRows,
};
use crate::physics::contact::Contact;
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

mod carry;
mod checks;
mod dt;
mod operator;
mod retry;
mod slabs;
mod state;
mod steady;
mod step;

use carry::*;
use checks::*;
use dt::*;
use operator::*;
pub use operator::{warn_darcy_not_taken, DARCY_OPTION};
use retry::*;
use slabs::*;
use state::*;
pub use state::{HistoryRow, State};
use steady::*;
use step::*;

/// A free face that a rigid core's surface passes closer than this many cells to is held with the
/// core. The ghost of the sharp boundary couples such a face to the core by mu / (theta h^2),
/// where the elastic stress couples it by about G / h^2, so the face relaxes in about
/// mu / (theta G): up to 1000 mu / G at the boundary's floor of theta = 1e-3. The soft cylinder of
/// configs/soft_cylinder.toml (core 0.5 R on 68 cells: the core's surface passes through face
/// centres) then crept for 600 mu / G at beta = 0.01; holding the faces closer than 0.1 (the
/// surface moves out by at most a tenth of a cell there) it is steady at 164 mu / G, and no face
/// takes longer than about 10 mu / G (docs/notebook/2026-12-24-soft-solids.md "Steady state").
const CORE_THETA_FIXED: f64 = 0.1;

/// What ended a soft run (summary.json `stopped_by`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// q steady over two windows with the solid at rest, or no flow at all.
    #[default]
    Steady,
    /// `time.max_time` reached: not steady.
    MaxTime,
    /// `time.max_steps` reached before `time.max_time`: not steady, a transient.
    MaxSteps,
}

impl Stop {
    /// The name summary.json writes: "steady", "max_time" or "max_steps".
    pub fn name(self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default()
    }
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
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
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
    let (g_mod, mu) = (model.shear_modulus(), scene.fluid.viscosity);
    let grid = scene.grid();
    let lay = Layout::new(&grid);
    let cores = cores_of(scene);
    let bodies = RigidBodies::new(&grid, &cores).with_near_faces_fixed(CORE_THETA_FIXED);
    let limits = Limits::of(scene, &grid, mu / g_mod);
    let op = Operator {
        grid: &grid,
        part: stokes::partition(session, &grid)?,
        bodies: &bodies,
        body_force: [scene.drive.pressure_drop / scene.domain.length, 0.0],
        mu,
        form: std::cell::Cell::new(None),
    };
    let a_mu = op.fluid_alone()?;
    let slab = slab_of(session, scene, &grid)?;
    let rest = refmap::Bodies::new(
        &grid,
        &scene.cylinders,
        &scene.layers,
        scene.solid.core_radius_fraction,
        scene.solid.maps,
    );
    let first_dt = match scene.time.dt {
        TimeStep::Auto => 0.1 * mu / g_mod,
        TimeStep::Fixed(_) => limits.dt_max,
    };
    let (mut state, history) = initial_state(scene, &grid, &rest, first_dt, slab.as_ref(), resume)?;
    let slab = slab.as_ref();
    let ctx = StepContext {
        scene,
        op: &op,
        lay: &lay,
        model: &model,
        a_mu: &a_mu,
        session,
        setup,
        rest: &rest,
        slab,
        cuts: substeps_of(scene),
    };
    let ended = {
        let mut progress = Progress::new(history, session, setup)?;
        let (stop, reason) = march(
            &ctx,
            &limits,
            &cores,
            observer,
            &mut state,
            &mut progress,
            start,
        )?;
        progress.ended(stop, reason, start)
    };
    // The operator's rows go before the state is gathered whole (the solver and the last flow
    // went with the march).
    drop(a_mu);
    let state = match slab {
        Some(d) => whole_state(&state, d)?,
        None => state,
    };
    finish(scene, grid, &model, &limits, state, ended)
}

/// The cylinders' rigid cores (radius `solid.core_radius_fraction` R); none where the tether
/// alone holds the cylinders (core_radius_fraction = 0).
fn cores_of(scene: &Scene) -> Vec<Cylinder> {
    scene
        .cylinders
        .iter()
        .filter(|_| scene.solid.core_radius_fraction > 0.0)
        .map(|c| Cylinder {
            radius: c.radius * scene.solid.core_radius_fraction,
            ..*c
        })
        .collect()
}

/// With several ranks, each holds the flow, B and phi on its own rows of the Stokes system and a
/// halo, exchanged after each solve and transport sub-step (src/physics/slab.rs); the reference
/// map is carried whole (None).
fn slab_of(session: &Session, scene: &Scene, grid: &MacGrid) -> Result<Option<Decomposition>> {
    if scene.solid.band == BandTreatment::ReferenceMap {
        return Ok(None);
    }
    Ok(Slab::new(
        grid,
        stokes::cell_rows_of_ranks(grid)?,
        crate::petsc::rank(),
        session.comm(),
    )
    .map(Decomposition::new))
}

/// What the march keeps from step to step besides the state.
struct Progress<'a> {
    history: Vec<HistoryRow>,
    solver: Option<SaddlePointSolver<'a>>,
    /// The flow before the last step and that step's length: the next solve starts from the
    /// linear extrapolation in time of the last two solutions.
    previous: Option<(f64, Flow)>,
    last_report: Option<SolveReport>,
    steadiness: Option<Steadiness>,
    /// Whether the options ask for the Darcy part of the Schur preconditioner.
    darcy_wanted: bool,
    /// The cap a failed step left on the automatic dt (`dt::ceiling_after`).
    ceiling: Option<f64>,
    counts: Counts,
}

/// The work of the run: this process's, and before the restart it continued from.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    retries: usize,
    steps_retaken: usize,
    total_its: usize,
    timings: StepTimings,
    earlier_wall: f64,
    earlier_its: usize,
}

impl<'a> Progress<'a> {
    fn new(history: Vec<HistoryRow>, session: &Session, setup: &SolverSetup) -> Result<Self> {
        let counts = Counts {
            earlier_wall: history.last().map_or(0.0, |r| r.wall_seconds),
            earlier_its: history.iter().map(|r| r.ksp_iterations).sum(),
            ..Counts::default()
        };
        Ok(Progress {
            history,
            solver: None,
            previous: None,
            last_report: None,
            steadiness: None,
            darcy_wanted: session
                .options()
                .flag(&format!("-{}{DARCY_OPTION}", setup.prefix))?,
            ceiling: None,
            counts,
        })
    }

    /// How the march ended, with the solver and the last flow let go.
    fn ended(self, stop: Stop, reason: String, start: Instant) -> Ended {
        Ended {
            stop,
            reason,
            steadiness: self.steadiness,
            history: self.history,
            last_report: self.last_report,
            counts: self.counts,
            preconditioner_setups: self.solver.as_ref().map_or(0, |s| s.setups),
            wall_seconds: start.elapsed().as_secs_f64(),
        }
    }

    /// A step's work (taken or not) into the counts.
    fn count(&mut self, stepped: &Stepped) {
        self.counts.timings.add(&stepped.times);
        self.counts.total_its += stepped.report.iterations;
    }
}
/// Steps until the run is steady or out of time or steps: each step taken (`retry::take_step`),
/// recorded (`record`) and tested (`steady::steady_stop`). Returns what stopped it, in words.
#[allow(clippy::too_many_arguments)]
fn march<'a>(
    ctx: &StepContext<'a>,
    limits: &Limits,
    cores: &[Cylinder],
    observer: &mut dyn Observer,
    state: &mut State,
    progress: &mut Progress<'a>,
    start: Instant,
) -> Result<(Stop, String)> {
    let scene = ctx.scene;
    let mut budget = energy_budget(ctx, state, &progress.history)?;
    loop {
        let darcy = darcy_permeability(ctx, progress, cores);
        if let Some(stop) = out_of_time(scene, limits, state) {
            return Ok(stop);
        }
        let taken = take_step(ctx, limits, observer, state, progress, darcy)?;
        let (porosity, flux, body) = (
            taken.measures.porosity,
            taken.measures.darcy_flux,
            taken.body_speed,
        );
        record(ctx, limits, observer, state, progress, taken, start)?;
        if let Some(b) = budget.as_mut() {
            within_budget(ctx, observer, state, &progress.history, b)?;
        }
        progress.steadiness = Steadiness::of(&progress.history, limits.window, porosity);
        if let Some(stop) = steady_stop(scene, limits, progress.steadiness, flux, body, state.t) {
            return Ok(stop);
        }
    }
}

/// Without inertia, the energy budget from the state the march starts at (`EnergyBudget`).
fn energy_budget(
    ctx: &StepContext,
    state: &State,
    history: &[HistoryRow],
) -> Result<Option<EnergyBudget>> {
    let scene = ctx.scene;
    if scene.fluid.inertia {
        return Ok(None);
    }
    let (energy, flux) = match history.last() {
        Some(r) => (r.elastic_energy, r.darcy_flux),
        None => {
            let (grid, solid) = (ctx.op.grid, state.phi.mapv(|p| 1.0 - p));
            let d = b_diagnostics(&state.b, &solid, ctx.model, grid.dx * grid.dy, ctx.slab)?;
            (d.energy, 0.0)
        }
    };
    let tethers = tether_energy(ctx.op.grid, state, scene.tether_kappa());
    Ok(Some(EnergyBudget::new(state.step, energy, tethers, flux)))
}

/// The step just recorded against the energy budget: past it, the run stops with the state
/// kept (the energy grew over many steps, so no retry of this one would help).
fn within_budget(
    ctx: &StepContext,
    observer: &mut dyn Observer,
    state: &State,
    history: &[HistoryRow],
    budget: &mut EnergyBudget,
) -> Result<()> {
    let Some(row) = history.last() else {
        return Ok(());
    };
    let scene = ctx.scene;
    budget.add_step(
        scene.drive.pressure_drop * scene.domain.height,
        row.darcy_flux,
        row.dt,
    );
    let scale = ctx.model.shear_modulus() * scene.domain.length * scene.domain.height;
    if let Err(e) = budget.check(row.elastic_energy, scale) {
        observer.failed(&*handed_out(state, ctx.slab)?, ctx.op.grid)?;
        return Err(Error::numerical(
            Failure::EnergyBudget,
            format!(
                "the run stopped at step {} (t = {:.4e}): {e}",
                state.step, state.t
            ),
        ));
    }
    Ok(())
}

/// The permeability for the Darcy part of the Schur preconditioner when the options ask for it.
/// The options may ask for it while a later options file replaced the composite Schur
/// preconditioner that takes it: then it is left out, once and loudly.
fn darcy_permeability(
    ctx: &StepContext,
    progress: &mut Progress,
    cores: &[Cylinder],
) -> Option<f64> {
    if progress.darcy_wanted && progress.solver.as_ref().is_some_and(|s| !s.takes_darcy) {
        progress.darcy_wanted = false;
        warn_darcy_not_taken(&ctx.setup.prefix);
    }
    progress
        .darcy_wanted
        .then(|| operator_permeability(&progress.history, ctx.scene, cores))
        .flatten()
}

/// The stop at `time.max_steps` or `time.max_time`, if the state has reached it.
fn out_of_time(scene: &Scene, limits: &Limits, state: &State) -> Option<(Stop, String)> {
    if scene.time.max_steps > 0 && state.step >= scene.time.max_steps {
        return Some((
            Stop::MaxSteps,
            format!(
                "not steady: reached time.max_steps = {}",
                scene.time.max_steps
            ),
        ));
    }
    (state.t >= limits.max_time * (1.0 - 1e-12)).then(|| {
        (
            Stop::MaxTime,
            format!(
                "not steady: reached time.max_time = {} (t = {:.6e})",
                scene.time.max_time, limits.max_time
            ),
        )
    })
}

/// The step's row into the history, the next dt (before the observer sees the state, so that a
/// checkpoint carries it), the observer told (with the whole state, gathered to rank 0, when it
/// wants it), and an interruption honoured after the observer has kept the state.
#[allow(clippy::too_many_arguments)]
fn record(
    ctx: &StepContext,
    limits: &Limits,
    observer: &mut dyn Observer,
    state: &mut State,
    progress: &mut Progress,
    taken: Taken,
    start: Instant,
) -> Result<()> {
    let (grid, slab) = (ctx.op.grid, ctx.slab);
    let t_out = Instant::now();
    let counts = &progress.counts;
    let d = taken.diagnostics;
    let row = HistoryRow {
        step: state.step,
        t: state.t,
        dt: state.dt,
        darcy_flux: taken.measures.darcy_flux,
        max_solid_speed: taken.body_speed,
        min_eig_b: d.min_eig,
        det_b_min: d.det_min,
        det_b_max: d.det_max,
        elastic_energy: d.energy,
        ksp_iterations: taken.report.iterations,
        transport_substeps: taken.substeps,
        wall_seconds: counts.earlier_wall + start.elapsed().as_secs_f64(),
        interior_changes: taken.interior_changes,
        min_surface_stretch: taken.surface.min,
        map_folds: taken.map_folds,
    };
    let largest = limits.dt_max.max(limits.dt_settled);
    progress.ceiling = dt::ceiling_after(progress.ceiling, &row, taken.retried, largest);
    state.dt = next_dt(
        ctx.scene,
        limits,
        &progress.history,
        &row,
        taken.by_motion,
        (taken.retried, progress.ceiling),
    );
    let wanted = match (observer.wants_state(row.step), slab) {
        (false, _) => None,
        (true, None) => Some(Cow::Borrowed(&*state)),
        (true, Some(d)) => whole_state_on_root(state, d)?.map(Cow::Owned),
    };
    observer.step(&row, wanted.as_deref(), grid, limits.max_time)?;
    drop(wanted);
    progress.counts.timings.output += t_out.elapsed().as_secs_f64();
    progress.history.push(row);
    progress.last_report = Some(taken.report);
    if observer.interrupted()? {
        observer.failed(&*handed_out(state, slab)?, grid)?;
        return Err(Error::Usage(format!(
            "interrupted at step {} (t = {:.4e}); restart with --restart",
            state.step, state.t
        )));
    }
    Ok(())
}

/// How the march ended, and what it counted.
struct Ended {
    stop: Stop,
    reason: String,
    steadiness: Option<Steadiness>,
    history: Vec<HistoryRow>,
    last_report: Option<SolveReport>,
    counts: Counts,
    preconditioner_setups: usize,
    wall_seconds: f64,
}

/// The solution from the whole final state: its measures, B's health and the surface, and the
/// reason amended with how far from steady a run that ran out of time is and, when it did not
/// settle, its surface past the creasing threshold.
fn finish(
    scene: &Scene,
    grid: MacGrid,
    model: &Constitutive,
    limits: &Limits,
    state: State,
    ended: Ended,
) -> Result<SoftSolution> {
    let Ended {
        stop,
        reason,
        steadiness,
        counts,
        ..
    } = ended;
    let reason = match (&steadiness, stop) {
        (Some(st), Stop::MaxTime | Stop::MaxSteps) => {
            format!("{reason}; {}", st.describe(scene.time.steady_tol))
        }
        _ => reason,
    };
    let solid = state.phi.mapv(|p| 1.0 - p);
    let d = b_diagnostics(&state.b, &solid, model, grid.dx * grid.dy, None)?;
    let surface = surface::surface_stretch(&grid, &state.b, &solid);
    let reason = match (stop, surface.creasing_note()) {
        (Stop::MaxTime, Some(note)) => format!("{reason}; {note}"),
        _ => reason,
    };
    let measures = analysis::measure(&grid, &state.flow, &state.phi);
    let permeability = analysis::permeability(
        measures.darcy_flux,
        scene.fluid.viscosity,
        scene.domain.length,
        scene.drive.pressure_drop,
    );
    Ok(SoftSolution {
        q_change: last_window_change(&ended.history, limits.window),
        solid_speed_ratio: steadiness.as_ref().map(Steadiness::solid_speed_ratio),
        grid,
        state,
        stop,
        reason,
        measures,
        permeability,
        history: ended.history,
        last_report: ended.last_report,
        shear_modulus: model.shear_modulus(),
        min_eig_b: d.min_eig,
        max_det_b_error: (d.det_max - 1.0).abs().max((1.0 - d.det_min).abs()),
        retries: counts.retries,
        steps_retaken: counts.steps_retaken,
        surface,
        wall_seconds: ended.wall_seconds,
        earlier_wall_seconds: counts.earlier_wall,
        timings: counts.timings,
        total_ksp_iterations: counts.earlier_its + counts.total_its,
        preconditioner_setups: ended.preconditioner_setups,
    })
}

#[cfg(test)]
mod tests;
