//! The replies of the control API, and the reading of request bodies: what its routes and
//! its recording uploads share.

use std::time::Duration;

use http_body_util::{BodyExt, Full};
use hyper::body::{Bytes, Incoming};
use hyper::header::{self, HeaderValue};
use hyper::{Response, StatusCode};
use serde_json::json;

use super::Refusal;
use miketalk_core::input::truncated;

/// A reply of the API.
pub type Reply = Response<Full<Bytes>>;

/// A body over the limit is still read (and dropped) up to this much more: closing with it
/// unread would reset the connection, and the reset can destroy the 413 before the client
/// reads it.
const DRAIN_LIMIT: usize = 1024 * 1024;

/// The status and message of a refused text or recording.
pub fn refusal(refused: &Refusal) -> (StatusCode, &'static str) {
    match refused {
        Refusal::Empty => (
            StatusCode::BAD_REQUEST,
            "the text is empty: there is nothing to say",
        ),
        Refusal::QueueFull => (
            StatusCode::TOO_MANY_REQUESTS,
            "the queue is full: try again later",
        ),
        Refusal::Unavailable => (
            StatusCode::SERVICE_UNAVAILABLE,
            "the speaker has stopped: restart the daemon",
        ),
    }
}

/// The body's next data by `until` (frames without data, trailers, are passed over);
/// `None` at its end. Or the reply that ends the request: 408 saying `late()` when nothing
/// came in time, 400 when it could not be read.
pub async fn next_data(
    body: &mut Incoming,
    until: tokio::time::Instant,
    late: impl FnOnce() -> String,
) -> Result<Option<Bytes>, Reply> {
    loop {
        let frame = match tokio::time::timeout_at(until, body.frame()).await {
            Err(_) => return Err(closing(error(StatusCode::REQUEST_TIMEOUT, late()))),
            Ok(None) => return Ok(None),
            Ok(Some(Err(_))) => {
                return Err(closing(error(
                    StatusCode::BAD_REQUEST,
                    "the request body could not be read",
                )));
            }
            Ok(Some(Ok(frame))) => frame,
        };
        if let Ok(data) = frame.into_data() {
            return Ok(Some(data));
        }
    }
}

/// The whole body, of at most `limit` bytes, in `within` from now; or the reply that
/// refuses it.
pub async fn read_body(
    mut body: Incoming,
    limit: usize,
    within: Duration,
) -> Result<Vec<u8>, Reply> {
    let deadline = tokio::time::Instant::now() + within;
    let mut bytes = Vec::new();
    let mut seen = 0;
    let late = || format!("the body did not come within {} s", within.as_secs());
    while let Some(data) = next_data(&mut body, deadline, late).await? {
        seen += data.len();
        if seen <= limit {
            bytes.extend_from_slice(&data);
        } else if seen > limit + DRAIN_LIMIT {
            break;
        }
    }
    if seen > limit {
        let message = format!("the body is over {limit} bytes");
        return Err(closing(error(StatusCode::PAYLOAD_TOO_LARGE, message)));
    }
    Ok(bytes)
}

pub fn reply(code: StatusCode, body: serde_json::Value) -> Reply {
    let mut reply = Response::new(Full::new(Bytes::from(body.to_string())));
    *reply.status_mut() = code;
    reply.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    reply
}

/// A refusal with its one sentence; cut, should any echo of input in it have been left
/// uncut.
pub fn error(code: StatusCode, message: impl Into<String>) -> Reply {
    reply(code, json!({ "error": truncated(&message.into(), 1000) }))
}

/// A reply after which the connection is closed: what is left of its request is unknown.
pub fn closing(mut reply: Reply) -> Reply {
    reply
        .headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    reply
}
