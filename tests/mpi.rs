//! `mpiexec -n 2 softbed run`: the same answers as one process, and checkpoints that move between
//! rank counts.

mod common;
use common::{repo, scratch, stderr};
use std::path::Path;
use std::process::{Command, Output};

/// `cmd` in `dir` with the environment Open MPI needs here: it refuses root without the first two
/// (CI runs as root), and containers often forbid the cross-memory attach of its shared-memory
/// transport.
fn in_mpi_env<'a>(cmd: &'a mut Command, dir: &Path) -> &'a mut Command {
    cmd.current_dir(dir)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
}

/// `softbed ARGS` on `ranks` MPI ranks in `dir`; a job that hangs (ranks waiting on each other)
/// is ended after 10 minutes and fails its test.
fn mpi(ranks: usize, args: &[&str], dir: &Path) -> Output {
    in_mpi_env(
        Command::new("mpiexec").args([
            "-n",
            &ranks.to_string(),
            "--oversubscribe",
            "--timeout",
            "600",
        ]),
        dir,
    )
    .arg(env!("CARGO_BIN_EXE_softbed"))
    .args(args)
    .output()
    .expect("mpiexec runs (Open MPI comes with petsc-dev)")
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// history.csv's column `name`, one entry per step.
fn history_column<T: std::str::FromStr>(dir: &Path, name: &str) -> Vec<T>
where
    T::Err: std::fmt::Debug,
{
    let text = std::fs::read_to_string(dir.join("history.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|&c| c == name).unwrap();
    lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect()
}

fn interior_changes(dir: &Path) -> Vec<u64> {
    history_column(dir, "interior_changes")
}

fn flux(dir: &Path) -> f64 {
    summary(dir)["darcy_flux"].as_f64().unwrap()
}

/// Runs `args` on 1 and on `ranks` ranks (outputs in `one` and `n{ranks}`) and returns both
/// fluxes.
fn one_and(ranks: usize, d: &Path, args: &[&str]) -> (f64, f64) {
    let many = format!("n{ranks}");
    for (n, out) in [(1, "one"), (ranks, many.as_str())] {
        let mut a = args.to_vec();
        a.extend(["--out", out]);
        let o = mpi(n, &a, d);
        assert!(o.status.success(), "{n} ranks: {}", stderr(&o));
        assert_eq!(summary(&d.join(out))["mpi_ranks"], n);
    }
    (flux(&d.join("one")), flux(&d.join(many)))
}

/// A small soft bed: the default scene's 8 x 9 bed with neo-Hookean cylinders, 20 cells per D,
/// with transport sub-steps as the bed configs take them.
const SOFT_BED: [&str; 8] = [
    "--set",
    "solid.model=\"neo-hookean\"",
    "--set",
    "solid.shear_modulus=1",
    "--set",
    "output.vtk=false",
    "--set",
    "time.transport_substeps=16",
];

#[test]
fn two_ranks_give_the_one_rank_flux_of_a_rigid_bed() {
    let d = scratch("mpi-rigid");
    let (q1, q2) = one_and(2, &d, &["run"]);
    // Each solve stops at relative residual 1e-9; 1e-8 allows a factor 10 from residual to q
    // (the allowance of verify rigid-cylinder between recipes).
    assert!((q1 - q2).abs() <= 1e-8 * q1.abs(), "{q1} vs {q2}");
}

#[test]
fn two_ranks_give_the_one_rank_flux_of_a_soft_bed_point() {
    // The default recipe, and the soft beds' one, whose Darcy operator is assembled in slabs too.
    for recipe in ["schur_hypre.opts", "schur_darcy_bcgs.opts"] {
        let d = scratch(&format!("mpi-soft-bed-{recipe}"));
        let steps = 6;
        let max_steps = format!("time.max_steps={steps}");
        let options_file = format!("solver.options_file=\"{recipe}\"");
        let mut args = vec!["run"];
        args.extend(SOFT_BED);
        args.extend(["--set", &max_steps, "--set", &options_file]);
        let (q1, q2) = one_and(2, &d, &args);
        assert_eq!(summary(&d.join("n2"))["steps"], steps);
        // The transport took sub-steps (halos exchanged after each on two ranks), the same ones
        // on both.
        let substeps = summary(&d.join("n2"))["transport_substeps"].clone();
        assert!(substeps.as_u64().unwrap() > steps as u64, "{substeps}");
        assert_eq!(summary(&d.join("one"))["transport_substeps"], substeps);
        // Every step's solve may differ by one solve's allowance (1e-8, as above); they add up at most.
        let tol = steps as f64 * 1e-8;
        assert!((q1 - q2).abs() <= tol * q1.abs(), "{recipe}: {q1} vs {q2}");
    }
}

#[test]
fn eight_ranks_whose_halos_reach_past_their_neighbours_give_the_one_rank_flux() {
    // 180 cell rows on 8 ranks: slabs of 22 or 23 rows, each rank's window of rows (its own and
    // 24 on either side) reaching into the slabs of two ranks on each side.
    let d = scratch("mpi-soft-bed-8");
    let steps = 6;
    let max_steps = format!("time.max_steps={steps}");
    let mut args = vec!["run"];
    args.extend(SOFT_BED);
    args.extend([
        "--set",
        &max_steps,
        "--set",
        "solver.options_file=\"schur_darcy_bcgs.opts\"",
    ]);
    let (q1, q8) = one_and(8, &d, &args);
    let (one, eight) = (summary(&d.join("one")), summary(&d.join("n8")));
    assert_eq!(one["transport_substeps"], eight["transport_substeps"]);
    // Each rank counts the cells and nodes of its own rows that cross the interior's level; the
    // sums are the whole grid's, step by step (the bed's shapes move: there are some to count).
    let changes = interior_changes(&d.join("one"));
    assert!(changes.iter().sum::<u64>() > 0, "{changes:?}");
    assert_eq!(interior_changes(&d.join("n8")), changes);
    // As on two ranks: one solve's allowance per step.
    let tol = steps as f64 * 1e-8;
    assert!((q1 - q8).abs() <= tol * q1.abs(), "{q1} vs {q8}");
    // Each rank measures its own rows of the surface; the smallest stretch is the whole grid's.
    let stretch: Vec<f64> = history_column(&d.join("one"), "min_surface_stretch");
    let stretch8: Vec<f64> = history_column(&d.join("n8"), "min_surface_stretch");
    assert_eq!(stretch.len(), steps);
    for (a, b) in stretch.iter().zip(&stretch8) {
        assert!(
            *a < 1.0 && (a - b).abs() <= tol * a,
            "{stretch:?} vs {stretch8:?}"
        );
    }
}

#[test]
fn ranks_whose_windows_hold_no_solid_assemble_the_same_operator() {
    // One soft cylinder low in a tall channel on 4 ranks: the top rank's window holds fluid only,
    // yet it must assemble the full viscous form (and the preconditioner's second matrix) as the
    // others do. It once took the Laplacian form and left the others waiting.
    let d = scratch("mpi-soft-cylinder-4");
    let scene = format!("{}/configs/soft_cylinder.toml", repo().display());
    let args = [
        "run",
        scene.as_str(),
        "--set",
        "domain.height=3",
        "--set",
        "domain.cells_y=204",
        "--set",
        "time.max_steps=3",
        "--set",
        "output.vtk=false",
    ];
    let (q1, q4) = one_and(4, &d, &args);
    // Its solves stop at relative residual 1e-9: one solve's allowance per step, as above.
    assert!((q1 - q4).abs() <= 3e-8 * q1.abs(), "{q1} vs {q4}");
}

#[test]
fn a_checkpoint_written_on_two_ranks_continues_on_one() {
    let d = scratch("mpi-restart");
    let scene = format!("{}/configs/soft_cylinder.toml", repo().display());
    let base = [
        "run",
        scene.as_str(),
        "--set",
        "domain.cells_x=24",
        "--set",
        "domain.cells_y=24",
        "--set",
        "time.max_time=4",
    ];
    let run = |n: usize, extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend(extra);
        let o = mpi(n, &a, &d);
        assert!(o.status.success(), "{n} ranks: {}", stderr(&o));
    };
    run(1, &["--out", "whole"]);
    run(2, &["--set", "time.max_steps=15", "--out", "split"]);
    let o = mpi(
        1,
        &["run", "--restart", "split", "--set", "time.max_steps=0"],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (summary(&d.join("whole")), summary(&d.join("split")));
    assert_eq!(a["steps"], b["steps"]);
    assert_eq!(b["mpi_ranks"], 1);
    // 15 steps on 2 ranks, the rest on 1: each step within one solve's allowance (1e-8).
    let steps = a["steps"].as_u64().unwrap() as f64;
    let (qa, qb) = (flux(&d.join("whole")), flux(&d.join("split")));
    assert!((qa - qb).abs() <= steps * 1e-8 * qa.abs(), "{qa} vs {qb}");
}

#[test]
fn a_sweep_runs_each_point_through_the_launcher() {
    let d = scratch("mpi-sweep");
    let sweep = format!(
        "scene = \"{}/configs/quick.toml\"\nshear_modulus = [1.0]\npressure_drop = [1.0, 2.0]\nset = [\"lattice.cells_per_diameter=14\"]\n",
        repo().display()
    );
    std::fs::write(d.join("s.toml"), sweep).unwrap();
    let o = in_mpi_env(&mut Command::new(env!("CARGO_BIN_EXE_softbed")), &d)
        .args(["sweep", "s.toml", "--out", "o", "--launcher"])
        .arg("mpiexec -n 2 --oversubscribe")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = softbed::outputs::read_results(&d.join("o/results.csv")).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r.status == "ok"));
    let points: Vec<_> = std::fs::read_dir(d.join("o/points"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(points.len(), 2);
    for p in &points {
        assert_eq!(summary(p)["mpi_ranks"], 2, "{}", p.display());
    }
    // A rigid bed obeys Darcy's law: the same k at both drops, to the solver tolerance (1e-9;
    // 1e-8 allows a factor 10 from residual to k).
    let k: Vec<f64> = rows.iter().map(|r| r.permeability.unwrap()).collect();
    assert!((k[0] - k[1]).abs() <= 1e-8 * k[0], "{k:?}");
}

#[test]
fn a_failing_parallel_solve_stops_every_rank_once_with_the_checkpoint_kept() {
    let d = scratch("mpi-fail");
    let scene = format!("{}/configs/soft_cylinder.toml", repo().display());
    let o = mpi(
        2,
        &[
            "run",
            &scene,
            "--set",
            "domain.cells_x=24",
            "--set",
            "domain.cells_y=24",
            "--out",
            "o",
            "--",
            "-ksp_max_it",
            "2",
        ],
        &d,
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    // Met by both ranks together: reported once, by rank 0, without aborting the job.
    assert_eq!(
        err.matches("error: the run stopped at step 0").count(),
        1,
        "{err}"
    );
    assert!(!err.contains("MPI_ABORT"), "{err}");
    assert!(d.join("o/checkpoint.json").is_file());
}
