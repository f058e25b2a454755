//! How the lips move (issues 12 and 24): renders a fixed set of sentences with the release
//! binary's `say` and the default model, per mode, writes each MP4 and its phone timeline
//! (`miketalk phonemes`) into target/lips/<mode>/, and measures them with
//! scripts/lip-metrics.sh (dlib's 68-point landmarks: the inner-lip aperture over the
//! inter-ocular distance, IOD, per frame; the head pose by scripts/life_metrics.py's tracker;
//! the sound's RMS envelope), beside the real FG-NET clip (~/.cache/miketalk/franck.mp4,
//! which has neither sound nor phones). Prints one table, a row per mode, the real talker's
//! and issue 24's targets: the open vowels (aa ae ah ao aw ay) whose peak aperture inside the
//! phone reaches 0.05, the bilabials (m b p, at their midpoint frame) under 0.03, jitter
//! (mean |first difference| per frame), d′ of open vowels against m/b/p at their midpoint
//! frames, the mouth's lag behind the voice by phone shift (the shift maximising d′) and by
//! the envelope's cross-correlation with the aperture (positive: the mouth behind), and the
//! head's rotation and translation SD and RMS velocity within each sentence (the real clip in
//! windows of the sentences' mean length; `cargo bench --bench life` measures 60 s of speech
//! and of idling). Then the lags' self-check (every timeline and the sound delayed by 80 ms:
//! both lags must come out 80 ms lower) and the older details: roughness (mean |second
//! difference|), P50/P90, the open vowels' median and the bilabial median over it. Also
//! draws a contact sheet of the mouth for "My mama baked a big apple pie." per mode into
//! target/lips/mouth-<mode>.png, to compare by eye.
//!
//! The modes are the default, `--coarticulation none` and `--coarticulation dominance`;
//! `MIKETALK_LIPS_SAY_ARGS` replaces them: arguments for every `say` (split on whitespace),
//! one row per `;`-separated set, an empty set being the default; a `--voice NAME` among
//! them is given to `phonemes` too. A set starting with `heard` renders Festival's speech
//! of each sentence through the `miketalk` filter instead, from its WAV (the filter hears it,
//! as audio streamed in; the rest of the set are the filter's properties); one starting
//! with `recognized`, with `say --audio WAV --recognize` (the whole file recognized at once). The first run
//! sets up the venv (pip); the real clip's
//! measures are kept while the clip and the scripts are unchanged. Run with `cargo bench
//! --bench lips`.

use std::fs;
use std::path::Path;
use std::process::Command;

use serde_json::Value;

#[path = "common/release.rs"]
mod release;
use release::{read_json, release_binary, run, target_dir};

/// Bilabials, open vowels, both in one breath, fast runs of short words and slow speech
/// broken by pauses.
const SENTENCES: &[&str] = &[
    "Mama made a pie for Bob.",
    "Peter Piper picked a peck of pickled peppers.",
    "Bob bought a big blue balloon for the baby.",
    "My father saw a large car parked by the dark barn.",
    "How about a cup of hot coffee, Paul?",
    "I am calm, and I am not afraid of the dark.",
    "Quick, pick up the map, pass me the pen, and bring a bit of paper, please.",
    "Well... maybe. Maybe not... I don't know, Mom.",
    "She sells sea shells by the sea shore.",
    "The quick brown fox jumps over the lazy dog.",
];

/// Under this aperture (in inter-ocular distances) a bilabial counts as closed.
const CLOSED_BELOW: f64 = 0.03;

/// The modes measured when MIKETALK_LIPS_SAY_ARGS is unset.
const DEFAULT_MODES: &str = "; --coarticulation none; --coarticulation dominance";

/// The sentence of the mouth's contact sheet (docs/lipsync.md's, drawn by scripts/setup.sh).
const SHEET_SENTENCE: &str = "My mama baked a big apple pie.";
const SHEET_ARGS: &[&str] = &[
    "--start",
    "4",
    "--every",
    "1",
    "--count",
    "20",
    "--crop",
    "140,170,110,75",
    "--scale",
    "1.2",
];

/// The lags' self-check: every timeline and the sound delayed by this (ms).
const SELF_CHECK_MS: &str = "80";

/// One table row's numbers; `None` prints as a dash.
#[derive(Default)]
struct Row {
    open_peak: Option<f64>,
    d_prime: Option<f64>,
    lag_phone: Option<f64>,
    lag_envelope: Option<f64>,
    head_rotation_sd: Option<f64>,
    head_translation_sd: Option<f64>,
    head_velocity: Option<f64>,
    jitter: Option<f64>,
    roughness: Option<f64>,
    p50: Option<f64>,
    p90: Option<f64>,
    bilabial_closed: Option<f64>,
    open_median: Option<f64>,
    ratio: Option<f64>,
    frames: usize,
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let target = target_dir();
    let out = target.join("lips");
    fs::create_dir_all(&out).expect("creating target/lips");
    let miketalk = release_binary(root, &target);
    let wrapper = root.join("scripts/lip-metrics.sh");

    let modes =
        std::env::var("MIKETALK_LIPS_SAY_ARGS").unwrap_or_else(|_| DEFAULT_MODES.to_string());
    let mut rows = Vec::new();
    let mut checks = Vec::new();
    let mut seconds = Vec::new();
    for extra in modes.split(';') {
        let extra: Vec<String> = extra.split_whitespace().map(String::from).collect();
        let name = if extra.is_empty() {
            "default".to_string()
        } else {
            extra.join(" ")
        };
        let dir = out.join(slug(&extra));
        fs::create_dir_all(&dir).expect("creating the mode's folder");
        let sheet = out.join(format!("mouth-{}.png", slug(&extra)));
        mouth_sheet(&miketalk, &dir.join("mouth.mp4"), &sheet, &extra);
        eprintln!("lips: {name}: the mouth's sheet in {}", sheet.display());
        let reports: Vec<Value> = SENTENCES
            .iter()
            .enumerate()
            .map(|(i, text)| render_and_measure(&miketalk, &wrapper, &dir, i, text, &extra))
            .collect();
        seconds.extend(
            reports
                .iter()
                .filter_map(|r| Some(r["frames"].as_f64()? / r["fps"].as_f64()?)),
        );
        let jsons: Vec<_> = (0..SENTENCES.len())
            .map(|i| dir.join(format!("{i:02}.json")))
            .collect();
        let pooled_json = dir.join("pooled.json");
        run(Command::new(&wrapper)
            .arg("pool")
            .args(&jsons)
            .args(["--self-check", SELF_CHECK_MS])
            .arg("-o")
            .arg(&pooled_json));
        let together = read_json(&pooled_json);
        let mut row = pooled(&reports);
        row.open_peak = together["open_peak_share"].as_f64();
        row.d_prime = together["d_prime"].as_f64();
        row.lag_phone = together["lag_phone_ms"].as_f64();
        row.lag_envelope = together["lag_envelope_ms"].as_f64();
        head_into(&mut row, &together["head"]);
        checks.push((name.clone(), together["self_check"].clone()));
        rows.push((name, row));
    }

    let clip = miketalk_core::paths::franck_clip();
    let mut real = None;
    if clip.is_file() {
        // The real talker's head in windows as long as the sentences, on average (to 0.5 s).
        let window = (mean(&seconds).unwrap_or(3.0) * 2.0).round() / 2.0;
        let report = real_clip(&wrapper, &clip, &out.join("franck.json"), window);
        let mut row = from_report(&report);
        head_into(&mut row, &report["head"]);
        real = Some(rows.len());
        rows.push((format!("real franck (head in {window} s windows)"), row));
        rows.push((
            "real franck (most active ¼)".into(),
            from_report(&report["most_active"]),
        ));
    } else {
        eprintln!(
            "lips: no real clip at {} (scripts/fetch-franck.sh fetches it)",
            clip.display()
        );
    }
    print_table(&rows, real);
    print_checks(&checks);
    print_details(&rows);
}

/// Renders the contact sheet's sentence into `mp4` and draws the mouth's frames into `png`.
fn mouth_sheet(miketalk: &Path, mp4: &Path, png: &Path, extra: &[String]) {
    say(miketalk, SHEET_SENTENCE, mp4, extra);
    run(Command::new(miketalk)
        .args(["video", "sheet"])
        .arg(mp4)
        .args(SHEET_ARGS)
        .arg("-o")
        .arg(png));
}

/// The mode that hears Festival's speech as audio: the `miketalk` filter, in a
/// gst-launch-1.0 pipeline from the WAV of `miketalk phonemes --wav`.
const HEARD: &str = "heard";

/// The mode that recognizes Festival's WAV as a whole: `say --audio WAV --recognize`.
const RECOGNIZED: &str = "recognized";

/// `text` into `mp4`: `say` with `extra`, in the mode [`RECOGNIZED`] Festival's WAV of it
/// recognized whole, or in the mode [`HEARD`] Festival's WAV of it
/// through the filter (the rest of `extra` set as its properties).
fn say(miketalk: &Path, text: &str, mp4: &Path, extra: &[String]) {
    let first = extra.first().map(String::as_str);
    if first == Some(RECOGNIZED) {
        let wav = mp4.with_extension("wav");
        run(Command::new(miketalk)
            .arg("phonemes")
            .arg(text)
            .arg("--wav")
            .arg(&wav));
        run(Command::new(miketalk)
            .args(["say", "--recognize", "--audio"])
            .arg(&wav)
            .arg("-o")
            .arg(mp4)
            .args(&extra[1..]));
        return;
    }
    if first != Some(HEARD) {
        run(Command::new(miketalk)
            .arg("say")
            .arg(text)
            .arg("-o")
            .arg(mp4)
            .args(extra));
        return;
    }
    let wav = mp4.with_extension("wav");
    run(Command::new(miketalk)
        .arg("phonemes")
        .arg(text)
        .arg("--wav")
        .arg(&wav));
    run(Command::new("gst-launch-1.0")
        .args(["-q", "filesrc"])
        .arg(format!("location={}", wav.display()))
        .args([
            "!",
            "wavparse",
            "!",
            "audioconvert",
            "!",
            "miketalk",
            "name=m",
        ])
        .args(&extra[1..])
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
        .arg(format!("location={}", mp4.display()))
        .args([
            "m.audio",
            "!",
            "queue",
            "!",
            "audioconvert",
            "!",
            "avenc_aac",
            "!",
            "mux.",
        ])
        .env(
            "GST_PLUGIN_PATH",
            miketalk.parent().expect("the binary's folder"),
        ));
}

/// The head's figures of a report or a pool into the row.
fn head_into(row: &mut Row, head: &Value) {
    row.head_rotation_sd = head["rotation_sd_deg"].as_f64();
    row.head_translation_sd = head["translation_sd_iod"].as_f64();
    row.head_velocity = head["rms_velocity_iod_s"].as_f64();
}

/// A folder name for a set of extra `say` arguments: "default", or them joined.
fn slug(extra: &[String]) -> String {
    if extra.is_empty() {
        return "default".into();
    }
    let joined = extra.join("_");
    joined
        .trim_start_matches('-')
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Renders sentence `i` to NN.mp4, its timeline to NN.tsv, and measures them into NN.json.
fn render_and_measure(
    miketalk: &Path,
    wrapper: &Path,
    dir: &Path,
    i: usize,
    text: &str,
    extra: &[String],
) -> Value {
    let mp4 = dir.join(format!("{i:02}.mp4"));
    let tsv = dir.join(format!("{i:02}.tsv"));
    let json = dir.join(format!("{i:02}.json"));
    say(miketalk, text, &mp4, extra);
    let mut phonemes = Command::new(miketalk);
    phonemes.arg("phonemes").arg(text);
    if let Some(at) = extra.iter().position(|a| a == "--voice") {
        phonemes.args(&extra[at..(at + 2).min(extra.len())]);
    } else if let Some(voice) = extra.iter().find(|a| a.starts_with("--voice=")) {
        phonemes.arg(voice);
    }
    let timeline = run(&mut phonemes);
    fs::write(&tsv, timeline).expect("writing the timeline");
    run(Command::new(wrapper)
        .arg(&mp4)
        .arg("--timeline")
        .arg(&tsv)
        .arg("--head")
        .arg("-o")
        .arg(&json));
    read_json(&json)
}

/// The real clip's measures with its most active quarter and its head in `window`-second
/// windows, reused while newer than the clip and the scripts and of the same window.
fn real_clip(wrapper: &Path, clip: &Path, json: &Path, window: f64) -> Value {
    let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
    let scripts =
        ["lip_metrics.py", "life_metrics.py"].map(|s| modified(&wrapper.with_file_name(s)));
    let fresh = match (modified(json), modified(clip)) {
        (Some(j), Some(c)) => j > c && scripts.iter().all(|s| s.is_some_and(|s| j > s)),
        _ => false,
    };
    let same_window = || read_json(json)["head"]["window_s"].as_f64() == Some(window);
    if !fresh || !same_window() {
        eprintln!("lips: measuring {} (a few minutes)", clip.display());
        run(Command::new(wrapper)
            .arg(clip)
            .args(["--most-active", "0.25", "--head", "--head-window"])
            .arg(window.to_string())
            .arg("-o")
            .arg(json));
    }
    read_json(json)
}

fn numbers(value: &Value) -> Vec<Option<f64>> {
    value
        .as_array()
        .map(|a| a.iter().map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// All sentences as one: differences within each sentence, pooled over all of them;
/// percentiles and the phone medians over all frames and phones.
fn pooled(reports: &[Value]) -> Row {
    let (mut first, mut second, mut all) = (Vec::new(), Vec::new(), Vec::new());
    let (mut bilabial, mut open) = (Vec::new(), Vec::new());
    for report in reports {
        let series = numbers(&report["aperture"]);
        for w in series.windows(2) {
            if let [Some(a), Some(b)] = w {
                first.push((b - a).abs());
            }
        }
        for w in series.windows(3) {
            if let [Some(a), Some(b), Some(c)] = w {
                second.push((c - 2.0 * b + a).abs());
            }
        }
        all.extend(series.iter().flatten());
        bilabial.extend(numbers(&report["bilabial_apertures"]).into_iter().flatten());
        open.extend(numbers(&report["open_apertures"]).into_iter().flatten());
    }
    let closed = (!bilabial.is_empty()).then(|| {
        bilabial.iter().filter(|&&a| a < CLOSED_BELOW).count() as f64 / bilabial.len() as f64
    });
    let open_median = percentile(&mut open, 50.0);
    let ratio = match (percentile(&mut bilabial, 50.0), open_median) {
        (Some(b), Some(o)) if o > 0.0 => Some(b / o),
        _ => None,
    };
    Row {
        jitter: mean(&first),
        roughness: mean(&second),
        p50: percentile(&mut all, 50.0),
        p90: percentile(&mut all, 90.0),
        bilabial_closed: closed,
        open_median,
        ratio,
        frames: all.len(),
        ..Row::default()
    }
}

/// A row from one report of the script (the real clip's, which has no timeline).
fn from_report(report: &Value) -> Row {
    Row {
        jitter: report["jitter"].as_f64(),
        roughness: report["roughness"].as_f64(),
        p50: report["p50"].as_f64(),
        p90: report["p90"].as_f64(),
        frames: report["frames"].as_u64().unwrap_or(0) as usize,
        ..Row::default()
    }
}

fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The percentile with linear interpolation between ranks, as numpy's default.
fn percentile(values: &mut [f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let rank = p / 100.0 * (values.len() - 1) as f64;
    let (low, high) = (rank.floor() as usize, rank.ceil() as usize);
    Some(values[low] + (values[high] - values[low]) * (rank - low as f64))
}

/// Cells: a number, a share, a lag, each a dash when missing.
fn cell(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.3}"))
}
fn share(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |s| format!("{:.0} %", s * 100.0))
}
fn lag(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:+.0} ms"))
}

/// A head figure with its ratio to the real talker's, "0.099 (0.34×)".
fn head_cell(v: Option<f64>, real: Option<f64>, digits: usize) -> String {
    match (v, real) {
        (Some(v), Some(r)) if r > 0.0 => format!("{v:.digits$} ({:.2}×)", v / r),
        (Some(v), _) => format!("{v:.digits$}"),
        _ => "-".to_string(),
    }
}

fn print_rows(header: &[&str], rows: &[(String, Vec<String>)]) {
    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for (name, cells) in rows {
        widths[0] = widths[0].max(name.chars().count());
        for (w, c) in widths[1..].iter_mut().zip(cells) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |first: &str, cells: Vec<&str>| {
        let mut text = format!("{first}{}", " ".repeat(widths[0] - first.chars().count()));
        for (w, c) in widths[1..].iter().zip(cells) {
            text += &format!("  {}{c}", " ".repeat(w - c.chars().count()));
        }
        println!("{}", text.trim_end());
    };
    line(header[0], header[1..].to_vec());
    for (name, cells) in rows {
        line(name, cells.iter().map(String::as_str).collect());
    }
}

/// The table of issue 24's measures, the real talker's row `real` and the targets.
fn print_table(rows: &[(String, Row)], real: Option<usize>) {
    let real_row = real.map(|i| &rows[i].1);
    let mut lines: Vec<(String, Vec<String>)> = rows
        .iter()
        .enumerate()
        .map(|(i, (name, r))| {
            // The real talker's own ratios are 1: printed without them.
            let of_real =
                |f: fn(&Row) -> Option<f64>| real_row.filter(|_| Some(i) != real).and_then(f);
            (
                name.clone(),
                vec![
                    share(r.open_peak),
                    share(r.bilabial_closed),
                    cell(r.jitter),
                    r.d_prime.map_or("-".to_string(), |d| format!("{d:.2}")),
                    lag(r.lag_phone),
                    lag(r.lag_envelope),
                    head_cell(r.head_translation_sd, of_real(|r| r.head_translation_sd), 3),
                    head_cell(r.head_rotation_sd, of_real(|r| r.head_rotation_sd), 2),
                    head_cell(r.head_velocity, of_real(|r| r.head_velocity), 3),
                ],
            )
        })
        .collect();
    let band = "0.6–1.5× real";
    lines.push((
        "target (issue 24)".into(),
        [
            "≥ 95 %",
            "100 %",
            "≤ 0.015",
            "≥ 3",
            "±20 ms",
            "±20 ms",
            band,
            band,
            band,
        ]
        .map(String::from)
        .to_vec(),
    ));
    print_rows(
        &[
            "source",
            "open≥.05",
            "mbp<.03",
            "jitter",
            "d′",
            "lag phone",
            "lag env",
            "head SD (IOD)",
            "head SD (°)",
            "head RMS v (IOD/s)",
        ],
        &lines,
    );
    println!(
        "(head: within each sentence, about its own mean; `cargo bench --bench life` \
         measures 60 s of speech and 60 s of idling against the real clip)"
    );
}

/// The lags' self-check of each mode.
fn print_checks(checks: &[(String, Value)]) {
    for (name, check) in checks {
        for key in ["lag_phone_ms", "lag_envelope_ms"] {
            let c = &check[key];
            if c.is_null() {
                continue;
            }
            println!(
                "self-check {name}, {}: {} unshifted, {} with timeline and sound {} ms later \
                 (expected {}): {}",
                if key == "lag_phone_ms" {
                    "lag by phone shift"
                } else {
                    "lag by envelope"
                },
                lag(c["unshifted"].as_f64()),
                lag(c["shifted"].as_f64()),
                check["delay_ms"].as_f64().unwrap_or(0.0),
                lag(c["expected"].as_f64()),
                if c["ok"].as_bool() == Some(true) {
                    "ok"
                } else {
                    "FAIL"
                },
            );
        }
    }
}

/// The older measures (issue 12).
fn print_details(rows: &[(String, Row)]) {
    let lines: Vec<(String, Vec<String>)> = rows
        .iter()
        .map(|(name, r)| {
            (
                name.clone(),
                vec![
                    cell(r.roughness),
                    cell(r.p50),
                    cell(r.p90),
                    cell(r.open_median),
                    cell(r.ratio),
                    r.frames.to_string(),
                ],
            )
        })
        .collect();
    println!();
    print_rows(
        &["source", "rough", "P50", "P90", "open med", "b/o", "frames"],
        &lines,
    );
}
