//! Head motion with a person's character: mostly still, with occasional shifts to a new
//! pose and nods while speaking, tied to the voice (a phrase's start, its long vowels, the
//! pause after it), and slower shifts and occasional glances at rest, over a faint drift.
//! Each event is a smooth move (minimum jerk) to a new pose, then a hold; a nod goes there
//! and back. Drawn by moving the face rigidly, forehead to chin, with a falloff outside it
//! into the background and the neck, so the image's edges stay where they are.

use std::f64::consts::TAU;

use super::Rng;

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
