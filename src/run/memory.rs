//! Whether a scene fits in this machine's memory, estimated before any compute from its unknowns.
//!
//! A process takes `FIXED_MIB` whatever its size (MPI, PETSc, hypre and their libraries: the
//! rigid 8 x 9 bed at 8 cells per D peaks at 51-58 MiB), and each million unknowns (3 per cell)
//! `RIGID_GIB_PER_MILLION` or `SOFT_GIB_PER_MILLION` more, shared out over the ranks. Both are
//! the largest measured with the bed configs' recipe (configs/schur_darcy_bcgs.opts, peak resident
//! memory summed over the processes): the 32 x 36 bed at 68 cells per D (16.0 million unknowns)
//! on 2 ranks, 4.08 GiB per rank rigid and 8.34 soft (G = 1, Delta P = 5, 44 steps); on one
//! process less (rigid 8 x 9 bed at 68 and 136 cells per D, 0.47 and 0.45 GiB per million; soft
//! at 68, 5 steps, 0.90), since two ranks do not quite halve hypre's set-up and PETSc's matrices.

use crate::grid::MacGrid;
use crate::scene::{Scene, SolidModel};

/// What a process takes whatever its size, in MiB.
pub const FIXED_MIB: f64 = 60.0;
/// GiB per million unknowns of one steady rigid solve.
pub const RIGID_GIB_PER_MILLION: f64 = 0.52;
/// GiB per million unknowns of a soft run.
pub const SOFT_GIB_PER_MILLION: f64 = 1.05;

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// The memory a run of `scene` on `ranks` ranks takes on this machine, where `here` of them run.
pub struct Estimate {
    pub unknowns: usize,
    /// Bytes on this machine: `here` ranks' fixed memory and their share of the rest.
    pub bytes: f64,
    pub gib_per_million: f64,
    pub ranks: usize,
    pub here: usize,
}

impl Estimate {
    pub fn of(scene: &Scene, ranks: usize, here: usize) -> Self {
        let grid: MacGrid = scene.grid();
        let unknowns = 3 * grid.nx * grid.ny;
        let gib_per_million = match scene.solid.model {
            SolidModel::Rigid => RIGID_GIB_PER_MILLION,
            _ => SOFT_GIB_PER_MILLION,
        };
        let shared = gib_per_million * GIB * unknowns as f64 / 1e6;
        let bytes = here as f64 * (FIXED_MIB * 1024.0 * 1024.0 + shared / ranks.max(1) as f64);
        Estimate {
            unknowns,
            bytes,
            gib_per_million,
            ranks,
            here,
        }
    }

    /// The refusal, when the estimate exceeds `available` bytes: None when it fits.
    pub fn refusal(&self, available: u64) -> Option<String> {
        let processes = match (self.ranks, self.here) {
            (1, _) => "one process".to_string(),
            (r, h) if r == h => format!("{r} ranks"),
            (r, h) => format!("{h} of its {r} ranks"),
        };
        (self.bytes > available as f64).then(|| {
            format!(
                "the scene needs about {:.1} GiB on this machine ({} unknowns at {} GiB per \
                 million, and {FIXED_MIB:.0} MiB per process, on {processes}), more than the \
                 {:.1} GiB it has available; use a coarser grid (lattice.cells_per_diameter or \
                 domain.cells_x, cells_y) or more machines, or --force to try anyway",
                self.bytes / GIB,
                self.unknowns,
                self.gib_per_million,
                available as f64 / GIB
            )
        })
    }
}

/// The memory this process may still take: the smaller of MemAvailable (/proc/meminfo) and what
/// its control group leaves (cgroup v2 memory.max less memory.current). None where neither is
/// known.
pub fn available_bytes() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines()
            .find(|l| l.starts_with("MemAvailable:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<u64>().ok())
            .map(|kb| kb * 1024)
    });
    let read = |name: &str| {
        std::fs::read_to_string(format!("/sys/fs/cgroup/{name}"))
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok())
    };
    let cgroup =
        read("memory.max").map(|max| max.saturating_sub(read("memory.current").unwrap_or(0)));
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// How many of the `ranks` ranks run on this machine: the launcher's own count where it gives one
/// (Open MPI, MPICH), else all.
pub fn ranks_here(ranks: usize) -> usize {
    ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS"]
        .iter()
        .find_map(|v| std::env::var(v).ok().and_then(|s| s.parse::<usize>().ok()))
        .filter(|&n| n >= 1 && n <= ranks)
        .unwrap_or(ranks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bed(cells_per_diameter: usize, model: &str) -> Scene {
        let text = include_str!("../../configs/bed_8x9.toml");
        let sets = [
            format!("lattice.cells_per_diameter={cells_per_diameter}"),
            format!("solid.model=\"{model}\""),
        ];
        crate::scene::parse(text, None, &sets).unwrap().scene
    }

    #[test]
    fn the_estimate_scales_with_the_unknowns_and_shares_them_out_over_the_ranks() {
        let s = bed(68, "rigid");
        let one = Estimate::of(&s, 1, 1);
        assert_eq!(one.unknowns, 3 * 544 * 612);
        let fixed = FIXED_MIB * 1024.0 * 1024.0;
        let shared = RIGID_GIB_PER_MILLION * GIB * one.unknowns as f64 / 1e6;
        approx::assert_relative_eq!(one.bytes, fixed + shared, max_relative = 1e-12);
        // Two ranks on this machine: two fixed parts, the same shared part.
        let two = Estimate::of(&s, 2, 2);
        approx::assert_relative_eq!(two.bytes, 2.0 * fixed + shared, max_relative = 1e-12);
        // Two ranks, one here: half the shared part.
        let half = Estimate::of(&s, 2, 1);
        approx::assert_relative_eq!(half.bytes, fixed + shared / 2.0, max_relative = 1e-12);
        // A soft run holds more per unknown.
        assert!(Estimate::of(&bed(68, "neo-hookean"), 1, 1).bytes > one.bytes);
    }

    #[test]
    fn a_scene_beyond_the_memory_is_refused_with_the_estimate_and_the_memory() {
        let e = Estimate::of(&bed(68, "rigid"), 1, 1);
        assert!(e.refusal(e.bytes as u64 + 1).is_none());
        let why = e.refusal(e.bytes as u64 / 2).unwrap();
        assert!(why.contains("needs about 0.6 GiB"), "{why}");
        assert!(why.contains("998784 unknowns"), "{why}");
        assert!(why.contains("--force"), "{why}");
    }
}
