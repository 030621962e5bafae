//! [`Lanes`] on eight f64 lanes of AVX-512 (F, DQ, VL), 64-bit indices.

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
}
