//! From channels to the bed: sub-domain permeability K_L = C D^2 Phi_L^3 f(beta) with
//! C = gamma (3/8)^3 (L/W), and the whole-domain permeability as the harmonic mean
//! 1/k = integral P(Phi_L) / K_L(Phi_L) dPhi_L over a Gaussian P(Phi_L).

use super::channel;

/// The paper's constants: gamma = 3.047 for m = 8, n = 9, L/W = 1.125, hence C = 0.1808.
pub const GAMMA_AS_PUBLISHED: f64 = 3.047;
pub const L_OVER_W_AS_PUBLISHED: f64 = 1.125;
pub const C_AS_PUBLISHED: f64 = 0.1808;

pub fn c_constant(gamma: f64, l_over_w: f64) -> f64 {
    gamma * (3.0f64 / 8.0).powi(3) * l_over_w
}

/// K_L(Phi_L) = C D^2 Phi_L^3 f(beta).
pub fn sub_domain_permeability(c: f64, diameter: f64, porosity: f64, beta: f64) -> f64 {
    c * diameter * diameter * porosity.powi(3) * channel::f(beta)
}

/// No sub-domain of a hexagonal bed is less porous than the perfect close-packed lattice:
/// Phi_min = 1 - pi / (2 sqrt 3).
pub const POROSITY_MIN_HEXAGONAL: f64 =
    1.0 - std::f64::consts::PI / (2.0 * 1.732_050_807_568_877_2);

/// The harmonic mean of K_L over a Gaussian of porosities (mean, sd), by composite Simpson
/// quadrature on mean +- 6 sd, clipped to [Phi_min, 1] and renormalised there. (1 / Phi^3 is not
/// integrable at 0, so the Gaussian must be cut somewhere: past 6 sd its weight is 2e-9, and below
/// the close-packed porosity no sub-domain exists.)
pub fn harmonic_mean(
    c: f64,
    diameter: f64,
    mean: f64,
    sd: f64,
    beta: f64,
    intervals: usize,
) -> f64 {
    if sd == 0.0 {
        return sub_domain_permeability(c, diameter, mean, beta);
    }
    let lo = (mean - 6.0 * sd).max(POROSITY_MIN_HEXAGONAL);
    let hi = (mean + 6.0 * sd).min(1.0);
    let n = intervals.max(2) & !1;
    let h = (hi - lo) / n as f64;
    let pdf = |x: f64| (-0.5 * ((x - mean) / sd).powi(2)).exp();
    let (mut mass, mut inverse) = (0.0, 0.0);
    for k in 0..=n {
        let x = lo + k as f64 * h;
        let w = if k == 0 || k == n {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        mass += w * pdf(x);
        inverse += w * pdf(x) / sub_domain_permeability(c, diameter, x, beta);
    }
    mass / inverse
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_constant() {
        assert!(
            (c_constant(GAMMA_AS_PUBLISHED, L_OVER_W_AS_PUBLISHED) - C_AS_PUBLISHED).abs() < 5e-5
        );
    }

    #[test]
    fn harmonic_mean_limits() {
        let (c, d, beta) = (0.1808, 0.22, 2.0);
        let leading = sub_domain_permeability(c, d, 0.42, beta);
        // Zero variance: the leading order exactly; a tiny variance: its limit, to quadrature error.
        assert_eq!(harmonic_mean(c, d, 0.42, 0.0, beta, 100), leading);
        let k = harmonic_mean(c, d, 0.42, 1e-6, beta, 400);
        assert!((k - leading).abs() < 1e-10 * leading);
        // Small variance: with r = s^2 / m^2, <1/Phi^3> = (1 + 6 r + 45 r^2 + 420 r^3 + ...) / m^3
        // (Gaussian moments); the r^3 term bounds the error of the expansion to fourth order.
        let (m, s) = (0.42, 0.01);
        let r = s * s / (m * m);
        let k = harmonic_mean(c, d, m, s, beta, 2000);
        let fourth_order = leading / (1.0 + 6.0 * r + 45.0 * r * r);
        assert!(
            (k - fourth_order).abs() < 2.0 * 420.0 * r.powi(3) * leading,
            "{k} vs {fourth_order}"
        );
    }
}
