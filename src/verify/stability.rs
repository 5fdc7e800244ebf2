//! The hard cases of the soft solver, each of which must end in one of its documented ways: a
//! steady state, the time limit with finite q and positive definite B throughout, or a stop whose
//! message names the cause (and, for a failed solve, with the last good state kept). A NaN, an
//! indefinite B or an unexplained error fails the check.
//!
//! 1. G = 0.5, Delta P = 50 (beta = 100) on a 3 x 3 bed at 34 cells per D;
//! 2. G = 50 with dt = 10 mu/G on the soft cylinder at 34 cells per D;
//! 3. two soft cylinders one cell apart (they may merge);
//! 4. inertia on (rho = 1);
//! 5. a linear solve limited to 2 iterations: the run must stop with "did not converge", after its
//!    retries, and the last good state must round-trip through a checkpoint.

use super::{parse_scene as parse, Check, Level};
use crate::error::{Error, Result};
use crate::grid::MacGrid;
use crate::petsc::{Session, SolverSetup};
use crate::scene::{self, Scene};
use crate::stepper::{self, Observer, State};
use std::time::Instant;

const CASE: &str = "stability";
const SOFT_CYLINDER: &str = include_str!("../../configs/soft_cylinder.toml");

/// Causes a soft run may stop for, as its messages name them.
const NAMED_CAUSES: &[&str] = &[
    "did not converge",
    "NaN",
    "not finite",
    "positive definiteness",
    "the elastic energy jumped",
    "the elastic energy has grown",
    "the transport needed more than",
];

/// Keeps the last good state it is handed on failure.
#[derive(Default)]
struct Keep {
    failed: Option<State>,
    grid: Option<MacGrid>,
}

impl Observer for Keep {
    fn failed(&mut self, state: &State, grid: &MacGrid) -> Result<()> {
        self.failed = Some(state.clone());
        self.grid = Some(grid.clone());
        Ok(())
    }
}

/// Runs a scene and describes how it ended; `Ok(true)` if that is a documented ending.
fn outcome(session: &Session, scene: &Scene, setup: &SolverSetup) -> (bool, String) {
    let mut keep = Keep::default();
    match stepper::run(scene, session, setup, &mut keep, None) {
        Ok(sol) => {
            let finite = sol.history.iter().all(|r| r.darcy_flux.is_finite());
            let spd = sol.history.iter().all(|r| r.min_eig_b > 0.0);
            let how = if sol.steady() { "steady" } else { "time limit" };
            (
                finite && spd,
                format!(
                    "{how} at t = {:.3}, {} steps, {} retries, min eig B {:.3e}, q {:.4e}",
                    sol.state.t,
                    sol.state.step,
                    sol.retries,
                    sol.min_eig_b,
                    sol.measures.darcy_flux
                ),
            )
        }
        Err(e) => {
            let text = e.to_string();
            let named = NAMED_CAUSES.iter().any(|c| text.contains(c));
            (named && keep.failed.is_some(), format!("stopped: {text}"))
        }
    }
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let soft = crate::run::shipped_solver(session, "schur_hypre.opts")?;
    let bed_solver = crate::run::shipped_solver(session, "bed_schur.opts")?;
    let mut checks = Vec::new();
    for (name, scene, setup) in hard_cases(level, &soft, &bed_solver)? {
        let start = Instant::now();
        let (ok, how) = outcome(session, &scene, setup);
        checks.push(Check::at_least(
            CASE,
            format!("{name}: {how}"),
            if ok { 1.0 } else { 0.0 },
            1.0,
            "1 = a documented ending (steady, time limit with finite q and SPD B, or a named stop)",
            "a NaN, an indefinite B or an unexplained error is 0",
            format!("{}x{}", scene.domain.cells_x, scene.domain.cells_y),
            start.elapsed().as_secs_f64(),
        ));
    }
    checks.push(failing_solve(session)?);
    Ok(checks)
}

/// Cases 1-4 of the module's list, each with its solver.
fn hard_cases<'s>(
    level: Level,
    soft: &'s SolverSetup,
    bed_solver: &'s SolverSetup,
) -> Result<Vec<(&'static str, Scene, &'s SolverSetup)>> {
    let t_scale = match level {
        Level::Fast => 0.5,
        Level::Full => 1.0,
    };
    let bed = format!(
        "[lattice]\nkind = \"hexagonal\"\ndiameter = 0.22\ncolumns = 3\nrows = 3\ngap = 0.05\n\
         porosity = 0.42\nseed = 1\ncells_per_diameter = 34\n\n[drive]\npressure_drop = 50.0\n\n\
         [solid]\nmodel = \"neo-hookean\"\nshear_modulus = 0.5\n\n[time]\ndt = \"auto\"\n\
         max_time = {}\n\n[output]\nvtk = false\n",
        match level {
            Level::Fast => 0.5,
            Level::Full => 4.0,
        }
    );
    let two = SOFT_CYLINDER.replace(
        "[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.25\n",
        "[[cylinders]]\nx = 0.3\ny = 0.5\nradius = 0.19\n\n[[cylinders]]\nx = 0.7\ny = 0.5\nradius = 0.19\n",
    );
    let t = |v: f64| format!("time.max_time={}", v * t_scale);
    Ok(vec![
        (
            "beta = 100 (G = 0.5, Delta P = 50), 3 x 3 bed, 34 cells/D",
            parse::<&str>(&bed, &[])?,
            bed_solver,
        ),
        (
            "G = 50, dt = 10 mu/G, soft cylinder, 34 cells/D",
            parse(
                SOFT_CYLINDER,
                // beta = 0.02: slow enough that the transport limit leaves dt at 10 mu/G.
                &[
                    "solid.shear_modulus=50",
                    "drive.pressure_drop=1",
                    "time.dt=0.2",
                    &t(4.0),
                    "output.vtk=false",
                ],
            )?,
            soft,
        ),
        (
            "two soft cylinders one cell apart, 17 cells/D",
            parse(
                &two,
                &[
                    "domain.cells_x=34",
                    "domain.cells_y=34",
                    &t(3.0),
                    "output.vtk=false",
                ],
            )?,
            soft,
        ),
        (
            "inertia on (rho = 1), soft cylinder, 12 cells/D",
            parse(
                SOFT_CYLINDER,
                &[
                    "domain.cells_x=24",
                    "domain.cells_y=24",
                    "fluid.inertia=true",
                    &t(2.0),
                    "output.vtk=false",
                ],
            )?,
            soft,
        ),
    ])
}

/// Case 5: a solve that cannot converge must stop the run with that reason and keep its last
/// good state, which must survive a checkpoint round trip unchanged.
fn failing_solve(session: &Session) -> Result<Check> {
    let start = Instant::now();
    let text = format!(
        "{}\n-ksp_max_it 2\n",
        scene::SHIPPED_OPTIONS
            .iter()
            .find(|(n, _)| *n == "schur_hypre.opts")
            .map(|(_, t)| *t)
            .unwrap_or_default()
    );
    let opts = crate::io::TempFile::write("max-it-2.opts", text.as_bytes())?;
    let failing = SolverSetup {
        prefix: "stability_fail_".into(),
        options_file: Some(opts.path().to_path_buf()),
    };
    let scene = parse(
        SOFT_CYLINDER,
        &[
            "domain.cells_x=24",
            "domain.cells_y=24",
            "time.max_time=1",
            "output.vtk=false",
        ],
    )?;
    let mut keep = Keep::default();
    let result = stepper::run(&scene, session, &failing, &mut keep, None);
    drop(opts);
    let (ok, how) = match (result, keep.failed, keep.grid) {
        (Err(e), Some(state), Some(grid)) if e.to_string().contains("did not converge") => {
            // The kept state must survive a checkpoint round trip unchanged.
            let dir =
                std::env::temp_dir().join(format!("softbed-{}-stability", std::process::id()));
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let file = dir.join("checkpoint.json");
            crate::outputs::write_checkpoint(&file, &state, &grid, SOFT_CYLINDER, &[])?;
            let (_, back, _) = crate::outputs::read_checkpoint(&file)?;
            let _ = std::fs::remove_dir_all(&dir);
            let same = back.step == state.step
                && back.phi == state.phi
                && back.flow.u == state.flow.u
                && back.b.xx == state.b.xx
                && back.b.xy == state.b.xy
                && back.b.node_xy == state.b.node_xy;
            (
                same,
                format!(
                    "stopped at step {} with the solve's reason; checkpoint round trip {}",
                    state.step,
                    if same { "identical" } else { "DIFFERENT" }
                ),
            )
        }
        (Err(e), _, _) => (false, format!("stopped without the expected reason: {e}")),
        (Ok(_), _, _) => (
            false,
            "ran on although every solve was limited to 2 iterations".into(),
        ),
    };
    Ok(Check::at_least(
        CASE,
        format!("linear solve limited to 2 iterations: {how}"),
        if ok { 1.0 } else { 0.0 },
        1.0,
        "1 = a clear \"did not converge\" stop with the last good state kept",
        "the failure must be reported, not absorbed",
        "24x24".into(),
        start.elapsed().as_secs_f64(),
    ))
}
