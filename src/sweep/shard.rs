//! Disjoint slices of a study: `--shard I/N` runs the cases whose index
//! is `I` modulo `N` (round robin, so that the slow corner of a grid is
//! spread over every shard). The contract is the one of a Slurm job
//! array (`$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`), a Kubernetes
//! Indexed Job (`$JOB_COMPLETION_INDEX/<completions>`) and a set of Ray
//! tasks: N workers, each told only its index and the count, share one
//! output directory; a case's files are written by its shard alone.

use std::fmt;
use std::str::FromStr;

/// Shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole study.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// True when case `case` belongs to this shard.
    pub fn contains(&self, case: usize) -> bool {
        case % self.count == self.index
    }

    /// The `k`-th case of this shard (may be past the study's end).
    pub fn nth(&self, k: usize) -> Option<usize> {
        k.checked_mul(self.count)?.checked_add(self.index)
    }

    /// Number of this shard's cases in a study of `len`.
    pub fn len_of(&self, len: usize) -> usize {
        if self.index >= len {
            0
        } else {
            (len - self.index).div_ceil(self.count)
        }
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
        let parse = |x: &str, what: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: {what} `{x}` is not a whole number"))
        };
        let (index, count) = (parse(i, "I")?, parse(n, "N")?);
        if count == 0 || index >= count {
            return Err(format!("`{s}`: need 0 ≤ I < N"));
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_cases() {
        for n in 1..6 {
            for len in 0..20 {
                let mut seen = vec![0; len];
                for i in 0..n {
                    let s = Shard { index: i, count: n };
                    let mine: Vec<usize> =
                        (0..).map_while(|k| s.nth(k).filter(|&c| c < len)).collect();
                    assert_eq!(mine.len(), s.len_of(len));
                    for c in mine {
                        assert!(s.contains(c));
                        seen[c] += 1;
                    }
                }
                assert!(seen.iter().all(|&k| k == 1), "{n} {len}");
            }
        }
    }

    #[test]
    fn shards_parse() {
        assert_eq!("2/4".parse(), Ok(Shard { index: 2, count: 4 }));
        assert!("4/4".parse::<Shard>().unwrap_err().contains("0 ≤ I < N"));
        assert!("0/0".parse::<Shard>().is_err());
        assert!("1".parse::<Shard>().unwrap_err().contains("I/N"));
        assert!("a/2".parse::<Shard>().unwrap_err().contains("`a`"));
        assert_eq!(Shard { index: 1, count: 3 }.to_string(), "1/3");
    }
}
