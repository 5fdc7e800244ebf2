//! The `softbed` command line.

use clap::{Parser, Subcommand};
use softbed::petsc::{self, Session};
use softbed::{run, scene, verify};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "softbed", version = softbed_version(), about = "Flow through soft porous media: permeability of deformable beds, PETSc-backed Stokes solves")]
struct Cli {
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
        after_help = "PETSc options after `--` override the scene's options file and PETSC_OPTIONS, e.g.\n  softbed run configs/default.toml -- -ksp_monitor -options_file configs/lu.opts"
    )]
    Run {
        /// Scene file (TOML); see configs/ and the README for its keys.
        scene: Option<PathBuf>,
        /// Override a scene key, e.g. --set drive.pressure_drop=5 (repeatable, applied in order).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// PETSc options (after `--`).
        #[arg(last = true, value_name = "PETSC_OPTIONS")]
        petsc: Vec<String>,
    },
    /// Run verification cases against exact or published references (all when none is named).
    Verify {
        /// Cases to run: poiseuille, rigid-cylinder.
        cases: Vec<String>,
        /// Print the results as JSON.
        #[arg(long)]
        json: bool,
        /// The coarse grids that `cargo test` uses, instead of the full resolution.
        #[arg(long)]
        fast: bool,
    },
    /// Print the softbed, PETSc, hypre and MPI versions and the available solver recipes.
    Info,
    /// Benchmarks (release build): `softbed bench stokes`.
    Bench {
        #[command(subcommand)]
        what: BenchKind,
    },
}

#[derive(Subcommand)]
enum BenchKind {
    /// One steady solve at N x N cells per recipe, beside PETSc's DMStag ex4 and KSP ex2.
    Stokes {
        /// Grid sizes N (cells per side).
        #[arg(long, value_delimiter = ',', default_value = "128,256,512")]
        sizes: Vec<usize>,
        /// Recipes (shipped options files); all by default.
        #[arg(long, value_delimiter = ',')]
        recipes: Vec<String>,
        /// Folder for the runs, the reference builds and bench.md / bench.json.
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scene,
            set,
            out,
            petsc,
        } => cmd_run(scene, set, out, petsc),
        Command::Verify { cases, json, fast } => cmd_verify(cases, json, fast),
        Command::Info => cmd_info(),
        Command::Bench {
            what:
                BenchKind::Stokes {
                    sizes,
                    recipes,
                    out,
                },
        } => cmd_bench(sizes, recipes, out),
    };
    let finalized = petsc::finalize();
    match (result, finalized) {
        (Ok(code), Ok(())) => code,
        (Err(e), _) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
        (Ok(_), Err(e)) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn cmd_run(
    scene_file: Option<PathBuf>,
    set: Vec<String>,
    out: PathBuf,
    petsc_args: Vec<String>,
) -> softbed::Result<ExitCode> {
    let loaded = scene::load(scene_file.as_deref(), &set)?;
    let s = run::run(&loaded, &out, &petsc_args)?;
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
    println!(
        "wall_seconds      {:.3}   (assembly {:.3}, setup {:.3}, solve {:.3})",
        s.wall_seconds, s.timings.assembly, s.timings.setup, s.timings.solve
    );
    println!(
        "outputs           {}/summary.json, fields.vtr, petsc_options.txt, scene.toml",
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn cmd_verify(cases: Vec<String>, json: bool, fast: bool) -> softbed::Result<ExitCode> {
    let session = Session::get()?;
    let level = if fast {
        verify::Level::Fast
    } else {
        verify::Level::Full
    };
    let checks = verify::run(&session, &cases, level)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&checks).unwrap_or_default()
        );
    } else {
        for c in &checks {
            println!(
                "{} {:<15} {:<46} value {:<13.6e} ref {:<13.6e} rel.err {:.2e} <= tol {:.0e}  [{}; {:.2} s]",
                if c.pass { "PASS" } else { "FAIL" }, c.case, c.quantity, c.value, c.reference, c.rel_error, c.tolerance, c.cells, c.wall_seconds
            );
            println!(
                "     reference: {}; tolerance: {}",
                c.reference_source, c.tolerance_reason
            );
        }
        let failed = checks.iter().filter(|c| !c.pass).count();
        println!("{} passed, {} failed", checks.len() - failed, failed);
    }
    Ok(if checks.iter().all(|c| c.pass) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn cmd_bench(sizes: Vec<usize>, recipes: Vec<String>, out: PathBuf) -> softbed::Result<ExitCode> {
    use softbed::bench;
    if sizes.iter().any(|&n| !(8..=4096).contains(&n)) {
        return Err(softbed::Error::Usage(format!(
            "--sizes {sizes:?}: each N must be from 8 to 4096"
        )));
    }
    let recipes = if recipes.is_empty() {
        bench::default_recipes()
    } else {
        recipes
    };
    for r in &recipes {
        if !scene::SHIPPED_OPTIONS.iter().any(|(n, _)| n == r) {
            return Err(softbed::Error::Usage(format!(
                "--recipes: {r} is not a shipped options file (see softbed info)"
            )));
        }
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "warning: this is a debug build; benchmark with `cargo run --release -- bench stokes`"
        );
    }
    let rows = bench::stokes(&bench::BenchOptions {
        sizes,
        recipes,
        out: out.clone(),
    })?;
    let v = petsc::versions();
    let text = format!(
        "# Stokes benchmark\n\nMachine: {}. softbed {}, {}, hypre {}. Scene: configs/bench.toml at N x N cells.\n\n{}",
        bench::machine(), softbed::version(), v.petsc.trim(), v.hypre, bench::report(&rows)
    );
    println!("{text}");
    softbed::io::write_atomic(&out.join("bench.md"), text.as_bytes())?;
    softbed::io::write_json(&out.join("bench.json"), &rows)?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_info() -> softbed::Result<ExitCode> {
    let session = Session::get()?;
    let v = petsc::versions();
    println!("softbed   {}", softbed::version());
    println!("PETSc     {}", v.petsc);
    println!("hypre     {}", v.hypre);
    println!(
        "MPI       {} ({} rank{})",
        v.mpi,
        session.size()?,
        if session.size()? == 1 { "" } else { "s" }
    );
    println!("packages  {}", petsc::external_packages());
    println!("solver recipes (configs/, also built in):");
    for (name, text) in scene::SHIPPED_OPTIONS {
        let first = text
            .lines()
            .next()
            .unwrap_or("")
            .trim_start_matches('#')
            .trim();
        println!("  {name:<24} {first}");
    }
    println!("verification cases:");
    for c in verify::CASES {
        println!("  {:<24} {}", c.name, c.about);
    }
    Ok(ExitCode::SUCCESS)
}
