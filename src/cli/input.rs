//! Reading the text to speak from the command line, a file or standard input.

use std::io::Read;
use std::path::Path;

use super::{Failure, TextArgs};

/// The most text one command takes; beyond it the input is refused, not truncated.
pub const MAX_INPUT_BYTES: u64 = 16 << 20;

/// The text to speak, checked: valid UTF-8, not empty, not over [`MAX_INPUT_BYTES`].
pub fn read_text(args: &TextArgs) -> Result<String, Failure> {
    let (bytes, source) = match (&args.text, &args.file) {
        (Some(t), None) if t == "-" => (
            read_limited(std::io::stdin().lock(), "standard input")?,
            "standard input".to_owned(),
        ),
        (Some(t), None) => (t.clone().into_bytes(), "the text".to_owned()),
        (None, Some(p)) if p == Path::new("-") => (
            read_limited(std::io::stdin().lock(), "standard input")?,
            "standard input".to_owned(),
        ),
        (None, Some(p)) => {
            let name = p.display().to_string();
            // A FIFO or a device could block the open or never end: `--file -` reads a pipe.
            let file = miketalk_core::input::open_regular(p).map_err(|e| {
                let hint = if e.kind() == std::io::ErrorKind::InvalidInput {
                    " (--file - reads standard input)"
                } else {
                    ""
                };
                Failure::input(format!("can't read {name}: {}{hint}", io_reason(&e)))
            })?;
            (read_limited(file, &name)?, name)
        }
        _ => {
            return Err(Failure::input(
                "give the text as an argument or with --file, not both",
            ));
        }
    };
    let text = String::from_utf8(bytes).map_err(|e| {
        Failure::input(format!(
            "{source} is not valid UTF-8 (bad byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })?;
    if text.trim().is_empty() {
        return Err(Failure::input(format!(
            "{source} is empty: there is nothing to say"
        )));
    }
    Ok(text)
}

pub use miketalk_core::festival::scheme::UNSPEAKABLE;

/// Refuses a text of which Festival's English voices could say nothing (another script
/// alone, emoji, punctuation): it would make a video of no frames.
pub fn require_speakable(text: &str) -> Result<(), Failure> {
    if miketalk_core::festival::scheme::is_speakable(text) {
        Ok(())
    } else {
        Err(Failure::input(UNSPEAKABLE))
    }
}

fn read_limited(reader: impl Read, name: &str) -> Result<Vec<u8>, Failure> {
    let mut bytes = Vec::new();
    reader
        .take(MAX_INPUT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Failure::input(format!("can't read {name}: {}", io_reason(&e))))?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(Failure::input(format!(
            "{name} is larger than {} MiB: split it into smaller parts",
            MAX_INPUT_BYTES >> 20
        )));
    }
    Ok(bytes)
}

/// An I/O error's reason without Rust's "(os error N)" suffix.
pub fn io_reason(e: &std::io::Error) -> String {
    let s = e.to_string();
    match s.find(" (os error") {
        Some(i) => s[..i].to_owned(),
        None => s,
    }
}
