//! A neo-Hookean layer bonded to a wall (`configs/shear_layer.toml`): thickness h = 1/4 on the
//! bottom wall of a channel of height H = 1, driven by f = Delta P / Lx on the whole mixture. Its
//! steady state is exact at any strain (LARGE_DEFORMATION.md "An exact large-strain check"): the
//! solid at rest, the interface flat, in the layer the shear strain
//!
//!     gamma(y) = f ((h + H)/2 - y) / G,    B = [[1 + gamma^2, gamma], [gamma, 1]],
//!
//! and Poiseuille flow in the gap, q = f (H - h)^3 / (12 mu H). The wall strain gamma_w =
//! f (h + H) / (2 G) is set to 1, 5 and 20 by f (G = 1).
//!
//! - Each run must end steady by both tests at `time.steady_tol` = 1e-6.
//! - Errors: q against the exact flux; B_xy and B_xx at the cells wholly inside the layer against
//!   gamma and 1 + gamma^2 at their centres (largest error over gamma_w and gamma_w^2).
//! - Orders, from the two finest grids, each its formal order less 10% for the pre-asymptotic
//!   range: q at least 1.8 (the interface lies on a cell face at rest and the stencils are second
//!   order); B at least 0.9, since its largest error is at the last cell inside the layer, whose
//!   central difference reaches into the band where d is extrapolated linearly (a one-sided,
//!   first-order difference there; quadratic extrapolation inverts the map in the band). The
//!   error of q on the finest grid must be at most its change from the next coarser one (a
//!   convergent scheme's bound).
//! - The scene takes the stress increment on the new velocity (`stress_step = "linearised"`).
//!   Full level: the paper's shared phi/B transport (`band = "extrapolate"`) and the map with the
//!   isotropic stabilisation (`stress_step = "stabilised"`) on the same grids, their errors, time
//!   to steady and steps reported beside.

use super::{Check, Level};
use crate::error::Result;
use crate::petsc::{Session, SolverSetup};
use crate::scene::Scene;
use crate::stepper::{self, SoftSolution, Stop};
use std::time::Instant;

const CASE: &str = "shear-layer";
const SCENE: &str = include_str!("../../configs/shear_layer.toml");
/// The layer's thickness and the channel's height in the shipped scene.
const H_LAYER: f64 = 0.25;
const HEIGHT: f64 = 1.0;
/// Columns of cells: the flow is uniform along x.
const COLUMNS: usize = 4;
const WALL_STRAINS: [f64; 3] = [1.0, 5.0, 20.0];
/// The end of a comparison run, in mu / G: the default map settles in about 27, and at a wall
/// strain of 20 the stabilised step at dt = mu / G inverts the map at the interface step after
/// step, so a comparison that does not settle by then is reported as not steady.
const COMPARISON_TIME: f64 = 5000.0;
/// ... or after this many steps: at a wall strain of 20 the stabilised step on 64 cells reaches
/// G t / mu = 4456 in 20000 steps (q 7% off, B_xx 22 off) and then drifts away over another
/// 100000 steps (q to 27 times its exact value, dt down to 1e-5) without a check stopping it.
const COMPARISON_STEPS: usize = 20000;

/// The body force that gives the wall strain `gamma_w` (G = 1).
fn force(gamma_w: f64) -> f64 {
    2.0 * gamma_w / (H_LAYER + HEIGHT)
}

/// The shipped scene at `cells` across H and wall strain `gamma_w`, with `band` and, when given,
/// `stress_step` (else the scene's, "linearised"); a comparison run (another band or step) ends
/// at `COMPARISON_TIME` or `COMPARISON_STEPS`.
fn scene(cells: usize, gamma_w: f64, band: &str, stress_step: Option<&str>) -> Result<Scene> {
    let length = COLUMNS as f64 * HEIGHT / cells as f64;
    let sets = vec![
        format!("domain.cells_x={COLUMNS}"),
        format!("domain.cells_y={cells}"),
        format!("domain.length={length}"),
        format!("drive.pressure_drop={}", force(gamma_w) * length),
        format!("solid.band=\"{band}\""),
    ];
    let sets = match stress_step {
        Some(step) => [sets, vec![format!("solid.stress_step=\"{step}\"")]].concat(),
        None => sets,
    };
    let sets = if band != "reference-map" || stress_step.is_some() {
        [
            sets,
            vec![
                format!("time.max_time=\"{COMPARISON_TIME} mu/G\""),
                format!("time.max_steps={COMPARISON_STEPS}"),
            ],
        ]
        .concat()
    } else {
        sets
    };
    super::parse_scene(SCENE, &sets)
}

/// A run's errors against the exact steady state.
struct Errors {
    q_exact: f64,
    q: f64,
    b_xy: f64,
    b_xx: f64,
    run: SoftSolution,
    wall: f64,
}

fn run_case(
    session: &Session,
    setup: &SolverSetup,
    cells: usize,
    gamma_w: f64,
    band: &str,
    stress_step: Option<&str>,
) -> Result<Errors> {
    let t = Instant::now();
    let sc = scene(cells, gamma_w, band, stress_step)?;
    let run = stepper::run(&sc, session, setup, &mut (), None)?;
    let f = force(gamma_w);
    let q_exact = f * (HEIGHT - H_LAYER).powi(3) / (12.0 * sc.fluid.viscosity * HEIGHT);
    let (grid, b) = (&run.grid, &run.state.b);
    let (mut b_xy, mut b_xx) = (0.0f64, 0.0f64);
    for j in 0..grid.ny {
        // Cells wholly inside the layer.
        if (j + 1) as f64 * grid.dy > H_LAYER + 1e-12 {
            break;
        }
        let gamma = f * ((H_LAYER + HEIGHT) / 2.0 - grid.y_centre(j));
        for i in 0..grid.nx {
            let bij = b.at(i, j);
            b_xy = b_xy.max((bij.xy - gamma).abs() / gamma_w);
            b_xx = b_xx.max((bij.xx - 1.0 - gamma * gamma).abs() / (gamma_w * gamma_w));
        }
    }
    Ok(Errors {
        q_exact,
        q: (run.measures.darcy_flux - q_exact).abs() / q_exact,
        b_xy,
        b_xx,
        run,
        wall: t.elapsed().as_secs_f64(),
    })
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let grids: &[usize] = match level {
        Level::Fast => &[16, 32, 64],
        Level::Full => &[32, 64, 128],
    };
    let setup = crate::run::shipped_solver(session, "schur_hypre.opts")?;
    let mut checks = Vec::new();
    for gamma_w in WALL_STRAINS {
        checks.extend(map_checks(session, &setup, grids, gamma_w)?);
        if level == Level::Full {
            checks.extend(comparison_checks(session, &setup, grids, gamma_w));
        }
    }
    Ok(checks)
}

/// The map with the linearised stress step at wall strain `gamma_w` on each grid: steady, the
/// observed orders of the q and B errors, and q against the exact steady state.
fn map_checks(
    session: &Session,
    setup: &SolverSetup,
    grids: &[usize],
    gamma_w: f64,
) -> Result<Vec<Check>> {
    let mut checks = Vec::new();
    let mut errors = Vec::new();
    for &cells in grids {
        let e = run_case(session, setup, cells, gamma_w, "reference-map", None)?;
        let end = match e.run.stop {
            Stop::Steady => format!("steady at G t / mu = {:.1}", e.run.state.t),
            _ => e.run.reason.clone(),
        };
        checks.push(Check::at_least(
            CASE,
            format!(
                "steady at gamma_w = {gamma_w}: {end} ({} steps; errors q {:.3e}, B_xy {:.3e}, B_xx {:.3e})",
                e.run.state.step, e.q, e.b_xy, e.b_xx
            ),
            f64::from(u8::from(e.run.stop == Stop::Steady)),
            1.0,
            "the exact steady state exists at any strain",
            "1 when the run ends steady by both tests at time.steady_tol = 1e-6",
            format!("{cells} cells across H"),
            e.wall,
        ));
        errors.push(e);
    }
    let n = errors.len();
    let (coarse, fine) = (&errors[n - 2], &errors[n - 1]);
    let cells = format!("{} and {} cells across H", grids[n - 2], grids[n - 1]);
    let wall = coarse.wall + fine.wall;
    const SECOND: &str = "second-order stencils, the interface on a cell face at rest";
    const FIRST: &str = "first order at the last cell inside the layer, whose difference \
                         reaches into the linearly extrapolated band";
    type Measure = (&'static str, fn(&Errors) -> f64, f64, &'static str);
    let measures: [Measure; 3] = [
        ("q", |e| e.q, 2.0, SECOND),
        ("B_xy", |e| e.b_xy, 1.0, FIRST),
        ("B_xx", |e| e.b_xx, 1.0, FIRST),
    ];
    for (name, of, formal, why) in measures {
        let order = (of(coarse) / of(fine)).log2();
        checks.push(Check::at_least(
            CASE,
            format!(
                "observed order of the {name} error at gamma_w = {gamma_w} ({:.3e} -> {:.3e})",
                of(coarse),
                of(fine)
            ),
            order,
            0.9 * formal,
            why,
            "the formal order, less 10% for the pre-asymptotic range",
            cells.clone(),
            wall,
        ));
    }
    checks.push(Check::new(
        CASE,
        format!("q at gamma_w = {gamma_w}"),
        fine.run.measures.darcy_flux,
        fine.q_exact,
        "the exact steady state, q = f (H - h)^3 / (12 mu H)",
        (fine.run.measures.darcy_flux - coarse.run.measures.darcy_flux).abs()
            / fine.run.measures.darcy_flux,
        "a convergent scheme's error on the finer grid is at most its change from the coarser",
        format!("{} cells across H", grids[n - 1]),
        fine.wall,
    ));
    Ok(checks)
}

/// Beside the map with the linearised step: the paper's shared transport, and the map with the
/// old stress and an isotropic stabilising viscosity; a run that stops on its own is reported as
/// such.
fn comparison_checks(
    session: &Session,
    setup: &SolverSetup,
    grids: &[usize],
    gamma_w: f64,
) -> Vec<Check> {
    let mut checks = Vec::new();
    let others = [
        ("band = \"extrapolate\"", "extrapolate", None),
        (
            "stress_step = \"stabilised\"",
            "reference-map",
            Some("stabilised"),
        ),
    ];
    for (name, band, step) in others {
        for &cells in grids {
            let t = Instant::now();
            let (what, q, wall) = match run_case(session, setup, cells, gamma_w, band, step) {
                Ok(e) => (
                    format!(
                        "{:?} at G t / mu = {:.1}, {} steps; B_xy {:.3e}, B_xx {:.3e}",
                        e.run.stop, e.run.state.t, e.run.state.step, e.b_xy, e.b_xx
                    ),
                    e.q,
                    e.wall,
                ),
                Err(err) => (
                    format!("stopped: {err}"),
                    f64::NAN,
                    t.elapsed().as_secs_f64(),
                ),
            };
            checks.push(Check::report(
                CASE,
                format!("{name} at gamma_w = {gamma_w}: q error ({what})"),
                q,
                0.0,
                "beside the reference map with the linearised stress step",
                format!("{cells} cells across H"),
                wall,
            ));
        }
    }
    checks
}
