//! The checks a step must pass before its fields are taken: B finite and positive definite,
//! the elastic energy within the drive's work, and the diagnostics of B.

use super::*;

/// B's health where the solid fraction is at least 1/2, and the elastic energy.
#[derive(Debug, Clone, Copy)]
pub(super) struct BDiagnostics {
    pub(super) min_eig: f64,
    pub(super) det_min: f64,
    pub(super) det_max: f64,
    /// The integral of s W(B) over the domain.
    pub(super) energy: f64,
}

/// Cell-wise B diagnostics where the solid fraction is at least 1/2: smallest eigenvalue, det B
/// range, elastic energy; on a slab over every rank's own rows (collective). Without such cells,
/// B = I's.
pub(super) fn b_diagnostics(
    b: &BField,
    solid: &Array2<f64>,
    model: &Constitutive,
    area: f64,
    slab: Option<&Decomposition>,
) -> Result<BDiagnostics> {
    let (nx, ny) = solid.dim();
    let rows = slab.map_or(0..ny, |d| d.slab.own_in_window());
    let (mut min_eig, mut dmin, mut dmax, mut energy) =
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, 0.0);
    for i in 0..nx {
        for j in rows.clone() {
            let s = solid[[i, j]];
            let bij = b.at(i, j);
            energy += s * model.energy(bij) * area;
            if s >= 0.5 {
                min_eig = min_eig.min(bij.eigenvalues().0);
                let d = bij.det();
                dmin = dmin.min(d);
                dmax = dmax.max(d);
            }
        }
    }
    if let Some(d) = slab {
        let mut small = [min_eig, dmin, -dmax];
        d.slab.comm.reduce_over_ranks(&mut small, Reduce::Min)?;
        let mut sum = [energy];
        d.slab.comm.reduce_over_ranks(&mut sum, Reduce::Sum)?;
        (min_eig, dmin, dmax, energy) = (small[0], small[1], -small[2], sum[0]);
    }
    if !min_eig.is_finite() {
        (min_eig, dmin, dmax) = (1.0, 1.0, 1.0);
    }
    Ok(BDiagnostics {
        min_eig,
        det_min: dmin,
        det_max: dmax,
        energy,
    })
}

/// Without inertia the elastic energy grows at most by the drive's work, Delta P L_y q per unit
/// time, less what viscosity dissipates. The transport's resets and band extrapolation move it by
/// a few per cent of itself per step either way (on a coarse soft cylinder 4% at any dt), so a
/// step fails only if it gains more than the work plus `ENERGY_JUMP` of the energy it started
/// with: energy the discretisation created at once. (At beta = 100 on the 8 x 9 bed at 34 cells
/// per D the energy doubled in one step once the smallest eigenvalue of B was below 1e-3, the
/// solid ring of 8 cells squeezed to a fraction of one; a healthy bed stores at most 0.9 of the
/// work.) `scale` bounds the round-off (the energy at the start plus G times the domain's area).
pub(super) fn within_energy_budget(
    gain: f64,
    work: f64,
    before: f64,
    scale: f64,
    min_eig_b: f64,
) -> Result<()> {
    if gain > work + ENERGY_JUMP * before.abs() + 1e-9 * scale {
        return Err(Error::numerical(
            Failure::EnergyJump,
            format!(
                "the elastic energy jumped by {gain:.3e} in the step, more than the drive's work \
             {work:.3e} (Delta P L_y q dt) plus {ENERGY_JUMP} of its {before:.3e}: the \
             discretisation created energy (smallest eigenvalue of B {min_eig_b:.2e})"
            ),
        ));
    }
    Ok(())
}

/// The share of the elastic energy a step may gain beyond the drive's work.
pub(super) const ENERGY_JUMP: f64 = 0.1;

/// Without inertia, since the march began (from rest, a checkpoint or another run's state) the
/// elastic energy can have grown by no more than the drive's work since then, the sum of
/// Delta P L_y q dt (signed: a flux against the drive takes work back), and what the tethers held
/// at the start, which they may give back; viscosity only takes energy away. A step's own check
/// (`within_energy_budget`) leaves a tenth of the energy for the transport's jitter; this one
/// catches energy created a little at every step (the shared band on the 8 x 9 bed at 10 cells
/// per D: q turns against the drive while the energy grows tenfold). In healthy runs the energy
/// stays below half the work.
#[derive(Debug, Clone)]
pub(super) struct EnergyBudget {
    from_step: usize,
    start: f64,
    tethers: f64,
    /// The drive's work since `from_step`, and the flux at the last step.
    work: f64,
    flux: f64,
}

impl EnergyBudget {
    pub(super) fn new(from_step: usize, energy: f64, tethers: f64, flux: f64) -> Self {
        EnergyBudget {
            from_step,
            start: energy,
            tethers,
            work: 0.0,
            flux,
        }
    }

    /// Adds a step's work, `drive` (Delta P L_y) times the mean of q at its two ends times dt.
    pub(super) fn add_step(&mut self, drive: f64, flux: f64, dt: f64) {
        self.work += drive * 0.5 * (self.flux + flux) * dt;
        self.flux = flux;
    }

    /// Fails if `energy` exceeds the budget by more than `ENERGY_JUMP` of itself (and the
    /// round-off of `scale`).
    pub(super) fn check(&self, energy: f64, scale: f64) -> Result<()> {
        let gain = energy - self.start;
        if gain > self.work + self.tethers + ENERGY_JUMP * energy.abs() + 1e-9 * scale {
            return Err(Error::numerical(
                Failure::EnergyBudget,
                format!(
                    "the elastic energy has grown by {gain:.3e} since step {}, more than all the \
                     drive's work since then, {:.3e} (the sum of Delta P L_y q dt), plus the \
                     tethers' energy then, {:.3e}, and {ENERGY_JUMP} of its {energy:.3e}: the \
                     discretisation created energy step by step",
                    self.from_step, self.work, self.tethers
                ),
            ));
        }
        Ok(())
    }
}

/// The tethers' energy, 1/2 kappa times the integral of s |d|^2 over the bodies (the force is
/// -kappa s d).
pub(super) fn tether_energy(grid: &MacGrid, state: &State, kappa: f64) -> f64 {
    let Some(map) = state.map.as_ref().filter(|_| kappa > 0.0) else {
        return 0.0;
    };
    let area = grid.dx * grid.dy;
    let solid = state.phi.mapv(|p| 1.0 - p);
    let mut sum = 0.0;
    for (sheet, s) in map.weighted(&solid) {
        for ((i, j), &dx) in sheet.dx.indexed_iter() {
            let dy = sheet.dy[[i, j]];
            if dx.is_finite() && dy.is_finite() {
                sum += s[[i, j]] * (dx * dx + dy * dy);
            }
        }
    }
    0.5 * kappa * sum * area
}

/// Fails if B is not finite anywhere, or not positive definite where the solid fraction is at
/// least `reset_below`; on a slab over every rank's own rows, the same on every rank
/// (collective).
pub(super) fn check_b(
    b: &BField,
    solid: &Array2<f64>,
    reset_below: f64,
    slab: Option<&Decomposition>,
) -> Result<()> {
    let (nx, ny) = solid.dim();
    let rows = slab.map_or(0..ny, |d| d.slab.own_in_window());
    let shift = slab.map_or(0, |d| d.slab.window.start);
    // The first bad cell, in the order of one process's scan, and whether B is not finite there.
    let mut first: Option<(usize, usize, bool)> = None;
    'scan: for i in 0..nx {
        for j in rows.clone() {
            let bij = b.at(i, j);
            let finite = bij.xx.is_finite() && bij.xy.is_finite() && bij.yy.is_finite();
            if !finite || (solid[[i, j]] >= reset_below && bij.eigenvalues().0 <= 0.0) {
                first = Some((i, j, !finite));
                break 'scan;
            }
        }
    }
    let kind = |not_finite: bool| {
        if not_finite {
            Failure::NotFinite
        } else {
            Failure::NotPositiveDefinite
        }
    };
    let describe = |i: usize, j: usize, not_finite: bool, b: Option<Sym2>| match (not_finite, b) {
        (true, _) => format!("B is not finite in cell ({i}, {j})"),
        (false, Some(bij)) => format!("B lost positive definiteness in cell ({i}, {j}): {bij:?}"),
        (false, None) => format!("B lost positive definiteness in cell ({i}, {j})"),
    };
    let Some(d) = slab else {
        return match first {
            Some((i, j, nf)) => Err(Error::numerical(
                kind(nf),
                describe(i, j, nf, Some(b.at(i, j))),
            )),
            None => Ok(()),
        };
    };
    // The first over the ranks: the smallest of (i ny + j) 2 + not finite.
    let code = |(i, j, nf): (usize, usize, bool)| {
        (((i * d.slab.whole_rows() + j + shift) * 2) + usize::from(nf)) as f64
    };
    let mut smallest = [first.map_or(f64::INFINITY, code)];
    d.slab.comm.reduce_over_ranks(&mut smallest, Reduce::Min)?;
    if !smallest[0].is_finite() {
        return Ok(());
    }
    let c = smallest[0] as usize;
    let (cell, nf) = (c / 2, c % 2 == 1);
    let (i, j) = (cell / d.slab.whole_rows(), cell % d.slab.whole_rows());
    let mine = first.is_some_and(|f| code(f) == smallest[0]);
    let values = mine.then(|| b.at(i, j - shift));
    Err(Error::numerical(kind(nf), describe(i, j, nf, values)))
}
