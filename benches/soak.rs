//! A soak of `miketalk serve --pipeline rtsp` with the default face: a request a second and
//! ten RTSP clients joining and leaving every 30 s; the resident memory of the whole process
//! tree (the daemon and its Festival) after the first minute and at the end.
//!
//! `cargo bench --bench soak` runs 10 minutes; `MIKETALK_SOAK_SECONDS` sets another length.
//! Exits non-zero if the tree grew more than 5 % after its first minute.

#[path = "common/http.rs"]
mod http;
#[path = "common/proc.rs"]
mod proc;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// POSTs a sentence; the status code, if anything answered.
fn say(port: u16, text: &str, interrupt: bool) -> Option<u16> {
    let body = format!(r#"{{"text": "{text}", "interrupt": {interrupt}}}"#);
    http::request(port, "POST", "/v1/say", &body).map(|(code, _)| code)
}

fn rtsp_client(url: &str) -> Child {
    Command::new("gst-launch-1.0")
        .args(["-q", "rtspsrc", &format!("location={url}"), "latency=100"])
        .args(["!", "fakesink"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("gst-launch-1.0 (the Debian package gstreamer1.0-tools)")
}

fn main() {
    let seconds: u64 = std::env::var("MIKETALK_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600)
        .max(90);
    let (port, rtsp_port) = (http::free_port(), http::free_port());
    let rtsp = format!("127.0.0.1:{rtsp_port}");
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["serve", "--pipeline", "rtsp", "--rtsp-listen", &rtsp])
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("miketalk serve");
    let pid = daemon.id();
    let url = format!("rtsp://{rtsp}/miketalk");
    let deadline = Instant::now() + Duration::from_secs(60);
    while say(port, "Ready.", false).is_none() {
        assert!(Instant::now() < deadline, "the daemon did not come up");
        std::thread::sleep(Duration::from_millis(100));
    }
    let started = Instant::now();
    let mut clients: Vec<Child> = Vec::new();
    let (mut accepted, mut refused, mut after_minute) = (0u64, 0u64, None);
    for s in 0..seconds {
        let at = started + Duration::from_secs(s);
        if let Some(wait) = at.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        // Every other request cuts what is being said, so that the queue stays short.
        match say(port, &format!("This is request {s}."), s % 2 == 1) {
            Some(202) => accepted += 1,
            _ => refused += 1,
        }
        // Every 30 s ten clients join; 15 s later they are killed (no TEARDOWN).
        match s % 30 {
            0 => clients.extend((0..10).map(|_| rtsp_client(&url))),
            15 => {
                for mut c in clients.drain(..) {
                    let _ = c.kill();
                    let _ = c.wait();
                }
            }
            _ => {}
        }
        if s == 60 {
            after_minute = Some((proc::tree_rss_kib(pid), proc::rss_kib(pid)));
        }
    }
    for mut c in clients.drain(..) {
        let _ = c.kill();
        let _ = c.wait();
    }
    let end = (proc::tree_rss_kib(pid), proc::rss_kib(pid));
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let _ = daemon.wait();
    let minute = after_minute.unwrap_or(end);
    let growth = (end.0 as f64 / minute.0 as f64 - 1.0) * 100.0;
    let mb = |kib: u64| kib as f64 / 1024.0;
    println!("soak: {seconds} s, {accepted} requests accepted, {refused} refused");
    println!(
        "soak: process tree RSS {:.1} MB after the first minute, {:.1} MB at the end ({growth:+.2} %)",
        mb(minute.0),
        mb(end.0)
    );
    println!(
        "soak: of which miketalk {:.1} → {:.1} MB, Festival {:.1} → {:.1} MB",
        mb(minute.1),
        mb(end.1),
        mb(minute.0 - minute.1),
        mb(end.0 - end.1)
    );
    if growth > 5.0 {
        eprintln!("soak: the tree grew more than 5 %");
        std::process::exit(1);
    }
}
