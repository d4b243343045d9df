//! The [`Figure`] machinery: a figure drawable on any backend, rendered
//! to PNG and SVG ([`render`]), with the font compiled in.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// One written image.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotFile {
    pub path: PathBuf,
    /// Caption, e.g. "Joint positions".
    pub title: String,
    pub width: u32,
    pub height: u32,
    /// Share of pixels that are not background (PNG only; 0 for SVG).
    pub ink: f64,
}

impl PlotFile {
    pub fn is_png(&self) -> bool {
        self.path.extension().is_some_and(|e| e == "png")
    }
}

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

pub(super) const FONT: &str = "sans-serif";
pub(super) static FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Registers the bundled font once (for every style).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            let _ = plotters::style::register_font(FONT, style, FONT_BYTES);
        }
    });
}

pub(super) type Res = Result<(), String>;

/// `root` filled white, with the figure's title and caption on top; the
/// area below the title.
pub(super) fn framed<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    caption: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    root.fill(&WHITE).map_err(err)?;
    root.titled(&format!("{title} — {caption}"), (FONT, 22))
        .map_err(err)
}

pub(super) fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A figure drawable on any backend.
pub(super) trait Figure {
    fn size(&self) -> (u32, u32);
    fn title(&self) -> String;
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res;
}

/// Draws `fig` to `<dir>/<name>.png` and `.svg`.
pub(super) fn render<F: Figure>(
    fig: &F,
    dir: &Path,
    name: &str,
) -> Result<Vec<PlotFile>, PlotError> {
    let (w, h) = fig.size();
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let fail = |p: &Path, message: String| PlotError {
        path: p.display().to_string(),
        message,
    };
    // Pixels first (to measure the ink), then the files.
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&png, m))?;
        root.present().map_err(|e| fail(&png, err(e)))?;
    }
    let ink = buf
        .chunks_exact(3)
        .filter(|p| p != &[255, 255, 255])
        .count() as f64
        / (w as f64 * h as f64);
    {
        let root = BitMapBackend::new(&png, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&png, m))?;
        root.present().map_err(|e| fail(&png, err(e)))?;
    }
    {
        let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
        fig.draw(&root).map_err(|m| fail(&svg, m))?;
        root.present().map_err(|e| fail(&svg, err(e)))?;
    }
    let title = fig.title();
    Ok(vec![
        PlotFile {
            path: png,
            title: title.clone(),
            width: w,
            height: h,
            ink,
        },
        PlotFile {
            path: svg,
            title,
            width: w,
            height: h,
            ink: 0.0,
        },
    ])
}
