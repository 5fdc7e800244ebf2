//! A sweep's results.csv (one row per point) and sweep.json (what the sweep was), typed and
//! versioned.

use crate::error::{Error, Result};
use crate::io;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The layout of the results.csv and sweep.json this build writes; a file of another layout is
/// refused. Every row of results.csv carries it in its first column.
pub const RESULTS_VERSION: u64 = 1;

/// The header of results.csv: `ResultRow`'s fields, in order.
pub const COLUMNS: &str = "format_version,shear_modulus,pressure_drop,beta,darcy_flux,permeability,k_over_kt,porosity,steps,steady,sim_time,q_change,wall_seconds,ksp_iterations,seed,status,taken_from,min_surface_stretch";

/// The status of a point that stopped at time.max_steps before time.max_time.
pub const CUT: &str = "stopped at time.max_steps";

/// One line of results.csv (the columns of `COLUMNS`, in order); empty fields for what a point
/// did not measure (a failed point, or a rigid one's time).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResultRow {
    /// `RESULTS_VERSION`.
    pub format_version: u64,
    pub shear_modulus: f64,
    pub pressure_drop: f64,
    pub beta: f64,
    pub darcy_flux: Option<f64>,
    pub permeability: Option<f64>,
    pub k_over_kt: Option<f64>,
    pub porosity: Option<f64>,
    pub steps: Option<u64>,
    pub steady: Option<bool>,
    /// The time reached, and the relative change of q over its last 2 mu/G (soft points).
    pub sim_time: Option<f64>,
    pub q_change: Option<f64>,
    pub wall_seconds: Option<f64>,
    pub ksp_iterations: Option<u64>,
    pub seed: Option<u64>,
    /// "ok", "not steady" (stopped at time.max_time), `CUT` (stopped at time.max_steps, before
    /// time.max_time: a transient, left out of the Darcy fits), or "failed: " and the reason.
    pub status: String,
    /// The folder (under points/) of the run this row was taken from by the similarity at equal
    /// beta (src/sweep.rs); empty for a point run itself.
    pub taken_from: Option<String>,
    /// The solid surface's smallest stretch along itself at the end (soft points; below 0.65 a
    /// neo-Hookean surface creases, src/analysis/surface.rs).
    pub min_surface_stretch: Option<f64>,
}

impl ResultRow {
    /// A point's own columns (G, Delta P, beta and the seed), every measured one empty and no
    /// status yet.
    pub fn of_point(shear_modulus: f64, pressure_drop: f64, seed: Option<u64>) -> Self {
        ResultRow {
            format_version: RESULTS_VERSION,
            shear_modulus,
            pressure_drop,
            beta: pressure_drop / shear_modulus,
            darcy_flux: None,
            permeability: None,
            k_over_kt: None,
            porosity: None,
            steps: None,
            steady: None,
            sim_time: None,
            q_change: None,
            wall_seconds: None,
            ksp_iterations: None,
            seed,
            status: String::new(),
            taken_from: None,
            min_surface_stretch: None,
        }
    }

    pub fn failed(&self) -> bool {
        self.status.starts_with("failed")
    }

    /// Stopped by time.max_steps before time.max_time.
    pub fn cut(&self) -> bool {
        self.status == CUT
    }

    /// The folder under the sweep's points/ of the run behind this row: its own, or its twin's.
    pub fn run_dir_name(&self) -> String {
        self.taken_from
            .clone()
            .unwrap_or_else(|| point_dir_name(self.shear_modulus, self.pressure_drop, self.seed))
    }
}

/// The folder under a sweep's points/ of the point (G, Delta P, seed).
pub fn point_dir_name(shear_modulus: f64, pressure_drop: f64, seed: Option<u64>) -> String {
    format!(
        "G{shear_modulus}_dP{pressure_drop}_seed{}",
        seed.map_or("-".into(), |s| s.to_string())
    )
}

/// Writes results.csv (atomically), `COLUMNS` as its header.
pub fn write_results<'a>(path: &Path, rows: impl IntoIterator<Item = &'a ResultRow>) -> Result<()> {
    io::write_atomic(path, &io::csv_bytes(rows, Some(COLUMNS), path)?)
}

/// The rows of a results.csv; refused, naming the file and the line, if a row does not read.
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>> {
    read_rows(path)?.into_iter().collect()
}

/// Each row of a results.csv, or why it does not read (named by file and line). The file as a
/// whole is refused, naming the file and the column, if its header lacks a column of this
/// layout; a row is refused if its format_version is not this build's.
pub fn read_rows(path: &Path) -> Result<Vec<Result<ResultRow>>> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| match e.into_kind() {
        csv::ErrorKind::Io(io) => Error::io(path, io),
        other => Error::Usage(format!("{}: {other:?}", path.display())),
    })?;
    let header = reader
        .headers()
        .map_err(|e| Error::Usage(format!("{}: {e}", path.display())))?
        .clone();
    if let Some(missing) = COLUMNS.split(',').find(|c| !header.iter().any(|h| h == *c)) {
        let hint = if missing == "format_version" {
            " (written by a softbed before results.csv had a version): run the sweep into a new folder"
        } else {
            ""
        };
        return Err(Error::Usage(format!(
            "{}: no column `{missing}`{hint}",
            path.display()
        )));
    }
    Ok(reader
        .deserialize::<ResultRow>()
        .map(|r| {
            let line = |p: Option<&csv::Position>| {
                p.map_or(String::new(), |p| format!(" line {}", p.line()))
            };
            let row = r.map_err(|e| {
                Error::Usage(format!("{}:{}: {e}", path.display(), line(e.position())))
            })?;
            if row.format_version != RESULTS_VERSION {
                return Err(Error::Usage(format!(
                    "{}: a row of format_version {}, where this build reads {RESULTS_VERSION}",
                    path.display(),
                    row.format_version
                )));
            }
            Ok(row)
        })
        .collect())
}

/// What sweep.json holds: the sweep a results.csv came from and the lengths its analysis needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepMeta {
    /// `RESULTS_VERSION`.
    pub format_version: u64,
    /// The sweep file and its base scene.
    pub sweep: PathBuf,
    pub scene: PathBuf,
    /// The bed's length along the flow (Delta P / length is the pressure gradient).
    pub length: f64,
    /// D of K_t = C D^2 Phi^3, and C.
    pub diameter: f64,
    pub c: f64,
}

/// Writes `dir/sweep.json` (atomically).
pub fn write_sweep_meta(dir: &Path, meta: &SweepMeta) -> Result<()> {
    io::write_json(&dir.join("sweep.json"), meta)
}

/// A sweep folder's sweep.json; refused, naming the file and the key, if a key is missing or its
/// version is not this build's.
pub fn read_sweep_meta(dir: &Path) -> Result<SweepMeta> {
    let path = dir.join("sweep.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Usage(format!("{}: not JSON: {e}", path.display())))?;
    super::check_version(&path, &value, RESULTS_VERSION)?;
    serde_json::from_value(value).map_err(|e| Error::Usage(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> ResultRow {
        ResultRow {
            status: "failed: the reason".into(),
            ..ResultRow::of_point(0.5, 50.0, Some(2))
        }
    }

    fn written(name: &str, text: &str) -> std::path::PathBuf {
        let path = std::env::temp_dir().join(format!("softbed-{}-{name}.csv", std::process::id()));
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn rows_are_written_in_the_order_of_the_columns_and_read_back() {
        let path = written("results", "");
        write_results(&path, [&row()]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(COLUMNS));
        assert_eq!(
            lines.next(),
            Some("1,0.5,50.0,100.0,,,,,,,,,,,2,failed: the reason,,")
        );
        let back = read_results(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(back.len(), 1);
        assert!(back[0].failed() && back[0].seed == Some(2) && back[0].darcy_flux.is_none());
    }

    #[test]
    fn a_file_of_another_layout_or_a_bad_row_is_refused_naming_it() {
        let unversioned = COLUMNS.strip_prefix("format_version,").unwrap();
        let path = written(
            "old",
            &format!("{unversioned}\n0.5,50,100,,,,,,,,,,,2,ok,,\n"),
        );
        let e = read_results(&path).unwrap_err().to_string();
        assert!(e.contains("old.csv: no column `format_version`"), "{e}");
        let short = COLUMNS.replace(",min_surface_stretch", "");
        std::fs::write(&path, format!("{short}\n")).unwrap();
        let e = read_results(&path).unwrap_err().to_string();
        assert!(e.contains("no column `min_surface_stretch`"), "{e}");
        let good = "1,0.5,50.0,100.0,,,,,,,,,,,2,ok,,";
        std::fs::write(
            &path,
            format!("{COLUMNS}\n{}\n", good.replacen('1', "2", 1)),
        )
        .unwrap();
        let e = read_results(&path).unwrap_err().to_string();
        assert!(
            e.contains("a row of format_version 2, where this build reads 1"),
            "{e}"
        );
        std::fs::write(&path, format!("{COLUMNS}\n{good}\n1,0.5\n")).unwrap();
        let e = read_results(&path).unwrap_err().to_string();
        let _ = std::fs::remove_file(&path);
        assert!(e.contains("old.csv: line 3"), "{e}");
    }
}
