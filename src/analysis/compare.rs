//! Side-by-side comparison of several runs: one column per run, each
//! number of the second and later runs followed by its ratio to the first
//! run's (e.g. computed torque vs PD + gravity, exact vs mismatched model).

use super::table::{Section, num};
use super::{LatencyRow, RunAnalysis};

/// Ratio `v / base` for people: "×0.52"; empty when it means nothing.
fn ratio(v: f64, base: f64) -> String {
    if !(v.is_finite() && base.is_finite()) || base == 0.0 {
        if v == base {
            return "×1".into();
        }
        return String::new();
    }
    let r = v / base;
    if (0.01..100.0).contains(&r.abs()) {
        format!("×{r:.2}")
    } else {
        format!("×{r:.2e}")
    }
}

/// The comparison table of `runs` (the first is the baseline).
pub fn table(runs: &[RunAnalysis]) -> Section {
    let mut header = vec![String::new()];
    for (k, r) in runs.iter().enumerate() {
        header.push(if k == 0 {
            format!("{} (baseline)", r.short_name())
        } else {
            r.short_name()
        });
    }
    let mut s = Section {
        title: format!(
            "Comparison of {} runs (ratios against {})",
            runs.len(),
            runs.first().map_or(String::new(), RunAnalysis::short_name)
        ),
        header,
        rows: Vec::new(),
        left_values: false,
    };
    for (label, f) in [
        (
            "experiment",
            (|r: &RunAnalysis| r.meta.experiment.clone()) as fn(&RunAnalysis) -> Option<String>,
        ),
        ("controller law", |r: &RunAnalysis| {
            r.meta.controller_law.clone()
        }),
    ] {
        let mut r = vec![label.to_string()];
        r.extend(runs.iter().map(|run| f(run).unwrap_or_else(|| "—".into())));
        s.rows.push(r);
    }
    let mut row = |label: String, values: Vec<Option<f64>>, integer: bool| {
        let base = values.first().copied().flatten();
        let mut r = vec![label];
        for (k, v) in values.iter().enumerate() {
            r.push(match v {
                None => "—".into(),
                Some(v) => {
                    let text = if integer { format!("{v:.0}") } else { num(*v) };
                    match (k, base) {
                        (0, _) | (_, None) => text,
                        (_, Some(b)) => {
                            let q = ratio(*v, b);
                            if q.is_empty() {
                                text
                            } else {
                                format!("{text} ({q})")
                            }
                        }
                    }
                }
            });
        }
        s.rows.push(r);
    };
    let all = |f: &dyn Fn(&RunAnalysis) -> Option<f64>| runs.iter().map(f).collect::<Vec<_>>();
    row("duration [s]".into(), all(&|r| Some(r.duration_s)), false);
    row("ticks".into(), all(&|r| Some(r.ticks as f64)), true);
    row(
        "missed commands".into(),
        all(&|r| Some(r.missed_commands as f64)),
        true,
    );
    row(
        "longest missed streak".into(),
        all(&|r| Some(r.longest_missed_streak as f64)),
        true,
    );
    row(
        "dropped messages".into(),
        all(&|r| Some(r.dropped_messages as f64)),
        true,
    );
    row(
        "safe-mode events".into(),
        all(&|r| Some(r.safe_mode_events as f64)),
        true,
    );
    let joints = runs.iter().map(|r| r.joints.len()).max().unwrap_or(0);
    let joint_name = |i: usize| {
        runs.iter()
            .find_map(|r| r.joints.get(i).cloned())
            .unwrap_or_else(|| format!("joint {}", i + 1))
    };
    for i in 0..joints {
        row(
            format!("RMS error {} [rad]", joint_name(i)),
            all(&|r| r.joint.as_ref().and_then(|j| j.rms_rad.get(i).copied())),
            false,
        );
    }
    for i in 0..joints {
        row(
            format!("max error {} [rad]", joint_name(i)),
            all(&|r| r.joint.as_ref().and_then(|j| j.max_rad.get(i).copied())),
            false,
        );
    }
    if runs.iter().any(|r| r.cartesian.is_some()) {
        row(
            "Cartesian RMS error [m]".into(),
            all(&|r| r.cartesian.as_ref().map(|c| c.rms_m)),
            false,
        );
        row(
            "Cartesian max error [m]".into(),
            all(&|r| r.cartesian.as_ref().map(|c| c.max_m)),
            false,
        );
        row(
            "orientation RMS error [rad]".into(),
            all(&|r| r.cartesian.as_ref().and_then(|c| c.orientation_rms_rad)),
            false,
        );
        row(
            "orientation max error [rad]".into(),
            all(&|r| r.cartesian.as_ref().and_then(|c| c.orientation_max_rad)),
            false,
        );
    }
    if runs.iter().any(|r| r.contact.is_some()) {
        type Get = fn(&super::contact::ContactFigures) -> Option<f64>;
        for (label, g, integer) in [
            (
                "time in contact [s]",
                (|c| Some(c.time_in_contact_s)) as Get,
                false,
            ),
            ("mean contact force [N]", |c| c.contact_force_mean_n, false),
            ("peak contact force [N]", |c| c.peak_contact_force_n, false),
            ("contact losses", |c| Some(c.contact_losses as f64), true),
            ("max penetration [m]", |c| c.penetration_max_m, false),
            (
                "energy injected in contact [J]",
                |c| c.contact_energy_injected_j,
                false,
            ),
            ("force RMS error [N]", |c| c.force_rms_error_n, false),
            ("force max error [N]", |c| c.force_max_error_n, false),
            (
                "observer τ_ext RMS error [N·m]",
                |c| c.tau_ext_estimate_rms_error_nm,
                false,
            ),
            (
                "observer τ_ext max error [N·m]",
                |c| c.tau_ext_estimate_max_error_nm,
                false,
            ),
        ] {
            row(
                label.into(),
                all(&|r| r.contact.as_ref().and_then(g)),
                integer,
            );
        }
    }
    for i in 0..joints {
        row(
            format!("RMS τ {} [N·m]", joint_name(i)),
            all(&|r| r.effort.rms.get(i).copied()),
            false,
        );
    }
    row(
        "saturated [%]".into(),
        all(&|r| r.saturated_fraction.map(|f| 100.0 * f)),
        false,
    );
    let mut keys: Vec<&str> = Vec::new();
    for r in runs {
        for l in &r.latency {
            if !keys.contains(&l.key.as_str()) {
                keys.push(&l.key);
            }
        }
    }
    for key in keys {
        for (label, f) in [
            (
                "p50",
                (|l: &LatencyRow| l.stats.p50_ns) as fn(&LatencyRow) -> u64,
            ),
            ("p99", |l: &LatencyRow| l.stats.p99_ns),
            ("max", |l: &LatencyRow| l.stats.max_ns),
        ] {
            row(
                format!("{key} {label} [µs]"),
                all(&|r| r.latency(key).map(|l| f(l) as f64 / 1e3)),
                false,
            );
        }
    }
    s
}

/// The comparison as text for the terminal.
pub fn text(runs: &[RunAnalysis]) -> String {
    table(runs).to_text()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios() {
        assert_eq!(ratio(2.0, 4.0), "×0.50");
        assert_eq!(ratio(0.0, 0.0), "×1");
        assert_eq!(ratio(1.0, 0.0), "");
        assert_eq!(ratio(1e-6, 1.0), "×1.00e-6");
    }
}
