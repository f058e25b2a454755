//! One WebRTC peer of the stream, in a pipeline of its own: for each section an appsrc that
//! the sink's [`Feed`] pushes the encoded stream into, its payloader, and the peer's
//! `webrtcbin`. A pipeline per peer keeps a peer's failure (ICE, DTLS, a closed connection)
//! out of the stream's pipeline: it ends the session, never the stream. Every peer is sent
//! the one encoding, and runs on the stream's clock and base time, so that its RTP and
//! RTCP times are the stream's.

use std::sync::Arc;
use std::time::Instant;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_sdp as gst_sdp;
use gstreamer_webrtc as gst_webrtc;

use super::Ice;
use super::feed::{Feed, Tap};
use super::sdp::{Kind, Section};

/// What becomes of a session, told as it happens (from GStreamer's threads).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// Its connection is up: media flows.
    Connected,
    /// It is over, and why (its connection failed or closed, or its pipeline failed).
    Gone(String),
}

/// One peer: its pipeline, taken down when the session is dropped.
pub struct Session {
    pipeline: gst::Pipeline,
    webrtcbin: gst::Element,
    /// Each section's payloaded stream (its last element), by m-line.
    outputs: Vec<(Section, gst::Element)>,
    feed: Arc<Feed>,
    tap: u64,
}

impl Session {
    /// A session sending `sections` on the stream of `feed`, its ICE as `ice` has it,
    /// telling `events` what becomes of it; not yet negotiating.
    pub fn new(
        feed: &Arc<Feed>,
        sections: &[Section],
        ice: &Ice,
        events: impl Fn(Event) + Send + Sync + 'static,
    ) -> Result<Session, String> {
        let pipeline = gst::Pipeline::new();
        let webrtcbin = make("webrtcbin")?;
        webrtcbin.set_property_from_str("bundle-policy", "max-bundle");
        ice.configure(&webrtcbin);
        pipeline.add(&webrtcbin).map_err(|e| e.to_string())?;
        if let Some((clock, base_time)) = feed.clock() {
            pipeline.use_clock(Some(&clock));
            pipeline.set_base_time(base_time);
            pipeline.set_start_time(gst::ClockTime::NONE);
        }
        let mut sources = Tap::default();
        let mut outputs = Vec::new();
        for section in sections {
            let src = gst_app::AppSrc::builder()
                .format(gst::Format::Time)
                .is_live(true)
                .stream_type(gst_app::AppStreamType::Stream)
                .max_time(gst::ClockTime::SECOND)
                .leaky_type(gst_app::AppLeakyType::Downstream)
                .build();
            let pay = match section.kind {
                Kind::Video => {
                    let pay = make("rtph264pay")?;
                    pay.set_property("config-interval", -1i32);
                    pay.set_property_from_str("aggregate-mode", "zero-latency");
                    pay
                }
                Kind::Audio => make("rtpopuspay")?,
            };
            pay.set_property("pt", section.pt);
            let only = make("capsfilter")?;
            only.set_property(
                "caps",
                gst::Caps::builder("application/x-rtp")
                    .field("payload", section.pt as i32)
                    .build(),
            );
            pipeline
                .add_many([src.upcast_ref(), &pay, &only])
                .map_err(|e| e.to_string())?;
            gst::Element::link_many([src.upcast_ref(), &pay, &only]).map_err(|e| e.to_string())?;
            if section.kind == Kind::Video {
                // A viewer's picture-loss report, as webrtcbin turns it into an event:
                // the one encoder makes a key frame for every viewer.
                let feed = Arc::downgrade(feed);
                if let Some(pad) = src.static_pad("src") {
                    pad.add_probe(gst::PadProbeType::EVENT_UPSTREAM, move |_, info| {
                        if let Some(event) = info.event()
                            && is_key_unit_request(event)
                            && let Some(feed) = feed.upgrade()
                        {
                            feed.request_key_unit();
                        }
                        gst::PadProbeReturn::Ok
                    });
                }
            }
            sources.add(section.kind, src);
            outputs.push((section.clone(), only));
        }
        // A viewer that connects is sent a key frame at once, not at the next one due.
        let joined = Arc::downgrade(feed);
        let events = Arc::new(move |event: Event| {
            if event == Event::Connected
                && let Some(feed) = joined.upgrade()
            {
                feed.request_key_unit();
            }
            events(event);
        });
        watch(&webrtcbin, &pipeline, &events);
        if pipeline.set_state(gst::State::Ready).is_err() {
            let _ = pipeline.set_state(gst::State::Null);
            return Err("its webrtcbin would not start".to_owned());
        }
        let tap = feed.add(sources);
        Ok(Session {
            pipeline,
            webrtcbin,
            outputs,
            feed: Arc::clone(feed),
            tap,
        })
    }

    /// Answers `offer` (whose sections the session was made with), once ICE has gathered
    /// every candidate, by `deadline`.
    pub fn answer(&self, offer: gst_sdp::SDPMessage, deadline: Instant) -> Result<String, String> {
        let offer =
            gst_webrtc::WebRTCSessionDescription::new(gst_webrtc::WebRTCSDPType::Offer, offer);
        // The offer's transceivers first, so that each pad joins the one of its m-line.
        self.call("set-remote-description", Some(&offer), deadline)?;
        self.link()?;
        // Answered before the stream flows: from the codec preferences and the offer, not
        // from the payloader's caps, whose profile (x264's 42c0xx) the offer may not name.
        let answer = self.call("create-answer", None, deadline)?;
        let answer = description(&answer, "answer")?;
        for (section, _) in &self.outputs {
            let declined = answer
                .sdp()
                .media(section.mline)
                .is_none_or(|m| m.port() == 0);
            if declined {
                return Err(format!("webrtcbin declined its {}", section.kind.name()));
            }
        }
        self.call("set-local-description", Some(&answer), deadline)?;
        self.play()?;
        self.gathered(deadline)
    }

    /// The session's own offer of its sections, every ICE candidate in it, by `deadline`.
    pub fn offer(&self, deadline: Instant) -> Result<String, String> {
        self.link()?;
        self.play()?;
        // The offer tells the stream's own profile and parameter sets, which webrtcbin
        // takes from its pads' caps: the first buffers must have reached it.
        self.negotiated(deadline)?;
        let offer = self.call("create-offer", None, deadline)?;
        let offer = description(&offer, "offer")?;
        self.call("set-local-description", Some(&offer), deadline)?;
        self.gathered(deadline)
    }

    /// Takes the peer's `answer` to the session's offer.
    pub fn accept(&self, answer: &str, deadline: Instant) -> Result<(), String> {
        let sdp = gst_sdp::SDPMessage::parse_buffer(answer.as_bytes())
            .map_err(|_| "its answer is not SDP".to_owned())?;
        let answer =
            gst_webrtc::WebRTCSessionDescription::new(gst_webrtc::WebRTCSDPType::Answer, sdp);
        self.call("set-remote-description", Some(&answer), deadline)
            .map(drop)
    }

    /// The addresses the session offered candidates on (to tell when ICE fails).
    pub fn local_addresses(&self) -> Vec<String> {
        let Some(local) = self
            .webrtcbin
            .property::<Option<gst_webrtc::WebRTCSessionDescription>>("local-description")
        else {
            return Vec::new();
        };
        let mut addresses: Vec<String> = local
            .sdp()
            .medias()
            .flat_map(|m| m.attributes().filter(|a| a.key() == "candidate"))
            .filter_map(|a| a.value()?.split_whitespace().nth(4).map(str::to_owned))
            .collect();
        addresses.sort();
        addresses.dedup();
        addresses
    }

    /// Links each section's payloader to the webrtcbin pad of its m-line, and has the pad's
    /// transceiver send that section's codec, and only send.
    fn link(&self) -> Result<(), String> {
        for (section, output) in &self.outputs {
            let pad = self
                .webrtcbin
                .request_pad_simple(&format!("sink_{}", section.mline))
                .ok_or_else(|| format!("webrtcbin gave no pad for section {}", section.mline))?;
            let transceiver = pad
                .property::<Option<gst_webrtc::WebRTCRTPTransceiver>>("transceiver")
                .ok_or_else(|| {
                    format!(
                        "webrtcbin's pad for section {} has no transceiver",
                        section.mline
                    )
                })?;
            transceiver.set_property(
                "direction",
                gst_webrtc::WebRTCRTPTransceiverDirection::Sendonly,
            );
            transceiver.set_property("codec-preferences", &section.caps);
            output
                .static_pad("src")
                .ok_or("a capsfilter without its pad")?
                .link(&pad)
                .map_err(|e| format!("its {} would not link: {e:?}", section.kind.name()))?;
        }
        Ok(())
    }

    /// Waits until every webrtcbin sink pad has caps, until `deadline`.
    fn negotiated(&self, deadline: Instant) -> Result<(), String> {
        let pads = self.webrtcbin.sink_pads();
        let (tx, rx) = crossbeam_channel::unbounded::<()>();
        let handlers: Vec<_> = pads
            .iter()
            .map(|pad| {
                let tx = tx.clone();
                (
                    pad,
                    pad.connect_notify(Some("caps"), move |_, _| {
                        let _ = tx.send(());
                    }),
                )
            })
            .collect();
        let result = loop {
            if pads.iter().all(|p| p.current_caps().is_some()) {
                break Ok(());
            }
            if rx.recv_deadline(deadline).is_err() {
                break Err("the stream did not reach webrtcbin in time".to_owned());
            }
        };
        for (pad, handler) in handlers {
            pad.disconnect(handler);
        }
        result
    }

    fn play(&self) -> Result<(), String> {
        self.pipeline
            .set_state(gst::State::Playing)
            .map_err(|_| "its pipeline would not play".to_owned())?;
        // Nothing in it prerolls, so nothing else has its sinks learn the latency, and
        // rtpsession can't stamp its sender reports without it.
        let _ = self.pipeline.recalculate_latency();
        Ok(())
    }

    /// Emits the webrtcbin action `signal` (with `description`, for the ones that take
    /// one) and waits for its promise's reply until `deadline`.
    fn call(
        &self,
        signal: &str,
        description: Option<&gst_webrtc::WebRTCSessionDescription>,
        deadline: Instant,
    ) -> Result<Option<gst::Structure>, String> {
        let (tx, rx) = crossbeam_channel::bounded(1);
        let promise = gst::Promise::with_change_func(move |reply| {
            let _ = tx.send(match reply {
                Ok(reply) => Ok(reply.map(ToOwned::to_owned)),
                Err(_) => Err("webrtcbin stopped before it answered".to_owned()),
            });
        });
        match description {
            Some(d) => self.webrtcbin.emit_by_name::<()>(signal, &[d, &promise]),
            None => self
                .webrtcbin
                .emit_by_name::<()>(signal, &[&None::<gst::Structure>, &promise]),
        }
        let reply = rx
            .recv_deadline(deadline)
            .map_err(|_| format!("webrtcbin did not {signal} in time"))??;
        if let Some(error) = reply
            .as_ref()
            .and_then(|r| r.get::<glib::Error>("error").ok())
        {
            return Err(format!("{signal}: {}", error.message()));
        }
        Ok(reply)
    }

    /// The local description once ICE has gathered every candidate, by `deadline`.
    fn gathered(&self, deadline: Instant) -> Result<String, String> {
        use gst_webrtc::WebRTCICEGatheringState as G;
        let (tx, rx) = crossbeam_channel::bounded::<()>(1);
        let handler = self
            .webrtcbin
            .connect_notify(Some("ice-gathering-state"), move |w, _| {
                if w.property::<G>("ice-gathering-state") == G::Complete {
                    let _ = tx.try_send(());
                }
            });
        let complete = self.webrtcbin.property::<G>("ice-gathering-state") == G::Complete
            || rx.recv_deadline(deadline).is_ok();
        self.webrtcbin.disconnect(handler);
        if !complete {
            return Err("ICE did not gather its candidates in time".into());
        }
        self.webrtcbin
            .property::<Option<gst_webrtc::WebRTCSessionDescription>>("local-description")
            .and_then(|d| d.sdp().as_text().ok())
            .ok_or_else(|| "webrtcbin has no local description".into())
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.feed.remove(self.tap);
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

use gstreamer::glib;

fn make(factory: &str) -> Result<gst::Element, String> {
    gst::ElementFactory::make(factory)
        .build()
        .map_err(|_| format!("GStreamer has no {factory}"))
}

/// The description in a create-offer or create-answer reply.
fn description(
    reply: &Option<gst::Structure>,
    field: &str,
) -> Result<gst_webrtc::WebRTCSessionDescription, String> {
    reply
        .as_ref()
        .and_then(|r| r.get::<gst_webrtc::WebRTCSessionDescription>(field).ok())
        .ok_or_else(|| format!("webrtcbin made no {field}"))
}

/// Whether `event` asks the encoder for a key frame (`GstForceKeyUnit`, as rtpsession sends
/// it for a peer's PLI or FIR).
fn is_key_unit_request(event: &gst::EventRef) -> bool {
    event.type_() == gst::EventType::CustomUpstream
        && event
            .structure()
            .is_some_and(|s| s.name() == "GstForceKeyUnit")
}

/// Tells `events` when the session connects, fails or closes, and when its pipeline fails.
fn watch(
    webrtcbin: &gst::Element,
    pipeline: &gst::Pipeline,
    events: &Arc<impl Fn(Event) + Send + Sync + 'static>,
) {
    let told = Arc::clone(events);
    webrtcbin.connect_notify(Some("connection-state"), move |w, _| {
        use gst_webrtc::WebRTCPeerConnectionState as S;
        match w.property::<S>("connection-state") {
            S::Connected => told(Event::Connected),
            S::Failed => told(Event::Gone("its connection failed".into())),
            S::Closed => told(Event::Gone("its connection closed".into())),
            _ => {}
        }
    });
    let told = Arc::clone(events);
    webrtcbin.connect_notify(Some("ice-connection-state"), move |w, _| {
        use gst_webrtc::WebRTCICEConnectionState as S;
        if w.property::<S>("ice-connection-state") == S::Failed {
            told(Event::Gone("ICE found no path to it".into()));
        }
    });
    if let Some(bus) = pipeline.bus() {
        let told = Arc::clone(events);
        bus.set_sync_handler(move |_, message| {
            if let gst::MessageView::Error(e) = message.view() {
                told(Event::Gone(e.error().message().to_owned()));
            }
            gst::BusSyncReply::Drop
        });
    }
}
