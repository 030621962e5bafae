//! Figures of an evaluation run (docs/render.md, "missions.jsonl"): polar plots of mean
//! altitude, ground speed and drag against the relative wind angle ψ per method (the paper's
//! Fig. 3b style, means over 30° bins of ψ) and a bar chart of CFD Wh/km per regime and method.

use super::{DrawResult, FAMILY, method_colour, nice_ceil, write_png};
use crate::error::{Error, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One line of missions.jsonl: one mission flown by one method.
#[derive(Debug, Clone, Deserialize)]
pub struct Mission {
    pub method: String,
    /// Relative wind angle, degrees: between the start→goal direction and the direction the
    /// wind blows toward; 0 = pure tailwind, 180 = pure headwind.
    pub psi_deg: f64,
    /// "tail", "head" or "cross" (as the eval classified it).
    pub regime: String,
    pub cfd_wh_per_km: Option<f64>,
    pub mean_altitude_m: Option<f64>,
    pub mean_ground_speed_ms: Option<f64>,
    pub mean_drag_n: Option<f64>,
    pub feasible: bool,
}

/// Bin width of ψ, degrees.
pub const BIN_DEG: f64 = 30.0;

/// Read `DIR/missions.jsonl`. Blank lines are skipped; every other line must be a mission, and
/// feasible missions need finite numbers (infeasible ones may leave them null).
pub fn load(dir: &Path) -> Result<Vec<Mission>> {
    let fix_dir = "give the folder an eval run wrote (it holds missions.jsonl, docs/render.md)";
    if !dir.is_dir() {
        return Err(Error::bad_arg(
            "--dir",
            format!("{} is not a folder", dir.display()),
            fix_dir,
        ));
    }
    let path: PathBuf = dir.join("missions.jsonl");
    if !path.exists() {
        return Err(Error::bad_arg(
            "--dir",
            format!("{} has no missions.jsonl", dir.display()),
            fix_dir,
        ));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let fix = "one JSON object per line with method, psi_deg, regime, cfd_wh_per_km, mean_altitude_m, mean_ground_speed_ms, mean_drag_n, feasible (docs/render.md)";
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let m: Mission = serde_json::from_str(line).map_err(|e| {
            Error::bad_file(&path, format!("line {}: not a mission ({e})", ln + 1), fix)
        })?;
        let nums = [
            m.cfd_wh_per_km,
            m.mean_altitude_m,
            m.mean_ground_speed_ms,
            m.mean_drag_n,
        ];
        if !m.psi_deg.is_finite()
            || (m.feasible && nums.iter().any(|v| !v.is_some_and(f64::is_finite)))
        {
            return Err(Error::bad_file(
                &path,
                format!(
                    "line {}: a feasible mission needs finite psi_deg and numbers (null only when infeasible)",
                    ln + 1
                ),
                fix,
            ));
        }
        out.push(m);
    }
    if out.is_empty() {
        return Err(Error::bad_file(&path, "has no missions", fix));
    }
    if !out.iter().any(|m| m.feasible) {
        return Err(Error::bad_file(
            &path,
            format!(
                "has {} missions but none is feasible; nothing to plot",
                out.len()
            ),
            "check the eval run's log for why every plan failed",
        ));
    }
    Ok(out)
}

/// Distinct values in order of first appearance.
fn distinct<'a>(it: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for s in it {
        if !v.iter().any(|x| x == s) {
            v.push(s.to_string());
        }
    }
    v
}

/// ψ folded into [0, 360).
fn wrap(psi: f64) -> f64 {
    psi.rem_euclid(360.0)
}

/// Per method, the mean of `value` over feasible missions in each ψ bin (bin b covers
/// [b·30° − 15°, b·30° + 15°), centred on b·30°); None for empty bins.
pub fn binned(
    missions: &[Mission],
    method: &str,
    value: impl Fn(&Mission) -> Option<f64>,
) -> Vec<Option<f64>> {
    let nb = (360.0 / BIN_DEG) as usize;
    let mut sum = vec![0.0; nb];
    let mut n = vec![0usize; nb];
    for m in missions.iter().filter(|m| m.feasible && m.method == method) {
        if let Some(v) = value(m) {
            let b = ((wrap(m.psi_deg + 0.5 * BIN_DEG) / BIN_DEG).floor() as usize) % nb;
            sum[b] += v;
            n[b] += 1;
        }
    }
    (0..nb)
        .map(|b| (n[b] > 0).then(|| sum[b] / n[b] as f64))
        .collect()
}

/// Mean, sample standard deviation and count of Wh/km of feasible missions of one regime and
/// method.
pub fn wh_stats(missions: &[Mission], regime: &str, method: &str) -> (f64, f64, usize) {
    let v: Vec<f64> = missions
        .iter()
        .filter(|m| m.feasible && m.regime == regime && m.method == method)
        .filter_map(|m| m.cfd_wh_per_km)
        .collect();
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, 0);
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    (mean, sd, n)
}

pub const POLAR_W: u32 = 1320;
pub const POLAR_H: u32 = 520;
pub const BARS_W: u32 = 900;
pub const BARS_H: u32 = 560;

/// Write `PREFIX_polar.png` and `PREFIX_wh_per_km.png`; returns their paths.
pub fn render(missions: &[Mission], prefix: &Path) -> Result<[PathBuf; 2]> {
    let name = |suffix: &str| {
        let mut s = prefix.as_os_str().to_owned();
        s.push(suffix);
        PathBuf::from(s)
    };
    let polar = name("_polar.png");
    let bars = name("_wh_per_km.png");
    let methods = distinct(missions.iter().map(|m| m.method.as_str()));
    write_png(&polar, (POLAR_W, POLAR_H), |root| {
        draw_polars(root, missions, &methods)
    })?;
    write_png(&bars, (BARS_W, BARS_H), |root| {
        draw_bars(root, missions, &methods)
    })?;
    Ok([polar, bars])
}

type Getter = fn(&Mission) -> Option<f64>;

fn draw_polars(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    missions: &[Mission],
    methods: &[String],
) -> DrawResult<()> {
    let (body, legend) = root.split_vertically(POLAR_H - 44);
    let panels = body.split_evenly((1, 3));
    let quantities: [(&str, Getter); 3] = [
        ("mean altitude, m", |m| m.mean_altitude_m),
        ("mean ground speed, m/s", |m| m.mean_ground_speed_ms),
        ("mean drag, N", |m| m.mean_drag_n),
    ];
    for (panel, (title, get)) in panels.iter().zip(quantities) {
        let series: Vec<Vec<Option<f64>>> =
            methods.iter().map(|me| binned(missions, me, get)).collect();
        let rmax = nice_ceil(
            series
                .iter()
                .flatten()
                .flatten()
                .copied()
                .fold(0.0, f64::max),
        );
        polar_panel(panel, title, rmax, &series)?;
    }
    // Shared legend: one swatch per method.
    let style = TextStyle::from((FAMILY, 14).into_font()).color(&BLACK);
    let mut x = 20;
    for (k, m) in methods.iter().enumerate() {
        let col = method_colour(k);
        legend.draw(&PathElement::new(
            vec![(x, 20), (x + 26, 20)],
            col.stroke_width(3),
        ))?;
        legend.draw(&Circle::new((x + 13, 20), 4, col.filled()))?;
        legend.draw_text(m, &style, (x + 32, 12))?;
        x += 52 + 9 * m.chars().count() as i32;
    }
    legend.draw_text(
        "ψ = relative wind angle (0° tailwind, 180° headwind); means of feasible missions per 30° bin",
        &TextStyle::from((FAMILY, 13).into_font()).color(&RGBColor(70, 70, 70)),
        (x + 20, 13),
    )?;
    Ok(())
}

/// One polar panel: ψ clockwise from the top, radius = value from 0 (centre) to `rmax`.
fn polar_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    title: &str,
    rmax: f64,
    series: &[Vec<Option<f64>>],
) -> DrawResult<()> {
    let lim = 1.3 * rmax;
    let mut c = ChartBuilder::on(area)
        .margin(6)
        .caption(title, (FAMILY, 16))
        .build_cartesian_2d(-lim..lim, -lim..lim)?;
    let at = |psi_deg: f64, r: f64| {
        let a = psi_deg.to_radians();
        (r * a.sin(), r * a.cos())
    };
    let ring = RGBColor(200, 200, 200);
    let small = TextStyle::from((FAMILY, 12).into_font()).color(&RGBColor(80, 80, 80));
    for k in 1..=4 {
        let r = rmax * k as f64 / 4.0;
        c.draw_series(std::iter::once(PathElement::new(
            (0..=120).map(|t| at(3.0 * t as f64, r)).collect::<Vec<_>>(),
            ring.stroke_width(1),
        )))?;
        c.draw_series(std::iter::once(Text::new(
            super::tick(r),
            at(22.0, r),
            small.clone(),
        )))?;
    }
    for k in 0..12 {
        let psi = 30.0 * k as f64;
        c.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), at(psi, rmax)],
            ring.stroke_width(1),
        )))?;
        let (x, y) = at(psi, 1.14 * rmax);
        let label = format!("{psi:.0}°");
        c.draw_series(std::iter::once(Text::new(
            label,
            (x - 0.06 * rmax, y + 0.03 * rmax),
            small.clone(),
        )))?;
    }
    for (k, s) in series.iter().enumerate() {
        let col = method_colour(k);
        // Closed curve through the filled bins, in ψ order, broken at empty bins.
        let nb = s.len();
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut runs = Vec::new();
        for b in 0..=nb {
            match s[b % nb] {
                Some(v) => run.push(at(b as f64 * BIN_DEG, v)),
                None => {
                    if run.len() > 1 {
                        runs.push(std::mem::take(&mut run));
                    }
                    run.clear();
                }
            }
        }
        if run.len() > 1 {
            runs.push(run);
        }
        for r in runs {
            c.draw_series(std::iter::once(PathElement::new(r, col.stroke_width(2))))?;
        }
        c.draw_series(
            s.iter()
                .enumerate()
                .filter_map(|(b, v)| v.map(|v| at(b as f64 * BIN_DEG, v)))
                .map(|p| Circle::new(p, 4, col.filled())),
        )?;
    }
    Ok(())
}

/// Regimes in the conventional order, then any others as they appear.
fn regimes(missions: &[Mission]) -> Vec<String> {
    let mut v: Vec<String> = ["tail", "cross", "head"]
        .into_iter()
        .filter(|r| missions.iter().any(|m| m.regime == *r))
        .map(String::from)
        .collect();
    for r in distinct(missions.iter().map(|m| m.regime.as_str())) {
        if !v.contains(&r) {
            v.push(r);
        }
    }
    v
}

fn draw_bars(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    missions: &[Mission],
    methods: &[String],
) -> DrawResult<()> {
    let regs = regimes(missions);
    let stats: Vec<Vec<(f64, f64, usize)>> = regs
        .iter()
        .map(|r| methods.iter().map(|m| wh_stats(missions, r, m)).collect())
        .collect();
    let ymax = nice_ceil(
        stats
            .iter()
            .flatten()
            .filter(|s| s.2 > 0)
            .map(|s| s.0 + s.1)
            .fold(0.0, f64::max)
            * 1.12,
    );
    let g = regs.len() as f64;
    let mut c = ChartBuilder::on(root)
        .margin(12)
        .margin_right(24)
        .caption(
            "Energy per km under CFD wind (feasible missions; bar: mean, whisker: ±1 s.d.)",
            (FAMILY, 16),
        )
        .set_label_area_size(LabelAreaPosition::Left, 72)
        .set_label_area_size(LabelAreaPosition::Bottom, 48)
        .build_cartesian_2d(0.0..g, 0.0..ymax)?;
    c.configure_mesh()
        .disable_x_mesh()
        .x_desc("wind regime")
        .y_desc("energy, Wh/km")
        .x_labels(0)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(WHITE)
        .y_label_formatter(&|v| super::tick(*v))
        .draw()?;
    // Regime names under the axis, centred on their groups (pixel positions from the chart).
    let below = TextStyle::from((FAMILY, 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    for (k, r) in regs.iter().enumerate() {
        let (px, py) = c.backend_coord(&(k as f64 + 0.5, 0.0));
        let name = if ["tail", "head", "cross"].contains(&r.as_str()) {
            format!("{r}wind")
        } else {
            r.clone()
        };
        root.draw_text(&name, &below, (px, py + 8))?;
    }
    let nm = methods.len() as f64;
    let w = 0.8 / nm;
    for (k, m) in methods.iter().enumerate() {
        let col = method_colour(k);
        let bars: Vec<(f64, f64, f64, f64)> = stats
            .iter()
            .enumerate()
            .filter(|(_, s)| s[k].2 > 0)
            .map(|(r, s)| {
                let x0 = r as f64 + 0.1 + w * k as f64;
                (x0, x0 + w, s[k].0, s[k].1)
            })
            .collect();
        c.draw_series(
            bars.iter()
                .map(|&(x0, x1, y, _)| Rectangle::new([(x0, 0.0), (x1, y)], col.filled())),
        )?
        .label(m.clone())
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], col.filled()));
        c.draw_series(bars.iter().map(|&(x0, x1, y, sd)| {
            let xm = 0.5 * (x0 + x1);
            PathElement::new(vec![(xm, y - sd), (xm, y + sd)], BLACK.stroke_width(1))
        }))?;
        let above =
            TextStyle::from((FAMILY, 12).into_font()).pos(Pos::new(HPos::Left, VPos::Bottom));
        c.draw_series(bars.iter().map(|&(x0, _, y, sd)| {
            Text::new(format!("{y:.1}"), (x0, y + sd + 0.01 * ymax), above.clone())
        }))?;
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(method: &str, psi: f64, regime: &str, wh: f64, feasible: bool) -> Mission {
        Mission {
            method: method.into(),
            psi_deg: psi,
            regime: regime.into(),
            cfd_wh_per_km: Some(wh),
            mean_altitude_m: Some(50.0 + psi / 10.0),
            mean_ground_speed_ms: Some(10.0),
            mean_drag_n: Some(1.0),
            feasible,
        }
    }

    #[test]
    fn bins_are_centred_on_multiples_of_30_degrees() {
        let ms = [
            m("a", -10.0, "tail", 1.0, true), // bin 0
            m("a", 14.0, "tail", 1.0, true),  // bin 0
            m("a", 16.0, "tail", 1.0, true),  // bin 1
            m("a", 180.0, "head", 1.0, true), // bin 6
            m("a", 181.0, "head", 9.0, false),
        ];
        let b = binned(&ms, "a", |x| x.mean_altitude_m);
        assert_eq!(b.len(), 12);
        assert!((b[0].unwrap() - (49.0 + 51.4) / 2.0).abs() < 1e-12);
        assert!((b[1].unwrap() - 51.6).abs() < 1e-12);
        assert!((b[6].unwrap() - 68.0).abs() < 1e-12);
        assert_eq!(b.iter().filter(|v| v.is_some()).count(), 3);
    }

    #[test]
    fn wh_stats_are_mean_and_sample_sd_of_feasible_missions() {
        let ms = [
            m("a", 0.0, "tail", 10.0, true),
            m("a", 0.0, "tail", 14.0, true),
            m("a", 0.0, "tail", 100.0, false),
            m("b", 0.0, "tail", 3.0, true),
        ];
        let (mean, sd, n) = wh_stats(&ms, "tail", "a");
        assert_eq!(n, 2);
        assert!((mean - 12.0).abs() < 1e-12);
        assert!((sd - 8f64.sqrt()).abs() < 1e-12);
        assert_eq!(wh_stats(&ms, "head", "a").2, 0);
    }
}
