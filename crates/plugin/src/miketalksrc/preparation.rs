//! What happens between READY and PAUSED before anything runs: the text read, the model
//! loaded, the speech engine started or the recording read with its timings.

use std::path::Path;
use std::sync::{Arc, Mutex};

use gstreamer as gst;

use super::settings::{MAX_TEXT_BYTES, Settings, UNSPEAKABLE};
use crate::live::Shared;
use crate::{Coarticulation, Face, Tts, load_model, lock};
use miketalk_core::festival::{self, Festival};
use miketalk_core::frame::Format;
use miketalk_core::input;
use miketalk_core::model::FaceModel;
use miketalk_core::recording;
use miketalk_core::tts::{self, Speaker};

/// What a program linking the library hands the element instead of paths: a model it
/// has loaded, a Festival it has started, the state its control interface reads.
#[derive(Default)]
pub(super) struct Provided {
    pub(super) model: Option<Arc<FaceModel>>,
    pub(super) festival: Option<Festival>,
    /// Another engine started by the program, used instead of Festival.
    pub(super) speaker: Option<Box<dyn Speaker>>,
    pub(super) shared: Option<Arc<Shared>>,
    /// A recording made ready by the program (its timings read, its warnings shown).
    pub(super) recording: Option<miketalk_core::speech::Utterance>,
}

/// What the set-up gathers before anything runs.
pub(super) struct Prepared {
    pub(super) text: Option<String>,
    pub(super) coarticulation: Coarticulation,
    pub(super) life: miketalk_core::life::Life,
    pub(super) model: Arc<FaceModel>,
    pub(super) voice: Voice,
    pub(super) format: Format,
}

/// What the face speaks with: Festival, another engine, or a recording with its phones.
pub(super) enum Voice {
    Festival(Festival),
    Engine(Box<dyn Speaker>),
    Recording(miketalk_core::speech::Utterance),
}

/// The text, the model and a started Festival, or the one sentence that says why not:
/// from the element's `settings` and what a program has `provided`; the warnings of a
/// recording's timings are posted from `element`.
pub(super) fn prepare(
    element: &gst::Element,
    settings: &Settings,
    provided: &Mutex<Provided>,
) -> Result<Prepared, gst::ErrorMessage> {
    let given = lock(provided).recording.take();
    if given.is_some() || settings.audio_location.is_some() {
        return prepare_recording(element, settings, provided, given);
    }
    if settings.timings_location.is_some() || settings.recognize {
        return Err(gst::error_msg!(
            gst::ResourceError::Settings,
            ("timings-location or recognize is set but audio-location is not: they are for a recording")
        ));
    }
    let text = read_text(settings)?;
    if text.is_none() && !settings.is_live {
        return Err(gst::error_msg!(
            gst::ResourceError::Settings,
            ("there is nothing to speak: set the text or location property")
        ));
    }
    let speaker = lock(provided).speaker.take();
    if speaker.is_some() || settings.tts != Tts::Festival {
        return prepare_speaker(settings, provided, text, speaker);
    }
    let given = {
        let mut p = lock(provided);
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

/// The text to speak with an engine other than Festival, `given` by a program or
/// started from the `tts` and `voice` properties, and the model.
fn prepare_speaker(
    settings: &Settings,
    provided: &Mutex<Provided>,
    text: Option<String>,
    given: Option<Box<dyn Speaker>>,
) -> Result<Prepared, gst::ErrorMessage> {
    let init = |e: tts::Error| gst::error_msg!(gst::LibraryError::Init, ("{e}"));
    let mut speaker = match given {
        Some(s) => s,
        None => {
            let voice = settings.face.voice.as_str();
            let voice = (voice != festival::DEFAULT_VOICE).then_some(voice);
            tts::Engine::from(settings.tts).start(voice).map_err(init)?
        }
    };
    let sample_rate = speaker.sample_rate().map_err(init)?;
    prepared(
        settings,
        provided,
        text,
        Voice::Engine(speaker),
        sample_rate,
    )
}

/// What `start` takes: the model (provided, or at `model`), and the format of its
/// frames with the voice's audio at `sample_rate`.
fn prepared(
    settings: &Settings,
    provided: &Mutex<Provided>,
    text: Option<String>,
    voice: Voice,
    sample_rate: u32,
) -> Result<Prepared, gst::ErrorMessage> {
    let given = lock(provided).model.clone();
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

/// A recording to speak, `given` by a program or read from `audio-location` with its
/// timings (their warnings posted from `element`), and the model: no Festival.
fn prepare_recording(
    element: &gst::Element,
    settings: &Settings,
    provided: &Mutex<Provided>,
    given: Option<miketalk_core::speech::Utterance>,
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
    let utterance = match (given, &settings.audio_location) {
        (Some(u), _) => u,
        (None, Some(audio)) => {
            // The readers open only regular files, without blocking: a FIFO or a
            // device is refused in their sentence, not waited on.
            let input =
                |e: &dyn std::fmt::Display| gst::error_msg!(gst::ResourceError::Settings, ("{e}"));
            let format = settings.timings_format.format();
            let set = settings.phone_set.set();
            let voiced = match (settings.recognize, &settings.timings_location) {
                (true, Some(_)) => {
                    return refuse(
                        "both recognize and timings-location are set: the phones come from one",
                    );
                }
                (true, None) => miketalk_core::recognize::voiced(audio).map_err(|e| input(&e))?,
                (false, timings) => recording::voiced(audio, timings.as_deref(), format, set)
                    .map_err(|e| input(&e))?,
            };
            for (file, warning) in &voiced.warnings {
                gst::element_warning!(element, gst::StreamError::Format, ("{file}: {warning}"));
            }
            voiced.utterance
        }
        (None, None) => return refuse("there is no recording to speak"),
    };
    let sample_rate = utterance.sample_rate;
    prepared(
        settings,
        provided,
        None,
        Voice::Recording(utterance),
        sample_rate,
    )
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
