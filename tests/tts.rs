//! `say --tts espeak-ng` and `--tts flite` judged by outside tools: the MP4 (ffprobe,
//! ffmpeg) carries the audio the engine's own program (`espeak-ng`, `flite`) writes for the
//! same text, and the lips close at the engine's bilabials; hostile text is read as text; a
//! missing engine or voice is one sentence.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use common::video::{Video, decode as decode_video, difference, moving as mouth};

use miketalk_core::phoneme::Phoneme;
use miketalk_core::speech::Phone;
use miketalk_core::tts::espeak::{self, Espeak};
use miketalk_core::tts::flite;

/// Three m's, a p and two b's.
const SENTENCE: &str = "Mama made a pie for Bob.";
const VOICE: &str = "en-us";
const FPS: u32 = 25;
/// How close the candidate's bilabial frame must be to the reference's: a tenth of the
/// way from closed to open (as tests/recording.rs judges).
const MATCH: f64 = 0.1;
const AUDIO_TOLERANCE_MS: f64 = 5.0;

/// The engines under test.
#[derive(Debug, Clone, Copy)]
enum Engine {
    Espeak,
    Flite,
}

impl Engine {
    fn name(self) -> &'static str {
        match self {
            Engine::Espeak => "espeak-ng",
            Engine::Flite => "flite",
        }
    }

    fn voice(self) -> &'static str {
        match self {
            Engine::Espeak => VOICE,
            Engine::Flite => flite::DEFAULT_VOICE,
        }
    }

    /// The phones of `text` and its audio in `wav`, as miketalk drives the library: from
    /// `miketalk phonemes --tts NAME`, a process of its own, where the sentence is the
    /// first the engine speaks (espeak-ng's audio for a sentence depends by a few
    /// milliseconds on what it spoke before).
    fn phones(self, text: &str, wav: &Path, dir: &Path) -> Vec<Phone> {
        let json = common::ok(&miketalk(
            &[
                "phonemes",
                "--tts",
                self.name(),
                "--voice",
                self.voice(),
                "--format",
                "json",
                "--wav",
                wav.to_str().unwrap(),
                text,
            ],
            dir,
        ));
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        v["phones"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| Phone {
                name: p["phone"].as_str().unwrap().to_owned(),
                phoneme: Phoneme::from_label(p["label"].as_str().unwrap()).unwrap(),
                start: p["start"].as_f64().unwrap(),
                end: p["end"].as_f64().unwrap(),
            })
            .collect()
    }

    /// The engine's own program writing `text` to `wav`.
    fn program(self, text: &str, wav: &Path) {
        let mut command = match self {
            Engine::Espeak => {
                let mut c = Command::new("espeak-ng");
                c.args(["-v", VOICE, "-w"]).arg(wav).arg(text);
                c
            }
            Engine::Flite => {
                let mut c = Command::new("flite");
                c.args(["-voice", flite::DEFAULT_VOICE, "-t", text, "-o"])
                    .arg(wav);
                c
            }
        };
        let o = command
            .output()
            .unwrap_or_else(|e| panic!("{} (scripts/setup.sh installs it): {e}", self.name()));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

/// What every test of an engine reads, made once: its phones of SENTENCE (from the
/// library), its program's WAV of it, the `say --tts NAME` MP4, and the reference render
/// of the program's WAV with those phones as a timing file.
struct Fixture {
    dir: PathBuf,
    phones: Vec<Phone>,
    wav: PathBuf,
    mp4: PathBuf,
    candidate: Video,
    reference: Video,
    mouth: Vec<usize>,
}

fn miketalk(args: &[&str], dir: &Path) -> Output {
    common::run(args, dir)
}

fn say(args: &[&str], dir: &Path) -> Output {
    let mut all: Vec<String> = vec!["say".into()];
    all.extend(args.iter().map(|s| s.to_string()));
    all.extend(common::video::still_face(FPS, common::small_model().1));
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    miketalk(&all, dir)
}

/// The phones as a TSV of start, end and the paper's label, which are mrpa's names.
fn label_tsv(phones: &[Phone], shift: f64) -> String {
    let end = phones.last().unwrap().end;
    phones.iter().fold(String::new(), |mut s, p| {
        let (a, b) = if p.start == 0.0 {
            (0.0, (p.end + shift).min(end))
        } else {
            ((p.start + shift).min(end), (p.end + shift).min(end))
        };
        let label = match p.phoneme {
            Phoneme::Silence => "#",
            other => other.label(),
        };
        if b > a {
            writeln!(s, "{a:.6}\t{b:.6}\t{label}").unwrap();
        }
        s
    })
}

/// `say --audio` of the program's WAV with the phones (shifted by `shift` s) as timings.
fn render_recording(dir: &Path, wav: &Path, phones: &[Phone], shift: f64, name: &str) -> Video {
    let tsv = dir.join(format!("{name}.tsv"));
    std::fs::write(&tsv, label_tsv(phones, shift)).unwrap();
    let out = dir.join(format!("{name}.mp4"));
    let o = say(
        &[
            "--audio",
            wav.to_str().unwrap(),
            "--timings",
            tsv.to_str().unwrap(),
            "--phone-set",
            "mrpa",
            "-o",
            out.to_str().unwrap(),
        ],
        dir,
    );
    common::ok(&o);
    decode_video(&out)
}

fn fixture(engine: Engine) -> &'static Fixture {
    static ESPEAK: OnceLock<Fixture> = OnceLock::new();
    static FLITE: OnceLock<Fixture> = OnceLock::new();
    let once = match engine {
        Engine::Espeak => &ESPEAK,
        Engine::Flite => &FLITE,
    };
    once.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("tts-{}", engine.name()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let library = dir.join("library.wav");
        let phones = engine.phones(SENTENCE, &library, &dir);
        let wav = dir.join("program.wav");
        engine.program(SENTENCE, &wav);
        let (program, library) = (read_wav(&wav).1, read_wav(&library).1);
        // The library, as miketalk drives it, speaks as the program does.
        assert_eq!(library.len(), program.len());
        let (lag, c) = common::align(&program, &library, 50);
        assert!(lag == 0 && c > 0.999, "lag {lag}, correlation {c}");
        let mp4 = dir.join("say.mp4");
        let o = say(
            &[
                "--tts",
                engine.name(),
                "--voice",
                engine.voice(),
                SENTENCE,
                "-o",
                mp4.to_str().unwrap(),
            ],
            &dir,
        );
        common::ok(&o);
        let candidate = decode_video(&mp4);
        let reference = render_recording(&dir, &wav, &phones, 0.0, "reference");
        let mouth = mouth(&reference);
        assert!(mouth.len() > 100, "the reference's mouth never moves");
        Fixture {
            dir,
            phones,
            wav,
            mp4,
            candidate,
            reference,
            mouth,
        }
    })
}

fn read_wav(path: &Path) -> (u32, Vec<i16>) {
    let mut reader = hound::WavReader::open(path).unwrap();
    let rate = reader.spec().sample_rate;
    (rate, reader.samples::<i16>().map(Result::unwrap).collect())
}

/// For each bilabial of espeak's (m, b, p), the frame at its middle in the reference,
/// how close `candidate` comes to it within ±1 frame, and how far that closed frame is
/// from the reference's most open one: (frame, best, span).
fn bilabial_matches(f: &Fixture, candidate: &Video) -> Vec<(usize, f64, f64)> {
    let reference = &f.reference;
    let d = |a: &[u8], b: &[u8]| difference(&f.mouth, a, b);
    let rest = &reference.frames[0];
    let open = reference
        .frames
        .iter()
        .max_by(|a, b| d(a, rest).total_cmp(&d(b, rest)))
        .unwrap();
    f.phones
        .iter()
        .filter(|p| matches!(p.phoneme, Phoneme::M | Phoneme::B | Phoneme::P))
        .map(|p| {
            let k = ((p.start + p.end) / 2.0 * f64::from(FPS)).floor() as usize;
            let closed = &reference.frames[k];
            let best = (k.saturating_sub(1)..=k + 1)
                .filter_map(|j| candidate.frames.get(j))
                .map(|c| d(c, closed))
                .fold(f64::INFINITY, f64::min);
            (k, best, d(closed, open))
        })
        .collect()
}

fn reports_the_sentences_bilabials(engine: Engine) {
    let f = fixture(engine);
    let bilabials: Vec<Phoneme> = f
        .phones
        .iter()
        .map(|p| p.phoneme)
        .filter(|p| matches!(p, Phoneme::M | Phoneme::B | Phoneme::P))
        .collect();
    use Phoneme::{B, M, P};
    assert_eq!(bilabials, [M, M, M, P, B, B], "{:?}", f.phones);
    // One timeline, end to end: each phone where the last ended.
    for w in f.phones.windows(2) {
        assert!((w[0].end - w[1].start).abs() < 1e-9, "{w:?}");
    }
    assert_eq!(f.phones.last().unwrap().phoneme, Phoneme::Silence);
}

fn the_mp4_has_h264_and_aac_of_the_speechs_length(engine: Engine) {
    let f = fixture(engine);
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-show_entries", "stream=codec_name,duration"])
        .args(["-of", "csv=p=0"])
        .arg(&f.mp4)
        .output()
        .unwrap();
    let text = String::from_utf8(probe.stdout).unwrap();
    let streams: Vec<(String, f64)> = text
        .lines()
        .map(|l| {
            let (codec, duration) = l.split_once(',').unwrap();
            (codec.to_owned(), duration.parse().unwrap())
        })
        .collect();
    let (rate, wav) = read_wav(&f.wav);
    let seconds = wav.len() as f64 / f64::from(rate);
    eprintln!("{streams:?}, the speech {seconds:.3} s");
    let codecs: Vec<&str> = streams.iter().map(|(c, _)| c.as_str()).collect();
    assert_eq!(codecs.len(), 2, "{text}");
    assert!(
        codecs.contains(&"h264") && codecs.contains(&"aac"),
        "{text}"
    );
    for (codec, duration) in &streams {
        assert!(
            (duration - seconds).abs() < 0.1,
            "{codec} lasts {duration} s, the speech {seconds:.3} s"
        );
    }
}

fn the_mp4s_audio_is_what_the_program_says(engine: Engine) {
    let f = fixture(engine);
    let (rate, wav) = read_wav(&f.wav);
    let decoded = common::ffmpeg_audio(&f.mp4, rate);
    let (lag, correlation) = common::align(&wav, &decoded, i64::from(rate) / 50);
    let lag_ms = lag as f64 * 1000.0 / f64::from(rate);
    eprintln!(
        "lag {lag_ms:.3} ms, correlation {correlation:.4}, {} of {} samples",
        decoded.len(),
        wav.len()
    );
    assert!(
        lag_ms.abs() <= AUDIO_TOLERANCE_MS,
        "the voice is {lag_ms:.2} ms off"
    );
    assert!(correlation > 0.9, "correlation {correlation:.3}");
}

fn the_lips_close_at_the_bilabials(engine: Engine) {
    let f = fixture(engine);
    let (c, r) = (&f.candidate, &f.reference);
    assert_eq!((c.width, c.height), (r.width, r.height));
    let (n, m) = (r.frames.len() as i64, c.frames.len() as i64);
    assert!((n - m).abs() <= 1, "{m} frames, the reference {n}");
    let matches = bilabial_matches(f, c);
    eprintln!("{}: {matches:.2?}", engine.name());
    assert_eq!(matches.len(), 6);
    for (k, best, span) in matches {
        assert!(span > 4.0, "frame {k} is no closure: {span:.2} from open");
        assert!(
            best < MATCH * span,
            "at frame {k} the lips differ by {best:.2} (closed to open: {span:.2})"
        );
    }
}

fn a_mouth_120_ms_late_does_not_match(engine: Engine) {
    let f = fixture(engine);
    let late = render_recording(&f.dir, &f.wav, &f.phones, 0.12, "late");
    let matches = bilabial_matches(f, &late);
    eprintln!("late: {matches:.2?}");
    let missed = matches
        .iter()
        .filter(|(_, best, span)| *best >= MATCH * span)
        .count();
    assert!(missed >= 2, "a 120 ms shift went unseen: {matches:?}");
}

#[test]
fn espeak_reports_the_sentences_bilabials() {
    reports_the_sentences_bilabials(Engine::Espeak);
}

#[test]
fn flite_reports_the_sentences_bilabials() {
    reports_the_sentences_bilabials(Engine::Flite);
}

#[test]
fn espeak_mp4_has_h264_and_aac_of_the_speechs_length() {
    the_mp4_has_h264_and_aac_of_the_speechs_length(Engine::Espeak);
}

#[test]
fn flite_mp4_has_h264_and_aac_of_the_speechs_length() {
    the_mp4_has_h264_and_aac_of_the_speechs_length(Engine::Flite);
}

#[test]
fn espeak_mp4s_audio_is_what_the_espeak_ng_program_says() {
    the_mp4s_audio_is_what_the_program_says(Engine::Espeak);
}

#[test]
fn flite_mp4s_audio_is_what_the_flite_program_says() {
    the_mp4s_audio_is_what_the_program_says(Engine::Flite);
}

#[test]
fn the_lips_close_at_espeaks_bilabials() {
    the_lips_close_at_the_bilabials(Engine::Espeak);
}

#[test]
fn the_lips_close_at_flites_bilabials() {
    the_lips_close_at_the_bilabials(Engine::Flite);
}

#[test]
fn a_mouth_120_ms_late_does_not_match_espeak() {
    a_mouth_120_ms_late_does_not_match(Engine::Espeak);
}

#[test]
fn a_mouth_120_ms_late_does_not_match_flite() {
    a_mouth_120_ms_late_does_not_match(Engine::Flite);
}

/// The sounds of `text` as espeak-ng speaks it through miketalk.
fn spoken(text: &str) -> Vec<Phoneme> {
    let mut speaker = Espeak::start(Some(VOICE)).unwrap();
    let u = speaker.synthesize(text).unwrap();
    assert!(!u.samples.is_empty(), "{text:?} made no audio");
    u.phones
        .iter()
        .map(|p| p.phoneme)
        .filter(|&p| p != Phoneme::Silence)
        .collect()
}

#[test]
fn markup_and_phoneme_input_are_read_as_text() {
    // As phonemes, [[h@'loU]] would be "hello": h @ l ou, four sounds. As text, it is
    // read out: "aitch at" …
    let phonemes = spoken("[[h@'loU]]");
    assert!(phonemes.len() >= 6, "{phonemes:?}");
    assert_eq!(phonemes[..2], [Phoneme::Ei, Phoneme::Ch], "{phonemes:?}");
    // As SSML <speak> would be silent; as text it is a word with an s, a p and a k.
    let speak = spoken("<speak>hi</speak>");
    assert!(
        [Phoneme::S, Phoneme::P, Phoneme::K]
            .iter()
            .all(|p| speak.contains(p)),
        "{speak:?}"
    );
    assert!(!spoken("a\u{1}\u{7}\u{1b}\0b").is_empty());
}

#[test]
fn ten_thousand_characters_are_spoken_sentence_by_sentence() {
    let text = "Bob made a pie. ".repeat(625);
    assert_eq!(text.len(), 10_000);
    let mut speaker = Espeak::start(Some(VOICE)).unwrap();
    let speech = miketalk_core::tts::Speech::new(&mut speaker, &text);
    let mut end = 0;
    let mut count = 0;
    for u in speech {
        let u = u.unwrap();
        assert_eq!(u.offset, end);
        end += u.samples.len() as u64;
        count += 1;
    }
    assert_eq!(count, 625);
}

#[test]
fn hostile_text_through_say_is_spoken_or_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mp4");
    let out = out.to_str().unwrap();
    for engine in ["espeak-ng", "flite"] {
        for text in [
            "[[h@'loU]]",
            "<speak><audio src='/etc/passwd'/></speak>",
            "a\u{7}\u{1b}[31mb",
        ] {
            let o = say(&["--tts", engine, text, "-o", out], dir.path());
            assert!(
                o.status.success(),
                "{engine} {text:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        for text in ["", "  ", "...", "\u{1}"] {
            let o = say(&["--tts", engine, text, "-o", out], dir.path());
            common::fails_with(&o, "nothing");
        }
    }
}

/// A run that failed with `code` and one line on stderr holding each of `expected`.
fn one_sentence(o: &Output, code: i32, expected: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    for e in expected {
        assert!(err.contains(e), "expected {e:?} in {err:?}");
    }
}

#[test]
fn a_missing_library_an_unknown_engine_or_voice_is_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mp4");
    let out = out.to_str().unwrap();
    let mut args: Vec<String> = vec!["say".into(), "--tts".into(), "espeak-ng".into()];
    args.extend(["hi".into(), "-o".into(), out.into()]);
    let o = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(&args)
        .env("MIKETALK_DATA", dir.path())
        .env(espeak::LIBRARY_VARIABLE, "/nonexistent/libespeak-ng.so.1")
        .output()
        .unwrap();
    // As a missing Festival is: the machine lacks a package, and the sentence names it.
    one_sentence(
        &o,
        1,
        &[
            "espeak-ng is not installed",
            "apt-get install libespeak-ng1",
        ],
    );
    assert!(!Path::new(out).exists());
    let o = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["say", "--tts", "flite", "hi", "-o", out])
        .env("MIKETALK_DATA", dir.path())
        .env(flite::LIBRARY_VARIABLE, "/nonexistent/libflite.so.1")
        .output()
        .unwrap();
    one_sentence(
        &o,
        1,
        &["Flite is not installed", "apt-get install libflite1"],
    );
    let o = say(
        &["--tts", "flite", "--voice", "../x", "hi", "-o", out],
        dir.path(),
    );
    common::fails_with(&o, "Flite voice \"../x\" is not installed");
    let o = say(&["--tts", "sam", "hi", "-o", out], dir.path());
    common::fails_with(&o, "unknown speech engine \"sam\"");
    let o = say(
        &["--tts", "espeak-ng", "--voice", "nobody", "hi", "-o", out],
        dir.path(),
    );
    common::fails_with(&o, "espeak-ng voice \"nobody\" is not installed");
    let o = miketalk(&["voices", "--tts", "sam"], dir.path());
    common::fails_with(&o, "unknown speech engine");
}

#[test]
fn a_language_of_the_list_is_a_voice() {
    // en-gb names no voice file (that is gmw/en): it is chosen by its language.
    let british = Espeak::start(Some("en-gb"))
        .unwrap()
        .synthesize("tomato")
        .unwrap();
    let american = Espeak::start(Some(VOICE))
        .unwrap()
        .synthesize("tomato")
        .unwrap();
    assert_ne!(british.samples, american.samples);
    assert!(Espeak::start(Some("en-xx")).is_err());
}

#[test]
fn voices_lists_espeaks_languages() {
    let dir = tempfile::tempdir().unwrap();
    let listed = common::ok(&miketalk(&["voices", "--tts", "espeak-ng"], dir.path()));
    let default: Vec<&str> = listed
        .lines()
        .filter(|l| l.ends_with("(default)"))
        .collect();
    assert_eq!(default.len(), 1, "{listed}");
    assert!(default[0].starts_with("en-us "), "{listed}");
    assert!(listed.lines().any(|l| l.starts_with("en-gb")), "{listed}");
}

/// `miketalksrc tts=espeak-ng` into fakesinks, with `live`; the bus's EOS (live: the end
/// of its text's utterance) or error, and the audio pad's sample rate.
fn element_run(live: bool) -> (gstreamer::Message, Option<i32>) {
    use gstreamer as gst;
    use gstreamer::prelude::*;
    static INIT: std::sync::Once = std::sync::Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstmiketalk::register_static().unwrap();
    });
    let (_, model) = common::small_model();
    let description = format!(
        "miketalksrc name=s tts=espeak-ng text=\"{SENTENCE}\" model={} blinks=false \
         head-motion=0 is-live={live} s.video ! fakesink s.audio ! fakesink sync=false",
        model.display()
    );
    let pipeline = gst::parse::launch(&description).unwrap();
    let pipeline = pipeline.downcast::<gst::Pipeline>().unwrap();
    let source = pipeline.by_name("s").unwrap();
    assert_eq!(
        source.property::<gstmiketalk::Tts>("tts"),
        gstmiketalk::Tts::EspeakNg
    );
    let bus = pipeline.bus().unwrap();
    let _ = pipeline.set_state(gst::State::Playing);
    // A bound on a hang, not a measure of speed: the sentence renders in well under a second.
    let ended = |m: &gst::Message| match m.view() {
        gst::MessageView::Element(e) => {
            live && e
                .structure()
                .is_some_and(|s| s.name() == "miketalk-utterance-end")
        }
        _ => true,
    };
    let msg = std::iter::from_fn(|| {
        bus.timed_pop_filtered(
            gst::ClockTime::from_seconds(90),
            &[
                gst::MessageType::Eos,
                gst::MessageType::Error,
                gst::MessageType::Element,
            ],
        )
    })
    .find(ended)
    .expect("EOS, an utterance's end or an error");
    let rate = source
        .static_pad("audio")
        .and_then(|p| p.current_caps())
        .and_then(|c| c.structure(0).and_then(|s| s.get::<i32>("rate").ok()));
    pipeline.set_state(gst::State::Null).unwrap();
    (msg, rate)
}

#[test]
fn the_element_speaks_with_espeak_ng_live_and_not() {
    let (msg, rate) = element_run(false);
    assert!(
        matches!(msg.view(), gstreamer::MessageView::Eos(_)),
        "{msg:?}"
    );
    assert_eq!(rate, Some(22_050));
    let (msg, rate) = element_run(true);
    let gstreamer::MessageView::Element(end) = msg.view() else {
        panic!("not the utterance's end: {msg:?}");
    };
    let outcome = end
        .structure()
        .and_then(|s| s.get::<String>("outcome").ok());
    assert_eq!(outcome.as_deref(), Some("done"), "{msg:?}");
    assert_eq!(rate, Some(22_050));
}

/// French, live: `serve --tts espeak-ng --voice fr` into a recording carries what the
/// `espeak-ng -v fr` program says for the same text, at a frame's start, and the mouth
/// moves while it is said (the face otherwise still: no blinks, no head motion).
#[test]
fn the_daemon_speaks_french_live_with_espeak_ng() {
    const FRENCH: &str = "Bonjour, je suis un visage qui parle français.";
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fr.mp4");
    let served = common::served::Served::start_pipeline(
        "record",
        &[
            "--tts",
            "espeak-ng",
            "--voice",
            "fr",
            "--blinks",
            "off",
            "--head-motion",
            "0",
            "-o",
            out.to_str().unwrap(),
        ],
    );
    // A second of the face at rest first.
    served.wait_for_status("the stream", std::time::Duration::from_secs(30), |s| {
        s["frames"].as_u64().is_some_and(|n| n >= u64::from(FPS))
    });
    let body = serde_json::json!({ "text": FRENCH }).to_string();
    let (code, answer) = served.json("POST", "/v1/say", &body);
    assert_eq!(code, 202, "{answer}");
    served.wait_for_status(
        "the French sentence",
        std::time::Duration::from_secs(60),
        |s| s["spoken"] == 1 && s["state"] == "idle",
    );
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
    assert!(log.contains("the voice fr"), "{log}");
    // Every French phone has a mouth shape: none falls back to the schwa.
    assert!(!log.contains("unknown ipa phone"), "{log}");

    let wav = dir.path().join("fr.wav");
    let o = Command::new("espeak-ng")
        .args(["-v", "fr", "-w"])
        .arg(&wav)
        .arg(FRENCH)
        .output()
        .expect("espeak-ng (scripts/setup.sh installs it)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (rate, reference) = read_wav(&wav);
    let decoded = common::ffmpeg_audio(&out, rate);
    let loud = |s: &[i16]| s.iter().position(|v| v.unsigned_abs() > 300).unwrap();
    let slack = i64::from(rate) / 50;
    let from = (loud(&decoded) as i64 - loud(&reference) as i64 - slack).max(0);
    let (lag, correlation) = common::align(&reference, &decoded[from as usize..], slack);
    let start = (from + lag) as f64 / f64::from(rate);
    eprintln!("French: starts at {start:.3} s, correlation {correlation:.4}");
    assert!(correlation > 0.9, "correlation {correlation:.3}");

    // Before the voice, the face at rest; while it speaks, the mouth moves.
    let video = decode_video(&out);
    let first = (start * f64::from(FPS)) as usize;
    let spoken = reference.len() * FPS as usize / rate as usize;
    assert!(
        video.frames.len() > first + spoken,
        "{} frames",
        video.frames.len()
    );
    let rest = &video.frames[0];
    // The bytes that move by more than coding noise anywhere in the recording: the mouth.
    let lips = mouth(&video);
    assert!(lips.len() > 100, "{} bytes moved", lips.len());
    let moved = |f: &Vec<u8>| difference(&lips, f, rest) > 4.0;
    assert!(first >= FPS as usize, "the voice starts at {start:.3} s");
    assert!(
        video.frames[..first - 2].iter().all(|f| !moved(f)),
        "the face moved before it spoke"
    );
    let moving = video.frames[first..first + spoken]
        .iter()
        .filter(|f| moved(f))
        .count();
    assert!(
        moving * 2 > spoken,
        "the face moved in {moving} of the {spoken} frames of its speech"
    );
}
