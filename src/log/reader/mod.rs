//! Streaming reader of torqueloop MCAP logs, and fast views of their CDR
//! messages.
//!
//! * [`read_file`] / [`read_stream`] / [`read_bytes`] walk a log from start
//!   to end with `mcap`'s sans-io [`LinearReader`] and hand every schema,
//!   channel, message, metadata and attachment record to a [`LogVisitor`].
//!   Memory is bounded by the largest chunk (the recorder closes chunks at
//!   4 MiB or 100 ms), never by the file.
//! * A file without a summary (a killed recorder) or cut in the middle of a
//!   chunk is not an error: reading stops after the last complete chunk and
//!   [`ReadReport::note`] says why ("truncated after N messages: …").
//!   Only whole chunks are ever handed on: the outer reader yields a chunk
//!   once all its bytes are in, an inner reader decompresses it (and, by
//!   default, checks its CRC before yielding any of its records).
//! * A file that does not start with the MCAP magic is
//!   [`ReadError::NotMcap`].
//! * [`read_file`] with [`ReadOptions::threaded`] reads and decompresses on
//!   a second thread while the visitor runs on the caller's.
//!
//! The CDR views ([`decode_joint_state`], [`decode_pose`],
//! [`decode_plant_timing`], [`decode_controller_timing`],
//! [`decode_controller_status`]) decode the fixed ROS 2 layouts of
//! [`crate::log::ros`] into reused buffers without allocating; they accept
//! both CDR byte orders like the `cdr` crate and agree with
//! [`crate::log::ros::decode`] on every message the writer produces.
//!
//! Nothing here panics on any input ([`fuzz_one`] is the entry point for
//! fuzzing): every length is checked, every error is a value.
//!
//! One file per part: [`visitor`] (the API's types), [`read`] (the entry
//! points), [`chunks`] (bytes → records, the framing workaround),
//! [`threaded`], [`dispatch`] (records → visitor calls) and [`cdr`] (the
//! CDR views).

pub mod cdr;
mod chunks;
mod dispatch;
pub mod read;
mod threaded;
pub mod visitor;

pub use cdr::*;
pub use read::{fuzz_one, read_bytes, read_file, read_stream};
pub use visitor::{ChannelInfo, LogVisitor, MessageRef, ReadError, ReadOptions, ReadReport};
