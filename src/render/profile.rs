//! Altitude and speeds against along-track distance for several plans: two stacked panels,
//! altitude above, ground speed (solid) and airspeed (dashed) below, one colour per plan.

use super::{
    DrawResult, FAMILY, method_colour, method_indices, nice_ceil, plan_labels, tick, write_png,
};
use crate::error::Result;
use crate::export::plan::{PlanDoc, ground_speed};
use plotters::prelude::*;
use std::path::Path;

pub const WIDTH: u32 = 900;
pub const HEIGHT: u32 = 720;

pub fn render(plans: &[PlanDoc], out: &Path) -> Result<()> {
    write_png(out, (WIDTH, HEIGHT), |root| draw(root, plans))
}

fn draw(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    plans: &[PlanDoc],
) -> DrawResult<()> {
    let labels = plan_labels(plans);
    let idx = method_indices(plans);
    let s: Vec<Vec<f64>> = plans.iter().map(PlanDoc::along_track).collect();
    let smax = s
        .iter()
        .filter_map(|v| v.last().copied())
        .fold(0.0, f64::max)
        .max(1.0);
    let (zlo, zhi) = plans
        .iter()
        .flat_map(|p| p.nodes.iter().map(|n| n.pos[2]))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| {
            (a.min(z), b.max(z))
        });
    let pad = ((zhi - zlo) * 0.1).max(2.0);
    let (zlo, zhi) = ((zlo - pad).max(0.0).floor(), (zhi + pad).ceil());
    let vmax = nice_ceil(
        plans
            .iter()
            .flat_map(|p| p.nodes.iter().flat_map(|n| [ground_speed(n), n.airspeed]))
            .fold(0.0, f64::max)
            * 1.08,
    );
    let (title, body) = root.split_vertically(34);
    title.draw_text(
        "Altitude and speed along track",
        &TextStyle::from((FAMILY, 17).into_font()).color(&BLACK),
        (10, 8),
    )?;
    let panels = body.split_evenly((2, 1));

    let mut top = ChartBuilder::on(&panels[0])
        .margin(8)
        .margin_right(20)
        .set_label_area_size(LabelAreaPosition::Left, 70)
        .set_label_area_size(LabelAreaPosition::Bottom, 44)
        .build_cartesian_2d(0.0..smax, zlo..zhi)?;
    top.configure_mesh()
        .x_desc("along-track distance, m")
        .y_desc("altitude above ground, m")
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(WHITE)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()?;
    for (p, plan) in plans.iter().enumerate() {
        let col = method_colour(idx[p]);
        top.draw_series(LineSeries::new(
            s[p].iter().zip(&plan.nodes).map(|(&d, n)| (d, n.pos[2])),
            col.stroke_width(2),
        ))?
        .label(labels[p].clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], col.stroke_width(2)));
    }
    top.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()?;

    let mut bottom = ChartBuilder::on(&panels[1])
        .margin(8)
        .margin_right(20)
        .set_label_area_size(LabelAreaPosition::Left, 70)
        .set_label_area_size(LabelAreaPosition::Bottom, 44)
        .build_cartesian_2d(0.0..smax, 0.0..vmax)?;
    bottom
        .configure_mesh()
        .x_desc("along-track distance, m")
        .y_desc("speed, m/s")
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(WHITE)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()?;
    for (p, plan) in plans.iter().enumerate() {
        let col = method_colour(idx[p]);
        bottom.draw_series(LineSeries::new(
            s[p].iter()
                .zip(&plan.nodes)
                .map(|(&d, n)| (d, ground_speed(n))),
            col.stroke_width(2),
        ))?;
        bottom.draw_series(DashedLineSeries::new(
            s[p].iter().zip(&plan.nodes).map(|(&d, n)| (d, n.airspeed)),
            8,
            5,
            col.stroke_width(2),
        ))?;
    }
    let grey = RGBColor(60, 60, 60);
    bottom
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
        .label("ground speed")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], grey.stroke_width(2)));
    bottom
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
        .label("airspeed (planning wind)")
        .legend(move |(x, y)| {
            plotters::element::DashedPathElement::new(
                vec![(x, y), (x + 22, y)],
                6,
                4,
                grey.stroke_width(2),
            )
        });
    bottom
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()?;
    Ok(())
}
