//! The speech engines a face can speak with: anything that turns one sentence into an
//! [`Utterance`] (phones in the paper's labels with their times, and audio) is a [`Speaker`].
//!
//! Festival is the default ([`crate::festival`]); espeak-ng ([`espeak`]) is a formant voice
//! and Flite ([`flite`]) Festival's small C sibling, neither needing Festival. All take the
//! text as data: no markup, no phoneme input, no code.

pub mod espeak;
pub mod flite;

use crate::festival::{self, Festival};
use crate::speech::{Sentences, Utterance};

/// An engine that speaks one sentence at a time.
///
/// `Send`, because the render pipeline synthesizes on a thread of its own a sentence ahead
/// of the one being drawn.
pub trait Speaker: Send {
    /// The phones (paper labels, start and end in seconds from the sentence's start) and
    /// the mono samples of one sentence; an empty utterance if it has nothing to say.
    fn synthesize(&mut self, sentence: &str) -> Result<Utterance, Error>;

    /// The sample rate of the audio it makes.
    fn sample_rate(&mut self) -> Result<u32, Error>;

    /// How many times the engine was started again after it died or hung (an engine
    /// in this process never is).
    fn restarts(&self) -> u64 {
        0
    }

    /// Frees what earlier sentences left behind, where the engine keeps it (Festival's
    /// heap), at a moment when nothing waits for it.
    fn collect_garbage(&mut self) -> Result<(), Error> {
        Ok(())
    }

    /// Runs whatever the engine runs in another process (Festival) at scheduling niceness
    /// `nice`, now and after any restart. An engine in this process runs on its caller's
    /// thread, whose priority is the caller's to set.
    fn set_nice(&mut self, nice: i32) {
        let _ = nice;
    }

    /// Speaks a text of any length: a lazy iterator of utterances, one per sentence, each
    /// synthesized when asked for and placed after the previous one on a joined timeline.
    fn speak<'s, 't>(&'s mut self, text: &'t str) -> Speech<'s, 't, Self>
    where
        Self: Sized,
    {
        Speech::new(self, text)
    }
}

impl Speaker for Festival {
    fn synthesize(&mut self, sentence: &str) -> Result<Utterance, Error> {
        Ok(Festival::synthesize(self, sentence)?)
    }

    fn sample_rate(&mut self) -> Result<u32, Error> {
        Ok(Festival::sample_rate(self)?)
    }

    fn restarts(&self) -> u64 {
        Festival::restarts(self)
    }

    fn collect_garbage(&mut self) -> Result<(), Error> {
        Ok(Festival::collect_garbage(self)?)
    }

    fn set_nice(&mut self, nice: i32) {
        Festival::set_nice(self, nice)
    }
}

/// Why an engine could not speak.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Festival(#[from] festival::Error),
    #[error(transparent)]
    Espeak(#[from] espeak::Error),
    #[error(transparent)]
    Flite(#[from] flite::Error),
    #[error("can't start a thread: {0}")]
    Spawn(std::io::Error),
}

impl Error {
    /// Whether the error lies in what the user asked for, rather than in the machine.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Error::Festival(e) => e.is_bad_input(),
            Error::Espeak(e) => e.is_bad_input(),
            Error::Flite(e) => e.is_bad_input(),
            Error::Spawn(_) => false,
        }
    }
}

/// The engines `--tts` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    Festival,
    EspeakNg,
    Flite,
}

impl Engine {
    pub const ALL: [Engine; 3] = [Engine::Festival, Engine::EspeakNg, Engine::Flite];

    /// The engine called `name` (`festival`, `espeak-ng` or `espeak`, `flite`), or the one
    /// sentence that says which there are.
    pub fn from_name(name: &str) -> Result<Engine, String> {
        let name = name.trim().to_ascii_lowercase();
        match name.as_str() {
            "festival" => Ok(Engine::Festival),
            "espeak-ng" | "espeak" => Ok(Engine::EspeakNg),
            "flite" => Ok(Engine::Flite),
            _ => {
                let names: Vec<&str> = Engine::ALL.iter().map(|e| e.name()).collect();
                Err(format!(
                    "unknown speech engine {name:?}: the engines are {}",
                    names.join(", ")
                ))
            }
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Engine::Festival => "festival",
            Engine::EspeakNg => "espeak-ng",
            Engine::Flite => "flite",
        }
    }

    /// This engine started with `voice` (its default if None).
    pub fn start(self, voice: Option<&str>) -> Result<Box<dyn Speaker>, Error> {
        Ok(match self {
            Engine::Festival => Box::new(Festival::start(festival::Settings {
                voice: voice.map(str::to_owned),
                ..Default::default()
            })?),
            Engine::EspeakNg => Box::new(espeak::Espeak::start(voice)?),
            Engine::Flite => Box::new(flite::Flite::start(voice)?),
        })
    }

    /// The voice used when none is asked for.
    pub fn default_voice(self) -> &'static str {
        match self {
            Engine::Festival => festival::DEFAULT_VOICE,
            Engine::EspeakNg => espeak::DEFAULT_VOICE,
            Engine::Flite => flite::DEFAULT_VOICE,
        }
    }
}

/// A text of any length spoken sentence by sentence by a [`Speaker`] (as
/// [`Speaker::speak`] gives it): a lazy iterator of utterances,
/// synthesized only when asked for, so the first is ready long before the last and memory
/// holds one sentence's audio at a time. Each utterance's `offset` is the sample count of
/// all before it: the joined audio is their concatenation, and every time is exact in
/// samples.
pub struct Speech<'s, 't, S: Speaker + ?Sized = dyn Speaker> {
    speaker: &'s mut S,
    sentences: Sentences<'t>,
    offset: u64,
    sample_rate: u32,
}

impl<'s, 't, S: Speaker + ?Sized> Speech<'s, 't, S> {
    pub fn new(speaker: &'s mut S, text: &'t str) -> Self {
        Speech {
            speaker,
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

    pub fn speaker(&self) -> &S {
        self.speaker
    }
}

impl<S: Speaker + ?Sized> Iterator for Speech<'_, '_, S> {
    type Item = Result<Utterance, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        for sentence in self.sentences.by_ref() {
            match self.speaker.synthesize(sentence) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn engines_by_name() {
        assert_eq!(Engine::from_name("festival"), Ok(Engine::Festival));
        assert_eq!(Engine::from_name("eSpeak-NG"), Ok(Engine::EspeakNg));
        let err = Engine::from_name("sam").unwrap_err();
        assert_eq!(
            err,
            "unknown speech engine \"sam\": the engines are festival, espeak-ng, flite"
        );
    }

    /// A speaker of fixed utterances, one per sentence, to see the timeline joined.
    struct Fixed(u32);

    impl Speaker for Fixed {
        fn synthesize(&mut self, sentence: &str) -> Result<Utterance, Error> {
            self.0 += 1;
            let mut u = crate::speech::test_utterance(&[("sil", 0.0, 0.1)], 0);
            u.text = sentence.to_owned();
            u.samples = vec![0; 100 * self.0 as usize];
            Ok(u)
        }

        fn sample_rate(&mut self) -> Result<u32, Error> {
            Ok(16_000)
        }
    }

    #[test]
    fn speech_places_each_sentence_after_the_last() {
        let mut speaker = Fixed(0);
        let mut speech = Speech::new(&mut speaker, "One. Two. Three.");
        let offsets: Vec<u64> = speech.by_ref().map(|u| u.unwrap().offset).collect();
        assert_eq!(offsets, [0, 100, 300]);
        assert_eq!(speech.consumed(), "One. Two. Three.".len());
    }
}
