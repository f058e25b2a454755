//! Many live streams on one host: N `miketalk serve --pipeline record` daemons with the
//! default face (coarticulation, blinks, head motion), all told to speak the same 30-second
//! text at once, for N = 8, 16 and 24. For each N: the frames the daemons sent and how many
//! were late (a frame or more after its time, `miketalk_late_frames_total`), the CPU the
//! process trees (each daemon and its Festival) took while they spoke, as a share of the
//! machine, and the largest memory of a tree (resident, daemon and Festival) and their
//! mean. `MIKETALK_STREAMS` gives other counts (`8,16`); `MIKETALK_STREAMS_ARGS` adds
//! arguments to every daemon. Run with `cargo bench --bench streams`.

#[path = "common/http.rs"]
mod http;
#[path = "common/proc.rs"]
mod proc;
#[allow(dead_code)]
#[path = "common/release.rs"]
mod release;
#[path = "common/say_text.rs"]
mod say_text;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// About thirty seconds of the shared text.
fn text() -> String {
    let words: Vec<&str> = say_text::TEXT.split_whitespace().collect();
    words[..words.len() * 30 / 68].join(" ")
}

/// CPU seconds of `pid` and its descendants so far.
fn cpu_seconds(pid: u32) -> f64 {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    proc::tree(pid)
        .iter()
        .map(|&p| {
            let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default();
            // After the command's closing parenthesis, utime and stime are the 12th and 13th.
            let fields: Vec<&str> = stat
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect();
            let ticks = |i: usize| {
                fields
                    .get(i)
                    .and_then(|v| v.parse::<f64>().ok())
                    .unwrap_or(0.0)
            };
            (ticks(11) + ticks(12)) / hz
        })
        .sum()
}

struct Daemon {
    child: Child,
    port: u16,
}

impl Daemon {
    fn start(binary: &std::path::Path, output: &std::path::Path, extra: &[String]) -> Daemon {
        let port = http::free_port();
        let child = Command::new(binary)
            .args(["serve", "--pipeline", "record", "--output"])
            .arg(output)
            .arg("--listen")
            .arg(format!("127.0.0.1:{port}"))
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("miketalk serve");
        Daemon { child, port }
    }

    fn status(&self) -> Option<serde_json::Value> {
        let (code, body) = http::request(self.port, "GET", "/v1/status", "")?;
        (code == 200).then(|| serde_json::from_str(&body).ok())?
    }

    fn late_frames(&self) -> u64 {
        http::request(self.port, "GET", "/metrics", "")
            .and_then(|(_, body)| {
                body.lines()
                    .find_map(|l| l.strip_prefix("miketalk_late_frames_total "))
                    .and_then(|v| v.trim().parse().ok())
            })
            .unwrap_or(0)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        // SAFETY: kill has no memory preconditions; the pid is our child's.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let _ = self.child.wait();
    }
}

/// Waits until `ready` holds for every daemon, up to `limit`.
fn wait_all(
    daemons: &[Daemon],
    limit: Duration,
    what: &str,
    ready: impl Fn(&serde_json::Value) -> bool,
) {
    let deadline = Instant::now() + limit;
    while !daemons
        .iter()
        .all(|d| d.status().is_some_and(|s| ready(&s)))
    {
        assert!(
            Instant::now() < deadline,
            "the daemons did not {what} within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let binary = release::release_binary(root, &release::target_dir());
    let counts: Vec<usize> = std::env::var("MIKETALK_STREAMS")
        .unwrap_or_else(|_| "8,16,24".into())
        .split(',')
        .filter_map(|n| n.trim().parse().ok())
        .collect();
    let extra: Vec<String> = std::env::var("MIKETALK_STREAMS_ARGS")
        .unwrap_or_default()
        .split_whitespace()
        .map(str::to_owned)
        .collect();
    let body = serde_json::json!({ "text": text() }).to_string();
    // SAFETY: sysconf has no preconditions.
    let cores = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as f64;
    for n in counts {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let daemons: Vec<Daemon> = (0..n)
            .map(|i| Daemon::start(&binary, &dir.path().join(format!("{i}.mp4")), &extra))
            .collect();
        wait_all(&daemons, Duration::from_secs(120), "come up", |s| {
            s["frames"].as_u64().unwrap_or(0) > 25
        });
        let late_before: Vec<u64> = daemons.iter().map(Daemon::late_frames).collect();
        let frames_before: Vec<u64> = daemons
            .iter()
            .map(|d| d.status().map_or(0, |s| s["frames"].as_u64().unwrap_or(0)))
            .collect();
        let cpu_before: Vec<f64> = daemons.iter().map(|d| cpu_seconds(d.child.id())).collect();
        let t0 = Instant::now();
        for d in &daemons {
            let said = http::request(d.port, "POST", "/v1/say", &body);
            assert_eq!(said.map(|(c, _)| c), Some(202), "a daemon refused the text");
        }
        // While they speak: the largest tree of each.
        let mut peak = vec![0u64; n];
        let deadline = t0 + Duration::from_secs(90);
        loop {
            for (p, d) in peak.iter_mut().zip(&daemons) {
                *p = (*p).max(proc::tree_rss_kib(d.child.id()));
            }
            let idle = daemons.iter().all(|d| {
                d.status()
                    .is_some_and(|s| s["state"] == "idle" && s["spoken"].as_u64().unwrap_or(0) >= 1)
            });
            if idle || Instant::now() > deadline {
                assert!(idle, "the daemons were still speaking after 90 s");
                break;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        let wall = t0.elapsed().as_secs_f64();
        let cpu: f64 = daemons
            .iter()
            .zip(&cpu_before)
            .map(|(d, before)| cpu_seconds(d.child.id()) - before)
            .sum();
        let frames: u64 = daemons
            .iter()
            .zip(&frames_before)
            .map(|(d, before)| d.status().map_or(0, |s| s["frames"].as_u64().unwrap_or(0)) - before)
            .sum();
        let late: u64 = daemons
            .iter()
            .zip(&late_before)
            .map(|(d, before)| d.late_frames() - before)
            .sum();
        let largest = *peak.iter().max().unwrap_or(&0) as f64 / 1024.0;
        let mean = peak.iter().sum::<u64>() as f64 / 1024.0 / n as f64;
        println!(
            "streams: {n:2} daemons speaking {wall:.1} s: {late} of {frames} frames late ({:.2} %); \
             CPU {:.0} % of the machine; memory per tree: largest {largest:.1} MB, mean {mean:.1} MB",
            100.0 * late as f64 / frames.max(1) as f64,
            100.0 * cpu / wall / cores,
        );
    }
}
