//! The workings of the `miketalk` filter: its settings, the set-up on READY→PAUSED (the
//! model, Festival, the two output pads), the chain function that queues each piece of
//! text as it arrives, and the run's render thread that speaks them into the output
//! pads' queues.
//!
//! Text with a PTS is a unit of its own, spoken from that time (or from the end of what
//! came before, if that is later), the face resting in the gap. Text without one (a file
//! read in blocks) is gathered and spoken sentence by sentence; what is left at EOS is
//! spoken then.
//!
//! The speaking is on a thread of the element's, not upstream's streaming thread: a chain
//! that rendered would hold upstream's stream lock for as long as the speech takes (for
//! ever while the sinks preroll), and an EOS the application sends the pipeline (which
//! goes to the upstream source, and takes that lock) would block with it.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, LazyLock, Mutex};
use std::thread::JoinHandle;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

use crate::live::{Notice, Phase};
use crate::miketalksrc::{MAX_TEXT_BYTES, UNSPEAKABLE};
use crate::output::{self, Feed, Outputs};
use crate::{Coarticulation, Face, FaceSettings, lock, post_notice};
use miketalk_core::festival::{self, Festival};
use miketalk_core::frame::{Format, Media};
use miketalk_core::lipsync::Lipsync;
use miketalk_core::model::FaceModel;
use miketalk_core::render;

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "miketalk",
        gst::DebugColorFlags::empty(),
        Some("miketalk text to talking face"),
    )
});

/// Text the most the chain may queue ahead of the speaking before it waits: a chain never
/// waits for the speech itself, only for room, so a file is read while it is spoken. A few
/// of filesrc's blocks: an EOS from the application waits behind no more than this (a
/// megabyte would be hours of speech).
const MAX_QUEUED_BYTES: usize = 64 * 1024;

/// What the render thread owns for one run, from READY→PAUSED to PAUSED→READY.
struct State {
    model: Arc<FaceModel>,
    festival: Festival,
    format: Format,
    coarticulation: Coarticulation,
    /// Blinks and head motion, on one schedule across the utterances.
    life: miketalk_core::life::Life,
    /// Dropped when the output ends: the pads push what is queued, then EOS.
    feed: Feed,
    /// The frame the next utterance may start at: the end of what was spoken.
    next_frame: u64,
    utterances: u64,
}

/// A piece of text to speak, and the time to speak it from, if it has one.
struct Piece {
    text: Vec<u8>,
    at: Option<gst::ClockTime>,
}

/// What the chain and the events queue for the render thread, in stream order.
enum Item {
    Piece(Piece),
    /// A new start: the pads' new feed after a flush, and the frame the next utterance
    /// may start at (a new segment's start).
    Restart {
        feed: Option<Feed>,
        frame: Option<u64>,
    },
}

/// What the render thread is given next.
enum Next {
    Speak(Piece),
    Restart {
        feed: Option<Feed>,
        frame: Option<u64>,
    },
    /// Upstream's EOS, after everything before it.
    End,
    /// The run stops: quit now.
    Stop,
}

/// The text between upstream's streaming thread (the chain, the EOS) and the render
/// thread, and the state of both.
#[derive(Default)]
struct Queue {
    items: VecDeque<Item>,
    /// The bytes of text in `items`.
    bytes: usize,
    /// How many flushes have started: the render thread tells a speech cut by a flush,
    /// after which it goes on, from one cut because downstream ended.
    flushes: u64,
    /// No text since the run started or a flush ended: a segment now says where the
    /// next speech starts.
    fresh: bool,
    /// Upstream's EOS came: what is queued is the last.
    ended: bool,
    /// From flush-start to flush-stop, or once the run stops: the chain returns Flushing.
    flushing: bool,
    /// The run stops (PAUSED→READY): the render thread quits.
    stopping: bool,
    /// The render thread takes nothing more, and what the chain returns from now on:
    /// EOS (the output ended) or an error (posted).
    done: Option<gst::FlowError>,
}

/// The [`Queue`] and the condition both sides wait on: every change wakes them all.
#[derive(Default)]
struct Texts {
    queue: Mutex<Queue>,
    changed: Condvar,
}

impl Texts {
    fn update(&self, f: impl FnOnce(&mut Queue)) {
        f(&mut lock(&self.queue));
        self.changed.notify_all();
    }

    /// Queues `piece`, waiting for room (but not for the speech): Flushing if a flush or
    /// a stop came meanwhile, EOS or an error once the render thread is done.
    fn put(&self, piece: Piece) -> Result<gst::FlowSuccess, gst::FlowError> {
        let mut q = lock(&self.queue);
        loop {
            if q.flushing {
                return Err(gst::FlowError::Flushing);
            }
            if let Some(done) = q.done {
                return Err(done);
            }
            if q.bytes == 0 || q.bytes + piece.text.len() <= MAX_QUEUED_BYTES {
                break;
            }
            q = self.changed.wait(q).unwrap_or_else(|e| e.into_inner());
        }
        q.bytes += piece.text.len();
        q.fresh = false;
        q.items.push_back(Item::Piece(piece));
        drop(q);
        self.changed.notify_all();
        Ok(gst::FlowSuccess::Ok)
    }

    /// Queues a restart (never waits): after what is queued, before what comes next.
    fn restart(&self, feed: Option<Feed>, frame: Option<u64>) {
        self.update(|q| q.items.push_back(Item::Restart { feed, frame }));
    }

    /// Whether no text came since the run started or the last flush ended.
    fn fresh(&self) -> bool {
        lock(&self.queue).fresh
    }

    fn flushes(&self) -> u64 {
        lock(&self.queue).flushes
    }

    /// Upstream's EOS, after `last` (the text left without a sentence end): never waits,
    /// so an EOS never blocks upstream's streaming thread.
    fn end(&self, last: Option<Piece>) {
        self.update(|q| {
            if let Some(piece) = last {
                q.bytes += piece.text.len();
                q.items.push_back(Item::Piece(piece));
            }
            q.ended = true;
        });
    }

    /// The render thread's wait for its next piece, the end, or a stop.
    fn next(&self) -> Next {
        let mut q = lock(&self.queue);
        loop {
            if q.stopping {
                return Next::Stop;
            }
            if let Some(item) = q.items.pop_front() {
                let next = match item {
                    Item::Piece(piece) => {
                        q.bytes -= piece.text.len();
                        Next::Speak(piece)
                    }
                    Item::Restart { feed, frame } => Next::Restart { feed, frame },
                };
                drop(q);
                self.changed.notify_all();
                return next;
            }
            if q.ended {
                return Next::End;
            }
            q = self.changed.wait(q).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// The render thread is done, for `why`: what is queued is dropped.
    fn done(&self, why: gst::FlowError) {
        self.update(|q| {
            q.done.get_or_insert(why);
            q.items.clear();
            q.bytes = 0;
        });
    }

    /// A flush starts (what is queued is dropped, and the speech in progress is cut by
    /// the pads' stop) or stops (text is taken again, spoken where the next segment
    /// says).
    fn flush(&self, starting: bool) {
        self.update(|q| {
            q.flushing = starting;
            if starting {
                q.flushes += 1;
                q.items.clear();
                q.bytes = 0;
            } else {
                q.fresh = true;
            }
        });
    }

    /// The unlock of PAUSED→READY: the chain and the render thread stop waiting and quit.
    fn stop(&self) {
        self.update(|q| {
            q.stopping = true;
            q.flushing = true;
        });
    }
}

/// One run: its text queue, its render thread, and the format of its output.
struct Run {
    texts: Arc<Texts>,
    render: JoinHandle<()>,
    format: Format,
}

pub struct Miketalk {
    sink: gst::Pad,
    outputs: Outputs,
    settings: Mutex<FaceSettings>,
    /// Text without timestamps, waiting for the end of its sentence (upstream's
    /// streaming thread's).
    pending: Mutex<Vec<u8>>,
    run: Mutex<Option<Run>>,
}

#[glib::object_subclass]
impl ObjectSubclass for Miketalk {
    const NAME: &'static str = "GstMiketalk";
    type Type = super::Miketalk;
    type ParentType = gst::Element;

    fn with_class(klass: &Self::Class) -> Self {
        let templ = klass
            .pad_template("sink")
            .expect("the class has its sink template");
        let sink = gst::Pad::builder_from_template(&templ)
            .chain_function(|pad, parent, buffer| {
                Miketalk::catch_panic_pad_function(
                    parent,
                    || Err(gst::FlowError::Error),
                    |imp| imp.chain(pad, buffer),
                )
            })
            .event_function(|pad, parent, event| {
                Miketalk::catch_panic_pad_function(
                    parent,
                    || false,
                    |imp| imp.sink_event(pad, event),
                )
            })
            .build();
        Miketalk {
            sink,
            outputs: Outputs::new(|name| klass.pad_template(name), output::Upstream::Text),
            settings: Mutex::new(FaceSettings::default()),
            pending: Mutex::new(Vec::new()),
            run: Mutex::new(None),
        }
    }
}

impl ObjectImpl for Miketalk {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(FaceSettings::properties);
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let known = lock(&self.settings).set(pspec.name(), value);
        assert!(known, "property {}", pspec.name());
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        lock(&self.settings)
            .get(pspec.name())
            .unwrap_or_else(|| unimplemented!("property {}", pspec.name()))
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        obj.add_pad(&self.sink)
            .expect("a new element takes its sink pad");
        self.outputs.add_to(&*obj);
    }
}

impl GstObjectImpl for Miketalk {}

impl ElementImpl for Miketalk {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "MikeTalk text to talking face",
                "Filter/Converter/Audio/Video",
                "Speaks the UTF-8 text it receives with Festival and shows a face saying it, \
                 morphed between viseme images: raw video (I420 or RGB) on the video pad, \
                 S16LE mono audio on the audio pad, from each text buffer's PTS",
                "miketalk",
            )
        });
        Some(&*METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let text = gst::Caps::builder("text/x-raw")
                .field("format", "utf8")
                .build();
            let mut templates = vec![
                gst::PadTemplate::new(
                    "sink",
                    gst::PadDirection::Sink,
                    gst::PadPresence::Always,
                    &text,
                )
                .expect("valid pad template"),
            ];
            templates.extend(output::templates());
            templates
        });
        TEMPLATES.as_ref()
    }

    fn change_state(
        &self,
        transition: gst::StateChange,
    ) -> Result<gst::StateChangeSuccess, gst::StateChangeError> {
        gst::debug!(CAT, imp = self, "changing state: {transition:?}");
        let face = match transition {
            gst::StateChange::ReadyToPaused => {
                let s = lock(&self.settings).clone();
                match Face::prepare(s.model.as_deref(), &s.voice, s.fps, None) {
                    Ok(face) => Some(face),
                    Err(e) => {
                        self.post_error_message(e);
                        return Err(gst::StateChangeError);
                    }
                }
            }
            _ => None,
        };
        if transition == gst::StateChange::PausedToReady {
            // Unlock first: the chain and the render thread stop waiting, and the pad
            // tasks let go of their stream locks, which deactivating the pads waits for.
            if let Some(run) = lock(&self.run).as_ref() {
                run.texts.stop();
            }
            self.outputs.halt();
        }
        let success = self.parent_change_state(transition)?;
        match transition {
            gst::StateChange::ReadyToPaused => {
                let face = face.expect("prepared above");
                if let Err(e) = self.start(face) {
                    self.post_error_message(e);
                    self.stop();
                    // Back to READY as if the change had not begun: inactive pads.
                    for pad in [&self.sink, &self.outputs.video, &self.outputs.audio] {
                        let _ = pad.set_active(false);
                    }
                    return Err(gst::StateChangeError);
                }
            }
            gst::StateChange::PausedToReady => self.stop(),
            _ => {}
        }
        Ok(success)
    }
}

impl Miketalk {
    /// Starts the run: both pads' tasks and the render thread.
    fn start(&self, face: Face) -> Result<(), gst::ErrorMessage> {
        let feed = self.outputs.start(&*self.obj(), face.format)?;
        // One lock of the settings: a guard in the literal would live to its end, and a
        // second one would wait on it for ever.
        let (coarticulation, life) = {
            let settings = lock(&self.settings);
            (settings.coarticulation, settings.life(0))
        };
        let state = State {
            model: face.model,
            festival: face.festival,
            format: face.format,
            coarticulation,
            life,
            feed,
            next_frame: 0,
            utterances: 0,
        };
        lock(&self.pending).clear();
        self.outputs.set_segment(gst::FormattedSegment::new());
        let format = state.format;
        let texts = Arc::new(Texts::default());
        texts.update(|q| q.fresh = true);
        let weak = self.obj().downgrade();
        let render = std::thread::Builder::new()
            .name("miketalk-render".into())
            .spawn({
                let texts = Arc::clone(&texts);
                move || render_run(weak, state, texts)
            })
            .map_err(|e| {
                gst::error_msg!(
                    gst::CoreError::Thread,
                    ("miketalk can't start its render thread: {e}")
                )
            })?;
        *lock(&self.run) = Some(Run {
            texts,
            render,
            format,
        });
        Ok(())
    }

    /// Stops the run: the render thread and both pad tasks, woken and joined.
    fn stop(&self) {
        let run = lock(&self.run).take();
        if let Some(run) = &run {
            run.texts.stop();
        }
        self.outputs.stop();
        if let Some(run) = run
            && run.render.join().is_err()
        {
            gst::error!(CAT, imp = self, "the render thread panicked");
        }
        lock(&self.pending).clear();
    }

    /// The run's text queue, if it runs.
    fn texts(&self) -> Option<Arc<Texts>> {
        lock(&self.run).as_ref().map(|r| Arc::clone(&r.texts))
    }

    fn chain(
        &self,
        _pad: &gst::Pad,
        buffer: gst::Buffer,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        let texts = self.texts().ok_or(gst::FlowError::Flushing)?;
        let map = buffer.map_readable().map_err(|_| {
            gst::element_imp_error!(
                self,
                gst::StreamError::Decode,
                ("miketalk can't read a text buffer")
            );
            gst::FlowError::Error
        })?;
        let piece = {
            let mut pending = lock(&self.pending);
            if pending.len() + map.len() > MAX_TEXT_BYTES {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Format,
                    ("more than 1 MiB of text came without a sentence end: split it into sentences")
                );
                return Err(gst::FlowError::Error);
            }
            pending.extend_from_slice(&map);
            match buffer.pts() {
                // A unit of its own, at its time.
                Some(pts) => Piece {
                    text: std::mem::take(&mut *pending),
                    at: Some(pts),
                },
                // Whole sentences, up to the last sentence end seen.
                None => match last_sentence_end(&pending) {
                    Some(end) => {
                        let rest = pending.split_off(end);
                        Piece {
                            text: std::mem::replace(&mut *pending, rest),
                            at: None,
                        }
                    }
                    None => return Ok(gst::FlowSuccess::Ok),
                },
            }
        };
        drop(map);
        texts.put(piece)
    }

    fn sink_event(&self, pad: &gst::Pad, event: gst::Event) -> bool {
        gst::log!(CAT, obj = pad, "event {:?}", event.type_());
        match event.view() {
            // The output pads send their own stream-start and caps.
            gst::EventView::Caps(c) => c
                .caps()
                .structure(0)
                .is_some_and(|s| s.name() == "text/x-raw"),
            // The pads' streams keep upstream's TIME segment: a text's PTS is its
            // frames'. Text in another (a file's bytes) has no times: the pads' segment
            // starts at 0.
            gst::EventView::Segment(e) => {
                let Ok(segment) = e.segment().clone().downcast::<gst::ClockTime>() else {
                    return true;
                };
                self.outputs.set_segment(segment.clone());
                if let Some(run) = lock(&self.run).as_ref()
                    && run.texts.fresh()
                {
                    let timebase = run.format.timebase();
                    let frame = segment
                        .start()
                        .map(|t| timebase.frame_at_or_after(t.nseconds()));
                    run.texts.restart(None, frame);
                }
                true
            }
            gst::EventView::Eos(_) => {
                // The render thread speaks what is left, then the pads push their EOS.
                let text = std::mem::take(&mut *lock(&self.pending));
                if let Some(texts) = self.texts() {
                    texts.end((!text.is_empty()).then_some(Piece { text, at: None }));
                }
                true
            }
            // A flush (a seek upstream): downstream flushes too, what was queued is
            // dropped and the speech in progress cut; then the pads start again, in the
            // segment that follows.
            gst::EventView::FlushStart(_) => {
                if let Some(texts) = self.texts() {
                    texts.flush(true);
                }
                self.outputs.flush_start();
                true
            }
            gst::EventView::FlushStop(_) => {
                lock(&self.pending).clear();
                self.outputs.flush_stop();
                let run = lock(&self.run);
                let Some(run) = run.as_ref() else {
                    return true;
                };
                match self.outputs.resume(&*self.obj(), run.format) {
                    Ok(feed) => run.texts.restart(Some(feed), None),
                    Err(e) => {
                        self.post_error_message(e);
                        return false;
                    }
                }
                run.texts.flush(false);
                true
            }
            // Upstream's stream-start, tags and other sticky events stay here (the pads'
            // streams are their own); the rest goes on.
            _ if event.is_sticky() || event.type_() == gst::EventType::Gap => true,
            _ => gst::Pad::event_default(pad, Some(&*self.obj()), event),
        }
    }

    /// Speaks `text` (if it has something to say) from `at`, or from the end of what came
    /// before, whichever is later; the face rests in the gap.
    fn speak(
        &self,
        state: &mut State,
        text: &[u8],
        at: Option<gst::ClockTime>,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        let Ok(text) = std::str::from_utf8(text) else {
            gst::element_imp_error!(self, gst::StreamError::Decode, ("the text is not UTF-8"));
            return Err(gst::FlowError::Error);
        };
        if !festival::scheme::is_speakable(text) {
            return Ok(gst::FlowSuccess::Ok);
        }
        let feed = &state.feed;
        let timebase = state.format.timebase();
        let asked = at.map_or(0, |t| timebase.frame_at_or_after(t.nseconds()));
        let start = asked.max(state.next_frame);
        // The gap: the face at rest, in silence.
        let rest = state.model.visemes[state.model.silence()].image.as_raw();
        for k in state.next_frame..start {
            let audio = timebase.frame_samples(k);
            let samples = vec![0i16; (audio.end - audio.start) as usize];
            let silence = Media::Audio {
                offset: audio.start,
                samples,
            };
            if !feed.deliver(silence)
                || !feed.deliver(Media::Video {
                    index: k,
                    rgb: rest.clone().into(),
                    head: None,
                })
            {
                return Err(gst::FlowError::Flushing);
            }
        }
        state.utterances += 1;
        let id = state.utterances;
        let seconds = |frame: u64| timebase.frame_start(frame);
        post_notice(
            self.obj().upcast_ref(),
            &Notice::Started {
                id,
                text: text.to_owned(),
                at: seconds(start),
            },
        );
        let a0 = timebase.frame_first_sample(start);
        let shifted = |item: Media| {
            feed.deliver(match item {
                Media::Video { index, rgb, head } => Media::Video {
                    index: index + start,
                    rgb,
                    head,
                },
                Media::Audio { offset, samples } => Media::Audio {
                    offset: offset + a0,
                    samples,
                },
            })
        };
        let life = miketalk_core::life::Life {
            first_frame: start,
            ..state.life
        };
        let rendered = render::render(
            render::Speech::Text {
                speaker: &mut state.festival,
                text,
            },
            render::Renderer::new(&state.model, state.format.fps, life),
            Lipsync::new(state.format.fps, state.model.silence())
                .coarticulated(state.coarticulation.into()),
            &shifted,
            feed.stop_flag(),
            &|_| {},
        )
        .map_err(|e| {
            gst::element_imp_error!(self, gst::StreamError::Failed, ("{e}"));
            gst::FlowError::Error
        })?;
        if rendered.cut {
            return Err(gst::FlowError::Flushing);
        }
        let end = start + rendered.frames;
        // Silence to the end of the last frame, so the next utterance's audio follows on.
        let (spoken_end, frame_end) = (a0 + rendered.samples, timebase.frame_first_sample(end));
        if frame_end > spoken_end {
            let samples = vec![0i16; (frame_end - spoken_end) as usize];
            if !feed.deliver(Media::Audio {
                offset: spoken_end,
                samples,
            }) {
                return Err(gst::FlowError::Flushing);
            }
        }
        state.next_frame = end;
        post_notice(
            self.obj().upcast_ref(),
            &Notice::Ended {
                id,
                outcome: Phase::Done,
                at: seconds(end),
            },
        );
        Ok(gst::FlowSuccess::Ok)
    }
}

/// The render thread of one run: speaks each piece of text the chain queues, in turn,
/// until upstream's EOS (then the pads push what is queued and their EOS), an error
/// (posted, and the pads end without EOS) or the run's stop.
fn render_run(element: glib::WeakRef<super::Miketalk>, mut state: State, texts: Arc<Texts>) {
    let ended = loop {
        let piece = match texts.next() {
            Next::Speak(piece) => piece,
            Next::Restart { feed, frame } => {
                if let Some(feed) = feed {
                    state.feed = feed;
                }
                if let Some(frame) = frame {
                    state.next_frame = frame;
                }
                continue;
            }
            Next::End => break Ok(()),
            Next::Stop => return,
        };
        // The element is held only while it speaks, never while the thread waits.
        let Some(element) = element.upgrade() else {
            return;
        };
        let flushes = texts.flushes();
        match element.imp().speak(&mut state, &piece.text, piece.at) {
            Ok(_) => {}
            // Cut by a flush: the restart after it comes next.
            Err(gst::FlowError::Flushing) if texts.flushes() != flushes => {}
            // A stop, or both pads' downstream took nothing more (EOS or an error there,
            // which the pad posted): the speech was cut.
            Err(gst::FlowError::Flushing) => break Err(gst::FlowError::Eos),
            Err(e) => {
                state.feed.fail();
                break Err(e);
            }
        }
    };
    if ended.is_ok()
        && state.utterances == 0
        && let Some(element) = element.upgrade()
    {
        gst::element_error!(
            element,
            gst::StreamError::Format,
            ("the text stream ended without anything to speak: {UNSPEAKABLE}")
        );
        state.feed.fail();
    }
    // The queues close here, after a failure is marked: the pads see the end after it.
    drop(state);
    texts.done(ended.err().unwrap_or(gst::FlowError::Eos));
}

/// Where the text up to its last complete sentence ends: after a `.`, `!`, `?` or `;`
/// followed by white space, or after a line break.
fn last_sentence_end(text: &[u8]) -> Option<usize> {
    (1..text.len()).rev().find(|&i| {
        let (before, now) = (text[i - 1], text[i]);
        (b".!?;".contains(&before) && now.is_ascii_whitespace()) || before == b'\n'
    })
}

#[cfg(test)]
mod tests {
    use super::last_sentence_end;

    #[test]
    fn text_is_cut_after_its_last_complete_sentence() {
        assert_eq!(last_sentence_end(b"One. Two"), Some(4));
        assert_eq!(last_sentence_end(b"One. Two! Thr"), Some(9));
        assert_eq!(last_sentence_end(b"line\nnext"), Some(5));
        assert_eq!(last_sentence_end(b"No end yet"), None);
        assert_eq!(last_sentence_end(b"3.14 is pi"), None);
    }
}
