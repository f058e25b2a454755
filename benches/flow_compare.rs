//! Flow accuracy and speed on the accuracy test's four pairs (frames of the FG-NET clip
//! warped by known smooth fields of up to 12 px), written out as 8-bit PNGs with their
//! true flows so that `scripts/compare_flow.py` can run OpenCV's DIS and Farneback on the
//! very same pairs. Output folder: the first argument not starting with `-`, else
//! `target/flow-pairs`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use miketalk_core::flow::{self, Plane};

fn main() {
    let dir = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map_or_else(
            || std::path::PathBuf::from("target/flow-pairs"),
            std::path::PathBuf::from,
        );
    std::fs::create_dir_all(&dir).expect("the output folder");
    let frames = common::franck_frames(&[200, 1400, 2600, 3800]);
    let mut rng = common::Rng::new(2026);
    let (mut epe_sum, mut over_sum, mut seconds) = (0.0, 0.0, 0.0);
    for (k, frame) in frames.iter().enumerate() {
        let a = Plane::luma(frame);
        let max = [12.0, 9.0, 12.0, 6.0][k];
        let truth = common::smooth_field(a.width, a.height, max, &mut rng);
        let b = common::warp_back(&a, &truth);
        // Quantized to 8 bits as the PNGs hold them, so every method sees the same input.
        let to_gray = |p: &Plane| {
            image::GrayImage::from_raw(
                p.width as u32,
                p.height as u32,
                p.data
                    .iter()
                    .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
                    .collect(),
            )
            .expect("sizes match")
        };
        let (ga, gb) = (to_gray(&a), to_gray(&b));
        ga.save(dir.join(format!("a_{k}.png")))
            .expect("writing a PNG");
        gb.save(dir.join(format!("b_{k}.png")))
            .expect("writing a PNG");
        flow::flo::write(
            &truth,
            &mut std::fs::File::create(dir.join(format!("truth_{k}.flo"))).expect("a .flo"),
        )
        .expect("writing a .flo");
        let back = |g: &image::GrayImage| Plane {
            width: g.width() as usize,
            height: g.height() as usize,
            data: g.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
        };
        let started = Instant::now();
        let estimate = flow::compute(&back(&gb), &back(&ga), &flow::Settings::default());
        seconds += started.elapsed().as_secs_f64();
        let (epe, over) = common::endpoint_error(&estimate, &truth, 16);
        println!(
            "flow_compare/pair{k}: miketalk EPE {epe:.3} px, {:.2} % over 1 px",
            over * 100.0
        );
        epe_sum += epe;
        over_sum += over;
    }
    println!(
        "flow_compare/mean: miketalk EPE {:.3} px, {:.2} % over 1 px, {:.0} ms per pair (one thread); pairs in {}",
        epe_sum / 4.0,
        over_sum * 25.0,
        seconds * 250.0,
        dir.display()
    );
}
