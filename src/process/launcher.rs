//! `torqueloop run`'s three processes: the recorder, the plant and the
//! controller, started as children of `run` and supervised until every one
//! has exited.
//!
//! A failing child does not take the others down at once: without its
//! controller the plant goes on in safe mode (and a controller started by
//! hand re-attaches); without its plant the controller and the recorder
//! stop by themselves (after [`PLANT_GONE_GRACE`] the launcher stops them);
//! the loops do not need the recorder. A child that refuses the
//! configuration stops everything at once, and so does SIGINT/SIGTERM to
//! `run` (forwarded to the children as SIGTERM; the recorder finalizes its
//! file on it). A recorder that fails before it is ready (e.g. its
//! `--live` address is taken) stops the run too: the loops would wait for
//! it in vain.
//!
//! The edges of the run:
//!
//! - **Signals.** Each child runs in its own process group, so a Ctrl-C at
//!   a terminal (SIGINT to the terminal's foreground process group) reaches
//!   `run` alone, and every child gets exactly one SIGTERM from `run`: one
//!   stop request, a clean stop. A *second* SIGINT/SIGTERM to `run` SIGKILLs
//!   the children that are left and kills `run` itself
//!   ([`crate::ipc::termination::kill_on_second_signal`]): a second Ctrl-C
//!   ends a hung run. Ctrl-Z, likewise, stops `run` alone; the loops go on.
//!   The children ignore SIGTTOU, so that a terminal with `stty tostop`
//!   does not stop them when they print from their background group, and
//!   start with SIGINT/SIGTERM blocked until their handler is installed: a
//!   Ctrl-C during their start-up stops them cleanly too.
//! - **`run` killed** (SIGKILL, a crash): every child has the parent-death
//!   signal SIGTERM (`PR_SET_PDEATHSIG`), so it stops as after a Ctrl-C
//!   (the recorder finalizes its log, the plant publishes its final state).
//!   The kernel sends it when the *thread* that started the child ends:
//!   [`launch`] must be called from a thread that lives as long as `run`
//!   (`torqueloop run` calls it from its main thread).
//!
//! The decisions are pure functions ([`Launch::child_args`],
//! [`notice_for`], [`RunOutcome::failed`] / [`RunOutcome::refused`]); the
//! printing is the caller's (`cli/run.rs`).

use std::ffi::OsString;
use std::fmt;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::config::ClockMode;
use crate::ipc::run::NONCE_ENV;
use crate::ipc::termination::{forget_on_second_signal, kill_on_second_signal};
use crate::ipc::{RunIdentity, install_termination_handler, termination_requested};

/// After the plant has gone, how long `run` lets the controller and the
/// recorder notice it by themselves (the controller exits 4, the recorder
/// finalizes its file) before it stops them.
pub const PLANT_GONE_GRACE: Duration = Duration::from_secs(5);

/// How often the launcher looks at its children.
const POLL: Duration = Duration::from_millis(5);

/// One of the three processes of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// `torqueloop record`: writes the MCAP log.
    Recorder,
    /// `torqueloop plant`: integrates the dynamics at the loop's rate.
    Plant,
    /// `torqueloop controller`: answers every state with torques.
    Controller,
}

impl Role {
    /// Every role, in start order (the recorder first, so that the loops
    /// can wait for it to subscribe).
    pub const ALL: [Role; 3] = [Role::Recorder, Role::Plant, Role::Controller];

    /// The subcommand that runs it: `record`, `plant`, `controller`.
    pub fn subcommand(self) -> &'static str {
        match self {
            Role::Recorder => "record",
            Role::Plant => "plant",
            Role::Controller => "controller",
        }
    }

    /// Its name in messages and in the `--json-dir` file names:
    /// `recorder`, `plant`, `controller`.
    pub fn name(self) -> &'static str {
        match self {
            Role::Recorder => "recorder",
            Role::Plant => "plant",
            Role::Controller => "controller",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What to start.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Launch {
    /// The experiment file every child loads (`--config`).
    pub experiment: PathBuf,
    /// The command line's overrides as arguments, passed on to the plant
    /// and the controller.
    pub overrides: Vec<String>,
    /// The recorder's overrides (those above with `--out` set to the log);
    /// `None`: no recorder.
    pub recorder_overrides: Option<Vec<String>>,
    /// Each child writes its end-of-run numbers to `<dir>/<role>.json`.
    pub json_dir: Option<PathBuf>,
    /// Extra arguments of the controller (the fault-injection test hooks).
    pub controller_args: Vec<String>,
    /// `None`: start the built-in controller. `Some(s)`: external
    /// controller mode (`run --external-controller`): no controller
    /// process; the plant waits this long for one to attach.
    pub external_controller: Option<Duration>,
    /// The experiment's clock (what a dead controller means for the plant).
    pub clock: ClockMode,
    /// The exit code with which a child refuses the configuration.
    pub refusal_exit_code: i32,
    /// The run's identity: its id goes to every child as `--run-id`, its
    /// nonce in the environment ([`NONCE_ENV`]: argv is world-readable in
    /// `/proc`, the environment is not).
    pub run: Option<RunIdentity>,
}

impl Launch {
    /// The arguments of `role`'s process after the executable, `None` when
    /// it is not started (the recorder without a log).
    pub fn child_args(&self, role: Role) -> Option<Vec<OsString>> {
        let overrides = match role {
            Role::Recorder => self.recorder_overrides.as_ref()?,
            Role::Controller if self.external_controller.is_some() => return None,
            Role::Plant | Role::Controller => &self.overrides,
        };
        let mut a: Vec<OsString> = vec![
            role.subcommand().into(),
            "--config".into(),
            self.experiment.clone().into(),
        ];
        a.extend(overrides.iter().map(OsString::from));
        if let Some(r) = &self.run {
            a.push("--run-id".into());
            a.push(r.id.to_string().into());
        }
        if let Some(d) = &self.json_dir {
            a.push("--summary-json".into());
            a.push(d.join(format!("{role}.json")).into());
        }
        if role != Role::Recorder && self.recorder_overrides.is_some() {
            a.push("--wait-recorder".into());
        }
        if role == Role::Controller {
            a.extend(self.controller_args.iter().map(OsString::from));
        }
        if let (Role::Plant, Some(s)) = (role, self.external_controller) {
            a.push("--attach-timeout".into());
            a.push(s.as_secs_f64().to_string().into());
        }
        Some(a)
    }
}

/// What a child's unexpected exit means for the others (for the caller to
/// tell the user).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Notice {
    /// The controller stopped; a lockstep plant stops too.
    ControllerGoneLockstep,
    /// The controller stopped; the realtime plant goes on in safe mode and
    /// a controller started by hand re-attaches.
    ControllerGoneSafeMode,
    /// The plant stopped; the controller and the recorder get
    /// [`PLANT_GONE_GRACE`] to notice.
    PlantGone,
    /// The recorder stopped; the loops go on without a log.
    RecorderGone,
    /// The recorder failed before it was ready (the loops would wait for
    /// it in vain): the run stops.
    RecorderFailedAtStart,
}

/// The notice for `role` having failed, given which children still run;
/// `None` when there is nobody left it concerns.
pub fn notice_for(role: Role, clock: ClockMode, running: impl Fn(Role) -> bool) -> Option<Notice> {
    match role {
        Role::Controller if running(Role::Plant) => Some(match clock {
            ClockMode::Lockstep => Notice::ControllerGoneLockstep,
            ClockMode::Realtime => Notice::ControllerGoneSafeMode,
        }),
        Role::Plant if running(Role::Controller) || running(Role::Recorder) => {
            Some(Notice::PlantGone)
        }
        Role::Recorder if running(Role::Plant) => Some(Notice::RecorderGone),
        _ => None,
    }
}

/// How every child ended, in start order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunOutcome {
    pub children: Vec<(Role, ExitStatus)>,
    /// [`Launch::refusal_exit_code`].
    pub refusal_exit_code: i32,
}

impl RunOutcome {
    /// The children that did not exit 0 (a signal counts as a failure).
    pub fn failed(&self) -> Vec<Role> {
        self.children
            .iter()
            .filter(|(_, s)| !s.success())
            .map(|(r, _)| *r)
            .collect()
    }

    /// The children that refused the configuration.
    pub fn refused(&self) -> Vec<Role> {
        self.children
            .iter()
            .filter(|(_, s)| s.code() == Some(self.refusal_exit_code))
            .map(|(r, _)| *r)
            .collect()
    }
}

/// The launcher could not do its part.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("installing the signal handler")]
    Signal(#[source] std::io::Error),
    #[error("creating {path}")]
    JsonDir {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("locating the torqueloop executable")]
    Exe(#[source] std::io::Error),
    #[error("starting the {role} process")]
    Spawn {
        role: Role,
        #[source]
        source: std::io::Error,
    },
    #[error("waiting for a child")]
    Wait(#[source] std::io::Error),
}

/// The signal a child gets when `run` dies ([`PR_SET_PDEATHSIG`]): the
/// ordinary stop request.
///
/// [`PR_SET_PDEATHSIG`]: libc::PR_SET_PDEATHSIG
pub const PARENT_DEATH_SIGNAL: libc::c_int = libc::SIGTERM;

/// In the child between fork and exec (async-signal-safe calls only):
/// the parent-death signal, with the check that the parent did not die
/// before it was set (then the child was re-parented and `getppid()` is no
/// longer `parent`); SIGTTOU ignored; SIGINT/SIGTERM blocked, so that a
/// stop request that comes before the child's handler is in place waits
/// for it instead of killing the child (the handler unblocks them,
/// [`install_termination_handler`]). The disposition and the mask are kept
/// across exec.
fn child_setup(parent: libc::pid_t) -> std::io::Result<()> {
    // SAFETY: prctl/getppid/signal/sigprocmask are async-signal-safe; the
    // signal set is a local.
    unsafe {
        let mut stop: libc::sigset_t = core::mem::zeroed();
        libc::sigemptyset(&mut stop);
        libc::sigaddset(&mut stop, libc::SIGINT);
        libc::sigaddset(&mut stop, libc::SIGTERM);
        if libc::sigprocmask(libc::SIG_BLOCK, &stop, core::ptr::null_mut()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if libc::prctl(libc::PR_SET_PDEATHSIG, PARENT_DEATH_SIGNAL as libc::c_ulong) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if libc::getppid() != parent {
            // `run` is already gone: do not start at all.
            return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
        }
        libc::signal(libc::SIGTTOU, libc::SIG_IGN);
    }
    Ok(())
}

/// The recorder's "I am ready" pipe: the recorder (`record --ready-fd N`)
/// writes one byte once its subscribers and live view exist; end of file
/// without that byte means it never got there.
struct ReadyPipe {
    read: OwnedFd,
    /// `run`'s copy of the write end, closed once the recorder has its own.
    write: Option<OwnedFd>,
    ready: bool,
}

impl ReadyPipe {
    fn new() -> std::io::Result<Self> {
        let mut fds = [0 as libc::c_int; 2];
        // SAFETY: pipe2 fills two fds, owned from here on.
        if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC | libc::O_NONBLOCK) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: both fds are fresh and ours.
        let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
        Ok(Self {
            read,
            write: Some(write),
            ready: false,
        })
    }

    /// Reads what is there (never blocks); true once the byte arrived.
    fn poll(&mut self) -> bool {
        let mut b = [0u8; 8];
        // SAFETY: reading into a local buffer of that size.
        let n = unsafe { libc::read(self.read.as_raw_fd(), b.as_mut_ptr().cast(), b.len()) };
        self.ready |= n > 0;
        self.ready
    }
}

fn spawn(
    role: Role,
    args: &[OsString],
    ready_fd: Option<RawFd>,
    run: Option<&RunIdentity>,
) -> Result<Child, LaunchError> {
    let exe = std::env::current_exe().map_err(LaunchError::Exe)?;
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(exe);
    // Its own process group: a terminal's SIGINT reaches `run` alone.
    cmd.args(args).stdin(Stdio::null()).process_group(0);
    // The run's nonce in the environment, never in argv (world-readable).
    if let Some(r) = run {
        cmd.env(NONCE_ENV, r.nonce.to_hex());
    }
    // SAFETY: `child_setup` and fcntl are async-signal-safe; nothing
    // allocates.
    unsafe {
        cmd.pre_exec(move || {
            child_setup(parent)?;
            if let Some(fd) = ready_fd {
                // Keep the ready pipe's write end open across exec.
                if libc::fcntl(fd, libc::F_SETFD, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        })
    };
    let child = cmd
        .spawn()
        .map_err(|source| LaunchError::Spawn { role, source })?;
    kill_on_second_signal(child.id());
    Ok(child)
}

/// Start the children of `launch` and supervise them until every one has
/// exited (see the module documentation); `notify` hears of each child
/// that fails while the others go on. Installs the SIGINT/SIGTERM handler
/// it forwards from.
pub fn launch(
    launch: &Launch,
    notify: &mut dyn FnMut(Notice, &ExitStatus),
) -> Result<RunOutcome, LaunchError> {
    install_termination_handler().map_err(LaunchError::Signal)?;
    if let Some(d) = &launch.json_dir {
        std::fs::create_dir_all(d).map_err(|source| LaunchError::JsonDir {
            path: d.display().to_string(),
            source,
        })?;
    }
    let mut children: Vec<(Role, Child)> = Vec::new();
    let mut ready: Option<ReadyPipe> = None;
    for role in Role::ALL {
        let Some(mut args) = launch.child_args(role) else {
            continue;
        };
        let mut ready_fd = None;
        if role == Role::Recorder {
            let pipe = ReadyPipe::new().map_err(|source| LaunchError::Spawn { role, source })?;
            let fd = pipe.write.as_ref().map(AsRawFd::as_raw_fd);
            args.push("--ready-fd".into());
            args.push(fd.unwrap_or(-1).to_string().into());
            ready_fd = fd;
            ready = Some(pipe);
        }
        let spawned = spawn(role, &args, ready_fd, launch.run.as_ref());
        if let Some(p) = ready.as_mut() {
            p.write = None;
        }
        match spawned {
            Ok(c) => children.push((role, c)),
            Err(e) => {
                for (_, c) in children.iter_mut() {
                    let _ = c.kill();
                    let _ = c.wait();
                    forget_on_second_signal(c.id());
                }
                return Err(e);
            }
        }
    }
    let refusal = Some(launch.refusal_exit_code);
    let mut statuses: Vec<Option<ExitStatus>> = vec![None; children.len()];
    let mut stopping = false;
    let mut plant_gone_at: Option<Instant> = None;
    let mut recorder_failed_at_start = false;
    while statuses.iter().any(Option::is_none) {
        let mut newly = Vec::new();
        for (slot, (role, child)) in statuses.iter_mut().zip(children.iter_mut()) {
            if slot.is_some() {
                continue;
            }
            *slot = child.try_wait().map_err(LaunchError::Wait)?;
            if let Some(st) = slot {
                forget_on_second_signal(child.id());
                newly.push((*role, *st));
            }
        }
        let running = |who: Role| {
            children
                .iter()
                .zip(&statuses)
                .any(|((role, _), s)| *role == who && s.is_none())
        };
        for (role, st) in newly {
            if role == Role::Plant {
                plant_gone_at = Some(Instant::now());
            }
            if st.success() || stopping || st.code() == refusal {
                continue;
            }
            // Read after the exit was seen: a byte written before it is in
            // the pipe by now.
            if role == Role::Recorder && ready.as_mut().is_some_and(|p| !p.poll()) {
                recorder_failed_at_start = true;
                if running(Role::Plant) || running(Role::Controller) {
                    notify(Notice::RecorderFailedAtStart, &st);
                }
                continue;
            }
            if let Some(n) = notice_for(role, launch.clock, running) {
                notify(n, &st);
            }
        }
        // A signal to `run`, a child refusing the configuration, a recorder
        // failing at start, or the plant gone for too long: stop the others
        // (the recorder finalizes its file on SIGTERM).
        let refused = statuses.iter().flatten().any(|s| s.code() == refusal);
        let plant_overdue = plant_gone_at.is_some_and(|t| t.elapsed() > PLANT_GONE_GRACE);
        if (termination_requested() || refused || recorder_failed_at_start || plant_overdue)
            && !stopping
        {
            stopping = true;
            for (slot, (_, child)) in statuses.iter().zip(children.iter()) {
                if slot.is_none() {
                    // SAFETY: plain kill(2) on our own child's pid.
                    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                }
            }
        }
        std::thread::sleep(POLL);
    }
    Ok(RunOutcome {
        children: children
            .iter()
            .zip(statuses)
            .filter_map(|((role, _), s)| s.map(|s| (*role, s)))
            .collect(),
        refusal_exit_code: launch.refusal_exit_code,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    fn plan() -> Launch {
        Launch {
            experiment: PathBuf::from("exp.toml"),
            overrides: vec!["--duration".into(), "2".into()],
            recorder_overrides: Some(vec![
                "--duration".into(),
                "2".into(),
                "--out".into(),
                "runs/x.mcap".into(),
            ]),
            json_dir: Some(PathBuf::from("out")),
            controller_args: vec!["--inject-nan-after".into(), "5".into()],
            external_controller: None,
            clock: ClockMode::Realtime,
            refusal_exit_code: 2,
            run: None,
        }
    }

    #[test]
    fn roles_name_their_subcommand_and_files() {
        let names: Vec<_> = Role::ALL
            .iter()
            .map(|r| (r.subcommand(), r.name()))
            .collect();
        assert_eq!(
            names,
            [
                ("record", "recorder"),
                ("plant", "plant"),
                ("controller", "controller")
            ]
        );
        assert_eq!(Role::Recorder.to_string(), "recorder");
    }

    fn join(a: Vec<OsString>) -> String {
        let a: Vec<String> = a.iter().map(|s| s.to_string_lossy().into_owned()).collect();
        a.join(" ")
    }

    #[test]
    fn child_arguments() {
        let l = plan();
        let a = |r| join(l.child_args(r).unwrap());
        assert_eq!(
            a(Role::Recorder),
            "record --config exp.toml --duration 2 --out runs/x.mcap --summary-json out/recorder.json"
        );
        assert_eq!(
            a(Role::Plant),
            "plant --config exp.toml --duration 2 --summary-json out/plant.json --wait-recorder"
        );
        assert_eq!(
            a(Role::Controller),
            "controller --config exp.toml --duration 2 --summary-json out/controller.json \
             --wait-recorder --inject-nan-after 5"
        );
        let bare = Launch {
            recorder_overrides: None,
            json_dir: None,
            controller_args: vec![],
            ..plan()
        };
        assert_eq!(bare.child_args(Role::Recorder), None);
        assert_eq!(
            join(bare.child_args(Role::Controller).unwrap()),
            "controller --config exp.toml --duration 2"
        );
    }

    #[test]
    fn every_child_gets_the_run_id_on_its_command_line_but_not_the_nonce() {
        let run = RunIdentity::random();
        let l = Launch {
            run: Some(run),
            ..plan()
        };
        for role in Role::ALL {
            let a = join(l.child_args(role).unwrap());
            assert!(a.contains(&format!(" --run-id {} ", run.id)), "{role}: {a}");
            assert!(
                !a.contains(&run.nonce.to_hex()),
                "{role}: the nonce is not in argv"
            );
        }
    }

    #[test]
    fn an_external_controller_run_starts_no_controller_and_tells_the_plant_to_wait() {
        let l = Launch {
            external_controller: Some(Duration::from_secs(30)),
            ..plan()
        };
        assert_eq!(l.child_args(Role::Controller), None);
        assert_eq!(
            join(l.child_args(Role::Plant).unwrap()),
            "plant --config exp.toml --duration 2 --summary-json out/plant.json --wait-recorder \
             --attach-timeout 30"
        );
        assert!(l.child_args(Role::Recorder).is_some());
    }

    #[test]
    fn notices_depend_on_who_is_left() {
        use ClockMode::{Lockstep, Realtime};
        use Role::{Controller, Plant, Recorder};
        // (who failed, clock, who still runs, notice)
        let cases: [(Role, ClockMode, &[Role], Option<Notice>); 7] = [
            (
                Controller,
                Lockstep,
                &Role::ALL,
                Some(Notice::ControllerGoneLockstep),
            ),
            (
                Controller,
                Realtime,
                &[Plant],
                Some(Notice::ControllerGoneSafeMode),
            ),
            (Controller, Realtime, &[Recorder], None),
            (Plant, Realtime, &[Recorder], Some(Notice::PlantGone)),
            (Plant, Lockstep, &[], None),
            (Recorder, Realtime, &[Plant], Some(Notice::RecorderGone)),
            (Recorder, Realtime, &[Controller], None),
        ];
        for (role, clock, running, expected) in cases {
            assert_eq!(
                notice_for(role, clock, |r| running.contains(&r)),
                expected,
                "{role} failed, {clock:?}, {running:?} running"
            );
        }
    }

    #[test]
    fn failed_and_refused_children() {
        let code = |c: i32| ExitStatus::from_raw(c << 8);
        let killed = ExitStatus::from_raw(libc::SIGKILL);
        let o = RunOutcome {
            children: vec![
                (Role::Recorder, code(0)),
                (Role::Plant, code(2)),
                (Role::Controller, killed),
            ],
            refusal_exit_code: 2,
        };
        assert_eq!(o.failed(), [Role::Plant, Role::Controller]);
        assert_eq!(o.refused(), [Role::Plant]);
    }
}
