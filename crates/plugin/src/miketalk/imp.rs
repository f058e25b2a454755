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
use gstreamer_audio as gst_audio;

use crate::live::{Notice, Phase};
use crate::miketalksrc::{MAX_TEXT_BYTES, UNSPEAKABLE};
use crate::output::{self, Feed, Outputs};
use crate::{Coarticulation, Face, FaceSettings, lock, post_notice};
use miketalk_core::festival::{self, Festival};
use miketalk_core::frame::{Format, Media};
use miketalk_core::lipsync::Lipsync;
use miketalk_core::model::FaceModel;
use miketalk_core::recognize::{self, Listener};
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

/// How much audio follows a phone before the recognizer gives it out: at 0.1 s its phones
/// agree with a search over the whole recording's 92 % of the time (tests/recognize.rs).
const HEARING_LOOKAHEAD: std::time::Duration = std::time::Duration::from_millis(100);
/// The longest what is heard waits for its phone to settle before it is drawn as the
/// search has it: a pause is not held back until the speech after it.
const HEARING_MOST: std::time::Duration = std::time::Duration::from_millis(150);
/// What the filter adds to its upstream's latency when it hears audio: the longest the
/// recognizer holds a sample back, and a 50 ms buffer's worth more.
const HEARING_LATENCY: gst::ClockTime =
    gst::ClockTime::from_mseconds(HEARING_MOST.as_millis() as u64 + 50);
/// Utterances cut from what is heard that may wait to be drawn.
const HEARD_AHEAD: usize = 4;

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
    /// The recognizer of speech that comes as audio, once some has: kept across
    /// utterances, so it knows the voice.
    listener: Option<Listener>,
}

/// A piece of text to speak, and the time to speak it from, if it has one.
struct Piece {
    text: Vec<u8>,
    at: Option<gst::ClockTime>,
}

/// Speech that came as audio: mono samples at the stream's rate, and the time of the
/// first, if it has one.
struct Heard {
    samples: Vec<i16>,
    at: Option<gst::ClockTime>,
}

/// A new start: the pads' new feed (after a flush, or for audio's rate), the frame the
/// next utterance may start at (a new segment's start), and the run's format if it changed.
struct Restart {
    feed: Option<Feed>,
    frame: Option<u64>,
    format: Option<Format>,
}

/// What the chain and the events queue for the render thread, in stream order.
enum Item {
    Piece(Piece),
    Heard(Heard),
    Restart(Restart),
}

/// What the render thread is given next.
enum Next {
    Speak(Piece),
    Hear(Heard),
    Restart(Restart),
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
        let bytes = piece.text.len();
        self.queue_item(Item::Piece(piece), bytes)
    }

    /// Queues speech heard, as [`Texts::put`] queues text.
    fn put_heard(&self, heard: Heard) -> Result<gst::FlowSuccess, gst::FlowError> {
        let bytes = heard.samples.len() * 2;
        self.queue_item(Item::Heard(heard), bytes)
    }

    fn queue_item(&self, item: Item, bytes: usize) -> Result<gst::FlowSuccess, gst::FlowError> {
        let mut q = lock(&self.queue);
        loop {
            if q.flushing {
                return Err(gst::FlowError::Flushing);
            }
            if let Some(done) = q.done {
                return Err(done);
            }
            if q.bytes == 0 || q.bytes + bytes <= MAX_QUEUED_BYTES {
                break;
            }
            q = self.changed.wait(q).unwrap_or_else(|e| e.into_inner());
        }
        q.bytes += bytes;
        q.fresh = false;
        q.items.push_back(item);
        drop(q);
        self.changed.notify_all();
        Ok(gst::FlowSuccess::Ok)
    }

    /// Queues a restart (never waits): after what is queued, before what comes next.
    fn restart(&self, restart: Restart) {
        self.update(|q| q.items.push_back(Item::Restart(restart)));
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
                    Item::Heard(heard) => {
                        q.bytes -= heard.samples.len() * 2;
                        Next::Hear(heard)
                    }
                    Item::Restart(restart) => Next::Restart(restart),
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
    /// Whether what comes is audio (its caps said so), not text.
    hearing: bool,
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
            let mut text = gst::Caps::builder("text/x-raw")
                .field("format", "utf8")
                .build();
            text.merge(
                gst_audio::AudioCapsBuilder::new_interleaved()
                    .format(gst_audio::AudioFormat::S16le)
                    .channels(1)
                    .build(),
            );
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
            listener: None,
        };
        lock(&self.pending).clear();
        self.outputs.set_segment(gst::FormattedSegment::new());
        self.outputs.set_latency(None);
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
            hearing: false,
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
        let (texts, hearing) = lock(&self.run)
            .as_ref()
            .map(|r| (Arc::clone(&r.texts), r.hearing))
            .ok_or(gst::FlowError::Flushing)?;
        if hearing {
            return self.chain_audio(&texts, buffer);
        }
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

    /// Speech as audio: its samples queued for the render thread, with the time of the
    /// first.
    fn chain_audio(
        &self,
        texts: &Texts,
        buffer: gst::Buffer,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        let map = buffer.map_readable().map_err(|_| {
            gst::element_imp_error!(
                self,
                gst::StreamError::Decode,
                ("miketalk can't read an audio buffer")
            );
            gst::FlowError::Error
        })?;
        if map.len() % 2 != 0 {
            gst::element_imp_error!(
                self,
                gst::StreamError::Format,
                (
                    "an audio buffer of {} bytes is no whole number of S16LE samples",
                    map.len()
                )
            );
            return Err(gst::FlowError::Error);
        }
        let samples = map
            .chunks_exact(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
        texts.put_heard(Heard {
            samples,
            at: buffer.pts(),
        })
    }

    /// Text, or mono S16LE audio at any rate: the audio pad then carries it at its rate,
    /// which may be set once.
    fn set_caps(&self, caps: &gst::CapsRef) -> bool {
        let Some(s) = caps.structure(0) else {
            return false;
        };
        let mut run = lock(&self.run);
        let Some(run) = run.as_mut() else {
            return false;
        };
        if s.name() == "text/x-raw" {
            return !run.hearing;
        }
        let Ok(info) = gst_audio::AudioInfo::from_caps(caps) else {
            return false;
        };
        let format = Format {
            sample_rate: info.rate(),
            ..run.format
        };
        if run.hearing {
            return format == run.format;
        }
        match self.outputs.renegotiate(&*self.obj(), format) {
            Ok(feed) => {
                run.format = format;
                run.hearing = true;
                self.outputs.set_latency(Some(HEARING_LATENCY));
                let _ = self
                    .obj()
                    .post_message(gst::message::Latency::builder().src(&*self.obj()).build());
                run.texts.restart(Restart {
                    feed: Some(feed),
                    frame: None,
                    format: Some(format),
                });
                true
            }
            Err(e) => {
                self.post_error_message(e);
                false
            }
        }
    }

    fn sink_event(&self, pad: &gst::Pad, event: gst::Event) -> bool {
        gst::log!(CAT, obj = pad, "event {:?}", event.type_());
        match event.view() {
            // The output pads send their own stream-start and caps.
            gst::EventView::Caps(c) => self.set_caps(c.caps()),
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
                    run.texts.restart(Restart {
                        feed: None,
                        frame,
                        format: None,
                    });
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
                    Ok(feed) => run.texts.restart(Restart {
                        feed: Some(feed),
                        frame: None,
                        format: None,
                    }),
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
        let (start, id) = self.begin(state, at, text)?;
        let speech = render::Speech::Text {
            speaker: &mut state.festival,
            text,
        };
        let rendered = draw(
            &state.feed,
            &state.model,
            state.format,
            &state.life,
            state.coarticulation,
            start,
            speech,
        )
        .map_err(|e| {
            gst::element_imp_error!(self, gst::StreamError::Failed, ("{e}"));
            gst::FlowError::Error
        })?;
        self.close(state, start, id, rendered)
    }

    /// Speaks what is heard, from `first` on as it comes, until upstream's EOS, a flush or
    /// the run's stop: the audio as it came, the face moved by the phones recognized in it
    /// as they settle. What ended it (the end, a restart, the stop) is the next for the
    /// render thread; None if downstream ended it.
    fn hear(
        &self,
        state: &mut State,
        first: Heard,
        texts: &Texts,
    ) -> Result<Option<Next>, gst::FlowError> {
        let failed = |e: &dyn std::fmt::Display| {
            gst::element_imp_error!(self, gst::StreamError::Failed, ("{e}"));
            gst::FlowError::Error
        };
        let rate = state.format.sample_rate;
        let mut listener = match state.listener.take() {
            Some(listener) if listener.rate() == rate => listener,
            _ => Listener::new(
                recognize::Stream::start(HEARING_LOOKAHEAD, HEARING_MOST)
                    .map_err(|e| failed(&e))?,
                rate,
            ),
        };
        let (start, id) = self.begin(state, first.at, "")?;
        let (heard, utterances) = crossbeam_channel::bounded(HEARD_AHEAD);
        let (rendered, ended) = std::thread::scope(|scope| {
            let listening = scope.spawn(|| listen(&mut listener, texts, first.samples, heard));
            let rendered = draw(
                &state.feed,
                &state.model,
                state.format,
                &state.life,
                state.coarticulation,
                start,
                render::Speech::Heard(utterances),
            );
            (rendered, listening.join())
        });
        state.listener = Some(listener);
        let ended = match ended {
            Ok(ended) => ended.map_err(|e| failed(&e))?,
            Err(_) => return Err(failed(&"the recognizer's thread panicked")),
        };
        let rendered = rendered.map_err(|e| failed(&e))?;
        match self.close(state, start, id, rendered) {
            Ok(_) => Ok(ended),
            // Cut by a flush: the restart that ended the listening comes next.
            Err(gst::FlowError::Flushing) if matches!(ended, Some(Next::Restart(_))) => Ok(ended),
            Err(e) => Err(e),
        }
    }

    /// Starts an utterance (told as `text`) at `at`, or at the end of what came before,
    /// whichever is later, the face resting in silence in the gap: its first frame and id.
    fn begin(
        &self,
        state: &mut State,
        at: Option<gst::ClockTime>,
        text: &str,
    ) -> Result<(u64, u64), gst::FlowError> {
        let feed = &state.feed;
        let timebase = state.format.timebase();
        let asked = at.map_or(0, |t| timebase.frame_at_or_after(t.nseconds()));
        let start = asked.max(state.next_frame);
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
        post_notice(
            self.obj().upcast_ref(),
            &Notice::Started {
                id,
                text: text.to_owned(),
                at: timebase.frame_start(start),
            },
        );
        Ok((start, id))
    }

    /// Ends utterance `id`, begun at frame `start`, once `rendered`: silence to the end of
    /// its last frame (so the next one's audio follows on), and its notice.
    fn close(
        &self,
        state: &mut State,
        start: u64,
        id: u64,
        rendered: render::Rendered,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        if rendered.cut {
            return Err(gst::FlowError::Flushing);
        }
        let timebase = state.format.timebase();
        let a0 = timebase.frame_first_sample(start);
        let end = start + rendered.frames;
        let (spoken_end, frame_end) = (a0 + rendered.samples, timebase.frame_first_sample(end));
        if frame_end > spoken_end {
            let samples = vec![0i16; (frame_end - spoken_end) as usize];
            if !state.feed.deliver(Media::Audio {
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
                at: timebase.frame_start(end),
            },
        );
        Ok(gst::FlowSuccess::Ok)
    }
}

/// Draws `speech` into `feed` from frame `start` on, with the run's face.
fn draw(
    feed: &Feed,
    model: &FaceModel,
    format: Format,
    life: &miketalk_core::life::Life,
    coarticulation: Coarticulation,
    start: u64,
    speech: render::Speech,
) -> Result<render::Rendered, miketalk_core::tts::Error> {
    let timebase = format.timebase();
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
        ..*life
    };
    render::render(
        speech,
        render::Renderer::new(model, format.fps, life),
        Lipsync::new(format.fps, model.silence()).coarticulated(coarticulation.into()),
        &shifted,
        feed.stop_flag(),
        &|_| {},
    )
}

/// Feeds `listener` what is heard, `first` and then the queue's, handing on the utterances
/// it cuts, until upstream's EOS (the rest handed on), a restart or the run's stop (what is
/// heard dropped), which it returns; None once nothing takes the utterances.
fn listen(
    listener: &mut Listener,
    texts: &Texts,
    first: Vec<i16>,
    heard: crossbeam_channel::Sender<miketalk_core::speech::Utterance>,
) -> Result<Option<Next>, recognize::Error> {
    let mut samples = first;
    loop {
        if let Some(utterance) = listener.hear(&samples)?
            && heard.send(utterance).is_err()
        {
            listener.clear()?;
            return Ok(None);
        }
        samples = match texts.next() {
            Next::Hear(more) => more.samples,
            // Text while audio is what comes: nothing of it is spoken.
            Next::Speak(_) => Vec::new(),
            Next::End => {
                if let Some(utterance) = listener.end()? {
                    let _ = heard.send(utterance);
                }
                return Ok(Some(Next::End));
            }
            next @ (Next::Restart(_) | Next::Stop) => {
                listener.clear()?;
                return Ok(Some(next));
            }
        };
    }
}

/// The render thread of one run: speaks each piece of text the chain queues, in turn,
/// until upstream's EOS (then the pads push what is queued and their EOS), an error
/// (posted, and the pads end without EOS) or the run's stop.
fn render_run(element: glib::WeakRef<super::Miketalk>, mut state: State, texts: Arc<Texts>) {
    let ended = loop {
        let mut next = texts.next();
        if let Next::Hear(heard) = next {
            let Some(element) = element.upgrade() else {
                return;
            };
            match element.imp().hear(&mut state, heard, &texts) {
                Ok(Some(ended)) => next = ended,
                // Downstream took nothing more (EOS or an error there, which the pad
                // posted).
                Ok(None) | Err(gst::FlowError::Flushing) => break Err(gst::FlowError::Eos),
                Err(e) => {
                    state.feed.fail();
                    break Err(e);
                }
            }
        }
        let piece = match next {
            Next::Speak(piece) => piece,
            Next::Restart(restart) => {
                if let Some(feed) = restart.feed {
                    state.feed = feed;
                }
                if let Some(frame) = restart.frame {
                    state.next_frame = frame;
                }
                if let Some(format) = restart.format {
                    state.format = format;
                }
                continue;
            }
            Next::Hear(_) => unreachable!("heard above"),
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
