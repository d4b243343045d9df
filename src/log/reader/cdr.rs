//! The CDR views of the fixed layouts of [`crate::log::ros`] ([`Cdr`],
//! `decode_*`): no allocation beyond the reused buffers, both byte orders.

use crate::log::ros::{Contact, ControllerStatus, ControllerTiming, Event, Histogram, PlantTiming};

/// A CDR message did not have the expected layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrViewError(&'static str);

/// XCDR1 plain CDR cursor: alignment relative to the end of the 4-byte
/// encapsulation header, either byte order.
struct Cdr<'a> {
    b: &'a [u8],
    pos: usize,
    le: bool,
}

const SHORT: CdrViewError = CdrViewError("message too short");

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, CdrViewError> {
        let (head, b) = data.split_at_checked(4).ok_or(SHORT)?;
        let le = match (head[0], head[1]) {
            (0, 0) => false,
            (0, 1) => true,
            _ => return Err(CdrViewError("not plain CDR (encapsulation header)")),
        };
        Ok(Self { b, pos: 0, le })
    }

    #[inline]
    fn align(&mut self, n: usize) {
        self.pos = (self.pos + (n - 1)) & !(n - 1);
    }

    #[inline]
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], CdrViewError> {
        self.align(N);
        let end = self.pos.checked_add(N).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    #[inline]
    fn u32(&mut self) -> Result<u32, CdrViewError> {
        let a = self.bytes::<4>()?;
        Ok(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    #[inline]
    fn u64(&mut self) -> Result<u64, CdrViewError> {
        let a = self.bytes::<8>()?;
        Ok(if self.le {
            u64::from_le_bytes(a)
        } else {
            u64::from_be_bytes(a)
        })
    }

    #[inline]
    fn f64(&mut self) -> Result<f64, CdrViewError> {
        Ok(f64::from_bits(self.u64()?))
    }

    #[inline]
    fn bool(&mut self) -> Result<bool, CdrViewError> {
        let [v] = self.bytes::<1>()?;
        match v {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(CdrViewError("bool is neither 0 nor 1")),
        }
    }

    /// A string (length with the NUL), returned without the NUL.
    fn str(&mut self) -> Result<&'a [u8], CdrViewError> {
        let n = self.u32()? as usize;
        let end = self.pos.checked_add(n).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        Ok(s.strip_suffix(&[0]).unwrap_or(s))
    }

    /// A `string[]`: read past, or into `out` (cleared first) when given.
    fn str_seq(&mut self, mut out: Option<&mut Vec<String>>) -> Result<(), CdrViewError> {
        let n = self.u32()? as usize;
        if let Some(o) = out.as_deref_mut() {
            o.clear();
        }
        for _ in 0..n {
            let s = self.str()?;
            if let Some(o) = out.as_deref_mut() {
                o.push(String::from_utf8_lossy(s).into_owned());
            }
        }
        Ok(())
    }

    /// A `float64[]` into `out` (cleared first; keeps its allocation).
    fn f64_seq(&mut self, out: &mut Vec<f64>) -> Result<(), CdrViewError> {
        let n = self.u32()? as usize;
        out.clear();
        if n == 0 {
            return Ok(());
        }
        self.align(8);
        let len = n.checked_mul(8).ok_or(SHORT)?;
        let end = self.pos.checked_add(len).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        out.reserve(n);
        let le = self.le;
        out.extend(s.chunks_exact(8).map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            f64::from_bits(if le {
                u64::from_le_bytes(a)
            } else {
                u64::from_be_bytes(a)
            })
        }));
        Ok(())
    }

    fn string(&mut self) -> Result<String, CdrViewError> {
        Ok(String::from_utf8_lossy(self.str()?).into_owned())
    }

    /// A `uint8[]` (allocates only the bytes present).
    fn u8_seq(&mut self) -> Result<Vec<u8>, CdrViewError> {
        let n = self.u32()? as usize;
        let end = self.pos.checked_add(n).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        Ok(s.to_vec())
    }

    fn stamp_ns(&mut self) -> Result<u64, CdrViewError> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        Ok(sec.max(0) as u64 * 1_000_000_000 + nanosec as u64)
    }
}

/// The parts of a `sensor_msgs/msg/JointState` the analysis uses, in
/// reused buffers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointStateBuf {
    pub stamp_ns: u64,
    /// Filled only when asked for (names are the same in every message).
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// Decodes a `JointState` into `out`; `names`: also decode the joint
/// names (allocates), else skip them.
pub fn decode_joint_state(
    data: &[u8],
    out: &mut JointStateBuf,
    names: bool,
) -> Result<(), CdrViewError> {
    let mut c = Cdr::new(data)?;
    out.stamp_ns = c.stamp_ns()?;
    c.str()?; // frame_id
    c.str_seq(names.then_some(&mut out.name))?;
    c.f64_seq(&mut out.position)?;
    c.f64_seq(&mut out.velocity)?;
    c.f64_seq(&mut out.effort)?;
    Ok(())
}

/// A `geometry_msgs/msg/PoseStamped`: stamp, position, quaternion (x, y, z, w).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseView {
    pub stamp_ns: u64,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

pub fn decode_pose(data: &[u8]) -> Result<PoseView, CdrViewError> {
    let mut c = Cdr::new(data)?;
    let stamp_ns = c.stamp_ns()?;
    c.str()?;
    let mut p = [0.0; 3];
    for v in &mut p {
        *v = c.f64()?;
    }
    let mut q = [0.0; 4];
    for v in &mut q {
        *v = c.f64()?;
    }
    Ok(PoseView {
        stamp_ns,
        position: p,
        orientation: q,
    })
}

/// A `geometry_msgs/msg/WrenchStamped`: stamp and `[f; m]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WrenchView {
    pub stamp_ns: u64,
    pub wrench: [f64; 6],
}

pub fn decode_wrench(data: &[u8]) -> Result<WrenchView, CdrViewError> {
    let mut c = Cdr::new(data)?;
    let stamp_ns = c.stamp_ns()?;
    c.str()?;
    let mut w = [0.0; 6];
    for v in &mut w {
        *v = c.f64()?;
    }
    Ok(WrenchView {
        stamp_ns,
        wrench: w,
    })
}

/// A `torqueloop_msgs/msg/Contact` ([`crate::log::ros::Contact`]).
pub fn decode_contact(data: &[u8]) -> Result<Contact, CdrViewError> {
    use crate::log::ros::{CONTACT_SLOTS, Vector3};
    let mut c = Cdr::new(data)?;
    let seq = c.u64()?;
    let count = c.u32()?;
    let active = c.u32()?;
    let mut in_contact = [false; CONTACT_SLOTS];
    for v in &mut in_contact {
        *v = c.bool()?;
    }
    let mut arr = || -> Result<[f64; CONTACT_SLOTS], CdrViewError> {
        let mut a = [0.0; CONTACT_SLOTS];
        for v in &mut a {
            *v = c.f64()?;
        }
        Ok(a)
    };
    let penetration = arr()?;
    let normal_force = arr()?;
    let mut force = [Vector3::default(); CONTACT_SLOTS];
    for f in &mut force {
        *f = Vector3 {
            x: c.f64()?,
            y: c.f64()?,
            z: c.f64()?,
        };
    }
    Ok(Contact {
        seq,
        count,
        active,
        in_contact,
        penetration,
        normal_force,
        force,
    })
}

pub fn decode_plant_timing(data: &[u8]) -> Result<PlantTiming, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(PlantTiming {
        seq: c.u64()?,
        scheduled_ns: c.u64()?,
        woken_ns: c.u64()?,
        done_ns: c.u64()?,
        lateness_ns: c.u64()? as i64,
        compute_ns: c.u64()? as i64,
        round_trip_ns: c.u64()? as i64,
        answered_seq: c.u64()? as i64,
        missed: c.bool()?,
        overrun: c.bool()?,
        safe_mode: c.bool()?,
        saturated: c.bool()?,
        state_flags: c.u32()?,
        events: c.u32()?,
    })
}

pub fn decode_controller_timing(data: &[u8]) -> Result<ControllerTiming, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(ControllerTiming {
        seq: c.u64()?,
        answers_seq: c.u64()?,
        state_published_ns: c.u64()?,
        received_ns: c.u64()?,
        sent_ns: c.u64()?,
        receive_latency_ns: c.u64()? as i64,
        compute_ns: c.u64()? as i64,
    })
}

pub fn decode_controller_status(data: &[u8]) -> Result<ControllerStatus, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(ControllerStatus {
        answers_seq: c.u64()?,
        saturated: c.bool()?,
        singular: c.bool()?,
        nonfinite_guard: c.bool()?,
        ik_failed: c.bool()?,
        tracks_orientation: c.bool()?,
        plant_safe_mode: c.bool()?,
        manipulability: c.f64()?,
        command_flags: c.u32()?,
    })
}

/// Decodes a `torqueloop_msgs/msg/Event`. Unlike the `cdr` crate, which
/// allocates a string's declared length before reading it, this allocates
/// only bytes that are in the message.
pub fn decode_event(data: &[u8]) -> Result<Event, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(Event {
        tick: c.u64()?,
        t_plant: c.f64()?,
        source: c.string()?,
        kind: c.string()?,
        detail: c.string()?,
    })
}

/// Decodes a `torqueloop_msgs/msg/Histogram` (bounded allocation, see
/// [`decode_event`]).
pub fn decode_histogram(data: &[u8]) -> Result<Histogram, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(Histogram {
        source: c.string()?,
        metric: c.string()?,
        count: c.u64()?,
        min_us: c.f64()?,
        p50_us: c.f64()?,
        p90_us: c.f64()?,
        p99_us: c.f64()?,
        p999_us: c.f64()?,
        p9999_us: c.f64()?,
        max_us: c.f64()?,
        mean_us: c.f64()?,
        hdr_v2: c.u8_seq()?,
    })
}

/// Whether `bytes` is an uncompressed HdrHistogram V2 encoding whose
/// header is consistent with its length and whose bounds are modest, so
/// that decoding it allocates at most a few tens of MB (the `hdrhistogram`
/// deserializer allocates the declared payload length before reading it).
pub fn hdr_v2_is_safe(bytes: &[u8]) -> bool {
    const V2_COOKIE: u32 = 0x1c84_9313;
    const HEADER: usize = 40;
    let be32 = |i: usize| {
        bytes
            .get(i..i + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_be_bytes)
    };
    let be64 = |i: usize| {
        bytes
            .get(i..i + 8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_be_bytes)
    };
    let (Some(cookie), Some(payload), Some(digits), Some(low), Some(high)) =
        (be32(0), be32(4), be32(12), be64(16), be64(24))
    else {
        return false;
    };
    cookie == V2_COOKIE
        && payload as usize <= bytes.len().saturating_sub(HEADER)
        && digits <= 5
        && low >= 1
        && high <= 1 << 53
}

/// The numbers of a `torqueloop_msgs/msg/ParameterEstimate`, in reused
/// buffers (the names are skipped unless asked for).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParameterEstimateBuf {
    pub stamp_ns: u64,
    pub answers_seq: u64,
    pub name: Vec<String>,
    pub estimate: Vec<f64>,
    pub sliding: Vec<f64>,
    pub lyapunov: f64,
    pub lyapunov_kinetic: f64,
    pub lyapunov_parameter: f64,
}

/// Decodes a `ParameterEstimate` into `out`; `names`: also the names
/// (allocates only bytes that are in the message).
pub fn decode_parameter_estimate(
    data: &[u8],
    out: &mut ParameterEstimateBuf,
    names: bool,
) -> Result<(), CdrViewError> {
    let mut c = Cdr::new(data)?;
    out.stamp_ns = c.stamp_ns()?;
    c.str()?; // frame_id
    out.answers_seq = c.u64()?;
    c.str_seq(names.then_some(&mut out.name))?;
    c.f64_seq(&mut out.estimate)?;
    c.f64_seq(&mut out.sliding)?;
    out.lyapunov = c.f64()?;
    out.lyapunov_kinetic = c.f64()?;
    out.lyapunov_parameter = c.f64()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::ros::{self, *};

    fn js() -> JointState {
        JointState {
            header: Header {
                stamp: Time::from_ns(3_000_000_007),
                frame_id: "abc".into(),
            },
            name: vec!["j1".into(), "joint_2".into(), "x".into()],
            position: vec![0.5, -1.25, 3.0],
            velocity: vec![1.0, 2.0, 3.0],
            effort: vec![-7.0, 8.5, 1e-300],
        }
    }

    #[test]
    fn parameter_estimate_view_agrees_with_serde() {
        let m = crate::log::ros::ParameterEstimate {
            header: crate::log::ros::Header {
                stamp: crate::log::ros::Time { sec: 3, nanosec: 7 },
                frame_id: String::new(),
            },
            answers_seq: 3000,
            name: vec!["joint2.m".into(), "joint2.mc_x".into()],
            estimate: vec![1.5, -0.25],
            sliding: vec![0.125, 2.0],
            lyapunov: 4.0,
            lyapunov_kinetic: 1.0,
            lyapunov_parameter: 3.0,
        };
        let bytes = crate::log::ros::encode(&m).unwrap();
        let mut b = ParameterEstimateBuf::default();
        decode_parameter_estimate(&bytes, &mut b, true).unwrap();
        assert_eq!(b.stamp_ns, 3_000_000_007);
        assert_eq!(b.answers_seq, 3000);
        assert_eq!(b.name, m.name);
        assert_eq!(b.estimate, m.estimate);
        assert_eq!(b.sliding, m.sliding);
        assert_eq!(
            (b.lyapunov, b.lyapunov_kinetic, b.lyapunov_parameter),
            (4.0, 1.0, 3.0)
        );
        assert_eq!(
            crate::log::ros::decode::<crate::log::ros::ParameterEstimate>(&bytes).unwrap(),
            m
        );
        assert!(decode_parameter_estimate(&bytes[..bytes.len() - 3], &mut b, false).is_err());
    }

    #[test]
    fn views_agree_with_serde_in_both_byte_orders() {
        let m = js();
        let le = ros::encode(&m).unwrap();
        let mut be = Vec::new();
        cdr::serialize_into::<_, _, _, cdr::CdrBe>(&mut be, &m, cdr::Infinite).unwrap();
        for bytes in [&le, &be] {
            let mut b = JointStateBuf::default();
            decode_joint_state(bytes, &mut b, true).unwrap();
            assert_eq!(b.stamp_ns, 3_000_000_007);
            assert_eq!(b.name, m.name);
            assert_eq!(
                (b.position.clone(), b.velocity.clone(), b.effort.clone()),
                (m.position.clone(), m.velocity.clone(), m.effort.clone())
            );
            // Truncations are errors, never panics.
            for cut in 0..bytes.len() {
                let _ = decode_joint_state(&bytes[..cut], &mut b, true);
            }
        }
        let p = PoseStamped {
            header: Header {
                stamp: Time::from_ns(5),
                frame_id: "world".into(),
            },
            pose: Pose {
                position: Point {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: Quaternion {
                    x: 0.1,
                    y: 0.2,
                    z: 0.3,
                    w: 0.9,
                },
            },
        };
        let v = decode_pose(&ros::encode(&p).unwrap()).unwrap();
        assert_eq!(v.position, [1.0, 2.0, 3.0]);
        assert_eq!(v.orientation, [0.1, 0.2, 0.3, 0.9]);
        let t = PlantTiming {
            seq: 9,
            lateness_ns: -5,
            round_trip_ns: -1,
            answered_seq: 8,
            missed: true,
            saturated: true,
            state_flags: 3,
            events: 77,
            ..Default::default()
        };
        assert_eq!(decode_plant_timing(&ros::encode(&t).unwrap()).unwrap(), t);
        let c = ControllerTiming {
            seq: 1,
            answers_seq: 2,
            receive_latency_ns: -3,
            compute_ns: 4,
            ..Default::default()
        };
        assert_eq!(
            decode_controller_timing(&ros::encode(&c).unwrap()).unwrap(),
            c
        );
        let s = ControllerStatus {
            answers_seq: 4,
            tracks_orientation: true,
            manipulability: 0.25,
            command_flags: 16,
            ..Default::default()
        };
        assert_eq!(
            decode_controller_status(&ros::encode(&s).unwrap()).unwrap(),
            s
        );
        let w = ros::WrenchStamped {
            header: Header {
                stamp: Time::from_ns(7),
                frame_id: "tcp".into(),
            },
            wrench: ros::Wrench {
                force: ros::Vector3::from_array([1.0, -2.0, 3.0]),
                torque: ros::Vector3::from_array([0.1, 0.2, -0.3]),
            },
        };
        let v = decode_wrench(&ros::encode(&w).unwrap()).unwrap();
        assert_eq!(
            (v.stamp_ns, v.wrench),
            (7, [1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
        );
        let contact = ros::Contact {
            seq: 3,
            count: 2,
            active: 1,
            in_contact: [true, false, false, false],
            penetration: [2e-3, -0.1, 0.0, 0.0],
            normal_force: [20.0, 0.0, 0.0, 0.0],
            force: [
                ros::Vector3::from_array([0.5, 0.0, 20.0]),
                ros::Vector3::default(),
                ros::Vector3::default(),
                ros::Vector3::default(),
            ],
        };
        let b = ros::encode(&contact).unwrap();
        assert_eq!(decode_contact(&b).unwrap(), contact);
        for cut in 0..b.len() {
            assert!(decode_contact(&b[..cut]).is_err());
        }
        assert!(decode_plant_timing(b"\x02\x00\x00\x00").is_err());
        let e = Event {
            tick: 3,
            t_plant: 0.5,
            source: "plant".into(),
            kind: "drop".into(),
            detail: "2 plant records missing".into(),
        };
        assert_eq!(decode_event(&ros::encode(&e).unwrap()).unwrap(), e);
        let mut hist = crate::rt::hist::empty_histogram();
        hist.record(1234).unwrap();
        let h = Histogram {
            source: "plant".into(),
            metric: "round_trip".into(),
            count: 1,
            p50_us: 1.234,
            hdr_v2: crate::rt::hist::encode_v2(&hist),
            ..Default::default()
        };
        let back = decode_histogram(&ros::encode(&h).unwrap()).unwrap();
        assert_eq!(back, h);
        assert!(hdr_v2_is_safe(&back.hdr_v2));
        let mut huge = back.hdr_v2.clone();
        huge[4..8].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(!hdr_v2_is_safe(&huge) && !hdr_v2_is_safe(b"junk"));
        // A string claiming 4 GiB is an error, not an allocation.
        let mut bad = ros::encode(&e).unwrap();
        bad[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_event(&bad).is_err());
    }
}
