//! summary.json: what a run measured, typed and versioned.

use crate::error::{Error, Result};
use crate::steady::Timings;
use crate::stepper;
use std::path::Path;

/// The layout of the summary.json this build writes; one of another version is refused.
pub const SUMMARY_VERSION: u64 = 1;

/// An f64 that JSON wrote as null (serde_json writes NaN so): NaN.
pub(super) fn null_is_nan<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Writes `dir/summary.json` (atomically).
pub fn write_summary(dir: &Path, summary: &Summary) -> Result<()> {
    crate::io::write_json(&dir.join("summary.json"), summary)
}

/// A run folder's summary.json, typed: refused, naming the file and the key, if a key is
/// missing or its version is not this build's.
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Usage(format!("{}: not JSON: {e}", path.display())))?;
    super::check_version(&path, &value, SUMMARY_VERSION)?;
    let bad = |e: serde_json::Error| Error::Usage(format!("{}: {e}", path.display()));
    // The soft part is flattened and optional: a soft run's summary short of one of its keys
    // would read as a rigid run's, so it is read on its own to name the key.
    if value.get("stopped_by").is_some() {
        serde_json::from_value::<SoftSummary>(value.clone()).map_err(bad)?;
    }
    serde_json::from_value(value).map_err(bad)
}

/// What `summary.json` holds.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// The layout of this file (`SUMMARY_VERSION`).
    pub format_version: u64,
    pub softbed: String,
    pub scene: String,
    pub options_file: String,
    #[serde(deserialize_with = "null_is_nan")]
    pub darcy_flux: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub permeability: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub porosity: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub pressure_drop: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub viscosity: f64,
    pub cells_x: usize,
    pub cells_y: usize,
    pub unknowns: usize,
    pub ksp_type: String,
    pub pc_type: String,
    pub ksp_iterations: usize,
    pub ksp_reason: String,
    #[serde(deserialize_with = "null_is_nan")]
    pub ksp_residual_norm: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub true_relative_residual: f64,
    pub inner_solves: Vec<(String, String)>,
    #[serde(deserialize_with = "null_is_nan")]
    pub max_divergence: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub flux_spread: f64,
    pub timings: Timings,
    #[serde(deserialize_with = "null_is_nan")]
    pub wall_seconds: f64,
    /// MPI ranks of the run (each solves its slab's rows; a soft run holds only its window of
    /// the fields).
    pub mpi_ranks: usize,
    /// Peak resident memory (VmHWM) of the largest rank, MiB; 0 where /proc is not available.
    #[serde(deserialize_with = "null_is_nan")]
    pub peak_memory_mib: f64,
    pub unused_petsc_options: Vec<String>,
    /// Time-stepping results of a soft scene.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub soft: Option<SoftSummary>,
}

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct SoftSummary {
    pub steady: bool,
    /// "steady", "max_time" (not steady at time.max_time) or "max_steps" (cut short by
    /// time.max_steps: a transient).
    pub stopped_by: stepper::Stop,
    pub stop_reason: String,
    pub steps: usize,
    #[serde(deserialize_with = "null_is_nan")]
    pub sim_time: f64,
    /// |q(t) - q(t - 2 mu/G)| / |q(t)| at the end (null before one window): how far from steady.
    pub q_change: Option<f64>,
    /// The solid interior's speed (its fastest face; with the map its fastest cell centre) over
    /// the mean interstitial speed at the end (null
    /// before two windows of 2 mu/G): the steady test asks for at most time.steady_tol.
    pub solid_speed_ratio: Option<f64>,
    #[serde(deserialize_with = "null_is_nan")]
    pub shear_modulus: f64,
    /// beta = Delta P / G.
    #[serde(deserialize_with = "null_is_nan")]
    pub beta: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub min_eig_b: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub max_det_b_error: f64,
    /// Cylinders minus connected solid bodies at the end (0: none merged).
    pub solid_merges: i64,
    /// The smallest stretch of the solid's surface along itself at the end (null without a
    /// surface); below 0.65 a neo-Hookean surface creases (src/analysis/surface.rs).
    pub min_surface_stretch: Option<f64>,
    /// Surface cells stretched along the surface by less than 0.65.
    pub surface_cells_past_crease: usize,
    pub step_retries: usize,
    /// Steps taken again with a shorter dt because their own flow outran the bound their dt was
    /// read from (src/stepper/dt.rs, `RETAKE`).
    pub steps_retaken: usize,
    /// Material cells and nodes whose grad xi was folded, given their neighbours' B, summed over
    /// the steps (src/physics/refmap.rs; 0 in summaries written before it existed).
    #[serde(default)]
    pub map_folds: usize,
    /// Wall seconds of the whole run, over restarts: this process's, plus the time stepping of
    /// the runs it continued (a sweep's `wall_seconds`).
    #[serde(deserialize_with = "null_is_nan")]
    pub run_wall_seconds: f64,
    /// run_wall_seconds / steps.
    #[serde(deserialize_with = "null_is_nan")]
    pub seconds_per_step: f64,
    /// Krylov iterations over all steps, over restarts.
    pub total_ksp_iterations: usize,
    /// Preconditioner set-ups (fewer than the steps when `-softbed_pc_lag` keeps one for several).
    pub preconditioner_setups: usize,
    /// Transport sub-steps over all steps (`time.transport_substeps`).
    pub transport_substeps: usize,
    /// Seconds per part, summed over the steps (assembly, setup, solve, transport, output).
    pub step_timings: stepper::StepTimings,
}
