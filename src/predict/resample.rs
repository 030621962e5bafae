//! From the reference frame back to the city grid: vectors rotated by Q_θᵀ, positions
//! resampled, and the field scaled by U/U_ref (DESIGN.md §2).
//!
//! DIR 270 and other exact quarter turns are index permutations (the inverse of
//! `city::rotate::rotate_quarter`) with exact vector rotations (components swapped and
//! negated, no sin/cos), so no value is interpolated. Other angles interpolate bilinearly in
//! the horizontal at the same layer (the reference grid has the city's layers).

use super::blend::Blended;
use crate::city::rotate::WindFrame;
use crate::grid::Grid3;
use rayon::prelude::*;

/// Where the reference-frame field lives: a window of the reference grid.
pub struct RefField<'a> {
    /// The window's grid (reference frame; origin in reference-frame metres).
    pub grid: Grid3,
    /// The window's first cell (j0, i0) on the whole reference grid.
    pub offset: [usize; 2],
    /// The blended field on `grid`, reference-frame components, NaN where not predicted.
    pub data: &'a Blended,
}

/// Exact Q_θᵀ for θ = q·90°: the vector (u, v) in the reference frame → city frame.
#[inline]
fn quarter_back(q: i32, u: f32, v: f32) -> (f32, f32) {
    match q.rem_euclid(4) {
        0 => (u, v),
        1 => (v, -u),
        2 => (-u, -v),
        _ => (-v, u),
    }
}

/// The field on the city grid `city` ((nz, ny, nx, 3), city-frame components, m/s): NaN where
/// the reference field is NaN (not predicted), 0 in solid cells (`solid`, (nz, ny, nx) on the
/// city grid), everything scaled by `scale` = U/U_ref. `quarter_turns` is `Some(q)` when θ is an
/// exact multiple of 90° (then `frame.theta` = q·π/2 and the reference grid is
/// `rotate_quarter(city, q)`); `ref_dims` is the whole reference grid's (ny, nx).
pub fn to_city(
    field: &RefField,
    ref_dims: [usize; 2],
    frame: &WindFrame,
    quarter_turns: Option<i32>,
    city: &Grid3,
    solid: &[u8],
    scale: f32,
) -> Vec<f32> {
    let (nz, ny, nx) = (city.nz, city.ny, city.nx);
    assert_eq!(
        field.grid.nz, nz,
        "reference and city grids share their layers"
    );
    let g = field.grid;
    let plane = ny * nx;
    // Zeroed (so freshly mapped, untouched) memory: each layer is filled by the parallel pass
    // below, which then takes the page faults on all threads instead of a serial prefill.
    let mut out = vec![0f32; 3 * city.len()];
    // Layer by layer, in parallel: each layer reads one plane of the window and writes one of
    // the city grid, both row by row (a column-by-column walk strides a whole plane per layer).
    match quarter_turns {
        Some(q) => {
            // rotate_quarter: reference (j2, i2) holds city (j, i) below.
            let [ny2, nx2] = ref_dims;
            let mut map = Vec::with_capacity(g.ny * g.nx);
            for jw in 0..g.ny {
                for iw in 0..g.nx {
                    let (j2, i2) = (jw + field.offset[0], iw + field.offset[1]);
                    debug_assert!(j2 < ny2 && i2 < nx2);
                    let (j, i) = match q.rem_euclid(4) {
                        0 => (j2, i2),
                        1 => (ny - 1 - i2, j2),
                        2 => (ny - 1 - j2, nx - 1 - i2),
                        _ => (i2, nx - 1 - j2),
                    };
                    map.push((field.data.column(jw, iw), j * nx + i));
                }
            }
            out.par_chunks_mut(3 * plane)
                .zip(solid.par_chunks(plane))
                .enumerate()
                .for_each(|(k, (layer, solid))| {
                    // Columns outside the window are not predicted.
                    layer.fill(f32::NAN);
                    for &(col, c) in &map {
                        let s = field.data.at(k, col);
                        let (u, v) = quarter_back(q, s[0], s[1]);
                        layer[3 * c] = u * scale;
                        layer[3 * c + 1] = v * scale;
                        layer[3 * c + 2] = s[2] * scale;
                    }
                    zero_solid(layer, solid);
                });
        }
        None => {
            // Per city column: the four bilinear taps (window column index, weight).
            let mut taps = Vec::with_capacity(plane);
            for j in 0..ny {
                for i in 0..nx {
                    let p = city.centre(0, j, i);
                    let r = frame.to_ref([p[0], p[1]]);
                    // Fractional cell-centre index in the window, clamped to its span.
                    let fx = ((r[0] - g.origin[0]) / g.dx - 0.5).clamp(0.0, (g.nx - 1) as f64);
                    let fy = ((r[1] - g.origin[1]) / g.dy - 0.5).clamp(0.0, (g.ny - 1) as f64);
                    let (i0, j0) = (fx.floor() as usize, fy.floor() as usize);
                    let (i1, j1) = ((i0 + 1).min(g.nx - 1), (j0 + 1).min(g.ny - 1));
                    let (tx, ty) = ((fx - i0 as f64) as f32, (fy - j0 as f64) as f32);
                    let col = |j, i| field.data.column(j, i);
                    taps.push([
                        (col(j0, i0), (1.0 - tx) * (1.0 - ty)),
                        (col(j0, i1), tx * (1.0 - ty)),
                        (col(j1, i0), (1.0 - tx) * ty),
                        (col(j1, i1), tx * ty),
                    ]);
                }
            }
            let (s, co) = frame.theta.sin_cos();
            let (s, co) = (s as f32, co as f32);
            out.par_chunks_mut(3 * plane)
                .zip(solid.par_chunks(plane))
                .enumerate()
                .for_each(|(k, (layer, solid))| {
                    // Every column of the layer is written below.
                    for (c, column) in taps.iter().enumerate() {
                        let mut v = [0f32; 3];
                        for &(col, w) in column {
                            // A zero weight skips its tap, so a NaN there does not spread.
                            if w == 0.0 {
                                continue;
                            }
                            for (vd, fd) in v.iter_mut().zip(field.data.at(k, col)) {
                                *vd += w * fd;
                            }
                        }
                        // Q_θᵀ (u, v) = (c u + s v, −s u + c v).
                        layer[3 * c] = (co * v[0] + s * v[1]) * scale;
                        layer[3 * c + 1] = (-s * v[0] + co * v[1]) * scale;
                        layer[3 * c + 2] = v[2] * scale;
                    }
                    zero_solid(layer, solid);
                });
        }
    }
    out
}

/// Zero the vectors of one layer's solid cells.
fn zero_solid(layer: &mut [f32], solid: &[u8]) {
    for (v, &s) in layer.chunks_exact_mut(3).zip(solid) {
        if s != 0 {
            v.fill(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quarter_back_matches_the_general_rotation() {
        for q in 0..4 {
            let f = WindFrame {
                theta: q as f64 * std::f64::consts::FRAC_PI_2,
                centre_city: [0.0; 2],
                centre_ref: [0.0; 2],
            };
            let g = f.vector_to_city([0.3, -1.7]);
            let (u, v) = quarter_back(q, 0.3, -1.7);
            assert!((g[0] - u as f64).abs() < 1e-6 && (g[1] - v as f64).abs() < 1e-6);
        }
    }
}
