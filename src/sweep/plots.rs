//! The report's figures (PNG, plotters, the bundled font of
//! [`crate::analysis::plots`]): a metric against each numeric grid axis
//! (every case a dot, the mean per value a line, one line per group with
//! `--by`), a heatmap over two numeric grid axes, and for random axes the
//! metric's histogram, its CDF and a scatter plot against each sampled
//! parameter.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (900, 560);

type Res<T> = Result<T, String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Colour `k` of a group.
fn palette(k: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    P[k % P.len()]
}

/// `lo..hi` padded so that it is never empty.
fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        lo.abs().max(1.0) * 0.05
    };
    Some((lo - pad, hi + pad))
}

/// One group's points `(x, y)`.
pub struct Group {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// The metric against a numeric axis: every case a dot, and with
/// `mean_line` the mean per x as a line (a grid axis; a sampled
/// parameter gets the dots only: a scatter plot).
pub fn xy(
    path: &Path,
    title: &str,
    (x, y): (&str, &str),
    groups: &[Group],
    mean_line: bool,
) -> Res<PathBuf> {
    crate::analysis::plots::register_font();
    let all = || groups.iter().flat_map(|g| g.points.iter());
    let (Some((x0, x1)), Some((y0, y1))) = (range(all().map(|p| p.0)), range(all().map(|p| p.1)))
    else {
        return Err("no finite values to plot".into());
    };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x)
        .y_desc(y)
        .label_style((FONT, 14))
        .draw()
        .map_err(err)?;
    for (k, g) in groups.iter().enumerate() {
        let c = palette(k);
        chart
            .draw_series(
                g.points
                    .iter()
                    .map(|&p| Circle::new(p, 3, c.mix(0.45).filled())),
            )
            .map_err(err)?;
        if !mean_line {
            if groups.len() > 1 {
                let c2 = c;
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                    .map_err(err)?
                    .label(g.name.clone())
                    .legend(move |(a, b)| Circle::new((a + 10, b), 4, c2.filled()));
            }
            continue;
        }
        let mut xs: Vec<f64> = g
            .points
            .iter()
            .map(|p| p.0)
            .filter(|v| v.is_finite())
            .collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        let mean: Vec<(f64, f64)> = xs
            .iter()
            .filter_map(|&xv| {
                let ys: Vec<f64> = g
                    .points
                    .iter()
                    .filter(|p| p.0 == xv && p.1.is_finite())
                    .map(|p| p.1)
                    .collect();
                (!ys.is_empty()).then(|| (xv, ys.iter().sum::<f64>() / ys.len() as f64))
            })
            .collect();
        let s = chart
            .draw_series(LineSeries::new(mean, c.stroke_width(2)))
            .map_err(err)?;
        if groups.len() > 1 {
            s.label(g.name.clone()).legend(move |(a, b)| {
                PathElement::new(vec![(a, b), (a + 20, b)], c.stroke_width(2))
            });
        }
    }
    if groups.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(path.to_path_buf())
}

/// A heatmap of `z[i][j]` (`None`: no value) over the values `xs` × `ys`.
pub fn heatmap(
    path: &Path,
    title: &str,
    (x, xs): (&str, &[String]),
    (y, ys): (&str, &[String]),
    z: &[Vec<Option<f64>>],
) -> Res<PathBuf> {
    crate::analysis::plots::register_font();
    let Some((lo, hi)) = range(z.iter().flatten().flatten().copied()) else {
        return Err("no finite values to plot".into());
    };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (nx, ny) = (xs.len(), ys.len());
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{title} (blue {lo:.3e} … red {hi:.3e})"),
            (FONT, 18),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)
        .map_err(err)?;
    // cell i is centred on i: label the integer ticks only
    let at = |names: &[String], v: f64| {
        let i = v.round();
        if (v - i).abs() > 1e-6 || i < 0.0 {
            return String::new();
        }
        names.get(i as usize).cloned().unwrap_or_default()
    };
    let xl = |v: &f64| at(xs, *v);
    let yl = |v: &f64| at(ys, *v);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x)
        .y_desc(y)
        .x_labels(nx.min(12))
        .y_labels(ny.min(12))
        .x_label_formatter(&xl)
        .y_label_formatter(&yl)
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    let color = |v: f64| {
        let t = if hi > lo {
            ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        RGBColor((40.0 + 215.0 * t) as u8, 60, (255.0 - 215.0 * t) as u8)
    };
    for (i, col) in z.iter().enumerate() {
        for (j, v) in col.iter().enumerate() {
            let style = match v {
                Some(v) if v.is_finite() => color(*v).filled(),
                _ => RGBColor(200, 200, 200).filled(),
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (i as f64 - 0.5, j as f64 - 0.5),
                        (i as f64 + 0.5, j as f64 + 0.5),
                    ],
                    style,
                )))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(path.to_path_buf())
}

/// The histogram (left) and the empirical CDF (right) of each group's values.
pub fn histogram_cdf(
    path: &Path,
    title: &str,
    x: &str,
    groups: &[(String, Vec<f64>)],
) -> Res<PathBuf> {
    crate::analysis::plots::register_font();
    let Some((x0, x1)) = range(groups.iter().flat_map(|g| g.1.iter().copied())) else {
        return Err("no finite values to plot".into());
    };
    let bins = 30usize;
    let width = (x1 - x0) / bins as f64;
    let counts: Vec<Vec<usize>> = groups
        .iter()
        .map(|(_, v)| {
            let mut c = vec![0; bins];
            for &x in v.iter().filter(|x| x.is_finite()) {
                c[(((x - x0) / width) as usize).min(bins - 1)] += 1;
            }
            c
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64;
    let root = BitMapBackend::new(path, (SIZE.0 * 3 / 2, SIZE.1)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, (FONT, 20)).map_err(err)?;
    let (left, right) = root.split_horizontally(SIZE.0 * 3 / 4);
    let mut h = ChartBuilder::on(&left)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0.0..top * 1.05)
        .map_err(err)?;
    h.configure_mesh()
        .x_desc(x)
        .y_desc("cases")
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    for (k, c) in counts.iter().enumerate() {
        let col = palette(k);
        h.draw_series(c.iter().enumerate().map(|(b, &n)| {
            let a = x0 + b as f64 * width;
            Rectangle::new([(a, 0.0), (a + width, n as f64)], col.mix(0.45).filled())
        }))
        .map_err(err)?;
    }
    let mut cdf = ChartBuilder::on(&right)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0.0..1.0)
        .map_err(err)?;
    cdf.configure_mesh()
        .x_desc(x)
        .y_desc("fraction of cases ≤ x")
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    for (k, (name, v)) in groups.iter().enumerate() {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        let n = s.len().max(1) as f64;
        let pts: Vec<(f64, f64)> = s
            .iter()
            .enumerate()
            .map(|(i, &x)| (x, (i + 1) as f64 / n))
            .collect();
        let col = palette(k);
        let series = cdf
            .draw_series(LineSeries::new(pts, col.stroke_width(2)))
            .map_err(err)?;
        if groups.len() > 1 {
            series.label(name.clone()).legend(move |(a, b)| {
                PathElement::new(vec![(a, b), (a + 20, b)], col.stroke_width(2))
            });
        }
    }
    if groups.len() > 1 {
        cdf.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(path.to_path_buf())
}
