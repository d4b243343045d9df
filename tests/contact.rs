//! Contact physics against closed forms that do not depend on how the
//! plant computes contact: a body resting on a plane carries exactly its
//! weight, a frictionless plane exerts no tangential force (the body
//! slides down an incline as ½ g sin θ t²), friction balances the slope,
//! several planes and frames act at once, and the sampled contact becomes
//! unstable where the stated criterion (`sim::contact_step_growth`) says.
//!
//! `cargo test --release --test contact sweep -- --nocapture` prints the
//! stiffness × rate sweep (`tools/contact_sweep.sh`).

use nalgebra::{Isometry3, Matrix3, Vector3};
use torqueloop::model::{Body, Frame, Joint, JointKind, JointLimits, Model, ModelBuilder};
use torqueloop::sim::{
    ContactPlane, Environment, GROWTH_TOLERANCE, Integrator, PlaneConfig, Plant, PlantFriction,
    PlantLimits, PlantOptions, contact_step_growth,
};

const G: f64 = 9.81;

fn options(integrator: Integrator) -> PlantOptions {
    PlantOptions {
        integrator,
        friction: PlantFriction {
            enabled: false,
            ..Default::default()
        },
        limits: PlantLimits {
            enabled: false,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn prismatic(name: &str, parent: Option<usize>, axis: Vector3<f64>) -> Joint {
    Joint {
        name: name.into(),
        kind: JointKind::Prismatic,
        parent,
        placement: Isometry3::identity(),
        axis,
        limits: JointLimits::default(),
        friction: Default::default(),
    }
}

fn point_body(mass: f64) -> Body {
    Body {
        mass,
        com: Vector3::zeros(),
        inertia_com: Matrix3::zeros(),
    }
}

/// A point mass `m` on three massless prismatic joints x, y, z (gravity
/// −z): its mass matrix is `m I`, a free point in space. Frame `foot` at
/// the mass.
fn point_mass(m: f64) -> Model {
    let mut b = ModelBuilder::new("test", "point");
    let massless = point_body(0.0);
    b.add_joint(prismatic("x", None, Vector3::x()), massless);
    b.add_joint(prismatic("y", Some(0), Vector3::y()), massless);
    b.add_joint(prismatic("z", Some(1), Vector3::z()), point_body(m));
    b.add_frame(Frame {
        name: "foot".into(),
        parent: Some(2),
        placement: Isometry3::identity(),
    });
    b.gravity = Some(Vector3::new(0.0, 0.0, -G));
    b.build().expect("valid model")
}

/// A body of mass `m` on one vertical prismatic joint.
fn slider(m: f64) -> Model {
    let mut b = ModelBuilder::new("test", "slider");
    b.add_joint(prismatic("z", None, Vector3::z()), point_body(m));
    b.add_frame(Frame {
        name: "foot".into(),
        parent: Some(0),
        placement: Isometry3::identity(),
    });
    b.gravity = Some(Vector3::new(0.0, 0.0, -G));
    b.build().expect("valid model")
}

fn plane(normal: [f64; 3], k: f64, d: f64, mu: f64) -> PlaneConfig {
    PlaneConfig {
        frame: "foot".into(),
        point: [0.0; 3],
        normal,
        stiffness: k,
        damping: d,
        friction: mu,
        slip_velocity: 0.01,
        radius: 0.0,
    }
}

fn plant_in(model: &Model, planes: &[PlaneConfig], q0: &[f64], h: f64, sensor: bool) -> Plant {
    let opts = options(Integrator::Rk4);
    let env =
        Environment::new(model, planes, q0, opts.integrator, h).unwrap_or_else(|e| panic!("{e:?}"));
    let foot = model.frame_index("foot");
    Plant::new(model.clone(), opts, q0).with_environment(env, foot.filter(|_| sensor))
}

#[test]
fn a_body_resting_on_a_plane_carries_its_weight() {
    let m = 2.5;
    let (k, h) = (2.0e4, 1e-3);
    let model = slider(m);
    // dropped from 5 mm, damped at ζ = 0.7
    let d = 2.0 * 0.7 * (k * m).sqrt();
    let mut p = plant_in(
        &model,
        &[plane([0.0, 0.0, 1.0], k, d, 0.0)],
        &[0.005],
        h,
        true,
    );
    for _ in 0..4000 {
        p.step(&[0.0], h);
    }
    let c = p.contacts()[0];
    let w = m * G;
    assert!(c.active);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        rel(c.normal_force, w) < 1e-6,
        "F_n = {} vs m g = {w}",
        c.normal_force
    );
    assert!(rel(c.force.z, w) < 1e-6 && c.force.x == 0.0 && c.force.y == 0.0);
    assert!(rel(c.penetration, w / k) < 1e-6, "δ = {}", c.penetration);
    // the sensor at the foot reads the same push, no moment
    let s = p.sensor_wrench().expect("a sensor");
    assert!(rel(s[2], w) < 1e-6 && s[0] == 0.0 && s[1] == 0.0, "{s:?}");
    assert!(s[3..].iter().all(|v| v.abs() < 1e-12), "{s:?}");
}

#[test]
fn a_point_mass_on_a_frictionless_incline_slides_as_the_closed_form() {
    let m = 1.5;
    let th: f64 = 0.3;
    let n = [th.sin(), 0.0, th.cos()];
    let (k, h) = (1.0e4, 1e-3);
    let model = point_mass(m);
    let d = 2.0 * (k * m).sqrt(); // ζ = 1: the normal mode settles fast
    let mut p = plant_in(&model, &[plane(n, k, d, 0.0)], &[0.0; 3], h, false);
    let nv = Vector3::from(n);
    // down-slope unit vector in the x–z plane
    let t = Vector3::new(th.cos(), 0.0, -th.sin());
    let steps = 2000;
    for _ in 0..steps {
        p.step(&[0.0; 3], h);
        let c = p.contacts()[0];
        let f = c.force;
        let tangential = f - nv * nv.dot(&f);
        assert!(
            tangential.norm() <= 1e-12 * f.norm().max(1.0),
            "{tangential:?}"
        );
    }
    let c = p.contacts()[0];
    assert!((c.normal_force - m * G * th.cos()).abs() < 1e-6 * m * G);
    // the tangential motion is the frictionless closed form ½ g sin θ t²
    // (the normal force never acts along t)
    let x = Vector3::new(p.q[0], p.q[1], p.q[2]);
    let time = steps as f64 * h;
    let want = 0.5 * G * th.sin() * time * time;
    assert!(
        (t.dot(&x) - want).abs() < 1e-9 * want,
        "{} vs {want}",
        t.dot(&x)
    );
    assert!(p.q[1].abs() < 1e-15);
}

#[test]
fn friction_holds_the_slope_force() {
    // μ = 0.5 > tan 0.3: in steady (regularised) creep the tangential
    // force balances m g sin θ and the normal force m g cos θ.
    let m = 1.5;
    let th: f64 = 0.3;
    let n = [th.sin(), 0.0, th.cos()];
    let (k, h) = (1.0e4, 1e-3);
    let model = point_mass(m);
    let d = 2.0 * (k * m).sqrt();
    let mut p = plant_in(&model, &[plane(n, k, d, 0.5)], &[0.0; 3], h, false);
    for _ in 0..5000 {
        p.step(&[0.0; 3], h);
    }
    let c = p.contacts()[0];
    let nv = Vector3::from(n);
    let tangential = c.force - nv * c.normal_force;
    let w = m * G;
    assert!(
        (tangential.norm() - w * th.sin()).abs() < 1e-6 * w,
        "{tangential:?}"
    );
    assert!((c.normal_force - w * th.cos()).abs() < 1e-6 * w);
    // total contact force = the weight, upwards
    assert!((c.force - Vector3::new(0.0, 0.0, w)).norm() < 1e-6 * w);
    // creeping, slower than the slip velocity
    let v = (p.qd[0].powi(2) + p.qd[2].powi(2)).sqrt();
    assert!(v > 0.0 && v < 0.01, "{v}");
}

#[test]
fn several_planes_and_frames_act_together() {
    // The point mass in a corner: a floor (normal +z) and a wall
    // (normal −x) at x = 0.02, pushed into the wall by 3 N: the floor
    // carries the weight, the wall the push.
    let m = 1.0;
    let (k, h) = (1.0e4, 1e-3);
    let model = point_mass(m);
    let d = 2.0 * (k * m).sqrt();
    let mut wall = plane([-1.0, 0.0, 0.0], k, d, 0.0);
    wall.point = [0.02, 0.0, 0.0];
    let mut p = plant_in(
        &model,
        &[plane([0.0, 0.0, 1.0], k, d, 0.0), wall],
        &[0.0; 3],
        h,
        true,
    );
    for _ in 0..4000 {
        p.step(&[3.0, 0.0, 0.0], h);
    }
    let (floor, wall) = (p.contacts()[0], p.contacts()[1]);
    assert!(floor.active && wall.active);
    assert!((floor.normal_force - m * G).abs() < 1e-6 * m * G);
    assert!((wall.normal_force - 3.0).abs() < 1e-6 * 3.0);
    assert!((wall.force + Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-6 * 3.0);
    // the sensor at the mass reads the sum of both
    let s = p.sensor_wrench().unwrap();
    assert!(
        (s[0] + 3.0).abs() < 1e-5 && (s[2] - m * G).abs() < 1e-5,
        "{s:?}"
    );
}

#[test]
fn a_robot_starting_inside_a_surface_is_refused() {
    let model = slider(1.0);
    let e = Environment::new(
        &model,
        &[plane([0.0, 0.0, 1.0], 1e4, 0.0, 0.0)],
        &[-0.002],
        Integrator::Rk4,
        1e-3,
    )
    .unwrap_err();
    assert_eq!((e.0, e.1), (0, "point"));
    assert!(e.2.contains("2.000 mm inside"), "{}", e.2);
    // touching (δ = 0) is fine
    assert!(
        Environment::new(
            &model,
            &[plane([0.0, 0.0, 1.0], 1e4, 0.0, 0.0)],
            &[0.0],
            Integrator::Rk4,
            1e-3
        )
        .is_ok()
    );
}

/// Whether the sampled contact of a slider of mass `m` resting on a plane
/// of stiffness `k` (undamped) grows from a small perturbation in `steps`
/// steps of size `h`.
fn observed_unstable(integrator: Integrator, m: f64, k: f64, h: f64, steps: usize) -> bool {
    let model = slider(m);
    // Built by hand: it starts inside the surface, at its equilibrium,
    // which Environment::new refuses.
    let p0 = plane([0.0, 0.0, 1.0], k, 0.0, 0.0);
    let env = Environment {
        planes: vec![ContactPlane {
            frame: 0,
            point: Vector3::zeros(),
            normal: Vector3::z(),
            stiffness: p0.stiffness,
            damping: 0.0,
            friction: 0.0,
            slip_velocity: 0.01,
            radius: 0.0,
        }],
        effective_mass: vec![m],
        warnings: vec![],
    };
    let delta0 = m * G / k;
    let eps = 1e-4 * delta0;
    let mut p =
        Plant::new(model, options(integrator), &[-delta0 + eps]).with_environment(env, None);
    for _ in 0..steps {
        p.step(&[0.0], h);
        let dev = (p.q[0] + delta0).abs();
        if !dev.is_finite() || dev > 100.0 * eps {
            return true;
        }
    }
    false
}

#[test]
fn sweep_of_stiffness_and_rate_matches_the_stability_criterion() {
    let m = 1.0;
    let steps = 5000;
    let mut checked = 0;
    println!("integrator          rate_hz   stiffness   ω·h     ρ        predicted  observed");
    for integrator in [Integrator::Rk4, Integrator::SemiImplicitEuler] {
        for rate in [500.0, 1000.0, 2000.0, 5000.0] {
            let h = 1.0 / rate;
            for e in 0..=24 {
                let k = 10f64.powf(3.1 + 0.25 * e as f64);
                let wh = (k / m).sqrt() * h;
                let rho = contact_step_growth(integrator, m, k, 0.0, h);
                let observed = observed_unstable(integrator, m, k, h, steps);
                // Decided: stable (ρ ≤ 1), or growing by > 10³ in the run.
                // (semi-implicit Euler is symplectic: ρ = 1 exactly when stable)
                let predicted = if rho <= 1.0 + GROWTH_TOLERANCE {
                    Some(false)
                } else if rho.powi(steps as i32) > 1e3 {
                    Some(true)
                } else {
                    None
                };
                println!(
                    "{:<18} {rate:>8} {k:>11.3e} {wh:>7.3} {rho:>8.5} {:>10} {observed:>9}",
                    format!("{integrator:?}"),
                    predicted.map_or("marginal".to_string(), |p| p.to_string()),
                );
                if let Some(p) = predicted {
                    assert_eq!(
                        p, observed,
                        "{integrator:?} at {rate} Hz, k = {k:e}: ω h = {wh}, ρ = {rho}"
                    );
                    checked += 1;
                }
            }
        }
    }
    // the boundaries themselves: undamped RK4 at ω h = 2√2, SIE at 2
    let at = |i, wh: f64| contact_step_growth(i, 1.0, wh * wh, 0.0, 1.0);
    assert!(at(Integrator::Rk4, 2.82) <= 1.0 && at(Integrator::Rk4, 2.84) > 1.0);
    assert!(
        at(Integrator::SemiImplicitEuler, 1.99) <= 1.0 + 1e-12
            && at(Integrator::SemiImplicitEuler, 2.01) > 1.0
    );
    assert!(checked > 150, "{checked}");
}

/// A planar 2R held by PD + gravity at a posture beyond a wall: it moves
/// into the wall and presses. Recorded in process and analysed; the
/// figures must be what the plant itself saw tick by tick.
#[test]
fn a_recorded_contact_run_is_analysed_as_the_plant_saw_it() {
    use torqueloop::analysis::{AnalyzeOptions, analyze_file, report};
    use torqueloop::config::{Experiment, Overrides};
    use torqueloop::process::recorder::record_lockstep_in_process;
    use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};

    let text = r#"[experiment]
name = "contact_e2e"
robot = "robots/planar2r.toml"
rate_hz = 1000.0
duration = 1.5
clock = "lockstep"
q0 = [0.0, 1.5]

[controller]
law = "pd_gravity"
kp = 60.0

[trajectory.joint]
type = "hold"
q = [0.0, 1.2]

[[environment.plane]]
frame = "tip"
point = [0.56, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
stiffness = 2.0e4
damping = 20.0
friction = 0.2

[sensor]
frame = "tip"
"#;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/contact_e2e.toml");
    let exp =
        Experiment::from_str(text, &path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    // the truth, tick by tick, from the same deterministic loop
    let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::new(exp.build_controller().unwrap());
    let (mut ticks, mut losses, mut peak, mut pen, mut was) = (0u64, 0u64, 0.0f64, 0.0f64, false);
    let mut sum = 0.0;
    let mut sensor_ok = true;
    for _ in 0..exp.ticks {
        let cmd = *ctrl.answer(plant.state(), 0);
        plant.tick(Some(&cmd));
        let c = plant.contact_record();
        let active = c.active != 0;
        if active {
            ticks += 1;
            sum += c.normal_force[0];
            peak = peak.max(c.normal_force[0]);
            pen = pen.max(c.penetration[0]);
        } else if was {
            losses += 1;
        }
        was = active;
        // the sensor at the tip reads the wall's force, rotated into the tip
        let s = plant.state().sensor_wrench().expect("a sensor");
        let f = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        let g = c.force[0];
        sensor_ok &= (f - (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt()).abs() < 1e-9;
    }
    assert!(sensor_ok, "the sensor reads the contact force's magnitude");
    assert!(ticks > 500, "in contact for {ticks} ticks");
    assert!(peak > 0.0 && pen > 0.0);

    let dir = std::env::temp_dir().join(format!("torqueloop-contact-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("contact.mcap");
    record_lockstep_in_process(&exp, &log, 0.0).unwrap();
    let opts = AnalyzeOptions::default();
    let a = analyze_file(&log, &opts, &mut |_, _| {}).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let c = a.contact.as_ref().expect("contact figures");
    let t = exp.period();
    assert!(
        (c.time_in_contact_s - ticks as f64 * t).abs() < 1e-9,
        "{c:?}"
    );
    assert_eq!(c.contact_losses, losses);
    assert_eq!(c.peak_contact_force_n, Some(peak));
    assert_eq!(c.penetration_max_m, Some(pen));
    let mean = sum / ticks as f64;
    assert!((c.contact_force_mean_n.unwrap() - mean).abs() < 1e-9 * mean);
    assert!(c.contact_energy_injected_j.is_some_and(f64::is_finite));
    // a force law's reference is not in this run
    assert_eq!(c.force_error_samples, 0);
    let j = report::json(&a);
    assert_eq!(j["contact_losses"], serde_json::json!(losses));
    assert!(j["force_rms_error_n"].is_null());
}

/// The run metadata names the planes the tool touches (`tool_planes`):
/// the tip's plane (the end effector), not the one of the first link; and
/// every state has its `/plant/tau_ext`.
#[test]
fn the_log_names_the_tool_planes_and_carries_the_true_tau_ext() {
    use std::collections::BTreeMap;
    use torqueloop::config::{Experiment, Overrides};
    use torqueloop::log::reader::{ChannelInfo, LogVisitor, MessageRef, read_file};
    use torqueloop::process::recorder::record_lockstep_in_process;

    let text = r#"[experiment]
name = "tool_planes"
robot = "robots/planar2r.toml"
rate_hz = 1000.0
duration = 0.05
clock = "lockstep"
q0 = [0.0, 1.5]

[controller]
law = "pd_gravity"
kp = 60.0

[trajectory.joint]
type = "hold"
q = [0.0, 1.2]

[[environment.plane]]
frame = "tip"
point = [0.56, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
stiffness = 2.0e4
damping = 20.0

[[environment.plane]]
frame = "link1"
point = [0.0, -0.5, 0.0]
normal = [0.0, 1.0, 0.0]
stiffness = 2.0e4
damping = 20.0
"#;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tool_planes.toml");
    let exp =
        Experiment::from_str(text, &path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let dir = std::env::temp_dir().join(format!("torqueloop-tool-planes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("tool_planes.mcap");
    record_lockstep_in_process(&exp, &log, 0.0).unwrap();
    #[derive(Default)]
    struct V {
        run: BTreeMap<String, String>,
        tau_ext_channel: Option<u16>,
        tau_ext: u64,
    }
    impl LogVisitor for V {
        fn channel(&mut self, c: &ChannelInfo) {
            if c.topic == "/plant/tau_ext" {
                assert_eq!(c.schema_name, "sensor_msgs/msg/JointState");
                self.tau_ext_channel = Some(c.id);
            }
        }
        fn message(&mut self, m: &MessageRef<'_>) {
            if Some(m.channel_id) == self.tau_ext_channel {
                self.tau_ext += 1;
            }
        }
        fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
            if name == "torqueloop.run" {
                self.run = e.clone();
            }
        }
    }
    let mut v = V::default();
    read_file(&log, &mut v, &Default::default()).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(
        v.run.get("contact_frames").map(String::as_str),
        Some("tip,link1")
    );
    assert_eq!(v.run.get("tool_planes").map(String::as_str), Some("0"));
    // no selection of force directions for a motion law
    assert!(!v.run.contains_key("force_directions"));
    assert_eq!(v.tau_ext, exp.ticks + 1);
}
