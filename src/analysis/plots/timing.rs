//! The timing figures: wake-up lateness and latency percentiles.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::figure::*;
use super::style::*;
use crate::analysis::RunAnalysis;

pub(super) struct Lateness<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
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

pub(super) struct Percentiles<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
}

/// "99.9%" for x = 1/(1 − p) = 1000.
pub(super) fn percentile_label(x: f64) -> String {
    if x <= 1.0 {
        return "0%".into();
    }
    let p = 100.0 * (1.0 - 1.0 / x);
    let digits = ((x.log10().floor() as i32) - 2).clamp(0, 6) as usize;
    let s = format!("{p:.digits$}");
    format!("{s}%")
}

/// A latency tick label in µs: "0.5", "20", "1 000", "24 000".
pub(super) fn us_label(v: f64) -> String {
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
pub(super) const MARKED: [(&str, f64, f64); 3] = [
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

#[cfg(test)]
mod tests {
    use super::super::style::{padded, tick_label};
    use super::*;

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
}
