use std::fmt;

/// A solve is accepted when ||b - A x|| / ||b|| is at most this many times max(rtol, atol / ||b||).
/// Methods with right preconditioning (FGMRES, the shipped recipes) stop on the true residual, so
/// the two agree to rounding; left-preconditioned ones stop on the preconditioned residual, which
/// differs by the preconditioner's scaling (measured on the soft 8 x 9 bed at 34 cells per D with
/// the shipped Schur recipe and BiCGStab: 1.9e-8 at rtol 1e-9, a factor 19). A recursive residual
/// that has drifted from the true one is far beyond (BiCGStab(l) there: 2e6 with CONVERGED_RTOL).
pub const TRUE_RESIDUAL_FACTOR: f64 = 1e3;

/// An error from PETSc or from the way softbed used it.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A PETSc call returned a non-zero code.
    Petsc {
        code: i32,
        call: &'static str,
        message: String,
    },
    /// A Krylov solve ended with a negative converged reason.
    NotConverged {
        reason: String,
        code: i32,
        iterations: usize,
        residual_norm: f64,
        prefix: String,
    },
    /// A Krylov solve reported convergence, but the true residual of its answer is far above the
    /// tolerance it was given.
    Inaccurate {
        reason: String,
        iterations: usize,
        true_relative_residual: f64,
        limit: f64,
        prefix: String,
    },
    /// softbed asked for something PETSc cannot do in this state.
    Usage(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// PETSc's code for memory it could not allocate (petscerror.h).
const PETSC_ERR_MEM: i32 = 55;

/// What a message on memory that could not be had says of the scene.
pub const TOO_LARGE: &str =
    "the scene is too large for this machine (`softbed --check run SCENE` prints its estimate)";

/// How messages name the solve with options prefix `prefix`.
fn solve_name(prefix: &str) -> String {
    if prefix.is_empty() {
        "the linear solve".to_string()
    } else {
        format!("the linear solve (prefix {prefix})")
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Petsc {
                code,
                call,
                message,
            } => {
                write!(f, "PETSc error {code} in {call}: {message}")?;
                if *code == PETSC_ERR_MEM || message.contains("PetscMalloc") {
                    write!(
                        f,
                        "; PETSc could not allocate the memory it needed: {TOO_LARGE}"
                    )?;
                }
                Ok(())
            }
            Error::NotConverged {
                reason,
                code,
                iterations,
                residual_norm,
                prefix,
            } => {
                let who = solve_name(prefix);
                write!(
                    f,
                    "{who} did not converge: {reason} ({code}) after {iterations} iterations, residual norm {residual_norm:.3e}; \
                     try another options file (configs/lu.opts is the direct reference) or raise -ksp_max_it"
                )
            }
            Error::Inaccurate {
                reason,
                iterations,
                true_relative_residual,
                limit,
                prefix,
            } => {
                let who = solve_name(prefix);
                write!(
                    f,
                    "{who} reported {reason} after {iterations} iterations, but its answer has the true relative residual \
                     ||b - A x|| / ||b|| = {true_relative_residual:.3e}, above {limit:.3e} ({TRUE_RESIDUAL_FACTOR:e} x its tolerance): \
                     its own stopping test missed this (a recursive residual that drifted, or -ksp_norm_type none); \
                     try another options file (configs/lu.opts is the direct reference)"
                )
            }
            Error::Usage(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for Error {}
