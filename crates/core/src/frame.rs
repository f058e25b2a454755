//! What the face stages hand on: pictures of frames, which go back to their pool when
//! dropped (a frame crosses from the drawing thread to the video pad's, and allocating
//! 300 KB for each one made the allocator map, fault in and zero fresh pages frame after
//! frame); media in presentation order; the shape of the two streams.

use std::ops::{Deref, DerefMut};
use std::sync::{Arc, Mutex, Weak};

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
    /// Frame `index` (shown at index / fps), RGB rows without padding.
    Video { index: u64, rgb: Picture },
    /// Mono samples starting at sample `offset`.
    Audio { offset: u64, samples: Vec<i16> },
}

/// The shape of the two streams.
#[derive(Debug, Clone, Copy)]
pub struct Format {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub sample_rate: u32,
}
