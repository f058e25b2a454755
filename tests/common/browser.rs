//! Headless Chromium (Debian's `chromium`), driven over the DevTools protocol: each tab
//! is a WebSocket on which the tests evaluate JavaScript and await its promise.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::{Value, json};

pub struct Browser {
    child: Child,
    port: u16,
    _profile: tempfile::TempDir,
}

pub struct Tab {
    pub id: String,
    socket: tungstenite::WebSocket<TcpStream>,
    next: u64,
    /// The names of the events that came while a command waited for its reply.
    events: Vec<String>,
}

impl Browser {
    /// Starts Chromium with an empty profile, able to use WebRTC over loopback.
    pub fn start() -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let mut child = Command::new("chromium")
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-quic",
                "--autoplay-policy=no-user-gesture-required",
                // ICE candidates on 127.0.0.1, not hidden behind mDNS names.
                "--allow-loopback-in-peer-connection",
                "--disable-features=WebRtcHideLocalIpsWithMdns",
                // A tab in the background still renders and decodes.
                "--disable-background-timer-throttling",
                "--disable-renderer-backgrounding",
                "--disable-backgrounding-occluded-windows",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("chromium (scripts/setup.sh installs it)");
        let (tx, rx) = std::sync::mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(rest) = line.split("ws://127.0.0.1:").nth(1) {
                    let port = rest.split('/').next().and_then(|p| p.parse::<u16>().ok());
                    let _ = tx.send(port);
                }
            }
        });
        let port = rx
            .recv_timeout(Duration::from_secs(60))
            .ok()
            .flatten()
            .expect("chromium did not open its DevTools port");
        Browser {
            child,
            port,
            _profile: profile,
        }
    }

    /// A new tab on `url`, once its page has loaded.
    pub fn open(&self, url: &str) -> Tab {
        let target = self.http("PUT", "/json/new?about:blank");
        let id = target["id"].as_str().expect("a target id").to_owned();
        let ws = target["webSocketDebuggerUrl"]
            .as_str()
            .expect("a DevTools socket")
            .to_owned();
        let stream = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(120)))
            .unwrap();
        let (socket, _) = tungstenite::client(ws.as_str(), stream).expect("the tab's socket");
        let mut tab = Tab {
            id,
            socket,
            next: 0,
            events: Vec::new(),
        };
        // Navigating from here, so that what is evaluated next runs in the loaded page.
        tab.call("Page.enable", json!({}));
        let navigated = tab.call("Page.navigate", json!({ "url": url }));
        assert!(navigated.get("errorText").is_none(), "{url}: {navigated}");
        tab.wait_for("Page.loadEventFired");
        tab
    }

    /// Closes tab `id` as a user closing it would (its page gets `pagehide`).
    pub fn close(&self, id: &str) {
        self.http("GET", &format!("/json/close/{id}"));
    }

    fn http(&self, method: &str, path: &str) -> Value {
        let mut stream = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        write!(
            stream,
            "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        // DevTools keeps the connection open: read as much body as the head announces.
        let mut reader = BufReader::new(stream);
        let mut length = 0;
        loop {
            let mut line = String::new();
            if reader.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
                break;
            }
            if let Some((name, value)) = line.split_once(':')
                && name.eq_ignore_ascii_case("content-length")
            {
                length = value.trim().parse().unwrap_or(0);
            }
        }
        let mut body = vec![0u8; length];
        reader.read_exact(&mut body).unwrap();
        serde_json::from_slice(&body).unwrap_or(Value::Null)
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Tab {
    /// Evaluates `expression` in the page, awaiting it if it is a promise; its value.
    /// An exception fails the test with its text.
    pub fn eval(&mut self, expression: &str) -> Value {
        let params =
            json!({ "expression": expression, "awaitPromise": true, "returnByValue": true });
        let result = self.call("Runtime.evaluate", params);
        if let Some(e) = result.get("exceptionDetails") {
            panic!("the page threw: {e}");
        }
        result["result"]["value"].clone()
    }

    /// Sends DevTools command `method`; its result.
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        self.next += 1;
        let id = self.next;
        let command = json!({ "id": id, "method": method, "params": params });
        self.socket
            .send(tungstenite::Message::text(command.to_string()))
            .unwrap();
        loop {
            let reply = self.next_message();
            if let Some(event) = reply["method"].as_str() {
                self.events.push(event.to_owned());
            }
            if reply["id"].as_u64() != Some(id) {
                continue;
            }
            if let Some(e) = reply.get("error") {
                panic!("DevTools refused {method}: {e}");
            }
            return reply["result"].clone();
        }
    }

    /// Waits for DevTools event `name` (one that came already counts).
    fn wait_for(&mut self, name: &str) {
        if let Some(i) = self.events.iter().position(|e| e == name) {
            self.events.drain(..=i);
            return;
        }
        while self.next_message()["method"] != name {}
    }

    fn next_message(&mut self) -> Value {
        loop {
            let message = self.socket.read().expect("the tab's socket closed");
            if let Ok(text) = message.to_text()
                && let Ok(value) = serde_json::from_str::<Value>(text)
            {
                return value;
            }
        }
    }
}

/// JavaScript for the tests, evaluated in the page: waits on the page's own frame count
/// (requestVideoFrameCallback) and samples the video through a canvas.
pub const HELPERS: &str = r#"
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

/// Joins the stream as a WHEP player would, from a page of the daemon's origin: an offer
/// with all its candidates, the answer, and (with `connect`) until connected. The pc
/// joins `window.crowd`; the result is the POST's status.
pub const JOIN: &str = r#"
window.crowd = window.crowd || [];
window.join = async (connect) => {
  const pc = new RTCPeerConnection();
  pc.addTransceiver("video", { direction: "recvonly" });
  pc.addTransceiver("audio", { direction: "recvonly" });
  await pc.setLocalDescription(await pc.createOffer());
  await new Promise((done) => {
    if (pc.iceGatheringState === "complete") done();
    pc.onicegatheringstatechange = () => pc.iceGatheringState === "complete" && done();
    setTimeout(done, 3000);
  });
  // As a WHEP player does (and the page): a 503, busy, is tried again a second later.
  let r, answer;
  for (let tries = 0; tries < 30; tries++) {
    r = await fetch("/v1/whep", { method: "POST", headers: { "Content-Type": "application/sdp" },
                                  body: pc.localDescription.sdp });
    answer = await r.text();
    if (r.status !== 503) break;
    window.busy = (window.busy || 0) + 1;
    await until(() => false, 1000);
  }
  if (r.status !== 201 || !connect) { pc.close(); return r.status === 201 ? 201 : r.status + " " + answer; }
  await pc.setRemoteDescription({ type: "answer", sdp: answer });
  const ok = await until(() => pc.connectionState === "connected", 20000);
  crowd.push(pc);
  return ok ? 201 : "not connected";
};
window.offer = async () => {
  const pc = new RTCPeerConnection();
  pc.addTransceiver("video", { direction: "recvonly" });
  pc.addTransceiver("audio", { direction: "recvonly" });
  await pc.setLocalDescription(await pc.createOffer());
  const sdp = pc.localDescription.sdp;
  pc.close();
  return sdp;
};
true
"#;
