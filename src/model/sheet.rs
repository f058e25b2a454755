//! A contact sheet: every viseme of a model in a grid, each labelled with its name and the
//! phonemes it stands for, for a person to look at.

use ab_glyph::{Font, FontVec, PxScale, ScaleFont};
use image::{Rgb, RgbImage};

use super::FaceModel;

/// The label font, from the Debian package fonts-dejavu-core.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

#[derive(Debug, thiserror::Error)]
#[error("can't load the label font {FONT}: install the Debian package fonts-dejavu-core ({0})")]
pub struct FontError(String);

/// Loads the label font.
pub fn font() -> Result<FontVec, FontError> {
    let bytes = std::fs::read(FONT).map_err(|e| FontError(e.to_string()))?;
    FontVec::try_from_vec(bytes).map_err(|e| FontError(e.to_string()))
}

/// Writes `text` with its top-left corner at (x, y), clipped to the image.
pub fn draw_text(
    image: &mut RgbImage,
    font: &FontVec,
    size: f32,
    x: f32,
    y: f32,
    colour: [u8; 3],
    text: &str,
) {
    let scaled = font.as_scaled(PxScale::from(size));
    let mut caret = x;
    for ch in text.chars() {
        let id = scaled.glyph_id(ch);
        let glyph = id.with_scale_and_position(size, ab_glyph::point(caret, y + scaled.ascent()));
        caret += scaled.h_advance(id);
        let Some(outline) = font.outline_glyph(glyph) else {
            continue;
        };
        let bounds = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let (px, py) = (
                bounds.min.x as i64 + i64::from(gx),
                bounds.min.y as i64 + i64::from(gy),
            );
            if px < 0 || py < 0 || px >= i64::from(image.width()) || py >= i64::from(image.height())
            {
                return;
            }
            let p = image.get_pixel_mut(px as u32, py as u32);
            for c in 0..3 {
                p[c] = (f32::from(p[c]) * (1.0 - coverage) + f32::from(colour[c]) * coverage)
                    .round() as u8;
            }
        });
    }
}

/// The sheet: visemes in rows of `columns`, each with a caption band below.
pub fn contact_sheet(model: &FaceModel, columns: usize) -> Result<RgbImage, FontError> {
    let font = font()?;
    let (w, h) = (model.width, model.height);
    let caption = (h / 6).max(28);
    let columns = columns.clamp(1, model.visemes.len().max(1)) as u32;
    let rows = (model.visemes.len() as u32).div_ceil(columns);
    let gap = 6;
    let mut sheet = RgbImage::from_pixel(
        columns * (w + gap) + gap,
        rows * (h + caption + gap) + gap,
        Rgb([245, 245, 240]),
    );
    let size = caption as f32 * 0.42;
    for (i, v) in model.visemes.iter().enumerate() {
        let (col, row) = (i as u32 % columns, i as u32 / columns);
        let (x0, y0) = (gap + col * (w + gap), gap + row * (h + caption + gap));
        image::imageops::overlay(&mut sheet, &v.image, i64::from(x0), i64::from(y0));
        let labels: Vec<&str> = v.phonemes.iter().map(|p| p.label()).collect();
        let (tx, ty) = (x0 as f32 + 4.0, (y0 + h) as f32 + 2.0);
        draw_text(&mut sheet, &font, size * 1.1, tx, ty, [20, 20, 20], &v.name);
        draw_text(
            &mut sheet,
            &font,
            size * 0.9,
            tx,
            ty + size * 1.2,
            [90, 90, 90],
            &labels.join(" "),
        );
    }
    Ok(sheet)
}
