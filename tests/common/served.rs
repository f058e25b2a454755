//! A `miketalk serve` child process on loopback for the daemon tests: started on a free
//! port with the small model into fakesink, driven over raw HTTP/1.1, stopped with SIGTERM.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The path of the small placeholder model.
pub fn small_model() -> &'static Path {
    super::small_model().1
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub struct Served {
    pub child: Child,
    pub port: u16,
    /// The address the requests go to: the one it listens on (loopback for all of them).
    pub ip: String,
    /// What the daemon has written on stderr so far, read as it comes.
    log: Arc<Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Served {
    /// `miketalk serve` with `extra` options, on a free port, into fakesink.
    pub fn start(extra: &[&str]) -> Served {
        Served::start_with(&[], extra)
    }

    /// The same with `global` options before `serve`.
    pub fn start_with(global: &[&str], extra: &[&str]) -> Served {
        Served::spawn(None, global, "fakesink", extra)
    }

    /// `miketalk serve` listening on `ip` (a free port on it), with `env` set, into
    /// fakesink.
    pub fn start_at(ip: &str, env: &[(&str, &std::ffi::OsStr)], extra: &[&str]) -> Served {
        Served::spawn_at(ip, env, None, &[], "fakesink", extra)
    }

    /// `miketalk serve --pipeline PIPELINE` with `extra` options, on a free port.
    pub fn start_pipeline(pipeline: &str, extra: &[&str]) -> Served {
        Served::spawn(None, &[], pipeline, extra)
    }

    /// As `start`, with the daemon's open-file limit lowered to `nofile` (`ulimit -n`)
    /// when given: for the tests of what the server does once descriptors run out.
    pub fn start_with_nofile(nofile: Option<u32>, extra: &[&str]) -> Served {
        Served::spawn(nofile, &[], "fakesink", extra)
    }

    fn spawn(nofile: Option<u32>, global: &[&str], pipeline: &str, extra: &[&str]) -> Served {
        Served::spawn_at("127.0.0.1", &[], nofile, global, pipeline, extra)
    }

    fn spawn_at(
        ip: &str,
        env: &[(&str, &std::ffi::OsStr)],
        nofile: Option<u32>,
        global: &[&str],
        pipeline: &str,
        extra: &[&str],
    ) -> Served {
        let port = free_port();
        let listen = format!("{ip}:{port}");
        let ip = if ip == "0.0.0.0" { "127.0.0.1" } else { ip };
        let model = small_model().to_str().unwrap();
        let mut args = global.to_vec();
        args.extend([
            "serve",
            "--listen",
            &listen,
            "--pipeline",
            pipeline,
            "--model",
            model,
        ]);
        args.extend_from_slice(extra);
        let binary = env!("CARGO_BIN_EXE_miketalk");
        let mut command = match nofile {
            None => Command::new(binary),
            Some(n) => {
                // exec keeps the pid, so stop()'s SIGTERM reaches the daemon itself.
                let mut sh = Command::new("sh");
                sh.arg("-c")
                    .arg(format!("ulimit -n {n} && exec \"$0\" \"$@\""))
                    .arg(binary);
                sh
            }
        };
        let mut child = command
            .envs(env.iter().copied())
            .args(&args)
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let log = Arc::new(Mutex::new(String::new()));
        let reader = {
            let (log, mut stderr) = (Arc::clone(&log), child.stderr.take().unwrap());
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = stderr.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    log.lock()
                        .unwrap()
                        .push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            })
        };
        let mut served = Served {
            child,
            port,
            ip: ip.to_owned(),
            log,
            reader: Some(reader),
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        while served.request("GET", "/healthz", b"").is_none() {
            if let Ok(Some(status)) = served.child.try_wait() {
                panic!(
                    "the daemon exited ({status}) before it came up: {}",
                    served.log()
                );
            }
            assert!(Instant::now() < deadline, "the daemon did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
        served
    }

    /// The daemon's stderr so far.
    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits until the daemon's stderr holds `needle`, for up to `limit`.
    pub fn wait_for_log(&self, needle: &str, limit: Duration) {
        let deadline = Instant::now() + limit;
        while !self.log().contains(needle) {
            assert!(
                Instant::now() < deadline,
                "no {needle:?} in {:?}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits until `GET /v1/status` satisfies `done`, for up to `limit`; the last status.
    pub fn wait_for_status(
        &self,
        what: &str,
        limit: Duration,
        done: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let deadline = Instant::now() + limit;
        loop {
            let status = self.json("GET", "/v1/status", "").1;
            if done(&status) {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: the status stayed {status}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends `signal` (a name kill(1) takes) to the daemon.
    pub fn signal(&self, signal: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{signal}"), &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{signal}");
    }

    /// Waits up to `limit` for the daemon to exit by itself; its status and stderr.
    pub fn wait_exit(mut self, limit: Duration) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + limit;
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("the daemon did not exit within {limit:?}: {}", self.log());
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        (status, self.log())
    }

    /// One HTTP/1.1 request; the status code and body, or None if nothing answers.
    pub fn request(&self, method: &str, path: &str, body: &[u8]) -> Option<(u16, String)> {
        self.request_as(method, path, "application/json", body)
    }

    /// A request without a body, with `headers` ("Name: value"); the response's head.
    pub fn head(&self, method: &str, path: &str, headers: &[&str]) -> String {
        let mut stream = TcpStream::connect((self.ip.as_str(), self.port)).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut request =
            format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
        for h in headers {
            request.push_str(h);
            request.push_str("\r\n");
        }
        request.push_str("\r\n");
        stream.write_all(request.as_bytes()).unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        response.split("\r\n\r\n").next().unwrap_or("").to_owned()
    }

    /// Sends a whole request without reading the answer; dropping the stream hangs up.
    pub fn send_only(
        &self,
        method: &str,
        path: &str,
        content_type: &str,
        body: &[u8],
    ) -> TcpStream {
        let mut stream = TcpStream::connect((self.ip.as_str(), self.port)).unwrap();
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: localhost\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\r\n",
            body.len()
        );
        stream.write_all(head.as_bytes()).unwrap();
        stream.write_all(body).unwrap();
        stream
    }

    /// One HTTP/1.1 request with a body of `content_type`; the status code and body.
    pub fn request_as(
        &self,
        method: &str,
        path: &str,
        content_type: &str,
        body: &[u8],
    ) -> Option<(u16, String)> {
        let mut stream = TcpStream::connect((self.ip.as_str(), self.port)).ok()?;
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .ok()?;
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\r\n",
            body.len()
        );
        stream.write_all(head.as_bytes()).ok()?;
        stream.write_all(body).ok()?;
        let mut response = String::new();
        stream.read_to_string(&mut response).ok()?;
        let code = response.split_whitespace().nth(1)?.parse().ok()?;
        let body = response.split("\r\n\r\n").nth(1).unwrap_or("").to_owned();
        Some((code, body))
    }

    pub fn json(&self, method: &str, path: &str, body: &str) -> (u16, serde_json::Value) {
        let (code, text) = self
            .request(method, path, body.as_bytes())
            .expect("an answer");
        (
            code,
            serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
        )
    }

    /// `curl -F` of `fields` (`name=value`, `name=@file`) to `/v1/say`, as a user posts a
    /// recording: the status and the JSON answered.
    pub fn post_form(&self, fields: &[String]) -> (u16, serde_json::Value) {
        let mut curl = Command::new("curl");
        curl.args(["-sS", "-o", "-", "-w", "\n%{http_code}"]);
        for field in fields {
            curl.arg("-F").arg(field);
        }
        let o = curl
            .arg(format!("http://{}:{}/v1/say", self.ip, self.port))
            .output()
            .expect("curl (scripts/setup.sh installs it)");
        let out = String::from_utf8_lossy(&o.stdout);
        let (body, code) = out.rsplit_once('\n').unwrap();
        let json = serde_json::from_str(body).unwrap_or(serde_json::Value::Null);
        (code.trim().parse().unwrap(), json)
    }

    pub fn state(&self) -> String {
        self.json("GET", "/v1/status", "").1["state"]
            .as_str()
            .unwrap_or("")
            .to_owned()
    }

    /// SIGTERM, then waits (up to a minute) for the exit; its status and stderr.
    pub fn stop(self) -> (std::process::ExitStatus, String) {
        self.signal("TERM");
        self.wait_exit(Duration::from_secs(60))
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        // A failed test must not leave its daemon running.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The frame count in the daemon's closing line ("stopped after N frames").
pub fn frames_said(stderr: &str) -> u64 {
    let rest = stderr
        .split("stopped after ")
        .nth(1)
        .expect("the closing line");
    rest.split_whitespace().next().unwrap().parse().unwrap()
}
