//! `say --audio … --recognize` against Festival itself: pocketsphinx's phones of Festival's
//! speech close the lips where Festival's own bilabials do; loudness alone does not. And the
//! recognizer of streamed speech against Festival's phones and the whole-file search.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_check as gst_check;
use miketalk_core::phoneme::{PhoneSet, Phoneme};
use miketalk_core::recognize::{self, Listener, Stream};
use miketalk_core::speech::Phone as CorePhone;

use common::video::{Video, decode as decode_video, moving as mouth};

/// Sentences with many p, b and m, spoken in one run of Festival.
const TEXT: &str = "Mama made a pie for Bob. Peter bought a map and a pump. \
                    My brother Sam keeps a bamboo lamp by the pool.";
const FPS: u32 = 25;
/// A candidate closes the lips at a reference closure if, within ±1 frame, its mouth is
/// within this share of the way from the reference's closed frame to its most open one.
const CLOSED: f64 = 0.25;
/// The share of Festival's bilabials the recognized render must close.
const RECOGNIZED_HITS: f64 = 0.8;
/// How many fewer (as a share of all) the loudness-only render must close.
const CONTROL_MARGIN: f64 = 0.25;

/// One phone of Festival's, as `miketalk phonemes --format json` prints it.
#[derive(Debug, Clone)]
struct Phone {
    name: String,
    start: f64,
    end: f64,
}

/// Festival's phones and audio of TEXT, and the Festival-driven reference render, made once.
struct Fixture {
    dir: PathBuf,
    phones: Vec<Phone>,
    wav: PathBuf,
    reference: Video,
    /// The bytes of a frame where the mouth is: those that move in the reference.
    mouth: Vec<usize>,
}

/// The Python scripts/setup.sh installed, as this process (not the test's data folder)
/// finds it.
fn python() -> PathBuf {
    static PYTHON: OnceLock<PathBuf> = OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let python = miketalk_core::recognize::python();
            assert!(
                python.is_file(),
                "{} is missing: run scripts/setup.sh (it installs pocketsphinx)",
                python.display()
            );
            python
        })
        .clone()
}

/// miketalk with `args`, its data folder `data`, its recognizer `python`.
fn miketalk(args: &[&str], data: &Path, python: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .env("MIKETALK_DATA", data)
        .env(miketalk_core::recognize::PYTHON_VAR, python)
        .output()
        .unwrap()
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("recognize");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (_, model) = common::small_model();
        let wav = dir.join("speech.wav");
        let json = common::ok(&common::run(
            &[
                "phonemes",
                "--format",
                "json",
                TEXT,
                "--wav",
                wav.to_str().unwrap(),
            ],
            &dir,
        ));
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let phones: Vec<Phone> = v["phones"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| Phone {
                name: p["phone"].as_str().unwrap().to_owned(),
                start: p["start"].as_f64().unwrap(),
                end: p["end"].as_f64().unwrap(),
            })
            .collect();
        let reference = dir.join("ref.mp4");
        let mut args = vec![
            "say".to_owned(),
            TEXT.to_owned(),
            "-o".into(),
            reference.to_str().unwrap().into(),
        ];
        args.extend(common::video::still_face(FPS, model));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        common::ok(&common::run(&args, &dir));
        let reference = decode_video(&reference);
        let mouth = mouth(&reference);
        assert!(mouth.len() > 100, "the reference's mouth never moves");
        Fixture {
            dir,
            phones,
            wav,
            reference,
            mouth,
        }
    })
}

/// Mean absolute difference of two frames' mouths, per channel value (0–255).
fn difference(a: &[u8], b: &[u8]) -> f64 {
    common::video::difference(&fixture().mouth, a, b)
}

/// `say --audio speech.wav` with `extra` into `name`.mp4, decoded.
fn render(name: &str, extra: &[&str]) -> Video {
    let f = fixture();
    let (_, model) = common::small_model();
    let out = f.dir.join(format!("{name}.mp4"));
    let mut args: Vec<String> = vec![
        "say".into(),
        "--audio".into(),
        f.wav.to_str().unwrap().into(),
        "-o".into(),
        out.to_str().unwrap().into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(common::video::still_face(FPS, model));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::ok(&miketalk(&args, &f.dir, &python()));
    decode_video(&out)
}

/// For each of Festival's bilabials that closes the reference's lips (its middle frame well
/// away from the most open frame), how near `candidate` comes to that closed mouth within
/// ±1 frame, as a share of the way from closed to open.
fn closures(candidate: &Video) -> Vec<(usize, f64)> {
    let f = fixture();
    let reference = &f.reference;
    let rest = &reference.frames[0];
    let open = reference
        .frames
        .iter()
        .max_by(|a, b| difference(a, rest).total_cmp(&difference(b, rest)))
        .unwrap();
    f.phones
        .iter()
        .filter(|p| matches!(p.name.as_str(), "p" | "b" | "m"))
        .filter_map(|p| {
            let k = ((p.start + p.end) / 2.0 * f64::from(FPS)).floor() as usize;
            let closed = &reference.frames[k];
            let span = difference(closed, open);
            (span > 4.0).then(|| {
                let best = (k.saturating_sub(1)..=k + 1)
                    .filter_map(|j| candidate.frames.get(j))
                    .map(|c| difference(c, closed))
                    .fold(f64::INFINITY, f64::min);
                (k, best / span)
            })
        })
        .collect()
}

/// The share of the reference's closures `candidate` closes, with the detail.
fn hit_rate(name: &str, candidate: &Video) -> f64 {
    let c = closures(candidate);
    assert!(c.len() >= 12, "too few reference closures: {c:?}");
    let hits = c.iter().filter(|(_, share)| *share < CLOSED).count();
    let rate = hits as f64 / c.len() as f64;
    eprintln!("{name}: {hits}/{} closed ({rate:.2}): {c:.2?}", c.len());
    rate
}

fn recognized() -> &'static Video {
    static VIDEO: OnceLock<Video> = OnceLock::new();
    VIDEO.get_or_init(|| render("recognized", &["--recognize"]))
}

#[test]
fn recognized_bilabials_close_with_festivals() {
    let video = recognized();
    let n = fixture().reference.frames.len() as i64;
    assert!((video.frames.len() as i64 - n).abs() <= 1);
    let rate = hit_rate("recognized", video);
    assert!(
        rate >= RECOGNIZED_HITS,
        "recognized: {rate:.2} of the closures closed"
    );
}

/// The control: the same measure fails the jaw that follows loudness alone.
#[test]
fn loudness_alone_closes_clearly_fewer() {
    let recognized = hit_rate("recognized", recognized());
    let loudness = hit_rate("loudness", &render("loudness", &[]));
    assert!(
        loudness <= recognized - CONTROL_MARGIN,
        "loudness {loudness:.2} against recognized {recognized:.2}"
    );
}

#[test]
fn a_missing_recognizer_is_one_sentence_naming_setup() {
    let dir = tempfile::tempdir().unwrap();
    let wav = fixture().wav.to_str().unwrap();
    let out = dir.path().join("out.mp4");
    let o = miketalk(
        &[
            "say",
            "--audio",
            wav,
            "--recognize",
            "-o",
            out.to_str().unwrap(),
        ],
        dir.path(),
        Path::new("/nonexistent"),
    );
    common::fails_with(&o, "pocketsphinx is not installed");
    common::fails_with(&o, "run scripts/setup.sh");
    assert!(!out.exists());
}

/// A recognizer that fails, or writes what are not phones, is one sentence and exit 1.
#[test]
fn a_failing_or_babbling_recognizer_is_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let wav = fixture().wav.to_str().unwrap();
    let out = dir.path().join("out.mp4");
    let args = [
        "say",
        "--audio",
        wav,
        "--recognize",
        "-o",
        out.to_str().unwrap(),
    ];
    for (python, expected) in [
        ("/bin/false", "pocketsphinx failed"),
        // echo prints its arguments: `-c` and the script, which are no phones.
        ("/bin/echo", "pocketsphinx wrote what are not phones"),
    ] {
        let o = miketalk(&args, dir.path(), Path::new(python));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{python}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{python}: {err:?}");
        assert!(err.contains(expected), "{python}: {err:?}");
        assert!(!out.exists());
    }
}

#[test]
fn recognize_with_timings_or_without_audio_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let timings = dir.path().join("t.tsv");
    std::fs::write(&timings, "0\t0.5\tm\n").unwrap();
    let out = dir.path().join("out.mp4");
    let (o, t) = (out.to_str().unwrap(), timings.to_str().unwrap());
    let wav = fixture().wav.to_str().unwrap();
    for args in [
        &[
            "say",
            "--audio",
            wav,
            "--recognize",
            "--timings",
            t,
            "-o",
            o,
        ][..],
        &["say", "hello", "--recognize", "-o", o][..],
        &["say", "hello", "--timings", t, "-o", o][..],
        &["say", "--file", t, "--timings", t, "-o", o][..],
    ] {
        let run = miketalk(args, dir.path(), &python());
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("--recognize") || err.contains("--timings"),
            "{args:?}: {err}"
        );
        assert!(!out.exists());
    }
}

/// miketalksrc's `recognize`: the recording plays to its end with recognized phones; with a
/// timing file as well it is refused, as one sentence from the element.
#[test]
fn the_element_recognizes_and_refuses_timings_besides() {
    use gstreamer as gst;
    use gstreamer::prelude::*;
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    // The element runs in this process: its recognizer is the one setup installed.
    python();
    let f = fixture();
    let (_, model) = common::small_model();
    let timings = f.dir.join("element.tsv");
    std::fs::write(&timings, "0\t0.5\tpau\n").unwrap();
    let play = |extra: String| {
        let pipeline = gst::parse::launch(&format!(
            "miketalksrc name=s audio-location={:?} recognize=true {extra} model={:?} \
             s.video ! fakesink s.audio ! fakesink",
            f.wav, model
        ))
        .unwrap();
        let bus = pipeline.bus().unwrap();
        let _ = pipeline.set_state(gst::State::Playing);
        let mut error = None;
        for msg in bus.iter_timed(gst::ClockTime::from_seconds(120)) {
            match msg.view() {
                gst::MessageView::Error(e) => {
                    error = Some(e.error().to_string());
                    break;
                }
                gst::MessageView::Eos(_) => break,
                _ => {}
            }
        }
        let recognize: bool = pipeline
            .downcast_ref::<gst::Bin>()
            .unwrap()
            .by_name("s")
            .unwrap()
            .property("recognize");
        pipeline.set_state(gst::State::Null).unwrap();
        (recognize, error)
    };
    assert_eq!(play(String::new()), (true, None));
    let (_, error) = play(format!("timings-location={timings:?}"));
    let error = error.expect("an error for recognize with timings-location");
    assert!(
        error.contains("both recognize and timings-location"),
        "{error}"
    );
}

/// The daemon takes `recognize=true` in a form: the recording is said with the phones
/// pocketsphinx hears; with a timing file as well the form is refused.
#[test]
fn the_daemon_recognizes_a_recording_posted_with_recognize() {
    let f = fixture();
    python();
    let served = common::served::Served::start(&[]);
    let audio = format!("audio=@{}", f.wav.display());
    let (code, answer) = served.post_form(&[audio.clone(), "recognize=true".into()]);
    assert_eq!(code, 202, "{answer}");
    served.wait_for_status(
        "the recognized recording",
        std::time::Duration::from_secs(60),
        |s| s["spoken"] == 1 && s["state"] == "idle",
    );
    let timings = f.dir.join("both.tsv");
    std::fs::write(&timings, "0\t0.5\tm\n").unwrap();
    let (code, answer) = served.post_form(&[
        audio,
        format!("timings=@{}", timings.display()),
        "recognize=true".into(),
    ]);
    assert_eq!(code, 400, "{answer}");
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
}

/// The longest a harness waits for the filter's frames.
const DEADLINE: Duration = Duration::from_secs(90);

/// Samples a live client sends at a time: 20 ms at 16 kHz.
const CHUNK: usize = 320;
/// The streaming recognizer's look-ahead in these tests, the daemon's and the element's.
const LOOKAHEAD: Duration = Duration::from_millis(100);
/// The most the recognizer holds back what it heard, the element's.
const MOST: Duration = Duration::from_millis(150);

/// Festival's speech of TEXT at the recognizer's rate.
fn speech_16k() -> Vec<i16> {
    let recording = miketalk_core::recording::decode(&fixture().wav).unwrap();
    recognize::at_16k(&recording).unwrap()
}

/// `samples` streamed to `stream` CHUNK at a time, then ended: each phone given out, with
/// the seconds of audio fed when it came.
fn streamed(stream: &mut Stream, samples: &[i16]) -> Vec<(f64, CorePhone)> {
    let rate = f64::from(recognize::RATE);
    let mut out = Vec::new();
    let mut given = 0.0;
    for (k, chunk) in samples.chunks(CHUNK).enumerate() {
        let fed = (k * CHUNK + chunk.len()) as f64 / rate;
        let phones = stream.feed(chunk).unwrap();
        given = phones.last().map_or(given, |p| p.end);
        // Nothing heard is held back longer than MOST (times are in 10 ms frames).
        assert!(
            fed - given <= MOST.as_secs_f64() + 0.0105,
            "{given:.3} s given with {fed:.3} s fed"
        );
        out.extend(phones.into_iter().map(|p| (fed, p)));
    }
    let fed = samples.len() as f64 / rate;
    out.extend(stream.end().unwrap().into_iter().map(|p| (fed, p)));
    out
}

/// The share of Festival's bilabials that a recognized bilabial covers a third of.
fn bilabials_found(phones: &[CorePhone]) -> f64 {
    let festival: Vec<&Phone> = fixture()
        .phones
        .iter()
        .filter(|p| matches!(p.name.as_str(), "p" | "b" | "m"))
        .collect();
    let found = festival
        .iter()
        .filter(|f| {
            phones.iter().any(|p| {
                p.phoneme.class() == Phoneme::lookup(PhoneSet::Arpabet, "m").unwrap().class()
                    && p.end.min(f.end) - p.start.max(f.start) > (f.end - f.start) / 3.0
            })
        })
        .count();
    found as f64 / festival.len() as f64
}

/// The phoneme at every 10 ms of `seconds`.
fn every_10_ms(phones: &[CorePhone], seconds: f64) -> Vec<Option<Phoneme>> {
    (0..(seconds * 100.0) as usize)
        .map(|k| {
            let t = (k as f64 + 0.5) / 100.0;
            phones
                .iter()
                .find(|p| p.start <= t && t < p.end)
                .map(|p| p.phoneme)
        })
        .collect()
}

/// The stream against Festival's own phones and the whole-file search over the same speech
/// (the strongest recognizer here, which has all the audio at once).
#[test]
fn streamed_phones_settle_within_the_lookahead_and_match_the_whole_file_search() {
    let samples = speech_16k();
    let seconds = samples.len() as f64 / f64::from(recognize::RATE);
    let mut stream = Stream::start_with(&python(), LOOKAHEAD, MOST).unwrap();
    let out = streamed(&mut stream, &samples);
    let phones: Vec<CorePhone> = out.iter().map(|(_, p)| p.clone()).collect();
    // In order from 0 s to the end, each where the last ended (times are in ms).
    assert!(phones[0].start < 0.0015, "{:?}", phones[0]);
    for w in phones.windows(2) {
        assert!((w[1].start - w[0].end).abs() < 0.0015, "{w:?}");
    }
    let last = phones.last().unwrap();
    assert!(
        (last.end - seconds).abs() < 0.02,
        "{last:?} of {seconds:.3} s"
    );
    // Each before the end given out once LOOKAHEAD of audio followed it, and then soon.
    let ended = seconds - 1e-9;
    let mut delays: Vec<f64> = out
        .iter()
        .filter(|(fed, _)| *fed < ended)
        .map(|(fed, p)| {
            assert!(
                p.end <= fed - LOOKAHEAD.as_secs_f64() + 0.0105,
                "{p:?} given out with {fed:.3} s fed"
            );
            fed - p.end
        })
        .collect();
    delays.sort_by(f64::total_cmp);
    let p95 = delays[delays.len() * 95 / 100];
    eprintln!(
        "{} phones; given out {:.3} s (median), {p95:.3} s (p95) after their end",
        phones.len(),
        delays[delays.len() / 2]
    );
    assert!(delays.len() * 2 > phones.len(), "most came at the end");
    assert!(p95 <= MOST.as_secs_f64() + 0.0105, "p95 {p95:.3} s");

    let recording = miketalk_core::recording::decode(&fixture().wav).unwrap();
    let whole = recognize::recognize(&recording).unwrap();
    let found_whole = bilabials_found(&whole);
    let whole = every_10_ms(&whole, seconds);
    let agreement = |phones: &[CorePhone]| {
        let streamed = every_10_ms(phones, seconds);
        streamed.iter().zip(&whole).filter(|(a, b)| a == b).count() as f64 / streamed.len() as f64
    };
    // Cold, the recognizer's cepstral mean is its model's until eight seconds of speech
    // have come; once it has heard the voice (as a long-lived one has) it is the voice's.
    let cold = (bilabials_found(&phones), agreement(&phones));
    let warm: Vec<CorePhone> = streamed(&mut stream, &samples)
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let warm = (bilabials_found(&warm), agreement(&warm));
    eprintln!(
        "Festival's bilabials found: whole file {found_whole:.2}, streamed cold {:.2}, warm \
         {:.2}; the phone the whole file has: cold {:.3}, warm {:.3} of the time",
        cold.0, warm.0, cold.1, warm.1
    );
    for (found, agree) in [cold, warm] {
        assert!(found >= RECOGNIZED_HITS, "streamed found {found:.2}");
        assert!(
            found >= found_whole - 0.06,
            "{found:.2} against {found_whole:.2}"
        );
        assert!(agree >= 0.8, "agrees {agree:.3}");
    }
    assert!(warm.1 >= 0.9, "warm, agrees {:.3}", warm.1);
}

#[test]
fn a_cleared_utterance_stops_there_and_the_next_starts_at_zero() {
    let samples = speech_16k();
    let seconds = samples.len() as f64 / f64::from(recognize::RATE);
    let mut stream = Stream::start_with(&python(), LOOKAHEAD, MOST).unwrap();
    assert!(stream.end().unwrap().is_empty(), "phones of nothing");
    let mut before = Vec::new();
    for chunk in samples[..samples.len() / 2].chunks(CHUNK) {
        before.extend(stream.feed(chunk).unwrap());
    }
    assert!(!before.is_empty(), "half the speech gave no phone");
    stream.clear().unwrap();
    assert!(
        stream.end().unwrap().is_empty(),
        "the cleared utterance's phones came"
    );
    let phones: Vec<CorePhone> = streamed(&mut stream, &samples)
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    assert!(phones[0].start < 0.0015, "{:?}", phones[0]);
    assert!((phones.last().unwrap().end - seconds).abs() < 0.02);
    let found = bilabials_found(&phones);
    assert!(found >= RECOGNIZED_HITS, "after a clear: found {found:.2}");
}

/// A stand-in for the recognizer's Python: a shell script.
fn fake_python(dir: &Path, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("python3");
    std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[test]
fn a_stream_recognizer_missing_failing_babbling_or_hung_is_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let chunk = [0i16; CHUNK];
    let error = |python: &Path| -> String {
        match Stream::start_with(python, LOOKAHEAD, MOST).and_then(|mut s| s.feed(&chunk)) {
            Ok(phones) => panic!("{}: {phones:?}", python.display()),
            Err(e) => e.to_string(),
        }
    };
    let missing = error(Path::new("/nonexistent/python3"));
    assert!(missing.contains("/nonexistent/python3"), "{missing}");
    // Debian's Python has no pocketsphinx; the venv's has.
    let plain = error(Path::new("/usr/bin/python3"));
    assert!(plain.contains("pocketsphinx is not installed"), "{plain}");
    let failing = error(&fake_python(
        dir.path(),
        "echo ready\necho 'it broke' >&2\nexit 3",
    ));
    assert!(
        failing.contains("pocketsphinx failed") && failing.contains("it broke"),
        "{failing}"
    );
    let babbling = error(&fake_python(
        dir.path(),
        "echo ready\nhead -c 645 >/dev/null\nprintf '0.000\\t0.100\\tNOPE\\n.\\n'",
    ));
    assert!(babbling.contains("not phones"), "{babbling}");
    let hung = error(&fake_python(dir.path(), "echo ready\nexec sleep 60"));
    assert!(hung.contains("did not finish"), "{hung}");
    for e in [missing, plain, failing, babbling, hung] {
        assert_eq!(e.lines().count(), 1, "{e:?}");
    }
}

/// Festival's speech at `rate`, resampled by GStreamer's audioresample.
fn speech_at(rate: u32) -> Vec<i16> {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("speech.raw");
    let status = Command::new("gst-launch-1.0")
        .args(["-q", "filesrc"])
        .arg(format!("location={}", fixture().wav.display()))
        .args([
            "!",
            "wavparse",
            "!",
            "audioconvert",
            "!",
            "audioresample",
            "!",
        ])
        .arg(format!("audio/x-raw,format=S16LE,channels=1,rate={rate}"))
        .args(["!", "filesink"])
        .arg(format!("location={}", raw.display()))
        .status()
        .unwrap();
    assert!(status.success());
    std::fs::read(&raw)
        .unwrap()
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]))
        .collect()
}

#[test]
fn heard_at_any_rate_in_any_chunks_the_utterances_are_the_audio_and_its_phones() {
    for rate in [22050, 48000] {
        let samples = speech_at(rate);
        let seconds = |n: usize| n as f64 / f64::from(rate);
        let stream = Stream::start_with(&python(), LOOKAHEAD, MOST).unwrap();
        let mut listener = Listener::new(stream, rate);
        // 20 ms, a few samples, a little over 100 ms, in turn.
        let sizes = [rate as usize / 50, 7, rate as usize / 10 + 3];
        let (mut pieces, mut at) = (Vec::new(), 0);
        for k in 0.. {
            if at == samples.len() {
                break;
            }
            let n = sizes[k % sizes.len()].min(samples.len() - at);
            let heard = listener.hear(&samples[at..at + n]).unwrap();
            at += n;
            pieces.extend(heard.map(|u| (at, u)));
        }
        pieces.extend(listener.end().unwrap().map(|u| (at, u)));
        assert!(pieces.len() > 10, "{rate} Hz: {} pieces", pieces.len());
        // The audio as it came, sample for sample, each piece where the one before ended.
        let joined: Vec<i16> = pieces.iter().flat_map(|(_, u)| u.samples.clone()).collect();
        assert!(joined == samples, "{rate} Hz: the pieces are not the audio");
        let (mut offset, mut phones, mut behind) = (0, Vec::new(), Vec::new());
        for (heard, u) in &pieces {
            assert_eq!((u.offset, u.sample_rate), (offset, rate));
            offset += u.samples.len() as u64;
            // Its phones fill it, from 0 to its end, each where the last ended.
            assert_eq!(u.phones[0].start, 0.0, "{:?}", u.phones);
            for w in u.phones.windows(2) {
                assert!((w[1].start - w[0].end).abs() < 0.0015, "{w:?}");
            }
            assert!((u.phones.last().unwrap().end - u.duration()).abs() < 1e-9);
            // Cut as its phones settled: the look-ahead and a chunk behind what was heard.
            if *heard < samples.len() {
                behind.push(seconds(*heard) - seconds(offset as usize));
            }
            phones.extend(u.phones.iter().map(|p| CorePhone {
                start: p.start + u.start(),
                end: p.end + u.start(),
                ..p.clone()
            }));
        }
        behind.sort_by(f64::total_cmp);
        let median = behind[behind.len() / 2];
        let found = bilabials_found(&phones);
        eprintln!(
            "{rate} Hz: {} pieces, cut {median:.3} s (median), {:.3} s (most) behind what \
             was heard; bilabials found {found:.2}",
            pieces.len(),
            behind[behind.len() - 1]
        );
        assert!(
            median <= LOOKAHEAD.as_secs_f64() + 0.08,
            "cut {median:.3} s behind"
        );
        assert!(found >= RECOGNIZED_HITS, "{rate} Hz: found {found:.2}");
        // Cleared mid-way, the next utterance starts at its own first sample.
        for chunk in samples[..samples.len() / 2].chunks(rate as usize / 50) {
            listener.hear(chunk).unwrap();
        }
        listener.clear().unwrap();
        let mut next = None;
        for chunk in samples.chunks(rate as usize / 50) {
            next = next.or(listener.hear(chunk).unwrap());
        }
        assert_eq!(next.expect("no piece after a clear").offset, 0);
    }
}

/// This build's folder, where libgstmiketalk.so is, for GStreamer's plugin path.
fn plugin_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_miketalk")).parent().unwrap();
    assert!(
        dir.join("libgstmiketalk.so").is_file(),
        "no plugin in {}",
        dir.display()
    );
    dir.to_owned()
}

/// The `miketalk` filter fed Festival's WAV as audio, in a gst-launch-1.0 pipeline into an
/// MP4: its video lasts as long as its audio, the audio is the WAV's, and its lips close at
/// Festival's bilabials as the whole-file recognizer's render does.
#[test]
fn the_filter_hears_a_wav_and_its_mp4_moves_the_lips_with_it() {
    let f = fixture();
    let (_, model) = common::small_model();
    let out = f.dir.join("heard.mp4");
    let launched = Command::new("timeout")
        .args(["-k", "5", "120", "gst-launch-1.0", "filesrc"])
        .arg(format!("location={}", f.wav.display()))
        .args([
            "!",
            "wavparse",
            "!",
            "audioconvert",
            "!",
            "miketalk",
            "name=m",
        ])
        .arg(format!("model={}", model.display()))
        .args(["blinks=false", "head-motion=0", &format!("fps={FPS}")])
        .args(["m.video", "!", "queue", "!", "videoconvert", "!", "x264enc"])
        .args([
            "speed-preset=ultrafast",
            "!",
            "h264parse",
            "!",
            "queue",
            "!",
            "mp4mux",
        ])
        .args(["name=mux", "!", "filesink"])
        .arg(format!("location={}", out.display()))
        .args([
            "m.audio",
            "!",
            "queue",
            "!",
            "audioconvert",
            "!",
            "wavenc",
            "!",
            "filesink",
        ])
        .arg(format!("location={}", f.dir.join("heard.wav").display()))
        .env("GST_PLUGIN_PATH", plugin_dir())
        .env(recognize::PYTHON_VAR, python())
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&launched.stderr).into_owned()
        + &String::from_utf8_lossy(&launched.stdout);
    assert!(launched.status.success(), "{log}");
    let video = decode_video(&out);
    // The audio pad's: the WAV's samples as they came.
    let heard = miketalk_core::recording::decode(&f.dir.join("heard.wav")).unwrap();
    let spoken = miketalk_core::recording::decode(&f.wav).unwrap();
    assert_eq!(heard.sample_rate, spoken.sample_rate);
    assert!(
        heard.samples.starts_with(&spoken.samples),
        "the audio pad's samples are not the WAV's"
    );
    let seconds = spoken.duration();
    let video_seconds = video.frames.len() as f64 / f64::from(FPS);
    eprintln!(
        "{} frames ({video_seconds:.2} s) for {seconds:.2} s of audio ({:.2} s out)",
        video.frames.len(),
        heard.duration()
    );
    assert!(
        (video_seconds - seconds).abs() <= 0.1,
        "{video_seconds:.2} s of video"
    );
    assert!(heard.duration() - seconds < 1.0 / f64::from(FPS) + 1e-6);
    let rate = hit_rate("heard by the filter", &video);
    assert!(
        rate >= RECOGNIZED_HITS,
        "the filter: {rate:.2} of the closures closed"
    );
}

/// Festival's speech as the filter's upstream sends it: 20 ms buffers from `at`.
fn audio_buffers(samples: &[i16], rate: u32, at: gst::ClockTime) -> Vec<gst::Buffer> {
    let per = rate as usize / 50;
    samples
        .chunks(per)
        .enumerate()
        .map(|(k, chunk)| {
            let bytes: Vec<u8> = chunk.iter().flat_map(|s| s.to_le_bytes()).collect();
            let mut buffer = gst::Buffer::from_slice(bytes);
            let offset = (k * per) as u64;
            buffer.get_mut().unwrap().set_pts(
                at + gst::ClockTime::SECOND
                    .mul_div_floor(offset, u64::from(rate))
                    .unwrap(),
            );
            buffer
        })
        .collect()
}

/// Audio into the filter through a harness: frames from the first buffer's time, a
/// flushing seek that restarts them in the new segment, and an EOS after the speech that
/// ends them once it has all been shown.
#[test]
fn the_filter_hears_through_a_flushing_seek_to_its_eos() {
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let filter = gst::ElementFactory::make("miketalk")
        .property("model", common::small_model_path())
        .property("blinks", false)
        .property("head-motion", 0f64)
        .build()
        .unwrap();
    let bus = gst::Bus::new();
    filter.set_bus(Some(&bus));
    let spoken = miketalk_core::recording::decode(&fixture().wav).unwrap();
    let rate = spoken.sample_rate;
    let mut h = gst_check::Harness::with_element(&filter, Some("sink"), Some("video"));
    h.set_src_caps_str(&format!(
        "audio/x-raw,format=S16LE,channels=1,layout=interleaved,rate={rate}"
    ));
    h.play();
    let frame = gst::ClockTime::from_nseconds(40_000_000);
    let first = audio_buffers(
        &spoken.samples[..rate as usize * 2],
        rate,
        gst::ClockTime::ZERO,
    );
    let (mut h, before) = common::within(DEADLINE, "the frames before the seek", move || {
        for b in first {
            h.push(b).unwrap();
        }
        let pts: Vec<_> = (0..25).map(|_| h.pull().unwrap().pts().unwrap()).collect();
        (h, pts)
    });
    assert_eq!(before, (0..25).map(|k| frame * k).collect::<Vec<_>>());

    let at = gst::ClockTime::from_seconds(10);
    let seek = gst::event::Seek::new(
        1.0,
        gst::SeekFlags::FLUSH,
        gst::SeekType::Set,
        at,
        gst::SeekType::None,
        gst::ClockTime::NONE,
    );
    assert!(
        h.push_upstream_event(seek),
        "the filter did not pass the seek on"
    );
    assert!(h.push_event(gst::event::FlushStart::new()));
    assert!(h.push_event(gst::event::FlushStop::new(true)));
    let mut segment = gst::FormattedSegment::<gst::ClockTime>::new();
    segment.set_start(at);
    segment.set_time(at);
    assert!(h.push_event(gst::event::Segment::new(&segment)));
    while h.try_pull().is_some() {}
    let all = audio_buffers(&spoken.samples, rate, at);
    let after = common::within(DEADLINE, "the frames after the seek", move || {
        for b in all {
            h.push(b).unwrap();
        }
        assert!(h.push_event(gst::event::Eos::new()));
        let mut frames = Vec::new();
        while let Some(b) = h.pull_until_eos().expect("frames, then EOS") {
            frames.push(b);
        }
        frames
    });
    let pts: Vec<_> = after.iter().map(|b| b.pts().unwrap()).collect();
    assert_eq!(
        pts,
        (0..pts.len() as u64)
            .map(|k| at + frame * k)
            .collect::<Vec<_>>(),
        "the frames after the seek are not the new segment's, one after another"
    );
    assert!(after[0].flags().contains(gst::BufferFlags::DISCONT));
    let shown = pts.len() as f64 / f64::from(FPS);
    assert!(
        (shown - spoken.duration()).abs() <= 0.1,
        "{shown:.2} s of frames for {:.2} s of speech",
        spoken.duration()
    );
    let starts: Vec<gst::ClockTime> = std::iter::from_fn(|| bus.pop())
        .filter_map(|m| match m.view() {
            gst::MessageView::Element(e) => e
                .structure()
                .filter(|s| s.name() == "miketalk-utterance-start")
                .map(|s| s.get::<gst::ClockTime>("stream-time").unwrap()),
            _ => None,
        })
        .collect();
    assert_eq!(starts, [gst::ClockTime::ZERO, at]);
}

/// An audio buffer that is no whole number of samples is one sentence from the element.
#[test]
fn the_filter_refuses_an_odd_audio_buffer_in_one_sentence() {
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let filter = gst::ElementFactory::make("miketalk")
        .property("model", common::small_model_path())
        .build()
        .unwrap();
    let bus = gst::Bus::new();
    filter.set_bus(Some(&bus));
    let mut h = gst_check::Harness::with_element(&filter, Some("sink"), Some("video"));
    h.set_src_caps_str("audio/x-raw,format=S16LE,channels=1,layout=interleaved,rate=16000");
    h.play();
    assert_eq!(
        h.push(gst::Buffer::from_slice(vec![0u8; 641])),
        Err(gst::FlowError::Error)
    );
    let error = std::iter::from_fn(|| bus.pop())
        .find_map(|m| match m.view() {
            gst::MessageView::Error(e) => Some(e.error().to_string()),
            _ => None,
        })
        .expect("no error on the bus");
    assert!(
        error.contains("641 bytes") && error.contains("S16LE"),
        "{error}"
    );
    assert_eq!(error.lines().count(), 1, "{error:?}");
}

/// Hearing a live source, the filter answers the latency query with its upstream's and
/// the 200 ms it adds (the longest the recognizer holds a sample back, and a buffer).
#[test]
fn the_filter_adds_its_hearing_latency_to_a_live_upstreams() {
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let pipeline = gst::parse::launch(&format!(
        "audiotestsrc is-live=true wave=pink-noise ! audioconvert name=up \
         ! audio/x-raw,format=S16LE,channels=1,rate=16000 ! miketalk name=m model={} \
         m.video ! fakesink m.audio ! fakesink",
        common::small_model_path()
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let filter = pipeline.by_name("m").unwrap();
    let upstream = pipeline.by_name("up").unwrap().static_pad("src").unwrap();
    let video = filter.static_pad("video").unwrap();
    let answer = |pad: &gst::Pad| {
        let mut q = gst::query::Latency::new();
        pad.query(&mut q).then(|| q.result())
    };
    // Once the caps have come the filter hears, and says its latency changed.
    let bus = pipeline.bus().unwrap();
    loop {
        let said = bus
            .timed_pop_filtered(
                gst::ClockTime::from_seconds(30),
                &[gst::MessageType::Latency, gst::MessageType::Error],
            )
            .expect("no latency message from the filter");
        assert!(
            matches!(said.view(), gst::MessageView::Latency(_)),
            "{said:?}"
        );
        if said.src().is_some_and(|s| s.name() == "m") {
            break;
        }
    }
    let (ours, theirs) = (answer(&video).unwrap(), answer(&upstream).unwrap());
    pipeline.set_state(gst::State::Null).unwrap();
    assert!(ours.0 && theirs.0, "not live: {ours:?} {theirs:?}");
    assert_eq!(
        ours.1,
        theirs.1 + gst::ClockTime::from_mseconds(200),
        "{ours:?} {theirs:?}"
    );
}
