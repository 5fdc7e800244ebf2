//! Sweeps as a user runs them: results.csv, resuming, bad input.

mod common;
use common::{repo, scratch, softbed, stderr};
use std::fs;

#[test]
fn rigid_bed_sweep_is_linear_and_resumes() {
    let d = scratch("sweep");
    let sweep = format!(
        "scene = \"{}/configs/quick.toml\"\nshear_modulus = [1.0, 2.0]\npressure_drop = [1.0, 2.0]\nset = [\"lattice.cells_per_diameter=14\"]\n",
        repo().display()
    );
    fs::write(d.join("s.toml"), sweep).unwrap();
    let o = softbed(&["sweep", "s.toml", "--out", "o", "--jobs", "2"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = fs::read_to_string(d.join("o/results.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert_eq!(header, softbed::sweep::COLUMNS);
    let col = |name: &str| header.split(',').position(|c| c == name).unwrap();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(rows.len(), 4);
    // Rigid cylinders: Darcy's law holds exactly, k is the same at every Delta P and G, to the
    // solver's relative tolerance (1e-9; 1e-8 allows a factor 10 from residual to k).
    let k: Vec<f64> = rows
        .iter()
        .map(|r| r[col("permeability")].parse().unwrap())
        .collect();
    for x in &k {
        assert!((x - k[0]).abs() <= 1e-8 * k[0], "{k:?}");
    }
    assert!(rows.iter().all(|r| r[col("status")] == "ok"));
    // Figure 2 and the collapse: beta = 1 is reached by (G 1, dP 1) and (G 2, dP 2); a rigid bed's
    // k / K_t is the same at both, to the solver tolerance.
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
    let c = &f["collapse"];
    assert_eq!(c["groups"].as_array().unwrap().len(), 1);
    assert!(c["max_spread"].as_f64().unwrap() <= 1e-8, "{c}");
    // Darcy's law at each G: q ~ Delta P^1 to the solver tolerance.
    for d in f["darcy"].as_array().unwrap() {
        let n = d["exponent"].as_f64().unwrap();
        assert!((n - 1.0).abs() <= 1e-8, "{d}");
    }
    // A rerun finds every point done and runs none.
    let again = softbed(&["sweep", "s.toml", "--out", "o"], &d);
    assert!(again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stdout).starts_with("0 points run, 4 already done"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    assert_eq!(fs::read_to_string(d.join("o/results.csv")).unwrap(), csv);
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
}
