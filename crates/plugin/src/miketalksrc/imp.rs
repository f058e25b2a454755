//! The workings of `miketalksrc`: its settings, the set-up on READY→PAUSED (the text,
//! the model, the speech engine), and the producer feeding the two pads (see `plugin::output`):
//! one text rendered to the end (not live), or the live face taking texts as they come.

use std::path::{Path, PathBuf};
use std::sync::{Arc, LazyLock, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

use crate::live::Clock;
use crate::live::{self, Notice, Phase, Refusal, Shared};
use crate::output::{self, Feed, Outputs};
use crate::{
    Coarticulation, Face, FaceSettings, PhoneSet, TimingsFormat, Tts, load_model, lock, post_notice,
};
use miketalk_core::festival::{self, Festival};
use miketalk_core::frame::Format;
use miketalk_core::input;
use miketalk_core::lipsync::Lipsync;
use miketalk_core::model::FaceModel;
use miketalk_core::recording;
use miketalk_core::render;
use miketalk_core::tts::{self, Speaker};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "miketalksrc",
        gst::DebugColorFlags::empty(),
        Some("miketalk talking-face source"),
    )
});

const DEFAULT_LATENCY_MS: u32 = 100;
const MAX_LATENCY_MS: u32 = 10_000;
const DEFAULT_QUEUE: u32 = 16;
const MAX_QUEUE: u32 = 1024;
/// The most text one run speaks, from `text` or `location`: hours of speech, and a bound
/// on what a stray property value (a whole file pasted in) can cost.
pub const MAX_TEXT_BYTES: usize = 1 << 20;

pub use miketalk_core::festival::scheme::UNSPEAKABLE;

#[derive(Debug, Clone)]
struct Settings {
    text: Option<String>,
    location: Option<PathBuf>,
    face: FaceSettings,
    is_live: bool,
    latency_ms: u32,
    queue: u32,
    /// A recording to give a face instead of a text (not live).
    audio_location: Option<PathBuf>,
    /// Its phones with their times; none: the jaw follows the voice's loudness.
    timings_location: Option<PathBuf>,
    /// Auto: detected from the file's name and content.
    timings_format: TimingsFormat,
    /// The speech engine that speaks the text.
    tts: Tts,
    /// Auto: detected from the labels.
    phone_set: PhoneSet,
    /// Recognize the recording's phones (pocketsphinx) instead of reading timings.
    recognize: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            text: None,
            location: None,
            face: FaceSettings::default(),
            is_live: false,
            latency_ms: DEFAULT_LATENCY_MS,
            queue: DEFAULT_QUEUE,
            audio_location: None,
            timings_location: None,
            timings_format: TimingsFormat::Auto,
            phone_set: PhoneSet::Auto,
            recognize: false,
            tts: Tts::Festival,
        }
    }
}

/// What a program linking the library hands the element instead of paths: a model it
/// has loaded, a Festival it has started, the state its control interface reads.
#[derive(Default)]
struct Provided {
    model: Option<Arc<FaceModel>>,
    festival: Option<Festival>,
    /// Another engine started by the program, used instead of Festival.
    speaker: Option<Box<dyn Speaker>>,
    shared: Option<Arc<Shared>>,
    /// A recording made ready by the program (its timings read, its warnings shown).
    recording: Option<miketalk_core::speech::Utterance>,
}

/// The producer of one run, from READY→PAUSED to PAUSED→READY.
enum State {
    /// One text, rendered to the end by this thread.
    Once(JoinHandle<()>),
    /// The live face, taking texts from its state.
    Live {
        engine: live::Engine,
        shared: Arc<Shared>,
    },
}

/// What the set-up gathers before anything runs.
struct Prepared {
    text: Option<String>,
    coarticulation: Coarticulation,
    life: miketalk_core::life::Life,
    model: Arc<FaceModel>,
    voice: Voice,
    format: Format,
}

/// What the face speaks with: Festival, another engine, or a recording with its phones.
enum Voice {
    Festival(Festival),
    Engine(Box<dyn Speaker>),
    Recording(miketalk_core::speech::Utterance),
}

pub struct MiketalkSrc {
    outputs: Outputs,
    settings: Mutex<Settings>,
    provided: Mutex<Provided>,
    state: Mutex<Option<State>>,
}

#[glib::object_subclass]
impl ObjectSubclass for MiketalkSrc {
    const NAME: &'static str = "GstMiketalkSrc";
    type Type = super::MiketalkSrc;
    type ParentType = gst::Element;

    fn with_class(klass: &Self::Class) -> Self {
        MiketalkSrc {
            outputs: Outputs::new(|name| klass.pad_template(name), output::Upstream::None),
            settings: Mutex::new(Settings::default()),
            provided: Mutex::new(Provided::default()),
            state: Mutex::new(None),
        }
    }
}

impl ObjectImpl for MiketalkSrc {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            let mut all = vec![
                glib::ParamSpecString::builder("text")
                    .nick("Text")
                    .blurb(
                        "The text to speak: English, at most 1 MiB of UTF-8. Live, each new \
                         text set while playing is queued and spoken in turn",
                    )
                    .mutable_playing()
                    .build(),
                glib::ParamSpecString::builder("location")
                    .nick("Location")
                    .blurb("A UTF-8 text file to speak instead of text, at most 1 MiB")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("is-live")
                    .nick("Live")
                    .blurb(
                        "Live: the face plays from the start, at rest, paced on the pipeline \
                         clock, and speaks each text given while playing (the text property, \
                         the say signal). Not live: it speaks the text and ends",
                    )
                    .default_value(false)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("latency")
                    .nick("Latency")
                    .blurb(
                        "Live: the most a frame may enter the pipeline after its time, in \
                         milliseconds, which the latency query reports for sinks to allow for",
                    )
                    .maximum(MAX_LATENCY_MS)
                    .default_value(DEFAULT_LATENCY_MS)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("audio-location")
                    .nick("Audio location")
                    .blurb(
                        "A recording (any audio GStreamer decodes) to give the face instead of \
                         a text: its samples go out untouched, and no Festival starts. Not live",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("recognize")
                    .nick("Recognize")
                    .blurb(
                        "Recognize the recording's phones (US English, pocketsphinx, which \
                         scripts/setup.sh installs) instead of reading timings-location",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("timings-location")
                    .nick("Timings location")
                    .blurb(
                        "The recording's phones or visemes with their times (TextGrid, .lab, \
                         Polly marks, Azure visemes, Rhubarb, TSV); unset: the jaw follows the \
                         voice's loudness alone",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("timings-format", TimingsFormat::Auto)
                    .nick("Timings format")
                    .blurb("How the timing file is written; auto: by its name and content")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("phone-set", PhoneSet::Auto)
                    .nick("Phone set")
                    .blurb(
                        "The timing file's phone set; auto: the set that knows most of its labels",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("tts", Tts::Festival)
                    .nick("Speech engine")
                    .blurb(
                        "What speaks the text (its voice in voice; Festival's default voice \
                         there means the engine's). Not live",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("queue-size")
                    .nick("Queue size")
                    .blurb("Live: how many texts may wait to be spoken; beyond, say refuses them")
                    .minimum(1)
                    .maximum(MAX_QUEUE)
                    .default_value(DEFAULT_QUEUE)
                    .mutable_ready()
                    .build(),
            ];
            // After text and location: voice, model, fps, coarticulation.
            all.splice(2..2, FaceSettings::properties());
            all
        });
        PROPERTIES.as_ref()
    }

    fn signals() -> &'static [glib::subclass::Signal] {
        static SIGNALS: LazyLock<Vec<glib::subclass::Signal>> = LazyLock::new(|| {
            vec![
                // Queues a text (live); returns its utterance id, 0 if it was refused.
                glib::subclass::Signal::builder("say")
                    .param_types([String::static_type()])
                    .return_type::<u64>()
                    .action()
                    .class_handler(|args| {
                        let element = args[0].get::<super::MiketalkSrc>().expect("the element");
                        let text = args[1].get::<String>().unwrap_or_default();
                        Some(element.imp().say(&text).to_value())
                    })
                    .build(),
                // Cuts what is said and drops what waits: the face goes back to rest.
                glib::subclass::Signal::builder("interrupt")
                    .action()
                    .class_handler(|args| {
                        let element = args[0].get::<super::MiketalkSrc>().expect("the element");
                        element.imp().interrupt();
                        None
                    })
                    .build(),
            ]
        });
        SIGNALS.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let string = || {
            value
                .get::<Option<String>>()
                .expect("type checked upstream")
        };
        if pspec.name() == "text"
            && let Some(shared) = self.live_shared()
        {
            // Live and playing: a new text to say.
            if let Some(text) = string() {
                self.say_with(&shared, &text);
            }
            return;
        }
        let mut settings = lock(&self.settings);
        if settings.face.set(pspec.name(), value) {
            return;
        }
        match pspec.name() {
            "text" => settings.text = string(),
            "location" => settings.location = string().map(PathBuf::from),
            "is-live" => settings.is_live = value.get().expect("type checked upstream"),
            "latency" => settings.latency_ms = value.get().expect("type checked upstream"),
            "queue-size" => settings.queue = value.get().expect("type checked upstream"),
            "audio-location" => settings.audio_location = string().map(PathBuf::from),
            "timings-location" => settings.timings_location = string().map(PathBuf::from),
            "recognize" => settings.recognize = value.get().expect("type checked upstream"),
            "timings-format" => {
                settings.timings_format = value.get().expect("type checked upstream")
            }
            "phone-set" => settings.phone_set = value.get().expect("type checked upstream"),
            "tts" => settings.tts = value.get().expect("type checked upstream"),
            name => unimplemented!("property {name}"),
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        let settings = lock(&self.settings);
        if let Some(value) = settings.face.get(pspec.name()) {
            return value;
        }
        match pspec.name() {
            "text" => settings.text.to_value(),
            "location" => settings
                .location
                .as_ref()
                .map(|p| p.display().to_string())
                .to_value(),
            "is-live" => settings.is_live.to_value(),
            "latency" => settings.latency_ms.to_value(),
            "queue-size" => settings.queue.to_value(),
            "audio-location" => path_value(settings.audio_location.as_deref()),
            "timings-location" => path_value(settings.timings_location.as_deref()),
            "recognize" => settings.recognize.to_value(),
            "timings-format" => settings.timings_format.to_value(),
            "phone-set" => settings.phone_set.to_value(),
            "tts" => settings.tts.to_value(),
            name => unimplemented!("property {name}"),
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        self.outputs.add_to(&*obj);
        // A source: bins send it EOS and seeks, and count it in their latency.
        obj.set_element_flags(gst::ElementFlags::SOURCE);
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
                 viseme images: raw video (I420 or RGB) on the video pad, S16LE mono audio \
                 on the audio pad; live, it speaks each text it is given",
                "miketalk",
            )
        });
        Some(&*METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(output::templates);
        TEMPLATES.as_ref()
    }

    fn send_event(&self, event: gst::Event) -> bool {
        match event.view() {
            // As a source does: finish what is queued, then EOS on both pads.
            gst::EventView::Eos(_) => {
                gst::debug!(CAT, imp = self, "asked to end the stream");
                self.outputs.finish();
                true
            }
            // A seek goes to a src pad, which refuses it: the face cannot go back.
            _ => self.parent_send_event(event),
        }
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
        if transition == gst::StateChange::PausedToReady {
            // Unlock first: the producer stops, and the pad tasks let go of their stream
            // locks, which deactivating the pads waits for.
            self.outputs.halt();
        }
        let mut success = self.parent_change_state(transition)?;
        match transition {
            gst::StateChange::ReadyToPaused => {
                if let Some(prepared) = prepared
                    && let Err(e) = self.start(prepared)
                {
                    self.post_error_message(e);
                    self.stop();
                    // Back to READY as if the change had not begun: inactive pads.
                    for pad in [&self.outputs.video, &self.outputs.audio] {
                        let _ = pad.set_active(false);
                    }
                    return Err(gst::StateChangeError);
                }
            }
            // The pads are inactive (flushing) now: a push returns at once.
            gst::StateChange::PausedToReady => self.stop(),
            _ => {}
        }
        // A live source produces nothing to preroll on.
        if lock(&self.settings).is_live
            && matches!(
                transition,
                gst::StateChange::ReadyToPaused | gst::StateChange::PlayingToPaused
            )
        {
            success = gst::StateChangeSuccess::NoPreroll;
        }
        Ok(success)
    }
}

impl MiketalkSrc {
    /// Hands the element a model and a started Festival to use instead of loading its
    /// `model` and starting Festival with its `voice`, for its next start.
    pub fn provide(&self, model: Arc<FaceModel>, festival: Festival) {
        let mut p = lock(&self.provided);
        p.model = Some(model);
        p.festival = Some(festival);
    }

    /// Hands the element a model and a started speech engine (espeak-ng, say) to speak
    /// its text with on its next start, instead of starting one: not live.
    pub fn provide_speaker(&self, model: Arc<FaceModel>, speaker: Box<dyn Speaker>) {
        let mut p = lock(&self.provided);
        p.model = Some(model);
        p.speaker = Some(speaker);
    }

    /// Hands the element a model and a recording made ready (see [`recording::voiced`]) to
    /// speak on its next start, instead of its text and audio properties: no Festival starts.
    pub fn provide_recording(
        &self,
        model: Arc<FaceModel>,
        recording: miketalk_core::speech::Utterance,
    ) {
        let mut p = lock(&self.provided);
        p.model = Some(model);
        p.recording = Some(recording);
    }

    /// Makes the live face take its texts from `shared`, and report there what it does.
    pub fn attach(&self, shared: Arc<Shared>) {
        lock(&self.provided).shared = Some(shared);
    }

    /// The live face's state, while it runs.
    fn live_shared(&self) -> Option<Arc<Shared>> {
        match lock(&self.state).as_ref() {
            Some(State::Live { shared, .. }) => Some(Arc::clone(shared)),
            _ => None,
        }
    }

    fn say(&self, text: &str) -> u64 {
        match self.live_shared() {
            Some(shared) => self.say_with(&shared, text),
            None => {
                gst::element_imp_warning!(
                    self,
                    gst::ResourceError::Settings,
                    ("say works while a live miketalksrc plays (is-live=true): set text instead")
                );
                0
            }
        }
    }

    fn say_with(&self, shared: &Shared, text: &str) -> u64 {
        let refused = |why: &str| {
            gst::element_imp_warning!(self, gst::ResourceError::Settings, ("{why}"));
            0
        };
        if text.len() > MAX_TEXT_BYTES {
            return refused("the text is larger than 1 MiB: split it into smaller parts");
        }
        match shared.enqueue(text, false) {
            Ok(id) => id,
            Err(Refusal::Empty) => refused(UNSPEAKABLE),
            Err(Refusal::QueueFull) => {
                refused("the queue of texts is full: wait for one to be spoken, or interrupt")
            }
            Err(Refusal::Unavailable) => refused("Festival has stopped: nothing more can be said"),
        }
    }

    fn interrupt(&self) {
        if let Some(shared) = self.live_shared() {
            shared.interrupt();
        }
    }

    /// The text, the model and a started Festival, or the one sentence that says why not.
    fn prepare(&self) -> Result<Prepared, gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let provided = lock(&self.provided).recording.take();
        if provided.is_some() || settings.audio_location.is_some() {
            return self.prepare_recording(&settings, provided);
        }
        if settings.timings_location.is_some() || settings.recognize {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("timings-location or recognize is set but audio-location is not: they are for a recording")
            ));
        }
        let text = read_text(&settings)?;
        if text.is_none() && !settings.is_live {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("there is nothing to speak: set the text or location property")
            ));
        }
        let speaker = lock(&self.provided).speaker.take();
        if speaker.is_some() || settings.tts != Tts::Festival {
            return self.prepare_speaker(&settings, text, speaker);
        }
        let given = {
            let mut p = lock(&self.provided);
            p.model.clone().map(|m| (m, p.festival.take()))
        };
        let face = Face::prepare(
            settings.face.model.as_deref(),
            &settings.face.voice,
            settings.face.fps,
            given,
        )?;
        Ok(Prepared {
            text,
            coarticulation: settings.face.coarticulation,
            life: settings.face.life(0),
            model: face.model,
            voice: Voice::Festival(face.festival),
            format: face.format,
        })
    }

    /// The text to speak with an engine other than Festival, `provided` or started from
    /// the `tts` and `voice` properties, and the model.
    fn prepare_speaker(
        &self,
        settings: &Settings,
        text: Option<String>,
        provided: Option<Box<dyn Speaker>>,
    ) -> Result<Prepared, gst::ErrorMessage> {
        if settings.is_live {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("a live face speaks with Festival: set tts=festival, or is-live=false")
            ));
        }
        let init = |e: tts::Error| gst::error_msg!(gst::LibraryError::Init, ("{e}"));
        let mut speaker = match provided {
            Some(s) => s,
            None => {
                let voice = settings.face.voice.as_str();
                let voice = (voice != festival::DEFAULT_VOICE).then_some(voice);
                tts::Engine::from(settings.tts).start(voice).map_err(init)?
            }
        };
        let sample_rate = speaker.sample_rate().map_err(init)?;
        self.prepared(settings, text, Voice::Engine(speaker), sample_rate)
    }

    /// What `start` takes: the model (provided, or at `model`), and the format of its
    /// frames with the voice's audio at `sample_rate`.
    fn prepared(
        &self,
        settings: &Settings,
        text: Option<String>,
        voice: Voice,
        sample_rate: u32,
    ) -> Result<Prepared, gst::ErrorMessage> {
        let given = lock(&self.provided).model.clone();
        let model = load_model(settings.face.model.as_deref(), given)?;
        let format = Format {
            width: model.width,
            height: model.height,
            fps: settings.face.fps,
            sample_rate,
        };
        Ok(Prepared {
            text,
            coarticulation: settings.face.coarticulation,
            life: settings.face.life(0),
            model,
            voice,
            format,
        })
    }

    /// A recording to speak, `provided` or read from `audio-location` with its timings
    /// (their warnings posted), and the model: no Festival.
    fn prepare_recording(
        &self,
        settings: &Settings,
        provided: Option<miketalk_core::speech::Utterance>,
    ) -> Result<Prepared, gst::ErrorMessage> {
        let refuse = |why: &str| Err(gst::error_msg!(gst::ResourceError::Settings, ("{why}")));
        if settings.is_live {
            return refuse("audio-location plays a recording to its end: it needs is-live=false");
        }
        if settings.text.is_some() || settings.location.is_some() {
            return refuse(
                "both a text (text or location) and audio-location are set: set one, the face \
                 says either",
            );
        }
        let utterance = match (provided, &settings.audio_location) {
            (Some(u), _) => u,
            (None, Some(audio)) => {
                // The readers open only regular files, without blocking: a FIFO or a
                // device is refused in their sentence, not waited on.
                let input = |e: &dyn std::fmt::Display| {
                    gst::error_msg!(gst::ResourceError::Settings, ("{e}"))
                };
                let format = settings.timings_format.format();
                let set = settings.phone_set.set();
                let voiced = match (settings.recognize, &settings.timings_location) {
                    (true, Some(_)) => {
                        return refuse(
                            "both recognize and timings-location are set: the phones come from one",
                        );
                    }
                    (true, None) => {
                        miketalk_core::recognize::voiced(audio).map_err(|e| input(&e))?
                    }
                    (false, timings) => recording::voiced(audio, timings.as_deref(), format, set)
                        .map_err(|e| input(&e))?,
                };
                for (file, warning) in &voiced.warnings {
                    gst::element_imp_warning!(
                        self,
                        gst::StreamError::Format,
                        ("{file}: {warning}")
                    );
                }
                voiced.utterance
            }
            (None, None) => return refuse("there is no recording to speak"),
        };
        let sample_rate = utterance.sample_rate;
        self.prepared(settings, None, Voice::Recording(utterance), sample_rate)
    }

    /// Negotiates the pads, starts their tasks and the producer.
    fn start(&self, p: Prepared) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let obj = self.obj();
        let latency = settings
            .is_live
            .then(|| gst::ClockTime::from_mseconds(u64::from(settings.latency_ms)));
        self.outputs.set_latency(latency);
        let feed = self.outputs.start(&*obj, p.format)?;
        let thread = |e: std::io::Error| {
            gst::error_msg!(gst::CoreError::Thread, ("can't start a thread: {e}"))
        };
        let state = if settings.is_live {
            let shared = lock(&self.provided)
                .shared
                .clone()
                .unwrap_or_else(|| Arc::new(Shared::new(settings.queue as usize)));
            if let Some(text) = &p.text {
                self.say_with(&shared, text);
            }
            let pace = live::Pace {
                fps: p.format.fps,
                sample_rate: p.format.sample_rate,
                coarticulation: settings.face.coarticulation.into(),
                life: p.life,
            };
            let weak = obj.downgrade();
            let notice = move |n: Notice| {
                if let Some(element) = weak.upgrade() {
                    element.imp().post_notice(&n);
                }
            };
            let out = live::Output {
                stop: feed.stop_handle(),
                deliver: Box::new(move |m| feed.deliver(m)),
                notice: Box::new(notice),
            };
            let Voice::Festival(festival) = p.voice else {
                return Err(gst::error_msg!(
                    gst::ResourceError::Settings,
                    ("a live face speaks texts with Festival, not a recording")
                ));
            };
            let engine = live::Engine::start(
                festival,
                p.model,
                Arc::clone(&shared),
                (pace, Clock::of(obj.upcast_ref())),
                out,
            )
            .map_err(thread)?;
            State::Live { engine, shared }
        } else {
            let weak = obj.downgrade();
            let handle = std::thread::Builder::new()
                .name("miketalksrc-render".into())
                .spawn(move || render_once(weak, p, feed))
                .map_err(thread)?;
            State::Once(handle)
        };
        *lock(&self.state) = Some(state);
        Ok(())
    }

    /// Stops the run: the producer and both pad tasks, joined.
    fn stop(&self) {
        self.outputs.stop();
        match lock(&self.state).take() {
            Some(State::Once(handle)) => {
                let joined = handle.join();
                if joined.is_err() {
                    gst::error!(CAT, imp = self, "the render thread panicked");
                }
            }
            Some(State::Live { engine, .. }) => engine.stop(),
            None => {}
        }
    }

    fn post_notice(&self, notice: &Notice) {
        post_notice(self.obj().upcast_ref(), notice);
    }

    fn post_progress(&self, done: usize, total: usize) {
        let structure = gst::Structure::builder("miketalk-progress")
            .field("done", done as u64)
            .field("total", total as u64)
            .build();
        let _ = self.obj().post_message(
            gst::message::Element::builder(structure)
                .src(&*self.obj())
                .build(),
        );
    }
}

fn path_value(path: Option<&Path>) -> glib::Value {
    path.map(|p| p.display().to_string()).to_value()
}

/// The text of `location` or `text` (None if neither is set), checked: there, within
/// [`MAX_TEXT_BYTES`], UTF-8, with something Festival can say.
fn read_text(settings: &Settings) -> Result<Option<String>, gst::ErrorMessage> {
    let limit = MAX_TEXT_BYTES >> 20;
    let text = match (&settings.text, &settings.location) {
        (Some(_), Some(_)) => {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("both text and location are set: set one")
            ));
        }
        (None, None) => return Ok(None),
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
    Ok(Some(text))
}

/// The text file at `path`: a regular file (a FIFO or a device is refused, and never
/// blocks the state change), at most [`MAX_TEXT_BYTES`], UTF-8.
fn read_file(path: &Path) -> Result<String, gst::ErrorMessage> {
    let name = path.display();
    let bytes = input::read_limited(path, MAX_TEXT_BYTES as u64).map_err(|e| {
        gst::error_msg!(
            gst::ResourceError::OpenRead,
            ("miketalksrc can't read the text file {name}: {e}")
        )
    })?;
    String::from_utf8(bytes).map_err(|_| {
        gst::error_msg!(
            gst::ResourceError::Read,
            ("miketalksrc can't read the text file {name}: it is not UTF-8 text")
        )
    })
}

/// Renders the one text into `feed`, telling the bus its start, progress and end; a
/// failure is posted as an error, and the pads end without EOS.
fn render_once(element: glib::WeakRef<super::MiketalkSrc>, mut p: Prepared, feed: Feed) {
    let text = p.text.take().unwrap_or_default();
    let with = |f: &dyn Fn(&MiketalkSrc)| {
        if let Some(element) = element.upgrade() {
            f(element.imp());
        }
    };
    with(&|imp| {
        imp.post_notice(&Notice::Started {
            id: 1,
            text: text.clone(),
            at: Duration::ZERO,
        })
    });
    let total = text.len();
    let speech = match &mut p.voice {
        Voice::Festival(festival) => render::Speech::Text {
            speaker: festival,
            text: &text,
        },
        Voice::Engine(speaker) => render::Speech::Text {
            speaker: speaker.as_mut(),
            text: &text,
        },
        Voice::Recording(utterance) => render::Speech::Recording(std::mem::replace(
            utterance,
            miketalk_core::speech::Utterance {
                text: String::new(),
                phones: Vec::new(),
                words: Vec::new(),
                sample_rate: utterance.sample_rate,
                samples: Vec::new(),
                offset: 0,
            },
        )),
    };
    let result = render::render(
        speech,
        render::Renderer::new(&p.model, p.format.fps, p.life),
        Lipsync::new(p.format.fps, p.model.silence()).coarticulated(p.coarticulation.into()),
        &|item| feed.deliver(item),
        feed.stop_flag(),
        &|done| with(&|imp| imp.post_progress(done, total)),
    );
    let problem = match result {
        Err(e) => Some((gst::StreamError::Failed, e.to_string())),
        // Festival may find no word in what looked speakable: no frames make no video.
        Ok(r) if r.frames == 0 && !r.cut => {
            Some((gst::StreamError::Format, UNSPEAKABLE.to_owned()))
        }
        Ok(r) => {
            with(&|imp| {
                gst::debug!(
                    CAT,
                    imp = imp,
                    "rendered {} frames, {} samples",
                    r.frames,
                    r.samples
                );
                let outcome = if r.cut {
                    Phase::Interrupted
                } else {
                    Phase::Done
                };
                let at = Duration::from_nanos(r.frames * 1_000_000_000 / u64::from(p.format.fps));
                imp.post_notice(&Notice::Ended { id: 1, outcome, at });
            });
            None
        }
    };
    if let Some((kind, message)) = problem {
        feed.fail();
        with(&|imp| gst::element_imp_error!(imp, kind, ("{message}")));
    }
    // The queues close here, after a failure is marked: the pads see the end after it.
    drop(feed);
}
