//! The two messages exchanged between plant and controller.
//!
//! # Protocol: the plant is the clock master
//!
//! The plant (simulator or robot driver) runs the periodic clock. At tick
//! `k` it publishes [`StateMsg`] with `seq = k` and plant time
//! `t_plant = k·T`. The controller wakes on that state, computes, and
//! publishes a [`CommandMsg`] with `answers_seq = k`. In lockstep mode the
//! plant waits for exactly that answer before integrating tick `k`; in
//! free-running mode it applies the newest command it has. Answers to older
//! states are *stale* and ignored, so a slow or restarted controller can
//! never have an old command applied to a newer state.
//!
//! # Why plain old data
//!
//! Both types are `#[repr(C)]`, `Copy`, fixed-size and contain no pointers,
//! so they can live in iceoryx2 shared memory as they are: the publisher
//! copies the value straight into a slot mapped by every process, the
//! subscriber copies it out. No serialization, no allocation, and the layout
//! is identical in every process built from this crate (asserted by the
//! tests). `ZeroCopySend` with an explicit `type_name` is iceoryx2's marker
//! for such types; it compares the type name (of the slot wrapping the
//! message, see `ports`) together with size and alignment when a process
//! attaches, independent of the Rust module path.
//!
//! # Handshake
//!
//! Every [`StateMsg`] also carries the plant's identity ([`Handshake`]:
//! protocol version, experiment-name hash, period, DOF, model fingerprint),
//! and every [`CommandMsg`] echoes the [`PROTOCOL_VERSION`]. The controller
//! compares it with what its own copy of the experiment expects before it
//! answers a state, and refuses a plant that differs — on the first state
//! and on every later one (a few integer compares).
//!
//! Arrays have room for [`MAX_DOF`] joints; only the first `dof` entries are
//! meaningful and the rest are kept at zero. There is no padding anywhere
//! (`reserved` fills the tail of [`StateMsg`]), so a raw byte dump of a
//! message (e.g. by a recorder) is deterministic.

use iceoryx2::prelude::ZeroCopySend;

/// Largest number of joints a message can carry.
pub const MAX_DOF: usize = 12;

/// The version of the wire protocol (docs/PROTOCOL.md): the layouts of
/// [`StateMsg`] and [`CommandMsg`] and the rules of the exchange. Every
/// state carries it ([`StateMsg::protocol_version`]) and every answer echoes
/// it ([`CommandMsg::protocol_version`]); each side refuses the other on a
/// difference, naming both versions.
///
/// Version 1 was the unversioned layout (a 344-byte `StateMsg`); version 2
/// appended the version itself; version 3 names the services after the
/// run (`torqueloop/<exp>/<run>/…`, [`super::names`]), keeps only a legacy
/// announcement at version 2's `torqueloop/<exp>/state` that refuses
/// version-2 clients by name, and carries the run's nonce in every
/// telemetry batch, report and acknowledgement. Bump it with every change of a layout or a
/// rule, and update docs/PROTOCOL.md (`tests/protocol_doc.rs` checks it).
pub const PROTOCOL_VERSION: u32 = 3;

/// One of the two loop processes, at either end of the messages: the plant
/// (it writes [`StateMsg`]s) or the controller (it writes [`CommandMsg`]s).
/// Names the peer a [`PeerMonitor`](super::PeerMonitor) watches and the
/// sender of a telemetry record or report (as `u32` on the wire).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// The plant (writer of `state`), watched by the controller.
    Plant = 1,
    /// The controller (writer of `command`), watched by the plant.
    Controller = 2,
}

impl Peer {
    /// `"plant"` or `"controller"`.
    pub fn name(self) -> &'static str {
        match self {
            Peer::Plant => "plant",
            Peer::Controller => "controller",
        }
    }

    /// The peer of wire value `v` (`Peer as u32`).
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Peer::Plant),
            2 => Some(Peer::Controller),
            _ => None,
        }
    }
}

/// Flags of [`StateMsg::flags`].
pub mod state_flags {
    /// The plant is in safe mode (torques are not applied / brakes engaged).
    pub const SAFE_MODE: u32 = 1 << 0;
    /// The applied torque was clipped to the actuator limits.
    pub const SATURATED: u32 = 1 << 1;
    /// Last state of the run: the controller should answer it and exit.
    pub const FINAL: u32 = 1 << 2;
    /// [`StateMsg::wrench`](super::StateMsg::wrench) holds a force/torque
    /// sensor reading (the experiment has a `[sensor]`).
    pub const WRENCH_VALID: u32 = 1 << 3;
    /// All flags defined so far.
    pub const ALL: u32 = SAFE_MODE | SATURATED | FINAL | WRENCH_VALID;
}

/// Flags of [`CommandMsg::flags`].
pub mod command_flags {
    /// The commanded torque was clipped by the controller.
    pub const SATURATED: u32 = 1 << 0;
    /// The controller is near a kinematic singularity.
    pub const SINGULAR: u32 = 1 << 1;
    /// A non-finite value was computed and replaced by a safe fallback.
    pub const NONFINITE_GUARD: u32 = 1 << 2;
    /// Inverse kinematics for the Cartesian target did not converge.
    pub const IK_FAILED: u32 = 1 << 3;
    /// The Cartesian target's orientation is part of the task (else only
    /// its position is tracked and `quat_d` is informative).
    pub const ORIENTATION: u32 = 1 << 4;
    /// The controller stops on request (SIGINT/SIGTERM): not a command to
    /// apply but a request to end the run — the plant marks its next state
    /// final, as on its own SIGTERM.
    pub const STOP: u32 = 1 << 5;
    /// All flags defined so far.
    pub const ALL: u32 = SATURATED | SINGULAR | NONFINITE_GUARD | IK_FAILED | ORIENTATION | STOP;
}

/// A slice does not fit the message's joint arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DofError {
    /// More joints than [`MAX_DOF`].
    #[error("{dof} joints exceed MAX_DOF = {max}", max = MAX_DOF)]
    TooMany {
        /// The requested number of joints.
        dof: usize,
    },
    /// A slice's length differs from the message's `dof`.
    #[error("slice of length {len} does not match dof = {dof}")]
    LengthMismatch {
        /// The slice length.
        len: usize,
        /// The message's dof.
        dof: usize,
    },
}

/// Copy `src` into the first `src.len()` entries of `dst` and zero the rest.
#[inline]
pub fn copy_into(dst: &mut [f64; MAX_DOF], src: &[f64]) -> Result<(), DofError> {
    if src.len() > MAX_DOF {
        return Err(DofError::TooMany { dof: src.len() });
    }
    dst[..src.len()].copy_from_slice(src);
    dst[src.len()..].fill(0.0);
    Ok(())
}

/// The first `dof` entries of `arr` (`dof` clamped to [`MAX_DOF`], so a
/// malformed message from shared memory can never cause a panic).
#[inline]
pub fn active(arr: &[f64; MAX_DOF], dof: u32) -> &[f64] {
    &arr[..(dof as usize).min(MAX_DOF)]
}

/// Copy the first `dof` entries of `arr` into `out`, which must have length
/// `dof`.
#[inline]
pub fn copy_out(arr: &[f64; MAX_DOF], dof: u32, out: &mut [f64]) -> Result<(), DofError> {
    let dof = dof as usize;
    if dof > MAX_DOF {
        return Err(DofError::TooMany { dof });
    }
    if out.len() != dof {
        return Err(DofError::LengthMismatch {
            len: out.len(),
            dof,
        });
    }
    out.copy_from_slice(&arr[..dof]);
    Ok(())
}

fn check_len(len: usize, dof: u32) -> Result<(), DofError> {
    let dof = dof as usize;
    if dof > MAX_DOF {
        return Err(DofError::TooMany { dof });
    }
    if len != dof {
        return Err(DofError::LengthMismatch { len, dof });
    }
    Ok(())
}

fn check_dof(dof: usize) -> Result<u32, DofError> {
    if dof > MAX_DOF {
        Err(DofError::TooMany { dof })
    } else {
        Ok(dof as u32)
    }
}

/// `validate` and the flag helpers, shared by both messages.
macro_rules! dof_and_flags {
    ($msg:ty) => {
        impl $msg {
            /// `dof` is within [`MAX_DOF`].
            pub fn validate(&self) -> Result<(), DofError> {
                check_dof(self.dof as usize).map(|_| ())
            }

            /// True if all bits of `mask` are set.
            pub fn has_flags(&self, mask: u32) -> bool {
                self.flags & mask == mask
            }

            /// Set the bits of `mask`.
            pub fn set_flags(&mut self, mask: u32) {
                self.flags |= mask;
            }

            /// Clear the bits of `mask`.
            pub fn clear_flags(&mut self, mask: u32) {
                self.flags &= !mask;
            }
        }
    };
}

dof_and_flags!(StateMsg);
dof_and_flags!(CommandMsg);

/// Plant → controller: the state at tick `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::StateMsg")]
pub struct StateMsg {
    /// Tick index k (0, 1, 2, ...), set by the plant's periodic clock.
    pub seq: u64,
    /// Plant time in seconds: `seq · period`.
    pub t_plant: f64,
    /// `CLOCK_MONOTONIC` ns at which the plant published this state.
    pub t_pub_ns: u64,
    /// Number of valid joints (≤ [`MAX_DOF`]).
    pub dof: u32,
    /// [`state_flags`] bits.
    pub flags: u32,
    /// Joint positions (rad or m), first `dof` valid.
    pub q: [f64; MAX_DOF],
    /// Joint velocities, first `dof` valid.
    pub qd: [f64; MAX_DOF],
    /// Torque actually applied during the previous tick (after saturation).
    pub tau_applied: [f64; MAX_DOF],
    /// Handshake: the plant's period [ns] (see [`Handshake`]).
    pub period_ns: u64,
    /// Handshake: [`experiment_hash`] of the plant's experiment name.
    pub experiment_hash: u64,
    /// Handshake: `Model::fingerprint()` of the plant's model as loaded.
    pub model_fingerprint: u64,
    /// Handshake: the plant's [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// Always 0; keeps the layout padding-free.
    pub reserved: u32,
    /// The 6-axis force/torque sensor's reading `[F_x, F_y, F_z, M_x, M_y,
    /// M_z]` [N, N m] at this state, in the sensor frame's axes with the
    /// moment about its origin: the wrench the environment exerts on the
    /// bodies beyond the sensor (`sim::ForceSensor`). Valid with
    /// [`state_flags::WRENCH_VALID`], else zero.
    pub wrench: [f64; 6],
}

impl StateMsg {
    /// All zeros (dof 0, no flags).
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            t_plant: 0.0,
            t_pub_ns: 0,
            dof: 0,
            flags: 0,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            tau_applied: [0.0; MAX_DOF],
            period_ns: 0,
            experiment_hash: 0,
            model_fingerprint: 0,
            protocol_version: 0,
            reserved: 0,
            wrench: [0.0; 6],
        }
    }

    /// The sensor's wrench, if this state carries one
    /// ([`state_flags::WRENCH_VALID`]).
    pub fn sensor_wrench(&self) -> Option<[f64; 6]> {
        self.has_flags(state_flags::WRENCH_VALID)
            .then_some(self.wrench)
    }

    /// The handshake fields of this state.
    pub fn handshake(&self) -> Handshake {
        Handshake {
            experiment_hash: self.experiment_hash,
            period_ns: self.period_ns,
            dof: self.dof,
            model_fingerprint: self.model_fingerprint,
            protocol_version: self.protocol_version,
        }
    }

    /// Stamp the handshake fields (`dof` included).
    pub fn set_handshake(&mut self, h: &Handshake) {
        self.experiment_hash = h.experiment_hash;
        self.period_ns = h.period_ns;
        self.dof = h.dof;
        self.model_fingerprint = h.model_fingerprint;
        self.protocol_version = h.protocol_version;
    }

    /// Zeroed message with `dof` joints.
    pub fn with_dof(dof: usize) -> Result<Self, DofError> {
        let mut m = Self::zeroed();
        m.dof = check_dof(dof)?;
        Ok(m)
    }

    /// Set `dof = q.len()` and copy `q`, `qd`, `tau_applied` (all must have
    /// that length); the unused tail is zeroed.
    pub fn fill(&mut self, q: &[f64], qd: &[f64], tau_applied: &[f64]) -> Result<(), DofError> {
        let dof = check_dof(q.len())?;
        check_len(qd.len(), dof)?;
        check_len(tau_applied.len(), dof)?;
        copy_into(&mut self.q, q)?;
        copy_into(&mut self.qd, qd)?;
        copy_into(&mut self.tau_applied, tau_applied)?;
        self.dof = dof;
        Ok(())
    }

    /// Copy `q` (length must equal `dof`).
    pub fn set_q(&mut self, q: &[f64]) -> Result<(), DofError> {
        check_len(q.len(), self.dof)?;
        copy_into(&mut self.q, q)
    }

    /// Copy `qd` (length must equal `dof`).
    pub fn set_qd(&mut self, qd: &[f64]) -> Result<(), DofError> {
        check_len(qd.len(), self.dof)?;
        copy_into(&mut self.qd, qd)
    }

    /// Copy `tau_applied` (length must equal `dof`).
    pub fn set_tau_applied(&mut self, tau: &[f64]) -> Result<(), DofError> {
        check_len(tau.len(), self.dof)?;
        copy_into(&mut self.tau_applied, tau)
    }

    /// The valid joint positions.
    pub fn q(&self) -> &[f64] {
        active(&self.q, self.dof)
    }

    /// The valid joint velocities.
    pub fn qd(&self) -> &[f64] {
        active(&self.qd, self.dof)
    }

    /// The valid applied torques.
    pub fn tau_applied(&self) -> &[f64] {
        active(&self.tau_applied, self.dof)
    }

    /// Last state of the run ([`state_flags::FINAL`]).
    pub fn is_final(&self) -> bool {
        self.has_flags(state_flags::FINAL)
    }
}

impl Default for StateMsg {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// FNV-1a (64 bit) of an experiment name, as carried in
/// [`StateMsg::experiment_hash`].
pub fn experiment_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The identity of a plant, carried in every [`StateMsg`]: which experiment
/// it runs, at which rate, with how many joints and which model. A
/// controller computes the values it expects from its own copy of the
/// experiment (the *plant's* model as the experiment defines it, payload
/// included — not the controller's own model, which an experiment may make
/// deliberately different) and refuses a plant that differs.
///
/// Comparing two handshakes is a few integer compares: the controller does
/// it for every state, so a plant restarted with another experiment file
/// mid-run is refused too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Handshake {
    /// [`experiment_hash`] of the experiment name.
    pub experiment_hash: u64,
    /// Plant period [ns].
    pub period_ns: u64,
    /// Joints.
    pub dof: u32,
    /// `Model::fingerprint()` of the plant's model.
    pub model_fingerprint: u64,
    /// [`PROTOCOL_VERSION`] of the side it describes.
    pub protocol_version: u32,
}

impl Handshake {
    /// Names of the fields in which `self` and `other` differ.
    pub fn differences(&self, other: &Self) -> Vec<&'static str> {
        let mut d = Vec::new();
        if self.protocol_version != other.protocol_version {
            d.push("protocol version");
        }
        if self.experiment_hash != other.experiment_hash {
            d.push("experiment");
        }
        if self.period_ns != other.period_ns {
            d.push("rate");
        }
        if self.dof != other.dof {
            d.push("dof");
        }
        if self.model_fingerprint != other.model_fingerprint {
            d.push("model fingerprint");
        }
        d
    }

    /// `protocol version 2, experiment #…, 1000 Hz (period 1000000 ns), 7 DOF, model fingerprint …`.
    pub fn describe(&self) -> String {
        let hz = if self.period_ns > 0 {
            format!("{} Hz", 1e9 / self.period_ns as f64)
        } else {
            "no rate".into()
        };
        format!(
            "protocol version {}, experiment #{:016x}, {hz} (period {} ns), {} DOF, model fingerprint {:016x}",
            self.protocol_version,
            self.experiment_hash,
            self.period_ns,
            self.dof,
            self.model_fingerprint
        )
    }
}

/// Why a plant refuses a command: the controller speaks another
/// [`PROTOCOL_VERSION`] or answers with another number of joints.
/// Checking is two integer compares ([`Refusal::of`]): the plant does it
/// for every command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// The command's [`CommandMsg::protocol_version`].
    pub controller_version: u32,
    /// The command's `dof`.
    pub controller_dof: u32,
    /// The plant's [`PROTOCOL_VERSION`].
    pub plant_version: u32,
    /// The plant's DOF.
    pub plant_dof: u32,
}

impl Refusal {
    /// `Some` if a plant with `plant_dof` joints speaking this build's
    /// [`PROTOCOL_VERSION`] must refuse `cmd`. Real-time safe.
    #[inline]
    pub fn of(cmd: &CommandMsg, plant_dof: u32) -> Option<Self> {
        (cmd.protocol_version != PROTOCOL_VERSION || cmd.dof != plant_dof).then_some(Self {
            controller_version: cmd.protocol_version,
            controller_dof: cmd.dof,
            plant_version: PROTOCOL_VERSION,
            plant_dof,
        })
    }
}

/// What an incoming command is to a plant at state `seq` with `plant_dof`
/// joints: the one check of incoming commands. The plant's command port
/// ([`CommandSubscriber`](super::CommandSubscriber)) and its safety
/// supervisor both decide with it, so they cannot disagree. A refused
/// command is inert: none of its fields, flags included (STOP), is obeyed.
/// Real-time safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandCheck {
    /// Passes the handshake and answers state `seq`.
    Fresh,
    /// Passes the handshake and answers another state.
    Stale,
    /// Fails the handshake ([`Refusal`]).
    Refused(Refusal),
}

impl CommandCheck {
    #[inline]
    pub fn of(cmd: &CommandMsg, seq: u64, plant_dof: u32) -> Self {
        match Refusal::of(cmd, plant_dof) {
            Some(r) => Self::Refused(r),
            None if cmd.answers_seq == seq => Self::Fresh,
            None => Self::Stale,
        }
    }
}

impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.controller_version != self.plant_version {
            write!(
                f,
                "the controller speaks torqueloop protocol version {}, the plant version {}",
                self.controller_version, self.plant_version
            )?;
            if self.controller_dof != self.plant_dof {
                f.write_str("; ")?;
            }
        }
        if self.controller_dof != self.plant_dof {
            write!(
                f,
                "the controller answers for {} DOF, the plant has {}",
                self.controller_dof, self.plant_dof
            )?;
        }
        Ok(())
    }
}

/// Controller → plant: the command answering state `answers_seq`.
///
/// `tau` is always meaningful (the torque to apply); `q_d`/`qd_d` carry the
/// joint-space reference the controller tracked (for logging and for plants
/// with their own inner loop); `x_d`/`quat_d` the Cartesian target when
/// `has_cartesian != 0`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::CommandMsg")]
pub struct CommandMsg {
    /// `seq` of the [`StateMsg`] this command answers.
    pub answers_seq: u64,
    /// `CLOCK_MONOTONIC` ns at which the controller received that state.
    pub t_state_received_ns: u64,
    /// `CLOCK_MONOTONIC` ns at which the controller published this command.
    pub t_sent_ns: u64,
    /// Number of valid joints (≤ [`MAX_DOF`]).
    pub dof: u32,
    /// [`command_flags`] bits.
    pub flags: u32,
    /// Joint torques to apply, first `dof` valid.
    pub tau: [f64; MAX_DOF],
    /// Desired joint positions, first `dof` valid.
    pub q_d: [f64; MAX_DOF],
    /// Desired joint velocities, first `dof` valid.
    pub qd_d: [f64; MAX_DOF],
    /// Desired end-effector position (m), valid if `has_cartesian != 0`.
    pub x_d: [f64; 3],
    /// Desired end-effector orientation, unit quaternion (x, y, z, w).
    pub quat_d: [f64; 4],
    /// Non-zero if `x_d`/`quat_d` are set.
    pub has_cartesian: u32,
    /// The [`PROTOCOL_VERSION`] the controller speaks: it echoes the
    /// state's [`StateMsg::protocol_version`] (until version 2 an always-0
    /// `reserved` field that made the layout padding-free, size 384 = 48 · 8).
    pub protocol_version: u32,
}

impl CommandMsg {
    /// All zeros (dof 0, no flags, no Cartesian target).
    pub const fn zeroed() -> Self {
        Self {
            answers_seq: 0,
            t_state_received_ns: 0,
            t_sent_ns: 0,
            dof: 0,
            flags: 0,
            tau: [0.0; MAX_DOF],
            q_d: [0.0; MAX_DOF],
            qd_d: [0.0; MAX_DOF],
            x_d: [0.0; 3],
            quat_d: [0.0; 4],
            has_cartesian: 0,
            protocol_version: 0,
        }
    }

    /// Zeroed command with `dof` joints.
    pub fn with_dof(dof: usize) -> Result<Self, DofError> {
        let mut m = Self::zeroed();
        m.dof = check_dof(dof)?;
        Ok(m)
    }

    /// Zeroed command answering `state`: `answers_seq = state.seq`, same
    /// `dof`, `t_state_received_ns = received_ns`, this build's
    /// [`PROTOCOL_VERSION`].
    pub fn answering(state: &StateMsg, received_ns: u64) -> Self {
        let mut m = Self::zeroed();
        m.protocol_version = PROTOCOL_VERSION;
        m.answers_seq = state.seq;
        m.dof = state.dof.min(MAX_DOF as u32);
        m.t_state_received_ns = received_ns;
        m
    }

    /// Copy `tau` (length must equal `dof`).
    pub fn set_tau(&mut self, tau: &[f64]) -> Result<(), DofError> {
        check_len(tau.len(), self.dof)?;
        copy_into(&mut self.tau, tau)
    }

    /// Copy `q_d` (length must equal `dof`).
    pub fn set_q_d(&mut self, q_d: &[f64]) -> Result<(), DofError> {
        check_len(q_d.len(), self.dof)?;
        copy_into(&mut self.q_d, q_d)
    }

    /// Copy `qd_d` (length must equal `dof`).
    pub fn set_qd_d(&mut self, qd_d: &[f64]) -> Result<(), DofError> {
        check_len(qd_d.len(), self.dof)?;
        copy_into(&mut self.qd_d, qd_d)
    }

    /// Set the Cartesian target (position, quaternion x, y, z, w).
    pub fn set_cartesian(&mut self, x_d: [f64; 3], quat_d: [f64; 4]) {
        self.x_d = x_d;
        self.quat_d = quat_d;
        self.has_cartesian = 1;
    }

    /// The Cartesian target, if set.
    pub fn cartesian(&self) -> Option<([f64; 3], [f64; 4])> {
        (self.has_cartesian != 0).then_some((self.x_d, self.quat_d))
    }

    /// The valid torques.
    pub fn tau(&self) -> &[f64] {
        active(&self.tau, self.dof)
    }

    /// The valid desired positions.
    pub fn q_d(&self) -> &[f64] {
        active(&self.q_d, self.dof)
    }

    /// The valid desired velocities.
    pub fn qd_d(&self) -> &[f64] {
        active(&self.qd_d, self.dof)
    }
}

impl Default for CommandMsg {
    fn default() -> Self {
        Self::zeroed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn layout_is_fixed_and_padding_free() {
        assert_eq!(
            size_of::<StateMsg>(),
            32 + 3 * 8 * MAX_DOF + 3 * 8 + 8 + 6 * 8
        );
        assert_eq!(size_of::<StateMsg>(), 400);
        assert_eq!(align_of::<StateMsg>(), 8);
        assert_eq!(offset_of!(StateMsg, seq), 0);
        assert_eq!(offset_of!(StateMsg, t_plant), 8);
        assert_eq!(offset_of!(StateMsg, t_pub_ns), 16);
        assert_eq!(offset_of!(StateMsg, dof), 24);
        assert_eq!(offset_of!(StateMsg, flags), 28);
        assert_eq!(offset_of!(StateMsg, q), 32);
        assert_eq!(offset_of!(StateMsg, qd), 32 + 96);
        assert_eq!(offset_of!(StateMsg, tau_applied), 32 + 192);
        assert_eq!(offset_of!(StateMsg, period_ns), 320);
        assert_eq!(offset_of!(StateMsg, experiment_hash), 328);
        assert_eq!(offset_of!(StateMsg, model_fingerprint), 336);
        assert_eq!(offset_of!(StateMsg, protocol_version), 344);
        assert_eq!(offset_of!(StateMsg, reserved), 348);
        assert_eq!(offset_of!(StateMsg, wrench), 352);

        assert_eq!(size_of::<CommandMsg>(), 384);
        assert_eq!(align_of::<CommandMsg>(), 8);
        assert_eq!(offset_of!(CommandMsg, answers_seq), 0);
        assert_eq!(offset_of!(CommandMsg, t_state_received_ns), 8);
        assert_eq!(offset_of!(CommandMsg, t_sent_ns), 16);
        assert_eq!(offset_of!(CommandMsg, dof), 24);
        assert_eq!(offset_of!(CommandMsg, flags), 28);
        assert_eq!(offset_of!(CommandMsg, tau), 32);
        assert_eq!(offset_of!(CommandMsg, q_d), 128);
        assert_eq!(offset_of!(CommandMsg, qd_d), 224);
        assert_eq!(offset_of!(CommandMsg, x_d), 320);
        assert_eq!(offset_of!(CommandMsg, quat_d), 344);
        assert_eq!(offset_of!(CommandMsg, has_cartesian), 376);
        assert_eq!(offset_of!(CommandMsg, protocol_version), 380);
    }

    #[test]
    fn type_names_are_explicit() {
        use iceoryx2::prelude::ZeroCopySend as _;
        // SAFETY: type_name is only unsafe to implement, not to call.
        unsafe {
            assert_eq!(StateMsg::type_name(), "torqueloop::StateMsg");
            assert_eq!(CommandMsg::type_name(), "torqueloop::CommandMsg");
        }
    }

    #[test]
    fn handshake_round_trips_and_names_differences() {
        let h = Handshake {
            experiment_hash: experiment_hash("a"),
            period_ns: 1_000_000,
            dof: 7,
            model_fingerprint: 42,
            protocol_version: PROTOCOL_VERSION,
        };
        let mut s = StateMsg::zeroed();
        s.set_handshake(&h);
        assert_eq!(s.handshake(), h);
        assert_eq!(s.dof, 7);
        assert!(h.differences(&h).is_empty());
        let other = Handshake {
            experiment_hash: experiment_hash("b"),
            period_ns: 2_000_000,
            ..h
        };
        assert_eq!(h.differences(&other), ["experiment", "rate"]);
        let old = Handshake {
            protocol_version: 1,
            ..h
        };
        assert_eq!(h.differences(&old), ["protocol version"]);
        assert!(old.describe().starts_with("protocol version 1, "));
        assert!(h.describe().contains("1000 Hz"), "{}", h.describe());
        assert!(h.describe().contains("7 DOF"));
        assert_ne!(experiment_hash("a"), experiment_hash("b"));
    }

    #[test]
    fn the_plant_refuses_another_version_or_dof_naming_both_sides() {
        let s = StateMsg::with_dof(7).unwrap();
        let mut c = CommandMsg::answering(&s, 0);
        assert_eq!(Refusal::of(&c, 7), None);
        c.protocol_version = 1;
        let r = Refusal::of(&c, 7).expect("old version refused");
        assert_eq!(
            r.to_string(),
            format!(
                "the controller speaks torqueloop protocol version 1, the plant version {PROTOCOL_VERSION}"
            )
        );
        c.protocol_version = PROTOCOL_VERSION;
        let r = Refusal::of(&c, 6).expect("wrong dof refused");
        assert_eq!(
            r.to_string(),
            "the controller answers for 7 DOF, the plant has 6"
        );
        c.protocol_version = 9;
        let both = Refusal::of(&c, 6).unwrap().to_string();
        assert!(
            both.contains("version 9") && both.contains("7 DOF"),
            "{both}"
        );
    }

    #[test]
    fn flags_are_distinct_bits() {
        assert_eq!(state_flags::ALL.count_ones(), 4);
        assert_eq!(command_flags::ALL.count_ones(), 6);
        let mut s = StateMsg::zeroed();
        assert!(!s.is_final());
        s.set_flags(state_flags::FINAL | state_flags::SATURATED);
        assert!(s.is_final() && s.has_flags(state_flags::SATURATED));
        s.clear_flags(state_flags::FINAL);
        assert!(!s.is_final());
        let mut c = CommandMsg::default();
        c.set_flags(command_flags::IK_FAILED);
        assert!(c.has_flags(command_flags::IK_FAILED));
        assert!(!c.has_flags(command_flags::SINGULAR));
    }

    #[test]
    fn slice_helpers_check_dof() {
        let mut s = StateMsg::zeroed();
        s.fill(&[1.0, 2.0], &[3.0, 4.0], &[5.0, 6.0]).unwrap();
        assert_eq!(s.dof, 2);
        assert_eq!(s.q(), &[1.0, 2.0]);
        assert_eq!(s.qd(), &[3.0, 4.0]);
        assert_eq!(s.tau_applied(), &[5.0, 6.0]);
        assert!(s.q[2..].iter().all(|&v| v == 0.0));
        assert_eq!(
            s.set_q(&[1.0]),
            Err(DofError::LengthMismatch { len: 1, dof: 2 })
        );
        assert_eq!(
            s.fill(&[0.0; 13], &[0.0; 13], &[0.0; 13]),
            Err(DofError::TooMany { dof: 13 })
        );
        assert_eq!(
            s.fill(&[0.0; 3], &[0.0; 2], &[0.0; 3]),
            Err(DofError::LengthMismatch { len: 2, dof: 3 })
        );
        let mut out = [0.0; 2];
        copy_out(&s.q, s.dof, &mut out).unwrap();
        assert_eq!(out, [1.0, 2.0]);
        assert!(copy_out(&s.q, s.dof, &mut [0.0; 3]).is_err());

        // A malformed dof from shared memory never panics.
        s.dof = 1000;
        assert_eq!(s.q().len(), MAX_DOF);
        assert!(s.validate().is_err());

        let mut c = CommandMsg::answering(&StateMsg::with_dof(6).unwrap(), 7);
        assert_eq!(c.dof, 6);
        assert_eq!(c.t_state_received_ns, 7);
        c.set_tau(&[1.0; 6]).unwrap();
        c.set_q_d(&[2.0; 6]).unwrap();
        c.set_qd_d(&[3.0; 6]).unwrap();
        assert!(c.set_tau(&[1.0; 5]).is_err());
        assert_eq!(c.tau(), &[1.0; 6]);
        assert_eq!(c.q_d(), &[2.0; 6]);
        assert_eq!(c.qd_d(), &[3.0; 6]);
        assert!(c.cartesian().is_none());
        c.set_cartesian([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(c.cartesian(), Some(([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])));
        assert!(CommandMsg::with_dof(13).is_err());
    }
}
