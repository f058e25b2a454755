//! The control API's HTTP layer against a real `miketalk serve` over raw TCP on loopback:
//! slow, stalled and too many clients, descriptor exhaustion, and the protocol details.

mod common;

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use common::served::Served;
use miketalk::daemon::Refusal;
use miketalk::daemon::http::LIMITS;
use miketalk::daemon::reply::refusal;

/// How long an answer may take on a loaded machine; the old server never answered at all.
const ANSWER: Duration = Duration::from_secs(10);

/// A served daemon that is killed if its test fails before stopping it, so that none
/// outlives the run (holding the test's output open).
struct Daemon(Option<Served>);

impl Daemon {
    fn start(extra: &[&str]) -> Daemon {
        Daemon(Some(Served::start(extra)))
    }

    fn start_with_nofile(nofile: Option<u32>, extra: &[&str]) -> Daemon {
        Daemon(Some(Served::start_with_nofile(nofile, extra)))
    }

    fn stop(mut self) -> (std::process::ExitStatus, String) {
        self.0.take().expect("a running daemon").stop()
    }
}

impl std::ops::Deref for Daemon {
    type Target = Served;
    fn deref(&self) -> &Served {
        self.0.as_ref().expect("a running daemon")
    }
}

impl std::ops::DerefMut for Daemon {
    fn deref_mut(&mut self) -> &mut Served {
        self.0.as_mut().expect("a running daemon")
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(served) = &mut self.0 {
            let _ = served.child.kill();
            let _ = served.child.wait();
        }
    }
}

fn connect(port: u16) -> TcpStream {
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    TcpStream::connect_timeout(&addr, ANSWER).expect("a connection")
}

/// Reads until the server closes the connection; None if `deadline` passes first. A reset
/// ends the reading too: what came before it is the answer.
fn read_until_closed(stream: &mut TcpStream, deadline: Instant) -> Option<String> {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let left = deadline.checked_duration_since(Instant::now())?;
        stream
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .ok()?;
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if Instant::now() >= deadline {
                    return None;
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    Some(String::from_utf8_lossy(&got).into_owned())
}

/// Reads one response framed by its Content-Length (the connection stays open); None if
/// it is not all there by `deadline`.
fn read_response(stream: &mut TcpStream, deadline: Instant) -> Option<String> {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let text = String::from_utf8_lossy(&got).into_owned();
        if let Some(end) = text.find("\r\n\r\n") {
            let length: usize = header(&text, "content-length")
                .and_then(|l| l.parse().ok())
                .unwrap_or(0);
            if got.len() >= end + 4 + length {
                return Some(text);
            }
        }
        let left = deadline.checked_duration_since(Instant::now())?;
        stream
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .ok()?;
        match stream.read(&mut buf) {
            Ok(0) => return None,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => return None,
        }
    }
}

/// One request on a new connection; the whole response, or None if none came in `within`.
fn exchange(port: u16, raw: &str, within: Duration) -> Option<String> {
    let deadline = Instant::now() + within;
    let mut stream = connect(port);
    stream.write_all(raw.as_bytes()).ok()?;
    read_until_closed(&mut stream, deadline).filter(|r| !r.is_empty())
}

fn get(port: u16, path: &str, within: Duration) -> Option<String> {
    exchange(
        port,
        &format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n"),
        within,
    )
}

fn code(response: &str) -> u16 {
    response
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

fn header(response: &str, name: &str) -> Option<String> {
    let head = response.split("\r\n\r\n").next()?;
    head.lines().skip(1).find_map(|line| {
        let (key, value) = line.split_once(':')?;
        key.trim()
            .eq_ignore_ascii_case(name)
            .then(|| value.trim().to_owned())
    })
}

fn body(response: &str) -> &str {
    response.split_once("\r\n\r\n").map_or("", |(_, b)| b)
}

/// The JSON error message of a response, which every refusal carries.
fn error_message(response: &str) -> String {
    let value: serde_json::Value = serde_json::from_str(body(response)).unwrap_or_default();
    value["error"].as_str().unwrap_or("").to_owned()
}

/// A POST of `body`, said to be JSON unless `extra_headers` say its Content-Type.
fn post(port: u16, path: &str, extra_headers: &str, body: &str) -> String {
    let json = if extra_headers.to_ascii_lowercase().contains("content-type:") {
        ""
    } else {
        "Content-Type: application/json\r\n"
    };
    exchange(
        port,
        &format!(
            "POST {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n{json}{extra_headers}Content-Length: {}\r\n\r\n{body}",
            body.len()
        ),
        ANSWER,
    )
    .expect("an answer")
}

#[test]
fn stalled_bodies_and_heads_do_not_hold_up_other_requests() {
    let served = Daemon::start(&[]);
    let port = served.port;
    let mut by_length = connect(port);
    by_length
        .write_all(
            format!(
                "POST /v1/say HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\nContent-Length: 5000\r\n\r\n{{\"text\": \"{}",
                "a".repeat(90)
            )
            .as_bytes(),
        )
        .unwrap();
    let mut chunked = connect(port);
    chunked
        .write_all(
            b"POST /v1/say HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n1000\r\n{\"text\": \"aaaaaaaa",
        )
        .unwrap();
    let mut head = connect(port);
    head.write_all(b"GET /v1/status HTTP/1.1\r\nHost: localhost\r\n")
        .unwrap();
    // The old server read bodies on its one thread: whichever request came after a
    // stalled one waited for that client. Several in a row, so that one slipping in before
    // the stalled request does not hide it.
    for _ in 0..5 {
        let response = get(port, "/healthz", Duration::from_secs(5))
            .expect("/healthz answers while other clients stall");
        assert_eq!(code(&response), 200, "{response}");
    }
    // The stalled ones are let go once their time is up: a 408 for a body, closed for a head.
    let deadline = Instant::now() + Duration::from_secs(40);
    for stream in [&mut by_length, &mut chunked] {
        let response = read_until_closed(stream, deadline).expect("a stalled body times out");
        assert_eq!(code(&response), 408, "{response}");
        assert!(!error_message(&response).is_empty(), "{response}");
    }
    read_until_closed(&mut head, deadline).expect("a stalled head times out");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn idle_keep_alive_connections_are_closed() {
    let served = Daemon::start(&[]);
    let mut stream = connect(served.port);
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .unwrap();
    let response =
        read_response(&mut stream, Instant::now() + ANSWER).expect("a keep-alive answer");
    assert_eq!(code(&response), 200, "{response}");
    // Kept open for a next request, but not forever.
    let rest = read_until_closed(&mut stream, Instant::now() + Duration::from_secs(40))
        .expect("the idle connection is closed");
    assert!(rest.is_empty(), "{rest}");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

fn open_descriptors(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

#[test]
fn out_of_descriptors_the_server_waits_and_recovers() {
    const NOFILE: usize = 128;
    let mut served = Daemon::start_with_nofile(Some(NOFILE as u32), &[]);
    let pid = served.child.id();
    // More than the daemon can hold: it takes what it can, the rest wait in the backlog
    // until that is full too (a connection then failing is no failure of the test).
    let addr = SocketAddr::from(([127, 0, 0, 1], served.port));
    let idle: Vec<TcpStream> = (0..NOFILE + 32)
        .map_while(|_| TcpStream::connect_timeout(&addr, Duration::from_secs(2)).ok())
        .collect();
    let deadline = Instant::now() + ANSWER;
    while open_descriptors(pid) < NOFILE {
        assert!(
            Instant::now() < deadline,
            "the daemon never ran out of descriptors ({} open)",
            open_descriptors(pid)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Out of descriptors for a while: long enough for many failed accepts, which must not
    // each be logged.
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        served.child.try_wait().unwrap().is_none(),
        "the daemon died"
    );
    drop(idle);
    let deadline = Instant::now() + ANSWER;
    loop {
        if get(served.port, "/healthz", Duration::from_secs(2)).is_some_and(|r| code(&r) == 200) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "/healthz never answered again once descriptors were free"
        );
    }
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
    let warnings = stderr.matches("Too many open files").count();
    assert!(
        (1..=3).contains(&warnings),
        "{warnings} warnings, one per burst wanted: {stderr}"
    );
}

#[test]
fn beyond_the_connection_limit_a_connection_gets_503_and_is_closed() {
    let served = Daemon::start(&[]);
    let port = served.port;
    let idle: Vec<TcpStream> = (0..LIMITS.connections).map(|_| connect(port)).collect();
    // Accepted in order, so this one finds every slot taken. No `Connection: close` asked:
    // the server closes it of its own accord.
    let response = exchange(
        port,
        "GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n",
        ANSWER,
    )
    .expect("an answer over the limit");
    assert_eq!(code(&response), 503, "{response}");
    assert_eq!(
        header(&response, "connection").as_deref(),
        Some("close"),
        "{response}"
    );
    assert!(!error_message(&response).is_empty(), "{response}");
    drop(idle);
    let deadline = Instant::now() + ANSWER;
    while get(port, "/healthz", ANSWER).map(|r| code(&r)) != Some(200) {
        assert!(Instant::now() < deadline, "no slot came free");
    }
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn a_say_body_must_be_a_json_object() {
    let served = Daemon::start(&[]);
    for bad in [r#"["hi"]"#, r#""hi""#, "42", "null"] {
        let response = post(served.port, "/v1/say", "", bad);
        assert_eq!(code(&response), 400, "{bad}: {response}");
        assert!(!error_message(&response).is_empty(), "{response}");
    }
    let response = post(served.port, "/v1/say", "", r#"{"text": "hi"}"#);
    assert_eq!(code(&response), 202, "{response}");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn metrics_ignore_the_query_and_other_methods_get_405_with_allow() {
    let served = Daemon::start(&[]);
    let response = get(served.port, "/metrics?x=1", ANSWER).expect("an answer");
    assert_eq!(code(&response), 200, "{response}");
    assert!(
        body(&response).contains("# TYPE miketalk_requests counter")
            && body(&response).contains("\nmiketalk_requests_total 0\n")
            && body(&response).ends_with("# EOF\n"),
        "{response}"
    );
    let response = post(served.port, "/metrics", "", "");
    assert_eq!(code(&response), 405, "{response}");
    assert_eq!(
        header(&response, "allow").as_deref(),
        Some("GET"),
        "{response}"
    );
    assert!(!error_message(&response).is_empty(), "{response}");
    let response = get(served.port, "/v1/say", ANSWER).expect("an answer");
    assert_eq!(code(&response), 405, "{response}");
    assert_eq!(
        header(&response, "allow").as_deref(),
        Some("POST"),
        "{response}"
    );
    let response = get(served.port, "/nowhere?x=1", ANSWER).expect("an answer");
    assert_eq!(code(&response), 404, "{response}");
    assert!(!error_message(&response).is_empty(), "{response}");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

fn with_token() -> (Daemon, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("miketalk.toml");
    std::fs::write(&config, "token = \"open-sesame\"\n").unwrap();
    (Daemon::start(&["--config", config.to_str().unwrap()]), dir)
}

/// `GET /v1/status` with `authorization` (whole header lines, or none).
fn status_with(port: u16, authorization: &str) -> String {
    exchange(
        port,
        &format!(
            "GET /v1/status HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n{authorization}\r\n"
        ),
        ANSWER,
    )
    .expect("an answer")
}

#[test]
fn the_bearer_scheme_is_case_insensitive() {
    let (served, _dir) = with_token();
    for scheme in ["Bearer", "bearer", "BEARER"] {
        let response = status_with(
            served.port,
            &format!("Authorization: {scheme} open-sesame\r\n"),
        );
        assert_eq!(code(&response), 200, "{scheme}: {response}");
    }
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn a_401_names_the_bearer_scheme() {
    let (served, _dir) = with_token();
    let with = |authorization: &str| status_with(served.port, authorization);
    for refused in [
        "",
        "Authorization: Bearer wrong\r\n",
        "Authorization: Basic b3Blbg==\r\n",
    ] {
        let response = with(refused);
        assert_eq!(code(&response), 401, "{refused}: {response}");
        assert!(
            header(&response, "www-authenticate").is_some_and(|h| h.starts_with("Bearer")),
            "{response}"
        );
        assert!(!error_message(&response).is_empty(), "{response}");
    }
    let response = get(served.port, "/metrics", ANSWER).expect("an answer");
    assert_eq!(code(&response), 401, "{response}");
    let response = get(served.port, "/healthz", ANSWER).expect("an answer");
    assert_eq!(code(&response), 200, "{response}");
    let (status, stderr) = served.stop();
    assert!(status.success(), "{stderr}");
}

#[test]
fn a_stopped_speaker_is_503_a_full_queue_429_empty_text_400() {
    // A speaker that has stopped cannot be brought about from outside the daemon, so the
    // mapping that `/v1/say` answers with is checked here.
    for (refused, expected) in [
        (Refusal::Unavailable, 503),
        (Refusal::QueueFull, 429),
        (Refusal::Empty, 400),
    ] {
        let (code, message) = refusal(&refused);
        assert_eq!(code.as_u16(), expected, "{refused:?}");
        assert!(!message.is_empty());
    }
}
