//! Figures a study looks at that `analyze` does not report: per joint the
//! settling time and the overshoot of the tracking error `e = q_d − q`,
//! from the log's joint-error series.
//!
//! - settling time (2 % band): the time after which `|e|` stays within
//!   2 % of `|e(0)|`, `null` if it never does before the end;
//! - overshoot: how far `e` goes past zero, against `e(0)`'s sign, in % of
//!   `|e(0)|` (0 if it never crosses).
//!
//! Joints that start on their reference (`|e(0)|` below 1e-9 rad) have
//! neither (`null`). Meant for set-point (hold) experiments; for a moving
//! reference they measure the approach to the reference. The series is
//! read at one bucket per tick up to [`SERIES_POINTS`] ticks; longer runs
//! use the buckets' min/max envelope, which can only make the settling
//! time later and the overshoot larger (conservative).

use serde::Serialize;

use crate::analysis::RunAnalysis;
use crate::analysis::series::Series;

/// Buckets of the joint-error series the runner asks `analyze` for.
pub const SERIES_POINTS: usize = 1 << 15;

/// The settling band, a fraction of the initial error.
pub const SETTLING_BAND: f64 = 0.02;

/// The sweep's own figures of one case (`figures.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Figures {
    pub settling_time_s: Vec<Option<f64>>,
    pub overshoot_pct: Vec<Option<f64>>,
    /// The largest over the joints (`null` if a joint never settles or no
    /// joint has a step).
    pub settling_time_max_s: Option<f64>,
    pub overshoot_max_pct: Option<f64>,
}

/// The figures of an analysed run (analysed with `collect_plots`).
pub fn of_run(run: &RunAnalysis) -> Figures {
    let per: Vec<(Option<f64>, Option<f64>)> =
        run.plot.joint_error.iter().map(joint_figures).collect();
    let settling: Vec<Option<f64>> = per.iter().map(|p| p.0).collect();
    let overshoot: Vec<Option<f64>> = per.iter().map(|p| p.1).collect();
    let stepped: Vec<usize> = (0..per.len()).filter(|&j| overshoot[j].is_some()).collect();
    let settling_max = if stepped.is_empty() || stepped.iter().any(|&j| settling[j].is_none()) {
        None
    } else {
        stepped.iter().filter_map(|&j| settling[j]).reduce(f64::max)
    };
    Figures {
        settling_time_max_s: settling_max,
        overshoot_max_pct: stepped
            .iter()
            .filter_map(|&j| overshoot[j])
            .reduce(f64::max),
        settling_time_s: settling,
        overshoot_pct: overshoot,
    }
}

/// (settling time, overshoot) of one joint's error series.
fn joint_figures(e: &Series) -> (Option<f64>, Option<f64>) {
    let r = e.ranges(); // (t, min, max) per bucket
    let Some(&(t0, lo0, hi0)) = r.first() else {
        return (None, None);
    };
    let e0 = 0.5 * (lo0 + hi0);
    if e0.abs() < 1e-9 {
        return (None, None);
    }
    let band = SETTLING_BAND * e0.abs();
    let last_out = r
        .iter()
        .rposition(|&(_, lo, hi)| lo.abs().max(hi.abs()) > band);
    let settling = match last_out {
        None => Some(0.0),
        Some(k) if k + 1 < r.len() => Some(r[k + 1].0 - t0),
        Some(_) => None,
    };
    // past zero against e(0)'s sign
    let past = r
        .iter()
        .map(|&(_, lo, hi)| if e0 > 0.0 { -lo } else { hi })
        .fold(0.0f64, f64::max);
    (settling, Some(100.0 * past / e0.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(f: impl Fn(f64) -> f64, ticks: u64) -> Series {
        let mut s = Series::new(SERIES_POINTS);
        for k in 0..ticks {
            let t = k as f64 * 1e-3;
            s.push(k, t, f(t));
        }
        s
    }

    #[test]
    fn a_damped_oscillation_settles_and_overshoots() {
        // the error of a second-order step response, ζ = 0.3, ω = 10 rad/s:
        // e(t) = e^{-ζωt} (cos ω_d t + ζ/√(1−ζ²) sin ω_d t)
        let (z, w) = (0.3f64, 10.0f64);
        let r = (1.0 - z * z).sqrt();
        let wd = w * r;
        let e = series(
            |t| (-z * w * t).exp() * ((wd * t).cos() + z / r * (wd * t).sin()),
            3000,
        );
        let (ts, os) = joint_figures(&e);
        // the envelope e^{-ζωt}/√(1−ζ²) reaches 2 % at ln(50/√(1−ζ²))/(ζω)
        // ≈ 1.32 s; the last excursion outside the band is at or before that
        let ts = ts.unwrap();
        assert!(ts > 0.9 && ts < 1.33, "{ts}");
        // the first undershoot is at ω_d t = π: e^{-ζπ/√(1−ζ²)} ≈ 37.2 %
        let want = 100.0 * (-z * std::f64::consts::PI / (1.0 - z * z).sqrt()).exp();
        assert!((os.unwrap() - want).abs() < 0.2, "{os:?} vs {want}");
    }

    #[test]
    fn no_step_no_figures_and_a_slow_joint_never_settles() {
        assert_eq!(joint_figures(&series(|_| 0.0, 100)), (None, None));
        let slow = series(|t| 1.0 - 0.1 * t, 1000);
        assert_eq!(joint_figures(&slow), (None, Some(0.0)));
        let negative = series(|t| -(-5.0 * t).exp(), 3000);
        let (ts, os) = joint_figures(&negative);
        assert!(ts.is_some() && os == Some(0.0));
    }
}
