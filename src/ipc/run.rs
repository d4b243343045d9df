//! A run's identity: the [`RunId`] that its service names carry
//! (`torqueloop/<exp>/<run>/…`, [`super::names`]), so that two runs of one
//! experiment never meet, and the secret [`Nonce`] that every telemetry
//! batch, report and acknowledgement of the run carries, so that the
//! recorder accepts only its own run's publishers (docs/SECURITY.md).
//!
//! `torqueloop run` draws both and hands them to its children: the run id
//! as `--run-id` (argv), the nonce in the environment variable
//! [`NONCE_ENV`] (argv is world-readable in `/proc`, the environment is
//! not). A plant started by hand without `--run-id` draws its own and
//! prints the id. Every plant writes a run file
//! `<iceoryx2 root>/runs/<exp>.<run>` (0600, in the private root of
//! [`super::user`]) with its PID and the nonce, removed when it exits: a
//! controller or recorder started by hand reads the nonce there, and
//! [`resolve`] names the plant's PID when several runs exist.

use std::fmt;
use std::io::Write as _;
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::str::FromStr;

use super::error::IpcError;
use super::names::{SERVICE_PREFIX, Svc, validate_experiment_name};

/// Environment variable in which `run` hands the run's [`Nonce`] (32 hex
/// digits) to its children.
pub const NONCE_ENV: &str = "TORQUELOOP_RUN_NONCE";

/// `len` random bytes from the kernel (getrandom(2), i.e. /dev/urandom's
/// pool; it blocks only before the pool is first initialised at boot).
fn random_bytes<const N: usize>() -> [u8; N] {
    let mut b = [0u8; N];
    let mut filled = 0;
    while filled < N {
        // SAFETY: getrandom(2) into the unfilled tail of our own buffer.
        let r = unsafe { libc::getrandom(b[filled..].as_mut_ptr().cast(), N - filled, 0) };
        if r > 0 {
            filled += r as usize;
        } else if std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
            // getrandom(2) exists since Linux 3.17; without it the run
            // cannot have a secret.
            panic!("getrandom(2) failed: {}", std::io::Error::last_os_error());
        }
    }
    b
}

/// The identity of one run of an experiment: 64 random bits, written as
/// 16 lowercase hex digits in service names and on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RunId(pub u64);

impl RunId {
    /// A fresh random run id.
    pub fn random() -> Self {
        Self(u64::from_ne_bytes(random_bytes::<8>()))
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

/// A run id that is not 1 to 16 hex digits.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a run id (16 hex digits, as `run` and the plant print it)")]
pub struct BadRunId(pub String);

impl FromStr for RunId {
    type Err = BadRunId;
    fn from_str(s: &str) -> Result<Self, BadRunId> {
        let ok = (1..=16).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_hexdigit());
        ok.then(|| u64::from_str_radix(s, 16).ok())
            .flatten()
            .map(RunId)
            .ok_or_else(|| BadRunId(s.to_string()))
    }
}

/// The run's secret: 128 random bits. Carried in every telemetry batch,
/// report and acknowledgement; never on a command line.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct Nonce(pub [u64; 2]);

impl fmt::Debug for Nonce {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Nonce(…)") // a secret stays out of debug output
    }
}

impl Nonce {
    /// A fresh random nonce (never all zeros: zero is what a sender
    /// without a nonce would send).
    pub fn random() -> Self {
        loop {
            let b = random_bytes::<16>();
            let n = Self([
                u64::from_ne_bytes(b[..8].try_into().unwrap_or_default()),
                u64::from_ne_bytes(b[8..].try_into().unwrap_or_default()),
            ]);
            if n != Self::default() {
                return n;
            }
        }
    }

    /// 32 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        format!("{:016x}{:016x}", self.0[0], self.0[1])
    }

    /// The inverse of [`to_hex`](Self::to_hex).
    pub fn from_hex(s: &str) -> Option<Self> {
        if s.len() != 32 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        let a = u64::from_str_radix(&s[..16], 16).ok()?;
        let b = u64::from_str_radix(&s[16..], 16).ok()?;
        Some(Self([a, b])).filter(|n| *n != Self::default())
    }

    /// The nonce `run` handed down in [`NONCE_ENV`], if any (a malformed
    /// one is an error: it would make every batch look foreign).
    pub fn from_env() -> Result<Option<Self>, IpcError> {
        match std::env::var(NONCE_ENV) {
            Err(_) => Ok(None),
            Ok(v) => Self::from_hex(v.trim()).map(Some).ok_or(IpcError::RunFile {
                path: format!("${NONCE_ENV}"),
                reason: "not 32 hex digits".into(),
            }),
        }
    }
}

/// A run: its id and its nonce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunIdentity {
    pub id: RunId,
    pub nonce: Nonce,
}

impl RunIdentity {
    /// A fresh identity (what `run`, or a plant without `--run-id`, draws).
    pub fn random() -> Self {
        Self {
            id: RunId::random(),
            nonce: Nonce::random(),
        }
    }

    /// The identity of the run `id` of `experiment` for a process that
    /// joins it: the nonce from [`NONCE_ENV`] if `run` handed one down,
    /// else from the plant's run file.
    pub fn join(experiment: &str, id: RunId) -> Result<Self, IpcError> {
        let nonce = match Nonce::from_env()? {
            Some(n) => n,
            None => read_run_file(experiment, id)?.nonce,
        };
        Ok(Self { id, nonce })
    }
}

/// What a plant's run file says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunFileContents {
    pub pid: u32,
    pub nonce: Nonce,
}

/// `<iceoryx2 root>/runs/<exp>.<run>`.
pub fn run_file_path(experiment: &str, id: RunId) -> PathBuf {
    super::user::root_dir()
        .join("runs")
        .join(format!("{experiment}.{id}"))
}

/// The plant's run file; removed when dropped.
#[derive(Debug)]
pub struct RunFile {
    path: PathBuf,
}

impl RunFile {
    /// Write the run file of `run` (0600, not following a symlink, not
    /// replacing another's: a file of an earlier plant whose PID is gone
    /// is replaced).
    pub fn create(experiment: &str, run: &RunIdentity) -> Result<Self, IpcError> {
        validate_experiment_name(experiment)?;
        super::user::config()?; // the root exists and is private
        let dir = super::user::root_dir().join("runs");
        super::user::check_private_dir(&dir)?;
        let path = run_file_path(experiment, run.id);
        let err = |reason: String| IpcError::RunFile {
            path: path.display().to_string(),
            reason,
        };
        if let Ok(old) = read_file(&path)
            && !std::path::Path::new(&format!("/proc/{}", old.pid)).exists()
        {
            let _ = std::fs::remove_file(&path);
        }
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| err(format!("cannot create it: {e}")))?;
        writeln!(
            f,
            "pid {}\nnonce {}",
            std::process::id(),
            run.nonce.to_hex()
        )
        .map_err(|e| err(format!("cannot write it: {e}")))?;
        Ok(Self { path })
    }

    /// Where it is.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

impl Drop for RunFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn read_file(path: &std::path::Path) -> Result<RunFileContents, String> {
    let meta = std::fs::symlink_metadata(path).map_err(|e| e.to_string())?;
    if !meta.file_type().is_file() {
        return Err("not a regular file".into());
    }
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let field = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(k).map(str::trim))
            .ok_or(format!("no `{}` line", k.trim()))
    };
    let pid = field("pid ")?
        .parse()
        .map_err(|_| "a bad pid line".to_string())?;
    let nonce = Nonce::from_hex(field("nonce ")?).ok_or("a bad nonce line")?;
    Ok(RunFileContents { pid, nonce })
}

/// The run file of run `id` of `experiment`.
pub fn read_run_file(experiment: &str, id: RunId) -> Result<RunFileContents, IpcError> {
    let path = run_file_path(experiment, id);
    read_file(&path).map_err(|reason| IpcError::RunFile {
        path: path.display().to_string(),
        reason: format!(
            "{reason} (a plant of this run writes it; a controller or recorder \
             started by hand needs it for the run's nonce)"
        ),
    })
}

/// The runs of `experiment` whose services exist now (a run's state
/// service exists while its plant, or anybody else attached, runs),
/// sorted. Not real-time safe.
pub fn runs_of(experiment: &str) -> Result<Vec<RunId>, IpcError> {
    use iceoryx2::service::Service as _;
    validate_experiment_name(experiment)?;
    let prefix = format!("{SERVICE_PREFIX}/{experiment}/");
    let mut out = Vec::new();
    Svc::list(super::user::config()?, |details| {
        let name = details.static_details.name().as_str();
        if let Some(id) = name
            .strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix("/state"))
            .filter(|id| id.len() == 16)
            .and_then(|id| id.parse::<RunId>().ok())
        {
            out.push(id);
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| IpcError::setup("listing services", e))?;
    out.sort();
    out.dedup();
    Ok(out)
}

/// How often [`join_run`] looks for its run.
const JOIN_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// The identity of the run a joining process (a controller, a recorder)
/// attaches to: run `id`, or without it *the* run of `experiment`
/// ([`resolve`]), waiting up to `wait` for it to appear (its plant may
/// start after it); the nonce as [`RunIdentity::join`] finds it (waiting
/// for the plant's run file too). [`IpcError::SeveralRuns`] at once; after
/// `wait` the last error ([`IpcError::NoRun`] or the missing run file).
/// Not real-time safe.
pub fn join_run(
    experiment: &str,
    id: Option<RunId>,
    wait: std::time::Duration,
) -> Result<RunIdentity, IpcError> {
    let t0 = std::time::Instant::now();
    loop {
        let attempt = id
            .map_or_else(|| resolve(experiment), Ok)
            .and_then(|id| RunIdentity::join(experiment, id));
        match attempt {
            Ok(r) => return Ok(r),
            Err(IpcError::NoRun { .. } | IpcError::RunFile { .. }) if t0.elapsed() < wait => {
                std::thread::sleep(JOIN_POLL);
            }
            Err(e) => return Err(e),
        }
    }
}

/// The one run of `experiment` (for a process that attaches by experiment
/// name alone): [`IpcError::NoRun`] if none runs, [`IpcError::SeveralRuns`]
/// (listing each run id with its plant's PID) if several do.
pub fn resolve(experiment: &str) -> Result<RunId, IpcError> {
    // A crashed plant's services stay listed until somebody removes its
    // dead node: iceoryx2 does that when a node is created.
    let name = iceoryx2::node::node_name::NodeName::new("torqueloop-discovery")
        .map_err(|e| IpcError::setup("node name", e))?;
    let _cleaner = super::user::node(&name, true, "node creation (run discovery)")?;
    let runs = runs_of(experiment)?;
    match runs.as_slice() {
        [] => Err(IpcError::NoRun {
            experiment: experiment.to_string(),
        }),
        [one] => Ok(*one),
        many => Err(IpcError::SeveralRuns {
            experiment: experiment.to_string(),
            runs: many
                .iter()
                .map(|id| match read_run_file(experiment, *id) {
                    Ok(f) => format!("--run-id {id} (plant PID {})", f.pid),
                    Err(_) => format!("--run-id {id} (plant PID unknown)"),
                })
                .collect(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_print_as_16_hex_digits_and_parse_back() {
        let id = RunId(0x00ab_cdef_0123_4567);
        assert_eq!(id.to_string(), "00abcdef01234567");
        assert_eq!("00abcdef01234567".parse::<RunId>(), Ok(id));
        assert_eq!("ABC".parse::<RunId>(), Ok(RunId(0xabc)));
        for bad in ["", "xyz", "00abcdef012345670", "-1", "+1"] {
            assert!(bad.parse::<RunId>().is_err(), "{bad:?}");
        }
        assert_ne!(RunId::random(), RunId::random());
    }

    #[test]
    fn nonces_are_random_128_bit_hex_and_never_zero() {
        let a = Nonce::random();
        assert_ne!(a, Nonce::random());
        assert_ne!(a, Nonce::default());
        assert_eq!(a.to_hex().len(), 32);
        assert_eq!(Nonce::from_hex(&a.to_hex()), Some(a));
        assert_eq!(Nonce::from_hex(&"0".repeat(32)), None);
        assert_eq!(Nonce::from_hex("abc"), None);
        assert!(!format!("{a:?}").contains(&a.to_hex()[..8]));
    }

    #[test]
    fn the_run_file_holds_pid_and_nonce_0600_and_goes_away() {
        use std::os::unix::fs::MetadataExt;
        let exp = format!("runfile_{}", std::process::id());
        let run = RunIdentity::random();
        let f = RunFile::create(&exp, &run).unwrap();
        let m = std::fs::symlink_metadata(f.path()).unwrap();
        assert_eq!(m.mode() & 0o777, 0o600);
        let c = read_run_file(&exp, run.id).unwrap();
        assert_eq!((c.pid, c.nonce), (std::process::id(), run.nonce));
        assert_eq!(RunIdentity::join(&exp, run.id).unwrap().nonce, run.nonce);
        assert!(
            RunFile::create(&exp, &run).is_err(),
            "a live plant's file is kept"
        );
        let path = f.path().to_path_buf();
        drop(f);
        assert!(!path.exists());
        let e = read_run_file(&exp, run.id).unwrap_err();
        assert!(e.is_bad_input(), "{e}");
    }
}
