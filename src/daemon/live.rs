//! The live stream: frames and audio produced continuously at the frame rate, paced by the
//! clock a configured lead ahead of real time. Idle, the face rests on the silence viseme
//! in silence; when a sentence is ready it is spoken from the next frame, morphing from
//! the mouth shape shown; an interruption takes the mouth back to rest within 100 ms.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError};

use super::{Spoken, Status};
use crate::lipsync::{Frame, Lipsync};
use crate::model::FaceModel;
use crate::pipeline::Media;
use crate::render::Renderer;

/// One sentence being spoken.
struct Playing {
    id: u64,
    /// When the request arrived, until its first frame is sent.
    received: Option<Instant>,
    sync: Lipsync,
    samples: Vec<i16>,
    first_frame: u64,
    last: bool,
}

/// The live producer's knobs.
#[derive(Debug, Clone, Copy)]
pub struct Pace {
    pub fps: u32,
    pub sample_rate: u32,
    /// How far ahead of real time media is produced: what hides synthesis and encoding.
    pub lead: Duration,
}

/// Produces the stream until `stop` is set or the pipeline stops taking media.
#[allow(clippy::too_many_arguments)]
pub fn produce(
    model: &FaceModel,
    pace: Pace,
    spoken: Receiver<Spoken>,
    generation: &AtomicU64,
    status: &Status,
    out: Sender<Media>,
    stop: Arc<AtomicBool>,
    pending: &AtomicU64,
) {
    let (fps, rate) = (u64::from(pace.fps), u64::from(pace.sample_rate));
    let silence = model.silence();
    let fade_frames = (pace.fps as u64).div_ceil(10).max(1); // 100 ms
    let mut renderer = Renderer::new(model);
    let mut playing: Option<Playing> = None;
    let mut fading: Option<(usize, u64)> = None;
    let mut shown = Frame {
        index: 0,
        from: silence,
        to: silence,
        alpha: 0.0,
    };
    let mut heard = generation.load(Ordering::SeqCst);
    let started = Instant::now();
    for k in 0u64.. {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        // Barge-in: drop what is playing and go back to rest from the current shape.
        let now = generation.load(Ordering::SeqCst);
        if now != heard {
            heard = now;
            if let Some(p) = playing.take() {
                let nearest = if shown.alpha >= 0.5 {
                    shown.to
                } else {
                    shown.from
                };
                fading = Some((nearest, 0));
                if p.last {
                    pending.fetch_sub(1, Ordering::SeqCst);
                }
            }
            status.set_speaking(None);
            while let Ok(s) = spoken.try_recv() {
                if s.last {
                    pending.fetch_sub(1, Ordering::SeqCst);
                }
            }
        }
        // A sentence may start during a fade to rest: it starts from the shape shown,
        // and its leading pause takes the mouth to rest within its first quarter.
        if playing.is_none() {
            match spoken.try_recv() {
                Ok(s) if s.generation != heard => {
                    if s.last {
                        pending.fetch_sub(1, Ordering::SeqCst);
                    }
                }
                Ok(s) => {
                    let nearest = if shown.alpha >= 0.5 {
                        shown.to
                    } else {
                        shown.from
                    };
                    fading = None;
                    let mut sync = Lipsync::new(pace.fps, nearest);
                    sync.push(&s.utterance, &|p| model.visemes_for(p));
                    sync.finish(s.utterance.duration());
                    status.set_speaking(Some(s.id));
                    playing = Some(Playing {
                        id: s.id,
                        received: s.received,
                        sync,
                        samples: s.utterance.samples,
                        first_frame: k,
                        last: s.last,
                    });
                }
                Err(TryRecvError::Empty) => {}
                Err(TryRecvError::Disconnected) => break,
            }
        }
        let (a0, a1) = (k * rate / fps, (k + 1) * rate / fps);
        let mut samples = vec![0i16; (a1 - a0) as usize];
        let frame = if let Some(p) = playing.as_mut() {
            match p.sync.next_frame() {
                Some(f) => {
                    let start = p.first_frame * rate / fps;
                    for (i, s) in samples.iter_mut().enumerate() {
                        if let Some(v) = p.samples.get((a0 - start) as usize + i) {
                            *s = *v;
                        }
                    }
                    Some(f)
                }
                None => {
                    let done = playing.take().expect("playing");
                    if done.last {
                        status.finished(done.id);
                        pending.fetch_sub(1, Ordering::SeqCst);
                    }
                    None
                }
            }
        } else {
            None
        };
        let frame = match (frame, fading.as_mut()) {
            (Some(f), _) => Frame { index: k, ..f },
            (None, Some((from, step))) => {
                *step += 1;
                let alpha = *step as f32 / fade_frames as f32;
                let f = Frame {
                    index: k,
                    from: *from,
                    to: silence,
                    alpha: alpha.min(1.0),
                };
                if *step >= fade_frames {
                    fading = None;
                }
                f
            }
            (None, None) => Frame {
                index: k,
                from: silence,
                to: silence,
                alpha: 0.0,
            },
        };
        shown = frame;
        let rgb = renderer.draw(&frame).to_vec();
        // Pace: media for time t is produced at t − lead.
        let pts = Duration::from_nanos(k * 1_000_000_000 / fps);
        let due = pts.saturating_sub(pace.lead);
        if let Some(wait) = due.checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        if out
            .send(Media::Audio {
                offset: a0,
                samples,
            })
            .is_err()
            || out.send(Media::Video { index: k, rgb }).is_err()
        {
            break;
        }
        if k == 0 {
            // The pipeline has taken media: it plays.
            super::notify::notify("READY=1");
        }
        if k % fps == 0 && super::notify::watchdog_enabled() {
            super::notify::notify("WATCHDOG=1");
        }
        // Late: the frame entered the pipeline a frame or more after its time came.
        status.frame(started.elapsed() > pts + Duration::from_nanos(1_000_000_000 / fps));
        if let Some(received) = playing.as_mut().and_then(|p| p.received.take()) {
            status.latency(received.elapsed().as_secs_f64());
        }
    }
}
