//! The `softbed` command line.

use clap::{Parser, Subcommand};
use softbed::petsc::{self, Session};
use softbed::{run, scene, verify};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "softbed", version = softbed_version(), about = "Flow through soft porous media: permeability of deformable beds, PETSc-backed Stokes solves")]
struct Cli {
    /// Check the command's input (scene, overrides, options files, sweep file, case names, bench
    /// arguments, folders) and exit without computing.
    #[arg(long, global = true)]
    check: bool,
    #[command(subcommand)]
    command: Command,
}

fn softbed_version() -> &'static str {
    Box::leak(softbed::version().into_boxed_str())
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (the built-in default scene when none is given) and write its outputs.
    #[command(
        after_help = "PETSc options after `--` override the scene's options file, PETSC_OPTIONS and the scene's solver.options, e.g.\n  softbed run configs/default.toml -- -ksp_monitor -options_file configs/lu.opts"
    )]
    Run {
        /// Scene file (TOML); see configs/ and docs/guide/scenes.md for its keys.
        scene: Option<PathBuf>,
        /// Override a scene key, e.g. --set drive.pressure_drop=5 (repeatable, applied in order).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output folder (default: out, or the --restart folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue a soft run from DIR/checkpoint.json (written periodically, on failure and on
        /// SIGINT/SIGTERM); --set may change keys such as time.max_time.
        #[arg(long, value_name = "DIR", conflicts_with = "scene")]
        restart: Option<PathBuf>,
        /// Start the scene (its file and --set as given) from the state in DIR/checkpoint.json
        /// instead of from rest: at t = 0, with no history, its first step the automatic first
        /// step. The grid and solid.band must be the checkpoint's. For continuation in a drive:
        /// a point started from the steady state of a neighbour.
        #[arg(long, value_name = "DIR", conflicts_with = "restart")]
        start_from: Option<PathBuf>,
        /// Run a scene even when its estimated memory exceeds what this machine has available
        /// (it is refused before any compute otherwise).
        #[arg(long)]
        force: bool,
        /// PETSc options (after `--`).
        #[arg(last = true, value_name = "PETSC_OPTIONS")]
        petsc: Vec<String>,
    },
    /// Run verification cases against exact or published references (all when none is named).
    Verify {
        /// Cases to run: poiseuille, lubrication, rigid-cylinder, rigid-arrays, soft-cylinder,
        /// soft-channel, shear-layer, stability (what each checks: `softbed info`).
        cases: Vec<String>,
        /// Print the results as JSON.
        #[arg(long)]
        json: bool,
        /// The coarse grids that `cargo test` uses, instead of the full resolution.
        #[arg(long)]
        fast: bool,
        /// Also write the checks as Markdown to FILE (docs/validation.md: the build, the machine,
        /// and per case its checks, references and tolerances).
        #[arg(long, value_name = "FILE")]
        report: Option<PathBuf>,
    },
    /// Print the softbed, PETSc, hypre and MPI versions and the available solver recipes.
    Info,
    /// Draw a field of a run folder's last state (its checkpoint.json) as a PNG, the solid outlined.
    Plot {
        /// A folder written by `softbed run`.
        dir: PathBuf,
        /// The field: |u| at cell centres, the pressure, the fluid fraction, or B_xx + B_yy.
        #[arg(long, value_enum, default_value_t = PlotField::Speed)]
        field: PlotField,
        /// The PNG to write (default DIR/FIELD.png).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The paper's theory: Winkler channel f(beta), honeycomb networks, effective medium, harmonic mean.
    Theory {
        /// Print the whole report as JSON.
        #[arg(long)]
        json: bool,
        /// Write the channel table (beta, f, K/K0 closed form, ODE, each-wall variant) as CSV.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Write a PNG of K/K0 = 12 f(beta) against beta (the theory curve of k / K_t).
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
    },
    /// Run a base scene over lists of G, Delta P and seeds; results.csv grows as points finish.
    Sweep {
        /// Sweep file (TOML): scene, shear_modulus, pressure_drop, seeds, set, reuse_similar,
        /// max_beta, continuation.
        sweep: PathBuf,
        /// Output folder: results.csv, sweep.json, points/.
        #[arg(long, default_value = "out/sweep")]
        out: PathBuf,
        /// Points run at once (each a separate process).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Run each point through this launcher (split at spaces), e.g. "mpiexec -n 2" to spread
        /// one large point over MPI ranks.
        #[arg(long)]
        launcher: Option<String>,
    },
    /// Run a scene at several resolutions: how each run ended and when, k and its observed order
    /// in dx, and when the solid's surface first passed the creasing stretch: whether a stop is
    /// the grid's or the physics' (refine.md, refine.csv, refine.json in OUT).
    Refine {
        /// Scene file (TOML) with cylinders or a [lattice].
        scene: PathBuf,
        /// Override a scene key, as `run` takes it (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Resolutions, coarsest first, in cells per diameter of the smallest cylinder: a
        /// lattice's `cells_per_diameter`, or the domain's cells scaled by whole numbers.
        #[arg(long, value_delimiter = ',', default_value = "17,34,68")]
        cells_per_diameter: Vec<usize>,
        /// Output folder: cpdN/ per resolution, refine.md / .csv / .json.
        #[arg(long, default_value = "out/refine")]
        out: PathBuf,
    },
    /// Figure 2 of a sweep folder (figure2.csv, figure2_q.png, figure2_k.png, figure2.json),
    /// figure 3 of a run folder (figure3.csv/.json/.png, porosity_map.png), or several sweep
    /// folders side by side (compare.csv/.md/.json, compare_k.png in --out).
    Analyze {
        /// A folder written by `softbed sweep` or by `softbed run`; or several sweep folders
        /// (beds of other sizes, seeds or anchorings), compared point by point.
        #[arg(required = true, num_args = 1..)]
        dirs: Vec<PathBuf>,
        /// Sub-domain size L in cylinder diameters (figure 3).
        #[arg(long, default_value_t = 8.0)]
        r#box: f64,
        /// Output folder of a comparison of several sweeps.
        #[arg(long, default_value = "out/compare")]
        out: PathBuf,
    },
    /// Benchmarks (release build): `softbed bench stokes`.
    Bench {
        #[command(subcommand)]
        what: BenchKind,
    },
}

#[derive(Subcommand)]
enum BenchKind {
    /// Speed against error: a rigid hexagonal array at several resolutions for each recipe.
    Accuracy {
        /// Resolutions, in cells per cylinder diameter.
        #[arg(long, value_delimiter = ',', default_value = "17,34,68,136")]
        cells_per_diameter: Vec<usize>,
        /// Recipes (shipped options files); all by default.
        #[arg(long, value_delimiter = ',')]
        recipes: Vec<String>,
        /// Solid area fraction of the array.
        #[arg(long, default_value_t = 0.4)]
        solid_fraction: f64,
        /// The scene: the rigid hexagonal array, or one soft-bed point (q at t = 2 mu/G).
        #[arg(long, value_enum, default_value = "hex-array")]
        case: softbed::bench::AccuracyCase,
        /// Folder for the runs and bench_accuracy.md / .json / .png.
        #[arg(long, default_value = "out/bench-accuracy")]
        out: PathBuf,
        /// Also write this bench's section of a Markdown report (docs/benchmarks.md), in place of
        /// the one it wrote there before, with the command, commit and machine.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// One steady solve at N x N cells per recipe, beside PETSc's DMStag ex4 and KSP ex2.
    Stokes {
        /// Grid sizes N (cells per side).
        #[arg(long, value_delimiter = ',', default_value = "128,256,512")]
        sizes: Vec<usize>,
        /// Recipes (shipped options files); all by default.
        #[arg(long, value_delimiter = ',')]
        recipes: Vec<String>,
        /// Cells per D of the rigid 8 x 9 bed (configs/bed_8x9.toml), solved with the bed's recipe
        /// and bed_schur.opts (those among --recipes) beside ex2 on the same cells; 0: no bed rows.
        #[arg(long, value_delimiter = ',', default_value = "17,34,68")]
        beds: Vec<usize>,
        /// Folder for the runs, the reference builds and bench.md / bench.json.
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
        /// Also write this bench's section of a Markdown report (docs/benchmarks.md), in place of
        /// the one it wrote there before, with the command, commit and machine.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Rigid and soft beds on 1, 2, ... MPI ranks side by side: speed-up, memory per rank,
    /// message volume, and an estimate for the 32 x 36 bed at 68 cells per D on 64 ranks.
    Mpi {
        /// Rank counts; the first should be 1 (the reference of the speed-up).
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        ranks: Vec<usize>,
        /// The MPI launcher and its arguments (split at spaces), given `-n P` after them.
        #[arg(long, default_value = "mpiexec")]
        launcher: String,
        /// Time steps of the soft case.
        #[arg(long, default_value_t = 3)]
        steps: usize,
        /// Folder for the runs and bench_mpi.md / bench_mpi.json.
        #[arg(long, default_value = "out/bench-mpi")]
        out: PathBuf,
        /// Also write this bench's section of a Markdown report (docs/benchmarks.md), in place of
        /// the one it wrote there before, with the command, commit and machine.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Soft runs to their end beside a rigid solve of the same scene: the anchored cylinder at 34
    /// and 68 cells per D and the 8 x 9 bed at 34 to steady, one bed point at 68 cells per D
    /// (G t / mu = 40) on each rank count against its goal of two minutes, and the tethered
    /// cylinder at 34 cells per D to steady at beta = 10 and 100 against 30 s and two minutes
    /// (about 10 minutes).
    Soft {
        /// Rank counts for the bed point at 68 cells per D; the other cases run on one.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        ranks: Vec<usize>,
        /// The MPI launcher and its arguments (split at spaces), given `-n P` after them.
        #[arg(long, default_value = "mpiexec")]
        launcher: String,
        /// Small grids and short runs, to check the bench itself (seconds).
        #[arg(long)]
        quick: bool,
        /// Folder for the runs and bench_soft.md / bench_soft.json.
        #[arg(long, default_value = "out/bench-soft")]
        out: PathBuf,
        /// Also write this bench's section of a Markdown report (docs/benchmarks.md), in place of
        /// the one it wrote there before, with the command, commit and machine.
        #[arg(long)]
        report: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = if cli.check {
        cmd_check(&cli.command)
    } else {
        dispatch(cli.command)
    };
    if let Err(e) = &result {
        // An error on one rank alone leaves the others waiting in a collective call: report it,
        // then end every rank (MPI_Abort) rather than hang.
        // An error every rank meets together is reported once, by rank 0.
        match petsc::size() {
            n if n > 1 && !e.same_on_every_rank() => {
                eprintln!("error (rank {} of {n}): {e}", petsc::rank());
                petsc::abort(1);
            }
            _ if petsc::rank() == 0 => eprintln!("error: {e}"),
            _ => {}
        }
        let _ = petsc::finalize();
        return ExitCode::FAILURE;
    }
    match petsc::finalize() {
        Ok(()) => result.unwrap_or(ExitCode::FAILURE),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs the command.
fn dispatch(command: Command) -> softbed::Result<ExitCode> {
    if let Command::Bench { what } = &command {
        check_bench(what)?;
    }
    match command {
        Command::Run {
            scene,
            set,
            out,
            restart,
            start_from,
            force,
            petsc,
        } => cmd_run(
            scene,
            set,
            out,
            Start::of(restart, start_from),
            force,
            petsc,
        ),
        Command::Verify {
            cases,
            json,
            fast,
            report,
        } => cmd_verify(cases, json, fast, report),
        Command::Info => cmd_info(),
        Command::Sweep {
            sweep,
            out,
            jobs,
            launcher,
        } => cmd_sweep(sweep, out, jobs, launcher),
        Command::Analyze { dirs, r#box, out } => match dirs.as_slice() {
            [dir] => match analyzed(dir)? {
                Analyzed::Sweep => cmd_analyze(dir),
                Analyzed::Run => cmd_figure3(dir, r#box),
            },
            _ => {
                sweep_folders(&dirs)?;
                cmd_compare(&dirs, &out)
            }
        },
        Command::Theory { json, csv, png } => cmd_theory(json, csv, png),
        Command::Refine {
            scene,
            set,
            cells_per_diameter,
            out,
        } => cmd_refine(softbed::refine::Study {
            scene,
            set,
            cells_per_diameter,
            out,
        }),
        Command::Plot { dir, field, out } => cmd_plot(&dir, field, out.as_deref()),
        Command::Bench {
            what:
                BenchKind::Accuracy {
                    cells_per_diameter,
                    recipes,
                    solid_fraction,
                    case,
                    out,
                    report,
                },
        } => cmd_bench_accuracy(
            cells_per_diameter,
            recipes,
            solid_fraction,
            case,
            out,
            report,
        ),
        Command::Bench {
            what:
                BenchKind::Stokes {
                    sizes,
                    recipes,
                    beds,
                    out,
                    report,
                },
        } => cmd_bench(sizes, recipes, beds, out, report),
        Command::Bench {
            what:
                BenchKind::Mpi {
                    ranks,
                    launcher,
                    steps,
                    out,
                    report,
                },
        } => cmd_bench_mpi(ranks, launcher, steps, out, report),
        Command::Bench {
            what:
                BenchKind::Soft {
                    ranks,
                    launcher,
                    quick,
                    out,
                    report,
                },
        } => cmd_bench_soft(ranks, launcher, quick, out, report),
    }
}

/// How to continue a run that ended before it was steady: from its checkpoint, with twice the
/// time or steps it ran out of.
fn go_on_hint(
    scene: &softbed::scene::Scene,
    stop: softbed::stepper::Stop,
    out: &std::path::Path,
) -> Option<String> {
    use softbed::scene::MaxTime;
    let more = match stop {
        softbed::stepper::Stop::Steady => return None,
        softbed::stepper::Stop::MaxTime => match scene.time.max_time {
            MaxTime::Absolute(t) => format!("time.max_time={}", 2.0 * t),
            MaxTime::Relaxations(n) => format!("time.max_time=\"{} mu/G\"", 2.0 * n),
        },
        softbed::stepper::Stop::MaxSteps => {
            format!("time.max_steps={}", 2 * scene.time.max_steps)
        }
    };
    (scene.time.checkpoint_every > 0).then(|| {
        format!(
            "to go on from its last state: softbed run --restart {} --set '{more}'",
            out.display()
        )
    })
}

fn cmd_refine(study: softbed::refine::Study) -> softbed::Result<ExitCode> {
    let levels = softbed::refine::run(&study)?;
    print!("{}", softbed::refine::markdown(&study, &levels));
    println!(
        "outputs           {}/refine.md, refine.csv, refine.json",
        study.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn cmd_plot(
    dir: &std::path::Path,
    field: PlotField,
    out: Option<&std::path::Path>,
) -> softbed::Result<ExitCode> {
    let written = run::picture_of_run(dir, field.into(), out)?;
    println!("{}", written.display());
    Ok(ExitCode::SUCCESS)
}

/// A table number: five significant digits, plain from 1e-3 to 1e6, else in e-notation.
fn number(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-3..1e6).contains(&a) {
        let digits = (4 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.4e}")
    }
}

/// The fields `softbed plot` draws.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum PlotField {
    Speed,
    P,
    Phi,
    #[value(name = "b_trace")]
    BTrace,
}

impl From<PlotField> for run::PictureField {
    fn from(f: PlotField) -> Self {
        match f {
            PlotField::Speed => run::PictureField::Speed,
            PlotField::P => run::PictureField::Pressure,
            PlotField::Phi => run::PictureField::Phi,
            PlotField::BTrace => run::PictureField::BTrace,
        }
    }
}

fn cmd_run(
    scene_file: Option<PathBuf>,
    set: Vec<String>,
    out: Option<PathBuf>,
    start: Start,
    force: bool,
    petsc_args: Vec<String>,
) -> softbed::Result<ExitCode> {
    let (loaded, resume) = run_input(scene_file.as_deref(), &set, &start)?;
    if let Some((state, _)) = &resume {
        start.announce(state);
    }
    let out = out
        .or_else(|| start.restarted().cloned())
        .unwrap_or_else(|| PathBuf::from("out"));
    let s = run::run(&loaded, &out, &petsc_args, resume, force)?;
    if petsc::rank() != 0 {
        return Ok(ExitCode::SUCCESS);
    }
    println!("darcy_flux        {:.10e}", s.darcy_flux);
    println!("permeability      {:.10e}", s.permeability);
    println!("porosity          {:.6}", s.porosity);
    println!(
        "ksp               {} / {}: {} in {} iterations",
        s.ksp_type, s.pc_type, s.ksp_reason, s.ksp_iterations
    );
    println!(
        "max_divergence    {:.3e}   flux_spread {:.3e}",
        s.max_divergence, s.flux_spread
    );
    if let Some(soft) = &s.soft {
        if !soft.steady {
            eprintln!("warning: {}", soft.stop_reason);
            if let Some(hint) = go_on_hint(&loaded.scene, soft.stopped_by, &out) {
                eprintln!("{hint}");
            }
        }
        println!("{}", soft.stop_reason);
        println!(
            "soft              G {} beta {:.4} steps {} t {:.4} min eig B {:.4} |det B - 1| {:.2e} merges {} retries {} retaken {}",
            soft.shear_modulus, soft.beta, soft.steps, soft.sim_time, soft.min_eig_b, soft.max_det_b_error, soft.solid_merges, soft.step_retries, soft.steps_retaken
        );
        if let Some(stretch) = soft.min_surface_stretch {
            println!(
                "surface           smallest stretch along itself {stretch:.4} ({} cells below {}, where a neo-Hookean surface creases)",
                soft.surface_cells_past_crease,
                softbed::analysis::surface::CREASE_STRETCH
            );
        }
        if soft.map_folds > 0 {
            println!(
                "map               {} folded material cells and nodes over the steps, given their neighbours' B",
                soft.map_folds
            );
        }
    }
    match &s.soft {
        Some(soft) => {
            let t = &soft.step_timings;
            let restarts = if soft.run_wall_seconds > s.wall_seconds {
                format!("{:.3} over the restarts, ", soft.run_wall_seconds)
            } else {
                String::new()
            };
            println!(
                "wall_seconds      {:.3}   ({restarts}{:.4} per step; summed: assembly {:.3}, setup {:.3}, solve {:.3}, transport {:.3}, output {:.3})",
                s.wall_seconds, soft.seconds_per_step, t.assembly, t.setup, t.solve, t.transport, t.output
            );
            println!(
                "ksp_iterations    {} in {} steps, {} preconditioner set-ups, {} transport sub-steps",
                soft.total_ksp_iterations, soft.steps, soft.preconditioner_setups, soft.transport_substeps
            );
        }
        None => println!(
            "wall_seconds      {:.3}   (assembly {:.3}, setup {:.3}, solve {:.3})",
            s.wall_seconds, s.timings.assembly, s.timings.setup, s.timings.solve
        ),
    }
    let written = run::written_outputs(&loaded, s.soft.is_some());
    println!("outputs           {}/{}", out.display(), written.join(", "));
    let stale = run::stale_outputs(&out, &written);
    if !stale.is_empty() {
        eprintln!(
            "warning: {} also holds files this run did not write (an earlier run's?): {}",
            out.display(),
            stale.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_verify(
    cases: Vec<String>,
    json: bool,
    fast: bool,
    report: Option<PathBuf>,
) -> softbed::Result<ExitCode> {
    let session = Session::get()?;
    let level = if fast {
        verify::Level::Fast
    } else {
        verify::Level::Full
    };
    let checks = verify::run(&session, &cases, level)?;
    if let Some(path) = &report {
        let mut command = vec!["softbed verify".to_string()];
        command.extend(cases.iter().cloned());
        if fast {
            command.push("--fast".into());
        }
        command.push(format!("--report {}", path.display()));
        let text = verify::report(&checks, level, &command.join(" "));
        softbed::io::write_atomic(path, text.as_bytes())?;
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&checks).unwrap_or_default()
        );
    } else {
        for c in &checks {
            let verdict = match (c.comparison, c.pass) {
                ("report", _) => "INFO",
                (_, true) => "PASS",
                (_, false) => "FAIL",
            };
            if c.comparison == "report" {
                println!(
                    "{verdict} {:<15} {:<46} value {:<13.6e} model {:<13.6e}  [{}; {:.2} s]",
                    c.case, c.quantity, c.value, c.reference, c.cells, c.wall_seconds
                );
            } else if c.comparison == "at least" {
                println!(
                    "{verdict} {:<15} {:<46} value {:<13.6e} >= bound {:<13.6e}  [{}; {:.2} s]",
                    c.case, c.quantity, c.value, c.reference, c.cells, c.wall_seconds
                );
            } else {
                println!(
                    "{verdict} {:<15} {:<46} value {:<13.6e} ref {:<13.6e} rel.err {:.2e} <= tol {:.2e}  [{}; {:.2} s]",
                    c.case, c.quantity, c.value, c.reference, c.rel_error, c.tolerance, c.cells, c.wall_seconds
                );
            }
            println!(
                "     reference: {}; tolerance: {}",
                c.reference_source, c.tolerance_reason
            );
        }
        let failed = checks.iter().filter(|c| !c.pass).count();
        let reported = checks.iter().filter(|c| c.comparison == "report").count();
        println!(
            "{} passed, {} failed, {} reported",
            checks.len() - failed - reported,
            failed,
            reported
        );
    }
    Ok(if checks.iter().all(|c| c.pass) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// What `softbed analyze DIR` draws: figure 2 of a sweep folder, or figure 3 of a run folder.
enum Analyzed {
    Sweep,
    Run,
}

/// Which folder `dir` is, by its files; refused if neither.
fn analyzed(dir: &Path) -> softbed::Result<Analyzed> {
    if dir.join("results.csv").is_file() {
        Ok(Analyzed::Sweep)
    } else if dir.join("checkpoint.json").is_file() {
        Ok(Analyzed::Run)
    } else {
        Err(softbed::Error::Usage(format!(
            "{}: neither a sweep folder (results.csv, for figure 2) nor a run folder \
             (checkpoint.json, for figure 3)",
            dir.display()
        )))
    }
}

/// Several folders to compare: each must be a sweep folder.
fn sweep_folders(dirs: &[PathBuf]) -> softbed::Result<()> {
    match dirs.iter().find(|d| !d.join("results.csv").is_file()) {
        Some(d) => Err(softbed::Error::Usage(format!(
            "{}: not a sweep folder (no results.csv): several folders given to analyze are \
             compared as sweeps",
            d.display()
        ))),
        None => Ok(()),
    }
}

/// A restarted run's state and history, from its checkpoint.
type Resume = (softbed::stepper::State, Vec<softbed::stepper::HistoryRow>);

/// Where `softbed run` starts.
enum Start {
    /// From rest.
    Rest,
    /// `--restart DIR`: DIR's checkpoint, scene, state and history, continued.
    Restart(PathBuf),
    /// `--start-from DIR`: the scene given, from DIR's checkpointed state at t = 0.
    From(PathBuf),
}

impl Start {
    /// The folder a restart continues (and writes into unless --out says otherwise).
    fn restarted(&self) -> Option<&PathBuf> {
        match self {
            Start::Restart(dir) => Some(dir),
            _ => None,
        }
    }

    /// Says on stderr where a run that does not start from rest starts.
    fn announce(&self, state: &softbed::stepper::State) {
        match self {
            Start::Restart(dir) => eprintln!(
                "restarting from {} at step {} (t = {:.4e})",
                dir.join("checkpoint.json").display(),
                state.step,
                state.t
            ),
            Start::From(dir) => eprintln!(
                "starting from the state in {}, at t = 0 and without its history",
                dir.join("checkpoint.json").display(),
            ),
            Start::Rest => {}
        }
    }

    fn of(restart: Option<PathBuf>, start_from: Option<PathBuf>) -> Self {
        match (restart, start_from) {
            (Some(dir), _) => Start::Restart(dir),
            (None, Some(dir)) => Start::From(dir),
            (None, None) => Start::Rest,
        }
    }
}

/// The scene `softbed run` runs with its overrides `set`: the scene file (the built-in default
/// without one), or with `--restart DIR` the scene of DIR's checkpoint; with the state and
/// history to go on from (`--start-from DIR`: DIR's state at t = 0, no history).
fn run_input(
    scene_file: Option<&Path>,
    set: &[String],
    start: &Start,
) -> softbed::Result<(scene::LoadedScene, Option<Resume>)> {
    let (dir, flag) = match start {
        Start::Rest => return Ok((scene::load(scene_file, set)?, None)),
        Start::Restart(dir) => (dir, "--restart"),
        Start::From(dir) => (dir, "--start-from"),
    };
    let path = dir.join("checkpoint.json");
    if !path.is_file() {
        return Err(softbed::Error::Usage(format!(
            "{flag} {}: no checkpoint.json there (a soft run writes it every \
             time.checkpoint_every steps, at its end and when stopped)",
            dir.display()
        )));
    }
    let (text, mut state, history) = softbed::outputs::read_checkpoint(&path)?;
    if let Start::From(_) = start {
        let loaded = scene::load(scene_file, set)?;
        state.t = 0.0;
        state.step = 0;
        return Ok((loaded, Some((state, Vec::new()))));
    }
    Ok((
        scene::parse(&text, Some(&path), set)?,
        Some((state, history)),
    ))
}

/// `softbed --check COMMAND`: the command's input checked as the command itself checks it before
/// computing; nothing is computed or written.
fn cmd_check(command: &Command) -> softbed::Result<ExitCode> {
    let checked = match command {
        Command::Run {
            scene,
            set,
            restart,
            start_from,
            force,
            petsc,
            ..
        } => {
            let start = Start::of(restart.clone(), start_from.clone());
            let (loaded, _) = run_input(scene.as_deref(), set, &start)?;
            let options = run::OptionsFile::of(&loaded)?;
            petsc::check_options_files(petsc)?;
            for w in loaded.warnings() {
                eprintln!("warning: {w}");
            }
            // As one process: an MPI launch shares the unknowns out.
            let estimate = run::memory::Estimate::of(&loaded.scene, 1, 1);
            let available = run::memory::available_bytes();
            if let Some(why) = available.and_then(|a| estimate.refusal(a)) {
                if !force {
                    return Err(softbed::Error::Usage(why));
                }
            }
            let d = &loaded.scene.domain;
            format!(
                "scene {}: {} x {} cells, solver {}, about {:.2} GiB on one process{}",
                loaded
                    .source
                    .as_ref()
                    .map_or("(built-in default)".into(), |p| p.display().to_string()),
                d.cells_x,
                d.cells_y,
                options.shown,
                estimate.bytes / (1u64 << 30) as f64,
                available.map_or(String::new(), |a| format!(
                    " of {:.1} GiB available",
                    a as f64 / (1u64 << 30) as f64
                ))
            )
        }
        Command::Sweep { sweep, jobs, .. } => {
            check_jobs(*jobs)?;
            let s = softbed::sweep::load(sweep)?;
            let n = softbed::sweep::points(&s.spec).len();
            format!(
                "sweep {}: {n} points of {}",
                sweep.display(),
                s.scene.display()
            )
        }
        Command::Verify { cases, .. } => {
            verify::check_names(cases)?;
            format!(
                "verification cases: {}",
                if cases.is_empty() {
                    "all".into()
                } else {
                    cases.join(", ")
                }
            )
        }
        Command::Bench { what } => {
            check_bench(what)?;
            "bench arguments".into()
        }
        Command::Analyze { dirs, .. } => {
            if let [dir] = dirs.as_slice() {
                analyzed(dir)?;
            } else {
                sweep_folders(dirs)?;
            }
            format!(
                "folder{} {}",
                if dirs.len() > 1 { "s" } else { "" },
                dirs.iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
        Command::Refine {
            scene,
            set,
            cells_per_diameter,
            out,
        } => {
            let study = softbed::refine::Study {
                scene: scene.clone(),
                set: set.clone(),
                cells_per_diameter: cells_per_diameter.clone(),
                out: out.clone(),
            };
            softbed::refine::check(&study)?;
            format!(
                "grid study of {} at {:?} cells per D",
                scene.display(),
                cells_per_diameter
            )
        }
        Command::Plot { dir, .. } => {
            softbed::outputs::read_checkpoint(&dir.join("checkpoint.json"))?;
            format!("run folder {}", dir.display())
        }
        Command::Theory { .. } | Command::Info => "nothing to check".into(),
    };
    println!("checked: {checked}");
    Ok(ExitCode::SUCCESS)
}

fn check_jobs(jobs: usize) -> softbed::Result<()> {
    if !(1..=256).contains(&jobs) {
        return Err(softbed::Error::Usage(format!(
            "--jobs {jobs}: must be from 1 to 256"
        )));
    }
    Ok(())
}

/// A bench's arguments, refused before any run.
fn check_bench(what: &BenchKind) -> softbed::Result<()> {
    let usage = |m: String| Err(softbed::Error::Usage(m));
    match what {
        BenchKind::Stokes {
            sizes,
            recipes,
            beds,
            ..
        } => {
            if sizes.iter().any(|&n| !(8..=4096).contains(&n)) {
                return usage(format!("--sizes {sizes:?}: each N must be from 8 to 4096"));
            }
            if beds.iter().any(|&n| n != 0 && !(4..=272).contains(&n)) {
                return usage(format!(
                    "--beds {beds:?}: each cells per D must be from 4 to 272, or 0 for none"
                ));
            }
            softbed::bench::recipes(recipes.clone())?;
        }
        BenchKind::Accuracy {
            cells_per_diameter: cpd,
            recipes,
            solid_fraction,
            ..
        } => {
            if cpd.is_empty() || cpd.iter().any(|&n| !(4..=1024).contains(&n)) {
                return usage(format!("--cells-per-diameter {cpd:?}: each from 4 to 1024"));
            }
            if !(*solid_fraction > 0.0 && *solid_fraction < 0.9) {
                return usage(format!(
                    "--solid-fraction {solid_fraction}: must be in (0, 0.9); touching at 0.907"
                ));
            }
            softbed::bench::recipes(recipes.clone())?;
        }
        BenchKind::Mpi { ranks, steps, .. } => {
            check_ranks(ranks)?;
            if !(1..=1000).contains(steps) {
                return usage(format!("--steps {steps}: must be from 1 to 1000"));
            }
        }
        BenchKind::Soft { ranks, .. } => check_ranks(ranks)?,
    }
    Ok(())
}

fn check_ranks(ranks: &[usize]) -> softbed::Result<()> {
    if ranks.is_empty() || ranks.iter().any(|&n| !(1..=4096).contains(&n)) {
        return Err(softbed::Error::Usage(format!(
            "--ranks {ranks:?}: each from 1 to 4096"
        )));
    }
    Ok(())
}

/// Benchmarks time a release build; a debug one is said to be so.
fn warn_if_debug_build(bench: &str) {
    if cfg!(debug_assertions) {
        eprintln!(
            "warning: this is a debug build; benchmark with `cargo run --release -- bench {bench}`"
        );
    }
}

/// A benchmark's report: printed, and written as `OUT/STEM.md` with its rows as `OUT/STEM.json`;
/// with `--report FILE`, also as the section `key` of FILE (src/bench/report.rs).
struct Published<'a> {
    stem: &'a str,
    key: &'a str,
    title: &'a str,
    body: String,
}

fn publish(
    out: &std::path::Path,
    p: &Published,
    rows: &impl serde::Serialize,
    report: Option<&std::path::Path>,
) -> softbed::Result<()> {
    use softbed::bench::{self, report as section};
    let softbed = softbed::version();
    let machine = bench::machine();
    let text = format!(
        "# {}\n\nsoftbed {softbed}; {machine}.\n\n{}",
        p.title, p.body
    );
    println!("{text}");
    softbed::io::write_atomic(&out.join(format!("{}.md", p.stem)), text.as_bytes())?;
    softbed::io::write_json(&out.join(format!("{}.json", p.stem)), rows)?;
    if let Some(path) = report {
        section::update(
            path,
            &section::Section {
                key: p.key,
                title: p.title,
                command: &section::command_line(),
                softbed: &softbed,
                machine: &machine,
                date: &section::today(),
                body: &p.body,
            },
        )?;
        println!("section `{}` of {} written", p.key, path.display());
    }
    Ok(())
}

fn cmd_bench(
    sizes: Vec<usize>,
    recipes: Vec<String>,
    beds: Vec<usize>,
    out: PathBuf,
    report: Option<PathBuf>,
) -> softbed::Result<ExitCode> {
    use softbed::bench;
    let recipes = bench::recipes(recipes)?;
    warn_if_debug_build("stokes");
    let rows = bench::stokes(&bench::BenchOptions {
        sizes,
        recipes,
        beds: beds.into_iter().filter(|&n| n > 0).collect(),
        out: out.clone(),
    })?;
    let v = petsc::versions();
    let body = format!(
        "{}, hypre {}. Scenes: configs/bench.toml at N x N cells; the rigid 8 x 9 bed \
         (configs/bed_8x9.toml, `solid.model = \"rigid\"`) at the cells per D of `--beds`, each \
         recipe at its own tolerance (the bed config's `-ksp_rtol 1e-6` dropped). Peak memory is \
         the whole process's, per million unknowns.\n\n{}",
        v.petsc.trim(),
        v.hypre,
        bench::report(&rows)
    );
    let published = Published {
        stem: "bench",
        key: "stokes",
        title: "Stokes solve against PETSc's examples",
        body,
    };
    publish(&out, &published, &rows, report.as_deref())?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_bench_mpi(
    ranks: Vec<usize>,
    launcher: String,
    steps: usize,
    out: PathBuf,
    report: Option<PathBuf>,
) -> softbed::Result<ExitCode> {
    use softbed::bench::mpi;
    let opts = mpi::MpiOptions {
        ranks,
        launcher: launcher.split_whitespace().map(String::from).collect(),
        steps,
        out: out.clone(),
    };
    let rows = mpi::mpi(&opts)?;
    let published = Published {
        stem: "bench_mpi",
        key: "mpi",
        title: "The same runs on 1 and more MPI ranks",
        body: mpi::report(&rows, &opts),
    };
    publish(&out, &published, &rows, report.as_deref())?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_bench_soft(
    ranks: Vec<usize>,
    launcher: String,
    quick: bool,
    out: PathBuf,
    report: Option<PathBuf>,
) -> softbed::Result<ExitCode> {
    use softbed::bench::soft;
    warn_if_debug_build("soft");
    let opts = soft::SoftOptions {
        ranks,
        launcher: launcher.split_whitespace().map(String::from).collect(),
        quick,
        out: out.clone(),
    };
    let rows = soft::soft(&opts)?;
    let published = Published {
        stem: "bench_soft",
        key: if quick { "soft --quick" } else { "soft" },
        title: "Soft runs to their end",
        body: soft::report(&rows, &opts),
    };
    publish(&out, &published, &rows, report.as_deref())?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_bench_accuracy(
    cpd: Vec<usize>,
    recipes: Vec<String>,
    solid_fraction: f64,
    case: softbed::bench::AccuracyCase,
    out: PathBuf,
    report: Option<PathBuf>,
) -> softbed::Result<ExitCode> {
    use softbed::bench;
    let recipes = bench::recipes(recipes)?;
    let rows = bench::accuracy(&bench::AccuracyOptions {
        cells_per_diameter: cpd,
        recipes: recipes.clone(),
        solid_fraction,
        case,
        out: out.clone(),
    })?;
    use softbed::io::plot::{png, Figure, Series, Style};
    // The finest grid is the reference: its "error" is only the solvers' residual, not plotted.
    let finest = rows.iter().map(|x| x.cells_per_diameter).max().unwrap_or(0);
    let series: Vec<Series> = recipes
        .iter()
        .map(|r| Series {
            name: r,
            points: rows
                .iter()
                .filter(|x| &x.recipe == r && x.cells_per_diameter < finest)
                .filter_map(|x| {
                    x.rel_error
                        .filter(|e| *e > 0.0)
                        .map(|e| (x.process_seconds, e))
                })
                .collect(),
            style: Style::Line,
        })
        .filter(|s| !s.points.is_empty())
        .collect();
    let picture = out.join("bench_accuracy.png");
    if !series.is_empty() {
        png(
            &picture,
            &Figure {
                title: match case {
                    bench::AccuracyCase::HexArray => "Speed against error (rigid hexagonal array, error against the finest grid)",
                    bench::AccuracyCase::SoftBed => "Speed against error (soft 8 x 9 bed at t = 2, error against the finest grid)",
                },
                x_label: "process seconds",
                y_label: "relative error of k",
                log_x: true,
                log_y: true,
            },
            &series,
        )?;
    }
    let (key, title, picture_name) = match case {
        bench::AccuracyCase::HexArray => (
            "accuracy hex-array",
            "Speed against error: a rigid hexagonal array",
            "bench_accuracy.png",
        ),
        bench::AccuracyCase::SoftBed => (
            "accuracy soft-bed",
            "Speed against error: one soft-bed point",
            "bench_accuracy_soft_bed.png",
        ),
    };
    let mut body = bench::accuracy_report(&rows, solid_fraction, case);
    // Beside the report, the picture under a name of its own for each case.
    if let Some(dir) = report.as_deref().and_then(|r| r.parent()) {
        if picture.is_file() {
            let to = dir.join(picture_name);
            std::fs::copy(&picture, &to).map_err(|e| softbed::Error::io(&to, e))?;
            body += &format!("\nError against time: `{}`.\n", to.display());
        }
    }
    let published = Published {
        stem: "bench_accuracy",
        key,
        title,
        body,
    };
    publish(&out, &published, &rows, report.as_deref())?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_theory(json: bool, csv: Option<PathBuf>, png: Option<PathBuf>) -> softbed::Result<ExitCode> {
    use softbed::theory;
    let session = Session::get()?;
    let r = theory::report(&session)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
    } else {
        println!("Deformable channel, Winkler walls: K = h0^3 f(beta), f = (1 + 3/2 b + b^2 + b^3/4) / 12");
        println!("  beta = Delta p / (kappa h0), the total gap change at the inlet; K0 = h0^3 / 12, the rigid");
        println!("  channel's; K/K0 = 12 f(beta) in closed form, by shooting on the lubrication ODE, and when");
        println!("  each wall moves by p / kappa (12 f(2 beta))");
        println!(
            "{:>10} {:>12} {:>12} {:>12} {:>16}",
            "beta", "f(beta)", "K/K0", "K/K0 (ODE)", "K/K0 each wall"
        );
        for c in r.channel.iter().step_by(5) {
            println!(
                "{:>10} {:>12} {:>12} {:>12} {:>16}",
                number(c.beta),
                number(c.f),
                number(c.k_over_rigid),
                number(c.k_over_rigid_ode),
                number(c.k_over_rigid_each_wall)
            );
        }
        println!("\nHoneycomb resistor network, 8 x 9 hexagons, bus bars, unit bonds (gamma = G_eff / g):");
        for n in &r.networks {
            println!(
                "  {:<9} sides {:<9} gamma = {:.4}   C = gamma (3/8)^3 (L/W) = {:.4}",
                format!("{:?}", n.network.orientation).to_lowercase(),
                format!("{:?}", n.network.sides).to_lowercase(),
                n.gamma,
                n.c
            );
        }
        println!(
            "  as published: gamma = {}, C = {}",
            r.gamma_as_published, r.c_as_published
        );
        println!("\nRandom networks (8 x 9, zigzag, free; bonds kept with probability P, else shorted; 200 realisations):");
        println!(
            "{:>6} {:>22} {:>18}",
            "P", "direct G/G_uniform", "effective medium"
        );
        for x in &r.random {
            println!(
                "{:>6.2} {:>14.4} +- {:<6.4} {:>16.4}",
                x.p, x.direct, x.direct_stderr, x.effective_medium
            );
        }
        println!("\nHarmonic-mean homogenisation (C as published, D = 0.22):");
        for h in &r.homogenisation {
            println!(
                "  <Phi_L> = {:.2}, sd = {:.2}, beta = {:>4}: k = {:.6e}, leading order K_L(<Phi_L>) = {:.6e} (ratio {:.4})",
                h.mean_porosity, h.sd_porosity, h.beta, h.k_harmonic, h.k_leading, h.k_harmonic / h.k_leading
            );
        }
    }
    if let Some(path) = csv {
        let mut text =
            String::from("beta,f,k_over_rigid,k_over_rigid_ode,k_over_rigid_each_wall\n");
        for c in &r.channel {
            text.push_str(&format!(
                "{},{},{},{},{}\n",
                c.beta, c.f, c.k_over_rigid, c.k_over_rigid_ode, c.k_over_rigid_each_wall
            ));
        }
        softbed::io::write_atomic(&path, text.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = png {
        use softbed::io::plot::{png as draw, Figure, Series, Style};
        let pts = |f: fn(&theory::ChannelRow) -> f64| {
            r.channel
                .iter()
                .filter(|c| c.beta > 0.0)
                .map(|c| (c.beta, f(c)))
                .collect::<Vec<_>>()
        };
        draw(
            &path,
            &Figure {
                title: "Winkler channel: K / K(0) = 12 f(beta)",
                x_label: "beta = Delta P / G",
                y_label: "K / K(0)  (theory of k / K_t)",
                log_x: true,
                log_y: true,
            },
            &[
                Series {
                    name: "12 f(beta), gap change p/kappa (paper)",
                    points: pts(|c| c.k_over_rigid),
                    style: Style::Line,
                },
                Series {
                    name: "lubrication ODE (shooting)",
                    points: pts(|c| c.k_over_rigid_ode),
                    style: Style::Points,
                },
                Series {
                    name: "each wall moves p/kappa: 12 f(2 beta)",
                    points: pts(|c| c.k_over_rigid_each_wall),
                    style: Style::Line,
                },
            ],
        )?;
        eprintln!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_sweep(
    file: PathBuf,
    out: PathBuf,
    jobs: usize,
    launcher: Option<String>,
) -> softbed::Result<ExitCode> {
    check_jobs(jobs)?;
    let sweep = softbed::sweep::load(&file)?;
    let n = softbed::sweep::points(&sweep.spec).len();
    eprintln!(
        "sweep {}: {n} points of {}, {jobs} at a time, into {}",
        file.display(),
        sweep.scene.display(),
        out.display()
    );
    if !sweep.twins.is_empty() {
        eprintln!(
            "{} of them pose the same problem as another at equal beta (no inertia, times in \
             mu/G) and are taken from it (reuse_similar = false runs them)",
            sweep.twins.len()
        );
    }
    if sweep.spec.continuation {
        eprintln!(
            "continuation: each point starts from the steady state of the one before it at its \
             G and seed (the next smaller Delta P), from rest when that did not end steady; \
             every point is run"
        );
    }
    let launcher: Vec<String> = launcher
        .iter()
        .flat_map(|l| l.split_whitespace().map(String::from))
        .collect();
    let done = softbed::sweep::run(&sweep, &out, jobs, &launcher)?;
    let failed = done.failed;
    if done.interrupted + done.not_started > 0 {
        eprintln!(
            "stopped by a signal after {} points: {} stopped in their runs, {} not started; \
             results in {}. The same command continues the sweep",
            done.run,
            done.interrupted,
            done.not_started,
            out.join("results.csv").display()
        );
        return Ok(ExitCode::from(130));
    }
    println!(
        "{} points run, {} already done, {failed} failed, {} taken from their twins; results in {}",
        done.run,
        done.skipped,
        done.taken,
        out.join("results.csv").display()
    );
    cmd_analyze(&out)?;
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn cmd_analyze(dir: &std::path::Path) -> softbed::Result<ExitCode> {
    let f = softbed::figures::figure2::analyze(dir)?;
    println!(
        "figure 2: {}/figure2.csv, figure2_q.png, figure2_k.png, figure2.json",
        dir.display()
    );
    let fit_line = |d: &softbed::figures::figure2::DarcyFit, what: &str| {
        println!(
            "Darcy fit at G = {}{what}: q ~ Delta P^{:.4} over {} points, k(largest Delta P) / k(smallest) = {:.4}",
            d.shear_modulus, d.exponent, d.points, d.k_ratio
        )
    };
    f.darcy.iter().for_each(|d| fit_line(d, ""));
    print_left_out(&f);
    f.darcy_at_max_time
        .iter()
        .for_each(|d| fit_line(d, " (not steady, at time.max_time)"));
    let c = &f.collapse;
    if !c.groups.is_empty() {
        println!("collapse: spread of k/K_t across G at equal beta: mean {:.2e}, max {:.2e} over {} values of beta", c.mean_spread, c.max_spread, c.groups.len());
    } else if c.taken > 0 {
        println!("collapse: exact without inertia: the {} points at a beta another G reaches were taken from that point's run (reuse_similar = false runs them)", c.taken);
    } else {
        println!("collapse: no beta is reached by two values of G");
    }
    print_channel(f.channel.as_ref());
    let t = &f.transients;
    if t.points > 0 {
        println!(
            "figure 2 at G t / mu = 1, 10, 40 and at the end: {}/figure2_times.csv, figure2_times.png ({} points' histories)",
            dir.display(),
            t.points
        );
    }
    if let Some(m) = &f.most_deformed {
        println!(
            "most deformed point: G {} Delta P {} (beta {:.4}, {}, surface stretch {:.3}): {}/{}",
            m.shear_modulus,
            m.pressure_drop,
            m.beta,
            m.status,
            m.min_surface_stretch,
            dir.display(),
            m.picture
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `softbed analyze DIR DIR ...`: the sweeps side by side.
fn cmd_compare(dirs: &[PathBuf], out: &Path) -> softbed::Result<ExitCode> {
    let c = softbed::figures::compare::compare(dirs, out)?;
    println!(
        "compared {}: {}/compare.csv, compare.md, compare.json, compare_k.png",
        c.sweeps.join(", "),
        out.display()
    );
    for p in &c.shared {
        let ks = p.cells();
        println!(
            "beta {:.4} (G {} Delta P {}): k/K_t {}; largest difference from {} {:.2}%",
            p.beta,
            p.shear_modulus,
            p.pressure_drop,
            ks.join(", "),
            c.sweeps[0],
            100.0 * p.largest_difference
        );
    }
    for (g, dp, lacking) in &c.unmatched {
        println!("G {g} Delta P {dp}: not finished in {}", lacking.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

/// "1 point", "2 points".
fn points(n: usize) -> String {
    format!("{n} point{}", if n == 1 { "" } else { "s" })
}

/// The points `analyze` kept out of the Darcy fits, and why.
fn print_left_out(f: &softbed::figures::figure2::Figure2) {
    if !f.not_steady.is_empty() {
        let worst = f.not_steady.iter().map(|p| p.2).fold(f64::NAN, f64::max);
        println!(
            "left out of the fits: {} not steady at time.max_time (q still changing by up to {worst:.2e} per 2 mu/G): {}",
            points(f.not_steady.len()),
            f.not_steady
                .iter()
                .map(|(g, dp, _)| format!("G {g} Delta P {dp}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if !f.cut.is_empty() {
        let list: Vec<String> = f
            .cut
            .iter()
            .map(|(g, dp)| format!("G {g} Delta P {dp}"))
            .collect();
        println!(
            "left out of the fits: {} stopped at time.max_steps before time.max_time (transients): {}",
            points(f.cut.len()),
            list.join(", ")
        );
    }
}

/// The channel theory's readings against the steady points.
fn print_channel(fit: Option<&softbed::figures::channel_fit::ChannelFit>) {
    let Some(c) = fit else {
        println!("channel theory: fewer than two steady points to compare with");
        return;
    };
    println!(
        "channel theory, kappa h0 = G, k/K_t = A f(beta / s) over {} steady points: Delta P of the bed (s = 1): A {:.4}, rms ln error {:.3e}; Delta P across one of the {:.0} lattice cells (s = {:.4}): A {:.4}, rms ln error {:.3e}; the data follow the {} reading",
        c.points,
        c.bed.amplitude,
        c.bed.rms_log_error,
        c.cells,
        c.cell.stiffness,
        c.cell.amplitude,
        c.cell.rms_log_error,
        if c.follows == "bed" { "bed's" } else { "lattice cell's" }
    );
    println!(
        "channel theory, best fit: kappa h0 / G = {:.4e} with the bed's Delta P ({:.4e} with one cell's), A {:.4}, rms ln error {:.3e}{}",
        c.best.stiffness,
        c.best.stiffness / c.cells,
        c.best.amplitude,
        c.best.rms_log_error,
        if c.at_range_end {
            " (at the end of the range searched: the data do not bend as f does)"
        } else {
            ""
        }
    );
}

fn cmd_figure3(dir: &std::path::Path, box_d: f64) -> softbed::Result<ExitCode> {
    if !(box_d.is_finite() && box_d > 0.0) {
        return Err(softbed::Error::Usage(format!(
            "--box {box_d}: must be a number of diameters > 0"
        )));
    }
    let f = softbed::figures::figure3::analyze(dir, box_d)?;
    println!(
        "figure 3: {} boxes of {} D: {}/figure3.csv, figure3.png, porosity_map.png",
        f.boxes.len(),
        f.box_diameters,
        dir.display()
    );
    println!(
        "Phi_L: mean {:.4}, sd {:.4} (Gaussian fit)",
        f.mean_porosity, f.sd_porosity
    );
    println!(
        "k: measured {:.6e}, harmonic mean of the boxes {:.6e}, theory (harmonic mean of C D^2 Phi^3 f(beta) over the fit) {:.6e}",
        f.k_measured, f.k_harmonic_of_boxes, f.k_theory_harmonic
    );
    Ok(ExitCode::SUCCESS)
}

fn cmd_info() -> softbed::Result<ExitCode> {
    // Starts PETSc and MPI, so that the versions and the rank count are known.
    let _session = Session::get()?;
    let v = petsc::versions();
    println!("softbed   {}", softbed::version());
    println!("PETSc     {}", v.petsc);
    println!("hypre     {}", v.hypre);
    println!(
        "MPI       {} ({} rank{})",
        v.mpi,
        petsc::size(),
        if petsc::size() == 1 { "" } else { "s" }
    );
    println!("packages  {}", petsc::external_packages());
    println!("solver recipes (configs/, also built in):");
    for (name, text) in scene::SHIPPED_OPTIONS {
        // The first sentence of the file's leading comment, whole.
        let comment: Vec<&str> = text
            .lines()
            .take_while(|l| l.starts_with('#'))
            .map(|l| l.trim_start_matches('#').trim())
            .collect();
        let comment = comment.join(" ");
        let first = comment
            .find(". ")
            .map_or(comment.as_str(), |end| &comment[..=end]);
        println!("  {name:<24} {first}");
    }
    println!("verification cases:");
    for c in verify::CASES {
        println!("  {:<24} {}", c.name, c.about);
    }
    Ok(ExitCode::SUCCESS)
}
