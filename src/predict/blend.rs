//! Blending overlapping patch predictions into one field, and the seam metric.
//!
//! Each patch's prediction is multiplied by its separable weight w_z(k)·w_y(j)·w_x(i)
//! ([`super::patches::Axis::weights`]: raised-cosine ramps over the overlaps, 1 at the domain
//! edge, never 0 inside a patch) and accumulated with the weight; the field is the weighted sum
//! divided by the weight sum, so it is a convex combination of the patch predictions at every
//! cell and nothing depends on whether the weights sum to 1.

use super::patches::{Patch, PatchGrid};
use rayon::prelude::*;

/// Which weights to blend with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Taper {
    /// Raised-cosine ramps over the overlaps (the pipeline's choice).
    RaisedCosine,
    /// 1 on each patch's core, 0 elsewhere: a hard cut, for showing what seams look like.
    Hard,
}

/// Weighted sums over a horizontal window (all layers) of the reference grid.
pub struct Blender {
    /// Window size (nz, ny, nx) and its first cell (j0, i0) on the reference grid.
    pub dims: [usize; 3],
    pub offset: [usize; 2],
    acc: Vec<f32>,
    wsum: Vec<f32>,
}

impl Blender {
    pub fn new(dims: [usize; 3], offset: [usize; 2]) -> Blender {
        let n = dims[0] * dims[1] * dims[2];
        Blender {
            dims,
            offset,
            acc: vec![0.0; 3 * n],
            wsum: vec![0.0; n],
        }
    }

    /// Add one patch's prediction `values` ((pz, py, px, 3), reference frame).
    pub fn add(&mut self, grid: &PatchGrid, taper: Taper, patch: Patch, values: &[f32]) {
        let [pz, py, px] = grid.shape();
        let w: Vec<Vec<f32>> = (0..3)
            .map(|a| match taper {
                Taper::RaisedCosine => grid.axes[a].weights(patch.origin[a]),
                Taper::Hard => grid.axes[a].hard_weights(patch.origin[a]),
            })
            .collect();
        let [_, ny, nx] = self.dims;
        let [k0, j0, i0] = patch.origin;
        let (jw, iw) = (j0 - self.offset[0], i0 - self.offset[1]);
        for k in 0..pz {
            for j in 0..py {
                let wzy = w[0][k] * w[1][j];
                let row = ((k0 + k) * ny + jw + j) * nx + iw;
                let src = (k * py + j) * px;
                for i in 0..px {
                    let wt = wzy * w[2][i];
                    let c = row + i;
                    self.wsum[c] += wt;
                    for d in 0..3 {
                        self.acc[3 * c + d] += wt * values[3 * (src + i) + d];
                    }
                }
            }
        }
    }

    /// The blended field (nz, ny, nx, 3) on the window: NaN where no patch contributed, 0 in
    /// solid cells (`solid` on the window, (nz, ny, nx)).
    pub fn finish(self, solid: &[u8]) -> Vec<f32> {
        let mut out = self.acc;
        let plane = self.dims[1] * self.dims[2];
        out.par_chunks_mut(3 * plane)
            .zip(self.wsum.par_chunks(plane))
            .zip(solid.par_chunks(plane))
            .for_each(|((out, wsum), solid)| {
                for ((v, &w), &s) in out.chunks_exact_mut(3).zip(wsum).zip(solid) {
                    if s != 0 {
                        v.fill(0.0);
                    } else if w > 0.0 {
                        v.iter_mut().for_each(|x| *x /= w);
                    } else {
                        v.fill(f32::NAN);
                    }
                }
            });
        out
    }
}

/// Seam metric of a field on the reference grid. For every face plane along an axis where
/// patch contributions start, end or hand over ([`super::patches::Axis::boundaries`]), the RMS
/// jump J = rms |f(c) − f(c − e_a)| (vector norm, m/s) over the plane's cell pairs is divided by
/// the interior gradient there, G = the RMS jump over the two parallel planes either side
/// (one cell away); the metric is the largest J/G over all boundary planes. A field that is
/// smooth across the boundaries reads about 1; a seam (two patches disagreeing along a plane)
/// adds its jump to J alone. Pairs touching a solid or unpredicted (NaN) cell are skipped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seams {
    pub ratio: f64,
    /// J and G of the worst plane, m/s.
    pub boundary_jump: f64,
    pub interior_jump: f64,
    /// Axis (0 z, 1 y, 2 x) and face index of the worst plane.
    pub axis: usize,
    pub face: usize,
}

/// [`Seams`] of `field` ((nz, ny, nx, 3) on the whole reference grid `grid` covers).
pub fn seam_metric(field: &[f32], dims: [usize; 3], grid: &PatchGrid, solid: &[u8]) -> Seams {
    let [nz, ny, nx] = dims;
    let strides = [ny * nx, nx, 1];
    // RMS jump across the face plane before index f along axis a.
    let plane_rms = |a: usize, f: usize| -> Option<f64> {
        if f == 0 || f >= dims[a] {
            return None;
        }
        let (mut sum, mut count) = (0f64, 0usize);
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let idx = [k, j, i];
                    if idx[a] != f {
                        continue;
                    }
                    let c = (k * ny + j) * nx + i;
                    let p = c - strides[a];
                    if solid[c] != 0 || solid[p] != 0 {
                        continue;
                    }
                    let d: f64 = (0..3)
                        .map(|q| (field[3 * c + q] as f64 - field[3 * p + q] as f64).powi(2))
                        .sum();
                    if d.is_nan() {
                        continue;
                    }
                    sum += d;
                    count += 1;
                }
            }
        }
        (count > 0).then(|| (sum / count as f64).sqrt())
    };
    let mut worst = Seams {
        ratio: 0.0,
        boundary_jump: 0.0,
        interior_jump: 0.0,
        axis: 0,
        face: 0,
    };
    for a in 0..3 {
        for f in grid.axes[a].boundaries() {
            let Some(j) = plane_rms(a, f) else { continue };
            let sides: Vec<f64> = [f.wrapping_sub(1), f + 1]
                .into_iter()
                .filter_map(|g| plane_rms(a, g))
                .collect();
            if sides.is_empty() {
                continue;
            }
            let g = (sides.iter().map(|v| v * v).sum::<f64>() / sides.len() as f64).sqrt();
            if g > 0.0 && j / g > worst.ratio {
                worst = Seams {
                    ratio: j / g,
                    boundary_jump: j,
                    interior_jump: g,
                    axis: a,
                    face: f,
                };
            }
        }
    }
    worst
}
