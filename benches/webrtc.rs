//! WebRTC as a browser sees it: `miketalk serve --pipeline whep` with the default face,
//! watched by headless Chromium over WHEP, in a network namespace that has only loopback.
//!
//! - Glass-to-glass latency over 20 requests: from the POST of a sentence to the first
//!   decoded frame whose mouth has moved, as requestVideoFrameCallback reports it (the face
//!   still but for its mouth, so that the page can tell).
//! - CPU of the daemon (Festival included) per stream and per viewer, while the face speaks:
//!   with 0, 1, 5 and 20 viewers.
//! - Memory of the whole process tree with 1, 5 and 20 viewers.
//!
//! `cargo bench --bench webrtc` (as root: `unshare --net`); `MIKETALK_WEBRTC_ARGS` adds
//! options to the daemon's (`--lead-ms 300`, say).

#[allow(dead_code)]
#[path = "../tests/common/browser.rs"]
mod browser;
#[path = "common/http.rs"]
mod http;
#[allow(dead_code)]
#[path = "../tests/common/netns.rs"]
mod netns;
#[path = "common/proc.rs"]
mod proc;
#[allow(dead_code)]
#[path = "common/release.rs"]
mod release;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use browser::{Browser, HELPERS, JOIN};
use serde_json::Value;

const SENTENCE: &str = "The quick brown fox jumps over the lazy sleeping dog.";
const LONG: &str = "This is a long text that keeps the face talking while it is measured. \
                    It has several sentences, and each one takes a while to say. \
                    The daemon encodes one stream, and every viewer gets that stream. \
                    So a viewer costs the sending, not the drawing or the encoding.";

struct Daemon {
    child: Child,
    port: u16,
}

impl Daemon {
    fn start(binary: &Path, extra: &[&str]) -> Daemon {
        let port = http::free_port();
        let child = Command::new(binary)
            .args(["serve", "--pipeline", "whep", "--listen"])
            .arg(format!("127.0.0.1:{port}"))
            .args(extra)
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("miketalk serve");
        let daemon = Daemon { child, port };
        let deadline = Instant::now() + Duration::from_secs(60);
        while daemon.status().is_none() {
            assert!(Instant::now() < deadline, "the daemon did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
        daemon
    }

    fn request(&self, method: &str, path: &str, body: &str) -> Option<String> {
        http::request(self.port, method, path, body).map(|(_, body)| body)
    }

    fn status(&self) -> Option<Value> {
        serde_json::from_str(&self.request("GET", "/v1/status", "")?).ok()
    }

    fn wait_until(&self, what: &str, done: impl Fn(&Value) -> bool) {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let status = self.status().unwrap_or(Value::Null);
            if done(&status) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: the status stayed {status}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn say(&self, text: &str) {
        let body = serde_json::json!({ "text": text }).to_string();
        self.request("POST", "/v1/say", &body).expect("an answer");
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs this bench again in a new network namespace with only loopback up.
fn in_namespace() {
    let exe = std::env::current_exe().expect("the bench's path");
    let status = netns::unshare(&exe).status().expect("unshare (util-linux)");
    assert!(
        status.success(),
        "the bench failed in its namespace (as root?)"
    );
}

/// The CPU time of `pid` and its descendants so far, in seconds.
fn cpu_seconds(pid: u32) -> f64 {
    proc::tree(pid)
        .iter()
        .map(|&p| {
            let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default();
            // The fields after the command's closing parenthesis; utime and stime are 14, 15.
            let after = stat.rsplit(')').next().unwrap_or("");
            let fields: Vec<&str> = after.split_whitespace().collect();
            let ticks: u64 = fields.get(11).and_then(|v| v.parse().ok()).unwrap_or(0)
                + fields.get(12).and_then(|v| v.parse().ok()).unwrap_or(0);
            ticks as f64 / 100.0
        })
        .sum()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() {
    if std::env::var_os(netns::INSIDE).is_none() {
        return in_namespace();
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let binary = release::release_binary(root, &release::target_dir());
    // The default face: franck once set up, else the placeholder.
    let franck = miketalk_core::paths::data_dir().join("models/franck.mtm");
    let model_args: Vec<String> = if franck.is_file() {
        vec!["--model".into(), franck.display().to_string()]
    } else {
        Vec::new()
    };
    let extra = std::env::var("MIKETALK_WEBRTC_ARGS").unwrap_or_default();
    let mut model_args: Vec<&str> = model_args.iter().map(String::as_str).collect();
    model_args.extend(extra.split_whitespace());

    // Latency, with a still face, so that only the mouth changes.
    let mut still = model_args.clone();
    still.extend(["--blinks", "off", "--head-motion", "0"]);
    let daemon = Daemon::start(&binary, &still);
    let browser = Browser::start();
    let mut tab = browser.open(&format!("http://127.0.0.1:{}/", daemon.port));
    tab.eval(HELPERS);
    assert_eq!(
        tab.eval("until(() => miketalk.frames > 50, 60000)"),
        true,
        "the page did not play"
    );
    let mut seen = Vec::new();
    for _ in 0..20 {
        let spoken = tab.eval(&format!("speak({SENTENCE:?}, 5000)"));
        let ms = spoken["ms"].as_f64().expect("the mouth moved");
        seen.push(ms);
        daemon.wait_until("the sentence to end", |s| s["state"] == "idle");
        tab.eval("until(() => false, 300)");
    }
    seen.sort_by(f64::total_cmp);
    println!(
        "webrtc: request to a moving mouth decoded: median {:.0} ms, 95th percentile {:.0} ms (20 requests)",
        percentile(&seen, 0.5),
        percentile(&seen, 0.95)
    );
    let metrics = daemon.request("GET", "/metrics", "").unwrap_or_default();
    let late = metrics
        .lines()
        .find_map(|l| l.strip_prefix("miketalk_late_frames_total "))
        .unwrap_or("?");
    println!("webrtc: late frames over the 20 requests: {late}");
    drop(tab);
    drop(browser);
    drop(daemon);

    // CPU and memory with the default face, talking throughout.
    let daemon = Daemon::start(&binary, &model_args);
    let pid = daemon.child.id();
    let browser = Browser::start();
    // A page of the daemon's origin that is not the player: its viewers are the bench's.
    let mut tab = browser.open(&format!("http://127.0.0.1:{}/healthz", daemon.port));
    tab.eval(HELPERS);
    tab.eval(JOIN);
    let mut viewers = 0;
    let mut base = None;
    for n in [0, 1, 5, 20] {
        while viewers < n {
            assert_eq!(tab.eval("join(true)"), 201, "viewer {viewers} did not join");
            viewers += 1;
        }
        daemon.wait_until("the viewers", |s| s["viewers"] == n);
        daemon.say(LONG);
        daemon.wait_until("speaking", |s| s["state"] == "speaking");
        tab.eval("until(() => false, 2000)");
        let (c0, t0) = (cpu_seconds(pid), Instant::now());
        tab.eval("until(() => false, 10000)");
        let cpu = (cpu_seconds(pid) - c0) / t0.elapsed().as_secs_f64() * 100.0;
        let rss = proc::tree_rss_kib(pid) as f64 / 1024.0;
        let per_viewer = match (base, n) {
            (Some(b), n) if n > 0 => format!(", {:.1} % per viewer", (cpu - b) / f64::from(n)),
            _ => String::new(),
        };
        if n == 0 {
            base = Some(cpu);
        }
        println!(
            "webrtc: {n:2} viewers: CPU {cpu:.1} % of one core{per_viewer}; process tree {rss:.1} MB"
        );
        daemon.request("POST", "/v1/interrupt", "");
        daemon.wait_until("idle", |s| s["state"] == "idle");
    }
}
