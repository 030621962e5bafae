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

/// Columns per side of a tile: a tile of one layer holds 16 × 16 cells of four floats (the
/// three weighted sums and the weight sum), 4 KiB, one page.
const TILE: usize = 16;
const TILE_FLOATS: usize = TILE * TILE * 4;
/// Floats per page, for aligning the first tile.
const PAGE_FLOATS: usize = 4096 / 4;

/// Weighted sums over a horizontal window (all layers) of the reference grid, stored in
/// page-sized tiles of 16 × 16 columns of one layer. A corridor's patches cover a diagonal band
/// of the window; in row-major order nearly every page of the band's layers would be written,
/// so the sums took about three times the memory the patches cover, and memory touched for the
/// first time is what costs on these VMs (docs/benchmarks.md, "Fresh memory"). Tiles no patch
/// reaches are never written nor read.
pub struct Blender {
    /// Window size (nz, ny, nx) and its first cell (j0, i0) on the reference grid.
    pub dims: [usize; 3],
    pub offset: [usize; 2],
    tiles: Tiles,
    /// Whether a patch has written to each tile.
    touched: Vec<bool>,
}

/// The tile storage: zeroed (lazily mapped) floats, the first tile at a page boundary.
struct Tiles {
    data: Vec<f32>,
    start: usize,
    /// Tiles along y and x.
    ny: usize,
    nx: usize,
}

impl Tiles {
    fn new(dims: [usize; 3]) -> Tiles {
        let (ny, nx) = (dims[1].div_ceil(TILE), dims[2].div_ceil(TILE));
        let data = vec![0f32; dims[0] * ny * nx * TILE_FLOATS + PAGE_FLOATS];
        let misalign = (data.as_ptr() as usize / 4) % PAGE_FLOATS;
        let start = (PAGE_FLOATS - misalign) % PAGE_FLOATS;
        Tiles {
            data,
            start,
            ny,
            nx,
        }
    }

    /// Tile index of window cell (k, j, i) and the cell's first float.
    #[inline]
    fn locate(&self, k: usize, j: usize, i: usize) -> (usize, usize) {
        let t = (k * self.ny + j / TILE) * self.nx + i / TILE;
        (
            t,
            self.start + t * TILE_FLOATS + 4 * ((j % TILE) * TILE + i % TILE),
        )
    }
}

impl Blender {
    pub fn new(dims: [usize; 3], offset: [usize; 2]) -> Blender {
        let tiles = Tiles::new(dims);
        let count = dims[0] * tiles.ny * tiles.nx;
        Blender {
            dims,
            offset,
            tiles,
            touched: vec![false; count],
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
        let [k0, j0, i0] = patch.origin;
        let (jw, iw) = (j0 - self.offset[0], i0 - self.offset[1]);
        for k in 0..pz {
            for j in 0..py {
                let wzy = w[0][k] * w[1][j];
                let src = (k * py + j) * px;
                // Runs of the row inside one tile.
                let mut i = 0;
                while i < px {
                    let (t, first) = self.tiles.locate(k0 + k, jw + j, iw + i);
                    self.touched[t] = true;
                    let run = (TILE - (iw + i) % TILE).min(px - i);
                    for r in 0..run {
                        let wt = wzy * w[2][i + r];
                        let cell = &mut self.tiles.data[first + 4 * r..first + 4 * r + 4];
                        cell[3] += wt;
                        for d in 0..3 {
                            cell[d] += wt * values[3 * (src + i + r) + d];
                        }
                    }
                    i += run;
                }
            }
        }
    }

    /// The blended field: NaN where no patch contributed, 0 in solid cells (`solid` on the
    /// window, (nz, ny, nx)); tiles divided in place, layer by layer on all threads.
    pub fn finish_tiled(self, solid: Vec<u8>) -> Blended {
        let [_, ny, nx] = self.dims;
        assert_eq!(
            solid.len(),
            self.dims.iter().product::<usize>(),
            "window solid"
        );
        let mut tiles = self.tiles;
        let (start, tny, tnx) = (tiles.start, tiles.ny, tiles.nx);
        let per_layer = tny * tnx;
        tiles.data[start..start + self.dims[0] * per_layer * TILE_FLOATS]
            .par_chunks_mut(per_layer * TILE_FLOATS)
            .zip(self.touched.par_chunks(per_layer))
            .enumerate()
            .for_each(|(k, (layer, touched))| {
                for (t, tile) in layer.chunks_exact_mut(TILE_FLOATS).enumerate() {
                    if !touched[t] {
                        continue;
                    }
                    let (tj, ti) = (t / tnx * TILE, t % tnx * TILE);
                    for (c, v) in tile.chunks_exact_mut(4).enumerate() {
                        let (j, i) = (tj + c / TILE, ti + c % TILE);
                        if j >= ny || i >= nx {
                            continue;
                        }
                        let w = v[3];
                        if solid[(k * ny + j) * nx + i] != 0 {
                            v[..3].fill(0.0);
                        } else if w > 0.0 {
                            v[..3].iter_mut().for_each(|x| *x /= w);
                        } else {
                            v[..3].fill(f32::NAN);
                        }
                    }
                }
            });
        Blended {
            dims: self.dims,
            tiles,
            touched: self.touched,
            solid,
        }
    }

    /// [`Blender::finish_tiled`] as a dense (nz, ny, nx, 3) window field.
    pub fn finish(self, solid: &[u8]) -> Vec<f32> {
        self.finish_tiled(solid.to_vec()).to_window()
    }
}

/// A blended field on the window, in the blender's tiles (see [`Blender`]).
pub struct Blended {
    /// Window size (nz, ny, nx).
    pub dims: [usize; 3],
    tiles: Tiles,
    touched: Vec<bool>,
    solid: Vec<u8>,
}

/// Where window column (j, i) lies in every layer's tiles, for reading many layers of it.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    /// Tile index within a layer, the cell's first float in layer 0's tiles, j·nx + i.
    tile: u32,
    first: u32,
    index: u32,
}

impl Blended {
    /// The value at window cell (k, j, i): reference-frame components at U_ref, NaN where no
    /// patch contributed, 0 in solid cells.
    #[inline]
    pub fn get(&self, k: usize, j: usize, i: usize) -> [f32; 3] {
        self.at(k, self.column(j, i))
    }

    /// Window column (j, i), located once.
    pub fn column(&self, j: usize, i: usize) -> Column {
        let (t, first) = self.tiles.locate(0, j, i);
        Column {
            tile: t as u32,
            first: first as u32,
            index: (j * self.dims[2] + i) as u32,
        }
    }

    /// [`Blended::get`] at layer k of a located column.
    #[inline]
    pub fn at(&self, k: usize, c: Column) -> [f32; 3] {
        let per_layer = self.tiles.ny * self.tiles.nx;
        let t = k * per_layer + c.tile as usize;
        if self.touched[t] {
            let first = c.first as usize + k * per_layer * TILE_FLOATS;
            let v = &self.tiles.data[first..first + 3];
            [v[0], v[1], v[2]]
        } else if self.solid[k * self.dims[1] * self.dims[2] + c.index as usize] != 0 {
            [0.0; 3]
        } else {
            [f32::NAN; 3]
        }
    }

    /// Fill layers from..to, upward, from the layer below: value(k) = value(k − 1)·ratio(k) in
    /// fluid cells whose cell below is fluid and holds a value (others keep NaN, or 0 if solid).
    pub fn extend_up(&mut self, from: usize, to: usize, ratio: impl Fn(usize) -> f32) {
        let [nz, ny, nx] = self.dims;
        let per_layer = self.tiles.ny * self.tiles.nx;
        for k in from.max(1)..to.min(nz) {
            // A tile first reached here starts as "no value" (0 in solid cells), like finish.
            for t in 0..per_layer {
                let (below, here) = ((k - 1) * per_layer + t, k * per_layer + t);
                if self.touched[below] && !self.touched[here] {
                    self.touched[here] = true;
                    let (tj, ti) = (t / self.tiles.nx * TILE, t % self.tiles.nx * TILE);
                    for c in 0..TILE * TILE {
                        let (j, i) = (tj + c / TILE, ti + c % TILE);
                        if j >= ny || i >= nx {
                            continue;
                        }
                        let (_, first) = self.tiles.locate(k, j, i);
                        let solid = self.solid[(k * ny + j) * nx + i] != 0;
                        self.tiles.data[first..first + 3].fill(if solid { 0.0 } else { f32::NAN });
                    }
                }
            }
            let r = ratio(k);
            for j in 0..ny {
                for i in 0..nx {
                    let (here, under) = ((k * ny + j) * nx + i, ((k - 1) * ny + j) * nx + i);
                    let below = self.get(k - 1, j, i);
                    if below[0].is_nan() || self.solid[here] != 0 || self.solid[under] != 0 {
                        continue;
                    }
                    let (_, first) = self.tiles.locate(k, j, i);
                    let v = &mut self.tiles.data[first..first + 3];
                    for d in 0..3 {
                        v[d] = below[d] * r;
                    }
                }
            }
        }
    }

    /// Add `profile(k)` to every predicted fluid cell of layer k.
    pub fn add_profile(&mut self, profile: impl Fn(usize) -> [f32; 3]) {
        let [nz, ny, nx] = self.dims;
        for k in 0..nz {
            let b = profile(k);
            for j in 0..ny {
                for i in 0..nx {
                    let (t, first) = self.tiles.locate(k, j, i);
                    if !self.touched[t] || self.solid[(k * ny + j) * nx + i] != 0 {
                        continue;
                    }
                    let v = &mut self.tiles.data[first..first + 3];
                    if !v[0].is_nan() {
                        v.iter_mut().zip(b).for_each(|(x, bx)| *x += bx);
                    }
                }
            }
        }
    }

    /// The dense (nz, ny, nx, 3) window field.
    pub fn to_window(&self) -> Vec<f32> {
        let [nz, ny, nx] = self.dims;
        let mut out = vec![0f32; 3 * nz * ny * nx];
        out.par_chunks_mut(3 * ny * nx)
            .enumerate()
            .for_each(|(k, layer)| {
                for (c, v) in layer.chunks_exact_mut(3).enumerate() {
                    v.copy_from_slice(&self.get(k, c / nx, c % nx));
                }
            });
        out
    }

    /// The window's solid cells, (nz, ny, nx).
    pub fn solid(&self) -> &[u8] {
        &self.solid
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The row-major blend the tiles replace, as the reference.
    fn dense_blend(
        grid: &PatchGrid,
        dims: [usize; 3],
        patches: &[(Patch, Vec<f32>)],
        solid: &[u8],
    ) -> Vec<f32> {
        let [_, ny, nx] = dims;
        let n: usize = dims.iter().product();
        let (mut acc, mut wsum) = (vec![0f32; 3 * n], vec![0f32; n]);
        let [pz, py, px] = grid.shape();
        for (patch, values) in patches {
            let w: Vec<Vec<f32>> = (0..3)
                .map(|a| grid.axes[a].weights(patch.origin[a]))
                .collect();
            let [k0, j0, i0] = patch.origin;
            for k in 0..pz {
                for j in 0..py {
                    for i in 0..px {
                        let wt = w[0][k] * w[1][j] * w[2][i];
                        let c = ((k0 + k) * ny + j0 + j) * nx + i0 + i;
                        wsum[c] += wt;
                        for d in 0..3 {
                            acc[3 * c + d] += wt * values[3 * ((k * py + j) * px + i) + d];
                        }
                    }
                }
            }
        }
        for c in 0..n {
            let v = &mut acc[3 * c..3 * c + 3];
            if solid[c] != 0 {
                v.fill(0.0);
            } else if wsum[c] > 0.0 {
                v.iter_mut().for_each(|x| *x /= wsum[c]);
            } else {
                v.fill(f32::NAN);
            }
        }
        acc
    }

    #[test]
    fn tiles_give_the_row_major_blend_bit_for_bit() {
        // A window that is no multiple of the tile, patches that leave parts of it uncovered,
        // solid cells inside and outside the covered part.
        let dims = [10, 37, 70];
        let grid = PatchGrid::new(dims, [8, 16, 16]);
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let s = grid.shape();
        let patches: Vec<(Patch, Vec<f32>)> = grid
            .all()
            .into_iter()
            .enumerate()
            // Every third patch left out, and none in the east part of the window: cells
            // without weight inside covered tiles and whole tiles no patch reaches.
            .filter(|(n, p)| n % 3 != 1 && p.origin[2] < 20)
            .map(|(_, p)| {
                (
                    p,
                    (0..3 * s.iter().product::<usize>())
                        .map(|_| next() * 8.0 - 4.0)
                        .collect(),
                )
            })
            .collect();
        let solid: Vec<u8> = (0..dims.iter().product::<usize>())
            .map(|_| u8::from(next() < 0.1))
            .collect();
        let want = dense_blend(&grid, dims, &patches, &solid);
        let mut b = Blender::new(dims, [0, 0]);
        for (p, v) in &patches {
            b.add(&grid, Taper::RaisedCosine, *p, v);
        }
        let got = b.finish(&solid);
        assert!(want.iter().any(|v| v.is_nan()) && want.contains(&0.0));
        for (c, (w, g)) in want.iter().zip(&got).enumerate() {
            assert!(
                w.to_bits() == g.to_bits() || (w.is_nan() && g.is_nan()),
                "cell {c}: {w} vs {g}"
            );
        }
    }

    #[test]
    fn extend_up_continues_each_fluid_cell_from_the_fluid_value_below() {
        // Patches cover layers 0..8 of 12 and only part of the window; solid cells scattered
        // (one under a continued layer, one in it). Layers 8..11 continue, layer 11 does not.
        let dims = [12, 20, 40];
        let [_, ny, nx] = dims;
        let grid = PatchGrid::new([8, 20, 40], [8, 16, 16]);
        let s = grid.shape();
        let patches: Vec<(Patch, Vec<f32>)> = grid
            .all()
            .into_iter()
            .filter(|p| p.origin[2] < 16)
            .map(|p| {
                let v = (0..3 * s.iter().product::<usize>())
                    .map(|n| 1.0 + (n % 17) as f32 * 0.25)
                    .collect();
                (p, v)
            })
            .collect();
        let mut solid = vec![0u8; dims.iter().product()];
        let at = |k: usize, j: usize, i: usize| (k * ny + j) * nx + i;
        solid[at(7, 3, 5)] = 1;
        solid[at(9, 4, 6)] = 1;
        let mut b = Blender::new(dims, [0, 0]);
        for (p, v) in &patches {
            b.add(&grid, Taper::RaisedCosine, *p, v);
        }
        let mut blended = b.finish_tiled(solid.clone());
        let before = blended.to_window();
        let ratio = |k: usize| 1.0 + 0.01 * k as f32;
        blended.extend_up(8, 11, ratio);
        let after = blended.to_window();
        let mut want = before.clone();
        for k in 8..11 {
            for j in 0..ny {
                for i in 0..nx {
                    let (c, u) = (at(k, j, i), at(k - 1, j, i));
                    if solid[c] == 0 && solid[u] == 0 && !want[3 * u].is_nan() {
                        for d in 0..3 {
                            want[3 * c + d] = want[3 * u + d] * ratio(k);
                        }
                    }
                }
            }
        }
        let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        assert!(want.iter().zip(&after).all(|(w, g)| same(*w, *g)));
        // Continued: covered columns; NaN: uncovered ones, the cell over the solid one, layer 11.
        assert!(after[3 * at(10, 10, 10)].is_finite());
        assert!(after[3 * at(10, 10, 30)].is_nan());
        assert!(after[3 * at(8, 3, 5)].is_nan());
        assert_eq!(after[3 * at(9, 4, 6)], 0.0);
        assert!(after[3 * at(10, 4, 6)].is_nan());
        assert!(after[3 * at(11, 10, 10)].is_nan());
    }
}
