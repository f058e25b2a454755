//! The media pipeline: any gst-launch-style description (a template from `pipelines/` or
//! the user's own) around one `miketalksrc` — named in it, or feeding its two appsrc
//! elements, `video` and `audio` — with the bus watched for errors, which come back naming
//! the element.

mod priming;
pub mod template;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;

use gstmiketalk::miketalksrc::MiketalkSrc;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Template(String),
    #[error("GStreamer can't start: {0}")]
    Init(String),
    #[error("GStreamer element {element} is missing: install the Debian package {package}")]
    MissingElement {
        element: String,
        package: &'static str,
    },
    #[error("the pipeline description is invalid: {0}")]
    Parse(String),
    #[error(
        "the pipeline has no miketalksrc and no appsrc named {0:?}: it needs `miketalksrc` or both `appsrc name=video` and `appsrc name=audio`"
    )]
    NoSource(&'static str),
    /// What the source was given can't be spoken.
    #[error("{0}")]
    Input(String),
    #[error("{element}: {message}")]
    Element { element: String, message: String },
    #[error("the pipeline did not drain within {} s of the end of its stream, so it was stopped", .0.as_secs())]
    Stalled(Duration),
}

/// Elements the templates use, with the Debian package that provides each.
const PACKAGES: &[(&str, &str)] = &[
    ("x264enc", "gstreamer1.0-plugins-ugly"),
    ("avenc_aac", "gstreamer1.0-libav"),
    ("h264parse", "gstreamer1.0-plugins-bad"),
    ("aacparse", "gstreamer1.0-plugins-good"),
    ("mp4mux", "gstreamer1.0-plugins-good"),
    ("splitmuxsink", "gstreamer1.0-plugins-good"),
    ("rtph264pay", "gstreamer1.0-plugins-good"),
    ("rtpopuspay", "gstreamer1.0-plugins-good"),
    ("udpsink", "gstreamer1.0-plugins-good"),
    ("autovideosink", "gstreamer1.0-plugins-good"),
    ("autoaudiosink", "gstreamer1.0-plugins-good"),
    ("v4l2sink", "gstreamer1.0-plugins-good"),
    ("opusenc", "gstreamer1.0-plugins-base"),
    ("videoconvert", "gstreamer1.0-plugins-base"),
    ("audioconvert", "gstreamer1.0-plugins-base"),
    ("audioresample", "gstreamer1.0-plugins-base"),
    ("appsrc", "gstreamer1.0-plugins-base"),
    ("webrtcbin", "gstreamer1.0-plugins-bad"),
    ("nicesrc", "gstreamer1.0-nice"),
    ("nicesink", "gstreamer1.0-nice"),
];

fn package_of(element: &str) -> &'static str {
    PACKAGES.iter().find(|(e, _)| *e == element).map_or(
        "that provides it (gst-inspect-1.0 lists what is installed)",
        |(_, p)| *p,
    )
}

/// What went through the pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    pub frames: u64,
    pub samples: u64,
    /// Whether it ended early because it was asked to stop.
    pub stopped: bool,
}

/// A pipeline around one `miketalksrc`: named in the description, or made here to feed
/// the description's two appsrc elements.
pub struct Pipeline {
    pipeline: gst::Pipeline,
    source: MiketalkSrc,
    bridge: Option<Bridge>,
    frames: Arc<AtomicU64>,
    samples: Arc<AtomicU64>,
    /// Called with each video frame's number as it leaves the source.
    watchers: Watchers,
    stopper: Stopper,
}

/// The name of the application message a [`Stopper`] posts on the pipeline's bus.
const STOP: &str = "miketalk-stop";

/// Asks a pipeline to end its stream early (the source ends it and the pipeline drains),
/// from any thread, before or during [`Pipeline::run`]: it posts a message on the
/// pipeline's bus, which wakes the run's wait for the next message.
#[derive(Clone)]
pub struct Stopper {
    asked: Arc<AtomicBool>,
    bus: gst::Bus,
}

impl Stopper {
    pub fn stop(&self) {
        if !self.asked.swap(true, Ordering::SeqCst) {
            let message = gst::message::Application::new(gst::Structure::new_empty(STOP));
            // Refused only by a bus that is flushing: the pipeline is already stopping.
            let _ = self.bus.post(message);
        }
    }

    /// Whether a stop was asked.
    pub fn asked(&self) -> bool {
        self.asked.load(Ordering::SeqCst)
    }
}

type Watchers = Arc<std::sync::Mutex<Vec<Box<dyn FnMut(u64) + Send>>>>;

/// How much a bridged video appsrc may hold before the element's video pad waits.
const VIDEO_QUEUE: gst::ClockTime = gst::ClockTime::from_mseconds(500);
/// How much a bridged audio appsrc may hold: audio is small, and may run far ahead of a
/// video encoder that holds seconds of frames (x264's lookahead and B-frames).
const AUDIO_QUEUE: gst::ClockTime = gst::ClockTime::from_seconds(30);
/// After the end of the stream (or a stop), how long the pipeline has to drain before it
/// is stopped and the run reported stalled.
const DRAIN_LIMIT: Duration = Duration::from_secs(5);

/// The appsrc contract: `appsrc name=video` and `appsrc name=audio` in a description,
/// fed from a `miketalksrc` added beside them. Its pads stay unlinked: a probe on each
/// hands the appsrc what the pad pushes (buffers, caps, EOS), on the pad's own thread,
/// and answers the video pad's caps query with RGB. (Appsinks would have to preroll,
/// while the description's sinks wait for data that only PLAYING would bring them.)
struct Bridge {
    sources: [gst_app::AppSrc; 2],
    /// Set before the pipeline stops, so that a wait for room in an appsrc ends.
    closing: Arc<AtomicBool>,
    /// The waits for room, one for each appsrc, woken when `closing` is set.
    rooms: [Arc<Room>; 2],
}

impl Bridge {
    fn build(pipeline: &gst::Pipeline, source: &MiketalkSrc) -> Result<Bridge, Error> {
        let appsrc = |name: &'static str| {
            pipeline
                .by_name(name)
                .and_then(|e| e.downcast::<gst_app::AppSrc>().ok())
                .ok_or(Error::NoSource(name))
        };
        let (video, audio) = (appsrc("video")?, appsrc("audio")?);
        let closing = Arc::new(AtomicBool::new(false));
        let rooms: [Arc<Room>; 2] = Default::default();
        for ((name, src, max), room) in [
            ("video", &video, VIDEO_QUEUE),
            ("audio", &audio, AUDIO_QUEUE),
        ]
        .into_iter()
        .zip(&rooms)
        {
            src.set_format(gst::Format::Time);
            src.set_stream_type(gst_app::AppStreamType::Stream);
            src.set_max_bytes(0);
            src.set_max_buffers(0);
            src.set_max_time(max);
            // A push never blocks inside GStreamer, where a stop could not reach it: it
            // waits in `forward`, for room or for the pipeline to close.
            src.set_block(false);
            src.set_property("min-percent", 50u32);
            let room = Arc::clone(room);
            let wake = Arc::clone(&room);
            src.set_callbacks(
                gst_app::AppSrcCallbacks::builder()
                    .need_data(move |_, _| wake.wake())
                    .build(),
            );
            let pad = source
                .static_pad(name)
                .ok_or_else(|| Error::Init(format!("miketalksrc has no {name} pad")))?;
            let (to, closing) = (src.clone(), Arc::clone(&closing));
            let rgb = (name == "video").then(|| {
                gst::Caps::builder("video/x-raw")
                    .field("format", "RGB")
                    .build()
            });
            let types = gst::PadProbeType::BUFFER
                | gst::PadProbeType::EVENT_DOWNSTREAM
                | gst::PadProbeType::QUERY_DOWNSTREAM;
            pad.add_probe(types, move |_, info| {
                match &mut info.data {
                    Some(gst::PadProbeData::Buffer(buffer)) => {
                        let pushed = forward(&to, max, &room, &closing)
                            .and_then(|()| to.push_buffer(buffer.clone()));
                        info.flow_res = pushed;
                    }
                    Some(gst::PadProbeData::Event(event)) => match event.view() {
                        gst::EventView::Caps(c) => to.set_caps(Some(&c.caps_owned())),
                        gst::EventView::Eos(_) => {
                            let _ = to.end_of_stream();
                        }
                        _ => {}
                    },
                    Some(gst::PadProbeData::Query(query)) => match query.view_mut() {
                        gst::QueryViewMut::Caps(q) => {
                            let ours = rgb.clone().unwrap_or_else(gst::Caps::new_any);
                            let result = match q.filter() {
                                Some(filter) => filter.intersect(&ours),
                                None => ours,
                            };
                            q.set_result(&result);
                        }
                        _ => return gst::PadProbeReturn::Ok,
                    },
                    _ => return gst::PadProbeReturn::Ok,
                }
                gst::PadProbeReturn::Handled
            });
        }
        Ok(Bridge {
            sources: [video, audio],
            closing,
            rooms,
        })
    }

    /// Ends every wait for room: the pipeline is stopping.
    fn close(&self) {
        self.closing.store(true, Ordering::SeqCst);
        for room in &self.rooms {
            room.wake();
        }
    }
}

/// Waits until `src` holds less than `max`, or the pipeline closes.
fn forward(
    src: &gst_app::AppSrc,
    max: gst::ClockTime,
    room: &Room,
    closing: &AtomicBool,
) -> Result<(), gst::FlowError> {
    let mut guard = room.lock.lock().unwrap_or_else(|e| e.into_inner());
    while src.current_level_time() >= max {
        if closing.load(Ordering::SeqCst) {
            return Err(gst::FlowError::Flushing);
        }
        // Woken by the appsrc's need-data (its level fell below half of `max`) or by the
        // close; both take the lock first, so neither slips in between the check and the
        // wait.
        guard = room.ready.wait(guard).unwrap_or_else(|e| e.into_inner());
    }
    Ok(())
}

/// Where a wait for room in an appsrc sleeps, woken when it asks for data.
#[derive(Default)]
struct Room {
    lock: std::sync::Mutex<()>,
    ready: std::sync::Condvar,
}

impl Room {
    fn wake(&self) {
        let _held = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        self.ready.notify_all();
    }
}

impl Pipeline {
    /// Builds the pipeline of `description`: its `miketalksrc`, or its two appsrc
    /// elements fed from one made here.
    pub fn new(description: &str) -> Result<Pipeline, Error> {
        gst::init().map_err(|e| Error::Init(e.to_string()))?;
        gstmiketalk::register_static().map_err(|e| Error::Init(e.to_string()))?;
        crate::webrtc::register_static().map_err(|e| Error::Init(e.to_string()))?;
        let element = gst::parse::launch(description).map_err(|e| {
            let message = e.to_string();
            if let Some(gst::ParseError::NoSuchElement) = e.kind::<gst::ParseError>() {
                let element = message.split('"').nth(1).unwrap_or(&message).to_owned();
                let package = package_of(&element);
                return Error::MissingElement { element, package };
            }
            Error::Parse(message)
        })?;
        let pipeline = element
            .downcast::<gst::Pipeline>()
            .map_err(|_| Error::Parse("the description must have more than one element".into()))?;
        if crate::webrtc::needs_nice(pipeline.upcast_ref()) {
            return Err(Error::MissingElement {
                element: "nicesrc".into(),
                package: package_of("nicesrc"),
            });
        }
        let named = pipeline
            .iterate_recurse()
            .into_iter()
            .filter_map(Result::ok)
            .filter_map(|e| e.downcast::<MiketalkSrc>().ok())
            .collect::<Vec<_>>();
        let (source, made) = match named.as_slice() {
            [one] => (one.clone(), false),
            [] => {
                let source = gst::ElementFactory::make("miketalksrc")
                    .name("miketalk")
                    .build()
                    .map_err(|e| Error::Init(e.to_string()))?
                    .downcast::<MiketalkSrc>()
                    .map_err(|_| Error::Init("miketalksrc is not miketalk's".into()))?;
                pipeline
                    .add(&source)
                    .map_err(|e| Error::Parse(e.to_string()))?;
                (source, true)
            }
            _ => {
                return Err(Error::Parse(
                    "the description has more than one miketalksrc".into(),
                ));
            }
        };
        let (frames, samples) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let watchers: Watchers = Arc::default();
        for (pad, count, per_sample) in [("video", &frames, false), ("audio", &samples, true)] {
            let count = Arc::clone(count);
            let watchers = (!per_sample).then(|| Arc::clone(&watchers));
            if let Some(pad) = source.static_pad(pad) {
                pad.add_probe(gst::PadProbeType::BUFFER, move |_, info| {
                    let n = match info.buffer() {
                        Some(b) if per_sample => (b.size() / 2) as u64,
                        _ => 1,
                    };
                    let before = count.fetch_add(n, Ordering::Relaxed);
                    if let Some(watchers) = &watchers {
                        let mut all = watchers.lock().unwrap_or_else(|e| e.into_inner());
                        for watch in all.iter_mut() {
                            watch(before);
                        }
                    }
                    gst::PadProbeReturn::Ok
                });
            }
        }
        // After the counts, whose probes must see each buffer before the bridge's take it.
        let bridge = if made {
            Some(Bridge::build(&pipeline, &source)?)
        } else {
            None
        };
        priming::compensate(&pipeline);
        let stopper = Stopper {
            asked: Arc::default(),
            bus: pipeline
                .bus()
                .ok_or_else(|| Error::Init("a pipeline without a bus".into()))?,
        };
        Ok(Pipeline {
            stopper,
            pipeline,
            source,
            bridge,
            frames,
            samples,
            watchers,
        })
    }

    /// The element the frames come from, to set its text, model and voice.
    pub fn source(&self) -> &MiketalkSrc {
        &self.source
    }

    /// Makes the source live, its media entering the pipeline at most `lead` after its
    /// time: the latency it reports, which sinks and mixers downstream allow for.
    pub fn set_live(&self, lead: Duration) {
        let lead_ms = u32::try_from(lead.as_millis()).unwrap_or(u32::MAX);
        self.source.set_property("is-live", true);
        self.source.set_property("latency", lead_ms);
        let lead = gst::ClockTime::from_nseconds(lead.as_nanos() as u64);
        for src in self.bridge.iter().flat_map(|b| &b.sources) {
            src.set_is_live(true);
            src.set_latency(Some(lead), Some(lead));
        }
    }

    /// Its WebRTC sinks (`miketalkwebrtcsink`: WHEP, WHIP), to set their ICE.
    pub fn webrtc_sinks(&self) -> Vec<gst::Element> {
        crate::webrtc::sinks(self.pipeline.upcast_ref())
    }

    /// An element of the pipeline by name (a test's fakesink, say).
    pub fn element(&self, name: &str) -> Option<gst::Element> {
        self.pipeline.by_name(name)
    }

    /// Calls `f` once, when the first video frame leaves the source into the pipeline.
    pub fn on_first_frame(&self, f: impl FnOnce() + Send + 'static) {
        let mut f = Some(f);
        self.watch(move |_| {
            if let Some(f) = f.take() {
                f();
            }
        });
    }

    /// Calls `f` on every `n`th video frame leaving the source, from the first.
    pub fn every_frames(&self, n: u64, f: impl Fn() + Send + 'static) {
        self.watch(move |k| {
            if k.is_multiple_of(n.max(1)) {
                f();
            }
        });
    }

    /// What asks this pipeline to stop, from any thread.
    pub fn stopper(&self) -> Stopper {
        self.stopper.clone()
    }

    /// Calls `watcher` with each video frame's number as it leaves the source, on the
    /// source's streaming thread: keep it short.
    pub fn watch(&self, watcher: impl FnMut(u64) + Send + 'static) {
        self.watchers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(Box::new(watcher));
    }

    /// Plays the pipeline until its stream ends (or its [`Stopper`] is used: then the
    /// source ends it early) and the pipeline has drained. `progress` hears the source's
    /// progress (bytes of text done, of all).
    pub fn run(self, progress: &dyn Fn(u64, u64)) -> Result<Summary, Error> {
        let bus = self.stopper.bus.clone();
        let result = self.play(&bus, progress);
        if let Some(b) = &self.bridge {
            b.close();
        }
        let _ = self.pipeline.set_state(gst::State::Null);
        result
    }

    fn play(&self, bus: &gst::Bus, progress: &dyn Fn(u64, u64)) -> Result<Summary, Error> {
        self.pipeline.set_state(gst::State::Playing).map_err(|_| {
            let first = bus.pop_filtered(&[gst::MessageType::Error]);
            first
                .and_then(|msg| match msg.view() {
                    gst::MessageView::Error(err) => Some(element_error(err, &self.source)),
                    _ => None,
                })
                .unwrap_or(Error::Element {
                    element: "pipeline".into(),
                    message: "can't start playing".into(),
                })
        })?;
        let mut summary = Summary::default();
        // Once the stream is ending: by when the pipeline must have drained.
        let mut deadline: Option<Instant> = None;
        let drain = |summary: &mut Summary, deadline: &mut Option<Instant>| {
            if deadline.is_none() {
                summary.stopped = true;
                // Encoders and muxers finish what they hold; a file is complete at EOS.
                self.source.send_event(gst::event::Eos::new());
                *deadline = Some(Instant::now() + DRAIN_LIMIT);
            }
        };
        // A stop asked before the pipeline played (its message may have been flushed).
        if self.stopper.asked() {
            drain(&mut summary, &mut deadline);
        }
        loop {
            // Without a deadline, the wait ends only with a message: the stream's end, an
            // error, the source's progress or a stop.
            let timeout = deadline.map(|by| {
                let left = by.saturating_duration_since(Instant::now());
                gst::ClockTime::from_nseconds(left.as_nanos() as u64)
            });
            let msg = bus.timed_pop(timeout);
            if deadline.is_some_and(|by| Instant::now() >= by) {
                return Err(Error::Stalled(DRAIN_LIMIT));
            }
            let Some(msg) = msg else { continue };
            match msg.view() {
                gst::MessageView::Eos(_) => break,
                gst::MessageView::Error(err) => return Err(element_error(err, &self.source)),
                gst::MessageView::Application(m)
                    if m.structure().is_some_and(|s| s.name() == STOP) =>
                {
                    drain(&mut summary, &mut deadline);
                }
                gst::MessageView::Element(m) => {
                    if let Some(s) = m.structure().filter(|s| s.name() == "miketalk-progress") {
                        let field = |f| s.get::<u64>(f).unwrap_or(0);
                        progress(field("done"), field("total"));
                    }
                }
                _ => {}
            }
        }
        summary.frames = self.frames.load(Ordering::Relaxed);
        summary.samples = self.samples.load(Ordering::Relaxed);
        Ok(summary)
    }
}

fn element_error(err: &gst::message::Error, source: &MiketalkSrc) -> Error {
    let from_source = err
        .src()
        .is_some_and(|s| s == source.upcast_ref::<gst::Object>());
    let error = err.error();
    if from_source
        && (error.matches(gst::ResourceError::Settings) || error.matches(gst::StreamError::Format))
    {
        return Error::Input(error.message().to_owned());
    }
    let element = err
        .src()
        .map_or_else(|| "pipeline".to_owned(), |s| s.name().to_string());
    let mut message = error.to_string();
    if let Some(debug) = err.debug() {
        // The debug text's last line usually names the cause ("Permission denied").
        if let Some(reason) = debug
            .lines()
            .last()
            .filter(|l| !l.is_empty() && !message.contains(*l))
        {
            message = format!("{message} ({})", reason.trim());
        }
    }
    Error::Element { element, message }
}

/// The SDP description of the `rtp` template's streams, for VLC, ffplay or gst-launch to
/// open: H.264 (payload 96) on `video_port`, Opus (payload 97) on `audio_port`.
pub fn sdp(host: &str, video_port: u16, audio_port: u16) -> String {
    let family = if host.contains(':') { "IP6" } else { "IP4" };
    format!(
        "v=0\r\no=- 0 0 IN {family} {host}\r\ns=miketalk\r\nc=IN {family} {host}\r\nt=0 0\r\n\
         m=video {video_port} RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\na=fmtp:96 packetization-mode=1\r\n\
         m=audio {audio_port} RTP/AVP 97\r\na=rtpmap:97 opus/48000/2\r\n"
    )
}
