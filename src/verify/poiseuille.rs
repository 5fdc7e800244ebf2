//! Plane Poiseuille flow between walls driven by Delta P / Lx.
//!
//! Continuum: u(y) = f/(2 mu) y (H - y), Q = f H^3 / (12 mu). With ghost-cell walls (u_ghost = -u)
//! the scheme's exact solution is the shifted parabola u_j = f/(2 mu) (y_j (H - y_j) + dy^2 / 4):
//! the second difference is exact on it and the ghost condition holds. Its midpoint-rule flux is
//! Q (1 + 2/N^2), so the error against the continuum is exactly 2/N^2: second order.

use super::{Check, Level};
use crate::error::Result;
use crate::petsc::Session;
use crate::scene::Scene;
use crate::{run, steady};
use std::time::Instant;

const CASE: &str = "poiseuille";

fn channel(cells_y: usize) -> Scene {
    let mut s = Scene::default();
    s.domain.length = 1.0;
    s.domain.height = 1.0;
    s.domain.cells_x = 4;
    s.domain.cells_y = cells_y;
    s.drive.pressure_drop = 1.0;
    s.output.vtk = false;
    s
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let lu = run::shipped_solver(session, "lu.opts")?;
    let sizes: &[usize] = match level {
        Level::Fast => &[8, 16, 32],
        Level::Full => &[8, 16, 32, 64, 128],
    };
    let mut checks = Vec::new();
    let mut errors = Vec::new();
    for &n in sizes {
        let t = Instant::now();
        let scene = channel(n);
        let sol = steady::solve(&scene, session, &lu)?;
        let wall = t.elapsed().as_secs_f64();
        let (f, mu, h) = (
            scene.drive.pressure_drop / scene.domain.length,
            scene.fluid.viscosity,
            scene.domain.height,
        );
        let dy = h / n as f64;
        let q_exact = f * h * h / (12.0 * mu);
        let cells = format!("{}x{n}", scene.domain.cells_x);
        // Every face against the discrete solution.
        let mut worst = 0.0f64;
        let peak = f / (2.0 * mu) * (h * h / 4.0 + dy * dy / 4.0);
        for ((_, j), &u) in sol.flow.u.indexed_iter() {
            let y = (j as f64 + 0.5) * dy;
            let exact = f / (2.0 * mu) * (y * (h - y) + dy * dy / 4.0);
            worst = worst.max((u - exact).abs() / peak);
        }
        checks.push(Check::new(
            CASE,
            "max |u - u_discrete| / max u".into(),
            worst,
            0.0,
            "the scheme's exact solution (shifted parabola)",
            1e-10,
            "machine precision: MUMPS LU with FGMRES rtol 1e-12",
            cells.clone(),
            wall,
        ));
        checks.push(Check::new(
            CASE,
            "Darcy flux q".into(),
            sol.measures.darcy_flux,
            q_exact * (1.0 + 2.0 / (n * n) as f64),
            "exact discrete flux Q(1 + 2/N^2) / H",
            1e-10,
            "machine precision: the discrete answer is exact",
            cells.clone(),
            wall,
        ));
        errors.push((n, (sol.measures.darcy_flux - q_exact).abs() / q_exact));
    }
    for w in errors.windows(2) {
        let ((n0, e0), (n1, e1)) = (w[0], w[1]);
        let order = (e0 / e1).ln() / (n1 as f64 / n0 as f64).ln();
        checks.push(Check::new(
            CASE,
            format!("observed order of q, N = {n0} -> {n1}"),
            order,
            2.0,
            "second-order scheme (error exactly 2/N^2)",
            1e-6,
            "the error is 2/N^2 to machine precision, so the order is 2 to rounding",
            format!("4x{n0}, 4x{n1}"),
            0.0,
        ));
    }
    Ok(checks)
}
