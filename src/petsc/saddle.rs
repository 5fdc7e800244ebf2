//! The implicit velocity-pressure solve: one monolithic matrix, named splits `u` and `p`, a constant
//! pressure null space, and a Schur-complement preconditioner matrix, all handed to one KSP whose
//! policy comes from the options database only.

use super::error::TRUE_RESIDUAL_FACTOR;
use super::{
    Error, Gather, Ksp, Matrix, Partition, Result, Session, SolveReport, SparseRows, Vector,
};
use std::borrow::Cow;
use std::path::PathBuf;
use std::time::Instant;

/// A saddle-point system assembled in Rust. Each rank owns a share of the rows (a [`Partition`] in
/// whole `row_block`s); `matrix`, `preconditioner`, `rhs` and `null_space` hold either every row
/// or exactly that share (from `first_row`), while the split lists and the Schur diagonal are whole
/// on every rank. Every rank gets the whole solution back.
#[derive(Debug, Clone, Default)]
pub struct SaddlePointSystem {
    pub matrix: SparseRows,
    /// A matrix of the same pattern class from which a fieldsplit preconditioner builds its blocks
    /// (it must agree with `matrix` outside the velocity block). Other preconditioners ignore it.
    pub preconditioner: Option<SparseRows>,
    pub rhs: Vec<f64>,
    /// Global rows of the velocity unknowns (split `u`) and of the pressure unknowns (split `p`).
    pub velocity_rows: Vec<i32>,
    pub pressure_rows: Vec<i32>,
    /// Diagonal of the Schur-complement preconditioner, one entry per pressure row, in the order of
    /// `pressure_rows` (negative: S = -B A^-1 B^T is negative definite).
    pub schur_diagonal: Vec<f64>,
    /// This rank's rows of a Darcy operator on the pressure unknowns (numbered like
    /// `schur_diagonal`), the operator of the second preconditioner of a composite Schur
    /// preconditioner (`-softbed_schur_darcy`); other preconditioners ignore it.
    pub darcy: Option<SparseRows>,
    /// A basis vector of the operator's null space, if it has one (constant pressure).
    pub null_space: Option<Vec<f64>>,
    /// Rows are owned by ranks in whole blocks of this many (0 or 1: any row may start a rank's
    /// share). The Stokes system uses one row of cells, so that each rank owns a slab.
    pub row_block: usize,
    /// Global row of `matrix`'s first row (0 when it holds every row).
    pub first_row: usize,
    /// Rows of the whole system (0: `rhs.len()`, for a system that holds every row).
    pub global_rows: usize,
}

/// Where the solver's options come from.
#[derive(Debug, Clone, Default)]
pub struct SolverSetup {
    /// Options prefix of the KSP; empty for the process's main solve.
    pub prefix: String,
    /// An options file to insert under `prefix` before the KSP reads its options. The main solve of
    /// `softbed run` passes none: its file was read at initialisation, before `PETSC_OPTIONS` and the
    /// command line.
    pub options_file: Option<PathBuf>,
}

/// A KSP set up for one saddle-point pattern; values may change between solves.
pub struct SaddlePointSolver<'s> {
    session: &'s Session,
    partition: Partition,
    /// The range of `pressure_rows` (and of the Schur diagonal) this process owns.
    schur_rows: std::ops::Range<usize>,
    /// The scatter of the solution to every rank, made at the first [`Self::solve`] (a solve
    /// that hands back only this rank's rows, [`Self::solve_own`], never needs its whole copy).
    gather: Option<Gather<'s>>,
    matrix: Matrix<'s>,
    _schur: Option<Matrix<'s>>,
    darcy: Option<Matrix<'s>>,
    pmat: Option<Matrix<'s>>,
    ksp: Ksp<'s>,
    rhs: Vector<'s>,
    solution: Vector<'s>,
    /// Work vector for the true residual b - A x.
    residual: Vector<'s>,
    /// Seconds spent in KSPSetUp (preconditioner construction) at the last set-up.
    pub setup_seconds: f64,
    /// Whether the Schur preconditioner is composite with a second part that can take the
    /// system's Darcy operator.
    pub takes_darcy: bool,
    /// When `update` rebuilds the preconditioner ([`Lag`]).
    lag: Lag,
    /// Solves since the preconditioner was built, the fewest iterations and those of the last of
    /// them, and whether the last one failed.
    since_setup: usize,
    fewest_iterations: usize,
    last_iterations: usize,
    failed: bool,
    /// Preconditioner set-ups so far (the first included).
    pub setups: usize,
}

/// Option (under the solver's prefix) for the most solves one preconditioner serves; 1, the
/// default, rebuilds it for every new matrix.
pub const LAG_OPTION: &str = "softbed_pc_lag";
/// Option for the iteration growth that rebuilds a lagged preconditioner early.
pub const LAG_GROWTH_OPTION: &str = "softbed_pc_lag_growth";

/// When a preconditioner is kept for a new matrix of the same pattern (a time step's operator
/// changes little from one step to the next). It is rebuilt once it has served `solves` solves,
/// when the last solve took more than `growth` times the fewest iterations of any solve since the
/// set-up, and after a failed solve. Only iteration counts decide, never timings, so that every
/// rank and every rerun decides alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lag {
    pub solves: usize,
    pub growth: f64,
}

impl Lag {
    /// From the options `-{prefix}softbed_pc_lag` (at least 1; default 1) and
    /// `-{prefix}softbed_pc_lag_growth` (above 1; default 1.5).
    pub fn from_options(session: &Session, prefix: &str) -> Result<Lag> {
        let options = session.options();
        let solves = match options.int(&format!("-{prefix}{LAG_OPTION}"))? {
            None => 1,
            Some(n) if n >= 1 => n as usize,
            Some(n) => {
                return Err(Error::Usage(format!(
                    "-{prefix}{LAG_OPTION} {n}: the solves per preconditioner must be at least 1"
                )))
            }
        };
        let growth = match options.get(&format!("-{prefix}{LAG_GROWTH_OPTION}"))? {
            None => 1.5,
            Some(text) => match text.trim().parse::<f64>() {
                Ok(g) if g > 1.0 => g,
                _ => {
                    return Err(Error::Usage(format!(
                        "-{prefix}{LAG_GROWTH_OPTION} {text}: the iteration growth that rebuilds \
                         the preconditioner must be a number above 1"
                    )))
                }
            },
        };
        Ok(Lag { solves, growth })
    }

    /// Whether the preconditioner is rebuilt for the next matrix, after `since_setup` solves of
    /// which the fewest took `fewest` and the last `last` iterations.
    pub fn rebuild(&self, since_setup: usize, fewest: usize, last: usize) -> bool {
        since_setup >= self.solves || last as f64 > self.growth * fewest.max(1) as f64
    }
}

impl<'s> SaddlePointSolver<'s> {
    pub fn new(
        session: &'s Session,
        system: &SaddlePointSystem,
        setup: &SolverSetup,
    ) -> Result<Self> {
        let n = if system.global_rows > 0 {
            system.global_rows
        } else {
            system.rhs.len()
        };
        if let Some(file) = &setup.options_file {
            let prefix = (!setup.prefix.is_empty()).then_some(setup.prefix.as_str());
            session.options().insert_file(file, prefix)?;
        }
        if !system.pressure_rows.is_sorted() || !system.velocity_rows.is_sorted() {
            return Err(Error::Usage(
                "split rows must be in increasing order".into(),
            ));
        }
        let partition = Partition::new(session, n, system.row_block)?;
        check_rows(system, &partition)?;
        let schur_rows = owned_range(&system.pressure_rows, &partition);
        let matrix = Matrix::from_rows(
            session,
            &local_rows(&system.matrix, &partition),
            partition.rows.start,
        )?;
        if let Some(basis) = &system.null_space {
            matrix.set_null_space(session, own(basis, &partition)?)?;
        }
        let ksp = Ksp::new(session, &setup.prefix)?;
        ksp.set_operators(&matrix, &matrix)?;
        ksp.set_from_options()?;
        let mut schur = None;
        let mut pmat = None;
        if ksp.pc_type()? == "fieldsplit" {
            if let Some(p) = &system.preconditioner {
                let p =
                    Matrix::from_rows(session, &local_rows(p, &partition), partition.rows.start)?;
                ksp.set_operators(&matrix, &p)?;
                pmat = Some(p);
            }
            ksp.set_split(
                "u",
                &system.velocity_rows[owned_range(&system.velocity_rows, &partition)],
            )?;
            ksp.set_split("p", &system.pressure_rows[schur_rows.clone()])?;
            if ksp.is_schur_fieldsplit()? {
                let m = Matrix::from_rows(
                    session,
                    &diagonal_rows(&system.schur_diagonal, schur_rows.clone()),
                    schur_rows.start,
                )?;
                ksp.set_schur_matrix(&m)?;
                schur = Some(m);
            }
        }
        let t = Instant::now();
        ksp.set_up()?;
        let takes_darcy = ksp.schur_composite_parts()? >= 2;
        // A Darcy operator for a preconditioner that cannot take it is left out (`takes_darcy`
        // says so to the caller).
        let darcy = match &system.darcy {
            Some(d) if takes_darcy => {
                let m = Matrix::from_rows(session, d, schur_rows.start)?;
                ksp.set_schur_composite_operator(&m)?;
                Some(m)
            }
            _ => None,
        };
        let setup_seconds = t.elapsed().as_secs_f64();
        let lag = Lag::from_options(session, &setup.prefix)?;
        let rhs = Vector::new(session, partition.len())?;
        let solution = Vector::new(session, partition.len())?;
        let residual = Vector::new(session, partition.len())?;
        Ok(SaddlePointSolver {
            session,
            partition,
            schur_rows,
            gather: None,
            matrix,
            _schur: schur,
            darcy,
            pmat,
            ksp,
            rhs,
            solution,
            residual,
            setup_seconds,
            takes_darcy,
            lag,
            since_setup: 0,
            fewest_iterations: 0,
            last_iterations: 0,
            failed: false,
            setups: 1,
        })
    }

    /// Whether the next `update` rebuilds the preconditioner (then it reads the system's
    /// `preconditioner`, Schur diagonal and Darcy operator; otherwise only its matrix).
    pub fn will_rebuild(&self) -> bool {
        self.failed
            || self.lag.rebuild(
                self.since_setup,
                self.fewest_iterations,
                self.last_iterations,
            )
    }

    /// Replaces the matrix values (same pattern) and, unless the [`Lag`] keeps the last one
    /// (`will_rebuild`), rebuilds the preconditioner (KSPSetUp), whose time becomes
    /// `setup_seconds`: `set_matrix`, then `set_up` with the system's preconditioner parts.
    pub fn update(&mut self, system: &SaddlePointSystem) -> Result<()> {
        self.set_matrix(system)?;
        self.set_up(
            system.preconditioner.as_ref(),
            &system.schur_diagonal,
            system.darcy.as_ref(),
        )
    }

    /// Replaces the matrix values (same pattern) from `system`'s rows; `set_up` must follow
    /// before the next solve. The caller may let the rows go in between.
    pub fn set_matrix(&mut self, system: &SaddlePointSystem) -> Result<()> {
        check_rows(system, &self.partition)?;
        self.matrix
            .set_values(&local_rows(&system.matrix, &self.partition))
    }

    /// Prepares the preconditioner for the matrix `set_matrix` gave: keeps the last one unless
    /// the [`Lag`] asks for a new one (`will_rebuild`), which is then built from the
    /// preconditioner's matrix `preconditioner` (rows as the system's), the Schur diagonal and
    /// the Darcy operator, as far as the recipe reads them. Its time becomes `setup_seconds`.
    pub fn set_up(
        &mut self,
        preconditioner: Option<&SparseRows>,
        schur_diagonal: &[f64],
        darcy: Option<&SparseRows>,
    ) -> Result<()> {
        let t = Instant::now();
        if !self.will_rebuild() {
            // The preconditioner's own matrices are read only when it is built.
            self.ksp.set_reuse_preconditioner(true)?;
            self.ksp.set_up()?;
            self.setup_seconds = t.elapsed().as_secs_f64();
            return Ok(());
        }
        if let (Some(m), Some(p)) = (&self.pmat, preconditioner) {
            m.set_values(&local_rows(p, &self.partition))?;
        }
        if let Some(m) = &self._schur {
            m.set_values(&diagonal_rows(schur_diagonal, self.schur_rows.clone()))?;
        }
        self.ksp.set_reuse_preconditioner(false)?;
        self.ksp.set_up()?;
        // The Darcy operator may arrive after the first solves (its permeability is measured on one).
        if let Some(d) = darcy.filter(|_| self.takes_darcy) {
            let m = match self.darcy.take() {
                Some(m) => {
                    m.set_values(d)?;
                    m
                }
                None => Matrix::from_rows(self.session, d, self.schur_rows.start)?,
            };
            self.ksp.set_schur_composite_operator(&m)?;
            self.darcy = Some(m);
        }
        self.setup_seconds = t.elapsed().as_secs_f64();
        (self.since_setup, self.failed) = (0, false);
        self.setups += 1;
        Ok(())
    }

    /// Solves for the right-hand side `rhs` (every row or this rank's), from `guess` when given
    /// (the previous step's solution; every row or this rank's); every rank gets the whole solution.
    pub fn solve(&mut self, rhs: &[f64], guess: Option<&[f64]>) -> Result<(Vec<f64>, SolveReport)> {
        let report = self.solve_in_place(rhs, guess)?;
        if self.gather.is_none() {
            self.gather = Some(Gather::new(self.session, &self.solution)?);
        }
        let gather = self.gather.as_ref().expect("made above");
        Ok((gather.all(&self.solution)?, report))
    }

    /// As [`Self::solve`], but each rank gets only its own rows of the solution.
    pub fn solve_own(
        &mut self,
        rhs: &[f64],
        guess: Option<&[f64]>,
    ) -> Result<(Vec<f64>, SolveReport)> {
        let report = self.solve_in_place(rhs, guess)?;
        Ok((self.solution.to_vec()?, report))
    }

    /// The solve, its solution left in `self.solution`.
    fn solve_in_place(&mut self, rhs: &[f64], guess: Option<&[f64]>) -> Result<SolveReport> {
        self.rhs.copy_from(own(rhs, &self.partition)?)?;
        match guess {
            Some(g) => {
                self.solution.copy_from(own(g, &self.partition)?)?;
                self.ksp.set_initial_guess_nonzero(true)?;
            }
            None => self.ksp.set_initial_guess_nonzero(false)?,
        }
        // A failed solve rebuilds the preconditioner for the next matrix, lagged or not.
        self.failed = true;
        let mut report = self.ksp.solve(&self.rhs, &mut self.solution)?;
        // The answer is checked against the system itself, not against the method's estimate.
        self.matrix.mult(&self.solution, &mut self.residual)?;
        self.residual.aypx(-1.0, &self.rhs)?;
        // Relative to ||b||, or absolute for b = 0.
        let bnorm = self.rhs.norm2()?;
        let scale = if bnorm > 0.0 { bnorm } else { 1.0 };
        let relative = self.residual.norm2()? / scale;
        report.true_relative_residual = relative;
        let (rtol, atol) = self.ksp.tolerances()?;
        let limit = TRUE_RESIDUAL_FACTOR * rtol.max(atol / scale);
        if relative.is_nan() || relative > limit {
            return Err(Error::Inaccurate {
                reason: report.reason,
                iterations: report.iterations,
                true_relative_residual: relative,
                limit,
                prefix: self.ksp.prefix().to_string(),
            });
        }
        if self.since_setup == 0 || report.iterations < self.fewest_iterations {
            self.fewest_iterations = report.iterations;
        }
        (self.since_setup, self.last_iterations, self.failed) =
            (self.since_setup + 1, report.iterations, false);
        Ok(report)
    }
}

/// The matrices hold every row, or exactly this rank's.
fn check_rows(system: &SaddlePointSystem, partition: &Partition) -> Result<()> {
    let fits = |m: &SparseRows| {
        (system.first_row == 0 && m.rows() == partition.global)
            || (system.first_row == partition.rows.start && m.rows() == partition.len())
    };
    let pc_fits = system.preconditioner.as_ref().is_none_or(fits);
    if fits(&system.matrix) && pc_fits && system.rhs.len() == system.matrix.rows() {
        return Ok(());
    }
    Err(Error::Usage(format!(
        "the system holds {} rows from row {} and a right-hand side of {}; this rank owns rows {}..{} of {}",
        system.matrix.rows(),
        system.first_row,
        system.rhs.len(),
        partition.rows.start,
        partition.rows.end,
        partition.global
    )))
}

/// This process's rows of the vector `v`, which holds every row or exactly those.
fn own<'a>(v: &'a [f64], partition: &Partition) -> Result<&'a [f64]> {
    if v.len() == partition.global {
        Ok(partition.local(v))
    } else if v.len() == partition.len() {
        Ok(v)
    } else {
        Err(Error::Usage(format!(
            "a vector of {} rows; this rank owns rows {}..{} of {}",
            v.len(),
            partition.rows.start,
            partition.rows.end,
            partition.global
        )))
    }
}

/// This process's rows of `rows`: borrowed when it holds only those.
fn local_rows<'a>(rows: &'a SparseRows, partition: &Partition) -> Cow<'a, SparseRows> {
    if rows.rows() == partition.len() {
        Cow::Borrowed(rows)
    } else {
        Cow::Owned(rows.slice(partition.rows.clone()))
    }
}

/// The positions in `rows` (sorted) of the rows `partition` owns: a contiguous range; for the
/// pressure rows, also the rows of the Schur matrix this rank owns.
fn owned_range(rows: &[i32], partition: &Partition) -> std::ops::Range<usize> {
    let first = rows.partition_point(|&r| (r as usize) < partition.rows.start);
    let end = rows.partition_point(|&r| (r as usize) < partition.rows.end);
    first..end
}

/// Rows `range` of the diagonal matrix `diag(d)`, with global column numbers.
fn diagonal_rows(diag: &[f64], range: std::ops::Range<usize>) -> SparseRows {
    let mut rows = SparseRows::with_capacity(range.len(), range.len());
    for k in range {
        rows.push_row(&mut [(k, diag[k])]);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::Lag;

    #[test]
    fn a_lagged_preconditioner_is_rebuilt_after_its_solves_or_when_the_iterations_grow() {
        let lag = Lag {
            solves: 20,
            growth: 1.5,
        };
        // Kept while the solves stay near the fewest and fewer than 20 have used it.
        assert!(!lag.rebuild(1, 13, 13));
        assert!(!lag.rebuild(19, 13, 19));
        // Rebuilt once 20 solves have used it, or at 1.5 times the fewest iterations.
        assert!(lag.rebuild(20, 13, 13));
        assert!(lag.rebuild(5, 13, 20));
        // Every solve rebuilds with a lag of 1 (the default).
        let every = Lag {
            solves: 1,
            growth: 1.5,
        };
        assert!(every.rebuild(1, 13, 13));
    }
}
