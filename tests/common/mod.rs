//! Shared by the integration tests: the FG-NET clip's frames and a seeded random source.

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::OnceLock;

use image::RgbImage;

/// The FG-NET talking-face clip, which `scripts/setup.sh` fetches. A test that needs it
/// fails, loudly, when it is missing: it is part of the set-up, not optional.
pub fn franck_clip() -> PathBuf {
    let path = miketalk::paths::franck_clip();
    assert!(
        path.is_file(),
        "{} is missing: run scripts/setup.sh (it fetches the FG-NET clip)",
        path.display()
    );
    path
}

/// Frames of the clip, decoded once per test binary.
pub fn franck_frames(indices: &[usize]) -> Vec<RgbImage> {
    static CACHE: OnceLock<std::sync::Mutex<Vec<(usize, RgbImage)>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut cache = cache.lock().unwrap();
    let missing: Vec<usize> = indices
        .iter()
        .copied()
        .filter(|i| !cache.iter().any(|(j, _)| j == i))
        .collect();
    if !missing.is_empty() {
        let frames =
            miketalk::video::read_frames(&franck_clip(), &missing).expect("the clip decodes");
        cache.extend(missing.into_iter().zip(frames));
    }
    indices
        .iter()
        .map(|i| cache.iter().find(|(j, _)| j == i).unwrap().1.clone())
        .collect()
}

/// A small deterministic random source (xorshift64*), so test inputs are reproducible.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.max(1))
    }

    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) / (1u64 << 24) as f32
    }

    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

/// The pixels that change between two frames: luma differs by more than 4 % after a
/// light blur. Quality is measured there, where a morph can be told from a dissolve.
pub fn moving_mask(a: &RgbImage, b: &RgbImage) -> Vec<bool> {
    use miketalk::flow::Plane;
    let (la, lb) = (Plane::luma(a).blur(1.0), Plane::luma(b).blur(1.0));
    la.data
        .iter()
        .zip(&lb.data)
        .map(|(x, y)| (x - y).abs() > 0.04)
        .collect()
}

/// PSNR in dB over the masked pixels, all three channels.
pub fn psnr_masked(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((pa, pb), &m) in a.pixels().zip(b.pixels()).zip(mask) {
        if m {
            for c in 0..3 {
                sum += (f64::from(pa[c]) - f64::from(pb[c])).powi(2);
            }
            n += 3;
        }
    }
    10.0 * (255.0f64 * 255.0 / (sum / n.max(1) as f64).max(1e-10)).log10()
}

/// Mean SSIM (Wang et al., Gaussian window σ = 1.5, on luma) over the masked pixels.
pub fn ssim_masked(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> f64 {
    use miketalk::flow::Plane;
    let (x, y) = (Plane::luma(a), Plane::luma(b));
    let product = |p: &Plane, q: &Plane| Plane {
        width: p.width,
        height: p.height,
        data: p.data.iter().zip(&q.data).map(|(s, t)| s * t).collect(),
    };
    let (mx, my) = (x.blur(1.5), y.blur(1.5));
    let (sxx, syy, sxy) = (
        product(&x, &x).blur(1.5),
        product(&y, &y).blur(1.5),
        product(&x, &y).blur(1.5),
    );
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..x.data.len() {
        if !mask[i] {
            continue;
        }
        let (ux, uy) = (f64::from(mx.data[i]), f64::from(my.data[i]));
        let vx = f64::from(sxx.data[i]) - ux * ux;
        let vy = f64::from(syy.data[i]) - uy * uy;
        let cxy = f64::from(sxy.data[i]) - ux * uy;
        sum +=
            ((2.0 * ux * uy + c1) * (2.0 * cxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2));
        n += 1;
    }
    sum / n.max(1) as f64
}
