//! A text of any length spoken sentence by sentence: a lazy iterator of utterances on one
//! continuous timeline.

use crate::festival::{Error, Festival, Sentences, Utterance};

/// Utterances of a text, one per sentence, synthesized only when asked for, so the first
/// is ready long before the last and memory holds one sentence's audio at a time. Each
/// utterance's `offset` is the sample count of all before it: the joined audio is their
/// concatenation, and every time is exact in samples.
pub struct Speech<'f, 't> {
    festival: &'f mut Festival,
    sentences: Sentences<'t>,
    offset: u64,
    sample_rate: u32,
}

impl<'f, 't> Speech<'f, 't> {
    pub(super) fn new(festival: &'f mut Festival, text: &'t str) -> Self {
        Speech {
            festival,
            sentences: Sentences::new(text),
            offset: 0,
            sample_rate: 0,
        }
    }

    /// How many bytes of the text have been synthesized (or skipped).
    pub fn consumed(&self) -> usize {
        self.sentences.consumed()
    }

    /// The length of the audio delivered so far, in samples.
    pub fn samples(&self) -> u64 {
        self.offset
    }

    /// The length of the audio delivered so far, in seconds.
    pub fn duration(&self) -> f64 {
        if self.sample_rate == 0 {
            0.0
        } else {
            self.offset as f64 / f64::from(self.sample_rate)
        }
    }

    pub fn festival(&self) -> &Festival {
        self.festival
    }
}

impl Iterator for Speech<'_, '_> {
    type Item = Result<Utterance, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        for sentence in self.sentences.by_ref() {
            match self.festival.synthesize(sentence) {
                Ok(u) if u.is_empty() => continue,
                Ok(mut u) => {
                    u.offset = self.offset;
                    self.offset += u.samples.len() as u64;
                    self.sample_rate = u.sample_rate;
                    return Some(Ok(u));
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}
