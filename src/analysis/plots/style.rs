//! Axes, legends and styles the figures share: colours, padded ranges,
//! tick labels, legend strips and the time-series panel.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure::*;
use crate::analysis::RunAnalysis;
use crate::analysis::series::Series;

pub(super) fn color(i: usize) -> RGBColor {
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

pub(super) const REF_COLOR: RGBColor = RGBColor(214, 39, 40);
pub(super) const ACT_COLOR: RGBColor = RGBColor(31, 119, 180);

/// A range that is never empty, padded by 5 %.
pub(super) fn padded(lo: f64, hi: f64) -> (f64, f64) {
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

/// A closed range `(lo, hi)`, none for no finite data.
pub(super) type Span = Option<(f64, f64)>;

/// (time span, value span) of every sample of `series`.
pub(super) fn union<'s>(series: impl IntoIterator<Item = &'s Series>) -> (Span, Span) {
    let (mut t, mut v): (Span, Span) = (None, None);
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

pub(super) fn grid(n: usize) -> (usize, usize) {
    let cols = if n > 3 { 2 } else { 1 };
    (n.div_ceil(cols).max(1), cols)
}

/// An axis label; values within 1e-9 of the axis span of 0 are "0" (the
/// tick positions carry rounding noise such as −3.4e−21).
pub(super) fn tick_label(v: f64, span: f64) -> String {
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
pub(super) enum Mark {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Dot(RGBColor),
    Triangle(RGBColor),
}

/// Width [px] of a legend strip for `labels` (the longest label, its
/// marker and the margins), at most `max`.
pub(super) fn legend_width<DB: DrawingBackend>(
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
pub(super) fn legend_strip<DB: DrawingBackend>(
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
pub(super) enum Style {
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
pub(super) fn time_panel<DB: DrawingBackend>(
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
pub(super) fn scale_unit(s: &Series, units: &[(&'static str, f64)]) -> (&'static str, f64) {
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

pub(super) fn joint_name(run: &RunAnalysis, i: usize) -> String {
    run.joints
        .get(i)
        .cloned()
        .unwrap_or_else(|| format!("joint {}", i + 1))
}

pub(super) fn unit_of(run: &RunAnalysis) -> &'static str {
    // The log does not say which joints are prismatic; revolute is the
    // overwhelmingly common case for the shipped robots.
    let _ = run;
    "rad"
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
}
