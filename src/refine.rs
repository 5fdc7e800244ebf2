//! A grid study: one scene run at several resolutions, to tell what the grid does from what the
//! physics does. For each resolution it reports how the run ended (steady, out of time, or stopped
//! and why), at what G t / mu, k, and when the solid's surface first passed the creasing stretch
//! (0.65, src/analysis/surface.rs); over the resolutions, the observed order of k and of those
//! times. A stop is the physics' only if its time converges as the grid is refined: the
//! differences between successive resolutions shrink (an order above 0).
//!
//! The resolution is counted in cells per diameter of the smallest cylinder: a lattice scene sets
//! `lattice.cells_per_diameter`, a scene of cylinders on a domain scales `domain.cells_x` and
//! `cells_y` together (each must come out whole).

use crate::analysis::surface::CREASE_STRETCH;
use crate::error::{Error, Result};
use crate::outputs::{self, Summary};
use crate::scene::{self, Scene};
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;

/// What a study runs: a scene file, its overrides, the resolutions.
pub struct Study {
    pub scene: PathBuf,
    pub set: Vec<String>,
    pub cells_per_diameter: Vec<usize>,
    pub out: PathBuf,
}

/// One resolution's run.
#[derive(Debug, Clone, Serialize)]
pub struct Level {
    pub cells_per_diameter: usize,
    pub cells_x: usize,
    pub cells_y: usize,
    /// "steady", "max_time", "max_steps", "solved" (a rigid scene's one solve) or "stopped".
    pub end: String,
    /// Why a stopped run stopped (its error line); empty otherwise.
    pub reason: String,
    pub steps: usize,
    /// G t / mu at the end (t for a rigid scene: 0).
    pub end_time: f64,
    /// k where the run ended by itself (steady, or at its time limit); None where it stopped.
    pub permeability: Option<f64>,
    /// G t / mu of the first step whose surface was compressed below the creasing stretch.
    pub crease_onset: Option<f64>,
    pub min_surface_stretch: Option<f64>,
    pub wall_seconds: f64,
}

/// The observed order p of a quantity f(h) from three resolutions refined by the same ratio r:
/// (f1 - f2) / (f2 - f3) = r^p. None where the ratios differ or the differences do not keep their
/// sign (no monotone convergence to read an order from).
pub fn observed_order(points: &[(usize, f64)]) -> Option<f64> {
    let [(n1, f1), (n2, f2), (n3, f3)] = points else {
        return None;
    };
    let (r1, r2) = (*n2 as f64 / *n1 as f64, *n3 as f64 / *n2 as f64);
    if (r1 - r2).abs() > 1e-9 * r1 || r1 <= 1.0 {
        return None;
    }
    let (d1, d2) = (f1 - f2, f2 - f3);
    (d1 * d2 > 0.0).then(|| (d1 / d2).ln() / r1.ln())
}

/// The `--set` overrides that put `scene` at `cpd` cells per diameter of its smallest cylinder.
pub fn resolution_sets(scene: &Scene, cpd: usize) -> Result<Vec<String>> {
    if scene.lattice.is_some() {
        return Ok(vec![format!("lattice.cells_per_diameter={cpd}")]);
    }
    let d = &scene.domain;
    let diameter = scene
        .cylinders
        .iter()
        .map(|c| 2.0 * c.radius)
        .fold(f64::INFINITY, f64::min);
    if !diameter.is_finite() {
        return Err(Error::Usage(
            "refine: the scene has no cylinder and no [lattice]: its resolution is counted in \
             cells per cylinder diameter"
                .into(),
        ));
    }
    let now = diameter * d.cells_x as f64 / d.length;
    let scaled = |cells: usize, key: &str| {
        let n = cells as f64 * cpd as f64 / now;
        if (n - n.round()).abs() > 1e-6 || n.round() < 4.0 {
            return Err(Error::Usage(format!(
                "refine --cells-per-diameter {cpd}: domain.{key} = {cells} at {now:.4} cells per D \
                 gives {n:.3} cells, not a whole number of at least 4; take resolutions that scale \
                 the scene's grid by whole numbers of cells"
            )));
        }
        Ok(n.round() as usize)
    };
    Ok(vec![
        format!("domain.cells_x={}", scaled(d.cells_x, "cells_x")?),
        format!("domain.cells_y={}", scaled(d.cells_y, "cells_y")?),
    ])
}

/// One resolution of a study: its cells per D, the study's overrides with the resolution's, and the
/// scene they load.
struct Resolution {
    cpd: usize,
    set: Vec<String>,
    scene: Scene,
}

/// Checks the study's input as `run` does before computing: the scene, the resolutions.
pub fn check(study: &Study) -> Result<()> {
    resolutions(study).map(|_| ())
}

/// The scene at each of the study's resolutions, each loaded and checked.
fn resolutions(study: &Study) -> Result<Vec<Resolution>> {
    let loaded = scene::load(Some(&study.scene), &study.set)?;
    if study.cells_per_diameter.is_empty() {
        return Err(Error::Usage(
            "refine --cells-per-diameter: give at least one resolution".into(),
        ));
    }
    let mut sorted = study.cells_per_diameter.clone();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted != study.cells_per_diameter {
        return Err(Error::Usage(format!(
            "refine --cells-per-diameter {:?}: give each resolution once, coarsest first",
            study.cells_per_diameter
        )));
    }
    study
        .cells_per_diameter
        .iter()
        .map(|&cpd| {
            let mut set = study.set.clone();
            set.extend(resolution_sets(&loaded.scene, cpd)?);
            let scene = scene::load(Some(&study.scene), &set)?.scene;
            Ok(Resolution { cpd, set, scene })
        })
        .collect()
}

/// Runs the scene at each resolution, coarsest first, each into OUT/cpdN, and writes
/// OUT/refine.md, refine.csv and refine.json.
pub fn run(study: &Study) -> Result<Vec<Level>> {
    let resolutions = resolutions(study)?;
    std::fs::create_dir_all(&study.out).map_err(|e| Error::io(&study.out, e))?;
    let mut levels = Vec::new();
    for r in resolutions {
        let dir = study.out.join(format!("cpd{}", r.cpd));
        let (seconds, error) = run_level(&study.scene, &r.set, &dir, r.cpd)?;
        levels.push(level(&r.scene, r.cpd, &dir, seconds, error)?);
        write_reports(study, &levels)?;
    }
    Ok(levels)
}

/// Runs `softbed run` into `dir`, its progress lines passed on with the resolution in front;
/// the wall seconds and the run's error line, if it failed.
fn run_level(
    scene: &Path,
    set: &[String],
    dir: &Path,
    cpd: usize,
) -> Result<(f64, Option<String>)> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let log = dir.join("run.log");
    let stdout = std::fs::File::create(&log).map_err(|e| Error::io(&log, e))?;
    let mut cmd = crate::bench::softbed_run(None, scene, set, dir)?;
    cmd.stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped());
    eprintln!("refine: {cpd} cells per D into {}", dir.display());
    let started = std::time::Instant::now();
    let mut child = cmd.spawn().map_err(|e| Error::io("softbed run", e))?;
    let mut error = None;
    if let Some(err) = child.stderr.take() {
        for line in BufReader::new(err).lines().map_while(|l| l.ok()) {
            eprintln!("[{cpd} c/D] {line}");
            if let Some(e) = line.strip_prefix("error: ") {
                error = Some(e.to_string());
            }
        }
    }
    let status = child.wait().map_err(|e| Error::io("softbed run", e))?;
    let seconds = started.elapsed().as_secs_f64();
    Ok((
        seconds,
        (!status.success()).then(|| error.unwrap_or_else(|| format!("{status}"))),
    ))
}

/// The level of a finished run, from its summary.json where it ended by itself and its
/// history.csv (a soft run's steps) in any case.
fn level(
    scene: &Scene,
    cpd: usize,
    dir: &Path,
    seconds: f64,
    error: Option<String>,
) -> Result<Level> {
    let relax = scene
        .solid
        .constitutive()
        .map_or(0.0, |c| c.shear_modulus() / scene.fluid.viscosity);
    let history_file = dir.join("history.csv");
    let history = if history_file.is_file() {
        outputs::read_history(&history_file)?
    } else {
        Vec::new()
    };
    let summary: Option<Summary> = match error {
        None => Some(outputs::read_summary(dir)?),
        Some(_) => None,
    };
    let soft = summary.as_ref().and_then(|s| s.soft.as_ref());
    let end = match (&summary, soft) {
        (None, _) => "stopped".to_string(),
        (Some(_), None) => "solved".to_string(),
        (Some(_), Some(s)) => s.stopped_by.name(),
    };
    let crease_onset = history
        .iter()
        .find(|r| r.min_surface_stretch.is_some_and(|s| s < CREASE_STRETCH))
        .map(|r| r.t * relax);
    let last = history.last();
    Ok(Level {
        cells_per_diameter: cpd,
        cells_x: scene.domain.cells_x,
        cells_y: scene.domain.cells_y,
        end,
        reason: error.unwrap_or_default(),
        steps: last.map_or(0, |r| r.step),
        end_time: last.map_or(0.0, |r| r.t * relax),
        permeability: summary.as_ref().map(|s| s.permeability),
        crease_onset,
        min_surface_stretch: last.and_then(|r| r.min_surface_stretch),
        wall_seconds: seconds,
    })
}

/// What the levels say, one line per quantity: its values, the differences between successive
/// resolutions and the observed order of the three finest.
pub fn findings(levels: &[Level]) -> Vec<String> {
    let series = |name: &str, pick: &dyn Fn(&Level) -> Option<f64>| -> Option<String> {
        let points: Vec<(usize, f64)> = levels
            .iter()
            .filter_map(|l| pick(l).map(|v| (l.cells_per_diameter, v)))
            .collect();
        if points.is_empty() {
            return None;
        }
        let values: Vec<String> = points
            .iter()
            .map(|(n, v)| format!("{v:.5e} ({n})"))
            .collect();
        let diffs: Vec<String> = points
            .windows(2)
            .map(|w| format!("{:.3e}", w[1].1 - w[0].1))
            .collect();
        let order = match points.len() {
            n if n >= 3 => match observed_order(&points[n - 3..]) {
                Some(p) if p > 0.0 => format!("observed order {p:.2}: converging"),
                Some(p) => format!("observed order {p:.2}: the differences grow, not converging"),
                None => "the differences change sign or the ratio varies: no order".into(),
            },
            _ => "fewer than three resolutions: no order".into(),
        };
        Some(format!(
            "{name}: {} (cells per D); differences {}; {order}",
            values.join(", "),
            if diffs.is_empty() {
                "-".into()
            } else {
                diffs.join(", ")
            }
        ))
    };
    let stopped = |l: &Level| (l.end == "stopped").then_some(l.end_time);
    [
        series("k", &|l| l.permeability),
        series(
            "G t / mu of the first surface below the creasing stretch",
            &|l| l.crease_onset,
        ),
        series("G t / mu of the stop", &stopped),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The levels as a Markdown table and the findings below it.
pub fn markdown(study: &Study, levels: &[Level]) -> String {
    let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or("-".to_string(), f);
    let mut s = format!(
        "# Grid study of {}\n\n`softbed refine {}{} --cells-per-diameter {}`, softbed {}.\n\n\
         | cells per D | cells | end | steps | G t / mu at the end | k | G t / mu of the crease onset | surface stretch at the end | wall s |\n\
         |---:|---|---|---:|---:|---:|---:|---:|---:|\n",
        study.scene.display(),
        study.scene.display(),
        study
            .set
            .iter()
            .map(|s| format!(" --set '{s}'"))
            .collect::<String>(),
        study
            .cells_per_diameter
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(","),
        crate::version()
    );
    for l in levels {
        let end = if l.reason.is_empty() {
            l.end.clone()
        } else {
            format!("stopped: {}", l.reason.replace('|', "/"))
        };
        s.push_str(&format!(
            "| {} | {} x {} | {end} | {} | {:.4} | {} | {} | {} | {:.1} |\n",
            l.cells_per_diameter,
            l.cells_x,
            l.cells_y,
            l.steps,
            l.end_time,
            opt(l.permeability, &|k| format!("{k:.6e}")),
            opt(l.crease_onset, &|t| format!("{t:.4}")),
            opt(l.min_surface_stretch, &|x| format!("{x:.3}")),
            l.wall_seconds
        ));
    }
    s.push('\n');
    for f in findings(levels) {
        s.push_str(&format!("- {f}\n"));
    }
    s
}

fn write_reports(study: &Study, levels: &[Level]) -> Result<()> {
    crate::io::write_atomic(
        &study.out.join("refine.md"),
        markdown(study, levels).as_bytes(),
    )?;
    let csv = study.out.join("refine.csv");
    crate::io::write_atomic(&csv, &crate::io::csv_bytes(levels, None, &csv)?)?;
    crate::io::write_json(&study.out.join("refine.json"), &levels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn the_observed_order_of_a_second_order_quantity_is_two() {
        // f(h) = 1 + 3 h^2 at h = 1/17, 1/34, 1/68.
        let f = |n: usize| 1.0 + 3.0 / (n * n) as f64;
        let points = [(17, f(17)), (34, f(34)), (68, f(68))];
        assert_relative_eq!(observed_order(&points).unwrap(), 2.0, epsilon = 1e-9);
        // Differences that grow as the grid is refined: a negative order.
        let growing = [(17, 0.71), (34, 0.82), (68, 1.04)];
        assert!(observed_order(&growing).unwrap() < 0.0);
        // No order across a change of sign, or from unequal ratios.
        assert!(observed_order(&[(17, 1.0), (34, 2.0), (68, 1.5)]).is_none());
        assert!(observed_order(&[(17, 1.0), (34, 2.0), (102, 2.5)]).is_none());
    }

    #[test]
    fn resolutions_scale_the_grid_of_a_scene_of_cylinders_by_whole_cells() {
        let text = "[domain]\nlength = 1.0\nheight = 1.0\ncells_x = 68\ncells_y = 68\n\
                    [[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.25\n";
        let scene = scene::parse(text, None, &[]).unwrap().scene;
        assert_eq!(
            resolution_sets(&scene, 68).unwrap(),
            ["domain.cells_x=136", "domain.cells_y=136"]
        );
        assert_eq!(
            resolution_sets(&scene, 17).unwrap(),
            ["domain.cells_x=34", "domain.cells_y=34"]
        );
        // 51 cells across the unit length are 25.5 per D: 20 per D would be 40 x 53.3 cells.
        let uneven = scene::parse(text, None, &["domain.cells_x=51".into()])
            .unwrap()
            .scene;
        let e = resolution_sets(&uneven, 20).unwrap_err().to_string();
        assert!(
            e.contains("--cells-per-diameter 20") && e.contains("domain.cells_y"),
            "{e}"
        );
        let empty = scene::parse("[domain]\ncells_x = 8\ncells_y = 8\n", None, &[])
            .unwrap()
            .scene;
        assert!(resolution_sets(&empty, 17).is_err());
    }
}
