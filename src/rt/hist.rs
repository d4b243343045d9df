//! Latency histograms for the real-time loops (HdrHistogram).
//!
//! A [`LatencyHistogram`] is preallocated for 1 ns … 1 s at 3 significant
//! digits (≈ 0.1 % value resolution over the whole range, ~180 kB of
//! counts), so [`LatencyHistogram::record`] never allocates: values outside
//! the range are clamped to it (and counted in
//! [`LatencyHistogram::clamped`]) instead of resizing the histogram.
//!
//! Off the hot path: [`LatencyStats`] (count, min, p50 … p99.99, max),
//! the table printed at the end of a run ([`format_table`]), the
//! HdrHistogram percentile-distribution text (`.hgrm`, the format of
//! `Histogram.outputPercentileDistribution` that HdrHistogram's plotter
//! reads, [`LatencyHistogram::write_hgrm`]) and the compact V2 encoding
//! that travels to the recorder ([`encode_v2`] / [`decode_v2`]).

use std::io::{self, Write};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use serde::Serialize;

/// Lowest recordable value [ns].
pub const HIST_MIN_NS: u64 = 1;
/// Highest recordable value [ns] (1 s).
pub const HIST_MAX_NS: u64 = 1_000_000_000;
/// Significant decimal digits kept.
pub const HIST_SIGFIG: u8 = 3;

/// A preallocated latency histogram with a metric name.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    name: &'static str,
    h: Histogram<u64>,
    clamped: u64,
}

impl LatencyHistogram {
    /// An empty histogram for `name` (e.g. `"wakeup_lateness"`), 1 ns … 1 s,
    /// 3 significant digits. Allocates once, here.
    pub fn new(name: &'static str) -> Self {
        Self {
            name,
            h: empty_histogram(),
            clamped: 0,
        }
    }

    /// The metric name.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Record one value in ns. Never allocates: values below 1 ns or above
    /// 1 s are clamped to the range and counted in [`Self::clamped`].
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let v = ns.clamp(HIST_MIN_NS, HIST_MAX_NS);
        if v != ns && ns != 0 {
            self.clamped += 1;
        }
        self.h.saturating_record(v);
    }

    /// Values that were outside 1 ns … 1 s (0 ns is recorded as 1 ns and
    /// not counted here: a zero latency is below the clock's resolution).
    pub fn clamped(&self) -> u64 {
        self.clamped
    }

    /// Number of recorded values.
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// The underlying HdrHistogram.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.h
    }

    /// Forget all values (keeps the allocation).
    pub fn reset(&mut self) {
        self.h.reset();
        self.clamped = 0;
    }

    /// Summary statistics.
    pub fn stats(&self) -> LatencyStats {
        LatencyStats::of(&self.h)
    }

    /// Writes the HdrHistogram percentile distribution in µs (see
    /// [`write_hgrm`]).
    pub fn write_hgrm<W: Write>(&self, w: &mut W) -> io::Result<()> {
        write_hgrm(&self.h, w)
    }
}

/// An empty histogram with the loop's bounds (1 ns … 1 s, 3 digits).
pub fn empty_histogram() -> Histogram<u64> {
    // The bounds are constants that satisfy HdrHistogram's preconditions
    // (low ≥ 1, high ≥ 2·low, sigfig ≤ 5), so this cannot fail.
    Histogram::new_with_bounds(HIST_MIN_NS, HIST_MAX_NS, HIST_SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// Percentiles of one histogram, in ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LatencyStats {
    pub count: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub p9999_ns: u64,
    pub max_ns: u64,
    pub mean_ns: f64,
}

impl LatencyStats {
    /// The statistics of `h` (all zero when it is empty).
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            count: h.len(),
            min_ns: h.min(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            p9999_ns: h.value_at_quantile(0.9999),
            max_ns: h.max(),
            mean_ns: h.mean(),
        }
    }

    /// (label, value in ns) of the columns of the end-of-run table.
    pub fn columns(&self) -> [(&'static str, u64); 7] {
        [
            ("min", self.min_ns),
            ("p50", self.p50_ns),
            ("p90", self.p90_ns),
            ("p99", self.p99_ns),
            ("p99.9", self.p999_ns),
            ("p99.99", self.p9999_ns),
            ("max", self.max_ns),
        ]
    }
}

/// The end-of-run table: one row per metric with count, min, p50, p90, p99,
/// p99.9, p99.99 and max in µs.
pub fn format_table<'a>(
    title: &str,
    rows: impl IntoIterator<Item = (&'a str, LatencyStats)>,
) -> String {
    use std::fmt::Write as _;
    let rows: Vec<(&str, LatencyStats)> = rows.into_iter().collect();
    let width = rows.iter().map(|(n, _)| n.len()).max().unwrap_or(6).max(6);
    let mut out = String::new();
    let _ = write!(out, "{title} [µs]\n{:<width$} {:>9}", "metric", "count");
    for (label, _) in LatencyStats::default().columns() {
        let _ = write!(out, " {label:>9}");
    }
    out.push('\n');
    for (name, s) in rows {
        let _ = write!(out, "{name:<width$} {:>9}", s.count);
        for (_, v) in s.columns() {
            let _ = write!(out, " {:>9.2}", v as f64 / 1e3);
        }
        out.push('\n');
    }
    out
}

/// HdrHistogram's percentile-distribution text (what
/// `Histogram.outputPercentileDistribution(out, 5, 1000.0)` prints in the
/// Java reference implementation and what the HdrHistogram plotter
/// reads): values in µs, 5 percentile ticks per half distance, followed by
/// the mean / max / bucket footer.
pub fn write_hgrm<W: Write>(h: &Histogram<u64>, w: &mut W) -> io::Result<()> {
    const SCALE: f64 = 1e3; // ns → µs
    let p = h.sigfig() as usize;
    writeln!(
        w,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            let q = v.quantile_iterated_to();
            let value = v.value_iterated_to() as f64 / SCALE;
            total += v.count_since_last_iteration();
            if q < 1.0 {
                writeln!(
                    w,
                    "{value:>12.p$} {q:>2.12} {total:>10} {:>14.2}",
                    1.0 / (1.0 - q)
                )?;
            } else {
                writeln!(w, "{value:>12.p$} {q:>2.12} {total:>10}")?;
            }
        }
    }
    let sub_buckets = (2 * 10u64.pow(p as u32)).next_power_of_two();
    writeln!(
        w,
        "#[Mean    = {:>12.p$}, StdDeviation   = {:>12.p$}]",
        if h.is_empty() { 0.0 } else { h.mean() / SCALE },
        if h.is_empty() { 0.0 } else { h.stdev() / SCALE },
    )?;
    writeln!(
        w,
        "#[Max     = {:>12.p$}, Total count    = {:>12}]",
        h.max() as f64 / SCALE,
        h.len()
    )?;
    writeln!(
        w,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        sub_buckets
    )
}

/// A histogram could not be decoded.
#[derive(Debug, thiserror::Error)]
#[error("invalid HdrHistogram V2 encoding: {0}")]
pub struct DecodeError(String);

/// HdrHistogram's V2 binary encoding (uncompressed; the MCAP chunk is
/// compressed anyway).
pub fn encode_v2(h: &Histogram<u64>) -> Vec<u8> {
    let mut out = Vec::new();
    // Serializing into a Vec cannot fail for a histogram with u64 counts.
    let _ = V2Serializer::new().serialize(h, &mut out);
    out
}

/// Decodes [`encode_v2`]'s bytes.
pub fn decode_v2(bytes: &[u8]) -> Result<Histogram<u64>, DecodeError> {
    Deserializer::new()
        .deserialize(&mut &bytes[..])
        .map_err(|e| DecodeError(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled() -> LatencyHistogram {
        let mut h = LatencyHistogram::new("test");
        for v in 1..=10_000u64 {
            h.record(v * 1_000); // 1 µs … 10 ms
        }
        h
    }

    #[test]
    fn percentiles_within_three_digits() {
        let s = filled().stats();
        assert_eq!(s.count, 10_000);
        assert_eq!(s.min_ns, 1_000);
        for (got, want) in [
            (s.p50_ns, 5_000_000.0),
            (s.p90_ns, 9_000_000.0),
            (s.p99_ns, 9_900_000.0),
            (s.p999_ns, 9_990_000.0),
            (s.max_ns, 10_000_000.0),
        ] {
            assert!((got as f64 - want).abs() / want < 1e-3, "{got} vs {want}");
        }
    }

    #[test]
    fn out_of_range_values_are_clamped_and_counted() {
        let mut h = LatencyHistogram::new("x");
        h.record(0);
        h.record(5_000_000_000);
        assert_eq!(h.len(), 2);
        assert_eq!(h.clamped(), 1);
        assert_eq!(h.stats().min_ns, 1);
        let max = h.stats().max_ns as f64;
        assert!((max - HIST_MAX_NS as f64).abs() / (HIST_MAX_NS as f64) < 1e-3);
    }

    #[test]
    fn hgrm_has_the_reference_layout() {
        let mut out = Vec::new();
        filled().write_hgrm(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].contains("Value") && lines[0].contains("1/(1-Percentile)"));
        assert_eq!(lines[1], "");
        // First data row: the minimum (1 µs) at percentile 0.
        let first: Vec<&str> = lines[2].split_whitespace().collect();
        assert_eq!(first[0], "1.000");
        assert_eq!(first[1].parse::<f64>().unwrap(), 0.0);
        // Percentiles rise monotonically to 1 with the total count.
        let rows: Vec<Vec<&str>> = lines[2..]
            .iter()
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        let last = rows.last().unwrap();
        assert_eq!(last.len(), 3);
        assert_eq!(last[1].parse::<f64>().unwrap(), 1.0);
        assert_eq!(last[2], "10000");
        let qs: Vec<f64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
        assert!(qs.windows(2).all(|w| w[0] <= w[1]));
        let max_line = lines.iter().find(|l| l.starts_with("#[Max")).unwrap();
        let max: f64 = max_line
            .split(['=', ','])
            .nth(1)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        assert!((max - 10_000.0).abs() < 10.0, "{max_line}");
        assert!(text.contains("Total count    =        10000]"));
        assert!(text.contains("SubBuckets     =         2048]"));
    }

    #[test]
    fn v2_round_trip() {
        let h = filled();
        let back = decode_v2(&encode_v2(h.histogram())).unwrap();
        assert_eq!(&back, h.histogram());
        assert!(decode_v2(b"not a histogram").is_err());
    }

    #[test]
    fn table_lists_every_metric() {
        let t = format_table(
            "plant",
            [
                ("lateness", filled().stats()),
                ("compute", LatencyStats::default()),
            ],
        );
        assert!(t.contains("lateness") && t.contains("compute") && t.contains("p99.99"));
        assert!(t.contains(" 5001.22 "), "{t}");
    }
}
