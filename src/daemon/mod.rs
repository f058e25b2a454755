//! The daemon behind `miketalk serve`: a live pipeline that never stops playing, a
//! Festival worker that synthesizes queued texts ahead of the stream, and a control
//! interface (HTTP with JSON, or lines on standard input).

pub mod http;
pub mod live;
pub mod metrics;
pub mod notify;
pub mod rtsp;
pub mod state;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::Sender;

use crate::festival::Festival;
use crate::model::FaceModel;
use crate::pipeline::{self, Pipeline};
use state::{Event, Shared};
pub use state::{Phase, Refusal, Snapshot};

/// The handle the control interfaces use.
#[derive(Clone)]
pub struct Control {
    shared: Arc<Shared>,
}

impl Control {
    /// Queues `text`; with `interrupt`, first cuts what is being said and clears the queue.
    pub fn say(&self, text: &str, interrupt: bool) -> Result<u64, Refusal> {
        self.shared.enqueue(text, interrupt)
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
    /// The sources' latency: how long the pipeline has to encode and send a frame.
    pub lead: std::time::Duration,
    /// How many texts may wait; beyond, requests are refused (HTTP 429).
    pub queue: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            fps: 25,
            lead: std::time::Duration::from_millis(300),
            queue: 16,
        }
    }
}

/// A running daemon: the pipeline playing, the speaker and the live producer.
pub struct Daemon {
    pub control: Control,
    stop: Arc<AtomicBool>,
    pipeline: Option<JoinHandle<Result<pipeline::Summary, pipeline::Error>>>,
    threads: Vec<JoinHandle<()>>,
}

impl Daemon {
    /// Starts the stream into `pipeline` (built for the model's size, `settings.fps` and
    /// Festival's rate) and the Festival speaker.
    pub fn start(
        festival: Festival,
        model: Arc<FaceModel>,
        pipeline: Pipeline,
        settings: Settings,
    ) -> Daemon {
        let shared = Arc::new(Shared::new(settings.queue));
        let (events_tx, events_rx) = crossbeam_channel::bounded::<Event>(4);
        let (media_tx, media_rx) = crossbeam_channel::bounded(8);
        let stop = Arc::new(AtomicBool::new(false));
        let format = pipeline.format();
        pipeline.set_live(settings.lead);
        let clock = pipeline.clock();
        // The pipeline has taken media: it plays.
        pipeline.on_first_frame(|| {
            notify::notify("READY=1");
        });
        let speaker = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("speaker".into())
                .spawn(move || {
                    let _gone = SpeakerGone(&shared);
                    speak(festival, &shared, &events_tx, &stop);
                })
                .expect("a thread")
        };
        let live = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            let pace = live::Pace {
                fps: format.fps,
                sample_rate: format.sample_rate,
                lead: settings.lead,
            };
            std::thread::Builder::new()
                .name("live".into())
                .spawn(move || {
                    live::Live::new(&model, pace, &shared, clock).run(&events_rx, &media_tx, &stop)
                })
                .expect("a thread")
        };
        let pipeline = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("pipeline".into())
                .spawn(move || pipeline.run(media_rx, &stop))
                .expect("a thread")
        };
        Daemon {
            control: Control { shared },
            stop,
            pipeline: Some(pipeline),
            threads: vec![speaker, live],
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
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        result.unwrap_or(Ok(pipeline::Summary::default()))
    }
}

/// Tells the state, however the speaker ends, that nothing more will be synthesized.
struct SpeakerGone<'a>(&'a Shared);

impl Drop for SpeakerGone<'_> {
    fn drop(&mut self) {
        self.0.speaker_stopped();
    }
}

/// The Festival speaker: synthesizes queued texts sentence by sentence, ahead of the
/// stream, and ends each request with an [`Event::End`] behind its sentences.
fn speak(mut festival: Festival, shared: &Shared, events: &Sender<Event>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        let Some(taken) = shared.take(Duration::from_millis(50)) else {
            continue;
        };
        let mut outcome = Phase::Done;
        for sentence in crate::festival::Sentences::new(&taken.text) {
            if shared.lock().generation() != taken.generation || stop.load(Ordering::Relaxed) {
                outcome = Phase::Interrupted;
                break;
            }
            let result = festival.synthesize(sentence);
            shared.lock().festival_restarts(festival.restarts());
            match result {
                Ok(u) if u.is_empty() => {}
                Ok(utterance) => {
                    let id = taken.id;
                    if events.send(Event::Sentence { id, utterance }).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::warn!("utterance {} failed: {e}", taken.id);
                    outcome = Phase::Failed;
                    break;
                }
            }
            // Festival's heap grows with every utterance until it is collected. Collect
            // (~15 ms) unless it would delay what the stream waits for: a queued text
            // with no sentence already on its way.
            if (shared.lock().nothing_waits() || !events.is_empty())
                && let Err(e) = festival.collect_garbage()
            {
                tracing::warn!("Festival's garbage collection failed: {e}");
            }
        }
        let end = Event::End {
            id: taken.id,
            outcome,
        };
        if events.send(end).is_err() {
            return;
        }
    }
}
