//! The outputs of one run: the table for people ([`text`]), the JSON
//! object ([`json`]) and the Markdown report ([`markdown`]). The text and
//! Markdown tables are rendered from the same [`Section`]s, so they show
//! the same numbers.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::{Map, Value, json};

use super::plots::PlotFile;
pub use super::table::{Section, num};
use super::{LatencyRow, RunAnalysis};

fn opt(v: Option<f64>) -> String {
    v.map_or("—".into(), num)
}

fn us(ns: u64) -> String {
    format!("{:.2}", ns as f64 / 1e3)
}

/// One-line description of the run (experiment, law, reference, clock).
pub fn describe(run: &RunAnalysis) -> String {
    let m = &run.meta;
    let mut parts = Vec::new();
    if let Some(e) = &m.experiment {
        parts.push(format!("experiment {e}"));
    }
    if let Some(l) = &m.controller_law {
        parts.push(format!("law {l}"));
    }
    if let Some(r) = &m.reference {
        parts.push(format!("{r} reference"));
    }
    if let Some(c) = &m.clock {
        parts.push(format!("{c} clock"));
    }
    if run.period_ns > 0 {
        parts.push(format!("{} Hz", num(1e9 / run.period_ns as f64)));
    }
    if parts.is_empty() {
        "no run metadata".into()
    } else {
        parts.join(" · ")
    }
}

fn log_state(run: &RunAnalysis) -> String {
    let mut s = format!(
        "{} messages, {:.1} MB",
        run.messages,
        run.bytes as f64 / 1e6
    );
    s.push_str(if run.finalized {
        ", finalized"
    } else {
        ", no summary"
    });
    s.push_str(if run.complete {
        ", complete (final state logged)"
    } else if run.stopped_at_window_end {
        ", read up to the end of the time window"
    } else {
        ", final state missing"
    });
    s
}

/// The sections of one run, shared by [`text`] and [`markdown`].
pub fn sections(run: &RunAnalysis) -> Vec<Section> {
    let mut out = Vec::new();
    let mut s = Section::new("Run", vec![String::new(), String::new()]);
    s.left_values = true;
    let window = match (run.from_s, run.to_s) {
        (None, None) => String::new(),
        (a, b) => format!(
            " in [{}, {}] s",
            a.map_or("start".into(), num),
            b.map_or("end".into(), num)
        ),
    };
    s.row(vec![
        "duration".into(),
        format!("{} s ({} ticks){window}", num(run.duration_s), run.ticks),
    ]);
    s.row(vec![
        "missed commands (deadline misses)".into(),
        format!(
            "{} (longest streak {} ticks)",
            run.missed_commands, run.longest_missed_streak
        ),
    ]);
    s.row(vec!["plant overruns".into(), run.overruns.to_string()]);
    let per_topic = if run.dropped_per_topic.is_empty() {
        String::new()
    } else {
        let v: Vec<String> = run
            .dropped_per_topic
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        format!(": {}", v.join(", "))
    };
    s.row(vec![
        "dropped messages".into(),
        format!(
            "{}{per_topic} (drop events: {})",
            run.dropped_messages, run.drop_events
        ),
    ]);
    s.row(vec![
        "safe-mode events".into(),
        run.safe_mode_events.to_string(),
    ]);
    s.row(vec![
        "saturated".into(),
        run.saturated_fraction.map_or("—".into(), |f| {
            format!("{:.2} % of ticks ({})", f * 100.0, run.saturated_ticks)
        }),
    ]);
    let c = &run.controller;
    if c.singular + c.nonfinite_guard + c.ik_failed > 0 {
        s.row(vec![
            "controller flags".into(),
            format!(
                "singular {}, NaN guard {}, IK failed {}",
                c.singular, c.nonfinite_guard, c.ik_failed
            ),
        ]);
    }
    out.push(s);

    let mut header = vec![String::new()];
    header.extend(run.joints.iter().cloned());
    if let Some(j) = &run.joint {
        let what = if j.reference_is_posture {
            " (vs null-space posture)"
        } else {
            ""
        };
        let mut t = Section::new(
            format!(
                "Joint tracking error{what}, from {} s ({} ticks)",
                num(run.skip_transient_s),
                j.samples
            ),
            header.clone(),
        );
        let row = |label: &str, v: &[f64]| {
            let mut r = vec![label.to_string()];
            r.extend(v.iter().map(|&x| num(x)));
            r
        };
        t.row(row("RMS [rad]", &j.rms_rad));
        t.row(row("max [rad]", &j.max_rad));
        t.row(row("time of max [s]", &j.max_time_s));
        t.row(row("final [rad]", &j.final_rad));
        out.push(t);
    }
    if let Some(c) = &run.cartesian {
        let mut t = Section::new(
            format!("Cartesian tracking error ({} ticks)", c.samples),
            vec![
                String::new(),
                "RMS".into(),
                "max".into(),
                "time of max [s]".into(),
            ],
        );
        t.row(vec![
            "position [m]".into(),
            num(c.rms_m),
            num(c.max_m),
            num(c.max_time_s),
        ]);
        match (c.orientation_rms_rad, c.orientation_max_rad) {
            (Some(r), Some(m)) => t.row(vec![
                "orientation [rad]".into(),
                num(r),
                num(m),
                String::new(),
            ]),
            _ => t.row(vec![
                "orientation [rad]".into(),
                "not tracked".into(),
                String::new(),
                String::new(),
            ]),
        }
        out.push(t);
    }
    if run.effort.samples > 0 {
        let e = &run.effort;
        let mut t = Section::new(
            format!("Effort [N·m or N] ({} states)", e.samples),
            header.clone(),
        );
        let mut r = vec!["RMS τ".to_string()];
        r.extend(e.rms.iter().map(|&x| num(x)));
        t.row(r);
        let mut r = vec!["max |τ|".to_string()];
        r.extend(e.max_abs.iter().map(|&x| num(x)));
        t.row(r);
        if let Some(l) = &e.limits {
            let mut r = vec!["limit".to_string()];
            r.extend(l.iter().map(|&x| opt(x)));
            t.row(r);
        }
        out.push(t);
    }
    if let Some(c) = &run.contact {
        out.push(contact_section(c));
    }
    if !run.latency.is_empty() {
        let mut t = Section::new(
            "Timing [µs]",
            [
                "metric", "source", "count", "p50", "p90", "p99", "p99.9", "max",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        );
        for r in &run.latency {
            let s = &r.stats;
            t.row(vec![
                r.key.clone(),
                r.source.label().into(),
                s.count.to_string(),
                us(s.p50_ns),
                us(s.p90_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
            ]);
        }
        out.push(t);
    }
    if let Some(p) = &run.parameter_estimates {
        out.extend(estimate_sections(p));
    }
    out
}

/// The parameter estimates of an adaptive run and its Lyapunov function.
fn estimate_sections(p: &super::estimates::ParameterEstimates) -> Vec<Section> {
    let mut t = Section::new(
        "Parameter estimates",
        ["parameter", "true", "initial", "final", "final − true"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
    );
    let at = |v: &[Option<f64>], i: usize| v.get(i).copied().flatten();
    for (i, name) in p.names.iter().enumerate() {
        let last = p.last.get(i).copied();
        let err = last.zip(at(&p.truth, i)).map(|(a, b)| a - b);
        t.row(vec![
            name.clone(),
            opt(at(&p.truth, i)),
            opt(at(&p.initial, i)),
            opt(last),
            opt(err),
        ]);
    }
    let mut out = vec![t];
    if let Some(v) = &p.lyapunov {
        let mut l = Section::new(
            "Lyapunov function V = ½ sᵀ M s + ½ ãᵀ Γ⁻¹ ã",
            vec![String::new(), String::new()],
        );
        for (k, x) in [
            ("initial", v.initial),
            ("final", v.last),
            ("max", v.max),
            ("largest increase in one tick", v.max_step_increase),
            ("largest rise above its running minimum", v.max_rise),
        ] {
            l.row(vec![k.into(), num(x)]);
        }
        out.push(l);
    }
    out
}

/// The contact figures ([`super::contact`]).
fn contact_section(c: &super::contact::ContactFigures) -> Section {
    let mut t = Section::new(
        format!("Contact ({} planes, {} samples)", c.planes, c.samples),
        vec![String::new(), String::new()],
    );
    t.left_values = true;
    let at = |v: Option<f64>, s: Option<f64>| match (v, s) {
        (Some(v), Some(s)) => format!("{} (at {} s)", num(v), num(s)),
        (v, _) => opt(v),
    };
    t.row(vec![
        "time in contact [s]".into(),
        format!(
            "{} (first contact {})",
            num(c.time_in_contact_s),
            c.first_contact_s
                .map_or("never".into(), |s| format!("at {} s", num(s)))
        ),
    ]);
    t.row(vec![
        "mean contact force [N]".into(),
        opt(c.contact_force_mean_n),
    ]);
    t.row(vec![
        "peak contact force [N]".into(),
        at(c.peak_contact_force_n, c.peak_contact_force_time_s),
    ]);
    t.row(vec!["contact losses".into(), c.contact_losses.to_string()]);
    t.row(vec!["max penetration [m]".into(), opt(c.penetration_max_m)]);
    t.row(vec![
        "energy injected in contact [J]".into(),
        opt(c.contact_energy_injected_j),
    ]);
    if c.force_error_samples > 0 {
        t.row(vec![
            format!(
                "force error RMS / max / steady [N] ({} ticks)",
                c.force_error_samples
            ),
            format!(
                "{} / {} / {}",
                opt(c.force_rms_error_n),
                opt(c.force_max_error_n),
                opt(c.force_steady_error_n)
            ),
        ]);
    }
    if c.tau_ext_estimate_samples > 0 {
        t.row(vec![
            format!(
                "observer τ_ext error RMS / max [N·m] ({} ticks)",
                c.tau_ext_estimate_samples
            ),
            format!(
                "{} / {}",
                opt(c.tau_ext_estimate_rms_error_nm),
                opt(c.tau_ext_estimate_max_error_nm)
            ),
        ]);
    }
    t
}

/// The contact keys of the JSON object (null without `/contact`).
fn contact_json(run: &RunAnalysis, m: &mut Map<String, Value>) {
    let c = run.contact.as_ref();
    let f = |g: fn(&super::contact::ContactFigures) -> Option<f64>| json!(c.and_then(g));
    m.insert("contact_force_mean_n".into(), f(|c| c.contact_force_mean_n));
    m.insert("peak_contact_force_n".into(), f(|c| c.peak_contact_force_n));
    m.insert("contact_losses".into(), json!(c.map(|c| c.contact_losses)));
    m.insert(
        "time_in_contact_s".into(),
        json!(c.map(|c| c.time_in_contact_s)),
    );
    m.insert("first_contact_s".into(), f(|c| c.first_contact_s));
    m.insert("penetration_max_m".into(), f(|c| c.penetration_max_m));
    m.insert(
        "contact_energy_injected_j".into(),
        f(|c| c.contact_energy_injected_j),
    );
    m.insert("force_rms_error_n".into(), f(|c| c.force_rms_error_n));
    m.insert("force_max_error_n".into(), f(|c| c.force_max_error_n));
    m.insert("force_steady_error_n".into(), f(|c| c.force_steady_error_n));
    m.insert(
        "tau_ext_estimate_rms_error_nm".into(),
        f(|c| c.tau_ext_estimate_rms_error_nm),
    );
    m.insert(
        "tau_ext_estimate_max_error_nm".into(),
        f(|c| c.tau_ext_estimate_max_error_nm),
    );
}

/// The table for people.
pub fn text(run: &RunAnalysis) -> String {
    let mut out = format!(
        "== {} ==\n{}\nlog: {}\n",
        run.file,
        describe(run),
        log_state(run)
    );
    for n in &run.notes {
        let _ = writeln!(out, "note: {n}");
    }
    for s in sections(run) {
        out.push('\n');
        out.push_str(&s.to_text());
    }
    if !run.effort.limits_source.is_empty() && run.effort.limits.is_none() {
        let _ = writeln!(out, "\n(no effort limits: {})", run.effort.limits_source);
    }
    out
}

fn latency_obj(r: &LatencyRow) -> Value {
    let us = |ns: u64| ns as f64 / 1e3;
    let s = &r.stats;
    json!({
        "p50": us(s.p50_ns),
        "p90": us(s.p90_ns),
        "p99": us(s.p99_ns),
        "p999": us(s.p999_ns),
        "max": us(s.max_ns),
    })
}

/// The JSON object of one run (`--json` prints one per line). The keys of
/// the interface: `file`, `duration_s`, `ticks`, `missed_commands`,
/// `dropped_messages`, `safe_mode_events`, `joint_rms_error_rad`,
/// `joint_max_error_rad`, `cartesian_rms_error_m`, `cartesian_max_error_m`
/// (null for joint-space runs), `effort_rms`, `saturated_fraction`,
/// `latency_us` (metric → `{p50, p90, p99, p999, max}`); the contact
/// figures `contact_force_mean_n`, `peak_contact_force_n`,
/// `contact_losses`, `time_in_contact_s`, `penetration_max_m`,
/// `contact_energy_injected_j`, `force_rms_error_n`, `force_max_error_n`,
/// `force_steady_error_n`, `tau_ext_estimate_rms_error_nm`,
/// `tau_ext_estimate_max_error_nm` (null without contact, the last two
/// also without the observer); more detail follows
/// them, and for adaptive runs `parameter_estimates` (`{names, true,
/// initial, final, lyapunov, …}`, [`super::estimates::ParameterEstimates`]).
pub fn json(run: &RunAnalysis) -> Value {
    let mut lat = Map::new();
    let mut lat_src = Map::new();
    for r in &run.latency {
        lat.insert(r.key.clone(), latency_obj(r));
        lat_src.insert(r.key.clone(), json!(r.source));
    }
    let j = run.joint.as_ref();
    let c = run.cartesian.as_ref();
    let empty: Vec<f64> = Vec::new();
    let mut v = json!({
        "file": run.file,
        "duration_s": run.duration_s,
        "ticks": run.ticks,
        "missed_commands": run.missed_commands,
        "dropped_messages": run.dropped_messages,
        "safe_mode_events": run.safe_mode_events,
        "joint_rms_error_rad": j.map_or(&empty, |j| &j.rms_rad),
        "joint_max_error_rad": j.map_or(&empty, |j| &j.max_rad),
        "cartesian_rms_error_m": c.map(|c| c.rms_m),
        "cartesian_max_error_m": c.map(|c| c.max_m),
        "effort_rms": run.effort.rms,
        "saturated_fraction": run.saturated_fraction,
        "latency_us": lat,
        // Detail beyond the interface keys.
        "experiment": run.meta.experiment,
        "controller_law": run.meta.controller_law,
        "reference": run.meta.reference,
        "joints": run.joints,
        "joint_reference": j.map(|j| if j.reference_is_posture { "null_space_posture" } else { "trajectory" }),
        "joint_final_error_rad": j.map_or(&empty, |j| &j.final_rad),
        "joint_max_error_time_s": j.map_or(&empty, |j| &j.max_time_s),
        "orientation_rms_error_rad": c.and_then(|c| c.orientation_rms_rad),
        "orientation_max_error_rad": c.and_then(|c| c.orientation_max_rad),
        "longest_missed_streak": run.longest_missed_streak,
        "overruns": run.overruns,
        "drop_events": run.drop_events,
        "dropped_per_topic": run.dropped_per_topic,
        "effort_max_abs": run.effort.max_abs,
        "effort_limits": run.effort.limits,
        "latency_source": lat_src,
        "skip_transient_s": run.skip_transient_s,
        "from_s": run.from_s,
        "to_s": run.to_s,
        "messages": run.messages,
        "finalized": run.finalized,
        "complete": run.complete,
        "stopped_at_window_end": run.stopped_at_window_end,
        "truncated": run.truncated,
        "notes": run.notes,
    });
    if let Some(p) = &run.parameter_estimates {
        v["parameter_estimates"] = json!(p);
    }
    if let Value::Object(m) = &mut v {
        contact_json(run, m);
    }
    v
}

/// Path of `target` relative to `from_dir` when it lies below it, else as
/// given (absolute when possible).
fn relative(target: &Path, from_dir: &Path) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (t, d) = (abs(target), abs(from_dir));
    t.strip_prefix(&d)
        .map(|r| r.to_path_buf())
        .unwrap_or(t)
        .display()
        .to_string()
        .replace('\\', "/")
}

/// The Markdown report: the comparison (several runs), then per run its
/// description, notes, tables and plots (PNG, linked relative to
/// `report_dir`).
pub fn markdown(runs: &[RunAnalysis], plots: &[Vec<PlotFile>], report_dir: &Path) -> String {
    let mut out = String::from("# torqueloop run analysis\n\n");
    let _ = writeln!(
        out,
        "Written by `torqueloop analyze` {} from {} log{}.\n",
        env!("CARGO_PKG_VERSION"),
        runs.len(),
        if runs.len() == 1 { "" } else { "s" }
    );
    if runs.len() > 1 {
        out.push_str("## Comparison\n\n");
        out.push_str(&super::compare::table(runs).to_markdown());
        out.push('\n');
    }
    for (k, run) in runs.iter().enumerate() {
        let _ = writeln!(out, "## {}\n", run.short_name());
        let _ = writeln!(
            out,
            "`{}` — {}; {}.\n",
            run.file,
            describe(run),
            log_state(run)
        );
        for n in &run.notes {
            let _ = writeln!(out, "- {n}");
        }
        if !run.notes.is_empty() {
            out.push('\n');
        }
        for s in sections(run) {
            out.push_str(&s.to_markdown());
            out.push('\n');
        }
        if let Some(files) = plots.get(k) {
            let pngs: Vec<&PlotFile> = files.iter().filter(|f| f.is_png()).collect();
            if !pngs.is_empty() {
                out.push_str("### Plots\n\n");
            }
            for f in pngs {
                let svg = f.path.with_extension("svg");
                let _ = writeln!(
                    out,
                    "![{}]({})\n\n*{}* ([SVG]({}))\n",
                    f.title,
                    relative(&f.path, report_dir),
                    f.title,
                    relative(&svg, report_dir)
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_for_people() {
        assert_eq!(num(0.0), "0");
        assert_eq!(num(1.23456), "1.235");
        assert_eq!(num(123.456), "123.5");
        assert_eq!(num(-0.0123456), "-0.01235");
        assert_eq!(num(1.5e-7), "1.500e-7");
        assert_eq!(num(f64::NAN), "—");
        assert_eq!(num(f64::INFINITY), "inf");
    }

    #[test]
    fn sections_render_aligned_and_as_markdown() {
        let mut s = Section::new("T", vec!["".into(), "a".into(), "bb".into()]);
        s.row(vec!["long label".into(), "1".into(), "22".into()]);
        s.row(vec!["x".into(), "333".into(), "4|".into()]);
        let t = s.to_text();
        assert_eq!(
            t,
            "T\n                a  bb\n  long label    1  22\n  x           333  4|\n"
        );
        let m = s.to_markdown();
        assert!(m.contains("|---|---:|---:|"));
        assert!(m.contains("| x | 333 | 4\\| |"));
    }
}
