//! A `miketalk serve` child process on loopback for the daemon tests: started on a free
//! port with the small model into fakesink, driven over raw HTTP/1.1, stopped with SIGTERM.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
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
}

impl Served {
    pub fn start(extra: &[&str]) -> Served {
        Served::start_with_nofile(None, extra)
    }

    /// As `start`, with the daemon's open-file limit lowered to `nofile` (`ulimit -n`)
    /// when given: for the tests of what the server does once descriptors run out.
    pub fn start_with_nofile(nofile: Option<u32>, extra: &[&str]) -> Served {
        let port = free_port();
        let listen = format!("127.0.0.1:{port}");
        let mut args = vec![
            "serve",
            "--listen",
            &listen,
            "--pipeline",
            "fakesink",
            "--model",
            small_model().to_str().unwrap(),
        ];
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
        let child = command.args(&args).stderr(Stdio::piped()).spawn().unwrap();
        let served = Served { child, port };
        let deadline = Instant::now() + Duration::from_secs(30);
        while served.request("GET", "/healthz", b"").is_none() {
            assert!(Instant::now() < deadline, "the daemon did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
        served
    }

    /// One HTTP/1.1 request; the status code and body, or None if nothing answers.
    pub fn request(&self, method: &str, path: &str, body: &[u8]) -> Option<(u16, String)> {
        let mut stream = TcpStream::connect(("127.0.0.1", self.port)).ok()?;
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .ok()?;
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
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

    pub fn state(&self) -> String {
        self.json("GET", "/v1/status", "").1["state"]
            .as_str()
            .unwrap_or("")
            .to_owned()
    }

    pub fn stop(self) -> (std::process::ExitStatus, String) {
        let ok = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok);
        let out = self.child.wait_with_output().unwrap();
        (
            out.status,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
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
