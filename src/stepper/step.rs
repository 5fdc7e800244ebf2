//! One step of the time-stepping, from (u^n, phi^n, B^n) to the new time level, as a sequence
//! of stages, each a function below:
//!
//! 1. `stress`: the elastic force f_e = div(s tau(B^n)), s = 1 - phi^n, and the coefficients that
//!    take the stress implicitly (`solid.stress_step`): the stabilising viscosity
//!    s G dt max(1, lambda_max(B^n)), or the increment's anisotropic viscosity s G dt diag(B^n);
//! 2. `assemble`: (A_mu + A_s) u^{n+1} + grad p = f + f_e + A_x u^n, -div u^{n+1} = 0, with A_x
//!    the part of A_s taken back explicitly (and rho / dt with inertia) and the tether's force
//!    and drag;
//! 3. `solve`: the saddle-point solve through the options-file solver, from the extrapolated
//!    flow as initial guess;
//! 4. `carry_solids`: phi and B carried by u^{n+1} (src/physics/transport.rs), or the reference
//!    map (src/physics/refmap.rs) and phi and B derived from it;
//! 5. `check`: B finite and positive definite, the solid interior's changes counted.

use super::*;

/// What every step reads and no step changes.
pub(super) struct StepContext<'a> {
    pub(super) scene: &'a Scene,
    pub(super) op: &'a Operator<'a>,
    pub(super) lay: &'a Layout,
    pub(super) model: &'a Constitutive,
    /// The fluid's viscous operator alone (the stabilised step's explicit half is the rest).
    pub(super) a_mu: &'a SparseRows,
    pub(super) session: &'a Session,
    pub(super) setup: &'a SolverSetup,
    pub(super) rest: &'a refmap::Bodies<'a>,
    pub(super) slab: Option<&'a Decomposition>,
    pub(super) cuts: Substeps,
}

/// What one step produced.
pub(super) struct Stepped {
    pub(super) fields: Fields,
    pub(super) report: SolveReport,
    pub(super) times: StepTimings,
    /// Transport sub-steps taken.
    pub(super) substeps: usize,
    /// Cells and nodes that joined or left the solid interior.
    pub(super) interior_changes: usize,
    /// Material cells and nodes whose grad xi was folded.
    pub(super) map_folds: usize,
}

/// A step's new fields, before the caller's checks take them into the state.
pub(super) struct Fields {
    pub(super) flow: Flow,
    pub(super) phi: Array2<f64>,
    pub(super) b: BField,
    pub(super) map: Option<ReferenceMap>,
}

/// `now + ratio (now - before)`: the flow one step of `ratio` times the last step's length ahead.
pub(super) fn extrapolate(now: &Flow, before: &Flow, ratio: f64) -> Flow {
    let ahead = |a: &Array2<f64>, b: &Array2<f64>| a + &((a - b) * ratio);
    Flow {
        u: ahead(&now.u, &before.u),
        v: ahead(&now.v, &before.v),
        p: ahead(&now.p, &before.p),
    }
}

/// One step of length dt from `state` (which is not changed): the stages in order.
pub(super) fn advance<'a>(
    ctx: &StepContext<'a>,
    solver: &mut Option<SaddlePointSolver<'a>>,
    state: &State,
    dt: f64,
    guess: Option<&Flow>,
    darcy: Option<f64>,
) -> Result<Stepped> {
    let mut times = StepTimings::default();
    let t = Instant::now();
    let stress = stress(ctx, state, dt)?;
    let assembly = assemble(ctx, solver, state, stress, dt, darcy)?;
    // The preconditioner's rows count as assembly, not set-up.
    times.assembly = t.elapsed().as_secs_f64() - assembly.handover + assembly.pc_rows;
    times.setup = assembly.handover - assembly.pc_rows;
    let t = Instant::now();
    let (flow, report) = solve(ctx, solver, assembly.stokes, state, guess)?;
    times.solve = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let carried = carry_solids(ctx, state, &flow, dt)?;
    let interior_changes = check(ctx, state, &carried)?;
    times.transport = t.elapsed().as_secs_f64();
    let Carried {
        phi,
        b,
        map,
        substeps,
        map_folds,
        ..
    } = carried;
    Ok(Stepped {
        fields: Fields { flow, phi, b, map },
        report,
        times,
        substeps,
        interior_changes,
        map_folds,
    })
}

/// The step's elastic force and the coefficients that take the stress implicitly.
pub(super) struct Stress {
    fu: Array2<f64>,
    fv: Array2<f64>,
    solid: Array2<f64>,
    viscosity: Array2<f64>,
    increment: Option<StressIncrement>,
}

/// f_e = div(s tau(B^n)) at the faces, and the step's viscosity: mu + s G dt max(1,
/// lambda_max(B^n)) ("stabilised"), or mu with the increment s G dt (grad u) diag(B^n)
/// ("linearised", `StressIncrement`). On a slab computed on the rank's window (the assembly reads
/// its own rows and the next ones) and embedded in the whole grid; then every rank agrees on the
/// viscous form (collective).
fn stress(ctx: &StepContext, state: &State, dt: f64) -> Result<Stress> {
    let (scene, model) = (ctx.scene, ctx.model);
    let g_mod = model.shear_modulus();
    let mu = scene.fluid.viscosity;
    let solid = state.phi.mapv(|p| 1.0 - p);
    let own = |g: &MacGrid| {
        let (fu, fv) = elastic_force(g, model, &solid, &state.b);
        let (viscosity, increment) = match scene.solid.stress_step {
            StressStep::Stabilised => (step_viscosity(g, &solid, &state.b, mu, g_mod, dt), None),
            StressStep::Linearised => (
                g.filled(mu),
                Some(StressIncrement::new(g, &solid, &state.b, g_mod, dt)),
            ),
        };
        ((fu, fv), viscosity, increment)
    };
    let ((fu, fv), viscosity, increment) = match ctx.slab.map(|d| &d.slab) {
        None => own(ctx.op.grid),
        Some(sl) => {
            let ((fu, fv), viscosity, increment) = own(&sl.grid);
            let embed =
                |f: &AnisotropicFields| f.map(|a| sl.embed(a, 0.0), |a| sl.embed_nodes(a, 0.0));
            (
                (sl.embed(&fu, 0.0), sl.embed(&fv, 0.0)),
                sl.embed(&viscosity, mu),
                increment.map(|inc| StressIncrement {
                    whole: embed(&inc.whole),
                    band: embed(&inc.band),
                }),
            )
        }
    };
    agree_on_form(ctx, &viscosity)?;
    Ok(Stress {
        fu,
        fv,
        solid,
        viscosity,
        increment,
    })
}

/// On a slab the viscosity is known near the rank's rows only (mu elsewhere): the full form
/// wherever any rank's window holds solid, so that every rank assembles the same operator (a rank
/// whose window held none took the Laplacian form and, without the preconditioner's second matrix
/// the others built, left them waiting). Collective on a slab.
fn agree_on_form(ctx: &StepContext, viscosity: &Array2<f64>) -> Result<()> {
    let mu = ctx.scene.fluid.viscosity;
    ctx.op.form.set(match ctx.slab {
        None => None,
        Some(d) => Some(
            if d.slab.comm.any_rank(viscosity.iter().any(|&m| m != mu))? {
                ViscousForm::Full
            } else {
                ViscousForm::Laplacian
            },
        ),
    });
    Ok(())
}

/// The step's operator A = A_mu + A_s (+ rho / dt, + the tether's drag) and its right-hand side
///
///   f + f_e + A_x u^n - kappa s d^n,
///
/// with A_x u^n the explicit half: (A - A_mu) u^n for the stabilised step (its drag's product
/// taken off again); for the linearised one rho / dt u^n and the increment's band part
/// (`StressIncrement`). A new solver gets the preconditioner's matrices with the system; an
/// existing one, only when it rebuilds them (`-softbed_pc_lag`), after the operator's rows went
/// to PETSc (`hand_to_solver`).
fn assemble<'a>(
    ctx: &StepContext<'a>,
    solver: &mut Option<SaddlePointSolver<'a>>,
    state: &State,
    stress: Stress,
    dt: f64,
    darcy: Option<f64>,
) -> Result<Assembly> {
    let (scene, op) = (ctx.scene, ctx.op);
    let Stress {
        mut fu,
        mut fv,
        solid,
        viscosity,
        increment,
    } = stress;
    let mass = if scene.fluid.inertia {
        scene.fluid.density / dt
    } else {
        0.0
    };
    let mut tether = match (&state.map, scene.tether_kappa()) {
        (Some(map), kappa) if kappa > 0.0 => Some(Tether::new(op.grid, map, &solid, kappa, dt)),
        _ => None,
    };
    let k_c = scene.solid.contact_stiffness;
    let g_mod = ctx.model.shear_modulus();
    if let Some(c) = (state.map.as_ref()).and_then(|m| Contact::new(op.grid, m, g_mod, k_c, dt)) {
        c.add_to(tether.get_or_insert_with(|| Tether::zero(op.grid)));
    }
    drop(solid);
    let coef = Coefficients {
        viscosity: &viscosity,
        mass,
        drag: tether.as_ref().map(|t| (&t.drag_u, &t.drag_v)),
        anisotropic: increment.as_ref().map(|inc| inc.whole.view()),
    };
    let rebuild = solver.as_ref().is_none_or(|s| s.will_rebuild());
    let mut assembled = op.assemble(coef, None, None, solver.is_none())?;
    // The right-hand side is formed again below with the step's forces, and only a new solver
    // reads the null space: neither is kept through the explicit part's products.
    assembled.system.rhs = Vec::new();
    if solver.is_some() {
        assembled.system.null_space = None;
    }
    add_explicit_half(
        ctx,
        &assembled.system,
        increment.as_ref(),
        mass,
        state,
        (&mut fu, &mut fv),
    )?;
    if let Some(t) = &tether {
        add_tether(t, scene.solid.stress_step, &state.flow, (&mut fu, &mut fv));
    }
    op.refill_right_hand_side(coef, &fu, &fv, &mut assembled.system);
    assembled.system.darcy = darcy
        .filter(|_| rebuild)
        .map(|k| op.darcy(coef, k))
        .transpose()?;
    // The step's forces are in the system now; the memory goes back before the solve.
    drop((fu, fv));
    let t = Instant::now();
    let pc_rows = hand_to_solver(ctx, solver, &mut assembled.system, rebuild, coef)?;
    Ok(Assembly {
        stokes: assembled,
        handover: t.elapsed().as_secs_f64(),
        pc_rows,
    })
}

/// The assembled step, handed to the solver.
struct Assembly {
    /// The system's right-hand side and what unpacking the solution needs (the operator's rows
    /// are PETSc's now).
    stokes: stokes::AssembledStokes,
    /// Seconds handing it to PETSc, of which `pc_rows` assembling the preconditioner's rows.
    handover: f64,
    pc_rows: f64,
}

/// A_x u^n into the forces: (A - A_mu) u^n for the stabilised step, or the operator of rho / dt
/// and the increment's band part, assembled on its own, for the linearised one.
fn add_explicit_half(
    ctx: &StepContext,
    system: &SaddlePointSystem,
    increment: Option<&StressIncrement>,
    mass: f64,
    state: &State,
    f: (&mut Array2<f64>, &mut Array2<f64>),
) -> Result<()> {
    let explicit = increment.map(|inc| {
        let none = ctx.op.grid.zeros();
        let band = Coefficients {
            viscosity: &none,
            mass,
            drag: None,
            anisotropic: Some(inc.band.view()),
        };
        ctx.op
            .assemble(band, None, None, false)
            .map(|a| a.system.matrix)
    });
    let explicit = explicit.transpose()?;
    add_explicit_viscosity(
        explicit.as_ref().unwrap_or(&system.matrix),
        explicit.is_none().then_some(ctx.a_mu),
        system.first_row,
        ctx.lay,
        &state.flow,
        ctx.slab.map_or(0, |d| d.slab.window.start),
        f,
    );
    Ok(())
}

/// The tether's force f = -kappa s d^n into the forces, and the drag's product with u^n at the
/// faces outside the solid interior (src/physics/tether.rs); for the stabilised step also the
/// drag's product with u^n that its explicit half added, taken off again.
fn add_tether(
    t: &Tether,
    stress_step: StressStep,
    flow: &Flow,
    f: (&mut Array2<f64>, &mut Array2<f64>),
) {
    let undo = f64::from(u8::from(stress_step == StressStep::Stabilised));
    for (f, force, drag, band, u) in [
        (f.0, &t.force_u, &t.drag_u, &t.band_u, &flow.u),
        (f.1, &t.force_v, &t.drag_v, &t.band_v, &flow.v),
    ] {
        ndarray::Zip::from(f)
            .and(force)
            .and(drag)
            .and(band)
            .and(u)
            .for_each(|f, &g, &k, &b, &u| *f += g - undo * k * u + b * u);
    }
}

/// The system to PETSc: a new solver from it (first step), or its values into the existing one
/// and then the preconditioner, whose rows are assembled only now: PETSc holds the operator's
/// rows once they are transferred, so they (the largest thing this rank assembled) are let go
/// first. Of the system only its right-hand side is kept. Returns the seconds spent on the
/// preconditioner's rows.
fn hand_to_solver<'a>(
    ctx: &StepContext<'a>,
    solver: &mut Option<SaddlePointSolver<'a>>,
    system: &mut SaddlePointSystem,
    rebuild: bool,
    coef: Coefficients,
) -> Result<f64> {
    let taken = std::mem::take(system);
    match solver.as_mut() {
        None => {
            *solver = Some(SaddlePointSolver::new(ctx.session, &taken, ctx.setup)?);
            system.rhs = taken.rhs;
            Ok(0.0)
        }
        Some(s) => {
            s.set_matrix(&taken)?;
            let SaddlePointSystem {
                rhs,
                schur_diagonal,
                darcy,
                ..
            } = taken;
            system.rhs = rhs;
            let t = Instant::now();
            let preconditioner = match rebuild {
                true => ctx.op.preconditioner(coef)?,
                false => None,
            };
            let pc_rows = t.elapsed().as_secs_f64();
            s.set_up(preconditioner.as_ref(), &schur_diagonal, darcy.as_ref())?;
            Ok(pc_rows)
        }
    }
}

/// Solves for (u^{n+1}, p^{n+1}) from `guess` (the extrapolated flow, else u^n): on several
/// ranks each its own rows (a slab's window then exchanged, collective). A solution with NaN or
/// Inf fails the step.
fn solve<'a>(
    ctx: &StepContext<'a>,
    solver: &mut Option<SaddlePointSolver<'a>>,
    stokes: stokes::AssembledStokes,
    state: &State,
    guess: Option<&Flow>,
) -> Result<(Flow, SolveReport)> {
    let (grid, slab) = (ctx.op.grid, ctx.slab);
    let solver = solver.as_mut().expect("handed the system before the solve");
    let (guess, scale) = (guess.unwrap_or(&state.flow), stokes.pressure_scale);
    let guess = match slab {
        None => stokes::pack(grid, guess, scale),
        Some(d) => stokes::pack_rows(grid, guess, d.slab.own_in_window(), scale),
    };
    let rhs = &stokes.system.rhs;
    // A rank's own rows are all a slab needs, and on one process they are the whole solution.
    let (x, report) = if slab.is_some() || crate::petsc::size() == 1 {
        solver.solve_own(rhs, Some(&guess))?
    } else {
        solver.solve(rhs, Some(&guess))?
    };
    drop(guess);
    let not_finite = x.iter().any(|v| !v.is_finite());
    let not_finite = match slab {
        None => not_finite,
        Some(d) => d.slab.comm.any_rank(not_finite)?,
    };
    if not_finite {
        return Err(Error::numerical(
            Failure::NotFinite,
            "the solution has NaN or Inf",
        ));
    }
    let flow = match slab {
        None => stokes::unpack(grid, &x, &stokes),
        Some(d) => window_flow(grid, d, &x, &stokes)?,
    };
    Ok((flow, report))
}

/// The solids' new phi and B, and the map when it carries them.
struct Carried {
    phi: Array2<f64>,
    /// 1 - phi as the carrier derived it.
    solid: Array2<f64>,
    b: BField,
    map: Option<ReferenceMap>,
    /// Transport sub-steps taken.
    substeps: usize,
    /// Material cells and nodes whose grad xi was folded.
    map_folds: usize,
}

/// Carries the solids over the step with u^{n+1}: the reference map, D d / Dt = u, with phi and
/// B = F F^T derived from it; or the shared transport, B <- F B F^T with F = I + dt grad u and B
/// and phi advected (in sub-steps, on a slab collective).
fn carry_solids(ctx: &StepContext, state: &State, flow: &Flow, dt: f64) -> Result<Carried> {
    let (grid, rest) = (ctx.op.grid, ctx.rest);
    if let Some(map) = &state.map {
        let mut map = map.clone();
        map.advance(grid, flow, rest, dt);
        let solid = map.solid_fraction();
        let (b, map_folds) = map.left_cauchy_green(grid);
        return Ok(Carried {
            phi: solid.mapv(|s| 1.0 - s),
            solid,
            b,
            map: Some(map),
            substeps: 1,
            map_folds,
        });
    }
    let (phi, b, substeps) = carry_shared(
        ctx.scene,
        grid,
        ctx.slab,
        flow,
        &state.b,
        &state.phi,
        dt,
        state.step.is_multiple_of(2),
        ctx.cuts,
    )?;
    Ok(Carried {
        solid: phi.mapv(|p| 1.0 - p),
        phi,
        b,
        map: None,
        substeps,
        map_folds: 0,
    })
}

/// B finite everywhere and positive definite where there is solid (`check_b`), and the cells and
/// nodes that joined or left the solid interior in the step (collective on a slab).
fn check(ctx: &StepContext, state: &State, carried: &Carried) -> Result<usize> {
    let (grid, slab) = (ctx.op.grid, ctx.slab);
    let solid = &carried.solid;
    check_b(&carried.b, solid, ctx.scene.solid.b_reset_below, slab)?;
    let part = slab.map_or(grid, |d| &d.slab.grid);
    let before = transport::held_interior(part, &state.b, || state.phi.mapv(|p| 1.0 - p));
    let after = transport::held_interior(part, &carried.b, || solid.clone());
    interior_changes_over_ranks(grid, slab, &before, &after)
}
