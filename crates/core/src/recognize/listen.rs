//! Speech heard as it streams in, at any rate, cut into utterances as its phones settle:
//! each is the audio up to where its last phone ends, exactly as it came, with those
//! phones; the utterances of a stream join up to its audio, sample for sample, so a face
//! drawn from them speaks it all, in sync.

use super::{Error, RATE, Resampler, Stream};
use crate::phoneme::Phoneme;
use crate::speech::{Phone, Utterance};

/// A [`Stream`] recognizer of speech at `rate`, one utterance of the speaker's at a time
/// (from its first sample to [`Listener::end`] or [`Listener::clear`]).
pub struct Listener {
    stream: Stream,
    rate: u32,
    resampler: Resampler,
    /// Samples heard and not yet handed out.
    held: Vec<i16>,
    /// Samples handed out since the speaker's utterance started.
    given: u64,
}

impl Listener {
    pub fn new(stream: Stream, rate: u32) -> Listener {
        Listener {
            stream,
            rate,
            resampler: Resampler::new(rate, RATE),
            held: Vec::new(),
            given: 0,
        }
    }

    /// The rate the listener hears at.
    pub fn rate(&self) -> u32 {
        self.rate
    }

    /// Hears `samples`: the utterance of the audio whose phones settled with them, if
    /// some did.
    pub fn hear(&mut self, samples: &[i16]) -> Result<Option<Utterance>, Error> {
        self.held.extend_from_slice(samples);
        let phones = self.stream.feed(&self.resampler.push(samples))?;
        let Some(end) = phones.last().map(|p| p.end) else {
            return Ok(None);
        };
        let cut = ((end * f64::from(self.rate)).round() as u64).saturating_sub(self.given);
        Ok(Some(self.give(phones, cut as usize)))
    }

    /// The speaker's utterance is over: what is left of it, to its last sample (none if
    /// nothing is). What is heard next starts another.
    pub fn end(&mut self) -> Result<Option<Utterance>, Error> {
        let tail = self.resampler.finish();
        let mut phones = self.stream.feed(&tail)?;
        phones.extend(self.stream.end()?);
        let rest = self.held.len();
        let utterance = (rest > 0).then(|| self.give(phones, rest));
        self.given = 0;
        Ok(utterance)
    }

    /// Drops the speaker's utterance and what of it was not handed out.
    pub fn clear(&mut self) -> Result<(), Error> {
        self.resampler = Resampler::new(self.rate, RATE);
        self.held.clear();
        self.given = 0;
        self.stream.clear()
    }

    /// The first `n` samples held (at most all), with `phones` (times from the speaker's
    /// utterance start) moved to the piece's start and fitted to it.
    fn give(&mut self, phones: Vec<Phone>, n: usize) -> Utterance {
        let n = n.min(self.held.len());
        let samples: Vec<i16> = self.held.drain(..n).collect();
        let start = self.given as f64 / f64::from(self.rate);
        let duration = n as f64 / f64::from(self.rate);
        let mut fitted: Vec<Phone> = phones
            .into_iter()
            .map(|p| Phone {
                start: (p.start - start).clamp(0.0, duration),
                end: (p.end - start).clamp(0.0, duration),
                ..p
            })
            .filter(|p| p.end > p.start)
            .collect();
        // The first phone starts the piece, where the last one was cut (the cut is at a
        // sample, the phones' times in milliseconds); the last holds to its end.
        if let Some(first) = fitted.first_mut() {
            first.start = 0.0;
        }
        match fitted.last_mut() {
            Some(last) => last.end = duration,
            None if n > 0 => fitted.push(Phone {
                name: String::new(),
                phoneme: Phoneme::Silence,
                start: 0.0,
                end: duration,
            }),
            None => {}
        }
        let utterance = Utterance {
            text: String::new(),
            phones: fitted,
            words: Vec::new(),
            sample_rate: self.rate,
            samples,
            offset: self.given,
        };
        self.given += n as u64;
        utterance
    }
}
