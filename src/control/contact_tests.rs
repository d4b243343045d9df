//! Contact tests of the force-related laws on the dynamics alone: an RK4
//! plant (ABA on the exact model) whose end-effector point touches a
//! frictionless compliant plane, the contact force `F = max(0, K_w δ − c_w
//! δ̇·…) n` entering as `τ_ext = J_vᵀ F` at every RK4 stage. The controller
//! gets the plant's applied torque through its own [`MomentumObserver`] and
//! the exact contact wrench as the "sensor". (The closed loops with the
//! real plant and its contact model are in `tests/contact_control.rs`.)

use std::path::Path;

use nalgebra::{DVector, Vector3};

use super::*;
use crate::dynamics::{Data, ReferenceFrame, aba, forward_kinematics, frame_jacobian};
use crate::model::Model;
use crate::model::robot_file::load_model;
use crate::sim::{Integrator, IntegratorWorkspace};
use crate::trajectory::{CartesianTrajectory, Line, TimeScaling};

pub(super) const H: f64 = 1e-3;

pub(super) fn robot(name: &str) -> Model {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/robots/{name}.toml"));
    load_model(&path)
        .unwrap_or_else(|e| panic!("{e}"))
        .without_friction()
}

/// A compliant frictionless plane touched by the model's end-effector
/// point.
#[derive(Clone, Copy, Debug)]
pub(super) struct Wall {
    pub point: Vector3<f64>,
    /// Outward unit normal.
    pub normal: Vector3<f64>,
    pub stiffness: f64,
    pub damping: f64,
}

impl Wall {
    /// The force on the robot for the point `x` moving at `v`.
    pub fn force(&self, x: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let depth = -(x - self.point).dot(&self.normal);
        if depth <= 0.0 {
            return Vector3::zeros();
        }
        let rate = -v.dot(&self.normal);
        let f_n = (self.stiffness * depth + self.damping * rate).max(0.0);
        self.normal * f_n
    }
}

/// One tick's record of [`simulate`].
#[derive(Clone, Debug)]
pub(super) struct Tick {
    pub t: f64,
    pub x: Vector3<f64>,
    /// Contact force on the robot at the state.
    pub force: Vector3<f64>,
    pub out: ControlOutput,
    /// The observer's estimate at the state.
    pub tau_ext_est: DVector<f64>,
    /// `Jᵀ F` at the state.
    pub tau_ext: DVector<f64>,
}

/// Closed loop from `(q0, 0)` for `t_end` s against `wall`; the observer
/// (gain 50/s) runs like the controller loop's, the sensor wrench is the
/// exact contact force. Every tick goes to `observe`.
pub(super) fn simulate(
    plant: &Model,
    ctrl: &mut dyn Controller,
    q0: &[f64],
    wall: &Wall,
    t_end: f64,
    mut observe: impl FnMut(&Tick),
) -> (Vec<f64>, Vec<f64>) {
    let n = plant.dof();
    let frame = plant.ee_frame;
    let mut data = Data::new(plant);
    let mut kin = Data::new(plant);
    let mut ws = IntegratorWorkspace::new(n);
    let mut out = ControlOutput::new(n);
    let mut obs = MomentumObserver::new(plant.clone(), DVector::from_element(n, 50.0));
    let mut q = q0.to_vec();
    let mut qd = vec![0.0; n];
    let mut tau_applied = vec![0.0; n];
    let mut tau_ext = DVector::zeros(n);
    // contact force at (q, q̇) into tau_ext; returns the force
    let contact = |kin: &mut Data, q: &[f64], qd: &[f64], tau_ext: &mut DVector<f64>| {
        frame_jacobian(plant, kin, q, frame, ReferenceFrame::LocalWorldAligned);
        let x = kin.o_m_f[frame].trans;
        let mut v = Vector3::zeros();
        for r in 0..3 {
            v[r] = (0..n).map(|c| kin.jacobian[(r, c)] * qd[c]).sum();
        }
        let f = wall.force(&x, &v);
        for c in 0..n {
            tau_ext[c] = (0..3).map(|r| kin.jacobian[(r, c)] * f[r]).sum();
        }
        (x, f)
    };
    let steps = (t_end / H).round() as usize;
    for k in 0..steps {
        let t = k as f64 * H;
        let (x, f) = contact(&mut kin, &q, &qd, &mut tau_ext);
        let est = obs.update(t, &q, &qd, &tau_applied).clone();
        // the sensor at the end-effector frame: its axes, about its origin
        let local = kin.o_m_f[frame].rot.transpose() * f;
        let w = [local.x, local.y, local.z, 0.0, 0.0, 0.0];
        ctrl.sense(&Sensed {
            tau_ext: Some(est.as_slice()),
            wrench: Some(SensorWrench { frame, wrench: w }),
        });
        ctrl.compute(t, &q, &qd, &mut out);
        assert!(out.tau.iter().all(|v| v.is_finite()), "t = {t}");
        observe(&Tick {
            t,
            x,
            force: f,
            out: out.clone(),
            tau_ext_est: est,
            tau_ext: tau_ext.clone(),
        });
        tau_applied.copy_from_slice(out.tau.as_slice());
        let tau = out.tau.as_slice();
        let mut ext = DVector::zeros(n);
        let mut all = vec![0.0; n];
        Integrator::Rk4.step(&mut q, &mut qd, H, &mut ws, |q, qd, acc| {
            contact(&mut kin, q, qd, &mut ext);
            for i in 0..n {
                all[i] = tau[i] + ext[i];
            }
            acc.copy_from_slice(aba(plant, &mut data, q, qd, &all).as_slice());
        });
    }
    (q, qd)
}

pub(super) fn ee_position(model: &Model, q: &[f64]) -> Vector3<f64> {
    let mut d = Data::new(model);
    forward_kinematics(model, &mut d, q);
    d.o_m_f[model.ee_frame].trans
}

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// The Panda's ready pose (the shipped experiments' `q0`).
pub(super) const PANDA_Q0: [f64; 7] = [
    0.0,
    -FRAC_PI_4,
    0.0,
    -3.0 * FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    FRAC_PI_4,
];

/// The Panda's tool moves along a quintic line to a target `d` behind a
/// wall of stiffness `K_w` (normal −x, frictionless); with stiffness `K_c`
/// along the normal it settles at `F = K_c K_w / (K_c + K_w) · d` (springs
/// in series), with no tangential force; the momentum observer converges to
/// the true `Jᵀ F`.
#[test]
fn impedance_settles_at_the_series_spring_force_behind_a_wall() {
    let m = robot("panda");
    let x0 = ee_position(&m, &PANDA_Q0);
    let (kc, kw, d) = (1000.0, 5000.0, 0.02);
    let gap = 0.03;
    let wall = Wall {
        point: x0 + Vector3::new(gap, 0.0, 0.0),
        normal: -Vector3::x(),
        stiffness: kw,
        damping: 50.0,
    };
    let mut ee = nalgebra::Isometry3::identity();
    {
        let mut dd = Data::new(&m);
        forward_kinematics(&m, &mut dd, &PANDA_Q0);
        let f = dd.o_m_f[m.ee_frame];
        ee.translation.vector = f.trans;
        ee.rotation = nalgebra::UnitQuaternion::from_matrix(&f.rot);
    }
    let end = ee.translation.vector + Vector3::new(gap + d, 0.0, 0.0);
    let line = Line::new(
        ee.translation.vector,
        end,
        ee.rotation,
        TimeScaling::quintic(1.0).unwrap(),
    )
    .unwrap();
    let cfg: ControllerConfig = toml::from_str(&format!(
        "law = \"cartesian_impedance\"\nstiffness = [{kc}, 3000.0, 3000.0]\n\
         orientation_stiffness = 150.0\ndamping_ratio = 1.0\n"
    ))
    .unwrap();
    let mut c = build_controller(
        &cfg,
        m.clone(),
        Reference::Cartesian(CartesianTrajectory::Line(line)),
    )
    .unwrap();
    let mut last = None;
    let mut peak = 0.0f64;
    simulate(&m, c.as_mut(), &PANDA_Q0, &wall, 4.0, |tick| {
        peak = peak.max(tick.force.norm());
        last = Some(tick.clone());
    });
    let last = last.unwrap();
    let want = kc * kw / (kc + kw) * d;
    let f = last.force;
    assert!(
        ((f.x.abs() - want) / want).abs() < 0.01,
        "normal force {} N, closed form {want} N",
        f.x.abs()
    );
    assert!(f.y.abs() + f.z.abs() < 1e-12, "tangential {f}");
    let depth = (last.x - wall.point).dot(&-wall.normal);
    let want_depth = kc / (kc + kw) * d;
    assert!(((depth - want_depth) / want_depth).abs() < 0.01, "{depth}");
    // the observer sees the contact torque
    let err = (&last.tau_ext_est - &last.tau_ext).amax();
    assert!(
        err < 1e-3 * last.tau_ext.amax(),
        "{} vs {}",
        last.tau_ext_est,
        last.tau_ext
    );
    assert!(peak >= want, "{peak}");
}

/// The planar arm approaches a frictionless wall (normal −x) at the
/// declared approach velocity, then pushes it with 10 N (ramped) while its
/// tool slides 0.2 m down along it: the force settles within 1 % of the
/// reference with the sensor and with the observer, the contact is not
/// lost after settling (from 1.5 s), and the tool follows the line along
/// the wall within 1 mm.
#[test]
fn hybrid_pushes_a_wall_with_10_n_while_sliding_along_it() {
    let m = robot("planar2r");
    let q0 = [0.0, std::f64::consts::FRAC_PI_2];
    let x0 = ee_position(&m, &q0);
    let wall = Wall {
        point: x0 + Vector3::new(0.04, 0.0, 0.0),
        normal: -Vector3::x(),
        stiffness: 2.0e4,
        damping: 20.0,
    };
    let start = nalgebra::Isometry3::translation(x0.x, x0.y, x0.z);
    let line = Line::new(
        x0,
        x0 + Vector3::new(0.0, -0.2, 0.0),
        start.rotation,
        TimeScaling::quintic(2.0).unwrap(),
    )
    .unwrap();
    for source in ["sensor", "observer"] {
        let cfg: ControllerConfig = toml::from_str(&format!(
            "law = \"hybrid_force\"\nkp = 400.0\nselection = [1, 0]\nforce = 10.0\n\
             force_ramp = 0.2\nforce_damping = 60.0\nforce_source = \"{source}\"\n"
        ))
        .unwrap();
        let mut c = build_controller(
            &cfg,
            m.clone(),
            Reference::Cartesian(CartesianTrajectory::Line(line.clone())),
        )
        .unwrap();
        let (mut first, mut losses, mut was) = (None, 0, false);
        let (mut worst, mut y_err) = (0.0f64, 0.0f64);
        simulate(&m, c.as_mut(), &q0, &wall, 3.5, |tick| {
            let on = tick.out.in_contact;
            if on && first.is_none() {
                first = Some(tick.t);
            }
            // after settling (the impact may bounce once or twice)
            if was && !on && tick.t > 1.5 {
                losses += 1;
            }
            was = on;
            if tick.t > 2.5 {
                let f = tick.force.x.abs();
                worst = worst.max((f - 10.0).abs() / 10.0);
                assert!((tick.out.force_ref[0] - 10.0).abs() < 1e-12);
                let (want, _) = tick.out.x_d().unwrap();
                y_err = y_err.max((tick.x.y - want.y).abs());
            }
        });
        let first = first.expect("the tool reaches the wall");
        // 4 cm at 5 cm/s
        assert!(
            (0.6..1.0).contains(&first),
            "{source}: contact at {first} s"
        );
        assert_eq!(losses, 0, "{source}: contact lost after settling");
        assert!(worst < 0.01, "{source}: steady-state force error {worst}");
        assert!(y_err < 1e-3, "{source}: tangential error {y_err} m");
    }
}
