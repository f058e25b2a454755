//! MP4s that play everywhere: what GStreamer's discoverer reads of the files `say` writes
//! (8-bit 4:2:0 High or Main H.264, the index before the media), and a real browser,
//! headless Chromium, playing one from a server on loopback.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// Writes "Mama made a pie for Bob." with the small model through `template`.
fn write_mp4(template: &str, dir: &Path) -> std::path::PathBuf {
    let out = dir.join(format!("{template}.mp4"));
    let model = common::small_model().1.to_str().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["say", "Mama made a pie for Bob.", "--model", model])
        .args(["--pipeline", template, "-o"])
        .arg(&out)
        .env("MIKETALK_DATA", dir)
        .output()
        .unwrap();
    common::ok(&o);
    out
}

/// The types of the top-level boxes of an ISO BMFF file, in order.
fn top_level_boxes(file: &Path) -> Vec<String> {
    let bytes = std::fs::read(file).unwrap();
    let mut boxes = Vec::new();
    let mut at = 0usize;
    while at + 8 <= bytes.len() {
        let size = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as u64;
        let kind = String::from_utf8_lossy(&bytes[at + 4..at + 8]).into_owned();
        let size = match size {
            0 => (bytes.len() - at) as u64,
            1 => u64::from_be_bytes(bytes[at + 8..at + 16].try_into().unwrap()),
            s => s,
        };
        assert!(size >= 8, "box {kind} of size {size} at {at}");
        boxes.push(kind);
        at += size as usize;
    }
    boxes
}

#[test]
fn mp4_files_and_recordings_are_8_bit_4_2_0_high_with_the_index_first() {
    let dir = tempfile::tempdir().unwrap();
    for template in ["mp4", "record"] {
        let file = write_mp4(template, dir.path());
        let o = Command::new("gst-discoverer-1.0")
            .arg("-v")
            .arg(&file)
            .output()
            .expect("gst-discoverer-1.0 (scripts/setup.sh installs it)");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{text}");
        let video = text
            .lines()
            .find(|l| l.contains("video/x-h264"))
            .unwrap_or_else(|| panic!("{template}: no H.264 video in {text}"));
        for expected in [
            "chroma-format=(string)4:2:0",
            "bit-depth-luma=(uint)8",
            "bit-depth-chroma=(uint)8",
        ] {
            assert!(video.contains(expected), "{template}: {video}");
        }
        assert!(
            video.contains("profile=(string)high,") || video.contains("profile=(string)main,"),
            "{template}: not High or Main: {video}"
        );
        let boxes = top_level_boxes(&file);
        let position = |kind: &str| boxes.iter().position(|b| b == kind);
        let moov = position("moov").unwrap_or_else(|| panic!("{template}: {boxes:?}"));
        let media = position("mdat").or(position("moof")).unwrap();
        assert!(
            moov < media,
            "{template}: the index comes after the media: {boxes:?}"
        );
    }
}

/// The page: the video, muted so that it may play by itself, and a report of what the
/// browser did with it POSTed back to the server.
const PAGE: &str = r#"<!doctype html>
<video id="v" src="/face.mp4" muted autoplay playsinline></video>
<script>
const v = document.getElementById("v");
const seen = { error: null, readyState4: false, advanced: 0 };
const report = () => fetch("/result", { method: "POST", body: JSON.stringify(
  Object.assign(seen, { videoWidth: v.videoWidth, readyState: v.readyState })) });
v.addEventListener("error", () => { seen.error = v.error ? v.error.code : "error"; report(); });
v.addEventListener("canplaythrough", () => { seen.readyState4 = v.readyState === 4; });
v.addEventListener("playing", () => {
  const t0 = v.currentTime;
  setTimeout(() => { seen.advanced = v.currentTime - t0; report(); }, 800);
});
setTimeout(report, 20000);
</script>"#;

/// Serves the page and `video` until a report arrives, which goes to `results`.
fn serve(listener: TcpListener, video: Vec<u8>, results: mpsc::Sender<serde_json::Value>) {
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let (video, results) = (video.clone(), results.clone());
        std::thread::spawn(move || answer(stream, &video, &results));
    }
}

fn answer(mut stream: TcpStream, video: &[u8], results: &mpsc::Sender<serde_json::Value>) {
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut line = String::new();
    if reader.read_line(&mut line).is_err() {
        return;
    }
    let path = line.split_whitespace().nth(1).unwrap_or("").to_owned();
    let (mut length, mut range) = (0usize, None);
    loop {
        let mut header = String::new();
        if reader.read_line(&mut header).unwrap_or(0) == 0 || header == "\r\n" {
            break;
        }
        let lower = header.to_ascii_lowercase();
        if let Some(v) = lower.strip_prefix("content-length:") {
            length = v.trim().parse().unwrap_or(0);
        }
        if let Some(v) = lower.strip_prefix("range: bytes=") {
            let (a, b) = v.trim().split_once('-').unwrap_or(("0", ""));
            let start: usize = a.parse().unwrap_or(0).min(video.len());
            let end: usize = b
                .parse()
                .map_or(video.len() - 1, |e: usize| e.min(video.len() - 1));
            range = Some((start, end.max(start)));
        }
    }
    let respond = |stream: &mut TcpStream, head: &str, body: &[u8]| {
        let _ = write!(
            stream,
            "{head}Content-Length: {}\r\nConnection: close\r\n\r\n",
            body.len()
        );
        let _ = stream.write_all(body);
    };
    match path.as_str() {
        "/" => respond(
            &mut stream,
            "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\n",
            PAGE.as_bytes(),
        ),
        "/face.mp4" => match range {
            Some((start, end)) => {
                let head = format!(
                    "HTTP/1.1 206 Partial Content\r\nContent-Type: video/mp4\r\nAccept-Ranges: bytes\r\nContent-Range: bytes {start}-{end}/{}\r\n",
                    video.len()
                );
                respond(&mut stream, &head, &video[start..=end]);
            }
            None => respond(
                &mut stream,
                "HTTP/1.1 200 OK\r\nContent-Type: video/mp4\r\nAccept-Ranges: bytes\r\n",
                video,
            ),
        },
        "/result" => {
            let mut body = vec![0u8; length];
            let _ = reader.read_exact(&mut body);
            respond(&mut stream, "HTTP/1.1 204 No Content\r\n", b"");
            if let Ok(v) = serde_json::from_slice(&body) {
                let _ = results.send(v);
            }
        }
        _ => respond(&mut stream, "HTTP/1.1 404 Not Found\r\n", b""),
    }
}

#[test]
fn an_mp4_plays_in_headless_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_mp4("mp4", dir.path());
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    let video = std::fs::read(&file).unwrap();
    std::thread::spawn(move || serve(listener, video, tx));
    let profile = dir.path().join("chromium-profile");
    let mut browser = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--autoplay-policy=no-user-gesture-required",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(&url)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromium (scripts/setup.sh installs it)");
    let report = rx.recv_timeout(Duration::from_secs(60));
    let _ = browser.kill();
    let _ = browser.wait();
    let report = report.expect("the page never reported");
    let width = common::small_model().0.width;
    assert_eq!(report["error"], serde_json::Value::Null, "{report}");
    assert_eq!(report["readyState4"], true, "{report}");
    assert_eq!(report["videoWidth"], width, "{report}");
    assert!(
        report["advanced"].as_f64().unwrap_or(0.0) > 0.2,
        "playback did not advance: {report}"
    );
}
