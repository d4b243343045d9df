//! The adaptive laws' figures: parameter estimates and the Lyapunov
//! function.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::figure::*;
use super::style::*;

/// Most panels of the estimate figure.
pub const MAX_ESTIMATE_PANELS: usize = 30;

/// The parameters to draw: those that adapt (Γ > 0, or every one when the
/// gains are not in the log) and have a series.
pub(super) fn estimate_panels(est: &crate::analysis::estimates::ParameterEstimates) -> Vec<usize> {
    (0..est.series.len())
        .filter(|&i| !est.series[i].is_empty())
        .filter(|&i| est.gamma.get(i).copied().flatten().is_none_or(|g| g > 0.0))
        .take(MAX_ESTIMATE_PANELS)
        .collect()
}

pub(super) struct Estimates<'a> {
    pub(super) est: &'a crate::analysis::estimates::ParameterEstimates,
    pub(super) panels: Vec<usize>,
    pub(super) caption: &'a str,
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

pub(super) struct Lyapunov<'a> {
    pub(super) est: &'a crate::analysis::estimates::ParameterEstimates,
    pub(super) caption: &'a str,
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
