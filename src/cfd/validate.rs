//! Self-consistency checks of CFD fields: yaw symmetry (a city rotated by a quarter turn with
//! the wind rotated alike must give the rotated field) and mean-flow speed similarity (fields
//! at different speeds agree after dividing by the speed). Metrics and protocol:
//! docs/cfd-validation.md; the speed metrics are those of DESIGN.md §8.

/// A cell-centred vector field `[nz][ny][nx][3]` (u east, v north, w up), m/s.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    /// Vertical cell size, metres (layer k has its centre at (k + ½) dz).
    pub dz: f64,
    pub data: Vec<f64>,
}

impl Field {
    #[inline]
    fn idx(&self, k: usize, j: usize, i: usize) -> usize {
        ((k * self.ny + j) * self.nx + i) * 3
    }
}

/// Rotate a field by `quarter_turns` × 90° counter-clockwise: the same index permutation as
/// [`crate::city::rotate::rotate_quarter`] applies to height maps, in every layer, and each
/// vector turned alike (one quarter turn maps (u, v) → (−v, u)). Exact (no arithmetic besides
/// sign changes), so rotating by q and then by 4 − q returns the input bit for bit.
pub fn rotate_field_quarter(f: &Field, quarter_turns: i32) -> Field {
    let q = quarter_turns.rem_euclid(4);
    let (nx, ny) = (f.nx, f.ny);
    let (nx2, ny2) = if q % 2 == 0 { (nx, ny) } else { (ny, nx) };
    let mut out = Field {
        nx: nx2,
        ny: ny2,
        nz: f.nz,
        dz: f.dz,
        data: vec![0.0; f.data.len()],
    };
    for k in 0..f.nz {
        for j2 in 0..ny2 {
            for i2 in 0..nx2 {
                let (j, i) = match q {
                    0 => (j2, i2),
                    1 => (ny - 1 - i2, j2),
                    2 => (ny - 1 - j2, nx - 1 - i2),
                    _ => (i2, nx - 1 - j2),
                };
                let s = f.idx(k, j, i);
                let (u, v, w) = (f.data[s], f.data[s + 1], f.data[s + 2]);
                let (u2, v2) = match q {
                    0 => (u, v),
                    1 => (-v, u),
                    2 => (-u, -v),
                    _ => (v, -u),
                };
                let d = out.idx(k, j2, i2);
                out.data[d] = u2;
                out.data[d + 1] = v2;
                out.data[d + 2] = w;
            }
        }
    }
    out
}

/// Layers whose cell centre lies in `[z_lo, z_hi]` metres.
pub fn band_layers(nz: usize, dz: f64, z_lo: f64, z_hi: f64) -> std::ops::Range<usize> {
    let first = (0..nz)
        .find(|&k| (k as f64 + 0.5) * dz >= z_lo)
        .unwrap_or(nz);
    let end = (0..nz)
        .rev()
        .find(|&k| (k as f64 + 0.5) * dz <= z_hi)
        .map_or(0, |k| k + 1);
    first..end.max(first)
}

/// Differences between two fields over the fluid cells of a height band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    /// Cells compared: fluid (nonzero vector) in both fields, centre in the band.
    pub cells: usize,
    /// Band cells that are zero (solid) in exactly one field: geometry disagreement.
    pub mask_mismatch: usize,
    /// ‖w̃_b − w̃_a‖₂ / ‖w̃_b‖₂ with w̃ = w / U (U the given speeds); with equal speeds this is
    /// the plain relative L2 difference.
    pub eps_vec: f64,
    /// Mean over the cells of the angle between w̃_a and w̃_b, degrees.
    pub alpha_mean_deg: f64,
    /// Largest such angle, degrees.
    pub alpha_max_deg: f64,
}

/// Compare `a` (speed `u_a`) with the reference `b` (speed `u_b`) over fluid cells with centres
/// in `[z_lo, z_hi]`. A cell is fluid where its vector is not exactly zero (the solver writes
/// exact zeros in solid cells). The grids must match.
pub fn compare(a: &Field, u_a: f64, b: &Field, u_b: f64, z_lo: f64, z_hi: f64) -> Comparison {
    assert!(
        a.nx == b.nx && a.ny == b.ny && a.nz == b.nz && a.dz == b.dz,
        "compare: grids differ"
    );
    let layers = band_layers(a.nz, a.dz, z_lo, z_hi);
    let (lo, hi) = (layers.start * a.ny * a.nx, layers.end * a.ny * a.nx);
    let (mut num, mut den, mut angle_sum, mut angle_max) = (0.0, 0.0, 0.0, 0.0f64);
    let (mut cells, mut mismatch) = (0usize, 0usize);
    for c in lo..hi {
        let va = [a.data[3 * c], a.data[3 * c + 1], a.data[3 * c + 2]];
        let vb = [b.data[3 * c], b.data[3 * c + 1], b.data[3 * c + 2]];
        let fluid_a = va.iter().any(|&x| x != 0.0);
        let fluid_b = vb.iter().any(|&x| x != 0.0);
        if fluid_a != fluid_b {
            mismatch += 1;
        }
        if !(fluid_a && fluid_b) {
            continue;
        }
        cells += 1;
        let na = va.map(|x| x / u_a);
        let nb = vb.map(|x| x / u_b);
        for m in 0..3 {
            num += (nb[m] - na[m]).powi(2);
            den += nb[m].powi(2);
        }
        // atan2(|a × b|, a · b): accurate for small angles too.
        let cross = [
            na[1] * nb[2] - na[2] * nb[1],
            na[2] * nb[0] - na[0] * nb[2],
            na[0] * nb[1] - na[1] * nb[0],
        ];
        let cn = (cross[0].powi(2) + cross[1].powi(2) + cross[2].powi(2)).sqrt();
        let dot = na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2];
        let ang = cn.atan2(dot).to_degrees();
        angle_sum += ang;
        angle_max = angle_max.max(ang);
    }
    Comparison {
        cells,
        mask_mismatch: mismatch,
        eps_vec: if den > 0.0 {
            (num / den).sqrt()
        } else {
            f64::NAN
        },
        alpha_mean_deg: if cells > 0 {
            angle_sum / cells as f64
        } else {
            f64::NAN
        },
        alpha_max_deg: angle_max,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::{HeightMap, rotate::rotate_quarter};

    /// A field whose every component is distinct, so any permutation error shows.
    fn synthetic(nx: usize, ny: usize, nz: usize) -> Field {
        let mut data = Vec::with_capacity(nx * ny * nz * 3);
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let x = i as f64 + 0.5;
                    let y = j as f64 + 0.5;
                    data.push(1.0 + 0.3 * x + 0.01 * (k as f64) + 0.001 * y * y);
                    data.push(-0.7 + 0.2 * y - 0.05 * x * (k as f64 + 1.0));
                    data.push(0.1 * (x - y) + 0.002 * k as f64);
                }
            }
        }
        Field {
            nx,
            ny,
            nz,
            dz: 1.5,
            data,
        }
    }

    #[test]
    fn rotation_back_is_exact() {
        let f = synthetic(5, 3, 4);
        for q in 0..4 {
            let r = rotate_field_quarter(&f, q);
            assert_eq!((r.nx, r.ny), if q % 2 == 0 { (5, 3) } else { (3, 5) });
            assert_eq!(rotate_field_quarter(&r, 4 - q), f, "q = {q}");
            assert_eq!(rotate_field_quarter(&r, -q), f, "q = {q}");
        }
        // Four quarter turns are the identity, one at a time.
        let mut g = f.clone();
        for _ in 0..4 {
            g = rotate_field_quarter(&g, 1);
        }
        assert_eq!(g, f);
    }

    #[test]
    fn rotation_matches_city_rotation() {
        // Encode a height map as the u component of a one-layer field; the permutation must
        // be the one rotate_quarter applies to the city.
        let (nx, ny) = (4, 3);
        let mut h = HeightMap::new(nx, ny, 4.0, 4.0);
        for (n, v) in h.heights.iter_mut().enumerate() {
            *v = n as f32 + 1.0;
        }
        let mut data = vec![0.0; nx * ny * 3];
        for (n, &v) in h.heights.iter().enumerate() {
            data[3 * n + 2] = v as f64; // w is not turned, so it carries the permutation alone
        }
        let f = Field {
            nx,
            ny,
            nz: 1,
            dz: 1.5,
            data,
        };
        for q in 0..4 {
            let hr = rotate_quarter(&h, q);
            let fr = rotate_field_quarter(&f, q);
            assert_eq!((fr.nx, fr.ny), (hr.nx, hr.ny));
            for n in 0..hr.nx * hr.ny {
                assert_eq!(
                    fr.data[3 * n + 2],
                    hr.heights[n] as f64,
                    "q = {q}, cell {n}"
                );
            }
        }
    }

    #[test]
    fn westerly_turns_into_southerly() {
        // Uniform flow toward +x (from 270°), rotated a quarter turn CCW, flows toward +y,
        // i.e. comes from 180°: DIR → DIR − 90°.
        let f = Field {
            nx: 2,
            ny: 2,
            nz: 1,
            dz: 1.5,
            data: [4.0, 0.0, 0.5].repeat(4),
        };
        let r = rotate_field_quarter(&f, 1);
        assert_eq!(r.data, [0.0, 4.0, 0.5].repeat(4));
        let wind = crate::wind::Wind {
            speed: 4.0,
            dir_deg: 180.0,
        };
        let d = wind.toward();
        assert!((d[0] - 0.0).abs() < 1e-12 && (d[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn band_selects_cell_centres() {
        // dz = 1.5: centres 0.75, 2.25, …; 30 m ≤ (k + ½)·1.5 ≤ 120 m ⇔ 20 ≤ k ≤ 79.
        assert_eq!(band_layers(100, 1.5, 30.0, 120.0), 20..80);
        assert_eq!(band_layers(50, 1.5, 30.0, 120.0), 20..50);
        assert_eq!(band_layers(10, 1.5, 30.0, 120.0), 10..10);
    }

    #[test]
    fn metrics_on_known_inputs() {
        // Two cells in the band, one solid cell in both, one cell solid only in a.
        let field = |cells: &[[f64; 3]]| Field {
            nx: cells.len(),
            ny: 1,
            nz: 1,
            dz: 2.0,
            data: cells.concat(),
        };
        let b = field(&[[4.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0; 3], [4.0, 0.0, 0.0]]);
        // a at 2 m/s: cell 0 the same after scaling, cell 1 turned by 90° in the horizontal.
        let a = field(&[[2.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0; 3], [0.0; 3]]);
        let c = compare(&a, 2.0, &b, 4.0, 0.0, 10.0);
        assert_eq!(c.cells, 2);
        assert_eq!(c.mask_mismatch, 1);
        // w̃_b = (1,0,0), (0,1,0); w̃_a = (1,0,0), (1,0,0): ‖Δ‖² = 2, ‖w̃_b‖² = 2.
        assert!((c.eps_vec - 1.0).abs() < 1e-15);
        assert!((c.alpha_mean_deg - 45.0).abs() < 1e-12);
        assert!((c.alpha_max_deg - 90.0).abs() < 1e-12);
        // Identical normalized fields: zero error and angle.
        let c = compare(&b, 4.0, &b, 4.0, 0.0, 10.0);
        assert_eq!((c.eps_vec, c.alpha_mean_deg, c.cells), (0.0, 0.0, 3));
        // A uniform 10 % scaling: ε_vec = 0.1, no angle. Outside the band nothing counts.
        let a = field(&[[4.4, 0.0, 0.0], [0.0, 4.4, 0.0], [0.0; 3], [4.4, 0.0, 0.0]]);
        let c = compare(&a, 4.0, &b, 4.0, 0.0, 10.0);
        assert!((c.eps_vec - 0.1).abs() < 1e-12 && c.alpha_mean_deg.abs() < 1e-12);
        assert_eq!(compare(&a, 4.0, &b, 4.0, 5.0, 10.0).cells, 0);
    }

    #[test]
    fn yaw_comparison_of_a_rotated_field_is_zero() {
        let f = synthetic(6, 4, 30);
        let rotated_run = rotate_field_quarter(&f, 1);
        let back = rotate_field_quarter(&rotated_run, -1);
        let c = compare(&back, 4.0, &f, 4.0, 0.0, 100.0);
        assert_eq!(c.eps_vec, 0.0);
        assert_eq!(c.cells, 6 * 4 * 30);
    }
}
