//! A latency histogram in Prometheus's buckets, with the recent values kept for medians.

use std::collections::VecDeque;

/// Upper bounds of the buckets, in seconds.
const BUCKETS: &[f64] = &[0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0, 2.0, 5.0];
/// How many recent values the median is taken over.
const RECENT: usize = 1024;

#[derive(Debug, Default)]
pub struct Histogram {
    counts: [u64; 11],
    count: u64,
    sum: f64,
    recent: VecDeque<f64>,
}

impl Histogram {
    pub fn observe(&mut self, seconds: f64) {
        for (bound, count) in BUCKETS.iter().zip(self.counts.iter_mut()) {
            if seconds <= *bound {
                *count += 1;
            }
        }
        self.count += 1;
        self.sum += seconds;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(seconds);
    }

    pub fn median(&self) -> Option<f64> {
        let mut values: Vec<f64> = self.recent.iter().copied().collect();
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        Some(values[values.len() / 2])
    }

    /// The buckets: each upper bound (the last infinite) with the values that fell in it
    /// and in no lower one.
    pub fn buckets(&self) -> Vec<(f64, u64)> {
        let mut below = 0;
        let mut buckets: Vec<(f64, u64)> = BUCKETS
            .iter()
            .zip(self.counts)
            .map(|(bound, cumulative)| {
                let in_it = cumulative - below;
                below = cumulative;
                (*bound, in_it)
            })
            .collect();
        buckets.push((f64::INFINITY, self.count - below));
        buckets
    }

    /// How many values were observed, and their sum.
    pub fn count_and_sum(&self) -> (u64, f64) {
        (self.count, self.sum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_cumulative_and_the_median_is_the_middle() {
        let mut h = Histogram::default();
        for v in [0.01, 0.06, 0.12, 0.12, 3.0] {
            h.observe(v);
        }
        assert_eq!(h.median(), Some(0.12));
        let buckets = h.buckets();
        let at = |bound: f64| buckets.iter().find(|b| b.0 == bound).unwrap().1;
        assert_eq!((at(0.025), at(0.075), at(0.15), at(5.0)), (1, 1, 2, 1));
        assert_eq!(buckets.last(), Some(&(f64::INFINITY, 0)));
        assert_eq!(buckets.iter().map(|b| b.1).sum::<u64>(), 5);
        assert_eq!(h.count_and_sum().0, 5);
    }
}
