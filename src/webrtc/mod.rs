//! WebRTC out of the live pipeline, on GStreamer's `webrtcbin`: `miketalkwebrtcsink`
//! ([`sink::WebrtcSink`]) takes the pipeline's one H.264 and Opus encoding and sends it to
//! each peer, a session in a pipeline of its own. Without a `whip-endpoint` its peers are
//! the WHEP viewers that post their offers to the control API ([`whep::Whep`]); with one, it
//! pushes the stream to that WHIP endpoint ([`whip::Whip`]). Every session takes its ICE
//! from [`Ice`]: no STUN or TURN server unless one is configured, and candidates only on
//! the addresses configured (loopback by default), so that nothing leaves the machine
//! unless asked to.

mod feed;
pub mod sdp;
mod session;
pub mod sink;
pub mod whep;
mod whip;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

/// The name of the WebRTC sink the control API serves WHEP viewers from.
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
    /// Has `sink` (a `miketalkwebrtcsink`) give its sessions this ICE.
    pub fn apply(&self, sink: &gst::Element) {
        if let Some(sink) = sink.downcast_ref::<sink::WebrtcSink>() {
            sink.set_ice(self.clone());
        }
    }

    /// Restricts the ICE agent of `webrtcbin` before it gathers, and gives it the servers.
    fn configure(&self, webrtcbin: &gst::Element) {
        if let Some(stun) = &self.stun {
            webrtcbin.set_property("stun-server", stun);
        }
        for turn in &self.turn {
            if !webrtcbin.emit_by_name::<bool>("add-turn-server", &[turn]) {
                tracing::warn!("webrtcbin refused the TURN server {turn}");
            }
        }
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

/// Gives `sink` the bearer token of its WHIP endpoint.
pub fn give_token(sink: &gst::Element, token: &str) {
    if sink.find_property("whip-token").is_some() {
        sink.set_property("whip-token", token);
    }
}

/// Registers `miketalkwebrtcsink` in this process (after `gst::init`; again is harmless).
pub fn register_static() -> Result<(), glib::BoolError> {
    static REGISTERED: std::sync::OnceLock<Result<(), glib::BoolError>> =
        std::sync::OnceLock::new();
    REGISTERED.get_or_init(sink::register).clone()
}

/// Whether `pipeline` has WebRTC sinks but libnice's elements, which come in a package of
/// their own, are not installed: webrtcbin would fail only once a session starts.
pub fn needs_nice(pipeline: &gst::Bin) -> bool {
    !sinks(pipeline).is_empty() && gst::ElementFactory::find("nicesrc").is_none()
}

/// Every `miketalkwebrtcsink` in `pipeline`.
pub fn sinks(pipeline: &gst::Bin) -> Vec<gst::Element> {
    pipeline
        .iterate_recurse()
        .into_iter()
        .filter_map(Result::ok)
        .filter(|e| e.is::<sink::WebrtcSink>())
        .collect()
}

/// The name the WebRTC sink has in the whip template.
pub const WHIP_SINK: &str = "whip";

/// What the WebRTC sink `element` reported (`message`), if it is one: its errors are
/// sentences already, which name the endpoint.
pub fn whip_failure(element: &str, message: &str) -> Option<String> {
    (element == WHIP_SINK).then(|| message.to_owned())
}
