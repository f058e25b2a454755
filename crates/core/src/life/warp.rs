//! Drawing a head pose: the mask the face moves rigidly inside, and the warp of a
//! picture's planes through it. The pose is drawn where the picture is converted, on its
//! planes (I420: a full-resolution luma plane and two half-resolution chroma planes, 1.5
//! bytes a pixel), so the moved head is neither drawn in RGB (3 bytes a pixel) nor
//! converted again: only what the mouth and the eyes changed is converted, before the
//! warp.

use std::sync::Arc;

use super::head::{LIMIT, Pose};
use crate::flow::Rect;

/// The face, which moves rigidly: the ellipse across the head region's central FACE_W, from
/// FACE_TOP to FACE_BOTTOM of its height (for franck: the ears and the hair at their height,
/// the hairline to just below the chin, the mouth well inside).
const FACE_W: f32 = 0.84;
const FACE_TOP: f32 = 0.14;
const FACE_BOTTOM: f32 = 0.93;
/// Outside the face the mask falls smoothly to 0 at OUTER times the face ellipse (in the
/// background, the hair's edge and the neck), and linearly to 0 at the image's edges from
/// the face's extent, so no edge pixel moves and fetches stay in the image.
const OUTER: f32 = 1.8;
/// The largest the mask's slope along the displacement may get (its product with the
/// displacement): under 1 the warp is one-to-one; the motion is scaled down to keep it.
const FOLD: f32 = 0.7;
/// The mask's slopes are checked at every STEP-th pixel of its falloff, each way.
const STEP: usize = 2;

/// Below this displacement anywhere in the head (pixels) the frame is left as it is.
const STILL_PX: f32 = 0.05;

/// Bytes a warp may read past a plane's last pixel (texels are fetched four at a time):
/// a source handed to [`Warper::planes`] holds this many more after its last plane.
pub const SLACK: usize = 4;

/// Moves the head by a similarity transform (a rotation about the head region's centre and
/// a shift) drawn through a mask: 1 over the face ellipse, which moves rigidly, mouth and
/// chin included, falling smoothly outside it into the background and the neck, which
/// stretch a little. Each pixel is displaced by the motion times the mask; the motion is
/// scaled down when the mask's slope times the displacement would exceed [`FOLD`], so the
/// warp stays one-to-one, and the image's edges never move. What it holds is fixed for a
/// model: the consumers of frames share it, each with a [`Warper`] of its own.
pub struct HeadWarp {
    rect: Rect,
    width: usize,
    height: usize,
    /// The mask on a plane of the image's size (luma; each of R, G and B) and on one of
    /// half its width and height (chroma).
    full: Grid,
    half: Grid,
    /// The largest displacement allowed, pixels.
    limit: f32,
    /// The farthest a point of the face is from the centre, pixels.
    radius: f32,
    /// Samples of the falloff: the mask's slope along a pose's displacement there as a
    /// linear function of the pose (shift x, shift y, cosine − 1, sine), in blocks of
    /// eight samples (the last padded with zeros).
    slopes: Vec<[[f32; 8]; 4]>,
    /// The farthest corner of the moving area from the centre, pixels.
    far: f32,
    /// Whether to draw eight pixels at a time with AVX2.
    avx2: bool,
}

/// The mask sampled on one plane: at each sample's site in the image (a chroma sample
/// sits at the left pixel of its pair, between its two rows).
struct Grid {
    width: usize,
    height: usize,
    /// Image pixels per sample: 1, or 2 for chroma.
    step: usize,
    /// The head's centre in samples.
    centre: (f32, f32),
    /// The mask's bounding box: where it is not 0.
    area: Rect,
    /// The mask over `area` in 1/1024: 1024 moves with the head, 0 stays.
    mask_q: Vec<u16>,
    /// Per row of `area`, the columns where the mask is not 0 (first, last + 1).
    spans: Vec<(usize, usize)>,
}

/// A frame's head: the pose to draw it at, and the warp that draws it.
#[derive(Clone)]
pub struct HeadPose {
    pub warp: Arc<HeadWarp>,
    pub pose: Pose,
}

/// The mask of a `width`×`height` image at point (x, y): 1 inside the ellipse of centre
/// (cx, cy) and semi-axes (a, b).
fn mask_at(
    x: f32,
    y: f32,
    (cx, cy, a, b): (f32, f32, f32, f32),
    width: usize,
    height: usize,
) -> f32 {
    let r = ((x - cx) / a).hypot((y - cy) / b);
    let radial = if r <= 1.0 {
        1.0
    } else if r >= OUTER {
        0.0
    } else {
        let t = (OUTER - r) / (OUTER - 1.0);
        t * t * (3.0 - 2.0 * t)
    };
    // Linear from an edge (0) to the face's extent (1).
    let ramp = |d: f32, to: f32| (d / to.max(1.0)).clamp(0.0, 1.0);
    let (w, h) = ((width - 1) as f32, (height - 1) as f32);
    radial * ramp(x, cx - a) * ramp(w - x, w - cx - a) * ramp(y, cy - b) * ramp(h - y, h - cy - b)
}

/// The ellipse the face moves rigidly inside, for a head in `rect`: centre x and y, half
/// width and half height, from the hairline to below the chin.
fn face_ellipse(rect: Rect) -> (f32, f32, f32, f32) {
    let (rw, rh) = (rect.width() as f32, rect.height() as f32);
    let (top, bottom) = (
        rect.y0 as f32 + FACE_TOP * rh,
        rect.y0 as f32 + FACE_BOTTOM * rh,
    );
    (
        (rect.x0 + rect.x1) as f32 / 2.0,
        (top + bottom) / 2.0,
        FACE_W * rw / 2.0,
        (bottom - top) / 2.0,
    )
}

impl Grid {
    /// The mask `full` (of a `width`×`height` image, the head's centre at `centre`) on a
    /// plane of one sample per `step` pixels each way.
    fn new(full: &[f32], width: usize, height: usize, step: usize, centre: (f32, f32)) -> Grid {
        let face_at = |x: usize, y: usize| -> f32 {
            if step == 1 {
                return full[y * width + x];
            }
            // Between rows 2y and 2y + 1, at column 2x.
            let (x, y) = (x * step, y * step);
            let y1 = (y + 1).min(height - 1);
            (full[y * width + x] + full[y1 * width + x]) / 2.0
        };
        let (pw, ph) = (width.div_ceil(step), height.div_ceil(step));
        let mask: Vec<f32> = (0..pw * ph).map(|i| face_at(i % pw, i / pw)).collect();
        let rows: Vec<usize> = (0..ph)
            .filter(|&y| mask[y * pw..(y + 1) * pw].iter().any(|&m| m > 0.0))
            .collect();
        let cols: Vec<usize> = (0..pw)
            .filter(|&x| (0..ph).any(|y| mask[y * pw + x] > 0.0))
            .collect();
        let area = match (rows.first(), rows.last(), cols.first(), cols.last()) {
            (Some(&y0), Some(&y1), Some(&x0), Some(&x1)) => Rect {
                x0,
                y0,
                x1: x1 + 1,
                y1: y1 + 1,
            },
            _ => Rect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            },
        };
        let mask_q: Vec<u16> = (area.y0..area.y1)
            .flat_map(|y| mask[y * pw + area.x0..y * pw + area.x1].to_vec())
            .map(|m| (m * 1024.0).round() as u16)
            .collect();
        let spans = mask_q
            .chunks_exact(area.width().max(1))
            .map(|row| {
                let first = row.iter().position(|&m| m > 0).unwrap_or(0);
                let last = row.iter().rposition(|&m| m > 0).map_or(first, |l| l + 1);
                (first, last)
            })
            .collect();
        let s = step as f32;
        Grid {
            width: pw,
            height: ph,
            step,
            // A sample (x, y) sits at image point (s x, s y + (s − 1) / 2).
            centre: (centre.0 / s, (centre.1 - (s - 1.0) / 2.0) / s),
            area,
            mask_q,
            spans,
        }
    }
}

impl HeadWarp {
    /// For a head in `rect` of a `width`×`height` model.
    pub fn new(rect: Rect, width: usize, height: usize) -> HeadWarp {
        debug_assert!(rect.x1 <= width && rect.y1 <= height);
        let centre = (
            (rect.x0 + rect.x1) as f32 / 2.0,
            (rect.y0 + rect.y1) as f32 / 2.0,
        );
        let face = face_ellipse(rect);
        let full: Vec<f32> = (0..width * height)
            .map(|i| mask_at((i % width) as f32, (i / width) as f32, face, width, height))
            .collect();
        // The gradient by central differences, where the mask falls.
        let mut slopes = Vec::new();
        for y in (1..height - 1).step_by(STEP) {
            for x in (1..width - 1).step_by(STEP) {
                let m = full[y * width + x];
                let gx = (full[y * width + x + 1] - full[y * width + x - 1]) / 2.0;
                let gy = (full[(y + 1) * width + x] - full[(y - 1) * width + x]) / 2.0;
                if m < 1.0 && (gx != 0.0 || gy != 0.0) {
                    // gx (dx + c1 px - sin py) + gy (dy + c1 py + sin px)
                    let (px, py) = (x as f32 - centre.0, y as f32 - centre.1);
                    slopes.push([gx, gy, gx * px + gy * py, gy * px - gx * py]);
                }
            }
        }
        let luma = Grid::new(&full, width, height, 1, centre);
        let area = luma.area;
        HeadWarp {
            rect,
            width,
            height,
            half: Grid::new(&full, width, height, 2, centre),
            full: luma,
            limit: LIMIT * rect.height() as f32,
            // The face ellipse's farthest point from the centre, about.
            radius: (face.1 - centre.1).abs() + face.2.max(face.3),
            slopes: slopes
                .chunks(8)
                .map(|block| {
                    let mut b = [[0.0; 8]; 4];
                    for (i, slope) in block.iter().enumerate() {
                        for (c, &v) in slope.iter().enumerate() {
                            b[c][i] = v;
                        }
                    }
                    b
                })
                .collect(),
            far: [
                (area.x0, area.y0),
                (area.x1, area.y0),
                (area.x0, area.y1),
                (area.x1, area.y1),
            ]
            .iter()
            .map(|&(x, y)| (x as f32 - centre.0).hypot(y as f32 - centre.1))
            .fold(0.0, f32::max),
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            avx2: false,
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

    /// Whether pixel (x, y) can move: the mask is not 0 there.
    pub fn moves(&self, x: usize, y: usize) -> bool {
        let g = &self.full;
        let a = g.area;
        x >= a.x0
            && x < a.x1
            && y >= a.y0
            && y < a.y1
            && g.mask_q[(y - a.y0) * a.width() + x - a.x0] > 0
    }

    /// The mask on plane `p`.
    fn grid(&self, p: &PlaneAt) -> &Grid {
        if p.half { &self.half } else { &self.full }
    }

    /// Whether `pose` moves any pixel enough to be drawn.
    pub fn moved(&self, pose: Pose) -> bool {
        pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.radius >= STILL_PX
    }

    /// The largest slope of the mask along the displacement of `pose` (shift and rotation
    /// as sine and cosine − 1): the warp is one-to-one while it is under 1.
    fn fold(&self, dx: f32, dy: f32, sin: f32, c1: f32) -> f32 {
        // Eight lanes, which the compiler keeps in vector registers.
        let mut top = [0.0f32; 8];
        for [a, b, c, d] in &self.slopes {
            for i in 0..8 {
                top[i] = top[i].max(a[i] * dx + b[i] * dy + c[i] * c1 + d[i] * sin);
            }
        }
        top.into_iter().fold(0.0, f32::max)
    }

    /// The pose drawn: `pose` scaled down (rarely) to the limit and to keep the warp
    /// one-to-one.
    pub fn bounded(&self, pose: Pose) -> Pose {
        let reach = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * self.radius;
        let mut k = (self.limit / reach.max(f32::MIN_POSITIVE)).min(1.0);
        // The fold is about linear in the pose: scaled once, then checked again.
        for _ in 0..3 {
            let (sin, cos) = (pose.degrees * k).to_radians().sin_cos();
            let f = self.fold(pose.dx * k, pose.dy * k, sin, cos - 1.0);
            if f <= FOLD {
                break;
            }
            k *= FOLD / f * 0.99;
        }
        Pose {
            dx: pose.dx * k,
            dy: pose.dy * k,
            degrees: pose.degrees * k,
        }
    }

    /// [`HeadWarp::draw`] of the plane at `p` of `source` into the same plane of `out`
    /// (both laid out alike).
    fn draw_plane(
        &self,
        grid: &Grid,
        pose: Pose,
        p: &PlaneAt,
        source: &[u8],
        out: &mut [u8],
        clip: Rect,
    ) {
        let at = p.offset;
        self.draw(
            grid,
            pose,
            &source[at..],
            p.stride,
            &mut out[at..],
            p.stride,
            clip,
        );
    }

    /// Draws the moving samples of one plane (`out`, rows `out_stride` bytes apart)
    /// inside `clip` (in samples), fetched from `source` (rows `stride` apart, holding
    /// [`SLACK`] bytes more after its last sample) warped to `pose`; the rest of `out` is
    /// left as it is.
    #[allow(clippy::too_many_arguments)]
    fn draw(
        &self,
        grid: &Grid,
        pose: Pose,
        source: &[u8],
        stride: usize,
        out: &mut [u8],
        out_stride: usize,
        clip: Rect,
    ) {
        let s = grid.step as f32;
        let (dx, dy) = (pose.dx / s, pose.dy / s);
        let (sin, cos) = pose.degrees.to_radians().sin_cos();
        let r = grid.area;
        let rw = r.width();
        let (cx, cy) = grid.centre;
        // Fixed point: positions in 1/256 px, the mask in 1/1024, products in i32 (the
        // motion is under 64 px, the image under 4096). A sample and its right and lower
        // neighbours stay in the plane.
        let (hi_x, hi_y) = (
            ((grid.width as i32 - 1) << 8) - 1,
            ((grid.height as i32 - 1) << 8) - 1,
        );
        let c1 = cos - 1.0;
        // Per sample along a row, in 1/65536 px.
        let (c1q, sinq) = ((c1 * 65536.0) as i32, (sin * 65536.0) as i32);
        let (y0, y1) = (r.y0.max(clip.y0), r.y1.min(clip.y1));
        if y0 >= y1 {
            return;
        }
        // Each row is written from the source alone. On one core: a frame's stages run
        // side by side in the pipeline (drawing, conversion, encoding), which keeps both
        // cores busier than sharing out each warp's rows and waiting for them.
        for y in y0..y1 {
            let (first, last) = grid.spans[y - r.y0];
            let py = y as f32 - cy;
            let px = (r.x0 + first) as f32 - cx;
            // The motion of a point, less the point (rotation about the centre, then the
            // shift), is affine along the row: started at the span's first sample in
            // 1/65536 px and stepped, the same steps whatever part of the row is drawn.
            // Each sample is fetched from there backwards.
            let mut ux = ((dx - sin * py + c1 * px) * 65536.0) as i32;
            let mut uy = ((dy + c1 * py + sin * px) * 65536.0) as i32;
            let from = first.max(clip.x0.saturating_sub(r.x0));
            let last = last.min(clip.x1.saturating_sub(r.x0));
            if from >= last {
                continue;
            }
            let skip = (from - first) as i32;
            ux += skip * c1q;
            uy += skip * sinq;
            let at = (y - r.y0) * rw;
            let mask = &grid.mask_q[at + from..at + last];
            let row = Row {
                x_first: r.x0 + from,
                y8: (y as i32) << 8,
                ux,
                uy,
                c1q,
                sinq,
                hi_x,
                hi_y,
                stride,
            };
            let out = &mut out[y * out_stride..][..grid.width];
            // Eight samples at a time where the processor has AVX2, the same arithmetic
            // as `row_one_by_one`; the rest one by one.
            #[cfg(target_arch = "x86_64")]
            let done = if self.avx2 {
                // SAFETY: AVX2 is there (checked when the warp was made); `avx2::row`
                // checks that every fetch is in `source`.
                unsafe { avx2::row(&row, mask, source, out) }
            } else {
                0
            };
            #[cfg(not(target_arch = "x86_64"))]
            let done = 0;
            row_one_by_one(&row, done, mask, source, out);
        }
    }
}

/// One row's span of a warp of a plane, in the fixed point of [`HeadWarp::draw`]: its
/// first sample and row (y in 1/256 px), the motion at that sample and its step per
/// sample (1/65536 px), the largest sample positions (1/256 px), and the plane's row
/// stride in bytes. The positions are clamped so that a sample, its right and its lower
/// neighbours are in the plane.
struct Row {
    x_first: usize,
    y8: i32,
    ux: i32,
    uy: i32,
    c1q: i32,
    sinq: i32,
    hi_x: i32,
    hi_y: i32,
    stride: usize,
}

/// Draws `mask`'s span of `row` from its `done`-th sample on, one sample at a time:
/// bilinear between the four texels around the point fetched from.
fn row_one_by_one(row: &Row, done: usize, mask: &[u16], source: &[u8], out: &mut [u8]) {
    let mut ux = row.ux + done as i32 * row.c1q;
    let mut uy = row.uy + done as i32 * row.sinq;
    let stride = row.stride;
    for (i, &m) in mask.iter().enumerate().skip(done) {
        let x = row.x_first + i;
        let m = i32::from(m);
        let sx = (((x as i32) << 8) - ((m * (ux >> 8)) >> 10)).clamp(0, row.hi_x);
        let sy = (row.y8 - ((m * (uy >> 8)) >> 10)).clamp(0, row.hi_y);
        ux += row.c1q;
        uy += row.sinq;
        let (ix, iy) = ((sx >> 8) as usize, (sy >> 8) as usize);
        let (ax, ay) = ((sx & 255) as u32, (sy & 255) as u32);
        let top = iy * stride + ix;
        let texel = |at: usize| u32::from(source[at]);
        let t = texel(top) * (256 - ax) + texel(top + 1) * ax;
        let b = texel(top + stride) * (256 - ax) + texel(top + stride + 1) * ax;
        out[x] = ((t * (256 - ay) + b * ay + (1 << 15)) >> 16) as u8;
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Row;

    /// Bytes loaded per row where the eight texels are near each other, from BACK bytes
    /// before the first lane's.
    const WINDOW: usize = 16;
    const BACK: i32 = 4;

    /// Draws the first multiple of eight samples of `mask`'s span of `row` into `out`, as
    /// [`super::row_one_by_one`] does, to the bit; how many.
    ///
    /// # Safety
    /// The processor must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row(row: &Row, mask: &[u16], source: &[u8], out: &mut [u8]) -> usize {
        let n = mask.len() / 8 * 8;
        if n == 0 {
            return 0;
        }
        // The largest sample is (hi_x, hi_y): its lower row's four bytes must be there.
        let hi = (row.hi_y >> 8) as usize * row.stride + (row.hi_x >> 8) as usize;
        assert!(hi + row.stride + 4 <= source.len());
        assert!(row.x_first + n <= out.len());
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut ux = _mm256_add_epi32(
            _mm256_set1_epi32(row.ux),
            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(row.c1q)),
        );
        let mut uy = _mm256_add_epi32(
            _mm256_set1_epi32(row.uy),
            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(row.sinq)),
        );
        let (step_x, step_y) = (
            _mm256_set1_epi32(row.c1q * 8),
            _mm256_set1_epi32(row.sinq * 8),
        );
        let mut x8 = _mm256_slli_epi32(
            _mm256_add_epi32(_mm256_set1_epi32(row.x_first as i32), lanes),
            8,
        );
        let eight = _mm256_set1_epi32(8 << 8);
        let y8 = _mm256_set1_epi32(row.y8);
        let (zero, hi_x, hi_y) = (
            _mm256_setzero_si256(),
            _mm256_set1_epi32(row.hi_x),
            _mm256_set1_epi32(row.hi_y),
        );
        let (byte, full, half) = (
            _mm256_set1_epi32(255),
            _mm256_set1_epi32(256),
            _mm256_set1_epi32(1 << 15),
        );
        let stride = _mm256_set1_epi32(row.stride as i32);
        // A row and a column (words) to an offset: the stride, and 1.
        assert!(row.stride < 1 << 15 && row.hi_x < 1 << 23 && row.hi_y < 1 << 23);
        let down = _mm256_set1_epi32(row.stride as i32 | 1 << 16);
        let high = _mm256_set1_epi32(-65536);
        // A gathered dword's first two bytes to two words.
        let pair = _mm256_setr_epi8(
            0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1, //
            0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1,
        );
        let base = source.as_ptr() as *const i32;
        let (back, reach) = (
            _mm256_set1_epi32(BACK),
            _mm256_set1_epi32(WINDOW as i32 - 2),
        );
        // A lane's index `from` to the shuffle's bytes `from`, none, `from + 1`, none.
        let spread = _mm256_set1_epi32(0x8001_8000_u32 as i32);
        for (k, m) in mask[..n].chunks_exact(8).enumerate() {
            // SAFETY: eight u16 are read from a chunk of eight.
            let m = _mm256_cvtepu16_epi32(unsafe { _mm_loadu_si128(m.as_ptr() as *const __m128i) });
            let dx = _mm256_srai_epi32(_mm256_mullo_epi32(m, _mm256_srai_epi32(ux, 8)), 10);
            let dy = _mm256_srai_epi32(_mm256_mullo_epi32(m, _mm256_srai_epi32(uy, 8)), 10);
            let sx = _mm256_min_epi32(_mm256_max_epi32(_mm256_sub_epi32(x8, dx), zero), hi_x);
            let sy = _mm256_min_epi32(_mm256_max_epi32(_mm256_sub_epi32(y8, dy), zero), hi_y);
            ux = _mm256_add_epi32(ux, step_x);
            uy = _mm256_add_epi32(uy, step_y);
            x8 = _mm256_add_epi32(x8, eight);
            let (ax, ay) = (_mm256_and_si256(sx, byte), _mm256_and_si256(sy, byte));
            // Each lane's row and column as two words, times (stride, 1) summed: the
            // offset of its texel.
            let at = _mm256_or_si256(
                _mm256_srai_epi32(sy, 8),
                _mm256_and_si256(_mm256_slli_epi32(sx, 8), high),
            );
            let top = _mm256_madd_epi16(at, down);
            // Each lane's texel and its right neighbour as two words, and the same below.
            // Where the eight texels lie in one row or two neighbouring ones, within
            // WINDOW - 2 bytes from BACK before the first lane's column, they are shuffled
            // out of 16-byte loads of those rows and the one below; elsewhere gathered.
            let first = _mm256_cvtsi256_si32(top);
            let from = _mm256_add_epi32(_mm256_sub_epi32(top, _mm256_set1_epi32(first)), back);
            let within = |v| _mm256_cmpeq_epi32(_mm256_min_epu32(v, reach), v);
            let all = |v| _mm256_movemask_epi8(v) == -1;
            let here = within(from);
            // The upper row's window (its offset in `source`), each lane's byte in it, and
            // the lanes in the row below it.
            let near = if all(here) {
                Some((first - BACK, from, None))
            } else {
                let (down, up) = (
                    _mm256_sub_epi32(from, stride),
                    _mm256_add_epi32(from, stride),
                );
                let (below, above) = (within(down), within(up));
                if all(_mm256_or_si256(here, below)) {
                    Some((
                        first - BACK,
                        _mm256_blendv_epi8(from, down, below),
                        Some(below),
                    ))
                } else if all(_mm256_or_si256(here, above)) {
                    let upper = first - BACK - row.stride as i32;
                    Some((upper, _mm256_blendv_epi8(from, up, above), Some(here)))
                } else {
                    None
                }
            }
            .filter(|&(upper, _, lower)| {
                let rows = if lower.is_some() { 2 } else { 1 };
                upper >= 0 && upper as usize + WINDOW + rows * row.stride <= source.len()
            });
            let (t, b) = if let Some((upper, from, lower)) = near {
                // Per lane: the byte at `from`, none, the byte after it, none.
                let at =
                    _mm256_add_epi32(_mm256_add_epi32(_mm256_slli_epi32(from, 16), from), spread);
                // SAFETY: the window is in `source` on every row read, checked above.
                let window = |r: usize| unsafe {
                    let p = source.as_ptr().add(upper as usize + r * row.stride);
                    _mm256_shuffle_epi8(
                        _mm256_broadcastsi128_si256(_mm_loadu_si128(p as *const __m128i)),
                        at,
                    )
                };
                let (r0, r1) = (window(0), window(1));
                match lower {
                    None => (r0, r1),
                    Some(lower) => (
                        _mm256_blendv_epi8(r0, r1, lower),
                        _mm256_blendv_epi8(r1, window(2), lower),
                    ),
                }
            } else {
                // Four bytes from each texel on, of which the first two.
                // SAFETY: every offset is at most `hi` (+ a row), checked above.
                unsafe {
                    (
                        _mm256_shuffle_epi8(_mm256_i32gather_epi32::<1>(base, top), pair),
                        _mm256_shuffle_epi8(
                            _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(top, stride)),
                            pair,
                        ),
                    )
                }
            };
            // The two texels times the weights (256 - ax, ax), summed.
            let weights = _mm256_add_epi32(_mm256_sub_epi32(_mm256_slli_epi32(ax, 16), ax), full);
            let t = _mm256_madd_epi16(t, weights);
            let b = _mm256_madd_epi16(b, weights);
            // t (256 - ay) + b ay, rounded.
            let v = _mm256_srli_epi32(
                _mm256_add_epi32(
                    _mm256_add_epi32(
                        _mm256_slli_epi32(t, 8),
                        _mm256_mullo_epi32(_mm256_sub_epi32(b, t), ay),
                    ),
                    half,
                ),
                16,
            );
            // Eight values under 256 to eight bytes: packs work within 128-bit halves.
            let words = _mm256_packus_epi32(v, v);
            let bytes = _mm256_packus_epi16(words, words);
            let lo = _mm256_castsi256_si128(bytes);
            let hi = _mm256_extracti128_si256::<1>(bytes);
            let eight = _mm_unpacklo_epi32(lo, hi);
            let x = row.x_first + k * 8;
            // SAFETY: eight bytes are written at x, x + 8 ≤ out.len() (checked above).
            unsafe { _mm_storel_epi64(out.as_mut_ptr().add(x) as *mut __m128i, eight) };
        }
        n
    }
}

/// Where one plane of a picture is: its offset and row stride in bytes, and whether it
/// is of the image's size or half of it each way (I420's chroma).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlaneAt {
    pub offset: usize,
    pub stride: usize,
    pub half: bool,
}

/// Draws head poses onto a stream of pictures. While a pose is held (its second frame on)
/// it keeps the picture drawn, and draws a frame again only where its changes (the mouth,
/// the eyes) reach: the rest is the last frame's, to the bit. A moving head is drawn
/// whole and not kept.
#[derive(Default)]
pub struct Warper {
    /// The last picture kept, and its pose and layout.
    warped: Vec<u8>,
    drawn: Option<(Pose, Vec<PlaneAt>)>,
    /// The pose of the last frame drawn, kept or not.
    last: Option<Pose>,
    /// Frames drawn again only where they changed.
    #[cfg(test)]
    pub(crate) partial: usize,
    /// RGB as planes, and their warp, for [`Warper::rgb`].
    planar: Vec<u8>,
    moved: Vec<u8>,
}

impl Warper {
    pub fn new() -> Warper {
        Warper::default()
    }

    /// Forgets the last picture: the next is drawn whole.
    pub fn reset(&mut self) {
        self.drawn = None;
        self.last = None;
    }

    /// The picture `source` (laid out as `planes`, [`SLACK`] bytes more after them) with
    /// its head at `head`'s pose into `out`, of the same layout. `changed` is where
    /// `source` differs from the one of the call before (in image pixels; None: nowhere).
    pub fn planes(
        &mut self,
        head: &HeadPose,
        source: &[u8],
        planes: &[PlaneAt],
        changed: Option<Rect>,
        out: &mut [u8],
    ) {
        let n = out.len();
        assert!(
            source.len() >= n + SLACK,
            "a source of its planes and slack"
        );
        let warp = &head.warp;
        if !warp.moved(head.pose) {
            out.copy_from_slice(&source[..n]);
            self.reset();
            return;
        }
        let pose = warp.bounded(head.pose);
        let holds = self.last.replace(pose) == Some(pose);
        let held = self
            .drawn
            .as_ref()
            .is_some_and(|(p, l)| *p == pose && l == planes && self.warped.len() == n);
        if !held {
            out.copy_from_slice(&source[..n]);
            for p in planes {
                let grid = warp.grid(p);
                let all = Rect {
                    x0: 0,
                    y0: 0,
                    x1: grid.width,
                    y1: grid.height,
                };
                warp.draw_plane(grid, pose, p, source, out, all);
            }
            self.drawn = None;
            if holds {
                self.warped.clear();
                self.warped.extend_from_slice(out);
                self.drawn = Some((pose, planes.to_vec()));
            }
            return;
        }
        let Some(changed) = changed else {
            out.copy_from_slice(&self.warped);
            return;
        };
        // A pixel is fetched from at most this far: the shift, and the rotation at the
        // farthest corner of the moving area.
        let far = pose.dx.hypot(pose.dy) + pose.degrees.to_radians().abs() * warp.far;
        let d = far.ceil() as usize + 2;
        let clip = Rect {
            x0: changed.x0.saturating_sub(d),
            y0: changed.y0.saturating_sub(d),
            x1: (changed.x1 + d).min(warp.width),
            y1: (changed.y1 + d).min(warp.height),
        };
        #[cfg(test)]
        {
            self.partial += 1;
        }
        let mut out_rest = std::mem::take(&mut self.warped);
        out.copy_from_slice(&out_rest);
        for p in planes {
            let grid = warp.grid(p);
            // A chroma sample reads a column either side: one more each way.
            let clip = if p.half {
                Rect {
                    x0: (clip.x0 / 2).saturating_sub(1),
                    y0: (clip.y0 / 2).saturating_sub(1),
                    x1: (clip.x1 / 2 + 2).min(grid.width),
                    y1: (clip.y1 / 2 + 2).min(grid.height),
                }
            } else {
                clip
            };
            let span =
                |y: usize| p.offset + y * p.stride + clip.x0..p.offset + y * p.stride + clip.x1;
            for y in clip.y0..clip.y1 {
                out[span(y)].copy_from_slice(&source[span(y)]);
            }
            warp.draw_plane(grid, pose, p, source, out, clip);
            for y in clip.y0..clip.y1 {
                out_rest[span(y)].copy_from_slice(&out[span(y)]);
            }
        }
        self.warped = out_rest;
    }

    /// `frame` (RGB rows without padding, of the warp's image) with its head at `head`'s
    /// pose, in place: its three channels warped as planes.
    pub fn rgb(&mut self, head: &HeadPose, frame: &mut [u8]) {
        let warp = &head.warp;
        let n = warp.width * warp.height;
        assert_eq!(frame.len(), n * 3, "an RGB frame of the warp's size");
        self.planar.resize(n * 3 + SLACK, 0);
        for (i, px) in frame.chunks_exact(3).enumerate() {
            for (c, &v) in px.iter().enumerate() {
                self.planar[c * n + i] = v;
            }
        }
        let planes: Vec<PlaneAt> = (0..3)
            .map(|c| PlaneAt {
                offset: c * n,
                stride: warp.width,
                half: false,
            })
            .collect();
        let mut moved = std::mem::take(&mut self.moved);
        moved.resize(n * 3, 0);
        // Each frame whole: the planes are made anew from it.
        let planar = std::mem::take(&mut self.planar);
        self.reset();
        self.planes(head, &planar, &planes, None, &mut moved);
        self.reset();
        self.planar = planar;
        for (i, px) in frame.chunks_exact_mut(3).enumerate() {
            for (c, v) in px.iter_mut().enumerate() {
                *v = moved[c * n + i];
            }
        }
        self.moved = moved;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::life::Rng;

    const W: usize = 360;
    const H: usize = 288;

    /// franck's head region in his 360×288 frame.
    fn franck() -> HeadWarp {
        let head = Rect {
            x0: 95,
            y0: 20,
            x1: 290,
            y1: 282,
        };
        HeadWarp::new(head, W, H)
    }

    fn at(warp: HeadWarp, pose: Pose) -> HeadPose {
        HeadPose {
            warp: Arc::new(warp),
            pose,
        }
    }

    /// A frame whose red is 0.6 x and green 0.8 y: bilinear sampling keeps it exact.
    fn ramps(w: usize, h: usize) -> Vec<u8> {
        (0..w * h)
            .flat_map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [(0.6 * x) as u8, (0.8 * y) as u8, 128]
            })
            .collect()
    }

    /// The planes of an I420 picture of franck's size, packed, and its bytes with slack.
    fn i420() -> (Vec<PlaneAt>, usize) {
        let (cw, ch) = (W / 2, H / 2);
        let plane = |offset, stride, half| PlaneAt {
            offset,
            stride,
            half,
        };
        let planes = vec![
            plane(0, W, false),
            plane(W * H, cw, true),
            plane(W * H + cw * ch, cw, true),
        ];
        (planes, W * H + 2 * cw * ch)
    }

    fn noise(rng: &mut Rng, n: usize) -> Vec<u8> {
        (0..n).map(|_| (rng.uniform() * 256.0) as u8).collect()
    }

    #[test]
    fn the_face_moves_rigidly_mouth_and_chin_included_and_the_edges_stay() {
        let warp = franck();
        let pose = Pose {
            dx: 14.0,
            dy: -9.0,
            degrees: 4.0,
        };
        assert_eq!(
            warp.bounded(pose),
            pose,
            "a pose in the talker's range is drawn whole"
        );
        let before = ramps(W, H);
        let mut frame = before.clone();
        let (sin, cos) = pose.degrees.to_radians().sin_cos();
        let (cx, cy) = warp.full.centre;
        let head = at(warp, pose);
        Warper::new().rgb(&head, &mut frame);
        let warp = &head.warp;
        let (a, mask_q) = (warp.full.area, &warp.full.mask_q);
        // The mouth and the chin under it are inside the face: all of them moves with it.
        let mouth_and_chin = (175..240)
            .flat_map(|x| (195..240).map(move |y| (x, y)))
            .chain((180..210).flat_map(|x| (240..258).map(move |y| (x, y))));
        for (x, y) in mouth_and_chin {
            assert_eq!(
                mask_q[(y - a.y0) * a.width() + x - a.x0],
                1024,
                "({x}, {y})"
            );
        }
        let mut rigid = 0;
        for y in 0..H {
            for x in 0..W {
                let i = (y * W + x) * 3;
                let edge = x == 0 || y == 0 || x == W - 1 || y == H - 1;
                if edge || !warp.moves(x, y) {
                    assert_eq!(frame[i..i + 3], before[i..i + 3], "({x}, {y}) changed");
                }
                if !warp.moves(x, y) || mask_q[(y - a.y0) * a.width() + x - a.x0] < 1024 {
                    continue;
                }
                // Fetched from the point the similarity takes here, less the motion.
                let (px, py) = (x as f32 - cx, y as f32 - cy);
                let sx = x as f32 - (pose.dx + (cos - 1.0) * px - sin * py);
                let sy = y as f32 - (pose.dy + (cos - 1.0) * py + sin * px);
                let (r, g) = (0.6 * sx, 0.8 * sy);
                assert!(
                    (f32::from(frame[i]) - r).abs() < 1.6
                        && (f32::from(frame[i + 1]) - g).abs() < 1.6,
                    "({x}, {y}): {:?} for {r} {g}",
                    &frame[i..i + 2]
                );
                rigid += 1;
            }
        }
        assert!(rigid > 25_000, "{rigid} pixels move rigidly");
    }

    #[test]
    fn chroma_moves_with_luma() {
        // Luma and chroma of the same ramp (chroma sampled at its sites): warped, each
        // chroma sample is what the luma became at its site.
        let (planes, n) = i420();
        let (cw, ch) = (W / 2, H / 2);
        let ramp = |x: f32, y: f32| (0.5 * x + 0.3 * y) as u8;
        let mut source = vec![0u8; n + SLACK];
        for y in 0..H {
            for x in 0..W {
                source[y * W + x] = ramp(x as f32, y as f32);
            }
        }
        for p in &planes[1..] {
            for y in 0..ch {
                for x in 0..cw {
                    source[p.offset + y * cw + x] = ramp(2.0 * x as f32, 2.0 * y as f32 + 0.5);
                }
            }
        }
        let pose = Pose {
            dx: 11.0,
            dy: 6.0,
            degrees: -3.0,
        };
        let head = at(franck(), pose);
        let mut out = vec![0; n];
        Warper::new().planes(&head, &source, &planes, None, &mut out);
        let mut checked = 0;
        for y in 2..ch - 2 {
            for x in 2..cw - 2 {
                let (lx, ly) = (2 * x, 2 * y);
                let luma = (f32::from(out[ly * W + lx]) + f32::from(out[(ly + 1) * W + lx])) / 2.0;
                let u = f32::from(out[planes[1].offset + y * cw + x]);
                assert!(
                    (u - luma).abs() <= 2.0,
                    "({x}, {y}): chroma {u}, luma {luma}"
                );
                checked += usize::from(head.warp.moves(lx, ly));
            }
        }
        assert!(checked > 5_000, "{checked} moving chroma samples");
    }

    /// An I420 picture of 361×289 whose rows are padded (GStreamer's strides are rounded
    /// up; these more so), the head where franck's is: odd sizes, and bytes past the rows.
    fn padded() -> (HeadWarp, Vec<PlaneAt>, usize) {
        let (w, h) = (W + 1, H + 1);
        let (ys, cs) = (
            w.next_multiple_of(4) + 16,
            w.div_ceil(2).next_multiple_of(4) + 16,
        );
        let ch = h.div_ceil(2);
        let planes = vec![
            PlaneAt {
                offset: 0,
                stride: ys,
                half: false,
            },
            PlaneAt {
                offset: ys * h,
                stride: cs,
                half: true,
            },
            PlaneAt {
                offset: ys * h + cs * ch,
                stride: cs,
                half: true,
            },
        ];
        let head = Rect {
            x0: 95,
            y0: 20,
            x1: 290,
            y1: 282,
        };
        (HeadWarp::new(head, w, h), planes, ys * h + 2 * cs * ch)
    }

    /// A held pose through pictures whose mouth changes, then their eyes, then nothing:
    /// each is what a whole warp draws, and the two changes were drawn again only where
    /// they reach.
    fn held_matches_whole(warp: HeadWarp, planes: &[PlaneAt], n: usize) {
        let pose = Pose {
            dx: 9.0,
            dy: -5.0,
            degrees: 2.5,
        };
        let mut rng = Rng::new(3);
        let first = noise(&mut rng, n + SLACK);
        // Luma and the chroma samples over it, at odd edges.
        let change = |p: &mut [u8], r: Rect, v: u8| {
            for y in r.y0..r.y1 {
                let row = planes[0].offset + y * planes[0].stride;
                p[row + r.x0..row + r.x1].fill(v);
            }
            for c in &planes[1..] {
                for y in r.y0 / 2..r.y1.div_ceil(2) {
                    let row = c.offset + y * c.stride;
                    p[row + r.x0 / 2..row + r.x1.div_ceil(2)].fill(v / 2);
                }
            }
        };
        let mouth_at = Rect {
            x0: 171,
            y0: 201,
            x1: 229,
            y1: 235,
        };
        let eyes_at = Rect {
            x0: 151,
            y0: 109,
            x1: 249,
            y1: 112,
        };
        let mut mouth = first.clone();
        change(&mut mouth, mouth_at, 200);
        let mut eyes = mouth.clone();
        change(&mut eyes, eyes_at, 40);
        let head = at(warp, pose);
        let mut held = Warper::new();
        let steps: [(&[u8], Option<Rect>); 5] = [
            (&first, None),
            (&first, None),
            (&mouth, Some(mouth_at)),
            (&eyes, Some(eyes_at)),
            (&eyes, None),
        ];
        for (k, &(picture, changed)) in steps.iter().enumerate() {
            let mut out = vec![0; n];
            held.planes(&head, picture, planes, changed, &mut out);
            let mut whole = vec![0; n];
            Warper::new().planes(&head, picture, planes, None, &mut whole);
            let diff = out.iter().zip(&whole).position(|(a, b)| a != b);
            assert!(
                diff.is_none(),
                "picture {k}: a held pose drew another picture than a whole warp, byte {diff:?}"
            );
        }
        assert_eq!(
            held.partial, 2,
            "the changes were not drawn where they reach alone"
        );
        // And a new pose is drawn whole.
        let moved = HeadPose {
            pose: Pose { dx: 9.5, ..pose },
            ..head.clone()
        };
        let (mut out, mut whole) = (vec![0; n], vec![0; n]);
        held.planes(&moved, &eyes, planes, None, &mut out);
        Warper::new().planes(&moved, &eyes, planes, None, &mut whole);
        assert!(out == whole);
        assert_eq!(held.partial, 2);
    }

    #[test]
    fn a_held_pose_redraws_only_what_changed_and_draws_what_a_whole_warp_would() {
        let (planes, n) = i420();
        held_matches_whole(franck(), &planes, n);
        let (warp, planes, n) = padded();
        held_matches_whole(warp, &planes, n);
    }

    /// Forty random poses drawn eight samples at a time and one at a time: the same bytes.
    fn simd_matches_scalar(make: impl Fn() -> HeadWarp, planes: &[PlaneAt], n: usize) {
        // Noise, so that every texel and weight counts.
        let mut rng = Rng::new(7);
        let source = noise(&mut rng, n + SLACK);
        let mut scalar = make();
        scalar.avx2 = false;
        let scalar = Arc::new(scalar);
        let simd = Arc::new(make());
        assert!(simd.avx2, "no AVX2 here");
        for k in 0..40 {
            let pose = Pose {
                dx: 30.0 * (rng.uniform() as f32 - 0.5),
                dy: 24.0 * (rng.uniform() as f32 - 0.5),
                degrees: 8.0 * (rng.uniform() as f32 - 0.5),
            };
            let (mut a, mut b) = (vec![0; n], vec![0; n]);
            let head = |warp: &Arc<HeadWarp>| HeadPose {
                warp: Arc::clone(warp),
                pose,
            };
            Warper::new().planes(&head(&scalar), &source, planes, None, &mut a);
            Warper::new().planes(&head(&simd), &source, planes, None, &mut b);
            assert!(a[..] != source[..n], "pose {k} drew nothing");
            let diff = a.iter().zip(&b).position(|(a, b)| a != b);
            assert!(diff.is_none(), "pose {k} {pose:?}: byte {diff:?}");
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn eight_samples_at_a_time_draw_what_one_at_a_time_does() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            // The scalar path is then the only one: nothing to compare.
            eprintln!("no AVX2 on this processor");
            return;
        }
        let (planes, n) = i420();
        simd_matches_scalar(franck, &planes, n);
        let (_, planes, n) = padded();
        simd_matches_scalar(|| padded().0, &planes, n);
    }

    #[test]
    fn large_poses_are_scaled_down_so_the_warp_stays_one_to_one() {
        let warp = franck();
        let (cx, cy) = warp.full.centre;
        let face = face_ellipse(warp.rect);
        let mask: Vec<f32> = (0..W * H)
            .map(|i| mask_at((i % W) as f32, (i / W) as f32, face, W, H))
            .collect();
        let mut scaled = 0;
        for (dx, dy, degrees) in [
            (60.0, 0.0, 0.0),
            (-60.0, 0.0, 0.0),
            (0.0, 40.0, 0.0),
            (0.0, -40.0, 0.0),
            (30.0, -30.0, 8.0),
            (-25.0, 25.0, -8.0),
            (0.0, 0.0, 12.0),
        ] {
            let pose = warp.bounded(Pose { dx, dy, degrees });
            eprintln!("({dx}, {dy}, {degrees}) drawn as {pose:?}");
            scaled += usize::from(pose.dx != dx || pose.dy != dy || pose.degrees != degrees);
            let (sin, cos) = pose.degrees.to_radians().sin_cos();
            // Where each pixel is fetched from, and the fetch map's Jacobian by differences.
            let fetch = |x: usize, y: usize| {
                let (px, py) = (x as f32 - cx, y as f32 - cy);
                let m = mask[y * W + x];
                (
                    x as f32 - m * (pose.dx + (cos - 1.0) * px - sin * py),
                    y as f32 - m * (pose.dy + (cos - 1.0) * py + sin * px),
                )
            };
            let mut least = f32::MAX;
            for y in 0..H - 1 {
                for x in 0..W - 1 {
                    let (f, fx, fy) = (fetch(x, y), fetch(x + 1, y), fetch(x, y + 1));
                    let det = (fx.0 - f.0) * (fy.1 - f.1) - (fx.1 - f.1) * (fy.0 - f.0);
                    least = least.min(det);
                    assert!((0.0..W as f32).contains(&f.0) && (0.0..H as f32).contains(&f.1));
                }
            }
            assert!(least > 0.2, "{pose:?}: Jacobian down to {least}");
        }
        assert!(
            scaled >= 5,
            "only {scaled} of the large poses were scaled down"
        );
    }
}
