//! Files named by a user, opened as untrusted input: only a regular file, opened without
//! blocking (a FIFO or a device never hangs the open or the read), read up to a limit.

use std::fs::{File, Metadata, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// What a path is when it is not a regular file, as the end of a sentence ("it is a FIFO"),
/// or `None` for a regular file.
pub fn not_regular(meta: &Metadata) -> Option<&'static str> {
    let kind = meta.file_type();
    if kind.is_file() {
        None
    } else if kind.is_dir() {
        Some("a folder")
    } else if kind.is_fifo() {
        Some("a FIFO")
    } else if kind.is_char_device() || kind.is_block_device() {
        Some("a device")
    } else {
        Some("a socket")
    }
}

/// The error for a path that is `what` (see [`not_regular`]): one sentence's end.
fn refused(what: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("it is {what}, not a regular file"),
    )
}

/// Opens the regular file at `path` for reading. The open does not block (`O_NONBLOCK`, so
/// a FIFO with no writer cannot hang it, nor a signal wait on it), and what was opened is
/// checked to be a regular file, so a FIFO or device swapped in after a check is refused.
pub fn open_regular(path: &Path) -> io::Result<File> {
    // Refused before the open where it can be: opening some devices does something (a
    // watchdog arms, a serial line's DTR rises).
    if let Some(what) = not_regular(&std::fs::metadata(path)?) {
        return Err(refused(what));
    }
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC | libc::O_NOCTTY)
        .open(path)?;
    let meta = file.metadata()?;
    if let Some(what) = not_regular(&meta) {
        return Err(refused(what));
    }
    Ok(file)
}

/// Checks that `path` names a regular file, without opening it for long: for files another
/// component (GStreamer's filesrc) opens after.
pub fn check_regular(path: &Path) -> io::Result<Metadata> {
    open_regular(path)?.metadata()
}

/// The bytes of the regular file at `path`, at most `limit` of them: a longer file is
/// refused with a sentence naming the limit, before more than `limit + 1` bytes are read.
pub fn read_limited(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let file = open_regular(path)?;
    let len = file.metadata()?.len();
    if len > limit {
        return Err(too_large(limit));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    // The file may grow between the stat and the read: the limit holds for what is read.
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(limit));
    }
    Ok(bytes)
}

fn too_large(limit: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("it is larger than {}, the most read here", bytes(limit)),
    )
}

/// A size for a sentence: whole MiB or KiB where exact, else bytes.
pub fn bytes(n: u64) -> String {
    if n >= 1 << 20 && n.is_multiple_of(1 << 20) {
        format!("{} MiB", n >> 20)
    } else if n >= 1 << 10 && n.is_multiple_of(1 << 10) {
        format!("{} KiB", n >> 10)
    } else {
        format!("{n} bytes")
    }
}

/// `text` cut to at most `max` characters, with "… and N more characters" where it was
/// cut: for every echo of client input in a reply or a log line.
pub fn truncated(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text.to_owned(),
        Some((cut, _)) => {
            let more = text[cut..].chars().count();
            format!("{}… and {more} more characters", &text[..cut])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("f");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_limited(&fifo, 10).unwrap_err();
        assert_eq!(e.to_string(), "it is a FIFO, not a regular file");
        let e = read_limited(Path::new("/dev/zero"), 10).unwrap_err();
        assert_eq!(e.to_string(), "it is a device, not a regular file");
        let e = read_limited(dir.path(), 10).unwrap_err();
        assert_eq!(e.to_string(), "it is a folder, not a regular file");
    }

    #[test]
    fn a_file_over_the_limit_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("t");
        std::fs::write(&file, vec![b'x'; 2048]).unwrap();
        assert_eq!(read_limited(&file, 2048).unwrap().len(), 2048);
        let e = read_limited(&file, 1024).unwrap_err();
        assert_eq!(e.to_string(), "it is larger than 1 KiB, the most read here");
    }

    #[test]
    fn echoes_are_cut_with_a_count() {
        assert_eq!(truncated("abc", 3), "abc");
        assert_eq!(truncated("abcdé", 2), "ab… and 3 more characters");
    }
}
