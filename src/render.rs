//! SVG to PNG for the experiments' figures, so they can be looked at
//! anywhere. Text needs a font: system fonts are loaded (DejaVu on the
//! machines this runs on); without any, the PNG has no labels but is
//! otherwise complete, and the SVG is always written.

use std::path::Path;

use anyhow::{Context, Result};

/// Rasterise an SVG document to a PNG file at its own size.
pub fn svg_to_png(svg: &str, path: &Path) -> Result<()> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_system_fonts();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).context("the SVG does not parse")?;
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).context("empty figure")?;
    resvg::render(&tree, resvg::tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.save_png(path).with_context(|| format!("cannot write {}", path.display()))
}
