//! The pipeline's clock as a live producer sees it.

use std::time::Duration;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

/// An element's clock as a live producer sees it: the running time, which starts when
/// the pipeline starts playing and is what buffer timestamps are compared with.
#[derive(Clone)]
pub struct Clock {
    element: glib::WeakRef<gst::Element>,
}

impl Clock {
    /// The clock of `element`'s pipeline (held weakly: the element may own its producer).
    pub fn of(element: &gst::Element) -> Clock {
        Clock {
            element: element.downgrade(),
        }
    }

    fn now_and_base(&self) -> (Option<gst::Clock>, Option<gst::ClockTime>) {
        match self.element.upgrade() {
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

    /// Waits until the running time reaches `t`; returns at once if it has. Before the
    /// pipeline plays there is no running time: it waits a little and returns false, for
    /// the caller to check whether it should still wait.
    pub fn wait_until(&self, t: Duration) -> bool {
        let (Some(clock), Some(base)) = self.now_and_base() else {
            std::thread::sleep(Duration::from_millis(5));
            return false;
        };
        let at = base + gst::ClockTime::from_nseconds(t.as_nanos() as u64);
        let _ = clock.new_single_shot_id(at).wait();
        true
    }
}
