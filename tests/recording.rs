//! `say --audio … --timings …` against Festival itself: timing files written here from
//! Festival's phones give the bilabials of the Festival-driven render, with its audio untouched.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

use common::video::{Video, decode as decode_video, moving as mouth};

/// Three m's, a p and two b's; a pause-free sentence Festival says the same way each run.
const SENTENCE: &str = "Mama made a pie for Bob.";
const FPS: u32 = 25;
/// How close a candidate's bilabial frame must be to the reference's: a tenth of the way
/// from closed to open (the viseme formats measure at most 0.06, a 120 ms shift 0.2 to 0.6).
const MATCH: f64 = 0.1;
/// The issue's alignment tolerance for the audio of the MP4.
const AUDIO_TOLERANCE_MS: f64 = 5.0;

/// One phone of Festival's, as `miketalk phonemes --format json` prints it.
#[derive(Debug, Clone)]
struct Phone {
    /// Festival's name (radio phone set: `m`, `aa`, `pau` …).
    name: String,
    start: f64,
    end: f64,
}

/// Festival's phones and audio of SENTENCE, and the reference render, made once.
struct Fixture {
    /// In cargo's temporary folder for tests, emptied at the start of each run: a static is
    /// never dropped, so a TempDir here would be left behind by every run.
    dir: Folder,
    phones: Vec<Phone>,
    wav: PathBuf,
    reference: Video,
    /// The bytes of a frame where the mouth is ([`mouth`]).
    mouth: Vec<usize>,
}

/// The fixture's folder.
struct Folder(PathBuf);

impl Folder {
    fn path(&self) -> &Path {
        &self.0
    }
}

fn miketalk(args: &[&str], data: &Path) -> Output {
    common::run(args, data)
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = Folder(Path::new(env!("CARGO_TARGET_TMPDIR")).join("recording"));
        let _ = std::fs::remove_dir_all(dir.path());
        std::fs::create_dir_all(dir.path()).unwrap();
        let (_, model) = common::small_model();
        let wav = dir.path().join("speech.wav");
        let json = common::ok(&miketalk(
            &[
                "phonemes",
                "--format",
                "json",
                SENTENCE,
                "--wav",
                wav.to_str().unwrap(),
            ],
            dir.path(),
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
        assert!(phones.len() > 10, "{phones:?}");
        let reference = dir.path().join("ref.mp4");
        let mut args = vec![
            "say".to_owned(),
            SENTENCE.to_owned(),
            "-o".into(),
            reference.to_str().unwrap().into(),
        ];
        args.extend(common::video::still_face(FPS, model));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        common::ok(&miketalk(&args, dir.path()));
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

fn is_bilabial(name: &str) -> bool {
    matches!(name, "p" | "b" | "m")
}

/// The frame whose time holds `t`.
fn frame_at(t: f64) -> usize {
    (t * f64::from(FPS)).floor() as usize
}

/// How each bilabial frame of the reference (the frame at the middle of a p, b or m) is
/// matched by `candidate` within ±1 frame: (frame, best difference, the reference's
/// difference between that frame and its most open frame), for each.
fn bilabial_matches(
    reference: &Video,
    candidate: &Video,
    phones: &[Phone],
) -> Vec<(usize, f64, f64)> {
    // The most open frame: the one farthest from the rest face (frame 0, silence).
    let rest = &reference.frames[0];
    let open = reference
        .frames
        .iter()
        .max_by(|a, b| difference(a, rest).total_cmp(&difference(b, rest)))
        .unwrap();
    phones
        .iter()
        .filter(|p| is_bilabial(&p.name))
        .map(|p| {
            let k = frame_at((p.start + p.end) / 2.0);
            let closed = &reference.frames[k];
            let best = (k.saturating_sub(1)..=k + 1)
                .filter_map(|j| candidate.frames.get(j))
                .map(|c| difference(c, closed))
                .fold(f64::INFINITY, f64::min);
            (k, best, difference(closed, open))
        })
        .collect()
}

/// Asserts that the candidate's bilabials are the reference's: each within [`MATCH`] of the
/// way from closed to open, and the frame counts within 1.
fn assert_bilabials_match(name: &str, candidate: &Video) {
    let f = fixture();
    let reference = &f.reference;
    assert_eq!(
        (candidate.width, candidate.height),
        (reference.width, reference.height)
    );
    let (n, m) = (reference.frames.len() as i64, candidate.frames.len() as i64);
    assert!((n - m).abs() <= 1, "{name}: {m} frames, the reference {n}");
    let matches = bilabial_matches(reference, candidate, &f.phones);
    assert!(matches.len() >= 5, "{matches:?}");
    eprintln!("{name}: {matches:.2?}");
    for (k, best, span) in matches {
        assert!(
            span > 4.0,
            "{name}: frame {k} is no closure: {span:.2} from open"
        );
        assert!(
            best < MATCH * span,
            "{name}: at frame {k} the lips differ by {best:.2} (closed to open: {span:.2})"
        );
    }
}

/// `say --audio speech.wav --timings FILE` into FILE.mp4, its stderr returned.
fn render_with(timings: &Path, extra: &[&str]) -> (Output, PathBuf) {
    let f = fixture();
    let (_, model) = common::small_model();
    let out = timings.with_extension("mp4");
    let mut args: Vec<String> = vec![
        "say".into(),
        "--audio".into(),
        f.wav.to_str().unwrap().into(),
        "--timings".into(),
        timings.to_str().unwrap().into(),
        "-o".into(),
        out.to_str().unwrap().into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(common::video::still_face(FPS, model));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    (miketalk(&args, f.dir.path()), out)
}

fn write(name: &str, text: &str) -> PathBuf {
    let path = fixture().dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

// The test's own writers, by each format's spec, from Festival's phones.

/// Praat's long text form: one interval tier, `phones`.
fn textgrid(phones: &[Phone]) -> String {
    let end = phones.last().unwrap().end;
    let mut s = format!(
        "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\nxmin = 0\nxmax = {end}\n\
         tiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n        class = \"IntervalTier\"\n\
         \x20       name = \"phones\"\n        xmin = 0\n        xmax = {end}\n\
         \x20       intervals: size = {}\n",
        phones.len()
    );
    for (i, p) in phones.iter().enumerate() {
        let text = if p.name == "pau" { "" } else { &p.name };
        writeln!(
            s,
            "        intervals [{}]:\n            xmin = {}\n            xmax = {}\n            text = \"{text}\"",
            i + 1,
            p.start,
            p.end
        )
        .unwrap();
    }
    s
}

/// Festival's `utt.save.segs`: a header to `#`, then `end 125 phone`.
fn festival_lab(phones: &[Phone]) -> String {
    let mut s = "separator ;\nnfields 1\n#\n".to_owned();
    for p in phones {
        writeln!(s, "\t{:.6} 125 {}", p.end, p.name).unwrap();
    }
    s
}

/// HTK: `start end phone` in 100-ns units.
fn htk_lab(phones: &[Phone]) -> String {
    let ticks = |t: f64| (t * 1e7).round() as u64;
    phones.iter().fold(String::new(), |mut s, p| {
        writeln!(s, "{} {} {}", ticks(p.start), ticks(p.end), p.name).unwrap();
        s
    })
}

/// Plain `start<TAB>end<TAB>phone`.
fn plain_tsv(phones: &[Phone]) -> String {
    phones.iter().fold(String::new(), |mut s, p| {
        writeln!(s, "{:.6}\t{:.6}\t{}", p.start, p.end, p.name).unwrap();
        s
    })
}

/// Amazon Polly's viseme for a phone (its developer guide's English (US) table).
fn polly_viseme(phone: &str) -> &'static str {
    match phone {
        "pau" => "sil",
        "p" | "b" | "m" => "p",
        "f" | "v" => "f",
        "th" | "dh" => "T",
        "t" | "d" | "n" | "l" => "t",
        "k" | "g" | "ng" | "hh" => "k",
        "s" | "z" => "s",
        "sh" | "zh" | "ch" | "jh" => "S",
        "r" => "r",
        "w" | "uw" | "uh" => "u",
        "y" | "iy" | "ih" => "i",
        "ax" | "er" => "@",
        "ae" | "aa" | "ay" | "aw" => "a",
        "ey" => "e",
        "eh" | "ah" => "E",
        "ow" => "o",
        "ao" | "oy" => "O",
        other => panic!("no Polly viseme for {other}"),
    }
}

/// Polly's speech marks: JSON lines, start times in ms.
fn polly_marks(phones: &[Phone]) -> String {
    phones.iter().fold(String::new(), |mut s, p| {
        let ms = (p.start * 1000.0).round() as u64;
        writeln!(
            s,
            "{{\"time\":{ms},\"type\":\"viseme\",\"value\":\"{}\"}}",
            polly_viseme(&p.name)
        )
        .unwrap();
        s
    })
}

/// Azure's viseme id for a phone (Microsoft's "Map phonemes to visemes", en-US).
fn azure_viseme(phone: &str) -> u32 {
    match phone {
        "pau" => 0,
        "ae" | "ax" | "ah" => 1,
        "aa" => 2,
        "ao" => 3,
        "ey" | "eh" | "uh" => 4,
        "er" => 5,
        "y" | "iy" | "ih" => 6,
        "w" | "uw" => 7,
        "ow" => 8,
        "aw" => 9,
        "oy" => 10,
        "ay" => 11,
        "hh" => 12,
        "r" => 13,
        "l" => 14,
        "s" | "z" => 15,
        "sh" | "ch" | "jh" | "zh" => 16,
        "dh" => 17,
        "f" | "v" => 18,
        "d" | "t" | "n" | "th" => 19,
        "k" | "g" | "ng" => 20,
        "p" | "b" | "m" => 21,
        other => panic!("no Azure viseme for {other}"),
    }
}

/// Azure's viseme events as the Speech SDK reports them: AudioOffset in 100-ns ticks.
fn azure_visemes(phones: &[Phone]) -> String {
    let events: Vec<String> = phones
        .iter()
        .map(|p| {
            format!(
                "{{\"VisemeId\":{},\"AudioOffset\":{}}}",
                azure_viseme(&p.name),
                (p.start * 1e7).round() as u64
            )
        })
        .collect();
    format!("[{}]\n", events.join(",\n"))
}

/// Rhubarb Lip Sync's shape for a phone (its README's descriptions of A–H and X).
fn rhubarb_shape(phone: &str) -> char {
    match phone {
        "pau" => 'X',
        "p" | "b" | "m" => 'A',
        "f" | "v" => 'G',
        "l" => 'H',
        "uw" | "ow" | "w" | "uh" => 'F',
        "ao" | "er" | "oy" => 'E',
        "aa" | "ay" | "aw" => 'D',
        "eh" | "ae" | "ey" | "ah" | "ax" => 'C',
        _ => 'B',
    }
}

/// Rhubarb's TSV export: `start<TAB>shape` to 0.01 s, consecutive equal shapes merged,
/// and a last line at the recording's end (cut to 0.01 s) with the closed X, as its README
/// says.
fn rhubarb_tsv(phones: &[Phone]) -> String {
    let mut s = String::new();
    let mut last = None;
    for p in phones {
        let shape = rhubarb_shape(&p.name);
        if last != Some(shape) {
            writeln!(s, "{:.2}\t{shape}", p.start).unwrap();
            last = Some(shape);
        }
    }
    let end = (phones.last().unwrap().end * 100.0).floor() / 100.0;
    writeln!(s, "{end:.2}\tX").unwrap();
    s
}

fn check_format(file: &str, text: &str) {
    let path = write(file, text);
    let (o, out) = render_with(&path, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{file}: {err}");
    assert_bilabials_match(file, &decode_video(&out));
}

#[test]
fn textgrid_bilabials_close_with_festivals() {
    check_format("speech.TextGrid", &textgrid(&fixture().phones));
}

#[test]
fn festival_lab_bilabials_close_with_festivals() {
    check_format("festival.lab", &festival_lab(&fixture().phones));
}

#[test]
fn htk_lab_bilabials_close_with_festivals() {
    check_format("htk.lab", &htk_lab(&fixture().phones));
}

#[test]
fn plain_tsv_bilabials_close_with_festivals() {
    check_format("plain.tsv", &plain_tsv(&fixture().phones));
}

#[test]
fn polly_marks_bilabials_close_with_festivals() {
    check_format("polly.marks", &polly_marks(&fixture().phones));
}

#[test]
fn azure_visemes_bilabials_close_with_festivals() {
    check_format("azure.json", &azure_visemes(&fixture().phones));
}

#[test]
fn rhubarb_tsv_bilabials_close_with_festivals() {
    check_format("rhubarb.tsv", &rhubarb_tsv(&fixture().phones));
}

/// The control: the same TSV 120 ms late (three frames) must fail the comparison, or the
/// comparison proves nothing.
#[test]
fn late_timings_do_not_match() {
    let f = fixture();
    let late: Vec<Phone> = f
        .phones
        .iter()
        .map(|p| Phone {
            start: if p.start == 0.0 { 0.0 } else { p.start + 0.12 },
            end: (p.end + 0.12).min(f.phones.last().unwrap().end),
            ..p.clone()
        })
        .collect();
    let path = write("late.tsv", &plain_tsv(&late));
    let (o, out) = render_with(&path, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let matches = bilabial_matches(&f.reference, &decode_video(&out), &f.phones);
    let missed = matches
        .iter()
        .filter(|(_, best, span)| *best >= MATCH * span)
        .count();
    eprintln!("late: {matches:.2?}");
    assert!(missed >= 2, "a 120 ms shift went unseen: {matches:?}");
}

#[test]
fn the_mp4s_audio_is_the_recording_aligned() {
    let f = fixture();
    let path = write("aligned.tsv", &plain_tsv(&f.phones));
    let (o, out) = render_with(&path, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut reader = hound::WavReader::open(&f.wav).unwrap();
    let rate = reader.spec().sample_rate;
    let wav: Vec<i16> = reader.samples::<i16>().map(Result::unwrap).collect();
    let decoded = common::ffmpeg_audio(&out, rate);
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
    // AAC at this rate keeps Festival's voice close to its waveform; another voice or a
    // silent track correlates far lower.
    assert!(correlation > 0.9, "correlation {correlation:.3}");
    let frame = f64::from(rate) / f64::from(FPS);
    let (a, b) = (wav.len() as f64, decoded.len() as f64);
    assert!(
        (a - b).abs() <= frame,
        "{b} samples decoded, {a} in the WAV"
    );
}

/// A timing file of `bytes`, and what `say` makes of it.
fn bad(name: &str, bytes: &[u8]) -> Output {
    let path = fixture().dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    render_with(&path, &[]).0
}

/// Refused: exit 2 and one line naming the file and saying `expected`.
fn refused(o: &Output, file: &str, expected: &str) {
    common::fails_with(o, expected);
    assert!(String::from_utf8_lossy(&o.stderr).contains(file));
}

/// Taken with a warning: exit 0, `warning: FILE: …expected…` once, and nothing else odd.
fn warned(o: &Output, file: &str, expected: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.contains(expected)).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("warning: ") && lines[0].contains(file),
        "{err}"
    );
    assert!(
        !err.contains("WARN"),
        "a log line besides the warning: {err}"
    );
}

/// Where Festival's last phone ends: the audio's end, to the µs.
fn audio_end() -> f64 {
    fixture().phones.last().unwrap().end
}

#[test]
fn bad_timing_files_are_one_sentence_or_a_warning() {
    let end = audio_end();
    let o = bad(
        "long.tsv",
        format!("0\t0.5\tpau\n0.5\t{}\taa\n", end + 2.0).as_bytes(),
    );
    refused(&o, "long.tsv", "longer than the audio");
    let o = bad("short.tsv", b"0\t0.5\tpau\n0.5\t0.8\tm\n");
    warned(&o, "short.tsv", "before the audio does");
    let o = bad(
        "overlap.tsv",
        format!("0\t0.5\tpau\n0.4\t0.8\tm\n0.8\t{end}\taa\n").as_bytes(),
    );
    warned(&o, "overlap.tsv", "overlapping");
    let o = bad(
        "unsorted.tsv",
        format!("0.5\t0.8\tm\n0\t0.5\tpau\n0.8\t{end}\taa\n").as_bytes(),
    );
    warned(&o, "unsorted.tsv", "not in time order");
    let o = bad("empty.tsv", b"");
    refused(&o, "empty.tsv", "holds no timings");
    let o = bad(
        "unknown.tsv",
        format!("0\t0.5\tpau\n0.5\t0.8\tqqq\n0.8\t{end}\taa\n").as_bytes(),
    );
    warned(&o, "unknown.tsv", "\"qqq\"");
    let o = bad(
        "malformed.tsv",
        format!("0\t0.5\tpau\n0.5\t0.8\tm\n0.8\tzz\taa\n1.0\t{end}\taa\n").as_bytes(),
    );
    refused(&o, "malformed.tsv line 3", "\"zz\"");
    // é as Latin-1: one byte, 0xE9, which UTF-8 never has alone.
    let mut latin1 = b"0\t0.5\tpau\n0.5\t0.8\t".to_vec();
    latin1.push(0xE9);
    latin1.extend(format!("\n0.8\t{end}\taa\n").as_bytes());
    let o = bad("latin1.tsv", &latin1);
    refused(&o, "latin1.tsv line 2", "UTF-8");
}

#[test]
fn bad_recordings_and_arguments_are_one_sentence() {
    let f = fixture();
    let data = f.dir.path();
    let out = data.join("x.mp4");
    let o = out.to_str().unwrap();
    let timings = write("ok.tsv", &plain_tsv(&f.phones));
    let t = timings.to_str().unwrap();
    common::fails_with(
        &miketalk(
            &["say", "--audio", "/no/such.wav", "--timings", t, "-o", o],
            data,
        ),
        "no such file",
    );
    common::fails_with(
        &miketalk(&["say", "--audio", t, "--timings", t, "-o", o], data),
        "cannot decode it as audio",
    );
    let silent = data.join("empty.wav");
    common::write_wav(&silent, 16000, []);
    common::fails_with(
        &miketalk(&["say", "--audio", silent.to_str().unwrap(), "-o", o], data),
        "no audio",
    );
    common::fails_with(
        &miketalk(
            &[
                "say",
                "--audio",
                f.wav.to_str().unwrap(),
                "--timings",
                t,
                "--timings-format",
                "srt",
                "-o",
                o,
            ],
            data,
        ),
        "unknown timing format",
    );
    // Text and a recording: clap's usage error, exit 2.
    let both = miketalk(
        &["say", "hi", "--audio", f.wav.to_str().unwrap(), "-o", o],
        data,
    );
    assert_eq!(both.status.code(), Some(2));
    // A voice for a recording Festival does not speak: the same.
    let voice = miketalk(
        &[
            "say",
            "--audio",
            f.wav.to_str().unwrap(),
            "--voice",
            "kal_diphone",
            "-o",
            o,
        ],
        data,
    );
    assert_eq!(voice.status.code(), Some(2));
    assert!(!out.exists(), "a refused run left {o}");
}

/// No timing file: the jaw follows loudness. The pause before "Mama" is the rest face; the
/// open vowels of the sentence open the mouth.
#[test]
fn audio_alone_rests_in_silence_and_opens_when_loud() {
    let f = fixture();
    let (_, model) = common::small_model();
    let out = f.dir.path().join("alone.mp4");
    let mut args = vec![
        "say".to_owned(),
        "--audio".into(),
        f.wav.to_str().unwrap().into(),
        "-o".into(),
        out.to_str().unwrap().into(),
    ];
    args.extend(common::video::still_face(FPS, model));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::ok(&miketalk(&args, f.dir.path()));
    let video = decode_video(&out);
    let rest = &f.reference.frames[0];
    assert!(difference(&video.frames[0], rest) < 1.0);
    let opened = video
        .frames
        .iter()
        .map(|v| difference(v, rest))
        .fold(0.0, f64::max);
    assert!(opened > 4.0, "the mouth never opened: {opened:.2}");
    let n = f.reference.frames.len() as i64;
    assert!((video.frames.len() as i64 - n).abs() <= 1);
}

/// The element's audio pad carries the recording's samples exactly, and the timing file's
/// warnings reach the bus as warnings, its errors as an error, from the element.
#[test]
fn the_element_plays_the_recording_untouched() {
    use gstreamer as gst;
    use gstreamer::prelude::*;
    use gstreamer_app as gst_app;
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let f = fixture();
    let (_, model) = common::small_model();
    let short = write("element-short.tsv", "0\t0.5\tpau\n0.5\t0.8\tm\n");
    let play = |timings: &Path| {
        let pipeline = gst::parse::launch(&format!(
            "miketalksrc name=s audio-location={:?} timings-location={:?} model={:?} \
             s.video ! fakesink s.audio ! appsink name=a sync=false",
            f.wav, timings, model
        ))
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
        let sink = pipeline
            .by_name("a")
            .unwrap()
            .downcast::<gst_app::AppSink>()
            .unwrap();
        let samples = std::sync::Arc::new(std::sync::Mutex::new(Vec::<i16>::new()));
        let into = std::sync::Arc::clone(&samples);
        sink.set_callbacks(
            gst_app::AppSinkCallbacks::builder()
                .new_sample(move |s| {
                    let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                    let map = sample.buffer().unwrap().map_readable().unwrap();
                    into.lock().unwrap().extend(
                        map.chunks_exact(2)
                            .map(|b| i16::from_le_bytes([b[0], b[1]])),
                    );
                    Ok(gst::FlowSuccess::Ok)
                })
                .build(),
        );
        let bus = pipeline.bus().unwrap();
        let _ = pipeline.set_state(gst::State::Playing);
        let mut warnings = Vec::new();
        let mut error = None;
        for msg in bus.iter_timed(gst::ClockTime::from_seconds(90)) {
            match msg.view() {
                gst::MessageView::Warning(w) => warnings.push(w.error().to_string()),
                gst::MessageView::Error(e) => {
                    error = Some(e.error().to_string());
                    break;
                }
                gst::MessageView::Eos(_) => break,
                _ => {}
            }
        }
        pipeline.set_state(gst::State::Null).unwrap();
        let samples = std::mem::take(&mut *samples.lock().unwrap());
        (samples, warnings, error)
    };
    let (samples, warnings, error) = play(&short);
    assert_eq!(error, None);
    let wav: Vec<i16> = hound::WavReader::open(&f.wav)
        .unwrap()
        .samples::<i16>()
        .map(Result::unwrap)
        .collect();
    assert!(
        samples.len() >= wav.len(),
        "{} of {}",
        samples.len(),
        wav.len()
    );
    assert_eq!(
        &samples[..wav.len()],
        &wav[..],
        "the recording's samples, untouched"
    );
    // Past the recording, only the silence that fills its last frame.
    assert!(samples[wav.len()..].iter().all(|&s| s == 0));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("element-short.tsv") && w.contains("before the audio does")),
        "{warnings:?}"
    );
    let long = write("element-long.tsv", "0\t0.5\tpau\n0.5\t9.0\taa\n");
    let (_, _, error) = play(&long);
    let error = error.expect("an error for timings longer than the audio");
    assert!(
        error.contains("element-long.tsv") && error.contains("longer than the audio"),
        "{error}"
    );
}

/// The first sample louder than a whisper: where speech starts.
fn onset(samples: &[i16]) -> usize {
    samples.iter().position(|s| s.unsigned_abs() > 300).unwrap()
}

#[test]
fn the_daemon_says_a_recording_posted_as_a_form() {
    let f = fixture();
    let out = f.dir.path().join("served.mp4");
    let timings = write("served.TextGrid", &textgrid(&f.phones));
    let mut flags = vec!["-o".to_owned(), out.to_str().unwrap().to_owned()];
    flags.extend(
        common::video::still_face(FPS, common::small_model().1)
            .into_iter()
            .skip(2),
    );
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let served = common::served::Served::start_pipeline("record", &flags);
    let (code, answer) = served.post_form(&[
        format!("audio=@{}", f.wav.display()),
        format!("timings=@{}", timings.display()),
    ]);
    assert_eq!(code, 202, "{answer}");
    let seconds = answer["seconds"].as_f64().unwrap();
    assert!((seconds - audio_end()).abs() < 0.05, "{answer}");
    assert_eq!(answer["warnings"], serde_json::json!([]), "{answer}");
    served.wait_for_status("the recording", std::time::Duration::from_secs(60), |s| {
        s["spoken"] == 1 && s["state"] == "idle"
    });
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");

    // The recording's own samples are in the stream, from a frame's start.
    let mut reader = hound::WavReader::open(&f.wav).unwrap();
    let rate = reader.spec().sample_rate;
    let wav: Vec<i16> = reader.samples::<i16>().map(Result::unwrap).collect();
    let decoded = common::ffmpeg_audio(&out, rate);
    let guess = onset(&decoded) as i64 - onset(&wav) as i64;
    let slack = i64::from(rate) / 50;
    let from = (guess - slack).max(0);
    let (lag, correlation) = common::align(&wav, &decoded[from as usize..], slack);
    let start = (from + lag) as f64 / f64::from(rate);
    let frame = 1.0 / f64::from(FPS);
    let k0 = (start / frame).round() as usize;
    let off_ms = (start - k0 as f64 * frame) * 1000.0;
    eprintln!(
        "served: starts at {start:.4} s (frame {k0}, {off_ms:.3} ms off), correlation {correlation:.4}"
    );
    assert!(correlation > 0.9, "correlation {correlation:.3}");
    assert!(
        off_ms.abs() <= AUDIO_TOLERANCE_MS,
        "the voice is {off_ms:.2} ms off the frames"
    );

    // Its frames, from there, close the lips where the Festival-driven render does.
    let video = decode_video(&out);
    let n = f.reference.frames.len();
    assert!(
        video.frames.len() >= k0 + n,
        "{} frames",
        video.frames.len()
    );
    let said = Video {
        width: video.width,
        height: video.height,
        frames: video.frames[k0..k0 + n].to_vec(),
    };
    assert_bilabials_match("served", &said);
}

#[test]
fn the_daemon_refuses_bad_recordings_with_one_sentence() {
    let f = fixture();
    let served = common::served::Served::start(&[]);
    let not_audio = write("notes.wav", "these are words, not sound\n");
    let (code, answer) = served.post_form(&[format!("audio=@{}", not_audio.display())]);
    assert_eq!(code, 415, "{answer}");
    let message = answer["error"].as_str().unwrap();
    assert!(message.starts_with("notes.wav: "), "{message}");
    assert!(message.contains("cannot decode it as audio"), "{message}");

    let malformed = write("broken.tsv", "0\t0.5\tpau\n0.5\tzz\tm\n");
    let (code, answer) = served.post_form(&[
        format!("audio=@{}", f.wav.display()),
        format!("timings=@{}", malformed.display()),
    ]);
    assert_eq!(code, 400, "{answer}");
    let message = answer["error"].as_str().unwrap();
    assert!(message.starts_with("broken.tsv line 2"), "{message}");

    let (code, answer) = served.post_form(&["timings=@/dev/null".to_owned()]);
    assert_eq!(code, 400, "{answer}");
    assert!(
        answer["error"].as_str().unwrap().contains("no audio"),
        "{answer}"
    );
    let (code, answer) = served.post_form(&[
        format!("audio=@{}", f.wav.display()),
        "phone_set=klingon".into(),
    ]);
    assert_eq!(code, 400, "{answer}");
    assert!(
        answer["error"].as_str().unwrap().contains("the sets are"),
        "{answer}"
    );

    // Longer than the daemon takes: refused while decoding, not held in memory.
    let long = f.dir.path().join("long.wav");
    let seconds = miketalk::daemon::upload::LONGEST_SECONDS + 5;
    common::write_wav(&long, 8000, (0..8000 * seconds).map(|_| 0i16));
    let (code, answer) = served.post_form(&[format!("audio=@{}", long.display())]);
    assert_eq!(code, 413, "{answer}");
    assert!(
        answer["error"].as_str().unwrap().contains("longer than"),
        "{answer}"
    );

    // Nothing refused reached the queue; the stream went on.
    let status = served.json("GET", "/v1/status", "").1;
    assert_eq!(status["spoken"], 0, "{status}");
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
    assert!(!log.contains("panicked"), "{log}");
}
