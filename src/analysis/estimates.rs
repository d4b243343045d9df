//! The parameter estimates of an adaptive run (`law = "adaptive"`): what
//! `/controller/parameter_estimate` and the metadata record
//! `torqueloop.parameter_estimate` say (both written by the recorder, see
//! `process::estimates`).
//!
//! * `names`, `true` (the plant's values), `initial` (the controller's
//!   model) from the metadata; `final`: the estimate of the last message in
//!   the time window.
//! * The Lyapunov function `V = ½ sᵀ M s + ½ ãᵀ Γ⁻¹ ã` of each message
//!   (computed by the recorder with the plant's model): its first, last and
//!   largest value, the largest increase between consecutive ticks
//!   (`max_step_increase`) and the largest climb above its running minimum
//!   (`max_rise`, over any interval: a slow drift upwards shows here). For
//!   the continuous-time law both are 0; the sampled loop (torque held over
//!   a period, Euler-integrated adaptation) gives integration error.
//! * Decimated series of each estimate and of `V` for the plots.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::log::reader::{
    ChannelInfo, MessageRef, ParameterEstimateBuf, decode_parameter_estimate,
};
use crate::log::ros::{MESSAGE_ENCODING, ParameterEstimate, TOPIC_PARAMETER_ESTIMATE};

use super::series::Series;

/// Metadata record of the names, true values, initial estimate and gains.
pub const METADATA: &str = "torqueloop.parameter_estimate";

/// The Lyapunov function over the run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LyapunovStats {
    /// Messages with a finite `V`.
    pub samples: u64,
    pub initial: f64,
    #[serde(rename = "final")]
    pub last: f64,
    pub max: f64,
    /// Largest `V_{k+1} − V_k` over consecutive ticks (≤ 0: none rose).
    pub max_step_increase: f64,
    /// Largest `V_j − min_{i ≤ j} V_i`: how far `V` ever climbed above
    /// its running minimum.
    pub max_rise: f64,
    /// Plant time [s] of the tick where `max_rise` was reached.
    pub max_rise_time_s: f64,
    /// `½ sᵀ M s` and `½ ãᵀ Γ⁻¹ ã` of the last message.
    pub final_kinetic: f64,
    pub final_parameter: f64,
}

/// The `parameter_estimates` of `analyze --json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ParameterEstimates {
    /// `"<joint>.<parameter>"`.
    pub names: Vec<String>,
    /// The plant's values (null where unknown).
    #[serde(rename = "true")]
    pub truth: Vec<Option<f64>>,
    /// The law's initial estimate (the controller's model).
    pub initial: Vec<Option<f64>>,
    /// The estimate of the last message in the window.
    #[serde(rename = "final")]
    pub last: Vec<f64>,
    /// Plant time [s] of that message.
    pub final_time_s: Option<f64>,
    /// The adaptation gains (diagonal of Γ).
    pub gamma: Vec<Option<f64>>,
    /// Messages in the window.
    pub samples: u64,
    pub lyapunov: Option<LyapunovStats>,
    /// Per parameter: the estimate over time (plots only).
    #[serde(skip)]
    pub series: Vec<Series>,
    /// `V`, `½ sᵀ M s`, `½ ãᵀ Γ⁻¹ ã` over time (plots only).
    #[serde(skip)]
    pub lyapunov_series: Option<[Series; 3]>,
}

/// Collects [`ParameterEstimates`] while the run analyzer reads the log.
#[derive(Debug, Default)]
pub(crate) struct EstimateCollector {
    channel: Option<u16>,
    meta: Option<BTreeMap<String, String>>,
    buf: ParameterEstimateBuf,
    names_from_messages: Vec<String>,
    plot_points: Option<usize>,
    from_ns: u64,
    to_ns: u64,
    samples: u64,
    decode_errors: u64,
    last: Vec<f64>,
    last_t: Option<f64>,
    prev: Option<(u64, f64)>,
    running_min: f64,
    v: Option<LyapunovStats>,
    series: Vec<Series>,
    v_series: Option<[Series; 3]>,
}

fn parse_list(meta: &BTreeMap<String, String>, key: &str) -> Vec<Option<f64>> {
    meta.get(key)
        .and_then(|v| serde_json::from_str::<Vec<Option<f64>>>(v).ok())
        .unwrap_or_default()
}

impl EstimateCollector {
    /// `plot_points`: keep series with that many buckets (plots).
    pub(crate) fn new(plot_points: Option<usize>, from_ns: u64, to_ns: u64) -> Self {
        Self {
            plot_points,
            from_ns,
            to_ns,
            running_min: f64::INFINITY,
            ..Self::default()
        }
    }

    /// True if `c` is the estimate channel (taken here).
    pub(crate) fn channel(&mut self, c: &ChannelInfo) -> bool {
        if c.topic != TOPIC_PARAMETER_ESTIMATE {
            return false;
        }
        if c.schema_name == ParameterEstimate::NAME && c.message_encoding == MESSAGE_ENCODING {
            self.channel = Some(c.id);
        }
        true
    }

    pub(crate) fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
        if name == METADATA {
            self.meta = Some(e.clone());
        }
    }

    /// True if `m` is an estimate message (taken here).
    pub(crate) fn message(&mut self, m: &MessageRef<'_>, period_ns: Option<u64>) -> bool {
        if Some(m.channel_id) != self.channel {
            return false;
        }
        if m.log_time < self.from_ns || m.log_time > self.to_ns {
            return true;
        }
        let first = self.samples == 0 && self.names_from_messages.is_empty();
        if decode_parameter_estimate(m.data, &mut self.buf, first).is_err() {
            self.decode_errors += 1;
            return true;
        }
        if first {
            self.names_from_messages = std::mem::take(&mut self.buf.name);
        }
        self.samples += 1;
        let b = &self.buf;
        let tick = match period_ns {
            Some(p) if p > 0 => m.log_time / p,
            _ => b.answers_seq,
        };
        let t = m.log_time as f64 * 1e-9;
        self.last.clear();
        self.last.extend_from_slice(&b.estimate);
        self.last_t = Some(t);
        if let Some(cap) = self.plot_points {
            if self.series.len() < b.estimate.len() {
                self.series
                    .resize_with(b.estimate.len(), || Series::new(cap));
            }
            for (s, &v) in self.series.iter_mut().zip(&b.estimate) {
                s.push(tick, t, v);
            }
            let vs = self
                .v_series
                .get_or_insert_with(|| std::array::from_fn(|_| Series::new(cap)));
            vs[0].push(tick, t, b.lyapunov);
            vs[1].push(tick, t, b.lyapunov_kinetic);
            vs[2].push(tick, t, b.lyapunov_parameter);
        }
        let v = b.lyapunov;
        if v.is_finite() {
            let st = self.v.get_or_insert_with(|| LyapunovStats {
                initial: v,
                max: v,
                max_step_increase: f64::NEG_INFINITY,
                ..LyapunovStats::default()
            });
            st.samples += 1;
            st.last = v;
            st.max = st.max.max(v);
            st.final_kinetic = b.lyapunov_kinetic;
            st.final_parameter = b.lyapunov_parameter;
            if let Some((pt, pv)) = self.prev
                && tick == pt + 1
            {
                st.max_step_increase = st.max_step_increase.max(v - pv);
            }
            self.running_min = self.running_min.min(v);
            let rise = v - self.running_min;
            if rise > st.max_rise {
                st.max_rise = rise;
                st.max_rise_time_s = t;
            }
            self.prev = Some((tick, v));
        } else {
            self.prev = None;
        }
        true
    }

    /// The estimates, if the log has any (metadata or messages), and notes.
    pub(crate) fn finish(self, notes: &mut Vec<String>) -> Option<ParameterEstimates> {
        if self.meta.is_none() && self.samples == 0 {
            return None;
        }
        if self.decode_errors > 0 {
            notes.push(format!(
                "{TOPIC_PARAMETER_ESTIMATE}: {} messages could not be decoded",
                self.decode_errors
            ));
        }
        let meta = self.meta.unwrap_or_default();
        let names = meta
            .get("names")
            .and_then(|v| serde_json::from_str::<Vec<String>>(v).ok())
            .unwrap_or(self.names_from_messages);
        if self.samples == 0 {
            notes.push(format!(
                "{METADATA} but no {TOPIC_PARAMETER_ESTIMATE} message in the window"
            ));
        }
        let mut v = self.v;
        if let Some(st) = v.as_mut()
            && st.max_step_increase == f64::NEG_INFINITY
        {
            st.max_step_increase = 0.0;
        }
        Some(ParameterEstimates {
            truth: parse_list(&meta, "true"),
            initial: parse_list(&meta, "initial"),
            gamma: parse_list(&meta, "gamma"),
            names,
            last: self.last,
            final_time_s: self.last_t,
            samples: self.samples,
            lyapunov: v,
            series: self.series,
            lyapunov_series: self.v_series,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::ros::{self, Header, Time};

    fn msg(tick: u64, v: f64) -> Vec<u8> {
        ros::encode(&ParameterEstimate {
            header: Header {
                stamp: Time::from_ns(tick * 1_000_000),
                frame_id: String::new(),
            },
            answers_seq: tick,
            name: vec!["j.m".into()],
            estimate: vec![tick as f64],
            sliding: vec![0.0],
            lyapunov: v,
            lyapunov_kinetic: 0.0,
            lyapunov_parameter: v,
        })
        .unwrap()
    }

    #[test]
    fn v_statistics_see_one_tick_increases_and_slow_climbs() {
        let mut c = EstimateCollector::new(Some(16), 0, u64::MAX);
        assert!(c.channel(&ChannelInfo {
            id: 3,
            topic: TOPIC_PARAMETER_ESTIMATE.into(),
            message_encoding: MESSAGE_ENCODING.into(),
            schema_name: ParameterEstimate::NAME.into(),
            schema_encoding: "ros2msg".into(),
        }));
        // 10 → 4 (min), climbs by 0.5 per tick to 5.5, a gap, then 2
        let vs = [(0, 10.0), (1, 4.0), (2, 4.5), (3, 5.0), (4, 5.5), (9, 2.0)];
        for (tick, v) in vs {
            let data = msg(tick, v);
            let m = MessageRef {
                channel_id: 3,
                sequence: tick as u32,
                log_time: tick * 1_000_000,
                publish_time: 0,
                data: &data,
            };
            assert!(c.message(&m, Some(1_000_000)));
        }
        let mut notes = Vec::new();
        let p = c.finish(&mut notes).expect("estimates");
        assert_eq!(p.names, ["j.m"]);
        assert_eq!(p.last, [9.0]);
        assert_eq!(p.samples, 6);
        let v = p.lyapunov.unwrap();
        assert_eq!((v.initial, v.last, v.max), (10.0, 2.0, 10.0));
        // the largest one-tick increase: 0.5 (the jump 5.5 → 2 spans a gap)
        assert_eq!(v.max_step_increase, 0.5);
        // the climb above the running minimum 4: 1.5, at tick 4
        assert_eq!(v.max_rise, 1.5);
        assert_eq!(v.max_rise_time_s, 0.004);
        assert_eq!(p.series[0].len(), 6);
        assert!(notes.is_empty(), "{notes:?}");
    }
}
