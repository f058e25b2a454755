//! The morph against the whole FG-NET clip (issue 6): for every triplet (t, t+g/2, t+g) with
//! t a multiple of g, g = 8 and 12, the morph of frames t and t+g at α = 0.5 is compared with
//! frame t+g/2, beside a cross-dissolve, by PSNR and SSIM over the pixels that move.
//! Triplets touching a frame the default model's visemes were taken from are held out.
//! Run with `cargo bench --bench franck_triplets`; it prints one line per gap and a summary
//! line per gap in the README's form.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::{franck_clip, moving_mask, psnr_masked, ssim_masked};
use gstmiketalk::flow::{self, Plane, SparseFlow};
use gstmiketalk::model::extract::FrameList;
use gstmiketalk::morph::Morpher;
use image::RgbImage;
use rayon::prelude::*;

fn dissolve(a: &RgbImage, b: &RgbImage) -> RgbImage {
    let mut out = a.clone();
    for (o, q) in out.iter_mut().zip(b.iter()) {
        *o = (u16::from(*o) + u16::from(*q)).div_ceil(2) as u8;
    }
    out
}

/// (morph PSNR, morph SSIM, dissolve PSNR, dissolve SSIM, median motion in px over the
/// moving pixels) for one triplet.
fn score(a: &RgbImage, truth: &RgbImage, b: &RgbImage) -> Option<[f64; 5]> {
    let mask = moving_mask(a, b);
    if mask.iter().filter(|&&m| m).count() < 200 {
        return None; // nothing moves: both predict the frame perfectly
    }
    let settings = flow::Settings::visemes();
    let (la, lb) = (Plane::luma(a), Plane::luma(b));
    let dense = flow::compute(&la, &lb, &settings);
    let mut motion: Vec<f32> = (0..mask.len())
        .filter(|&i| mask[i])
        .map(|i| dense.u[i].hypot(dense.v[i]))
        .collect();
    motion.sort_by(f32::total_cmp);
    let c0 = SparseFlow::from_dense(&dense, 0.05);
    let c1 = SparseFlow::from_dense(&flow::compute(&lb, &la, &settings), 0.05);
    let (w, h) = a.dimensions();
    let mut out = RgbImage::new(w, h);
    Morpher::new(w as usize, h as usize).morph(a.as_raw(), b.as_raw(), &c0, &c1, 0.5, &mut out);
    let plain = dissolve(a, b);
    Some([
        psnr_masked(&out, truth, &mask),
        ssim_masked(&out, truth, &mask),
        psnr_masked(&plain, truth, &mask),
        ssim_masked(&plain, truth, &mask),
        f64::from(motion[motion.len() / 2]),
    ])
}

fn main() {
    let started = Instant::now();
    let list = FrameList::load(std::path::Path::new("models/franck/frames.toml"))
        .expect("models/franck/frames.toml loads");
    let mut used: Vec<usize> = list.visemes.iter().map(|v| v.frame).collect();
    used.push(list.reference);
    let frames: Vec<RgbImage> = gstmiketalk::video::Frames::open(&franck_clip())
        .expect("the clip opens")
        .map(|f| f.expect("the clip decodes").1)
        .collect();
    println!(
        "{} frames decoded in {:.1} s",
        frames.len(),
        started.elapsed().as_secs_f64()
    );
    for g in [8usize, 12] {
        let all: Vec<usize> = (0..frames.len().saturating_sub(g)).step_by(g).collect();
        let starts: Vec<usize> = all
            .iter()
            .copied()
            .filter(|&t| !used.iter().any(|&u| u >= t && u <= t + g))
            .collect();
        let t0 = Instant::now();
        let scores: Vec<[f64; 5]> = starts
            .par_iter()
            .filter_map(|&t| score(&frames[t], &frames[t + g / 2], &frames[t + g]))
            .collect();
        let n = scores.len() as f64;
        let mean = |k: usize| scores.iter().map(|s| s[k]).sum::<f64>() / n;
        let wins = scores.iter().filter(|s| s[0] > s[2] && s[1] > s[3]).count();
        println!(
            "g = {g:2}: {} triplets ({} held out, {} without motion): morph {:.2} dB / SSIM {:.4}, dissolve {:.2} dB / SSIM {:.4}; morph better in both on {wins} ({:.0} %), {:.0} s",
            scores.len(),
            all.len() - starts.len(),
            starts.len() - scores.len(),
            mean(0),
            mean(1),
            mean(2),
            mean(3),
            100.0 * wins as f64 / n,
            t0.elapsed().as_secs_f64()
        );
        // Where it wins and loses: by how far the moving pixels move.
        for (lo, hi) in [(0.0, 1.0), (1.0, 3.0), (3.0, f64::INFINITY)] {
            let bucket: Vec<&[f64; 5]> =
                scores.iter().filter(|s| s[4] >= lo && s[4] < hi).collect();
            if bucket.is_empty() {
                continue;
            }
            let k = bucket.len() as f64;
            let wins = bucket.iter().filter(|s| s[0] > s[2] && s[1] > s[3]).count();
            println!(
                "        median motion {lo}–{hi} px: {} triplets, morph − dissolve {:+.2} dB / {:+.4} SSIM, better in both on {:.0} %",
                bucket.len(),
                bucket.iter().map(|s| s[0] - s[2]).sum::<f64>() / k,
                bucket.iter().map(|s| s[1] - s[3]).sum::<f64>() / k,
                100.0 * wins as f64 / k
            );
        }
    }
}
