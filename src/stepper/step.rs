//! One step of the time-stepping: stress, assembly, solve, carrying the solids and the checks.

use super::*;

/// `now + ratio (now - before)`: the flow one step of `ratio` times the last step's length ahead.
pub(super) fn extrapolate(now: &Flow, before: &Flow, ratio: f64) -> Flow {
    let ahead = |a: &Array2<f64>, b: &Array2<f64>| a + &((a - b) * ratio);
    Flow {
        u: ahead(&now.u, &before.u),
        v: ahead(&now.v, &before.v),
        p: ahead(&now.p, &before.p),
    }
}

/// One step of length dt from `state`: the new time level's fields (the state itself is not changed).
#[allow(clippy::too_many_arguments)]
pub(super) fn advance<'s>(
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

/// A step's new fields, before the caller's checks take them into the state.
pub(super) struct Fields {
    pub(super) flow: Flow,
    pub(super) phi: Array2<f64>,
    pub(super) b: BField,
    pub(super) map: Option<ReferenceMap>,
}
