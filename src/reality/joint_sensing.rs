//! What the controller measures of the joints: an encoder quantizes the
//! position, with Gaussian noise and a constant bias on `q`, and a
//! velocity that is the true `q̇`, the finite difference of the measured
//! `q`, or that difference through a first-order low-pass.
//!
//! Per joint and tick, with the true `(q, q̇)`:
//!
//! ```text
//! q_m  = Q_Δ(q + b + n_q),  n_q ~ N(0, σ_q²),  Q_Δ(x) = Δ·round(x/Δ)   (Δ = 2π / counts)
//! v    = q̇                     (velocity = "true")
//!      | (q_m,k − q_m,k−1) / h  (velocity = "difference", "filtered")
//! q̇_m  = v + n_q̇                 ("filtered": y_k = y_k−1 + α (q̇_m − y_k−1),
//!                                 α = 1 − exp(−2π f_c h))
//! ```
//!
//! Quantization acts on revolute joints only (counts per revolution);
//! prismatic joints get noise and bias. Without quantization the error
//! of `q_m` has mean `b` and standard deviation `σ_q`; quantization of a
//! joint at rest adds an error uniform over one count, variance `Δ²/12`
//! (over positions spread across counts, or dithered by `σ_q ≳ Δ/2`).

use super::rng::Rng;

/// Which velocity the controller gets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocitySource {
    /// The plant's true `q̇` (plus its noise).
    #[default]
    True,
    /// `(q_m,k − q_m,k−1) / h`.
    Difference,
    /// The difference through a first-order low-pass at `cutoff_hz`.
    Filtered,
}

/// The joint sensing of `[sensor.joints]`, per joint.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSensingConfig {
    /// Encoder counts per revolution (revolute joints); `None`: no
    /// quantization.
    pub counts_per_revolution: Option<u64>,
    /// σ of the position noise [rad or m], per joint.
    pub q_noise: Vec<f64>,
    /// σ of the velocity noise [rad/s or m/s], per joint.
    pub qd_noise: Vec<f64>,
    /// Constant position bias [rad or m], per joint.
    pub q_bias: Vec<f64>,
    pub velocity: VelocitySource,
    /// Cutoff of the `filtered` velocity [Hz].
    pub cutoff_hz: f64,
    pub seed: u64,
}

impl JointSensingConfig {
    /// Exact sensing of `n` joints.
    pub fn exact(n: usize) -> Self {
        Self {
            counts_per_revolution: None,
            q_noise: vec![0.0; n],
            qd_noise: vec![0.0; n],
            q_bias: vec![0.0; n],
            velocity: VelocitySource::True,
            cutoff_hz: 0.0,
            seed: 0,
        }
    }

    /// The quantization step Δ = 2π / counts [rad].
    pub fn resolution(&self) -> Option<f64> {
        self.counts_per_revolution
            .map(|c| 2.0 * std::f64::consts::PI / c as f64)
    }

    /// True when the controller sees the true state.
    pub fn is_exact(&self) -> bool {
        self.counts_per_revolution.is_none()
            && self.velocity == VelocitySource::True
            && self
                .q_noise
                .iter()
                .chain(&self.qd_noise)
                .chain(&self.q_bias)
                .all(|v| *v == 0.0)
    }

    /// Checks the numbers for a loop of period `period`; errors: (key,
    /// message).
    pub fn validate(&self, period: f64) -> Result<(), (&'static str, String)> {
        if self.counts_per_revolution == Some(0) {
            return Err((
                "counts_per_revolution",
                "a resolution of 0 counts per revolution measures nothing: must be ≥ 1".into(),
            ));
        }
        for (key, v) in [("q_noise", &self.q_noise), ("qd_noise", &self.qd_noise)] {
            if let Some((i, s)) = v
                .iter()
                .enumerate()
                .find(|(_, s)| !(s.is_finite() && **s >= 0.0))
            {
                return Err((
                    key,
                    format!("σ of joint {i} is {s}: must be finite and ≥ 0"),
                ));
            }
        }
        if let Some((i, b)) = self.q_bias.iter().enumerate().find(|(_, b)| !b.is_finite()) {
            return Err(("q_bias", format!("entry {i} is {b}: must be finite")));
        }
        if self.velocity == VelocitySource::Filtered {
            let nyquist = 0.5 / period;
            if !(self.cutoff_hz.is_finite() && self.cutoff_hz > 0.0 && self.cutoff_hz <= nyquist) {
                return Err((
                    "cutoff_hz",
                    format!(
                        "velocity = \"filtered\" needs a cutoff in (0, {nyquist}] Hz (half the \
                         loop rate), not {}",
                        self.cutoff_hz
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The sensing state of all joints: the generator, the previous measured
/// position and the filter. Allocation-free after [`JointSensing::new`].
#[derive(Clone, Debug)]
pub struct JointSensing {
    config: JointSensingConfig,
    /// Per joint: quantized (revolute with counts).
    quantized: Vec<bool>,
    resolution: f64,
    alpha: f64,
    inv_h: f64,
    rng: Rng,
    prev_q: Vec<f64>,
    filtered: Vec<f64>,
    /// The measured state of the last [`measure`](Self::measure).
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    started: bool,
}

/// The stream of the joint sensing in [`Rng::new`].
const STREAM: u64 = 0x6a6f_696e_7473;

impl JointSensing {
    /// Sensing of joints whose kinds `revolute` gives, at loop period `h`.
    pub fn new(config: JointSensingConfig, revolute: &[bool], h: f64) -> Self {
        let n = revolute.len();
        let quantized = revolute
            .iter()
            .map(|r| *r && config.counts_per_revolution.is_some())
            .collect();
        Self {
            quantized,
            resolution: config.resolution().unwrap_or(0.0),
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * config.cutoff_hz * h).exp(),
            inv_h: 1.0 / h,
            rng: Rng::new(config.seed, STREAM),
            prev_q: vec![0.0; n],
            filtered: vec![0.0; n],
            q: vec![0.0; n],
            qd: vec![0.0; n],
            started: false,
            config,
        }
    }

    pub fn config(&self) -> &JointSensingConfig {
        &self.config
    }

    /// Measures the true `(q, q̇)` of one tick into [`q`](Self::q) and
    /// [`qd`](Self::qd). The first measurement's difference velocity is
    /// the true `q̇` (no previous sample). Allocation-free.
    pub fn measure(&mut self, q: &[f64], qd: &[f64]) {
        let c = &self.config;
        for i in 0..self.q.len() {
            let mut x = q[i] + c.q_bias[i] + self.rng.gauss(c.q_noise[i]);
            if self.quantized[i] {
                x = self.resolution * (x / self.resolution).round();
            }
            let v = match (c.velocity, self.started) {
                (VelocitySource::True, _) | (_, false) => qd[i],
                _ => (x - self.prev_q[i]) * self.inv_h,
            } + self.rng.gauss(c.qd_noise[i]);
            let v = match c.velocity {
                VelocitySource::Filtered if self.started => {
                    self.filtered[i] += self.alpha * (v - self.filtered[i]);
                    self.filtered[i]
                }
                VelocitySource::Filtered => {
                    self.filtered[i] = v;
                    v
                }
                _ => v,
            };
            self.prev_q[i] = x;
            self.q[i] = x;
            self.qd[i] = v;
        }
        self.started = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moments(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        (m, v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n)
    }

    #[test]
    fn quantization_error_has_variance_delta_squared_over_12() {
        let mut c = JointSensingConfig::exact(1);
        c.counts_per_revolution = Some(4096);
        let delta = c.resolution().unwrap();
        // static positions spread over many counts
        let mut s = JointSensing::new(c, &[true], 1e-3);
        let err: Vec<f64> = (0..100_000)
            .map(|k| {
                let q = 0.3 + k as f64 * 1.2345e-5;
                s.measure(&[q], &[0.0]);
                assert!((s.q[0] / delta - (s.q[0] / delta).round()).abs() < 1e-9);
                s.q[0] - q
            })
            .collect();
        let (m, var) = moments(&err);
        let want = delta * delta / 12.0;
        assert!(m.abs() < 0.01 * delta, "{m}");
        assert!((var / want - 1.0).abs() < 0.02, "{var} vs {want}");
        assert!(err.iter().all(|e| e.abs() <= 0.5 * delta + 1e-15));
    }

    #[test]
    fn noise_and_bias_have_their_sigma_and_mean() {
        let mut c = JointSensingConfig::exact(2);
        c.q_noise = vec![1e-3, 0.0];
        c.qd_noise = vec![0.0, 0.02];
        c.q_bias = vec![0.01, -0.005];
        c.seed = 11;
        let mut s = JointSensing::new(c.clone(), &[true, true], 1e-3);
        let n = 100_000;
        let (mut e0, mut e1, mut v1) = (vec![], vec![], vec![]);
        for _ in 0..n {
            s.measure(&[0.5, -0.2], &[0.0, 1.0]);
            e0.push(s.q[0] - 0.5);
            e1.push(s.q[1] + 0.2);
            v1.push(s.qd[1] - 1.0);
            assert_eq!(s.qd[0], 0.0);
        }
        let (m0, var0) = moments(&e0);
        assert!((m0 - 0.01).abs() < 3e-5, "{m0}");
        assert!((var0.sqrt() / 1e-3 - 1.0).abs() < 0.01, "{}", var0.sqrt());
        // joint 1 has no noise: every sample is the bias exactly
        assert!(e1.iter().all(|e| *e == (-0.2 + -0.005) + 0.2));
        assert!(((-0.2 + -0.005) + 0.2f64 + 0.005).abs() < 1e-16);
        let (mv, varv) = moments(&v1);
        assert!(mv.abs() < 3e-4 && (varv.sqrt() / 0.02 - 1.0).abs() < 0.01);
        // the same seed draws the same numbers
        let mut again = JointSensing::new(c, &[true, true], 1e-3);
        let mut first = JointSensing::new(again.config().clone(), &[true, true], 1e-3);
        first.measure(&[0.5, -0.2], &[0.0, 1.0]);
        again.measure(&[0.5, -0.2], &[0.0, 1.0]);
        assert_eq!((first.q.clone(), first.qd.clone()), (again.q, again.qd));
        // with noise σ = Δ before the quantizer: σ² + Δ²/12 (Sheppard)
        let mut c = JointSensingConfig::exact(1);
        c.counts_per_revolution = Some(2000);
        let d = c.resolution().unwrap();
        c.q_noise = vec![d];
        let mut s = JointSensing::new(c, &[true], 1e-3);
        let e: Vec<f64> = (0..200_000)
            .map(|_| {
                s.measure(&[0.1], &[0.0]);
                s.q[0] - 0.1
            })
            .collect();
        let (_, var) = moments(&e);
        assert!(
            (var / (d * d * (1.0 + 1.0 / 12.0)) - 1.0).abs() < 0.02,
            "{var}"
        );
    }

    #[test]
    fn difference_and_filtered_velocities() {
        let h = 1e-3;
        let mut c = JointSensingConfig::exact(1);
        c.velocity = VelocitySource::Difference;
        let mut s = JointSensing::new(c.clone(), &[false], h);
        // a ramp q = 0.7 t: the difference is 0.7 exactly (to rounding)
        for k in 0..10 {
            let t = k as f64 * h;
            s.measure(&[0.7 * t], &[0.7]);
            assert!((s.qd[0] - 0.7).abs() < 1e-9, "{}", s.qd[0]);
        }
        // the filter: a velocity step 0 → 1 approaches 1 with the time
        // constant 1/(2π f_c) (the first-order low-pass's closed form)
        c.velocity = VelocitySource::Filtered;
        c.cutoff_hz = 10.0;
        let mut s = JointSensing::new(c, &[false], h);
        s.measure(&[0.0], &[0.0]);
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 10.0 * h).exp();
        let mut q = 0.0;
        for k in 1..=100 {
            q += h;
            s.measure(&[q], &[1.0]);
            let want = 1.0 - (1.0 - alpha).powi(k);
            assert!((s.qd[0] - want).abs() < 1e-9, "{k}: {} vs {want}", s.qd[0]);
        }
        // a prismatic joint is not quantized
        let mut c = JointSensingConfig::exact(1);
        c.counts_per_revolution = Some(10);
        let mut s = JointSensing::new(c, &[false], h);
        s.measure(&[0.123], &[0.0]);
        assert_eq!(s.q[0], 0.123);
    }

    #[test]
    fn validation_names_the_key() {
        let key = |f: &dyn Fn(&mut JointSensingConfig)| {
            let mut c = JointSensingConfig::exact(2);
            f(&mut c);
            c.validate(1e-3).err().map(|(k, _)| k)
        };
        assert_eq!(key(&|_| ()), None);
        assert_eq!(
            key(&|c| c.counts_per_revolution = Some(0)),
            Some("counts_per_revolution")
        );
        assert_eq!(key(&|c| c.q_noise[1] = -1.0), Some("q_noise"));
        assert_eq!(key(&|c| c.qd_noise[0] = f64::NAN), Some("qd_noise"));
        assert_eq!(key(&|c| c.q_bias[0] = f64::INFINITY), Some("q_bias"));
        assert_eq!(
            key(&|c| c.velocity = VelocitySource::Filtered),
            Some("cutoff_hz")
        );
        assert_eq!(
            key(&|c| {
                c.velocity = VelocitySource::Filtered;
                c.cutoff_hz = 600.0
            }),
            Some("cutoff_hz")
        );
    }
}
