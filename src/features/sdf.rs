//! Exact signed distance to building surfaces on an anisotropic voxel grid, in O(N).
//!
//! The solid region is the union of the solid voxels as closed boxes. For a free cell the value
//! is the Euclidean distance from its centre to the nearest solid box (positive); for a solid
//! cell it is minus the distance to the nearest free box. Between a cell and a box whose index
//! differs by δ along an axis of spacing s, the squared gap along that axis is
//! φ(δ) = (s(|δ| − ½))² for δ ≠ 0 and 0 for δ = 0, so the squared distance is a sum of per-axis
//! terms and the transform separates into three 1D passes (Felzenszwalb & Huttenlocher 2012,
//! "Distance transforms of sampled functions", Theory of Computing 8). Each 1D pass is a lower
//! envelope of parabolas: source q contributes parabolas centred at q ± ½ (one per side), so
//! the sources sit at half-integer positions with value min(g[q], g[q+1]), plus the δ = 0 term.
//! The ground and the domain boundary are not surfaces: only voxels inside the grid count.

use crate::city::Voxels;
use rayon::prelude::*;

/// Distance transform of a line in place: g ← min(g[p], min_c H(c) + w (p − c)²) with the
/// half-integer sources described above. `w` = spacing². Scratch slices must hold n + 2.
fn transform_line(g: &mut [f64], w: f64, v: &mut [f64], hv: &mut [f64], z: &mut [f64]) {
    let n = g.len();
    // Build the envelope over sources at positions m + ½, m = −1 … n − 1.
    let mut k: isize = -1;
    for m in -1..(n as isize) {
        let left = if m >= 0 { g[m as usize] } else { f64::INFINITY };
        let right = if m + 1 < n as isize {
            g[(m + 1) as usize]
        } else {
            f64::INFINITY
        };
        let h = left.min(right);
        if !h.is_finite() {
            continue;
        }
        let q = m as f64 + 0.5;
        // Drop the parabolas the new one hides entirely, then append it; `s` is where it
        // starts to be the lowest (−∞ when it is the first).
        let mut s = f64::NEG_INFINITY;
        while k >= 0 {
            let ku = k as usize;
            let cross = ((h + w * q * q) - (hv[ku] + w * v[ku] * v[ku])) / (2.0 * w * (q - v[ku]));
            if cross > z[ku] {
                s = cross;
                break;
            }
            k -= 1;
        }
        k += 1;
        let ku = k as usize;
        v[ku] = q;
        hv[ku] = h;
        z[ku] = s;
        z[ku + 1] = f64::INFINITY;
    }
    if k < 0 {
        return; // no finite source: the line stays as it is (all infinite)
    }
    let mut e = 0usize;
    for (p, gp) in g.iter_mut().enumerate() {
        let x = p as f64;
        while z[e + 1] < x {
            e += 1;
        }
        let d = x - v[e];
        let env = w * d * d + hv[e];
        if env < *gp {
            *gp = env;
        }
    }
}

struct Scratch {
    line: Vec<f64>,
    v: Vec<f64>,
    hv: Vec<f64>,
    z: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Scratch {
            line: vec![0.0; n],
            v: vec![0.0; n + 2],
            hv: vec![0.0; n + 2],
            z: vec![0.0; n + 3],
        }
    }
    fn run(&mut self, n: usize, w: f64) {
        transform_line(
            &mut self.line[..n],
            w,
            &mut self.v,
            &mut self.hv,
            &mut self.z,
        );
    }
}

/// Squared distance (m²) from every cell to the nearest cell where `source` is true, using
/// the box-gap metric above (0 on sources, +∞ where there is no source at all).
pub fn squared_box_distance(vox: &Voxels, source_is_solid: bool) -> Vec<f32> {
    squared_box_distance_at(vox, source_is_solid, None)
}

/// [`squared_box_distance`], exact at the columns `columns` (per row j, sorted column ranges
/// [i0, i1); all columns when None). The last (vertical) pass runs only there: elsewhere the
/// values are those of the horizontal passes alone, an upper bound.
fn squared_box_distance_at(
    vox: &Voxels,
    source_is_solid: bool,
    columns: Option<&[Vec<(usize, usize)>]>,
) -> Vec<f32> {
    let g = vox.grid;
    let (nx, ny, nz) = (g.nx, g.ny, g.nz);
    let layer = nx * ny;
    let mut d: Vec<f32> = vox
        .solid
        .par_iter()
        .map(|&s| {
            if (s != 0) == source_is_solid {
                0.0
            } else {
                f32::INFINITY
            }
        })
        .collect();
    let (wx, wy, wz) = (g.dx * g.dx, g.dy * g.dy, g.dz * g.dz);

    // x pass: rows are contiguous. A line of sources only (all 0) or without a source (all
    // +∞) stays as it is: above the tallest roof every cell is a source of the inside
    // transform and none is one of the outside transform.
    let unchanged = |line: &[f32]| {
        let first = line[0];
        (first == 0.0 || first == f32::INFINITY) && line.iter().all(|&v| v == first)
    };
    d.par_chunks_mut(nx).for_each_init(
        || Scratch::new(nx),
        |s, row| {
            if unchanged(row) {
                return;
            }
            for (a, &b) in s.line.iter_mut().zip(row.iter()) {
                *a = b as f64;
            }
            s.run(nx, wx);
            for (b, &a) in row.iter_mut().zip(s.line.iter()) {
                *b = a as f32;
            }
        },
    );
    // y pass: per layer, columns of stride nx (a layer fits in cache).
    d.par_chunks_mut(layer).for_each_init(
        || Scratch::new(ny),
        |s, lay| {
            if unchanged(lay) {
                return;
            }
            for i in 0..nx {
                for j in 0..ny {
                    s.line[j] = lay[j * nx + i] as f64;
                }
                s.run(ny, wy);
                for j in 0..ny {
                    lay[j * nx + i] = s.line[j] as f32;
                }
            }
        },
    );
    // z pass: gather one (k, i) slab per row j so the column reads stay in cache. Rows go in
    // batches, each written back before the next, so the slabs never hold a second copy of
    // the whole grid (fresh memory is slow to fault in; docs/benchmarks.md, "Fresh memory").
    let all = [(0, nx)];
    let batch = (4 * rayon::current_num_threads()).max(1);
    for j0 in (0..ny).step_by(batch) {
        let slabs: Vec<(usize, Vec<f32>)> = (j0..(j0 + batch).min(ny))
            .into_par_iter()
            .filter(|&j| columns.is_none_or(|c| !c[j].is_empty()))
            .map_init(
                || Scratch::new(nz),
                |s, j| {
                    let mut slab = vec![0f32; nz * nx];
                    for k in 0..nz {
                        slab[k * nx..(k + 1) * nx]
                            .copy_from_slice(&d[k * layer + j * nx..k * layer + (j + 1) * nx]);
                    }
                    let ranges = columns.map_or(&all[..], |c| &c[j][..]);
                    for i in ranges.iter().flat_map(|&(a, b)| a..b) {
                        for k in 0..nz {
                            s.line[k] = slab[k * nx + i] as f64;
                        }
                        s.run(nz, wz);
                        for k in 0..nz {
                            slab[k * nx + i] = s.line[k] as f32;
                        }
                    }
                    (j, slab)
                },
            )
            .collect();
        for (j, slab) in slabs {
            for k in 0..nz {
                d[k * layer + j * nx..k * layer + (j + 1) * nx]
                    .copy_from_slice(&slab[k * nx..(k + 1) * nx]);
            }
        }
    }
    d
}

/// Signed distance to building surfaces, metres: positive in air, negative inside buildings,
/// +∞ in a city without buildings (and −∞ in a grid without air).
pub fn signed_distance(vox: &Voxels) -> Vec<f32> {
    signed_distance_at(vox, None)
}

/// [`signed_distance`], exact at the columns `columns` (per row j, sorted column ranges
/// [i0, i1); all when None) and only there.
pub fn signed_distance_at(vox: &Voxels, columns: Option<&[Vec<(usize, usize)>]>) -> Vec<f32> {
    let (mut outside, inside) = rayon::join(
        || squared_box_distance_at(vox, true, columns),
        || squared_box_distance_at(vox, false, columns),
    );
    // In place: one grid less of fresh memory.
    outside
        .par_iter_mut()
        .zip(vox.solid.par_iter().zip(inside.par_iter()))
        .for_each(|(o, (&s, &i))| *o = if s != 0 { -i.sqrt() } else { o.sqrt() });
    outside
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid3;
    use rand::{Rng, SeedableRng};

    fn random_city(seed: u64, nx: usize, ny: usize, nz: usize, fill: f64) -> Voxels {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let grid = Grid3 {
            nx,
            ny,
            nz,
            dx: 4.0,
            dy: 3.0,
            dz: 1.5,
            origin: [0.0; 3],
        };
        // Columns of random height, so there are walls, roofs and interior cells.
        let mut solid = vec![0u8; grid.len()];
        for j in 0..ny {
            for i in 0..nx {
                if rng.gen_bool(fill) {
                    let h = rng.gen_range(1..=nz);
                    for k in 0..h {
                        solid[grid.idx(k, j, i)] = 1;
                    }
                }
            }
        }
        Voxels { grid, solid }
    }

    fn brute(v: &Voxels) -> Vec<f64> {
        let g = v.grid;
        let gap = |d: isize, s: f64| {
            if d == 0 {
                0.0
            } else {
                (d.unsigned_abs() as f64 - 0.5) * s
            }
        };
        let mut out = vec![0.0; g.len()];
        for k in 0..g.nz {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let me = v.solid[g.idx(k, j, i)] != 0;
                    let mut best = f64::INFINITY;
                    for k2 in 0..g.nz {
                        for j2 in 0..g.ny {
                            for i2 in 0..g.nx {
                                if (v.solid[g.idx(k2, j2, i2)] != 0) == me {
                                    continue;
                                }
                                let a = gap(i as isize - i2 as isize, g.dx);
                                let b = gap(j as isize - j2 as isize, g.dy);
                                let c = gap(k as isize - k2 as isize, g.dz);
                                best = best.min((a * a + b * b + c * c).sqrt());
                            }
                        }
                    }
                    out[g.idx(k, j, i)] = if me { -best } else { best };
                }
            }
        }
        out
    }

    #[test]
    fn matches_brute_force_on_random_cities() {
        for seed in 0..8 {
            let mut v = random_city(seed, 13, 11, 9, 0.2 + 0.1 * seed as f64);
            if seed >= 6 {
                // Roofs below the top four layers: rows and layers without a solid cell, which
                // the passes skip, under rows with one.
                let top = 5 * v.grid.nx * v.grid.ny;
                v.solid[top..].fill(0);
            }
            let fast = signed_distance(&v);
            let slow = brute(&v);
            for (n, (&f, &s)) in fast.iter().zip(&slow).enumerate() {
                assert!(
                    (f as f64 - s).abs() < 1e-4,
                    "seed {seed} cell {n}: fast {f} brute {s}"
                );
            }
        }
    }

    /// Restricted to some columns, the transform is the same numbers there (bit for bit).
    #[test]
    fn restricted_columns_equal_the_whole_transform_there() {
        let v = random_city(11, 17, 13, 10, 0.3);
        let full = signed_distance(&v);
        let g = v.grid;
        let columns: Vec<Vec<(usize, usize)>> = (0..g.ny)
            .map(|j| match j % 3 {
                0 => vec![],
                1 => vec![(j % 5, j % 5 + 4)],
                _ => vec![(0, 2), (9, g.nx)],
            })
            .collect();
        let part = signed_distance_at(&v, Some(&columns));
        let mut compared = 0;
        for (j, ranges) in columns.iter().enumerate() {
            for i in ranges.iter().flat_map(|&(a, b)| a..b) {
                for k in 0..g.nz {
                    let n = g.idx(k, j, i);
                    assert_eq!(part[n].to_bits(), full[n].to_bits(), "({k}, {j}, {i})");
                    compared += 1;
                }
            }
        }
        assert!(compared > 300);
    }

    #[test]
    fn single_block_closed_form() {
        let grid = Grid3 {
            nx: 9,
            ny: 9,
            nz: 6,
            dx: 4.0,
            dy: 4.0,
            dz: 1.5,
            origin: [0.0; 3],
        };
        let mut solid = vec![0u8; grid.len()];
        solid[grid.idx(0, 4, 4)] = 1;
        let v = Voxels { grid, solid };
        let d = signed_distance(&v);
        // Neighbour across a face: half a cell; diagonal above: gaps 2 m and 0.75 m.
        assert!((d[grid.idx(0, 4, 5)] - 2.0).abs() < 1e-6);
        assert!((d[grid.idx(1, 4, 4)] - 0.75).abs() < 1e-6);
        let diag = (2.0f32 * 2.0 + 0.75 * 0.75).sqrt();
        assert!((d[grid.idx(1, 4, 5)] - diag).abs() < 1e-6);
        assert!(
            (d[grid.idx(0, 4, 4)] + 0.75).abs() < 1e-6,
            "inside: nearest free box is above"
        );
    }

    #[test]
    fn empty_city_is_infinite() {
        let v = random_city(1, 4, 4, 3, 0.0);
        assert!(
            signed_distance(&v)
                .iter()
                .all(|d| d.is_infinite() && *d > 0.0)
        );
    }
}
