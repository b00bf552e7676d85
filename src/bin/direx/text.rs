//! Text for the PNG figures, drawn with each glyph's side bearing.
//!
//! plotters' `ab_glyph` text places every glyph's outline at the pen position without its
//! left side bearing, so narrow glyphs shift and spaces look lost ("1. 359 s", "afterILC").
//! [`Glyphs`] wraps a drawing backend and draws text itself, glyph by glyph with the bundled
//! DejaVu Sans: pen advance, kerning and bearing as the font defines them, with plotters'
//! anchoring and rotation. Everything else goes to the wrapped backend unchanged.

use ab_glyph::{Font, FontRef, ScaleFont};
use plotters::prelude::*;
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind, FontTransform,
    text_anchor::{HPos, VPos},
};

/// A backend whose text is laid out with side bearings (see the module documentation).
pub struct Glyphs<DB> {
    inner: DB,
    font: FontRef<'static>,
}

/// The bundled font.
fn font() -> FontRef<'static> {
    // The bundled font is well formed; `FontRef::try_from_slice` fails only on bad bytes.
    FontRef::try_from_slice(dejavu::sans::regular()).expect("the bundled DejaVu Sans parses")
}

/// The advance width of `text` at `size`, in pixels, as [`Glyphs`] draws it.
pub fn width(text: &str, size: f32) -> f32 {
    advance(&font(), size, text)
}

impl<DB> Glyphs<DB> {
    /// `inner`, with its text drawn by the bundled font.
    pub fn new(inner: DB) -> Self {
        Self {
            inner,
            font: font(),
        }
    }
}

/// Lays `text` out at `size`: calls `place` with each glyph and its pen position (advance
/// and kerning as the font defines them), and returns the line's advance width.
fn layout(
    font: &FontRef<'static>,
    size: f32,
    text: &str,
    mut place: impl FnMut(ab_glyph::GlyphId, f32),
) -> f32 {
    let scaled = font.as_scaled(size);
    let mut pen = 0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            pen += scaled.kern(p, id);
        }
        prev = Some(id);
        place(id, pen);
        pen += scaled.h_advance(id);
    }
    pen
}

/// The advance width of `text` at `size` in `font`, without drawing it.
fn advance(font: &FontRef<'static>, size: f32, text: &str) -> f32 {
    layout(font, size, text, |_, _| {})
}

/// Every glyph's coverage pixels relative to the text's origin (top left of its line box),
/// and the line's advance width.
fn rasterise(font: &FontRef<'static>, size: f32, text: &str) -> (Vec<(i32, i32, f32)>, f32) {
    let scaled = font.as_scaled(size);
    let ascent = scaled.ascent();
    let mut pixels = Vec::new();
    let width = layout(font, size, text, |id, pen| {
        let glyph = id.with_scale_and_position(size, ab_glyph::point(pen, ascent));
        if let Some(outline) = scaled.outline_glyph(glyph) {
            let bounds = outline.px_bounds();
            outline.draw(|x, y, coverage| {
                pixels.push((
                    bounds.min.x as i32 + x as i32,
                    bounds.min.y as i32 + y as i32,
                    coverage,
                ));
            });
        }
    });
    (pixels, width)
}

impl<DB: DrawingBackend> DrawingBackend for Glyphs<DB> {
    type ErrorType = DB::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let size = style.size() as f32;
        let (pixels, width) = rasterise(&self.font, size, text);
        let height = self.font.as_scaled(size).height();
        let dx = match style.anchor().h_pos {
            HPos::Left => 0.0,
            HPos::Right => -width,
            HPos::Center => -width / 2.0,
        } as i32;
        let dy = match style.anchor().v_pos {
            VPos::Top => 0.0,
            VPos::Center => -height / 2.0,
            VPos::Bottom => -height,
        } as i32;
        let transform: FontTransform = style.transform();
        let (w, h) = self.get_size();
        for (x, y, coverage) in pixels {
            let (x, y) = transform.transform(x + dx, y + dy);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                let c = BackendColor {
                    alpha: color.alpha * f64::from(coverage.clamp(0.0, 1.0)),
                    rgb: color.rgb,
                };
                self.inner.draw_pixel((x, y), c)?;
            }
        }
        Ok(())
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        let size = style.size() as f32;
        let width = advance(&self.font, size, text);
        let height = self.font.as_scaled(size).height();
        Ok((width.ceil() as u32, height.ceil() as u32))
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        (iw, ih): (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, (iw, ih), src)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The leftmost inked column of `text` drawn alone.
    fn first_ink(text: &str) -> i32 {
        let (pixels, _) = rasterise(&font(), 20.0, text);
        pixels
            .iter()
            .filter(|p| p.2 > 0.5)
            .map(|p| p.0)
            .min()
            .unwrap()
    }

    #[test]
    fn glyphs_keep_their_side_bearing_and_spaces_advance() {
        // A digit one sits inside its advance: its ink starts right of the pen.
        assert!(first_ink("1") > 0);
        // A space moves the next word by the space's advance.
        let gap = first_ink(" I") - first_ink("I");
        assert!((gap as f32 - width(" ", 20.0)).abs() <= 1.0, "{gap}");
        assert!(width("after ILC", 20.0) > width("afterILC", 20.0) + 3.0);
    }
}
