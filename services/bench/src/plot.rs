//! `bench.png`: left, the end-to-end percentiles of both chains (log scale); right, p99
//! against the rate in the sweep.
//!
//! Text needs a TrueType font, found as `dynreg plot` finds one (`$DYNREG_FONT`, `none` for
//! no text, else DejaVu or Liberation Sans); without one the plot is drawn without text.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::error::BenchError;
use crate::report::{Report, Side};
use crate::stats::{COLUMNS, Summary};

const FONT_FAMILY: &str = "sans-serif";
const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

fn register_font() -> bool {
    let path = match std::env::var_os("DYNREG_FONT") {
        Some(v) if v == "none" => return false,
        Some(v) => Some(PathBuf::from(v)),
        None => FONTS.iter().map(PathBuf::from).find(|p| p.is_file()),
    };
    let Some(bytes) = path.and_then(|p| std::fs::read(p).ok()) else {
        eprintln!(
            "bench: warning: no TrueType font (set DYNREG_FONT=FILE.ttf): the plot has no text"
        );
        return false;
    };
    // plotters keeps fonts for the life of the process: leak the one loaded, once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, bytes).is_ok()
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);

fn color(side: Side) -> RGBColor {
    match side {
        Side::Baseline => BLUE,
        Side::Pipeline => ORANGE,
    }
}

fn plot_err(path: &Path) -> impl Fn(String) -> BenchError + '_ {
    move |message| BenchError::Plot {
        path: path.to_owned(),
        message,
    }
}

fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo.is_finite() {
        (lo / 1.5, hi * 1.5)
    } else {
        (1.0, 1000.0)
    }
}

/// Draws the report into `path`.
pub fn draw(report: &Report, path: &Path) -> Result<(), BenchError> {
    let text = register_font();
    let err = plot_err(path);
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (left, right) = root.split_horizontally(600);
    let sides: Vec<(Side, Summary)> = [
        (Side::Baseline, report.baseline_e2e_us),
        (Side::Pipeline, report.pipeline_e2e_us),
    ]
    .into_iter()
    .filter_map(|(s, v)| v.map(|v| (s, v)))
    .collect();

    // Left: percentiles.
    let (lo, hi) = y_range(sides.iter().flat_map(|(_, s)| s.values()));
    let mut b = ChartBuilder::on(&left);
    b.margin(15)
        .x_label_area_size(if text { 35 } else { 5 })
        .y_label_area_size(if text { 60 } else { 5 });
    if text {
        b.caption(
            format!("end-to-end lag at 500 Hz ({})", report.label),
            (FONT_FAMILY, 18),
        );
    }
    let mut chart = b
        .build_cartesian_2d(0usize..COLUMNS.len() - 1, (lo..hi).log_scale())
        .map_err(|e| err(e.to_string()))?;
    if text {
        chart
            .configure_mesh()
            .x_labels(COLUMNS.len())
            .x_label_formatter(&|i| COLUMNS.get(*i).map_or(String::new(), |c| c.to_string()))
            .y_desc("µs")
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    for (side, s) in &sides {
        let c = color(*side);
        let points: Vec<(usize, f64)> = s.values().into_iter().enumerate().collect();
        let series = chart
            .draw_series(LineSeries::new(points.clone(), c.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?;
        if text {
            series.label(side.name()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
        chart
            .draw_series(points.iter().map(|p| Circle::new(*p, 4, c.filled())))
            .map_err(|e| err(e.to_string()))?;
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .label_font((FONT_FAMILY, 14))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }

    // Right: the sweep's p99 per rate.
    if !report.sweep.is_empty() {
        let rates: Vec<f64> = report.sweep.iter().map(|p| p.rate_hz).collect();
        let (rlo, rhi) = rates
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), r| (a.min(*r), b.max(*r)));
        let (lo, hi) = y_range(report.sweep.iter().filter_map(|p| p.e2e_us.map(|s| s.p99)));
        let mut b = ChartBuilder::on(&right);
        b.margin(15)
            .x_label_area_size(if text { 35 } else { 5 })
            .y_label_area_size(if text { 60 } else { 5 });
        if text {
            b.caption("rate sweep: p99 (lost samples beside)", (FONT_FAMILY, 18));
        }
        let mut chart = b
            .build_cartesian_2d((rlo / 1.3..rhi * 1.3).log_scale(), (lo..hi).log_scale())
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("rate, Hz")
                .y_desc("p99 µs")
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        for side in [Side::Baseline, Side::Pipeline] {
            let c = color(side);
            let points: Vec<(f64, f64, u64)> = report
                .sweep
                .iter()
                .filter(|p| p.side == side)
                .filter_map(|p| p.e2e_us.map(|s| (p.rate_hz, s.p99, p.lost)))
                .collect();
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|p| Circle::new((p.0, p.1), 4, c.filled())),
                )
                .map_err(|e| err(e.to_string()))?;
            if text {
                chart
                    .draw_series(points.iter().map(|p| {
                        Text::new(
                            format!(" lost {}", p.2),
                            (p.0, p.1),
                            (FONT_FAMILY, 12).into_font().color(&c),
                        )
                    }))
                    .map_err(|e| err(e.to_string()))?;
            }
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
