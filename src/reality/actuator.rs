//! The torque actuators between the commanded and the applied torque: a
//! first-order lag of bandwidth `f` (time constant `T = 1/(2π f)`) and an
//! optional quantization of the torque to steps of `Δτ`. Both act on the
//! command before the plant's saturation and friction
//! (`sim::Plant::step`). Per tick, for the command `u_k` held over the
//! tick, the lag is the exact zero-order-hold discretisation:
//!
//! ```text
//! τ_k = τ_k−1 + α (u_k − τ_k−1),   α = 1 − exp(−h / T)
//! τ_applied = Δτ · round(τ_k / Δτ)            (no quantization: τ_k)
//! ```
//!
//! so a step of the command reaches `1 − 1/e` of its height after `T/h`
//! ticks.

/// `[actuator]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorConfig {
    /// Torque bandwidth [Hz]; `None`: no lag.
    pub bandwidth_hz: Option<f64>,
    /// Torque quantization step [N m or N]; `None`: none.
    pub torque_resolution: Option<f64>,
}

impl ActuatorConfig {
    pub fn is_ideal(&self) -> bool {
        self.bandwidth_hz.is_none() && self.torque_resolution.is_none()
    }

    /// Checks the numbers; errors: (key, message).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if let Some(f) = self.bandwidth_hz
            && !(f.is_finite() && f > 0.0)
        {
            return Err(("bandwidth_hz", format!("{f} Hz must be > 0")));
        }
        if let Some(r) = self.torque_resolution
            && !(r.is_finite() && r > 0.0)
        {
            return Err((
                "torque_resolution",
                format!("a resolution of {r} must be > 0"),
            ));
        }
        Ok(())
    }
}

/// The actuators' state. Allocation-free after [`Actuator::new`].
#[derive(Clone, Debug)]
pub struct Actuator {
    config: ActuatorConfig,
    alpha: f64,
    state: Vec<f64>,
    out: Vec<f64>,
}

impl Actuator {
    /// `n` actuators at rest (zero torque), at loop period `h`.
    pub fn new(config: ActuatorConfig, n: usize, h: f64) -> Self {
        let alpha = config
            .bandwidth_hz
            .map_or(1.0, |f| 1.0 - (-h * 2.0 * std::f64::consts::PI * f).exp());
        Self {
            config,
            alpha,
            state: vec![0.0; n],
            out: vec![0.0; n],
        }
    }

    pub fn config(&self) -> &ActuatorConfig {
        &self.config
    }

    /// The torque the actuators deliver over this tick for the command
    /// `u`. A non-finite command passes unchanged (the plant rejects it)
    /// and leaves the state alone. Allocation-free.
    pub fn apply(&mut self, u: &[f64]) -> &[f64] {
        if u.iter().any(|v| !v.is_finite()) {
            self.out.copy_from_slice(u);
            return &self.out;
        }
        for ((s, o), &v) in self.state.iter_mut().zip(self.out.iter_mut()).zip(u) {
            *s = match self.config.bandwidth_hz {
                Some(_) => *s + self.alpha * (v - *s),
                None => v,
            };
            *o = match self.config.torque_resolution {
                Some(r) => r * (*s / r).round(),
                None => *s,
            };
        }
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_reaches_1_minus_1_over_e_after_one_time_constant() {
        for (f, h) in [(20.0, 1e-3), (100.0, 1e-4), (5.0, 1e-3)] {
            let mut a = Actuator::new(
                ActuatorConfig {
                    bandwidth_hz: Some(f),
                    torque_resolution: None,
                },
                1,
                h,
            );
            let tau = 1.0 / (2.0 * std::f64::consts::PI * f);
            let want = tau / h;
            let k = (1..100_000)
                .find(|_| a.apply(&[1.0])[0] >= 1.0 - (-1.0f64).exp())
                .unwrap() as f64;
            assert!((k - want).abs() <= 1.0, "{f} Hz: {k} ticks vs {want}");
        }
    }

    #[test]
    fn quantization_and_the_ideal_actuator() {
        let mut a = Actuator::new(
            ActuatorConfig {
                bandwidth_hz: None,
                torque_resolution: Some(0.25),
            },
            2,
            1e-3,
        );
        assert_eq!(a.apply(&[1.1, -0.13]), &[1.0, -0.25]);
        let mut ideal = Actuator::new(ActuatorConfig::default(), 2, 1e-3);
        assert_eq!(ideal.apply(&[1.1, -0.13]), &[1.1, -0.13]);
        assert!(ideal.apply(&[f64::NAN, 1.0])[0].is_nan());
        assert_eq!(ideal.apply(&[2.0, 1.0]), &[2.0, 1.0]);
    }

    #[test]
    fn validation_names_the_key() {
        let key = |bandwidth_hz, torque_resolution| {
            ActuatorConfig {
                bandwidth_hz,
                torque_resolution,
            }
            .validate()
            .err()
            .map(|(k, _)| k)
        };
        assert_eq!(key(Some(10.0), Some(0.1)), None);
        assert_eq!(key(Some(0.0), None), Some("bandwidth_hz"));
        assert_eq!(key(Some(-3.0), None), Some("bandwidth_hz"));
        assert_eq!(key(None, Some(0.0)), Some("torque_resolution"));
    }
}
