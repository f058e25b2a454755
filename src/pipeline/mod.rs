//! The media pipeline: two appsrc elements, `video` and `audio`, feeding any
//! gst-launch-style description (a template from `pipelines/` or the user's own), with
//! explicit timestamps from frame indices and sample counts, and the bus watched for
//! errors, which come back naming the element.

mod priming;
pub mod template;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};
use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_video as gst_video;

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
        "the pipeline has no appsrc named {0:?}: it needs `appsrc name=video` and `appsrc name=audio`"
    )]
    NoSource(&'static str),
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
];

fn package_of(element: &str) -> &'static str {
    PACKAGES.iter().find(|(e, _)| *e == element).map_or(
        "that provides it (gst-inspect-1.0 lists what is installed)",
        |(_, p)| *p,
    )
}

/// What the producer hands the pipeline, in presentation order.
pub enum Media {
    /// Frame `index` (shown at index / fps), RGB rows without padding.
    Video { index: u64, rgb: Vec<u8> },
    /// Mono samples starting at sample `offset`.
    Audio { offset: u64, samples: Vec<i16> },
}

/// The shape of the two streams.
#[derive(Debug, Clone, Copy)]
pub struct Format {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub sample_rate: u32,
}

/// What went through the pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    pub frames: u64,
    pub samples: u64,
    /// Whether it ended early because it was asked to stop.
    pub stopped: bool,
}

pub struct Pipeline {
    pipeline: gst::Pipeline,
    video: Source,
    audio: Source,
    info: gst_video::VideoInfo,
    format: Format,
}

/// How much the video source may hold before a push waits: enough to absorb the skew
/// between the streams, little enough to keep memory flat.
const VIDEO_QUEUE: gst::ClockTime = gst::ClockTime::from_mseconds(500);
/// How much the audio source may hold. Both sources are fed from one thread, so a full
/// audio source would starve the video: an encoder that holds seconds of frames before it
/// outputs one (x264's defaults: lookahead, B-frames) keeps a muxer waiting for video,
/// the audio backs up, and nothing moves again. Audio is small (30 s of 16 kHz mono is
/// under 1 MB), so it may run far ahead.
const AUDIO_QUEUE: gst::ClockTime = gst::ClockTime::from_seconds(30);
/// After the end of the stream (or a stop), how long the pipeline has to drain before it
/// is stopped and the run reported stalled.
const DRAIN_LIMIT: Duration = Duration::from_secs(5);

/// One appsrc, and a wake-up for the thread waiting for room in it.
struct Source {
    src: gst_app::AppSrc,
    max: gst::ClockTime,
    room: std::sync::Arc<(std::sync::Mutex<()>, std::sync::Condvar)>,
}

impl Source {
    fn new(src: gst_app::AppSrc, max: gst::ClockTime) -> Source {
        let room = std::sync::Arc::new((std::sync::Mutex::new(()), std::sync::Condvar::new()));
        let wake = std::sync::Arc::clone(&room);
        // A push never blocks inside GStreamer, where a stop could not reach it: it waits
        // here, for room or for the stop, and appsrc says when it wants more.
        src.set_block(false);
        src.set_max_time(max);
        src.set_property("min-percent", 50u32);
        src.set_callbacks(
            gst_app::AppSrcCallbacks::builder()
                .need_data(move |_, _| wake.1.notify_all())
                .build(),
        );
        Source { src, max, room }
    }

    /// Waits until the source has room, or `stop` is set (false).
    fn wait_for_room(&self, stop: &AtomicBool) -> bool {
        let (lock, cvar) = &*self.room;
        let mut guard = lock.lock().unwrap_or_else(|e| e.into_inner());
        while self.src.current_level_time() >= self.max {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            guard = cvar
                .wait_timeout(guard, Duration::from_millis(20))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }
}

impl Pipeline {
    /// Builds the pipeline of `description` and sets up its two sources for `format`.
    pub fn new(description: &str, format: Format) -> Result<Pipeline, Error> {
        gst::init().map_err(|e| Error::Init(e.to_string()))?;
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
        let source = |name: &'static str| {
            pipeline
                .by_name(name)
                .and_then(|e| e.downcast::<gst_app::AppSrc>().ok())
                .ok_or(Error::NoSource(name))
        };
        let (video, audio) = (source("video")?, source("audio")?);
        priming::compensate(&pipeline);
        let info =
            gst_video::VideoInfo::builder(gst_video::VideoFormat::Rgb, format.width, format.height)
                .fps(gst::Fraction::new(format.fps as i32, 1))
                .build()
                .map_err(|e| {
                    Error::Parse(format!(
                        "video format {}×{}: {e}",
                        format.width, format.height
                    ))
                })?;
        let audio_caps = gst::Caps::builder("audio/x-raw")
            .field("format", "S16LE")
            .field("layout", "interleaved")
            .field("rate", format.sample_rate as i32)
            .field("channels", 1)
            .build();
        let video_caps = info.to_caps().map_err(|e| Error::Parse(e.to_string()))?;
        for (src, caps) in [(&video, video_caps), (&audio, audio_caps)] {
            src.set_caps(Some(&caps));
            src.set_format(gst::Format::Time);
            src.set_stream_type(gst_app::AppStreamType::Stream);
            src.set_max_bytes(0);
            src.set_max_buffers(0);
        }
        let (video, audio) = (
            Source::new(video, VIDEO_QUEUE),
            Source::new(audio, AUDIO_QUEUE),
        );
        Ok(Pipeline {
            pipeline,
            video,
            audio,
            info,
            format,
        })
    }

    /// Makes both sources live sources whose media runs `lead` ahead of the clock: the
    /// latency they report, which sinks and mixers downstream allow for.
    pub fn set_live(&self, lead: std::time::Duration) {
        let lead = gst::ClockTime::from_nseconds(lead.as_nanos() as u64);
        for src in [&self.video.src, &self.audio.src] {
            src.set_is_live(true);
            src.set_latency(Some(lead), Some(lead));
        }
    }

    /// An element of the pipeline by name (a test's fakesink, say).
    pub fn element(&self, name: &str) -> Option<gst::Element> {
        self.pipeline.by_name(name)
    }

    pub fn format(&self) -> Format {
        self.format
    }

    /// The pipeline's clock, for a producer that paces itself on it.
    pub fn clock(&self) -> Clock {
        Clock {
            pipeline: self.pipeline.clone(),
        }
    }

    /// Calls `f` once, when the first video frame leaves its source into the pipeline.
    pub fn on_first_frame(&self, f: impl FnOnce() + Send + 'static) {
        let Some(pad) = self.video.src.static_pad("src") else {
            return;
        };
        let f = std::sync::Mutex::new(Some(f));
        pad.add_probe(gst::PadProbeType::BUFFER, move |_, _| {
            if let Some(f) = f.lock().ok().and_then(|mut f| f.take()) {
                f();
            }
            gst::PadProbeReturn::Remove
        });
    }

    /// Plays the pipeline, pushing what arrives on `media` until the channel closes (or
    /// `stop` is set), then ends both streams and waits for the pipeline to finish.
    pub fn run(self, media: Receiver<Media>, stop: &AtomicBool) -> Result<Summary, Error> {
        let bus = self
            .pipeline
            .bus()
            .ok_or_else(|| Error::Init("a pipeline without a bus".into()))?;
        let result = self.play(&bus, media, stop);
        let _ = self.pipeline.set_state(gst::State::Null);
        result
    }

    fn play(
        &self,
        bus: &gst::Bus,
        media: Receiver<Media>,
        stop: &AtomicBool,
    ) -> Result<Summary, Error> {
        self.pipeline.set_state(gst::State::Playing).map_err(|_| {
            bus_error(bus).unwrap_or(Error::Element {
                element: "pipeline".into(),
                message: "can't start playing".into(),
            })
        })?;
        let mut summary = Summary::default();
        loop {
            if let Some(e) = bus_error(bus) {
                return Err(e);
            }
            if stop.load(Ordering::Relaxed) {
                summary.stopped = true;
                break;
            }
            match media.recv_timeout(Duration::from_millis(50)) {
                Ok(item) => {
                    let source = match item {
                        Media::Video { .. } => &self.video,
                        Media::Audio { .. } => &self.audio,
                    };
                    if !source.wait_for_room(stop) {
                        summary.stopped = true;
                        break;
                    }
                    if self.push(item, &mut summary).is_err() {
                        // A refused push means the pipeline failed: the bus says why.
                        return Err(wait_error(bus));
                    }
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        let _ = self.video.src.end_of_stream();
        let _ = self.audio.src.end_of_stream();
        // Encoders and muxers finish what they hold; a file is complete at EOS. Asked to
        // stop, the run ends within a few seconds whatever the pipeline does.
        let limit = if summary.stopped {
            DRAIN_LIMIT
        } else {
            Duration::from_secs(30)
        };
        let started = Instant::now();
        while started.elapsed() < limit {
            let Some(msg) = bus.timed_pop(gst::ClockTime::from_mseconds(100)) else {
                continue;
            };
            match msg.view() {
                gst::MessageView::Eos(_) => return Ok(summary),
                gst::MessageView::Error(err) => return Err(element_error(err)),
                _ => {}
            }
        }
        Err(Error::Stalled(limit))
    }

    fn push(&self, item: Media, summary: &mut Summary) -> Result<(), gst::FlowError> {
        let (fps, rate) = (self.format.fps, self.format.sample_rate);
        match item {
            Media::Video { .. } => {
                self.video
                    .src
                    .push_buffer(item.into_buffer(Some(&self.info), fps, rate)?)?;
                summary.frames += 1;
            }
            Media::Audio { ref samples, .. } => {
                let n = samples.len() as u64;
                self.audio
                    .src
                    .push_buffer(item.into_buffer(Some(&self.info), fps, rate)?)?;
                summary.samples += n;
            }
        }
        Ok(())
    }
}

impl Media {
    /// The buffer of this frame (RGB laid out as `video` says, at `fps`) or these samples
    /// (S16LE mono at `rate`), timestamped from its frame index or sample offset: the one
    /// frame-time rule of the appsrc path and the elements alike.
    pub fn into_buffer(
        self,
        video: Option<&gst_video::VideoInfo>,
        fps: u32,
        rate: u32,
    ) -> Result<gst::Buffer, gst::FlowError> {
        let at = |n: u64, per_second: u32| {
            gst::ClockTime::SECOND
                .mul_div_floor(n, u64::from(per_second))
                .ok_or(gst::FlowError::Error)
        };
        match self {
            Media::Video { index, rgb } => {
                let info = video.ok_or(gst::FlowError::NotNegotiated)?;
                let (pts, next) = (at(index, fps)?, at(index + 1, fps)?);
                let mut buffer =
                    gst::Buffer::with_size(info.size()).map_err(|_| gst::FlowError::Error)?;
                {
                    let buffer = buffer.get_mut().ok_or(gst::FlowError::Error)?;
                    buffer.set_pts(pts);
                    buffer.set_duration(next - pts);
                    let mut map = buffer.map_writable().map_err(|_| gst::FlowError::Error)?;
                    // GStreamer's RGB rows are padded to 4 bytes; the renderer's are not.
                    let stride = info.stride()[0] as usize;
                    let row = info.width() as usize * 3;
                    for (dst, src) in map.chunks_exact_mut(stride).zip(rgb.chunks_exact(row)) {
                        dst[..row].copy_from_slice(src);
                    }
                }
                Ok(buffer)
            }
            Media::Audio { offset, samples } => {
                let n = samples.len() as u64;
                let (pts, end) = (at(offset, rate)?, at(offset + n, rate)?);
                let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
                let mut buffer = gst::Buffer::from_mut_slice(bytes);
                {
                    let buffer = buffer.get_mut().ok_or(gst::FlowError::Error)?;
                    buffer.set_pts(pts);
                    buffer.set_duration(end - pts);
                    buffer.set_offset(offset);
                    buffer.set_offset_end(offset + n);
                }
                Ok(buffer)
            }
        }
    }
}

/// A pipeline's clock as a live producer sees it: the running time, which starts when
/// the pipeline starts playing and is what buffer timestamps are compared with.
#[derive(Clone)]
pub struct Clock {
    pipeline: gst::Pipeline,
}

impl Clock {
    /// The running time, once the pipeline plays.
    pub fn running_time(&self) -> Option<Duration> {
        let clock = self.pipeline.clock()?;
        let now = clock.time().checked_sub(self.pipeline.base_time()?)?;
        Some(Duration::from_nanos(now.nseconds()))
    }

    /// Waits until the running time reaches `t`; returns at once if it has. Before the
    /// pipeline plays there is no running time: it waits a little and returns false, for
    /// the caller to check whether it should still wait.
    pub fn wait_until(&self, t: Duration) -> bool {
        let (Some(clock), Some(base)) = (self.pipeline.clock(), self.pipeline.base_time()) else {
            std::thread::sleep(Duration::from_millis(5));
            return false;
        };
        let at = base + gst::ClockTime::from_nseconds(t.as_nanos() as u64);
        let _ = clock.new_single_shot_id(at).wait();
        true
    }
}

fn element_error(err: &gst::message::Error) -> Error {
    let element = err
        .src()
        .map_or_else(|| "pipeline".to_owned(), |s| s.name().to_string());
    let mut message = err.error().to_string();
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

fn bus_error(bus: &gst::Bus) -> Option<Error> {
    let msg = bus.pop_filtered(&[gst::MessageType::Error])?;
    match msg.view() {
        gst::MessageView::Error(err) => Some(element_error(err)),
        _ => None,
    }
}

fn wait_error(bus: &gst::Bus) -> Error {
    bus.timed_pop_filtered(gst::ClockTime::from_seconds(2), &[gst::MessageType::Error])
        .and_then(|msg| match msg.view() {
            gst::MessageView::Error(err) => Some(element_error(err)),
            _ => None,
        })
        .unwrap_or(Error::Element {
            element: "pipeline".into(),
            message: "it stopped taking data".into(),
        })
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
