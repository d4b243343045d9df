//! The log visitor that computes a [`RunAnalysis`].

use std::collections::BTreeMap;

use crate::log::events::EventKind;
use crate::log::reader::{
    self, ChannelInfo, JointStateBuf, LogVisitor, MessageRef, PoseView, ReadReport,
};
use crate::log::ros::{self, *};

use super::limits::{self, AttachedFile};
use super::series::{PathSeries, Series};
use super::stats::{ErrorStats, SeqCheck, Streak};
use super::timing::TimingCollector;
use super::*;

/// Ticks a state and its reference may be apart in the file and still be
/// paired (the recorder writes plant and controller records in separate
/// batches; at 10 kHz this is 1.6 s of skew).
pub const PAIRING_WINDOW: usize = 1 << 14;
/// Events kept for the report.
pub const MAX_EVENT_ROWS: usize = 200;
/// Attachments kept for the effort-limit lookup [bytes].
const MAX_ATTACHMENT_BYTES: usize = 32 << 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Topic {
    JointStates,
    RefJointStates,
    EePose,
    RefEePose,
    PlantTiming,
    ControllerTiming,
    ControllerStatus,
    Events,
    Histograms,
}

const TOPICS: [(Topic, &str, &str); 9] = [
    (Topic::JointStates, TOPIC_JOINT_STATES, JointState::NAME),
    (
        Topic::RefJointStates,
        TOPIC_REFERENCE_JOINT_STATES,
        JointState::NAME,
    ),
    (Topic::EePose, TOPIC_EE_POSE, PoseStamped::NAME),
    (Topic::RefEePose, TOPIC_REFERENCE_EE_POSE, PoseStamped::NAME),
    (Topic::PlantTiming, TOPIC_PLANT_TIMING, PlantTiming::NAME),
    (
        Topic::ControllerTiming,
        TOPIC_CONTROLLER_TIMING,
        ControllerTiming::NAME,
    ),
    (
        Topic::ControllerStatus,
        TOPIC_CONTROLLER_STATUS,
        ControllerStatus::NAME,
    ),
    (Topic::Events, TOPIC_EVENTS, Event::NAME),
    (Topic::Histograms, TOPIC_HISTOGRAMS, Histogram::NAME),
];

impl Topic {
    fn index(self) -> usize {
        self as usize
    }
    fn name(self) -> &'static str {
        TOPICS[self.index()].1
    }
    /// Topics whose sequence numbers are contiguous when nothing is lost
    /// (so a gap is a loss). `/reference/ee_pose` exists only for commands
    /// with a Cartesian target; `/reference/joint_states` is numbered by the
    /// state it answers, and a realtime controller answers only the newest
    /// state it sees, so its gaps are missed commands (counted as such),
    /// not losses — the controller's own records are checked on
    /// `/timing/controller`.
    fn contiguous(self) -> bool {
        !matches!(self, Topic::RefEePose | Topic::RefJointStates)
    }
}

const HAVE_JS: u8 = 1;
const HAVE_REF: u8 = 2;
const HAVE_EE: u8 = 4;
const HAVE_REF_EE: u8 = 8;
const HAVE_STATUS: u8 = 16;
/// The plant applied the command answering this state (`/timing/plant` of
/// the next tick has `answered_seq` = this tick).
const HAVE_APPLIED: u8 = 32;

/// The pairing ring: slot `tick % W` holds what has arrived for `tick`.
struct Ring {
    n: usize,
    tick: Vec<u64>,
    have: Vec<u8>,
    orient: Vec<bool>,
    q: Vec<f64>,
    tau: Vec<f64>,
    q_d: Vec<f64>,
    ee: Vec<[f64; 7]>,
    ref_ee: Vec<[f64; 7]>,
    base: u64,
    started: bool,
    evicted: bool,
    max_tick: u64,
    late: u64,
}

impl Ring {
    fn new(n: usize) -> Self {
        let w = PAIRING_WINDOW;
        Self {
            n,
            tick: vec![u64::MAX; w],
            have: vec![0; w],
            orient: vec![false; w],
            q: vec![0.0; w * n],
            tau: vec![0.0; w * n],
            q_d: vec![0.0; w * n],
            ee: vec![[0.0; 7]; w],
            ref_ee: vec![[0.0; 7]; w],
            base: 0,
            started: false,
            evicted: false,
            max_tick: 0,
            late: 0,
        }
    }
}

/// Per-tick values handed to the evaluation.
struct TickView<'a> {
    tick: u64,
    have: u8,
    orient: bool,
    q: &'a [f64],
    tau: &'a [f64],
    q_d: &'a [f64],
    ee: &'a [f64; 7],
    ref_ee: &'a [f64; 7],
}

struct Eval {
    period_ns: u64,
    /// Count only pairs whose command the plant applied (the log has
    /// `/timing/plant`); the plant's own statistics do the same.
    require_applied: bool,
    plot_points: usize,
    skip_transient_s: f64,
    joint: ErrorStats,
    effort: ErrorStats,
    cart: ErrorStats,
    orient: ErrorStats,
    js_ticks: u64,
    ref_ticks: u64,
    paired: u64,
    first_js: Option<u64>,
    last_js: Option<u64>,
    last_ref: Option<u64>,
    plots: Option<PlotData>,
}

impl Eval {
    fn t(&self, tick: u64) -> f64 {
        // The plant's own expression (`seq as f64 * period`), so the
        // transient cut falls on the same tick.
        tick as f64 * (self.period_ns as f64 * 1e-9)
    }

    fn tick(&mut self, v: &TickView<'_>) {
        let t = self.t(v.tick);
        let n = v.q.len();
        let after_transient = t >= self.skip_transient_s;
        let applied = !self.require_applied || v.have & HAVE_APPLIED != 0;
        if v.have & HAVE_JS != 0 {
            self.js_ticks += 1;
            self.first_js.get_or_insert(v.tick);
            self.last_js = Some(v.tick);
            self.effort.add(t, v.tau.iter().copied());
            if let Some(p) = &mut self.plots {
                for i in 0..n {
                    p.q[i].push(v.tick, t, v.q[i]);
                    p.tau[i].push(v.tick, t, v.tau[i]);
                }
            }
        }
        if v.have & HAVE_REF != 0 {
            self.ref_ticks += 1;
            self.last_ref = Some(v.tick);
            if let Some(p) = &mut self.plots {
                for i in 0..n {
                    p.q_d[i].push(v.tick, t, v.q_d[i]);
                }
            }
        }
        if v.have & (HAVE_JS | HAVE_REF) == HAVE_JS | HAVE_REF && applied {
            self.paired += 1;
            if after_transient {
                self.joint.add(t, (0..n).map(|i| v.q_d[i] - v.q[i]));
            }
            if let Some(p) = &mut self.plots {
                for i in 0..n {
                    p.joint_error[i].push(v.tick, t, v.q_d[i] - v.q[i]);
                }
            }
        }
        if v.have & (HAVE_EE | HAVE_REF_EE) == HAVE_EE | HAVE_REF_EE && applied {
            let (a, r) = (v.ee, v.ref_ee);
            let d = [r[0] - a[0], r[1] - a[1], r[2] - a[2]];
            let pos = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let rot =
                (v.have & HAVE_STATUS != 0 && v.orient).then(|| rotation_angle(&r[3..7], &a[3..7]));
            if after_transient {
                self.cart.add(t, [pos]);
                if let Some(r) = rot {
                    self.orient.add(t, [r]);
                }
            }
            if let Some(p) = &mut self.plots {
                let cap = self.plot_points;
                p.cartesian_error
                    .get_or_insert_with(|| Series::new(cap))
                    .push(v.tick, t, pos);
                if let Some(r) = rot {
                    p.orientation_error
                        .get_or_insert_with(|| Series::new(cap))
                        .push(v.tick, t, r);
                }
                p.path.get_or_insert_with(|| PathSeries::new(2 * cap)).push(
                    v.tick,
                    [r[0], r[1], r[2]],
                    [a[0], a[1], a[2]],
                );
            }
        }
    }
}

/// Angle [rad] of `q_d ⊗ q*` for quaternions (x, y, z, w): the angle of
/// R_d Rᵀ, accurate near 0 (atan2 form).
fn rotation_angle(qd: &[f64], q: &[f64]) -> f64 {
    let norm = |v: &[f64]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
    let (nd, n) = (norm(qd), norm(q));
    if !(nd > 0.0 && n > 0.0) {
        return f64::NAN;
    }
    let (x1, y1, z1, w1) = (qd[0] / nd, qd[1] / nd, qd[2] / nd, qd[3] / nd);
    let (x2, y2, z2, w2) = (-q[0] / n, -q[1] / n, -q[2] / n, q[3] / n);
    let w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2;
    let x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2;
    let y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2;
    let z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2;
    2.0 * (x * x + y * y + z * z).sqrt().atan2(w.abs())
}

pub(crate) struct RunAnalyzer<'a> {
    opts: &'a AnalyzeOptions,
    progress: &'a mut dyn FnMut(u64, u64),
    size: u64,
    from_ns: u64,
    to_ns: u64,
    by_channel: Vec<Option<Topic>>,
    present: [bool; 9],
    other_channels: Vec<String>,
    schema_mismatch: Vec<String>,
    seq: [SeqCheck; 9],
    decode_errors: [u64; 9],
    first_decode_error: Option<String>,
    malformed: u64,
    meta: RunMeta,
    model_joints: Vec<String>,
    joints: Vec<String>,
    period_ns: Option<u64>,
    js: JointStateBuf,
    ring: Option<Ring>,
    eval: Option<Eval>,
    missed: Streak,
    overruns: u64,
    saturated: u64,
    plant_ticks: u64,
    safe_transitions: u64,
    last_safe: bool,
    timing: TimingCollector,
    lateness: Option<Series>,
    controller: ControllerFlags,
    events: Vec<EventRow>,
    drop_events: u64,
    safe_mode_enter_events: u64,
    end_event: bool,
    incomplete_events: Vec<String>,
    attachments: Vec<AttachedFile>,
    attachment_bytes: usize,
    messages_in_window: u64,
    last_log_time: [u64; 9],
    done: bool,
    estimates: super::estimates::EstimateCollector,
    contact: super::contact::ContactCollector,
}

impl<'a> RunAnalyzer<'a> {
    pub(crate) fn new(
        opts: &'a AnalyzeOptions,
        progress: &'a mut dyn FnMut(u64, u64),
        size: u64,
    ) -> Self {
        let ns = |s: f64| (s * 1e9).round().clamp(0.0, u64::MAX as f64) as u64;
        Self {
            opts,
            progress,
            size,
            from_ns: opts.from_s.map_or(0, ns),
            to_ns: opts.to_s.map_or(u64::MAX, ns),
            by_channel: Vec::new(),
            present: [false; 9],
            other_channels: Vec::new(),
            schema_mismatch: Vec::new(),
            seq: [SeqCheck::default(); 9],
            decode_errors: [0; 9],
            first_decode_error: None,
            malformed: 0,
            meta: RunMeta::default(),
            model_joints: Vec::new(),
            joints: Vec::new(),
            period_ns: None,
            js: JointStateBuf::default(),
            ring: None,
            eval: None,
            missed: Streak::default(),
            overruns: 0,
            saturated: 0,
            plant_ticks: 0,
            safe_transitions: 0,
            last_safe: false,
            timing: TimingCollector::new(),
            lateness: opts.collect_plots.then(|| Series::new(opts.plot_points)),
            controller: ControllerFlags::default(),
            events: Vec::new(),
            drop_events: 0,
            safe_mode_enter_events: 0,
            end_event: false,
            incomplete_events: Vec::new(),
            attachments: Vec::new(),
            attachment_bytes: 0,
            messages_in_window: 0,
            last_log_time: [0; 9],
            done: false,
            estimates: super::estimates::EstimateCollector::new(
                opts.collect_plots.then_some(opts.plot_points),
                opts.from_s.map_or(0, ns),
                opts.to_s.map_or(u64::MAX, ns),
            ),
            contact: super::contact::ContactCollector::new(
                opts.collect_plots.then_some(opts.plot_points),
                opts.skip_transient_s,
            ),
        }
    }

    fn tick_of(&mut self, m: &MessageRef<'_>) -> u64 {
        match self.period_ns {
            Some(p) => m.log_time / p,
            None => m.sequence as u64,
        }
    }

    /// Decodes a JointState into `self.js`; false on error (counted).
    fn decode_js(&mut self, topic: Topic, data: &[u8]) -> bool {
        let names = self.joints.is_empty();
        let r = match self.opts.decoder {
            Decoder::Views => {
                reader::decode_joint_state(data, &mut self.js, names).map_err(|e| e.to_string())
            }
            Decoder::Serde => ros::decode::<JointState>(data)
                .map(|m| {
                    self.js.stamp_ns = m.header.stamp.to_ns();
                    self.js.name = m.name;
                    self.js.position = m.position;
                    self.js.velocity = m.velocity;
                    self.js.effort = m.effort;
                })
                .map_err(|e| e.to_string()),
        };
        match r {
            Ok(()) => {
                if names && !self.js.name.is_empty() {
                    self.joints = self.js.name.clone();
                }
                true
            }
            Err(e) => {
                self.decode_error(topic, e);
                false
            }
        }
    }

    fn decode_pose(&mut self, topic: Topic, data: &[u8]) -> Option<PoseView> {
        let r = match self.opts.decoder {
            Decoder::Views => reader::decode_pose(data).map_err(|e| e.to_string()),
            Decoder::Serde => ros::decode::<PoseStamped>(data)
                .map(|m| {
                    let p = m.pose.position;
                    let o = m.pose.orientation;
                    PoseView {
                        stamp_ns: m.header.stamp.to_ns(),
                        position: [p.x, p.y, p.z],
                        orientation: [o.x, o.y, o.z, o.w],
                    }
                })
                .map_err(|e| e.to_string()),
        };
        r.map_err(|e| self.decode_error(topic, e)).ok()
    }

    fn decode_error(&mut self, topic: Topic, e: String) {
        self.decode_errors[topic.index()] += 1;
        if self.first_decode_error.is_none() {
            self.first_decode_error = Some(format!("{}: {e}", topic.name()));
        }
    }

    /// The ring slot of `tick` (creating the ring for `n` joints), evaluating
    /// ticks that fall out of the window. None: too old, or wrong size.
    fn slot(&mut self, tick: u64, n: usize) -> Option<usize> {
        let period_ns = self.period_ns.unwrap_or(1);
        if self.ring.is_none() {
            // The writer never logs more than MAX_DOF joints; more is a
            // damaged file (and would size the ring and the plots by it).
            if n == 0 || n > crate::ipc::MAX_DOF {
                return None;
            }
            self.ring = Some(Ring::new(n));
            self.eval = Some(Eval {
                period_ns,
                require_applied: false,
                plot_points: self.opts.plot_points,
                skip_transient_s: self.opts.skip_transient_s,
                joint: ErrorStats::new(n),
                effort: ErrorStats::new(n),
                cart: ErrorStats::new(1),
                orient: ErrorStats::new(1),
                js_ticks: 0,
                ref_ticks: 0,
                paired: 0,
                first_js: None,
                last_js: None,
                last_ref: None,
                plots: self.opts.collect_plots.then(|| {
                    let s = || vec![Series::new(self.opts.plot_points); n];
                    PlotData {
                        q: s(),
                        q_d: s(),
                        joint_error: s(),
                        tau: s(),
                        ..PlotData::default()
                    }
                }),
            });
        }
        let (ring, eval) = (self.ring.as_mut()?, self.eval.as_mut()?);
        eval.period_ns = period_ns;
        eval.require_applied = self.present[Topic::PlantTiming.index()];
        if n != ring.n {
            self.malformed += 1;
            return None;
        }
        let w = PAIRING_WINDOW as u64;
        if !ring.started {
            ring.started = true;
            ring.base = tick;
            ring.max_tick = tick;
        }
        if tick < ring.base {
            if !ring.evicted && ring.max_tick - tick < w {
                ring.base = tick;
            } else {
                ring.late += 1;
                return None;
            }
        }
        if tick - ring.base >= w {
            advance(ring, eval, tick - w + 1);
        }
        ring.max_tick = ring.max_tick.max(tick);
        let i = (tick % w) as usize;
        if ring.tick[i] != tick {
            ring.tick[i] = tick;
            ring.have[i] = 0;
        }
        Some(i)
    }

    fn joint_message(&mut self, topic: Topic, m: &MessageRef<'_>) {
        if !self.decode_js(topic, m.data) {
            return;
        }
        if topic == Topic::JointStates
            && self.period_ns.is_none()
            && m.sequence > 0
            && m.log_time > 0
        {
            // No run metadata: log time = seq · period.
            self.period_ns = Some(m.log_time / m.sequence as u64).filter(|&p| p > 0);
        }
        let n = self.js.position.len();
        if topic == Topic::JointStates && self.js.effort.len() != n {
            self.malformed += 1;
            return;
        }
        let tick = self.tick_of(m);
        if topic == Topic::JointStates {
            let period_s = self.period_ns.unwrap_or(0) as f64 * 1e-9;
            self.contact
                .joint_state(tick, period_s, &self.js.velocity, &self.js.effort);
        }
        let Some(i) = self.slot(tick, n) else {
            return;
        };
        let Some(ring) = self.ring.as_mut() else {
            return;
        };
        let at = i * n..(i + 1) * n;
        if topic == Topic::JointStates {
            ring.q[at.clone()].copy_from_slice(&self.js.position);
            ring.tau[at].copy_from_slice(&self.js.effort);
            ring.have[i] |= HAVE_JS;
        } else {
            ring.q_d[at].copy_from_slice(&self.js.position);
            ring.have[i] |= HAVE_REF;
        }
    }

    fn pose_message(&mut self, topic: Topic, m: &MessageRef<'_>) {
        let Some(p) = self.decode_pose(topic, m.data) else {
            return;
        };
        let tick = self.tick_of(m);
        let n = self.ring.as_ref().map_or(self.js.position.len(), |r| r.n);
        let Some(i) = self.slot(tick, n) else {
            return;
        };
        let Some(ring) = self.ring.as_mut() else {
            return;
        };
        let v = [
            p.position[0],
            p.position[1],
            p.position[2],
            p.orientation[0],
            p.orientation[1],
            p.orientation[2],
            p.orientation[3],
        ];
        if topic == Topic::EePose {
            ring.ee[i] = v;
            ring.have[i] |= HAVE_EE;
        } else {
            ring.ref_ee[i] = v;
            ring.have[i] |= HAVE_REF_EE;
        }
    }

    /// A message without strings or sequences, decoded with the configured
    /// decoder: `view` (allocation-free) or serde through the `cdr` crate.
    fn decode_fixed<T: serde::de::DeserializeOwned>(
        &self,
        data: &[u8],
        view: fn(&[u8]) -> Result<T, reader::CdrViewError>,
    ) -> Result<T, String> {
        match self.opts.decoder {
            Decoder::Views => view(data).map_err(|e| e.to_string()),
            Decoder::Serde => ros::decode::<T>(data).map_err(|e| e.to_string()),
        }
    }

    fn plant_timing(&mut self, m: &MessageRef<'_>) {
        let t = match self.decode_fixed(m.data, reader::decode_plant_timing) {
            Ok(t) => t,
            Err(e) => return self.decode_error(Topic::PlantTiming, e),
        };
        self.plant_ticks += 1;
        self.missed.add(t.seq, t.missed);
        self.overruns += t.overrun as u64;
        self.saturated += t.saturated as u64;
        if t.safe_mode && !self.last_safe {
            self.safe_transitions += 1;
        }
        self.last_safe = t.safe_mode;
        self.timing.plant(&t);
        self.mark_applied(&t);
        if let Some(s) = &mut self.lateness {
            s.push(t.seq, m.log_time as f64 * 1e-9, t.lateness_ns as f64 / 1e3);
        }
    }

    /// Marks the state whose command the plant applied in tick `t.seq`.
    fn mark_applied(&mut self, t: &PlantTiming) {
        if t.answered_seq >= 0 && !t.missed {
            let n = self.ring.as_ref().map_or(self.js.position.len(), |r| r.n);
            if let Some(i) = self.slot(t.answered_seq as u64, n)
                && let Some(ring) = self.ring.as_mut()
            {
                ring.have[i] |= HAVE_APPLIED;
            }
        }
    }

    fn controller_timing(&mut self, m: &MessageRef<'_>) {
        match self.decode_fixed(m.data, reader::decode_controller_timing) {
            Ok(t) => self.timing.controller(&t),
            Err(e) => self.decode_error(Topic::ControllerTiming, e),
        }
    }

    fn controller_status(&mut self, m: &MessageRef<'_>) {
        let s = match self.decode_fixed(m.data, reader::decode_controller_status) {
            Ok(s) => s,
            Err(e) => return self.decode_error(Topic::ControllerStatus, e),
        };
        let c = &mut self.controller;
        c.answers += 1;
        c.saturated += s.saturated as u64;
        c.singular += s.singular as u64;
        c.nonfinite_guard += s.nonfinite_guard as u64;
        c.ik_failed += s.ik_failed as u64;
        let tick = match self.period_ns {
            Some(p) => m.log_time / p,
            None => s.answers_seq,
        };
        let n = self.ring.as_ref().map_or(self.js.position.len(), |r| r.n);
        if let Some(i) = self.slot(tick, n)
            && let Some(ring) = self.ring.as_mut()
        {
            ring.have[i] |= HAVE_STATUS;
            ring.orient[i] = s.tracks_orientation;
        }
    }

    fn event(&mut self, m: &MessageRef<'_>) {
        // Both decoders: the views (the `cdr` crate allocates a string's
        // declared length before reading it).
        let e: Event = match reader::decode_event(m.data) {
            Ok(e) => e,
            Err(e) => return self.decode_error(Topic::Events, e.to_string()),
        };
        match EventKind::parse(&e.kind) {
            Some(EventKind::Drop) => self.drop_events += 1,
            Some(EventKind::SafeModeEnter) => self.safe_mode_enter_events += 1,
            Some(EventKind::End) => self.end_event = true,
            // A real log has one; a damaged one could hold millions.
            Some(EventKind::Incomplete) if self.incomplete_events.len() < 8 => {
                self.incomplete_events.push(e.detail.clone())
            }
            _ => {}
        }
        if self.events.len() < MAX_EVENT_ROWS {
            self.events.push(EventRow {
                tick: e.tick,
                t_s: m.log_time as f64 * 1e-9,
                source: e.source,
                kind: e.kind,
                detail: e.detail,
            });
        }
    }

    fn histogram(&mut self, m: &MessageRef<'_>) {
        match reader::decode_histogram(m.data) {
            Ok(h) => self.timing.snapshot(&h),
            Err(e) => self.decode_error(Topic::Histograms, e.to_string()),
        }
    }

    /// Evaluates what is left in the ring and assembles the result.
    pub(crate) fn finish(
        mut self,
        file: String,
        report: ReadReport,
    ) -> Result<RunAnalysis, AnalysisError> {
        if !self.present.iter().any(|&p| p) {
            let mut found = self.other_channels.clone();
            found.extend(self.schema_mismatch.iter().cloned());
            return Err(AnalysisError::NoExpectedChannels { path: file, found });
        }
        let period_ns = self.period_ns.unwrap_or(0);
        if let (Some(ring), Some(eval)) = (self.ring.as_mut(), self.eval.as_mut()) {
            let end = ring.max_tick.saturating_add(1);
            advance(ring, eval, end);
        }
        let mut notes = Vec::new();
        if let Some(n) = &report.note {
            notes.push(n.clone());
        }
        for s in &self.schema_mismatch {
            notes.push(format!("ignored channel {s}"));
        }
        if self.period_ns.is_none() {
            notes.push(
                "no plant period in the metadata or the log times: durations are unknown".into(),
            );
        } else if self.meta.period_ns.is_none() {
            notes.push(format!(
                "no run metadata: plant period {period_ns} ns inferred from the log times"
            ));
        }
        let mut dropped_per_topic = BTreeMap::new();
        for (topic, name, _) in TOPICS {
            let s = &self.seq[topic.index()];
            if topic.contiguous() && s.missing > 0 {
                dropped_per_topic.insert(name.to_string(), s.missing);
            }
            if s.backwards > 0 {
                notes.push(format!("{name}: {} messages with a sequence number lower than the one before (a restarted sender?)", s.backwards));
            }
            let e = self.decode_errors[topic.index()];
            if e > 0 {
                notes.push(format!("{name}: {e} messages could not be decoded"));
            }
        }
        if let Some(e) = &self.first_decode_error {
            notes.push(format!("first decode error: {e}"));
        }
        if self.malformed > 0 {
            notes.push(format!(
                "{} joint messages had a different number of joints and were skipped",
                self.malformed
            ));
        }
        let dropped_messages = dropped_per_topic
            .values()
            .fold(0u64, |a, &b| a.saturating_add(b));
        for d in &self.incomplete_events {
            notes.push(format!("recorder: {d}"));
        }
        if report.stopped_early {
            notes.push("reading stopped after the end of the time window".into());
        }
        let windowed = self.opts.windowed();
        if windowed && self.timing.snapshot_count() > 0 {
            notes.push("a time window is set: latency percentiles are recomputed from the per-tick messages, not taken from the loops' whole-run histograms".into());
        }
        let law = self.meta.controller_law.clone();
        let posture = matches!(law.as_deref(), Some("cartesian_pd" | "opspace"));
        let joints = if self.joints.is_empty() {
            self.model_joints.clone()
        } else {
            self.joints.clone()
        };
        let (mut joint, mut cartesian, mut effort) = (None, None, EffortStats::default());
        let (mut first_tick, mut last_tick) = (None, None);
        let mut plot = PlotData::default();
        if let (Some(eval), Some(ring)) = (self.eval.take(), self.ring.as_ref()) {
            first_tick = eval.first_js;
            last_tick = eval.last_js;
            if ring.late > 0 {
                notes.push(format!(
                    "{} messages arrived more than {PAIRING_WINDOW} ticks after later ticks and were not paired",
                    ring.late
                ));
            }
            if eval.paired > 0 && eval.joint.samples == 0 {
                notes.push(
                    "no tick after the transient / in the time window: no joint tracking errors"
                        .into(),
                );
            }
            if eval.paired > 0 && eval.joint.samples > 0 {
                if posture {
                    notes.push(format!(
                        "the {} law is Cartesian: the joint errors are against its null-space posture, not a trajectory",
                        law.as_deref().unwrap_or("?")
                    ));
                }
                joint = Some(JointErrors {
                    samples: eval.joint.samples,
                    rms_rad: eval.joint.rms(),
                    max_rad: eval.joint.max_abs.clone(),
                    max_time_s: eval.joint.max_time_s.clone(),
                    final_rad: eval.joint.last.clone(),
                    reference_is_posture: posture,
                });
            } else if eval.js_ticks > 0 {
                notes.push(
                    "no state has a reference at the same tick: no joint tracking error".into(),
                );
            }
            // Every state but the last has an applied answer; more missing
            // pairs are worth a note.
            let unpaired = eval.js_ticks.saturating_sub(eval.paired);
            if eval.paired > 0 && unpaired > 1 {
                notes.push(format!(
                    "{unpaired} states have no applied command with a reference in the log"
                ));
            }
            if eval.cart.samples > 0 {
                let c = &eval.cart;
                let o = &eval.orient;
                cartesian = Some(CartesianErrors {
                    samples: c.samples,
                    rms_m: c.rms()[0],
                    max_m: c.max_abs[0],
                    max_time_s: c.max_time_s[0],
                    orientation_samples: o.samples,
                    orientation_rms_rad: (o.samples > 0).then(|| o.rms()[0]),
                    orientation_max_rad: (o.samples > 0).then(|| o.max_abs[0]),
                });
            }
            effort = EffortStats {
                samples: eval.effort.samples,
                rms: eval.effort.rms(),
                max_abs: eval.effort.max_abs.clone(),
                limits: None,
                limits_source: String::new(),
            };
            if let Some(p) = eval.plots {
                plot = p;
            }
        } else if !self.present[Topic::JointStates.index()] {
            notes.push("no /joint_states channel: no tracking or effort figures".into());
        }
        if self.opts.effort_limits && !joints.is_empty() && effort.samples > 0 {
            match limits::effort_limits(&self.attachments, self.meta.robot_file.as_deref(), &joints)
            {
                Ok((l, src)) => {
                    effort.limits =
                        Some(l.into_iter().map(|v| v.is_finite().then_some(v)).collect());
                    effort.limits_source = src;
                }
                Err(why) => effort.limits_source = why,
            }
        }
        plot.lateness = self.lateness.take();
        let ticks = match (first_tick, last_tick) {
            (Some(a), Some(b)) => b - a,
            _ => self.plant_ticks,
        };
        let safe_mode_events = self.safe_mode_enter_events.max(self.safe_transitions);
        if self.present[Topic::Events.index()]
            && self.safe_mode_enter_events != self.safe_transitions
        {
            notes.push(format!(
                "{} {} events but {} entries into safe mode in /timing/plant",
                self.safe_mode_enter_events,
                EventKind::SafeModeEnter,
                self.safe_transitions
            ));
        }
        if let Some(rd) = self.meta.recorder_dropped
            && rd > 0
        {
            notes.push(format!("the recorder counted {rd} records missing"));
        }
        if !self.present[Topic::PlantTiming.index()] {
            notes.push(
                "no /timing/plant channel: no missed-command, saturation or plant timing figures"
                    .into(),
            );
        }
        let latency = self.timing.rows(!windowed, self.opts.collect_plots);
        let (contact, contact_plots) = self.contact.finish(period_ns as f64 * 1e-9, &mut notes);
        plot.contact = contact_plots;
        let _ = self.messages_in_window;
        let parameter_estimates = self.estimates.finish(&mut notes);
        Ok(RunAnalysis {
            file,
            meta: self.meta,
            period_ns,
            first_tick,
            last_tick,
            ticks,
            duration_s: ticks as f64 * period_ns as f64 * 1e-9,
            from_s: self.opts.from_s,
            to_s: self.opts.to_s,
            skip_transient_s: self.opts.skip_transient_s,
            messages: report.messages,
            bytes: report.bytes,
            finalized: report.finalized,
            complete: self.end_event,
            stopped_at_window_end: report.stopped_early && !self.end_event,
            truncated: report.note,
            notes,
            missed_commands: self.missed.count,
            longest_missed_streak: self.missed.longest,
            overruns: self.overruns,
            dropped_messages,
            dropped_per_topic,
            drop_events: self.drop_events,
            safe_mode_events,
            joints,
            joint,
            cartesian,
            effort,
            plant_ticks: self.plant_ticks,
            saturated_ticks: self.saturated,
            saturated_fraction: (self.plant_ticks > 0)
                .then(|| self.saturated as f64 / self.plant_ticks as f64),
            controller: self.controller,
            latency,
            events: self.events,
            contact,
            plot,
            parameter_estimates,
        })
    }
}

/// Evaluates the ticks below `new_base` in order and moves the window.
fn advance(ring: &mut Ring, eval: &mut Eval, new_base: u64) {
    let w = PAIRING_WINDOW as u64;
    let end = new_base.min(ring.base.saturating_add(w));
    let n = ring.n;
    for tick in ring.base..end {
        let i = (tick % w) as usize;
        if ring.tick[i] != tick || ring.have[i] == 0 {
            continue;
        }
        let at = i * n..(i + 1) * n;
        eval.tick(&TickView {
            tick,
            have: ring.have[i],
            orient: ring.orient[i],
            q: &ring.q[at.clone()],
            tau: &ring.tau[at.clone()],
            q_d: &ring.q_d[at],
            ee: &ring.ee[i],
            ref_ee: &ring.ref_ee[i],
        });
        ring.have[i] = 0;
        ring.tick[i] = u64::MAX;
        ring.evicted = true;
    }
    ring.base = new_base.max(ring.base);
}

impl LogVisitor for RunAnalyzer<'_> {
    fn channel(&mut self, c: &ChannelInfo) {
        if self.estimates.channel(c) {
            return;
        }
        let known = TOPICS.iter().find(|(_, name, _)| *name == c.topic);
        let topic = match known {
            Some((t, _, ty)) if c.schema_name == *ty && c.message_encoding == MESSAGE_ENCODING => {
                Some(*t)
            }
            Some((_, name, ty)) => {
                self.schema_mismatch.push(format!(
                    "{name} ({} in {}, expected {ty} in {MESSAGE_ENCODING})",
                    if c.schema_name.is_empty() {
                        "no schema"
                    } else {
                        &c.schema_name
                    },
                    c.message_encoding
                ));
                None
            }
            None if self.contact.channel(c) => None,
            None => {
                self.other_channels.push(c.topic.clone());
                None
            }
        };
        let id = c.id as usize;
        if self.by_channel.len() <= id {
            self.by_channel.resize(id + 1, None);
        }
        self.by_channel[id] = topic;
        if let Some(t) = topic {
            self.present[t.index()] = true;
        }
    }

    fn message(&mut self, m: &MessageRef<'_>) {
        if self.estimates.message(m, self.period_ns) {
            return;
        }
        if self.contact.owns(m) {
            if (self.from_ns..=self.to_ns).contains(&m.log_time) {
                let tick = self.tick_of(m);
                let t = tick as f64 * (self.period_ns.unwrap_or(0) as f64 * 1e-9);
                self.contact.message(m, tick, t);
            }
            return;
        }
        let Some(Some(topic)) = self.by_channel.get(m.channel_id as usize).copied() else {
            return;
        };
        if m.log_time < self.from_ns || m.log_time > self.to_ns {
            // Whether the final state is logged is a fact of the file, not
            // of the window.
            if topic == Topic::Events
                && reader::decode_event(m.data).is_ok_and(|e| e.kind == EventKind::End.as_str())
            {
                self.end_event = true;
            }
            if m.log_time > self.to_ns {
                // The tick after the window says whether the command answering
                // its last state was applied.
                let next_tick = self
                    .period_ns
                    .is_some_and(|p| m.log_time <= self.to_ns.saturating_add(p));
                if topic == Topic::PlantTiming
                    && next_tick
                    && let Ok(t) = reader::decode_plant_timing(m.data)
                {
                    self.mark_applied(&t);
                }
                let i = topic.index();
                self.last_log_time[i] = self.last_log_time[i].max(m.log_time);
                self.check_done();
            }
            return;
        }
        self.messages_in_window += 1;
        let seq = match topic {
            Topic::JointStates
            | Topic::RefJointStates
            | Topic::EePose
            | Topic::RefEePose
            | Topic::PlantTiming => self.tick_of(m),
            _ => m.sequence as u64,
        };
        self.seq[topic.index()].add(seq);
        match topic {
            Topic::JointStates | Topic::RefJointStates => self.joint_message(topic, m),
            Topic::EePose | Topic::RefEePose => self.pose_message(topic, m),
            Topic::PlantTiming => self.plant_timing(m),
            Topic::ControllerTiming => self.controller_timing(m),
            Topic::ControllerStatus => self.controller_status(m),
            Topic::Events => self.event(m),
            Topic::Histograms => self.histogram(m),
        }
    }

    fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
        self.estimates.metadata(name, e);
        self.contact.metadata(name, e);
        let s = |k: &str| e.get(k).cloned();
        let num = |k: &str| {
            e.get(k)
                .and_then(|v| v.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        let int = |k: &str| e.get(k).and_then(|v| v.trim().parse::<u64>().ok());
        match name {
            "torqueloop.run" => {
                let m = &mut self.meta;
                m.experiment = s("experiment");
                m.controller_law = s("controller_law");
                m.reference = s("reference");
                m.clock = s("clock");
                m.rate_hz = num("rate_hz");
                m.period_ns = int("period_ns").filter(|&p| p > 0);
                m.planned_ticks = int("ticks");
                m.robot_file = s("robot_file");
                if self.period_ns.is_none() {
                    self.period_ns = m.period_ns;
                }
            }
            "torqueloop.model.plant" => {
                if let Some(j) = e.get("joints") {
                    self.model_joints = j
                        .split(',')
                        .filter(|s| !s.is_empty())
                        .map(str::to_string)
                        .collect();
                }
            }
            "torqueloop.recorder" => {
                let dropped = |k: &str| {
                    e.get(k)
                        .and_then(|v| serde_json::from_str::<serde_json::Value>(v).ok())
                        .and_then(|v| v.get("dropped").and_then(|d| d.as_u64()))
                };
                if let (Some(a), Some(b)) = (dropped("plant"), dropped("controller")) {
                    self.meta.recorder_dropped = Some(a.saturating_add(b));
                }
            }
            _ => {}
        }
    }

    fn attachment(&mut self, name: &str, media_type: &str, data: &[u8]) {
        let wanted = [".toml", ".urdf", ".xml"].iter().any(|x| name.ends_with(x));
        if wanted && self.attachment_bytes + data.len() <= MAX_ATTACHMENT_BYTES {
            self.attachment_bytes += data.len();
            self.attachments.push(AttachedFile {
                name: name.to_string(),
                media_type: media_type.to_string(),
                data: data.to_vec(),
            });
        }
    }

    fn progress(&mut self, bytes: u64) {
        (self.progress)(bytes, self.size);
    }

    fn done(&self) -> bool {
        self.done
    }
}

impl RunAnalyzer<'_> {
    /// With `--to`: done once the tick-keyed topics are a pairing window
    /// past its end.
    fn check_done(&mut self) {
        let Some(p) = self.period_ns else {
            return;
        };
        let margin = self
            .to_ns
            .saturating_add(p.saturating_mul(PAIRING_WINDOW as u64));
        let topics = [
            Topic::JointStates,
            Topic::RefJointStates,
            Topic::PlantTiming,
        ];
        self.done = topics
            .iter()
            .filter(|t| self.present[t.index()])
            .all(|t| self.last_log_time[t.index()] > margin);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn rotation_angle_matches_nalgebra() {
        let a = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.9));
        let b = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.4, 0.7));
        let want = (a * b.inverse()).angle();
        let q = |u: &UnitQuaternion<f64>| [u.i, u.j, u.k, u.w];
        let got = rotation_angle(&q(&a), &q(&b));
        assert!((got - want).abs() < 1e-14, "{got} {want}");
        let tiny = UnitQuaternion::from_scaled_axis(Vector3::new(1e-10, 0.0, 0.0));
        assert!((rotation_angle(&q(&(tiny * b)), &q(&b)) - 1e-10).abs() < 1e-15);
        // q and −q are the same rotation.
        let neg = [-b.i, -b.j, -b.k, -b.w];
        assert!(rotation_angle(&neg, &q(&b)).abs() < 1e-15);
        assert!(rotation_angle(&[0.0; 4], &q(&b)).is_nan());
    }
}
