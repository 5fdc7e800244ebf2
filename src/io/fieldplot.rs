//! A cell field drawn as a PNG: a colour map (viridis) over the domain, the solid's outline (where
//! the solid fraction crosses 1/2 between neighbouring cells) and a colour bar.

use super::plot::{draw_error, ensure_font, tick};
use crate::error::Result;
use crate::grid::MacGrid;
use ndarray::Array2;
use plotters::coord::ReverseCoordTranslate;
use plotters::prelude::*;
use std::path::Path;

/// The field to draw and what to write on it.
pub struct FieldPicture<'a> {
    pub title: &'a str,
    /// The colour bar's label.
    pub label: &'a str,
    /// Values at cell centres.
    pub values: &'a Array2<f64>,
    /// The solid fraction at cell centres, whose 1/2 level is outlined.
    pub solid: Option<&'a Array2<f64>>,
}

/// Viridis, sampled at nine points from 0 to 1.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// The colour of `t` in [0, 1], linear between the samples.
fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The finite range of `values` (a tiny one around a constant field).
fn range(values: &Array2<f64>) -> (f64, f64) {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * lo.abs().max(1e-300) {
        let pad = 0.5 * lo.abs().max(1e-12);
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

/// Draws `pic` on `grid` into a PNG at `path` (written atomically).
pub fn png(path: &Path, grid: &MacGrid, pic: &FieldPicture) -> Result<()> {
    ensure_font()?;
    let map_w = 760u32;
    let map_h = ((map_w as f64) * grid.ly / grid.lx).clamp(200.0, 1100.0) as u32;
    let (w, h) = (map_w + 260, map_h + 110);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let (lo, hi) = range(pic.values);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_error(path, e))?;
        let (left, right) = root.split_horizontally(map_w + 80);
        draw_map(path, &left, grid, pic, (lo, hi))?;
        draw_bar(path, &right, pic.label, (lo, hi))?;
        root.present().map_err(|e| draw_error(path, e))?;
    }
    let mut png = Vec::new();
    super::plot::encode_png(&buf, w, h, &mut png).map_err(|e| draw_error(path, e))?;
    super::write_atomic(path, &png)
}

/// The colour map over the domain and the outline of the solid.
fn draw_map<DB: DrawingBackend>(
    path: &Path,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    grid: &MacGrid,
    pic: &FieldPicture,
    (lo, hi): (f64, f64),
) -> Result<()> {
    let mut chart = ChartBuilder::on(area)
        .caption(pic.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..grid.lx, 0.0..grid.ly)
        .map_err(|e| draw_error(path, e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x")
        .y_desc("y")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(|e| draw_error(path, e))?;
    // Each pixel takes the cell it falls in.
    let plot = chart.plotting_area();
    let (px, py) = plot.get_pixel_range();
    let coord = chart.as_coord_spec();
    for x in px.clone() {
        for y in py.clone() {
            let Some((gx, gy)) = coord.reverse_translate((x, y)) else {
                continue;
            };
            let i = ((gx / grid.dx) as usize).min(grid.nx - 1);
            let j = ((gy / grid.dy) as usize).min(grid.ny - 1);
            let colour = viridis((pic.values[[i, j]] - lo) / (hi - lo));
            area.draw_pixel(
                (x - area.get_base_pixel().0, y - area.get_base_pixel().1),
                &colour,
            )
            .map_err(|e| draw_error(path, e))?;
        }
    }
    if let Some(solid) = pic.solid {
        chart
            .draw_series(
                outline(grid, solid)
                    .into_iter()
                    .map(|segment| PathElement::new(segment.to_vec(), WHITE.stroke_width(2))),
            )
            .map_err(|e| draw_error(path, e))?;
    }
    Ok(())
}

/// The cell faces across which the solid fraction crosses 1/2, as segments.
fn outline(grid: &MacGrid, solid: &Array2<f64>) -> Vec<[(f64, f64); 2]> {
    let inside = |i: usize, j: usize| solid[[i, j]] >= 0.5;
    let mut out = Vec::new();
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            let (x, y) = (i as f64 * grid.dx, j as f64 * grid.dy);
            if inside(i, j) != inside(grid.west(i), j) {
                out.push([(x, y), (x, y + grid.dy)]);
            }
            if let Some(js) = grid.south(j).filter(|_| j > 0) {
                if inside(i, j) != inside(i, js) {
                    out.push([(x, y), (x + grid.dx, y)]);
                }
            }
        }
    }
    out
}

/// A vertical colour bar from `lo` to `hi`, labelled.
fn draw_bar<DB: DrawingBackend>(
    path: &Path,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    label: &str,
    (lo, hi): (f64, f64),
) -> Result<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_top(52)
        .margin_bottom(55)
        .margin_right(60)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(|e| draw_error(path, e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(|e| draw_error(path, e))?;
    let levels = 200;
    chart
        .draw_series((0..levels).map(|k| {
            let (a, b) = (k as f64 / levels as f64, (k + 1) as f64 / levels as f64);
            Rectangle::new(
                [(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))],
                viridis(0.5 * (a + b)).filled(),
            )
        }))
        .map_err(|e| draw_error(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_runs_from_its_first_to_its_last_sample() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(f64::NAN), RGBColor(68, 1, 84));
        assert_eq!(viridis(0.5), RGBColor(33, 144, 141));
    }

    #[test]
    fn the_outline_bounds_the_solid_cells() {
        // One solid cell in the middle of a 4 x 3 grid between walls: four faces.
        let grid = MacGrid::new(4, 3, 1.0, 0.75, crate::grid::YBoundary::Walls);
        let mut solid = grid.zeros();
        solid[[1, 1]] = 1.0;
        assert_eq!(outline(&grid, &solid).len(), 4);
    }
}
