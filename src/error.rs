use std::path::PathBuf;

/// Everything that can stop a softbed command.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    #[error("{0}")]
    Petsc(#[from] crate::petsc::Error),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Usage(String),
    /// The numerics failed, not the input (`failure` says how), and the stop after a step failed
    /// for good (`failure` of the last try).
    #[error("{message}")]
    Numerical { failure: Failure, message: String },
    /// Memory that could not be allocated: `bytes` for `what`.
    #[error(
        "could not allocate {:.0} MiB for {what}: {}; the outputs already written are left as \
         they were",
        *bytes as f64 / 1048576.0,
        crate::petsc::TOO_LARGE
    )]
    OutOfMemory { what: String, bytes: usize },
}

/// How the numerics of a step failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// A NaN or an infinity in the solution or in B.
    NotFinite,
    /// B no longer positive definite where there is solid.
    NotPositiveDefinite,
    /// The elastic energy rose in a step by more than the drive's work.
    EnergyJump,
    /// The elastic energy rose since the march began by more than all the drive's work since.
    EnergyBudget,
    /// The transport needed more sub-steps than `time.transport_substeps` allows.
    TransportOutran,
    /// A solve that did not converge, or whose answer failed the residual check.
    SolveFailed,
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Whether every rank of a parallel run meets this error at the same point, so that all can
    /// stop together: bad input, a solve that did not converge or whose answer failed the residual
    /// check (the KSP and the norms are collective), and the
    /// stepper's own stops (decided from the state every rank holds whole, or agreed on, as an
    /// interrupt is). File errors (rank 0 writes) and other PETSc errors may be one rank's alone.
    pub fn same_on_every_rank(&self) -> bool {
        matches!(
            self,
            Error::Scene(_)
                | Error::Usage(_)
                | Error::Numerical { .. }
                | Error::Petsc(crate::petsc::Error::NotConverged { .. })
                | Error::Petsc(crate::petsc::Error::Inaccurate { .. })
        )
    }

    pub fn numerical(failure: Failure, message: impl Into<String>) -> Self {
        Error::Numerical {
            failure,
            message: message.into(),
        }
    }

    /// How the numerics failed: a numerical error's own failure, a solve's for PETSc's
    /// not-converged and inaccurate answers; None for other errors.
    pub fn failure(&self) -> Option<Failure> {
        match self {
            Error::Numerical { failure, .. } => Some(*failure),
            Error::Petsc(crate::petsc::Error::NotConverged { .. })
            | Error::Petsc(crate::petsc::Error::Inaccurate { .. }) => Some(Failure::SolveFailed),
            _ => None,
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
