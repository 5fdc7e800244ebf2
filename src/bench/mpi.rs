//! `softbed bench mpi`: the same bed runs on 1, 2, ... MPI ranks side by side (each a whole
//! `mpiexec -n P softbed run` process), the speed-up over one rank, memory per rank, PETSc's message
//! volume per Krylov iteration, and from them an estimate for the paper's largest bed on many ranks.

use super::{cell, softbed_run, Finished};
use crate::error::{Error, Result};
use crate::io;
use std::path::{Path, PathBuf};

const BED_8X9: &str = include_str!("../../configs/bed_8x9.toml");
const BED_16X18: &str = include_str!("../../configs/bed_16x18.toml");

pub struct MpiOptions {
    pub ranks: Vec<usize>,
    /// The launcher and its own arguments, e.g. `mpiexec` or `mpiexec --oversubscribe`.
    pub launcher: Vec<String>,
    /// Time steps of the soft case.
    pub steps: usize,
    pub out: PathBuf,
}

/// One bench case: a shipped bed scene with overrides.
struct Case {
    name: &'static str,
    scene: &'static str,
    file: &'static str,
    sets: Vec<String>,
}

/// A rigid bed with the bed config's own recipe (configs/schur_darcy_bcgs.opts, as soft beds).
fn rigid(cpd: usize) -> Vec<String> {
    vec![
        "solid.model=\"rigid\"".into(),
        format!("lattice.cells_per_diameter={cpd}"),
        "output.vtk=false".into(),
    ]
}

fn cases(steps: usize) -> Vec<Case> {
    let soft = vec![
        "lattice.cells_per_diameter=34".to_string(),
        format!("time.max_steps={steps}"),
        "output.vtk=false".into(),
        "time.checkpoint_every=0".into(),
    ];
    vec![
        // The memory a process takes whatever its size (MPI, PETSc, hypre and their libraries),
        // from a bed of a few thousand cells: the estimate does not scale it with the unknowns.
        Case {
            name: BASELINE,
            scene: BED_8X9,
            file: "bed_8x9.toml",
            sets: rigid(8),
        },
        Case {
            name: "rigid 8 x 9, 34 cells/D",
            scene: BED_8X9,
            file: "bed_8x9.toml",
            sets: rigid(34),
        },
        Case {
            name: "rigid 8 x 9, 68 cells/D",
            scene: BED_8X9,
            file: "bed_8x9.toml",
            sets: rigid(68),
        },
        Case {
            name: "rigid 16 x 18, 34 cells/D",
            scene: BED_16X18,
            file: "bed_16x18.toml",
            sets: rigid(34),
        },
        Case {
            name: "soft 16 x 18, 34 cells/D (G = 1, Delta P = 5)",
            scene: BED_16X18,
            file: "bed_16x18.toml",
            sets: soft,
        },
    ]
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct MpiRow {
    pub case: String,
    pub unknowns: usize,
    /// Cells across the periodic direction: the width of each rank's slab.
    pub cells_x: usize,
    pub ranks: usize,
    pub process_seconds: f64,
    /// KSPSolve seconds, summed over the run's solves.
    pub solve_seconds: Option<f64>,
    /// A soft case's wall seconds from the end of its first step to the end of its last
    /// (history.csv): the steps without the start-up (first assembly, PETSc's matrices and first
    /// preconditioner, the cores' geometry).
    pub later_steps_seconds: Option<f64>,
    /// Krylov iterations, summed over the run's solves.
    pub iterations: Option<usize>,
    pub darcy_flux: Option<f64>,
    /// |q - q(1 rank)| / q(1 rank).
    pub flux_difference: Option<f64>,
    /// Peak resident memory of the largest rank, MiB.
    pub peak_memory_per_rank_mib: Option<f64>,
    /// PETSc's point-to-point messages and bytes per rank per Krylov iteration (-log_view; the
    /// messages hypre sends itself are not counted there).
    pub messages_per_iteration: Option<f64>,
    pub bytes_per_iteration: Option<f64>,
    pub status: String,
}

/// The total over ranks of a `-log_view` summary line `LABEL max max/min avg total` (for message
/// lengths "avg" is bytes per message, so the total is the column to use).
fn log_view_total(text: &str, label: &str) -> Option<f64> {
    text.lines()
        .find(|l| l.starts_with(label))
        .and_then(|l| l[label.len()..].split_whitespace().nth(3))
        .and_then(|v| v.parse().ok())
}

/// One `LAUNCHER -n RANKS softbed run SCENE` of `case` (its scene file written at `scene`).
fn run_case(
    opts: &MpiOptions,
    case: &Case,
    scene: &Path,
    ranks: usize,
    dir: &Path,
) -> Result<MpiRow> {
    let mut cmd = softbed_run(Some((&opts.launcher, ranks)), scene, &case.sets, dir)?;
    cmd.args(["--", "-log_view"]);
    let done = Finished::run(&mut cmd, dir)?;
    let s = done.summary.as_ref();
    let soft = s.and_then(|s| s.soft.as_ref());
    let iterations = s.map(|s| soft.map_or(s.ksp_iterations, |f| f.total_ksp_iterations));
    let solve_seconds = s.map(|s| soft.map_or(s.timings.solve, |f| f.step_timings.solve));
    let later_steps_seconds = soft.and_then(|_| later_steps(dir));
    let per_iteration = |label: &str| {
        let its = iterations? as f64;
        (ranks > 1)
            .then(|| log_view_total(&done.text, label))
            .flatten()
            .map(|v| v / ranks as f64 / its.max(1.0))
    };
    Ok(MpiRow {
        case: case.name.into(),
        unknowns: s.map_or(0, |s| s.unknowns),
        cells_x: s.map_or(0, |s| s.cells_x),
        ranks,
        process_seconds: done.seconds,
        solve_seconds,
        later_steps_seconds,
        iterations,
        darcy_flux: s.map(|s| s.darcy_flux),
        flux_difference: None,
        peak_memory_per_rank_mib: s.map(|s| s.peak_memory_mib),
        messages_per_iteration: per_iteration("MPI Msg Count:"),
        bytes_per_iteration: per_iteration("MPI Msg Len (bytes):"),
        status: done.status("ok"),
    })
}

/// Seconds from the end of the first step to the end of the last, from a soft run's history.csv.
fn later_steps(dir: &Path) -> Option<f64> {
    let rows = crate::outputs::read_history(&dir.join("history.csv")).ok()?;
    match (rows.first(), rows.last()) {
        (Some(a), Some(b)) if rows.len() > 1 => Some(b.wall_seconds - a.wall_seconds),
        _ => None,
    }
}

/// Runs every case on every rank count of `opts`.
pub fn mpi(opts: &MpiOptions) -> Result<Vec<MpiRow>> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut rows = Vec::new();
    for (k, case) in cases(opts.steps).iter().enumerate() {
        let scene = opts.out.join(case.file);
        io::write_atomic(&scene, case.scene.as_bytes())?;
        // The fixed memory is a one-rank figure.
        let ranks: &[usize] = if case.name == BASELINE {
            &[1]
        } else {
            &opts.ranks
        };
        let mut first: Option<f64> = None;
        for &p in ranks {
            eprintln!("{} on {p} rank(s) ...", case.name);
            let dir = opts.out.join(format!("case{k}-n{p}"));
            let mut row = run_case(opts, case, &scene, p, &dir)?;
            if p == 1 {
                first = row.darcy_flux;
            }
            if let (Some(q1), Some(q)) = (first, row.darcy_flux) {
                row.flux_difference = Some((q - q1).abs() / q1.abs());
            }
            rows.push(row);
        }
    }
    Ok(rows)
}

/// Assumed interconnect of a cluster for the estimate (not measured here): per-message latency (s)
/// and bandwidth per rank (bytes/s).
const LATENCY: f64 = 2e-6;
const BANDWIDTH: f64 = 5e9;

/// hypre's messages are not in PETSc's log; they are modelled (assumptions, stated in the report):
/// BoomerAMG V-cycles per outer iteration (the bed recipe's BiCGStab applies its preconditioner
/// twice, each a velocity and a pressure V-cycle), levels, halo exchanges per level (two
/// smoothing sweeps, residual, restriction, interpolation), neighbours per exchange (2 for slabs
/// on the fine levels, more on coarse ones), and all-reductions per iteration (BiCGStab's four
/// inner products and its residual norm).
const V_CYCLES: f64 = 4.0;
const LEVELS: f64 = 12.0;
const EXCHANGES_PER_LEVEL: f64 = 5.0;
const NEIGHBOURS: f64 = 4.0;
const ALLREDUCES: f64 = 5.0;

/// The case that measures a process's fixed memory.
const BASELINE: &str = "rigid 8 x 9, 8 cells/D (fixed memory)";

/// The paper's largest bed: 32 x 36 at 68 cells per D.
const BIG_CELLS: (usize, usize) = (32 * 68, 36 * 68);
const BIG_RANKS: usize = 64;

/// The table, and the estimate of one steady rigid solve of the 32 x 36 bed at 68 cells per D on
/// 64 ranks, built from the measured rows.
pub fn report(rows: &[MpiRow], opts: &MpiOptions) -> String {
    let mut t = format!(
        "Each run is one `{} -n P softbed run` process; speed-up against the 1-rank run of the same case.\n\n",
        opts.launcher.join(" ")
    );
    t.push_str("| case | ranks | unknowns | process s | solve s | steps 2.. s | speed-up (process, solve, steps 2..) | iterations | q | rel. diff. to 1 rank | MiB per rank | PETSc msgs / it | PETSc KB / it | status |\n");
    t.push_str("|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|\n");
    for r in rows {
        let one = rows.iter().find(|o| o.case == r.case && o.ranks == 1);
        let speed = one.map_or("-".into(), |o| {
            let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) if b > 0.0 => format!("{:.2}x", a / b),
                _ => "-".into(),
            };
            format!(
                "{:.2}x, {}, {}",
                o.process_seconds / r.process_seconds,
                ratio(o.solve_seconds, r.solve_seconds),
                ratio(o.later_steps_seconds, r.later_steps_seconds)
            )
        });
        t.push_str(&format!(
            "| {} | {} | {} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.case,
            r.ranks,
            r.unknowns,
            r.process_seconds,
            cell(r.solve_seconds, |v| format!("{v:.2}")),
            cell(r.later_steps_seconds, |v| format!("{v:.2}")),
            speed,
            cell(r.iterations, |v| v.to_string()),
            cell(r.darcy_flux, |v| format!("{v:.6e}")),
            cell(r.flux_difference, |v| format!("{v:.1e}")),
            cell(r.peak_memory_per_rank_mib, |v| format!("{v:.0}")),
            cell(r.messages_per_iteration, |v| format!("{v:.0}")),
            cell(r.bytes_per_iteration, |v| format!("{:.0}", v / 1024.0)),
            r.status
        ));
    }
    t.push_str(&estimate(rows));
    t
}

fn estimate(rows: &[MpiRow]) -> String {
    let find = |case: &str, p: usize| {
        rows.iter()
            .find(|r| r.case.starts_with(case) && r.ranks == p)
    };
    let top = rows.iter().map(|r| r.ranks).max().unwrap_or(1);
    let (Some(a), Some(h), Some(l1), Some(lp)) = (
        find("rigid 8 x 9, 34", 1).or_else(|| find("rigid 8 x 9, 34", top)),
        find("rigid 8 x 9, 68", 1).or_else(|| find("rigid 8 x 9, 68", top)),
        find("rigid 16 x 18", 1),
        find("rigid 16 x 18", top),
    ) else {
        return "\nNo estimate: the rigid cases did not all run.\n".into();
    };
    let (Some(ia), Some(ih), Some(il), Some(solve), Some(m1), Some(mp)) = (
        a.iterations,
        h.iterations,
        lp.iterations,
        lp.solve_seconds,
        l1.peak_memory_per_rank_mib,
        lp.peak_memory_per_rank_mib,
    ) else {
        return "\nNo estimate: a rigid case did not report its iterations, times or memory.\n"
            .into();
    };
    let (ia, ih, il) = (ia as f64, ih as f64, il as f64);
    let n = lp.unknowns as f64;
    let p = top as f64;
    // Per rank and per iteration, one unknown costs c seconds (measured on `top` ranks).
    let c = solve * p / (il * n);
    // Iterations: x g_L per doubling of the bed (16 x 18 against 8 x 9), x g_h per doubling of
    // the resolution (68 against 34 cells per D); 32 x 36 at 68 is two bed doublings and one
    // resolution doubling from 8 x 9 at 34.
    let (gl, gh) = (il / ia, ih / ia);
    let iterations = ia * gl * gl * gh;
    let big_n = 3.0 * (BIG_CELLS.0 * BIG_CELLS.1) as f64;
    let per_rank = big_n / BIG_RANKS as f64;
    let compute = c * per_rank;
    // PETSc's own messages (measured): their halos grow with the slab's width (cells in x), their
    // number does not.
    let width_ratio = BIG_CELLS.0 as f64 / lp.cells_x.max(1) as f64;
    let petsc_msgs = lp.messages_per_iteration.unwrap_or(0.0);
    let petsc_bytes = lp.bytes_per_iteration.unwrap_or(0.0) * width_ratio;
    // hypre's (modelled): the finest halo is one row of two velocity components each side; in 2-D
    // each coarser level halves it, so a V-cycle moves about twice the finest level's volume.
    let finest = 2.0 * BIG_CELLS.0 as f64 * 2.0 * 8.0;
    let hypre_msgs = V_CYCLES * LEVELS * EXCHANGES_PER_LEVEL * NEIGHBOURS;
    let hypre_bytes = V_CYCLES * EXCHANGES_PER_LEVEL * 2.0 * finest;
    let reductions = ALLREDUCES * (BIG_RANKS as f64).log2() * LATENCY;
    let msgs = petsc_msgs + hypre_msgs;
    let bytes = petsc_bytes + hypre_bytes;
    let comm = msgs * LATENCY + bytes / BANDWIDTH + reductions;
    let total = iterations * (compute + comm);
    // Memory: M(P) = R + D / P from the 1- and top-rank runs (R: what does not shrink with P, D:
    // shared out); R less a process's fixed memory F and D scale with the unknowns.
    let fixed = find(BASELINE, 1)
        .and_then(|b| b.peak_memory_per_rank_mib)
        .unwrap_or(0.0);
    let scale = big_n / n;
    let (r, d, mem) = fitted_memory(m1, mp, p, fixed, scale);
    let fixed = fixed.min(r);
    // The same fit for a soft step (the soft case has the rigid 16 x 18 case's unknowns).
    let soft = match (find("soft 16 x 18", 1), find("soft 16 x 18", top)) {
        (Some(s1), Some(sp)) if top > 1 => s1
            .peak_memory_per_rank_mib
            .zip(sp.peak_memory_per_rank_mib)
            .map(|(a, b)| fitted_memory(a, b, p, fixed, big_n / s1.unknowns.max(1) as f64)),
        _ => None,
    };
    let soft = soft.map_or(String::new(), |(rs, ds, ms)| {
        format!(
            "- Memory per rank of a soft step, fitted the same way to the soft 16 x 18 case: R = {rs:.0} MiB ({:.0} MiB beside F, what did not halve from 1 to {top} ranks: the first step's set-up, as for the rigid solve, the windows' 48 rows beyond a rank's own, and what a rank still holds whole, the step's forces and viscosity spread over the grid for the assembly and the cores' masks), D = {ds:.0} MiB: about {ms:.0} MiB per rank on {BIG_RANKS} ranks.\n",
            rs - fixed
        )
    });
    format!(
        "\n## Estimate: one steady rigid solve of the 32 x 36 bed at 68 cells per D on {BIG_RANKS} ranks\n\n\
         - Unknowns {big_n:.3e}, {per_rank:.3e} per rank (slabs of {:.0} cell rows).\n\
         - Cost per unknown per iteration per rank, measured on {top} ranks (16 x 18 bed): c = {c:.3e} s.\n\
         - Iterations: {ia:.0} (8 x 9, 34 cells/D) x g_L^2 x g_h with g_L = {gl:.3} per bed doubling and g_h = {gh:.3} per resolution doubling (measured above) = {iterations:.0}.\n\
         - Communication per iteration per rank: PETSc's own {petsc_msgs:.1} messages and {:.1} KB (measured on {top} ranks, bytes scaled by the slab width, {width_ratio:.1}x) plus hypre's, modelled as {V_CYCLES} V-cycles x {LEVELS} levels x {EXCHANGES_PER_LEVEL} halo exchanges x {NEIGHBOURS} neighbours = {hypre_msgs:.0} messages and {:.0} KB, plus {ALLREDUCES} all-reductions of log2({BIG_RANKS}) latencies; at an assumed {:.0} us latency and {:.0} GB/s per rank: {:.2e} s, against {compute:.2e} s of computation.\n\
         - Estimate: {iterations:.0} x ({compute:.2e} + {comm:.2e}) s = **{total:.0} s** per steady solve (a soft step costs about as much as a steady solve at the start of a run and less later, from the previous solution).\n\
         - Memory per rank: M(P) = R + D/P fitted to the 1- and {top}-rank runs of the 16 x 18 bed (R = {r:.0} MiB on every rank: F = {fixed:.0} MiB a process takes whatever its size, the peak of the {BASELINE} run, and {:.0} MiB that did not halve from 1 to {top} ranks: mostly hypre's set-up and PETSc's matrices, whose share of the ranks' common rows grows with the ranks, beside the few fields a rank holds whole; D = {d:.0} MiB shared out: PETSc's matrices, hypre, Krylov vectors), R - F and D scaled by {scale:.1}x in unknowns: about {mem:.0} MiB per rank on {BIG_RANKS} ranks.\n",
        BIG_CELLS.1 as f64 / BIG_RANKS as f64,
        petsc_bytes / 1024.0,
        hypre_bytes / 1024.0,
        LATENCY * 1e6,
        BANDWIDTH / 1e9,
        comm,
        r - fixed,
    ) + &soft
}

/// M(P) = R + D / P through the peak memories `m1` on one rank and `mp` on `p` ranks: (R, D, the
/// memory per rank on BIG_RANKS ranks with R less the fixed memory `fixed` and D scaled by
/// `scale`).
fn fitted_memory(m1: f64, mp: f64, p: f64, fixed: f64, scale: f64) -> (f64, f64, f64) {
    let d = (m1 - mp) * p / (p - 1.0);
    let r = m1 - d;
    let fixed = fixed.min(r);
    (r, d, fixed + scale * (r - fixed + d / BIG_RANKS as f64))
}

#[cfg(test)]
mod tests {
    use super::{later_steps, log_view_total};

    #[test]
    fn later_steps_leave_out_the_first_step() {
        let dir = std::env::temp_dir().join(format!("softbed-later-steps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let head = crate::outputs::HISTORY_COLUMNS;
        let row =
            |step: usize, wall: f64| format!("{step},0.1,0.1,1e-4,0,1,1,1,0,10,1,{wall},0,0.9,0\n");
        let text = format!("{head}\n{}{}{}", row(1, 4.0), row(2, 5.5), row(3, 7.25));
        std::fs::write(dir.join("history.csv"), text).unwrap();
        assert_eq!(later_steps(&dir), Some(3.25));
        std::fs::write(dir.join("history.csv"), format!("{head}\n{}", row(1, 4.0))).unwrap();
        assert_eq!(later_steps(&dir), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn log_view_totals_are_read_from_the_last_column() {
        let text = "                         Max       Max/Min     Avg       Total\n\
                    MPI Msg Count:        1.285e+02     1.000   1.285e+02  2.570e+02\n\
                    MPI Msg Len (bytes):  6.087e+05     1.000   4.737e+03  1.217e+06\n";
        assert_eq!(log_view_total(text, "MPI Msg Count:"), Some(257.0));
        assert_eq!(log_view_total(text, "MPI Msg Len (bytes):"), Some(1.217e6));
        assert_eq!(log_view_total(text, "MPI Reductions:"), None);
    }
}
