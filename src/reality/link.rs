//! The link between plant and controller, one direction at a time: a delay
//! in whole ticks (fixed, or drawn uniformly within bounds per packet) and
//! the loss of packets, independent (Bernoulli) or in bursts
//! (Gilbert–Elliott, in Gilbert's form: a good state that loses nothing
//! and a bad state that loses everything).
//!
//! Gilbert–Elliott from the two numbers a user knows, the long-run loss
//! rate `p` and the mean burst length `b` (ticks): leaving the bad state
//! has probability `r = 1/b` per tick (bursts are geometric with mean
//! `1/r`), entering it `s = p r / (1 − p)`, so that the stationary share of
//! the bad state `s / (s + r)` is `p`. Bernoulli loss is the special case
//! `b = 1/(1 − p)`.
//!
//! [`DelayLine`] carries any `Copy` packet (a state, a command) through the
//! delay; nothing allocates after [`DelayLine::new`].

use super::rng::Rng;

/// How packets are lost in one direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Loss {
    None,
    /// Each packet lost with probability `p`, independently.
    Bernoulli {
        p: f64,
    },
    /// Bursty loss: long-run rate `p` (< 1), mean burst length `mean_burst`
    /// (≥ 1) ticks.
    GilbertElliott {
        p: f64,
        mean_burst: f64,
    },
}

impl Loss {
    /// The long-run loss rate.
    pub fn rate(&self) -> f64 {
        match *self {
            Loss::None => 0.0,
            Loss::Bernoulli { p } | Loss::GilbertElliott { p, .. } => p,
        }
    }

    /// The mean length of a run of lost packets (1/(1 − p) for Bernoulli);
    /// infinite when every packet is lost, 0 without loss.
    pub fn mean_burst(&self) -> f64 {
        match *self {
            Loss::None => 0.0,
            Loss::Bernoulli { p } => 1.0 / (1.0 - p),
            Loss::GilbertElliott { mean_burst, .. } => mean_burst,
        }
    }

    /// Checks the numbers; the error names the offending key (`loss` or
    /// `mean_burst`).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let p = self.rate();
        if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
            return Err(("loss", format!("{p} is not a probability in [0, 1]")));
        }
        if let Loss::GilbertElliott { p, mean_burst: b } = *self {
            if !(b.is_finite() && b >= 1.0) {
                return Err(("mean_burst", format!("{b} must be a number of ticks ≥ 1")));
            }
            // entering the bad state with s = p/(b(1 − p)) ≤ 1
            if p >= 1.0 || p > b / (b + 1.0) {
                return Err((
                    "mean_burst",
                    format!(
                        "bursts of {b} ticks on average cannot lose {p} of all packets \
                         (at most b/(b + 1) = {:.4})",
                        b / (b + 1.0)
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The delay of a direction in ticks: `min..=max` drawn per packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Delay {
    pub min: u32,
    pub max: u32,
}

impl Delay {
    pub const NONE: Delay = Delay { min: 0, max: 0 };

    pub fn fixed(ticks: u32) -> Self {
        Self {
            min: ticks,
            max: ticks,
        }
    }
}

/// The largest delay a link direction supports [ticks].
pub const MAX_DELAY_TICKS: u32 = 1000;

/// One direction's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkDirection {
    pub delay: Delay,
    pub loss: Loss,
}

impl LinkDirection {
    pub const PERFECT: LinkDirection = LinkDirection {
        delay: Delay::NONE,
        loss: Loss::None,
    };

    pub fn is_perfect(&self) -> bool {
        *self == Self::PERFECT
    }

    /// Checks the numbers; errors: (key, message).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let d = self.delay;
        if d.min > d.max || d.max > MAX_DELAY_TICKS {
            return Err((
                "delay_ticks",
                format!(
                    "[{}, {}] must be bounds min ≤ max ≤ {MAX_DELAY_TICKS}",
                    d.min, d.max
                ),
            ));
        }
        self.loss.validate()
    }
}

/// The loss process of one direction (its state: in a burst or not).
#[derive(Clone, Copy, Debug)]
pub struct LossProcess {
    loss: Loss,
    bad: bool,
    /// Probabilities of entering and leaving the bad state.
    enter: f64,
    leave: f64,
}

impl LossProcess {
    /// Starts in the good state.
    pub fn new(loss: Loss) -> Self {
        let (enter, leave) = match loss {
            Loss::GilbertElliott { p, mean_burst } => {
                let r = 1.0 / mean_burst;
                (p * r / (1.0 - p), r)
            }
            _ => (0.0, 0.0),
        };
        Self {
            loss,
            bad: false,
            enter,
            leave,
        }
    }

    /// Whether this tick's packet is lost.
    pub fn lost(&mut self, rng: &mut Rng) -> bool {
        match self.loss {
            Loss::None => false,
            Loss::Bernoulli { p } => rng.chance(p),
            Loss::GilbertElliott { .. } => {
                let flip = if self.bad { self.leave } else { self.enter };
                if rng.chance(flip) {
                    self.bad = !self.bad;
                }
                self.bad
            }
        }
    }
}

/// What came out of a direction at one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Delivery<T> {
    /// A packet, sent `age` ticks ago.
    Packet { packet: T, age: u32 },
    /// Nothing arrives: the packet due was lost, or is still on the way.
    Nothing,
}

/// Counts of one direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// Packets handed to the link.
    pub sent: u64,
    /// Packets the link lost.
    pub lost: u64,
    /// Ticks at which nothing came out although the sender sent every
    /// tick (a loss, a longer delay, or a newer packet overtaken), i.e.
    /// the injected gaps the receiver sees.
    pub gaps: u64,
    /// Bursts of lost packets (maximal runs of consecutive losses).
    pub bursts: u64,
}

/// One direction of the link: loss, then the delay, as a ring of
/// `max + 1` slots indexed by the tick a packet comes out. Of two packets
/// that come out at the same tick the newer wins, and a packet older
/// than one already delivered is dropped (a receiver takes the newest
/// state and the newest command).
#[derive(Clone, Debug)]
pub struct DelayLine<T: Copy> {
    config: LinkDirection,
    loss: LossProcess,
    rng: Rng,
    /// Per slot: (the tick it was sent, the packet).
    slots: Vec<Option<(u64, T)>>,
    /// The tick of the newest packet delivered.
    newest: Option<u64>,
    tick: u64,
    counts: LinkCounts,
    last_lost: bool,
}

impl<T: Copy> DelayLine<T> {
    /// The direction `config` drawing from `rng`.
    pub fn new(config: LinkDirection, rng: Rng) -> Self {
        Self {
            loss: LossProcess::new(config.loss),
            rng,
            slots: vec![None; config.delay.max as usize + 1],
            config,
            newest: None,
            tick: 0,
            counts: LinkCounts::default(),
            last_lost: false,
        }
    }

    pub fn config(&self) -> &LinkDirection {
        &self.config
    }

    /// One tick: `sent` (this tick's packet, if the sender had one) goes
    /// into the link; what comes out at this tick is returned.
    /// Allocation-free.
    pub fn pass(&mut self, sent: Option<T>) -> Delivery<T> {
        let k = self.tick;
        self.tick += 1;
        let len = self.slots.len() as u64;
        if let Some(packet) = sent {
            self.counts.sent += 1;
            let lost = self.loss.lost(&mut self.rng);
            if lost {
                self.counts.lost += 1;
                self.counts.bursts += u64::from(!self.last_lost);
            } else {
                let d = self.rng_delay();
                let slot = ((k + u64::from(d)) % len) as usize;
                // a newer packet due at the same tick replaces an older one
                let replace = match self.slots[slot] {
                    Some((sent_at, _)) => sent_at < k,
                    None => true,
                };
                if replace {
                    self.slots[slot] = Some((k, packet));
                }
            }
            self.last_lost = lost;
        }
        let slot = (k % len) as usize;
        match self.slots[slot].take() {
            Some((sent_at, packet)) if self.newest.is_none_or(|n| sent_at > n) => {
                self.newest = Some(sent_at);
                Delivery::Packet {
                    packet,
                    age: (k - sent_at) as u32,
                }
            }
            _ => {
                self.counts.gaps += 1;
                Delivery::Nothing
            }
        }
    }

    fn rng_delay(&mut self) -> u32 {
        let d = self.config.delay;
        if d.min == d.max {
            d.min
        } else {
            self.rng.between(d.min, d.max)
        }
    }

    pub fn counts(&self) -> LinkCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(delay: Delay, loss: Loss, seed: u64) -> DelayLine<u64> {
        DelayLine::new(LinkDirection { delay, loss }, Rng::new(seed, 0))
    }

    #[test]
    fn a_fixed_delay_shifts_by_exactly_d_ticks() {
        let mut l = line(Delay::fixed(3), Loss::None, 1);
        for k in 0..100u64 {
            let out = l.pass(Some(k));
            if k < 3 {
                assert_eq!(out, Delivery::Nothing);
            } else {
                assert_eq!(
                    out,
                    Delivery::Packet {
                        packet: k - 3,
                        age: 3
                    }
                );
            }
        }
        assert_eq!(l.counts().gaps, 3);
        let mut direct = line(Delay::NONE, Loss::None, 1);
        assert_eq!(direct.pass(Some(9)), Delivery::Packet { packet: 9, age: 0 });
    }

    #[test]
    fn random_delays_stay_in_bounds_and_never_go_back_in_time() {
        let mut l = line(Delay { min: 1, max: 4 }, Loss::None, 3);
        let mut last = None;
        let mut ages = [0u32; 5];
        for k in 0..10_000u64 {
            if let Delivery::Packet { packet, age } = l.pass(Some(k)) {
                assert!((1..=4).contains(&age), "{age}");
                assert_eq!(packet + u64::from(age), k);
                assert!(last.is_none_or(|p| packet > p));
                last = Some(packet);
                ages[age as usize] += 1;
            }
        }
        // every delay occurs (short ones more often: a newer packet that
        // overtakes an older one drops it)
        assert!(ages[1..].iter().all(|&a| a > 100), "{ages:?}");
        assert!(l.counts().gaps > 0);
    }

    /// Loss rate and mean burst length over a long run, against their
    /// configuration (closed forms of the Gilbert model).
    fn measure(loss: Loss, n: u64, seed: u64) -> (f64, f64) {
        let mut l = line(Delay::NONE, loss, seed);
        for k in 0..n {
            l.pass(Some(k));
        }
        let c = l.counts();
        assert_eq!(c.gaps, c.lost);
        (
            c.lost as f64 / n as f64,
            c.lost as f64 / c.bursts.max(1) as f64,
        )
    }

    #[test]
    fn bernoulli_and_gilbert_elliott_match_their_rates_and_bursts() {
        let n = 1_000_000;
        let (rate, burst) = measure(Loss::Bernoulli { p: 0.01 }, n, 5);
        // σ of the rate: √(p(1−p)/n) = 1e-4
        assert!((rate - 0.01).abs() < 5e-4, "{rate}");
        assert!((burst - 1.0 / 0.99).abs() < 0.01, "{burst}");
        let ge = Loss::GilbertElliott {
            p: 0.2,
            mean_burst: 5.0,
        };
        let (rate, burst) = measure(ge, n, 6);
        // ~40 000 bursts of geometric length (σ ≈ 4.5): the mean burst to
        // ±0.1 (4 σ), the rate to ±0.006 (~4 σ of the alternating renewal
        // process)
        assert!((rate - 0.2).abs() < 6e-3, "{rate}");
        assert!((burst - 5.0).abs() < 0.1, "{burst}");
        assert_eq!(measure(Loss::None, 1000, 1), (0.0, 0.0));
        assert_eq!(measure(Loss::Bernoulli { p: 1.0 }, 1000, 1).0, 1.0);
    }

    #[test]
    fn validation_names_the_key() {
        let bad = |d: Delay, l: Loss| LinkDirection { delay: d, loss: l }.validate().err();
        assert_eq!(
            bad(Delay::NONE, Loss::Bernoulli { p: 1.5 }).unwrap().0,
            "loss"
        );
        assert_eq!(
            bad(Delay::NONE, Loss::Bernoulli { p: -0.1 }).unwrap().0,
            "loss"
        );
        assert_eq!(
            bad(Delay { min: 3, max: 2 }, Loss::None).unwrap().0,
            "delay_ticks"
        );
        let ge = |p, b| Loss::GilbertElliott { p, mean_burst: b };
        assert_eq!(bad(Delay::NONE, ge(0.1, 0.5)).unwrap().0, "mean_burst");
        assert_eq!(bad(Delay::NONE, ge(0.9, 2.0)).unwrap().0, "mean_burst");
        assert_eq!(bad(Delay::fixed(2), ge(0.5, 2.0)), None);
        assert_eq!(bad(Delay::NONE, Loss::Bernoulli { p: 1.0 }), None);
    }
}
