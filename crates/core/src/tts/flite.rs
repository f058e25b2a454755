//! Flite through libflite, loaded at run time: a sentence in, its audio and its Segment
//! relation (Festival's radio phones with their end times) out.
//!
//! Flite is Festival's small C sibling: the same US English phones, the same diphone voice
//! (kal), no Scheme and no process. `flite_synth_text` reads plain text (SSML is another
//! function, never called), so the text is data. One set of voices per process, behind a
//! mutex: Flite's synthesis is not known to be thread-safe.

use std::collections::BTreeMap;
use std::ffi::{CStr, CString, c_char, c_float, c_int, c_short, c_void};
use std::sync::{Mutex, MutexGuard, OnceLock};

use crate::phoneme::{PhoneSet, Phoneme};
use crate::speech::{Phone, Utterance};

/// The voice used when none is asked for: Festival's kal, as a Flite diphone voice.
pub const DEFAULT_VOICE: &str = "kal";
/// Flite's own library (Debian's `libflite1`).
pub const DEFAULT_LIBRARY: &str = "libflite.so.1";
/// An environment variable naming another library to load instead (for tests).
pub const LIBRARY_VARIABLE: &str = "MIKETALK_FLITE_LIBRARY";
/// The US English voices `libflite1` installs, each in `libflite_cmu_us_NAME.so.1`.
pub const VOICES: &[&str] = &["kal", "kal16", "awb", "rms", "slt"];

#[derive(Debug, Clone, thiserror::Error)]
pub enum Error {
    #[error("Flite is not installed ({library}: {detail}): apt-get install libflite1")]
    NotInstalled { library: String, detail: String },
    #[error("Flite voice {0:?} is not installed (libflite1 has {voices})", voices = VOICES.join(", "))]
    UnknownVoice(String),
    #[error("Flite could not synthesize the text")]
    Failed,
}

impl Error {
    /// Whether the error lies in what the user asked for, rather than in the machine.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Error::UnknownVoice(_))
    }
}

/// `cst_wave` (cst_wave.h).
#[repr(C)]
struct Wave {
    kind: *const c_char,
    sample_rate: c_int,
    num_samples: c_int,
    num_channels: c_int,
    samples: *const c_short,
}

type Opaque = c_void;

/// The functions of a loaded libflite, kept with the library that holds them.
struct Api {
    synth_text: unsafe extern "C" fn(*const c_char, *mut Opaque) -> *mut Opaque,
    utt_wave: unsafe extern "C" fn(*mut Opaque) -> *mut Wave,
    utt_relation: unsafe extern "C" fn(*const Opaque, *const c_char) -> *mut Opaque,
    relation_head: unsafe extern "C" fn(*mut Opaque) -> *mut Opaque,
    item_next: unsafe extern "C" fn(*const Opaque) -> *mut Opaque,
    item_feat_string: unsafe extern "C" fn(*const Opaque, *const c_char) -> *const c_char,
    item_feat_float: unsafe extern "C" fn(*const Opaque, *const c_char) -> c_float,
    delete_utterance: unsafe extern "C" fn(*mut Opaque),
    /// Last: the functions above point into it.
    _library: libloading::Library,
}

/// The process's Flite: its library and the voices registered so far.
pub struct Engine {
    api: Api,
    /// Each voice's `cst_voice`, with the library that holds it.
    voices: BTreeMap<String, (Voice, libloading::Library)>,
}

/// What one synthesis gives: the audio, and each Segment's radio phone and end (seconds).
struct Take {
    samples: Vec<i16>,
    sample_rate: u32,
    segments: Vec<(String, f64)>,
}

/// A registered `cst_voice`, used only under the engine's lock.
struct Voice(*mut Opaque);

// SAFETY: the voice pointers are used only under the engine's mutex.
unsafe impl Send for Engine {}

static ENGINE: OnceLock<Result<Mutex<Engine>, Error>> = OnceLock::new();

impl Engine {
    /// The process's engine, loaded and initialized on first use.
    fn get() -> Result<MutexGuard<'static, Engine>, Error> {
        let engine = ENGINE.get_or_init(|| {
            let path = std::env::var(LIBRARY_VARIABLE).unwrap_or_else(|_| DEFAULT_LIBRARY.into());
            Engine::start(&path).map(Mutex::new)
        });
        match engine {
            Ok(m) => Ok(m.lock().unwrap_or_else(|e| e.into_inner())),
            Err(e) => Err(e.clone()),
        }
    }

    fn start(path: &str) -> Result<Engine, Error> {
        let missing = |e: libloading::Error| Error::NotInstalled {
            library: path.to_owned(),
            detail: e.to_string(),
        };
        // SAFETY: libflite's initializers only set up its own tables.
        let library = unsafe { libloading::Library::new(path) }.map_err(missing)?;
        // SAFETY: each symbol is given the type Flite's headers declare for it.
        let api = unsafe {
            let init: unsafe extern "C" fn() -> c_int =
                *library.get(b"flite_init\0").map_err(missing)?;
            init();
            Api {
                synth_text: *library.get(b"flite_synth_text\0").map_err(missing)?,
                utt_wave: *library.get(b"utt_wave\0").map_err(missing)?,
                utt_relation: *library.get(b"utt_relation\0").map_err(missing)?,
                relation_head: *library.get(b"relation_head\0").map_err(missing)?,
                item_next: *library.get(b"item_next\0").map_err(missing)?,
                item_feat_string: *library.get(b"item_feat_string\0").map_err(missing)?,
                item_feat_float: *library.get(b"item_feat_float\0").map_err(missing)?,
                delete_utterance: *library.get(b"delete_utterance\0").map_err(missing)?,
                _library: library,
            }
        };
        Ok(Engine {
            api,
            voices: BTreeMap::new(),
        })
    }

    /// The `cst_voice` of `name` (one of [`VOICES`]), registered on first use.
    fn voice(&mut self, name: &str) -> Result<*mut Opaque, Error> {
        if let Some((voice, _)) = self.voices.get(name) {
            return Ok(voice.0);
        }
        // Only the names libflite1 has: nothing else reaches a library path.
        if !VOICES.contains(&name) {
            return Err(Error::UnknownVoice(name.to_owned()));
        }
        let unknown = |_| Error::UnknownVoice(name.to_owned());
        let file = format!("libflite_cmu_us_{name}.so.1");
        // SAFETY: a voice library of libflite1; its initializers set up its own tables.
        let library = unsafe { libloading::Library::new(&file) }.map_err(unknown)?;
        let symbol = format!("register_cmu_us_{name}\0");
        // SAFETY: `cst_voice *register_cmu_us_NAME(const char *voxdir)`; NULL: built in.
        let voice = unsafe {
            let register: unsafe extern "C" fn(*const c_char) -> *mut Opaque =
                *library.get(symbol.as_bytes()).map_err(unknown)?;
            register(std::ptr::null())
        };
        if voice.is_null() {
            return Err(Error::UnknownVoice(name.to_owned()));
        }
        self.voices.insert(name.to_owned(), (Voice(voice), library));
        Ok(voice)
    }

    /// The audio and phones of `text` spoken with `voice`.
    fn speak(&mut self, voice: &str, text: &str) -> Result<Take, Error> {
        let voice = self.voice(voice)?;
        let text = CString::new(text.replace('\0', " ")).expect("NULs replaced");
        let api = &self.api;
        // SAFETY: a registered voice and a NUL-terminated text; the utterance is read,
        // then deleted, under the engine's lock.
        unsafe {
            let utt = (api.synth_text)(text.as_ptr(), voice);
            if utt.is_null() {
                return Err(Error::Failed);
            }
            let wave = (api.utt_wave)(utt);
            let samples = match wave.as_ref() {
                Some(w) if !w.samples.is_null() && w.num_samples > 0 && w.num_channels == 1 => {
                    std::slice::from_raw_parts(w.samples, w.num_samples as usize).to_vec()
                }
                _ => Vec::new(),
            };
            let rate = wave.as_ref().map_or(0, |w| w.sample_rate.max(0) as u32);
            let mut segments = Vec::new();
            let relation = (api.utt_relation)(utt, c"Segment".as_ptr());
            let mut item = if relation.is_null() {
                std::ptr::null_mut()
            } else {
                (api.relation_head)(relation)
            };
            while !item.is_null() {
                let name = (api.item_feat_string)(item, c"name".as_ptr());
                let name = if name.is_null() {
                    String::new()
                } else {
                    CStr::from_ptr(name).to_string_lossy().into_owned()
                };
                let end = f64::from((api.item_feat_float)(item, c"end".as_ptr()));
                segments.push((name, end));
                item = (api.item_next)(item);
            }
            (api.delete_utterance)(utt);
            if rate == 0 {
                return Err(Error::Failed);
            }
            Ok(Take {
                samples,
                sample_rate: rate,
                segments,
            })
        }
    }
}

/// A speaker with a Flite voice.
pub struct Flite {
    voice: String,
    sample_rate: u32,
}

impl Flite {
    /// Loads Flite (once per process) and its voice (default [`DEFAULT_VOICE`]).
    pub fn start(voice: Option<&str>) -> Result<Flite, Error> {
        let voice = voice.unwrap_or(DEFAULT_VOICE).to_owned();
        let sample_rate = Engine::get()?.speak(&voice, "a")?.sample_rate;
        Ok(Flite { voice, sample_rate })
    }

    /// Synthesizes one sentence. Text without a letter or digit yields an empty utterance.
    pub fn synthesize(&mut self, text: &str) -> Result<Utterance, Error> {
        let mut utterance = Utterance::empty(text, self.sample_rate);
        if !crate::festival::scheme::is_speakable(text) {
            return Ok(utterance);
        }
        let take = Engine::get()?.speak(&self.voice, text)?;
        let seconds = take.samples.len() as f64 / f64::from(take.sample_rate);
        utterance.sample_rate = take.sample_rate;
        utterance.phones = phones(&take.segments, seconds);
        utterance.samples = take.samples;
        Ok(utterance)
    }
}

impl super::Speaker for Flite {
    fn synthesize(&mut self, sentence: &str) -> Result<Utterance, super::Error> {
        Ok(Flite::synthesize(self, sentence)?)
    }

    fn sample_rate(&mut self) -> Result<u32, super::Error> {
        Ok(self.sample_rate)
    }
}

/// Phones from the Segment relation's (radio name, end): each starts where the one before
/// ended; none runs past the audio's end (Flite's last pause does), and the last reaches it.
fn phones(segments: &[(String, f64)], end: f64) -> Vec<Phone> {
    let mut out: Vec<Phone> = Vec::with_capacity(segments.len());
    let mut start = 0.0;
    for (name, stop) in segments {
        let stop = stop.min(end);
        if stop <= start {
            continue;
        }
        out.push(Phone {
            name: name.clone(),
            phoneme: Phoneme::from_phone(PhoneSet::Radio, name),
            start,
            end: stop,
        });
        start = stop;
    }
    if let Some(last) = out.last_mut() {
        last.end = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phones_follow_each_other_and_end_with_the_audio() {
        let segments = [
            ("pau".to_owned(), 0.2),
            ("m".to_owned(), 0.3),
            ("aa".to_owned(), 0.3),
            ("pau".to_owned(), 1.8),
        ];
        let p = phones(&segments, 1.5);
        let got: Vec<(Phoneme, f64, f64)> = p.iter().map(|p| (p.phoneme, p.start, p.end)).collect();
        assert_eq!(
            got,
            [
                (Phoneme::Silence, 0.0, 0.2),
                (Phoneme::M, 0.2, 0.3),
                (Phoneme::Silence, 0.3, 1.5)
            ]
        );
    }
}
