//! WebRTC: the daemon's page in headless Chromium over WHEP, and the stream pushed over
//! WHIP into gst-plugins-rs's `whipserversrc`. Each test runs in a network namespace that
//! has only loopback (`common::netns`): no packet can reach any other address.

mod common;

use std::time::{Duration, Instant};

use serde_json::Value;

use common::browser::{Browser, HELPERS, JOIN};
use common::netns::loopback_only;
use common::served::Served;

/// Waits until the page plays the stream: frames advancing at the model's size.
fn playing(tab: &mut common::browser::Tab, width: u32, height: u32) -> Value {
    tab.eval(HELPERS);
    let ok = tab.eval(&format!(
        "until(() => miketalk.frames > 25 && miketalk.width === {width} && miketalk.height === {height}, 60000)"
    ));
    let seen = tab.eval(
        "({ frames: miketalk.frames, width: miketalk.width, height: miketalk.height, \
          connection: miketalk.connection, message: document.getElementById('message').textContent })",
    );
    assert_eq!(
        ok,
        Value::Bool(true),
        "the page did not play the stream: {seen}"
    );
    seen
}

#[test]
fn a_browser_watches_and_makes_the_face_speak_and_a_second_viewer_does_not_disturb_it() {
    if !loopback_only(
        "a_browser_watches_and_makes_the_face_speak_and_a_second_viewer_does_not_disturb_it",
    ) {
        return;
    }
    let (model, _) = common::small_model();
    let daemon = Served::start_pipeline("whep", &["--blinks", "off", "--head-motion", "0"]);
    let url = format!("http://127.0.0.1:{}/", daemon.port);
    let browser = Browser::start();
    let mut first = browser.open(&url);
    playing(&mut first, model.width, model.height);

    // Sound: an audio track, live, its packets coming.
    let audio = first.eval(
        "(async () => {
           const v = document.getElementById('face');
           const tracks = v.srcObject.getAudioTracks();
           await until(() => false, 500);
           const stats = await miketalk.pc.getStats();
           let packets = 0;
           stats.forEach((s) => { if (s.type === 'inbound-rtp' && s.kind === 'audio') packets = s.packetsReceived; });
           return { tracks: tracks.length, state: tracks[0] && tracks[0].readyState, packets };
         })()",
    );
    assert_eq!(audio["tracks"], 1, "{audio}");
    assert_eq!(audio["state"], "live", "{audio}");
    assert!(audio["packets"].as_u64().unwrap_or(0) > 10, "{audio}");

    // A sentence: the mouth moves (the lower two thirds change, the eyes' third does not:
    // no blinks, no head motion), soon after the request.
    let spoken = first.eval("speak('Mama made a pie for Bob.', 5000)");
    eprintln!("request to a moving mouth, decoded: {spoken}");
    assert_eq!(spoken["status"], 202, "{spoken}");
    let ms = spoken["ms"].as_f64().unwrap_or(f64::INFINITY);
    assert!(ms < 2000.0, "the mouth did not move within 2 s: {spoken}");
    assert_eq!(
        spoken["thirds"][0], 0,
        "pixels above the mouth changed: {spoken}"
    );
    let top = spoken["box"][1].as_u64().unwrap();
    assert!(
        top >= u64::from(model.height) / 3,
        "the change starts above the mouth: {spoken}"
    );

    // A second viewer joins while the first watches: the first keeps its frames.
    first.eval("window.during = watchFrames(4000); true");
    let mut second = browser.open(&url);
    playing(&mut second, model.width, model.height);
    let during = first.eval("during");
    assert!(
        during["frames"].as_u64().unwrap_or(0) >= 50,
        "the first viewer lost frames while the second joined: {during}"
    );
    assert!(
        during["gap"].as_f64().unwrap_or(f64::INFINITY) < 500.0,
        "the first viewer froze while the second joined: {during}"
    );
    let status = daemon.json("GET", "/v1/status", "").1;
    assert_eq!(status["viewers"], 2, "{status}");

    // The second closes its tab: its page says goodbye (DELETE), and the daemon forgets it.
    browser.close(&second.id);
    daemon.wait_for_status("the second viewer leaving", Duration::from_secs(30), |s| {
        s["viewers"] == 1
    });
    let after = first.eval("watchFrames(1000)");
    assert!(after["frames"].as_u64().unwrap_or(0) >= 12, "{after}");

    // A recording chosen in the page's file input and sent: the daemon says it.
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("hum.wav");
    let hum = (0..16000).map(|i| {
        let t = f64::from(i) / 16000.0;
        (12000.0 * (t * 220.0 * std::f64::consts::TAU).sin()) as i16
    });
    common::write_wav(&wav, 16000, hum);
    let root = first.call("DOM.getDocument", serde_json::json!({}))["root"]["nodeId"].clone();
    let input = first.call(
        "DOM.querySelector",
        serde_json::json!({ "nodeId": root, "selector": "#audio" }),
    )["nodeId"]
        .clone();
    first.call(
        "DOM.setFileInputFiles",
        serde_json::json!({ "nodeId": input, "files": [wav.to_str().unwrap()] }),
    );
    first.eval("document.getElementById('recording-form').requestSubmit(); true");
    daemon.wait_for_status("the page's recording", Duration::from_secs(30), |s| {
        s["spoken"] == 2
    });
    let message = first.eval("document.getElementById('message').className");
    assert_eq!(message, "", "the page showed an error");
    let (status, log) = daemon.stop();
    assert!(status.success(), "{log}");
}

/// The figure `field` of /proc/`pid`/status (kB for sizes).
fn proc_status(pid: u32, field: &str) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap()
}

/// The resident memory of process `pid`, in MB.
fn rss_mb(pid: u32) -> f64 {
    proc_status(pid, "VmRSS") / 1024.0
}

/// A crowd of viewers connect (from a second browser), then vanish at once without a word:
/// that browser is killed. Waits until the daemon has ended their sessions and checks the
/// stream played on for `tab`; the daemon's memory with them, and after.
fn vanishing_crowd(
    daemon: &Served,
    url: &str,
    tab: &mut common::browser::Tab,
    before: f64,
) -> (f64, f64) {
    let crowd = Browser::start();
    // A page of the daemon's origin that is not the player: its viewers are the crowd.
    let mut many = crowd.open(&format!("{url}healthz"));
    many.eval(HELPERS);
    many.eval(JOIN);
    // One after another, as long as they take on a loaded machine (2 s each, seen): the
    // page joins them while the daemon's status is watched. 25 at once, twice: 50 at once
    // on two cores already busy (a build beside the test) take longer to connect than
    // the daemon waits for them.
    many.eval(&format!(
        "window.joining = (async () => {{ const s = []; for (let i = 0; i < {CROWD}; i++) s.push(await join(true)); return s; }})(); true"
    ));
    // The crowd and the player that stays.
    daemon.wait_for_status("the crowd", Duration::from_secs(300), |s| {
        s["viewers"] == CROWD + 1
    });
    let joined = many.eval("window.joining");
    assert!(
        joined.as_array().unwrap().iter().all(|s| s == 201),
        "{joined}"
    );
    let full = rss_mb(daemon.child.id());
    drop(many);
    drop(crowd);
    daemon.wait_for_status("the vanished viewers", Duration::from_secs(120), |s| {
        s["viewers"] == 1
    });
    let (a, b) = (frames(daemon), {
        tab.eval("watchFrames(2000)");
        frames(daemon)
    });
    assert!(b >= a + 25, "the stream stalled: {a} → {b} frames");
    // The daemon gives memory back once the sessions are torn down, on a thread of its
    // own: a moment after they ended.
    let given_back = Instant::now() + Duration::from_secs(30);
    let mut after = rss_mb(daemon.child.id());
    while after - before >= (full - before) / KEPT && Instant::now() < given_back {
        std::thread::sleep(Duration::from_millis(250));
        after = rss_mb(daemon.child.id());
    }
    (full, after)
}

/// How many viewers vanish at once, in each of the crowds.
const CROWD: u64 = 25;
/// Of what a crowd took, at most this part may stay once it is gone.
const KEPT: f64 = 3.0;

/// The frames the daemon has sent so far.
fn frames(daemon: &Served) -> u64 {
    daemon.json("GET", "/v1/status", "").1["frames"]
        .as_u64()
        .unwrap()
}

/// One offer of 270 sections, each offering H.264 or Opus, once took the daemon from 33 to
/// 848 threads until it expired: it is refused before anything is set up for it.
#[test]
fn an_offer_of_many_sections_is_refused_before_it_costs_a_thread() {
    if !loopback_only("an_offer_of_many_sections_is_refused_before_it_costs_a_thread") {
        return;
    }
    let daemon = Served::start_pipeline("whep", &[]);
    let pid = daemon.child.id();
    // Counted once the stream runs, when the pipeline's own threads are all up.
    daemon.wait_for_status("the stream running", Duration::from_secs(60), |s| {
        s["frames"].as_u64().unwrap_or(0) >= 25
    });
    let threads = proc_status(pid, "Threads");
    let head = "v=0\r\no=- 1 2 IN IP4 127.0.0.1\r\ns=-\r\nt=0 0\r\n\
                a=ice-ufrag:abcd\r\na=ice-pwd:abcdefghijklmnopqrstuvwx\r\n\
                a=fingerprint:sha-256 00:11:22:33:44:55:66:77:88:99:AA:BB:CC:DD:EE:FF:\
                00:11:22:33:44:55:66:77:88:99:AA:BB:CC:DD:EE:FF\r\n";
    let section = |i: usize| match i % 2 {
        0 => format!(
            "m=video 9 UDP/TLS/RTP/SAVPF 102\r\nc=IN IP4 0.0.0.0\r\na=mid:{i}\r\n\
             a=setup:actpass\r\na=rtcp-mux\r\na=rtpmap:102 H264/90000\r\n\
             a=fmtp:102 packetization-mode=1;profile-level-id=42e01f\r\na=recvonly\r\n"
        ),
        _ => format!(
            "m=audio 9 UDP/TLS/RTP/SAVPF 111\r\nc=IN IP4 0.0.0.0\r\na=mid:{i}\r\n\
             a=setup:actpass\r\na=rtcp-mux\r\na=rtpmap:111 opus/48000/2\r\na=recvonly\r\n"
        ),
    };
    let offer: String = std::iter::once(head.to_owned())
        .chain((0..270).map(section))
        .collect();
    // Under the API's 64 KiB, as the finding's 62 KB offer was.
    assert!(
        (40_000..65_536).contains(&offer.len()),
        "an offer of {} bytes",
        offer.len()
    );
    let (code, text) = daemon
        .request_as("POST", "/v1/whep", "application/sdp", offer.as_bytes())
        .unwrap();
    assert_eq!(code, 422, "{text}");
    assert!(
        text.contains("135 video sections, where a viewer takes 1"),
        "{text}"
    );
    let status = daemon.json("GET", "/v1/status", "").1;
    let after = proc_status(pid, "Threads");
    eprintln!("threads: {threads} before the offer, {after} after");
    // The finding's offer took 815 more; a thread or two of a pool may start meanwhile.
    assert!(
        after <= threads + 4.0,
        "threads went from {threads} to {after} for a refused offer"
    );
    assert_eq!(
        daemon.request("GET", "/healthz", b"").map(|r| r.0),
        Some(200),
        "{status}"
    );
}

#[test]
fn bad_offers_get_a_4xx_and_viewers_that_vanish_are_ended_while_the_stream_plays_on() {
    if !loopback_only(
        "bad_offers_get_a_4xx_and_viewers_that_vanish_are_ended_while_the_stream_plays_on",
    ) {
        return;
    }
    let (model, _) = common::small_model();
    // What is tested is the sessions. The crowd's 26 decoders run in one headless Chromium
    // on the test's two cores: a still head (the mouth and eyes alone change, and x264
    // skips the rest) keeps what they decode small, where a moving head's every frame
    // codes the whole head and the joins slowed past the daemon's wait for them.
    let daemon = Served::start_pipeline("whep", &["--head-motion", "0"]);
    let sdp = |body: &str, kind: &str| {
        daemon
            .request_as("POST", "/v1/whep", kind, body.as_bytes())
            .unwrap()
    };
    // Not an offer, not SDP, no codec in common.
    let (code, text) = sdp("v=0\r\n", "application/json");
    assert_eq!(code, 415, "{text}");
    let (code, text) = sdp("hello, world", "application/sdp");
    assert_eq!(code, 400, "{text}");
    assert!(text.contains("not an SDP offer"), "{text}");
    let vp8_only = "v=0\r\no=- 1 2 IN IP4 127.0.0.1\r\ns=-\r\nt=0 0\r\n\
                    m=video 9 UDP/TLS/RTP/SAVPF 96\r\nc=IN IP4 0.0.0.0\r\na=rtpmap:96 VP8/90000\r\n\
                    a=recvonly\r\n";
    let (code, text) = sdp(vp8_only, "application/sdp");
    assert_eq!(code, 422, "{text}");
    assert!(text.contains("H264"), "{text}");
    let (code, text) = daemon.request("DELETE", "/v1/whep/0123", b"").unwrap();
    assert_eq!(code, 404, "{text}");

    let browser = Browser::start();
    let url = format!("http://127.0.0.1:{}/", daemon.port);
    let mut tab = browser.open(&url);
    playing(&mut tab, model.width, model.height);
    tab.eval(JOIN);
    let before = rss_mb(daemon.child.id());
    let threads = proc_status(daemon.child.id(), "Threads");

    // A viewer that never finishes ICE: answered, then gone before a single check.
    assert_eq!(tab.eval("join(false)"), 201);
    daemon.wait_for_status(
        "the viewer that never connected",
        Duration::from_secs(45),
        |s| s["viewers"] == 1,
    );

    // Players that post their offer and hang up before the answer.
    let offer = tab.eval("offer()");
    let offer = offer.as_str().unwrap();
    for n in 0..50 {
        let player = daemon.send_only("POST", "/v1/whep", "application/sdp", offer.as_bytes());
        daemon.wait_for_status("a player's session", Duration::from_secs(30), |s| {
            s["viewer_sessions"] == 3 + n
        });
        drop(player);
    }
    daemon.wait_for_status("the players that hung up", Duration::from_secs(60), |s| {
        s["viewers"] == 1
    });

    let (full, after) = vanishing_crowd(&daemon, &url, &mut tab, before);
    // Every session went, those ended before they were set up too: their threads with them
    // (a few of the pools' may idle on).
    let threads_after = proc_status(daemon.child.id(), "Threads");
    assert!(
        threads_after <= threads + 10.0,
        "threads stayed: {threads} before, {threads_after} once the viewers left"
    );
    let (full2, after2) = vanishing_crowd(&daemon, &url, &mut tab, before);
    eprintln!(
        "daemon memory: {before:.1} MB with one viewer; {full:.1} MB with {CROWD} more, {after:.1} MB \
         once they left; again {full2:.1} MB, {after2:.1} MB once they left"
    );
    // What the crowd took is given back, but for pages of glibc's arenas still partly in use
    // (what is in use is back where it was): 22% of it when measured.
    let cost = full - before;
    assert!(
        after - before < cost / KEPT,
        "the vanished viewers' memory stayed: {before:.1} → {full:.1} → {after:.1} MB"
    );
    // A leak would keep some of a crowd's cost each time: a second crowd leaves no more
    // behind (a seventh of a crowd's cost allowed as noise).
    let slack = cost / 7.0;
    assert!(
        after2 < after + slack && full2 < full + slack,
        "memory grows with each crowd: {full:.1} → {after:.1} MB, then {full2:.1} → {after2:.1} MB"
    );
    let (status, log) = daemon.stop();
    assert!(status.success(), "{log}");
}

#[test]
fn with_a_token_the_page_asks_for_it_and_whep_wants_it_but_preflights_do_not() {
    if !loopback_only("with_a_token_the_page_asks_for_it_and_whep_wants_it_but_preflights_do_not") {
        return;
    }
    let (model, _) = common::small_model();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("miketalk.toml");
    std::fs::write(&config, "token = \"open-sesame\"\n").unwrap();
    let daemon = Served::start_pipeline("whep", &["--config", config.to_str().unwrap()]);
    let (code, page) = daemon.request("GET", "/", b"").unwrap();
    assert_eq!(code, 200);
    assert!(!page.contains("open-sesame"), "the page holds the token");
    let (code, text) = daemon
        .request_as("POST", "/v1/whep", "application/sdp", b"v=0\r\n")
        .unwrap();
    assert_eq!(code, 401, "{text}");
    let head = daemon.head("OPTIONS", "/v1/whep", &["Origin: http://example.org"]);
    assert!(head.starts_with("HTTP/1.1 204"), "{head}");
    let lower = head.to_ascii_lowercase();
    for header in [
        "access-control-allow-origin: *",
        "access-control-allow-headers: authorization, content-type",
        "access-control-expose-headers: location",
        "accept-post: application/sdp",
    ] {
        assert!(lower.contains(header), "no {header:?} in {head}");
    }

    let browser = Browser::start();
    let mut tab = browser.open(&format!("http://127.0.0.1:{}/", daemon.port));
    tab.eval(HELPERS);
    let asked = tab.eval("until(() => !document.getElementById('token-form').hidden, 20000)");
    assert_eq!(asked, true, "the page did not ask for the token");
    tab.eval(
        "document.getElementById('token').value = 'open-sesame'; \
         document.getElementById('token-form').requestSubmit(); true",
    );
    playing(&mut tab, model.width, model.height);
    let (status, log) = daemon.stop();
    assert!(status.success(), "{log}");
}

#[test]
fn cors_answers_any_origin_by_default_and_only_the_listed_ones_when_narrowed() {
    if !loopback_only("cors_answers_any_origin_by_default_and_only_the_listed_ones_when_narrowed") {
        return;
    }
    let daemon = Served::start_pipeline("whep", &["--cors-origin", "https://player.example"]);
    let allowed = daemon.head("OPTIONS", "/v1/whep", &["Origin: https://player.example"]);
    let lower = allowed.to_ascii_lowercase();
    assert!(
        lower.contains("access-control-allow-origin: https://player.example"),
        "{allowed}"
    );
    assert!(lower.contains("vary: origin"), "{allowed}");
    let other = daemon.head(
        "OPTIONS",
        "/v1/whep",
        &["Origin: https://elsewhere.example"],
    );
    assert!(
        !other
            .to_ascii_lowercase()
            .contains("access-control-allow-origin"),
        "{other}"
    );
    // Without a token the origin is all that guards the stream: an offer from a page of
    // another site is refused before it is read, a listed one's is read (and this empty
    // one refused as no SDP).
    let offer = |origin: &str| {
        daemon.head(
            "POST",
            "/v1/whep",
            &[origin, "Content-Type: application/sdp", "Content-Length: 0"],
        )
    };
    let foreign = offer("Origin: https://elsewhere.example");
    assert!(foreign.starts_with("HTTP/1.1 403"), "{foreign}");
    let listed = offer("Origin: https://player.example");
    assert!(listed.starts_with("HTTP/1.1 400"), "{listed}");
    // CORS is the WHEP endpoint's only: the control API stays same-origin.
    let say = daemon.head("OPTIONS", "/v1/say", &["Origin: https://player.example"]);
    assert!(say.starts_with("HTTP/1.1 405"), "{say}");
    assert!(
        !say.to_ascii_lowercase()
            .contains("access-control-allow-origin"),
        "{say}"
    );
    let (status, log) = daemon.stop();
    assert!(status.success(), "{log}");
}
