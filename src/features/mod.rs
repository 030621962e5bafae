//! Geometry features, the neural operator's input (DESIGN.md §3; the channel list, units and
//! normalization are specified in docs/features.md). They are computed on the voxelized city in
//! the reference-wind frame: the height map is rotated by Q_θ first, then voxelized.

pub mod mddf;
pub mod sdf;

use crate::city::rotate::{self, WindFrame};
use crate::city::{City, HeightMap, Voxels, voxel};
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::wind::Wind;
use mddf::{LaneMask, Plane, RAY_LANES, Reach, Side, SweepScratch};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Version of the channel list, order, units and normalization. Trained weights record it and
/// the model loader refuses a mismatch.
pub const FEATURES_VERSION: &str = "gw-features-v1";

/// Channel names in order; see docs/features.md.
pub const CHANNELS: [&str; 17] = [
    "occupancy",
    "sdf",
    "height",
    "mddf_h_c0",
    "mddf_h_c1",
    "mddf_h_s1",
    "mddf_h_c2",
    "mddf_h_s2",
    "mddf_h_c3",
    "mddf_h_s3",
    "mddf_v_c0",
    "mddf_v_c1",
    "mddf_v_s1",
    "mddf_v_c2",
    "mddf_v_s2",
    "mddf_v_c3",
    "mddf_v_s3",
];

pub const N_CHANNELS: usize = CHANNELS.len();
/// Channels per compressed MDDF group: mode 0 plus (cos, sin) of modes 1..=3.
const MDDF_GROUP: usize = 7;
// The vertical MDDF's channels end the list (`vertical_mddf` writes them in place).
const _: () = assert!(3 + 2 * MDDF_GROUP == N_CHANNELS);
const DEFAULT_PARAMS: &str = include_str!("../../configs/features.toml");

/// Settings of the feature computation (configs/features.toml).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureParams {
    pub top_m: f64,
    pub dz_m: f64,
    pub horizontal_rays: usize,
    pub vertical_rays: usize,
    pub angular_modes: usize,
    pub ray_sublines: usize,
    pub distance_cap_m: f64,
    pub sdf_scale_m: f64,
    pub height_scale_m: f64,
}

impl Default for FeatureParams {
    fn default() -> Self {
        toml::from_str(DEFAULT_PARAMS).expect("configs/features.toml is valid")
    }
}

impl FeatureParams {
    /// Read a user's features config file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let p: FeatureParams = toml::from_str(&text).map_err(|e| {
            Error::bad_file(
                path,
                format!("is not a valid features config ({e})"),
                "start from configs/features.toml and change values only",
            )
        })?;
        p.validate(path)?;
        Ok(p)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let positive = [
            ("top_m", self.top_m),
            ("dz_m", self.dz_m),
            ("distance_cap_m", self.distance_cap_m),
            ("sdf_scale_m", self.sdf_scale_m),
            ("height_scale_m", self.height_scale_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::bad_file(
                    path,
                    format!("{name} = {v}; it must be a positive number of metres"),
                    format!("set {name} as in configs/features.toml"),
                ));
            }
        }
        if self.angular_modes != 3 {
            return Err(Error::bad_file(
                path,
                format!(
                    "angular_modes = {}; the channel layout {FEATURES_VERSION} keeps exactly 3",
                    self.angular_modes
                ),
                "set angular_modes = 3",
            ));
        }
        // Odd counts only: an even count puts a sub-line exactly half a cell off the centre
        // line, where rounding ties break the exact symmetry under 90° turns.
        if !(1..=15).contains(&self.ray_sublines) || self.ray_sublines.is_multiple_of(2) {
            return Err(Error::bad_file(
                path,
                format!(
                    "ray_sublines = {}; it must be odd, 1 to 15",
                    self.ray_sublines
                ),
                "set ray_sublines = 3 (the default)",
            ));
        }
        for (name, v) in [
            ("horizontal_rays", self.horizontal_rays),
            ("vertical_rays", self.vertical_rays),
        ] {
            if v < 2 * self.angular_modes + 1 {
                return Err(Error::bad_file(
                    path,
                    format!(
                        "{name} = {v} rays cannot resolve {} angular modes",
                        self.angular_modes
                    ),
                    format!(
                        "use at least {} rays (32 is the default)",
                        2 * self.angular_modes + 1
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Feature volume, channel-last `[nz][ny][nx][N_CHANNELS]`, on `grid` in the reference frame.
#[derive(Debug, Clone)]
pub struct Features {
    pub grid: Grid3,
    pub frame: WindFrame,
    /// 1 where the reference-frame column lies inside the original city, `[ny][nx]`.
    pub inside: Vec<u8>,
    pub data: Vec<f32>,
    pub params: FeatureParams,
}

impl Features {
    #[inline]
    pub fn at(&self, k: usize, j: usize, i: usize, c: usize) -> f32 {
        self.data[self.grid.idx(k, j, i) * N_CHANNELS + c]
    }

    /// Write `F.npy` `(nz, ny, nx, 17)` float32 and the sidecar describing channels and frame.
    pub fn save(&self, path: &Path, wind: &Wind) -> Result<()> {
        let g = &self.grid;
        crate::io::npy::write(path, &[g.nz, g.ny, g.nx, N_CHANNELS], &self.data)?;
        let mut extra = serde_json::Map::new();
        extra.insert("features_version".into(), FEATURES_VERSION.into());
        extra.insert("channels".into(), serde_json::json!(CHANNELS));
        extra.insert(
            "params".into(),
            serde_json::to_value(&self.params).expect("params"),
        );
        extra.insert(
            "frame".into(),
            serde_json::json!({
                "description": "reference-wind frame: p_ref = Q(theta) (p_city - centre_city) + centre_ref",
                "theta_rad": self.frame.theta,
                "centre_city": self.frame.centre_city,
                "centre_ref": self.frame.centre_ref,
            }),
        );
        crate::io::sidecar::Sidecar {
            dx: Some(g.dx),
            dy: Some(g.dy),
            dz: Some(g.dz),
            origin: Some(g.origin.to_vec()),
            wind: Some(*wind),
            source: Some("features".into()),
            extra,
        }
        .write_for(path)
    }
}

/// Wall-clock seconds of each stage, for `--timings`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    pub rotate: f64,
    pub voxelize: f64,
    pub sdf: f64,
    pub mddf_horizontal: f64,
    pub mddf_vertical: f64,
    pub assemble: f64,
}

impl Timings {
    pub fn total(&self) -> f64 {
        self.rotate
            + self.voxelize
            + self.sdf
            + self.mddf_horizontal
            + self.mddf_vertical
            + self.assemble
    }
}

impl std::fmt::Display for Timings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows = [
            ("rotate", self.rotate),
            ("voxelize", self.voxelize),
            ("SDF", self.sdf),
            ("horizontal MDDF", self.mddf_horizontal),
            ("vertical MDDF", self.mddf_vertical),
            ("assemble", self.assemble),
            ("total", self.total()),
        ];
        for (name, s) in rows {
            writeln!(f, "  {name:<16} {:>8.3} s", s)?;
        }
        Ok(())
    }
}

/// Bytes the feature computation holds at its peak, per cell: output, the SDF and its two
/// squared-distance passes, and the voxels (the vertical MDDF's lanes are per-thread scratch).
const BYTES_PER_CELL: u64 = (N_CHANNELS as u64 + 3) * 4 + 1;

/// Features for a city under a background wind: rotate into the reference frame, voxelize,
/// compute. DIR 270 takes the unrotated path exactly.
pub fn for_city(city: &City, wind: &Wind, params: &FeatureParams) -> Result<(Features, Timings)> {
    let (r, mut tm) = reference_voxels(city, wind, params, true)?;
    let (data, t) = compute(&r.voxels, params);
    tm.sdf = t.sdf;
    tm.mddf_horizontal = t.mddf_horizontal;
    tm.mddf_vertical = t.mddf_vertical;
    tm.assemble = t.assemble;
    Ok((
        Features {
            grid: r.voxels.grid,
            frame: r.frame,
            inside: r.inside,
            data,
            params: params.clone(),
        },
        tm,
    ))
}

/// A city rotated into the reference-wind frame and voxelized: the grid features are
/// computed on.
#[derive(Debug, Clone)]
pub struct ReferenceVoxels {
    pub voxels: Voxels,
    pub frame: WindFrame,
    /// 1 where the reference-frame column lies inside the original city, `[ny][nx]`.
    pub inside: Vec<u8>,
}

/// Rotate a city into the reference frame (exactly as [`for_city`] does: DIR 270 performs no
/// rotation, quarter turns are index permutations) and voxelize it. With `check_features_memory`
/// the whole-domain feature computation is checked against free memory first.
pub fn reference_voxels(
    city: &City,
    wind: &Wind,
    params: &FeatureParams,
    check_features_memory: bool,
) -> Result<(ReferenceVoxels, Timings)> {
    let mut tm = Timings::default();
    let t0 = Instant::now();
    let turns = wind.quarter_turns();
    let theta = wind.yaw_to_reference();
    let check = |nx: usize, ny: usize, nz: usize| -> Result<()> {
        if check_features_memory {
            check_memory(nx, ny, nz)
        } else {
            Ok(())
        }
    };
    let (vox, frame, inside) = match city {
        City::Heights(h) => {
            let (rot, frame, inside) = if turns == Some(0) {
                let c = [
                    h.origin[0] + 0.5 * h.nx as f64 * h.dx,
                    h.origin[1] + 0.5 * h.ny as f64 * h.dy,
                ];
                (None, WindFrame::identity(c), vec![1u8; h.nx * h.ny])
            } else {
                let r = rotate::to_reference(h, theta, turns);
                (Some(r.heights), r.frame, r.inside)
            };
            let hm: &HeightMap = rot.as_ref().unwrap_or(h);
            check(hm.nx, hm.ny, voxel::layers_for(params.top_m, params.dz_m))?;
            tm.rotate = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let vox = voxel::voxelize(hm, params.dz_m, params.top_m)?;
            tm.voxelize = t1.elapsed().as_secs_f64();
            (vox, frame, inside)
        }
        City::Voxels(v) => {
            let g = v.grid;
            let c = [
                g.origin[0] + 0.5 * g.nx as f64 * g.dx,
                g.origin[1] + 0.5 * g.ny as f64 * g.dy,
            ];
            if turns == Some(0) {
                check(g.nx, g.ny, g.nz)?;
                (v.clone(), WindFrame::identity(c), vec![1u8; g.nx * g.ny])
            } else {
                // Rotate layer by layer, exactly as a height map of 0/1 values.
                let layer = g.nx * g.ny;
                let mut rotated = Vec::new();
                let mut frame = WindFrame::identity(c);
                let mut inside = Vec::new();
                let mut dims = (0, 0, [0.0; 2]);
                for k in 0..g.nz {
                    let mut hm = HeightMap::new(g.nx, g.ny, g.dx, g.dy);
                    hm.origin = [g.origin[0], g.origin[1]];
                    for (h, &s) in hm
                        .heights
                        .iter_mut()
                        .zip(&v.solid[k * layer..(k + 1) * layer])
                    {
                        *h = f32::from(s);
                    }
                    let r = rotate::to_reference(&hm, theta, turns);
                    if k == 0 {
                        check(r.heights.nx, r.heights.ny, g.nz)?;
                        dims = (r.heights.nx, r.heights.ny, r.heights.origin);
                        frame = r.frame;
                        inside = r.inside;
                    }
                    rotated.extend(r.heights.heights.iter().map(|&h| u8::from(h > 0.5)));
                }
                let grid = Grid3 {
                    nx: dims.0,
                    ny: dims.1,
                    origin: [dims.2[0], dims.2[1], g.origin[2]],
                    ..g
                };
                tm.rotate = t0.elapsed().as_secs_f64();
                (
                    Voxels {
                        grid,
                        solid: rotated,
                    },
                    frame,
                    inside,
                )
            }
        }
    };
    Ok((
        ReferenceVoxels {
            voxels: vox,
            frame,
            inside,
        },
        tm,
    ))
}

/// A horizontal window of a voxel grid: columns `i0..i0 + nx`, rows `j0..j0 + ny`, all layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub i0: usize,
    pub j0: usize,
    pub nx: usize,
    pub ny: usize,
}

/// Features of the window `w` of `vox` only: the voxels are cropped to `w`, and the MDDF lines
/// are anchored at the centre of the whole grid, so they are the whole grid's lines. Away from
/// the window's lateral edges the result equals [`compute`] on the whole grid: every ray and
/// SDF value is capped at `distance_cap_m`, so a cell at least `distance_cap_m` plus a cell from
/// every cut edge sees exactly the obstacles it sees in the whole domain
/// (`windowed_features_equal_full` in tests/predict.rs checks bit-identity). Returns the cropped
/// grid, the data (channel-last on that grid) and the timings.
pub fn compute_window(
    vox: &Voxels,
    w: Window,
    params: &FeatureParams,
) -> Result<(Grid3, Vec<f32>, Timings)> {
    compute_window_needed(vox, w, params, None)
}

/// The cells of a window whose features a caller needs: per window row j, sorted disjoint
/// column ranges `[i0, i1)`, in the layers `layers` (k0..k1; all layers when None).
#[derive(Debug, Clone, Default)]
pub struct Needed {
    pub rows: Vec<Vec<(usize, usize)>>,
    pub layers: Option<(usize, usize)>,
}

impl Needed {
    /// The needed layers k0..k1 of a grid of `nz` layers.
    fn layer_range(needed: Option<&Needed>, nz: usize) -> (usize, usize) {
        match needed.and_then(|n| n.layers) {
            Some((k0, k1)) => (k0.min(nz), k1.min(nz)),
            None => (0, nz),
        }
    }
}

/// [`compute_window`] for the `needed` cells only (all of them with `None`): at those cells
/// the result is the same numbers, bit for bit; every other cell is 0. The MDDF lines are
/// walked only where rays from needed cells can reach before the distance cap (the needed
/// cells dilated by the cap plus two cells along each axis, [`mddf::Reach`]), the angular
/// sums are formed and the channels assembled only at needed cells, vertical planes without a
/// needed cell are skipped, and horizontal planes outside the needed layers are not swept.
/// The SDF's first two passes still cover the whole window; its vertical pass only the
/// needed columns.
pub fn compute_window_needed(
    vox: &Voxels,
    w: Window,
    params: &FeatureParams,
    needed: Option<&Needed>,
) -> Result<(Grid3, Vec<f32>, Timings)> {
    let g = vox.grid;
    if w.nx == 0 || w.ny == 0 || w.i0 + w.nx > g.nx || w.j0 + w.ny > g.ny {
        return Err(Error::bad_arg(
            "window",
            format!("{w:?} does not lie inside the {} × {} grid", g.nx, g.ny),
            "clip the window to the grid",
        ));
    }
    if let Some(n) = needed {
        let ok = n.rows.len() == w.ny
            && n.rows.iter().all(|r| {
                r.iter().all(|&(a, b)| a < b && b <= w.nx) && r.windows(2).all(|p| p[0].1 <= p[1].0)
            });
        if !ok {
            return Err(Error::bad_arg(
                "needed",
                "the needed columns are not sorted disjoint ranges inside the window, one list per row",
                "give one list of [i0, i1) ranges per window row",
            ));
        }
    }
    check_memory(w.nx, w.ny, g.nz)?;
    let grid = Grid3 {
        nx: w.nx,
        ny: w.ny,
        origin: [
            g.origin[0] + w.i0 as f64 * g.dx,
            g.origin[1] + w.j0 as f64 * g.dy,
            g.origin[2],
        ],
        ..g
    };
    let mut solid = Vec::with_capacity(grid.len());
    for k in 0..g.nz {
        for j in w.j0..w.j0 + w.ny {
            let row = (k * g.ny + j) * g.nx;
            solid.extend_from_slice(&vox.solid[row + w.i0..row + w.i0 + w.nx]);
        }
    }
    let crop = Voxels { grid, solid };
    // Whole-grid centre in window cells, minus the window's own centre.
    let anchor = [
        0.5 * (g.nx as f64 - 1.0) - w.i0 as f64 - 0.5 * (w.nx as f64 - 1.0),
        0.5 * (g.ny as f64 - 1.0) - w.j0 as f64 - 0.5 * (w.ny as f64 - 1.0),
    ];
    let (data, tm) = compute_anchored(&crop, params, anchor, needed);
    Ok((grid, data, tm))
}

/// Reach margins (cells along x and y): the distance cap plus two cells.
fn reach_margins(g: &Grid3, params: &FeatureParams) -> (i64, i64) {
    let cap = params.distance_cap_m;
    (
        (cap / g.dx).ceil() as i64 + 2,
        (cap / g.dy).ceil() as i64 + 2,
    )
}

/// The horizontal planes' reach region of the needed columns: every needed cell's box of
/// ±mx columns and ±my rows, as per-column and per-row hulls (a superset of the union).
fn horizontal_reach(g: &Grid3, needed: &Needed, params: &FeatureParams) -> Reach {
    let (mx, my) = reach_margins(g, params);
    let (nx, ny) = (g.nx as i64, g.ny as i64);
    let empty = (i64::MAX, i64::MIN);
    // Per row: the hull of needed columns; per column: the hull of needed rows.
    let mut row_hull = vec![empty; g.ny];
    let mut col_hull = vec![empty; g.nx];
    for (j, ranges) in needed.rows.iter().enumerate() {
        for &(a, b) in ranges {
            let h = &mut row_hull[j];
            *h = (h.0.min(a as i64), h.1.max(b as i64));
            for c in &mut col_hull[a..b] {
                *c = (c.0.min(j as i64), c.1.max(j as i64 + 1));
            }
        }
    }
    let dilate = |hull: &[(i64, i64)], n: i64, along: i64, across: i64| -> Vec<(i64, i64)> {
        (0..n)
            .map(|t| {
                let (lo, hi) = ((t - along).max(0), (t + along).min(n - 1));
                let (a, b) = hull[lo as usize..=hi as usize]
                    .iter()
                    .fold(empty, |acc, h| (acc.0.min(h.0), acc.1.max(h.1)));
                if a < b {
                    (a - across, b + across)
                } else {
                    (0, 0)
                }
            })
            .collect()
    };
    Reach {
        a_cols: dilate(&col_hull, nx, mx, my),
        b_rows: dilate(&row_hull, ny, my, mx),
    }
}

fn check_memory(nx: usize, ny: usize, nz: usize) -> Result<()> {
    let cells = (nx as u64) * (ny as u64) * (nz as u64);
    crate::memory::ensure_fits(
        &format!("features on a {nx}×{ny}×{nz} grid"),
        cells.saturating_mul(BYTES_PER_CELL),
        "lower top_m in a features config (--config), crop the city, or use coarser cells (--cell)",
    )
}

/// A run of consecutive layers with one solid pattern: its first layer and the output of each.
type LayerRun<'a> = (usize, Vec<&'a mut [f32]>);

/// Accumulator lanes per cell: the 7 compressed MDDF channels padded to 8, so each ray's
/// contribution to a cell is one 8-wide multiply-add.
const LANES: usize = 8;

/// All channels on a voxel grid (no rotation), channel-last. Returns the data and the timings
/// of the SDF, MDDF and assembly stages.
pub fn compute(vox: &Voxels, params: &FeatureParams) -> (Vec<f32>, Timings) {
    compute_anchored(vox, params, [0.0; 2], None)
}

/// [`compute`] with the horizontal MDDF lines anchored `anchor` cells (x, y) off the grid centre.
/// Only the `needed` columns are computed when given (see [`compute_window_needed`]).
fn compute_anchored(
    vox: &Voxels,
    params: &FeatureParams,
    anchor: [f64; 2],
    needed: Option<&Needed>,
) -> (Vec<f32>, Timings) {
    let mut tm = Timings::default();
    let g = vox.grid;
    let t = Instant::now();
    let (k_lo, k_hi) = Needed::layer_range(needed, g.nz);
    let sdf = sdf::signed_distance_at(vox, needed.map(|n| &n.rows[..]));
    tm.sdf = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // The vertical MDDF writes its channels straight into the output (not into a
    // [ny][nz][nx][LANES] buffer assembled later): half a gigabyte less memory to fault in
    // for a 1.2 km window (docs/benchmarks.md, "Fresh memory").
    let mut data = vec![0f32; g.len() * N_CHANNELS];
    vertical_mddf(vox, params, anchor[0], needed, (k_lo, k_hi), &mut data);
    let reach = needed.map(|n| horizontal_reach(&g, n, params));
    // Needed cells of one layer as ranges of the plane index j·nx + i, none across rows.
    let cells: Vec<(usize, usize)> = match needed {
        Some(n) => n
            .rows
            .iter()
            .enumerate()
            .flat_map(|(j, r)| r.iter().map(move |&(a, b)| (j * g.nx + a, j * g.nx + b)))
            .collect(),
        None => (0..g.ny).map(|j| (j * g.nx, (j + 1) * g.nx)).collect(),
    };
    tm.mddf_vertical = t.elapsed().as_secs_f64();

    // Horizontal MDDF layer by layer, written straight into the output with the other channels.
    let layer = g.nx * g.ny;
    let cap = params.distance_cap_m as f32;
    let sdf_scale = params.sdf_scale_m as f32;
    let hdirs = mddf::fan_dirs(params.horizontal_rays);
    let hweights = lane_weights(params.horizontal_rays, params.angular_modes, cap);
    let t = Instant::now();
    let assemble_ns = std::sync::atomic::AtomicU64::new(0);
    // A layer's horizontal MDDF depends only on its solid pattern, and consecutive layers
    // often share one (every layer above the tallest roof, and the layers between two roof
    // heights), so each run of equal layers is swept once and its layers are assembled from
    // that one result: on sample city A about 30 sweeps instead of 100.
    let solid_layer = |k: usize| &vox.solid[k * layer..(k + 1) * layer];
    let mut runs: Vec<(usize, Vec<&mut [f32]>)> = Vec::new();
    let needed_layers = data
        .chunks_mut(layer * N_CHANNELS)
        .enumerate()
        .take(k_hi)
        .skip(k_lo);
    for (k, out) in needed_layers {
        match runs.last_mut() {
            Some((k0, outs)) if solid_layer(*k0) == solid_layer(k) => outs.push(out),
            _ => runs.push((k, vec![out])),
        }
    }
    // Runs are swept RAY_LANES at a time: their planes share every line (docs/features.md).
    let mut groups: Vec<Vec<LayerRun>> = Vec::new();
    for run in runs {
        match groups.last_mut() {
            Some(group) if group.len() < RAY_LANES => group.push(run),
            _ => groups.push(vec![run]),
        }
    }
    groups.into_par_iter().for_each_init(
        || {
            let accs: Vec<Vec<f32>> = Vec::new();
            (vec![0 as LaneMask; layer], SweepScratch::default(), accs)
        },
        |(mask, scratch, accs), group| {
            for (c, m) in mask.iter_mut().enumerate() {
                *m = group.iter().enumerate().fold(0, |m, (l, (k0, _))| {
                    m | (LaneMask::from(vox.solid[k0 * layer + c]) << l)
                });
            }
            let plane = Plane {
                solid: &[], // the lane sweep reads `mask`
                na: g.nx,
                nb: g.ny,
                sa: g.dx,
                sb: g.dy,
                sides: [Side::Stop; 4],
                sublines: params.ray_sublines,
                anchor,
                reach: reach.as_ref(),
            };
            // This thread's accumulators, reused from group to group (fresh memory is slow to
            // fault in; `fan_into_lanes` zeroes the cells it sums).
            accs.resize_with(group.len(), Vec::new);
            for acc in accs.iter_mut() {
                acc.resize(layer * LANES, 0.0);
            }
            let mut acc_refs: Vec<&mut [f32]> = accs.iter_mut().map(|a| &mut a[..]).collect();
            let lane_cells = vec![&cells[..]; group.len()];
            fan_into_lanes(
                &plane,
                mask,
                &hdirs,
                &hweights,
                cap,
                &mut acc_refs,
                &lane_cells,
                scratch,
            );
            group
                .into_par_iter()
                .zip(accs.par_iter())
                .for_each(|((k0, outs), acc)| {
                    outs.into_par_iter().enumerate().for_each(|(dk, out)| {
                        let k = k0 + dk;
                        let ta = Instant::now();
                        let height = ((k as f64 + 0.5) * g.dz / params.height_scale_m) as f32;
                        for &(c0, c1) in &cells {
                            for cell in c0..c1 {
                                let n = k * layer + cell;
                                let o = &mut out[cell * N_CHANNELS..(cell + 1) * N_CHANNELS];
                                o[0] = f32::from(vox.solid[n]);
                                o[1] = sdf[n].clamp(-cap, cap) / sdf_scale;
                                o[2] = height;
                                o[3..3 + MDDF_GROUP]
                                    .copy_from_slice(&acc[cell * LANES..cell * LANES + MDDF_GROUP]);
                            }
                        }
                        assemble_ns.fetch_add(
                            ta.elapsed().as_nanos() as u64,
                            std::sync::atomic::Ordering::Relaxed,
                        );
                    });
                });
        },
    );
    // Assembly runs inside the parallel loop; report its share of the wall time.
    let wall = t.elapsed().as_secs_f64();
    let threads = rayon::current_num_threads().min(g.nz).max(1) as f64;
    tm.assemble = (assemble_ns.into_inner() as f64 * 1e-9 / threads).min(wall);
    tm.mddf_horizontal = wall - tm.assemble;
    (data, tm)
}

/// DFT weights per ray as 8-lane rows (lane 7 unused), divided by the cap so the sum of
/// weight × capped distance is the normalized channel.
fn lane_weights(count: usize, modes: usize, cap: f32) -> Vec<[f32; LANES]> {
    let w = mddf::dft_weights(count, modes);
    (0..count)
        .map(|r| {
            let mut row = [0f32; LANES];
            for (c, wc) in w.iter().enumerate() {
                row[c] = wc[r] / cap;
            }
            row
        })
        .collect()
}

/// Sweep every direction of a fan over [`RAY_LANES`] planes of one shape at once (`mask`: bit
/// l = solid in plane l, [`mddf::sweep_pair_lanes`]), accumulating plane l's compressed
/// channels into `accs[l]` (`[cell][LANES]`) at the cells of the ranges `cells[l]`, which it
/// zeroes first (so callers may reuse their buffers; other cells are left as they are). Each
/// sum is formed in ray order, as a sweep of each plane alone would.
#[allow(clippy::too_many_arguments)]
fn fan_into_lanes(
    plane: &Plane,
    mask: &[LaneMask],
    dirs: &[[f64; 2]],
    weights: &[[f32; LANES]],
    cap: f32,
    accs: &mut [&mut [f32]],
    cells: &[&[(usize, usize)]],
    scratch: &mut SweepScratch,
) {
    for (acc, cl) in accs.iter_mut().zip(cells) {
        for &(c0, c1) in cl.iter() {
            acc[c0 * LANES..c1 * LANES].fill(0.0);
        }
    }
    let n = plane.na * plane.nb;
    let mut fwd = std::mem::take(&mut scratch.dist_lanes);
    let mut bwd = std::mem::take(&mut scratch.dist_back_lanes);
    fwd.resize(n + 1, [0.0; RAY_LANES]);
    bwd.resize(n + 1, [0.0; RAY_LANES]);
    // Opposite rays share their lines, so fans of even size are swept in pairs (r, r + K/2).
    let k = dirs.len();
    let paired =
        k.is_multiple_of(2) && (0..k / 2).all(|r| dirs[r + k / 2] == [-dirs[r][0], -dirs[r][1]]);
    let mut add = |fwd: &[[f32; RAY_LANES]],
                   bwd: Option<&[[f32; RAY_LANES]]>,
                   wf: &[f32; LANES],
                   wb: &[f32; LANES]| {
        for (l, (acc, cl)) in accs.iter_mut().zip(cells).enumerate() {
            for &(c0, c1) in cl.iter() {
                let lanes = acc[c0 * LANES..c1 * LANES].chunks_exact_mut(LANES);
                for (c, a) in (c0..c1).zip(lanes) {
                    let df = fwd[c][l].min(cap);
                    match bwd {
                        Some(bwd) => {
                            let db = bwd[c][l].min(cap);
                            for q in 0..LANES {
                                a[q] += wf[q] * df + wb[q] * db;
                            }
                        }
                        None => {
                            for q in 0..LANES {
                                a[q] += wf[q] * df;
                            }
                        }
                    }
                }
            }
        }
    };
    if paired {
        for r in 0..k / 2 {
            mddf::sweep_pair_lanes(plane, mask, dirs[r], &mut fwd, &mut bwd, scratch);
            add(&fwd, Some(&bwd), &weights[r], &weights[r + k / 2]);
        }
    } else {
        for (dir, w) in dirs.iter().zip(weights) {
            mddf::sweep_pair_lanes(plane, mask, *dir, &mut fwd, &mut bwd, scratch);
            add(&fwd, None, w, w);
        }
    }
    scratch.dist_lanes = fwd;
    scratch.dist_back_lanes = bwd;
}

/// Vertical MDDF in the x–z plane of the wind, written into channels 3 + MDDF_GROUP.. of
/// `data` (`[nz][ny][nx][N_CHANNELS]`, the other channels untouched): the ground and the
/// lateral edges stop rays, the sky above the top does not. The planes of [`RAY_LANES`]
/// neighbouring rows share their geometry and are swept together in vector lanes
/// ([`mddf::sweep_pair_lanes`]), the same numbers as one sweep per row. With `needed`, a group
/// of rows is walked only within the cap plus two cells of its rows' needed columns, summed
/// only at each row's needed cells in the layers k0..k1 of `layers`, and skipped (all 0) when
/// none of its rows needs a cell.
fn vertical_mddf(
    vox: &Voxels,
    params: &FeatureParams,
    anchor_x: f64,
    needed: Option<&Needed>,
    layers: (usize, usize),
    data: &mut [f32],
) {
    let g = vox.grid;
    let layer = g.nx * g.ny;
    assert_eq!(data.len(), g.len() * N_CHANNELS);
    let dirs = mddf::fan_dirs(params.vertical_rays);
    let cap = params.distance_cap_m as f32;
    let weights = lane_weights(params.vertical_rays, params.angular_modes, cap);
    let slice = g.nz * g.nx;
    let (mx, _) = reach_margins(&g, params);
    let out = DisjointRows(data.as_mut_ptr());
    (0..g.ny.div_ceil(RAY_LANES)).into_par_iter().for_each_init(
        || {
            (
                vec![0 as LaneMask; slice],
                SweepScratch::default(),
                Vec::new(),
            )
        },
        |(mask, scratch, acc), group| {
            let j0 = group * RAY_LANES;
            let rows = RAY_LANES.min(g.ny - j0);
            // Each row's needed cells of the plane (k·nx + i ranges) and the group's reach.
            let mut cells: Vec<Vec<(usize, usize)>> = vec![Vec::new(); rows];
            let (mut xa, mut xb) = (i64::MAX, i64::MIN);
            for (l, cl) in cells.iter_mut().enumerate() {
                match needed {
                    Some(n) => {
                        let r = &n.rows[j0 + l];
                        let (Some(first), Some(last)) = (r.first(), r.last()) else {
                            continue;
                        };
                        xa = xa.min(first.0 as i64 - mx);
                        xb = xb.max(last.1 as i64 + mx);
                        *cl = (layers.0..layers.1)
                            .flat_map(|k| r.iter().map(move |&(a, b)| (k * g.nx + a, k * g.nx + b)))
                            .collect();
                    }
                    None => *cl = vec![(0, slice)],
                }
            }
            if cells.iter().all(|c| c.is_empty()) {
                return;
            }
            let reach = needed.map(|_| Reach {
                a_cols: (0..g.nx as i64)
                    .map(|x| {
                        if x >= xa && x < xb {
                            (0, g.nz as i64)
                        } else {
                            (0, 0)
                        }
                    })
                    .collect(),
                b_rows: vec![(xa, xb); g.nz],
            });
            // Bit l of a cell: solid in row j0 + l (rows past the grid's end stay free).
            for k in 0..g.nz {
                for (i, m) in mask[k * g.nx..(k + 1) * g.nx].iter_mut().enumerate() {
                    *m = (0..rows).fold(0, |m, l| {
                        m | (LaneMask::from(vox.solid[k * layer + (j0 + l) * g.nx + i]) << l)
                    });
                }
            }
            let plane = Plane {
                solid: &[], // the lane sweep reads `mask`
                na: g.nx,
                nb: g.nz,
                sa: g.dx,
                sb: g.dz,
                sides: [Side::Stop, Side::Stop, Side::Stop, Side::Open],
                sublines: params.ray_sublines,
                anchor: [anchor_x, 0.0],
                reach: reach.as_ref(),
            };
            // This thread's accumulators, one plane per row (`fan_into_lanes` zeroes the cells
            // it sums).
            acc.resize(rows * slice * LANES, 0f32);
            let mut accs: Vec<&mut [f32]> = acc.chunks_mut(slice * LANES).collect();
            let cell_refs: Vec<&[(usize, usize)]> = cells.iter().map(|c| &c[..]).collect();
            fan_into_lanes(
                &plane, mask, &dirs, &weights, cap, &mut accs, &cell_refs, scratch,
            );
            for (l, (a, cl)) in accs.iter().zip(&cells).enumerate() {
                let j = j0 + l;
                for &(c0, c1) in cl {
                    // A range may span layers (the whole plane when nothing is needed).
                    for cell in c0..c1 {
                        let (k, i) = (cell / g.nx, cell % g.nx);
                        let o = ((k * g.ny + j) * g.nx + i) * N_CHANNELS + 3 + MDDF_GROUP;
                        // SAFETY: o + MDDF_GROUP ≤ data.len() (k < nz, j < ny, i < nx, and
                        // 3 + 2·MDDF_GROUP = N_CHANNELS), and only this task writes row j
                        // (the groups' rows are disjoint); nothing reads `data` meanwhile.
                        unsafe { out.write(o, &a[cell * LANES..cell * LANES + MDDF_GROUP]) };
                    }
                }
            }
        },
    );
}

/// The output of [`vertical_mddf`], shared by its tasks, each of which writes the cells of its
/// own rows j only.
struct DisjointRows(*mut f32);

// SAFETY: tasks write disjoint cells (see `vertical_mddf`), and the buffer outlives them.
unsafe impl Send for DisjointRows {}
unsafe impl Sync for DisjointRows {}

impl DisjointRows {
    /// Copy `values` to offset `at`.
    ///
    /// # Safety
    /// `at + values.len()` must lie within the buffer, and no other thread may access those
    /// values meanwhile.
    unsafe fn write(&self, at: usize, values: &[f32]) {
        unsafe { std::ptr::copy_nonoverlapping(values.as_ptr(), self.0.add(at), values.len()) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scalar reference of [`fan_into_lanes`]: sweep every direction of a fan over one
    /// plane, accumulating the compressed channels into `acc` (`[cell][LANES]`) at the cells of
    /// the ranges `cells` (0 elsewhere).
    fn fan_into(
        plane: &Plane,
        dirs: &[[f64; 2]],
        weights: &[[f32; LANES]],
        cap: f32,
        acc: &mut [f32],
        scratch: &mut SweepScratch,
        cells: &[(usize, usize)],
    ) {
        acc.fill(0.0);
        let n = plane.na * plane.nb;
        // The sweeps scatter into small distance planes (cache-resident); the accumulation then
        // streams through the lanes in order, which vectorizes. Opposite rays share their lines,
        // so fans of even size are swept in pairs (r, r + K/2).
        let mut fwd = std::mem::take(&mut scratch.dist);
        let mut bwd = std::mem::take(&mut scratch.dist_back);
        fwd.resize(n + 1, 0.0);
        bwd.resize(n + 1, 0.0);
        let k = dirs.len();
        let paired = k.is_multiple_of(2)
            && (0..k / 2).all(|r| dirs[r + k / 2] == [-dirs[r][0], -dirs[r][1]]);
        if paired {
            for r in 0..k / 2 {
                mddf::sweep_pair(plane, dirs[r], &mut fwd, &mut bwd, scratch);
                let (wf, wb) = (&weights[r], &weights[r + k / 2]);
                for &(c0, c1) in cells {
                    for ((a, &df), &db) in acc[c0 * LANES..c1 * LANES]
                        .chunks_exact_mut(LANES)
                        .zip(&fwd[c0..c1])
                        .zip(&bwd[c0..c1])
                    {
                        let (df, db) = (df.min(cap), db.min(cap));
                        for l in 0..LANES {
                            a[l] += wf[l] * df + wb[l] * db;
                        }
                    }
                }
            }
        } else {
            for (dir, w) in dirs.iter().zip(weights) {
                mddf::sweep_pair(plane, *dir, &mut fwd, &mut bwd, scratch);
                for &(c0, c1) in cells {
                    for (a, &d) in acc[c0 * LANES..c1 * LANES]
                        .chunks_exact_mut(LANES)
                        .zip(&fwd[c0..c1])
                    {
                        let d = d.min(cap);
                        for l in 0..LANES {
                            a[l] += w[l] * d;
                        }
                    }
                }
            }
        }
        scratch.dist = fwd;
        scratch.dist_back = bwd;
    }

    /// Layers that share a solid pattern are swept once: every layer must still carry the
    /// horizontal MDDF of its own pattern (checked against a sweep of that layer alone), its
    /// own height, and its own vertical channels. The grid has a run of building layers, two
    /// runs of free layers separated by an overhang, and a top run.
    #[test]
    fn layers_with_equal_patterns_get_their_own_pattern_s_values() {
        let (nx, ny, nz) = (24, 20, 12);
        let mut solid = vec![0u8; nx * ny * nz];
        let mut set = |k: usize, j: usize, i: usize| solid[(k * ny + j) * nx + i] = 1;
        for k in 0..6 {
            for j in 4..9 {
                for i in 3..10 {
                    set(k, j, i);
                }
            }
        }
        for k in 0..3 {
            for j in 12..16 {
                for i in 14..18 {
                    set(k, j, i);
                }
            }
        }
        for k in 8..10 {
            for j in 2..18 {
                for i in 11..13 {
                    set(k, j, i);
                }
            }
        }
        let grid = Grid3 {
            nx,
            ny,
            nz,
            dx: 4.0,
            dy: 4.0,
            dz: 1.5,
            origin: [0.0; 3],
        };
        let vox = Voxels { grid, solid };
        let params = FeatureParams::default();
        let (data, _) = compute(&vox, &params);
        let layer = nx * ny;
        let cap = params.distance_cap_m as f32;
        let dirs = mddf::fan_dirs(params.horizontal_rays);
        let weights = lane_weights(params.horizontal_rays, params.angular_modes, cap);
        let cells: Vec<(usize, usize)> = (0..ny).map(|j| (j * nx, (j + 1) * nx)).collect();
        let mut acc = vec![0f32; layer * LANES];
        let mut scratch = SweepScratch::default();
        let mut distinct = std::collections::HashSet::new();
        for k in 0..nz {
            let plane = Plane {
                solid: &vox.solid[k * layer..(k + 1) * layer],
                na: nx,
                nb: ny,
                sa: 4.0,
                sb: 4.0,
                sides: [Side::Stop; 4],
                sublines: params.ray_sublines,
                anchor: [0.0; 2],
                reach: None,
            };
            fan_into(&plane, &dirs, &weights, cap, &mut acc, &mut scratch, &cells);
            let height = ((k as f64 + 0.5) * 1.5 / params.height_scale_m) as f32;
            for cell in 0..layer {
                let o = &data[(k * layer + cell) * N_CHANNELS..][..N_CHANNELS];
                assert_eq!(o[2], height, "layer {k}");
                for c in 0..MDDF_GROUP {
                    let want = acc[cell * LANES + c];
                    assert_eq!(o[3 + c].to_bits(), want.to_bits(), "layer {k} cell {cell}");
                }
                distinct.insert(o[3].to_bits());
            }
        }
        // The patterns really differ (the test would be empty otherwise).
        assert!(distinct.len() > 10, "{} distinct values", distinct.len());
    }
}
