//! RGB to I420 (8-bit 4:2:0 YCbCr), BT.601 limited range, chroma sited as in MPEG-2 (at
//! the left sample of each pair, between the two rows): what H.264 encoders, players and
//! WebRTC take without a conversion of their own.

use crate::flow::Rect;
use crate::frame::Picture;
use crate::life::warp::{HeadPose, PlaneAt, SLACK, Warper};

/// The layout of one I420 picture: its three planes' offsets and strides in bytes.
#[derive(Debug, Clone, Copy)]
pub struct Planes {
    pub offsets: [usize; 3],
    pub strides: [usize; 3],
}

/// Luma of one RGB pixel (BT.601, 16..=235).
fn luma(r: i32, g: i32, b: i32) -> u8 {
    (((66 * r + 129 * g + 25 * b + 128) >> 8) + 16) as u8
}

/// Cb and Cr (BT.601, 16..=240) of an RGB value given as weighted sums of pixels whose
/// weights add up to 8 (the shift by 11 is a floor division by 256 × 8).
#[inline]
fn chroma(r: i32, g: i32, b: i32) -> (u8, u8) {
    let cb = ((-38 * r - 74 * g + 112 * b + 1024) >> 11) + 128;
    let cr = ((112 * r - 94 * g - 18 * b + 1024) >> 11) + 128;
    (cb.clamp(16, 240) as u8, cr.clamp(16, 240) as u8)
}

/// Converts `rgb` (`width`×`height`, rows of `width`×3 bytes) into `out` laid out as
/// `planes` (Y, then U, then V). Each chroma sample weighs its column's pixel 1/2 and its
/// neighbours 1/4, over its two rows; edges repeat.
pub fn rgb_to_i420(rgb: &[u8], width: usize, height: usize, planes: Planes, out: &mut [u8]) {
    let all = Rect {
        x0: 0,
        y0: 0,
        x1: width,
        y1: height,
    };
    convert_rect(rgb, width, height, all, planes, out);
}

/// Converts a stream of RGB frames into I420 pictures, each computed only where its
/// frame differs from the one before: a talking face changes in the head, most of all in
/// the mouth, and the background stays, so most of the picture is the last one's. A
/// frame's head pose is drawn on the converted planes (see [`crate::life::warp`]).
#[derive(Default)]
pub struct I420Stream {
    /// The last frame, and its picture before its head is drawn, laid out as the last
    /// `planes` (with the warp's slack after it).
    rgb: Picture,
    picture: Vec<u8>,
    layout: Option<(usize, usize, [usize; 3], [usize; 3])>,
    head: Warper,
}

impl I420Stream {
    pub fn new() -> I420Stream {
        I420Stream::default()
    }

    /// The I420 picture of `rgb` with its head at `head` into `out`: [`rgb_to_i420`]'s,
    /// its planes warped.
    pub fn convert(
        &mut self,
        rgb: Picture,
        head: Option<&HeadPose>,
        width: usize,
        height: usize,
        planes: Planes,
        out: &mut [u8],
    ) {
        let layout = Some((width, height, planes.offsets, planes.strides));
        let n = out.len();
        let changed = if self.layout != layout
            || self.rgb.len() != rgb.len()
            || self.picture.len() != n + SLACK
        {
            self.picture.clear();
            self.picture.resize(n + SLACK, 0);
            rgb_to_i420(&rgb, width, height, planes, &mut self.picture[..n]);
            self.layout = layout;
            self.head.reset();
            None
        } else {
            let changed = changed(&self.rgb, &rgb, width);
            if let Some(rect) = changed {
                convert_rect(&rgb, width, height, rect, planes, &mut self.picture[..n]);
            }
            changed
        };
        self.rgb = rgb;
        match head {
            Some(head) => {
                let at = |i: usize, half| PlaneAt {
                    offset: planes.offsets[i],
                    stride: planes.strides[i],
                    half,
                };
                let planes = [at(0, false), at(1, true), at(2, true)];
                self.head.planes(head, &self.picture, &planes, changed, out);
            }
            None => {
                out.copy_from_slice(&self.picture[..n]);
                self.head.reset();
            }
        }
    }
}

/// The smallest rectangle outside which RGB frames `a` and `b` (rows of `width` pixels)
/// are the same; None if they are the same everywhere.
pub fn changed(a: &[u8], b: &[u8], width: usize) -> Option<Rect> {
    let stride = width * 3;
    let mut rect: Option<Rect> = None;
    for (y, (p, q)) in a
        .chunks_exact(stride)
        .zip(b.chunks_exact(stride))
        .enumerate()
    {
        if p == q {
            continue;
        }
        let first = p.iter().zip(q).position(|(p, q)| p != q).unwrap_or(0) / 3;
        let last = p.iter().zip(q).rposition(|(p, q)| p != q).unwrap_or(0) / 3;
        let r = rect.get_or_insert(Rect {
            x0: first,
            y0: y,
            x1: last + 1,
            y1: y + 1,
        });
        r.x0 = r.x0.min(first);
        r.x1 = r.x1.max(last + 1);
        r.y1 = y + 1;
    }
    rect
}

/// [`rgb_to_i420`] of the pixels in `rect` and of every chroma sample that any of them
/// feeds (a sample reads its two rows and a column either side); the rest of `out` is
/// left as it is.
fn convert_rect(
    rgb: &[u8],
    width: usize,
    height: usize,
    rect: Rect,
    planes: Planes,
    out: &mut [u8],
) {
    let [oy, ou, ov] = planes.offsets;
    let [sy, su, sv] = planes.strides;
    debug_assert!(oy <= ou && ou <= ov, "planes in the order Y, U, V");
    debug_assert!(rect.x1 <= width && rect.y1 <= height && !rect.is_empty());
    let stride = width * 3;
    let (rest, v_plane) = out.split_at_mut(ov);
    let (rest, u_plane) = rest.split_at_mut(ou);
    let y_plane = &mut rest[oy..];
    let rows = &rgb[..stride * height];
    let (x0, x1) = (rect.x0, rect.x1);
    y_plane
        .chunks_mut(sy)
        .zip(rows.chunks_exact(stride))
        .skip(rect.y0)
        .take(rect.height())
        .for_each(|(dst, src)| {
            for (d, px) in dst[x0..x1]
                .iter_mut()
                .zip(src[x0 * 3..x1 * 3].chunks_exact(3))
            {
                *d = luma(i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
            }
        });
    let (cw, ch) = (width.div_ceil(2), height.div_ceil(2));
    // Sample cx reads columns 2cx − 1 to 2cx + 1, rows 2cy and 2cy + 1.
    let (cx0, cx1) = (x0 / 2, (x1 / 2 + 1).min(cw));
    let (cy0, cy1) = (rect.y0 / 2, rect.y1.div_ceil(2).min(ch));
    u_plane
        .chunks_mut(su)
        .zip(v_plane.chunks_mut(sv))
        .take(cy1)
        .enumerate()
        .skip(cy0)
        .for_each(|(cy, (u, v))| {
            let (r0, r1) = (2 * cy, (2 * cy + 1).min(height - 1));
            let (a, b) = (
                &rows[r0 * stride..][..stride],
                &rows[r1 * stride..][..stride],
            );
            // The two rows' sum at pixel x, channel c.
            let at = |x: usize, c: usize| i32::from(a[x * 3 + c]) + i32::from(b[x * 3 + c]);
            let sample = |cx: usize| {
                let x = 2 * cx;
                let (l, r) = (x.saturating_sub(1), (x + 1).min(width - 1));
                let tap = |c: usize| at(l, c) + 2 * at(x, c) + at(r, c);
                chroma(tap(0), tap(1), tap(2))
            };
            let (u, v) = (&mut u[..cw], &mut v[..cw]);
            // Inside the row (every sample but the first and, for an odd width, the
            // last) a sample's three pixels are nine bytes of each row, so the taps need
            // no bounds checks.
            let inner = width / 2;
            for cx in cx0.max(1)..cx1.min(inner) {
                let x = 2 * cx;
                let (p, q) = (&a[x * 3 - 3..x * 3 + 6], &b[x * 3 - 3..x * 3 + 6]);
                let tap = |c: usize| {
                    let pair = |k: usize| i32::from(p[k]) + i32::from(q[k]);
                    pair(c) + 2 * pair(c + 3) + pair(c + 6)
                };
                (u[cx], v[cx]) = chroma(tap(0), tap(1), tap(2));
            }
            if cx0 == 0 {
                (u[0], v[0]) = sample(0);
            }
            for cx in inner.max(1).max(cx0)..cx1 {
                (u[cx], v[cx]) = sample(cx);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn convert(rgb: &[u8], w: usize, h: usize) -> Vec<u8> {
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let planes = Planes {
            offsets: [0, w * h, w * h + cw * ch],
            strides: [w, cw, cw],
        };
        let mut out = vec![0; w * h + 2 * cw * ch];
        rgb_to_i420(rgb, w, h, planes, &mut out);
        out
    }

    /// The conversion written plainly, pixel by pixel, with every edge clamped.
    fn reference(rgb: &[u8], w: usize, h: usize) -> Vec<u8> {
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let px = |x: usize, y: usize, c: usize| i32::from(rgb[(y * w + x) * 3 + c]);
        let mut out = vec![0; w * h + 2 * cw * ch];
        for y in 0..h {
            for x in 0..w {
                out[y * w + x] = luma(px(x, y, 0), px(x, y, 1), px(x, y, 2));
            }
        }
        for cy in 0..ch {
            for cx in 0..cw {
                let (x, rows) = (2 * cx, [2 * cy, (2 * cy + 1).min(h - 1)]);
                let cols = [(x.saturating_sub(1), 1), (x, 2), ((x + 1).min(w - 1), 1)];
                let tap = |c: usize| -> i32 {
                    rows.iter()
                        .flat_map(|&y| cols.iter().map(move |&(x, k)| k * px(x, y, c)))
                        .sum()
                };
                let (cb, cr) = chroma(tap(0), tap(1), tap(2));
                out[w * h + cy * cw + cx] = cb;
                out[w * h + cw * ch + cy * cw + cx] = cr;
            }
        }
        out
    }

    #[test]
    fn matches_the_plain_conversion_at_even_and_odd_sizes() {
        for (w, h) in [(1, 1), (2, 2), (3, 5), (8, 6), (17, 9), (360, 288)] {
            let rgb: Vec<u8> = (0..w * h * 3)
                .map(|i| ((i * 2654435761usize) >> 7) as u8)
                .collect();
            assert_eq!(convert(&rgb, w, h), reference(&rgb, w, h), "{w}×{h}");
        }
    }

    #[test]
    fn white_black_and_grey_are_at_the_ends_of_the_limited_range() {
        for (value, y) in [(255u8, 235u8), (0, 16), (128, 126)] {
            let out = convert(&[value; 4 * 2 * 3], 4, 2);
            assert!(out[..8].iter().all(|&v| v == y), "{value}: {:?}", &out[..8]);
            assert!(
                out[8..].iter().all(|&v| v == 128),
                "{value}: {:?}",
                &out[8..]
            );
        }
    }

    #[test]
    fn primaries_take_their_bt601_values() {
        // BT.601 limited range, 8-bit integer arithmetic as in Rec. 601 tables.
        for (rgb, yuv) in [
            ([255u8, 0, 0], [82u8, 90, 240]),
            ([0, 255, 0], [144, 54, 34]),
            ([0, 0, 255], [41, 240, 110]),
        ] {
            let image: Vec<u8> = rgb.iter().copied().cycle().take(2 * 2 * 3).collect();
            let out = convert(&image, 2, 2);
            for (got, want) in [out[0], out[4], out[5]].iter().zip(yuv) {
                assert!(got.abs_diff(want) <= 1, "{rgb:?}: {:?} vs {yuv:?}", out);
            }
        }
    }

    #[test]
    fn odd_sizes_cover_the_last_column_and_row() {
        let out = convert(&[255; 3 * 3 * 3], 3, 3);
        assert_eq!(out.len(), 9 + 2 * 4);
        assert!(out[..9].iter().all(|&v| v == 235));
        assert!(out[9..].iter().all(|&v| v == 128));
    }

    #[test]
    fn a_stream_converts_what_changed_and_gets_every_picture_right() {
        // Frames that change in a patch, in none, in one pixel at a corner, in a row
        // and everywhere, at an odd size: each picture must be the whole conversion's.
        let (w, h) = (17usize, 11usize);
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let planes = Planes {
            offsets: [0, w * h, w * h + cw * ch],
            strides: [w, cw, cw],
        };
        let mut frame: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let mut stream = I420Stream::new();
        type Edit<'a> = &'a dyn Fn(&mut Vec<u8>);
        let edits: [Edit; 6] = [
            &|_| {},
            &|f| {
                for y in 3..7 {
                    for x in 5..10 {
                        f[(y * w + x) * 3 + 1] ^= 0x55;
                    }
                }
            },
            &|_| {},
            &|f| f[(w * h - 1) * 3] ^= 0xff,
            &|f| f[0] ^= 0x0f,
            &|f| {
                for (i, v) in f.iter_mut().enumerate() {
                    *v = v.wrapping_add((i % 5) as u8);
                }
            },
        ];
        for (k, edit) in edits.iter().enumerate() {
            edit(&mut frame);
            let mut out = vec![0; w * h + 2 * cw * ch];
            stream.convert(frame.clone().into(), None, w, h, planes, &mut out);
            assert_eq!(out, reference(&frame, w, h), "frame {k}");
        }
        assert_eq!(changed(&frame, &frame, w), None);
    }

    /// franck's head in his 360×288 frame, moved.
    fn franck_head(dx: f32) -> HeadPose {
        let head = Rect {
            x0: 95,
            y0: 20,
            x1: 290,
            y1: 282,
        };
        HeadPose {
            warp: std::sync::Arc::new(crate::life::warp::HeadWarp::new(head, 360, 288)),
            pose: crate::life::head::Pose {
                dx,
                dy: -4.0,
                degrees: 1.5,
            },
        }
    }

    fn i420_planes(w: usize, h: usize) -> (Planes, usize) {
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let planes = Planes {
            offsets: [0, w * h, w * h + cw * ch],
            strides: [w, cw, cw],
        };
        (planes, w * h + 2 * cw * ch)
    }

    #[test]
    fn a_head_drawn_on_the_planes_is_the_conversion_of_the_head_drawn_in_rgb() {
        let (w, h) = (360, 288);
        let (planes, n) = i420_planes(w, h);
        // A smooth picture, as faces are at the scale of a pixel.
        let frame: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [
                    (0.5 * x + 0.2 * y) as u8,
                    (120.0 + 60.0 * (x / 17.0).sin() * (y / 23.0).cos()) as u8,
                    (0.7 * y) as u8,
                ]
            })
            .collect();
        let head = franck_head(12.0);
        let mut out = vec![0; n];
        I420Stream::new().convert(frame.clone().into(), Some(&head), w, h, planes, &mut out);
        let mut moved = frame.clone();
        Warper::new().rgb(&head, &mut moved);
        let want = reference(&moved, w, h);
        let luma = out[..w * h]
            .iter()
            .zip(&want[..w * h])
            .map(|(a, b)| a.abs_diff(*b));
        assert!(luma.max() <= Some(2), "luma off by more than rounding");
        let chroma: Vec<u8> = out[w * h..]
            .iter()
            .zip(&want[w * h..])
            .map(|(a, b)| a.abs_diff(*b))
            .collect();
        let mean = chroma.iter().map(|&d| f64::from(d)).sum::<f64>() / chroma.len() as f64;
        assert!(
            chroma.iter().max() <= Some(&4) && mean < 0.5,
            "chroma off by {mean:.2} on average, {:?} at most",
            chroma.iter().max()
        );
        // And the head did move.
        assert!(out != reference(&frame, w, h));
    }

    #[test]
    fn a_held_head_redraws_what_changed_and_gets_every_picture_right() {
        // Noise frames under one head pose, held: their mouth changes, then nothing, then
        // a pixel by the head's edge; then another pose: each picture must be a fresh
        // stream's.
        let (w, h) = (360, 288);
        let (planes, n) = i420_planes(w, h);
        let mut rng = crate::life::Rng::new(5);
        let mut frame: Vec<u8> = (0..w * h * 3)
            .map(|_| (rng.uniform() * 256.0) as u8)
            .collect();
        let held = franck_head(7.0);
        let other = franck_head(7.5);
        let mut stream = I420Stream::new();
        type Edit<'a> = &'a dyn Fn(&mut Vec<u8>);
        let edits: [(Edit, &HeadPose); 6] = [
            (&|_| {}, &held),
            (&|_| {}, &held),
            (
                &|f| {
                    for y in 200..230 {
                        for x in 175..225 {
                            f[(y * w + x) * 3 + 1] ^= 0x55;
                        }
                    }
                },
                &held,
            ),
            (&|_| {}, &held),
            (&|f| f[(150 * w + 100) * 3 + 2] ^= 0xff, &held),
            (&|f| f[(100 * w + 180) * 3] ^= 0x0f, &other),
        ];
        for (k, (edit, head)) in edits.iter().enumerate() {
            edit(&mut frame);
            let mut out = vec![0; n];
            stream.convert(frame.clone().into(), Some(head), w, h, planes, &mut out);
            let mut fresh = vec![0; n];
            I420Stream::new().convert(frame.clone().into(), Some(head), w, h, planes, &mut fresh);
            let diff = out.iter().zip(&fresh).position(|(a, b)| a != b);
            assert!(diff.is_none(), "frame {k}: byte {diff:?} differs");
        }
        // The mouth and the pixel were drawn again only where they reach.
        assert_eq!(stream.head.partial, 2);
    }
}
