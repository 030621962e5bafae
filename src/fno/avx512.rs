//! AVX-512 register tiles for the forward pass's two kinds of matrix product: the truncated
//! DFTs (a small constant matrix times wide activations, row-major) and the pointwise layers
//! ([`Packed`] weights). On a core with two 512-bit FMA pipes (Zen 5) a tile here does twice the
//! work per instruction of the AVX2 one, and the DFTs skip the packing a general GEMM spends
//! most of its time on at these sizes (k ≤ 2·45).
//!
//! Every output element is the k-ordered sum of fused multiply–adds from zero, as in the AVX2
//! kernel and in `matrixmultiply` at k below its 256-deep block, so results are bit-identical
//! to them (asserted in the tests).

use super::kernels::Packed;
use std::arch::x86_64::*;

/// f32 lanes of one register.
const LANES: usize = 16;

/// Whether this CPU runs the tiles here.
pub fn available() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

/// C rows 0..R, columns 0..16·V (only `valid` of them stored, the rest masked off) of A·B:
/// A rows are `lda` apart, B rows `ldb` apart (B readable for 16·V columns of k rows).
///
/// # Safety
/// AVX-512F is present; A holds k values at `a + r·lda` for r < R; B holds 16·V values at
/// `b + kk·ldb` for kk < k; C holds `valid` values at `c + r·ldc` for r < R.
#[inline]
#[target_feature(enable = "avx512f")]
#[expect(
    clippy::too_many_arguments,
    reason = "a register tile: sizes, three operands, store mode"
)]
unsafe fn tile<const R: usize, const V: usize>(
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    valid: usize,
    accumulate: bool,
) {
    let mut acc = [[_mm512_setzero_ps(); V]; R];
    // SAFETY: every pointer offset stays inside the extents of the function's contract.
    unsafe {
        for kk in 0..k {
            let row = b.add(kk * ldb);
            let mut bv = [_mm512_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm512_loadu_ps(row.add(v * LANES));
            }
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*a.add(r * lda + kk));
                for v in 0..V {
                    acc_r[v] = _mm512_fmadd_ps(av, bv[v], acc_r[v]);
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            let cr = c.add(r * ldc);
            for (v, &x) in acc_r.iter().enumerate() {
                let start = v * LANES;
                if start >= valid {
                    break;
                }
                let n = (valid - start).min(LANES);
                let mask: __mmask16 = if n == LANES { !0 } else { (1u16 << n) - 1 };
                let dst = cr.add(start);
                let x = if accumulate {
                    _mm512_add_ps(_mm512_maskz_loadu_ps(mask, dst), x)
                } else {
                    x
                };
                _mm512_mask_storeu_ps(dst, mask, x);
            }
        }
    }
}

/// Rows of one column block, R at a time, then the leftover rows one by one.
///
/// # Safety
/// As [`tile`] for rows 0..m.
#[inline]
#[target_feature(enable = "avx512f")]
#[expect(clippy::too_many_arguments, reason = "see `tile`")]
unsafe fn column_block<const R: usize, const V: usize>(
    m: usize,
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    valid: usize,
    accumulate: bool,
) {
    let mut r = 0;
    // SAFETY: rows r..r+R and r are < m.
    unsafe {
        while r + R <= m {
            tile::<R, V>(
                k,
                a.add(r * lda),
                lda,
                b,
                ldb,
                c.add(r * ldc),
                ldc,
                valid,
                accumulate,
            );
            r += R;
        }
        while r < m {
            tile::<1, V>(
                k,
                a.add(r * lda),
                lda,
                b,
                ldb,
                c.add(r * ldc),
                ldc,
                valid,
                accumulate,
            );
            r += 1;
        }
    }
}

/// C (m × n, row stride `ldc`) = A (m × k, row-major) · B (k × n, row stride `ldb`) for n a
/// multiple of 16: column blocks of 32, then 16, each swept down all rows 8 at a time while its
/// k × 32 panel of B stays in L1.
///
/// # Safety
/// AVX-512F is present; n % 16 == 0; A holds m·k values, B (k − 1)·ldb + n, C (m − 1)·ldc + n.
#[target_feature(enable = "avx512f")]
#[expect(clippy::too_many_arguments, reason = "BLAS-shaped")]
pub unsafe fn dense(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
) {
    debug_assert!(n.is_multiple_of(LANES) && a.len() >= m * k);
    let ap = a.as_ptr();
    let mut j = 0;
    // SAFETY: columns j..j+32 (or j+16) are < n; rows per the contract.
    unsafe {
        while j + 2 * LANES <= n {
            column_block::<8, 2>(m, k, ap, k, b.add(j), ldb, c.add(j), ldc, 2 * LANES, false);
            j += 2 * LANES;
        }
        if j < n {
            column_block::<16, 1>(m, k, ap, k, b.add(j), ldb, c.add(j), ldc, LANES, false);
        }
    }
}

/// [`super::kernels::small_gemm`] in 512-bit registers, for packed widths that are whole
/// registers (b.np % 16 == 0): all columns of a row block at once for widths up to 64.
///
/// # Safety
/// AVX-512F is present; b.np % 16 == 0; A holds m rows of b.k values `lda` apart and C m rows
/// of b.n values `ldc` apart.
#[target_feature(enable = "avx512f")]
pub unsafe fn small_gemm(
    m: usize,
    a: *const f32,
    lda: usize,
    b: &Packed,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    let (k, n, np) = (b.k, b.n, b.np());
    debug_assert!(np.is_multiple_of(LANES));
    let bp = b.data().as_ptr();
    let mut v0 = 0;
    // SAFETY: column block v0..v0+V is inside the padded rows of B; C stores are masked to the
    // n real columns.
    unsafe {
        while v0 < np / LANES {
            let col = v0 * LANES;
            let valid = n.saturating_sub(col);
            let (a, b, c) = (a, bp.add(col), c.add(col));
            match np / LANES - v0 {
                1 => {
                    column_block::<16, 1>(m, k, a, lda, b, np, c, ldc, valid, accumulate);
                    v0 += 1;
                }
                2 => {
                    column_block::<6, 2>(m, k, a, lda, b, np, c, ldc, valid, accumulate);
                    v0 += 2;
                }
                3 => {
                    column_block::<4, 3>(m, k, a, lda, b, np, c, ldc, valid, accumulate);
                    v0 += 3;
                }
                _ => {
                    column_block::<4, 4>(m, k, a, lda, b, np, c, ldc, valid, accumulate);
                    v0 += 4;
                }
            }
        }
    }
}

/// Arithmetic peak of one core in GFLOP/s: twelve independent chains of 512-bit FMAs in
/// registers (enough to cover the FMA latency on two pipes), no memory traffic.
pub fn fma_peak_gflops() -> f64 {
    if !available() {
        return 0.0;
    }
    const CHAINS: usize = 12;
    const STEPS: usize = 20_000_000;
    // SAFETY: AVX-512F was just detected.
    let seconds = unsafe { fma_loop::<CHAINS>(STEPS) };
    2.0 * (LANES * CHAINS * STEPS) as f64 / seconds / 1e9
}

/// # Safety
/// AVX-512F is present.
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop<const CHAINS: usize>(steps: usize) -> f64 {
    let mut acc = [_mm512_set1_ps(0.5); CHAINS];
    let (m, c) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let t = std::time::Instant::now();
    for _ in 0..steps {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, m, c);
        }
    }
    let seconds = t.elapsed().as_secs_f64();
    // Keep the chains alive.
    let sum: f32 = acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum();
    std::hint::black_box(sum);
    seconds
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104729) % 1999) as f32 / 1999.0 - 0.5) * 2.0)
            .collect()
    }

    #[test]
    fn dense_tiles_are_bit_identical_to_matrixmultiply() {
        if !available() {
            return;
        }
        for (m, k, n) in [
            (16, 32, 16384),
            (32, 64, 512),
            (32, 64, 16),
            (64, 32, 16),
            (9, 5, 48),
        ] {
            let a = values(m * k, 1);
            let b = values(k * n, 2);
            let mut want = vec![0f32; m * n];
            super::super::kernels::gemm(
                m,
                k,
                n,
                super::super::kernels::Mat::rows(&a, k),
                super::super::kernels::Mat::rows(&b, n),
                0.0,
                &mut want,
                n,
            );
            let mut got = vec![f32::NAN; m * n];
            // SAFETY: AVX-512F detected; n % 16 == 0; extents as sized above.
            unsafe { dense(m, k, n, &a, b.as_ptr(), n, got.as_mut_ptr(), n) };
            assert!(
                want.iter()
                    .zip(&got)
                    .all(|(w, g)| w.to_bits() == g.to_bits()),
                "{m}×{k}×{n}"
            );
        }
    }

    #[test]
    fn small_tiles_are_bit_identical_to_the_avx2_kernel() {
        if !available() {
            return;
        }
        for (m, k, n) in [
            (16, 16, 16),
            (64, 16, 64),
            (256, 18, 16),
            (7, 9, 30),
            (5, 12, 48),
        ] {
            let lda = k + 1;
            let a = values(m * lda, 3);
            let b = Packed::from_linear(&values(n * k, 4), n, k);
            if !b.np().is_multiple_of(LANES) {
                continue;
            }
            for accumulate in [false, true] {
                let ldc = n + 2;
                let mut want = values(m * ldc, 5);
                let mut got = want.clone();
                super::super::kernels::small_gemm_avx2_for_tests(
                    m, &a, lda, &b, &mut want, ldc, accumulate,
                );
                // SAFETY: AVX-512F detected; np % 16 checked; extents as sized above.
                unsafe { small_gemm(m, a.as_ptr(), lda, &b, got.as_mut_ptr(), ldc, accumulate) };
                assert!(
                    want.iter()
                        .zip(&got)
                        .all(|(w, g)| w.to_bits() == g.to_bits()),
                    "{m}×{k}×{n} accumulate {accumulate}"
                );
            }
        }
    }
}
