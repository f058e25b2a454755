//! The run, from READY→PAUSED to PAUSED→READY: the producer feeding the two pads (see
//! `plugin::output`), one text rendered to the end (not live) or the live face taking
//! texts as they come, and the texts said to it.

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

use super::preparation::{Prepared, Provided, Voice};
use super::settings::{CAT, MAX_TEXT_BYTES, Settings, UNSPEAKABLE};
use crate::live::Clock;
use crate::live::{self, Notice, Phase, Refusal, Shared};
use crate::output::{Feed, Outputs};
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

impl State {
    /// The live stream's clock wait, if the face is live: told when the element plays and
    /// stops playing.
    pub(super) fn live_clock(&self) -> Option<Clock> {
        match self {
            State::Live { clock, .. } => Some(clock.clone()),
            State::Once(_) => None,
        }
    }

    /// The live face's state, if the face is live.
    pub(super) fn live_shared(&self) -> Option<Arc<Shared>> {
        match self {
            State::Live { shared, .. } => Some(Arc::clone(shared)),
            State::Once(_) => None,
        }
    }
}

/// Says `text` with the live face's `shared` state, if it runs; warns from `element` if
/// not, and returns 0.
pub(super) fn say(element: &super::MiketalkSrc, shared: Option<Arc<Shared>>, text: &str) -> u64 {
    match shared {
        Some(shared) => say_with(element, &shared, text),
        None => {
            gst::element_warning!(
                element,
                gst::ResourceError::Settings,
                ("say works while a live miketalksrc plays (is-live=true): set text instead")
            );
            0
        }
    }
}

/// Queues `text` for the live face of `shared`: its utterance id, or 0 with a warning
/// from `element` saying why it was refused.
pub(super) fn say_with(element: &super::MiketalkSrc, shared: &Shared, text: &str) -> u64 {
    let refused = |why: &str| {
        gst::element_warning!(element, gst::ResourceError::Settings, ("{why}"));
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

/// Negotiates `element`'s pads (its `outputs`), starts their tasks and the producer, with
/// the element's `settings` and what a program has `provided`: the run's state.
pub(super) fn start(
    element: &super::MiketalkSrc,
    outputs: &Outputs,
    settings: &Settings,
    provided: &Mutex<Provided>,
    p: Prepared,
) -> Result<State, gst::ErrorMessage> {
    let latency = settings
        .is_live
        .then(|| gst::ClockTime::from_mseconds(u64::from(settings.latency_ms)));
    outputs.set_latency(latency);
    let feed = outputs.start(element, p.format)?;
    let thread =
        |e: std::io::Error| gst::error_msg!(gst::CoreError::Thread, ("can't start a thread: {e}"));
    let state = if settings.is_live {
        let shared = lock(provided)
            .shared
            .clone()
            .unwrap_or_else(|| Arc::new(Shared::new(settings.queue as usize)));
        if let Some(text) = &p.text {
            say_with(element, &shared, text);
        }
        let pace = live::Pace {
            fps: p.format.fps,
            sample_rate: p.format.sample_rate,
            coarticulation: settings.face.coarticulation.into(),
            life: p.life,
        };
        let weak = element.downgrade();
        let notice = move |n: Notice| {
            if let Some(element) = weak.upgrade() {
                post_notice(element.upcast_ref(), &n);
            }
        };
        let clock = Clock::of(element.upcast_ref());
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
        let speaker: Box<dyn miketalk_core::tts::Speaker> = match p.voice {
            Voice::Festival(festival) => Box::new(festival),
            Voice::Engine(speaker) => speaker,
            Voice::Recording(_) => {
                return Err(gst::error_msg!(
                    gst::ResourceError::Settings,
                    ("a live face speaks texts, not a recording")
                ));
            }
        };
        let engine = live::Engine::start(
            speaker,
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
        let weak = element.downgrade();
        let handle = std::thread::Builder::new()
            .name("miketalksrc-render".into())
            .spawn(move || render_once(weak, p, feed))
            .map_err(thread)?;
        State::Once(handle)
    };
    Ok(state)
}

/// Stops `element`'s run: the producer in `state` and both pad tasks of its `outputs`,
/// joined.
pub(super) fn stop(element: &super::MiketalkSrc, outputs: &Outputs, state: &Mutex<Option<State>>) {
    outputs.stop();
    match lock(state).take() {
        Some(State::Once(handle)) => {
            let joined = handle.join();
            if joined.is_err() {
                gst::error!(CAT, obj = element, "the render thread panicked");
            }
        }
        Some(State::Live { engine, .. }) => engine.stop(),
        None => {}
    }
}

/// Posts the progress of a text's render from `element`: `done` of its `total` bytes.
fn post_progress(element: &gst::Element, done: usize, total: usize) {
    let structure = gst::Structure::builder("miketalk-progress")
        .field("done", done as u64)
        .field("total", total as u64)
        .build();
    let _ = element.post_message(
        gst::message::Element::builder(structure)
            .src(element)
            .build(),
    );
}

/// Renders the one text into `feed`, telling the bus its start, progress and end; a
/// failure is posted as an error, and the pads end without EOS.
fn render_once(element: glib::WeakRef<super::MiketalkSrc>, mut p: Prepared, feed: Feed) {
    let text = p.text.take().unwrap_or_default();
    let with = |f: &dyn Fn(&super::MiketalkSrc)| {
        if let Some(element) = element.upgrade() {
            f(&element);
        }
    };
    with(&|element| {
        post_notice(
            element.upcast_ref(),
            &Notice::Started {
                id: 1,
                text: text.clone(),
                at: Duration::ZERO,
            },
        )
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
        &|done| with(&|element| post_progress(element.upcast_ref(), done, total)),
    );
    let problem = match result {
        Err(e) => Some((gst::StreamError::Failed, e.to_string())),
        // Festival may find no word in what looked speakable: no frames make no video.
        Ok(r) if r.frames == 0 && !r.cut => {
            Some((gst::StreamError::Format, UNSPEAKABLE.to_owned()))
        }
        Ok(r) => {
            with(&|element| {
                gst::debug!(
                    CAT,
                    obj = element,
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
                post_notice(element.upcast_ref(), &Notice::Ended { id: 1, outcome, at });
            });
            None
        }
    };
    if let Some((kind, message)) = problem {
        feed.fail();
        with(&|element| gst::element_error!(element, kind, ("{message}")));
    }
    // The queues close here, after a failure is marked: the pads see the end after it.
    drop(feed);
}
