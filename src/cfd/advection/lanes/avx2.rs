//! [`Lanes`] on four f64 lanes of AVX2, 32-bit indices (`super::supports` checks that every
//! flat index fits).
//!
//! The gathers are four scalar loads rather than VGATHERDPD: on the AMD Zen cores of the
//! development VMs the microcoded gather is slower than the loads it replaces (measured in
//! docs/cfd.md, "Advection in AVX2 lanes"). Where each lane's samples are consecutive (the
//! x-pair of a trilinear read, an unclamped x-row of the cubic) they are read as one 128-bit
//! load per lane and pair of samples, and transposed into the lanes.

#![allow(unsafe_op_in_unsafe_fn)]

use super::Lanes;
use std::arch::x86_64::*;

/// The AVX2 backend (`super::super::avx2_available`).
pub struct Avx2;

impl Lanes for Avx2 {
    const N: usize = 4;
    type F = __m256d;
    type I = __m128i;
    type M = __m256d;
    #[inline(always)]
    unsafe fn splat(x: f64) -> __m256d {
        _mm256_set1_pd(x)
    }
    #[inline(always)]
    unsafe fn load(a: &[f64; 8]) -> __m256d {
        _mm256_loadu_pd(a.as_ptr())
    }
    #[inline(always)]
    unsafe fn store(v: __m256d, a: &mut [f64; 8]) {
        _mm256_storeu_pd(a.as_mut_ptr(), v)
    }
    #[inline(always)]
    unsafe fn add(a: __m256d, b: __m256d) -> __m256d {
        _mm256_add_pd(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m256d, b: __m256d) -> __m256d {
        _mm256_sub_pd(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m256d, b: __m256d) -> __m256d {
        _mm256_mul_pd(a, b)
    }
    #[inline(always)]
    unsafe fn div(a: __m256d, b: __m256d) -> __m256d {
        _mm256_div_pd(a, b)
    }
    #[inline(always)]
    unsafe fn min(a: __m256d, b: __m256d) -> __m256d {
        _mm256_min_pd(a, b)
    }
    #[inline(always)]
    unsafe fn max(a: __m256d, b: __m256d) -> __m256d {
        _mm256_max_pd(a, b)
    }
    #[inline(always)]
    unsafe fn lt(a: __m256d, b: __m256d) -> __m256d {
        _mm256_cmp_pd::<_CMP_LT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn gt(a: __m256d, b: __m256d) -> __m256d {
        _mm256_cmp_pd::<_CMP_GT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn select(m: __m256d, a: __m256d, b: __m256d) -> __m256d {
        _mm256_blendv_pd(a, b, m)
    }
    #[inline(always)]
    unsafe fn bits(m: __m256d) -> u32 {
        _mm256_movemask_pd(m) as u32
    }
    #[inline(always)]
    unsafe fn isplat(x: usize) -> __m128i {
        _mm_set1_epi32(x as i32)
    }
    #[inline(always)]
    unsafe fn iadd(a: __m128i, b: __m128i) -> __m128i {
        _mm_add_epi32(a, b)
    }
    #[inline(always)]
    unsafe fn isub(a: __m128i, b: __m128i) -> __m128i {
        _mm_sub_epi32(a, b)
    }
    #[inline(always)]
    unsafe fn imul(a: __m128i, b: __m128i) -> __m128i {
        _mm_mullo_epi32(a, b)
    }
    #[inline(always)]
    unsafe fn imin(a: __m128i, b: __m128i) -> __m128i {
        _mm_min_epi32(a, b)
    }
    #[inline(always)]
    unsafe fn imax(a: __m128i, b: __m128i) -> __m128i {
        _mm_max_epi32(a, b)
    }
    #[inline(always)]
    unsafe fn trunc(f: __m256d) -> __m128i {
        _mm256_cvttpd_epi32(f)
    }
    #[inline(always)]
    unsafe fn to_float(i: __m128i) -> __m256d {
        _mm256_cvtepi32_pd(i)
    }
    #[inline(always)]
    unsafe fn gather(data: &[f64], idx: __m128i) -> __m256d {
        if HARDWARE_GATHER {
            return _mm256_i32gather_pd::<8>(data.as_ptr(), idx);
        }
        let at = lane_indices(idx);
        let p = data.as_ptr();
        _mm256_set_pd(*p.add(at[3]), *p.add(at[2]), *p.add(at[1]), *p.add(at[0]))
    }
    #[inline(always)]
    unsafe fn gather_pair(data: &[f64], idx: __m128i) -> [__m256d; 2] {
        let rows = rows_at(data, lane_indices(idx), 0);
        [low_halves(rows), high_halves(rows)]
    }
    #[inline(always)]
    unsafe fn gather_quad(data: &[f64], idx: __m128i) -> [__m256d; 4] {
        let at = lane_indices(idx);
        let (first, second) = (rows_at(data, at, 0), rows_at(data, at, 2));
        [
            low_halves(first),
            high_halves(first),
            low_halves(second),
            high_halves(second),
        ]
    }
    #[inline(always)]
    unsafe fn all_within(i: __m128i, lo: usize, hi: usize) -> bool {
        let below = _mm_cmpgt_epi32(_mm_set1_epi32(lo as i32), i);
        let above = _mm_cmpgt_epi32(i, _mm_set1_epi32(hi as i32));
        _mm_testz_si128(_mm_or_si128(below, above), _mm_set1_epi32(-1)) == 1
    }
}

/// The four 32-bit lane indices (non-negative: the kernel's brackets are clamped at 0).
#[inline(always)]
unsafe fn lane_indices(idx: __m128i) -> [usize; 4] {
    let mut at = [0i32; 4];
    _mm_storeu_si128(at.as_mut_ptr().cast(), idx);
    at.map(|i| i as usize)
}

/// data[at_l + offset], data[at_l + offset + 1] of every lane l, one 128-bit load each.
///
/// # Safety
/// Every at_l + offset + 1 must be < data.len().
#[inline(always)]
unsafe fn rows_at(data: &[f64], at: [usize; 4], offset: usize) -> [__m128d; 4] {
    let p = data.as_ptr().add(offset);
    [
        _mm_loadu_pd(p.add(at[0])),
        _mm_loadu_pd(p.add(at[1])),
        _mm_loadu_pd(p.add(at[2])),
        _mm_loadu_pd(p.add(at[3])),
    ]
}

/// The first value of each lane's pair, lane by lane.
#[inline(always)]
unsafe fn low_halves(r: [__m128d; 4]) -> __m256d {
    let (a, b) = (_mm_unpacklo_pd(r[0], r[1]), _mm_unpacklo_pd(r[2], r[3]));
    _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a), b)
}

/// The second value of each lane's pair, lane by lane.
#[inline(always)]
unsafe fn high_halves(r: [__m128d; 4]) -> __m256d {
    let (a, b) = (_mm_unpackhi_pd(r[0], r[1]), _mm_unpackhi_pd(r[2], r[3]));
    _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a), b)
}

/// VGATHERDPD instead of four loads (for measuring one against the other).
const HARDWARE_GATHER: bool = false;
