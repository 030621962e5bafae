//! Summary statistics of a height map, as printed by `geowind city info`.

use super::HeightMap;
use serde::Serialize;

/// Columns lower than this (metres) count as open ground, not as buildings.
pub const BUILDING_MIN_HEIGHT: f32 = 0.5;

#[derive(Debug, Clone, Serialize)]
pub struct CityStats {
    pub nx: usize,
    pub ny: usize,
    pub dx: f64,
    pub dy: f64,
    pub extent_m: [f64; 2],
    /// Fraction of plan area covered by buildings, λ_p.
    pub plan_area_fraction: f64,
    /// Height statistics over building cells, metres.
    pub mean_height: f64,
    pub max_height: f64,
    pub p50_height: f64,
    pub p90_height: f64,
    pub p99_height: f64,
    /// Area-weighted mean height over the whole plan (buildings and ground), metres.
    pub mean_height_all: f64,
    /// Centre of the tallest column in the city frame, metres.
    pub tallest_at: [f64; 2],
}

/// The q-quantile (0..1) of sorted values, by linear interpolation (numpy's default).
fn quantile(sorted: &[f32], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let t = pos - lo as f64;
    sorted[lo] as f64 * (1.0 - t) + sorted[hi] as f64 * t
}

pub fn compute(h: &HeightMap) -> CityStats {
    let mut b: Vec<f32> = h
        .heights
        .iter()
        .copied()
        .filter(|&v| v >= BUILDING_MIN_HEIGHT)
        .collect();
    b.sort_by(f32::total_cmp);
    let (mut imax, mut vmax) = (0usize, f32::MIN);
    for (n, &v) in h.heights.iter().enumerate() {
        if v > vmax {
            vmax = v;
            imax = n;
        }
    }
    let n = h.heights.len().max(1) as f64;
    let (j, i) = (imax / h.nx, imax % h.nx);
    CityStats {
        nx: h.nx,
        ny: h.ny,
        dx: h.dx,
        dy: h.dy,
        extent_m: [h.nx as f64 * h.dx, h.ny as f64 * h.dy],
        plan_area_fraction: b.len() as f64 / n,
        mean_height: if b.is_empty() {
            0.0
        } else {
            b.iter().map(|&v| v as f64).sum::<f64>() / b.len() as f64
        },
        max_height: vmax.max(0.0) as f64,
        p50_height: quantile(&b, 0.5),
        p90_height: quantile(&b, 0.9),
        p99_height: quantile(&b, 0.99),
        mean_height_all: h.heights.iter().map(|&v| v as f64).sum::<f64>() / n,
        tallest_at: [
            h.origin[0] + (i as f64 + 0.5) * h.dx,
            h.origin[1] + (j as f64 + 0.5) * h.dy,
        ],
    }
}

impl std::fmt::Display for CityStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "extent            {:.0} m × {:.0} m (x × y)",
            self.extent_m[0], self.extent_m[1]
        )?;
        writeln!(
            f,
            "cells             {} × {} (nx × ny), {} m × {} m each",
            self.nx, self.ny, self.dx, self.dy
        )?;
        writeln!(
            f,
            "plan-area frac.   {:.3} (buildings ≥ {BUILDING_MIN_HEIGHT} m)",
            self.plan_area_fraction
        )?;
        writeln!(
            f,
            "building height   mean {:.1} m, median {:.1} m, p90 {:.1} m, p99 {:.1} m, max {:.1} m",
            self.mean_height, self.p50_height, self.p90_height, self.p99_height, self.max_height
        )?;
        writeln!(f, "mean over plan    {:.2} m", self.mean_height_all)?;
        write!(
            f,
            "tallest column    at x = {:.0} m, y = {:.0} m",
            self.tallest_at[0], self.tallest_at[1]
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_a_known_map() {
        let mut h = HeightMap::new(4, 2, 4.0, 4.0);
        h.heights = vec![0.0, 10.0, 20.0, 0.0, 0.0, 0.0, 30.0, 0.2];
        let s = compute(&h);
        assert_eq!(s.plan_area_fraction, 3.0 / 8.0);
        assert_eq!(s.mean_height, 20.0);
        assert_eq!(s.max_height, 30.0);
        assert_eq!(s.p50_height, 20.0);
        assert_eq!(s.tallest_at, [10.0, 6.0]);
    }
}
