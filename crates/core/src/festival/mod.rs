//! The Festival front end: a persistent Festival process that turns one sentence at a time
//! into its phones and words with their times (the Segment and Word relations) and its audio.
//!
//! Festival runs as a child process on pipes (`festival --pipe`), not as `festival --server`.
//! The server would listen on a TCP port where any local process may connect and evaluate
//! Scheme (its access list is by host, and the interpreter has `system`); it would need a
//! free port per instance, and its client protocol mixes framed audio into the stream. A
//! child on pipes is private to miketalk, dies with it, needs no port, and its stdout
//! carries only the lines miketalk's own Scheme functions print. Audio comes back through
//! a WAV file in a private temporary folder, written by Festival and read here.
//!
//! Text reaches Festival only inside a string literal built by [`scheme::text_literal`];
//! the forms around it are fixed, so no input can be evaluated as code.

mod reply;
pub mod scheme;

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use crate::phoneme::PhoneSet;
use crate::speech::Utterance;

/// The voice used when none is asked for: Festival's US English diphone voice.
pub const DEFAULT_VOICE: &str = "kal_diphone";
/// How long one utterance may take before Festival is deemed hung and restarted.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(15);
/// How long Festival may take to start and load its voice.
pub const DEFAULT_STARTUP_TIMEOUT: Duration = Duration::from_secs(30);

/// Voices miketalk knows, with the Debian package that installs each.
const VOICE_PACKAGES: &[(&str, &str)] = &[
    ("kal_diphone", "festvox-kallpc16k"),
    ("ked_diphone", "festvox-kdlpc16k"),
    ("cmu_us_slt_arctic_hts", "festvox-us-slt-hts"),
];

/// The Debian package that installs `voice`, if miketalk knows it.
pub fn voice_package(voice: &str) -> Option<&'static str> {
    VOICE_PACKAGES
        .iter()
        .find(|(v, _)| *v == voice)
        .map(|(_, p)| *p)
}

#[derive(Debug, Clone)]
pub struct Settings {
    /// The Festival executable.
    pub program: PathBuf,
    /// The voice to speak with; `None` picks [`DEFAULT_VOICE`], or the first installed one.
    pub voice: Option<String>,
    pub timeout: Duration,
    pub startup_timeout: Duration,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            program: PathBuf::from("festival"),
            voice: None,
            timeout: DEFAULT_TIMEOUT,
            startup_timeout: DEFAULT_STARTUP_TIMEOUT,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(
        "Festival is not installed ({program} not found): install the Debian packages festival and festvox-kallpc16k"
    )]
    NotInstalled { program: String },
    #[error("can't start Festival: {0}")]
    Spawn(std::io::Error),
    #[error("no Festival voice is installed: install the Debian package festvox-kallpc16k")]
    NoVoices,
    #[error("{}", unknown_voice_message(.voice, .installed))]
    UnknownVoice {
        voice: String,
        installed: Vec<String>,
    },
    #[error(
        "voice {voice} uses the phone set {phone_set}, which miketalk can't map (it maps radio and mrpa)"
    )]
    UnsupportedPhoneSet { voice: String, phone_set: String },
    #[error("Festival took longer than {0:?} and was restarted")]
    Timeout(Duration),
    #[error("Festival stopped ({status}){}", detail_suffix(.detail))]
    Died { status: String, detail: String },
    #[error("Festival could not synthesize the text{}", detail_suffix(.detail))]
    Failed { detail: String },
    #[error("unexpected reply from Festival: {0}")]
    Protocol(String),
    #[error("can't talk to Festival: {0}")]
    Io(#[from] std::io::Error),
    #[error("can't read Festival's audio: {0}")]
    Wave(#[from] hound::Error),
}

impl Error {
    /// Whether the error lies in what the user asked for, rather than in the machine.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Error::UnknownVoice { .. } | Error::UnsupportedPhoneSet { .. }
        )
    }
}

fn unknown_voice_message(voice: &str, installed: &[String]) -> String {
    let mut msg = format!("Festival voice {voice:?} is not installed");
    if let Some(package) = voice_package(voice) {
        msg += &format!(" (Debian package {package})");
    }
    if installed.is_empty() {
        msg += "; no voice is installed";
    } else {
        msg += &format!("; installed voices: {}", installed.join(", "));
    }
    msg
}

fn detail_suffix(detail: &str) -> String {
    if detail.is_empty() {
        String::new()
    } else {
        format!(": {detail}")
    }
}

/// A running Festival process with a voice loaded, restarted when it dies or hangs.
pub struct Festival {
    settings: Settings,
    process: Option<Process>,
    voices: Vec<String>,
    voice: String,
    phone_set: PhoneSet,
    starts: u64,
    requests: u64,
    sample_rate: Option<u32>,
    workdir: tempfile::TempDir,
    wav_literal: String,
    /// The scheduling niceness Festival runs at, when it is set.
    nice: Option<i32>,
}

struct Process {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    stderr_tail: Arc<Tail>,
}

const STDERR_TAIL_LINES: usize = 8;
/// How long an error line may take to follow the reply it explains (stderr and stdout
/// are read by different threads).
const STDERR_ERROR_WAIT: Duration = Duration::from_millis(100);
/// How long a process whose output closed may take to exit.
const EXIT_WAIT: Duration = Duration::from_millis(500);

/// The last lines Festival wrote on stderr, and a condition variable told of each new
/// one (and of the pipe's end).
#[derive(Default)]
struct Tail {
    lines: Mutex<TailLines>,
    grew: Condvar,
}

#[derive(Default)]
struct TailLines {
    lines: VecDeque<String>,
    /// Stderr closed: no line comes again.
    closed: bool,
}

impl Tail {
    fn lock(&self) -> std::sync::MutexGuard<'_, TailLines> {
        self.lines.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn push(&self, line: String) {
        let mut tail = self.lock();
        if tail.lines.len() == STDERR_TAIL_LINES {
            tail.lines.pop_front();
        }
        tail.lines.push_back(line);
        drop(tail);
        self.grew.notify_all();
    }

    /// The last error line, waiting up to `limit` for one (woken by each line, and at
    /// once by the end of stderr); empty if none came.
    fn error_within(&self, limit: Duration) -> String {
        let error = |t: &TailLines| t.lines.iter().rev().find(|l| l.contains("ERROR")).cloned();
        let (tail, _) = self
            .grew
            .wait_timeout_while(self.lock(), limit, |t| !t.closed && error(t).is_none())
            .unwrap_or_else(|e| e.into_inner());
        error(&tail).unwrap_or_default()
    }

    fn close(&self) {
        self.lock().closed = true;
        self.grew.notify_all();
    }
}

/// Closes the tail however the stderr reader ends.
struct Closing(Arc<Tail>);

impl Drop for Closing {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Festival's Scheme heap at start, in cells of 32 bytes. Debian's default of ten million
/// has the kernel zero 320 MB before the first word (0.15–0.8 s, and that memory stays);
/// a sentence (at most `sentences::MAX_CHUNK_BYTES`) needs a small fraction of one
/// million, and Festival adds heap when one runs out (a 3000-word utterance speaks).
const HEAP_CELLS: &str = "1000000";

/// The start of the name of Festival's working folder, before the owning process's id.
const WORKDIR_PREFIX: &str = "miketalk-festival-";

impl Festival {
    /// Starts Festival and loads the voice; fails if either is missing.
    pub fn start(settings: Settings) -> Result<Festival, Error> {
        // Festival must be able to write the path, and the path must survive quoting.
        // The folder is private (it holds what was said), and named with this process's
        // id so that a later run can remove it if this one is killed.
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        let prefix = format!("{WORKDIR_PREFIX}{}-", std::process::id());
        let builder = || {
            let mut b = tempfile::Builder::new();
            b.prefix(&prefix)
                .rand_bytes(crate::leftovers::RANDOM_LEN)
                .permissions(std::fs::Permissions::from_mode(0o700));
            b
        };
        let workdir = builder()
            .tempdir()
            .or_else(|_| builder().tempdir_in("/tmp"))?;
        if let Some(parent) = workdir.path().parent() {
            crate::leftovers::sweep(parent, crate::leftovers::Kind::Folder, |name| {
                crate::leftovers::pid_in(
                    std::os::unix::ffi::OsStrExt::as_bytes(name),
                    WORKDIR_PREFIX.as_bytes(),
                    b"",
                )
            });
        }
        let wav = workdir.path().join("utterance.wav");
        // Festival rewrites the file in place, keeping the mode it is created with here.
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&wav)?;
        let wav_literal = scheme::path_literal(&wav).ok_or_else(|| {
            Error::Protocol(format!(
                "temporary path {} is not plain ASCII",
                wav.display()
            ))
        })?;
        let mut festival = Festival {
            settings,
            process: None,
            voices: Vec::new(),
            voice: String::new(),
            phone_set: PhoneSet::Radio,
            starts: 0,
            requests: 0,
            sample_rate: None,
            workdir,
            wav_literal,
            nice: None,
        };
        festival.launch()?;
        Ok(festival)
    }

    /// The voices Festival reports as installed.
    pub fn voices(&self) -> &[String] {
        &self.voices
    }

    /// The voice in use.
    pub fn voice(&self) -> &str {
        &self.voice
    }

    /// The phone set of the voice in use.
    pub fn phone_set(&self) -> PhoneSet {
        self.phone_set
    }

    /// How many times Festival was started again after it died or hung.
    pub fn restarts(&self) -> u64 {
        self.starts.saturating_sub(1)
    }

    /// The voice's sample rate: known from the first utterance, or learnt by speaking one
    /// word (and not kept) the first time it is asked for before any.
    pub fn sample_rate(&mut self) -> Result<u32, Error> {
        match self.sample_rate {
            Some(rate) => Ok(rate),
            None => Ok(self.synthesize("a")?.sample_rate),
        }
    }

    /// How many utterances were sent to Festival.
    pub fn requests(&self) -> u64 {
        self.requests
    }

    /// Runs Festival at scheduling niceness `nice`, now and after every restart: a live
    /// face synthesizes a sentence ahead of the frames it paces, so on a busy host the
    /// frames, which have a deadline, should get the processor first.
    pub fn set_nice(&mut self, nice: i32) {
        self.nice = Some(nice.clamp(-20, 19));
        self.apply_priority();
    }

    fn apply_priority(&self) {
        let (Some(pid), Some(nice)) = (self.pid(), self.nice) else {
            return;
        };
        // SAFETY: setpriority takes plain integers and touches no memory of ours; `pid` is
        // our child's. A failure (a nice it may not take) leaves it be.
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, pid, nice) } != 0 {
            tracing::debug!("could not set Festival's niceness to {nice} (pid {pid})");
        }
    }

    /// The process id of the running Festival, if one is running.
    pub fn pid(&self) -> Option<u32> {
        self.process.as_ref().map(|p| p.child.id())
    }

    /// Synthesizes one sentence. Text without a letter or digit yields an empty utterance
    /// without reaching Festival. If Festival died since the last call it is restarted
    /// first; if it dies or hangs during this one, the error is returned and the next call
    /// restarts it.
    pub fn synthesize(&mut self, text: &str) -> Result<Utterance, Error> {
        let mut utterance = Utterance::empty(text, 0);
        if !scheme::is_speakable(text) {
            return Ok(utterance);
        }
        self.ensure_running()?;
        self.requests += 1;
        let id = self.requests;
        let request = format!(
            "(mt.say {id} {} {})\n(mt.done {id})\n",
            scheme::text_literal(text),
            self.wav_literal
        );
        let reply = self.exchange(id, &request, self.settings.timeout)?;
        let parsed =
            reply::parse_utterance(&reply, id, self.phone_set).map_err(|e| self.failure(e))?;
        if let Some(parsed) = parsed {
            let (sample_rate, samples) = read_wave(&self.workdir.path().join("utterance.wav"))?;
            utterance.phones = parsed.phones;
            utterance.words = parsed.words;
            utterance.sample_rate = sample_rate;
            utterance.samples = samples;
            self.sample_rate = Some(sample_rate);
            reply::reconcile_tail(&mut utterance);
        }
        Ok(utterance)
    }

    /// Collects the garbage of Festival's Scheme heap, which otherwise grows with each
    /// utterance to about twice its size at start before it levels off. Takes ~15 ms;
    /// nothing to do when no Festival runs.
    pub fn collect_garbage(&mut self) -> Result<(), Error> {
        if self.process.is_none() {
            return Ok(());
        }
        self.requests += 1;
        let id = self.requests;
        self.exchange(
            id,
            &format!("(gc)\n(mt.done {id})\n"),
            self.settings.timeout,
        )?;
        Ok(())
    }

    fn ensure_running(&mut self) -> Result<(), Error> {
        let alive = match self.process.as_mut() {
            Some(p) => matches!(p.child.try_wait(), Ok(None)),
            None => false,
        };
        if !alive {
            if let Some(p) = self.process.take() {
                tracing::warn!("Festival (pid {}) had stopped; restarting it", p.child.id());
                p.stop();
            }
            self.launch()?;
        }
        Ok(())
    }

    fn launch(&mut self) -> Result<(), Error> {
        let started = Instant::now();
        self.process = Some(Process::spawn(&self.settings.program)?);
        self.starts += 1;
        self.apply_priority();
        let timeout = self.settings.startup_timeout;
        let reply = self.exchange(0, reply::PREAMBLE, timeout)?;
        self.voices = reply::parse_voices(&reply).map_err(|e| self.failure(e))?;
        let voice = match &self.settings.voice {
            Some(v) if self.voices.contains(v) && scheme::is_voice_name(v) => v.clone(),
            Some(v) => {
                return Err(Error::UnknownVoice {
                    voice: v.clone(),
                    installed: self.voices.clone(),
                });
            }
            None if self.voices.iter().any(|v| v == DEFAULT_VOICE) => DEFAULT_VOICE.to_owned(),
            None => {
                let first = self.voices.first().ok_or(Error::NoVoices)?.clone();
                tracing::warn!("default voice {DEFAULT_VOICE} is not installed; using {first}");
                first
            }
        };
        let select = format!(
            "(voice_{voice})\n(format t \"MT-PHONESET %s\\n\" (Param.get 'PhoneSet))\n(mt.done 1)\n"
        );
        let reply = self.exchange(1, &select, timeout)?;
        let phone_set = reply::parse_phone_set(&reply).map_err(|e| self.failure(e))?;
        self.phone_set =
            PhoneSet::from_festival_name(&phone_set).ok_or_else(|| Error::UnsupportedPhoneSet {
                voice: voice.clone(),
                phone_set,
            })?;
        tracing::info!(
            "Festival started with voice {voice} ({}) in {:.0} ms",
            self.phone_set,
            started.elapsed().as_secs_f64() * 1e3
        );
        self.voice = voice;
        Ok(())
    }

    /// Sends `request` and collects the lines Festival prints up to `MT-DONE id`.
    fn exchange(
        &mut self,
        id: u64,
        request: &str,
        timeout: Duration,
    ) -> Result<Vec<String>, Error> {
        let process = self
            .process
            .as_mut()
            .ok_or_else(|| Error::Protocol("no process".into()))?;
        let sent = process
            .stdin
            .write_all(request.as_bytes())
            .and_then(|()| process.stdin.flush());
        let deadline = Instant::now() + timeout;
        let done = format!("MT-DONE {id}");
        let mut lines = Vec::new();
        let outcome = match sent {
            // A closed pipe means Festival has gone: the reply channel tells how.
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Error::Io(e)),
            _ => loop {
                match process.lines.recv_deadline(deadline) {
                    Ok(line) if line == done => break Ok(lines),
                    Ok(line) => lines.push(line),
                    Err(RecvTimeoutError::Timeout) => break Err(Error::Timeout(timeout)),
                    Err(RecvTimeoutError::Disconnected) => {
                        let status = process.exit_status();
                        break Err(Error::Died {
                            status,
                            detail: process.stderr_detail(),
                        });
                    }
                }
            },
        };
        if let Err(e) = &outcome {
            tracing::warn!("{e}");
            if let Some(p) = self.process.take() {
                p.stop();
            }
        }
        outcome
    }
}

impl Festival {
    /// The error for a reply that lacks what it should hold: the form failed inside
    /// Festival, which printed why on stderr (a moment before the reply's last line).
    fn failure(&self, missing: reply::Missing) -> Error {
        let detail = self
            .process
            .as_ref()
            .map(|p| p.stderr_error())
            .unwrap_or_default();
        Error::Failed {
            detail: if detail.is_empty() { missing.0 } else { detail },
        }
    }
}

impl Drop for Festival {
    fn drop(&mut self) {
        if let Some(p) = self.process.take() {
            p.stop();
        }
    }
}

impl Process {
    fn spawn(program: &std::path::Path) -> Result<Process, Error> {
        let mut child = Command::new(program)
            .args(["--heap", HEAP_CELLS, "--pipe"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => Error::NotInstalled {
                    program: program.display().to_string(),
                },
                _ => Error::Spawn(e),
            })?;
        let (stdin, stdout, stderr) =
            match (child.stdin.take(), child.stdout.take(), child.stderr.take()) {
                (Some(i), Some(o), Some(e)) => (i, o, e),
                _ => return Err(Error::Protocol("Festival's pipes were not opened".into())),
            };
        // Bounded: one utterance prints a few hundred lines at most, and the reader blocks
        // (so Festival does) rather than let a runaway process fill memory.
        let (tx, lines) = crossbeam_channel::bounded(4096);
        std::thread::Builder::new()
            .name("festival-stdout".into())
            .spawn(move || {
                for line in BufReader::new(stdout).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })?;
        let stderr_tail = Arc::new(Tail::default());
        let tail = Closing(Arc::clone(&stderr_tail));
        std::thread::Builder::new()
            .name("festival-stderr".into())
            .spawn(move || {
                for line in BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    tracing::debug!("festival: {line}");
                    tail.0.push(line);
                }
            })?;
        Ok(Process {
            child,
            stdin,
            lines,
            stderr_tail,
        })
    }

    /// The last lines Festival wrote on stderr, joined.
    fn stderr_detail(&self) -> String {
        let tail = self.stderr_tail.lock();
        tail.lines
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join(" / ")
    }

    /// The last error line Festival wrote on stderr, waiting up to [`STDERR_ERROR_WAIT`]
    /// for it to arrive (woken by each line): stderr and stdout are read by different
    /// threads.
    fn stderr_error(&self) -> String {
        self.stderr_tail.error_within(STDERR_ERROR_WAIT)
    }

    fn exit_status(&mut self) -> String {
        // The pipe closed: the process is exiting, give it a moment to be reaped.
        match crate::child::exit_within(&mut self.child, EXIT_WAIT) {
            Ok(Some(status)) => describe_status(status),
            _ => "its output closed".into(),
        }
    }

    fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn describe_status(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(11)) => "crashed: signal 11".into(),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => status.to_string(),
    }
}

fn read_wave(path: &std::path::Path) -> Result<(u32, Vec<i16>), Error> {
    let mut reader = hound::WavReader::open(path)?;
    let spec = reader.spec();
    if spec.channels != 1
        || spec.bits_per_sample != 16
        || spec.sample_format != hound::SampleFormat::Int
    {
        return Err(Error::Protocol(format!(
            "expected 16-bit mono audio, got {} channels of {} bits",
            spec.channels, spec.bits_per_sample
        )));
    }
    let samples = reader.samples::<i16>().collect::<Result<Vec<_>, _>>()?;
    Ok((spec.sample_rate, samples))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bound no test waits out: what ends each wait is an event, not the time.
    const FOREVER: Duration = Duration::from_secs(600);

    #[test]
    fn an_error_line_or_the_end_of_stderr_ends_the_wait_for_one() {
        let tail = Arc::new(Tail::default());
        tail.push("a warning".into());
        let waiter = {
            let tail = Arc::clone(&tail);
            std::thread::spawn(move || tail.error_within(FOREVER))
        };
        tail.push("SIOD ERROR: unbound variable".into());
        assert_eq!(waiter.join().unwrap(), "SIOD ERROR: unbound variable");
        let quiet = Arc::new(Tail::default());
        let waiter = {
            let quiet = Arc::clone(&quiet);
            std::thread::spawn(move || quiet.error_within(FOREVER))
        };
        drop(Closing(Arc::clone(&quiet)));
        assert_eq!(waiter.join().unwrap(), "");
    }
}
