//! The one font of every plot, compiled into the binary.
//!
//! plotters is built with its `ab_glyph` text renderer, which uses only fonts
//! registered here: nothing is looked up on the system at run time, so figures
//! (SVG and PNG) render the same on a minimal machine without any font files.
//! The font is Noto Sans Regular from the `notosans` crate (SIL Open Font
//! Licence 1.1; crate MIT OR Apache-2.0); it covers the Latin and Greek glyphs
//! of the labels (δ, ², ·, –).

use std::sync::Once;

/// Family names the plotting code may ask for; all map to Noto Sans.
pub const FAMILIES: [&str; 3] = ["sans-serif", "serif", "monospace"];

/// Registers the bundled font under [`FAMILIES`] (idempotent, thread-safe).
/// Every function that draws with plotters calls it first.
pub fn ensure() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for family in FAMILIES {
            // The bytes are a valid TrueType font shipped by the crate; failing to
            // parse them is a build defect, caught by the tests.
            if plotters::style::register_font(family, plotters::style::FontStyle::Normal, notosans::REGULAR_TTF)
                .is_err()
            {
                panic!("the bundled Noto Sans font does not parse");
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use plotters::style::{FontDesc, FontFamily, FontStyle};

    #[test]
    fn bundled_font_lays_out_text() {
        super::ensure();
        for family in super::FAMILIES {
            let f = FontDesc::new(FontFamily::Name(family), 20.0, FontStyle::Normal);
            let (w, h) = f.box_size("deformation δ [mm]").unwrap();
            assert!(w > 100 && h > 10, "{family}: {w}×{h}");
        }
    }
}
