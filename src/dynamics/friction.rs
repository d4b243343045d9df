//! Joint friction torque from the model's parameters, kept apart from the
//! rigid-body algorithms so that the plant and the controller each choose
//! whether (and how) to include it.

use crate::model::{Friction, Model};

/// Friction torque of one joint at velocity `v`:
/// `(f_c + (f_s − f_c) e^{−(v/v_s)²}) · sgn_ε(v) + b v` — the classic
/// viscous + Coulomb model with an optional Stribeck rise to the static
/// level `f_s` near rest (`stribeck_velocity` = v_s > 0; 0 disables it) and
/// the smooth sign `tanh(v/ε)` when `smoothing` = ε > 0 (`sgn`, with
/// `sgn(0) = 0`, when ε = 0).
#[inline]
pub fn joint_friction(f: &Friction, v: f64, smoothing: f64, stribeck_velocity: f64) -> f64 {
    let level = if stribeck_velocity > 0.0 {
        f.coulomb + (f.static_coulomb - f.coulomb) * (-(v / stribeck_velocity).powi(2)).exp()
    } else {
        f.coulomb
    };
    let s = if smoothing > 0.0 {
        (v / smoothing).tanh()
    } else if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    };
    level * s + f.viscous * v
}

/// Friction torque `τ_f = f_c · sgn_ε(q̇) + b · q̇` per joint into `out` (the
/// torque a motor must add to overcome friction; the plant subtracts it).
/// `smoothing` = ε > 0 replaces `sgn` by `tanh(q̇/ε)`, which has no jump at
/// q̇ = 0 and so does not chatter under explicit integration; ε = 0 gives the
/// discontinuous classic model with `sgn(0) = 0`.
pub fn friction_torque(model: &Model, qd: &[f64], smoothing: f64, out: &mut [f64]) {
    for ((j, &v), o) in model.joints.iter().zip(qd).zip(out.iter_mut()) {
        *o = joint_friction(&j.friction, v, smoothing, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::test_models;

    #[test]
    fn viscous_plus_coulomb() {
        let mut m = test_models::planar2r();
        m.joints[0].friction.viscous = 0.5;
        m.joints[0].friction.coulomb = 0.2;
        let mut out = [0.0; 2];
        friction_torque(&m, &[2.0, -1.0], 0.0, &mut out);
        assert_eq!(out, [0.2 + 1.0, 0.0]);
        friction_torque(&m, &[-2.0, 0.0], 0.0, &mut out);
        assert_eq!(out, [-1.2, 0.0]);
        friction_torque(&m, &[0.0, 0.0], 1e-3, &mut out);
        assert_eq!(out, [0.0, 0.0]);
        friction_torque(&m, &[1e-3, 0.0], 1e-3, &mut out);
        assert!((out[0] - (0.2 * 1f64.tanh() + 0.5e-3)).abs() < 1e-15);
    }
}
