//! The run, from READY→PAUSED to PAUSED→READY: the producer feeding the two pads (see
//! `plugin::output`), one text rendered to the end (not live) or the live face taking
//! texts as they come, and the texts said to it.

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

use super::imp::MiketalkSrc;
use super::preparation::{Prepared, Voice};
use super::settings::{CAT, MAX_TEXT_BYTES, UNSPEAKABLE};
use crate::live::Clock;
use crate::live::{self, Notice, Phase, Refusal, Shared};
use crate::output::Feed;
use crate::{lock, post_notice};
use miketalk_core::lipsync::Lipsync;
use miketalk_core::render;

/// The producer of one run, from READY→PAUSED to PAUSED→READY.
pub(super) enum State {
    /// One text, rendered to the end by this thread.
    Once(JoinHandle<()>),
    /// The live face, taking texts from its state.
    Live {
        engine: live::Engine,
        shared: Arc<Shared>,
        /// The stream's clock wait, which the state changes start and unschedule.
        clock: Clock,
    },
}

impl MiketalkSrc {
    /// The live stream's clock wait, while it runs: told when the element plays and
    /// stops playing.
    pub(super) fn live_clock(&self) -> Option<Clock> {
        match lock(&self.state).as_ref() {
            Some(State::Live { clock, .. }) => Some(clock.clone()),
            _ => None,
        }
    }

    /// The live face's state, while it runs.
    pub(super) fn live_shared(&self) -> Option<Arc<Shared>> {
        match lock(&self.state).as_ref() {
            Some(State::Live { shared, .. }) => Some(Arc::clone(shared)),
            _ => None,
        }
    }

    pub(super) fn say(&self, text: &str) -> u64 {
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

    pub(super) fn say_with(&self, shared: &Shared, text: &str) -> u64 {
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

    pub(super) fn interrupt(&self) {
        if let Some(shared) = self.live_shared() {
            shared.interrupt();
        }
    }

    /// Negotiates the pads, starts their tasks and the producer.
    pub(super) fn start(&self, p: Prepared) -> Result<(), gst::ErrorMessage> {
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
            let clock = Clock::of(obj.upcast_ref());
            {
                // The run's finish (an EOS asked for, a stop, downstream gone) ends the
                // stream's clock wait and the speaker's wait for a text.
                let (clock, shared) = (clock.clone(), Arc::clone(&shared));
                feed.on_finish(move || live::wake(&clock, &shared));
            }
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
                (pace, clock.clone()),
                out,
            )
            .map_err(thread)?;
            State::Live {
                engine,
                shared,
                clock,
            }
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
    pub(super) fn stop(&self) {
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

    pub(super) fn post_notice(&self, notice: &Notice) {
        post_notice(self.obj().upcast_ref(), notice);
    }

    pub(super) fn post_progress(&self, done: usize, total: usize) {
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
                let at = p.format.timebase().frame_start(r.frames);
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
