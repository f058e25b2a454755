//! The pipeline's clock as a live producer sees it.
//!
//! As a live base source's `create` does, the producer waits for each frame's time with a
//! single-shot clock id that the element can unschedule: going to PAUSED, or unlocked
//! (a stop, the end of the run). Before the pipeline plays there is no running time: the
//! producer waits, on a condition variable, for the element to tell it the pipeline plays.
//! Nothing polls.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

/// An element's clock as a live producer sees it: the running time, which starts when
/// the pipeline starts playing and is what buffer timestamps are compared with. Clones
/// share one wait: what [`Clock::playing`], [`Clock::paused`] and [`Clock::unlock`] tell
/// reaches the producer waiting on any of them.
#[derive(Clone)]
pub struct Clock {
    inner: Arc<Inner>,
}

struct Inner {
    element: glib::WeakRef<gst::Element>,
    wait: Mutex<Wait>,
    changed: Condvar,
}

/// What the producer's wait depends on.
#[derive(Default)]
struct Wait {
    /// The element is PLAYING: its clock and base time give the running time.
    playing: bool,
    /// Unlocked for good: every wait, now or to come, returns false.
    flushing: bool,
    /// The clock id being waited on, for the element to unschedule.
    pending: Option<gst::SingleShotClockId>,
}

impl Clock {
    /// The clock of `element`'s pipeline (held weakly: the element may own its producer).
    /// It counts as not playing until [`Clock::playing`] is called.
    pub fn of(element: &gst::Element) -> Clock {
        Clock {
            inner: Arc::new(Inner {
                element: element.downgrade(),
                wait: Mutex::new(Wait::default()),
                changed: Condvar::new(),
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Wait> {
        self.inner.wait.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_and_base(&self) -> (Option<gst::Clock>, Option<gst::ClockTime>) {
        match self.inner.element.upgrade() {
            Some(e) => (e.clock(), e.base_time()),
            None => (None, None),
        }
    }

    /// The running time, once the pipeline plays.
    pub fn running_time(&self) -> Option<Duration> {
        let (clock, base) = self.now_and_base();
        let now = clock?.time().checked_sub(base?)?;
        Some(Duration::from_nanos(now.nseconds()))
    }

    /// The element went to PLAYING (its clock and base time are set): a producer waiting
    /// for the running time starts its clock wait.
    pub fn playing(&self) {
        self.lock().playing = true;
        self.inner.changed.notify_all();
    }

    /// The element left PLAYING: the clock wait in progress is unscheduled, and the
    /// producer waits for PLAYING again (with its new base time).
    pub fn paused(&self) {
        let mut w = self.lock();
        w.playing = false;
        if let Some(id) = w.pending.as_ref() {
            id.unschedule();
        }
        drop(w);
        self.inner.changed.notify_all();
    }

    /// Ends the wait in progress and every one to come (they return false): an element's
    /// unlock, for a stop or the end of the run.
    pub fn unlock(&self) {
        let mut w = self.lock();
        w.flushing = true;
        if let Some(id) = w.pending.as_ref() {
            id.unschedule();
        }
        drop(w);
        self.inner.changed.notify_all();
    }

    /// Waits until the running time reaches `t` (at once if it has), first for the
    /// pipeline to play if it does not. False when unlocked, or the element is gone.
    pub fn wait_until(&self, t: Duration) -> bool {
        let mut w = self.lock();
        loop {
            if w.flushing {
                return false;
            }
            if !w.playing {
                w = self
                    .inner
                    .changed
                    .wait(w)
                    .unwrap_or_else(|e| e.into_inner());
                continue;
            }
            let (clock, base) = match self.now_and_base() {
                (Some(clock), Some(base)) => (clock, base),
                // Playing without a clock: the element was taken out of its pipeline.
                // The next state change says what to do.
                (None, _) | (_, None) if self.inner.element.upgrade().is_some() => {
                    w.playing = false;
                    continue;
                }
                _ => return false,
            };
            let at = base + gst::ClockTime::from_nseconds(t.as_nanos() as u64);
            let id = clock.new_single_shot_id(at);
            // Set under the lock, so an unschedule either finds it or is seen below:
            // an id unscheduled before its wait returns from it at once.
            w.pending = Some(id.clone());
            drop(w);
            let (waited, _) = id.wait();
            w = self.lock();
            w.pending = None;
            match waited {
                // Paused or unlocked: the loop says which.
                Err(gst::ClockError::Unscheduled) => continue,
                // On time, late (Early: the time had passed), or a clock that can't
                // wait: the frame goes now.
                _ => return true,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gstreamer_check as gst_check;

    /// A pipeline with a test clock, to wait on without wall time.
    fn element() -> (gst::Pipeline, gst::Element, gst_check::TestClock) {
        gst::init().unwrap();
        let pipeline = gst::Pipeline::new();
        let element = gst::ElementFactory::make("fakesrc").build().unwrap();
        pipeline.add(&element).unwrap();
        let clock = gst_check::TestClock::new();
        element.set_clock(Some(&clock)).unwrap();
        element.set_base_time(gst::ClockTime::ZERO);
        (pipeline, element, clock)
    }

    #[test]
    fn a_wait_before_playing_ends_when_unlocked() {
        let (_pipeline, element, _test_clock) = element();
        let clock = Clock::of(&element);
        let waiter = {
            let clock = clock.clone();
            std::thread::spawn(move || clock.wait_until(Duration::from_secs(1)))
        };
        clock.unlock();
        assert!(
            !waiter.join().unwrap(),
            "an unlocked wait said its time came"
        );
        assert!(
            !clock.wait_until(Duration::ZERO),
            "a wait after the unlock waited"
        );
    }

    #[test]
    fn a_clock_wait_is_unscheduled_by_unlock() {
        let (_pipeline, element, test_clock) = element();
        let clock = Clock::of(&element);
        clock.playing();
        let waiter = {
            let clock = clock.clone();
            std::thread::spawn(move || clock.wait_until(Duration::from_secs(10)))
        };
        // The producer is in its clock wait: unlock it without the time coming.
        test_clock.wait_for_next_pending_id();
        clock.unlock();
        assert!(
            !waiter.join().unwrap(),
            "an unscheduled wait said its time came"
        );
    }

    #[test]
    fn a_wait_ends_when_its_time_comes_after_playing() {
        let (_pipeline, element, test_clock) = element();
        let clock = Clock::of(&element);
        let waiter = {
            let clock = clock.clone();
            std::thread::spawn(move || clock.wait_until(Duration::from_millis(40)))
        };
        clock.playing();
        let id = test_clock.wait_for_next_pending_id();
        assert_eq!(id.time(), gst::ClockTime::from_mseconds(40));
        test_clock.set_time(gst::ClockTime::from_mseconds(40));
        test_clock.process_next_clock_id();
        assert!(waiter.join().unwrap(), "the wait did not end at its time");
    }

    #[test]
    fn pausing_unschedules_the_wait_and_playing_again_waits_anew() {
        let (_pipeline, element, test_clock) = element();
        let clock = Clock::of(&element);
        clock.playing();
        let waiter = {
            let clock = clock.clone();
            std::thread::spawn(move || clock.wait_until(Duration::from_millis(40)))
        };
        test_clock.wait_for_next_pending_id();
        clock.paused();
        // Played again with a later base time: the target moves with it.
        element.set_base_time(gst::ClockTime::from_mseconds(100));
        clock.playing();
        let id = test_clock.wait_for_next_pending_id();
        assert_eq!(id.time(), gst::ClockTime::from_mseconds(140));
        test_clock.set_time(gst::ClockTime::from_mseconds(140));
        test_clock.process_next_clock_id();
        assert!(waiter.join().unwrap());
    }
}
