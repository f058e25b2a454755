//! Pipeline strings as a gst-launch user writes them: x264enc with its defaults (seconds of
//! lookahead), B-frames, small queues, a muxer — each runs to the end through `say`; and
//! SIGTERM ends a run whose sink never drains within a bound, leaving no file.

mod common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Waits up to `limit` for `child`; kills it and fails if it is still running.
fn finish_within(mut child: Child, limit: Duration, what: &str) -> Output {
    let deadline = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn say(text: &str, out: &Path, pipeline: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args([
            "say",
            text,
            "--model",
            common::small_model().1.to_str().unwrap(),
        ])
        .arg("-o")
        .arg(out)
        .args(["--pipeline-string", pipeline])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The duration gst-discoverer-1.0 reads of `file`, which must have video and audio.
fn duration_s(file: &Path) -> f64 {
    let o = Command::new("gst-discoverer-1.0")
        .arg(file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("video") && text.contains("audio"), "{text}");
    let d = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("Duration: "))
        .unwrap_or_else(|| panic!("no duration: {text}"));
    let parts: Vec<f64> = d.split(':').map(|p| p.parse().unwrap()).collect();
    parts[0] * 3600.0 + parts[1] * 60.0 + parts[2]
}

#[test]
fn x264_with_its_defaults_or_b_frames_and_lookahead_runs_to_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let text = "Mama made a pie for Bob. And a cake for Alice, which took a long time to bake.";
    for (name, encoder) in [
        ("defaults", "x264enc"),
        ("b-frames", "x264enc bframes=3 rc-lookahead=60"),
    ] {
        let out = dir.path().join(format!("{name}.mp4"));
        let pipeline = format!(
            "appsrc name=video ! queue ! videoconvert ! {encoder} ! h264parse ! mp4mux name=mux ! filesink location={{output}} \
             appsrc name=audio ! queue ! audioconvert ! avenc_aac ! mux."
        );
        let o = finish_within(say(text, &out, &pipeline), Duration::from_secs(120), name);
        common::ok(&o);
        // Festival says this in about five and a half seconds.
        let d = duration_s(&out);
        assert!(d > 4.0, "{name}: {d} s");
    }
}

#[test]
fn a_pipeline_string_may_name_miketalksrc_whose_settings_say_sets() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("named.mp4");
    // Its own text is replaced by say's; its model too.
    let pipeline = "miketalksrc name=face text=\"Something else entirely.\" face.video ! queue ! videoconvert ! x264enc ! h264parse ! mp4mux name=mux ! filesink location={output} \
                    face.audio ! queue ! audioconvert ! avenc_aac ! mux.";
    let text = "Mama made a pie for Bob. And a cake for Alice, which took a long time to bake.";
    let o = finish_within(say(text, &out, pipeline), Duration::from_secs(120), "named");
    common::ok(&o);
    let d = duration_s(&out);
    assert!(d > 4.0, "{d} s: say's text, not the element's");
}

#[test]
fn sigterm_ends_a_run_whose_sink_never_drains_and_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.wav");
    // The video sink waits an hour for each frame's time: nothing drains. The audio
    // reaches its file meanwhile, unbuffered, which shows the pipeline playing.
    let pipeline = "appsrc name=video ! queue ! fakesink sync=true ts-offset=3600000000000 \
                    appsrc name=audio ! queue ! wavenc ! filesink location={output} buffer-mode=unbuffered";
    let child = say("Mama made a pie for Bob.", &out, pipeline);
    // Playing and stuck: audio has reached the temporary file.
    let deadline = Instant::now() + Duration::from_secs(30);
    let written = || {
        std::fs::read_dir(dir.path()).unwrap().flatten().any(|e| {
            e.file_name().to_string_lossy().ends_with(".part")
                && e.metadata().is_ok_and(|m| m.len() > 4096)
        })
    };
    while !written() {
        assert!(Instant::now() < deadline, "the run never started writing");
        std::thread::sleep(Duration::from_millis(20));
    }
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let started = Instant::now();
    let o = finish_within(
        child,
        Duration::from_secs(30),
        "the stalled run after SIGTERM",
    );
    let took = started.elapsed();
    assert!(took < Duration::from_secs(10), "SIGTERM took {took:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("did not drain within 5 s"), "{err}");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
