//! Coarse-grid precursor spin-up (grid sequencing; docs/cfd.md, "Precursor spin-up").
//!
//! Most of a spin-up is spent flushing the initial state out of the domain: the power-law
//! start has no wakes, no boundary layer grown over the city and no turbulence, and the
//! slowest of those transients leaves only after about one flow-through time T. That part of
//! the flow is resolved on a grid twice as coarse along each axis, where a step costs about an
//! eighth and the time step is twice as long, so a flow-through costs about a sixteenth. The
//! coarse flow is then interpolated to the fine grid, made divergence-free, and the fine grid
//! spins up only what the coarse one cannot carry (the fine wakes and shear layers), which
//! takes a fraction of T. Ferziger & Perić, "Computational Methods for Fluid Dynamics" (3rd ed.,
//! §12.4) describe this use of coarse-grid solutions as initial guesses.

use super::mac::{Comp, MacGrid, Role, Velocity};
use rayon::prelude::*;

/// Coarsening factor along each axis.
pub const FACTOR: usize = 2;

/// A grid is coarsened along an axis only when the fine grid has at least this many cells
/// there, so the coarse grid still resolves the domain.
const MIN_FINE_CELLS: usize = 16;

/// The coarse twin of a domain: dims (nx, ny, nz), spacing and solid mask ([nz][ny][nx]).
#[derive(Clone, Debug, PartialEq)]
pub struct CoarseGrid {
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    pub solid: Vec<u8>,
    /// Fine cells per coarse cell along (x, y, z).
    pub factor: [usize; 3],
}

/// The domain coarsened by [`FACTOR`] along each axis long enough: a coarse cell is solid when
/// at least half of the fine cells it covers inside the domain are (ties count as solid, so a
/// roof at a coarse cell's mid-height keeps its building). The coarse grid ends at or beyond
/// the fine one (a last coarse cell may stick out by one fine cell, as air).
pub fn coarsen(dims: [usize; 3], spacing: [f64; 3], solid: &[u8]) -> CoarseGrid {
    let factor = dims.map(|n| if n >= MIN_FINE_CELLS { FACTOR } else { 1 });
    let [nx, ny, nz] = dims;
    let cd = [0, 1, 2].map(|a| dims[a].div_ceil(factor[a]));
    let [cx, cy, cz] = cd;
    let mut coarse = vec![0u8; cx * cy * cz];
    coarse
        .par_chunks_mut(cx * cy)
        .enumerate()
        .for_each(|(kc, plane)| {
            for jc in 0..cy {
                for ic in 0..cx {
                    let (mut solid_cells, mut cells) = (0usize, 0usize);
                    for k in kc * factor[2]..((kc + 1) * factor[2]).min(nz) {
                        for j in jc * factor[1]..((jc + 1) * factor[1]).min(ny) {
                            for i in ic * factor[0]..((ic + 1) * factor[0]).min(nx) {
                                cells += 1;
                                solid_cells += usize::from(solid[(k * ny + j) * nx + i] != 0);
                            }
                        }
                    }
                    plane[jc * cx + ic] = u8::from(cells > 0 && 2 * solid_cells >= cells);
                }
            }
        });
    CoarseGrid {
        dims: cd,
        spacing: [0, 1, 2].map(|a| spacing[a] * factor[a] as f64),
        solid: coarse,
        factor,
    }
}

/// The coarse velocity trilinearly interpolated onto the fine grid's faces (each component
/// between its own staggered samples, clamped at the coarse grid's ends). Faces that are not
/// free on the fine grid (solid, ground, lid, symmetry, inflow) are left at zero: the caller
/// imposes the boundary values and projects.
pub fn prolong(coarse: &MacGrid, vel: &Velocity, fine: &MacGrid) -> Velocity {
    let mut out = Velocity::zeros(fine);
    let (hc, hf) = (coarse.spacing(), fine.spacing());
    for c in Comp::ALL {
        let off = c.offset();
        let cdims = coarse.dims(c);
        let [fi, fj, _] = fine.dims(c);
        let src = vel.comp(c);
        let roles = fine.roles(c);
        // Per axis, for each fine index: the coarse bracket's lower index and weight.
        let bracket = |a: usize, n_fine: usize| -> Vec<(usize, f64)> {
            (0..n_fine)
                .map(|t| {
                    let x = (t as f64 + off[a]) * hf[a] / hc[a] - off[a];
                    let n = cdims[a];
                    if n < 2 {
                        return (0, 0.0);
                    }
                    let x = x.clamp(0.0, (n - 1) as f64);
                    let lo = (x.floor() as usize).min(n - 2);
                    (lo, x - lo as f64)
                })
                .collect()
        };
        let fd = fine.dims(c);
        let (bx, by, bz) = (bracket(0, fd[0]), bracket(1, fd[1]), bracket(2, fd[2]));
        let [ci, cj, _] = cdims;
        let at = |k: usize, j: usize, i: usize| src[(k * cj + j) * ci + i];
        let step = |n: usize, lo: usize| usize::from(n > 1 && lo + 1 < n);
        let (sx, sy, sz) = (cdims[0], cdims[1], cdims[2]);
        out.comp_mut(c)
            .par_chunks_mut(fi * fj)
            .enumerate()
            .for_each(|(k, plane)| {
                let (k0, tz) = bz[k];
                let k1 = k0 + step(sz, k0);
                for (j, &(j0, ty)) in by.iter().enumerate() {
                    let j1 = j0 + step(sy, j0);
                    for (i, &(i0, tx)) in bx.iter().enumerate() {
                        let n = j * fi + i;
                        if !matches!(roles[k * fi * fj + n], Role::Open | Role::Outflow) {
                            continue;
                        }
                        let i1 = i0 + step(sx, i0);
                        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
                        let y0 = lerp(
                            lerp(at(k0, j0, i0), at(k0, j0, i1), tx),
                            lerp(at(k0, j1, i0), at(k0, j1, i1), tx),
                            ty,
                        );
                        let y1 = lerp(
                            lerp(at(k1, j0, i0), at(k1, j0, i1), tx),
                            lerp(at(k1, j1, i0), at(k1, j1, i1), tx),
                            ty,
                        );
                        plane[n] = lerp(y0, y1, tz);
                    }
                }
            });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cfd::boundary;

    #[test]
    fn coarsening_keeps_buildings_by_majority_and_ties() {
        // 32 × 16 × 20 cells; a block 4 × 4 cells wide and 3 layers tall (a tie in its top
        // coarse layer: layers 0–1 full, layer 2 half) and a lone cell (a minority).
        let dims = [32, 16, 20];
        let mut solid = vec![0u8; 32 * 16 * 20];
        for k in 0..3 {
            for j in 4..8 {
                for i in 8..12 {
                    solid[(k * 16 + j) * 32 + i] = 1;
                }
            }
        }
        solid[(10 * 16 + 10) * 32 + 20] = 1;
        let c = coarsen(dims, [4.0, 4.0, 1.5], &solid);
        assert_eq!(c.dims, [16, 8, 10]);
        assert_eq!(c.spacing, [8.0, 8.0, 3.0]);
        let cs = |k: usize, j: usize, i: usize| c.solid[(k * 8 + j) * 16 + i];
        for (j, i) in [(2, 4), (2, 5), (3, 4), (3, 5)] {
            assert_eq!(cs(0, j, i), 1);
            assert_eq!(cs(1, j, i), 1, "a half-full coarse cell is solid");
            assert_eq!(cs(2, j, i), 0);
        }
        assert_eq!(cs(5, 5, 10), 0, "one fine cell of eight is air");
        assert_eq!(c.solid.iter().filter(|&&s| s != 0).count(), 8);
        // An axis shorter than MIN_FINE_CELLS is not coarsened; odd counts round up.
        let c = coarsen([33, 8, 17], [4.0, 4.0, 1.5], &vec![0; 33 * 8 * 17]);
        assert_eq!((c.dims, c.factor), ([17, 8, 9], [2, 1, 2]));
    }

    #[test]
    fn prolongation_is_exact_for_linear_fields() {
        // A field linear in x, y, z on each component's own samples is reproduced exactly at
        // every fine face inside the coarse samples' range, and clamped beyond it.
        let sides = boundary::classify([1.0, 0.0, 0.0]);
        let (fine_dims, h) = ([24usize, 20, 18], [4.0, 4.0, 1.5]);
        let solid = vec![0u8; fine_dims.iter().product()];
        let cg = coarsen(fine_dims, h, &solid);
        let [cx, cy, cz] = cg.dims;
        let coarse = MacGrid::new(
            cx,
            cy,
            cz,
            cg.spacing[0],
            cg.spacing[1],
            cg.spacing[2],
            &cg.solid,
            sides,
        );
        let [fx, fy, fz] = fine_dims;
        let fine = MacGrid::new(fx, fy, fz, h[0], h[1], h[2], &solid, sides);
        let f = |c: Comp, p: [f64; 3]| match c {
            Comp::U => 1.0 + 0.01 * p[0] - 0.02 * p[1] + 0.03 * p[2],
            Comp::V => -2.0 + 0.005 * p[0] + 0.01 * p[2],
            Comp::W => 0.3 - 0.004 * p[1] + 0.002 * p[2],
        };
        let mut v = Velocity::zeros(&coarse);
        for c in Comp::ALL {
            let [ni, nj, nk] = coarse.dims(c);
            let o = c.offset();
            for k in 0..nk {
                for j in 0..nj {
                    for i in 0..ni {
                        let p = [
                            (i as f64 + o[0]) * cg.spacing[0],
                            (j as f64 + o[1]) * cg.spacing[1],
                            (k as f64 + o[2]) * cg.spacing[2],
                        ];
                        v.comp_mut(c)[(k * nj + j) * ni + i] = f(c, p);
                    }
                }
            }
        }
        let out = prolong(&coarse, &v, &fine);
        let mut checked = 0;
        for c in Comp::ALL {
            let [ni, nj, nk] = fine.dims(c);
            let o = c.offset();
            let cdims = coarse.dims(c);
            for k in 0..nk {
                for j in 0..nj {
                    for i in 0..ni {
                        let n = (k * nj + j) * ni + i;
                        if !matches!(fine.roles(c)[n], Role::Open | Role::Outflow) {
                            assert_eq!(out.comp(c)[n], 0.0);
                            continue;
                        }
                        let p = [
                            (i as f64 + o[0]) * h[0],
                            (j as f64 + o[1]) * h[1],
                            (k as f64 + o[2]) * h[2],
                        ];
                        // Inside the coarse samples' span on every axis.
                        let inside = (0..3).all(|a| {
                            let lo = o[a] * cg.spacing[a];
                            let hi = (cdims[a] as f64 - 1.0 + o[a]) * cg.spacing[a];
                            p[a] >= lo && p[a] <= hi
                        });
                        if inside {
                            let want = f(c, p);
                            assert!((out.comp(c)[n] - want).abs() < 1e-12, "{c:?} {k} {j} {i}");
                            checked += 1;
                        }
                    }
                }
            }
        }
        assert!(checked > 10_000, "{checked}");
    }
}
