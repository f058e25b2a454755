//! The daemon behind `miketalk serve`: a pipeline around a live `miketalksrc` that never
//! stops playing, and the control interfaces (HTTP with JSON, or lines on standard input)
//! that queue texts in its state.

pub mod http;
pub mod notify;
pub mod reply;
pub mod rtsp;
pub mod upload;

use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::Receiver;

use gstreamer::prelude::*;

use crate::pipeline::{self, Pipeline};
use gstmiketalk::live::Shared;
pub use gstmiketalk::live::{Phase, Refusal, Said, Snapshot};
use miketalk_core::model::FaceModel;
use miketalk_core::tts::Speaker;

/// Gives the memory freed after a large job (a recording decoded, or said) back to the
/// system: glibc keeps freed pages in its arenas, so the daemon's resident size would stay
/// at its high-water mark while it idles.
pub fn trim() {
    // SAFETY: malloc_trim has no preconditions; 0 keeps no padding at the heap's top.
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    let _ = unsafe { libc::malloc_trim(0) };
}

/// The handle the control interfaces use.
#[derive(Clone)]
pub struct Control {
    shared: Arc<Shared>,
}

impl Control {
    /// Queues a text or a recording; with `interrupt`, first cuts what is being said and
    /// clears the queue.
    pub fn say(&self, said: impl Into<Said>, interrupt: bool) -> Result<u64, Refusal> {
        self.shared.enqueue(said, interrupt)
    }

    /// Whether nothing waits: no text queued, none being synthesized or spoken.
    pub fn idle(&self) -> bool {
        self.shared.idle()
    }

    /// Cuts the current utterance and drops the queue: the face is back at rest within
    /// 100 ms.
    pub fn interrupt(&self) {
        self.shared.interrupt();
    }

    pub fn snapshot(&self) -> Snapshot {
        self.shared.lock().snapshot()
    }

    /// The median of the recent latencies from a request to its first frame, in seconds.
    pub fn median_latency(&self) -> Option<f64> {
        self.shared.lock().median_latency()
    }

    /// What `GET /v1/status` answers.
    pub fn status(&self) -> serde_json::Value {
        let (s, latency) = {
            let state = self.shared.lock();
            (state.snapshot(), state.median_latency())
        };
        serde_json::json!({
            "state": if s.speaking.is_some() { "speaking" } else { "idle" },
            "current": s.speaking,
            "queue": s.queued,
            "spoken": s.spoken,
            "failed": s.failed,
            "interrupted": s.interrupted,
            "frames": s.frames,
            "latency_median_ms": latency.map(|l| (l * 1e3).round()),
        })
    }

    /// The metrics in the OpenMetrics text format (which Prometheus reads), encoded by
    /// `prometheus-client`; `whep` adds the WHEP viewers watching or joining and the
    /// sessions started.
    pub fn prometheus(&self, whep: Option<(u64, u64)>) -> String {
        use prometheus_client::metrics::counter::ConstCounter;
        use prometheus_client::metrics::gauge::ConstGauge;
        let mut registry = prometheus_client::registry::Registry::default();
        // The encoder ends each counter's sample name in `_total` and each help in a period.
        let mut counter = |name: &str, help: &str, value: u64| {
            registry.register(name, help, ConstCounter::new(value));
        };
        let (s, latency) = {
            let state = self.shared.lock();
            let (count, sum) = state.latencies().count_and_sum();
            let latency = Latencies {
                count,
                sum,
                buckets: state.latencies().buckets(),
            };
            (state.snapshot(), latency)
        };
        counter(
            "miketalk_requests",
            "Texts accepted for speaking",
            s.requests,
        );
        counter(
            "miketalk_utterances_spoken",
            "Texts spoken to the end",
            s.spoken,
        );
        counter(
            "miketalk_utterances_failed",
            "Texts the speech engine failed to synthesize",
            s.failed,
        );
        counter(
            "miketalk_utterances_interrupted",
            "Texts cut or dropped by an interrupt",
            s.interrupted,
        );
        counter(
            "miketalk_frames",
            "Video frames sent into the pipeline",
            s.frames,
        );
        counter(
            "miketalk_late_frames",
            "Frames produced after their due time",
            s.late_frames,
        );
        counter(
            "miketalk_dropped_frames",
            "Frames dropped (none are: late frames are sent late)",
            0,
        );
        counter(
            "miketalk_festival_restarts",
            "Times Festival was restarted (never, with another engine)",
            s.festival_restarts,
        );
        if let Some((_, sessions)) = whep {
            counter("miketalk_whep_sessions", "WHEP sessions started", sessions);
        }
        let gauge = |value: u64| ConstGauge::new(i64::try_from(value).unwrap_or(i64::MAX));
        registry.register(
            "miketalk_queue_depth",
            "Texts waiting",
            gauge(s.queued as u64),
        );
        registry.register(
            "miketalk_speaking",
            "Whether a text is being spoken",
            gauge(u64::from(s.speaking.is_some())),
        );
        if let Some((viewers, _)) = whep {
            registry.register(
                "miketalk_whep_viewers",
                "WHEP viewers watching or joining",
                gauge(viewers),
            );
        }
        registry.register(
            "miketalk_latency_seconds",
            "From a request to its first frame entering the pipeline",
            latency,
        );
        let mut out = String::new();
        let _ = prometheus_client::encoding::text::encode(&mut out, &registry);
        out
    }
}

/// The latency histogram the live state keeps, as prometheus-client encodes one.
#[derive(Debug)]
struct Latencies {
    count: u64,
    sum: f64,
    buckets: Vec<(f64, u64)>,
}

impl prometheus_client::encoding::EncodeMetric for Latencies {
    fn encode(
        &self,
        mut encoder: prometheus_client::encoding::MetricEncoder,
    ) -> Result<(), std::fmt::Error> {
        encoder.encode_histogram::<prometheus_client::encoding::NoLabelSet>(
            self.sum,
            self.count,
            &self.buckets,
            None,
        )
    }

    fn metric_type(&self) -> prometheus_client::metrics::MetricType {
        prometheus_client::metrics::MetricType::Histogram
    }
}

/// The content type of [`Control::prometheus`]'s text.
pub const METRICS_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The daemon's knobs.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub fps: u32,
    /// The `coarticulation` of the source: "trajectory", "dominance" or "none".
    pub coarticulation: &'static str,
    /// Blinks, head motion and their seed (`first_frame` is unused: the stream starts at 0).
    pub life: miketalk_core::life::Life,
    /// The sources' latency: how long the pipeline has to encode and send a frame.
    pub lead: std::time::Duration,
    /// How many texts may wait; beyond, requests are refused (HTTP 429).
    pub queue: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            fps: 25,
            coarticulation: "trajectory",
            life: miketalk_core::life::Life::default(),
            lead: std::time::Duration::from_millis(300),
            queue: 16,
        }
    }
}

/// What a running daemon tells the program around it, on [`Daemon::events`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// The requests changed: one was queued, taken, ended or cut (seen at the next frame
    /// the stream sends, so that [`Control::idle`] can be asked again).
    Changed,
    /// The pipeline has stopped, asked to or not; [`Daemon::stop`] says how it ended.
    Ended,
}

/// A running daemon: the pipeline playing, with its live source.
pub struct Daemon {
    pub control: Control,
    stopper: pipeline::Stopper,
    events: Receiver<Event>,
    pipeline: Option<JoinHandle<Result<pipeline::Summary, pipeline::Error>>>,
}

impl Daemon {
    /// Plays `pipeline` with its source live: the face of `model` at `settings.fps`,
    /// speaking with `speaker` what the control interfaces queue.
    pub fn start(
        speaker: Box<dyn Speaker>,
        model: Arc<FaceModel>,
        pipeline: Pipeline,
        settings: Settings,
    ) -> Daemon {
        let shared = Arc::new(Shared::new(settings.queue));
        let (events, heard) = crossbeam_channel::unbounded();
        let source = pipeline.source();
        source.set_property("fps", settings.fps);
        source.set_property_from_str("coarticulation", settings.coarticulation);
        source.set_property("blinks", settings.life.blinks);
        source.set_property("head-motion", f64::from(settings.life.head_motion));
        source.set_property("seed", settings.life.seed);
        source.set_property("queue-size", settings.queue as u32);
        source.provide_speaker(model, speaker);
        source.attach(Arc::clone(&shared));
        pipeline.set_live(settings.lead);
        // The pipeline has taken media: it plays.
        pipeline.on_first_frame(|| {
            notify::notify(&[notify::State::Ready]);
        });
        if notify::watchdog_enabled() {
            pipeline.every_frames(u64::from(settings.fps), || {
                notify::notify(&[notify::State::Watchdog]);
            });
        }
        // The stream changes the requests' phases only at its frames, and the speaker takes
        // one between them: each frame, the requests' counts are compared with the last
        // frame's, and a change is told.
        {
            let (shared, events) = (Arc::clone(&shared), events.clone());
            let mut last = None;
            pipeline.watch(move |_| {
                let s = shared.lock().snapshot();
                let now = (
                    s.queued,
                    s.speaking,
                    s.requests,
                    s.spoken,
                    s.failed,
                    s.interrupted,
                );
                if last.replace(now) != Some(now) {
                    let _ = events.send(Event::Changed);
                }
            });
        }
        let stopper = pipeline.stopper();
        let pipeline = std::thread::Builder::new()
            .name("pipeline".into())
            .spawn(move || {
                let result = pipeline.run(&|_, _| {});
                let _ = events.send(Event::Ended);
                result
            })
            .expect("a thread");
        Daemon {
            control: Control { shared },
            stopper,
            events: heard,
            pipeline: Some(pipeline),
        }
    }

    /// What the daemon tells: the requests changed, the pipeline ended.
    pub fn events(&self) -> &Receiver<Event> {
        &self.events
    }

    /// Whether the pipeline is still running.
    pub fn is_running(&self) -> bool {
        self.pipeline.as_ref().is_some_and(|p| !p.is_finished())
    }

    /// Stops: ends the stream (recordings are finalized at its end) and joins the threads.
    pub fn stop(mut self) -> Result<pipeline::Summary, pipeline::Error> {
        self.stopper.stop();
        self.control.interrupt();
        let result = self.pipeline.take().map(|p| {
            p.join().unwrap_or(Err(pipeline::Error::Init(
                "the pipeline thread failed".into(),
            )))
        });
        result.unwrap_or(Ok(pipeline::Summary::default()))
    }
}
