//! The mission corridor Ω_task(r) (DESIGN.md §5).
//!
//! Shape: the rectangle centred on the horizontal start–goal segment, of total width
//! w = r·d_sg (d_sg the horizontal start–goal distance), extended by w/2 beyond each endpoint
//! along the segment, so start and goal lie inside it rather than on its edge: along-track
//! extent d_sg + w, cross-track extent w. Vertically it is the flight band [z_min, z_max]
//! (30–120 m by default, configs/planner.toml). The rectangle is `planner::Polygon::corridor`,
//! the same polygon RRT and the optimizer are restricted to in `geowind plan`.

use crate::city::rotate::WindFrame;
use crate::error::{Error, Result};
use crate::planner::Polygon;

/// Ω_task(r) in the city frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Corridor {
    pub start: [f64; 3],
    pub goal: [f64; 3],
    /// Total width as a fraction of d_sg.
    pub r: f64,
    /// Flight band [z_min, z_max], m.
    pub band: [f64; 2],
    /// The horizontal rectangle (four vertices, city frame, m).
    pub polygon: Polygon,
}

/// Accepted corridor width ratios r: narrower than a thousandth of the mission leaves the
/// planner a line to fly on; ten times the mission's length is wider than any city (use --full).
pub const MIN_RATIO: f64 = 1e-3;
pub const MAX_RATIO: f64 = 10.0;

/// `r` if it is a width ratio in [`MIN_RATIO`, `MAX_RATIO`], else the `--corridor` error that
/// plan, predict, accuracy and eval all give.
pub fn check_ratio(r: f64) -> Result<f64> {
    if r.is_finite() && (MIN_RATIO..=MAX_RATIO).contains(&r) {
        return Ok(r);
    }
    Err(Error::bad_arg(
        "--corridor",
        format!(
            "{} is not a width ratio between {MIN_RATIO} and {MAX_RATIO}",
            crate::error::show_number(r)
        ),
        "give the corridor's total width as a fraction of the start–goal distance, e.g. --corridor 0.2",
    ))
}

impl Corridor {
    /// Ω_task(r) for a mission; errors name `--corridor` (r outside [`MIN_RATIO`, `MAX_RATIO`]) or
    /// `--start`/`--goal` (coinciding horizontally).
    pub fn new(start: [f64; 3], goal: [f64; 3], r: f64, band: [f64; 2]) -> Result<Corridor> {
        check_ratio(r)?;
        let polygon = Polygon::corridor(start, goal, r).ok_or_else(|| {
            Error::bad_arg(
                "--goal",
                "start and goal coincide horizontally, so there is no corridor",
                "move the goal, or predict the whole domain with --full",
            )
        })?;
        Ok(Corridor {
            start,
            goal,
            r,
            band,
            polygon,
        })
    }

    /// Horizontal start–goal distance d_sg, m.
    pub fn length(&self) -> f64 {
        (self.goal[0] - self.start[0]).hypot(self.goal[1] - self.start[1])
    }

    /// Half the corridor's width, r·d_sg/2, m.
    pub fn half_width(&self) -> f64 {
        0.5 * self.r * self.length()
    }

    /// The rectangle's vertices in the reference frame, Q_θ Ω_task(r).
    pub fn in_reference(&self, frame: &WindFrame) -> Vec<[f64; 2]> {
        self.polygon
            .vertices
            .iter()
            .map(|&p| frame.to_ref(p))
            .collect()
    }
}

/// Whether the convex polygon `poly` meets the closed box [x0, x1] × [y0, y1] (separating-axis
/// test: two convex sets are disjoint iff some edge normal of one separates them).
pub fn convex_meets_box(poly: &[[f64; 2]], x: [f64; 2], y: [f64; 2]) -> bool {
    let (pmin, pmax) = poly.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    );
    if pmax[0] < x[0] || pmin[0] > x[1] || pmax[1] < y[0] || pmin[1] > y[1] {
        return false;
    }
    let corners = [[x[0], y[0]], [x[1], y[0]], [x[1], y[1]], [x[0], y[1]]];
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let n = [b[1] - a[1], a[0] - b[0]];
        let proj = |p: &[f64; 2]| n[0] * p[0] + n[1] * p[1];
        let (plo, phi) = poly
            .iter()
            .map(proj)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            });
        let (blo, bhi) = corners
            .iter()
            .map(proj)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            });
        if bhi < plo || blo > phi {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corridor_shape_and_errors() {
        let c = Corridor::new([0.0, 0.0, 50.0], [100.0, 0.0, 60.0], 0.2, [30.0, 120.0]).unwrap();
        assert_eq!(c.half_width(), 10.0);
        let (x, y) = c.polygon.bbox();
        // Extended by half the width (10 m) past both ends.
        assert!((x[0] + 10.0).abs() < 1e-12 && (x[1] - 110.0).abs() < 1e-12);
        assert!((y[0] + 10.0).abs() < 1e-12 && (y[1] - 10.0).abs() < 1e-12);
        assert!(Corridor::new([0.0; 3], [1.0, 0.0, 0.0], 0.0, [30.0, 120.0]).is_err());
        assert!(Corridor::new([0.0; 3], [1.0, 0.0, 0.0], f64::NAN, [30.0, 120.0]).is_err());
        assert!(Corridor::new([0.0; 3], [0.0, 0.0, 9.0], 0.2, [30.0, 120.0]).is_err());
    }

    #[test]
    fn separating_axis_matches_sampling() {
        // A diamond against boxes: compare with dense point sampling of the box.
        let poly = [[0.0, -10.0], [10.0, 0.0], [0.0, 10.0], [-10.0, 0.0]];
        let inside = |p: [f64; 2]| p[0].abs() + p[1].abs() <= 10.0;
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..500 {
            let (x0, y0) = (rnd() * 30.0 - 15.0, rnd() * 30.0 - 15.0);
            let (w, h) = (rnd() * 6.0, rnd() * 6.0);
            let mut any = false;
            for a in 0..=60 {
                for b in 0..=60 {
                    any |= inside([x0 + w * a as f64 / 60.0, y0 + h * b as f64 / 60.0]);
                }
            }
            let sat = convex_meets_box(&poly, [x0, x0 + w], [y0, y0 + h]);
            // Sampling can miss a sliver; it can never find a hit SAT denies.
            assert!(sat || !any, "box at ({x0}, {y0}) {w}×{h}");
        }
    }
}
