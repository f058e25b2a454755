//! The real-time factor of `say --audio … --recognize` to MP4 with the default model, beside
//! `say --audio … --timings …` of the same recording: what recognizing the phones costs.
//!
//! The recording is Festival's voice of the say bench's text, repeated to a minute, written
//! once as a WAV with Festival's phones as a TSV. A bench binary: the best of two runs each.

use miketalk_core::tts::Speaker;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use miketalk_core::festival::{Festival, Settings};

#[path = "common/release.rs"]
#[allow(dead_code)]
mod release;
#[path = "common/say_text.rs"]
mod say_text;

/// How long the recording is at least.
const SECONDS: f64 = 60.0;

fn main() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let binary = release::release_binary(root, &release::target_dir());

    let mut festival = Festival::start(Settings::default()).expect("Festival");
    let mut samples: Vec<i16> = Vec::new();
    let mut timings = String::new();
    let mut rate = 0;
    while (samples.len() as f64) < SECONDS * f64::from(rate.max(1)) {
        for u in festival.speak(say_text::TEXT) {
            let u = u.expect("Festival speaks the text");
            rate = u.sample_rate;
            let at = samples.len() as f64 / f64::from(rate);
            for p in &u.phones {
                writeln!(
                    timings,
                    "{:.6}\t{:.6}\t{}",
                    at + p.start,
                    at + p.end,
                    p.name
                )
                .expect("a string");
            }
            samples.extend_from_slice(&u.samples);
        }
    }
    let seconds = samples.len() as f64 / f64::from(rate);
    let wav = dir.path().join("recording.wav");
    let tsv = dir.path().join("recording.tsv");
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(&wav, spec).expect("writing the WAV");
    for &s in &samples {
        writer.write_sample(s).expect("writing the WAV");
    }
    writer.finalize().expect("writing the WAV");
    std::fs::write(&tsv, timings).expect("writing the timings");

    let out = dir.path().join("out.mp4");
    let mut best = [0f64; 2];
    for run in 1..=2 {
        for (i, phones) in [["--timings", tsv.to_str().unwrap()], ["--recognize", ""]]
            .iter()
            .enumerate()
        {
            let started = Instant::now();
            let o = Command::new(&binary)
                .arg("say")
                .arg("--audio")
                .arg(&wav)
                .args(phones.iter().filter(|a| !a.is_empty()))
                .arg("-o")
                .arg(&out)
                .output()
                .expect("running miketalk say");
            let wall = started.elapsed().as_secs_f64();
            assert!(
                o.status.success(),
                "say --audio {} failed: {}",
                phones[0],
                String::from_utf8_lossy(&o.stderr)
            );
            println!(
                "recognize/say --audio {}, run {run}: {seconds:.1} s of recording in {wall:.2} s: {:.1}x real time",
                phones[0],
                seconds / wall
            );
            best[i] = best[i].max(seconds / wall);
        }
    }
    println!(
        "recognize: --timings {:.1}x, --recognize {:.1}x real time (best of 2, default model); recognizing costs {:.2} s per second of audio",
        best[0],
        best[1],
        1.0 / best[1] - 1.0 / best[0]
    );
}
