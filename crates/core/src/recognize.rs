//! Phones recognized in a recording, for a recording with no timing file: pocketsphinx's
//! allphone search, run from its own venv on the recording at 16 kHz.
//!
//! The recognizer is a Python script fixed in this binary (`recognize/allphone.py`): raw
//! S16LE at 16 kHz goes in on its stdin, `start end PHONE` lines (ARPAbet, no stress) come
//! out, and the project's own TSV reader turns them into phones.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_audio as gst_audio;

use crate::phoneme::PhoneSet;
use crate::recording::{self, Recording, Voiced};
use crate::speech::Phone;
use crate::timings::{self, Format};

mod listen;
mod resample;
mod stream;
pub use listen::Listener;
pub use resample::Resampler;
pub use stream::Stream;

/// The script the venv's Python runs: the decoder's settings live there.
const SCRIPT: &str = concat!(
    include_str!("recognize/decoder.py"),
    include_str!("recognize/allphone.py")
);
/// The rate pocketsphinx's US English acoustic model was trained at.
pub const RATE: u32 = 16000;
/// The recognizer's time allowed, beyond [`TIMEOUT_PER_AUDIO_SECOND`] per second of audio:
/// Python and the model load in well under a second.
const TIMEOUT_BASE: Duration = Duration::from_secs(10);
/// It decodes a second of speech in about 0.07 s of CPU: a second per second is ample on a
/// loaded machine.
const TIMEOUT_PER_AUDIO_SECOND: f64 = 1.0;
/// The environment variable naming another Python to run the script with.
pub const PYTHON_VAR: &str = "MIKETALK_PYTHON";

/// Why no phones were recognized; one sentence each.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(
        "pocketsphinx is not installed ({} {why}): run scripts/setup.sh --recognizer, which puts it in {}",
        python.display(),
        venv().display()
    )]
    NotInstalled { python: PathBuf, why: &'static str },
    #[error("cannot run the recognizer {}: {source}", python.display())]
    Spawn {
        python: PathBuf,
        source: std::io::Error,
    },
    #[error("pocketsphinx failed ({status}): {detail}")]
    Failed { status: ExitStatus, detail: String },
    #[error("pocketsphinx did not finish within {0:.0} s, so it was stopped")]
    Timeout(f64),
    #[error("pocketsphinx wrote what are not phones with times: {0}")]
    Garbage(String),
    #[error("cannot resample the recording to 16 kHz for pocketsphinx: {0}")]
    Resample(String),
    /// The recording's own sentence, which names the file.
    #[error(transparent)]
    Recording(#[from] recording::Error),
}

impl Error {
    /// Whether the user can mend it (exit 2): a recognizer not installed, a bad recording.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Error::NotInstalled { .. } | Error::Recording(_))
    }
}

/// Where scripts/setup.sh puts the venv: `pocketsphinx` in miketalk's data folder.
pub fn venv() -> PathBuf {
    crate::paths::data_dir().join("pocketsphinx")
}

/// The Python that runs the recognizer: `$MIKETALK_PYTHON`, else the venv's.
pub fn python() -> PathBuf {
    std::env::var_os(PYTHON_VAR)
        .map(PathBuf::from)
        .unwrap_or_else(|| venv().join("bin").join("python3"))
}

/// The recognizer's Python, if it is there.
fn installed() -> Result<PathBuf, Error> {
    let python = python();
    if python.is_file() {
        Ok(python)
    } else {
        Err(Error::NotInstalled {
            python,
            why: "is missing",
        })
    }
}

/// The recording at `audio` made ready to render with the phones recognized in it.
pub fn voiced(audio: &Path) -> Result<Voiced, Error> {
    // Before the decoding: a recognizer not installed is the likelier mistake.
    installed()?;
    let recording = recording::decode(audio)?;
    let phones = recognize(&recording)?;
    Ok(Voiced {
        utterance: recording.utterance(phones),
        warnings: Vec::new(),
    })
}

/// The phones pocketsphinx hears in `recording`, from 0 s to its end, silence and noise as
/// silence.
pub fn recognize(recording: &Recording) -> Result<Vec<Phone>, Error> {
    let python = installed()?;
    let samples = at_16k(recording)?;
    let raw: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
    let seconds = recording.duration();
    let limit = TIMEOUT_BASE + Duration::from_secs_f64(seconds * TIMEOUT_PER_AUDIO_SECOND);
    let child = Command::new(&python)
        .arg("-c")
        .arg(SCRIPT)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| Error::Spawn {
            python: python.clone(),
            source,
        })?;
    let (status, stdout, stderr) = run(&python, child, raw, limit)?;
    if !status.success() {
        return Err(
            failure(&python, &stderr).unwrap_or_else(|detail| Error::Failed { status, detail })
        );
    }
    let text = String::from_utf8(stdout).map_err(|e| Error::Garbage(e.to_string()))?;
    phones(&text, seconds)
}

/// The phones of the recognizer's `text`, fitted to `seconds` of audio: nothing at all is
/// silence throughout (it heard no speech).
pub fn phones(text: &str, seconds: f64) -> Result<Vec<Phone>, Error> {
    let garbage = |e: timings::Error| Error::Garbage(e.to_string());
    if text.trim().is_empty() {
        return Ok(vec![Phone {
            name: String::new(),
            phoneme: crate::phoneme::Phoneme::Silence,
            start: 0.0,
            end: seconds,
        }]);
    }
    let tsv = as_tsv(text).map_err(Error::Garbage)?;
    let mut t = timings::parse(tsv.as_bytes(), Some(Format::Tsv), Some(PhoneSet::Arpabet))
        .map_err(garbage)?;
    t.fit(seconds).map_err(garbage)?;
    for w in &t.warnings {
        tracing::debug!("recognized phones: {w}");
    }
    Ok(t.phones)
}

/// The recognizer's lines with its fillers as silence: `SIL`, noise (`+NSN+`, `+SPN+`,
/// `+BREATH+` …) and sentence marks (`<s>`, `</s>`, `<sil>`) all rest the face.
fn as_tsv(text: &str) -> Result<String, String> {
    let mut tsv = String::with_capacity(text.len());
    for (n, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split('\t').collect();
        let [start, end, phone] = fields[..] else {
            let cut: String = line.chars().take(60).collect();
            return Err(format!("line {} is {cut:?}", n + 1));
        };
        let phone = filler_as_silence(phone);
        tsv.push_str(&format!("{start}\t{end}\t{phone}\n"));
    }
    Ok(tsv)
}

/// Why the recognizer run by `python` failed, from its `stderr`: pocketsphinx missing, or
/// else (Err) the last line it wrote.
fn failure(python: &Path, stderr: &[u8]) -> Result<Error, String> {
    let stderr = String::from_utf8_lossy(stderr);
    if stderr.contains("No module named 'pocketsphinx'") {
        return Ok(Error::NotInstalled {
            python: python.to_owned(),
            why: "has no pocketsphinx module",
        });
    }
    Err(stderr
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("it said nothing")
        .to_owned())
}

/// A phone of the recognizer's, its fillers as silence: noise (`+NSN+`, `+SPN+`,
/// `+BREATH+` …) and sentence marks (`<s>`, `</s>`, `<sil>`).
fn filler_as_silence(phone: &str) -> &str {
    if phone.starts_with(['+', '<']) {
        "sil"
    } else {
        phone
    }
}

/// Runs `child` (of `python`) with `input` on its stdin, stopping it after `limit`: its status, stdout
/// and stderr. Stdin is written and the outputs read on threads of their own, so a child
/// that writes much before it has read all its input cannot block on a full pipe.
fn run(
    python: &Path,
    mut child: Child,
    input: Vec<u8>,
    limit: Duration,
) -> Result<(ExitStatus, Vec<u8>, Vec<u8>), Error> {
    let stdin = child.stdin.take();
    let writer = std::thread::spawn(move || {
        if let Some(mut stdin) = stdin {
            // A child that exits early closes the pipe: its status says why.
            let _ = stdin.write_all(&input);
        }
    });
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut pipe) = pipe {
                let _ = pipe.read_to_end(&mut bytes);
            }
            bytes
        })
    };
    let stdout = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    // Blocked on the child's exit, up to the limit.
    let status = match crate::child::exit_within(&mut child, limit) {
        Ok(Some(status)) => status,
        Ok(None) => {
            let _ = child.kill();
            let _ = child.wait();
            return Err(Error::Timeout(limit.as_secs_f64()));
        }
        Err(source) => {
            let _ = child.kill();
            let _ = child.wait();
            return Err(Error::Spawn {
                python: python.to_owned(),
                source,
            });
        }
    };
    let _ = writer.join();
    let stdout = stdout.join().unwrap_or_default();
    let stderr = stderr.join().unwrap_or_default();
    Ok((status, stdout, stderr))
}

/// The recording's samples at [`RATE`]: as they are if already there, else through
/// GStreamer's audioresample.
pub fn at_16k(recording: &Recording) -> Result<Vec<i16>, Error> {
    if recording.sample_rate == RATE {
        return Ok(recording.samples.clone());
    }
    let failed = |e: &dyn std::fmt::Display| Error::Resample(e.to_string());
    gst::init().map_err(|e| failed(&e))?;
    let caps = |rate: u32| {
        gst_audio::AudioCapsBuilder::new_interleaved()
            .format(gst_audio::AudioFormat::S16le)
            .channels(1)
            .rate(rate as i32)
            .build()
    };
    let src = gst_app::AppSrc::builder()
        .caps(&caps(recording.sample_rate))
        .format(gst::Format::Time)
        .build();
    let resample = gst::ElementFactory::make("audioresample")
        .build()
        .map_err(|e| failed(&format!("no audioresample element: {e}")))?;
    let sink = gst_app::AppSink::builder()
        .caps(&caps(RATE))
        .sync(false)
        .build();
    let pipeline = gst::Pipeline::new();
    pipeline
        .add_many([
            src.upcast_ref::<gst::Element>(),
            &resample,
            sink.upcast_ref(),
        ])
        .map_err(|e| failed(&e))?;
    gst::Element::link_many([
        src.upcast_ref::<gst::Element>(),
        &resample,
        sink.upcast_ref(),
    ])
    .map_err(|e| failed(&e))?;
    pipeline
        .set_state(gst::State::Playing)
        .map_err(|e| failed(&e))?;
    let bytes: Vec<u8> = recording
        .samples
        .iter()
        .flat_map(|s| s.to_le_bytes())
        .collect();
    let mut buffer = gst::Buffer::from_mut_slice(bytes);
    if let Some(b) = buffer.get_mut() {
        b.set_pts(gst::ClockTime::ZERO);
    }
    let pushed = src.push_buffer(buffer).map_err(|e| failed(&e));
    let _ = src.end_of_stream();
    let mut out = Vec::with_capacity(recording.samples.len() * RATE as usize / 44100 + 1);
    let result = pushed.and_then(|_| {
        while let Ok(sample) = sink.pull_sample() {
            if let Some(buffer) = sample.buffer() {
                let map = buffer.map_readable().map_err(|e| failed(&e))?;
                out.extend(
                    map.chunks_exact(2)
                        .map(|b| i16::from_le_bytes([b[0], b[1]])),
                );
            }
        }
        Ok(())
    });
    let error = pipeline.bus().and_then(|bus| {
        bus.iter_filtered(&[gst::MessageType::Error])
            .next()
            .and_then(|m| match m.view() {
                gst::MessageView::Error(e) => Some(e.error().to_string()),
                _ => None,
            })
    });
    let _ = pipeline.set_state(gst::State::Null);
    result?;
    match error {
        Some(detail) => Err(Error::Resample(detail)),
        None if out.is_empty() => Err(Error::Resample("it gave no samples".into())),
        None => Ok(out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phoneme::Phoneme;

    #[test]
    fn fillers_rest_and_the_phones_fill_the_audio() {
        let text = "0.000\t0.210\tSIL\n0.210\t0.300\tM\n0.300\t0.380\tAA\n\
                    0.380\t0.450\t+NSN+\n0.450\t0.520\tB\n0.520\t0.600\t+SPN+\n";
        let phones = phones(text, 0.8).unwrap();
        let shapes: Vec<Phoneme> = phones.iter().map(|p| p.phoneme).collect();
        assert_eq!(
            shapes,
            [
                Phoneme::Silence,
                Phoneme::M,
                Phoneme::Aa,
                Phoneme::Silence,
                Phoneme::B,
                Phoneme::Silence,
                Phoneme::Silence
            ]
        );
        assert!((phones.last().unwrap().end - 0.8).abs() < 1e-9);
        for w in phones.windows(2) {
            assert!((w[0].end - w[1].start).abs() < 1e-9);
        }
    }

    #[test]
    fn no_output_is_silence_and_garbage_is_one_sentence() {
        let silent = phones("", 1.5).unwrap();
        assert_eq!(silent.len(), 1);
        assert_eq!(silent[0].phoneme, Phoneme::Silence);
        let e = phones("Traceback (most recent call last):\n", 1.0).unwrap_err();
        assert!(matches!(e, Error::Garbage(_)), "{e}");
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = phones("0.0\t9.0\tAA\n", 1.0).unwrap_err();
        assert!(e.to_string().contains("longer than the audio"), "{e}");
    }

    #[test]
    fn resampled_to_16k_keeps_its_length() {
        let rate = 44100;
        let samples: Vec<i16> = (0..rate)
            .map(|i| (8000.0 * (i as f64 * 0.03).sin()) as i16)
            .collect();
        let out = at_16k(&Recording {
            sample_rate: rate,
            samples,
        })
        .unwrap();
        assert!(
            (out.len() as i64 - i64::from(RATE)).abs() < 100,
            "{}",
            out.len()
        );
        assert!(out.iter().any(|&s| s.abs() > 4000));
    }
}
