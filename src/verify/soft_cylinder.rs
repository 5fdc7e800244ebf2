//! The anchored soft cylinder of `configs/soft_cylinder.toml` (neo-Hookean, D = 0.5 in a unit
//! periodic channel, rigid core of half the radius) at beta = Delta P / G = 1, from rest. The
//! soft runs have no exact steady state yet (README, "Soft solids"), so the compared quantity is
//! the Darcy flux at a fixed time, t = 10 mu/G (4 mu/G for `cargo test`): a well-defined solution
//! of the time-dependent problem that every dx and dt must approach.
//!
//! - dx: 17, 34, 68 cells per D at dt = 0.05 mu/G; the observed order from the three fluxes must be
//!   at least 1, the formal order of the volume-fraction interface.
//! - dt: 0.1, 0.05, 0.025 mu/G at 34 cells per D; the elastic-viscosity splitting and the explicit
//!   transport are first order, so the observed order must be at least 0.9 (10% below 1 for the
//!   pre-asymptotic range of three steps). It is taken on the whole history q(t), t in (0, t_end],
//!   from the discrete L2 norms of the differences between the runs at the coarse run's step ends:
//!   the error of q at one time passes through zero (at t = 5-6 mu/G here) and is then of the size
//!   of the jitter of cells crossing the interface's thresholds, so the order at t_end alone
//!   (reported) says little there.
//! - The flux rises with beta: k at beta = 2 over k at beta = 1, and 1 over 0.5, both above 1.
//! - Full level only: the two band treatments (extrapolated B and the reference map) discretise
//!   the same model, so at 68 cells per D their fluxes must agree to within the sum of their own
//!   error estimates (the change of each from 34 to 68 cells per D).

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
    let band = "extrapolate";
    let setup = crate::run::shipped_solver(session, "schur_hypre.opts")?;
    let mut checks = Vec::new();

    // dx: D = 0.5, so 17, 34, 68 cells per D are 34, 68, 136 cells across the unit cell.
    let (qx, wall) = three_runs(
        session,
        &setup,
        [34, 68, 136].map(|cells| scene(cells, 0.05, t_end, 1.0, band)),
        |sol| sol.measures.darcy_flux,
    )?;
    checks.push(Check::at_least(
        CASE,
        format!(
            "dx order of q(t = {t_end}), 17/34/68 cells/D (q = {:.6e}, {:.6e}, {:.6e})",
            qx[0], qx[1], qx[2]
        ),
        order(qx),
        1.0,
        "formal order of the volume-fraction interface",
        "the interface band is first order in dx; a lower observed order means the answer is not converging as designed",
        "34^2, 68^2, 136^2".into(),
        wall,
    ));

    // dt at 34 cells per D.
    let ([r0, r1, r2], wall) = three_runs(
        session,
        &setup,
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

    // The flux rises with beta (at G = 1, Delta P = beta), 34 cells per D.
    let t = Instant::now();
    let k = |dp: f64| -> Result<f64> {
        Ok(flux(session, &setup, &scene(68, 0.05, t_end, dp, band)?)?.0 / dp)
    };
    let (k05, k1, k2) = (k(0.5)?, qt[1], k(2.0)?);
    let wall = t.elapsed().as_secs_f64();
    for (name, ratio) in [
        ("k(beta 1) / k(beta 0.5)", k1 / k05),
        ("k(beta 2) / k(beta 1)", k2 / k1),
    ] {
        checks.push(Check::at_least(
            CASE,
            format!("{name} at t = {t_end}"),
            ratio,
            1.0,
            "the paper: a soft bed's permeability rises with Delta P / G",
            "the solid yields to the flow, so its channels open",
            "68^2".into(),
            wall / 2.0,
        ));
    }

    if level == Level::Full {
        let t = Instant::now();
        let (q_map_34, _) = flux(
            session,
            &setup,
            &scene(68, 0.05, t_end, 1.0, "reference-map")?,
        )?;
        let (q_map_68, _) = flux(
            session,
            &setup,
            &scene(136, 0.05, t_end, 1.0, "reference-map")?,
        )?;
        let allowed = (q_map_68 - q_map_34).abs() + (qx[2] - qx[1]).abs();
        checks.push(Check::new(
            CASE,
            format!("q(t = {t_end}) with band = \"reference-map\" at 68 cells/D"),
            q_map_68,
            qx[2],
            "the same run with band = \"extrapolate\"",
            allowed / qx[2],
            "the sum of both treatments' error estimates (their change from 34 to 68 cells per D)",
            "136^2".into(),
            t.elapsed().as_secs_f64(),
        ));
    }
    Ok(checks)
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
