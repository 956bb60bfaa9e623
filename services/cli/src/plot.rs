//! `dynreg plot FILE [--out DIR]`: PNG plots of a recording.
//!
//! - `<stem>-tracking.png`: x, y and z over time of the point the jaw demands (target),
//!   what the gate commanded, and where the robot reported it was; the drill tip when the
//!   recording carries `T_D6_tool` in its `dynreg.arm` metadata, else the flange (the title
//!   says which). As in the seed paper's figures 10-12. A fourth panel shows the tracking
//!   error: the distance from each actual position to the target at the same time. A
//!   simulated run also draws the truth (the true jaw's demand and where the arm really
//!   was, `dynreg/truth`) and the error against it, and a compensated run the predicted
//!   target (docs/tracking.md).
//! - `<stem>-lag.png`: the end-to-end lag histogram with the deadline (the acquisition's
//!   period, as the recording says it) marked.
//!
//! Text needs a TrueType font: `$DYNREG_FONT` if set (`none` turns text off), else the first
//! of a few usual system fonts (DejaVu Sans, Liberation Sans, ...), else any `.ttf` under
//! /usr/share/fonts. Without one the plots are drawn without text, with a warning.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use dynreg_analysis::lag::ASSUMED_PERIOD_NS;
use dynreg_analysis::tracking::{TrackPoint, Tracking, e2e_lags_us, recorded_period_ns, rms_max};
use dynreg_recording::read::Recording;
use plotters::prelude::*;

/// Arguments of `dynreg plot`.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The recording (.mcap), complete or cut off by a killed recorder; a run folder (its
    /// `recording.mcap`, `recording-001.mcap`, ...) or several files are read in order as one.
    #[arg(required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// Where to write the PNGs (default: beside the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The nominal period in µs, marked on the lag histogram as the deadline (default: the
    /// acquisition's as the recording says it; 2000 when it does not, with a warning).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub period_us: Option<u64>,
}

const FONT_FAMILY: &str = "sans-serif";

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
];

fn find_ttf(dir: &Path, depth: u32) -> Option<PathBuf> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .collect();
    entries.sort();
    if let Some(f) = entries
        .iter()
        .find(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ttf")))
    {
        return Some(f.clone());
    }
    if depth == 0 {
        return None;
    }
    entries
        .iter()
        .filter(|p| p.is_dir())
        .find_map(|p| find_ttf(p, depth - 1))
}

/// Registers a font for plot text; returns whether text can be drawn (a warning was
/// printed otherwise).
fn register_font() -> bool {
    let chosen: Option<PathBuf> = match std::env::var_os("DYNREG_FONT") {
        Some(v) if v == "none" => return false,
        Some(v) => Some(PathBuf::from(v)),
        None => FONT_CANDIDATES
            .iter()
            .map(PathBuf::from)
            .find(|p| p.is_file())
            .or_else(|| find_ttf(Path::new("/usr/share/fonts"), 3)),
    };
    let Some(path) = chosen else {
        eprintln!(
            "dynreg: warning: no TrueType font found (set DYNREG_FONT=FILE.ttf, or install \
             fonts-dejavu-core): plots are drawn without text"
        );
        return false;
    };
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!(
                "dynreg: warning: {}: cannot read font ({e}): plots are drawn without text",
                path.display()
            );
            return false;
        }
    };
    // plotters keeps fonts for the life of the process: leak the one we load, once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    if plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, bytes).is_err() {
        eprintln!(
            "dynreg: warning: {}: not a usable TrueType font: plots are drawn without text",
            path.display()
        );
        return false;
    }
    true
}

/// Every n-th point so that at most `max` remain (a line of 300 000 points looks the same
/// as one of 4000 at this size, and draws much faster).
fn thin(points: &[TrackPoint], max: usize) -> Vec<TrackPoint> {
    let step = points.len().div_ceil(max.max(1)).max(1);
    points.iter().step_by(step).copied().collect()
}

fn range_of(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo <= hi).then_some((lo, hi))
}

/// Pads a range so a flat line is visible and nothing touches the frame.
fn padded((lo, hi): (f64, f64), min_span: f64) -> (f64, f64) {
    let span = (hi - lo).max(min_span);
    let mid = (lo + hi) / 2.0;
    (mid - span * 0.55, mid + span * 0.55)
}

const TARGET_COLOR: RGBColor = RGBColor(31, 119, 180);
const COMMAND_COLOR: RGBColor = RGBColor(255, 127, 14);
const ACTUAL_COLOR: RGBColor = RGBColor(214, 39, 40);
const PREDICTED_COLOR: RGBColor = RGBColor(148, 103, 189);
const TRUTH_COLOR: RGBColor = RGBColor(44, 160, 44);

fn draw_tracking(tracking: &Tracking, out: &Path, text: bool) -> anyhow::Result<()> {
    let root = BitMapBackend::new(out, (1400, 1300)).into_drawing_area();
    root.fill(&WHITE)?;
    let body = if text {
        root.titled(
            &format!(
                "Tracking of the {} in the robot base: jaw demand (target) vs gate command vs robot (actual)",
                tracking.point.name()
            ),
            (FONT_FAMILY, 22),
        )?
    } else {
        root.clone()
    };
    let panels = body.split_evenly((4, 1));
    let all = [
        ("target (jaw demand)", TARGET_COLOR, &tracking.target, 2),
        (
            "predicted (compensated)",
            PREDICTED_COLOR,
            &tracking.predicted,
            1,
        ),
        ("commanded (gate)", COMMAND_COLOR, &tracking.commanded, 1),
        ("actual (robot)", ACTUAL_COLOR, &tracking.actual, 2),
        (
            "true jaw demand (sim)",
            TRUTH_COLOR,
            &tracking.true_target,
            1,
        ),
    ];
    // Only what the recording has, so an old recording's legend stays as it was.
    let series: Vec<_> = all.into_iter().filter(|s| !s.2.is_empty()).collect();
    let t_range = range_of(
        series
            .iter()
            .flat_map(|(_, _, s, _)| s.iter().map(|(t, _)| *t)),
    )
    .map(|r| padded(r, 0.01))
    .unwrap_or((0.0, 1.0));
    for (axis, panel) in panels.iter().take(3).enumerate() {
        let name = ["x", "y", "z"][axis];
        let v_range = range_of(
            series
                .iter()
                .flat_map(|(_, _, s, _)| s.iter().map(|(_, p)| p[axis])),
        )
        .map(|r| padded(r, 1.0))
        .unwrap_or((-1.0, 1.0));
        let mut builder = ChartBuilder::on(panel);
        builder.margin(12);
        if text {
            builder.x_label_area_size(36).y_label_area_size(70);
        } else {
            builder.x_label_area_size(4).y_label_area_size(4);
        }
        let mut chart = builder.build_cartesian_2d(t_range.0..t_range.1, v_range.0..v_range.1)?;
        let mut mesh = chart.configure_mesh();
        mesh.light_line_style(RGBColor(235, 235, 235));
        let y_desc = format!("{name} (mm)");
        if text {
            mesh.y_desc(y_desc.as_str())
                .label_style((FONT_FAMILY, 14))
                .axis_desc_style((FONT_FAMILY, 16));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        for &(label, color, points, width) in &series {
            let drawn = chart.draw_series(LineSeries::new(
                thin(points, 4000).into_iter().map(|(t, p)| (t, p[axis])),
                color.stroke_width(width),
            ))?;
            if text {
                drawn.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
                });
            }
        }
        if text && axis == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT_FAMILY, 14))
                .draw()?;
        }
    }
    // The fourth panel: how far the robot is from where the jaw wants it, at each feedback.
    let error = tracking.error_mm(0.05);
    let truth_error = tracking.truth_error_mm(0.05);
    let e_max = error
        .iter()
        .chain(&truth_error)
        .map(|(_, e)| *e)
        .fold(0.0, f64::max)
        .max(0.1)
        * 1.1;
    let mut builder = ChartBuilder::on(&panels[3]);
    builder.margin(12);
    if text {
        builder.x_label_area_size(36).y_label_area_size(70);
    } else {
        builder.x_label_area_size(4).y_label_area_size(4);
    }
    let mut chart = builder.build_cartesian_2d(t_range.0..t_range.1, 0.0..e_max)?;
    let mut mesh = chart.configure_mesh();
    mesh.light_line_style(RGBColor(235, 235, 235));
    if text {
        mesh.y_desc("|actual − target| (mm)")
            .x_desc("time since the first sample (s)")
            .label_style((FONT_FAMILY, 14))
            .axis_desc_style((FONT_FAMILY, 16));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    let step = error.len().div_ceil(4000).max(1);
    let drawn = chart.draw_series(LineSeries::new(
        error.iter().step_by(step).copied(),
        BLACK.stroke_width(1),
    ))?;
    if !truth_error.is_empty() {
        if text {
            drawn.label("against the target").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(3))
            });
        }
        let step = truth_error.len().div_ceil(4000).max(1);
        let drawn = chart.draw_series(LineSeries::new(
            truth_error.iter().step_by(step).copied(),
            TRUTH_COLOR.stroke_width(1),
        ))?;
        if text {
            drawn.label("against the truth (sim)").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], TRUTH_COLOR.stroke_width(3))
            });
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT_FAMILY, 14))
                .draw()?;
        }
    }
    root.present()
        .with_context(|| format!("{}: cannot write", out.display()))?;
    Ok(())
}

fn draw_lag(lags_us: &[f64], period_us: f64, out: &Path, text: bool) -> anyhow::Result<()> {
    let root = BitMapBackend::new(out, (1100, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut sorted: Vec<f64> = lags_us.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if sorted.is_empty() {
            0.0
        } else {
            sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
        }
    };
    let max = sorted.last().copied().unwrap_or(0.0);
    // The x range covers p99.9 and the deadline; the rest goes into an overflow bar.
    let hi = (q(0.999) * 1.15).max(period_us * 1.1).max(1.0);
    let bins = 80usize;
    let width = hi / bins as f64;
    let mut counts = vec![0u64; bins + 1];
    for v in &sorted {
        let i = ((v / width) as usize).min(bins);
        counts[i] += 1;
    }
    let above = counts[bins];
    // Log scale: a single 3 ms outlier must be as visible as the bulk.
    let y_max = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 2.0;

    let mut builder = ChartBuilder::on(&root);
    builder.margin(16);
    let caption = format!(
        "End-to-end lag (t_out_sent − t_sample), {} samples: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs{}",
        sorted.len(),
        q(0.5),
        q(0.99),
        max,
        if above > 0 {
            format!(", {above} beyond the axis")
        } else {
            String::new()
        }
    );
    if text {
        builder
            .caption(caption.as_str(), (FONT_FAMILY, 20))
            .x_label_area_size(40)
            .y_label_area_size(70);
    }
    let mut chart = builder.build_cartesian_2d(0.0..hi + width, (0.5..y_max).log_scale())?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("end-to-end lag (µs)")
            .y_desc("samples (log scale)")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT_FAMILY, 14))
            .axis_desc_style((FONT_FAMILY, 16));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    chart.draw_series(
        counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| {
                let x0 = i as f64 * width;
                let color = if i == bins {
                    ACTUAL_COLOR
                } else {
                    TARGET_COLOR
                };
                Rectangle::new([(x0, 0.5), (x0 + width * 0.92, *c as f64)], color.filled())
            }),
    )?;
    let deadline = chart.draw_series(std::iter::once(PathElement::new(
        vec![(period_us, 0.5), (period_us, y_max)],
        ACTUAL_COLOR.stroke_width(2),
    )))?;
    if text {
        deadline
            .label(format!("deadline: period {period_us:.0} µs"))
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], ACTUAL_COLOR.stroke_width(2))
            });
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT_FAMILY, 14))
            .draw()?;
    }
    root.present()
        .with_context(|| format!("{}: cannot write", out.display()))?;
    Ok(())
}

/// Runs `dynreg plot`.
pub fn run(args: PlotArgs) -> anyhow::Result<ExitCode> {
    let files = dynreg_recording::segments::recording_files(&args.files)?;
    let recording = Recording::read_segments(&files)?;
    let described = dynreg_recording::segments::describe(&args.files);
    if recording.pipeline_messages() == 0 {
        anyhow::bail!(
            "{described}: the recording holds no samples (no joints, target, command or feedback messages)"
        );
    }
    // Beside the (first) recording: in a run folder given as such, in the folder.
    let first = &files[0];
    let out_dir = match &args.out {
        Some(d) => d.clone(),
        None => first
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("{}: cannot create the output folder", out_dir.display()))?;
    let stem = first
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());

    let (tracking, warning) = Tracking::from_recording(&recording);
    if let Some(w) = warning {
        eprintln!("dynreg: warning: {w}; plotting the flange instead");
    }
    if recording.is_truncated() {
        eprintln!(
            "dynreg: warning: {}: cut off; plotting what was recorded",
            described
        );
    }
    let text = register_font();
    let tracking_png = out_dir.join(format!("{stem}-tracking.png"));
    let lag_png = out_dir.join(format!("{stem}-lag.png"));
    if tracking.is_empty() {
        eprintln!("dynreg: warning: no registered target, command or feedback pose to plot");
    }
    draw_tracking(&tracking, &tracking_png, text)
        .with_context(|| format!("{}: cannot draw", tracking_png.display()))?;
    let period_us = match args.period_us {
        Some(us) => us as f64,
        None => match recorded_period_ns(&recording) {
            Some(ns) => ns as f64 / 1000.0,
            None => {
                let assumed = ASSUMED_PERIOD_NS as f64 / 1000.0;
                eprintln!(
                    "dynreg: warning: the recording does not say the acquisition's period; \
                     marking an assumed {assumed:.0} µs deadline (--period-us N sets it)"
                );
                assumed
            }
        },
    };
    draw_lag(&e2e_lags_us(&recording), period_us, &lag_png, text)
        .with_context(|| format!("{}: cannot draw", lag_png.display()))?;
    println!("{}", tracking_png.display());
    println!("{}", lag_png.display());
    let errors = tracking.error_mm(0.05);
    if let Some((rms, max)) = rms_max(&errors) {
        // The figure the paper's tracking plots are about, from the recorded poses alone.
        println!(
            "tracking error ({}, robot actual vs jaw target at the same time): rms {rms:.2} mm, max {max:.2} mm over {} points",
            tracking.point.name(),
            errors.len()
        );
    }
    // A simulated run knows the truth: the error a perfect digitizer would show.
    let truth_errors = tracking.truth_error_mm(0.05);
    if let Some((rms, max)) = rms_max(&truth_errors) {
        let robot = if tracking.true_actual.is_empty() {
            "robot actual (reported)"
        } else {
            "true arm"
        };
        println!(
            "tracking error against the truth ({}, {robot} vs true jaw target): rms {rms:.3} mm, max {max:.3} mm over {} points",
            tracking.point.name(),
            truth_errors.len()
        );
    }
    if let Some((rms, max)) = rms_max(&tracking.target_noise_mm(0.05)) {
        println!(
            "the measured target against the truth (the digitizer's quantisation and noise): rms {rms:.3} mm, max {max:.3} mm"
        );
    }
    Ok(ExitCode::SUCCESS)
}
