//! [`ReportMsg`]: what the loops send to the recorder after a run
//! (histograms, real-time settings, summaries, events).

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::ipc::messages::Peer;

/// Bytes of payload in a [`ReportMsg`].
pub const REPORT_DATA_LEN: usize = 16_384;
/// Bytes of name in a [`ReportMsg`].
pub const REPORT_NAME_LEN: usize = 64;
/// Report messages a subscriber can hold.
pub(in crate::ipc) const REPORT_BUFFER: usize = 32;

/// Kinds of [`ReportMsg`].
pub mod report_kind {
    /// `name` = metric, `data` = HdrHistogram V2 encoding.
    pub const HISTOGRAM: u32 = 1;
    /// `data` = JSON of the process's real-time settings report.
    pub const RT_SETTINGS: u32 = 2;
    /// `data` = JSON of the end-of-run summary of the process.
    pub const SUMMARY: u32 = 3;
    /// `data` = UTF-8 text of an event (`name` = event kind).
    pub const EVENT: u32 = 4;
}

/// A report of a loop process (sent outside the loop).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("torqueloop::ReportMsg")]
pub struct ReportMsg {
    /// Epoch of the sending pipe (set by the forwarder).
    pub epoch: u64,
    /// The run's [`Nonce`](crate::ipc::Nonce) (set by the forwarder;
    /// checked by the recorder).
    pub nonce: [u64; 2],
    /// [`Peer`] as u32.
    pub source: u32,
    /// [`report_kind`].
    pub kind: u32,
    pub name_len: u32,
    pub data_len: u32,
    pub name: [u8; REPORT_NAME_LEN],
    pub data: [u8; REPORT_DATA_LEN],
}

impl Default for ReportMsg {
    fn default() -> Self {
        Self {
            epoch: 0,
            nonce: [0; 2],
            source: 0,
            kind: 0,
            name_len: 0,
            data_len: 0,
            name: [0; REPORT_NAME_LEN],
            data: [0; REPORT_DATA_LEN],
        }
    }
}

/// A report did not fit in a [`ReportMsg`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("report {name:?} has {len} bytes, more than the {max} a report message holds")]
pub struct ReportTooLarge {
    pub name: String,
    pub len: usize,
    pub max: usize,
}

impl ReportMsg {
    /// A report of `kind` from `source`; `name` is cut to
    /// [`REPORT_NAME_LEN`] bytes (on a char boundary), `data` must fit.
    pub fn new(source: Peer, kind: u32, name: &str, data: &[u8]) -> Result<Self, ReportTooLarge> {
        if data.len() > REPORT_DATA_LEN {
            return Err(ReportTooLarge {
                name: name.to_string(),
                len: data.len(),
                max: REPORT_DATA_LEN,
            });
        }
        let mut m = Self {
            source: source as u32,
            kind,
            ..Self::default()
        };
        let mut cut = name.len().min(REPORT_NAME_LEN);
        while !name.is_char_boundary(cut) {
            cut -= 1;
        }
        m.name[..cut].copy_from_slice(&name.as_bytes()[..cut]);
        m.name_len = cut as u32;
        m.data[..data.len()].copy_from_slice(data);
        m.data_len = data.len() as u32;
        Ok(m)
    }

    pub fn source(&self) -> Option<Peer> {
        Peer::from_u32(self.source)
    }

    /// The name (lossy UTF-8).
    pub fn name(&self) -> String {
        let n = (self.name_len as usize).min(REPORT_NAME_LEN);
        String::from_utf8_lossy(&self.name[..n]).into_owned()
    }

    /// The payload bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..(self.data_len as usize).min(REPORT_DATA_LEN)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_names_are_cut_on_char_boundaries_and_data_must_fit() {
        let long = "é".repeat(40); // 80 bytes
        let m = ReportMsg::new(Peer::Controller, report_kind::EVENT, &long, b"").unwrap();
        assert_eq!(m.name(), "é".repeat(32));
        assert!(ReportMsg::new(Peer::Plant, 0, "x", &vec![0; REPORT_DATA_LEN + 1]).is_err());
    }
}
