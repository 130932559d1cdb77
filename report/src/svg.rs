//! What the maps and the plots share: the font they ask for, text
//! escaping, and one colour per UAV.

/// The font family every figure asks for. A named family first: the PNG
/// renderer resolves names against the fonts it loaded, and a generic
/// `sans-serif` alone resolved to nothing there (maps rendered without any
/// text). The generic name stays as the fallback for browsers.
pub const FONT_FAMILY: &str = "DejaVu Sans, sans-serif";

/// Distinguishable on white, colour-blind safe first (Okabe-Ito), then more.
const PALETTE: [&str; 12] = [
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000", "#7F3C8D", "#11A579",
    "#3969AC", "#E73F74",
];

/// The colour of UAV `u` in maps and plots.
pub fn colour(u: usize) -> &'static str {
    PALETTE[u % PALETTE.len()]
}

/// Text and attribute values, escaped for SVG.
pub fn escape(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
