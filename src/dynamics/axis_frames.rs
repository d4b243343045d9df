//! Joint transforms in *axis-aligned joint frames*: the structure of URDF
//! and DH placements exploited once, when [`super::Data`] is built, so that
//! the local-frame algorithms ([`super::crba`]) move forces and inertias
//! with a rotation about a coordinate axis and a translation only.
//!
//! A joint's transform is `ˡXᵢ(q) = (P, p) · R_a(q)` (placement, then the
//! rotation about the joint axis `a`; Featherstone (4.2)). In URDF models
//! with `rpy` multiples of π/2 and in DH models, `P` is a *signed
//! permutation* `Q` (entries 0, ±1 up to the rounding of `cos(π/2)`), and
//! more generally `P = Q · R_a(θ₀)` whenever `P a` is a coordinate axis (the
//! UR5's `rpy = (0, 1.57079632679, 0)` about its own `y` axis: `θ₀ ≈
//! −4.9e-12`). Then `ˡXᵢ(q) = (Q, p) · R_a(q + θ₀)`.
//!
//! A permutation costs nothing if it is never applied: each joint `i` gets
//! a frame `i'` with the axes of frame `i` permuted by `Tᵢ` (`x = Tᵢ x'`),
//! `Tᵢ = Qᵢᵀ T_λ(i)` (and `T = 1` for the base and for joints without that
//! structure). In these frames the transform from `i'` to `λ(i)'` is
//! `(1, T_λᵀ p) · R_{a'}(q + θ₀)` with `a' = T_λᵀ Q a = ±e_k`, a rotation
//! about a coordinate axis (4 products per 3-vector instead of 9) followed
//! by a translation; the joint's motion subspace is `S' = [0; ±e_k]`, so
//! `S'ᵀ F` is one component and `I S'` one column (Featherstone Table
//! 4.1). The bodies' inertias are permuted into the frames `i'` once
//! (exactly: a signed permutation only moves entries and flips signs), and
//! `Mⱼᵢ = Sⱼᵀ Fⱼ` does not depend on the coordinates, so the mass matrix
//! is the same; the results differ from the general transforms only by
//! rounding (the snapped entries of `Q` were off by ~1e-16).
//!
//! Joints without that structure (prismatic joints, skew axes, general
//! placements) keep the general transform in the permuted coordinates of
//! their parent (`Tᵢ = 1`, placement `(T_λᵀ P, T_λᵀ p)`).

use nalgebra::{Matrix3, Vector3};

use super::spatial::{Force, Se3, SpatialInertia, shift_inertia};
use super::{AxisId, JointCache};
use crate::model::JointKind;

/// Entries of a placement rotation within this of 0 or ±1 count as exact
/// (the rounding of `cos(π/2)` through a quaternion is ~1e-16).
const SNAP: f64 = 1e-14;

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    fn of(k: usize) -> Self {
        match k {
            0 => Axis::X,
            1 => Axis::Y,
            _ => Axis::Z,
        }
    }
}

/// A joint as the algorithms in axis-aligned frames read it.
#[derive(Clone, Copy, Debug)]
pub enum FrameJoint {
    /// Revolute about `sign · e_axis` of the frames `i'` and `λ(i)'`,
    /// `ˡXᵢ' = (1, trans) · R_axis(sign · (q + offset))`.
    Revolute {
        axis: Axis,
        sign: f64,
        offset: f64,
        trans: Vector3<f64>,
    },
    /// Any other joint: the general transform, its placement expressed in
    /// the parent's frame `λ(i)'`, and the joint's own frame (`Tᵢ = 1`).
    General(JointCache),
}

/// The transform `ˡXᵢ'` of a [`FrameJoint`] at its coordinate `q`.
#[derive(Clone, Copy, Debug)]
pub enum FrameX {
    /// `(1, trans) · R_axis` with `R_axis` given by `(cos, sin)` of the
    /// signed angle.
    Rot {
        axis: Axis,
        c: f64,
        s: f64,
        trans: Vector3<f64>,
    },
    General(Se3),
}

/// `R v` for the rotation by `(c, s)` about the axis `K` with `(A, B, K)` a
/// cyclic order of `(x, y, z)`: `v'_A = c v_A − s v_B`, `v'_B = s v_A + c v_B`.
#[inline(always)]
fn rot<const A: usize, const B: usize>(v: &Vector3<f64>, c: f64, s: f64) -> Vector3<f64> {
    let mut o = *v;
    o[A] = c * v[A] - s * v[B];
    o[B] = s * v[A] + c * v[B];
    o
}

/// `R I Rᵀ` of a symmetric `I` for the rotation by `(c, s)` about axis
/// `K`: the in-plane block by the double angle (`c₂ = c² − s²`, `s₂ = 2cs`,
/// `I'_AA = m + e c₂ − I_AB s₂`, `I'_BB = m − e c₂ + I_AB s₂`, `I'_AB = e s₂
/// + I_AB c₂` with `m, e = (I_AA ± I_BB)/2`), the column `K` rotated as a
/// vector (`R I Rᵀ e_K = R I e_K`), `I_KK` unchanged: 11 products.
#[inline(always)]
fn rot_sym<const A: usize, const B: usize, const K: usize>(
    i: &Matrix3<f64>,
    c: f64,
    s: f64,
) -> Matrix3<f64> {
    let (c2, s2) = (c * c - s * s, 2.0 * c * s);
    let (aa, bb, ab) = (i[(A, A)], i[(B, B)], i[(A, B)]);
    let (m, e) = (0.5 * (aa + bb), 0.5 * (aa - bb));
    let (ak, bk) = (i[(A, K)], i[(B, K)]);
    let mut o = Matrix3::zeros();
    o[(A, A)] = m + e * c2 - ab * s2;
    o[(B, B)] = m - e * c2 + ab * s2;
    let ab2 = e * s2 + ab * c2;
    o[(A, B)] = ab2;
    o[(B, A)] = ab2;
    let ak2 = c * ak - s * bk;
    let bk2 = s * ak + c * bk;
    o[(A, K)] = ak2;
    o[(K, A)] = ak2;
    o[(B, K)] = bk2;
    o[(K, B)] = bk2;
    o[(K, K)] = i[(K, K)];
    o
}

impl FrameJoint {
    /// The transform at `q`.
    #[inline(always)]
    pub fn at(&self, q: f64) -> FrameX {
        match self {
            FrameJoint::Revolute {
                axis,
                sign,
                offset,
                trans,
            } => {
                let (s, c) = (q + offset).sin_cos();
                FrameX::Rot {
                    axis: *axis,
                    c,
                    s: sign * s,
                    trans: *trans,
                }
            }
            FrameJoint::General(jc) => FrameX::General(jc.transform(q)),
        }
    }

    /// `S'ᵀ f` (one signed component for a revolute joint).
    #[inline(always)]
    pub fn s_dot(&self, f: &Force) -> f64 {
        match self {
            FrameJoint::Revolute { axis, sign, .. } => {
                sign * match axis {
                    Axis::X => f.ang.x,
                    Axis::Y => f.ang.y,
                    Axis::Z => f.ang.z,
                }
            }
            FrameJoint::General(jc) => jc.s_dot(f),
        }
    }

    /// `Y S'` for an origin-form inertia in the joint's frame `i'`:
    /// `±[e_k × h; I_o e_k]` for a revolute joint (Featherstone (2.63)).
    #[inline(always)]
    pub fn inertia_s(&self, y: &SpatialInertia) -> Force {
        match self {
            FrameJoint::Revolute { axis, sign, .. } => {
                let (h, i) = (&y.h, &y.i_o);
                let sg = *sign;
                let (lin, ang) = match axis {
                    Axis::X => (Vector3::new(0.0, -h.z, h.y), i.column(0).into_owned()),
                    Axis::Y => (Vector3::new(h.z, 0.0, -h.x), i.column(1).into_owned()),
                    Axis::Z => (Vector3::new(-h.y, h.x, 0.0), i.column(2).into_owned()),
                };
                Force {
                    lin: lin * sg,
                    ang: ang * sg,
                }
            }
            FrameJoint::General(jc) => jc.inertia_s(y),
        }
    }
}

impl FrameX {
    /// Force from the child frame `i'` to the parent frame `λ(i)'`
    /// (`X*`, Featherstone (2.25)): rotate both halves, then
    /// `n += p × f`.
    #[inline(always)]
    pub fn act_force(&self, f: &Force) -> Force {
        match self {
            FrameX::Rot { axis, c, s, trans } => {
                let (c, s) = (*c, *s);
                let (lin, ang) = match axis {
                    Axis::X => (rot::<1, 2>(&f.lin, c, s), rot::<1, 2>(&f.ang, c, s)),
                    Axis::Y => (rot::<2, 0>(&f.lin, c, s), rot::<2, 0>(&f.ang, c, s)),
                    Axis::Z => (rot::<0, 1>(&f.lin, c, s), rot::<0, 1>(&f.ang, c, s)),
                };
                Force {
                    lin,
                    ang: ang + trans.cross(&lin),
                }
            }
            FrameX::General(x) => x.act_force(f),
        }
    }

    /// `S_λᵀ (X* f)` for the parent joint `parent`, forming only the
    /// component of the transported moment that `S_λ` picks (the last step
    /// of a CRBA column, where the rest of the force is not needed).
    #[inline(always)]
    pub fn act_force_s_dot(&self, f: &Force, parent: &FrameJoint) -> f64 {
        match (self, parent) {
            (FrameX::Rot { axis, c, s, trans }, FrameJoint::Revolute { axis: pa, sign, .. }) => {
                let (c, s) = (*c, *s);
                let (lin, ang) = match axis {
                    Axis::X => (rot::<1, 2>(&f.lin, c, s), rot::<1, 2>(&f.ang, c, s)),
                    Axis::Y => (rot::<2, 0>(&f.lin, c, s), rot::<2, 0>(&f.ang, c, s)),
                    Axis::Z => (rot::<0, 1>(&f.lin, c, s), rot::<0, 1>(&f.ang, c, s)),
                };
                // (ang + p × lin)_k
                let t = trans;
                sign * match pa {
                    Axis::X => ang.x + (t.y * lin.z - t.z * lin.y),
                    Axis::Y => ang.y + (t.z * lin.x - t.x * lin.z),
                    Axis::Z => ang.z + (t.x * lin.y - t.y * lin.x),
                }
            }
            _ => parent.s_dot(&self.act_force(f)),
        }
    }

    /// Origin-form inertia from `i'` to `λ(i)'` (`X* Y X⁻¹`, Featherstone
    /// (2.63)): rotated about the axis ([`rot_sym`]), then shifted by the
    /// translation ([`shift_inertia`]).
    #[inline(always)]
    pub fn act_inertia(&self, y: &SpatialInertia) -> SpatialInertia {
        match self {
            FrameX::Rot { axis, c, s, trans } => {
                let (c, s) = (*c, *s);
                let (hr, ir) = match axis {
                    Axis::X => (rot::<1, 2>(&y.h, c, s), rot_sym::<1, 2, 0>(&y.i_o, c, s)),
                    Axis::Y => (rot::<2, 0>(&y.h, c, s), rot_sym::<2, 0, 1>(&y.i_o, c, s)),
                    Axis::Z => (rot::<0, 1>(&y.h, c, s), rot_sym::<0, 1, 2>(&y.i_o, c, s)),
                };
                shift_inertia(y.mass, &hr, &ir, trans)
            }
            FrameX::General(x) => x.act_inertia(y),
        }
    }
}

/// `P = Q · R_a(θ₀)` with `Q` a signed permutation (a rotation), if `P a`
/// is a coordinate axis: `Q` exact, `θ₀` zero when `P` is one already.
fn split_placement(p: &Matrix3<f64>, a: usize) -> Option<(Matrix3<f64>, f64)> {
    let u = p.column(a);
    let k = (0..3).max_by(|&x, &y| u[x].abs().total_cmp(&u[y].abs()))?;
    if (u[k].abs() - 1.0).abs() > SNAP || (0..3).any(|r| r != k && u[r].abs() > SNAP) {
        return None;
    }
    let sigma = u[k].signum();
    // P e_b lies in the plane of (e_k1, e_k2); Q e_b = R(−σθ₀) P e_b there.
    let v = p.column((a + 1) % 3);
    let phi = v[(k + 2) % 3].atan2(v[(k + 1) % 3]);
    let quarter = std::f64::consts::FRAC_PI_2;
    let mut theta0 = sigma * (phi - (phi / quarter).round() * quarter);
    if theta0.abs() <= SNAP {
        theta0 = 0.0;
    }
    let mut axis = Vector3::zeros();
    axis[a] = 1.0;
    let q = p * super::spatial::axis_angle(&axis, -theta0);
    let snapped = q.map(|e| {
        if (e - e.round()).abs() <= 1e-12 {
            e.round()
        } else {
            f64::NAN
        }
    });
    let is_perm = (0..3).all(|r| {
        (0..3).filter(|&c| snapped[(r, c)] != 0.0).count() == 1
            && (0..3).filter(|&c| snapped[(c, r)] != 0.0).count() == 1
    }) && snapped.iter().all(|e| [-1.0, 0.0, 1.0].contains(e));
    if !is_perm || snapped.determinant() != 1.0 {
        return None;
    }
    // The split must reproduce P (to the rounding of P itself).
    let back = snapped * super::spatial::axis_angle(&axis, theta0);
    if (back - p).amax() > 1e-13 {
        return None;
    }
    Some((snapped, theta0))
}

/// The axis-aligned frames of a tree: every joint as a [`FrameJoint`] and
/// every body's origin-form inertia in its frame `i'` (`Tᵢᵀ Y Tᵢ`, exact).
/// Parents come before children (the model's order).
pub(crate) fn axis_frames(
    joints: &[JointCache],
    inertias: &[SpatialInertia],
) -> (Vec<FrameJoint>, Vec<SpatialInertia>) {
    let mut t: Vec<Matrix3<f64>> = Vec::with_capacity(joints.len());
    let mut out = Vec::with_capacity(joints.len());
    let mut moved = Vec::with_capacity(joints.len());
    for (jc, y) in joints.iter().zip(inertias) {
        let tp = jc.parent.map_or(Matrix3::identity(), |p| t[p]);
        let trans = tp.tr_mul(&jc.placement.trans);
        let a = match jc.axis_id {
            AxisId::X => Some(0),
            AxisId::Y => Some(1),
            AxisId::Z => Some(2),
            AxisId::Other => None,
        };
        let split = match (jc.kind, a) {
            (JointKind::Revolute, Some(a)) => {
                split_placement(&jc.placement.rot, a).map(|(q, th)| (q, th, a))
            }
            _ => None,
        };
        let ti = match split {
            Some((q, offset, a)) => {
                let ti = q.tr_mul(&tp);
                let mut e = Vector3::zeros();
                e[a] = 1.0;
                let ax = tp.tr_mul(&(q * e));
                let k = (0..3)
                    .find(|&k| ax[k] != 0.0)
                    .expect("a signed permutation maps an axis to an axis");
                out.push(FrameJoint::Revolute {
                    axis: Axis::of(k),
                    sign: ax[k],
                    offset,
                    trans,
                });
                ti
            }
            None => {
                let mut g = *jc;
                g.placement = Se3 {
                    rot: tp.tr_mul(&jc.placement.rot),
                    trans,
                };
                out.push(FrameJoint::General(g));
                Matrix3::identity()
            }
        };
        moved.push(SpatialInertia {
            mass: y.mass,
            h: ti.tr_mul(&y.h),
            i_o: ti.transpose() * y.i_o * ti,
        });
        t.push(ti);
    }
    (out, moved)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion};

    #[test]
    // 1.57079632679 is the UR5 URDF's literal, not π/2.
    #[allow(clippy::approx_constant)]
    fn placements_split_into_permutation_and_axis_rotation() {
        // Panda-like: rpy (−π/2, 0, 0) with the joint about z.
        let p = *UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2, 0.0, 0.0)
            .to_rotation_matrix()
            .matrix();
        let (q, th) = split_placement(&p, 2).expect("a signed permutation");
        assert_eq!(th, 0.0);
        assert!((q - p).amax() < 1e-15);
        // UR5-like: rpy (0, 1.57079632679, 0) about its own y axis.
        let p = *UnitQuaternion::from_euler_angles(0.0, 1.57079632679, 0.0)
            .to_rotation_matrix()
            .matrix();
        let (q, th) = split_placement(&p, 1).expect("a permutation times Ry");
        assert!((th - (1.57079632679 - std::f64::consts::FRAC_PI_2)).abs() < 1e-15);
        assert!(
            (q * Rotation3::from_axis_angle(&Vector3::y_axis(), th).matrix() - p).amax() < 1e-15
        );
        // ... but not about z, and a general rotation not at all.
        assert!(split_placement(&p, 2).is_none());
        let g = *UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3)
            .to_rotation_matrix()
            .matrix();
        assert!(split_placement(&g, 2).is_none());
        // a rotation about z by 0.3 then a quarter turn about x: P z = −y.
        let p = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let (q, th) = split_placement(p.matrix(), 2).expect("splits");
        assert!((th - 0.3).abs() < 1e-15);
        assert!(
            (q * Rotation3::from_axis_angle(&Vector3::z_axis(), th).matrix() - p.matrix()).amax()
                < 1e-15
        );
    }

    /// The transforms in the axis-aligned frames agree with the general
    /// ones conjugated by the frame permutations.
    #[test]
    fn frame_transforms_match_the_general_ones() {
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.4);
        let jc = JointCache {
            parent: None,
            kind: JointKind::Revolute,
            axis: Vector3::x(),
            axis_id: AxisId::X,
            placement: Se3 {
                rot: *rot.matrix(),
                trans: Vector3::new(0.1, -0.2, 0.3),
            },
        };
        let y = SpatialInertia {
            mass: 1.3,
            h: Vector3::new(0.1, 0.2, -0.05),
            i_o: Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, 0.03, 0.02, 0.03, 0.5),
        };
        let (fj, ym) = axis_frames(&[jc], &[y]);
        assert!(matches!(fj[0], FrameJoint::Revolute { .. }));
        // T₀ = Qᵀ: undo it to compare with the general transform.
        let (qm, _) = split_placement(&jc.placement.rot, 0).unwrap();
        let q = 0.7;
        let x = jc.transform(q);
        let xf = fj[0].at(q);
        let f = Force {
            lin: Vector3::new(1.0, -2.0, 0.5),
            ang: Vector3::new(0.3, 0.2, -0.1),
        };
        // f' = T₀ᵀ f = Q f in the frame 0'; the parent is the base (T = 1).
        let f_prime = Force {
            lin: qm * f.lin,
            ang: qm * f.ang,
        };
        let want = x.act_force(&f);
        let got = xf.act_force(&f_prime);
        assert!((want.to_vector() - got.to_vector()).amax() < 1e-15);
        let want = x.act_inertia(&y);
        let got = xf.act_inertia(&ym[0]);
        assert!((want.h - got.h).amax() < 1e-15 && (want.i_o - got.i_o).amax() < 1e-15);
        assert_eq!(want.mass, got.mass);
        // S'ᵀ and Y S' against the original subspace.
        let s_orig = jc.s_dot(&f);
        assert!((fj[0].s_dot(&f_prime) - s_orig).abs() < 1e-15);
        let ys = jc.inertia_s(&y);
        let ys2 = fj[0].inertia_s(&ym[0]);
        assert!((qm * ys.lin - ys2.lin).amax() < 1e-15);
        assert!((qm * ys.ang - ys2.ang).amax() < 1e-15);
    }

    /// Every joint of the shipped robots takes the axis-aligned path, and
    /// CRBA there equals CRBA with the general transforms in the joint
    /// frames themselves (all `Tᵢ = 1`) to 1e-12.
    #[test]
    fn shipped_robots_use_axis_frames_and_match_general_transforms() {
        use crate::dynamics::{Data, crba};
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robots");
        for name in ["panda", "ur5", "puma560", "planar2r"] {
            let m = crate::model::robot_file::load_model(&dir.join(format!("{name}.toml")))
                .unwrap_or_else(|e| panic!("{e}"));
            let mut fast = Data::new(&m);
            for (k, fj) in fast.frame_joints.iter().enumerate() {
                assert!(
                    matches!(fj, FrameJoint::Revolute { .. }),
                    "{name} joint {k}: {fj:?}"
                );
            }
            let mut general = Data::new(&m);
            general.frame_joints = general
                .joints
                .iter()
                .map(|j| FrameJoint::General(*j))
                .collect();
            general.frame_inertias = general.inertias.clone();
            let n = m.dof();
            for t in 0..20 {
                let q: Vec<f64> = (0..n)
                    .map(|k| (0.37 * (t * n + k) as f64).sin() * 2.9)
                    .collect();
                let a = crba(&m, &mut fast, &q).clone();
                let b = crba(&m, &mut general, &q);
                let scale = b.amax().max(1.0);
                assert!(
                    (&a - b).amax() <= 1e-12 * scale,
                    "{name}: {:e}",
                    (&a - b).amax()
                );
            }
        }
    }
}
