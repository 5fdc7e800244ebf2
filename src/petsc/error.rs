use std::fmt;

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
    /// softbed asked for something PETSc cannot do in this state.
    Usage(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Petsc {
                code,
                call,
                message,
            } => write!(f, "PETSc error {code} in {call}: {message}"),
            Error::NotConverged {
                reason,
                code,
                iterations,
                residual_norm,
                prefix,
            } => {
                let who = if prefix.is_empty() {
                    "the linear solve".to_string()
                } else {
                    format!("the linear solve (prefix {prefix})")
                };
                write!(
                    f,
                    "{who} did not converge: {reason} ({code}) after {iterations} iterations, residual norm {residual_norm:.3e}; \
                     try another options file (configs/lu.opts is the direct reference) or raise -ksp_max_it"
                )
            }
            Error::Usage(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for Error {}
