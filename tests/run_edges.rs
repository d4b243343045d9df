//! The edges of a `torqueloop run` as a user meets them (issue 23, items 1
//! and 7), with real processes:
//!
//! - Ctrl-C typed at a terminal: a real pty whose line discipline sends
//!   SIGINT to the terminal's foreground process group (not a kill() of one
//!   PID): exit 0, every child's summary printed once, the log finalized;
//! - a second Ctrl-C kills a hung run, children included;
//! - SIGKILL of `run`: its children notice (parent-death signal) and stop
//!   cleanly, the recorder finalizing the log;
//! - `--live` on a port in use is bad input (exit 2, the address named)
//!   before anything runs, for `run` and for `record`; a recorder that
//!   fails at start stops the run at once instead of leaving the loops to
//!   time out.
//!
//! Every test copies a shipped experiment under its own name (pid + tag)
//! and holds the serial lock (the realtime loops pin themselves to cores 0
//! and 1).

mod common;

use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{NO_WATCHDOG, StateProbe, experiment_copy, scratch_dir, serial, wait_until};

const EXE: &str = env!("CARGO_BIN_EXE_torqueloop");
const CONFIG: &str = "planar2r_pd_gravity.toml";

/// A pseudo-terminal: the master end for the test, the slave end for the
/// process that gets it as its controlling terminal.
struct Pty {
    master: std::fs::File,
    slave: OwnedFd,
}

fn openpty() -> Pty {
    let (mut m, mut s) = (-1, -1);
    // SAFETY: openpty fills two fds; the name, termios and winsize
    // pointers may be null (default settings: ISIG on, ^C is VINTR).
    let r = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    for fd in [m, s] {
        // SAFETY: fcntl on our own fresh fds: no child inherits them
        // (the slave reaches the child only as its dup2'ed stdio).
        unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
    }
    // SAFETY: both fds are fresh and owned from here on.
    unsafe {
        Pty {
            master: std::fs::File::from_raw_fd(m),
            slave: OwnedFd::from_raw_fd(s),
        }
    }
}

/// A process on a terminal, as a shell starts it: a new session whose
/// controlling terminal is the pty, so the process is in the terminal's
/// foreground process group (its children too, unless they leave it).
struct OnTerminal {
    child: Child,
    master: std::fs::File,
    /// Everything written to the terminal so far.
    output: Arc<Mutex<Vec<u8>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl OnTerminal {
    fn start(args: &[&str], dir: &Path) -> Self {
        let Pty { master, slave } = openpty();
        let mut cmd = Command::new(EXE);
        cmd.args(args)
            .current_dir(dir)
            .stdin(Stdio::from(slave.try_clone().unwrap()))
            .stdout(Stdio::from(slave.try_clone().unwrap()))
            .stderr(Stdio::from(slave));
        // SAFETY: setsid and ioctl are async-signal-safe; fd 0 is the pty
        // slave by now (std sets up stdio before the pre_exec hooks).
        unsafe {
            cmd.pre_exec(|| {
                if libc::setsid() < 0 || libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            })
        };
        let child = cmd.spawn().expect("torqueloop starts on the pty");
        // Our copies of the slave end close with `cmd`: the master reads
        // EOF/EIO once every process on the terminal has exited.
        drop(cmd);
        let output = Arc::new(Mutex::new(Vec::new()));
        let (out, mut from) = (output.clone(), master.try_clone().unwrap());
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            // Until EIO (no slave open any more) or EOF.
            while let Ok(n @ 1..) = from.read(&mut buf) {
                out.lock().unwrap().extend_from_slice(&buf[..n]);
            }
        });
        Self {
            child,
            master,
            output,
            reader: Some(reader),
        }
    }

    /// Types Ctrl-C: the line discipline sends SIGINT to the foreground
    /// process group.
    fn ctrl_c(&mut self) {
        self.master.write_all(&[0x03]).unwrap();
        self.master.flush().unwrap();
    }

    /// Waits (at most `limit`, a guard against a hang) for the process.
    fn wait(&mut self, limit: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    /// What was written to the terminal, once every process on it has
    /// closed it (at most 10 s), with the pty's CR LF as LF and without the
    /// echo of the typed Ctrl-C (`^C`).
    fn text(&mut self) -> String {
        if let Some(r) = self.reader.take() {
            let t0 = Instant::now();
            while !r.is_finished() && t0.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(10));
            }
            if r.is_finished() {
                r.join().unwrap();
            }
        }
        let b = self.output.lock().unwrap().clone();
        String::from_utf8_lossy(&b)
            .replace('\r', "")
            .replace("^C", "")
    }
}

impl Drop for OnTerminal {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The children of `pid` (started by its main thread) with their command
/// lines.
fn children(pid: u32) -> Vec<(u32, String)> {
    let list =
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default();
    list.split_whitespace()
        .filter_map(|c| c.parse::<u32>().ok())
        .map(|c| {
            let cmd = std::fs::read(format!("/proc/{c}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default();
            (c, cmd)
        })
        .collect()
}

/// The pid of `run`'s child `subcommand` ("record", "plant", "controller").
fn child_pid(run: u32, subcommand: &str) -> u32 {
    let mut found = None;
    assert!(
        wait_until(Duration::from_secs(20), || {
            found = children(run)
                .into_iter()
                .find(|(_, cmd)| cmd.split_whitespace().nth(1) == Some(subcommand))
                .map(|(pid, _)| pid);
            found.is_some()
        }),
        "run {run} has no {subcommand} child: {:?}",
        children(run)
    );
    found.unwrap()
}

/// The process has exited: gone, or a zombie not yet reaped by whoever
/// inherited it.
fn exited(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // "pid (comm) S …": the state follows the last ')'.
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with(['Z', 'X'])),
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a process this test started (directly or via
    // `run`).
    unsafe { libc::kill(pid as i32, sig) };
}

/// SIGKILLs the processes (children of `run` a test found) still there
/// when it ends, passed or failed.
struct Leftovers(Vec<u32>);

impl Drop for Leftovers {
    fn drop(&mut self) {
        for &pid in &self.0 {
            if !exited(pid) {
                kill(pid, libc::SIGKILL);
            }
        }
    }
}

/// Lines of `out` that start with `prefix` and contain `part`.
fn lines_with<'a>(out: &'a str, prefix: &str, part: &str) -> Vec<&'a str> {
    out.lines()
        .filter(|l| l.starts_with(prefix) && l.contains(part))
        .collect()
}

/// Each child's end-of-run summary appears exactly once.
fn assert_each_summary_once(out: &str) {
    for (prefix, part) in [
        ("plant: ", " ticks ("),
        ("controller: ", " commands"),
        ("record: ", " messages to "),
    ] {
        let found = lines_with(out, prefix, part);
        assert_eq!(found.len(), 1, "{prefix}…{part}… once: {found:?}\n{out}");
    }
}

/// `torqueloop analyze --json LOG`: the run's figures as JSON.
fn analyze(log: &Path) -> serde_json::Value {
    let o = Command::new(EXE)
        .args(["analyze", "--json"])
        .arg(log)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "analyze {}: {}",
        log.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// The log was finalized: `analyze` finds its MCAP summary (and reads the
/// run), and the summary indexes the plant's end-of-run numbers.
fn assert_finalized_with_summary(log: &Path) {
    let a = analyze(log);
    assert_eq!(a["finalized"], serde_json::json!(true), "{a:#}");
    assert!(a["ticks"].as_u64().is_some_and(|t| t > 0), "{a:#}");
    let bytes = std::fs::read(log).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("a summary section");
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|i| i.name.clone())
        .collect();
    assert!(
        names.iter().any(|n| n == "torqueloop.summary.plant"),
        "no plant summary in {}: {names:?}",
        log.display()
    );
}

/// A 60 s realtime run of the planar arm (no watchdog: a loaded machine's
/// late commands must not end it in safe mode), with its log in `dir`.
fn long_run(dir: &Path, tag: &str) -> (PathBuf, String, PathBuf) {
    let (cfg, name) = experiment_copy(dir, CONFIG, tag, NO_WATCHDOG);
    let log = dir.join(format!("{tag}.mcap"));
    (cfg, name, log)
}

fn run_args<'a>(cfg: &'a Path, log: &'a Path) -> Vec<&'a str> {
    vec![
        "run",
        cfg.to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration",
        "60",
        "--out",
        log.to_str().unwrap(),
    ]
}

/// Waits until the plant of `name` has ticked a while (its states, read
/// from shared memory like the recorder does).
fn wait_ticking(name: &str) {
    StateProbe::attach(name).wait_for("tick 300", |s| s.seq >= 300);
}

#[test]
fn ctrl_c_at_a_terminal_stops_the_run_cleanly() {
    let _g = serial();
    let dir = scratch_dir("edges-ctrlc");
    let (cfg, name, log) = long_run(&dir, "ctrlc");
    let mut run = OnTerminal::start(&run_args(&cfg, &log), &dir);
    let _left = Leftovers(
        ["record", "plant", "controller"]
            .map(|c| child_pid(run.child.id(), c))
            .to_vec(),
    );
    wait_ticking(&name);
    let t0 = Instant::now();
    run.ctrl_c();
    let status = run.wait(Duration::from_secs(20));
    let took = t0.elapsed();
    let out = run.text();
    let status = status.unwrap_or_else(|| panic!("run did not stop after Ctrl-C:\n{out}"));
    eprintln!("Ctrl-C at the terminal: run exited {status:?} after {took:?}");
    assert_eq!(status.code(), Some(0), "{out}");
    assert!(
        out.contains("run: recorder exit code 0, plant exit code 0, controller exit code 0"),
        "{out}"
    );
    assert_each_summary_once(&out);
    assert!(
        lines_with(&out, "plant: ", " ticks (")[0].ends_with(", interrupted"),
        "{out}"
    );
    assert_finalized_with_summary(&log);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_second_ctrl_c_kills_a_hung_run_with_its_children() {
    let _g = serial();
    let dir = scratch_dir("edges-hung");
    let (cfg, name, log) = long_run(&dir, "hung");
    let mut run = OnTerminal::start(&run_args(&cfg, &log), &dir);
    let run_pid = run.child.id();
    let recorder = child_pid(run_pid, "record");
    let _left = Leftovers(vec![
        recorder,
        child_pid(run_pid, "plant"),
        child_pid(run_pid, "controller"),
    ]);
    wait_ticking(&name);
    // A recorder that hangs: it never gets to handle its stop request.
    kill(recorder, libc::SIGSTOP);
    run.ctrl_c();
    // The loops stop; `run` waits on for the recorder.
    assert!(
        wait_until(Duration::from_secs(20), || children(run_pid)
            .iter()
            .all(|(pid, _)| *pid == recorder)),
        "the loops did not stop: {:?}",
        children(run_pid)
    );
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        run.child.try_wait().unwrap().is_none(),
        "run did not wait for its hung recorder"
    );
    assert!(!exited(recorder));
    // The second Ctrl-C ends it all.
    run.ctrl_c();
    let status = run.wait(Duration::from_secs(10));
    let out = run.text();
    let status = status.unwrap_or_else(|| panic!("a second Ctrl-C did not end run:\n{out}"));
    assert_eq!(status.signal(), Some(libc::SIGINT), "{status:?}\n{out}");
    assert!(
        wait_until(Duration::from_secs(5), || exited(recorder)),
        "the hung recorder {recorder} was left behind"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sigkill_of_run_stops_its_children_cleanly() {
    let _g = serial();
    let dir = scratch_dir("edges-kill9");
    let (cfg, name, log) = long_run(&dir, "kill9");
    let mut run = Command::new(EXE)
        .args(run_args(&cfg, &log))
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let kids = ["record", "plant", "controller"].map(|c| child_pid(run.id(), c));
    let _left = Leftovers(kids.to_vec());
    wait_ticking(&name);
    run.kill().unwrap(); // SIGKILL
    let t0 = Instant::now();
    run.wait().unwrap();
    let gone = wait_until(Duration::from_secs(20), || kids.iter().all(|&p| exited(p)));
    let took = t0.elapsed();
    eprintln!("SIGKILL of run: its children were gone after {took:?}");
    assert!(gone, "children left running: {kids:?}");
    assert!(took < Duration::from_secs(2), "the children took {took:?}");
    // Their output (the pipes were `run`'s and so theirs).
    let mut out = String::new();
    run.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let mut err = String::new();
    run.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let all = format!("{out}\n{err}");
    assert_each_summary_once(&out);
    assert!(
        lines_with(&out, "plant: ", " ticks (")[0].ends_with(", interrupted"),
        "{all}"
    );
    // The plant stopped with its final state, in normal (not safe) mode,
    // and the recorder logged it and finalized the file.
    assert!(out.contains("ended in normal mode"), "{all}");
    assert_finalized_with_summary(&log);
    let a = analyze(&log);
    assert_eq!(a["complete"], serde_json::json!(true), "{a:#}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn live_on_a_port_in_use_is_refused_before_anything_runs() {
    let _g = serial();
    let dir = scratch_dir("edges-port");
    let (cfg, _) = experiment_copy(&dir, CONFIG, "port", NO_WATCHDOG);
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = held.local_addr().unwrap();
    let named = format!("live view address {addr} cannot be served");
    for sub in ["run", "record"] {
        let log = dir.join(format!("{sub}.mcap"));
        let mut c = Command::new(EXE);
        match sub {
            "run" => c.arg("run").arg(&cfg),
            _ => c.arg("record").arg("--config").arg(&cfg),
        };
        let o = c
            .args(["--duration", "1", "--live", &addr.to_string()])
            .arg("--out")
            .arg(&log)
            .current_dir(&dir)
            .output()
            .unwrap();
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        assert_eq!(o.status.code(), Some(2), "{sub}: {out}\n{err}");
        assert!(err.contains(&named), "{sub}: {err}");
        assert!(err.contains("in use"), "{sub}: {err}");
        // Nothing ran: no child, no log.
        assert!(!out.contains("ticks"), "{sub}: {out}");
        assert!(!log.exists(), "{sub} created {}", log.display());
    }
    drop(held);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_recorder_that_fails_at_start_stops_the_run_at_once() {
    let _g = serial();
    let dir = scratch_dir("edges-recfail");
    let (cfg, _, log) = long_run(&dir, "recfail");
    // The live view's port is free when `run` checks it and taken (by
    // this test) once the recorder exists, before the recorder binds it:
    // the recorder fails at start, after `run`'s check.
    for attempt in 0..5 {
        let port = {
            let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            free.local_addr().unwrap().port()
        };
        let addr = format!("127.0.0.1:{port}");
        let mut args = run_args(&cfg, &log);
        args.extend(["--live", &addr]);
        let t0 = Instant::now();
        let mut run = Command::new(EXE)
            .args(&args)
            .current_dir(&dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let kids = ["record", "plant", "controller"].map(|c| child_pid(run.id(), c));
        let _left = Leftovers(kids.to_vec());
        let Ok(_held) = std::net::TcpListener::bind(&addr) else {
            // The recorder was faster: try again with another port.
            eprintln!("attempt {attempt}: the recorder bound {addr} first");
            kill(run.id(), libc::SIGTERM);
            let _ = run.wait();
            continue;
        };
        let limit = Duration::from_secs(30);
        while run.try_wait().unwrap().is_none() {
            assert!(t0.elapsed() < limit, "run did not stop within {limit:?}");
            std::thread::sleep(Duration::from_millis(5));
        }
        let took = t0.elapsed();
        let o = run.wait_with_output().unwrap();
        let all = format!(
            "{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        eprintln!(
            "a recorder failing at start: run exited {:?} after {took:?}\n{all}",
            o.status
        );
        // Its own check (bad input, exit 2) or the bind (exit 3) failed.
        let code = o.status.code();
        assert!(matches!(code, Some(2 | 3)), "{all}");
        assert!(all.contains(&addr), "the address is named: {all}");
        assert!(
            all.contains("the recorder failed at start")
                || all.contains("recorder refused the configuration"),
            "{all}"
        );
        // The loops were stopped (exit 0) at once, not left to give up
        // waiting for the recorder (10 s, then they fail).
        assert!(
            all.contains("plant exit code 0, controller exit code 0"),
            "{all}"
        );
        assert!(took < Duration::from_secs(8), "{took:?}\n{all}");
        std::fs::remove_dir_all(&dir).ok();
        return;
    }
    panic!("the recorder bound its port before the test in every attempt");
}
