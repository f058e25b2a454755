//! Optical flow accuracy on real photographic texture: frames of the FG-NET talking-face
//! clip warped by known smooth displacement fields of up to 12 px.

mod common;

use common::{Rng, franck_frames};
use miketalk::flow::{self, Flow, Plane};

/// A smooth field: a sum of Gaussian bumps plus a gentle zoom about a random centre,
/// scaled so that its largest displacement is `max` pixels.
fn smooth_field(w: usize, h: usize, max: f32, rng: &mut Rng) -> Flow {
    let mut field = Flow::zero(w, h);
    let bumps: Vec<[f32; 5]> = (0..4)
        .map(|_| {
            let angle = rng.range(0.0, std::f32::consts::TAU);
            [
                rng.range(0.0, w as f32),
                rng.range(0.0, h as f32),
                rng.range(35.0, 80.0),
                angle.cos(),
                angle.sin(),
            ]
        })
        .collect();
    let (zx, zy, zoom) = (
        rng.range(0.3, 0.7) * w as f32,
        rng.range(0.3, 0.7) * h as f32,
        rng.range(-0.03, 0.03),
    );
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (fx, fy) = (x as f32, y as f32);
            let (mut u, mut v) = (zoom * (fx - zx), zoom * (fy - zy));
            for [cx, cy, s, dx, dy] in &bumps {
                let g = (-((fx - cx).powi(2) + (fy - cy).powi(2)) / (2.0 * s * s)).exp();
                u += g * dx * max;
                v += g * dy * max;
            }
            field.u[i] = u;
            field.v[i] = v;
        }
    }
    let peak = field.max_magnitude();
    for i in 0..w * h {
        field.u[i] *= max / peak;
        field.v[i] *= max / peak;
    }
    field
}

/// B(x) = A(x + G(x)): the flow from B to A is then G itself.
fn warp_back(a: &Plane, g: &Flow) -> Plane {
    let mut b = Plane::new(a.width, a.height);
    for y in 0..a.height {
        for x in 0..a.width {
            let i = y * a.width + x;
            b.data[i] = a.bicubic(x as f32 + g.u[i], y as f32 + g.v[i]);
        }
    }
    b
}

/// Mean end-point error and the share of pixels over 1 px, away from the borders (and
/// from pixels whose match lies outside the image).
fn endpoint_error(estimate: &Flow, truth: &Flow, margin: usize) -> (f64, f64) {
    let (w, h) = (truth.width, truth.height);
    let (mut sum, mut over, mut n) = (0.0f64, 0usize, 0usize);
    for y in margin..h - margin {
        for x in margin..w - margin {
            let i = y * w + x;
            let (tx, ty) = (x as f32 + truth.u[i], y as f32 + truth.v[i]);
            if tx < margin as f32
                || ty < margin as f32
                || tx > (w - margin) as f32
                || ty > (h - margin) as f32
            {
                continue;
            }
            let e = ((estimate.u[i] - truth.u[i]).powi(2) + (estimate.v[i] - truth.v[i]).powi(2))
                .sqrt();
            sum += f64::from(e);
            over += usize::from(e > 1.0);
            n += 1;
        }
    }
    (sum / n as f64, over as f64 / n as f64)
}

#[test]
fn flow_accuracy_on_warped_real_texture() {
    let frames = franck_frames(&[200, 1400, 2600, 3800]);
    let mut rng = Rng::new(2026);
    let mut results = Vec::new();
    for (k, frame) in frames.iter().enumerate() {
        let a = Plane::luma(frame);
        let max = [12.0, 9.0, 12.0, 6.0][k];
        let truth = smooth_field(a.width, a.height, max, &mut rng);
        let b = warp_back(&a, &truth);
        let estimate = flow::compute(&b, &a, &flow::Settings::default());
        let (epe, over) = endpoint_error(&estimate, &truth, 16);
        eprintln!(
            "pair {k}: max {max} px, mean EPE {epe:.3} px, {:.2} % over 1 px",
            over * 100.0
        );
        results.push((epe, over));
    }
    let mean_epe = results.iter().map(|r| r.0).sum::<f64>() / results.len() as f64;
    let mean_over = results.iter().map(|r| r.1).sum::<f64>() / results.len() as f64;
    eprintln!(
        "all pairs: mean EPE {mean_epe:.3} px, {:.2} % over 1 px",
        mean_over * 100.0
    );
    assert!(
        mean_epe <= 0.25,
        "mean EPE {mean_epe:.3} px exceeds 0.25 px"
    );
    for (epe, _) in results {
        assert!(epe <= 0.35, "one pair's mean EPE is {epe:.3} px");
    }
}

#[test]
fn flow_of_identical_images_is_zero_and_of_a_shift_is_the_shift() {
    let frame = &franck_frames(&[200])[0];
    let a = Plane::luma(frame);
    let zero = flow::compute(&a, &a, &flow::Settings::default());
    assert!(zero.max_magnitude() < 0.05, "{}", zero.max_magnitude());
    let shift = Flow {
        u: vec![3.5; a.data.len()],
        v: vec![-2.25; a.data.len()],
        ..Flow::zero(a.width, a.height)
    };
    let b = warp_back(&a, &shift);
    let estimate = flow::compute(&b, &a, &flow::Settings::default());
    let (epe, _) = endpoint_error(&estimate, &shift, 16);
    assert!(epe < 0.1, "EPE {epe} for a constant shift");
}

#[test]
fn round_trip_error_is_small_for_consistent_flows() {
    let frame = &franck_frames(&[1400])[0];
    let a = Plane::luma(frame);
    let mut rng = Rng::new(7);
    let truth = smooth_field(a.width, a.height, 8.0, &mut rng);
    let b = warp_back(&a, &truth);
    let forward = flow::compute(&b, &a, &flow::Settings::default());
    let backward = flow::compute(&a, &b, &flow::Settings::default());
    let err = forward.round_trip_error(&backward);
    let (w, h) = (a.width, a.height);
    let interior: Vec<f32> = (20..h - 20)
        .flat_map(|y| (20..w - 20).map(move |x| y * w + x))
        .map(|i| err[i])
        .collect();
    let mean = interior.iter().sum::<f32>() / interior.len() as f32;
    assert!(mean < 0.5, "mean round-trip error {mean}");
}
