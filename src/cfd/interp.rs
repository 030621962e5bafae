//! The advection interpolants: the clamped Catmull–Rom cubic (`clamped_cubic_3d`, the
//! solver's default since version 4) and the tensor-product monotone cubic Hermite
//! interpolation described here (version 3, with SIMD kernels).
//!
//! Along each axis the cubic through the four nearest samples uses centred-difference slopes,
//! limited after Fritsch & Carlson (1980, SIAM J. Numer. Anal. 17:238): a slope is zero where
//! the neighbouring secants change sign, and the slope pair is scaled into the circle
//! α² + β² ≤ 9 that guarantees a monotone piece. The result never leaves the range of the two
//! bracketing samples (so semi-Lagrangian advection creates no new extrema), and linear data
//! are reproduced exactly. Much less diffusive than trilinear (Bridson, "Fluid Simulation for
//! Computer Graphics", 2nd ed., §3.3 on higher-order semi-Lagrangian interpolation).

/// Monotone cubic through f0..f3 at unit spacing, evaluated at t ∈ [0, 1] between f1 and f2.
#[inline]
pub fn monotone_cubic(f0: f64, f1: f64, f2: f64, f3: f64, t: f64) -> f64 {
    monotone_cubic_w([f0, f1, f2, f3], &hermite(t))
}

/// The cubic Hermite basis (h00, h10, h01, h11) at t. The tensor-product kernel evaluates
/// 16 row cubics at the same t, so it computes the basis once per axis; the products and
/// sums below are the same operations in the same order as evaluating it per cubic, so the
/// result is bit-identical.
#[inline(always)]
fn hermite(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        2.0 * t3 - 3.0 * t2 + 1.0,
        t3 - 2.0 * t2 + t,
        -2.0 * t3 + 3.0 * t2,
        t3 - t2,
    ]
}

/// Monotone cubic through f[0..4] with the Hermite basis `h` of the evaluation point.
#[inline(always)]
fn monotone_cubic_w(f: [f64; 4], h: &[f64; 4]) -> f64 {
    let [f0, f1, f2, f3] = f;
    let d0 = f1 - f0;
    let d1 = f2 - f1;
    let d2 = f3 - f2;
    if d1 == 0.0 {
        return f1;
    }
    let mut m1 = if d0 * d1 <= 0.0 { 0.0 } else { 0.5 * (d0 + d1) };
    let mut m2 = if d1 * d2 <= 0.0 { 0.0 } else { 0.5 * (d1 + d2) };
    // α² + β² > 9 with α = m1/d1, β = m2/d1, tested without dividing (this runs 21 times per
    // advected value).
    let r2 = m1 * m1 + m2 * m2;
    if r2 > 9.0 * d1 * d1 {
        let tau = 3.0 * d1.abs() / r2.sqrt();
        m1 *= tau;
        m2 *= tau;
    }
    h[0] * f1 + h[1] * m1 + h[2] * f2 + h[3] * m2
}

/// `N` independent monotone cubics side by side: lane `l` is the cubic through
/// f[0][l]..f[3][l] with the Hermite basis `h`. Branch-free (selects instead of the early
/// return and the limiter branches) so it vectorizes; every lane computes exactly the
/// operations of [`monotone_cubic_w`] in the same order, and a select only picks one of two
/// values computed the same way, so each lane is bit-identical to it. The limiter's square
/// root and division run only if some lane needs them.
#[inline(always)]
fn monotone_cubic_lanes<const N: usize>(f: &[[f64; N]; 4], h: &[f64; 4]) -> [f64; N] {
    let mut d1 = [0.0; N];
    let mut m1 = [0.0; N];
    let mut m2 = [0.0; N];
    let mut r2 = [0.0; N];
    let mut limit = [false; N];
    for l in 0..N {
        let d0 = f[1][l] - f[0][l];
        let d = f[2][l] - f[1][l];
        let d2 = f[3][l] - f[2][l];
        let a = if d0 * d <= 0.0 { 0.0 } else { 0.5 * (d0 + d) };
        let b = if d * d2 <= 0.0 { 0.0 } else { 0.5 * (d + d2) };
        let r = a * a + b * b;
        d1[l] = d;
        m1[l] = a;
        m2[l] = b;
        r2[l] = r;
        limit[l] = r > 9.0 * d * d;
    }
    if limit.iter().fold(false, |acc, &x| acc | x) {
        for l in 0..N {
            let tau = 3.0 * d1[l].abs() / r2[l].sqrt();
            let (a, b) = (m1[l] * tau, m2[l] * tau);
            m1[l] = if limit[l] { a } else { m1[l] };
            m2[l] = if limit[l] { b } else { m2[l] };
        }
    }
    let mut out = [0.0; N];
    for l in 0..N {
        let v = h[0] * f[1][l] + h[1] * m1[l] + h[2] * f[2][l] + h[3] * m2[l];
        out[l] = if d1[l] == 0.0 { f[1][l] } else { v };
    }
    out
}

/// The interior 4 × 4 × 4 block with AVX2: each plane's 4 rows are loaded as 4 vectors and
/// transposed, so the 4 row cubics of a plane run in the 4 lanes of one vector; the 4 plane
/// results are transposed again for the 4 plane cubics. Each lane performs the operations of
/// [`monotone_cubic_w`] in the same order (compares with the same ordered predicates, the
/// early return and the limiter as blends of values computed the same way; no FMA), so the
/// result is bit-identical to the scalar kernel.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// 4 monotone cubics, lane l through f0[l]..f3[l], with the Hermite basis `h`.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn cubic4(f0: __m256d, f1: __m256d, f2: __m256d, f3: __m256d, h: &[f64; 4]) -> __m256d {
        let zero = _mm256_setzero_pd();
        let half = _mm256_set1_pd(0.5);
        let d0 = _mm256_sub_pd(f1, f0);
        let d1 = _mm256_sub_pd(f2, f1);
        let d2 = _mm256_sub_pd(f3, f2);
        // m = 0 where the secants' product is ≤ 0 (andnot with the all-ones mask gives +0).
        let c1 = _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_mul_pd(d0, d1), zero);
        let mut m1 = _mm256_andnot_pd(c1, _mm256_mul_pd(half, _mm256_add_pd(d0, d1)));
        let c2 = _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_mul_pd(d1, d2), zero);
        let mut m2 = _mm256_andnot_pd(c2, _mm256_mul_pd(half, _mm256_add_pd(d1, d2)));
        let r2 = _mm256_add_pd(_mm256_mul_pd(m1, m1), _mm256_mul_pd(m2, m2));
        let nine_d1_d1 = _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(9.0), d1), d1);
        let limit = _mm256_cmp_pd::<_CMP_GT_OQ>(r2, nine_d1_d1);
        if _mm256_movemask_pd(limit) != 0 {
            let abs_d1 = _mm256_andnot_pd(_mm256_set1_pd(-0.0), d1);
            let tau = _mm256_div_pd(
                _mm256_mul_pd(_mm256_set1_pd(3.0), abs_d1),
                _mm256_sqrt_pd(r2),
            );
            m1 = _mm256_blendv_pd(m1, _mm256_mul_pd(m1, tau), limit);
            m2 = _mm256_blendv_pd(m2, _mm256_mul_pd(m2, tau), limit);
        }
        let v = _mm256_add_pd(
            _mm256_add_pd(
                _mm256_add_pd(
                    _mm256_mul_pd(_mm256_set1_pd(h[0]), f1),
                    _mm256_mul_pd(_mm256_set1_pd(h[1]), m1),
                ),
                _mm256_mul_pd(_mm256_set1_pd(h[2]), f2),
            ),
            _mm256_mul_pd(_mm256_set1_pd(h[3]), m2),
        );
        let flat = _mm256_cmp_pd::<_CMP_EQ_OQ>(d1, zero);
        _mm256_blendv_pd(v, f1, flat)
    }

    /// 4 × 4 transpose: out[q] lane b = rows[b] lane q.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        let t0 = _mm256_unpacklo_pd(r[0], r[1]);
        let t1 = _mm256_unpackhi_pd(r[0], r[1]);
        let t2 = _mm256_unpacklo_pd(r[2], r[3]);
        let t3 = _mm256_unpackhi_pd(r[2], r[3]);
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    }

    /// The 4 plane values (row cubics along i with `hi`, then along j with `hj`) of the block
    /// whose sample (a, b, q) is block[a·plane + b·row + q].
    ///
    /// # Safety
    /// AVX2 must be available, and block.len() ≥ 3·plane + 3·row + 4.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    pub unsafe fn interior(
        block: &[f64],
        row: usize,
        plane: usize,
        hi: &[f64; 4],
        hj: &[f64; 4],
    ) -> [f64; 4] {
        assert!(block.len() >= 3 * plane + 3 * row + 4);
        let p = block.as_ptr();
        let mut rows = [_mm256_setzero_pd(); 4];
        for (a, out) in rows.iter_mut().enumerate() {
            // SAFETY: the last load of plane a ends at a·plane + 3·row + 4 ≤ block.len().
            let r = unsafe {
                let base = p.add(a * plane);
                [
                    _mm256_loadu_pd(base),
                    _mm256_loadu_pd(base.add(row)),
                    _mm256_loadu_pd(base.add(2 * row)),
                    _mm256_loadu_pd(base.add(3 * row)),
                ]
            };
            let [f0, f1, f2, f3] = transpose(r);
            *out = cubic4(f0, f1, f2, f3, hi);
        }
        let [f0, f1, f2, f3] = transpose(rows);
        let planes = cubic4(f0, f1, f2, f3, hj);
        let mut out = [0.0; 4];
        // SAFETY: out has 4 f64.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), planes) };
        out
    }
}

/// Split a continuous index into the bracketing base sample and the fraction, for an axis of
/// n ≥ 1 samples; positions outside are clamped to the end samples.
#[inline(always)]
pub fn bracket(f: f64, n: usize) -> (usize, f64) {
    if n == 1 {
        return (0, 0.0);
    }
    let f = f.clamp(0.0, (n - 1) as f64);
    // f ≥ 0 here, so truncation is the floor (and avoids a libm call per axis).
    let base = (f as usize).min(n - 2);
    (base, f - base as f64)
}

/// Four stencil indices around `base`, clamped into 0..n.
#[inline]
fn stencil(base: usize, n: usize) -> [usize; 4] {
    let last = n - 1;
    [
        base.saturating_sub(1),
        base,
        (base + 1).min(last),
        (base + 2).min(last),
    ]
}

/// Tensor-product monotone cubic of a C-order array `data` with dims (ni, nj, nk) at
/// continuous index (fi, fj, fk).
#[inline(always)]
pub fn cubic_3d(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
    cubic_3d_in::<false>(data, dims, f)
}

/// [`cubic_3d`]; with `WIDE` the interior block is evaluated with AVX2 intrinsics
/// ([`interior_avx2`]). `WIDE` may only be set in code compiled with AVX2 enabled, on a CPU
/// that has it (the advection's `advect_plane_avx2` and `advect_plane_avx512`).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // transposes index two arrays by the same counters
pub fn cubic_3d_in<const WIDE: bool>(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
    let [ni, nj, nk] = dims;
    let (bi, ti) = bracket(f[0], ni);
    let (bj, tj) = bracket(f[1], nj);
    let (bk, tk) = bracket(f[2], nk);
    let (hi, hj, hk) = (hermite(ti), hermite(tj), hermite(tk));
    let mut planes = [0.0; 4];
    if bi >= 1 && bi + 2 < ni && bj >= 1 && bj + 2 < nj && bk >= 1 && bk + 2 < nk {
        // Interior fast path: no stencil index is clamped, so the 4 × 4 × 4 samples are rows
        // of 4 consecutive values starting at `base`, one plane (ni·nj) and one row (ni)
        // apart. One bounds check for the whole block. The 16 row cubics (and then the 4
        // plane cubics) are evaluated side by side in lanes, branch-free (see
        // `monotone_cubic_lanes`), which lets the compiler use SIMD.
        let (row, plane) = (ni, ni * nj);
        let base = ((bk - 1) * nj + (bj - 1)) * ni + (bi - 1);
        let block = &data[base..base + 3 * plane + 3 * row + 4];
        #[cfg(target_arch = "x86_64")]
        if WIDE {
            // SAFETY: WIDE is only set where AVX2 is available (see above); the block holds
            // every sample the 16 row loads read.
            let planes = unsafe { avx2::interior(block, row, plane, &hi, &hj) };
            return monotone_cubic_w(planes, &hk);
        }
        let mut f = [[0.0; 16]; 4];
        for r in 0..16 {
            let o = (r / 4) * plane + (r % 4) * row;
            let s: [f64; 4] = block[o..o + 4].try_into().expect("4 samples");
            for q in 0..4 {
                f[q][r] = s[q];
            }
        }
        let rows = monotone_cubic_lanes(&f, &hi);
        let mut fj = [[0.0; 4]; 4];
        for a in 0..4 {
            for q in 0..4 {
                fj[q][a] = rows[a * 4 + q];
            }
        }
        planes = monotone_cubic_lanes(&fj, &hj);
    } else {
        // Near the domain edges the stencil is clamped (zero normal gradient).
        let si = stencil(bi, ni);
        let sj = stencil(bj, nj).map(|j| j * ni);
        let sk = stencil(bk, nk).map(|k| k * ni * nj);
        for (p, &k) in planes.iter_mut().zip(&sk) {
            let mut rows = [0.0; 4];
            for (r, &j) in rows.iter_mut().zip(&sj) {
                let row = &data[k + j..];
                *r = monotone_cubic_w([row[si[0]], row[si[1]], row[si[2]], row[si[3]]], &hi);
            }
            *p = monotone_cubic_w(rows, &hj);
        }
    }
    monotone_cubic_w(planes, &hk)
}

/// Tensor-product Catmull–Rom cubic (Hermite with centred-difference slopes, no limiting) at
/// fractional index `f`, clamped to the range of the 8 samples of the cell that holds `f`.
/// The clamp keeps semi-Lagrangian advection free of new extrema in the sense of the cell's
/// corners (as the limiter of BFECC in Selle et al. 2008, J. Sci. Comput. 35:350), but unlike
/// Fritsch–Carlson slopes it does not flatten a peak at a sample into a plateau. Linear data
/// are reproduced exactly. Scalar (`solver::Interpolant::ClampedCubic`); it costs less than the
/// SIMD monotone kernel (advection 0.151 against 0.182 CPU s per step on the 374 400-cell
/// cube case, one thread), because it has no limiter.
pub fn clamped_cubic_3d(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
    let [ni, nj, nk] = dims;
    let (bi, ti) = bracket(f[0], ni);
    let (bj, tj) = bracket(f[1], nj);
    let (bk, tk) = bracket(f[2], nk);
    let (hi, hj, hk) = (hermite(ti), hermite(tj), hermite(tk));
    let catmull_rom = |v: [f64; 4], h: &[f64; 4]| {
        h[0] * v[1] + h[1] * 0.5 * (v[2] - v[0]) + h[2] * v[2] + h[3] * 0.5 * (v[3] - v[1])
    };
    let si = stencil(bi, ni);
    let sj = stencil(bj, nj).map(|j| j * ni);
    let sk = stencil(bk, nk).map(|k| k * ni * nj);
    // Every index read below is sk[a] + sj[b] + si[c] ≤ the largest of each (the stencils are
    // non-decreasing), checked once here instead of 64 times.
    assert!(
        sk[3] + sj[3] + si[3] < data.len(),
        "stencil outside the data"
    );
    // SAFETY: asserted above.
    let at = |n: usize| unsafe { *data.get_unchecked(n) };
    let mut planes = [0.0; 4];
    let (mut lo, mut hi_v) = (f64::INFINITY, f64::NEG_INFINITY);
    for (a, &k) in sk.iter().enumerate() {
        let mut rows = [0.0; 4];
        for (b, &j) in sj.iter().enumerate() {
            let r = k + j;
            let v = [at(r + si[0]), at(r + si[1]), at(r + si[2]), at(r + si[3])];
            if (1..=2).contains(&a) && (1..=2).contains(&b) {
                for &c in &v[1..=2] {
                    lo = lo.min(c);
                    hi_v = hi_v.max(c);
                }
            }
            rows[b] = catmull_rom(v, &hi);
        }
        planes[a] = catmull_rom(rows, &hj);
    }
    catmull_rom(planes, &hk).clamp(lo, hi_v)
}

/// Trilinear interpolation of `data` (dims (ni, nj, nk)), used for the smooth back-tracing
/// velocity.
#[inline(always)]
pub fn linear_3d(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
    let (bi, ti) = bracket(f[0], dims[0]);
    let (bj, tj) = bracket(f[1], dims[1]);
    let (bk, tk) = bracket(f[2], dims[2]);
    let di = usize::from(bi + 1 < dims[0]);
    let dj = if bj + 1 < dims[1] { dims[0] } else { 0 };
    let dk = if bk + 1 < dims[2] {
        dims[0] * dims[1]
    } else {
        0
    };
    let base = (bk * dims[1] + bj) * dims[0] + bi;
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let plane = |o: usize| {
        lerp(
            lerp(data[o], data[o + di], ti),
            lerp(data[o + dj], data[o + dj + di], ti),
            tj,
        )
    };
    lerp(plane(base), plane(base + dk), tk)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_for_linear_data() {
        for t in [0.0, 0.1, 0.37, 0.5, 0.99, 1.0] {
            let v = monotone_cubic(1.0, 3.0, 5.0, 7.0, t);
            assert!((v - (3.0 + 2.0 * t)).abs() < 1e-12, "t={t}: {v}");
        }
        // A linear 3D field a + b·i + c·j + d·k away from the clamped ends.
        let dims = [6, 5, 7];
        let mut field = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    field.push(0.5 + 1.25 * i as f64 - 0.75 * j as f64 + 2.0 * k as f64);
                }
            }
        }
        for f in [[2.3, 1.6, 3.9], [1.0, 2.0, 2.0], [2.99, 1.01, 4.5]] {
            let want = 0.5 + 1.25 * f[0] - 0.75 * f[1] + 2.0 * f[2];
            assert!((cubic_3d(&field, dims, f) - want).abs() < 1e-12);
            assert!((linear_3d(&field, dims, f) - want).abs() < 1e-12);
        }
    }

    /// The kernel as first written: every row cubic through `monotone_cubic` on clamped
    /// stencils. The fast kernel (shared Hermite basis, unclamped interior path) must give
    /// the same bits everywhere, including near the edges.
    fn cubic_3d_reference(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
        let (bi, ti) = bracket(f[0], dims[0]);
        let (bj, tj) = bracket(f[1], dims[1]);
        let (bk, tk) = bracket(f[2], dims[2]);
        let si = stencil(bi, dims[0]);
        let sj = stencil(bj, dims[1]).map(|j| j * dims[0]);
        let sk = stencil(bk, dims[2]).map(|k| k * dims[0] * dims[1]);
        let mut planes = [0.0; 4];
        for (p, &k) in planes.iter_mut().zip(&sk) {
            let mut rows = [0.0; 4];
            for (r, &j) in rows.iter_mut().zip(&sj) {
                let row = &data[k + j..];
                *r = monotone_cubic(row[si[0]], row[si[1]], row[si[2]], row[si[3]], ti);
            }
            *p = monotone_cubic(rows[0], rows[1], rows[2], rows[3], tj);
        }
        monotone_cubic(planes[0], planes[1], planes[2], planes[3], tk)
    }

    /// Rough data with plateaus (d1 = 0) and sign changes, so every limiter branch runs.
    fn rough_data(rng: &mut rand_chacha::ChaCha8Rng, dims: [usize; 3]) -> Vec<f64> {
        use rand::Rng;
        (0..dims[0] * dims[1] * dims[2])
            .map(|_| {
                let v: f64 = rng.r#gen::<f64>() * 4.0 - 2.0;
                if v.abs() < 0.4 { 0.0 } else { v }
            })
            .collect()
    }

    #[test]
    fn fast_kernel_is_bit_identical_to_the_reference() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let dims = [7, 6, 9];
        let data = rough_data(&mut rng, dims);
        for _ in 0..20_000 {
            let f = [0, 1, 2].map(|a| rng.r#gen::<f64>() * (dims[a] as f64 + 2.0) - 1.0);
            let (fast, slow) = (cubic_3d(&data, dims, f), cubic_3d_reference(&data, dims, f));
            assert_eq!(fast.to_bits(), slow.to_bits(), "at {f:?}: {fast} vs {slow}");
        }
    }

    /// The lane kernel against the scalar one, lane by lane, on data that hit every branch:
    /// plateaus (d1 = 0), sign changes of the secants, limited slopes, signed zeros.
    #[test]
    fn lane_cubic_is_bit_identical_to_the_scalar_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let pick = |rng: &mut rand_chacha::ChaCha8Rng| -> f64 {
            match rng.r#gen_range(0..6) {
                0 => 0.0,
                1 => -0.0,
                2 => 1.0,
                3 => rng.r#gen::<f64>() * 1e-3,
                _ => rng.r#gen::<f64>() * 8.0 - 4.0,
            }
        };
        for _ in 0..20_000 {
            let mut f = [[0.0; 16]; 4];
            for row in f.iter_mut() {
                for v in row.iter_mut() {
                    *v = pick(&mut rng);
                }
            }
            let h = hermite(rng.r#gen::<f64>());
            let lanes = monotone_cubic_lanes(&f, &h);
            for (l, v) in lanes.iter().enumerate() {
                let want = monotone_cubic_w([f[0][l], f[1][l], f[2][l], f[3][l]], &h);
                assert_eq!(v.to_bits(), want.to_bits(), "lane {l} of {f:?}");
            }
        }
    }

    /// The kernel as compiled inside the AVX-512 advection loop (`advect_plane_avx512`), with
    /// the AVX2 interior block, gives the same bits as the reference too.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn wide_build_of_the_kernel_is_bit_identical() {
        #[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
        unsafe fn wide(data: &[f64], dims: [usize; 3], f: [f64; 3]) -> f64 {
            cubic_3d_in::<true>(data, dims, f)
        }
        if !crate::cfd::advection::simd_available() {
            return;
        }
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let dims = [8, 7, 9];
        let data = rough_data(&mut rng, dims);
        for _ in 0..20_000 {
            let f = [0, 1, 2].map(|a| rng.r#gen::<f64>() * (dims[a] as f64 + 2.0) - 1.0);
            // SAFETY: simd_available() checked the features.
            let fast = unsafe { wide(&data, dims, f) };
            let slow = cubic_3d_reference(&data, dims, f);
            assert_eq!(fast.to_bits(), slow.to_bits(), "at {f:?}: {fast} vs {slow}");
        }
    }

    #[test]
    fn stays_within_bracketing_samples() {
        // A step next to a spike: unlimited Catmull–Rom would overshoot both ways.
        let cases: [[f64; 4]; 5] = [
            [0.0, 0.0, 1.0, 1.0],
            [0.0, 1.0, 1.0, 0.0],
            [5.0, 0.0, 1.0, 10.0],
            [-3.0, 2.0, -1.0, 4.0],
            [0.0, 0.01, 1.0, 1.0],
        ];
        for c in cases {
            let (lo, hi) = (c[1].min(c[2]), c[1].max(c[2]));
            for n in 0..=100 {
                let v = monotone_cubic(c[0], c[1], c[2], c[3], n as f64 / 100.0);
                assert!(v >= lo - 1e-12 && v <= hi + 1e-12, "{c:?}: {v}");
            }
        }
    }

    #[test]
    fn clamped_cubic_reproduces_linear_data_and_stays_in_the_cell_range() {
        let dims = [7, 6, 5];
        let lin: Vec<f64> = (0..dims.iter().product::<usize>())
            .map(|n| {
                let (i, j, k) = (n % 7, (n / 7) % 6, n / 42);
                1.0 + 0.5 * i as f64 - 0.25 * j as f64 + 2.0 * k as f64
            })
            .collect();
        // Away from the ends, where the stencil is clamped (zero normal gradient).
        for f in [[2.3, 1.7, 2.2], [1.2, 3.6, 1.9], [4.9, 2.0, 2.99]] {
            let want = 1.0 + 0.5 * f[0] - 0.25 * f[1] + 2.0 * f[2];
            assert!(
                (clamped_cubic_3d(&lin, dims, f) - want).abs() < 1e-12,
                "{f:?}"
            );
        }
        // A single spike: the monotone cubic flattens it next to the sample, the clamped
        // Catmull–Rom keeps more of it, and both stay within the cell's corners.
        let mut spike = vec![0.0; 7 * 6 * 5];
        spike[(2 * 6 + 3) * 7 + 3] = 1.0;
        let f = [3.25, 3.0, 2.0];
        let (c, m) = (clamped_cubic_3d(&spike, dims, f), cubic_3d(&spike, dims, f));
        assert!(c > m && c <= 1.0 && m >= 0.0, "clamped {c}, monotone {m}");
    }

    #[test]
    fn monotone_data_give_a_monotone_interpolant() {
        let data = [0.0, 0.05, 0.1, 2.0, 2.05, 9.0, 9.0, 9.5];
        let mut last = f64::NEG_INFINITY;
        for s in 0..=700 {
            let x = s as f64 / 100.0;
            let (b, t) = bracket(x, data.len());
            let st = stencil(b, data.len());
            let v = monotone_cubic(data[st[0]], data[st[1]], data[st[2]], data[st[3]], t);
            assert!(v >= last - 1e-12, "not monotone at x={x}: {v} < {last}");
            last = v;
        }
    }
}
