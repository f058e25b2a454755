//! A contact sheet: every viseme of a model in a grid, each labelled with its name and the
//! phonemes it stands for, for a person to look at.

use image::{Rgb, RgbImage};

use super::FaceModel;
use crate::label::{FontError, draw_text, font};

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
