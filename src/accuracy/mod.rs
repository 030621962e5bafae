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
    let [nz, ny, nx] = sel.dims;
    assert_eq!(pred.len(), 3 * nz * ny * nx, "prediction size");
    assert_eq!(reference.len(), pred.len(), "reference size");
    let (mut e2, mut r2, mut s_e2, mut s_r2, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize);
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
                let rn = r.iter().map(|v| v * v).sum::<f64>();
                let pn = p.iter().map(|v| v * v).sum::<f64>();
                e2 += d2;
                r2 += rn;
                s_e2 += (pn.sqrt() - rn.sqrt()).powi(2);
                s_r2 += rn;
                n += 1;
            }
        }
    }
    let ratio = |a: f64, b: f64| if b > 0.0 { (a / b).sqrt() } else { f64::NAN };
    FieldError {
        cells: n,
        rel_l2_velocity: ratio(e2, r2),
        rel_l2_speed: ratio(s_e2, s_r2),
        rmse: if n > 0 {
            (e2 / n as f64).sqrt()
        } else {
            f64::NAN
        },
    }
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
