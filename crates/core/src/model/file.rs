//! The model file: one read, a versioned header, a CRC-32 over everything, images as raw
//! RGB, and each flow quantized to 1/32 px in i16 over its bounding box only.
//!
//! ```text
//! "MIKETALK" · version u32 · width u32 · height u32 · manifest length u32 · manifest (TOML)
//! per viseme: RGB bytes (width × height × 3)
//! per ordered pair (from, to), from ≠ to: x0 y0 x1 y1 (u16 each) · u plane · v plane (i16)
//! if the manifest has [eyes]: open, half, closed (RGB over the eye region) · the flows
//!   open→half, half→open, half→closed, closed→half over the region, as above
//! CRC-32 (u32) of all the bytes before it
//! ```
//! All integers little-endian. Version 2 added the eyes and the head region (in the
//! manifest).

use std::path::Path;

use super::{Error, Eyes, FaceModel, Manifest, Viseme};
use crate::flow::{Rect, SparseFlow};

pub const MAGIC: &[u8; 8] = b"MIKETALK";
pub const FORMAT_VERSION: u32 = 2;
/// Flow quantization: steps per pixel.
const STEPS: f32 = 32.0;
/// The largest side a model's images may have.
const MAX_SIDE: u32 = 8192;

pub fn save(model: &FaceModel, path: &Path) -> Result<u64, Error> {
    let manifest = Manifest {
        name: model.name.clone(),
        description: model.description.clone(),
        visemes: model
            .visemes
            .iter()
            .map(|v| super::manifest::VisemeEntry {
                name: v.name.clone(),
                image: String::new(),
                phonemes: v.phonemes.iter().map(|p| p.label().to_owned()).collect(),
            })
            .collect(),
        head: model.head.map(region),
        eyes: model.eyes.as_ref().map(|e| super::manifest::EyesEntry {
            region: region(e.region),
            feather: e.feather,
            open: String::new(),
            half: String::new(),
            closed: String::new(),
        }),
    };
    let text = toml::to_string(&manifest)
        .map_err(|e| Error::Write(path.display().to_string(), e.to_string()))?;
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    for n in [FORMAT_VERSION, model.width, model.height, text.len() as u32] {
        out.extend_from_slice(&n.to_le_bytes());
    }
    out.extend_from_slice(text.as_bytes());
    for v in &model.visemes {
        out.extend_from_slice(v.image.as_raw());
    }
    let n = model.visemes.len();
    for from in 0..n {
        for to in 0..n {
            if from == to {
                continue;
            }
            write_flow(model.flow(from, to), &mut out);
        }
    }
    if let Some(eyes) = &model.eyes {
        for image in &eyes.images {
            out.extend_from_slice(image);
        }
        for f in &eyes.flows {
            write_flow(f, &mut out);
        }
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    let name = path.display().to_string();
    // Written beside the target and renamed: a model file is whole or absent.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let write = |e: std::io::Error| Error::Write(name.clone(), e.to_string());
    let mut tmp = tempfile::Builder::new()
        .prefix(".miketalk-")
        .suffix(".mtm.part")
        .tempfile_in(dir)
        .map_err(write)?;
    std::io::Write::write_all(&mut tmp, &out).map_err(write)?;
    // Checked again just before the rename: the target may have changed during the build.
    if let Ok(meta) = std::fs::symlink_metadata(path)
        && !meta.file_type().is_file()
    {
        return Err(Error::Write(
            name,
            "it is no longer a regular file, and miketalk replaces only regular files".into(),
        ));
    }
    tmp.persist(path).map_err(|e| write(e.error))?;
    Ok(out.len() as u64)
}

fn region(r: Rect) -> super::manifest::Region {
    super::manifest::Region {
        x: r.x0 as u32,
        y: r.y0 as u32,
        width: r.width() as u32,
        height: r.height() as u32,
    }
}

fn write_flow(f: &SparseFlow, out: &mut Vec<u8>) {
    for c in [f.rect.x0, f.rect.y0, f.rect.x1, f.rect.y1] {
        out.extend_from_slice(&(c as u16).to_le_bytes());
    }
    for plane in [&f.u, &f.v] {
        for &x in plane.iter() {
            let q = (x * STEPS).round().clamp(i16::MIN as f32, i16::MAX as f32) as i16;
            out.extend_from_slice(&q.to_le_bytes());
        }
    }
}

/// A flow of a `w`×`h` image as [`write_flow`] wrote it; `what` names it in errors.
fn read_flow(r: &mut Reader, w: usize, h: usize, what: &str) -> Result<SparseFlow, String> {
    let rect = Rect {
        x0: r.u16()?,
        y0: r.u16()?,
        x1: r.u16()?,
        y1: r.u16()?,
    };
    if rect.x1 > w || rect.y1 > h || rect.x0 > rect.x1 || rect.y0 > rect.y1 {
        return Err(format!("flow {what} lies outside the image"));
    }
    let area = rect.width() * rect.height();
    let mut planes = [Vec::with_capacity(area), Vec::with_capacity(area)];
    for plane in &mut planes {
        let raw = r.take(area * 2)?;
        plane.extend(
            raw.chunks_exact(2)
                .map(|b| f32::from(i16::from_le_bytes([b[0], b[1]])) / STEPS),
        );
    }
    let [u, v] = planes;
    Ok(SparseFlow::new(w, h, rect, u, v))
}

/// Reads the bytes of a model file in order, every read checked.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or("it ends early")?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u16(&mut self) -> Result<usize, String> {
        let b = self.take(2)?;
        Ok(usize::from(u16::from_le_bytes([b[0], b[1]])))
    }
}

/// The bytes before the manifest: magic, version, width, height, manifest length.
const HEADER_LEN: u64 = 24;

/// Reads the model at `path`. Only a regular file is opened, and only once its header
/// declares sizes its real length matches: a device, a FIFO or a lying header is refused
/// before anything large is allocated or read.
pub fn load(path: &Path) -> Result<FaceModel, Error> {
    use std::io::{Read, Seek};
    use std::os::unix::fs::OpenOptionsExt;
    let name = path.display().to_string();
    let read_error = |e: std::io::Error| Error::Read(name.clone(), e.to_string());
    refuse_non_regular(&name, &std::fs::metadata(path).map_err(read_error)?)?;
    // Without blocking, so that a FIFO swapped in since the check can't hang the open.
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(read_error)?;
    let meta = file.metadata().map_err(read_error)?;
    refuse_non_regular(&name, &meta)?;
    let len = meta.len();
    let corrupt = |why: String| Error::Corrupt(name.clone(), why);
    let mut header = Vec::with_capacity(HEADER_LEN as usize);
    (&mut file)
        .take(HEADER_LEN)
        .read_to_end(&mut header)
        .map_err(read_error)?;
    if header.len() < MAGIC.len() || &header[..MAGIC.len()] != MAGIC {
        return Err(Error::Foreign(name));
    }
    let mut r = Reader {
        bytes: &header,
        pos: MAGIC.len(),
    };
    let version = r.u32().map_err(corrupt)?;
    if version != FORMAT_VERSION {
        // Another format version may lay its checksum out differently, so a plausible
        // other version is reported as such; an implausible one is just damage.
        if (1..=255).contains(&version) || checksum_intact(&mut file, len).map_err(read_error)? {
            return Err(Error::Version(name, version));
        }
        return Err(corrupt("checksum mismatch".into()));
    }
    let (w, h, manifest_len) = (
        r.u32().map_err(corrupt)?,
        r.u32().map_err(corrupt)?,
        r.u32().map_err(corrupt)?,
    );
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(corrupt(format!("implausible size {w}×{h}")));
    }
    let declares = |least: bool, bytes: u64| {
        corrupt(format!(
            "its header declares {} {bytes} bytes, but the file has {len}",
            if least { "at least" } else { "at most" }
        ))
    };
    let before_images = HEADER_LEN + u64::from(manifest_len);
    if len < before_images + 4 {
        return Err(declares(true, before_images + 4));
    }
    // The manifest says how many images and flows follow, so the file's whole length
    // is known within the flows' bounding boxes before the rest is read.
    let mut text = Vec::with_capacity(manifest_len as usize);
    (&mut file)
        .take(u64::from(manifest_len))
        .read_to_end(&mut text)
        .map_err(read_error)?;
    let text = std::str::from_utf8(&text).map_err(|_| corrupt("manifest is not UTF-8".into()))?;
    let manifest = toml::from_str::<Manifest>(text)
        .map_err(|e| corrupt(format!("bad manifest: {}", e.message())))?;
    let visemes = manifest.visemes.len() as u64;
    let eye_area = manifest.eyes.as_ref().map_or(0, |e| {
        u64::from(e.region.width) * u64::from(e.region.height)
    });
    let eye_flows = if manifest.eyes.is_some() { 4 } else { 0 };
    let (image, pairs) = (
        u64::from(w) * u64::from(h),
        visemes * visemes.saturating_sub(1),
    );
    let least = before_images + visemes * image * 3 + pairs * 8 + 4 + eye_area * 9 + eye_flows * 8;
    let most = least + pairs * image * 4 + eye_flows * eye_area * 4;
    if len < least {
        return Err(declares(true, least));
    }
    if len > most {
        return Err(declares(false, most));
    }
    file.rewind().map_err(read_error)?;
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(len + 1)
        .read_to_end(&mut bytes)
        .map_err(read_error)?;
    if bytes.len() as u64 != len {
        return Err(corrupt("it changed while being read".into()));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    if crc32fast::hash(body) != stored {
        return Err(corrupt("checksum mismatch".into()));
    }
    parse(&mut Reader {
        bytes: body,
        pos: MAGIC.len() + 4,
    })
    .map_err(corrupt)
}

/// Refuses what is not a regular file: reading a device or a FIFO may never end.
fn refuse_non_regular(name: &str, meta: &std::fs::Metadata) -> Result<(), Error> {
    match crate::input::not_regular(meta) {
        None => Ok(()),
        Some(what) => Err(Error::Read(
            name.to_owned(),
            format!("it is {what}, not a regular file"),
        )),
    }
}

/// Whether the last 4 bytes of `file` (of `len` bytes) are the CRC-32 of those before,
/// computed as the file streams by rather than held whole.
fn checksum_intact(file: &mut std::fs::File, len: u64) -> std::io::Result<bool> {
    use std::io::{Read, Seek};
    if len < 4 {
        return Ok(false);
    }
    file.rewind()?;
    let mut hasher = crc32fast::Hasher::new();
    let mut body = (&mut *file).take(len - 4);
    let mut buf = vec![0; 1 << 16];
    loop {
        let n = body.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    let mut tail = [0; 4];
    file.read_exact(&mut tail)?;
    Ok(hasher.finalize() == u32::from_le_bytes(tail))
}

fn parse(r: &mut Reader) -> Result<FaceModel, String> {
    let (w, h) = (r.u32()?, r.u32()?);
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!("implausible size {w}×{h}"));
    }
    let len = r.u32()? as usize;
    let text = std::str::from_utf8(r.take(len)?).map_err(|_| "manifest is not UTF-8")?;
    let manifest: Manifest =
        toml::from_str(text).map_err(|e| format!("bad manifest: {}", e.message()))?;
    manifest.validate().map_err(|e| e.to_string())?;
    let (wu, hu) = (w as usize, h as usize);
    let mut visemes = Vec::with_capacity(manifest.visemes.len());
    for entry in &manifest.visemes {
        let raw = r.take(wu * hu * 3)?.to_vec();
        let image = image::RgbImage::from_raw(w, h, raw).ok_or("bad image")?;
        visemes.push(Viseme::new(entry, image));
    }
    let n = visemes.len();
    let mut flows = Vec::with_capacity(n * n);
    for from in 0..n {
        for to in 0..n {
            if from == to {
                flows.push(SparseFlow::none(wu, hu));
                continue;
            }
            flows.push(read_flow(r, wu, hu, &format!("{from}→{to}"))?);
        }
    }
    let eyes = match &manifest.eyes {
        Some(entry) => {
            if !entry.region.fits(w, h) {
                return Err("the eye region lies outside the image".into());
            }
            let rect = entry.region.rect();
            let (rw, rh) = (rect.width(), rect.height());
            let mut images: [Vec<u8>; 3] = Default::default();
            for image in &mut images {
                *image = r.take(rw * rh * 3)?.to_vec();
            }
            let mut flows = Vec::with_capacity(4);
            for (a, b) in Eyes::PAIRS {
                flows.push(read_flow(r, rw, rh, &format!("of the eyes {a}→{b}"))?);
            }
            let flows: [SparseFlow; 4] = flows.try_into().expect("four flows");
            Some(Eyes {
                region: rect,
                feather: entry.feather,
                images,
                flows,
            })
        }
        None => None,
    };
    let head = match manifest.head {
        Some(region) if !region.fits(w, h) => {
            return Err("the head region lies outside the image".into());
        }
        head => head.map(|r| r.rect()),
    };
    if r.pos != r.bytes.len() {
        return Err(format!(
            "{} bytes follow the last flow",
            r.bytes.len() - r.pos
        ));
    }
    Ok(FaceModel::new(
        manifest.name,
        manifest.description,
        visemes,
        flows,
        eyes,
        head,
    ))
}
