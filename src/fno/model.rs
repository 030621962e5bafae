//! A loaded FNO: weights rearranged for the forward pass, plus the loader that validates a model
//! folder (`config.json` + `weights.safetensors`, see docs/model-format.md).

use super::config::FnoConfig;
use super::plan::Plan;
use crate::error::{Error, Result};
use safetensors::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub const CONFIG_FILE: &str = "config.json";
pub const WEIGHTS_FILE: &str = "weights.safetensors";

/// One tensor the architecture needs: its name, shape and whether f16 storage is allowed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub f16_ok: bool,
}

/// Every tensor of the architecture, in file order. Names follow the PyTorch module's
/// `state_dict()`, so training output saves without renaming.
pub fn tensor_specs(cfg: &FnoConfig) -> Vec<TensorSpec> {
    let (c, w, p, o) = (
        cfg.in_channels,
        cfg.width,
        cfg.projection_hidden,
        cfg.out_channels,
    );
    let spec = |name: String, shape: Vec<usize>, f16_ok| TensorSpec {
        name,
        shape,
        f16_ok,
    };
    let mut v = vec![
        spec("lift.weight".into(), vec![w, c], false),
        spec("lift.bias".into(), vec![w], false),
    ];
    for l in 0..cfg.n_layers {
        let m = cfg.modes;
        v.push(spec(
            format!("layers.{l}.spectral.weight"),
            vec![4, w, w, m.z, m.y, m.x, 2],
            true,
        ));
        v.push(spec(
            format!("layers.{l}.pointwise.weight"),
            vec![w, w],
            false,
        ));
        v.push(spec(format!("layers.{l}.pointwise.bias"), vec![w], false));
    }
    v.push(spec("proj1.weight".into(), vec![p, w], false));
    v.push(spec("proj1.bias".into(), vec![p], false));
    v.push(spec("proj2.weight".into(), vec![o, p], false));
    v.push(spec("proj2.bias".into(), vec![o], false));
    v
}

/// Number of real parameters (a complex spectral weight counts as two).
pub fn parameter_count(cfg: &FnoConfig) -> usize {
    tensor_specs(cfg)
        .iter()
        .map(|s| s.shape.iter().product::<usize>())
        .sum()
}

/// Precision the spectral weights are held in. f16 halves the memory traffic of the mixing
/// step, which streams every spectral weight once per patch and is bandwidth-bound; it is used
/// when the file stores f16, so it loses nothing relative to the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpectralPrecision {
    F32,
    F16,
}

/// Spectral weights as [corner][kx][wz][wy][part][in][out]: each mode's W×W complex matrix
/// contiguous, real plane then imaginary plane, ready for the mixing kernel.
pub(crate) enum SpectralWeights {
    F32(Vec<f32>),
    F16(Vec<half::f16>),
}

/// Layer 0's spectral convolution composed with the (linear) lifting: the DFT commutes with a
/// per-cell linear map, so layer 0 can transform the C input channels instead of the W lifted
/// ones and mix with Lᵀ·W_k (C × W per mode). The lifting bias is constant in space and only
/// reaches the zero mode, as N·Σ_i b_i·W_0[i, o]. Built only when C < W, where it saves work.
pub(crate) struct FusedLifting {
    /// [corner][kx][wz][wy][part][c][o], f32 (products of f16 values are not f16-exact).
    pub spectral: SpectralWeights,
    /// Σ_i b_i·W_0[i, o] at the zero mode: (re[W], im[W]).
    pub zero_mode: Vec<f32>,
}

pub(crate) struct FourierLayer {
    pub spectral: SpectralWeights,
    /// PyTorch Linear layout (out × in).
    pub point_w: Vec<f32>,
    pub point_b: Vec<f32>,
}

pub struct Fno {
    pub config: FnoConfig,
    pub(crate) lift_w: Vec<f32>,
    pub(crate) lift_b: Vec<f32>,
    pub(crate) layers: Vec<FourierLayer>,
    pub(crate) proj1_w: Vec<f32>,
    pub(crate) proj1_b: Vec<f32>,
    pub(crate) proj2_w: Vec<f32>,
    pub(crate) proj2_b: Vec<f32>,
    pub(crate) fused_lifting: Option<FusedLifting>,
    /// Use `fused_lifting` when present (off only to test it against the plain path).
    pub(crate) fuse_lifting: bool,
    plans: Mutex<HashMap<[usize; 3], Arc<Plan>>>,
}

impl std::fmt::Debug for Fno {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fno")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Fno {
    /// Build from named tensors in file layout (checked against [`tensor_specs`] by the caller).
    pub fn from_tensors(
        config: FnoConfig,
        mut t: HashMap<String, Vec<f32>>,
        precision: SpectralPrecision,
    ) -> Fno {
        let mut take = |name: &str| t.remove(name).expect("tensor presence checked by caller");
        let (w, m) = (config.width, config.modes);
        let layers = (0..config.n_layers)
            .map(|l| {
                let file = take(&format!("layers.{l}.spectral.weight"));
                // File (corner, in, out, z, y, x, part) -> memory (corner, x, z, y, part, in, out).
                let mut spectral = vec![0f32; file.len()];
                let mode_stride = m.z * m.y * m.x * 2;
                for corner in 0..4 {
                    for i in 0..w {
                        for o in 0..w {
                            let src0 = ((corner * w + i) * w + o) * mode_stride;
                            for z in 0..m.z {
                                for y in 0..m.y {
                                    for x in 0..m.x {
                                        for part in 0..2 {
                                            let src = src0 + ((z * m.y + y) * m.x + x) * 2 + part;
                                            let mode = ((corner * m.x + x) * m.z + z) * m.y + y;
                                            let dst = ((mode * 2 + part) * w + i) * w + o;
                                            spectral[dst] = file[src];
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                let spectral = match precision {
                    SpectralPrecision::F32 => SpectralWeights::F32(spectral),
                    SpectralPrecision::F16 => SpectralWeights::F16(
                        spectral.iter().map(|&v| half::f16::from_f32(v)).collect(),
                    ),
                };
                FourierLayer {
                    spectral,
                    point_w: take(&format!("layers.{l}.pointwise.weight")),
                    point_b: take(&format!("layers.{l}.pointwise.bias")),
                }
            })
            .collect::<Vec<FourierLayer>>();
        let (lift_w, lift_b) = (take("lift.weight"), take("lift.bias"));
        let fused_lifting = (config.in_channels < config.width)
            .then(|| {
                layers
                    .first()
                    .map(|l0| fuse_lifting(&config, &lift_w, &lift_b, &l0.spectral))
            })
            .flatten();
        Fno {
            lift_w,
            lift_b,
            fused_lifting,
            fuse_lifting: true,
            layers,
            proj1_w: take("proj1.weight"),
            proj1_b: take("proj1.bias"),
            proj2_w: take("proj2.weight"),
            proj2_b: take("proj2.bias"),
            config,
            plans: Mutex::new(HashMap::new()),
        }
    }

    /// Random weights with PyTorch-like default scales, for benchmarks and tests.
    pub fn random(config: FnoConfig, seed: u64, precision: SpectralPrecision) -> Fno {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let tensors = random_tensors(&config, &mut |scale| rng.gen_range(-scale..scale));
        Fno::from_tensors(config, tensors, precision)
    }

    /// Load and validate a model folder. `check_features` demands that the config's feature
    /// version and channel count match this build (off only for architecture-level tests).
    pub fn load(dir: &Path, check_features: bool) -> Result<Fno> {
        let config = FnoConfig::load(&dir.join(CONFIG_FILE), check_features)?;
        let path = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&path).map_err(|e| super::config::missing_or_io(&path, e))?;
        let (tensors, precision) = read_tensors(&path, &bytes, &config)?;
        Ok(Fno::from_tensors(config, tensors, precision))
    }

    /// Precision the spectral weights are held in (f16 when the file stores them so).
    pub fn spectral_precision(&self) -> SpectralPrecision {
        match self.layers.first().map(|l| &l.spectral) {
            Some(SpectralWeights::F16(_)) => SpectralPrecision::F16,
            _ => SpectralPrecision::F32,
        }
    }

    /// The shared plan for one patch shape, built on first use.
    pub fn plan(&self, shape: [usize; 3]) -> Arc<Plan> {
        let mut plans = self.plans.lock().unwrap_or_else(|p| p.into_inner());
        plans
            .entry(shape)
            .or_insert_with(|| Arc::new(Plan::new(&self.config, shape)))
            .clone()
    }
}

fn fuse_lifting(
    cfg: &FnoConfig,
    lift_w: &[f32],
    lift_b: &[f32],
    layer0: &SpectralWeights,
) -> FusedLifting {
    use super::kernels::{Mat, gemm};
    let (w, c, m) = (cfg.width, cfg.in_channels, cfg.modes);
    let modes = 4 * m.x * m.z * m.y;
    let mut fused = vec![0f32; modes * 2 * c * w];
    let mut mode_w = vec![0f32; 2 * w * w];
    for mode in 0..modes {
        let range = mode * 2 * w * w..(mode + 1) * 2 * w * w;
        match layer0 {
            SpectralWeights::F32(v) => mode_w.copy_from_slice(&v[range]),
            SpectralWeights::F16(v) => {
                for (d, s) in mode_w.iter_mut().zip(&v[range]) {
                    *d = s.to_f32();
                }
            }
        }
        for part in 0..2 {
            // (C × W) = Lᵀ (C × W_in) · W_k[part] (W_in × W_out); L is stored (W_in × C).
            let dst = &mut fused[(mode * 2 + part) * c * w..(mode * 2 + part + 1) * c * w];
            let wk = Mat::rows(&mode_w[part * w * w..(part + 1) * w * w], w);
            gemm(c, w, w, Mat::transposed(lift_w, c), wk, 0.0, dst, w);
        }
    }
    // Canonical mode 0 is corner (+z, +y) with kx = wz = wy = 0: the zero frequency.
    let mut zero_mode = vec![0f32; 2 * w];
    let w0: Vec<f32> = match layer0 {
        SpectralWeights::F32(v) => v[..2 * w * w].to_vec(),
        SpectralWeights::F16(v) => v[..2 * w * w].iter().map(|x| x.to_f32()).collect(),
    };
    for part in 0..2 {
        for (i, b) in lift_b.iter().enumerate() {
            for o in 0..w {
                zero_mode[part * w + o] += b * w0[(part * w + i) * w + o];
            }
        }
    }
    FusedLifting {
        spectral: SpectralWeights::F32(fused),
        zero_mode,
    }
}

/// Tensors in file layout drawn from `draw(scale)` ~ U(-scale, scale), scales as PyTorch's
/// Linear (1/sqrt(fan_in)) and the FNO spectral init (1/(W·W)).
pub fn random_tensors(
    cfg: &FnoConfig,
    draw: &mut dyn FnMut(f32) -> f32,
) -> HashMap<String, Vec<f32>> {
    tensor_specs(cfg)
        .into_iter()
        .map(|s| {
            let n: usize = s.shape.iter().product();
            let scale = if s.name.ends_with("spectral.weight") {
                1.0 / (cfg.width * cfg.width) as f32
            } else {
                let fan_in = if s.shape.len() == 2 {
                    s.shape[1]
                } else {
                    cfg.width
                };
                1.0 / (fan_in as f32).sqrt()
            };
            (s.name, (0..n).map(|_| draw(scale)).collect())
        })
        .collect()
}

fn dtype_name(d: Dtype) -> String {
    format!("{d}")
}

/// The tensors converted to f32, and F16 if every spectral weight was stored as F16.
fn read_tensors(
    path: &Path,
    bytes: &[u8],
    cfg: &FnoConfig,
) -> Result<(HashMap<String, Vec<f32>>, SpectralPrecision)> {
    let fix_export = "export the weights again with train/fno.py (save_model) from a model built with this config.json";
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        Error::bad_file(
            path,
            format!("is not a readable safetensors file ({e})"),
            fix_export,
        )
    })?;
    let specs = tensor_specs(cfg);
    let expected: BTreeMap<&str, &TensorSpec> =
        specs.iter().map(|s| (s.name.as_str(), s)).collect();
    let mut names: Vec<&str> = st.names().into_iter().collect();
    names.sort_unstable();
    if let Some(extra) = names.iter().find(|n| !expected.contains_key(*n)) {
        return Err(Error::bad_file(
            path,
            format!(
                "has tensor {extra:?}, which the architecture in config.json does not use (it expects {} tensors: {})",
                specs.len(),
                specs
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            "make sure config.json belongs to these weights (n_layers, names), then export again",
        ));
    }
    let mut out = HashMap::new();
    let mut all_f16 = cfg.n_layers > 0;
    for spec in &specs {
        let view = st.tensor(&spec.name).map_err(|_| {
            Error::bad_file(
                path,
                format!(
                    "tensor {:?} is missing (expected shape {:?})",
                    spec.name, spec.shape
                ),
                "make sure config.json belongs to these weights (n_layers), then export again",
            )
        })?;
        if view.shape() != spec.shape.as_slice() {
            return Err(Error::bad_file(
                path,
                format!(
                    "tensor {:?} has shape {:?} but config.json implies {:?}",
                    spec.name,
                    view.shape(),
                    spec.shape
                ),
                "make sure config.json (width, modes, in/out channels, projection_hidden) matches the weights",
            ));
        }
        if spec.f16_ok && view.dtype() != Dtype::F16 {
            all_f16 = false;
        }
        let data: Vec<f32> = match view.dtype() {
            Dtype::F32 => view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            Dtype::F16 if spec.f16_ok => view
                .data()
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
            other => {
                return Err(Error::bad_file(
                    path,
                    format!(
                        "tensor {:?} is {}; it must be F32{}",
                        spec.name,
                        dtype_name(other),
                        if spec.f16_ok { " or F16" } else { "" }
                    ),
                    "convert it with tensor.float() (or .half() for spectral weights) before saving",
                ));
            }
        };
        if data.iter().any(|v| !v.is_finite()) {
            return Err(Error::bad_file(
                path,
                format!("tensor {:?} contains NaN or infinite values", spec.name),
                "the training run diverged; export a checkpoint from before it did",
            ));
        }
        out.insert(spec.name.clone(), data);
    }
    let precision = if all_f16 {
        SpectralPrecision::F16
    } else {
        SpectralPrecision::F32
    };
    Ok((out, precision))
}

/// Write a model folder (config.json + f32 safetensors) from tensors in file layout; used by
/// tests and benchmarks that need a folder on disk.
pub fn save_model(
    dir: &Path,
    cfg: &FnoConfig,
    tensors: &HashMap<String, Vec<f32>>,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let cfg_path = dir.join(CONFIG_FILE);
    let json = serde_json::to_string_pretty(cfg).expect("config serializes");
    std::fs::write(&cfg_path, json).map_err(|e| Error::io(&cfg_path, e))?;
    let specs = tensor_specs(cfg);
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = specs
        .iter()
        .map(|s| {
            let data = &tensors[&s.name];
            (
                s.name.clone(),
                s.shape.clone(),
                data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = bytes
        .iter()
        .map(|(n, shape, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), b)
                    .expect("sizes match"),
            )
        })
        .collect();
    let path = dir.join(WEIGHTS_FILE);
    safetensors::serialize_to_file(views, None, &path).map_err(|e| {
        Error::bad_file(
            &path,
            format!("could not be written ({e})"),
            "check the folder is writable",
        )
    })?;
    Ok(dir.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::super::config::{CONFIG_FORMAT, Modes};
    use super::*;

    fn cfg() -> FnoConfig {
        FnoConfig {
            format: CONFIG_FORMAT.into(),
            features_version: crate::features::FEATURES_VERSION.into(),
            in_channels: crate::features::N_CHANNELS,
            out_channels: 3,
            width: 4,
            modes: Modes { z: 2, y: 2, x: 2 },
            n_layers: 2,
            projection_hidden: 5,
            patch: [4, 4, 4],
            output_norm: None,
            base_profile: None,
            extra_inputs: Vec::new(),
        }
    }

    fn tensors(c: &FnoConfig) -> HashMap<String, Vec<f32>> {
        random_tensors(c, &mut |s| s * 0.5)
    }

    /// Write a safetensors file from (name, dtype, shape) with zero data.
    fn write_raw(dir: &Path, entries: &[(&str, Dtype, Vec<usize>)]) {
        let bufs: Vec<Vec<u8>> = entries
            .iter()
            .map(|(_, d, s)| vec![0u8; s.iter().product::<usize>() * d.bitsize() / 8])
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView)> = entries
            .iter()
            .zip(&bufs)
            .map(|((n, d, s), b)| {
                (
                    n.to_string(),
                    safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
                )
            })
            .collect();
        safetensors::serialize_to_file(views, None, &dir.join(WEIGHTS_FILE)).unwrap();
    }

    fn load_err(dir: &Path) -> String {
        Fno::load(dir, true).unwrap_err().to_string()
    }

    #[test]
    fn a_model_can_be_shared_across_threads() {
        fn shared<T: Send + Sync>() {}
        shared::<Fno>();
    }

    #[test]
    fn save_then_load_roundtrips() {
        let d = tempfile::tempdir().unwrap();
        let c = cfg();
        let t = tensors(&c);
        save_model(d.path(), &c, &t).unwrap();
        let m = Fno::load(d.path(), true).unwrap();
        assert_eq!(m.config, c);
        assert_eq!(m.lift_w, t["lift.weight"]);
        assert_eq!(parameter_count(&c), t.values().map(Vec::len).sum::<usize>());
    }

    #[test]
    fn loader_names_missing_extra_misshapen_and_mistyped_tensors() {
        let d = tempfile::tempdir().unwrap();
        let c = cfg();
        save_model(d.path(), &c, &tensors(&c)).unwrap();
        let specs = tensor_specs(&c);
        let all: Vec<(&str, Dtype, Vec<usize>)> = specs
            .iter()
            .map(|s| (s.name.as_str(), Dtype::F32, s.shape.clone()))
            .collect();

        write_raw(d.path(), &all[1..]);
        let e = load_err(d.path());
        assert!(
            e.contains("\"lift.weight\" is missing") && e.contains("[4, 17]"),
            "{e}"
        );

        let mut extra = all.clone();
        extra.push(("layers.2.pointwise.bias", Dtype::F32, vec![4]));
        write_raw(d.path(), &extra);
        let e = load_err(d.path());
        assert!(
            e.contains("\"layers.2.pointwise.bias\"") && e.contains("does not use"),
            "{e}"
        );

        let mut shaped = all.clone();
        shaped[2].2 = vec![4, 4, 4, 2, 2, 3, 2];
        write_raw(d.path(), &shaped);
        let e = load_err(d.path());
        assert!(
            e.contains("layers.0.spectral.weight")
                && e.contains("[4, 4, 4, 2, 2, 3, 2]")
                && e.contains("[4, 4, 4, 2, 2, 2, 2]"),
            "{e}"
        );

        let mut typed = all.clone();
        typed[0].1 = Dtype::F16;
        write_raw(d.path(), &typed);
        let e = load_err(d.path());
        assert!(
            e.contains("\"lift.weight\" is F16; it must be F32") && !e.contains("or F16"),
            "{e}"
        );

        // f16 is accepted for spectral weights only.
        let mut half = all.clone();
        half[2].1 = Dtype::F16;
        write_raw(d.path(), &half);
        Fno::load(d.path(), true).unwrap();
    }

    #[test]
    fn loader_refuses_other_features_and_bad_configs() {
        let d = tempfile::tempdir().unwrap();
        let mut c = cfg();
        c.features_version = "gw-features-v0".into();
        save_model(d.path(), &c, &tensors(&c)).unwrap();
        let e = load_err(d.path());
        assert!(
            e.contains("gw-features-v0")
                && e.contains(crate::features::FEATURES_VERSION)
                && e.contains("config.json"),
            "{e}"
        );
        // Architecture-only loading (tests, benchmarks) may skip the feature check.
        Fno::load(d.path(), false).unwrap();

        std::fs::write(
            d.path().join(CONFIG_FILE),
            "{\"format\": \"geowind-fno/1\"}",
        )
        .unwrap();
        assert!(load_err(d.path()).contains("not a valid FNO config"));
        std::fs::write(d.path().join(WEIGHTS_FILE), b"garbage").unwrap();
        let c = cfg();
        std::fs::write(
            d.path().join(CONFIG_FILE),
            serde_json::to_string(&c).unwrap(),
        )
        .unwrap();
        assert!(load_err(d.path()).contains("not a readable safetensors file"));
    }
}
