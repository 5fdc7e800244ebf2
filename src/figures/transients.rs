//! Figure 2 at fixed times: k / K_t against beta at G t / mu = 1, 10 and 40, read from each
//! point's history.csv, beside its value at the end (steady or not), so that a reader sees whether
//! a flux that grows faster than the drive is the steady state's or the loading transient's, and
//! at what time a figure taken from a transient would show it. k / K_t at time t is the end's
//! times q(t) / q(end) (K_t and Delta P do not change in a run). A point taken from its twin at
//! equal beta reads the twin's history at the same G t / mu.

use crate::error::Result;
use crate::io::{self, plot};
use crate::outputs;
use std::path::Path;

/// The times G t / mu drawn.
pub const TIMES: [f64; 3] = [1.0, 10.0, 40.0];

/// What figure2_times.csv holds, in figure2.json.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Transients {
    /// Points whose history was read.
    pub points: usize,
    /// Points without a history.csv (rigid points, or a folder removed), not drawn.
    pub without_history: usize,
}

/// One line of figure2_times.csv: a point's k / K_t at G t / mu = `time`, or at its end.
#[derive(serde::Serialize)]
struct TimeRow {
    shear_modulus: f64,
    pressure_drop: f64,
    beta: f64,
    g_t_over_mu: f64,
    k_over_kt: f64,
    /// The point's last state (its steady state if it has one).
    at_end: bool,
}

/// q at time `t` of a history (linear between its rows; None past its end or before its start).
pub fn flux_at(history: &[crate::stepper::HistoryRow], t: f64) -> Option<f64> {
    let after = history.iter().position(|r| r.t >= t)?;
    let b = &history[after];
    if after == 0 {
        return (b.t == t).then_some(b.darcy_flux);
    }
    let a = &history[after - 1];
    let w = (t - a.t) / (b.t - a.t);
    Some(a.darcy_flux + w * (b.darcy_flux - a.darcy_flux))
}

/// The rows of one results row: k / K_t at each of `TIMES` the run reached, and at its end.
fn rows_of(dir: &Path, r: &outputs::ResultRow) -> Result<Option<Vec<TimeRow>>> {
    let run = dir.join("points").join(r.run_dir_name());
    let path = run.join("history.csv");
    let (Some(k_end), true) = (r.k_over_kt, path.exists()) else {
        return Ok(None);
    };
    let history = outputs::read_history(&path)?;
    let summary = outputs::read_summary(&run)?;
    let (Some(last), Some(soft)) = (history.last(), summary.soft.as_ref()) else {
        return Ok(None);
    };
    let relax = summary.viscosity / soft.shear_modulus;
    let row = |g_t_over_mu: f64, k_over_kt: f64, at_end: bool| TimeRow {
        shear_modulus: r.shear_modulus,
        pressure_drop: r.pressure_drop,
        beta: r.beta,
        g_t_over_mu,
        k_over_kt,
        at_end,
    };
    let mut out: Vec<TimeRow> = TIMES
        .iter()
        .filter_map(|&time| {
            flux_at(&history, time * relax).map(|q| row(time, k_end * q / last.darcy_flux, false))
        })
        .collect();
    out.push(row(last.t / relax, k_end, true));
    Ok(Some(out))
}

/// Writes figure2_times.csv and figure2_times.png into the sweep folder `dir` from its
/// results.csv rows `results` and the points' histories.
pub fn draw(dir: &Path, results: &[outputs::ResultRow]) -> Result<Transients> {
    let (mut rows, mut t) = (Vec::new(), Transients::default());
    for r in results.iter().filter(|r| !r.failed()) {
        match rows_of(dir, r)? {
            Some(v) => {
                t.points += 1;
                rows.extend(v);
            }
            None => t.without_history += 1,
        }
    }
    if rows.is_empty() {
        return Ok(t);
    }
    let csv_path = dir.join("figure2_times.csv");
    let csv = io::csv_bytes(&rows, None, &csv_path)?;
    io::write_atomic(&csv_path, &csv)?;
    let names: Vec<String> = TIMES.iter().map(|x| format!("G t / mu = {x}")).collect();
    let mut series: Vec<plot::Series> = TIMES
        .iter()
        .zip(&names)
        .map(|(&time, name)| plot::Series {
            name,
            points: sorted(&rows, |r| !r.at_end && r.g_t_over_mu == time),
            style: plot::Style::Line,
        })
        .collect();
    series.push(plot::Series {
        name: "at the end (steady, or the last step)",
        points: sorted(&rows, |r| r.at_end),
        style: plot::Style::Points,
    });
    plot::png(
        &dir.join("figure2_times.png"),
        &plot::Figure {
            title: "Permeability against beta at fixed G t / mu",
            x_label: "beta = Delta P / G",
            y_label: "k / K_t",
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    Ok(t)
}

/// (beta, k / K_t) of the rows that `keep`, in the order of beta.
fn sorted(rows: &[TimeRow], keep: impl Fn(&TimeRow) -> bool) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| keep(r))
        .map(|r| (r.beta, r.k_over_kt))
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flux_between_two_rows_is_their_linear_mean() {
        let row = |t: f64, q: f64| crate::stepper::HistoryRow {
            t,
            darcy_flux: q,
            ..crate::stepper::HistoryRow::default()
        };
        let h = [row(0.5, 1.0), row(1.5, 3.0), row(4.0, 3.5)];
        assert_eq!(flux_at(&h, 1.0), Some(2.0));
        assert_eq!(flux_at(&h, 4.0), Some(3.5));
        assert_eq!(flux_at(&h, 0.5), Some(1.0));
        assert_eq!(flux_at(&h, 0.2), None);
        assert_eq!(flux_at(&h, 4.5), None);
    }
}
