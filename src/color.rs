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

/// Cb and Cr (BT.601, 16..=240) of an RGB value given as weighted sums of pixels whose
/// weights add up to 8 (the shift by 11 is a floor division by 256 × 8).
#[inline]
fn chroma(r: i32, g: i32, b: i32) -> (u8, u8) {
    let cb = ((-38 * r - 74 * g + 112 * b + 1024) >> 11) + 128;
    let cr = ((112 * r - 94 * g - 18 * b + 1024) >> 11) + 128;
    (cb.clamp(16, 240) as u8, cr.clamp(16, 240) as u8)
}

/// Converts `rgb` (`width`×`height`, rows of `width`×3 bytes) into `out` laid out as
/// `planes`. Each chroma sample weighs its column's pixel 1/2 and its neighbours 1/4,
/// over its two rows; edges repeat.
pub fn rgb_to_i420(rgb: &[u8], width: usize, height: usize, planes: Planes, out: &mut [u8]) {
    let [oy, ou, ov] = planes.offsets;
    let [sy, su, sv] = planes.strides;
    let stride = width * 3;
    for (y, src) in rgb.chunks_exact(stride).take(height).enumerate() {
        let row = &mut out[oy + y * sy..][..width];
        for (dst, px) in row.iter_mut().zip(src.chunks_exact(3)) {
            *dst = luma(i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
        }
    }
    let (cw, ch) = (width.div_ceil(2), height.div_ceil(2));
    // One chroma row at a time: the two source rows summed, then the 1-2-1 taps.
    let mut sum = vec![0i32; stride];
    for cy in 0..ch {
        let (r0, r1) = (2 * cy, (2 * cy + 1).min(height - 1));
        let (a, b) = (&rgb[r0 * stride..][..stride], &rgb[r1 * stride..][..stride]);
        for ((s, &p), &q) in sum.iter_mut().zip(a).zip(b) {
            *s = i32::from(p) + i32::from(q);
        }
        for cx in 0..cw {
            let x = 2 * cx;
            let (l, r) = (x.saturating_sub(1), (x + 1).min(width - 1));
            let tap = |c: usize| sum[l * 3 + c] + 2 * sum[x * 3 + c] + sum[r * 3 + c];
            let (cb, cr) = chroma(tap(0), tap(1), tap(2));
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
