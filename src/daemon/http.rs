//! The control API: HTTP/1.1 with JSON, on loopback by default, served by hyper on a small
//! tokio runtime of its own so that no client (slow, stalled or one too many) holds up others.
//!
//! `POST /v1/say {"text", "interrupt"?, "voice"?}` → 202 `{"id"}`, or a recording as a
//! form (see [`super::upload`]) → 202 `{"id", "seconds", "warnings"}`; `POST /v1/interrupt`;
//! `GET /v1/status`; `GET /metrics` (Prometheus text); `GET /healthz` and `GET /`, the web
//! page (neither needs the token). With a WHEP sink (`--pipeline whep`): `POST /v1/whep`
//! (an SDP offer in, 201 with the answer and a `Location` out) and `DELETE` on that
//! location; these answer CORS preflights and send CORS headers, so that WHEP players on
//! other origins may connect where a token guards them (without one, only the daemon's page
//! and `--cors-origin` ones may). The query string is
//! ignored everywhere. Bad input gets a 4xx with a JSON
//! `{"error"}` and the stream plays on: a body over the limit 413, a body not in within
//! its time 408, invalid JSON or UTF-8 or a body not a JSON object 400, empty text 400, a
//! missing or wrong token 401 (with `WWW-Authenticate: Bearer`), an unknown path 404, a
//! wrong method 405 (with `Allow`), a full queue 429, a stopped speaker 503, and a
//! connection beyond `LIMITS.connections` 503 at once, then closed.
//!
//! What a web page of another site can make a browser send is refused, since without a
//! token any page the user visits could otherwise speak, or post a hostile recording: a
//! `Host` that names neither this daemon's address, `localhost` nor an allowed host 421 (a
//! DNS-rebinding page's requests carry its own name); a `POST` whose `Origin` is neither the
//! daemon's own nor a `--cors-origin` 403 (requests without `Origin`, as curl's, pass); a
//! text whose `Content-Type` is not `application/json` 415 (browsers send other types
//! across origins without asking first).

use std::convert::Infallible;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use http_body_util::Full;
use hyper::body::{Bytes, Incoming};
use hyper::header::{self, HeaderMap, HeaderValue};
use hyper::service::service_fn;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use serde::Deserialize;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::Semaphore;

use super::Control;
use super::reply::{Reply, closing, error, read_body, refusal, reply};
use crate::webrtc::whep::Whep;
use miketalk_core::input::truncated;

/// The largest request body taken.
pub const BODY_LIMIT: usize = 64 * 1024;

/// What any one client may take of the server, so that none can starve the others.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections served at once; beyond, a new one gets 503 and is closed.
    pub connections: usize,
    /// From a connection's opening, or its last response, to a whole request head: also
    /// how long an idle keep-alive connection is kept.
    pub head: Duration,
    /// For a whole request body, once its head is in.
    pub body: Duration,
    /// The longest a connection lives; then it is closed after its current exchange, so
    /// that one which never reads its responses gives its slot back.
    pub lifetime: Duration,
    /// How long to wait after a failed accept (out of descriptors, say) before the next.
    pub accept_backoff: Duration,
}

pub const LIMITS: Limits = Limits {
    connections: 256,
    head: Duration::from_secs(10),
    body: Duration::from_secs(10),
    lifetime: Duration::from_secs(300),
    accept_backoff: Duration::from_millis(100),
};

/// The route of a WHEP session's path, `/v1/whep/ID`.
const WHEP_SESSION: &str = "/v1/whep/{id}";

/// The most of a client's input (a path, a host, an origin, a voice) a reply echoes.
const ECHOED: usize = 80;

/// The page `GET /` serves: a WHEP player, a text box and the status, in one file.
const PAGE: &str = include_str!("page.html");

/// The route of `path`: itself, or `WHEP_SESSION` for a session's path.
fn route_of(path: &str) -> &str {
    match path.strip_prefix("/v1/whep/") {
        Some(id) if !id.is_empty() && !id.contains('/') => WHEP_SESSION,
        _ => path,
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SayBody {
    text: String,
    #[serde(default)]
    interrupt: bool,
    #[serde(default)]
    voice: Option<String>,
}

/// The bound address and the runtime that will serve it, made before the daemon starts so
/// that a taken address is an error at once.
pub struct Listener {
    runtime: tokio::runtime::Runtime,
    listener: tokio::net::TcpListener,
}

impl Listener {
    /// The address it listens on: the port the system chose, where port 0 was asked for.
    pub fn address(&self) -> Option<std::net::SocketAddr> {
        self.listener.local_addr().ok()
    }
}

/// Binds the control API; a clear error if the address is taken or not local.
pub fn bind(addr: &str) -> Result<Listener, String> {
    let fail = |e: std::io::Error| format!("can't listen on {addr}: {e}");
    let listener = std::net::TcpListener::bind(addr).map_err(fail)?;
    listener.set_nonblocking(true).map_err(fail)?;
    // One thread: every handler only looks at the daemon's state or queues a text, never
    // blocks, so one thread multiplexes every connection, and the daemon keeps its cores
    // for the stream.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(|e| format!("can't start the control API: {e}"))?;
    let listener = {
        let _context = runtime.enter();
        tokio::net::TcpListener::from_std(listener).map_err(fail)?
    };
    Ok(Listener { runtime, listener })
}

/// What the API serves, and how.
pub struct Api {
    pub control: Control,
    /// The voice the daemon speaks with, the only one `/v1/say` takes.
    pub voice: String,
    /// With a token (which a reload may change), every request but those of `/healthz`,
    /// `/` and CORS preflights must carry it as `Authorization: Bearer TOKEN`.
    pub token: Arc<RwLock<Option<String>>>,
    /// The WHEP viewers, when the pipeline has a WHEP sink.
    pub whep: Option<Arc<Whep>>,
    /// The origins whose pages may use the WHEP endpoint (empty: any), and `/v1/say` and
    /// `/v1/interrupt` besides the daemon's own.
    pub cors_origins: Vec<String>,
    /// What taking a recording needs.
    pub recordings: super::upload::Recordings,
    /// The address the API listens on, which `Host` may name.
    pub listen: std::net::SocketAddr,
    /// The other host names `Host` may name (`--allowed-host`), each `NAME` or `NAME:PORT`.
    pub allowed_hosts: Vec<String>,
}

/// What stops [`serve`]: `true` sent (or the sender dropped).
pub type Stop = tokio::sync::watch::Receiver<bool>;

/// A [`Stop`] and what sets it.
pub fn stop_channel() -> (tokio::sync::watch::Sender<bool>, Stop) {
    tokio::sync::watch::channel(false)
}

/// Serves `api` on `listener` until `stop` says so.
pub fn serve(listener: Listener, api: Api, mut stop: Stop) {
    let Listener { runtime, listener } = listener;
    let api = Arc::new(api);
    runtime.block_on(async {
        tokio::select! {
            () = accept(listener, api) => {}
            // An error: the sender is gone, and with it whoever could ask.
            _ = stop.wait_for(|stop| *stop) => {}
        }
    });
    // Dropping the runtime ends the connections still open: the daemon is stopping.
}

async fn accept(listener: tokio::net::TcpListener, api: Arc<Api>) {
    let slots = Arc::new(Semaphore::new(LIMITS.connections));
    let mut failing = false;
    loop {
        let stream = match listener.accept().await {
            Ok((stream, _)) => stream,
            Err(e) => {
                // Out of descriptors (EMFILE, ENFILE), or a client gone before it was taken
                // (ECONNABORTED): none is the listener's fault, so wait and take the next.
                // Once per burst: a flood of connections must not become a flood of logs.
                if !failing {
                    tracing::warn!(
                        "the control API can't accept a connection ({e}); retrying every {} ms",
                        LIMITS.accept_backoff.as_millis()
                    );
                    failing = true;
                }
                tokio::time::sleep(LIMITS.accept_backoff).await;
                continue;
            }
        };
        if std::mem::take(&mut failing) {
            tracing::info!("the control API accepts connections again");
        }
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            tokio::spawn(refuse_busy(stream));
            continue;
        };
        let api = Arc::clone(&api);
        tokio::spawn(async move {
            connection(stream, api).await;
            drop(slot);
        });
    }
}

async fn connection(stream: TcpStream, api: Arc<Api>) {
    let _ = stream.set_nodelay(true);
    let service = service_fn(move |request| {
        let api = Arc::clone(&api);
        async move { Ok::<_, Infallible>(route(&api, request).await) }
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(LIMITS.head);
    let connection = builder.serve_connection(TokioIo::new(stream), service);
    let mut connection = std::pin::pin!(connection);
    if tokio::time::timeout(LIMITS.lifetime, connection.as_mut())
        .await
        .is_err()
    {
        connection.as_mut().graceful_shutdown();
        let _ = tokio::time::timeout(LIMITS.head, connection).await;
    }
}

/// A connection beyond the limit: a 503 at once, without waiting for its request.
async fn refuse_busy(mut stream: TcpStream) {
    let body = json!({ "error": "too many connections: try again later" }).to_string();
    let response = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nRetry-After: 1\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        stream.write_all(response.as_bytes()).await?;
        stream.shutdown().await?;
        // Closing with the request unread would reset the connection, and the reset can
        // destroy the answer before the client reads it.
        let mut sink = [0u8; 4096];
        while stream.read(&mut sink).await? > 0 {}
        Ok::<_, std::io::Error>(())
    })
    .await;
}

async fn route(api: &Api, request: Request<Incoming>) -> Reply {
    let path = request.uri().path().to_owned();
    let whep = route_of(&path).starts_with("/v1/whep");
    let origin = request.headers().get(header::ORIGIN).cloned();
    let mut reply = answer(api, request, &path).await;
    if whep {
        cors(&mut reply, origin.as_ref(), &api.cors_origins);
    }
    reply
}

async fn answer(api: &Api, request: Request<Incoming>, path: &str) -> Reply {
    let host = request
        .headers()
        .get(header::HOST)
        .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned());
    if let Some(host) = &host
        && !host_allowed(host, api.listen, &api.allowed_hosts)
    {
        return refused(
            request.into_body(),
            StatusCode::MISDIRECTED_REQUEST,
            format!(
                "this daemon is not {:?}: name it by its address or localhost, or start it \
                 with --allowed-host for that name",
                truncated(host, ECHOED)
            ),
        )
        .await;
    }
    let open = matches!(path, "/healthz" | "/") || request.method() == Method::OPTIONS;
    if !open && !authorized(request.headers(), &api.token) {
        let mut reply = error(StatusCode::UNAUTHORIZED, "a valid bearer token is required");
        reply.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            HeaderValue::from_static("Bearer realm=\"miketalk\""),
        );
        return reply;
    }
    let control = &api.control;
    let route = route_of(path);
    let foreign = foreign_origin(request.headers(), api);
    match (request.method().as_str(), route) {
        ("GET", "/") => {
            let mut reply = Response::new(Full::new(Bytes::from_static(PAGE.as_bytes())));
            let headers = reply.headers_mut();
            headers.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/html; charset=utf-8"),
            );
            // Everything the page needs is in it, or same-origin.
            headers.insert(
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(
                    "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; \
                     connect-src 'self'; media-src 'self' blob:; img-src 'self' data:",
                ),
            );
            reply
        }
        ("GET", "/healthz") => reply(StatusCode::OK, json!({ "ok": true })),
        ("GET", "/metrics") => {
            let whep = api
                .whep
                .as_ref()
                .map(|w| (w.viewers() as u64, w.sessions()));
            let text = control.prometheus(whep);
            let mut reply = Response::new(Full::new(Bytes::from(text)));
            reply.headers_mut().insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static(super::METRICS_TYPE),
            );
            reply
        }
        ("GET", "/v1/status") => {
            let mut status = control.status();
            if let Some(whep) = &api.whep {
                status["viewers"] = whep.viewers().into();
                status["viewer_sessions"] = whep.sessions().into();
            }
            reply(StatusCode::OK, status)
        }
        // Without a token nothing else guards the stream: a page of another site may not
        // open viewers on it either (watching it, or filling --max-viewers).
        ("POST", "/v1/interrupt" | "/v1/say") | ("POST", "/v1/whep") | ("DELETE", WHEP_SESSION)
            if foreign.is_some()
                && (route != "/v1/whep" && route != WHEP_SESSION || !has_token(&api.token)) =>
        {
            let origin = foreign.unwrap_or_default();
            let message = format!(
                "a page of {:?} may not post here: only this daemon's page and --cors-origin \
                 ones may",
                truncated(&origin, ECHOED)
            );
            refused(request.into_body(), StatusCode::FORBIDDEN, message).await
        }
        ("POST", "/v1/interrupt") => {
            control.interrupt();
            reply(StatusCode::OK, json!({ "interrupted": true }))
        }
        ("POST", "/v1/say") if super::upload::is_form(request.headers()) => {
            let (head, body) = request.into_parts();
            super::upload::say(&api.recordings, &api.control, &head.headers, body).await
        }
        ("POST", "/v1/say") if !is_json(request.headers()) => {
            refused(
                request.into_body(),
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "a text is sent as Content-Type: application/json, a recording as \
                 multipart/form-data",
            )
            .await
        }
        ("POST", "/v1/say") => {
            match read_body(request.into_body(), BODY_LIMIT, LIMITS.body).await {
                Ok(bytes) => say(api, &bytes),
                Err(reply) => reply,
            }
        }
        ("OPTIONS", "/v1/whep" | WHEP_SESSION) => {
            let mut reply = Response::new(Full::new(Bytes::new()));
            *reply.status_mut() = StatusCode::NO_CONTENT;
            let headers = reply.headers_mut();
            headers.insert(header::ALLOW, HeaderValue::from_static(allowed(route)));
            if route == "/v1/whep" {
                headers.insert("accept-post", HeaderValue::from_static(SDP));
            }
            reply
        }
        ("POST", "/v1/whep") => {
            let Some(whep) = &api.whep else {
                return no_whep();
            };
            let sdp_given = request
                .headers()
                .get(header::CONTENT_TYPE)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.split(';').next())
                .is_some_and(|v| v.trim().eq_ignore_ascii_case(SDP));
            if !sdp_given {
                return closing(error(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "a WHEP offer is sent as Content-Type: application/sdp",
                ));
            }
            match read_body(request.into_body(), BODY_LIMIT, LIMITS.body).await {
                Ok(offer) => whep_offer(whep, &offer).await,
                Err(reply) => reply,
            }
        }
        ("DELETE", WHEP_SESSION) => {
            let Some(whep) = &api.whep else {
                return no_whep();
            };
            let id = path.trim_start_matches("/v1/whep/");
            if whep.end(id) {
                reply(StatusCode::OK, json!({ "ended": id }))
            } else {
                error(
                    StatusCode::NOT_FOUND,
                    format!("no WHEP session {}", truncated(id, ECHOED)),
                )
            }
        }
        _ => {
            let allow = allowed(route);
            if allow.is_empty() {
                return error(
                    StatusCode::NOT_FOUND,
                    format!("no such path {}", truncated(path, ECHOED)),
                );
            }
            let mut reply = error(StatusCode::METHOD_NOT_ALLOWED, "method not allowed");
            reply
                .headers_mut()
                .insert(header::ALLOW, HeaderValue::from_static(allow));
            reply
        }
    }
}

const SDP: &str = "application/sdp";

/// Whether the request's body is said to be JSON: browsers send `text/plain`, forms and
/// the like across origins without a preflight, but not `application/json`.
fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/json"))
}

/// The refusal `message` with `code`, once what came of the body is read (up to a limit,
/// for a short time): closing with it unread would reset the connection, and the reset can
/// destroy the answer before the client reads it.
async fn refused(body: Incoming, code: StatusCode, message: impl Into<String>) -> Reply {
    let _ = read_body(body, 0, Duration::from_secs(1)).await;
    closing(error(code, message))
}

/// Splits a `Host` header (or an origin's authority) into its host, lower case and without
/// IPv6 brackets, and its port if it has one.
fn split_host(authority: &str) -> (String, Option<&str>) {
    let authority = authority.trim();
    let (host, port) = match authority.strip_prefix('[') {
        Some(rest) => match rest.split_once(']') {
            Some((ip, after)) => (ip, after.strip_prefix(':')),
            None => (authority, None),
        },
        None => match authority.rsplit_once(':') {
            Some((host, port)) if port.bytes().all(|b| b.is_ascii_digit()) => (host, Some(port)),
            _ => (authority, None),
        },
    };
    (host.to_ascii_lowercase(), port.filter(|p| !p.is_empty()))
}

/// Whether a request's `Host` names this daemon: `localhost`, the address it listens on
/// (any address when it listens on all of them), or one of `allowed` (`NAME`, any port,
/// or `NAME:PORT`). A page that reached the daemon by rebinding its own name to the
/// daemon's address sends its own name. The port is not compared for `localhost` and
/// addresses (a tunnel or a forwarded port changes it; a rebinding page has neither).
fn host_allowed(host: &str, listen: std::net::SocketAddr, allowed: &[String]) -> bool {
    let (name, port) = split_host(host);
    if name == "localhost" {
        return true;
    }
    if let Ok(ip) = name.parse::<std::net::IpAddr>() {
        return ip == listen.ip() || listen.ip().is_unspecified();
    }
    allowed.iter().any(|a| {
        let (a_name, a_port) = split_host(a);
        a_name == name && (a_port.is_none() || a_port == port)
    })
}

/// The `Origin` of a request sent by a page that is not the daemon's own (whose
/// authority is the one the request's `Host` names, or the listen address) nor of a
/// `--cors-origin`; `None` for a request without `Origin`, which no browser sends across
/// origins.
fn foreign_origin(headers: &HeaderMap, api: &Api) -> Option<String> {
    let origin = headers.get(header::ORIGIN)?;
    let text = String::from_utf8_lossy(origin.as_bytes()).into_owned();
    if api
        .cors_origins
        .iter()
        .any(|o| o.as_bytes() == origin.as_bytes())
    {
        return None;
    }
    let authority = text
        .strip_prefix("http://")
        .map(|a| (a, "80"))
        .or_else(|| text.strip_prefix("https://").map(|a| (a, "443")));
    let Some((authority, default_port)) = authority else {
        return Some(text);
    };
    let normal = |a: &str| {
        let (host, port) = split_host(a);
        (host, port.unwrap_or(default_port).to_owned())
    };
    let theirs = normal(authority);
    let host = headers
        .get(header::HOST)
        .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned());
    let own = host.iter().any(|h| normal(h.as_str()) == theirs)
        || normal(api.listen.to_string().as_str()) == theirs;
    (!own).then_some(text)
}

/// The methods `route` answers, as an `Allow` header says them; empty for no route: what
/// tells a 405 (with `Allow`) from a 404. A new endpoint is a line here and an arm in
/// `answer`.
fn allowed(route: &str) -> &'static str {
    match route {
        "/" | "/healthz" | "/metrics" | "/v1/status" => "GET",
        "/v1/interrupt" | "/v1/say" => "POST",
        "/v1/whep" => "POST, OPTIONS",
        WHEP_SESSION => "DELETE, OPTIONS",
        _ => "",
    }
}

fn no_whep() -> Reply {
    error(
        StatusCode::NOT_FOUND,
        "this daemon serves no WHEP: start it with --pipeline whep",
    )
}

async fn whep_offer(whep: &Whep, offer: &[u8]) -> Reply {
    use crate::webrtc::whep::Refusal;
    match whep.offer(offer).await {
        Ok(answer) => {
            let mut reply = Response::new(Full::new(Bytes::from(answer.sdp)));
            *reply.status_mut() = StatusCode::CREATED;
            let headers = reply.headers_mut();
            headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(SDP));
            if let Ok(location) = HeaderValue::from_str(&format!("/v1/whep/{}", answer.id)) {
                headers.insert(header::LOCATION, location);
            }
            reply
        }
        Err(refused) => {
            let code = match refused {
                Refusal::Malformed(_) => StatusCode::BAD_REQUEST,
                Refusal::NoCommonCodec(_) | Refusal::TooLarge(_) | Refusal::Unanswerable(_) => {
                    StatusCode::UNPROCESSABLE_ENTITY
                }
                Refusal::Full(_) | Refusal::Late(_) => StatusCode::SERVICE_UNAVAILABLE,
            };
            error(code, refused.to_string())
        }
    }
}

/// The CORS headers of a WHEP reply to a request from `origin`: any origin, or one of
/// `origins` when they are given.
fn cors(reply: &mut Reply, origin: Option<&HeaderValue>, origins: &[String]) {
    let headers = reply.headers_mut();
    let allow = if origins.is_empty() {
        Some(HeaderValue::from_static("*"))
    } else {
        headers.insert(header::VARY, HeaderValue::from_static("Origin"));
        origin
            .filter(|o| origins.iter().any(|a| a.as_bytes() == o.as_bytes()))
            .cloned()
    };
    let Some(allow) = allow else { return };
    headers.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, allow);
    headers.insert(
        header::ACCESS_CONTROL_ALLOW_METHODS,
        HeaderValue::from_static("POST, DELETE, OPTIONS"),
    );
    headers.insert(
        header::ACCESS_CONTROL_ALLOW_HEADERS,
        HeaderValue::from_static("Authorization, Content-Type, If-Match"),
    );
    headers.insert(
        header::ACCESS_CONTROL_EXPOSE_HEADERS,
        HeaderValue::from_static("Location, ETag, Link, WWW-Authenticate"),
    );
    headers.insert(
        header::ACCESS_CONTROL_MAX_AGE,
        HeaderValue::from_static("86400"),
    );
}

fn say(api: &Api, bytes: &[u8]) -> Reply {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return error(StatusCode::BAD_REQUEST, "the body is not valid UTF-8");
    };
    let value: serde_json::Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => {
            return error(
                StatusCode::BAD_REQUEST,
                format!("the body is not JSON ({e})"),
            );
        }
    };
    // serde would take a struct from an array too (`["hi"]`): only an object is a say.
    if !value.is_object() {
        return error(
            StatusCode::BAD_REQUEST,
            "the body must be a JSON object: {\"text\": \"...\"}",
        );
    }
    let body = match SayBody::deserialize(value) {
        Ok(b) => b,
        Err(e) => {
            return error(
                StatusCode::BAD_REQUEST,
                format!("the body is not the JSON expected ({e})"),
            );
        }
    };
    if let Some(v) = body.voice.as_deref().filter(|v| *v != api.voice) {
        let voice = &api.voice;
        return error(
            StatusCode::BAD_REQUEST,
            format!(
                "this daemon speaks with {voice}, not {}",
                truncated(v, ECHOED)
            ),
        );
    }
    match api.control.say(body.text.as_str(), body.interrupt) {
        Ok(id) => reply(StatusCode::ACCEPTED, json!({ "id": id })),
        Err(refused) => {
            let (code, message) = refusal(&refused);
            error(code, message)
        }
    }
}

/// Whether a token guards the API.
fn has_token(token: &RwLock<Option<String>>) -> bool {
    token.read().unwrap_or_else(|e| e.into_inner()).is_some()
}

fn authorized(headers: &HeaderMap, token: &RwLock<Option<String>>) -> bool {
    let token = token.read().unwrap_or_else(|e| e.into_inner());
    let Some(token) = token.as_deref() else {
        return true;
    };
    headers.get_all(header::AUTHORIZATION).iter().any(|value| {
        std::str::from_utf8(value.as_bytes())
            .ok()
            .and_then(|v| v.trim().split_once(' '))
            // RFC 7235: the scheme is case-insensitive.
            .is_some_and(|(scheme, given)| {
                scheme.eq_ignore_ascii_case("bearer") && same(given.trim(), token)
            })
    })
}

/// Compares without stopping at the first difference, so that the time an answer takes
/// does not tell how much of a guessed token was right.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |differ, (x, y)| differ | (x ^ y))
            == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_host_names_the_daemon_by_its_address_localhost_or_an_allowed_name() {
        let loopback: std::net::SocketAddr = "127.0.0.1:8731".parse().unwrap();
        let allowed = ["proxy.example".to_owned(), "pinned.example:443".to_owned()];
        let ok = |host: &str| host_allowed(host, loopback, &allowed);
        for host in [
            "127.0.0.1:8731",
            "127.0.0.1",
            "localhost:8731",
            "LocalHost",
            "proxy.example:8080",
            "Proxy.Example",
            "pinned.example:443",
        ] {
            assert!(ok(host), "{host}");
        }
        for host in [
            "rebind.evil.example",
            "rebind.evil.example:8731",
            "127.0.0.2:8731",
            "[::1]:8731",
            "pinned.example:80",
            "localhost.evil.example",
            "",
        ] {
            assert!(!ok(host), "{host}");
        }
        let any: std::net::SocketAddr = "0.0.0.0:8731".parse().unwrap();
        assert!(host_allowed("192.168.1.5:8731", any, &[]));
        assert!(host_allowed("[fe80::1]:8731", any, &[]));
        assert!(!host_allowed("rebind.evil.example:8731", any, &[]));
        assert_eq!(split_host("[::1]:80"), ("::1".to_owned(), Some("80")));
        assert_eq!(split_host("Example.org"), ("example.org".to_owned(), None));
    }

    #[test]
    fn only_application_json_is_json() {
        let mut h = HeaderMap::new();
        assert!(!is_json(&h));
        for (value, json) in [
            ("application/json", true),
            ("Application/JSON; charset=utf-8", true),
            ("text/plain", false),
            ("application/x-www-form-urlencoded", false),
            ("application/jsonp", false),
        ] {
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static(value));
            assert_eq!(is_json(&h), json, "{value}");
        }
    }
}
