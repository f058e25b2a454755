//! Text drawn onto pictures: the captions of contact sheets.

use ab_glyph::{Font, FontVec, PxScale, ScaleFont};
use image::RgbImage;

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
