//! Optical flow accuracy on real photographic texture: frames of the FG-NET talking-face
//! clip warped by known smooth displacement fields of up to 12 px.

mod common;

use common::{Rng, endpoint_error, franck_frames, smooth_field, warp_back};
use miketalk_core::flow::{self, Flow, Plane};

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
