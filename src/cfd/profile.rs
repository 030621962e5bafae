//! A prescribed (measured) inflow profile: mean speed U(z) and optionally the streamwise
//! turbulence intensity σ_u(z)/U(z), from a table of heights. Replaces the default power law
//! U(z) = SPEED (z/10 m)^0.15 of `boundary::Inflow` when given (docs/cfd.md, "Boundary
//! conditions"); without it the solver is unchanged.
//!
//! Between table heights U and the intensity are interpolated linearly. Above the highest
//! point both stay at its values. Below the lowest point U follows the power law through the
//! two lowest points (U → 0 at the ground), the intensity stays at its lowest value.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InflowProfile {
    /// Heights above ground, m, strictly increasing, all > 0.
    pub z: Vec<f64>,
    /// Mean speed along the wind, m/s.
    pub u: Vec<f64>,
    /// Streamwise turbulence intensity σ_u/U at each height, if measured.
    pub intensity: Option<Vec<f64>>,
    /// Length scale of the inflow perturbations, m: with it they are correlated over this
    /// distance across the inflow plane and over L / U in time (`boundary::Lattice`);
    /// without, white in space with the solver's 2 s correlation time.
    #[serde(default)]
    pub length_scale: Option<f64>,
    /// Across-wind (horizontal) and vertical turbulence intensities σ_v/U and σ_w/U at each
    /// height, if measured. With a `length_scale` they perturb the tangential inflow too
    /// (`boundary::Inflow`, "three-component inflow" in docs/cfd.md); absent, the inflow is
    /// as before and the profile serializes as before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_intensity: Option<CrossIntensity>,
}

/// σ_v/U (across the wind, horizontal) and σ_w/U (vertical) at the table's heights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CrossIntensity {
    pub lateral: Vec<f64>,
    pub vertical: Vec<f64>,
}

impl InflowProfile {
    /// Check the table: same lengths, ≥ 2 points, heights > 0 and increasing, speeds > 0.
    pub fn new(z: Vec<f64>, u: Vec<f64>, intensity: Option<Vec<f64>>) -> Result<Self> {
        let bad = |why: String| {
            Error::bad_arg(
                "inflow profile",
                why,
                "give at least two rows z,U with increasing z > 0 and U > 0",
            )
        };
        if z.len() < 2
            || z.len() != u.len()
            || intensity.as_ref().is_some_and(|t| t.len() != z.len())
        {
            return Err(bad(format!("{} heights and {} speeds", z.len(), u.len())));
        }
        if z.iter().any(|&v| !(v.is_finite() && v > 0.0)) || z.windows(2).any(|w| w[1] <= w[0]) {
            return Err(bad(
                "heights must be positive and strictly increasing".into()
            ));
        }
        if u.iter().any(|&v| !(v.is_finite() && v > 0.0)) {
            return Err(bad("speeds must be positive".into()));
        }
        if let Some(t) = &intensity
            && t.iter().any(|&v| !(v.is_finite() && v >= 0.0))
        {
            return Err(bad("turbulence intensities must be 0 or more".into()));
        }
        Ok(InflowProfile {
            z,
            u,
            intensity,
            length_scale: None,
            cross_intensity: None,
        })
    }

    /// The profile with across-wind and vertical intensities (σ_v/U, σ_w/U) at its heights.
    pub fn with_cross_intensity(mut self, lateral: Vec<f64>, vertical: Vec<f64>) -> Result<Self> {
        let n = self.z.len();
        if lateral.len() != n
            || vertical.len() != n
            || lateral
                .iter()
                .chain(&vertical)
                .any(|&v| !(v.is_finite() && v >= 0.0))
        {
            return Err(Error::bad_arg(
                "inflow profile",
                format!(
                    "{} lateral and {} vertical intensities for {n} heights, or one negative",
                    lateral.len(),
                    vertical.len()
                ),
                "give one σ_v/U and one σ_w/U of 0 or more per height",
            ));
        }
        self.cross_intensity = Some(CrossIntensity { lateral, vertical });
        Ok(self)
    }

    /// (σ_v/U, σ_w/U) at height z, if the table has them (held constant outside it).
    pub fn cross_intensity_at(&self, z: f64) -> Option<(f64, f64)> {
        let c = self.cross_intensity.as_ref()?;
        let (i, t) = self.bracket(z.max(self.z[0]));
        let at = |v: &[f64]| v[i] + t * (v[i + 1] - v[i]);
        Some((at(&c.lateral), at(&c.vertical)))
    }

    /// Linear interpolation of a table (zs, values), held constant outside it: to bring a
    /// quantity measured at other heights onto this profile's heights.
    pub fn resample(zs: &[f64], values: &[f64], at: &[f64]) -> Vec<f64> {
        at.iter()
            .map(|&z| {
                let i = zs.partition_point(|&v| v <= z);
                if i == 0 {
                    values[0]
                } else if i >= zs.len() {
                    values[zs.len() - 1]
                } else {
                    let t = (z - zs[i - 1]) / (zs[i] - zs[i - 1]);
                    values[i - 1] + t * (values[i] - values[i - 1])
                }
            })
            .collect()
    }

    /// Read a CSV of `z,U[,TI]` (m, m/s, fraction); lines starting with `#` and a first line
    /// that does not parse as numbers (a header) are skipped.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let (mut z, mut u, mut ti) = (Vec::new(), Vec::new(), Vec::new());
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<std::result::Result<f64, _>> =
                line.split(',').map(|c| c.trim().parse::<f64>()).collect();
            if cols.iter().any(|c| c.is_err()) {
                if z.is_empty() && n == 0 {
                    continue;
                }
                return Err(Error::bad_file(
                    path,
                    format!("line {} is not numbers: {line}", n + 1),
                    "write rows z,U or z,U,TI",
                ));
            }
            let cols: Vec<f64> = cols.into_iter().map(|c| c.unwrap()).collect();
            if !(2..=3).contains(&cols.len()) || (!ti.is_empty() && cols.len() != 3) {
                return Err(Error::bad_file(
                    path,
                    format!("line {} has {} columns", n + 1, cols.len()),
                    "write rows z,U or z,U,TI, the same number on every row",
                ));
            }
            z.push(cols[0]);
            u.push(cols[1]);
            if cols.len() == 3 {
                ti.push(cols[2]);
            }
        }
        let intensity = (!ti.is_empty()).then_some(ti);
        Self::new(z, u, intensity)
    }

    /// Bracket of z in the table: index i with z[i] ≤ z < z[i+1] and the weight of z[i+1].
    fn bracket(&self, z: f64) -> (usize, f64) {
        let i = self
            .z
            .partition_point(|&v| v <= z)
            .clamp(1, self.z.len() - 1)
            - 1;
        let t = ((z - self.z[i]) / (self.z[i + 1] - self.z[i])).clamp(0.0, 1.0);
        (i, t)
    }

    /// Mean speed at height z, m/s (0 at and below the ground).
    pub fn speed_at(&self, z: f64) -> f64 {
        if z <= 0.0 {
            return 0.0;
        }
        if z < self.z[0] {
            let alpha = (self.u[1] / self.u[0]).ln() / (self.z[1] / self.z[0]).ln();
            return self.u[0] * (z / self.z[0]).powf(alpha.max(0.0));
        }
        let (i, t) = self.bracket(z);
        self.u[i] + t * (self.u[i + 1] - self.u[i])
    }

    /// The fastest mean speed at or below `z_top`: the table's largest value there, or the
    /// speed at `z_top` if that is larger (the solver sizes its step by it).
    pub fn max_speed_below(&self, z_top: f64) -> f64 {
        self.z
            .iter()
            .zip(&self.u)
            .filter(|&(&z, _)| z <= z_top)
            .map(|(_, &u)| u)
            .fold(self.speed_at(z_top), f64::max)
    }

    /// Turbulence intensity at height z, if the table has one.
    pub fn intensity_at(&self, z: f64) -> Option<f64> {
        let ti = self.intensity.as_ref()?;
        let (i, t) = self.bracket(z.max(self.z[0]));
        Some(ti[i] + t * (ti[i + 1] - ti[i]))
    }

    /// The profile with heights and speeds scaled (z → z·length, U → U·speed).
    pub fn scaled(&self, length: f64, speed: f64) -> Self {
        InflowProfile {
            z: self.z.iter().map(|v| v * length).collect(),
            u: self.u.iter().map(|v| v * speed).collect(),
            intensity: self.intensity.clone(),
            length_scale: self.length_scale.map(|l| l * length),
            cross_intensity: self.cross_intensity.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> InflowProfile {
        InflowProfile::new(
            vec![1.0, 2.0, 4.0],
            vec![2.0, 3.0, 5.0],
            Some(vec![0.3, 0.2, 0.1]),
        )
        .unwrap()
    }

    #[test]
    fn interpolates_linearly_and_holds_the_top_value() {
        let p = table();
        assert_eq!(p.speed_at(1.0), 2.0);
        assert!((p.speed_at(1.5) - 2.5).abs() < 1e-12);
        assert!((p.speed_at(3.0) - 4.0).abs() < 1e-12);
        assert_eq!(p.speed_at(4.0), 5.0);
        assert_eq!(p.speed_at(40.0), 5.0);
        assert!((p.intensity_at(3.0).unwrap() - 0.15).abs() < 1e-12);
        assert_eq!(p.intensity_at(0.1), Some(0.3));
        assert_eq!(p.intensity_at(10.0), Some(0.1));
    }

    #[test]
    fn max_speed_below_takes_a_peak_inside_the_domain() {
        // Increasing table: the speed at the top.
        assert_eq!(table().max_speed_below(3.0), 4.0);
        // A channel-like table peaking below the top.
        let p = InflowProfile::new(vec![1.0, 2.0, 3.0], vec![2.0, 6.0, 3.0], None).unwrap();
        assert_eq!(p.max_speed_below(3.0), 6.0);
        assert_eq!(p.max_speed_below(1.5), 4.0);
    }

    #[test]
    fn cross_intensities_interpolate_and_resample_holds_the_ends() {
        let p = table()
            .with_cross_intensity(vec![0.2, 0.1, 0.0], vec![0.1, 0.1, 0.3])
            .unwrap();
        let (l, v) = p.cross_intensity_at(3.0).unwrap();
        assert!((l - 0.05).abs() < 1e-12 && (v - 0.2).abs() < 1e-12);
        assert_eq!(p.cross_intensity_at(0.1), Some((0.2, 0.1)));
        assert_eq!(table().cross_intensity_at(2.0), None);
        assert!(table().with_cross_intensity(vec![0.1], vec![0.1]).is_err());
        // Absent, the profile serializes exactly as before (checkpoint fingerprints).
        assert!(!serde_json::to_string(&table()).unwrap().contains("cross"));
        let r = InflowProfile::resample(&[1.0, 3.0], &[10.0, 30.0], &[0.5, 2.0, 5.0]);
        assert_eq!(r, vec![10.0, 20.0, 30.0]);
    }

    #[test]
    fn below_the_table_follows_the_power_law_of_the_two_lowest_points() {
        let p = table();
        let alpha = 1.5f64.ln() / 2f64.ln();
        assert!((p.speed_at(0.5) - 2.0 * 0.5f64.powf(alpha)).abs() < 1e-12);
        assert_eq!(p.speed_at(0.0), 0.0);
    }

    #[test]
    fn reads_a_csv_with_header_and_rejects_bad_tables() {
        let dir = std::env::temp_dir().join(format!("geowind_profile_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("p.csv");
        std::fs::write(&f, "z,U,TI\n# comment\n1,2,0.3\n2,3,0.2\n4,5,0.1\n").unwrap();
        assert_eq!(InflowProfile::read_csv(&f).unwrap(), table());
        std::fs::write(&f, "1,2\n2,3\n").unwrap();
        let p = InflowProfile::read_csv(&f).unwrap();
        assert_eq!(p.intensity, None);
        std::fs::write(&f, "2,2\n1,3\n").unwrap();
        assert!(InflowProfile::read_csv(&f).is_err());
        std::fs::write(&f, "1,2\n2,x\n").unwrap();
        assert!(InflowProfile::read_csv(&f).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
