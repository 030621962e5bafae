//! The per-face work of the advection (back-trace, clamped cubic read) for several faces of a
//! row at once, in the lanes of SIMD registers: eight with AVX-512 ([`Avx512`]), four with
//! AVX2 ([`Avx2`]).
//!
//! Scalar, one face is a long chain of dependent loads and arithmetic: ~110 reads (two
//! trilinear velocities of three components, then a 4 × 4 × 4 cubic) and ~400 flops. Here
//! every lane does exactly the scalar operations in the same order (IEEE add, sub, mul, div,
//! no fused multiply–add; the same clamp, truncation and tie rules; see each helper), with the
//! reads as gathers (or, for runs of consecutive samples, loads and transposes), so the result
//! is bit-identical to [`super::advect_plane`] whichever backend runs. Lanes whose midpoint or
//! departure point lies beyond an inflow side (the air carries the inflow profile in) are
//! redone by the scalar code.
//!
//! The kernel is written once, generic over [`Lanes`]; every function here is
//! `#[inline(always)]`, so it is compiled with the target features of the backend's entry
//! point in `super` (`advect_plane_avx512`, `advect_plane_avx2`).

// Every function here is an intrinsics kernel whose body is all unsafe calls; the safety
// contract is the enclosing function's (the CPU features and in-bounds indices).
#![allow(unsafe_op_in_unsafe_fn)]

mod avx2;
mod avx512;

pub use avx2::Avx2;
pub use avx512::Avx512;

use super::Sampler;
use crate::cfd::mac::Comp;

/// The vector operations the kernel needs, on `N` f64 lanes (`F`), `N` integer lanes (`I`)
/// and comparison results (`M`).
///
/// # Safety
/// Every method may only run on a CPU with the backend's features, inlined into a function
/// compiled with them.
pub trait Lanes {
    const N: usize;
    type F: Copy;
    type I: Copy;
    type M: Copy;
    unsafe fn splat(x: f64) -> Self::F;
    /// The first `N` values of `a`.
    unsafe fn load(a: &[f64; 8]) -> Self::F;
    /// Into the first `N` values of `a`.
    unsafe fn store(v: Self::F, a: &mut [f64; 8]);
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F;
    /// MINPD(a, b): a where a < b, else b (so a tie or a NaN gives b).
    unsafe fn min(a: Self::F, b: Self::F) -> Self::F;
    /// MAXPD(a, b): a where a > b, else b.
    unsafe fn max(a: Self::F, b: Self::F) -> Self::F;
    /// a < b, ordered (false for NaN).
    unsafe fn lt(a: Self::F, b: Self::F) -> Self::M;
    /// a > b, ordered.
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M;
    /// b where `m`, else a.
    unsafe fn select(m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// Bit l set where lane l of `m` is set.
    unsafe fn bits(m: Self::M) -> u32;
    unsafe fn isplat(x: usize) -> Self::I;
    unsafe fn iadd(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn isub(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imul(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imin(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imax(a: Self::I, b: Self::I) -> Self::I;
    /// Truncation toward zero (the value of a NaN or out-of-range lane is the backend's
    /// "integer indefinite", negative on both backends).
    unsafe fn trunc(f: Self::F) -> Self::I;
    unsafe fn to_float(i: Self::I) -> Self::F;
    /// data[idx] per lane.
    ///
    /// # Safety
    /// Every lane of `idx` must be < data.len().
    unsafe fn gather(data: &[f64], idx: Self::I) -> Self::F;
    /// [data[idx], data[idx + 1]] per lane: the two x-neighbours of a trilinear read. The
    /// default is two [`Lanes::gather`]s; a backend may load each lane's pair at once.
    ///
    /// # Safety
    /// Every lane of `idx` + 1 must be < data.len().
    #[inline(always)]
    unsafe fn gather_pair(data: &[f64], idx: Self::I) -> [Self::F; 2] {
        [
            Self::gather(data, idx),
            Self::gather(data, Self::iadd(idx, Self::isplat(1))),
        ]
    }
    /// [data[idx + c] for c in 0..4] per lane: an unclamped x-row of the cubic stencil.
    ///
    /// # Safety
    /// Every lane of `idx` + 3 must be < data.len().
    #[inline(always)]
    unsafe fn gather_quad(data: &[f64], idx: Self::I) -> [Self::F; 4] {
        let [a, b] = Self::gather_pair(data, idx);
        let [c, d] = Self::gather_pair(data, Self::iadd(idx, Self::isplat(2)));
        [a, b, c, d]
    }
    /// Whether every lane of `i` lies in lo..=hi, when the backend reads runs of the cubic
    /// stencil with [`Lanes::gather_quad`]; false (every row through [`Lanes::gather`]) by
    /// default.
    #[inline(always)]
    unsafe fn all_within(_i: Self::I, _lo: usize, _hi: usize) -> bool {
        false
    }
}

/// Whether the lane kernel handles this grid: every axis of every component has at least 2
/// samples, so a bracket always has a next sample (the scalar `bracket`'s n = 1 case and
/// `linear_3d`'s clamped neighbour never arise), and every flat index fits the 32-bit lanes
/// of the AVX2 backend.
pub fn supports(s: &Sampler) -> bool {
    let g = s.grid;
    g.nx >= 2
        && g.ny >= 2
        && g.nz >= 2
        && Comp::ALL.into_iter().all(|c| {
            let [ni, nj, nk] = g.dims(c);
            ni * nj * nk < i32::MAX as usize
        })
}

/// Advect the faces `faces` (indices along row `j` of plane `k` of component `c`) into `row`.
///
/// # Safety
/// The CPU must have `V`'s features and this function must be inlined into one compiled with
/// them; the sampler must use the clamped cubic and [`supports`] it; every face index must be
/// < the row length.
#[inline(always)]
pub unsafe fn advect_faces<V: Lanes>(
    s: &Sampler,
    c: Comp,
    j: usize,
    k: usize,
    dt: f64,
    faces: &[usize],
    row: &mut [f64],
) {
    let g = s.grid;
    let h = g.spacing();
    let o = c.offset();
    let data = s.vel.comp(c);
    let dims = g.dims(c);
    for chunk in faces.chunks(V::N) {
        let n = chunk.len();
        // Lanes past the end repeat the chunk's last face; their results are dropped.
        let mut fi = [0.0f64; 8];
        for (l, v) in fi.iter_mut().take(V::N).enumerate() {
            *v = chunk[l.min(n - 1)] as f64;
        }
        let p = [
            V::mul(V::add(V::load(&fi), V::splat(o[0])), V::splat(h[0])),
            V::splat((j as f64 + o[1]) * h[1]),
            V::splat((k as f64 + o[2]) * h[2]),
        ];
        let mut redo = beyond_inflow::<V>(s, &p);
        let v1 = velocity::<V>(s, &p);
        let half_dt = V::splat(0.5 * dt);
        let mut mid = p;
        for a in 0..3 {
            mid[a] = V::sub(p[a], V::mul(half_dt, v1[a]));
        }
        redo |= beyond_inflow::<V>(s, &mid);
        let v2 = velocity::<V>(s, &mid);
        let dtv = V::splat(dt);
        let mut back = p;
        for a in 0..3 {
            back[a] = V::sub(p[a], V::mul(dtv, v2[a]));
        }
        redo |= beyond_inflow::<V>(s, &back);
        // `Sampler::index_of`: p / h − offset.
        let mut f = back;
        for a in 0..3 {
            f[a] = V::sub(V::div(back[a], V::splat(h[a])), V::splat(o[a]));
        }
        let value = clamped_cubic::<V>(data, dims, &f);
        let mut out = [0.0f64; 8];
        V::store(value, &mut out);
        for (l, &i) in chunk.iter().enumerate() {
            row[i] = if redo & (1 << l) != 0 {
                super::advect_face(s, c, [i, j, k], dt)
            } else {
                out[l]
            };
        }
    }
}

/// Mask of the lanes whose point lies beyond an inflow side (`Sampler::is_beyond_inflow`).
#[inline(always)]
unsafe fn beyond_inflow<V: Lanes>(s: &Sampler, p: &[V::F; 3]) -> u32 {
    use crate::cfd::boundary::SideKind;
    use crate::cfd::mac::{EAST, NORTH, SOUTH, WEST};
    let g = s.grid;
    let lx = V::splat(g.nx as f64 * g.dx);
    let ly = V::splat(g.ny as f64 * g.dy);
    let zero = V::splat(0.0);
    let enters = |side: usize| g.sides[side] == SideKind::Inflow;
    let mut m = 0u32;
    if enters(WEST) {
        m |= V::bits(V::lt(p[0], zero));
    }
    if enters(EAST) {
        m |= V::bits(V::gt(p[0], lx));
    }
    if enters(SOUTH) {
        m |= V::bits(V::lt(p[1], zero));
    }
    if enters(NORTH) {
        m |= V::bits(V::gt(p[1], ly));
    }
    m
}

/// Trilinear velocity at `p` (`Sampler::velocity` without its inflow branch: lanes beyond an
/// inflow side are redone by the caller).
#[inline(always)]
unsafe fn velocity<V: Lanes>(s: &Sampler, p: &[V::F; 3]) -> [V::F; 3] {
    let g = s.grid;
    let h = g.spacing();
    let mut q = *p;
    for a in 0..3 {
        q[a] = V::div(p[a], V::splat(h[a]));
    }
    // Closures and `map` would be compiled without the caller's target features (and the
    // intrinsics then called out of line), hence the plain loops throughout this module.
    let mut v = q;
    for (n, c) in Comp::ALL.into_iter().enumerate() {
        let o = c.offset();
        let mut f = q;
        for a in 0..3 {
            f[a] = V::sub(q[a], V::splat(o[a]));
        }
        v[n] = linear::<V>(s.vel.comp(c), g.dims(c), &f);
    }
    v
}

/// `interp::bracket` for n ≥ 2 on every lane: the clamp (`f64::clamp`: below the lower bound
/// take it, then above the upper bound take it), the truncation and the cap at n − 2. A NaN
/// lane (never met in a finite flow) gets base 0 like the scalar `as usize`, so no index can
/// leave the data.
#[inline(always)]
unsafe fn bracket<V: Lanes>(f: V::F, n: usize) -> (V::I, V::F) {
    let zero = V::splat(0.0);
    let top = V::splat((n - 1) as f64);
    let f = V::select(V::lt(f, zero), f, zero);
    let f = V::select(V::gt(f, top), f, top);
    let base = V::imax(V::imin(V::trunc(f), V::isplat(n - 2)), V::isplat(0));
    (base, V::sub(f, V::to_float(base)))
}

/// Flat index (k·nj + j)·ni + i.
#[inline(always)]
unsafe fn flat<V: Lanes>(dims: [usize; 3], i: V::I, j: V::I, k: V::I) -> V::I {
    let ni = V::isplat(dims[0]);
    let nj = V::isplat(dims[1]);
    V::iadd(V::imul(V::iadd(V::imul(k, nj), j), ni), i)
}

/// a + (b − a)·t, as `linear_3d`'s lerp.
#[inline(always)]
unsafe fn lerp<V: Lanes>(a: V::F, b: V::F, t: V::F) -> V::F {
    V::add(a, V::mul(V::sub(b, a), t))
}

/// `interp::linear_3d` on every lane (dims ≥ 2 on every axis, so the neighbour offsets are
/// 1, ni and ni·nj).
#[inline(always)]
unsafe fn linear<V: Lanes>(data: &[f64], dims: [usize; 3], f: &[V::F; 3]) -> V::F {
    assert_eq!(data.len(), dims[0] * dims[1] * dims[2]);
    let (bi, ti) = bracket::<V>(f[0], dims[0]);
    let (bj, tj) = bracket::<V>(f[1], dims[1]);
    let (bk, tk) = bracket::<V>(f[2], dims[2]);
    // Every index below is ≤ the last sample: each base is in 0..=n − 2 on its axis.
    let base = flat::<V>(dims, bi, bj, bk);
    let dj = V::isplat(dims[0]);
    let dk = V::isplat(dims[0] * dims[1]);
    let mut planes = [ti; 2];
    for (n, o) in [base, V::iadd(base, dk)].into_iter().enumerate() {
        let [a, b] = V::gather_pair(data, o);
        let [c, d] = V::gather_pair(data, V::iadd(o, dj));
        planes[n] = lerp::<V>(lerp::<V>(a, b, ti), lerp::<V>(c, d, ti), tj);
    }
    lerp::<V>(planes[0], planes[1], tk)
}

/// `interp::hermite` on every lane.
#[inline(always)]
unsafe fn hermite<V: Lanes>(t: V::F) -> [V::F; 4] {
    let (two, three) = (V::splat(2.0), V::splat(3.0));
    let t2 = V::mul(t, t);
    let t3 = V::mul(t2, t);
    [
        V::add(V::sub(V::mul(two, t3), V::mul(three, t2)), V::splat(1.0)),
        V::add(V::sub(t3, V::mul(two, t2)), t),
        V::add(V::mul(V::splat(-2.0), t3), V::mul(three, t2)),
        V::sub(t3, t2),
    ]
}

/// The Catmull–Rom cubic of `clamped_cubic_3d`:
/// h₀v₁ + (h₁·0.5)(v₂ − v₀) + h₂v₂ + (h₃·0.5)(v₃ − v₁), summed left to right.
#[inline(always)]
unsafe fn catmull_rom<V: Lanes>(v: &[V::F; 4], h: &[V::F; 4]) -> V::F {
    let half = V::splat(0.5);
    let a = V::mul(h[0], v[1]);
    let b = V::mul(V::mul(h[1], half), V::sub(v[2], v[0]));
    let c = V::mul(h[2], v[2]);
    let d = V::mul(V::mul(h[3], half), V::sub(v[3], v[1]));
    V::add(V::add(V::add(a, b), c), d)
}

/// `interp::stencil` on every lane: base − 1 (not below 0), base, base + 1 and base + 2 (not
/// above n − 1).
#[inline(always)]
unsafe fn stencil<V: Lanes>(base: V::I, n: usize) -> [V::I; 4] {
    let last = V::isplat(n - 1);
    let one = V::isplat(1);
    [
        V::imax(V::isub(base, one), V::isplat(0)),
        base,
        V::imin(V::iadd(base, one), last),
        V::imin(V::iadd(base, V::isplat(2)), last),
    ]
}

/// `interp::clamped_cubic_3d` on every lane. The cell range uses `f64::min`/`f64::max` as
/// compiled for x86 (`lo.min(v)` is MINPD(v, lo): v if v < lo, else lo, so ties keep lo).
#[inline(always)]
unsafe fn clamped_cubic<V: Lanes>(data: &[f64], dims: [usize; 3], f: &[V::F; 3]) -> V::F {
    let [ni, nj, nk] = dims;
    assert_eq!(data.len(), ni * nj * nk);
    let (bi, ti) = bracket::<V>(f[0], ni);
    let (bj, tj) = bracket::<V>(f[1], nj);
    let (bk, tk) = bracket::<V>(f[2], nk);
    let (hi, hj, hk) = (hermite::<V>(ti), hermite::<V>(tj), hermite::<V>(tk));
    let si = stencil::<V>(bi, ni);
    let row = V::isplat(ni);
    let plane = V::isplat(ni * nj);
    let mut sj = stencil::<V>(bj, nj);
    let mut sk = stencil::<V>(bk, nk);
    for a in 0..4 {
        sj[a] = V::imul(sj[a], row);
        sk[a] = V::imul(sk[a], plane);
    }
    // Every stencil index is within its axis, so every gathered index is < data.len(). Where
    // no lane's x-stencil is clamped (base − 1 ≥ 0, base + 2 ≤ ni − 1), each lane's four
    // x-samples are consecutive: the same values as the four gathers, read as runs.
    let runs = ni >= 4 && V::all_within(bi, 1, ni - 3);
    let run_start = V::isub(bi, V::isplat(1));
    let mut lo = V::splat(f64::INFINITY);
    let mut hi_v = V::splat(f64::NEG_INFINITY);
    let mut planes = [lo; 4];
    for (a, &k) in sk.iter().enumerate() {
        let mut rows = [lo; 4];
        for (b, &j) in sj.iter().enumerate() {
            let r = V::iadd(k, j);
            let mut v = [lo; 4];
            if runs {
                v = V::gather_quad(data, V::iadd(r, run_start));
            } else {
                for c in 0..4 {
                    v[c] = V::gather(data, V::iadd(r, si[c]));
                }
            }
            if (1..=2).contains(&a) && (1..=2).contains(&b) {
                for &c in &v[1..=2] {
                    lo = V::min(c, lo);
                    hi_v = V::max(c, hi_v);
                }
            }
            rows[b] = catmull_rom::<V>(&v, &hi);
        }
        planes[a] = catmull_rom::<V>(&rows, &hj);
    }
    let r = catmull_rom::<V>(&planes, &hk);
    // f64::clamp: below lo take lo, then above hi take hi.
    let r = V::select(V::lt(r, lo), r, lo);
    V::select(V::gt(r, hi_v), r, hi_v)
}
