//! What a speech engine makes of a sentence, whichever engine it is: its phones and words
//! with their times, and its audio; and the splitting of a text into sentences, the unit
//! every engine speaks.

pub mod sentences;

use crate::phoneme::Phoneme;
pub use sentences::Sentences;

/// One phone of an utterance; times in seconds from the utterance's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Phone {
    /// The phone as Festival names it, in the voice's phone set (`pau`, `hh`, `ax` …).
    pub name: String,
    /// Its label in the paper's notation (Figure 1).
    pub phoneme: Phoneme,
    pub start: f64,
    pub end: f64,
}

/// One word of an utterance; times in seconds from the utterance's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Word {
    pub text: String,
    pub start: f64,
    pub end: f64,
}

/// A synthesized sentence: its phones and words with their times, and its audio.
#[derive(Debug, Clone)]
pub struct Utterance {
    /// The sentence as given.
    pub text: String,
    pub phones: Vec<Phone>,
    pub words: Vec<Word>,
    pub sample_rate: u32,
    /// Mono signed 16-bit PCM.
    pub samples: Vec<i16>,
    /// Where the utterance starts in a longer stream, in samples (0 for a lone sentence).
    pub offset: u64,
}

impl Utterance {
    /// The utterance of `text` with nothing said yet: no phones, no words, no samples.
    pub fn empty(text: &str, sample_rate: u32) -> Utterance {
        Utterance {
            text: text.to_owned(),
            phones: Vec::new(),
            words: Vec::new(),
            sample_rate,
            samples: Vec::new(),
            offset: 0,
        }
    }

    /// Whether Festival found nothing to say (the text had no words).
    pub fn is_empty(&self) -> bool {
        self.phones.is_empty()
    }

    /// The audio's length in seconds.
    pub fn duration(&self) -> f64 {
        self.samples.len() as f64 / f64::from(self.sample_rate)
    }

    /// Where the utterance starts in its stream, in seconds.
    pub fn start(&self) -> f64 {
        self.offset as f64 / f64::from(self.sample_rate)
    }

    /// Shortens the pause the utterance opens with to at most `keep` seconds: its samples
    /// before are dropped, and every phone and word moves as much earlier. What a live
    /// face does with a request's first sentence, whose leading silence is only waiting.
    pub fn trim_leading_pause(&mut self, keep: f64) {
        let Some(first) = self.phones.first() else {
            return;
        };
        if first.phoneme != Phoneme::Silence {
            return;
        }
        let rate = f64::from(self.sample_rate);
        let cut = (((first.end - keep) * rate).floor().max(0.0) as usize).min(self.samples.len());
        if cut == 0 {
            return;
        }
        self.samples.drain(..cut);
        let by = cut as f64 / rate;
        for phone in &mut self.phones {
            phone.start = (phone.start - by).max(0.0);
            phone.end = (phone.end - by).max(0.0);
        }
        for word in &mut self.words {
            word.start = (word.start - by).max(0.0);
            word.end = (word.end - by).max(0.0);
        }
    }
}

/// An utterance of phones given as (paper label, start, end) at 1000 samples a second,
/// silent, starting at sample `offset`: for the tests of the stages after this one.
#[cfg(test)]
pub(crate) fn test_utterance(phones: &[(&str, f64, f64)], offset: u64) -> Utterance {
    let end = phones.last().map_or(0.0, |p| p.2);
    Utterance {
        text: String::new(),
        phones: phones
            .iter()
            .map(|&(l, s, e)| Phone {
                name: l.into(),
                phoneme: Phoneme::from_label(l).expect("a paper label"),
                start: s,
                end: e,
            })
            .collect(),
        words: Vec::new(),
        sample_rate: 1000,
        samples: vec![0; (end * 1000.0).round() as usize],
        offset,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leading_pause_is_cut_to_what_is_kept_and_the_rest_moves_earlier() {
        let mut u = test_utterance(
            &[("sil", 0.0, 0.25), ("m", 0.25, 0.3), ("sil", 0.3, 0.5)],
            0,
        );
        u.words.push(Word {
            text: "m".into(),
            start: 0.25,
            end: 0.3,
        });
        u.samples[250] = 7;
        u.trim_leading_pause(0.05);
        assert_eq!(u.samples.len(), 300);
        assert_eq!(u.samples[50], 7, "the first sound moved with its phone");
        let times: Vec<(f64, f64)> = u.phones.iter().map(|p| (p.start, p.end)).collect();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        for (got, want) in times.iter().zip([(0.0, 0.05), (0.05, 0.1), (0.1, 0.3)]) {
            assert!(close(got.0, want.0) && close(got.1, want.1), "{times:?}");
        }
        assert!(close(u.words[0].start, 0.05));
        // A pause shorter than what is kept, or none, is left alone.
        let mut short = test_utterance(&[("sil", 0.0, 0.03), ("m", 0.03, 0.1)], 0);
        short.trim_leading_pause(0.05);
        assert_eq!(short.samples.len(), 100);
        let mut none = test_utterance(&[("m", 0.0, 0.1)], 0);
        none.trim_leading_pause(0.0);
        assert_eq!(none.samples.len(), 100);
    }
}
