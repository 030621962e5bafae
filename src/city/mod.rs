//! City geometry: building height maps (2.5D) and 3D occupancy, loading with validation,
//! voxelization, rotation into the wind frame, statistics, and synthetic cities.

pub mod footprint;
pub mod import;
pub mod rotate;
pub mod stats;
pub mod synth;
pub mod voxel;

use crate::error::{Error, Result};
use crate::grid::DEFAULT_DX;
use crate::io::{npy, sidecar::Sidecar};
use std::path::Path;

/// Building heights above ground on a horizontal grid, row-major `[ny][nx]`, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    pub nx: usize,
    pub ny: usize,
    pub dx: f64,
    pub dy: f64,
    /// South-west corner in the city frame, metres.
    pub origin: [f64; 2],
    pub heights: Vec<f32>,
}

impl HeightMap {
    pub fn new(nx: usize, ny: usize, dx: f64, dy: f64) -> Self {
        HeightMap {
            nx,
            ny,
            dx,
            dy,
            origin: [0.0, 0.0],
            heights: vec![0.0; nx * ny],
        }
    }

    #[inline]
    pub fn at(&self, j: usize, i: usize) -> f32 {
        self.heights[j * self.nx + i]
    }

    pub fn max_height(&self) -> f32 {
        self.heights.iter().copied().fold(0.0, f32::max)
    }

    /// Write `F.npy` (float32) and its sidecar `F.json`.
    pub fn save(
        &self,
        path: &Path,
        extra: serde_json::Map<String, serde_json::Value>,
    ) -> Result<()> {
        npy::write(path, &[self.ny, self.nx], &self.heights)?;
        Sidecar {
            dx: Some(self.dx),
            dy: Some(self.dy),
            origin: Some(vec![self.origin[0], self.origin[1], 0.0]),
            extra,
            ..Default::default()
        }
        .write_for(path)
    }
}

/// 3D solid/fluid voxels on a grid: 1 = building, 0 = air, C-order `[nz][ny][nx]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Voxels {
    pub grid: crate::grid::Grid3,
    pub solid: Vec<u8>,
}

/// A city as read from disk: a height map, or 3D occupancy for geometry with overhangs.
#[derive(Debug, Clone)]
pub enum City {
    Heights(HeightMap),
    Voxels(Voxels),
}

/// Notes about how a city was read, for the user (e.g. "no sidecar, assuming 4 m").
pub type LoadNotes = Vec<String>;

/// Read a city from `.npy`: a 2D float height map `(ny, nx)` or 3D bool/uint8 occupancy
/// `(nz, ny, nx)`. `cell` overrides the horizontal spacing (metres); `dz` is the vertical
/// spacing assumed for occupancy without a sidecar.
pub fn load(path: &Path, cell: Option<f64>, dz: f64) -> Result<(City, LoadNotes)> {
    let mut notes = Vec::new();
    if let Some(c) = cell
        && !crate::io::sidecar::plausible_cell_m(c)
    {
        return Err(Error::bad_arg(
            "--cell",
            format!(
                "{} is not a cell size between {} and {} m",
                crate::error::show_number(c),
                crate::io::sidecar::MIN_CELL_M,
                crate::io::sidecar::MAX_CELL_M
            ),
            "give the horizontal cell size in metres, e.g. --cell 4",
        ));
    }
    let sc = Sidecar::read_for(path)?;
    let header = npy::read_header(path)?;
    // Estimate before reading: the file is converted to f64 (8 bytes a cell) on load.
    let cells: u64 = header.shape.iter().map(|&s| s as u64).product();
    crate::memory::ensure_fits(
        &format!("reading {}", path.display()),
        cells.saturating_mul(8),
        "crop the city or coarsen it (e.g. resample to 4 m cells) before loading",
    )?;
    if header.kind == npy::Kind::Other {
        return Err(Error::bad_file(
            path,
            format!(
                "has dtype {}; a city is float32/float64 heights (ny, nx) or bool/uint8 occupancy (nz, ny, nx)",
                header.descr
            ),
            "convert heights with array.astype(numpy.float32), occupancy with .astype(numpy.uint8)",
        ));
    }
    let (dx, dy) = match (cell, &sc) {
        (Some(c), _) => (c, c),
        (None, Some(s)) => s.require_horizontal(path)?,
        (None, None) => {
            notes.push(format!(
                "{}: no sidecar {} found; assuming {DEFAULT_DX} m cells (pass --cell to change)",
                path.display(),
                crate::io::sidecar::path_for(path).display()
            ));
            (DEFAULT_DX, DEFAULT_DX)
        }
    };
    let origin = sc
        .as_ref()
        .and_then(|s| s.origin.clone())
        .unwrap_or_else(|| vec![0.0, 0.0, 0.0]);
    match header.shape.len() {
        2 => {
            let arr = npy::read_float(path, &[2], "a building height map")?;
            validate_heights(path, &arr)?;
            let (ny, nx) = (arr.shape[0], arr.shape[1]);
            Ok((
                City::Heights(HeightMap {
                    nx,
                    ny,
                    dx,
                    dy,
                    origin: [origin[0], origin[1]],
                    heights: arr.data.iter().map(|&v| v as f32).collect(),
                }),
                notes,
            ))
        }
        3 => {
            let arr = npy::read_mask(path, &[3], "3D occupancy")?;
            let dz = sc.as_ref().and_then(|s| s.dz).unwrap_or(dz);
            let grid = crate::grid::Grid3 {
                nx: arr.shape[2],
                ny: arr.shape[1],
                nz: arr.shape[0],
                dx,
                dy,
                dz,
                origin: [origin[0], origin[1], origin.get(2).copied().unwrap_or(0.0)],
            };
            Ok((
                City::Voxels(Voxels {
                    grid,
                    solid: arr.data,
                }),
                notes,
            ))
        }
        _ => Err(Error::bad_file(
            path,
            format!(
                "has {} dimensions (shape {:?}); a city is a 2D height map (ny, nx) or 3D occupancy (nz, ny, nx)",
                header.shape.len(),
                header.shape
            ),
            "save building heights as a 2D float array, or occupancy as a 3D bool/uint8 array",
        )),
    }
}

/// Tallest height accepted (m): above every building on Earth (828 m). Taller values are
/// elevations above sea level or another unit, and would make every cell solid.
pub const MAX_HEIGHT_M: f64 = 1000.0;

fn validate_heights(path: &Path, arr: &npy::Array<f64>) -> Result<()> {
    let nx = arr.shape[1];
    let mut bad_nonfinite = 0usize;
    let mut bad_negative = 0usize;
    let mut bad_tall = 0usize;
    let mut first: Option<(usize, f64)> = None;
    for (n, &v) in arr.data.iter().enumerate() {
        let bad = if !v.is_finite() {
            bad_nonfinite += 1;
            true
        } else if v < 0.0 {
            bad_negative += 1;
            true
        } else if v > MAX_HEIGHT_M {
            bad_tall += 1;
            true
        } else {
            false
        };
        if bad && first.is_none() {
            first = Some((n, v));
        }
    }
    if let Some((n, v)) = first {
        let (j, i) = (n / nx, n % nx);
        let mut what = Vec::new();
        if bad_nonfinite > 0 {
            what.push(format!("{bad_nonfinite} NaN/inf"));
        }
        if bad_negative > 0 {
            what.push(format!("{bad_negative} negative"));
        }
        if bad_tall > 0 {
            what.push(format!("{bad_tall} above {MAX_HEIGHT_M} m"));
        }
        let fix = if bad_nonfinite + bad_negative > 0 {
            "replace missing heights with 0 (open ground), e.g. numpy.nan_to_num(h, nan=0).clip(0)"
        } else {
            "give building heights above ground in metres: subtract the terrain elevation, convert feet or centimetres"
        };
        return Err(Error::bad_file(
            path,
            format!(
                "has {} height value(s), first {} at row {j}, column {i}; heights are metres above ground",
                what.join(" and "),
                crate::error::show_number(v)
            ),
            fix,
        ));
    }
    Ok(())
}

/// Voxelize any city onto a grid of vertical spacing `dz` reaching at least `top` metres.
pub fn to_voxels(city: &City, dz: f64, top: f64) -> Result<Voxels> {
    match city {
        City::Heights(h) => voxel::voxelize(h, dz, top),
        City::Voxels(v) => Ok(v.clone()),
    }
}
