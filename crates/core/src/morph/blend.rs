//! The morph of several visemes at once: the paper's two-image morph generalized to N.
//! Image i moves each pixel by Σⱼ wⱼ·Fᵢⱼ — toward where the weighted mixture of the other
//! visemes has it — and the N warps, each hole-filled along its rows, are dissolved with
//! the weights wᵢ. With two images and weights (1−α, α) this is exactly [`Morpher::morph`]:
//! I0 moves by α·F01 and I1 by (1−α)·F10. It shows a mouth between three visemes, which
//! a morph between two cannot.

use super::cache::Zs;
use super::{
    ACC, Fill, Median, Morpher, Splat, Warp, clear, colour, combine_filled, fill_row, splat, to_u8,
};
use crate::flow::{Rect, SparseFlow};

/// The most images one frame blends; beyond, the smallest weights are dropped.
pub const MAX_BLEND: usize = 3;

impl Morpher {
    /// The blend of `images` (RGB, row-major) with `weights` (non-negative, summing to
    /// 1), given `flow(i, j)`, the flow from image i to image j.
    pub fn blend<'f>(
        &mut self,
        images: &[&[u8]],
        weights: &[f32],
        flow: &dyn Fn(usize, usize) -> &'f SparseFlow,
        out: &mut [u8],
    ) {
        let (w, h) = (self.width, self.height);
        let n = images.len();
        assert!(
            n == weights.len() && (1..=MAX_BLEND).contains(&n),
            "1 to {MAX_BLEND} images, one weight each"
        );
        assert!(
            images.iter().all(|i| i.len() == w * h * 3) && out.len() == w * h * 3,
            "image sizes differ"
        );
        if n == 1 {
            out.copy_from_slice(images[0]);
            return;
        }
        if n == 2 {
            let (f01, f10) = (flow(0, 1), flow(1, 0));
            self.morph(images[0], images[1], f01, f10, weights[1], out);
            return;
        }
        let mut region = Rect {
            x0: 0,
            y0: 0,
            x1: 0,
            y1: 0,
        };
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    region = region.union(&flow(i, j).reach);
                }
            }
        }
        dissolve_outside(images, weights, region, w, h, out);
        if region.is_empty() {
            return;
        }
        while self.warps.len() < n {
            self.warps.push((vec![0.0; w * h * ACC], vec![0.0; w * 3]));
        }
        let s = self.settings;
        let mut terms: [[Option<Term>; MAX_BLEND - 1]; MAX_BLEND] = Default::default();
        for (i, terms) in terms.iter_mut().enumerate().take(n) {
            for (t, j) in (0..n).filter(|&j| j != i).enumerate() {
                let (f, back) = (flow(i, j), flow(j, i));
                terms[t] = Some((f, self.zs.of(f, back, &s), weights[j]));
            }
        }
        // Each warp's row of filled holes is free until the dissolve, and holds its summed
        // flow meanwhile. One after the other on this core: a frame's stages run side by
        // side in the pipeline (see `render`), which keeps both cores busier than sharing
        // out the warps and waiting for them frame after frame.
        let pushpull = s.fill == Fill::PushPull;
        self.make_filled(n, region);
        self.warps[..n]
            .iter_mut()
            .zip(self.filled_warps[..n].iter_mut())
            .zip(images.iter())
            .zip(terms[..n].iter())
            .for_each(|((((acc, row), (pyramid, filled)), image), terms)| {
                clear(acc, region, w);
                warp_towards(image, terms, region, w, h, s.splat, s.still, row, acc);
                if pushpull {
                    pyramid.fill(acc, image, region, w, h, filled);
                }
            });
        if pushpull {
            let accs: Vec<&Vec<f32>> = self.warps[..n].iter().map(|(a, _)| a).collect();
            let filled: Vec<&[f32]> = self.filled_warps[..n].iter().map(|f| &f.1[..]).collect();
            let min = s.min_weight;
            combine_filled(&accs, &filled, weights, region, w, min, &mut self.hole, out);
        } else {
            self.combine_many(images, weights, region, out);
        }
        if self.settings.median == Median::Holes {
            self.median(region, out, true);
        } else if self.settings.median == Median::Region {
            self.median(region, out, false);
        }
    }

    /// The warps dissolved with `weights`, each filled along its rows where it left a hole.
    fn combine_many(&mut self, images: &[&[u8]], weights: &[f32], region: Rect, out: &mut [u8]) {
        let w = self.width;
        let min = self.settings.min_weight;
        let n = images.len();
        let occlusion = self.settings.occlusion;
        let (x0, x1) = (region.x0, region.x1);
        for y in region.y0..region.y1 {
            let row = y * w;
            // Fill each warp's holes on this row first, and note whether it has any.
            let mut holes = [false; MAX_BLEND];
            for (k, image) in images.iter().enumerate() {
                let (acc, fill) = &mut self.warps[k];
                let line = &acc[(row + x0) * ACC..(row + x1) * ACC];
                holes[k] = line.chunks_exact(ACC).any(|a| a[4] <= min);
                if holes[k] {
                    let warp = Warp {
                        acc,
                        source: image,
                        width: w,
                        min,
                    };
                    fill_row(&warp, region, y, x0..x1, fill);
                }
            }
            let lines: Vec<&[f32]> = self.warps[..n]
                .iter()
                .map(|(acc, _)| &acc[(row + x0) * ACC..(row + x1) * ACC])
                .collect();
            let hole = &mut self.hole[row + x0..row + x1];
            let dst = &mut out[(row + x0) * 3..(row + x1) * 3];
            if !holes[..n].iter().any(|&h| h) {
                // Every warp landed on every pixel of the row: the plain dissolve.
                for (p, (o, hole)) in dst.chunks_exact_mut(3).zip(hole.iter_mut()).enumerate() {
                    let mut rgb = [0.0f32; 3];
                    let shares = occluded(&lines, p, weights, occlusion);
                    for (line, weight) in lines.iter().zip(&shares[..n]) {
                        let a = &line[p * ACC..p * ACC + ACC];
                        let s = 1.0 / a[3];
                        for (v, c) in rgb.iter_mut().zip(&a[..3]) {
                            *v += weight * (c * s);
                        }
                    }
                    *hole = false;
                    for (o, v) in o.iter_mut().zip(rgb) {
                        *o = to_u8(v);
                    }
                }
                continue;
            }
            for (p, (o, hole)) in dst.chunks_exact_mut(3).zip(hole.iter_mut()).enumerate() {
                let x = x0 + p;
                let mut rgb = [0.0f32; 3];
                let mut reached = false;
                // Where every warp landed, weighed as the pairwise morph weighs them.
                let all = lines.iter().all(|l| l[p * ACC + 4] > min);
                let shares = if all {
                    occluded(&lines, p, weights, occlusion)
                } else {
                    let mut s = [0.0; MAX_BLEND];
                    s[..n].copy_from_slice(weights);
                    s
                };
                for (k, weight) in shares.iter().enumerate().take(n) {
                    let (acc, fill) = &self.warps[k];
                    reached |= acc[(row + x) * ACC + 4] > min;
                    let c = colour(acc, fill, min, row + x, x);
                    for (v, c) in rgb.iter_mut().zip(c) {
                        *v += weight * c;
                    }
                }
                *hole = !reached;
                for (o, v) in o.iter_mut().zip(rgb) {
                    *o = to_u8(v);
                }
            }
        }
    }
}

/// The dissolve's weights of warps that all landed on pixel `p` of their `lines`: as
/// [`super::occluded`] weighs two, each share times the warp's mean splat weight there
/// to the power `power`, normalized.
#[inline]
fn occluded(lines: &[&[f32]], p: usize, weights: &[f32], power: u32) -> [f32; MAX_BLEND] {
    let mut out = [0.0; MAX_BLEND];
    out[..weights.len()].copy_from_slice(weights);
    if power == 0 {
        return out;
    }
    let mut sum = 0.0;
    for (o, line) in out.iter_mut().zip(lines) {
        let a = &line[p * ACC..p * ACC + ACC];
        *o *= (a[3] / a[4]).powi(power as i32);
        sum += *o;
    }
    let s = 1.0 / sum;
    out.iter_mut().for_each(|o| *o *= s);
    out
}

/// A flow from the image being warped, its splat weights, and its scale.
type Term<'f> = (&'f SparseFlow, Zs<'f>, f32);

/// Pushes each pixel of `image` inside `region` by Σ scale·flow over `terms` into `acc`;
/// the splat weight is the terms' weights averaged by scale. Row by row: the terms are
/// first summed over the row into `row` (u, v, z, each `w` long) on plain slices, then
/// the row's pixels splatted.
#[allow(clippy::too_many_arguments)]
fn warp_towards(
    image: &[u8],
    terms: &[Option<Term>],
    region: Rect,
    w: usize,
    h: usize,
    how: Splat,
    still: f32,
    row: &mut [f32],
    acc: &mut [f32],
) {
    let still2 = still * still;
    let (maxx, maxy) = (w as f32 - 1.0, h as f32 - 1.0);
    let total: f32 = terms.iter().flatten().map(|t| t.2).sum::<f32>().max(1e-6);
    let (x0, x1) = (region.x0, region.x1);
    let (us, rest) = row.split_at_mut(w);
    let (vs, zs) = rest.split_at_mut(w);
    let (us, vs, zs) = (&mut us[x0..x1], &mut vs[x0..x1], &mut zs[x0..x1]);
    for y in region.y0..region.y1 {
        us.fill(0.0);
        vs.fill(0.0);
        zs.fill(0.0);
        for (flow, weight, scale) in terms.iter().flatten() {
            let (r, scale) = (flow.rect, *scale);
            // Within the flow's rectangle (clipped to the region) on this row, and out.
            let (a, b) = if y < r.y0 || y >= r.y1 {
                (x0, x0)
            } else {
                (r.x0.clamp(x0, x1), r.x1.clamp(x0, x1))
            };
            for z in &mut zs[..a - x0] {
                *z += scale;
            }
            for z in &mut zs[b - x0..] {
                *z += scale;
            }
            if a == b {
                continue;
            }
            let j = (y - r.y0) * r.width() + (a - r.x0);
            let n = b - a;
            let (fu, fv, fz) = (&flow.u[j..j + n], &flow.v[j..j + n], &weight[j..j + n]);
            let span = a - x0..b - x0;
            if still2 > 0.0 {
                // As the pairwise morph does: motion under `still` is none, weight 1.
                let moved = us[span.clone()]
                    .iter_mut()
                    .zip(vs[span.clone()].iter_mut())
                    .zip(zs[span].iter_mut());
                for (((u, v), z), ((&fu, &fv), &fz)) in moved.zip(fu.iter().zip(fv).zip(fz)) {
                    if fu * fu + fv * fv < still2 {
                        *z += scale;
                    } else {
                        *u += scale * fu;
                        *v += scale * fv;
                        *z += scale * fz;
                    }
                }
                continue;
            }
            for (u, f) in us[span.clone()].iter_mut().zip(fu) {
                *u += scale * f;
            }
            for (v, f) in vs[span.clone()].iter_mut().zip(fv) {
                *v += scale * f;
            }
            for (z, f) in zs[span].iter_mut().zip(fz) {
                *z += scale * f;
            }
        }
        let line = &image[(y * w + x0) * 3..(y * w + x1) * 3];
        for (k, px) in line.chunks_exact(3).enumerate() {
            let x = x0 + k;
            let rgb = [f32::from(px[0]), f32::from(px[1]), f32::from(px[2])];
            let (u, v) = (us[k], vs[k]);
            if u == 0.0 && v == 0.0 {
                let a = &mut acc[(y * w + x) * ACC..(y * w + x + 1) * ACC];
                a[0] += rgb[0];
                a[1] += rgb[1];
                a[2] += rgb[2];
                a[3] += 1.0;
                a[4] += 1.0;
                continue;
            }
            let (tx, ty) = (x as f32 + u, y as f32 + v);
            if !(0.0..=maxx).contains(&tx) || !(0.0..=maxy).contains(&ty) {
                continue;
            }
            splat(acc, w, h, tx, ty, rgb, zs[k] / total, how);
        }
    }
}

/// Σ wᵢ·Iᵢ of three images everywhere outside `region`, where nothing moves, in 8-bit
/// fixed point.
fn dissolve_outside(
    images: &[&[u8]],
    weights: &[f32],
    region: Rect,
    w: usize,
    h: usize,
    out: &mut [u8],
) {
    // Three weights in 1/256ths summing to 256, so that the sum fits 16 bits and the
    // loop vectorizes.
    let [wa, wb] = [weights[0], weights[1]].map(|wt| (wt * 256.0).round() as u16);
    let wc = 256u16.saturating_sub(wa + wb);
    let (a, b, c) = (images[0], images[1], images[2]);
    let mut mix = |from: usize, to: usize| {
        let (a, b, c) = (&a[from..to], &b[from..to], &c[from..to]);
        for (((o, a), b), c) in out[from..to].iter_mut().zip(a).zip(b).zip(c) {
            let sum = (u16::from(*a) * wa)
                .wrapping_add(u16::from(*b) * wb)
                .wrapping_add(u16::from(*c) * wc);
            *o = ((u32::from(sum) + 128) >> 8).min(255) as u8;
        }
    };
    let stride = w * 3;
    for y in 0..h {
        let row = y * stride;
        if region.is_empty() || y < region.y0 || y >= region.y1 {
            mix(row, row + stride);
        } else {
            mix(row, row + region.x0 * 3);
            mix(row + region.x1 * 3, row + stride);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::Flow;
    use crate::morph::Morpher;

    fn image(w: usize, h: usize, seed: usize) -> Vec<u8> {
        (0..w * h * 3)
            .map(|i| ((i * 13 + seed * 71) % 253) as u8)
            .collect()
    }

    fn shift(w: usize, h: usize, u: f32) -> SparseFlow {
        let mut f = Flow::zero(w, h);
        for y in 8..24 {
            for x in 8..24 {
                f.u[y * w + x] = u;
            }
        }
        SparseFlow::from_dense(&f, 0.0)
    }

    #[test]
    fn a_single_weight_is_that_image_and_two_are_the_pairwise_morph() {
        let (w, h) = (32, 32);
        let images = [image(w, h, 1), image(w, h, 2), image(w, h, 3)];
        let f01 = shift(w, h, 3.0);
        let f10 = shift(w, h, -3.0);
        let flows = |i: usize, j: usize| -> &SparseFlow { if i < j { &f01 } else { &f10 } };
        let mut m = Morpher::new(w, h);
        let mut out = vec![0; w * h * 3];
        m.blend(&[&images[2]], &[1.0], &flows, &mut out);
        assert_eq!(out, images[2]);
        let mut pair = vec![0; w * h * 3];
        m.morph(&images[0], &images[1], &f01, &f10, 0.3, &mut pair);
        m.blend(&[&images[0], &images[1]], &[0.7, 0.3], &flows, &mut out);
        assert_eq!(out, pair);
    }

    #[test]
    fn three_equal_images_with_no_motion_stay_put() {
        let (w, h) = (24, 20);
        let img = image(w, h, 5);
        let still = SparseFlow::from_dense(&Flow::zero(w, h), 0.0);
        let flows = |_: usize, _: usize| -> &SparseFlow { &still };
        let mut m = Morpher::new(w, h);
        let mut out = vec![0; w * h * 3];
        m.blend(&[&img, &img, &img], &[0.5, 0.3, 0.2], &flows, &mut out);
        assert_eq!(out, img);
    }

    #[test]
    fn a_three_way_blend_moves_a_square_to_the_weighted_position() {
        // A bright square at x = 8..16 in image 0, shifted by +4 in image 1 and +8 in
        // image 2 (flows between them accordingly): weights (0.25, 0.25, 0.5) put it at
        // 0.25·0 + 0.25·4 + 0.5·8 = +5.
        let (w, h) = (40, 16);
        let square = |dx: usize| {
            let mut img = vec![20u8; w * h * 3];
            for y in 4..12 {
                for x in 8 + dx..16 + dx {
                    img[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(220);
                }
            }
            img
        };
        let images = [square(0), square(4), square(8)];
        let offsets = [0.0f32, 4.0, 8.0];
        let mut flows = Vec::new();
        for i in 0..3 {
            for j in 0..3 {
                let mut f = Flow::zero(w, h);
                let d = offsets[j] - offsets[i];
                for y in 4..12 {
                    for x in 0..w {
                        let from = offsets[i] as usize + 8;
                        if (from..from + 8).contains(&x) {
                            f.u[y * w + x] = d;
                        }
                    }
                }
                flows.push(SparseFlow::from_dense(&f, 0.0));
            }
        }
        let lookup = |i: usize, j: usize| -> &SparseFlow { &flows[i * 3 + j] };
        let mut m = Morpher::new(w, h);
        let mut out = vec![0; w * h * 3];
        m.blend(
            &[&images[0], &images[1], &images[2]],
            &[0.25, 0.25, 0.5],
            &lookup,
            &mut out,
        );
        let bright: Vec<usize> = (0..w).filter(|&x| out[(8 * w + x) * 3] > 160).collect();
        assert_eq!(bright.first(), Some(&13), "{bright:?}");
        assert_eq!(bright.last(), Some(&20), "{bright:?}");
    }
}
