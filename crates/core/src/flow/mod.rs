//! Dense optical flow, coarse to fine and gradient based (paper §3, after Bergen &
//! Hingorani's hierarchical motion estimation), with what later work showed pays: robust
//! (Charbonnier) data and smoothness terms, warping at every level, and a median filter
//! of the flow after each warp (Sun, Roth & Black, "Secrets of optical flow estimation").
//!
//! Convention, as Middlebury's: the flow F from A to B satisfies A(x) ≈ B(x + F(x)).

pub mod flo;
pub mod plane;
pub mod visualize;

pub use plane::Plane;

/// A dense flow field: displacements in pixels, one (u, v) per pixel, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Flow {
    pub width: usize,
    pub height: usize,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
}

/// A rectangle of pixels: columns x0..x1, rows y0..y1 (exclusive ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Rect {
    pub fn width(&self) -> usize {
        self.x1 - self.x0
    }

    pub fn height(&self) -> usize {
        self.y1 - self.y0
    }

    pub fn is_empty(&self) -> bool {
        self.x1 <= self.x0 || self.y1 <= self.y0
    }

    pub fn union(&self, other: &Rect) -> Rect {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Rect {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    /// The bounding box of the pixels `i` (row-major in a `width`×`height` image) for
    /// which `inside(i)` holds; empty at the origin if none does.
    pub fn bounding(width: usize, height: usize, inside: impl Fn(usize) -> bool) -> Rect {
        let mut r = Rect {
            x0: width,
            y0: height,
            x1: 0,
            y1: 0,
        };
        for y in 0..height {
            for x in 0..width {
                if inside(y * width + x) {
                    (r.x0, r.y0, r.x1, r.y1) =
                        (r.x0.min(x), r.y0.min(y), r.x1.max(x + 1), r.y1.max(y + 1));
                }
            }
        }
        if r.is_empty() {
            Rect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            }
        } else {
            r
        }
    }

    /// Grown by `by` pixels on every side, within a `width`×`height` image.
    pub fn dilate(&self, by: usize, width: usize, height: usize) -> Rect {
        if self.is_empty() {
            return *self;
        }
        Rect {
            x0: self.x0.saturating_sub(by),
            y0: self.y0.saturating_sub(by),
            x1: (self.x1 + by).min(width),
            y1: (self.y1 + by).min(height),
        }
    }
}

/// A flow that is zero outside `rect`, stored densely over `rect` only: how models keep
/// the flows between visemes, which move the mouth and nothing else.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseFlow {
    pub width: usize,
    pub height: usize,
    pub rect: Rect,
    /// Row-major over `rect`.
    pub u: Vec<f32>,
    pub v: Vec<f32>,
    /// Everything the flow touches: `rect` and every pixel's destination, so a warp along
    /// any fraction of the flow stays inside it.
    pub reach: Rect,
    /// Per pixel of `rect`, how much its splat counts when pixels collide; filled by
    /// the morph (`morph::prepare`) once per pair of flows, empty until then.
    pub weight: Vec<f32>,
}

impl SparseFlow {
    /// A flow over `rect` of a `width`×`height` image (u and v row-major over `rect`).
    pub fn new(width: usize, height: usize, rect: Rect, u: Vec<f32>, v: Vec<f32>) -> SparseFlow {
        let mut reach = rect;
        let rw = rect.width();
        for (j, (du, dv)) in u.iter().zip(&v).enumerate() {
            if *du == 0.0 && *dv == 0.0 {
                continue;
            }
            let (x, y) = (
                (rect.x0 + j % rw) as f32 + du,
                (rect.y0 + j / rw) as f32 + dv,
            );
            let (x, y) = (
                x.clamp(0.0, width as f32 - 1.0),
                y.clamp(0.0, height as f32 - 1.0),
            );
            let (xf, yf) = (x.floor() as usize, y.floor() as usize);
            reach = reach.union(&Rect {
                x0: xf,
                y0: yf,
                x1: (xf + 2).min(width),
                y1: (yf + 2).min(height),
            });
        }
        SparseFlow {
            width,
            height,
            rect,
            u,
            v,
            reach,
            weight: Vec::new(),
        }
    }

    /// Keeps the bounding box of the pixels that move by more than `threshold` pixels;
    /// smaller motions become none (so the morph can treat those pixels as still).
    pub fn from_dense(flow: &Flow, threshold: f32) -> SparseFlow {
        let (w, h) = (flow.width, flow.height);
        let t2 = threshold * threshold;
        let moves = |i: usize| flow.u[i] * flow.u[i] + flow.v[i] * flow.v[i] > t2;
        let rect = Rect::bounding(w, h, moves);
        if rect.is_empty() {
            return SparseFlow::none(w, h);
        }
        let n = rect.width() * rect.height();
        let (mut u, mut v) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for y in rect.y0..rect.y1 {
            for i in y * w + rect.x0..y * w + rect.x1 {
                let keep = moves(i);
                u.push(if keep { flow.u[i] } else { 0.0 });
                v.push(if keep { flow.v[i] } else { 0.0 });
            }
        }
        SparseFlow::new(w, h, rect, u, v)
    }

    /// The flow at pixel (x, y): zero outside the rectangle (and the image).
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> (f32, f32) {
        let r = self.rect;
        if x < r.x0 || x >= r.x1 || y < r.y0 || y >= r.y1 {
            return (0.0, 0.0);
        }
        let j = (y - r.y0) * r.width() + (x - r.x0);
        (self.u[j], self.v[j])
    }

    /// No flow at all, over a `width`×`height` image.
    pub fn none(width: usize, height: usize) -> SparseFlow {
        let empty = Rect {
            x0: 0,
            y0: 0,
            x1: 0,
            y1: 0,
        };
        SparseFlow {
            width,
            height,
            rect: empty,
            u: Vec::new(),
            v: Vec::new(),
            reach: empty,
            weight: Vec::new(),
        }
    }

    /// The whole field, zeros filled in.
    pub fn to_dense(&self) -> Flow {
        let mut flow = Flow::zero(self.width, self.height);
        let rw = self.rect.width();
        for (row, y) in (self.rect.y0..self.rect.y1).enumerate() {
            let dst = y * self.width + self.rect.x0;
            flow.u[dst..dst + rw].copy_from_slice(&self.u[row * rw..(row + 1) * rw]);
            flow.v[dst..dst + rw].copy_from_slice(&self.v[row * rw..(row + 1) * rw]);
        }
        flow
    }
}

impl Flow {
    pub fn zero(width: usize, height: usize) -> Flow {
        Flow {
            width,
            height,
            u: vec![0.0; width * height],
            v: vec![0.0; width * height],
        }
    }

    /// The largest displacement, in pixels.
    pub fn max_magnitude(&self) -> f32 {
        self.u
            .iter()
            .zip(&self.v)
            .map(|(u, v)| (u * u + v * v).sqrt())
            .fold(0.0, f32::max)
    }

    /// Per pixel, how far the round trip A→B→A misses: |F(x) + G(x + F(x))| with `back`
    /// the flow from B to A. Large where pixels of A have no match in B (occlusion,
    /// appearing teeth or tongue).
    pub fn round_trip_error(&self, back: &Flow) -> Vec<f32> {
        let bu = Plane {
            width: back.width,
            height: back.height,
            data: back.u.clone(),
        };
        let bv = Plane {
            width: back.width,
            height: back.height,
            data: back.v.clone(),
        };
        let mut out = Vec::with_capacity(self.u.len());
        for y in 0..self.height {
            for x in 0..self.width {
                let i = y * self.width + x;
                let (tx, ty) = (x as f32 + self.u[i], y as f32 + self.v[i]);
                let (du, dv) = (
                    self.u[i] + bu.bilinear(tx, ty),
                    self.v[i] + bv.bilinear(tx, ty),
                );
                out.push((du * du + dv * dv).sqrt());
            }
        }
        out
    }
}

/// The estimator's knobs. The defaults were chosen by measurement on warped frames of
/// the FG-NET talking-face clip (the `flow_accuracy` test).
#[derive(Debug, Clone)]
pub struct Settings {
    /// Weight of the smoothness term against the data term.
    pub alpha: f32,
    /// Size ratio between pyramid levels.
    pub scale: f32,
    /// The coarsest level's smaller side, in pixels.
    pub min_size: usize,
    /// Warps (re-linearizations) per level.
    pub warps: usize,
    /// Updates of the robust weights per warp.
    pub outer: usize,
    /// Successive over-relaxation sweeps per weight update.
    pub inner: usize,
    /// Over-relaxation factor.
    pub omega: f32,
    /// Radius of the median filter applied to the flow after each warp (0: none).
    pub median_radius: usize,
    /// Gaussian blur of the input images, in pixels.
    pub presmooth: f32,
    /// Gaussian blur of the finished flow, in image heights (0: none), so that a model
    /// of any size is smoothed alike.
    pub postsmooth: f32,
}

impl Default for Settings {
    fn default() -> Self {
        // Measured on the four warped pairs of `flow_accuracy_on_warped_real_texture`
        // (mean EPE): α 0.001 → 0.058 px, α 0.003 → 0.12, α 0.03 → 0.63; without the
        // median filter α 0.001 gives 0.14 px; 3 warps of 12 sweeps instead of 2 of 8 gain
        // 0.005 px for 1.7× the time. Morphs of real frames (the morph quality test)
        // favour smoother flows a little (SSIM 0.8359 at α 0.001, 0.8405 at 0.003, 0.8424
        // at 0.01): 0.003 serves both.
        Settings {
            alpha: 0.003,
            scale: 0.5,
            min_size: 16,
            warps: 2,
            outer: 2,
            inner: 8,
            omega: 1.8,
            median_radius: 1,
            presmooth: 0.8,
            postsmooth: 0.0,
        }
    }
}

impl Settings {
    /// For flows between visemes, where brightness constancy fails over whole regions
    /// (teeth and tongue appear, lips part) and the smoothness term has to carry the
    /// motion across them: ten times the smoothing. Measured: morphs of real triplets
    /// score SSIM 0.8438 with it against 0.8408 with the default, and on the placeholder
    /// the mouth then opens gradually instead of breaking up; on warped texture its mean
    /// EPE is 0.60 px against 0.12 px.
    ///
    /// The finished flow is then blurred (σ 4 px at 288 px high): a morph moves whole
    /// regions, and the flow's detail below a few pixels only distorts their texture. On the held-out
    /// franck triplets (`cargo bench --bench franck_triplets`) the morph gains 0.06 dB and
    /// 0.001–0.002 SSIM against the unblurred flow, and beats the DIS-driven morph in both.
    pub fn visemes() -> Settings {
        Settings {
            alpha: 0.03,
            postsmooth: 4.0 / 288.0,
            ..Settings::default()
        }
    }
}

const EPS_DATA: f32 = 1e-3;
const EPS_SMOOTH: f32 = 1e-3;

/// The flow from `a` to `b` (planes of one size).
pub fn compute(a: &Plane, b: &Plane, settings: &Settings) -> Flow {
    assert_eq!(
        (a.width, a.height),
        (b.width, b.height),
        "flow between images of different sizes"
    );
    let pyramid_a = pyramid(&a.blur(settings.presmooth), settings);
    let pyramid_b = pyramid(&b.blur(settings.presmooth), settings);
    let mut flow: Option<Flow> = None;
    for (depth, (la, lb)) in pyramid_a.iter().zip(&pyramid_b).enumerate().rev() {
        let mut level = match flow.take() {
            None => Flow::zero(la.width, la.height),
            Some(coarse) => upsample(&coarse, la.width, la.height),
        };
        // Coarse levels are cheap and carry the large motions: they get more sweeps
        // (twice as many per level up, a quarter of the pixels each time).
        let sweeps = settings.inner << depth.min(4);
        refine(la, lb, &mut level, settings, sweeps);
        flow = Some(level);
    }
    let flow = flow.unwrap_or_else(|| Flow::zero(a.width, a.height));
    if settings.postsmooth > 0.0 {
        let sigma = settings.postsmooth * a.height as f32;
        blur_flow(flow, sigma)
    } else {
        flow
    }
}

/// `flow` with each component blurred by a Gaussian of `sigma` pixels.
fn blur_flow(flow: Flow, sigma: f32) -> Flow {
    let (width, height) = (flow.width, flow.height);
    let blur = |data: Vec<f32>| {
        Plane {
            width,
            height,
            data,
        }
        .blur(sigma)
        .data
    };
    Flow {
        width,
        height,
        u: blur(flow.u),
        v: blur(flow.v),
    }
}

/// The flow from one RGB image to another, with `settings`.
pub fn between(a: &image::RgbImage, b: &image::RgbImage, settings: &Settings) -> Flow {
    compute(&Plane::luma(a), &Plane::luma(b), settings)
}

fn pyramid(image: &Plane, s: &Settings) -> Vec<Plane> {
    let mut levels = vec![image.clone()];
    // Anti-aliasing before each reduction, as for a Gaussian pyramid.
    let sigma = 0.5 * (1.0 / (s.scale * s.scale) - 1.0).sqrt();
    loop {
        let last = levels.last().expect("one level at least");
        let w = (last.width as f32 * s.scale).round() as usize;
        let h = (last.height as f32 * s.scale).round() as usize;
        if w.min(h) < s.min_size {
            break;
        }
        let next = last.blur(sigma).resize(w, h);
        levels.push(next);
    }
    levels
}

fn upsample(flow: &Flow, width: usize, height: usize) -> Flow {
    let sx = width as f32 / flow.width as f32;
    let sy = height as f32 / flow.height as f32;
    let u = Plane {
        width: flow.width,
        height: flow.height,
        data: flow.u.clone(),
    }
    .resize(width, height);
    let v = Plane {
        width: flow.width,
        height: flow.height,
        data: flow.v.clone(),
    }
    .resize(width, height);
    Flow {
        width,
        height,
        u: u.data.into_iter().map(|x| x * sx).collect(),
        v: v.data.into_iter().map(|x| x * sy).collect(),
    }
}

/// Scratch planes for one level.
struct Work {
    bx: Plane,
    by: Plane,
    ax: Plane,
    ay: Plane,
    j11: Vec<f32>,
    j12: Vec<f32>,
    j22: Vec<f32>,
    j13: Vec<f32>,
    j23: Vec<f32>,
    j33: Vec<f32>,
    inside: Vec<bool>,
    psi_data: Vec<f32>,
    weight_right: Vec<f32>,
    weight_down: Vec<f32>,
    du: Vec<f32>,
    dv: Vec<f32>,
}

impl Work {
    fn new(w: usize, h: usize) -> Work {
        let n = w * h;
        Work {
            bx: Plane::new(w, h),
            by: Plane::new(w, h),
            ax: Plane::new(w, h),
            ay: Plane::new(w, h),
            j11: vec![0.0; n],
            j12: vec![0.0; n],
            j22: vec![0.0; n],
            j13: vec![0.0; n],
            j23: vec![0.0; n],
            j33: vec![0.0; n],
            inside: vec![false; n],
            psi_data: vec![0.0; n],
            weight_right: vec![0.0; n],
            weight_down: vec![0.0; n],
            du: vec![0.0; n],
            dv: vec![0.0; n],
        }
    }
}

/// Refines `flow` at one level: warp, linearize, solve for the increment, median-filter.
fn refine(a: &Plane, b: &Plane, flow: &mut Flow, s: &Settings, sweeps: usize) {
    let (w, h) = (a.width, a.height);
    let mut k = Work::new(w, h);
    a.gradients(&mut k.ax, &mut k.ay);
    b.gradients(&mut k.bx, &mut k.by);
    let mut filtered = Plane::new(w, h);
    for _ in 0..s.warps {
        linearize(a, b, flow, &mut k);
        k.du.iter_mut().for_each(|d| *d = 0.0);
        k.dv.iter_mut().for_each(|d| *d = 0.0);
        for _ in 0..s.outer {
            robust_weights(flow, &mut k, s.alpha, w, h);
            for _ in 0..sweeps {
                sor_sweep(flow, &mut k, s.omega, w, h);
            }
        }
        for i in 0..w * h {
            flow.u[i] += k.du[i];
            flow.v[i] += k.dv[i];
        }
        if s.median_radius > 0 {
            for component in [&mut flow.u, &mut flow.v] {
                let plane = Plane {
                    width: w,
                    height: h,
                    data: std::mem::take(component),
                };
                plane.median(s.median_radius, &mut filtered);
                *component = std::mem::replace(&mut filtered.data, plane.data);
            }
        }
    }
}

/// Warps B (and its gradients) by the current flow and fills the motion tensor
/// J = ∇₃I ∇₃Iᵀ of the linearized brightness constancy Ix·du + Iy·dv + It = 0.
fn linearize(a: &Plane, b: &Plane, flow: &Flow, k: &mut Work) {
    let (w, h) = (a.width, a.height);
    let (maxx, maxy) = ((w - 1) as f32, (h - 1) as f32);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let tx = x as f32 + flow.u[i];
            let ty = y as f32 + flow.v[i];
            let inside = (0.0..=maxx).contains(&tx) && (0.0..=maxy).contains(&ty);
            k.inside[i] = inside;
            let bw = b.bicubic(tx, ty);
            let ix = 0.5 * (k.ax.data[i] + k.bx.bilinear(tx, ty));
            let iy = 0.5 * (k.ay.data[i] + k.by.bilinear(tx, ty));
            let it = bw - a.data[i];
            k.j11[i] = ix * ix;
            k.j12[i] = ix * iy;
            k.j22[i] = iy * iy;
            k.j13[i] = ix * it;
            k.j23[i] = iy * it;
            k.j33[i] = it * it;
        }
    }
}

/// The lagged robust weights: ψ'(data residual²) per pixel and α·ψ'(|∇flow|²) per edge.
fn robust_weights(flow: &Flow, k: &mut Work, alpha: f32, w: usize, h: usize) {
    for i in 0..w * h {
        if !k.inside[i] {
            k.psi_data[i] = 0.0;
            continue;
        }
        let (du, dv) = (k.du[i], k.dv[i]);
        let r2 = k.j11[i] * du * du
            + 2.0 * k.j12[i] * du * dv
            + k.j22[i] * dv * dv
            + 2.0 * k.j13[i] * du
            + 2.0 * k.j23[i] * dv
            + k.j33[i];
        k.psi_data[i] = 1.0 / (r2.max(0.0) + EPS_DATA * EPS_DATA).sqrt();
    }
    // Smoothness diffusivity at each pixel from central differences of u+du and v+dv,
    // then averaged onto the edges to the right and below.
    let total = |c: &[f32], d: &[f32], i: usize| c[i] + d[i];
    let mut psi = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (l, r) = (
                if x > 0 { i - 1 } else { i },
                if x + 1 < w { i + 1 } else { i },
            );
            let (up, dn) = (
                if y > 0 { i - w } else { i },
                if y + 1 < h { i + w } else { i },
            );
            let ux = 0.5 * (total(&flow.u, &k.du, r) - total(&flow.u, &k.du, l));
            let uy = 0.5 * (total(&flow.u, &k.du, dn) - total(&flow.u, &k.du, up));
            let vx = 0.5 * (total(&flow.v, &k.dv, r) - total(&flow.v, &k.dv, l));
            let vy = 0.5 * (total(&flow.v, &k.dv, dn) - total(&flow.v, &k.dv, up));
            psi[i] = 1.0 / (ux * ux + uy * uy + vx * vx + vy * vy + EPS_SMOOTH * EPS_SMOOTH).sqrt();
        }
    }
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            k.weight_right[i] = if x + 1 < w {
                alpha * 0.5 * (psi[i] + psi[i + 1])
            } else {
                0.0
            };
            k.weight_down[i] = if y + 1 < h {
                alpha * 0.5 * (psi[i] + psi[i + w])
            } else {
                0.0
            };
        }
    }
}

/// One Gauss–Seidel sweep with over-relaxation of the linear system for (du, dv).
fn sor_sweep(flow: &Flow, k: &mut Work, omega: f32, w: usize, h: usize) {
    let (u, v) = (&flow.u, &flow.v);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (mut sw, mut su, mut sv) = (0.0f32, 0.0f32, 0.0f32);
            let mut neighbour = |j: usize, wt: f32, du: &[f32], dv: &[f32]| {
                sw += wt;
                su += wt * (u[j] + du[j] - u[i]);
                sv += wt * (v[j] + dv[j] - v[i]);
            };
            if x > 0 {
                neighbour(i - 1, k.weight_right[i - 1], &k.du, &k.dv);
            }
            if x + 1 < w {
                neighbour(i + 1, k.weight_right[i], &k.du, &k.dv);
            }
            if y > 0 {
                neighbour(i - w, k.weight_down[i - w], &k.du, &k.dv);
            }
            if y + 1 < h {
                neighbour(i + w, k.weight_down[i], &k.du, &k.dv);
            }
            let a = k.psi_data[i];
            let du_new = (su - a * (k.j13[i] + k.j12[i] * k.dv[i])) / (a * k.j11[i] + sw).max(1e-9);
            k.du[i] += omega * (du_new - k.du[i]);
            let dv_new = (sv - a * (k.j23[i] + k.j12[i] * k.du[i])) / (a * k.j22[i] + sw).max(1e-9);
            k.dv[i] += omega * (dv_new - k.dv[i]);
        }
    }
}
