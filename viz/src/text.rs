//! Text rasterised on the CPU with ab_glyph and the embedded Noto Sans font (no fontconfig).

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};

use crate::image::RgbaImage;

/// The embedded font.
pub(crate) fn font() -> FontRef<'static> {
    // The font is a constant of the ttf-noto-sans crate: parsing it cannot fail at run time unless
    // the crate is broken, which the tests would show.
    FontRef::try_from_slice(ttf_noto_sans::REGULAR).expect("the embedded Noto Sans font parses")
}

/// Draws `text` with its baseline at row `baseline`, starting at column `x`, `size` pixels high.
pub(crate) fn draw(
    img: &mut RgbaImage,
    font: &FontRef<'_>,
    x: f32,
    baseline: f32,
    size: f32,
    color: [u8; 4],
    text: &str,
) {
    let scale = PxScale::from(size);
    let scaled = font.as_scaled(scale);
    let mut caret = x;
    let mut prev = None;
    for ch in text.chars() {
        let id = font.glyph_id(ch);
        if let Some(p) = prev {
            caret += scaled.kern(p, id);
        }
        let glyph = id.with_scale_and_position(scale, point(caret, baseline));
        caret += scaled.h_advance(id);
        prev = Some(id);
        if let Some(outline) = font.outline_glyph(glyph) {
            let b = outline.px_bounds();
            outline.draw(|gx, gy, c| {
                img.blend(
                    b.min.x as i64 + i64::from(gx),
                    b.min.y as i64 + i64::from(gy),
                    color,
                    c,
                );
            });
        }
    }
}
