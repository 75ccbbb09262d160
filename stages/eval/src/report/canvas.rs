//! The plumbing every figure is drawn with: an in-memory `rgb8` canvas encoded as PNG, the
//! embedded font and its text styles, and the series colours. Below the figure modules
//! ([`super::plots`], [`super::pictures`]) and the figure list ([`super::figures`]).

use std::error::Error;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::error::ReportError;

/// The drawing area every figure is drawn on: an `rgb8` buffer in memory.
pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// Plotters' errors are generic over the backend; the figures only report them as text.
pub(crate) type DrawResult<T> = Result<T, Box<dyn Error>>;

/// The font family every text uses, registered from the embedded DejaVu Sans.
pub(crate) const FONT: &str = "sans-serif";

/// Series colours (matplotlib's "tab10"), indexed by the method's position in the results.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Registers DejaVu Sans (regular and bold) once per process; false if plotters rejects it.
pub(crate) fn register_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        let regular = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let bold = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
        regular.is_ok() && bold.is_ok()
    })
}

/// The colour of a method: by its position in `methods`, so it is the same in every panel.
pub(crate) fn method_color(methods: &[String], method: &str) -> RGBColor {
    let index = methods.iter().position(|m| m == method).unwrap_or(methods.len());
    PALETTE[index % PALETTE.len()]
}

/// Draws into a white `width × height` canvas with `draw`, then encodes it as PNG.
pub(crate) fn render_png<F>(path: &Path, (width, height): (u32, u32), draw: F) -> Result<Vec<u8>, ReportError>
where
    F: FnOnce(&Area<'_>) -> DrawResult<()>,
{
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let drawn = draw(&root).and_then(|()| root.present().map_err(Into::into));
        drawn.map_err(|e| ReportError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    encode_png(path, width, height, &buf)
}

fn encode_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, ReportError> {
    let size = ropeline_schemas::ImageSize::new(width, height);
    ropeline_vision::encode_png(size, rgb).map_err(|e| ReportError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// A text style of the embedded font.
pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

/// A bold text style of the embedded font.
pub(crate) fn bold(size: u32) -> TextStyle<'static> {
    (FONT, size, FontStyle::Bold).into_font().into()
}
