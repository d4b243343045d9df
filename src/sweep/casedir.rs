//! A case's directory `runs/<sweep>/<case id>/` and what its files mean.
//!
//! | file | written | meaning |
//! |---|---|---|
//! | `config.toml` | before the case runs | the resolved configuration (`torqueloop run` it to repeat the case) |
//! | `run.mcap` | renamed into place when the run ended | the log (`keep = "log"`; a failed case keeps it too) |
//! | `summary.json` | last, atomically | `analyze --json` of the log: **the case is done** |
//! | `failed.json` | atomically, instead of the summary | the case failed: `reason`, exit code, stderr's tail |
//!
//! Every file is written to a temporary name in the same directory,
//! fsynced and renamed, so a killed study never leaves a file that a resume
//! would take for a finished case; the log is written as
//! `run.mcap.part-<pid>` while the case runs.

use std::io::Write;
use std::path::{Path, PathBuf};

pub const CONFIG: &str = "config.toml";
pub const LOG: &str = "run.mcap";
pub const SUMMARY: &str = "summary.json";
pub const FAILED: &str = "failed.json";
/// Figures the sweep adds to `analyze`'s (settling time, overshoot).
pub const FIGURES: &str = "figures.json";

/// Where a case stands on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Done,
    Failed,
    Pending,
}

/// The case's status: done if its summary exists, failed if its failure
/// record does, else pending.
pub fn status(dir: &Path) -> Status {
    if dir.join(SUMMARY).is_file() {
        Status::Done
    } else if dir.join(FAILED).is_file() {
        Status::Failed
    } else {
        Status::Pending
    }
}

/// The directory of case `id` in the study directory `out`.
pub fn dir(out: &Path, id: &str) -> PathBuf {
    out.join(id)
}

/// Writes `bytes` to `path` atomically: a temporary file in the same
/// directory, fsync, rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map_or("file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let r = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// Removes what an earlier, killed attempt left: temporary files and
/// partial logs (names [`write_atomic`] and the runner use).
pub fn remove_leftovers(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if (n.starts_with('.') && n.contains(".tmp-")) || n.starts_with("run.mcap.part-") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_follows_the_files_and_writes_are_atomic() {
        let d = std::env::temp_dir().join(format!("tl-casedir-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        assert_eq!(status(&d), Status::Pending);
        std::fs::write(d.join(".summary.json.tmp-1"), "{").unwrap();
        std::fs::write(d.join("run.mcap.part-7"), "x").unwrap();
        assert_eq!(
            status(&d),
            Status::Pending,
            "a temporary file is not a summary"
        );
        remove_leftovers(&d);
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0);
        write_atomic(&d.join(FAILED), b"{}").unwrap();
        assert_eq!(status(&d), Status::Failed);
        write_atomic(&d.join(SUMMARY), b"{}").unwrap();
        assert_eq!(status(&d), Status::Done);
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            2,
            "no temporary file left"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
