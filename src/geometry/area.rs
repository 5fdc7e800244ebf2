//! Exact area of a disc intersected with an axis-aligned rectangle.
//!
//! With the disc centred at the origin, F(x, y) = |{s <= x, t <= y, s^2 + t^2 <= r^2}| is an
//! integral over s of the vertical extent of the chord below y, in closed form through
//! W(s) = integral of sqrt(r^2 - s^2) ds = (s sqrt(r^2 - s^2) + r^2 asin(s / r)) / 2.
//! The rectangle's area follows by inclusion-exclusion of F at its four corners.

fn chord_integral(s: f64, r: f64) -> f64 {
    let s = s.clamp(-r, r);
    // (r - s)(r + s) and atan2 instead of r^2 - s^2 and asin(s / r): both stay accurate near |s| = r.
    let w = ((r - s) * (r + s)).max(0.0).sqrt();
    0.5 * (s * w + r * r * s.atan2(w))
}

/// F(x, y): area of the disc of radius r at the origin with s <= x and t <= y.
fn quadrant_area(x: f64, y: f64, r: f64) -> f64 {
    let xc = x.clamp(-r, r);
    if xc <= -r || y <= -r {
        return 0.0;
    }
    let w = |a: f64, b: f64| chord_integral(b, r) - chord_integral(a, r);
    if y >= r {
        return 2.0 * w(-r, xc);
    }
    // For |s| < a the chord crosses t = y and contributes y + sqrt(r^2 - s^2); outside it the chord
    // lies wholly below y (y > 0: contributes 2 sqrt(r^2 - s^2)) or wholly above (y < 0: nothing).
    let a = (r * r - y * y).sqrt();
    let outer = |s0: f64, s1: f64| {
        if y >= 0.0 && s1 > s0 {
            2.0 * w(s0, s1)
        } else {
            0.0
        }
    };
    let mut area = outer(-r, xc.min(-a));
    if xc > -a {
        let s1 = xc.min(a);
        area += y * (s1 + a) + w(-a, s1);
    }
    if xc > a {
        area += outer(a, xc);
    }
    area
}

/// Area of the disc (cx, cy, r) inside the rectangle [x0, x1] x [y0, y1].
pub fn circle_rect_area(cx: f64, cy: f64, r: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let (x0, x1, y0, y1) = (x0 - cx, x1 - cx, y0 - cy, y1 - cy);
    if x1 <= -r || x0 >= r || y1 <= -r || y0 >= r {
        return 0.0;
    }
    let a = quadrant_area(x1, y1, r) - quadrant_area(x0, y1, r) - quadrant_area(x1, y0, r)
        + quadrant_area(x0, y0, r);
    a.clamp(0.0, (x1 - x0) * (y1 - y0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::PI;

    #[test]
    fn whole_half_and_quarter_discs() {
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, -2.0, 2.0, -2.0, 2.0),
            PI,
            max_relative = 1e-14
        );
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, 0.0, 2.0, -2.0, 2.0),
            PI / 2.0,
            max_relative = 1e-14
        );
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, -3.0, 0.0, 0.0, 5.0),
            PI / 4.0,
            max_relative = 1e-14
        );
        assert_relative_eq!(
            circle_rect_area(0.3, 0.2, 1.0, 0.3, 9.0, -9.0, 0.2),
            PI / 4.0,
            max_relative = 1e-14
        );
    }

    #[test]
    fn square_inside_the_disc_and_circular_segment() {
        // A square well inside: its own area.
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, -0.5, 0.5, -0.5, 0.5),
            1.0,
            max_relative = 1e-14
        );
        // The segment above the chord t = h: r^2 acos(h/r) - h sqrt(r^2 - h^2).
        let h: f64 = 0.6;
        let segment = h.acos() - h * (1.0 - h * h).sqrt();
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, -1.0, 1.0, h, 1.0),
            segment,
            max_relative = 1e-13
        );
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, -1.0, 1.0, -1.0, -h),
            segment,
            max_relative = 1e-13
        );
        assert_relative_eq!(
            circle_rect_area(0.0, 0.0, 1.0, h, 1.0, -1.0, 1.0),
            segment,
            max_relative = 1e-13
        );
    }

    #[test]
    fn disjoint_rectangle_has_no_area() {
        assert_eq!(circle_rect_area(0.0, 0.0, 1.0, 0.8, 1.0, 0.8, 1.0), 0.0);
    }
}
