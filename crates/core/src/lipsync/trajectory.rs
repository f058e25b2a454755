//! Trajectory smoothing after Ezzat, Geiger & Poggio (2002): the smoothest path through
//! per-sample targets, held tight where they are certain and loose elsewhere.
//!
//! Minimises Σ cₖ (yₖ − mₖ)² + λ Σ (yₖ₊₁ − 2yₖ + yₖ₋₁)²: a target of high confidence cₖ (a
//! closure, a pause) is met, one of low confidence (an alveolar between two vowels) gives
//! way to the smoothness term. The normal equations (diag(c) + λ DᵀD) y = c·m are
//! symmetric, positive definite and banded, two diagonals each side: a banded Cholesky
//! factor solves them in O(n) for every channel at once.

/// The factor L (A = L Lᵀ) of one smoothing problem, as its three diagonals.
#[derive(Debug, Default)]
pub struct Factor {
    diagonal: Vec<f64>,
    below: Vec<f64>,
    two_below: Vec<f64>,
}

impl Factor {
    /// Factors diag(`confidence`) + `lambda` DᵀD, reusing this factor's memory.
    pub fn factor(&mut self, confidence: &[f64], lambda: f64) {
        let n = confidence.len();
        let (d, b, b2) = (&mut self.diagonal, &mut self.below, &mut self.two_below);
        d.clear();
        d.extend_from_slice(confidence);
        b.clear();
        b.resize(n, 0.0);
        b2.clear();
        b2.resize(n, 0.0);
        // A's entries, row k: d[k] = A[k][k], b[k] = A[k][k−1], b2[k] = A[k][k−2].
        for r in 0..n.saturating_sub(2) {
            let taps = [(r, 1.0), (r + 1, -2.0), (r + 2, 1.0)];
            for &(i, di) in &taps {
                for &(j, dj) in &taps {
                    let v = lambda * di * dj;
                    match i.checked_sub(j) {
                        Some(0) => d[i] += v,
                        Some(1) => b[i] += v,
                        Some(2) => b2[i] += v,
                        _ => {}
                    }
                }
            }
        }
        for k in 0..n {
            if k >= 2 {
                b2[k] /= d[k - 2];
            }
            if k >= 1 {
                let other = if k >= 2 { b2[k] * b[k - 1] } else { 0.0 };
                b[k] = (b[k] - other) / d[k - 1];
            }
            let rest = d[k] - b[k] * b[k] - b2[k] * b2[k];
            d[k] = rest.max(f64::MIN_POSITIVE).sqrt();
        }
    }

    /// Solves A y = `confidence` · `y` in place: `y` holds the targets and becomes the path.
    pub fn solve(&self, confidence: &[f64], y: &mut [f64]) {
        let (d, b, b2) = (&self.diagonal, &self.below, &self.two_below);
        let n = y.len();
        for k in 0..n {
            let mut s = y[k] * confidence[k];
            if k >= 1 {
                s -= b[k] * y[k - 1];
            }
            if k >= 2 {
                s -= b2[k] * y[k - 2];
            }
            y[k] = s / d[k];
        }
        for k in (0..n).rev() {
            let mut s = y[k];
            if k + 1 < n {
                s -= b[k + 1] * y[k + 1];
            }
            if k + 2 < n {
                s -= b2[k + 2] * y[k + 2];
            }
            y[k] = s / d[k];
        }
    }
}

/// Solves the smoothing problem for `confidence` and, per channel, the targets
/// `channels[c][k]` (replaced by the smoothed path).
pub fn smooth(confidence: &[f64], lambda: f64, channels: &mut [Vec<f64>], factor: &mut Factor) {
    factor.factor(confidence, lambda);
    for y in channels.iter_mut() {
        factor.solve(confidence, y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smoothed(targets: &[f64], confidence: &[f64], lambda: f64) -> Vec<f64> {
        let mut y = vec![targets.to_vec()];
        smooth(confidence, lambda, &mut y, &mut Factor::default());
        y.pop().unwrap()
    }

    #[test]
    fn without_smoothing_the_targets_are_met() {
        let y = smoothed(&[0.0, 1.0, 0.0, 1.0], &[1.0; 4], 0.0);
        for (got, want) in y.iter().zip([0.0, 1.0, 0.0, 1.0]) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
    }

    #[test]
    fn a_straight_line_is_already_smooth() {
        let line: Vec<f64> = (0..9).map(|k| 0.5 + 0.1 * k as f64).collect();
        let y = smoothed(&line, &[1.0; 9], 50.0);
        for (got, want) in y.iter().zip(&line) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
    }

    #[test]
    fn the_banded_solution_satisfies_the_normal_equations() {
        // (diag(c) + λ DᵀD) y = c·m, checked densely on an uneven problem.
        let n = 23;
        let m: Vec<f64> = (0..n).map(|k| ((k * 7 % 5) as f64).sin()).collect();
        let c: Vec<f64> = (0..n).map(|k| [0.3, 1e3, 2.0, 40.0][k % 4]).collect();
        let lambda = 81.0;
        let y = smoothed(&m, &c, lambda);
        let mut a = vec![vec![0.0; n]; n];
        for k in 0..n {
            a[k][k] = c[k];
        }
        for r in 0..n - 2 {
            let taps = [(r, 1.0), (r + 1, -2.0), (r + 2, 1.0)];
            for &(i, di) in &taps {
                for &(j, dj) in &taps {
                    a[i][j] += lambda * di * dj;
                }
            }
        }
        for i in 0..n {
            let lhs: f64 = (0..n).map(|j| a[i][j] * y[j]).sum();
            let rhs = c[i] * m[i];
            assert!(
                (lhs - rhs).abs() < 1e-6 * (1.0 + rhs.abs()),
                "row {i}: {lhs} ≠ {rhs}"
            );
        }
    }

    #[test]
    fn a_loose_peak_between_two_certain_closures_undershoots() {
        // Closed (0) held tight at frames 0–2 and 6–8, open (1) wished for at 3–5.
        let targets = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
        let confidence = [1e4, 1e4, 1e4, 1.0, 1.0, 1.0, 1e4, 1e4, 1e4];
        let y = smoothed(&targets, &confidence, 2.0);
        for k in [0, 1, 2, 6, 7, 8] {
            assert!(y[k].abs() < 0.01, "closure {k} not met: {y:?}");
        }
        assert!(
            y[4] > 0.2 && y[4] < 0.9,
            "the peak is not an undershoot: {y:?}"
        );
        // And it is smoother: a smaller total of |second differences| than the targets'.
        let rough =
            |v: &[f64]| -> f64 { v.windows(3).map(|w| (w[0] - 2.0 * w[1] + w[2]).abs()).sum() };
        assert!(rough(&y) < rough(&targets));
    }
}
