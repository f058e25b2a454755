//! A face that lives (paper §7 names what MikeTalk lacks: eye blinks and head motion):
//! blinks at a person's random intervals, and a head that holds still and moves now and
//! then as a person's does, with the voice while speaking.
//!
//! Both are seeded and both are functions of the frame index (time k/fps in integers), so
//! `say` and `serve`'s idle stream, which share [`Living`] through the renderer, draw the
//! same face for the same seed and frame.

pub mod blink;
pub mod head;
pub mod warp;

pub use head::Voice;

use std::sync::Arc;

use crate::model::FaceModel;
use warp::{HeadPose, HeadWarp};

/// The seed used unless one is given: any fixed number does, so renders repeat.
pub const DEFAULT_SEED: u64 = 12;

/// How the face lives: the knobs of `--blinks`, `--head-motion` and `--seed`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Life {
    /// Whether the eyes blink (when the model has eye frames).
    pub blinks: bool,
    /// The head's motion, from 0 (still) to 1 (the real talker's amplitude).
    pub head_motion: f32,
    pub seed: u64,
    /// Frames shown before this render's first, so that a face speaking render after
    /// render (the `miketalk` filter element) keeps one schedule.
    pub first_frame: u64,
}

impl Default for Life {
    fn default() -> Self {
        Life {
            blinks: true,
            head_motion: 1.0,
            seed: DEFAULT_SEED,
            first_frame: 0,
        }
    }
}

impl Life {
    /// No blink and no motion: every frame is the morph alone (the paper's face).
    pub const STILL: Life = Life {
        blinks: false,
        head_motion: 0.0,
        seed: DEFAULT_SEED,
        first_frame: 0,
    };
}

/// A small seeded generator (SplitMix64): the schedule must be the same on every machine
/// for a seed, and needs no more than uniform draws.
#[derive(Debug, Clone)]
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x6d69_6b65_7461_6c6b)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The living parts of a face for one model: the blink schedule and eye layer, the head's
/// motion and warp, with their buffers, reused frame to frame.
pub struct Living {
    fps: u32,
    first_frame: u64,
    blinks: Option<(blink::Schedule, blink::EyeLayer)>,
    head: Option<(head::HeadMotion, Arc<HeadWarp>)>,
}

impl Living {
    pub fn new(model: &FaceModel, fps: u32, life: Life) -> Living {
        let blinks = match (&model.eyes, life.blinks) {
            (Some(eyes), true) => Some((
                blink::Schedule::new(life.seed),
                blink::EyeLayer::new(eyes, model.width as usize),
            )),
            _ => None,
        };
        let head = match model.head {
            Some(region) if life.head_motion > 0.0 => {
                let warp = HeadWarp::new(region, model.width as usize, model.height as usize);
                let motion = head::HeadMotion::new(life.seed, life.head_motion, warp.scale());
                Some((motion, Arc::new(warp)))
            }
            _ => None,
        };
        Living {
            fps: fps.max(1),
            first_frame: life.first_frame,
            blinks,
            head,
        }
    }

    /// A face of which only the mouth moves.
    pub fn still() -> Living {
        Living {
            fps: 1,
            first_frame: 0,
            blinks: None,
            head: None,
        }
    }

    /// Whether anything moves besides the mouth.
    pub fn is_still(&self) -> bool {
        self.blinks.is_none() && self.head.is_none()
    }

    /// Draws frame `index`'s eyes onto `frame` (RGB, the model's size), the mouth already
    /// drawn, and says where its head goes: `voice`, what the mouth says in it, moves the
    /// head (frames in order). The head is drawn where the frame is converted (see
    /// [`warp`]); None when it is where the model has it.
    pub fn apply(
        &mut self,
        model: &FaceModel,
        index: u64,
        voice: Voice,
        frame: &mut [u8],
    ) -> Option<HeadPose> {
        let k = index + self.first_frame;
        if let (Some((schedule, layer)), Some(eyes)) = (&mut self.blinks, &model.eyes) {
            let closure = schedule.closure(k, self.fps);
            layer.draw(eyes, closure, frame);
        }
        let (motion, warp) = self.head.as_mut()?;
        let pose = motion.pose(k, self.fps, voice);
        warp.moved(pose).then(|| HeadPose {
            warp: Arc::clone(warp),
            pose,
        })
    }
}
