//! The paper's figures from finished runs: figure 2 from a sweep folder, figure 3 from a run
//! folder, several sweeps side by side. Post-processing above `run` and `sweep`, whose outputs
//! it reads; nothing below them imports it.

pub mod channel_fit;
pub mod compare;
pub mod figure2;
pub mod figure3;
pub mod transients;
