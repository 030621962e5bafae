//! Local 3D Fourier neural operator (DESIGN.md §4): lifting to width W, L Fourier layers
//! (spectral convolution over the lowest modes + pointwise linear path, exact GELU between),
//! projection MLP to (u, v, w). The PyTorch reference of the same architecture is
//! `train/fno.py`; the file format is in docs/model-format.md.
//!
//! Layouts: a patch is (nz, ny, nx, C) f32 in C order, channel last, as in the features file;
//! a batch is (B, nz, ny, nx, C); the output is (…, 3) in the same order.

#[cfg(target_arch = "x86_64")]
mod avx512;
pub mod config;
mod forward;
mod kernels;
pub mod model;
pub mod plan;

pub use config::{BaseProfile, FnoConfig, KeptModes, Modes, OutputNorm};
pub use forward::{GROUP, Workspace};
pub use model::{
    Fno, SpectralPrecision, TensorSpec, parameter_count, random_tensors, save_model, tensor_specs,
};

/// FLOPs of one forward pass on a patch of `shape` as this implementation computes it
/// (multiply and add counted separately; activations and transposes not counted).
pub fn flops_per_patch(cfg: &FnoConfig, shape: [usize; 3]) -> f64 {
    let [nz, ny, nx] = shape;
    let n = (nz * ny * nx) as f64;
    let k = cfg.kept_modes(shape);
    let (w, c, p, o) = (
        cfg.width as f64,
        cfg.in_channels as f64,
        cfg.projection_hidden as f64,
        cfg.out_channels as f64,
    );
    let (mx, kz, ky) = (k.x as f64, k.z() as f64, k.y() as f64);
    let (nzf, nyf, nxf) = (nz as f64, ny as f64, nx as f64);
    let plane = nyf * w;
    // Multiply-accumulates per Fourier layer, stage by stage (see forward.rs).
    let x_fwd = 2.0 * mx * nxf * nzf * plane;
    let z_fwd = mx * (2.0 * kz) * (2.0 * nzf) * plane;
    let y_fwd = mx * kz * (2.0 * ky) * (2.0 * nyf) * w;
    let mixing = mx * kz * ky * w * w * 4.0;
    let pointwise = n * w * w;
    let per_layer = 2.0 * (x_fwd + z_fwd + y_fwd) + mixing + pointwise;
    let macs = n * c * w + cfg.n_layers as f64 * per_layer + n * (w * p + p * o);
    2.0 * macs
}

/// This machine's arithmetic peak on all threads of the pool, GFLOP/s: one register-only
/// 512-bit FMA loop per thread at once (None without AVX-512, where the GEMM peak has to do).
pub fn fma_peak_gflops() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        use rayon::prelude::*;
        if avx512::available() {
            let threads = rayon::current_num_threads();
            let rates: Vec<f64> = (0..threads)
                .into_par_iter()
                .map(|_| avx512::fma_peak_gflops())
                .collect();
            return Some(rates.iter().sum());
        }
    }
    None
}

/// C (m × n) = A (m × k) · B (k × n), all row-major: the GEMM the forward pass is built on,
/// exposed so benchmarks can measure this machine's peak with the same code.
pub fn kernels_gemm(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    kernels::gemm(
        m,
        k,
        n,
        kernels::Mat::rows(a, k),
        kernels::Mat::rows(b, n),
        0.0,
        c,
        n,
    );
}
