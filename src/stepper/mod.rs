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

mod carry;
mod checks;
mod dt;
mod operator;
mod slabs;
mod state;
mod steady;
mod step;

use carry::*;
use checks::*;
use dt::*;
pub use operator::DARCY_OPTION;
use operator::*;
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
/// takes longer than about 10 mu / G (README "Soft solids", docs/soft_solids.md "Steady state").
const CORE_THETA_FIXED: f64 = 0.1;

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

#[cfg(test)]
mod tests;
