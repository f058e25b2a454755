//! The live stream: frames and audio produced continuously at the frame rate, paced on the
//! pipeline's clock. Idle, the face rests on the silence viseme in silence; when a sentence
//! is ready it is spoken from the next frame, morphing from the mouth shape shown; an
//! interruption takes the mouth back to rest within 100 ms.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, TryRecvError};

use super::Clock;
use super::state::{Event, Phase, Shared};
use miketalk_core::frame::{Media, Timebase};
use miketalk_core::lipsync::{Coarticulation, Frame, Lipsync};
use miketalk_core::model::FaceModel;
use miketalk_core::render::Renderer;
use miketalk_core::speech::Utterance;

/// The live producer's knobs.
#[derive(Debug, Clone, Copy)]
pub struct Pace {
    pub fps: u32,
    pub sample_rate: u32,
    pub coarticulation: Coarticulation,
    /// Blinks and head motion, the same as `say`'s for the same seed.
    pub life: miketalk_core::life::Life,
}

impl Pace {
    /// The stream's frames and samples against time.
    pub fn timebase(&self) -> Timebase {
        Timebase::new(self.fps, self.sample_rate)
    }
}

/// What the stream tells its owner, at the running time of the frame it happens on.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// The first frame of request `id` is shown.
    Started { id: u64, text: String, at: Duration },
    /// Request `id` has left the screen: said to the end, failed or interrupted.
    Ended {
        id: u64,
        outcome: Phase,
        at: Duration,
    },
}

/// One sentence being spoken.
struct Playing {
    id: u64,
    sync: Lipsync,
    samples: Vec<i16>,
    first_frame: u64,
}

/// What the stream shows when no sentence is: rest, or a fade to rest from a shape.
enum Rest {
    Still,
    Fading { from: usize, step: u64 },
}

pub struct Live<'a> {
    model: &'a FaceModel,
    pace: Pace,
    shared: &'a Shared,
    clock: Clock,
    renderer: Renderer<'a>,
    playing: Option<Playing>,
    rest: Rest,
    shown: Frame,
    /// The interrupt generation last seen.
    heard: u64,
    /// The request whose start was told and whose end not yet.
    on_screen: Option<u64>,
}

impl<'a> Live<'a> {
    pub fn new(model: &'a FaceModel, pace: Pace, shared: &'a Shared, clock: Clock) -> Live<'a> {
        let silence = model.silence();
        Live {
            model,
            pace,
            shared,
            clock,
            renderer: Renderer::new(model, pace.fps, pace.life),
            playing: None,
            rest: Rest::Still,
            shown: Frame {
                index: 0,
                from: silence,
                to: silence,
                alpha: 0.0,
                mix: None,
            },
            heard: shared.lock().generation(),
            on_screen: None,
        }
    }

    /// Produces the stream into `deliver` until `stop` is set, the speaker is gone or
    /// `deliver` refuses media; `notice` hears each request start and end.
    pub fn run(
        mut self,
        events: &Receiver<Event>,
        deliver: &dyn Fn(Media) -> bool,
        stop: &AtomicBool,
        notice: &dyn Fn(Notice),
    ) {
        let timebase = self.pace.timebase();
        let frame_time = timebase.frame_start(1);
        for k in 0u64.. {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let pts = timebase.frame_start(k);
            self.barge_in(pts, notice);
            if self.playing.is_none() && !self.next_sentence(events, k, pts, notice) {
                return;
            }
            let audio = timebase.frame_samples(k);
            let (a0, a1) = (audio.start, audio.end);
            let mut samples = vec![0i16; (a1 - a0) as usize];
            let frame = self.frame(k, a0, &mut samples);
            self.shown = frame;
            let (rgb, head) = self.renderer.picture(&frame);
            // The frame goes in when its time comes on the pipeline's clock (a wait the
            // run's stop unschedules).
            if !self.clock.wait_until(pts) {
                return;
            }
            let audio = Media::Audio {
                offset: a0,
                samples,
            };
            if !deliver(audio)
                || !deliver(Media::Video {
                    index: k,
                    rgb,
                    head,
                })
            {
                return;
            }
            // Late: the frame entered the pipeline a frame or more after its time came.
            let late = self
                .clock
                .running_time()
                .is_some_and(|now| now > pts + frame_time);
            let mut state = self.shared.lock();
            state.frame(late);
            if let Some(id) = self.playing.as_ref().map(|p| p.id)
                && let Some(received) = state.playing(id)
            {
                state.latency(received.elapsed().as_secs_f64());
                let text = state.text(id).unwrap_or_default().to_owned();
                drop(state);
                self.on_screen = Some(id);
                notice(Notice::Started { id, text, at: pts });
            }
        }
    }

    /// The viseme nearest the shape on screen, to start or rest from.
    fn nearest(&self) -> usize {
        if self.shown.alpha >= 0.5 {
            self.shown.to
        } else {
            self.shown.from
        }
    }

    /// After an interrupt: drop what is playing and go back to rest from the current
    /// shape. What was on its way is skipped as it arrives: its request is no longer
    /// active, while a request taken since the interrupt is.
    fn barge_in(&mut self, at: Duration, notice: &dyn Fn(Notice)) {
        let now = self.shared.lock().generation();
        if now == self.heard {
            return;
        }
        self.heard = now;
        if let Some(id) = self.on_screen.take() {
            notice(Notice::Ended {
                id,
                outcome: Phase::Interrupted,
                at,
            });
        }
        if self.playing.take().is_some() {
            self.rest = Rest::Fading {
                from: self.nearest(),
                step: 0,
            };
        }
    }

    /// Takes the next event: a sentence starts from the shape shown (its leading pause
    /// takes the mouth to rest within its first quarter), an end closes its request.
    /// False when the speaker is gone and nothing will come again.
    fn next_sentence(
        &mut self,
        events: &Receiver<Event>,
        k: u64,
        at: Duration,
        notice: &dyn Fn(Notice),
    ) -> bool {
        loop {
            let event = match events.try_recv() {
                Ok(e) => e,
                Err(TryRecvError::Empty) => return true,
                Err(TryRecvError::Disconnected) => return false,
            };
            match event {
                Event::End { id, outcome } => {
                    self.shared.lock().end(id, outcome);
                    if self.on_screen == Some(id) {
                        self.on_screen = None;
                        notice(Notice::Ended { id, outcome, at });
                    }
                }
                Event::Sentence { id, utterance } if self.shared.lock().is_active(id) => {
                    self.start(id, utterance, k);
                    return true;
                }
                // Of a request already interrupted.
                Event::Sentence { .. } => {}
            }
        }
    }

    fn start(&mut self, id: u64, utterance: Utterance, k: u64) {
        let mut sync =
            Lipsync::new(self.pace.fps, self.nearest()).coarticulated(self.pace.coarticulation);
        sync.push(&utterance, &|p| self.model.visemes_for(p));
        sync.finish(utterance.duration());
        self.rest = Rest::Still;
        self.playing = Some(Playing {
            id,
            sync,
            samples: utterance.samples,
            first_frame: k,
        });
    }

    /// Frame `k`: the sentence's, with its audio copied into `samples` (which start at
    /// sample `a0`), or rest.
    fn frame(&mut self, k: u64, a0: u64, samples: &mut [i16]) -> Frame {
        let fps = u64::from(self.pace.fps);
        let timebase = self.pace.timebase();
        if let Some(p) = self.playing.as_mut() {
            if let Some(f) = p.sync.next_frame() {
                let start = timebase.frame_first_sample(p.first_frame);
                let from = (a0 - start) as usize;
                for (s, v) in samples.iter_mut().zip(p.samples.iter().skip(from)) {
                    *s = *v;
                }
                return Frame { index: k, ..f };
            }
            // The sentence is over; its request stays on screen until its end arrives.
            self.playing = None;
        }
        let silence = self.model.silence();
        match &mut self.rest {
            Rest::Fading { from, step } => {
                *step += 1;
                let fade_frames = fps.div_ceil(10).max(1); // 100 ms
                let f = Frame {
                    index: k,
                    from: *from,
                    to: silence,
                    alpha: (*step as f32 / fade_frames as f32).min(1.0),
                    mix: None,
                };
                if *step >= fade_frames {
                    self.rest = Rest::Still;
                }
                f
            }
            Rest::Still => Frame {
                index: k,
                from: silence,
                to: silence,
                alpha: 0.0,
                mix: None,
            },
        }
    }
}
