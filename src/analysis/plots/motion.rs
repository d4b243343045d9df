//! The figures of the motion: joints, tracking errors, the end-effector
//! path, effort.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::figure::*;
use super::style::*;
use crate::analysis::RunAnalysis;
use crate::analysis::series::Series;
use crate::analysis::table::num;

pub(super) struct Joints<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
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

pub(super) struct Errors<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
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
        // (panel title, unit, the panel's lines: label, series, colour, style)
        type Line<'a> = (String, &'a Series, RGBColor, Style);
        let mut rows: Vec<(String, String, Vec<Line>)> = Vec::new();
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

pub(super) struct EePath<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
}

/// Two orthonormal axes spanning the plane of the motion and their labels:
/// world axes when the plane's normal is within ~10° of one, else the
/// principal directions of the reference path.
pub(super) fn plane_axes(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3], String, String) {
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

pub(super) struct Effort<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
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

#[cfg(test)]
mod tests {
    use super::*;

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
