//! The GStreamer plugin `miketalk` (libgstmiketalk.so): its elements, registered when
//! GStreamer loads the library from its plugin path, or statically by the binary.

mod buffers;
pub mod live;
pub mod miketalk;
pub mod miketalksrc;
mod output;

use std::path::Path;
use std::sync::Arc;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

use crate::live::{Notice, Phase};
use miketalk_core::festival::{self, Festival};
use miketalk_core::frame::Format;
use miketalk_core::model::{self, FaceModel};

/// A lock whose holder panicked is taken as it is: every critical section in the
/// elements leaves its data consistent.
fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn plugin_init(plugin: &gst::Plugin) -> Result<(), gst::glib::BoolError> {
    miketalksrc::register(plugin)?;
    miketalk::register(plugin)
}

/// The `coarticulation` property of both elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, glib::Enum)]
#[enum_type(name = "GstMiketalkCoarticulation")]
pub enum Coarticulation {
    /// Every viseme reached in full, a morph between two at a time (the paper's).
    #[enum_value(
        name = "None: every viseme in full, two at a time (the paper)",
        nick = "none"
    )]
    None,
    /// Dominance functions mixing up to three visemes; short phones undershoot.
    #[enum_value(
        name = "Dominance: visemes mixed by their phones' pull",
        nick = "dominance"
    )]
    Dominance,
    /// Lip trajectories solved per sentence, every phone a target of its own tolerance.
    #[default]
    #[enum_value(
        name = "Trajectory: the smoothest path through every phone's target",
        nick = "trajectory"
    )]
    Trajectory,
}

impl From<Coarticulation> for miketalk_core::lipsync::Coarticulation {
    fn from(c: Coarticulation) -> Self {
        match c {
            Coarticulation::None => miketalk_core::lipsync::Coarticulation::None,
            Coarticulation::Dominance => miketalk_core::lipsync::Coarticulation::Dominance,
            Coarticulation::Trajectory => miketalk_core::lipsync::Coarticulation::Trajectory,
        }
    }
}

/// The `tts` property of `miketalksrc`: what speaks the text.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, glib::Enum)]
#[enum_type(name = "GstMiketalkTts")]
pub enum Tts {
    #[default]
    #[enum_value(name = "Festival: a process, its voices (voice)", nick = "festival")]
    Festival,
    #[enum_value(
        name = "eSpeak NG: its languages (voice), in its library",
        nick = "espeak-ng"
    )]
    EspeakNg,
    #[enum_value(
        name = "Flite: kal, kal16, awb, rms or slt (voice), in its library",
        nick = "flite"
    )]
    Flite,
}

impl From<Tts> for miketalk_core::tts::Engine {
    fn from(t: Tts) -> Self {
        match t {
            Tts::Festival => miketalk_core::tts::Engine::Festival,
            Tts::EspeakNg => miketalk_core::tts::Engine::EspeakNg,
            Tts::Flite => miketalk_core::tts::Engine::Flite,
        }
    }
}

/// The `timings-format` property of `miketalksrc`: how its timing file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, glib::Enum)]
#[enum_type(name = "GstMiketalkTimingsFormat")]
pub enum TimingsFormat {
    #[default]
    #[enum_value(name = "Auto: by the file's name and content", nick = "auto")]
    Auto,
    #[enum_value(name = "Praat TextGrid, long or short", nick = "textgrid")]
    TextGrid,
    #[enum_value(name = "HTK/HTS or Festival labels", nick = "lab")]
    Lab,
    #[enum_value(name = "Amazon Polly speech marks", nick = "polly")]
    Polly,
    #[enum_value(name = "Azure viseme events", nick = "azure")]
    Azure,
    #[enum_value(name = "Rhubarb Lip Sync mouth cues", nick = "rhubarb")]
    Rhubarb,
    #[enum_value(name = "start end phone lines, seconds", nick = "tsv")]
    Tsv,
}

impl TimingsFormat {
    /// The format named, None for detection.
    pub fn format(self) -> Option<miketalk_core::timings::Format> {
        use miketalk_core::timings::Format;
        match self {
            TimingsFormat::Auto => None,
            TimingsFormat::TextGrid => Some(Format::TextGrid),
            TimingsFormat::Lab => Some(Format::Lab),
            TimingsFormat::Polly => Some(Format::Polly),
            TimingsFormat::Azure => Some(Format::Azure),
            TimingsFormat::Rhubarb => Some(Format::Rhubarb),
            TimingsFormat::Tsv => Some(Format::Tsv),
        }
    }
}

/// The `phone-set` property of `miketalksrc`: the phone set of its timing file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, glib::Enum)]
#[enum_type(name = "GstMiketalkPhoneSet")]
pub enum PhoneSet {
    #[default]
    #[enum_value(name = "Auto: the set that knows most of the labels", nick = "auto")]
    Auto,
    #[enum_value(name = "Festival's US English (radio)", nick = "radio")]
    Radio,
    #[enum_value(name = "Festival's British English (mrpa)", nick = "mrpa")]
    Mrpa,
    #[enum_value(name = "ARPAbet, as CMUdict and MFA write it", nick = "arpabet")]
    Arpabet,
    #[enum_value(name = "SAMPA for English", nick = "sampa")]
    Sampa,
    #[enum_value(name = "X-SAMPA", nick = "x-sampa")]
    XSampa,
    #[enum_value(name = "IPA, the English subset", nick = "ipa")]
    Ipa,
}

impl PhoneSet {
    /// The set named, None for detection.
    pub fn set(self) -> Option<miketalk_core::phoneme::PhoneSet> {
        use miketalk_core::phoneme::PhoneSet as P;
        match self {
            PhoneSet::Auto => None,
            PhoneSet::Radio => Some(P::Radio),
            PhoneSet::Mrpa => Some(P::Mrpa),
            PhoneSet::Arpabet => Some(P::Arpabet),
            PhoneSet::Sampa => Some(P::Sampa),
            PhoneSet::XSampa => Some(P::XSampa),
            PhoneSet::Ipa => Some(P::Ipa),
        }
    }
}

const DEFAULT_FPS: u32 = 25;

/// The settings both elements have: the voice, the face, the frame rate, how the mouth
/// moves and how the face lives, as the properties `voice`, `model`, `fps`,
/// `coarticulation`, `blinks`, `head-motion` and `seed`.
#[derive(Debug, Clone)]
struct FaceSettings {
    voice: String,
    model: Option<std::path::PathBuf>,
    fps: u32,
    coarticulation: Coarticulation,
    blinks: bool,
    head_motion: f64,
    seed: u64,
}

impl Default for FaceSettings {
    fn default() -> Self {
        let life = miketalk_core::life::Life::default();
        FaceSettings {
            voice: festival::DEFAULT_VOICE.to_owned(),
            model: None,
            fps: DEFAULT_FPS,
            coarticulation: Coarticulation::default(),
            blinks: life.blinks,
            head_motion: f64::from(life.head_motion),
            seed: life.seed,
        }
    }
}

impl FaceSettings {
    /// How the face lives, its first frame being frame `first_frame` of the stream.
    fn life(&self, first_frame: u64) -> miketalk_core::life::Life {
        miketalk_core::life::Life {
            blinks: self.blinks,
            head_motion: self.head_motion as f32,
            seed: self.seed,
            first_frame,
        }
    }

    /// Their properties.
    fn properties() -> Vec<glib::ParamSpec> {
        let life = miketalk_core::life::Life::default();
        vec![
            glib::ParamSpecString::builder("voice")
                .nick("Voice")
                .blurb("The Festival voice to speak with")
                .default_value(Some(festival::DEFAULT_VOICE))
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
                .minimum(output::MIN_FPS)
                .maximum(output::MAX_FPS)
                .default_value(DEFAULT_FPS)
                .mutable_ready()
                .build(),
            glib::ParamSpecEnum::builder_with_default("coarticulation", Coarticulation::default())
                .nick("Coarticulation")
                .blurb("How the mouth goes from viseme to viseme")
                .mutable_ready()
                .build(),
            glib::ParamSpecBoolean::builder("blinks")
                .nick("Blinks")
                .blurb("Whether the eyes blink (with a model that has eye frames)")
                .default_value(life.blinks)
                .mutable_ready()
                .build(),
            glib::ParamSpecDouble::builder("head-motion")
                .nick("Head motion")
                .blurb("How much the head moves: 0 still, 1 as much as the real talker")
                .minimum(0.0)
                .maximum(1.0)
                .default_value(f64::from(life.head_motion))
                .mutable_ready()
                .build(),
            glib::ParamSpecUInt64::builder("seed")
                .nick("Seed")
                .blurb("The seed of the blinks' and the head's random motion")
                .default_value(life.seed)
                .mutable_ready()
                .build(),
        ]
    }

    /// Sets property `name` if it is one of theirs; false if it is not.
    fn set(&mut self, name: &str, value: &glib::Value) -> bool {
        let string = || {
            value
                .get::<Option<String>>()
                .expect("type checked upstream")
        };
        match name {
            "voice" => self.voice = string().unwrap_or_else(|| festival::DEFAULT_VOICE.to_owned()),
            "model" => self.model = string().map(std::path::PathBuf::from),
            "fps" => self.fps = value.get().expect("type checked upstream"),
            "coarticulation" => self.coarticulation = value.get().expect("type checked upstream"),
            "blinks" => self.blinks = value.get().expect("type checked upstream"),
            "head-motion" => self.head_motion = value.get().expect("type checked upstream"),
            "seed" => self.seed = value.get().expect("type checked upstream"),
            _ => return false,
        }
        true
    }

    /// Property `name`, if it is one of theirs.
    fn get(&self, name: &str) -> Option<glib::Value> {
        Some(match name {
            "voice" => self.voice.to_value(),
            "model" => self
                .model
                .as_ref()
                .map(|p| p.display().to_string())
                .to_value(),
            "fps" => self.fps.to_value(),
            "coarticulation" => self.coarticulation.to_value(),
            "blinks" => self.blinks.to_value(),
            "head-motion" => self.head_motion.to_value(),
            "seed" => self.seed.to_value(),
            _ => return None,
        })
    }
}

/// What an element speaks with: the model, a started Festival, and the format they make.
struct Face {
    model: Arc<FaceModel>,
    festival: Festival,
    format: Format,
}

impl Face {
    /// Loads the model at `path` (the default model if None) unless one is `given`, and
    /// starts Festival with `voice` unless one is given; or the sentence that says why not.
    fn prepare(
        path: Option<&Path>,
        voice: &str,
        fps: u32,
        given: Option<(Arc<FaceModel>, Option<Festival>)>,
    ) -> Result<Face, gst::ErrorMessage> {
        let (model, festival) = given.map_or((None, None), |(m, f)| (Some(m), f));
        let model = load_model(path, model)?;
        let init = |e: festival::Error| gst::error_msg!(gst::LibraryError::Init, ("{e}"));
        let mut festival = match festival {
            Some(f) => f,
            None => Festival::start(festival::Settings {
                voice: Some(voice.to_owned()),
                ..Default::default()
            })
            .map_err(init)?,
        };
        let format = Format {
            width: model.width,
            height: model.height,
            fps,
            sample_rate: festival.sample_rate().map_err(init)?,
        };
        Ok(Face {
            model,
            festival,
            format,
        })
    }
}

/// The model `given`, or the one at `path` (the default model if None) loaded; or the
/// sentence that says why not.
fn load_model(
    path: Option<&Path>,
    given: Option<Arc<FaceModel>>,
) -> Result<Arc<FaceModel>, gst::ErrorMessage> {
    if let Some(m) = given {
        return Ok(m);
    }
    // The loader opens only a regular file, without blocking: a FIFO or a device as the
    // model is refused in its sentence, not waited on.
    Ok(Arc::new(model::load_or_default(path, &|_, _| {}).map_err(
        |e| {
            let which = path.map_or_else(
                || "the default model".to_owned(),
                |p| format!("the model {}", p.display()),
            );
            gst::error_msg!(gst::ResourceError::OpenRead, ("can't load {which}: {e}"))
        },
    )?))
}

/// Posts an utterance's start or end on the bus as an element message from `element`:
/// `miketalk-utterance-start` (id, text, stream-time) or `miketalk-utterance-end` (id,
/// outcome: done, failed or interrupted; stream-time).
fn post_notice(element: &gst::Element, notice: &Notice) {
    let at = |d: &std::time::Duration| gst::ClockTime::from_nseconds(d.as_nanos() as u64);
    let structure = match notice {
        Notice::Started { id, text, at: t } => gst::Structure::builder("miketalk-utterance-start")
            .field("id", id)
            .field("text", text)
            .field("stream-time", at(t))
            .build(),
        Notice::Ended { id, outcome, at: t } => {
            let outcome = match outcome {
                Phase::Failed => "failed",
                Phase::Interrupted => "interrupted",
                _ => "done",
            };
            gst::Structure::builder("miketalk-utterance-end")
                .field("id", id)
                .field("outcome", outcome)
                .field("stream-time", at(t))
                .build()
        }
    };
    let _ = element.post_message(
        gst::message::Element::builder(structure)
            .src(element)
            .build(),
    );
}

// The crate declares no licence; GStreamer accepts "unknown" and shows it as such.
gst::plugin_define!(
    miketalk,
    "Text to a talking face: Festival speech and a face morphed between visemes",
    plugin_init,
    env!("CARGO_PKG_VERSION"),
    // GStreamer's name for the MIT licence of Cargo.toml.
    "MIT/X11",
    "miketalk",
    "miketalk",
    "miketalk"
);

/// Registers the plugin's elements in this process, for a program linked with the
/// library rather than loading it from GST_PLUGIN_PATH. Call after `gst::init`; calling
/// it again is harmless.
///
/// The static elements win over a copy of the plugin installed in a plugin folder: their
/// factories are pointed at this process's types, so the file is never loaded beside them.
pub fn register_static() -> Result<(), gst::glib::BoolError> {
    static REGISTERED: std::sync::OnceLock<Result<(), gst::glib::BoolError>> =
        std::sync::OnceLock::new();
    REGISTERED.get_or_init(plugin_register_static).clone()
}
