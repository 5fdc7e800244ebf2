//! A rigid cylinder in a doubly periodic unit cell (a square array), solid fraction 0.2: every
//! shipped options file must give the permeability of the direct solve to within what its
//! relative tolerance allows.

use super::{Check, Level};
use crate::error::Result;
use crate::geometry::Cylinder;
use crate::grid::YBoundary;
use crate::petsc::Session;
use crate::scene::{Scene, SHIPPED_OPTIONS};
use crate::{run, steady};
use std::time::Instant;

const CASE: &str = "rigid-cylinder";

pub fn cell(cells: usize) -> Scene {
    let mut s = Scene::default();
    s.domain.length = 1.0;
    s.domain.height = 1.0;
    s.domain.cells_x = cells;
    s.domain.cells_y = cells;
    s.domain.y_boundary = YBoundary::Periodic;
    let radius = (0.2 / std::f64::consts::PI).sqrt();
    s.cylinders = vec![Cylinder {
        x: 0.5,
        y: 0.5,
        radius,
    }];
    s.output.vtk = false;
    s
}

pub fn run(session: &Session, level: Level) -> Result<Vec<Check>> {
    let cells = match level {
        Level::Fast => 48,
        Level::Full => 128,
    };
    let scene = cell(cells);
    let t = Instant::now();
    let direct = steady::solve(&scene, session, &run::shipped_solver(session, "lu.opts")?)?;
    let direct_wall = t.elapsed().as_secs_f64();
    let mut checks = Vec::new();
    for (name, _) in SHIPPED_OPTIONS.iter().filter(|(n, _)| *n != "lu.opts") {
        let t = Instant::now();
        let sol = steady::solve(&scene, session, &run::shipped_solver(session, name)?)?;
        checks.push(Check::new(
            CASE,
            format!("permeability k with {name} ({} its)", sol.report.iterations),
            sol.permeability,
            direct.permeability,
            &format!("MUMPS LU (lu.opts), {direct_wall:.2} s"),
            1e-8,
            "the iterative recipes stop at relative residual 1e-9; 1e-8 allows a factor 10 from residual to k",
            format!("{cells}x{cells}"),
            t.elapsed().as_secs_f64(),
        ));
    }
    Ok(checks)
}
