//! The recorder's output file (`experiment.out` or `--out`): resolved and
//! checked to be creatable when the experiment is loaded, so that a run
//! does not fail at its end; [`check_new_log`] then refuses, before
//! anything runs, a log that would replace an existing file.
//!
//! * The file's `out` is relative to the experiment file's directory and
//!   may not climb out of it: an absolute path or a `..` component is
//!   refused (an experiment file from elsewhere must not make a run write
//!   anywhere the user can). `--out` on the command line may name any path.
//! * An `out` that names a directory (an existing one, or a path ending in
//!   `/`) gets a new file in it: `<experiment>.mcap`, else the first free
//!   `<experiment>-N.mcap`.
//! * The recorder creates the log as a new file (`O_CREAT | O_EXCL |
//!   O_NOFOLLOW`, [`crate::log::writer::McapLog::create`]): never through a
//!   symlink, never over an existing file, unless `--force`
//!   (`McapLog::replace`: a new file next to it, renamed over it).

use std::path::{Component, Path, PathBuf};

use super::error::{ConfigError, Source};

/// The output file: `--out` (`flag`) as given, else `experiment.out`
/// (`file`, relative, no `..`) relative to the experiment's directory
/// `base`; a directory gets a new file named after `experiment`; either
/// checked by [`check_output`].
pub(super) fn resolve(
    flag: Option<&PathBuf>,
    file: Option<PathBuf>,
    experiment: &str,
    base: &Path,
    src: &Source,
) -> Result<Option<PathBuf>, ConfigError> {
    const KEYS: [&str; 2] = ["experiment", "out"];
    match (flag, file) {
        (Some(o), _) => {
            let o = in_directory(o, experiment);
            check_output(&o).map_err(|m| src.flag("--out", &KEYS, m))?;
            Ok(Some(o))
        }
        (None, Some(o)) => {
            check_relative(&o).map_err(|m| src.invalid(&KEYS, m))?;
            let o = in_directory(&base.join(o), experiment);
            check_output(&o).map_err(|m| src.invalid(&KEYS, m))?;
            Ok(Some(o))
        }
        (None, None) => Ok(None),
    }
}

/// An experiment file's `out` stays below the file's directory.
fn check_relative(out: &Path) -> Result<(), String> {
    let shown = out.display();
    if out.is_absolute() {
        return Err(format!(
            "{shown:?} is an absolute path: an experiment file's out is relative to its              directory (give --out for any other place)"
        ));
    }
    if out.components().any(|c| c == Component::ParentDir) {
        return Err(format!(
            "{shown:?} climbs out of the experiment's directory with `..`: an experiment              file's out stays below its directory (give --out for any other place)"
        ));
    }
    Ok(())
}

/// `path`, or for a directory (existing, or written with a trailing `/`)
/// a new file in it: `<experiment>.mcap`, else the first free
/// `<experiment>-N.mcap`.
fn in_directory(path: &Path, experiment: &str) -> PathBuf {
    let trailing = path.as_os_str().as_encoded_bytes().last() == Some(&b'/');
    if !(trailing || path.is_dir()) {
        return path.to_path_buf();
    }
    let free = |p: &PathBuf| std::fs::symlink_metadata(p).is_err();
    let first = path.join(format!("{experiment}.mcap"));
    if free(&first) {
        return first;
    }
    (2u32..)
        .map(|n| path.join(format!("{experiment}-{n}.mcap")))
        .find(free)
        .unwrap_or(first)
}

/// The recorder's output file must be creatable: a file name whose
/// nearest existing ancestor is a directory in which a file can be created
/// (checked by creating and removing a probe file; missing directories
/// below it are created by the recorder). Whether a file is already there
/// is [`check_new_log`]'s question, asked by the processes that create the
/// log (`run`, `record`), not by the loops, which load the same experiment
/// while the recorder may already have created it.
fn check_output(path: &Path) -> Result<(), String> {
    let shown = path.display();
    if path.as_os_str().is_empty() || path.file_name().is_none() {
        return Err(format!(
            "{shown:?} is not a file name: expected the path of an .mcap file"
        ));
    }
    if let Ok(meta) = std::fs::symlink_metadata(path)
        && meta.is_dir()
    {
        return Err(format!(
            "{shown} exists and is a directory: expected the path of an .mcap file"
        ));
    }
    let mut dir = path.parent().unwrap_or(Path::new("."));
    if dir.as_os_str().is_empty() {
        dir = Path::new(".");
    }
    let mut existing = dir;
    while std::fs::symlink_metadata(existing).is_err() {
        match existing.parent() {
            Some(p) if !p.as_os_str().is_empty() => existing = p,
            _ => {
                existing = Path::new(".");
                break;
            }
        }
    }
    match std::fs::metadata(existing) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            return Err(format!(
                "cannot create {shown}: {} is not a directory",
                existing.display()
            ));
        }
        Err(e) => {
            return Err(format!(
                "cannot create {shown}: {}: {e}",
                existing.display()
            ));
        }
    }
    let probe = existing.join(format!(".torqueloop-probe-{}", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(format!(
            "cannot create {shown}: cannot create a file in {}: {e}",
            existing.display()
        )),
    }
}

/// Whether the log may be created at `path` now: nothing there, or, with
/// `force`, a regular file or a symlink (replaced by a rename, never
/// written through). The message names the path.
pub fn check_new_log(path: &Path, force: bool) -> Result<(), String> {
    let shown = path.display();
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(format!("cannot create the log {shown}: {e}")),
        Ok(m) if m.is_dir() => Err(format!(
            "the log {shown} exists and is a directory: expected the path of an .mcap file"
        )),
        Ok(m) if !force => Err(format!(
            "the log {shown} exists{}: it is never overwritten; give --force to replace it, or another --out",
            if m.file_type().is_symlink() {
                " (a symlink, which is never followed)"
            } else {
                ""
            }
        )),
        Ok(m) if m.is_file() || m.file_type().is_symlink() => Ok(()),
        Ok(_) => Err(format!(
            "the log {shown} exists and is not a regular file: --force replaces only a file              or a symlink"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_paths_are_checked() {
        let dir = std::env::temp_dir().join(format!("torqueloop-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(check_output(&dir.join("run.mcap")).is_ok());
        assert!(check_output(&dir.join("new/sub/run.mcap")).is_ok());
        assert!(check_output(&file).is_ok());
        let e = check_output(&file.join("run.mcap")).unwrap_err();
        assert!(e.contains("is not a directory"), "{e}");
        let e = check_output(&file.join("a/b.mcap")).unwrap_err();
        assert!(e.contains("is not a directory"), "{e}");
        let e = check_output(&dir).unwrap_err();
        assert!(e.contains("is a directory"), "{e}");
        let e = check_output(Path::new("/proc/nope/x.mcap")).unwrap_err();
        assert!(e.contains("cannot create a file in"), "{e}");
        // no probe file is left behind
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1);
        // an existing file or symlink only with force, never a directory
        assert!(check_new_log(&dir.join("new.mcap"), false).is_ok());
        let e = check_new_log(&file, false).unwrap_err();
        assert!(e.contains("exists") && e.contains("--force"), "{e}");
        assert!(check_new_log(&file, true).is_ok());
        let link = dir.join("link.mcap");
        std::os::unix::fs::symlink("/nonexistent/target", &link).unwrap();
        let e = check_new_log(&link, false).unwrap_err();
        assert!(e.contains("a symlink, which is never followed"), "{e}");
        assert!(check_new_log(&link, true).is_ok());
        assert!(check_new_log(&dir, true).unwrap_err().contains("directory"));
        // a directory gets a new file named after the experiment
        assert_eq!(in_directory(&dir, "x"), dir.join("x.mcap"));
        std::fs::write(dir.join("x.mcap"), "").unwrap();
        assert_eq!(in_directory(&dir, "x"), dir.join("x-2.mcap"));
        let slash = PathBuf::from(format!("{}/sub/", dir.display()));
        assert_eq!(in_directory(&slash, "x"), slash.join("x.mcap"));
        assert_eq!(in_directory(&file, "x"), file);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_out_stays_below_the_experiment_directory() {
        assert!(check_relative(Path::new("runs/x.mcap")).is_ok());
        assert!(check_relative(Path::new("./x.mcap")).is_ok());
        let e = check_relative(Path::new("/tmp/x.mcap")).unwrap_err();
        assert!(e.contains("absolute"), "{e}");
        let e = check_relative(Path::new("runs/../../x.mcap")).unwrap_err();
        assert!(e.contains("`..`"), "{e}");
    }
}
