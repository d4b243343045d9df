//! What a force/torque sensor reads beyond the contact wrench: the weight
//! of a tool mounted past it, a constant bias, Gaussian noise and a
//! first-order low-pass. In the sensor frame `s` with world rotation
//! `R`, for the contact wrench `w_c = [F; M]` (`sim::ForceSensor`):
//!
//! ```text
//! w_tool = [Rᵀ m g ; c × Rᵀ m g]          (tool mass m, centre of mass c in s)
//! x      = w_c + w_tool + b + n,  n ~ N(0, diag(σ_F², σ_F², σ_F², σ_M², σ_M², σ_M²))
//! w_m,k  = w_m,k−1 + α (x − w_m,k−1),    α = 1 − exp(−2π f_c h)   (no filter: w_m = x)
//! ```
//!
//! The same [`tool_wrench`] is what a controller subtracts when it is
//! told the tool (`[controller_model.tool]`): at rest and out of contact
//! the compensated wrench is the bias and the noise only.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;

/// A tool beyond the sensor: its mass and centre of mass in the sensor's
/// frame.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tool {
    /// [kg].
    pub mass: f64,
    /// [m], sensor frame.
    #[serde(default)]
    pub com: [f64; 3],
}

impl Tool {
    /// Checks the numbers; errors: (key, message).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.mass.is_finite() && self.mass >= 0.0 && self.mass < 1e6) {
            return Err((
                "mass",
                format!("{} kg must be finite, ≥ 0 and below 1e6", self.mass),
            ));
        }
        if self.com.iter().any(|c| !(c.is_finite() && c.abs() < 1e3)) {
            return Err(("com", "must be finite and within 1 km of the sensor".into()));
        }
        Ok(())
    }
}

/// The wrench the tool's weight exerts on the sensor, in the sensor frame
/// with world rotation `rot`, under `gravity` (world) [m/s²].
pub fn tool_wrench(tool: &Tool, rot: &Matrix3<f64>, gravity: &Vector3<f64>) -> [f64; 6] {
    let f = rot.tr_mul(&(gravity * tool.mass));
    let m = Vector3::from(tool.com).cross(&f);
    [f.x, f.y, f.z, m.x, m.y, m.z]
}

/// The F/T options of `[sensor]`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FtSensingConfig {
    /// Constant bias `[F; M]` [N, N m].
    pub bias: [f64; 6],
    /// σ of the force noise [N].
    pub force_noise: f64,
    /// σ of the moment noise [N m].
    pub torque_noise: f64,
    /// Low-pass cutoff [Hz]; `None`: unfiltered.
    pub cutoff_hz: Option<f64>,
    /// The tool beyond the sensor.
    pub tool: Option<Tool>,
    pub seed: u64,
}

impl FtSensingConfig {
    pub fn is_exact(&self) -> bool {
        *self
            == Self {
                seed: self.seed,
                ..Self::default()
            }
    }

    /// Checks the numbers for a loop of period `period`; errors: (key,
    /// message; a tool's keys as `tool.mass`).
    pub fn validate(&self, period: f64) -> Result<(), (&'static str, String)> {
        if self.bias.iter().any(|b| !b.is_finite()) {
            return Err(("bias", "must be six finite numbers [N, N m]".into()));
        }
        for (key, s) in [
            ("force_noise", self.force_noise),
            ("torque_noise", self.torque_noise),
        ] {
            if !(s.is_finite() && s >= 0.0) {
                return Err((key, format!("σ = {s} must be finite and ≥ 0")));
            }
        }
        if let Some(f) = self.cutoff_hz {
            let nyquist = 0.5 / period;
            if !(f.is_finite() && f > 0.0 && f <= nyquist) {
                return Err((
                    "cutoff_hz",
                    format!("{f} Hz must be in (0, {nyquist}] (half the loop rate)"),
                ));
            }
        }
        if let Some(t) = &self.tool {
            t.validate().map_err(|(k, m)| match k {
                "mass" => ("tool.mass", m),
                _ => ("tool.com", m),
            })?;
        }
        Ok(())
    }
}

/// The sensor's measurement state. Allocation-free.
#[derive(Clone, Debug)]
pub struct FtSensing {
    config: FtSensingConfig,
    alpha: Option<f64>,
    rng: Rng,
    filtered: [f64; 6],
    started: bool,
}

const STREAM: u64 = 0x66_7473_656e;

impl FtSensing {
    /// At loop period `h`.
    pub fn new(config: FtSensingConfig, h: f64) -> Self {
        Self {
            alpha: config
                .cutoff_hz
                .map(|f| 1.0 - (-2.0 * std::f64::consts::PI * f * h).exp()),
            rng: Rng::new(config.seed, STREAM),
            filtered: [0.0; 6],
            started: false,
            config,
        }
    }

    pub fn config(&self) -> &FtSensingConfig {
        &self.config
    }

    /// The reading of one tick from the contact wrench `contact` and the
    /// sensor frame's world rotation `rot`.
    pub fn measure(
        &mut self,
        contact: &[f64; 6],
        rot: &Matrix3<f64>,
        gravity: &Vector3<f64>,
    ) -> [f64; 6] {
        let c = &self.config;
        let tool = c
            .tool
            .as_ref()
            .map_or([0.0; 6], |t| tool_wrench(t, rot, gravity));
        let mut x = [0.0; 6];
        for (i, xi) in x.iter_mut().enumerate() {
            let sigma = if i < 3 { c.force_noise } else { c.torque_noise };
            *xi = contact[i] + tool[i] + c.bias[i] + self.rng.gauss(sigma);
        }
        match self.alpha {
            Some(a) if self.started => {
                for (f, xi) in self.filtered.iter_mut().zip(x) {
                    *f += a * (xi - *f);
                }
            }
            _ => self.filtered = x,
        }
        self.started = true;
        self.filtered
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

    #[test]
    fn the_tool_weighs_m_g_and_compensation_gives_zero() {
        let tool = Tool {
            mass: 0.75,
            com: [0.0, 0.0, 0.1],
        };
        let rot = *Rotation3::from_euler_angles(0.3, -1.1, 0.4).matrix();
        let w = tool_wrench(&tool, &rot, &G);
        let f = Vector3::new(w[0], w[1], w[2]);
        assert!((f.norm() - 0.75 * 9.81).abs() < 1e-12);
        // back in the world, the force is m g
        assert!((rot * f - G * 0.75).norm() < 1e-12);
        // sensor axes aligned with the world: F = (0, 0, −m g), M = c × F = 0
        let w = tool_wrench(&tool, &Matrix3::identity(), &G);
        assert_eq!(w, [0.0, 0.0, -0.75 * 9.81, 0.0, 0.0, 0.0]);
        // a COM off the axis: M = c × F = (0.1, 0, 0) × (0, 0, −m g) = (0, 0.1 m g, 0)
        let side = Tool {
            mass: 0.75,
            com: [0.1, 0.0, 0.0],
        };
        let w = tool_wrench(&side, &Matrix3::identity(), &G);
        assert!((w[4] - 0.1 * 0.75 * 9.81).abs() < 1e-15 && w[3] == 0.0 && w[5] == 0.0);
        // the sensor reads it; a controller subtracting it reads zero
        let config = FtSensingConfig {
            tool: Some(tool),
            ..Default::default()
        };
        let mut s = FtSensing::new(config, 1e-3);
        let r = s.measure(&[0.0; 6], &rot, &G);
        let comp = tool_wrench(&tool, &rot, &G);
        assert!(r.iter().zip(&comp).all(|(a, b)| (a - b).abs() < 1e-15));
    }

    #[test]
    fn bias_noise_and_the_filter() {
        let config = FtSensingConfig {
            bias: [1.0, -2.0, 0.5, 0.01, 0.0, -0.02],
            force_noise: 0.3,
            torque_noise: 0.004,
            seed: 3,
            ..Default::default()
        };
        let mut s = FtSensing::new(config.clone(), 1e-3);
        let n = 100_000;
        let mut sum = [0.0; 6];
        let mut sq = [0.0; 6];
        for _ in 0..n {
            let r = s.measure(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.0], &Matrix3::identity(), &G);
            for i in 0..6 {
                let e = r[i] - config.bias[i] - if i == 0 { 2.0 } else { 0.0 };
                sum[i] += e;
                sq[i] += e * e;
            }
        }
        for i in 0..6 {
            let sigma = if i < 3 { 0.3 } else { 0.004 };
            let m = sum[i] / n as f64;
            let sd = (sq[i] / n as f64 - m * m).sqrt();
            assert!(m.abs() < 4.0 * sigma / (n as f64).sqrt(), "{i}: {m}");
            assert!((sd / sigma - 1.0).abs() < 0.01, "{i}: {sd}");
        }
        // the low-pass: a step of 1 N approaches it as 1 − (1 − α)^k
        let mut s = FtSensing::new(
            FtSensingConfig {
                cutoff_hz: Some(50.0),
                ..Default::default()
            },
            1e-3,
        );
        s.measure(&[0.0; 6], &Matrix3::identity(), &G);
        let a = 1.0 - (-2.0 * std::f64::consts::PI * 50.0 * 1e-3).exp();
        for k in 1..50 {
            let r = s.measure(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &Matrix3::identity(), &G);
            assert!((r[0] - (1.0 - (1.0 - a).powi(k))).abs() < 1e-12);
        }
    }

    #[test]
    fn validation_names_the_key() {
        let key = |c: FtSensingConfig| c.validate(1e-3).err().map(|(k, _)| k);
        assert_eq!(key(FtSensingConfig::default()), None);
        let c = |f: fn(&mut FtSensingConfig)| {
            let mut c = FtSensingConfig::default();
            f(&mut c);
            c
        };
        assert_eq!(key(c(|c| c.force_noise = -1.0)), Some("force_noise"));
        assert_eq!(key(c(|c| c.torque_noise = f64::NAN)), Some("torque_noise"));
        assert_eq!(key(c(|c| c.bias[4] = f64::INFINITY)), Some("bias"));
        assert_eq!(key(c(|c| c.cutoff_hz = Some(0.0))), Some("cutoff_hz"));
        assert_eq!(key(c(|c| c.cutoff_hz = Some(501.0))), Some("cutoff_hz"));
        assert_eq!(
            key(c(|c| c.tool = Some(Tool {
                mass: -1.0,
                com: [0.0; 3]
            }))),
            Some("tool.mass")
        );
        assert_eq!(
            key(c(|c| c.tool = Some(Tool {
                mass: 1.0,
                com: [0.0, f64::NAN, 0.0]
            }))),
            Some("tool.com")
        );
        assert!(FtSensingConfig::default().is_exact());
        assert!(!c(|c| c.force_noise = 1.0).is_exact());
    }
}
