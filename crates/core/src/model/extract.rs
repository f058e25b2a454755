//! A model's visemes from a video of a face talking: the frame listed for each viseme is
//! aligned to a reference frame by a global transform fitted on the face outside the
//! mouth, and its lower face is blended onto the reference frame through a soft elliptical
//! mask. Everything outside the mouth is then the same picture in every viseme, so the
//! flows there are zero and the head and background stay still (as in Ezzat, Geiger and
//! Poggio's later work), while the mouth, jaw and cheeks are the camera's.
//!
//! The frame list (TOML), with coordinates in pixels of the video's frames:
//!
//! ```toml
//! name = "me"
//! reference = 120                                   # rest face: head, eyes, background
//! face = { x = 110, y = 60, width = 140, height = 120 }   # registration looks here…
//! mouth = { x = 150, y = 170, width = 70, height = 60 }   # …less this, which is blended
//! [[viseme]]
//! name = "p"
//! frame = 431
//! phonemes = ["p", "b", "m"]
//! reason = "lips pressed together before 'map'"
//! ```
//!
//! Optionally, before the first `[[viseme]]`, the head that head motion moves, and
//! anywhere an `[eyes]` table: the frames of a blink, aligned like the visemes and
//! blended over the reference through the ellipse in `region` (the open eyes are the
//! reference frame's):
//!
//! ```toml
//! head = { x = 95, y = 20, width = 195, height = 264 }
//! [eyes]
//! region = { x = 145, y = 112, width = 128, height = 60 }
//! half = 4483
//! closed = 4479
//! reason = "…"
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use image::{Rgb, RgbImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Error;
use super::manifest::{Manifest, Region};
use crate::flow::{self, Plane};
use crate::register::{self, Affine, Motion};

/// The frames a model is made of, and how to prepare them.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameList {
    pub name: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// The frame every viseme is aligned to; its head, eyes and background are every
    /// viseme's.
    pub reference: usize,
    /// The transform fitted to align each frame.
    #[serde(default = "default_motion")]
    pub motion: Motion,
    /// The region registration looks at (the mouth region is left out of it).
    pub face: Region,
    /// The lower face taken from each viseme's frame: the ellipse inscribed in this region.
    pub mouth: Region,
    /// Width of the mouth mask's soft edge, in pixels.
    #[serde(default = "default_feather")]
    pub feather: f32,
    /// The part of the frame the model shows (default: all of it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop: Option<Region>,
    /// The model's image size (default: the crop's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<Size>,
    /// The head, which head motion moves inside the ellipse inscribed in it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head: Option<Region>,
    #[serde(rename = "viseme")]
    pub visemes: Vec<FrameViseme>,
    /// The frames of a blink.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eyes: Option<FrameEyes>,
}

/// A blink's frames: the eyes half-closed and closed (open is the reference frame's).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameEyes {
    /// The eyes and brows: the ellipse inscribed in it is blended.
    pub region: Region,
    /// Width of the ellipse's soft edge, in pixels.
    #[serde(default = "default_eye_feather")]
    pub feather: f32,
    pub half: usize,
    pub closed: usize,
    /// Why these frames.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub reason: String,
}

fn default_eye_feather() -> f32 {
    6.0
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameViseme {
    pub name: String,
    /// The frame's number, counting from 0 (as `miketalk video sheet` labels them).
    pub frame: usize,
    /// Paper labels (Figure 1), `sil` for silence.
    pub phonemes: Vec<String>,
    /// Why this frame: what a reader checks when they look at it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Size {
    pub width: u32,
    pub height: u32,
}

fn default_motion() -> Motion {
    Motion::Similarity
}

fn default_feather() -> f32 {
    10.0
}

impl Region {
    pub(crate) fn fits(&self, width: u32, height: u32) -> bool {
        self.width > 0
            && self.height > 0
            && u64::from(self.x) + u64::from(self.width) <= u64::from(width)
            && u64::from(self.y) + u64::from(self.height) <= u64::from(height)
    }

    pub(crate) fn describe(&self) -> String {
        format!("{}×{} at ({}, {})", self.width, self.height, self.x, self.y)
    }

    /// The region as pixel bounds.
    pub fn rect(&self) -> crate::flow::Rect {
        crate::flow::Rect {
            x0: self.x as usize,
            y0: self.y as usize,
            x1: (self.x + self.width) as usize,
            y1: (self.y + self.height) as usize,
        }
    }
}

impl FrameList {
    pub fn load(path: &Path) -> Result<FrameList, Error> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::Read(name.clone(), e.to_string()))?;
        let list: FrameList = toml::from_str(&text).map_err(|e| {
            Error::Invalid(format!("{name} is not a valid frame list: {}", e.message()))
        })?;
        list.check().map_err(|e| match e {
            Error::Invalid(m) => Error::Invalid(format!("{name}: {m}")),
            e => e,
        })?;
        Ok(list)
    }

    /// What can be checked before the video is opened: the manifest's rules, names that
    /// make safe file names, the feather and the size.
    pub fn check(&self) -> Result<(), Error> {
        if let Some(v) = self.visemes.iter().find(|v| {
            !v.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '@')
        }) {
            return Err(Error::Invalid(format!(
                "viseme name {:?} would not make a file name: use letters, digits, _, - and @",
                v.name
            )));
        }
        self.manifest().validate()?;
        if !(1.0..=64.0).contains(&self.feather) {
            return Err(Error::Invalid(format!(
                "feather is {} px; it must be from 1 to 64",
                self.feather
            )));
        }
        if let Some(size) = self.size {
            check_size(size)?;
        }
        Ok(())
    }

    /// The manifest of the images [`extract`] writes, its regions in the video's pixels.
    pub fn manifest(&self) -> Manifest {
        let mut manifest = Manifest::with_png_images(
            &self.name,
            &self.description,
            self.visemes
                .iter()
                .map(|v| (v.name.as_str(), v.phonemes.as_slice())),
        );
        manifest.head = self.head;
        manifest.eyes = self.eyes.as_ref().map(|e| super::manifest::EyesEntry {
            region: e.region,
            feather: e.feather,
            open: EYE_IMAGES[0].into(),
            half: EYE_IMAGES[1].into(),
            closed: EYE_IMAGES[2].into(),
        });
        manifest
    }

    /// The manifest with its regions in the pixels of the images, for frames `width` ×
    /// `height`.
    fn output_manifest(&self, width: u32, height: u32) -> Manifest {
        let (crop, size) = (self.crop(width, height), self.output_size(width, height));
        let map = |r: Region| {
            let (sx, sy) = (
                f64::from(size.width) / f64::from(crop.width),
                f64::from(size.height) / f64::from(crop.height),
            );
            let x0 = (f64::from(r.x.saturating_sub(crop.x)) * sx).floor() as u32;
            let y0 = (f64::from(r.y.saturating_sub(crop.y)) * sy).floor() as u32;
            let x1 =
                (f64::from((r.x + r.width).min(crop.x + crop.width) - crop.x) * sx).ceil() as u32;
            let y1 =
                (f64::from((r.y + r.height).min(crop.y + crop.height) - crop.y) * sy).ceil() as u32;
            Region {
                x: x0,
                y: y0,
                width: x1.min(size.width).saturating_sub(x0),
                height: y1.min(size.height).saturating_sub(y0),
            }
        };
        let mut manifest = self.manifest();
        manifest.head = manifest.head.map(map);
        if let Some(eyes) = &mut manifest.eyes {
            eyes.region = map(eyes.region);
            eyes.feather = (eyes.feather * size.width as f32 / crop.width as f32).clamp(1.0, 64.0);
        }
        manifest
    }

    /// Checks the regions against the video's frame size.
    fn check_regions(&self, width: u32, height: u32) -> Result<(), Error> {
        let mut named = vec![("face", self.face), ("mouth", self.mouth)];
        if let Some(crop) = self.crop {
            named.push(("crop", crop));
        }
        if let Some(head) = self.head {
            named.push(("head", head));
        }
        if let Some(eyes) = &self.eyes {
            named.push(("eye", eyes.region));
        }
        for (what, region) in named {
            if !region.fits(width, height) {
                return Err(Error::Invalid(format!(
                    "the {what} region {} is empty or reaches outside the video's {width}×{height} frames",
                    region.describe()
                )));
            }
        }
        check_size(self.output_size(width, height))
    }

    /// The part of the frames kept, and the images' size.
    fn crop(&self, width: u32, height: u32) -> Region {
        self.crop.unwrap_or(Region {
            x: 0,
            y: 0,
            width,
            height,
        })
    }

    fn output_size(&self, width: u32, height: u32) -> Size {
        let crop = self.crop(width, height);
        self.size.unwrap_or(Size {
            width: crop.width,
            height: crop.height,
        })
    }
}

fn check_size(size: Size) -> Result<(), Error> {
    if size.width < 16 || size.height < 16 || size.width > 4096 || size.height > 4096 {
        return Err(Error::Invalid(format!(
            "the size {}×{} is out of range: each side from 16 to 4096 pixels",
            size.width, size.height
        )));
    }
    Ok(())
}

/// How one viseme's frame was prepared.
#[derive(Debug, Clone)]
pub struct FrameReport {
    pub viseme: String,
    pub frame: usize,
    /// Where the centre of the face region moved, in pixels (frame − reference).
    pub shift: (f64, f64),
    /// Maps reference coordinates into the frame.
    pub transform: Affine,
    /// Grey-level RMS difference from the reference over the registration region, before
    /// and after alignment.
    pub rms_before: f32,
    pub rms_after: f32,
    /// The motion left between the aligned frame and the reference over the registration
    /// region (median optical-flow magnitude, pixels): the registration residual.
    pub residual: f32,
    /// Grey-level RMS difference between the aligned frame and the reference along the
    /// mask's soft edge, after colour matching: how visible a seam could be.
    pub seam: f32,
}

/// The eye frames' images, open, half and closed, as [`extract`] names them.
pub const EYE_IMAGES: [&str; 3] = ["eyes-open.png", "eyes-half.png", "eyes-closed.png"];

/// Told (frames done, frames in all).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Decodes `video`, prepares the frame of each viseme in `list` and writes the images and
/// their `manifest.toml` into `dir`, with `registration.tsv` (one line per viseme), and
/// the eye frames with `eyes.tsv` when the list has them. Returns the manifest's path and
/// the reports, the visemes' then the eye frames'.
pub fn extract(
    list: &FrameList,
    video: &Path,
    dir: &Path,
    progress: Progress,
) -> Result<(PathBuf, Vec<FrameReport>), Error> {
    list.check()?;
    let werr = |p: &Path, e: String| Error::Write(p.display().to_string(), e);
    // The folder first: a bad output path fails before the work, not after.
    std::fs::create_dir_all(dir).map_err(|e| werr(dir, e.to_string()))?;
    let mut wanted = vec![list.reference];
    wanted.extend(list.visemes.iter().map(|v| v.frame));
    if let Some(eyes) = &list.eyes {
        wanted.extend([eyes.half, eyes.closed]);
    }
    let frames = crate::video::read_frames(video, &wanted)?;
    let base = &frames[0];
    let (w, h) = base.dimensions();
    if let Some((frame, image)) = wanted
        .iter()
        .zip(&frames)
        .find(|(_, f)| f.dimensions() != (w, h))
    {
        return Err(Error::Invalid(format!(
            "frame {frame} is {}×{} but the reference frame is {w}×{h}: the video changes size",
            image.width(),
            image.height()
        )));
    }
    list.check_regions(w, h)?;
    let face_centre = (
        f64::from(list.face.x) + f64::from(list.face.width) / 2.0,
        f64::from(list.face.y) + f64::from(list.face.height) / 2.0,
    );

    let reference = Plane::luma(base);
    let mask = mouth_mask(w as usize, h as usize, &list.mouth, list.feather);
    let weight = registration_weight(
        w as usize,
        h as usize,
        &list.face,
        &list.mouth,
        list.feather,
    );
    if weight.data.iter().filter(|&&wt| wt > 0.0).count() < 64 {
        return Err(Error::Invalid(format!(
            "the face region {} leaves almost nothing outside the mouth to align on: give it the brows, eyes and nose",
            list.face.describe()
        )));
    }
    let ring = soft_edge(&mask);
    let stage = Stage {
        base,
        reference: &reference,
        weight: &weight,
        face_centre,
    };

    let done = AtomicUsize::new(0);
    let total = list.visemes.len();
    progress(0, total);
    let mut prepared: Vec<(RgbImage, FrameReport)> = list
        .visemes
        .par_iter()
        .zip(&frames[1..])
        .map(|(viseme, frame)| -> Result<(RgbImage, FrameReport), Error> {
            let luma = Plane::luma(frame);
            let fit = if viseme.frame == list.reference {
                register::Registration {
                    transform: Affine::IDENTITY,
                    gain: 1.0,
                    bias: 0.0,
                    rms_before: 0.0,
                    rms_after: 0.0,
                }
            } else {
                register::register(&reference, &luma, &weight, list.motion)
            };
            let scale = fit.transform.scale();
            if !(0.8..=1.25).contains(&scale) || fit.rms_after > fit.rms_before + 1.0 {
                return Err(Error::Invalid(format!(
                    "frame {} (viseme {}) does not align with the reference frame {} (scale {scale:.2}, grey RMS {:.1} → {:.1}): choose a frame with the head nearer the reference's pose, or check the face region",
                    viseme.frame, viseme.name, list.reference, fit.rms_before, fit.rms_after
                )));
            }
            let prepared = stage.blend(frame, &fit, &mask, &ring, &viseme.name, viseme.frame);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            Ok(prepared)
        })
        .collect::<Result<_, _>>()?;
    if let Some(eyes) = &list.eyes {
        let n = list.visemes.len() + 1;
        let frames = &frames[n..];
        prepared.push((
            base.clone(),
            FrameReport {
                viseme: "eyes-open".into(),
                frame: list.reference,
                shift: (0.0, 0.0),
                transform: Affine::IDENTITY,
                rms_before: 0.0,
                rms_after: 0.0,
                residual: 0.0,
                seam: 0.0,
            },
        ));
        let eye_mask = mouth_mask(w as usize, h as usize, &eyes.region, eyes.feather);
        let eye_ring = soft_edge(&eye_mask);
        for (name, (number, frame)) in EYE_IMAGES[1..]
            .iter()
            .zip([eyes.half, eyes.closed].into_iter().zip(frames))
        {
            let fit = register::register(&reference, &Plane::luma(frame), &weight, list.motion);
            let name = name.trim_end_matches(".png");
            prepared.push(stage.blend(frame, &fit, &eye_mask, &eye_ring, name, number));
        }
    }

    let (crop, size) = (list.crop(w, h), list.output_size(w, h));
    let mut reports = Vec::with_capacity(prepared.len());
    for (image, report) in prepared {
        let cut =
            image::imageops::crop_imm(&image, crop.x, crop.y, crop.width, crop.height).to_image();
        let out = if (size.width, size.height) == cut.dimensions() {
            cut
        } else {
            image::imageops::resize(
                &cut,
                size.width,
                size.height,
                image::imageops::FilterType::CatmullRom,
            )
        };
        let path = dir.join(format!("{}.png", report.viseme));
        out.save(&path).map_err(|e| werr(&path, e.to_string()))?;
        reports.push(report);
    }
    let manifest = dir.join("manifest.toml");
    let text =
        toml::to_string(&list.output_manifest(w, h)).map_err(|e| werr(&manifest, e.to_string()))?;
    std::fs::write(&manifest, text).map_err(|e| werr(&manifest, e.to_string()))?;
    // One line per viseme in registration.tsv, the eye frames' in eyes.tsv.
    let (of_visemes, of_eyes) = reports.split_at(list.visemes.len());
    let table = dir.join("registration.tsv");
    std::fs::write(&table, report_table(of_visemes)).map_err(|e| werr(&table, e.to_string()))?;
    if !of_eyes.is_empty() {
        let table = dir.join("eyes.tsv");
        std::fs::write(&table, report_table(of_eyes)).map_err(|e| werr(&table, e.to_string()))?;
    }
    Ok((manifest, reports))
}

/// The head's pose in one frame: where the registration puts the face region's centre
/// (pixels, frame − reference) and the rotation, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadPose {
    pub frame: usize,
    pub dx: f64,
    pub dy: f64,
    pub degrees: f64,
}

/// The head's pose in every frame of `frames` of `video`: each frame registered onto the
/// list's reference frame as `extract` registers the visemes (the face region less the
/// mouth). What a real talker's head does, which head motion imitates.
pub fn head_poses(
    list: &FrameList,
    video: &Path,
    frames: std::ops::Range<usize>,
    progress: Progress,
) -> Result<Vec<HeadPose>, Error> {
    let base = crate::video::read_frames(video, &[list.reference])?.remove(0);
    let (w, h) = base.dimensions();
    list.check_regions(w, h)?;
    let reference = Plane::luma(&base);
    let weight = registration_weight(
        w as usize,
        h as usize,
        &list.face,
        &list.mouth,
        list.feather,
    );
    let centre = (
        f64::from(list.face.x) + f64::from(list.face.width) / 2.0,
        f64::from(list.face.y) + f64::from(list.face.height) / 2.0,
    );
    let total = frames.len();
    let mut poses = Vec::with_capacity(total.min(1 << 16));
    let mut batch: Vec<(usize, Plane)> = Vec::new();
    let run = |batch: &mut Vec<(usize, Plane)>, poses: &mut Vec<HeadPose>| {
        let fitted: Vec<HeadPose> = batch
            .par_iter()
            .map(|(frame, luma)| {
                let t = register::register(&reference, luma, &weight, list.motion).transform;
                let moved = t.apply(centre.0, centre.1);
                HeadPose {
                    frame: *frame,
                    dx: moved.0 - centre.0,
                    dy: moved.1 - centre.1,
                    degrees: t.rotation_degrees(),
                }
            })
            .collect();
        poses.extend(fitted);
        batch.clear();
        progress(poses.len(), total);
    };
    for frame in crate::video::Frames::open(video)? {
        let (index, image) = frame?;
        if index >= frames.end {
            break;
        }
        if index >= frames.start {
            batch.push((index, Plane::luma(&image)));
        }
        if batch.len() >= 64 {
            run(&mut batch, &mut poses);
        }
    }
    run(&mut batch, &mut poses);
    Ok(poses)
}

/// The reports as a table with a header line, tab-separated.
pub fn report_table(reports: &[FrameReport]) -> String {
    let mut out = String::from(
        "viseme\tframe\tshift_x\tshift_y\tscale\trotation_deg\trms_before\trms_after\tresidual_px\tseam\n",
    );
    for r in reports {
        let (dx, dy) = r.shift;
        out.push_str(&format!(
            "{}\t{}\t{dx:.2}\t{dy:.2}\t{:.4}\t{:.2}\t{:.2}\t{:.2}\t{:.3}\t{:.2}\n",
            r.viseme,
            r.frame,
            r.transform.scale(),
            r.transform.rotation_degrees(),
            r.rms_before,
            r.rms_after,
            r.residual,
            r.seam
        ));
    }
    out
}

/// 1 inside the ellipse inscribed in `region`, falling smoothly to 0 at its edge over
/// `feather` pixels.
pub fn mouth_mask(width: usize, height: usize, region: &Region, feather: f32) -> Plane {
    let (rx, ry) = (region.width as f32 / 2.0, region.height as f32 / 2.0);
    let (cx, cy) = (region.x as f32 + rx, region.y as f32 + ry);
    let mut mask = Plane::new(width, height);
    for y in 0..height {
        for x in 0..width {
            let (px, py) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            let rho = ((px / rx).powi(2) + (py / ry).powi(2)).sqrt();
            // Pixels inside the edge, along the ray from the centre: the ellipse's radius
            // that way is d / ρ.
            let d = px.hypot(py);
            let inside = if rho > 0.0 { d / rho - d } else { f32::MAX };
            mask.data[y * width + x] = if feather <= 0.0 {
                f32::from(inside >= 0.0)
            } else {
                let t = (inside / feather).clamp(0.0, 1.0);
                t * t * (3.0 - 2.0 * t)
            };
        }
    }
    mask
}

/// 1 inside the ellipse inscribed in a `width`×`height` image, 0 at its edge, soft over
/// `feather` pixels: the eyes' and the head's masks.
pub fn ellipse_mask(width: usize, height: usize, feather: f32) -> Plane {
    let all = Region {
        x: 0,
        y: 0,
        width: width as u32,
        height: height as u32,
    };
    mouth_mask(width, height, &all, feather)
}

/// The face region, less the mouth's ellipse grown by a feather's width (and at least 2
/// px) each way.
pub fn registration_weight(
    width: usize,
    height: usize,
    face: &Region,
    mouth: &Region,
    feather: f32,
) -> Plane {
    let grow = feather.ceil().max(2.0) as u32;
    let around = Region {
        x: mouth.x.saturating_sub(grow),
        y: mouth.y.saturating_sub(grow),
        width: mouth.width + 2 * grow,
        height: mouth.height + 2 * grow,
    };
    let left_out = mouth_mask(width, height, &around, 0.0);
    let mut weight = Plane::new(width, height);
    for y in face.y as usize..(face.y + face.height) as usize {
        for x in face.x as usize..(face.x + face.width) as usize {
            if left_out.data[y * width + x] == 0.0 {
                weight.data[y * width + x] = 1.0;
            }
        }
    }
    weight
}

/// The frame seen through `t`: out(x) = frame(t(x)), Catmull–Rom per channel, borders
/// clamped.
pub fn warp_rgb(frame: &RgbImage, t: &Affine) -> RgbImage {
    let planes: Vec<Plane> = (0..3)
        .map(|c| Plane {
            width: frame.width() as usize,
            height: frame.height() as usize,
            data: frame.pixels().map(|p| f32::from(p[c])).collect(),
        })
        .collect();
    RgbImage::from_fn(frame.width(), frame.height(), |x, y| {
        let (sx, sy) = t.apply(f64::from(x), f64::from(y));
        let (sx, sy) = (sx as f32, sy as f32);
        let at = |c: usize| planes[c].bicubic(sx, sy).round().clamp(0.0, 255.0) as u8;
        Rgb([at(0), at(1), at(2)])
    })
}

/// Corrects the light of `aligned` to the base frame's: exposure drifts over a recording,
/// and a turned head catches the light differently from one side to the other. For each
/// channel a gain field g₀ + g₁x + g₂y + g₃x² + g₄xy + g₅y² is fitted to the ratios
/// base / aligned at the pixels of the mask that are skin in both frames (see [`Skin`]):
/// not lips, teeth, the mouth's inside, stubble's shadows or the background, which differ
/// between visemes and would make each viseme's skin a different tone. The fit is robust:
/// least squares, then twice again without the ratios farther than 2.5 robust deviations
/// (1.4826 × the median absolute residual) from the last fit, where the two frames show
/// different things (a chin that moved down, a fold of a smile). The skin all around
/// the mouth holds the field, so the lips and the mouth between are interpolated.
fn match_colour(aligned: &mut RgbImage, base: &RgbImage, mask: &Plane) {
    let w = aligned.width() as usize;
    // Coordinates about the mask's centre, in units of its larger half-size, so the
    // field's terms are of one size.
    let (mut cx, mut cy, mut n, mut extent) =
        (0.0f64, 0.0f64, 0.0f64, (usize::MAX, 0, usize::MAX, 0));
    for (i, &m) in mask.data.iter().enumerate() {
        if m > 0.0 {
            let (x, y) = (i % w, i / w);
            (cx, cy, n) = (cx + x as f64, cy + y as f64, n + 1.0);
            extent = (
                extent.0.min(x),
                extent.1.max(x),
                extent.2.min(y),
                extent.3.max(y),
            );
        }
    }
    if n == 0.0 {
        return;
    }
    let (cx, cy) = (cx / n, cy / n);
    let scale = ((extent.1 - extent.0).max(extent.3 - extent.2) as f64 / 2.0).max(1.0);
    let at = |i: usize| (((i % w) as f64 - cx) / scale, ((i / w) as f64 - cy) / scale);
    let (skin_base, skin_aligned) = (Skin::of(base, mask), Skin::of(aligned, mask));
    let mut samples: [Vec<(f64, f64, f64)>; 3] = Default::default();
    let mut at_pixel = Vec::new();
    for (i, ((a, b), &m)) in aligned
        .pixels()
        .zip(base.pixels())
        .zip(&mask.data)
        .enumerate()
    {
        if m <= 0.0 || !skin_base.holds(b) || !skin_aligned.holds(a) {
            continue;
        }
        let (x, y) = at(i);
        at_pixel.push(i);
        for (c, s) in samples.iter_mut().enumerate() {
            s.push((x, y, f64::from(b[c]) / f64::from(a[c])));
        }
    }
    let h = aligned.height() as usize;
    let fits: Vec<([f64; FIELD_TERMS], Plane)> = samples
        .iter()
        .map(|s| {
            let (fit, spread) = fit_field(s);
            // What the smooth field leaves, near where it was measured: the residuals of
            // the kept samples, averaged over a Gaussian window (normalised convolution),
            // and faded to nothing where there were few samples (the lips, the mouth).
            let (mut sum, mut weight) = (Plane::new(w, h), Plane::new(w, h));
            for (s, &i) in s.iter().zip(&at_pixel) {
                let r = s.2 - field_at(&fit, s.0, s.1);
                if r.abs() <= 2.5 * spread {
                    sum.data[i] = r as f32;
                    weight.data[i] = 1.0;
                }
            }
            let (sum, weight) = (sum.blur(LOCAL_SIGMA), weight.blur(LOCAL_SIGMA));
            let mut local = Plane::new(w, h);
            for (l, (s, wt)) in local.data.iter_mut().zip(sum.data.iter().zip(&weight.data)) {
                *l = s / (wt + 0.1);
            }
            (fit, local)
        })
        .collect();
    for (i, p) in aligned.pixels_mut().enumerate() {
        if mask.data[i] <= 0.0 {
            continue;
        }
        let (x, y) = at(i);
        for (c, (g, local)) in fits.iter().enumerate() {
            let gain = (field_at(g, x, y) + f64::from(local.data[i])).clamp(0.7, 1.4);
            p[c] = (f64::from(p[c]) * gain).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// The skin of one frame inside a mask: the median chromaticity (r, g over r + g + b) and
/// brightness of the mask's pixels, which are mostly skin, with their spread. A pixel is
/// skin when its chromaticity is within 2.5 robust deviations of the median (lips are
/// redder, teeth and the background less red) and its brightness between 0.6 and 1.6 times
/// the median (the mouth's inside and shadows are darker, glints brighter). Each frame is
/// judged by its own median, so a frame filmed under other light is judged fairly.
struct Skin {
    r: f32,
    g: f32,
    spread_r: f32,
    spread_g: f32,
    sum: f32,
}

impl Skin {
    fn of(image: &RgbImage, mask: &Plane) -> Skin {
        let (mut rs, mut gs, mut sums) = (Vec::new(), Vec::new(), Vec::new());
        for (p, &m) in image.pixels().zip(&mask.data) {
            if m > 0.0 {
                let sum = p.0.iter().map(|&v| f32::from(v)).sum::<f32>().max(1.0);
                rs.push(f32::from(p[0]) / sum);
                gs.push(f32::from(p[1]) / sum);
                sums.push(sum);
            }
        }
        let spread = |values: &[f32], centre: f32| {
            let mut d: Vec<f32> = values.iter().map(|v| (v - centre).abs()).collect();
            (1.4826 * register::median(&mut d).unwrap_or(0.0)).max(0.004)
        };
        let r = register::median(&mut rs.clone()).unwrap_or(1.0 / 3.0);
        let g = register::median(&mut gs.clone()).unwrap_or(1.0 / 3.0);
        Skin {
            r,
            g,
            spread_r: spread(&rs, r),
            spread_g: spread(&gs, g),
            sum: register::median(&mut sums).unwrap_or(0.0),
        }
    }

    fn holds(&self, p: &Rgb<u8>) -> bool {
        if p.0.iter().any(|&v| v < 16) {
            return false;
        }
        let sum = p.0.iter().map(|&v| f32::from(v)).sum::<f32>();
        let (r, g) = (f32::from(p[0]) / sum, f32::from(p[1]) / sum);
        (r - self.r).abs() <= 2.5 * self.spread_r
            && (g - self.g).abs() <= 2.5 * self.spread_g
            && (0.6 * self.sum..=1.6 * self.sum).contains(&sum)
    }
}

const FIELD_TERMS: usize = 6;

/// The Gaussian window, pixels, over which the residuals of the smooth light field are
/// averaged into the local correction.
const LOCAL_SIGMA: f32 = 6.0;

fn field_terms(x: f64, y: f64) -> [f64; FIELD_TERMS] {
    [1.0, x, y, x * x, x * y, y * y]
}

fn field_at(g: &[f64; FIELD_TERMS], x: f64, y: f64) -> f64 {
    field_terms(x, y).iter().zip(g).map(|(t, g)| t * g).sum()
}

/// The field fitting the samples (x, y, value), robustly (see [`match_colour`]), and the
/// robust deviation of the samples from it; a constant 1 when there are too few.
fn fit_field(samples: &[(f64, f64, f64)]) -> ([f64; FIELD_TERMS], f64) {
    let solve = |keep: &dyn Fn(&(f64, f64, f64)) -> bool| -> Option<[f64; FIELD_TERMS]> {
        let (mut ata, mut atb) = ([[0.0f64; 8]; 8], [0.0f64; 8]);
        let mut n = 0;
        for s in samples.iter().filter(|s| keep(s)) {
            let row = field_terms(s.0, s.1);
            for (i, ri) in row.iter().enumerate() {
                for (j, rj) in row.iter().enumerate() {
                    ata[i][j] += ri * rj;
                }
                atb[i] += ri * s.2;
            }
            n += 1;
        }
        if n < 64 {
            return None;
        }
        let g = crate::register::solve(&mut ata, &mut atb, FIELD_TERMS)?;
        let mut out = [0.0; FIELD_TERMS];
        out.copy_from_slice(&g[..FIELD_TERMS]);
        Some(out)
    };
    let mut unit = [0.0; FIELD_TERMS];
    unit[0] = 1.0;
    let Some(mut fit) = solve(&|_| true) else {
        return (unit, 0.0);
    };
    let spread = |fit: &[f64; FIELD_TERMS]| {
        let mut residuals: Vec<f32> = samples
            .iter()
            .map(|s| (s.2 - field_at(fit, s.0, s.1)).abs() as f32)
            .collect();
        (1.4826 * f64::from(register::median(&mut residuals).unwrap_or(0.0))).max(1e-3)
    };
    for _ in 0..2 {
        let (last, limit) = (fit, 2.5 * spread(&fit));
        match solve(&|s| (s.2 - field_at(&last, s.0, s.1)).abs() <= limit) {
            Some(next) => fit = next,
            None => break,
        }
    }
    (fit, spread(&fit))
}

fn seam_rms(aligned: &RgbImage, base: &RgbImage, ring: &[bool]) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((a, b), &on) in aligned.pixels().zip(base.pixels()).zip(ring) {
        if on {
            for c in 0..3 {
                sum += (f64::from(a[c]) - f64::from(b[c])).powi(2);
            }
            n += 3;
        }
    }
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt() as f32
    }
}

/// The median optical-flow magnitude from the reference to `aligned` over `weight`: the
/// median, because where the face itself changed (a blink, a smile's cheek) the flow is
/// no measure of the registration.
fn residual_motion(reference: &Plane, aligned: &Plane, weight: &Plane) -> f32 {
    let f = flow::compute(reference, aligned, &flow::Settings::default());
    let mut magnitudes: Vec<f32> = weight
        .data
        .iter()
        .enumerate()
        .filter(|&(_, &wt)| wt > 0.0)
        .map(|(i, _)| f.u[i].hypot(f.v[i]))
        .collect();
    register::median(&mut magnitudes).unwrap_or(0.0)
}

/// base·(1 − mask) + aligned·mask.
/// The pixels of `mask` on its soft edge, where a blend's seam shows.
fn soft_edge(mask: &Plane) -> Vec<bool> {
    mask.data.iter().map(|&m| m > 0.0 && m < 1.0).collect()
}

/// What every frame of a model is aligned and blended onto: the reference frame (its
/// colour and its grey levels), the registration's weights and the face's centre.
struct Stage<'a> {
    base: &'a RgbImage,
    reference: &'a Plane,
    weight: &'a Plane,
    face_centre: (f64, f64),
}

impl Stage<'_> {
    /// `frame` aligned by `fit`, colour-matched and blended over the reference through
    /// `mask` (`ring`, its soft edge), with what its registration measured.
    fn blend(
        &self,
        frame: &RgbImage,
        fit: &register::Registration,
        mask: &Plane,
        ring: &[bool],
        name: &str,
        number: usize,
    ) -> (RgbImage, FrameReport) {
        let mut aligned = warp_rgb(frame, &fit.transform);
        let residual = residual_motion(self.reference, &Plane::luma(&aligned), self.weight);
        match_colour(&mut aligned, self.base, mask);
        let seam = seam_rms(&aligned, self.base, ring);
        let (cx, cy) = self.face_centre;
        let moved = fit.transform.apply(cx, cy);
        let report = FrameReport {
            viseme: name.to_owned(),
            frame: number,
            shift: (moved.0 - cx, moved.1 - cy),
            transform: fit.transform,
            rms_before: fit.rms_before,
            rms_after: fit.rms_after,
            residual,
            seam,
        };
        (composite(self.base, &aligned, mask), report)
    }
}

fn composite(base: &RgbImage, aligned: &RgbImage, mask: &Plane) -> RgbImage {
    let mut out = base.clone();
    for ((o, a), &m) in out.pixels_mut().zip(aligned.pixels()).zip(&mask.data) {
        if m > 0.0 {
            for c in 0..3 {
                let v = f32::from(o[c]) + m * (f32::from(a[c]) - f32::from(o[c]));
                o[c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_is_one_inside_zero_outside_and_soft_between() {
        let region = Region {
            x: 20,
            y: 10,
            width: 40,
            height: 20,
        };
        let m = mouth_mask(80, 40, &region, 4.0);
        assert_eq!(m.at(40, 20), 1.0);
        assert_eq!(m.at(2, 2), 0.0);
        assert_eq!(m.at(19, 20), 0.0);
        // Along the horizontal axis the edge spans 4 px inside the ellipse.
        let edge: Vec<f32> = (20..30).map(|x| m.at(x, 20)).collect();
        assert!(edge.windows(2).all(|p| p[0] <= p[1]), "{edge:?}");
        assert!(edge[1] > 0.0 && edge[1] < 1.0, "{edge:?}");
        assert_eq!(edge[5], 1.0, "{edge:?}");
    }

    #[test]
    fn registration_leaves_out_the_mouth_and_its_edge() {
        let face = Region {
            x: 0,
            y: 0,
            width: 80,
            height: 40,
        };
        let mouth = Region {
            x: 20,
            y: 10,
            width: 40,
            height: 20,
        };
        let mask = mouth_mask(80, 40, &mouth, 4.0);
        let weight = registration_weight(80, 40, &face, &mouth, 4.0);
        for (i, (&wt, &m)) in weight.data.iter().zip(&mask.data).enumerate() {
            assert!(!(wt > 0.0 && m > 0.0), "pixel {i} is in both");
        }
        assert_eq!(weight.at(2, 2), 1.0);
        assert_eq!(weight.at(18, 20), 0.0);
    }

    #[test]
    fn the_frame_list_is_checked() {
        let text = r#"
            name = "t"
            reference = 0
            face = { x = 0, y = 0, width = 10, height = 10 }
            mouth = { x = 2, y = 2, width = 4, height = 4 }
            viseme = []
        "#;
        let list: FrameList = toml::from_str(text).unwrap();
        assert_eq!(list.motion, Motion::Similarity);
        assert!(list.manifest().validate().is_err());
        assert!(list.check_regions(32, 32).is_ok());
        let err = list.check_regions(8, 8).unwrap_err().to_string();
        assert!(err.contains("face region 10×10 at (0, 0)"), "{err}");
        // A frame (or crop) smaller than 16 px would make images too small for a model.
        let err = list.check_regions(12, 12).unwrap_err().to_string();
        assert!(err.contains("size 12×12 is out of range"), "{err}");
        let mut named = list.clone();
        named.visemes.push(FrameViseme {
            name: "../up".into(),
            frame: 0,
            phonemes: vec!["sil".into()],
            reason: String::new(),
        });
        let err = named.check().unwrap_err().to_string();
        assert!(err.contains("would not make a file name"), "{err}");
        assert!(
            toml::from_str::<FrameList>(&text.replace("viseme = []", "colour = 1\nviseme = []"))
                .is_err()
        );
    }
}
