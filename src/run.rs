//! `softbed run`: one scene, from its file to the outputs in DIR.

use crate::error::{Error, Result};
use crate::grid::MacGrid;
use crate::io::{self, vtk};
use crate::petsc::{self, Session, SolverSetup};
use crate::physics::refmap::ReferenceMap;
use crate::physics::solid::{BField, Interior};
use crate::physics::stokes::Flow;
use crate::scene::SolidModel;
use crate::scene::{self, LoadedScene, OptionsSource};
use crate::steady::{self, SteadySolution, Timings};
use crate::stepper::{self, HistoryRow, SoftSolution, State};
use ndarray::Array2;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// The layout of the summary.json this build writes; one of another version is refused.
pub const SUMMARY_VERSION: u64 = 1;

/// An f64 that JSON wrote as null (serde_json writes NaN so): NaN.
fn null_is_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A run folder's summary.json, typed: refused, naming the file and the key, if a key is
/// missing or its version is not this build's.
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Usage(format!("{}: not JSON: {e}", path.display())))?;
    match value
        .get("format_version")
        .and_then(serde_json::Value::as_u64)
    {
        Some(SUMMARY_VERSION) => {}
        Some(v) => {
            return Err(Error::Usage(format!(
                "{}: format_version {v}, where this build reads {SUMMARY_VERSION}",
                path.display()
            )))
        }
        None => {
            return Err(Error::Usage(format!(
            "{}: no format_version (written by a softbed before {SUMMARY_VERSION}): run it again",
            path.display()
        )))
        }
    }
    let bad = |e: serde_json::Error| Error::Usage(format!("{}: {e}", path.display()));
    // The soft part is flattened and optional: a soft run's summary short of one of its keys
    // would read as a rigid run's, so it is read on its own to name the key.
    if value.get("stopped_by").is_some() {
        serde_json::from_value::<SoftSummary>(value.clone()).map_err(bad)?;
    }
    serde_json::from_value(value).map_err(bad)
}

/// What `summary.json` holds.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// The layout of this file (`SUMMARY_VERSION`).
    pub format_version: u64,
    pub softbed: String,
    pub scene: String,
    pub options_file: String,
    #[serde(deserialize_with = "null_is_nan")]
    pub darcy_flux: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub permeability: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub porosity: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub pressure_drop: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub viscosity: f64,
    pub cells_x: usize,
    pub cells_y: usize,
    pub unknowns: usize,
    pub ksp_type: String,
    pub pc_type: String,
    pub ksp_iterations: usize,
    pub ksp_reason: String,
    #[serde(deserialize_with = "null_is_nan")]
    pub ksp_residual_norm: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub true_relative_residual: f64,
    pub inner_solves: Vec<(String, String)>,
    #[serde(deserialize_with = "null_is_nan")]
    pub max_divergence: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub flux_spread: f64,
    pub timings: Timings,
    #[serde(deserialize_with = "null_is_nan")]
    pub wall_seconds: f64,
    /// MPI ranks of the run (each solves its slab's rows; a soft run holds only its window of
    /// the fields).
    pub mpi_ranks: usize,
    /// Peak resident memory (VmHWM) of the largest rank, MiB; 0 where /proc is not available.
    #[serde(deserialize_with = "null_is_nan")]
    pub peak_memory_mib: f64,
    pub unused_petsc_options: Vec<String>,
    /// Time-stepping results of a soft scene.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub soft: Option<SoftSummary>,
}

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct SoftSummary {
    pub steady: bool,
    /// "steady", "max_time" (not steady at time.max_time) or "max_steps" (cut short by
    /// time.max_steps: a transient).
    pub stopped_by: stepper::Stop,
    pub stop_reason: String,
    pub steps: usize,
    #[serde(deserialize_with = "null_is_nan")]
    pub sim_time: f64,
    /// |q(t) - q(t - 2 mu/G)| / |q(t)| at the end (null before one window): how far from steady.
    pub q_change: Option<f64>,
    /// The solid interior's largest face speed over the mean interstitial speed at the end (null
    /// before two windows of 2 mu/G): the steady test asks for at most time.steady_tol.
    pub solid_speed_ratio: Option<f64>,
    #[serde(deserialize_with = "null_is_nan")]
    pub shear_modulus: f64,
    /// beta = Delta P / G.
    #[serde(deserialize_with = "null_is_nan")]
    pub beta: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub min_eig_b: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub max_det_b_error: f64,
    /// Cylinders minus connected solid bodies at the end (0: none merged).
    pub solid_merges: i64,
    /// The smallest stretch of the solid's surface along itself at the end (null without a
    /// surface); below 0.65 a neo-Hookean surface creases (src/analysis/surface.rs).
    pub min_surface_stretch: Option<f64>,
    /// Surface cells stretched along the surface by less than 0.65.
    pub surface_cells_past_crease: usize,
    pub step_retries: usize,
    /// Steps taken again with a shorter dt because their own flow outran the bound their dt was
    /// read from (src/stepper/dt.rs, `RETAKE`).
    pub steps_retaken: usize,
    /// Wall seconds of the whole run, over restarts: this process's, plus the time stepping of
    /// the runs it continued (a sweep's `wall_seconds`).
    #[serde(deserialize_with = "null_is_nan")]
    pub run_wall_seconds: f64,
    /// run_wall_seconds / steps.
    #[serde(deserialize_with = "null_is_nan")]
    pub seconds_per_step: f64,
    /// Krylov iterations over all steps, over restarts.
    pub total_ksp_iterations: usize,
    /// Preconditioner set-ups (fewer than the steps when `-softbed_pc_lag` keeps one for several).
    pub preconditioner_setups: usize,
    /// Transport sub-steps over all steps (`time.transport_substeps`).
    pub transport_substeps: usize,
    /// Seconds per part, summed over the steps (assembly, setup, solve, transport, output).
    pub step_timings: stepper::StepTimings,
}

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
/// fields.vtr into `out`. Nothing in `out` is replaced unless the solve succeeded.
pub fn run(
    loaded: &LoadedScene,
    out: &Path,
    petsc_args: &[String],
    resume: Option<(State, Vec<HistoryRow>)>,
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
    let ranks = petsc::size();
    if root {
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
                shown.clone()
            } else {
                format!("{shown} {}", s.solver.options.trim())
            }
        );
    }
    if ranks > 1 && root {
        eprintln!(
            "MPI: {ranks} ranks, each owning a slab of about {} cell rows",
            s.domain.cells_y / ranks
        );
    }
    if let (Some(bed), true) = (&loaded.bed, root) {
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
    let result = if s.solid.model == SolidModel::Rigid {
        let sol = steady::solve(s, &session, &SolverSetup::default())?;
        Outcome::Rigid(Box::new(sol))
    } else {
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let stop = Arc::new(AtomicBool::new(false));
        // The first signal stops the run after the step in progress, with a checkpoint of it; a
        // second one, while that step's solve is still running, exits at once (status 130), with
        // the checkpoint and results already written left as they are.
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&stop))
                .map_err(|e| Error::io("signal handler", e))?;
            signal_hook::flag::register(sig, Arc::clone(&stop))
                .map_err(|e| Error::io("signal handler", e))?;
        }
        let history = resume.as_ref().map(|r| r.1.clone()).unwrap_or_default();
        let mut observer = RunObserver::new(out, loaded, history, stop, root)?;
        let sol = stepper::run(s, &session, &SolverSetup::default(), &mut observer, resume);
        observer.finish();
        Outcome::Soft(Box::new(sol?))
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
    let peak_memory = petsc::max_over_ranks(peak_memory_mib())?;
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
        Ok(petsc::any_rank(self.stop.load(Ordering::Relaxed))?)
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

/// Writes `out/history.csv` (atomically): at every checkpoint, on failure and at the end.
fn write_history(out: &Path, rows: &[HistoryRow]) -> Result<()> {
    let path = out.join("history.csv");
    io::write_atomic(&path, &io::csv_bytes(rows, Some(HISTORY_COLUMNS), &path)?)
}

/// The columns of history.csv: HistoryRow's fields, in order.
pub const HISTORY_COLUMNS: &str =
    "step,t,dt,darcy_flux,max_solid_speed,min_eig_b,det_b_min,det_b_max,elastic_energy,ksp_iterations,transport_substeps,wall_seconds,interior_changes,min_surface_stretch";

/// A field in unknown order (i fastest), serialised as it is read, without a copy.
struct Flat<'a>(&'a Array2<f64>);

impl serde::Serialize for Flat<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        // Non-finite values (undefined displacements far in the fluid are NaN) become null.
        s.collect_seq(self.0.t().iter())
    }
}

/// The layout of the checkpoints this build writes. A checkpoint without `format_version` has the
/// layout of version 1 (it was written before the field existed); one of a later version is
/// refused, naming both versions.
pub const CHECKPOINT_VERSION: u64 = 1;

/// What a checkpoint holds; see `write_checkpoint`.
#[derive(serde::Serialize)]
struct CheckpointDoc<'a> {
    format: &'static str,
    format_version: u64,
    scene: &'a str,
    t: f64,
    step: usize,
    dt: f64,
    cells_x: usize,
    cells_y: usize,
    u: Flat<'a>,
    v: Flat<'a>,
    p: Flat<'a>,
    phi: Flat<'a>,
    b_xx: Flat<'a>,
    b_xy: Flat<'a>,
    b_yy: Flat<'a>,
    /// B_xy at the nodes, cells_x x (cells_y + 1), i fastest (absent when the shear lives at the centres).
    #[serde(skip_serializing_if = "Option::is_none")]
    b_xy_node: Option<Flat<'a>>,
    /// 1 where a cell (`interior`) or node (`interior_node`, as b_xy_node) is held as solid
    /// interior by the band extension, else 0 (absent before it first ran).
    #[serde(skip_serializing_if = "Option::is_none")]
    interior: Option<Flat<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    interior_node: Option<Flat<'a>>,
    history: &'a [HistoryRow],
    #[serde(skip_serializing_if = "Option::is_none")]
    map_dx: Option<Flat<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    map_dy: Option<Flat<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    map_solid: Option<Flat<'a>>,
}

/// The full state as JSON: the scene as run (TOML), time, step, dt, grid size, every field in
/// unknown order (i fastest), and the history so far; `softbed run --restart DIR` continues from it.
/// Streamed to the file (atomically), so writing it costs no copy of the state.
pub fn write_checkpoint(
    path: &Path,
    state: &State,
    grid: &MacGrid,
    scene_toml: &str,
    history: &[HistoryRow],
) -> Result<()> {
    let solid = state
        .map
        .as_ref()
        .map(|m| m.solid.mapv(|s| if s { 1.0 } else { 0.0 }));
    let doc = CheckpointDoc {
        format: "softbed checkpoint",
        format_version: CHECKPOINT_VERSION,
        scene: scene_toml,
        t: state.t,
        step: state.step,
        dt: state.dt,
        cells_x: grid.nx,
        cells_y: grid.ny,
        u: Flat(&state.flow.u),
        v: Flat(&state.flow.v),
        p: Flat(&state.flow.p),
        phi: Flat(&state.phi),
        b_xx: Flat(&state.b.xx),
        b_xy: Flat(&state.b.xy),
        b_yy: Flat(&state.b.yy),
        b_xy_node: state.b.node_xy.as_ref().map(Flat),
        interior: state.b.interior.as_ref().map(|h| Flat(&h.cells)),
        interior_node: state.b.interior.as_ref().map(|h| Flat(&h.nodes)),
        history,
        map_dx: state.map.as_ref().map(|m| Flat(&m.dx)),
        map_dy: state.map.as_ref().map(|m| Flat(&m.dy)),
        map_solid: solid.as_ref().map(Flat),
    };
    io::write_atomic_with(path, |w| {
        serde_json::to_writer(&mut *w, &doc).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// A checkpoint written by `write_checkpoint`: the scene text, the state and the history.
pub fn read_checkpoint(path: &Path) -> Result<(String, State, Vec<HistoryRow>)> {
    let bad = |what: &str| {
        Error::Usage(format!(
            "{}: not a softbed checkpoint ({what})",
            path.display()
        ))
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(&e.to_string()))?;
    let version = match doc.get("format_version") {
        None => 1,
        Some(v) => v
            .as_u64()
            .ok_or_else(|| bad("format_version is not a whole number"))?,
    };
    if version > CHECKPOINT_VERSION {
        return Err(Error::Usage(format!(
            "{}: checkpoint format_version {version} is newer than this build reads (up to {CHECKPOINT_VERSION}): restart it with the softbed that wrote it",
            path.display()
        )));
    }
    let nx = doc["cells_x"].as_u64().ok_or_else(|| bad("cells_x"))? as usize;
    let ny = doc["cells_y"].as_u64().ok_or_else(|| bad("cells_y"))? as usize;
    let field_sized = |name: &str, nx: usize, ny: usize| -> Result<Array2<f64>> {
        let v: Vec<f64> = doc[name]
            .as_array()
            .ok_or_else(|| bad(name))?
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::NAN))
            .collect();
        if v.len() != nx * ny {
            return Err(bad(&format!(
                "{name} has {} values, not {}",
                v.len(),
                nx * ny
            )));
        }
        // Stored i fastest: as an (ny, nx) row-major array, transposed to (nx, ny).
        Ok(Array2::from_shape_vec((ny, nx), v)
            .map_err(|e| bad(&e.to_string()))?
            .reversed_axes())
    };
    let field = |name: &str| field_sized(name, nx, ny);
    let state = State {
        t: doc["t"].as_f64().ok_or_else(|| bad("t"))?,
        step: doc["step"].as_u64().ok_or_else(|| bad("step"))? as usize,
        dt: doc["dt"].as_f64().ok_or_else(|| bad("dt"))?,
        flow: Flow {
            u: field("u")?,
            v: field("v")?,
            p: field("p")?,
        },
        phi: field("phi")?,
        b: BField {
            xx: field("b_xx")?,
            xy: field("b_xy")?,
            yy: field("b_yy")?,
            node_xy: if doc.get("b_xy_node").is_some() {
                Some(field_sized("b_xy_node", nx, ny + 1)?)
            } else {
                None
            },
            interior: if doc.get("interior").is_some() {
                Some(Interior {
                    cells: field("interior")?,
                    nodes: field_sized("interior_node", nx, ny + 1)?,
                })
            } else {
                None
            },
        },
        map: if doc.get("map_dx").is_some() {
            Some(ReferenceMap {
                dx: field("map_dx")?,
                dy: field("map_dy")?,
                solid: field("map_solid")?.mapv(|s| s > 0.5),
            })
        } else {
            None
        },
    };
    let history: Vec<HistoryRow> =
        serde_json::from_value(doc["history"].clone()).map_err(|e| bad(&e.to_string()))?;
    let scene = doc["scene"]
        .as_str()
        .ok_or_else(|| bad("scene"))?
        .to_string();
    Ok((scene, state, history))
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
        Outcome::Soft(r) => {
            let run_wall_seconds = wall + r.earlier_wall_seconds;
            Some(SoftSummary {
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
                run_wall_seconds,
                seconds_per_step: run_wall_seconds / r.state.step.max(1) as f64,
                total_ksp_iterations: r.total_ksp_iterations,
                preconditioner_setups: r.preconditioner_setups,
                transport_substeps: r.history.iter().map(|h| h.transport_substeps).sum(),
                step_timings: r.timings,
            })
        }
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
    io::write_json(&out.join("summary.json"), summary)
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

#[cfg(test)]
mod history_tests {
    use super::*;

    #[test]
    fn history_rows_serialise_under_history_columns() {
        let row = HistoryRow {
            step: 1,
            t: 0.5,
            dt: 0.5,
            darcy_flux: 1e-3,
            max_solid_speed: 0.0,
            min_eig_b: 1.0,
            det_b_min: 1.0,
            det_b_max: 1.0,
            elastic_energy: 0.0,
            ksp_iterations: 7,
            transport_substeps: 1,
            wall_seconds: 2.5,
            interior_changes: 2,
            min_surface_stretch: Some(0.9),
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(HISTORY_COLUMNS));
    }

    #[test]
    fn a_checkpoint_names_its_format_version_and_one_from_a_newer_build_is_refused() {
        let grid = MacGrid::new(3, 2, 1.0, 1.0, crate::grid::YBoundary::Walls);
        let state = State {
            t: 0.25,
            step: 3,
            dt: 0.1,
            flow: Flow {
                u: grid.filled(0.5),
                v: grid.zeros(),
                p: grid.zeros(),
            },
            phi: grid.filled(1.0),
            b: BField::identity(&grid),
            map: None,
        };
        let dir = std::env::temp_dir().join(format!("softbed-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.json");
        write_checkpoint(&path, &state, &grid, "[domain]\n", &[]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc["format_version"], CHECKPOINT_VERSION);
        let (_, back, _) = read_checkpoint(&path).unwrap();
        assert_eq!((back.step, back.flow.u), (3, grid.filled(0.5)));
        // Without the field: the first layout, read as before.
        doc.as_object_mut().unwrap().remove("format_version");
        std::fs::write(&path, doc.to_string()).unwrap();
        assert_eq!(read_checkpoint(&path).unwrap().1.step, 3);
        doc["format_version"] = (CHECKPOINT_VERSION + 1).into();
        std::fs::write(&path, doc.to_string()).unwrap();
        let e = read_checkpoint(&path).unwrap_err().to_string();
        assert!(
            e.contains("format_version 2 is newer") && e.contains("up to 1"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
