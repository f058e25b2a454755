//! The control API: HTTP/1.1 with JSON, on loopback by default.
//!
//! `POST /v1/say {"text", "interrupt"?}` → 202 `{"id"}`; `POST /v1/interrupt`;
//! `GET /v1/status`; `GET /healthz`. Bad input gets a 4xx with a message and the stream
//! plays on: a body over the limit 413, invalid JSON or UTF-8 400, empty text 400, a full
//! queue 429, an unknown path 404, a wrong method 405.

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Deserialize;
use serde_json::json;
use tiny_http::{Header, Method, Response, Server};

use super::{Control, Refusal};

/// The largest request body taken.
pub const BODY_LIMIT: usize = 64 * 1024;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SayBody {
    text: String,
    #[serde(default)]
    interrupt: bool,
    #[serde(default)]
    voice: Option<String>,
}

/// Serves `control` on `server` until `stop` is set. With a `token` (which a reload may
/// change), every request but `/healthz` must carry it as `Authorization: Bearer TOKEN`.
pub fn serve(
    server: &Server,
    control: &Control,
    voice: &str,
    token: &std::sync::RwLock<Option<String>>,
    stop: &AtomicBool,
) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(mut request)) = server.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        let is_metrics = request.url() == "/metrics" && request.method() == &Method::Get;
        let token = token.read().unwrap_or_else(|e| e.into_inner()).clone();
        let token = token.as_deref();
        if is_metrics && authorized(&request, token) {
            let header = Header::from_bytes("Content-Type", "text/plain; version=0.0.4")
                .expect("a valid header");
            let _ = request
                .respond(Response::from_string(control.prometheus()).with_header(header));
            continue;
        }
        let (code, body) = if request.url() != "/healthz" && !authorized(&request, token) {
            error(401, "a valid bearer token is required")
        } else {
            answer(&mut request, control, voice)
        };
        let header =
            Header::from_bytes("Content-Type", "application/json").expect("a valid header");
        let response = Response::from_string(body.to_string())
            .with_status_code(code)
            .with_header(header);
        let _ = request.respond(response);
    }
}

fn authorized(request: &tiny_http::Request, token: Option<&str>) -> bool {
    let Some(token) = token else { return true };
    request.headers().iter().any(|h| {
        h.field.equiv("Authorization")
            && h.value
                .as_str()
                .strip_prefix("Bearer ")
                .is_some_and(|t| t.trim() == token)
    })
}

fn error(code: u16, message: impl Into<String>) -> (u16, serde_json::Value) {
    (code, json!({ "error": message.into() }))
}

fn answer(
    request: &mut tiny_http::Request,
    control: &Control,
    voice: &str,
) -> (u16, serde_json::Value) {
    let path = request.url().split('?').next().unwrap_or("").to_owned();
    let method = request.method().clone();
    match (path.as_str(), method) {
        ("/healthz", Method::Get) => (200, json!({ "ok": true })),
        ("/v1/status", Method::Get) => (200, control.status()),
        ("/v1/interrupt", Method::Post) => {
            control.interrupt();
            (200, json!({ "interrupted": true }))
        }
        ("/v1/say", Method::Post) => {
            let mut bytes = Vec::new();
            let limit = BODY_LIMIT as u64 + 1;
            if request
                .as_reader()
                .take(limit)
                .read_to_end(&mut bytes)
                .is_err()
            {
                return error(400, "the request body could not be read");
            }
            if bytes.len() > BODY_LIMIT {
                return error(413, format!("the body is over {BODY_LIMIT} bytes"));
            }
            let Ok(text) = std::str::from_utf8(&bytes) else {
                return error(400, "the body is not valid UTF-8");
            };
            let body: SayBody = match serde_json::from_str(text) {
                Ok(b) => b,
                Err(e) => return error(400, format!("the body is not the JSON expected ({e})")),
            };
            if let Some(v) = body.voice.as_deref().filter(|v| *v != voice) {
                return error(400, format!("this daemon speaks with {voice}, not {v}"));
            }
            match control.say(&body.text, body.interrupt) {
                Ok(id) => (202, json!({ "id": id })),
                Err(Refusal::Empty) => error(400, "the text is empty: there is nothing to say"),
                Err(Refusal::QueueFull) => error(429, "the queue is full: try again later"),
                Err(Refusal::Unavailable) => error(503, "the speaker has stopped: restart the daemon"),
            }
        }
        ("/healthz" | "/v1/status" | "/v1/interrupt" | "/v1/say", _) => {
            error(405, "method not allowed")
        }
        _ => error(404, format!("no such path {path}")),
    }
}

/// Binds the control API; a clear error if the address is taken or not local.
pub fn bind(addr: &str) -> Result<Arc<Server>, String> {
    Server::http(addr)
        .map(Arc::new)
        .map_err(|e| format!("can't listen on {addr}: {e}"))
}
