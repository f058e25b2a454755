//! The viseme morph (paper §3): both images are forward-warped along their scaled flows,
//! the holes of each warp filled along scanlines between their ends (Chen & Williams),
//! the two cross-dissolved, and the filled pixels median-filtered. Work is limited to the
//! region the flows can reach.
//!
//! Each warp is completed before the dissolve, rather than taking one warp alone where
//! only it lands: when a mouth closes, the dark of the open mouth lands where the closed
//! one has nothing, and taken alone it showed as dark specks on the lips until the very
//! last frame; dissolved at the frame's α it fades as it should.

mod blend;
mod cache;
mod fill;

pub use blend::MAX_BLEND;

use crate::flow::{Rect, SparseFlow};

/// How a forward-warped pixel lands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Splat {
    /// On the nearest destination pixel.
    Nearest,
    /// Spread over the four destination pixels around it by bilinear weights; colliding
    /// pixels are averaged by weight.
    Bilinear,
}

/// Which pixels the median filter smooths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Median {
    None,
    /// The pixels neither warp reached (filled along scanlines), and their neighbours.
    Holes,
    /// Every pixel the flows can reach.
    Region,
}

/// How a warp's holes are filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fill {
    /// The paper's: along scanlines, between the ends of each run (Chen & Williams).
    Rows,
    /// Push–pull: every pixel by its coverage, the rest from a pyramid of what landed
    /// around it, in two dimensions.
    PushPull,
}

#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub splat: Splat,
    pub median: Median,
    pub fill: Fill,
    /// Total splat weight below which a destination pixel counts as not reached.
    pub min_weight: f32,
    /// How pixels that land on one spot combine: each weighs exp(depth·|flow|), so with
    /// depth > 0 what moves more is in front (lips over teeth, a moving shape over the
    /// still background); 0 averages them.
    pub depth: f32,
    /// Forward–backward consistency: a pixel whose round trip through both flows misses
    /// by e pixels weighs exp(−consistency·e), so pixels that have no match in the other
    /// image (appearing teeth, occluded skin) give way to those that do.
    pub consistency: f32,
    /// Where both warps land, each counts in the dissolve by its share times its mean
    /// splat weight there to this whole power (0: the plain dissolve), so the warp whose
    /// pixels are consistent and in front counts more. Scanline filling only.
    pub occlusion: u32,
    /// Motion under this many pixels is taken as none: such pixels stay put instead of
    /// being resampled by a splat at a sub-pixel offset.
    pub still: f32,
}

impl Default for Settings {
    /// Measured on 20 real triplets (PSNR dB / SSIM over moving pixels): bilinear splats
    /// 25.60 / 0.8438 against nearest 25.43 / 0.8373; median filter over the holes only
    /// 25.60 / 0.8438, over the whole region 25.43 / 0.8389 (it blurs), none 25.60 /
    /// 0.8436. Consistency weighs by e^(−k·miss): at k = 1 pixels with no match (teeth
    /// appearing) weighed e^−5 against the lips' 1, so the few lip splats that landed
    /// among them won outright and the teeth's edge showed as a dotted, torn line
    /// (`MORPH_TEARING` in the morph bench); at 0.25 it does not, and the whole clip's
    /// triplets (`cargo bench --bench franck_triplets`, gap 8) stay at 26.65 / 0.8597.
    /// Push–pull filling gives 26.68 / 0.8610 there but costs 0.25 ms of a 0.58 ms frame
    /// at 360×288, so scanlines stay the default. A depth of 0.3 keeps what moves more in
    /// front; on the placeholder a depth of 1 scattered mis-matched pixels over the chin.
    /// Taking motion under a pixel as none (`still`) gives 26.74 / 0.8602 at gap 8 and
    /// 25.51 / 0.8251 at gap 12 against 26.65 / 0.8597 and 25.45 / 0.8246 (half a pixel:
    /// 26.67 / 0.8599, 25.47 / 0.8248; 1.5: 26.77 / 0.8600, 25.53 / 0.8249), the worst
    /// tearing unchanged (0.99). Resampling what barely moves blurs more than it moves.
    /// Occlusion weighting of the dissolve (`occlusion` 4) makes the morph driven by our
    /// flow beat the DIS-driven one (26.71 / 0.8594 against 26.69 / 0.8590, 25.48 /
    /// 0.8240 against 25.46 / 0.8237), but by lowering DIS's more than ours, and it tears
    /// the teeth again (worst 2.77, 76 frames over 1.25): off.
    fn default() -> Self {
        Settings {
            splat: Splat::Bilinear,
            median: Median::Holes,
            fill: Fill::Rows,
            min_weight: 0.25,
            depth: 0.3,
            consistency: 0.25,
            occlusion: 0,
            still: 1.0,
        }
    }
}

impl Settings {
    /// These settings with what `spec` changes: comma-separated `key=value` items, keys
    /// `depth`, `consistency`, `min_weight` (numbers), `median` (none, holes, region),
    /// `fill` (rows, pushpull), `splat` (nearest, bilinear). For benches that try
    /// settings without a rebuild.
    pub fn with(mut self, spec: &str) -> Result<Settings, String> {
        for item in spec.split(',').filter(|i| !i.trim().is_empty()) {
            let bad = || format!("{item:?} is not a morph setting (key=value)");
            let (key, value) = item.trim().split_once('=').ok_or_else(bad)?;
            let number = || value.parse::<f32>().map_err(|_| bad());
            match (key, value) {
                ("depth", _) => self.depth = number()?,
                ("consistency", _) => self.consistency = number()?,
                ("min_weight", _) => self.min_weight = number()?,
                ("occlusion", _) => self.occlusion = value.parse().map_err(|_| bad())?,
                ("still", _) => self.still = number()?,
                ("median", "none") => self.median = Median::None,
                ("median", "holes") => self.median = Median::Holes,
                ("median", "region") => self.median = Median::Region,
                ("fill", "rows") => self.fill = Fill::Rows,
                ("fill", "pushpull") => self.fill = Fill::PushPull,
                ("splat", "nearest") => self.splat = Splat::Nearest,
                ("splat", "bilinear") => self.splat = Splat::Bilinear,
                _ => return Err(bad()),
            }
        }
        Ok(self)
    }
}

/// Floats per pixel in a warp accumulator: depth-weighted R, G, B, their weight, and the
/// plain splat coverage that decides whether the pixel was reached.
const ACC: usize = 5;

/// The splat weight of a pixel that moves by `flow` and whose round trip through the
/// other flow misses by `miss` pixels.
#[inline]
fn splat_weight(settings: &Settings, u: f32, v: f32, miss: f32) -> f32 {
    fast_exp(settings.depth * (u * u + v * v).sqrt() - settings.consistency * miss)
}

/// Computes the splat weights of both flows of a transition (`c0`: I0→I1, `c1`: I1→I0)
/// once, so that frames need not: it is half the work of a frame otherwise.
pub fn prepare(c0: &mut SparseFlow, c1: &mut SparseFlow, settings: &Settings) {
    c0.weight = weights(c0, c1, settings);
    c1.weight = weights(c1, c0, settings);
}

/// |F(x) + G(x + F(x))|: how far pixel (x, y), moved by (u, v) and back by `back`, lands
/// from where it started.
#[inline]
fn round_trip_miss(back: &SparseFlow, x: usize, y: usize, u: f32, v: f32) -> f32 {
    // Negative coordinates saturate to 0 in the cast; `at` is zero outside the flow.
    let (bu, bv) = back.at((x as f32 + u + 0.5) as usize, (y as f32 + v + 0.5) as usize);
    ((u + bu) * (u + bu) + (v + bv) * (v + bv)).sqrt()
}

fn weights(flow: &SparseFlow, back: &SparseFlow, settings: &Settings) -> Vec<f32> {
    let rw = flow.rect.width();
    let mut out = Vec::with_capacity(flow.u.len());
    for (j, (&u, &v)) in flow.u.iter().zip(&flow.v).enumerate() {
        if u == 0.0 && v == 0.0 {
            out.push(1.0);
            continue;
        }
        let (x, y) = (flow.rect.x0 + j % rw, flow.rect.y0 + j / rw);
        out.push(splat_weight(
            settings,
            u,
            v,
            round_trip_miss(back, x, y, u, v),
        ));
    }
    out
}

/// Morphs RGB images of one size; holds the scratch buffers, reused from frame to frame.
pub struct Morpher {
    width: usize,
    height: usize,
    settings: Settings,
    warp0: Vec<f32>,
    warp1: Vec<f32>,
    /// One row of each warp's hole-filled colour (RGB), valid at its holes.
    fill0: Vec<f32>,
    fill1: Vec<f32>,
    /// Where neither warp landed: what the median filter smooths.
    hole: Vec<bool>,
    mask: Vec<bool>,
    filled: Vec<u8>,
    /// A blend's warps and their rows of filled holes, one per image, made as needed.
    warps: Vec<(Vec<f32>, Vec<f32>)>,
    /// The splat weights of the flows met so far.
    zs: cache::Weights,
    /// Per warp, with push–pull filling: its pyramid and its filled colours over the
    /// region (RGB, row-major over the region).
    filled_warps: Vec<(fill::Pyramid, Vec<f32>)>,
}

impl Morpher {
    pub fn new(width: usize, height: usize) -> Morpher {
        Morpher::with_settings(width, height, Settings::default())
    }

    pub fn with_settings(width: usize, height: usize, settings: Settings) -> Morpher {
        let n = width * height;
        Morpher {
            width,
            height,
            settings,
            warp0: vec![0.0; n * ACC],
            warp1: vec![0.0; n * ACC],
            fill0: vec![0.0; width * 3],
            fill1: vec![0.0; width * 3],
            hole: vec![false; n],
            mask: vec![false; n],
            filled: vec![0; n * 3],
            warps: Vec::new(),
            zs: cache::Weights::default(),
            filled_warps: Vec::new(),
        }
    }

    /// I(α) between `i0` and `i1` (RGB, row-major), given the flows `c0` (I0→I1) and `c1`
    /// (I1→I0); α = 0 gives `i0` exactly and α = 1 gives `i1`. The flows' splat weights
    /// are those [`prepare`] left, or computed when a flow is first met and kept.
    pub fn morph(
        &mut self,
        i0: &[u8],
        i1: &[u8],
        c0: &SparseFlow,
        c1: &SparseFlow,
        alpha: f32,
        out: &mut [u8],
    ) {
        let (w, h) = (self.width, self.height);
        assert!(
            i0.len() == w * h * 3 && i1.len() == i0.len() && out.len() == i0.len(),
            "image sizes differ"
        );
        if alpha <= 0.0 {
            out.copy_from_slice(i0);
            return;
        }
        if alpha >= 1.0 {
            out.copy_from_slice(i1);
            return;
        }
        let region = c0.reach.union(&c1.reach);
        // Outside the region nothing moves: a plain cross-dissolve.
        dissolve_outside(i0, i1, alpha, out, region, w, h);
        if region.is_empty() {
            return;
        }
        let s = self.settings;
        let (z0, z1) = (self.zs.of(c0, c1, &s), self.zs.of(c1, c0, &s));
        let pushpull = s.fill == Fill::PushPull;
        self.make_filled(2, region);
        let (warp0, warp1) = (&mut self.warp0, &mut self.warp1);
        let [f0, f1] = &mut self.filled_warps[..2] else {
            unreachable!("two made")
        };
        // The two warps one after the other, as the blend's (see there).
        clear(warp0, region, w);
        forward_warp(i0, c0, &z0, alpha, region, w, warp0, s.splat, s.still);
        clear(warp1, region, w);
        forward_warp(i1, c1, &z1, 1.0 - alpha, region, w, warp1, s.splat, s.still);
        if pushpull {
            f0.0.fill(warp0, i0, region, w, h, &mut f0.1);
            f1.0.fill(warp1, i1, region, w, h, &mut f1.1);
        }
        if pushpull {
            let (a0, a1) = (&self.warp0, &self.warp1);
            let filled = [&self.filled_warps[0].1[..], &self.filled_warps[1].1[..]];
            combine_filled(
                &[a0, a1],
                &filled,
                &[1.0 - alpha, alpha],
                region,
                w,
                self.settings.min_weight,
                &mut self.hole,
                out,
            );
        } else {
            self.combine(i0, i1, alpha, region, out);
        }
        match self.settings.median {
            Median::None => {}
            Median::Holes => self.median(region, out, true),
            Median::Region => self.median(region, out, false),
        }
    }

    /// At least `n` warps' filled colours, each large enough for `region`.
    fn make_filled(&mut self, n: usize, region: Rect) {
        while self.filled_warps.len() < n {
            self.filled_warps.push(Default::default());
        }
        let area = region.width() * region.height() * 3;
        for (_, f) in &mut self.filled_warps[..n] {
            if f.len() < area {
                f.resize(area, 0.0);
            }
        }
    }

    /// The two warps dissolved at α, row by row: where both land directly, and where
    /// either left a hole with that warp's hole filled along the row first.
    fn combine(&mut self, i0: &[u8], i1: &[u8], alpha: f32, region: Rect, out: &mut [u8]) {
        let w = self.width;
        let min = self.settings.min_weight;
        let occlusion = self.settings.occlusion;
        let warp = |acc, source| Warp {
            acc,
            source,
            width: w,
            min,
        };
        let (warp0, warp1) = (warp(&self.warp0, i0), warp(&self.warp1, i1));
        for y in region.y0..region.y1 {
            let row = y * w;
            let (mut holes0, mut holes1) = (false, false);
            // The span of the row where a warp left a hole.
            let (mut first, mut last) = (usize::MAX, 0);
            for x in region.x0..region.x1 {
                let i = row + x;
                let (a, b) = (
                    &self.warp0[i * ACC..(i + 1) * ACC],
                    &self.warp1[i * ACC..(i + 1) * ACC],
                );
                let (l0, l1) = (a[4] > min, b[4] > min);
                // The median smooths what neither warp reached: filled from both sides.
                self.hole[i] = !l0 && !l1;
                if !(l0 && l1) {
                    holes0 |= !l0;
                    holes1 |= !l1;
                    first = first.min(x);
                    last = x;
                    continue;
                }
                let (w0, w1) = occluded(1.0 - alpha, a, occlusion, alpha, b);
                let (s0, s1) = (w0 / a[3], w1 / b[3]);
                for c in 0..3 {
                    out[i * 3 + c] = to_u8(a[c] * s0 + b[c] * s1);
                }
            }
            if !(holes0 || holes1) {
                continue;
            }
            let span = first..last + 1;
            if holes0 {
                fill_row(&warp0, region, y, span.clone(), &mut self.fill0);
            }
            if holes1 {
                fill_row(&warp1, region, y, span.clone(), &mut self.fill1);
            }
            for x in span {
                let i = row + x;
                if self.warp0[i * ACC + 4] > min && self.warp1[i * ACC + 4] > min {
                    continue;
                }
                let v0 = colour(&self.warp0, &self.fill0, min, i, x);
                let v1 = colour(&self.warp1, &self.fill1, min, i, x);
                for c in 0..3 {
                    out[i * 3 + c] = to_u8(v0[c] + alpha * (v1[c] - v0[c]));
                }
            }
        }
    }

    /// A 3×3 median per channel over the region, or over holes and their neighbours.
    fn median(&mut self, region: Rect, out: &mut [u8], holes_only: bool) {
        let (w, h) = (self.width, self.height);
        if holes_only {
            // Grow the holes by one pixel into the mask of pixels to filter.
            let mut any = false;
            for y in region.y0..region.y1 {
                for x in region.x0..region.x1 {
                    let i = y * w + x;
                    let near = self.hole[i]
                        || (x > region.x0 && self.hole[i - 1])
                        || (x + 1 < region.x1 && self.hole[i + 1])
                        || (y > region.y0 && self.hole[i - w])
                        || (y + 1 < region.y1 && self.hole[i + w]);
                    self.mask[i] = near;
                    any |= near;
                }
            }
            if !any {
                return;
            }
        }
        // The window reaches a pixel past the region, whose values are already in `out`.
        let grown = region.dilate(1, w, h);
        for y in grown.y0..grown.y1 {
            let (s, e) = ((y * w + grown.x0) * 3, (y * w + grown.x1) * 3);
            self.filled[s..e].copy_from_slice(&out[s..e]);
        }
        for y in region.y0..region.y1 {
            for x in region.x0..region.x1 {
                if holes_only && !self.mask[y * w + x] {
                    continue;
                }
                let mut window = [[0u8; 9]; 3];
                let mut n = 0;
                for yy in y.saturating_sub(1)..(y + 2).min(h) {
                    for xx in x.saturating_sub(1)..(x + 2).min(w) {
                        let j = (yy * w + xx) * 3;
                        for (channel, value) in window.iter_mut().zip(&self.filled[j..j + 3]) {
                            channel[n] = *value;
                        }
                        n += 1;
                    }
                }
                let i = (y * w + x) * 3;
                for c in 0..3 {
                    let win = &mut window[c][..n];
                    win.sort_unstable();
                    out[i + c] = win[n / 2];
                }
            }
        }
    }
}

/// The filled warps (`filled`, over the region) dissolved with `weights`; `hole` marks
/// what no warp (`accs`) reached, for the median filter.
#[allow(clippy::too_many_arguments)]
fn combine_filled(
    accs: &[&Vec<f32>],
    filled: &[&[f32]],
    weights: &[f32],
    region: Rect,
    w: usize,
    min: f32,
    hole: &mut [bool],
    out: &mut [u8],
) {
    let rw = region.width();
    for y in region.y0..region.y1 {
        let row = y * w;
        let local = (y - region.y0) * rw * 3;
        let dst = &mut out[(row + region.x0) * 3..(row + region.x1) * 3];
        for (p, o) in dst.chunks_exact_mut(3).enumerate() {
            let mut rgb = [0.0f32; 3];
            for (f, weight) in filled.iter().zip(weights) {
                let c = &f[local + p * 3..local + p * 3 + 3];
                for (v, c) in rgb.iter_mut().zip(c) {
                    *v += weight * c;
                }
            }
            for (o, v) in o.iter_mut().zip(rgb) {
                *o = to_u8(v);
            }
            let i = row + region.x0 + p;
            hole[i] = accs.iter().all(|a| a[i * ACC + 4] <= min);
        }
    }
}

/// The dissolve's weights of two warps that both landed on a pixel (`a`, `b`: their
/// accumulators there), their shares `wa` and `wb` times each one's mean splat weight to
/// the power `p`, normalized. The mean splat weight is high where the pixels that landed
/// match in the other image and move more (in front): where one warp brings an occluded
/// or mismatched pixel, the other counts more.
#[inline]
fn occluded(wa: f32, a: &[f32], p: u32, wb: f32, b: &[f32]) -> (f32, f32) {
    if p == 0 {
        return (wa, wb);
    }
    let (za, zb) = (
        (a[3] / a[4]).powi(p as i32) * wa,
        (b[3] / b[4]).powi(p as i32) * wb,
    );
    let n = 1.0 / (za + zb);
    (za * n, zb * n)
}

/// A warp's colour at pixel `i` (column `x`): what landed there, or its filled hole.
#[inline]
fn colour(acc: &[f32], fill: &[f32], min: f32, i: usize, x: usize) -> [f32; 3] {
    let a = &acc[i * ACC..(i + 1) * ACC];
    if a[4] > min {
        let s = 1.0 / a[3];
        [a[0] * s, a[1] * s, a[2] * s]
    } else {
        [fill[x * 3], fill[x * 3 + 1], fill[x * 3 + 2]]
    }
}

/// One warp's accumulator, the image it warps, and the splat weight it must reach.
#[derive(Clone, Copy)]
struct Warp<'a> {
    acc: &'a [f32],
    source: &'a [u8],
    width: usize,
    min: f32,
}

/// Chen & Williams on one row of one warp, over `span` (which holds all its holes on the
/// row): each run of holes is interpolated linearly
/// between the colours at its two ends (one end, at the image border), into `fill`. An
/// end just outside the region is the source image's pixel: nothing moves there.
fn fill_row(warp: &Warp, region: Rect, y: usize, span: std::ops::Range<usize>, fill: &mut [f32]) {
    let Warp {
        acc,
        source,
        width: w,
        min,
    } = *warp;
    let row = y * w;
    let landed = |x: usize| acc[(row + x) * ACC + 4] > min;
    let end = |x: usize| -> [f32; 3] {
        let i = row + x;
        if x < region.x0 || x >= region.x1 {
            let p = &source[i * 3..i * 3 + 3];
            [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])]
        } else {
            let a = &acc[i * ACC..(i + 1) * ACC];
            let s = 1.0 / a[3];
            [a[0] * s, a[1] * s, a[2] * s]
        }
    };
    let mut x = span.start;
    while x < span.end {
        if landed(x) {
            x += 1;
            continue;
        }
        let start = x;
        while x < region.x1 && !landed(x) {
            x += 1;
        }
        let left = (start > 0).then(|| start - 1);
        let right = (x < w).then_some(x);
        let (lc, rc) = match (left, right) {
            (Some(l), Some(r)) => (end(l), end(r)),
            (Some(l), None) => (end(l), end(l)),
            (None, Some(r)) => (end(r), end(r)),
            (None, None) => {
                // Nothing of this warp landed on the whole row: its source row is the
                // best guess there is.
                for p in start..x {
                    for c in 0..3 {
                        fill[p * 3 + c] = f32::from(source[(row + p) * 3 + c]);
                    }
                }
                continue;
            }
        };
        let (lx, rx) = (
            left.map_or(start as f32 - 1.0, |l| l as f32),
            right.map_or(x as f32, |r| r as f32),
        );
        for p in start..x {
            let t = (p as f32 - lx) / (rx - lx);
            for c in 0..3 {
                fill[p * 3 + c] = lc[c] + t * (rc[c] - lc[c]);
            }
        }
    }
}

/// e^x to a few per cent (Schraudolph's construction of the float's bits), for splat
/// weights, where the exact value does not matter and `expf` was a third of the morph.
#[inline]
fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-20.0, 80.0);
    f32::from_bits((12_102_203.0 * x + 1_064_866_805.0) as i32 as u32)
}

#[inline]
fn to_u8(v: f32) -> u8 {
    (v + 0.5).clamp(0.0, 255.0) as u8
}

fn clear(acc: &mut [f32], region: Rect, w: usize) {
    for y in region.y0..region.y1 {
        acc[(y * w + region.x0) * ACC..(y * w + region.x1) * ACC].fill(0.0);
    }
}

/// (1−α)·I0 + α·I1 everywhere outside `region`, in 8-bit fixed point.
fn dissolve_outside(
    i0: &[u8],
    i1: &[u8],
    alpha: f32,
    out: &mut [u8],
    region: Rect,
    w: usize,
    h: usize,
) {
    let a = (alpha * 256.0).round() as u16;
    let blend = |dst: &mut [u8], s0: &[u8], s1: &[u8]| {
        for ((d, &p), &q) in dst.iter_mut().zip(s0).zip(s1) {
            *d = ((u16::from(p) * (256 - a) + u16::from(q) * a + 128) >> 8) as u8;
        }
    };
    let stride = w * 3;
    for y in 0..h {
        let row = y * stride;
        if region.is_empty() || y < region.y0 || y >= region.y1 {
            blend(
                &mut out[row..row + stride],
                &i0[row..row + stride],
                &i1[row..row + stride],
            );
        } else {
            let (l, r) = (row + region.x0 * 3, row + region.x1 * 3);
            blend(&mut out[row..l], &i0[row..l], &i1[row..l]);
            blend(
                &mut out[r..row + stride],
                &i0[r..row + stride],
                &i1[r..row + stride],
            );
        }
    }
}

/// Pushes each pixel of `image` inside `region` along `scale`·flow into `acc`, with the
/// flow's splat weights `zs`. Pixels outside the flow's rectangle, or with no flow, stay
/// where they are: the fast path.
#[allow(clippy::too_many_arguments)]
fn forward_warp(
    image: &[u8],
    flow: &SparseFlow,
    zs: &[f32],
    scale: f32,
    region: Rect,
    w: usize,
    acc: &mut [f32],
    how: Splat,
    still: f32,
) {
    let h = acc.len() / ACC / w;
    let still2 = still * still;
    let fr = flow.rect;
    let rw = fr.width();
    let (maxx, maxy) = (w as f32 - 1.0, h as f32 - 1.0);
    let stay = |acc: &mut [f32], x0: usize, x1: usize, y: usize| {
        let (src, dst) = (
            &image[(y * w + x0) * 3..(y * w + x1) * 3],
            &mut acc[(y * w + x0) * ACC..(y * w + x1) * ACC],
        );
        for (px, a) in src.chunks_exact(3).zip(dst.chunks_exact_mut(ACC)) {
            a[0] += f32::from(px[0]);
            a[1] += f32::from(px[1]);
            a[2] += f32::from(px[2]);
            a[3] += 1.0;
            a[4] += 1.0;
        }
    };
    for y in region.y0..region.y1 {
        if y < fr.y0 || y >= fr.y1 {
            stay(acc, region.x0, region.x1, y);
            continue;
        }
        let (mx0, mx1) = (fr.x0.max(region.x0), fr.x1.min(region.x1));
        stay(acc, region.x0, mx0.max(region.x0), y);
        stay(acc, mx1.min(region.x1).max(mx0), region.x1, y);
        let row = &flow.u[(y - fr.y0) * rw..(y - fr.y0 + 1) * rw];
        let rowv = &flow.v[(y - fr.y0) * rw..(y - fr.y0 + 1) * rw];
        for x in mx0..mx1 {
            let (mut u, mut v) = (row[x - fr.x0], rowv[x - fr.x0]);
            if u * u + v * v < still2 {
                (u, v) = (0.0, 0.0);
            }
            let src = (y * w + x) * 3;
            let (r, g, b) = (
                f32::from(image[src]),
                f32::from(image[src + 1]),
                f32::from(image[src + 2]),
            );
            if u == 0.0 && v == 0.0 {
                let a = &mut acc[(y * w + x) * ACC..(y * w + x + 1) * ACC];
                a[0] += r;
                a[1] += g;
                a[2] += b;
                a[3] += 1.0;
                a[4] += 1.0;
                continue;
            }
            let (tx, ty) = (x as f32 + u * scale, y as f32 + v * scale);
            if !(0.0..=maxx).contains(&tx) || !(0.0..=maxy).contains(&ty) {
                continue;
            }
            let z = zs[(y - fr.y0) * rw + x - fr.x0];
            splat(acc, w, h, tx, ty, [r, g, b], z, how);
        }
    }
}

/// Lands colour `rgb` with collision weight `z` at (`tx`, `ty`) in `acc` (`w` wide, `h`
/// high), on the nearest pixel or spread bilinearly over the four around it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn splat(acc: &mut [f32], w: usize, h: usize, tx: f32, ty: f32, rgb: [f32; 3], z: f32, how: Splat) {
    let (r, g, b) = (rgb[0] * z, rgb[1] * z, rgb[2] * z);
    let add = |a: &mut [f32], wt: f32| {
        a[0] += wt * r;
        a[1] += wt * g;
        a[2] += wt * b;
        a[3] += wt * z;
        a[4] += wt;
    };
    match how {
        Splat::Nearest => {
            let d = (ty + 0.5) as usize * w + (tx + 0.5) as usize;
            add(&mut acc[d * ACC..(d + 1) * ACC], 1.0);
        }
        Splat::Bilinear => {
            let (x0, y0) = (tx as usize, ty as usize);
            let (fx, fy) = (tx - x0 as f32, ty - y0 as f32);
            let weights = [
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            ];
            if x0 + 1 < w && y0 + 1 < h {
                // Inside the image the four pixels are two pairs of neighbours: two
                // slices, one bounds check each.
                let (above, below) = acc[(y0 * w + x0) * ACC..].split_at_mut(w * ACC);
                let (a0, a1) = above[..2 * ACC].split_at_mut(ACC);
                let (b0, b1) = below[..2 * ACC].split_at_mut(ACC);
                add(a0, weights[0]);
                add(a1, weights[1]);
                add(b0, weights[2]);
                add(b1, weights[3]);
                return;
            }
            let x1 = (x0 + 1).min(w - 1);
            let y1 = (y0 + 1).min(h - 1);
            for (d, wt) in [y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1]
                .into_iter()
                .zip(weights)
            {
                add(&mut acc[d * ACC..(d + 1) * ACC], wt);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::Flow;

    fn gradient_image(w: usize, h: usize, seed: u8) -> Vec<u8> {
        (0..w * h * 3)
            .map(|i| ((i * 7 + seed as usize * 31) % 251) as u8)
            .collect()
    }

    fn uniform_flow(w: usize, h: usize, u: f32, v: f32) -> SparseFlow {
        let mut f = Flow::zero(w, h);
        f.u.fill(u);
        f.v.fill(v);
        SparseFlow::from_dense(&f, 0.0)
    }

    #[test]
    fn fast_exp_is_close() {
        for x in [-9.0f32, -2.0, -0.5, 0.0, 0.3, 1.0, 5.0, 20.0] {
            let (fast, exact) = (fast_exp(x), x.exp());
            assert!((fast / exact - 1.0).abs() < 0.07, "{x}: {fast} vs {exact}");
        }
    }

    #[test]
    fn endpoints_are_the_images() {
        let (w, h) = (16, 12);
        let (a, b) = (gradient_image(w, h, 1), gradient_image(w, h, 2));
        let (c0, c1) = (uniform_flow(w, h, 2.0, 1.0), uniform_flow(w, h, -2.0, -1.0));
        let mut m = Morpher::new(w, h);
        let mut out = vec![0; w * h * 3];
        m.morph(&a, &b, &c0, &c1, 0.0, &mut out);
        assert_eq!(out, a);
        m.morph(&a, &b, &c0, &c1, 1.0, &mut out);
        assert_eq!(out, b);
    }

    #[test]
    fn zero_flow_is_a_cross_dissolve() {
        let (w, h) = (8, 8);
        let (a, b) = (vec![100u8; w * h * 3], vec![200u8; w * h * 3]);
        let zero = SparseFlow::from_dense(&Flow::zero(w, h), 0.01);
        assert!(zero.rect.is_empty());
        let mut out = vec![0; w * h * 3];
        Morpher::new(w, h).morph(&a, &b, &zero, &zero, 0.25, &mut out);
        assert!(out.iter().all(|&p| p == 125), "{out:?}");
    }

    #[test]
    fn a_square_moves_halfway() {
        // A bright 4×4 square at x 4..8 in I0 and at x 12..16 in I1 (8 px to the right).
        let (w, h) = (24, 12);
        let mut a = vec![0u8; w * h * 3];
        let mut b = vec![0u8; w * h * 3];
        let mut c0 = Flow::zero(w, h);
        let mut c1 = Flow::zero(w, h);
        for y in 4..8 {
            for x in 4..8 {
                a[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(255);
                b[(y * w + x + 8) * 3..(y * w + x + 8) * 3 + 3].fill(255);
                c0.u[y * w + x] = 8.0;
                c1.u[y * w + x + 8] = -8.0;
            }
        }
        let (c0, c1) = (
            SparseFlow::from_dense(&c0, 0.01),
            SparseFlow::from_dense(&c1, 0.01),
        );
        let mut out = vec![0; w * h * 3];
        Morpher::with_settings(
            w,
            h,
            Settings {
                median: Median::None,
                ..Settings::default()
            },
        )
        .morph(&a, &b, &c0, &c1, 0.5, &mut out);
        let at = |x: usize, y: usize| out[(y * w + x) * 3];
        // The square moves more than the background it lands on, so it is in front.
        for y in 4..8 {
            for x in 8..12 {
                assert!(
                    at(x, y) > 200,
                    "({x},{y}) should hold the moved square, not {}",
                    at(x, y)
                );
            }
        }
        assert!(at(2, 5) == 0 && at(14, 5) < 255 && at(10, 1) == 0);
    }

    #[test]
    fn what_only_one_image_has_fades_with_alpha() {
        // A closing mouth: I0 has a dark patch, I1 none; I1's pixels over the patch move
        // away (its flow back to I0), so at α = 0.9 only I0's dark pixels land there. They
        // must weigh 1 − α, not show alone until the last frame.
        let (w, h) = (60, 10);
        let mut i0 = vec![200u8; w * h * 3];
        for y in 0..h {
            for x in 20..30 {
                i0[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(20);
            }
        }
        let i1 = vec![200u8; w * h * 3];
        let c0 = SparseFlow::none(w, h);
        let rect = Rect {
            x0: 20,
            y0: 0,
            x1: 30,
            y1: h,
        };
        let n = rect.width() * rect.height();
        let c1 = SparseFlow::new(w, h, rect, vec![20.0; n], vec![0.0; n]);
        let mut out = vec![0u8; w * h * 3];
        Morpher::new(w, h).morph(&i0, &i1, &c0, &c1, 0.9, &mut out);
        for x in 20..22 {
            let v = out[(5 * w + x) * 3];
            assert!(v > 150, "pixel {x} is {v}: the dark patch shows at α = 0.9");
        }
        // Where both land, without occlusion weighting the dissolve is the plain one.
        let plain = Settings {
            occlusion: 0,
            ..Settings::default()
        };
        Morpher::with_settings(w, h, plain).morph(&i0, &i1, &c0, &c1, 0.9, &mut out);
        let v = out[(5 * w + 25) * 3];
        assert!((v as i32 - 182).abs() <= 2, "{v}");
    }

    #[test]
    fn occlusion_weighting_favours_the_warp_with_the_higher_splat_weight() {
        // Accumulators of two warps on one pixel: R, G, B by weight, weight, coverage.
        let good = [100.0, 100.0, 100.0, 1.0, 1.0];
        let poor = [25.0, 25.0, 25.0, 0.25, 1.0];
        assert_eq!(occluded(0.5, &good, 0, 0.5, &poor), (0.5, 0.5));
        let (a, b) = occluded(0.5, &good, 4, 0.5, &good);
        assert!((a - 0.5).abs() < 1e-6 && (b - 0.5).abs() < 1e-6);
        let (a, b) = occluded(0.5, &good, 4, 0.5, &poor);
        assert!(a > 0.99 && (a + b - 1.0).abs() < 1e-6, "{a} {b}");
    }

    #[test]
    fn motion_under_the_still_threshold_is_a_cross_dissolve() {
        // A third of a pixel everywhere: under `still` the pixels stay put, not resampled.
        let (w, h) = (16, 12);
        let (a, b) = (gradient_image(w, h, 1), gradient_image(w, h, 2));
        let (c0, c1) = (uniform_flow(w, h, 0.3, 0.2), uniform_flow(w, h, -0.3, -0.2));
        let mut out = vec![0; w * h * 3];
        Morpher::new(w, h).morph(&a, &b, &c0, &c1, 0.5, &mut out);
        for ((o, p), q) in out.iter().zip(&a).zip(&b) {
            let mean = (f32::from(*p) + f32::from(*q)) / 2.0;
            assert!((f32::from(*o) - mean).abs() <= 1.0, "{o} against {mean}");
        }
        let moving = Settings {
            still: 0.0,
            ..Settings::default()
        };
        let mut resampled = vec![0; w * h * 3];
        Morpher::with_settings(w, h, moving).morph(&a, &b, &c0, &c1, 0.5, &mut resampled);
        assert_ne!(out, resampled, "without the threshold the pixels move");
    }

    #[test]
    fn holes_are_filled_between_their_ends() {
        // A stretching flow (x ↦ 1.5x on the left half, then a shift) leaves gaps in each
        // warp; no destination inside the row may stay black.
        let (w, h) = (32, 3);
        let a: Vec<u8> = (0..w * h).flat_map(|i| [(i % w * 8) as u8; 3]).collect();
        let mut f = Flow::zero(w, h);
        for y in 0..h {
            for x in 0..w {
                f.u[y * w + x] = if x < 16 { 0.5 * x as f32 } else { 8.0 };
            }
        }
        let c = SparseFlow::from_dense(&f, 0.01);
        let mut m = Morpher::with_settings(
            w,
            h,
            Settings {
                median: Median::None,
                splat: Splat::Nearest,
                ..Settings::default()
            },
        );
        let mut out = vec![0; w * h * 3];
        m.morph(&a, &a, &c, &c, 0.5, &mut out);
        for x in 1..w - 1 {
            let v = out[(w + x) * 3];
            assert!(v > 0, "pixel {x} of the middle row is an unfilled hole");
        }
        // Filled values lie between their neighbours: the row stays monotone.
        let row: Vec<u8> = (0..w).map(|x| out[(w + x) * 3]).collect();
        assert!(row[1..28].windows(2).all(|p| p[0] <= p[1]), "{row:?}");
    }

    #[test]
    fn kept_weights_morph_as_prepared_ones_do() {
        // Unprepared flows get their weights computed once and kept; the frames must be
        // those of prepared flows, frame after frame.
        let (w, h) = (24, 16);
        let (a, b) = (gradient_image(w, h, 3), gradient_image(w, h, 4));
        let mut f = Flow::zero(w, h);
        for y in 4..12 {
            for x in 6..14 {
                f.u[y * w + x] = 2.5;
                f.v[y * w + x] = -0.75;
            }
        }
        let c0 = SparseFlow::from_dense(&f, 0.01);
        let mut back = f.clone();
        back.u.iter_mut().for_each(|u| *u = -*u);
        back.v.iter_mut().for_each(|v| *v = -*v);
        let c1 = SparseFlow::from_dense(&back, 0.01);
        let (mut p0, mut p1) = (c0.clone(), c1.clone());
        prepare(&mut p0, &mut p1, &Settings::default());
        let (mut kept, mut prepared) = (Morpher::new(w, h), Morpher::new(w, h));
        let (mut x, mut y) = (vec![0; w * h * 3], vec![0; w * h * 3]);
        for alpha in [0.3, 0.6, 0.3] {
            kept.morph(&a, &b, &c0, &c1, alpha, &mut x);
            prepared.morph(&a, &b, &p0, &p1, alpha, &mut y);
            assert_eq!(x, y, "at α = {alpha}");
        }
    }

    #[test]
    fn settings_are_changed_by_name_and_bad_ones_said() {
        let s = Settings::default()
            .with("consistency=1, fill=rows,median=none,occlusion=2,still=0")
            .unwrap();
        assert_eq!(
            (s.consistency, s.fill, s.median, s.occlusion, s.still),
            (1.0, Fill::Rows, Median::None, 2, 0.0)
        );
        let e = Settings::default().with("fill=sideways").unwrap_err();
        assert_eq!(e, "\"fill=sideways\" is not a morph setting (key=value)");
    }
}
