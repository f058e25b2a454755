//! The placeholder face: a face drawn by this code from a recipe of mouth shapes, so that
//! tests and first runs have a model before a real face is built. Its skin, lips and teeth
//! carry texture, and the lower face follows the jaw, so its flows are flows of moving
//! texture, as a photograph's are.

use std::path::Path;

use image::RgbImage;
use serde::Deserialize;

use super::Error;
use super::manifest::Region;
use super::manifest::{EyesEntry, Manifest};

/// The recipe shipped in `models/placeholder/recipe.toml`, built into the binary.
pub const RECIPE: &str = include_str!("../../../../models/placeholder/recipe.toml");

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub width: u32,
    pub height: u32,
    #[serde(rename = "viseme")]
    pub visemes: Vec<RecipeViseme>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecipeViseme {
    pub name: String,
    pub phonemes: Vec<String>,
    pub mouth: Mouth,
}

/// A mouth shape; see the recipe's header for what each parameter does.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mouth {
    pub open: f32,
    pub width: f32,
    pub round: f32,
    pub press: f32,
    pub upper_teeth: f32,
    pub lower_teeth: f32,
    pub tongue: f32,
    pub tongue_out: f32,
    pub bite: f32,
}

impl Default for Mouth {
    fn default() -> Self {
        Mouth {
            open: 0.0,
            width: 1.0,
            round: 0.0,
            press: 0.0,
            upper_teeth: 0.0,
            lower_teeth: 0.0,
            tongue: 0.0,
            tongue_out: 0.0,
            bite: 0.0,
        }
    }
}

impl Recipe {
    pub fn parse(text: &str, origin: &str) -> Result<Recipe, Error> {
        let recipe: Recipe = toml::from_str(text).map_err(|e| {
            super::manifest::Error::Parse(origin.to_owned(), e.message().to_owned())
        })?;
        if !(32..=4096).contains(&recipe.width) || !(32..=4096).contains(&recipe.height) {
            return Err(super::manifest::Error::Invalid(format!(
                "{origin}: size {}×{} is outside 32..4096",
                recipe.width, recipe.height
            ))
            .into());
        }
        recipe.manifest().validate()?;
        Ok(recipe)
    }

    pub fn load(path: &Path) -> Result<Recipe, Error> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::Read(name.clone(), e.to_string()))?;
        Recipe::parse(&text, &name)
    }

    /// The manifest of the drawn model: one `NAME.png` per viseme, the eyes half and
    /// fully closed over the rest face, and the head.
    pub fn manifest(&self) -> Manifest {
        let mut manifest = Manifest::with_png_images(
            &self.name,
            &self.description,
            self.visemes
                .iter()
                .map(|v| (v.name.as_str(), v.phonemes.as_slice())),
        );
        let (eyes, head) = regions(self.width, self.height);
        manifest.head = Some(head);
        manifest.eyes = Some(EyesEntry {
            region: eyes,
            feather: (self.height as f32 / 48.0).clamp(1.0, 64.0),
            open: format!("{}.png", self.rest().name),
            half: "eyes-half.png".into(),
            closed: "eyes-closed.png".into(),
        });
        manifest
    }

    /// The viseme of silence, whose face the eye frames share (validated to exist).
    fn rest(&self) -> &RecipeViseme {
        self.visemes
            .iter()
            .find(|v| v.phonemes.iter().any(|p| p == "sil"))
            .unwrap_or(&self.visemes[0])
    }

    /// Draws every viseme and writes the images and `manifest.toml` into `dir`; returns
    /// the manifest's path.
    pub fn draw_into(&self, dir: &Path) -> Result<std::path::PathBuf, Error> {
        let werr = |p: &Path, e: String| Error::Write(p.display().to_string(), e);
        std::fs::create_dir_all(dir).map_err(|e| werr(dir, e.to_string()))?;
        for v in &self.visemes {
            let path = dir.join(format!("{}.png", v.name));
            draw(self.width, self.height, &v.mouth)
                .save(&path)
                .map_err(|e| werr(&path, e.to_string()))?;
        }
        let rest = self.rest().mouth;
        for (file, lid) in [("eyes-half.png", 0.5), ("eyes-closed.png", 1.0)] {
            let path = dir.join(file);
            draw_with_lids(self.width, self.height, &rest, lid)
                .save(&path)
                .map_err(|e| werr(&path, e.to_string()))?;
        }
        let manifest = dir.join("manifest.toml");
        let text = toml::to_string(&self.manifest()).map_err(|e| werr(&manifest, e.to_string()))?;
        std::fs::write(&manifest, text).map_err(|e| werr(&manifest, e.to_string()))?;
        Ok(manifest)
    }
}

/// A smooth pseudo-random texture in [−1, 1]: value noise over a lattice of `cell` px.
fn noise(x: f32, y: f32, cell: f32, seed: u32) -> f32 {
    let hash = |i: i32, j: i32| {
        let mut h = (i as u32).wrapping_mul(0x8da6_b343)
            ^ (j as u32).wrapping_mul(0xd816_3841)
            ^ seed.wrapping_mul(0xcb1a_b31f);
        h ^= h >> 13;
        h = h.wrapping_mul(0x5bd1_e995);
        h ^= h >> 15;
        (h & 0xffff) as f32 / 32767.5 - 1.0
    };
    let (fx, fy) = (x / cell, y / cell);
    let (i, j) = (fx.floor() as i32, fy.floor() as i32);
    let (tx, ty) = (smooth(fx - i as f32), smooth(fy - j as f32));
    let top = hash(i, j) + tx * (hash(i + 1, j) - hash(i, j));
    let bottom = hash(i, j + 1) + tx * (hash(i + 1, j + 1) - hash(i, j + 1));
    top + ty * (bottom - top)
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// 0 below `a`, 1 above `b`, smooth between.
fn step(a: f32, b: f32, x: f32) -> f32 {
    smooth(((x - a) / (b - a)).clamp(0.0, 1.0))
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [0, 1, 2].map(|c| a[c] + t * (b[c] - a[c]))
}

/// The face without its mouth, at a point of the (unwarped) face: background, hair, skin,
/// eyes, brows and nose, each textured. Coordinates are in units of the image height.
/// `lid` closes the eyes: 0 open, 1 shut.
fn face(x: f32, y: f32, px: f32, cx: f32, lid: f32) -> [f32; 3] {
    let grain = noise(x * px, y * px, 3.0, 1) * 0.6 + noise(x * px, y * px, 9.0, 2) * 0.4;
    let background = mix([40.0, 72.0, 150.0], [25.0, 45.0, 110.0], y);
    let background = background.map(|c| c + 6.0 * grain);
    let cy = 0.49;
    let (dx, dy) = ((x - cx) / 0.35, (y - cy) / 0.45);
    let r2 = dx * dx + dy * dy;
    if r2 > 1.0 {
        // Neck and shoulders below the head.
        if y > 0.8 && (x - cx).abs() < 0.16 + (y - 0.8) * 1.2 {
            return [170.0, 120.0, 100.0].map(|c| c + 10.0 * grain);
        }
        return background;
    }
    let shade = 1.0 - 0.28 * r2;
    let mut skin = [226.0 * shade, 178.0 * shade, 148.0 * shade].map(|c| c + 9.0 * grain);
    // Cheeks a little redder.
    for side in [-1.0f32, 1.0] {
        let d = ((x - cx - side * 0.17).powi(2) + (y - 0.66).powi(2)).sqrt();
        skin = mix(
            skin,
            [215.0, 140.0, 125.0],
            0.35 * (1.0 - step(0.0, 0.08, d)),
        );
    }
    // Hair over the top of the head.
    let hairline = 0.2 + 0.05 * ((x - cx) * 9.0).cos();
    if y < hairline {
        let strands = noise(x * px * 4.0, y * px * 0.5, 4.0, 3);
        return [
            60.0 + 14.0 * strands,
            40.0 + 10.0 * strands,
            30.0 + 8.0 * strands,
        ];
    }
    // Eyes, brows, nose.
    for side in [-1.0f32, 1.0] {
        let (ex, ey) = (cx + side * 0.14, 0.4);
        let (ux, uy) = ((x - ex) / 0.055, (y - ey) / 0.028);
        let iris = ((x - ex).powi(2) + (y - ey).powi(2)).sqrt();
        if ux * ux + uy * uy < 1.0 {
            // The upper lid comes down over the eye to a line of lashes.
            let lid_edge = -1.0 + 2.05 * lid;
            if lid > 0.0 && uy < lid_edge {
                return if uy > lid_edge - 0.3 {
                    [70.0, 45.0, 38.0]
                } else {
                    skin.map(|c| c * 0.9)
                };
            }
            if iris < 0.01 {
                return [15.0, 10.0, 10.0];
            }
            if iris < 0.022 {
                return [90.0 + 20.0 * grain, 60.0, 35.0];
            }
            return [235.0, 230.0, 225.0];
        }
        let brow = y - (ey - 0.055 - 0.02 * (1.0 - ((x - ex) / 0.07).powi(2)));
        if (x - ex).abs() < 0.07 && brow.abs() < 0.011 {
            return [70.0, 48.0, 36.0].map(|c| c + 10.0 * grain);
        }
    }
    let nose = (x - cx).abs();
    if (0.45..0.6).contains(&y) && nose < 0.035 {
        skin = skin.map(|c| c * (1.0 - 0.12 * (nose / 0.035) * step(0.45, 0.58, y)));
    }
    for side in [-1.0f32, 1.0] {
        let (nx, ny) = ((x - cx - side * 0.026) / 0.014, (y - 0.6) / 0.008);
        if nx * nx + ny * ny < 1.0 {
            return [110.0, 60.0, 55.0];
        }
    }
    skin
}

/// Draws one viseme: the face with its jaw lowered by `m.open` and the mouth `m` on it.
pub fn draw(width: u32, height: u32, m: &Mouth) -> RgbImage {
    draw_with_lids(width, height, m, 0.0)
}

/// The eye region (where the lids move, with the brows) and the head of the face drawn at
/// `width`×`height`.
pub fn regions(width: u32, height: u32) -> (Region, Region) {
    let (w, h) = (width as f32, height as f32);
    let cx = 0.5 * w;
    let region = |x0: f32, y0: f32, x1: f32, y1: f32| {
        let (x0, y0) = (x0.max(1.0).floor(), y0.max(1.0).floor());
        let (x1, y1) = ((x1.min(w - 1.0)).ceil(), (y1.min(h - 1.0)).ceil());
        Region {
            x: x0 as u32,
            y: y0 as u32,
            width: (x1 - x0) as u32,
            height: (y1 - y0) as u32,
        }
    };
    // Eyes at ±0.14 of the height from the centre, 0.4 down, 0.055 × 0.028 in radius;
    // the head is the ellipse of radii 0.35 × 0.45 about (cx, 0.49).
    let eyes = region(cx - 0.25 * h, 0.33 * h, cx + 0.25 * h, 0.47 * h);
    let head = region(cx - 0.4 * h, 0.02 * h, cx + 0.4 * h, 0.97 * h);
    (eyes, head)
}

/// [`draw`] with the eyes' lids `lid` closed (0 open, 1 shut).
pub fn draw_with_lids(width: u32, height: u32, m: &Mouth, lid: f32) -> RgbImage {
    let (w, h) = (width as f32, height as f32);
    let px = h; // pixels per face unit
    // The face is centred; its size follows the height.
    let cx = 0.5 * w / h;
    let (mx, my) = (0.5 * w, 0.735 * h);
    let jaw = 0.05 * h * m.open;
    let mut out = RgbImage::new(width, height);
    const SS: usize = 3;
    for (x, y, p) in out.enumerate_pixels_mut() {
        let mut acc = [0.0f32; 3];
        for sy in 0..SS {
            for sx in 0..SS {
                let fx = x as f32 + (sx as f32 + 0.5) / SS as f32;
                let fy = y as f32 + (sy as f32 + 0.5) / SS as f32;
                // The lower face moves down with the jaw, fading out to the neck and sides.
                let side = 1.0 - step(0.2 * h, 0.3 * h, (fx - mx).abs());
                let below =
                    step(my - 0.03 * h, my + 0.03 * h, fy) * (1.0 - step(0.93 * h, 1.0 * h, fy));
                let shift = jaw * side * below;
                let base = face(fx / h, (fy - shift) / h, px, cx, lid);
                let c = mouth(fx - mx, fy - my, m, h, base);
                for k in 0..3 {
                    acc[k] += c[k];
                }
            }
        }
        let n = (SS * SS) as f32;
        p.0 = acc.map(|c| (c / n).round().clamp(0.0, 255.0) as u8);
    }
    out
}

/// The colour at offset (dx, dy) px from the mouth's centre, over `base`.
fn mouth(dx: f32, dy: f32, m: &Mouth, h: f32, base: [f32; 3]) -> [f32; 3] {
    let unit = h / 288.0;
    let half_width = 34.0 * unit * m.width * (1.0 - 0.3 * m.round);
    if dx.abs() > half_width + 3.0 * unit || dy.abs() > 60.0 * unit {
        return base;
    }
    let e = (1.0 - (dx / half_width).powi(2)).max(0.0).sqrt();
    let gap = 30.0 * unit * m.open * (1.0 - 0.25 * m.round);
    let thin = 1.0 - 0.45 * m.press;
    let t_upper = (6.0 + 5.0 * m.round) * unit * thin * (0.45 + 0.55 * e);
    let t_lower = (8.0 + 6.0 * m.round) * unit * thin * (0.4 + 0.6 * e);
    // Cupid's bow: the upper lip's outline dips at the centre.
    let bow = 2.0 * unit * (-(dx / (6.0 * unit)).powi(2)).exp();
    let upper_in = -0.25 * gap * e - 0.5 * unit;
    let upper_out = upper_in - t_upper + bow;
    let lower_in = 0.75 * gap * e + 0.5 * unit - 3.0 * unit * m.bite * e;
    let lower_out = lower_in + t_lower;
    let lip_grain = noise(dx * 1.7, dy * 0.6, 2.5, 7);
    let lip = |v: f32, lower: bool| {
        // Across the lip: darker at the inner edge, a highlight on the lower lip.
        let base_colour = if lower {
            [190.0, 92.0, 96.0]
        } else {
            [170.0, 78.0, 84.0]
        };
        let highlight = if lower {
            30.0 * (-(v - 0.55).powi(2) / 0.03).exp()
        } else {
            0.0
        };
        base_colour.map(|c| c * (0.75 + 0.25 * v) + highlight + 10.0 * lip_grain)
    };
    let edge = if e > 0.0 { 1.0 } else { 0.0 };
    if edge == 0.0 {
        return base;
    }
    // The upper teeth over a bitten lower lip.
    let teeth_u_h = m.upper_teeth * (0.5 * gap + 5.0 * unit * m.bite).min(9.0 * unit);
    let teeth_l_h = m.lower_teeth * (0.4 * gap).min(7.0 * unit);
    let tooth = |y0: f32, dy: f32| {
        let seam = ((dx / (7.0 * unit)).rem_euclid(1.0) - 0.5).abs();
        let shade =
            0.86 + 0.14 * step(0.0, 0.35, 0.5 - seam) - 0.1 * ((dy - y0).abs() / (9.0 * unit));
        [236.0 * shade, 232.0 * shade, 214.0 * shade]
    };
    if m.bite > 0.0 && dy >= upper_in && dy < upper_in + teeth_u_h && dx.abs() < 0.7 * half_width {
        return tooth(upper_in, dy);
    }
    if dy >= upper_out && dy < upper_in {
        return lip((dy - upper_out) / (upper_in - upper_out).max(1e-3), false);
    }
    if dy >= lower_in && dy < lower_out {
        return lip((dy - lower_in) / (lower_out - lower_in).max(1e-3), true);
    }
    if dy >= upper_in && dy < lower_in {
        // Inside the mouth: teeth rows, the tongue, and the dark cavity.
        let depth = (dy - upper_in) / (lower_in - upper_in).max(1e-3);
        if m.tongue_out > 0.0 {
            let (tx, ty) = (
                dx / (13.0 * unit),
                (dy - (upper_in + lower_in) / 2.0) / (0.45 * gap + 1.0),
            );
            if tx * tx + ty * ty < m.tongue_out {
                return [205.0, 100.0, 110.0]
                    .map(|c| c * (0.85 + 0.15 * (1.0 - ty.abs())) + 8.0 * lip_grain);
            }
        }
        if dx.abs() < 0.8 * half_width {
            if dy < upper_in + teeth_u_h {
                return tooth(upper_in, dy);
            }
            if dy > lower_in - teeth_l_h {
                return tooth(lower_in, dy);
            }
        }
        if m.tongue > 0.0 {
            let (tx, ty) = (
                dx / (0.6 * half_width),
                (dy - lower_in) / (0.55 * gap * m.tongue + 1.0),
            );
            if tx * tx + ty * ty < 1.0 {
                return [185.0, 80.0, 90.0].map(|c| c * (0.8 + 0.2 * (1.0 + ty)) + 8.0 * lip_grain);
            }
        }
        return [70.0 - 30.0 * depth, 22.0, 28.0];
    }
    base
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_recipe_is_valid_and_has_sixteen_visemes() {
        let recipe = Recipe::parse(RECIPE, "recipe").unwrap();
        assert_eq!(recipe.visemes.len(), 16);
        assert_eq!((recipe.width, recipe.height), (360, 288));
    }

    #[test]
    fn every_mouth_shape_is_distinct() {
        let recipe = Recipe::parse(RECIPE, "recipe").unwrap();
        let (w, h) = (120, 96);
        let images: Vec<RgbImage> = recipe
            .visemes
            .iter()
            .map(|v| draw(w, h, &v.mouth))
            .collect();
        for i in 0..images.len() {
            for j in i + 1..images.len() {
                let diff: u32 = images[i]
                    .iter()
                    .zip(images[j].iter())
                    .map(|(a, b)| u32::from(a.abs_diff(*b)))
                    .sum();
                let mean = diff as f64 / (w * h * 3) as f64;
                assert!(
                    mean > 0.15,
                    "visemes {} and {} look alike (mean difference {mean:.3})",
                    recipe.visemes[i].name,
                    recipe.visemes[j].name
                );
            }
        }
    }

    #[test]
    fn closed_visemes_show_no_cavity_and_open_ones_do() {
        let dark = |m: &Mouth| {
            let img = draw(360, 288, m);
            // The mouth's surroundings (the pupils are dark too).
            img.enumerate_pixels()
                .filter(|(x, y, p)| {
                    (130..230).contains(x)
                        && (180..260).contains(y)
                        && p[0] < 75
                        && p[1] < 30
                        && p[2] < 35
                })
                .count()
        };
        assert_eq!(dark(&Mouth::default()), 0);
        assert!(
            dark(&Mouth {
                open: 1.0,
                ..Mouth::default()
            }) > 300
        );
    }
}
