//! The per-face work of the advection (back-trace, clamped cubic read) for eight faces of a
//! row at once, in the lanes of AVX-512 registers.
//!
//! Scalar, one face is a long chain of dependent loads and arithmetic: ~110 reads (two
//! trilinear velocities of three components, then a 4 × 4 × 4 cubic) and ~400 flops, about
//! 130 ns. Here every lane does exactly the scalar operations in the same order (IEEE add,
//! sub, mul, div, no fused multiply–add; the same clamp, truncation and tie rules; see each
//! helper), with the reads as gathers, so the result is bit-identical to
//! [`super::advect_plane`]. Lanes whose midpoint or departure point lies beyond an inflow side
//! (the air carries the inflow profile in) are redone by the scalar code.

// Every function here is an intrinsics kernel whose body is all unsafe calls; the safety
// contract is the enclosing function's (the CPU features and in-bounds indices).
#![allow(unsafe_op_in_unsafe_fn)]

use super::Sampler;
use crate::cfd::mac::Comp;
use std::arch::x86_64::*;

/// Lanes per register (f64 in AVX-512).
const LANES: usize = 8;

/// Whether the lane kernel handles this grid: every axis of every component has at least 2
/// samples, so a bracket always has a next sample (the scalar `bracket`'s n = 1 case and
/// `linear_3d`'s clamped neighbour never arise).
pub fn supports(s: &Sampler) -> bool {
    let g = s.grid;
    g.nx >= 2 && g.ny >= 2 && g.nz >= 2
}

/// Advect the faces `faces` (indices along row `j` of plane `k` of component `c`) into `row`.
///
/// # Safety
/// The CPU must have avx2, avx512f, avx512dq and avx512vl (`super::simd_available`), the
/// sampler must use the clamped cubic and [`supports`] it, and every face index must be < the
/// row length.
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
pub unsafe fn advect_faces(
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
    for chunk in faces.chunks(LANES) {
        let n = chunk.len();
        // Lanes past the end repeat the chunk's last face; their results are dropped.
        let mut fi = [0.0f64; LANES];
        for (l, v) in fi.iter_mut().enumerate() {
            *v = chunk[l.min(n - 1)] as f64;
        }
        let p = [
            _mm512_mul_pd(
                _mm512_add_pd(_mm512_loadu_pd(fi.as_ptr()), _mm512_set1_pd(o[0])),
                _mm512_set1_pd(h[0]),
            ),
            _mm512_set1_pd((j as f64 + o[1]) * h[1]),
            _mm512_set1_pd((k as f64 + o[2]) * h[2]),
        ];
        let mut redo = beyond_inflow(s, &p);
        let v1 = velocity(s, &p);
        let half_dt = _mm512_set1_pd(0.5 * dt);
        let mut mid = p;
        for a in 0..3 {
            mid[a] = _mm512_sub_pd(p[a], _mm512_mul_pd(half_dt, v1[a]));
        }
        redo |= beyond_inflow(s, &mid);
        let v2 = velocity(s, &mid);
        let dtv = _mm512_set1_pd(dt);
        let mut back = p;
        for a in 0..3 {
            back[a] = _mm512_sub_pd(p[a], _mm512_mul_pd(dtv, v2[a]));
        }
        redo |= beyond_inflow(s, &back);
        // `Sampler::index_of`: p / h − offset.
        let mut f = back;
        for a in 0..3 {
            f[a] = _mm512_sub_pd(
                _mm512_div_pd(back[a], _mm512_set1_pd(h[a])),
                _mm512_set1_pd(o[a]),
            );
        }
        let value = clamped_cubic(data, dims, &f);
        let mut out = [0.0f64; LANES];
        _mm512_storeu_pd(out.as_mut_ptr(), value);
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
unsafe fn beyond_inflow(s: &Sampler, p: &[__m512d; 3]) -> u8 {
    use crate::cfd::boundary::SideKind;
    use crate::cfd::mac::{EAST, NORTH, SOUTH, WEST};
    let g = s.grid;
    let lx = _mm512_set1_pd(g.nx as f64 * g.dx);
    let ly = _mm512_set1_pd(g.ny as f64 * g.dy);
    let zero = _mm512_setzero_pd();
    let enters = |side: usize| g.sides[side] == SideKind::Inflow;
    let mut m = 0u8;
    if enters(WEST) {
        m |= _mm512_cmp_pd_mask::<_CMP_LT_OQ>(p[0], zero);
    }
    if enters(EAST) {
        m |= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(p[0], lx);
    }
    if enters(SOUTH) {
        m |= _mm512_cmp_pd_mask::<_CMP_LT_OQ>(p[1], zero);
    }
    if enters(NORTH) {
        m |= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(p[1], ly);
    }
    m
}

/// Trilinear velocity at `p` (`Sampler::velocity` without its inflow branch: lanes beyond an
/// inflow side are redone by the caller).
#[inline(always)]
unsafe fn velocity(s: &Sampler, p: &[__m512d; 3]) -> [__m512d; 3] {
    let g = s.grid;
    let h = g.spacing();
    let mut q = *p;
    for a in 0..3 {
        q[a] = _mm512_div_pd(p[a], _mm512_set1_pd(h[a]));
    }
    // Closures and `map` would be compiled without the caller's target features (and the
    // intrinsics then called out of line), hence the plain loops throughout this module.
    let mut v = q;
    for (n, c) in Comp::ALL.into_iter().enumerate() {
        let o = c.offset();
        let mut f = q;
        for a in 0..3 {
            f[a] = _mm512_sub_pd(q[a], _mm512_set1_pd(o[a]));
        }
        v[n] = linear(s.vel.comp(c), g.dims(c), &f);
    }
    v
}

/// `interp::bracket` for n ≥ 2 on every lane: the clamp (`f64::clamp`: below the lower bound
/// take it, then above the upper bound take it), the truncation and the cap at n − 2.
#[inline(always)]
unsafe fn bracket(f: __m512d, n: usize) -> (__m512i, __m512d) {
    let zero = _mm512_setzero_pd();
    let top = _mm512_set1_pd((n - 1) as f64);
    let f = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(f, zero), f, zero);
    let f = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(f, top), f, top);
    let base = _mm512_min_epu64(_mm512_cvttpd_epu64(f), _mm512_set1_epi64((n - 2) as i64));
    (base, _mm512_sub_pd(f, _mm512_cvtepu64_pd(base)))
}

/// Flat index (k·nj + j)·ni + i.
#[inline(always)]
unsafe fn flat(dims: [usize; 3], i: __m512i, j: __m512i, k: __m512i) -> __m512i {
    let ni = _mm512_set1_epi64(dims[0] as i64);
    let nj = _mm512_set1_epi64(dims[1] as i64);
    _mm512_add_epi64(
        _mm512_mullo_epi64(_mm512_add_epi64(_mm512_mullo_epi64(k, nj), j), ni),
        i,
    )
}

#[inline(always)]
unsafe fn gather(data: &[f64], idx: __m512i) -> __m512d {
    _mm512_i64gather_pd::<8>(idx, data.as_ptr())
}

/// a + (b − a)·t, as `linear_3d`'s lerp.
#[inline(always)]
unsafe fn lerp(a: __m512d, b: __m512d, t: __m512d) -> __m512d {
    _mm512_add_pd(a, _mm512_mul_pd(_mm512_sub_pd(b, a), t))
}

/// `interp::linear_3d` on every lane (dims ≥ 2 on every axis, so the neighbour offsets are
/// 1, ni and ni·nj).
#[inline(always)]
unsafe fn linear(data: &[f64], dims: [usize; 3], f: &[__m512d; 3]) -> __m512d {
    assert_eq!(data.len(), dims[0] * dims[1] * dims[2]);
    let (bi, ti) = bracket(f[0], dims[0]);
    let (bj, tj) = bracket(f[1], dims[1]);
    let (bk, tk) = bracket(f[2], dims[2]);
    // Every index below is ≤ the last sample: each base is ≤ n − 2 on its axis.
    let base = flat(dims, bi, bj, bk);
    let one = _mm512_set1_epi64(1);
    let dj = _mm512_set1_epi64(dims[0] as i64);
    let dk = _mm512_set1_epi64((dims[0] * dims[1]) as i64);
    let mut planes = [ti; 2];
    for (n, o) in [base, _mm512_add_epi64(base, dk)].into_iter().enumerate() {
        let oj = _mm512_add_epi64(o, dj);
        planes[n] = lerp(
            lerp(gather(data, o), gather(data, _mm512_add_epi64(o, one)), ti),
            lerp(
                gather(data, oj),
                gather(data, _mm512_add_epi64(oj, one)),
                ti,
            ),
            tj,
        );
    }
    lerp(planes[0], planes[1], tk)
}

/// `interp::hermite` on every lane.
#[inline(always)]
unsafe fn hermite(t: __m512d) -> [__m512d; 4] {
    let (two, three) = (_mm512_set1_pd(2.0), _mm512_set1_pd(3.0));
    let t2 = _mm512_mul_pd(t, t);
    let t3 = _mm512_mul_pd(t2, t);
    [
        _mm512_add_pd(
            _mm512_sub_pd(_mm512_mul_pd(two, t3), _mm512_mul_pd(three, t2)),
            _mm512_set1_pd(1.0),
        ),
        _mm512_add_pd(_mm512_sub_pd(t3, _mm512_mul_pd(two, t2)), t),
        _mm512_add_pd(
            _mm512_mul_pd(_mm512_set1_pd(-2.0), t3),
            _mm512_mul_pd(three, t2),
        ),
        _mm512_sub_pd(t3, t2),
    ]
}

/// The Catmull–Rom cubic of `clamped_cubic_3d`:
/// h₀v₁ + (h₁·0.5)(v₂ − v₀) + h₂v₂ + (h₃·0.5)(v₃ − v₁), summed left to right.
#[inline(always)]
unsafe fn catmull_rom(v: &[__m512d; 4], h: &[__m512d; 4]) -> __m512d {
    let half = _mm512_set1_pd(0.5);
    let a = _mm512_mul_pd(h[0], v[1]);
    let b = _mm512_mul_pd(_mm512_mul_pd(h[1], half), _mm512_sub_pd(v[2], v[0]));
    let c = _mm512_mul_pd(h[2], v[2]);
    let d = _mm512_mul_pd(_mm512_mul_pd(h[3], half), _mm512_sub_pd(v[3], v[1]));
    _mm512_add_pd(_mm512_add_pd(_mm512_add_pd(a, b), c), d)
}

/// `interp::stencil` on every lane: base − 1 (not below 0), base, base + 1 and base + 2 (not
/// above n − 1).
#[inline(always)]
unsafe fn stencil(base: __m512i, n: usize) -> [__m512i; 4] {
    let last = _mm512_set1_epi64((n - 1) as i64);
    [
        _mm512_max_epi64(
            _mm512_sub_epi64(base, _mm512_set1_epi64(1)),
            _mm512_setzero_si512(),
        ),
        base,
        _mm512_min_epi64(_mm512_add_epi64(base, _mm512_set1_epi64(1)), last),
        _mm512_min_epi64(_mm512_add_epi64(base, _mm512_set1_epi64(2)), last),
    ]
}

/// `interp::clamped_cubic_3d` on every lane. The cell range uses `f64::min`/`f64::max` as
/// compiled for x86 (`lo.min(v)` is MINPD(v, lo): v if v < lo, else lo, so ties keep lo).
#[inline(always)]
unsafe fn clamped_cubic(data: &[f64], dims: [usize; 3], f: &[__m512d; 3]) -> __m512d {
    let [ni, nj, nk] = dims;
    assert_eq!(data.len(), ni * nj * nk);
    let (bi, ti) = bracket(f[0], ni);
    let (bj, tj) = bracket(f[1], nj);
    let (bk, tk) = bracket(f[2], nk);
    let (hi, hj, hk) = (hermite(ti), hermite(tj), hermite(tk));
    let si = stencil(bi, ni);
    let row = _mm512_set1_epi64(ni as i64);
    let plane = _mm512_set1_epi64((ni * nj) as i64);
    let mut sj = stencil(bj, nj);
    let mut sk = stencil(bk, nk);
    for a in 0..4 {
        sj[a] = _mm512_mullo_epi64(sj[a], row);
        sk[a] = _mm512_mullo_epi64(sk[a], plane);
    }
    // Every stencil index is within its axis, so every gathered index is < data.len().
    let mut lo = _mm512_set1_pd(f64::INFINITY);
    let mut hi_v = _mm512_set1_pd(f64::NEG_INFINITY);
    let mut planes = [_mm512_setzero_pd(); 4];
    for (a, &k) in sk.iter().enumerate() {
        let mut rows = [_mm512_setzero_pd(); 4];
        for (b, &j) in sj.iter().enumerate() {
            let r = _mm512_add_epi64(k, j);
            let mut v = [lo; 4];
            for c in 0..4 {
                v[c] = gather(data, _mm512_add_epi64(r, si[c]));
            }
            if (1..=2).contains(&a) && (1..=2).contains(&b) {
                for &c in &v[1..=2] {
                    lo = _mm512_min_pd(c, lo);
                    hi_v = _mm512_max_pd(c, hi_v);
                }
            }
            rows[b] = catmull_rom(&v, &hi);
        }
        planes[a] = catmull_rom(&rows, &hj);
    }
    let r = catmull_rom(&planes, &hk);
    // f64::clamp: below lo take lo, then above hi take hi.
    let r = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(r, lo), r, lo);
    _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(r, hi_v), r, hi_v)
}
