//! A latency histogram in Prometheus's buckets, with the recent values kept for medians.

use std::collections::VecDeque;
use std::fmt::Write;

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

    /// Appends the histogram in Prometheus's text format.
    pub fn write(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        for (bound, count) in BUCKETS.iter().zip(self.counts) {
            let _ = writeln!(out, "{name}_bucket{{le=\"{bound}\"}} {count}");
        }
        let _ = writeln!(
            out,
            "{name}_bucket{{le=\"+Inf\"}} {}\n{name}_sum {}\n{name}_count {}",
            self.count, self.sum, self.count
        );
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
        let mut text = String::new();
        h.write(&mut text, "x", "help");
        assert!(text.contains("x_bucket{le=\"0.025\"} 1"), "{text}");
        assert!(text.contains("x_bucket{le=\"0.15\"} 4"), "{text}");
        assert!(text.contains("x_bucket{le=\"+Inf\"} 5"), "{text}");
        assert!(text.contains("x_count 5"), "{text}");
    }
}
