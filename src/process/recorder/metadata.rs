//! The metadata of a run's log: machine, model, contact frames and the
//! files attached.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::Experiment;
use crate::log::writer::McapLog;
use crate::model::Model;

/// Machine facts recorded in the log's metadata.
pub fn machine_metadata() -> BTreeMap<String, String> {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("unknown")
        .trim()
        .to_string();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mut m = BTreeMap::new();
    m.insert(
        "kernel".into(),
        read("/proc/sys/kernel/osrelease").trim().to_string(),
    );
    m.insert(
        "kernel_version".into(),
        read("/proc/sys/kernel/version").trim().to_string(),
    );
    m.insert(
        "hostname".into(),
        read("/proc/sys/kernel/hostname").trim().to_string(),
    );
    m.insert("cpu_model".into(), cpu_model);
    m.insert("cores".into(), cores.to_string());
    let preempt_rt = std::path::Path::new("/sys/kernel/realtime").exists();
    m.insert("preempt_rt".into(), preempt_rt.to_string());
    m
}

/// The `.hgrm` file of `source`'s `metric` for the log at `out`:
/// `<dir>/<stem>.<source>.<metric>.hgrm`.
pub fn hgrm_path(out: &Path, source: &str, metric: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{source}.{metric}.hgrm"))
}

/// The contact planes' touching frames (`contact_frames`, comma-separated,
/// plane order) and the sensor frame (`sensor_frame`, also the frame id of
/// `/sensor/wrench`) of `exp`, when it has them.
pub(super) fn contact_metadata<W: std::io::Write + std::io::Seek>(
    exp: &Experiment,
    log: &mut McapLog<W>,
    run: &mut BTreeMap<String, String>,
) {
    let frames = &exp.plant_model.frames;
    if !exp.environment.is_empty() {
        let names: Vec<&str> = exp
            .environment
            .planes
            .iter()
            .map(|p| frames[p.frame].name.as_str())
            .collect();
        run.insert("contact_frames".into(), names.join(","));
        run.insert("tool_planes".into(), tool_planes(exp));
        if let Some(p) = exp.controller.force_directions() {
            // row-major 3×3, world axes
            let rows: Vec<[f64; 3]> = (0..3).map(|r| [p[(r, 0)], p[(r, 1)], p[(r, 2)]]).collect();
            run.insert(
                "force_directions".into(),
                serde_json::json!(rows).to_string(),
            );
        }
    }
    if let Some(f) = exp.sensor_frame {
        run.insert("sensor_frame".into(), frames[f].name.clone());
        log.set_sensor_frame(&frames[f].name);
    }
}

/// The planes touched by the tool (`tool_planes`, comma-separated plane
/// indices): those whose touching frame is on the end-effector frame's body
/// or a body beyond it — the force a force law regulates
/// (`analysis::contact`'s force error), unlike e.g. the elbow on a second
/// surface.
pub(super) fn tool_planes(exp: &Experiment) -> String {
    let m = &exp.plant_model;
    let ee = m.frames[m.ee_frame].parent;
    let on_tool = |frame: usize| {
        let mut j = m.frames[frame].parent;
        loop {
            if j == ee {
                return true;
            }
            match j {
                Some(k) => j = m.joints[k].parent,
                None => return false,
            }
        }
    };
    let planes = exp.environment.planes.iter().enumerate();
    let idx: Vec<String> = planes
        .filter(|(_, p)| on_tool(p.frame))
        .map(|(i, _)| i.to_string())
        .collect();
    idx.join(",")
}

pub(super) fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The robot file and, for a robot TOML that names a URDF, that URDF.
pub(super) fn robot_files(robot: &Path) -> Vec<PathBuf> {
    let mut out = vec![robot.to_path_buf()];
    if robot.extension().and_then(|e| e.to_str()) == Some("toml")
        && let Ok(text) = std::fs::read_to_string(robot)
        && let Ok(v) = text.parse::<toml::Table>()
    {
        // `urdf = "…"` lives in the `[robot]` table.
        let urdf = v
            .get("robot")
            .and_then(|r| r.get("urdf"))
            .or_else(|| v.get("urdf"))
            .and_then(|u| u.as_str());
        if let Some(u) = urdf {
            let p = robot.parent().unwrap_or(Path::new(".")).join(u);
            out.push(p);
        }
    }
    out
}

/// Model summary and fingerprint for the metadata.
pub fn model_metadata(m: &Model) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    out.insert("name".into(), m.name.clone());
    out.insert("dof".into(), m.dof().to_string());
    out.insert("fingerprint".into(), format!("{:016x}", m.fingerprint()));
    out.insert("total_mass_kg".into(), m.total_mass().to_string());
    out.insert(
        "joints".into(),
        m.joints
            .iter()
            .map(|j| j.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    out.insert("ee_frame".into(), m.frames[m.ee_frame].name.clone());
    out.insert(
        "gravity".into(),
        format!("{} {} {}", m.gravity.x, m.gravity.y, m.gravity.z),
    );
    out
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hgrm_files_sit_beside_the_log_named_after_its_stem() {
        assert_eq!(
            hgrm_path(Path::new("/tmp/runs/circle.mcap"), "plant", "period"),
            PathBuf::from("/tmp/runs/circle.plant.period.hgrm")
        );
        assert_eq!(
            hgrm_path(Path::new("log.mcap"), "controller", "compute"),
            PathBuf::from("log.controller.compute.hgrm")
        );
    }

    #[test]
    fn file_names_drop_the_directory() {
        assert_eq!(file_name(Path::new("/a/b/panda.toml")), "panda.toml");
        assert_eq!(file_name(Path::new("panda.urdf")), "panda.urdf");
        assert_eq!(file_name(Path::new("/")), "/");
    }

    #[test]
    fn a_robot_toml_brings_the_urdf_it_names() {
        let dir = std::env::temp_dir().join(format!("recorder_meta_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let toml = dir.join("arm.toml");
        std::fs::write(&toml, "[robot]\nurdf = \"urdf/arm.urdf\"\n").unwrap();
        assert_eq!(
            robot_files(&toml),
            vec![toml.clone(), dir.join("urdf/arm.urdf")]
        );
        // a top-level `urdf` key is read too
        std::fs::write(&toml, "urdf = \"arm.urdf\"\n").unwrap();
        assert_eq!(robot_files(&toml), vec![toml.clone(), dir.join("arm.urdf")]);
        // a TOML without one, and a URDF given directly, are alone
        std::fs::write(&toml, "[robot]\nname = \"arm\"\n").unwrap();
        assert_eq!(robot_files(&toml), vec![toml.clone()]);
        let urdf = dir.join("arm.urdf");
        assert_eq!(robot_files(&urdf), vec![urdf.clone()]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_model_metadata_names_the_model() {
        let exp = crate::config::Experiment::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/panda_opspace_circle.toml"),
            &crate::config::Overrides::default(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let m = model_metadata(&exp.plant_model);
        assert_eq!(m["dof"], exp.plant_model.dof().to_string());
        assert_eq!(m["fingerprint"].len(), 16);
        assert_eq!(m["joints"].split(',').count(), exp.plant_model.dof());
        assert_eq!(
            m["ee_frame"],
            exp.plant_model.frames[exp.plant_model.ee_frame].name
        );
    }
}
