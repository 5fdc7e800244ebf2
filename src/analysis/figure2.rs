//! Figure 2 of the paper from a sweep's results.csv: the Darcy flux q against Delta P / L for each
//! G, and k / K_t against beta = Delta P / G with the theory curve f(beta) (K_t = C D^2 Phi^3, so
//! the theory says k / K_t = f(beta)); and the collapse measure: the spread of k / K_t across G at
//! equal beta.

use crate::error::{Error, Result};
use crate::io::{self, plot};
use crate::theory::channel;
use std::path::Path;

#[derive(Debug, Clone, serde::Serialize)]
pub struct Collapse {
    /// Values of beta reached by two or more G, with the relative spread (max - min) / mean of
    /// k / K_t across them.
    pub groups: Vec<(f64, usize, f64)>,
    pub mean_spread: f64,
    pub max_spread: f64,
}

struct Pt {
    g: f64,
    dp: f64,
    beta: f64,
    q: f64,
    k_over_kt: f64,
}

fn read(dir: &Path) -> Result<(Vec<Pt>, f64)> {
    let path = dir.join("results.csv");
    let rows = crate::sweep::read_results(&path)?;
    let meta: serde_json::Value = std::fs::read_to_string(dir.join("sweep.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    let length = meta["length"].as_f64().unwrap_or(1.0);
    let pts: Vec<Pt> = rows
        .iter()
        .filter(|r| !r.failed())
        .map(|r| Pt {
            g: r.shear_modulus,
            dp: r.pressure_drop,
            beta: r.beta,
            q: r.darcy_flux.unwrap_or(f64::NAN),
            k_over_kt: r.k_over_kt.unwrap_or(f64::NAN),
        })
        .collect();
    if pts.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no finished points to analyse",
            path.display()
        )));
    }
    Ok((pts, length))
}

pub fn collapse(points: &[(f64, f64, f64)]) -> Collapse {
    // (G, beta, k/K_t); equal beta to 1e-9 relative.
    let mut groups: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    for &(g, beta, k) in points {
        match groups
            .iter_mut()
            .find(|(b, _)| (b - beta).abs() <= 1e-9 * beta.abs())
        {
            Some((_, v)) => v.push((g, k)),
            None => groups.push((beta, vec![(g, k)])),
        }
    }
    let mut out = Vec::new();
    for (beta, v) in groups {
        let mut gs: Vec<f64> = v.iter().map(|x| x.0).collect();
        gs.sort_by(f64::total_cmp);
        gs.dedup();
        if gs.len() < 2 {
            continue;
        }
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x.1), b.max(x.1))
            });
        let mean = v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
        out.push((beta, gs.len(), (hi - lo) / mean.abs()));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mean_spread = if out.is_empty() {
        f64::NAN
    } else {
        out.iter().map(|x| x.2).sum::<f64>() / out.len() as f64
    };
    let max_spread = out.iter().map(|x| x.2).fold(f64::NAN, f64::max);
    Collapse {
        groups: out,
        mean_spread,
        max_spread,
    }
}

/// One line of figure2.csv.
#[derive(serde::Serialize)]
struct Figure2Row {
    shear_modulus: f64,
    pressure_drop: f64,
    pressure_gradient: f64,
    darcy_flux: f64,
    beta: f64,
    k_over_kt: f64,
    theory_f_beta: f64,
}

/// Writes figure2.csv, figure2_q.png and figure2_k.png into `dir`; returns the collapse measure.
pub fn analyze(dir: &Path) -> Result<Collapse> {
    let (pts, length) = read(dir)?;
    let rows = pts.iter().map(|p| Figure2Row {
        shear_modulus: p.g,
        pressure_drop: p.dp,
        pressure_gradient: p.dp / length,
        darcy_flux: p.q,
        beta: p.beta,
        k_over_kt: p.k_over_kt,
        theory_f_beta: channel::f(p.beta),
    });
    let csv = io::csv_bytes(rows, None, &dir.join("figure2.csv"))?;
    io::write_atomic(&dir.join("figure2.csv"), &csv)?;
    let mut gs: Vec<f64> = pts.iter().map(|p| p.g).collect();
    gs.sort_by(f64::total_cmp);
    gs.dedup();
    let names: Vec<String> = gs.iter().map(|g| format!("G = {g}")).collect();
    let by_g = |f: &dyn Fn(&Pt) -> (f64, f64)| -> Vec<Vec<(f64, f64)>> {
        gs.iter()
            .map(|&g| {
                let mut v: Vec<(f64, f64)> = pts.iter().filter(|p| p.g == g).map(f).collect();
                v.sort_by(|a, b| a.0.total_cmp(&b.0));
                v
            })
            .collect()
    };
    let q_series = by_g(&|p: &Pt| (p.dp / length, p.q));
    let series: Vec<plot::Series> = names
        .iter()
        .zip(&q_series)
        .map(|(n, v)| plot::Series {
            name: n,
            points: v.clone(),
            style: plot::Style::Line,
        })
        .collect();
    plot::png(
        &dir.join("figure2_q.png"),
        &plot::Figure {
            title: "Darcy flux against the pressure gradient",
            x_label: "Delta P / L",
            y_label: "q",
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    let k_series = by_g(&|p: &Pt| (p.beta, p.k_over_kt));
    let mut series: Vec<plot::Series> = names
        .iter()
        .zip(&k_series)
        .map(|(n, v)| plot::Series {
            name: n,
            points: v.clone(),
            style: plot::Style::Points,
        })
        .collect();
    let (bmin, bmax) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.beta), b.max(p.beta))
    });
    let theory: Vec<(f64, f64)> = (0..=60)
        .map(|i| bmin * (bmax / bmin).powf(i as f64 / 60.0))
        .map(|b| (b, channel::f(b)))
        .collect();
    series.push(plot::Series {
        name: "theory f(beta)",
        points: theory,
        style: plot::Style::Line,
    });
    plot::png(
        &dir.join("figure2_k.png"),
        &plot::Figure {
            title: "Permeability against beta",
            x_label: "beta = Delta P / G",
            y_label: "k / K_t",
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    let c = collapse(
        &pts.iter()
            .map(|p| (p.g, p.beta, p.k_over_kt))
            .collect::<Vec<_>>(),
    );
    io::write_json(&dir.join("collapse.json"), &c)?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collapse_groups_equal_beta_across_moduli() {
        // beta = 2 from (G 0.5, dP 1) and (G 1, dP 2); beta = 1 only from G = 1.
        let c = collapse(&[(0.5, 2.0, 1.0), (1.0, 2.0, 1.2), (1.0, 1.0, 0.9)]);
        assert_eq!(c.groups.len(), 1);
        assert!((c.groups[0].2 - 0.2 / 1.1).abs() < 1e-12);
    }
}
