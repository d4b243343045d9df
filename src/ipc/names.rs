//! What the iceoryx2 services of one run are called, and the settings
//! every process opens them with.
//!
//! Per run `<run>` (its [`RunId`], 16 hex digits: [`super::run`]) of
//! experiment `<exp>` there are nine services:
//!
//! | service                          | pattern    | content                      |
//! |----------------------------------|------------|------------------------------|
//! | `torqueloop/<exp>/<run>/state`         | blackboard | newest [`StateMsg`](super::StateMsg) |
//! | `torqueloop/<exp>/<run>/command`       | blackboard | newest [`CommandMsg`](super::CommandMsg) per entry ([`COMMAND_SLOTS`]) |
//! | `torqueloop/<exp>/<run>/state_event`   | event      | "new state" wake-ups         |
//! | `torqueloop/<exp>/<run>/command_event` | event      | "new command" wake-ups       |
//! | `torqueloop/<exp>/<run>/log/plant`     | pub-sub    | every plant tick (recorder)  |
//! | `torqueloop/<exp>/<run>/log/controller`| pub-sub    | every command (recorder)     |
//! | `torqueloop/<exp>/<run>/log/report`    | pub-sub    | end-of-run reports           |
//! | `torqueloop/<exp>/<run>/log/ack`       | blackboard | what the recorder has taken  |
//! | `torqueloop/<exp>/<run>/log/estimate`  | pub-sub    | every parameter estimate (adaptive laws) |
//!
//! The first four are opened by the [`Endpoint`](super::Endpoint) (why the
//! data services are blackboards: see [`super::ports`]); the five `log/`
//! services by [`super::telemetry`] (`log/estimate`: [`super::estimate`]): the loops reach them through a
//! forwarder thread.
//!
//! Besides, every plant keeps the *legacy announcement*
//! `torqueloop/<exp>/state` ([`legacy_state_name`]): the state blackboard
//! where protocol version 2 looked for it, holding one state with this
//! build's [`PROTOCOL_VERSION`](super::PROTOCOL_VERSION), so that a client
//! of version 2 is refused at once ("protocol version 3") instead of
//! waiting for a plant that never publishes there.
//!
//! All service settings are constants of this module (not configuration),
//! so every process opens the services with identical settings and opening
//! can never fail on a settings mismatch between plant, controller and
//! recorders. Either side may create the services; the other opens them.

use core::time::Duration;

use iceoryx2::service::service_name::ServiceName;

use super::error::IpcError;
use super::run::RunId;

/// The iceoryx2 service flavour: inter-process, single-threaded ports.
pub type Svc = iceoryx2::service::ipc::Service;

/// First component of every service name.
pub const SERVICE_PREFIX: &str = "torqueloop";
/// Longest accepted experiment name.
pub const MAX_EXPERIMENT_NAME_LEN: usize = 64;

/// Max readers per data service (controller/plant + recorders, monitors).
pub const MAX_READERS: usize = 8;
/// Max nodes (processes/endpoints) per service.
pub const MAX_NODES: usize = 16;
/// Max notifiers and listeners per event service.
pub const MAX_EVENT_PORTS: usize = 8;

/// Event id: new data was published.
pub const EVENT_DATA: usize = 1;
/// Event id: a notifier was dropped (the peer left cleanly).
pub const EVENT_PEER_LEFT: usize = 2;
/// Event id: a notifier's node was found dead (the peer crashed) during
/// dead-node cleanup.
pub const EVENT_PEER_DEAD: usize = 3;
pub(super) const EVENT_ID_MAX: usize = 7;

/// How long dead-node cleanup waits for another process that is cleaning
/// the same dead node.
pub const CLEANUP_WAIT: Duration = Duration::from_millis(500);

/// Blackboard key of the single entry of each data service.
pub(super) type Key = u32;
pub(super) const ENTRY: Key = 0;

/// Entries (keys `0 .. COMMAND_SLOTS`) of the command blackboard.
///
/// Why more than one: in iceoryx2 0.10 a blackboard entry stays claimed by
/// its writer's entry handle in shared memory, and dead-node cleanup does
/// not release it — a controller killed with SIGKILL leaves its entry
/// unusable for as long as the service exists (the plant keeps it open).
/// So each controller claims the first free entry, and the plant reads the
/// one that changes; a run survives `COMMAND_SLOTS − 1` killed controllers.
/// A cleanly exiting controller releases its entry.
pub const COMMAND_SLOTS: usize = 8;

/// Check an experiment name: 1..=64 ASCII letters, digits, `_` or `-`.
///
/// The name becomes a path component of the service names (`/` would nest
/// services, other characters are not portable to every iceoryx2 backend).
pub fn validate_experiment_name(name: &str) -> Result<(), IpcError> {
    let reason = if name.is_empty() {
        Some("it is empty")
    } else if name.len() > MAX_EXPERIMENT_NAME_LEN {
        Some("it is longer than 64 characters")
    } else if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        Some("only ASCII letters, digits, '_' and '-' are allowed")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(IpcError::InvalidExperimentName {
            name: name.to_string(),
            reason,
        }),
        None => Ok(()),
    }
}

/// The nine service names of one run of an experiment (`<exp>/<run>`
/// below stands for the experiment name and the run id).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// The experiment name.
    pub experiment: String,
    /// The run.
    pub run: RunId,
    /// `torqueloop/<exp>/<run>/state`
    pub state: String,
    /// `torqueloop/<exp>/<run>/command`
    pub command: String,
    /// `torqueloop/<exp>/<run>/state_event`
    pub state_event: String,
    /// `torqueloop/<exp>/<run>/command_event`
    pub command_event: String,
    /// `torqueloop/<exp>/<run>/log/plant` (publish-subscribe, every plant tick)
    pub log_plant: String,
    /// `torqueloop/<exp>/<run>/log/controller` (publish-subscribe, every command)
    pub log_controller: String,
    /// `torqueloop/<exp>/<run>/log/report` (publish-subscribe, end-of-run reports)
    pub log_report: String,
    /// `torqueloop/<exp>/<run>/log/ack` (blackboard, what the recorder has taken)
    pub log_ack: String,
    /// `torqueloop/<exp>/<run>/log/estimate` (publish-subscribe, every parameter
    /// estimate of an adaptive law)
    pub log_estimate: String,
}

impl ServiceNames {
    /// Names for run `run` of `experiment` (validated).
    pub fn for_run(experiment: &str, run: RunId) -> Result<Self, IpcError> {
        validate_experiment_name(experiment)?;
        let base = format!("{SERVICE_PREFIX}/{experiment}/{run}");
        Ok(Self {
            experiment: experiment.to_string(),
            run,
            state: format!("{base}/state"),
            command: format!("{base}/command"),
            state_event: format!("{base}/state_event"),
            command_event: format!("{base}/command_event"),
            log_plant: format!("{base}/log/plant"),
            log_controller: format!("{base}/log/controller"),
            log_report: format!("{base}/log/report"),
            log_ack: format!("{base}/log/ack"),
            log_estimate: format!("{base}/log/estimate"),
        })
    }
}

/// `torqueloop/<exp>/state`: where protocol version 2 clients look for
/// the state; now the legacy announcement (see the module documentation).
pub fn legacy_state_name(experiment: &str) -> Result<String, IpcError> {
    validate_experiment_name(experiment)?;
    Ok(format!("{SERVICE_PREFIX}/{experiment}/state"))
}

/// `n` as an iceoryx2 service name.
pub(super) fn service_name(n: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(n).map_err(|e| IpcError::setup(format!("service name {n:?}"), e))
}

/// The iceoryx2 services of `experiment` (every run's, and the legacy
/// announcement) that exist for this user (`torqueloop/<experiment>/…`,
/// in this user's iceoryx2 root: [`super::user`]), e.g. to check that a run left nothing
/// behind. A service exists while any node — alive, or dead and not yet
/// cleaned up — is attached to it. Not real-time safe.
pub fn existing_services(experiment: &str) -> Result<Vec<String>, IpcError> {
    use iceoryx2::service::Service as _;
    validate_experiment_name(experiment)?;
    let prefix = format!("{SERVICE_PREFIX}/{experiment}/");
    let mut out = Vec::new();
    Svc::list(super::user::config()?, |details| {
        let name = details.static_details.name().as_str();
        if name.starts_with(&prefix) {
            out.push(name.to_string());
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| IpcError::setup("listing services", e))?;
    out.sort();
    Ok(out)
}
