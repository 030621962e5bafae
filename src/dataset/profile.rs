//! The height-only profile baseline: the mean urban-interior wind profile of the training CFD,
//! normalized by U_ref (DESIGN.md §8, "Profile"). Planning with it at wind (U, DIR) uses
//! U · u_over_uref(z) along the wind direction.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const PROFILE_FORMAT: &str = "geowind-profile/1";

/// Per-layer means of one city's interior fluid cells (reference frame, velocity / U_ref).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CityProfile {
    /// Streamwise (u), lateral (v) and vertical (w) means per layer; NaN where a layer of the
    /// interior has no fluid cell.
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub w: Vec<f64>,
    /// Fluid fraction of the interior per layer.
    pub fluid_fraction: Vec<f64>,
}

/// Interior column range [i0, i1) × [j0, j1): `edge_fraction` of each side left out at every
/// edge, so the inflow adjustment zone and the building-free margin do not count.
pub fn interior(nx: usize, ny: usize, edge_fraction: f64) -> [usize; 4] {
    let cut = |n: usize| ((n as f64 * edge_fraction).round() as usize).min(n.saturating_sub(1) / 2);
    let (ci, cj) = (cut(nx), cut(ny));
    [ci, nx - ci, cj, ny - cj]
}

/// Layer means of `target` (nz, ny, nx, 3) over fluid cells of the interior columns.
pub fn city_profile(
    target: &[f32],
    fluid: &[u8],
    dims: [usize; 3],
    interior: [usize; 4],
) -> CityProfile {
    let [nz, ny, nx] = dims;
    let [i0, i1, j0, j1] = interior;
    let mut p = CityProfile {
        u: vec![f64::NAN; nz],
        v: vec![f64::NAN; nz],
        w: vec![f64::NAN; nz],
        fluid_fraction: vec![0.0; nz],
    };
    for k in 0..nz {
        let (mut s, mut n) = ([0.0f64; 3], 0usize);
        for j in j0..j1 {
            for i in i0..i1 {
                let c = (k * ny + j) * nx + i;
                if fluid[c] != 0 {
                    for (a, sum) in s.iter_mut().enumerate() {
                        *sum += f64::from(target[3 * c + a]);
                    }
                    n += 1;
                }
            }
        }
        p.fluid_fraction[k] = n as f64 / ((i1 - i0) * (j1 - j0)) as f64;
        if n > 0 {
            p.u[k] = s[0] / n as f64;
            p.v[k] = s[1] / n as f64;
            p.w[k] = s[2] / n as f64;
        }
    }
    p
}

/// The baseline written to profile.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub format: String,
    pub u_ref: f64,
    pub dir_ref: f64,
    pub dz: f64,
    /// Cell-centre heights, m.
    pub z_m: Vec<f64>,
    /// Mean streamwise velocity / U_ref, the baseline itself.
    pub u_over_uref: Vec<f64>,
    /// Mean vertical velocity / U_ref (for information; the baseline is horizontal).
    pub w_over_uref: Vec<f64>,
    /// Interior fluid fraction, mean over cities.
    pub fluid_fraction: Vec<f64>,
    /// How it was made: cities averaged and the interior rule.
    pub source: serde_json::Value,
}

/// City-weighted mean of the cities' profiles (each city counts once, whatever its size).
/// Layers where no city has interior fluid take the nearest layer above that has (the baseline
/// must be defined at every height the planner may query; near the ground this only matters
/// inside buildings).
pub fn combine(
    profiles: &[(String, CityProfile)],
    dz: f64,
    u_ref: f64,
    dir_ref: f64,
    edge_fraction: f64,
) -> Result<Profile> {
    let nz = profiles
        .iter()
        .map(|(_, p)| p.u.len())
        .min()
        .ok_or_else(|| Error::Numerical("no training city to build the profile from".into()))?;
    let mean = |f: &dyn Fn(&CityProfile) -> &Vec<f64>| -> Vec<f64> {
        (0..nz)
            .map(|k| {
                let vals: Vec<f64> = profiles
                    .iter()
                    .map(|(_, p)| f(p)[k])
                    .filter(|v| v.is_finite())
                    .collect();
                if vals.is_empty() {
                    f64::NAN
                } else {
                    vals.iter().sum::<f64>() / vals.len() as f64
                }
            })
            .collect()
    };
    let mut u = mean(&|p| &p.u);
    let mut w = mean(&|p| &p.w);
    let ff = mean(&|p| &p.fluid_fraction);
    let first = u
        .iter()
        .position(|v| v.is_finite())
        .ok_or_else(|| Error::Numerical("no interior fluid cell in any training city".into()))?;
    for k in 0..first {
        u[k] = u[first];
        w[k] = w[first];
    }
    for k in first..nz {
        if !u[k].is_finite() {
            u[k] = u[k - 1];
            w[k] = w[k - 1];
        }
    }
    Ok(Profile {
        format: PROFILE_FORMAT.into(),
        u_ref,
        dir_ref,
        dz,
        z_m: (0..nz).map(|k| (k as f64 + 0.5) * dz).collect(),
        u_over_uref: u,
        w_over_uref: w,
        fluid_fraction: ff,
        source: serde_json::json!({
            "cities": profiles.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>(),
            "weighting": "each city's interior layer mean counts once",
            "interior": format!("columns at least {edge_fraction} of the side from every edge; fluid cells only"),
        }),
    })
}

impl Profile {
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("profile serializes");
        crate::io::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interior_leaves_out_the_edges() {
        assert_eq!(interior(120, 100, 0.2), [24, 96, 20, 80]);
        assert_eq!(interior(3, 3, 0.4), [1, 2, 1, 2]);
    }

    #[test]
    fn city_profile_is_the_mean_over_interior_fluid_cells() {
        // 2 layers, 4 × 4 columns; interior [1, 3) × [1, 3).
        let dims = [2, 4, 4];
        let n = 32;
        let mut target = vec![0f32; 3 * n];
        let mut fluid = vec![1u8; n];
        for c in 0..n {
            target[3 * c] = c as f32;
        }
        // Layer 0: one interior cell solid (k=0, j=1, i=1 → c = 5).
        fluid[5] = 0;
        target[15] = 0.0;
        let p = city_profile(&target, &fluid, dims, [1, 3, 1, 3]);
        // Layer 0 interior cells: 5 (solid), 6, 9, 10 → mean of 6, 9, 10.
        assert!((p.u[0] - 25.0 / 3.0).abs() < 1e-12);
        assert!((p.fluid_fraction[0] - 0.75).abs() < 1e-12);
        // Layer 1: 21, 22, 25, 26.
        assert!((p.u[1] - 23.5).abs() < 1e-12);
    }

    #[test]
    fn combine_weights_cities_equally_and_fills_solid_layers() {
        let a = CityProfile {
            u: vec![f64::NAN, 1.0, 2.0],
            v: vec![0.0; 3],
            w: vec![f64::NAN, 0.0, 0.0],
            fluid_fraction: vec![0.0, 0.5, 1.0],
        };
        let b = CityProfile {
            u: vec![f64::NAN, 3.0, f64::NAN],
            ..a.clone()
        };
        let p = combine(&[("a".into(), a), ("b".into(), b)], 1.5, 4.0, 270.0, 0.2).unwrap();
        assert_eq!(p.u_over_uref, vec![2.0, 2.0, 2.0]);
        assert_eq!(p.z_m, vec![0.75, 2.25, 3.75]);
        assert!(combine(&[], 1.5, 4.0, 270.0, 0.2).is_err());
    }
}
