//! Latency percentiles of a run, from two sources:
//!
//! * the loops' own full histograms, recorded on `/histograms` (HdrHistogram
//!   V2 in `hdr_v2`; the latest, largest snapshot per `<source>.<metric>`);
//! * per-tick values recomputed from `/timing/plant` and
//!   `/timing/controller` into [`LatencyHistogram`]s, so logs without
//!   snapshots (in-process lockstep runs, crashed runs) and time windows
//!   (`--from/--to`) still have numbers.
//!
//! A metric is keyed `<source>.<metric>` whatever its name; the snapshot
//! wins when there is one and no time window was asked for. The per-tick
//! keys use the loops' metric names: `plant.wakeup_lateness`,
//! `plant.period`, `plant.plant_compute`, `plant.round_trip`,
//! `controller.receive_latency`, `controller.controller_compute`,
//! `controller.controller_period`.

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use serde::Serialize;

use crate::log::{reader, ros};
use crate::rt::hist::{self, LatencyHistogram, LatencyStats};

/// Where a metric's percentiles come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LatencySource {
    /// The loop's own histogram (`/histograms`).
    LoopHistogram,
    /// Recomputed from the per-tick timing messages.
    PerTick,
}

impl LatencySource {
    pub fn label(self) -> &'static str {
        match self {
            Self::LoopHistogram => "loop histogram",
            Self::PerTick => "per-tick log",
        }
    }
}

/// Percentiles of one metric.
#[derive(Clone, Debug, Serialize)]
pub struct LatencyRow {
    /// `<source>.<metric>`, e.g. `plant.wakeup_lateness`.
    pub key: String,
    pub source: LatencySource,
    /// Values in ns.
    pub stats: LatencyStats,
    /// The percentile curve for the plots: (quantile, µs).
    #[serde(skip)]
    pub curve: Vec<(f64, f64)>,
}

/// The order in which metrics are listed (others follow alphabetically).
pub const METRIC_ORDER: [&str; 7] = [
    "plant.wakeup_lateness",
    "plant.period",
    "plant.plant_compute",
    "plant.round_trip",
    "controller.receive_latency",
    "controller.controller_compute",
    "controller.controller_period",
];

struct Snapshot {
    count: u64,
    stats: LatencyStats,
    hdr: Vec<u8>,
}

/// Collects both sources.
pub struct TimingCollector {
    lateness: LatencyHistogram,
    period: LatencyHistogram,
    plant_compute: LatencyHistogram,
    round_trip: LatencyHistogram,
    receive: LatencyHistogram,
    controller_compute: LatencyHistogram,
    controller_period: LatencyHistogram,
    last_woken: Option<(u64, u64)>,
    last_received: Option<(u64, u64)>,
    snapshots: BTreeMap<String, Snapshot>,
}

impl Default for TimingCollector {
    fn default() -> Self {
        Self::new()
    }
}

fn non_negative(v: i64) -> u64 {
    v.max(0) as u64
}

impl TimingCollector {
    pub fn new() -> Self {
        Self {
            lateness: LatencyHistogram::new(METRIC_ORDER[0]),
            period: LatencyHistogram::new(METRIC_ORDER[1]),
            plant_compute: LatencyHistogram::new(METRIC_ORDER[2]),
            round_trip: LatencyHistogram::new(METRIC_ORDER[3]),
            receive: LatencyHistogram::new(METRIC_ORDER[4]),
            controller_compute: LatencyHistogram::new(METRIC_ORDER[5]),
            controller_period: LatencyHistogram::new(METRIC_ORDER[6]),
            last_woken: None,
            last_received: None,
            snapshots: BTreeMap::new(),
        }
    }

    /// One `/timing/plant` message. Negative durations (clock steps) count
    /// as 0.
    pub fn plant(&mut self, t: &ros::PlantTiming) {
        self.lateness.record(non_negative(t.lateness_ns));
        self.plant_compute.record(non_negative(t.compute_ns));
        if t.round_trip_ns >= 0 {
            self.round_trip.record(t.round_trip_ns as u64);
        }
        if let Some((seq, woken)) = self.last_woken
            && seq.checked_add(1) == Some(t.seq)
            && t.woken_ns >= woken
        {
            self.period.record(t.woken_ns - woken);
        }
        self.last_woken = Some((t.seq, t.woken_ns));
    }

    /// One `/timing/controller` message.
    pub fn controller(&mut self, t: &ros::ControllerTiming) {
        self.receive.record(non_negative(t.receive_latency_ns));
        self.controller_compute.record(non_negative(t.compute_ns));
        if let Some((seq, rx)) = self.last_received
            && seq.checked_add(1) == Some(t.seq)
            && t.received_ns >= rx
        {
            self.controller_period.record(t.received_ns - rx);
        }
        self.last_received = Some((t.seq, t.received_ns));
    }

    /// One `/histograms` snapshot (the one with the most values per key is
    /// kept).
    pub fn snapshot(&mut self, h: &ros::Histogram) {
        let key = format!("{}.{}", h.source, h.metric);
        if self.snapshots.get(&key).is_some_and(|s| s.count > h.count) {
            return;
        }
        let ns = |us: f64| (us * 1e3).round().max(0.0) as u64;
        let stats = LatencyStats {
            count: h.count,
            min_ns: ns(h.min_us),
            p50_ns: ns(h.p50_us),
            p90_ns: ns(h.p90_us),
            p99_ns: ns(h.p99_us),
            p999_ns: ns(h.p999_us),
            p9999_ns: ns(h.p9999_us),
            max_ns: ns(h.max_us),
            mean_ns: h.mean_us * 1e3,
        };
        self.snapshots.insert(
            key,
            Snapshot {
                count: h.count,
                stats,
                hdr: h.hdr_v2.clone(),
            },
        );
    }

    /// Snapshots seen.
    pub fn snapshot_count(&self) -> usize {
        self.snapshots.len()
    }

    /// The rows of the run: a loop snapshot if there is one and
    /// `prefer_snapshots`, else the per-tick histogram, for every metric
    /// that has values. `curves`: also compute the percentile curves.
    pub fn rows(&self, prefer_snapshots: bool, curves: bool) -> Vec<LatencyRow> {
        let per_tick: [&LatencyHistogram; 7] = [
            &self.lateness,
            &self.period,
            &self.plant_compute,
            &self.round_trip,
            &self.receive,
            &self.controller_compute,
            &self.controller_period,
        ];
        let mut rows: BTreeMap<String, LatencyRow> = BTreeMap::new();
        for h in per_tick.iter().filter(|h| !h.is_empty()) {
            rows.insert(
                h.name().to_string(),
                LatencyRow {
                    key: h.name().to_string(),
                    source: LatencySource::PerTick,
                    stats: h.stats(),
                    curve: if curves {
                        curve(h.histogram())
                    } else {
                        Vec::new()
                    },
                },
            );
        }
        if prefer_snapshots {
            for (key, s) in &self.snapshots {
                if s.count == 0 {
                    continue;
                }
                let decoded = reader::hdr_v2_is_safe(&s.hdr)
                    .then(|| hist::decode_v2(&s.hdr).ok())
                    .flatten()
                    .filter(|h| !h.is_empty());
                let stats = decoded.as_ref().map_or(s.stats, LatencyStats::of);
                rows.insert(
                    key.clone(),
                    LatencyRow {
                        key: key.clone(),
                        source: LatencySource::LoopHistogram,
                        stats,
                        curve: match (&decoded, curves) {
                            (Some(h), true) => curve(h),
                            _ => Vec::new(),
                        },
                    },
                );
            }
        }
        let mut out: Vec<LatencyRow> = Vec::with_capacity(rows.len());
        for k in METRIC_ORDER {
            if let Some(r) = rows.remove(k) {
                out.push(r);
            }
        }
        out.extend(rows.into_values());
        out
    }
}

/// HdrHistogram's percentile curve: (quantile, value µs), 5 steps per
/// halving of 1 − q.
fn curve(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    if h.is_empty() {
        return Vec::new();
    }
    h.iter_quantiles(5)
        .map(|v| (v.quantile_iterated_to(), v.value_iterated_to() as f64 / 1e3))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshot_wins_over_per_tick_unless_windowed() {
        let mut c = TimingCollector::new();
        for k in 1..=100u64 {
            c.plant(&ros::PlantTiming {
                seq: k,
                woken_ns: k * 1_000_000 + 10_000,
                lateness_ns: 10_000,
                compute_ns: -5,
                round_trip_ns: if k == 3 { -1 } else { 20_000 },
                ..Default::default()
            });
        }
        let mut h = hist::empty_histogram();
        h.record(50_000).unwrap();
        c.snapshot(&ros::Histogram {
            source: "plant".into(),
            metric: "wakeup_lateness".into(),
            count: 1,
            hdr_v2: hist::encode_v2(&h),
            ..Default::default()
        });
        c.snapshot(&ros::Histogram {
            source: "plant".into(),
            metric: "custom_thing".into(),
            count: 2,
            p50_us: 7.0,
            hdr_v2: b"junk".to_vec(),
            ..Default::default()
        });
        let rows = c.rows(true, true);
        let keys: Vec<&str> = rows.iter().map(|r| r.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "plant.wakeup_lateness",
                "plant.period",
                "plant.plant_compute",
                "plant.round_trip",
                "plant.custom_thing"
            ]
        );
        assert_eq!(rows[0].source, LatencySource::LoopHistogram);
        assert!((rows[0].stats.p50_ns as f64 - 50_000.0).abs() < 50.0);
        assert!(!rows[0].curve.is_empty());
        assert!((rows[1].stats.p50_ns as f64 - 1e6).abs() < 1e3, "period");
        assert_eq!(rows[3].stats.count, 99, "−1 round trips are not values");
        assert_eq!(
            rows[4].stats.p50_ns, 7_000,
            "undecodable: the message's fields"
        );
        let windowed = c.rows(false, false);
        assert_eq!(windowed[0].source, LatencySource::PerTick);
        assert_eq!(windowed.len(), 4);
    }
}
