//! The anchored soft cylinder of `configs/soft_cylinder.toml` (neo-Hookean, D = 0.5 in a unit
//! periodic channel, rigid core of half the radius) at beta = Delta P / G = 1, from rest.
//!
//! - Steady states: at beta = 0.5, 1 and 2 (G = 1, 34 cells per D, automatic dt) the run must stop
//!   as steady by both tests (q's change over two windows of 2 mu/G and the solid interior's speed
//!   against the interstitial speed, each at most `time.steady_tol` = 1e-4); the flux rises with
//!   beta (checked) and the permeability's change with beta is reported.
//! - dx: the steady flux at beta = 1 on 17, 34, 68 cells per D; the observed order from the three
//!   must be at least 1, the formal order of the volume-fraction interface.
//! - dt: 0.1, 0.05, 0.025 mu/G at 34 cells per D, on the transient: the elastic-viscosity
//!   splitting and the explicit transport are first order, so the observed order must be at least
//!   0.9 (10% below 1 for the pre-asymptotic range of three steps). It is taken on the whole history
//!   q(t), t in (0, t_end] (t_end = 10 mu/G, 4 for `cargo test`), from the discrete L2 norms of the
//!   differences between the runs at the coarse run's step ends: the error of q at one time passes
//!   through zero (at t = 5-6 mu/G here) and is then of the size of the jitter of cells crossing
//!   the interface's thresholds, so the order at t_end alone (reported) says little there.
//! - Full level only: the two band treatments (extrapolated B and the reference map) discretise
//!   the same model, so at 68 cells per D their fluxes at t = 10 mu/G must agree to within the sum
//!   of their own error estimates (the change of each from 34 to 68 cells per D).

use super::{Check, Level};
use crate::error::Result;
use crate::petsc::{Session, SolverSetup};
use crate::scene::Scene;
use crate::stepper::{self, SoftSolution};
use std::time::Instant;

const CASE: &str = "soft-cylinder";
const SCENE: &str = include_str!("../../configs/soft_cylinder.toml");

fn scene(cells: usize, dt: f64, t_end: f64, pressure_drop: f64, band: &str) -> Result<Scene> {
    let sets = vec![
        format!("domain.cells_x={cells}"),
        format!("domain.cells_y={cells}"),
        format!("drive.pressure_drop={pressure_drop}"),
        format!("time.dt={dt}"),
        format!("time.max_time={t_end}"),
        format!("solid.band=\"{band}\""),
        "output.vtk=false".to_string(),
        // Compared at the end time, not stopped earlier by the steady-state test.
        "time.steady_tol=1e-15".to_string(),
    ];
    super::parse_scene(SCENE, &sets)
}

/// The scene run to its steady state: automatic dt, the config's steady test, a hard stop at
/// G t / mu = 200 (reported as not steady).
fn steady_scene(cells: usize, pressure_drop: f64) -> Result<Scene> {
    let sets = vec![
        format!("domain.cells_x={cells}"),
        format!("domain.cells_y={cells}"),
        format!("drive.pressure_drop={pressure_drop}"),
        "time.dt=\"auto\"".to_string(),
        "time.max_time=\"200 mu/G\"".to_string(),
        "output.vtk=false".to_string(),
    ];
    super::parse_scene(SCENE, &sets)
}

/// What the steady checks read of a run.
struct Steady {
    q: f64,
    steady: bool,
    /// The steady test's measures at the end: q's change over the last window and the solid
    /// interior's speed over the interstitial speed.
    q_change: f64,
    solid_speed: f64,
    t: f64,
}

fn steady_run(session: &Session, setup: &SolverSetup, scene: &Scene) -> Result<(Steady, f64)> {
    let (sol, wall) = timed(session, setup, scene)?;
    Ok((
        Steady {
            q: sol.measures.darcy_flux,
            steady: sol.steady(),
            q_change: sol.q_change.unwrap_or(f64::NAN),
            solid_speed: sol.solid_speed_ratio.unwrap_or(f64::NAN),
            t: sol.state.t,
        },
        wall,
    ))
}

/// A run of `scene`, and its wall time.
fn timed(session: &Session, setup: &SolverSetup, scene: &Scene) -> Result<(SoftSolution, f64)> {
    let t = Instant::now();
    let sol = stepper::run(scene, session, setup, &mut (), None)?;
    Ok((sol, t.elapsed().as_secs_f64()))
}

/// Darcy flux at the end time, and the wall time.
fn flux(session: &Session, setup: &SolverSetup, scene: &Scene) -> Result<(f64, f64)> {
    let (sol, wall) = timed(session, setup, scene)?;
    Ok((sol.measures.darcy_flux, wall))
}

/// What `take` reads from each of three runs, and their total wall time.
fn three_runs<T>(
    session: &Session,
    setup: &SolverSetup,
    scenes: [Result<Scene>; 3],
    take: impl Fn(&SoftSolution) -> T,
) -> Result<([T; 3], f64)> {
    let mut wall = 0.0;
    let [a, b, c] = scenes;
    let mut one = |scene: Result<Scene>| -> Result<T> {
        let (sol, w) = timed(session, setup, &scene?)?;
        wall += w;
        Ok(take(&sol))
    };
    let taken = [one(a)?, one(b)?, one(c)?];
    Ok((taken, wall))
}

/// The flux after each step of a run, with the time it was reached.
fn flux_history(sol: &SoftSolution) -> Vec<(f64, f64)> {
    sol.history.iter().map(|r| (r.t, r.darcy_flux)).collect()
}

/// Observed order from three values at refinement ratio 2.
fn order(q: [f64; 3]) -> f64 {
    ((q[0] - q[1]).abs() / (q[1] - q[2]).abs()).log2()
}

/// Observed order of three flux histories at time steps in the ratio 2: log2 of the ratio of the
/// discrete L2 norms of q(dt) - q(dt / 2) and q(dt / 2) - q(dt / 4), over the end times of the
/// coarsest run's steps, which the finer runs reach as well (None if they do not, as a
/// retried step may make them).
fn history_order(runs: &[Vec<(f64, f64)>; 3]) -> Option<f64> {
    let at = |run: &[(f64, f64)], t: f64| {
        run.iter()
            .find(|(s, _)| (s - t).abs() <= 1e-9 * t.abs().max(1.0))
            .map(|&(_, q)| q)
    };
    let (mut coarse, mut fine) = (0.0, 0.0);
    for &(t, q0) in &runs[0] {
        let (q1, q2) = (at(&runs[1], t)?, at(&runs[2], t)?);
        coarse += (q0 - q1).powi(2);
        fine += (q1 - q2).powi(2);
    }
    Some(0.5 * (coarse / fine).log2())
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let t_end = match level {
        Level::Fast => 4.0,
        Level::Full => 10.0,
    };
    let setup = crate::run::shipped_solver(session, "schur_hypre.opts")?;
    let mut checks = steady_checks(session, &setup)?;
    checks.push(dx_check(session, &setup)?);
    let (dt, q_34) = dt_checks(session, &setup, t_end)?;
    checks.extend(dt);
    if level == Level::Full {
        checks.push(band_check(session, &setup, t_end, q_34)?);
    }
    Ok(checks)
}

/// Steady states at beta = 0.5, 1, 2 (G = 1, Delta P = beta), 34 cells per D (68 cells across):
/// both steady tests met, and the flux rising with beta.
fn steady_checks(session: &Session, setup: &SolverSetup) -> Result<Vec<Check>> {
    let mut checks = Vec::new();
    let mut at_beta = Vec::new();
    for beta in [0.5, 1.0, 2.0] {
        let scene = steady_scene(68, beta)?;
        let tol = scene.time.steady_tol;
        let (st, wall) = steady_run(session, setup, &scene)?;
        let when = if st.steady {
            format!("steady at G t / mu = {:.1}", st.t)
        } else {
            format!("NOT steady by G t / mu = {:.1}", st.t)
        };
        for (what, value) in [
            ("q's change over the last 2 mu/G", st.q_change),
            (
                "the solid interior's speed over the interstitial speed",
                st.solid_speed,
            ),
        ] {
            checks.push(Check::new(
                CASE,
                format!("beta {beta}: {what} at the end ({when})"),
                value,
                0.0,
                "a true steady state: no change, the solid at rest",
                tol,
                "time.steady_tol, the steady test's own bound",
                "68^2".into(),
                wall / 2.0,
            ));
        }
        at_beta.push((beta, st.q));
    }
    for pair in at_beta.windows(2) {
        let ((b0, q0), (b1, q1)) = (pair[0], pair[1]);
        checks.push(Check::at_least(
            CASE,
            format!("steady q(beta {b1}) / q(beta {b0}), G = 1"),
            q1 / q0,
            1.0,
            "the issue: the flux rises with Delta P / G",
            "a soft solid that the flow deforms still passes more flux at a larger drive",
            "68^2".into(),
            0.0,
        ));
        checks.push(Check::report(
            CASE,
            format!("steady k(beta {b1}) / k(beta {b0})"),
            (q1 / b1) / (q0 / b0),
            1.0,
            "this cylinder's shell, pushed downstream round its core, narrows the channel a \
             little: k falls by 0.5% from beta 0.01 to 2 at 34 cells per D",
            "68^2".into(),
            0.0,
        ));
    }

    Ok(checks)
}

/// The steady q's observed order in dx. D = 0.5, so 17, 34, 68 cells per D are 34, 68, 136 cells
/// across the unit cell.
fn dx_check(session: &Session, setup: &SolverSetup) -> Result<Check> {
    let mut qx = [0.0; 3];
    let mut wall = 0.0;
    let mut all_steady = true;
    for (k, cells) in [34, 68, 136].into_iter().enumerate() {
        let (st, w) = steady_run(session, setup, &steady_scene(cells, 1.0)?)?;
        qx[k] = st.q;
        all_steady &= st.steady;
        wall += w;
    }
    Ok(Check::at_least(
        CASE,
        format!(
            "dx order of the steady q, 17/34/68 cells/D (q = {:.6e}, {:.6e}, {:.6e}{})",
            qx[0],
            qx[1],
            qx[2],
            if all_steady { "" } else { "; NOT all steady" }
        ),
        if all_steady { order(qx) } else { f64::NAN },
        1.0,
        "formal order of the volume-fraction interface",
        "the interface band is first order in dx; a lower observed order means the answer is not converging as designed",
        "34^2, 68^2, 136^2".into(),
        wall,
    ))
}

/// The observed order in dt of q(t) on the transient at 34 cells per D, and that run's q at
/// t_end with dt = 0.05 mu/G.
fn dt_checks(session: &Session, setup: &SolverSetup, t_end: f64) -> Result<(Vec<Check>, f64)> {
    let band = "extrapolate";
    let mut checks = Vec::new();
    let ([r0, r1, r2], wall) = three_runs(
        session,
        setup,
        [0.1, 0.05, 0.025].map(|dt| scene(68, dt, t_end, 1.0, band)),
        |sol| (sol.measures.darcy_flux, flux_history(sol)),
    )?;
    let qt = [r0.0, r1.0, r2.0];
    let runs = [r0.1, r1.1, r2.1];
    checks.push(Check::at_least(
        CASE,
        format!("dt order of q(t), 0 < t <= {t_end}, dt = 0.1/0.05/0.025 mu/G"),
        history_order(&runs).unwrap_or(f64::NAN),
        0.9,
        "first-order splitting of the elastic viscosity and explicit transport",
        "order 1 expected; 10% below 1 allowed for three steps not yet in the asymptotic range",
        "68^2".into(),
        wall,
    ));
    checks.push(Check::report(
        CASE,
        format!(
            "dt order of q(t = {t_end}) alone (q = {:.6e}, {:.6e}, {:.6e})",
            qt[0], qt[1], qt[2]
        ),
        order(qt),
        1.0,
        "at one time the error may pass through zero; the history's order is the check",
        "68^2".into(),
        0.0,
    ));
    Ok((checks, r1.0))
}

/// q(t_end) with the reference map against the shared transport at 68 cells per D, within the
/// sum of both treatments' change from 34 to 68 cells per D (`q_34`: the shared transport's at
/// 34).
fn band_check(session: &Session, setup: &SolverSetup, t_end: f64, q_34: f64) -> Result<Check> {
    let t = Instant::now();
    let at_68 = |band: &str| -> Result<f64> {
        Ok(flux(session, setup, &scene(136, 0.05, t_end, 1.0, band)?)?.0)
    };
    let q_68 = at_68("extrapolate")?;
    let (q_map_34, _) = flux(
        session,
        setup,
        &scene(68, 0.05, t_end, 1.0, "reference-map")?,
    )?;
    let q_map_68 = at_68("reference-map")?;
    let allowed = (q_map_68 - q_map_34).abs() + (q_68 - q_34).abs();
    Ok(Check::new(
        CASE,
        format!("q(t = {t_end}) with band = \"reference-map\" at 68 cells/D"),
        q_map_68,
        q_68,
        "the same run with band = \"extrapolate\"",
        allowed / q_68,
        "the sum of both treatments' error estimates (their change from 34 to 68 cells per D)",
        "136^2".into(),
        t.elapsed().as_secs_f64(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// q(t; dt) = e^-t + c(t) dt^p at the end of each step up to t = 4.
    fn run(dt: f64, p: i32) -> Vec<(f64, f64)> {
        let steps = (4.0 / dt).round() as usize;
        (1..=steps)
            .map(|k| {
                let t = k as f64 * dt;
                (t, (-t).exp() + (t - 2.0) * dt.powi(p))
            })
            .collect()
    }

    #[test]
    fn the_history_order_is_the_order_of_the_step_even_where_the_error_passes_through_zero() {
        for p in [1, 2] {
            let runs = [run(0.1, p), run(0.05, p), run(0.025, p)];
            let order = history_order(&runs).expect("the runs share the coarse step ends");
            assert!((order - p as f64).abs() < 1e-9, "p {p}: {order}");
        }
    }

    #[test]
    fn histories_that_miss_the_coarse_step_ends_have_no_order() {
        let mut fine = run(0.025, 1);
        fine.retain(|&(t, _)| (t - 2.0).abs() > 1e-6);
        assert_eq!(history_order(&[run(0.1, 1), run(0.05, 1), fine]), None);
    }
}
