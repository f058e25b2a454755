//! Hole filling of a forward warp by push–pull (after Gortler et al., the Lumigraph §3.3):
//! each pixel's colour counts by its splat coverage, so holes and thinly covered pixels
//! are filled in two dimensions from what landed around them, not row by row.
//!
//! Why (paper §3 fills holes along scanlines): where a flow stretches the image — teeth
//! appearing as a mouth opens — splats land sparsely, and each row filled on its own,
//! from ends that differ row to row, gave the teeth a torn patch with ragged edges; a
//! pixel barely covered showed one stray splat at full strength.

use super::ACC;
use crate::flow::Rect;

/// One level: its size and, per pixel, colour (R, G, B) and confidence (0 to 1).
struct Level {
    width: usize,
    height: usize,
    px: Vec<[f32; 4]>,
}

/// The levels of one warp's pyramid, kept from frame to frame.
#[derive(Default)]
pub(super) struct Pyramid {
    levels: Vec<Level>,
}

impl Pyramid {
    /// Fills the warp `acc` (of `source`, `w`×`h`) over `region` into `out`: RGB per pixel
    /// of `region`, row-major. Pixels just outside the region are the source's own,
    /// fully known: nothing moves there.
    pub(super) fn fill(
        &mut self,
        acc: &[f32],
        source: &[u8],
        region: Rect,
        w: usize,
        h: usize,
        out: &mut [f32],
    ) {
        let grown = region.dilate(1, w, h);
        let (gw, gh) = (grown.width(), grown.height());
        self.size(gw, gh);
        {
            let base = &mut self.levels[0].px;
            for y in grown.y0..grown.y1 {
                for x in grown.x0..grown.x1 {
                    let i = y * w + x;
                    let p = &mut base[(y - grown.y0) * gw + (x - grown.x0)];
                    let inside = x >= region.x0 && x < region.x1 && y >= region.y0 && y < region.y1;
                    if !inside {
                        let s = &source[i * 3..i * 3 + 3];
                        *p = [f32::from(s[0]), f32::from(s[1]), f32::from(s[2]), 1.0];
                        continue;
                    }
                    let a = &acc[i * ACC..(i + 1) * ACC];
                    *p = if a[3] > 1e-6 {
                        let s = 1.0 / a[3];
                        [a[0] * s, a[1] * s, a[2] * s, a[4].min(1.0)]
                    } else {
                        [0.0; 4]
                    };
                }
            }
        }
        // Pull: each coarser pixel the confidence-weighted mean of its four.
        for l in 1..self.levels.len() {
            let (fine, coarse) = self.levels.split_at_mut(l);
            let (fine, coarse) = (&fine[l - 1], &mut coarse[0]);
            for cy in 0..coarse.height {
                for cx in 0..coarse.width {
                    let mut sum = [0.0f32; 4];
                    for y in 2 * cy..(2 * cy + 2).min(fine.height) {
                        for x in 2 * cx..(2 * cx + 2).min(fine.width) {
                            let p = fine.px[y * fine.width + x];
                            for c in 0..3 {
                                sum[c] += p[3] * p[c];
                            }
                            sum[3] += p[3];
                        }
                    }
                    coarse.px[cy * coarse.width + cx] = if sum[3] > 1e-6 {
                        let s = 1.0 / sum[3];
                        [sum[0] * s, sum[1] * s, sum[2] * s, sum[3].min(1.0)]
                    } else {
                        [0.0; 4]
                    };
                }
            }
        }
        // Push: each finer pixel keeps what it knows and takes the rest from the coarser
        // level, interpolated bilinearly so that fills are smooth, not blocky.
        for l in (0..self.levels.len() - 1).rev() {
            let (fine, coarse) = self.levels.split_at_mut(l + 1);
            let (fine, coarse) = (&mut fine[l], &coarse[0]);
            for y in 0..fine.height {
                let fy = ((y as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (coarse.height - 1) as f32);
                let y0 = fy as usize;
                let y1 = (y0 + 1).min(coarse.height - 1);
                let ty = fy - y0 as f32;
                for x in 0..fine.width {
                    let p = &mut fine.px[y * fine.width + x];
                    if p[3] >= 1.0 {
                        continue;
                    }
                    let fx = ((x as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (coarse.width - 1) as f32);
                    let x0 = fx as usize;
                    let x1 = (x0 + 1).min(coarse.width - 1);
                    let tx = fx - x0 as f32;
                    let at = |xx: usize, yy: usize| coarse.px[yy * coarse.width + xx];
                    let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
                    let keep = p[3];
                    for k in 0..3 {
                        let top = a[k] + tx * (b[k] - a[k]);
                        let bottom = c[k] + tx * (d[k] - c[k]);
                        let guess = top + ty * (bottom - top);
                        p[k] = keep * p[k] + (1.0 - keep) * guess;
                    }
                    p[3] = 1.0;
                }
            }
        }
        let base = &self.levels[0];
        let rw = region.width();
        for y in region.y0..region.y1 {
            let from = (y - grown.y0) * gw + (region.x0 - grown.x0);
            let row = &base.px[from..from + rw];
            let dst = &mut out[(y - region.y0) * rw * 3..(y - region.y0 + 1) * rw * 3];
            for (d, p) in dst.chunks_exact_mut(3).zip(row) {
                d.copy_from_slice(&p[..3]);
            }
        }
    }

    /// Levels for a `width`×`height` base, halving to a single pixel.
    fn size(&mut self, width: usize, height: usize) {
        if self
            .levels
            .first()
            .is_some_and(|l| l.width == width && l.height == height)
        {
            return;
        }
        self.levels.clear();
        let (mut lw, mut lh) = (width, height);
        loop {
            self.levels.push(Level {
                width: lw,
                height: lh,
                px: vec![[0.0; 4]; lw * lh],
            });
            if lw == 1 && lh == 1 {
                break;
            }
            (lw, lh) = (lw.div_ceil(2), lh.div_ceil(2));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A warp accumulator where `landed(x, y)` pixels received `colour(x, y)` in full.
    fn warp(
        w: usize,
        h: usize,
        landed: impl Fn(usize, usize) -> bool,
        colour: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        let mut acc = vec![0.0; w * h * ACC];
        for y in 0..h {
            for x in 0..w {
                if landed(x, y) {
                    let c = colour(x, y);
                    acc[(y * w + x) * ACC..(y * w + x) * ACC + 5]
                        .copy_from_slice(&[c, c, c, 1.0, 1.0]);
                }
            }
        }
        acc
    }

    #[test]
    fn a_hole_is_filled_from_above_and_below_too() {
        // A dark band above a bright one, a hole across both in the middle rows: the fill
        // must rise from dark to bright down the hole, which a row-by-row fill (whose ends
        // on each row are the same colour as the whole row) cannot do.
        let (w, h) = (20, 20);
        let colour = |_: usize, y: usize| if y < 10 { 40.0 } else { 220.0 };
        let hole = |x: usize, y: usize| (2..18).contains(&x) && (6..14).contains(&y);
        let acc = warp(w, h, |x, y| !hole(x, y), colour);
        let source: Vec<u8> = (0..w * h)
            .flat_map(|i| [colour(0, i / w) as u8; 3])
            .collect();
        let region = Rect {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        };
        let mut out = vec![0.0; w * h * 3];
        Pyramid::default().fill(&acc, &source, region, w, h, &mut out);
        let at = |x: usize, y: usize| out[(y * w + x) * 3];
        for y in 0..h {
            assert!(at(1, y) == colour(1, y), "landed pixels keep their colour");
        }
        let column: Vec<f32> = (6..14).map(|y| at(10, y)).collect();
        assert!(column.windows(2).all(|p| p[0] <= p[1]), "{column:?}");
        assert!(column[0] < 130.0 && column[7] > 130.0, "{column:?}");
    }

    #[test]
    fn thinly_covered_pixels_lean_on_their_neighbours() {
        // One stray dark splat of coverage 0.1 among bright, fully covered pixels: it must
        // not show at full strength.
        let (w, h) = (9, 9);
        let mut acc = warp(w, h, |x, y| (x, y) != (4, 4), |_, _| 200.0);
        acc[(4 * w + 4) * ACC..(4 * w + 4) * ACC + 5].copy_from_slice(&[0.0, 0.0, 0.0, 0.1, 0.1]);
        let source = vec![200u8; w * h * 3];
        let region = Rect {
            x0: 1,
            y0: 1,
            x1: 8,
            y1: 8,
        };
        let mut out = vec![0.0; 7 * 7 * 3];
        Pyramid::default().fill(&acc, &source, region, w, h, &mut out);
        let centre = out[(3 * 7 + 3) * 3];
        assert!(centre > 170.0, "{centre}");
    }
}
