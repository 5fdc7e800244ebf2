//! The command line as a user meets it: the default scene, outputs, and bad input.

mod common;
use common::{repo, scratch, softbed, stderr};
use std::fs;

/// One anchored soft cylinder in a channel.
fn soft_scene_file() -> String {
    format!("{}/configs/soft_cylinder.toml", repo().display())
}

/// Three rigid cylinders in a channel: a small scene whose grid can be set directly.
fn default_scene_file() -> String {
    format!("{}/configs/default.toml", repo().display())
}

/// `run` of the soft cylinder on a coarse 24 x 24 grid with these further `--set`s, then `tail`.
fn small_soft(sets: &[&str], tail: &[&str]) -> Vec<String> {
    let mut args = vec!["run".to_string(), soft_scene_file()];
    for set in ["domain.cells_x=24", "domain.cells_y=24"]
        .iter()
        .chain(sets)
    {
        args.extend(["--set".to_string(), set.to_string()]);
    }
    args.extend(tail.iter().map(|t| t.to_string()));
    args
}

/// `run` of the default scene on a coarse 32 x 16 grid, then `tail`, in `dir`.
fn small_default_run(tail: &[&str], dir: &std::path::Path) -> std::process::Output {
    let scene = default_scene_file();
    let mut args = vec![
        "run",
        &scene,
        "--set",
        "domain.cells_x=32",
        "--set",
        "domain.cells_y=16",
    ];
    args.extend_from_slice(tail);
    softbed(&args, dir)
}

/// The column `name` of a history.csv's text, as numbers.
fn history_column(history: &str, name: &str) -> Vec<f64> {
    let head: Vec<&str> = history.lines().next().unwrap().split(',').collect();
    let at = head.iter().position(|h| *h == name).unwrap();
    history
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(at).unwrap().parse::<f64>().unwrap())
        .collect()
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn default_scene_runs_and_writes_its_outputs() {
    let d = scratch("default");
    let o = softbed(&["run", "--out", "out"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&d.join("out"));
    for key in [
        "darcy_flux",
        "permeability",
        "porosity",
        "pressure_drop",
        "cells_x",
        "cells_y",
        "ksp_iterations",
        "ksp_reason",
        "wall_seconds",
        "max_divergence",
        "flux_spread",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    // The built-in default is configs/quick.toml: the 8 x 9 bed at 20 cells per D.
    assert_eq!(s["cells_x"], 160);
    assert_eq!(s["cells_y"], 180);
    assert!(s["ksp_reason"].as_str().unwrap().starts_with("CONVERGED"));
    // A divergence-free flow between walls carries the same flux through every column: the spread
    // is bounded by the solver's relative tolerance (1e-9), with a factor 100 for the flux sum.
    assert!(
        s["flux_spread"].as_f64().unwrap() < 1e-7,
        "{}",
        s["flux_spread"]
    );
    assert!(
        s["max_divergence"].as_f64().unwrap() < 1e-6,
        "{}",
        s["max_divergence"]
    );
    let k = s["permeability"].as_f64().unwrap();
    let q = s["darcy_flux"].as_f64().unwrap();
    // k = mu q Lx / Delta P with mu = 1, Lx = 8 x 0.22, Delta P = 5.
    assert!((k - q * 1.76 / 5.0).abs() <= 1e-14 * k.abs(), "k {k} q {q}");
    let vtr = fs::read(d.join("out/fields.vtr")).unwrap();
    assert!(vtr.starts_with(b"<?xml") && vtr.ends_with(b"</VTKFile>\n"));
    assert!(fs::read_to_string(d.join("out/petsc_options.txt"))
        .unwrap()
        .contains("-pc_fieldsplit_type schur"));
}

/// The default scene's rigid bed takes the Darcy part of its recipe's Schur preconditioner: the
/// same flux without it (`-softbed_schur_darcy 0`), to the solver's relative tolerance 1e-9 with a
/// factor 100 for the flux sum, in more iterations.
#[test]
fn a_rigid_bed_takes_the_darcy_part_of_its_schur_preconditioner() {
    let d = scratch("rigid-darcy");
    let with = softbed(&["run", "--out", "with"], &d);
    assert!(with.status.success(), "{}", stderr(&with));
    assert!(
        !stderr(&with).contains("softbed_schur_darcy"),
        "{}",
        stderr(&with)
    );
    let without = softbed(
        &["run", "--out", "without", "--", "-softbed_schur_darcy", "0"],
        &d,
    );
    assert!(without.status.success(), "{}", stderr(&without));
    let (a, b) = (summary(&d.join("with")), summary(&d.join("without")));
    let (qa, qb) = (
        a["darcy_flux"].as_f64().unwrap(),
        b["darcy_flux"].as_f64().unwrap(),
    );
    assert!((qa - qb).abs() <= 1e-7 * qa.abs(), "q {qa} against {qb}");
    let (ia, ib) = (
        a["ksp_iterations"].as_u64().unwrap(),
        b["ksp_iterations"].as_u64().unwrap(),
    );
    assert!(ia < ib, "{ia} iterations with the Darcy part, {ib} without");
}

/// A scene beyond this machine's memory is refused before any compute, by `--check` and by
/// `run`, with the estimate, the memory and `--force`: 7000 x 7000 cells, 147 million unknowns,
/// about 76 GiB for one rigid solve (0.52 GiB per million unknowns).
#[test]
fn a_scene_beyond_the_memory_is_refused_before_any_compute() {
    let d = scratch("memory");
    let available = softbed::run::memory::available_bytes().unwrap_or(u64::MAX);
    if available as f64 > 80.0 * (1u64 << 30) as f64 {
        eprintln!("this machine has the memory of the scene: nothing to refuse");
        return;
    }
    let scene = default_scene_file();
    let args = [
        "run",
        &scene,
        "--set",
        "domain.cells_x=7000",
        "--set",
        "domain.cells_y=7000",
        "--out",
        "big",
    ];
    let check = softbed(&[&["--check"], &args[..]].concat(), &d);
    let run = softbed(&args, &d);
    for o in [&check, &run] {
        assert!(!o.status.success());
        let e = stderr(o);
        assert!(e.contains("the scene needs about 76.5 GiB"), "{e}");
        assert!(
            e.contains("147000000 unknowns") && e.contains("--force"),
            "{e}"
        );
    }
    assert!(!d.join("big").exists(), "a refused run writes nothing");
}

#[test]
fn a_run_that_cannot_allocate_its_matrix_says_so_and_leaves_the_earlier_outputs() {
    // A forced scene of 12 M unknowns under a 1 GB address-space limit: its 1.3 GB of matrix
    // rows cannot be had. The run ends with an error that says so (no abort), and the outputs of
    // the run before it in the same folder are as they were.
    let d = scratch("alloc");
    assert!(small_default_run(&["--out", "big"], &d).status.success());
    let before = fs::read(d.join("big/summary.json")).unwrap();
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 1000000 && exec {} run {} --set domain.cells_x=2000 --set \
             domain.cells_y=2000 --force --out big",
            env!("CARGO_BIN_EXE_softbed"),
            default_scene_file()
        ))
        .current_dir(&d)
        .output()
        .unwrap();
    let e = stderr(&o);
    assert!(
        o.status.code().is_some_and(|c| c != 0),
        "not an error exit: {:?} {e}",
        o.status
    );
    assert!(e.contains("could not allocate"), "{e}");
    assert_eq!(fs::read(d.join("big/summary.json")).unwrap(), before);
}

#[test]
fn options_after_the_double_dash_win_and_unused_ones_are_reported() {
    let d = scratch("override");
    let o = softbed(
        &[
            "run",
            &default_scene_file(),
            "--set",
            "domain.cells_x=64",
            "--set",
            "domain.cells_y=32",
            "--out",
            "o",
            "--",
            "-ksp_type",
            "gmres",
            "-no_such_option",
            "1",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&d.join("o"));
    assert_eq!(s["ksp_type"], "gmres");
    assert!(stderr(&o).contains("-no_such_option"), "{}", stderr(&o));
    assert!(s["unused_petsc_options"]
        .as_array()
        .unwrap()
        .iter()
        .any(|v| v.as_str().unwrap().contains("no_such_option")));
}

#[test]
fn the_scenes_solver_options_follow_its_file_and_yield_to_the_command_line() {
    let d = scratch("scene-options");
    let run = |extra: &[&str], out: &str| {
        let mut args = vec![
            "--set",
            "solver.options=\"-ksp_type gmres -ksp_rtol 1e-7\"",
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        let o = small_default_run(&args, &d);
        assert!(o.status.success(), "{}", stderr(&o));
        let options = fs::read_to_string(d.join(out).join("petsc_options.txt")).unwrap();
        (summary(&d.join(out)), options)
    };
    let (s, options) = run(&[], "scene");
    assert_eq!(s["ksp_type"], "gmres");
    assert!(options.contains("-ksp_rtol 1e-7"), "{options}");
    let (s, _) = run(&["--", "-ksp_type", "bcgs"], "cli");
    assert_eq!(s["ksp_type"], "bcgs");
    fails_cleanly(
        "scene-options-bad",
        "[solver]\noptions = \"ksp_rtol 1e-6\"\n",
        &[],
        &["solver.options", "begin with '-'"],
    );
}

#[test]
fn a_users_options_file_in_the_temporary_folder_is_read_and_kept() {
    // The scratch folder is under the system's temporary folder, where softbed writes (and then
    // removes) its shipped options files: a file of the user's there must be left alone.
    let d = scratch("user-opts");
    let opts = d.join("mine.opts");
    let lu = fs::read_to_string(repo().join("configs/lu.opts")).unwrap();
    fs::write(&opts, format!("{lu}\n-ksp_type gmres\n")).unwrap();
    let file = format!("solver.options_file={:?}", opts.display().to_string());
    let o = small_default_run(&["--set", &file, "--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&d.join("o"))["ksp_type"], "gmres");
    assert!(opts.is_file(), "the user's options file was removed");
}

/// Writes `scene` into a scratch folder that already holds a good run in `out/`, runs it, and checks
/// that it fails with `expect` in its message and leaves the good outputs untouched.
fn fails_cleanly(name: &str, scene: &str, extra: &[&str], expect: &[&str]) {
    let d = scratch(name);
    let good = small_default_run(&["--out", "out"], &d);
    assert!(good.status.success(), "{}", stderr(&good));
    let before = fs::read(d.join("out/summary.json")).unwrap();
    fs::write(d.join("scene.toml"), scene).unwrap();
    let mut args = vec!["run", "scene.toml", "--out", "out"];
    args.extend_from_slice(extra);
    let o = softbed(&args, &d);
    assert!(!o.status.success(), "{name}: a bad run exited 0");
    let err = stderr(&o);
    for e in expect {
        assert!(err.contains(e), "{name}: message lacks {e:?}: {err}");
    }
    assert_eq!(
        fs::read(d.join("out/summary.json")).unwrap(),
        before,
        "{name}: the earlier summary changed"
    );
    let leftovers: Vec<_> = fs::read_dir(d.join("out"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{name}: temporary files left behind");
}

#[test]
fn malformed_toml() {
    fails_cleanly(
        "malformed",
        "[domain\ncells_x = 4\n",
        &[],
        &["scene.toml", "not valid TOML"],
    );
}

#[test]
fn unknown_key() {
    fails_cleanly(
        "unknown",
        "[domain]\ncels_x = 4\n",
        &[],
        &["scene.toml", "cels_x"],
    );
}

#[test]
fn non_positive_viscosity_cells_and_length() {
    fails_cleanly(
        "viscosity",
        "[fluid]\nviscosity = 0.0\n",
        &[],
        &["scene.toml", "fluid.viscosity", "> 0"],
    );
    fails_cleanly(
        "cells",
        "[domain]\ncells_y = 0\n",
        &[],
        &["domain.cells_y", "from 2 to 16384"],
    );
    fails_cleanly(
        "length",
        "[domain]\nlength = -1.0\n",
        &[],
        &["domain.length", "> 0"],
    );
}

#[test]
fn cylinder_outside_the_domain() {
    fails_cleanly(
        "outside",
        "[[cylinders]]\nx = 1.5\ny = 0.5\nradius = 0.1\n",
        &[],
        &["cylinders[0].x", "[0, 1)"],
    );
    fails_cleanly(
        "wall",
        "[solid]\nmodel = \"neo-hookean\"\ncore_radius_fraction = 0.5\n\
         [[cylinders]]\nx = 0.5\ny = 0.08\nradius = 0.1\n",
        &[],
        &["cylinders[0].y", "crosses a wall", "rigid core"],
    );
}

#[test]
fn missing_options_file() {
    fails_cleanly(
        "nofile",
        "[solver]\noptions_file = \"configs/nope.opts\"\n",
        &[],
        &["solver.options_file", "nope.opts", "no such file"],
    );
}

#[test]
fn a_missing_options_file_after_the_double_dash_is_named_without_petscs_trace() {
    fails_cleanly(
        "nofile_cli",
        "[domain]\ncells_x = 8\ncells_y = 8\n",
        &["--", "-options_file", "nope.opts"],
        &["-options_file nope.opts: no such file"],
    );
    let d = scratch("nofile_cli_trace");
    let o = softbed(
        &["run", "--out", "o", "--", "-options_file", "nope.opts"],
        &d,
    );
    assert!(!o.status.success());
    assert!(!stderr(&o).contains("PETSC ERROR"), "{}", stderr(&o));
}

#[test]
fn restart_and_analyze_say_what_they_looked_for() {
    let d = scratch("wrong_folder");
    fs::create_dir_all(d.join("empty")).unwrap();
    let o = softbed(&["run", "--restart", "empty"], &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--restart empty: no checkpoint.json there"),
        "{}",
        stderr(&o)
    );
    let o = softbed(&["analyze", "empty"], &d);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("results.csv, for figure 2") && err.contains("checkpoint.json, for figure 3"),
        "{err}"
    );
}

#[test]
fn a_solve_that_does_not_converge() {
    fails_cleanly(
        "diverged",
        "[domain]\ncells_x = 64\ncells_y = 32\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n",
        &["--", "-ksp_max_it", "2"],
        &["did not converge", "DIVERGED_ITS", "after 2 iterations"],
    );
}

#[test]
fn a_bad_preconditioner_lag_is_refused() {
    let scene =
        "[domain]\ncells_x = 64\ncells_y = 32\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n";
    fails_cleanly(
        "lag0",
        scene,
        &["--", "-softbed_pc_lag", "0"],
        &["-softbed_pc_lag 0", "at least 1"],
    );
    fails_cleanly(
        "growth1",
        scene,
        &["--", "-softbed_pc_lag_growth", "0.5"],
        &["-softbed_pc_lag_growth 0.5", "a number above 1"],
    );
}

#[test]
fn a_solve_that_claims_convergence_is_checked_against_its_true_residual() {
    // Richardson without a norm stops after max_it with CONVERGED_ITS, whatever its answer.
    fails_cleanly(
        "unchecked",
        "[domain]\ncells_x = 64\ncells_y = 32\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n",
        &[
            "--",
            "-ksp_type",
            "richardson",
            "-ksp_norm_type",
            "none",
            "-ksp_max_it",
            "3",
        ],
        &[
            "reported CONVERGED_ITS after 3 iterations",
            "true relative residual",
        ],
    );
}

#[test]
fn bad_override() {
    fails_cleanly(
        "override",
        "",
        &["--set", "drive.pressure_drop"],
        &["--set drive.pressure_drop", "KEY=VALUE"],
    );
}

#[test]
fn check_refuses_bad_input_and_computes_nothing() {
    let d = scratch("check");
    let bad = softbed(
        &[
            "--check",
            "run",
            "--set",
            "drive.pressure_drop=x",
            "--out",
            "o",
        ],
        &d,
    );
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("drive.pressure_drop"),
        "{}",
        stderr(&bad)
    );
    let ok = softbed(&["--check", "run", "--out", "o"], &d);
    assert!(ok.status.success(), "{}", stderr(&ok));
    assert!(String::from_utf8_lossy(&ok.stdout).starts_with("checked: scene (built-in default)"));
    assert!(!d.join("o").exists(), "a check writes nothing");
    let case = softbed(&["--check", "verify", "poiseulle"], &d);
    assert!(stderr(&case).contains("unknown verification case `poiseulle`"));
    let sizes = softbed(&["--check", "bench", "stokes", "--sizes", "4"], &d);
    assert!(stderr(&sizes).contains("--sizes [4]: each N must be from 8 to 4096"));
}

#[test]
fn info_names_the_libraries() {
    let o = softbed(&["info"], &repo());
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for word in ["PETSc", "hypre", "MPI", "schur_hypre.opts", "poiseuille"] {
        assert!(out.contains(word), "info lacks {word}: {out}");
    }
}

#[test]
fn verify_writes_its_report_as_markdown() {
    let d = scratch("verify-report");
    let o = softbed(&["verify", "poiseuille", "--fast", "--report", "v.md"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = fs::read_to_string(d.join("v.md")).unwrap();
    assert!(md.starts_with("# Validation\n"), "{md}");
    assert!(
        md.contains("`softbed verify poiseuille --fast --report v.md`"),
        "{md}"
    );
    assert!(md.contains("8 passed, 0 failed, 0 reported."), "{md}");
    assert!(
        md.contains("## poiseuille") && md.contains("| Darcy flux q |"),
        "{md}"
    );
    assert!(md.contains("- reference: "), "{md}");
}

#[test]
fn verify_fails_on_an_unknown_case() {
    let o = softbed(&["verify", "no-such-case"], &repo());
    assert!(!o.status.success());
    assert!(stderr(&o).contains("poiseuille"));
}

#[test]
fn theory_writes_table_json_and_plot() {
    let d = scratch("theory");
    let o = softbed(
        &["theory", "--json", "--csv", "f.csv", "--png", "f.png"],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["gamma_as_published"], 3.047);
    // The 8 x 9 networks: unit bonds give gamma of order one, not the published 3.047.
    for n in r["networks"].as_array().unwrap() {
        let g = n["gamma"].as_f64().unwrap();
        assert!(g > 0.3 && g < 1.0, "{g}");
    }
    let csv = fs::read_to_string(d.join("f.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "beta,f,k_over_rigid,k_over_rigid_ode,k_over_rigid_each_wall"
    );
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        // The closed form and the shooting solution of the lubrication ODE agree to its tolerance.
        assert!((v[2] - v[3]).abs() <= 1e-8 * v[2], "{line}");
    }
    assert!(fs::read(d.join("f.png")).unwrap().starts_with(b"\x89PNG"));
}

#[test]
fn soft_run_writes_history_checkpoint_and_soft_summary() {
    let d = scratch("soft");
    let o = softbed(
        &small_soft(&["time.max_time=5", "time.output_every=5"], &["--out", "o"]),
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&d.join("o"));
    // Not steady at t = 5 (two windows of 2 mu/G): the reason gives both tests' measures.
    assert_eq!(s["stopped_by"], "max_time");
    let reason = s["stop_reason"].as_str().unwrap();
    assert!(
        reason.starts_with("not steady: reached time.max_time = 5")
            && reason.contains("over the last 2 mu/G")
            && reason.contains("of the interstitial speed (at most 1e-4: "),
        "{reason}"
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains(reason), "{out}");
    // And how to go on from its checkpoint, with twice the time.
    assert!(
        stderr(&o).contains("softbed run --restart o --set 'time.max_time=10'"),
        "{}",
        stderr(&o)
    );
    assert!(s["solid_speed_ratio"].as_f64().unwrap() >= 0.0);
    for key in [
        "steady",
        "stopped_by",
        "run_wall_seconds",
        "steps",
        "sim_time",
        "shear_modulus",
        "beta",
        "min_eig_b",
        "max_det_b_error",
        "solid_merges",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["beta"], 1.0);
    assert_eq!(s["solid_merges"], 0);
    let history = fs::read_to_string(d.join("o/history.csv")).unwrap();
    assert!(history.starts_with("step,t,dt,darcy_flux,max_solid_speed,min_eig_b,det_b_min,det_b_max,elastic_energy,ksp_iterations,transport_substeps,wall_seconds,interior_changes,min_surface_stretch,map_folds\n"));
    assert_eq!(
        history.lines().count() - 1,
        s["steps"].as_u64().unwrap() as usize
    );
    let pvd = fs::read_to_string(d.join("o/fields.pvd")).unwrap();
    assert!(pvd.contains("snapshots/step_0000005.vtr"));
    let ck: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("o/checkpoint.json")).unwrap()).unwrap();
    assert_eq!(ck["b_xx"].as_array().unwrap().len(), 24 * 24);
}

#[test]
fn a_run_off_a_terminal_reports_its_progress() {
    let d = scratch("progress");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
        .args(small_soft(
            &["time.max_time=5", "time.checkpoint_every=0"],
            &["--out", "o"],
        ))
        .env("SOFTBED_PROGRESS_SECONDS", "0.001")
        .current_dir(&*d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("% of time.max_time) q "))
        .collect();
    assert!(lines.len() > 3, "{err}");
    assert!(lines[0].starts_with("step 1 t "), "{}", lines[0]);
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
        .args(small_soft(&["time.max_time=1"], &["--out", "o2"]))
        .env("SOFTBED_PROGRESS_SECONDS", "-3")
        .current_dir(&*d)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("SOFTBED_PROGRESS_SECONDS=-3: must be a number of seconds > 0"),
        "{}",
        stderr(&bad)
    );
}

#[test]
fn plot_draws_each_field_of_a_run_with_the_solid_outlined() {
    let d = scratch("plot");
    let o = softbed(&small_soft(&["time.max_time=2"], &["--out", "o"]), &d);
    assert!(o.status.success(), "{}", stderr(&o));
    // A soft run draws its speed at the end.
    let png_magic = [0x89u8, b'P', b'N', b'G'];
    assert_eq!(fs::read(d.join("o/fields.png")).unwrap()[..4], png_magic);
    for field in ["speed", "p", "phi", "b_trace"] {
        let o = softbed(&["plot", "o", "--field", field], &d);
        assert!(o.status.success(), "{field}: {}", stderr(&o));
        let path = d.join(format!("o/{field}.png"));
        assert_eq!(fs::read(&path).unwrap()[..4], png_magic, "{field}");
        assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("{field}.png")));
    }
    let o = softbed(&["plot", "o", "--out", "mine.png"], &d);
    assert!(
        o.status.success() && d.join("mine.png").is_file(),
        "{}",
        stderr(&o)
    );
    let o = softbed(&["plot", "nowhere"], &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("no checkpoint.json there"),
        "{}",
        stderr(&o)
    );
    // A rigid run into the same folder says which of the soft run's files it left there.
    let o = small_default_run(&["--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "warning: o also holds files this run did not write (an earlier run's?): fields.png, history.csv"
        ),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_soft_keys() {
    fails_cleanly("shear", "[solid]\nmodel = \"neo-hookean\"\nshear_modulus = -1.0\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n", &[], &["solid.shear_modulus", "> 0"]);
    fails_cleanly("cfl", "[solid]\nmodel = \"neo-hookean\"\n[time]\ncfl = 0.9\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n", &[], &["time.cfl", "(0, 0.5]"]);
    fails_cleanly("shapecfl", "[solid]\nmodel = \"neo-hookean\"\n[time]\nshape_cfl = 3.0\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n", &[], &["time.shape_cfl", "(0, 2]"]);
    fails_cleanly("dt", "[solid]\nmodel = \"neo-hookean\"\n[time]\ndt = \"fast\"\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n", &[], &["dt", "auto"]);
}

#[test]
fn a_restarted_run_reaches_the_uninterrupted_answer() {
    // With B transported, and with the reference map (whose displacement field and solid set the
    // checkpoint must carry too).
    for (band, drive) in [("extrapolate", "5"), ("reference-map", "1")] {
        let d = scratch(&format!("restart-{band}"));
        let band_key = format!("solid.band=\"{band}\"");
        let drive_key = format!("drive.pressure_drop={drive}");
        let sets = ["time.max_time=4", band_key.as_str(), drive_key.as_str()];
        let whole = small_soft(&sets, &["--out", "whole"]);
        assert!(softbed(&whole, &d).status.success());
        let first = small_soft(&sets, &["--set", "time.max_steps=15", "--out", "split"]);
        assert!(softbed(&first, &d).status.success());
        let first_history = fs::read_to_string(d.join("split/history.csv")).unwrap();
        let o = softbed(
            &["run", "--restart", "split", "--set", "time.max_steps=0"],
            &d,
        );
        assert!(o.status.success(), "{band}: {}", stderr(&o));
        let (a, b) = (summary(&d.join("whole")), summary(&d.join("split")));
        assert_eq!(a["steps"], b["steps"], "{band}");
        // Same steps from the same state: the same q to the solver's relative tolerance.
        let (qa, qb) = (
            a["darcy_flux"].as_f64().unwrap(),
            b["darcy_flux"].as_f64().unwrap(),
        );
        assert!((qa - qb).abs() <= 1e-8 * qa.abs(), "{band}: {qa} vs {qb}");
        let rows = |p: &str| {
            fs::read_to_string(d.join(p).join("history.csv"))
                .unwrap()
                .lines()
                .count()
        };
        assert_eq!(rows("whole"), rows("split"), "{band}");
        // The continued run's totals cover both parts: its iterations are the history's (no step
        // was retried), its wall time this process's plus the first part's time stepping.
        let history = fs::read_to_string(d.join("split/history.csv")).unwrap();
        let column = |name: &str| history_column(&history, name);
        assert_eq!(b["step_retries"], 0, "{band}");
        let its: f64 = column("ksp_iterations").iter().sum();
        assert_eq!(b["total_ksp_iterations"].as_f64(), Some(its), "{band}");
        let wall = column("wall_seconds");
        assert!(wall.windows(2).all(|w| w[1] >= w[0]), "{band}: {wall:?}");
        let before = *history_column(&first_history, "wall_seconds")
            .last()
            .unwrap();
        assert!(before > 0.0, "{band}");
        let (run, process) = (
            b["run_wall_seconds"].as_f64().unwrap(),
            b["wall_seconds"].as_f64().unwrap(),
        );
        assert!(
            (run - process - before).abs() <= 1e-9 * run,
            "{band}: {run} {process} {before}"
        );
    }
}

#[test]
fn a_run_started_from_another_runs_state_begins_there_at_t_zero() {
    let d = scratch("start-from");
    let sets = ["time.max_time=4", "solid.band=\"reference-map\""];
    assert!(softbed(&small_soft(&sets, &["--out", "a"]), &d)
        .status
        .success());
    let column = |dir: &str, name: &str| {
        history_column(
            &fs::read_to_string(d.join(dir).join("history.csv")).unwrap(),
            name,
        )
    };
    // One step from a's end, and one from rest, at a's drive.
    let one = ["--set", "time.max_steps=1"];
    let from = small_soft(
        &sets,
        &[&one[..], &["--start-from", "a", "--out", "b"]].concat(),
    );
    let o = softbed(&from, &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("starting from the state in a/checkpoint.json"),
        "{}",
        stderr(&o)
    );
    assert!(softbed(
        &small_soft(&sets, &[&one[..], &["--out", "rest"]].concat()),
        &d
    )
    .status
    .success());
    // b begins at t = 0 with the automatic first step (0.1 mu/G), no history of a's.
    assert_eq!(column("b", "step"), vec![1.0]);
    assert_eq!(column("b", "t"), column("rest", "t"));
    // Its solid is a's, strained, not the solid at rest: the smallest eigenvalue of B after
    // one short step within 0.02 of a's last, where the step from rest leaves it near 1.
    let eig_end = *column("a", "min_eig_b").last().unwrap();
    let (eig_b, eig_rest) = (column("b", "min_eig_b")[0], column("rest", "min_eig_b")[0]);
    assert!(eig_end < 0.8, "a strains its solid: {eig_end}");
    assert!((eig_b - eig_end).abs() < 0.02, "{eig_b} vs {eig_end}");
    assert!((eig_rest - eig_end).abs() > 0.2, "{eig_rest} vs {eig_end}");
    // Another grid is refused.
    let other = small_soft(
        &sets,
        &[
            "--set",
            "domain.cells_x=32",
            "--start-from",
            "a",
            "--out",
            "c",
        ],
    );
    let o = softbed(&other, &d);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("grid"), "{}", stderr(&o));
}

#[test]
fn sigint_leaves_a_checkpoint_to_restart_from() {
    let d = scratch("sigint");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
        .args(small_soft(
            &[
                "time.max_time=1e6",
                "drive.pressure_drop=1",
                "time.checkpoint_every=0",
                // Never steady: the cylinder comes to rest within a second.
                "time.steady_tol=1e-15",
            ],
            &["--out", "o"],
        ))
        .current_dir(&d)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let sent = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("interrupted at step"), "{err}");
    let o = softbed(&["run", "--restart", "o", "--set", "time.max_steps=1"], &d);
    // max_steps = 1 is already reached: the restart stops at once, reported as not steady.
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("restarting from"));
    let s = summary(&d.join("o"));
    assert_eq!(s["steady"], false);
    assert_eq!(s["stopped_by"], "max_steps");
}

#[test]
fn a_second_sigint_during_a_step_exits_at_once() {
    // The soft 8 x 9 bed at 68 cells per D: a step takes seconds on one process, so both signals
    // arrive within one. They are sent 0.3 s apart: two signals pending at once would be delivered
    // as one. Sent 5 s in: on an idle machine the first step (with its solver set-up) ends about
    // 4.1 s after the start and the second at 6.1, so a signal at 4 s could straddle the first
    // step's end; under load the steps only grow longer.
    let d = scratch("sigint2");
    let bed = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/bed_8x9.toml");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
        .args(["run", bed, "--set", "output.vtk=false", "--out", "o"])
        .current_dir(&d)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(5));
    for _ in 0..2 {
        let sent = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        std::thread::sleep(std::time::Duration::from_millis(300));
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}");
    // The stop after the step would have written history.csv beside its checkpoint; this exit
    // did not wait for it.
    assert!(!d.join("o/history.csv").exists());
}

#[test]
fn figure3_of_a_rigid_bed() {
    let d = scratch("figure3");
    let run = softbed(
        &[
            "run",
            "--set",
            "lattice.columns=16",
            "--set",
            "lattice.rows=18",
            "--set",
            "lattice.cells_per_diameter=14",
            "--out",
            "bed",
        ],
        &d,
    );
    assert!(run.status.success(), "{}", stderr(&run));
    let o = softbed(&["analyze", "bed", "--box", "4"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let f: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("bed/figure3.json")).unwrap()).unwrap();
    let boxes = f["boxes"].as_array().unwrap();
    assert_eq!(boxes.len(), 20, "4 x 5 boxes of 4 cylinder diameters");
    // Flow along +x through every box, driven down the gradient: K_L > 0 everywhere.
    for b in boxes {
        let (phi, k) = (
            b["porosity"].as_f64().unwrap(),
            b["permeability"].as_f64().unwrap(),
        );
        assert!(phi > 0.0 && phi < 1.0 && k > 0.0, "{b}");
    }
    for file in ["figure3.csv", "figure3.png", "porosity_map.png"] {
        assert!(d.join("bed").join(file).exists(), "{file}");
    }
    assert!(!stderr(&o).contains("too few"), "{}", stderr(&o));
    // Boxes of 10 D: two fit, and the fit is said to rest on too few.
    let o = softbed(&["analyze", "bed", "--box", "10"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: 2 box(es) of 10 D fit in this run"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_soft_run_whose_solves_fail_retries_then_stops_with_a_checkpoint() {
    let d = scratch("softfail");
    let o = softbed(
        &small_soft(&[], &["--out", "o", "--", "-ksp_max_it", "1"]),
        &d,
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert_eq!(err.matches("retrying with dt / 4").count(), 4, "{err}");
    assert!(
        err.contains("the run stopped at step 0") && err.contains("DIVERGED_ITS"),
        "{err}"
    );
    // The last good state (the initial one) is kept and restarts.
    let ck: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("o/checkpoint.json")).unwrap()).unwrap();
    assert_eq!(ck["step"], 0);
    assert!(
        !d.join("o/summary.json").exists(),
        "a failed run writes no summary"
    );
}

#[test]
fn a_soft_run_with_inertia() {
    let d = scratch("inertia");
    let o = softbed(
        &small_soft(&["fluid.inertia=true", "time.max_time=2"], &["--out", "o"]),
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&d.join("o"));
    assert!(s["darcy_flux"].as_f64().unwrap() > 0.0 && s["min_eig_b"].as_f64().unwrap() > 0.0);
}

#[test]
fn soft_bed_accuracy_bench_writes_its_table() {
    // Two coarse resolutions of the soft-bed point with the default recipe: the finest is the
    // reference (error 0), the coarser one has a finite, positive error, and the table names them.
    let d = scratch("bench-soft-bed");
    let o = softbed(
        &[
            "bench",
            "accuracy",
            "--case",
            "soft-bed",
            "--cells-per-diameter",
            "7,10",
            "--recipes",
            "schur_hypre.opts",
            "--out",
            "b",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("b/bench_accuracy.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let err = |k: usize| rows[k]["rel_error"].as_f64().unwrap();
    assert!(err(0) > 0.0 && err(0).is_finite());
    assert_eq!(err(1), 0.0);
    let table = fs::read_to_string(d.join("b/bench_accuracy.md")).unwrap();
    assert!(table.contains("Soft 8 x 9 bed"));
}

#[test]
fn soft_bench_runs_each_case_to_its_end_beside_its_rigid_twin() {
    // The quick bench: the cylinder at 17 and 34 cells per D to steady (measured: 35.5 and 35.9 G
    // t / mu), the 8 x 9 bed at 17 cells per D to G t / mu = 10 and 4, each after one rigid solve
    // of the same scene.
    let d = scratch("bench-soft");
    let o = softbed(
        &["bench", "soft", "--quick", "--ranks", "1", "--out", "b"],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("b/bench_soft.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert_eq!(r["status"], "ok", "{r}");
        let k = r["permeability"].as_f64().unwrap();
        let rigid = r["rigid_permeability"].as_f64().unwrap();
        assert!(k.is_finite() && rigid > 0.0 && r["rigid_seconds"].as_f64().unwrap() > 0.0);
        assert!(
            r["steps"].as_u64().unwrap() > 0 && r["iterations_per_solve"].as_f64().unwrap() > 0.0
        );
    }
    for r in &rows[..2] {
        assert_eq!(r["steady"], true, "{r}");
        let t = r["relaxation_times"].as_f64().unwrap();
        assert!(t > 2.0 && t < 200.0, "{r}");
    }
    // The beds stop at their stated G t / mu, to the step's rounding.
    for (r, end) in rows[2..].iter().zip([10.0, 4.0]) {
        assert_eq!(r["stopped_by"], "max_time", "{r}");
        assert!(
            (r["relaxation_times"].as_f64().unwrap() - end).abs() < 1e-9,
            "{r}"
        );
    }
    let table = fs::read_to_string(d.join("b/bench_soft.md")).unwrap();
    assert!(table.contains("| anchored cylinder, 34 cells/D, beta 1, to steady | 1 |"));
    assert!(
        !table.contains("goal under"),
        "the quick bench has no goal line"
    );
}

#[test]
fn refine_runs_a_scene_at_each_resolution_and_reads_the_order_and_the_stops() {
    let d = scratch("refine");
    let scene = soft_scene_file();
    let rigid = [
        "refine",
        &scene,
        "--set",
        "solid.model=\"rigid\"",
        "--set",
        "output.vtk=false",
        "--cells-per-diameter",
        "8,16,32",
        "--out",
        "rigid",
    ];
    let o = softbed(&rigid, &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let levels: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("rigid/refine.json")).unwrap()).unwrap();
    let k: Vec<f64> = levels
        .as_array()
        .unwrap()
        .iter()
        .map(|l| {
            assert_eq!(l["end"], "solved");
            l["permeability"].as_f64().unwrap()
        })
        .collect();
    assert_eq!(k.len(), 3);
    // The fixed faces inside the cylinder are a staircase (first order), the ghost values through
    // the exact surface crossing second order: k's observed order lies between.
    let order = ((k[0] - k[1]) / (k[1] - k[2])).ln() / 2f64.ln();
    assert!((1.0..2.5).contains(&order), "order {order}");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("observed order {order:.2}: converging")),
        "{out}"
    );
    assert!(d.join("rigid/refine.csv").is_file() && d.join("rigid/refine.md").is_file());

    // A tethered cylinder driven at beta = 100 stops at both resolutions, past the creasing
    // stretch; each stop is named, and its time beside the crease's onset.
    let soft = [
        "refine",
        &scene,
        "--set",
        "solid.band=\"reference-map\"",
        "--set",
        "solid.core_radius_fraction=0",
        "--set",
        "solid.tether_stiffness=\"100 G/D^2\"",
        "--set",
        "drive.pressure_drop=100",
        "--set",
        "output.vtk=false",
        "--cells-per-diameter",
        "8,17",
        "--out",
        "soft",
    ];
    let o = softbed(&soft, &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let levels: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("soft/refine.json")).unwrap()).unwrap();
    for l in levels.as_array().unwrap() {
        assert_eq!(l["end"], "stopped", "{l}");
        assert!(l["reason"]
            .as_str()
            .unwrap()
            .starts_with("the run stopped at step"));
        let (onset, end) = (
            l["crease_onset"].as_f64().unwrap(),
            l["end_time"].as_f64().unwrap(),
        );
        assert!(0.0 < onset && onset < end, "{l}");
    }
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("G t / mu of the stop:"), "{out}");

    // A resolution the scene's grid cannot take in whole cells is refused before any run: with
    // 51 x 68 cells (25.5 cells per D along x), 20 cells per D would give 53.3 cells along y.
    let mut bad = rigid.to_vec();
    bad[7] = "20";
    bad.extend(["--set", "domain.cells_x=51"]);
    let o = softbed(&bad, &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--cells-per-diameter 20") && stderr(&o).contains("domain.cells_y"),
        "{}",
        stderr(&o)
    );
    let o = softbed(
        &["--check", "refine", &scene, "--cells-per-diameter", "17,34"],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
}
