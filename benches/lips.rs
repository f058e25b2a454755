//! How the lips move (issue 12): renders a fixed set of sentences with the release binary's
//! `say` and the default model, writes each MP4 and its phone timeline (`miketalk
//! phonemes`) into target/lips/, and measures them with scripts/lip-metrics.sh (dlib's
//! 68-point landmarks: the inner-lip aperture over the inter-ocular distance, per frame),
//! beside the real FG-NET clip (~/.cache/miketalk/franck.mp4), whole and its most active
//! quarter. Prints one table: jitter (mean |first difference|), roughness (mean |second
//! difference|), P50/P90 of the aperture, the share of bilabials (m b p, at their midpoint
//! frame) under 0.03, the open vowels' median and the bilabial median over it.
//!
//! `MIKETALK_LIPS_SAY_ARGS` adds arguments to every `say` (split on whitespace), one row
//! per `;`-separated set, e.g. `--coarticulation none; --coarticulation dominance`; a
//! `--voice NAME` among them is given to `phonemes` too. The first run sets up the venv
//! (pip); the real clip's measures are kept while the clip and the script are unchanged.
//! Run with `cargo bench --bench lips`.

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

/// One table row's numbers; `None` prints as a dash.
#[derive(Default)]
struct Row {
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

    let modes = std::env::var("MIKETALK_LIPS_SAY_ARGS").unwrap_or_default();
    let mut rows = Vec::new();
    for extra in modes.split(';') {
        let extra: Vec<String> = extra.split_whitespace().map(String::from).collect();
        let name = if extra.is_empty() {
            "miketalk".to_string()
        } else {
            format!("miketalk {}", extra.join(" "))
        };
        let dir = out.join(slug(&extra));
        fs::create_dir_all(&dir).expect("creating the mode's folder");
        let reports: Vec<Value> = SENTENCES
            .iter()
            .enumerate()
            .map(|(i, text)| render_and_measure(&miketalk, &wrapper, &dir, i, text, &extra))
            .collect();
        rows.push((name, pooled(&reports)));
    }

    let clip = gstmiketalk::paths::franck_clip();
    if clip.is_file() {
        let report = real_clip(&wrapper, &clip, &out.join("franck.json"));
        rows.push(("real franck (whole)".into(), from_report(&report)));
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
    print_table(&rows);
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
    run(Command::new(miketalk)
        .arg("say")
        .arg(text)
        .arg("-o")
        .arg(&mp4)
        .args(extra));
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
        .arg("-o")
        .arg(&json));
    read_json(&json)
}

/// The real clip's measures with its most active quarter, reused while newer than the clip
/// and the script.
fn real_clip(wrapper: &Path, clip: &Path, json: &Path) -> Value {
    let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
    let script = wrapper.with_file_name("lip_metrics.py");
    let fresh = match (modified(json), modified(clip), modified(&script)) {
        (Some(j), Some(c), Some(s)) => j > c && j > s,
        _ => false,
    };
    if !fresh {
        eprintln!("lips: measuring {} (about a minute)", clip.display());
        run(Command::new(wrapper)
            .arg(clip)
            .arg("--most-active")
            .arg("0.25")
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

fn print_table(rows: &[(String, Row)]) {
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    let name_width = rows
        .iter()
        .map(|(n, _)| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(6);
    println!(
        "{:<name_width$}  {:>6}  {:>6}  {:>6}  {:>6}  {:>9}  {:>8}  {:>6}  {:>6}",
        "source", "jitter", "rough", "P50", "P90", "bilab<.03", "open med", "b/o", "frames"
    );
    for (name, r) in rows {
        let pad = name_width - name.chars().count();
        println!(
            "{name}{:pad$}  {:>6}  {:>6}  {:>6}  {:>6}  {:>9}  {:>8}  {:>6}  {:>6}",
            "",
            cell(r.jitter),
            cell(r.roughness),
            cell(r.p50),
            cell(r.p90),
            r.bilabial_closed
                .map_or("-".to_string(), |s| format!("{:.0} %", s * 100.0)),
            cell(r.open_median),
            cell(r.ratio),
            r.frames,
        );
    }
}
