//! The workings of `miketalksrc`: its settings, the set-up on READY→PAUSED (the text,
//! the model, Festival), the render thread, and one pad task per stream pushing its media.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, LazyLock, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, SendTimeoutError, Sender};
use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;
use gstreamer_audio as gst_audio;
use gstreamer_base as gst_base;
use gstreamer_video as gst_video;

use crate::festival::{self, Festival};
use crate::model::{self, FaceModel};
use crate::pipeline::Media;
use crate::render;

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "miketalksrc",
        gst::DebugColorFlags::empty(),
        Some("miketalk talking-face source"),
    )
});

const DEFAULT_VOICE: &str = festival::DEFAULT_VOICE;
const DEFAULT_FPS: u32 = 25;
const MIN_FPS: u32 = 1;
const MAX_FPS: u32 = 120;
/// The most text one run speaks, from `text` or `location`: hours of speech, and a bound
/// on what a stray property value (a whole file pasted in) can cost.
pub const MAX_TEXT_BYTES: usize = 1 << 20;

/// Frames the render thread may be ahead of the video pad: enough to absorb the skew
/// between the streams, little enough to keep memory flat (a frame is w×h×3 bytes).
const VIDEO_QUEUE_FRAMES: usize = 8;
/// Seconds of audio the render thread may be ahead of the audio pad. One thread renders
/// both streams in time order, so a full audio queue would stop the video too: an
/// encoder that holds seconds of frames before its first output (x264's lookahead and
/// B-frames) keeps a muxer waiting for video while audio backs up. 30 s of 16 kHz mono is
/// under 1 MB.
const AUDIO_QUEUE_SECONDS: usize = 30;
/// How long a waiting thread goes before it looks again at whether it should stop.
const POLL: Duration = Duration::from_millis(50);

const UNSPEAKABLE: &str = "the text has nothing Festival's English voices can speak: \
    it needs Latin letters or digits (English words, numbers)";

#[derive(Debug, Clone)]
struct Settings {
    text: Option<String>,
    location: Option<PathBuf>,
    voice: String,
    model: Option<PathBuf>,
    fps: u32,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            text: None,
            location: None,
            voice: DEFAULT_VOICE.to_owned(),
            model: None,
            fps: DEFAULT_FPS,
        }
    }
}

/// One run, from READY→PAUSED to PAUSED→READY.
struct State {
    /// Tells the render thread, and a pad task waiting on it, to stop.
    stop: Arc<AtomicBool>,
    render: Option<JoinHandle<()>>,
}

/// What the set-up gathers before anything runs.
struct Prepared {
    text: String,
    model: FaceModel,
    festival: Festival,
    fps: u32,
    rate: u32,
}

/// What a pad task owns: its pad's media, and what it needs to timestamp it.
struct Stream {
    pad: gst::Pad,
    media: Receiver<Media>,
    /// The events that open the stream, sent before the first buffer.
    opening: Vec<gst::Event>,
    video: Option<gst_video::VideoInfo>,
    fps: u64,
    rate: u64,
    /// Set by the render thread when it failed (and said so on the bus): the stream then
    /// ends without EOS, which would claim a complete stream.
    failed: Arc<AtomicBool>,
}

pub struct MiketalkSrc {
    video: gst::Pad,
    audio: gst::Pad,
    settings: Mutex<Settings>,
    state: Mutex<Option<State>>,
    /// The two pads' flow results combined: one unlinked pad is fine (a pipeline may want
    /// the video alone), both unlinked is an error; one error is an error.
    flow: Mutex<gst_base::UniqueFlowCombiner>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[glib::object_subclass]
impl ObjectSubclass for MiketalkSrc {
    const NAME: &'static str = "GstMiketalkSrc";
    type Type = super::MiketalkSrc;
    type ParentType = gst::Element;

    fn with_class(klass: &Self::Class) -> Self {
        let pad = |name: &str| {
            let templ = klass
                .pad_template(name)
                .expect("the class has its pad templates");
            // Fixed caps: a caps query answers with the caps of the model and voice once
            // they are known, the template before.
            gst::Pad::builder_from_template(&templ)
                .name(name)
                .flags(gst::PadFlags::FIXED_CAPS)
                .build()
        };
        let (video, audio) = (pad("video"), pad("audio"));
        let mut flow = gst_base::UniqueFlowCombiner::new();
        flow.add_pad(&video);
        flow.add_pad(&audio);
        MiketalkSrc {
            video,
            audio,
            settings: Mutex::new(Settings::default()),
            state: Mutex::new(None),
            flow: Mutex::new(flow),
        }
    }
}

impl ObjectImpl for MiketalkSrc {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("text")
                    .nick("Text")
                    .blurb("The text to speak: English, at most 1 MiB of UTF-8")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("location")
                    .nick("Location")
                    .blurb("A UTF-8 text file to speak instead of text, at most 1 MiB")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("voice")
                    .nick("Voice")
                    .blurb("The Festival voice to speak with")
                    .default_value(Some(DEFAULT_VOICE))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("model")
                    .nick("Model")
                    .blurb("The face model file (.mtm); unset: the default model")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("fps")
                    .nick("Frames per second")
                    .blurb("The video's frame rate")
                    .minimum(MIN_FPS)
                    .maximum(MAX_FPS)
                    .default_value(DEFAULT_FPS)
                    .mutable_ready()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut settings = lock(&self.settings);
        let string = || {
            value
                .get::<Option<String>>()
                .expect("type checked upstream")
        };
        match pspec.name() {
            "text" => settings.text = string(),
            "location" => settings.location = string().map(PathBuf::from),
            "voice" => settings.voice = string().unwrap_or_else(|| DEFAULT_VOICE.to_owned()),
            "model" => settings.model = string().map(PathBuf::from),
            "fps" => settings.fps = value.get().expect("type checked upstream"),
            name => unimplemented!("property {name}"),
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        let settings = lock(&self.settings);
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        match pspec.name() {
            "text" => settings.text.to_value(),
            "location" => path(&settings.location).to_value(),
            "voice" => settings.voice.to_value(),
            "model" => path(&settings.model).to_value(),
            "fps" => settings.fps.to_value(),
            name => unimplemented!("property {name}"),
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        obj.add_pad(&self.video)
            .expect("a new element takes its video pad");
        obj.add_pad(&self.audio)
            .expect("a new element takes its audio pad");
    }
}

impl GstObjectImpl for MiketalkSrc {}

impl ElementImpl for MiketalkSrc {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "MikeTalk talking face",
                "Source/Audio/Video",
                "Speaks a text with Festival and shows a face saying it, morphed between \
                 viseme images: raw RGB video on the video pad, S16LE mono audio on the audio pad",
                "miketalk",
            )
        });
        Some(&*METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let video = gst_video::VideoCapsBuilder::new()
                .format(gst_video::VideoFormat::Rgb)
                .framerate_range(
                    gst::Fraction::new(MIN_FPS as i32, 1)..=gst::Fraction::new(MAX_FPS as i32, 1),
                )
                .build();
            let audio = gst_audio::AudioCapsBuilder::new_interleaved()
                .format(gst_audio::AudioFormat::S16le)
                .channels(1)
                .build();
            [("video", video), ("audio", audio)]
                .into_iter()
                .map(|(name, caps)| {
                    gst::PadTemplate::new(
                        name,
                        gst::PadDirection::Src,
                        gst::PadPresence::Always,
                        &caps,
                    )
                    .expect("valid pad template")
                })
                .collect()
        });
        TEMPLATES.as_ref()
    }

    fn change_state(
        &self,
        transition: gst::StateChange,
    ) -> Result<gst::StateChangeSuccess, gst::StateChangeError> {
        gst::debug!(CAT, imp = self, "changing state: {transition:?}");
        // Set up before the pads are activated, so a failure leaves nothing to undo.
        let prepared = match transition {
            gst::StateChange::ReadyToPaused => match self.prepare() {
                Ok(p) => Some(p),
                Err(e) => {
                    self.post_error_message(e);
                    return Err(gst::StateChangeError);
                }
            },
            _ => None,
        };
        if transition == gst::StateChange::PausedToReady
            && let Some(state) = lock(&self.state).as_ref()
        {
            state.stop.store(true, Ordering::Relaxed);
        }
        let success = self.parent_change_state(transition)?;
        match transition {
            gst::StateChange::ReadyToPaused => {
                if let Some(prepared) = prepared
                    && let Err(e) = self.start(prepared)
                {
                    self.post_error_message(e);
                    self.stop();
                    // Back to READY as if the change had not begun: inactive pads.
                    for pad in [&self.video, &self.audio] {
                        let _ = pad.set_active(false);
                    }
                    return Err(gst::StateChangeError);
                }
            }
            // The pads are inactive (flushing) now: a push returns at once.
            gst::StateChange::PausedToReady => self.stop(),
            _ => {}
        }
        Ok(success)
    }
}

impl MiketalkSrc {
    /// The text, the model and a started Festival, or the one sentence that says why not.
    fn prepare(&self) -> Result<Prepared, gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let text = read_text(&settings)?;
        let model = model::load_or_default(settings.model.as_deref(), &|_, _| {}).map_err(|e| {
            let which = settings.model.as_ref().map_or_else(
                || "the default model".to_owned(),
                |p| format!("the model {}", p.display()),
            );
            gst::error_msg!(gst::ResourceError::OpenRead, ("can't load {which}: {e}"))
        })?;
        let mut festival = Festival::start(festival::Settings {
            voice: Some(settings.voice.clone()),
            ..Default::default()
        })
        .map_err(|e| gst::error_msg!(gst::LibraryError::Init, ("{e}")))?;
        let rate = festival
            .sample_rate()
            .map_err(|e| gst::error_msg!(gst::LibraryError::Init, ("{e}")))?;
        Ok(Prepared {
            text,
            model,
            festival,
            fps: settings.fps,
            rate,
        })
    }

    /// Starts the render thread and the two pad tasks.
    fn start(&self, p: Prepared) -> Result<(), gst::ErrorMessage> {
        let video_info = gst_video::VideoInfo::builder(
            gst_video::VideoFormat::Rgb,
            p.model.width,
            p.model.height,
        )
        .fps(gst::Fraction::new(p.fps as i32, 1))
        .build()
        .map_err(|e| {
            gst::error_msg!(
                gst::CoreError::Negotiation,
                (
                    "the model's frames ({}×{}) make no video: {e}",
                    p.model.width,
                    p.model.height
                )
            )
        })?;
        let audio_info = gst_audio::AudioInfo::builder(gst_audio::AudioFormat::S16le, p.rate, 1)
            .build()
            .map_err(|e| {
                gst::error_msg!(
                    gst::CoreError::Negotiation,
                    ("the voice's rate {} Hz: {e}", p.rate)
                )
            })?;
        let caps = |c: Result<gst::Caps, glib::BoolError>| {
            c.map_err(|e| gst::error_msg!(gst::CoreError::Negotiation, ("{e}")))
        };
        let (video_caps, audio_caps) = (caps(video_info.to_caps())?, caps(audio_info.to_caps())?);

        let stop = Arc::new(AtomicBool::new(false));
        let failed = Arc::new(AtomicBool::new(false));
        let (video_tx, video_rx) = crossbeam_channel::bounded(VIDEO_QUEUE_FRAMES);
        let audio_items = (AUDIO_QUEUE_SECONDS * p.rate as usize).div_ceil(render::AUDIO_CHUNK);
        let (audio_tx, audio_rx) = crossbeam_channel::bounded(audio_items.max(1));
        let group = gst::GroupId::next();
        let obj = self.obj();
        let opening = |pad: &gst::Pad, name: &str, caps: gst::Caps| {
            let id = pad.create_stream_id(&*obj, Some(name));
            vec![
                gst::event::StreamStart::builder(&id)
                    .group_id(group)
                    .build(),
                gst::event::Caps::new(&caps),
                gst::event::Segment::new(&gst::FormattedSegment::<gst::ClockTime>::new()),
            ]
        };
        let streams = [
            Stream {
                pad: self.video.clone(),
                media: video_rx,
                opening: opening(&self.video, "video", video_caps),
                video: Some(video_info),
                fps: u64::from(p.fps),
                rate: u64::from(p.rate),
                failed: Arc::clone(&failed),
            },
            Stream {
                pad: self.audio.clone(),
                media: audio_rx,
                opening: opening(&self.audio, "audio", audio_caps),
                video: None,
                fps: u64::from(p.fps),
                rate: u64::from(p.rate),
                failed: Arc::clone(&failed),
            },
        ];
        lock(&self.flow).reset();
        let render = {
            let weak = obj.downgrade();
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("miketalksrc-render".into())
                .spawn(move || render_thread(weak, p, video_tx, audio_tx, &stop, &failed))
                .map_err(|e| {
                    gst::error_msg!(
                        gst::CoreError::Thread,
                        ("can't start the render thread: {e}")
                    )
                })?
        };
        *lock(&self.state) = Some(State {
            stop,
            render: Some(render),
        });
        for mut stream in streams {
            let weak = obj.downgrade();
            let pad = stream.pad.clone();
            pad.start_task(move || match weak.upgrade() {
                Some(element) => element.imp().step(&mut stream),
                None => {
                    let _ = stream.pad.pause_task();
                }
            })
            .map_err(|e| {
                gst::error_msg!(gst::CoreError::Thread, ("can't start a pad task: {e}"))
            })?;
        }
        Ok(())
    }

    /// Stops the run: the render thread and both pad tasks, joined.
    fn stop(&self) {
        let state = lock(&self.state).take();
        if let Some(state) = &state {
            state.stop.store(true, Ordering::Relaxed);
        }
        // Joins each task; its closure, with its end of the channel, goes with it.
        for pad in [&self.video, &self.audio] {
            let _ = pad.stop_task();
        }
        if let Some(handle) = state.and_then(|mut s| s.render.take())
            && handle.join().is_err()
        {
            gst::error!(CAT, imp = self, "the render thread panicked");
        }
    }

    /// One turn of a pad task: the next item of its stream pushed, or the end.
    fn step(&self, s: &mut Stream) {
        for event in s.opening.drain(..) {
            s.pad.push_event(event);
        }
        match s.media.recv_timeout(POLL) {
            Ok(item) => {
                let pushed = s.buffer(item).and_then(|b| s.pad.push(b));
                let combined = lock(&self.flow).update_pad_flow(&s.pad, pushed);
                if let Err(err) = combined {
                    self.pause(s, err);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                if !s.failed.load(Ordering::Relaxed) {
                    gst::debug!(CAT, obj = s.pad, "end of stream");
                    s.pad.push_event(gst::event::Eos::new());
                }
                let _ = s.pad.pause_task();
            }
        }
    }

    /// Pauses a pad task after a failed push, as a source does: flushing is a seek or a
    /// stop (silent); EOS from downstream ends the stream; anything else is an error.
    fn pause(&self, s: &Stream, err: gst::FlowError) {
        gst::debug!(CAT, obj = s.pad, "pausing the task: {err:?}");
        let _ = s.pad.pause_task();
        match err {
            gst::FlowError::Flushing => {}
            gst::FlowError::Eos => {
                s.pad.push_event(gst::event::Eos::new());
            }
            _ => {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Failed,
                    ("Internal data stream error."),
                    ["streaming stopped, reason {err:?}"]
                );
                s.pad.push_event(gst::event::Eos::new());
            }
        }
    }
}

impl Stream {
    /// The buffer of `item`, timestamped from its frame index or sample offset.
    fn buffer(&self, item: Media) -> Result<gst::Buffer, gst::FlowError> {
        let fps = u32::try_from(self.fps).map_err(|_| gst::FlowError::Error)?;
        let rate = u32::try_from(self.rate).map_err(|_| gst::FlowError::Error)?;
        item.into_buffer(self.video.as_ref(), fps, rate)
    }
}

/// The text of `location` or `text`, checked: there, within [`MAX_TEXT_BYTES`], UTF-8,
/// with something Festival can say.
fn read_text(settings: &Settings) -> Result<String, gst::ErrorMessage> {
    let limit = MAX_TEXT_BYTES >> 20;
    let text = match (&settings.text, &settings.location) {
        (Some(_), Some(_)) => {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("both text and location are set: set one")
            ));
        }
        (None, None) => {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("there is nothing to speak: set the text or location property")
            ));
        }
        (Some(text), None) => {
            if text.len() > MAX_TEXT_BYTES {
                return Err(gst::error_msg!(
                    gst::ResourceError::Settings,
                    ("the text is larger than {limit} MiB: split it into smaller parts")
                ));
            }
            text.clone()
        }
        (None, Some(path)) => read_file(path)?,
    };
    if !festival::scheme::is_speakable(&text) {
        return Err(gst::error_msg!(
            gst::ResourceError::Settings,
            ("{UNSPEAKABLE}")
        ));
    }
    Ok(text)
}

fn read_file(path: &Path) -> Result<String, gst::ErrorMessage> {
    let limit = MAX_TEXT_BYTES >> 20;
    let name = path.display();
    let file = std::fs::File::open(path)
        .map_err(|e| gst::error_msg!(gst::ResourceError::OpenRead, ("can't open {name}: {e}")))?;
    let mut bytes = Vec::new();
    file.take(MAX_TEXT_BYTES as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| gst::error_msg!(gst::ResourceError::Read, ("can't read {name}: {e}")))?;
    if bytes.len() > MAX_TEXT_BYTES {
        return Err(gst::error_msg!(
            gst::ResourceError::Settings,
            ("{name} is larger than {limit} MiB: split it into smaller parts")
        ));
    }
    String::from_utf8(bytes)
        .map_err(|_| gst::error_msg!(gst::ResourceError::Read, ("{name} is not UTF-8 text")))
}

/// Renders the text into the two channels, video and audio; a failure is posted on the
/// bus, and marked so the pads end without EOS.
fn render_thread(
    element: glib::WeakRef<super::MiketalkSrc>,
    mut p: Prepared,
    video: Sender<Media>,
    audio: Sender<Media>,
    stop: &AtomicBool,
    failed: &AtomicBool,
) {
    // Waits for room in small steps, so a stop reaches it even when a pad no longer
    // takes anything.
    let deliver = |item: Media| {
        let out = match item {
            Media::Video { .. } => &video,
            Media::Audio { .. } => &audio,
        };
        let mut item = item;
        loop {
            match out.send_timeout(item, POLL) {
                Ok(()) => return true,
                Err(SendTimeoutError::Timeout(back)) if !stop.load(Ordering::Relaxed) => {
                    item = back
                }
                Err(_) => return false,
            }
        }
    };
    let result = render::render_to(
        &mut p.festival,
        &p.text,
        &p.model,
        p.fps,
        &deliver,
        stop,
        &|_| {},
    );
    let problem = match result {
        Err(e) => Some(e.to_string()),
        // Festival may find no word in what looked speakable: no frames make no video.
        Ok(r) if r.frames == 0 && !r.cut => Some(UNSPEAKABLE.to_owned()),
        Ok(r) => {
            if let Some(element) = element.upgrade() {
                gst::debug!(
                    CAT,
                    obj = element,
                    "rendered {} frames, {} samples",
                    r.frames,
                    r.samples
                );
            }
            None
        }
    };
    if let Some(message) = problem {
        failed.store(true, Ordering::Relaxed);
        if let Some(element) = element.upgrade() {
            gst::element_error!(element, gst::StreamError::Failed, ("{message}"));
        }
    }
    // The channels close here, after `failed` is set: the pads see the end after it.
    drop((video, audio));
}
