//! The vocabulary of the log's `/events` topic: one name per kind of
//! event, written by the recorder ([`crate::process::recorder`]) into
//! [`Event::kind`](super::ros::Event::kind) and matched by `analyze`
//! ([`crate::analysis`]). The names are part of the file format
//! (docs/LOGGING.md): renaming one breaks the reading of older logs.
//!
//! A log may also hold kinds outside this list: a loop process can send
//! an event of its own name in a report (`report_kind::EVENT`), and a
//! newer torqueloop may add kinds. [`EventKind::parse`] returns `None` for
//! them; readers show them as they are.

use std::fmt;

/// What an event of the log says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// `start`: the plant's first state (tick 0).
    Start,
    /// `end`: the plant's final state; its absence means the run was cut
    /// short.
    End,
    /// `drop`: records missing before this one (a gap in the sequence
    /// numbers of the plant's or the controller's telemetry).
    Drop,
    /// `safe_mode_enter`: the plant entered safe mode; the detail names the
    /// reason and the reaction.
    SafeModeEnter,
    /// `safe_mode_exit`: control resumed after a safe-mode episode.
    SafeModeExit,
    /// `controller_dead`: dead-node detection found the controller's
    /// process dead.
    ControllerDead,
    /// `command_rejected`: a command held a NaN or a torque beyond twice the
    /// effort limit (once per safe-mode episode).
    CommandRejected,
    /// `command_refused`: a command failed the handshake (another protocol
    /// version or DOF) and nothing of it was obeyed (once per run of
    /// consecutive ticks with refusals; the plant's summary counts them
    /// all).
    CommandRefused,
    /// `reattach`: a new controller process attached.
    Reattach,
    /// `incomplete`: the recording ended without the final state.
    Incomplete,
    /// `bad_report`: a report of a loop process could not be decoded.
    BadReport,
    /// `unknown_report`: a report of a kind this recorder does not know.
    UnknownReport,
    /// `foreign_telemetry`: batches or reports on the run's log services
    /// that the recorder refused (not the run's nonce, or implausible):
    /// another process publishes there. The detail has the counts.
    ForeignTelemetry,
}

impl EventKind {
    /// Every kind, in the order of the list above.
    pub const ALL: [EventKind; 13] = [
        EventKind::Start,
        EventKind::End,
        EventKind::Drop,
        EventKind::SafeModeEnter,
        EventKind::SafeModeExit,
        EventKind::ControllerDead,
        EventKind::CommandRejected,
        EventKind::CommandRefused,
        EventKind::Reattach,
        EventKind::Incomplete,
        EventKind::BadReport,
        EventKind::UnknownReport,
        EventKind::ForeignTelemetry,
    ];

    /// The name written into the log.
    pub const fn as_str(self) -> &'static str {
        match self {
            EventKind::Start => "start",
            EventKind::End => "end",
            EventKind::Drop => "drop",
            EventKind::SafeModeEnter => "safe_mode_enter",
            EventKind::SafeModeExit => "safe_mode_exit",
            EventKind::ControllerDead => "controller_dead",
            EventKind::CommandRejected => "command_rejected",
            EventKind::CommandRefused => "command_refused",
            EventKind::Reattach => "reattach",
            EventKind::Incomplete => "incomplete",
            EventKind::BadReport => "bad_report",
            EventKind::UnknownReport => "unknown_report",
            EventKind::ForeignTelemetry => "foreign_telemetry",
        }
    }

    /// The kind named `name` in a log; `None` for a name outside the
    /// vocabulary (see the module documentation).
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == name)
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are the file format: this list is docs/LOGGING.md's.
    #[test]
    fn names_are_the_file_format() {
        let names: Vec<&str> = EventKind::ALL.iter().map(|k| k.as_str()).collect();
        assert_eq!(
            names,
            [
                "start",
                "end",
                "drop",
                "safe_mode_enter",
                "safe_mode_exit",
                "controller_dead",
                "command_rejected",
                "command_refused",
                "reattach",
                "incomplete",
                "bad_report",
                "unknown_report",
                "foreign_telemetry",
            ]
        );
    }

    #[test]
    fn parse_inverts_as_str_and_rejects_other_names() {
        for k in EventKind::ALL {
            assert_eq!(EventKind::parse(k.as_str()), Some(k));
            assert_eq!(k.to_string(), k.as_str());
        }
        for other in ["", "Drop", "safe_mode", "end ", "my_plugin_event"] {
            assert_eq!(EventKind::parse(other), None, "{other:?}");
        }
    }
}
