//! Cartesian (operational-space) references in the world frame: hold,
//! straight line, circle (Siciliano et al. §4.3, path primitives with a
//! time law `s(t)`).

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::scaling::TimeScaling;
use super::{TrajectoryError, check_finite, check_finite_all};

/// Desired end-effector pose and its first two derivatives, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartesianReference {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
    pub angular_velocity: Vector3<f64>,
    pub angular_acceleration: Vector3<f64>,
}

impl Default for CartesianReference {
    fn default() -> Self {
        Self::at_rest(&Isometry3::identity())
    }
}

impl CartesianReference {
    pub fn at_rest(pose: &Isometry3<f64>) -> Self {
        let zero = Vector3::zeros();
        Self::translating(pose.translation.vector, zero, zero, pose.rotation)
    }

    /// Translational motion at constant orientation.
    fn translating(
        position: Vector3<f64>,
        velocity: Vector3<f64>,
        acceleration: Vector3<f64>,
        orientation: UnitQuaternion<f64>,
    ) -> Self {
        Self {
            position,
            velocity,
            acceleration,
            orientation,
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        }
    }

    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.position), self.orientation)
    }
}

/// A Cartesian reference; [`sample`](Self::sample) never allocates.
#[derive(Clone, Debug, PartialEq)]
pub enum CartesianTrajectory {
    Hold { pose: Isometry3<f64> },
    Line(Line),
    Circle(Circle),
}

impl CartesianTrajectory {
    pub fn hold(pose: Isometry3<f64>) -> Result<Self, TrajectoryError> {
        check_pose(&pose)?;
        Ok(Self::Hold { pose })
    }

    /// Time from which the reference stays at rest (`-∞` for a hold).
    pub fn end_time(&self) -> f64 {
        match self {
            Self::Hold { .. } => f64::NEG_INFINITY,
            Self::Line(l) => l.scaling.end(),
            Self::Circle(c) => c.scaling.end(),
        }
    }

    /// Writes the reference at time `t` into `out`.
    pub fn sample(&self, t: f64, out: &mut CartesianReference) {
        match self {
            Self::Hold { pose } => *out = CartesianReference::at_rest(pose),
            Self::Line(l) => l.sample(t, out),
            Self::Circle(c) => c.sample(t, out),
        }
    }
}

fn check_pose(pose: &Isometry3<f64>) -> Result<(), TrajectoryError> {
    check_finite_all("position", pose.translation.vector.as_slice())?;
    check_finite_all("orientation", pose.rotation.coords.as_slice())
}

/// Straight segment `p(t) = p_s + s(t) (p_e − p_s)` at constant orientation
/// (rectilinear path primitive, Siciliano et al. §4.3; `s` is the
/// [`TimeScaling`], so it starts and ends at rest).
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    start: Vector3<f64>,
    end: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    scaling: TimeScaling,
}

impl Line {
    pub fn new(
        start: Vector3<f64>,
        end: Vector3<f64>,
        orientation: UnitQuaternion<f64>,
        scaling: TimeScaling,
    ) -> Result<Self, TrajectoryError> {
        check_finite_all("start", start.as_slice())?;
        check_finite_all("end", end.as_slice())?;
        check_finite_all("orientation", orientation.coords.as_slice())?;
        Ok(Self {
            start,
            end,
            orientation,
            scaling,
        })
    }

    pub fn start(&self) -> Vector3<f64> {
        self.start
    }

    pub fn end(&self) -> Vector3<f64> {
        self.end
    }

    pub fn scaling(&self) -> &TimeScaling {
        &self.scaling
    }

    fn sample(&self, t: f64, out: &mut CartesianReference) {
        let (s, sd, sdd) = self.scaling.eval(t);
        let d = self.end - self.start;
        *out =
            CartesianReference::translating(self.start + d * s, d * sd, d * sdd, self.orientation);
    }
}

/// Circle `p = c + r (cos φ u + sin φ v)` in the plane through `c` with unit
/// normal `n = u × v` (counter-clockwise about `n`), traversed with
/// `φ(t) = φ₀ + 2π·revolutions·s(t)`, at constant orientation. By the chain
/// rule `ṗ = r φ̇ (−sin φ u + cos φ v)`,
/// `p̈ = r φ̈ (−sin φ u + cos φ v) − r φ̇² (cos φ u + sin φ v)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Circle {
    center: Vector3<f64>,
    radius: f64,
    u: Vector3<f64>,
    v: Vector3<f64>,
    start_angle: f64,
    revolutions: f64,
    orientation: UnitQuaternion<f64>,
    scaling: TimeScaling,
}

impl Circle {
    /// `normal` need not be unit length (it is normalised). The angle is
    /// measured from `u`, the normalised projection onto the plane of the
    /// world axis least aligned with `normal` (first such axis on ties; for
    /// `normal = +z`, `u = +x` and `v = +y`). Negative `revolutions` run
    /// clockwise.
    pub fn new(
        center: Vector3<f64>,
        radius: f64,
        normal: Vector3<f64>,
        start_angle: f64,
        revolutions: f64,
        orientation: UnitQuaternion<f64>,
        scaling: TimeScaling,
    ) -> Result<Self, TrajectoryError> {
        check_finite_all("center", center.as_slice())?;
        check_finite("radius", radius)?;
        check_finite("start_angle", start_angle)?;
        check_finite("revolutions", revolutions)?;
        check_finite_all("orientation", orientation.coords.as_slice())?;
        if radius <= 0.0 {
            return Err(TrajectoryError::NonPositiveRadius(radius));
        }
        let n = unit_normal(normal)?;
        let u = default_u(&n);
        Ok(Self {
            center,
            radius,
            u,
            v: n.cross(&u),
            start_angle,
            revolutions,
            orientation,
            scaling,
        })
    }

    /// A circle that starts at `start` (position and the constant
    /// orientation), with centre `start + center_offset`. The offset must lie
    /// in the plane (perpendicular to `normal`, to 1e-6 relative); its
    /// length is the radius.
    pub fn from_start(
        start: &Isometry3<f64>,
        center_offset: Vector3<f64>,
        normal: Vector3<f64>,
        revolutions: f64,
        scaling: TimeScaling,
    ) -> Result<Self, TrajectoryError> {
        check_pose(start)?;
        check_finite_all("center_offset", center_offset.as_slice())?;
        check_finite("revolutions", revolutions)?;
        let n = unit_normal(normal)?;
        let off_normal = center_offset.dot(&n);
        if off_normal.abs() > 1e-6 * center_offset.norm() {
            return Err(TrajectoryError::Invalid {
                what: "center_offset",
                message: format!(
                    "must be perpendicular to the normal (component {off_normal} along it)"
                ),
            });
        }
        let in_plane = center_offset - n * off_normal;
        let radius = in_plane.norm();
        if radius <= 0.0 {
            return Err(TrajectoryError::NonPositiveRadius(radius));
        }
        let u = -in_plane / radius;
        Ok(Self {
            center: start.translation.vector + in_plane,
            radius,
            u,
            v: n.cross(&u),
            start_angle: 0.0,
            revolutions,
            orientation: start.rotation,
            scaling,
        })
    }

    pub fn center(&self) -> Vector3<f64> {
        self.center
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn normal(&self) -> Vector3<f64> {
        self.u.cross(&self.v)
    }

    pub fn revolutions(&self) -> f64 {
        self.revolutions
    }

    pub fn scaling(&self) -> &TimeScaling {
        &self.scaling
    }

    /// `(φ, φ̇, φ̈)` at time `t`.
    pub fn angle(&self, t: f64) -> (f64, f64, f64) {
        let (s, sd, sdd) = self.scaling.eval(t);
        let k = TAU * self.revolutions;
        (self.start_angle + k * s, k * sd, k * sdd)
    }

    fn sample(&self, t: f64, out: &mut CartesianReference) {
        let (phi, phid, phidd) = self.angle(t);
        let (sn, cs) = phi.sin_cos();
        let radial = self.u * cs + self.v * sn;
        let tangent = self.v * cs - self.u * sn;
        let r = self.radius;
        *out = CartesianReference::translating(
            self.center + radial * r,
            tangent * (r * phid),
            tangent * (r * phidd) - radial * (r * phid * phid),
            self.orientation,
        );
    }
}

/// The in-plane unit vector `u` for a unit normal (see [`Circle::new`]).
pub(crate) fn default_u(n: &Vector3<f64>) -> Vector3<f64> {
    let axis = n.iamin();
    let e = Vector3::ith(axis, 1.0);
    (e - n * n[axis]).normalize()
}

pub(crate) fn unit_normal(normal: Vector3<f64>) -> Result<Vector3<f64>, TrajectoryError> {
    check_finite_all("normal", normal.as_slice())?;
    let len = normal.norm();
    if len < 1e-12 {
        return Err(TrajectoryError::ZeroNormal);
    }
    Ok(normal / len)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{central, close};
    use super::*;

    fn at(traj: &CartesianTrajectory, t: f64) -> CartesianReference {
        let mut out = CartesianReference::default();
        traj.sample(t, &mut out);
        out
    }

    fn check_derivatives(traj: &CartesianTrajectory, t: f64) {
        let h = 1e-6;
        let p = |s: f64| -> [f64; 3] { at(traj, s).position.into() };
        let v = |s: f64| -> [f64; 3] { at(traj, s).velocity.into() };
        let r = at(traj, t);
        let (fd_v, fd_a) = (central(p, t, h), central(v, t, h));
        for i in 0..3 {
            assert!(
                close(r.velocity[i], fd_v[i], 1e-6),
                "v at {t}: {} vs {}",
                r.velocity[i],
                fd_v[i]
            );
            assert!(
                close(r.acceleration[i], fd_a[i], 1e-6),
                "a at {t}: {} vs {}",
                r.acceleration[i],
                fd_a[i]
            );
        }
    }

    fn tilted_start() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.4, -0.1, 0.5), Vector3::new(0.1, 0.2, -0.3))
    }

    #[test]
    fn line_reaches_ends() {
        let start = tilted_start();
        let end = Vector3::new(0.1, 0.3, 0.2);
        for sc in [TimeScaling::cubic(2.0), TimeScaling::quintic(2.0)] {
            let sc = sc.unwrap().starting_at(1.0).unwrap();
            let line = Line::new(start.translation.vector, end, start.rotation, sc).unwrap();
            let traj = CartesianTrajectory::Line(line);
            for (t, p) in [
                (0.0, start.translation.vector),
                (1.0, start.translation.vector),
                (3.0, end),
                (9.0, end),
            ] {
                let r = at(&traj, t);
                assert!((r.position - p).norm() < 1e-12, "t={t}");
                assert!(r.velocity.norm() < 1e-12 && r.orientation == start.rotation);
            }
            assert_eq!(at(&traj, 9.0).acceleration, Vector3::zeros());
            // On the segment at all times.
            for i in 0..=100 {
                let r = at(&traj, 0.5 + 3.0 * i as f64 / 100.0);
                let d = r.position - start.translation.vector;
                assert!(d.cross(&(end - start.translation.vector)).norm() < 1e-12);
                if (r.position - start.translation.vector).norm() > 1e-3 {
                    check_derivatives(&traj, 0.5 + 3.0 * i as f64 / 100.0);
                }
            }
            assert_eq!(traj.end_time(), 3.0);
        }
    }

    #[test]
    fn lecture_circle() {
        // Radius 0.2 m, centre 0.2 m along −x from the start, one revolution
        // in 4 s with a cubic time law.
        let start = tilted_start();
        let sc = TimeScaling::cubic(4.0).unwrap().starting_at(0.5).unwrap();
        let normal = Vector3::new(0.0, 0.0, 1.0);
        let circle =
            Circle::from_start(&start, Vector3::new(-0.2, 0.0, 0.0), normal, 1.0, sc).unwrap();
        let c = circle.center();
        assert!((c - Vector3::new(0.2, -0.1, 0.5)).norm() < 1e-15);
        check_circle(CartesianTrajectory::Circle(circle), start, 1.0);
    }

    #[test]
    fn tilted_circles() {
        let start = tilted_start();
        for (offset, normal, revs) in [
            (
                Vector3::new(0.0, 0.1, -0.1),
                Vector3::new(0.0, 2.0, 2.0),
                2.5,
            ),
            (
                Vector3::new(0.3, 0.0, 0.0),
                Vector3::new(0.0, -1.0, 0.0),
                -1.0,
            ),
        ] {
            let sc = TimeScaling::quintic(3.0).unwrap();
            let circle = Circle::from_start(&start, offset, normal, revs, sc).unwrap();
            assert!(close(circle.radius(), offset.norm(), 1e-15));
            assert!((circle.normal() - normal.normalize()).norm() < 1e-15);
            check_circle(CartesianTrajectory::Circle(circle), start, revs);
        }
        // Explicit centre / start angle.
        let sc = TimeScaling::cubic(2.0).unwrap();
        let c = Circle::new(
            Vector3::zeros(),
            0.5,
            Vector3::z(),
            0.5,
            1.0,
            start.rotation,
            sc,
        )
        .unwrap();
        let p0 = c.center() + 0.5 * Vector3::new(0.5f64.cos(), 0.5f64.sin(), 0.0);
        let begin = Isometry3::from_parts(p0.into(), start.rotation);
        check_circle(CartesianTrajectory::Circle(c), begin, 1.0);
    }

    /// |p − c| = r, in the plane, starts at `start`, starts/ends at rest,
    /// total swept angle 2π·revs, derivatives vs finite differences.
    fn check_circle(traj: CartesianTrajectory, start: Isometry3<f64>, revs: f64) {
        let CartesianTrajectory::Circle(circle) = &traj else {
            unreachable!()
        };
        let (c, r, n) = (circle.center(), circle.radius(), circle.normal());
        let (t0, t1) = (circle.scaling().start(), circle.scaling().end());
        let (mut swept, mut prev) = (0.0, None::<Vector3<f64>>);
        let steps = 4000;
        for i in 0..=steps {
            let t = t0 - 0.5 + (t1 - t0 + 1.0) * i as f64 / steps as f64;
            let ref_ = at(&traj, t);
            let d = ref_.position - c;
            assert!((d.norm() - r).abs() < 1e-12, "radius at {t}");
            assert!(d.dot(&n).abs() < 1e-12, "plane at {t}");
            assert!(ref_.velocity.dot(&n).abs() < 1e-12 && ref_.acceleration.dot(&n).abs() < 1e-10);
            assert_eq!(ref_.orientation, start.rotation);
            assert_eq!(ref_.angular_velocity, Vector3::zeros());
            if let Some(p) = prev {
                swept += p.cross(&d).dot(&n).atan2(p.dot(&d));
            }
            prev = Some(d);
            if (t - t0).abs() > 1e-3 && (t - t1).abs() > 1e-3 {
                check_derivatives(&traj, t);
            }
        }
        assert!(close(swept, TAU * revs, 1e-9), "swept {swept}");
        for t in [t0, t1] {
            let ref_ = at(&traj, t);
            assert!(ref_.velocity.norm() < 1e-12, "velocity at {t}");
        }
        let first = at(&traj, t0 - 1.0);
        assert!((first.position - start.translation.vector).norm() < 1e-12);
        let last = at(&traj, t1 + 1.0);
        assert!(last.velocity == Vector3::zeros() && last.acceleration == Vector3::zeros());
        let (phi0, _, _) = circle.angle(t0);
        let (phi1, _, _) = circle.angle(t1);
        assert!(close(phi1 - phi0, TAU * revs, 1e-12));
    }

    #[test]
    fn hold_and_reuse() {
        let pose = tilted_start();
        let traj = CartesianTrajectory::hold(pose).unwrap();
        let mut out = CartesianReference::default();
        traj.sample(1.0, &mut out);
        assert_eq!(out, CartesianReference::at_rest(&pose));
        assert!((out.pose().to_homogeneous() - pose.to_homogeneous()).norm() < 1e-15);
        assert_eq!(traj.end_time(), f64::NEG_INFINITY);

        let sc = TimeScaling::cubic(4.0).unwrap();
        let circle = Circle::from_start(&pose, Vector3::new(0.2, 0.0, 0.0), Vector3::z(), 1.0, sc);
        let traj = CartesianTrajectory::Circle(circle.unwrap());
        let (dt, mut prev) = (1e-4, pose.translation.vector);
        for i in 0..50_000 {
            traj.sample(i as f64 * dt, &mut out);
            assert!((out.position - prev).norm() < 0.5 * dt); // |v|max = 2πr·1.5/4 ≈ 0.47 m/s
            prev = out.position;
        }
    }

    #[test]
    fn errors() {
        use TrajectoryError::*;
        let pose = tilted_start();
        let rot = pose.rotation;
        let sc = TimeScaling::cubic(1.0).unwrap();
        let z = Vector3::z();
        assert_eq!(
            Circle::new(Vector3::zeros(), 0.0, z, 0.0, 1.0, rot, sc),
            Err(NonPositiveRadius(0.0))
        );
        assert_eq!(
            Circle::new(Vector3::zeros(), -1.0, z, 0.0, 1.0, rot, sc),
            Err(NonPositiveRadius(-1.0))
        );
        assert_eq!(
            Circle::new(Vector3::zeros(), 1.0, Vector3::zeros(), 0.0, 1.0, rot, sc),
            Err(ZeroNormal)
        );
        assert!(matches!(
            Circle::new(Vector3::zeros(), f64::NAN, z, 0.0, 1.0, rot, sc),
            Err(NonFinite { .. })
        ));
        assert_eq!(
            Circle::from_start(&pose, Vector3::zeros(), z, 1.0, sc),
            Err(NonPositiveRadius(0.0))
        );
        assert_eq!(
            Circle::from_start(&pose, Vector3::x(), Vector3::zeros(), 1.0, sc),
            Err(ZeroNormal)
        );
        assert!(matches!(
            Circle::from_start(&pose, Vector3::new(0.2, 0.0, 0.1), z, 1.0, sc),
            Err(Invalid {
                what: "center_offset",
                ..
            })
        ));
        assert!(matches!(
            Circle::from_start(&pose, Vector3::x(), z, f64::INFINITY, sc),
            Err(NonFinite { .. })
        ));
        assert!(matches!(
            Line::new(Vector3::new(0.0, f64::NAN, 0.0), Vector3::zeros(), rot, sc),
            Err(NonFinite { what, .. }) if what == "start[1]"
        ));
        let bad = Isometry3::translation(f64::INFINITY, 0.0, 0.0);
        assert!(matches!(
            CartesianTrajectory::hold(bad),
            Err(NonFinite { .. })
        ));
    }
}
