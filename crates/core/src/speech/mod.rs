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
