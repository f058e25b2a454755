//! The stream's one encoding handed to its WebRTC peers: each buffer the sink's appsinks
//! take, stamped with its running time, goes to every session's appsrc of its kind (a
//! reference, not a copy). A peer that can't keep up loses its oldest buffers in its own
//! appsrc; it never holds the stream back.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_video as gst_video;

use super::sdp::Kind;

/// A session's appsrcs, one per kind it is sent.
#[derive(Default)]
pub struct Tap {
    video: Option<gst_app::AppSrc>,
    audio: Option<gst_app::AppSrc>,
}

impl Tap {
    pub fn add(&mut self, kind: Kind, src: gst_app::AppSrc) {
        *self.slot(kind) = Some(src);
    }

    fn slot(&mut self, kind: Kind) -> &mut Option<gst_app::AppSrc> {
        match kind {
            Kind::Video => &mut self.video,
            Kind::Audio => &mut self.audio,
        }
    }

    fn get(&self, kind: Kind) -> Option<&gst_app::AppSrc> {
        match kind {
            Kind::Video => self.video.as_ref(),
            Kind::Audio => self.audio.as_ref(),
        }
    }
}

/// The fewest time between two key frames asked for: a peer that reports picture loss
/// on every packet does not make the encoder code only key frames for everyone.
const KEY_UNITS_APART: Duration = Duration::from_millis(250);

/// The encoded streams of one sink and the sessions they go to.
#[derive(Default)]
pub struct Feed {
    taps: Mutex<Vec<(u64, Tap)>>,
    next: AtomicU64,
    /// The last caps of each kind, for the sessions that join later.
    caps: Mutex<[Option<gst::Caps>; 2]>,
    /// The sink, for its clock and base time.
    sink: glib::WeakRef<gst::Element>,
    /// The video appsink's pad, up which key frames are asked for.
    video_pad: Mutex<Option<gst::Pad>>,
    last_key_unit: Mutex<Option<Instant>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn index(kind: Kind) -> usize {
    match kind {
        Kind::Video => 0,
        Kind::Audio => 1,
    }
}

impl Feed {
    pub fn new(sink: &gst::Element) -> Feed {
        let feed = Feed::default();
        feed.sink.set(Some(sink));
        feed
    }

    /// The stream's clock and base time, once it has them (playing).
    pub fn clock(&self) -> Option<(gst::Clock, gst::ClockTime)> {
        let sink = self.sink.upgrade()?;
        Some((sink.clock()?, sink.base_time()?))
    }

    /// Where key frames are asked for: the video appsink's pad.
    pub fn set_video_pad(&self, pad: &gst::Pad) {
        *lock(&self.video_pad) = Some(pad.clone());
    }

    /// Starts sending to `tap`; its id, to [`remove`](Self::remove) it by.
    pub fn add(&self, tap: Tap) -> u64 {
        // The caps held until the tap is in, so that a change of caps reaches it.
        let caps = lock(&self.caps);
        for kind in [Kind::Video, Kind::Audio] {
            if let (Some(src), Some(caps)) = (tap.get(kind), &caps[index(kind)]) {
                src.set_caps(Some(caps));
            }
        }
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        lock(&self.taps).push((id, tap));
        id
    }

    pub fn remove(&self, id: u64) {
        lock(&self.taps).retain(|(i, _)| *i != id);
    }

    /// Sends `sample` of `kind` to every session, at its running time.
    pub fn push(&self, kind: Kind, sample: &gst::Sample) {
        let Some(buffer) = sample.buffer() else {
            return;
        };
        let segment = sample
            .segment()
            .and_then(|s| s.downcast_ref::<gst::ClockTime>().cloned());
        let running = |t: Option<gst::ClockTime>| match (&segment, t) {
            (Some(segment), Some(t)) => segment.to_running_time(t),
            (None, t) => t,
            _ => None,
        };
        let mut stamped = buffer.copy();
        {
            let stamped = stamped.make_mut();
            stamped.set_pts(running(buffer.pts()));
            stamped.set_dts(running(buffer.dts()));
        }
        if let Some(caps) = sample.caps() {
            let mut known = lock(&self.caps);
            let slot = &mut known[index(kind)];
            if slot.as_ref().is_none_or(|c| c.as_ref() != caps) {
                let caps = caps.to_owned();
                for (_, tap) in lock(&self.taps).iter() {
                    if let Some(src) = tap.get(kind) {
                        src.set_caps(Some(&caps));
                    }
                }
                *slot = Some(caps);
            }
        }
        for (_, tap) in lock(&self.taps).iter() {
            if let Some(src) = tap.get(kind) {
                // A session's appsrc refuses only once it is shutting down: its session ends.
                let _ = src.push_buffer(stamped.clone());
            }
        }
    }

    /// Asks the encoder for a key frame (with its SPS and PPS), unless one was asked for
    /// a moment ago.
    pub fn request_key_unit(&self) {
        {
            let mut last = lock(&self.last_key_unit);
            let now = Instant::now();
            if last.is_some_and(|at| now.duration_since(at) < KEY_UNITS_APART) {
                return;
            }
            *last = Some(now);
        }
        let pad = lock(&self.video_pad).clone();
        if let Some(pad) = pad {
            let event = gst_video::UpstreamForceKeyUnitEvent::builder()
                .all_headers(true)
                .build();
            pad.push_event(event);
        }
    }
}
