//! The live face: a stream that never stops (the face at rest when nothing is said), a
//! speaker (Festival, espeak-ng or Flite) that synthesizes queued texts ahead of it, and
//! the one state both share. `miketalksrc is-live=true` runs it; `serve` drives it through [`Shared`].

mod clock;
pub mod metrics;
pub mod state;
pub mod stream;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::Sender;

pub use clock::Clock;
use miketalk_core::frame::Media;
use miketalk_core::model::FaceModel;
use miketalk_core::tts::Speaker;
pub use state::{Event, Phase, Refusal, Said, Shared, Snapshot};
pub use stream::{Notice, Pace};

/// Where the stream goes: what takes its media, what hears of requests starting and
/// ending, and the flag that stops it.
pub struct Output {
    pub deliver: Box<dyn Fn(Media) -> bool + Send>,
    pub notice: Box<dyn Fn(Notice) + Send>,
    pub stop: Arc<AtomicBool>,
}

/// A running live face: the speaker and the stream threads.
pub struct Engine {
    stop: Arc<AtomicBool>,
    /// What ends their waits: the stream's on the clock, the speaker's for a text.
    clock: Clock,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

/// Ends the waits of a live face whose stop flag is set: the stream's clock wait (it
/// then ends, and with it the speaker's wait to hand it a sentence) and the speaker's
/// wait for a text.
pub fn wake(clock: &Clock, shared: &Shared) {
    clock.unlock();
    shared.wake_speaker();
}

impl Engine {
    /// Starts the speaker (with `speaker`) and the stream (of `model`, paced on `clock`)
    /// into `out`, taking requests from `shared`. Both stop when `out.stop` is set and
    /// their waits are ended ([`wake`], which [`Engine::stop`] calls).
    pub fn start(
        mut speaker: Box<dyn Speaker>,
        model: Arc<FaceModel>,
        shared: Arc<Shared>,
        (pace, clock): (Pace, Clock),
        out: Output,
    ) -> std::io::Result<Engine> {
        let Output {
            deliver,
            notice,
            stop,
        } = out;
        // Below the stream, whose thread takes the caller's priority.
        let nice = (thread_nice() + SPEAKER_NICE).clamp(-20, 19);
        speaker.set_nice(nice);
        let (events_tx, events_rx) = crossbeam_channel::bounded::<Event>(4);
        let waker = (clock.clone(), Arc::clone(&shared));
        let speaker = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("speaker".into())
                .spawn(move || {
                    let _gone = SpeakerGone(&shared);
                    set_thread_nice(nice);
                    speak(speaker, &shared, &events_tx, &stop);
                })?
        };
        let live = {
            let stop = Arc::clone(&stop);
            let shared = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("live".into())
                .spawn(move || {
                    stream::Live::new(&model, pace, &shared, clock)
                        .run(&events_rx, &*deliver, &stop, &*notice)
                })
        };
        let live = match live {
            Ok(t) => t,
            Err(e) => {
                stop.store(true, Ordering::SeqCst);
                wake(&waker.0, &waker.1);
                let _ = speaker.join();
                return Err(e);
            }
        };
        let (clock, shared) = waker;
        Ok(Engine {
            stop,
            clock,
            shared,
            threads: vec![speaker, live],
        })
    }

    /// Stops both threads and joins them.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        wake(&self.clock, &self.shared);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Tells the state, however the speaker ends, that nothing more will be synthesized.
struct SpeakerGone<'a>(&'a Shared);

impl Drop for SpeakerGone<'_> {
    fn drop(&mut self) {
        self.0.speaker_stopped();
    }
}

/// How far below the stream the speaker runs (nice steps), its thread and Festival's
/// process: it works a sentence ahead, while every frame has a deadline. Sixteen faces
/// told to speak at once on two cores sent late frames while their Festivals synthesized
/// their first sentences at the same priority.
const SPEAKER_NICE: i32 = 10;

/// The calling thread's scheduling niceness (Linux keeps one per thread); 0 where it
/// cannot be read.
fn thread_nice() -> i32 {
    #[cfg(target_os = "linux")]
    // SAFETY: errno is this thread's; getpriority takes plain integers. It returns -1 both
    // for a niceness of -1 and for an error, which errno tells apart.
    unsafe {
        *libc::__errno_location() = 0;
        let nice = libc::getpriority(libc::PRIO_PROCESS, 0);
        if nice == -1 && *libc::__errno_location() != 0 {
            return 0;
        }
        nice
    }
    #[cfg(not(target_os = "linux"))]
    0
}

/// Runs the calling thread at niceness `nice`. A failure leaves it as it is: the stream is
/// only less sheltered.
fn set_thread_nice(nice: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid and setpriority take and return plain integers; a thread id names
    // that thread alone.
    unsafe {
        if libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, nice) != 0 {
            tracing::debug!("could not set the speaker thread's niceness to {nice}");
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// How much of the silence Festival opens a request's first sentence with is kept, seconds:
/// two frames at 25 fps, for the mouth to anticipate the first sound.
const LEADING_PAUSE: f64 = 0.08;

/// The speaker: synthesizes queued texts sentence by sentence, ahead of the
/// stream (a request's first with its leading silence cut), and ends each request with an
/// [`Event::End`] behind its sentences. A recording goes to the stream as it is, with its
/// end behind it.
fn speak(
    mut speaker: Box<dyn Speaker>,
    shared: &Shared,
    events: &Sender<Event>,
    stop: &AtomicBool,
) {
    while !stop.load(Ordering::Relaxed) {
        let Some(taken) = shared.take(stop) else {
            return;
        };
        let text = match taken.said {
            Said::Text(text) => text,
            Said::Recording(utterance) => {
                let id = taken.id;
                let sentence = Event::Sentence {
                    id,
                    utterance: *utterance,
                };
                let end = Event::End {
                    id,
                    outcome: Phase::Done,
                };
                if !send(events, sentence, stop) || !send(events, end, stop) {
                    return;
                }
                continue;
            }
        };
        let mut outcome = Phase::Done;
        let mut first = true;
        for sentence in miketalk_core::speech::Sentences::new(&text) {
            if shared.lock().generation() != taken.generation || stop.load(Ordering::Relaxed) {
                outcome = Phase::Interrupted;
                break;
            }
            let result = speaker.synthesize(sentence);
            shared.lock().festival_restarts(speaker.restarts());
            match result {
                Ok(u) if u.is_empty() => {}
                Ok(mut utterance) => {
                    if std::mem::take(&mut first) {
                        // The request's first sentence: its leading silence would only
                        // delay the answer. Enough stays for the mouth to anticipate.
                        utterance.trim_leading_pause(LEADING_PAUSE);
                    }
                    let id = taken.id;
                    if !send(events, Event::Sentence { id, utterance }, stop) {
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
                && let Err(e) = speaker.collect_garbage()
            {
                tracing::warn!("the speech engine's garbage collection failed: {e}");
            }
        }
        let end = Event::End {
            id: taken.id,
            outcome,
        };
        if !send(events, end, stop) {
            return;
        }
    }
}

/// Sends `event` to the stream, waiting for room; false when the stream is gone (a
/// stopped stream ends, and its end ends the wait) or stopping.
fn send(events: &Sender<Event>, event: Event, stop: &AtomicBool) -> bool {
    !stop.load(Ordering::Relaxed) && events.send(event).is_ok()
}
