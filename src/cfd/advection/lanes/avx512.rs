//! [`Lanes`] on eight f64 lanes of AVX-512 (F, DQ, VL), 64-bit indices.
//!
//! The runs of the stencil (the x-pairs of a trilinear read, the unclamped x-rows of the
//! cubic) are read with one plain load per lane and transposed into lane order, not with
//! VGATHERQPD: on the Zen 5 VM of 25 Dec 2026 the advection then took 0.63× the time of the
//! gathers (docs/cfd.md, "Row loads in the AVX-512 advection"). The values are the same, so are the bits.

#![allow(unsafe_op_in_unsafe_fn)]

use super::Lanes;
use std::arch::x86_64::*;

/// The AVX-512 backend (`super::super::simd_available`).
pub struct Avx512;

impl Lanes for Avx512 {
    const N: usize = 8;
    type F = __m512d;
    type I = __m512i;
    type M = __mmask8;
    #[inline(always)]
    unsafe fn splat(x: f64) -> __m512d {
        _mm512_set1_pd(x)
    }
    #[inline(always)]
    unsafe fn load(a: &[f64; 8]) -> __m512d {
        _mm512_loadu_pd(a.as_ptr())
    }
    #[inline(always)]
    unsafe fn store(v: __m512d, a: &mut [f64; 8]) {
        _mm512_storeu_pd(a.as_mut_ptr(), v)
    }
    #[inline(always)]
    unsafe fn add(a: __m512d, b: __m512d) -> __m512d {
        _mm512_add_pd(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m512d, b: __m512d) -> __m512d {
        _mm512_sub_pd(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m512d, b: __m512d) -> __m512d {
        _mm512_mul_pd(a, b)
    }
    #[inline(always)]
    unsafe fn div(a: __m512d, b: __m512d) -> __m512d {
        _mm512_div_pd(a, b)
    }
    #[inline(always)]
    unsafe fn min(a: __m512d, b: __m512d) -> __m512d {
        _mm512_min_pd(a, b)
    }
    #[inline(always)]
    unsafe fn max(a: __m512d, b: __m512d) -> __m512d {
        _mm512_max_pd(a, b)
    }
    #[inline(always)]
    unsafe fn lt(a: __m512d, b: __m512d) -> __mmask8 {
        _mm512_cmp_pd_mask::<_CMP_LT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn gt(a: __m512d, b: __m512d) -> __mmask8 {
        _mm512_cmp_pd_mask::<_CMP_GT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn select(m: __mmask8, a: __m512d, b: __m512d) -> __m512d {
        _mm512_mask_blend_pd(m, a, b)
    }
    #[inline(always)]
    unsafe fn bits(m: __mmask8) -> u32 {
        m as u32
    }
    #[inline(always)]
    unsafe fn isplat(x: usize) -> __m512i {
        _mm512_set1_epi64(x as i64)
    }
    #[inline(always)]
    unsafe fn iadd(a: __m512i, b: __m512i) -> __m512i {
        _mm512_add_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn isub(a: __m512i, b: __m512i) -> __m512i {
        _mm512_sub_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn imul(a: __m512i, b: __m512i) -> __m512i {
        _mm512_mullo_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn imin(a: __m512i, b: __m512i) -> __m512i {
        _mm512_min_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn imax(a: __m512i, b: __m512i) -> __m512i {
        _mm512_max_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn trunc(f: __m512d) -> __m512i {
        _mm512_cvttpd_epi64(f)
    }
    #[inline(always)]
    unsafe fn to_float(i: __m512i) -> __m512d {
        _mm512_cvtepi64_pd(i)
    }
    #[inline(always)]
    unsafe fn gather(data: &[f64], idx: __m512i) -> __m512d {
        _mm512_i64gather_pd::<8>(idx, data.as_ptr())
    }
    #[inline(always)]
    unsafe fn gather_pair(data: &[f64], idx: __m512i) -> [__m512d; 2] {
        if !ROW_LOADS {
            let one = _mm512_set1_epi64(1);
            return [
                Self::gather(data, idx),
                Self::gather(data, _mm512_add_epi64(idx, one)),
            ];
        }
        // One 128-bit load per lane, four lanes to a register, then the even and odd values.
        let at = lane_indices(idx);
        let p = data.as_ptr();
        let (lo, hi) = (four_pairs(p, &at, 0), four_pairs(p, &at, 4));
        let even = _mm512_set_epi64(14, 12, 10, 8, 6, 4, 2, 0);
        let odd = _mm512_set_epi64(15, 13, 11, 9, 7, 5, 3, 1);
        [
            _mm512_permutex2var_pd(lo, even, hi),
            _mm512_permutex2var_pd(lo, odd, hi),
        ]
    }
    #[inline(always)]
    unsafe fn gather_quad(data: &[f64], idx: __m512i) -> [__m512d; 4] {
        if !ROW_LOADS {
            let [a, b] = Self::gather_pair(data, idx);
            let [c, d] = Self::gather_pair(data, _mm512_add_epi64(idx, _mm512_set1_epi64(2)));
            return [a, b, c, d];
        }
        // One 256-bit load per lane; lanes l and l + 4 share a register, so a 4 × 4 transpose
        // within each 256-bit half puts value c of every lane in register c.
        let at = lane_indices(idx);
        let p = data.as_ptr();
        let (z0, z1, z2, z3) = (
            two_quads(p, &at, 0),
            two_quads(p, &at, 1),
            two_quads(p, &at, 2),
            two_quads(p, &at, 3),
        );
        let (a, b) = (_mm512_unpacklo_pd(z0, z1), _mm512_unpackhi_pd(z0, z1));
        let (c, d) = (_mm512_unpacklo_pd(z2, z3), _mm512_unpackhi_pd(z2, z3));
        let first = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0);
        let second = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
        [
            _mm512_permutex2var_pd(a, first, c),
            _mm512_permutex2var_pd(b, first, d),
            _mm512_permutex2var_pd(a, second, c),
            _mm512_permutex2var_pd(b, second, d),
        ]
    }
    #[inline(always)]
    unsafe fn all_within(i: __m512i, lo: usize, hi: usize) -> bool {
        if !ROW_LOADS {
            return false;
        }
        let below = _mm512_cmplt_epi64_mask(i, _mm512_set1_epi64(lo as i64));
        let above = _mm512_cmpgt_epi64_mask(i, _mm512_set1_epi64(hi as i64));
        below | above == 0
    }
}

/// Read runs of the stencil with plain loads and transposes instead of VGATHERQPD (false:
/// hardware gathers throughout, for measuring one against the other).
const ROW_LOADS: bool = true;

/// The pairs at lanes l..l + 4, one 128-bit load each, in lane order. (Helpers rather than
/// closures: a closure would be compiled without the caller's target features.)
///
/// # Safety
/// Every at_l + 1 must be in bounds of the slice `p` points into.
#[inline(always)]
unsafe fn four_pairs(p: *const f64, at: &[usize; 8], l: usize) -> __m512d {
    let r = _mm512_castpd128_pd512(_mm_loadu_pd(p.add(at[l])));
    let r = _mm512_insertf64x2::<1>(r, _mm_loadu_pd(p.add(at[l + 1])));
    let r = _mm512_insertf64x2::<2>(r, _mm_loadu_pd(p.add(at[l + 2])));
    _mm512_insertf64x2::<3>(r, _mm_loadu_pd(p.add(at[l + 3])))
}

/// The runs of four at lanes l (low half) and l + 4 (high half), one 256-bit load each.
///
/// # Safety
/// Every at_l + 3 must be in bounds of the slice `p` points into.
#[inline(always)]
unsafe fn two_quads(p: *const f64, at: &[usize; 8], l: usize) -> __m512d {
    let r = _mm512_castpd256_pd512(_mm256_loadu_pd(p.add(at[l])));
    _mm512_insertf64x4::<1>(r, _mm256_loadu_pd(p.add(at[l + 4])))
}

/// The eight 64-bit lane indices (non-negative: the kernel's brackets are clamped at 0).
#[inline(always)]
unsafe fn lane_indices(idx: __m512i) -> [usize; 8] {
    let mut at = [0i64; 8];
    _mm512_storeu_si512(at.as_mut_ptr().cast(), idx);
    at.map(|i| i as usize)
}
