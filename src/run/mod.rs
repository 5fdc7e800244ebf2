//! `softbed run`: one scene, from its file to the outputs in DIR.

pub mod memory;

use crate::error::{Error, Result};
use crate::grid::MacGrid;
use crate::io::{self, vtk};
use crate::outputs::{
    self, read_checkpoint, write_checkpoint, write_history, SoftSummary, Summary, SUMMARY_VERSION,
};
use crate::petsc::{self, Session, SolverSetup};
use crate::physics::refmap;
use crate::physics::solid::BField;
use crate::physics::stokes::Flow;
use crate::scene::{self, LoadedScene, OptionsSource};
use crate::scene::{BandTreatment, MapSharing, SolidModel};
use crate::steady::{self, SteadySolution, Timings};
use crate::stepper::{self, HistoryRow, SoftSolution, State};
use ndarray::Array2;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// The options file a scene names, as a path PETSc can read (a shipped file compiled into softbed is
/// written to a temporary file first, removed when this is dropped), and how to name it in reports.
pub struct OptionsFile {
    pub path: PathBuf,
    pub shown: String,
    pub temp: Option<io::TempFile>,
}

impl OptionsFile {
    pub fn of(loaded: &LoadedScene) -> Result<Self> {
        Ok(match scene::resolve_options_file(loaded)? {
            OptionsSource::File(p) => OptionsFile {
                shown: p.display().to_string(),
                path: p,
                temp: None,
            },
            OptionsSource::Shipped { name, text } => {
                let temp = io::TempFile::write(name, text.as_bytes())?;
                OptionsFile {
                    path: temp.path().to_path_buf(),
                    shown: format!("configs/{name} (built in)"),
                    temp: Some(temp),
                }
            }
        })
    }
}

/// Runs a scene: initialises PETSc with the scene's options file, then `PETSC_OPTIONS`, then
/// `petsc_args` (later wins), solves, and writes summary.json, petsc_options.txt, scene.toml and
/// fields.vtr into `out`. Nothing in `out` is replaced unless the solve succeeded. Unless `force`,
/// a scene whose estimated memory exceeds what this machine has available is refused before any
/// compute (`memory`).
pub fn run(
    loaded: &LoadedScene,
    out: &Path,
    petsc_args: &[String],
    resume: Option<(State, Vec<HistoryRow>)>,
    force: bool,
) -> Result<Summary> {
    let start = Instant::now();
    let OptionsFile { path, shown, temp } = OptionsFile::of(loaded)?;
    // Soft runs catch SIGINT/SIGTERM themselves (to checkpoint), so PETSc must not abort on them.
    let mut args = loaded.scene.petsc_options();
    args.extend_from_slice(petsc_args);
    if loaded.scene.solid.model != SolidModel::Rigid {
        args.insert(0, "-no_signal_handler".into());
    }
    petsc::initialize(&args, Some(&path))?;
    // PETSc has read it.
    drop(temp);
    let session = Session::get()?;
    let s = &loaded.scene;
    // Rank 0 alone prints and writes files.
    let root = petsc::rank() == 0;
    if root {
        announce(loaded, &shown);
    }
    if !force {
        refuse_beyond_memory(s, &session)?;
    }
    let result = if s.solid.model == SolidModel::Rigid {
        let sol = steady::solve(s, &session, &SolverSetup::default())?;
        Outcome::Rigid(Box::new(sol))
    } else {
        Outcome::Soft(Box::new(run_soft(loaded, out, &session, resume, root)?))
    };
    let options = session.options();
    let effective = options.effective()?;
    let unused = options.unused()?;
    if root {
        for u in &unused {
            eprintln!(
                "warning: PETSc option {u} was set but never used (misspelt, or for another solver)"
            );
        }
    }
    let peak_memory = session.comm().max_over_ranks(peak_memory_mib())?;
    let summary = summarise(
        loaded,
        &shown,
        &result,
        unused,
        start.elapsed().as_secs_f64(),
        peak_memory,
    );
    if root {
        write_outputs(loaded, out, &result, &summary, &effective)?;
    }
    Ok(summary)
}

/// The run's first lines: the scene, its grid and solver, the ranks' slabs, the bed.
fn announce(loaded: &LoadedScene, shown: &str) {
    let s = &loaded.scene;
    let ranks = petsc::size();
    for w in loaded.warnings() {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "softbed: {} | {} x {} cells, {} cylinders ({:?}), Delta P = {} | solver {}",
        loaded.name(),
        s.domain.cells_x,
        s.domain.cells_y,
        s.cylinders.len(),
        s.solid.model,
        s.drive.pressure_drop,
        if s.solver.options.trim().is_empty() {
            shown.to_string()
        } else {
            format!("{shown} {}", s.solver.options.trim())
        }
    );
    if ranks > 1 {
        eprintln!(
            "MPI: {ranks} ranks, each owning a slab of about {} cell rows",
            s.domain.cells_y / ranks
        );
    }
    let soft = s.solid.constitutive().is_some();
    if soft && s.solid.band == BandTreatment::ReferenceMap {
        let grid = s.grid();
        let (cylinders, layers) = (&s.cylinders, &s.layers);
        let core = s.solid.core_radius_fraction;
        let bodies = refmap::Bodies::new(&grid, cylinders, layers, core, s.solid.maps);
        let count = cylinders.len() + layers.len();
        match s.solid.maps {
            MapSharing::PerBody => eprintln!(
                "reference map: one per body, {count} bodies on {} sheet(s) of the grid",
                bodies.sheets()
            ),
            MapSharing::Shared => eprintln!("reference map: one, shared by {count} bodies"),
        }
    }
    if let Some(bed) = &loaded.bed {
        eprintln!(
            "bed: {} lattice sites, {} removed, {} cylinders; porosity {:.4} (full lattice {:.4}); wall clearance {:.3} D",
            bed.sites,
            bed.removed,
            bed.cylinders.len(),
            bed.porosity,
            bed.full_porosity,
            bed.wall_clearance
        );
    }
}

/// The soft march, its checkpoints and history written into `out` as it goes. The first signal
/// stops the run after the step in progress, with a checkpoint of it; a second one, while that
/// step's solve is still running, exits at once (status 130), with the checkpoint and results
/// already written left as they are.
fn run_soft(
    loaded: &LoadedScene,
    out: &Path,
    session: &Session,
    resume: Option<(State, Vec<HistoryRow>)>,
    root: bool,
) -> Result<SoftSolution> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&stop))
            .map_err(|e| Error::io("signal handler", e))?;
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| Error::io("signal handler", e))?;
    }
    let history = resume.as_ref().map(|r| r.1.clone()).unwrap_or_default();
    let mut observer = RunObserver::new(out, loaded, history, stop, session.comm(), root)?;
    let sol = stepper::run(
        &loaded.scene,
        session,
        &SolverSetup::default(),
        &mut observer,
        resume,
    );
    observer.finish();
    sol
}

/// Refuses a scene whose estimated memory on this machine exceeds what it has available, on
/// every rank alike (collective).
fn refuse_beyond_memory(scene: &scene::Scene, session: &Session) -> Result<()> {
    let ranks = petsc::size();
    let here = memory::ranks_here(ranks);
    let estimate = memory::Estimate::of(scene, ranks, here);
    let refusal = memory::available_bytes().and_then(|a| estimate.refusal(a));
    if session.comm().any_rank(refusal.is_some())? {
        return Err(Error::Usage(refusal.unwrap_or_else(|| {
            "another rank's machine has not the memory this scene needs; --force to try anyway"
                .into()
        })));
    }
    Ok(())
}

/// The result of a run: one steady solve, or a time-stepped soft scene.
pub enum Outcome {
    Rigid(Box<SteadySolution>),
    Soft(Box<SoftSolution>),
}

impl Outcome {
    fn grid(&self) -> &MacGrid {
        match self {
            Outcome::Rigid(s) => &s.grid,
            Outcome::Soft(s) => &s.grid,
        }
    }
}

/// Peak resident memory of this process in MiB, from /proc/self/status (VmHWM).
fn peak_memory_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Progress, snapshots and checkpoints of a soft run.
struct RunObserver {
    out: PathBuf,
    every: usize,
    checkpoint_every: usize,
    scene_toml: String,
    history: Vec<HistoryRow>,
    stop: Arc<AtomicBool>,
    /// The ranks, to agree on a stop.
    comm: petsc::Comm,
    snapshots: Vec<(f64, String)>,
    bar: indicatif::ProgressBar,
    /// Whether this rank writes files (rank 0).
    root: bool,
    /// Without a terminal (a batch job, a pipe): when the last progress line was written (with
    /// history.csv), in place of the bar.
    plain: Option<Instant>,
    /// How often (`SOFTBED_PROGRESS_SECONDS`, default 10).
    every_seconds: f64,
    started: Instant,
}

/// The environment variable that sets how often a run off a terminal reports, in seconds.
pub const PROGRESS_VARIABLE: &str = "SOFTBED_PROGRESS_SECONDS";

/// `SOFTBED_PROGRESS_SECONDS` (default 10), refused unless a number > 0.
fn progress_seconds() -> Result<f64> {
    match std::env::var(PROGRESS_VARIABLE) {
        Err(_) => Ok(10.0),
        Ok(v) => v
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite() && *s > 0.0)
            .ok_or_else(|| {
                Error::Usage(format!(
                    "{PROGRESS_VARIABLE}={v}: must be a number of seconds > 0"
                ))
            }),
    }
}

impl RunObserver {
    fn new(
        out: &Path,
        loaded: &LoadedScene,
        history: Vec<HistoryRow>,
        stop: Arc<AtomicBool>,
        comm: petsc::Comm,
        root: bool,
    ) -> Result<Self> {
        let bar = if root {
            indicatif::ProgressBar::new(1000)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] t/max_time {percent}%, at most {eta} left {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Ok(RunObserver {
            out: out.to_path_buf(),
            every: loaded.scene.time.output_every,
            checkpoint_every: loaded.scene.time.checkpoint_every,
            scene_toml: loaded.as_run_toml(),
            history,
            stop,
            comm,
            snapshots: Vec::new(),
            bar,
            root,
            plain: (!std::io::IsTerminal::is_terminal(&std::io::stderr())).then(Instant::now),
            every_seconds: progress_seconds()?,
            started: Instant::now(),
        })
    }

    /// Off a terminal, every `every_seconds`: a line on stderr and history.csv written.
    fn plain_progress(&mut self, row: &HistoryRow, max_time: f64) -> Result<()> {
        let Some(last) = self.plain else {
            return Ok(());
        };
        if !self.root || last.elapsed().as_secs_f64() < self.every_seconds {
            return Ok(());
        }
        self.plain = Some(Instant::now());
        eprintln!(
            "step {} t {:.4e} ({:.1}% of time.max_time) q {:.6e} dt {:.2e} its {}; {:.1} s so far",
            row.step,
            row.t,
            100.0 * row.t / max_time,
            row.darcy_flux,
            row.dt,
            row.ksp_iterations,
            self.started.elapsed().as_secs_f64()
        );
        write_history(&self.out, &self.history)
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }

    fn write_pvd(&self) -> Result<()> {
        let mut x = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n");
        for (t, f) in &self.snapshots {
            x.push_str(&format!(
                "    <DataSet timestep=\"{t}\" part=\"0\" file=\"{f}\"/>\n"
            ));
        }
        x.push_str("  </Collection>\n</VTKFile>\n");
        io::write_atomic(&self.out.join("fields.pvd"), x.as_bytes())
    }
}

impl RunObserver {
    fn snapshot_due(&self, step: usize) -> bool {
        self.every > 0 && step.is_multiple_of(self.every)
    }

    fn checkpoint_due(&self, step: usize) -> bool {
        self.checkpoint_every > 0 && step.is_multiple_of(self.checkpoint_every)
    }
}

impl stepper::Observer for RunObserver {
    fn wants_state(&self, step: usize) -> bool {
        self.snapshot_due(step) || self.checkpoint_due(step)
    }

    fn step(
        &mut self,
        row: &HistoryRow,
        state: Option<&State>,
        grid: &MacGrid,
        max_time: f64,
    ) -> Result<()> {
        self.bar
            .set_position((1000.0 * row.t / max_time).min(1000.0) as u64);
        self.bar.set_message(format!(
            "step {} q {:.6e} dt {:.2e} its {}",
            row.step, row.darcy_flux, row.dt, row.ksp_iterations
        ));
        self.history.push(row.clone());
        self.plain_progress(row, max_time)?;
        if !(self.root && self.wants_state(row.step)) {
            return Ok(());
        }
        let state = state.ok_or_else(|| {
            Error::Usage(format!(
                "step {}: a snapshot or checkpoint is due, but the state was not handed over",
                row.step
            ))
        })?;
        if self.snapshot_due(row.step) {
            let name = format!("snapshots/step_{:07}.vtr", row.step);
            io::write_atomic(
                &self.out.join(&name),
                &vtk::rectilinear(
                    grid,
                    &cell_fields(grid, &state.flow, &state.phi, Some(&state.b)),
                ),
            )?;
            self.snapshots.push((row.t, name));
            self.write_pvd()?;
        }
        if self.checkpoint_due(row.step) {
            write_checkpoint(
                &self.out.join("checkpoint.json"),
                state,
                grid,
                &self.scene_toml,
                &self.history,
            )?;
            write_history(&self.out, &self.history)?;
        }
        Ok(())
    }

    fn interrupted(&self) -> Result<bool> {
        // Collective: every rank stops at the same step, whichever of them saw the signal.
        Ok(self.comm.any_rank(self.stop.load(Ordering::Relaxed))?)
    }

    fn failed(&mut self, state: &State, grid: &MacGrid) -> Result<()> {
        if !self.root {
            return Ok(());
        }
        let path = self.out.join("checkpoint.json");
        let upto: Vec<HistoryRow> = self
            .history
            .iter()
            .filter(|h| h.step <= state.step)
            .cloned()
            .collect();
        write_checkpoint(&path, state, grid, &self.scene_toml, &upto)?;
        write_history(&self.out, &upto)?;
        eprintln!(
            "the last good state (step {}, t = {:.4e}) is in {}",
            state.step,
            state.t,
            path.display()
        );
        Ok(())
    }
}

/// Cell fields for VTK: p, phi, velocity at cell centres, the face velocities, and B with its
/// smallest eigenvalue when there is a solid.
fn cell_fields<'a>(
    g: &MacGrid,
    f: &'a Flow,
    phi: &'a Array2<f64>,
    b: Option<&'a BField>,
) -> Vec<vtk::CellField<'a>> {
    let mut vel = Vec::with_capacity(3 * g.cells());
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (uc, vc) = f.centre_velocity(g, i, j);
            vel.extend_from_slice(&[uc, vc, 0.0]);
        }
    }
    let mut fields = vec![
        vtk::CellField::scalar("p", &f.p),
        vtk::CellField::scalar("phi", phi),
        vtk::CellField::scalar("u_face", &f.u),
        vtk::CellField::scalar("v_face", &f.v),
        vtk::CellField {
            name: "velocity",
            components: 3,
            values: vel,
        },
    ];
    if let Some(b) = b {
        let mut min_eig = g.zeros();
        for ((i, j), m) in min_eig.indexed_iter_mut() {
            *m = b.at(i, j).eigenvalues().0;
        }
        fields.push(vtk::CellField::scalar("b_xx", &b.xx));
        fields.push(vtk::CellField::scalar("b_xy", &b.xy));
        fields.push(vtk::CellField::scalar("b_yy", &b.yy));
        fields.push(vtk::CellField {
            name: "min_eig_b",
            components: 1,
            values: min_eig.t().iter().copied().collect(),
        });
    }
    fields
}

fn summarise(
    loaded: &LoadedScene,
    options_file: &str,
    result: &Outcome,
    unused: Vec<String>,
    wall: f64,
    peak_memory_mib: f64,
) -> Summary {
    let s = &loaded.scene;
    let grid = result.grid();
    let (measures, permeability, report, timings, true_relative_residual) = match result {
        Outcome::Rigid(r) => (
            r.measures,
            r.permeability,
            Some(r.report.clone()),
            r.timings,
            r.true_relative_residual,
        ),
        Outcome::Soft(r) => (
            r.measures,
            r.permeability,
            r.last_report.clone(),
            Timings {
                assembly: r.timings.assembly,
                setup: r.timings.setup,
                solve: r.timings.solve,
            },
            // Of the last step's solve.
            r.last_report
                .as_ref()
                .map_or(f64::NAN, |l| l.true_relative_residual),
        ),
    };
    let soft = match result {
        Outcome::Rigid(_) => None,
        Outcome::Soft(r) => Some(soft_summary(s, grid, r, wall)),
    };
    let report = report.unwrap_or_else(|| crate::petsc::SolveReport {
        iterations: 0,
        residual_norm: 0.0,
        reason: "none".into(),
        reason_code: 0,
        ksp_type: String::new(),
        pc_type: String::new(),
        inner: Vec::new(),
        true_relative_residual: f64::NAN,
    });
    Summary {
        format_version: SUMMARY_VERSION,
        softbed: crate::version(),
        scene: loaded.name(),
        options_file: options_file.to_string(),
        darcy_flux: measures.darcy_flux,
        permeability,
        porosity: measures.porosity,
        pressure_drop: s.drive.pressure_drop,
        viscosity: s.fluid.viscosity,
        cells_x: s.domain.cells_x,
        cells_y: s.domain.cells_y,
        unknowns: 3 * grid.cells(),
        ksp_type: report.ksp_type.clone(),
        pc_type: report.pc_type.clone(),
        ksp_iterations: report.iterations,
        ksp_reason: report.reason.clone(),
        ksp_residual_norm: report.residual_norm,
        true_relative_residual,
        inner_solves: report.inner.clone(),
        max_divergence: measures.max_divergence,
        flux_spread: measures.flux_spread,
        timings,
        wall_seconds: wall,
        mpi_ranks: petsc::size(),
        peak_memory_mib,
        unused_petsc_options: unused,
        soft,
    }
}

/// The soft run's part of summary.json: how it ended, its solid and its cost (`wall` of this
/// process, to which an interrupted run's earlier wall time is added).
fn soft_summary(s: &scene::Scene, grid: &MacGrid, r: &SoftSolution, wall: f64) -> SoftSummary {
    let run_wall_seconds = wall + r.earlier_wall_seconds;
    SoftSummary {
        steady: r.steady(),
        stopped_by: r.stop,
        stop_reason: r.reason.clone(),
        steps: r.state.step,
        sim_time: r.state.t,
        q_change: r.q_change,
        solid_speed_ratio: r.solid_speed_ratio,
        shear_modulus: r.shear_modulus,
        beta: s.drive.pressure_drop / r.shear_modulus,
        min_eig_b: r.min_eig_b,
        max_det_b_error: r.max_det_b_error,
        solid_merges: s.cylinders.len() as i64
            - crate::analysis::solid_bodies(grid, &r.state.phi) as i64,
        min_surface_stretch: r.surface.min,
        surface_cells_past_crease: r.surface.past_crease,
        step_retries: r.retries,
        steps_retaken: r.steps_retaken,
        map_folds: r.history.iter().map(|h| h.map_folds).sum(),
        run_wall_seconds,
        seconds_per_step: run_wall_seconds / r.state.step.max(1) as f64,
        total_ksp_iterations: r.total_ksp_iterations,
        preconditioner_setups: r.preconditioner_setups,
        transport_substeps: r.history.iter().map(|h| h.transport_substeps).sum(),
        step_timings: r.timings,
    }
}

/// softbed's kinds of output in `out` that this run did not write (`written`; `snapshots/` goes
/// with `fields.pvd`); other files are the user's own and not named.
pub fn stale_outputs(out: &Path, written: &[&str]) -> Vec<String> {
    let snapshots = written.contains(&"fields.pvd");
    // Every name `written_outputs` can give, and the snapshots' folder.
    const OURS: [&str; 9] = [
        "summary.json",
        "fields.png",
        "fields.vtr",
        "fields.pvd",
        "petsc_options.txt",
        "scene.toml",
        "checkpoint.json",
        "history.csv",
        "snapshots",
    ];
    let mut stale: Vec<String> = OURS
        .iter()
        .filter(|f| !(written.contains(f) || snapshots && **f == "snapshots"))
        .filter(|f| out.join(f).exists())
        .map(|f| f.to_string())
        .collect();
    stale.sort();
    stale
}

/// The files a run writes into its folder, as `write_outputs` and the observer write them.
pub fn written_outputs(loaded: &LoadedScene, soft: bool) -> Vec<&'static str> {
    let scene = &loaded.scene;
    let mut files = vec!["summary.json"];
    if soft || loaded.bed.is_some() {
        files.push("fields.png");
    }
    if scene.output.vtk {
        files.push("fields.vtr");
    }
    if soft && scene.time.output_every > 0 {
        files.push("fields.pvd");
    }
    files.extend(["petsc_options.txt", "scene.toml", "checkpoint.json"]);
    if soft {
        files.push("history.csv");
    }
    files
}

fn write_outputs(
    loaded: &LoadedScene,
    out: &Path,
    result: &Outcome,
    summary: &Summary,
    effective: &str,
) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let scene_text = loaded.as_run_toml();
    io::write_atomic(&out.join("scene.toml"), scene_text.as_bytes())?;
    io::write_atomic(
        &out.join("petsc_options.txt"),
        format!("# PETSc options in force for this run\n{effective}").as_bytes(),
    )?;
    if let Outcome::Soft(sol) = result {
        write_history(out, &sol.history)?;
        write_checkpoint(
            &out.join("checkpoint.json"),
            &sol.state,
            &sol.grid,
            &scene_text,
            &sol.history,
        )?;
    }
    if let Outcome::Rigid(sol) = result {
        // The steady state, in the same form, for the analysis of sub-domains.
        let state = State {
            t: 0.0,
            step: 0,
            dt: 0.0,
            flow: sol.flow.clone(),
            phi: sol.phi.clone(),
            b: BField::identity(&sol.grid),
            map: None,
        };
        write_checkpoint(
            &out.join("checkpoint.json"),
            &state,
            &sol.grid,
            &scene_text,
            &[],
        )?;
        if loaded.bed.is_some() {
            picture(
                &out.join("fields.png"),
                &sol.grid,
                &state,
                PictureField::Speed,
            )?;
        }
    }
    if let Outcome::Soft(sol) = result {
        picture(
            &out.join("fields.png"),
            &sol.grid,
            &sol.state,
            PictureField::Speed,
        )?;
    }
    if loaded.scene.output.vtk {
        let fields = match result {
            Outcome::Rigid(r) => cell_fields(&r.grid, &r.flow, &r.phi, None),
            Outcome::Soft(r) => cell_fields(&r.grid, &r.state.flow, &r.state.phi, Some(&r.state.b)),
        };
        io::write_atomic(
            &out.join("fields.vtr"),
            &vtk::rectilinear(result.grid(), &fields),
        )?;
    }
    // The summary goes last: its presence marks a complete run.
    outputs::write_summary(out, summary)
}

/// A solver set up from one of the shipped options files, inserted now into PETSc's options under
/// the prefix `STEM_` (e.g. `lu_`), so that several recipes can be used side by side in one process.
pub fn shipped_solver(session: &Session, file_name: &str) -> Result<SolverSetup> {
    let (name, text) = scene::SHIPPED_OPTIONS
        .iter()
        .find(|(n, _)| *n == file_name)
        .ok_or_else(|| Error::Usage(format!("no shipped options file {file_name}")))?;
    let stem = name.trim_end_matches(".opts");
    let prefix = format!("{stem}_");
    let file = io::TempFile::write(name, text.as_bytes())?;
    session.options().insert_file(file.path(), Some(&prefix))?;
    Ok(SolverSetup {
        prefix,
        options_file: None,
    })
}

/// A field a picture can show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PictureField {
    /// |u| at cell centres.
    Speed,
    /// The pressure.
    Pressure,
    /// The fluid fraction.
    Phi,
    /// B_xx + B_yy.
    BTrace,
}

impl PictureField {
    fn name(self) -> &'static str {
        match self {
            PictureField::Speed => "speed",
            PictureField::Pressure => "p",
            PictureField::Phi => "phi",
            PictureField::BTrace => "b_trace",
        }
    }
}

/// `field` of `state` as a PNG at `path`, the solid outlined (written atomically).
pub fn picture(path: &Path, grid: &MacGrid, state: &State, field: PictureField) -> Result<()> {
    let values = match field {
        PictureField::Speed => Array2::from_shape_fn((grid.nx, grid.ny), |(i, j)| {
            let (u, v) = state.flow.centre_velocity(grid, i, j);
            u.hypot(v)
        }),
        PictureField::Pressure => state.flow.p.clone(),
        PictureField::Phi => state.phi.clone(),
        PictureField::BTrace => &state.b.xx + &state.b.yy,
    };
    let solid = state.phi.mapv(|p| 1.0 - p);
    let label = match field {
        PictureField::Speed => "|u|",
        PictureField::Pressure => "p",
        PictureField::Phi => "phi",
        PictureField::BTrace => "B_xx + B_yy",
    };
    let title = format!(
        "{} at t = {:.4} (step {}), solid outlined",
        field.name(),
        state.t,
        state.step
    );
    io::fieldplot::png(
        path,
        grid,
        &io::fieldplot::FieldPicture {
            title: &title,
            label,
            values: &values,
            solid: Some(&solid),
        },
    )
}

/// The picture of a run folder's last state (its checkpoint.json): `out`, or
/// `DIR/FIELD.png`. Returns the file written.
pub fn picture_of_run(dir: &Path, field: PictureField, out: Option<&Path>) -> Result<PathBuf> {
    let path = dir.join("checkpoint.json");
    if !path.is_file() {
        return Err(Error::Usage(format!(
            "{}: no checkpoint.json there (softbed run writes one into its folder)",
            dir.display()
        )));
    }
    let (text, state, _) = read_checkpoint(&path)?;
    let loaded = scene::parse(&text, Some(&path), &[])?;
    let grid = loaded.scene.grid();
    let target = out.map_or_else(
        || dir.join(format!("{}.png", field.name())),
        Path::to_path_buf,
    );
    picture(&target, &grid, &state, field)?;
    Ok(target)
}
