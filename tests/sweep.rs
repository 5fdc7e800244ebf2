//! Sweeps as a user runs them: results.csv, resuming, bad input.

mod common;
use common::{repo, scratch, softbed, stderr};
use std::fs;

#[test]
fn rigid_bed_sweep_is_linear_and_resumes() {
    let d = scratch("sweep");
    let sweep = format!(
        "scene = \"{}/configs/quick.toml\"\nshear_modulus = [1.0]\npressure_drop = [1.0, 2.0, 3.0, 4.0]\nset = [\"lattice.cells_per_diameter=14\"]\n",
        repo().display()
    );
    fs::write(d.join("s.toml"), sweep).unwrap();
    let o = softbed(&["sweep", "s.toml", "--out", "o", "--jobs", "2"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    // Without a terminal the progress comes as one line per finished point.
    assert!(stderr(&o).contains("[4/4] G "), "{}", stderr(&o));
    // Each point's own warnings come with it (at 14 cells per D the gaps get 2.1 cells).
    assert!(
        stderr(&o).contains("G 1 dP 3: warning: the narrowest gap of the bed gets"),
        "{}",
        stderr(&o)
    );
    let csv = fs::read_to_string(d.join("o/results.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert_eq!(header, softbed::outputs::COLUMNS);
    let col = |name: &str| header.split(',').position(|c| c == name).unwrap();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(rows.len(), 4);
    // Rigid cylinders: Darcy's law holds exactly, k is the same at every Delta P, to the
    // solver's relative tolerance (1e-9; 1e-8 allows a factor 10 from residual to k).
    let k: Vec<f64> = rows
        .iter()
        .map(|r| r[col("permeability")].parse().unwrap())
        .collect();
    for x in &k {
        assert!((x - k[0]).abs() <= 1e-8 * k[0], "{k:?}");
    }
    assert!(rows.iter().all(|r| r[col("status")] == "ok"));
    // Figure 2; no beta is reached by two values of G.
    for f in [
        "figure2.csv",
        "figure2_q.png",
        "figure2_k.png",
        "figure2.json",
    ] {
        assert!(d.join("o").join(f).exists(), "{f} missing");
    }
    let f: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("o/figure2.json")).unwrap()).unwrap();
    assert!(f["collapse"]["groups"].as_array().unwrap().is_empty());
    // Darcy's law at each G: q ~ Delta P^1 to the solver tolerance.
    for d in f["darcy"].as_array().unwrap() {
        let n = d["exponent"].as_f64().unwrap();
        assert!((n - 1.0).abs() <= 1e-8, "{d}");
    }
    // A rerun of the sweep reports, first, how many points it ran and found done.
    let rerun_reports = |first: &str| {
        let again = softbed(&["sweep", "s.toml", "--out", "o"], &d);
        assert!(again.status.success(), "{}", stderr(&again));
        let out = String::from_utf8_lossy(&again.stdout).into_owned();
        assert!(out.starts_with(first), "{out}");
    };
    // A rerun finds every point done and runs none.
    rerun_reports("0 points run, 4 already done");
    assert_eq!(fs::read_to_string(d.join("o/results.csv")).unwrap(), csv);
    // A point recorded as failed whose folder holds a run of it that ended (one finished by
    // hand) is taken from that run, as it was.
    let last = csv.lines().last().unwrap();
    let failed = last.replace(",ok", ",failed: interrupted");
    fs::write(d.join("o/results.csv"), csv.replace(last, &failed)).unwrap();
    rerun_reports("0 points run, 4 already done");
    assert_eq!(fs::read_to_string(d.join("o/results.csv")).unwrap(), csv);
    // Without such a run it is run again, and its row replaced.
    fs::write(d.join("o/results.csv"), csv.replace(last, &failed)).unwrap();
    for point in fs::read_dir(d.join("o/points")).unwrap() {
        fs::remove_file(point.unwrap().path().join("summary.json")).unwrap();
    }
    rerun_reports("1 points run, 3 already done");
    let rerun = fs::read_to_string(d.join("o/results.csv")).unwrap();
    assert!(rerun.lines().all(|l| !l.contains("failed")), "{rerun}");
}

#[test]
fn bad_sweep_values_are_refused_before_compute() {
    let d = scratch("badsweep");
    let scene = format!("{}/configs/quick.toml", repo().display());
    fs::write(
        d.join("s.toml"),
        format!("scene = \"{scene}\"\nshear_modulus = [1.0, -2.0]\npressure_drop = [1.0]\n"),
    )
    .unwrap();
    let o = softbed(&["sweep", "s.toml", "--out", "o"], &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("shear_modulus") && stderr(&o).contains("> 0"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("o").exists(), "nothing may be computed or written");
    // A rigid scene ignores G: a list of several is refused, naming the key.
    fs::write(
        d.join("r.toml"),
        format!("scene = \"{scene}\"\nshear_modulus = [1.0, 2.0]\npressure_drop = [1.0]\n"),
    )
    .unwrap();
    let o = softbed(&["sweep", "r.toml", "--out", "o"], &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("r.toml: shear_modulus: lists 2 values, but the scene")
            && stderr(&o).contains("is rigid"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("o").exists(), "nothing may be computed or written");
}

#[test]
fn a_point_stopped_partway_continues_from_its_checkpoint() {
    // One soft bed point (configs/bed_8x9.toml at 10 cells per D), run to 3 steps, then its
    // summary and row removed (as if the sweep had been killed after the checkpoint): a rerun that
    // allows 6 steps continues from step 3.
    let d = scratch("sweep-resume");
    let sweep = |steps: usize| {
        format!(
            "scene = \"{}/configs/bed_8x9.toml\"\nshear_modulus = [1.0]\npressure_drop = [1.0]\n\
             set = [\"lattice.cells_per_diameter=10\", \"output.vtk=false\", \"time.max_steps={steps}\", \
             \"solver.options=\"]\n",
            repo().display()
        )
    };
    fs::write(d.join("three.toml"), sweep(3)).unwrap();
    fs::write(d.join("six.toml"), sweep(6)).unwrap();
    let o = softbed(&["sweep", "three.toml", "--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let point = d.join("o/points/G1_dP1_seed-");
    fs::remove_file(point.join("summary.json")).unwrap();
    fs::remove_file(d.join("o/results.csv")).unwrap();
    let o = softbed(&["sweep", "six.toml", "--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("G 1 dP 1: continuing from its checkpoint at step 3"),
        "{}",
        stderr(&o)
    );
    let fresh = softbed(&["sweep", "six.toml", "--out", "fresh"], &d);
    assert!(fresh.status.success(), "{}", stderr(&fresh));
    let row = |dir: &str| {
        let rows = softbed::outputs::read_results(&d.join(dir).join("results.csv")).unwrap();
        assert_eq!(rows.len(), 1);
        rows[0].clone()
    };
    let (resumed, whole) = (row("o"), row("fresh"));
    assert_eq!(resumed.steps, Some(6));
    let history = fs::read_to_string(point.join("history.csv")).unwrap();
    assert_eq!(history.lines().count(), 1 + 6, "{history}");
    // The same six steps; each solve stops at the recipe's relative residual 1e-9 (solver.options
    // is cleared; 1e-8 on q, as in verify rigid-cylinder), and six steps add up at most.
    let (q1, q2) = (resumed.darcy_flux.unwrap(), whole.darcy_flux.unwrap());
    assert!((q1 - q2).abs() <= 6e-8 * q2.abs(), "{q1} vs {q2}");
    // The row counts the whole run, both parts: its iterations are the history's, its wall time
    // more than the continuation's alone.
    let its: u64 = history
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(9).unwrap().parse::<u64>().unwrap())
        .sum();
    assert_eq!(resumed.ksp_iterations, Some(its));
    let summary: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(point.join("summary.json")).unwrap()).unwrap();
    assert!(resumed.wall_seconds.unwrap() > summary["wall_seconds"].as_f64().unwrap());
    // A rerun with every point finished runs nothing and reads the rows again from the points'
    // summaries: a row edited by hand comes back as the run wrote it.
    let results = d.join("o/results.csv");
    let text = fs::read_to_string(&results).unwrap();
    let edited = text.replace(&format!(",{its},"), ",1,");
    assert_ne!(edited, text);
    fs::write(&results, edited).unwrap();
    let o = softbed(&["sweep", "six.toml", "--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.starts_with("0 points run, 1 already done"), "{out}");
    assert_eq!(row("o").ksp_iterations, Some(its));
}

#[test]
fn a_soft_point_at_the_beta_of_another_is_taken_from_it() {
    // The soft 8 x 9 bed at 10 cells per D over G, Delta P in {1, 2} to G t / mu = 3: (G 2, dP 2)
    // poses (G 1, dP 1)'s problem at twice the speed. Run in full, the two agree; by default the
    // second is taken from the first.
    let d = scratch("sweep-similar");
    let sweep = |reuse: bool| {
        format!(
            "scene = \"{}/configs/bed_8x9.toml\"\nshear_modulus = [1.0, 2.0]\npressure_drop = [1.0, 2.0]\n\
             reuse_similar = {reuse}\n\
             set = [\"lattice.cells_per_diameter=10\", \"output.vtk=false\", \"time.max_time=3 mu/G\", \
             \"solver.options=\"]\n",
            repo().display()
        )
    };
    fs::write(d.join("all.toml"), sweep(false)).unwrap();
    fs::write(d.join("once.toml"), sweep(true)).unwrap();
    let rows = |dir: &str| {
        let rows = softbed::outputs::read_results(&d.join(dir).join("results.csv")).unwrap();
        assert_eq!(rows.len(), 4);
        rows
    };
    let at = |rows: &[softbed::outputs::ResultRow], g: f64, dp: f64| {
        rows.iter()
            .find(|r| r.shear_modulus == g && r.pressure_drop == dp)
            .unwrap()
            .clone()
    };
    let o = softbed(&["sweep", "all.toml", "--out", "all", "--jobs", "2"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let all = rows("all");
    let (one, two) = (at(&all, 1.0, 1.0), at(&all, 2.0, 2.0));
    // The same steps; each solve stops at relative residual 1e-9 (1e-8 on q, as in the resume
    // test), and the steps add up at most.
    assert_eq!(one.steps, two.steps);
    let steps = one.steps.unwrap() as f64;
    let (k1, k2) = (one.permeability.unwrap(), two.permeability.unwrap());
    assert!((k1 - k2).abs() <= steps * 1e-8 * k1, "{k1} vs {k2}");
    // The same shapes: the surface's stretch agrees as closely.
    let (s1, s2) = (
        one.min_surface_stretch.unwrap(),
        two.min_surface_stretch.unwrap(),
    );
    assert!((s1 - s2).abs() <= steps * 1e-8 * s1, "{s1} vs {s2}");
    assert!(all.iter().all(|r| r.taken_from.is_none()));
    let figure: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("all/figure2.json")).unwrap()).unwrap();
    assert_eq!(figure["collapse"]["groups"].as_array().unwrap().len(), 1);
    // The point whose surface is compressed the most is drawn.
    let least = all
        .iter()
        .filter_map(|r| r.min_surface_stretch)
        .fold(f64::INFINITY, f64::min);
    let most = &figure["most_deformed"];
    assert_eq!(most["min_surface_stretch"].as_f64(), Some(least));
    assert!(d.join("all/fields_most_deformed.png").is_file());

    let o = softbed(&["sweep", "once.toml", "--out", "once", "--jobs", "2"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.starts_with("3 points run, 0 already done, 0 failed, 1 taken from their twins"),
        "{out}"
    );
    assert!(out.contains("collapse: exact without inertia"), "{out}");
    let once = rows("once");
    let (first, taken) = (at(&once, 1.0, 1.0), at(&once, 2.0, 2.0));
    assert_eq!(taken.taken_from.as_deref(), Some("G1_dP1_seed-"));
    assert_eq!(taken.darcy_flux, first.darcy_flux.map(|q| 2.0 * q));
    assert_eq!(
        (taken.permeability, taken.steps),
        (first.permeability, first.steps)
    );
    assert_eq!(taken.sim_time, first.sim_time.map(|t| t / 2.0));
    assert_eq!(taken.min_surface_stretch, first.min_surface_stretch);
    assert!(!d.join("once/points/G2_dP2_seed-").exists(), "not run");
    // A rerun runs nothing and takes the twin again.
    let o = softbed(&["sweep", "once.toml", "--out", "once"], &d);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.starts_with("0 points run, 3 already done, 0 failed, 1 taken"),
        "{out}"
    );
    assert_eq!(rows("once").len(), 4);
    // The same folder swept with every point run: the taken point is run now, and its row is its
    // own.
    let o = softbed(&["sweep", "all.toml", "--out", "once"], &d);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.starts_with("1 points run, 3 already done, 0 failed, 0 taken"),
        "{out}"
    );
    let own = at(&rows("once"), 2.0, 2.0);
    assert!(own.taken_from.is_none() && own.wall_seconds.is_some());
}

#[test]
fn a_stopped_sweep_keeps_its_running_points_checkpoints_and_continues_them() {
    // A tethered point of the 8 x 9 bed at 10 cells per D, SIGTERM to the sweep alone (as a
    // batch system or `kill` sends it) once the point has taken a few steps.
    let d = scratch("sweep-signal");
    let sweep = |max_steps: usize, settled: &str| {
        format!(
            "scene = \"{}/configs/bed_8x9.toml\"\nshear_modulus = [1.0]\npressure_drop = [1.0]\n\
             set = [\"lattice.cells_per_diameter=10\", \"output.vtk=false\", \
             \"time.max_time=1000 mu/G\", \"time.max_steps={max_steps}\", \"solver.options=\", \
             \"time.dt_max_settled={settled} mu/G\", \
             \"solid.band=\\\"reference-map\\\"\", \"solid.core_radius_fraction=0\", \
             \"solid.tether_stiffness=\\\"100 G/D^2\\\"\"]\n",
            repo().display()
        )
    };
    fs::write(d.join("long.toml"), sweep(100000, "1")).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
        .args(["sweep", "long.toml", "--out", "o"])
        .current_dir(&d)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let point = d.join("o/points/G1_dP1_seed-");
    let history = point.join("history.csv");
    let steps = |path: &std::path::Path| fs::read_to_string(path).map_or(0, |t| t.lines().count());
    let start = std::time::Instant::now();
    while steps(&history) < 3 {
        assert!(start.elapsed().as_secs() < 120, "no steps taken");
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on the child's id, not yet reaped.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("G 1 dP 1: stopped, its checkpoint kept for the next sweep"),
        "{err}"
    );
    assert!(err.contains("1 stopped in their runs"), "{err}");
    // The point stopped after its step in progress, with its checkpoint and history of it; it is
    // not recorded as failed.
    let taken = fs::read_to_string(&history).unwrap();
    let last = taken
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    assert!(point.join("checkpoint.json").is_file());
    let rows = softbed::outputs::read_results(&d.join("o/results.csv")).unwrap();
    assert!(rows.iter().all(|r| !r.failed() && r.steps.is_none()));
    // The same sweep again continues from there, with the sweep's time limits and dt bounds.
    let more = sweep(last.parse::<usize>().unwrap() + 2, "2");
    fs::write(d.join("long.toml"), more).unwrap();
    let o = softbed(&["sweep", "long.toml", "--out", "o"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("continuing from its checkpoint at step {last}")),
        "{}",
        stderr(&o)
    );
    let ran = fs::read_to_string(point.join("scene.toml")).unwrap();
    assert!(ran.contains("dt_max_settled = \"2 mu/G\""), "{ran}");
}

#[test]
fn every_shipped_scene_and_sweep_loads() {
    // Each sweep file validates every point's scene; every other configs/*.toml is a scene.
    let mut sweeps = 0;
    for entry in fs::read_dir(repo().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("sweep_") {
            let s = softbed::sweep::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            // The paper's 6 x 6 (for two seeds with tethers), its G = 1 and G = 50 rows up to
            // Delta P = 10, its G = 0.5 and G = 50 rows (the softest tether), or seven values of
            // beta at G = 1 with small cores, or the G = 1 and G = 50 rows up to beta = 10 (sizes).
            let expected = match name.as_str() {
                "sweep_8x9_g1_g50.toml" => 10,
                "sweep_8x9_34_core02.toml" => 7,
                "sweep_8x9_34_tether100.toml" => 72,
                "sweep_8x9_34_tether1.toml" => 12,
                "sweep_sizes_8x9.toml"
                | "sweep_sizes_16x18.toml"
                | "sweep_sizes_32x36.toml"
                | "sweep_8x9_gap005.toml" => 5,
                _ => 36,
            };
            assert_eq!(softbed::sweep::points(&s.spec).len(), expected, "{name}");
            sweeps += 1;
        } else {
            softbed::scene::load(Some(&path), &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
    assert_eq!(sweeps, 14);
}

#[test]
fn under_continuation_a_point_waits_for_its_predecessor_and_starts_from_its_steady_state() {
    // Two tethered points of the 8 x 9 bed at 10 cells per D in one chain (G = 1, Delta P = 0.5
    // then 1), two jobs: the second waits for the first to end steady and starts from its state.
    let d = scratch("sweep-continuation");
    let sweep = format!(
        "scene = \"{}/configs/bed_8x9.toml\"\nshear_modulus = [1.0]\npressure_drop = [0.5, 1.0]\n\
         continuation = true\n\
         set = [\"lattice.cells_per_diameter=10\", \"output.vtk=false\", \
         \"time.max_time=1000 mu/G\", \"solver.options=\", \"time.dt_max_settled=1 mu/G\", \
         \"solid.band=\\\"reference-map\\\"\", \"solid.core_radius_fraction=0\", \
         \"solid.tether_stiffness=\\\"100 G/D^2\\\"\"]\n",
        repo().display()
    );
    fs::write(d.join("s.toml"), sweep).unwrap();
    let o = softbed(&["sweep", "s.toml", "--out", "o", "--jobs", "2"], &d);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let started = err
        .find("G 1 dP 1: starting from the steady state in o/points/G1_dP0.5_seed-")
        .unwrap_or_else(|| panic!("{err}"));
    let first_done = err
        .find("[1/2] G 1 dP 0.5")
        .unwrap_or_else(|| panic!("{err}"));
    assert!(first_done < started, "{err}");
    let rows = softbed::outputs::read_results(&d.join("o/results.csv")).unwrap();
    assert!(rows.iter().all(|r| r.status == "ok"), "{rows:?}");
    // The second point's first step holds the first's strain: its elastic energy is the first's
    // at its end, not the nearly unstrained solid of a start from rest.
    let energy = |dir: &str, row: usize| -> f64 {
        let text = fs::read_to_string(d.join("o/points").join(dir).join("history.csv")).unwrap();
        let header = text.lines().next().unwrap();
        let col = header
            .split(',')
            .position(|c| c == "elastic_energy")
            .unwrap();
        let line = if row == 0 {
            text.lines().nth(1).unwrap()
        } else {
            text.lines().last().unwrap()
        };
        line.split(',').nth(col).unwrap().parse().unwrap()
    };
    let (end_first, start_second) = (energy("G1_dP0.5_seed-", 1), energy("G1_dP1_seed-", 0));
    assert!(
        start_second > 0.9 * end_first,
        "{start_second} against {end_first}"
    );
}

#[test]
fn two_sweeps_are_put_side_by_side_point_by_point() {
    // The rigid bed of configs/quick.toml at 14 and 20 cells per D over Delta P = 1, 2; the
    // second also at 3, which the first lacks.
    let d = scratch("sweep-compare");
    let sweep = |cells: usize, drops: &str| {
        format!(
            "scene = \"{}/configs/quick.toml\"\nshear_modulus = [1.0]\npressure_drop = [{drops}]\n\
             set = [\"lattice.cells_per_diameter={cells}\"]\n",
            repo().display()
        )
    };
    fs::write(d.join("coarse.toml"), sweep(14, "1.0, 2.0")).unwrap();
    fs::write(d.join("fine.toml"), sweep(20, "1.0, 2.0, 3.0")).unwrap();
    for name in ["coarse", "fine"] {
        let o = softbed(&["sweep", &format!("{name}.toml"), "--out", name], &d);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = softbed(&["analyze", "coarse", "fine", "--out", "both"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.contains("compared coarse, fine: both/compare.csv"),
        "{out}"
    );
    assert!(
        out.contains("G 1 Delta P 3: not finished in coarse"),
        "{out}"
    );
    let c: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("both/compare.json")).unwrap()).unwrap();
    let shared = c["shared"].as_array().unwrap();
    assert_eq!(shared.len(), 2, "{c}");
    // A rigid bed's k / K_t is the same at every Delta P, so the two points differ alike.
    let diff = |n: usize| shared[n]["largest_difference"].as_f64().unwrap();
    assert!(diff(0) > 1e-4 && (diff(0) - diff(1)).abs() < 1e-7, "{c}");
    assert!(d.join("both/compare_k.png").is_file());
    // A folder that is not a sweep's is refused, naming it.
    let o = softbed(&["analyze", "coarse", "nowhere", "--out", "both"], &d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("nowhere: not a sweep folder"),
        "{}",
        stderr(&o)
    );
}
