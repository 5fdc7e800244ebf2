//! A rigid channel whose width varies slowly, h(x) = h0 (1 + e sin(2 pi x / lambda)), against
//! lubrication theory: the volume flux per unit depth Q = Delta P / (12 mu int_0^lambda dx / h^3),
//! int_0^lambda dx / h^3 = (lambda / h0^3) (1 + e^2 / 2) / (1 - e^2)^(5/2). Its error is the
//! lubrication approximation's, O((h0 / lambda)^2) at fixed e, plus the discretisation's.

use super::{Check, Level};
use crate::analysis;
use crate::error::Result;
use crate::grid::{MacGrid, YBoundary};
use crate::petsc::{SaddlePointSolver, Session};
use crate::physics::rigid::{RigidBodies, WavyChannel};
use crate::physics::stokes;
use crate::run;
use std::time::Instant;

const CASE: &str = "lubrication";

/// Relative error of the computed flux and the wall time, for h0 = 1, lambda = 1 / ratio.
fn flux_error(
    session: &Session,
    ratio: f64,
    amplitude: f64,
    cells_per_h0: usize,
) -> Result<(f64, f64, String)> {
    let t = Instant::now();
    let (h0, mu, dp) = (1.0, 1.0, 1.0);
    let lambda = h0 / ratio;
    let dy = h0 / cells_per_h0 as f64;
    let nx = (lambda / dy).round() as usize;
    let ny = ((1.0 + amplitude) * h0 / dy).ceil() as usize + 4;
    let grid = MacGrid::new(nx, ny, lambda, ny as f64 * dy, YBoundary::Walls);
    let channel = WavyChannel {
        centre: 0.5 * grid.ly,
        h0,
        amplitude,
        wavelength: lambda,
    };
    let bodies = RigidBodies::with_channel(&grid, &[], Some(channel));
    let viscosity = grid.filled(mu);
    let assembled = stokes::assemble(
        &bodies.stokes_problem(&viscosity, 0.0, [dp / lambda, 0.0], None, None, mu),
        true,
    )?;
    let mut solver = SaddlePointSolver::new(
        session,
        &assembled.system,
        &run::shipped_solver(session, "lu.opts")?,
    )?;
    let (x, _) = solver.solve(&assembled.system.rhs, None)?;
    let flow = stokes::unpack(&grid, &x, &assembled);
    let fluxes = analysis::section_fluxes(&grid, &flow.u);
    let q = fluxes.iter().sum::<f64>() / fluxes.len() as f64;
    let e2 = amplitude * amplitude;
    let q_lub = dp * h0.powi(3) * (1.0 - e2).powf(2.5) / (12.0 * mu * lambda * (1.0 + 0.5 * e2));
    Ok((
        (q - q_lub).abs() / q_lub,
        t.elapsed().as_secs_f64(),
        format!("{nx}x{ny}"),
    ))
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let (ratios, cells): (&[f64], usize) = match level {
        // The grid error must stay below the O((h0/lambda)^2) term: at 32 cells per h0 it is ~1e-3
        // and cancels the 1e-3 lubrication error at h0/lambda = 0.05; at 64 it is ~3e-4.
        Level::Fast => (&[0.2, 0.1], 32),
        Level::Full => (&[0.2, 0.1, 0.05], 64),
    };
    let amplitude = 0.3;
    let mut errors = Vec::new();
    for &r in ratios {
        errors.push((r, flux_error(session, r, amplitude, cells)?));
    }
    let mut checks = Vec::new();
    for w in errors.windows(2) {
        let ((r0, (e0, t0, c0)), (r1, (e1, t1, c1))) = (&w[0], &w[1]);
        let order = (e0 / e1).ln() / (r0 / r1).ln();
        checks.push(Check::new(
            CASE,
            format!(
                "order of the flux error in h0/lambda, {r0} -> {r1} (errors {e0:.2e}, {e1:.2e})"
            ),
            order,
            2.0,
            "lubrication theory: the first correction is O((h0/lambda)^2)",
            0.25,
            "the grid error (~3e-4 at 64 cells per h0) is ~25% of the smallest lubrication error",
            format!("{c0}, {c1}"),
            t0 + t1,
        ));
    }
    Ok(checks)
}
