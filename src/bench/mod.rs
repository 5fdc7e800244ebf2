//! `softbed bench stokes`: one steady solve of the benchmark scene (`configs/bench.toml`) at N x N
//! cells for each shipped recipe, timed as whole processes, side by side with PETSc's own DMStag
//! ex4 (variable-viscosity Stokes on a staggered grid) and KSP ex2 (5-point Poisson, CG + BoomerAMG),
//! both built from the examples that come with PETSc, on the same number of cells in the same run.

pub mod mpi;
pub mod report;
pub mod soft;

use crate::error::{Error, Result};
use crate::io;
use crate::scene::SHIPPED_OPTIONS;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

pub const BENCH_SCENE: &str = include_str!("../../configs/bench.toml");

const BED_SCENE: &str = include_str!("../../configs/bed_8x9.toml");
/// The recipes of the bed rows: the bed config's, and the Schur preconditioner it replaced.
const BED_RECIPES: [&str; 2] = ["schur_darcy_bcgs.opts", "bed_schur.opts"];

/// ex4 option sets from its TEST block (isoviscous, nondimensional, multigrid on the faces), run
/// with the tolerance of softbed's iterative recipes; the faster one is the reference.
const EX4_OPTION_SETS: &[(&str, &str)] = &[
    (
        "isovisc_nondim_abf_mg",
        "-dim 2 -coefficients layers -nondimensional 1 -isoviscous -pc_type fieldsplit -pc_fieldsplit_type schur \
         -fieldsplit_element_ksp_type preonly -pc_fieldsplit_detect_saddle_point false -fieldsplit_face_pc_type mg \
         -fieldsplit_face_pc_mg_levels 3 -fieldsplit_face_pc_mg_galerkin -ksp_type fgmres -fieldsplit_element_pc_type none \
         -fieldsplit_face_mg_levels_ksp_max_it 6 -pc_fieldsplit_schur_fact_type upper",
    ),
    (
        "isovisc_nondim_abf_mg_2",
        "-dim 2 -coefficients layers -nondimensional -isoviscous -eta1 1.0 -ksp_type fgmres -pc_type fieldsplit \
         -pc_fieldsplit_type schur -pc_fieldsplit_schur_fact_type upper -build_auxiliary_operator \
         -fieldsplit_element_ksp_type preonly -fieldsplit_element_pc_type jacobi -fieldsplit_face_pc_type mg \
         -fieldsplit_face_pc_mg_levels 3 -fieldsplit_face_pc_mg_galerkin -fieldsplit_face_mg_levels_pc_type jacobi \
         -fieldsplit_face_mg_levels_ksp_type chebyshev",
    ),
];

pub struct BenchOptions {
    pub sizes: Vec<usize>,
    pub recipes: Vec<String>,
    /// Cells per D of the rigid 8 x 9 bed rows.
    pub beds: Vec<usize>,
    pub out: PathBuf,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub cells: usize,
    pub unknowns: usize,
    pub solver: String,
    pub iterations: Option<usize>,
    /// KSPSolve (softbed) or the whole process (references).
    pub solve_seconds: Option<f64>,
    pub process_seconds: f64,
    /// The process's peak memory (softbed runs).
    pub peak_memory_mib: Option<f64>,
    pub status: String,
}

impl Row {
    /// A finished `softbed run` of `cells` cells (three unknowns each) as a row named `solver`.
    fn softbed(cells: usize, solver: String, done: &Finished) -> Self {
        let summary = done.summary.as_ref();
        Row {
            cells,
            unknowns: 3 * cells,
            solver,
            iterations: summary.map(|s| s.ksp_iterations),
            solve_seconds: summary.map(|s| s.timings.solve),
            process_seconds: done.seconds,
            peak_memory_mib: summary.map(|s| s.peak_memory_mib),
            status: done.status("converged"),
        }
    }
}

fn petsc_examples() -> Option<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(d) = std::env::var("PETSC_DIR") {
        roots.push(PathBuf::from(d).join("share/petsc/examples/src"));
    }
    if let Ok(entries) = std::fs::read_dir("/usr/share/petsc") {
        for e in entries.flatten() {
            roots.push(e.path().join("share/petsc/examples/src"));
        }
    }
    roots
        .into_iter()
        .find(|r| r.join("dm/impls/stag/tutorials/ex4.c").is_file())
}

/// Builds a PETSc example with mpicc and PETSc's pkg-config flags, into `dir`.
fn build_example(src: &Path, dir: &Path, name: &str) -> Result<PathBuf> {
    let exe = dir.join(name);
    let flags = Command::new("pkg-config")
        .args(["--cflags", "--libs", "PETSc"])
        .output()
        .map_err(|e| Error::io("pkg-config", e))?;
    let flags = String::from_utf8_lossy(&flags.stdout).to_string();
    let out = Command::new("mpicc")
        .arg("-O2")
        .arg(src)
        .arg("-o")
        .arg(&exe)
        .args(flags.split_whitespace())
        .arg("-lm")
        .output()
        .map_err(|e| Error::io("mpicc", e))?;
    if !out.status.success() {
        return Err(Error::Usage(format!(
            "mpicc {}: {}",
            src.display(),
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    Ok(exe)
}

/// Runs a command and returns (seconds, stdout, success).
fn timed(cmd: &mut Command) -> Result<(f64, String, bool)> {
    let t = Instant::now();
    let out = cmd.output().map_err(|e| Error::io(format!("{cmd:?}"), e))?;
    let secs = t.elapsed().as_secs_f64();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    Ok((secs, text, out.status.success()))
}

/// A finished `softbed run` process of a benchmark.
struct Finished {
    seconds: f64,
    /// stdout and stderr.
    text: String,
    /// Its summary.json, if the run succeeded.
    summary: Option<crate::outputs::Summary>,
}

impl Finished {
    /// Runs `cmd` (a `softbed run` writing into `dir`), timed as a whole process.
    fn run(cmd: &mut Command, dir: &Path) -> Result<Self> {
        let (seconds, text, ok) = timed(cmd)?;
        // A run that succeeded wrote its summary: one that does not read is this build's fault.
        let summary = if ok {
            Some(crate::outputs::read_summary(dir)?)
        } else {
            None
        };
        Ok(Finished {
            seconds,
            text,
            summary,
        })
    }

    /// `done` for a run with a summary, else the run's last error line.
    fn status(&self, done: &str) -> String {
        match self.summary {
            Some(_) => done.to_string(),
            None => self
                .text
                .lines()
                .rev()
                .find(|l| l.starts_with("error"))
                .unwrap_or("failed")
                .to_string(),
        }
    }
}

/// `softbed run SCENE --set S... --out DIR` as a process of its own: through `launcher` (its
/// program and own arguments, then `-n RANKS`) where one is given, else softbed itself.
pub(crate) fn softbed_run(
    launcher: Option<(&[String], usize)>,
    scene: &Path,
    sets: &[String],
    dir: &Path,
) -> Result<Command> {
    let me = std::env::current_exe().map_err(|e| Error::io("softbed executable", e))?;
    let mut cmd = match launcher {
        Some((launcher, ranks)) => {
            let (program, args) = launcher
                .split_first()
                .ok_or_else(|| Error::Usage("--launcher is empty".into()))?;
            let mut c = Command::new(program);
            c.args(args).args(["-n", &ranks.to_string()]).arg(&me);
            c
        }
        None => Command::new(&me),
    };
    cmd.arg("run").arg(scene);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.arg("--out").arg(dir);
    Ok(cmd)
}

/// A table cell: the value formatted, or "-" where it was not measured.
fn cell<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map_or_else(|| "-".to_string(), f)
}

fn iterations_in(text: &str) -> Option<usize> {
    text.lines()
        .rev()
        .find_map(|l| l.split("iterations ").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

pub fn stokes(opts: &BenchOptions) -> Result<Vec<Row>> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let scene = opts.out.join("bench.toml");
    io::write_atomic(&scene, BENCH_SCENE.as_bytes())?;
    let examples = petsc_examples();
    let (ex4, ex2) = match &examples {
        Some(src) => {
            eprintln!(
                "building PETSc's DMStag ex4 and KSP ex2 from {}",
                src.display()
            );
            (
                Some(build_example(
                    &src.join("dm/impls/stag/tutorials/ex4.c"),
                    &opts.out,
                    "ex4",
                )?),
                Some(build_example(
                    &src.join("ksp/ksp/tutorials/ex2.c"),
                    &opts.out,
                    "ex2",
                )?),
            )
        }
        None => {
            eprintln!("warning: PETSc's examples were not found (Debian: libpetsc3.18-dev-examples); no reference runs");
            (None, None)
        }
    };
    let mut rows = Vec::new();
    for &n in &opts.sizes {
        for recipe in &opts.recipes {
            let run_dir = opts.out.join(format!("run-{n}-{recipe}"));
            eprintln!("softbed {n}x{n} {recipe} ...");
            let sets = [
                format!("domain.cells_x={n}"),
                format!("domain.cells_y={n}"),
                format!("solver.options_file=configs/{recipe}"),
            ];
            let done = Finished::run(&mut softbed_run(None, &scene, &sets, &run_dir)?, &run_dir)?;
            rows.push(Row::softbed(n * n, format!("softbed {recipe}"), &done));
        }
        if let Some(ex4) = &ex4 {
            let mut best: Option<Row> = None;
            for (name, args) in EX4_OPTION_SETS {
                eprintln!("ex4 {n}x{n} {name} ...");
                let (secs, text, ok) =
                    timed(Command::new(ex4).args(args.split_whitespace()).args([
                        "-stag_grid_x",
                        &n.to_string(),
                        "-stag_grid_y",
                        &n.to_string(),
                        "-ksp_rtol",
                        "1e-9",
                        "-ksp_converged_reason",
                    ]))?;
                let row = Row {
                    cells: n * n,
                    unknowns: 3 * n * n,
                    solver: format!("PETSc DMStag ex4 ({name})"),
                    iterations: iterations_in(&text),
                    solve_seconds: None,
                    process_seconds: secs,
                    peak_memory_mib: None,
                    status: if ok && text.contains("CONVERGED") {
                        "converged".into()
                    } else {
                        "failed".into()
                    },
                };
                if row.status == "converged"
                    && best
                        .as_ref()
                        .is_none_or(|b| row.process_seconds < b.process_seconds)
                {
                    best = Some(row);
                }
            }
            rows.extend(best);
        }
        if let Some(ex2) = &ex2 {
            rows.push(ex2_row(ex2, n, n)?);
        }
    }
    let bed_scene = opts.out.join("bed_8x9.toml");
    if !opts.beds.is_empty() {
        io::write_atomic(&bed_scene, BED_SCENE.as_bytes())?;
    }
    for &cpd in &opts.beds {
        rows.extend(bed_rows(opts, &bed_scene, cpd)?);
        if let Some(ex2) = &ex2 {
            rows.push(ex2_row(ex2, 8 * cpd, 9 * cpd)?);
        }
    }
    Ok(rows)
}

/// The rigid 8 x 9 bed at `cpd` cells per D (8 cpd x 9 cpd cells), one steady solve per bed
/// recipe among the bench's, each at its own tolerance; `scene` is the bed's file.
fn bed_rows(opts: &BenchOptions, scene: &Path, cpd: usize) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for recipe in BED_RECIPES
        .iter()
        .filter(|r| opts.recipes.iter().any(|o| o == *r))
    {
        let run_dir = opts.out.join(format!("run-bed-{cpd}-{recipe}"));
        eprintln!("softbed rigid 8 x 9 bed, {cpd} cells per D, {recipe} ...");
        let sets = [
            "solid.model=\"rigid\"".to_string(),
            format!("lattice.cells_per_diameter={cpd}"),
            format!("solver.options_file=configs/{recipe}"),
            "solver.options=\"\"".into(),
            "output.vtk=false".into(),
        ];
        let done = Finished::run(&mut softbed_run(None, scene, &sets, &run_dir)?, &run_dir)?;
        let name = format!("softbed rigid 8 x 9 bed {recipe}");
        rows.push(Row::softbed(72 * cpd * cpd, name, &done));
    }
    Ok(rows)
}

/// PETSc's KSP ex2 (5-point Poisson, CG + BoomerAMG to 1e-8) on `m` x `n` cells.
fn ex2_row(ex2: &Path, m: usize, n: usize) -> Result<Row> {
    eprintln!("ex2 {m}x{n} ...");
    let (secs, text, ok) = timed(Command::new(ex2).args([
        "-m",
        &m.to_string(),
        "-n",
        &n.to_string(),
        "-ksp_type",
        "cg",
        "-pc_type",
        "hypre",
        "-pc_hypre_type",
        "boomeramg",
        "-ksp_rtol",
        "1e-8",
        "-ksp_converged_reason",
    ]))?;
    Ok(Row {
        cells: m * n,
        unknowns: m * n,
        solver: "PETSc KSP ex2 (Poisson, CG + BoomerAMG)".into(),
        iterations: iterations_in(&text),
        solve_seconds: None,
        process_seconds: secs,
        peak_memory_mib: None,
        status: if ok {
            "converged".into()
        } else {
            "failed".into()
        },
    })
}

/// The table as Markdown, with the ratios to the references at the same size and the fitted
/// exponent of cost against cells for each recipe.
pub fn report(rows: &[Row]) -> String {
    let mut s = String::from("| cells | unknowns | solver | iterations | KSPSolve s | process s | / ex4 | / ex2 | GiB per M unknowns | status |\n|---|---|---|---|---|---|---|---|---|---|\n");
    let reference = |cells: usize, key: &str| {
        rows.iter()
            .find(|r| r.cells == cells && r.solver.contains(key) && r.status == "converged")
            .map(|r| r.process_seconds)
    };
    for r in rows {
        let ratio = |key: &str| match (r.solver.starts_with("softbed"), reference(r.cells, key)) {
            (true, Some(t)) => format!("{:.2}", r.process_seconds / t),
            _ => "".into(),
        };
        let memory = r.peak_memory_mib.map_or("".into(), |m| {
            format!("{:.2}", m / 1024.0 / (r.unknowns as f64 / 1e6))
        });
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2} | {} | {} | {} | {} |\n",
            r.cells,
            r.unknowns,
            r.solver,
            r.iterations.map_or("".into(), |i| i.to_string()),
            r.solve_seconds.map_or("".into(), |t| format!("{t:.2}")),
            r.process_seconds,
            ratio("ex4"),
            ratio("ex2"),
            memory,
            r.status
        ));
    }
    let mut solvers: Vec<&str> = rows.iter().map(|r| r.solver.as_str()).collect();
    solvers.dedup();
    solvers.sort();
    solvers.dedup();
    let sizes = {
        let mut c: Vec<usize> = rows.iter().map(|r| r.cells).collect();
        c.sort_unstable();
        c.dedup();
        c.len()
    };
    if sizes < 2 {
        s.push_str("\nOne size run: no fit of the cost against cells.\n");
        return s;
    }
    s.push_str("\nCost against cells, fitted t ~ cells^a over the sizes run (process time):\n\n");
    for name in solvers {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.solver == name && r.status == "converged")
            .map(|r| ((r.cells as f64).ln(), r.process_seconds.ln()))
            .collect();
        if pts.len() >= 2 {
            let n = pts.len() as f64;
            let (mx, my) = (
                pts.iter().map(|p| p.0).sum::<f64>() / n,
                pts.iter().map(|p| p.1).sum::<f64>() / n,
            );
            let a = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
                / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
            s.push_str(&format!("- {name}: a = {a:.2}\n"));
        }
    }
    s
}

/// The recipes a benchmark runs: those requested, each a shipped options file, or all of them.
pub fn recipes(requested: Vec<String>) -> Result<Vec<String>> {
    if requested.is_empty() {
        return Ok(SHIPPED_OPTIONS.iter().map(|(n, _)| n.to_string()).collect());
    }
    for r in &requested {
        if !SHIPPED_OPTIONS.iter().any(|(n, _)| n == r) {
            return Err(Error::Usage(format!(
                "--recipes: {r} is not a shipped options file (see softbed info)"
            )));
        }
    }
    Ok(requested)
}

/// Cores and memory of this machine, for the report.
pub fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines().find(|l| l.starts_with("MemTotal")).map(|l| {
                l.split_whitespace()
                    .nth(1)
                    .unwrap_or("0")
                    .parse::<f64>()
                    .unwrap_or(0.0)
            })
        })
        .map_or("?".into(), |kb| format!("{:.1} GiB", kb / 1048576.0));
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| format!(" ({})", m.split_whitespace().collect::<Vec<_>>().join(" ")))
        })
        .unwrap_or_default();
    format!("{cores} cores{cpu}, {mem}")
}

/// `softbed bench accuracy`: speed against error for a rigid hexagonal array (periodic unit cell
/// of two cylinders, flow along a lattice row) at several resolutions and recipes. The reference is
/// the finest resolution solved by `lu.opts` (else by the first recipe that solved it).
pub struct AccuracyOptions {
    pub cells_per_diameter: Vec<usize>,
    pub recipes: Vec<String>,
    pub solid_fraction: f64,
    pub case: AccuracyCase,
    pub out: PathBuf,
}

/// The scene whose error is measured against time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AccuracyCase {
    /// Rigid hexagonal array (periodic two-cylinder cell): k of the steady solve.
    HexArray,
    /// The soft 8 x 9 bed of configs/quick.toml (gap 0.15) with neo-Hookean cylinders, G = 1,
    /// Delta P = 5: q at t = 2 mu/G, from rest.
    SoftBed,
}

/// The soft-bed point: the built-in default bed made soft, run to t = 2, through the same
/// overrides as `softbed run --set`. The scene as run (its lattice expanded), and its cells.
fn soft_bed(cells_per_diameter: usize, recipe: &str) -> Result<(String, usize)> {
    let sets = [
        format!("lattice.cells_per_diameter={cells_per_diameter}"),
        "solid.model=\"neo-hookean\"".into(),
        "solid.shear_modulus=1.0".into(),
        format!("solver.options_file=\"configs/{recipe}\""),
        "time.dt=\"auto\"".into(),
        "time.max_time=2.0".into(),
        "time.steady_tol=1e-15".into(),
        "output.vtk=false".into(),
    ];
    let loaded = crate::scene::parse(crate::scene::DEFAULT_SCENE, None, &sets)
        .map_err(|e| Error::Usage(e.to_string()))?;
    // 8 x 9 D at cells_per_diameter cells per D.
    Ok((
        loaded.as_run_toml(),
        72 * cells_per_diameter * cells_per_diameter,
    ))
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct AccuracyRow {
    pub cells_per_diameter: usize,
    pub cells: usize,
    pub recipe: String,
    pub permeability: Option<f64>,
    pub rel_error: Option<f64>,
    pub iterations: Option<usize>,
    pub process_seconds: f64,
    pub peak_memory_mib: Option<f64>,
    pub status: String,
}

/// The hexagonal unit cell: width 1 (the lattice spacing), height sqrt 3, cylinders at a quarter
/// and three quarters of the diagonal; radius from the solid fraction 2 pi r^2 / sqrt 3.
fn hexagonal_cell(solid_fraction: f64, cells_per_diameter: usize, recipe: &str) -> (String, usize) {
    let h = 3f64.sqrt();
    let r = (solid_fraction * h / (2.0 * std::f64::consts::PI)).sqrt();
    let nx = ((cells_per_diameter as f64) / (2.0 * r)).round() as usize;
    let ny = ((nx as f64) * h).round() as usize;
    let text = format!(
        "[domain]\nlength = 1.0\nheight = {h}\ncells_x = {nx}\ncells_y = {ny}\ny_boundary = \"periodic\"\n\n\
         [[cylinders]]\nx = 0.25\ny = {}\nradius = {r}\n\n[[cylinders]]\nx = 0.75\ny = {}\nradius = {r}\n\n\
         [solver]\noptions_file = \"configs/{recipe}\"\n\n[output]\nvtk = false\n",
        0.25 * h,
        0.75 * h
    );
    (text, nx * ny)
}

pub fn accuracy(opts: &AccuracyOptions) -> Result<Vec<AccuracyRow>> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut rows = Vec::new();
    for &cpd in &opts.cells_per_diameter {
        for recipe in &opts.recipes {
            let (scene, cells) = match opts.case {
                AccuracyCase::HexArray => hexagonal_cell(opts.solid_fraction, cpd, recipe),
                AccuracyCase::SoftBed => soft_bed(cpd, recipe)?,
            };
            let file = opts.out.join(format!("hex-{cpd}-{recipe}.toml"));
            io::write_atomic(&file, scene.as_bytes())?;
            let dir = opts.out.join(format!("run-{cpd}-{recipe}"));
            let name = match opts.case {
                AccuracyCase::HexArray => "hexagonal array",
                AccuracyCase::SoftBed => "soft bed",
            };
            eprintln!("{name}, {cpd} cells per D, {recipe} ...");
            let done = Finished::run(&mut softbed_run(None, &file, &[], &dir)?, &dir)?;
            let summary = &done.summary;
            rows.push(AccuracyRow {
                cells_per_diameter: cpd,
                cells,
                recipe: recipe.clone(),
                permeability: summary.as_ref().map(|s| s.permeability),
                rel_error: None,
                iterations: summary.as_ref().map(|s| s.ksp_iterations),
                process_seconds: done.seconds,
                peak_memory_mib: summary.as_ref().map(|s| s.peak_memory_mib),
                status: done.status("converged"),
            });
        }
    }
    let finest = opts.cells_per_diameter.iter().copied().max().unwrap_or(0);
    let reference = rows
        .iter()
        .filter(|r| r.cells_per_diameter == finest && r.permeability.is_some())
        .min_by_key(|r| if r.recipe == "lu.opts" { 0 } else { 1 })
        .and_then(|r| r.permeability);
    if let Some(k_ref) = reference {
        for r in rows.iter_mut() {
            r.rel_error = r.permeability.map(|k| (k - k_ref).abs() / k_ref);
        }
    }
    Ok(rows)
}

/// The accuracy table as Markdown, and the observed order of each recipe between successive
/// resolutions (against the finest-grid reference).
pub fn accuracy_report(rows: &[AccuracyRow], solid_fraction: f64, case: AccuracyCase) -> String {
    let what = match case {
        AccuracyCase::HexArray => format!(
            "Rigid hexagonal array, solid fraction {solid_fraction}, flow along a lattice row"
        ),
        AccuracyCase::SoftBed => "Soft 8 x 9 bed (configs/quick.toml made neo-Hookean, G = 1, Delta P = 5), k from q at t = 2 mu/G; iterations of the last step".to_string(),
    };
    let mut s = format!(
        "{what}; error against the finest grid.\n\n\
         | cells per D | cells | recipe | k | rel. error | iterations | process s | peak MiB | status |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let f = |v: Option<f64>, fmt: fn(f64) -> String| v.map_or(String::new(), fmt);
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.2} | {} | {} |\n",
            r.cells_per_diameter,
            r.cells,
            r.recipe,
            f(r.permeability, |k| format!("{k:.6e}")),
            f(r.rel_error, |e| format!("{e:.2e}")),
            r.iterations.map_or(String::new(), |i| i.to_string()),
            r.process_seconds,
            f(r.peak_memory_mib, |m| format!("{m:.0}")),
            r.status
        ));
    }
    s
}
