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
//! longer than [`LONGEST_SECONDS`] 413; a body slower than [`MIN_RATE`] 408; more than
//! [`UPLOADS`] recordings decoded at once, bodies beyond [`BUFFERED`] bytes held at once, or
//! `recognize` without the recognizer installed, 503.
//!
//! A slot is taken only once the whole body is in, so that clients which send slowly, or
//! not at all, hold none; what bodies being read hold is bounded by the bytes that came.
//! The files are written in a private folder named with the daemon's pid ([`Folder`]), so
//! that one a killed daemon leaves is removed by the next.

use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use hyper::StatusCode;
use hyper::body::{Bytes, Incoming};
use hyper::header::{self, HeaderMap, HeaderValue};
use serde_json::json;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::Control;
use super::Said;
use super::reply::{Reply, closing, error, next_data, read_body, refusal, reply};
use miketalk_core::input::truncated;
use miketalk_core::recording::{self, Decoding};

/// The largest form taken: a 10-minute WAV at 48 kHz is 55 MiB.
pub const RECORDING_LIMIT: usize = 64 * 1024 * 1024;
/// The longest recording taken, in seconds.
pub const LONGEST_SECONDS: u64 = 600;
/// Recordings decoded at once; what each holds in memory is bounded by the limits above.
pub const UPLOADS: usize = 2;
/// The bytes of bodies held at once on disk, read or being decoded: counted as they come,
/// so that a client which announces a large body but sends little holds little. Memory
/// holds a body only a chunk at a time.
pub const BUFFERED: usize = 4 * RECORDING_LIMIT;
/// The slowest a body may come, in bytes per second on average once [`GRACE`] has passed:
/// a client trickling bytes is cut off then, not after [`BODY_WITHIN`].
pub const MIN_RATE: u64 = 16 * 1024;
/// How long a body may come slower than [`MIN_RATE`] (a connection's slow start).
pub const GRACE: Duration = Duration::from_secs(10);
/// For a whole form's body, once its head is in.
const BODY_WITHIN: Duration = Duration::from_secs(120);
/// The most a value field (`phone_set`, `interrupt`…) may hold: each is a word.
const VALUE_LIMIT: u64 = 1024;
/// The most of a client's value echoed in a reply.
const ECHOED: usize = 40;
/// What the name of the daemon's folder of uploads starts with; then its pid, `-`, and
/// random characters.
const FOLDER_PREFIX: &str = "miketalk-upload-";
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

/// What the API needs to take recordings: the stream's audio rate, the slots that bound
/// how many are decoded at once, the bytes bodies may hold, and the folder for the files.
pub struct Recordings {
    rate: u32,
    slots: Arc<Semaphore>,
    buffered: Arc<Semaphore>,
    folder: PathBuf,
}

impl Recordings {
    /// Recordings for a stream whose audio runs at `rate`, written under `folder` (a
    /// [`Folder`]'s path).
    pub fn new(rate: u32, folder: PathBuf) -> Recordings {
        Recordings {
            rate,
            slots: Arc::new(Semaphore::new(UPLOADS)),
            buffered: Arc::new(Semaphore::new(BUFFERED)),
            folder,
        }
    }
}

/// The daemon's private folder for the files of the recordings it takes:
/// `$TMPDIR/miketalk-upload-PID-XXXXXX`, mode 0700, removed when dropped (the daemon
/// stops); those of daemons no longer running are removed when one is made.
pub struct Folder(tempfile::TempDir);

impl Folder {
    pub fn make() -> std::io::Result<Folder> {
        let prefix = format!("{FOLDER_PREFIX}{}-", std::process::id());
        let dir = tempfile::Builder::new()
            .prefix(&prefix)
            .rand_bytes(miketalk_core::leftovers::RANDOM_LEN)
            .permissions(std::fs::Permissions::from_mode(0o700))
            .tempdir()?;
        if let Some(parent) = dir.path().parent() {
            miketalk_core::leftovers::sweep(
                parent,
                miketalk_core::leftovers::Kind::Folder,
                |name| {
                    miketalk_core::leftovers::pid_in(
                        std::os::unix::ffi::OsStrExt::as_bytes(name),
                        FOLDER_PREFIX.as_bytes(),
                        b"",
                    )
                },
            );
        }
        Ok(Folder(dir))
    }

    pub fn path(&self) -> &Path {
        self.0.path()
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

/// Says the recording a form holds: reads it, then decodes it and queues it.
pub async fn say(
    recordings: &Recordings,
    control: &Control,
    headers: &HeaderMap,
    body: Incoming,
) -> Reply {
    let Some(boundary) = content_type(headers).and_then(|t| multer::parse_boundary(t).ok()) else {
        return error(
            StatusCode::BAD_REQUEST,
            "the form's Content-Type has no boundary",
        );
    };
    let folder = match FormFolder::make(&recordings.folder) {
        Ok(folder) => folder,
        Err(e) => {
            return error(
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("can't hold the recording: {e}"),
            );
        }
    };
    let (length, held) = match read_form(body, &recordings.buffered, &folder).await {
        Ok(read) => read,
        Err(reply) => return reply,
    };
    // Only now, with the whole body in: a client that never finishes sending holds no slot.
    let Ok(slot) = Arc::clone(&recordings.slots).try_acquire_owned() else {
        return busy(format!(
            "{UPLOADS} recordings are being taken: try again shortly"
        ));
    };
    let rate = recordings.rate;
    let runtime = tokio::runtime::Handle::current();
    // Parsing a form of tens of megabytes, and all that follows, off the API's one thread,
    // so that it keeps answering meanwhile.
    let made = tokio::task::spawn_blocking(move || {
        let _slot = slot;
        let large = length > TRIM_OVER;
        let made = runtime
            .block_on(Form::parse(&folder, boundary))
            .and_then(|form| {
                let interrupt = form.interrupt;
                form.ready(rate, &folder).map(|voiced| (voiced, interrupt))
            });
        drop(folder);
        drop(held);
        if large {
            super::trim();
        }
        made
    })
    .await;
    let (voiced, interrupt) = match made {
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
    match control.say(Said::Recording(Box::new(voiced.utterance)), interrupt) {
        Ok(id) => reply(
            StatusCode::ACCEPTED,
            json!({ "id": id, "seconds": seconds, "warnings": warnings }),
        ),
        Err(refused) => {
            let (code, message) = refusal(&refused);
            error(code, message)
        }
    }
}

/// A body over this many bytes is a large job: once it is done, the memory it took is
/// given back to the system ([`super::trim`]).
const TRIM_OVER: usize = 1024 * 1024;

/// A 503 that says to try again in a second, closing the connection.
fn busy(message: String) -> Reply {
    let mut reply = error(StatusCode::SERVICE_UNAVAILABLE, message);
    reply
        .headers_mut()
        .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
    closing(reply)
}

/// A form's whole body, of at most [`RECORDING_LIMIT`] bytes, in [`BODY_WITHIN`] and at
/// [`MIN_RATE`] on average after [`GRACE`], written to `folder`'s body file as it comes (so
/// that a body costs memory only a chunk at a time); its length, with the share of
/// `buffered` its bytes hold. Or the reply that refuses it.
async fn read_form(
    mut body: Incoming,
    buffered: &Arc<Semaphore>,
    folder: &FormFolder,
) -> Result<(usize, OwnedSemaphorePermit), Reply> {
    use std::io::Write;
    let unheld = |e: std::io::Error| {
        closing(error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("can't hold the recording: {e}"),
        ))
    };
    let mut file = folder.create(&folder.body()).map_err(unheld)?;
    let start = tokio::time::Instant::now();
    let deadline = start + BODY_WITHIN;
    let mut held = Arc::clone(buffered)
        .try_acquire_many_owned(0)
        .map_err(|_| busy("the recordings being sent fill the daemon: try again shortly".into()))?;
    let mut seen = 0usize;
    loop {
        // The moment the average rate falls below MIN_RATE, if nothing more comes.
        let slow_at = start + GRACE.max(Duration::from_secs_f64(seen as f64 / MIN_RATE as f64));
        let late = || {
            if slow_at < deadline {
                format!("the body came slower than {} KiB/s", MIN_RATE / 1024)
            } else {
                format!("the body did not come within {} s", BODY_WITHIN.as_secs())
            }
        };
        let until = slow_at.min(deadline);
        let Some(data) = next_data(&mut body, until, late).await? else {
            break;
        };
        seen += data.len();
        if seen > RECORDING_LIMIT {
            // Read on a little, so that closing does not reset the connection before the
            // client reads the 413.
            let _ = read_body(body, 0, Duration::from_secs(1)).await;
            let message = format!("the body is over {RECORDING_LIMIT} bytes");
            return Err(closing(error(StatusCode::PAYLOAD_TOO_LARGE, message)));
        }
        let more = u32::try_from(data.len())
            .ok()
            .and_then(|n| Arc::clone(buffered).try_acquire_many_owned(n).ok());
        let Some(more) = more else {
            return Err(busy(
                "the recordings being sent fill the daemon: try again shortly".into(),
            ));
        };
        held.merge(more);
        // A chunk at a time into the page cache: no wait worth a thread of its own.
        file.write_all(&data).map_err(unheld)?;
    }
    Ok((seen, held))
}

/// The private folder of one form (0700, in the daemon's): the body as it came, then each
/// file of the form under the field's name (`audio/NAME`, `timings/NAME`), all 0600;
/// removed when dropped.
struct FormFolder(tempfile::TempDir);

impl FormFolder {
    fn make(under: &Path) -> std::io::Result<FormFolder> {
        let make = || {
            tempfile::Builder::new()
                .prefix("form-")
                .permissions(std::fs::Permissions::from_mode(0o700))
                .tempdir_in(under)
                .map(FormFolder)
        };
        match make() {
            // A cleaner of old files in $TMPDIR (systemd-tmpfiles) may have removed the
            // daemon's folder while it idled: made again, as private.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                std::fs::DirBuilder::new().mode(0o700).create(under)?;
                make()
            }
            made => made,
        }
    }

    fn path(&self) -> &Path {
        self.0.path()
    }

    fn body(&self) -> PathBuf {
        self.path().join("body")
    }

    /// A new file at `path`, 0600 whatever the umask.
    fn create(&self, path: &Path) -> std::io::Result<std::fs::File> {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
    }

    /// Where the form's file of field `field`, sent as `name`, is written.
    fn part(&self, field: &str, name: &str) -> std::io::Result<PathBuf> {
        let dir = self.path().join(field);
        std::fs::DirBuilder::new().mode(0o700).create(&dir)?;
        Ok(dir.join(name))
    }
}

/// The body file read back a chunk at a time, as the stream the form parser takes.
fn chunks(
    file: std::fs::File,
) -> impl futures_util::Stream<Item = std::io::Result<Bytes>> + Send + 'static {
    use std::io::Read;
    const CHUNK: usize = 64 * 1024;
    futures_util::stream::unfold(Some(file), |file| async move {
        let mut file = file?;
        let mut chunk = vec![0u8; CHUNK];
        match file.read(&mut chunk) {
            Ok(0) => None,
            Ok(n) => {
                chunk.truncate(n);
                Some((Ok(Bytes::from(chunk)), Some(file)))
            }
            Err(e) => Some((Err(e), None)),
        }
    })
}

/// A file the form holds: where it was written, named as sent (made safe).
struct Part {
    path: PathBuf,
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
    /// The form in `folder`'s body, its files written beside it; the status and sentence
    /// that refuse it.
    async fn parse(folder: &FormFolder, boundary: String) -> Result<Form, (StatusCode, String)> {
        let unheld = |e: std::io::Error| {
            (
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("can't hold the recording: {e}"),
            )
        };
        let body = folder.body();
        let stream = chunks(std::fs::File::open(&body).map_err(unheld)?);
        let form = Form::parse_from(stream, boundary, folder).await;
        // Its parts are written: the body's disk goes back before the decoding.
        let _ = std::fs::remove_file(&body);
        form
    }

    /// The form `stream` carries, its files written in `folder`; the status and sentence
    /// that refuse it (400 for what is wrong with the form).
    async fn parse_from(
        stream: impl futures_util::Stream<Item = std::io::Result<Bytes>> + Send + 'static,
        boundary: String,
        folder: &FormFolder,
    ) -> Result<Form, (StatusCode, String)> {
        use std::io::Write;
        let unheld = |e: std::io::Error| {
            (
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("can't hold the recording: {e}"),
            )
        };
        let wrong = |message: String| (StatusCode::BAD_REQUEST, message);
        let values_limit = FIELDS[2..]
            .iter()
            .fold(multer::SizeLimit::new(), |limit, name| {
                limit.for_field(*name, VALUE_LIMIT)
            });
        let constraints = multer::Constraints::new().size_limit(values_limit);
        let mut multipart = multer::Multipart::with_constraints(stream, boundary, constraints);
        let mut files: [Option<Part>; 2] = [None, None];
        let mut values: [Option<String>; 4] = [None, None, None, None];
        let bad = |e: multer::Error| match e {
            multer::Error::FieldSizeExceeded { field_name, .. } => format!(
                "the field {} is over {}: it is one word",
                truncated(field_name.as_deref().unwrap_or_default(), ECHOED),
                miketalk_core::input::bytes(VALUE_LIMIT)
            ),
            e => truncated(&format!("the body is not a valid form ({e})"), 200),
        };
        let bad = |e: multer::Error| wrong(bad(e));
        while let Some(field) = multipart.next_field().await.map_err(bad)? {
            let name = field.name().unwrap_or_default().to_owned();
            let Some(at) = FIELDS.iter().position(|f| *f == name) else {
                return Err(wrong(format!(
                    "the form has a field {:?}: its fields are {}",
                    truncated(&name, ECHOED),
                    FIELDS.join(", ")
                )));
            };
            // `name` is one of FIELDS from here on: safe to echo whole.
            let twice = || wrong(format!("the form has two fields {name}"));
            if at < 2 {
                if files[at].is_some() {
                    return Err(twice());
                }
                let file_name = safe_name(field.file_name().unwrap_or_default(), &name);
                let path = folder.part(&name, &file_name).map_err(unheld)?;
                let mut file = folder.create(&path).map_err(unheld)?;
                let mut field = field;
                while let Some(chunk) = field.chunk().await.map_err(bad)? {
                    file.write_all(&chunk).map_err(unheld)?;
                }
                files[at] = Some(Part { path });
            } else {
                let bytes = field.bytes().await.map_err(bad)?;
                let text = String::from_utf8(bytes.to_vec())
                    .map_err(|_| wrong(format!("the field {name} is not UTF-8 text")))?;
                if values[at - 2].replace(text.trim().to_owned()).is_some() {
                    return Err(twice());
                }
            }
        }
        let [audio, timings] = files;
        let [timings_format, phone_set, interrupt, recognize] = values;
        let audio = audio.ok_or_else(|| {
            wrong(
                "the form has no audio: send the recording as its field audio \
                 (a text is sent as JSON)"
                    .to_owned(),
            )
        })?;
        let (interrupt, recognize) = (
            switch("interrupt", interrupt).map_err(wrong)?,
            switch("recognize", recognize).map_err(wrong)?,
        );
        if recognize && timings.is_some() {
            return Err(wrong(
                "the form has both timings and recognize: the phones come from one".into(),
            ));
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

    /// The recording made ready at `rate`, from the form's files in its private folder
    /// (the decoder seeks in its input; the timing reader tells a format by its file's
    /// name); or the status and sentence that refuse it, naming the files as they were sent.
    fn ready(
        self,
        rate: u32,
        folder: &FormFolder,
    ) -> Result<recording::Voiced, (StatusCode, String)> {
        let audio = self.audio.path.clone();
        let timings = self.timings.as_ref().map(|t| t.path.clone());
        // A name cut with a count is no name: the sentence that refuses it echoes the cut.
        let format = self
            .timings_format
            .as_deref()
            .map(|name| miketalk_core::timings::Format::from_name(&truncated(name, ECHOED)))
            .transpose()
            .map_err(|e| (StatusCode::BAD_REQUEST, e.to_string()))?;
        let set = self
            .phone_set
            .as_deref()
            .map(|name| miketalk_core::phoneme::PhoneSet::named(&truncated(name, ECHOED)))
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
            let phones = miketalk_core::recognize::recognize(&recording).map_err(|e| {
                use miketalk_core::recognize::Error as E;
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
        Some(other) => Err(format!(
            "{name} is true or false, not {:?}",
            truncated(other, ECHOED)
        )),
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
    use std::io::Write;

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

    /// The form `body` makes, parsed from a folder of its own as the daemon does; the
    /// folder is kept for the parts' files.
    fn parse(body: Vec<u8>) -> (Result<Form, String>, tempfile::TempDir) {
        let under = tempfile::tempdir().unwrap();
        let folder = FormFolder::make(under.path()).unwrap();
        folder
            .create(&folder.body())
            .unwrap()
            .write_all(&body)
            .unwrap();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let form = runtime.block_on(Form::parse(&folder, "B".into()));
        // The body is gone once its parts are written.
        assert!(!folder.body().exists());
        std::mem::forget(folder);
        (form.map_err(|(_, message)| message), under)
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
        let (form, under) = parse(body.into_bytes());
        // Held by the form's paths, read in the test.
        std::mem::forget(under);
        form
    }

    #[test]
    fn a_form_says_its_fields_or_what_is_wrong() {
        let f = form(&[
            ("audio", Some("../a.wav"), "RIFF"),
            ("timings", Some("a.lab"), "0 1 m"),
            ("interrupt", None, "true"),
        ])
        .unwrap();
        let name = |p: &Part| p.path.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(name(&f.audio), "a.wav");
        assert_eq!(std::fs::read(&f.audio.path).unwrap(), b"RIFF");
        assert_eq!(f.timings.as_ref().map(name).as_deref(), Some("a.lab"));
        assert_eq!(
            std::fs::read_to_string(&f.timings.as_ref().unwrap().path).unwrap(),
            "0 1 m"
        );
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
        let (broken, _under) = parse(b"--B\r\nnot a part".to_vec());
        assert!(broken.err().unwrap().contains("not a valid form"));
    }
}
