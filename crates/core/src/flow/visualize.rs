//! The colour-wheel picture of a flow field (Baker et al., the Middlebury benchmark): hue
//! gives the direction, saturation the magnitude relative to the largest.

use image::RgbImage;

use super::Flow;

/// Middlebury's wheel: RY, YG, GC, CB, BM, MR segments of 15, 6, 4, 11, 13 and 6 hues.
fn wheel() -> Vec<[f32; 3]> {
    let segments = [
        (15, [255.0, 0.0, 0.0], [255.0, 255.0, 0.0]),
        (6, [255.0, 255.0, 0.0], [0.0, 255.0, 0.0]),
    ];
    let more = [
        (4, [0.0, 255.0, 0.0], [0.0, 255.0, 255.0]),
        (11, [0.0, 255.0, 255.0], [0.0, 0.0, 255.0]),
        (13, [0.0, 0.0, 255.0], [255.0, 0.0, 255.0]),
        (6, [255.0, 0.0, 255.0], [255.0, 0.0, 0.0]),
    ];
    let mut colours = Vec::with_capacity(55);
    for (n, from, to) in segments.into_iter().chain(more) {
        for i in 0..n {
            let t = i as f32 / n as f32;
            colours.push([0, 1, 2].map(|c| from[c] + t * (to[c] - from[c])));
        }
    }
    colours
}

/// Draws `flow`; magnitudes are scaled so that the largest is fully saturated.
pub fn colour_wheel(flow: &Flow) -> RgbImage {
    let wheel = wheel();
    let n = wheel.len() as f32;
    let max = flow.max_magnitude().max(1e-6);
    let mut out = RgbImage::new(flow.width as u32, flow.height as u32);
    for (i, px) in out.pixels_mut().enumerate() {
        let (u, v) = (flow.u[i] / max, flow.v[i] / max);
        let radius = (u * u + v * v).sqrt().min(1.0);
        let angle = (-v).atan2(-u) / std::f32::consts::PI;
        let fk = (angle + 1.0) / 2.0 * (n - 1.0);
        let k0 = fk.floor() as usize % wheel.len();
        let k1 = (k0 + 1) % wheel.len();
        let f = fk - fk.floor();
        let rgb = [0, 1, 2].map(|c| {
            let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
            (255.0 * (1.0 - radius * (1.0 - col))).round() as u8
        });
        px.0 = rgb;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_flow_is_white_and_directions_differ() {
        let mut flow = Flow::zero(3, 1);
        flow.u[1] = 1.0;
        flow.v[2] = 1.0;
        let img = colour_wheel(&flow);
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        assert_ne!(img.get_pixel(1, 0).0, img.get_pixel(2, 0).0);
        assert_ne!(img.get_pixel(1, 0).0, [255, 255, 255]);
    }
}
