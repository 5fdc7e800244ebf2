//! `softbed bench soft`: the soft scenes of the speed goal, each run to its end (a true steady
//! state, or a bed point at a stated G t / mu) as a whole `softbed run` process, side by side with
//! one steady solve of the same scene made rigid in the same bench. The ratio says how many rigid
//! solves a soft answer costs; the table gives wall time per step and per solve, and steps to the
//! end.

use super::{cell, softbed_run, Finished};
use crate::error::{Error, Result};
use crate::io;
use std::path::{Path, PathBuf};

const SOFT_CYLINDER: &str = include_str!("../../configs/soft_cylinder.toml");
const BED_8X9: &str = include_str!("../../configs/bed_8x9.toml");

/// The goal for one bed point at the paper's 68 cells per D on this 2-core machine (issue text:
/// "well under two minutes").
pub const BED_POINT_GOAL_SECONDS: f64 = 120.0;

/// The goals for the cylinder held by a tether (kappa D^2 / G = 100) at 34 cells per D, to a true
/// steady state on one core: beta = 10 under 30 s, beta = 100 under 2 minutes (issue text).
pub const TETHERED_GOAL_SECONDS: [(f64, f64); 2] = [(10.0, 30.0), (100.0, 120.0)];

pub struct SoftOptions {
    /// Rank counts for the bed point at 68 cells per D (and its rigid twin); the other cases run
    /// on one.
    pub ranks: Vec<usize>,
    /// The MPI launcher and its own arguments, for the runs on more than one rank.
    pub launcher: Vec<String>,
    /// Small grids and short runs (the cylinder at 17 and 34 cells per D, the beds at 17 to G t /
    /// mu = 10 and 4), to check the bench itself.
    pub quick: bool,
    pub out: PathBuf,
}

/// One scene of the bench: a shipped scene with overrides, run soft and rigid.
struct Case {
    name: String,
    scene: &'static str,
    file: &'static str,
    sets: Vec<String>,
    /// The overrides that make the same scene rigid (one steady solve).
    rigid: Vec<String>,
    ranks: Vec<usize>,
    /// Whether the run is to a true steady state (else a bed point at its `time.max_time`).
    to_steady: bool,
    /// The wall time goal of the case, if it has one (to its end; to a true steady state where
    /// `to_steady`).
    goal_seconds: Option<f64>,
}

fn cases(opts: &SoftOptions) -> Vec<Case> {
    // Cells across the cylinder's channel (two diameters), and the beds' cells per D.
    let (cyl, cyl_fine, bed, bed_fine) = if opts.quick {
        (34, 68, 17, 17)
    } else {
        (68, 136, 34, 68)
    };
    // The quick beds stop early: they check the bench, not the bed.
    let (bed_end, point_end) = if opts.quick { (10, 4) } else { (800, 40) };
    let common = || {
        vec![
            "output.vtk=false".to_string(),
            "time.checkpoint_every=0".into(),
        ]
    };
    let cylinder = |cells: usize| {
        let mut sets = common();
        sets.push(format!("domain.cells_x={cells}"));
        sets.push(format!("domain.cells_y={cells}"));
        sets
    };
    let with = |mut a: Vec<String>, b: &[&str]| {
        a.extend(b.iter().map(|s| s.to_string()));
        a
    };
    let rigid_bed = [
        "solid.model=\"rigid\"",
        "solver.options_file=\"bed_schur.opts\"",
    ];
    let bed_sets = |cpd: usize| with(common(), &[&format!("lattice.cells_per_diameter={cpd}")]);
    let cylinder_case = |cells: usize| Case {
        name: format!(
            "anchored cylinder, {} cells/D, beta 1, to steady",
            cells / 2
        ),
        scene: SOFT_CYLINDER,
        file: "soft_cylinder.toml",
        sets: cylinder(cells),
        rigid: with(cylinder(cells), &["solid.model=\"rigid\""]),
        ranks: vec![1],
        to_steady: true,
        goal_seconds: None,
    };
    // The cylinder held by a tether alone, carried by the reference map (docs/soft_solids.md).
    let tethered_case = |(beta, goal): (f64, f64)| Case {
        name: format!(
            "tethered cylinder, {} cells/D, beta {beta}, to steady",
            cyl / 2
        ),
        scene: SOFT_CYLINDER,
        file: "soft_cylinder.toml",
        sets: with(
            cylinder(cyl),
            &[
                "solid.band=\"reference-map\"",
                "solid.core_radius_fraction=0",
                "solid.tether_stiffness=\"100 G/D^2\"",
                "time.max_time=2000",
                "time.dt_max_settled=\"4 mu/G\"",
                &format!("drive.pressure_drop={beta}"),
            ],
        ),
        rigid: with(cylinder(cyl), &["solid.model=\"rigid\""]),
        ranks: vec![1],
        to_steady: true,
        goal_seconds: Some(goal),
    };
    let mut cases = vec![
        cylinder_case(cyl),
        cylinder_case(cyl_fine),
        Case {
            name: format!(
                "bed 8 x 9, {bed} cells/D, G 1, Delta P 5, to steady (by G t / mu = {bed_end})"
            ),
            scene: BED_8X9,
            file: "bed_8x9.toml",
            sets: with(
                bed_sets(bed),
                &[
                    "time.shape_cfl=0.25",
                    &format!("time.max_time=\"{bed_end} mu/G\""),
                ],
            ),
            rigid: with(bed_sets(bed), &rigid_bed),
            ranks: vec![1],
            to_steady: true,
            goal_seconds: None,
        },
        Case {
            name: format!(
                "bed 8 x 9, {bed_fine} cells/D, G 1, Delta P 5, point at G t / mu = {point_end}"
            ),
            scene: BED_8X9,
            file: "bed_8x9.toml",
            sets: with(
                bed_sets(bed_fine),
                &[&format!("time.max_time=\"{point_end} mu/G\"")],
            ),
            rigid: with(bed_sets(bed_fine), &rigid_bed),
            ranks: opts.ranks.clone(),
            to_steady: false,
            goal_seconds: (!opts.quick).then_some(BED_POINT_GOAL_SECONDS),
        },
    ];
    if !opts.quick {
        cases.extend(TETHERED_GOAL_SECONDS.map(tethered_case));
    }
    cases
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SoftRow {
    pub case: String,
    pub ranks: usize,
    pub unknowns: usize,
    /// Whether the case is run to a true steady state (else to its stated G t / mu).
    pub to_steady: bool,
    /// The case's wall time goal, if it has one.
    pub goal_seconds: Option<f64>,
    pub steady: Option<bool>,
    pub stopped_by: Option<String>,
    pub steps: Option<usize>,
    /// G t / mu at the end.
    pub relaxation_times: Option<f64>,
    pub process_seconds: f64,
    pub seconds_per_step: Option<f64>,
    /// KSPSolve seconds per step (one solve per step).
    pub solve_seconds_per_step: Option<f64>,
    pub iterations_per_solve: Option<f64>,
    pub permeability: Option<f64>,
    /// The same scene made rigid: one steady solve, whole process.
    pub rigid_seconds: Option<f64>,
    pub rigid_permeability: Option<f64>,
    pub status: String,
}

/// `softbed run` of `scene` with `sets` into `dir`, on `ranks` (through the launcher above one).
fn run(
    opts: &SoftOptions,
    scene: &Path,
    sets: &[String],
    ranks: usize,
    dir: &Path,
) -> Result<Finished> {
    let launcher = (ranks > 1).then_some((opts.launcher.as_slice(), ranks));
    Finished::run(&mut softbed_run(launcher, scene, sets, dir)?, dir)
}

/// Runs every case, rigid and soft, on each of its rank counts.
pub fn soft(opts: &SoftOptions) -> Result<Vec<SoftRow>> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut rows = Vec::new();
    for (k, case) in cases(opts).iter().enumerate() {
        let scene = opts.out.join(case.file);
        io::write_atomic(&scene, case.scene.as_bytes())?;
        for &p in &case.ranks {
            eprintln!("{} on {p} rank(s): rigid ...", case.name);
            let rigid = run(
                opts,
                &scene,
                &case.rigid,
                p,
                &opts.out.join(format!("case{k}-n{p}-rigid")),
            )?;
            eprintln!("{} on {p} rank(s): soft ...", case.name);
            let done = run(
                opts,
                &scene,
                &case.sets,
                p,
                &opts.out.join(format!("case{k}-n{p}")),
            )?;
            let s = done.summary.as_ref();
            let soft = s.and_then(|s| s.soft.as_ref());
            let steps = soft.map(|f| f.steps);
            let per_step = |v: Option<f64>| Some(v? / steps.filter(|&n| n > 0)? as f64);
            let relaxation_times = s
                .zip(soft)
                .map(|(s, f)| f.sim_time * f.shear_modulus / s.viscosity);
            rows.push(SoftRow {
                case: case.name.clone(),
                ranks: p,
                unknowns: s.map_or(0, |s| s.unknowns),
                to_steady: case.to_steady,
                goal_seconds: case.goal_seconds,
                steady: soft.map(|f| f.steady),
                stopped_by: soft.map(|f| f.stopped_by.name()),
                steps,
                relaxation_times,
                process_seconds: done.seconds,
                seconds_per_step: per_step(Some(done.seconds)),
                solve_seconds_per_step: per_step(soft.map(|f| f.step_timings.solve)),
                iterations_per_solve: per_step(soft.map(|f| f.total_ksp_iterations as f64)),
                permeability: s.map(|s| s.permeability),
                rigid_seconds: rigid.summary.is_some().then_some(rigid.seconds),
                rigid_permeability: rigid.summary.as_ref().map(|s| s.permeability),
                status: done.status("ok"),
            });
        }
    }
    Ok(rows)
}

/// The table, and the bed point at 68 cells per D against its goal.
pub fn report(rows: &[SoftRow], opts: &SoftOptions) -> String {
    let mut t = format!(
        "Each run is one `softbed run` process ({} -n P above one rank), its rigid twin \
         (the same scene with `solid.model = \"rigid\"`: one steady solve) run just before it.\n\n",
        opts.launcher.join(" ")
    );
    t.push_str("| case | ranks | unknowns | end | steps | G t / mu | process s | s per step | solve s per step | iterations per solve | k | rigid s | soft / rigid | rigid k | status |\n");
    t.push_str("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for r in rows {
        let end = match (r.steady, &r.stopped_by) {
            (Some(true), _) => "steady".to_string(),
            (Some(false), Some(by)) => format!("not steady ({by})"),
            _ => "-".into(),
        };
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.case,
            r.ranks,
            r.unknowns,
            end,
            cell(r.steps, |v| v.to_string()),
            cell(r.relaxation_times, |v| format!("{v:.1}")),
            r.process_seconds,
            cell(r.seconds_per_step, |v| format!("{v:.3}")),
            cell(r.solve_seconds_per_step, |v| format!("{v:.3}")),
            cell(r.iterations_per_solve, |v| format!("{v:.1}")),
            cell(r.permeability, |v| format!("{v:.5e}")),
            cell(r.rigid_seconds, |v| format!("{v:.1}")),
            cell(r.rigid_seconds, |v| format!("{:.1}", r.process_seconds / v)),
            cell(r.rigid_permeability, |v| format!("{v:.5e}")),
            r.status
        ));
    }
    let goals = goal_lines(rows);
    if !goals.is_empty() {
        t.push('\n');
        t.push_str(&goals);
    }
    t.push_str(
        "\nA case run to steady that ends `not steady` is a finding, not a bench failure: its row says where it stopped.\n",
    );
    t
}

/// One line per case with a goal: its fastest run that reached its end (a true steady state where
/// the case asks for one) against the goal, or why none did. A case's rows are adjacent (one per
/// rank count, `soft`).
fn goal_lines(rows: &[SoftRow]) -> String {
    let mut t = String::new();
    for runs in rows.chunk_by(|a, b| a.case == b.case) {
        let first = &runs[0];
        let Some(goal) = first.goal_seconds else {
            continue;
        };
        let reached = |r: &&SoftRow| r.status == "ok" && (!r.to_steady || r.steady == Some(true));
        let best = runs
            .iter()
            .filter(reached)
            .min_by(|a, b| a.process_seconds.total_cmp(&b.process_seconds));
        let verdict = match best {
            Some(b) => format!(
                "{:.1} s on {} rank(s), goal under {goal:.0} s: {}",
                b.process_seconds,
                b.ranks,
                if b.process_seconds < goal {
                    "met"
                } else {
                    "not met"
                }
            ),
            None if first.to_steady => {
                format!("did not end steady (its row), goal under {goal:.0} s: not met")
            }
            None => format!("did not reach its end (its row), goal under {goal:.0} s: not met"),
        };
        t.push_str(&format!("{}: {verdict}.\n", first.case));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(case: &str, ranks: usize, seconds: f64, steady: Option<bool>, status: &str) -> SoftRow {
        SoftRow {
            case: case.into(),
            ranks,
            unknowns: 1,
            to_steady: steady.is_some(),
            goal_seconds: Some(30.0),
            steady,
            stopped_by: None,
            steps: Some(1),
            relaxation_times: Some(1.0),
            process_seconds: seconds,
            seconds_per_step: None,
            solve_seconds_per_step: None,
            iterations_per_solve: None,
            permeability: None,
            rigid_seconds: None,
            rigid_permeability: None,
            status: status.into(),
        }
    }

    #[test]
    fn a_goal_is_met_only_by_a_run_that_reached_its_end_in_time() {
        let rows = [
            row("point", 1, 40.0, None, "ok"),
            row("point", 2, 25.0, None, "ok"),
            row("slow steady", 1, 31.0, Some(true), "ok"),
            row("unsteady", 1, 5.0, Some(false), "ok"),
            row("failed", 1, 5.0, Some(true), "error: the map inverted"),
        ];
        let t = goal_lines(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines,
            [
                "point: 25.0 s on 2 rank(s), goal under 30 s: met.",
                "slow steady: 31.0 s on 1 rank(s), goal under 30 s: not met.",
                "unsteady: did not end steady (its row), goal under 30 s: not met.",
                "failed: did not end steady (its row), goal under 30 s: not met.",
            ]
        );
    }
}
