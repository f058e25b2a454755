//! Head motion with a person's character: mostly still, with occasional shifts to a new
//! pose and nods while speaking, tied to the voice (a phrase's start, its long vowels, the
//! pause after it), and slower shifts and occasional glances at rest, over a faint drift.
//! Each event is a smooth move (minimum jerk) to a new pose, then a hold; a nod goes there
//! and back. Drawn by moving the face rigidly, forehead to chin, with a falloff outside it
//! into the background and the neck, so the image's edges stay where they are.

use std::f64::consts::TAU;

use super::Rng;
use crate::flow::Rect;

/// What the voice does in a frame, as the head hears it: the frame's leading viseme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Voice {
    /// The rest face: a pause, or nothing to say.
    #[default]
    Silent,
    Consonant,
    Vowel,
}

// The real talker (FG-NET franck, dlib's landmarks, `cargo bench --bench life`, his clip
// split by his lips' activity into 99 s speaking and 101 s still): his head holds a pose
// for seconds, then moves, now and then far (he looks away in the conversation). Speaking,
// its pose spreads 0.315 IOD (the inter-ocular distance, about 0.21 head heights) and
// 4.5°, with an RMS speed of 0.45 IOD/s; still, 0.244 IOD, 3.3° and 0.21 IOD/s. The
// poses and the events' rates below were set against those figures; the bench reports how
// near they come (about 0.8x his spreads speaking, 0.9x at rest: the warp's fold check
// keeps the largest poses, up most of all, under his).

/// The shapes of the poses moved to, speaking and at rest: standard deviations of x and y
/// (head heights) and rotation (degrees), before they are scaled to a reach.
const SPEECH_POSE: [f64; 3] = [0.05, 0.034, 4.8];
const REST_POSE: [f64; 3] = [0.034, 0.024, 3.4];
/// Their reach: a share of the budget, and the low end of the uniform draw under the
/// root (see [`HeadMotion::draw`]). A glance at rest goes further, and comes back.
const SPEECH_REACH: (f64, f64) = (1.0, 0.2);
const REST_REACH: (f64, f64) = (0.8, 0.15);
const GLANCE: (f64, f64) = (1.0, 0.5);
/// A pose's reach, its shift plus its rotation at half a head height from the centre
/// (about the face's farthest point), is at most this many head heights: the warp's limit
/// is [`LIMIT`], nods and drift come on top, and the warp scales down what would fold.
const BUDGET: f64 = 0.11;
/// A nod: the head dips this much (head heights) and rolls up to NOD_DEGREES, and comes
/// back, in NOD_S seconds.
const NOD: (f64, f64) = (0.014, 0.032);
const NOD_DEGREES: f64 = 0.8;
const NOD_S: (f64, f64) = (0.32, 0.5);
/// A move of distance d (head heights, the rotation counted at half a head height) takes
/// MOVE_S plus d / MOVE_SPEED seconds: larger moves are slower; at rest SLOW times that.
const MOVE_S: f64 = 0.2;
const MOVE_SPEED: f64 = 0.2;
const SLOW: f64 = 1.1;
/// While speaking: a vowel held this long (Festival's stressed vowels are its longest)
/// is an accent, at most one per ACCENT_GAP_S seconds; it nods (NOD_P), shifts the pose
/// (SHIFT_P) or does nothing; a pose held SHIFT_AFTER_S seconds shifts at the next accent.
const ACCENT_S: f64 = 0.08;
const ACCENT_GAP_S: f64 = 0.6;
const NOD_P: f64 = 0.3;
const SHIFT_P: f64 = 0.45;
const SHIFT_AFTER_S: f64 = 2.0;
/// Silence this long after speech ends a phrase (the head settles to a rest pose).
const PAUSE_S: f64 = 0.3;
/// At rest the head shifts REST_EVERY_S seconds (and an exponential of the second's mean)
/// after its last move, a share GLANCE_P of them glances held GLANCE_HOLD_S.
const REST_EVERY_S: (f64, f64) = (0.5, 0.9);
const GLANCE_P: f64 = 0.3;
const GLANCE_HOLD_S: (f64, f64) = (0.8, 2.0);
/// A faint slow drift under it all: standard deviations (head heights, degrees) and Hz.
const DRIFT: [f64; 3] = [0.004, 0.003, 0.3];
const DRIFT_HZ: (f64, f64) = (0.03, 0.15);
/// Sinusoids summed per axis of the drift.
const WAVES: usize = 3;
/// The fastest the head may move: head heights and degrees per second, about the real
/// talker's 95th percentile of speed. The moves' durations keep them under it; this
/// bounds a frame's change whatever happens (at 25 fps 3.1 px and 0.8° for franck).
const MAX_SHIFT_SPEED: f32 = 0.3;
const MAX_DEGREES_SPEED: f32 = 20.0;
/// The smallest change of pose drawn, pixels: a shift, or a rotation's at half a head height
/// from the centre.
const QUANTUM_PX: f32 = 0.25;
/// The largest displacement the warp allows, head heights (the fold check may allow less:
/// for franck, shifts of about 28-30 px sideways, 26 px down and 14 px up, the neck below the
/// chin being short).
pub const LIMIT: f32 = 0.13;

/// The head's displacement from the model's pose: a shift in pixels and a rotation in
/// degrees about the head's centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub dx: f32,
    pub dy: f32,
    pub degrees: f32,
}

/// A pose in head heights and degrees, for the arithmetic of moves.
type P3 = [f64; 3];

fn reach(p: &P3) -> f64 {
    p[0].hypot(p[1]) + p[2].to_radians().abs() * 0.5
}

#[derive(Debug, Clone, Copy)]
struct Wave {
    amplitude: f64,
    hz: f64,
    phase: f64,
}

/// Sinusoids of random frequency and phase in `hz`, summing to a standard deviation `std`.
fn waves(rng: &mut Rng, std: f64, hz: (f64, f64)) -> [Wave; WAVES] {
    let mut w = [Wave {
        amplitude: 0.0,
        hz: 0.0,
        phase: 0.0,
    }; WAVES];
    for wave in &mut w {
        wave.amplitude = 0.5 + 0.5 * rng.uniform();
        wave.hz = hz.0 + (hz.1 - hz.0) * rng.uniform();
        wave.phase = TAU * rng.uniform();
    }
    // A sinusoid of amplitude a has standard deviation a/√2.
    let power: f64 = w.iter().map(|x| x.amplitude * x.amplitude / 2.0).sum();
    let norm = std / power.sqrt();
    for wave in &mut w {
        wave.amplitude *= norm;
    }
    w
}

fn sum(waves: &[Wave; WAVES], t: f64) -> f64 {
    waves
        .iter()
        .map(|w| w.amplitude * (TAU * w.hz * t + w.phase).sin())
        .sum()
}

/// Minimum jerk from 0 to 1 over τ in [0, 1]: no speed nor acceleration at either end.
fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// There and back over τ in [0, 1], 1 at ½, smooth at both ends.
fn bump(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    64.0 * (t * (1.0 - t)).powi(3)
}

/// A transition over `frames` from `start`: to `to` from `from` (a move), or out to `to`
/// and back (a nod).
#[derive(Debug, Clone, Copy)]
struct Event {
    from: P3,
    to: P3,
    start: u64,
    frames: u64,
}

impl Event {
    fn tau(&self, k: u64) -> f64 {
        (k.saturating_sub(self.start)) as f64 / self.frames.max(1) as f64
    }
    fn done(&self, k: u64) -> bool {
        k >= self.start + self.frames
    }
}

/// The head's pose frame by frame, from what the voice does and the seed.
#[derive(Debug, Clone)]
pub struct HeadMotion {
    rng: Rng,
    drift: [[Wave; WAVES]; 3],
    /// The amount, 0 to 1, scaling every amplitude.
    amount: f64,
    /// Pixels per head height.
    scale: f32,
    /// The pose held, or moved to.
    held: P3,
    shift: Option<Event>,
    nod: Option<Event>,
    /// A glance's way back: the pose and the frame it starts.
    back: Option<(P3, u64)>,
    /// Voice runs, frames: silence, and the current vowel.
    silent: u64,
    vowel: u64,
    talking: bool,
    /// A phrase's shift waiting for the move in progress to end: speaking or not.
    pending: Option<bool>,
    last_accent: Option<u64>,
    last_shift: u64,
    next_rest: Option<u64>,
    last: Option<(u64, Pose)>,
}

impl HeadMotion {
    /// The motion of seed `seed` at `amount` (0 still, 1 the real talker's), for a head
    /// `scale` pixels high.
    pub fn new(seed: u64, amount: f32, scale: f32) -> HeadMotion {
        let mut rng = Rng::new(seed.wrapping_add(0x4845_4144));
        let drift = [
            waves(&mut rng, DRIFT[0], DRIFT_HZ),
            waves(&mut rng, DRIFT[1], DRIFT_HZ),
            waves(&mut rng, DRIFT[2], DRIFT_HZ),
        ];
        HeadMotion {
            rng,
            drift,
            amount: f64::from(amount.clamp(0.0, 1.0)),
            scale,
            held: [0.0; 3],
            shift: None,
            nod: None,
            back: None,
            silent: 0,
            vowel: 0,
            talking: false,
            pending: None,
            last_accent: None,
            last_shift: 0,
            next_rest: None,
            last: None,
        }
    }

    fn normal(&mut self) -> f64 {
        // Box–Muller: one of the pair is enough.
        let u = 1.0 - self.rng.uniform();
        let v = self.rng.uniform();
        (-2.0 * u.ln()).sqrt() * (TAU * v).cos()
    }

    fn between(&mut self, range: (f64, f64)) -> f64 {
        range.0 + (range.1 - range.0) * self.rng.uniform()
    }

    /// A pose of the shape `sd` (standard deviations: which way it leans), its reach
    /// `share` of the budget times the root of a uniform draw over [`low`, 1]: held poses
    /// mostly well away from the centre, as the real talker's are.
    fn draw(&mut self, sd: &P3, share: f64, low: f64) -> P3 {
        let mut p = [0.0; 3];
        for (p, sd) in p.iter_mut().zip(sd) {
            *p = sd * self.normal();
        }
        let r = reach(&p).max(1e-9);
        let to = share * BUDGET * (low + (1.0 - low) * self.rng.uniform()).sqrt();
        p.iter_mut().for_each(|v| *v *= to / r);
        p
    }

    /// The pose of the move in progress at frame `k`.
    fn moving(&self, k: u64) -> P3 {
        match &self.shift {
            Some(e) => {
                let s = min_jerk(e.tau(k));
                [0, 1, 2].map(|i| e.from[i] + (e.to[i] - e.from[i]) * s)
            }
            None => self.held,
        }
    }

    /// Starts a move at frame `k` to `to`, `slow` times the speaking pace.
    fn move_to(&mut self, k: u64, fps: f64, to: P3, slow: f64) {
        let from = self.moving(k);
        let d: P3 = [0, 1, 2].map(|i| to[i] - from[i]);
        let seconds = slow * (MOVE_S + reach(&d) / MOVE_SPEED);
        // Minimum jerk peaks at 1.875 times the mean speed: kept under the bound.
        let fastest = (d[0].abs().max(d[1].abs()) / f64::from(MAX_SHIFT_SPEED))
            .max(d[2].abs() / f64::from(MAX_DEGREES_SPEED))
            * 1.875
            / 0.9;
        let frames = (seconds.max(fastest) * fps).ceil().max(1.0) as u64;
        self.shift = Some(Event {
            from,
            to,
            start: k,
            frames,
        });
        self.held = to;
        self.last_shift = k;
        self.next_rest = None;
    }

    fn nod(&mut self, k: u64, fps: f64) {
        if self.nod.is_some_and(|n| !n.done(k)) {
            return;
        }
        let depth = self.between(NOD);
        let roll = NOD_DEGREES * (2.0 * self.rng.uniform() - 1.0);
        let seconds = self.between(NOD_S);
        self.nod = Some(Event {
            from: [0.0; 3],
            to: [0.0, depth, roll],
            start: k,
            frames: (seconds * fps).ceil() as u64,
        });
    }

    /// Reacts to frame `k`'s voice: starts the moves it calls for.
    fn listen(&mut self, k: u64, fps: f64, voice: Voice) {
        let frames = |s: f64| (s * fps).round().max(1.0) as u64;
        if voice == Voice::Silent {
            self.silent += 1;
        } else {
            self.silent = 0;
        }
        self.vowel = if voice == Voice::Vowel {
            self.vowel + 1
        } else {
            0
        };
        let moving = self.shift.is_some_and(|e| !e.done(k));
        if !moving {
            self.shift = None;
        }
        if voice != Voice::Silent && !self.talking {
            // A phrase starts: the head takes a speaking pose.
            self.talking = true;
            self.back = None;
            self.pending = Some(true);
        } else if self.talking && self.silent >= frames(PAUSE_S) {
            // The pause after a phrase: it settles, sometimes with a nod.
            self.talking = false;
            self.pending = Some(false);
            if self.rng.uniform() < 0.5 {
                self.nod(k, fps);
            }
        }
        if !moving && let Some(speaking) = self.pending.take() {
            let to = if speaking {
                self.draw(&SPEECH_POSE, SPEECH_REACH.0, SPEECH_REACH.1)
            } else {
                self.draw(&REST_POSE, REST_REACH.0, REST_REACH.1)
            };
            self.move_to(k, fps, to, if speaking { 1.0 } else { SLOW });
            return;
        }
        if self.talking {
            let accent = self.vowel == frames(ACCENT_S)
                && self
                    .last_accent
                    .is_none_or(|a| k >= a + frames(ACCENT_GAP_S));
            if accent {
                self.last_accent = Some(k);
                let overdue = k >= self.last_shift + frames(SHIFT_AFTER_S);
                let u = self.rng.uniform();
                if !moving && (overdue || u < SHIFT_P) {
                    let to = self.draw(&SPEECH_POSE, SPEECH_REACH.0, SPEECH_REACH.1);
                    self.move_to(k, fps, to, 1.0);
                } else if u < SHIFT_P + NOD_P {
                    self.nod(k, fps);
                }
            }
            return;
        }
        if moving {
            return;
        }
        if let Some((to, at)) = self.back
            && k >= at
        {
            self.back = None;
            self.move_to(k, fps, to, SLOW);
            return;
        }
        let next = match self.next_rest {
            Some(n) => n,
            None => {
                let wait = REST_EVERY_S.0 - REST_EVERY_S.1 * (1.0 - self.rng.uniform()).ln();
                let n = k + frames(wait);
                self.next_rest = Some(n);
                n
            }
        };
        if k >= next && self.back.is_none() {
            if self.rng.uniform() < GLANCE_P {
                let home = self.held;
                let to = self.draw(&REST_POSE, GLANCE.0, GLANCE.1);
                self.move_to(k, fps, to, SLOW);
                let hold = self.between(GLANCE_HOLD_S);
                let at = k + self.shift.map_or(0, |e| e.frames) + frames(hold);
                self.back = Some((home, at));
            } else {
                let to = self.draw(&REST_POSE, REST_REACH.0, REST_REACH.1);
                self.move_to(k, fps, to, SLOW);
            }
        }
    }

    /// The pose at frame `k` of a stream at `fps`, whose voice is `voice`. Frames are to
    /// come in order: the motion reacts to the voice as it comes, with no look-ahead.
    pub fn pose(&mut self, k: u64, fps: u32, voice: Voice) -> Pose {
        let fps = fps.max(1);
        let rate = f64::from(fps);
        self.listen(k, rate, voice);
        let t = k as f64 / rate;
        let mut p = self.moving(k);
        if let Some(n) = &self.nod {
            let b = bump(n.tau(k));
            for (p, to) in p.iter_mut().zip(&n.to) {
                *p += to * b;
            }
        }
        for (p, waves) in p.iter_mut().zip(&self.drift) {
            *p += sum(waves, t);
        }
        let px = self.amount * f64::from(self.scale);
        let mut pose = Pose {
            dx: (p[0] * px) as f32,
            dy: (p[1] * px) as f32,
            degrees: (p[2] * self.amount) as f32,
        };
        // A frame after the last: a change under a quarter pixel is not drawn, so that a
        // held head is still to the bit (only the mouth and eyes change, and the warp and
        // the encoder redo only those); and a change is bounded, whatever the moves do.
        if let Some((last_k, last)) = self.last
            && k == last_k + 1
        {
            let moved = (pose.dx - last.dx).abs().max((pose.dy - last.dy).abs())
                + (pose.degrees - last.degrees).to_radians().abs() * 0.5 * self.scale;
            if moved < QUANTUM_PX {
                pose = last;
            }
            let shift = MAX_SHIFT_SPEED * self.scale / fps as f32;
            let turn = MAX_DEGREES_SPEED / fps as f32;
            pose.dx = last.dx + (pose.dx - last.dx).clamp(-shift, shift);
            pose.dy = last.dy + (pose.dy - last.dy).clamp(-shift, shift);
            pose.degrees = last.degrees + (pose.degrees - last.degrees).clamp(-turn, turn);
        }
        self.last = Some((k, pose));
        pose
    }
}

/// The face, which moves rigidly: the ellipse across the head region's central FACE_W, from
/// FACE_TOP to FACE_BOTTOM of its height (for franck: the ears and the hair at their height,
/// the hairline to just below the chin, the mouth well inside).
const FACE_W: f32 = 0.84;
const FACE_TOP: f32 = 0.14;
const FACE_BOTTOM: f32 = 0.93;
/// Outside the face the mask falls smoothly to 0 at OUTER times the face ellipse (in the
/// background, the hair's edge and the neck), and linearly to 0 at the image's edges from
/// the face's extent, so no edge pixel moves and fetches stay in the image.
const OUTER: f32 = 1.8;
/// The largest the mask's slope along the displacement may get (its product with the
/// displacement): under 1 the warp is one-to-one; the motion is scaled down to keep it.
const FOLD: f32 = 0.7;
/// The mask's slopes are checked at every STEP-th pixel of its falloff, each way.
const STEP: usize = 2;

/// Below this displacement anywhere in the head (pixels) the frame is left as it is.
const STILL_PX: f32 = 0.05;

/// Moves the head by a similarity transform (a rotation about the head region's centre and
/// a shift) drawn through a mask: 1 over the face ellipse, which moves rigidly, mouth and
/// chin included, falling smoothly outside it into the background and the neck, which
/// stretch a little. Each pixel is displaced by the motion times the mask; the motion is
/// scaled down when the mask's slope times the displacement would exceed [`FOLD`], so the
/// warp stays one-to-one, and the image's edges never move.
pub struct HeadWarp {
    rect: Rect,
    width: usize,
    height: usize,
    /// The mask's bounding box: where it is not 0.
    area: Rect,
    /// The mask over `area` in 1/1024: 1024 moves with the head, 0 stays.
    mask_q: Vec<u16>,
    /// Per row of `area`, the columns where the mask is not 0 (first, last + 1).
    spans: Vec<(usize, usize)>,
    centre: (f32, f32),
    /// The largest displacement allowed, pixels.
    limit: f32,
    /// The farthest a point of the face is from the centre, pixels.
    radius: f32,
    /// Samples of the falloff: a point less the centre, and the mask's gradient there.
    slopes: Vec<[f32; 4]>,
    /// The farthest corner of `area` from the centre, pixels.
    far: f32,
    /// The last frame before and after the warp, and its pose (None when not warped).
    source: Vec<u8>,
    warped: Vec<u8>,
    drawn: Option<Pose>,
    /// Whether to draw eight pixels at a time with AVX2.
    avx2: bool,
}

/// The mask of a `width`×`height` image at pixel (x, y): 1 inside the ellipse of centre
/// (cx, cy) and semi-axes (a, b).
fn mask_at(
    x: f32,
    y: f32,
    (cx, cy, a, b): (f32, f32, f32, f32),
    width: usize,
    height: usize,
) -> f32 {
    let r = ((x - cx) / a).hypot((y - cy) / b);
    let radial = if r <= 1.0 {
        1.0
    } else if r >= OUTER {
        0.0
    } else {
        let t = (OUTER - r) / (OUTER - 1.0);
        t * t * (3.0 - 2.0 * t)
    };
    // Linear from an edge (0) to the face's extent (1).
    let ramp = |d: f32, to: f32| (d / to.max(1.0)).clamp(0.0, 1.0);
    let (w, h) = ((width - 1) as f32, (height - 1) as f32);
    radial * ramp(x, cx - a) * ramp(w - x, w - cx - a) * ramp(y, cy - b) * ramp(h - y, h - cy - b)
}

/// The ellipse the face moves rigidly inside, for a head in `rect`: centre x and y, half
/// width and half height, from the hairline to below the chin.
fn face_ellipse(rect: Rect) -> (f32, f32, f32, f32) {
    let (rw, rh) = (rect.width() as f32, rect.height() as f32);
    let (top, bottom) = (
        rect.y0 as f32 + FACE_TOP * rh,
        rect.y0 as f32 + FACE_BOTTOM * rh,
    );
    (
        (rect.x0 + rect.x1) as f32 / 2.0,
        (top + bottom) / 2.0,
        FACE_W * rw / 2.0,
        (bottom - top) / 2.0,
    )
}

impl HeadWarp {
    /// For a head in `rect` of a `width`×`height` model.
    pub fn new(rect: Rect, width: usize, height: usize) -> HeadWarp {
        debug_assert!(rect.x1 <= width && rect.y1 <= height);
        let centre = (
            (rect.x0 + rect.x1) as f32 / 2.0,
            (rect.y0 + rect.y1) as f32 / 2.0,
        );
        let face = face_ellipse(rect);
        let full: Vec<f32> = (0..width * height)
            .map(|i| mask_at((i % width) as f32, (i / width) as f32, face, width, height))
            .collect();
        let rows: Vec<usize> = (0..height)
            .filter(|&y| full[y * width..(y + 1) * width].iter().any(|&m| m > 0.0))
            .collect();
        let cols: Vec<usize> = (0..width)
            .filter(|&x| (0..height).any(|y| full[y * width + x] > 0.0))
            .collect();
        let area = match (rows.first(), rows.last(), cols.first(), cols.last()) {
            (Some(&y0), Some(&y1), Some(&x0), Some(&x1)) => Rect {
                x0,
                y0,
                x1: x1 + 1,
                y1: y1 + 1,
            },
            _ => Rect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            },
        };
        let mask_q: Vec<u16> = (area.y0..area.y1)
            .flat_map(|y| full[y * width + area.x0..y * width + area.x1].to_vec())
            .map(|m| (m * 1024.0).round() as u16)
            .collect();
        let spans = mask_q
            .chunks_exact(area.width().max(1))
            .map(|row| {
                let first = row.iter().position(|&m| m > 0).unwrap_or(0);
                let last = row.iter().rposition(|&m| m > 0).map_or(first, |l| l + 1);
                (first, last)
            })
            .collect();
        // The gradient by central differences, where the mask falls.
        let mut slopes = Vec::new();
        for y in (1..height - 1).step_by(STEP) {
            for x in (1..width - 1).step_by(STEP) {
                let m = full[y * width + x];
                let gx = (full[y * width + x + 1] - full[y * width + x - 1]) / 2.0;
                let gy = (full[(y + 1) * width + x] - full[(y - 1) * width + x]) / 2.0;
                if m < 1.0 && (gx != 0.0 || gy != 0.0) {
                    slopes.push([x as f32 - centre.0, y as f32 - centre.1, gx, gy]);
                }
            }
        }
        HeadWarp {
            rect,
            width,
            height,
            area,
            mask_q,
            spans,
            centre,
            limit: LIMIT * rect.height() as f32,
            // The face ellipse's farthest point from the centre, about.
            radius: (face.1 - centre.1).abs() + face.2.max(face.3),
            slopes,
            far: [
                (area.x0, area.y0),
                (area.x1, area.y0),
                (area.x0, area.y1),
                (area.x1, area.y1),
            ]
            .iter()
            .map(|&(x, y)| (x as f32 - centre.0).hypot(y as f32 - centre.1))
            .fold(0.0, f32::max),
            // A byte more than the image: the last pixel's texels are read four bytes at
            // a time.
            source: vec![0; width * height * 3 + 1],
            warped: Vec::new(),
            drawn: None,
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            avx2: false,
        }
    }

    /// Pixels per head height, the unit of the motion's amplitude.
    pub fn scale(&self) -> f32 {
        self.rect.height() as f32
    }

    /// The head's region.
    pub fn rect(&self) -> Rect {
        self.rect
    }

    /// Whether pixel (x, y) can move: the mask is not 0 there.
    pub fn moves(&self, x: usize, y: usize) -> bool {
        let a = self.area;
        x >= a.x0
            && x < a.x1
            && y >= a.y0
            && y < a.y1
            && self.mask_q[(y - a.y0) * a.width() + x - a.x0] > 0
    }

    /// The largest slope of the mask along the displacement of `pose` (shift and rotation
    /// as sine and cosine − 1): the warp is one-to-one while it is under 1.
    fn fold(&self, dx: f32, dy: f32, sin: f32, c1: f32) -> f32 {
        self.slopes
            .iter()
            .map(|&[px, py, gx, gy]| {
                gx * (dx + c1 * px - sin * py) + gy * (dy + c1 * py + sin * px)
            })
            .fold(0.0, f32::max)
    }

    /// The pose drawn: `pose` scaled down (rarely) to the limit and to keep the warp
    /// one-to-one.
    fn bounded(&self, pose: Pose) -> Pose {
        let reach = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.radius;
        let mut k = (self.limit / reach.max(f32::MIN_POSITIVE)).min(1.0);
        // The fold is about linear in the pose: scaled once, then checked again.
        for _ in 0..3 {
            let (sin, cos) = (pose.degrees * k).to_radians().sin_cos();
            let f = self.fold(pose.dx * k, pose.dy * k, sin, cos - 1.0);
            if f <= FOLD {
                break;
            }
            k *= FOLD / f * 0.99;
        }
        Pose {
            dx: pose.dx * k,
            dy: pose.dy * k,
            degrees: pose.degrees * k,
        }
    }

    /// Warps `frame` (RGB, the model's size) to `pose`. A frame of the same pose as the
    /// one before is drawn again only where its changes (the mouth, the eyes) reach: the
    /// rest is the last frame's, to the bit.
    pub fn apply(&mut self, pose: Pose, frame: &mut [u8]) {
        let reach = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.radius;
        if reach < STILL_PX {
            self.drawn = None;
            return;
        }
        let pose = self.bounded(pose);
        let (w, h) = (self.width, self.height);
        let n = w * h * 3;
        let whole = Rect {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        };
        if self.drawn != Some(pose) || frame.len() != n {
            self.source[..n].copy_from_slice(frame);
            self.draw(pose, frame, whole);
            self.warped.clear();
            self.warped.extend_from_slice(frame);
            self.drawn = Some(pose);
            return;
        }
        let Some(changed) = crate::color::changed(&self.source[..n], frame, w) else {
            frame.copy_from_slice(&self.warped);
            return;
        };
        let stride = w * 3;
        let rows = changed.y0 * stride..changed.y1 * stride;
        self.source[rows.clone()].copy_from_slice(&frame[rows]);
        // A pixel is fetched from at most this far: the shift, and the rotation at the
        // farthest corner of the moving area.
        let far = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.far;
        let d = far.ceil() as usize + 2;
        let clip = Rect {
            x0: changed.x0.saturating_sub(d),
            y0: changed.y0.saturating_sub(d),
            x1: (changed.x1 + d).min(w),
            y1: (changed.y1 + d).min(h),
        };
        frame.copy_from_slice(&self.warped);
        for y in clip.y0..clip.y1 {
            let span = y * stride + clip.x0 * 3..y * stride + clip.x1 * 3;
            frame[span.clone()].copy_from_slice(&self.source[span]);
        }
        self.draw(pose, frame, clip);
        for y in clip.y0..clip.y1 {
            let span = y * stride + clip.x0 * 3..y * stride + clip.x1 * 3;
            self.warped[span.clone()].copy_from_slice(&frame[span]);
        }
    }

    /// Draws the moving pixels of `frame` inside `clip` from the source, warped to `pose`;
    /// the rest of `frame` is left as it is.
    fn draw(&self, pose: Pose, frame: &mut [u8], clip: Rect) {
        let (dx, dy) = (pose.dx, pose.dy);
        let (sin, cos) = pose.degrees.to_radians().sin_cos();
        let w = self.width;
        let r = self.area;
        let rw = r.width();
        let (cx, cy) = self.centre;
        // Fixed point: positions in 1/256 px, the mask in 1/1024, products in i32 (the
        // motion is under 64 px, the image under 4096). A sample and its right and lower
        // neighbours stay in the image.
        let (hi_x, hi_y) = (
            ((w as i32 - 1) << 8) - 1,
            ((self.height as i32 - 1) << 8) - 1,
        );
        let stride = w * 3;
        let c1 = cos - 1.0;
        // Per pixel along a row, in 1/65536 px.
        let (c1q, sinq) = ((c1 * 65536.0) as i32, (sin * 65536.0) as i32);
        let (source, mask_q) = (&self.source, &self.mask_q);
        let (y0, y1) = (r.y0.max(clip.y0), r.y1.min(clip.y1));
        if y0 >= y1 {
            return;
        }
        // Each row is written from the copy alone. On one core: a frame's stages run
        // side by side in the pipeline (drawing, conversion, encoding), which keeps both
        // cores busier than sharing out each warp's rows and waiting for them.
        frame[y0 * stride..y1 * stride]
            .chunks_mut(stride)
            .zip(&self.spans[y0 - r.y0..y1 - r.y0])
            .enumerate()
            .for_each(|(j, (out, &(first, last)))| {
                let y = y0 + j;
                let py = y as f32 - cy;
                let px = (r.x0 + first) as f32 - cx;
                // The motion of a point, less the point (rotation about the centre, then
                // the shift), is affine along the row: started at the span's first pixel
                // in 1/65536 px and stepped, the same steps whatever part of the row is
                // drawn. Each pixel is fetched from there backwards.
                let mut ux = ((dx - sin * py + c1 * px) * 65536.0) as i32;
                let mut uy = ((dy + c1 * py + sin * px) * 65536.0) as i32;
                let from = first.max(clip.x0.saturating_sub(r.x0));
                let last = last.min(clip.x1.saturating_sub(r.x0));
                if from >= last {
                    return;
                }
                let skip = (from - first) as i32;
                ux += skip * c1q;
                uy += skip * sinq;
                let row = (y - r.y0) * rw;
                let mask = &mask_q[row + from..row + last];
                let x_first = r.x0 + from;
                let y8 = (y as i32) << 8;
                let row = Row {
                    x_first,
                    y8,
                    ux,
                    uy,
                    c1q,
                    sinq,
                    hi_x,
                    hi_y,
                    stride,
                };
                // Eight pixels at a time where the processor has AVX2, the same
                // arithmetic as below; the rest one by one.
                #[cfg(target_arch = "x86_64")]
                let done = if self.avx2 {
                    // SAFETY: AVX2 is there (checked when the warp was made); every
                    // fetch is in `source` (see `Row`).
                    unsafe { avx2::row(&row, mask, source, out) }
                } else {
                    0
                };
                #[cfg(not(target_arch = "x86_64"))]
                let done = 0;
                ux += done as i32 * c1q;
                uy += done as i32 * sinq;
                let x_first = x_first + done;
                for (i, &m) in mask[done..].iter().enumerate() {
                    let x = x_first + i;
                    let m = i32::from(m);
                    let sx = (((x as i32) << 8) - ((m * (ux >> 8)) >> 10)).clamp(0, hi_x);
                    let sy = (y8 - ((m * (uy >> 8)) >> 10)).clamp(0, hi_y);
                    ux += c1q;
                    uy += sinq;
                    let (ix, iy) = ((sx >> 8) as usize, (sy >> 8) as usize);
                    let (ax, ay) = ((sx & 255) as u32, (sy & 255) as u32);
                    let top = iy * stride + ix * 3;
                    let (t, b) = (
                        &source[top..top + 6],
                        &source[top + stride..top + stride + 6],
                    );
                    let o = &mut out[x * 3..x * 3 + 3];
                    for c in 0..3 {
                        let t = u32::from(t[c]) * (256 - ax) + u32::from(t[c + 3]) * ax;
                        let b = u32::from(b[c]) * (256 - ax) + u32::from(b[c + 3]) * ax;
                        o[c] = ((t * (256 - ay) + b * ay + (1 << 15)) >> 16) as u8;
                    }
                }
            });
    }
}

/// One row's span of a warp, in the fixed point of [`HeadWarp::draw`]: its first pixel
/// and row (y in 1/256 px), the motion at that pixel and its step per pixel (1/65536 px),
/// the largest sample positions (1/256 px), and the image's row stride in bytes. The
/// positions are clamped so that a sample, its right and its lower neighbours are in the
/// image, whose copy has a byte more after its last pixel.
struct Row {
    x_first: usize,
    y8: i32,
    ux: i32,
    uy: i32,
    c1q: i32,
    sinq: i32,
    hi_x: i32,
    hi_y: i32,
    stride: usize,
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Row;

    /// Draws the first multiple of eight pixels of `mask`'s span of `row` into `out`, as
    /// the scalar loop of [`super::HeadWarp::draw`] does, to the bit; how many.
    ///
    /// # Safety
    /// The processor must have AVX2, and `source` must hold every texel `row` can fetch:
    /// four bytes at a sample and at its right neighbour, in its row and the next.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row(row: &Row, mask: &[u16], source: &[u8], out: &mut [u8]) -> usize {
        let n = mask.len() / 8 * 8;
        if n == 0 {
            return 0;
        }
        // Safe to fetch: the largest sample is (hi_x, hi_y), whose lower right texel ends
        // four bytes after its start.
        let hi = (row.hi_y >> 8) as usize * row.stride + (row.hi_x >> 8) as usize * 3;
        assert!(hi + row.stride + 3 + 4 <= source.len());
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut ux = _mm256_add_epi32(
            _mm256_set1_epi32(row.ux),
            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(row.c1q)),
        );
        let mut uy = _mm256_add_epi32(
            _mm256_set1_epi32(row.uy),
            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(row.sinq)),
        );
        let (step_x, step_y) = (
            _mm256_set1_epi32(row.c1q * 8),
            _mm256_set1_epi32(row.sinq * 8),
        );
        let mut x8 = _mm256_slli_epi32(
            _mm256_add_epi32(_mm256_set1_epi32(row.x_first as i32), lanes),
            8,
        );
        let eight = _mm256_set1_epi32(8 << 8);
        let y8 = _mm256_set1_epi32(row.y8);
        let (zero, hi_x, hi_y) = (
            _mm256_setzero_si256(),
            _mm256_set1_epi32(row.hi_x),
            _mm256_set1_epi32(row.hi_y),
        );
        let (byte, full, half) = (
            _mm256_set1_epi32(255),
            _mm256_set1_epi32(256),
            _mm256_set1_epi32(1 << 15),
        );
        let (stride, three) = (_mm256_set1_epi32(row.stride as i32), _mm256_set1_epi32(3));
        let base = source.as_ptr() as *const i32;
        let mut texels = [0u32; 8];
        for (k, m) in mask[..n].chunks_exact(8).enumerate() {
            // SAFETY: eight u16 are read from a chunk of eight.
            let m = _mm256_cvtepu16_epi32(unsafe { _mm_loadu_si128(m.as_ptr() as *const __m128i) });
            let dx = _mm256_srai_epi32(_mm256_mullo_epi32(m, _mm256_srai_epi32(ux, 8)), 10);
            let dy = _mm256_srai_epi32(_mm256_mullo_epi32(m, _mm256_srai_epi32(uy, 8)), 10);
            let sx = _mm256_min_epi32(_mm256_max_epi32(_mm256_sub_epi32(x8, dx), zero), hi_x);
            let sy = _mm256_min_epi32(_mm256_max_epi32(_mm256_sub_epi32(y8, dy), zero), hi_y);
            ux = _mm256_add_epi32(ux, step_x);
            uy = _mm256_add_epi32(uy, step_y);
            x8 = _mm256_add_epi32(x8, eight);
            let (ax, ay) = (_mm256_and_si256(sx, byte), _mm256_and_si256(sy, byte));
            let (nx, ny) = (_mm256_sub_epi32(full, ax), _mm256_sub_epi32(full, ay));
            let top = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_srai_epi32(sy, 8), stride),
                _mm256_mullo_epi32(_mm256_srai_epi32(sx, 8), three),
            );
            let bottom = _mm256_add_epi32(top, stride);
            // SAFETY: every offset is at most `hi` (+ a row, + a pixel), checked above.
            let (tl, tr, bl, br) = unsafe {
                (
                    _mm256_i32gather_epi32::<1>(base, top),
                    _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(top, three)),
                    _mm256_i32gather_epi32::<1>(base, bottom),
                    _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(bottom, three)),
                )
            };
            let mut pixel = zero;
            for c in 0..3 {
                let shift = _mm_cvtsi32_si128(8 * c);
                let at = |t| _mm256_and_si256(_mm256_srl_epi32(t, shift), byte);
                let t = _mm256_add_epi32(
                    _mm256_mullo_epi32(at(tl), nx),
                    _mm256_mullo_epi32(at(tr), ax),
                );
                let b = _mm256_add_epi32(
                    _mm256_mullo_epi32(at(bl), nx),
                    _mm256_mullo_epi32(at(br), ax),
                );
                let o = _mm256_srli_epi32(
                    _mm256_add_epi32(
                        _mm256_add_epi32(_mm256_mullo_epi32(t, ny), _mm256_mullo_epi32(b, ay)),
                        half,
                    ),
                    16,
                );
                pixel = _mm256_or_si256(pixel, _mm256_sll_epi32(o, shift));
            }
            // SAFETY: eight u32 are written to an array of eight.
            unsafe { _mm256_storeu_si256(texels.as_mut_ptr() as *mut __m256i, pixel) };
            let x = (row.x_first + k * 8) * 3;
            for (o, p) in out[x..x + 24].chunks_exact_mut(3).zip(texels) {
                o.copy_from_slice(&p.to_le_bytes()[..3]);
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FPS: u32 = 25;
    const HEIGHT: f32 = 262.0;

    /// A voice of seed `seed`: phrases of syllables (a consonant of 1–3 frames, a vowel of
    /// 1–6) with pauses of 0.2–1.2 s between, for `frames` frames; silent throughout when
    /// `speaking` is false.
    fn voice(seed: u64, frames: usize, speaking: bool) -> Vec<Voice> {
        let mut rng = Rng::new(seed);
        let mut v = Vec::with_capacity(frames);
        while speaking && v.len() < frames {
            for _ in 0..(4 + (rng.uniform() * 14.0) as usize) {
                v.extend(std::iter::repeat_n(
                    Voice::Consonant,
                    1 + (rng.uniform() * 3.0) as usize,
                ));
                v.extend(std::iter::repeat_n(
                    Voice::Vowel,
                    1 + (rng.uniform() * 6.0) as usize,
                ));
            }
            v.extend(std::iter::repeat_n(
                Voice::Silent,
                5 + (rng.uniform() * 25.0) as usize,
            ));
        }
        v.resize(frames, Voice::Silent);
        v
    }

    fn run(seed: u64, amount: f32, voices: &[Voice]) -> Vec<Pose> {
        let mut m = HeadMotion::new(seed, amount, HEIGHT);
        voices
            .iter()
            .enumerate()
            .map(|(k, &v)| m.pose(k as u64, FPS, v))
            .collect()
    }

    fn sd(x: impl Iterator<Item = f32> + Clone) -> f64 {
        let n = x.clone().count() as f64;
        let mean = x.clone().map(f64::from).sum::<f64>() / n;
        (x.map(|v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// Translation SD (head heights, both axes), rotation SD (degrees), RMS translation
    /// speed (head heights a second) and the share of frames moving under 0.01 head
    /// heights a second (still).
    fn stats(poses: &[Pose]) -> (f64, f64, f64, f64) {
        let h = f64::from(HEIGHT);
        let t = sd(poses.iter().map(|p| p.dx)).hypot(sd(poses.iter().map(|p| p.dy))) / h;
        let r = sd(poses.iter().map(|p| p.degrees));
        let speeds: Vec<f64> = poses
            .windows(2)
            .map(|w| f64::from((w[1].dx - w[0].dx).hypot(w[1].dy - w[0].dy)) * f64::from(FPS) / h)
            .collect();
        let rms = (speeds.iter().map(|s| s * s).sum::<f64>() / speeds.len() as f64).sqrt();
        let still = speeds.iter().filter(|&&s| s < 0.01).count() as f64 / speeds.len() as f64;
        (t, r, rms, still)
    }

    #[test]
    fn the_same_seed_and_voice_give_the_same_motion_and_another_seed_another() {
        let voices = voice(1, 25 * 60, true);
        let a = run(5, 1.0, &voices);
        assert_eq!(a, run(5, 1.0, &voices));
        assert_ne!(a, run(6, 1.0, &voices));
        let idle = voice(1, 25 * 60, false);
        assert_eq!(run(5, 1.0, &idle), run(5, 1.0, &idle));
        assert_ne!(run(5, 1.0, &idle), run(6, 1.0, &idle));
    }

    #[test]
    fn no_motion_at_amount_zero() {
        for speaking in [true, false] {
            let poses = run(3, 0.0, &voice(2, 25 * 60, speaking));
            assert!(poses.iter().all(|p| *p == Pose::default()), "{speaking}");
        }
    }

    #[test]
    fn frame_steps_are_bounded_and_poses_within_the_warp_limit() {
        for seed in 0..6 {
            for speaking in [true, false] {
                let poses = run(seed, 1.0, &voice(seed + 10, 25 * 300, speaking));
                for w in poses.windows(2) {
                    let shift = MAX_SHIFT_SPEED * HEIGHT / FPS as f32 + 1e-3;
                    assert!((w[1].dx - w[0].dx).abs() <= shift, "{w:?}");
                    assert!((w[1].dy - w[0].dy).abs() <= shift, "{w:?}");
                    let turn = MAX_DEGREES_SPEED / FPS as f32 + 1e-3;
                    assert!((w[1].degrees - w[0].degrees).abs() <= turn, "{w:?}");
                }
                // Nods and drift come on top of the poses: the warp scales the few beyond
                // its limit down, which must stay rare.
                let beyond = poses
                    .iter()
                    .filter(|p| {
                        p.dx.hypot(p.dy) / HEIGHT + p.degrees.to_radians().abs() * 0.5 > LIMIT
                    })
                    .count();
                assert!(beyond * 50 < poses.len(), "{beyond} of {}", poses.len());
            }
        }
    }

    #[test]
    fn mostly_still_with_a_persons_range_speaking_and_at_rest() {
        // Over ten minutes of each of four seeds: the pose spreads about as the real
        // talker's (0.06 head heights and 4.6° speaking), livelier speaking than at rest,
        // and the head is still (under 0.01 head heights a second) most of the time.
        for seed in 0..4 {
            let (ts, rs, vs, still_s) = stats(&run(seed, 1.0, &voice(seed, 25 * 600, true)));
            let (ti, ri, vi, still_i) = stats(&run(seed, 1.0, &voice(seed, 25 * 600, false)));
            eprintln!(
                "seed {seed}: speaking {ts:.4} H {rs:.2}° {vs:.4} H/s still {still_s:.2}; \
                 rest {ti:.4} H {ri:.2}° {vi:.4} H/s still {still_i:.2}"
            );
            assert!((0.025..0.07).contains(&ts), "{ts}");
            assert!((1.8..5.0).contains(&rs), "{rs}");
            assert!((0.02..0.07).contains(&ti), "{ti}");
            assert!((1.4..5.0).contains(&ri), "{ri}");
            assert!(vs > vi, "{vs} {vi}");
            assert!((0.2..0.9).contains(&still_s), "{still_s}");
            assert!((0.5..0.95).contains(&still_i), "{still_i}");
        }
    }

    /// franck's head region in his 360×288 frame.
    fn franck() -> HeadWarp {
        let head = Rect {
            x0: 95,
            y0: 20,
            x1: 290,
            y1: 282,
        };
        HeadWarp::new(head, 360, 288)
    }

    /// A frame whose red is 0.6 x and green 0.8 y: bilinear sampling keeps it exact.
    fn ramps(w: usize, h: usize) -> Vec<u8> {
        (0..w * h)
            .flat_map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [(0.6 * x) as u8, (0.8 * y) as u8, 128]
            })
            .collect()
    }

    #[test]
    fn the_face_moves_rigidly_mouth_and_chin_included_and_the_edges_stay() {
        let mut warp = franck();
        let (w, h) = (360, 288);
        let pose = Pose {
            dx: 14.0,
            dy: -9.0,
            degrees: 4.0,
        };
        assert_eq!(
            warp.bounded(pose),
            pose,
            "a pose in the talker's range is drawn whole"
        );
        let before = ramps(w, h);
        let mut frame = before.clone();
        warp.apply(pose, &mut frame);
        let (sin, cos) = pose.degrees.to_radians().sin_cos();
        let (cx, cy) = warp.centre;
        let a = warp.area;
        // The mouth and the chin under it are inside the face: all of them moves with it.
        let mouth_and_chin = (175..240)
            .flat_map(|x| (195..240).map(move |y| (x, y)))
            .chain((180..210).flat_map(|x| (240..258).map(move |y| (x, y))));
        for (x, y) in mouth_and_chin {
            assert_eq!(
                warp.mask_q[(y - a.y0) * a.width() + x - a.x0],
                1024,
                "({x}, {y})"
            );
        }
        let mut rigid = 0;
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                let edge = x == 0 || y == 0 || x == w - 1 || y == h - 1;
                if edge || !warp.moves(x, y) {
                    assert_eq!(frame[i..i + 3], before[i..i + 3], "({x}, {y}) changed");
                }
                if !warp.moves(x, y) || warp.mask_q[(y - a.y0) * a.width() + x - a.x0] < 1024 {
                    continue;
                }
                // Fetched from the point the similarity takes here, less the motion.
                let (px, py) = (x as f32 - cx, y as f32 - cy);
                let sx = x as f32 - (pose.dx + (cos - 1.0) * px - sin * py);
                let sy = y as f32 - (pose.dy + (cos - 1.0) * py + sin * px);
                let (r, g) = (0.6 * sx, 0.8 * sy);
                assert!(
                    (f32::from(frame[i]) - r).abs() < 1.6
                        && (f32::from(frame[i + 1]) - g).abs() < 1.6,
                    "({x}, {y}): {:?} for {r} {g}",
                    &frame[i..i + 2]
                );
                rigid += 1;
            }
        }
        assert!(rigid > 25_000, "{rigid} pixels move rigidly");
    }

    #[test]
    fn a_held_pose_redraws_only_what_changed_and_draws_what_a_whole_warp_would() {
        let (w, h) = (360, 288);
        let pose = Pose {
            dx: 9.0,
            dy: -5.0,
            degrees: 2.5,
        };
        let first = ramps(w, h);
        // The next frame's mouth differs; then the eyes; then nothing.
        let mut mouth = first.clone();
        for y in 200..235 {
            for x in 170..230 {
                mouth[(y * w + x) * 3 + 2] = ((x * 7 + y * 3) % 256) as u8;
            }
        }
        let mut eyes = mouth.clone();
        eyes[(110 * w + 150) * 3..(110 * w + 250) * 3].fill(40);
        let mut held = franck();
        for next in [&first, &mouth, &eyes, &eyes] {
            let mut frame = next.clone();
            held.apply(pose, &mut frame);
            let mut whole = next.clone();
            franck().apply(pose, &mut whole);
            let diff = frame.iter().zip(&whole).position(|(a, b)| a != b);
            assert!(
                diff.is_none(),
                "a held pose drew another frame than a whole warp: pixel {:?}",
                diff.map(|i| (i / 3 % w, i / 3 / w))
            );
        }
        // And a new pose is drawn whole.
        let moved = Pose { dx: 9.5, ..pose };
        let mut frame = eyes.clone();
        held.apply(moved, &mut frame);
        let mut whole = eyes.clone();
        franck().apply(moved, &mut whole);
        assert!(frame == whole);
    }

    #[test]
    fn eight_pixels_at_a_time_draw_what_one_at_a_time_does() {
        let (w, h) = (360, 288);
        // Noise, so that every texel and weight counts.
        let mut rng = Rng::new(7);
        let frame: Vec<u8> = (0..w * h * 3)
            .map(|_| (rng.uniform() * 256.0) as u8)
            .collect();
        let mut one = franck();
        one.avx2 = false;
        let mut eight = franck();
        if !eight.avx2 {
            eprintln!("no AVX2 here: one pixel at a time only");
            return;
        }
        for k in 0..40 {
            let pose = Pose {
                dx: 30.0 * (rng.uniform() as f32 - 0.5),
                dy: 24.0 * (rng.uniform() as f32 - 0.5),
                degrees: 8.0 * (rng.uniform() as f32 - 0.5),
            };
            let (mut a, mut b) = (frame.clone(), frame.clone());
            one.apply(pose, &mut a);
            eight.apply(pose, &mut b);
            assert!(a != frame, "pose {k} drew nothing");
            let diff = a.iter().zip(&b).position(|(a, b)| a != b);
            assert!(
                diff.is_none(),
                "pose {k} {pose:?}: pixel {:?}",
                diff.map(|i| (i / 3 % w, i / 3 / w))
            );
        }
    }

    #[test]
    fn large_poses_are_scaled_down_so_the_warp_stays_one_to_one() {
        let warp = franck();
        let (w, h) = (360, 288);
        let (cx, cy) = warp.centre;
        let face = face_ellipse(warp.rect);
        let mask: Vec<f32> = (0..w * h)
            .map(|i| mask_at((i % w) as f32, (i / w) as f32, face, w, h))
            .collect();
        let mut scaled = 0;
        for (dx, dy, degrees) in [
            (60.0, 0.0, 0.0),
            (-60.0, 0.0, 0.0),
            (0.0, 40.0, 0.0),
            (0.0, -40.0, 0.0),
            (30.0, -30.0, 8.0),
            (-25.0, 25.0, -8.0),
            (0.0, 0.0, 12.0),
        ] {
            let pose = warp.bounded(Pose { dx, dy, degrees });
            eprintln!("({dx}, {dy}, {degrees}) drawn as {pose:?}");
            scaled += usize::from(pose.dx != dx || pose.dy != dy || pose.degrees != degrees);
            let (sin, cos) = pose.degrees.to_radians().sin_cos();
            // Where each pixel is fetched from, and the fetch map's Jacobian by differences.
            let fetch = |x: usize, y: usize| {
                let (px, py) = (x as f32 - cx, y as f32 - cy);
                let m = mask[y * w + x];
                (
                    x as f32 - m * (pose.dx + (cos - 1.0) * px - sin * py),
                    y as f32 - m * (pose.dy + (cos - 1.0) * py + sin * px),
                )
            };
            let mut least = f32::MAX;
            for y in 0..h - 1 {
                for x in 0..w - 1 {
                    let (f, fx, fy) = (fetch(x, y), fetch(x + 1, y), fetch(x, y + 1));
                    let det = (fx.0 - f.0) * (fy.1 - f.1) - (fx.1 - f.1) * (fy.0 - f.0);
                    least = least.min(det);
                    assert!((0.0..w as f32).contains(&f.0) && (0.0..h as f32).contains(&f.1));
                }
            }
            assert!(least > 0.2, "{pose:?}: Jacobian down to {least}");
        }
        assert!(
            scaled >= 5,
            "only {scaled} of the large poses were scaled down"
        );
    }

    #[test]
    fn a_phrase_start_moves_the_head_and_a_long_silence_holds_it() {
        // Silent for 3 s with motion 1 at rest... then the voice: a move starts at once.
        let mut m = HeadMotion::new(9, 1.0, HEIGHT);
        for k in 0..10 {
            m.pose(k, FPS, Voice::Silent);
        }
        assert!(m.shift.is_none() || m.shift.is_some_and(|e| e.done(10)));
        m.pose(10, FPS, Voice::Consonant);
        assert!(m.shift.is_some_and(|e| e.start == 10));
    }
}
