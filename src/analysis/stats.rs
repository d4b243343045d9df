//! Small streaming accumulators: RMS / max / final per component, streaks,
//! per-topic sequence checks.

/// RMS, max |·|, time of the max and final value of `n` signals, summed in
/// arrival order (the same order and formula as the plant's own
/// `TrackingStats`, so the numbers agree bit for bit).
#[derive(Clone, Debug, Default)]
pub struct ErrorStats {
    pub samples: u64,
    pub sum_sq: Vec<f64>,
    pub max_abs: Vec<f64>,
    pub max_time_s: Vec<f64>,
    pub last: Vec<f64>,
}

impl ErrorStats {
    pub fn new(n: usize) -> Self {
        Self {
            samples: 0,
            sum_sq: vec![0.0; n],
            max_abs: vec![0.0; n],
            max_time_s: vec![0.0; n],
            last: vec![0.0; n],
        }
    }

    pub fn dim(&self) -> usize {
        self.sum_sq.len()
    }

    /// One sample of every component at time `t` [s].
    pub fn add(&mut self, t: f64, e: impl IntoIterator<Item = f64>) {
        self.samples += 1;
        for (i, e) in e.into_iter().enumerate().take(self.sum_sq.len()) {
            self.sum_sq[i] += e * e;
            // `max` as the plant computes it (NaN-ignoring), the time when it grew.
            let m = self.max_abs[i].max(e.abs());
            if m > self.max_abs[i] {
                self.max_time_s[i] = t;
            }
            self.max_abs[i] = m;
            self.last[i] = e;
        }
    }

    /// `sqrt(Σe² / samples)` per component (0 without samples).
    pub fn rms(&self) -> Vec<f64> {
        let k = self.samples.max(1) as f64;
        self.sum_sq.iter().map(|s| (s / k).sqrt()).collect()
    }
}

/// Count and longest run of consecutive flagged ticks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Streak {
    pub count: u64,
    pub longest: u64,
    current: u64,
    last_tick: Option<u64>,
}

impl Streak {
    /// Tick `tick` is flagged or not. A gap in the ticks ends a run.
    pub fn add(&mut self, tick: u64, flagged: bool) {
        if self
            .last_tick
            .is_some_and(|l| l.checked_add(1) != Some(tick))
        {
            self.current = 0;
        }
        self.last_tick = Some(tick);
        if flagged {
            self.count += 1;
            self.current += 1;
            self.longest = self.longest.max(self.current);
        } else {
            self.current = 0;
        }
    }
}

/// Sequence-number check of one topic: records missing (gaps) and records
/// that went backwards (a restarted sender or a reordered log).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeqCheck {
    pub messages: u64,
    pub missing: u64,
    pub backwards: u64,
    next: Option<u64>,
}

impl SeqCheck {
    pub fn add(&mut self, seq: u64) {
        self.messages += 1;
        if let Some(n) = self.next {
            if seq > n {
                // Saturating: damaged files can hold any sequence numbers.
                self.missing = self.missing.saturating_add(seq - n);
            } else if seq < n {
                self.backwards += 1;
            }
        }
        self.next = Some(seq.saturating_add(1));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_stats_rms_max_final() {
        let mut s = ErrorStats::new(2);
        s.add(0.0, [1.0, -2.0]);
        s.add(1.0, [-3.0, 0.0]);
        s.add(2.0, [1.0, 1.0]);
        assert_eq!(s.rms(), vec![(11.0f64 / 3.0).sqrt(), (5.0f64 / 3.0).sqrt()]);
        assert_eq!(s.max_abs, vec![3.0, 2.0]);
        assert_eq!(s.max_time_s, vec![1.0, 0.0]);
        assert_eq!(s.last, vec![1.0, 1.0]);
        assert_eq!(ErrorStats::new(1).rms(), vec![0.0]);
    }

    #[test]
    fn streaks_break_on_gaps() {
        let mut s = Streak::default();
        for (k, f) in [
            (1, true),
            (2, true),
            (3, false),
            (4, true),
            (5, true),
            (6, true),
            (8, true),
        ] {
            s.add(k, f);
        }
        assert_eq!((s.count, s.longest), (6, 3));
    }

    #[test]
    fn seq_gaps_and_restarts() {
        let mut s = SeqCheck::default();
        for q in [0, 1, 2, 5, 6, 0, 1] {
            s.add(q);
        }
        assert_eq!((s.messages, s.missing, s.backwards), (7, 2, 1));
    }
}
