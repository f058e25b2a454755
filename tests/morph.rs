//! The morph against real footage: for frame triplets (t, t+g/2, t+g) of the FG-NET clip,
//! the morph of frames t and t+g at α = 0.5 must beat a plain cross-dissolve at predicting
//! frame t+g/2, in PSNR and in SSIM, over the pixels that move.

mod common;

use common::{franck_frames, moving_mask, psnr_masked, ssim_masked};
use image::RgbImage;
use miketalk_core::flow::{self, Plane, SparseFlow};
use miketalk_core::morph::Morpher;

fn dissolve(a: &RgbImage, b: &RgbImage) -> RgbImage {
    let mut out = a.clone();
    for (o, q) in out.iter_mut().zip(b.iter()) {
        *o = (u16::from(*o) + u16::from(*q)).div_ceil(2) as u8;
    }
    out
}

#[test]
fn morph_beats_cross_dissolve_on_real_triplets() {
    // Gaps of 8 and 12 frames: a third and half a second at 24 fps.
    let mut indices = Vec::new();
    for k in 0..10 {
        let t = 150 + 460 * k;
        for g in [8, 12] {
            indices.extend([t, t + g / 2, t + g]);
        }
    }
    let frames = franck_frames(&indices);
    let (w, h) = (frames[0].width() as usize, frames[0].height() as usize);
    let mut morpher = Morpher::new(w, h);
    let mut out = RgbImage::new(w as u32, h as u32);
    let (mut morph_psnr, mut morph_ssim, mut dis_psnr, mut dis_ssim) = (0.0, 0.0, 0.0, 0.0);
    let n = frames.len() / 3;
    for (k, tri) in frames.chunks(3).enumerate() {
        let (a, truth, b) = (&tri[0], &tri[1], &tri[2]);
        let settings = flow::Settings::visemes();
        let c0 = flow::compute(&Plane::luma(a), &Plane::luma(b), &settings);
        let c1 = flow::compute(&Plane::luma(b), &Plane::luma(a), &settings);
        let (c0, c1) = (
            SparseFlow::from_dense(&c0, 0.05),
            SparseFlow::from_dense(&c1, 0.05),
        );
        morpher.morph(a.as_raw(), b.as_raw(), &c0, &c1, 0.5, &mut out);
        let mask = moving_mask(a, b);
        let plain = dissolve(a, b);
        let (mp, ms) = (
            psnr_masked(&out, truth, &mask),
            ssim_masked(&out, truth, &mask),
        );
        let (dp, ds) = (
            psnr_masked(&plain, truth, &mask),
            ssim_masked(&plain, truth, &mask),
        );
        eprintln!("triplet {k}: morph {mp:.2} dB / {ms:.4}, dissolve {dp:.2} dB / {ds:.4}");
        morph_psnr += mp / n as f64;
        morph_ssim += ms / n as f64;
        dis_psnr += dp / n as f64;
        dis_ssim += ds / n as f64;
    }
    eprintln!(
        "mean: morph {morph_psnr:.2} dB / SSIM {morph_ssim:.4}; dissolve {dis_psnr:.2} dB / SSIM {dis_ssim:.4}"
    );
    assert!(
        morph_psnr > dis_psnr,
        "PSNR: morph {morph_psnr:.2} dB, dissolve {dis_psnr:.2} dB"
    );
    assert!(
        morph_ssim > dis_ssim,
        "SSIM: morph {morph_ssim:.4}, dissolve {dis_ssim:.4}"
    );
}

#[test]
fn morph_endpoints_are_the_real_frames() {
    let frames = franck_frames(&[1000, 1010]);
    let (a, b) = (&frames[0], &frames[1]);
    let (w, h) = (a.width() as usize, a.height() as usize);
    let settings = flow::Settings::visemes();
    let c0 = SparseFlow::from_dense(&flow::between(a, b, &settings), 0.05);
    let c1 = SparseFlow::from_dense(&flow::between(b, a, &settings), 0.05);
    let mut out = vec![0u8; w * h * 3];
    let mut morpher = Morpher::new(w, h);
    morpher.morph(a.as_raw(), b.as_raw(), &c0, &c1, 0.0, &mut out);
    assert!(out == *a.as_raw());
    morpher.morph(a.as_raw(), b.as_raw(), &c0, &c1, 1.0, &mut out);
    assert!(out == *b.as_raw());
    // Close to the ends, the morph is close to the end images.
    morpher.morph(a.as_raw(), b.as_raw(), &c0, &c1, 0.02, &mut out);
    let near = RgbImage::from_raw(w as u32, h as u32, out.clone()).unwrap();
    assert!(psnr_masked(&near, a, &vec![true; w * h]) > 35.0);
}
