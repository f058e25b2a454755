//! espeak-ng through libespeak-ng, loaded at run time: a sentence in, its audio and the
//! phones espeak-ng reports as it speaks them (IPA, mapped onto the paper's labels) out.
//!
//! The library is loaded when first asked for, so miketalk runs where it is not installed
//! and says what to install. It keeps one global synthesizer per process: one [`Engine`]
//! behind a mutex serves every [`Espeak`]. The text is data: it is synthesized as UTF-8
//! text alone, never with `espeakSSML` (markup) or `espeakPHONEMES` (`[[…]]` phoneme input),
//! so `<speak>` and `[[h@'loU]]` are read out as the characters they are.

use std::ffi::{CStr, CString, c_char, c_int, c_short, c_uint, c_void};
use std::sync::{Mutex, MutexGuard, OnceLock};

use crate::phoneme::{PhoneSet, Phoneme};
use crate::speech::{Phone, Utterance};

/// The voice used when none is asked for: US English.
pub const DEFAULT_VOICE: &str = "en-us";
/// The library loaded, Debian's `libespeak-ng1`.
pub const DEFAULT_LIBRARY: &str = "libespeak-ng.so.1";
/// An environment variable naming another library to load instead (tests point it at one
/// that does not exist).
pub const LIBRARY_VARIABLE: &str = "MIKETALK_ESPEAK_LIBRARY";

#[derive(Debug, Clone, thiserror::Error)]
pub enum Error {
    #[error("espeak-ng is not installed ({library}: {detail}): apt-get install libespeak-ng1")]
    NotInstalled { library: String, detail: String },
    #[error(
        "espeak-ng could not start: its data is missing (apt-get install --reinstall espeak-ng-data)"
    )]
    NoData,
    #[error(
        "espeak-ng voice {0:?} is not installed (`miketalk voices --tts espeak-ng` lists them)"
    )]
    UnknownVoice(String),
    #[error("espeak-ng could not synthesize the text (error {0})")]
    Failed(i32),
}

impl Error {
    /// Whether the error lies in what the user asked for, rather than in the machine.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Error::UnknownVoice(_))
    }
}

// The C API of speak_lib.h (espeak-ng 1.51, API revision 12), the parts used here.
const AUDIO_OUTPUT_SYNCHRONOUS: c_int = 2;
const INITIALIZE_PHONEME_EVENTS: c_int = 0x0001;
const INITIALIZE_PHONEME_IPA: c_int = 0x0002;
/// Without it espeak_Initialize calls exit() when its data is missing.
const INITIALIZE_DONT_EXIT: c_int = 0x8000;
const POS_CHARACTER: c_int = 1;
const CHARS_UTF8: c_uint = 1;
/// A sentence's closing pause at the end of the text, as the `espeak-ng` program has.
const ENDPAUSE: c_uint = 0x1000;
const EVENT_LIST_TERMINATED: c_int = 0;
const EVENT_PHONEME: c_int = 7;
const EE_OK: c_int = 0;

/// `espeak_EVENT`. On x86_64: 40 bytes, `user_data` at 24, `id` at 32 (checked below
/// against the header's layout as gcc lays it out).
#[repr(C)]
struct Event {
    kind: c_int,
    unique_identifier: c_uint,
    text_position: c_int,
    length: c_int,
    /// Milliseconds from the start of the text's audio.
    audio_position: c_int,
    /// Samples from the start of the text's audio.
    sample: c_int,
    user_data: *mut c_void,
    /// A union; for a phoneme event its name, UTF-8, NUL-terminated unless 8 bytes long.
    id: EventId,
}

#[repr(C)]
#[derive(Clone, Copy)]
union EventId {
    number: c_int,
    name: *const c_char,
    string: [u8; 8],
}

#[cfg(target_pointer_width = "64")]
const _: () = {
    assert!(std::mem::size_of::<Event>() == 40);
    assert!(std::mem::offset_of!(Event, audio_position) == 16);
    assert!(std::mem::offset_of!(Event, sample) == 20);
    assert!(std::mem::offset_of!(Event, user_data) == 24);
    assert!(std::mem::offset_of!(Event, id) == 32);
};

/// `espeak_VOICE`.
#[repr(C)]
struct VoiceEntry {
    name: *const c_char,
    /// Pairs of a priority byte and a NUL-terminated language, ended by an empty one.
    languages: *const c_char,
    identifier: *const c_char,
    gender: u8,
    age: u8,
    variant: u8,
    xx1: u8,
    score: c_int,
    spare: *mut c_void,
}

type SynthCallback = unsafe extern "C" fn(*mut c_short, c_int, *mut Event) -> c_int;

/// The functions of a loaded libespeak-ng, kept with the library that holds them.
struct Api {
    initialize: unsafe extern "C" fn(c_int, c_int, *const c_char, c_int) -> c_int,
    set_synth_callback: unsafe extern "C" fn(Option<SynthCallback>),
    set_voice_by_name: unsafe extern "C" fn(*const c_char) -> c_int,
    set_voice_by_properties: unsafe extern "C" fn(*mut VoiceEntry) -> c_int,
    #[allow(clippy::type_complexity)]
    synth: unsafe extern "C" fn(
        *const c_void,
        usize,
        c_uint,
        c_int,
        c_uint,
        c_uint,
        *mut c_uint,
        *mut c_void,
    ) -> c_int,
    list_voices: unsafe extern "C" fn(*mut VoiceEntry) -> *const *const VoiceEntry,
    /// Last: the functions above point into it.
    _library: libloading::Library,
}

impl Api {
    fn load(path: &str) -> Result<Api, Error> {
        let missing = |e: libloading::Error| Error::NotInstalled {
            library: path.to_owned(),
            detail: e.to_string(),
        };
        // SAFETY: libespeak-ng's initializers only set up its own tables.
        let library = unsafe { libloading::Library::new(path) }.map_err(missing)?;
        // SAFETY: each symbol is given the type speak_lib.h declares for it.
        unsafe {
            Ok(Api {
                initialize: *library.get(b"espeak_Initialize\0").map_err(missing)?,
                set_synth_callback: *library.get(b"espeak_SetSynthCallback\0").map_err(missing)?,
                set_voice_by_name: *library.get(b"espeak_SetVoiceByName\0").map_err(missing)?,
                set_voice_by_properties: *library
                    .get(b"espeak_SetVoiceByProperties\0")
                    .map_err(missing)?,
                synth: *library.get(b"espeak_Synth\0").map_err(missing)?,
                list_voices: *library.get(b"espeak_ListVoices\0").map_err(missing)?,
                _library: library,
            })
        }
    }
}

/// The process's one espeak-ng synthesizer, initialized, with the voice it has set.
pub struct Engine {
    api: Api,
    sample_rate: u32,
    voice: Option<String>,
}

/// What one synthesis gathers, handed to the callback through `user_data`.
#[derive(Default)]
struct Take {
    samples: Vec<i16>,
    /// Each phoneme event: its first sample and its IPA name.
    marks: Vec<(u64, String)>,
}

/// Called by espeak_Synth, on the caller's thread, for each buffer of audio with the
/// events in it. Nothing in it can panic (the buffers only grow).
unsafe extern "C" fn collect(wav: *mut c_short, count: c_int, events: *mut Event) -> c_int {
    if events.is_null() {
        return 0;
    }
    // SAFETY: every event, the list's terminator too, carries the user_data that
    // `Engine::speak` passed: a `Take` it holds borrowed for the whole espeak_Synth call.
    let take = unsafe { (*events).user_data.cast::<Take>().as_mut() };
    let Some(take) = take else {
        return 1;
    };
    if !wav.is_null() && count > 0 {
        // SAFETY: espeak-ng hands `count` samples at `wav`.
        let audio = unsafe { std::slice::from_raw_parts(wav, count as usize) };
        take.samples.extend_from_slice(audio);
    }
    let mut event = events;
    loop {
        // SAFETY: the list ends with an event of type LIST_TERMINATED.
        let e = unsafe { &*event };
        if e.kind == EVENT_LIST_TERMINATED {
            break;
        }
        if e.kind == EVENT_PHONEME {
            // SAFETY: a phoneme event's id is its name, up to 8 bytes.
            let bytes = unsafe { e.id.string };
            let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
            let name = String::from_utf8_lossy(&bytes[..end]).into_owned();
            // `(en)`, `(de)`: a switch of language for a foreign word, no sound of its own.
            if !(name.starts_with('(') && name.ends_with(')')) {
                take.marks.push((e.sample.max(0) as u64, name));
            }
        }
        // SAFETY: not past the terminator.
        event = unsafe { event.add(1) };
    }
    0
}

static ENGINE: OnceLock<Result<Mutex<Engine>, Error>> = OnceLock::new();

impl Engine {
    /// The process's engine, loaded and initialized on first use (from
    /// [`LIBRARY_VARIABLE`]'s library if set, else [`DEFAULT_LIBRARY`]).
    pub fn get() -> Result<MutexGuard<'static, Engine>, Error> {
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
        let api = Api::load(path)?;
        let options = INITIALIZE_PHONEME_EVENTS | INITIALIZE_PHONEME_IPA | INITIALIZE_DONT_EXIT;
        // SAFETY: synchronous output (no audio device, no thread of its own); the data
        // from its default place.
        let rate =
            unsafe { (api.initialize)(AUDIO_OUTPUT_SYNCHRONOUS, 0, std::ptr::null(), options) };
        if rate <= 0 {
            return Err(Error::NoData);
        }
        // SAFETY: `collect` has the callback's signature and lives as long as the process.
        unsafe { (api.set_synth_callback)(Some(collect)) };
        Ok(Engine {
            api,
            sample_rate: rate as u32,
            voice: None,
        })
    }

    pub fn sample_rate(&self) -> u32 {
        self.sample_rate
    }

    /// The installed voices: each one's language (what `--voice` takes, as `en-us`) and
    /// its name, sorted by language.
    pub fn voices(&self) -> Vec<(String, String)> {
        let mut voices = Vec::new();
        // SAFETY: a NULL spec lists every voice; the list is NULL-terminated and its
        // strings live until the next call, all under this engine's lock.
        unsafe {
            let mut entry = (self.api.list_voices)(std::ptr::null_mut());
            while !entry.is_null() && !(*entry).is_null() {
                let v = &**entry;
                let text = |p: *const c_char| {
                    if p.is_null() {
                        String::new()
                    } else {
                        CStr::from_ptr(p).to_string_lossy().into_owned()
                    }
                };
                // The first language, past its priority byte.
                let language = if v.languages.is_null() {
                    String::new()
                } else {
                    text(v.languages.add(1))
                };
                voices.push((language, text(v.name)));
                entry = entry.add(1);
            }
        }
        voices.sort();
        voices
    }

    fn set_voice(&mut self, voice: &str) -> Result<(), Error> {
        if self.voice.as_deref() == Some(voice) {
            return Ok(());
        }
        let unknown = || Error::UnknownVoice(voice.to_owned());
        let name = CString::new(voice).map_err(|_| unknown())?;
        // SAFETY: a NUL-terminated name.
        if unsafe { (self.api.set_voice_by_name)(name.as_ptr()) } != EE_OK {
            // A language of the list (`en-gb`) that is no voice file's name, chosen as the
            // espeak-ng program chooses it: by its properties.
            if !self.voices().iter().any(|(language, _)| language == voice) {
                return Err(unknown());
            }
            let mut spec = VoiceEntry {
                name: std::ptr::null(),
                languages: name.as_ptr(),
                identifier: std::ptr::null(),
                gender: 0,
                age: 0,
                variant: 0,
                xx1: 0,
                score: 0,
                spare: std::ptr::null_mut(),
            };
            // SAFETY: a spec of a language alone, read during the call.
            if unsafe { (self.api.set_voice_by_properties)(&raw mut spec) } != EE_OK {
                return Err(unknown());
            }
        }
        self.voice = Some(voice.to_owned());
        Ok(())
    }

    /// The samples and phoneme events of `text` spoken with `voice`.
    fn speak(&mut self, voice: &str, text: &str) -> Result<Take, Error> {
        self.set_voice(voice)?;
        // A NUL would end the C string early: it is a space, as other control characters are to espeak-ng.
        let text = CString::new(text.replace('\0', " ")).expect("NULs replaced");
        let mut take = Take::default();
        let bytes = text.as_bytes_with_nul();
        // SAFETY: synchronous: `collect` gets `take` only until espeak_Synth returns. Text
        // alone: neither SSML nor phoneme input is asked for.
        let status = unsafe {
            (self.api.synth)(
                bytes.as_ptr().cast(),
                bytes.len(),
                0,
                POS_CHARACTER,
                0,
                CHARS_UTF8 | ENDPAUSE,
                std::ptr::null_mut(),
                (&raw mut take).cast(),
            )
        };
        if status != EE_OK {
            return Err(Error::Failed(status));
        }
        Ok(take)
    }
}

/// A speaker with an espeak-ng voice.
pub struct Espeak {
    voice: String,
    sample_rate: u32,
}

impl Espeak {
    /// Loads espeak-ng (once per process) and checks `voice` (default [`DEFAULT_VOICE`]).
    pub fn start(voice: Option<&str>) -> Result<Espeak, Error> {
        let voice = voice.unwrap_or(DEFAULT_VOICE).to_owned();
        let mut engine = Engine::get()?;
        engine.set_voice(&voice)?;
        Ok(Espeak {
            voice,
            sample_rate: engine.sample_rate(),
        })
    }

    pub fn voice(&self) -> &str {
        &self.voice
    }

    /// Synthesizes one sentence. Text without a letter or digit yields an empty utterance.
    pub fn synthesize(&mut self, text: &str) -> Result<Utterance, Error> {
        let mut utterance = Utterance::empty(text, self.sample_rate);
        if !crate::festival::scheme::is_speakable(text) {
            return Ok(utterance);
        }
        let take = Engine::get()?.speak(&self.voice, text)?;
        utterance.phones = phones(&take.marks, take.samples.len() as u64, self.sample_rate);
        utterance.samples = take.samples;
        Ok(utterance)
    }
}

impl super::Speaker for Espeak {
    fn synthesize(&mut self, sentence: &str) -> Result<Utterance, super::Error> {
        Ok(Espeak::synthesize(self, sentence)?)
    }

    fn sample_rate(&mut self) -> Result<u32, super::Error> {
        Ok(self.sample_rate)
    }
}

/// The paper's labels for one of espeak-ng's IPA phoneme names: silence for an empty one
/// (its pauses), several for a name that holds several phones (`ɔːɹ`); an unknown one is
/// the fallback, with a warning once per name.
pub fn labels(ipa: &str) -> Vec<Phoneme> {
    if ipa.trim().is_empty() {
        return vec![Phoneme::Silence];
    }
    match Phoneme::lookup_ipa_sequence(ipa) {
        Some(labels) if !labels.is_empty() => labels,
        _ => vec![Phoneme::from_phone(PhoneSet::Ipa, ipa)],
    }
}

/// The phones of an utterance from its phoneme events (first sample, IPA name) and its
/// length: each starts at its event and ends where the next starts, the last at the end
/// of the audio; audio before the first event is silence. A name of several phones
/// shares its time among them equally; silences next to each other are one.
fn phones(marks: &[(u64, String)], total: u64, rate: u32) -> Vec<Phone> {
    let seconds = |s: u64| s as f64 / f64::from(rate);
    let mut spans: Vec<(u64, u64, &str)> = Vec::with_capacity(marks.len() + 1);
    if let Some(&(first, _)) = marks.first()
        && first > 0
    {
        spans.push((0, first.min(total), ""));
    }
    for (i, (start, name)) in marks.iter().enumerate() {
        let end = marks.get(i + 1).map_or(total, |m| m.0).min(total);
        let start = (*start).min(end);
        spans.push((start, end, name));
    }
    let mut out: Vec<Phone> = Vec::with_capacity(spans.len());
    for (start, end, name) in spans {
        if end <= start {
            continue;
        }
        let labels = labels(name);
        let n = labels.len() as u64;
        for (k, phoneme) in labels.into_iter().enumerate() {
            let k = k as u64;
            let (a, b) = (
                start + (end - start) * k / n,
                start + (end - start) * (k + 1) / n,
            );
            match out.last_mut() {
                Some(last) if phoneme == Phoneme::Silence && last.phoneme == Phoneme::Silence => {
                    last.end = seconds(b);
                }
                _ => out.push(Phone {
                    name: if name.is_empty() {
                        "_".into()
                    } else {
                        name.to_owned()
                    },
                    phoneme,
                    start: seconds(a),
                    end: seconds(b),
                }),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use Phoneme::*;

    #[test]
    fn stress_and_length_are_stripped() {
        assert_eq!(labels("ˈɑː"), [Aa]);
        assert_eq!(labels("ˌeɪ"), [Ei]);
        assert_eq!(labels("m"), [M]);
        assert_eq!(labels("ɐ"), [Uh]);
        assert_eq!(labels("ᵻ"), [I]);
        // The dental t of Caribbean English, the voiceless w of Scottish "which".
        assert_eq!(labels("t\u{32a}"), [T]);
        assert_eq!(labels("ʍ"), [W]);
    }

    #[test]
    fn a_name_of_several_phones_is_each_of_them() {
        assert_eq!(labels("ɔːɹ"), [Oo, R]);
        assert_eq!(labels("ɑːɹ"), [Aa, R]);
        assert_eq!(labels("aɪɚ"), [Ai, Er]);
        // The longest known phone first: a diphthong, not two vowels.
        assert_eq!(labels("oʊ"), [Ou]);
    }

    #[test]
    fn pauses_are_silence_and_unknown_names_the_fallback() {
        assert_eq!(labels(""), [Silence]);
        assert_eq!(labels("ʘ"), [crate::phoneme::FALLBACK]);
        assert_eq!(labels("ˈʘ"), [crate::phoneme::FALLBACK]);
    }

    #[test]
    fn phones_run_from_event_to_event_and_the_last_to_the_end() {
        let marks = [
            (100, "m".to_owned()),
            (300, "ɔːɹ".to_owned()),
            (700, "".to_owned()),
            (750, "".to_owned()),
        ];
        let p = phones(&marks, 1000, 1000);
        let got: Vec<(Phoneme, f64, f64)> = p.iter().map(|p| (p.phoneme, p.start, p.end)).collect();
        assert_eq!(
            got,
            [
                (Silence, 0.0, 0.1),
                (M, 0.1, 0.3),
                (Oo, 0.3, 0.5),
                (R, 0.5, 0.7),
                (Silence, 0.7, 1.0),
            ]
        );
    }

    #[test]
    fn phones_of_no_time_are_dropped() {
        let marks = [
            (0, "m".to_owned()),
            (0, "b".to_owned()),
            (10, "".to_owned()),
        ];
        let p = phones(&marks, 10, 1000);
        assert_eq!(p.len(), 1);
        assert_eq!((p[0].phoneme, p[0].start, p[0].end), (B, 0.0, 0.01));
    }
}
