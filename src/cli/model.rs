//! `geowind model info | run | bench`: inspect, run and time Fourier-neural-operator models.

use crate::error::{Error, Result};
use crate::fno::{self, Fno, FnoConfig, Modes};
use crate::io::npy;
use clap::{Args, Subcommand};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Subcommand, Debug)]
pub enum ModelCmd {
    /// Print a model folder's architecture, parameter count, size on disk and feature version.
    Info(InfoArgs),
    /// Predict velocity on feature patches.
    Run(RunArgs),
    /// Time the forward pass with random weights (no model folder needed).
    Bench(BenchArgs),
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Model folder with config.json and weights.safetensors (docs/model-format.md).
    pub dir: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Model folder with config.json and weights.safetensors.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Features: one patch (nz, ny, nx, C) or a batch (B, nz, ny, nx, C), float32/float64.
    #[arg(long, value_name = "NPY")]
    pub input: PathBuf,
    /// Velocity out, float32: (nz, ny, nx, 3) or (B, nz, ny, nx, 3) = (u, v, w) in m/s.
    #[arg(long, value_name = "NPY")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Latent width W.
    #[arg(long, default_value_t = 60)]
    pub width: usize,
    /// Fourier modes per axis.
    #[arg(long, default_value_t = 12)]
    pub modes: usize,
    /// Fourier layers.
    #[arg(long, default_value_t = 4)]
    pub layers: usize,
    /// Projection hidden width.
    #[arg(long, default_value_t = 128)]
    pub hidden: usize,
    /// Cubic patch edge in cells.
    #[arg(long, default_value_t = 45)]
    pub patch: usize,
    /// Patches per forward call; batches run in groups that share the spectral weights.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Timed forward passes (after one warm-up).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Hold the spectral weights in f16, as a model folder storing them in F16 does.
    #[arg(long)]
    pub f16: bool,
    /// Also time a large square SGEMM (matrixmultiply) and a register-only FMA loop, to give
    /// this machine's matrix-multiply and arithmetic peaks.
    #[arg(long)]
    pub gemm_peak: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: ModelCmd) -> Result<()> {
    match cmd {
        ModelCmd::Info(a) => info(a),
        ModelCmd::Run(a) => run_model(a),
        ModelCmd::Bench(a) => bench(a),
    }
}

fn info(a: InfoArgs) -> Result<()> {
    // Loading validates the weights too, so `info` doubles as a check of the folder.
    let model = Fno::load(&a.dir, true)?;
    let cfg = &model.config;
    let mut bytes = 0u64;
    for f in [fno::model::CONFIG_FILE, fno::model::WEIGHTS_FILE] {
        let p = a.dir.join(f);
        bytes += std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?.len();
    }
    let params = fno::parameter_count(cfg);
    let gflop = fno::flops_per_patch(cfg, cfg.patch) / 1e9;
    if a.json {
        let v = serde_json::json!({
            "config": cfg,
            "parameters": params,
            "bytes_on_disk": bytes,
            "gflop_per_patch": gflop,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    let m = cfg.modes;
    println!("model             {}", a.dir.display());
    println!(
        "features          {} ({} channels)",
        cfg.features_version, cfg.in_channels
    );
    println!("width             {}", cfg.width);
    println!("modes (z, y, x)   {}, {}, {}", m.z, m.y, m.x);
    println!("fourier layers    {}", cfg.n_layers);
    println!(
        "projection        {} -> {} -> {}",
        cfg.width, cfg.projection_hidden, cfg.out_channels
    );
    println!("training patch    {:?} (nz, ny, nx)", cfg.patch);
    match &cfg.output_norm {
        Some(n) => println!("output norm       mean {:?}, std {:?}", n.mean, n.std),
        None => println!("output norm       none"),
    }
    match &cfg.base_profile {
        Some(b) => println!(
            "base profile      residual model: the wind is the output plus a height profile \
             ({} layers of {} m, u {:.2}..{:.2} m/s at U_ref)",
            b.u.len(),
            b.dz,
            b.u.iter().copied().fold(f32::INFINITY, f32::min),
            b.u.iter().copied().fold(f32::NEG_INFINITY, f32::max)
        ),
        None => println!("base profile      none (the output is the wind)"),
    }
    println!("parameters        {params}");
    println!(
        "spectral weights  {}",
        match model.spectral_precision() {
            fno::SpectralPrecision::F16 => "f16",
            fno::SpectralPrecision::F32 => "f32",
        }
    );
    println!(
        "size on disk      {:.2} MiB",
        bytes as f64 / (1 << 20) as f64
    );
    println!("work per patch    {gflop:.2} GFLOP");
    Ok(())
}

fn run_model(a: RunArgs) -> Result<()> {
    let model = Fno::load(&a.model, true)?;
    let c = model.config.in_channels;
    let arr = npy::read_float(
        &a.input,
        &[4, 5],
        "an FNO input patch (nz, ny, nx, C) or batch (B, nz, ny, nx, C)",
    )?;
    let (batch, spatial) = match arr.shape.as_slice() {
        [nz, ny, nx, ch] => (None, [*nz, *ny, *nx, *ch]),
        [b, nz, ny, nx, ch] => (Some(*b), [*nz, *ny, *nx, *ch]),
        _ => unreachable!("rank checked by read_float"),
    };
    if spatial[3] != c {
        return Err(Error::bad_file(
            &a.input,
            format!(
                "has {} channels in its last axis (shape {:?}); the model takes {c} ({})",
                spatial[3], arr.shape, model.config.features_version
            ),
            "give channel-last features as written by `geowind features`",
        ));
    }
    if let Some(i) = arr.data.iter().position(|v| !v.is_finite()) {
        return Err(Error::bad_file(
            &a.input,
            format!("value {i} (flat index) is not finite"),
            "recompute the features; NaN or inf inputs have no prediction",
        ));
    }
    let shape = [spatial[0], spatial[1], spatial[2]];
    let patches = batch.unwrap_or(1);
    let cells = (patches * shape.iter().product::<usize>()) as u64;
    crate::memory::ensure_fits(
        "FNO input and output",
        cells * (c + model.config.out_channels) as u64 * 4,
        "split the batch into smaller files",
    )?;
    let input: Vec<f32> = arr.data.iter().map(|&v| v as f32).collect();
    let t = Instant::now();
    let out = model.forward_batch(&input, shape, patches)?;
    let secs = t.elapsed().as_secs_f64();
    let c_out = model.config.out_channels;
    let out_shape: Vec<usize> = match batch {
        Some(b) => vec![b, shape[0], shape[1], shape[2], c_out],
        None => vec![shape[0], shape[1], shape[2], c_out],
    };
    npy::write(&a.out, &out_shape, &out)?;
    eprintln!(
        "{patches} patch(es) of {shape:?} in {secs:.3} s -> {} {out_shape:?}",
        a.out.display()
    );
    Ok(())
}

fn bench(a: BenchArgs) -> Result<()> {
    for (flag, v) in [
        ("--width", a.width),
        ("--modes", a.modes),
        ("--layers", a.layers),
        ("--hidden", a.hidden),
        ("--patch", a.patch),
        ("--batch", a.batch),
        ("--repeats", a.repeats),
    ] {
        if v == 0 {
            return Err(Error::bad_arg(flag, "is 0", "give a positive number"));
        }
    }
    let cfg = FnoConfig {
        format: fno::config::CONFIG_FORMAT.into(),
        features_version: crate::features::FEATURES_VERSION.into(),
        in_channels: crate::features::N_CHANNELS,
        out_channels: 3,
        width: a.width,
        modes: Modes {
            z: a.modes,
            y: a.modes,
            x: a.modes,
        },
        n_layers: a.layers,
        projection_hidden: a.hidden,
        patch: [a.patch; 3],
        output_norm: None,
        base_profile: None,
        extra_inputs: Vec::new(),
    };
    let shape = cfg.patch;
    let n: usize = shape.iter().product();
    let precision = if a.f16 {
        fno::SpectralPrecision::F16
    } else {
        fno::SpectralPrecision::F32
    };
    // Random tensors in file layout plus the rearranged copy exist together while building.
    let weight_bytes = 8 * fno::parameter_count(&cfg) as u64;
    crate::memory::ensure_fits(
        "random benchmark weights",
        weight_bytes,
        "give a smaller --width or --modes",
    )?;
    let model = Fno::random(cfg.clone(), 1, precision);
    let b = a.batch;
    let io_bytes = (b as u64) * (n as u64) * (cfg.in_channels as u64 + 3) * 4;
    crate::memory::ensure_fits(
        "benchmark patches",
        io_bytes,
        "give a smaller --patch or --batch",
    )?;
    let input: Vec<f32> = (0..b * n * cfg.in_channels)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    let mut out = vec![0f32; b * n * 3];
    let mut wss = Vec::new();
    model.forward_batch_into(&input, shape, b, &mut out, &mut wss)?;
    let mut times = Vec::with_capacity(a.repeats);
    for _ in 0..a.repeats {
        let t = Instant::now();
        model.forward_batch_into(&input, shape, b, &mut out, &mut wss)?;
        times.push(t.elapsed().as_secs_f64() / b as f64);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let flops = fno::flops_per_patch(&cfg, shape);
    let peak = a.gemm_peak.then(gemm_peak_gflops);
    let fma_peak = if a.gemm_peak {
        fno::fma_peak_gflops()
    } else {
        None
    };
    if a.json {
        let v = serde_json::json!({
            "width": a.width, "modes": a.modes, "layers": a.layers, "hidden": a.hidden,
            "patch": a.patch, "batch": a.batch, "f16": a.f16, "threads": rayon::current_num_threads(),
            "median_s": median, "min_s": times[0], "gflop": flops / 1e9,
            "gflops": flops / median / 1e9, "gemm_peak_gflops": peak, "fma_peak_gflops": fma_peak,
        });
        println!("{v}");
    } else {
        println!(
            "W={} modes={} L={} hidden={} patch={}³ spectral {} threads={} batch={}: per patch median {:.4} s (min {:.4}), {:.2} GFLOP, {:.1} GFLOP/s",
            a.width,
            a.modes,
            a.layers,
            a.hidden,
            a.patch,
            if a.f16 { "f16" } else { "f32" },
            rayon::current_num_threads(),
            a.batch,
            median,
            times[0],
            flops / 1e9,
            flops / median / 1e9
        );
        if let Some(p) = peak {
            println!("SGEMM peak (2048³, all threads): {p:.1} GFLOP/s");
        }
        if let Some(p) = fma_peak {
            println!("FMA peak (512-bit, registers only, all threads): {p:.1} GFLOP/s");
        }
    }
    Ok(())
}

/// Best of three 2048³ SGEMMs, split by rows across the thread pool.
fn gemm_peak_gflops() -> f64 {
    use rayon::prelude::*;
    let n = 2048;
    let a: Vec<f32> = (0..n * n).map(|i| (i % 17) as f32 * 0.01).collect();
    let b: Vec<f32> = (0..n * n).map(|i| (i % 13) as f32 * 0.01).collect();
    let mut c = vec![0f32; n * n];
    let rows = n / (4 * rayon::current_num_threads()).max(1);
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        c.par_chunks_mut(rows * n).enumerate().for_each(|(i, cc)| {
            let m = cc.len() / n;
            crate::fno::kernels_gemm(m, n, n, &a[i * rows * n..], &b, cc);
        });
        best = best.min(t.elapsed().as_secs_f64());
    }
    2.0 * (n as f64).powi(3) / best / 1e9
}
