//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use torqueloop::ipc::{Endpoint, StateMsg, StateSubscriber, state_flags};
use torqueloop::model::Model;

/// Path of a file relative to the repository root.
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// Whether the tests run under CI (`CI=true`, as .ci/run's runner sets it).
pub fn in_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| v == "true")
}

/// A test (or part of one) that cannot run on this machine: under CI that
/// fails the test; elsewhere the caller skips it, and this says so loudly.
pub fn cannot_run(why: &str) {
    assert!(!in_ci(), "CI=true, and this test cannot run here: {why}");
    eprintln!("\n*** SKIPPED (not under CI): {why} ***\n");
}

/// One of the shipped robots from `configs/robots/<name>.toml`.
pub fn robot(name: &str) -> Model {
    let path = repo_path(&format!("configs/robots/{name}.toml"));
    torqueloop::model::robot_file::load_model(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The four shipped robots.
pub const ROBOTS: [&str; 4] = ["planar2r", "puma560", "panda", "ur5"];

/// A deterministic pseudo-random vector in `[lo, hi)` (splitmix64), so test
/// inputs need no RNG crate and are the same on every run.
pub fn pseudo_random(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// The reference README's normwise comparison: returns `(index, error,
/// scale)` of the largest `|got − want|` (NaN counts as infinite) with
/// `scale = max(1, max|want|)`; the check is `error ≤ tol · scale`.
pub fn normwise_error(got: &[f64], want: &[f64]) -> (usize, f64, f64) {
    let scale = want.iter().fold(1.0f64, |s, x| s.max(x.abs()));
    let (mut worst, mut err) = (0, 0.0f64);
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        if e.is_nan() || e > err {
            (worst, err) = (k, if e.is_nan() { f64::INFINITY } else { e });
        }
    }
    (worst, err, scale)
}

/// Copy `configs/<file>` into `dir` as `<tag>.toml`, named
/// `f<pid>_<tag>`, with its robot path made absolute and `extra` appended
/// (e.g. a `[safety]` table). Returns (path, experiment name).
pub fn experiment_copy(dir: &Path, file: &str, tag: &str, extra: &str) -> (PathBuf, String) {
    let text = std::fs::read_to_string(repo_path(&format!("configs/{file}"))).unwrap();
    let name = format!("f{}_{tag}", std::process::id());
    let robots = repo_path("configs/robots");
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with("name = ") {
            out.push_str(&format!("name = \"{name}\"\n"));
        } else if line.starts_with("robot = ") {
            out.push_str(&line.replace("\"robots/", &format!("\"{}/", robots.display())));
            out.push('\n');
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str(extra);
    let path = dir.join(format!("{tag}.toml"));
    std::fs::write(&path, out).unwrap();
    (path, name)
}

/// A `[safety]` table for tests of something other than the watchdog: a
/// realtime run on a loaded machine may miss a run of commands near its
/// end, which past the watchdog (default 20 ms) ends it in safe mode (exit
/// 3). Misses are still counted and logged; only safe mode is kept out.
pub const NO_WATCHDOG: &str = "\n[safety]\nwatchdog_ticks = 4000000000\n";

/// A fresh scratch directory `torqueloop-<tag>-<pid>` under the temp dir.
pub fn scratch_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("torqueloop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `torqueloop-<tag>-<pid>` under the temp dir, kept for the life of the
/// test binary (tests share what is in it). Nothing removes it when the
/// binary exits, so the directories of earlier binaries whose process is
/// gone are removed here.
pub fn shared_scratch_dir(tag: &str) -> PathBuf {
    let tmp = std::env::temp_dir();
    let prefix = format!("torqueloop-{tag}-");
    // Without /proc every process would look gone.
    let entries = Path::new("/proc/self")
        .exists()
        .then(|| std::fs::read_dir(&tmp).ok())
        .flatten();
    for e in entries.into_iter().flatten().flatten() {
        let name = e.file_name();
        let pid = name.to_str().and_then(|n| n.strip_prefix(&prefix));
        if let Some(pid) = pid.and_then(|p| p.parse::<u32>().ok())
            && !Path::new(&format!("/proc/{pid}")).exists()
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
    // An earlier process with this pid left its files: not ours.
    let d = tmp.join(format!("{prefix}{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The plant's "N missed commands" figure.
pub fn missed_commands(stdout: &str) -> u64 {
    stdout
        .lines()
        .filter(|l| l.starts_with("plant: "))
        .find_map(|l| {
            l.split(", ")
                .find_map(|p| p.strip_suffix(" missed commands"))
                .and_then(|n| n.parse().ok())
        })
        .expect("missed commands in the plant summary")
}

/// `configs/<name>.toml` loaded for a lockstep run of `duration` s.
pub fn lockstep_experiment(name: &str, duration: f64) -> torqueloop::config::Experiment {
    use torqueloop::config::{ClockMode, Experiment, Overrides};
    let o = Overrides {
        clock: Some(ClockMode::Lockstep),
        duration: Some(duration),
        ..Overrides::default()
    };
    Experiment::load(&repo_path(&format!("configs/{name}.toml")), &o)
        .unwrap_or_else(|e| panic!("{e}"))
}

static SERIAL: Mutex<()> = Mutex::new(());

/// Held by each test of a binary that runs processes with real-time loops,
/// so that one at a time runs them: the loops pin themselves to cores 0 and
/// 1, and two runs at once take the cores from each other (and from their
/// recorders).
pub fn serial() -> MutexGuard<'static, ()> {
    // iceoryx2 notes "no config file loaded" at Warn (as in main.rs)
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Wait until `f` holds (polling), at most `limit`.
pub fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    f()
}

/// The newest state the plant of an experiment published, read by the test
/// itself from the state blackboard: a reader like the recorder's, which
/// takes no part in the loop (the plant's monitor watches writers only).
pub struct StateProbe {
    states: StateSubscriber,
    _endpoint: Endpoint,
}

impl StateProbe {
    /// Attach to the one run of `experiment`, waiting (at most 20 s: a
    /// guard against a hang) for its plant to create its services.
    pub fn attach(experiment: &str) -> Self {
        let run = torqueloop::ipc::run::join_run(experiment, None, Duration::from_secs(20))
            .unwrap_or_else(|e| panic!("{e}"));
        Self::attach_run(experiment, run.id)
    }

    /// Attach to run `run` of `experiment`.
    pub fn attach_run(experiment: &str, run: torqueloop::ipc::RunId) -> Self {
        let endpoint = Endpoint::builder(experiment)
            .run(run)
            .node_name("probe")
            .events(false)
            .create()
            .unwrap_or_else(|e| panic!("{e}"));
        let states = endpoint
            .state_subscriber()
            .unwrap_or_else(|e| panic!("{e}"));
        Self {
            states,
            _endpoint: endpoint,
        }
    }

    /// The newest state (None before the plant's first).
    pub fn newest(&self) -> Option<StateMsg> {
        self.states.peek()
    }

    /// Waits (polling, at most 20 s: a guard against a hang, not a timing
    /// bound) until the newest state satisfies `f`, and returns it.
    pub fn wait_for(&self, what: &str, f: impl Fn(&StateMsg) -> bool) -> StateMsg {
        let mut last = None;
        let found = wait_until(Duration::from_secs(20), || {
            last = self.newest();
            last.as_ref().is_some_and(&f)
        });
        let newest = last.map(|s| (s.seq, s.flags));
        assert!(
            found,
            "no state with {what}; the newest (seq, flags): {newest:?}"
        );
        last.unwrap()
    }
}

/// The state's safe-mode flag.
pub fn in_safe_mode(s: &StateMsg) -> bool {
    s.flags & state_flags::SAFE_MODE != 0
}
