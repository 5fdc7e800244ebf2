//! softbed: flow through soft porous media.
//!
//! The data path runs one way: scene -> geometry -> grid and fields -> physics (operator assembly)
//! -> PETSc solve -> analysis -> io. Only `petsc` touches the C library.

pub mod analysis;
pub mod bench;
pub mod error;
pub mod figures;
pub mod geometry;
pub mod grid;
pub mod io;
pub mod outputs;
pub mod petsc;
pub mod physics;
pub mod refine;
pub mod run;
pub mod scene;
pub mod steady;
pub mod stepper;
pub mod sweep;
pub mod theory;
pub mod verify;

pub use error::{Error, Result};

/// The softbed version and the source revision it was built from.
pub fn version() -> String {
    format!(
        "{} ({})",
        env!("CARGO_PKG_VERSION"),
        env!("SOFTBED_REVISION")
    )
}
