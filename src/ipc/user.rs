//! Where iceoryx2 keeps its state: a private directory and a `/dev/shm`
//! prefix of this user's own, so that other local users can neither
//! delete nor pre-create a run's files (docs/SECURITY.md).
//!
//! iceoryx2's defaults (`/tmp/iceoryx2`, prefix `iox2_`) are shared by every
//! user of the machine: whoever creates `/tmp/iceoryx2` first owns it, and
//! the global management segment `/dev/shm/iox2_node.….global_mgmt` is
//! created 0666 (iceoryx2 0.10 hard-codes `enable_global_access(true)` for
//! it, `node/global_management_segment.rs`). Every torqueloop process
//! therefore builds its nodes from [`config`] through [`node`]:
//!
//! * root path `$TORQUELOOP_IPC_ROOT`, else `$XDG_RUNTIME_DIR/torqueloop`,
//!   else `/tmp/torqueloop-<uid>`: created 0700, and before every use
//!   checked with `lstat` (a symlink is refused, not followed) to be a
//!   directory owned by this user with no group or other permission bits
//!   ([`check_private_dir`]); otherwise [`IpcError::UnsafeIpcRoot`] (exit 2);
//! * `/dev/shm` prefix `tl<uid>_` ([`prefix`]);
//! * after a node exists, its global management segment is checked to be
//!   owned by this user and its mode is set to 0600 ([`secure_global_mgmt`]).
//!   iceoryx2 creates every other shared-memory segment 0600 itself.
//!
//! The Python client (python/torqueloop_client) computes the same root and
//! prefix; docs/PROTOCOL.md §2 states them for other clients.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, node_name::NodeName};
use iceoryx2::prelude::SemanticString as _;

use super::error::IpcError;
use super::names::Svc;

/// Environment variable that names the iceoryx2 root directory instead of
/// the default (tests, or a user who wants it elsewhere). It gets the same
/// checks.
pub const ROOT_ENV: &str = "TORQUELOOP_IPC_ROOT";

/// Where shared-memory segments live on Linux (`shm_open`).
pub const SHM_DIR: &str = "/dev/shm";

/// The effective user id.
pub fn uid() -> u32 {
    // SAFETY: geteuid cannot fail.
    unsafe { libc::geteuid() }
}

/// The `/dev/shm` name prefix of this user's runs: `tl<uid>_`.
pub fn prefix() -> String {
    format!("tl{}_", uid())
}

/// The iceoryx2 root directory this process uses (not yet checked): see
/// the module documentation.
pub fn root_dir() -> PathBuf {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = env(ROOT_ENV) {
        return p;
    }
    match env("XDG_RUNTIME_DIR") {
        Some(x) if x.is_absolute() => x.join("torqueloop"),
        _ => PathBuf::from(format!("/tmp/torqueloop-{}", uid())),
    }
}

/// What is wrong with a would-be private directory, from its `lstat`
/// metadata: `None` when it is a real directory owned by `uid` with no
/// group/other permission bits.
pub fn private_dir_problem(meta: &std::fs::Metadata, uid: u32) -> Option<String> {
    let ft = meta.file_type();
    if ft.is_symlink() {
        return Some("it is a symbolic link (not followed)".into());
    }
    if !ft.is_dir() {
        return Some("it is not a directory".into());
    }
    if meta.uid() != uid {
        return Some(format!(
            "it belongs to user {}, not to this user ({uid})",
            meta.uid()
        ));
    }
    let mode = meta.mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Some(format!(
            "its mode is {mode:04o}: group or others have access (must be 0700)"
        ));
    }
    None
}

/// Create `dir` 0700 if it does not exist, then check it
/// ([`private_dir_problem`]); a directory another user made, a symlink or
/// a group/world-accessible mode is refused, never repaired.
pub fn check_private_dir(dir: &Path) -> Result<(), IpcError> {
    let refuse = |reason: String| IpcError::UnsafeIpcRoot {
        path: dir.display().to_string(),
        reason,
    };
    if !dir.is_absolute() {
        return Err(refuse("it is not an absolute path".into()));
    }
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(refuse(format!("it cannot be created: {e}"))),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|e| refuse(format!("lstat: {e}")))?;
    match private_dir_problem(&meta, uid()) {
        Some(reason) => Err(refuse(reason)),
        None => Ok(()),
    }
}

/// The iceoryx2 configuration of this user's runs (see the module
/// documentation), built once per process; the root directory is checked
/// on every call. Every node of torqueloop is built with it ([`node`]).
pub fn config() -> Result<&'static Config, IpcError> {
    static CONFIG: OnceLock<Result<Config, String>> = OnceLock::new();
    let root = root_dir();
    check_private_dir(&root)?;
    CONFIG
        .get_or_init(|| build_config(&root, &prefix()))
        .as_ref()
        .map_err(|reason| IpcError::UnsafeIpcRoot {
            path: root.display().to_string(),
            reason: reason.clone(),
        })
}

fn build_config(root: &Path, prefix: &str) -> Result<Config, String> {
    let mut cfg = Config::global_config().clone();
    // iceoryx2 joins paths as strings: the root needs its trailing '/'.
    let mut r = root.as_os_str().as_bytes().to_vec();
    if r.last() != Some(&b'/') {
        r.push(b'/');
    }
    let path = iceoryx2::prelude::Path::new(&r)
        .map_err(|e| format!("not usable as an iceoryx2 root path: {e:?}"))?;
    cfg.global.set_root_path(&path);
    cfg.global.prefix = iceoryx2::prelude::FileName::new(prefix.as_bytes())
        .map_err(|e| format!("prefix {prefix:?} refused by iceoryx2: {e:?}"))?;
    Ok(cfg)
}

/// Build a node named `name` with [`config`]; `cleanup_on_creation`:
/// iceoryx2's silent dead-node cleanup inside `create` (the endpoint turns
/// it off to report cleanups itself). Secures the global management
/// segment ([`secure_global_mgmt`]). The one place a torqueloop node is
/// built.
pub fn node(name: &NodeName, cleanup_on_creation: bool, what: &str) -> Result<Node<Svc>, IpcError> {
    let mut cfg = config()?.clone();
    cfg.global.node.cleanup_dead_nodes_on_creation = cleanup_on_creation;
    let node = NodeBuilder::new()
        .name(name)
        .config(&cfg)
        .create::<Svc>()
        .map_err(|e| IpcError::setup(what, e))?;
    secure_global_mgmt(Path::new(SHM_DIR), &prefix())?;
    Ok(node)
}

/// Every `<dir>/<prefix>…global_mgmt` segment must belong to this user;
/// it is set to 0600 (iceoryx2 creates it 0666). One that another user
/// made (pre-created to break or spy on this user's runs) is refused.
pub fn secure_global_mgmt(dir: &Path, prefix: &str) -> Result<(), IpcError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(()); // no /dev/shm: iceoryx2 keeps it elsewhere
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let n = name.as_bytes();
        if !(n.starts_with(prefix.as_bytes()) && n.ends_with(b".global_mgmt")) {
            continue;
        }
        let path = e.path();
        let refuse = |reason: String| IpcError::UnsafeIpcRoot {
            path: path.display().to_string(),
            reason,
        };
        let c = CString::new(path.as_os_str().as_bytes())
            .map_err(|_| refuse("a NUL in its name".into()))?;
        // SAFETY: open(2) of a NUL-terminated path, without following a
        // symlink; the descriptor is closed below.
        let fd = unsafe {
            libc::open(
                c.as_ptr(),
                libc::O_RDONLY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(refuse(format!(
                "cannot be opened: {}",
                std::io::Error::last_os_error()
            )));
        }
        // SAFETY: fstat/fchmod/close on the descriptor opened above.
        let outcome = unsafe {
            let mut st: libc::stat = core::mem::zeroed();
            let r = if libc::fstat(fd, &mut st) != 0 {
                Err(format!("fstat: {}", std::io::Error::last_os_error()))
            } else if st.st_uid != uid() {
                Err(format!(
                    "it belongs to user {}, not to this user ({}); remove it",
                    st.st_uid,
                    uid()
                ))
            } else if st.st_mode & 0o077 != 0 && libc::fchmod(fd, 0o600) != 0 {
                Err(format!("fchmod 0600: {}", std::io::Error::last_os_error()))
            } else {
                Ok(())
            };
            libc::close(fd);
            r
        };
        outcome.map_err(refuse)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tl-user-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_new_root_is_made_0700_and_accepted() {
        let d = scratch("new");
        check_private_dir(&d).unwrap();
        let m = std::fs::symlink_metadata(&d).unwrap();
        assert_eq!(m.mode() & 0o777, 0o700);
        assert_eq!(m.uid(), uid());
        check_private_dir(&d).expect("the second use accepts it");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_group_or_world_accessible_root_is_refused() {
        let d = scratch("mode");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = check_private_dir(&d).unwrap_err();
        assert!(matches!(e, IpcError::UnsafeIpcRoot { .. }), "{e:?}");
        assert!(e.to_string().contains("0777"), "{e}");
        assert!(e.is_bad_input());
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o750)).unwrap();
        assert!(
            check_private_dir(&d).is_err(),
            "group access is refused too"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_symlinked_or_non_directory_root_is_refused() {
        let d = scratch("link");
        let target = scratch("link-target");
        std::fs::create_dir(&target).unwrap();
        std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::symlink(&target, &d).unwrap();
        let e = check_private_dir(&d).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        std::fs::remove_file(&d).unwrap();
        std::fs::write(&d, b"x").unwrap();
        assert!(
            check_private_dir(&d)
                .unwrap_err()
                .to_string()
                .contains("not a directory")
        );
        std::fs::remove_file(&d).unwrap();
        std::fs::remove_dir_all(&target).unwrap();
    }

    #[test]
    fn a_root_of_another_user_is_refused() {
        // The check itself, on the metadata of a directory owned by us,
        // asked for another uid: what another user's directory looks like.
        let d = scratch("owner");
        check_private_dir(&d).unwrap();
        let m = std::fs::symlink_metadata(&d).unwrap();
        let other = m.uid().wrapping_add(1);
        let why = private_dir_problem(&m, other).expect("refused");
        assert!(
            why.contains(&format!("belongs to user {}", m.uid())),
            "{why}"
        );
        // As root, a real directory of another user (nobody = 65534).
        if uid() == 0 {
            // SAFETY: chown(2) of our own scratch directory.
            let c = CString::new(d.as_os_str().as_bytes()).unwrap();
            assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
            let e = check_private_dir(&d).unwrap_err();
            assert!(e.to_string().contains("belongs to user 65534"), "{e}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_global_mgmt_segment_is_made_0600_and_a_foreign_one_refused() {
        let d = scratch("shm");
        std::fs::create_dir(&d).unwrap();
        let seg = d.join("tlx_node.0_10_0.global_mgmt");
        std::fs::write(&seg, b"").unwrap();
        std::fs::set_permissions(&seg, std::fs::Permissions::from_mode(0o666)).unwrap();
        let other = d.join("iox2_node.0_10_0.global_mgmt");
        std::fs::write(&other, b"").unwrap();
        std::fs::set_permissions(&other, std::fs::Permissions::from_mode(0o666)).unwrap();
        secure_global_mgmt(&d, "tlx_").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().mode() & 0o777;
        assert_eq!(mode(&seg), 0o600);
        assert_eq!(mode(&other), 0o666, "another prefix is left alone");
        if uid() == 0 {
            let c = CString::new(seg.as_os_str().as_bytes()).unwrap();
            // SAFETY: chown(2) of our own scratch file.
            assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
            let e = secure_global_mgmt(&d, "tlx_").unwrap_err();
            assert!(e.to_string().contains("belongs to user 65534"), "{e}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_config_uses_the_private_root_and_the_user_prefix() {
        let cfg = config().unwrap();
        let root = cfg.global.root_path().to_string();
        assert!(
            root.starts_with(&root_dir().display().to_string()),
            "{root}"
        );
        assert_eq!(cfg.global.prefix.to_string(), prefix());
        assert!(prefix().starts_with("tl") && prefix().ends_with('_'));
    }
}
