//! WebRTC: the daemon's page in headless Chromium over WHEP, and the stream pushed over
//! WHIP into gst-plugins-rs's `whipserversrc`. Each test runs in a network namespace that
//! has only loopback (`common::netns`): no packet can reach any other address.

mod common;

use std::time::Duration;

use serde_json::Value;

use common::browser::Browser;
use common::netns::loopback_only;
use common::served::Served;

/// JavaScript for the tests, evaluated in the page: waits on the page's own frame count
/// (requestVideoFrameCallback) and samples the video through a canvas.
const HELPERS: &str = r#"
window.until = (done, ms) => new Promise((resolve) => {
  const t0 = performance.now();
  const look = () => {
    if (done()) resolve(true);
    else if (performance.now() - t0 > ms) resolve(false);
    else setTimeout(look, 20);
  };
  look();
});
window.grab = () => {
  const v = document.getElementById("face");
  const c = document.createElement("canvas");
  c.width = v.videoWidth; c.height = v.videoHeight;
  const g = c.getContext("2d", { willReadFrequently: true });
  g.drawImage(v, 0, 0);
  return { w: c.width, h: c.height, data: g.getImageData(0, 0, c.width, c.height).data };
};
// Where `b` differs from `a` by more than `threshold` in any channel: the count of such
// pixels in each third of the height, and their bounding box.
window.changes = (a, b, threshold) => {
  const thirds = [0, 0, 0];
  let box = null;
  for (let y = 0; y < a.h; y++) for (let x = 0; x < a.w; x++) {
    const i = 4 * (y * a.w + x);
    const d = Math.max(Math.abs(a.data[i] - b.data[i]), Math.abs(a.data[i + 1] - b.data[i + 1]),
                       Math.abs(a.data[i + 2] - b.data[i + 2]));
    if (d <= threshold) continue;
    thirds[Math.min(2, Math.floor(3 * y / a.h))]++;
    box = box ? [Math.min(box[0], x), Math.min(box[1], y), Math.max(box[2], x), Math.max(box[3], y)]
              : [x, y, x, y];
  }
  return { thirds, box };
};
// Posts `text` to /v1/say and follows the frames the page decodes: the time from the
// request to the first frame whose mouth differs from the resting face, and where it did.
window.speak = (text, ms) => new Promise(async (resolve) => {
  const v = document.getElementById("face");
  const rest = grab();
  const t0 = performance.now();
  const r = await fetch("/v1/say", { method: "POST", headers: { "Content-Type": "application/json" },
                                      body: JSON.stringify({ text }) });
  const follow = (now) => {
    const c = changes(rest, grab(), 40);
    if (c.thirds[1] + c.thirds[2] > 20) resolve({ status: r.status, ms: now - t0, ...c });
    else if (now - t0 > ms) resolve({ status: r.status, ms: null, ...c });
    else v.requestVideoFrameCallback(follow);
  };
  v.requestVideoFrameCallback(follow);
});
// The video frames decoded over `ms`, and the longest time none was, from the peer
// connection's statistics: a tab in the background decodes but does not render.
window.decoded = async () => {
  let n = 0;
  (await miketalk.pc.getStats()).forEach((s) => {
    if (s.type === "inbound-rtp" && s.kind === "video") n = s.framesDecoded;
  });
  return n;
};
window.watchFrames = (ms) => new Promise(async (resolve) => {
  const first = await decoded();
  let last = first, since = performance.now(), gap = 0;
  const t0 = since;
  const look = async () => {
    const n = await decoded(), now = performance.now();
    if (n > last) { gap = Math.max(gap, now - since); last = n; since = now; }
    if (now - t0 < ms) setTimeout(look, 50);
    else resolve({ frames: last - first, gap: Math.max(gap, now - since) });
  };
  look();
});
true
"#;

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
    let (status, log) = daemon.stop();
    assert!(status.success(), "{log}");
}
