//! WebRTC out of the live pipeline: gst-plugins-rs's `webrtcsink` family, registered in
//! this process. `whep` serves viewers that post their offers to the control API
//! ([`whep::Whep`]); `whipclientsink` pushes the stream to a WHIP endpoint. Both send the
//! one H.264 and Opus encoding the pipeline makes, and both take their ICE from [`Ice`]:
//! no STUN or TURN server unless one is configured, and candidates only on the addresses
//! configured (loopback by default), so that nothing leaves the machine unless asked to.

pub mod whep;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

/// The name of the `webrtcsink` the control API serves WHEP viewers from.
pub const WHEP_SINK: &str = "whep";

/// Where ICE may find candidates, and the servers it may ask.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ice {
    /// The local addresses candidates are gathered on; empty: every address the machine has.
    pub addresses: Vec<String>,
    /// A STUN server (`stun://HOST:PORT`) for the address a NAT maps to.
    pub stun: Option<String>,
    /// TURN servers (`turn://USER:PASSWORD@HOST:PORT`, or `turns://` over TLS) to relay
    /// through when no direct path exists.
    pub turn: Vec<String>,
    /// The UDP ports candidates take (a firewall's opening), or any.
    pub ports: Option<(u16, u16)>,
}

impl Default for Ice {
    fn default() -> Self {
        Ice {
            addresses: vec!["127.0.0.1".into()],
            stun: None,
            turn: Vec::new(),
            ports: None,
        }
    }
}

impl Ice {
    /// Sets `sink` (a `webrtcsink`, `whipclientsink` or any of their kind) to gather ICE as
    /// configured: the servers now, the addresses on each session's webrtcbin as it comes.
    pub fn apply(&self, sink: &gst::Element) {
        // webrtcsink asks a public STUN server by default: only the configured one, or none.
        sink.set_property("stun-server", self.stun.as_deref());
        let turn: Vec<glib::SendValue> = self.turn.iter().map(|t| t.to_send_value()).collect();
        sink.set_property("turn-servers", gst::Array::new(turn));
        // The one encoding serves every session: there is no encoder to slow for one.
        sink.set_property_from_str("congestion-control", "disabled");
        let ice = self.clone();
        sink.connect("consumer-added", false, move |args| {
            if let Ok(webrtcbin) = args[2].get::<gst::Element>() {
                ice.configure(&webrtcbin);
            }
            None
        });
    }

    /// Restricts the ICE agent of `webrtcbin` before it gathers.
    fn configure(&self, webrtcbin: &gst::Element) {
        let agent = webrtcbin.property::<gst::Object>("ice-agent");
        for address in &self.addresses {
            if !agent.emit_by_name::<bool>("add-local-ip-address", &[address]) {
                tracing::warn!("ICE can't gather on {address}");
            }
        }
        if let Some((min, max)) = self.ports {
            agent.set_property("min-rtp-port", u32::from(min));
            agent.set_property("max-rtp-port", u32::from(max));
        }
        // libnice's keepalives are indications no one answers: a viewer gone without a
        // word would stay connected for ever. Binding requests as keepalives time out, and
        // the session fails, which ends it.
        if agent.find_property("agent").is_some() {
            let nice = agent.property::<glib::Object>("agent");
            if nice.find_property("keepalive-conncheck").is_some() {
                nice.set_property("keepalive-conncheck", true);
            }
        }
    }
}

/// Gives `sink`'s signaller the bearer token of its endpoint, if it takes one (WHIP's does).
pub fn give_token(sink: &gst::Element, token: &str) {
    if let Some(proxy) = sink.dynamic_cast_ref::<gst::ChildProxy>()
        && let Some(signaller) = proxy.child_by_name("signaller")
        && signaller.find_property("auth-token").is_some()
    {
        signaller.set_property("auth-token", token);
    }
}

/// Registers gst-plugins-rs's WebRTC elements in this process (after `gst::init`; again
/// is harmless).
pub fn register_static() -> Result<(), glib::BoolError> {
    static REGISTERED: std::sync::OnceLock<Result<(), glib::BoolError>> =
        std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(gstrswebrtc::plugin_register_static)
        .clone()
}

/// Whether `pipeline` has WebRTC sinks but libnice's elements, which come in a package of
/// their own, are not installed: webrtcbin would fail only once a session starts.
pub fn needs_nice(pipeline: &gst::Bin) -> bool {
    !sinks(pipeline).is_empty() && gst::ElementFactory::find("nicesrc").is_none()
}

/// Every sink of the `webrtcsink` family in `pipeline` (whep, whipclientsink, ...).
pub fn sinks(pipeline: &gst::Bin) -> Vec<gst::Element> {
    pipeline
        .iterate_recurse()
        .into_iter()
        .filter_map(Result::ok)
        .filter(|e| e.is::<gstrswebrtc::webrtcsink::BaseWebRTCSink>())
        .collect()
}

/// The element name `whipclientsink` has in the whip template.
pub const WHIP_SINK: &str = "whip";

/// A failed push to the WHIP endpoint `url` told in one sentence, or None if what `element`
/// reported (`message`) is not one. whipclientsink reports an endpoint's refusal or silence as a generic GStreamer
/// stream error with the signaller's words in its debug text, which name neither the
/// endpoint nor what to do.
pub fn whip_failure(element: &str, message: &str, url: &str) -> Option<String> {
    if element != WHIP_SINK || !message.contains("Signalling error") {
        return None;
    }
    // "Unexpected response: 401 - <body>": the status an endpoint answered the offer with.
    if let Some(rest) = message.split("Unexpected response: ").nth(1) {
        let status = rest.split_whitespace().next().unwrap_or(rest);
        let hint = if status.starts_with("401") || status.starts_with("403") {
            " (its bearer token is whip_token in serve's --config file)"
        } else {
            ""
        };
        return Some(format!(
            "the WHIP endpoint {url} refused the stream with HTTP {status}{hint}"
        ));
    }
    // The connection taken, the offer read, no answer within the signaller's timeout
    // (its `timeout`, 15 s unless changed).
    if message.contains("Request timeout") {
        return Some(format!(
            "the WHIP endpoint {url} took the offer but did not answer it in time"
        ));
    }
    // reqwest's "error sending request": refused or unreachable.
    if message.contains("error sending request") {
        return Some(format!(
            "the WHIP endpoint {url} did not answer (nothing listens there, or it can't be reached)"
        ));
    }
    let said = message
        .split("Signalling error: ")
        .nth(1)
        .unwrap_or(message);
    Some(format!(
        "pushing to the WHIP endpoint {url} failed: {}",
        said.trim_end_matches(')').trim_start_matches("Error: ")
    ))
}
