//! A plane of `f32` samples and the few image operations the flow needs: blur, resampling,
//! warping, derivatives and the median filter, on plain slices with clamped borders.

use image::RgbImage;

#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Plane {
    pub fn new(width: usize, height: usize) -> Plane {
        Plane {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Luminance (Rec. 601) in [0, 1].
    pub fn luma(image: &RgbImage) -> Plane {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let data = image
            .as_raw()
            .chunks_exact(3)
            .map(|p| {
                (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
                    / 255.0
            })
            .collect();
        Plane {
            width: w,
            height: h,
            data,
        }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at (x, y), clamped to the border.
    #[inline]
    pub fn bilinear(&self, x: f32, y: f32) -> f32 {
        let maxx = (self.width - 1) as f32;
        let maxy = (self.height - 1) as f32;
        let x = x.clamp(0.0, maxx);
        let y = y.clamp(0.0, maxy);
        let x0 = x.floor();
        let y0 = y.floor();
        let fx = x - x0;
        let fy = y - y0;
        let (x0, y0) = (x0 as usize, y0 as usize);
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let r0 = y0 * self.width;
        let r1 = y1 * self.width;
        let d = &self.data;
        let top = d[r0 + x0] + fx * (d[r0 + x1] - d[r0 + x0]);
        let bottom = d[r1 + x0] + fx * (d[r1 + x1] - d[r1 + x0]);
        top + fy * (bottom - top)
    }

    /// Bicubic (Catmull–Rom) sample at (x, y), clamped to the border: sharper than bilinear,
    /// which is what sub-pixel flow needs from its warps.
    #[inline]
    pub fn bicubic(&self, x: f32, y: f32) -> f32 {
        let maxx = (self.width - 1) as f32;
        let maxy = (self.height - 1) as f32;
        let x = x.clamp(0.0, maxx);
        let y = y.clamp(0.0, maxy);
        let xf = x.floor();
        let yf = y.floor();
        let wx = catmull_rom(x - xf);
        let wy = catmull_rom(y - yf);
        let (xi, yi) = (xf as isize, yf as isize);
        let (w, h) = (self.width as isize, self.height as isize);
        let mut sum = 0.0;
        for (j, wyj) in wy.iter().enumerate() {
            let yy = (yi + j as isize - 1).clamp(0, h - 1) as usize;
            let row = &self.data[yy * self.width..(yy + 1) * self.width];
            let mut r = 0.0;
            for (i, wxi) in wx.iter().enumerate() {
                let xx = (xi + i as isize - 1).clamp(0, w - 1) as usize;
                r += wxi * row[xx];
            }
            sum += wyj * r;
        }
        sum
    }

    /// Separable Gaussian blur.
    pub fn blur(&self, sigma: f32) -> Plane {
        if sigma <= 0.0 {
            return self.clone();
        }
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = {
            let k: Vec<f32> = (-radius..=radius)
                .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
                .collect();
            let s: f32 = k.iter().sum();
            k.into_iter().map(|v| v / s).collect()
        };
        let (w, h) = (self.width, self.height);
        let mut tmp = Plane::new(w, h);
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let out = &mut tmp.data[y * w..(y + 1) * w];
            for (x, o) in out.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    let xx = (x as isize + k as isize - radius).clamp(0, w as isize - 1) as usize;
                    acc += kv * row[xx];
                }
                *o = acc;
            }
        }
        let mut out = Plane::new(w, h);
        for y in 0..h {
            for (k, kv) in kernel.iter().enumerate() {
                let yy = (y as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                let src = &tmp.data[yy * w..(yy + 1) * w];
                let dst = &mut out.data[y * w..(y + 1) * w];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        }
        out
    }

    /// Bilinear resampling to `width`×`height` (pixel centres aligned).
    pub fn resize(&self, width: usize, height: usize) -> Plane {
        let sx = self.width as f32 / width as f32;
        let sy = self.height as f32 / height as f32;
        let mut out = Plane::new(width, height);
        for y in 0..height {
            let fy = (y as f32 + 0.5) * sy - 0.5;
            for x in 0..width {
                let fx = (x as f32 + 0.5) * sx - 0.5;
                out.data[y * width + x] = self.bilinear(fx, fy);
            }
        }
        out
    }

    /// Derivatives along x and y with the five-point stencil (−1, 8, 0, −8, 1)/12.
    pub fn gradients(&self, gx: &mut Plane, gy: &mut Plane) {
        let (w, h) = (self.width, self.height);
        let d = &self.data;
        let cx = |x: isize| x.clamp(0, w as isize - 1) as usize;
        let cy = |y: isize| y.clamp(0, h as isize - 1) as usize;
        for y in 0..h {
            let row = y * w;
            for x in 0..w {
                let xi = x as isize;
                gx.data[row + x] = (d[row + cx(xi - 2)] - 8.0 * d[row + cx(xi - 1)]
                    + 8.0 * d[row + cx(xi + 1)]
                    - d[row + cx(xi + 2)])
                    / 12.0;
            }
        }
        for y in 0..h {
            let yi = y as isize;
            let (r0, r1, r3, r4) = (
                cy(yi - 2) * w,
                cy(yi - 1) * w,
                cy(yi + 1) * w,
                cy(yi + 2) * w,
            );
            for x in 0..w {
                gy.data[y * w + x] =
                    (d[r0 + x] - 8.0 * d[r1 + x] + 8.0 * d[r3 + x] - d[r4 + x]) / 12.0;
            }
        }
    }

    /// Median filter over a (2r+1)² window, into `out`.
    pub fn median(&self, radius: usize, out: &mut Plane) {
        let (w, h) = (self.width, self.height);
        let r = radius as isize;
        let mut window = Vec::with_capacity((2 * radius + 1).pow(2));
        for y in 0..h {
            for x in 0..w {
                window.clear();
                for dy in -r..=r {
                    let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                    let row = &self.data[yy * w..(yy + 1) * w];
                    for dx in -r..=r {
                        let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                        window.push(row[xx]);
                    }
                }
                let mid = window.len() / 2;
                let (_, m, _) = window.select_nth_unstable_by(mid, f32::total_cmp);
                out.data[y * w + x] = *m;
            }
        }
    }
}

#[inline]
fn catmull_rom(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Plane {
        let mut p = Plane::new(w, h);
        for y in 0..h {
            for x in 0..w {
                p.data[y * w + x] = 0.1 * x as f32 + 0.05 * y as f32;
            }
        }
        p
    }

    #[test]
    fn interpolation_is_exact_on_a_ramp() {
        let p = ramp(20, 10);
        for (x, y) in [(3.25, 4.5), (10.0, 2.0), (15.6, 6.3)] {
            let expected = 0.1 * x + 0.05 * y;
            assert!((p.bilinear(x, y) - expected).abs() < 1e-5);
            assert!((p.bicubic(x, y) - expected).abs() < 1e-5);
        }
    }

    #[test]
    fn gradients_of_a_ramp() {
        let p = ramp(20, 10);
        let (mut gx, mut gy) = (Plane::new(20, 10), Plane::new(20, 10));
        p.gradients(&mut gx, &mut gy);
        assert!((gx.at(10, 5) - 0.1).abs() < 1e-5);
        assert!((gy.at(10, 5) - 0.05).abs() < 1e-5);
    }

    #[test]
    fn blur_keeps_the_mean_and_median_removes_outliers() {
        let mut p = Plane::new(9, 9);
        p.data[40] = 81.0;
        let b = p.blur(1.0);
        assert!((b.data.iter().sum::<f32>() - 81.0).abs() < 1e-3);
        let mut m = Plane::new(9, 9);
        p.median(1, &mut m);
        assert!(m.data.iter().all(|&v| v == 0.0));
    }
}
