//! Eye blinks: a seeded schedule of a person's spontaneous blinks (10–25 a minute, each
//! 150–400 ms, the lid closing faster than it opens), and the eye layer that shows them,
//! morphing the model's open, half-closed and closed eye frames (paper §3's morph).

use super::Rng;
use crate::flow::Rect;
use crate::model::Eyes;
use crate::morph::{self, Morpher};

/// The shortest gap between blinks, µs; the rest of each gap is drawn from a gamma law.
/// Spontaneous blinks come at 15–20 a minute with gaps that are rarely under a second
/// and have a long tail: 1.2 s plus Γ(2, 1.1 s) gives a mean gap of 3.4 s (about 17 a
/// minute counting the blinks themselves), capped at 8 s.
const MIN_GAP_US: f64 = 1.2e6;
const GAP_SCALE_US: f64 = 1.1e6;
const MAX_GAP_US: f64 = 8.0e6;
/// A blink's whole length, µs: drawn uniformly, inside the 150–400 ms of a real one with
/// room for a frame's rounding on either side.
const SHORTEST_US: f64 = 190e3;
const LONGEST_US: f64 = 340e3;
/// Shares of a blink: the lid comes down fast, rests, and goes up more slowly.
const CLOSING: f64 = 0.3;
const HOLDING: f64 = 0.15;

/// One blink, in µs of the stream's time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Blink {
    pub start_us: u64,
    pub close_us: u64,
    pub hold_us: u64,
    pub open_us: u64,
}

impl Blink {
    pub fn duration_us(&self) -> u64 {
        self.close_us + self.hold_us + self.open_us
    }

    pub fn end_us(&self) -> u64 {
        self.start_us + self.duration_us()
    }

    /// How closed the eyes are at `t_us`: 0 open, 1 half-closed, 2 closed.
    pub fn closure(&self, t_us: u64) -> f32 {
        let smooth = |t: f64| {
            let t = t.clamp(0.0, 1.0);
            (t * t * (3.0 - 2.0 * t)) as f32
        };
        if t_us < self.start_us || t_us >= self.end_us() {
            return 0.0;
        }
        let t = t_us - self.start_us;
        if t < self.close_us {
            return 2.0 * smooth(t as f64 / self.close_us as f64);
        }
        let t = t - self.close_us;
        if t < self.hold_us {
            return 2.0;
        }
        let t = t - self.hold_us;
        2.0 * (1.0 - smooth(t as f64 / self.open_us.max(1) as f64))
    }

    /// The blink after a gap from `after_us`.
    fn draw(rng: &mut Rng, after_us: u64) -> Blink {
        let gamma2 = -GAP_SCALE_US * ((1.0 - rng.uniform()).ln() + (1.0 - rng.uniform()).ln());
        let gap = (MIN_GAP_US + gamma2).min(MAX_GAP_US);
        let length = SHORTEST_US + (LONGEST_US - SHORTEST_US) * rng.uniform();
        let close = (length * CLOSING).round() as u64;
        let hold = (length * HOLDING).round() as u64;
        Blink {
            start_us: after_us + gap.round() as u64,
            close_us: close,
            hold_us: hold,
            open_us: length.round() as u64 - close - hold,
        }
    }
}

/// The blinks of one seed, in order from time 0.
pub fn blinks(seed: u64) -> impl Iterator<Item = Blink> {
    let mut rng = Rng::new(seed);
    let mut after = 0;
    std::iter::from_fn(move || {
        let b = Blink::draw(&mut rng, after);
        after = b.end_us();
        Some(b)
    })
}

/// The blinks of one seed, asked frame by frame in order (a frame before the last asked
/// starts the schedule over, so any order gives the same answers).
#[derive(Debug, Clone)]
pub struct Schedule {
    seed: u64,
    rng: Rng,
    /// When the gap before `next` began.
    gap_from_us: u64,
    next: Blink,
}

impl Schedule {
    pub fn new(seed: u64) -> Schedule {
        let mut rng = Rng::new(seed);
        let next = Blink::draw(&mut rng, 0);
        Schedule {
            seed,
            rng,
            gap_from_us: 0,
            next,
        }
    }

    /// How closed the eyes are at frame `k` of a stream at `fps` (0 open, 2 closed).
    pub fn closure(&mut self, k: u64, fps: u32) -> f32 {
        // The frame's time from its index, in integers: no drift over hours of stream.
        let t = k * 1_000_000 / u64::from(fps.max(1));
        if t < self.gap_from_us {
            *self = Schedule::new(self.seed);
        }
        while t >= self.next.end_us() {
            self.gap_from_us = self.next.end_us();
            self.next = Blink::draw(&mut self.rng, self.gap_from_us);
        }
        self.next.closure(t)
    }
}

/// Below this closure the eyes are drawn open: the frame is left as the morph made it.
const OPEN: f32 = 0.02;

/// Draws the eyes at a closure over a frame: the morph between two of the model's eye
/// frames, blended in through the soft ellipse around the eyes.
pub struct EyeLayer {
    region: Rect,
    width: usize,
    mask: Vec<f32>,
    morpher: Morpher,
    /// The flows with their splat weights, prepared once.
    flows: [crate::flow::SparseFlow; 4],
    crop: Vec<u8>,
}

impl EyeLayer {
    /// For `eyes` of a model `width` pixels wide.
    pub fn new(eyes: &Eyes, width: usize) -> EyeLayer {
        let (rw, rh) = (eyes.region.width(), eyes.region.height());
        let mask = crate::model::extract::ellipse_mask(rw, rh, eyes.feather).data;
        let settings = morph::Settings::default();
        let mut flows = eyes.flows.clone();
        let [a, b, c, d] = &mut flows;
        morph::prepare(a, b, &settings);
        morph::prepare(c, d, &settings);
        EyeLayer {
            region: eyes.region,
            width,
            mask,
            morpher: Morpher::with_settings(rw, rh, settings),
            flows,
            crop: vec![0; rw * rh * 3],
        }
    }

    /// Draws the eyes `closure` closed (0 open, 1 half, 2 closed) onto `frame`; open eyes
    /// leave it untouched.
    pub fn draw(&mut self, eyes: &Eyes, closure: f32, frame: &mut [u8]) {
        if closure < OPEN {
            return;
        }
        let (pair, alpha) = if closure <= 1.0 {
            ((0, 1), closure)
        } else {
            ((1, 2), closure - 1.0)
        };
        let (forward, back) = if pair.0 == 0 {
            (&self.flows[0], &self.flows[1])
        } else {
            (&self.flows[2], &self.flows[3])
        };
        self.morpher.morph(
            &eyes.images[pair.0],
            &eyes.images[pair.1],
            forward,
            back,
            alpha.min(1.0),
            &mut self.crop,
        );
        let r = self.region;
        let rw = r.width();
        for y in 0..r.height() {
            let row = ((r.y0 + y) * self.width + r.x0) * 3;
            let out = &mut frame[row..row + rw * 3];
            let src = &self.crop[y * rw * 3..(y + 1) * rw * 3];
            let mask = &self.mask[y * rw..(y + 1) * rw];
            for ((o, s), &m) in out.chunks_exact_mut(3).zip(src.chunks_exact(3)).zip(mask) {
                if m <= 0.0 {
                    continue;
                }
                for c in 0..3 {
                    let v = f32::from(o[c]) + m * (f32::from(s[c]) - f32::from(o[c]));
                    o[c] = (v + 0.5) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blink_closes_faster_than_it_opens_and_ends_open() {
        for b in blinks(3).take(50) {
            assert!(b.close_us < b.open_us, "{b:?}");
            assert_eq!(b.closure(b.start_us), 0.0);
            assert_eq!(b.closure(b.start_us + b.close_us), 2.0);
            assert_eq!(b.closure(b.end_us()), 0.0);
        }
    }

    #[test]
    fn the_schedule_matches_the_blinks_in_any_order() {
        let mut s = Schedule::new(9);
        let forward: Vec<f32> = (0..3000).map(|k| s.closure(k, 25)).collect();
        let mut again = Schedule::new(9);
        assert_eq!(again.closure(2000, 25), forward[2000]);
        assert_eq!(again.closure(10, 25), forward[10]);
        assert!(forward.contains(&2.0));
    }
}
