//! Effort limits of a logged run, from the robot file the recorder attached.
//!
//! The recorder attaches the robot file (`.urdf` or robot `.toml`) and, for
//! a robot TOML that points to a URDF, that URDF too, under their file
//! names. A URDF attachment is parsed in memory; a robot TOML is loaded
//! through the crate's loader with its `urdf = "…"` pointing to the
//! attached copy (written to a private temporary directory). If only the
//! TOML is attached, its URDF is looked up next to the robot file's path
//! recorded in `torqueloop.run` (and the source says so). The limits are
//! matched to the log's joints by name. Anything missing or failing gives an
//! explanation instead of limits; the analysis then draws no limit lines.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::model::Model;
use crate::model::robot_file::load_robot_toml_str;
use crate::model::urdf::load_urdf_str;

/// An attached file.
#[derive(Clone, Debug)]
pub struct AttachedFile {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// Effort limit per joint of `joints` [N·m or N] (`inf`: unbounded) and a
/// description of where they came from; Err explains why there are none.
pub fn effort_limits(
    attachments: &[AttachedFile],
    robot_file: Option<&str>,
    joints: &[String],
) -> Result<(Vec<f64>, String), String> {
    let wanted = robot_file
        .and_then(|p| Path::new(p).file_name())
        .map(|n| n.to_string_lossy().into_owned());
    let robot = match &wanted {
        Some(name) => attachments.iter().find(|a| &a.name == name),
        None => attachments
            .iter()
            .find(|a| a.name.ends_with(".urdf"))
            .or_else(|| attachments.iter().find(|a| is_robot_toml(a))),
    }
    .ok_or_else(|| match &wanted {
        Some(n) => format!("the robot file {n} is not attached to the log"),
        None => "no robot file is attached to the log".to_string(),
    })?;
    let (model, how) = load_attached(robot, attachments, robot_file.map(Path::new))?;
    let mut out = Vec::with_capacity(joints.len());
    for j in joints {
        let i = model
            .joint_index(j)
            .ok_or_else(|| format!("joint {j} of the log is not in the attached {}", robot.name))?;
        out.push(model.joints[i].limits.effort);
    }
    Ok((out, format!("the attached robot file {}{how}", robot.name)))
}

fn is_robot_toml(a: &AttachedFile) -> bool {
    a.name.ends_with(".toml") && toml_urdf(&a.data).is_some_and(|(robot, _)| robot)
}

/// (has a `[robot]` table, its `urdf = "…"`) of a robot TOML.
fn toml_urdf(data: &[u8]) -> Option<(bool, Option<String>)> {
    let t = std::str::from_utf8(data)
        .ok()?
        .parse::<toml::Table>()
        .ok()?;
    let robot = t.get("robot").and_then(|r| r.as_table());
    let urdf = robot
        .and_then(|r| r.get("urdf"))
        .or_else(|| t.get("urdf"))
        .and_then(|u| u.as_str())
        .map(str::to_string);
    Some((robot.is_some(), urdf))
}

/// The model of the attached robot file and a note on where its URDF came
/// from (empty: everything was attached).
fn load_attached(
    robot: &AttachedFile,
    all: &[AttachedFile],
    original: Option<&Path>,
) -> Result<(Model, String), String> {
    let text = std::str::from_utf8(&robot.data)
        .map_err(|_| format!("the attached {} is not UTF-8", robot.name))?;
    let fail =
        |e: crate::model::ModelError| format!("the attached {} does not load: {e}", robot.name);
    if robot.name.ends_with(".urdf") {
        return load_urdf_str(text, &robot.name)
            .and_then(|b| b.build())
            .map(|m| (m, String::new()))
            .map_err(fail);
    }
    if !robot.name.ends_with(".toml") || !safe_name(&robot.name) {
        return Err(format!(
            "{} is neither a .urdf nor a robot .toml",
            robot.name
        ));
    }
    let stem = robot.name.trim_end_matches(".toml");
    let urdf = toml_urdf(&robot.data).and_then(|(_, u)| u);
    let attached_urdf = urdf.as_deref().and_then(|u| {
        let name = Path::new(u).file_name()?.to_str()?;
        all.iter().find(|a| a.name == name)
    });
    match (&urdf, attached_urdf) {
        (Some(_), Some(a)) => {
            // The TOML resolves `urdf` relative to its directory: give it a
            // directory holding the attached copy, under a plain name.
            let dir = TempDir::new().map_err(|e| format!("temporary directory: {e}"))?;
            std::fs::write(dir.0.join("robot.urdf"), &a.data)
                .map_err(|e| format!("temporary file: {e}"))?;
            let mut t: toml::Table = text
                .parse()
                .map_err(|e| format!("the attached {}: {e}", robot.name))?;
            if let Some(r) = t.get_mut("robot").and_then(|r| r.as_table_mut()) {
                r.insert("urdf".into(), toml::Value::String("robot.urdf".into()));
            }
            load_robot_toml_str(&t.to_string(), &robot.name, &dir.0, stem)
                .map(|m| (m, String::new()))
                .map_err(fail)
        }
        (Some(u), None) => {
            // Only the TOML is attached: its URDF from where the run found it.
            let dir = original.and_then(Path::parent).ok_or_else(|| {
                format!(
                    "the URDF {u} of the attached {} is not attached",
                    robot.name
                )
            })?;
            load_robot_toml_str(text, &robot.name, dir, stem)
                .map(|m| (m, format!(" with {u} from {} (not attached)", dir.display())))
                .map_err(|e| {
                    format!(
                        "the URDF {u} of the attached {} is not attached and does not load from {}: {e}",
                        robot.name,
                        dir.display()
                    )
                })
        }
        (None, _) => load_robot_toml_str(text, &robot.name, Path::new("."), stem)
            .map(|m| (m, String::new()))
            .map_err(fail),
    }
}

/// A plain file name (no directories, not hidden).
fn safe_name(n: &str) -> bool {
    !n.is_empty()
        && !n.starts_with('.')
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || "._-+".contains(c))
}

struct TempDir(PathBuf);

impl TempDir {
    fn new() -> std::io::Result<Self> {
        static N: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let p = std::env::temp_dir().join(format!(
            "torqueloop-analyze-{}-{nanos}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p)?;
        Ok(Self(p))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::robot_file::load_model;

    fn attach(rel: &str) -> AttachedFile {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
        AttachedFile {
            name: p.file_name().unwrap().to_string_lossy().into_owned(),
            media_type: String::new(),
            data: std::fs::read(&p).unwrap(),
        }
    }

    #[test]
    fn limits_from_attached_toml_and_urdf() {
        let files = [
            attach("configs/robots/panda.toml"),
            attach("configs/robots/panda.urdf"),
        ];
        let model =
            load_model(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robots/panda.toml"))
                .unwrap();
        let names: Vec<String> = model.joints.iter().rev().map(|j| j.name.clone()).collect();
        let (lim, src) = effort_limits(&files, Some("/somewhere/else/panda.toml"), &names).unwrap();
        let want: Vec<f64> = model.joints.iter().rev().map(|j| j.limits.effort).collect();
        assert_eq!(lim, want);
        assert!(src.contains("panda.toml"));
        let (lim2, _) = effort_limits(&files[1..], None, &names).unwrap();
        assert_eq!(lim2, want);
        assert!(
            effort_limits(&files[..1], Some("x/panda.toml"), &names).is_err(),
            "URDF missing"
        );
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robots/panda.toml");
        let (lim3, src3) = effort_limits(&files[..1], here.to_str(), &names).unwrap();
        assert_eq!(lim3, want);
        assert!(src3.contains("not attached"), "{src3}");
        assert!(effort_limits(&files, Some("ur5.toml"), &names).is_err());
        assert!(effort_limits(&files, None, &["nope".to_string()]).is_err());
    }
}
