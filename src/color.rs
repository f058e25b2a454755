//! RGB to I420 (8-bit 4:2:0 YCbCr), BT.601 limited range, chroma sited as in MPEG-2 (at
//! the left sample of each pair, between the two rows): what H.264 encoders, players and
//! WebRTC take without a conversion of their own.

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

/// Cb and Cr (BT.601, 16..=240) of an RGB value given as sums of `n` pixels.
fn chroma(r: i32, g: i32, b: i32, n: i32) -> (u8, u8) {
    let half = 128 * n;
    let cb = (-38 * r - 74 * g + 112 * b + half).div_euclid(256 * n) + 128;
    let cr = (112 * r - 94 * g - 18 * b + half).div_euclid(256 * n) + 128;
    (cb.clamp(16, 240) as u8, cr.clamp(16, 240) as u8)
}

/// Converts `rgb` (`width`×`height`, rows of `width`×3 bytes) into `out` laid out as
/// `planes`. Each chroma sample weighs its column's pixel 1/2 and its neighbours 1/4,
/// over its two rows; edges repeat.
pub fn rgb_to_i420(rgb: &[u8], width: usize, height: usize, planes: Planes, out: &mut [u8]) {
    let px = |x: usize, y: usize| {
        let i = (y * width + x) * 3;
        (
            i32::from(rgb[i]),
            i32::from(rgb[i + 1]),
            i32::from(rgb[i + 2]),
        )
    };
    let [oy, ou, ov] = planes.offsets;
    let [sy, su, sv] = planes.strides;
    for y in 0..height {
        let row = &mut out[oy + y * sy..][..width];
        for (x, dst) in row.iter_mut().enumerate() {
            let (r, g, b) = px(x, y);
            *dst = luma(r, g, b);
        }
    }
    for cy in 0..height.div_ceil(2) {
        let rows = [2 * cy, (2 * cy + 1).min(height - 1)];
        for cx in 0..width.div_ceil(2) {
            let x = 2 * cx;
            let columns = [
                (x.saturating_sub(1), 1),
                (x, 2),
                ((x + 1).min(width - 1), 1),
            ];
            let (mut r, mut g, mut b) = (0, 0, 0);
            for y in rows {
                for (x, w) in columns {
                    let (pr, pg, pb) = px(x, y);
                    r += w * pr;
                    g += w * pg;
                    b += w * pb;
                }
            }
            let (cb, cr) = chroma(r, g, b, 8);
            out[ou + cy * su + cx] = cb;
            out[ov + cy * sv + cx] = cr;
        }
    }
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
}
