//! Top view (the paper's Fig. 2 style): wind speed at one altitude as a colour map with
//! horizontal arrows, building footprints in grey by height, start and goal, and trajectories
//! coloured by method or by altitude.

use super::{
    DrawResult, FAMILY, Heights, NO_DATA, altitude_cmap, building_grey, colour_bar, method_colour,
    method_indices, nice_ceil, plan_labels, tick, wind_cmap, write_png,
};
use crate::error::{Error, Result};
use crate::export::plan::PlanDoc;
use crate::grid::Grid3;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// How trajectories are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorBy {
    /// One colour per method, with a legend.
    Method,
    /// Each segment by its mean altitude, with a colour bar.
    Altitude,
}

/// The horizontal wind at one altitude on the city grid, `[ny][nx]` of (u, v, ‖u‖); NaN where
/// the field has no value.
#[derive(Debug, Clone)]
pub struct Slice {
    pub altitude: f64,
    pub uvs: Vec<[f64; 3]>,
}

/// Read a wind field (`io::npy::read_vector_field` + sidecar), check it lies on the city's
/// horizontal grid and covers `altitude`, and interpolate linearly in z between the two layers
/// whose cell centres bracket it (the nearest layer below the first or above the last centre).
///
/// Notes about the file (no sidecar, NaN cells) go to stderr; with `predicted`, the NaN note is
/// left out: a predicted field is NaN outside its corridor by design (docs/predict.md).
pub fn wind_slice(path: &Path, city: &Heights, altitude: f64, predicted: bool) -> Result<Slice> {
    let vol = crate::export::vtk::load_wind(path)?;
    let nan_note = vol.nan_note.iter().filter(|_| !predicted);
    for n in vol.notes.iter().chain(nan_note) {
        eprintln!("note: {n}");
    }
    let g: Grid3 = vol.grid;
    let same = g.nx == city.nx
        && g.ny == city.ny
        && (g.dx - city.dx).abs() < 1e-6 * city.dx
        && (g.dy - city.dy).abs() < 1e-6 * city.dy
        && (g.origin[0] - city.origin[0]).abs() < 1e-6 * city.dx
        && (g.origin[1] - city.origin[1]).abs() < 1e-6 * city.dy;
    if !same {
        return Err(Error::bad_file(
            path,
            format!(
                "lies on a different grid than the city: field {} × {} cells of {} × {} m from ({}, {}), city {} × {} cells of {} × {} m from ({}, {})",
                g.nx,
                g.ny,
                g.dx,
                g.dy,
                g.origin[0],
                g.origin[1],
                city.nx,
                city.ny,
                city.dx,
                city.dy,
                city.origin[0],
                city.origin[1]
            ),
            "render a field computed for this city (same nx, ny, dx, dy and origin in its sidecar)",
        ));
    }
    let (z0, z1) = (g.origin[2], g.origin[2] + g.nz as f64 * g.dz);
    if !(altitude >= z0 && altitude <= z1) {
        return Err(Error::bad_arg(
            "--altitude",
            format!(
                "{altitude} m is outside the field {} ({z0}–{z1} m)",
                path.display()
            ),
            format!(
                "give an altitude between {z0} and {z1} m, e.g. --altitude {}",
                (0.5 * (z0 + z1)).round()
            ),
        ));
    }
    // Layer index as a continuous coordinate of the cell centres.
    let s = ((altitude - z0) / g.dz - 0.5).clamp(0.0, (g.nz - 1) as f64);
    let k0 = s.floor() as usize;
    let k1 = (k0 + 1).min(g.nz - 1);
    let f = s - k0 as f64;
    let mut uvs = Vec::with_capacity(g.nx * g.ny);
    for j in 0..g.ny {
        for i in 0..g.nx {
            let a = &vol.data[g.idx(k0, j, i) * 3..g.idx(k0, j, i) * 3 + 3];
            let b = &vol.data[g.idx(k1, j, i) * 3..g.idx(k1, j, i) * 3 + 3];
            let c: Vec<f64> = (0..3)
                .map(|m| (1.0 - f) * a[m] as f64 + f * b[m] as f64)
                .collect();
            let speed = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            uvs.push([c[0], c[1], speed]);
        }
    }
    Ok(Slice { altitude, uvs })
}

/// Everything a top view shows.
pub struct TopView<'a> {
    pub city: &'a Heights,
    pub wind: Option<&'a Slice>,
    pub plans: &'a [PlanDoc],
    pub color_by: ColorBy,
    pub title: String,
}

/// Where the plot area landed in the image, for the user (and tests) to locate things.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    /// Plot area in pixels: x from `x0` to `x1`, y from `y0` (top) to `y1`, exclusive ends.
    pub x0: i32,
    pub x1: i32,
    pub y0: i32,
    pub y1: i32,
}

const TITLE_H: u32 = 34;
const LEFT: u32 = 72;
const BOTTOM: u32 = 48;
const RIGHT_MARGIN: u32 = 14;
const BAR_W: u32 = 96;

/// Draw the top view to `out` (PNG). The plot area has equal metres per pixel in x and y, its
/// long side `long_px` pixels.
pub fn render(view: &TopView, out: &Path, long_px: u32) -> Result<Layout> {
    let c = view.city;
    let [ex, ey] = c.extent();
    let scale = long_px as f64 / ex.max(ey);
    let pw = ((ex * scale).round() as u32).max(120);
    let ph = ((ey * scale).round() as u32).max(120);
    let n_bars = 1 + view.wind.is_some() as u32 + (view.color_by == ColorBy::Altitude) as u32;
    let width = LEFT + pw + RIGHT_MARGIN + n_bars * BAR_W;
    let height = TITLE_H + ph.max(300) + BOTTOM;
    let mut layout = Layout {
        width,
        height,
        x0: 0,
        x1: 0,
        y0: 0,
        y1: 0,
    };
    write_png(out, (width, height), |root| {
        layout = draw(root, view, pw, ph, n_bars)?;
        layout.width = width;
        layout.height = height;
        Ok(())
    })?;
    Ok(layout)
}

fn draw(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    view: &TopView,
    pw: u32,
    ph: u32,
    n_bars: u32,
) -> DrawResult<Layout> {
    let c = view.city;
    let (title, body) = root.split_vertically(TITLE_H);
    title.draw_text(
        &view.title,
        &TextStyle::from((FAMILY, 17).into_font()).color(&BLACK),
        (10, 8),
    )?;
    let (left, bars) = body.split_horizontally(LEFT + pw + RIGHT_MARGIN);
    let (plot_area, _) = left.split_vertically(ph + BOTTOM);
    let [ex, ey] = c.extent();
    let (ox, oy) = (c.origin[0], c.origin[1]);
    let mut chart = ChartBuilder::on(&plot_area)
        .margin_right(RIGHT_MARGIN)
        .set_label_area_size(LabelAreaPosition::Left, LEFT)
        .set_label_area_size(LabelAreaPosition::Bottom, BOTTOM)
        .build_cartesian_2d(ox..ox + ex, oy..oy + ey)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (east), m")
        .y_desc("y (north), m")
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .draw()?;

    // Wind colour map (open ground only; buildings are drawn over it).
    let hmax = c.max();
    let vmax = view
        .wind
        .map(|w| {
            nice_ceil(
                w.uvs
                    .iter()
                    .map(|u| u[2])
                    .filter(|s| s.is_finite())
                    .fold(0.0, f64::max),
            )
        })
        .unwrap_or(1.0);
    let cell = |j: usize, i: usize| {
        let x = ox + i as f64 * c.dx;
        let y = oy + j as f64 * c.dy;
        [(x, y), (x + c.dx, y + c.dy)]
    };
    if let Some(w) = view.wind {
        chart.draw_series(
            (0..c.ny)
                .flat_map(|j| (0..c.nx).map(move |i| (j, i)))
                .filter_map(|(j, i)| {
                    if c.h[j * c.nx + i] > 0.0 {
                        return None;
                    }
                    let s = w.uvs[j * c.nx + i][2];
                    let col = if s.is_finite() {
                        wind_cmap(s / vmax)
                    } else {
                        NO_DATA
                    };
                    Some(Rectangle::new(cell(j, i), col.filled()))
                }),
        )?;
    }
    // Buildings, grey by roof height.
    chart.draw_series(
        (0..c.ny)
            .flat_map(|j| (0..c.nx).map(move |i| (j, i)))
            .filter(|&(j, i)| c.h[j * c.nx + i] > 0.0)
            .map(|(j, i)| {
                Rectangle::new(cell(j, i), building_grey(c.h[j * c.nx + i], hmax).filled())
            }),
    )?;
    // Arrows of the horizontal wind on a coarse lattice (about 18 across the long side), the
    // mean of the open, finite cells of each block; the longest arrow is 0.9 block.
    if let Some(w) = view.wind {
        let step = ((c.nx.max(c.ny) as f64 / 18.0).round() as usize).max(1);
        let mut arrows = Vec::new();
        // Whole blocks only, centred in the map, so no arrow pokes out of it.
        let (oj, oi) = ((c.ny % step) / 2, (c.nx % step) / 2);
        for bj in (oj..c.ny.saturating_sub(step - 1)).step_by(step) {
            for bi in (oi..c.nx.saturating_sub(step - 1)).step_by(step) {
                let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
                for j in bj..bj + step {
                    for i in bi..bi + step {
                        let u = w.uvs[j * c.nx + i];
                        if u[0].is_finite() && u[1].is_finite() && c.h[j * c.nx + i] <= 0.0 {
                            su += u[0];
                            sv += u[1];
                            n += 1;
                        }
                    }
                }
                if n * 2 >= step * step {
                    let cx = ox + (bi as f64 + 0.5 * step as f64) * c.dx;
                    let cy = oy + (bj as f64 + 0.5 * step as f64) * c.dy;
                    arrows.push((cx, cy, su / n as f64, sv / n as f64));
                }
            }
        }
        let umax = arrows.iter().map(|a| a.2.hypot(a.3)).fold(0.0, f64::max);
        if umax > 0.0 {
            let len = 0.9 * step as f64 * c.dx.min(c.dy) / umax;
            for (cx, cy, u, v) in arrows {
                let (dx, dy) = (u * len, v * len);
                let (x0, y0) = (cx - 0.5 * dx, cy - 0.5 * dy);
                let (x1, y1) = (cx + 0.5 * dx, cy + 0.5 * dy);
                let hl = 0.3 * dx.hypot(dy);
                if hl <= 0.0 {
                    continue;
                }
                let ang = dy.atan2(dx);
                let head = |a: f64| (x1 - hl * (ang + a).cos(), y1 - hl * (ang + a).sin());
                let style = RGBColor(20, 20, 20).stroke_width(1);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x0, y0), (x1, y1)],
                    style,
                )))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![head(0.45), (x1, y1), head(-0.45)],
                    style,
                )))?;
            }
        }
    }
    // Trajectories: a dark casing under a coloured line, so they read on any background.
    let labels = plan_labels(view.plans);
    let idx = method_indices(view.plans);
    let (zlo, zhi) = z_range(view.plans);
    // plotters pulls points outside the axes onto the border, so a plan for another city would
    // be drawn along the edge: keep only the runs of nodes inside the map.
    let inside = |x: f64, y: f64| x >= ox && x <= ox + ex && y >= oy && y <= oy + ey;
    for (p, plan) in view.plans.iter().enumerate() {
        let mut runs: Vec<Vec<&crate::export::plan::Node>> = vec![Vec::new()];
        for n in &plan.nodes {
            if inside(n.pos[0], n.pos[1]) {
                runs.last_mut().expect("never empty").push(n);
            } else if !runs.last().expect("never empty").is_empty() {
                runs.push(Vec::new());
            }
        }
        runs.retain(|r| r.len() > 1);
        for run in &runs {
            let pts: Vec<(f64, f64)> = run.iter().map(|n| (n.pos[0], n.pos[1])).collect();
            chart.draw_series(std::iter::once(PathElement::new(
                pts,
                BLACK.stroke_width(5),
            )))?;
        }
        match view.color_by {
            ColorBy::Method => {
                let col = method_colour(idx[p]);
                chart
                    .draw_series(runs.iter().map(|run| {
                        PathElement::new(
                            run.iter().map(|n| (n.pos[0], n.pos[1])).collect::<Vec<_>>(),
                            col.stroke_width(3),
                        )
                    }))?
                    .label(labels[p].clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22, y)], col.stroke_width(3))
                    });
            }
            ColorBy::Altitude => {
                chart.draw_series(runs.iter().flat_map(|run| run.windows(2)).map(|w| {
                    let z = 0.5 * (w[0].pos[2] + w[1].pos[2]);
                    let col = altitude_cmap((z - zlo) / (zhi - zlo));
                    PathElement::new(
                        vec![(w[0].pos[0], w[0].pos[1]), (w[1].pos[0], w[1].pos[1])],
                        col.stroke_width(3),
                    )
                }))?;
            }
        }
    }
    // Start and goal of every plan (identical ones drawn once over each other).
    if !view.plans.is_empty() {
        let green = RGBColor(0x00, 0xb0, 0x3c);
        let red = RGBColor(0xe0, 0x10, 0x10);
        chart
            .draw_series(
                view.plans
                    .iter()
                    .filter(|p| inside(p.start[0], p.start[1]))
                    .flat_map(|p| {
                        [
                            Circle::new((p.start[0], p.start[1]), 7, BLACK.filled()),
                            Circle::new((p.start[0], p.start[1]), 5, green.filled()),
                        ]
                    }),
            )?
            .label("start")
            .legend(move |(x, y)| Circle::new((x + 11, y), 5, green.filled()));
        chart
            .draw_series(
                view.plans
                    .iter()
                    .filter(|p| inside(p.goal[0], p.goal[1]))
                    .flat_map(|p| {
                        [
                            TriangleMarker::new((p.goal[0], p.goal[1]), 10, BLACK.filled()),
                            TriangleMarker::new((p.goal[0], p.goal[1]), 7, red.filled()),
                        ]
                    }),
            )?
            .label("goal")
            .legend(move |(x, y)| TriangleMarker::new((x + 11, y), 7, red.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FAMILY, 13))
            .draw()?;
    }
    let (xr, yr) = chart.plotting_area().get_pixel_range();

    // Colour bars: buildings, wind, altitude.
    let bar_areas = bars.split_evenly((1, n_bars as usize));
    let bar_h = ph.max(300) + BOTTOM / 2;
    let mut k = 0;
    let grey = move |t: f64| building_grey(t * hmax.max(1e-9), hmax.max(1e-9));
    let (ba, _) = bar_areas[k].split_vertically(bar_h - 30);
    colour_bar(&ba, 0.0, hmax.max(1.0), "building height, m", &grey)?;
    k += 1;
    if let Some(w) = view.wind {
        let (ba, rest) = bar_areas[k].split_vertically(bar_h - 30);
        colour_bar(
            &ba,
            0.0,
            vmax,
            &format!("wind speed at {:.0} m, m/s", w.altitude),
            &wind_cmap,
        )?;
        if w.uvs.iter().any(|u| !u[2].is_finite()) {
            rest.draw(&Rectangle::new([(8, 4), (24, 18)], NO_DATA.filled()))?;
            rest.draw(&Rectangle::new([(8, 4), (24, 18)], BLACK.stroke_width(1)))?;
            rest.draw_text(
                "no data",
                &TextStyle::from((FAMILY, 13).into_font()).color(&BLACK),
                (30, 4),
            )?;
        }
        k += 1;
    }
    if view.color_by == ColorBy::Altitude {
        let (ba, _) = bar_areas[k].split_vertically(bar_h - 30);
        colour_bar(&ba, zlo, zhi, "trajectory altitude, m", &altitude_cmap)?;
    }
    Ok(Layout {
        width: 0,
        height: 0,
        x0: xr.start,
        x1: xr.end,
        y0: yr.start,
        y1: yr.end,
    })
}

/// Altitude range over all plans, widened to at least 1 m.
fn z_range(plans: &[PlanDoc]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in plans {
        for n in &p.nodes {
            lo = lo.min(n.pos[2]);
            hi = hi.max(n.pos[2]);
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1.0 {
        let m = 0.5 * (lo + hi);
        (m - 0.5, m + 0.5)
    } else {
        (lo.floor(), hi.ceil())
    }
}

/// The wind field `render_plan` draws under a plan, in place of the plan's own planning field.
pub struct Context<'a> {
    pub path: &'a Path,
    /// Its name in the picture's title, e.g. "CFD".
    pub label: &'a str,
    /// A predicted field: NaN outside its corridor by design, so not reported.
    pub predicted: bool,
}

/// `geowind plan --png`: the top view of the plan just made, on its city, over its planning
/// wind field when it was planned with one (at the plan's mean altitude), else buildings only.
pub fn render_plan(
    doc: &serde_json::Value,
    city: &Path,
    cell: Option<f64>,
    context: Option<Context<'_>>,
    png: &Path,
) -> Result<()> {
    let plan = PlanDoc::from_value(Path::new("plan"), doc.clone())?;
    let (heights, _) = Heights::load(city, cell)?;
    // The wind drawn under the plan: the caller's context field (the CFD, or the predicted
    // field), else the plan's own planning field file, if any.
    let own: Option<PathBuf> = doc
        .get("planning_wind")
        .filter(|w| w.get("kind").and_then(|k| k.as_str()) == Some("field"))
        .and_then(|w| w.get("file"))
        .and_then(|f| f.as_str())
        .map(PathBuf::from);
    let field: Option<(PathBuf, String, bool)> = context
        .map(|c| (c.path.to_path_buf(), c.label.to_string(), c.predicted))
        .or_else(|| own.map(|p| (p, "planning field".to_string(), false)));
    let z = plan.nodes.iter().map(|n| n.pos[2]).sum::<f64>() / plan.nodes.len() as f64;
    let slice = match &field {
        Some((f, _, predicted)) => Some(wind_slice(f, &heights, z, *predicted)?),
        None => None,
    };
    let plans = [plan];
    let view = TopView {
        city: &heights,
        wind: slice.as_ref(),
        plans: &plans,
        color_by: ColorBy::Method,
        title: format!(
            "{}: {} plan, {:.2} Wh/km{}",
            city.display(),
            plans[0].method,
            plans[0].wh_per_km.unwrap_or(f64::NAN),
            field.as_ref().map_or(String::new(), |(_, l, _)| format!(
                "; wind: {l} at {z:.0} m"
            ))
        ),
    };
    render(&view, png, 720)?;
    eprintln!("plan: top view → {}", png.display());
    Ok(())
}
