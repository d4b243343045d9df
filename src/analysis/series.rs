//! Bounded-memory time series for the plots.
//!
//! A one-hour 1 kHz run has 3.6 M samples per signal; a plot shows at most
//! a couple of thousand x positions. [`Series`] keeps buckets of
//! consecutive ticks (min, max, sum, count); when it holds `cap` buckets it
//! merges neighbours pairwise and doubles the bucket width, so memory stays
//! O(cap) whatever the length and the min/max envelope keeps every spike
//! (a 3 ms lateness outlier survives any amount of decimation).
//! [`PathSeries`] keeps every `stride`-th point of a 3-D path the same way.

/// One bucket of consecutive ticks.
#[derive(Clone, Copy, Debug)]
struct Bucket {
    idx: u64,
    t: f64,
    min: f64,
    max: f64,
    sum: f64,
    n: u32,
}

impl Bucket {
    fn merge(&mut self, o: &Bucket) {
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        self.sum += o.sum;
        self.n += o.n;
    }
}

/// A decimated signal: per bucket of ticks its time, min, max and mean.
#[derive(Clone, Debug)]
pub struct Series {
    cap: usize,
    stride: u64,
    origin: Option<u64>,
    buckets: Vec<Bucket>,
}

impl Series {
    /// At most `cap` buckets (≥ 2).
    pub fn new(cap: usize) -> Self {
        Self {
            cap: cap.max(2),
            stride: 1,
            origin: None,
            buckets: Vec::new(),
        }
    }

    /// Adds the value `v` of tick `tick` at time `t` [s]. Non-finite values
    /// are ignored. Ticks should come in ascending order (an older tick is
    /// merged into its bucket if that still exists, else dropped).
    pub fn push(&mut self, tick: u64, t: f64, v: f64) {
        if !v.is_finite() {
            return;
        }
        let origin = *self.origin.get_or_insert(tick);
        let Some(rel) = tick.checked_sub(origin) else {
            return;
        };
        let mut idx = rel / self.stride;
        while idx >= self.cap as u64 * 64 {
            // A far jump: widen until it fits (bounded by 64 doublings).
            self.compact();
            idx = rel / self.stride;
        }
        let b = Bucket {
            idx,
            t,
            min: v,
            max: v,
            sum: v,
            n: 1,
        };
        match self.buckets.last_mut() {
            Some(last) if last.idx == idx => last.merge(&b),
            Some(last) if last.idx > idx => {
                if let Ok(i) = self.buckets.binary_search_by_key(&idx, |b| b.idx) {
                    self.buckets[i].merge(&b);
                }
            }
            _ => {
                self.buckets.push(b);
                if self.buckets.len() > self.cap {
                    self.compact();
                }
            }
        }
    }

    fn compact(&mut self) {
        self.stride = self.stride.saturating_mul(2);
        let mut out: Vec<Bucket> = Vec::with_capacity(self.cap + 1);
        for b in &self.buckets {
            let j = b.idx / 2;
            match out.last_mut() {
                Some(last) if last.idx == j => last.merge(b),
                _ => out.push(Bucket { idx: j, ..*b }),
            }
        }
        self.buckets = out;
    }

    pub fn is_empty(&self) -> bool {
        self.buckets.is_empty()
    }

    pub fn len(&self) -> usize {
        self.buckets.len()
    }

    /// (time of the bucket's first sample, mean) per bucket.
    pub fn mean_points(&self) -> Vec<(f64, f64)> {
        self.buckets
            .iter()
            .map(|b| (b.t, b.sum / b.n as f64))
            .collect()
    }

    /// The min/max envelope as one polyline: (t, min), (t, max) per bucket
    /// (a single sample gives one point).
    pub fn envelope_points(&self) -> Vec<(f64, f64)> {
        let mut v = Vec::with_capacity(self.buckets.len() * 2);
        for b in &self.buckets {
            v.push((b.t, b.min));
            if b.max != b.min {
                v.push((b.t, b.max));
            }
        }
        v
    }

    /// (time of the bucket's first sample, min, max) per bucket.
    pub fn ranges(&self) -> Vec<(f64, f64, f64)> {
        self.buckets.iter().map(|b| (b.t, b.min, b.max)).collect()
    }

    /// (first time, last time) of the samples.
    pub fn time_range(&self) -> Option<(f64, f64)> {
        Some((self.buckets.first()?.t, self.buckets.last()?.t))
    }

    /// The same signal with every value multiplied by `k` (a change of
    /// unit; `k` > 0 keeps min below max).
    pub fn scaled(&self, k: f64) -> Series {
        let mut out = self.clone();
        for b in &mut out.buckets {
            b.min *= k;
            b.max *= k;
            b.sum *= k;
            if k < 0.0 {
                std::mem::swap(&mut b.min, &mut b.max);
            }
        }
        out
    }

    /// (min, max) of all values.
    pub fn value_range(&self) -> Option<(f64, f64)> {
        let mut it = self.buckets.iter();
        let f = it.next()?;
        Some(it.fold((f.min, f.max), |(lo, hi), b| (lo.min(b.min), hi.max(b.max))))
    }
}

/// A decimated 3-D path with a reference: every `stride`-th tick's pair of
/// points, at most `cap` of them.
#[derive(Clone, Debug)]
pub struct PathSeries {
    cap: usize,
    stride: u64,
    origin: Option<u64>,
    /// (tick, reference, actual).
    pub points: Vec<(u64, [f64; 3], [f64; 3])>,
}

impl PathSeries {
    pub fn new(cap: usize) -> Self {
        Self {
            cap: cap.max(2),
            stride: 1,
            origin: None,
            points: Vec::new(),
        }
    }

    pub fn push(&mut self, tick: u64, reference: [f64; 3], actual: [f64; 3]) {
        if !reference.iter().chain(&actual).all(|v| v.is_finite()) {
            return;
        }
        let origin = *self.origin.get_or_insert(tick);
        let Some(rel) = tick.checked_sub(origin) else {
            return;
        };
        if rel % self.stride != 0 {
            return;
        }
        self.points.push((tick, reference, actual));
        if self.points.len() >= self.cap {
            self.stride = self.stride.saturating_mul(2);
            let s = self.stride;
            self.points
                .retain(|(t, _, _)| (t - origin).is_multiple_of(s));
        }
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_stays_bounded_and_keeps_the_spike() {
        let mut s = Series::new(100);
        for k in 0..1_000_000u64 {
            let v = if k == 777_777 { 50.0 } else { (k % 10) as f64 };
            s.push(k, k as f64 * 1e-3, v);
        }
        assert!(s.len() <= 100 && s.len() >= 50, "{}", s.len());
        assert_eq!(s.value_range(), Some((0.0, 50.0)));
        let (t0, t1) = s.time_range().unwrap();
        assert_eq!(t0, 0.0);
        assert!(t1 > 990.0);
        let means = s.mean_points();
        assert!(
            means.iter().all(|&(_, m)| (4.0..4.6).contains(&m)),
            "{means:?}"
        );
        assert!(s.envelope_points().iter().any(|&(_, v)| v == 50.0));
        // Far jumps and old ticks neither panic nor grow the series.
        s.push(u64::MAX, 1.0, 1.0);
        s.push(0, 0.0, 1.0);
        s.push(5, 0.0, f64::NAN);
        assert!(s.len() <= 100);
    }

    #[test]
    fn path_is_decimated_evenly() {
        let mut p = PathSeries::new(64);
        for k in 0..10_000u64 {
            p.push(k, [k as f64, 0.0, 0.0], [0.0; 3]);
        }
        assert!(p.points.len() < 64 && p.points.len() > 30);
        let d: Vec<u64> = p.points.windows(2).map(|w| w[1].0 - w[0].0).collect();
        assert!(d.windows(2).all(|w| w[0] == w[1]));
    }
}
