//! Accuracy of a predicted wind field against a reference (CFD) field: the relative L2 errors
//! of velocity and of wind speed over fluid cells of the flight band, as the model card and
//! docs/accuracy.md report them.

use serde::Serialize;

/// Errors of one prediction over the compared cells.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct FieldError {
    /// Cells compared.
    pub cells: usize,
    /// ‖p − r‖₂ / ‖r‖₂ over the vectors.
    pub rel_l2_velocity: f64,
    /// ‖|p| − |r|‖₂ / ‖|r|‖₂ over the speeds.
    pub rel_l2_speed: f64,
    /// Root-mean-square vector error, m/s (in the units of the fields).
    pub rmse: f64,
    /// Mean predicted wind speed |p| over the compared cells, m/s.
    pub mean_speed: f64,
    /// Mean reference wind speed |r| over the same cells, m/s: mean_speed / this − 1 is the
    /// prediction's speed bias.
    pub mean_reference_speed: f64,
}

/// Which cells count: fluid in the reference (a nonzero vector; the CFD writes exact zeros in
/// solid cells), finite in the prediction (NaN marks cells outside a corridor prediction),
/// centre height in `band` (m), and `mask` (if given, `[ny][nx]` columns, nonzero = include).
pub struct Selection<'a> {
    pub dims: [usize; 3],
    pub dz: f64,
    pub band: [f64; 2],
    pub columns: Option<&'a [u8]>,
}

pub fn field_error(pred: &[f32], reference: &[f32], sel: &Selection) -> FieldError {
    grouped_sums(pred, reference, sel, 1, |_, _, _| 0)[0].error()
}

/// The errors of one bin of a coordinate of the cell centres (a height slice of the band, or
/// a strip across the wind): cells with the coordinate in `[lo, hi)` (the last bin also takes
/// its upper edge).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct RangeError {
    pub lo_m: f64,
    pub hi_m: f64,
    pub error: FieldError,
}

/// [`field_error`] per height slice of `slice_m` metres from the band's bottom up, so a reader
/// sees where in the band a prediction is too fast or too slow (the vertical contrast decides
/// a head-wind planner's altitude). Slices without a compared cell are left out.
pub fn field_error_by_height(
    pred: &[f32],
    reference: &[f32],
    sel: &Selection,
    slice_m: f64,
) -> Vec<RangeError> {
    assert!(slice_m > 0.0, "slice height must be positive");
    binned(pred, reference, sel, sel.band, slice_m, |k, _, _| {
        (k as f64 + 0.5) * sel.dz
    })
}

/// [`field_error`] per strip of `strip_m` metres across the wind, by the distance of a cell
/// centre downwind of the grid's most upwind corner, measured along `toward` (the horizontal
/// unit vector the wind blows toward) with cells of `dx` × `dy` metres. A model whose error
/// grows downwind has not learned how the urban boundary layer deepens with fetch (the
/// training cities are smaller than the evaluation cities, MODEL_CARD.md). Strips without a
/// compared cell are left out.
pub fn field_error_by_fetch(
    pred: &[f32],
    reference: &[f32],
    sel: &Selection,
    cell: [f64; 2],
    toward: [f64; 2],
    strip_m: f64,
) -> Vec<RangeError> {
    assert!(strip_m > 0.0, "strip width must be positive");
    let [_, ny, nx] = sel.dims;
    let along = |x: f64, y: f64| x * toward[0] + y * toward[1];
    let (wx, wy) = (nx as f64 * cell[0], ny as f64 * cell[1]);
    let corners = [
        along(0.0, 0.0),
        along(wx, 0.0),
        along(0.0, wy),
        along(wx, wy),
    ];
    let upwind = corners.iter().copied().fold(f64::INFINITY, f64::min);
    let length = corners.iter().copied().fold(f64::NEG_INFINITY, f64::max) - upwind;
    binned(pred, reference, sel, [0.0, length], strip_m, |_, j, i| {
        along((i as f64 + 0.5) * cell[0], (j as f64 + 0.5) * cell[1]) - upwind
    })
}

/// The errors per bin of `width` metres of `range` = [lo, hi] in the coordinate
/// `coord(k, j, i)` of the cell centres (values outside fall into the end bins); bins without
/// a compared cell are left out.
fn binned(
    pred: &[f32],
    reference: &[f32],
    sel: &Selection,
    range: [f64; 2],
    width: f64,
    coord: impl Fn(usize, usize, usize) -> f64,
) -> Vec<RangeError> {
    let [lo, hi] = range;
    let bins = (((hi - lo) / width).ceil() as usize).max(1);
    let sums = grouped_sums(pred, reference, sel, bins, |k, j, i| {
        (((coord(k, j, i) - lo) / width).floor().max(0.0) as usize).min(bins - 1)
    });
    sums.into_iter()
        .enumerate()
        .filter(|(_, s)| s.n > 0)
        .map(|(b, s)| RangeError {
            lo_m: lo + b as f64 * width,
            hi_m: (lo + (b + 1) as f64 * width).min(hi),
            error: s.error(),
        })
        .collect()
}

/// Sums over compared cells from which every figure of [`FieldError`] follows.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    /// Σ|p − r|², Σ|r|², Σ(|p| − |r|)², Σ|p|, Σ|r|, cells.
    e2: f64,
    r2: f64,
    s_e2: f64,
    sp: f64,
    sr: f64,
    n: usize,
}

impl Sums {
    fn error(self) -> FieldError {
        let ratio = |a: f64, b: f64| if b > 0.0 { (a / b).sqrt() } else { f64::NAN };
        let mean = |a: f64| {
            if self.n > 0 {
                a / self.n as f64
            } else {
                f64::NAN
            }
        };
        FieldError {
            cells: self.n,
            rel_l2_velocity: ratio(self.e2, self.r2),
            rel_l2_speed: ratio(self.s_e2, self.r2),
            rmse: mean(self.e2).sqrt(),
            mean_speed: mean(self.sp),
            mean_reference_speed: mean(self.sr),
        }
    }
}

/// The sums over compared cells, added up per group: `group(k, j, i)` (< `groups`) names the
/// group of cell (k, j, i).
fn grouped_sums(
    pred: &[f32],
    reference: &[f32],
    sel: &Selection,
    groups: usize,
    group: impl Fn(usize, usize, usize) -> usize,
) -> Vec<Sums> {
    let [nz, ny, nx] = sel.dims;
    assert_eq!(pred.len(), 3 * nz * ny * nx, "prediction size");
    assert_eq!(reference.len(), pred.len(), "reference size");
    let mut sums = vec![Sums::default(); groups];
    for k in 0..nz {
        let z = (k as f64 + 0.5) * sel.dz;
        if z < sel.band[0] || z > sel.band[1] {
            continue;
        }
        for j in 0..ny {
            for i in 0..nx {
                if let Some(m) = sel.columns
                    && m[j * nx + i] == 0
                {
                    continue;
                }
                let c = 3 * ((k * ny + j) * nx + i);
                let r = [0, 1, 2].map(|a| f64::from(reference[c + a]));
                let p = [0, 1, 2].map(|a| f64::from(pred[c + a]));
                if r == [0.0; 3] || p.iter().any(|v| !v.is_finite()) {
                    continue;
                }
                let d2: f64 = (0..3).map(|a| (p[a] - r[a]).powi(2)).sum();
                let rn = r.iter().map(|v| v * v).sum::<f64>().sqrt();
                let pn = p.iter().map(|v| v * v).sum::<f64>().sqrt();
                let s = &mut sums[group(k, j, i)];
                s.e2 += d2;
                s.r2 += rn * rn;
                s.s_e2 += (pn - rn).powi(2);
                s.sp += pn;
                s.sr += rn;
                s.n += 1;
            }
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sel(dims: [usize; 3]) -> Selection<'static> {
        Selection {
            dims,
            dz: 1.0,
            band: [0.0, 100.0],
            columns: None,
        }
    }

    #[test]
    fn hand_computed_errors() {
        // Two cells: reference (3,4,0) and (0,0,1); prediction (3,4,0)·1.1 and (0,0,-1).
        let r = [3.0, 4.0, 0.0, 0.0, 0.0, 1.0];
        let p = [3.3, 4.4, 0.0, 0.0, 0.0, -1.0];
        let e = field_error(&p, &r, &sel([1, 1, 2]));
        assert_eq!(e.cells, 2);
        // |e|² = 0.25 + 4 = 4.25, |r|² = 26.
        approx::assert_relative_eq!(e.rel_l2_velocity, (4.25f64 / 26.0).sqrt(), epsilon = 1e-6);
        // speed errors 0.5 and 0 → 0.25 / 26.
        approx::assert_relative_eq!(e.rel_l2_speed, (0.25f64 / 26.0).sqrt(), epsilon = 1e-6);
        approx::assert_relative_eq!(e.rmse, (4.25f64 / 2.0).sqrt(), epsilon = 1e-6);
        // speeds |p| = 5.5 and 1, |r| = 5 and 1.
        approx::assert_relative_eq!(e.mean_speed, 3.25, epsilon = 1e-6);
        approx::assert_relative_eq!(e.mean_reference_speed, 3.0, epsilon = 1e-12);
    }

    #[test]
    fn height_slices_split_the_band_and_add_up_to_the_whole() {
        // nz = 5 layers of 1 m (centres 0.5 … 4.5), one column; reference speed k + 1 along x,
        // prediction 2 (k + 1) in layers 0–1 and exact above.
        let nz = 5;
        let mut r = vec![0f32; 3 * nz];
        let mut p = vec![0f32; 3 * nz];
        for k in 0..nz {
            r[3 * k] = (k + 1) as f32;
            p[3 * k] = if k < 2 {
                2.0 * (k + 1) as f32
            } else {
                (k + 1) as f32
            };
        }
        let mut s = sel([nz, 1, 1]);
        s.band = [0.0, 5.0];
        let slices = field_error_by_height(&p, &r, &s, 2.0);
        // Slices [0, 2), [2, 4), [4, 5]: layers {0, 1}, {2, 3}, {4}.
        let bounds: Vec<_> = slices
            .iter()
            .map(|x| (x.lo_m, x.hi_m, x.error.cells))
            .collect();
        assert_eq!(bounds, vec![(0.0, 2.0, 2), (2.0, 4.0, 2), (4.0, 5.0, 1)]);
        let low = slices[0].error;
        approx::assert_relative_eq!(low.mean_speed, 3.0, epsilon = 1e-12);
        approx::assert_relative_eq!(low.mean_reference_speed, 1.5, epsilon = 1e-12);
        approx::assert_relative_eq!(low.rel_l2_velocity, 1.0, epsilon = 1e-12);
        assert_eq!(slices[1].error.rel_l2_velocity, 0.0);
        assert_eq!(slices[2].error.rel_l2_velocity, 0.0);
        // The whole band: Σ|e|² = 1 + 4, Σ|r|² = 1 + 4 + 9 + 16 + 25.
        let all = field_error(&p, &r, &s);
        assert_eq!(all.cells, 5);
        approx::assert_relative_eq!(all.rel_l2_velocity, (5.0f64 / 55.0).sqrt(), epsilon = 1e-12);
        let n: usize = slices.iter().map(|x| x.error.cells).sum();
        assert_eq!(n, all.cells);
        // A slice taller than the band is the whole band; an empty slice is left out.
        let one = field_error_by_height(&p, &r, &s, 10.0);
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].error, all);
        s.band = [0.0, 1.0];
        assert_eq!(
            field_error_by_height(&p, &r, &s, 0.5).len(),
            1,
            "[0, 0.5) holds no cell centre"
        );
    }

    #[test]
    fn fetch_strips_follow_the_wind_and_add_up_to_the_whole() {
        // One layer, 1 × 4 columns of 10 m along x; reference speed 1 everywhere, prediction
        // 1 + i (error i in column i).
        let nx = 4;
        let r: Vec<f32> = (0..nx).flat_map(|_| [1.0, 0.0, 0.0]).collect();
        let p: Vec<f32> = (0..nx).flat_map(|i| [1.0 + i as f32, 0.0, 0.0]).collect();
        let s = sel([1, 1, nx]);
        let all = field_error(&p, &r, &s);
        // Westerly (toward +x), strips of 20 m: columns {0, 1} and {2, 3}.
        let east = field_error_by_fetch(&p, &r, &s, [10.0, 10.0], [1.0, 0.0], 20.0);
        let b: Vec<_> = east
            .iter()
            .map(|x| (x.lo_m, x.hi_m, x.error.cells))
            .collect();
        assert_eq!(b, vec![(0.0, 20.0, 2), (20.0, 40.0, 2)]);
        approx::assert_relative_eq!(east[0].error.mean_speed, 1.5, epsilon = 1e-12);
        approx::assert_relative_eq!(east[1].error.mean_speed, 3.5, epsilon = 1e-12);
        // Easterly (toward −x): the upwind edge is x = 40 m, so the strips swap.
        let west = field_error_by_fetch(&p, &r, &s, [10.0, 10.0], [-1.0, 0.0], 20.0);
        assert_eq!(west[0].error, east[1].error);
        assert_eq!(west[1].error, east[0].error);
        // A wind along y crosses every column at the same fetch: one strip, the whole.
        let north = field_error_by_fetch(&p, &r, &s, [10.0, 10.0], [0.0, 1.0], 20.0);
        assert_eq!(north.len(), 1);
        assert_eq!(north[0].error, all);
        assert_eq!((north[0].lo_m, north[0].hi_m), (0.0, 10.0));
        // A diagonal wind over the 40 m × 10 m grid: centres lie 7.1, 14.1, 21.2 and 28.3 m
        // downwind of the corner (0, 0); the grid is 50/√2 = 35.4 m long along the wind, and
        // the last strip ends there.
        let d = std::f64::consts::FRAC_1_SQRT_2;
        let diag = field_error_by_fetch(&p, &r, &s, [10.0, 10.0], [d, d], 20.0);
        let b: Vec<_> = diag.iter().map(|x| (x.lo_m, x.error.cells)).collect();
        assert_eq!(b, vec![(0.0, 2), (20.0, 2)]);
        approx::assert_relative_eq!(diag[1].hi_m, 50.0 * d, epsilon = 1e-9);
        // An empty strip (15 m wide: 30–35.4 m holds no centre) is left out.
        let narrow = field_error_by_fetch(&p, &r, &s, [10.0, 10.0], [d, d], 15.0);
        assert_eq!(narrow.len(), 2);
        assert_eq!(narrow.iter().map(|x| x.error.cells).sum::<usize>(), nx);
    }

    #[test]
    fn zero_prediction_has_error_one_and_solids_nan_band_and_columns_are_skipped() {
        let r = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 5.0, 5.0, 5.0];
        let p = [
            0.0,
            0.0,
            0.0,
            9.0,
            9.0,
            9.0,
            f32::NAN,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ];
        // dims: nz = 2, ny = 1, nx = 2; layer 1 (centre 1.5 m) outside the band [0, 1].
        let mut s = sel([2, 1, 2]);
        s.band = [0.0, 1.0];
        let e = field_error(&p, &r, &s);
        assert_eq!(
            e.cells, 1,
            "solid reference cell skipped, layer 1 out of band"
        );
        assert_eq!(e.rel_l2_velocity, 1.0);
        s.band = [0.0, 2.0];
        let cols = [1u8, 0];
        s.columns = Some(&cols);
        let e = field_error(&p, &r, &s);
        assert_eq!(e.cells, 1, "NaN prediction and masked column skipped");
    }
}
