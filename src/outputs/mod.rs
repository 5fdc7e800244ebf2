//! The files softbed writes and reads back, each with one typed, versioned schema: a run's
//! summary.json, checkpoint.json and history.csv, a sweep's results.csv and sweep.json. Run,
//! sweep, analyze and bench all read and write them through this module. A file of another
//! version, or one missing a key, is refused with a message naming the file and the key.

pub mod checkpoint;
pub mod history;
pub mod results;
pub mod summary;

pub use checkpoint::{read_checkpoint, write_checkpoint, CHECKPOINT_VERSION};
pub use history::{read_history, write_history, HISTORY_COLUMNS};
pub use results::{
    point_dir_name, read_results, read_sweep_meta, write_results, write_sweep_meta, ResultRow,
    SweepMeta, COLUMNS, CUT, RESULTS_VERSION,
};
pub use summary::{read_summary, write_summary, SoftSummary, Summary, SUMMARY_VERSION};

use crate::error::{Error, Result};
use std::path::Path;

/// Refuses a JSON file whose `format_version` is missing or not `version`, naming the file.
fn check_version(path: &Path, value: &serde_json::Value, version: u64) -> Result<()> {
    match value
        .get("format_version")
        .and_then(serde_json::Value::as_u64)
    {
        Some(v) if v == version => Ok(()),
        Some(v) => Err(Error::Usage(format!(
            "{}: format_version {v}, where this build reads {version}",
            path.display()
        ))),
        None => Err(Error::Usage(format!(
            "{}: no format_version (written by a softbed before {version}): run it again",
            path.display()
        ))),
    }
}
