//! The controller process's loop: [`ControllerLoop`] (the experiment's
//! control law over a [`ControllerLink`]) and [`run_controller`].

use super::error::ProcessError;
use super::instruments::telemetry;
use super::link::{ControllerLink, ControllerOutcome, LinkSetup, Next};
use super::policy::*;
use crate::config::{ClockMode, Experiment};
use crate::process::core::ControllerCore;
use crate::rt::{self, RtReport, WaitStrategy};

/// The controller process's loop: a [`ControllerLink`] to the plant and
/// the experiment's control law in a [`ControllerCore`].
/// [`step`](Self::step) is one wait for a state and at most one answer
/// (allocation-free). Every state is checked against the experiment's
/// [`Handshake`] before it is answered.
pub struct ControllerLoop {
    core: ControllerCore,
    link: ControllerLink,
    inject: Option<NanInjection>,
    /// The law's parameter estimates to the recorder (laws with one).
    estimates: Option<crate::process::estimates::EstimateSource>,
}

impl ControllerLoop {
    /// The controller of `exp`: the control law, then the link to the
    /// plant (see [`ControllerLink::new`]; apply the real-time settings
    /// after this). Not real-time safe.
    pub fn new(exp: &Experiment, opts: &LoopOptions) -> Result<Self, ProcessError> {
        let core = ControllerCore::of(exp)?;
        let link = ControllerLink::new(LinkSetup::of(exp, opts))?;
        let estimates = match core.parameter_estimate() {
            Some(_) => {
                let opts = LoopOptions {
                    run: Some(link.run()),
                    ..opts.clone()
                };
                Some(crate::process::estimates::EstimateSource::new(telemetry(
                    exp, &opts,
                )?))
            }
            None => None,
        };
        Ok(Self {
            core,
            link,
            inject: opts.inject_nan,
            estimates,
        })
    }

    /// How this controller waits for states.
    pub fn strategy(&self) -> WaitStrategy {
        self.link.strategy()
    }

    /// Wait for states with `strategy` instead of the experiment's.
    pub fn set_strategy(&mut self, strategy: WaitStrategy) {
        self.link.set_strategy(strategy);
    }

    /// States answered so far.
    pub fn ticks(&self) -> u64 {
        self.link.ticks()
    }

    /// One wait for the next state, answered if it is new. The start-up
    /// and silence timeouts count from the first call. Real-time safe.
    pub fn step(&mut self) -> Result<Flow, ProcessError> {
        match self.link.wait()? {
            Next::State { state, received_ns } => {
                let cmd = self.core.answer(&state, received_ns);
                if self.inject.is_some_and(|i| i.applies(state.seq)) {
                    cmd.tau[0] = f64::NAN;
                }
                let mut cmd = *cmd;
                let core = &self.core;
                let flow = self.link.send(&state, &mut cmd, |r| core.fill_record(r))?;
                if let (Some(e), Some(est)) = (&mut self.estimates, self.core.parameter_estimate())
                {
                    e.tick(&state, cmd.t_sent_ns, &est);
                }
                Ok(flow)
            }
            Next::Idle => Ok(Flow::Continue),
            Next::Stop => Ok(Flow::Stop),
        }
    }

    /// After the loop: see [`ControllerLink::finish`].
    pub fn finish(self, rt: Option<RtReport>) -> Result<ControllerOutcome, ProcessError> {
        // Before the link's own pipe, whose publisher tells the recorder
        // that the controller is still there.
        if let Some(e) = self.estimates {
            let s = e.finish();
            if s.ring_dropped + s.records_undelivered > 0 {
                eprintln!(
                    "controller: warning: {} parameter-estimate records dropped at the ring, {} not delivered",
                    s.ring_dropped, s.records_undelivered
                );
            }
        }
        self.link.finish(rt)
    }
}

/// Runs the controller side of `exp` until the plant's final state (or
/// SIGINT/SIGTERM, or the plant dies, leaves or falls silent; see
/// [`ControllerLoop`]).
pub fn run_controller(
    exp: &Experiment,
    opts: &LoopOptions,
) -> Result<ControllerOutcome, ProcessError> {
    let mut lp = ControllerLoop::new(exp, opts)?;
    let mut rt = match exp.clock {
        ClockMode::Realtime => Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.controller_core,
            exp.realtime.priority - 1,
        ))?),
        ClockMode::Lockstep => None,
    };
    if let Some(r) = rt.as_mut().filter(|r| r.fifo) {
        let share = match lp.strategy() {
            WaitStrategy::Spin => 1.0,
            WaitStrategy::Hybrid { margin_ns } => margin_ns as f64 / exp.period_ns as f64,
            WaitStrategy::Event => 0.0,
        };
        if let Some(w) = rt::spin_throttle_warning(share.min(1.0), rt::rt_bandwidth_limit()) {
            r.warnings.push(w);
        }
    }
    while lp.step()? == Flow::Continue {}
    lp.finish(rt)
}
