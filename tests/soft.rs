//! Soft (neo-Hookean) cylinders: the properties the time stepper must have today. See README.md
//! "What is established, and what is not" for what is not yet established (steady state at large beta, convergence).

use softbed::analysis::surface::CREASE_STRETCH;
use softbed::petsc::Session;
use softbed::run::shipped_solver;
use softbed::scene::{self, Scene};
use softbed::stepper;

/// The shipped config `configs/NAME` with the overrides `sets`.
fn config(name: &str, sets: &[&str]) -> Scene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(name);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    scene::load(Some(&path), &sets).unwrap().scene
}

fn soft_cylinder(sets: &[&str]) -> Scene {
    config("soft_cylinder.toml", sets)
}

/// The soft 8 x 9 bed config at 20 cells per D, `steps` steps, no VTK.
fn small_bed(steps: usize) -> Scene {
    let steps = format!("time.max_steps={steps}");
    config(
        "bed_8x9.toml",
        &["lattice.cells_per_diameter=20", &steps, "output.vtk=false"],
    )
}

/// Equal to round-off, cell by cell.
fn assert_same(a: &ndarray::Array2<f64>, b: &ndarray::Array2<f64>) {
    assert!(a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() < 1e-14));
}

/// B = I to round-off everywhere.
fn assert_identity(b: &softbed::physics::solid::BField) {
    assert!(b
        .xx
        .iter()
        .chain(b.yy.iter())
        .all(|&x| (x - 1.0).abs() < 1e-14));
    assert!(b.xy.iter().all(|&x| x.abs() < 1e-14));
}

/// Time-steps a soft scene with the default recipe, from rest.
fn run_soft(scene: &Scene) -> stepper::SoftSolution {
    let session = Session::get().unwrap();
    stepper::run(
        scene,
        &session,
        &shipped_solver(&session, "schur_hypre.opts").unwrap(),
        &mut (),
        None,
    )
    .unwrap()
}

#[test]
fn reference_map_at_rest_stays_at_rest() {
    // With the reference map, phi and B are derived from the displacement d: no drive keeps d = 0,
    // so phi keeps its first value and B = I, to round-off, over a thousand steps.
    let scene = soft_cylinder(&[
        "drive.pressure_drop=0",
        "domain.cells_x=24",
        "domain.cells_y=24",
        "solid.band=\"reference-map\"",
        "time.dt=0.004",
        "time.max_time=4.5",
    ]);
    let first = soft_cylinder(&[
        "drive.pressure_drop=0",
        "domain.cells_x=24",
        "domain.cells_y=24",
        "solid.band=\"reference-map\"",
        "time.max_steps=1",
    ]);
    let phi0 = run_soft(&first).state.phi;
    let sol = run_soft(&scene);
    assert!(sol.state.step >= 1000, "{} steps", sol.state.step);
    assert_same(&sol.state.phi, &phi0);
    assert_identity(&sol.state.b);
    let map = sol.state.map.as_ref().expect("the reference map is kept");
    assert!(map
        .sheets
        .iter()
        .flat_map(|s| s.dx.iter().chain(s.dy.iter()))
        .all(|&d| d.is_nan() || d.abs() < 1e-14));
    // The solid is the cylinder: the ramp's solid area is the circle's.
    let g = &sol.grid;
    let area: f64 = sol.state.phi.iter().map(|p| (1.0 - p) * g.dx * g.dy).sum();
    let exact = std::f64::consts::PI * scene.cylinders[0].radius.powi(2);
    // The ramp is exact for a straight interface; the curvature error is second order in h / R.
    let tol = (g.dx / scene.cylinders[0].radius).powi(2);
    assert!((area - exact).abs() < tol * exact, "{area} vs {exact}");
}

#[test]
fn no_drive_means_rest_for_thousands_of_steps() {
    let scene = soft_cylinder(&[
        "drive.pressure_drop=0",
        "domain.cells_x=24",
        "domain.cells_y=24",
        "time.dt=0.002",
        "time.max_time=4.5",
    ]);
    let sol = run_soft(&scene);
    assert!(sol.state.step >= 2000, "{} steps", sol.state.step);
    // B = I, u = 0 and phi unchanged to round-off: nothing drives the solid.
    let phi0 = softbed::geometry::solid_fraction(
        &sol.grid,
        &scene.cylinders,
        softbed::geometry::Stagger::Cell,
    )
    .mapv(|s| 1.0 - s);
    assert_identity(&sol.state.b);
    assert!(sol
        .state
        .flow
        .u
        .iter()
        .chain(sol.state.flow.v.iter())
        .all(|&x| x.abs() < 1e-14));
    assert_same(&sol.state.phi, &phi0);
    assert!(sol.steady(), "{}", sol.reason);
}

#[test]
fn the_first_step_from_rest_keeps_the_transport_bound_of_its_own_flow() {
    // From rest the first step has no flow to read its bound from and tries 0.1 mu/G, which on
    // the soft channel at beta = 3 carries the interface 4.7 times the bound (cfl 0.25 cells):
    // the step is taken again with the bound of its own flow. The second step's dt, read from
    // the first step's flow, is then no shorter than the first's over 1.5 (the retake factor),
    // where the first step taken as it came gave 0.21 of it.
    let scene = config(
        "soft_channel.toml",
        &[
            "drive.pressure_drop=3",
            "time.max_steps=2",
            "output.vtk=false",
        ],
    );
    let sol = run_soft(&scene);
    assert!(sol.steps_retaken >= 1, "{}", sol.steps_retaken);
    let (dt1, dt2) = (sol.history[0].dt, sol.history[1].dt);
    assert!(dt1 < 0.1, "first dt {dt1}");
    assert!(dt2 >= dt1 / 1.5, "dt {dt1} then {dt2}");
}

#[test]
fn stiff_solid_approaches_the_rigid_cylinder() {
    // G = 100, Delta P = 1: beta = 0.01. The soft cylinder is resolved by its volume fraction (a band
    // of about one cell) where the rigid one has a sharp boundary: at 34 cells per D they differ by
    // the shift of the effective surface, at most one cell in 17 of the radius. k ~ (gap)^3 in the
    // narrowest gap (0.25 of the height here) makes that at most about 3 x (1/17) x (R / gap) = 18%;
    // the assertion is 5%, a measured 3.2% at the time of writing.
    let rigid = {
        let session = Session::get().unwrap();
        softbed::steady::solve(
            &soft_cylinder(&["solid.model=rigid", "drive.pressure_drop=1"]),
            &session,
            &shipped_solver(&session, "schur_hypre.opts").unwrap(),
        )
        .unwrap()
    };
    let scene = soft_cylinder(&[
        "solid.shear_modulus=100",
        "drive.pressure_drop=1",
        "time.max_time=1",
    ]);
    let soft = run_soft(&scene);
    let rel = (soft.permeability - rigid.permeability).abs() / rigid.permeability;
    assert!(
        rel < 0.05,
        "soft k {} rigid k {} ({rel:.3})",
        soft.permeability,
        rigid.permeability
    );
    // Nearly undeformed: B stays close to I.
    assert!(soft.min_eig_b > 0.95, "{}", soft.min_eig_b);
}

#[test]
fn an_anchored_soft_cylinder_at_small_beta_comes_to_rest() {
    // beta = 0.01 (G = 1, Delta P = 0.01), the linear response, comes to a true steady state: q
    // changes by less than time.steady_tol = 1e-4 over two windows of 2 mu/G and the solid's own
    // speed (on the faces between two cells of solid interior) falls below 1e-4 of the interstitial
    // speed. Measured: steady at G t / mu = 99.2 in 4 mu/G steps (112 before the band's two switches
    // were removed, docs/notebook/2026-12-24-soft-solids.md "Where the jumps come from"; 164 before the interior's B was
    // stretched by the interior's own shear alone, `transport::solid_velocity_gradient`). Before the faces that the core's
    // surface nearly touches were held with it, the core of radius 0.5 R, whose surface passes
    // through face centres on this grid, held them by a ghost 1000 times stiffer than the solid:
    // the solid's speed fell by a factor 0.6 per 100 mu/G and was 7e-4 of the interstitial speed at
    // 600.
    let scene = soft_cylinder(&[
        "drive.pressure_drop=0.01",
        "time.dt_max_settled=\"4 mu/G\"",
        "time.max_time=\"400 mu/G\"",
    ]);
    let sol = run_soft(&scene);
    assert!(sol.steady(), "{}", sol.reason);
    assert!(
        sol.state.t < 200.0,
        "steady only at G t / mu = {}",
        sol.state.t
    );
    assert_solid_at_rest(&sol, "beta 0.01");
}

/// The steady test's solid speed at the end of `sol`: at most 1e-4 of the interstitial speed.
fn assert_solid_at_rest(sol: &stepper::SoftSolution, what: &str) {
    let ratio = sol.solid_speed_ratio.expect("a run of two windows or more");
    assert!(
        ratio <= 1e-4,
        "{what}: solid speed {ratio:.3e} of the interstitial speed"
    );
}

#[test]
fn an_anchored_soft_cylinder_comes_to_rest_beyond_the_linear_response() {
    // beta = 1 and 2 (G = 1), where the shell is strained by order one (B's smallest eigenvalue
    // 0.45 and 0.23), come to a true steady state by both tests. Measured at 34 cells per D: steady
    // at G t / mu = 35.9 and 43.7, q = 5.2901e-3 and 1.05610e-2. Before the centres' shear was taken
    // from the solid's own corners, a corner on the band carried the fluid's slip into the
    // outermost interior ring, and neither came to rest by G t / mu = 200 (q still changing by
    // 0.27% per 100 mu/G at beta = 1, the solid at 2.6e-3 of the interstitial speed).
    for dp in [1.0, 2.0] {
        let scene = soft_cylinder(&[&format!("drive.pressure_drop={dp}"), "time.max_time=100"]);
        let sol = run_soft(&scene);
        assert!(sol.steady(), "beta {dp}: {}", sol.reason);
        assert_solid_at_rest(&sol, &format!("beta {dp}"));
        assert!(
            sol.min_eig_b > 0.0 && sol.min_eig_b < 0.7,
            "beta {dp}: {}",
            sol.min_eig_b
        );
        // Its surface is compressed along itself downstream (measured: to 0.834 and 0.721), but
        // nowhere as far as the stretch at which a neo-Hookean surface creases.
        let stretch = sol.surface.min.expect("a surface");
        assert!(
            stretch > CREASE_STRETCH && stretch < 1.0 && sol.surface.past_crease == 0,
            "beta {dp}: {:?}",
            sol.surface
        );
    }
}

#[test]
fn the_reference_map_holds_the_anchored_cylinder_to_a_true_steady_state() {
    // beta = 1 with the map and the linearised stress step, 17 cells per D: after the loading
    // transient a slow grid-scale mode decays (docs/notebook/2026-12-24-soft-solids.md "The reference map on the
    // anchored cylinder"; its time doubles with the resolution), and the run ends steady by both
    // tests. Measured: at G t / mu = 546.2 in 555 steps, k = 4.9671e-3 (5.1483e-3 at 34 cells
    // per D, 5.2406e-3 at 68). One body throughout.
    let scene = soft_cylinder(&[
        "solid.band=\"reference-map\"",
        "solid.stress_step=\"linearised\"",
        "domain.cells_x=34",
        "domain.cells_y=34",
        "time.max_time=1000",
    ]);
    let sol = run_soft(&scene);
    assert!(sol.steady(), "{}", sol.reason);
    assert_solid_at_rest(&sol, "the map at beta 1");
    assert!(
        sol.min_eig_b > 0.0 && sol.min_eig_b < 0.7,
        "{}",
        sol.min_eig_b
    );
    let bodies = softbed::analysis::solid_bodies(&sol.grid, &sol.state.phi);
    assert_eq!(bodies, 1, "the solid is in {bodies} pieces");
}

#[test]
fn the_reference_map_ends_steady_with_its_surface_past_the_creasing_stretch() {
    // beta = 3 with the map and the stabilised step, 17 cells per D: the upstream surface is
    // compressed along itself past 0.65, and the run still ends steady by both tests, in one
    // piece. Measured: at G t / mu = 334.4 in 564 steps, the surface at 0.631 with 8 cells past
    // the creasing stretch (at 34 cells per D: 1539.1, 0.633, 10 cells).
    let scene = soft_cylinder(&[
        "solid.band=\"reference-map\"",
        "drive.pressure_drop=3",
        "domain.cells_x=34",
        "domain.cells_y=34",
        "time.max_time=1000",
    ]);
    let sol = run_soft(&scene);
    assert!(sol.steady(), "{}", sol.reason);
    assert_solid_at_rest(&sol, "the map at beta 3");
    let stretch = sol.surface.min.expect("a surface");
    assert!(
        stretch < CREASE_STRETCH && sol.surface.past_crease > 0,
        "{:?}",
        sol.surface
    );
    let bodies = softbed::analysis::solid_bodies(&sol.grid, &sol.state.phi);
    assert_eq!(bodies, 1, "the solid is in {bodies} pieces");
}

#[test]
fn the_soft_channel_at_128_cells_comes_to_rest_with_the_automatic_step() {
    // Two half-cylinders on the walls at beta = 1. Measured: steady at G t / mu = 148.8 (401
    // steps). Before the band went to I smoothly across the reset level and the interior was held,
    // nodes crossing either level set the solid moving again every 45-50 mu/G, and at 400 it still
    // moved at 1.8e-4 of the interstitial speed (steady only with steps of at most 0.15 mu/G).
    let scene = config(
        "soft_channel.toml",
        &[
            "domain.cells_x=128",
            "domain.cells_y=128",
            "time.max_time=300",
            "output.vtk=false",
        ],
    );
    let sol = run_soft(&scene);
    assert!(sol.steady(), "{}", sol.reason);
    assert_solid_at_rest(&sol, "128 cells, beta 1");
}

#[test]
fn a_run_that_does_not_settle_says_when_its_surface_is_past_the_creasing_stretch() {
    // beta = 3 at 34 cells per D: the downstream surface is compressed along itself to 0.636 by
    // G t / mu = 5.5 (0.633 at 200, not steady; docs/notebook/2026-12-24-soft-solids.md "The surface reaches the creasing stretch"), below the 0.65 at
    // which a neo-Hookean surface creases. A run stopped by time.max_time says so.
    let sol = run_soft(&soft_cylinder(&[
        "drive.pressure_drop=3",
        "time.max_time=10",
    ]));
    assert!(!sol.steady(), "{}", sol.reason);
    let stretch = sol.surface.min.expect("a surface");
    assert!(
        stretch < CREASE_STRETCH && sol.surface.past_crease > 0,
        "{:?}",
        sol.surface
    );
    assert!(sol.reason.contains("creases"), "{}", sol.reason);
}

#[test]
fn large_beta_keeps_b_positive_definite() {
    // G = 0.5, Delta P = 50 (beta = 100) at 17 cells per D for a few relaxation times: a hard case.
    // Whatever the flow does, B stays symmetric positive definite and det B = 1 in the solid
    // interior is kept within the upwind mixing error.
    let scene = soft_cylinder(&[
        "solid.shear_modulus=0.5",
        "drive.pressure_drop=50",
        "domain.cells_x=34",
        "domain.cells_y=34",
        "time.max_time=4",
    ]);
    let sol = run_soft(&scene);
    assert!(sol
        .history
        .iter()
        .all(|r| r.min_eig_b > 0.0 && r.darcy_flux.is_finite()));
    assert!(sol.state.step > 10);
}

#[test]
fn stiff_solid_with_a_step_ten_times_its_relaxation_time_stays_stable() {
    // G = 50, dt = 0.2 = 10 mu / G: the explicit elastic stress alone is unstable beyond 2 mu / G;
    // the implicit elastic viscosity keeps the step stable.
    let at = |dt: &str| {
        soft_cylinder(&[
            "solid.shear_modulus=50",
            "drive.pressure_drop=5",
            "domain.cells_x=34",
            "domain.cells_y=34",
            &format!("time.dt={dt}"),
            "time.max_time=20",
        ])
    };
    let sol = run_soft(&at("0.2"));
    assert_eq!(sol.retries, 0);
    assert!(
        sol.history
            .iter()
            .all(|r| r.darcy_flux.is_finite() && r.min_eig_b > 0.5),
        "{:?}",
        sol.history.last()
    );
    // At a = G dt / mu = 10 the scheme damps the elastic mode it excites only by about
    // sqrt(a / (1 + a)) per step: q swings by +-10% around its value for the first few mu/G x 100
    // (at t = 4 the two runs below sit at different phases of that swing, 7% apart). The stabilisation
    // cancels at rest, so once the swing has died out both step sizes approach the same state: at
    // t = 20 (about 110 steps of 10 mu/G) within 5% of dt = 2.5 mu/G (0.6% when this was written).
    let reference = run_soft(&at("0.05"));
    let (q, q_ref) = (sol.measures.darcy_flux, reference.measures.darcy_flux);
    assert!((q - q_ref).abs() < 0.05 * q_ref, "{q} vs {q_ref}");
}

#[test]
fn cylinders_near_contact_run_and_report_merges() {
    // Two soft cylinders one cell apart: they may merge as they deform; the run must neither fail
    // silently nor lose positive definiteness, and it counts merged bodies.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/soft_cylinder.toml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.25\n",
        "[[cylinders]]\nx = 0.3\ny = 0.5\nradius = 0.19\n\n[[cylinders]]\nx = 0.7\ny = 0.5\nradius = 0.19\n",
    );
    let loaded = scene::parse(
        &text,
        None,
        &[
            "domain.cells_x=34".into(),
            "domain.cells_y=34".into(),
            "time.max_time=3".into(),
        ],
    )
    .unwrap();
    assert_eq!(loaded.scene.cylinders.len(), 2);
    let sol = run_soft(&loaded.scene);
    assert!(sol
        .history
        .iter()
        .all(|r| r.min_eig_b > 0.0 && r.darcy_flux.is_finite()));
    let bodies = softbed::analysis::solid_bodies(&sol.grid, &sol.state.phi);
    assert!((1..=2).contains(&bodies), "{bodies} bodies");
}

#[test]
fn the_soft_bed_recipes_give_the_answer_of_the_default_one() {
    // The soft 8 x 9 bed at 20 cells per D, four steps: BiCGStab (configs/schur_hypre_bcgs.opts)
    // and BiCGStab with the Darcy part of the Schur preconditioner (configs/schur_darcy_bcgs.opts,
    // the soft bed configs' recipe) against FGMRES with the default preconditioner.
    let scene = small_bed(4);
    let session = Session::get().unwrap();
    let run = |recipe: &str| {
        let setup = shipped_solver(&session, recipe).unwrap();
        let s = stepper::run(&scene, &session, &setup, &mut (), None).unwrap();
        assert_eq!(s.state.step, 4);
        assert!(s.last_report.as_ref().unwrap().true_relative_residual <= 1e-9);
        let iterations: usize = s.history.iter().map(|r| r.ksp_iterations).sum();
        (s.measures.darcy_flux, iterations)
    };
    let (fgmres, _) = run("schur_hypre.opts");
    let (bcgs, bcgs_its) = run("schur_hypre_bcgs.opts");
    let (darcy, darcy_its) = run("schur_darcy_bcgs.opts");
    // Each step's solve stops at relative residual 1e-9 (1e-8 on q, as in verify rigid-cylinder);
    // four steps add up at most.
    for (name, q) in [("bcgs", bcgs), ("darcy", darcy)] {
        assert!(
            (fgmres - q).abs() <= 4e-8 * fgmres.abs(),
            "{name}: {q:e} vs {fgmres:e}"
        );
    }
    // The Darcy part removes the slow pressure modes: at least twice fewer iterations.
    assert!(
        2 * darcy_its <= bcgs_its,
        "{darcy_its} iterations with the Darcy part against {bcgs_its}"
    );
}

/// Relative range of q over the rows with t >= from.
fn q_range(sol: &stepper::SoftSolution, from: f64) -> f64 {
    let q: Vec<f64> = sol
        .history
        .iter()
        .filter(|h| h.t >= from)
        .map(|h| h.darcy_flux)
        .collect();
    let (lo, hi) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    (hi - lo) / hi
}

#[test]
fn the_band_moving_with_the_solid_keeps_the_flux_where_the_sliding_fluid_wears_it_away() {
    // beta = 1 at 34 cells per D to G t / mu = 200. Carried by the mixture velocity, the band is
    // dragged along the surface by the fluid sliding past it, and the solid yields (q ranges over
    // 6.4% from t = 40 on). Carried with the solid, q stays within 1% from t = 40 on (the rigid
    // limit of the soft channel, at a like resolution, is 1% off: the drift is below the
    // interface's own error; measured 1.4e-5, the cylinder is at rest from t = 36 on), and the
    // solid's area is kept.
    let run = |carrier: &str| {
        run_soft(&soft_cylinder(&[
            "drive.pressure_drop=1",
            "time.max_time=200",
            // Run to the end: carried with the solid, the cylinder is steady at t = 36.
            "time.steady_tol=1e-15",
            "output.vtk=false",
            &format!("solid.interface_velocity=\"{carrier}\""),
        ]))
    };
    let solid = run("solid");
    let mixture = run("mixture");
    let held = q_range(&solid, 40.0);
    let worn = q_range(&mixture, 40.0);
    eprintln!("q range from t = 40 on: solid carrier {held:.3e}, mixture {worn:.3e}");
    assert!(held < 0.01, "solid carrier: q range {held}");
    assert!(worn > 0.05, "mixture carrier: q range {worn}");
    let a0 = softbed::geometry::solid_fraction(
        &solid.grid,
        &soft_cylinder(&[]).cylinders,
        softbed::geometry::Stagger::Cell,
    )
    .sum();
    let a = solid.state.phi.iter().map(|p| 1.0 - p).sum::<f64>();
    // Conservative up to the clipped overshoots of traces of solid (transport::COURANT_TRACE).
    assert!((a - a0).abs() < 1e-6 * a0, "solid area {a} at first {a0}");
}

#[test]
fn a_lagged_preconditioner_gives_the_same_flux_with_fewer_set_ups() {
    // The soft 8 x 9 bed at 20 cells per D, eight steps, the bed configs' recipe
    // (configs/schur_darcy_bcgs.opts) rebuilding its preconditioner every step against keeping one
    // for up to four steps (-softbed_pc_lag 4).
    let scene = small_bed(8);
    let session = Session::get().unwrap();
    let (_, recipe) = scene::SHIPPED_OPTIONS
        .iter()
        .find(|(n, _)| *n == "schur_darcy_bcgs.opts")
        .unwrap();
    // The recipe with its lag replaced (the last value in a file wins), under a prefix of its own.
    let with_lag = |lag: usize| {
        let prefix = format!("lag{lag}_");
        let text = format!("{recipe}\n-softbed_pc_lag {lag}\n");
        let file =
            softbed::io::TempFile::write(&format!("{prefix}.opts"), text.as_bytes()).unwrap();
        session
            .options()
            .insert_file(file.path(), Some(&prefix))
            .unwrap();
        softbed::petsc::SolverSetup {
            prefix,
            options_file: None,
        }
    };
    let (every, lagged) = (with_lag(1), with_lag(4));
    let run = |setup: &softbed::petsc::SolverSetup| {
        let s = stepper::run(&scene, &session, setup, &mut (), None).unwrap();
        assert_eq!(s.state.step, 8);
        assert!(s.last_report.as_ref().unwrap().true_relative_residual <= 1e-9);
        (s.measures.darcy_flux, s.preconditioner_setups)
    };
    let (q_every, setups_every) = run(&every);
    let (q_lagged, setups_lagged) = run(&lagged);
    assert_eq!(setups_every, 8);
    // Eight solves, four per preconditioner at most (more set-ups if the iterations grew).
    assert!((2..8).contains(&setups_lagged), "{setups_lagged} set-ups");
    // Each solve stops at relative residual 1e-9 (1e-8 on q); eight steps add up at most.
    assert!(
        (q_every - q_lagged).abs() <= 8e-8 * q_every.abs(),
        "{q_lagged:e} lagged vs {q_every:e}"
    );
}

#[test]
fn a_soft_bed_shifted_by_one_lattice_period_steps_the_same() {
    // The soft 8 x 9 bed at 20 cells per D, its cylinders moved by one diameter D (the lattice
    // period along x, a whole 20 cells): the discrete problem is the same shifted, so after four
    // steps q agrees to the solves' tolerance (relative residual 1e-9 per step, 1e-8 on q, four
    // steps) and phi, shifted back by 20 cells, to that tolerance carried by the transport. The
    // bed's six missing sites make it no copy of itself under the shift: a run that ignored the
    // moved cylinders would fail. Measured: q 1.2e-11 of itself apart, phi 9.9e-11.
    let scene = small_bed(4);
    let d = scene.lattice.as_ref().unwrap().diameter;
    let cells = scene.lattice.as_ref().unwrap().cells_per_diameter;
    let mut shifted = scene.clone();
    let lx = shifted.domain.length;
    for c in shifted.cylinders.iter_mut() {
        c.x = (c.x + d).rem_euclid(lx);
    }
    let a = run_soft(&scene);
    let b = run_soft(&shifted);
    assert_eq!((a.state.step, b.state.step), (4, 4));
    let (qa, qb) = (a.measures.darcy_flux, b.measures.darcy_flux);
    assert!((qa - qb).abs() <= 4e-8 * qa.abs(), "{qa:e} vs {qb:e}");
    let nx = a.state.phi.dim().0;
    let worst = (0..nx)
        .flat_map(|i| (0..a.state.phi.dim().1).map(move |j| (i, j)))
        .map(|(i, j)| (a.state.phi[[i, j]] - b.state.phi[[(i + cells) % nx, j]]).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 4e-8, "phi differs by {worst:e}");
}

/// One cylinder held by the elastic tether alone (no core) in a cell periodic in x and y.
fn tethered_cylinder(sets: &[&str]) -> Scene {
    let text = r#"
[domain]
cells_x = 32
cells_y = 32
y_boundary = "periodic"
[drive]
pressure_drop = 1.0
[solid]
model = "neo-hookean"
core_radius_fraction = 0.0
tether_stiffness = 40.0
band = "reference-map"
[[cylinders]]
x = 0.5
y = 0.5
radius = 0.25
[output]
vtk = false
"#;
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    scene::parse(text, None, &sets).unwrap().scene
}

#[test]
fn the_tether_alone_carries_the_whole_drive_in_a_periodic_cell() {
    // With no walls and no core, nothing but the tether resists the drive: over the periodic
    // cell the viscous, elastic and pressure forces are differences that sum to zero, so the
    // tether's force at the new time level, -kappa s^n (d^n + dt u^{n+1}) in the solid interior
    // and -kappa s^n (d^n + dt (u^{n+1} - u^n)) outside it (src/physics/tether.rs), summed over
    // the x-faces, is the drive's f Lx Ly at every step, to the solver's tolerance. Taken over a
    // step restarted from a state 40 steps in (the cylinder displaced, q falling to its rest),
    // with either stress step (each takes the tether's drag's explicit half its own way).
    for step in ["stabilised", "linearised"] {
        tether_balance(&format!("solid.stress_step=\"{step}\""));
    }
}

fn tether_balance(stress_step: &str) {
    let session = Session::get().unwrap();
    let setup = shipped_solver(&session, "schur_hypre.opts").unwrap();
    let before = stepper::run(
        &tethered_cylinder(&["time.max_steps=40", stress_step]),
        &session,
        &setup,
        &mut (),
        None,
    )
    .unwrap();
    let scene = tethered_cylinder(&["time.max_steps=41", stress_step]);
    let resume = (before.state.clone(), before.history.clone());
    let after = stepper::run(&scene, &session, &setup, &mut (), Some(resume)).unwrap();
    let grid = &after.grid;
    let dt = after.state.t - before.state.t;
    let map = before.state.map.as_ref().unwrap();
    let solid = before.state.phi.mapv(|p| 1.0 - p);
    let tether = softbed::physics::tether::Tether::new(grid, map, &solid, 40.0, dt);
    let (u, u_old) = (&after.state.flow.u, &before.state.flow.u);
    let total: f64 = ndarray::Zip::from(&tether.force_u)
        .and(&tether.drag_u)
        .and(&tether.band_u)
        .and(u)
        .and(u_old)
        .fold(0.0, |sum, f, drag, band, u, u_old| {
            sum + f - drag * u + band * u_old
        })
        * grid.dx
        * grid.dy;
    let drive = scene.drive.pressure_drop / scene.domain.length * grid.lx * grid.ly;
    // The tether is loaded: at rest the integral of s d_x is the drive over kappa (a mean
    // displacement of about half the radius here).
    let displaced = map.sheets[0]
        .dx
        .iter()
        .zip(solid.iter())
        .map(|(d, s)| d.max(0.0) * s)
        .sum::<f64>()
        * grid.dx
        * grid.dy;
    assert!(
        displaced > 0.5 * drive / 40.0,
        "{stress_step}: mean displacement {displaced}"
    );
    assert!(
        (-total - drive).abs() <= 1e-6 * drive,
        "{stress_step}: tether force {} against the drive {drive}",
        -total
    );
}
