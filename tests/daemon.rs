//! `miketalk serve`: the daemon as a child process driven over real HTTP on loopback, the
//! filter mode on standard input, and the live stream's continuity at a fakesink.

mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;

use common::served::{Served, frames_said, free_port, small_model};

const LONG: &str = "This is a long text. It has several sentences. Each one takes a while to say. \
                    The daemon keeps talking. Until it is told to stop.";

#[test]
fn the_http_api_speaks_reports_and_refuses_bad_input() {
    let served = Served::start(&[]);
    assert_eq!(served.json("GET", "/healthz", "").0, 200);
    let (code, body) = served.json("POST", "/v1/say", r#"{"text": "Hello from the network."}"#);
    assert_eq!(code, 202, "{body}");
    let id = body["id"].as_u64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while served.state() != "speaking" {
        assert!(Instant::now() < deadline, "never started speaking");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(
        served.json("GET", "/v1/status", "").1["current"].as_u64(),
        Some(id)
    );
    // Bad input: each gets its code and a message, and the stream plays on.
    let big = format!(r#"{{"text": "{}"}}"#, "a".repeat(70_000));
    let cases: Vec<(&str, &str, Vec<u8>, u16)> = vec![
        ("POST", "/v1/say", big.into_bytes(), 413),
        ("POST", "/v1/say", b"{not json".to_vec(), 400),
        ("POST", "/v1/say", b"{\"text\": \"caf\xe9\"}".to_vec(), 400),
        ("POST", "/v1/say", br#"{"text": "   "}"#.to_vec(), 400),
        (
            "POST",
            "/v1/say",
            br#"{"text": "hi", "voice": "nobody"}"#.to_vec(),
            400,
        ),
        ("POST", "/v1/say", br#"{"words": "hi"}"#.to_vec(), 400),
        ("GET", "/v1/say", Vec::new(), 405),
        ("GET", "/nowhere", Vec::new(), 404),
    ];
    for (method, path, body, expected) in cases {
        let (code, text) = served.request(method, path, &body).unwrap();
        assert_eq!(code, expected, "{method} {path}: {text}");
        let message: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(
            message["error"].as_str().is_some_and(|m| !m.is_empty()),
            "{text}"
        );
    }
    let frames_before = served.json("GET", "/v1/status", "").1["frames"]
        .as_u64()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    let frames_after = served.json("GET", "/v1/status", "").1["frames"]
        .as_u64()
        .unwrap();
    assert!(
        frames_after >= frames_before + 5,
        "the stream stalled: {frames_before} → {frames_after}"
    );
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("stopped after"), "{stderr}");
    // It says which face and voice it speaks with (the small placeholder here).
    assert!(
        stderr.contains("the face \"placeholder\" (120×96 at"),
        "{stderr}"
    );
}

#[test]
fn interrupting_rests_the_face_at_once_and_a_full_queue_refuses() {
    let served = Served::start(&["--queue", "1"]);
    assert_eq!(
        served
            .json("POST", "/v1/say", &format!(r#"{{"text": "{LONG}"}}"#))
            .0,
        202
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while served.state() != "speaking" {
        assert!(Instant::now() < deadline, "never started speaking");
        std::thread::sleep(Duration::from_millis(20));
    }
    // The worker holds the first text; one more waits; the next is refused.
    let codes: Vec<u16> = (0..3)
        .map(|_| {
            served
                .json("POST", "/v1/say", &format!(r#"{{"text": "{LONG}"}}"#))
                .0
        })
        .collect();
    assert!(codes.contains(&429), "{codes:?}");
    // (How fast the face rests is measured in stream time by the in-process test below;
    // here the API is checked with a bound wide enough for a loaded machine.)
    let asked = Instant::now();
    assert_eq!(served.json("POST", "/v1/interrupt", "").0, 200);
    while served.state() != "idle" {
        assert!(
            asked.elapsed() < Duration::from_secs(2),
            "still speaking after the interrupt"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn filter_mode_speaks_each_line_then_exits() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args([
            "serve",
            "--stdin",
            "--pipeline",
            "fakesink",
            "--model",
            small_model().to_str().unwrap(),
        ])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"First line.\n\nSecond line.\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let frames = frames_said(&stderr);
    // Two short sentences of about a second each, at 25 fps.
    assert!(frames >= 40, "{frames} frames: {stderr}");
}

#[test]
fn the_live_stream_has_no_gaps_and_rests_within_100_ms_of_an_interrupt() {
    use miketalk::pipeline::Pipeline;
    use miketalk_core::festival::{Festival, Settings};
    let model = Arc::new(miketalk_core::model::FaceModel::load(small_model()).unwrap());
    let festival = Festival::start(Settings::default()).unwrap();
    let fps: u32 = 25;
    // RGB, to compare with the model's rest image.
    let pipeline = Pipeline::new(
        "miketalksrc name=miketalk miketalk.video ! video/x-raw,format=RGB ! fakesink name=videosink sync=false signal-handoffs=true \
         miketalk.audio ! fakesink name=audiosink sync=false signal-handoffs=true",
    )
    .unwrap();
    let video = Arc::new(Mutex::new(Vec::new()));
    let audio = Arc::new(Mutex::new(Vec::new()));
    {
        let v = Arc::clone(&video);
        let rest = model.visemes[model.silence()].image.as_raw().clone();
        pipeline
            .element("videosink")
            .unwrap()
            .connect("handoff", false, move |args| {
                let b = args[1].get::<gst::Buffer>().unwrap();
                let at_rest = b.map_readable().unwrap().as_slice() == rest.as_slice();
                v.lock().unwrap().push((b.pts().unwrap(), at_rest));
                None
            });
        let a = Arc::clone(&audio);
        pipeline
            .element("audiosink")
            .unwrap()
            .connect("handoff", false, move |args| {
                let b = args[1].get::<gst::Buffer>().unwrap();
                a.lock().unwrap().push((b.offset(), b.size() as u64 / 2));
                None
            });
    }
    // Still eyes and head: the rest frames are then the rest image itself.
    let settings = miketalk::daemon::Settings {
        life: miketalk_core::life::Life::STILL,
        ..Default::default()
    };
    let daemon = miketalk::daemon::Daemon::start(Box::new(festival), model, pipeline, settings);
    std::thread::sleep(Duration::from_millis(300));
    daemon.control.say(LONG, false).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    // The producer has made this many frames when the interrupt arrives.
    let status = daemon.control.snapshot();
    let cut_at = status.frames;
    assert!(
        status.speaking.is_some(),
        "still speaking before the interrupt"
    );
    daemon.control.interrupt();
    std::thread::sleep(Duration::from_millis(800));
    daemon.stop().unwrap();
    let video = video.lock().unwrap();
    assert!(video.len() > 50, "{} frames", video.len());
    let speaking = video.iter().filter(|(_, rest)| !rest).count();
    assert!(
        speaking > 10,
        "the face spoke: {speaking} frames not at rest"
    );
    // 100 ms at 25 fps is 3 frames, after the frame in progress.
    let rested = cut_at as usize + 1 + 3;
    for (k, (_, rest)) in video.iter().enumerate().skip(rested) {
        assert!(
            rest,
            "frame {k} is not at rest; the interrupt came at frame {cut_at}"
        );
    }
    for (k, (pts, _)) in video.iter().enumerate() {
        let expected = gst::ClockTime::SECOND
            .mul_div_floor(k as u64, u64::from(fps))
            .unwrap();
        assert_eq!(*pts, expected, "frame {k}");
    }
    let audio = audio.lock().unwrap();
    let mut next = 0;
    for (offset, samples) in audio.iter() {
        assert_eq!(*offset, next, "audio continues where it left off");
        next += samples;
    }
}

/// Sends `signal` (a name kill(1) takes) to process `pid`.
fn kill(pid: u32, signal: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .unwrap();
    assert!(ok.success(), "kill -{signal} {pid}");
}

/// The Festival process the daemon `parent` started, if one runs.
fn festival_child(parent: u32) -> Option<u32> {
    let out = Command::new("pgrep")
        .args(["-P", &parent.to_string(), "festival"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()?
        .trim()
        .parse()
        .ok()
}

/// The Festival process the daemon `parent` started.
fn festival_of(parent: u32) -> u32 {
    festival_child(parent).expect("a festival child")
}

/// The scheduling niceness in a /proc `stat` file (a process's, or a thread's).
fn nice_in(stat: &std::path::Path) -> i32 {
    let stat = std::fs::read_to_string(stat).unwrap();
    // After the command's closing parenthesis the state is field 3 and the nice field 19.
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap()
        .split_whitespace()
        .collect();
    fields[16].parse().unwrap()
}

/// The scheduling niceness of process `pid`.
fn nice_of(pid: u32) -> i32 {
    nice_in(std::path::Path::new(&format!("/proc/{pid}/stat")))
}

/// The speech worker synthesizes ahead of the frames, which have deadlines: Festival
/// runs ten nice steps below the daemon, and so does the one started after it dies, and
/// so does the daemon's speaker thread.
#[track_caller]
fn assert_festival_yields(daemon: u32, festival: u32) {
    let want = (nice_of(daemon) + 10).min(19);
    assert_eq!(nice_of(festival), want, "Festival's niceness");
    let tasks = std::fs::read_dir(format!("/proc/{daemon}/task")).unwrap();
    let speaker = tasks
        .filter_map(|t| t.ok())
        .find(|t| {
            std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == "speaker")
        })
        .expect("the daemon's speaker thread");
    assert_eq!(
        nice_in(&speaker.path().join("stat")),
        want,
        "the speaker thread's niceness"
    );
}

#[test]
fn festival_killed_mid_utterance_fails_that_one_and_the_stream_goes_on() {
    let served = Served::start(&[]);
    let festival = festival_of(served.child.id());
    assert_festival_yields(served.child.id(), festival);
    // Stopped, Festival takes the request and never answers; killed, it never will.
    kill(festival, "STOP");
    assert_eq!(
        served
            .json("POST", "/v1/say", r#"{"text": "This one is lost."}"#)
            .0,
        202
    );
    std::thread::sleep(Duration::from_millis(300));
    kill(festival, "KILL");
    let deadline = Instant::now() + Duration::from_secs(10);
    while served.json("GET", "/v1/status", "").1["failed"].as_u64() != Some(1) {
        assert!(
            Instant::now() < deadline,
            "the lost utterance was not reported failed"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        served
            .json("POST", "/v1/say", r#"{"text": "But this one is said."}"#)
            .0,
        202
    );
    let deadline = Instant::now() + Duration::from_secs(15);
    while served.json("GET", "/v1/status", "").1["spoken"].as_u64() != Some(1) {
        assert!(
            Instant::now() < deadline,
            "nothing was spoken after Festival's restart"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_festival_yields(served.child.id(), festival_of(served.child.id()));
    let metrics = served.request("GET", "/metrics", b"").unwrap().1;
    assert!(
        metrics.contains("miketalk_festival_restarts_total 1"),
        "{metrics}"
    );
    assert!(
        metrics.contains("miketalk_utterances_failed_total 1"),
        "{metrics}"
    );
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn a_token_guards_everything_but_healthz() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("miketalk.toml");
    std::fs::write(&config, "token = \"open-sesame\"\n").unwrap();
    let served = Served::start(&["--config", config.to_str().unwrap()]);
    assert_eq!(served.json("GET", "/v1/status", "").0, 401);
    assert_eq!(served.json("POST", "/v1/say", r#"{"text": "hi"}"#).0, 401);
    let mut stream = TcpStream::connect(("127.0.0.1", served.port)).unwrap();
    let body = r#"{"text": "Let me in."}"#;
    write!(
        stream,
        "POST /v1/say HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nAuthorization: Bearer open-sesame\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    assert!(response.starts_with("HTTP/1.1 202"), "{response}");
    // SIGHUP reloads the config: the old token stops working, the new one works.
    std::fs::write(&config, "token = \"new-one\"\n").unwrap();
    served.signal("HUP");
    let with = |token: &str| {
        let mut stream = TcpStream::connect(("127.0.0.1", served.port)).unwrap();
        write!(stream, "GET /v1/status HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nAuthorization: Bearer {token}\r\n\r\n").unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        response.split_whitespace().nth(1).unwrap().to_owned()
    };
    let deadline = Instant::now() + Duration::from_secs(5);
    while with("new-one") != "200" {
        assert!(Instant::now() < deadline, "the new token never worked");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(with("open-sesame"), "401");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("reloaded"), "{stderr}");
}

#[test]
fn a_recording_survives_sigkill_and_sigterm_finalizes_it() {
    let dir = tempfile::tempdir().unwrap();
    for signal in ["-KILL", "-TERM"] {
        let out = dir.path().join(format!("record{signal}.mp4"));
        let served = Served::start(&["--pipeline", "record", "-o", out.to_str().unwrap()]);
        assert_eq!(
            served
                .json(
                    "POST",
                    "/v1/say",
                    r#"{"text": "Recording this for later."}"#
                )
                .0,
            202
        );
        std::thread::sleep(Duration::from_millis(3500));
        served.signal(&signal[1..]);
        let (status, _) = served.wait_exit(Duration::from_secs(30));
        assert_eq!(status.success(), signal == "-TERM", "{signal}: {status:?}");
        // Either way the file plays: at least the fragments written before the end.
        let frames = miketalk_core::video::Frames::open(&out).unwrap().count();
        assert!(frames >= 25, "{signal}: {frames} frames playable");
    }
}

/// Resident memory of a process, in KiB.
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// A soak bounded for CI: a request a second for a minute (`MIKETALK_SOAK_SECONDS` for a
/// longer run), no late frames, no gaps, and flat memory.
#[test]
fn soak_a_request_a_second_with_flat_memory() {
    let seconds: u64 = std::env::var("MIKETALK_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let served = Served::start(&[]);
    let pid = served.child.id();
    let started = Instant::now();
    let mut baseline = None;
    for i in 0..seconds {
        let text =
            format!(r#"{{"text": "Request number {i} of the soak test.", "interrupt": true}}"#);
        assert_eq!(served.json("POST", "/v1/say", &text).0, 202);
        if i == 10.min(seconds / 2) {
            // Warmed up: every path has run and every buffer is allocated.
            baseline = Some(rss_kib(pid));
        }
        let next = started + Duration::from_secs(i + 1);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let end = rss_kib(pid);
    let baseline = baseline.unwrap();
    let metrics = served.request("GET", "/metrics", b"").unwrap().1;
    let value = |name: &str| -> u64 {
        metrics
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .unwrap()
            .parse()
            .unwrap()
    };
    let (frames, late) = (
        value("miketalk_frames_total "),
        value("miketalk_late_frames_total "),
    );
    let elapsed = started.elapsed().as_secs_f64();
    eprintln!(
        "soak: {seconds} requests, {frames} frames in {elapsed:.1} s, {late} late, RSS {baseline} → {end} KiB"
    );
    // A frame or two may miss its moment on a machine loaded by other work (seen with a
    // load of 5 on 2 cores); a stream that cannot keep up misses far more. Unloaded, and
    // in `cargo bench --bench serve_latency`, none is late.
    assert!(late * 200 <= frames, "{late} of {frames} frames late");
    // Every request's latency is in the histogram, each in one bucket below +Inf's total.
    let (timed, all) = (
        value("miketalk_latency_seconds_count "),
        value("miketalk_latency_seconds_bucket{le=\"+Inf\"} "),
    );
    assert!(timed >= seconds / 2 && all == timed, "{metrics}");
    // No gaps: the stream kept up with the clock (25 fps) within a second.
    assert!(
        frames as f64 >= (elapsed - 1.5) * 25.0,
        "{frames} frames in {elapsed:.1} s"
    );
    assert!(
        end as f64 <= baseline as f64 * 1.05,
        "RSS grew from {baseline} to {end} KiB"
    );
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn rtsp_clients_receive_the_live_face() {
    gst::init().unwrap();
    let rtsp_port = free_port();
    let listen = format!("127.0.0.1:{rtsp_port}");
    let served = Served::start(&["--pipeline", "rtsp", "--rtsp-listen", &listen]);
    assert_eq!(
        served
            .json(
                "POST",
                "/v1/say",
                r#"{"text": "Hello to every RTSP client."}"#
            )
            .0,
        202
    );
    let receiver = gst::parse::launch(&format!(
        "rtspsrc location=rtsp://{listen}/miketalk latency=100 name=s \
         s. ! queue ! rtph264depay ! h264parse ! avdec_h264 ! fakesink name=v signal-handoffs=true sync=false \
         s. ! queue ! rtpopusdepay ! opusdec ! fakesink name=a signal-handoffs=true sync=false"
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let counts = Arc::new(Mutex::new((0u64, 0u64)));
    for (name, audio) in [("v", false), ("a", true)] {
        let c = Arc::clone(&counts);
        receiver
            .by_name(name)
            .unwrap()
            .connect("handoff", false, move |_| {
                let mut c = c.lock().unwrap();
                if audio {
                    c.1 += 1
                } else {
                    c.0 += 1
                }
                None
            });
    }
    receiver.set_state(gst::State::Playing).unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while counts.lock().unwrap().0 < 25 || counts.lock().unwrap().1 < 10 {
        assert!(
            Instant::now() < deadline,
            "decoded {:?} (video, audio) buffers",
            *counts.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    receiver.set_state(gst::State::Null).unwrap();
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("rtsp://{listen}/miketalk")),
        "{stderr}"
    );
}

#[test]
fn on_stop_finish_says_what_was_taken_before_exiting() {
    let served = Served::start(&["--on-stop", "finish"]);
    assert_eq!(
        served
            .json(
                "POST",
                "/v1/say",
                r#"{"text": "Finish this sentence before you go."}"#
            )
            .0,
        202
    );
    std::thread::sleep(Duration::from_millis(300));
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
    let frames = frames_said(&stderr);
    // The sentence lasts about two seconds: it was said to its end, not cut at 0.3 s.
    assert!(frames >= 50, "{frames} frames: {stderr}");
}

#[test]
fn rtp_from_the_daemon_reaches_a_receiver_on_loopback() {
    let port = common::free_udp_port();
    let (receiver, decoded) = common::rtp_receiver(port);
    let dir = tempfile::tempdir().unwrap();
    let sdp = dir.path().join("live.sdp");
    let served = Served::start(&[
        "--pipeline",
        "rtp",
        "--port",
        &port.to_string(),
        "--sdp",
        sdp.to_str().unwrap(),
    ]);
    assert_eq!(
        served
            .json("POST", "/v1/say", r#"{"text": "Live over RTP."}"#)
            .0,
        202
    );
    let deadline = Instant::now() + Duration::from_secs(15);
    while *decoded.lock().unwrap() < 25 {
        assert!(
            Instant::now() < deadline,
            "decoded {} frames",
            *decoded.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    receiver.set_state(gst::State::Null).unwrap();
    assert!(
        std::fs::read_to_string(&sdp)
            .unwrap()
            .contains(&format!("m=video {port} RTP/AVP 96"))
    );
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

/// A text of many sentences: the speaker is still synthesizing it while the first play.
fn many_sentences() -> String {
    // More than the speaker hands the stream ahead (four sentences and the one playing).
    (1..=8)
        .map(|i| format!("Sentence {i} is here."))
        .collect::<Vec<_>>()
        .join(" ")
}

fn config_with(text: &str) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("miketalk.toml");
    std::fs::write(&path, text).unwrap();
    let path = path.to_str().unwrap().to_owned();
    (dir, path)
}

#[test]
fn festival_frozen_partway_through_a_text_fails_it_and_the_face_rests() {
    let served = Served::start(&["--on-stop", "finish"]);
    let text = serde_json::json!({ "text": many_sentences() }).to_string();
    assert_eq!(served.json("POST", "/v1/say", &text).0, 202);
    served.wait_for_status("the first sentence plays", Duration::from_secs(20), |s| {
        s["state"] == "speaking"
    });
    // Some sentences are on their way to the stream, the rest are still to synthesize.
    let festival = festival_of(served.child.id());
    kill(festival, "STOP");
    // After Festival's timeout (15 s) the text fails, or, if the hang met the garbage
    // collection between two sentences, Festival is restarted and the rest is said.
    // Either way it ends, and the face rests.
    let status = served.wait_for_status("the text ends", Duration::from_secs(90), |s| {
        s["failed"].as_u64().unwrap_or(0) + s["spoken"].as_u64().unwrap_or(0) == 1
    });
    assert_eq!(status["state"], "idle", "{status}");
    let metrics = served.request("GET", "/metrics", b"").unwrap().1;
    assert!(metrics.contains("miketalk_speaking 0"), "{metrics}");
    // --on-stop finish has nothing left to finish.
    served.signal("TERM");
    let (status, stderr) = served.wait_exit(Duration::from_secs(15));
    assert!(status.success(), "{stderr}");
}

#[test]
fn filter_mode_exits_when_festival_hangs_partway_through_a_line() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["serve", "--stdin", "--pipeline", "fakesink", "--model"])
        .arg(small_model())
        .stdin(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    writeln!(stdin, "{}", many_sentences()).unwrap();
    drop(stdin);
    // Once Festival has written its first sentence's audio (~40 KB), freeze it: whatever
    // it is asked next hangs, a sentence or more into the text.
    let deadline = Instant::now() + Duration::from_secs(20);
    let festival = loop {
        let pid = festival_child(child.id());
        let wrote = pid.and_then(|p| std::fs::read_to_string(format!("/proc/{p}/io")).ok());
        let wchar = wrote.as_deref().and_then(|io| {
            io.lines()
                .find_map(|l| l.strip_prefix("wchar: "))
                .and_then(|v| v.trim().parse::<u64>().ok())
        });
        if let (Some(pid), Some(w)) = (pid, wchar)
            && w > 48_000
        {
            break pid;
        }
        assert!(Instant::now() < deadline, "Festival never wrote audio");
        std::thread::sleep(Duration::from_millis(10));
    };
    kill(festival, "STOP");
    // Festival's timeout (15 s), then what was synthesized plays out.
    let deadline = Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("serve --stdin did not exit after Festival hung partway");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
}

#[test]
fn the_config_file_is_read_whichever_way_it_is_given() {
    let (_dir, config) = config_with("token = \"sesame\"\n");
    let equals = format!("--config={config}");
    for served in [
        Served::start(&[&equals]),
        Served::start_with(&["-v"], &["--config", &config]),
    ] {
        let (code, body) = served.json("POST", "/v1/say", r#"{"text": "hi"}"#);
        assert_eq!(code, 401, "{body}");
    }
}

#[test]
fn a_token_that_is_not_a_non_empty_string_is_refused_at_start() {
    for (text, expected) in [
        ("token = 12345\n", "invalid type: integer"),
        ("token = \"\"\n", "the token is empty"),
        ("token = \"two words\"\n", "without spaces"),
        ("fps = 0\n", "fps = 0 is outside 1..=120"),
        ("colour = \"blue\"\n", "unknown field `colour`"),
        ("head_motion = 1.5\n", "head_motion = 1.5 is outside 0..1"),
        ("blinks = \"maybe\"\n", "unknown variant `maybe`"),
        // Checked as it is read, by the command line's own parsers, with the line.
        ("\nqueue = 0\n", "line 2: queue = 0 is outside 1..=10000"),
        (
            "cors_origin = [\"https://ok.example\", \"ftp://x\"]\n",
            "line 1: cors_origin = \"ftp://x\": an origin is http://HOST[:PORT]",
        ),
        (
            "lead_ms = \"soon\"\n",
            "lead_ms = \"soon\": soon is not a whole number",
        ),
    ] {
        let (_dir, config) = config_with(text);
        let out = Command::new(env!("CARGO_BIN_EXE_miketalk"))
            .args(["serve", "--pipeline", "fakesink", "--config", &config])
            .stdin(Stdio::null())
            .output()
            .unwrap();
        common::fails_with(&out, expected);
    }
}

#[test]
fn a_reload_with_a_bad_token_keeps_the_old_one() {
    let (_dir, config) = config_with("token = \"good-one\"\n");
    let served = Served::start(&["--config", &config]);
    let with = |token: &str| {
        let mut stream = TcpStream::connect(("127.0.0.1", served.port)).unwrap();
        write!(stream, "GET /v1/status HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nAuthorization: Bearer {token}\r\n\r\n").unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        response.split_whitespace().nth(1).unwrap().to_owned()
    };
    assert_eq!(with("good-one"), "200");
    for (n, bad) in ["token = 12345\n", "token = \"\"\n"].iter().enumerate() {
        std::fs::write(&config, bad).unwrap();
        served.signal("HUP");
        // Each refused reload says so; wait for the n-th.
        let deadline = Instant::now() + Duration::from_secs(10);
        while served.log().matches("keeping the running settings").count() <= n {
            assert!(Instant::now() < deadline, "no reload: {}", served.log());
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(served.json("GET", "/v1/status", "").0, 401, "after {bad:?}");
        assert_eq!(with("good-one"), "200", "after {bad:?}");
    }
}

/// An RTSP client in a process of its own: gst-launch-1.0 decoding the stream, killed
/// (SIGKILL, no TEARDOWN) once it has received a buffer.
fn rtsp_client_killed_after_a_buffer(url: &str) {
    let mut client = Command::new("gst-launch-1.0")
        .args([
            "-v",
            "rtspsrc",
            &format!("location={url}"),
            "latency=100",
            "!",
        ])
        .args(["fakesink", "silent=false"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = client.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut seen = String::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = out.read(&mut buf) {
            if n == 0 {
                break;
            }
            seen.push_str(&String::from_utf8_lossy(&buf[..n]));
            if seen.contains("chain") {
                let _ = tx.send(());
                break;
            }
        }
    });
    let got = rx.recv_timeout(Duration::from_secs(20)).is_ok();
    let _ = client.kill();
    let _ = client.wait();
    assert!(got, "the RTSP client received nothing");
}

#[test]
fn rtsp_clients_that_come_and_go_leave_no_memory_behind() {
    let rtsp_port = free_port();
    let listen = format!("127.0.0.1:{rtsp_port}");
    let served = Served::start(&["--pipeline", "rtsp", "--rtsp-listen", &listen]);
    let url = format!("rtsp://{listen}/miketalk");
    let round = || {
        let clients: Vec<_> = (0..4)
            .map(|_| {
                let url = url.clone();
                std::thread::spawn(move || rtsp_client_killed_after_a_buffer(&url))
            })
            .collect();
        for c in clients {
            c.join().unwrap();
        }
    };
    // Two rounds to warm up (the media, the server's thread pool), then six more.
    round();
    round();
    let warm = rss_kib(served.child.id());
    for _ in 0..6 {
        round();
    }
    let end = rss_kib(served.child.id());
    assert!(
        end < warm + 1536,
        "resident memory grew from {warm} to {end} KiB over six rounds of four clients"
    );
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

/// `miketalk serve` into `pipeline` with `$NOTIFY_SOCKET` bound here: its exit status and
/// the notifications it sent (up to the exit, or `limit`).
fn notifications(
    pipeline: &str,
    limit: Duration,
) -> (Option<std::process::ExitStatus>, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("notify");
    let listener = std::os::unix::net::UnixDatagram::bind(&socket).unwrap();
    listener
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["serve", "--listen", &format!("127.0.0.1:{}", free_port())])
        .args(["--pipeline-string", pipeline, "--model"])
        .arg(small_model())
        .env("NOTIFY_SOCKET", &socket)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + limit;
    let mut states = Vec::new();
    let mut buf = [0u8; 256];
    let status = loop {
        if let Ok(n) = listener.recv(&mut buf) {
            // One state a line, each ended by a newline (as sd-notify sends them).
            let state = String::from_utf8_lossy(&buf[..n]).trim_end().to_owned();
            let ready = state == "READY=1";
            states.push(state);
            if ready {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
        }
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
    };
    (status, states)
}

#[test]
fn ready_is_sent_once_the_pipeline_takes_media_and_never_if_it_fails() {
    let (_, states) = notifications(
        "appsrc name=video ! fakesink appsrc name=audio ! fakesink",
        Duration::from_secs(30),
    );
    assert_eq!(states, ["READY=1"]);
    // A sink that can't open its file: the pipeline never plays, so the daemon is not ready.
    let (status, states) = notifications(
        "appsrc name=video ! fakesink appsrc name=audio ! filesink location=/nonexistent/folder/a.raw",
        Duration::from_secs(30),
    );
    assert!(states.is_empty(), "{states:?}");
    assert!(status.is_some_and(|s| !s.success()), "{status:?}");
}
