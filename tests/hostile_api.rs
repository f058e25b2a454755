//! The control API against the attacks of issue 23, each a real `miketalk serve` driven
//! over loopback (and a headless Chromium for what web pages can do): one test per finding.

mod common;

use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::served::Served;

/// How long an answer may take on a loaded machine.
const ANSWER: Duration = Duration::from_secs(20);

/// One raw HTTP/1.1 request to `served` (`headers` as "Name: value" lines, Host included);
/// the status and body of the answer.
fn raw(served: &Served, method: &str, path: &str, headers: &[&str], body: &[u8]) -> (u16, String) {
    raw_to(&served.ip, served.port, method, path, headers, body)
}

fn raw_to(
    ip: &str,
    port: u16,
    method: &str,
    path: &str,
    headers: &[&str],
    body: &[u8],
) -> (u16, String) {
    let mut stream = TcpStream::connect((ip, port)).expect("a connection");
    stream.set_read_timeout(Some(ANSWER)).unwrap();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for h in headers {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes()).unwrap();
    // A refusal may come, and the connection close, before all of a large body is sent.
    let _ = stream.write_all(body);
    let mut response = Vec::new();
    let _ = stream.read_to_end(&mut response);
    let response = String::from_utf8_lossy(&response).into_owned();
    let code = response
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = response.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (code, body.to_owned())
}

/// The daemon's count of texts and recordings accepted, from `/metrics`.
fn accepted(served: &Served) -> u64 {
    let (code, text) = raw(served, "GET", "/metrics", &["Host: localhost"], b"");
    assert_eq!(code, 200, "{text}");
    text.lines()
        .find_map(|l| l.strip_prefix("miketalk_requests_total "))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no miketalk_requests_total in {text}"))
}

/// A multipart form body of `parts` (`name`, file name, bytes) with boundary `B`.
fn form(parts: &[(&str, Option<&str>, &[u8])]) -> Vec<u8> {
    let mut body = Vec::new();
    for (name, file, value) in parts {
        body.extend_from_slice(b"--B\r\nContent-Disposition: form-data; name=\"");
        body.extend_from_slice(name.as_bytes());
        body.push(b'"');
        if let Some(f) = file {
            body.extend_from_slice(format!("; filename=\"{f}\"").as_bytes());
        }
        body.extend_from_slice(b"\r\n\r\n");
        body.extend_from_slice(value);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(b"--B--\r\n");
    body
}

const FORM_TYPE: &str = "Content-Type: multipart/form-data; boundary=B";

/// A short spoken-like WAV (a tone, 16 kHz) in `dir`; its path and bytes.
fn short_wav(dir: &Path) -> (PathBuf, Vec<u8>) {
    let path = dir.join("short.wav");
    common::write_wav(
        &path,
        16_000,
        (0..16_000).map(|i| ((i as f32 * 0.07).sin() * 8000.0) as i16),
    );
    let bytes = std::fs::read(&path).unwrap();
    (path, bytes)
}

#[test]
fn requests_a_page_of_another_site_could_send_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (_, wav) = short_wav(dir.path());
    let served = Served::start(&[
        "--allowed-host",
        "proxy.example",
        "--cors-origin",
        "https://friend.example",
    ]);
    let own_host = format!("Host: 127.0.0.1:{}", served.port);
    let own_origin = format!("Origin: http://127.0.0.1:{}", served.port);
    let text = br#"{"text": "Hostile text."}"#;
    let evil = "Origin: https://evil.example";
    let audio = form(&[("audio", Some("k.wav"), &wav)]);
    for (what, headers, body, wanted) in [
        (
            "JSON as text/plain from another origin",
            vec!["Host: localhost", "Content-Type: text/plain", evil],
            &text[..],
            403,
        ),
        (
            "JSON without a Content-Type",
            vec!["Host: localhost"],
            &text[..],
            415,
        ),
        (
            "JSON as text/plain, no Origin",
            vec!["Host: localhost", "Content-Type: text/plain"],
            &text[..],
            415,
        ),
        (
            "JSON from another origin",
            vec!["Host: localhost", "Content-Type: application/json", evil],
            &text[..],
            403,
        ),
        (
            "a form from another origin",
            vec!["Host: localhost", FORM_TYPE, evil],
            &audio[..],
            403,
        ),
        (
            "a form from a sandboxed page",
            vec!["Host: localhost", FORM_TYPE, "Origin: null"],
            &audio[..],
            403,
        ),
        (
            "JSON from a rebound name",
            vec![
                "Host: rebind.evil.example",
                "Content-Type: application/json",
            ],
            &text[..],
            421,
        ),
    ] {
        let (code, reply) = raw(&served, "POST", "/v1/say", &headers, body);
        assert_eq!(code, wanted, "{what}: {reply}");
        let message: serde_json::Value = serde_json::from_str(&reply).unwrap_or_default();
        assert!(
            message["error"]
                .as_str()
                .is_some_and(|m| !m.is_empty() && m.len() < 300),
            "{what}: {reply}"
        );
    }
    let (code, reply) = raw(
        &served,
        "POST",
        "/v1/interrupt",
        &["Host: localhost", evil],
        b"",
    );
    assert_eq!(code, 403, "an interrupt from another origin: {reply}");
    // DNS rebinding: a page whose name now points at loopback reads the status.
    let (code, reply) = raw(
        &served,
        "GET",
        "/v1/status",
        &["Host: rebind.evil.example:8731"],
        b"",
    );
    assert_eq!(code, 421, "{reply}");
    assert!(reply.contains("--allowed-host"), "{reply}");
    assert_eq!(accepted(&served), 0, "a refused request was said");
    // What may: the allowed host, a --cors-origin's form, the daemon's own page, curl.
    let (code, reply) = raw(&served, "GET", "/v1/status", &["Host: proxy.example"], b"");
    assert_eq!(code, 200, "{reply}");
    let friend = "Origin: https://friend.example";
    let (code, reply) = raw(
        &served,
        "POST",
        "/v1/say",
        &[&own_host, FORM_TYPE, friend],
        &audio,
    );
    assert_eq!(code, 202, "a form of a --cors-origin: {reply}");
    let json = "Content-Type: application/json";
    let (code, reply) = raw(
        &served,
        "POST",
        "/v1/say",
        &[&own_host, json, &own_origin],
        text,
    );
    assert_eq!(code, 202, "JSON from the daemon's own page: {reply}");
    let (code, reply) = raw(&served, "POST", "/v1/say", &["Host: localhost", json], text);
    assert_eq!(code, 202, "JSON as curl sends it: {reply}");
    assert_eq!(accepted(&served), 3);
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
}

/// Serves `page` to every GET on a free port of `ip`, from a thread, until the test ends:
/// a site of another origin than the daemon's. Its origin.
fn serve_page(ip: &str, page: &'static str) -> String {
    let listener = std::net::TcpListener::bind((ip, 0)).unwrap();
    let origin = format!("http://{}", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
            let mut head = Vec::new();
            let mut byte = [0u8; 1];
            while !head.ends_with(b"\r\n\r\n") && head.len() < 65536 {
                match stream.read(&mut byte) {
                    Ok(1) => head.push(byte[0]),
                    _ => break,
                }
            }
            let _ = write!(
                stream,
                "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {}\r\n\
                 Connection: close\r\n\r\n{page}",
                page.len()
            );
        }
    });
    origin
}

/// JavaScript: posts to the daemon's `/v1/say` at `url` as a page may without asking
/// the daemon first (a text as text/plain, a form with a WAV), and as it may only by
/// asking (JSON); what each fetch came to.
const POSTS: &str = r#"
window.wav = () => {
  const rate = 16000, n = 16000, b = new DataView(new ArrayBuffer(44 + 2 * n));
  const s = (o, t) => [...t].forEach((c, i) => b.setUint8(o + i, c.charCodeAt(0)));
  s(0, "RIFF"); b.setUint32(4, 36 + 2 * n, true); s(8, "WAVEfmt ");
  b.setUint32(16, 16, true); b.setUint16(20, 1, true); b.setUint16(22, 1, true);
  b.setUint32(24, rate, true); b.setUint32(28, 2 * rate, true); b.setUint16(32, 2, true);
  b.setUint16(34, 16, true); s(36, "data"); b.setUint32(40, 2 * n, true);
  for (let i = 0; i < n; i++) b.setInt16(44 + 2 * i, Math.round(8000 * Math.sin(i * 0.07)), true);
  return new Blob([b.buffer], { type: "audio/wav" });
};
window.posts = async (url, mode) => {
  const out = {};
  const text = JSON.stringify({ text: "Said from a page." });
  const attempt = async (name, init) => {
    try { const r = await fetch(url, { method: "POST", mode, ...init }); out[name] = r.type === "opaque" ? "sent" : r.status; }
    catch (e) { out[name] = "blocked"; }
  };
  await attempt("plain", { headers: { "Content-Type": "text/plain" }, body: text });
  const form = new FormData();
  form.append("audio", wav(), "k.wav");
  await attempt("form", { body: form });
  await attempt("json", { headers: { "Content-Type": "application/json" }, body: text });
  return out;
};
true
"#;

#[test]
fn a_page_of_another_origin_cannot_make_the_daemon_speak_its_own_page_can() {
    let served = Served::start(&[]);
    // Another loopback address and port: an http origin as a visited site's would be.
    let other = serve_page("127.0.0.2", "<!doctype html><title>elsewhere</title>");
    let browser = common::browser::Browser::start();
    let mut evil = browser.open(&format!("{other}/"));
    assert_eq!(evil.eval(POSTS), true);
    let url = format!("http://127.0.0.1:{}/v1/say", served.port);
    let tried = evil.eval(&format!("posts({url:?}, \"no-cors\")"));
    // Each fetch has ended (an opaque answer or a refusal): the daemon has answered.
    assert_eq!(tried["plain"], "sent", "{tried}");
    assert_eq!(tried["form"], "sent", "{tried}");
    assert_eq!(
        accepted(&served),
        0,
        "a page of {other} made it speak: {tried}"
    );
    let tried = evil.eval(&format!("posts({url:?}, \"cors\")"));
    assert_eq!(tried["json"], "blocked", "the preflight must fail: {tried}");
    assert_eq!(
        accepted(&served),
        0,
        "a page of {other} made it speak: {tried}"
    );
    let status = served.json("GET", "/v1/status", "").1;
    assert_eq!(status["state"], "idle", "{status}");
    assert_eq!(status["queue"], 0, "{status}");
    // The daemon's own page posts JSON and forms as it always did.
    let mut own = browser.open(&format!("http://127.0.0.1:{}/", served.port));
    assert_eq!(own.eval(POSTS), true);
    let said = own.eval("posts(\"/v1/say\", \"same-origin\")");
    assert_eq!(said["json"], 202, "{said}");
    assert_eq!(said["form"], 202, "{said}");
    assert_eq!(said["plain"], 415, "{said}");
    assert_eq!(accepted(&served), 2);
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
}

#[test]
fn a_token_is_generated_beyond_loopback_kept_private_and_reused() {
    if !common::netns::loopback_only("a_token_is_generated_beyond_loopback_kept_private_and_reused")
    {
        return;
    }
    let data = tempfile::tempdir().unwrap();
    let env = [("MIKETALK_DATA", data.path().as_os_str())];
    let status = |served: &Served, token: Option<&str>| {
        let auth = token.map(|t| format!("Authorization: Bearer {t}"));
        let mut headers = vec!["Host: localhost"];
        headers.extend(auth.as_deref());
        raw(served, "GET", "/v1/status", &headers, b"").0
    };
    // All addresses, in a namespace that has only loopback: no other machine can connect.
    let served = Served::start_at("0.0.0.0", &env, &[]);
    served.wait_for_log("daemon-token", ANSWER);
    let file = data.path().join("daemon-token");
    let log = served.log();
    let token = std::fs::read_to_string(&file).expect("the token kept");
    let token = token.trim();
    assert!(token.len() >= 32, "{token:?}");
    // Named by its file, never written in the log (the journal has readers of its own).
    assert!(!log.contains(token), "the token is in the log: {log}");
    assert!(log.contains("daemon-token"), "{log}");
    let leftovers: Vec<_> = std::fs::read_dir(data.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".daemon-token"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let mode = std::fs::metadata(&file).unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o600, "{mode:o}");
    assert_eq!(status(&served, None), 401);
    assert_eq!(status(&served, Some("guess")), 401);
    assert_eq!(status(&served, Some(token)), 200);
    let (exit, log) = served.stop();
    assert!(exit.success(), "{log}");
    // Reused, not printed again.
    let served = Served::start_at("0.0.0.0", &env, &[]);
    served.wait_for_log("daemon-token", ANSWER);
    assert_eq!(status(&served, None), 401);
    assert_eq!(status(&served, Some(token)), 200);
    assert!(!served.log().contains(token), "{}", served.log());
    assert!(served.log().contains("daemon-token"), "{}", served.log());
    let (exit, log) = served.stop();
    assert!(exit.success(), "{log}");
    // A configured token, then a reload of a config without one: beyond loopback the
    // running token stays rather than the daemon be left open.
    let config = data.path().join("miketalk.toml");
    std::fs::write(&config, "token = \"configured-token\"\n").unwrap();
    let config_arg = config.to_str().unwrap();
    let served = Served::start_at("0.0.0.0", &env, &["--config", config_arg]);
    assert_eq!(status(&served, Some("configured-token")), 200);
    std::fs::write(&config, "# the token is gone\n").unwrap();
    served.signal("HUP");
    served.wait_for_log("the running token stays", ANSWER);
    assert_eq!(status(&served, None), 401);
    assert_eq!(status(&served, Some("configured-token")), 200);
    let (exit, log) = served.stop();
    assert!(exit.success(), "{log}");
    // Loopback needs none, and makes none.
    let other = tempfile::tempdir().unwrap();
    let served = Served::start_at(
        "127.0.0.1",
        &[("MIKETALK_DATA", other.path().as_os_str())],
        &[],
    );
    assert_eq!(status(&served, None), 200);
    assert!(!other.path().join("daemon-token").exists());
    let (exit, log) = served.stop();
    assert!(exit.success(), "{log}");
}

/// Reads until the server closes the connection, up to `deadline`; what came.
fn read_until_closed(stream: &mut TcpStream, deadline: Instant) -> String {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        stream
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .unwrap();
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    String::from_utf8_lossy(&got).into_owned()
}

#[test]
fn trickling_uploads_hold_no_slot_and_are_cut_off() {
    use miketalk::daemon::upload::{GRACE, UPLOADS};
    let dir = tempfile::tempdir().unwrap();
    let (wav, _) = short_wav(dir.path());
    let served = Served::start(&[]);
    // As many uploads as there are slots, whose bodies have barely begun and stop there.
    let mut trickling: Vec<TcpStream> = (0..UPLOADS)
        .map(|_| {
            let mut s = TcpStream::connect(("127.0.0.1", served.port)).unwrap();
            s.write_all(
                b"POST /v1/say HTTP/1.1\r\nHost: localhost\r\n\
                  Content-Type: multipart/form-data; boundary=B\r\n\
                  Content-Length: 100000\r\n\r\n--B\r\n",
            )
            .unwrap();
            s
        })
        .collect();
    // Their heads are in once /healthz, after them on the one API thread, answers.
    assert_eq!(
        raw(&served, "GET", "/healthz", &["Host: localhost"], b"").0,
        200
    );
    let (code, reply) = served.post_form(&[format!("audio=@{}", wav.display())]);
    assert_eq!(code, 202, "a real upload while others trickle: {reply}");
    // And those are let go once they fall below the rate, well before the 120 s a body had.
    let deadline = Instant::now() + GRACE + ANSWER;
    for stream in &mut trickling {
        let response = read_until_closed(stream, deadline);
        assert!(response.starts_with("HTTP/1.1 408"), "{response}");
        assert!(response.contains("slower than"), "{response}");
    }
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
}

/// Every entry under `dir`, folders first, with its mode.
fn tree(dir: &Path) -> Vec<(PathBuf, u32)> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        found.push((path.clone(), meta.permissions().mode() & 0o777));
        if meta.is_dir() {
            found.extend(tree(&path));
        }
    }
    found
}

#[test]
fn a_killed_daemon_leaves_no_upload_behind_and_uploads_are_private() {
    let tmp = tempfile::tempdir().unwrap();
    let env = [("TMPDIR", tmp.path().as_os_str())];
    let inputs = tempfile::tempdir().unwrap();
    // Ten minutes at 44.1 kHz (53 MB), resampled to the stream's rate: a decode that takes
    // a while.
    let long = inputs.path().join("long.wav");
    common::write_wav(
        &long,
        44_100,
        (0..600 * 44_100).map(|i| ((i as f32 * 0.05).sin() * 6000.0) as i16),
    );
    let served = Served::start_at("127.0.0.1", &env, &[]);
    let url = format!("http://127.0.0.1:{}/v1/say", served.port);
    let mut curl = std::process::Command::new("curl")
        .args(["-sS", "-o", "/dev/null", "-F"])
        .arg(format!("audio=@{}", long.display()))
        .arg(&url)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("curl");
    // The upload's file, once the daemon has written it: then it decodes.
    let deadline = Instant::now() + Duration::from_secs(60);
    let written = loop {
        let entries = tree(tmp.path());
        if let Some(file) = entries.iter().find(|(p, _)| p.ends_with("long.wav")) {
            break (file.clone(), entries);
        }
        assert!(
            Instant::now() < deadline,
            "the upload was never written: {entries:?}"
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    served.signal("KILL");
    let _ = curl.wait();
    let (_, log) = served.wait_exit(ANSWER);
    let ((file, mode), entries) = written;
    assert_eq!(mode, 0o600, "{file:?} is {mode:o}");
    for (path, mode) in &entries {
        if path.is_dir() && file.starts_with(path) {
            assert_eq!(*mode, 0o700, "{path:?} is {mode:o}");
        }
    }
    let under = file.strip_prefix(tmp.path()).unwrap();
    let folder = under
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy()
        .into_owned();
    assert!(folder.starts_with("miketalk-upload-"), "{under:?}: {log}");
    // The next daemon removes what the killed one left, and its own folder when it stops.
    let served = Served::start_at("127.0.0.1", &env, &[]);
    let left: Vec<_> = tree(tmp.path())
        .into_iter()
        .filter(|(p, _)| p.starts_with(tmp.path().join(&folder)))
        .collect();
    assert!(
        left.is_empty(),
        "the killed daemon's upload stays: {left:?}"
    );
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
    let left = tree(tmp.path());
    assert!(left.is_empty(), "left in the temp folder: {left:?}");
}

#[test]
fn echoes_of_input_are_cut_and_big_fields_do_not_stall_the_api() {
    let dir = tempfile::tempdir().unwrap();
    let (_, wav) = short_wav(dir.path());
    let served = Served::start(&[]);
    let json = ["Host: localhost", "Content-Type: application/json"];
    let voice = format!(r#"{{"text": "hi", "voice": "{}"}}"#, "v".repeat(60_000));
    let (code, reply) = raw(&served, "POST", "/v1/say", &json, voice.as_bytes());
    assert_eq!(code, 400, "{}", &reply[..reply.len().min(300)]);
    assert!(
        reply.len() < 1000,
        "a 60 KB voice echoed: {} bytes",
        reply.len()
    );
    let long_set = "x".repeat(500);
    let body = form(&[
        ("audio", Some("k.wav"), &wav),
        ("phone_set", None, long_set.as_bytes()),
    ]);
    let (code, reply) = raw(
        &served,
        "POST",
        "/v1/say",
        &["Host: localhost", FORM_TYPE],
        &body,
    );
    assert_eq!(code, 400, "{reply}");
    assert!(reply.contains("more characters"), "{reply}");
    assert!(reply.len() < 1000, "{reply}");
    let path = format!("/{}", "p".repeat(4000));
    let (code, reply) = raw(&served, "GET", &path, &["Host: localhost"], b"");
    assert_eq!(code, 404, "{}", &reply[..reply.len().min(300)]);
    assert!(
        reply.len() < 1000,
        "a 4 KB path echoed: {} bytes",
        reply.len()
    );
    // A 30 MB phone_set: refused in a sentence, while /healthz keeps answering.
    let huge = vec![b'x'; 30 << 20];
    let body = form(&[("audio", Some("k.wav"), &wav), ("phone_set", None, &huge)]);
    let port = served.port;
    let post = std::thread::spawn(move || {
        raw_to(
            "127.0.0.1",
            port,
            "POST",
            "/v1/say",
            &["Host: localhost", FORM_TYPE],
            &body,
        )
    });
    let mut slowest = Duration::ZERO;
    for _ in 0..10_000 {
        if post.is_finished() {
            break;
        }
        let t0 = Instant::now();
        assert_eq!(
            raw(&served, "GET", "/healthz", &["Host: localhost"], b"").0,
            200
        );
        slowest = slowest.max(t0.elapsed());
    }
    let (code, reply) = post.join().unwrap();
    assert_eq!(code, 400, "{}", &reply[..reply.len().min(300)]);
    assert!(
        reply.len() < 1000,
        "a 30 MB phone_set echoed: {} bytes",
        reply.len()
    );
    assert!(
        slowest < Duration::from_secs(1),
        "/healthz took {slowest:?}"
    );
    let (status, log) = served.stop();
    assert!(status.success(), "{log}");
    assert!(
        log.len() < 100_000,
        "the log echoes input: {} bytes",
        log.len()
    );
}
