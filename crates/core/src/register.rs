//! Global registration: the transform (translation, similarity or affine) that best maps a
//! reference image onto another image over a weighted region, with a gain and bias for
//! light that changes between them.
//!
//! The method is Lucas–Kanade on a pyramid: an exhaustive translation search on the
//! coarsest level finds head moves of a quarter of the image, then Gauss–Newton steps on
//! every level refine the transform. Residuals are weighted by Huber's function with a
//! scale from their median absolute deviation, so what the transform can't explain (an
//! eye that blinks, a mouth that moves) doesn't pull it.

use crate::flow::Plane;

/// The family of transforms to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// A shift: 2 parameters.
    Translation,
    /// Shift, rotation and uniform scale: 4 parameters.
    Similarity,
    /// Any affine map: 6 parameters.
    Affine,
}

impl Motion {
    /// Each parameter's displacement field, an affine map of normalized coordinates
    /// (x̃, ỹ): `[a, b, c, d, e, f]` moves (x̃, ỹ) by (a·x̃ + b·ỹ + c, d·x̃ + e·ỹ + f).
    fn basis(self) -> &'static [[f64; 6]] {
        const SHIFT: [[f64; 6]; 2] = [
            [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        ];
        match self {
            Motion::Translation => &SHIFT,
            Motion::Similarity => &[
                SHIFT[0],
                SHIFT[1],
                [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0, 1.0, 0.0, 0.0],
            ],
            Motion::Affine => &[
                SHIFT[0],
                SHIFT[1],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            ],
        }
    }
}

/// An affine map of the plane: (x, y) ↦ (m₀x + m₁y + m₂, m₃x + m₄y + m₅).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    pub m: [f64; 6],
}

impl Affine {
    pub const IDENTITY: Affine = Affine {
        m: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    };

    pub fn translation(dx: f64, dy: f64) -> Affine {
        Affine {
            m: [1.0, 0.0, dx, 0.0, 1.0, dy],
        }
    }

    /// Scale `s` and rotation `degrees` about (cx, cy), then a shift by (dx, dy).
    pub fn similarity(s: f64, degrees: f64, cx: f64, cy: f64, dx: f64, dy: f64) -> Affine {
        let (sin, cos) = degrees.to_radians().sin_cos();
        let (a, b) = (s * cos, s * sin);
        Affine {
            m: [
                a,
                -b,
                cx - a * cx + b * cy + dx,
                b,
                a,
                cy - b * cx - a * cy + dy,
            ],
        }
    }

    #[inline]
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let m = &self.m;
        (m[0] * x + m[1] * y + m[2], m[3] * x + m[4] * y + m[5])
    }

    /// `self` after `first`: x ↦ self(first(x)).
    pub fn after(&self, first: &Affine) -> Affine {
        let (a, b) = (&self.m, &first.m);
        Affine {
            m: [
                a[0] * b[0] + a[1] * b[3],
                a[0] * b[1] + a[1] * b[4],
                a[0] * b[2] + a[1] * b[5] + a[2],
                a[3] * b[0] + a[4] * b[3],
                a[3] * b[1] + a[4] * b[4],
                a[3] * b[2] + a[4] * b[5] + a[5],
            ],
        }
    }

    pub fn inverse(&self) -> Option<Affine> {
        let m = &self.m;
        let det = m[0] * m[4] - m[1] * m[3];
        if det.abs() < 1e-12 {
            return None;
        }
        let (a, b, c, d) = (m[4] / det, -m[1] / det, -m[3] / det, m[0] / det);
        Some(Affine {
            m: [a, b, -(a * m[2] + b * m[5]), c, d, -(c * m[2] + d * m[5])],
        })
    }

    /// The mean scale (square root of the determinant).
    pub fn scale(&self) -> f64 {
        (self.m[0] * self.m[4] - self.m[1] * self.m[3]).abs().sqrt()
    }

    /// The rotation, in degrees (of the linear part's first column).
    pub fn rotation_degrees(&self) -> f64 {
        self.m[3].atan2(self.m[0]).to_degrees()
    }

    /// How far apart the two maps put the points of a rectangle, at most (its corners).
    pub fn distance(&self, other: &Affine, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
            .iter()
            .map(|&(x, y)| {
                let (a, b) = (self.apply(x, y), other.apply(x, y));
                ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    }
}

/// A fitted transform and how well it fits.
#[derive(Debug, Clone, Copy)]
pub struct Registration {
    /// Maps reference coordinates to the image's: the image sampled at `transform(x)` is
    /// the reference at `x`.
    pub transform: Affine,
    /// Light: reference ≈ gain · image + bias.
    pub gain: f32,
    pub bias: f32,
    /// Weighted RMS difference over the region, in 8-bit grey levels, with no transform
    /// and with the fitted one (light corrected).
    pub rms_before: f32,
    pub rms_after: f32,
}

/// Fits `motion` so that `image`, warped by it, matches `reference` where `weight` > 0.
/// `weight` has the reference's size; images are luma in [0, 1].
pub fn register(reference: &Plane, image: &Plane, weight: &Plane, motion: Motion) -> Registration {
    assert_eq!(
        (reference.width, reference.height),
        (weight.width, weight.height)
    );
    let levels = pyramid_levels(reference.width.min(reference.height));
    let refs = pyramid(reference, levels);
    let imgs = pyramid(image, levels);
    let weights = mask_pyramid(weight, levels);

    let top = levels - 1;
    let mut transform = coarse_shift(&refs[top], &imgs[top], &weights[top]);
    let (mut gain, mut bias) = (1.0f32, 0.0f32);
    for level in (0..levels).rev() {
        if level != top {
            transform = finer(
                &transform,
                (&refs[level + 1], &refs[level]),
                (&imgs[level + 1], &imgs[level]),
            );
        }
        let fit = refine(
            &refs[level],
            &imgs[level],
            &weights[level],
            motion,
            transform,
            gain,
            bias,
        );
        (transform, gain, bias) = fit;
    }
    Registration {
        transform,
        gain,
        bias,
        rms_before: rms(reference, image, weight, &Affine::IDENTITY, 1.0, 0.0),
        rms_after: rms(reference, image, weight, &transform, gain, bias),
    }
}

/// Levels so that the coarsest is about 40 pixels on its short side.
fn pyramid_levels(short_side: usize) -> usize {
    let mut levels = 1;
    let mut side = short_side;
    while side >= 80 && levels < 6 {
        side /= 2;
        levels += 1;
    }
    levels
}

fn half(plane: &Plane) -> Plane {
    plane
        .blur(1.0)
        .resize(plane.width.div_ceil(2), plane.height.div_ceil(2))
}

fn pyramid(plane: &Plane, levels: usize) -> Vec<Plane> {
    let mut out = vec![plane.blur(0.5)];
    for _ in 1..levels {
        let next = half(out.last().expect("a level"));
        out.push(next);
    }
    out
}

fn mask_pyramid(weight: &Plane, levels: usize) -> Vec<Plane> {
    let mut out = vec![weight.clone()];
    for _ in 1..levels {
        let last = out.last().expect("a level");
        let next = last.resize(last.width.div_ceil(2), last.height.div_ceil(2));
        out.push(next);
    }
    out
}

/// A transform between two images' coarser levels, on their finer levels. Levels are
/// resampled with pixel centres aligned: fine = (coarse + ½)·ratio − ½ on each axis, the
/// ratio of the sizes (not always 2: odd sizes round up).
fn finer(t: &Affine, reference: (&Plane, &Plane), image: (&Plane, &Plane)) -> Affine {
    let up = |coarse: &Plane, fine: &Plane| {
        let (sx, sy) = (
            fine.width as f64 / coarse.width as f64,
            fine.height as f64 / coarse.height as f64,
        );
        Affine {
            m: [sx, 0.0, 0.5 * sx - 0.5, 0.0, sy, 0.5 * sy - 0.5],
        }
    };
    let down = up(reference.0, reference.1)
        .inverse()
        .expect("a scale is invertible");
    up(image.0, image.1).after(t).after(&down)
}

/// The shift, searched exhaustively over a quarter of the image each way, that best
/// matches the weighted region, brightness offsets removed.
fn coarse_shift(reference: &Plane, image: &Plane, weight: &Plane) -> Affine {
    let (w, h) = (reference.width, reference.height);
    let points: Vec<(usize, usize, f32, f32)> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter_map(|(x, y)| {
            let wt = weight.at(x, y);
            (wt > 0.0).then(|| (x, y, wt, reference.at(x, y)))
        })
        .collect();
    let total: f32 = points.iter().map(|p| p.2).sum();
    if total <= 0.0 {
        return Affine::IDENTITY;
    }
    let reach = (w.max(h) / 4) as isize;
    let mut best = (f32::INFINITY, 0isize, 0isize);
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let (mut sd, mut sdd) = (0.0f32, 0.0f32);
            let mut inside = 0.0f32;
            for &(x, y, wt, r) in &points {
                let (xx, yy) = (x as isize + dx, y as isize + dy);
                if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                    continue;
                }
                let d = image.at(xx as usize, yy as usize) - r;
                sd += wt * d;
                sdd += wt * d * d;
                inside += wt;
            }
            // Most of the region must stay in view for a shift to count.
            if inside < 0.8 * total {
                continue;
            }
            let mean = sd / inside;
            let cost = sdd / inside - mean * mean;
            if cost < best.0 {
                best = (cost, dx, dy);
            }
        }
    }
    Affine::translation(best.1 as f64, best.2 as f64)
}

/// Gauss–Newton with Huber weights on one level, from `start`.
fn refine(
    reference: &Plane,
    image: &Plane,
    weight: &Plane,
    motion: Motion,
    start: Affine,
    gain: f32,
    bias: f32,
) -> (Affine, f32, f32) {
    let (w, h) = (reference.width, reference.height);
    let mut gx = Plane::new(image.width, image.height);
    let mut gy = gx.clone();
    image.gradients(&mut gx, &mut gy);

    // Normalized coordinates about the region's centre keep the system well conditioned.
    let (mut cx, mut cy, mut total) = (0.0f64, 0.0f64, 0.0f64);
    let mut points = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let wt = weight.at(x, y);
            if wt > 0.0 {
                points.push((x as f32, y as f32, wt, reference.at(x, y)));
                cx += f64::from(wt) * x as f64;
                cy += f64::from(wt) * y as f64;
                total += f64::from(wt);
            }
        }
    }
    if points.len() < 16 {
        return (start, gain, bias);
    }
    let (cx, cy) = (cx / total, cy / total);
    let spread = (w.max(h) as f64) / 2.0;
    let basis = motion.basis();
    let n = basis.len();
    let unknowns = n + 2;

    let (mut t, mut gain, mut bias) = (start, gain, bias);
    let mut residuals;
    // Steps are kept only while they lower the robust cost (with the Huber threshold of
    // the first iterate, so costs compare): the best iterate is the answer.
    let mut cost_threshold = None;
    let mut best = (f64::INFINITY, t, gain, bias);
    for _ in 0..60 {
        // Residuals at the current estimate, for the robust scale and the cost.
        residuals = residuals_at(&points, image, &t, gain, bias);
        let scale = robust_scale(&residuals).max(0.5 / 255.0);
        let huber = 1.345 * scale;
        let threshold = *cost_threshold.get_or_insert(huber);
        let cost = huber_cost(&points, &residuals, threshold);
        if cost < best.0 {
            best = (cost, t, gain, bias);
        } else if cost > best.0 * 1.000_001 {
            break; // the step made it worse: stop at the best
        }

        let mut ata = [[0.0f64; 8]; 8];
        let mut atb = [0.0f64; 8];
        for (&(x, y, wt, _), &res) in points.iter().zip(&residuals) {
            if res.is_nan() {
                continue;
            }
            let (xw, yw) = t.apply(f64::from(x), f64::from(y));
            let (xw, yw) = (xw as f32, yw as f32);
            let robust = if res.abs() <= huber {
                1.0
            } else {
                huber / res.abs()
            };
            let k = f64::from(wt * robust);
            let (ix, iy) = (gain * gx.bilinear(xw, yw), gain * gy.bilinear(xw, yw));
            let xn = (f64::from(x) - cx) / spread;
            let yn = (f64::from(y) - cy) / spread;
            let mut row = [0.0f64; 8];
            for (j, c) in basis.iter().enumerate() {
                let (bx, by) = (c[0] * xn + c[1] * yn + c[2], c[3] * xn + c[4] * yn + c[5]);
                row[j] = f64::from(ix) * bx + f64::from(iy) * by;
            }
            row[n] = f64::from(image.bilinear(xw, yw));
            row[n + 1] = 1.0;
            for a in 0..unknowns {
                atb[a] -= k * row[a] * f64::from(res);
                for b in a..unknowns {
                    ata[a][b] += k * row[a] * row[b];
                }
            }
        }
        // Fill the lower triangle from the upper.
        for a in 1..unknowns {
            let (upper, lower) = ata.split_at_mut(a);
            for (b, row) in upper.iter().enumerate() {
                lower[0][b] = row[a];
            }
        }
        for (a, row) in ata.iter_mut().enumerate().take(unknowns) {
            row[a] *= 1.0 + 1e-6;
        }
        let Some(delta) = solve(&mut ata, &mut atb, unknowns) else {
            break;
        };
        // The step in pixels: x̃ = (x − c)/spread turns (a, b, c) into
        // (a/spread, b/spread, c − (a·cx + b·cy)/spread), and likewise for y.
        let mut step = [0.0f64; 6];
        for (d, c) in delta.iter().zip(basis) {
            for (row, k) in [(0, 0), (3, 3)] {
                let (a, b) = (c[k] / spread, c[k + 1] / spread);
                step[row] += d * a;
                step[row + 1] += d * b;
                step[row + 2] += d * (c[k + 2] - a * cx - b * cy);
            }
        }
        let before = t;
        for (m, s) in t.m.iter_mut().zip(step) {
            *m += s;
        }
        gain += delta[n] as f32;
        bias += delta[n + 1] as f32;
        if !gain.is_finite() || gain <= 0.1 || t.m.iter().any(|m| !m.is_finite()) {
            break;
        }
        if t.distance(&before, 0.0, 0.0, w as f64, h as f64) < 0.002 {
            // Converged: score the last step too.
            let last = residuals_at(&points, image, &t, gain, bias);
            if huber_cost(&points, &last, threshold) < best.0 {
                best = (0.0, t, gain, bias);
            }
            break;
        }
    }
    (best.1, best.2, best.3)
}

fn residuals_at(
    points: &[(f32, f32, f32, f32)],
    image: &Plane,
    t: &Affine,
    gain: f32,
    bias: f32,
) -> Vec<f32> {
    points
        .iter()
        .map(|&(x, y, _, r)| {
            let (xw, yw) = t.apply(f64::from(x), f64::from(y));
            if in_view(xw, yw, image) {
                gain * image.bilinear(xw as f32, yw as f32) + bias - r
            } else {
                f32::NAN
            }
        })
        .collect()
}

/// The weighted mean Huber cost of the residuals; a point out of view costs as much as
/// the largest difference there can be.
fn huber_cost(points: &[(f32, f32, f32, f32)], residuals: &[f32], threshold: f32) -> f64 {
    let rho = |r: f32| {
        let r = f64::from(r.abs());
        let c = f64::from(threshold);
        if r <= c {
            0.5 * r * r
        } else {
            c * (r - 0.5 * c)
        }
    };
    let (mut sum, mut total) = (0.0, 0.0);
    for (p, &r) in points.iter().zip(residuals) {
        let w = f64::from(p.2);
        sum += w * if r.is_nan() { rho(1.0) } else { rho(r) };
        total += w;
    }
    sum / total
}

fn in_view(x: f64, y: f64, plane: &Plane) -> bool {
    x >= 0.0 && y >= 0.0 && x <= (plane.width - 1) as f64 && y <= (plane.height - 1) as f64
}

/// 1.4826 × the median absolute residual: the standard deviation, were they Gaussian.
fn robust_scale(residuals: &[f32]) -> f32 {
    let mut abs: Vec<f32> = residuals
        .iter()
        .filter(|r| !r.is_nan())
        .map(|r| r.abs())
        .collect();
    median(&mut abs).map_or(0.0, |m| 1.4826 * m)
}

/// The median of `values` (the upper one of an even count), reordering them.
pub(crate) fn median(values: &mut [f32]) -> Option<f32> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    Some(*values.select_nth_unstable_by(mid, f32::total_cmp).1)
}

/// Solves `a x = b` (the first `n` unknowns) by Gaussian elimination with partial
/// pivoting; `None` when the system is singular.
pub(crate) fn solve(a: &mut [[f64; 8]; 8], b: &mut [f64; 8], n: usize) -> Option<[f64; 8]> {
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (v, p) in a[row][col..n].iter_mut().zip(&pivot_row[col..n]) {
                *v -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 8];
    for row in (0..n).rev() {
        let mut s = b[row];
        for k in row + 1..n {
            s -= a[row][k] * x[k];
        }
        x[row] = s / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Weighted RMS of reference − (gain · warped image + bias), in 8-bit grey levels, over
/// the pixels whose warped position is in view.
pub fn rms(
    reference: &Plane,
    image: &Plane,
    weight: &Plane,
    t: &Affine,
    gain: f32,
    bias: f32,
) -> f32 {
    let (mut sum, mut total) = (0.0f64, 0.0f64);
    for y in 0..reference.height {
        for x in 0..reference.width {
            let wt = weight.at(x, y);
            if wt <= 0.0 {
                continue;
            }
            let (xw, yw) = t.apply(x as f64, y as f64);
            if !in_view(xw, yw, image) {
                continue;
            }
            let d = gain * image.bilinear(xw as f32, yw as f32) + bias - reference.at(x, y);
            sum += f64::from(wt) * f64::from(d * d);
            total += f64::from(wt);
        }
    }
    if total == 0.0 {
        return f32::NAN;
    }
    ((sum / total).sqrt() * 255.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random texture with features at several scales.
    fn texture(w: usize, h: usize, seed: u64) -> Plane {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32) / (1u64 << 31) as f32
        };
        let mut p = Plane::new(w, h);
        for v in &mut p.data {
            *v = next();
        }
        let (a, b) = (p.blur(2.0), p.blur(6.0));
        let mut out = Plane::new(w, h);
        for i in 0..w * h {
            out.data[i] = (0.5 + 3.0 * (a.data[i] - 0.5) + 4.0 * (b.data[i] - 0.5)).clamp(0.0, 1.0);
        }
        out
    }

    /// `image` warped by `t`: out(x) = image(t(x)), with light changed.
    fn warp(image: &Plane, t: &Affine, gain: f32, bias: f32) -> Plane {
        let inv = t.inverse().unwrap();
        let mut out = Plane::new(image.width, image.height);
        for y in 0..image.height {
            for x in 0..image.width {
                // The reference at x shows the image at t(x): image = reference ∘ t⁻¹.
                let (sx, sy) = inv.apply(x as f64, y as f64);
                out.data[y * image.width + x] = (image.bicubic(sx as f32, sy as f32) - bias) / gain;
            }
        }
        out
    }

    fn centre_weight(w: usize, h: usize) -> Plane {
        let mut m = Plane::new(w, h);
        for y in h / 5..h * 4 / 5 {
            for x in w / 5..w * 4 / 5 {
                m.data[y * w + x] = 1.0;
            }
        }
        m
    }

    #[test]
    fn recovers_a_similarity_and_the_light() {
        let (w, h) = (200, 160);
        let reference = texture(w, h, 7);
        let truth = Affine::similarity(1.04, 3.0, 100.0, 80.0, 6.5, -4.25);
        let image = warp(&reference, &truth, 1.1, -0.03);
        let weight = centre_weight(w, h);
        let fit = register(&reference, &image, &weight, Motion::Similarity);
        let err = fit.transform.distance(&truth, 40.0, 32.0, 160.0, 128.0);
        assert!(err < 0.05, "corner error {err:.3} px: {fit:?}");
        assert!((fit.gain - 1.1).abs() < 0.02, "{fit:?}");
        assert!(fit.rms_after < 0.2 * fit.rms_before, "{fit:?}");
    }

    #[test]
    fn odd_sizes_keep_the_levels_in_register() {
        // 203×155 halves to 102×78, 51×39: ratios that are not 2.
        let (w, h) = (203, 155);
        let reference = texture(w, h, 5);
        let truth = Affine::similarity(0.98, -2.0, 101.0, 77.0, -5.5, 3.25);
        let image = warp(&reference, &truth, 1.0, 0.0);
        let fit = register(&reference, &image, &centre_weight(w, h), Motion::Similarity);
        let err = fit.transform.distance(&truth, 40.0, 31.0, 162.0, 124.0);
        assert!(err < 0.05, "corner error {err:.3} px: {fit:?}");
    }

    #[test]
    fn finds_a_large_shift_and_an_affine_shear() {
        let (w, h) = (240, 180);
        let reference = texture(w, h, 11);
        let mut truth = Affine::translation(-31.0, 22.0);
        truth.m[1] = 0.03;
        truth.m[3] = -0.02;
        let image = warp(&reference, &truth, 1.0, 0.0);
        let mut weight = Plane::new(w, h);
        for y in 70..130 {
            for x in 90..160 {
                weight.data[y * w + x] = 1.0;
            }
        }
        let fit = register(&reference, &image, &weight, Motion::Affine);
        let err = fit.transform.distance(&truth, 90.0, 70.0, 160.0, 130.0);
        assert!(err < 0.1, "corner error {err:.3} px: {fit:?}");
    }

    #[test]
    fn outliers_in_the_region_do_not_pull_the_fit() {
        let (w, h) = (200, 160);
        let reference = texture(w, h, 3);
        let truth = Affine::translation(2.3, 1.7);
        let mut image = warp(&reference, &truth, 1.0, 0.0);
        // A patch that changed (a blink, say) over a tenth of the region.
        for y in 60..80 {
            for x in 80..112 {
                image.data[y * w + x] = 1.0 - image.data[y * w + x];
            }
        }
        let fit = register(&reference, &image, &centre_weight(w, h), Motion::Similarity);
        let err = fit.transform.distance(&truth, 40.0, 32.0, 160.0, 128.0);
        assert!(err < 0.1, "corner error {err:.3} px: {fit:?}");
    }

    #[test]
    fn affine_algebra() {
        let a = Affine::similarity(1.2, 30.0, 10.0, 5.0, 1.0, 2.0);
        let b = Affine::translation(3.0, -4.0);
        let inv = a.inverse().unwrap();
        let id = a.after(&inv);
        assert!(id.distance(&Affine::IDENTITY, 0.0, 0.0, 100.0, 100.0) < 1e-9);
        let (x, y) = a.after(&b).apply(7.0, 9.0);
        let (bx, by) = b.apply(7.0, 9.0);
        let (ex, ey) = a.apply(bx, by);
        assert!((x - ex).abs() < 1e-9 && (y - ey).abs() < 1e-9);
        assert!((a.scale() - 1.2).abs() < 1e-9);
        assert!((a.rotation_degrees() - 30.0).abs() < 1e-9);
        // The centre of a similarity stays put, up to the shift.
        let (cx, cy) = a.apply(10.0, 5.0);
        assert!((cx - 11.0).abs() < 1e-9 && (cy - 7.0).abs() < 1e-9);
    }
}
