//! `miketalkwebrtcsink`: the end of a pipeline that sends its one H.264 and Opus encoding
//! (request pads `video_%u` and `audio_%u`, one of each) to WebRTC peers. With
//! `whip-endpoint` it pushes the stream to that WHIP endpoint from the moment it plays;
//! without, it sends it to the WHEP viewers the daemon's control API answers
//! (`whep::Whep`). Every peer is a session of its own (`session::Session`).

use std::sync::Arc;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer::subclass::prelude::*;

use super::Ice;
use super::feed::Feed;

glib::wrapper! {
    /// See the module's documentation.
    pub struct WebrtcSink(ObjectSubclass<imp::WebrtcSink>)
        @extends gst::Bin, gst::Element, gst::Object,
        @implements gst::ChildProxy;
}

impl WebrtcSink {
    /// The encoded streams and the sessions they go to.
    pub fn feed(&self) -> Arc<Feed> {
        self.imp().feed()
    }

    /// Where its sessions gather ICE candidates, and the servers they ask.
    pub fn set_ice(&self, ice: Ice) {
        *imp::lock(&self.imp().ice) = ice;
    }

    pub fn ice(&self) -> Ice {
        imp::lock(&self.imp().ice).clone()
    }
}

/// Registers the element in this process, under `miketalkwebrtcsink`.
pub fn register() -> Result<(), glib::BoolError> {
    gst::Element::register(
        None,
        "miketalkwebrtcsink",
        gst::Rank::NONE,
        WebrtcSink::static_type(),
    )
}

mod imp {
    use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

    use gstreamer as gst;
    use gstreamer::glib;
    use gstreamer::prelude::*;
    use gstreamer::subclass::prelude::*;
    use gstreamer_app as gst_app;

    use super::super::Ice;
    use super::super::feed::Feed;
    use super::super::sdp::Kind;
    use super::super::whip::Whip;

    pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
        m.lock().unwrap_or_else(|e| e.into_inner())
    }

    #[derive(Default)]
    pub struct WebrtcSink {
        feed: OnceLock<Arc<Feed>>,
        pub(super) ice: Mutex<Ice>,
        endpoint: Mutex<Option<String>>,
        token: Mutex<Option<String>>,
        /// The WHIP session, once the stream plays (and its endpoint answered).
        whip: Arc<Mutex<Whipping>>,
    }

    /// The WHIP session and which start it is of: a start whose stream stopped before it
    /// was set up is not the current one, and takes itself down without a word.
    #[derive(Default)]
    struct Whipping {
        start: u64,
        running: bool,
        whip: Option<Whip>,
    }

    impl WebrtcSink {
        pub fn feed(&self) -> Arc<Feed> {
            Arc::clone(
                self.feed
                    .get_or_init(|| Arc::new(Feed::new(self.obj().upcast_ref()))),
            )
        }

        /// Pushes to the WHIP endpoint, on a thread of its own: what fails is posted as
        /// the element's error, in one sentence that names the endpoint.
        fn start_whip(&self, endpoint: String) {
            let feed = self.feed();
            let ice = lock(&self.ice).clone();
            let token = lock(&self.token).clone();
            let kinds: Vec<Kind> = [Kind::Video, Kind::Audio]
                .into_iter()
                .filter(|k| self.obj().static_pad(&format!("{}_0", k.name())).is_some())
                .collect();
            let slot = Arc::clone(&self.whip);
            let start = {
                let mut whipping = lock(&slot);
                whipping.start += 1;
                whipping.running = true;
                whipping.start
            };
            let current = {
                let slot = Arc::downgrade(&slot);
                move || {
                    slot.upgrade().is_some_and(|s| {
                        let whipping = lock(&s);
                        whipping.running && whipping.start == start
                    })
                }
            };
            let element = self.obj().downgrade();
            let failed = {
                let current = current.clone();
                move |sentence: String| {
                    if current()
                        && let Some(element) = element.upgrade()
                    {
                        element.post_error_message(gst::error_msg!(
                            gst::ResourceError::Failed,
                            ["{}", sentence]
                        ));
                    }
                }
            };
            std::thread::Builder::new()
                .name("whip".into())
                .spawn(move || {
                    let started = Whip::start(
                        &feed,
                        &kinds,
                        &ice,
                        &endpoint,
                        token.as_deref(),
                        failed.clone(),
                    );
                    match started {
                        Ok(whip) => {
                            let mut whipping = lock(&slot);
                            if whipping.running && whipping.start == start {
                                whipping.whip = Some(whip);
                            } else {
                                // Stopped meanwhile: its resource deleted, off the lock.
                                drop(whipping);
                                drop(whip);
                            }
                        }
                        Err(sentence) => failed(sentence),
                    }
                })
                .expect("a thread");
        }

        /// Has the appsinks hand buffers on at their time when the stream is not live (a
        /// `say` to WHIP), as a network sink syncing to the clock does; a live stream
        /// comes at its pace already, and each buffer goes on as it comes.
        fn pace_unless_live(&self) {
            for child in self.obj().children() {
                let Some(sink) = child.downcast_ref::<gst_app::AppSink>() else {
                    continue;
                };
                let mut query = gst::query::Latency::new();
                let live = sink
                    .static_pad("sink")
                    .is_some_and(|pad| pad.peer_query(&mut query))
                    && query.result().0;
                sink.set_sync(!live);
            }
        }
    }

    #[glib::object_subclass]
    impl ObjectSubclass for WebrtcSink {
        const NAME: &'static str = "MiketalkWebrtcSink";
        type Type = super::WebrtcSink;
        type ParentType = gst::Bin;
    }

    impl ObjectImpl for WebrtcSink {
        fn properties() -> &'static [glib::ParamSpec] {
            static PROPERTIES: std::sync::LazyLock<Vec<glib::ParamSpec>> = std::sync::LazyLock::new(
                || {
                    vec![
                        glib::ParamSpecString::builder("whip-endpoint")
                            .nick("WHIP endpoint")
                            .blurb("The WHIP endpoint (http:// or https://) to push the stream to; none: serve WHEP viewers")
                            .mutable_ready()
                            .build(),
                        glib::ParamSpecString::builder("whip-token")
                            .nick("WHIP bearer token")
                            .blurb("The bearer token the WHIP endpoint wants, if any")
                            .write_only()
                            .mutable_ready()
                            .build(),
                    ]
                },
            );
            PROPERTIES.as_ref()
        }

        fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
            let text = value.get::<Option<String>>().unwrap_or_default();
            match pspec.name() {
                "whip-endpoint" => *lock(&self.endpoint) = text,
                "whip-token" => *lock(&self.token) = text,
                name => unreachable!("no property {name}"),
            }
        }

        fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
            match pspec.name() {
                "whip-endpoint" => lock(&self.endpoint).to_value(),
                "whip-token" => None::<String>.to_value(),
                name => unreachable!("no property {name}"),
            }
        }
    }

    impl GstObjectImpl for WebrtcSink {}

    impl ElementImpl for WebrtcSink {
        fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
            static METADATA: std::sync::LazyLock<gst::subclass::ElementMetadata> =
                std::sync::LazyLock::new(|| {
                    gst::subclass::ElementMetadata::new(
                        "miketalk WebRTC sink",
                        "Sink/Network/WebRTC",
                        "Sends one H.264 and Opus encoding to WHEP viewers or a WHIP endpoint",
                        "miketalk",
                    )
                });
            Some(&*METADATA)
        }

        fn pad_templates() -> &'static [gst::PadTemplate] {
            static TEMPLATES: std::sync::LazyLock<Vec<gst::PadTemplate>> =
                std::sync::LazyLock::new(|| {
                    let video = gst::Caps::builder("video/x-h264").build();
                    let audio = gst::Caps::builder("audio/x-opus").build();
                    [("video_%u", video), ("audio_%u", audio)]
                        .into_iter()
                        .map(|(name, caps)| {
                            gst::PadTemplate::new(
                                name,
                                gst::PadDirection::Sink,
                                gst::PadPresence::Request,
                                &caps,
                            )
                            .expect("a pad template")
                        })
                        .collect()
                });
            TEMPLATES.as_ref()
        }

        fn request_new_pad(
            &self,
            templ: &gst::PadTemplate,
            _name: Option<&str>,
            _caps: Option<&gst::Caps>,
        ) -> Option<gst::Pad> {
            let kind = if templ.name_template().starts_with("video") {
                Kind::Video
            } else {
                Kind::Audio
            };
            let name = format!("{}_0", kind.name());
            if self.obj().static_pad(&name).is_some() {
                gst::error!(gst::CAT_RUST, imp = self, "one {} stream only", kind.name());
                return None;
            }
            let sink = gst_app::AppSink::builder()
                .name(format!("{}-tap", kind.name()))
                .sync(false)
                .async_(false)
                .enable_last_sample(false)
                .wait_on_eos(false)
                .build();
            let feed = self.feed();
            sink.set_callbacks(
                gst_app::AppSinkCallbacks::builder()
                    .new_sample(move |sink| {
                        let sample = sink.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                        feed.push(kind, &sample);
                        Ok(gst::FlowSuccess::Ok)
                    })
                    .build(),
            );
            self.obj().add(&sink).ok()?;
            let target = sink.static_pad("sink")?;
            if kind == Kind::Video {
                self.feed().set_video_pad(&target);
            }
            let pad = gst::GhostPad::builder_from_template_with_target(templ, &target)
                .ok()?
                .name(name)
                .build();
            pad.set_active(true).ok()?;
            self.obj().add_pad(&pad).ok()?;
            sink.sync_state_with_parent().ok()?;
            Some(pad.upcast())
        }

        fn change_state(
            &self,
            transition: gst::StateChange,
        ) -> Result<gst::StateChangeSuccess, gst::StateChangeError> {
            if transition == gst::StateChange::PausedToReady {
                // Ends the WHIP session: its resource deleted at the endpoint.
                let whip = {
                    let mut whipping = lock(&self.whip);
                    whipping.running = false;
                    whipping.whip.take()
                };
                drop(whip);
            }
            if transition == gst::StateChange::PausedToPlaying {
                self.pace_unless_live();
            }
            let success = self.parent_change_state(transition)?;
            if transition == gst::StateChange::PausedToPlaying
                && !lock(&self.whip).running
                && let Some(endpoint) = lock(&self.endpoint).clone()
            {
                // Its sessions run on the stream's clock and base time, now set.
                self.start_whip(endpoint);
            }
            Ok(success)
        }
    }

    impl BinImpl for WebrtcSink {}
}
