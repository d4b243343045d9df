//! Identification from a logged excitation run, in process: the plant runs
//! a shipped excitation experiment (finite Fourier series, lockstep
//! semantics: `τ_k` held over `[t_k, t_k+1)`), the per-tick `q`, `q̇`, `τ`
//! are kept as a log would keep them, and
//! `dynamics::identification::Identification::add_log` (midpoint
//! Savitzky–Golay differentiator for `q̈`) and `solve` estimate the
//! parameters.
//!
//! * Planar RR, every body: the 6 base parameters within 1 % of the
//!   plant's (noise-free log), and noise on the logged `τ` raises every
//!   reported standard deviation.
//! * Panda with an unknown 2 kg payload, only the flange body estimated
//!   (the other links known): the payload mass within 1 %.

use nalgebra::DMatrix;
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::control::ControlOutput;
use torqueloop::dynamics::identification::Identification;
use torqueloop::sim::Plant;

mod common;

fn experiment(file: &str) -> Experiment {
    let path = common::repo_path("configs").join(file);
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Overrides::default()
    };
    Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
}

/// `(q, q̇, τ)` of every tick, one row per tick.
fn log(exp: &Experiment) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = exp.plant_model.dof();
    let mut ctrl = exp.build_controller().unwrap_or_else(|e| panic!("{e}"));
    let mut plant = Plant::new(exp.plant_model.clone(), exp.plant, &exp.q0);
    let mut out = ControlOutput::new(n);
    let rows = exp.ticks as usize;
    let (mut q, mut qd, mut tau) = (
        DMatrix::zeros(rows, n),
        DMatrix::zeros(rows, n),
        DMatrix::zeros(rows, n),
    );
    for k in 0..rows {
        let (qk, qdk): (Vec<f64>, Vec<f64>) = (
            plant.q.iter().copied().collect(),
            plant.qd.iter().copied().collect(),
        );
        ctrl.compute(plant.t, &qk, &qdk, &mut out);
        assert_eq!(
            out.flags, 0,
            "tick {k}: the excitation must stay within the limits"
        );
        for j in 0..n {
            q[(k, j)] = qk[j];
            qd[(k, j)] = qdk[j];
            tau[(k, j)] = out.tau[j];
        }
        plant.step(out.tau.as_slice(), exp.period());
    }
    (q, qd, tau)
}

#[test]
fn planar_base_parameters_from_an_excitation_log() {
    let exp = experiment("planar2r_excitation.toml");
    let (q, qd, tau) = log(&exp);
    let m = &exp.plant_model;
    let truth = m.parameters();
    let mut id = Identification::new(m, &[0, 1]);
    let used = id.add_log(exp.period(), 2, &q, &qd, &tau);
    assert_eq!(used, q.nrows() - 3);
    let r = id.solve(1e-8).unwrap_or_else(|e| panic!("{e}"));
    // I_zz1 + m2 l1², m c_x1 + m2 l1, m c_y1, I_zz2, m c_x2, m c_y2
    assert_eq!(r.rank, 6, "singular values {:?}", r.singular_values);
    let want = r.base_of(&truth);
    eprintln!(
        "planar: base {:?}, truth {:?}, std {:?}, cond {:.3e}",
        r.base.as_slice(),
        want.as_slice(),
        r.base_std.as_slice(),
        r.condition_number
    );
    for k in 0..r.rank {
        // relative to the base parameter, or to the largest one for the
        // combinations that are zero in truth (m c_y of a symmetric bar)
        let scale = want[k].abs().max(0.05 * want.amax());
        assert!(
            (r.base[k] - want[k]).abs() < 0.01 * scale,
            "base parameter {k}: {} vs {}",
            r.base[k],
            want[k]
        );
    }
    // noise on τ (deterministic, ±0.2 N·m): larger standard deviations
    let mut noisy = tau.clone();
    let noise = common::pseudo_random(42, noisy.len(), -0.2, 0.2);
    for (t, e) in noisy.iter_mut().zip(noise) {
        *t += e;
    }
    let mut idn = Identification::new(m, &[0, 1]);
    idn.add_log(exp.period(), 2, &q, &qd, &noisy);
    let rn = idn.solve(1e-8).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(rn.rank, r.rank);
    for k in 0..r.rank {
        assert!(
            rn.base_std[k] > 5.0 * r.base_std[k],
            "std {k}: {} (noisy) vs {} (clean)",
            rn.base_std[k],
            r.base_std[k]
        );
    }
}

#[test]
fn panda_payload_mass_from_an_excitation_log() {
    let exp = experiment("panda_payload_excitation.toml");
    let (q, qd, tau) = log(&exp);
    let model = &exp.controller_model;
    let frame = model.ee_frame;
    let body = model.frames[frame].parent.expect("flange on a link");
    let mut id = Identification::new(model, &[body]);
    id.add_log(exp.period(), 2, &q, &qd, &tau);
    let r = id.solve(1e-8).unwrap_or_else(|e| panic!("{e}"));
    let payload = exp.payload.as_ref().expect("payload").mass;
    let mass = r.parameters[0] - model.bodies[body].mass;
    eprintln!(
        "panda: rank {}, cond {:.3e}, payload mass {mass} (truth {payload}), π̂ {:?}",
        r.rank,
        r.condition_number,
        r.parameters.as_slice()
    );
    assert_eq!(
        r.rank, 10,
        "all 10 parameters of the flange body are excited"
    );
    assert!(
        (mass - payload).abs() < 0.01 * payload,
        "payload mass {mass} vs {payload}"
    );
    let truth = exp.plant_model.bodies[body].to_parameters();
    let err = (&r.parameters - nalgebra::DVector::from_column_slice(&truth)).amax();
    assert!(err < 0.01 * truth[0], "π̂ − π: {err:e}");
}

// ------------------------------------------------------------ the command

fn tempdir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("torqueloop-identify-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Records `file` in process (lockstep, the recorder's MCAP) into `dir`.
fn record(file: &str, dir: &std::path::Path) -> std::path::PathBuf {
    let exp = experiment(file);
    let out = dir.join(file.replace(".toml", ".mcap"));
    torqueloop::process::recorder::record_lockstep_in_process(&exp, &out, 0.0)
        .unwrap_or_else(|e| panic!("{e}"));
    out
}

fn torqueloop(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(args)
        .output()
        .expect("torqueloop runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn identify_command_on_recorded_excitation_runs() {
    let dir = tempdir("cli");
    // planar RR: the 6 base parameters within 1 %
    let log = record("planar2r_excitation.toml", &dir);
    let (code, out, err) = torqueloop(&["identify", log.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{out}\n{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(v["rank"], 6, "{v}");
    let truth = experiment("planar2r_excitation.toml")
        .plant_model
        .parameters();
    let base = v["base_parameters"].as_array().expect("base");
    let want: Vec<f64> = base
        .iter()
        .map(|b| {
            b["coefficients"]
                .as_array()
                .expect("coefficients")
                .iter()
                .zip(&truth)
                .map(|(c, p)| c.as_f64().unwrap() * p)
                .sum()
        })
        .collect();
    let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    for (b, w) in base.iter().zip(&want) {
        let got = b["estimate"].as_f64().unwrap();
        assert!(
            (got - w).abs() < 0.01 * w.abs().max(0.05 * scale),
            "{} = {got}, truth {w}",
            b["combination"]
        );
    }
    assert!(v["condition_number"].as_f64().unwrap() < 1e3);

    // Panda: the unknown 2 kg payload's mass within 1 %, written as a
    // [plant.payload] section that an experiment accepts
    let log = record("panda_payload_excitation.toml", &dir);
    let toml_out = dir.join("payload.toml");
    let (code, out, err) = torqueloop(&[
        "identify",
        log.to_str().unwrap(),
        "--payload-of",
        "panda_link8",
        "--out",
        toml_out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let mass = v["payload"]["mass"].as_f64().expect("payload mass");
    assert!((mass - 2.0).abs() < 0.02, "payload mass {mass}");
    let com = v["payload"]["com"][2].as_f64().expect("com z");
    assert!((com - 0.05).abs() < 0.005, "payload com z {com}");
    let section = std::fs::read_to_string(&toml_out).expect("payload file");
    // the exact-model experiment with the identified payload instead of
    // the configured one
    let base_text =
        std::fs::read_to_string(common::repo_path("configs/panda_joint_ct_exact.toml")).unwrap();
    let mut text = String::new();
    let mut skip = false;
    for line in base_text.lines() {
        if line.starts_with('[') {
            skip = line == "[plant.payload]";
        }
        if !skip {
            text.push_str(line);
            text.push('\n');
        }
    }
    text.push_str(&section);
    let path = common::repo_path("configs/panda_joint_ct_identified.toml");
    let exp = Experiment::from_str(&text, &path, &Overrides::default())
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    let p = exp.payload.as_ref().expect("payload");
    assert!((p.mass - mass).abs() < 1e-12);
    let s = torqueloop::process::run_lockstep_in_process(&exp, 1.0).unwrap();
    let worst = s.joint_max_error_rad.iter().fold(0.0f64, |a, b| a.max(*b));
    assert!(
        worst < 2e-3,
        "tracking with the identified payload: {worst:e}"
    );

    // The shipped chain's last step: configs/panda_payload_identified.toml
    // (plant: the true 2 kg payload; controller: the identified one, from
    // `[controller_model] payload_file`), here reading the file just
    // written. Its tracking equals the exact model's and is far better
    // than with the payload unknown (same run otherwise).
    let shipped = common::repo_path("configs/panda_payload_identified.toml");
    let text = std::fs::read_to_string(&shipped).unwrap().replace(
        "\"identified/panda_payload.toml\"",
        &format!("{:?}", toml_out),
    );
    assert!(text.contains(toml_out.to_str().unwrap()), "{text}");
    let identified = Experiment::from_str(&text, &shipped, &Overrides::default())
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    let known = identified.controller_model.bodies[6].mass;
    let plant = identified.plant_model.bodies[6].mass;
    assert!(
        (known - plant).abs() < 1e-4,
        "controller {known} kg, plant {plant} kg"
    );
    let worst = |file: &str, exp: Option<&Experiment>| {
        let e = exp.cloned().unwrap_or_else(|| experiment(file));
        let s = torqueloop::process::run_lockstep_in_process(&e, 0.0).unwrap();
        s.joint_max_error_rad.iter().fold(0.0f64, |a, b| a.max(*b))
    };
    let (e_id, e_exact, e_unknown) = (
        worst("", Some(&identified)),
        worst("panda_joint_ct_exact.toml", None),
        worst("panda_payload_mismatch.toml", None),
    );
    eprintln!("max joint error: identified {e_id:e}, exact {e_exact:e}, unknown {e_unknown:e}");
    assert!(
        e_id <= 1.01 * e_exact,
        "identified {e_id:e} vs exact {e_exact:e}"
    );
    assert!(
        10.0 * e_id < e_unknown,
        "identified {e_id:e} vs unknown {e_unknown:e}"
    );
    // The shipped identified file is this chain's output (regenerated by
    // tools/identify_payload.sh), not numbers typed in.
    let shipped_payload = torqueloop::config::load_payload_file(&common::repo_path(
        "configs/identified/panda_payload.toml",
    ))
    .unwrap_or_else(|e| panic!("{e}"));
    let fresh = torqueloop::config::load_payload_file(&toml_out).unwrap();
    assert_eq!(shipped_payload.frame, fresh.frame);
    assert!((shipped_payload.mass - fresh.mass).abs() < 1e-9 * fresh.mass);
    for k in 0..3 {
        assert!(
            (shipped_payload.com[k] - fresh.com[k]).abs() < 1e-9,
            "com {k}"
        );
    }

    // bad input: not a log; --out without --payload-of
    let (code, _, err) = torqueloop(&["identify", toml_out.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not an MCAP file"), "{err}");
    let (code, _, err) = torqueloop(&["identify", log.to_str().unwrap(), "--out", "x.toml"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--out needs --payload-of"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_payload_files_name_the_file_the_line_and_the_key() {
    let dir = tempdir("bad-payload");
    let shipped = common::repo_path("configs/panda_payload_identified.toml");
    let text = std::fs::read_to_string(&shipped).unwrap();
    let load = |text: &str| match Experiment::from_str(text, &shipped, &Overrides::default()) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    };
    // the plant's payload and the file's at once
    let e = load(&text.replace("knows_payload = false", "knows_payload = true"));
    assert!(
        e.contains("panda_payload_identified.toml:") && e.contains("controller_model.payload_file"),
        "{e}"
    );
    assert!(e.contains("set knows_payload = false"), "{e}");
    // no such file
    let missing = dir.join("missing.toml");
    let e = load(&text.replace(
        "\"identified/panda_payload.toml\"",
        &format!("{:?}", missing),
    ));
    assert!(
        e.contains("controller_model.payload_file") && e.contains("missing.toml"),
        "{e}"
    );
    // a file that is not a payload section: its line and what it expects
    let wrong = dir.join("wrong.toml");
    std::fs::write(&wrong, "# comment\n[plant.payload]\nmass = 1.0\nspin = 2\n").unwrap();
    let e = load(&text.replace("\"identified/panda_payload.toml\"", &format!("{:?}", wrong)));
    assert!(e.contains("wrong.toml:4:") && e.contains("spin"), "{e}");
    assert!(e.contains("expected a [plant.payload] table"), "{e}");
    // a payload that cannot be attached
    std::fs::write(&wrong, "[plant.payload]\nmass = -1.0\n").unwrap();
    let e = load(&text.replace("\"identified/panda_payload.toml\"", &format!("{:?}", wrong)));
    assert!(
        e.contains("controller_model.payload_file") && e.contains("mass"),
        "{e}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn identify_refuses_a_log_without_joint_torques() {
    use torqueloop::log::ros::{self, Header, JointState, Time};
    // A valid ROS 2 log whose joint states carry no effort.
    let dir = tempdir("no-tau");
    let path = dir.join("no_effort.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile(ros::PROFILE)
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let (name, def) = ros::schemas()
        .into_iter()
        .find(|(n, _)| *n == JointState::NAME)
        .unwrap();
    let sid = w
        .add_schema(name, ros::SCHEMA_ENCODING, def.as_bytes())
        .unwrap();
    let ch = w
        .add_channel(
            sid,
            ros::TOPIC_JOINT_STATES,
            ros::MESSAGE_ENCODING,
            &std::collections::BTreeMap::new(),
        )
        .unwrap();
    for k in 0..20u64 {
        let js = JointState {
            header: Header {
                stamp: Time::from_ns(k * 1_000_000),
                frame_id: String::new(),
            },
            name: vec!["joint1".into(), "joint2".into()],
            position: vec![0.01 * k as f64, 1.0],
            velocity: vec![0.01, 0.0],
            effort: vec![],
        };
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: k * 1_000_000,
            publish_time: k * 1_000_000,
        };
        w.write_to_known_channel(&h, &ros::encode(&js).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let robot = common::repo_path("configs/robots/planar2r.toml");
    let (code, _, err) = torqueloop(&[
        "identify",
        path.to_str().unwrap(),
        "--model",
        robot.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no_effort.mcap") && err.contains("no joint torques"),
        "{err}"
    );
    std::fs::remove_dir_all(dir).ok();
}

/// Records `configs/<file>` in process with its path *relative* to the
/// working directory (the package root under `cargo test`), as a user in
/// the repository would: the log then records a relative robot path.
fn record_relative(file: &str, duration: f64, out: &std::path::Path) {
    let rel = std::path::Path::new("configs").join(file);
    assert!(
        rel.is_file(),
        "run from the package root: {}",
        rel.display()
    );
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        duration: Some(duration),
        ..Overrides::default()
    };
    let exp = Experiment::load(&rel, &over).unwrap_or_else(|e| panic!("{e}"));
    assert!(exp.robot_path.is_relative(), "{}", exp.robot_path.display());
    torqueloop::process::recorder::record_lockstep_in_process(&exp, out, 0.0)
        .unwrap_or_else(|e| panic!("{e}"));
}

fn torqueloop_in(dir: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("torqueloop runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Issue 23 item 7: the robot of a log that recorded a relative robot path
/// is found from any directory (the log attaches it); `--model` of another
/// robot with the same DOF is refused; a log cut in half says so.
#[test]
fn identify_checks_the_robot_and_reports_a_truncated_log() {
    let dir = tempdir("robot");
    let log = dir.join("planar.mcap");
    record_relative("planar2r_excitation.toml", 3.0, &log);
    let elsewhere = tempdir("elsewhere");
    let (code, out, err) =
        torqueloop_in(&elsewhere, &["identify", log.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{out}\n{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(v["rank"], 6, "{v}");
    assert!(v["model"].as_str().unwrap().contains("attached"), "{v}");
    assert!(v["truncated"].is_null(), "{v}");
    assert!(!err.contains("warning"), "{err}");

    // a UR5 run identified with the Puma (6 joints both): refused
    let ur5 = dir.join("ur5.mcap");
    record_relative("ur5_cartesian_pd.toml", 0.2, &ur5);
    let puma = common::repo_path("configs/robots/puma560.toml");
    let (code, _, err) = torqueloop(&[
        "identify",
        ur5.to_str().unwrap(),
        "--model",
        puma.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("is not the robot of this run") && err.contains("shoulder_pan_joint"),
        "{err}"
    );
    // the run's own robot file is accepted (same joints)
    let (code, _, err) = torqueloop(&[
        "identify",
        ur5.to_str().unwrap(),
        "--model",
        common::repo_path("configs/robots/ur5.toml")
            .to_str()
            .unwrap(),
        "--json",
    ]);
    assert_ne!(code, 2, "{err}");
    assert!(!err.contains("not the robot"), "{err}");

    // the first half of a log written in small chunks: identified from
    // what is there, with a warning and "truncated" in the JSON
    let chunked = dir.join("chunked.mcap");
    write_chunked_log(&chunked);
    let bytes = std::fs::read(&chunked).unwrap();
    let half = dir.join("half.mcap");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
    let robot = common::repo_path("configs/robots/planar2r.toml");
    let model = robot.to_str().unwrap();
    let (code, _, err) = torqueloop(&["identify", chunked.to_str().unwrap(), "--model", model]);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("incomplete"), "{err}");
    let (code, out, err) = torqueloop(&[
        "identify",
        half.to_str().unwrap(),
        "--model",
        model,
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("the log is incomplete"), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert!(v["truncated"].is_string(), "{v}");
    std::fs::remove_dir_all(dir).ok();
    std::fs::remove_dir_all(elsewhere).ok();
}

/// A finalized log of the planar excitation's `/joint_states` (2 s) in
/// chunks of about 16 kB.
fn write_chunked_log(path: &std::path::Path) {
    use torqueloop::log::ros::{self, Header, JointState, Time};
    let mut exp = experiment("planar2r_excitation.toml");
    exp.ticks = 2000;
    let (q, qd, tau) = log(&exp);
    let mut w = mcap::WriteOptions::new()
        .profile(ros::PROFILE)
        .chunk_size(Some(16 << 10))
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let (name, def) = ros::schemas()
        .into_iter()
        .find(|(n, _)| *n == JointState::NAME)
        .unwrap();
    let sid = w
        .add_schema(name, ros::SCHEMA_ENCODING, def.as_bytes())
        .unwrap();
    let ch = w
        .add_channel(
            sid,
            ros::TOPIC_JOINT_STATES,
            ros::MESSAGE_ENCODING,
            &std::collections::BTreeMap::new(),
        )
        .unwrap();
    for k in 0..q.nrows() {
        let t = k as u64 * exp.period_ns;
        // the effort of state k is the torque that led to it
        let effort = if k == 0 { 0 } else { k - 1 };
        let js = JointState {
            header: Header {
                stamp: Time::from_ns(t),
                frame_id: String::new(),
            },
            name: vec!["joint1".into(), "joint2".into()],
            position: q.row(k).iter().copied().collect(),
            velocity: qd.row(k).iter().copied().collect(),
            effort: tau.row(effort).iter().copied().collect(),
        };
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, &ros::encode(&js).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
}
