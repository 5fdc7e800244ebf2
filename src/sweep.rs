//! `softbed sweep`: a base scene run over lists of shear moduli, pressure drops and seeds, each
//! point as its own `softbed run` process (PETSc state never crosses points), up to `--jobs` at once.
//! `results.csv` is rewritten atomically as each point finishes; a rerun skips the points already in
//! it, so a killed sweep loses nothing. Failed points are recorded with their reason. SIGINT or
//! SIGTERM stops the sweep: each point running gets one SIGTERM (it stops after the step in
//! progress and writes its checkpoint), no new point starts, and a rerun continues them; a second
//! signal kills the points' runs (their last periodic checkpoints stay) and ends the sweep.
//!
//! Without inertia a neo-Hookean scene is one dimensionless problem for each beta = Delta P / G:
//! scaling G and Delta P by the same factor scales velocity and pressure by it and time by its
//! inverse (mu/G), so with every time of the scene given in mu/G and an automatic dt, two points at
//! equal beta follow the same trajectory (the 68-cells-per-D sweep run in full: k / K_t the same
//! to 6.4e-8 at all 8 values of beta reached twice, in the same steps and iterations). Such a
//! point is run once (`reuse_similar`, on by default) and its twins are taken from it: q scaled by
//! Delta P, times by mu/G, k, k / K_t and the rest as they are (`taken_from` names the run).

use crate::error::{Error, Result};
use crate::outputs::{self, ResultRow, SweepMeta, CUT};
use crate::stepper::Stop;
use crate::theory::homogenisation::C_AS_PUBLISHED;
use serde::Deserialize;
use std::collections::{BTreeMap, VecDeque};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Base scene, relative to the sweep file's folder or the working directory.
    pub scene: String,
    pub shear_modulus: Vec<f64>,
    pub pressure_drop: Vec<f64>,
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Overrides of the base scene, as `--set` takes them.
    #[serde(default)]
    pub set: Vec<String>,
    /// Run each dimensionless problem once: a point whose scene is another's with G and Delta P
    /// scaled alike (module docs) is taken from it instead of being run.
    #[serde(default = "yes")]
    pub reuse_similar: bool,
    /// Leave out the points whose beta = Delta P / G exceeds this (none left out when absent).
    #[serde(default)]
    pub max_beta: Option<f64>,
    /// Start each point from the steady state of the point before it in its chain (its seed
    /// and G, by Delta P; `predecessor`) instead of from rest. Every point is then run: twins at
    /// equal beta start from other states.
    #[serde(default)]
    pub continuation: bool,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub shear_modulus: f64,
    pub pressure_drop: f64,
    pub seed: Option<u64>,
}

impl Point {
    /// The point's identity in results.csv: G, Delta P and seed.
    pub(crate) fn key(&self) -> String {
        format!(
            "{}|{}|{}",
            self.shear_modulus,
            self.pressure_drop,
            self.seed.map_or("-".into(), |s| s.to_string())
        )
    }
    fn dir_name(&self) -> String {
        outputs::point_dir_name(self.shear_modulus, self.pressure_drop, self.seed)
    }
}

impl ResultRow {
    /// The point's own columns, with every measured one empty and no status yet.
    fn unmeasured(p: &Point) -> Self {
        ResultRow::of_point(p.shear_modulus, p.pressure_drop, p.seed)
    }

    /// The row of point `p` from the row of `from`, its twin at equal beta (module docs): q
    /// scales with Delta P and the time reached with mu/G; neither the wall time nor the
    /// iterations are the point's own.
    fn from_twin(twin: &ResultRow, from: &Point, p: &Point) -> Self {
        let status = match twin.status.strip_prefix("failed: ") {
            Some(why) => format!("failed: as its twin {}: {why}", from.dir_name()),
            None => twin.status.clone(),
        };
        ResultRow {
            darcy_flux: twin
                .darcy_flux
                .map(|q| q * p.pressure_drop / from.pressure_drop),
            permeability: twin.permeability,
            k_over_kt: twin.k_over_kt,
            porosity: twin.porosity,
            steps: twin.steps,
            steady: twin.steady,
            sim_time: twin
                .sim_time
                .map(|t| t * from.shear_modulus / p.shear_modulus),
            q_change: twin.q_change,
            status,
            taken_from: Some(from.dir_name()),
            min_surface_stretch: twin.min_surface_stretch,
            ..ResultRow::unmeasured(p)
        }
    }

    /// The point's own run finished (not failed, not taken from a twin): nothing to redo.
    fn done_itself(&self) -> bool {
        self.taken_from.is_none() && !self.failed()
    }

    pub(crate) fn point(&self) -> Point {
        Point {
            shear_modulus: self.shear_modulus,
            pressure_drop: self.pressure_drop,
            seed: self.seed,
        }
    }
}

/// A validated sweep, ready to run.
#[derive(Clone)]
pub struct Sweep {
    pub file: PathBuf,
    pub scene: PathBuf,
    pub spec: SweepFile,
    /// D of K_t = C D^2 Phi^3: the lattice spacing, or the first cylinder's diameter.
    pub diameter: f64,
    pub length: f64,
    /// The points taken from a twin at equal beta (module docs), each with the twin run.
    pub twins: Vec<(Point, Point)>,
}

/// The scene as the dimensionless problem it poses (G = 1, Delta P = beta), when it is one: no
/// inertia, a neo-Hookean solid, an automatic dt, every time given in mu/G and a tether (if any)
/// given in G/D^2. None otherwise (a time or a tether in absolute units, or a fixed dt, is a
/// different problem at each G).
fn dimensionless(scene: &crate::scene::Scene) -> Option<crate::scene::Scene> {
    use crate::scene::{MaxTime, SolidModel, Stiffness, TimeStep};
    let t = &scene.time;
    let relative = |m: &MaxTime| matches!(m, MaxTime::Relaxations(_));
    let similar = !scene.fluid.inertia
        && scene.solid.model == SolidModel::NeoHookean
        && t.dt == TimeStep::Auto
        && relative(&t.max_time)
        && relative(&t.dt_max)
        && t.dt_max_settled.as_ref().is_none_or(relative)
        && match scene.solid.tether_stiffness {
            Stiffness::Absolute(k) => k == 0.0,
            Stiffness::PerModulus(_) => true,
        };
    similar.then(|| {
        let mut s = scene.clone();
        s.drive.pressure_drop /= s.solid.shear_modulus;
        s.solid.shear_modulus = 1.0;
        s
    })
}

/// Each point whose dimensionless problem an earlier point of `order` poses too, with that first
/// point.
fn twins(order: &[(Point, Option<crate::scene::Scene>)]) -> Vec<(Point, Point)> {
    let mut out = Vec::new();
    for (n, (p, problem)) in order.iter().enumerate() {
        let Some(problem) = problem else { continue };
        if let Some((first, _)) = order[..n]
            .iter()
            .find(|(_, other)| other.as_ref() == Some(problem))
        {
            out.push((*p, *first));
        }
    }
    out
}

pub fn load(path: &Path) -> Result<Sweep> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let spec: SweepFile = toml::from_str(&text)
        .map_err(|e| Error::Usage(format!("{}: {}", path.display(), e.message().trim())))?;
    let bad = |key: &str, msg: String| Error::Usage(format!("{}: {key}: {msg}", path.display()));
    for (key, list) in [
        ("shear_modulus", &spec.shear_modulus),
        ("pressure_drop", &spec.pressure_drop),
    ] {
        if list.is_empty() {
            return Err(bad(key, "is empty: give at least one value".into()));
        }
        if let Some(v) = list.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(bad(
                key,
                format!("contains {v}: every value must be a finite number > 0"),
            ));
        }
    }
    if let Some(b) = spec.max_beta {
        if !(b.is_finite() && b > 0.0) {
            return Err(bad(
                "max_beta",
                format!("= {b}: must be a finite number > 0"),
            ));
        }
        if points(&spec).is_empty() {
            let least = spec
                .shear_modulus
                .iter()
                .flat_map(|g| spec.pressure_drop.iter().map(move |dp| dp / g))
                .fold(f64::INFINITY, f64::min);
            return Err(bad(
                "max_beta",
                format!("= {b} leaves no point: the smallest beta = Delta P / G listed is {least}"),
            ));
        }
    }
    let given = Path::new(&spec.scene);
    let beside = path.parent().map(|d| d.join(given));
    let scene = match beside {
        Some(p) if p.is_file() => p,
        _ if given.is_file() => given.to_path_buf(),
        _ => {
            return Err(bad(
                "scene",
                format!(
                    "= {:?}: no such file next to the sweep file or in the working directory",
                    spec.scene
                ),
            ))
        }
    };
    // Every point's scene must be valid before any compute starts.
    let mut first = None;
    let mut problems = Vec::new();
    for p in points(&spec) {
        let loaded = crate::scene::load(Some(&scene), &point_overrides(&spec, &p))?;
        problems.push((p, dimensionless(&loaded.scene)));
        first.get_or_insert(loaded);
    }
    let loaded = first.expect("at least one point");
    // A rigid scene ignores G: its points would differ only by name.
    if loaded.scene.solid.model == crate::scene::SolidModel::Rigid && spec.shear_modulus.len() > 1 {
        return Err(bad(
            "shear_modulus",
            format!(
                "lists {} values, but the scene {} is rigid (solid.model = \"rigid\"), which G does \
                 not change: give one value, or a soft model in the scene or the sweep's set",
                spec.shear_modulus.len(),
                scene.display()
            ),
        ));
    }
    let diameter = loaded
        .scene
        .lattice
        .as_ref()
        .map(|l| l.diameter)
        .or_else(|| loaded.scene.cylinders.first().map(|c| 2.0 * c.radius))
        .unwrap_or(1.0);
    Ok(Sweep {
        file: path.to_path_buf(),
        scene,
        length: loaded.scene.domain.length,
        diameter,
        twins: if spec.reuse_similar && !spec.continuation {
            twins(&problems)
        } else {
            Vec::new()
        },
        spec,
    })
}

pub fn points(spec: &SweepFile) -> Vec<Point> {
    let seeds: Vec<Option<u64>> = if spec.seeds.is_empty() {
        vec![None]
    } else {
        spec.seeds.iter().map(|&s| Some(s)).collect()
    };
    let mut out = Vec::new();
    for &seed in &seeds {
        for &g in &spec.shear_modulus {
            for &dp in &spec.pressure_drop {
                if spec.max_beta.is_some_and(|b| dp / g > b) {
                    continue;
                }
                out.push(Point {
                    shear_modulus: g,
                    pressure_drop: dp,
                    seed,
                });
            }
        }
    }
    out
}

/// Under `continuation`, the point `p` starts from: the one before it in its chain, the points
/// of `order` of its seed and G, by Delta P (None for the first).
fn predecessor(order: &[Point], p: &Point) -> Option<Point> {
    order
        .iter()
        .filter(|q| {
            q.seed == p.seed
                && q.shear_modulus == p.shear_modulus
                && q.pressure_drop < p.pressure_drop
        })
        .max_by(|a, b| a.pressure_drop.total_cmp(&b.pressure_drop))
        .copied()
}

fn point_overrides(spec: &SweepFile, p: &Point) -> Vec<String> {
    let mut sets = spec.set.clone();
    sets.push(format!("solid.shear_modulus={}", p.shear_modulus));
    sets.push(format!("drive.pressure_drop={}", p.pressure_drop));
    if let Some(seed) = p.seed {
        sets.push(format!("lattice.seed={seed}"));
    }
    sets
}

/// Rows already in `results.csv`, by point key (none without the file). A row that does not read
/// is left out (its point is run again), with a warning; a file of another layout is refused.
fn existing(path: &Path) -> Result<BTreeMap<String, ResultRow>> {
    if !path.exists() {
        return Ok(BTreeMap::new());
    }
    Ok(outputs::results::read_rows(path)?
        .into_iter()
        .filter_map(|r| {
            r.map_err(|e| eprintln!("warning: {e}; that row's point is run again"))
                .ok()
        })
        .map(|r| (r.point().key(), r))
        .collect())
}

/// Whether the point's folder holds the checkpoint of an unfinished run of this same point
/// (`same_point`). Returns the checkpoint's step and the time limits of the point's scene now.
fn resumable(sweep: &Sweep, p: &Point, dir: &Path) -> Option<(usize, crate::scene::Time)> {
    let checkpoint = dir.join("checkpoint.json");
    if !checkpoint.is_file() || dir.join("summary.json").is_file() {
        return None;
    }
    let (text, state, _) = outputs::read_checkpoint(&checkpoint).ok()?;
    let time = same_point(sweep, p, &text, &checkpoint)?;
    Some((state.step, time))
}

/// The summary of a run of this same point that ended (steady, or at its time limits) in the
/// point's folder though the sweep has it as failed or not run: a point continued by hand,
/// `softbed run --restart DIR`, is taken into results.csv by the next sweep. The folder's
/// scene.toml, written with summary.json, is the scene that run ended with.
fn finished_by_hand(sweep: &Sweep, p: &Point, dir: &Path) -> Option<outputs::Summary> {
    let scene = dir.join("scene.toml");
    let text = std::fs::read_to_string(&scene).ok()?;
    same_point(sweep, p, &text, &scene)?;
    outputs::read_summary(dir).ok()
}

/// Whether the scene a run was made with (`text`, read from `origin`) is the point's scene now
/// but for what a rerun may change: the time limits (which a rerun may extend), the bounds on
/// the automatic dt (which change the path to the steady state, not the state) and the solver
/// recipe (which changes the cost, not the answer; a run keeps its own). Returns the time keys
/// of the point's scene now.
fn same_point(sweep: &Sweep, p: &Point, text: &str, origin: &Path) -> Option<crate::scene::Time> {
    let then = crate::scene::parse(text, Some(origin), &[]).ok()?;
    let now = crate::scene::load(Some(&sweep.scene), &point_overrides(&sweep.spec, p)).ok()?;
    let mut then = then.scene;
    // The scene as run lists the lattice's cylinders, which are compared instead.
    then.lattice = now.scene.lattice.clone();
    let time = &now.scene.time;
    then.time.max_time = time.max_time;
    then.time.max_steps = time.max_steps;
    then.time.dt_max = time.dt_max;
    then.time.dt_max_settled = time.dt_max_settled;
    then.solver = now.scene.solver.clone();
    (then == now.scene).then(|| now.scene.time.clone())
}

/// Renames a point folder that holds a checkpoint or a summary to the first free
/// `NAME.earlier-N` beside it, and returns the new name (None when there was nothing to keep).
fn set_aside(dir: &Path) -> Result<Option<PathBuf>> {
    let holds = |f: &str| dir.join(f).is_file();
    if !(holds("checkpoint.json") || holds("summary.json")) {
        return Ok(None);
    }
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let kept = (1..)
        .map(|n| dir.with_file_name(format!("{name}.earlier-{n}")))
        .find(|d| !d.exists())
        .expect("an unbounded range has a free name");
    std::fs::rename(dir, &kept).map_err(|e| Error::io(dir, e))?;
    Ok(Some(kept))
}

/// A line on stderr, above the progress bar when there is one.
fn say(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// Runs one point as `LAUNCHER... softbed run` (no launcher: softbed itself), continuing from the
/// point's checkpoint when an earlier sweep was stopped during it. None when `stop` ended it
/// before it ended by itself (its checkpoint is where a rerun continues).
fn run_point(
    exe: &Path,
    launcher: &[String],
    sweep: &Sweep,
    (p, from): (&Point, Option<&Path>),
    out: &Path,
    bar: &indicatif::ProgressBar,
    stop: &Halt,
) -> Option<ResultRow> {
    let dir = out.join("points").join(p.dir_name());
    let row = ResultRow::unmeasured(p);
    let failed = |why: String| ResultRow {
        status: format!("failed: {}", why.replace([',', '\n'], ";")),
        ..row.clone()
    };
    let mut cmd = match point_command(exe, launcher, sweep, (p, from), &dir, bar) {
        Ok(cmd) => cmd,
        Err(e) => return Some(failed(e.to_string())),
    };
    // A process group of its own: a Ctrl-C at the terminal reaches the sweep alone, which
    // passes it on once (a second signal would stop the run without its checkpoint).
    cmd.process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let output = match cmd.spawn().and_then(|child| wait_passing_stop(child, stop)) {
        Ok(o) => o,
        Err(e) => return Some(failed(format!("cannot start softbed: {e}"))),
    };
    if stop.asked() && !output.status.success() {
        return None;
    }
    Some(point_row(&output, sweep, p, &dir, bar))
}

/// The command that runs point `p` into `dir`: from its checkpoint when an earlier sweep was
/// stopped during it, else from the state in `from` (continuation) or from rest (what another
/// scene's run left in `dir` set aside).
fn point_command(
    exe: &Path,
    launcher: &[String],
    sweep: &Sweep,
    (p, from): (&Point, Option<&Path>),
    dir: &Path,
    bar: &indicatif::ProgressBar,
) -> Result<Command> {
    let mut cmd = match launcher.split_first() {
        Some((program, args)) => {
            let mut c = Command::new(program);
            c.args(args).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    if let Some((step, time)) = resumable(sweep, p, dir) {
        let note = format!(
            "G {} dP {}: continuing from its checkpoint at step {step}",
            p.shear_modulus, p.pressure_drop
        );
        say(bar, note);
        // The checkpoint holds the scene as run; the time limits and the bounds on the
        // automatic dt are taken from the sweep.
        cmd.arg("run").arg("--restart").arg(dir);
        let mut sets = vec![
            format!("time.max_time={}", time.max_time),
            format!("time.max_steps={}", time.max_steps),
            format!("time.dt_max={}", time.dt_max),
        ];
        if let Some(settled) = &time.dt_max_settled {
            sets.push(format!("time.dt_max_settled={settled}"));
        }
        for s in sets {
            cmd.arg("--set").arg(s);
        }
    } else {
        // What an earlier run left there is not this point's (another scene, or a run by
        // hand): kept beside it, never overwritten.
        if let Some(kept) = set_aside(dir)? {
            say(
                bar,
                format!(
                    "G {} dP {}: {} holds a run of another scene; kept as {}",
                    p.shear_modulus,
                    p.pressure_drop,
                    dir.display(),
                    kept.display()
                ),
            );
        }
        cmd.arg("run").arg(&sweep.scene);
        for s in point_overrides(&sweep.spec, p) {
            cmd.arg("--set").arg(s);
        }
        if let Some(from) = from {
            let note = format!(
                "G {} dP {}: starting from the steady state in {}",
                p.shear_modulus,
                p.pressure_drop,
                from.display()
            );
            say(bar, note);
            cmd.arg("--start-from").arg(from);
        }
    }
    cmd.arg("--out").arg(dir);
    Ok(cmd)
}

/// The row of a point from its run's output and summary.json.
fn point_row(
    output: &Output,
    sweep: &Sweep,
    p: &Point,
    dir: &Path,
    bar: &indicatif::ProgressBar,
) -> ResultRow {
    let row = ResultRow::unmeasured(p);
    let failed = |why: String| ResultRow {
        status: format!("failed: {}", why.replace([',', '\n'], ";")),
        ..row.clone()
    };
    // The run's own warnings, but for its not being steady (results.csv says that).
    let warnings: Vec<String> = String::from_utf8_lossy(&output.stderr)
        .lines()
        .filter(|l| l.starts_with("warning:") && !l.starts_with("warning: not steady"))
        .map(|l| format!("G {} dP {}: {l}", p.shear_modulus, p.pressure_drop))
        .collect();
    for w in warnings {
        say(bar, w);
    }
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        // softbed's own error line, else the first line with words in it (a launcher's message
        // may come in a box of dashes).
        let last = err
            .lines()
            .rev()
            .find(|l| l.starts_with("error:"))
            .or_else(|| {
                err.lines()
                    .map(str::trim)
                    .find(|l| l.chars().any(char::is_alphanumeric))
            })
            .unwrap_or("failed");
        return failed(last.trim_start_matches("error: ").to_string());
    }
    match outputs::read_summary(dir) {
        Ok(summary) => measured(row, &summary, sweep.diameter),
        Err(e) => failed(e.to_string()),
    }
}

/// Waits for a point's run, draining its output; sends it one SIGTERM once the sweep is asked to
/// stop, and kills it when asked again.
fn wait_passing_stop(mut child: Child, stop: &Halt) -> std::io::Result<Output> {
    fn drain(
        pipe: Option<impl std::io::Read + Send + 'static>,
    ) -> std::thread::JoinHandle<Vec<u8>> {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut buf);
            }
            buf
        })
    }
    let (out, err) = (drain(child.stdout.take()), drain(child.stderr.take()));
    let (mut told, mut killed) = (false, false);
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if !killed && stop.killing.load(Ordering::Relaxed) {
            child.kill()?;
            killed = true;
        }
        if !told && stop.asked() {
            // The child is not reaped yet, so its id is still its own.
            let pid = libc::pid_t::try_from(child.id()).unwrap_or(libc::pid_t::MAX);
            // SAFETY: kill(2) with a valid signal number has no memory effects.
            if unsafe { libc::kill(pid, libc::SIGTERM) } != 0 {
                let e = std::io::Error::last_os_error();
                eprintln!("could not pass the stop on to process {pid}: {e}");
            }
            told = true;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    Ok(Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    })
}

/// A point's row from its run's summary.json (`diameter`: the lattice spacing of K_t).
fn measured(row: ResultRow, summary: &outputs::Summary, diameter: f64) -> ResultRow {
    let (q, k, phi) = (summary.darcy_flux, summary.permeability, summary.porosity);
    let kt = C_AS_PUBLISHED * diameter * diameter * phi.powi(3);
    let soft = summary.soft.as_ref();
    // A rigid point is one steady solve; a soft one says how it ended, its iterations over all
    // its steps and its wall time over restarts.
    let steady = soft.is_none_or(|s| s.steady);
    ResultRow {
        darcy_flux: Some(q),
        permeability: Some(k),
        k_over_kt: Some(k / kt),
        porosity: Some(phi),
        steps: Some(soft.map_or(0, |s| s.steps as u64)),
        steady: Some(steady),
        sim_time: soft.map(|s| s.sim_time),
        q_change: soft.and_then(|s| s.q_change),
        min_surface_stretch: soft.and_then(|s| s.min_surface_stretch),
        wall_seconds: Some(soft.map_or(summary.wall_seconds, |s| s.run_wall_seconds)),
        ksp_iterations: Some(
            soft.map_or(summary.ksp_iterations, |s| s.total_ksp_iterations) as u64,
        ),
        status: match soft.map(|s| s.stopped_by) {
            None | Some(Stop::Steady) => "ok",
            Some(Stop::MaxSteps) => CUT,
            Some(Stop::MaxTime) => "not steady",
        }
        .into(),
        taken_from: None,
        ..row
    }
}

/// Writes results.csv with the points' rows in the sweep's order.
fn write_results(path: &Path, order: &[Point], rows: &BTreeMap<String, ResultRow>) -> Result<()> {
    outputs::write_results(path, order.iter().filter_map(|p| rows.get(&p.key())))
}

/// What a sweep did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Points run now.
    pub run: usize,
    /// Points found done in `results.csv`.
    pub skipped: usize,
    /// Points of those run that failed.
    pub failed: usize,
    /// Points taken from a twin at equal beta instead of being run (module docs).
    pub taken: usize,
    /// Points stopped by a signal (SIGINT, SIGTERM) before they ended, their checkpoints kept for
    /// the next sweep; 0 unless the sweep was stopped.
    pub interrupted: usize,
    /// Points not started because the sweep was stopped.
    pub not_started: usize,
}

/// Rows for the points taken from a twin (`sweep.twins`) whose twin has a row: all of them, but
/// for a point that holds a row of its own run (from a sweep that ran it) that did not fail.
fn fill_twins(sweep: &Sweep, rows: &mut BTreeMap<String, ResultRow>) {
    for (p, from) in &sweep.twins {
        if rows.get(&p.key()).is_some_and(ResultRow::done_itself) {
            continue;
        }
        if let Some(twin) = rows.get(&from.key()) {
            let row = ResultRow::from_twin(twin, from, p);
            rows.insert(p.key(), row);
        }
    }
}

/// The rows as the point folders under `out` hold them: a finished point's row read again from
/// its summary.json, so that results.csv follows what the runs wrote as this version of softbed
/// reads it; a failed or missing one taken from a run finished by hand (`finished_by_hand`).
fn rows_from_folders(
    sweep: &Sweep,
    out: &Path,
    order: &[Point],
    rows: &mut BTreeMap<String, ResultRow>,
) {
    for p in order {
        let dir = out.join("points").join(p.dir_name());
        match rows.get_mut(&p.key()) {
            Some(row) if !row.failed() => {
                if let Ok(summary) = outputs::read_summary(&dir) {
                    *row = measured(row.clone(), &summary, sweep.diameter);
                }
            }
            _ => {
                if let Some(summary) = finished_by_hand(sweep, p, &dir) {
                    eprintln!(
                        "G {} dP {}: taken from the run that ended in its folder (summary.json)",
                        p.shear_modulus, p.pressure_drop
                    );
                    let row = measured(ResultRow::unmeasured(p), &summary, sweep.diameter);
                    rows.insert(p.key(), row);
                }
            }
        }
    }
}

/// Runs the points not yet in `out/results.csv` or recorded there as failed, `jobs` at a time,
/// each through `launcher` (e.g. `mpiexec -n 2`; empty: one process per point), and fills in the
/// points taken from a twin as their twins finish.
pub fn run(sweep: &Sweep, out: &Path, jobs: usize, launcher: &[String]) -> Result<Outcome> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let exe = std::env::current_exe().map_err(|e| Error::io("softbed executable", e))?;
    let results = out.join("results.csv");
    let order = points(&sweep.spec);
    let mut rows = existing(&results)?;
    rows_from_folders(sweep, out, &order, &mut rows);
    fill_twins(sweep, &mut rows);
    // A failed point (or one whose run was interrupted) is run again, and so is one taken from a
    // twin by an earlier sweep that this one does not take; a twin's row follows its twin.
    let todo: VecDeque<Point> = order
        .iter()
        .copied()
        .filter(|p| {
            let twin = sweep.twins.iter().any(|(t, _)| t == p);
            !twin && !rows.get(&p.key()).is_some_and(ResultRow::done_itself)
        })
        .collect();
    let taken = sweep.twins.len();
    let skipped = order.len() - todo.len() - taken;
    outputs::write_sweep_meta(
        out,
        &SweepMeta {
            format_version: outputs::RESULTS_VERSION,
            sweep: sweep.file.clone(),
            scene: sweep.scene.clone(),
            length: sweep.length,
            diameter: sweep.diameter,
            c: C_AS_PUBLISHED,
        },
    )?;
    write_results(&results, &order, &rows)?;
    let total = todo.len();
    let bar = progress_bar(total);
    let stop = stop_on_signal()?;
    let queue = Arc::new(Mutex::new(todo));
    let done: BTreeMap<String, ResultRow> = rows
        .iter()
        .filter(|(_, r)| r.done_itself())
        .map(|(k, r)| (k.clone(), r.clone()))
        .collect();
    let finished = Arc::new(Mutex::new(done));
    let chains: Arc<[Point]> = order.clone().into();
    let (tx, rx) = mpsc::channel::<(Point, Option<ResultRow>)>();
    let workers: Vec<_> = (0..jobs.max(1).min(total.max(1)))
        .map(|_| {
            let worker = Worker {
                queue: Arc::clone(&queue),
                order: Arc::clone(&chains),
                finished: Arc::clone(&finished),
                exe: exe.clone(),
                out: out.to_path_buf(),
                launcher: launcher.to_vec(),
                bar: bar.clone(),
                sweep: sweep.clone(),
                stop: Arc::clone(&stop),
            };
            let tx = tx.clone();
            std::thread::spawn(move || worker.run(&tx))
        })
        .collect();
    drop(tx);
    let (mut failures, mut interrupted) = (0, 0);
    let started = std::time::Instant::now();
    for (p, row) in rx {
        let Some(row) = row else {
            interrupted += 1;
            say_stopped(&bar, out, &p);
            continue;
        };
        if row.failed() {
            failures += 1;
        }
        advance(&bar, &p, &row, total, started.elapsed().as_secs_f64());
        if let Ok(mut f) = finished.lock() {
            f.insert(p.key(), row.clone());
        }
        rows.insert(p.key(), row);
        fill_twins(sweep, &mut rows);
        write_results(&results, &order, &rows)?;
    }
    for w in workers {
        let _ = w.join();
    }
    bar.finish_and_clear();
    let not_started = queue.lock().map(|q| q.len()).unwrap_or(0);
    Ok(Outcome {
        run: total - interrupted - not_started,
        skipped,
        failed: failures,
        taken,
        interrupted,
        not_started,
    })
}

/// The sweep's progress bar over `total` points.
fn progress_bar(total: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} points, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Moves the progress bar on by point `p`, finished with `row`; without a terminal (a log file,
/// a batch job) one line per finished point instead.
fn advance(bar: &indicatif::ProgressBar, p: &Point, row: &ResultRow, total: usize, wall: f64) {
    bar.set_message(format!(
        "last: G {} dP {}",
        p.shear_modulus, p.pressure_drop
    ));
    bar.inc(1);
    if bar.is_hidden() {
        let done = bar.position() as usize;
        eprintln!("{}", progress_line(p, row, done, total, wall));
    }
}

/// Says that point `p` was stopped by a signal, and where the next sweep takes it up.
fn say_stopped(bar: &indicatif::ProgressBar, out: &Path, p: &Point) {
    let kept = out
        .join("points")
        .join(p.dir_name())
        .join("checkpoint.json");
    let next = if kept.is_file() {
        "its checkpoint kept for the next sweep"
    } else {
        "before its first checkpoint: the next sweep starts it again"
    };
    say(
        bar,
        format!(
            "G {} dP {}: stopped, {next}",
            p.shear_modulus, p.pressure_drop
        ),
    );
}

/// One of the `--jobs` threads of a sweep: it runs the queue's points one after another until
/// the queue is empty or the sweep is stopped.
struct Worker {
    queue: Arc<Mutex<VecDeque<Point>>>,
    /// The sweep's points in order, whose chains `continuation` follows.
    order: Arc<[Point]>,
    /// The rows of the points finished (by this sweep, or done by an earlier one), for
    /// `continuation`.
    finished: Arc<Mutex<BTreeMap<String, ResultRow>>>,
    exe: PathBuf,
    out: PathBuf,
    launcher: Vec<String>,
    bar: indicatif::ProgressBar,
    sweep: Sweep,
    stop: Arc<Halt>,
}

impl Worker {
    fn run(&self, tx: &mpsc::Sender<(Point, Option<ResultRow>)>) {
        while !self.stop.asked() {
            let (p, from) = match self.next() {
                Next::Ready(p, from) => (p, from),
                Next::Wait => {
                    std::thread::sleep(Duration::from_millis(200));
                    continue;
                }
                Next::Done => break,
            };
            let (exe, launcher, sweep, out) = (&self.exe, &self.launcher, &self.sweep, &self.out);
            let row = run_point(
                exe,
                launcher,
                sweep,
                (&p, from.as_deref()),
                out,
                &self.bar,
                &self.stop,
            );
            if tx.send((p, row)).is_err() {
                break;
            }
        }
    }

    /// The first point of the queue that can start: any, or under `continuation` the first
    /// whose predecessor has finished, with the folder of its steady state (None when it
    /// did not end steady: the point runs from rest).
    fn next(&self) -> Next {
        let Ok(mut queue) = self.queue.lock() else {
            return Next::Done;
        };
        if queue.is_empty() {
            return Next::Done;
        }
        if !self.sweep.spec.continuation {
            return queue
                .pop_front()
                .map_or(Next::Done, |p| Next::Ready(p, None));
        }
        let Ok(finished) = self.finished.lock() else {
            return Next::Done;
        };
        let ready = queue.iter().enumerate().find_map(|(n, p)| {
            let Some(before) = predecessor(&self.order, p) else {
                return Some((n, None));
            };
            let row = finished.get(&before.key())?;
            let dir = self.out.join("points").join(row.run_dir_name());
            let steady = row.status == "ok" && dir.join("checkpoint.json").is_file();
            Some((n, steady.then_some(dir)))
        });
        match ready {
            Some((n, from)) => queue.remove(n).map_or(Next::Done, |p| Next::Ready(p, from)),
            None => Next::Wait,
        }
    }
}

/// What a worker does next.
enum Next {
    /// Runs the point, from the state in the folder when one is given.
    Ready(Point, Option<PathBuf>),
    /// Waits for a point still running (the predecessor of every point left).
    Wait,
    Done,
}

/// What SIGINT and SIGTERM ask of a sweep: the first, to stop (its points' runs told to stop
/// after their step in progress, no new one started); a second, to kill the runs and end now.
#[derive(Default)]
struct Halt {
    asked: AtomicBool,
    killing: AtomicBool,
}

impl Halt {
    fn asked(&self) -> bool {
        self.asked.load(Ordering::Relaxed)
    }
}

/// A `Halt` that a thread sets from the signals as they come.
fn stop_on_signal() -> Result<Arc<Halt>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let stop = Arc::new(Halt::default());
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .map_err(|e| Error::io("signal handler", e))?;
    let set = Arc::clone(&stop);
    std::thread::spawn(move || {
        for (n, _) in signals.forever().enumerate() {
            let flag = if n == 0 { &set.asked } else { &set.killing };
            flag.store(true, Ordering::Relaxed);
        }
    });
    Ok(stop)
}

/// A finished point in words, with the sweep's progress after `done` of `total` points in
/// `elapsed` seconds and the time left at that pace.
fn progress_line(p: &Point, row: &ResultRow, done: usize, total: usize, elapsed: f64) -> String {
    let result = match (row.k_over_kt, row.steps, row.wall_seconds) {
        // A rigid point is one solve, without steps.
        (Some(k), Some(0), Some(wall)) => format!("k/K_t {k:.4}, {wall:.0} s, {}", row.status),
        (Some(k), Some(steps), Some(wall)) => {
            format!("k/K_t {k:.4}, {steps} steps, {wall:.0} s, {}", row.status)
        }
        _ => row.status.clone(),
    };
    let left = elapsed / done.max(1) as f64 * total.saturating_sub(done) as f64;
    format!(
        "[{done}/{total}] G {} dP {}: {result} ({:.0} s so far, about {:.0} s left)",
        p.shear_modulus, p.pressure_drop, elapsed, left
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The twins of the 2 x 2 sweep of configs/bed_8x9.toml over G and Delta P in {1, 2} with the
    /// extra overrides `set`.
    fn twins_with<S: AsRef<str>>(set: &[S]) -> Vec<(Point, Point)> {
        let spec = SweepFile {
            scene: "bed_8x9.toml".into(),
            shear_modulus: vec![1.0, 2.0],
            pressure_drop: vec![1.0, 2.0],
            seeds: vec![],
            set: set.iter().map(|s| s.as_ref().to_string()).collect(),
            reuse_similar: true,
            max_beta: None,
            continuation: false,
        };
        let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/bed_8x9.toml");
        let problems: Vec<_> = points(&spec)
            .into_iter()
            .map(|p| {
                let loaded = crate::scene::load(Some(&scene), &point_overrides(&spec, &p)).unwrap();
                (p, dimensionless(&loaded.scene))
            })
            .collect();
        twins(&problems)
    }

    /// The map's tether of kappa `kappa` in place of the cores, stopping at 40 mu/G.
    fn tethered(kappa: impl std::fmt::Display) -> [String; 4] {
        [
            "time.max_time=40 mu/G".into(),
            "solid.band=\"reference-map\"".into(),
            "solid.core_radius_fraction=0".into(),
            format!("solid.tether_stiffness={kappa}"),
        ]
    }

    #[test]
    fn points_at_equal_beta_are_one_problem_only_without_inertia_and_with_times_in_mu_over_g() {
        let at = |g: f64, dp: f64| Point {
            shear_modulus: g,
            pressure_drop: dp,
            seed: None,
        };
        let relative = twins_with(&["time.max_time=40 mu/G"]);
        assert_eq!(relative, vec![(at(2.0, 2.0), at(1.0, 1.0))]);
        // A stop in absolute time, a fixed dt, inertia, another solid model: G matters apart.
        for other in [
            &["time.max_time=40"][..],
            &["time.max_time=40 mu/G", "time.dt=0.5"],
            &["time.max_time=40 mu/G", "fluid.inertia=true"],
            &["time.max_time=40 mu/G", "time.dt_max=0.5"],
            &["time.max_time=40 mu/G", "solid.model=\"mooney-rivlin\""],
        ] {
            assert!(twins_with(other).is_empty(), "{other:?}");
        }
        // A tether in G/D^2 holds every G alike; one in absolute units does not.
        assert!(twins_with(&tethered(1e3)).is_empty());
        assert_eq!(twins_with(&tethered("\"100 G/D^2\"")), relative);
        // The twin's row: q scales with Delta P, the time reached with mu/G.
        let twin = ResultRow {
            darcy_flux: Some(1e-5),
            permeability: Some(3e-5),
            k_over_kt: Some(0.06),
            steps: Some(44),
            sim_time: Some(40.0),
            q_change: Some(1e-3),
            wall_seconds: Some(30.0),
            ksp_iterations: Some(500),
            status: "not steady".into(),
            min_surface_stretch: Some(0.8),
            ..ResultRow::unmeasured(&at(1.0, 1.0))
        };
        let row = ResultRow::from_twin(&twin, &at(1.0, 1.0), &at(2.0, 2.0));
        assert_eq!(
            (row.darcy_flux, row.permeability, row.k_over_kt),
            (Some(2e-5), Some(3e-5), Some(0.06))
        );
        assert_eq!(
            (row.sim_time, row.steps, row.beta),
            (Some(20.0), Some(44), 1.0)
        );
        assert_eq!((row.wall_seconds, row.ksp_iterations), (None, None));
        assert_eq!(row.taken_from.as_deref(), Some("G1_dP1_seed-"));
        // The shape is the twin's: so is its surface's stretch.
        assert_eq!(row.min_surface_stretch, Some(0.8));
        let failed = ResultRow {
            status: "failed: B degenerate".into(),
            ..twin
        };
        let row = ResultRow::from_twin(&failed, &at(1.0, 1.0), &at(2.0, 2.0));
        assert!(row.failed(), "{}", row.status);
        assert_eq!(row.status, "failed: as its twin G1_dP1_seed-: B degenerate");
    }

    #[test]
    fn a_folder_of_another_run_is_kept_beside_the_point() {
        let root = std::env::temp_dir().join(format!("softbed-{}-aside", std::process::id()));
        let dir = root.join("G1_dP5_seed1");
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(
            set_aside(&dir).unwrap(),
            None,
            "an empty folder has nothing to keep"
        );
        for n in 1..=2 {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("summary.json"), format!("{n}")).unwrap();
            let kept = set_aside(&dir).unwrap().unwrap();
            assert_eq!(kept, root.join(format!("G1_dP5_seed1.earlier-{n}")));
            assert_eq!(
                std::fs::read_to_string(kept.join("summary.json")).unwrap(),
                format!("{n}")
            );
            assert!(!dir.exists());
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_finished_point_is_reported_with_the_time_left() {
        let p = Point {
            shear_modulus: 1.0,
            pressure_drop: 5.0,
            seed: Some(1),
        };
        let row = ResultRow {
            k_over_kt: Some(0.0618397),
            steps: Some(59),
            wall_seconds: Some(197.3),
            status: "not steady".into(),
            ..ResultRow::unmeasured(&p)
        };
        assert_eq!(
            progress_line(&p, &row, 4, 36, 600.0),
            "[4/36] G 1 dP 5: k/K_t 0.0618, 59 steps, 197 s, not steady (600 s so far, about 4800 s left)"
        );
        let failed = ResultRow {
            status: "failed: the reason".into(),
            ..ResultRow::unmeasured(&p)
        };
        assert!(progress_line(&p, &failed, 36, 36, 10.0)
            .ends_with("failed: the reason (10 s so far, about 0 s left)"));
    }

    /// A summary with the measures `measured` reads, the rest zero.
    fn summary(q: f64, k: f64, phi: f64, soft: Option<outputs::SoftSummary>) -> outputs::Summary {
        outputs::Summary {
            darcy_flux: q,
            permeability: k,
            porosity: phi,
            ksp_iterations: 9,
            wall_seconds: 40.0,
            soft,
            ..outputs::Summary::default()
        }
    }

    /// A soft run's part: how it ended, its steps, all its iterations and its wall time.
    fn soft(stopped_by: Stop, steps: usize, its: usize, wall: f64) -> outputs::SoftSummary {
        outputs::SoftSummary {
            steady: stopped_by == Stop::Steady,
            stopped_by,
            steps,
            total_ksp_iterations: its,
            run_wall_seconds: wall,
            ..outputs::SoftSummary::default()
        }
    }

    #[test]
    fn a_points_predecessor_is_the_one_before_it_at_its_seed_and_g() {
        let spec = SweepFile {
            scene: String::new(),
            shear_modulus: vec![1.0, 2.0],
            pressure_drop: vec![5.0, 0.5, 1.0],
            seeds: vec![1, 2],
            set: vec![],
            reuse_similar: true,
            max_beta: None,
            continuation: true,
        };
        let order = points(&spec);
        let at = |g: f64, dp: f64, seed: u64| Point {
            shear_modulus: g,
            pressure_drop: dp,
            seed: Some(seed),
        };
        assert_eq!(predecessor(&order, &at(2.0, 5.0, 2)), Some(at(2.0, 1.0, 2)));
        assert_eq!(predecessor(&order, &at(1.0, 1.0, 1)), Some(at(1.0, 0.5, 1)));
        assert_eq!(predecessor(&order, &at(1.0, 0.5, 2)), None);
    }

    #[test]
    fn max_beta_leaves_out_the_points_above_it_and_a_bad_value_is_refused_with_its_key() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("softbed-{}-max-beta", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("s.toml");
        let write = |max_beta: &str| {
            let text = format!(
                "scene = {:?}\nshear_modulus = [1.0, 50.0]\npressure_drop = [0.5, 5.0, 50.0]\n{max_beta}",
                root.join("configs/bed_8x9.toml").display().to_string()
            );
            std::fs::write(&file, text).unwrap();
            load(&file)
        };
        let all = write("").unwrap();
        assert_eq!(points(&all.spec).len(), 6);
        let some = write("max_beta = 10.0").unwrap();
        let betas: Vec<f64> = points(&some.spec)
            .iter()
            .map(|p| p.pressure_drop / p.shear_modulus)
            .collect();
        assert_eq!(betas, vec![0.5, 5.0, 0.01, 0.1, 1.0]);
        for (bad, says) in [
            ("max_beta = -1.0", "must be a finite number > 0"),
            (
                "max_beta = 0.001",
                "leaves no point: the smallest beta = Delta P / G listed is 0.01",
            ),
        ] {
            let e = write(bad).err().expect("refused").to_string();
            assert!(e.contains("s.toml: max_beta") && e.contains(says), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_point_finished_by_hand_with_other_dt_bounds_is_taken_and_another_scenes_run_is_not() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let sweep = load(&root.join("configs/sweep_8x9_34_tether100.toml")).unwrap();
        let p = Point {
            shear_modulus: 0.5,
            pressure_drop: 50.0,
            seed: Some(1),
        };
        let dir = std::env::temp_dir().join(format!("softbed-{}-by-hand", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |extra: &str| {
            let mut sets = point_overrides(&sweep.spec, &p);
            sets.push(extra.to_string());
            let loaded = crate::scene::load(Some(&sweep.scene), &sets).unwrap();
            std::fs::write(dir.join("scene.toml"), loaded.as_run_toml()).unwrap();
        };
        let ended = outputs::Summary {
            format_version: outputs::SUMMARY_VERSION,
            ..summary(1e-3, 4e-5, 0.42, Some(soft(Stop::Steady, 900, 9000, 600.0)))
        };
        outputs::write_summary(&dir, &ended).unwrap();
        // Continued by hand with a smaller dt once settled: the same point.
        write("time.dt_max_settled=1 mu/G");
        let taken = finished_by_hand(&sweep, &p, &dir).expect("the same point");
        assert_eq!(taken.permeability, 4e-5);
        // A run of another drive in the folder is not this point's.
        write("drive.pressure_drop=10");
        assert!(finished_by_hand(&sweep, &p, &dir).is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_soft_points_row_counts_its_whole_run() {
        let p = Point {
            shear_modulus: 1.0,
            pressure_drop: 50.0,
            seed: None,
        };
        // A soft run continued from a checkpoint and cut by time.max_steps: `ksp_iterations` is
        // the last solve's, `total_ksp_iterations` the run's; `run_wall_seconds` adds the part
        // before the restart.
        let cut = summary(
            2e-4,
            1e-5,
            0.5,
            Some(soft(Stop::MaxSteps, 300, 3100, 100.0)),
        );
        let r = measured(ResultRow::unmeasured(&p), &cut, 0.2);
        assert_eq!(r.ksp_iterations, Some(3100));
        assert_eq!(r.wall_seconds, Some(100.0));
        assert!(r.cut() && r.steady == Some(false));
        approx::assert_relative_eq!(r.k_over_kt.unwrap(), 1e-5 / (C_AS_PUBLISHED * 0.04 * 0.125));
        let late = summary(2e-4, 1e-5, 0.5, Some(soft(Stop::MaxTime, 300, 3100, 100.0)));
        assert_eq!(
            measured(ResultRow::unmeasured(&p), &late, 0.2).status,
            "not steady"
        );
        // A rigid point: one solve, no restarts.
        let rigid = summary(2e-4, 1e-5, 0.5, None);
        let r = measured(ResultRow::unmeasured(&p), &rigid, 0.2);
        assert_eq!((r.ksp_iterations, r.wall_seconds), (Some(9), Some(40.0)));
        assert_eq!(r.status, "ok");
    }

    #[test]
    fn a_summary_is_read_typed_and_one_of_another_version_or_short_of_a_key_is_refused() {
        let dir = std::env::temp_dir().join(format!("softbed-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("summary.json");
        let written = summary(2e-4, 1e-5, 0.5, Some(soft(Stop::MaxTime, 30, 310, 10.0)));
        let mut value = serde_json::to_value(outputs::Summary {
            format_version: outputs::SUMMARY_VERSION,
            true_relative_residual: f64::NAN,
            ..written
        })
        .unwrap();
        std::fs::write(&file, value.to_string()).unwrap();
        let back = outputs::read_summary(&dir).unwrap();
        assert_eq!(back.soft.as_ref().map(|s| s.steps), Some(30));
        // NaN went out as null and comes back.
        assert!(back.true_relative_residual.is_nan());
        value["format_version"] = 2.into();
        std::fs::write(&file, value.to_string()).unwrap();
        let e = outputs::read_summary(&dir).unwrap_err().to_string();
        assert!(
            e.contains("summary.json: format_version 2, where this build reads 1"),
            "{e}"
        );
        value.as_object_mut().unwrap().remove("format_version");
        std::fs::write(&file, value.to_string()).unwrap();
        let e = outputs::read_summary(&dir).unwrap_err().to_string();
        assert!(e.contains("no format_version"), "{e}");
        value["format_version"] = 1.into();
        value.as_object_mut().unwrap().remove("porosity");
        std::fs::write(&file, value.to_string()).unwrap();
        let e = outputs::read_summary(&dir).unwrap_err().to_string();
        assert!(e.contains("summary.json") && e.contains("porosity"), "{e}");
        // A soft part short of a key is not read as a rigid run.
        value["porosity"] = 0.5.into();
        value.as_object_mut().unwrap().remove("run_wall_seconds");
        std::fs::write(&file, value.to_string()).unwrap();
        let e = outputs::read_summary(&dir).unwrap_err().to_string();
        assert!(e.contains("run_wall_seconds"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
