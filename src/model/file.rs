//! The model file: one read, a versioned header, a CRC-32 over everything, images as raw
//! RGB, and each flow quantized to 1/32 px in i16 over its bounding box only.
//!
//! ```text
//! "MIKETALK" · version u32 · width u32 · height u32 · manifest length u32 · manifest (TOML)
//! per viseme: RGB bytes (width × height × 3)
//! per ordered pair (from, to), from ≠ to: x0 y0 x1 y1 (u16 each) · u plane · v plane (i16)
//! CRC-32 (u32) of all the bytes before it
//! ```
//! All integers little-endian.

use std::path::Path;

use super::{Error, FaceModel, Manifest, Viseme};
use crate::flow::{Rect, SparseFlow};

pub const MAGIC: &[u8; 8] = b"MIKETALK";
pub const FORMAT_VERSION: u32 = 1;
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
            let f = model.flow(from, to);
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
    tmp.persist(path).map_err(|e| write(e.error))?;
    Ok(out.len() as u64)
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

pub fn load(path: &Path) -> Result<FaceModel, Error> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::Read(name.clone(), e.to_string()))?;
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(Error::Foreign(name));
    }
    let corrupt = |why: String| Error::Corrupt(name.clone(), why);
    let mut r = Reader {
        bytes: &bytes,
        pos: MAGIC.len(),
    };
    let version = r.u32().map_err(corrupt)?;
    if bytes.len() < 4 + r.pos {
        return Err(corrupt("it ends early".into()));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let intact = crc32fast::hash(body) == stored;
    // Another format version may lay its checksum out differently, so a plausible other
    // version is reported as such; an implausible one is just damage.
    if version != FORMAT_VERSION && (intact || (1..=255).contains(&version)) {
        return Err(Error::Version(name, version));
    }
    if !intact {
        return Err(corrupt("checksum mismatch".into()));
    }
    parse(&mut Reader {
        bytes: body,
        pos: r.pos,
    })
    .map_err(corrupt)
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
            let rect = Rect {
                x0: r.u16()?,
                y0: r.u16()?,
                x1: r.u16()?,
                y1: r.u16()?,
            };
            if rect.x1 > wu || rect.y1 > hu || rect.x0 > rect.x1 || rect.y0 > rect.y1 {
                return Err(format!("flow {from}→{to} lies outside the image"));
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
            flows.push(SparseFlow::new(wu, hu, rect, u, v));
        }
    }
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
    ))
}
