//! Several sweeps side by side (`softbed analyze DIR DIR ...`): the same points of beds of other
//! sizes, seeds or anchorings, matched by G, Delta P and seed. For each point k / K_t in every
//! sweep and its relative difference from the first sweep's; `compare.csv` (one line per sweep and
//! point, for spreadsheets and plotting tools), `compare.md` (one line per point), `compare.json`
//! and `compare_k.png` (k / K_t against beta, one series per sweep).

use crate::error::{Error, Result};
use crate::io::{self, plot};
use crate::outputs::ResultRow;
use std::path::{Path, PathBuf};

/// One sweep folder's rows, under its label.
struct Sweep {
    label: String,
    rows: Vec<ResultRow>,
}

/// A point that every compared sweep finished, and how far they are apart.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Shared {
    pub shear_modulus: f64,
    pub pressure_drop: f64,
    pub beta: f64,
    /// k / K_t in each sweep, in the order given.
    pub k_over_kt: Vec<f64>,
    /// Each sweep's status of the point ("ok", "not steady", "stopped at time.max_steps").
    pub status: Vec<String>,
    /// The largest |k / K_t - first's| / first's over the other sweeps.
    pub largest_difference: f64,
}

impl Shared {
    /// k / K_t in each sweep, with the status where it is not "ok".
    pub fn cells(&self) -> Vec<String> {
        self.k_over_kt
            .iter()
            .zip(&self.status)
            .map(|(k, st)| match st.as_str() {
                "ok" => format!("{k:.4e}"),
                _ => format!("{k:.4e} ({st})"),
            })
            .collect()
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// The sweeps' labels (folder names), in the order given.
    pub sweeps: Vec<String>,
    pub shared: Vec<Shared>,
    /// Points finished in some sweeps but not all: (G, Delta P, the labels that lack it).
    pub unmatched: Vec<(f64, f64, Vec<String>)>,
}

/// One line of compare.csv.
#[derive(serde::Serialize)]
struct Line<'a> {
    sweep: &'a str,
    shear_modulus: f64,
    pressure_drop: f64,
    beta: f64,
    seed: Option<u64>,
    darcy_flux: Option<f64>,
    permeability: Option<f64>,
    k_over_kt: Option<f64>,
    porosity: Option<f64>,
    status: &'a str,
    /// (k / K_t - the first sweep's) / the first sweep's, at the same point.
    k_over_kt_vs_first: Option<f64>,
}

/// Reads each folder's results.csv; labels are the folders' names, or their paths where two
/// names are alike.
fn read(dirs: &[PathBuf]) -> Result<Vec<Sweep>> {
    let names: Vec<String> = dirs
        .iter()
        .map(|d| {
            d.file_name()
                .map_or_else(|| d.display().to_string(), |n| n.to_string_lossy().into())
        })
        .collect();
    dirs.iter()
        .zip(&names)
        .map(|(d, name)| {
            let alike = names.iter().filter(|n| *n == name).count() > 1;
            let rows = crate::outputs::read_results(&d.join("results.csv"))?;
            Ok(Sweep {
                label: if alike {
                    d.display().to_string()
                } else {
                    name.clone()
                },
                rows: rows.into_iter().filter(|r| !r.failed()).collect(),
            })
        })
        .collect()
}

impl Sweep {
    /// This sweep's row of the point (G, Delta P, seed) that `r` is a row of.
    fn row_of(&self, r: &ResultRow) -> Option<&ResultRow> {
        let key = r.point().key();
        self.rows.iter().find(|x| x.point().key() == key)
    }
}

/// Compares the sweeps in `dirs` (at least two) and writes compare.csv, compare.md,
/// compare.json and compare_k.png into `out`.
pub fn compare(dirs: &[PathBuf], out: &Path) -> Result<Comparison> {
    if dirs.len() < 2 {
        return Err(Error::Usage(
            "comparing sweeps needs at least two sweep folders".into(),
        ));
    }
    let sweeps = read(dirs)?;
    let first = &sweeps[0];
    let mut shared = Vec::new();
    let mut unmatched = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for r in sweeps.iter().flat_map(|s| &s.rows) {
        if !seen.insert(r.point().key()) {
            continue;
        }
        let found: Vec<Option<&ResultRow>> = sweeps.iter().map(|s| s.row_of(r)).collect();
        let lacking: Vec<String> = sweeps
            .iter()
            .zip(&found)
            .filter(|(_, f)| f.is_none())
            .map(|(s, _)| s.label.clone())
            .collect();
        if !lacking.is_empty() {
            unmatched.push((r.shear_modulus, r.pressure_drop, lacking));
            continue;
        }
        let rows: Vec<&ResultRow> = found.into_iter().flatten().collect();
        let k: Vec<f64> = rows
            .iter()
            .map(|x| x.k_over_kt.unwrap_or(f64::NAN))
            .collect();
        let largest_difference = k[1..]
            .iter()
            .map(|v| ((v - k[0]) / k[0]).abs())
            .fold(0.0, f64::max);
        shared.push(Shared {
            shear_modulus: r.shear_modulus,
            pressure_drop: r.pressure_drop,
            beta: r.beta,
            k_over_kt: k,
            status: rows.iter().map(|x| x.status.clone()).collect(),
            largest_difference,
        });
    }
    shared.sort_by(|a, b| a.beta.total_cmp(&b.beta));
    let c = Comparison {
        sweeps: sweeps.iter().map(|s| s.label.clone()).collect(),
        shared,
        unmatched,
    };
    write_csv(&sweeps, first, &out.join("compare.csv"))?;
    io::write_atomic(&out.join("compare.md"), markdown(&c).as_bytes())?;
    let json = serde_json::to_vec_pretty(&c).expect("a comparison serialises");
    io::write_atomic(&out.join("compare.json"), &json)?;
    figure(&sweeps, &out.join("compare_k.png"))?;
    Ok(c)
}

fn write_csv(sweeps: &[Sweep], first: &Sweep, path: &Path) -> Result<()> {
    let lines = sweeps.iter().flat_map(|s| {
        s.rows.iter().map(|r| {
            let base = first.row_of(r);
            Line {
                sweep: &s.label,
                shear_modulus: r.shear_modulus,
                pressure_drop: r.pressure_drop,
                beta: r.beta,
                seed: r.seed,
                darcy_flux: r.darcy_flux,
                permeability: r.permeability,
                k_over_kt: r.k_over_kt,
                porosity: r.porosity,
                status: &r.status,
                k_over_kt_vs_first: base
                    .and_then(|b| Some((r.k_over_kt? - b.k_over_kt?) / b.k_over_kt?)),
            }
        })
    });
    let csv = io::csv_bytes(lines, None, path)?;
    io::write_atomic(path, &csv)
}

/// One line per shared point: beta, G, Delta P, k / K_t in each sweep and the largest
/// difference from the first.
fn markdown(c: &Comparison) -> String {
    let mut s = format!(
        "| beta | G | Delta P | {} | largest difference from {} |\n|---:|---:|---:|{}---:|\n",
        c.sweeps.join(" | "),
        c.sweeps[0],
        "---:|".repeat(c.sweeps.len())
    );
    for p in &c.shared {
        let cells: Vec<String> = p.cells();
        s += &format!(
            "| {:.4} | {} | {} | {} | {:.2}% |\n",
            p.beta,
            p.shear_modulus,
            p.pressure_drop,
            cells.join(" | "),
            100.0 * p.largest_difference
        );
    }
    if !c.unmatched.is_empty() {
        s.push('\n');
    }
    for (g, dp, lacking) in &c.unmatched {
        s += &format!(
            "G {g} Delta P {dp}: not finished in {}  \n",
            lacking.join(", ")
        );
    }
    s
}

fn figure(sweeps: &[Sweep], path: &Path) -> Result<()> {
    let series: Vec<plot::Series> = sweeps
        .iter()
        .map(|s| plot::Series {
            name: &s.label,
            points: s
                .rows
                .iter()
                .filter_map(|r| Some((r.beta, r.k_over_kt?)))
                .collect(),
            style: plot::Style::Points,
        })
        .collect();
    plot::png(
        path,
        &plot::Figure {
            title: "Permeability against beta, sweeps side by side",
            x_label: "beta = Delta P / G",
            y_label: "k / K_t",
            log_x: true,
            log_y: false,
        },
        &series,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(g: f64, dp: f64, k: f64) -> ResultRow {
        ResultRow {
            k_over_kt: Some(k),
            status: "ok".into(),
            ..ResultRow::of_point(g, dp, Some(1))
        }
    }

    #[test]
    fn points_are_matched_by_g_delta_p_and_seed_and_the_difference_is_from_the_first() {
        let dir = std::env::temp_dir().join(format!("softbed-{}-compare", std::process::id()));
        let (a, b) = (dir.join("small"), dir.join("large"));
        let write = |d: &Path, rows: &[ResultRow]| {
            std::fs::create_dir_all(d).unwrap();
            crate::outputs::write_results(&d.join("results.csv"), rows).unwrap();
        };
        write(&a, &[row(1.0, 0.5, 0.060), row(1.0, 5.0, 0.062)]);
        write(&b, &[row(1.0, 5.0, 0.0651), row(50.0, 5.0, 0.07)]);
        let c = compare(&[a, b], &dir.join("out")).unwrap();
        assert_eq!(c.sweeps, vec!["small", "large"]);
        assert_eq!(c.shared.len(), 1);
        assert!((c.shared[0].largest_difference - 0.05).abs() < 1e-12);
        assert_eq!(c.unmatched.len(), 2);
        let md = std::fs::read_to_string(dir.join("out/compare.md")).unwrap();
        assert!(
            md.contains("| 5.0000 | 1 | 5 | 6.2000e-2 | 6.5100e-2 | 5.00% |"),
            "{md}"
        );
        let csv = std::fs::read_to_string(dir.join("out/compare.csv")).unwrap();
        assert_eq!(csv.lines().count(), 5, "{csv}");
        assert!(dir.join("out/compare_k.png").is_file());
        assert!(dir.join("out/compare.json").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
