//! Forward-pass time per patch with random weights: the paper config (W=60, 12 modes, L=4,
//! 45³) and the smaller ship candidate (W=32, 8 modes, 32³). `train/bench_fno.py` puts the
//! same configs next to PyTorch.

use criterion::{Criterion, criterion_group, criterion_main};
use geowind::fno::{Fno, FnoConfig, Modes, SpectralPrecision, Workspace, config::CONFIG_FORMAT};
use std::hint::black_box;

fn config(width: usize, modes: usize, patch: usize) -> FnoConfig {
    FnoConfig {
        format: CONFIG_FORMAT.into(),
        features_version: geowind::features::FEATURES_VERSION.into(),
        in_channels: geowind::features::N_CHANNELS,
        out_channels: 3,
        width,
        modes: Modes {
            z: modes,
            y: modes,
            x: modes,
        },
        n_layers: 4,
        projection_hidden: 128,
        patch: [patch; 3],
        output_norm: None,
        base_profile: None,
        extra_inputs: Vec::new(),
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("fno_forward");
    group.sample_size(10);
    for (name, w, m, p) in [
        ("paper_w60_m12_45", 60, 12, 45),
        ("ship_w32_m8_32", 32, 8, 32),
    ] {
        let cfg = config(w, m, p);
        let model = Fno::random(cfg.clone(), 1, SpectralPrecision::F32);
        let n = p * p * p;
        let input: Vec<f32> = (0..n * cfg.in_channels)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        let mut out = vec![0f32; n * 3];
        let mut ws = Workspace::default();
        group.bench_function(name, |b| {
            b.iter(|| {
                model
                    .forward_into(black_box(&input), [p; 3], &mut out, &mut ws)
                    .unwrap()
            })
        });
    }
    group.finish();
}

/// The design choice behind the x stage, on one thread: the paper patch's 45-point rows of
/// W = 60 channels (121,500 real rows) to 12 kept bins, as a truncated-DFT GEMM versus rustfft
/// (two real rows packed per complex FFT, all 45 bins computed; the transposes an FFT needs in
/// this layout are not even counted).
fn x_stage(c: &mut Criterion) {
    use rustfft::{FftPlanner, num_complex::Complex32};
    let (nx, kept, cols) = (45, 12, 45 * 45 * 60);
    let mut group = c.benchmark_group("x_stage_45_to_12");
    group.sample_size(10);
    let dft: Vec<f32> = (0..2 * kept * nx).map(|i| (i as f32 * 0.1).cos()).collect();
    let data: Vec<f32> = (0..nx * cols).map(|i| (i % 97) as f32 * 0.01).collect();
    let mut out = vec![0f32; 2 * kept * cols];
    group.bench_function("truncated_dft_gemm", |b| {
        b.iter(|| geowind::fno::kernels_gemm(2 * kept, nx, cols, &dft, black_box(&data), &mut out))
    });
    let fft = FftPlanner::<f32>::new().plan_fft_forward(nx);
    let mut rows: Vec<Complex32> = (0..nx * cols / 2)
        .map(|i| Complex32::new(i as f32, 1.0))
        .collect();
    let mut scratch = vec![Complex32::new(0.0, 0.0); fft.get_inplace_scratch_len()];
    group.bench_function("rustfft_full", |b| {
        b.iter(|| fft.process_with_scratch(black_box(&mut rows), &mut scratch))
    });
    group.finish();
}

// No plots: criterion's plotters backend panics on machines without system fonts, and the
// numbers are what the docs quote.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench, x_stage
}
criterion_main!(benches);
