//! The daemon behind `miketalk serve`: a live pipeline that never stops playing, a
//! Festival worker that synthesizes queued texts ahead of the stream, and a control
//! interface (HTTP with JSON, or lines on standard input).

pub mod http;
pub mod live;
pub mod metrics;
pub mod notify;
pub mod rtsp;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::festival::{Festival, Utterance};
use crate::model::FaceModel;
use crate::pipeline::{self, Media, Pipeline};

/// A text to speak, as queued.
pub struct Request {
    pub id: u64,
    pub text: String,
    generation: u64,
    received: std::time::Instant,
}

/// One synthesized sentence of a request, on its way to the stream.
pub struct Spoken {
    pub id: u64,
    pub utterance: Utterance,
    /// Whether it is the request's last sentence.
    pub last: bool,
    /// When the request arrived, on its first sentence only: for the latency metric.
    received: Option<std::time::Instant>,
    generation: u64,
}

/// What the daemon is doing, for `GET /v1/status` and `GET /metrics`.
#[derive(Debug, Default)]
pub struct Status {
    inner: Mutex<StatusInner>,
    frames: AtomicU64,
    late_frames: AtomicU64,
    requests: AtomicU64,
    festival_restarts: AtomicU64,
    latency: Mutex<metrics::Histogram>,
}

#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct StatusInner {
    pub speaking: Option<u64>,
    pub queued: usize,
    pub spoken: u64,
    pub failed: u64,
}

impl Status {
    fn lock(&self) -> std::sync::MutexGuard<'_, StatusInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn snapshot(&self) -> (StatusInner, u64) {
        (self.lock().clone(), self.frames.load(Ordering::Relaxed))
    }

    fn set_speaking(&self, id: Option<u64>) {
        self.lock().speaking = id;
    }

    fn finished(&self, id: u64) {
        let mut s = self.lock();
        s.spoken += 1;
        if s.speaking == Some(id) {
            s.speaking = None;
        }
    }

    fn frame(&self, late: bool) {
        self.frames.fetch_add(1, Ordering::Relaxed);
        if late {
            self.late_frames.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn latency(&self, seconds: f64) {
        self.latency
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .observe(seconds);
    }

    /// The median of the recent latencies from a request to its first frame, in seconds.
    pub fn median_latency(&self) -> Option<f64> {
        self.latency
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .median()
    }

    /// The metrics in Prometheus's text format.
    pub fn prometheus(&self) -> String {
        let (s, frames) = self.snapshot();
        let mut out = String::new();
        let counter = |out: &mut String, name: &str, help: &str, value: u64| {
            out.push_str(&format!(
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {value}\n"
            ));
        };
        counter(
            &mut out,
            "miketalk_requests_total",
            "Texts accepted for speaking.",
            self.requests.load(Ordering::Relaxed),
        );
        counter(
            &mut out,
            "miketalk_utterances_spoken_total",
            "Texts spoken to the end.",
            s.spoken,
        );
        counter(
            &mut out,
            "miketalk_utterances_failed_total",
            "Texts Festival failed to synthesize.",
            s.failed,
        );
        counter(
            &mut out,
            "miketalk_frames_total",
            "Video frames sent into the pipeline.",
            frames,
        );
        counter(
            &mut out,
            "miketalk_late_frames_total",
            "Frames produced after their due time.",
            self.late_frames.load(Ordering::Relaxed),
        );
        counter(
            &mut out,
            "miketalk_dropped_frames_total",
            "Frames dropped (none are: late frames are sent late).",
            0,
        );
        counter(
            &mut out,
            "miketalk_festival_restarts_total",
            "Times Festival was restarted.",
            self.festival_restarts.load(Ordering::Relaxed),
        );
        out.push_str(&format!("# HELP miketalk_queue_depth Texts waiting.\n# TYPE miketalk_queue_depth gauge\nmiketalk_queue_depth {}\n", s.queued));
        out.push_str(&format!(
            "# HELP miketalk_speaking Whether a text is being spoken.\n# TYPE miketalk_speaking gauge\nmiketalk_speaking {}\n",
            u8::from(s.speaking.is_some())
        ));
        self.latency
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .write(
                &mut out,
                "miketalk_latency_seconds",
                "From a request to its first frame entering the pipeline.",
            );
        out
    }
}

/// Why a request was refused.
#[derive(Debug, PartialEq, Eq)]
pub enum Refusal {
    Empty,
    QueueFull,
    /// The speaker has stopped: nothing more can be said until the daemon restarts.
    Unavailable,
}

/// The handle the control interfaces use.
#[derive(Clone)]
pub struct Control {
    requests: Sender<Request>,
    /// Requests taken but not yet wholly spoken.
    pending: Arc<AtomicU64>,
    generation: Arc<AtomicU64>,
    next_id: Arc<AtomicU64>,
    pub status: Arc<Status>,
}

impl Control {
    /// Queues `text`; with `interrupt`, first cuts what is being said and clears the queue.
    pub fn say(&self, text: &str, interrupt: bool) -> Result<u64, Refusal> {
        if !crate::festival::scheme::is_speakable(text) {
            return Err(Refusal::Empty);
        }
        if interrupt {
            self.interrupt();
        }
        let id = self.next_id.fetch_add(1, Ordering::SeqCst) + 1;
        let request = Request {
            id,
            text: text.to_owned(),
            generation: self.generation.load(Ordering::SeqCst),
            received: std::time::Instant::now(),
        };
        match self.requests.try_send(request) {
            Ok(()) => {
                self.status.lock().queued = self.requests.len();
                self.status.requests.fetch_add(1, Ordering::Relaxed);
                Ok(id)
            }
            Err(TrySendError::Full(_)) => Err(Refusal::QueueFull),
            Err(TrySendError::Disconnected(_)) => Err(Refusal::Unavailable),
        }
    }

    /// Whether nothing waits: no text queued, none being synthesized or handed over.
    pub fn idle(&self) -> bool {
        self.requests.is_empty() && self.pending.load(Ordering::SeqCst) == 0
    }

    /// Cuts the current utterance and drops the queue: the face is back at rest within
    /// 100 ms.
    pub fn interrupt(&self) {
        self.generation.fetch_add(1, Ordering::SeqCst);
    }
}

/// The daemon's knobs.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub fps: u32,
    /// How far ahead of real time the stream is produced.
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

/// A running daemon: the pipeline playing, the worker and the producer threads.
pub struct Daemon {
    pub control: Control,
    stop: Arc<AtomicBool>,
    pipeline: Option<JoinHandle<Result<pipeline::Summary, pipeline::Error>>>,
    threads: Vec<JoinHandle<()>>,
}

impl Daemon {
    /// Starts the stream into `pipeline` (built for the model's size, `settings.fps` and
    /// Festival's rate) and the Festival worker.
    pub fn start(
        festival: Festival,
        model: Arc<FaceModel>,
        pipeline: Pipeline,
        settings: Settings,
    ) -> Daemon {
        let (requests_tx, requests_rx) = crossbeam_channel::bounded::<Request>(settings.queue);
        let (spoken_tx, spoken_rx) = crossbeam_channel::bounded::<Spoken>(4);
        let (media_tx, media_rx) = crossbeam_channel::bounded::<Media>(8);
        let generation = Arc::new(AtomicU64::new(0));
        let status = Arc::new(Status::default());
        let stop = Arc::new(AtomicBool::new(false));
        let pending = Arc::new(AtomicU64::new(0));
        let format = pipeline.format();
        pipeline.set_live(settings.lead);
        let mut threads = Vec::new();
        {
            let (generation, status, stop) = (
                Arc::clone(&generation),
                Arc::clone(&status),
                Arc::clone(&stop),
            );
            let pending = Arc::clone(&pending);
            threads.push(
                std::thread::Builder::new()
                    .name("speaker".into())
                    .spawn(move || {
                        speak(
                            festival,
                            requests_rx,
                            spoken_tx,
                            &generation,
                            &status,
                            &stop,
                            &pending,
                        )
                    })
                    .expect("a thread"),
            );
        }
        {
            let (generation, status, stop) = (
                Arc::clone(&generation),
                Arc::clone(&status),
                Arc::clone(&stop),
            );
            let pace = live::Pace {
                fps: format.fps,
                sample_rate: format.sample_rate,
                lead: settings.lead,
            };
            let pending = Arc::clone(&pending);
            threads.push(
                std::thread::Builder::new()
                    .name("live".into())
                    .spawn(move || {
                        live::produce(
                            &model,
                            pace,
                            spoken_rx,
                            &generation,
                            &status,
                            media_tx,
                            stop,
                            &pending,
                        )
                    })
                    .expect("a thread"),
            );
        }
        let pipeline = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("pipeline".into())
                .spawn(move || pipeline.run(media_rx, &stop))
                .expect("a thread")
        };
        let control = Control {
            requests: requests_tx,
            pending,
            generation,
            next_id: Arc::new(AtomicU64::new(0)),
            status,
        };
        Daemon {
            control,
            stop,
            pipeline: Some(pipeline),
            threads,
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

/// The Festival worker: synthesizes queued texts sentence by sentence, ahead of the stream.
fn speak(
    mut festival: Festival,
    requests: Receiver<Request>,
    out: Sender<Spoken>,
    generation: &AtomicU64,
    status: &Status,
    stop: &AtomicBool,
    pending: &AtomicU64,
) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(request) = requests.recv_timeout(std::time::Duration::from_millis(50)) else {
            continue;
        };
        status.lock().queued = requests.len();
        if request.generation != generation.load(Ordering::SeqCst) {
            continue;
        }
        pending.fetch_add(1, Ordering::SeqCst);
        let sentences: Vec<&str> = crate::festival::Sentences::new(&request.text).collect();
        let mut produced = Vec::new();
        let mut received = Some(request.received);
        for sentence in &sentences {
            if request.generation != generation.load(Ordering::SeqCst)
                || stop.load(Ordering::Relaxed)
            {
                break;
            }
            let result = festival.synthesize(sentence);
            status
                .festival_restarts
                .store(festival.restarts(), Ordering::Relaxed);
            match result {
                Ok(u) if u.is_empty() => {}
                Ok(u) => produced.push(u),
                Err(e) => {
                    tracing::warn!("utterance {} failed: {e}", request.id);
                    status.lock().failed += 1;
                    produced.clear();
                    break;
                }
            }
            // Hand sentences over as they are ready, keeping the last to mark it.
            while produced.len() > 1 {
                let utterance = produced.remove(0);
                let s = Spoken {
                    id: request.id,
                    utterance,
                    last: false,
                    received: received.take(),
                    generation: request.generation,
                };
                if out.send(s).is_err() {
                    return;
                }
            }
        }
        match produced.pop() {
            Some(utterance) => {
                let s = Spoken {
                    id: request.id,
                    utterance,
                    last: true,
                    received: received.take(),
                    generation: request.generation,
                };
                if out.send(s).is_err() {
                    return;
                }
            }
            // Nothing to say after all, failed, or cut: no longer pending.
            None => {
                pending.fetch_sub(1, Ordering::SeqCst);
            }
        }
    }
}
