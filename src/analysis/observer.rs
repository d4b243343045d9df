//! The momentum observer's error against the plant's truth: from
//! `/controller/tau_ext_estimate` (the controller's estimate `τ̂_ext,k` at
//! the state `k` it answers, `control::MomentumObserver`, De Luca & Mattone
//! 2005 eq. (9)) and `/plant/tau_ext` (the plant's `τ_ext,k = Σ_c J_cᵀ F_c`
//! at state `k`), paired by the state's tick (the estimate's log time is
//! the answered state's plant time).
//!
//! Per paired tick after `--skip-transient` the error is the joint-space
//! Euclidean norm `e_k = ‖τ̂_ext,k − τ_ext,k‖₂` [N m]:
//! `tau_ext_estimate_rms_error_nm = √(mean e_k²)`,
//! `tau_ext_estimate_max_error_nm = max e_k`. The observer is a first-order
//! low-pass of `τ_ext` with time constant `1/K_O`, so the error includes
//! its lag behind a changing contact (an impact, a bounce): that is the
//! estimate a law with `force_source = "observer"` works with.

use std::collections::BTreeMap;

use super::PAIRING_WINDOW;

/// Ticks an estimate and its truth may be apart in the file and still be
/// paired.
const PAIRING_TICKS: u64 = PAIRING_WINDOW as u64;

/// Pairs estimates with the truth and accumulates the error.
#[derive(Debug, Default)]
pub(crate) struct ObserverError {
    truth: BTreeMap<u64, Vec<f64>>,
    estimate: BTreeMap<u64, Vec<f64>>,
    skip_transient_s: f64,
    n: u64,
    sum_sq: f64,
    max: f64,
    /// Pairs whose joint counts differ.
    pub(crate) mismatched: u64,
}

/// Which side a sample is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    /// `/plant/tau_ext`.
    Truth,
    /// `/controller/tau_ext_estimate`.
    Estimate,
}

impl ObserverError {
    pub(crate) fn new(skip_transient_s: f64) -> Self {
        Self {
            skip_transient_s,
            ..Default::default()
        }
    }

    /// A sample of `side` at plant tick `tick` (time `t` [s]).
    pub(crate) fn sample(&mut self, side: Side, tick: u64, t: f64, v: &[f64]) {
        let (mine, other) = match side {
            Side::Truth => (&mut self.truth, &mut self.estimate),
            Side::Estimate => (&mut self.estimate, &mut self.truth),
        };
        match other.remove(&tick) {
            Some(o) => self.pair(t, v, &o),
            None => {
                mine.insert(tick, v.to_vec());
                let keep = tick.saturating_sub(PAIRING_TICKS);
                while mine.first_key_value().is_some_and(|(&k, _)| k < keep) {
                    mine.pop_first();
                }
            }
        }
    }

    fn pair(&mut self, t: f64, a: &[f64], b: &[f64]) {
        if a.len() != b.len() {
            self.mismatched += 1;
            return;
        }
        if t < self.skip_transient_s {
            return;
        }
        let e = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt();
        self.n += 1;
        self.sum_sq += e * e;
        self.max = self.max.max(e);
    }

    /// `(samples, rms, max)` of the error; `None` without a pair.
    pub(crate) fn figures(&self) -> Option<(u64, f64, f64)> {
        (self.n > 0).then(|| (self.n, (self.sum_sq / self.n as f64).sqrt(), self.max))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_by_tick_in_either_order_and_takes_the_joint_norm() {
        let mut o = ObserverError::new(0.0);
        // tick 1: truth first; tick 2: estimate first; tick 3 unpaired
        o.sample(Side::Truth, 1, 0.001, &[1.0, 2.0]);
        o.sample(Side::Estimate, 2, 0.002, &[0.0, 0.0]);
        o.sample(Side::Estimate, 1, 0.001, &[4.0, 6.0]); // e = 5
        o.sample(Side::Truth, 2, 0.002, &[0.0, 0.0]); // e = 0
        o.sample(Side::Truth, 3, 0.003, &[9.0, 9.0]);
        let (n, rms, max) = o.figures().unwrap();
        assert_eq!(n, 2);
        assert!((rms - (25.0f64 / 2.0).sqrt()).abs() < 1e-12);
        assert_eq!(max, 5.0);
        // after the transient only
        let mut o = ObserverError::new(0.0015);
        o.sample(Side::Truth, 1, 0.001, &[1.0]);
        o.sample(Side::Estimate, 1, 0.001, &[2.0]);
        assert!(o.figures().is_none());
        o.sample(Side::Truth, 2, 0.002, &[1.0]);
        o.sample(Side::Estimate, 2, 0.002, &[1.0, 0.0]);
        assert_eq!(o.mismatched, 1);
        assert!(o.figures().is_none());
    }
}
