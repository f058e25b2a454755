//! WHEP (the IETF's WebRTC-HTTP Egress Protocol) viewers of the live stream. A viewer posts
//! an SDP offer to the control API and gets the answer with every ICE candidate in it (no
//! trickle); `webrtcsink` then streams to it, each viewer joining where the stream is.
//!
//! `webrtcsink` takes its sessions from a signaller. Ours is fed by the control API
//! instead of by a server of its own, so that WHEP shares the API's address, token and
//! limits. Sessions end when the viewer says so (`DELETE` on its resource), when its ICE or
//! DTLS fails (a viewer gone without a word: the keepalives [`super::Ice`] turns on time
//! out), or when it has not connected within [`Settings::connect_within`] of its answer.
//!
//! A session is handed back to `webrtcsink` to end only once it has finished setting
//! itself up (its pipeline playing, its answer made, its candidates gathered). `webrtcsink`
//! 0.15 brings a new session up from tasks of its own: a session ended before that was
//! brought back up, and never went (a player that hangs up before its answer left ~1.6 MB
//! behind), or its teardown deadlocked with its negotiation, and with it every session.

use std::collections::HashMap;
use std::io::Read;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer_sdp as gst_sdp;
use gstreamer_webrtc as gst_webrtc;
use tokio::sync::oneshot;

/// What bounds the viewers.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Viewers at once; beyond, an offer is refused.
    pub viewers: usize,
    /// From an offer to its answer (ICE gathering included).
    pub answer_within: Duration,
    /// From an answer to a connected session; then the session ends.
    pub connect_within: Duration,
    /// How long an ended session may take to finish setting itself up before it is
    /// handed to `webrtcsink` to end anyway.
    pub settle_within: Duration,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            viewers: 64,
            answer_within: Duration::from_secs(20),
            connect_within: Duration::from_secs(15),
            settle_within: Duration::from_secs(30),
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

/// The WHEP viewers of one `webrtcsink`.
pub struct Whep {
    shared: Arc<Shared>,
    settings: Settings,
    /// Dropped to stop the reaper, which ends sessions off the threads that ask for it.
    stop: Option<crossbeam_channel::Sender<()>>,
    reaper: Option<std::thread::JoinHandle<()>>,
}

struct Viewer {
    /// Where the answer goes once ICE gathering is complete; taken then.
    answer: Option<oneshot::Sender<String>>,
    /// By when the session must be connected; None once it is.
    connect_by: Option<Instant>,
    /// The session's own pipeline in `webrtcsink`, once created.
    pipeline: Option<glib::WeakRef<gst::Pipeline>>,
}

/// What the reaper hears.
enum Note {
    /// A session to end, and its pipeline if it has one.
    End(String, Option<glib::WeakRef<gst::Pipeline>>),
    /// A session's webrtcbin changed state (gathering, ICE, connection), or its deadline
    /// to connect was set: what waits on it is looked at again.
    Changed,
}

struct Shared {
    viewers: Mutex<HashMap<String, Viewer>>,
    /// Sessions started since the daemon started.
    started: std::sync::atomic::AtomicU64,
    /// Sessions to end, and changes to look at.
    end: crossbeam_channel::Sender<Note>,
    signaller: Signaller,
}

impl Shared {
    fn viewers(&self) -> MutexGuard<'_, HashMap<String, Viewer>> {
        self.viewers.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Forgets session `id` and has the reaper end it in `webrtcsink`; whether it was there.
    fn end(&self, id: &str) -> bool {
        let viewer = self.viewers().remove(id);
        let known = viewer.is_some();
        let _ = self
            .end
            .send(Note::End(id.to_owned(), viewer.and_then(|v| v.pipeline)));
        known
    }

    /// Has the reaper look again at the sessions it waits on.
    fn changed(&self) {
        let _ = self.end.send(Note::Changed);
    }
}

impl Whep {
    /// Serves WHEP viewers from `sink`, a `webrtcsink` of a pipeline not yet playing.
    pub fn attach(sink: &gst::Element, settings: Settings) -> Whep {
        let (end, ends) = crossbeam_channel::unbounded::<Note>();
        let signaller: Signaller = glib::Object::new();
        let shared = Arc::new(Shared {
            viewers: Mutex::default(),
            started: Default::default(),
            end,
            signaller: signaller.clone(),
        });
        signaller
            .imp()
            .ended
            .set(Arc::downgrade(&shared))
            .unwrap_or_else(|_| unreachable!("a new signaller"));
        sink.set_property("signaller", &signaller);
        {
            let shared = Arc::downgrade(&shared);
            sink.connect("consumer-added", false, move |args| {
                if let (Some(shared), Ok(id), Ok(webrtcbin)) = (
                    shared.upgrade(),
                    args[1].get::<String>(),
                    args[2].get::<gst::Element>(),
                ) {
                    watch(&shared, id, &webrtcbin, settings.connect_within);
                }
                None
            });
        }
        {
            // Emitted from within `session-requested`, so before the session can end.
            let shared = Arc::downgrade(&shared);
            sink.connect("consumer-pipeline-created", false, move |args| {
                if let (Some(shared), Ok(id), Ok(pipeline)) = (
                    shared.upgrade(),
                    args[1].get::<String>(),
                    args[2].get::<gst::Pipeline>(),
                ) && let Some(viewer) = shared.viewers().get_mut(&id)
                {
                    viewer.pipeline = Some(pipeline.downgrade());
                }
                None
            });
        }
        let (stop, stopped) = crossbeam_channel::bounded::<()>(0);
        let reaper = {
            let shared = Arc::downgrade(&shared);
            std::thread::Builder::new()
                .name("whep".into())
                .spawn(move || reap(&shared, &ends, &stopped, &signaller, settings))
                .expect("a thread")
        };
        Whep {
            shared,
            settings,
            stop: Some(stop),
            reaper: Some(reaper),
        }
    }

    /// Answers `offer`, an SDP offer as a WHEP player posts it.
    pub async fn offer(&self, offer: &[u8]) -> Result<Answer, Refusal> {
        let sdp = gst_sdp::SDPMessage::parse_buffer(offer)
            .map_err(|e| Refusal::Malformed(e.to_string()))?;
        if let Some(why) = malformed(&sdp) {
            return Err(Refusal::Malformed(why));
        }
        if let Some(why) = oversized(&sdp) {
            return Err(Refusal::TooLarge(why));
        }
        if let Some(why) = unanswerable(&sdp) {
            return Err(Refusal::NoCommonCodec(why));
        }
        let id = session_id();
        let (tx, rx) = oneshot::channel();
        {
            let mut viewers = self.shared.viewers();
            if viewers.len() >= self.settings.viewers {
                return Err(Refusal::Full(viewers.len()));
            }
            self.shared
                .started
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            viewers.insert(
                id.clone(),
                Viewer {
                    answer: Some(tx),
                    connect_by: None,
                    pipeline: None,
                },
            );
        }
        // Whatever becomes of this request (answered, refused, or dropped because the
        // player hung up), a session that is not answered is ended.
        let mut pending = Pending {
            shared: &self.shared,
            id: &id,
            answered: false,
        };
        let offer =
            gst_webrtc::WebRTCSessionDescription::new(gst_webrtc::WebRTCSDPType::Offer, sdp);
        self.shared
            .signaller
            .emit_by_name::<()>("session-requested", &[&id, &id, &offer]);
        let sdp = match tokio::time::timeout(self.settings.answer_within, rx).await {
            Ok(Ok(sdp)) => sdp,
            Ok(Err(_)) => {
                return Err(Refusal::Unanswerable(
                    "webrtcsink ended the session (its log says why)".into(),
                ));
            }
            Err(_) => return Err(Refusal::Late(self.settings.answer_within.as_secs())),
        };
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
        self.shared
            .started
            .load(std::sync::atomic::Ordering::Relaxed)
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

/// Follows the webrtcbin of session `id`: its answer once ICE gathering is done, its end
/// when it fails or closes.
fn watch(shared: &Arc<Shared>, id: String, webrtcbin: &gst::Element, connect_within: Duration) {
    let weak = Arc::downgrade(shared);
    let session = id.clone();
    webrtcbin.connect_notify(Some("ice-gathering-state"), move |webrtcbin, _| {
        let state =
            webrtcbin.property::<gst_webrtc::WebRTCICEGatheringState>("ice-gathering-state");
        let Some(shared) = weak.upgrade() else { return };
        if state != gst_webrtc::WebRTCICEGatheringState::Complete {
            return;
        }
        let answer = webrtcbin
            .property::<Option<gst_webrtc::WebRTCSessionDescription>>("local-description")
            .and_then(|d| d.sdp().as_text().ok());
        let mut viewers = shared.viewers();
        let Some(viewer) = viewers.get_mut(&session) else {
            return;
        };
        match (viewer.answer.take(), answer) {
            (Some(tx), Some(sdp)) => {
                viewer.connect_by = Some(Instant::now() + connect_within);
                let _ = tx.send(sdp);
                drop(viewers);
                shared.changed();
            }
            (_, None) => {
                drop(viewers);
                shared.end(&session);
            }
            _ => {
                // Gathering done: a session ended while it gathered may be settled now.
                drop(viewers);
                shared.changed();
            }
        }
    });
    let weak = Arc::downgrade(shared);
    webrtcbin.connect_notify(Some("ice-connection-state"), move |_, _| {
        if let Some(shared) = weak.upgrade() {
            shared.changed();
        }
    });
    let weak = Arc::downgrade(shared);
    webrtcbin.connect_notify(Some("connection-state"), move |webrtcbin, _| {
        use gst_webrtc::WebRTCPeerConnectionState as S;
        let Some(shared) = weak.upgrade() else { return };
        match webrtcbin.property::<S>("connection-state") {
            S::Connected => {
                if let Some(viewer) = shared.viewers().get_mut(&id) {
                    viewer.connect_by = None;
                }
                tracing::info!("WHEP viewer {id} connected");
            }
            S::Failed | S::Closed => {
                tracing::info!("WHEP viewer {id} is gone");
                shared.end(&id);
            }
            _ => {}
        }
        shared.changed();
    });
}

/// Ends the sessions asked for, and those not connected in time, until `stop` closes.
fn reap(
    shared: &std::sync::Weak<Shared>,
    ends: &crossbeam_channel::Receiver<Note>,
    stop: &crossbeam_channel::Receiver<()>,
    signaller: &Signaller,
    settings: Settings,
) {
    // Sessions to end once their pipeline is up, and by when regardless.
    let mut unsettled: Vec<(String, glib::WeakRef<gst::Pipeline>, Instant)> = Vec::new();
    // When to give memory back: a moment after the last session ended, once webrtcsink has
    // torn it down (on threads of its own), and again later for what its last threads
    // freed. Trimming as soon as their pipelines were gone kept 61 of the 63 MB that 25
    // viewers took; 2 s later, 17.
    let mut trims: Vec<Instant> = Vec::new();
    let end = |id: &str, trims: &mut Vec<Instant>| {
        // webrtcsink takes the session down: its pipeline stops, its webrtcbin goes.
        signaller.emit_by_name::<bool>("session-ended", &[&id]);
        let now = Instant::now();
        *trims = TRIMS.iter().map(|after| now + *after).collect();
    };
    loop {
        // What is due: sessions settled (or out of time to), memory to give back, viewers
        // that did not connect in time; then a wait for the next note or the next deadline.
        let now = Instant::now();
        unsettled.retain(|(id, pipeline, by)| {
            let done = settled(id, pipeline) || *by <= now;
            if done {
                end(id, &mut trims);
            }
            !done
        });
        if trims.first().is_some_and(|at| *at <= now) && ends.is_empty() {
            trims.remove(0);
            give_back_memory();
        }
        let Some(alive) = shared.upgrade() else {
            return;
        };
        let (late, connect_by): (Vec<_>, Vec<_>) = alive
            .viewers()
            .iter()
            .filter_map(|(id, v)| Some((id.clone(), v.connect_by?)))
            .partition(|(_, by)| *by <= now);
        for (id, _) in late {
            tracing::info!("WHEP viewer {id} did not connect in time");
            alive.end(&id);
        }
        drop(alive);
        let next = unsettled
            .iter()
            .map(|(_, _, by)| *by)
            .chain(trims.first().copied())
            .chain(connect_by.into_iter().map(|(_, by)| by))
            .min();
        let due = next.map_or_else(crossbeam_channel::never, crossbeam_channel::at);
        crossbeam_channel::select! {
            recv(ends) -> note => match note {
                Err(_) => return,
                Ok(Note::Changed) => {}
                Ok(Note::End(id, pipeline)) => match pipeline {
                    Some(p) if !settled(&id, &p) => {
                        unsettled.push((id, p, Instant::now() + settings.settle_within));
                    }
                    _ => end(&id, &mut trims),
                },
            },
            recv(due) -> _ => {}
            recv(stop) -> _ => return,
        }
    }
}

/// When memory is given back after the last session ended.
const TRIMS: [Duration; 2] = [Duration::from_secs(2), Duration::from_secs(10)];

/// Whether session `id` is done setting itself up (or gone), so that ending it now ends
/// it for good: its pipeline playing, and its webrtcbin done with its answer.
fn settled(id: &str, pipeline: &glib::WeakRef<gst::Pipeline>) -> bool {
    let Some(pipeline) = pipeline.upgrade() else {
        return true;
    };
    // webrtcsink names it so.
    let webrtcbin = pipeline.by_name(&format!("webrtcbin-{id}"));
    pipeline.current_state() == gst::State::Playing
        && webrtcbin.is_some_and(|w| {
            w.property::<gst_webrtc::WebRTCICEGatheringState>("ice-gathering-state")
                == gst_webrtc::WebRTCICEGatheringState::Complete
        })
}

/// Returns the heap's free pages to the system once sessions are gone. Each session's
/// threads allocate from malloc arenas of their own, and glibc keeps the pages they freed
/// until asked for them.
fn give_back_memory() {
    // SAFETY: malloc_trim only walks glibc's own heaps; it has no arguments to get wrong.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Why `sdp` is not an offer at all, if it isn't.
fn malformed(sdp: &gst_sdp::SDPMessageRef) -> Option<String> {
    if sdp.version() != Some("0") {
        return Some("it does not begin with v=0".into());
    }
    if sdp.medias_len() == 0 {
        return Some("it has no media (m=) line".into());
    }
    None
}

/// The most sections of each kind an offer may have: one stream of video and one of audio
/// are what a viewer is sent (and a data channel, which some players add). Each section
/// costs webrtcsink a transceiver and its threads: a 60 KB offer of 270 sections took 800.
const MOST_SECTIONS: usize = 1;
/// The most ICE candidates an offer may carry in all: a browser offers a few per interface.
const MOST_CANDIDATES: usize = 64;

/// Why `sdp` asks for more than one viewer is given, if it does.
fn oversized(sdp: &gst_sdp::SDPMessageRef) -> Option<String> {
    let mut counts = [("video", 0), ("audio", 0), ("application", 0)];
    let mut candidates = 0;
    for media in sdp.medias() {
        let kind = media.media().unwrap_or("");
        match counts.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, n)) => *n += 1,
            None => {
                let shown = miketalk_core::input::truncated(kind, 20);
                return Some(format!(
                    "a section of media {shown:?}, which this stream has not"
                ));
            }
        }
        candidates += media
            .attributes()
            .filter(|a| a.key() == "candidate")
            .count();
    }
    if let Some((kind, n)) = counts.iter().find(|(_, n)| *n > MOST_SECTIONS) {
        return Some(format!(
            "{n} {kind} sections, where a viewer takes {MOST_SECTIONS}"
        ));
    }
    (candidates > MOST_CANDIDATES)
        .then(|| format!("{candidates} ICE candidates, more than the {MOST_CANDIDATES} taken"))
}

/// Why `sdp` can't be answered with H.264 video and Opus audio, if it can't: each of its
/// video and audio sections must offer the codec.
fn unanswerable(sdp: &gst_sdp::SDPMessageRef) -> Option<String> {
    let mut any = false;
    for media in sdp.medias() {
        let (kind, codec) = match media.media() {
            Some("video") => ("video", "H264"),
            Some("audio") => ("audio", "opus"),
            _ => continue,
        };
        let offered = media.attributes().any(|a| {
            a.key() == "rtpmap"
                && a.value()
                    .and_then(|v| v.split_whitespace().nth(1))
                    .and_then(|encoding| encoding.split('/').next())
                    .is_some_and(|name| name.eq_ignore_ascii_case(codec))
        });
        if !offered {
            return Some(format!("its {kind} does not offer {codec}"));
        }
        any = true;
    }
    (!any).then(|| "it asks for neither video nor audio".into())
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

mod imp {
    use std::sync::{OnceLock, Weak};

    use gstreamer::glib;
    use gstreamer::prelude::*;
    use gstreamer::subclass::prelude::*;
    use gstreamer_webrtc as gst_webrtc;
    use gstrswebrtc::signaller::{Signallable, SignallableImpl};

    /// The signaller: offers come in through `session-requested`, emitted by
    /// [`super::Whep::offer`]; answers go out from the webrtcbin once its ICE candidates are
    /// all in (see `super::watch`), not from `send_sdp`, which gets the answer without them.
    #[derive(Default)]
    pub struct Signaller {
        pub(super) ended: OnceLock<Weak<super::Shared>>,
    }

    impl SignallableImpl for Signaller {
        fn start(&self) {}

        fn stop(&self) {}

        fn send_sdp(&self, _session_id: &str, _sdp: &gst_webrtc::WebRTCSessionDescription) {}

        fn add_ice(&self, _: &str, _: &str, _: u32, _: Option<String>) {}

        /// webrtcsink ended the session itself (its pipeline failed, say).
        fn end_session(&self, session_id: &str) {
            if let Some(shared) = self.ended.get().and_then(Weak::upgrade) {
                shared.viewers().remove(session_id);
            }
        }
    }

    #[glib::object_subclass]
    impl ObjectSubclass for Signaller {
        const NAME: &'static str = "MiketalkWhepSignaller";
        type Type = super::Signaller;
        type ParentType = glib::Object;
        type Interfaces = (Signallable,);
    }

    impl ObjectImpl for Signaller {
        fn properties() -> &'static [glib::ParamSpec] {
            static PROPERTIES: std::sync::LazyLock<Vec<glib::ParamSpec>> =
                std::sync::LazyLock::new(|| {
                    vec![
                        glib::ParamSpecBoolean::builder("manual-sdp-munging")
                            .nick("Manual SDP munging")
                            .blurb("Whether the signaller manages SDP munging itself")
                            .default_value(false)
                            .read_only()
                            .build(),
                    ]
                });
            PROPERTIES.as_ref()
        }

        fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
            match pspec.name() {
                "manual-sdp-munging" => false.to_value(),
                name => unreachable!("no property {name}"),
            }
        }
    }
}

glib::wrapper! {
    /// The signaller the control API feeds (see [`Whep`]).
    pub struct Signaller(ObjectSubclass<imp::Signaller>)
        @implements gstrswebrtc::signaller::Signallable;
}

use gstreamer::subclass::prelude::ObjectSubclassIsExt;

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> gst_sdp::SDPMessage {
        gst_sdp::SDPMessage::parse_buffer(text.as_bytes()).unwrap()
    }

    const HEAD: &str = "v=0\r\no=- 1 2 IN IP4 127.0.0.1\r\ns=-\r\nt=0 0\r\n";

    #[test]
    fn offers_without_h264_or_opus_are_refused_with_what_they_lack() {
        gst::init().unwrap();
        let both = format!(
            "{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 96 102\r\na=rtpmap:96 VP8/90000\r\na=rtpmap:102 H264/90000\r\n\
             m=audio 9 UDP/TLS/RTP/SAVPF 111\r\na=rtpmap:111 opus/48000/2\r\n"
        );
        assert_eq!(unanswerable(&parse(&both)), None);
        let vp8 = format!("{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 96\r\na=rtpmap:96 VP8/90000\r\n");
        assert_eq!(
            unanswerable(&parse(&vp8)).as_deref(),
            Some("its video does not offer H264")
        );
        let pcmu = format!("{HEAD}m=audio 9 UDP/TLS/RTP/SAVPF 0\r\na=rtpmap:0 PCMU/8000\r\n");
        assert_eq!(
            unanswerable(&parse(&pcmu)).as_deref(),
            Some("its audio does not offer opus")
        );
        let data = format!("{HEAD}m=application 9 UDP/DTLS/SCTP webrtc-datachannel\r\n");
        assert_eq!(
            unanswerable(&parse(&data)).as_deref(),
            Some("it asks for neither video nor audio")
        );
    }

    #[test]
    fn offers_of_many_sections_or_candidates_are_refused() {
        gst::init().unwrap();
        let video = "m=video 9 UDP/TLS/RTP/SAVPF 102\r\na=rtpmap:102 H264/90000\r\n";
        let audio = "m=audio 9 UDP/TLS/RTP/SAVPF 111\r\na=rtpmap:111 opus/48000/2\r\n";
        let one_each = format!("{HEAD}{video}{audio}");
        assert_eq!(oversized(&parse(&one_each)), None);
        let many = format!("{HEAD}{}", [video, audio].repeat(135).concat());
        assert_eq!(
            oversized(&parse(&many)).as_deref(),
            Some("135 video sections, where a viewer takes 1")
        );
        let text = format!("{HEAD}m=text 9 RTP/AVP 0\r\n");
        assert_eq!(
            oversized(&parse(&text)).as_deref(),
            Some("a section of media \"text\", which this stream has not")
        );
        let candidate = "a=candidate:1 1 udp 2122260223 127.0.0.1 5000 typ host\r\n";
        let crowded = format!("{HEAD}{video}{}{audio}", candidate.repeat(65));
        assert_eq!(
            oversized(&parse(&crowded)).as_deref(),
            Some("65 ICE candidates, more than the 64 taken")
        );
    }

    #[test]
    fn what_is_not_sdp_is_malformed() {
        gst::init().unwrap();
        for text in ["", "hello", "{\"sdp\": 1}", HEAD] {
            let sdp = gst_sdp::SDPMessage::parse_buffer(text.as_bytes());
            assert!(
                sdp.map_or(true, |s| malformed(&s).is_some()),
                "{text:?} passed as an offer"
            );
        }
    }

    #[test]
    fn session_ids_are_128_bits_and_differ() {
        let (a, b) = (session_id(), session_id());
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
