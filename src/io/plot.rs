//! PNG line and scatter plots (plotters, bitmap backend). Text is drawn with a system TrueType font
//! (DejaVu Sans or Liberation Sans), read once.

use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

pub(crate) fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes = FONT_PATHS
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or_else(|| {
                format!(
                    "no TrueType font for plot labels (looked at {}); install fonts-dejavu-core",
                    FONT_PATHS.join(", ")
                )
            })?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "the font could not be read".to_string())
    })
    .clone()
    .map_err(Error::Usage)
}

/// The error of a drawing that failed, naming the file.
pub(crate) fn draw_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Usage(format!("{}: cannot draw: {e}", path.display()))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    Line,
    Points,
    /// Consecutive pairs of points, (x, low) and (x, high), each drawn as a vertical bar with
    /// caps (an error bar).
    Range,
}

pub struct Series<'a> {
    pub name: &'a str,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
}

pub struct Figure<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub log_x: bool,
    pub log_y: bool,
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 30, 30),
    RGBColor(30, 90, 200),
    RGBColor(20, 140, 60),
    RGBColor(230, 140, 20),
    RGBColor(120, 60, 160),
    RGBColor(0, 150, 160),
    RGBColor(150, 100, 50),
];

/// A short axis label: plain with up to three significant digits between 1e-2 and 1e4, else
/// in e-notation.
pub(crate) fn tick(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// Draws the series into a PNG at `path` (written atomically).
pub fn png(path: &Path, fig: &Figure, series: &[Series]) -> Result<()> {
    ensure_font()?;
    let (w, h) = (900u32, 620u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let keep = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|&(x, y)| keep(x, fig.log_x) && keep(y, fig.log_y))
        .collect();
    if pts.is_empty() {
        return Err(Error::Usage(format!(
            "{}: nothing to plot: no point has finite values (positive ones on a log axis)",
            path.display()
        )));
    }
    let range = |vals: Vec<f64>, log: bool| {
        let (lo, hi) = vals
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if log {
            // Whole decades, at least one, so that the axis has labelled ticks, and the data a
            // tenth of a decade in from both ends.
            let (a, b) = ((lo.log10() - 0.1).floor(), (hi.log10() + 0.1).ceil());
            (10f64.powf(a), 10f64.powf(b.max(a + 1.0)))
        } else {
            let pad = 0.05 * (hi - lo).max(1e-300);
            (lo - pad, hi + pad)
        }
    };
    let (x0, x1) = range(pts.iter().map(|p| p.0).collect(), fig.log_x);
    let (y0, y1) = range(pts.iter().map(|p| p.1).collect(), fig.log_y);
    let draw_err = |e: String| Error::Usage(format!("{}: cannot draw: {e}", path.display()));
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(fig.x_label)
                    .y_desc(fig.y_label)
                    .x_label_formatter(&|v| tick(*v))
                    .y_label_formatter(&|v| tick(*v))
                    .draw()
                    .map_err(|e| draw_err(e.to_string()))?;
                for (k, s) in series.iter().enumerate() {
                    let colour = COLOURS[k % COLOURS.len()];
                    let data: Vec<(f64, f64)> = s
                        .points
                        .iter()
                        .copied()
                        .filter(|&(x, y)| keep(x, fig.log_x) && keep(y, fig.log_y))
                        .collect();
                    // A line through one point is not drawn: it is drawn as a point, and said.
                    let style = match (s.style, data.len()) {
                        (Style::Line, 1) => {
                            eprintln!(
                                "warning: {}: {} has one point, drawn as a point",
                                path.display(),
                                s.name
                            );
                            Style::Points
                        }
                        (style, _) => style,
                    };
                    let anno = match style {
                        Style::Line => {
                            chart.draw_series(LineSeries::new(data, colour.stroke_width(2)))
                        }
                        Style::Points => chart.draw_series(
                            data.into_iter().map(|p| Circle::new(p, 4, colour.filled())),
                        ),
                        Style::Range => chart.draw_series(data.chunks_exact(2).map(|c| {
                            ErrorBar::new_vertical(
                                c[0].0,
                                c[0].1,
                                0.5 * (c[0].1 + c[1].1),
                                c[1].1,
                                colour.stroke_width(2),
                                8,
                            )
                        })),
                    }
                    .map_err(|e| draw_err(e.to_string()))?;
                    anno.label(s.name).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 4), (x + 16, y + 4)], colour.filled())
                    });
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperLeft)
                    .draw()
                    .map_err(|e| draw_err(e.to_string()))?;
            }};
        }
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(fig.title, ("sans-serif", 24))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70);
        match (fig.log_x, fig.log_y) {
            (false, false) => draw!(builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| draw_err(e.to_string()))?),
            (true, false) => draw!(builder
                .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                .map_err(|e| draw_err(e.to_string()))?),
            (false, true) => draw!(builder
                .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(|e| draw_err(e.to_string()))?),
            (true, true) => draw!(builder
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(|e| draw_err(e.to_string()))?),
        }
        root.present().map_err(|e| draw_err(e.to_string()))?;
    }
    let mut png = Vec::new();
    encode_png(&buf, w, h, &mut png).map_err(draw_err)?;
    super::write_atomic(path, &png)
}

/// RGB8 buffer to PNG bytes.
pub(crate) fn encode_png(
    rgb: &[u8],
    w: u32,
    h: u32,
    out: &mut Vec<u8>,
) -> std::result::Result<(), String> {
    let mut enc = png::Encoder::new(out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())
}
