//! Lip trajectories solved per sentence, after Ezzat, Geiger & Poggio ("Trainable
//! Videorealistic Speech Animation", 2002): every phone sets a target in the space of
//! viseme weights, with a confidence of its own, and the path through a whole sentence is
//! the one that best meets the targets while staying smooth — one banded linear system per
//! sentence (see [`trajectory`](super::trajectory)), solved when the sentence arrives, so a
//! live stream waits for nothing it would not wait for anyway.
//!
//! Closures (m b p), the lips' own consonants (f v) and the open vowels are targets that
//! must be reached; the other vowels are firm; the consonants the tongue makes (t d n s k
//! g …) are loose, and the lips there keep the shape of the vowels around them. Pauses
//! rest. A closure holds over its whole phone, so the lips meet by the bilabial's
//! acoustic onset and the mouth runs a little ahead of the voice, as real lips do (dlib
//! on the lips bench: 20 ms ahead by the phone shift, 6 ms by the sound's envelope).

use super::VisemeMap;
use super::trajectory::{Factor, smooth};
use crate::phoneme::Phoneme;
use crate::speech::Utterance;

// Tuned with `cargo bench --bench lips` (dlib's landmarks on the bench's ten sentences),
// and by eye on contact sheets of the mouth.
/// Samples a second the path is solved at, whatever the frame rate: a 50 ms phone still
/// has five samples, and the path is the same at 25 and at 60 fps.
const RATE: f64 = 100.0;
/// The smoothing length, seconds: λ = (SMOOTHING · RATE)⁴ weighs the second difference.
/// Longer, the mouth moves less from frame to frame and the short vowels open less.
const SMOOTHING: f64 = 0.042;
/// The share of a phone at either end where its target is loose, the lips still coming
/// from the phone before or already going to the next.
const EDGE: f64 = 0.2;
/// Seconds at either end of a pause where the lips may still move.
const PAUSE_EDGE: f64 = 0.05;
/// The confidences of targets: one the path must meet, the firm ones, the loose ones.
const CERTAIN: f64 = 1e3;
const REACHED: f64 = 40.0;
const FIRM: f64 = 10.0;
const LOOSE: f64 = 0.3;
/// A vowel's edges, against its middle's.
const AT_EDGE: f64 = 0.1;
/// The longest stretch solved at once, seconds, and the shortest before a pause ends one:
/// a long recording is solved pause to pause, in memory of a few seconds of samples.
const LONGEST: f64 = 20.0;
const SHORTEST: f64 = 10.0;

/// A phone in stream time: start, end, phoneme and its visemes.
type Timed = (f64, f64, Phoneme, (usize, Option<usize>));

/// A phone's target: up to two visemes and their weights, and how sure it is.
struct Goal {
    weights: [(usize, f64); 3],
    confidence: f64,
}

/// How sure a phone's target is in its middle, and whether it stays as sure to its edges.
fn confidence(phoneme: Phoneme) -> (f64, bool) {
    use Phoneme::*;
    match phoneme {
        M | B | P => (CERTAIN, true),
        F | V => (REACHED, false),
        A | Aa | Uh | Oo | O | Au | Ai => (REACHED, false),
        W | R | Sh | Zh | Ch | Jh => (FIRM / 2.0, false),
        Th | Dh => (2.0 * LOOSE, false),
        T | D | N | L | S | Z | K | G | Ng | H | Y => (LOOSE, true),
        _ => (FIRM, false),
    }
}

/// How far a phone's target goes towards its viseme, from rest (or, for the widest
/// vowels, from the neutral vowel). Visemes are chosen at each sound's extreme, and the
/// morph opens the mouth late in a blend with rest (the teeth and the mouth's inside
/// appear at once): at these shares every open vowel parts the lips by 0.08–0.15 of the
/// inter-ocular distance, the spread vowels by about 0.05, as a talker in plain
/// conversation does, where the full visemes open to 0.2–0.33 and make the mouth snap.
fn effort(phoneme: Phoneme) -> f64 {
    use Phoneme::*;
    match phoneme {
        Aa | O => 0.2,
        A | Au | Ai | Ii | I | E | Ei | Ia | Ea => 0.55,
        T | D | N | L | S | Z | K | G | Ng | H | Y | Th | Dh | W | R | Sh | Zh | Ch | Jh => 0.6,
        _ => 1.0,
    }
}

/// The target at `position` (0 to 1) through a phone of `length` seconds.
fn goal(
    phoneme: Phoneme,
    visemes: (usize, Option<usize>),
    (rest, neutral): (usize, usize),
    position: f64,
    length: f64,
) -> Goal {
    let g = effort(phoneme);
    // The widest vowels fall short towards the neutral vowel, whose mouth is open too,
    // the others towards rest.
    let short = if matches!(phoneme, Phoneme::Aa | Phoneme::O) {
        neutral
    } else {
        rest
    };
    let weights = match visemes {
        (a, Some(b)) => {
            let to_b = ((position - 0.25) / 0.5).clamp(0.0, 1.0);
            [(a, g * (1.0 - to_b)), (b, g * to_b), (short, 1.0 - g)]
        }
        (a, None) => [(a, g), (short, 1.0 - g), (a, 0.0)],
    };
    let confidence = if phoneme == Phoneme::Silence {
        let from_edge = (position * length).min((1.0 - position) * length);
        if from_edge >= PAUSE_EDGE {
            REACHED
        } else {
            LOOSE
        }
    } else {
        let (middle, throughout) = confidence(phoneme);
        let inside = (EDGE..=1.0 - EDGE).contains(&position);
        if throughout || inside {
            middle
        } else {
            (middle * AT_EDGE).max(LOOSE)
        }
    };
    Goal {
        weights,
        confidence,
    }
}

/// Where a plan stands: the path's last two samples, which the next stretch continues.
#[derive(Debug)]
pub(super) struct Planner {
    fps: f64,
    rest: usize,
    neutral: usize,
    tail: [Vec<(usize, f64)>; 2],
    factor: Factor,
}

impl Planner {
    /// A plan at `fps` whose path starts at rest on `rest`.
    pub(super) fn new(fps: u32, rest: usize) -> Planner {
        Planner {
            fps: f64::from(fps),
            rest,
            neutral: rest,
            tail: [vec![(rest, 1.0)], vec![(rest, 1.0)]],
            factor: Factor::default(),
        }
    }

    /// Where the path ended: the viseme weights it holds until the next sentence.
    pub(super) fn last(&self) -> &[(usize, f64)] {
        &self.tail[1]
    }

    /// The viseme weights of frames `first..` whose times fall before the end of
    /// `utterance`, which starts at or after frame `first`'s time (frames before its
    /// start hold where the path ended).
    pub(super) fn plan(
        &mut self,
        utterance: &Utterance,
        map: VisemeMap,
        first: u64,
    ) -> Vec<Vec<(usize, f64)>> {
        self.neutral = map(Phoneme::Schwa).0;
        let start = utterance.start();
        let end = start + utterance.duration();
        let phones: Vec<Timed> = utterance
            .phones
            .iter()
            .map(|p| (start + p.start, start + p.end, p.phoneme, map(p.phoneme)))
            .filter(|p| p.1 > p.0)
            .collect();
        let mut out = Vec::new();
        let mut frame = first;
        let fps = self.fps;
        let time = |k: u64| k as f64 / fps;
        while time(frame) < start.min(end) {
            out.push(self.last().to_vec());
            frame += 1;
        }
        let mut from = start;
        while from < end {
            let to = cut(&phones, from, end);
            let ahead = (to - from) * self.fps;
            let mut frames = Vec::with_capacity(ahead.ceil() as usize + 1);
            while time(frame) < to {
                frames.push(time(frame));
                frame += 1;
            }
            out.extend(self.solve(&phones, from, to, &frames));
            from = to;
        }
        out
    }

    /// Solves the path over `from..to` (continuing the tail) and samples it at `frames`.
    fn solve(
        &mut self,
        phones: &[Timed],
        from: f64,
        to: f64,
        frames: &[f64],
    ) -> Vec<Vec<(usize, f64)>> {
        let steps = ((to - from) * RATE).round().max(1.0) as usize;
        let h = (to - from) / steps as f64;
        // Problem index 0 and 1 are the tail (1 at `from`), 1 + j the sample at from + j·h.
        let n = steps + 2;
        let mut visemes: Vec<usize> = Vec::new();
        let mut channels: Vec<Vec<f64>> = Vec::new();
        let mut confidence = vec![CERTAIN; n];
        let set = |visemes: &mut Vec<usize>, channels: &mut Vec<Vec<f64>>, k, v, w| {
            let c = visemes.iter().position(|&x| x == v).unwrap_or_else(|| {
                visemes.push(v);
                channels.push(vec![0.0; n]);
                visemes.len() - 1
            });
            channels[c][k] += w;
        };
        for (k, sample) in self.tail.iter().enumerate() {
            for &(v, w) in sample {
                set(&mut visemes, &mut channels, k, v, w);
            }
        }
        let neutral = self.neutral;
        let mut phone = 0;
        for j in 1..=steps {
            let t = from + j as f64 * h;
            while phone + 1 < phones.len() && phones[phone].1 <= t {
                phone += 1;
            }
            let k = j + 1;
            match phones.get(phone).filter(|p| p.0 <= t && t < p.1) {
                Some(&(start, end, phoneme, map)) => {
                    let goal = goal(
                        phoneme,
                        map,
                        (self.rest, neutral),
                        (t - start) / (end - start),
                        end - start,
                    );
                    confidence[k] = goal.confidence;
                    for (v, w) in goal.weights.into_iter().filter(|g| g.1 > 0.0) {
                        set(&mut visemes, &mut channels, k, v, w);
                    }
                }
                // Past the last phone (the audio's tail) the lips keep where they were.
                None => {
                    confidence[k] = 0.0;
                }
            }
        }
        // A sample without a target takes its neighbour's, with no pull of its own.
        for k in 2..n {
            if confidence[k] == 0.0 {
                for y in channels.iter_mut() {
                    y[k] = y[k - 1];
                }
                confidence[k] = LOOSE * 1e-3;
            }
        }
        let lambda = (SMOOTHING * RATE).powi(4);
        smooth(&confidence, lambda, &mut channels, &mut self.factor);
        let at = |x: f64| -> Vec<(usize, f64)> {
            let x = x.clamp(0.0, (n - 1) as f64);
            let (i, f) = (x.floor() as usize, x.fract());
            let j = (i + 1).min(n - 1);
            visemes
                .iter()
                .zip(&channels)
                .map(|(&v, y)| (v, ((1.0 - f) * y[i] + f * y[j]).max(0.0)))
                .filter(|p| p.1 > 0.0)
                .collect()
        };
        let out = frames.iter().map(|&t| at((t - from) / h + 1.0)).collect();
        self.tail = [at((n - 2) as f64), at((n - 1) as f64)];
        out
    }
}

/// Where the stretch solved from `from` ends: at the middle of the last pause within
/// [`LONGEST`] seconds and past [`SHORTEST`], else after [`LONGEST`], and never past `end`.
fn cut(phones: &[Timed], from: f64, end: f64) -> f64 {
    if end - from <= LONGEST {
        return end;
    }
    phones
        .iter()
        .filter(|p| p.2 == Phoneme::Silence)
        .map(|p| (p.0 + p.1) / 2.0)
        .rfind(|&mid| mid >= from + SHORTEST && mid <= from + LONGEST)
        .unwrap_or(from + LONGEST)
}
