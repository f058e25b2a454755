//! Lip sync (paper §5): the viseme transition stream. Each phone's viseme is reached at
//! the phone's midpoint; a transition runs from one midpoint to the next (a diphone);
//! frame k, at time k/fps, shows the transition containing its time at
//! α = (t − start) / duration. Frame times come from the frame index, never from a sum.
//!
//! With coarticulation (after Cohen & Massaro's dominance functions), each keyframe
//! instead pulls on the mouth with a strength that falls off with the distance from its
//! time, over a reach that grows with its phone's length: a frame mixes the visemes of the
//! keyframes around it by their pulls. Short phones undershoot, neighbours blend, and the
//! closures (m, b, p) and pauses, which pull far harder, still reach their targets.

pub mod export;
mod plan;
mod trajectory;

use std::collections::VecDeque;

use crate::phoneme::{Class, Phoneme};
use crate::speech::Utterance;

/// The moment a viseme is fully shown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keyframe {
    /// Seconds from the start of the stream.
    pub time: f64,
    pub viseme: usize,
    /// How hard it pulls the mouth to its viseme, with coarticulation.
    pub strength: f64,
    /// Seconds over which its pull falls to 1/e, with coarticulation.
    pub reach: f64,
    /// With coarticulation, the share of its pull that goes to another viseme instead,
    /// the neutral vowel: a vowel's undershoot.
    pub undershoot: Option<(usize, f64)>,
}

/// How the mouth goes from viseme to viseme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Coarticulation {
    /// The paper's: every viseme reached in full, a morph between two at a time.
    None,
    /// Dominance functions: several visemes mixed, short phones undershooting.
    Dominance,
    /// Trajectories solved per sentence: every phone a target with its own tolerance,
    /// the smoothest path that meets them (see [`plan`]).
    #[default]
    Trajectory,
}

/// Up to three visemes and their weights (summing to 1), the heaviest first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mix {
    pub visemes: [usize; 3],
    pub weights: [f32; 3],
}

/// What one frame shows: the morph from viseme `from` to viseme `to` at `alpha`, or, with
/// coarticulation, the mix of several (`from`, `to` and `alpha` then name its two heaviest).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub index: u64,
    pub from: usize,
    pub to: usize,
    pub alpha: f32,
    pub mix: Option<Mix>,
}

// Tuned with `cargo bench --bench lips` (dlib's landmarks on ten sentences) and by eye:
// jitter 0.018 of the inter-ocular distance a frame against 0.040 without coarticulation,
// every closure shut. Pauses and closures pull hard but briefly beyond what they hold,
// and the trajectory must meet them; the vowels between give way to its smoothness and
// undershoot towards the neutral vowel. The price: a short vowel between two closures
// barely opens ("Mama made a pie for Bob": 0.009 IOD, whatever the smoothing between 0.035
// and 0.05 s), where the paper's full visemes open it to 0.2; a longer smoothing (0.06 s)
// shuts the rest too.
/// The pull of a pause or a closure, against 1 for any other phone.
const STRONG: f64 = 6.0;
/// A keyframe's reach as a share of its phone's length, and its bounds in seconds.
const REACH_SHARE: f64 = 1.25;
const REACH_MIN: f64 = 0.05;
const REACH_MAX: f64 = 0.25;
/// The reach of a pause's or a closure's pull beyond the span it holds.
const HOLD_REACH: f64 = 0.03;
/// With coarticulation, a closure (m, b, p) holds over its middle 30 %.
const CLOSURE: f64 = 0.35;
/// How far from a frame's time keyframes are counted: beyond, their pull is negligible
/// (e^-11 at five reaches).
const HORIZON: f64 = 5.0 * REACH_MAX;
/// A third viseme lighter than this share of the mix is left out.
const MINOR: f64 = 0.05;
/// The lip dominance of the alveolars and of the velars (with /h/ and /y/).
const ALVEOLAR: f64 = 0.35;
const VELAR: f64 = 0.25;
/// The trajectory's smoothing length in seconds (λ = (SMOOTHING · fps)⁴ per frame), and
/// the window each side of a frame it is solved over, in smoothing lengths.
const SMOOTHING: f64 = 0.05;
const SMOOTHING_WINDOW: f64 = 5.0;
/// The confidence of a target the lips must meet (a closure, a pause), against 1: frames
/// around a hold, by this share of its span each side, and frames a hold pulls this hard.
const CERTAIN: f64 = 1e3;
const HOLD_MARGIN: f64 = 0.67;
const PULLED: f64 = 0.95;
/// A vowel's undershoot: the share of its pull that goes to the neutral vowel, from
/// FULL seconds long and for the shortest. Real lips seldom reach the extremes visemes are
/// chosen for: the clip's talker opens to about 0.20 IOD, his widest frame (aa) to 0.33.
const UNDERSHOOT_LONG: f64 = 0.45;
const UNDERSHOOT_SHORT: f64 = 0.6;
const FULL: f64 = 0.2;
/// A mix whose heaviest weight reaches this shows that viseme alone.
const SNAP: f32 = 0.97;

/// How hard a phone pulls the lips to its viseme, against 1 for a vowel (Cohen &
/// Massaro give each segment its own dominance per articulator). The lips make /f v/ and
/// round for /w r sh/, so those pull like vowels; the tongue makes the alveolars and the
/// back of the mouth the velars and /h/, and the lips there mostly keep the shape of the
/// vowels around them — the mouth does not close for the /t/ of "a tap".
fn lip_dominance(phoneme: Phoneme) -> f64 {
    use Phoneme::*;
    match phoneme {
        F | V => 2.0,
        W | R | Sh | Zh | Ch | Jh => 1.0,
        Th | Dh => 0.6,
        T | D | N | L | S | Z => ALVEOLAR,
        K | G | Ng | H | Y => VELAR,
        _ => 1.0,
    }
}

/// The share of a vowel's pull that goes to the neutral vowel (schwa) for a vowel of
/// `length` seconds: the shorter the vowel, the less of the way the jaw goes.
fn undershoot(length: f64) -> f64 {
    let short = ((FULL - length) / FULL).clamp(0.0, 1.0);
    UNDERSHOOT_LONG + short * (UNDERSHOOT_SHORT - UNDERSHOOT_LONG)
}

/// Which viseme (or, for a diphthong without one, which two) a phoneme shows.
pub type VisemeMap<'a> = &'a dyn Fn(Phoneme) -> (usize, Option<usize>);

/// The keyframes of one utterance, in time order. Beyond the paper's one keyframe per
/// phone midpoint: a pause holds the silence viseme over its middle half (so the lips
/// close and stay closed between sentences rather than drifting through them); /m/, /b/
/// and /p/ hold the closed lips over 80 % of the phone (30 % with coarticulation, whose
/// neighbours blend into the rest), as real lips do — reached only at
/// the midpoint, a 70 ms closure often falls between two frames at 25 fps and is never
/// seen; a diphthong without its own viseme glides between two, reached at a quarter and
/// three quarters of its length.
pub fn keyframes(
    utterance: &Utterance,
    map: VisemeMap,
    coarticulation: Coarticulation,
) -> Vec<Keyframe> {
    let closure = match coarticulation {
        Coarticulation::None => 0.1,
        Coarticulation::Dominance | Coarticulation::Trajectory => CLOSURE,
    };
    let offset = utterance.start();
    let neutral = map(Phoneme::Schwa).0;
    let mut keys = Vec::with_capacity(utterance.phones.len() + 4);
    for phone in &utterance.phones {
        let (start, end) = (offset + phone.start, offset + phone.end);
        let length = end - start;
        let at = |fraction: f64| start + fraction * length;
        let reach = (REACH_SHARE * length).clamp(REACH_MIN, REACH_MAX);
        let undershoot = (coarticulation == Coarticulation::Dominance
            && matches!(phone.phoneme.class(), Class::Monophthong | Class::Diphthong)
            && phone.phoneme != Phoneme::Schwa)
            .then(|| (neutral, undershoot(length)));
        let mut key = |fraction: f64, viseme: usize, strength: f64, reach: f64| {
            keys.push(Keyframe {
                time: at(fraction),
                viseme,
                strength,
                reach,
                undershoot,
            })
        };
        match (phone.phoneme, map(phone.phoneme)) {
            (Phoneme::Silence, (v, _)) => {
                key(0.25, v, STRONG, HOLD_REACH.max(reach / 4.0));
                key(0.75, v, STRONG, HOLD_REACH.max(reach / 4.0));
            }
            (Phoneme::M | Phoneme::B | Phoneme::P, (v, _)) => {
                key(closure, v, STRONG, HOLD_REACH);
                key(1.0 - closure, v, STRONG, HOLD_REACH);
            }
            (p, (v, None)) => key(0.5, v, lip_dominance(p), reach),
            (p, (a, Some(b))) => {
                key(0.25, a, lip_dominance(p), reach / 2.0);
                key(0.75, b, lip_dominance(p), reach / 2.0);
            }
        }
    }
    keys
}

/// The frames of a stream whose utterances arrive one after another: frames are handed
/// out as soon as the keyframes around their times are known, and the stream ends with
/// exactly ⌈duration × fps⌉ frames. Holds only the keyframes still ahead.
#[derive(Debug)]
pub struct Lipsync {
    fps: u32,
    keys: VecDeque<Keyframe>,
    next: u64,
    total: Option<u64>,
    coarticulation: Coarticulation,
    /// The trajectory solver's matrix, reused.
    scratch: trajectory::Factor,
    /// With [`Coarticulation::Trajectory`]: the plan, and the viseme weights of the
    /// frames from `next` on that it has solved.
    planner: Option<plan::Planner>,
    planned: VecDeque<Vec<(usize, f64)>>,
}

impl Lipsync {
    /// A stream at `fps` frames a second that starts at rest on `silence`, morphing as
    /// the paper does (see [`Lipsync::coarticulated`]).
    pub fn new(fps: u32, silence: usize) -> Lipsync {
        assert!(fps > 0, "a frame rate of zero");
        let mut keys = VecDeque::new();
        keys.push_back(Keyframe {
            time: 0.0,
            viseme: silence,
            strength: STRONG,
            reach: REACH_MIN,
            undershoot: None,
        });
        Lipsync {
            fps,
            keys,
            next: 0,
            total: None,
            coarticulation: Coarticulation::None,
            scratch: trajectory::Factor::default(),
            planner: None,
            planned: VecDeque::new(),
        }
    }

    /// The same stream with `coarticulation`.
    pub fn coarticulated(mut self, coarticulation: Coarticulation) -> Lipsync {
        self.coarticulation = coarticulation;
        self.planner = (coarticulation == Coarticulation::Trajectory)
            .then(|| plan::Planner::new(self.fps, self.keys[0].viseme));
        self
    }

    pub fn fps(&self) -> u32 {
        self.fps
    }

    /// The time of frame `index`, in seconds.
    pub fn frame_time(&self, index: u64) -> f64 {
        index as f64 / f64::from(self.fps)
    }

    /// The number of frames for `duration` seconds: ⌈duration × fps⌉.
    pub fn frame_count(&self, duration: f64) -> u64 {
        // A hair of tolerance so that an exact multiple is not rounded up by float error.
        (duration * f64::from(self.fps) - 1e-9).ceil().max(0.0) as u64
    }

    /// Adds the keyframes of the next utterance (which starts where the last one ended).
    pub fn push(&mut self, utterance: &Utterance, map: VisemeMap) {
        if let Some(planner) = &mut self.planner {
            let first = self.next + self.planned.len() as u64;
            self.planned.extend(planner.plan(utterance, map, first));
            return;
        }
        let last = self.keys.back().map_or(0.0, |k| k.time);
        // Keyframes never go back in time, even if Festival's times overlap a little.
        self.keys.extend(
            keyframes(utterance, map, self.coarticulation)
                .into_iter()
                .map(|mut k| {
                    k.time = k.time.max(last);
                    k
                }),
        );
    }

    /// Declares the stream over after `duration` seconds (the length of the audio).
    pub fn finish(&mut self, duration: f64) {
        self.total = Some(self.frame_count(duration));
    }

    /// The next frame, or `None` when it needs the next utterance (or the stream is over).
    pub fn next_frame(&mut self) -> Option<Frame> {
        if self.total.is_some_and(|total| self.next >= total) {
            return None;
        }
        match self.coarticulation {
            Coarticulation::Dominance => return self.next_mixed(),
            Coarticulation::Trajectory => return self.next_planned(),
            Coarticulation::None => {}
        }
        let t = self.frame_time(self.next);
        // Drop keyframes wholly behind us, keeping the one at or before t.
        while self.keys.len() > 1 && self.keys[1].time <= t {
            self.keys.pop_front();
        }
        let current = *self.keys.front()?;
        let frame = match self.keys.get(1) {
            Some(next) => {
                let span = next.time - current.time;
                let alpha = if span > 0.0 {
                    ((t - current.time) / span).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                Frame {
                    index: self.next,
                    from: current.viseme,
                    to: next.viseme,
                    alpha: alpha as f32,
                    mix: None,
                }
            }
            // Past the last keyframe: only once the stream is over do we know it holds.
            None if self.total.is_some() => Frame {
                index: self.next,
                from: current.viseme,
                to: current.viseme,
                alpha: 0.0,
                mix: None,
            },
            None => return None,
        };
        self.next += 1;
        Some(frame)
    }

    /// The next frame with coarticulation: each frame of a window around it gets the mix
    /// the keyframes within [`HORIZON`] of its time pull towards, and the mix shown is the
    /// smoothed trajectory through them (see [`trajectory`]), once all of them are known.
    fn next_mixed(&mut self) -> Option<Frame> {
        let fps = f64::from(self.fps);
        let window = (SMOOTHING_WINDOW * SMOOTHING * fps).ceil() as u64;
        let t = self.frame_time(self.next);
        let ahead = window as f64 / fps + HORIZON;
        let known = self.keys.back().is_some_and(|k| k.time >= t + ahead);
        if !known && self.total.is_none() {
            return None;
        }
        while self.keys.len() > 1 && self.keys[1].time < t - ahead {
            self.keys.pop_front();
        }
        let first = self.next.saturating_sub(window);
        let mut last = self.next + window;
        if let Some(total) = self.total {
            last = last.min(total.saturating_sub(1)).max(self.next);
        }
        let len = (last - first + 1) as usize;
        let mut visemes: Vec<usize> = Vec::new();
        let mut channels: Vec<Vec<f64>> = Vec::new();
        let mut confidence = Vec::with_capacity(len);
        let mut held = None;
        for (k, f) in (first..=last).enumerate() {
            let target = self.target(self.frame_time(f));
            confidence.push(target.confidence);
            if f == self.next {
                held = target.held;
            }
            for (v, share) in target.shares {
                let c = match visemes.iter().position(|&x| x == v) {
                    Some(c) => c,
                    None => {
                        visemes.push(v);
                        channels.push(vec![0.0; len]);
                        visemes.len() - 1
                    }
                };
                channels[c][k] = share;
            }
        }
        let mut pulls: Vec<(usize, f64)> = match held {
            Some(v) => vec![(v, 1.0)],
            None => {
                let lambda = (SMOOTHING * fps).powi(4);
                trajectory::smooth(&confidence, lambda, &mut channels, &mut self.scratch);
                let at = (self.next - first) as usize;
                visemes
                    .iter()
                    .zip(&channels)
                    .map(|(&v, y)| (v, y[at].max(0.0)))
                    .filter(|p| p.1 > 0.0)
                    .collect()
            }
        };
        if pulls.is_empty() {
            pulls.push((visemes.first().copied().unwrap_or(0), 1.0));
        }
        Some(self.show(pulls))
    }

    /// The next frame of a solved plan: the weights it planned for the frame, or, past
    /// the plan once the stream is over, the weights the path ended on.
    fn next_planned(&mut self) -> Option<Frame> {
        let pulls = match self.planned.pop_front() {
            Some(pulls) => pulls,
            None if self.total.is_some() => self.planner.as_ref()?.last().to_vec(),
            None => return None,
        };
        Some(self.show(pulls))
    }

    /// The frame showing viseme weights `pulls` (at least one), and the stream one on.
    fn show(&mut self, mut pulls: Vec<(usize, f64)>) -> Frame {
        if pulls.is_empty() {
            pulls.push((self.keys[0].viseme, 1.0));
        }
        pulls.sort_by(|a, b| b.1.total_cmp(&a.1));
        // At most three visemes, and a third of little weight (it costs a third more work
        // and shows nothing) left out, both without a jump from frame to frame: the third
        // shows only by what it has over the fourth and over a minor share, so it fades
        // to nothing before another takes its place or it goes.
        let fourth = pulls.get(3).map_or(0.0, |p| p.1);
        pulls.truncate(3);
        let all: f64 = pulls.iter().map(|p| p.1).sum();
        if let Some(third) = pulls.get_mut(2) {
            third.1 = (third.1 - fourth - MINOR * all).max(0.0);
            if third.1 == 0.0 {
                pulls.truncate(2);
            }
        }
        let total: f64 = pulls.iter().map(|p| p.1).sum();
        let mut mix = Mix {
            visemes: [pulls[0].0; 3],
            weights: [0.0; 3],
        };
        if total > 0.0 && pulls[0].1 / total < f64::from(SNAP) {
            for (i, (v, p)) in pulls.iter().enumerate() {
                mix.visemes[i] = *v;
                mix.weights[i] = (p / total) as f32;
            }
        } else {
            mix.weights[0] = 1.0;
        }
        let (w0, w1) = (mix.weights[0], mix.weights[1]);
        let frame = Frame {
            index: self.next,
            from: mix.visemes[0],
            to: mix.visemes[1],
            alpha: if w0 + w1 > 0.0 { w1 / (w0 + w1) } else { 0.0 },
            mix: Some(mix),
        };
        self.next += 1;
        frame
    }

    /// What the keyframes around time `t` pull the mouth towards.
    fn target(&self, t: f64) -> Target {
        // Between the two keyframes of a closure or a pause, that viseme holds alone. The
        // keyframes are in time order: none after t can start such a pair.
        let held = self
            .keys
            .iter()
            .zip(self.keys.iter().skip(1))
            .take_while(|(a, _)| a.time <= t)
            .find(|(a, b)| t <= b.time && a.viseme == b.viseme && a.strength >= STRONG)
            .map(|(a, _)| a.viseme);
        if let Some(v) = held {
            return Target {
                shares: vec![(v, 1.0)],
                confidence: CERTAIN,
                held,
            };
        }
        let mut shares: Vec<(usize, f64)> = Vec::with_capacity(4);
        let (mut all, mut strong) = (0.0, 0.0);
        for k in self
            .keys
            .iter()
            .skip_while(|k| k.time < t - HORIZON)
            .take_while(|k| k.time <= t + HORIZON)
        {
            let d = (t - k.time).abs() / k.reach;
            let pull = k.strength * (-d * d.sqrt()).exp();
            all += pull;
            if k.strength >= STRONG {
                strong += pull;
            }
            let (own, other) = match k.undershoot {
                Some((v, share)) => (pull * (1.0 - share), Some((v, pull * share))),
                None => (pull, None),
            };
            for (v, pull) in std::iter::once((k.viseme, own)).chain(other) {
                match shares.iter_mut().find(|(x, _)| *x == v) {
                    Some((_, p)) => *p += pull,
                    None => shares.push((v, pull)),
                }
            }
        }
        if all > 0.0 {
            for s in &mut shares {
                s.1 /= all;
            }
        }
        // Where a closure or a pause pulls hardest the lips must get there: its target
        // is certain, and the smoothing bends only the phones between. Holds beyond the
        // horizon are not looked at, so a frame costs the same however long the utterance.
        let near_hold = self
            .keys
            .iter()
            .zip(self.keys.iter().skip(1))
            .take_while(|(a, _)| a.time <= t + HORIZON)
            .any(|(a, b)| {
                let margin = HOLD_MARGIN * (b.time - a.time);
                a.viseme == b.viseme
                    && a.strength >= STRONG
                    && a.time - margin <= t
                    && t <= b.time + margin
            });
        let confidence = if near_hold || (all > 0.0 && strong / all >= PULLED) {
            CERTAIN
        } else {
            1.0
        };
        Target {
            shares,
            confidence,
            held: None,
        }
    }
}

/// A frame's wish before smoothing: the visemes pulling at it by share (summing to 1), how
/// certain it is, and the viseme held alone if a closure or a pause holds there.
struct Target {
    shares: Vec<(usize, f64)>,
    confidence: f64,
    held: Option<usize>,
}

/// Every frame of a finished set of utterances (their offsets already set), for tests
/// and exports.
pub fn frames(utterances: &[Utterance], map: VisemeMap, silence: usize, fps: u32) -> Vec<Frame> {
    frames_of(Lipsync::new(fps, silence), utterances, map)
}

/// Every frame of `utterances` from the stream `sync`.
pub fn frames_of(mut sync: Lipsync, utterances: &[Utterance], map: VisemeMap) -> Vec<Frame> {
    let mut out = Vec::new();
    let mut duration = 0.0;
    for u in utterances {
        sync.push(u, map);
        out.extend(std::iter::from_fn(|| sync.next_frame()));
        duration = u.start() + u.duration();
    }
    sync.finish(duration);
    out.extend(std::iter::from_fn(|| sync.next_frame()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::speech::test_utterance as utterance;

    /// Visemes: 0 silence, 1 for m, 2 for aa, 3 for i, 4 the neutral vowel (schwa); "ai"
    /// glides from 2 to 3.
    fn map(p: Phoneme) -> (usize, Option<usize>) {
        match p {
            Phoneme::Silence => (0, None),
            Phoneme::M => (1, None),
            Phoneme::Aa => (2, None),
            Phoneme::I => (3, None),
            Phoneme::Ai => (2, Some(3)),
            Phoneme::Schwa => (4, None),
            _ => (0, None),
        }
    }

    /// Whether `frame` shows viseme `v` itself (at either end of its transition).
    fn shows(frame: &Frame, v: usize) -> bool {
        (frame.from == v && (frame.alpha < 1e-4 || frame.to == v))
            || (frame.to == v && frame.alpha > 1.0 - 1e-4)
    }

    #[test]
    fn visemes_are_reached_at_phone_midpoints() {
        let u = utterance(
            &[
                ("sil", 0.0, 0.2),
                ("m", 0.2, 0.3),
                ("aa", 0.3, 0.5),
                ("sil", 0.5, 0.7),
            ],
            0,
        );
        let keys = keyframes(&u, &map, Coarticulation::None);
        let times: Vec<(f64, usize)> = keys
            .iter()
            .map(|k| ((k.time * 1e6).round() / 1e6, k.viseme))
            .collect();
        assert_eq!(
            times,
            [
                (0.05, 0),
                (0.15, 0),
                (0.21, 1),
                (0.29, 1),
                (0.4, 2),
                (0.55, 0),
                (0.65, 0)
            ]
        );
        let f = frames(&[u], &map, 0, 100);
        // The lips stay closed over m (0.21–0.29 s); frame 33 is a third of m → aa.
        for frame in &f[21..=29] {
            assert!(shows(frame, 1), "{frame:?}");
        }
        assert_eq!((f[33].from, f[33].to), (1, 2));
        assert!((f[33].alpha - 4.0 / 11.0).abs() < 1e-4, "{:?}", f[33]);
        // Leading and trailing silence show the silence viseme.
        assert_eq!((f[0].from, f[0].to), (0, 0));
        assert_eq!((f[69].from, f[69].to), (0, 0));
    }

    #[test]
    fn frame_count_is_the_ceiling_of_duration_times_fps() {
        let u = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 1.003)], 0);
        assert_eq!(frames(std::slice::from_ref(&u), &map, 0, 25).len(), 26); // 1.003 s × 25 = 25.075
        let exact = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 1.0)], 0);
        assert_eq!(frames(&[exact], &map, 0, 25).len(), 25);
        let sync = Lipsync::new(30, 0);
        assert_eq!(sync.frame_count(0.0), 0);
        assert_eq!(sync.frame_count(1.0 / 30.0), 1);
    }

    #[test]
    fn indices_are_consecutive_and_alphas_in_range() {
        let a = utterance(
            &[
                ("sil", 0.0, 0.21),
                ("m", 0.21, 0.33),
                ("ai", 0.33, 0.61),
                ("sil", 0.61, 0.8),
            ],
            0,
        );
        let b = utterance(
            &[("sil", 0.0, 0.2), ("i", 0.2, 0.37), ("sil", 0.37, 0.5)],
            800,
        );
        let f = frames(&[a, b], &map, 0, 24);
        assert_eq!(f.len(), 32); // 1.3 s × 24 = 31.2
        for (k, frame) in f.iter().enumerate() {
            assert_eq!(frame.index, k as u64);
            assert!((0.0..=1.0).contains(&frame.alpha), "{frame:?}");
        }
        // The diphthong glides from aa (2) to i (3) inside its phone.
        assert!(f.iter().any(|fr| fr.from == 2 && fr.to == 3));
    }

    #[test]
    fn continuity_across_sentences() {
        // Two utterances back to back, the second at offset 0.8 s: frames on both sides
        // of the join follow one timeline, with no repeated or skipped index.
        let a = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 0.6), ("sil", 0.6, 0.8)], 0);
        let b = utterance(
            &[("sil", 0.0, 0.2), ("m", 0.2, 0.4), ("sil", 0.4, 0.6)],
            800,
        );
        let joined = frames(&[a.clone(), b.clone()], &map, 0, 50);
        assert_eq!(joined.len(), 70);
        // Around the join (0.8 s) the face rests on silence.
        for frame in &joined[38..44] {
            assert_eq!((frame.from, frame.to), (0, 0), "{frame:?}");
        }
        // m's midpoint is at 0.8 + 0.3 = 1.1 s: frame 55 shows m exactly.
        assert!(shows(&joined[55], 1), "{:?}", joined[55]);
    }

    #[test]
    fn no_drift_over_an_hour() {
        // Frame k's time is k / fps however many frames came before.
        let mut sync = Lipsync::new(30, 0);
        let hour = utterance(&[("sil", 0.0, 1800.0), ("aa", 1800.0, 3600.0)], 0);
        sync.push(&hour, &map);
        sync.finish(3600.0);
        let mut last = None;
        while let Some(f) = sync.next_frame() {
            last = Some(f);
        }
        let last = last.unwrap();
        assert_eq!(last.index, 107_999);
        assert_eq!(sync.frame_time(108_000), 3600.0);
        // The aa keyframe is at 2700 s: frame 81,000 shows it exactly.
        let mut again = Lipsync::new(30, 0);
        again.push(&hour, &map);
        again.finish(3600.0);
        let f = std::iter::from_fn(|| again.next_frame())
            .find(|f| f.index == 81_000)
            .unwrap();
        assert!(shows(&f, 2), "{f:?}");
    }

    /// The weight of viseme `v` in `frame`'s mix.
    fn weight(frame: &Frame, v: usize) -> f32 {
        let mix = frame.mix.expect("a coarticulated frame");
        mix.visemes
            .iter()
            .zip(mix.weights)
            .filter(|(x, _)| **x == v)
            .map(|(_, w)| w)
            .sum()
    }

    fn coarticulated(utterances: &[Utterance], fps: u32) -> Vec<Frame> {
        let sync = Lipsync::new(fps, 0).coarticulated(Coarticulation::Dominance);
        frames_of(sync, utterances, &map)
    }

    #[test]
    fn with_coarticulation_short_phones_undershoot_and_closures_still_close() {
        // A 40 ms i between two long aa, then a 70 ms m, then a pause.
        let u = utterance(
            &[
                ("sil", 0.0, 0.3),
                ("aa", 0.3, 0.5),
                ("i", 0.5, 0.54),
                ("aa", 0.54, 0.74),
                ("m", 0.74, 0.81),
                ("aa", 0.81, 1.0),
                ("sil", 1.0, 1.4),
            ],
            0,
        );
        let f = coarticulated(std::slice::from_ref(&u), 100);
        // As many frames as without coarticulation, and each a mix summing to 1.
        assert_eq!(
            f.len(),
            frames(std::slice::from_ref(&u), &map, 0, 100).len()
        );
        for frame in &f {
            let sum: f32 = frame.mix.unwrap().weights.iter().sum();
            assert!((sum - 1.0).abs() < 1e-4, "{frame:?}");
        }
        // i, at 0.52 s, is pulled toward its neighbours: shown, but not in full.
        let i = weight(&f[52], 3);
        assert!((0.03..0.8).contains(&i), "i at {i}: {:?}", f[52]);
        // m closes the lips in full at its middle; the pauses rest in full.
        assert_eq!(weight(&f[77], 1), 1.0, "{:?}", f[77]);
        for k in [10, 130] {
            assert_eq!(weight(&f[k], 0), 1.0, "{:?}", f[k]);
        }
        // The aa after the pause opens most at its middle, the heaviest there but pulled
        // part of the way to the neutral vowel.
        let aa: Vec<f32> = (30..50).map(|k| weight(&f[k], 2)).collect();
        let peak = (0..aa.len())
            .max_by(|&a, &b| aa[a].total_cmp(&aa[b]))
            .unwrap()
            + 30;
        let neutral = weight(&f[peak], 4);
        assert!((38..=44).contains(&peak), "{aa:?}");
        assert!(
            aa[peak - 30] > 0.5 && (0.2..0.5).contains(&neutral),
            "{:?}",
            f[peak]
        );
        // Neighbours blend: a 50 ms i between aa and e is swallowed by them, the mouth
        // between aa and the neutral vowel they all undershoot towards, none in full (e
        // maps to viseme 0 here, as an ordinary vowel, not a pause).
        let u = utterance(
            &[
                ("sil", 0.0, 0.3),
                ("aa", 0.3, 0.45),
                ("i", 0.45, 0.5),
                ("e", 0.5, 0.6),
                ("sil", 0.6, 1.0),
            ],
            0,
        );
        let f = coarticulated(&[u], 100);
        let mid = &f[47];
        for v in [2, 4] {
            assert!(
                (0.1..0.9).contains(&weight(mid, v)),
                "viseme {v} in {mid:?}"
            );
        }
        assert!(weight(mid, 3) < weight(mid, 2), "{mid:?}");
    }

    #[test]
    fn with_coarticulation_frames_wait_for_what_follows() {
        let mut sync = Lipsync::new(10, 0).coarticulated(Coarticulation::Dominance);
        let a = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 4.0)], 0);
        sync.push(&a, &map);
        // Frames are known up to the horizon before the last keyframe (aa's at 2.1 s).
        let before = std::iter::from_fn(|| sync.next_frame()).count();
        assert!((1..21).contains(&before), "{before}");
        sync.finish(4.0);
        let after = std::iter::from_fn(|| sync.next_frame()).count();
        assert_eq!(before + after, 40);
    }

    fn planned(utterances: &[Utterance], fps: u32) -> Vec<Frame> {
        let sync = Lipsync::new(fps, 0).coarticulated(Coarticulation::Trajectory);
        frames_of(sync, utterances, &map)
    }

    #[test]
    fn trajectories_close_for_closures_open_for_vowels_and_rest_in_pauses() {
        // m a m between pauses: a 100 ms vowel between two 70 ms closures.
        let u = utterance(
            &[
                ("sil", 0.0, 0.3),
                ("m", 0.3, 0.37),
                ("aa", 0.37, 0.47),
                ("m", 0.47, 0.54),
                ("i", 0.54, 0.6),
                ("sil", 0.6, 1.0),
            ],
            0,
        );
        let f = planned(std::slice::from_ref(&u), 100);
        assert_eq!(f.len(), 100);
        for frame in &f {
            let sum: f32 = frame.mix.unwrap().weights.iter().sum();
            assert!((sum - 1.0).abs() < 1e-4, "{frame:?}");
            assert_eq!(
                frame.index as usize,
                f.iter().position(|x| x == frame).unwrap()
            );
        }
        // Each closure shut over its whole phone, from its acoustic onset.
        for k in (30..37).chain(47..54) {
            assert!(weight(&f[k], 1) > 0.95, "frame {k}: {:?}", f[k]);
        }
        // The vowel between them opens: aa (2) and the neutral vowel (4) it falls short
        // towards hold most of the mouth in its middle, rest (0) and m little.
        let open = weight(&f[42], 2) + weight(&f[42], 4);
        assert!(open > 0.7, "{:?}", f[42]);
        assert!(weight(&f[42], 2) > 0.1, "{:?}", f[42]);
        // The pauses rest in full, away from their edges.
        for k in [5, 20, 80, 99] {
            assert_eq!(weight(&f[k], 0), 1.0, "frame {k}: {:?}", f[k]);
        }
    }

    #[test]
    fn trajectories_are_known_as_soon_as_the_sentence_is() {
        // Live: every frame of a sentence comes out when it is pushed, without waiting for
        // the next sentence or the end of the stream, and the join is smooth.
        let mut sync = Lipsync::new(25, 0).coarticulated(Coarticulation::Trajectory);
        let a = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 0.6), ("m", 0.6, 0.8)], 0);
        sync.push(&a, &map);
        let first: Vec<Frame> = std::iter::from_fn(|| sync.next_frame()).collect();
        assert_eq!(first.len(), 20);
        let b = utterance(&[("m", 0.0, 0.1), ("i", 0.1, 0.4), ("sil", 0.4, 0.6)], 800);
        sync.push(&b, &map);
        let second: Vec<Frame> = std::iter::from_fn(|| sync.next_frame()).collect();
        assert_eq!(second.len(), 15);
        assert_eq!(second[0].index, 20);
        // The lips are shut across the join, m to m.
        assert!(weight(&first[19], 1) > 0.95, "{:?}", first[19]);
        assert!(weight(&second[0], 1) > 0.95, "{:?}", second[0]);
        sync.finish(1.4);
        assert_eq!(std::iter::from_fn(|| sync.next_frame()).count(), 0);
    }

    #[test]
    fn a_long_recording_is_solved_in_stretches_without_a_seam() {
        // 50 s of "m aa" with a pause every 12 s: stretches end in pauses, and the mouth
        // opens for every vowel and shuts for every m throughout.
        let mut phones = Vec::new();
        let mut t = 0.0;
        while t < 50.0 {
            let pause = (t as u64).is_multiple_of(12) && t > 1.0;
            let next: &[(&str, f64)] = if pause {
                &[("sil", 0.3)]
            } else {
                &[("m", 0.08), ("aa", 0.16)]
            };
            for &(p, d) in next {
                phones.push((p, t, t + d));
                t += d;
            }
        }
        let owned: Vec<(&str, f64, f64)> = phones.clone();
        let u = utterance(&owned, 0);
        let f = planned(std::slice::from_ref(&u), 25);
        for &(p, s, e) in &phones {
            let k = ((s + e) / 2.0 * 25.0).round() as usize;
            match p {
                "m" => assert!(weight(&f[k], 1) > 0.5, "m at {s}: {:?}", f[k]),
                "aa" => assert!(weight(&f[k], 1) < 0.5, "aa at {s}: {:?}", f[k]),
                _ => {}
            }
        }
    }

    #[test]
    fn frames_wait_for_the_next_utterance() {
        let mut sync = Lipsync::new(10, 0);
        let a = utterance(&[("sil", 0.0, 0.2), ("aa", 0.2, 0.6)], 0);
        sync.push(&a, &map);
        let before: Vec<Frame> = std::iter::from_fn(|| sync.next_frame()).collect();
        // The last keyframe is aa's midpoint (0.4 s): frames up to t < 0.4 are known.
        assert_eq!(before.len(), 4);
        sync.finish(0.6);
        let after: Vec<Frame> = std::iter::from_fn(|| sync.next_frame()).collect();
        assert_eq!(after.iter().map(|f| f.index).collect::<Vec<_>>(), [4, 5]);
        assert_eq!((after[1].from, after[1].to), (2, 2));
    }
}
