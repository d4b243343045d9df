//! Spatial algebra (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 2),
//! in Pinocchio's layout: motion and force vectors are split into a linear
//! and an angular 3-vector, and a rigid transform is a rotation matrix plus a
//! translation. All types are `Copy` and fixed-size, so nothing allocates.
//!
//! `Se3 { rot: R, trans: p }` maps coordinates of a child frame B into its
//! parent A: `x_A = R x_B + p`. Its *action* moves spatial vectors from B to A
//! coordinates (Featherstone's `X` for forces `X*`), its inverse action back.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use crate::model::Body;

/// Spatial motion vector (twist or spatial acceleration): `lin` is the
/// velocity of the point at the frame origin, `ang` the angular velocity.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Motion {
    pub lin: Vector3<f64>,
    pub ang: Vector3<f64>,
}

/// Spatial force vector (wrench): `lin` force, `ang` moment about the origin.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Force {
    pub lin: Vector3<f64>,
    pub ang: Vector3<f64>,
}

impl Motion {
    pub const ZERO: Motion = Motion {
        lin: Vector3::new(0.0, 0.0, 0.0),
        ang: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline(always)]
    pub fn new(lin: Vector3<f64>, ang: Vector3<f64>) -> Self {
        Self { lin, ang }
    }

    /// Motion cross product `self × m` (Featherstone (2.31)):
    /// `[ω×m_v + v×m_ω ; ω×m_ω]`.
    #[inline(always)]
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion {
            lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang),
            ang: self.ang.cross(&m.ang),
        }
    }

    /// Force cross product `self ×* f` (Featherstone (2.32)):
    /// `[ω×f ; ω×n + v×f]`.
    #[inline(always)]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            lin: self.ang.cross(&f.lin),
            ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin),
        }
    }

    /// Power pairing `mᵀ f`.
    #[inline(always)]
    pub fn dot(&self, f: &Force) -> f64 {
        self.lin.dot(&f.lin) + self.ang.dot(&f.ang)
    }

    #[inline(always)]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.lin.x, self.lin.y, self.lin.z, self.ang.x, self.ang.y, self.ang.z,
        )
    }

    #[inline(always)]
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            lin: v.fixed_rows::<3>(0).into_owned(),
            ang: v.fixed_rows::<3>(3).into_owned(),
        }
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline(always)]
    fn add(self, o: Motion) -> Motion {
        Motion::new(self.lin + o.lin, self.ang + o.ang)
    }
}

impl std::ops::Mul<f64> for Motion {
    type Output = Motion;
    #[inline(always)]
    fn mul(self, s: f64) -> Motion {
        Motion::new(self.lin * s, self.ang * s)
    }
}

impl Force {
    pub const ZERO: Force = Force {
        lin: Vector3::new(0.0, 0.0, 0.0),
        ang: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline(always)]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.lin.x, self.lin.y, self.lin.z, self.ang.x, self.ang.y, self.ang.z,
        )
    }

    #[inline(always)]
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            lin: v.fixed_rows::<3>(0).into_owned(),
            ang: v.fixed_rows::<3>(3).into_owned(),
        }
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline(always)]
    fn add(self, o: Force) -> Force {
        Force {
            lin: self.lin + o.lin,
            ang: self.ang + o.ang,
        }
    }
}

impl std::ops::AddAssign for Force {
    #[inline(always)]
    fn add_assign(&mut self, o: Force) {
        self.lin += o.lin;
        self.ang += o.ang;
    }
}

/// Rigid transform (element of SE(3)) as rotation matrix + translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    pub rot: Matrix3<f64>,
    pub trans: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Se3 {
    pub const IDENTITY: Se3 = Se3 {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        trans: Vector3::new(0.0, 0.0, 0.0),
    };

    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Self {
        Self {
            rot: *iso.rotation.to_rotation_matrix().matrix(),
            trans: iso.translation.vector,
        }
    }

    /// 4×4 homogeneous matrix `[[R, p], [0 0 0 1]]`.
    pub fn to_homogeneous(&self) -> nalgebra::Matrix4<f64> {
        let mut h = nalgebra::Matrix4::identity();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot);
        h.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.trans);
        h
    }

    /// Composition `self · other`.
    #[inline(always)]
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3 {
            rot: self.rot * other.rot,
            trans: self.trans + self.rot * other.trans,
        }
    }

    /// Inverse transform.
    #[inline(always)]
    pub fn inverse(&self) -> Se3 {
        let rt = self.rot.transpose();
        Se3 {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Transforms a point of the child frame into the parent frame.
    #[inline(always)]
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }

    /// Motion from child to parent coordinates (Featherstone (2.24), `X`).
    #[inline(always)]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let ang = self.rot * m.ang;
        Motion {
            lin: self.rot * m.lin + self.trans.cross(&ang),
            ang,
        }
    }

    /// Motion from parent to child coordinates (`X⁻¹`).
    #[inline(always)]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        Motion {
            lin: self.rot.tr_mul(&(m.lin - self.trans.cross(&m.ang))),
            ang: self.rot.tr_mul(&m.ang),
        }
    }

    /// Force from child to parent coordinates (`X*`, Featherstone (2.25)).
    #[inline(always)]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = self.rot * f.lin;
        Force {
            lin,
            ang: self.rot * f.ang + self.trans.cross(&lin),
        }
    }

    /// Force from parent to child coordinates.
    #[inline(always)]
    pub fn act_inv_force(&self, f: &Force) -> Force {
        Force {
            lin: self.rot.tr_mul(&f.lin),
            ang: self.rot.tr_mul(&(f.ang - self.trans.cross(&f.lin))),
        }
    }

    /// Rigid-body inertia moved from child to parent coordinates.
    #[inline(always)]
    pub fn act_body(&self, b: &Body) -> Body {
        Body {
            mass: b.mass,
            com: self.transform_point(&b.com),
            inertia_com: self.rot * b.inertia_com * self.rot.transpose(),
        }
    }

    /// Articulated-body inertia (6×6, `[lin; ang]` layout) moved from child to
    /// parent coordinates: `I_A = X* I_B X⁻¹` (Featherstone (2.66)), done
    /// block-wise. With `I = [[A, B], [Bᵀ, C]]` rotated by `R` and `P = [p]×`:
    /// `A' = A`, `B' = B − A P`, `C' = C + P B + (P B)ᵀ − P A P`.
    #[inline]
    pub fn act_articulated(&self, ia: &Matrix6<f64>) -> Matrix6<f64> {
        let r = &self.rot;
        let a = r * ia.fixed_view::<3, 3>(0, 0) * r.transpose();
        let b = r * ia.fixed_view::<3, 3>(0, 3) * r.transpose();
        let c = r * ia.fixed_view::<3, 3>(3, 3) * r.transpose();
        let p = self.trans.cross_matrix();
        let ap = a * p;
        let b2 = b - ap;
        let pb = p * b;
        let c2 = c + pb + pb.transpose() - p * ap;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b2);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&b2.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&c2);
        out
    }
}

/// Rigid-body inertia about the frame origin (Featherstone (2.63) in
/// "origin form"): mass `m`, first moment `h = m c` and rotational inertia
/// `I_o = I_c − m [c]×²` about the origin. Sums of bodies are plain sums,
/// which makes it the natural type for composite inertias (CRBA).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialInertia {
    pub mass: f64,
    pub h: Vector3<f64>,
    pub i_o: Matrix3<f64>,
}

impl SpatialInertia {
    pub fn from_body(b: &Body) -> Self {
        let cx = b.com.cross_matrix();
        Self {
            mass: b.mass,
            h: b.com * b.mass,
            i_o: b.inertia_com - cx * cx * b.mass,
        }
    }

    /// `f = I v = [m v − h × ω ; I_o ω + h × v]`.
    #[inline(always)]
    pub fn mul(&self, v: &Motion) -> Force {
        Force {
            lin: v.lin * self.mass - self.h.cross(&v.ang),
            ang: self.i_o * v.ang + self.h.cross(&v.lin),
        }
    }

    /// The 6×6 matrix (`[lin; ang]` layout):
    /// `[[m 1, −[h]×], [[h]×, I_o]]`.
    #[inline(always)]
    pub fn matrix(&self) -> Matrix6<f64> {
        let m = self.mass;
        let (x, y, z) = (self.h.x, self.h.y, self.h.z);
        let i = &self.i_o;
        #[rustfmt::skip]
        let out = Matrix6::new(
            m, 0.0, 0.0, 0.0, z, -y,
            0.0, m, 0.0, -z, 0.0, x,
            0.0, 0.0, m, y, -x, 0.0,
            0.0, -z, y, i.m11, i.m12, i.m13,
            z, 0.0, -x, i.m21, i.m22, i.m23,
            -y, x, 0.0, i.m31, i.m32, i.m33,
        );
        out
    }

    #[inline(always)]
    pub fn add_assign(&mut self, o: &SpatialInertia) {
        self.mass += o.mass;
        self.h += o.h;
        self.i_o += o.i_o;
    }
}

impl Se3 {
    /// Origin-form inertia moved from child to parent coordinates
    /// (parallel-axis theorem about the new origin, Featherstone (2.63)):
    /// with `h_r = R h`, `h' = h_r + m p` and
    /// `I_o' = R I_o Rᵀ + (2 h_r·p + m |p|²) 1 − (h_r pᵀ + p h_rᵀ + m p pᵀ)`
    /// (the expansion of `R I_o Rᵀ − [h_r]×[p]× − [p]×[h_r]× − m [p]×²`),
    /// the symmetric parts computed once (about 80 products).
    #[inline(always)]
    pub fn act_inertia(&self, y: &SpatialInertia) -> SpatialInertia {
        let hr = self.rot * y.h;
        let r = rotate_symmetric(&self.rot, &y.i_o);
        shift_inertia(y.mass, &hr, &r, &self.trans)
    }
}

/// The origin-form inertia `(m, h_r, I_r)`, already rotated into the parent
/// axes, shifted to the parent origin `p` (parallel-axis theorem,
/// Featherstone (2.63)): `h' = h_r + m p` and
/// `I_o' = I_r + (2 h_r·p + m |p|²) 1 − (h_r pᵀ + p h_rᵀ + m p pᵀ)`
/// (the expansion of `I_r − [h_r]×[p]× − [p]×[h_r]× − m [p]×²`), the
/// symmetric parts computed once.
#[inline(always)]
pub fn shift_inertia(
    m: f64,
    hr: &Vector3<f64>,
    r: &Matrix3<f64>,
    p: &Vector3<f64>,
) -> SpatialInertia {
    let d = 2.0 * hr.dot(p) + m * p.norm_squared();
    // h_r pᵀ + p h_rᵀ + m p pᵀ = w pᵀ + p wᵀ with w = h_r + m p / 2
    let w = hr + p * (0.5 * m);
    let (w, pp) = ((w.x, w.y, w.z), (p.x, p.y, p.z));
    let s11 = d - 2.0 * w.0 * pp.0;
    let s22 = d - 2.0 * w.1 * pp.1;
    let s33 = d - 2.0 * w.2 * pp.2;
    let s12 = -(w.0 * pp.1 + pp.0 * w.1);
    let s13 = -(w.0 * pp.2 + pp.0 * w.2);
    let s23 = -(w.1 * pp.2 + pp.1 * w.2);
    SpatialInertia {
        mass: m,
        h: hr + p * m,
        i_o: Matrix3::new(
            r.m11 + s11,
            r.m12 + s12,
            r.m13 + s13,
            r.m12 + s12,
            r.m22 + s22,
            r.m23 + s23,
            r.m13 + s13,
            r.m23 + s23,
            r.m33 + s33,
        ),
    }
}

impl Se3 {
    /// A body's inertia `(m, c, I_c)`, given in the child frame, as an
    /// origin-form inertia about the parent frame's origin (Featherstone
    /// (2.63)): `c' = R c + p`, `I_c' = R I_c Rᵀ`, `h = m c'`,
    /// `I_o = I_c' + m (|c'|² 1 − c' c'ᵀ)`. One congruence of a symmetric
    /// matrix (18 products after `R I_c`) instead of the two-sided transform
    /// of a composite ([`Se3::act_inertia`]).
    #[inline(always)]
    pub fn act_body_origin(&self, b: &Body) -> SpatialInertia {
        let c = self.rot * b.com + self.trans;
        let ic = rotate_symmetric(&self.rot, &b.inertia_com);
        let m = b.mass;
        let (x, y, z) = (c.x, c.y, c.z);
        let (mx, my, mz) = (m * x, m * y, m * z);
        let i_o = Matrix3::new(
            ic.m11 + my * y + mz * z,
            ic.m12 - mx * y,
            ic.m13 - mx * z,
            ic.m12 - mx * y,
            ic.m22 + mx * x + mz * z,
            ic.m23 - my * z,
            ic.m13 - mx * z,
            ic.m23 - my * z,
            ic.m33 + mx * x + my * y,
        );
        SpatialInertia {
            mass: m,
            h: Vector3::new(mx, my, mz),
            i_o,
        }
    }
}

/// `R S Rᵀ` for a symmetric `S`, computing the six distinct entries only.
#[inline(always)]
pub fn rotate_symmetric(r: &Matrix3<f64>, s: &Matrix3<f64>) -> Matrix3<f64> {
    let t = r * s;
    let e =
        |i: usize, j: usize| t[(i, 0)] * r[(j, 0)] + t[(i, 1)] * r[(j, 1)] + t[(i, 2)] * r[(j, 2)];
    let (a11, a12, a13) = (e(0, 0), e(0, 1), e(0, 2));
    let (a22, a23, a33) = (e(1, 1), e(1, 2), e(2, 2));
    Matrix3::new(a11, a12, a13, a12, a22, a23, a13, a23, a33)
}

/// Spatial inertia of a body times a motion: `f = I v` (Featherstone (2.62)
/// in (m, c, I_c) form): `f = m (v − c × ω)`, `n = I_c ω + c × f`.
#[inline(always)]
pub fn inertia_mul(b: &Body, v: &Motion) -> Force {
    let lin = (v.lin - b.com.cross(&v.ang)) * b.mass;
    Force {
        lin,
        ang: b.inertia_com * v.ang + b.com.cross(&lin),
    }
}

/// The 6×6 spatial inertia matrix of a body (`[lin; ang]` layout):
/// `[[m 1, −m [c]×], [m [c]×, I_c − m [c]×²]]`.
pub fn inertia_matrix(b: &Body) -> Matrix6<f64> {
    let cx = b.com.cross_matrix();
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * b.mass));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-cx * b.mass));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(cx * b.mass));
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(b.inertia_com - cx * cx * b.mass));
    out
}

/// Rotation about a unit `axis` by `angle` (Rodrigues' formula, Craig (2.80)).
#[inline(always)]
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn se3() -> Se3 {
        Se3 {
            rot: axis_angle(&Vector3::new(1.0, 2.0, 3.0).normalize(), 0.7),
            trans: Vector3::new(0.3, -0.2, 1.1),
        }
    }

    fn action_matrix(x: &Se3) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&x.rot);
        m.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(x.trans.cross_matrix() * x.rot));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&x.rot);
        m
    }

    #[test]
    fn actions_match_their_matrices_and_invert() {
        let x = se3();
        let m = Motion::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(-0.5, 0.1, 0.4));
        let xm = action_matrix(&x);
        assert!((x.act_motion(&m).to_vector() - xm * m.to_vector()).norm() < 1e-14);
        assert!((x.act_inv_motion(&x.act_motion(&m)).to_vector() - m.to_vector()).norm() < 1e-14);
        let f = Force {
            lin: m.lin,
            ang: m.ang,
        };
        // Force action is the inverse transpose of the motion action.
        let xf = xm.try_inverse().unwrap().transpose();
        assert!((x.act_force(&f).to_vector() - xf * f.to_vector()).norm() < 1e-13);
        assert!((x.act_inv_force(&x.act_force(&f)).to_vector() - f.to_vector()).norm() < 1e-14);
    }

    #[test]
    fn articulated_transform_matches_dense_congruence() {
        let x = se3();
        let b = Body {
            mass: 2.5,
            com: Vector3::new(0.1, 0.2, -0.3),
            inertia_com: Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, 0.03, 0.02, 0.03, 0.5),
        };
        let i = inertia_matrix(&b);
        let xm = action_matrix(&x);
        let xf = xm.try_inverse().unwrap().transpose();
        let dense = xf * i * xm.try_inverse().unwrap();
        assert!((x.act_articulated(&i) - dense).norm() < 1e-13);
        // and a rigid inertia moved as (m, c, I_c) gives the same matrix
        assert!((inertia_matrix(&x.act_body(&b)) - dense).norm() < 1e-13);
        let v = Motion::new(Vector3::new(0.2, -1.0, 0.5), Vector3::new(1.0, 0.3, -0.7));
        assert!((inertia_mul(&b, &v).to_vector() - i * v.to_vector()).norm() < 1e-14);
        let y = SpatialInertia::from_body(&b);
        assert!((y.mul(&v).to_vector() - i * v.to_vector()).norm() < 1e-14);
        assert!((y.matrix() - i).norm() < 1e-15);
        let moved = x.act_inertia(&y);
        let expect = x.act_articulated(&i) * v.to_vector();
        assert!((moved.mul(&v).to_vector() - expect).norm() < 1e-13);
        let direct = x.act_body_origin(&b);
        assert!((direct.mul(&v).to_vector() - expect).norm() < 1e-13);
        assert!(
            (rotate_symmetric(&x.rot, &b.inertia_com) - x.rot * b.inertia_com * x.rot.transpose())
                .norm()
                < 1e-15
        );
    }

    #[test]
    fn rodrigues_matches_nalgebra() {
        let a = Vector3::new(0.2, -0.3, 0.9).normalize();
        let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), 1.3);
        assert!((axis_angle(&a, 1.3) - r.matrix()).norm() < 1e-15);
    }
}
