//! The default mouth on a real recording with its own alignment: praatio's `bobby.wav` and
//! `bobby_phones.TextGrid` ("Bobby ripped the ledger"), fetched from praatio's source
//! distribution at test time (never committed), rendered with the real face and judged by
//! dlib's 68 landmarks (scripts/lip-metrics.sh), not by anything miketalk computes.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The praatio release whose example files the test uses.
const PRAATIO: &str = "praatio==6.2.2";
const FILES: &str = "praatio-6.2.2/examples/files";

/// The inner lips' opening, in inter-ocular distances, that an open vowel (aa ae ah ao aw
/// ay) must reach, and under which the lips count as closed: the lips bench's bounds.
const OPEN: f64 = 0.05;
const CLOSED: f64 = 0.03;

/// The real face `scripts/setup.sh` builds.
fn franck_model() -> PathBuf {
    let path = miketalk_core::model::models_dir().join(miketalk_core::model::FRANCK);
    assert!(
        path.is_file(),
        "{} is missing: run scripts/setup.sh (it builds the real face)",
        path.display()
    );
    path
}

/// Checks that `command` ran and succeeded.
fn check(command: &mut Command, what: &str) -> Vec<u8> {
    let out = command.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// praatio's bobby files, downloaded with the pip of the venv set-up made.
fn bobby(dir: &Path) -> (PathBuf, PathBuf) {
    let python = miketalk_core::paths::data_dir().join("pocketsphinx/bin/python3");
    assert!(
        python.is_file(),
        "{} is missing: run scripts/setup.sh",
        python.display()
    );
    check(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "download",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(["--no-deps", "--no-binary", ":all:", PRAATIO, "-d"])
            .arg(dir),
        "pip download praatio",
    );
    let sdist = dir.join("praatio-6.2.2.tar.gz");
    let (wav, grid) = (
        format!("{FILES}/bobby.wav"),
        format!("{FILES}/bobby_phones.TextGrid"),
    );
    check(
        Command::new("tar")
            .arg("-xzf")
            .arg(&sdist)
            .arg("-C")
            .arg(dir)
            .args([&wav, &grid]),
        "unpacking praatio",
    );
    (dir.join(wav), dir.join(grid))
}

/// The intervals of a TextGrid's one tier: (start, end, text), read here on their own.
fn intervals(grid: &str) -> Vec<(f64, f64, String)> {
    let mut out = Vec::new();
    let (mut start, mut end) = (None, None);
    for line in grid.lines().map(str::trim) {
        let value = |key: &str| line.strip_prefix(key).map(|v| v.trim().to_string());
        if let Some(v) = value("xmin =") {
            start = v.parse::<f64>().ok();
        } else if let Some(v) = value("xmax =") {
            end = v.parse::<f64>().ok();
        } else if let (Some(v), Some(s), Some(e)) = (value("text ="), start, end) {
            out.push((s, e, v.trim_matches('"').to_string()));
        }
    }
    out
}

#[test]
fn bobby_opens_on_both_vowels_and_closes_between() {
    let dir = tempfile::tempdir().unwrap();
    let (wav, grid) = bobby(dir.path());
    let video = dir.path().join("bobby.mp4");
    let model = franck_model();
    let said = common::run(
        &[
            "say",
            "--audio",
            wav.to_str().unwrap(),
            "--timings",
            grid.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "-o",
            video.to_str().unwrap(),
        ],
        dir.path(),
    );
    common::ok(&said);
    let json = dir.path().join("lips.json");
    let wrapper = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lip-metrics.sh");
    check(
        Command::new(wrapper).arg(&video).arg("-o").arg(&json),
        "lip-metrics",
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fps = report["fps"].as_f64().unwrap();
    let aperture: Vec<Option<f64>> = report["aperture"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64())
        .collect();
    // The frames whose times fall inside [start, end), or the one nearest its middle.
    let inside = |start: f64, end: f64| -> Vec<f64> {
        let frames: Vec<f64> = (0..aperture.len())
            .filter(|&k| (start..end).contains(&(k as f64 / fps)))
            .filter_map(|k| aperture[k])
            .collect();
        if frames.is_empty() {
            let k = ((start + end) / 2.0 * fps).round() as usize;
            aperture.get(k).copied().flatten().into_iter().collect()
        } else {
            frames
        }
    };
    let phones = intervals(&std::fs::read_to_string(&grid).unwrap());
    let labels: Vec<&str> = phones.iter().map(|p| p.2.as_str()).collect();
    assert_eq!(&labels[..5], ["", "B", "AA1", "B", "IY0"], "{labels:?}");
    let peak = |i: usize| {
        inside(phones[i].0, phones[i].1)
            .into_iter()
            .fold(0.0, f64::max)
    };
    // The o (AA1) is an open vowel; the y (IY0, unstressed and spread) opens less, as a
    // talker's does, but must part the lips.
    let (o, y) = (peak(2), peak(4));
    assert!(
        o >= OPEN,
        "the o of Bobby opens to {o:.3} IOD: {aperture:?}"
    );
    assert!(
        y >= CLOSED,
        "the y of Bobby parts the lips by only {y:.3} IOD: {aperture:?}"
    );
    // And the lips meet for the second b between them (its own frames, or the frames
    // either side of it when none falls inside).
    let (b0, b1) = (phones[3].0 - 0.5 / fps, phones[3].1 + 0.5 / fps);
    let shut = inside(b0, b1).into_iter().fold(f64::INFINITY, f64::min);
    assert!(
        shut < CLOSED && shut < 0.5 * o.min(y),
        "the b of Bobby is {shut:.3} IOD between vowels of {o:.3} and {y:.3}"
    );
}
