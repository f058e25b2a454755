//! WHEP (the IETF's WebRTC-HTTP Egress Protocol) viewers of the live stream. A viewer posts
//! an SDP offer to the control API and gets the answer with every ICE candidate in it (no
//! trickle); its session ([`super::session::Session`]) is then sent the stream's one
//! encoding, each viewer joining where the stream is, on a key frame asked for as it
//! connects.
//!
//! The control API answers offers, so that WHEP shares the API's address, token and
//! limits. Sessions end when the viewer says so (`DELETE` on its resource), when its ICE or
//! DTLS fails (a viewer gone without a word: the keepalives [`super::Ice`] turns on time
//! out), or when it has not connected within [`Settings::connect_within`] of its answer.
//! Sessions are taken down on a thread of their own, the reaper's, never on the GStreamer
//! thread that tells of their end.

use std::collections::HashMap;
use std::io::Read;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, Weak};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_sdp as gst_sdp;

use super::sdp;
use super::session::{Event, Session};
use super::sink::WebrtcSink;

/// What bounds the viewers.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Viewers at once; beyond, an offer is refused.
    pub viewers: usize,
    /// From an offer to its answer (ICE gathering included).
    pub answer_within: Duration,
    /// From an answer to a connected session; then the session ends.
    pub connect_within: Duration,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            viewers: 64,
            answer_within: Duration::from_secs(20),
            connect_within: Duration::from_secs(15),
        }
    }
}

/// Why an offer gets no answer.
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    #[error("the body is not an SDP offer: {0}")]
    Malformed(String),
    #[error("the offer has nothing this stream can answer: {0}")]
    NoCommonCodec(String),
    #[error("the offer asks for more than a viewer takes: {0}")]
    TooLarge(String),
    #[error("the offer could not be answered: {0}")]
    Unanswerable(String),
    #[error("there are {0} viewers already, as many as this daemon takes: try again later")]
    Full(usize),
    #[error("the stream did not answer within {0} s: try again")]
    Late(u64),
}

/// An answered offer.
pub struct Answer {
    /// The session's id, the last part of its resource's path.
    pub id: String,
    pub sdp: String,
}

/// The WHEP viewers of one `miketalkwebrtcsink`.
pub struct Whep {
    shared: Arc<Shared>,
    settings: Settings,
    /// Dropped to stop the reaper.
    stop: Option<crossbeam_channel::Sender<()>>,
    reaper: Option<std::thread::JoinHandle<()>>,
}

#[derive(Default)]
struct Viewer {
    /// Its session, once made.
    session: Option<Session>,
    /// By when the session must be connected; None before its answer and once it is.
    connect_by: Option<Instant>,
}

/// What the reaper hears.
enum Note {
    /// A session to take down.
    End(Option<Session>),
    /// A deadline to connect was set or cleared: the reaper looks again.
    Changed,
}

struct Shared {
    sink: WebrtcSink,
    viewers: Mutex<HashMap<String, Viewer>>,
    /// Sessions started since the daemon started.
    started: AtomicU64,
    notes: crossbeam_channel::Sender<Note>,
}

impl Shared {
    fn viewers(&self) -> MutexGuard<'_, HashMap<String, Viewer>> {
        self.viewers.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Forgets viewer `id` and has the reaper take its session down; whether it was there.
    fn end(&self, id: &str) -> bool {
        let viewer = self.viewers().remove(id);
        let known = viewer.is_some();
        self.retire(viewer.and_then(|v| v.session));
        known
    }

    /// Has `session` taken down off the calling thread, which may be one of its own: by
    /// the reaper, or, once the reaper is gone, by a thread of its own.
    fn retire(&self, session: Option<Session>) {
        if let Err(crossbeam_channel::SendError(Note::End(Some(session)))) =
            self.notes.send(Note::End(session))
        {
            take_down(session);
        }
    }

    fn event(&self, id: &str, event: Event) {
        match event {
            Event::Connected => {
                if let Some(viewer) = self.viewers().get_mut(id) {
                    viewer.connect_by = None;
                }
                tracing::info!("WHEP viewer {id} connected");
                let _ = self.notes.send(Note::Changed);
            }
            Event::Gone(why) => {
                if self.end(id) {
                    tracing::info!("WHEP viewer {id} is gone: {why}");
                }
            }
        }
    }
}

impl Whep {
    /// Serves WHEP viewers from `sink`, a `miketalkwebrtcsink` without a WHIP endpoint.
    pub fn attach(sink: &gst::Element, settings: Settings) -> Option<Whep> {
        let sink = sink.downcast_ref::<WebrtcSink>()?.clone();
        let (notes, heard) = crossbeam_channel::unbounded::<Note>();
        let shared = Arc::new(Shared {
            sink,
            viewers: Mutex::default(),
            started: AtomicU64::new(0),
            notes,
        });
        let (stop, stopped) = crossbeam_channel::bounded::<()>(0);
        let reaper = {
            let shared = Arc::downgrade(&shared);
            std::thread::Builder::new()
                .name("whep".into())
                .spawn(move || reap(&shared, &heard, &stopped))
                .expect("a thread")
        };
        Some(Whep {
            shared,
            settings,
            stop: Some(stop),
            reaper: Some(reaper),
        })
    }

    /// Answers `offer`, an SDP offer as a WHEP player posts it.
    pub async fn offer(&self, offer: &[u8]) -> Result<Answer, Refusal> {
        let sdp = gst_sdp::SDPMessage::parse_buffer(offer)
            .map_err(|e| Refusal::Malformed(e.to_string()))?;
        if let Some(why) = sdp::malformed(&sdp) {
            return Err(Refusal::Malformed(why));
        }
        if let Some(why) = sdp::oversized(&sdp) {
            return Err(Refusal::TooLarge(why));
        }
        let sections = sdp::answer_sections(&sdp).map_err(Refusal::NoCommonCodec)?;
        let id = session_id();
        {
            let mut viewers = self.shared.viewers();
            if viewers.len() >= self.settings.viewers {
                return Err(Refusal::Full(viewers.len()));
            }
            self.shared.started.fetch_add(1, Ordering::Relaxed);
            viewers.insert(id.clone(), Viewer::default());
        }
        // Whatever becomes of this request (answered, refused, or dropped because the
        // player hung up), a session that is not answered is ended.
        let mut pending = Pending {
            shared: &self.shared,
            id: &id,
            answered: false,
        };
        let deadline = Instant::now() + self.settings.answer_within;
        let shared = Arc::clone(&self.shared);
        let session_id = id.clone();
        let connect_within = self.settings.connect_within;
        let answered = tokio::task::spawn_blocking(move || {
            answer(
                &shared,
                &session_id,
                sdp,
                &sections,
                deadline,
                connect_within,
            )
        })
        .await
        .map_err(|e| Refusal::Unanswerable(e.to_string()))?;
        let sdp = answered.map_err(|why| {
            if Instant::now() >= deadline {
                Refusal::Late(self.settings.answer_within.as_secs())
            } else {
                Refusal::Unanswerable(why)
            }
        })?;
        pending.answered = true;
        drop(pending);
        Ok(Answer { id, sdp })
    }

    /// Ends session `id`, as its viewer asks; whether there was one.
    pub fn end(&self, id: &str) -> bool {
        self.shared.end(id)
    }

    /// How many viewers are watching or joining.
    pub fn viewers(&self) -> usize {
        self.shared.viewers().len()
    }

    /// How many sessions have started, ended or not.
    pub fn sessions(&self) -> u64 {
        self.shared.started.load(Ordering::Relaxed)
    }
}

impl Drop for Whep {
    fn drop(&mut self) {
        self.stop.take();
        if let Some(reaper) = self.reaper.take() {
            let _ = reaper.join();
        }
    }
}

/// Makes viewer `id`'s session and its answer to `offer`; the session is the viewer's
/// from then on, or taken down if the viewer is gone already.
fn answer(
    shared: &Arc<Shared>,
    id: &str,
    offer: gst_sdp::SDPMessage,
    sections: &[sdp::Section],
    deadline: Instant,
    connect_within: Duration,
) -> Result<String, String> {
    let weak = Arc::downgrade(shared);
    let viewer = id.to_owned();
    let events = move |event| {
        if let Some(shared) = weak.upgrade() {
            shared.event(&viewer, event);
        }
    };
    let feed = shared.sink.feed();
    let session = Session::new(&feed, sections, &shared.sink.ice(), events)?;
    let answer = session.answer(offer, deadline);
    let mut viewers = shared.viewers();
    match viewers.get_mut(id) {
        Some(viewer) => {
            viewer.session = Some(session);
            if answer.is_ok() {
                viewer.connect_by = Some(Instant::now() + connect_within);
            }
            drop(viewers);
            let _ = shared.notes.send(Note::Changed);
        }
        None => {
            drop(viewers);
            shared.retire(Some(session));
            return Err("the viewer was gone before its answer".into());
        }
    }
    answer
}

/// Takes `session` down on a thread of its own.
fn take_down(session: Session) {
    let _ = std::thread::Builder::new()
        .name("whep-end".into())
        .spawn(move || drop(session));
}

impl Drop for Shared {
    fn drop(&mut self) {
        // The last reference may go on a GStreamer thread of one of the sessions.
        let viewers = std::mem::take(self.viewers.get_mut().unwrap_or_else(|e| e.into_inner()));
        for session in viewers.into_values().filter_map(|v| v.session) {
            take_down(session);
        }
    }
}

/// Ends an unanswered session when its request goes.
struct Pending<'a> {
    shared: &'a Shared,
    id: &'a str,
    answered: bool,
}

impl Drop for Pending<'_> {
    fn drop(&mut self) {
        if !self.answered {
            self.shared.end(self.id);
        }
    }
}

/// Takes down the sessions that end, and ends those not connected in time, until `stop`
/// closes.
fn reap(
    shared: &Weak<Shared>,
    notes: &crossbeam_channel::Receiver<Note>,
    stop: &crossbeam_channel::Receiver<()>,
) {
    // When to give memory back: a moment after the last session went, and again later
    // for what its last threads freed.
    let mut trims: Vec<Instant> = Vec::new();
    loop {
        let now = Instant::now();
        if trims.first().is_some_and(|at| *at <= now) && notes.is_empty() {
            trims.remove(0);
            give_back_memory();
        }
        let Some(alive) = shared.upgrade() else {
            return;
        };
        let (late, waiting): (Vec<_>, Vec<_>) = alive
            .viewers()
            .iter()
            .filter_map(|(id, v)| Some((id.clone(), v.connect_by?)))
            .partition(|(_, by)| *by <= now);
        for (id, _) in late {
            tracing::info!("WHEP viewer {id} did not connect in time");
            alive.end(&id);
        }
        drop(alive);
        let next = trims
            .first()
            .copied()
            .into_iter()
            .chain(waiting.into_iter().map(|(_, by)| by))
            .min();
        let due = next.map_or_else(crossbeam_channel::never, crossbeam_channel::at);
        crossbeam_channel::select! {
            recv(notes) -> note => match note {
                Err(_) => return,
                Ok(Note::Changed) => {}
                Ok(Note::End(session)) => {
                    if session.is_some() {
                        // Its pipeline stops here, off the thread that told of its end.
                        drop(session);
                        let now = Instant::now();
                        trims = TRIMS.iter().map(|after| now + *after).collect();
                    }
                }
            },
            recv(due) -> _ => {}
            recv(stop) -> _ => return,
        }
    }
}

/// When memory is given back after the last session ended.
const TRIMS: [Duration; 2] = [Duration::from_secs(2), Duration::from_secs(10)];

/// Returns the heap's free pages to the system once sessions are gone. Each session's
/// threads allocate from malloc arenas of their own, and glibc keeps the pages they freed
/// until asked for them.
fn give_back_memory() {
    // SAFETY: malloc_trim only walks glibc's own heaps; it has no arguments to get wrong.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// A new session's id: 128 random bits in hex, so that one viewer can't guess another's.
fn session_id() -> String {
    let mut bits = [0u8; 16];
    if let Err(e) = std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut bits)) {
        // Never on Linux; the clock then still makes ids unique, if guessable.
        tracing::warn!("no random bits ({e}); session ids from the clock");
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        bits = nanos.to_le_bytes();
    }
    bits.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_ids_are_128_bits_and_differ() {
        let (a, b) = (session_id(), session_id());
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
