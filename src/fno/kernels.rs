//! Numerical building blocks of the forward pass: bounds-checked GEMM wrappers around
//! `matrixmultiply` (which picks AVX2/AVX-512 kernels at run time), exact-erf GELU and the
//! complex channel mixing of the spectral convolution.

use rayon::prelude::*;

/// Extent check for a strided (rows × cols) matrix inside a slice; GEMM is given raw pointers,
/// so every call proves here that it stays in bounds.
fn fits(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

/// A strided read-only matrix view.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    pub fn rows(data: &'a [f32], rs: usize) -> Self {
        Mat { data, rs, cs: 1 }
    }
    /// The transpose of a row-major (cols × rows) matrix, e.g. a PyTorch Linear weight.
    pub fn transposed(data: &'a [f32], rows: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: rows,
        }
    }
}

/// C (m × n, row stride `rsc`, unit column stride) = A·B + beta·C.
#[expect(
    clippy::too_many_arguments,
    reason = "BLAS-shaped: sizes, operands, beta, output"
)]
pub fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, beta: f32, c: &mut [f32], rsc: usize) {
    assert!(
        fits(a.data.len(), m, k, a.rs, a.cs),
        "gemm: A out of bounds"
    );
    assert!(
        fits(b.data.len(), k, n, b.rs, b.cs),
        "gemm: B out of bounds"
    );
    assert!(fits(c.len(), m, n, rsc, 1), "gemm: C out of bounds");
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the three extents were checked against their slices just above, and C is
    // borrowed mutably so nothing else aliases it.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            1,
        );
    }
}

/// A mutable buffer handed to parallel tasks that each write a disjoint part of it (columns of
/// a GEMM output, one mode's range of a spectrum); every user states why its parts are disjoint.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut(*mut f32);
// SAFETY: users guarantee that concurrent tasks write disjoint elements.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}
impl SharedOut {
    pub fn new(buf: &mut [f32]) -> Self {
        SharedOut(buf.as_mut_ptr())
    }
    pub fn get(self) -> *mut f32 {
        self.0
    }
}

/// C (m × n) = A (m × k, row-major) · B (k × n, row-major) + beta·C for short, very wide
/// products (the x-axis transforms: m, k ≤ 2·45, n ≈ 10⁵), split across threads by columns.
pub fn gemm_wide(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    assert!(
        a.len() >= m * k && b.len() >= k * n && c.len() >= m * n,
        "gemm_wide: bounds"
    );
    // Wide enough per task to amortize packing A, narrow enough to balance two or more cores.
    const CHUNK: usize = 1536;
    let tasks = n.div_ceil(CHUNK);
    let out = SharedOut::new(c);
    let tiles = avx512_dense(n, beta);
    (0..tasks).into_par_iter().for_each(|t| {
        let c0 = t * CHUNK;
        let w = CHUNK.min(n - c0);
        #[cfg(target_arch = "x86_64")]
        if tiles {
            // SAFETY: AVX-512F detected and n (so every chunk, CHUNK being a multiple of 16)
            // a multiple of 16; bounds and disjointness as below.
            unsafe {
                super::avx512::dense(m, k, w, a, b.as_ptr().add(c0), n, out.get().add(c0), n);
            }
            return;
        }
        // SAFETY: bounds checked above; task t writes only columns c0..c0+w of C, so the
        // tasks' writes are disjoint.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                w,
                1.0,
                a.as_ptr(),
                k as isize,
                1,
                b.as_ptr().add(c0),
                n as isize,
                1,
                beta,
                out.get().add(c0),
                n as isize,
                1,
            );
        }
    });
}

/// The same small A (m × k) times each contiguous B block (k × n) into each C block (m × n),
/// blocks spread across threads.
pub fn gemm_batched(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    let blocks = c.len() / (m * n);
    assert!(
        b.len() >= blocks * k * n && c.len() == blocks * m * n,
        "gemm_batched: bounds"
    );
    assert!(a.len() >= m * k, "gemm_batched: A out of bounds");
    let tiles = avx512_dense(n, 0.0);
    c.par_chunks_mut(m * n)
        .zip(b.par_chunks(k * n))
        .for_each(|(cb, bb)| {
            #[cfg(target_arch = "x86_64")]
            if tiles {
                // SAFETY: AVX-512F detected, n % 16 == 0; each block is k × n and m × n.
                unsafe { super::avx512::dense(m, k, n, a, bb.as_ptr(), n, cb.as_mut_ptr(), n) };
                return;
            }
            gemm(m, k, n, Mat::rows(a, k), Mat::rows(bb, n), 0.0, cb, n)
        });
}

/// Whether the DFT products take the AVX-512 tiles: the CPU has them, the width is whole
/// registers and nothing is accumulated into C (`GEOWIND_FNO_AVX512=0` turns them off, for
/// side-by-side measurements).
fn avx512_dense(n: usize, beta: f32) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        beta == 0.0 && n.is_multiple_of(16) && avx512_enabled()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (n, beta);
        false
    }
}

/// AVX-512 present and not switched off by `GEOWIND_FNO_AVX512=0` (read once).
#[cfg(target_arch = "x86_64")]
fn avx512_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        super::avx512::available() && std::env::var("GEOWIND_FNO_AVX512").as_deref() != Ok("0")
    })
}

/// The right-hand matrix of [`small_gemm`]: (k × n) row-major with each row padded with zeros
/// to `np` columns, a multiple of [`LANES`], so every column block is whole vectors.
pub struct Packed {
    pub k: usize,
    pub n: usize,
    np: usize,
    data: Vec<f32>,
}

/// Vector lanes of a [`small_gemm`] column block (one AVX2 register).
const LANES: usize = 8;

impl Packed {
    /// Bᵀ of a row-major (n × k) matrix, e.g. a PyTorch Linear weight with n outputs and k
    /// inputs, so that x·B is the layer applied to a row x.
    pub fn from_linear(w: &[f32], n: usize, k: usize) -> Packed {
        assert_eq!(w.len(), n * k, "Packed::from_linear: weight size");
        let np = n.div_ceil(LANES) * LANES;
        let mut data = vec![0f32; k * np];
        for o in 0..n {
            for i in 0..k {
                data[i * np + o] = w[o * k + i];
            }
        }
        Packed { k, n, np, data }
    }
    /// Row length after padding (a multiple of 8).
    pub(super) fn np(&self) -> usize {
        self.np
    }
    /// The padded (k × np) rows.
    pub(super) fn data(&self) -> &[f32] {
        &self.data
    }
}

/// Portable fallback: rows 0..R, vector columns v0..v0+V of C = A·B (+ C) with R·V
/// accumulators, one broadcast of A and V vector loads of B per k.
#[inline(always)]
fn small_block<const R: usize, const V: usize>(
    a: &[f32],
    lda: usize,
    b: &Packed,
    v0: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let k = b.k;
    let mut acc = [[[0f32; LANES]; V]; R];
    let rows: [&[f32]; R] = std::array::from_fn(|r| &a[r * lda..r * lda + k]);
    let col0 = v0 * LANES;
    for kk in 0..k {
        let brow = &b.data[kk * b.np + col0..kk * b.np + col0 + V * LANES];
        for (acc_r, row) in acc.iter_mut().zip(&rows) {
            let av = row[kk];
            for (acc_v, bv) in acc_r.iter_mut().zip(brow.chunks_exact(LANES)) {
                for (x, &bl) in acc_v.iter_mut().zip(bv) {
                    *x += av * bl;
                }
            }
        }
    }
    let valid = (b.n - col0).min(V * LANES);
    for (r, acc_r) in acc.iter().enumerate() {
        let crow = &mut c[r * ldc + col0..r * ldc + col0 + valid];
        for (j, cv) in crow.iter_mut().enumerate() {
            let x = acc_r[j / LANES][j % LANES];
            *cv = if accumulate { *cv + x } else { x };
        }
    }
}

#[inline(always)]
fn small_rows<const R: usize>(
    a: &[f32],
    lda: usize,
    b: &Packed,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    vectors: usize,
) {
    let mut v0 = 0;
    while v0 + 3 <= vectors {
        small_block::<R, 3>(a, lda, b, v0, c, ldc, accumulate);
        v0 += 3;
    }
    match vectors - v0 {
        2 => small_block::<R, 2>(a, lda, b, v0, c, ldc, accumulate),
        1 => small_block::<R, 1>(a, lda, b, v0, c, ldc, accumulate),
        _ => {}
    }
}

#[inline(always)]
fn small_gemm_generic(
    m: usize,
    a: &[f32],
    lda: usize,
    b: &Packed,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let vectors = b.np / LANES;
    let mut r = 0;
    while r + 4 <= m {
        small_rows::<4>(
            &a[r * lda..],
            lda,
            b,
            &mut c[r * ldc..],
            ldc,
            accumulate,
            vectors,
        );
        r += 4;
    }
    while r < m {
        small_rows::<1>(
            &a[r * lda..],
            lda,
            b,
            &mut c[r * ldc..],
            ldc,
            accumulate,
            vectors,
        );
        r += 1;
    }
}

/// [`small_block`] in AVX2/FMA registers: R·V accumulators of 8 lanes.
///
/// # Safety
/// The CPU has AVX2 and FMA; rows r < R of A hold b.k values at `a + r·lda`; rows of C hold
/// `valid` = min(b.n − 8·v0, 8·V) values from `c + r·ldc + 8·v0`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn small_block_avx2<const R: usize, const V: usize>(
    a: *const f32,
    lda: usize,
    b: &Packed,
    v0: usize,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    use std::arch::x86_64::*;
    let col0 = v0 * LANES;
    let mut acc = [[_mm256_setzero_ps(); V]; R];
    // SAFETY (loads): kk < b.k and col0 + 8·V ≤ b.np keep B reads inside b.data; A per the
    // function's contract.
    unsafe {
        let bp = b.data.as_ptr().add(col0);
        for kk in 0..b.k {
            let row = bp.add(kk * b.np);
            let mut bv = [_mm256_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm256_loadu_ps(row.add(v * LANES));
            }
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*a.add(r * lda + kk));
                for v in 0..V {
                    acc_r[v] = _mm256_fmadd_ps(av, bv[v], acc_r[v]);
                }
            }
        }
        let valid = (b.n - col0).min(V * LANES);
        for (r, acc_r) in acc.iter().enumerate() {
            let cr = c.add(r * ldc + col0);
            if valid == V * LANES && !accumulate {
                for (v, x) in acc_r.iter().enumerate() {
                    _mm256_storeu_ps(cr.add(v * LANES), *x);
                }
            } else {
                let mut tmp = [0f32; 3 * LANES];
                for (v, x) in acc_r.iter().enumerate() {
                    _mm256_storeu_ps(tmp.as_mut_ptr().add(v * LANES), *x);
                }
                for (j, &t) in tmp.iter().enumerate().take(valid) {
                    let p = cr.add(j);
                    *p = if accumulate { *p + t } else { t };
                }
            }
        }
    }
}

/// # Safety
/// As [`small_block_avx2`], for rows of all vector columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn small_rows_avx2<const R: usize>(
    a: *const f32,
    lda: usize,
    b: &Packed,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    let vectors = b.np / LANES;
    let mut v0 = 0;
    // SAFETY: forwarded contract; every block stays inside the vector columns.
    unsafe {
        while v0 + 3 <= vectors {
            small_block_avx2::<R, 3>(a, lda, b, v0, c, ldc, accumulate);
            v0 += 3;
        }
        match vectors - v0 {
            2 => small_block_avx2::<R, 2>(a, lda, b, v0, c, ldc, accumulate),
            1 => small_block_avx2::<R, 1>(a, lda, b, v0, c, ldc, accumulate),
            _ => {}
        }
    }
}

/// # Safety
/// The CPU has AVX2 and FMA; A and C are checked to hold m rows (see [`small_gemm`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn small_gemm_avx2(
    m: usize,
    a: &[f32],
    lda: usize,
    b: &Packed,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let (ap, cp) = (a.as_ptr(), c.as_mut_ptr());
    let mut r = 0;
    // SAFETY: rows r..r+4 (or r) are < m, inside A and C by the caller's checks.
    unsafe {
        while r + 4 <= m {
            small_rows_avx2::<4>(ap.add(r * lda), lda, b, cp.add(r * ldc), ldc, accumulate);
            r += 4;
        }
        while r < m {
            small_rows_avx2::<1>(ap.add(r * lda), lda, b, cp.add(r * ldc), ldc, accumulate);
            r += 1;
        }
    }
}

/// C (m × b.n, row stride `ldc`) = A (m × b.k, row stride `lda`) · B, plus C when `accumulate`:
/// the GEMM of the pointwise layers (k, n = the latent width or the projection's hidden
/// width, a few dozen), where a general GEMM spends most of its time packing. Each output
/// element is a plain k-ordered sum, as in a textbook product.
pub fn small_gemm(
    m: usize,
    a: &[f32],
    lda: usize,
    b: &Packed,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    if m == 0 || b.n == 0 {
        return;
    }
    assert!(
        b.k <= lda && a.len() >= (m - 1) * lda + b.k,
        "small_gemm: A out of bounds"
    );
    assert!(
        b.n <= ldc && c.len() >= (m - 1) * ldc + b.n,
        "small_gemm: C out of bounds"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if b.np.is_multiple_of(16) && avx512_enabled() {
            // SAFETY: AVX-512F detected, np whole registers; the extents were checked above.
            return unsafe {
                super::avx512::small_gemm(m, a.as_ptr(), lda, b, c.as_mut_ptr(), ldc, accumulate)
            };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the features were just detected; the extents were checked above.
            return unsafe { small_gemm_avx2(m, a, lda, b, c, ldc, accumulate) };
        }
    }
    small_gemm_generic(m, a, lda, b, c, ldc, accumulate)
}

/// The AVX2 kernel alone (the generic one without AVX2), as the AVX-512 tiles' reference.
#[cfg(test)]
pub(super) fn small_gemm_avx2_for_tests(
    m: usize,
    a: &[f32],
    lda: usize,
    b: &Packed,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: features detected; the test sizes its buffers for m rows.
        return unsafe { small_gemm_avx2(m, a, lda, b, c, ldc, accumulate) };
    }
    small_gemm_generic(m, a, lda, b, c, ldc, accumulate)
}

/// Run `f` with AVX-512 or AVX2+FMA code generation where the CPU has it (the default x86-64 target only
/// assumes SSE2); the scalar code below is written so LLVM vectorizes it either way.
/// `$fused`, when given, is the body for the FMA builds (explicitly fused steps).
macro_rules! multiversion {
    ($name:ident, $generic:ident, ($($arg:ident : $ty:ty),*)) => {
        multiversion!($name, $generic, $generic, ($($arg: $ty),*));
    };
    ($name:ident, $generic:ident, $fused:ident, ($($arg:ident : $ty:ty),*)) => {
        pub fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn wide($($arg: $ty),*) {
                    $fused($($arg),*)
                }
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn widest($($arg: $ty),*) {
                    $fused($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the feature was just detected on this CPU.
                    return unsafe { widest($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the features were just detected on this CPU.
                    return unsafe { wide($($arg),*) };
                }
            }
            $generic($($arg),*)
        }
    };
}

/// p·x + c, with one rounding (`FUSED`, only in code compiled with FMA, where it is one
/// instruction) or two.
#[inline(always)]
fn mul_add<const FUSED: bool>(p: f32, x: f32, c: f32) -> f32 {
    if FUSED { p.mul_add(x, c) } else { p * x + c }
}

/// erf in f32 as the odd/even rational minimax fit used by Eigen and XLA
/// (`generic_fast_erf_float`): x clamped to ±4 (beyond which erf is ±1 in f32), then
/// x·P(x²)/Q(x²) with degrees 6 and 4 in x², exactly ±1 from |x| = 3.9 on. Exp-free, and the
/// select vectorizes: ten multiply–adds and one division per element, a few 1e-7 of error
/// (`erf_matches_f64_reference`). The multiply–adds are fused where `FUSED` (the FMA builds:
/// one instruction and one rounding each instead of two).
#[inline(always)]
fn erf<const FUSED: bool>(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let step = mul_add::<FUSED>;
    let mut p = -2.726_142_3e-10_f32;
    p = step(p, x2, 2.770_681_4e-8);
    p = step(p, x2, -2.101_024e-6);
    p = step(p, x2, -5.692_506_4e-5);
    p = step(p, x2, -7.349_906_3e-4);
    p = step(p, x2, -2.954_600_1e-3);
    p = step(p, x2, -1.609_603_3e-2);
    let mut q = -1.456_607_2e-5_f32;
    q = step(q, x2, -2.133_740_6e-4);
    q = step(q, x2, -1.682_827e-3);
    q = step(q, x2, -7.373_329_2e-3);
    q = step(q, x2, -1.426_473_9e-2);
    // From |x| = 3.9 on, 1 − erf(x) < 3e-8 and erf(x) rounds to ±1 exactly.
    if x.abs() >= 3.9 {
        1f32.copysign(x)
    } else {
        x * p / q
    }
}

/// GELU with the exact erf form (PyTorch's default, not the tanh approximation).
#[inline(always)]
fn gelu<const FUSED: bool>(x: f32) -> f32 {
    0.5 * x * (1.0 + erf::<FUSED>(x * std::f32::consts::FRAC_1_SQRT_2))
}

#[inline(always)]
fn bias_gelu_rows_generic(v: &mut [f32], bias: &[f32], activate: bool) {
    bias_gelu_rows_in::<false>(v, bias, activate)
}

/// [`bias_gelu_rows_generic`] with the erf steps fused, for the FMA builds.
#[inline(always)]
fn bias_gelu_rows_fused(v: &mut [f32], bias: &[f32], activate: bool) {
    bias_gelu_rows_in::<true>(v, bias, activate)
}

#[inline(always)]
fn bias_gelu_rows_in<const FUSED: bool>(v: &mut [f32], bias: &[f32], activate: bool) {
    for row in v.chunks_exact_mut(bias.len()) {
        for (x, b) in row.iter_mut().zip(bias) {
            *x += b;
        }
    }
    // GELU over the flat chunk rather than per row, so no short row tails fall out of the
    // vectorized loop.
    if activate {
        for x in v.iter_mut() {
            *x = gelu::<FUSED>(*x);
        }
    }
}
multiversion!(bias_gelu_rows_simd, bias_gelu_rows_generic, bias_gelu_rows_fused, (v: &mut [f32], bias: &[f32], activate: bool));

#[inline(always)]
fn combine_block<const B: usize>(out: &mut [f32], coefs: &[f32], src: &[f32], stride: usize) {
    let mut acc = [0f32; B];
    for (j, &cj) in coefs.iter().enumerate() {
        let row: &[f32; B] = src[j * stride..j * stride + B].try_into().unwrap();
        for (a, &v) in acc.iter_mut().zip(row) {
            *a += cj * v;
        }
    }
    for (o, a) in out[..B].iter_mut().zip(acc) {
        *o += a;
    }
}

#[inline(always)]
fn combine_rows_generic(out: &mut [f32], coefs: &[f32], src: &[f32], stride: usize) {
    const BLOCK: usize = 32;
    let mut start = 0;
    // Whole blocks keep their accumulators in registers across the coefficients.
    while start + BLOCK <= out.len() {
        combine_block::<BLOCK>(&mut out[start..], coefs, &src[start..], stride);
        start += BLOCK;
    }
    while start < out.len() {
        combine_block::<1>(&mut out[start..], coefs, &src[start..], stride);
        start += 1;
    }
}
multiversion!(combine_rows_simd, combine_rows_generic, (out: &mut [f32], coefs: &[f32], src: &[f32], stride: usize));

/// out += Σ_j coefs[j] · src[j·stride ..][..out.len()]: one output row of a short, very wide
/// product (the x-axis inverse transform for one x), the sum formed first and added once.
pub fn combine_rows(out: &mut [f32], coefs: &[f32], src: &[f32], stride: usize) {
    if let Some(last) = coefs.len().checked_sub(1) {
        assert!(
            src.len() >= last * stride + out.len(),
            "combine_rows: bounds"
        );
    }
    combine_rows_simd(out, coefs, src, stride)
}

/// Accumulate outputs o0..o0+B of one mode in a B-wide register block across all inputs,
/// so the accumulators stay in registers instead of round-tripping through memory per input.
#[inline(always)]
#[expect(
    clippy::too_many_arguments,
    reason = "inlined helper of mix_mode_generic"
)]
fn mix_block<const B: usize>(
    xr: &[f32],
    xi: &[f32],
    wr: &[f32],
    wim: &[f32],
    wo_n: usize,
    o0: usize,
    or: &mut [f32],
    oi: &mut [f32],
) {
    let mut ar = [0f32; B];
    let mut ai = [0f32; B];
    for i in 0..xr.len() {
        let (a, b) = (xr[i], xi[i]);
        let r: &[f32; B] = wr[i * wo_n + o0..][..B].try_into().unwrap();
        let m: &[f32; B] = wim[i * wo_n + o0..][..B].try_into().unwrap();
        for j in 0..B {
            ar[j] += a * r[j] - b * m[j];
            ai[j] += a * m[j] + b * r[j];
        }
    }
    or[o0..o0 + B].copy_from_slice(&ar);
    oi[o0..o0 + B].copy_from_slice(&ai);
}

/// out = wᵀ·x for one mode: x is (re[W_in], im[W_in]), w is (re[W_in × W_out],
/// im[W_in × W_out]), out is (re[W_out], im[W_out]).
#[inline(always)]
fn mix_mode_generic(x: &[f32], w: &[f32], out: &mut [f32]) {
    let wi_n = x.len() / 2;
    let wo_n = out.len() / 2;
    let (xr, xi) = x.split_at(wi_n);
    let (wr, wim) = w.split_at(wi_n * wo_n);
    let (or, oi) = out.split_at_mut(wo_n);
    let mut o0 = 0;
    while o0 + 32 <= wo_n {
        mix_block::<32>(xr, xi, wr, wim, wo_n, o0, or, oi);
        o0 += 32;
    }
    while o0 + 8 <= wo_n {
        mix_block::<8>(xr, xi, wr, wim, wo_n, o0, or, oi);
        o0 += 8;
    }
    while o0 < wo_n {
        mix_block::<1>(xr, xi, wr, wim, wo_n, o0, or, oi);
        o0 += 1;
    }
}
multiversion!(mix_mode, mix_mode_generic, (x: &[f32], w: &[f32], out: &mut [f32]));

/// [`mix_mode`] with f16 weights, widened in registers. Returns false (doing nothing) on CPUs
/// without AVX2/FMA/F16C, where the caller widens into a buffer instead.
pub fn mix_mode_f16(x: &[f32], w: &[half::f16], out: &mut [f32]) -> bool {
    assert_eq!(
        w.len(),
        x.len() * out.len() / 2,
        "mix_mode_f16: weight size"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("f16c")
        {
            use half::slice::HalfFloatSliceExt;
            // SAFETY: features detected just above; sizes asserted above.
            unsafe { mix_mode_f16_avx2(x, w.reinterpret_cast(), out) };
            return true;
        }
    }
    false
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn mix_mode_f16_avx2(x: &[f32], w: &[u16], out: &mut [f32]) {
    use std::arch::x86_64::*;
    let wi_n = x.len() / 2;
    let wo_n = out.len() / 2;
    let (xr, xi) = x.split_at(wi_n);
    let im = wi_n * wo_n;
    let wp = w.as_ptr();
    // SAFETY (all loads): i < wi_n and o0 + 8 <= wo_n keep every 8-lane load inside the real
    // plane w[..im] or the imaginary plane w[im..2·im]; stores stay inside out[..2·wo_n].
    let load =
        |off: usize| unsafe { _mm256_cvtph_ps(_mm_loadu_si128(wp.add(off) as *const __m128i)) };
    let mut o0 = 0;
    while o0 + 8 <= wo_n {
        // Two accumulator pairs (even and odd inputs) halve the FMA dependency chains.
        let (mut ar0, mut ai0) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let (mut ar1, mut ai1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        while i + 2 <= wi_n {
            let (a0, b0) = (_mm256_set1_ps(xr[i]), _mm256_set1_ps(xi[i]));
            let (r0, m0) = (load(i * wo_n + o0), load(im + i * wo_n + o0));
            let (a1, b1) = (_mm256_set1_ps(xr[i + 1]), _mm256_set1_ps(xi[i + 1]));
            let (r1, m1) = (load((i + 1) * wo_n + o0), load(im + (i + 1) * wo_n + o0));
            ar0 = _mm256_fnmadd_ps(b0, m0, _mm256_fmadd_ps(a0, r0, ar0));
            ai0 = _mm256_fmadd_ps(b0, r0, _mm256_fmadd_ps(a0, m0, ai0));
            ar1 = _mm256_fnmadd_ps(b1, m1, _mm256_fmadd_ps(a1, r1, ar1));
            ai1 = _mm256_fmadd_ps(b1, r1, _mm256_fmadd_ps(a1, m1, ai1));
            i += 2;
        }
        if i < wi_n {
            let (a0, b0) = (_mm256_set1_ps(xr[i]), _mm256_set1_ps(xi[i]));
            let (r0, m0) = (load(i * wo_n + o0), load(im + i * wo_n + o0));
            ar0 = _mm256_fnmadd_ps(b0, m0, _mm256_fmadd_ps(a0, r0, ar0));
            ai0 = _mm256_fmadd_ps(b0, r0, _mm256_fmadd_ps(a0, m0, ai0));
        }
        unsafe {
            _mm256_storeu_ps(out.as_mut_ptr().add(o0), _mm256_add_ps(ar0, ar1));
            _mm256_storeu_ps(out.as_mut_ptr().add(wo_n + o0), _mm256_add_ps(ai0, ai1));
        }
        o0 += 8;
    }
    for o in o0..wo_n {
        let (mut sr, mut si) = (0f32, 0f32);
        for i in 0..wi_n {
            let r = half::f16::from_bits(w[i * wo_n + o]).to_f32();
            let m = half::f16::from_bits(w[im + i * wo_n + o]).to_f32();
            sr += xr[i] * r - xi[i] * m;
            si += xr[i] * m + xi[i] * r;
        }
        out[o] = sr;
        out[wo_n + o] = si;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_f64_reference() {
        // Reference: erf by its Maclaurin series in f64 (converges fast for |x| ≤ 3).
        fn erf_series(x: f64) -> f64 {
            let (mut term, mut sum) = (x, x);
            for n in 1..200 {
                term *= -x * x / n as f64;
                sum += term / (2 * n + 1) as f64;
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        }
        // Both variants: two roundings per polynomial step (the plain build) and one (FMA).
        fn check<const FUSED: bool>(erf_series: fn(f64) -> f64) {
            let mut worst = 0f64;
            for i in -3000..=3000 {
                let x = i as f64 / 1000.0;
                worst = worst.max((erf::<FUSED>(x as f32) as f64 - erf_series(x)).abs());
            }
            assert!(worst < 3e-7, "fused {FUSED}: worst abs error {worst}");
            assert_eq!(erf::<FUSED>(10.0), 1.0);
            assert_eq!(erf::<FUSED>(-10.0), -1.0);
            assert_eq!(gelu::<FUSED>(0.0), 0.0);
            assert!((gelu::<FUSED>(-20.0)).abs() < 1e-30);
        }
        check::<false>(erf_series);
        check::<true>(erf_series);
    }

    #[test]
    fn mixing_is_a_complex_matrix_vector_product() {
        // x = (1+2i, 3-1i), w = [[1, i], [2, -1+i]] (in × out).
        let x = [1.0, 3.0, 2.0, -1.0];
        let w = [1.0, 0.0, 2.0, -1.0, 0.0, 1.0, 0.0, 1.0];
        let mut out = [0f32; 4];
        mix_mode(&x, &w, &mut out);
        // out0 = (1+2i)·1 + (3-i)·2 = 7; out1 = (1+2i)·i + (3-i)(-1+i) = -2+i + (-2+4i) = -4+5i
        assert_eq!(out, [7.0, -4.0, 0.0, 5.0]);
    }

    #[test]
    fn wide_gemm_matches_plain() {
        let (m, k, n) = (3, 5, 4000);
        let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 - 3.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 13) % 11) as f32 * 0.25).collect();
        let mut c1 = vec![1f32; m * n];
        let mut c2 = c1.clone();
        gemm_wide(m, k, n, &a, &b, 1.0, &mut c1);
        gemm(m, k, n, Mat::rows(&a, k), Mat::rows(&b, n), 1.0, &mut c2, n);
        assert_eq!(c1, c2);
    }

    #[test]
    fn small_gemm_matches_plain() {
        for (m, k, n) in [(1, 1, 1), (7, 17, 24), (9, 24, 96), (5, 96, 3), (13, 4, 20)] {
            let lda = k + 2;
            let a: Vec<f32> = (0..m * lda)
                .map(|i| ((i * 7) % 13) as f32 * 0.1 - 0.6)
                .collect();
            let w: Vec<f32> = (0..n * k)
                .map(|i| ((i * 11) % 17) as f32 * 0.05 - 0.4)
                .collect();
            let b = Packed::from_linear(&w, n, k);
            // The dispatched kernel (AVX2/FMA here) and the portable fallback.
            type Kernel = fn(usize, &[f32], usize, &Packed, &mut [f32], usize, bool);
            let kernels: [Kernel; 2] = [small_gemm, small_gemm_generic];
            for (kernel, accumulate) in kernels.into_iter().flat_map(|k| [(k, false), (k, true)]) {
                let mut c = vec![0.5f32; m * (n + 1)];
                kernel(m, &a, lda, &b, &mut c, n + 1, accumulate);
                for r in 0..m {
                    for o in 0..n {
                        let want: f64 = (0..k)
                            .map(|i| a[r * lda + i] as f64 * w[o * k + i] as f64)
                            .sum::<f64>()
                            + if accumulate { 0.5 } else { 0.0 };
                        let got = c[r * (n + 1) + o] as f64;
                        assert!(
                            (got - want).abs() < 1e-5,
                            "{m}x{k}x{n} ({r},{o}): {got} vs {want}"
                        );
                    }
                    assert_eq!(c[r * (n + 1) + n], 0.5, "padding column untouched");
                }
            }
        }
    }

    #[test]
    fn f16_mixing_matches_f32_mixing() {
        let (wi, wo) = (7, 21); // odd sizes exercise the unrolled, remainder and tail paths
        let x: Vec<f32> = (0..2 * wi).map(|i| (i as f32 * 0.37).sin()).collect();
        let w16: Vec<half::f16> = (0..2 * wi * wo)
            .map(|i| half::f16::from_f32((i as f32 * 0.11).cos()))
            .collect();
        let w32: Vec<f32> = w16.iter().map(|v| v.to_f32()).collect();
        let mut want = vec![0f32; 2 * wo];
        mix_mode(&x, &w32, &mut want);
        let mut got = vec![0f32; 2 * wo];
        if mix_mode_f16(&x, &w16, &mut got) {
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{g} vs {w}");
            }
        }
    }
}
