//! A 2-D lubrication channel with Winkler (Hookean foundation) walls.
//!
//! Flux per unit width q = -(h(p)^3 / (12 mu)) dp/dxi with h(p) = h0 + p / kappa, p(0) = dp,
//! p(l) = 0. q is constant along the channel, so l = (1 / (12 mu q)) int_0^dp h(p)^3 dp, and
//! writing q = (K / mu) dp / l gives K = h0^3 f(beta), beta = dp / (kappa h0),
//! f(beta) = ((1 + beta)^4 - 1) / (48 beta) = (1/12)(1 + 3/2 beta + beta^2 + beta^3 / 4)
//! (the paper's eq. for f; beta is the total change of the gap at the inlet).

/// How the gap opens under pressure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Walls {
    /// The paper's model: the gap grows by p / kappa in all, h = h0 + p / kappa.
    GapChange,
    /// Each of the two walls moves by p / kappa, h = h0 + 2 p / kappa: K = h0^3 f(2 beta).
    EachWall,
}

/// The paper's f(beta).
pub fn f(beta: f64) -> f64 {
    (1.0 + 1.5 * beta + beta * beta + 0.25 * beta * beta * beta) / 12.0
}

/// Channel permeability K = h0^3 f for the given wall model.
pub fn permeability(h0: f64, beta: f64, walls: Walls) -> f64 {
    match walls {
        Walls::GapChange => h0.powi(3) * f(beta),
        Walls::EachWall => h0.powi(3) * f(2.0 * beta),
    }
}

/// Solves the lubrication ODE dp/dxi = -12 mu q / h(p)^3 by shooting on q: integrates from
/// p(0) = dp with RK4 under step-doubling error control (local relative tolerance `tol`; the
/// profile steepens sharply near the outlet at large beta) and finds the q that gives p(l) = 0 by
/// bisection. Returns the permeability K = mu q l / dp. Independent of the closed form.
pub fn permeability_by_shooting(
    h0: f64,
    kappa: f64,
    dp: f64,
    length: f64,
    mu: f64,
    walls: Walls,
    tol: f64,
) -> f64 {
    let gap = |p: f64| match walls {
        Walls::GapChange => h0 + p / kappa,
        Walls::EachWall => h0 + 2.0 * p / kappa,
    };
    // p(l) for a trial q; the gap is clamped at a tiny positive value so an overshoot stays finite.
    let end_pressure = |q: f64| {
        let rhs = |p: f64| -12.0 * mu * q / gap(p).max(1e-3 * h0).powi(3);
        let rk4 = |p: f64, h: f64| {
            let k1 = rhs(p);
            let k2 = rhs(p + 0.5 * h * k1);
            let k3 = rhs(p + 0.5 * h * k2);
            let k4 = rhs(p + h * k3);
            p + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        };
        let (mut xi, mut p, mut h) = (0.0, dp, length / 64.0);
        while xi < length {
            h = h.min(length - xi);
            let whole = rk4(p, h);
            let halves = rk4(rk4(p, 0.5 * h), 0.5 * h);
            let err = (whole - halves).abs() / 15.0;
            if err <= tol * dp || h < 1e-14 * length {
                xi += h;
                p = halves + (halves - whole) / 15.0;
                h *= if err > 0.0 {
                    (0.9 * (tol * dp / err).powf(0.2)).clamp(0.2, 4.0)
                } else {
                    4.0
                };
            } else {
                h *= (0.9 * (tol * dp / err).powf(0.2)).clamp(0.1, 0.9);
            }
        }
        p
    };
    // Bracket: the rigid channel's flux at the smallest and the largest gap.
    let q_of = |h: f64| h.powi(3) * dp / (12.0 * mu * length);
    let (mut lo, mut hi) = (0.5 * q_of(gap(0.0)), 2.0 * q_of(gap(dp)));
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if end_pressure(mid) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
        if hi - lo <= 1e-15 * hi {
            break;
        }
    }
    mu * 0.5 * (lo + hi) * length / dp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_is_the_polynomial_and_its_rigid_limit() {
        for beta in [1e-3, 0.1, 1.0, 7.5, 100.0] {
            let quartic = ((1.0f64 + beta).powi(4) - 1.0) / (48.0 * beta);
            // (1 + beta)^4 - 1 loses about eps / beta to cancellation.
            let tol = 8.0 * f64::EPSILON * (1.0 + 1.0 / beta);
            assert!((f(beta) - quartic).abs() <= tol * quartic, "beta {beta}");
        }
        assert_eq!(f(0.0), 1.0 / 12.0);
    }

    #[test]
    fn shooting_confirms_the_closed_form() {
        // Local tolerance 1e-11 of dp per step: the accumulated error in p(l), and so in q, stays
        // below ~1e-9 relative over the few hundred steps taken.
        let (h0, mu, l) = (0.05, 1.0, 0.3);
        for (walls, beta) in [
            (Walls::GapChange, 0.2),
            (Walls::GapChange, 5.0),
            (Walls::EachWall, 1.0),
            (Walls::GapChange, 50.0),
        ] {
            let kappa = 1.0;
            let dp = beta * kappa * h0;
            let k = permeability_by_shooting(h0, kappa, dp, l, mu, walls, 1e-11);
            let exact = permeability(h0, beta, walls);
            assert!(
                (k - exact).abs() <= 1e-9 * exact,
                "{walls:?} beta {beta}: {k} vs {exact}"
            );
        }
    }
}
