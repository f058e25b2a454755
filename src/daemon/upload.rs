//! A recording said through the control API: `POST /v1/say` with a `multipart/form-data`
//! body, as `curl -F audio=@speech.wav -F timings=@speech.TextGrid` and a browser's
//! `FormData` send it. The fields: `audio` (the recording, any audio GStreamer decodes),
//! and optionally `timings` (a timing file of any format `say --timings` reads),
//! `timings_format`, `phone_set`, `recognize` (`true`: the phones are recognized, as
//! `say --recognize` does) and `interrupt` (`true` or `false`).
//!
//! The recording is decoded at the stream's audio rate, on a blocking thread so that the
//! API keeps answering, and queued like a text; its audio is played as it is. A 202 gives
//! its id, length and the timing file's warnings. Bad input is a 4xx with one sentence:
//! a form that is not one, or lacks its audio, 400; timings that can't be read 400 (with
//! the line); audio GStreamer cannot decode 415; a body over [`RECORDING_LIMIT`] or audio
//! longer than [`LONGEST_SECONDS`] 413; more than [`UPLOADS`] recordings at once, or
//! `recognize` without the recognizer installed, 503.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use hyper::StatusCode;
use hyper::body::{Bytes, Incoming};
use hyper::header::{self, HeaderMap, HeaderValue};
use serde_json::json;
use tokio::sync::Semaphore;

use super::Said;
use super::http::{Api, Reply, error, read_body, reply};
use crate::recording::{self, Decoding};

/// The largest form taken: a 10-minute WAV at 48 kHz is 55 MiB.
pub const RECORDING_LIMIT: usize = 64 * 1024 * 1024;
/// The longest recording taken, in seconds.
pub const LONGEST_SECONDS: u64 = 600;
/// Recordings read or decoded at once; what each holds in memory is bounded by the limits
/// above.
pub const UPLOADS: usize = 2;
/// For a whole form's body, once its head is in.
const BODY_WITHIN: Duration = Duration::from_secs(120);
/// For decoding one recording.
const DECODE_WITHIN: Duration = Duration::from_secs(60);
/// The fields a form may have.
const FIELDS: [&str; 6] = [
    "audio",
    "timings",
    "timings_format",
    "phone_set",
    "interrupt",
    "recognize",
];

/// What the API needs to take recordings: the stream's audio rate, and the slots that
/// bound how many are taken at once.
pub struct Recordings {
    rate: u32,
    slots: Arc<Semaphore>,
}

impl Recordings {
    /// Recordings for a stream whose audio runs at `rate`.
    pub fn new(rate: u32) -> Recordings {
        Recordings {
            rate,
            slots: Arc::new(Semaphore::new(UPLOADS)),
        }
    }
}

/// Whether the request's body is a form (which says a recording) rather than JSON.
pub fn is_form(headers: &HeaderMap) -> bool {
    content_type(headers).is_some_and(|t| {
        t.split(';')
            .next()
            .is_some_and(|m| m.trim().eq_ignore_ascii_case("multipart/form-data"))
    })
}

fn content_type(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
}

/// Says the recording a form holds: reads it, decodes it and queues it.
pub async fn say(api: &Api, headers: &HeaderMap, body: Incoming) -> Reply {
    let Some(boundary) = content_type(headers).and_then(|t| multer::parse_boundary(t).ok()) else {
        return error(
            StatusCode::BAD_REQUEST,
            "the form's Content-Type has no boundary",
        );
    };
    let Ok(slot) = Arc::clone(&api.recordings.slots).try_acquire_owned() else {
        let mut reply = error(
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{UPLOADS} recordings are being taken: try again shortly"),
        );
        reply
            .headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        return super::http::closing(reply);
    };
    let bytes = match read_body(body, RECORDING_LIMIT, BODY_WITHIN).await {
        Ok(b) => b,
        Err(reply) => return reply,
    };
    let form = match Form::parse(bytes, boundary).await {
        Ok(f) => f,
        Err(message) => return error(StatusCode::BAD_REQUEST, message),
    };
    let interrupt = form.interrupt;
    let rate = api.recordings.rate;
    let made = tokio::task::spawn_blocking(move || {
        let _slot = slot;
        form.ready(rate)
    })
    .await;
    let voiced = match made {
        Ok(Ok(v)) => v,
        Ok(Err((code, message))) => return error(code, message),
        Err(_) => {
            return error(
                StatusCode::INTERNAL_SERVER_ERROR,
                "decoding the recording failed",
            );
        }
    };
    let seconds = voiced.utterance.duration();
    let warnings: Vec<String> = voiced
        .warnings
        .iter()
        .map(|(file, w)| format!("{file}: {w}"))
        .collect();
    match api
        .control
        .say(Said::Recording(Box::new(voiced.utterance)), interrupt)
    {
        Ok(id) => reply(
            StatusCode::ACCEPTED,
            json!({ "id": id, "seconds": seconds, "warnings": warnings }),
        ),
        Err(refused) => {
            let (code, message) = super::http::refusal(&refused);
            error(code, message)
        }
    }
}

/// A file the form holds: its name as sent (made safe) and its bytes.
struct Part {
    name: String,
    bytes: Bytes,
}

/// What a form says.
struct Form {
    audio: Part,
    timings: Option<Part>,
    timings_format: Option<String>,
    phone_set: Option<String>,
    interrupt: bool,
    recognize: bool,
}

impl Form {
    /// The form in `body`; a sentence for what is wrong with it.
    async fn parse(body: Vec<u8>, boundary: String) -> Result<Form, String> {
        let stream = futures_util::stream::once(async move {
            Ok::<Bytes, std::convert::Infallible>(Bytes::from(body))
        });
        let mut multipart = multer::Multipart::new(stream, boundary);
        let mut files: [Option<Part>; 2] = [None, None];
        let mut values: [Option<String>; 4] = [None, None, None, None];
        let bad = |e: multer::Error| format!("the body is not a valid form ({e})");
        while let Some(field) = multipart.next_field().await.map_err(bad)? {
            let name = field.name().unwrap_or_default().to_owned();
            let Some(at) = FIELDS.iter().position(|f| *f == name) else {
                return Err(format!(
                    "the form has a field {name:?}: its fields are {}",
                    FIELDS.join(", ")
                ));
            };
            let file_name = safe_name(field.file_name().unwrap_or_default(), &name);
            let bytes = field.bytes().await.map_err(bad)?;
            let taken = if at < 2 {
                files[at]
                    .replace(Part {
                        name: file_name,
                        bytes,
                    })
                    .is_some()
            } else {
                let text = String::from_utf8(bytes.to_vec())
                    .map_err(|_| format!("the field {name} is not UTF-8 text"))?;
                values[at - 2].replace(text.trim().to_owned()).is_some()
            };
            if taken {
                return Err(format!("the form has two fields {name}"));
            }
        }
        let [audio, timings] = files;
        let [timings_format, phone_set, interrupt, recognize] = values;
        let audio = audio.ok_or(
            "the form has no audio: send the recording as its field audio \
             (a text is sent as JSON)",
        )?;
        let (interrupt, recognize) = (
            switch("interrupt", interrupt)?,
            switch("recognize", recognize)?,
        );
        if recognize && timings.is_some() {
            return Err("the form has both timings and recognize: the phones come from one".into());
        }
        Ok(Form {
            audio,
            timings,
            timings_format,
            phone_set,
            interrupt,
            recognize,
        })
    }

    /// The recording made ready at `rate`, from files in a private temporary folder (the
    /// decoder seeks in its input; the timing reader tells a format by its file's name);
    /// or the status and sentence that refuse it, naming the files as they were sent.
    fn ready(self, rate: u32) -> Result<recording::Voiced, (StatusCode, String)> {
        let failed = |e: std::io::Error| {
            (
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("can't hold the recording: {e}"),
            )
        };
        let folder = tempfile::tempdir().map_err(failed)?;
        let write = |part: &Part, under: &str| -> std::io::Result<PathBuf> {
            let dir = folder.path().join(under);
            std::fs::create_dir(&dir)?;
            let path = dir.join(&part.name);
            std::fs::write(&path, &part.bytes)?;
            Ok(path)
        };
        let audio = write(&self.audio, "audio").map_err(failed)?;
        let timings = self
            .timings
            .as_ref()
            .map(|t| write(t, "timings"))
            .transpose()
            .map_err(failed)?;
        let format = self
            .timings_format
            .as_deref()
            .map(crate::timings::Format::from_name)
            .transpose()
            .map_err(|e| (StatusCode::BAD_REQUEST, e.to_string()))?;
        let set = self
            .phone_set
            .as_deref()
            .map(crate::phoneme::PhoneSet::named)
            .transpose()
            .map_err(|e| (StatusCode::BAD_REQUEST, e))?;
        let decoding = Decoding {
            rate: Some(rate),
            longest: Some(LONGEST_SECONDS),
            within: Some(DECODE_WITHIN),
        };
        let unfold = |text: String| unfold(&text, folder.path());
        if self.recognize {
            let recording = recording::decode_with(&audio, decoding)
                .map_err(|e| (status(&e), unfold(e.to_string())))?;
            let phones = crate::recognize::recognize(&recording).map_err(|e| {
                use crate::recognize::Error as E;
                let code = match &e {
                    E::NotInstalled { .. } => StatusCode::SERVICE_UNAVAILABLE,
                    E::Recording(e) => status(e),
                    _ => StatusCode::INTERNAL_SERVER_ERROR,
                };
                (code, unfold(e.to_string()))
            })?;
            return Ok(recording::Voiced {
                utterance: recording.utterance(phones),
                warnings: Vec::new(),
            });
        }
        let mut voiced =
            recording::voiced_with(&audio, timings.as_deref(), (format, set), decoding)
                .map_err(|e| (status(&e), unfold(e.to_string())))?;
        for (file, _) in &mut voiced.warnings {
            *file = unfold(std::mem::take(file));
        }
        Ok(voiced)
    }
}

/// A form's `true` or `false` field `name`; absent is false.
fn switch(name: &str, value: Option<String>) -> Result<bool, String> {
    match value.as_deref() {
        None | Some("false") => Ok(false),
        Some("true") => Ok(true),
        Some(other) => Err(format!("{name} is true or false, not {other:?}")),
    }
}

/// The status that refuses a recording for `e`.
fn status(e: &recording::Error) -> StatusCode {
    use recording::Error as E;
    match e {
        E::Timings(_) => StatusCode::BAD_REQUEST,
        E::NotAudio { .. } | E::Unsupported { .. } | E::Empty { .. } => {
            StatusCode::UNSUPPORTED_MEDIA_TYPE
        }
        E::TooLong { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        E::TooSlow { .. } => StatusCode::UNPROCESSABLE_ENTITY,
        E::Missing { .. } | E::Io { .. } | E::Pipeline { .. } => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// `text` with the private folder's paths back to the names the files were sent with.
fn unfold(text: &str, folder: &Path) -> String {
    let mut text = text.to_owned();
    for under in ["audio", "timings"] {
        let prefix = format!("{}/", folder.join(under).display());
        text = text.replace(&prefix, "");
    }
    text
}

/// A file name as sent, made one safe path component: its last component, only letters,
/// digits, `.`, `-` and `_` kept, at most 100 bytes, never hidden; `field` if nothing is
/// left.
fn safe_name(sent: &str, field: &str) -> String {
    let last = sent.rsplit(['/', '\\']).next().unwrap_or_default();
    let kept: String = last
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
        .take(100)
        .collect();
    let kept = kept.trim_start_matches('.');
    if kept.is_empty() {
        field.to_owned()
    } else {
        kept.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_as_sent_are_one_safe_component() {
        assert_eq!(safe_name("../../etc/passwd", "audio"), "passwd");
        assert_eq!(safe_name("C:\\x\\speech.wav", "audio"), "speech.wav");
        assert_eq!(safe_name("..", "audio"), "audio");
        assert_eq!(safe_name(".hidden.TextGrid", "timings"), "hidden.TextGrid");
        assert_eq!(safe_name("a b;$(rm).lab", "timings"), "abrm.lab");
        assert_eq!(safe_name("", "timings"), "timings");
        assert_eq!(safe_name(&"x".repeat(300), "audio").len(), 100);
    }

    #[test]
    fn a_form_is_told_by_its_content_type() {
        let mut h = HeaderMap::new();
        assert!(!is_form(&h));
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("Multipart/Form-Data; boundary=x"),
        );
        assert!(is_form(&h));
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        assert!(!is_form(&h));
    }

    fn form(parts: &[(&str, Option<&str>, &str)]) -> Result<Form, String> {
        let mut body = String::new();
        for (name, file, value) in parts {
            body.push_str("--B\r\nContent-Disposition: form-data; name=\"");
            body.push_str(name);
            body.push('"');
            if let Some(f) = file {
                body.push_str(&format!("; filename=\"{f}\""));
            }
            body.push_str("\r\n\r\n");
            body.push_str(value);
            body.push_str("\r\n");
        }
        body.push_str("--B--\r\n");
        let runtime = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        runtime.block_on(Form::parse(body.into_bytes(), "B".into()))
    }

    #[test]
    fn a_form_says_its_fields_or_what_is_wrong() {
        let f = form(&[
            ("audio", Some("../a.wav"), "RIFF"),
            ("timings", Some("a.lab"), "0 1 m"),
            ("interrupt", None, "true"),
        ])
        .unwrap();
        assert_eq!(f.audio.name, "a.wav");
        assert_eq!(f.timings.as_ref().map(|t| t.name.as_str()), Some("a.lab"));
        assert!(f.interrupt);
        let e = |parts: &[(&str, Option<&str>, &str)]| form(parts).err().unwrap();
        assert!(e(&[("timings", Some("a.lab"), "x")]).contains("no audio"));
        assert!(e(&[("audio", None, "x"), ("text", None, "hi")]).contains("field \"text\""));
        assert!(e(&[("audio", None, "x"), ("audio", None, "y")]).contains("two fields audio"));
        assert!(e(&[("audio", None, "x"), ("interrupt", None, "yes")]).contains("true or false"));
        assert!(
            e(&[
                ("audio", None, "x"),
                ("timings", Some("a.lab"), "0 1 m"),
                ("recognize", None, "true")
            ])
            .contains("both timings and recognize")
        );
        let broken = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap()
            .block_on(Form::parse(b"--B\r\nnot a part".to_vec(), "B".into()));
        assert!(broken.err().unwrap().contains("not a valid form"));
    }
}
