//! [`write_all`]: every figure a run has data for.

use std::path::Path;

use super::contact::*;
use super::estimates::*;
use super::figure::*;
use super::motion::*;
use super::timing::*;
use crate::analysis::RunAnalysis;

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
