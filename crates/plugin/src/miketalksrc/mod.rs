//! `miketalksrc`: a source element speaking a text as a talking face, on two pads:
//! `video` (raw I420 or RGB at the model's size) and `audio` (Festival's S16LE mono); live,
//! the face plays at rest and speaks each text it is given.

mod imp;
mod preparation;
mod run;
mod settings;

pub use settings::{MAX_TEXT_BYTES, UNSPEAKABLE};

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

glib::wrapper! {
    pub struct MiketalkSrc(ObjectSubclass<imp::MiketalkSrc>) @extends gst::Element, gst::Object;
}

pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "miketalksrc",
        gst::Rank::NONE,
        MiketalkSrc::static_type(),
    )
}

impl MiketalkSrc {
    /// Hands the element a loaded model and a started Festival for its next start,
    /// instead of its `model` and `voice` properties.
    pub fn provide(
        &self,
        model: std::sync::Arc<miketalk_core::model::FaceModel>,
        festival: miketalk_core::festival::Festival,
    ) {
        self.imp().provide(model, festival);
    }

    /// Hands the element a loaded model and a started speech engine (espeak-ng, say) for
    /// its next start: it speaks its text with that (or, live, what it is told), and
    /// starts no Festival.
    pub fn provide_speaker(
        &self,
        model: std::sync::Arc<miketalk_core::model::FaceModel>,
        speaker: Box<dyn miketalk_core::tts::Speaker>,
    ) {
        self.imp().provide_speaker(model, speaker);
    }

    /// Hands the element a loaded model and a recording made ready with its phones
    /// ([`miketalk_core::recording::voiced`]) for its next start: it speaks that, and starts no
    /// Festival.
    pub fn provide_recording(
        &self,
        model: std::sync::Arc<miketalk_core::model::FaceModel>,
        recording: miketalk_core::speech::Utterance,
    ) {
        self.imp().provide_recording(model, recording);
    }

    /// Makes the live face take its texts from `shared` and report there what it does.
    pub fn attach(&self, shared: std::sync::Arc<crate::live::Shared>) {
        self.imp().attach(shared);
    }
}
