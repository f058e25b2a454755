//! The splat weights of the flows a morpher has met, computed once per flow and kept:
//! models hand over their flows unprepared, and computing the weights was most of a frame.

use std::collections::HashMap;
use std::sync::Arc;

use super::{Settings, weights};
use crate::flow::{Rect, SparseFlow};

/// What identifies a flow's contents cheaply: its buffer, size and rectangle, and a
/// sample of its values, so a flow freed and another allocated in its place is not
/// mistaken for it.
#[derive(PartialEq)]
struct Stamp {
    u: usize,
    len: usize,
    rect: Rect,
    back: usize,
    sample: u64,
}

impl Stamp {
    fn of(flow: &SparseFlow, back: &SparseFlow) -> Stamp {
        let n = flow.u.len();
        let mut sample = 0xcbf2_9ce4_8422_2325u64;
        for k in 0..64.min(n) {
            let j = k * n / 64.min(n);
            for bits in [flow.u[j].to_bits(), flow.v[j].to_bits()] {
                sample = (sample ^ u64::from(bits)).wrapping_mul(0x100_0000_01b3);
            }
        }
        Stamp {
            u: flow.u.as_ptr() as usize,
            len: n,
            rect: flow.rect,
            back: back.u.as_ptr() as usize,
            sample,
        }
    }
}

/// A flow and its flow back, by address.
type Key = (usize, usize);

#[derive(Default)]
pub(super) struct Weights {
    known: HashMap<Key, (Stamp, Arc<Vec<f32>>)>,
}

impl Weights {
    /// The splat weights of `flow` (with `back`, the flow the other way), per pixel of its
    /// rectangle: its own if prepared, else computed on first sight and kept.
    pub(super) fn of<'f>(
        &mut self,
        flow: &'f SparseFlow,
        back: &SparseFlow,
        settings: &Settings,
    ) -> Zs<'f> {
        if flow.weight.len() == flow.u.len() {
            return Zs::Prepared(&flow.weight);
        }
        let key = (
            flow as *const SparseFlow as usize,
            back as *const SparseFlow as usize,
        );
        let stamp = Stamp::of(flow, back);
        if let Some((known, w)) = self.known.get(&key)
            && *known == stamp
        {
            return Zs::Kept(Arc::clone(w));
        }
        let w = Arc::new(weights(flow, back, settings));
        self.known.insert(key, (stamp, Arc::clone(&w)));
        Zs::Kept(w)
    }
}

/// A flow's splat weights: its own, or kept here.
pub(super) enum Zs<'f> {
    Prepared(&'f [f32]),
    Kept(Arc<Vec<f32>>),
}

impl std::ops::Deref for Zs<'_> {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match self {
            Zs::Prepared(w) => w,
            Zs::Kept(w) => w,
        }
    }
}
