//! The `[dataset]` table of configs/train.toml: which cities the training set holds and how
//! their CFD labels are made.

use crate::city::synth::Style;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One city of the training set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CitySpec {
    /// "train" or "val" (held out for the trainer's validation).
    pub split: String,
    /// Synthetic style (docs/cities.md).
    pub style: String,
    /// Side lengths east × north, m: one value for a square.
    pub size_m: Vec<f64>,
    /// Generator seed; must not be one of the sample cities' seeds (1001–1006).
    pub seed: u64,
}

impl CitySpec {
    /// Stable directory name, e.g. `train_03_suburban_s2104`.
    pub fn name(&self, index: usize) -> String {
        format!("{}_{index:02}_{}_s{}", self.split, self.style, self.seed)
    }

    pub fn size_arg(&self) -> String {
        self.size_m
            .iter()
            .map(|s| format!("{s}"))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// Settings of the dataset build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Horizontal cell size of the generated cities, m.
    pub cell_m: f64,
    /// Seed of the CFD inflow perturbations (one for every city; the cities differ anyway).
    pub cfd_seed: u64,
    /// CFL number of the CFD time step.
    pub cfl: f64,
    /// Pressure-solve tolerance of the CFD, max |∇·u|·Δx/U (docs/cfd.md, "Stopping rule").
    pub divergence_tol: f64,
    /// Building-free fetch the CFD adds around every city, m (docs/cfd.md).
    pub margin_m: f64,
    /// Coarse-grid precursor spin-up, in flow-through times (docs/cfd.md, "Precursor
    /// spin-up"); 0 (the default: the training sets were built without one) for none.
    #[serde(default)]
    pub precursor_flow_throughs: f64,
    /// Spin-up (on the fine grid), minimum and maximum averaging, in flow-through times
    /// (docs/cfd.md).
    pub spinup_flow_throughs: f64,
    pub average_flow_throughs: f64,
    pub max_average_flow_throughs: f64,
    /// Convergence tolerance of the running mean between windows.
    pub mean_tol: f64,
    /// Fraction of each side, from every edge, left out of the "urban interior" whose mean
    /// profile is the height-only baseline.
    pub interior_edge_fraction: f64,
    pub cities: Vec<CitySpec>,
}

/// Seeds of the sample cities A–E and ci (data/cities/README.md): never in a training set.
pub const RESERVED_SEEDS: std::ops::RangeInclusive<u64> = 1001..=1006;

impl DatasetConfig {
    /// Read the `[dataset]` table of a TOML file (other tables, e.g. the trainer's, are left
    /// to their readers).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml_str(&text, path)
    }

    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let fix = "see configs/train.toml and docs/dataset.md for the expected [dataset] table";
        let doc: toml::Table = toml::from_str(text)
            .map_err(|e| Error::bad_file(path, format!("is not valid TOML: {e}"), fix))?;
        let table = doc
            .get("dataset")
            .ok_or_else(|| Error::bad_file(path, "has no [dataset] table", fix))?;
        let cfg: DatasetConfig = table
            .clone()
            .try_into()
            .map_err(|e| Error::bad_file(path, format!("[dataset]: {e}"), fix))?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let bad = |what: String, fix: &str| Err(Error::bad_file(path, what, fix));
        let positive = [
            ("cell_m", self.cell_m),
            ("cfl", self.cfl),
            ("divergence_tol", self.divergence_tol),
            ("spinup_flow_throughs", self.spinup_flow_throughs),
            ("average_flow_throughs", self.average_flow_throughs),
            ("max_average_flow_throughs", self.max_average_flow_throughs),
            ("mean_tol", self.mean_tol),
        ];
        if !(self.precursor_flow_throughs.is_finite() && self.precursor_flow_throughs >= 0.0) {
            return bad(
                format!(
                    "[dataset] precursor_flow_throughs = {} is not 0 or more",
                    self.precursor_flow_throughs
                ),
                "give the coarse spin-up in flow-through times, e.g. 1.0, or 0 for none",
            );
        }
        if !(self.margin_m.is_finite() && self.margin_m >= 0.0) {
            return bad(
                format!(
                    "[dataset] margin_m = {} is not a length of 0 m or more",
                    self.margin_m
                ),
                "give the CFD fetch around each city in metres, e.g. margin_m = 40.0",
            );
        }
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(
                    format!("[dataset] {name} = {v} is not a positive number"),
                    "give a positive value",
                );
            }
        }
        if self.cfl > crate::cfd::MAX_CFL {
            return bad(
                format!(
                    "[dataset] cfl = {} is above {}",
                    self.cfl,
                    crate::cfd::MAX_CFL
                ),
                "give a CFL number up to 5; the labels are validated at 1.5 (docs/cfd.md)",
            );
        }
        if !(0.0..0.5).contains(&self.interior_edge_fraction) {
            return bad(
                format!(
                    "[dataset] interior_edge_fraction = {} is outside [0, 0.5)",
                    self.interior_edge_fraction
                ),
                "give a fraction such as 0.2 (the middle 60 % of each side is the interior)",
            );
        }
        if self.cities.is_empty() {
            return bad("[dataset] cities is empty".into(), "list at least one city");
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, c) in self.cities.iter().enumerate() {
            let at = format!("[dataset] cities[{i}]");
            if c.split != "train" && c.split != "val" {
                return bad(
                    format!(
                        "{at}: split \"{}\" is neither \"train\" nor \"val\"",
                        c.split
                    ),
                    "use split = \"train\" or split = \"val\"",
                );
            }
            if Style::from_name(&c.style).is_err() {
                return bad(
                    format!("{at}: unknown style \"{}\"", c.style),
                    "use one of midrise-grid, dense-highrise, suburban, irregular, mixed",
                );
            }
            if c.size_m.is_empty() || c.size_m.len() > 2 {
                return bad(
                    format!("{at}: size_m needs one or two side lengths"),
                    "write size_m = [480] or size_m = [480, 720]",
                );
            }
            if RESERVED_SEEDS.contains(&c.seed) {
                return bad(
                    format!(
                        "{at}: seed {} is reserved for the sample evaluation cities",
                        c.seed
                    ),
                    "choose a seed outside 1001–1006 so evaluation cities stay unseen",
                );
            }
            if !seen.insert((c.style.clone(), c.seed)) {
                return bad(
                    format!(
                        "{at}: style {} with seed {} is listed twice",
                        c.style, c.seed
                    ),
                    "give every city its own seed",
                );
            }
        }
        if !self.cities.iter().any(|c| c.split == "train") {
            return bad(
                "[dataset] has no city with split = \"train\"".into(),
                "mark at least one city as train",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(cities: &str) -> String {
        format!(
            "[dataset]\ncell_m = 4.0\ncfd_seed = 0\ncfl = 1.5\ndivergence_tol = 1e-4\nmargin_m = 40.0\nspinup_flow_throughs = 1.0\n\
             average_flow_throughs = 1.0\nmax_average_flow_throughs = 5.0\nmean_tol = 0.01\n\
             interior_edge_fraction = 0.2\ncities = [{cities}]\n[trainer]\nlr = 0.01\n"
        )
    }

    #[test]
    fn reads_the_table_and_ignores_other_tables() {
        let c = DatasetConfig::from_toml_str(
            &cfg(r#"{ split = "train", style = "suburban", size_m = [480], seed = 7 }"#),
            Path::new("t.toml"),
        )
        .unwrap();
        assert_eq!(c.cities[0].name(3), "train_03_suburban_s7");
        assert_eq!(c.cities[0].size_arg(), "480");
    }

    #[test]
    fn a_cfl_beyond_the_validated_range_is_refused() {
        let text = cfg(r#"{ split = "train", style = "suburban", size_m = [480], seed = 7 }"#)
            .replace("cfl = 1.5", "cfl = 50");
        let e = DatasetConfig::from_toml_str(&text, Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cfl = 50 is above 5"), "{e}");
    }

    #[test]
    fn the_shipped_config_is_valid() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train.toml");
        let c = DatasetConfig::load(&p).unwrap();
        let train = c.cities.iter().filter(|c| c.split == "train").count();
        assert!(train >= 24, "issue 6 asks for at least 24 training cities");
        for style in Style::ALL {
            assert!(c.cities.iter().any(|c| c.style == style.name()));
        }
        assert!(
            c.cities
                .iter()
                .all(|c| c.size_m.iter().all(|&s| s >= 480.0))
        );
    }

    #[test]
    fn the_fetch_config_is_valid_and_its_long_cities_reach_the_evaluation_fetch() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train_fetch.toml");
        let c = DatasetConfig::load(&p).unwrap();
        // 1.2 km along the wind (x, the first side), as long as sample cities A–D.
        let long: Vec<_> = c.cities.iter().filter(|c| c.size_m[0] >= 1200.0).collect();
        assert!(long.len() >= 8, "{} long cities", long.len());
        assert!(long.iter().any(|c| c.split == "val"));
        // Its 480 m cities are the first 12 of the shipped model's list.
        let shipped = DatasetConfig::load(&p.with_file_name("train.toml")).unwrap();
        let small: Vec<_> = c.cities.iter().filter(|c| c.size_m == [480.0]).collect();
        assert_eq!(small.len(), 12);
        for (a, b) in small.iter().zip(&shipped.cities) {
            assert_eq!((&a.style, a.seed, &a.split), (&b.style, b.seed, &b.split));
        }
    }

    #[test]
    fn rejects_reserved_seeds_bad_styles_and_duplicates() {
        let p = Path::new("t.toml");
        for (cities, needle) in [
            (
                r#"{ split = "train", style = "suburban", size_m = [480], seed = 1003 }"#,
                "reserved",
            ),
            (
                r#"{ split = "train", style = "gothic", size_m = [480], seed = 7 }"#,
                "unknown style",
            ),
            (
                r#"{ split = "test", style = "suburban", size_m = [480], seed = 7 }"#,
                "neither",
            ),
            (
                r#"{ split = "train", style = "suburban", size_m = [480], seed = 7 }, { split = "val", style = "suburban", size_m = [480], seed = 7 }"#,
                "twice",
            ),
            (
                r#"{ split = "val", style = "suburban", size_m = [480], seed = 7 }"#,
                "no city with split",
            ),
            (
                r#"{ split = "train", style = "suburban", size_m = [480], seed = 7, colour = 1 }"#,
                "colour",
            ),
        ] {
            let e = DatasetConfig::from_toml_str(&cfg(cities), p)
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{e}");
            assert!(e.contains("t.toml"), "{e}");
        }
        let e = DatasetConfig::from_toml_str("[trainer]\nlr = 1\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no [dataset] table"), "{e}");
    }
}
