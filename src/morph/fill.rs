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
