//! The architecture, as recorded in a model folder's `config.json`. The same file drives the
//! PyTorch reference (`train/fno.py`) and the Rust forward pass, so the two cannot drift apart.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Value of `format` in every config this code understands.
pub const CONFIG_FORMAT: &str = "geowind-fno/1";

/// Fourier modes kept per axis. Along z and y both signs are kept (`m` lowest non-negative and
/// `m` lowest negative frequencies); along x, the half axis of the real FFT, the `m` lowest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Modes {
    pub z: usize,
    pub y: usize,
    pub x: usize,
}

/// Per-output-channel de-normalization: the network predicts `(v - mean) / std`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputNorm {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// A height profile the network's output is a deviation from (a residual model): the wind at a
/// fluid cell is the network's output plus the profile at the cell's height, along the
/// reference wind (`u` streamwise, `w` vertical, no lateral part, so the mirror symmetry
/// y → −y holds). Values per layer centre (k + ½)·dz above the ground, m/s at U_ref.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseProfile {
    pub dz: f64,
    pub u: Vec<f32>,
    pub w: Vec<f32>,
}

impl BaseProfile {
    /// (u, 0, w) at height z (m): linear between layer centres, the end values beyond them.
    pub fn at(&self, z: f64) -> [f32; 3] {
        let n = self.u.len();
        let s = (z / self.dz - 0.5).clamp(0.0, (n - 1) as f64);
        let k = (s.floor() as usize).min(n.saturating_sub(2));
        let t = if n > 1 { (s - k as f64) as f32 } else { 0.0 };
        let k1 = (k + 1).min(n - 1);
        let lerp = |v: &[f32]| v[k] + t * (v[k1] - v[k]);
        [lerp(&self.u), 0.0, lerp(&self.w)]
    }
}

/// The extra input of fetch-aware models: distance downwind of the city's upwind edge, km
/// (`crate::predict::fetch` computes it).
pub const FETCH_KM: &str = "fetch_km";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FnoConfig {
    pub format: String,
    /// Feature channel list the weights were trained on (see `crate::features`).
    pub features_version: String,
    pub in_channels: usize,
    pub out_channels: usize,
    /// Latent width W of the Fourier layers.
    pub width: usize,
    pub modes: Modes,
    pub n_layers: usize,
    /// Hidden width of the projection MLP (W -> hidden -> out_channels).
    pub projection_hidden: usize,
    /// Patch shape (nz, ny, nx) the model was trained on; other shapes run too (modes are
    /// clipped to what the shape holds) but predictions are only trusted at this one.
    pub patch: [usize; 3],
    #[serde(default)]
    pub output_norm: Option<OutputNorm>,
    /// When given, the network predicts the deviation from this profile and
    /// [`crate::predict`] adds it back (docs/model-format.md).
    #[serde(default)]
    pub base_profile: Option<BaseProfile>,
    /// Inputs the prediction appends after the feature channels, in order; today only
    /// [`FETCH_KM`]. Empty for models of the feature channels alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_inputs: Vec<String>,
}

/// A model-folder file that is absent gets a message saying what a model folder holds.
pub(crate) fn missing_or_io(path: &Path, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::NotFound {
        Error::bad_file(
            path,
            "does not exist",
            "give a model folder holding config.json and weights.safetensors (docs/model-format.md)",
        )
    } else {
        Error::io(path, e)
    }
}

impl FnoConfig {
    /// Read and validate `config.json`; `check_features` also demands the crate's feature set.
    pub fn load(path: &Path, check_features: bool) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| missing_or_io(path, e))?;
        let cfg: FnoConfig = serde_json::from_str(&text).map_err(|e| {
            Error::bad_file(
                path,
                format!("is not a valid FNO config ({e})"),
                "write it with train/fno.py (FnoConfig.save); docs/model-format.md lists the fields",
            )
        })?;
        cfg.validate(path, check_features)?;
        Ok(cfg)
    }

    pub fn validate(&self, path: &Path, check_features: bool) -> Result<()> {
        let bad = |problem: String, fix: &str| Err(Error::bad_file(path, problem, fix));
        if self.format != CONFIG_FORMAT {
            return bad(
                format!(
                    "format is {:?}, this geowind reads {CONFIG_FORMAT:?}",
                    self.format
                ),
                "export the model again with this version of train/fno.py",
            );
        }
        if check_features {
            use crate::features::{FEATURES_VERSION, N_CHANNELS};
            if self.features_version != FEATURES_VERSION {
                return bad(
                    format!(
                        "model was trained on features {:?} but this geowind computes {FEATURES_VERSION:?}",
                        self.features_version
                    ),
                    "retrain the model on the current features, or use the geowind version it was trained with",
                );
            }
            let want = N_CHANNELS + self.extra_inputs.len();
            if self.in_channels != want {
                return bad(
                    format!(
                        "in_channels is {} but features {FEATURES_VERSION} have {N_CHANNELS} channels and the model lists {} extra inputs",
                        self.in_channels,
                        self.extra_inputs.len()
                    ),
                    "retrain the model with in_channels matching docs/features.md plus extra_inputs",
                );
            }
        }
        let known = [FETCH_KM];
        for (n, e) in self.extra_inputs.iter().enumerate() {
            if !known.contains(&e.as_str()) || self.extra_inputs[..n].contains(e) {
                return bad(
                    format!("extra_inputs lists {e:?}, which is unknown or repeated"),
                    "list each of the known extra inputs (\"fetch_km\") at most once",
                );
            }
        }
        let positive = [
            ("in_channels", self.in_channels),
            ("out_channels", self.out_channels),
            ("width", self.width),
            ("n_layers", self.n_layers),
            ("projection_hidden", self.projection_hidden),
            ("modes.z", self.modes.z),
            ("modes.y", self.modes.y),
            ("modes.x", self.modes.x),
            ("patch[0]", self.patch[0]),
            ("patch[1]", self.patch[1]),
            ("patch[2]", self.patch[2]),
        ];
        for (name, v) in positive {
            if v == 0 {
                return bad(
                    format!("{name} is 0"),
                    "every size in config.json must be at least 1",
                );
            }
        }
        if let Some(n) = &self.output_norm {
            if n.mean.len() != self.out_channels || n.std.len() != self.out_channels {
                return bad(
                    format!(
                        "output_norm has {} means and {} stds for {} output channels",
                        n.mean.len(),
                        n.std.len(),
                        self.out_channels
                    ),
                    "give one mean and one std per output channel",
                );
            }
            if n.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
                || n.mean.iter().any(|m| !m.is_finite())
            {
                return bad(
                    "output_norm has a non-finite mean or a std that is not positive".into(),
                    "recompute the normalization constants from the training targets",
                );
            }
        }
        if let Some(b) = &self.base_profile {
            if !(b.dz.is_finite() && b.dz > 0.0) || b.u.is_empty() || b.u.len() != b.w.len() {
                return bad(
                    format!(
                        "base_profile has dz {} and {} u / {} w values",
                        b.dz,
                        b.u.len(),
                        b.w.len()
                    ),
                    "export the model again with train/export.py (dz > 0, one u and w per layer)",
                );
            }
            if b.u.iter().chain(&b.w).any(|v| !v.is_finite()) {
                return bad(
                    "base_profile has a non-finite value".into(),
                    "export the model again with train/export.py",
                );
            }
        }
        Ok(())
    }

    /// Modes actually used on a patch of shape (nz, ny, nx): the positive corner of a full axis
    /// keeps at most ceil(n/2) frequencies and the negative one at most floor(n/2), so corners
    /// never overlap; the half axis keeps at most nx/2 + 1. PyTorch's reference clips identically.
    pub fn kept_modes(&self, shape: [usize; 3]) -> KeptModes {
        let [nz, ny, nx] = shape;
        KeptModes {
            z_pos: self.modes.z.min(nz.div_ceil(2)),
            z_neg: self.modes.z.min(nz / 2),
            y_pos: self.modes.y.min(ny.div_ceil(2)),
            y_neg: self.modes.y.min(ny / 2),
            x: self.modes.x.min(nx / 2 + 1),
        }
    }
}

/// Frequencies kept on one patch shape (see [`FnoConfig::kept_modes`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeptModes {
    pub z_pos: usize,
    pub z_neg: usize,
    pub y_pos: usize,
    pub y_neg: usize,
    pub x: usize,
}

impl KeptModes {
    pub fn z(&self) -> usize {
        self.z_pos + self.z_neg
    }
    pub fn y(&self) -> usize {
        self.y_pos + self.y_neg
    }
    /// Number of complex modes the spectral convolution mixes.
    pub fn count(&self) -> usize {
        self.z() * self.y() * self.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> FnoConfig {
        FnoConfig {
            format: CONFIG_FORMAT.into(),
            features_version: crate::features::FEATURES_VERSION.into(),
            in_channels: crate::features::N_CHANNELS,
            out_channels: 3,
            width: 60,
            modes: Modes {
                z: 12,
                y: 12,
                x: 12,
            },
            n_layers: 4,
            projection_hidden: 128,
            patch: [45, 45, 45],
            output_norm: Some(OutputNorm {
                mean: vec![0.0; 3],
                std: vec![1.0; 3],
            }),
            base_profile: None,
            extra_inputs: Vec::new(),
        }
    }

    fn err(c: &FnoConfig) -> String {
        c.validate(Path::new("m/config.json"), true)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn validation_names_the_problem() {
        cfg().validate(Path::new("x"), true).unwrap();
        let mut c = cfg();
        c.width = 0;
        assert!(err(&c).contains("width is 0"));
        let mut c = cfg();
        c.in_channels = 16;
        assert!(err(&c).contains("in_channels is 16"));
        // A fetch-aware model has one input more; the count must match, names must be known.
        let mut c = cfg();
        c.extra_inputs = vec!["fetch_km".into()];
        assert!(err(&c).contains("1 extra inputs"), "{}", err(&c));
        c.in_channels += 1;
        c.validate(Path::new("x"), true).unwrap();
        for bad in [vec!["fetch_m"], vec!["fetch_km", "fetch_km"]] {
            c.extra_inputs = bad.iter().map(|s| s.to_string()).collect();
            c.in_channels = crate::features::N_CHANNELS + bad.len();
            assert!(err(&c).contains("unknown or repeated"), "{bad:?}");
        }
        // A model without extra inputs writes no such field (older readers stay happy).
        let json = serde_json::to_string(&cfg()).unwrap();
        assert!(!json.contains("extra_inputs"), "{json}");
        let mut c = cfg();
        c.output_norm = Some(OutputNorm {
            mean: vec![0.0; 3],
            std: vec![1.0, 0.0, 1.0],
        });
        assert!(err(&c).contains("std that is not positive"));
        let mut c = cfg();
        c.format = "other".into();
        assert!(err(&c).contains("m/config.json") && err(&c).contains("fix:"));
    }

    #[test]
    fn kept_modes_clip_to_the_patch() {
        let c = cfg();
        let k = c.kept_modes([45, 45, 45]);
        assert_eq!(
            (k.z_pos, k.z_neg, k.y_pos, k.y_neg, k.x),
            (12, 12, 12, 12, 12)
        );
        assert_eq!(k.count(), 24 * 24 * 12);
        // Odd 9: 5 + 4 frequencies; even 10: 5 + 5 (Nyquist in the negative corner); rfft of
        // 7 has 4 bins.
        let k = c.kept_modes([9, 10, 7]);
        assert_eq!((k.z_pos, k.z_neg, k.y_pos, k.y_neg, k.x), (5, 4, 5, 5, 4));
        let k = c.kept_modes([1, 2, 1]);
        assert_eq!((k.z(), k.y(), k.x), (1, 2, 1));
    }

    #[test]
    fn base_profile_interpolates_between_layer_centres() {
        let b = BaseProfile {
            dz: 2.0,
            u: vec![1.0, 3.0, 4.0],
            w: vec![0.0, 0.5, 0.5],
        };
        // Layer centres at 1, 3, 5 m.
        assert_eq!(b.at(1.0), [1.0, 0.0, 0.0]);
        assert_eq!(b.at(2.0), [2.0, 0.0, 0.25]);
        assert_eq!(b.at(4.5), [3.75, 0.0, 0.5]);
        assert_eq!(b.at(0.0), [1.0, 0.0, 0.0]);
        assert_eq!(b.at(99.0), [4.0, 0.0, 0.5]);
        let one = BaseProfile {
            dz: 1.5,
            u: vec![2.0],
            w: vec![0.1],
        };
        assert_eq!(one.at(10.0), [2.0, 0.0, 0.1]);
        let mut c = cfg();
        c.base_profile = Some(BaseProfile {
            dz: 1.5,
            u: vec![1.0, f32::NAN],
            w: vec![0.0, 0.0],
        });
        assert!(err(&c).contains("non-finite"));
        c.base_profile = Some(BaseProfile {
            dz: 1.5,
            u: vec![1.0],
            w: vec![],
        });
        assert!(err(&c).contains("1 u / 0 w"));
    }

    #[test]
    fn json_rejects_unknown_fields() {
        let mut v = serde_json::to_value(cfg()).unwrap();
        v["widht"] = 60.into();
        assert!(serde_json::from_value::<FnoConfig>(v).is_err());
    }
}
