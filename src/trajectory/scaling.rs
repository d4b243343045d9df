//! Rest-to-rest time scalings and the Hermite polynomial bases behind every
//! polynomial in this module (one table, one evaluator).
//!
//! A segment of duration `h` from `(q0, v0, a0)` to `(q1, v1, a1)` is, with
//! `u = (t − t0)/h ∈ [0, 1]`,
//! `q(u) = Σ_k b_k(u) w_k`, `w = [q0, h v0, h² a0, q1, h v1, h² a1]`.
//! The cubic uses the first two boundary conditions of each end (Siciliano et
//! al. (4.3), Craig (7.3)/(7.11)), the quintic all three (Siciliano et al.
//! (4.5)). The rest-to-rest time scaling `s(u)` is the `q1` basis function:
//! `3u² − 2u³` (cubic) or `10u³ − 15u⁴ + 6u⁵` (quintic).

use serde::{Deserialize, Serialize};

use super::{TrajectoryError, check_finite};

/// Polynomial order of a segment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// Cubic: continuous position and velocity; the acceleration jumps at the
    /// ends of a segment (Siciliano et al. (4.3)).
    #[default]
    Cubic,
    /// Quintic: boundary accelerations are imposed too, so the acceleration
    /// is continuous (Siciliano et al. (4.5)).
    Quintic,
}

/// Coefficients in ascending powers of `u` of the Hermite basis functions,
/// ordered `[q0, h v0, h² a0, q1, h v1, h² a1]`.
const CUBIC: [[f64; 6]; 6] = [
    [1.0, 0.0, -3.0, 2.0, 0.0, 0.0],
    [0.0, 1.0, -2.0, 1.0, 0.0, 0.0],
    [0.0; 6],
    [0.0, 0.0, 3.0, -2.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 1.0, 0.0, 0.0],
    [0.0; 6],
];
const QUINTIC: [[f64; 6]; 6] = [
    [1.0, 0.0, 0.0, -10.0, 15.0, -6.0],
    [0.0, 1.0, 0.0, -6.0, 8.0, -3.0],
    [0.0, 0.0, 0.5, -1.5, 1.5, -0.5],
    [0.0, 0.0, 0.0, 10.0, -15.0, 6.0],
    [0.0, 0.0, 0.0, -4.0, 7.0, -3.0],
    [0.0, 0.0, 0.0, 0.5, -1.0, 0.5],
];

fn table(profile: Profile) -> &'static [[f64; 6]; 6] {
    match profile {
        Profile::Cubic => &CUBIC,
        Profile::Quintic => &QUINTIC,
    }
}

/// `[p(u), p'(u), p''(u)]` of a polynomial with ascending coefficients
/// (Horner's scheme with derivatives).
fn eval_poly(c: &[f64; 6], u: f64) -> [f64; 3] {
    let (mut p, mut d, mut dd) = (0.0, 0.0, 0.0);
    for &ck in c.iter().rev() {
        dd = dd * u + d;
        d = d * u + p;
        p = p * u + ck;
    }
    [p, d, 2.0 * dd]
}

/// Hermite basis at `u`: `b[d][k]` is the `d`-th `u`-derivative of basis
/// function `k` (order as in the module doc). Unused cubic entries are zero.
pub(crate) fn hermite_basis(profile: Profile, u: f64) -> [[f64; 6]; 3] {
    let mut b = [[0.0; 6]; 3];
    for (k, c) in table(profile).iter().enumerate() {
        let [p, d, dd] = eval_poly(c, u);
        b[0][k] = p;
        b[1][k] = d;
        b[2][k] = dd;
    }
    b
}

/// Rest-to-rest time scaling `s(t)`: 0 before `start`, rising over
/// `duration` seconds to 1 with `ṡ = 0` at both ends (and `s̈ = 0` for the
/// quintic), 1 afterwards. Within `[start, start + duration]` (closed) the
/// polynomial is evaluated; outside, the rest value is returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeScaling {
    profile: Profile,
    start: f64,
    duration: f64,
}

impl TimeScaling {
    /// A scaling starting at `t = 0`. Errors on a non-finite or non-positive
    /// duration.
    pub fn new(profile: Profile, duration: f64) -> Result<Self, TrajectoryError> {
        check_finite("duration", duration)?;
        if duration <= 0.0 {
            return Err(TrajectoryError::NonPositiveDuration(duration));
        }
        Ok(Self {
            profile,
            start: 0.0,
            duration,
        })
    }

    pub fn cubic(duration: f64) -> Result<Self, TrajectoryError> {
        Self::new(Profile::Cubic, duration)
    }

    pub fn quintic(duration: f64) -> Result<Self, TrajectoryError> {
        Self::new(Profile::Quintic, duration)
    }

    /// The same scaling shifted to begin at `start`.
    pub fn starting_at(self, start: f64) -> Result<Self, TrajectoryError> {
        check_finite("start_time", start)?;
        Ok(Self { start, ..self })
    }

    pub fn profile(&self) -> Profile {
        self.profile
    }

    pub fn start(&self) -> f64 {
        self.start
    }

    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn end(&self) -> f64 {
        self.start + self.duration
    }

    /// `(s, ṡ, s̈)` at time `t`. A NaN `t` yields the start rest value.
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let tau = t - self.start;
        if tau.is_nan() || tau < 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if tau > self.duration {
            return (1.0, 0.0, 0.0);
        }
        let inv = 1.0 / self.duration;
        let [s, ds, dds] = eval_poly(&table(self.profile)[3], tau * inv);
        (s, ds * inv, dds * inv * inv)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::close;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn basis_boundary_conditions() {
        // Each basis function k has exactly one unit boundary value.
        for profile in [Profile::Cubic, Profile::Quintic] {
            let (b0, b1) = (hermite_basis(profile, 0.0), hermite_basis(profile, 1.0));
            let used = |k: usize| profile == Profile::Quintic || (k != 2 && k != 5);
            for k in 0..6 {
                for d in 0..3 {
                    if d == 2 && profile == Profile::Cubic {
                        continue; // the cubic does not impose accelerations
                    }
                    let want0 = f64::from(used(k) && k == d);
                    let want1 = f64::from(used(k) && k == d + 3);
                    assert_eq!(b0[d][k], want0, "{profile:?} k={k} d={d} u=0");
                    assert!(
                        (b1[d][k] - want1).abs() < 1e-12,
                        "{profile:?} k={k} d={d} u=1"
                    );
                }
            }
        }
    }

    #[test]
    fn known_values() {
        let c = TimeScaling::cubic(2.0).unwrap();
        assert_eq!(c.eval(1.0), (0.5, 0.75, 0.0)); // 3u²−2u³ at u=½, ṡ = 1.5/T
        let q = TimeScaling::quintic(1.0).unwrap().starting_at(3.0).unwrap();
        assert_eq!(q.eval(3.5), (0.5, 1.875, 0.0));
        assert_eq!(q.eval(-10.0), (0.0, 0.0, 0.0));
        assert_eq!(q.eval(f64::NAN), (0.0, 0.0, 0.0));
        assert_eq!(q.eval(10.0), (1.0, 0.0, 0.0));
    }

    #[test]
    fn bad_durations() {
        assert_eq!(
            TimeScaling::cubic(0.0),
            Err(TrajectoryError::NonPositiveDuration(0.0))
        );
        assert_eq!(
            TimeScaling::quintic(-1.0),
            Err(TrajectoryError::NonPositiveDuration(-1.0))
        );
        assert!(matches!(
            TimeScaling::cubic(f64::INFINITY),
            Err(TrajectoryError::NonFinite { .. })
        ));
        assert!(matches!(
            TimeScaling::cubic(1.0).unwrap().starting_at(f64::NAN),
            Err(TrajectoryError::NonFinite { .. })
        ));
    }

    proptest! {
        #[test]
        fn scaling_ends_and_derivatives(
            quintic in any::<bool>(),
            duration in 0.05f64..20.0,
            start in -10.0f64..10.0,
            u in 0.01f64..0.99,
        ) {
            let profile = if quintic { Profile::Quintic } else { Profile::Cubic };
            let sc = TimeScaling::new(profile, duration).unwrap().starting_at(start).unwrap();
            let (s0, sd0, sdd0) = sc.eval(start);
            let (s1, sd1, sdd1) = sc.eval(sc.end());
            prop_assert_eq!(s0, 0.0);
            prop_assert!((s1 - 1.0).abs() < 1e-12);
            prop_assert!(sd0 == 0.0 && sd1.abs() < 1e-12);
            if quintic {
                prop_assert!(sdd0 == 0.0 && sdd1.abs() < 1e-9 / (duration * duration));
            }
            let t = start + u * duration;
            let h = 1e-5 * duration;
            let (_, sd, sdd) = sc.eval(t);
            let (sp, sdp, _) = sc.eval(t + h);
            let (sm, sdm, _) = sc.eval(t - h);
            prop_assert!(close(sd, (sp - sm) / (2.0 * h), 1e-6 / duration));
            prop_assert!(close(sdd, (sdp - sdm) / (2.0 * h), 1e-6 / (duration * duration)));
        }
    }
}
