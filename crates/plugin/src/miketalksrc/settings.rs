//! `miketalksrc`'s properties and the settings they set.

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

use crate::{FaceSettings, PhoneSet, TimingsFormat, Tts};

/// The element's debug category.
pub(super) static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "miketalksrc",
        gst::DebugColorFlags::empty(),
        Some("miketalk talking-face source"),
    )
});

pub(super) const DEFAULT_LATENCY_MS: u32 = 100;
pub(super) const MAX_LATENCY_MS: u32 = 10_000;
pub(super) const DEFAULT_QUEUE: u32 = 16;
pub(super) const MAX_QUEUE: u32 = 1024;
/// The most text one run speaks, from `text` or `location`: hours of speech, and a bound
/// on what a stray property value (a whole file pasted in) can cost.
pub const MAX_TEXT_BYTES: usize = 1 << 20;

pub use miketalk_core::festival::scheme::UNSPEAKABLE;

#[derive(Debug, Clone)]
pub(super) struct Settings {
    pub(super) text: Option<String>,
    pub(super) location: Option<PathBuf>,
    pub(super) face: FaceSettings,
    pub(super) is_live: bool,
    pub(super) latency_ms: u32,
    pub(super) queue: u32,
    /// A recording to give a face instead of a text (not live).
    pub(super) audio_location: Option<PathBuf>,
    /// Its phones with their times; none: the jaw follows the voice's loudness.
    pub(super) timings_location: Option<PathBuf>,
    /// Auto: detected from the file's name and content.
    pub(super) timings_format: TimingsFormat,
    /// The speech engine that speaks the text.
    pub(super) tts: Tts,
    /// Auto: detected from the labels.
    pub(super) phone_set: PhoneSet,
    /// Recognize the recording's phones (pocketsphinx) instead of reading timings.
    pub(super) recognize: bool,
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

/// The element's properties: its own, with the face's after text and location.
pub(super) fn properties() -> Vec<glib::ParamSpec> {
    let mut all = vec![
        glib::ParamSpecString::builder("text")
            .nick("Text")
            .blurb(
                "The text to speak: English (with tts=espeak-ng, another language in Latin \
                 letters), at most 1 MiB of UTF-8. Live, each new text set while playing \
                 is queued and spoken in turn",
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
            .blurb("The timing file's phone set; auto: the set that knows most of its labels")
            .mutable_ready()
            .build(),
        glib::ParamSpecEnum::builder_with_default("tts", Tts::Festival)
            .nick("Speech engine")
            .blurb(
                "What speaks the text, live or not (its voice in voice; Festival's \
                 default voice there means the engine's)",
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
}

impl Settings {
    /// Sets the property `name` (a live text while playing is the element's to say).
    pub(super) fn set(&mut self, name: &str, value: &glib::Value) {
        let string = || {
            value
                .get::<Option<String>>()
                .expect("type checked upstream")
        };
        if self.face.set(name, value) {
            return;
        }
        match name {
            "text" => self.text = string(),
            "location" => self.location = string().map(PathBuf::from),
            "is-live" => self.is_live = value.get().expect("type checked upstream"),
            "latency" => self.latency_ms = value.get().expect("type checked upstream"),
            "queue-size" => self.queue = value.get().expect("type checked upstream"),
            "audio-location" => self.audio_location = string().map(PathBuf::from),
            "timings-location" => self.timings_location = string().map(PathBuf::from),
            "recognize" => self.recognize = value.get().expect("type checked upstream"),
            "timings-format" => self.timings_format = value.get().expect("type checked upstream"),
            "phone-set" => self.phone_set = value.get().expect("type checked upstream"),
            "tts" => self.tts = value.get().expect("type checked upstream"),
            name => unimplemented!("property {name}"),
        }
    }

    /// The value of the property `name`.
    pub(super) fn get(&self, name: &str) -> glib::Value {
        if let Some(value) = self.face.get(name) {
            return value;
        }
        match name {
            "text" => self.text.to_value(),
            "location" => self
                .location
                .as_ref()
                .map(|p| p.display().to_string())
                .to_value(),
            "is-live" => self.is_live.to_value(),
            "latency" => self.latency_ms.to_value(),
            "queue-size" => self.queue.to_value(),
            "audio-location" => path_value(self.audio_location.as_deref()),
            "timings-location" => path_value(self.timings_location.as_deref()),
            "recognize" => self.recognize.to_value(),
            "timings-format" => self.timings_format.to_value(),
            "phone-set" => self.phone_set.to_value(),
            "tts" => self.tts.to_value(),
            name => unimplemented!("property {name}"),
        }
    }
}

fn path_value(path: Option<&Path>) -> glib::Value {
    path.map(|p| p.display().to_string()).to_value()
}
