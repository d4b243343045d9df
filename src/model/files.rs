//! Reading input files that may be hostile: only regular files are opened
//! (a FIFO or `/dev/stdin` would block the reader forever), description
//! files only up to [`MAX_FILE_BYTES`] (a 50 MB file, or `/dev/zero`, must
//! fail at once instead of filling memory), and text that is not UTF-8 is
//! refused with the line and byte offset of its first invalid byte.

use std::fs::{File, Metadata, OpenOptions};
use std::io::{Error, ErrorKind, Read};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// Largest robot or experiment file the loaders read [bytes]: far above
/// any real one (the Panda URDF is 6 kB, an experiment file 2 kB), low
/// enough that a huge file is refused before it is parsed.
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// A text that is not UTF-8: where its first invalid byte is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("not UTF-8 text: invalid byte 0x{byte:02x} at line {line} (byte offset {offset})")]
pub struct NotUtf8 {
    /// 1-based line of the byte.
    pub line: usize,
    /// Its offset from the start of the file.
    pub offset: usize,
    pub byte: u8,
}

fn check_regular(meta: &Metadata) -> std::io::Result<()> {
    if meta.is_dir() {
        Err(Error::new(ErrorKind::InvalidInput, "is a directory"))
    } else if !meta.is_file() {
        Err(Error::new(
            ErrorKind::InvalidInput,
            "is not a regular file (a FIFO, device or socket is never read)",
        ))
    } else {
        Ok(())
    }
}

/// Opens `path` for reading if it is a regular file. Its metadata is
/// checked before opening (opening a FIFO blocks until a writer comes) and
/// the open file's again (`O_NONBLOCK`: a FIFO swapped in between cannot
/// block the open either; the flag does nothing to a regular file's reads).
pub fn open_regular(path: &Path) -> std::io::Result<File> {
    check_regular(&std::fs::metadata(path)?)?;
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    check_regular(&file.metadata()?)?;
    Ok(file)
}

/// The bytes of the regular file `path`, refused above `cap` bytes (by its
/// size, and by reading at most `cap + 1` bytes, so a file that grows while
/// it is read is refused too); `what` names such files in the message.
pub fn read_capped(path: &Path, cap: u64, what: &str) -> std::io::Result<Vec<u8>> {
    let file = open_regular(path)?;
    let too_large = |len: u64| {
        Error::new(
            ErrorKind::InvalidInput,
            format!("is {len} bytes or more; {what} are at most {cap} bytes"),
        )
    };
    let len = file.metadata()?.len();
    if len > cap {
        return Err(too_large(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(cap + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > cap {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// `bytes` as text, or where its first invalid byte is.
pub fn text_of(bytes: Vec<u8>) -> Result<String, NotUtf8> {
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        let b = e.as_bytes();
        NotUtf8 {
            line: b[..offset].iter().filter(|&&c| c == b'\n').count() + 1,
            offset,
            byte: b[offset],
        }
    })
}

/// Reads a robot or experiment file as text: a regular file of at most
/// [`MAX_FILE_BYTES`], UTF-8 (else the error wraps a [`NotUtf8`]).
pub fn read_text(path: &Path) -> std::io::Result<String> {
    let bytes = read_capped(path, MAX_FILE_BYTES, "robot and experiment files")?;
    text_of(bytes).map_err(|e| Error::new(ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_utf8_is_located() {
        let e = text_of(b"a = 1\nb = \"caf\xe9\"\n".to_vec()).unwrap_err();
        assert_eq!((e.line, e.offset, e.byte), (2, 14, 0xe9));
        assert!(e.to_string().contains("line 2 (byte offset 14)"), "{e}");
        assert_eq!(text_of(b"ok\n".to_vec()).unwrap(), "ok\n");
    }

    #[test]
    fn only_small_regular_files_are_read() {
        let dir = std::env::temp_dir().join(format!("torqueloop-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        std::fs::write(&big, vec![b'#'; 11]).unwrap();
        assert_eq!(read_capped(&big, 11, "x").unwrap().len(), 11);
        let e = read_capped(&big, 10, "test files").unwrap_err().to_string();
        assert!(
            e.contains("is 11 bytes or more; test files are at most 10"),
            "{e}"
        );
        let e = read_text(&dir).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        let e = open_regular(Path::new("/dev/null"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
