//! What the face stages hand on: pictures of frames, which go back to their pool when
//! dropped (a frame crosses from the drawing thread to the video pad's, and allocating
//! 300 KB for each one made the allocator map, fault in and zero fresh pages frame after
//! frame); media in presentation order; the shape of the two streams.

use std::num::NonZero;
use std::ops::Range;
use std::ops::{Deref, DerefMut};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use crate::life::warp::HeadPose;

/// Pictures a pool keeps for reuse: more than the frames in flight between the drawing
/// and the pad (the pad's queue, the one it converts, the one it keeps to compare).
const SPARE: usize = 16;

type Spares = Mutex<Vec<Vec<u8>>>;

/// The bytes of one frame (RGB rows without padding); back to its pool when dropped.
pub struct Picture {
    bytes: Vec<u8>,
    home: Weak<Spares>,
}

impl Default for Picture {
    fn default() -> Picture {
        Vec::new().into()
    }
}

impl From<Vec<u8>> for Picture {
    /// A picture of no pool.
    fn from(bytes: Vec<u8>) -> Picture {
        Picture {
            bytes,
            home: Weak::new(),
        }
    }
}

impl Deref for Picture {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        &self.bytes
    }
}

impl DerefMut for Picture {
    fn deref_mut(&mut self) -> &mut [u8] {
        &mut self.bytes
    }
}

impl Drop for Picture {
    fn drop(&mut self) {
        if let Some(home) = self.home.upgrade() {
            let mut spares = home.lock().unwrap_or_else(|e| e.into_inner());
            if spares.len() < SPARE {
                spares.push(std::mem::take(&mut self.bytes));
            }
        }
    }
}

/// Where a producer's pictures come from and go back to.
#[derive(Default)]
pub struct PicturePool {
    spares: Arc<Spares>,
}

impl PicturePool {
    pub fn new() -> PicturePool {
        PicturePool::default()
    }

    /// A picture holding a copy of `pixels`, in a reused buffer when one is free.
    pub fn copy(&self, pixels: &[u8]) -> Picture {
        let spare = self.spares.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut bytes = spare.unwrap_or_default();
        bytes.clear();
        bytes.extend_from_slice(pixels);
        Picture {
            bytes,
            home: Arc::downgrade(&self.spares),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dropped_picture_lends_its_buffer_to_the_next() {
        let pool = PicturePool::new();
        let first = pool.copy(&[1, 2, 3]);
        let at = first.as_ptr();
        drop(first);
        let second = pool.copy(&[4, 5, 6]);
        assert_eq!(second.as_ptr(), at, "the buffer was not reused");
        assert_eq!(&*second, &[4, 5, 6]);
        // Held pictures are distinct, and one that outlives its pool is simply freed.
        let third = pool.copy(&[7, 8, 9]);
        assert_ne!(third.as_ptr(), second.as_ptr());
        drop(pool);
        drop(third);
        assert_eq!(&*Picture::from(vec![1]), &[1]);
    }
}

/// What a producer hands the element's pads, in presentation order.
pub enum Media {
    /// Frame `index` (shown at index / fps), RGB rows without padding, and where its head
    /// goes, drawn as it is converted (None: where it is in `rgb`).
    Video {
        index: u64,
        rgb: Picture,
        head: Option<HeadPose>,
    },
    /// Mono samples starting at sample `offset`.
    Audio { offset: u64, samples: Vec<i16> },
}

/// The shape of the two streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Format {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub sample_rate: u32,
}

impl Format {
    /// The timebase of the two streams.
    pub fn timebase(&self) -> Timebase {
        Timebase::new(self.fps, self.sample_rate)
    }
}

const NS_PER_SECOND: u128 = 1_000_000_000;

/// The one timebase of a face's two streams: frame `i` of `fps` and sample `n` of
/// `sample_rate` against time in nanoseconds. A start is rounded down to its nanosecond
/// (frame 1 at 30 fps starts at 33 333 333 ns), a frame's first sample is the one its
/// start falls in, and a time maps back to the frame (or sample) starting at or
/// after it: so `frame_at_or_after(frame_ns(i)) == i`. Integers throughout (u128 inside,
/// so nothing overflows before the u64 result would).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timebase {
    pub fps: u32,
    pub sample_rate: u32,
}

impl Timebase {
    pub fn new(fps: u32, sample_rate: u32) -> Timebase {
        Timebase { fps, sample_rate }
    }

    /// ⌊n × 10⁹ / per_second⌋; None for a rate of zero or past u64.
    fn ns(n: u64, per_second: u32) -> Option<u64> {
        let ns = u128::from(n) * NS_PER_SECOND / u128::from(NonZero::new(per_second)?.get());
        u64::try_from(ns).ok()
    }

    /// ⌈t × per_second / 10⁹⌉: the first index starting at or after `t` ns.
    fn at_or_after(t: u64, per_second: u32) -> u64 {
        let n = (u128::from(t) * u128::from(per_second)).div_ceil(NS_PER_SECOND);
        u64::try_from(n).unwrap_or(u64::MAX)
    }

    /// Frame `i`'s start in nanoseconds (None past u64, or at 0 fps).
    pub fn frame_ns(&self, i: u64) -> Option<u64> {
        Self::ns(i, self.fps)
    }

    /// Frame `i`'s start (saturating at the largest duration).
    pub fn frame_start(&self, i: u64) -> Duration {
        Duration::from_nanos(self.frame_ns(i).unwrap_or(u64::MAX))
    }

    /// The first frame starting at or after `t` ns.
    pub fn frame_at_or_after(&self, t: u64) -> u64 {
        Self::at_or_after(t, self.fps)
    }

    /// Sample `n`'s start in nanoseconds (None past u64, or at 0 Hz).
    pub fn sample_ns(&self, n: u64) -> Option<u64> {
        Self::ns(n, self.sample_rate)
    }

    /// Sample `n`'s start (saturating at the largest duration).
    pub fn sample_start(&self, n: u64) -> Duration {
        Duration::from_nanos(self.sample_ns(n).unwrap_or(u64::MAX))
    }

    /// The samples starting before `t` ns: the first sample at or after it.
    pub fn samples_before(&self, t: u64) -> u64 {
        Self::at_or_after(t, self.sample_rate)
    }

    /// Frame `i`'s first sample, ⌊i × rate / fps⌋: the one its start falls in (0 at
    /// 0 fps).
    pub fn frame_first_sample(&self, i: u64) -> u64 {
        match NonZero::new(self.fps) {
            Some(fps) => {
                let n = u128::from(i) * u128::from(self.sample_rate) / u128::from(fps.get());
                u64::try_from(n).unwrap_or(u64::MAX)
            }
            None => 0,
        }
    }

    /// Frame `i`'s samples: from its first to the next frame's first.
    pub fn frame_samples(&self, i: u64) -> Range<u64> {
        self.frame_first_sample(i)..self.frame_first_sample(i.saturating_add(1))
    }
}

#[cfg(test)]
mod timebase_tests {
    use super::*;

    #[test]
    fn starts_round_down_to_the_nanosecond() {
        let tb = Timebase::new(30, 16_000);
        assert_eq!(tb.frame_ns(0), Some(0));
        assert_eq!(tb.frame_ns(1), Some(33_333_333));
        assert_eq!(tb.frame_ns(2), Some(66_666_666));
        assert_eq!(tb.frame_ns(3), Some(100_000_000));
        assert_eq!(tb.frame_start(1), Duration::from_nanos(33_333_333));
        assert_eq!(Timebase::new(25, 22_050).sample_ns(1), Some(45_351));
        assert_eq!(tb.frame_samples(1), 533..1066);
        assert_eq!(Timebase::new(30, 22_050).frame_samples(0), 0..735);
        assert_eq!(Timebase::new(29, 48_000).frame_samples(1), 1655..3310);
    }

    #[test]
    fn a_start_maps_back_to_its_own_frame_and_a_nanosecond_later_to_the_next() {
        let tb = Timebase::new(30, 16_000);
        assert_eq!(tb.frame_at_or_after(33_333_333), 1);
        assert_eq!(tb.frame_at_or_after(33_333_334), 2);
        assert_eq!(tb.frame_at_or_after(0), 0);
        assert_eq!(tb.frame_at_or_after(1), 1);
        assert_eq!(tb.samples_before(tb.sample_ns(7).unwrap() + 1), 8);
    }

    #[test]
    fn indices_round_trip_through_their_times() {
        for fps in [25, 29, 30, 60, 120] {
            for rate in [16_000, 22_050, 48_000] {
                let tb = Timebase::new(fps, rate);
                for i in (0..100_000).chain([u64::from(u32::MAX), 1 << 34]) {
                    let t = tb.frame_ns(i).unwrap();
                    assert_eq!(tb.frame_at_or_after(t), i, "{fps} fps, frame {i}");
                    let s = tb.sample_ns(i).unwrap();
                    assert_eq!(tb.samples_before(s), i, "{rate} Hz, sample {i}");
                    // A frame's first sample is the one its start falls in.
                    let first = tb.frame_first_sample(i);
                    let (from, to) = (tb.sample_ns(first), tb.sample_ns(first + 1));
                    assert!(from.unwrap() <= t && t <= to.unwrap(), "{fps}/{rate} {i}");
                }
            }
        }
    }

    #[test]
    fn zero_rates_and_overflow_give_no_time_rather_than_a_panic() {
        let tb = Timebase::new(0, 0);
        assert_eq!(tb.frame_ns(5), None);
        assert_eq!(tb.sample_ns(5), None);
        assert_eq!(tb.frame_first_sample(5), 0);
        assert_eq!(tb.frame_at_or_after(u64::MAX), 0);
        let tb = Timebase::new(1, 1);
        assert_eq!(tb.frame_ns(u64::MAX), None);
        assert_eq!(tb.frame_start(u64::MAX), Duration::from_nanos(u64::MAX));
        assert_eq!(
            Timebase::new(120, 48_000).frame_at_or_after(u64::MAX),
            2_213_609_288_846
        );
    }
}
