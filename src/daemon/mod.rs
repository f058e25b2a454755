//! The daemon behind `miketalk serve`: a pipeline around a live `miketalksrc` that never
//! stops playing, and the control interfaces (HTTP with JSON, or lines on standard input)
//! that queue texts in its state.

pub mod http;
pub mod notify;
pub mod reply;
pub mod rtsp;
pub mod upload;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use gstreamer::prelude::*;

use crate::pipeline::{self, Pipeline};
use gstmiketalk::live::Shared;
pub use gstmiketalk::live::{Phase, Refusal, Said, Snapshot};
use miketalk_core::festival::Festival;
use miketalk_core::model::FaceModel;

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

    /// The metrics in Prometheus's text format.
    pub fn prometheus(&self) -> String {
        let state = self.shared.lock();
        let s = state.snapshot();
        let mut out = String::new();
        let mut metric = |kind: &str, name: &str, help: &str, value: u64| {
            out.push_str(&format!(
                "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}\n"
            ));
        };
        let counters = [
            (
                "miketalk_requests_total",
                "Texts accepted for speaking.",
                s.requests,
            ),
            (
                "miketalk_utterances_spoken_total",
                "Texts spoken to the end.",
                s.spoken,
            ),
            (
                "miketalk_utterances_failed_total",
                "Texts Festival failed to synthesize.",
                s.failed,
            ),
            (
                "miketalk_utterances_interrupted_total",
                "Texts cut or dropped by an interrupt.",
                s.interrupted,
            ),
            (
                "miketalk_frames_total",
                "Video frames sent into the pipeline.",
                s.frames,
            ),
            (
                "miketalk_late_frames_total",
                "Frames produced after their due time.",
                s.late_frames,
            ),
            (
                "miketalk_dropped_frames_total",
                "Frames dropped (none are: late frames are sent late).",
                0,
            ),
            (
                "miketalk_festival_restarts_total",
                "Times Festival was restarted.",
                s.festival_restarts,
            ),
        ];
        for (name, help, value) in counters {
            metric("counter", name, help, value);
        }
        metric(
            "gauge",
            "miketalk_queue_depth",
            "Texts waiting.",
            s.queued as u64,
        );
        metric(
            "gauge",
            "miketalk_speaking",
            "Whether a text is being spoken.",
            u64::from(s.speaking.is_some()),
        );
        state.write_latency(
            &mut out,
            "miketalk_latency_seconds",
            "From a request to its first frame entering the pipeline.",
        );
        out
    }
}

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

/// A running daemon: the pipeline playing, with its live source.
pub struct Daemon {
    pub control: Control,
    stop: Arc<AtomicBool>,
    pipeline: Option<JoinHandle<Result<pipeline::Summary, pipeline::Error>>>,
}

impl Daemon {
    /// Plays `pipeline` with its source live: the face of `model` at `settings.fps`,
    /// speaking with `festival` what the control interfaces queue.
    pub fn start(
        festival: Festival,
        model: Arc<FaceModel>,
        pipeline: Pipeline,
        settings: Settings,
    ) -> Daemon {
        let shared = Arc::new(Shared::new(settings.queue));
        let stop = Arc::new(AtomicBool::new(false));
        let source = pipeline.source();
        source.set_property("fps", settings.fps);
        source.set_property_from_str("coarticulation", settings.coarticulation);
        source.set_property("blinks", settings.life.blinks);
        source.set_property("head-motion", f64::from(settings.life.head_motion));
        source.set_property("seed", settings.life.seed);
        source.set_property("queue-size", settings.queue as u32);
        source.provide(model, festival);
        source.attach(Arc::clone(&shared));
        pipeline.set_live(settings.lead);
        // The pipeline has taken media: it plays.
        pipeline.on_first_frame(|| {
            notify::notify("READY=1");
        });
        if notify::watchdog_enabled() {
            pipeline.every_frames(u64::from(settings.fps), || {
                notify::notify("WATCHDOG=1");
            });
        }
        let pipeline = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("pipeline".into())
                .spawn(move || pipeline.run(&stop, &|_, _| {}))
                .expect("a thread")
        };
        Daemon {
            control: Control { shared },
            stop,
            pipeline: Some(pipeline),
        }
    }

    /// Whether the pipeline is still running.
    pub fn is_running(&self) -> bool {
        self.pipeline.as_ref().is_some_and(|p| !p.is_finished())
    }

    /// Stops: ends the stream (recordings are finalized at its end) and joins the threads.
    pub fn stop(mut self) -> Result<pipeline::Summary, pipeline::Error> {
        self.stop.store(true, Ordering::SeqCst);
        self.control.interrupt();
        let result = self.pipeline.take().map(|p| {
            p.join().unwrap_or(Err(pipeline::Error::Init(
                "the pipeline thread failed".into(),
            )))
        });
        result.unwrap_or(Ok(pipeline::Summary::default()))
    }
}
