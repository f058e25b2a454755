//! Blinks and head motion (issue 12): a 60-second `miketalk say` and 60 seconds of an idle
//! `miketalk serve`'s recording, measured by dlib's landmarks against the real FG-NET talker.
//!
//! Renders TEXT (about 60 s of speech) with the release binary's `say` and the default model
//! into target/life/say.mp4, records 60 s (1500 frames at 25 fps, and a second more) of the
//! same binary's `serve --pipeline record` with nothing to say into target/life/idle.mp4,
//! and runs scripts/life-metrics.sh on
//! both with the real clip's measures as the reference (~/.cache/miketalk/franck-life.json,
//! kept while the clip and the script are unchanged), and on the clip's own first minute, a
//! control that must pass. Prints one table: blinks a minute, their durations, head rotation
//! and translation speed beside the real talker's, frames jumping further than 1.2× the
//! real clip's largest jump, and each video's failures against issue 12's ranges (10–25
//! blinks a minute of 150–400 ms, head speed 0.5–1.5× the real one's) and issue 24's (the
//! head's pose SD, translation in IOD and rotation in degrees, and its RMS speed within
//! 0.6–1.5× the real talker's, `say` against his speaking frames and the idle stream
//! against his still ones, split by his lips' activity); exits 1 on any. A second table
//! gives those pose figures and their ratios.
//!
//! `MIKETALK_LIFE_SAY_ARGS` adds arguments to `say` (split on whitespace, e.g.
//! `--coarticulation none`); `MIKETALK_LIFE_SERVE_ARGS` adds arguments to the idle `serve`
//! (e.g. `--seed 3`). Run with `cargo bench --bench life`.

use std::fs;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

#[path = "common/release.rs"]
mod release;
use release::{read_json, release_binary, run, target_dir};

/// About 60 s of speech with kal_diphone: plain narrative, sentences of every length.
const TEXT: &str = "Every morning I walk down to the harbour before the town wakes up. \
The boats rock gently on the water, and the fishermen call to each other across the quay. \
Some of them have worked here for forty years. They know the weather better than any \
forecast, and they can tell a storm is coming from the colour of the sky at dawn. I buy a \
coffee from the small kiosk by the lighthouse, and I sit on the wall to watch the gulls. On \
a clear day you can see the islands far out to sea, blue and grey against the horizon. My \
grandmother was born on the largest of them. She used to tell me stories about the long \
winters there, when the ferry could not cross for weeks and the families shared whatever \
food they had. I think about her often when I sit here. Then the church bell rings eight, \
the shops open their shutters, and it is time to go to work. The walk back up the hill \
takes me ten minutes, and I am never late.";

/// The idle stream's length: 60 s at the default 25 fps.
const IDLE_FRAMES: u64 = 1500;
/// The bound on the idle recording (it runs in real time): generous, for a loaded machine.
const IDLE_DEADLINE: Duration = Duration::from_secs(180);

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let target = target_dir();
    let out = target.join("life");
    fs::create_dir_all(&out).expect("creating target/life");
    let miketalk = release_binary(root, &target);
    let wrapper = root.join("scripts/life-metrics.sh");

    let model = miketalk_core::model::default_path();
    let face = if model.file_name().and_then(|n| n.to_str()) == Some(miketalk_core::model::FRANCK) {
        "the real franck face"
    } else {
        // Measured on a 4-s `say` of the placeholder: 2.8 deg/s and a one-frame "blink".
        "the placeholder face (the real one is not built: scripts/setup.sh builds it); \
         dlib's landmarks fit a drawn face poorly, so its still head measures 2.8 deg/s \
         and its figures say little"
    };
    eprintln!("life: the default model, {face}: {}", model.display());

    let clip = miketalk_core::paths::franck_clip();
    if !clip.is_file() {
        eprintln!(
            "life: no real clip at {} (scripts/fetch-franck.sh fetches it): nothing to compare with",
            clip.display()
        );
        std::process::exit(1);
    }
    let reference = reference(&wrapper, &clip);

    let say_args: Vec<String> = std::env::var("MIKETALK_LIFE_SAY_ARGS")
        .unwrap_or_default()
        .split_whitespace()
        .map(String::from)
        .collect();
    let say = out.join("say.mp4");
    eprintln!("life: rendering 60 s with say {}", say_args.join(" "));
    run(Command::new(&miketalk)
        .arg("say")
        .arg(TEXT)
        .arg("-o")
        .arg(&say)
        .args(&say_args));

    let serve_args: Vec<String> = std::env::var("MIKETALK_LIFE_SERVE_ARGS")
        .unwrap_or_default()
        .split_whitespace()
        .map(String::from)
        .collect();
    let idle = out.join("idle.mp4");
    eprintln!("life: recording {IDLE_FRAMES} frames of an idle serve (real time)");
    if let Err(why) = record_idle(&miketalk, &idle, &serve_args) {
        eprintln!("life: the idle stream could not be recorded: {why}");
        std::process::exit(1);
    }

    let mut rows = vec![("real franck (reference)".to_string(), reference.clone())];
    // The control: the real talker's own first minute, tracked afresh, passes the checks;
    // if it does not, the measure is off, not the face.
    let fps = reference["fps"].as_f64().unwrap_or(25.0);
    let minute = out.join("franck-minute.json");
    let _ = fs::remove_file(&minute);
    let control = Command::new(&wrapper)
        .arg(&clip)
        .arg("--frames")
        .arg(format!("0:{}", (60.0 * fps).round() as u64))
        .arg("--reference")
        .arg(miketalk_core::paths::cache_dir().join("franck-life.json"))
        .arg("-o")
        .arg(&minute)
        .status()
        .unwrap_or_else(|e| panic!("running {}: {e}", wrapper.display()));
    let mut failed = false;
    if minute.is_file() {
        rows.push(("real franck, first minute".to_string(), read_json(&minute)));
    }
    if !control.success() {
        eprintln!("life: the real talker's own first minute fails the checks: the measure is off");
        failed = true;
    }
    for (name, video, activity) in [
        (format!("say {}", say_args.join(" ")), &say, "speaking"),
        (
            format!("idle serve {}", serve_args.join(" ")),
            &idle,
            "idle",
        ),
    ] {
        let json = video.with_extension("json");
        // Not last run's figures if this run cannot measure the video.
        let _ = fs::remove_file(&json);
        let status = Command::new(&wrapper)
            .arg(video)
            .arg("--activity")
            .arg(activity)
            .arg("--reference")
            .arg(miketalk_core::paths::cache_dir().join("franck-life.json"))
            .arg("-o")
            .arg(&json)
            .status()
            .unwrap_or_else(|e| panic!("running {}: {e}", wrapper.display()));
        // Exit 1 is a measured failure, listed on stderr; the JSON is written either way,
        // unless the video could not be measured at all (said on stderr too).
        failed |= !status.success();
        if json.is_file() {
            rows.push((name.trim().to_string(), read_json(&json)));
        } else {
            eprintln!("life: {} could not be measured", video.display());
        }
    }
    print_table(&rows);
    print_pose_table(&rows);
    if failed {
        std::process::exit(1);
    }
}

/// The real clip's measures, reused while newer than the clip and the script (the clip's
/// 4800 frames take about half a minute of dlib on two cores).
fn reference(wrapper: &Path, clip: &Path) -> Value {
    let cache = miketalk_core::paths::cache_dir();
    let json = cache.join("franck-life.json");
    let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
    let script = wrapper.with_file_name("life_metrics.py");
    let fresh = match (modified(&json), modified(clip), modified(&script)) {
        (Some(j), Some(c), Some(s)) => j > c && j > s,
        _ => false,
    };
    if !fresh {
        eprintln!("life: measuring {} (about half a minute)", clip.display());
        run(Command::new(wrapper)
            .arg(clip)
            .arg("--landmarks")
            .arg(cache.join("franck-landmarks.npz"))
            .arg("-o")
            .arg(&json));
    }
    read_json(&json)
}

/// Records at least IDLE_FRAMES frames of an idle `miketalk serve --pipeline record` into
/// `mp4`: the daemon is started with nothing to say, its status watched until that many
/// frames have gone into the pipeline (and a second more, for what is in flight), then it
/// is stopped with SIGTERM, which ends the recording as a complete file.
fn record_idle(miketalk: &Path, mp4: &Path, args: &[String]) -> Result<(), String> {
    let _ = fs::remove_file(mp4);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| format!("no free port: {e}"))?
        .port();
    let listen = format!("127.0.0.1:{port}");
    let mut daemon = Command::new(miketalk)
        .args(["serve", "--pipeline", "record", "--listen", &listen, "-o"])
        .arg(mp4)
        .args(args)
        .spawn()
        .map_err(|e| format!("starting {}: {e}", miketalk.display()))?;
    let deadline = Instant::now() + IDLE_DEADLINE;
    let frames = loop {
        if let Some(status) = daemon.try_wait().map_err(|e| e.to_string())? {
            return Err(format!("the daemon ended early: {status}"));
        }
        let frames = status_frames(&listen).unwrap_or(0);
        if frames >= IDLE_FRAMES + 25 || Instant::now() > deadline {
            break frames;
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    let stopped = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status()
        .map_err(|e| format!("kill: {e}"))?;
    let ended = daemon.wait().map_err(|e| e.to_string())?;
    if frames < IDLE_FRAMES + 25 {
        return Err(format!("{frames} frames within {IDLE_DEADLINE:?}"));
    }
    if !stopped.success() || !ended.success() {
        return Err(format!("the daemon did not stop cleanly: {ended}"));
    }
    Ok(())
}

/// The frames the daemon at `listen` has sent into its pipeline (`GET /v1/status`).
fn status_frames(listen: &str) -> Option<u64> {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(listen).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        stream,
        "GET /v1/status HTTP/1.1\r\nHost: {listen}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut reply = String::new();
    stream.read_to_string(&mut reply).ok()?;
    let body = reply.split("\r\n\r\n").nth(1)?;
    serde_json::from_str::<Value>(body).ok()?["frames"].as_u64()
}

/// The head's pose SDs and RMS speed, speaking and at rest, each beside the real talker's
/// same class (the clip split by the lips' activity; a render is one class throughout).
fn print_pose_table(rows: &[(String, Value)]) {
    let name_width = name_width(rows);
    let reference = &rows[0].1["head"];
    println!(
        "\n{:<name_width$}  {:>8}  {:>7}  {:>16}  {:>16}  {:>16}",
        "source", "class", "seconds", "transl SD IOD", "rot SD deg", "RMS speed IOD/s"
    );
    for (name, r) in rows {
        for class in ["speaking", "idle"] {
            let ours = &r["head"][class];
            if ours.is_null() {
                continue;
            }
            let cell = |key: &str| match (ours[key].as_f64(), reference[class][key].as_f64()) {
                (Some(o), Some(t)) if t > 0.0 => format!("{o:.3} ({:.2}×)", o / t),
                (Some(o), _) => format!("{o:.3}"),
                _ => "-".into(),
            };
            let pad = name_width - name.chars().count();
            println!(
                "{name}{:pad$}  {class:>8}  {:>7.1}  {:>16}  {:>16}  {:>16}",
                "",
                ours["seconds"].as_f64().unwrap_or(0.0),
                cell("translation_sd_iod"),
                cell("rotation_sd_deg"),
                cell("rms_velocity_iod_s"),
            );
        }
    }
}

/// The width of the tables' first column: the longest row name, at least 6.
fn name_width(rows: &[(String, Value)]) -> usize {
    rows.iter()
        .map(|(n, _)| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(6)
}

fn print_table(rows: &[(String, Value)]) {
    let name_width = name_width(rows);
    let reference = &rows[0].1;
    let ratio = |v: &Value, key: &str, digits: usize| -> String {
        let ours = v["head"][key].as_f64();
        let theirs = reference["head"][key].as_f64();
        match (ours, theirs) {
            (Some(o), Some(t)) if t > 0.0 => format!("{o:.digits$} ({:.2}×)", o / t),
            (Some(o), _) => format!("{o:.digits$}"),
            _ => "-".into(),
        }
    };
    println!(
        "{:<name_width$}  {:>7}  {:>9}  {:>33}  {:>14}  {:>15}  {:>9}  {:>5}",
        "source",
        "seconds",
        "blinks",
        "blink ms: med (range), in 150–400",
        "rot deg/s",
        "transl IOD/s",
        "jumps r/t",
        "fails"
    );
    for (name, r) in rows {
        let pad = name_width - name.chars().count();
        let blinks = &r["blinks"];
        let durations: Vec<f64> = blinks["duration_ms"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        let ms = match (
            blinks["duration_ms_median"].as_f64(),
            durations.iter().copied().reduce(f64::min),
            durations.iter().copied().reduce(f64::max),
            blinks["duration_in_range_share"].as_f64(),
        ) {
            (Some(m), Some(lo), Some(hi), Some(share)) => {
                format!("{m:.0} ({lo:.0}–{hi:.0}), {:.0} %", share * 100.0)
            }
            _ => "-".into(),
        };
        let jumps = match (
            r["jumps"]["angular_deg_s"]["beyond_reference"].as_u64(),
            r["jumps"]["translational_iod_s"]["beyond_reference"].as_u64(),
        ) {
            (Some(a), Some(t)) => format!("{a} / {t}"),
            _ => "-".into(),
        };
        let fails = r["failures"]
            .as_array()
            .map_or("-".to_string(), |f| f.len().to_string());
        println!(
            "{name}{:pad$}  {:>7.1}  {:>9}  {:>33}  {:>14}  {:>15}  {:>9}  {:>5}",
            "",
            r["seconds"].as_f64().unwrap_or(0.0),
            blinks["per_minute"]
                .as_f64()
                .map_or("-".to_string(), |b| format!("{b:.1}/min")),
            ms,
            ratio(r, "angular_deg_s", 3),
            ratio(r, "translational_iod_s", 4),
            jumps,
            fails,
        );
    }
}
