//! Closed-form checks of the models between the model and the robot
//! (issue 26), in lockstep runs of the real plant and controller cores
//! (`process::core`): the PD-with-delay stability boundary from the
//! discrete closed loop's characteristic roots, the injected losses, the
//! tool's weight and its compensation, the payload event.

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use torqueloop::config::{Experiment, Overrides};
use torqueloop::dynamics::{self, Data};
use torqueloop::process::core::{ControllerCore, PlantCore, PlantSetup, run_lockstep_in_process};

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

fn manifest(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The planar 2R turned horizontal (gravity along the joint axes: g(q) = 0),
/// written next to the experiment in a fresh directory.
fn horizontal_planar(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(manifest("configs/robots/planar2r.toml")).unwrap();
    let urdf = manifest("configs/robots/planar2r.urdf");
    let text = text
        .replace("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, 0.0, -9.81]")
        .replace(
            "urdf = \"planar2r.urdf\"",
            &format!("urdf = {:?}", urdf.display().to_string()),
        );
    assert!(text.contains("[0.0, 0.0, -9.81]") && text.contains(&*urdf.to_string_lossy()));
    let p = dir.join("planar2r_horizontal.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("torqueloop-reality-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn load(dir: &Path, text: &str) -> Experiment {
    let path = dir.join("exp.toml");
    std::fs::write(&path, text).unwrap();
    Experiment::load(&path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"))
}

const KP: f64 = 400.0;
const KD: f64 = 10.0;
const H: f64 = 1e-3;
const Q_D: [f64; 2] = [0.5, 0.5];

/// PD on the horizontal planar arm, holding `Q_D` from 1 mrad off, the
/// state delayed by `d` ticks; no friction, no stops, no saturation.
fn pd_experiment(dir: &Path, robot: &Path, d: u32, duration: f64) -> String {
    format!(
        r#"[experiment]
name = "reality_delay_{d}"
robot = {robot:?}
rate_hz = 1000.0
duration = {duration}
clock = "lockstep"
q0 = [0.501, 0.499]

[plant]
saturate = false
friction = {{ enabled = false }}
limits = {{ enabled = false }}

[safety]
velocity_limit_trigger = false

[controller]
law = "pd_gravity"
kp = {KP}
kd = {KD}

[trajectory.joint]
type = "hold"
q = [{}, {}]

[link]
state = {{ delay_ticks = {d} }}
"#,
        Q_D[0],
        Q_D[1],
        robot = robot.display().to_string(),
    )
    .replace("{dir}", &dir.display().to_string())
}

/// Spectral radius of the discrete closed loop `x_k+1 = A x_k + B K x_k−d`
/// linearised at the target (`M(q_d)` constant, Coriolis and g zero):
/// the double integrator under a zero-order hold, which RK4 integrates
/// exactly, with `u = −Kp q − Kd q̇` of the state `d` ticks old. Its
/// eigenvalues are the roots of `det(z^(d+1) I − z^d A − B K)`.
fn spectral_radius(m: &DMatrix<f64>, d: usize) -> f64 {
    let n = m.nrows();
    let minv = m.clone().try_inverse().unwrap();
    let s = 2 * n;
    let mut a = DMatrix::<f64>::identity(s, s);
    for i in 0..n {
        a[(i, n + i)] = H;
    }
    let mut b = DMatrix::<f64>::zeros(s, n);
    b.rows_mut(0, n).copy_from(&(&minv * (H * H / 2.0)));
    b.rows_mut(n, n).copy_from(&(&minv * H));
    let mut k = DMatrix::<f64>::zeros(n, s);
    for i in 0..n {
        k[(i, i)] = -KP;
        k[(i, n + i)] = -KD;
    }
    let big = s * (d + 1);
    let mut x = DMatrix::<f64>::zeros(big, big);
    x.view_mut((0, 0), (s, s)).copy_from(&a);
    let bk = &b * &k;
    let at = (0, s * d);
    let cur = x.view((at.0, at.1), (s, s)).into_owned();
    x.view_mut(at, (s, s)).copy_from(&(cur + bk));
    for j in 1..=d {
        for i in 0..s {
            x[(j * s + i, (j - 1) * s + i)] = 1.0;
        }
    }
    x.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Largest |q − q_d| over the last tenth of a run, in units of the
/// initial 1 mrad.
fn final_error(exp: &Experiment) -> f64 {
    let mut plant = PlantCore::new(&PlantSetup::of(exp), 0.0);
    let mut ctrl = ControllerCore::of(exp).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        plant.tick(Some(&cmd));
        if k >= exp.ticks * 9 / 10 {
            let q = &plant.plant().q;
            let e = (q[0] - Q_D[0]).abs().max((q[1] - Q_D[1]).abs());
            worst = worst.max(if e.is_finite() { e } else { f64::INFINITY });
        }
    }
    assert_eq!(plant.summary().safe_mode_entries, 0);
    worst / 1e-3
}

#[test]
fn pd_with_delay_is_stable_one_tick_below_the_characteristic_boundary_and_unstable_above() {
    let dir = temp_dir("delay");
    let robot = horizontal_planar(&dir);
    let probe = load(&dir, &pd_experiment(&dir, &robot, 0, 0.1));
    let mut data = Data::new(&probe.plant_model);
    let m = dynamics::crba(&probe.plant_model, &mut data, &Q_D).clone();
    // the boundary: the last delay whose roots are inside the unit circle
    let rho: Vec<f64> = (0..80).map(|d| spectral_radius(&m, d)).collect();
    let boundary = rho
        .iter()
        .position(|r| *r >= 1.0)
        .expect("unstable within 80 ticks")
        - 1;
    assert!(boundary >= 2, "ρ = {rho:?}");
    let (below, above) = (rho[boundary], rho[boundary + 1]);
    assert!(below < 1.0 && above > 1.0);
    // long enough for the growth and the decay to show by a factor 20
    let ticks = (20f64.ln() / (1.0 - below).min(above - 1.0))
        .ceil()
        .min(400_000.0);
    let duration = (ticks * H).max(1.0);
    let stable = final_error(&load(
        &dir,
        &pd_experiment(&dir, &robot, boundary as u32, duration),
    ));
    let unstable = final_error(&load(
        &dir,
        &pd_experiment(&dir, &robot, boundary as u32 + 1, duration),
    ));
    assert!(
        stable < 1.0 && unstable > 1.0,
        "delay {boundary} (ρ = {below}): {stable}; {} (ρ = {above}): {unstable}",
        boundary + 1
    );
    // without delay the run converges too, and is unchanged by the link
    // machinery being off
    assert!(final_error(&load(&dir, &pd_experiment(&dir, &robot, 0, 1.0))) < 1e-3);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn injected_losses_are_counted_apart_from_timing_misses() {
    let dir = temp_dir("loss");
    let text = std::fs::read_to_string(manifest("configs/planar2r_pd_gravity.toml"))
        .unwrap()
        .replace(
            "robot = \"robots/planar2r.toml\"",
            &format!(
                "robot = {:?}",
                manifest("configs/robots/planar2r.toml")
                    .display()
                    .to_string()
            ),
        )
        .replace("duration = 2.0", "duration = 60.0")
        + "\n[link]\nseed = 9\nstate = { loss = 0.01 }\ncommand = { loss = 0.02, mean_burst = 2.0 }\n";
    let exp = load(&dir, &text);
    let s = run_lockstep_in_process(&exp, 0.0).unwrap();
    let r = s.reality.clone().unwrap();
    // lockstep has no timing misses: every tick without a command is injected
    assert_eq!(s.missed_commands, 0);
    assert_eq!(
        s.commands_not_applied,
        r.injected_state_losses + r.injected_command_losses
    );
    let n = s.ticks as f64;
    // states: Bernoulli 1 % (σ = 0.04 %); commands: 2 % of those sent
    assert!(
        (r.injected_state_losses as f64 / n - 0.01).abs() < 0.002,
        "{r:?}"
    );
    let sent = n - r.injected_state_losses as f64;
    assert!(
        (r.injected_command_losses as f64 / sent - 0.02).abs() < 0.004,
        "{r:?}"
    );
    // bit-reproducible: the same seeds give the same run
    assert_eq!(run_lockstep_in_process(&exp, 0.0).unwrap(), s);
    // and another seed another one
    let other = load(&dir, &text.replace("seed = 9", "seed = 10"));
    assert_ne!(
        run_lockstep_in_process(&other, 0.0).unwrap().reality,
        s.reality
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_tool_weighs_m_g_and_the_compensated_wrench_is_zero_at_rest() {
    let dir = temp_dir("tool");
    let base = format!(
        r#"[experiment]
name = "reality_tool"
robot = {:?}
rate_hz = 1000.0
duration = 0.1
clock = "lockstep"
q0 = [0.3, 0.8]

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"

[sensor]
frame = "tip"
tool = {{ mass = 0.8, com = [0.05, 0.0, 0.0] }}
"#,
        manifest("configs/robots/planar2r.toml")
            .display()
            .to_string()
    );
    for told in [false, true] {
        let text = if told {
            format!("{base}\n[controller_model.tool]\nmass = 0.8\ncom = [0.05, 0.0, 0.0]\n")
        } else {
            base.clone()
        };
        let exp = load(&dir, &text);
        let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let mut ctrl = ControllerCore::of(&exp).unwrap();
        let w = plant.state().sensor_wrench().unwrap();
        let f = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        assert!((f - 0.8 * 9.81).abs() < 1e-12, "|F| = {f}");
        let state = *plant.state();
        ctrl.answer(&state, 0);
        let seen = ctrl.last_wrench().unwrap();
        if told {
            assert!(seen.iter().all(|v| v.abs() < 1e-12), "{seen:?}");
        } else {
            assert_eq!(seen, w);
        }
        // the plant carries the tool: gravity compensation by a controller
        // that knows it holds the arm still
        for _ in 0..100 {
            let state = *plant.state();
            let cmd = *ctrl.answer(&state, 0);
            plant.tick(Some(&cmd));
        }
        let drift = (plant.plant().q[0] - 0.3).abs();
        if told {
            assert!(drift < 1e-9, "{drift}");
        } else {
            assert!(drift > 1e-6, "{drift}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_payload_event_changes_the_plants_gravity_torque_at_its_tick() {
    let dir = temp_dir("payload");
    let text = format!(
        r#"[experiment]
name = "reality_payload"
robot = {:?}
rate_hz = 1000.0
duration = 0.1
clock = "lockstep"
q0 = [0.3, 0.8]

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"

[[plant.payload_event]]
t = 0.05
action = "attach"
mass = 2.0
com = [0.1, 0.0, 0.0]
"#,
        manifest("configs/robots/planar2r.toml")
            .display()
            .to_string()
    );
    let exp = load(&dir, &text);
    let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::of(&exp).unwrap();
    let mut g = [0.0; 2];
    let m = exp.plant_model.clone();
    let tip = m.frame_index("tip").unwrap();
    for k in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        plant.tick(Some(&cmd));
        let mut p = plant.plant().clone();
        p.gravity_torque(&mut g);
        // the robot's own gravity at this q, and J_cᵀ m g of the payload
        let q = p.q.as_slice().to_vec();
        let mut d = Data::new(&m);
        let g0 = dynamics::gravity(&m, &mut d, &q).clone();
        dynamics::frame_jacobian(
            &m,
            &mut d,
            &q,
            tip,
            dynamics::ReferenceFrame::LocalWorldAligned,
        );
        let r = d.o_m_f[tip].rot * nalgebra::Vector3::new(0.1, 0.0, 0.0);
        let jc = d.jacobian.rows(0, 3).into_owned() - r.cross_matrix() * d.jacobian.rows(3, 3);
        let payload = -(jc.transpose() * (m.gravity * 2.0));
        // state k+1 was stepped from state k: the event at tick 50 acts
        // from the step that starts there
        let attached = k >= 50;
        for i in 0..2 {
            let want = g0[i] + if attached { payload[i] } else { 0.0 };
            assert!((g[i] - want).abs() < 1e-9, "tick {k}: {g:?} vs {want}");
        }
    }
    assert_eq!(plant.summary().reality.unwrap().payload_changes, 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_plant_and_controller_ticks_with_every_model_on_do_not_allocate() {
    let dir = temp_dir("alloc");
    let text = format!(
        r#"[experiment]
name = "reality_alloc"
robot = {:?}
rate_hz = 1000.0
duration = 1.0
clock = "lockstep"
q0 = [0.3, 0.8]

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"

[link]
seed = 3
state = {{ delay_ticks = [0, 2], loss = 0.02 }}
command = {{ delay_ticks = 1, loss = 0.05, mean_burst = 3.0 }}

[sensor]
frame = "tip"
bias = [0.1, 0.2, 0.3, 0.0, 0.0, 0.01]
force_noise = 0.1
torque_noise = 0.01
cutoff_hz = 100.0
tool = {{ mass = 0.5, com = [0.05, 0.0, 0.0] }}

[sensor.joints]
counts_per_revolution = 65536
q_noise = 1e-5
qd_noise = 1e-3
q_bias = [0.001, -0.001]
velocity = "filtered"
cutoff_hz = 50.0

[actuator]
bandwidth_hz = 100.0
torque_resolution = 0.01

[[plant.payload_event]]
t = 0.5
action = "attach"
mass = 1.0

[[plant.payload_event]]
t = 0.7
action = "release"

[controller_model.tool]
mass = 0.5
com = [0.05, 0.0, 0.0]
"#,
        manifest("configs/robots/planar2r.toml")
            .display()
            .to_string()
    );
    let exp = load(&dir, &text);
    assert!(!exp.reality.is_ideal());
    let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::of(&exp).unwrap();
    let mut step = || {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        plant.tick(Some(&cmd));
    };
    for _ in 0..100 {
        step();
    }
    let n = counting_alloc::allocations_in(|| {
        for _ in 100..exp.ticks {
            step();
        }
    });
    assert_eq!(n, 0, "{n} allocations in {} ticks", exp.ticks - 100);
    let r = plant.summary().reality.unwrap();
    assert_eq!(r.payload_changes, 2);
    assert!(
        r.injected_state_losses > 0 && r.injected_command_losses > 0,
        "{r:?}"
    );
    assert!(r.q_estimation_rms.iter().all(|e| *e > 0.0));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_shipped_experiment_runs_with_every_model() {
    let exp = Experiment::load(
        &manifest("configs/planar2r_between_model_and_robot.toml"),
        &Overrides::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let s = run_lockstep_in_process(&exp, 0.5).unwrap();
    let r = s.reality.clone().unwrap();
    assert_eq!(r.payload_changes, 2);
    assert_eq!(s.missed_commands, 0);
    assert!(
        s.commands_not_applied > 0 && s.safe_mode_entries == 0,
        "{s:?}"
    );
    // the PD holds its goal on the true state despite all of it
    assert!(s.joint_rms_error_rad.iter().all(|e| *e < 0.05), "{s:?}");
    // the tool is compensated: the wrench bias seen is the sensor's bias
    // plus the (uncompensated, plant-side) tool weight
    let b = r.wrench_bias_seen.unwrap();
    let f = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    assert!(f > 0.3 * 9.81 - 0.5 && f < 0.3 * 9.81 + 0.5, "{b:?}");
}
