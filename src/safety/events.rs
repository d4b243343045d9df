//! Bits of a plant tick's `events` word (`PlantRecord::events` in the
//! telemetry, `/timing/plant` in the log): what the plant's safety logic
//! did in that tick. Bits 8–15 hold the [`SafeReason`](super::SafeReason)
//! code of the current safe-mode episode (0 outside safe mode).

/// The plant entered safe mode in this tick.
pub const SAFE_ENTER: u32 = 1 << 0;
/// The plant left safe mode in this tick (control resumed).
pub const SAFE_EXIT: u32 = 1 << 1;
/// Dead-node detection found the controller's process dead.
pub const CONTROLLER_DEAD: u32 = 1 << 2;
/// The fresh command held a NaN or infinity (rejected).
pub const REJECTED_NON_FINITE: u32 = 1 << 3;
/// The fresh command's torque was far beyond the effort limits (rejected).
pub const REJECTED_OUT_OF_RANGE: u32 = 1 << 4;
/// A joint moved faster than its velocity limit.
pub const VELOCITY_LIMIT: u32 = 1 << 5;
/// A command that failed the handshake (another protocol version or DOF)
/// arrived since the last tick and was refused: nothing of it was obeyed
/// (set by the plant loop, which reads the commands).
pub const REFUSED_COMMAND: u32 = 1 << 6;
/// Shift of the safe-mode reason code.
pub const REASON_SHIFT: u32 = 8;
/// Mask of the safe-mode reason code (after shifting).
pub const REASON_MASK: u32 = 0xff;

/// The reason code in `events` (0 = not in safe mode).
pub fn reason_code(events: u32) -> u32 {
    (events >> REASON_SHIFT) & REASON_MASK
}

/// Why the plant rejected a tick's fresh command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// [`REJECTED_NON_FINITE`].
    NonFinite,
    /// [`REJECTED_OUT_OF_RANGE`].
    OutOfRange,
}

impl Rejection {
    /// What the command held: `a NaN or infinite torque`, `a torque beyond
    /// twice the effort limit`.
    pub fn describe(self) -> &'static str {
        match self {
            Rejection::NonFinite => "a NaN or infinite torque",
            Rejection::OutOfRange => "a torque beyond twice the effort limit",
        }
    }
}

/// What the safety logic did in one tick, decoded from its `events` word
/// (see [`decode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickEvents {
    /// [`SAFE_ENTER`]
    pub entered: bool,
    /// [`SAFE_EXIT`]
    pub exited: bool,
    /// [`CONTROLLER_DEAD`]
    pub controller_dead: bool,
    /// [`REJECTED_NON_FINITE`] or [`REJECTED_OUT_OF_RANGE`].
    pub rejected: Option<Rejection>,
    /// [`VELOCITY_LIMIT`]
    pub velocity_limit: bool,
    /// [`REFUSED_COMMAND`]
    pub refused: bool,
    /// The [`SafeReason`](super::SafeReason) code of the current safe-mode
    /// episode (0 outside safe mode; see [`reason`](Self::reason)).
    pub reason_code: u32,
}

/// The events of one tick, from its `events` word: the one place that
/// reads the bits (the recorder turns them into log events with it).
pub fn decode(events: u32) -> TickEvents {
    let rejected = if events & REJECTED_NON_FINITE != 0 {
        Some(Rejection::NonFinite)
    } else if events & REJECTED_OUT_OF_RANGE != 0 {
        Some(Rejection::OutOfRange)
    } else {
        None
    };
    TickEvents {
        entered: events & SAFE_ENTER != 0,
        exited: events & SAFE_EXIT != 0,
        controller_dead: events & CONTROLLER_DEAD != 0,
        rejected,
        velocity_limit: events & VELOCITY_LIMIT != 0,
        refused: events & REFUSED_COMMAND != 0,
        reason_code: reason_code(events),
    }
}

/// What a [`REFUSED_COMMAND`] event means, for people.
pub const REFUSED_COMMAND_DETAIL: &str = "a command failed the handshake (another protocol \
     version or DOF): refused, none of its fields (torque, sequence number, flags, STOP \
     included) obeyed";

/// What a [`CONTROLLER_DEAD`] event means, for people.
pub const CONTROLLER_DEAD_DETAIL: &str = "iceoryx2 dead-node detection: the controller's process \
     died; its resources were removed so that a new controller can attach";

impl TickEvents {
    /// The reason of the current safe-mode episode (`None` outside safe
    /// mode or for an unknown code).
    pub fn reason(&self) -> Option<super::SafeReason> {
        super::SafeReason::from_code(self.reason_code)
    }

    /// The reason of the current safe-mode episode for people, with the
    /// plant's `watchdog_ticks`: `reason watchdog: 20 consecutive ticks
    /// without a command answering the previous state`, `reason
    /// non_finite: …`, or `reason code 9` for a code this build does not
    /// know.
    pub fn describe_reason(&self, watchdog_ticks: u32) -> String {
        use super::SafeReason;
        match self.reason() {
            None => format!("reason code {}", self.reason_code),
            Some(r) => {
                let what = match r {
                    SafeReason::Watchdog => format!(
                        "{watchdog_ticks} consecutive ticks without a command answering the \
                         previous state"
                    ),
                    r => r.describe().to_string(),
                };
                format!("reason {}: {what}", r.name())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::SafeReason;

    #[test]
    fn decode_reads_every_bit_and_the_reason() {
        let none = decode(0);
        assert_eq!(
            none,
            TickEvents {
                entered: false,
                exited: false,
                controller_dead: false,
                rejected: None,
                velocity_limit: false,
                refused: false,
                reason_code: 0,
            }
        );
        assert!(decode(REFUSED_COMMAND).refused);
        assert_eq!(none.reason(), None);
        let ev = decode(
            SAFE_ENTER
                | CONTROLLER_DEAD
                | VELOCITY_LIMIT
                | SafeReason::ControllerDead.code() << REASON_SHIFT,
        );
        assert!(ev.entered && !ev.exited && ev.controller_dead && ev.velocity_limit);
        assert_eq!(ev.reason(), Some(SafeReason::ControllerDead));
        assert!(
            ev.describe_reason(3)
                .starts_with("reason controller_dead: the controller's process died")
        );
        assert!(decode(SAFE_EXIT).exited);
        assert_eq!(
            decode(REJECTED_OUT_OF_RANGE).rejected,
            Some(Rejection::OutOfRange)
        );
        // non-finite is named first (the plant never sets both)
        assert_eq!(
            decode(REJECTED_NON_FINITE | REJECTED_OUT_OF_RANGE).rejected,
            Some(Rejection::NonFinite)
        );
        let wd = decode(SafeReason::Watchdog.code() << REASON_SHIFT);
        assert_eq!(
            wd.describe_reason(20),
            "reason watchdog: 20 consecutive ticks without a command answering the previous \
             state"
        );
        assert_eq!(
            decode(9 << REASON_SHIFT).describe_reason(3),
            "reason code 9"
        );
    }
}
