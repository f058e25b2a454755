//! The real-time factor of `say --audio … --timings …` to MP4 with the default model: a
//! 10-minute recording with its phones (no Festival at render time), decoded, morphed, encoded.
//!
//! The recording is Festival's voice of the say bench's text, repeated to ten minutes with
//! its phones shifted along, written once into a temporary folder as a WAV and a TSV. A bench
//! binary: the best of two runs, as × real time.

use miketalk_core::tts::Speaker;
use std::fmt::Write as _;
use std::process::Command;
use std::time::Instant;

use miketalk_core::festival::{Festival, Settings};

#[path = "common/release.rs"]
#[allow(dead_code)]
mod release;
#[path = "common/say_text.rs"]
mod say_text;

/// How long the recording is at least: the ten minutes.
const SECONDS: f64 = 600.0;

fn main() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let binary = release::release_binary(root, &release::target_dir());

    // Festival once, for one block of voice and phones.
    let mut festival = Festival::start(Settings::default()).expect("Festival");
    let mut block: Vec<i16> = Vec::new();
    let mut phones: Vec<(f64, f64, String)> = Vec::new();
    let mut rate = 0;
    for u in festival.speak(say_text::TEXT) {
        let u = u.expect("Festival speaks the text");
        rate = u.sample_rate;
        let at = block.len() as f64 / f64::from(rate);
        phones.extend(
            u.phones
                .iter()
                .map(|p| (at + p.start, at + p.end, p.name.clone())),
        );
        block.extend_from_slice(&u.samples);
    }
    let block_seconds = block.len() as f64 / f64::from(rate);
    let repeats = (SECONDS / block_seconds).ceil() as usize;

    // The block repeated, its phones shifted by each repeat's start.
    let wav = dir.path().join("recording.wav");
    let tsv = dir.path().join("recording.tsv");
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(&wav, spec).expect("writing the WAV");
    let mut timings = String::new();
    for r in 0..repeats {
        let shift = r as f64 * block_seconds;
        for &s in &block {
            writer.write_sample(s).expect("writing the WAV");
        }
        for (start, end, name) in &phones {
            // The µs Festival prints; each block ends where the next starts.
            let (start, end) = (start + shift, (end + shift).min(shift + block_seconds));
            if end > start {
                writeln!(timings, "{start:.6}\t{end:.6}\t{name}").expect("a string");
            }
        }
    }
    writer.finalize().expect("writing the WAV");
    std::fs::write(&tsv, timings).expect("writing the timings");
    let seconds = repeats as f64 * block_seconds;

    let out = dir.path().join("out.mp4");
    let text = dir.path().join("text.txt");
    std::fs::write(&text, say_text::TEXT).expect("writing the text");
    let mut best = 0f64;
    let mut best_text = 0f64;
    for run in 1..=2 {
        // The text path in the same conditions, for a figure a busy machine moves alike:
        // the same voice and face, Festival speaking the block at render time.
        let started = Instant::now();
        let o = Command::new(&binary)
            .arg("say")
            .arg("--file")
            .arg(&text)
            .arg("-o")
            .arg(&out)
            .output()
            .expect("running miketalk say");
        assert!(
            o.status.success(),
            "say failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        best_text = best_text.max(block_seconds / started.elapsed().as_secs_f64());

        let cpu_before = children_cpu_seconds();
        let started = Instant::now();
        let o = Command::new(&binary)
            .arg("say")
            .arg("--audio")
            .arg(&wav)
            .arg("--timings")
            .arg(&tsv)
            .arg("-o")
            .arg(&out)
            .output()
            .expect("running miketalk say");
        let wall = started.elapsed().as_secs_f64();
        assert!(
            o.status.success(),
            "say --audio failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let factor = seconds / wall;
        let cpu = children_cpu_seconds() - cpu_before;
        // What two cores of its own would give it, were its work spread over both: the wall
        // time is the figure, this says how much of it a busy machine took away.
        println!(
            "recording/say --audio --timings, run {run}: {seconds:.1} s of recording in {wall:.2} s: {factor:.1}x real time ({cpu:.1} s of CPU: {:.1}x per two cores' CPU time)",
            seconds / (cpu / 2.0)
        );
        best = best.max(factor);
    }
    println!("recording/say --audio --timings: {best:.1}x real time (best of 2, default model)");
    println!(
        "recording/say TEXT (the {block_seconds:.1} s block, Festival included): {best_text:.1}x real time; the recording at {:.2}x its speed",
        best / best_text
    );
}

/// User and system CPU time of the waited-for children so far, in seconds.
fn children_cpu_seconds() -> f64 {
    // SAFETY: rusage is plain integers, for which all zeroes is a value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes only into the struct it is given.
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } != 0 {
        return f64::NAN;
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}
