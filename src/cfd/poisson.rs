//! Pressure Poisson solver: conjugate gradients preconditioned by one geometric multigrid
//! V-cycle (MGCG; Tatebe 1993, "The multigrid preconditioned conjugate gradient method";
//! for fluid solvers with solids see McAdams, Sifakis & Teran 2010, "A parallel multigrid
//! Poisson solver for fluids simulation on large grids").
//!
//! The operator is the MAC pressure Laplacian with solids entering only through face
//! coefficients: a face between two fluid cells has conductance 1/h², every other face 0,
//! and a fluid cell on an outflow side gains 2/h² on its diagonal for the p = 0 condition at
//! that face. Written as A = −∇² (symmetric positive definite: every fluid cell connects to an
//! outflow face through the open sky).
//!
//! Coarse levels agglomerate 2 cells along each axis whose spacing is within √2 of the finest
//! one (semi-coarsening first undoes the 4 m × 1.5 m anisotropy, which point smoothers handle
//! badly). A coarse face's conductance is the sum of the fine conductances crossing it divided
//! by the coarsening factor along its normal: the rediscretized Laplacian with the open-area
//! fraction of the coarse face, which keeps solids and courtyards represented on every level.
//! Restriction sums children, prolongation injects (its transpose), smoothing is red–black
//! Gauss–Seidel in mirrored order before and after the coarse correction, so the V-cycle is a
//! symmetric preconditioner as CG requires.
//!
//! The V-cycle runs in f32 (solver version 5): its sweeps are bandwidth-bound, and a
//! preconditioner's precision sets only the convergence rate. CG's vectors, its matrix–vector
//! product and the max-residual stopping test stay f64, so the solve reaches the same
//! tolerance (on the CI city the mean CG iterations per step were the same, 8.18, as with the
//! f64 V-cycle, and the projection took 0.47 instead of 0.61 CPU s per step).
//!
//! Dot products are summed in fixed chunks in a fixed order, so results do not depend on the
//! number of threads.

use super::mac::{Comp, MacGrid, Role};
use crate::error::{Error, Result};
use rayon::prelude::*;

/// The number type of a multigrid level: f64 for the operator CG applies, f32 for the
/// V-cycle preconditioner (half the memory traffic of the bandwidth-bound sweeps; CG's own
/// vectors, residual and stopping test stay f64, so the precision of the preconditioner only
/// affects the convergence rate, not the solution).
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + 'static
{
    const ZERO: Self;
    fn from_f64(v: f64) -> Self;
    /// The bit pattern (for bit-identity tests).
    fn bits(self) -> u64;
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> f64 {
        v
    }
    fn bits(self) -> u64 {
        self.to_bits()
    }
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
    fn bits(self) -> u64 {
        self.to_bits() as u64
    }
}

const PRE_SWEEPS: usize = 2;
const POST_SWEEPS: usize = 2;
const COARSEST_SWEEPS: usize = 40;
const COARSEST_CELLS: usize = 512;
const CHUNK: usize = 4096;

/// Open-face bits of a fine-level cell, in the order the neighbour sum visits them.
const XP: u8 = 1;
const XM: u8 = 2;
const YP: u8 = 4;
const YM: u8 = 8;
const ZP: u8 = 16;
const ZM: u8 = 32;

/// The fine-level operator in compact form. On the finest level every face conductance is
/// either 1/h² of its axis (open face between two fluid cells) or 0, so one byte per cell with
/// a bit per open face replaces the three f64 conductance arrays, cutting the memory traffic
/// of relaxation and matrix–vector products (they are bandwidth-bound) from 6 to about 3
/// words per cell. A closed face's term in the f64 form is 0·x = ±0, and adding ±0 to the
/// partial sum (which starts at +0 and so is never −0) leaves it unchanged, so skipping those
/// terms gives bit-identical results.
#[derive(Clone)]
struct FaceMask<T> {
    bits: Vec<u8>,
    /// 1/h² along x, y, z.
    g: [T; 3],
}

struct Level<T> {
    n: [usize; 3],
    /// Conductance to the +x, +y, +z neighbour of each cell (0 on the last layer). Emptied on
    /// the finest level once the hierarchy is built; `mask` holds that operator.
    c: [Vec<T>; 3],
    /// The compact operator of the finest level (None on coarse levels).
    mask: Option<FaceMask<T>>,
    /// Dirichlet (outflow) diagonal contributions from x and y sides: read only while the
    /// hierarchy is built (`finish`, `coarsen`), emptied after.
    ex: Vec<T>,
    ey: Vec<T>,
    diag: Vec<T>,
    spacing: [f64; 3],
    /// Agglomeration factors to the next coarser level.
    factor: [usize; 3],
    x: Vec<T>,
    b: Vec<T>,
    r: Vec<T>,
}

impl<T: Real> Level<T> {
    fn len(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    /// Whether passes over this level are worth splitting across threads.
    fn par(&self) -> bool {
        self.len() >= PAR_MIN_CELLS
    }

    fn finish(&mut self) {
        let [nx, ny, nz] = self.n;
        let len = self.len();
        let mut diag = vec![T::ZERO; len];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = (k * ny + j) * nx + i;
                    let mut d =
                        self.c[0][c] + self.c[1][c] + self.c[2][c] + self.ex[c] + self.ey[c];
                    if i > 0 {
                        d += self.c[0][c - 1];
                    }
                    if j > 0 {
                        d += self.c[1][c - nx];
                    }
                    if k > 0 {
                        d += self.c[2][c - nx * ny];
                    }
                    diag[c] = d;
                }
            }
        }
        self.diag = diag;
        self.x = vec![T::ZERO; len];
        self.b = vec![T::ZERO; len];
        self.r = vec![T::ZERO; len];
    }

    /// Σ_neighbours conductance · value, at cell (k, j, i).
    #[inline(always)]
    fn neighbour_sum(&self, x: &[T], k: usize, j: usize, i: usize) -> T {
        let [nx, ny, nz] = self.n;
        let c = (k * ny + j) * nx + i;
        let layer = nx * ny;
        if let Some(m) = &self.mask {
            // Same terms in the same order as below, closed faces skipped (see FaceMask).
            assert!(x.len() == m.bits.len() && c < x.len());
            let b = m.bits[c];
            // SAFETY: a face bit is set only where the neighbour across that face exists
            // (checked when the mask is built: i + 1 < nx for XP, i > 0 for XM, and so on), so
            // every index read below is a cell of this level, and x has one value per cell
            // (asserted above).
            let at = |n: usize| unsafe { *x.get_unchecked(n) };
            let mut s = T::ZERO;
            if b & XP != 0 {
                s += m.g[0] * at(c + 1);
            }
            if b & XM != 0 {
                s += m.g[0] * at(c - 1);
            }
            if b & YP != 0 {
                s += m.g[1] * at(c + nx);
            }
            if b & YM != 0 {
                s += m.g[1] * at(c - nx);
            }
            if b & ZP != 0 {
                s += m.g[2] * at(c + layer);
            }
            if b & ZM != 0 {
                s += m.g[2] * at(c - layer);
            }
            return s;
        }
        let mut s = T::ZERO;
        if i + 1 < nx {
            s += self.c[0][c] * x[c + 1];
        }
        if i > 0 {
            s += self.c[0][c - 1] * x[c - 1];
        }
        if j + 1 < ny {
            s += self.c[1][c] * x[c + nx];
        }
        if j > 0 {
            s += self.c[1][c - nx] * x[c - nx];
        }
        if k + 1 < nz {
            s += self.c[2][c] * x[c + layer];
        }
        if k > 0 {
            s += self.c[2][c - layer] * x[c - layer];
        }
        s
    }

    /// The operator of row (k, j) for a row kernel if the row is interior: with 1 ≤ j < ny − 1
    /// and 1 ≤ k < nz − 1 every cell with 1 ≤ i < nx − 1 has all six neighbours, so its
    /// neighbour sum can be formed without bounds tests (see [`masked_sums`]). None on
    /// boundary rows.
    #[inline(always)]
    fn interior_row(&self, k: usize, j: usize) -> Option<RowOp<'_, T>> {
        let [nx, ny, nz] = self.n;
        let inside = nx >= 3 && j >= 1 && j + 1 < ny && k >= 1 && k + 1 < nz;
        if !inside {
            return None;
        }
        Some(match &self.mask {
            Some(m) => RowOp::Mask(m),
            None => RowOp::Coef(&self.c),
        })
    }

    /// out = A x.
    fn apply(&self, x: &[T], out: &mut [T]) {
        let [nx, ny, _] = self.n;
        for_planes(out, nx * ny, self.par(), |k, plane| {
            let ax = |c: usize, s: T| {
                if self.diag[c] > T::ZERO {
                    self.diag[c] * x[c] - s
                } else {
                    T::ZERO
                }
            };
            for j in 0..ny {
                let row0 = (k * ny + j) * nx;
                let out = &mut plane[j * nx..(j + 1) * nx];
                if let Some(m) = self.interior_row(k, j) {
                    masked_sums(x, m, row0 + 1, nx - 2, 1, nx, nx * ny, &mut out[1..nx - 1]);
                    for (i, o) in out.iter_mut().enumerate().take(nx - 1).skip(1) {
                        *o = ax(row0 + i, *o);
                    }
                    for i in [0, nx - 1] {
                        out[i] = ax(row0 + i, self.neighbour_sum(x, k, j, i));
                    }
                    continue;
                }
                for (i, o) in out.iter_mut().enumerate() {
                    let c = row0 + i;
                    *o = if self.diag[c] > T::ZERO {
                        self.diag[c] * x[c] - self.neighbour_sum(x, k, j, i)
                    } else {
                        T::ZERO
                    };
                }
            }
        });
    }

    /// One Gauss–Seidel half sweep over the cells of colour (i + j + k) mod 2 = `colour`.
    fn relax_colour(&mut self, colour: usize) {
        let [nx, ny, _] = self.n;
        // Move x out so no shared reference to it coexists with the raw writes below.
        let mut x = std::mem::take(&mut self.x);
        let shared = SharedSlice::new(&mut x);
        let this = &*self;
        let sweep = |k: usize| {
            let mut sums = vec![T::ZERO; nx / 2 + 1];
            for j in 0..ny {
                let start = (colour + j + k) % 2;
                if let Some(m) = this.interior_row(k, j) {
                    // The cells of this colour with 1 ≤ i < nx − 1 (i ≡ start mod 2): their
                    // neighbour sums in one vectorizable pass, then the same update as below.
                    let row0 = (k * ny + j) * nx;
                    let first = if start == 0 { 2 } else { 1 };
                    let count = if first + 1 < nx {
                        (nx - 2 - first) / 2 + 1
                    } else {
                        0
                    };
                    // SAFETY: as below; the pass reads only cells of the other colour.
                    let x = unsafe { shared.as_slice() };
                    let (b, diag) = (&this.b, &this.diag);
                    let out = &mut sums[..count];
                    masked_updates(x, m, b, diag, row0 + first, count, nx, nx * ny, out);
                    // SAFETY: as above; the row's cells of this colour are in bounds.
                    unsafe { shared.write_where_active(out, diag, row0 + first) };
                    for i in [0, nx - 1] {
                        let c = row0 + i;
                        if i % 2 == start && this.diag[c] > T::ZERO {
                            let s = unsafe { this.neighbour_sum(shared.as_slice(), k, j, i) };
                            unsafe { shared.write(c, (this.b[c] + s) / this.diag[c]) };
                        }
                    }
                    continue;
                }
                for i in (start..nx).step_by(2) {
                    let c = (k * ny + j) * nx + i;
                    if this.diag[c] > T::ZERO {
                        // SAFETY: cells of one colour only read cells of the other colour, and
                        // each cell of this colour is written by exactly one task.
                        let s = unsafe { this.neighbour_sum(shared.as_slice(), k, j, i) };
                        unsafe { shared.write(c, (this.b[c] + s) / this.diag[c]) };
                    }
                }
            }
        };
        if this.par() {
            (0..this.n[2]).into_par_iter().for_each(sweep);
        } else {
            (0..this.n[2]).for_each(sweep);
        }
        self.x = x;
    }

    /// r = b − A x in one pass (the same operations as `apply` followed by the subtraction).
    fn residual(&mut self) {
        let [nx, ny, _] = self.n;
        let mut r = std::mem::take(&mut self.r);
        let this = &*self;
        for_planes(&mut r, nx * ny, this.par(), |k, plane| {
            let res = |c: usize, s: T| {
                let ax = if this.diag[c] > T::ZERO {
                    this.diag[c] * this.x[c] - s
                } else {
                    T::ZERO
                };
                this.b[c] - ax
            };
            for j in 0..ny {
                let row0 = (k * ny + j) * nx;
                let out = &mut plane[j * nx..(j + 1) * nx];
                if let Some(m) = this.interior_row(k, j) {
                    masked_sums(
                        &this.x,
                        m,
                        row0 + 1,
                        nx - 2,
                        1,
                        nx,
                        nx * ny,
                        &mut out[1..nx - 1],
                    );
                    for (i, o) in out.iter_mut().enumerate().take(nx - 1).skip(1) {
                        *o = res(row0 + i, *o);
                    }
                    for i in [0, nx - 1] {
                        out[i] = res(row0 + i, this.neighbour_sum(&this.x, k, j, i));
                    }
                    continue;
                }
                for (i, o) in out.iter_mut().enumerate() {
                    let c = row0 + i;
                    let ax = if this.diag[c] > T::ZERO {
                        this.diag[c] * this.x[c] - this.neighbour_sum(&this.x, k, j, i)
                    } else {
                        T::ZERO
                    };
                    *o = this.b[c] - ax;
                }
            }
        });
        self.r = r;
    }

    /// The first half sweep (colour 0) of a relaxation that starts from x = 0: every
    /// neighbour of a colour-0 cell is still 0, so its sum is +0 and the update is
    /// (b + 0) / diag, written without reading the neighbours (bit-identical to
    /// `relax_colour(0)` on a zero x). Colour-1 cells stay 0.
    fn relax_first_from_zero(&mut self) {
        let [nx, ny, _] = self.n;
        let mut x = std::mem::take(&mut self.x);
        let this = &*self;
        for_planes(&mut x, nx * ny, this.par(), |k, plane| {
            for j in 0..ny {
                for i in 0..nx {
                    let c = (k * ny + j) * nx + i;
                    plane[j * nx + i] = if (i + j + k) % 2 == 0 && this.diag[c] > T::ZERO {
                        (this.b[c] + T::ZERO) / this.diag[c]
                    } else {
                        T::ZERO
                    };
                }
            }
        });
        self.x = x;
    }
}

impl Level<f64> {
    /// The same level in f32 (the V-cycle's copy).
    fn to_f32(&self) -> Level<f32> {
        let cv = |v: &Vec<f64>| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
        Level {
            n: self.n,
            c: [cv(&self.c[0]), cv(&self.c[1]), cv(&self.c[2])],
            mask: self.mask.as_ref().map(|m| FaceMask {
                bits: m.bits.clone(),
                g: m.g.map(|g| g as f32),
            }),
            ex: Vec::new(),
            ey: Vec::new(),
            diag: cv(&self.diag),
            spacing: self.spacing,
            factor: self.factor,
            x: cv(&self.x),
            b: cv(&self.b),
            r: cv(&self.r),
        }
    }
}

/// Neighbour sums of the fine-level cells `first + step·t`, t < count, on an interior row
/// (every such cell has all six neighbours), into `out[t]`. Branch-free, so it vectorizes: a
/// closed face adds +0 instead of being skipped, and since the partial sum starts at +0 and
/// so is never −0 (see [`FaceMask`]), s + 0 = s exactly; the open-face terms are the same
/// products added in the same order as in `Level::neighbour_sum`, so every sum is
/// bit-identical to it.
#[allow(clippy::too_many_arguments)]
fn masked_sums<T: Real>(
    x: &[T],
    op: RowOp<T>,
    first: usize,
    count: usize,
    step: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: `wide` is true only where the CPU has the features (`simd_available`).
        unsafe { masked_sums_wide(x, op, first, count, step, nx, layer, out) };
        return;
    }
    row_sums_body(x, op, first, count, step, nx, layer, out);
}

/// Whether the row kernels run their AVX-512 build.
#[inline(always)]
fn wide() -> bool {
    super::advection::simd_available()
}

/// The operator a row kernel applies: the fine level's face mask or a coarse level's
/// conductance arrays.
#[derive(Clone, Copy)]
enum RowOp<'a, T> {
    Mask(&'a FaceMask<T>),
    Coef(&'a [Vec<T>; 3]),
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_sums_body<T: Real>(
    x: &[T],
    op: RowOp<T>,
    first: usize,
    count: usize,
    step: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    match op {
        RowOp::Mask(m) => masked_sums_body(x, m, first, count, step, nx, layer, out),
        RowOp::Coef(c) => coef_sums_body(x, c, first, count, step, nx, layer, out),
    }
}

/// Neighbour sums of coarse-level cells on an interior row (every neighbour exists, so
/// every term of `Level::neighbour_sum` is present), the same terms in the same order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn coef_sums_body<T: Real>(
    x: &[T],
    c3: &[Vec<T>; 3],
    first: usize,
    count: usize,
    step: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    if count == 0 {
        return;
    }
    let last = first + step * (count - 1);
    assert!(first >= layer && last + layer < x.len());
    assert!(c3.iter().all(|a| a.len() == x.len()) && out.len() >= count && step >= 1);
    let [cx, cy, cz] = [&c3[0][..], &c3[1][..], &c3[2][..]];
    for (t, o) in out[..count].iter_mut().enumerate() {
        let n = first + step * t;
        // SAFETY: layer ≤ n and n + layer < len for every n of the pass (asserted), nx ≤
        // layer, and the conductance arrays have one value per cell.
        let v = |a: &[T], i: usize| unsafe { *a.get_unchecked(i) };
        let mut s = T::ZERO;
        s += v(cx, n) * v(x, n + 1);
        s += v(cx, n - 1) * v(x, n - 1);
        s += v(cy, n) * v(x, n + nx);
        s += v(cy, n - nx) * v(x, n - nx);
        s += v(cz, n) * v(x, n + layer);
        s += v(cz, n - layer) * v(x, n - layer);
        *o = s;
    }
}

/// As [`masked_sums`], then the Gauss–Seidel update (b + s) / diag of each cell into `out`
/// (meaningless where diag = 0; the caller writes only cells with diag > 0).
#[allow(clippy::too_many_arguments)]
fn masked_updates<T: Real>(
    x: &[T],
    op: RowOp<T>,
    b: &[T],
    diag: &[T],
    first: usize,
    count: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: as in `masked_sums`.
        unsafe { masked_updates_wide(x, op, b, diag, first, count, nx, layer, out) };
        return;
    }
    masked_updates_body(x, op, b, diag, first, count, nx, layer, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
#[allow(clippy::too_many_arguments)]
unsafe fn masked_updates_wide<T: Real>(
    x: &[T],
    op: RowOp<T>,
    b: &[T],
    diag: &[T],
    first: usize,
    count: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    masked_updates_body(x, op, b, diag, first, count, nx, layer, out)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn masked_updates_body<T: Real>(
    x: &[T],
    op: RowOp<T>,
    b: &[T],
    diag: &[T],
    first: usize,
    count: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    if count == 0 {
        return;
    }
    row_sums_body(x, op, first, count, 2, nx, layer, out);
    let last = first + 2 * (count - 1);
    assert!(last < b.len() && last < diag.len());
    for (t, o) in out[..count].iter_mut().enumerate() {
        let c = first + 2 * t;
        // SAFETY: c ≤ last < len (asserted).
        let (bc, dc) = unsafe { (*b.get_unchecked(c), *diag.get_unchecked(c)) };
        *o = (bc + *o) / dc;
    }
}

/// [`masked_sums_body`] compiled with AVX-512 (same operations per lane, no FMA).
///
/// # Safety
/// The CPU must have avx2, avx512f, avx512dq and avx512vl.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
#[allow(clippy::too_many_arguments)]
unsafe fn masked_sums_wide<T: Real>(
    x: &[T],
    op: RowOp<T>,
    first: usize,
    count: usize,
    step: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    if step == 2 {
        row_sums_body(x, op, first, count, 2, nx, layer, out)
    } else {
        row_sums_body(x, op, first, count, 1, nx, layer, out)
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn masked_sums_body<T: Real>(
    x: &[T],
    m: &FaceMask<T>,
    first: usize,
    count: usize,
    step: usize,
    nx: usize,
    layer: usize,
    out: &mut [T],
) {
    if count == 0 {
        return;
    }
    let last = first + step * (count - 1);
    assert!(first >= layer && last + layer < x.len() && m.bits.len() == x.len());
    assert!(out.len() >= count && step >= 1);
    let g = m.g;
    for (t, o) in out[..count].iter_mut().enumerate() {
        let c = first + step * t;
        // SAFETY: layer ≤ c and c + layer < x.len() for every c of the pass (asserted), and
        // nx ≤ layer, so all six neighbours and the mask byte are in bounds.
        let (b, at) = unsafe { (*m.bits.get_unchecked(c), |n: usize| *x.get_unchecked(n)) };
        let term = |bit: u8, v: T| if b & bit != 0 { v } else { T::ZERO };
        let mut s = T::ZERO;
        s += term(XP, g[0] * at(c + 1));
        s += term(XM, g[0] * at(c - 1));
        s += term(YP, g[1] * at(c + nx));
        s += term(YM, g[1] * at(c - nx));
        s += term(ZP, g[2] * at(c + layer));
        s += term(ZM, g[2] * at(c - layer));
        *o = s;
    }
}

/// Levels with fewer cells than this run their sweeps on the calling thread. A V-cycle makes
/// about 200 passes over the coarse levels (160 of them on the coarsest), and each parallel
/// pass over a few hundred cells costs more in thread hand-over (and, on a loaded machine, in
/// waiting for a descheduled worker) than its work. Same operations either way, so the result
/// does not depend on it.
const PAR_MIN_CELLS: usize = 1 << 15;

/// Run `f(k, plane_k)` over the planes of `data`, in parallel when `par`.
fn for_planes<T: Send, F>(data: &mut [T], plane: usize, par: bool, f: F)
where
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    if par {
        data.par_chunks_mut(plane)
            .enumerate()
            .for_each(|(k, p)| f(k, p));
    } else {
        data.chunks_mut(plane)
            .enumerate()
            .for_each(|(k, p)| f(k, p));
    }
}

/// Shared mutable access for red–black relaxation, where the colouring makes writes disjoint
/// from each other and from every concurrent read.
struct SharedSlice<T> {
    ptr: *mut T,
    len: usize,
}

unsafe impl<T: Sync> Sync for SharedSlice<T> {}

impl<T: Copy> SharedSlice<T> {
    fn new(v: &mut [T]) -> Self {
        SharedSlice {
            ptr: v.as_mut_ptr(),
            len: v.len(),
        }
    }

    /// # Safety
    /// No concurrent write may touch an element the caller reads.
    unsafe fn as_slice(&self) -> &[T] {
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }

    /// x[first + 2t] = values[t] where diag[first + 2t] > 0, for every t: the write-back of
    /// one colour's updates on a row. Branch-free (a cell with diag ≤ 0 keeps its value, which
    /// is rewritten unchanged), with one bounds check per row instead of one per cell.
    ///
    /// # Safety
    /// The elements written must not be read or written concurrently.
    unsafe fn write_where_active(&self, values: &[T], diag: &[T], first: usize)
    where
        T: Real,
    {
        if values.is_empty() {
            return;
        }
        let last = first + 2 * (values.len() - 1);
        assert!(last < self.len && last < diag.len());
        for (t, &v) in values.iter().enumerate() {
            let c = first + 2 * t;
            // SAFETY: c ≤ last, in bounds of both (asserted).
            unsafe {
                let old = *self.ptr.add(c);
                let active = *diag.get_unchecked(c) > T::ZERO;
                *self.ptr.add(c) = if active { v } else { old };
            }
        }
    }

    /// # Safety
    /// Element `i` must not be read or written concurrently.
    unsafe fn write(&self, i: usize, v: T) {
        assert!(i < self.len);
        unsafe { *self.ptr.add(i) = v }
    }
}

fn coarsen(f: &Level<f64>) -> Option<Level<f64>> {
    let hmin = f.spacing.iter().copied().fold(f64::INFINITY, f64::min);
    let mut factor = [1usize; 3];
    for (a, fac) in factor.iter_mut().enumerate() {
        if f.n[a] >= 2 && f.spacing[a] <= std::f64::consts::SQRT_2 * hmin {
            *fac = 2;
        }
    }
    if factor == [1, 1, 1] {
        return None;
    }
    let n = [0, 1, 2].map(|a| f.n[a].div_ceil(factor[a]));
    let len = n[0] * n[1] * n[2];
    let mut c = [vec![0.0; len], vec![0.0; len], vec![0.0; len]];
    let mut ex = vec![0.0; len];
    let mut ey = vec![0.0; len];
    let [fnx, fny, fnz] = f.n;
    for k in 0..fnz {
        let kc = k / factor[2];
        for j in 0..fny {
            let jc = j / factor[1];
            for i in 0..fnx {
                let ic = i / factor[0];
                let fc = (k * fny + j) * fnx + i;
                let cc = (kc * n[1] + jc) * n[0] + ic;
                // A fine face belongs to a coarse face only where it crosses between two
                // different coarse cells; faces inside one coarse cell vanish.
                if i + 1 < fnx && (i + 1) / factor[0] != ic {
                    c[0][cc] += f.c[0][fc] / factor[0] as f64;
                }
                if j + 1 < fny && (j + 1) / factor[1] != jc {
                    c[1][cc] += f.c[1][fc] / factor[1] as f64;
                }
                if k + 1 < fnz && (k + 1) / factor[2] != kc {
                    c[2][cc] += f.c[2][fc] / factor[2] as f64;
                }
                ex[cc] += f.ex[fc] / factor[0] as f64;
                ey[cc] += f.ey[fc] / factor[1] as f64;
            }
        }
    }
    let mut l = Level {
        n,
        c,
        mask: None,
        ex,
        ey,
        diag: Vec::new(),
        spacing: [0, 1, 2].map(|a| f.spacing[a] * factor[a] as f64),
        factor: [1, 1, 1],
        x: Vec::new(),
        b: Vec::new(),
        r: Vec::new(),
    };
    l.finish();
    Some(l)
}

/// The agglomeration factors (1 or 2, see `coarsen`) as shifts, so the child-to-parent index
/// maps i / factor are shifts instead of integer divisions in the inner loops (same indices).
fn shifts(fac: [usize; 3]) -> [u32; 3] {
    assert!(fac.iter().all(|&f| f == 1 || f == 2), "factors {fac:?}");
    fac.map(|f| f.trailing_zeros())
}

/// Coarse b = sum of the fine residuals of its children.
fn restrict<T: Real>(f: &Level<T>, coarse: &mut Level<T>) {
    let [cnx, cny, _] = coarse.n;
    let [fnx, fny, fnz] = f.n;
    let fac = f.factor;
    let sh = shifts(fac);
    let par = coarse.par();
    for_planes(&mut coarse.b, cnx * cny, par, |kc, plane| {
        plane.iter_mut().for_each(|v| *v = T::ZERO);
        for k in kc * fac[2]..((kc + 1) * fac[2]).min(fnz) {
            for j in 0..fny {
                let crow = &mut plane[(j >> sh[1]) * cnx..][..cnx];
                let rrow = &f.r[(k * fny + j) * fnx..][..fnx];
                // The same additions in the same order (children along x one after the other),
                // written per pair so they vectorize.
                if sh[0] == 1 {
                    for (c, r) in crow.iter_mut().zip(rrow.chunks(2)) {
                        for &r in r {
                            *c += r;
                        }
                    }
                } else {
                    for (c, &r) in crow.iter_mut().zip(rrow) {
                        *c += r;
                    }
                }
            }
        }
    });
}

/// Fine x += coarse x (injection), on active fine cells only.
fn prolong_add<T: Real>(coarse: &Level<T>, f: &mut Level<T>) {
    let [cnx, cny, _] = coarse.n;
    let [fnx, fny, _] = f.n;
    let sh = shifts(f.factor);
    let par = f.par();
    let diag = &f.diag;
    for_planes(&mut f.x, fnx * fny, par, |k, plane| {
        let kc = k >> sh[2];
        for j in 0..fny {
            let crow = &coarse.x[(kc * cny + (j >> sh[1])) * cnx..][..cnx];
            let drow = &diag[(k * fny + j) * fnx..][..fnx];
            let xrow = &mut plane[j * fnx..][..fnx];
            // Branch-free, so it vectorizes: an inactive cell adds +0 to its x, which is +0
            // (it starts at +0 and the sweeps never change it), so +0 + +0 keeps every bit
            // as skipping it did.
            let add = |x: &mut T, d: T, c: T| *x += if d > T::ZERO { c } else { T::ZERO };
            if sh[0] == 1 {
                for ((x, d), c) in xrow.chunks_mut(2).zip(drow.chunks(2)).zip(crow) {
                    for (x, &d) in x.iter_mut().zip(d) {
                        add(x, d, *c);
                    }
                }
            } else {
                for ((x, &d), &c) in xrow.iter_mut().zip(drow).zip(crow) {
                    add(x, d, c);
                }
            }
        }
    });
}

/// Outcome of one pressure solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    /// max |b − A x| at exit.
    pub residual_max: f64,
}

pub struct Poisson {
    /// The finest level in f64 (face mask and diagonal only): the operator CG applies.
    fine: Level<f64>,
    /// The V-cycle's hierarchy in f32, finest first.
    levels: Vec<Level<f32>>,
    r: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    pub max_iterations: usize,
}

impl Poisson {
    /// The pressure operator of `g` and its multigrid hierarchy.
    pub fn new(g: &MacGrid) -> Self {
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let len = g.n_cells();
        let mut c = [vec![0.0; len], vec![0.0; len], vec![0.0; len]];
        let mut ex = vec![0.0; len];
        let mut ey = vec![0.0; len];
        let (ix2, iy2, iz2) = (
            1.0 / (g.dx * g.dx),
            1.0 / (g.dy * g.dy),
            1.0 / (g.dz * g.dz),
        );
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let cell = g.cell(k, j, i);
                    if !g.fluid[cell] {
                        continue;
                    }
                    if g.u_role[g.idx(Comp::U, k, j, i + 1)] == Role::Open {
                        c[0][cell] = ix2;
                    }
                    if g.v_role[g.idx(Comp::V, k, j + 1, i)] == Role::Open {
                        c[1][cell] = iy2;
                    }
                    if g.w_role[g.idx(Comp::W, k + 1, j, i)] == Role::Open {
                        c[2][cell] = iz2;
                    }
                    for ii in [i, i + 1] {
                        if g.u_role[g.idx(Comp::U, k, j, ii)] == Role::Outflow {
                            ex[cell] += 2.0 * ix2;
                        }
                    }
                    for jj in [j, j + 1] {
                        if g.v_role[g.idx(Comp::V, k, jj, i)] == Role::Outflow {
                            ey[cell] += 2.0 * iy2;
                        }
                    }
                }
            }
        }
        let mut fine = Level {
            n: [nx, ny, nz],
            c,
            mask: None,
            ex,
            ey,
            diag: Vec::new(),
            spacing: [g.dx, g.dy, g.dz],
            factor: [1, 1, 1],
            x: Vec::new(),
            b: Vec::new(),
            r: Vec::new(),
        };
        fine.finish();
        let mut levels = vec![fine];
        while levels.last().unwrap().len() > COARSEST_CELLS && levels.len() < 16 {
            let last = levels.last_mut().unwrap();
            match coarsen(last) {
                Some(coarse) => {
                    let fac = [0, 1, 2].map(|a| last.n[a].div_ceil(coarse.n[a]).max(1));
                    last.factor = fac;
                    levels.push(coarse);
                }
                None => break,
            }
        }
        // Replace the finest level's conductance arrays by the compact face mask.
        let fine = &mut levels[0];
        let layer = nx * ny;
        let mut bits = vec![0u8; len];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = g.cell(k, j, i);
                    let open = |v: f64| v != 0.0;
                    let mut b = 0u8;
                    if i + 1 < nx && open(fine.c[0][c]) {
                        b |= XP;
                    }
                    if i > 0 && open(fine.c[0][c - 1]) {
                        b |= XM;
                    }
                    if j + 1 < ny && open(fine.c[1][c]) {
                        b |= YP;
                    }
                    if j > 0 && open(fine.c[1][c - nx]) {
                        b |= YM;
                    }
                    if k + 1 < nz && open(fine.c[2][c]) {
                        b |= ZP;
                    }
                    if k > 0 && open(fine.c[2][c - layer]) {
                        b |= ZM;
                    }
                    bits[c] = b;
                }
            }
        }
        fine.mask = Some(FaceMask {
            bits,
            g: [ix2, iy2, iz2],
        });
        fine.c = [Vec::new(), Vec::new(), Vec::new()];
        let levels32: Vec<Level<f32>> = levels.iter().map(Level::to_f32).collect();
        let mut fine = levels.swap_remove(0);
        // CG never reads the fine level's x, b, r, ex, ey: only its operator.
        fine.x = Vec::new();
        fine.b = Vec::new();
        fine.r = Vec::new();
        fine.ex = Vec::new();
        fine.ey = Vec::new();
        Poisson {
            fine,
            levels: levels32,
            r: vec![0.0; len],
            p: vec![0.0; len],
            q: vec![0.0; len],
            max_iterations: 300,
        }
    }

    pub fn n_levels(&self) -> usize {
        self.levels.len()
    }

    /// Bytes this solver holds, for memory estimates: about 11 f64 per cell on the fine
    /// level plus the coarse levels.
    pub fn bytes_per_cell() -> u64 {
        8 * 16
    }

    /// out = A x.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.fine.apply(x, out);
    }

    fn vcycle(&mut self, l: usize) {
        let (head, tail) = self.levels.split_at_mut(l + 1);
        let level = &mut head[l];
        // x = 0, then the first half sweep (colour 0) from it.
        level.relax_first_from_zero();
        if tail.is_empty() {
            level.relax_colour(1);
            for _ in 1..COARSEST_SWEEPS {
                level.relax_colour(0);
                level.relax_colour(1);
            }
            for _ in 0..COARSEST_SWEEPS {
                level.relax_colour(1);
                level.relax_colour(0);
            }
            return;
        }
        level.relax_colour(1);
        for _ in 1..PRE_SWEEPS {
            level.relax_colour(0);
            level.relax_colour(1);
        }
        level.residual();
        restrict(level, &mut tail[0]);
        self.vcycle(l + 1);
        let (head, tail) = self.levels.split_at_mut(l + 1);
        let level = &mut head[l];
        prolong_add(&tail[0], level);
        for _ in 0..POST_SWEEPS {
            level.relax_colour(1);
            level.relax_colour(0);
        }
    }

    /// z = M⁻¹ r: one f32 V-cycle from zero on the fine level's b (which holds r as f32),
    /// leaving z in the fine level's x. CG reads z from there as f64 (exact) instead of
    /// keeping an f64 copy: a whole-grid pass less per iteration, and a vector less.
    fn precondition(&mut self) {
        self.vcycle(0);
    }

    /// The fine level's b = r as f32 (the V-cycle's right-hand side).
    fn load_residual(&mut self) {
        let fine = &mut self.levels[0];
        fine.b
            .par_chunks_mut(CHUNK)
            .zip(self.r.par_chunks(CHUNK))
            .for_each(|(b, r)| b.iter_mut().zip(r).for_each(|(b, &r)| *b = r as f32));
    }

    /// Solve A x = b from the initial guess in `x` until max |b − A x| ≤ `tol`.
    pub fn solve(&mut self, b: &[f64], x: &mut [f64], tol: f64) -> Result<SolveStats> {
        let mut r = std::mem::take(&mut self.r);
        self.apply(x, &mut r);
        r.par_iter_mut()
            .zip(b.par_iter())
            .for_each(|(r, b)| *r = b - *r);
        self.r = r;
        let mut res = max_abs(&self.r);
        if res <= tol {
            return Ok(SolveStats {
                iterations: 0,
                residual_max: res,
            });
        }
        self.load_residual();
        self.precondition();
        self.p
            .par_chunks_mut(CHUNK)
            .zip(self.levels[0].x.par_chunks(CHUNK))
            .for_each(|(p, z)| p.iter_mut().zip(z).for_each(|(p, &z)| *p = z as f64));
        let mut rz = dot_widened(&self.r, &self.levels[0].x);
        for it in 1..=self.max_iterations {
            let mut q = std::mem::take(&mut self.q);
            self.apply(&self.p, &mut q);
            self.q = q;
            let pq = dot(&self.p, &self.q);
            if !(pq > 0.0 && pq.is_finite()) {
                return Err(Error::Numerical(format!(
                    "pressure solve broke down at iteration {it} (pᵀAp = {pq:e})"
                )));
            }
            let alpha = rz / pq;
            x.par_iter_mut()
                .zip(self.p.par_iter())
                .for_each(|(x, p)| *x += alpha * p);
            // r −= α q, max |r| and the V-cycle's b = r as f32 in one pass (max is exact, so
            // chunking does not matter; b is not read if this was the last iteration).
            res = self
                .r
                .par_chunks_mut(CHUNK)
                .zip(self.q.par_chunks(CHUNK))
                .zip(self.levels[0].b.par_chunks_mut(CHUNK))
                .map(|((r, q), b32)| {
                    let mut m = 0.0f64;
                    for ((r, q), b32) in r.iter_mut().zip(q).zip(b32) {
                        *r -= alpha * q;
                        m = m.max(r.abs());
                        *b32 = *r as f32;
                    }
                    m
                })
                .reduce(|| 0.0, f64::max);
            if res <= tol {
                return Ok(SolveStats {
                    iterations: it,
                    residual_max: res,
                });
            }
            self.precondition();
            let z = &self.levels[0].x;
            let rz_new = dot_widened(&self.r, z);
            let beta = rz_new / rz;
            rz = rz_new;
            self.p
                .par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(p, &z)| *p = z as f64 + beta * *p);
        }
        Err(Error::Numerical(format!(
            "pressure solve did not reach max residual {tol:e} in {} iterations (at {res:e})",
            self.max_iterations
        )))
    }
}

/// [`dot`] of `a` with `b` widened to f64: the same products, summed in the same chunks and
/// order, as `dot(a, &b as f64)`.
fn dot_widened(a: &[f64], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, &y)| x * y as f64).sum::<f64>())
        .collect::<Vec<f64>>()
        .iter()
        .sum()
}

/// Deterministic parallel dot product: fixed chunks, summed in chunk order.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>())
        .collect::<Vec<f64>>()
        .iter()
        .sum()
}

pub fn max_abs(a: &[f64]) -> f64 {
    a.par_chunks(CHUNK)
        .map(|c| c.iter().fold(0.0f64, |m, v| m.max(v.abs())))
        .reduce(|| 0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cfd::boundary::SideKind;
    use rand::{Rng, SeedableRng};

    fn city_grid() -> MacGrid {
        let (nx, ny, nz) = (20, 16, 24);
        let mut solid = vec![0u8; nx * ny * nz];
        // Two blocks, one with a courtyard open to the sky.
        for k in 0..10 {
            for j in 4..12 {
                for i in 5..13 {
                    let court = (7..11).contains(&i) && (6..10).contains(&j);
                    if !court {
                        solid[(k * ny + j) * nx + i] = 1;
                    }
                }
            }
            for j in 2..5 {
                for i in 15..18 {
                    solid[(k * ny + j) * nx + i] = 1;
                }
            }
        }
        use SideKind::*;
        MacGrid::new(
            nx,
            ny,
            nz,
            4.0,
            4.0,
            1.5,
            &solid,
            [Inflow, Outflow, Inflow, Outflow],
        )
    }

    #[test]
    fn multigrid_builds_several_levels() {
        let p = Poisson::new(&city_grid());
        assert!(p.n_levels() >= 3, "{} levels", p.n_levels());
        // First step only halves the 1.5 m axis.
        assert_eq!(p.levels[0].factor, [1, 1, 2]);
    }

    #[test]
    fn write_back_writes_exactly_the_active_cells_of_one_colour() {
        // Rows of every length up to 40 cells of the colour, starting at both parities,
        // with inactive cells (diag 0 and −1) and a NaN diag.
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32) / (1u64 << 31) as f32 - 0.5
        };
        for count in 0..=40usize {
            for first in [1usize, 2] {
                let len = first + 2 * count + 3;
                let diag: Vec<f32> = (0..len)
                    .map(|c| match c % 7 {
                        0 => 0.0,
                        3 => -1.0,
                        5 if c % 3 == 0 => f32::NAN,
                        _ => 1.0 + next().abs(),
                    })
                    .collect();
                let x0: Vec<f32> = (0..len).map(|_| next()).collect();
                let values: Vec<f32> = (0..count).map(|_| next()).collect();
                let mut expect = x0.clone();
                for (t, &v) in values.iter().enumerate() {
                    if diag[first + 2 * t] > 0.0 {
                        expect[first + 2 * t] = v;
                    }
                }
                let mut got = x0.clone();
                let shared = SharedSlice::new(&mut got);
                // SAFETY: single-threaded; bounds asserted inside.
                unsafe { shared.write_where_active(&values, &diag, first) };
                let bits = |v: &[f32]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&expect), "count {count}, first {first}");
            }
        }
    }

    /// The row kernels (branch-free neighbour sums on interior rows) against the plain
    /// formulation: A x, the residual and red–black sweeps on random x, including signed
    /// zeros, must give the same bits as the per-cell code with its skipped closed faces.
    /// Checked on the f64 fine operator CG applies and on the f32 V-cycle levels 0 (face mask)
    /// and 1 (conductance arrays).
    #[test]
    fn row_kernels_are_bit_identical_to_the_plain_operator() {
        let g = city_grid();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for trial in 0..4 {
            let mut p = Poisson::new(&g);
            let len = p.fine.len();
            p.fine.x = vec![0.0; len];
            p.fine.b = vec![0.0; len];
            p.fine.r = vec![0.0; len];
            check_kernels(p.fine, "f64 fine", trial, &mut rng);
            for lvl in [0, 1] {
                let level = Poisson::new(&g).levels.swap_remove(lvl);
                check_kernels(level, &format!("f32 level {lvl}"), trial, &mut rng);
            }
        }
    }

    #[allow(clippy::needless_range_loop)]
    fn check_kernels<T: Real>(
        mut level: Level<T>,
        name: &str,
        trial: usize,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) {
        let len = level.len();
        let [nx, ny, nz] = level.n;
        assert!(nx >= 3 && ny >= 3 && nz >= 3, "{:?}", level.n);
        let plain_ax = |level: &Level<T>, x: &[T], c: usize| {
            let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
            if level.diag[c] > T::ZERO {
                level.diag[c] * x[c] - level.neighbour_sum(x, k, j, i)
            } else {
                T::ZERO
            }
        };
        let x: Vec<T> = (0..len)
            .map(|_| match rng.r#gen_range(0..5) {
                0 => T::from_f64(0.0),
                1 => T::from_f64(-0.0),
                _ => T::from_f64(rng.r#gen::<f64>() * 2.0 - 1.0),
            })
            .collect();
        let mut ax = vec![T::ZERO; len];
        level.apply(&x, &mut ax);
        for c in 0..len {
            let want = plain_ax(&level, &x, c);
            assert_eq!(ax[c].bits(), want.bits(), "{name}: A x at {c}");
        }
        level.x = x.clone();
        level.b = (0..len)
            .map(|_| T::from_f64(rng.r#gen::<f64>() - 0.5))
            .collect();
        level.residual();
        for c in 0..len {
            let want = level.b[c] - plain_ax(&level, &x, c);
            assert_eq!(level.r[c].bits(), want.bits(), "{name}: residual at {c}");
        }
        // One red–black sweep pair against a plain sequential Gauss–Seidel of each colour.
        let mut want = x.clone();
        for colour in [trial % 2, 1 - trial % 2] {
            level.relax_colour(colour);
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let c = (k * ny + j) * nx + i;
                        if (i + j + k) % 2 == colour && level.diag[c] > T::ZERO {
                            let s = level.neighbour_sum(&want, k, j, i);
                            want[c] = (level.b[c] + s) / level.diag[c];
                        }
                    }
                }
            }
            for c in 0..len {
                let (got, w) = (level.x[c].bits(), want[c].bits());
                assert_eq!(got, w, "{name}: sweep at {c}");
            }
        }
    }

    #[test]
    fn recovers_a_manufactured_solution() {
        let g = city_grid();
        let mut poisson = Poisson::new(&g);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let exact: Vec<f64> = g
            .fluid
            .iter()
            .enumerate()
            .map(|(n, &f)| {
                if f {
                    let (i, k) = (n % g.nx, n / (g.nx * g.ny));
                    (i as f64 * 0.3).sin() * (k as f64 * 0.2).cos() + 0.1 * rng.r#gen::<f64>()
                } else {
                    0.0
                }
            })
            .collect();
        let mut b = vec![0.0; exact.len()];
        poisson.apply(&exact, &mut b);
        let scale = max_abs(&b);
        let mut x = vec![0.0; exact.len()];
        let stats = poisson.solve(&b, &mut x, 1e-10 * scale).unwrap();
        let err = exact
            .iter()
            .zip(&x)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-6, "max error {err}, {stats:?}");
        assert!(stats.iterations < 60, "{stats:?}");
        // Solid cells stay untouched.
        for (n, &f) in g.fluid.iter().enumerate() {
            if !f {
                assert_eq!(x[n], 0.0);
            }
        }
    }
}
