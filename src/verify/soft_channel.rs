//! A soft channel against the lubrication channel with Winkler walls (`configs/soft_channel.toml`):
//! two neo-Hookean half-cylinders of radius 0.35, centred on the walls and anchored to them by
//! their rigid cores, leave a throat h0 = 0.3 in a unit periodic cell. The flux is measured at
//! G t / mu = 20 for beta = Delta P / G from 0.01 to 3 (at fixed G t / mu the run depends on beta
//! alone). Compared at a fixed time, not at steady states: on 64 cells the channel is steady at
//! beta = 0.01, 1 and 2 by G t / mu = 66, on 128 at beta = 1 only by 148.8 (docs/notebook/2026-12-24-soft-solids.md
//! "Where the jumps come from"), and at beta = 3 on neither (its surface past the creasing
//! stretch).
//!
//! - Rigid limit: k at beta = 0.01 and G t / mu = 100 against the same walls held rigid. The interface is first
//!   order, so the soft run's error on the finer grid is at most its change from the coarser one:
//!   that change is the tolerance.
//! - The flux rises with beta: k(beta) / k(previous beta) >= 1 for each step up in beta.
//! - The Winkler law K / K(0) = 12 f(beta / s) with s = kappa h0 / G (the paper takes s = 1) is
//!   fitted to k(beta) / k(0.01) by least squares on the logarithms. The fitted s and the share of
//!   ln(k / k(0.01)) the law leaves unexplained are reported, not judged: the law is a model of a
//!   channel, not a reference solution for this one.

use super::{Check, Level};
use crate::error::Result;
use crate::petsc::{Session, SolverSetup};
use crate::scene::{Scene, SolidModel};
use crate::theory::channel;
use crate::{steady, stepper};
use std::time::Instant;

const CASE: &str = "soft-channel";
const SCENE: &str = include_str!("../../configs/soft_channel.toml");
const BETAS: [f64; 4] = [0.01, 1.0, 2.0, 3.0];
/// G t / mu at which k(beta) is compared.
const TIME: f64 = 20.0;
/// G t / mu of the rigid-limit runs: at beta = 0.01 the solid creeps for long after loading (its
/// speed falling roughly as t^-0.7), and k with it, by 1.2% from 20 to 60 and 0.4% from 60 to 120
/// on 128 cells; by 100 the change over 2 mu/G is below 3e-4.
const RIGID_LIMIT_TIME: f64 = 100.0;

fn scene(cells: usize, beta: f64, t_end: f64) -> Result<Scene> {
    let sets = vec![
        format!("time.max_time={t_end}"),
        format!("domain.cells_x={cells}"),
        format!("domain.cells_y={cells}"),
        format!("drive.pressure_drop={beta}"),
        "output.vtk=false".to_string(),
        // Compared at the end time, not stopped earlier by the steady-state test.
        "time.steady_tol=1e-15".to_string(),
    ];
    super::parse_scene(SCENE, &sets)
}

/// Permeability of the soft channel at `beta` (G = 1), and the wall time.
fn soft_k(
    session: &Session,
    setup: &SolverSetup,
    cells: usize,
    beta: f64,
    t_end: f64,
) -> Result<(f64, f64)> {
    let t = Instant::now();
    let sol = stepper::run(&scene(cells, beta, t_end)?, session, setup, &mut (), None)?;
    Ok((sol.permeability, t.elapsed().as_secs_f64()))
}

fn rigid_k(session: &Session, cells: usize) -> Result<f64> {
    let mut rigid = scene(cells, 1.0, 1.0)?;
    rigid.solid.model = SolidModel::Rigid;
    let setup = crate::run::shipped_solver(session, "lu.opts")?;
    Ok(steady::solve(&rigid, session, &setup)?.permeability)
}

/// ln of the Winkler law's k(beta) / k(beta0) at stiffness s = kappa h0 / G.
fn law(beta: f64, beta0: f64, s: f64) -> f64 {
    (channel::f(beta / s) / channel::f(beta0 / s)).ln()
}

/// Least-squares fit of s to ln(k_i / k_0): a scan over s from 1e-2 to 1e4, then golden-section
/// refinement around the best point. Returns s and the rms residual over the rms of ln(k_i / k_0).
pub fn fit_stiffness(betas: &[f64], ks: &[f64]) -> (f64, f64) {
    let data: Vec<(f64, f64)> = betas[1..]
        .iter()
        .zip(&ks[1..])
        .map(|(&b, &k)| (b, (k / ks[0]).ln()))
        .collect();
    let cost = |ln_s: f64| -> f64 {
        data.iter()
            .map(|&(b, y)| (y - law(b, betas[0], ln_s.exp())).powi(2))
            .sum()
    };
    let (lo, hi, n) = ((1e-2f64).ln(), (1e4f64).ln(), 240);
    let step = (hi - lo) / n as f64;
    let best = (0..=n)
        .map(|i| lo + i as f64 * step)
        .min_by(|a, b| cost(*a).total_cmp(&cost(*b)))
        .unwrap_or(0.0);
    let (mut a, mut b) = (best - step, best + step);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if cost(c) < cost(d) {
            b = d
        } else {
            a = c
        }
    }
    let ln_s = 0.5 * (a + b);
    let signal: f64 = data.iter().map(|&(_, y)| y * y).sum();
    (ln_s.exp(), (cost(ln_s) / signal).sqrt())
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let grids: &[usize] = match level {
        Level::Fast => &[64],
        Level::Full => &[64, 128],
    };
    let setup = crate::run::shipped_solver(session, "schur_hypre.opts")?;
    let mut checks = Vec::new();

    // Rigid limit on the finest grid of the level, with the coarser grid for the error estimate.
    let t = Instant::now();
    let fine = if level == Level::Fast { 128 } else { 256 };
    let (k_coarse, _) = soft_k(session, &setup, fine / 2, BETAS[0], RIGID_LIMIT_TIME)?;
    let (k_fine, _) = soft_k(session, &setup, fine, BETAS[0], RIGID_LIMIT_TIME)?;
    let k_rigid = rigid_k(session, fine)?;
    checks.push(Check::new(
        CASE,
        format!(
            "k at beta = {}, G t/mu = {RIGID_LIMIT_TIME}, {} cells/h0, against rigid walls",
            BETAS[0],
            0.3 * fine as f64
        ),
        k_fine,
        k_rigid,
        "the same throat held rigid (one steady solve, LU)",
        (k_fine - k_coarse).abs() / k_rigid,
        &format!(
            "first-order interface: the error on the finer grid is at most the change from the \
             coarser (k = {k_coarse:.6e} at {}^2)",
            fine / 2
        ),
        format!("{fine}^2"),
        t.elapsed().as_secs_f64(),
    ));

    for &cells in grids {
        let (mut ks, mut wall) = (Vec::new(), Vec::new());
        for &beta in &BETAS {
            let (k, w) = soft_k(session, &setup, cells, beta, TIME)?;
            ks.push(k);
            wall.push(w);
        }
        for i in 1..BETAS.len() {
            checks.push(Check::at_least(
                CASE,
                format!(
                    "k(beta {}) / k(beta {}) at G t/mu = {TIME} (k = {:.6e})",
                    BETAS[i],
                    BETAS[i - 1],
                    ks[i]
                ),
                ks[i] / ks[i - 1],
                1.0,
                "the Winkler law: the channel opens as the pressure rises",
                "the soft walls yield to the flow, so the flux per unit Delta P must not fall",
                format!("{cells}^2"),
                wall[i],
            ));
        }
        let (s, misfit) = fit_stiffness(&BETAS, &ks);
        let total: f64 = wall.iter().sum();
        checks.push(Check::report(
            CASE,
            "Winkler fit: kappa h0 / G".into(),
            s,
            1.0,
            "the paper's choice kappa h0 = G; fitted to k(beta) / k(0.01) by least squares on ln",
            format!("{cells}^2"),
            total,
        ));
        checks.push(Check::report(
            CASE,
            "Winkler fit: unexplained share of ln(k / k(0.01))".into(),
            misfit,
            0.0,
            "rms residual of the fit over the rms of ln(k / k(0.01)); 0 if the law's shape fits",
            format!("{cells}^2"),
            0.0,
        ));
    }
    Ok(checks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_the_stiffness_of_exact_winkler_data() {
        let betas = [0.01, 0.5, 1.0, 2.0, 3.0];
        for s in [0.3, 1.0, 7.0, 40.0] {
            let ks: Vec<f64> = betas.iter().map(|&b| 2.5 * channel::f(b / s)).collect();
            let (fit, misfit) = fit_stiffness(&betas, &ks);
            // The golden-section bracket shrinks to ~1e-16 in ln s; the cost is flat near its
            // minimum, so s is found to about sqrt(eps).
            assert!((fit - s).abs() <= 1e-6 * s, "s {s}: fitted {fit}");
            assert!(misfit <= 1e-6, "s {s}: misfit {misfit}");
        }
    }
}
