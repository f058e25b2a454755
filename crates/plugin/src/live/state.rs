//! The live face's one state: the queue, every request's phase, what is on screen and the
//! counters, under one lock and changed only by the transitions below.
//!
//! A request moves queued → synthesizing → playing → done | failed | interrupted, and
//! every path ends in one of the last three: the speaker ends a request by an [`Event::End`]
//! that travels behind its sentences, so the stream, which alone knows when a sentence has
//! been shown, is what closes it; an interrupt ends everything at once.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Instant;

use super::metrics::Histogram;
use miketalk_core::speech::Utterance;

/// Where a request is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    Queued,
    Synthesizing,
    Playing,
    Done,
    Failed,
    Interrupted,
}

/// Why a request was refused.
#[derive(Debug, PartialEq, Eq)]
pub enum Refusal {
    Empty,
    QueueFull,
    /// The speaker has stopped: nothing more can be said until the daemon restarts.
    Unavailable,
}

/// What a request asks the face to say.
pub enum Said {
    /// A text, which the speaker synthesizes sentence by sentence.
    Text(String),
    /// A recording made ready (its audio at the stream's rate, with its phones), shown as
    /// it is.
    Recording(Box<Utterance>),
}

impl Said {
    /// The text said: a recording's is empty.
    fn text(&self) -> &str {
        match self {
            Said::Text(text) => text,
            Said::Recording(u) => &u.text,
        }
    }
}

impl From<&str> for Said {
    fn from(text: &str) -> Said {
        Said::Text(text.to_owned())
    }
}

/// A request taken by the speaker.
pub struct Taken {
    pub id: u64,
    pub said: Said,
    pub generation: u64,
}

/// What the speaker sends the stream, in the order it is to be shown.
pub enum Event {
    Sentence {
        id: u64,
        utterance: Utterance,
    },
    /// The request has nothing more to say: `Done`, or `Failed` if Festival could not
    /// say all of it (what was already said stays said).
    End {
        id: u64,
        outcome: Phase,
    },
}

struct Waiting {
    id: u64,
    said: Said,
    received: Instant,
}

struct Active {
    id: u64,
    text: String,
    phase: Phase,
    /// When the request arrived, until its first frame is shown.
    received: Option<Instant>,
}

/// A copy of what `GET /v1/status` and `GET /metrics` report.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// The request on screen.
    pub speaking: Option<u64>,
    pub queued: usize,
    pub requests: u64,
    pub spoken: u64,
    pub failed: u64,
    pub interrupted: u64,
    pub frames: u64,
    pub late_frames: u64,
    pub festival_restarts: u64,
}

pub struct State {
    capacity: usize,
    next_id: u64,
    /// Bumped by each interrupt: what the speaker took before it is dropped.
    generation: u64,
    queue: VecDeque<Waiting>,
    active: VecDeque<Active>,
    speaker_alive: bool,
    requests: u64,
    spoken: u64,
    failed: u64,
    interrupted: u64,
    frames: u64,
    late_frames: u64,
    festival_restarts: u64,
    latency: Histogram,
}

impl State {
    fn new(capacity: usize) -> State {
        State {
            capacity,
            next_id: 0,
            generation: 0,
            queue: VecDeque::new(),
            active: VecDeque::new(),
            speaker_alive: true,
            requests: 0,
            spoken: 0,
            failed: 0,
            interrupted: 0,
            frames: 0,
            late_frames: 0,
            festival_restarts: 0,
            latency: Histogram::default(),
        }
    }

    fn active_mut(&mut self, id: u64) -> Option<&mut Active> {
        self.active.iter_mut().find(|a| a.id == id)
    }

    /// Whether `id` is taken and not yet ended: its events are still to be shown.
    pub fn is_active(&self, id: u64) -> bool {
        self.active.iter().any(|a| a.id == id)
    }

    /// The text of `id`, while it is taken.
    pub fn text(&self, id: u64) -> Option<&str> {
        self.active
            .iter()
            .find(|a| a.id == id)
            .map(|a| a.text.as_str())
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The stream shows a sentence of `id`: it plays. The first time, the latency from
    /// its arrival is returned for the caller to record once the frame is out.
    pub fn playing(&mut self, id: u64) -> Option<Instant> {
        let a = self.active_mut(id)?;
        a.phase = Phase::Playing;
        a.received.take()
    }

    /// The stream reached the end of `id`.
    pub fn end(&mut self, id: u64, outcome: Phase) {
        let Some(at) = self.active.iter().position(|a| a.id == id) else {
            return;
        };
        self.active.remove(at);
        match outcome {
            Phase::Failed => self.failed += 1,
            Phase::Interrupted => self.interrupted += 1,
            _ => self.spoken += 1,
        }
    }

    pub fn frame(&mut self, late: bool) {
        self.frames += 1;
        self.late_frames += u64::from(late);
    }

    pub fn latency(&mut self, seconds: f64) {
        self.latency.observe(seconds);
    }

    pub fn festival_restarts(&mut self, restarts: u64) {
        self.festival_restarts = restarts;
    }

    /// Whether the speaker should take its time (collect Festival's garbage): nothing waits.
    pub fn nothing_waits(&self) -> bool {
        self.queue.is_empty()
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            speaking: self
                .active
                .iter()
                .find(|a| a.phase == Phase::Playing)
                .map(|a| a.id),
            queued: self.queue.len(),
            requests: self.requests,
            spoken: self.spoken,
            failed: self.failed,
            interrupted: self.interrupted,
            frames: self.frames,
            late_frames: self.late_frames,
            festival_restarts: self.festival_restarts,
        }
    }

    pub fn median_latency(&self) -> Option<f64> {
        self.latency.median()
    }

    /// The histogram of the latencies from a request to its first frame.
    pub fn latencies(&self) -> &super::metrics::Histogram {
        &self.latency
    }
}

/// The state and the speaker's wake-up call.
pub struct Shared {
    state: Mutex<State>,
    work: Condvar,
}

impl Shared {
    pub fn new(capacity: usize) -> Shared {
        Shared {
            state: Mutex::new(State::new(capacity)),
            work: Condvar::new(),
        }
    }

    /// The state; a panic elsewhere while it was held leaves it consistent (every
    /// transition is one short critical section), so a poisoned lock is taken as it is.
    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues what is to be said; with `interrupt`, first ends everything taken and queued.
    pub fn enqueue(&self, said: impl Into<Said>, interrupt: bool) -> Result<u64, Refusal> {
        let said = said.into();
        let empty = match &said {
            Said::Text(text) => !miketalk_core::festival::scheme::is_speakable(text),
            Said::Recording(u) => u.samples.is_empty(),
        };
        if empty {
            return Err(Refusal::Empty);
        }
        let mut s = self.lock();
        if !s.speaker_alive {
            return Err(Refusal::Unavailable);
        }
        if interrupt {
            interrupt_all(&mut s);
        }
        if s.queue.len() >= s.capacity {
            return Err(Refusal::QueueFull);
        }
        s.next_id += 1;
        let id = s.next_id;
        s.queue.push_back(Waiting {
            id,
            said,
            received: Instant::now(),
        });
        s.requests += 1;
        drop(s);
        self.work.notify_one();
        Ok(id)
    }

    /// Ends what is on screen, what is being synthesized and what is queued.
    pub fn interrupt(&self) {
        interrupt_all(&mut self.lock());
    }

    /// The speaker takes the next request, waiting for one; None once `stop` is set
    /// (and [`Shared::wake_speaker`] called, which ends the wait).
    pub fn take(&self, stop: &AtomicBool) -> Option<Taken> {
        let s = self.lock();
        let mut s = self
            .work
            .wait_while(s, |s| s.queue.is_empty() && !stop.load(Ordering::SeqCst))
            .unwrap_or_else(|e| e.into_inner());
        if stop.load(Ordering::SeqCst) {
            return None;
        }
        let w = s.queue.pop_front()?;
        s.active.push_back(Active {
            id: w.id,
            text: w.said.text().to_owned(),
            phase: Phase::Synthesizing,
            received: Some(w.received),
        });
        Some(Taken {
            id: w.id,
            said: w.said,
            generation: s.generation,
        })
    }

    /// Wakes the speaker waiting in [`Shared::take`], to see its stop flag (set before).
    pub fn wake_speaker(&self) {
        // Taken and let go: a speaker between its look at the flag and its wait holds the
        // lock, so the notification can't fall between the two.
        drop(self.lock());
        self.work.notify_all();
    }

    /// The speaker is gone: what it had and what waits for it can never be said (a
    /// sentence of it still on its way to the screen is dropped with it).
    pub fn speaker_stopped(&self) {
        let mut s = self.lock();
        s.speaker_alive = false;
        s.failed += (s.queue.len() + s.active.len()) as u64;
        s.queue.clear();
        s.active.clear();
    }

    /// Nothing queued, nothing taken: all that was asked is said, failed or cut.
    pub fn idle(&self) -> bool {
        let s = self.lock();
        s.queue.is_empty() && s.active.is_empty()
    }
}

fn interrupt_all(s: &mut State) {
    s.generation += 1;
    s.interrupted += (s.queue.len() + s.active.len()) as u64;
    s.queue.clear();
    s.active.clear();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Shared {
        Shared::new(2)
    }

    #[test]
    fn a_waiting_speaker_is_woken_by_a_text() {
        let sh = std::sync::Arc::new(shared());
        let speaker = {
            let sh = sh.clone();
            std::thread::spawn(move || sh.take(&AtomicBool::new(false)).map(|t| t.id))
        };
        let id = sh.enqueue("Hello.", false).unwrap();
        assert_eq!(speaker.join().unwrap(), Some(id));
    }

    #[test]
    fn a_waiting_speaker_is_woken_by_its_stop() {
        let sh = std::sync::Arc::new(shared());
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let speaker = {
            let (sh, stop) = (sh.clone(), stop.clone());
            std::thread::spawn(move || sh.take(&stop).is_none())
        };
        stop.store(true, Ordering::SeqCst);
        sh.wake_speaker();
        assert!(speaker.join().unwrap(), "a stopped speaker took a request");
        // What is queued stays for the next speaker.
        sh.enqueue("Hello.", false).unwrap();
        assert!(sh.take(&stop).is_none());
        assert!(sh.take(&AtomicBool::new(false)).is_some());
    }

    #[test]
    fn a_request_goes_through_every_phase_once() {
        let sh = shared();
        let id = sh.enqueue("Hello.", false).unwrap();
        assert_eq!(sh.lock().snapshot().queued, 1);
        let t = sh.take(&AtomicBool::new(false)).unwrap();
        assert_eq!(t.id, id);
        assert!(!sh.idle());
        assert!(
            sh.lock().playing(id).is_some(),
            "latency on the first frame"
        );
        assert!(sh.lock().playing(id).is_none(), "and only then");
        assert_eq!(sh.lock().snapshot().speaking, Some(id));
        sh.lock().end(id, Phase::Done);
        let s = sh.lock().snapshot();
        assert_eq!((s.speaking, s.spoken, s.failed), (None, 1, 0));
        assert!(sh.idle());
    }

    #[test]
    fn a_failure_after_some_sentences_leaves_nothing_speaking() {
        let sh = shared();
        let id = sh.enqueue("One. Two.", false).unwrap();
        sh.take(&AtomicBool::new(false)).unwrap();
        sh.lock().playing(id);
        sh.lock().end(id, Phase::Failed);
        let s = sh.lock().snapshot();
        assert_eq!((s.speaking, s.failed, s.spoken), (None, 1, 0));
        assert!(sh.idle());
    }

    #[test]
    fn an_interrupt_ends_the_queue_and_what_plays() {
        let sh = shared();
        let a = sh.enqueue("One.", false).unwrap();
        sh.enqueue("Two.", false).unwrap();
        sh.take(&AtomicBool::new(false)).unwrap();
        sh.lock().playing(a);
        let g = sh.lock().generation();
        sh.interrupt();
        let s = sh.lock().snapshot();
        assert_eq!((s.speaking, s.queued, s.interrupted), (None, 0, 2));
        assert_ne!(sh.lock().generation(), g);
        assert!(!sh.lock().is_active(a));
        // The stream's late End for it changes nothing.
        sh.lock().end(a, Phase::Done);
        assert_eq!(sh.lock().snapshot().spoken, 0);
    }

    #[test]
    fn a_full_queue_and_a_stopped_speaker_refuse() {
        let sh = shared();
        sh.enqueue("One.", false).unwrap();
        sh.enqueue("Two.", false).unwrap();
        assert_eq!(sh.enqueue("Three.", false), Err(Refusal::QueueFull));
        assert_eq!(sh.enqueue("  ", false), Err(Refusal::Empty));
        sh.take(&AtomicBool::new(false)).unwrap();
        sh.speaker_stopped();
        assert_eq!(sh.enqueue("Four.", false), Err(Refusal::Unavailable));
        let s = sh.lock().snapshot();
        assert_eq!((s.failed, s.queued), (2, 0));
        assert!(sh.idle());
    }
}
