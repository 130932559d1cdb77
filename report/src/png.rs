//! SVG to PNG for the figures (maps and plots), so they can be looked at
//! anywhere.
//!
//! Text needs a font, and the figures must not depend on which fonts a
//! machine has: resvg resolves the generic `sans-serif` to a fixed name
//! (Arial) that a Linux machine seldom has, and then draws no text at all
//! (the maps were rendered without a title, ids or legend that way). So
//! the renderer carries its font: DejaVu Sans, regular and bold, embedded
//! in the binary (`report/fonts/`, Bitstream Vera licence). The figures
//! name it ([`crate::svg::FONT_FAMILY`]) and every generic family resolves
//! to it, so the PNGs are the same on every machine. System fonts are not
//! loaded.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use resvg::usvg::fontdb;
use thiserror::Error;

/// Why a figure could not be rendered.
#[derive(Debug, Error)]
pub enum PngRenderError {
    #[error("the SVG does not parse: {0}")]
    Parse(#[from] resvg::usvg::Error),
    #[error("the figure has no area ({width} x {height})")]
    Empty { width: u32, height: u32 },
    #[error("cannot write {path}: {detail}")]
    Write { path: PathBuf, detail: String },
}

/// The embedded faces (about 1.4 MiB together).
const FACES: [&[u8]; 2] = [include_bytes!("../fonts/DejaVuSans.ttf"), include_bytes!("../fonts/DejaVuSans-Bold.ttf")];
/// Their family name, which every generic family is pointed at.
const FAMILY: &str = "DejaVu Sans";

/// The figures' fonts. Build once, render many.
pub fn fonts() -> Arc<fontdb::Database> {
    let mut db = fontdb::Database::new();
    for face in FACES {
        db.load_font_data(face.to_vec());
    }
    db.set_sans_serif_family(FAMILY);
    db.set_serif_family(FAMILY);
    db.set_monospace_family(FAMILY);
    db.set_cursive_family(FAMILY);
    db.set_fantasy_family(FAMILY);
    Arc::new(db)
}

/// Rasterise an SVG document at its own size.
pub fn render(svg: &str, fonts: &Arc<fontdb::Database>) -> Result<resvg::tiny_skia::Pixmap, PngRenderError> {
    let opt = resvg::usvg::Options { fontdb: fonts.clone(), ..resvg::usvg::Options::default() };
    let tree = resvg::usvg::Tree::from_str(svg, &opt)?;
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or(PngRenderError::Empty { width: size.width(), height: size.height() })?;
    resvg::render(&tree, resvg::tiny_skia::Transform::default(), &mut pixmap.as_mut());
    Ok(pixmap)
}

/// Rasterise an SVG document to a PNG file at its own size.
pub fn svg_to_png(svg: &str, path: &Path, fonts: &Arc<fontdb::Database>) -> Result<(), PngRenderError> {
    render(svg, fonts)?
        .save_png(path)
        .map_err(|e| PngRenderError::Write { path: path.to_owned(), detail: e.to_string() })
}
