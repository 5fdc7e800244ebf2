//! The steady test: q over two windows of 2 mu / G, and the solid interior at rest.

use super::*;

/// The quantities of the steady test after a step: q now and at the ends of the two windows
/// before, and the solid interior's speed against the mean interstitial speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Steadiness {
    pub(super) q: f64,
    /// q one window ago.
    pub(super) q1: f64,
    /// q two windows ago.
    pub(super) q2: f64,
    pub(super) body_speed: f64,
    pub(super) interstitial: f64,
    /// Cells and nodes that crossed the solid interior's level in the steps of the last window.
    pub(super) interior_changes: usize,
}

impl Steadiness {
    /// From the history up to and including the last step (None before two windows): the q of
    /// the last rows at or before one and two windows back.
    pub(super) fn of(history: &[HistoryRow], window: f64, porosity: f64) -> Option<Self> {
        let last = history.last()?;
        if last.t < 2.0 * window {
            return None;
        }
        let q = last.darcy_flux;
        Some(Steadiness {
            q,
            q1: flux_at(history, last.t - window)?,
            q2: flux_at(history, last.t - 2.0 * window)?,
            body_speed: last.max_solid_speed,
            interstitial: q.abs() / porosity.max(1e-12),
            interior_changes: history
                .iter()
                .rev()
                .take_while(|r| r.t > last.t - window + 1e-12)
                .map(|r| r.interior_changes)
                .sum(),
        })
    }

    /// The relative changes of q over the last window and the one before it.
    pub(super) fn changes(&self) -> (f64, f64) {
        let scale = self.q.abs().max(f64::MIN_POSITIVE);
        (
            (self.q - self.q1).abs() / scale,
            (self.q1 - self.q2).abs() / scale,
        )
    }

    pub(super) fn solid_speed_ratio(&self) -> f64 {
        self.body_speed / self.interstitial.max(f64::MIN_POSITIVE)
    }

    pub(super) fn q_steady(&self, tol: f64) -> bool {
        let tol = tol * self.q.abs().max(f64::MIN_POSITIVE);
        (self.q - self.q1).abs() <= tol && (self.q1 - self.q2).abs() <= tol
    }

    pub(super) fn solid_at_rest(&self, tol: f64) -> bool {
        self.body_speed <= tol * self.interstitial.max(f64::MIN_POSITIVE)
    }

    pub(super) fn steady(&self, tol: f64) -> bool {
        self.q_steady(tol) && self.solid_at_rest(tol)
    }

    /// Each test's measure and whether it is met, in words.
    pub(super) fn describe(&self, tol: f64) -> String {
        let met = |ok: bool| if ok { "met" } else { "not met" };
        let (recent, older) = self.changes();
        format!(
            "q changed by {recent:.2e} over the last 2 mu/G and {older:.2e} over the 2 before \
             (steady_tol {tol:e}: {}), the solid interior moves at {:.2e} of the \
             interstitial speed (at most {tol:e}: {}); {} cells and nodes joined or left the \
             solid interior over the last 2 mu/G",
            met(self.q_steady(tol)),
            self.solid_speed_ratio(),
            met(self.solid_at_rest(tol)),
            self.interior_changes,
        )
    }
}

/// q of the last row at or before time t (None if every row is later).
pub(super) fn flux_at(rows: &[HistoryRow], t: f64) -> Option<f64> {
    rows.iter()
        .rev()
        .find(|r| r.t <= t + 1e-12)
        .map(|r| r.darcy_flux)
}

/// The relative change of q over the last `window` of the history (None if it is shorter).
pub(super) fn last_window_change(history: &[HistoryRow], window: f64) -> Option<f64> {
    let (last, earlier) = history.split_last()?;
    window_change(earlier, last, window)
}

/// The relative change of q from the rows `earlier` to `last` over the last `window` (None if
/// they span less).
pub(super) fn window_change(earlier: &[HistoryRow], last: &HistoryRow, window: f64) -> Option<f64> {
    let then = flux_at(earlier, last.t - window)?;
    Some((last.darcy_flux - then).abs() / last.darcy_flux.abs().max(f64::MIN_POSITIVE))
}

/// The steady stop after a step: q steady over two consecutive windows with the solid at rest
/// (`steadiness`), or no flow and no solid motion after two windows.
pub(super) fn steady_stop(
    scene: &Scene,
    limits: &Limits,
    steadiness: Option<Steadiness>,
    darcy_flux: f64,
    body_speed: f64,
    t: f64,
) -> Option<(Stop, String)> {
    let window = limits.window;
    if steadiness.is_some_and(|st| st.steady(scene.time.steady_tol)) {
        return Some((
            Stop::Steady,
            format!(
                "steady: q changed by less than {tol} over two windows of 2 mu/G = {window:.4e}, \
                 and the solid interior moves at less than {tol} of the interstitial speed",
                tol = scene.time.steady_tol
            ),
        ));
    }
    (darcy_flux == 0.0 && body_speed == 0.0 && t >= 2.0 * window)
        .then(|| (Stop::Steady, "steady: no flow and the solid at rest".into()))
}
