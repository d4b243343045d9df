//! The figures of a run, as PNG and SVG via `plotters`.
//!
//! * `<stem>_joints`: q and q_d per joint vs time;
//! * `<stem>_tracking_error`: joint errors vs time, and the Cartesian
//!   position (and orientation) error norm for Cartesian runs;
//! * `<stem>_ee_path`: the end-effector path against the reference in the
//!   plane of the motion (the circle figure);
//! * `<stem>_effort`: τ vs time per joint with the effort limits;
//! * `<stem>_lateness`: wake-up lateness vs time;
//! * `<stem>_contact`: the normal contact force (and, for force laws, the
//!   force along the reference against the reference) and the penetration
//!   vs time;
//! * `<stem>_latency_percentiles`: the latency distributions as
//!   HdrHistogram percentile plots (log x-axis of 1/(1−p));
//! * adaptive runs: `<stem>_parameter_estimates`, each adapted parameter's
//!   estimate vs time against its true value (at most
//!   [`MAX_ESTIMATE_PANELS`]), and `<stem>_lyapunov`, the Lyapunov function
//!   `V` and its two parts vs time.
//!
//! Text is drawn with the DejaVu Sans font compiled into the binary
//! (registered with plotters' `ab_glyph` backend), so the PNGs look the same
//! on every machine whatever fonts it has. SVGs name the `sans-serif`
//! family (the viewer's font). Long signals are drawn from the decimated
//! [`super::series::Series`]: means for q, q_d, τ; min/max envelopes for
//! errors and lateness, so no spike disappears.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::RunAnalysis;
use super::report::num;
use super::series::Series;

/// One written image.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotFile {
    pub path: PathBuf,
    /// Caption, e.g. "Joint positions".
    pub title: String,
    pub width: u32,
    pub height: u32,
    /// Share of pixels that are not background (PNG only; 0 for SVG).
    pub ink: f64,
}

impl PlotFile {
    pub fn is_png(&self) -> bool {
        self.path.extension().is_some_and(|e| e == "png")
    }
}

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the bundled font once (for every style).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            let _ = plotters::style::register_font(FONT, style, FONT_BYTES);
        }
    });
}

type Res = Result<(), String>;

/// `root` filled white, with the figure's title and caption on top; the
/// area below the title.
fn framed<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    caption: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    root.fill(&WHITE).map_err(err)?;
    root.titled(&format!("{title} — {caption}"), (FONT, 22))
        .map_err(err)
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A figure drawable on any backend.
trait Figure {
    fn size(&self) -> (u32, u32);
    fn title(&self) -> String;
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res;
}

/// Draws `fig` to `<dir>/<name>.png` and `.svg`.
fn render<F: Figure>(fig: &F, dir: &Path, name: &str) -> Result<Vec<PlotFile>, PlotError> {
    let (w, h) = fig.size();
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let fail = |p: &Path, message: String| PlotError {
        path: p.display().to_string(),
        message,
    };
    // Pixels first (to measure the ink), then the files.
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&png, m))?;
        root.present().map_err(|e| fail(&png, err(e)))?;
    }
    let ink = buf
        .chunks_exact(3)
        .filter(|p| p != &[255, 255, 255])
        .count() as f64
        / (w as f64 * h as f64);
    {
        let root = BitMapBackend::new(&png, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&png, m))?;
        root.present().map_err(|e| fail(&png, err(e)))?;
    }
    {
        let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&svg, m))?;
        root.present().map_err(|e| fail(&svg, err(e)))?;
    }
    let title = fig.title();
    Ok(vec![
        PlotFile {
            path: png,
            title: title.clone(),
            width: w,
            height: h,
            ink,
        },
        PlotFile {
            path: svg,
            title,
            width: w,
            height: h,
            ink: 0.0,
        },
    ])
}

/// Writes every figure the run has data for into `dir` (created), named
/// `<stem>_<figure>.{png,svg}`.
pub fn write_all(run: &RunAnalysis, dir: &Path, stem: &str) -> Result<Vec<PlotFile>, PlotError> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| PlotError {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let p = &run.plot;
    let mut out = Vec::new();
    let caption = run.short_name();
    if p.q.iter().any(|s| !s.is_empty()) {
        out.extend(render(
            &Joints {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_joints"),
        )?);
    }
    if p.joint_error.iter().any(|s| !s.is_empty())
        || p.cartesian_error.as_ref().is_some_and(|s| !s.is_empty())
    {
        out.extend(render(
            &Errors {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_tracking_error"),
        )?);
    }
    if p.path.as_ref().is_some_and(|p| p.points.len() >= 2) {
        out.extend(render(
            &EePath {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_ee_path"),
        )?);
    }
    if p.tau.iter().any(|s| !s.is_empty()) {
        out.extend(render(
            &Effort {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_effort"),
        )?);
    }
    if p.contact
        .normal_force
        .as_ref()
        .is_some_and(|s| !s.is_empty())
    {
        out.extend(render(
            &ContactForces {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_contact"),
        )?);
    }
    if p.lateness.as_ref().is_some_and(|s| !s.is_empty()) {
        out.extend(render(
            &Lateness {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_lateness"),
        )?);
    }
    if run.latency.iter().any(|r| r.curve.len() >= 2) {
        out.extend(render(
            &Percentiles {
                run,
                caption: &caption,
            },
            dir,
            &format!("{stem}_latency_percentiles"),
        )?);
    }
    if let Some(est) = &run.parameter_estimates {
        let panels = estimate_panels(est);
        if !panels.is_empty() {
            out.extend(render(
                &Estimates {
                    est,
                    panels,
                    caption: &caption,
                },
                dir,
                &format!("{stem}_parameter_estimates"),
            )?);
        }
        if est
            .lyapunov_series
            .as_ref()
            .is_some_and(|v| !v[0].is_empty())
        {
            out.extend(render(
                &Lyapunov {
                    est,
                    caption: &caption,
                },
                dir,
                &format!("{stem}_lyapunov"),
            )?);
        }
    }
    Ok(out)
}

// ---------------------------------------------------------------------------
// Helpers.

fn color(i: usize) -> RGBColor {
    // Tableau 10: distinct, readable on white.
    const C: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = C[i % C.len()];
    RGBColor(r, g, b)
}

const REF_COLOR: RGBColor = RGBColor(214, 39, 40);
const ACT_COLOR: RGBColor = RGBColor(31, 119, 180);

/// A range that is never empty, padded by 5 %.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = hi - lo;
    // Finite values can still span more than f64 holds (±1e308 in a
    // damaged log): plotters would never finish its key points.
    if !(lo.is_finite() && hi.is_finite() && span.is_finite()) {
        return (0.0, 1.0);
    }
    if span <= 0.0 || span < 1e-12 * hi.abs().max(lo.abs()) {
        let d = if lo == 0.0 { 1e-9 } else { lo.abs() * 0.05 };
        return (lo - d, hi + d);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

fn union<'s>(
    series: impl IntoIterator<Item = &'s Series>,
) -> (Option<(f64, f64)>, Option<(f64, f64)>) {
    let (mut t, mut v): (Option<(f64, f64)>, Option<(f64, f64)>) = (None, None);
    for s in series {
        if let Some((a, b)) = s.time_range() {
            t = Some(t.map_or((a, b), |(x, y)| (x.min(a), y.max(b))));
        }
        if let Some((a, b)) = s.value_range() {
            v = Some(v.map_or((a, b), |(x, y)| (x.min(a), y.max(b))));
        }
    }
    (t, v)
}

fn grid(n: usize) -> (usize, usize) {
    let cols = if n > 3 { 2 } else { 1 };
    (n.div_ceil(cols).max(1), cols)
}

/// An axis label; values within 1e-9 of the axis span of 0 are "0" (the
/// tick positions carry rounding noise such as −3.4e−21).
fn tick_label(v: f64, span: f64) -> String {
    let a = v.abs();
    if a <= span.abs() * 1e-9 {
        return "0".into();
    }
    if !(1e-3..1e4).contains(&a) {
        format!("{v:.1e}")
    } else {
        // Trim trailing zeros of a short fixed form.
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.to_string() }
    }
}

/// How a legend entry is drawn.
#[derive(Clone, Copy, Debug)]
enum Mark {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Dot(RGBColor),
    Triangle(RGBColor),
}

/// Width [px] of a legend strip for `labels` (the longest label, its
/// marker and the margins), at most `max`.
fn legend_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    labels: &[&str],
    max: u32,
) -> u32 {
    let font: TextStyle = (FONT, 14).into();
    let text = labels
        .iter()
        .map(|l| {
            area.estimate_text_size(l, &font)
                .map_or(8 * l.len() as u32, |s| s.0)
        })
        .max()
        .unwrap_or(0);
    (text + 50).min(max)
}

/// The legend as a column of entries in `area` (a strip beside the chart,
/// so it never hides data), starting `top` px down.
fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Mark)],
    top: i32,
) -> Res {
    let font = (FONT, 14).into_font().color(&BLACK);
    for (k, (label, mark)) in entries.iter().enumerate() {
        let y = top + 20 * k as i32;
        let (x0, x1) = (6, 30);
        match *mark {
            Mark::Line(c, w) => area
                .draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(w)))
                .map_err(err)?,
            Mark::Dashed(c, w) => {
                for s in [x0, x0 + 10, x0 + 20] {
                    area.draw(&PathElement::new(
                        vec![(s, y), ((s + 6).min(x1), y)],
                        c.stroke_width(w),
                    ))
                    .map_err(err)?;
                }
            }
            Mark::Dot(c) => area
                .draw(&Circle::new(((x0 + x1) / 2, y), 5, c.filled()))
                .map_err(err)?,
            Mark::Triangle(c) => area
                .draw(&TriangleMarker::new(((x0 + x1) / 2, y), 6, c.filled()))
                .map_err(err)?,
        }
        area.draw(&Text::new(
            label.clone(),
            (x1 + 8, y),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// How a signal is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Style {
    /// Bucket means, 2 px (smooth signals: positions).
    Smooth,
    /// Bucket means, dashed 2 px (references over their signal).
    Dashed,
    /// Bucket means, 1 px (signals that may be noisy: torques). Thick
    /// polylines get miter spikes at sharp reversals, thin ones do not.
    Thin,
    /// A 1 px vertical min–max bar per bucket and the means: no spike of a
    /// decimated signal is lost (errors, lateness).
    Envelope,
}

/// A time plot of `lines` (label, series, color, style) on `area`.
#[allow(clippy::too_many_arguments)]
fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_desc: &str,
    lines: &[(String, &Series, RGBColor, Style)],
    hlines: &[(Option<String>, f64, RGBColor)],
    t_range: Option<(f64, f64)>,
) -> Res {
    let (t, v) = union(lines.iter().map(|l| l.1));
    let (t0, t1) = t_range.or(t).unwrap_or((0.0, 1.0));
    let (t0, t1) = if t1 > t0 { (t0, t1) } else { (t0, t0 + 1.0) };
    let (mut lo, mut hi) = v.unwrap_or((0.0, 1.0));
    for (_, y, _) in hlines {
        lo = lo.min(*y);
        hi = hi.max(*y);
    }
    let (lo, hi) = padded(lo, hi);
    let mut entries: Vec<(String, Mark)> = lines
        .iter()
        .map(|(label, _, c, style)| {
            let mark = match style {
                Style::Dashed => Mark::Dashed(*c, 2),
                _ => Mark::Line(*c, 3),
            };
            (label.clone(), mark)
        })
        .collect();
    entries.extend(
        hlines
            .iter()
            .filter_map(|(l, _, c)| l.as_ref().map(|l| (l.clone(), Mark::Dashed(*c, 2)))),
    );
    let labels: Vec<&str> = entries.iter().map(|e| e.0.as_str()).collect();
    let (w, _) = area.dim_in_pixel();
    // The same width for every panel of a figure with short labels, so
    // their time axes line up.
    let lw = legend_width(area, &labels, w / 3).max(150).min(w / 3);
    let (area, strip) = area.split_horizontally(w.saturating_sub(lw));
    let mut chart = ChartBuilder::on(&area)
        .caption(title, (FONT, 17))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(78)
        .build_cartesian_2d(t0..t1, lo..hi)
        .map_err(err)?;
    let span = hi - lo;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_desc)
        .axis_desc_style((FONT, 15))
        .label_style((FONT, 13))
        .y_label_formatter(&|v| tick_label(*v, span))
        .light_line_style(BLACK.mix(0.06))
        .draw()
        .map_err(err)?;
    for (_, s, c, style) in lines {
        let c = *c;
        let pts = s.mean_points();
        match style {
            Style::Smooth => chart.draw_series(LineSeries::new(pts, c.stroke_width(2))),
            Style::Thin => chart.draw_series(LineSeries::new(pts, c.stroke_width(1))),
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(pts, 10, 6, c.stroke_width(2)))
            }
            Style::Envelope => {
                chart
                    .draw_series(
                        s.ranges()
                            .into_iter()
                            .filter(|r| r.2 > r.1)
                            .map(|(t, a, b)| {
                                PathElement::new(vec![(t, a), (t, b)], c.stroke_width(1))
                            }),
                    )
                    .map_err(err)?;
                chart.draw_series(LineSeries::new(pts, c.stroke_width(1)))
            }
        }
        .map_err(err)?;
    }
    for (_, y, c) in hlines {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(t0, *y), (t1, *y)],
                8,
                5,
                c.stroke_width(2),
            ))
            .map_err(err)?;
    }
    // Below the chart's caption, beside the plotting area.
    legend_strip(&strip, &entries, 40)
}

/// The first of `units` (name, factor from the base unit, growing) in
/// which the largest |value| of `s` is at least 0.5, else the last.
fn scale_unit(s: &Series, units: &[(&'static str, f64)]) -> (&'static str, f64) {
    let peak = s
        .value_range()
        .map_or(0.0, |(lo, hi)| lo.abs().max(hi.abs()));
    units
        .iter()
        .find(|(_, k)| peak * k >= 0.5)
        .or(units.last())
        .copied()
        .unwrap_or(("", 1.0))
}

fn joint_name(run: &RunAnalysis, i: usize) -> String {
    run.joints
        .get(i)
        .cloned()
        .unwrap_or_else(|| format!("joint {}", i + 1))
}

fn unit_of(run: &RunAnalysis) -> &'static str {
    // The log does not say which joints are prismatic; revolute is the
    // overwhelmingly common case for the shipped robots.
    let _ = run;
    "rad"
}

// ---------------------------------------------------------------------------
// The figures.

struct Joints<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

impl Figure for Joints<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, _) = grid(self.run.plot.q.len());
        (1400, 60 + 300 * rows as u32)
    }
    fn title(&self) -> String {
        if self
            .run
            .joint
            .as_ref()
            .is_some_and(|j| j.reference_is_posture)
        {
            "Joint positions q and the law's null-space posture q_d".into()
        } else {
            "Joint positions q and references q_d".into()
        }
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let p = &self.run.plot;
        let t = union(p.q.iter().chain(&p.q_d)).0;
        let panels = root.split_evenly(grid(p.q.len()));
        let unit = unit_of(self.run);
        for (i, area) in panels.iter().enumerate().take(p.q.len()) {
            let name = joint_name(self.run, i);
            let mut lines = vec![("q".to_string(), &p.q[i], ACT_COLOR, Style::Smooth)];
            if let Some(qd) = p.q_d.get(i).filter(|s| !s.is_empty()) {
                let label = if self
                    .run
                    .joint
                    .as_ref()
                    .is_some_and(|j| j.reference_is_posture)
                {
                    "q_d (posture)"
                } else {
                    "q_d"
                };
                lines.push((label.to_string(), qd, REF_COLOR, Style::Dashed));
            }
            time_panel(area, &name, &format!("q [{unit}]"), &lines, &[], t)?;
        }
        Ok(())
    }
}

struct Errors<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

impl Figure for Errors<'_> {
    fn size(&self) -> (u32, u32) {
        let p = &self.run.plot;
        let panels = 1 + p.cartesian_error.is_some() as u32 + p.orientation_error.is_some() as u32;
        (1400, 60 + 340 * panels)
    }
    fn title(&self) -> String {
        "Tracking error".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let p = &self.run.plot;
        let mut rows: Vec<(String, String, Vec<(String, &Series, RGBColor, Style)>)> = Vec::new();
        let joint_lines: Vec<_> = p
            .joint_error
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.is_empty())
            .map(|(i, s)| (joint_name(self.run, i), s, color(i), Style::Envelope))
            .collect();
        if !joint_lines.is_empty() {
            let posture = self
                .run
                .joint
                .as_ref()
                .is_some_and(|j| j.reference_is_posture);
            let t = if posture {
                "Joint error q_d − q (q_d: the law's null-space posture)"
            } else {
                "Joint error q_d − q"
            };
            rows.push((t.into(), format!("e [{}]", unit_of(self.run)), joint_lines));
        }
        // Small errors in a unit that keeps the ticks short (µm, mrad).
        let cartesian = p.cartesian_error.as_ref().map(|s| {
            let (unit, k) = scale_unit(s, &[("m", 1.0), ("mm", 1e3), ("µm", 1e6)]);
            (unit, s.scaled(k))
        });
        let orientation = p.orientation_error.as_ref().map(|s| {
            let (unit, k) = scale_unit(s, &[("rad", 1.0), ("mrad", 1e3), ("µrad", 1e6)]);
            (unit, s.scaled(k))
        });
        if let Some((unit, s)) = &cartesian {
            rows.push((
                "Cartesian position error ‖p_d − p‖".into(),
                format!("‖e_p‖ [{unit}]"),
                vec![("position".into(), s, ACT_COLOR, Style::Envelope)],
            ));
        }
        if let Some((unit, s)) = &orientation {
            rows.push((
                "Orientation error (angle of R_d Rᵀ)".into(),
                format!("θ [{unit}]"),
                vec![("orientation".into(), s, color(4), Style::Envelope)],
            ));
        }
        let all: Vec<&Series> = rows.iter().flat_map(|r| r.2.iter().map(|l| l.1)).collect();
        let t = union(all).0;
        let panels = root.split_evenly((rows.len().max(1), 1));
        for (area, (title, y, lines)) in panels.iter().zip(&rows) {
            time_panel(area, title, y, lines, &[], t)?;
        }
        Ok(())
    }
}

struct EePath<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

/// Two orthonormal axes spanning the plane of the motion and their labels:
/// world axes when the plane's normal is within ~10° of one, else the
/// principal directions of the reference path.
fn plane_axes(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3], String, String) {
    let n = points.len().max(1) as f64;
    let mut mean = [0.0; 3];
    for p in points {
        for k in 0..3 {
            mean[k] += p[k] / n;
        }
    }
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = nalgebra::Vector3::new(p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]);
        c += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(c);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let col = |i: usize| {
        let v = eig.eigenvectors.column(i);
        [v[0], v[1], v[2]]
    };
    let (u, v, normal) = (col(idx[0]), col(idx[1]), col(idx[2]));
    let names = ["x", "y", "z"];
    let (k, big) =
        normal
            .iter()
            .enumerate()
            .map(|(k, x)| (k, x.abs()))
            .fold(
                (2, 0.0),
                |best, (k, x)| if x > best.1 { (k, x) } else { best },
            );
    let degenerate = eig.eigenvalues[idx[0]] <= 1e-18 || !big.is_finite();
    if degenerate || big > 0.985 {
        let k = if degenerate { 2 } else { k };
        let (a, b) = match k {
            0 => (1, 2),
            1 => (2, 0),
            _ => (0, 1),
        };
        let mut ea = [0.0; 3];
        let mut eb = [0.0; 3];
        ea[a] = 1.0;
        eb[b] = 1.0;
        return (
            ea,
            eb,
            format!("{} [m]", names[a]),
            format!("{} [m]", names[b]),
        );
    }
    let fmt = |w: [f64; 3]| format!("({:.2}, {:.2}, {:.2})", w[0], w[1], w[2]);
    (
        u,
        v,
        format!("along {} [m]", fmt(u)),
        format!("along {} [m]", fmt(v)),
    )
}

impl Figure for EePath<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 1000)
    }
    fn title(&self) -> String {
        "End-effector path vs reference".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let Some(path) = &self.run.plot.path else {
            return Ok(());
        };
        // A square chart and the legend beside it.
        let (_, h) = root.dim_in_pixel();
        let (root, strip) = root.split_horizontally(h);
        let mut entries = vec![
            ("reference p_d".to_string(), Mark::Dashed(REF_COLOR, 3)),
            ("end effector p".to_string(), Mark::Line(ACT_COLOR, 3)),
        ];
        let refs: Vec<[f64; 3]> = path.points.iter().map(|p| p.1).collect();
        let (u, v, ul, vl) = plane_axes(&refs);
        let proj = |p: &[f64; 3]| {
            (
                p[0] * u[0] + p[1] * u[1] + p[2] * u[2],
                p[0] * v[0] + p[1] * v[1] + p[2] * v[2],
            )
        };
        let r: Vec<(f64, f64)> = path.points.iter().map(|p| proj(&p.1)).collect();
        let a: Vec<(f64, f64)> = path.points.iter().map(|p| proj(&p.2)).collect();
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in r.iter().chain(&a) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        // Equal scales on both axes.
        let half = ((x1 - x0).max(y1 - y0) * 0.55).max(1e-6);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        // A path beyond f64's range (a damaged log): draw an empty frame.
        let (half, cx, cy) = if (half + cx.abs() + cy.abs()).is_finite() {
            (half, cx, cy)
        } else {
            (1.0, 0.0, 0.0)
        };
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(ul)
            .y_desc(vl)
            .axis_desc_style((FONT, 15))
            .label_style((FONT, 13))
            .x_label_formatter(&|v| tick_label(*v, 2.0 * half))
            .y_label_formatter(&|v| tick_label(*v, 2.0 * half))
            .light_line_style(BLACK.mix(0.06))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(DashedLineSeries::new(
                r.clone(),
                10,
                6,
                REF_COLOR.stroke_width(3),
            ))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(a.clone(), ACT_COLOR.stroke_width(2)))
            .map_err(err)?;
        if let (Some(s), Some(e)) = (a.first(), a.last()) {
            chart
                .draw_series([Circle::new(*s, 6, ACT_COLOR.filled())])
                .map_err(err)?;
            chart
                .draw_series([TriangleMarker::new(*e, 8, BLACK.filled())])
                .map_err(err)?;
            entries.push(("start".into(), Mark::Dot(ACT_COLOR)));
            entries.push(("end".into(), Mark::Triangle(BLACK)));
        }
        legend_strip(&strip, &entries, 24)
    }
}

struct Effort<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

impl Figure for Effort<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, _) = grid(self.run.plot.tau.len());
        (1400, 60 + 300 * rows as u32)
    }
    fn title(&self) -> String {
        "Applied torques τ and effort limits".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let p = &self.run.plot;
        let t = union(&p.tau).0;
        let panels = root.split_evenly(grid(p.tau.len()));
        for (i, area) in panels.iter().enumerate().take(p.tau.len()) {
            let name = joint_name(self.run, i);
            let lines = vec![("τ".to_string(), &p.tau[i], color(i), Style::Thin)];
            let limit = self
                .run
                .effort
                .limits
                .as_ref()
                .and_then(|l| l.get(i).copied().flatten());
            let peak = p.tau[i]
                .value_range()
                .map_or(0.0, |(lo, hi)| lo.abs().max(hi.abs()));
            // Limits far beyond the torque would flatten it against zero:
            // then the panel's title says how far the peak is from them.
            let (title, h): (String, Vec<(Option<String>, f64, RGBColor)>) = match limit {
                Some(l) if peak >= 0.25 * l => (
                    name,
                    vec![
                        (Some(format!("±limit {} N·m", num(l))), l, BLACK),
                        (None, -l, BLACK),
                    ],
                ),
                Some(l) => (
                    format!(
                        "{name} (limit ±{} N·m off scale; peak |τ| {:.0} % of it)",
                        num(l),
                        100.0 * peak / l
                    ),
                    Vec::new(),
                ),
                None => (name, Vec::new()),
            };
            time_panel(area, &title, "τ [N·m]", &lines, &h, t)?;
        }
        Ok(())
    }
}

struct ContactForces<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

impl Figure for ContactForces<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 60 + 2 * 340)
    }
    fn title(&self) -> String {
        "Contact force and penetration".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let c = &self.run.plot.contact;
        let mut lines = Vec::new();
        if let Some(s) = &c.normal_force {
            lines.push((
                "F_n (all planes)".to_string(),
                s,
                ACT_COLOR,
                Style::Envelope,
            ));
        }
        if let Some(s) = &c.force_along_reference {
            lines.push((
                "f along the reference".to_string(),
                s,
                color(2),
                Style::Thin,
            ));
        }
        if let Some(s) = &c.force_reference {
            lines.push(("reference |f_ref|".to_string(), s, REF_COLOR, Style::Dashed));
        }
        let t = union(lines.iter().map(|l| l.1)).0;
        let panels = root.split_evenly((2, 1));
        time_panel(&panels[0], "Contact force", "F [N]", &lines, &[], t)?;
        if let Some(s) = &c.penetration {
            let pen = vec![("max penetration".to_string(), s, color(3), Style::Envelope)];
            time_panel(&panels[1], "Penetration", "δ [m]", &pen, &[], t)?;
        }
        Ok(())
    }
}

struct Lateness<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

impl Figure for Lateness<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 560)
    }
    fn title(&self) -> String {
        "Wake-up lateness of the plant".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        root.fill(&WHITE).map_err(err)?;
        let Some(s) = &self.run.plot.lateness else {
            return Ok(());
        };
        let title = format!("{} — {}", self.title(), self.caption);
        time_panel(
            root,
            &title,
            "lateness [µs]",
            &[("min–max".into(), s, ACT_COLOR, Style::Envelope)],
            &[],
            None,
        )
    }
}

struct Percentiles<'a> {
    run: &'a RunAnalysis,
    caption: &'a str,
}

/// "99.9%" for x = 1/(1 − p) = 1000.
fn percentile_label(x: f64) -> String {
    if x <= 1.0 {
        return "0%".into();
    }
    let p = 100.0 * (1.0 - 1.0 / x);
    let digits = ((x.log10().floor() as i32) - 2).clamp(0, 6) as usize;
    let s = format!("{p:.digits$}");
    format!("{s}%")
}

/// A latency tick label in µs: "0.5", "20", "1 000", "24 000".
fn us_label(v: f64) -> String {
    if !v.is_finite() || v <= 0.0 {
        return "0".into();
    }
    if v < 1.0 {
        let s = format!("{v:.3}");
        return s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    let digits = format!("{:.0}", v);
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push('\u{2009}');
        }
        out.push(c);
    }
    out
}

/// The percentiles marked on the plot: (label, p, x = 1/(1 − p)).
const MARKED: [(&str, f64, f64); 3] = [
    ("p50", 0.5, 2.0),
    ("p99", 0.99, 100.0),
    ("p99.9", 0.999, 1000.0),
];

impl Figure for Percentiles<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 800)
    }
    fn title(&self) -> String {
        "Latency by percentile".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let rows: Vec<_> = self
            .run
            .latency
            .iter()
            .filter(|r| r.curve.len() >= 2)
            .collect();
        // One source for all: say it once, in the caption.
        let one_source = rows.windows(2).all(|w| w[0].source == w[1].source);
        let caption = match rows.first() {
            Some(r) if one_source => format!("{}, from the {}s", self.caption, r.source.label()),
            _ => self.caption.to_string(),
        };
        let root = framed(root, &self.title(), &caption)?;
        // (label, points, the marked percentiles' values, sample count)
        type Curve = (String, Vec<(f64, f64)>, [f64; 3], f64);
        let curves: Vec<Curve> = rows
            .iter()
            .map(|r| {
                let count = r.stats.count.max(2) as f64;
                let pts: Vec<(f64, f64)> = r
                    .curve
                    .iter()
                    .map(|&(q, v)| {
                        (
                            if q < 1.0 {
                                (1.0 / (1.0 - q)).min(count)
                            } else {
                                count
                            },
                            v,
                        )
                    })
                    .collect();
                let label = if one_source {
                    r.key.clone()
                } else {
                    format!("{} ({})", r.key, r.source.label())
                };
                let s = &r.stats;
                let marks = [s.p50_ns, s.p99_ns, s.p999_ns].map(|v| v as f64 / 1e3);
                (label, pts, marks, count)
            })
            .collect();
        let x_max = curves
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.0))
            .fold(10.0f64, f64::max)
            .max(10.0);
        let x_max = 10f64.powf(x_max.log10().ceil());
        // A log y axis (as HdrHistogram's plotter): the tail and the body
        // are both readable. Zeros sit on the axis's floor.
        let positive = curves
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.1))
            .filter(|v| *v > 0.0 && v.is_finite());
        let (lo, hi) = positive.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let (y_lo, y_hi) = if hi > 0.0 {
            (lo / 1.5, hi * 1.6)
        } else {
            (0.1, 10.0)
        };
        let labels: Vec<&str> = curves.iter().map(|c| c.0.as_str()).collect();
        let (w, _) = root.dim_in_pixel();
        let lw = legend_width(&root, &labels, w / 3).max(250);
        let (area, strip) = root.split_horizontally(w.saturating_sub(lw));
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .margin_right(36)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d((1.0..x_max).log_scale(), (y_lo..y_hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("percentile (log scale of 1/(1 − p))")
            .y_desc("latency [µs] (log scale)")
            .axis_desc_style((FONT, 15))
            .label_style((FONT, 13))
            .x_label_formatter(&|x| percentile_label(*x))
            .y_label_formatter(&|v| us_label(*v))
            .light_line_style(BLACK.mix(0.06))
            .draw()
            .map_err(err)?;
        for (label, _, x) in MARKED {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x, y_lo), (x, y_hi)],
                    6,
                    6,
                    BLACK.mix(0.55).stroke_width(1),
                ))
                .map_err(err)?;
            chart
                .draw_series([Text::new(
                    label.to_string(),
                    (x * 1.08, y_hi / 1.15),
                    (FONT, 14).into_font().color(&BLACK),
                )])
                .map_err(err)?;
        }
        let floor = |v: f64| v.max(y_lo);
        for (i, (_, pts, marks, count)) in curves.iter().enumerate() {
            let c = color(i);
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(x, v)| (x, floor(v))),
                    c.stroke_width(2),
                ))
                .map_err(err)?;
            // The marked percentiles the histogram has enough values for.
            chart
                .draw_series(
                    MARKED
                        .iter()
                        .zip(marks)
                        .filter(|((_, _, x), _)| *x <= *count)
                        .map(|((_, _, x), v)| Circle::new((*x, floor(*v)), 4, c.filled())),
                )
                .map_err(err)?;
        }
        let mut entries: Vec<(String, Mark)> = curves
            .iter()
            .enumerate()
            .map(|(i, c)| (c.0.clone(), Mark::Line(color(i), 3)))
            .collect();
        entries.push(("● p50, p99, p99.9 of each".into(), Mark::Dashed(BLACK, 1)));
        legend_strip(&strip, &entries, 24)
    }
}

/// Most panels of the estimate figure.
pub const MAX_ESTIMATE_PANELS: usize = 30;

/// The parameters to draw: those that adapt (Γ > 0, or every one when the
/// gains are not in the log) and have a series.
fn estimate_panels(est: &super::estimates::ParameterEstimates) -> Vec<usize> {
    (0..est.series.len())
        .filter(|&i| !est.series[i].is_empty())
        .filter(|&i| est.gamma.get(i).copied().flatten().is_none_or(|g| g > 0.0))
        .take(MAX_ESTIMATE_PANELS)
        .collect()
}

struct Estimates<'a> {
    est: &'a super::estimates::ParameterEstimates,
    panels: Vec<usize>,
    caption: &'a str,
}

impl Figure for Estimates<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, _) = grid(self.panels.len());
        (1400, 60 + 280 * rows as u32)
    }
    fn title(&self) -> String {
        "Parameter estimates and their true values".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let e = self.est;
        let t = union(self.panels.iter().map(|&i| &e.series[i])).0;
        let areas = root.split_evenly(grid(self.panels.len()));
        for (area, &i) in areas.iter().zip(&self.panels) {
            let name = e
                .names
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("parameter {i}"));
            let lines = [(
                "estimate".to_string(),
                &e.series[i],
                ACT_COLOR,
                Style::Smooth,
            )];
            let truth = e.truth.get(i).copied().flatten();
            let hlines: Vec<(Option<String>, f64, RGBColor)> = truth
                .map(|v| (Some("true".to_string()), v, REF_COLOR))
                .into_iter()
                .collect();
            time_panel(area, &name, "value [SI]", &lines, &hlines, t)?;
        }
        Ok(())
    }
}

struct Lyapunov<'a> {
    est: &'a super::estimates::ParameterEstimates,
    caption: &'a str,
}

impl Figure for Lyapunov<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 600)
    }
    fn title(&self) -> String {
        "Lyapunov function V = ½ sᵀ M s + ½ ãᵀ Γ⁻¹ ã".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        root.fill(&WHITE).map_err(err)?;
        let Some(v) = &self.est.lyapunov_series else {
            return Ok(());
        };
        let title = format!("{} — {}", self.title(), self.caption);
        time_panel(
            root,
            &title,
            "V [J]",
            &[
                ("V".into(), &v[0], ACT_COLOR, Style::Smooth),
                ("½ sᵀ M s".into(), &v[1], color(2), Style::Thin),
                ("½ ãᵀ Γ⁻¹ ã".into(), &v[2], color(3), Style::Dashed),
            ],
            &[],
            None,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_ranges_stay_finite_for_values_spanning_more_than_f64() {
        let (lo, hi) = padded(-1e308, 1e308);
        assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{lo} {hi}");
        let (lo, hi) = padded(1.0, 1.0);
        assert!(lo < 1.0 && hi > 1.0);
    }

    #[test]
    fn labels() {
        assert_eq!(percentile_label(1.0), "0%");
        assert_eq!(percentile_label(10.0), "90%");
        assert_eq!(percentile_label(100.0), "99%");
        assert_eq!(percentile_label(1000.0), "99.9%");
        assert_eq!(percentile_label(1e4), "99.99%");
        assert_eq!(tick_label(0.25, 1.0), "0.25");
        assert_eq!(tick_label(-3.4e-21, 1e-5), "0");
        assert_eq!(tick_label(2e-5, 1e-4), "2.0e-5");
        assert!(padded(1.0, 1.0).0 < 1.0);
        assert_eq!(us_label(0.5), "0.5");
        assert_eq!(us_label(20.0), "20");
        assert_eq!(us_label(1000.0), "1\u{2009}000");
        assert_eq!(us_label(24_000.0), "24\u{2009}000");
    }

    #[test]
    fn small_errors_get_a_unit_with_short_ticks() {
        let mut s = Series::new(16);
        s.push(0, 0.0, 1.4e-5);
        s.push(1, 0.001, -2e-6);
        let units = [("m", 1.0), ("mm", 1e3), ("µm", 1e6)];
        assert_eq!(scale_unit(&s, &units), ("µm", 1e6));
        let um = s.scaled(1e6);
        let (lo, hi) = um.value_range().unwrap();
        assert!(
            (lo + 2.0).abs() < 1e-9 && (hi - 14.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        let mut big = Series::new(16);
        big.push(0, 0.0, 0.7);
        assert_eq!(scale_unit(&big, &units).0, "m");
    }

    #[test]
    fn plane_of_a_tilted_circle_and_of_a_horizontal_one() {
        let circle = |n: [f64; 3]| -> Vec<[f64; 3]> {
            let n = nalgebra::Vector3::from(n).normalize();
            let a = n.cross(&nalgebra::Vector3::x()).normalize();
            let b = n.cross(&a);
            (0..100)
                .map(|k| {
                    let t = k as f64 * 0.0628;
                    let p = a * t.cos() * 0.1 + b * t.sin() * 0.1;
                    [p.x + 0.5, p.y, p.z + 0.3]
                })
                .collect()
        };
        let (u, v, ul, _) = plane_axes(&circle([0.0, 0.0, 1.0]));
        assert_eq!((u, v), ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]));
        assert_eq!(ul, "x [m]");
        let (u, v, ul, _) = plane_axes(&circle([0.0, 1.0, 1.0]));
        let n = nalgebra::Vector3::from(u).cross(&nalgebra::Vector3::from(v));
        assert!((n.y.abs() - 0.5f64.sqrt()).abs() < 1e-6, "{n}");
        assert!(ul.starts_with("along"));
    }
}
