//! PNG figures with `plotters` (bitmap backend, text through `ab_glyph` with a bundled font):
//! [`top`] the top view of wind, buildings and trajectories (the paper's Fig. 2 style),
//! [`profile`] altitude and speeds along track, [`eval`] polar plots and Wh/km bars of an eval
//! run (Fig. 3b style). This module holds what they share: the font, colour maps, palettes,
//! city heights and writing a PNG safely.

pub mod eval;
pub mod profile;
pub mod top;

use crate::city::{self, City};
use crate::error::{Error, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// DejaVu Sans, subset to Latin-1 basics and the symbols the figures use (21 KB instead of
/// 740 KB; Bitstream Vera licence, assets/fonts/LICENSE-DejaVu.txt). Bundled so text renders
/// the same on any machine without fontconfig or freetype.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");

/// The family every figure uses.
pub const FAMILY: &str = "sans-serif";

static FONT_INIT: Once = Once::new();

/// Register the bundled font with plotters (once per process).
pub fn init_font() {
    FONT_INIT.call_once(|| {
        // The bytes are fixed at compile time and parsed by a unit test, so this cannot fail.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// Piecewise-linear colour map through evenly spaced anchors.
fn ramp(anchors: &[(u8, u8, u8)], t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let n = anchors.len() - 1;
    let x = t * n as f64;
    let k = (x.floor() as usize).min(n - 1);
    let f = x - k as f64;
    let (a, b) = (anchors[k], anchors[k + 1]);
    let mix = |p: u8, q: u8| (p as f64 + f * (q as f64 - p as f64)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Wind speed: the five quartile colours of matplotlib's *viridis* (perceptually uniform,
/// readable in grey and by most colour-blind readers), interpolated linearly.
pub fn wind_cmap(t: f64) -> RGBColor {
    ramp(
        &[
            (0x44, 0x01, 0x54),
            (0x3b, 0x52, 0x8b),
            (0x21, 0x91, 0x8c),
            (0x5e, 0xc9, 0x62),
            (0xfd, 0xe7, 0x25),
        ],
        t,
    )
}

/// Trajectory altitude: the quartile colours of matplotlib's *plasma*, distinct from viridis
/// so an altitude-coloured path stands out on a speed map.
pub fn altitude_cmap(t: f64) -> RGBColor {
    ramp(
        &[
            (0x0d, 0x08, 0x87),
            (0x7e, 0x03, 0xa8),
            (0xcc, 0x47, 0x78),
            (0xf8, 0x95, 0x40),
            (0xf0, 0xf9, 0x21),
        ],
        t,
    )
}

/// Lightest and darkest building grey: low roofs light, tall ones dark.
pub const BUILDING_GREY_LOW: u8 = 215;
pub const BUILDING_GREY_HIGH: u8 = 60;

/// Grey of a roof at `h` metres when the tallest is `hmax`.
pub fn building_grey(h: f64, hmax: f64) -> RGBColor {
    let t = if hmax > 0.0 {
        (h / hmax).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let g = (BUILDING_GREY_LOW as f64 + t * (BUILDING_GREY_HIGH as f64 - BUILDING_GREY_LOW as f64))
        .round() as u8;
    RGBColor(g, g, g)
}

/// Cells of a wind field that have no value (NaN): misty rose, unlike any map or grey.
pub const NO_DATA: RGBColor = RGBColor(0xff, 0xd7, 0xe0);

/// Colours of plans by method (matplotlib's *tab10* order).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x17, 0xbe, 0xcf),
];

/// Colour of the k-th distinct method.
pub fn method_colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// Building heights of a city on its horizontal grid (occupancy: top of the highest solid
/// voxel of each column).
#[derive(Debug, Clone)]
pub struct Heights {
    pub nx: usize,
    pub ny: usize,
    pub dx: f64,
    pub dy: f64,
    pub origin: [f64; 2],
    /// `[ny][nx]`, metres above ground.
    pub h: Vec<f64>,
}

impl Heights {
    pub fn load(path: &Path, cell: Option<f64>) -> Result<(Heights, Vec<String>)> {
        let (c, notes) = city::load(path, cell, crate::grid::DEFAULT_DZ)?;
        let h = match c {
            City::Heights(m) => Heights {
                nx: m.nx,
                ny: m.ny,
                dx: m.dx,
                dy: m.dy,
                origin: m.origin,
                h: m.heights.iter().map(|&v| v as f64).collect(),
            },
            City::Voxels(v) => {
                let g = v.grid;
                let mut h = vec![0.0; g.nx * g.ny];
                for k in 0..g.nz {
                    for j in 0..g.ny {
                        for i in 0..g.nx {
                            if v.solid[g.idx(k, j, i)] != 0 {
                                h[j * g.nx + i] = (k + 1) as f64 * g.dz;
                            }
                        }
                    }
                }
                Heights {
                    nx: g.nx,
                    ny: g.ny,
                    dx: g.dx,
                    dy: g.dy,
                    origin: [g.origin[0], g.origin[1]],
                    h,
                }
            }
        };
        Ok((h, notes))
    }

    pub fn extent(&self) -> [f64; 2] {
        [self.nx as f64 * self.dx, self.ny as f64 * self.dy]
    }

    pub fn max(&self) -> f64 {
        self.h.iter().copied().fold(0.0, f64::max)
    }
}

/// Legend labels for plans: the method, with the file stem added where methods repeat.
pub fn plan_labels(plans: &[crate::export::plan::PlanDoc]) -> Vec<String> {
    plans
        .iter()
        .map(|p| {
            let dup = plans.iter().filter(|q| q.method == p.method).count() > 1;
            if dup {
                let stem = p
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                format!("{} ({stem})", p.method)
            } else {
                p.method.clone()
            }
        })
        .collect()
}

/// Colour index per plan: one per distinct method, in order of first appearance.
pub fn method_indices(plans: &[crate::export::plan::PlanDoc]) -> Vec<usize> {
    let mut seen: Vec<&str> = Vec::new();
    plans
        .iter()
        .map(|p| match seen.iter().position(|m| *m == p.method) {
            Some(k) => k,
            None => {
                seen.push(&p.method);
                seen.len() - 1
            }
        })
        .collect()
}

/// Refuse an output that is not `.png` or whose folder does not exist, before any work.
pub fn check_png_out(flag: &str, out: &Path) -> Result<()> {
    let ok = out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !ok {
        return Err(Error::bad_arg(
            flag,
            format!(
                "{} must end in .png (figures are PNG images)",
                out.display()
            ),
            "name the output e.g. top.png",
        ));
    }
    if let Some(dir) = out.parent()
        && !dir.as_os_str().is_empty()
        && !dir.is_dir()
    {
        return Err(Error::bad_arg(
            flag,
            format!("the folder {} does not exist", dir.display()),
            format!("create it first (mkdir -p {})", dir.display()),
        ));
    }
    Ok(())
}

/// Draw into `OUT.partial.png` with `draw`, then rename, so a failure leaves no half image.
pub fn write_png<F>(out: &Path, size: (u32, u32), draw: F) -> Result<()>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> DrawResult<()>,
{
    init_font();
    let tmp: PathBuf = {
        let mut s = out.as_os_str().to_owned();
        s.push(".partial.png");
        PathBuf::from(s)
    };
    let result = (|| -> DrawResult<()> {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, out).map_err(|e| Error::io(out, e)),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(Error::bad_file(
                out,
                format!("the figure could not be drawn or written ({e})"),
                "check that the folder is writable and the disk is not full",
            ))
        }
    }
}

/// Errors inside drawing code, as text (plotters' error types are generic over the backend).
pub type DrawResult<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// A vertical colour bar: `lo..hi` coloured by `cmap`, ticks and values on its right, `desc`
/// (quantity and unit) rotated beside them. Drawn by hand in pixels rather than as a plotters
/// chart, whose tick labels the ab_glyph text layout misplaces by about their width.
pub fn colour_bar(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    lo: f64,
    hi: f64,
    desc: &str,
    cmap: &dyn Fn(f64) -> RGBColor,
) -> DrawResult<()> {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let (_, h) = area.dim_in_pixel();
    let (top, bot) = (14i32, h as i32 - 14);
    let (x0, x1) = (8i32, 26i32);
    if bot <= top + 10 {
        return Ok(());
    }
    let span = (bot - top) as f64;
    for py in top..bot {
        let t = (bot as f64 - py as f64 - 0.5) / span;
        area.draw(&Rectangle::new([(x0, py), (x1, py + 1)], cmap(t).filled()))?;
    }
    area.draw(&Rectangle::new(
        [(x0, top), (x1, bot)],
        BLACK.stroke_width(1),
    ))?;
    let step = nice_ceil((hi - lo) / 5.0);
    let label = TextStyle::from((FAMILY, 13).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let mut v = (lo / step).ceil() * step;
    let mut widest = 0;
    while v <= hi + 1e-9 * step {
        let py = (bot as f64 - (v - lo) / (hi - lo) * span).round() as i32;
        area.draw(&PathElement::new(
            vec![(x1, py), (x1 + 4, py)],
            BLACK.stroke_width(1),
        ))?;
        let text = tick(v);
        area.draw_text(&text, &label, (x1 + 7, py))?;
        widest = widest.max(8 * text.chars().count() as i32);
        v += step;
    }
    let d = TextStyle::from((FAMILY, 14).into_font().transform(FontTransform::Rotate270))
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw_text(desc, &d, (x1 + 7 + widest + 12, (top + bot) / 2))?;
    Ok(())
}

/// Tick label: up to two decimals, trailing zeros dropped ("200", "2.5").
pub fn tick(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// Round `v` up to 1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 × a power of ten (axis and colour-bar ends).
pub fn nice_ceil(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(v.log10().floor());
    for m in [1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0] {
        if m * p >= v * (1.0 - 1e-12) {
            return m * p;
        }
    }
    10.0 * p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_font_parses() {
        assert!(plotters::style::register_font("geowind-test", FontStyle::Normal, FONT).is_ok());
    }

    #[test]
    fn colour_maps_hit_their_anchors() {
        assert_eq!(wind_cmap(0.0), RGBColor(0x44, 0x01, 0x54));
        assert_eq!(wind_cmap(1.0), RGBColor(0xfd, 0xe7, 0x25));
        assert_eq!(wind_cmap(0.5), RGBColor(0x21, 0x91, 0x8c));
        assert_eq!(wind_cmap(f64::NAN), wind_cmap(0.0));
        assert_eq!(building_grey(10.0, 10.0), RGBColor(60, 60, 60));
        assert_eq!(building_grey(0.0, 10.0), RGBColor(215, 215, 215));
    }

    #[test]
    fn nice_ceil_rounds_up() {
        assert_eq!(nice_ceil(7.3), 8.0);
        assert_eq!(nice_ceil(8.1), 10.0);
        assert_eq!(nice_ceil(2.1), 2.5);
        assert_eq!(nice_ceil(0.045), 0.05);
        assert_eq!(nice_ceil(100.0), 100.0);
    }
}
