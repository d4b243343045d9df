//! The plant's supervisor: what a tick's command means for safety
//! ([`Supervisor::classify`], pure), the Normal/Safe state machine
//! ([`Supervisor::advance`]) and the reaction torque of safe mode
//! ([`Supervisor::reaction_torque`]).
//!
//! ```text
//!            watchdog_ticks consecutive missed | NaN/∞ | out of range
//!            | velocity limit | controller dead
//!   Normal ───────────────────────────────────────────▶ Safe{reason, since}
//!     ▲                                                   │ reaction torque,
//!     └──── resume = "auto": resume_ticks consecutive ────┘ commands ignored
//!           good commands (and no velocity violation)
//! ```
//!
//! A command is *fresh* when it answers the plant's current state (and has
//! its DOF), else *missed*; a fresh command is *good* when its torques are
//! finite and within [`OUT_OF_RANGE_FACTOR`] × the effort limits, else it
//! is *rejected*. In `Normal` a good command is applied and a missed one
//! holds the previous torque (until the watchdog fires). In `Safe` the
//! reaction of `[safety]` is applied — `damp`: `τ = −D q̇`; `hold`:
//! `g(q) − D q̇` with the plant's own model; `zero`: nothing. On the tick
//! that completes `resume_ticks` good commands the state machine returns to
//! `Normal` and that command is applied. With `resume = "never"` safe mode
//! lasts until the end of the run.
//!
//! Nothing here allocates after [`Supervisor::new`].

use nalgebra::DVector;

use super::events;
use super::{OUT_OF_RANGE_FACTOR, Reaction, Resume, SafeModeReasons, SafeReason, Safety};
use crate::ipc::{CommandCheck, CommandMsg};
use crate::model::Model;
use crate::sim::Plant;

/// The plant's safety state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafetyState {
    /// Commands are applied.
    Normal,
    /// Commands are ignored and the reaction torque is applied, since tick
    /// `since_tick`; `good` consecutive good commands have arrived (for
    /// [`Resume::Auto`]).
    Safe {
        reason: SafeReason,
        since_tick: u64,
        good: u32,
    },
}

/// What a tick's command is, for safety.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandVerdict {
    /// Fresh, finite and within [`OUT_OF_RANGE_FACTOR`] × the effort
    /// limits.
    Good,
    /// No command answering the current state (none, an older one, or one
    /// that fails the handshake: another DOF or protocol version, see
    /// [`CommandCheck`]).
    Missed,
    /// Fresh, with a NaN or infinite torque: rejected.
    NonFinite,
    /// Fresh, with a torque beyond [`OUT_OF_RANGE_FACTOR`] × a joint's
    /// effort limit: rejected.
    OutOfRange,
}

/// Everything safety needs to know about one tick, before the state
/// machine acts on it ([`Supervisor::classify`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Verdict {
    pub command: CommandVerdict,
    /// Dead-node detection reported the controller dead since the last
    /// tick ([`Supervisor::controller_died`]).
    pub controller_dead: bool,
    /// A joint is faster than its model velocity limit (only reported with
    /// `velocity_limit_trigger`).
    pub velocity_limit: bool,
}

impl Verdict {
    /// The command is good and nothing else in this tick speaks against
    /// it: it may be applied, and counts towards resuming.
    pub fn applicable(&self) -> bool {
        self.command == CommandVerdict::Good && !self.controller_dead && !self.velocity_limit
    }
}

/// What the plant applies in a tick ([`Supervisor::advance`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// The tick's (good) command.
    Apply,
    /// The previous torque (a missed command in `Normal`).
    Hold,
    /// The reaction torque ([`Supervisor::reaction_torque`]).
    React,
}

/// What the supervisor counted over the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafetyCounts {
    /// Ticks without a fresh command.
    pub missed: u64,
    /// Commands rejected for a NaN or infinity.
    pub non_finite: u64,
    /// Commands rejected for a torque beyond [`OUT_OF_RANGE_FACTOR`] × the
    /// effort limit.
    pub out_of_range: u64,
    /// Safe-mode entries, and their reasons.
    pub entries: u64,
    pub reasons: SafeModeReasons,
    /// Ticks in safe mode (reaction torque applied).
    pub safe_ticks: u64,
    /// Tick of the first entry.
    pub first_entry: Option<u64>,
    /// Deaths of the controller's process reported.
    pub controller_deaths: u64,
}

/// The plant's watchdog and safe mode (see the [module](self) docs).
pub struct Supervisor {
    watchdog_ticks: u32,
    reaction: Reaction,
    resume: Resume,
    resume_ticks: u32,
    velocity_limit_trigger: bool,
    damping: DVector<f64>,
    /// `OUT_OF_RANGE_FACTOR × effort` per joint (∞ without a limit).
    torque_bound: DVector<f64>,
    state: SafetyState,
    consecutive_missed: u32,
    dead_pending: bool,
    events: u32,
    counts: SafetyCounts,
    reaction_tau: DVector<f64>,
}

impl Supervisor {
    /// The supervisor of a plant running `model` with `safety`.
    pub fn new(safety: &Safety, model: &Model) -> Self {
        let n = model.dof();
        Self {
            watchdog_ticks: safety.watchdog_ticks,
            reaction: safety.reaction,
            resume: safety.resume,
            resume_ticks: safety.resume_ticks,
            velocity_limit_trigger: safety.velocity_limit_trigger,
            // One entry per joint (the loader guarantees it; pad rather
            // than panic on a hand-built experiment).
            damping: DVector::from_fn(n, |i, _| safety.damping.get(i).copied().unwrap_or(0.0)),
            torque_bound: DVector::from_iterator(
                n,
                model
                    .joints
                    .iter()
                    .map(|j| OUT_OF_RANGE_FACTOR * j.limits.effort),
            ),
            state: SafetyState::Normal,
            consecutive_missed: 0,
            dead_pending: false,
            events: 0,
            counts: SafetyCounts::default(),
            reaction_tau: DVector::zeros(n),
        }
    }

    /// Dead-node detection found the controller dead: the next tick enters
    /// safe mode (reason [`SafeReason::ControllerDead`]) unless already
    /// there. Real-time safe.
    pub fn controller_died(&mut self) {
        self.dead_pending = true;
    }

    /// What `command` (received for the plant's state `seq`) and the
    /// plant's current motion mean for safety. Pure: changes nothing.
    pub fn classify(&self, command: Option<&CommandMsg>, seq: u64, plant: &Plant) -> Verdict {
        let n = self.torque_bound.len();
        // Fresh, stale or refused: the one check of incoming commands,
        // the same the plant's command port makes (a refused command, which
        // the port already drops, is missed here too).
        let command = match command {
            Some(c) if CommandCheck::of(c, seq, n as u32) == CommandCheck::Fresh => {
                let tau = &c.tau[..n];
                if tau.iter().any(|v| !v.is_finite()) {
                    CommandVerdict::NonFinite
                } else if tau
                    .iter()
                    .zip(self.torque_bound.iter())
                    .any(|(t, b)| t.abs() > *b)
                {
                    CommandVerdict::OutOfRange
                } else {
                    CommandVerdict::Good
                }
            }
            _ => CommandVerdict::Missed,
        };
        Verdict {
            command,
            controller_dead: self.dead_pending,
            velocity_limit: self.velocity_limit_trigger && plant.velocity_violation().is_some(),
        }
    }

    /// Advances the state machine by tick `tick` (the number of the state
    /// the tick produces) with its `verdict`: counts, watchdog, entry,
    /// resume and the tick's [`events`] bits
    /// ([`events`](Self::events)). Returns what the plant applies.
    pub fn advance(&mut self, verdict: Verdict, tick: u64) -> Action {
        let c = &mut self.counts;
        let mut events = 0;
        let command_reason = match verdict.command {
            CommandVerdict::Missed => {
                c.missed += 1;
                self.consecutive_missed = self.consecutive_missed.saturating_add(1);
                (self.consecutive_missed >= self.watchdog_ticks).then_some(SafeReason::Watchdog)
            }
            CommandVerdict::NonFinite => {
                self.consecutive_missed = 0;
                c.non_finite += 1;
                events |= events::REJECTED_NON_FINITE;
                Some(SafeReason::NonFinite)
            }
            CommandVerdict::OutOfRange => {
                self.consecutive_missed = 0;
                c.out_of_range += 1;
                events |= events::REJECTED_OUT_OF_RANGE;
                Some(SafeReason::OutOfRange)
            }
            CommandVerdict::Good => {
                self.consecutive_missed = 0;
                None
            }
        };
        // What enters safe mode, most specific first.
        let trigger = if verdict.controller_dead {
            Some(SafeReason::ControllerDead)
        } else {
            command_reason.or(verdict.velocity_limit.then_some(SafeReason::VelocityLimit))
        };
        if verdict.controller_dead {
            self.dead_pending = false;
            c.controller_deaths += 1;
            events |= events::CONTROLLER_DEAD;
        }
        if verdict.velocity_limit {
            events |= events::VELOCITY_LIMIT;
        }
        self.state = match self.state {
            SafetyState::Normal => match trigger {
                Some(reason) => {
                    events |= events::SAFE_ENTER;
                    c.entries += 1;
                    c.reasons.bump(reason);
                    c.first_entry.get_or_insert(tick);
                    SafetyState::Safe {
                        reason,
                        since_tick: tick,
                        good: 0,
                    }
                }
                None => SafetyState::Normal,
            },
            SafetyState::Safe {
                reason,
                since_tick,
                good,
            } => {
                let good = if verdict.applicable() {
                    good.saturating_add(1)
                } else {
                    0
                };
                if self.resume == Resume::Auto && good >= self.resume_ticks {
                    events |= events::SAFE_EXIT;
                    SafetyState::Normal
                } else {
                    SafetyState::Safe {
                        reason,
                        since_tick,
                        good,
                    }
                }
            }
        };
        let action = match self.state {
            SafetyState::Safe { reason, .. } => {
                events |= reason.code() << events::REASON_SHIFT;
                c.safe_ticks += 1;
                Action::React
            }
            SafetyState::Normal if verdict.applicable() => Action::Apply,
            SafetyState::Normal => Action::Hold,
        };
        self.events = events;
        action
    }

    /// The reaction torque of safe mode for the plant's current state:
    /// `damp`: `−D q̇`, `hold`: `g(q) − D q̇` (gravity of the plant's own
    /// model), `zero`: nothing. The plant clips it to the effort limits
    /// like any command. Allocation-free.
    pub fn reaction_torque(&mut self, plant: &mut Plant) -> &[f64] {
        let out = self.reaction_tau.as_mut_slice();
        match self.reaction {
            Reaction::Zero => {
                out.fill(0.0);
                return out;
            }
            Reaction::Damp => out.fill(0.0),
            Reaction::Hold => plant.gravity_torque(out),
        }
        for ((o, d), v) in out.iter_mut().zip(self.damping.iter()).zip(plant.qd.iter()) {
            *o -= d * v;
        }
        out
    }

    /// The state machine's current state.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// In safe mode now.
    pub fn in_safe_mode(&self) -> bool {
        matches!(self.state, SafetyState::Safe { .. })
    }

    /// The [`events`] bits of the last
    /// [`advance`](Self::advance).
    pub fn events(&self) -> u32 {
        self.events
    }

    /// The counts of the run so far.
    pub fn counts(&self) -> &SafetyCounts {
        &self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{self, Data, test_models};
    use crate::sim::PlantOptions;

    /// The planar RR arm with effort limits 10 and 5 N·m.
    fn model() -> Model {
        let mut m = test_models::planar2r();
        m.joints[0].limits.effort = 10.0;
        m.joints[1].limits.effort = 5.0;
        m
    }

    fn safety(watchdog_ticks: u32, resume_ticks: u32) -> Safety {
        Safety {
            watchdog_ticks,
            reaction: Reaction::Damp,
            damping: vec![3.0, 0.5],
            resume: Resume::Auto,
            resume_ticks,
            velocity_limit_trigger: true,
        }
    }

    fn plant(m: &Model) -> Plant {
        Plant::new(m.clone(), PlantOptions::default(), &[0.4, -0.3])
    }

    /// A command answering state `seq` with torques `tau`.
    fn cmd(seq: u64, tau: [f64; 2]) -> CommandMsg {
        let mut c = CommandMsg::zeroed();
        c.protocol_version = crate::ipc::PROTOCOL_VERSION;
        c.answers_seq = seq;
        c.dof = 2;
        c.tau[..2].copy_from_slice(&tau);
        c
    }

    fn verdict(command: CommandVerdict) -> Verdict {
        Verdict {
            command,
            controller_dead: false,
            velocity_limit: false,
        }
    }

    const GOOD: Verdict = Verdict {
        command: CommandVerdict::Good,
        controller_dead: false,
        velocity_limit: false,
    };
    const MISSED: Verdict = Verdict {
        command: CommandVerdict::Missed,
        controller_dead: false,
        velocity_limit: false,
    };

    fn reason_of(events: u32) -> Option<SafeReason> {
        SafeReason::from_code(events::reason_code(events))
    }

    #[test]
    fn classify_names_fresh_missed_and_rejected_commands() {
        let m = model();
        let s = Supervisor::new(&safety(3, 10), &m);
        let p = plant(&m);
        let of = |c: Option<&CommandMsg>| s.classify(c, 7, &p).command;
        assert_eq!(of(Some(&cmd(7, [1.0, -1.0]))), CommandVerdict::Good);
        // none, an answer to an older state, one of another DOF: missed
        assert_eq!(of(None), CommandVerdict::Missed);
        assert_eq!(of(Some(&cmd(6, [1.0, -1.0]))), CommandVerdict::Missed);
        let mut three = cmd(7, [1.0, -1.0]);
        three.dof = 3;
        assert_eq!(of(Some(&three)), CommandVerdict::Missed);
        // another protocol version: refused, so missed (not rejected, not
        // applied), whatever it holds
        let mut old = cmd(7, [f64::NAN, 1e9]);
        old.protocol_version = 7;
        assert_eq!(of(Some(&old)), CommandVerdict::Missed);
        // a stale NaN is a miss, not a rejection
        assert_eq!(of(Some(&cmd(6, [f64::NAN, 0.0]))), CommandVerdict::Missed);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(of(Some(&cmd(7, [0.0, bad]))), CommandVerdict::NonFinite);
        }
        // up to OUT_OF_RANGE_FACTOR × effort is good (the plant clips it),
        // beyond is out of range; NaN is named before the range
        assert_eq!(of(Some(&cmd(7, [20.0, -10.0]))), CommandVerdict::Good);
        assert_eq!(of(Some(&cmd(7, [20.5, 0.0]))), CommandVerdict::OutOfRange);
        assert_eq!(of(Some(&cmd(7, [0.0, -10.5]))), CommandVerdict::OutOfRange);
        assert_eq!(
            of(Some(&cmd(7, [100.0, f64::NAN]))),
            CommandVerdict::NonFinite
        );
        // without an effort limit nothing is out of range
        let free = test_models::planar2r();
        let s = Supervisor::new(&safety(3, 10), &free);
        let p = plant(&free);
        assert_eq!(
            s.classify(Some(&cmd(7, [1e12, -1e12])), 7, &p).command,
            CommandVerdict::Good
        );
    }

    #[test]
    fn classify_reports_velocity_and_a_dead_controller_and_changes_nothing() {
        let mut m = model();
        m.joints[1].limits.velocity = 1.5;
        let mut s = Supervisor::new(&safety(3, 10), &m);
        let mut p = plant(&m);
        let c = cmd(0, [0.0, 0.0]);
        let v = s.classify(Some(&c), 0, &p);
        assert_eq!(v, GOOD);
        assert!(v.applicable());
        p.qd[1] = -1.6;
        let v = s.classify(Some(&c), 0, &p);
        assert!(v.velocity_limit && !v.applicable());
        // only with the trigger
        let mut off = safety(3, 10);
        off.velocity_limit_trigger = false;
        assert!(
            !Supervisor::new(&off, &m)
                .classify(Some(&c), 0, &p)
                .velocity_limit
        );
        p.qd[1] = 0.0;
        s.controller_died();
        let v = s.classify(Some(&c), 0, &p);
        assert!(v.controller_dead && !v.applicable());
        // pure: asking again gives the same answer, until a tick uses it
        assert_eq!(s.classify(Some(&c), 0, &p), v);
        assert_eq!(s.state(), SafetyState::Normal);
        s.advance(v, 1);
        assert!(!s.classify(Some(&c), 1, &p).controller_dead);
    }

    #[test]
    fn the_watchdog_enters_after_n_misses_and_resume_needs_m_good_in_a_row() {
        let m = model();
        let mut s = Supervisor::new(&safety(3, 4), &m);
        let mut tick = 0;
        let mut step = |s: &mut Supervisor, v: Verdict| {
            tick += 1;
            (s.advance(v, tick), s.events())
        };
        assert_eq!(step(&mut s, GOOD), (Action::Apply, 0));
        // two misses hold the last torque; a fresh (even rejected) command
        // starts the count again
        assert_eq!(step(&mut s, MISSED), (Action::Hold, 0));
        assert_eq!(step(&mut s, MISSED), (Action::Hold, 0));
        assert_eq!(step(&mut s, GOOD), (Action::Apply, 0));
        assert_eq!(step(&mut s, MISSED), (Action::Hold, 0));
        assert_eq!(step(&mut s, MISSED), (Action::Hold, 0));
        let (a, ev) = step(&mut s, MISSED);
        assert_eq!(a, Action::React);
        assert!(ev & events::SAFE_ENTER != 0, "{ev:#x}");
        assert_eq!(reason_of(ev), Some(SafeReason::Watchdog));
        assert_eq!(
            s.state(),
            SafetyState::Safe {
                reason: SafeReason::Watchdog,
                since_tick: 7,
                good: 0
            }
        );
        // 3 good, a miss (count restarts), 3 good: still safe; the 4th
        // good in a row resumes and is applied
        for _ in 0..3 {
            assert_eq!(step(&mut s, GOOD).0, Action::React);
        }
        assert_eq!(step(&mut s, MISSED).0, Action::React);
        for g in 1..4 {
            let (a, ev) = step(&mut s, GOOD);
            assert_eq!(a, Action::React);
            assert_eq!(ev & events::SAFE_EXIT, 0);
            assert_eq!(reason_of(ev), Some(SafeReason::Watchdog));
            assert!(matches!(s.state(), SafetyState::Safe { good, .. } if good == g));
        }
        let (a, ev) = step(&mut s, GOOD);
        assert_eq!(a, Action::Apply);
        assert_eq!(ev, events::SAFE_EXIT);
        assert_eq!(s.state(), SafetyState::Normal);
        let c = s.counts();
        assert_eq!(c.missed, 6);
        assert_eq!(c.entries, 1);
        assert_eq!(c.reasons.watchdog, 1);
        // the entry tick, 3 good, the miss, 3 good
        assert_eq!(c.safe_ticks, 8);
        assert_eq!(c.first_entry, Some(7));
    }

    #[test]
    fn rejections_dead_controllers_and_velocity_enter_by_their_reason() {
        let m = model();
        let enter = |v: Verdict| {
            let mut s = Supervisor::new(&safety(3, 10), &m);
            assert_eq!(s.advance(v, 1), Action::React);
            assert!(s.events() & events::SAFE_ENTER != 0);
            (reason_of(s.events()), s.events(), *s.counts())
        };
        let (r, ev, c) = enter(verdict(CommandVerdict::NonFinite));
        assert_eq!(r, Some(SafeReason::NonFinite));
        assert!(ev & events::REJECTED_NON_FINITE != 0);
        assert_eq!((c.non_finite, c.reasons.non_finite), (1, 1));
        let (r, ev, c) = enter(verdict(CommandVerdict::OutOfRange));
        assert_eq!(r, Some(SafeReason::OutOfRange));
        assert!(ev & events::REJECTED_OUT_OF_RANGE != 0);
        assert_eq!((c.out_of_range, c.reasons.out_of_range), (1, 1));
        let velocity = Verdict {
            velocity_limit: true,
            ..GOOD
        };
        let (r, ev, _) = enter(velocity);
        assert_eq!(r, Some(SafeReason::VelocityLimit));
        assert!(ev & events::VELOCITY_LIMIT != 0);
        // A dead controller is the most specific reason, a rejected command
        // comes before a velocity violation.
        let dead_nan = Verdict {
            command: CommandVerdict::NonFinite,
            controller_dead: true,
            velocity_limit: true,
        };
        let (r, ev, c) = enter(dead_nan);
        assert_eq!(r, Some(SafeReason::ControllerDead));
        assert!(ev & events::CONTROLLER_DEAD != 0 && ev & events::REJECTED_NON_FINITE != 0);
        assert_eq!((c.controller_deaths, c.non_finite), (1, 1));
        let (r, ..) = enter(Verdict {
            command: CommandVerdict::OutOfRange,
            velocity_limit: true,
            ..GOOD
        });
        assert_eq!(r, Some(SafeReason::OutOfRange));
        // the watchdog fires on the third miss even with a velocity
        // violation in the same tick
        let mut s = Supervisor::new(&safety(3, 10), &m);
        s.advance(MISSED, 1);
        s.advance(MISSED, 2);
        s.advance(
            Verdict {
                velocity_limit: true,
                ..MISSED
            },
            3,
        );
        assert_eq!(reason_of(s.events()), Some(SafeReason::Watchdog));
    }

    #[test]
    fn in_safe_mode_a_new_fault_is_an_event_not_an_entry() {
        let m = model();
        let mut s = Supervisor::new(&safety(3, 2), &m);
        s.advance(verdict(CommandVerdict::NonFinite), 1);
        s.advance(GOOD, 2);
        // a death and a rejection while safe: counted, flagged, the reason
        // of the episode stays, the resume count starts again
        s.advance(
            Verdict {
                controller_dead: true,
                ..GOOD
            },
            3,
        );
        let ev = s.events();
        assert!(ev & events::CONTROLLER_DEAD != 0 && ev & events::SAFE_ENTER == 0);
        assert_eq!(reason_of(ev), Some(SafeReason::NonFinite));
        s.advance(verdict(CommandVerdict::OutOfRange), 4);
        assert!(s.events() & events::REJECTED_OUT_OF_RANGE != 0);
        s.advance(GOOD, 5);
        assert!(s.in_safe_mode());
        assert_eq!(s.advance(GOOD, 6), Action::Apply);
        let c = s.counts();
        assert_eq!(c.entries, 1);
        assert_eq!(c.reasons.non_finite, 1);
        assert_eq!(c.reasons.controller_dead, 0);
        assert_eq!((c.controller_deaths, c.out_of_range), (1, 1));
        assert_eq!(c.safe_ticks, 5);
        // resume = never: good commands do not help
        let mut never = safety(3, 1);
        never.resume = Resume::Never;
        let mut s = Supervisor::new(&never, &m);
        s.advance(verdict(CommandVerdict::OutOfRange), 1);
        for t in 2..100 {
            assert_eq!(s.advance(GOOD, t), Action::React);
        }
        assert_eq!(s.counts().safe_ticks, 99);
    }

    #[test]
    fn reaction_torques_damp_hold_and_zero() {
        let m = model();
        let mut p = plant(&m);
        p.qd[0] = 1.0;
        p.qd[1] = -2.0;
        let torque = |reaction: Reaction, p: &mut Plant| {
            let mut sf = safety(3, 10);
            sf.reaction = reaction;
            let mut s = Supervisor::new(&sf, &m);
            let t = s.reaction_torque(p);
            [t[0], t[1]]
        };
        // damp: −D q̇ with D = [3, 0.5]
        assert_eq!(torque(Reaction::Damp, &mut p), [-3.0, 1.0]);
        // hold: g(q) − D q̇
        let hold = torque(Reaction::Hold, &mut p);
        let mut d = Data::new(&m);
        let g = dynamics::gravity(&m, &mut d, &[0.4, -0.3]).clone();
        assert!((hold[0] - (g[0] - 3.0)).abs() < 1e-12);
        assert!((hold[1] - (g[1] + 1.0)).abs() < 1e-12);
        assert_eq!(torque(Reaction::Zero, &mut p), [0.0, 0.0]);
        // hold at rest: the arm does not move
        let mut sf = safety(3, 10);
        sf.reaction = Reaction::Hold;
        sf.damping = vec![1.0, 1.0];
        let mut s = Supervisor::new(&sf, &m);
        let mut still = plant(&m);
        for _ in 0..500 {
            let t = s.reaction_torque(&mut still);
            still.step(t, 1e-3);
        }
        assert!((still.q[0] - 0.4).abs() < 1e-9 && (still.q[1] + 0.3).abs() < 1e-9);
    }
}
