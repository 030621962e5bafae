//! What every planning run loads first, shared by `geowind plan` and `geowind eval`: the
//! planner and vehicle settings, and the city's planning grid with its SDF.

use super::PlannerConfig;
use crate::city::{self, City};
use crate::energy::Vehicle;
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::windfield::{GridScalar, Interpolation};
use std::path::Path;

/// Planner settings and vehicle parameters: the given files over the shipped defaults.
pub fn settings(config: Option<&Path>, vehicle: Option<&Path>) -> Result<(PlannerConfig, Vehicle)> {
    let cfg = match config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    let vehicle = match vehicle {
        Some(p) => Vehicle::load(p)?,
        None => Vehicle::default(),
    };
    Ok((cfg, vehicle))
}

/// The planning grid of a city, which is the feature grid (dz 1.5 m up to 150 m) that the
/// pipeline's gridded wind fields live on, and the SDF on it (None for a city without
/// buildings: no clearance constraints, the SDF would be +∞). The flight band must lie inside
/// the grid.
pub fn geometry(c: &City, cfg: &PlannerConfig) -> Result<(Grid3, Option<GridScalar>)> {
    let fp = crate::features::FeatureParams::default();
    let vox = city::to_voxels(c, fp.dz_m, fp.top_m)?;
    let grid = vox.grid;
    let top = grid.origin[2] + grid.extent()[2];
    if cfg.z_max > top {
        return Err(Error::bad_arg(
            "--config",
            format!(
                "the flight band reaches z_max = {} m but the city grid ends at {top} m",
                cfg.z_max
            ),
            "lower z_max in the planner file",
        ));
    }
    let sdf = if vox.solid.iter().any(|&s| s != 0) {
        let d = crate::features::sdf::signed_distance(&vox);
        Some(GridScalar::new(grid, d, Interpolation::CatmullRom)?)
    } else {
        None
    };
    Ok((grid, sdf))
}
