//! One steady Stokes solve of a scene with rigid bodies: no time stepping.

use crate::analysis::{self, FlowMeasures};
use crate::geometry::{solid_fraction, Stagger};
use crate::grid::MacGrid;
use crate::petsc::{SaddlePointSolver, Session, SolveReport, SolverSetup};
use crate::physics::{rigid, stokes};
use crate::scene::Scene;
use ndarray::Array2;
use std::time::Instant;

#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Timings {
    /// Geometry and matrix assembly in Rust.
    pub assembly: f64,
    /// PETSc matrix creation and preconditioner set-up (KSPSetUp).
    pub setup: f64,
    /// KSPSolve.
    pub solve: f64,
}

pub struct SteadySolution {
    pub grid: MacGrid,
    pub flow: stokes::Flow,
    /// Fluid fraction at cell centres (1 fluid, 0 solid), from exact area fractions.
    pub phi: Array2<f64>,
    pub measures: FlowMeasures,
    pub permeability: f64,
    pub report: SolveReport,
    pub timings: Timings,
    /// ||b - A x|| / ||b|| of the returned solution, recomputed with PETSc's MatMult.
    pub true_relative_residual: f64,
}

/// Assembles and solves the scene's steady Stokes problem with the solver of `setup`.
pub fn solve(
    scene: &Scene,
    session: &Session,
    setup: &SolverSetup,
) -> crate::error::Result<SteadySolution> {
    let t0 = Instant::now();
    let grid = scene.grid();
    let mu = scene.fluid.viscosity;
    let phi = solid_fraction(&grid, &scene.cylinders, Stagger::Cell).mapv(|s| 1.0 - s);
    let viscosity = grid.filled(mu);
    let bodies = rigid::RigidBodies::new(&grid, &scene.cylinders);
    let body_force = [scene.drive.pressure_drop / scene.domain.length, 0.0];
    let problem = bodies.stokes_problem(&viscosity, 0.0, body_force, None, None, mu);
    let part = stokes::partition(session, &grid)?;
    let mut assembled = stokes::assemble_part(&problem, true, &part)?;
    let darcy_wanted = session.options().flag(&format!(
        "-{}{}",
        setup.prefix,
        crate::stepper::DARCY_OPTION
    ))?;
    // The Kozeny-Carman estimate of the cylinders: one solve, nothing measured before it.
    let area = scene.domain.length * scene.domain.height;
    assembled.system.darcy = darcy_wanted
        .then(|| stokes::darcy_operator_permeability(None, &scene.cylinders, area))
        .flatten()
        .map(|k| stokes::darcy_part(&problem, &part, k))
        .transpose()?;
    let assembly = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let mut solver = SaddlePointSolver::new(session, &assembled.system, setup)?;
    if darcy_wanted && !solver.takes_darcy {
        crate::stepper::warn_darcy_not_taken(&setup.prefix);
    }
    // PETSc holds the rows now: of the system only the right-hand side is read below.
    let rhs = std::mem::take(&mut assembled.system).rhs;
    let setup_time = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let (x, report) = solver.solve(&rhs, None)?;
    let solve_time = t2.elapsed().as_secs_f64();
    // Its matrices, hypre and Krylov vectors go before the solution is unpacked.
    drop((rhs, solver));

    let true_relative_residual = report.true_relative_residual;
    let flow = stokes::unpack(&grid, &x, &assembled);
    let measures = analysis::measure(&grid, &flow, &phi);
    let permeability = analysis::permeability(
        measures.darcy_flux,
        mu,
        scene.domain.length,
        scene.drive.pressure_drop,
    );
    Ok(SteadySolution {
        grid,
        flow,
        phi,
        measures,
        permeability,
        report,
        timings: Timings {
            assembly,
            setup: setup_time,
            solve: solve_time,
        },
        true_relative_residual,
    })
}
