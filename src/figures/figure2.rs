//! Figure 2 of the paper from a sweep's results.csv: the Darcy flux q against Delta P / L for each
//! G, and k / K_t against beta = Delta P / G with the theory curve f(beta) (K_t = C D^2 Phi^3, so
//! the theory says k / K_t = f(beta)); and the collapse measure: the spread of k / K_t across G at
//! equal beta.

use super::channel_fit::{self, ChannelFit};
use super::transients::{self, Transients};
use crate::error::{Error, Result};
use crate::io::{self, plot};
use crate::outputs::{ResultRow, SweepMeta};
use crate::theory::channel;
use std::path::Path;

#[derive(Debug, Clone, serde::Serialize)]
pub struct Collapse {
    /// Values of beta reached by two or more G, with the relative spread (max - min) / mean of
    /// k / K_t across them.
    pub groups: Vec<(f64, usize, f64)>,
    pub mean_spread: f64,
    pub max_spread: f64,
    /// Points taken from a twin at equal beta (src/sweep.rs), left out of the groups: their k /
    /// K_t is their twin's by construction.
    pub taken: usize,
}

/// Darcy's law at one G: the least-squares slope n of ln q against ln Delta P (n = 1: Darcy; n > 1:
/// the flux grows faster than the drive, the bed opens), and k at the largest Delta P over k at the
/// smallest.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DarcyFit {
    pub shear_modulus: f64,
    pub points: usize,
    pub exponent: f64,
    pub k_ratio: f64,
}

/// What `analyze` measures from a sweep (written to figure2.json).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Figure2 {
    pub collapse: Collapse,
    /// Fitted over the steady points (and rigid ones).
    pub darcy: Vec<DarcyFit>,
    /// Fitted over the points that reached time.max_time without a steady state: Darcy's law at
    /// that time, a transient's, kept apart from `darcy`.
    pub darcy_at_max_time: Vec<DarcyFit>,
    /// (G, Delta P, q_change) of the points not steady at time.max_time: plotted apart and left
    /// out of `darcy`.
    pub not_steady: Vec<(f64, f64, f64)>,
    /// (G, Delta P) of the points stopped at time.max_steps before time.max_time: transients,
    /// plotted apart and left out of both fits.
    pub cut: Vec<(f64, f64)>,
    /// The channel theory against the steady points run (`channel_fit`).
    pub channel: Option<ChannelFit>,
    /// k / K_t at fixed G t / mu from each point's history (`transients`).
    pub transients: Transients,
    /// The point run whose solid surface is compressed the most, and its picture.
    pub most_deformed: Option<MostDeformed>,
}

/// The point run (not taken from a twin, not failed) with the smallest surface stretch, its
/// field picture drawn from the checkpoint in its folder.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MostDeformed {
    pub shear_modulus: f64,
    pub pressure_drop: f64,
    pub seed: Option<u64>,
    pub beta: f64,
    pub min_surface_stretch: f64,
    /// Its results.csv status: "ok" (steady), "not steady" or cut at time.max_steps.
    pub status: String,
    /// `PICTURE` in the sweep folder: tr B, the solid outlined.
    pub picture: String,
}

/// The file `analyze` draws the most deformed point into.
const PICTURE: &str = "fields_most_deformed.png";

/// Draws the most deformed point's tr B into `dir/PICTURE`; none when no point run has a
/// surface (rigid sweeps) or its folder has no checkpoint.
fn most_deformed(dir: &Path, rows: &[ResultRow]) -> Result<Option<MostDeformed>> {
    let run = rows
        .iter()
        .filter(|r| !r.failed() && r.taken_from.is_none());
    let Some((row, stretch)) = run
        .filter_map(|r| r.min_surface_stretch.map(|s| (r, s)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return Ok(None);
    };
    let point = dir.join("points").join(crate::outputs::point_dir_name(
        row.shear_modulus,
        row.pressure_drop,
        row.seed,
    ));
    if !point.join("checkpoint.json").is_file() {
        return Ok(None);
    }
    crate::run::picture_of_run(
        &point,
        crate::run::PictureField::BTrace,
        Some(&dir.join(PICTURE)),
    )?;
    Ok(Some(MostDeformed {
        shear_modulus: row.shear_modulus,
        pressure_drop: row.pressure_drop,
        seed: row.seed,
        beta: row.beta,
        min_surface_stretch: stretch,
        status: row.status.clone(),
        picture: PICTURE.into(),
    }))
}

/// The Darcy fit of each G with two or more values of Delta P; `points` are (G, Delta P, q). Points
/// at the same G and Delta P (the defect realisations of a sweep over seeds) count as one, the
/// geometric mean of their q; a Delta P with fewer realisations than the most at that G (one
/// not steady in some) is left out, so that the fit compares the same beds at every Delta P.
pub fn darcy_fits(points: &[(f64, f64, f64)]) -> Vec<DarcyFit> {
    let mut gs: Vec<f64> = points.iter().map(|p| p.0).collect();
    gs.sort_by(f64::total_cmp);
    gs.dedup();
    gs.into_iter()
        .filter_map(|g| {
            let mut all: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.0 == g && p.1 > 0.0 && p.2 > 0.0)
                .map(|p| (p.1, p.2))
                .collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0));
            let most = all
                .chunk_by(|a, b| a.0 == b.0)
                .map(<[_]>::len)
                .max()
                .unwrap_or(0);
            let v: Vec<(f64, f64)> = all
                .chunk_by(|a, b| a.0 == b.0)
                .filter(|same| same.len() == most)
                .map(|same| {
                    let n = same.len() as f64;
                    let ln_q = same.iter().map(|p| p.1.ln()).sum::<f64>() / n;
                    (same[0].0, ln_q.exp())
                })
                .collect();
            if v.len() < 2 {
                return None;
            }
            let n = v.len() as f64;
            let (mx, my) = v.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
                (a + x.ln() / n, b + y.ln() / n)
            });
            let (sxy, sxx) = v.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
                let dx = x.ln() - mx;
                (a + dx * (y.ln() - my), b + dx * dx)
            });
            let (first, last) = (v[0], v[v.len() - 1]);
            Some(DarcyFit {
                shear_modulus: g,
                points: v.len(),
                exponent: sxy / sxx,
                k_ratio: (last.1 / last.0) / (first.1 / first.0),
            })
        })
        .collect()
}

/// How a point ended, as results.csv says.
#[derive(Debug, Clone, Copy, PartialEq)]
enum End {
    /// Steady (a soft point), or solved (a rigid one): status "ok".
    Steady,
    /// Reached time.max_time without a steady state, q still changing by `q_change`.
    NotSteady { q_change: f64 },
    /// Stopped at time.max_steps before time.max_time.
    Cut,
}

struct Pt {
    g: f64,
    dp: f64,
    beta: f64,
    q: f64,
    k_over_kt: f64,
    end: End,
    /// Taken from a twin at equal beta, not run.
    taken: bool,
    seed: Option<u64>,
}

impl Pt {
    fn steady(&self) -> bool {
        self.end == End::Steady
    }
    fn cut(&self) -> bool {
        self.end == End::Cut
    }
    fn not_steady(&self) -> bool {
        matches!(self.end, End::NotSteady { .. })
    }
}

/// The sweep's results.csv rows, its finished points and its sweep.json.
fn read(dir: &Path) -> Result<(Vec<ResultRow>, Vec<Pt>, SweepMeta)> {
    let path = dir.join("results.csv");
    let rows = crate::outputs::read_results(&path)?;
    let meta = crate::outputs::read_sweep_meta(dir)?;
    let pts: Vec<Pt> = rows
        .iter()
        .filter(|r| !r.failed())
        .map(|r| Pt {
            g: r.shear_modulus,
            dp: r.pressure_drop,
            beta: r.beta,
            q: r.darcy_flux.unwrap_or(f64::NAN),
            k_over_kt: r.k_over_kt.unwrap_or(f64::NAN),
            end: if r.cut() {
                End::Cut
            } else if r.status == "ok" {
                End::Steady
            } else {
                End::NotSteady {
                    q_change: r.q_change.unwrap_or(f64::NAN),
                }
            },
            taken: r.taken_from.is_some(),
            seed: r.seed,
        })
        .collect();
    if pts.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no finished points to analyse",
            path.display()
        )));
    }
    Ok((rows, pts, meta))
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
        taken: 0,
    }
}

/// The legends of the points plotted apart from their G's series.
const CUT_LABEL: &str = "stopped at max_steps (transient)";
const NOT_STEADY_LABEL: &str = "not steady at max_time";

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
    /// The theory with the pressure drop across one lattice cell (`channel_fit`).
    theory_f_cell: f64,
    /// Not steady at time.max_time (left out of the Darcy fits).
    not_steady: bool,
    /// Stopped at time.max_steps before time.max_time (a transient, not in the fits).
    stopped_at_max_steps: bool,
}

/// Writes figure2.csv, figure2_q.png, figure2_k.png and figure2.json (the collapse measure, the
/// Darcy fit of each G over its steady points and apart over the points not steady at
/// time.max_time, and the channel theory's fit) into `dir`; with the points' histories,
/// figure2_times.csv and .png (`transients`).
pub fn analyze(dir: &Path) -> Result<Figure2> {
    let (results, pts, meta) = read(dir)?;
    let cells = meta.length / meta.diameter;
    let rows = pts.iter().map(|p| Figure2Row {
        shear_modulus: p.g,
        pressure_drop: p.dp,
        pressure_gradient: p.dp / meta.length,
        darcy_flux: p.q,
        beta: p.beta,
        k_over_kt: p.k_over_kt,
        theory_f_beta: channel::f(p.beta),
        theory_f_cell: channel::f(p.beta / cells),
        not_steady: p.not_steady(),
        stopped_at_max_steps: p.cut(),
    });
    let csv = io::csv_bytes(rows, None, &dir.join("figure2.csv"))?;
    io::write_atomic(&dir.join("figure2.csv"), &csv)?;
    let by_g = ByModulus::of(&pts);
    let channel = channel_fit::fit(
        &pts.iter()
            .filter(|p| p.steady() && !p.taken)
            .map(|p| (p.beta, p.k_over_kt))
            .collect::<Vec<_>>(),
        cells,
    );
    q_figure(dir, &pts, &by_g, meta.length)?;
    k_figure(dir, &pts, &by_g, cells, channel.as_ref())?;
    let f = Figure2 {
        collapse: Collapse {
            taken: pts.iter().filter(|p| p.taken).count(),
            ..collapse(&triples(&pts, |p| !p.taken, |p| (p.g, p.beta, p.k_over_kt)))
        },
        darcy: darcy_fits(&triples(&pts, Pt::steady, |p| (p.g, p.dp, p.q))),
        darcy_at_max_time: darcy_fits(&triples(&pts, Pt::not_steady, |p| (p.g, p.dp, p.q))),
        not_steady: pts
            .iter()
            .filter_map(|p| match p.end {
                End::NotSteady { q_change } => Some((p.g, p.dp, q_change)),
                _ => None,
            })
            .collect(),
        cut: pts
            .iter()
            .filter(|p| p.cut())
            .map(|p| (p.g, p.dp))
            .collect(),
        channel,
        transients: transients::draw(dir, &results)?,
        most_deformed: most_deformed(dir, &results)?,
    };
    io::write_json(&dir.join("figure2.json"), &f)?;
    Ok(f)
}

/// `f` of the points that `keep`.
fn triples(
    pts: &[Pt],
    keep: impl Fn(&Pt) -> bool,
    f: impl Fn(&Pt) -> (f64, f64, f64),
) -> Vec<(f64, f64, f64)> {
    pts.iter().filter(|p| keep(p)).map(f).collect()
}

/// The moduli of a sweep, each with its legend.
struct ByModulus {
    moduli: Vec<f64>,
    names: Vec<String>,
}

impl ByModulus {
    fn of(pts: &[Pt]) -> Self {
        let mut moduli: Vec<f64> = pts.iter().map(|p| p.g).collect();
        moduli.sort_by(f64::total_cmp);
        moduli.dedup();
        let names = moduli.iter().map(|g| format!("G = {g}")).collect();
        ByModulus { moduli, names }
    }

    /// One series per G of its steady points, in the order of x; then the points not steady and
    /// the ones cut, each as one series of points.
    fn series<'a>(
        &'a self,
        pts: &[Pt],
        xy: impl Fn(&Pt) -> (f64, f64),
        style: plot::Style,
    ) -> Vec<plot::Series<'a>> {
        let mut out: Vec<plot::Series> = self
            .moduli
            .iter()
            .zip(&self.names)
            .map(|(&g, name)| {
                let mut v: Vec<(f64, f64)> = pts
                    .iter()
                    .filter(|p| p.g == g && p.steady())
                    .map(&xy)
                    .collect();
                v.sort_by(|a, b| a.0.total_cmp(&b.0));
                plot::Series {
                    name,
                    points: v,
                    style,
                }
            })
            .collect();
        for (name, keep) in [
            (NOT_STEADY_LABEL, Pt::not_steady as fn(&Pt) -> bool),
            (CUT_LABEL, Pt::cut),
        ] {
            let points: Vec<(f64, f64)> = pts.iter().filter(|p| keep(p)).map(&xy).collect();
            if !points.is_empty() {
                out.push(plot::Series {
                    name,
                    points,
                    style: plot::Style::Points,
                });
            }
        }
        out
    }
}

/// The range of k / K_t over the seeds of each steady (G, Delta P) run with two or more seeds, as
/// `plot::Style::Range` pairs (beta, lowest), (beta, highest).
fn seed_ranges(pts: &[Pt]) -> Vec<(f64, f64)> {
    let mut groups: Vec<((f64, f64), Vec<&Pt>)> = Vec::new();
    for p in pts.iter().filter(|p| p.steady() && p.seed.is_some()) {
        match groups.iter_mut().find(|(k, _)| *k == (p.g, p.dp)) {
            Some((_, v)) => v.push(p),
            None => groups.push(((p.g, p.dp), vec![p])),
        }
    }
    let mut out = Vec::new();
    for (_, v) in groups.iter().filter(|(_, v)| v.len() > 1) {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.k_over_kt), b.max(p.k_over_kt))
            });
        out.extend([(v[0].beta, lo), (v[0].beta, hi)]);
    }
    out
}

/// figure2_q.png: q against Delta P / L.
fn q_figure(dir: &Path, pts: &[Pt], by_g: &ByModulus, length: f64) -> Result<()> {
    let series = by_g.series(pts, |p| (p.dp / length, p.q), plot::Style::Line);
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
    )
}

/// figure2_k.png: k / K_t against beta with the theory's f for the bed's Delta P and for the
/// pressure drop across one of the `cells` lattice cells along the flow, and the best fit.
fn k_figure(
    dir: &Path,
    pts: &[Pt],
    by_g: &ByModulus,
    cells: f64,
    fit: Option<&ChannelFit>,
) -> Result<()> {
    let mut series = by_g.series(pts, |p| (p.beta, p.k_over_kt), plot::Style::Points);
    let (bmin, bmax) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.beta), b.max(p.beta))
    });
    let curve = |scale: f64, amplitude: f64| -> Vec<(f64, f64)> {
        (0..=60)
            .map(|i| bmin * (bmax / bmin).powf(i as f64 / 60.0))
            .map(|b| (b, amplitude * channel::f(b / scale)))
            .collect()
    };
    series.push(plot::Series {
        name: "theory f(beta), the bed's Delta P",
        points: curve(1.0, 1.0),
        style: plot::Style::Line,
    });
    series.push(plot::Series {
        name: "theory f(beta), Delta P across one lattice cell",
        points: curve(cells, 1.0),
        style: plot::Style::Line,
    });
    let ranges = seed_ranges(pts);
    if !ranges.is_empty() {
        series.push(plot::Series {
            name: "range over the defect realisations (seeds)",
            points: ranges,
            style: plot::Style::Range,
        });
    }
    if let Some(best) = fit.map(|c| c.best) {
        series.push(plot::Series {
            name: "A f(beta / s), fitted (figure2.json channel.best)",
            points: curve(best.stiffness, best.amplitude),
            style: plot::Style::Line,
        });
    }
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
    )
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

    #[test]
    fn the_seeds_of_a_point_give_its_range() {
        let pt = |dp: f64, k: f64, seed: u64, end: End| Pt {
            g: 1.0,
            dp,
            beta: dp,
            q: k,
            k_over_kt: k,
            end,
            taken: false,
            seed: Some(seed),
        };
        let pts = [
            pt(2.0, 0.06, 1, End::Steady),
            pt(2.0, 0.05, 2, End::Steady),
            pt(2.0, 0.07, 3, End::NotSteady { q_change: 1e-3 }),
            pt(4.0, 0.06, 1, End::Steady),
        ];
        // Of the steady seeds only; one seed alone has no range.
        assert_eq!(seed_ranges(&pts), vec![(2.0, 0.05), (2.0, 0.06)]);
    }

    #[test]
    fn darcy_fit_recovers_a_power_law() {
        // q = 3 dP^1.5 at G = 1 (k grows by 4^0.5 = 2 from dP 1 to 4); q = 2 dP at G = 50.
        let mut pts = Vec::new();
        for dp in [1.0, 2.0, 4.0] {
            pts.push((1.0, dp, 3.0 * f64::powf(dp, 1.5)));
            pts.push((50.0, dp, 2.0 * dp));
        }
        pts.push((6.0, 1.0, 1.0));
        let f = darcy_fits(&pts);
        assert_eq!(f.len(), 2, "G = 6 has one point only");
        assert!((f[0].exponent - 1.5).abs() < 1e-12 && (f[0].k_ratio - 2.0).abs() < 1e-12);
        assert!((f[1].exponent - 1.0).abs() < 1e-12 && (f[1].k_ratio - 1.0).abs() < 1e-12);
        // Two realisations at each Delta P, q a factor 2 apart at dP = 4: one point each, the
        // geometric mean (q = dP, and 2 dP / sqrt 2 at dP = 4: exponent 1.25).
        // A Delta P that one realisation did not reach is left out.
        let seeds = [
            (1.0, 1.0, 1.0),
            (1.0, 1.0, 1.0),
            (1.0, 4.0, 4.0),
            (1.0, 4.0, 8.0),
            (1.0, 8.0, 100.0),
        ];
        let f = darcy_fits(&seeds);
        assert_eq!(f[0].points, 2);
        assert!((f[0].exponent - 1.25).abs() < 1e-12, "{}", f[0].exponent);
    }

    #[test]
    fn points_not_steady_or_stopped_at_max_steps_are_left_out_of_the_fits() {
        // q = dP at G = 1, and a transient at dP = 8 with ten times the flux.
        let dir = std::env::temp_dir().join(format!("softbed-{}-figure2-cut", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut csv = format!("{}\n", crate::outputs::COLUMNS);
        for (dp, q, status) in [(1.0, 1.0, "ok"), (2.0, 2.0, "ok"), (4.0, 4.4, "not steady")]
            .into_iter()
            .chain([(8.0, 80.0, crate::outputs::CUT)])
        {
            csv += &format!("1,1,{dp},{dp},{q},{q},{q},0.4,10,false,40,0.001,1,5,1,{status},,\n");
        }
        // A point taken from its twin at equal beta (G 1, dP 1): left out of the collapse, which
        // then has no group.
        csv += "1,2,2,1,2,1,1,0.4,10,true,20,0.001,,,1,ok,G1_dP1_seed1,0.9\n";
        std::fs::write(dir.join("results.csv"), csv).unwrap();
        let meta = crate::outputs::SweepMeta {
            format_version: crate::outputs::RESULTS_VERSION,
            sweep: "sweep.toml".into(),
            scene: "bed.toml".into(),
            length: 1.0,
            diameter: 0.2,
            c: 0.2,
        };
        crate::outputs::write_sweep_meta(&dir, &meta).unwrap();
        let f = analyze(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(f.cut, vec![(1.0, 8.0)]);
        // The point not steady at time.max_time is out of the steady fit (and alone in the one
        // at max_time, which then has none).
        assert_eq!(f.not_steady, vec![(1.0, 4.0, 0.001)]);
        assert_eq!(f.darcy.len(), 1);
        assert!(f.darcy_at_max_time.is_empty());
        assert!(f.collapse.groups.is_empty() && f.collapse.taken == 1);
        assert_eq!(f.darcy[0].points, 2);
        assert!(
            (f.darcy[0].exponent - 1.0).abs() < 1e-12,
            "{}",
            f.darcy[0].exponent
        );
    }
}
