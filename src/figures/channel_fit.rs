//! The lubrication channel's f against a sweep's steady k / K_t. The paper's f(beta) takes beta
//! across one channel, Delta p / (kappa h0), while its figure uses the whole bed's Delta P over G.
//! Two readings are drawn and compared with kappa h0 = G: Delta p the bed's Delta P, or the drop
//! across one lattice cell along the flow, Delta P D / L. The best stiffness is then fitted: the
//! amplitude k / K_t at small beta is the bed's (the channel has f(0) = 1/12), so each reading
//! is compared as k / K_t = A f(beta / s), A fitted: s = kappa h0 / G when Delta p is the bed's
//! Delta P, and s = cells kappa h0 / G when it is the drop across one of the L / D lattice cells.

use crate::theory::channel;

/// One reading of f against the data: k / K_t = amplitude x f(beta / stiffness).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Reading {
    /// s: kappa h0 / G with Delta p the bed's Delta P; cells kappa h0 / G with one cell's.
    pub stiffness: f64,
    pub amplitude: f64,
    /// Root mean square of ln(data) - ln(A f) over the points.
    pub rms_log_error: f64,
}

/// The channel theory against the data (figure2.json `channel`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ChannelFit {
    pub points: usize,
    /// Lattice cells along the flow, L / D.
    pub cells: f64,
    /// kappa h0 = G, Delta p the bed's Delta P.
    pub bed: Reading,
    /// kappa h0 = G, Delta p the drop across one lattice cell (stiffness `cells`).
    pub cell: Reading,
    /// "bed" or "cell": the reading with the smaller error.
    pub follows: String,
    /// The stiffness that fits best: kappa h0 / G for the bed's Delta P (for one cell's drop,
    /// kappa h0 / G is this over `cells`).
    pub best: Reading,
    /// The best stiffness lies at an end of the range searched, `STIFFNESS_RANGE`: the data do
    /// not bend as f does (a flat or falling k has no finite stiffness).
    pub at_range_end: bool,
}

/// The stiffnesses kappa h0 / G searched.
pub const STIFFNESS_RANGE: (f64, f64) = (1e-4, 1e6);

/// `Reading` at stiffness `s`, the amplitude fitted in ln.
fn reading(points: &[(f64, f64)], s: f64) -> Reading {
    let n = points.len() as f64;
    let logs: Vec<f64> = points
        .iter()
        .map(|&(beta, k)| k.ln() - channel::f(beta / s).ln())
        .collect();
    let mean = logs.iter().sum::<f64>() / n;
    let rms = (logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    Reading {
        stiffness: s,
        amplitude: mean.exp(),
        rms_log_error: rms,
    }
}

/// The fit over (beta, k / K_t) of the steady points, the bed `cells` lattice cells long; None
/// with fewer than two positive points.
pub fn fit(points: &[(f64, f64)], cells: f64) -> Option<ChannelFit> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&(b, k)| b > 0.0 && k > 0.0 && k.is_finite())
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let (bed, cell) = (reading(&pts, 1.0), reading(&pts, cells));
    let best = best_reading(&pts);
    let (lo, hi) = STIFFNESS_RANGE;
    let at_end = |s: f64, end: f64| (s / end).ln().abs() < 1e-3;
    Some(ChannelFit {
        points: pts.len(),
        cells,
        follows: if bed.rms_log_error <= cell.rms_log_error {
            "bed"
        } else {
            "cell"
        }
        .into(),
        at_range_end: at_end(best.stiffness, lo) || at_end(best.stiffness, hi),
        bed,
        cell,
        best,
    })
}

/// The smallest error over `STIFFNESS_RANGE`: on a grid of ln s, then by golden section between
/// the best node's neighbours.
fn best_reading(pts: &[(f64, f64)]) -> Reading {
    let (lo, hi) = (STIFFNESS_RANGE.0.ln(), STIFFNESS_RANGE.1.ln());
    let nodes = 200;
    let at = |l: f64| reading(pts, l.exp());
    let node = |i: usize| lo + (hi - lo) * i as f64 / nodes as f64;
    let i = (0..=nodes)
        .min_by(|&a, &b| {
            at(node(a))
                .rms_log_error
                .total_cmp(&at(node(b)).rms_log_error)
        })
        .unwrap_or(0);
    let (mut a, mut b) = (node(i.saturating_sub(1)), node((i + 1).min(nodes)));
    let r = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let (c, d) = (b - r * (b - a), a + r * (b - a));
        if at(c).rms_log_error < at(d).rms_log_error {
            b = d;
        } else {
            a = c;
        }
    }
    at(0.5 * (a + b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stiffness_and_amplitude_of_a_channel_law_are_recovered() {
        // k / K_t = 0.7 f(beta / 5) over beta = 0.01 to 100.
        let pts: Vec<(f64, f64)> = [0.01, 0.1, 1.0, 3.0, 10.0, 30.0, 100.0]
            .iter()
            .map(|&b| (b, 0.7 * channel::f(b / 5.0)))
            .collect();
        let f = fit(&pts, 8.0).unwrap();
        approx::assert_relative_eq!(f.best.stiffness, 5.0, max_relative = 1e-6);
        approx::assert_relative_eq!(f.best.amplitude, 0.7, max_relative = 1e-6);
        assert!(f.best.rms_log_error < 1e-8 && !f.at_range_end);
        // Stiffness 5 is nearer one cell's reading (8) than the bed's (1).
        assert_eq!(f.follows, "cell");
        approx::assert_relative_eq!(f.cell.stiffness, 8.0);
    }

    #[test]
    fn a_flat_permeability_has_no_finite_stiffness() {
        let pts = [(0.1, 0.06), (1.0, 0.06), (10.0, 0.06)];
        let f = fit(&pts, 8.0).unwrap();
        assert!(f.at_range_end, "{:?}", f.best);
        assert!(fit(&pts[..1], 8.0).is_none());
    }
}
