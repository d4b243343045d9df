//! Sequence checks of the record streams: gaps (drops), duplicates and
//! sender restarts are counted, never silent.

use super::stats::StreamStats;

/// The sequence check of one record stream: every record carries its
/// sender's sequence number and epoch (a new epoch: the sender restarted).
#[derive(Debug, Default)]
pub(super) struct SeqCheck {
    pub(super) epoch: Option<u64>,
    next: u64,
    /// The sender's stream reached sequence number `u64::MAX`: nothing
    /// after it in this epoch is new.
    exhausted: bool,
    pub(super) stats: StreamStats,
    /// The first sender's numbering starts where we joined (attach).
    pub(super) joined_mid_run: bool,
}

impl SeqCheck {
    /// Account for `seq` from the sender `epoch`; returns the number of
    /// records missing before it, or None if it is a duplicate/old.
    pub(super) fn check(&mut self, epoch: u64, seq: u64) -> Option<u64> {
        if self.epoch != Some(epoch) {
            if self.epoch.is_some() {
                self.stats.restarts += 1;
            }
            // Every sender numbers from 0: records missing at its start are
            // drops too (unless we joined the first sender mid-run).
            self.next = if self.epoch.is_none() && self.joined_mid_run {
                seq
            } else {
                0
            };
            self.epoch = Some(epoch);
            self.exhausted = false;
        }
        if self.exhausted || seq < self.next {
            self.stats.out_of_order += 1;
            return None;
        }
        // `seq` comes from shared memory: a record claiming u64::MAX is
        // taken (its gap counted, saturating), and the stream then treats
        // everything after it in this epoch as old (out of order) rather
        // than wrapping to 0 (a panic in debug builds).
        let gap = seq - self.next;
        self.stats.dropped = self.stats.dropped.saturating_add(gap);
        self.stats.records = self.stats.records.saturating_add(1);
        match seq.checked_add(1) {
            Some(n) => self.next = n,
            None => self.exhausted = true,
        }
        Some(gap)
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_drops_and_repeats_are_out_of_order() {
        let mut c = SeqCheck::default();
        assert_eq!(c.check(7, 0), Some(0));
        assert_eq!(c.check(7, 1), Some(0));
        // 2, 3 and 4 never came
        assert_eq!(c.check(7, 5), Some(3));
        // a repeat and an old one are ignored
        assert_eq!(c.check(7, 5), None);
        assert_eq!(c.check(7, 2), None);
        assert_eq!(c.check(7, 6), Some(0));
        assert_eq!(
            c.stats,
            StreamStats {
                records: 4,
                dropped: 3,
                out_of_order: 2,
                restarts: 0,
            }
        );
    }

    /// Issue 23 item 8: sequence numbers from shared memory at their
    /// extremes: no overflow (a debug panic before), saturated counts.
    #[test]
    fn extreme_sequence_numbers_saturate() {
        let mut c = SeqCheck::default();
        assert_eq!(c.check(1, u64::MAX), Some(u64::MAX));
        // after the last possible number everything is old
        assert_eq!(c.check(1, u64::MAX), None);
        assert_eq!(c.check(1, 0), None);
        // a second huge gap in a new epoch: the drop count saturates
        assert_eq!(c.check(2, u64::MAX), Some(u64::MAX));
        assert_eq!(c.stats.dropped, u64::MAX);
        assert_eq!(c.stats.records, 2);
        assert_eq!(c.stats.out_of_order, 2);
    }

    #[test]
    fn a_first_sender_starts_at_zero_and_a_restarted_one_numbers_anew() {
        let mut c = SeqCheck::default();
        // records missing at the first sender's start are drops too
        assert_eq!(c.check(1, 2), Some(2));
        assert_eq!(c.stats.restarts, 0);
        // a new epoch: the sender restarted and numbers from 0 again
        assert_eq!(c.check(2, 0), Some(0));
        assert_eq!(c.check(2, 1), Some(0));
        assert_eq!(c.stats.restarts, 1);
        // a restart that lost its first records
        assert_eq!(c.check(3, 4), Some(4));
        assert_eq!(c.stats.restarts, 2);
        assert_eq!(c.epoch, Some(3));
        assert_eq!((c.stats.records, c.stats.dropped), (4, 6));
    }

    #[test]
    fn joining_mid_run_counts_from_the_first_record_seen() {
        let mut c = SeqCheck {
            joined_mid_run: true,
            ..SeqCheck::default()
        };
        assert_eq!(c.check(9, 1_000), Some(0));
        assert_eq!(c.check(9, 1_002), Some(1));
        // only the first sender was joined mid-run: a restarted one owes
        // its records from 0
        assert_eq!(c.check(10, 3), Some(3));
        assert_eq!(
            c.stats,
            StreamStats {
                records: 3,
                dropped: 4,
                out_of_order: 0,
                restarts: 1,
            }
        );
    }
}
