//! Bad input through the real binary (issue 6 "Bad input"): every
//! malformed experiment, robot file, URDF, DH table or command line must end
//! with exit code 2 and one message that names the file, the line and the
//! key (where the file has them) and the expected form, and never with a
//! panic or a backtrace.
//!
//! Each case writes its fixtures into a fresh directory under the system
//! temp dir: `exp.toml` (a small valid planar-2R experiment, edited), the
//! shipped `robots/planar2r.{toml,urdf}`, `robots/dh2.toml` (a valid DH
//! table, edited), `robots/bad.urdf` and a plain file `afile`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// The valid experiment every `exp` case edits.
const EXP: &str = r#"[experiment]
name = "NAME"
robot = "robots/planar2r.toml"
rate_hz = 1000.0
duration = 0.01
clock = "lockstep"
q0 = [0.0, 1.5]

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"
"#;

/// A contact plane 25 mm beyond the planar 2R's tip at `q0` (x = 0.535),
/// appended to [`EXP`] by the `[[environment.plane]]` cases.
const PLANE: &str = r#"
[[environment.plane]]
frame = "tip"
point = [0.56, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
stiffness = 1.0e4
damping = 30.0
"#;

fn plane_with(from: &str, to: &str) -> String {
    assert!(PLANE.contains(from), "PLANE lacks {from:?}");
    format!("{EXP}{}", PLANE.replacen(from, to, 1))
}

/// A valid standard-DH planar arm every `dh` case edits.
const DH: &str = r#"[robot]
name = "dh2"
gravity = [0.0, -9.81, 0.0]

[dh]
convention = "standard"

[[dh.link]]
a = 0.5
alpha = 0.0
d = 0.0
mass = 1.0
com = [-0.25, 0.0, 0.0]
inertia = [[0.0, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]
lower = -3.0
upper = 3.0

[[dh.link]] # second
a = 0.5
alpha = 0.0
d = 0.0
mass = 1.0
com = [-0.25, 0.0, 0.0]
ixx = 0.0
iyy = 0.02
izz = 0.02
lower = -3.0
upper = 3.0
"#;

/// What is run and what the message must say.
struct Case {
    name: &'static str,
    /// Files of the case directory: (relative path, text).
    files: Vec<(&'static str, String)>,
    /// Arguments; `{dir}` is the case directory.
    args: Vec<&'static str>,
    /// The file the message must name (relative to the directory).
    file: &'static str,
    /// A line of that file the message must name: the first line that
    /// contains this marker.
    line_of: Option<&'static str>,
    /// The key (or joint/field) the message must name.
    key: Option<&'static str>,
    /// Fragments of the expected form.
    form: &'static [&'static str],
    /// A clap usage error (several lines: the error, usage, a tip).
    usage: bool,
}

fn exp_with(from: &str, to: &str) -> String {
    assert!(EXP.contains(from), "EXP lacks {from:?}");
    EXP.replacen(from, to, 1)
}

fn dh_with(from: &str, to: &str) -> String {
    assert!(DH.contains(from), "DH lacks {from:?}");
    DH.replacen(from, to, 1)
}

fn urdf_with(from: &str, to: &str) -> String {
    let urdf = std::fs::read_to_string(common::repo_path("configs/robots/planar2r.urdf"))
        .expect("planar2r.urdf");
    assert!(urdf.contains(from), "planar2r.urdf lacks {from:?}");
    urdf.replacen(from, to, 1)
}

/// An experiment case run by `torqueloop run {dir}/exp.toml`.
fn exp(
    name: &'static str,
    text: String,
    line_of: Option<&'static str>,
    key: &'static str,
    form: &'static [&'static str],
) -> Case {
    Case {
        name,
        files: vec![("exp.toml", text)],
        args: vec!["run", "{dir}/exp.toml"],
        file: "exp.toml",
        line_of,
        key: Some(key),
        form,
        usage: false,
    }
}

/// A robot-file case run by `torqueloop model {dir}/<file>`.
fn robot(
    name: &'static str,
    file: &'static str,
    text: String,
    line_of: Option<&'static str>,
    key: &'static str,
    form: &'static [&'static str],
) -> Case {
    let args = match file {
        "robots/dh2.toml" => vec!["model", "{dir}/robots/dh2.toml"],
        "robots/bad.urdf" => vec!["model", "{dir}/robots/bad.urdf"],
        other => panic!("no model command for {other}"),
    };
    Case {
        name,
        files: vec![(file, text)],
        args,
        file,
        line_of,
        key: Some(key),
        form,
        usage: false,
    }
}

fn cases() -> Vec<Case> {
    let mut c = vec![
        // ---- wrong types
        exp(
            "wrong type: rate_hz is a string",
            exp_with("rate_hz = 1000.0", "rate_hz = \"fast\""),
            Some("rate_hz"),
            "experiment.rate_hz",
            &["invalid type", "expected f64"],
        ),
        exp(
            "wrong type: q0 is a string",
            exp_with("q0 = [0.0, 1.5]", "q0 = \"zero\""),
            Some("q0 ="),
            "experiment.q0",
            &["invalid type", "expected a sequence"],
        ),
        exp(
            "wrong type: realtime.lock_memory is a string",
            format!("{EXP}\n[realtime]\nlock_memory = \"yes\"\n"),
            Some("lock_memory"),
            "realtime.lock_memory",
            &["invalid type", "expected a boolean"],
        ),
        exp(
            "wrong type: controller.kp is a string",
            exp_with("kp = 100.0", "kp = \"stiff\""),
            Some("kp ="),
            "controller.kp",
            &["expected a number or an array of numbers, found string"],
        ),
        exp(
            "wrong type: controller.damping is a string",
            exp_with("kp = 100.0", "kp = 100.0\ndamping = \"some\""),
            Some("damping ="),
            "controller.damping",
            &["invalid type: string \"some\", expected f64"],
        ),
        // ---- unknown and missing keys
        exp(
            "unknown key in [experiment]",
            exp_with("duration = 0.01", "duration = 0.01\nspeed = 3"),
            Some("speed"),
            "experiment.speed",
            &["unknown field `speed`", "expected one of", "`rate_hz`"],
        ),
        exp(
            "unknown section",
            format!("{EXP}\n[controler]\nkp = 1.0\n"),
            Some("[controler]"),
            "controler",
            &[
                "unknown field `controler`",
                "expected one of",
                "`controller`",
            ],
        ),
        exp(
            "unknown key in [controller]",
            exp_with("kp = 100.0", "kp = 100.0\nki = 1.0"),
            Some("ki ="),
            "controller.ki",
            &["unknown field `ki`", "expected one of", "`kd`"],
        ),
        exp(
            "missing key experiment.duration",
            exp_with("duration = 0.01\n", ""),
            Some("[experiment]"),
            "experiment",
            &["missing field `duration`"],
        ),
        exp(
            "experiment name too long for the service names",
            exp_with("name = \"NAME\"", &format!("name = \"{}\"", "n".repeat(65))),
            Some("name ="),
            "experiment.name",
            &["must be 1 to 64 ASCII letters, digits, '_' or '-'"],
        ),
        exp(
            "experiment name with a slash",
            exp_with("name = \"NAME\"", "name = \"a/b\""),
            Some("name ="),
            "experiment.name",
            &["\"a/b\" must be 1 to 64 ASCII letters"],
        ),
        // ---- robot file named by the experiment
        exp(
            "missing robot file",
            exp_with("robots/planar2r.toml", "robots/none.toml"),
            Some("robot ="),
            "experiment.robot",
            &["cannot read robot file", "none.toml", "No such file"],
        ),
        exp(
            "robot file of an unknown kind",
            exp_with("robots/planar2r.toml", "robots/planar2r.yaml"),
            Some("robot ="),
            "experiment.robot",
            &["expected a .urdf or .toml robot file"],
        ),
        // ---- rate, duration, clock
        exp(
            "negative rate",
            exp_with("rate_hz = 1000.0", "rate_hz = -5.0"),
            Some("rate_hz"),
            "experiment.rate_hz",
            &["-5 Hz", "supported range 1 … 20000 Hz"],
        ),
        exp(
            "rate above what the plant supports",
            exp_with("rate_hz = 1000.0", "rate_hz = 50000.0"),
            Some("rate_hz"),
            "experiment.rate_hz",
            &["50000 Hz", "supported range 1 … 20000 Hz"],
        ),
        exp(
            "duration 0",
            exp_with("duration = 0.01", "duration = 0.0"),
            Some("duration"),
            "experiment.duration",
            &["positive number of seconds"],
        ),
        exp(
            "negative duration",
            exp_with("duration = 0.01", "duration = -1.0"),
            Some("duration"),
            "experiment.duration",
            &["positive number of seconds, not -1"],
        ),
        exp(
            "unknown clock",
            exp_with("clock = \"lockstep\"", "clock = \"sometimes\""),
            Some("clock"),
            "experiment.clock",
            &["unknown variant `sometimes`", "`realtime`", "`lockstep`"],
        ),
        // ---- contact control (issue 14): observer, impedance, hybrid force
        exp(
            "observer gain too high for the rate",
            format!("{EXP}\n[observer]\ngain = 5000.0\n"),
            Some("gain ="),
            "observer.gain",
            &[
                "5000 1/s times the period 0.001 s is 5 ≥ 1",
                "K_O < 1000 1/s",
            ],
        ),
        exp(
            "negative torque-rate limit of the impedance law",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"cartesian_impedance\"\nstiffness = 500.0\ntorque_rate_limit = -1.0",
            ),
            Some("torque_rate_limit"),
            "controller",
            &["controller.torque_rate_limit: must be finite and > 0, got -1"],
        ),
        exp(
            "hybrid selection sized for another task space",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"hybrid_force\"\nkp = 100.0\nselection = [1, 0, 0]\nforce = 5.0\n\
                 force_source = \"observer\"",
            ),
            Some("selection"),
            "controller",
            &["controller.selection has 3 entries, the task space has 2 axes"],
        ),
        exp(
            "hybrid force profile going back in time",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"hybrid_force\"\nkp = 100.0\nselection = [1, 0]\n\
                 force_profile = [[0.0, 1.0], [0.5, 2.0], [0.2, 3.0]]\nforce_source = \"observer\"",
            ),
            Some("force_profile"),
            "controller",
            &["controller.force_profile: row 2: times must start at ≥ 0 and increase"],
        ),
        exp(
            "hybrid force from a sensor the experiment lacks",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"hybrid_force\"\nkp = 100.0\nselection = [1, 0]\nforce = 5.0\n\
                 force_source = \"sensor\"",
            ),
            Some("force_source"),
            "controller.force_source",
            &["needs a force/torque sensor", "[sensor] frame"],
        ),
        exp(
            "admittance without damping",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"admittance\"\nkp = 100.0\nadmittance_mass = 1.0\n\
                 admittance_damping = [50.0, 0.0]\nforce_source = \"observer\"",
            ),
            Some("admittance_damping"),
            "controller",
            &["controller.admittance_damping: entry 1 is 0: must be finite and > 0"],
        ),
        exp(
            "admittance mass sized for another task space",
            exp_with(
                "law = \"pd_gravity\"\nkp = 100.0",
                "law = \"admittance\"\nkp = 100.0\nadmittance_mass = [1.0, 1.0, 1.0]\n\
                 admittance_damping = 50.0\nforce_source = \"observer\"",
            ),
            Some("admittance_mass"),
            "controller",
            &["controller.admittance_mass has 3 entries, the task space has 2 translational axes"],
        ),
        // ---- controller, trajectory
        exp(
            "DOF mismatch between controller gains and model",
            exp_with("kp = 100.0", "kp = [100.0, 1.0, 2.0]"),
            Some("kp ="),
            "controller",
            &["controller.kp has 3 entries, the model has 2 joints"],
        ),
        exp(
            "negative gain",
            exp_with("kp = 100.0", "kp = [100.0, -1.0]"),
            Some("kp ="),
            "controller",
            &["controller.kp[1] = -1", "finite and ≥ 0"],
        ),
        exp(
            "unknown control law",
            exp_with("law = \"pd_gravity\"", "law = \"magic\""),
            Some("law ="),
            "controller",
            &["unknown variant `magic`", "`pd_gravity`", "`opspace`"],
        ),
        exp(
            "unknown trajectory type",
            exp_with("type = \"hold\"", "type = \"zigzag\""),
            Some("type = \"zigzag\""),
            "trajectory.joint.type",
            &["unknown variant `zigzag`", "`hold`"],
        ),
        exp(
            "no trajectory",
            exp_with("[trajectory.joint]\ntype = \"hold\"\n", "[trajectory]\n"),
            Some("[trajectory]"),
            "trajectory",
            &["exactly one of [trajectory.joint] and [trajectory.cartesian]"],
        ),
        exp(
            "circle with a zero radius",
            exp_with(
                "[trajectory.joint]\ntype = \"hold\"\n",
                "[trajectory.cartesian]\ntype = \"circle\"\nradius = 0.0\nnormal = [0.0, 0.0, 1.0]\nduration = 1.0\n",
            ),
            Some("radius"),
            "trajectory.cartesian.radius",
            &["radius must be positive"],
        ),
        // ---- q0
        exp(
            "q0 of the wrong length",
            exp_with("q0 = [0.0, 1.5]", "q0 = [0.0]"),
            Some("q0 ="),
            "experiment.q0",
            &["has 1 entries, the robot has 2 joints"],
        ),
        exp(
            "q0 outside the joint limits",
            exp_with("q0 = [0.0, 1.5]", "q0 = [0.0, 4.0]"),
            Some("q0 ="),
            "experiment.q0",
            &["q0[1] = 4 is outside the limits", "joint2"],
        ),
        exp(
            "q0 not finite",
            exp_with("q0 = [0.0, 1.5]", "q0 = [0.0, nan]"),
            Some("q0 ="),
            "experiment.q0",
            &["must be finite"],
        ),
        // ---- plant
        exp(
            "unknown frame name for the payload",
            format!("{EXP}\n[plant.payload]\nmass = 1.0\nframe = \"hand\"\n"),
            Some("frame ="),
            "plant.payload.frame",
            &["unknown frame \"hand\"", "known frames", "tip"],
        ),
        exp(
            "negative payload mass",
            format!("{EXP}\n[plant.payload]\nmass = -1.0\n"),
            Some("mass ="),
            "plant.payload.mass",
            &["mass is negative (-1)"],
        ),
        exp(
            "payload so heavy the dynamics overflow",
            format!("{EXP}\n[plant.payload]\nmass = 1e308\n"),
            Some("[plant.payload]"),
            "plant.payload",
            &["the plant's model has", "not finite"],
        ),
        exp(
            "controller model mass_scale so large the dynamics overflow",
            format!("{EXP}\n[controller_model]\nmass_scale = 1e308\n"),
            Some("mass_scale"),
            "controller_model.mass_scale",
            &["the controller's model has", "not finite"],
        ),
        exp(
            "zero substeps",
            format!("{EXP}\n[plant]\nsubsteps = 0\n"),
            Some("substeps"),
            "plant.substeps",
            &["between 1 and 1000"],
        ),
        // ---- realtime
        exp(
            "plant core that does not exist",
            format!("{EXP}\n[realtime]\nplant_core = 99\n"),
            Some("plant_core"),
            "realtime.plant_core",
            &["core 99 does not exist", "expected one of the cores"],
        ),
        exp(
            "negative controller core",
            format!("{EXP}\n[realtime]\ncontroller_core = -1\n"),
            Some("controller_core"),
            "realtime.controller_core",
            &["invalid value: integer `-1`", "expected usize"],
        ),
        exp(
            "SCHED_FIFO priority out of range",
            format!("{EXP}\n[realtime]\npriority = 100\n"),
            Some("priority"),
            "realtime.priority",
            &["from 1 to 99"],
        ),
        // ---- output
        // (an unwritable path: the `--out` case below; the file's `out` is
        // relative to its directory)
        exp(
            "absolute output path in the file",
            exp_with(
                "clock = \"lockstep\"",
                "clock = \"lockstep\"\nout = \"/proc/nope/x.mcap\"",
            ),
            Some("out ="),
            "experiment.out",
            &["\"/proc/nope/x.mcap\" is an absolute path", "give --out"],
        ),
        exp(
            "output path that climbs out of the directory",
            exp_with(
                "clock = \"lockstep\"",
                "clock = \"lockstep\"\nout = \"runs/../../x.mcap\"",
            ),
            Some("out ="),
            "experiment.out",
            &["climbs out of the experiment's directory with `..`"],
        ),
        exp(
            "a duration of 1e300 s",
            exp_with("duration = 0.01", "duration = 1e300"),
            Some("duration ="),
            "experiment.duration",
            &["1e300 s is longer than the longest run, 1000000 s"],
        ),
        exp(
            "output path under a file",
            exp_with(
                "clock = \"lockstep\"",
                "clock = \"lockstep\"\nout = \"afile/x.mcap\"",
            ),
            Some("out ="),
            "experiment.out",
            &["afile is not a directory"],
        ),
        // ---- [safety]
        exp(
            "safety: watchdog_ticks 0",
            format!("{EXP}\n[safety]\nwatchdog_ticks = 0\n"),
            Some("watchdog_ticks"),
            "safety.watchdog_ticks",
            &["integer ≥ 1"],
        ),
        exp(
            "safety: negative watchdog_ticks",
            format!("{EXP}\n[safety]\nwatchdog_ticks = -3\n"),
            Some("watchdog_ticks"),
            "safety.watchdog_ticks",
            &["expected u32"],
        ),
        exp(
            "safety: unknown reaction",
            format!("{EXP}\n[safety]\nreaction = \"brake\"\n"),
            Some("reaction"),
            "safety.reaction",
            &["unknown variant `brake`", "`damp`, `hold`", "`zero`"],
        ),
        exp(
            "safety: damping of the wrong length",
            format!("{EXP}\n[safety]\ndamping = [1.0, 2.0, 3.0]\n"),
            Some("damping"),
            "safety.damping",
            &["has 3 entries, the robot has 2 joints"],
        ),
        exp(
            "safety: negative damping",
            format!("{EXP}\n[safety]\ndamping = -1.0\n"),
            Some("damping"),
            "safety.damping",
            &["finite number ≥ 0"],
        ),
        exp(
            "safety: damping is a string",
            format!("{EXP}\n[safety]\ndamping = \"lots\"\n"),
            Some("damping"),
            "safety.damping",
            &["expected a number or an array of numbers"],
        ),
        exp(
            "safety: damping that makes the plant unstable",
            format!("{EXP}\n[safety]\ndamping = 1e9\n"),
            Some("damping"),
            "safety.damping",
            &["unstable", "lower the damping or raise experiment.rate_hz"],
        ),
        exp(
            "safety: unknown resume",
            format!("{EXP}\n[safety]\nresume = \"sometimes\"\n"),
            Some("resume"),
            "safety.resume",
            &["unknown variant `sometimes`", "`auto` or `never`"],
        ),
        exp(
            "safety: resume_ticks 0",
            format!("{EXP}\n[safety]\nresume_ticks = 0\n"),
            Some("resume_ticks"),
            "safety.resume_ticks",
            &["integer ≥ 1"],
        ),
        exp(
            "safety: unknown key",
            format!("{EXP}\n[safety]\nwatchdog = 3\n"),
            Some("watchdog ="),
            "safety.watchdog",
            &["unknown field `watchdog`", "`watchdog_ticks`"],
        ),
        // ---- [[environment.plane]], [sensor]
        exp(
            "contact plane with a zero normal",
            plane_with("normal = [-1.0, 0.0, 0.0]", "normal = [0.0, 0.0, 0.0]"),
            Some("normal ="),
            "environment.plane[0].normal",
            &["must be a unit vector", "has length 0"],
        ),
        exp(
            "contact plane with a non-unit normal",
            plane_with("normal = [-1.0, 0.0, 0.0]", "normal = [-2.0, 0.0, 0.0]"),
            Some("normal ="),
            "environment.plane[0].normal",
            &["must be a unit vector", "has length 2"],
        ),
        exp(
            "contact plane with a negative stiffness",
            plane_with("stiffness = 1.0e4", "stiffness = -1.0e4"),
            Some("stiffness ="),
            "environment.plane[0].stiffness",
            &["must be a finite number > 0 [N/m]"],
        ),
        exp(
            "contact plane with a negative damping",
            plane_with("damping = 30.0", "damping = -30.0"),
            Some("damping = -30"),
            "environment.plane[0].damping",
            &["must be a finite number ≥ 0 [N s/m]"],
        ),
        exp(
            "contact plane touched by an unknown frame",
            plane_with("frame = \"tip\"", "frame = \"elbow\""),
            Some("frame = \"elbow\""),
            "environment.plane[0].frame",
            &["unknown frame \"elbow\"", "known frames: "],
        ),
        exp(
            "robot starting inside a contact plane",
            plane_with("point = [0.56, 0.0, 0.0]", "point = [0.5, 0.0, 0.0]"),
            Some("point ="),
            "environment.plane[0].point",
            &["mm inside the plane at q0", "start the robot outside"],
        ),
        exp(
            "contact too stiff for the step",
            plane_with("stiffness = 1.0e4", "stiffness = 1.0e9"),
            Some("stiffness ="),
            "environment.plane[0].stiffness",
            &[
                "unstable",
                "effective mass",
                "ω h = √(k/m) h = ",
                "ρ = ",
                "plant.substeps",
            ],
        ),
        exp(
            "wrong type: contact stiffness is a string",
            plane_with("stiffness = 1.0e4", "stiffness = \"soft\""),
            Some("stiffness ="),
            "environment.plane[0].stiffness",
            &["invalid type", "expected f64"],
        ),
        exp(
            "unknown key in a contact plane",
            plane_with("damping = 30.0", "damping = 30.0\nstiction = 1.0"),
            Some("stiction"),
            "environment.plane[0].stiction",
            &["unknown field `stiction`", "expected one of", "`stiffness`"],
        ),
        exp(
            "more contact planes than the telemetry carries",
            format!("{EXP}{}", PLANE.repeat(5)),
            Some("[[environment.plane]]"),
            "environment.plane",
            &["5 contact planes", "at most 4"],
        ),
        exp(
            "force/torque sensor at an unknown frame",
            format!("{EXP}\n[sensor]\nframe = \"wrist\"\n"),
            Some("frame = \"wrist\""),
            "sensor.frame",
            &["unknown frame \"wrist\"", "known frames: "],
        ),
        // ---- TOML syntax
        exp(
            "malformed TOML: unclosed table header",
            exp_with("[controller]", "[controller"),
            Some("[controller"),
            "TOML syntax",
            &["unclosed table, expected `]`"],
        ),
        exp(
            "malformed TOML: duplicate key",
            exp_with("kp = 100.0", "kp = 100.0\nkp = 1.0"),
            Some("kp = 1.0"),
            "TOML syntax",
            &["duplicate key"],
        ),
        exp(
            "malformed TOML: unterminated string",
            exp_with("name = \"NAME\"", "name = \"NAME"),
            Some("name ="),
            "TOML syntax",
            &["invalid basic string"],
        ),
        // ---- URDF
        robot(
            "URDF that is not XML",
            "robots/bad.urdf",
            "this is not a robot\n".into(),
            None,
            "",
            &["not a valid URDF"],
        ),
        robot(
            "URDF with a malformed element",
            "robots/bad.urdf",
            urdf_with("<link name=\"tip\"/>", "<link name=\"tip\" name=\"x\"/>"),
            Some("<link name=\"tip\""),
            "",
            &["not a valid URDF"],
        ),
        robot(
            "URDF joint referencing a missing link",
            "robots/bad.urdf",
            urdf_with("<child link=\"link2\"/>", "<child link=\"link9\"/>"),
            Some("<joint name=\"joint2\""),
            "joint2: child",
            &["unknown link `link9`"],
        ),
        robot(
            "URDF inertia not positive semi-definite",
            "robots/bad.urdf",
            urdf_with("iyy=\"0.020833333333333332\"", "iyy=\"-0.5\""),
            Some("<link name=\"link1\""),
            "link1: inertia",
            &["not positive semi-definite"],
        ),
        robot(
            "URDF unknown joint type",
            "robots/bad.urdf",
            urdf_with("type=\"revolute\"", "type=\"ball\""),
            Some("<joint name=\"joint1\""),
            "joint1: type",
            &["unknown joint type `ball`", "expected revolute"],
        ),
        robot(
            "URDF joint axis zero",
            "robots/bad.urdf",
            urdf_with("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>"),
            Some("<joint name=\"joint1\""),
            "joint1: axis",
            &["zero"],
        ),
        // ---- DH tables
        robot(
            "NaN in a DH table",
            "robots/dh2.toml",
            dh_with("a = 0.5", "a = nan"),
            Some("a = nan"),
            "joint1: a",
            &["is not a finite number (NaN)"],
        ),
        robot(
            "DH inertia not positive semi-definite",
            "robots/dh2.toml",
            dh_with(
                "[0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]",
                "[0.0, -0.02, 0.0], [0.0, 0.0, 0.02]]",
            ),
            Some("inertia ="),
            "joint1: inertia",
            &["not positive semi-definite"],
        ),
        robot(
            "DH row with a missing column",
            "robots/dh2.toml",
            {
                let at = DH.find("[[dh.link]] # second").expect("second row");
                let (head, tail) = DH.split_at(at);
                format!("{head}{}", tail.replacen("alpha = 0.0\n", "", 1))
            },
            Some("# second"),
            "joint2: alpha",
            &["missing DH column in row 2", "a, alpha and d"],
        ),
        robot(
            "DH row with an unknown column",
            "robots/dh2.toml",
            dh_with("a = 0.5", "a = 0.5\nb = 0.1"),
            Some("b = 0.1"),
            "dh.link[0].b",
            &["unknown field `b`", "expected one of", "`alpha`"],
        ),
        robot(
            "DH value of the wrong type",
            "robots/dh2.toml",
            dh_with("mass = 1.0", "mass = \"heavy\""),
            Some("mass = \"heavy\""),
            "dh.link[0].mass",
            &["invalid type", "expected f64"],
        ),
        robot(
            "DH unknown convention",
            "robots/dh2.toml",
            dh_with("convention = \"standard\"", "convention = \"craig\""),
            Some("convention"),
            "dh.convention",
            &["unknown variant `craig`", "`standard`", "`modified`"],
        ),
        robot(
            "robot file: unknown end-effector frame",
            "robots/dh2.toml",
            dh_with("name = \"dh2\"", "name = \"dh2\"\nee_frame = \"hand\""),
            Some("ee_frame"),
            "hand: ee_frame",
            &["unknown frame", "known frames: dh_frame_1, dh_frame_2"],
        ),
        robot(
            "robot file: gravity not finite",
            "robots/dh2.toml",
            dh_with("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, nan, 0.0]"),
            Some("gravity"),
            "gravity",
            &["must be finite"],
        ),
    ];
    // robot-file errors reached through an experiment name the robot file
    c.push(Case {
        name: "experiment naming a DH table with NaN",
        files: vec![
            ("robots/dh2.toml", dh_with("alpha = 0.0", "alpha = nan")),
            (
                "exp.toml",
                exp_with("robots/planar2r.toml", "robots/dh2.toml"),
            ),
        ],
        args: vec!["run", "{dir}/exp.toml"],
        file: "robots/dh2.toml",
        line_of: Some("alpha = nan"),
        key: Some("joint1: alpha"),
        form: &["is not a finite number (NaN)"],
        usage: false,
    });
    c.push(Case {
        name: "experiment naming a URDF with a non-PSD inertia",
        files: vec![
            (
                "robots/bad.urdf",
                urdf_with("izz=\"0.020833333333333332\"", "izz=\"-1\""),
            ),
            (
                "exp.toml",
                exp_with("robots/planar2r.toml", "robots/bad.urdf"),
            ),
        ],
        args: vec!["run", "{dir}/exp.toml"],
        file: "robots/bad.urdf",
        line_of: Some("<link name=\"link1\""),
        key: Some("link1: inertia"),
        form: &["not positive semi-definite"],
        usage: false,
    });
    // ---- the command line
    let flag = |name, args: Vec<&'static str>, key, form| Case {
        name,
        files: vec![("exp.toml", EXP.to_string())],
        args,
        file: "exp.toml",
        line_of: None,
        key: Some(key),
        form,
        usage: false,
    };
    c.push(flag(
        "--rate above what the plant supports",
        vec!["run", "{dir}/exp.toml", "--rate", "100000"],
        "--rate",
        &["100000 Hz", "supported range"],
    ));
    c.push(flag(
        "--duration negative",
        vec!["run", "{dir}/exp.toml", "--duration=-2"],
        "--duration",
        &["positive number of seconds, not -2"],
    ));
    c.push(flag(
        "--out unwritable",
        vec!["run", "{dir}/exp.toml", "--out", "/proc/nope/x.mcap"],
        "--out",
        &[
            "cannot create /proc/nope/x.mcap",
            "cannot create a file in /proc",
        ],
    ));
    c.push(flag(
        "--duration of 1e300 s",
        vec!["run", "{dir}/exp.toml", "--duration", "1e300"],
        "--duration",
        &["longer than the longest run"],
    ));
    c.push(flag(
        "plant --config with --out under a file",
        vec![
            "plant",
            "--config",
            "{dir}/exp.toml",
            "--out",
            "{dir}/afile/x.mcap",
        ],
        "--out",
        &["afile is not a directory"],
    ));
    c.push(Case {
        name: "missing experiment file",
        files: vec![],
        args: vec!["run", "{dir}/none.toml"],
        file: "none.toml",
        line_of: None,
        key: None,
        form: &["no such experiment file"],
        usage: false,
    });
    c.push(Case {
        name: "missing robot file for `model`",
        files: vec![],
        args: vec!["model", "{dir}/robots/none.urdf"],
        file: "robots/none.urdf",
        line_of: None,
        key: None,
        form: &["cannot read", "No such file"],
        usage: false,
    });
    c.push(Case {
        name: "robot file that is a directory",
        files: vec![],
        args: vec!["model", "{dir}/robots.toml"],
        file: "robots.toml",
        line_of: None,
        key: None,
        form: &["cannot read", "is a directory"],
        usage: false,
    });
    let usage = |name, args: Vec<&'static str>, form| Case {
        name,
        files: vec![("exp.toml", EXP.to_string())],
        args,
        file: "",
        line_of: None,
        key: None,
        form,
        usage: true,
    };
    c.push(usage(
        "unknown CLI flag",
        vec!["run", "{dir}/exp.toml", "--bogus"],
        &["unexpected argument '--bogus'"],
    ));
    c.push(usage(
        "CLI flag with a bad value",
        vec!["run", "{dir}/exp.toml", "--clock", "sometimes"],
        &["invalid value 'sometimes'", "--clock"],
    ));
    c.push(usage(
        "CLI flag that is not a number",
        vec!["run", "{dir}/exp.toml", "--duration", "long"],
        &["invalid value 'long'", "--duration"],
    ));
    c.push(usage(
        "CLI: plant without --config",
        vec!["plant"],
        &["--config"],
    ));
    c
}

/// A fresh directory with the fixtures every case may use.
fn case_dir(index: usize) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "torqueloop-bad-input-{}-{index}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("robots")).expect("create the case directory");
    std::fs::create_dir_all(dir.join("robots.toml")).expect("create a directory");
    for f in ["planar2r.toml", "planar2r.urdf"] {
        std::fs::copy(
            common::repo_path("configs/robots").join(f),
            dir.join("robots").join(f),
        )
        .expect("copy a shipped robot");
    }
    std::fs::write(dir.join("robots/dh2.toml"), DH).expect("write dh2.toml");
    std::fs::write(dir.join("afile"), "not a directory\n").expect("write afile");
    dir
}

/// Runs the binary; kills it after 60 s (a case that wrongly passes
/// validation would start a closed loop).
fn run(args: &[String]) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn torqueloop");
    let mut pipe = child.stderr.take().expect("stderr is piped");
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = pipe.read_to_string(&mut s);
        s
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for torqueloop") {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let stderr = reader.join().expect("stderr reader");
    (status.and_then(|s| s.code()), stderr)
}

/// What is wrong with one case's outcome, if anything.
fn check(case: &Case, dir: &Path, code: Option<i32>, stderr: &str) -> Vec<String> {
    let mut wrong = Vec::new();
    if code != Some(2) {
        wrong.push(format!("exit code {code:?}, expected 2"));
    }
    for bad in ["panicked", "RUST_BACKTRACE", "stack backtrace", "backtrace"] {
        if stderr.contains(bad) {
            wrong.push(format!("stderr contains {bad:?}"));
        }
    }
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    if case.usage {
        if !stderr.starts_with("error: ") {
            wrong.push("a usage error starts with `error: `".into());
        }
    } else if lines.len() != 1 || !lines[0].starts_with("torqueloop: error: ") {
        wrong.push(format!(
            "expected one line `torqueloop: error: …`, got {}",
            lines.len()
        ));
    }
    if !case.file.is_empty() {
        let path = dir.join(case.file).display().to_string();
        let at = match case.line_of {
            Some(marker) => {
                let text = case
                    .files
                    .iter()
                    .find(|(f, _)| *f == case.file)
                    .map(|(_, t)| t.as_str())
                    .unwrap_or_default();
                match text.lines().position(|l| l.contains(marker)) {
                    Some(i) => format!("{path}:{}: ", i + 1),
                    None => {
                        wrong.push(format!("marker {marker:?} is not in {}", case.file));
                        path
                    }
                }
            }
            None => path,
        };
        if !stderr.contains(&at) {
            wrong.push(format!("does not name `{at}`"));
        }
    }
    if let Some(key) = case.key.filter(|k| !k.is_empty())
        && !stderr.contains(key)
    {
        wrong.push(format!("does not name the key `{key}`"));
    }
    for f in case.form {
        if !stderr.contains(f) {
            wrong.push(format!("does not say {f:?}"));
        }
    }
    wrong
}

#[test]
fn every_bad_input_exits_2_with_one_located_message() {
    let cases = cases();
    assert!(cases.len() >= 24, "the issue asks for at least 24 cases");
    let mut failures = Vec::new();
    for (i, case) in cases.iter().enumerate() {
        let dir = case_dir(i);
        for (file, text) in &case.files {
            let text = text.replace("NAME", &format!("bad_input_{}_{i}", std::process::id()));
            std::fs::write(dir.join(file), text).expect("write a fixture");
        }
        let shown = dir.display().to_string();
        let args: Vec<String> = case
            .args
            .iter()
            .map(|a| a.replace("{dir}", &shown))
            .collect();
        let (code, stderr) = run(&args);
        let wrong = check(case, &dir, code, &stderr);
        if std::env::var_os("TORQUELOOP_SHOW_MESSAGES").is_some() {
            // `TORQUELOOP_SHOW_MESSAGES=1 cargo test --test bad_input -- --nocapture`
            println!(
                "{i:2} {}\n   {}",
                case.name,
                stderr.trim_end().replace(&shown, "DIR")
            );
        }
        if wrong.is_empty() {
            let _ = std::fs::remove_dir_all(&dir);
        } else {
            failures.push(format!(
                "case {i} `{}`: {}\n  args: {args:?}\n  stderr: {}",
                case.name,
                wrong.join("; "),
                stderr.trim_end().replace('\n', "\n          ")
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} bad inputs are not reported properly:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// The one `torqueloop: error: ` line of a failed command (exit 2).
fn one_error(args: &[String]) -> String {
    let (code, stderr) = run(args);
    assert_eq!(code, Some(2), "{args:?}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(
        lines.len() == 1 && lines[0].starts_with("torqueloop: error: "),
        "{args:?}: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Issue 23 item 5: a non-UTF-8 experiment names the line, the key and the
/// byte offset; a config above 4 MiB (experiment or robot file) is refused
/// before it is parsed.
#[test]
fn non_utf8_and_oversized_configs_are_located_and_refused() {
    let dir = case_dir(9000);
    let exp = dir.join("exp.toml");
    let mut bytes = EXP.replace("NAME", "latin1").into_bytes();
    let at = EXP.find("\"NAME\"").unwrap() + 1;
    bytes.splice(at..at, [b'c', b'a', b'f', 0xe9]);
    std::fs::write(&exp, &bytes).unwrap();
    let e = one_error(&["run".into(), s(&exp)]);
    assert!(
        e.contains(&format!("{}:2: experiment.name: not UTF-8 text", s(&exp))),
        "{e}"
    );
    assert!(e.contains(&format!("byte offset {}", at + 3)), "{e}");

    // 4 MiB + 1 byte: refused by its size, whatever it holds
    let cap = 4usize << 20;
    let mut big = EXP.replace("NAME", "big");
    big.push_str(&"#".repeat(cap + 1 - big.len()));
    std::fs::write(&exp, &big).unwrap();
    let e = one_error(&["run".into(), s(&exp)]);
    assert!(
        e.contains(&s(&exp)) && e.contains("experiment files are at most 4194304 bytes"),
        "{e}"
    );
    // a robot file as large, named by the experiment
    let robot = std::fs::read_to_string(dir.join("robots/planar2r.toml")).unwrap();
    let padded = format!("{robot}{}", "#".repeat(cap));
    std::fs::write(dir.join("robots/big.toml"), padded).unwrap();
    std::fs::write(
        &exp,
        EXP.replace("NAME", "bigrobot")
            .replace("robots/planar2r.toml", "robots/big.toml"),
    )
    .unwrap();
    let e = one_error(&["run".into(), s(&exp)]);
    assert!(
        e.contains(&format!("{}:3: experiment.robot", s(&exp)))
            && e.contains("robot and experiment files are at most 4194304 bytes"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 23 item 5: `analyze` and `identify` of a FIFO refuse it (exit 2)
/// instead of waiting for a writer forever (`run` kills a command after
/// 60 s: a hang fails the test).
#[test]
fn analyze_and_identify_refuse_a_fifo() {
    let dir = case_dir(9001);
    let fifo = dir.join("run.mcap");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo (coreutils) runs");
    assert!(made.success(), "mkfifo {}", fifo.display());
    for cmd in ["analyze", "identify"] {
        let e = one_error(&[cmd.into(), s(&fifo)]);
        assert!(
            e.contains(&s(&fifo)) && e.contains("is not a regular file"),
            "{cmd}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 23 item 5: the log is never written through a planted symlink
/// nor over an existing file (exit 2 with the path, before anything
/// runs); `--force` replaces either (the symlink itself, not its target);
/// `--out DIR` takes a new name in DIR.
#[test]
fn the_log_is_never_written_through_a_symlink_or_over_a_file() {
    let dir = case_dir(9002);
    let exp = dir.join("exp.toml");
    let name = format!("bad_input_{}_log", std::process::id());
    std::fs::write(&exp, EXP.replace("NAME", &name)).unwrap();
    let target = dir.join("precious");
    std::fs::write(&target, "keep me").unwrap();
    let link = dir.join("link.mcap");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let file = dir.join("old.mcap");
    std::fs::write(&file, "old log").unwrap();
    let args = |out: &Path, force: bool| {
        let mut a = vec!["run".to_string(), s(&exp), "--out".into(), s(out)];
        if force {
            a.push("--force".into());
        }
        a
    };
    for out in [&link, &file] {
        let e = one_error(&args(out, false));
        assert!(
            e.contains(&format!("the log {} exists", s(out))) && e.contains("--force"),
            "{e}"
        );
    }
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "old log");
    // nothing ran: no experiment service was created, no log written
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );

    for out in [&link, &file] {
        let (code, stderr) = run(&args(out, true));
        assert_eq!(code, Some(0), "{stderr}");
        let meta = std::fs::symlink_metadata(out).unwrap();
        assert!(meta.is_file(), "{} is a new regular file", out.display());
        let log = std::fs::read(out).unwrap();
        assert!(log.starts_with(b"\x89MCAP"), "{} is a log", out.display());
    }
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");

    // --out DIR: <experiment>.mcap, then a new <experiment>-2.mcap
    let runs = dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    for want in [format!("{name}.mcap"), format!("{name}-2.mcap")] {
        let (code, stderr) = run(&args(&runs, false));
        assert_eq!(code, Some(0), "{stderr}");
        assert!(runs.join(&want).is_file(), "{want}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
