//! The entry points: [`read_file`], [`read_bytes`], [`read_stream`] and
//! [`fuzz_one`].

use std::collections::HashMap;
use std::io::{BufReader, Read};
use std::path::Path;

use super::cdr::*;
use super::chunks::produce;
use super::dispatch::Dispatcher;
use super::threaded::read_threaded;
use super::visitor::*;

/// Reads the log at `path` (see the module docs).
pub fn read_file<V: LogVisitor>(
    path: &Path,
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    // only a regular file: a FIFO would block the reader forever
    let file = crate::model::open_regular(path).map_err(|source| ReadError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let input = BufReader::with_capacity(1 << 20, file);
    let r = if opts.threaded {
        read_threaded(input, visitor, opts)
    } else {
        read_stream(input, visitor, opts)
    };
    r.map_err(|e| match e {
        ReadError::Io { source, .. } => ReadError::Io {
            path: path.display().to_string(),
            source,
        },
        e => e,
    })
}

/// Reads a log from `bytes` on the calling thread.
pub fn read_bytes<V: LogVisitor>(
    bytes: &[u8],
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    read_stream(bytes, visitor, opts)
}

/// Reads a log from any byte source on the calling thread.
pub fn read_stream<R: Read, V: LogVisitor>(
    input: R,
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    let mut sink = Dispatcher::new(visitor);
    let mut report = produce(input, &mut sink, opts)?;
    report.stopped_early = sink.visitor.done() && report.note.is_none() && !report.finalized;
    Ok(report)
}

/// Everything the fuzzer exercises on one input: the reader and the CDR
/// views of every torqueloop topic. Returns the number of messages read.
/// Never panics.
pub fn fuzz_one(bytes: &[u8]) -> u64 {
    struct All {
        topics: HashMap<u16, String>,
        js: JointStateBuf,
        n: u64,
    }
    impl LogVisitor for All {
        fn channel(&mut self, c: &ChannelInfo) {
            self.topics.insert(c.id, c.topic.clone());
        }
        fn message(&mut self, m: &MessageRef<'_>) {
            self.n += 1;
            let _ = decode_joint_state(m.data, &mut self.js, true);
            let _ = decode_pose(m.data);
            let _ = decode_plant_timing(m.data);
            let _ = decode_controller_timing(m.data);
            let _ = decode_controller_status(m.data);
            let _ = decode_event(m.data);
            if let Ok(h) = decode_histogram(m.data)
                && hdr_v2_is_safe(&h.hdr_v2)
            {
                let _ = crate::rt::hist::decode_v2(&h.hdr_v2);
            }
        }
    }
    let mut v = All {
        topics: HashMap::new(),
        js: JointStateBuf::default(),
        n: 0,
    };
    let opts = ReadOptions {
        record_length_limit: 1 << 20,
        ..ReadOptions::default()
    };
    let _ = read_bytes(bytes, &mut v, &opts);
    v.n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_not_mcap_and_random_bytes_never_panic() {
        struct Count(u64);
        impl LogVisitor for Count {
            fn message(&mut self, _: &MessageRef<'_>) {
                self.0 += 1;
            }
        }
        let opts = ReadOptions::default();
        for bad in [&b""[..], b"\x89MCAP", b"hello world, not an mcap"] {
            let e = read_bytes(bad, &mut Count(0), &opts).unwrap_err();
            assert!(matches!(e, ReadError::NotMcap(_)), "{e}");
        }
        let mut seed = 1u64;
        for len in [9usize, 20, 64, 300, 4096] {
            let mut v = b"\x89MCAP0\r\n".to_vec();
            for _ in 0..len {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                v.push((seed >> 33) as u8);
            }
            let r = read_bytes(&v, &mut Count(0), &opts).unwrap();
            assert!(r.note.is_some());
            fuzz_one(&v);
        }
    }
}
