//! Contact figures of a run with `[[environment.plane]]`: from `/contact`
//! (the plant's true contact per plane), `/joint_states` (the power
//! `τ_applied · q̇` the controller puts in) and `/reference/wrench` (a
//! force law's reference).
//!
//! At plant tick k with `F_n(k) = Σ_planes F_n,i` (the normal force of all
//! planes together):
//!
//! * `time_in_contact_s`: ticks with any plane in contact × T;
//!   `first_contact_s` the first of them.
//! * `contact_force_mean_n`: the mean of `F_n` over the ticks in contact
//!   (in the `--from`/`--to` window); `peak_contact_force_n` its maximum
//!   (the impact peak of a contact transition).
//! * `contact_losses`: contact → no contact transitions after the first
//!   contact (bounces, or lifting off).
//! * `penetration_max_m`: the largest penetration of any plane.
//! * `contact_energy_injected_j`: `∫ τ_applied · q̇ dt` (trapezoidal in q̇)
//!   from the first to the last tick in contact: the energy the controller
//!   put into the robot while it touched the world (a passivity indicator:
//!   a passive controller holding a still contact injects ≈ 0).
//! * Force tracking, when the log has `/reference/wrench` (the wrench the
//!   tool is to exert on the environment, world axes): along the
//!   reference force's direction `u = f_ref / |f_ref|` (the controlled
//!   direction; ticks with `f_ref = 0` are skipped), the error
//!   `e = |f_ref| − uᵀ f` with `f = −Σ_{tool planes} F_i` the force the
//!   tool exerts on the planes it touches, paired by tick like the tracking errors, after
//!   `--skip-transient`: `force_rms_error_n`, `force_max_error_n` (of
//!   `|e|`), `force_steady_error_n` (mean `e` over the last
//!   [`STEADY_WINDOW_S`] of the paired samples). The tool planes are
//!   those the run metadata names in `tool_planes` (planes touched by the
//!   end-effector's body or a body beyond it: what a force law regulates);
//!   a plane touched elsewhere (the elbow on a second surface) pushes the
//!   robot but is not the controlled force. Logs without the key use every
//!   plane (and say so in the notes). When the metadata has
//!   `force_directions` (a law with a selection, `hybrid_force`: the
//!   world-axes projection `P` on its force-controlled translational
//!   directions, `Ω_f`), the error is the vector `P (f_ref − f)`:
//!   `force_rms_error_n` and `force_max_error_n` of its norm (a force
//!   axis whose reference is zero counts too), `force_steady_error_n` of
//!   its component along `u`; for one force axis these are the figures
//!   above.
//! * The momentum observer's error, when the log has `/plant/tau_ext` and
//!   `/controller/tau_ext_estimate` ([`super::observer`]):
//!   `tau_ext_estimate_rms_error_nm`, `tau_ext_estimate_max_error_nm`.

use std::collections::{BTreeMap, VecDeque};

use serde::Serialize;

use super::observer::{ObserverError, Side};
use super::series::Series;
use crate::log::reader::{self, ChannelInfo, JointStateBuf, MessageRef};
use crate::log::ros::{
    CONTACT_SLOTS, Contact, JointState, MESSAGE_ENCODING, TOPIC_CONTACT, TOPIC_PLANT_TAU_EXT,
    TOPIC_REFERENCE_WRENCH, TOPIC_TAU_EXT_ESTIMATE, WrenchStamped,
};

/// The steady-state force error is the mean over this last stretch [s].
pub const STEADY_WINDOW_S: f64 = 0.1;
/// Ticks a contact sample and its force reference may be apart in the file
/// and still be paired (as [`super::PAIRING_WINDOW`]).
const PAIRING_TICKS: u64 = super::PAIRING_WINDOW as u64;

/// The contact figures of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ContactFigures {
    /// Planes in the experiment.
    pub planes: u32,
    /// `/contact` samples in the window.
    pub samples: u64,
    pub first_contact_s: Option<f64>,
    pub time_in_contact_s: f64,
    pub contact_force_mean_n: Option<f64>,
    pub peak_contact_force_n: Option<f64>,
    pub peak_contact_force_time_s: Option<f64>,
    pub contact_losses: u64,
    pub penetration_max_m: Option<f64>,
    pub contact_energy_injected_j: Option<f64>,
    /// Ticks with a force reference and a contact sample, after the
    /// transient.
    pub force_error_samples: u64,
    pub force_rms_error_n: Option<f64>,
    pub force_max_error_n: Option<f64>,
    pub force_steady_error_n: Option<f64>,
    /// Ticks with both the observer's estimate and the plant's true
    /// `τ_ext`, after the transient ([`super::observer`]).
    pub tau_ext_estimate_samples: u64,
    pub tau_ext_estimate_rms_error_nm: Option<f64>,
    pub tau_ext_estimate_max_error_nm: Option<f64>,
}

/// Decimated contact signals for the plots.
#[derive(Clone, Debug, Default)]
pub struct ContactPlots {
    /// `F_n` of all planes [N].
    pub normal_force: Option<Series>,
    /// `|f_ref|` [N].
    pub force_reference: Option<Series>,
    /// `uᵀ f` along the reference [N].
    pub force_along_reference: Option<Series>,
    /// The largest penetration of any plane [m].
    pub penetration: Option<Series>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Channel {
    Contact,
    Reference,
    /// `/plant/tau_ext`.
    TauExt,
    /// `/controller/tau_ext_estimate`.
    TauExtEstimate,
}

/// Collects the contact figures while the run's log streams by.
#[derive(Debug)]
pub(crate) struct ContactCollector {
    by_channel: Vec<Option<Channel>>,
    pub(crate) mismatched: Vec<String>,
    plot_points: Option<usize>,
    skip_transient_s: f64,
    decode_errors: u64,
    planes: u32,
    samples: u64,
    contact_ticks: u64,
    first_contact: Option<u64>,
    was_active: bool,
    losses: u64,
    force_sum: f64,
    peak: Option<(f64, u64)>,
    penetration_max: Option<f64>,
    /// Power pairing: the previous joint state (tick, q̇) and the energy
    /// `∫ τ·q̇` up to each tick.
    prev_qd: Option<(u64, Vec<f64>)>,
    energy: f64,
    energy_tick: Option<u64>,
    energy_at_first: Option<f64>,
    energy_at_last: Option<f64>,
    /// Unpaired force references and measured forces by tick.
    refs: BTreeMap<u64, [f64; 3]>,
    measured: BTreeMap<u64, [f64; 3]>,
    err_sq: f64,
    err_max: f64,
    err_n: u64,
    steady: VecDeque<(f64, f64)>,
    plots: ContactPlots,
    /// Bit i: plane i is touched by the tool (metadata `tool_planes`);
    /// `None`: not in the log, every plane counts.
    tool_planes: Option<u32>,
    /// `P` of the metadata's `force_directions` (row-major).
    force_directions: Option<[[f64; 3]; 3]>,
    meta_notes: Vec<String>,
    observer: ObserverError,
    js: JointStateBuf,
}

impl ContactCollector {
    pub(crate) fn new(plot_points: Option<usize>, skip_transient_s: f64) -> Self {
        Self {
            by_channel: Vec::new(),
            mismatched: Vec::new(),
            plot_points,
            skip_transient_s,
            decode_errors: 0,
            planes: 0,
            samples: 0,
            contact_ticks: 0,
            first_contact: None,
            was_active: false,
            losses: 0,
            force_sum: 0.0,
            peak: None,
            penetration_max: None,
            prev_qd: None,
            energy: 0.0,
            energy_tick: None,
            energy_at_first: None,
            energy_at_last: None,
            refs: BTreeMap::new(),
            measured: BTreeMap::new(),
            err_sq: 0.0,
            err_max: 0.0,
            err_n: 0,
            steady: VecDeque::new(),
            plots: ContactPlots::default(),
            tool_planes: None,
            force_directions: None,
            meta_notes: Vec::new(),
            observer: ObserverError::new(skip_transient_s),
            js: JointStateBuf::default(),
        }
    }

    /// Run metadata: `tool_planes` of `torqueloop.run` (comma-separated
    /// plane indices; empty: none).
    pub(crate) fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
        if name != "torqueloop.run" {
            return;
        }
        if let Some(v) = e.get("tool_planes") {
            self.tool_planes = Some(tool_plane_mask(v));
        }
        if let Some(v) = e.get("force_directions") {
            match serde_json::from_str::<[[f64; 3]; 3]>(v) {
                Ok(p) if p.iter().flatten().all(|x| x.is_finite()) => {
                    self.force_directions = Some(p)
                }
                _ => self.meta_notes.push(format!(
                    "ignored metadata force_directions = {v} (not a finite 3×3 array)"
                )),
            }
        }
    }

    /// Claims the channels of this module; true when `c` is one.
    pub(crate) fn channel(&mut self, c: &ChannelInfo) -> bool {
        let (which, ty) = match c.topic.as_str() {
            TOPIC_CONTACT => (Channel::Contact, Contact::NAME),
            TOPIC_REFERENCE_WRENCH => (Channel::Reference, WrenchStamped::NAME),
            TOPIC_PLANT_TAU_EXT => (Channel::TauExt, JointState::NAME),
            TOPIC_TAU_EXT_ESTIMATE => (Channel::TauExtEstimate, JointState::NAME),
            _ => return false,
        };
        let ok = c.schema_name == ty && c.message_encoding == MESSAGE_ENCODING;
        if !ok {
            self.mismatched.push(format!(
                "{} ({} in {}, expected {ty} in {MESSAGE_ENCODING})",
                c.topic, c.schema_name, c.message_encoding
            ));
        }
        let id = c.id as usize;
        if self.by_channel.len() <= id {
            self.by_channel.resize(id + 1, None);
        }
        self.by_channel[id] = ok.then_some(which);
        true
    }

    /// True when `m` is on a channel of this module (handled or not).
    pub(crate) fn owns(&self, m: &MessageRef<'_>) -> bool {
        self.by_channel
            .get(m.channel_id as usize)
            .is_some_and(|c| c.is_some())
    }

    /// A message of this module's channels in the window, at plant tick
    /// `tick` and time `t` [s].
    pub(crate) fn message(&mut self, m: &MessageRef<'_>, tick: u64, t: f64) {
        match self
            .by_channel
            .get(m.channel_id as usize)
            .copied()
            .flatten()
        {
            Some(Channel::Contact) => match reader::decode_contact(m.data) {
                Ok(c) => self.contact(&c, tick, t),
                Err(_) => self.decode_errors += 1,
            },
            Some(Channel::Reference) => match reader::decode_wrench(m.data) {
                Ok(w) => self.reference(tick, t, [w.wrench[0], w.wrench[1], w.wrench[2]]),
                Err(_) => self.decode_errors += 1,
            },
            Some(c @ (Channel::TauExt | Channel::TauExtEstimate)) => {
                match reader::decode_joint_state(m.data, &mut self.js, false) {
                    Ok(()) => {
                        let side = match c {
                            Channel::TauExt => Side::Truth,
                            _ => Side::Estimate,
                        };
                        self.observer.sample(side, tick, t, &self.js.effort);
                    }
                    Err(_) => self.decode_errors += 1,
                }
            }
            None => {}
        }
    }

    fn contact(&mut self, c: &Contact, tick: u64, t: f64) {
        let n = (c.count as usize).min(CONTACT_SLOTS);
        self.planes = self.planes.max(n as u32);
        self.samples += 1;
        let active = c.active & ((1u32 << n) - 1) != 0;
        let f_n: f64 = c.normal_force[..n].iter().sum();
        let mut f = [0.0; 3];
        let tool = self.tool_planes.unwrap_or(u32::MAX);
        for (i, v) in c.force[..n].iter().enumerate() {
            if tool & (1 << i) == 0 {
                continue;
            }
            f[0] -= v.x;
            f[1] -= v.y;
            f[2] -= v.z;
        }
        let deepest = c.penetration[..n]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if active {
            self.contact_ticks += 1;
            self.first_contact.get_or_insert(tick);
            self.force_sum += f_n;
            if self.peak.is_none_or(|(p, _)| f_n > p) {
                self.peak = Some((f_n, tick));
            }
            self.penetration_max = Some(self.penetration_max.map_or(deepest, |p| p.max(deepest)));
            if self.energy_tick == Some(tick) {
                self.energy_at_first.get_or_insert(self.energy);
                self.energy_at_last = Some(self.energy);
            }
        } else if self.was_active {
            self.losses += 1;
        }
        self.was_active = active;
        if let Some(cap) = self.plot_points {
            let p = &mut self.plots;
            p.normal_force
                .get_or_insert_with(|| Series::new(cap))
                .push(tick, t, f_n);
            p.penetration
                .get_or_insert_with(|| Series::new(cap))
                .push(tick, t, deepest.max(0.0));
        }
        match self.refs.remove(&tick) {
            Some(r) => self.force_error(tick, t, r, f),
            None => {
                self.measured.insert(tick, f);
                prune(&mut self.measured, tick);
            }
        }
    }

    fn reference(&mut self, tick: u64, t: f64, r: [f64; 3]) {
        match self.measured.remove(&tick) {
            Some(f) => self.force_error(tick, t, r, f),
            None => {
                self.refs.insert(tick, r);
                prune(&mut self.refs, tick);
            }
        }
    }

    fn force_error(&mut self, tick: u64, t: f64, r: [f64; 3], f: [f64; 3]) {
        let mag = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        if !(mag > 1e-9 && mag.is_finite()) {
            return;
        }
        let along = (r[0] * f[0] + r[1] * f[1] + r[2] * f[2]) / mag;
        if let Some(cap) = self.plot_points {
            let p = &mut self.plots;
            p.force_reference
                .get_or_insert_with(|| Series::new(cap))
                .push(tick, t, mag);
            p.force_along_reference
                .get_or_insert_with(|| Series::new(cap))
                .push(tick, t, along);
        }
        if t < self.skip_transient_s {
            return;
        }
        let (e, size) = match &self.force_directions {
            None => (mag - along, (mag - along).abs()),
            Some(p) => {
                let d = [r[0] - f[0], r[1] - f[1], r[2] - f[2]];
                let pd: [f64; 3] =
                    std::array::from_fn(|i| p[i][0] * d[0] + p[i][1] * d[1] + p[i][2] * d[2]);
                let norm = (pd[0] * pd[0] + pd[1] * pd[1] + pd[2] * pd[2]).sqrt();
                ((r[0] * pd[0] + r[1] * pd[1] + r[2] * pd[2]) / mag, norm)
            }
        };
        self.err_n += 1;
        self.err_sq += size * size;
        self.err_max = self.err_max.max(size);
        self.steady.push_back((t, e));
        while self
            .steady
            .front()
            .is_some_and(|&(t0, _)| t - t0 > STEADY_WINDOW_S)
        {
            self.steady.pop_front();
        }
    }

    /// A `/joint_states` sample (q̇ and the applied τ) at `tick`: the
    /// energy the torque put in since the previous tick,
    /// `T τ_k · (q̇_{k−1} + q̇_k) / 2`.
    pub(crate) fn joint_state(&mut self, tick: u64, period_s: f64, qd: &[f64], tau: &[f64]) {
        if qd.len() != tau.len() {
            return;
        }
        if let Some((prev, prev_qd)) = &self.prev_qd
            && *prev + 1 == tick
            && prev_qd.len() == qd.len()
        {
            let p: f64 = (0..qd.len())
                .map(|i| tau[i] * 0.5 * (prev_qd[i] + qd[i]))
                .sum();
            self.energy += p * period_s;
        }
        match &mut self.prev_qd {
            Some((t, v)) => {
                *t = tick;
                v.clear();
                v.extend_from_slice(qd);
            }
            None => self.prev_qd = Some((tick, qd.to_vec())),
        }
        self.energy_tick = Some(tick);
    }

    /// The figures (`None` without `/contact` samples), the plots and notes.
    pub(crate) fn finish(
        self,
        period_s: f64,
        notes: &mut Vec<String>,
    ) -> (Option<ContactFigures>, ContactPlots) {
        for m in &self.mismatched {
            notes.push(format!("ignored channel {m}"));
        }
        notes.extend(self.meta_notes.iter().cloned());
        if self.decode_errors > 0 {
            notes.push(format!(
                "{} contact messages could not be decoded",
                self.decode_errors
            ));
        }
        if self.samples == 0 {
            return (None, self.plots);
        }
        if self.observer.mismatched > 0 {
            notes.push(format!(
                "{} observer estimates have another joint count than /plant/tau_ext",
                self.observer.mismatched
            ));
        }
        if self.err_n > 0 && self.tool_planes.is_none() && self.planes > 1 {
            notes.push(
                "no tool_planes in the metadata: the force error sums the force of every plane"
                    .into(),
            );
        }
        let obs = self.observer.figures();
        let t = |tick: u64| tick as f64 * period_s;
        let in_contact = self.contact_ticks > 0;
        let errs = self.err_n > 0;
        let energy = match (self.energy_at_first, self.energy_at_last) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        };
        if in_contact && energy.is_none() {
            notes.push("no /joint_states at the contact ticks: no contact energy".into());
        }
        let steady = (!self.steady.is_empty())
            .then(|| self.steady.iter().map(|v| v.1).sum::<f64>() / self.steady.len() as f64);
        let figures = ContactFigures {
            planes: self.planes,
            samples: self.samples,
            first_contact_s: self.first_contact.map(t),
            time_in_contact_s: self.contact_ticks as f64 * period_s,
            contact_force_mean_n: in_contact.then(|| self.force_sum / self.contact_ticks as f64),
            peak_contact_force_n: self.peak.map(|p| p.0),
            peak_contact_force_time_s: self.peak.map(|p| t(p.1)),
            contact_losses: self.losses,
            penetration_max_m: self.penetration_max,
            contact_energy_injected_j: energy,
            force_error_samples: self.err_n,
            force_rms_error_n: errs.then(|| (self.err_sq / self.err_n as f64).sqrt()),
            force_max_error_n: errs.then_some(self.err_max),
            force_steady_error_n: steady,
            tau_ext_estimate_samples: obs.map_or(0, |o| o.0),
            tau_ext_estimate_rms_error_nm: obs.map(|o| o.1),
            tau_ext_estimate_max_error_nm: obs.map(|o| o.2),
        };
        (Some(figures), self.plots)
    }
}

/// The bit mask of a `tool_planes` value (`"0,2"`; entries that are not
/// a plane index below [`CONTACT_SLOTS`] are ignored).
fn tool_plane_mask(v: &str) -> u32 {
    v.split(',')
        .filter_map(|i| i.trim().parse::<usize>().ok())
        .filter(|&i| i < CONTACT_SLOTS)
        .fold(0, |m, i| m | 1 << i)
}

/// Drops entries more than the pairing window before `tick`.
fn prune(m: &mut BTreeMap<u64, [f64; 3]>, tick: u64) {
    let keep = tick.saturating_sub(PAIRING_TICKS);
    while m.first_key_value().is_some_and(|(&k, _)| k < keep) {
        m.pop_first();
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use crate::analysis::{AnalyzeOptions, analyze_bytes, report};
    use crate::ipc::StateMsg;
    use crate::ipc::state_flags;
    use crate::ipc::telemetry::{ContactRecord, PlantRecord};
    use crate::log::writer::{LogInfo, McapLog};

    const T: f64 = 1e-3;

    /// Plane 0 in contact at ticks 10..60 and 70..90 with F_n = 10 + 0.1
    /// (k − 10) (force on the robot +z); one joint at q̇ = 0.1, τ = 2; a
    /// force reference of 12 N pressing down (−z) at every tick.
    fn log(with_reference: bool) -> (Vec<u8>, impl Fn(u64) -> f64) {
        let active = |k: u64| (10..60).contains(&k) || (70..90).contains(&k);
        let f_n = move |k: u64| {
            if active(k) {
                10.0 + 0.1 * (k as f64 - 10.0)
            } else {
                0.0
            }
        };
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["j".into()],
        };
        let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
        log.set_sensor_frame("tcp");
        for k in 0..100u64 {
            let mut s = StateMsg::with_dof(1).unwrap();
            s.seq = k;
            s.fill(&[0.0], &[0.1], &[2.0]).unwrap();
            s.wrench = [0.0, 0.0, f_n(k), 0.0, 0.0, 0.0];
            s.set_flags(state_flags::WRENCH_VALID);
            let mut contact = ContactRecord::zeroed();
            contact.count = 1;
            contact.active = active(k) as u32;
            contact.force[0] = [0.0, 0.0, f_n(k)];
            contact.normal_force[0] = f_n(k);
            contact.penetration[0] = if active(k) { f_n(k) / 1e4 } else { -1e-3 };
            log.write_plant(
                &PlantRecord {
                    state: s,
                    contact,
                    ..PlantRecord::zeroed()
                },
                None,
            )
            .unwrap();
            if with_reference {
                log.write_force_reference(k, 0, &[0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
                    .unwrap();
            }
        }
        (log.finish().unwrap().into_inner(), f_n)
    }

    #[test]
    fn contact_figures_of_a_known_log() {
        let (bytes, f_n) = log(true);
        let opts = AnalyzeOptions {
            collect_plots: true,
            ..Default::default()
        };
        let a = analyze_bytes("contact.mcap", &bytes, &opts).unwrap();
        let c = a.contact.as_ref().expect("contact figures");
        assert_eq!((c.planes, c.samples), (1, 100));
        assert_eq!(c.contact_losses, 2);
        assert!((c.time_in_contact_s - 70.0 * T).abs() < 1e-12);
        assert_eq!(c.first_contact_s, Some(10.0 * T));
        let ticks: Vec<u64> = (10..60).chain(70..90).collect();
        let mean = ticks.iter().map(|&k| f_n(k)).sum::<f64>() / ticks.len() as f64;
        assert!((c.contact_force_mean_n.unwrap() - mean).abs() < 1e-12);
        assert_eq!(c.peak_contact_force_n, Some(f_n(89)));
        assert_eq!(c.peak_contact_force_time_s, Some(89.0 * T));
        assert!((c.penetration_max_m.unwrap() - f_n(89) / 1e4).abs() < 1e-15);
        // ∫ τ q̇ dt from tick 10 to 89: 79 ticks of 2 · 0.1 · T
        let e = c.contact_energy_injected_j.unwrap();
        assert!((e - 79.0 * 0.2 * T).abs() < 1e-12, "{e}");
        // force error along the reference (−z): 12 − F_n at every tick
        let errs: Vec<f64> = (0..100).map(|k| 12.0 - f_n(k)).collect();
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / 100.0).sqrt();
        let max = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        assert_eq!(c.force_error_samples, 100);
        assert!((c.force_rms_error_n.unwrap() - rms).abs() < 1e-12);
        assert!((c.force_max_error_n.unwrap() - max).abs() < 1e-12);
        // the steady window (0.1 s) holds the last 100 samples: all of them
        let steady = errs.iter().sum::<f64>() / 100.0;
        assert!((c.force_steady_error_n.unwrap() - steady).abs() < 1e-12);
        // the JSON keys of the issue, the plots' series
        let j = report::json(&a);
        for key in [
            "contact_force_mean_n",
            "peak_contact_force_n",
            "contact_losses",
            "time_in_contact_s",
            "penetration_max_m",
            "contact_energy_injected_j",
            "force_rms_error_n",
            "force_max_error_n",
        ] {
            assert!(j[key].is_number(), "{key}: {}", j[key]);
        }
        let p = &a.plot.contact;
        assert!(p.normal_force.as_ref().is_some_and(|s| !s.is_empty()));
        assert!(p.force_reference.as_ref().is_some_and(|s| !s.is_empty()));
        assert!(report::text(&a).contains("contact losses"));
        // a window: only ticks 60..=100 (one contact stretch, no new loss
        // before it... the loss at 90 is inside)
        let w = AnalyzeOptions {
            from_s: Some(0.065),
            ..Default::default()
        };
        let c = analyze_bytes("contact.mcap", &bytes, &w)
            .unwrap()
            .contact
            .unwrap();
        assert_eq!(c.contact_losses, 1);
        assert!((c.time_in_contact_s - 20.0 * T).abs() < 1e-12);
    }

    #[test]
    fn without_a_reference_there_is_no_force_error_and_without_contact_no_figures() {
        let (bytes, _) = log(false);
        let a = analyze_bytes("c.mcap", &bytes, &AnalyzeOptions::default()).unwrap();
        let c = a.contact.unwrap();
        assert_eq!(c.force_error_samples, 0);
        assert_eq!(c.force_rms_error_n, None);
        let j = report::json(
            &crate::analysis::analyze_bytes("c.mcap", &bytes, &Default::default()).unwrap(),
        );
        assert!(j["force_rms_error_n"].is_null() && j["contact_losses"].is_number());
        // a log without /contact
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["j".into()],
        };
        let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
        let mut s = StateMsg::with_dof(1).unwrap();
        s.fill(&[0.0], &[0.0], &[0.0]).unwrap();
        log.write_plant(
            &PlantRecord {
                state: s,
                ..PlantRecord::zeroed()
            },
            None,
        )
        .unwrap();
        let bytes = log.finish().unwrap().into_inner();
        let a = analyze_bytes("free.mcap", &bytes, &AnalyzeOptions::default()).unwrap();
        assert!(a.contact.is_none());
        assert!(report::json(&a)["contact_losses"].is_null());
    }

    /// Two planes: the tool's (0) presses with 12 N along −z as the
    /// reference asks, the elbow's (1) pushes the robot with 5 N along +z
    /// and 3 N along +x. The controlled force is the tool's alone: zero
    /// error with `tool_planes = "0"`, where summing every plane would give
    /// 12 − 7 = 5 N.
    #[test]
    fn the_force_error_counts_only_the_tool_planes() {
        let write = |tool_planes: Option<&str>| {
            let info = LogInfo {
                period_ns: 1_000_000,
                joint_names: vec!["j".into()],
            };
            let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
            if let Some(v) = tool_planes {
                let mut run = std::collections::BTreeMap::new();
                run.insert("period_ns".to_string(), "1000000".to_string());
                run.insert("tool_planes".to_string(), v.to_string());
                log.metadata("torqueloop.run", run).unwrap();
            }
            for k in 0..50u64 {
                let mut s = StateMsg::with_dof(1).unwrap();
                s.seq = k;
                s.fill(&[0.0], &[0.0], &[0.0]).unwrap();
                let mut contact = ContactRecord::zeroed();
                contact.count = 2;
                contact.active = 0b11;
                contact.force[0] = [0.0, 0.0, 12.0];
                contact.normal_force[0] = 12.0;
                contact.force[1] = [3.0, 0.0, 5.0];
                contact.normal_force[1] = 5.0;
                contact.penetration = [1e-3, 1e-3, 0.0, 0.0];
                let rec = PlantRecord {
                    state: s,
                    contact,
                    ..PlantRecord::zeroed()
                };
                log.write_plant(&rec, None).unwrap();
                log.write_force_reference(k, 0, &[0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
                    .unwrap();
            }
            log.finish().unwrap().into_inner()
        };
        let figures = |bytes: &[u8]| {
            let a = analyze_bytes("c.mcap", bytes, &AnalyzeOptions::default()).unwrap();
            (a.contact.unwrap(), a.notes)
        };
        let (c, _) = figures(&write(Some("0")));
        assert_eq!(c.force_error_samples, 50);
        assert_eq!(c.force_rms_error_n, Some(0.0));
        assert_eq!(c.force_max_error_n, Some(0.0));
        // the mean contact force is still that of every plane
        assert_eq!(c.contact_force_mean_n, Some(17.0));
        // the elbow is not the tool's: with no tool plane there is no force
        // along the reference at all
        let (c, _) = figures(&write(Some("")));
        assert_eq!(c.force_max_error_n, Some(12.0));
        // an old log without the key: every plane, and a note saying so
        let (c, notes) = figures(&write(None));
        assert!((c.force_max_error_n.unwrap() - 5.0).abs() < 1e-12);
        assert!(notes.iter().any(|n| n.contains("tool_planes")), "{notes:?}");
        assert_eq!(super::tool_plane_mask("0, 2,x,9"), 0b101);
    }

    /// `/plant/tau_ext` against `/controller/tau_ext_estimate`, paired by
    /// the answered state: the estimate lags the truth by one tick.
    #[test]
    fn the_observer_error_pairs_the_estimate_with_the_truth_of_its_state() {
        use crate::ipc::CommandMsg;
        use crate::ipc::telemetry::{ControllerRecord, record_flags};
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into(), "b".into()],
        };
        let truth = |k: u64| [0.1 * k as f64, -2.0];
        let est = |k: u64| [0.1 * k as f64 - 0.3, -2.0 + 0.4]; // ‖e‖ = 0.5
        let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
        for k in 0..40u64 {
            let mut s = StateMsg::with_dof(2).unwrap();
            s.seq = k;
            s.fill(&[0.0, 0.0], &[0.0, 0.0], &[0.0, 0.0]).unwrap();
            let mut contact = ContactRecord::zeroed();
            contact.count = 1;
            let mut tau_ext = [0.0; crate::ipc::MAX_DOF];
            tau_ext[..2].copy_from_slice(&truth(k));
            let rec = PlantRecord {
                state: s,
                contact,
                tau_ext,
                ..PlantRecord::zeroed()
            };
            log.write_plant(&rec, None).unwrap();
            // the answer to state k − 1 arrives after state k is logged;
            // tick 10's estimate is off by 2 (the max)
            if k >= 1 {
                let mut cmd = CommandMsg::answering(&s, 0);
                cmd.answers_seq = k - 1;
                cmd.dof = 2;
                let mut r = ControllerRecord {
                    log_seq: k - 1,
                    cmd,
                    contact_flags: record_flags::OBSERVER,
                    ..ControllerRecord::zeroed()
                };
                let mut e = est(k - 1);
                if k - 1 == 10 {
                    e[0] += 1.7; // [1.4, 0.4]
                }
                r.tau_ext_estimate[..2].copy_from_slice(&e);
                log.write_controller(&r).unwrap();
            }
        }
        let bytes = log.finish().unwrap().into_inner();
        let a = analyze_bytes("o.mcap", &bytes, &AnalyzeOptions::default()).unwrap();
        let c = a.contact.as_ref().unwrap();
        // states 0..=38 have their answer
        assert_eq!(c.tau_ext_estimate_samples, 39);
        let e10 = (1.4f64 * 1.4 + 0.4 * 0.4).sqrt();
        let rms = ((38.0 * 0.25 + e10 * e10) / 39.0).sqrt();
        assert!((c.tau_ext_estimate_rms_error_nm.unwrap() - rms).abs() < 1e-12);
        assert!((c.tau_ext_estimate_max_error_nm.unwrap() - e10).abs() < 1e-12);
        let j = report::json(&a);
        assert!(j["tau_ext_estimate_rms_error_nm"].is_number());
        assert!(j["tau_ext_estimate_max_error_nm"].is_number());
        assert!(report::text(&a).contains("observer τ_ext error"));
        // the comparison shows it
        let cmp = crate::analysis::compare::text(&[a.clone(), a]);
        assert!(cmp.contains("observer τ_ext RMS error"), "{cmp}");
    }

    /// Two force-controlled axes (world x and z, `force_directions`), the
    /// reference 12 N along −z only: the tool pressing exactly 12 N down
    /// but also 3 N along x (and 1 N along the motion axis y) has a 3 N
    /// error on the x force axis — invisible along the reference's
    /// direction alone, which would report 0.
    #[test]
    fn the_force_error_is_measured_on_every_force_controlled_direction() {
        let write = |directions: Option<&str>| {
            let info = LogInfo {
                period_ns: 1_000_000,
                joint_names: vec!["j".into()],
            };
            let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
            let mut run = std::collections::BTreeMap::new();
            run.insert("period_ns".to_string(), "1000000".to_string());
            run.insert("tool_planes".to_string(), "0".to_string());
            if let Some(d) = directions {
                run.insert("force_directions".to_string(), d.to_string());
            }
            log.metadata("torqueloop.run", run).unwrap();
            for k in 0..20u64 {
                let mut s = StateMsg::with_dof(1).unwrap();
                s.seq = k;
                s.fill(&[0.0], &[0.0], &[0.0]).unwrap();
                let mut contact = ContactRecord::zeroed();
                contact.count = 1;
                contact.active = 1;
                contact.force[0] = [3.0, 1.0, 12.0]; // on the robot
                contact.normal_force[0] = 12.0;
                contact.penetration[0] = 1e-3;
                let rec = PlantRecord {
                    state: s,
                    contact,
                    ..PlantRecord::zeroed()
                };
                log.write_plant(&rec, None).unwrap();
                log.write_force_reference(k, 0, &[0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
                    .unwrap();
            }
            log.finish().unwrap().into_inner()
        };
        let figures = |bytes: &[u8]| {
            let a = analyze_bytes("c.mcap", bytes, &AnalyzeOptions::default()).unwrap();
            (a.contact.unwrap(), a.notes)
        };
        let (c, _) = figures(&write(Some("[[1,0,0],[0,0,0],[0,0,1]]")));
        assert_eq!(c.force_error_samples, 20);
        assert!((c.force_rms_error_n.unwrap() - 3.0).abs() < 1e-12, "{c:?}");
        assert!((c.force_max_error_n.unwrap() - 3.0).abs() < 1e-12);
        // along the reference the force is right
        assert!(c.force_steady_error_n.unwrap().abs() < 1e-12);
        // one force axis (z): the reference direction's figures
        let (c, _) = figures(&write(Some("[[0,0,0],[0,0,0],[0,0,1]]")));
        assert!(c.force_max_error_n.unwrap().abs() < 1e-12);
        // without the key: along the reference only
        let (c, _) = figures(&write(None));
        assert!(c.force_max_error_n.unwrap().abs() < 1e-12);
        // a malformed key is ignored and said
        let (c, notes) = figures(&write(Some("[1, 2]")));
        assert!(c.force_max_error_n.unwrap().abs() < 1e-12);
        assert!(
            notes.iter().any(|n| n.contains("force_directions")),
            "{notes:?}"
        );
    }
}
