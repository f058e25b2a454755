//! Head motion: a small smooth random motion of the whole head (shift and in-plane
//! rotation) of the real talker's amplitude and speed, livelier while speaking, drawn by
//! warping the frame inside a soft head mask so the background stays where it is.

use std::f64::consts::TAU;

use super::Rng;
use crate::flow::Rect;

/// The real talker's motion, measured with `miketalk model motion --video franck.mp4
/// --frames models/franck/frames.toml` (every frame of the FG-NET clip registered onto its
/// reference frame 4620 as `model extract` registers the visemes). Over the whole clip the
/// head's position spreads 12.9 px (x) and 8.9 px (y), its rotation 4.7°, for he turns to
/// look away in the conversation; within 10-second windows (median) 6.2 px, 3.6 px and
/// 2.0°. Its speed, smoothed over 5 frames against registration noise: 11.0 px/s (x),
/// 7.0 px/s (y) and 3.3°/s on average, 45 px/s, 25 px/s and 13.9°/s at the 95th
/// percentile; 99 % of frame steps are under 3.6 px and 1.4°.
///
/// The face here moves about a pose as he does within a window, a little less (it never
/// looks away): 4.5 px, 3 px and 1.5° while speaking, two thirds of that at rest, at the
/// franck model's head height of 262 px; amounts are per head height, so any model size
/// moves alike. Standard deviations of the slow drift, in head heights and degrees:
const REST_SHIFT: [f64; 2] = [0.0115, 0.0076];
const REST_DEGREES: f64 = 1.0;
/// What speaking adds, as faster waves on top of the drift.
const SPEECH_SHIFT: [f64; 2] = [0.0128, 0.0085];
const SPEECH_DEGREES: f64 = 0.65;
/// The drift's frequencies and the speech waves', Hz. Measured by dlib's landmarks (`cargo
/// bench --bench life`) against the real talker's 2.15°/s and 0.19 IOD/s: a drift of
/// 0.05–0.35 Hz and speech waves of 1.12° gave 1.05°/s and 0.07 IOD/s at rest (0.49× and
/// 0.37×), 3.24°/s while speaking (1.51×).
const REST_HZ: (f64, f64) = (0.1, 0.6);
const SPEECH_HZ: (f64, f64) = (0.2, 0.7);
/// Sinusoids summed per axis: enough to look aperiodic over minutes.
const WAVES: usize = 4;
/// Seconds the head takes to go from rest to speaking liveliness and back.
const RAMP_S: f32 = 0.8;
/// The fastest the head may move: head heights and degrees per second, about the talker's
/// 95th percentile. The waves rarely come near; this bounds a frame's change whatever the
/// seed (at 25 fps 1.6 px and 0.48°, under the 99th percentile of his frame steps).
const MAX_SHIFT_SPEED: f32 = 0.15;
const MAX_DEGREES_SPEED: f32 = 12.0;

/// The head's displacement from the model's pose: a shift in pixels and a rotation in
/// degrees about the head's centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub dx: f32,
    pub dy: f32,
    pub degrees: f32,
}

#[derive(Debug, Clone, Copy)]
struct Wave {
    amplitude: f64,
    hz: f64,
    phase: f64,
}

/// Sinusoids of random frequency and phase in `hz`, summing to a standard deviation `std`.
fn waves(rng: &mut Rng, std: f64, hz: (f64, f64)) -> [Wave; WAVES] {
    let mut w = [Wave {
        amplitude: 0.0,
        hz: 0.0,
        phase: 0.0,
    }; WAVES];
    for wave in &mut w {
        wave.amplitude = 0.5 + 0.5 * rng.uniform();
        wave.hz = hz.0 + (hz.1 - hz.0) * rng.uniform();
        wave.phase = TAU * rng.uniform();
    }
    // A sinusoid of amplitude a has standard deviation a/√2.
    let power: f64 = w.iter().map(|x| x.amplitude * x.amplitude / 2.0).sum();
    let norm = std / power.sqrt();
    for wave in &mut w {
        wave.amplitude *= norm;
    }
    w
}

fn sum(waves: &[Wave; WAVES], t: f64) -> f64 {
    waves
        .iter()
        .map(|w| w.amplitude * (TAU * w.hz * t + w.phase).sin())
        .sum()
}

/// The head's pose frame by frame: slow waves always, faster ones faded in while speaking.
#[derive(Debug, Clone)]
pub struct HeadMotion {
    /// x, y (pixels) and rotation (degrees): at rest, and what speech adds.
    rest: [[Wave; WAVES]; 3],
    speech: [[Wave; WAVES]; 3],
    /// How much of the speech waves shows, 0 to 1, moved a bounded step a frame.
    activity: f32,
    last: Option<(u64, Pose)>,
    /// Pixels per head height.
    scale: f32,
}

impl HeadMotion {
    /// The motion of seed `seed` at `amount` (0 still, 1 the real talker's), for a head
    /// `scale` pixels high.
    pub fn new(seed: u64, amount: f32, scale: f32) -> HeadMotion {
        let mut rng = Rng::new(seed.wrapping_add(0x4845_4144));
        let a = f64::from(amount.clamp(0.0, 1.0));
        let px = f64::from(scale);
        let rest = [
            waves(&mut rng, a * REST_SHIFT[0] * px, REST_HZ),
            waves(&mut rng, a * REST_SHIFT[1] * px, REST_HZ),
            waves(&mut rng, a * REST_DEGREES, REST_HZ),
        ];
        let speech = [
            waves(&mut rng, a * SPEECH_SHIFT[0] * px, SPEECH_HZ),
            waves(&mut rng, a * SPEECH_SHIFT[1] * px, SPEECH_HZ),
            waves(&mut rng, a * SPEECH_DEGREES, SPEECH_HZ),
        ];
        HeadMotion {
            rest,
            speech,
            activity: 0.0,
            last: None,
            scale,
        }
    }

    /// The pose at frame `k` of a stream at `fps`.
    pub fn pose(&mut self, k: u64, fps: u32, speaking: bool) -> Pose {
        let fps = fps.max(1);
        // The frame's time from its index, not from a sum of frame durations.
        let t = k as f64 / f64::from(fps);
        let step = 1.0 / (RAMP_S * fps as f32);
        let target = if speaking { 1.0 } else { 0.0 };
        self.activity += (target - self.activity).clamp(-step, step);
        let ease = self.activity * self.activity * (3.0 - 2.0 * self.activity);
        let at = |axis: usize| {
            (sum(&self.rest[axis], t) + f64::from(ease) * sum(&self.speech[axis], t)) as f32
        };
        let mut pose = Pose {
            dx: at(0),
            dy: at(1),
            degrees: at(2),
        };
        // A frame after the last: its change is bounded, whatever the waves do.
        if let Some((last_k, last)) = self.last
            && k == last_k + 1
        {
            let shift = MAX_SHIFT_SPEED * self.scale / fps as f32;
            let turn = MAX_DEGREES_SPEED / fps as f32;
            pose.dx = last.dx + (pose.dx - last.dx).clamp(-shift, shift);
            pose.dy = last.dy + (pose.dy - last.dy).clamp(-shift, shift);
            pose.degrees = last.degrees + (pose.degrees - last.degrees).clamp(-turn, turn);
        }
        self.last = Some((k, pose));
        pose
    }
}

/// Below this displacement anywhere in the head (pixels) the frame is left as it is.
const STILL_PX: f32 = 0.05;

/// Moves the head inside its soft mask: each pixel is displaced by the pose's motion
/// times the mask, which is 1 over the face and falls smoothly to 0 at the ellipse
/// inscribed in the head region, so nothing outside it changes, and pixels are fetched
/// from inside the region only: no edge of the image can show.
pub struct HeadWarp {
    rect: Rect,
    width: usize,
    /// The mask over the region in 1/1024: 1024 moves with the head, 0 stays.
    mask_q: Vec<u16>,
    /// Per row of the region, the columns where the mask is not 0 (first, last + 1).
    spans: Vec<(usize, usize)>,
    centre: (f32, f32),
    /// The largest displacement allowed, pixels.
    limit: f32,
    /// The largest distance of a masked pixel from the centre.
    radius: f32,
    source: Vec<u8>,
}

impl HeadWarp {
    /// For a head in `rect` of a `width`×`height` model.
    pub fn new(rect: Rect, width: usize, height: usize) -> HeadWarp {
        debug_assert!(rect.x1 <= width && rect.y1 <= height);
        let (rw, rh) = (rect.width(), rect.height());
        let feather = 0.3 * rw.min(rh) as f32 / 2.0;
        let mask = crate::model::extract::ellipse_mask(rw, rh, feather).data;
        let mask_q: Vec<u16> = mask.iter().map(|&m| (m * 1024.0).round() as u16).collect();
        let spans = mask_q
            .chunks_exact(rw)
            .map(|row| {
                let first = row.iter().position(|&m| m > 0).unwrap_or(0);
                let last = row.iter().rposition(|&m| m > 0).map_or(first, |l| l + 1);
                (first, last)
            })
            .collect();
        HeadWarp {
            rect,
            width,
            mask_q,
            spans,
            centre: (
                (rect.x0 + rect.x1) as f32 / 2.0,
                (rect.y0 + rect.y1) as f32 / 2.0,
            ),
            limit: 0.06 * rh as f32,
            radius: (rw as f32).hypot(rh as f32) / 2.0,
            source: vec![0; width * height * 3],
        }
    }

    /// Pixels per head height, the unit of the motion's amplitude.
    pub fn scale(&self) -> f32 {
        self.rect.height() as f32
    }

    /// The head's region.
    pub fn rect(&self) -> Rect {
        self.rect
    }

    /// Warps `frame` (RGB, the model's size) to `pose`.
    pub fn apply(&mut self, pose: Pose, frame: &mut [u8]) {
        let reach = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.radius;
        if reach < STILL_PX {
            return;
        }
        // Scaled down beyond the limit (never at amounts ≤ 1): a bounded displacement
        // keeps the warp one-to-one across the mask's soft edge.
        let k = (self.limit / reach).min(1.0);
        let (dx, dy) = (pose.dx * k, pose.dy * k);
        let (sin, cos) = (pose.degrees * k).to_radians().sin_cos();
        let w = self.width;
        let r = self.rect;
        let rw = r.width();
        for y in r.y0..r.y1 {
            let row = y * w * 3;
            self.source[row + r.x0 * 3..row + r.x1 * 3]
                .copy_from_slice(&frame[row + r.x0 * 3..row + r.x1 * 3]);
        }
        let (cx, cy) = self.centre;
        // Fixed point: positions in 1/256 px, the mask in 1/1024, products in i32 (the
        // motion is under 64 px, the region under 4096). A sample and its right and lower
        // neighbours stay in the region.
        let (lo_x, lo_y) = ((r.x0 as i32) << 8, (r.y0 as i32) << 8);
        let (hi_x, hi_y) = (((r.x1 as i32 - 1) << 8) - 1, ((r.y1 as i32 - 1) << 8) - 1);
        let stride = w * 3;
        let c1 = cos - 1.0;
        // Per pixel along a row, in 1/65536 px.
        let (c1q, sinq) = ((c1 * 65536.0) as i32, (sin * 65536.0) as i32);
        let (source, mask_q) = (&self.source, &self.mask_q);
        // Each row is written from the copy alone. On one core: a frame's stages run
        // side by side in the pipeline (drawing, conversion, encoding), which keeps both
        // cores busier than sharing out each warp's rows and waiting for them.
        frame[r.y0 * stride..r.y1 * stride]
            .chunks_mut(stride)
            .zip(self.spans.iter())
            .enumerate()
            .for_each(|(j, (out, &(first, last)))| {
                let y = r.y0 + j;
                let mask = &mask_q[j * rw + first..j * rw + last];
                let py = y as f32 - cy;
                let x_first = r.x0 + first;
                let px = x_first as f32 - cx;
                // The motion of a point, less the point (rotation about the centre, then
                // the shift), is affine along the row: started at the span's first pixel
                // in 1/65536 px and stepped. Each pixel is fetched from there backwards.
                let mut ux = ((dx - sin * py + c1 * px) * 65536.0) as i32;
                let mut uy = ((dy + c1 * py + sin * px) * 65536.0) as i32;
                let y8 = (y as i32) << 8;
                for (i, &m) in mask.iter().enumerate() {
                    let x = x_first + i;
                    let m = i32::from(m);
                    let sx = (((x as i32) << 8) - ((m * (ux >> 8)) >> 10)).clamp(lo_x, hi_x);
                    let sy = (y8 - ((m * (uy >> 8)) >> 10)).clamp(lo_y, hi_y);
                    ux += c1q;
                    uy += sinq;
                    let (ix, iy) = ((sx >> 8) as usize, (sy >> 8) as usize);
                    let (ax, ay) = ((sx & 255) as u32, (sy & 255) as u32);
                    let top = iy * stride + ix * 3;
                    let (t, b) = (
                        &source[top..top + 6],
                        &source[top + stride..top + stride + 6],
                    );
                    let o = &mut out[x * 3..x * 3 + 3];
                    for c in 0..3 {
                        let t = u32::from(t[c]) * (256 - ax) + u32::from(t[c + 3]) * ax;
                        let b = u32::from(b[c]) * (256 - ax) + u32::from(b[c + 3]) * ax;
                        o[c] = ((t * (256 - ay) + b * ay + (1 << 15)) >> 16) as u8;
                    }
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pose_is_smooth_bounded_and_the_same_for_a_seed() {
        let fps = 25;
        let mut a = HeadMotion::new(5, 1.0, 200.0);
        let mut b = HeadMotion::new(5, 1.0, 200.0);
        let poses: Vec<Pose> = (0..25 * 120)
            .map(|k| a.pose(k, fps, (k / 200) % 2 == 0))
            .collect();
        for (k, p) in poses.iter().enumerate() {
            assert_eq!(*p, b.pose(k as u64, fps, (k / 200) % 2 == 0));
            assert!(
                p.dx.abs() < 20.0 && p.dy.abs() < 20.0 && p.degrees.abs() < 6.0,
                "{p:?}"
            );
        }
        for w in poses.windows(2) {
            assert!((w[1].dx - w[0].dx).abs() <= MAX_SHIFT_SPEED * 200.0 / 25.0 + 1e-4);
            assert!((w[1].degrees - w[0].degrees).abs() <= MAX_DEGREES_SPEED / 25.0 + 1e-4);
        }
        assert!(poses.iter().any(|p| p.dx.abs() > 0.5));
        let other: Vec<Pose> = {
            let mut c = HeadMotion::new(6, 1.0, 200.0);
            (0..100).map(|k| c.pose(k, fps, false)).collect()
        };
        assert_ne!(other, poses[..100]);
    }
}
