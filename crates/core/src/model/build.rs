//! Building a model from its manifest: load the viseme images, then compute the flow of
//! every ordered pair in parallel (paper §3: correspondence computed automatically).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::manifest::EyesEntry;
use super::{Error, Eyes, FaceModel, Manifest, Viseme};
use crate::flow::{self, Flow, Plane, Rect, SparseFlow};

/// Told (pairs done, pairs in all) as the flows complete, from any thread.
pub type BuildProgress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Motion below a quarter pixel is stored as none: invisible in a frame, and it lets the
/// morph treat most of the face as still (at 640×480 the p→aa pair's moving pixels drop
/// from 69,540 to 41,129).
const STILL: f32 = 0.25;
/// A pixel whose luma differs from the first viseme's by more than this moves.
const CHANGED: f32 = 3.0 / 255.0;

pub fn build(manifest_path: &Path, progress: BuildProgress) -> Result<FaceModel, Error> {
    let manifest = Manifest::load(manifest_path)?;
    let paths = manifest.image_paths(manifest_path);
    let mut visemes = Vec::with_capacity(paths.len());
    for (entry, path) in manifest.visemes.iter().zip(&paths) {
        let name = path.display().to_string();
        let image = image::open(path)
            .map_err(|e| Error::Read(name.clone(), e.to_string()))?
            .to_rgb8();
        if let Some(first) = visemes.first() {
            let first: &Viseme = first;
            let (w0, h0) = first.image.dimensions();
            if image.dimensions() != (w0, h0) {
                return Err(Error::Size(name, image.width(), image.height(), w0, h0));
            }
        }
        visemes.push(Viseme::new(entry, image));
    }
    let lumas: Vec<Plane> = visemes.iter().map(|v| Plane::luma(&v.image)).collect();
    let (w0, h0) = visemes[0].image.dimensions();
    let eyes = match &manifest.eyes {
        Some(entry) => Some(eyes(entry, manifest_path, &lumas, (w0, h0))?),
        None => None,
    };
    let head = match manifest.head {
        Some(region) if !region.fits(w0, h0) => {
            return Err(Error::Invalid(format!(
                "the head region {} reaches outside the model's {w0}×{h0} images",
                region.describe()
            )));
        }
        Some(region) => Some(region.rect()),
        None => None,
    };
    let active = active_region(&lumas);
    let n = visemes.len();
    let total = n * (n - 1);
    let done = AtomicUsize::new(0);
    progress(0, total);
    let settings = flow::Settings::visemes();
    let flows: Vec<SparseFlow> = (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (from, to) = (k / n, k % n);
            let (w, h) = (lumas[0].width, lumas[0].height);
            if from == to || active.is_empty() {
                return SparseFlow::none(w, h);
            }
            let sparse = viseme_flow(&lumas[from], &lumas[to], active, &settings);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            sparse
        })
        .collect();
    Ok(FaceModel::new(
        manifest.name,
        manifest.description,
        visemes,
        flows,
        eyes,
        head,
    ))
}

/// The eye frames of `entry`, cut to their region, and the flows between neighbours (the
/// same flow as the visemes', §3). The region's ellipse must leave the mouth alone: there
/// the eyes' images would cover what the visemes draw.
fn eyes(
    entry: &EyesEntry,
    manifest_path: &Path,
    lumas: &[Plane],
    (w, h): (u32, u32),
) -> Result<Eyes, Error> {
    let region = entry.region;
    if !region.fits(w, h) {
        return Err(Error::Invalid(format!(
            "the eye region {} reaches outside the model's {w}×{h} images",
            region.describe()
        )));
    }
    let rect = region.rect();
    let (rw, rh) = (rect.width(), rect.height());
    let mask = super::extract::ellipse_mask(rw, rh, entry.feather);
    for y in 0..rh {
        for x in 0..rw {
            let i = (rect.y0 + y) * w as usize + rect.x0 + x;
            let moved = lumas[1..]
                .iter()
                .any(|l| (l.data[i] - lumas[0].data[i]).abs() > CHANGED);
            if moved && mask.data[y * rw + x] > 0.0 {
                return Err(Error::Invalid(format!(
                    "the eye region {} reaches the part of the face the visemes change (at {}, {}): keep it to the eyes and brows",
                    region.describe(),
                    rect.x0 + x,
                    rect.y0 + y
                )));
            }
        }
    }
    let dir = manifest_path.parent().unwrap_or(Path::new("."));
    let mut images: [Vec<u8>; 3] = Default::default();
    for (slot, file) in images.iter_mut().zip(entry.images()) {
        let path = dir.join(file);
        let name = path.display().to_string();
        if file.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: the eyes need three images, open, half and closed",
                manifest_path.display()
            )));
        }
        let image = image::open(&path)
            .map_err(|e| Error::Read(name.clone(), e.to_string()))?
            .to_rgb8();
        if image.dimensions() != (w, h) {
            return Err(Error::Size(name, image.width(), image.height(), w, h));
        }
        *slot = image::imageops::crop_imm(&image, region.x, region.y, region.width, region.height)
            .to_image()
            .into_raw();
    }
    let planes: Vec<Plane> = images
        .iter()
        .map(|raw| {
            let image = image::RgbImage::from_raw(rw as u32, rh as u32, raw.clone())
                .expect("a crop of the region's size");
            Plane::luma(&image)
        })
        .collect();
    let all = Rect {
        x0: 0,
        y0: 0,
        x1: rw,
        y1: rh,
    };
    let settings = flow::Settings::visemes();
    let flows = Eyes::PAIRS.map(|(a, b)| viseme_flow(&planes[a], &planes[b], all, &settings));
    Ok(Eyes {
        region: rect,
        feather: entry.feather,
        images,
        flows,
    })
}

/// The flow between two visemes as a model stores it: cut to the `active` region, and
/// without the motions too small to quantize.
pub fn viseme_flow(
    from: &Plane,
    to: &Plane,
    active: Rect,
    settings: &flow::Settings,
) -> SparseFlow {
    let mut dense = flow::compute(from, to, settings);
    clear_outside(&mut dense, active);
    SparseFlow::from_dense(&dense, STILL)
}

/// Where any viseme differs from the first, grown by 5 % of the image diagonal: outside
/// it every viseme is the same picture, so nothing there moves, and flows (which the
/// smoothness term spreads a little beyond the moving parts) are cut to it.
pub fn active_region(lumas: &[Plane]) -> Rect {
    let (w, h) = (lumas[0].width, lumas[0].height);
    let changed = |i: usize| {
        lumas[1..]
            .iter()
            .any(|other| (other.data[i] - lumas[0].data[i]).abs() > CHANGED)
    };
    let rect = Rect::bounding(w, h, changed);
    if rect.is_empty() {
        return rect;
    }
    let margin = (0.05 * ((w * w + h * h) as f32).sqrt()).ceil() as usize;
    rect.dilate(margin, w, h)
}

fn clear_outside(flow: &mut Flow, keep: Rect) {
    for y in 0..flow.height {
        for x in 0..flow.width {
            if x < keep.x0 || x >= keep.x1 || y < keep.y0 || y >= keep.y1 {
                flow.u[y * flow.width + x] = 0.0;
                flow.v[y * flow.width + x] = 0.0;
            }
        }
    }
}
