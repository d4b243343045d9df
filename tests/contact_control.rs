//! Lockstep closed loops of the force-related control laws against the
//! plant's contact model (`[[environment.plane]]`, `[sensor]`): the shipped
//! contact experiments, plant and controller chained in-process
//! (`PlantCore`/`ControllerCore`, the ticks of a lockstep run over IPC),
//! every tick inspected. The numbers asserted are the experiments' own
//! closed forms and requirements, not the laws' outputs.

mod common;

use nalgebra::{DVector, Vector3};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::dynamics::{self, Data, ReferenceFrame};
use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};

fn experiment(file: &str) -> Experiment {
    let path = common::repo_path(&format!("configs/{file}"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
}

/// One tick as the tests see it: at state k, before the step.
struct Tick<'a> {
    t: f64,
    /// Plant end-effector position (FK of the plant's q).
    x: Vector3<f64>,
    /// The plant's true contact of plane 0.
    contact: &'a torqueloop::sim::ContactState,
    ctrl: &'a ControllerCore,
}

/// Runs `exp` in lockstep; `observe` sees every tick. Returns the final
/// plant and controller.
fn run(exp: &Experiment, mut observe: impl FnMut(&Tick<'_>)) -> (PlantCore, ControllerCore) {
    let mut plant = PlantCore::new(&PlantSetup::of(exp), 0.0);
    let mut ctrl = ControllerCore::of(exp).unwrap_or_else(|e| panic!("{e}"));
    let m = &exp.plant_model;
    let mut fk = Data::new(m);
    for _ in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        dynamics::forward_kinematics(m, &mut fk, state.q());
        observe(&Tick {
            t: state.t_plant,
            x: fk.o_m_f[m.ee_frame].trans,
            contact: &plant.plant().contacts()[0],
            ctrl: &ctrl,
        });
        plant.tick(Some(&cmd));
    }
    let s = plant.summary();
    assert_eq!(s.missed_commands, 0);
    assert_eq!(s.controller_guard_ticks, 0, "{s:?}");
    assert!(s.final_q.iter().all(|v| v.is_finite()), "{s:?}");
    (plant, ctrl)
}

/// Contact → no-contact transitions of the plant's true contact after `t0`.
#[derive(Default)]
struct Losses {
    was: bool,
    count: u32,
}

impl Losses {
    fn see(&mut self, t: f64, t0: f64, active: bool) {
        if t > t0 && self.was && !active {
            self.count += 1;
        }
        self.was = active;
    }
}

#[test]
fn planar_hybrid_pushes_the_wall_with_10_n_while_sliding() {
    let exp = experiment("planar2r_hybrid_wall.toml");
    let (mut worst, mut n, mut first) = (0.0f64, 0, None);
    let mut losses = Losses::default();
    let mut y_err = 0.0f64;
    run(&exp, |k| {
        if k.contact.active && first.is_none() {
            first = Some(k.t);
        }
        losses.see(k.t, 1.5, k.contact.active);
        let o = k.ctrl.output();
        assert!(o.has_force);
        if k.t >= 2.5 {
            // settled: the line ended at 2 s
            worst = worst.max((k.contact.normal_force - 10.0).abs() / 10.0);
            n += 1;
            let (xd, _) = o.x_d().unwrap();
            y_err = y_err.max((k.x.y - xd.y).abs());
            assert!(o.in_contact);
        }
    });
    let first = first.expect("the tool reaches the wall");
    eprintln!(
        "planar hybrid: first contact {first} s, steady force error {:.4} %, y error {y_err:.2e} m",
        100.0 * worst
    );
    assert!(
        (0.6..1.0).contains(&first),
        "first contact at {first} s (4 cm at 5 cm/s)"
    );
    assert!(n > 900);
    assert!(
        worst < 0.01,
        "steady-state force error {:.3} %",
        100.0 * worst
    );
    assert_eq!(losses.count, 0, "contact lost after settling");
    assert!(y_err < 1e-3, "tangential error {y_err} m");
}

#[test]
fn panda_wiping_presses_10_n_and_keeps_the_circle_in_the_table_plane() {
    let exp = experiment("panda_wiping.toml");
    let mut first = None;
    let mut losses = Losses::default();
    let (mut sq, mut n, mut max_err) = (0.0, 0u32, 0.0f64);
    let (mut f_sum, mut f_n, mut f_end) = (0.0, 0u32, 0.0);
    run(&exp, |k| {
        if k.contact.active && first.is_none() {
            first = Some(k.t);
        }
        losses.see(k.t, 1.0, k.contact.active);
        // pressing: in contact, the force ramp (0.3 s) done
        if first.is_some_and(|t0| k.t > t0 + 0.5) {
            let (xd, _) = k.ctrl.output().x_d().unwrap();
            let e = ((k.x.x - xd.x).powi(2) + (k.x.y - xd.y).powi(2)).sqrt();
            sq += e * e;
            n += 1;
            max_err = max_err.max(e);
            f_sum += k.contact.normal_force;
            f_n += 1;
            f_end = k.contact.normal_force;
        }
    });
    let first = first.expect("the tool reaches the table");
    assert!(first < 0.4, "first contact at {first} s (1 cm at 5 cm/s)");
    assert!(n > 4000, "{n} pressing ticks");
    let rms = (sq / n as f64).sqrt();
    let mean = f_sum / f_n as f64;
    eprintln!(
        "wiping: first contact {first} s, in-plane RMS {rms:.2e} m (max {max_err:.2e} m), \
         mean F_n {mean:.4} N, final F_n {f_end:.4} N"
    );
    assert!(rms < 1e-3, "in-plane RMS error {rms} m (max {max_err} m)");
    assert_eq!(losses.count, 0, "contact lost while wiping");
    assert!((mean - 10.0).abs() < 0.2, "mean normal force {mean} N");
    // the circle ends at rest at 4 s: static friction, the force settles
    assert!((f_end - 10.0).abs() < 0.1, "final normal force {f_end} N");
}

#[test]
fn impedance_settles_behind_the_wall_at_the_series_spring_force_and_the_observer_sees_it() {
    let exp = experiment("panda_impedance_wall.toml");
    let (kc, kw, d) = (1000.0, 5000.0, 0.02);
    let mut peak = 0.0f64;
    let (plant, ctrl) = run(&exp, |k| peak = peak.max(k.contact.normal_force));
    let c = plant.plant().contacts()[0];
    let want = kc * kw / (kc + kw) * d;
    eprintln!(
        "impedance: F_n {} N (closed form {want} N), penetration {} m, peak {peak} N",
        c.normal_force, c.penetration
    );
    assert!(
        ((c.normal_force - want) / want).abs() < 0.01,
        "normal force {} N, closed form {want} N",
        c.normal_force
    );
    assert!(
        ((c.penetration - kc / (kc + kw) * d) / (kc / (kc + kw) * d)).abs() < 0.01,
        "penetration {} m",
        c.penetration
    );
    assert!(
        c.force.y.abs() + c.force.z.abs() < 1e-9,
        "frictionless: {}",
        c.force
    );
    assert!(peak >= want, "impact peak {peak} N");
    // The observer converges to the true external torque Jᵀ F of the
    // resting contact.
    let m = &exp.plant_model;
    let mut d = Data::new(m);
    let q = plant.plant().q.as_slice();
    dynamics::frame_jacobian(m, &mut d, q, m.ee_frame, ReferenceFrame::LocalWorldAligned);
    let truth = DVector::from_fn(m.dof(), |j, _| {
        (0..3).map(|r| d.jacobian[(r, j)] * c.force[r]).sum::<f64>()
    });
    let est = ctrl.tau_ext_estimate().expect("[observer]");
    let err = (DVector::from_column_slice(est) - &truth).amax();
    eprintln!(
        "observer: max |r − Jᵀ F| = {err:.3e} N·m, max |Jᵀ F| = {:.3} N·m",
        truth.amax()
    );
    assert!(
        err < 0.01 * truth.amax(),
        "observer {est:?} vs Jᵀ F = {truth}"
    );
}
