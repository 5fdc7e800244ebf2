//! Retries and retakes of a step. A step whose solve fails, whose solution has a NaN, whose B is
//! no longer positive definite or (without inertia) whose elastic energy grew by more than the
//! drive's work is taken again from the same state with dt / 4, at most four times and never
//! below `MIN_DT_FRACTION` of the largest step; then the run stops, keeping a checkpoint of the
//! last good state. A step whose own flow outran the bound its dt was read from by more than
//! `RETAKE` is taken again with its own flow's bound, at most `MAX_RETAKES` times. A step whose
//! reference map folded (grad xi inverted in material cells or nodes) is retried with dt / 4 the
//! same way, but once the retries are spent it is taken, folds and all.

use super::*;

/// A step taken into the state, with what its record needs.
pub(super) struct Taken {
    pub(super) report: SolveReport,
    pub(super) substeps: usize,
    pub(super) interior_changes: usize,
    pub(super) map_folds: usize,
    pub(super) measures: FlowMeasures,
    pub(super) diagnostics: BDiagnostics,
    /// The solid interior's fastest face.
    pub(super) body_speed: f64,
    /// The next step's bound, from this step's flow.
    pub(super) by_motion: f64,
    pub(super) surface: SurfaceStretch,
    /// Whether the step was retried with a shorter dt.
    pub(super) retried: bool,
}

/// A step's outcome with the measures its checks took.
struct Evaluated {
    stepped: Stepped,
    measures: FlowMeasures,
    solid: Array2<f64>,
    diagnostics: BDiagnostics,
}

/// Takes one step from `state` into it, retaken and retried as the module says.
pub(super) fn take_step<'a>(
    ctx: &StepContext<'a>,
    limits: &Limits,
    observer: &mut dyn Observer,
    state: &mut State,
    progress: &mut Progress<'a>,
    darcy: Option<f64>,
) -> Result<Taken> {
    let first_dt = state.dt;
    let before = energy_and_flux_before(ctx, state, &progress.history)?;
    let (mut attempt, mut retaken) = (0, 0);
    loop {
        let dt = state.dt.min(limits.max_time - state.t);
        let guess = progress
            .previous
            .as_ref()
            .map(|(dt0, f0)| extrapolate(&state.flow, f0, dt / dt0));
        let tried = advance(ctx, &mut progress.solver, state, dt, guess.as_ref(), darcy)
            .and_then(|stepped| evaluate(ctx, stepped, dt, before));
        match tried {
            Ok(e) => {
                let t = Instant::now();
                let (body_speed, bound) = bounds(ctx, limits, &e)?;
                progress.counts.timings.output += t.elapsed().as_secs_f64();
                if dt > RETAKE * bound && retaken < MAX_RETAKES {
                    // The attempt's work still counts in the timings and iterations.
                    progress.count(&e.stepped);
                    retaken += 1;
                    progress.counts.steps_retaken += 1;
                    state.dt = bound;
                    continue;
                }
                // A fold of the map that a shorter step avoids is retried like a failure; one
                // that no step down to FOLD_DT_FRACTION of the largest avoids (the surface
                // creasing at the grid's scale) is taken, its cells and nodes with their
                // neighbours' B.
                let folds = e.stepped.map_folds;
                if folds > 0 && attempt < 4 && dt / 4.0 >= FOLD_DT_FRACTION * limits.dt_max {
                    progress.count(&e.stepped);
                    attempt += 1;
                    progress.counts.retries += 1;
                    warn_retry(
                        state,
                        dt,
                        &format!("the reference map folded in {folds} material cells or nodes"),
                    );
                    state.dt = dt / 4.0;
                    continue;
                }
                return accept(
                    ctx,
                    state,
                    progress,
                    e,
                    dt,
                    (body_speed, bound),
                    attempt > 0,
                );
            }
            // A step that keeps failing at ever smaller dt is not an accuracy problem.
            Err(e) if attempt < 4 && dt / 4.0 >= MIN_DT_FRACTION * limits.dt_max => {
                attempt += 1;
                progress.counts.retries += 1;
                warn_retry(state, dt, &e.to_string());
                state.dt = dt / 4.0;
            }
            Err(e) => {
                state.dt = first_dt;
                return Err(stopped(ctx, observer, state, attempt, dt, e)?);
            }
        }
    }
}

/// The shortest step, as a fraction of the largest, to which a step whose map folds is retried:
/// below it the fold is taken. (Retried down to `MIN_DT_FRACTION`, the cored cylinder at beta =
/// 10 crept on at dt of 4e-6 mu/G, 7600 steps to G t / mu = 3.1.)
const FOLD_DT_FRACTION: f64 = 1e-3;

/// Says on rank 0 that the step from `state` at `dt` failed for `why` and is retried shorter.
fn warn_retry(state: &State, dt: f64, why: &str) {
    if crate::petsc::rank() == 0 {
        eprintln!(
            "warning: step {} (t = {:.4e}, dt = {:.3e}) failed: {why}; retrying with dt / 4",
            state.step + 1,
            state.t,
            dt
        );
    }
}

/// The elastic energy and q before the step (those of the last row; at the start, B's energy and
/// no flow).
fn energy_and_flux_before(
    ctx: &StepContext,
    state: &State,
    history: &[HistoryRow],
) -> Result<(f64, f64)> {
    Ok(match history.last() {
        Some(r) => (r.elastic_energy, r.darcy_flux),
        None => {
            let solid = state.phi.mapv(|p| 1.0 - p);
            let area = ctx.op.grid.dx * ctx.op.grid.dy;
            let d = b_diagnostics(&state.b, &solid, ctx.model, area, ctx.slab)?;
            (d.energy, 0.0)
        }
    })
}

/// The step's measures and B's diagnostics; without inertia, the energy check against the drive's
/// work (`within_energy_budget`), from the energy and q before the step.
fn evaluate(ctx: &StepContext, stepped: Stepped, dt: f64, before: (f64, f64)) -> Result<Evaluated> {
    let (scene, grid, slab) = (ctx.scene, ctx.op.grid, ctx.slab);
    let next = &stepped.fields;
    let measures = step_measures(grid, &next.flow, &next.phi, slab)?;
    let solid = next.phi.mapv(|p| 1.0 - p);
    let diagnostics = b_diagnostics(&next.b, &solid, ctx.model, grid.dx * grid.dy, slab)?;
    if !scene.fluid.inertia {
        let (energy_before, q_before) = before;
        let q = measures.darcy_flux.abs().max(q_before.abs());
        let work = scene.drive.pressure_drop * scene.domain.height * q * dt;
        let scale = energy_before.abs()
            + ctx.model.shear_modulus() * scene.domain.length * scene.domain.height;
        within_energy_budget(
            diagnostics.energy - energy_before,
            work,
            energy_before,
            scale,
            diagnostics.min_eig,
        )?;
    }
    Ok(Evaluated {
        stepped,
        measures,
        solid,
        diagnostics,
    })
}

/// The solid interior's speed and the next step's bound from the step's flow. Without the map:
/// the interior's fastest face, and the interface moving with the velocity that carries phi.
/// With the map, which its material cells' centre velocity carries: the interior's fastest
/// centre, and the material cells' motion (the fluid slipping past the surface does not count).
fn bounds(ctx: &StepContext, limits: &Limits, e: &Evaluated) -> Result<(f64, f64)> {
    let (scene, grid, slab) = (ctx.scene, ctx.op.grid, ctx.slab);
    let next = &e.stepped.fields;
    if let Some(map) = &next.map {
        let bound = courant_limit(
            map.material_speed(grid, &next.flow),
            limits.h,
            ctx.cuts.shape_courant,
        );
        return Ok((interior_centre_speed(grid, &next.flow, &e.solid), bound));
    }
    let mixture = speeds_over_ranks(grid, slab, &next.flow, &e.solid)?;
    let moving = match scene.solid.interface_velocity {
        InterfaceVelocity::Solid => interface_speeds(scene, grid, slab, &next.flow, &e.solid)?,
        InterfaceVelocity::Mixture => mixture,
    };
    Ok((mixture.body, flow_limit(&moving, limits.h, ctx.cuts)))
}

/// The step's fields into the state; the flow it replaced kept for the next guess (not across
/// the first step: the start from rest is no straight line).
fn accept<'a>(
    ctx: &StepContext<'a>,
    state: &mut State,
    progress: &mut Progress<'a>,
    e: Evaluated,
    dt: f64,
    (body_speed, by_motion): (f64, f64),
    retried: bool,
) -> Result<Taken> {
    progress.count(&e.stepped);
    let Stepped {
        fields,
        report,
        substeps,
        interior_changes,
        map_folds,
        ..
    } = e.stepped;
    let before = std::mem::replace(&mut state.flow, fields.flow);
    (state.phi, state.b, state.map) = (fields.phi, fields.b, fields.map);
    progress.previous = (state.step > 0).then_some((dt, before));
    state.t += dt;
    state.step += 1;
    // Of the new state, with the solid fraction the step's checks used.
    let surface = surface_over_ranks(ctx.op.grid, &state.b, &e.solid, ctx.slab)?;
    Ok(Taken {
        report,
        substeps,
        interior_changes,
        map_folds,
        measures: e.measures,
        diagnostics: e.diagnostics,
        body_speed,
        by_motion,
        surface,
        retried,
    })
}

/// The error that stops the run after a step failed for good, once the observer has kept the
/// last good state (collective on a slab): the attempt, why no more, and the surface's creasing.
fn stopped(
    ctx: &StepContext,
    observer: &mut dyn Observer,
    state: &State,
    attempt: usize,
    dt: f64,
    e: Error,
) -> Result<Error> {
    let grid = ctx.op.grid;
    let whole = handed_out(state, ctx.slab)?;
    observer.failed(&whole, grid)?;
    let why = if attempt < 4 {
        format!("dt = {dt:.3e} is already below {MIN_DT_FRACTION:e} of its largest value")
    } else {
        format!("after {attempt} retries with smaller steps")
    };
    let solid = whole.phi.mapv(|p| 1.0 - p);
    let surface = surface::surface_stretch(grid, &whole.b, &solid);
    let note = surface
        .creasing_note()
        .map_or(String::new(), |n| format!("; {n}"));
    Ok(Error::numerical(
        e.failure().unwrap_or(Failure::SolveFailed),
        format!(
            "the run stopped at step {} (t = {:.4e}), {why}: {e}{note}",
            state.step, state.t
        ),
    ))
}
