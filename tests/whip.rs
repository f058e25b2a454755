//! WHIP: `serve --pipeline whip` pushing the live stream into gst-plugins-rs's `whipserversrc`
//! in this process, the bearer token on the wire, and what the daemon says when pushing fails.

mod common;

use std::io::{Read, Write};
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;

use common::netns::loopback_only;
use common::served::{Served, free_port};

/// Mean square of a buffer of S16 samples over which speech counts as sound, not silence
/// or the faint hiss of a lossy codec: -40 dBFS.
const SPEECH_ENERGY: f64 = 1e-4;

/// How long the stream may decode nothing before the test calls it stalled.
const STALL: Duration = Duration::from_secs(2);

/// What the receiver decodes, as it comes.
enum Decoded {
    /// A video frame and its size.
    Frame(u32, u32),
    /// An audio buffer's mean square, full scale 1.
    Audio(f64),
}

/// A WHIP endpoint at `http://127.0.0.1:PORT/whip/endpoint`: `whipserversrc`, its ICE on
/// loopback only and no STUN server, decoding into appsinks that report on a channel.
struct Receiver {
    pipeline: gst::Pipeline,
    port: u16,
    decoded: mpsc::Receiver<Decoded>,
}

impl Receiver {
    fn start() -> Receiver {
        gst::init().unwrap();
        gstrswebrtc::plugin_register_static().unwrap();
        let port = free_port();
        let pipeline = gst::Pipeline::new();
        let src = gst::ElementFactory::make("whipserversrc")
            .build()
            .expect("whipserversrc (gst-plugin-webrtc, whip feature)");
        // Its default STUN server is Google's: none, here or in the Link header it answers.
        src.set_property("stun-server", None::<String>);
        let signaller = src
            .dynamic_cast_ref::<gst::ChildProxy>()
            .unwrap()
            .child_by_name("signaller")
            .unwrap();
        signaller.set_property("host-addr", format!("http://127.0.0.1:{port}"));
        signaller.set_property("stun-server", None::<String>);
        // libnice leaves loopback out of what it gathers unless told: tell the agent of
        // each session's webrtcbin before the offer reaches it (webrtcbin-ready comes first).
        signaller.connect("webrtcbin-ready", false, |args| {
            let webrtcbin = args[2].get::<gst::Element>().unwrap();
            let agent = webrtcbin.property::<gst::Object>("ice-agent");
            assert!(agent.emit_by_name::<bool>("add-local-ip-address", &[&"127.0.0.1"]));
            None
        });
        pipeline.add(&src).unwrap();

        let (tx, decoded) = mpsc::channel();
        let bin = pipeline.downgrade();
        src.connect_pad_added(move |_, pad| {
            let Some(pipeline) = bin.upgrade() else {
                return;
            };
            let video = pad.name().starts_with("video");
            let (convert, caps) = if video {
                ("videoconvert", gst::Caps::builder("video/x-raw").build())
            } else {
                (
                    "audioconvert",
                    gst::Caps::builder("audio/x-raw")
                        .field("format", "S16LE")
                        .field("layout", "interleaved")
                        .build(),
                )
            };
            let convert = gst::ElementFactory::make(convert).build().unwrap();
            let sink = gst_app::AppSink::builder().caps(&caps).sync(false).build();
            let tx = tx.clone();
            sink.set_callbacks(
                gst_app::AppSinkCallbacks::builder()
                    .new_sample(move |sink| {
                        let sample = sink.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                        let report = if video {
                            let s = sample.caps().unwrap().structure(0).unwrap();
                            Decoded::Frame(
                                s.get::<i32>("width").unwrap() as u32,
                                s.get::<i32>("height").unwrap() as u32,
                            )
                        } else {
                            let map = sample.buffer().unwrap().map_readable().unwrap();
                            let samples: Vec<f64> = map
                                .chunks_exact(2)
                                .map(|b| f64::from(i16::from_le_bytes([b[0], b[1]])) / 32768.0)
                                .collect();
                            let n = samples.len().max(1) as f64;
                            Decoded::Audio(samples.iter().map(|s| s * s).sum::<f64>() / n)
                        };
                        // The test may be done listening: that is no error of the stream's.
                        let _ = tx.send(report);
                        Ok(gst::FlowSuccess::Ok)
                    })
                    .build(),
            );
            pipeline.add_many([&convert, sink.upcast_ref()]).unwrap();
            convert.link(&sink).unwrap();
            convert.sync_state_with_parent().unwrap();
            sink.sync_state_with_parent().unwrap();
            pad.link(&convert.static_pad("sink").unwrap()).unwrap();
        });
        pipeline.set_state(gst::State::Playing).unwrap();
        let receiver = Receiver {
            pipeline,
            port,
            decoded,
        };
        receiver.wait_listening();
        receiver
    }

    /// The endpoint the daemon pushes to.
    fn url(&self) -> String {
        format!("http://127.0.0.1:{}/whip/endpoint", self.port)
    }

    /// Waits until the signaller's HTTP server takes connections (it starts on a runtime
    /// of its own once the element plays), for up to 10 s.
    fn wait_listening(&self) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < deadline, "whipserversrc never listened");
            self.check_bus();
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Fails the test on an error from the receiving pipeline.
    fn check_bus(&self) {
        let bus = self.pipeline.bus().unwrap();
        while let Some(message) = bus.pop_filtered(&[gst::MessageType::Error]) {
            if let gst::MessageView::Error(e) = message.view() {
                panic!("the WHIP receiver failed: {} ({:?})", e.error(), e.debug());
            }
        }
    }

    /// The next thing decoded, within `limit`.
    fn next(&self, limit: Duration, what: &str) -> Decoded {
        self.check_bus();
        self.decoded
            .recv_timeout(limit)
            .unwrap_or_else(|e| panic!("{what}: nothing decoded within {limit:?} ({e})"))
    }

    /// Everything decoded over `span`: the frames (all at `size`, else the test fails),
    /// the audio buffers and the largest mean square among them.
    fn watch(&self, span: Duration, size: (u32, u32)) -> (u64, u64, f64) {
        let end = Instant::now() + span;
        let (mut frames, mut buffers, mut loudest) = (0, 0, 0.0f64);
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            // Nothing at all for 2 s is a stall (a loaded machine may pause the daemon for
            // a moment, not for that long); less than that left, the span's end.
            let wait = left.min(STALL);
            self.check_bus();
            let decoded = match self.decoded.recv_timeout(wait) {
                Ok(decoded) => decoded,
                Err(_) if wait < STALL => break,
                Err(e) => panic!("the stream stalled: nothing decoded for {STALL:?} ({e})"),
            };
            match decoded {
                Decoded::Frame(w, h) => {
                    assert_eq!((w, h), size, "a frame not at the model's size");
                    frames += 1;
                }
                Decoded::Audio(energy) => {
                    buffers += 1;
                    loudest = loudest.max(energy);
                }
            }
        }
        (frames, buffers, loudest)
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

/// The daemon's CPU time so far (user and system), from /proc/PID/stat, in seconds.
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name.
    let ticks: u64 = fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap();
    let per_second = String::from_utf8(
        Command::new("getconf")
            .arg("CLK_TCK")
            .output()
            .unwrap()
            .stdout,
    )
    .unwrap();
    ticks as f64 / per_second.trim().parse::<f64>().unwrap()
}

#[test]
fn the_daemon_pushes_the_face_and_its_voice_to_a_whip_endpoint() {
    if !loopback_only("the_daemon_pushes_the_face_and_its_voice_to_a_whip_endpoint") {
        return;
    }
    let (model, _) = common::small_model();
    let size = (model.width, model.height);
    let receiver = Receiver::start();
    let started = Instant::now();
    let url = receiver.url();
    let daemon = Served::start_pipeline("whip", &["--whip-url", &url]);

    // The first frame: ICE on loopback, DTLS, the first key frame decoded.
    loop {
        match receiver.next(Duration::from_secs(30), "the first frame") {
            Decoded::Frame(w, h) => {
                assert_eq!((w, h), size, "the first frame is not at the model's size");
                break;
            }
            Decoded::Audio(_) => {}
        }
    }
    eprintln!(
        "daemon start to the first decoded frame: {} ms",
        started.elapsed().as_millis()
    );

    // At rest: frames keep coming, and so does audio (silence, or next to it).
    let (frames, buffers, idle) = receiver.watch(Duration::from_secs(2), size);
    eprintln!("at rest over 2 s: {frames} frames, {buffers} audio buffers, loudest {idle:.2e}");
    assert!(frames >= 30, "{frames} frames in 2 s at rest");
    assert!(buffers >= 20, "{buffers} audio buffers in 2 s at rest");

    // A sentence: sound, while the frames go on.
    let (code, body) = daemon.json(
        "POST",
        "/v1/say",
        r#"{"text": "Mama made a pie for Bob, and we are all very happy about it."}"#,
    );
    assert_eq!(code, 202, "{body}");
    let (frames, buffers, loudest) = receiver.watch(Duration::from_secs(3), size);
    eprintln!(
        "speaking, over 3 s: {frames} frames, {buffers} audio buffers, loudest {loudest:.2e}"
    );
    assert!(frames >= 45, "{frames} frames in 3 s while speaking");
    assert!(
        buffers >= 30,
        "{buffers} audio buffers in 3 s while speaking"
    );
    assert!(
        loudest > SPEECH_ENERGY && loudest > 10.0 * idle,
        "the audio stayed silent while the face spoke: loudest {loudest:.2e}, at rest {idle:.2e}"
    );

    // The daemon's CPU while pushing (as a share of one core), at rest and speaking, over
    // a span the environment may lengthen (MIKETALK_WHIP_CPU_SECS) for a steadier figure.
    let span: u64 = std::env::var("MIKETALK_WHIP_CPU_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let pid = daemon.child.id();
    // The first sentence said: rest, then a text long enough to fill the span.
    daemon.wait_for_status("the sentence said", Duration::from_secs(30), |s| {
        s["state"] != "speaking"
    });
    for speaking in [false, true] {
        if speaking {
            let long = "Mama made a pie for Bob. ".repeat(span as usize);
            let (code, body) = daemon.json("POST", "/v1/say", &format!(r#"{{"text": "{long}"}}"#));
            assert_eq!(code, 202, "{body}");
        }
        let (cpu0, t0) = (cpu_seconds(pid), Instant::now());
        let (frames, _, _) = receiver.watch(Duration::from_secs(span), size);
        let cpu = (cpu_seconds(pid) - cpu0) / t0.elapsed().as_secs_f64();
        eprintln!(
            "daemon CPU while pushing, {}, over {span} s: {:.1} % of one core ({frames} frames, state {})",
            if speaking { "speaking" } else { "at rest" },
            100.0 * cpu,
            daemon.state()
        );
        assert!(frames >= 15 * span, "{frames} frames in {span} s");
    }

    // The endpoint goes away without a word (WHIP has none for it): once ICE gives up on
    // it, the daemon ends, non-zero, for systemd to start it again and push anew.
    drop(receiver);
    let t0 = Instant::now();
    let (status, log) = daemon.wait_exit(Duration::from_secs(120));
    eprintln!(
        "the endpoint gone, the daemon exited after {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(!log.contains("panicked"), "{log}");
    // Its last word names the endpoint: the session ended, or (should ICE's failure
    // come as an error rather than the stream's end) what failed with it.
    let last = log.trim_end().lines().last().unwrap_or_default();
    eprintln!("the daemon said: {last}");
    assert!(
        last.contains(&url) && (last.contains("ended") || last.contains("WHIP endpoint")),
        "the end is not told: {log}"
    );
}

/// Runs `miketalk ARGS` until it exits by itself, for up to `limit`; its status and stderr.
fn run_to_exit(args: &[&str], limit: Duration) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        let _ = tx.send(text);
    });
    let t0 = Instant::now();
    // stderr closes when the process exits (or hands it to a child: none does).
    match rx.recv_timeout(limit) {
        Ok(text) => {
            let status = child.wait().unwrap();
            eprintln!("{status} after {:.2} s", t0.elapsed().as_secs_f64());
            (status, text)
        }
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("miketalk {args:?} did not exit within {limit:?}");
        }
    }
}

/// `serve --pipeline whip` with the small model on a free port, and `extra`.
fn serve_whip(extra: &[&str]) -> Vec<String> {
    let model = common::served::small_model().to_str().unwrap().to_owned();
    let listen = format!("127.0.0.1:{}", free_port());
    let mut args: Vec<String> = [
        "serve",
        "--listen",
        &listen,
        "--pipeline",
        "whip",
        "--model",
        &model,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// The one line of stderr that says what went wrong (the daemon's other lines are its
/// greeting and its closing count).
fn complaint(stderr: &str) -> String {
    stderr
        .lines()
        .filter(|l| {
            !l.contains("the face") && !l.contains("listening on") && !l.contains("stopped after")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_bearer_token_reaches_the_endpoint_and_a_refusal_stops_the_daemon() {
    if !loopback_only("the_bearer_token_reaches_the_endpoint_and_a_refusal_stops_the_daemon") {
        return;
    }
    // A plain HTTP endpoint that refuses: what the real client sends is what is tested.
    let (port, heads) = plain_endpoint(|_| {
        b"HTTP/1.1 401 Unauthorized\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    });
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("miketalk.toml");
    std::fs::write(&config, "whip_token = \"w1p-s3cret\"\n").unwrap();
    let url = format!("http://127.0.0.1:{port}/whip/endpoint");
    let args = serve_whip(&["--whip-url", &url, "--config", config.to_str().unwrap()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, stderr) = run_to_exit(&args, Duration::from_secs(60));

    let head = heads
        .recv_timeout(Duration::from_secs(1))
        .expect("the daemon never reached the endpoint");
    let lines: Vec<&str> = head.lines().collect();
    assert_eq!(lines[0], "POST /whip/endpoint HTTP/1.1", "{head}");
    assert!(
        lines
            .iter()
            .any(|l| l.to_ascii_lowercase().starts_with("authorization:")
                && l.split_once(':').unwrap().1.trim() == "Bearer w1p-s3cret"),
        "no bearer token in the request: {head}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.eq_ignore_ascii_case("content-type: application/sdp")),
        "{head}"
    );

    // The refusal: a non-zero exit, for systemd to restart it, and one sentence that says so.
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let said = complaint(&stderr);
    assert_eq!(said.lines().count(), 1, "not one line: {stderr}");
    assert!(
        said.contains(&url) && said.contains("refused") && said.contains("401"),
        "the refusal is not told: {stderr}"
    );
}

#[test]
fn an_endpoint_that_does_not_answer_stops_the_daemon_with_one_sentence() {
    if !loopback_only("an_endpoint_that_does_not_answer_stops_the_daemon_with_one_sentence") {
        return;
    }
    // A port no one listens on: the connection is refused.
    let url = format!("http://127.0.0.1:{}/whip/endpoint", free_port());
    let args = serve_whip(&["--whip-url", &url]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, stderr) = run_to_exit(&args, Duration::from_secs(60));
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let said = complaint(&stderr);
    assert_eq!(said.lines().count(), 1, "not one line: {stderr}");
    assert!(
        said.contains(&url) && said.contains("did not answer"),
        "the silence is not told: {stderr}"
    );
    eprintln!("the daemon said: {said}");
}

#[test]
fn the_whip_pipeline_wants_an_http_url() {
    let model = common::served::small_model().to_str().unwrap();
    // None at all: describe's one sentence, before anything starts.
    let (status, stderr) = run_to_exit(
        &[
            "serve",
            "--pipeline",
            "whip",
            "--model",
            model,
            "--listen",
            "127.0.0.1:0",
        ],
        Duration::from_secs(30),
    );
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--whip-url"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    // Not http(s): clap refuses the value.
    for url in ["ftp://127.0.0.1/whip", "127.0.0.1:8080/whip", ""] {
        let (status, stderr) = run_to_exit(
            &[
                "serve",
                "--pipeline",
                "whip",
                "--model",
                model,
                "--whip-url",
                url,
            ],
            Duration::from_secs(30),
        );
        assert_eq!(status.code(), Some(2), "{url}: {stderr}");
        assert!(stderr.contains("http:// or https://"), "{url}: {stderr}");
        assert!(!stderr.contains("panicked"), "{url}: {stderr}");
    }
}

#[test]
fn an_endpoint_that_takes_the_offer_and_never_answers_stops_the_daemon() {
    if !loopback_only("an_endpoint_that_takes_the_offer_and_never_answers_stops_the_daemon") {
        return;
    }
    // It accepts the connection and reads the request, then says nothing, ever.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for stream in listener.incoming().flatten() {
            held.push(stream);
        }
    });
    let url = format!("http://127.0.0.1:{port}/whip/endpoint");
    let args = serve_whip(&["--whip-url", &url]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let t0 = Instant::now();
    let (status, stderr) = run_to_exit(&args, Duration::from_secs(60));
    eprintln!("exited after {:.1} s", t0.elapsed().as_secs_f64());
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let said = complaint(&stderr);
    eprintln!("the daemon said: {said}");
    assert_eq!(said.lines().count(), 1, "not one line: {stderr}");
    assert!(
        said.contains(&url) && said.contains("did not answer"),
        "the silence is not told: {stderr}"
    );
}

/// Reads one HTTP request from `stream`: its head, and its body by its Content-Length.
fn read_request(stream: &mut std::net::TcpStream) -> String {
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") && stream.read(&mut byte).unwrap_or(0) == 1 {
        head.push(byte[0]);
    }
    let head = String::from_utf8_lossy(&head).into_owned();
    let length: usize = head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse().ok())?
        })
        .unwrap_or(0);
    let mut body = vec![0u8; length];
    let _ = stream.read_exact(&mut body);
    head
}

/// A plain HTTP endpoint on loopback that answers each request with `reply` of its head:
/// its port, and the heads it got, in order. What the real client sends is what is tested.
fn plain_endpoint(reply: fn(&str) -> &'static [u8]) -> (u16, mpsc::Receiver<String>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let (tx, heads) = mpsc::channel();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { return };
            stream
                .set_read_timeout(Some(Duration::from_secs(10)))
                .unwrap();
            let head = read_request(&mut stream);
            let _ = stream.write_all(reply(&head));
            let _ = tx.send(head);
        }
    });
    (port, heads)
}

#[test]
fn an_endpoint_whose_answer_is_unusable_gets_its_resource_deleted() {
    if !loopback_only("an_endpoint_whose_answer_is_unusable_gets_its_resource_deleted") {
        return;
    }
    // It creates the session's resource, then answers with an SDP that has no media: the
    // daemon must say so, and delete the resource it was given (with its token).
    let (port, heads) = plain_endpoint(|head| {
        if head.starts_with("POST") {
            b"HTTP/1.1 201 Created\r\nLocation: /whip/resource/7\r\nContent-Type: application/sdp\r\n\
              Content-Length: 34\r\nConnection: close\r\n\r\nv=0\r\no=- 1 1 IN IP4 0.0.0.0\r\ns=-\r\n"
        } else {
            b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
        }
    });
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("miketalk.toml");
    std::fs::write(&config, "whip_token = \"w1p-s3cret\"\n").unwrap();
    let url = format!("http://127.0.0.1:{port}/whip/endpoint");
    let args = serve_whip(&["--whip-url", &url, "--config", config.to_str().unwrap()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, stderr) = run_to_exit(&args, Duration::from_secs(60));

    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let said = complaint(&stderr);
    eprintln!("the daemon said: {said}");
    assert_eq!(said.lines().count(), 1, "not one line: {stderr}");
    assert!(
        said.contains(&url) && said.contains("can't be used"),
        "the unusable answer is not told: {stderr}"
    );
    let post = heads
        .recv_timeout(Duration::from_secs(1))
        .expect("no offer");
    assert!(post.starts_with("POST /whip/endpoint "), "{post}");
    let delete = heads
        .recv_timeout(Duration::from_secs(5))
        .expect("the resource was not deleted");
    let lines: Vec<&str> = delete.lines().collect();
    assert_eq!(lines[0], "DELETE /whip/resource/7 HTTP/1.1", "{delete}");
    assert!(
        lines
            .iter()
            .any(|l| l.to_ascii_lowercase().starts_with("authorization:")
                && l.split_once(':').unwrap().1.trim() == "Bearer w1p-s3cret"),
        "no bearer token on the DELETE: {delete}"
    );
}

#[test]
fn say_pushes_its_sentence_to_a_whip_endpoint_at_the_pace_it_is_spoken() {
    if !loopback_only("say_pushes_its_sentence_to_a_whip_endpoint_at_the_pace_it_is_spoken") {
        return;
    }
    // `say` is not live: the sink must hand its frames on at their time, not as fast as
    // they are drawn, or the endpoint gets the sentence in a burst (or, before the
    // session connects, nothing).
    let (model, _) = common::small_model();
    let size = (model.width, model.height);
    let receiver = Receiver::start();
    let url = receiver.url();
    let model_path = common::served::small_model().to_str().unwrap().to_owned();
    let said = std::thread::spawn(move || {
        run_to_exit(
            &[
                "say",
                "The quick brown fox jumps over the lazy dog, and then it runs away.",
                "--pipeline",
                "whip",
                "--whip-url",
                &url,
                "--model",
                &model_path,
            ],
            Duration::from_secs(60),
        )
    });
    let mut arrivals = Vec::new();
    while !said.is_finished() {
        receiver.check_bus();
        if let Ok(Decoded::Frame(w, h)) = receiver.decoded.recv_timeout(Duration::from_millis(200))
        {
            assert_eq!((w, h), size, "a frame not at the model's size");
            arrivals.push(Instant::now());
        }
    }
    let (status, stderr) = said.join().unwrap();
    assert!(status.success(), "{stderr}");
    let frames = arrivals.len();
    assert!(frames >= 50, "{frames} frames decoded: {stderr}");
    // What was sent while the session connected comes at once (a second or more of it on a
    // loaded machine); the second half of the sentence must come at its pace (unpaced, the
    // whole sentence takes a few tenths of a second).
    let paced = &arrivals[frames / 2..];
    let span = paced[paced.len() - 1]
        .duration_since(paced[0])
        .as_secs_f64();
    let spoken = (paced.len() - 1) as f64 / 25.0;
    eprintln!("{frames} frames decoded; the second half's {spoken:.2} s of face over {span:.2} s");
    assert!(
        span >= 0.7 * spoken,
        "the second half's {spoken:.2} s of face came in {span:.2} s: not at their pace"
    );
}
