//! `miketalksrc`'s GObject and element glue: its properties and signals, its state
//! changes, and what a program hands it. The settings are in `settings`, the set-up in
//! `preparation`, the run in `run`.

use std::sync::{Arc, LazyLock, Mutex};

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

use super::preparation::{self, Prepared, Provided};
use super::run::{self, State};
use super::settings::{self, CAT, Settings};
use crate::live::{Clock, Shared};
use crate::lock;
use crate::output::{self, Outputs};
use miketalk_core::festival::Festival;
use miketalk_core::model::FaceModel;
use miketalk_core::tts::Speaker;

pub struct MiketalkSrc {
    pub(super) outputs: Outputs,
    pub(super) settings: Mutex<Settings>,
    pub(super) provided: Mutex<Provided>,
    pub(super) state: Mutex<Option<State>>,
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
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(settings::properties);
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
                run::say_with(&self.obj(), &shared, &text);
            }
            return;
        }
        lock(&self.settings).set(pspec.name(), value);
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        lock(&self.settings).get(pspec.name())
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
        match transition {
            gst::StateChange::PausedToReady => {
                // Unlock first: the producer stops (its clock wait unscheduled), and the
                // pad tasks let go of their stream locks, which deactivating the pads
                // waits for.
                self.outputs.halt();
            }
            // Out of PLAYING: the live stream's clock wait is unscheduled, and it waits
            // for PLAYING again, as a live source's create does.
            gst::StateChange::PlayingToPaused => {
                if let Some(clock) = self.live_clock() {
                    clock.paused();
                }
            }
            _ => {}
        }
        let mut success = self.parent_change_state(transition)?;
        match transition {
            // The base time is set: the live stream's running time starts.
            gst::StateChange::PausedToPlaying => {
                if let Some(clock) = self.live_clock() {
                    clock.playing();
                }
            }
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
    /// The set-up of a start, from the settings as they are now.
    fn prepare(&self) -> Result<Prepared, gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        preparation::prepare(self.obj().upcast_ref(), &settings, &self.provided)
    }

    /// Negotiates the pads, starts their tasks and the producer, with the settings as
    /// they are now.
    fn start(&self, p: Prepared) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let state = run::start(&self.obj(), &self.outputs, &settings, &self.provided, p)?;
        *lock(&self.state) = Some(state);
        Ok(())
    }

    /// Stops the run: the producer and both pad tasks, joined.
    fn stop(&self) {
        run::stop(&self.obj(), &self.outputs, &self.state);
    }

    /// The live stream's clock wait, while it runs: told when the element plays and
    /// stops playing.
    fn live_clock(&self) -> Option<Clock> {
        lock(&self.state).as_ref().and_then(State::live_clock)
    }

    /// The live face's state, while it runs.
    fn live_shared(&self) -> Option<Arc<Shared>> {
        lock(&self.state).as_ref().and_then(State::live_shared)
    }

    fn say(&self, text: &str) -> u64 {
        run::say(&self.obj(), self.live_shared(), text)
    }

    fn interrupt(&self) {
        if let Some(shared) = self.live_shared() {
            shared.interrupt();
        }
    }

    /// Hands the element a model and a started Festival to use instead of loading its
    /// `model` and starting Festival with its `voice`, for its next start.
    pub fn provide(&self, model: Arc<FaceModel>, festival: Festival) {
        let mut p = lock(&self.provided);
        p.model = Some(model);
        p.festival = Some(festival);
    }

    /// Hands the element a model and a started speech engine (espeak-ng, say) to speak
    /// with on its next start, instead of starting one: its text, or live what it is told.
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
}
