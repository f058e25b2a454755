//! Phones recognized in speech as it streams in: pocketsphinx's allphone search fed chunk
//! by chunk in one long-lived process (`stream.py`, with `allphone.py`'s settings). A phone
//! is given out once a look-ahead of audio follows its end, when the search's best path
//! has as a rule stopped changing there, and no audio is held back longer than a bound (a
//! long pause is given in parts). With 0.1 s and 0.15 s the streamed phones are the
//! whole-file search's 86 % of the time on Festival's speech, 92 % once the recognizer has
//! heard the voice (tests/recognize.rs).

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use super::{Error, filler_as_silence};
use crate::phoneme::{PhoneSet, Phoneme};
use crate::speech::Phone;

const SCRIPT: &str = concat!(include_str!("decoder.py"), include_str!("stream.py"));
/// The longest the recognizer may take to load its model.
const READY_WITHIN: Duration = Duration::from_secs(20);
/// The longest it may take over a request: a chunk takes it a few milliseconds.
const ANSWER_WITHIN: Duration = Duration::from_secs(10);
/// Of what the recognizer says on stderr, the last this many bytes are kept for errors.
const STDERR_KEPT: usize = 4096;

/// One line of the recognizer's, or its end.
enum Line {
    Text(String),
    Closed,
}

/// A recognizer of one stream of speech at [`super::RATE`], an utterance at a time: phones
/// come out of [`Stream::feed`] as they settle, the rest at [`Stream::end`]; times are
/// seconds from the utterance's first sample.
pub struct Stream {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<Line>,
    stderr: Arc<Mutex<Vec<u8>>>,
    stderr_reader: Option<std::thread::JoinHandle<()>>,
    python: PathBuf,
}

impl Stream {
    /// The recognizer in [`super::python`], giving out a phone once `lookahead` of audio
    /// follows it, and no audio heard later than `most` after it came (a phone not
    /// settled by then, such as a long pause, is given in part as the search has it).
    pub fn start(lookahead: Duration, most: Duration) -> Result<Stream, Error> {
        Stream::start_with(&super::installed()?, lookahead, most)
    }

    /// The recognizer run by `python`.
    pub fn start_with(python: &Path, lookahead: Duration, most: Duration) -> Result<Stream, Error> {
        let mut child = Command::new(python)
            .arg("-c")
            .arg(SCRIPT)
            .arg(format!("{:.3}", lookahead.as_secs_f64()))
            .arg(format!("{:.3}", most.max(lookahead).as_secs_f64()))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| Error::Spawn {
                python: python.to_owned(),
                source,
            })?;
        let (stdin, stdout, stderr) = (
            child.stdin.take().expect("piped"),
            child.stdout.take().expect("piped"),
            child.stderr.take().expect("piped"),
        );
        let (tx, lines) = crossbeam_channel::unbounded();
        std::thread::Builder::new()
            .name("recognizer-out".into())
            .spawn(move || {
                for line in BufReader::new(stdout).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(Line::Text(line)).is_err() {
                        break;
                    }
                }
                let _ = tx.send(Line::Closed);
            })
            .map_err(|source| Error::Spawn {
                python: python.to_owned(),
                source,
            })?;
        let kept = Arc::new(Mutex::new(Vec::new()));
        let keep = Arc::clone(&kept);
        let stderr_reader = std::thread::Builder::new()
            .name("recognizer-err".into())
            .spawn(move || {
                let mut stderr = stderr;
                let mut buf = [0u8; 1024];
                while let Ok(n @ 1..) = stderr.read(&mut buf) {
                    let mut kept = keep.lock().unwrap_or_else(|e| e.into_inner());
                    kept.extend_from_slice(&buf[..n]);
                    let over = kept.len().saturating_sub(STDERR_KEPT);
                    kept.drain(..over);
                }
            })
            .ok();
        let mut stream = Stream {
            child,
            stdin,
            lines,
            stderr: kept,
            stderr_reader,
            python: python.to_owned(),
        };
        match stream.line(READY_WITHIN)? {
            Some(line) if line == "ready" => Ok(stream),
            Some(line) => Err(Error::Garbage(cut(&line))),
            None => Err(stream.failed()),
        }
    }

    /// Feeds `samples` (mono, [`super::RATE`]): the phones that settled with them.
    pub fn feed(&mut self, samples: &[i16]) -> Result<Vec<Phone>, Error> {
        if samples.is_empty() {
            return Ok(Vec::new());
        }
        self.request(b'd', samples)
    }

    /// Ends the utterance: its phones not yet given out, to its last sample. What is fed
    /// next starts another at 0 s.
    pub fn end(&mut self) -> Result<Vec<Phone>, Error> {
        self.request(b'e', &[])
    }

    /// Drops the utterance and its phones not yet given out.
    pub fn clear(&mut self) -> Result<(), Error> {
        self.request(b'c', &[]).map(drop)
    }

    fn request(&mut self, op: u8, samples: &[i16]) -> Result<Vec<Phone>, Error> {
        let mut message = Vec::with_capacity(5 + samples.len() * 2);
        message.push(op);
        message.extend_from_slice(&(samples.len() as u32 * 2).to_le_bytes());
        message.extend(samples.iter().flat_map(|s| s.to_le_bytes()));
        if self
            .stdin
            .write_all(&message)
            .and_then(|()| self.stdin.flush())
            .is_err()
        {
            return Err(self.failed());
        }
        let deadline = Instant::now() + ANSWER_WITHIN;
        let mut phones = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.line(left)? {
                None => return Err(self.failed()),
                Some(line) if line == "." => return Ok(phones),
                Some(line) => phones.push(phone(&line).ok_or_else(|| Error::Garbage(cut(&line)))?),
            }
        }
    }

    /// The recognizer's next line within `limit`; None once it has closed its output.
    fn line(&mut self, limit: Duration) -> Result<Option<String>, Error> {
        match self.lines.recv_timeout(limit) {
            Ok(Line::Text(line)) => Ok(Some(line)),
            Ok(Line::Closed) | Err(RecvTimeoutError::Disconnected) => Ok(None),
            Err(RecvTimeoutError::Timeout) => {
                let _ = self.child.kill();
                Err(Error::Timeout(limit.as_secs_f64()))
            }
        }
    }

    /// Why the recognizer stopped answering, once it has: from its status and stderr.
    fn failed(&mut self) -> Error {
        let status = crate::child::exit_within(&mut self.child, Duration::from_secs(5))
            .ok()
            .flatten()
            .or_else(|| {
                let _ = self.child.kill();
                self.child.wait().ok()
            });
        // Its stderr is read to its end once it has exited.
        if let Some(reader) = self.stderr_reader.take() {
            let _ = reader.join();
        }
        let stderr = self
            .stderr
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        super::failure(&self.python, &stderr).unwrap_or_else(|detail| match status {
            Some(status) => Error::Failed { status, detail },
            None => Error::Garbage(detail),
        })
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A line `start<TAB>end<TAB>PHONE` as a phone; fillers and silence rest the face.
fn phone(line: &str) -> Option<Phone> {
    let mut fields = line.split('\t');
    let (start, end, name) = (fields.next()?, fields.next()?, fields.next()?);
    if fields.next().is_some() {
        return None;
    }
    let (start, end): (f64, f64) = (start.parse().ok()?, end.parse().ok()?);
    if !(start.is_finite() && end.is_finite() && 0.0 <= start && start < end) {
        return None;
    }
    let name = filler_as_silence(name);
    let phoneme = Phoneme::lookup(PhoneSet::Arpabet, name)?;
    Some(Phone {
        name: name.to_owned(),
        phoneme,
        start,
        end,
    })
}

/// The start of a line the recognizer should not have written, for an error.
fn cut(line: &str) -> String {
    let cut: String = line.chars().take(60).collect();
    format!("{cut:?}")
}
