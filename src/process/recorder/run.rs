//! The recorder's loop: [`run_recorder`] (the `torqueloop record`
//! process, over the log services) and [`record_lockstep_in_process`].

use std::path::Path;
use std::time::{Duration, Instant};

use super::error::RecordError;
use super::log_file::Recorder;
use super::stats::RecorderStats;
use crate::config::Experiment;
use crate::ipc::IpcError;
use crate::ipc::estimate::EstimateRecord;
use crate::ipc::telemetry::{
    ControllerRecord, LogRecord, NO_COMMAND, PlantRecord, Received, TelemetrySubscriber,
};
use crate::process::core::{ControllerCore, PlantCore, PlantSetup, Summary};
use crate::rt::clock::now_ns;

/// How long the recorder waits for the loops to appear.
pub const RECORDER_STARTUP_TIMEOUT: Duration = Duration::from_secs(30);
/// After the plant's final record: how long to wait for the loops' last
/// records and reports.
pub const RECORDER_LINGER: Duration = Duration::from_secs(2);
/// With no data and no plant publisher for this long, the plant is gone.
pub const RECORDER_SILENCE: Duration = Duration::from_secs(2);
/// After SIGINT/SIGTERM: how long to wait for the loops (stopped by the
/// same signal) to deliver their final records and reports.
pub const RECORDER_STOP_LINGER: Duration = Duration::from_millis(400);
/// Without data for this long, look for dead nodes every this often (a
/// killed loop's log publisher stays registered until someone removes it).
pub const RECORDER_CLEANUP_EVERY: Duration = Duration::from_millis(200);

/// The `torqueloop record` process: subscribes to `exp`'s log services and
/// writes `out` until the run is over. `ready` is called once the
/// subscribers exist (the launcher starts the loops then).
pub fn run_recorder(
    exp: &Experiment,
    out: &Path,
    ready: impl FnOnce(),
) -> Result<RecorderStats, RecordError> {
    run_recorder_with(exp, out, &RecorderOptions::default(), ready)
}

/// What a `torqueloop record` does besides writing the log.
#[derive(Clone, Debug, Default)]
pub struct RecorderOptions {
    /// Serve the run live over the Foxglove WebSocket protocol here.
    pub live: Option<std::net::SocketAddr>,
    /// Join an experiment that is already running (from its next tick).
    pub attach: bool,
    /// The run to record (`--run-id`); `None`: *the* run of the
    /// experiment, waited for up to [`JOIN_WAIT`]. Its nonce comes from
    /// the environment (`run`) or the plant's run file
    /// ([`crate::ipc::run::join_run`]).
    pub run: Option<crate::ipc::RunId>,
}

/// How long a recorder started without `--run-id` waits for the run of its
/// experiment to appear.
pub const JOIN_WAIT: Duration = Duration::from_secs(30);

/// At most one `foreign_telemetry` event per this interval (a flood of
/// forged batches must not flood the log).
const FOREIGN_EVENT_EVERY: Duration = Duration::from_millis(500);

/// [`run_recorder`] with a live view and/or joining a running experiment;
/// `ready` is called once the subscribers (and the live view) exist.
pub fn run_recorder_with(
    exp: &Experiment,
    out: &Path,
    opts: &RecorderOptions,
    ready: impl FnOnce(),
) -> Result<RecorderStats, RecordError> {
    let run = crate::ipc::run::join_run(&exp.name, opts.run, JOIN_WAIT)?;
    let sub = TelemetrySubscriber::create(&exp.name, &run, "recorder")?;
    crate::ipc::install_termination_handler()
        .map_err(|e| IpcError::setup("installing the SIGINT/SIGTERM handler", e))?;
    let mut rec = Recorder::create(exp, out)?;
    if opts.attach {
        rec.join_mid_run();
    }
    let view = match opts.live {
        Some(addr) => {
            let description = crate::log::ros::encode(&crate::log::scene::RosString {
                data: rec.robot_description().to_string(),
            })
            .map_err(crate::log::writer::LogError::from)?;
            let latched = vec![(
                crate::log::scene::TOPIC_ROBOT_DESCRIPTION.to_string(),
                description,
            )];
            let view = crate::process::live::LiveView::start(addr, rec.channels(), latched)?;
            eprintln!(
                "record: live view on ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
                view.addr()
            );
            rec.serve_live(&view);
            Some(view)
        }
        None => None,
    };
    ready();
    let start = Instant::now();
    let mut last_data = Instant::now();
    let mut last_cleanup = Instant::now();
    let mut seen_publisher = false;
    let mut final_at: Option<Instant> = None;
    let mut stop_by: Option<Instant> = None;
    let mut error: Option<RecordError> = None;
    let mut last_foreign = Instant::now();
    loop {
        let n = sub.drain(|item| {
            if error.is_some() {
                return;
            }
            let r = match item {
                Received::Plant(b) => {
                    let epoch = PlantRecord::epoch(b);
                    PlantRecord::records(b)
                        .iter()
                        .try_for_each(|r| rec.plant(epoch, r))
                }
                Received::Controller(b) => {
                    let epoch = ControllerRecord::epoch(b);
                    ControllerRecord::records(b)
                        .iter()
                        .try_for_each(|r| rec.controller(epoch, r))
                }
                Received::Report(m) => rec.report(m),
            };
            if let Err(e) = r {
                error = Some(e);
            }
        })?;
        let n = n + sub.drain_estimates(|b| {
            if error.is_none() {
                let epoch = EstimateRecord::epoch(b);
                if let Err(e) = EstimateRecord::records(b)
                    .iter()
                    .try_for_each(|r| rec.estimate(epoch, r))
                {
                    error = Some(e);
                }
            }
        })?;
        if let Some(e) = error {
            return Err(e);
        }
        if last_foreign.elapsed() >= FOREIGN_EVENT_EVERY {
            rec.foreign_telemetry(sub.foreign())?;
            last_foreign = Instant::now();
        }
        rec.tick()?;
        let (plant_pubs, controller_pubs) = sub.publishers();
        seen_publisher |= plant_pubs > 0;
        if n > 0 {
            last_data = Instant::now();
        }
        if rec.stats.complete && final_at.is_none() {
            final_at = Some(Instant::now());
        }
        // A killed loop's publisher stays registered until its dead node is
        // removed: look for dead nodes while nothing arrives.
        if last_data.elapsed() > RECORDER_CLEANUP_EVERY
            && last_cleanup.elapsed() > RECORDER_CLEANUP_EVERY
        {
            let _ = sub.cleanup_dead_nodes();
            last_cleanup = Instant::now();
        }
        let loops_gone = plant_pubs == 0 && controller_pubs == 0 && n == 0;
        if crate::ipc::termination_requested() && stop_by.is_none() {
            // The loops got the same signal and are finishing: take their
            // last records and reports, but stop soon whatever happens.
            rec.stats.interrupted = !rec.stats.complete;
            stop_by = Some(Instant::now() + RECORDER_STOP_LINGER);
        }
        if let Some(t) = stop_by {
            if (rec.stats.complete && loops_gone) || Instant::now() > t {
                break;
            }
        } else if let Some(t) = final_at {
            // Done once both loops have flushed and left (their publishers
            // disappear), or after the linger time.
            if loops_gone || t.elapsed() > RECORDER_LINGER {
                break;
            }
        } else if (seen_publisher && plant_pubs == 0 && last_data.elapsed() > RECORDER_SILENCE)
            || (!seen_publisher && start.elapsed() > RECORDER_STARTUP_TIMEOUT)
        {
            // The plant went away without its final state (or never came).
            rec.stats.plant_lost = true;
            break;
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    rec.foreign_telemetry(sub.foreign())?;
    // The counts so far go into the log's metadata, the final ones to the
    // caller.
    rec.stats.live = view.as_ref().map(crate::process::live::LiveView::stats);
    let mut stats = rec.finish()?;
    stats.live = view.map(crate::process::live::LiveView::stop);
    Ok(stats)
}

/// Runs `exp` as an in-process lockstep loop (plant and controller chained
/// in this thread, the semantics of a lockstep run over IPC) and records it
/// to `out` through the same [`Recorder`]. Timestamps are real, the values
/// bit-reproducible.
pub fn record_lockstep_in_process(
    exp: &Experiment,
    out: &Path,
    skip_transient: f64,
) -> Result<(Summary, RecorderStats), RecordError> {
    let mut plant = PlantCore::new(&PlantSetup::of(exp), skip_transient);
    let mut ctrl = ControllerCore::of(exp)?;
    let mut rec = Recorder::create(exp, out)?;
    let (pe, ce) = (1, 1);
    let mut state = *plant.state();
    state.t_pub_ns = now_ns();
    rec.plant(
        pe,
        &PlantRecord {
            state,
            contact: plant.contact_record(),
            tau_ext: plant.tau_ext_record(),
            ..PlantRecord::zeroed()
        },
    )?;
    // Like the controller process, answer every state including the final
    // one (whose command is never applied).
    for k in 0..=exp.ticks {
        let t_rx = now_ns();
        let mut cmd = *ctrl.answer(&state, t_rx);
        cmd.t_sent_ns = now_ns();
        let mut crec = ControllerRecord {
            log_seq: k,
            cmd,
            t_state_pub_ns: state.t_pub_ns,
            t_done_ns: cmd.t_sent_ns,
            state_flags: state.flags,
            ..ControllerRecord::zeroed()
        };
        ctrl.fill_record(&mut crec);
        rec.controller(ce, &crec)?;
        if let Some(est) = ctrl.parameter_estimate() {
            let r = crate::process::estimates::record_of(k, &state, cmd.t_sent_ns, &est);
            rec.estimate(ce, &r)?;
        }
        if k == exp.ticks {
            break;
        }
        let woke = now_ns();
        plant.tick(Some(&cmd));
        if k + 1 == exp.ticks {
            plant.mark_final();
        }
        let mut next = *plant.state();
        next.t_pub_ns = now_ns();
        let missed = plant.last_missed();
        rec.plant(
            pe,
            &PlantRecord {
                state: next,
                t_scheduled_ns: t_rx,
                t_woke_ns: woke,
                t_done_ns: next.t_pub_ns,
                round_trip_ns: if missed {
                    NO_COMMAND
                } else {
                    cmd.t_sent_ns.saturating_sub(state.t_pub_ns)
                },
                answered_seq: if missed { NO_COMMAND } else { cmd.answers_seq },
                missed: missed as u32,
                events: plant.last_events(),
                contact: plant.contact_record(),
                tau_ext: plant.tau_ext_record(),
            },
        )?;
        rec.tick()?;
        state = next;
    }
    let summary = plant.summary();
    let stats = rec.finish()?;
    Ok((summary, stats))
}
