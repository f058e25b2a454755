//! Trajectory smoothing after Ezzat, Geiger & Poggio (2002): the smoothest path through a
//! window of per-frame targets, held tight where they are certain and loose elsewhere.
//!
//! Minimises Σ cₖ (yₖ − mₖ)² + λ Σ (yₖ₊₁ − 2yₖ + yₖ₋₁)²: a target of high confidence cₖ (a
//! closure, a pause) is met, one of confidence 1 (a vowel between two closures) gives way
//! to the smoothness term, so short phones undershoot as real lips do.

/// Solves the smoothing problem for one window: `confidence[k]` and, per channel, the
/// targets `channels[c][k]` (replaced by the smoothed path). `scratch` holds the factor.
pub fn smooth(confidence: &[f64], lambda: f64, channels: &mut [Vec<f64>], scratch: &mut Vec<f64>) {
    let n = confidence.len();
    if n == 0 {
        return;
    }
    // A = diag(c) + λ DᵀD, D the (n−2)×n second difference: symmetric, banded (two
    // diagonals each side), positive definite since every cₖ > 0. Dense: n is a window of
    // a few dozen frames.
    scratch.clear();
    scratch.resize(n * n, 0.0);
    let a = scratch.as_mut_slice();
    for (k, &c) in confidence.iter().enumerate() {
        a[k * n + k] = c;
    }
    for r in 0..n.saturating_sub(2) {
        let taps = [(r, 1.0), (r + 1, -2.0), (r + 2, 1.0)];
        for &(i, di) in &taps {
            for &(j, dj) in &taps {
                a[i * n + j] += lambda * di * dj;
            }
        }
    }
    cholesky(a, n);
    for y in channels.iter_mut() {
        for (k, &c) in confidence.iter().enumerate() {
            y[k] *= c;
        }
        solve(a, n, y);
    }
}

/// In place: the lower triangle of `a` becomes L with A = L Lᵀ.
fn cholesky(a: &mut [f64], n: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let d = d.max(f64::MIN_POSITIVE).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
}

/// Solves L Lᵀ y = b in place.
fn solve(l: &[f64], n: usize, y: &mut [f64]) {
    for i in 0..n {
        let mut s = y[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_smoothing_the_targets_are_met() {
        let mut y = vec![vec![0.0, 1.0, 0.0, 1.0]];
        smooth(&[1.0; 4], 0.0, &mut y, &mut Vec::new());
        for (got, want) in y[0].iter().zip([0.0, 1.0, 0.0, 1.0]) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
    }

    #[test]
    fn a_straight_line_is_already_smooth() {
        let line: Vec<f64> = (0..9).map(|k| 0.5 + 0.1 * k as f64).collect();
        let mut y = vec![line.clone()];
        smooth(&[1.0; 9], 50.0, &mut y, &mut Vec::new());
        for (got, want) in y[0].iter().zip(&line) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
    }

    #[test]
    fn a_loose_peak_between_two_certain_closures_undershoots() {
        // Closed (0) held tight at frames 0–2 and 6–8, open (1) wished for at 3–5.
        let targets = vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
        let confidence = [1e4, 1e4, 1e4, 1.0, 1.0, 1.0, 1e4, 1e4, 1e4];
        let mut y = vec![targets];
        smooth(&confidence, 2.0, &mut y, &mut Vec::new());
        let y = &y[0];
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
        assert!(rough(y) < rough(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]));
    }
}
