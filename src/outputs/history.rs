//! history.csv: one row per step, written as the run goes.

use crate::error::Result;
use crate::io;
use crate::stepper::HistoryRow;
use std::path::Path;

/// Writes `out/history.csv` (atomically): at every checkpoint, on failure and at the end.
pub fn write_history(out: &Path, rows: &[HistoryRow]) -> Result<()> {
    let path = out.join("history.csv");
    io::write_atomic(&path, &io::csv_bytes(rows, Some(HISTORY_COLUMNS), &path)?)
}

/// The columns of history.csv: HistoryRow's fields, in order.
pub const HISTORY_COLUMNS: &str =
    "step,t,dt,darcy_flux,max_solid_speed,min_eig_b,det_b_min,det_b_max,elastic_energy,ksp_iterations,transport_substeps,wall_seconds,interior_changes,min_surface_stretch,map_folds";

/// A run folder's history.csv, refused naming the file and the line if a row does not read.
pub fn read_history(path: &Path) -> Result<Vec<HistoryRow>> {
    let bad = |e: csv::Error| crate::error::Error::Usage(format!("{}: {e}", path.display()));
    let mut reader = csv::Reader::from_path(path).map_err(bad)?;
    reader.deserialize().map(|r| r.map_err(bad)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_rows_serialise_under_history_columns() {
        let row = HistoryRow {
            step: 1,
            t: 0.5,
            dt: 0.5,
            darcy_flux: 1e-3,
            max_solid_speed: 0.0,
            min_eig_b: 1.0,
            det_b_min: 1.0,
            det_b_max: 1.0,
            elastic_energy: 0.0,
            ksp_iterations: 7,
            transport_substeps: 1,
            wall_seconds: 2.5,
            interior_changes: 2,
            min_surface_stretch: Some(0.9),
            map_folds: 0,
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(HISTORY_COLUMNS));
    }
}
