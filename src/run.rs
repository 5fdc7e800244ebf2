//! `softbed run`: one scene, from its file to the outputs in DIR.

use crate::error::{Error, Result};
use crate::io::{self, vtk};
use crate::petsc::{self, Session, SolverSetup};
use crate::scene::{self, LoadedScene, OptionsSource};
use crate::steady::{self, SteadySolution, Timings};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `summary.json` holds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub softbed: String,
    pub scene: String,
    pub options_file: String,
    pub darcy_flux: f64,
    pub permeability: f64,
    pub porosity: f64,
    pub pressure_drop: f64,
    pub viscosity: f64,
    pub cells_x: usize,
    pub cells_y: usize,
    pub unknowns: usize,
    pub ksp_type: String,
    pub pc_type: String,
    pub ksp_iterations: usize,
    pub ksp_reason: String,
    pub ksp_residual_norm: f64,
    pub true_relative_residual: f64,
    pub inner_solves: Vec<(String, String)>,
    pub max_divergence: f64,
    pub flux_spread: f64,
    pub timings: Timings,
    pub wall_seconds: f64,
    pub unused_petsc_options: Vec<String>,
}

/// The options file a scene names, as a path PETSc can read (a shipped file compiled into softbed is
/// written to a temporary file first). Returns the path and how to name it in reports.
pub fn options_path(loaded: &LoadedScene) -> Result<(PathBuf, String)> {
    match scene::resolve_options_file(loaded)? {
        OptionsSource::File(p) => {
            let shown = p.display().to_string();
            Ok((p, shown))
        }
        OptionsSource::Shipped { name, text } => {
            let p = std::env::temp_dir().join(format!("softbed-{}-{name}", std::process::id()));
            io::write_atomic(&p, text.as_bytes())?;
            Ok((p, format!("configs/{name} (built in)")))
        }
    }
}

/// Runs a scene: initialises PETSc with the scene's options file, then `PETSC_OPTIONS`, then
/// `petsc_args` (later wins), solves, and writes summary.json, petsc_options.txt, scene.toml and
/// fields.vtr into `out`. Nothing in `out` is replaced unless the solve succeeded.
pub fn run(loaded: &LoadedScene, out: &Path, petsc_args: &[String]) -> Result<Summary> {
    let start = Instant::now();
    let (opts, shown) = options_path(loaded)?;
    petsc::initialize(petsc_args, Some(&opts))?;
    let session = Session::get()?;
    let s = &loaded.scene;
    eprintln!(
        "softbed: {} | {} x {} cells, {} cylinders, Delta P = {} | solver {}",
        loaded.name(),
        s.domain.cells_x,
        s.domain.cells_y,
        s.cylinders.len(),
        s.drive.pressure_drop,
        shown
    );
    let sol = steady::solve(s, &session, &SolverSetup::default())?;
    let options = session.options();
    let effective = options.effective()?;
    let unused = options.unused()?;
    for u in &unused {
        eprintln!(
            "warning: PETSc option {u} was set but never used (misspelt, or for another solver)"
        );
    }
    let summary = summarise(loaded, &shown, &sol, unused, start.elapsed().as_secs_f64());
    write_outputs(loaded, out, &sol, &summary, &effective)?;
    if opts.starts_with(std::env::temp_dir()) {
        let _ = std::fs::remove_file(&opts);
    }
    Ok(summary)
}

fn summarise(
    loaded: &LoadedScene,
    options_file: &str,
    sol: &SteadySolution,
    unused: Vec<String>,
    wall: f64,
) -> Summary {
    let s = &loaded.scene;
    Summary {
        softbed: crate::version(),
        scene: loaded.name(),
        options_file: options_file.to_string(),
        darcy_flux: sol.measures.darcy_flux,
        permeability: sol.permeability,
        porosity: sol.measures.porosity,
        pressure_drop: s.drive.pressure_drop,
        viscosity: s.fluid.viscosity,
        cells_x: s.domain.cells_x,
        cells_y: s.domain.cells_y,
        unknowns: 3 * sol.grid.cells(),
        ksp_type: sol.report.ksp_type.clone(),
        pc_type: sol.report.pc_type.clone(),
        ksp_iterations: sol.report.iterations,
        ksp_reason: sol.report.reason.clone(),
        ksp_residual_norm: sol.report.residual_norm,
        true_relative_residual: sol.true_relative_residual,
        inner_solves: sol.report.inner.clone(),
        max_divergence: sol.measures.max_divergence,
        flux_spread: sol.measures.flux_spread,
        timings: sol.timings,
        wall_seconds: wall,
        unused_petsc_options: unused,
    }
}

fn write_outputs(
    loaded: &LoadedScene,
    out: &Path,
    sol: &SteadySolution,
    summary: &Summary,
    effective: &str,
) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let scene_text = toml::to_string_pretty(&loaded.scene)
        .map_err(|e| Error::Usage(format!("cannot write the scene: {e}")))?;
    io::write_atomic(
        &out.join("scene.toml"),
        format!("# The scene as run, with every default and override.\n{scene_text}").as_bytes(),
    )?;
    io::write_atomic(
        &out.join("petsc_options.txt"),
        format!("# PETSc options in force for this run\n{effective}").as_bytes(),
    )?;
    if loaded.scene.output.vtk {
        let g = &sol.grid;
        let f = &sol.flow;
        // Velocity at cell centres: the mean of the two faces of each cell.
        let mut vel = Vec::with_capacity(3 * g.cells());
        for j in 0..g.ny {
            for i in 0..g.nx {
                let vn = g.north(j).map_or(0.0, |jn| f.v[[i, jn]]);
                vel.extend_from_slice(&[
                    0.5 * (f.u[[i, j]] + f.u[[g.east(i), j]]),
                    0.5 * (f.v[[i, j]] + vn),
                    0.0,
                ]);
            }
        }
        let fields = [
            vtk::CellField::scalar("p", &f.p),
            vtk::CellField::scalar("phi", &sol.phi),
            vtk::CellField::scalar("u_face", &f.u),
            vtk::CellField::scalar("v_face", &f.v),
            vtk::CellField {
                name: "velocity",
                components: 3,
                values: vel,
            },
        ];
        io::write_atomic(&out.join("fields.vtr"), &vtk::rectilinear(g, &fields))?;
    }
    // The summary goes last: its presence marks a complete run.
    io::write_json(&out.join("summary.json"), summary)
}

/// A solver set up from one of the shipped options files, read under the prefix `STEM_` (e.g.
/// `lu_`), so that several recipes can be used side by side in one process.
pub fn shipped_solver(file_name: &str) -> Result<SolverSetup> {
    let (name, text) = scene::SHIPPED_OPTIONS
        .iter()
        .find(|(n, _)| *n == file_name)
        .ok_or_else(|| Error::Usage(format!("no shipped options file {file_name}")))?;
    let p = std::env::temp_dir().join(format!("softbed-{}-{name}", std::process::id()));
    io::write_atomic(&p, text.as_bytes())?;
    let stem = name.trim_end_matches(".opts");
    Ok(SolverSetup {
        prefix: format!("{stem}_"),
        options_file: Some(p),
    })
}
