//! PNG figures of a measured-data validation (`cfd::measured_case`): panels of our profile
//! (line) against the measurements (dots), and a scatter of predicted against observed values
//! with the hit-rate band. Drawn with the shared helpers of `crate::render`.

use crate::error::Result;
use crate::render::{DrawResult, FAMILY, method_colour, tick, write_png};
use plotters::prelude::*;
use std::path::Path;

/// One panel: `line` (ours) and `dots` (measured) as (horizontal, vertical) pairs.
pub struct Panel {
    pub title: String,
    pub line: Vec<(f64, f64)>,
    pub dots: Vec<(f64, f64)>,
}

/// Axis ranges and labels shared by all panels of a figure.
pub struct Axes {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub x_desc: String,
    pub y_desc: String,
}

/// A grid of `cols` panels per row under a title, with a legend line for ours and measured.
pub fn panels(out: &Path, title: &str, cols: usize, axes: &Axes, ps: &[Panel]) -> Result<()> {
    let rows = ps.len().div_ceil(cols.max(1));
    let (w, h) = ((300 * cols as u32).max(760), 40 + 260 * rows as u32);
    write_png(out, (w, h), |root| {
        draw_panels(root, title, cols, rows, axes, ps)
    })
}

fn draw_panels(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    title: &str,
    cols: usize,
    rows: usize,
    axes: &Axes,
    ps: &[Panel],
) -> DrawResult<()> {
    let (head, body) = root.split_vertically(40);
    head.draw_text(
        title,
        &TextStyle::from((FAMILY, 16).into_font()).color(&BLACK),
        (10, 6),
    )?;
    head.draw_text(
        "line: geowind cfd    dots: measured",
        &TextStyle::from((FAMILY, 13).into_font()).color(&BLACK),
        (10, 24),
    )?;
    let ours = method_colour(0);
    let meas = BLACK;
    for (area, p) in body.split_evenly((rows, cols)).iter().zip(ps) {
        let mut c = ChartBuilder::on(area)
            .margin(6)
            .margin_right(12)
            .caption(&p.title, (FAMILY, 13))
            .set_label_area_size(LabelAreaPosition::Left, 44)
            .set_label_area_size(LabelAreaPosition::Bottom, 36)
            .build_cartesian_2d(axes.x.0..axes.x.1, axes.y.0..axes.y.1)?;
        c.configure_mesh()
            .x_desc(axes.x_desc.as_str())
            .y_desc(axes.y_desc.as_str())
            .label_style((FAMILY, 11))
            .axis_desc_style((FAMILY, 12))
            .light_line_style(WHITE)
            .x_labels(5)
            .y_labels(5)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .draw()?;
        if axes.x.0 < 0.0 && axes.x.1 > 0.0 {
            c.draw_series(LineSeries::new(
                [(0.0, axes.y.0), (0.0, axes.y.1)],
                RGBColor(190, 190, 190).stroke_width(1),
            ))?;
        }
        if axes.y.0 < 0.0 && axes.y.1 > 0.0 {
            c.draw_series(LineSeries::new(
                [(axes.x.0, 0.0), (axes.x.1, 0.0)],
                RGBColor(190, 190, 190).stroke_width(1),
            ))?;
        }
        c.draw_series(LineSeries::new(
            p.line.iter().copied(),
            ours.stroke_width(2),
        ))?;
        c.draw_series(
            p.dots
                .iter()
                .map(|&(x, y)| Circle::new((x, y), 3, meas.filled())),
        )?;
    }
    Ok(())
}

/// One series of (observed, predicted) pairs of a scatter plot.
pub struct Series {
    pub label: String,
    pub pairs: Vec<(f64, f64)>,
}

/// Predicted against observed, with the 1:1 line and the hit band |P − O| ≤ max(D|O|, W).
pub fn scatter(
    out: &Path,
    title: &str,
    range: (f64, f64),
    d: f64,
    w: f64,
    s: &[Series],
) -> Result<()> {
    write_png(out, (620, 600), |root| {
        let (head, body) = root.split_vertically(30);
        head.draw_text(
            title,
            &TextStyle::from((FAMILY, 15).into_font()).color(&BLACK),
            (10, 6),
        )?;
        let mut c = ChartBuilder::on(&body)
            .margin(10)
            .margin_right(20)
            .set_label_area_size(LabelAreaPosition::Left, 56)
            .set_label_area_size(LabelAreaPosition::Bottom, 44)
            .build_cartesian_2d(range.0..range.1, range.0..range.1)?;
        c.configure_mesh()
            .x_desc("measured U / U_H")
            .y_desc("geowind cfd U / U_H")
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .light_line_style(WHITE)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .draw()?;
        let n = 200;
        let xs: Vec<f64> = (0..=n)
            .map(|i| range.0 + (range.1 - range.0) * i as f64 / n as f64)
            .collect();
        let grey = RGBColor(150, 150, 150);
        c.draw_series(LineSeries::new(
            xs.iter().map(|&x| (x, x)),
            grey.stroke_width(1),
        ))?;
        for sign in [-1.0, 1.0] {
            c.draw_series(LineSeries::new(
                xs.iter().map(|&x| (x, x + sign * (d * x.abs()).max(w))),
                grey.mix(0.6).stroke_width(1),
            ))?;
        }
        for (k, ser) in s.iter().enumerate() {
            let col = method_colour(k);
            c.draw_series(
                ser.pairs
                    .iter()
                    .map(move |&(o, p)| Circle::new((o, p), 3, col.filled())),
            )?
            .label(ser.label.clone())
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, col.filled()));
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FAMILY, 12))
            .draw()?;
        Ok(())
    })
}
