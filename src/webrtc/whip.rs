//! WHIP (the IETF's WebRTC-HTTP Ingestion Protocol) out: the stream's own offer, every ICE
//! candidate in it, posted to the endpoint; its answer taken; the session's resource
//! deleted when the stream stops. What goes wrong is told in one sentence that names the
//! endpoint and, where there is one, what to do.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::Ice;
use super::feed::Feed;
use super::sdp;
use super::session::{Event, Session};

/// How long the endpoint may take to accept a connection.
const CONNECT_WITHIN: Duration = Duration::from_secs(5);
/// How long it may take to answer the offer.
const ANSWER_WITHIN: Duration = Duration::from_secs(15);
/// How long ICE may take to gather the offer's candidates.
const GATHER_WITHIN: Duration = Duration::from_secs(10);
/// How long the resource's deletion may take when the stream stops.
const DELETE_WITHIN: Duration = Duration::from_secs(2);
/// The largest answer read.
const MOST_ANSWER_BYTES: u64 = 256 * 1024;

/// A stream pushed to a WHIP endpoint; dropped, it ends the session there.
pub struct Whip {
    _resource: Resource,
    _session: Session,
}

/// The session's resource at the endpoint, deleted when dropped.
struct Resource {
    agent: ureq::Agent,
    url: Option<String>,
    token: Option<String>,
}

impl Whip {
    /// Offers the stream of `feed` to `endpoint` (with `token` as its bearer token) and
    /// takes its answer; `failed` hears, in one sentence, why the session ended if it ends
    /// by itself later.
    pub fn start(
        feed: &Arc<Feed>,
        kinds: &[sdp::Kind],
        ice: &Ice,
        endpoint: &str,
        token: Option<&str>,
        failed: impl Fn(String) + Send + Sync + 'static,
    ) -> Result<Whip, String> {
        let sections = sdp::own_sections(kinds);
        let told = AtomicBool::new(false);
        let connected = Arc::new(AtomicBool::new(false));
        let url = endpoint.to_owned();
        // Where the offer's candidates are, once it is made.
        let hint = Arc::new(std::sync::Mutex::new(ice_hint(&ice.addresses)));
        let events = {
            let connected = Arc::clone(&connected);
            let hint = Arc::clone(&hint);
            move |event| match event {
                Event::Connected => connected.store(true, Ordering::SeqCst),
                Event::Gone(why) => {
                    if told.swap(true, Ordering::SeqCst) {
                        return;
                    }
                    let hint = if connected.load(Ordering::SeqCst) {
                        String::new()
                    } else {
                        hint.lock().map(|h| h.clone()).unwrap_or_default()
                    };
                    failed(format!("the WHIP session with {url} ended: {why}{hint}"));
                }
            }
        };
        let session = Session::new(feed, &sections, ice, events)
            .map_err(|why| format!("can't push to the WHIP endpoint {endpoint}: {why}"))?;
        let offer = session
            .offer(Instant::now() + GATHER_WITHIN)
            .map_err(|why| format!("can't push to the WHIP endpoint {endpoint}: {why}"))?;
        let offered = session.local_addresses();
        if !offered.is_empty()
            && let Ok(mut hint) = hint.lock()
        {
            *hint = ice_hint(&offered);
        }
        let agent = agent_within(ANSWER_WITHIN);
        let mut request = agent
            .post(endpoint)
            .header("Content-Type", "application/sdp");
        if let Some(token) = token {
            request = request.header("Authorization", format!("Bearer {token}"));
        }
        let mut response = request
            .send(offer.as_bytes())
            .map_err(|e| unreached(endpoint, &e))?;
        let status = response.status().as_u16();
        if !matches!(status, 200 | 201) {
            let hint = if matches!(status, 401 | 403) {
                " (its bearer token is whip_token in serve's --config file)"
            } else {
                ""
            };
            return Err(format!(
                "the WHIP endpoint {endpoint} refused the stream with HTTP {status}{hint}"
            ));
        }
        // Deleted from here on if anything fails.
        let resource = Resource {
            agent: agent_within(DELETE_WITHIN),
            url: response
                .headers()
                .get("location")
                .and_then(|l| l.to_str().ok())
                .map(|l| resolve(endpoint, l)),
            token: token.map(str::to_owned),
        };
        let answer = response
            .body_mut()
            .with_config()
            .limit(MOST_ANSWER_BYTES)
            .read_to_string()
            .map_err(|e| {
                format!("the WHIP endpoint {endpoint} took the offer but its answer could not be read: {e}")
            })?;
        session
            .accept(&answer, Instant::now() + ANSWER_WITHIN)
            .map_err(|why| {
                format!("the WHIP endpoint {endpoint} answered with what can't be used: {why}")
            })?;
        tracing::info!("pushing to the WHIP endpoint {endpoint}");
        Ok(Whip {
            _resource: resource,
            _session: session,
        })
    }
}

impl Drop for Resource {
    fn drop(&mut self) {
        let Some(resource) = &self.url else {
            return;
        };
        let mut request = self.agent.delete(resource);
        if let Some(token) = &self.token {
            request = request.header("Authorization", format!("Bearer {token}"));
        }
        if let Err(e) = request.call() {
            tracing::warn!("the WHIP resource {resource} was not deleted: {e}");
        }
    }
}

/// An HTTP client that gives up after `within`, reads every status as an answer, and
/// speaks TLS with the system's OpenSSL and its certificates.
fn agent_within(within: Duration) -> ureq::Agent {
    ureq::Agent::config_builder()
        .timeout_connect(Some(CONNECT_WITHIN.min(within)))
        .timeout_global(Some(within))
        .http_status_as_error(false)
        .tls_config(
            ureq::tls::TlsConfig::builder()
                .provider(ureq::tls::TlsProvider::NativeTls)
                .build(),
        )
        .build()
        .into()
}

/// What a failed request to `endpoint` says.
fn unreached(endpoint: &str, error: &ureq::Error) -> String {
    use ureq::Timeout as T;
    match error {
        ureq::Error::Timeout(T::Resolve | T::Connect) => format!(
            "the WHIP endpoint {endpoint} did not answer (nothing listens there, or it can't be reached)"
        ),
        ureq::Error::Timeout(_) => {
            format!("the WHIP endpoint {endpoint} took the offer but did not answer it in time")
        }
        ureq::Error::Io(_) | ureq::Error::HostNotFound | ureq::Error::ConnectionFailed => format!(
            "the WHIP endpoint {endpoint} did not answer (nothing listens there, or it can't be reached)"
        ),
        e => format!("the WHIP endpoint {endpoint} could not be asked: {e}"),
    }
}

/// Where ICE offered candidates (`addresses`), and what to change, told when a session
/// fails before it connects.
fn ice_hint(addresses: &[String]) -> String {
    let on = if addresses.is_empty() {
        "every address of this machine".to_owned()
    } else {
        addresses.join(", ")
    };
    format!(
        " (candidates were offered on {on}: give --ice-ip an address the endpoint can reach, or --stun/--turn)"
    )
}

/// `location` (a WHIP answer's Location header) as a URL: as it is when absolute, else
/// against `endpoint`.
fn resolve(endpoint: &str, location: &str) -> String {
    let scheme = location.split_once("://").map(|(s, _)| s);
    if scheme.is_some_and(|s| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
    }) {
        return location.to_owned();
    }
    let origin_end = endpoint
        .find("://")
        .and_then(|i| endpoint[i + 3..].find('/').map(|j| i + 3 + j))
        .unwrap_or(endpoint.len());
    if location.starts_with('/') {
        return format!("{}{location}", &endpoint[..origin_end]);
    }
    let base = endpoint[..endpoint
        .rfind('/')
        .filter(|i| *i >= origin_end)
        .unwrap_or(endpoint.len())]
        .to_owned();
    format!("{base}/{location}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_location_is_taken_as_it_is_or_against_the_endpoint() {
        let endpoint = "https://sfu.example:8443/whip/endpoint";
        assert_eq!(
            resolve(endpoint, "https://other.example/r/1"),
            "https://other.example/r/1"
        );
        assert_eq!(
            resolve(endpoint, "/whip/resource/7"),
            "https://sfu.example:8443/whip/resource/7"
        );
        assert_eq!(
            resolve(endpoint, "resource/7"),
            "https://sfu.example:8443/whip/resource/7"
        );
        assert_eq!(resolve("http://h:1", "r/2"), "http://h:1/r/2");
    }
}
