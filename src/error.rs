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
    /// The numerics failed, not the input: a NaN, B no longer positive definite, an elastic energy
    /// that jumped, an inverted reference map, a transport that outran its sub-steps, and the
    /// stop after a step failed for good.
    #[error("{0}")]
    Numerical(String),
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
                | Error::Numerical(_)
                | Error::Petsc(crate::petsc::Error::NotConverged { .. })
                | Error::Petsc(crate::petsc::Error::Inaccurate { .. })
        )
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
