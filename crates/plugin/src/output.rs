//! The two source pads of miketalk's elements and what feeds them: `video` (I420 with
//! BT.601 colorimetry, or RGB, at the model's size) and `audio` (S16LE mono at the voice's
//! rate). Each pad has a bounded queue and its own task draining it, as a GStreamer
//! source's pads have their own streaming threads: a downstream that holds one stream
//! (an encoder's lookahead, a muxer waiting for the other stream) never stalls the other.
//!
//! Every wait (a task for media, a producer for room) is on a channel, woken at once by
//! the run's two signals: *finish* (the producer stops; the pads push what is queued,
//! then EOS) and *halt* (the pads stop now, as a source's unlock before its pads go
//! inactive). Nothing polls.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crossbeam_channel::{Receiver, Sender};
use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer_audio as gst_audio;
use gstreamer_base as gst_base;
use gstreamer_video as gst_video;

use crate::buffers::VideoOut;
use crate::lock;
use miketalk_core::frame::{Format, Media};
use miketalk_core::render;

pub const MIN_FPS: u32 = 1;
pub const MAX_FPS: u32 = 120;

/// Frames a producer may be ahead of the video pad: enough to absorb the skew between
/// the streams, little enough to keep memory flat (a frame is w×h×3 bytes).
const VIDEO_QUEUE_FRAMES: usize = 8;
/// Seconds of audio a producer may be ahead of the audio pad. One producer renders both
/// streams in time order, so a full audio queue would stop the video too: an encoder that
/// holds seconds of frames before its first output keeps a muxer waiting for video while
/// audio backs up. 30 s of 16 kHz mono is under 1 MB.
const AUDIO_QUEUE_SECONDS: usize = 30;

/// What a producer's own waits need to end when the run finishes.
type Unlock = Box<dyn Fn() + Send + Sync>;

/// A run's two signals. Each is given once, by dropping its sender: every receiver's
/// wait then ends at once, whoever waits and however many.
struct Control {
    /// Set with `finish`, for producers that look at a flag between frames.
    stop: Arc<AtomicBool>,
    finish: Mutex<Option<Sender<()>>>,
    halt: Mutex<Option<Sender<()>>>,
    /// The producer's unlocks (its clock wait, its waits for work), called on `finish`.
    unlocks: Mutex<Vec<Unlock>>,
}

impl Control {
    /// The producer stops; the pads push what is queued, then EOS.
    fn finish(&self) {
        self.stop.store(true, Ordering::SeqCst);
        lock(&self.finish).take();
        for unlock in lock(&self.unlocks).iter() {
            unlock();
        }
    }

    /// Adds `unlock` to what `finish` calls; called at once if the run has finished.
    fn on_finish(&self, unlock: Unlock) {
        let mut unlocks = lock(&self.unlocks);
        if lock(&self.finish).is_none() {
            drop(unlocks);
            unlock();
        } else {
            unlocks.push(unlock);
        }
    }

    /// The pads stop now (and the producer with them).
    fn halt(&self) {
        self.finish();
        lock(&self.halt).take();
    }
}

/// The pad templates: `video` offers I420 first (what encoders want), then RGB.
pub fn templates() -> Vec<gst::PadTemplate> {
    let rates = gst::Fraction::new(MIN_FPS as i32, 1)..=gst::Fraction::new(MAX_FPS as i32, 1);
    let video = gst_video::VideoCapsBuilder::new()
        .format_list([gst_video::VideoFormat::I420, gst_video::VideoFormat::Rgb])
        .framerate_range(rates)
        .build();
    let audio = gst_audio::AudioCapsBuilder::new_interleaved()
        .format(gst_audio::AudioFormat::S16le)
        .channels(1)
        .build();
    [("video", video), ("audio", audio)]
        .into_iter()
        .map(|(name, caps)| {
            gst::PadTemplate::new(
                name,
                gst::PadDirection::Src,
                gst::PadPresence::Always,
                &caps,
            )
            .expect("valid pad template")
        })
        .collect()
}

/// What a producer hands its media to. Dropping it ends both streams (with EOS, unless
/// [`Feed::fail`] was called).
pub struct Feed {
    video: Sender<Media>,
    audio: Sender<Media>,
    stop: Arc<AtomicBool>,
    /// Ends its waits when the run finishes (or halts): it is never sent to.
    finished: Receiver<()>,
    failed: Arc<AtomicBool>,
    control: Arc<Control>,
}

impl Feed {
    /// Queues `item` for its pad, waiting for room, or for the run to finish, whichever
    /// comes first: a stop reaches it even when a pad no longer takes anything. False
    /// once the outputs stop.
    pub fn deliver(&self, item: Media) -> bool {
        if self.stopping() {
            return false;
        }
        let out = match item {
            Media::Video { .. } => &self.video,
            Media::Audio { .. } => &self.audio,
        };
        crossbeam_channel::select! {
            send(out, item) -> sent => sent.is_ok(),
            recv(self.finished) -> _ => false,
        }
    }

    /// Set when the outputs stop, or when downstream asked for the end (EOS): the
    /// producer should finish.
    pub fn stop_flag(&self) -> &AtomicBool {
        &self.stop
    }

    /// The flag itself, for a producer on threads of its own.
    pub fn stop_handle(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Makes the run's finish (a stop, an EOS asked for, both pads' downstream ended)
    /// also call `unlock`: what ends a producer's own waits, as an element's unlock does.
    pub fn on_finish(&self, unlock: impl Fn() + Send + Sync + 'static) {
        self.control.on_finish(Box::new(unlock));
    }

    /// The run failed and said so on the bus: the pads end without EOS, which would claim
    /// a complete stream.
    pub fn fail(&self) {
        self.failed.store(true, Ordering::Relaxed);
    }
}

/// The two pads, their flow results combined, and the running tasks' stop flag.
pub struct Outputs {
    pub video: gst::Pad,
    pub audio: gst::Pad,
    /// One unlinked pad is fine (a pipeline may want the video alone), both unlinked is
    /// an error; one error is an error.
    flow: Arc<Mutex<gst_base::UniqueFlowCombiner>>,
    /// The running tasks' signals; None between runs.
    control: Mutex<Option<Arc<Control>>>,
    /// The latency a live element reports: None when not live.
    latency: Arc<Mutex<Option<gst::ClockTime>>>,
    /// The segment both pads open their stream with: a filter's upstream's, else one
    /// from 0. Read when a pad pushes its first buffer (or EOS), so that a filter's
    /// upstream segment, which comes after the run starts, is the one sent.
    segment: Arc<Mutex<gst::FormattedSegment<gst::ClockTime>>>,
}

/// Who answers seeks and the seeking and latency queries on the pads: the element
/// itself (a source: it cannot seek, and is live or not) or upstream (a filter: its
/// text's source seeks, and its latency is upstream's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Upstream {
    None,
    Text,
}

/// What a pad task owns: its pad's media, and what it needs to timestamp it.
struct Stream {
    pad: gst::Pad,
    media: Receiver<Media>,
    /// The events that open the stream, sent before the first buffer with the segment.
    opening: Vec<gst::Event>,
    /// Whether the opening and the segment went out (then the first buffer is DISCONT).
    opened: bool,
    segment: Arc<Mutex<gst::FormattedSegment<gst::ClockTime>>>,
    video: Option<VideoOut>,
    format: Format,
    failed: Arc<AtomicBool>,
    /// Ends the task's wait for media when the run halts: it is never sent to.
    halted: Receiver<()>,
    /// To finish the run when this pad's task stops for good (an error, both pads'
    /// downstream ended): the producer would otherwise wait for room for ever.
    control: Arc<Control>,
    flow: Arc<Mutex<gst_base::UniqueFlowCombiner>>,
    element: glib::WeakRef<gst::Element>,
    /// Downstream of this pad returned EOS (an `identity eos-after`, a sink that has
    /// enough) and the pad sent its EOS: what comes for it is dropped, so the other pad
    /// still gets its media.
    ended: bool,
}

impl Outputs {
    /// The pads of a new element, made from its class's `video` and `audio` templates
    /// (see [`templates`]), which `template` looks up by name.
    pub fn new(template: impl Fn(&str) -> Option<gst::PadTemplate>, upstream: Upstream) -> Outputs {
        let latency = Arc::new(Mutex::new(None::<gst::ClockTime>));
        let pad = |name: &str| {
            let templ = template(name).expect("the class has its pad templates");
            let latency = Arc::clone(&latency);
            // Fixed caps: a caps query answers with the negotiated caps once they are
            // set, the template before.
            gst::Pad::builder_from_template(&templ)
                .name(name)
                .flags(gst::PadFlags::FIXED_CAPS)
                .event_function(move |pad, parent, event| match event.view() {
                    // A source renders the face in one pass from its start: it cannot go
                    // to another position, so it says so rather than answer a seek it
                    // would ignore (the default answers TRUE). A filter's seek goes to
                    // its text's source, which flushes and starts a new segment.
                    gst::EventView::Seek(_) if upstream == Upstream::None => {
                        gst::debug!(gst::CAT_RUST, obj = pad, "refusing a seek: not seekable");
                        false
                    }
                    _ => gst::Pad::event_default(pad, parent, event),
                })
                .query_function(move |pad, parent, query| match query.view_mut() {
                    // A filter's latency is its upstream's, and what it adds (when it
                    // hears audio: the recognizer's wait for the phones to settle).
                    gst::QueryViewMut::Latency(q) if upstream == Upstream::Text => {
                        let answered = gst::Pad::query_default(pad, parent, q.query_mut());
                        let added = *lock(&latency);
                        if answered && let Some(added) = added {
                            let (live, min, max) = q.result();
                            q.set(live, min + added, max.map(|max| max + added));
                        }
                        answered
                    }
                    // A filter seeks at its upstream.
                    _ if upstream == Upstream::Text => gst::Pad::query_default(pad, parent, query),
                    gst::QueryViewMut::Latency(q) => {
                        match *lock(&latency) {
                            Some(min) => q.set(true, min, Some(min)),
                            None => q.set(false, gst::ClockTime::ZERO, gst::ClockTime::NONE),
                        }
                        true
                    }
                    // Seeks are refused (see the event function): say so before one is tried.
                    gst::QueryViewMut::Seeking(q) => {
                        let none = gst::GenericFormattedValue::none_for_format(q.format());
                        q.set(false, none, none);
                        true
                    }
                    _ => gst::Pad::query_default(pad, parent, query),
                })
                .build()
        };
        let (video, audio) = (pad("video"), pad("audio"));
        let mut flow = gst_base::UniqueFlowCombiner::new();
        flow.add_pad(&video);
        flow.add_pad(&audio);
        Outputs {
            video,
            audio,
            flow: Arc::new(Mutex::new(flow)),
            control: Mutex::new(None),
            latency,
            segment: Arc::new(Mutex::new(gst::FormattedSegment::new())),
        }
    }

    /// The segment the pads open their streams with from now on (a filter's upstream's).
    pub fn set_segment(&self, segment: gst::FormattedSegment<gst::ClockTime>) {
        *lock(&self.segment) = segment;
    }

    /// Upstream flushes: both pads pass the flush on, and their tasks and the producer
    /// stop, what is queued dropped. [`Outputs::flush_stop`] and [`Outputs::resume`]
    /// follow.
    pub fn flush_start(&self) {
        for pad in [&self.video, &self.audio] {
            pad.push_event(gst::event::FlushStart::new());
        }
        self.stop();
    }

    /// Upstream's flush ends: both pads pass it on and push again.
    pub fn flush_stop(&self) {
        for pad in [&self.video, &self.audio] {
            pad.push_event(gst::event::FlushStop::new(true));
        }
    }

    /// Starts both tasks again after a flush, in the same streams (their stream-start and
    /// caps stay; the segment is sent again): the producer's new [`Feed`]. Tasks still
    /// running (a flush-stop without its flush-start) are stopped first: a pad's task, once
    /// made, would keep the old stream.
    pub fn resume(
        &self,
        element: &impl IsA<gst::Element>,
        format: Format,
    ) -> Result<Feed, gst::ErrorMessage> {
        self.stop();
        self.run(element, format, false)
    }

    /// Starts both streams again, with their stream-start, for `format` (a filter's audio
    /// at its upstream's rate), before anything was pushed: the producer's new [`Feed`].
    pub fn renegotiate(
        &self,
        element: &impl IsA<gst::Element>,
        format: Format,
    ) -> Result<Feed, gst::ErrorMessage> {
        self.stop();
        self.run(element, format, true)
    }

    /// Adds both pads to `element` (from `constructed`).
    pub fn add_to(&self, element: &impl IsA<gst::Element>) {
        for pad in [&self.video, &self.audio] {
            element.add_pad(pad).expect("a new element takes its pads");
        }
    }

    /// A source: live with `latency` (what the latency query answers, min and max), or not
    /// (None). A filter: the latency it adds to its upstream's.
    pub fn set_latency(&self, latency: Option<gst::ClockTime>) {
        *lock(&self.latency) = latency;
    }

    /// Negotiates both streams for `format` and starts a task on each pad; the producer
    /// feeds them through the [`Feed`] returned. Call once the pads are active.
    pub fn start(
        &self,
        element: &impl IsA<gst::Element>,
        format: Format,
    ) -> Result<Feed, gst::ErrorMessage> {
        self.run(element, format, true)
    }

    fn run(
        &self,
        element: &impl IsA<gst::Element>,
        format: Format,
        opening_stream: bool,
    ) -> Result<Feed, gst::ErrorMessage> {
        let negotiation = |what: String| gst::error_msg!(gst::CoreError::Negotiation, ("{what}"));
        let video_info = self.negotiate_video(format)?;
        let audio_info =
            gst_audio::AudioInfo::builder(gst_audio::AudioFormat::S16le, format.sample_rate, 1)
                .build()
                .map_err(|e| {
                    negotiation(format!("the voice's rate {} Hz: {e}", format.sample_rate))
                })?;
        let video_caps = video_info
            .to_caps()
            .map_err(|e| negotiation(e.to_string()))?;
        let audio_caps = audio_info
            .to_caps()
            .map_err(|e| negotiation(e.to_string()))?;

        let stop = Arc::new(AtomicBool::new(false));
        let (finish, finished) = crossbeam_channel::bounded::<()>(0);
        let (halt, halted) = crossbeam_channel::bounded::<()>(0);
        let control = Arc::new(Control {
            stop: Arc::clone(&stop),
            finish: Mutex::new(Some(finish)),
            halt: Mutex::new(Some(halt)),
            unlocks: Mutex::new(Vec::new()),
        });
        let failed = Arc::new(AtomicBool::new(false));
        let (video_tx, video_rx) = crossbeam_channel::bounded(VIDEO_QUEUE_FRAMES);
        let audio_items =
            (AUDIO_QUEUE_SECONDS * format.sample_rate as usize).div_ceil(render::AUDIO_CHUNK);
        let (audio_tx, audio_rx) = crossbeam_channel::bounded(audio_items.max(1));
        let group = gst::GroupId::next();
        let element = element.upcast_ref::<gst::Element>();
        let opening = |pad: &gst::Pad, name: &str, caps: gst::Caps| {
            let id = pad.create_stream_id(element, Some(name));
            let mut events = Vec::new();
            if opening_stream {
                events.push(
                    gst::event::StreamStart::builder(&id)
                        .group_id(group)
                        .build(),
                );
            }
            events.push(gst::event::Caps::new(&caps));
            events
        };
        let stream = |pad: &gst::Pad, media, caps, video| Stream {
            pad: pad.clone(),
            media,
            opening: opening(pad, &pad.name(), caps),
            opened: false,
            segment: Arc::clone(&self.segment),
            video,
            format,
            failed: Arc::clone(&failed),
            halted: halted.clone(),
            control: Arc::clone(&control),
            flow: Arc::clone(&self.flow),
            element: element.downgrade(),
            ended: false,
        };
        let video_out = VideoOut::new(video_info, &video_caps)
            .map_err(|e| gst::error_msg!(gst::CoreError::Negotiation, ("video buffers: {e}")))?;
        let streams = [
            stream(&self.video, video_rx, video_caps, Some(video_out)),
            stream(&self.audio, audio_rx, audio_caps, None),
        ];
        lock(&self.flow).reset();
        *lock(&self.control) = Some(Arc::clone(&control));
        for mut stream in streams {
            let pad = stream.pad.clone();
            pad.start_task(move || stream.step()).map_err(|e| {
                gst::error_msg!(gst::CoreError::Thread, ("can't start a pad task: {e}"))
            })?;
        }
        Ok(Feed {
            video: video_tx,
            audio: audio_tx,
            stop,
            finished,
            failed,
            control,
        })
    }

    /// The video format downstream takes: I420 unless it asks for RGB.
    fn negotiate_video(&self, format: Format) -> Result<gst_video::VideoInfo, gst::ErrorMessage> {
        let info = |f: gst_video::VideoFormat| {
            let builder = gst_video::VideoInfo::builder(f, format.width, format.height)
                .fps(gst::Fraction::new(format.fps as i32, 1));
            match f {
                gst_video::VideoFormat::I420 => builder
                    // GStreamer's "bt601": limited range, the BT.601 matrix and transfer,
                    // SMPTE 170M primaries.
                    .colorimetry(&gst_video::VideoColorimetry::new(
                        gst_video::VideoColorRange::Range16_235,
                        gst_video::VideoColorMatrix::Bt601,
                        gst_video::VideoTransferFunction::Bt601,
                        gst_video::VideoColorPrimaries::Smpte170m,
                    ))
                    .chroma_site(gst_video::VideoChromaSite::MPEG2),
                _ => builder,
            }
            .build()
        };
        let made = |r: Result<gst_video::VideoInfo, glib::BoolError>| {
            r.map_err(|e| {
                gst::error_msg!(
                    gst::CoreError::Negotiation,
                    (
                        "the model's frames ({}×{}) make no video: {e}",
                        format.width,
                        format.height
                    )
                )
            })
        };
        let i420 = made(info(gst_video::VideoFormat::I420))?;
        let rgb = made(info(gst_video::VideoFormat::Rgb))?;
        let mut ours = gst::Caps::new_empty();
        for i in [&i420, &rgb] {
            ours.merge(
                i.to_caps()
                    .map_err(|e| gst::error_msg!(gst::CoreError::Negotiation, ("{e}")))?,
            );
        }
        let taken = self.video.peer_query_caps(Some(&ours));
        if taken.is_empty() {
            return Err(gst::error_msg!(
                gst::CoreError::Negotiation,
                (
                    "downstream of the video pad takes neither I420 nor RGB at {}×{}, {} fps",
                    format.width,
                    format.height,
                    format.fps
                )
            ));
        }
        let rgb_first = taken
            .structure(0)
            .and_then(|s| s.get::<&str>("format").ok())
            .is_some_and(|f| f == "RGB");
        Ok(if rgb_first { rgb } else { i420 })
    }

    /// Tells the producer to finish; the pads push what is queued, then EOS.
    pub fn finish(&self) {
        if let Some(control) = lock(&self.control).as_ref() {
            control.finish();
        }
    }

    /// Wakes both tasks from their wait for media and pauses them, and stops the
    /// producer: a source's unlock, called before the pads go inactive, whose
    /// deactivation waits for the tasks to let go of their stream locks.
    pub fn halt(&self) {
        if let Some(control) = lock(&self.control).as_ref() {
            control.halt();
        }
    }

    /// Stops both tasks and joins them: halted first, so neither waits for media, and
    /// best after the pads were deactivated, so a push in progress returns at once.
    pub fn stop(&self) {
        self.halt();
        for pad in [&self.video, &self.audio] {
            let _ = pad.stop_task();
        }
        *lock(&self.control) = None;
    }
}

impl Stream {
    /// One turn of the pad task: the next item pushed, or the end.
    fn step(&mut self) {
        let next = crossbeam_channel::select! {
            recv(self.media) -> item => item.ok(),
            recv(self.halted) -> _ => {
                // Unlocked: the pad is about to flush or go inactive.
                let _ = self.pad.pause_task();
                return;
            }
        };
        if !self.opened {
            for event in self.opening.drain(..) {
                self.pad.push_event(event);
            }
            let segment = lock(&self.segment).clone();
            self.pad.push_event(gst::event::Segment::new(&segment));
        }
        let first = !std::mem::replace(&mut self.opened, true);
        match next {
            Some(_) if self.ended => {}
            Some(item) => {
                let pushed =
                    crate::buffers::buffer(item, self.video.as_mut(), self.format.timebase())
                        .map(|mut b| {
                            if first {
                                b.make_mut().set_flags(gst::BufferFlags::DISCONT);
                            }
                            b
                        })
                        .and_then(|b| self.pad.push(b));
                if pushed == Err(gst::FlowError::Eos) {
                    // As a base source does: EOS returned by downstream ends this pad's
                    // stream with an EOS event, which a downstream that only returns EOS
                    // (identity) would never send.
                    self.ended = true;
                    self.pad.push_event(gst::event::Eos::new());
                }
                let combined = lock(&self.flow).update_pad_flow(&self.pad, pushed);
                match combined {
                    Err(gst::FlowError::Eos) if self.ended => {
                        // Both pads' downstream ended: nothing more is wanted.
                        self.control.finish();
                        let _ = self.pad.pause_task();
                    }
                    Err(err) => self.pause(err),
                    Ok(_) => {}
                }
            }
            None => {
                if !self.failed.load(Ordering::Relaxed) && !self.ended {
                    self.pad.push_event(gst::event::Eos::new());
                }
                let _ = self.pad.pause_task();
            }
        }
    }

    /// Pauses the task after a failed push, as a source does: flushing is a seek or a
    /// stop (silent); EOS from downstream ends the stream; anything else is an error.
    fn pause(&self, err: gst::FlowError) {
        let _ = self.pad.pause_task();
        // This pad takes nothing more: a producer waiting for its room stops.
        self.control.finish();
        match err {
            gst::FlowError::Flushing => {}
            gst::FlowError::Eos => {
                self.pad.push_event(gst::event::Eos::new());
            }
            _ => {
                if let Some(element) = self.element.upgrade() {
                    gst::element_error!(
                        element,
                        gst::StreamError::Failed,
                        ("Internal data stream error."),
                        ["streaming stopped, reason {err:?}"]
                    );
                }
                self.pad.push_event(gst::event::Eos::new());
            }
        }
    }
}
