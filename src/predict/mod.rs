//! Mission-time wind prediction (DESIGN.md §2, §4, §5; docs/predict.md): rotate the city into
//! the reference-wind frame, compute features over just the window the needed patches see,
//! run the FNO on the patches that meet the mission corridor (or on all of them), blend the
//! overlaps, rotate back, resample onto the city grid and scale by U/U_ref.

pub mod blend;
pub mod corridor;
pub mod fetch;
pub mod patches;
pub mod resample;

pub use blend::{Seams, Taper, seam_metric};
pub use corridor::Corridor;
pub use patches::{Axis, Patch, PatchGrid};

use crate::city::City;
use crate::city::rotate::WindFrame;
use crate::error::{Error, Result};
use crate::features::{self, FeatureParams, Needed, Window};
use crate::fno::{Fno, Workspace};
use crate::grid::Grid3;
use crate::wind::{U_REF, Wind};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// The shipped model's folder, relative to the repository root.
pub const DEFAULT_MODEL: &str = "data/models/default";
/// Environment variable naming the default model folder.
pub const MODEL_ENV: &str = "GEOWIND_MODEL";

/// The default of every `--model` flag: the folder in `$GEOWIND_MODEL` when that is set; else
/// data/models/default under the working directory when it holds a model (inside the
/// repository: the path stays relative, as in the files that record it); else the shipped
/// model of the checkout this binary was built from, so an installed `geowind` finds it from
/// any directory; else data/models/default, whose absence [`load_model`] explains.
pub fn default_model_dir() -> PathBuf {
    if let Some(p) = std::env::var_os(MODEL_ENV).filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let local = PathBuf::from(DEFAULT_MODEL);
    if local.join(crate::fno::model::CONFIG_FILE).is_file() {
        return local;
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
    if built.join(crate::fno::model::CONFIG_FILE).is_file() {
        return built;
    }
    local
}

/// Patches run through the FNO per call, by one worker task (the FNO's own group size: they
/// share each read of the spectral weights).
const GROUP: usize = crate::fno::GROUP;
/// Groups per worker thread in one wave (a wave's outputs are held until it is blended).
const WAVE_GROUPS_PER_THREAD: usize = 8;
/// Cells kept beyond the dilated corridor in corridor mode. At a general angle the city grid
/// is resampled bilinearly, which reads reference cells up to √2 cells from a city cell's
/// centre; two more cells keep every city cell of the dilated corridor on predicted cells.
const RESAMPLE_MARGIN_CELLS: f64 = 2.0;

/// What to predict.
#[derive(Debug, Clone)]
pub enum Region {
    /// Every patch: the whole domain.
    Full,
    /// The patches that meet Q_θ Ω_task(r) horizontally and the flight band vertically, both
    /// dilated by `Options::dilate_cells`.
    Corridor(Corridor),
}

/// Settings of one prediction.
#[derive(Debug, Clone)]
pub struct Options {
    pub region: Region,
    pub taper: Taper,
    /// Dilation of the corridor and the flight band (cells) when selecting patches, so that
    /// the planner's 4×4×4 interpolation stencil at the corridor edge reads predicted cells.
    pub dilate_cells: f64,
    /// Keep the blended reference-frame field in [`Prediction::reference`] (tests).
    pub keep_reference: bool,
    /// The patch lattice to use. None: the standard lattice for the full domain; for a
    /// corridor, the one with the fewest patches ([`CorridorBox::fewest_patches_lattice`]).
    pub lattice: Option<PatchGrid>,
    /// For `Region::Full`, also run the patches that meet no city cell (the corners of the
    /// rotated city's bounding box). They change nothing on the city grid, since a cell's
    /// blend only involves the patches covering it; tests use this to show that.
    pub keep_outside_patches: bool,
    /// For a corridor on the default lattice: when the top patch level would add at most one
    /// overlap of layers above the level below it, and those layers are free of buildings,
    /// drop that level and continue the layers upward from the one below by the power-law
    /// profile ([`TopContinuation`]).
    pub continue_top: bool,
}

impl Options {
    pub fn new(region: Region) -> Options {
        Options {
            region,
            taper: Taper::RaisedCosine,
            dilate_cells: 2.0,
            keep_reference: false,
            lattice: None,
            keep_outside_patches: false,
            continue_top: true,
        }
    }
}

/// Wall-clock seconds per stage (`--timings`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    pub rotate: f64,
    pub features: f64,
    /// The feature stages inside `features` (SDF, the two MDDF sweeps, assembly).
    pub feature_stages: features::Timings,
    pub fno: f64,
    pub blend: f64,
    pub resample: f64,
}

impl Timings {
    pub fn total(&self) -> f64 {
        self.rotate + self.features + self.fno + self.blend + self.resample
    }
}

/// The blended field in the reference frame, on the feature window.
#[derive(Debug, Clone)]
pub struct Reference {
    pub grid: Grid3,
    pub offset: [usize; 2],
    /// (nz, ny, nx, 3), at U_ref, NaN where not predicted, 0 in solid cells.
    pub data: Vec<f32>,
    pub solid: Vec<u8>,
    pub patches: PatchGrid,
    /// The whole reference grid.
    pub full: Grid3,
}

/// A predicted wind field on the city grid.
#[derive(Debug, Clone)]
pub struct Prediction {
    pub grid: Grid3,
    /// (nz, ny, nx, 3) float32, m/s, city frame; NaN outside the predicted region, 0 in
    /// buildings.
    pub data: Vec<f32>,
    pub patches_run: usize,
    pub patches_total: usize,
    pub patch_shape: [usize; 3],
    /// The patch lattice the prediction ran on.
    pub lattice: PatchGrid,
    /// Cells of the feature window (nx, ny) and its share of the reference grid.
    pub window: [usize; 2],
    /// The band's top layers no patch covered, continued from the layer below.
    pub top_continued: Option<TopContinuation>,
    pub timings: Timings,
    pub reference: Option<Reference>,
}

/// Layers `layers[0]..layers[1]` (heights `heights_m`, reference grid = city grid vertically)
/// at the top of a corridor's band that no patch level covers: each fluid cell holds the cell
/// below times (z_k / z_{k−1})^α, the power-law profile's growth (α = [`PROFILE_ALPHA`]).
/// Above the roofs a column's wind changes slowly with height, and the layers are at most one
/// patch overlap (8 cells, 12 m) deep, so a whole level of patches (a third of a corridor's)
/// is saved for them (docs/predict.md, "Top layers").
///
/// [`PROFILE_ALPHA`]: crate::wind::PROFILE_ALPHA
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TopContinuation {
    pub layers: [usize; 2],
    pub heights_m: [f64; 2],
}

impl Prediction {
    /// Fluid cells holding a predicted value (not NaN).
    pub fn predicted_cells(&self) -> usize {
        self.data.chunks_exact(3).filter(|v| !v[0].is_nan()).count()
    }
}

/// Load a model folder, with a message saying how to get one when it is missing.
pub fn load_model(dir: &Path) -> Result<Fno> {
    if !dir.join(crate::fno::model::CONFIG_FILE).is_file() {
        return Err(Error::bad_arg(
            "--model",
            format!(
                "the model folder {} does not exist or holds no config.json",
                dir.display()
            ),
            format!(
                "train a model into {DEFAULT_MODEL} (train/README.md), or pass --model DIR or set \
                 {MODEL_ENV}=DIR with a folder holding config.json and weights.safetensors \
                 (docs/model-format.md); tests/fixtures/fno/patch45 is a random-weight model \
                 for trying the pipeline"
            ),
        ));
    }
    Fno::load(dir, true)
}

/// Predict the wind of `city` under `wind` with `model` (docs/predict.md).
pub fn predict(
    city: &City,
    wind: &Wind,
    model: &Fno,
    params: &FeatureParams,
    opts: &Options,
) -> Result<Prediction> {
    let mut tm = Timings::default();
    let t = Instant::now();
    let (rv, _) = features::reference_voxels(city, wind, params, false)?;
    let city_vox = crate::city::to_voxels(city, params.dz_m, params.top_m)?;
    tm.rotate = t.elapsed().as_secs_f64();
    let full = rv.voxels.grid;
    let dims = [full.nz, full.ny, full.nx];
    let patch = model.config.patch;
    let corridor_box = match &opts.region {
        Region::Full => None,
        Region::Corridor(c) => Some(CorridorBox::new(c, &rv.frame, &full, opts)),
    };
    let mut top_continued = None;
    let (pg, selected) = match &corridor_box {
        None => {
            let pg = opts
                .lattice
                .clone()
                .unwrap_or_else(|| PatchGrid::new(dims, patch));
            let mut all = pg.all();
            if !opts.keep_outside_patches {
                // At a general angle the rotated city fills about 60–80 % of its bounding box:
                // the patches in the empty corners feed no city cell (docs/predict.md).
                let domain = CorridorBox::city_domain(&city_vox.grid, &rv.frame, &full);
                all.retain(|p| domain.meets(p, pg.shape()));
            }
            (pg, all)
        }
        Some(near) => {
            let pg = opts
                .lattice
                .clone()
                .unwrap_or_else(|| near.fewest_patches_lattice(dims, patch));
            let selected: Vec<Patch> = pg
                .all()
                .into_iter()
                .filter(|p| near.meets(p, pg.shape()))
                .collect();
            let top = (opts.continue_top && opts.lattice.is_none())
                .then(|| near.continuable_top(&pg, &selected, &rv.voxels))
                .flatten();
            match top {
                Some((pg, continued)) => {
                    // The same columns, without the dropped level.
                    let last = pg.axes[0].starts[pg.axes[0].starts.len() - 1];
                    let kept = selected
                        .into_iter()
                        .filter(|p| p.origin[0] <= last)
                        .collect();
                    top_continued = Some(continued);
                    (pg, kept)
                }
                None => (pg, selected),
            }
        }
    };
    let shape = pg.shape();
    let patches_total = PatchGrid::new(dims, patch).all().len();
    if selected.is_empty() {
        return Err(Error::bad_arg(
            "--start",
            "the corridor meets no patch of the domain",
            "give start and goal inside the city and in the flight band",
        ));
    }

    // Feature window: the selected patches' bounding box plus a margin of the distance cap and
    // two cells, clipped to the domain (features::compute_window explains why that suffices).
    let t = Instant::now();
    let (mut jlo, mut jhi, mut ilo, mut ihi) = (usize::MAX, 0, usize::MAX, 0);
    for p in &selected {
        jlo = jlo.min(p.origin[1]);
        jhi = jhi.max(p.origin[1] + shape[1]);
        ilo = ilo.min(p.origin[2]);
        ihi = ihi.max(p.origin[2] + shape[2]);
    }
    let cap = params.distance_cap_m;
    let (mx, my) = (
        (cap / full.dx).ceil() as usize + 2,
        (cap / full.dy).ceil() as usize + 2,
    );
    let win = Window {
        i0: ilo.saturating_sub(mx),
        j0: jlo.saturating_sub(my),
        nx: (ihi + mx).min(full.nx) - ilo.saturating_sub(mx),
        ny: (jhi + my).min(full.ny) - jlo.saturating_sub(my),
    };
    // Only the cells of a selected patch need features (docs/predict.md, step 5).
    let mut mask = vec![false; win.nx * win.ny];
    for p in &selected {
        let (j0, i0) = (p.origin[1] - win.j0, p.origin[2] - win.i0);
        for j in j0..j0 + shape[1] {
            mask[j * win.nx + i0..j * win.nx + i0 + shape[2]].fill(true);
        }
    }
    let needed = Needed {
        rows: mask
            .chunks_exact(win.nx)
            .map(|row| {
                let mut ranges = Vec::new();
                let mut i = 0;
                while i < row.len() {
                    if row[i] {
                        let a = i;
                        while i < row.len() && row[i] {
                            i += 1;
                        }
                        ranges.push((a, i));
                    } else {
                        i += 1;
                    }
                }
                ranges
            })
            .collect(),
        layers: Some((
            selected.iter().map(|p| p.origin[0]).min().unwrap_or(0),
            selected
                .iter()
                .map(|p| p.origin[0] + shape[0])
                .max()
                .unwrap_or(0),
        )),
    };
    let (wgrid, feat, ftm) =
        features::compute_window_needed(&rv.voxels, win, params, Some(&needed))?;
    tm.features = t.elapsed().as_secs_f64();
    tm.feature_stages = ftm;

    // In corridor mode only the cells near the corridor are read: a selected patch's other
    // cells skip the FNO's projection MLP and stay NaN (docs/predict.md, step 6).
    let near = corridor_box.as_ref().map(|b| NearCorridor::new(b, win));

    // FNO on the selected patches: groups of GROUP patches run in parallel, one group per
    // worker task (each group shares its spectral-weight reads, and no core waits on another
    // between the stages of a patch); waves of groups bound the memory of their outputs, and
    // each wave is blended in patch order, so the result does not depend on the scheduling.
    let c_in = model.config.in_channels;
    // A fetch-aware model reads the fetch of every window column after the features.
    let fetch_cols: Option<Vec<f32>> = model
        .config
        .extra_inputs
        .iter()
        .any(|e| e == fetch::FETCH_KM)
        .then(|| {
            let f = fetch::Fetch::new(&city_vox.grid, &rv.frame);
            let mut cols = Vec::with_capacity(win.ny * win.nx);
            for j in win.j0..win.j0 + win.ny {
                let entry = f.entry_x(full.origin[1] + (j as f64 + 0.5) * full.dy);
                for i in win.i0..win.i0 + win.nx {
                    cols.push(fetch::Fetch::km(
                        entry,
                        full.origin[0] + (i as f64 + 0.5) * full.dx,
                    ));
                }
            }
            cols
        });
    debug_assert_eq!(
        c_in,
        features::N_CHANNELS + usize::from(fetch_cols.is_some())
    );
    let inputs = WindowInputs {
        features: &feat,
        grid: &wgrid,
        window: win,
        fetch_km: fetch_cols.as_deref(),
    };
    let n_patch: usize = shape.iter().product();
    let mut blender = Blender::new([full.nz, win.ny, win.nx], [win.j0, win.i0]);
    let wave = GROUP * WAVE_GROUPS_PER_THREAD * rayon::current_num_threads().max(1);
    let pool: Mutex<Vec<(Vec<f32>, Vec<Workspace>)>> = Mutex::new(Vec::new());
    for patches in selected.chunks(wave) {
        let t = Instant::now();
        let outputs: Vec<Result<Vec<f32>>> = patches
            .par_chunks(GROUP)
            .map(|chunk| {
                // A worker's scratch outlives its task: rayon may split the wave into a
                // task per group, and fresh workspaces would be grown (and their pages
                // faulted in) again for each.
                let mut slot = pool
                    .lock()
                    .map(|mut p| p.pop())
                    .ok()
                    .flatten()
                    .unwrap_or_default();
                let (input, wss) = (&mut slot.0, &mut slot.1);
                input.resize(chunk.len() * n_patch * c_in, 0.0);
                for (b, p) in chunk.iter().enumerate() {
                    let dst = &mut input[b * n_patch * c_in..(b + 1) * n_patch * c_in];
                    inputs.fill_patch(p.origin, shape, dst);
                }
                let needed = near.as_ref().map(|m| m.patch_masks(chunk, shape, win));
                let mut out = vec![0f32; chunk.len() * n_patch * 3];
                let (b, needed) = (chunk.len(), needed.as_deref());
                let run = model.forward_batch_masked_into(input, shape, b, needed, &mut out, wss);
                if let Ok(mut p) = pool.lock() {
                    p.push(slot);
                }
                run.map(|_| out)
            })
            .collect();
        tm.fno += t.elapsed().as_secs_f64();
        let t = Instant::now();
        for (chunk, out) in patches.chunks(GROUP).zip(outputs) {
            let out = out?;
            for (b, p) in chunk.iter().enumerate() {
                blender.add(
                    &pg,
                    opts.taper,
                    *p,
                    &out[b * n_patch * 3..(b + 1) * n_patch * 3],
                );
            }
        }
        tm.blend += t.elapsed().as_secs_f64();
    }
    drop(feat);
    let t = Instant::now();
    let mut wsolid = Vec::with_capacity(wgrid.len());
    for k in 0..full.nz {
        for j in win.j0..win.j0 + win.ny {
            let row = (k * full.ny + j) * full.nx;
            wsolid.extend_from_slice(&rv.voxels.solid[row + win.i0..row + win.i0 + win.nx]);
        }
    }
    let mut reference = blender.finish_tiled(wsolid);
    // A residual model's output is the deviation from its base profile: add the profile at
    // each predicted fluid cell's height (the blending weights sum to 1, so adding it after
    // blending is adding it to every patch).
    let z = |k: usize| wgrid.centre(k, 0, 0)[2];
    if let Some(base) = &model.config.base_profile {
        reference.add_profile(|k| base.at(z(k)));
    }
    if let Some(c) = &top_continued {
        let alpha = crate::wind::PROFILE_ALPHA;
        reference.extend_up(c.layers[0], c.layers[1], |k| {
            (z(k) / z(k - 1)).powf(alpha) as f32
        });
    }
    tm.blend += t.elapsed().as_secs_f64();

    let t = Instant::now();
    let scale = (wind.speed / U_REF) as f32;
    let data = resample::to_city(
        &resample::RefField {
            grid: wgrid,
            offset: [win.j0, win.i0],
            data: &reference,
        },
        [full.ny, full.nx],
        &rv.frame,
        wind.quarter_turns(),
        &city_vox.grid,
        &city_vox.solid,
        scale,
    );
    tm.resample = t.elapsed().as_secs_f64();
    Ok(Prediction {
        grid: city_vox.grid,
        data,
        patches_run: selected.len(),
        patches_total,
        patch_shape: shape,
        lattice: pg.clone(),
        window: [win.nx, win.ny],
        top_continued,
        timings: tm,
        reference: opts.keep_reference.then(|| Reference {
            grid: wgrid,
            offset: [win.j0, win.i0],
            data: reference.to_window(),
            solid: reference.solid().to_vec(),
            patches: pg.clone(),
            full,
        }),
    })
}

use blend::Blender;

/// What a patch's input is cut from: the window's features (channel-last on `grid`, the
/// window's grid) and, for a fetch-aware model, the fetch (km) of every window column.
struct WindowInputs<'a> {
    features: &'a [f32],
    grid: &'a Grid3,
    window: Window,
    fetch_km: Option<&'a [f32]>,
}

impl WindowInputs<'_> {
    /// Write the input of the patch at full-grid `origin` (k, j, i) of `shape` into `dst`,
    /// channel-last: the feature channels, then the fetch when there is one.
    fn fill_patch(&self, origin: [usize; 3], shape: [usize; 3], dst: &mut [f32]) {
        let c_feat = features::N_CHANNELS;
        let c_in = c_feat + usize::from(self.fetch_km.is_some());
        let [k0, j0, i0] = origin;
        let (jw0, iw) = (j0 - self.window.j0, i0 - self.window.i0);
        for k in 0..shape[0] {
            for j in 0..shape[1] {
                let src = self.grid.idx(k0 + k, jw0 + j, iw) * c_feat;
                let d = ((k * shape[1] + j) * shape[2]) * c_in;
                let (row, out) = (
                    &self.features[src..src + shape[2] * c_feat],
                    &mut dst[d..d + shape[2] * c_in],
                );
                match self.fetch_km {
                    None => out.copy_from_slice(row),
                    Some(cols) => {
                        let fetch = &cols[(jw0 + j) * self.window.nx + iw..][..shape[2]];
                        for ((o, f), km) in out
                            .chunks_exact_mut(c_in)
                            .zip(row.chunks_exact(c_feat))
                            .zip(fetch)
                        {
                            o[..c_feat].copy_from_slice(f);
                            o[c_feat] = *km;
                        }
                    }
                }
            }
        }
    }
}

/// The patch-selection test of a corridor: a patch runs when its layers meet the flight band
/// and its horizontal rectangle meets Q_θ Ω_task(r), both dilated by `dilate_cells`.
struct CorridorBox {
    poly: Vec<[f64; 2]>,
    band: [f64; 2],
    full: Grid3,
    dilate_cells: f64,
    dilate: [f64; 3],
}

impl CorridorBox {
    fn new(c: &Corridor, frame: &WindFrame, full: &Grid3, opts: &Options) -> CorridorBox {
        let d = opts.dilate_cells;
        CorridorBox {
            poly: c.in_reference(frame),
            band: c.band,
            full: *full,
            dilate_cells: d,
            dilate: [d * full.dx, d * full.dy, d * full.dz],
        }
    }

    /// The whole city's rectangle in the reference frame, every layer, dilated by the
    /// resampling margin: a patch that misses it holds no reference cell the resampling onto
    /// the city grid reads (its bilinear stencil reaches at most √2 cells from a city cell's
    /// mapped centre, which lies inside the rectangle).
    fn city_domain(city: &Grid3, frame: &WindFrame, full: &Grid3) -> CorridorBox {
        let [ox, oy, _] = city.origin;
        let (w, l) = (city.nx as f64 * city.dx, city.ny as f64 * city.dy);
        let d = RESAMPLE_MARGIN_CELLS;
        CorridorBox {
            poly: [[ox, oy], [ox + w, oy], [ox + w, oy + l], [ox, oy + l]]
                .map(|p| frame.to_ref(p))
                .to_vec(),
            band: [f64::NEG_INFINITY, f64::INFINITY],
            full: *full,
            dilate_cells: d,
            dilate: [d * full.dx, d * full.dy, d * full.dz],
        }
    }

    /// The layers lo..hi that meet the dilated flight band.
    fn band_layers(&self) -> (usize, usize) {
        let f = &self.full;
        let meets = |k: usize| self.meets_band(f.origin[2] + k as f64 * f.dz, f.dz);
        let lo = (0..f.nz).find(|&k| meets(k)).unwrap_or(0);
        let hi = (lo..f.nz).rev().find(|&k| meets(k)).map_or(lo, |k| k + 1);
        (lo, hi)
    }

    /// Whether heights z0..z0 + h meet the dilated flight band.
    fn meets_band(&self, z0: f64, h: f64) -> bool {
        let dz = self.dilate[2];
        z0 + h > self.band[0] - dz && z0 < self.band[1] + dz
    }

    fn meets_columns(&self, j0: usize, i0: usize, shape: [usize; 3]) -> bool {
        let (f, [dx, dy, _]) = (&self.full, self.dilate);
        let x = [
            f.origin[0] + i0 as f64 * f.dx - dx,
            f.origin[0] + (i0 + shape[2]) as f64 * f.dx + dx,
        ];
        let y = [
            f.origin[1] + j0 as f64 * f.dy - dy,
            f.origin[1] + (j0 + shape[1]) as f64 * f.dy + dy,
        ];
        corridor::convex_meets_box(&self.poly, x, y)
    }

    fn meets(&self, p: &Patch, shape: [usize; 3]) -> bool {
        let [k0, j0, i0] = p.origin;
        let f = &self.full;
        let z0 = f.origin[2] + k0 as f64 * f.dz;
        self.meets_band(z0, shape[0] as f64 * f.dz) && self.meets_columns(j0, i0, shape)
    }

    /// The corridor's lattice: vertically the fewest levels that cover the dilated band
    /// ([`Axis::covering`]; the layers below and above are not predicted), horizontally the
    /// phase with the fewest patch columns meeting the corridor (docs/predict.md, step 4).
    fn fewest_patches_lattice(&self, dims: [usize; 3], patch: [usize; 3]) -> PatchGrid {
        let mut pg = PatchGrid::with_phase(dims, patch, self.fewest_patches_phase(dims, patch));
        let (lo, hi) = self.band_layers();
        pg.axes[0] = Axis::covering(dims[0], patch[0], lo, hi);
        pg
    }

    /// The lattice without its top level, and the layers left to continue, when that level
    /// adds at most one overlap of layers to the dilated band ([`TopContinuation`]) and the
    /// `selected` patches' columns hold no building from the layer below those layers up
    /// (a cell to continue needs a predicted cell under it).
    fn continuable_top(
        &self,
        pg: &PatchGrid,
        selected: &[Patch],
        vox: &crate::city::Voxels,
    ) -> Option<(PatchGrid, TopContinuation)> {
        let z = &pg.axes[0];
        let n = z.starts.len();
        if n < 2 {
            return None;
        }
        let (lo, hi) = self.band_layers();
        let top = z.starts[n - 2] + z.len;
        if hi <= top || hi - top > z.overlap {
            return None;
        }
        let [_, sy, sx] = pg.shape();
        let g = vox.grid;
        // Every level selects the same columns: check those of the first.
        let clear = selected
            .iter()
            .filter(|p| p.origin[0] == z.starts[0])
            .all(|p| {
                (top - 1..hi).all(|k| {
                    (p.origin[1]..p.origin[1] + sy).all(|j| {
                        let row = (k * g.ny + j) * g.nx;
                        vox.solid[row + p.origin[2]..row + p.origin[2] + sx]
                            .iter()
                            .all(|&s| s == 0)
                    })
                })
            });
        if !clear {
            return None;
        }
        let mut dropped = pg.clone();
        dropped.axes[0] = Axis::covering(z.n, z.len, lo, top);
        let h = |k: usize| g.origin[2] + k as f64 * g.dz;
        Some((
            dropped,
            TopContinuation {
                layers: [top, hi],
                heights_m: [h(top), h(hi)],
            },
        ))
    }

    /// The horizontal lattice phase (y, x) with the fewest patch columns meeting the
    /// corridor; ties go to the smallest phase, so the choice is deterministic. A corridor
    /// crossing the lattice at an unlucky offset can need a whole extra row of patches (the
    /// west–east quick-start mission: 4 rows at phase 0, 3 at the best one).
    fn fewest_patches_phase(&self, dims: [usize; 3], patch: [usize; 3]) -> [usize; 3] {
        let axis = |a: usize, ph: usize| Axis::with_phase(dims[a], patch[a], ph);
        let (sy, sx) = (axis(1, 0).stride(), axis(2, 0).stride());
        let shape = [patch[0].min(dims[0]), axis(1, 0).len, axis(2, 0).len];
        let mut best = (usize::MAX, [0; 3]);
        for py in 0..sy {
            let ay = axis(1, py);
            for px in 0..sx {
                let ax = axis(2, px);
                let n = ay
                    .starts
                    .iter()
                    .flat_map(|&j| ax.starts.iter().map(move |&i| (j, i)))
                    .filter(|&(j, i)| self.meets_columns(j, i, shape))
                    .count();
                if n < best.0 {
                    best = (n, [0, py, px]);
                }
            }
        }
        best.1
    }
}

/// The reference-frame cells a corridor prediction keeps: columns whose cell, dilated by
/// `dilate_cells` + [`RESAMPLE_MARGIN_CELLS`], meets Q_θ Ω_task(r) (on the feature window), and
/// layers that meet the flight band dilated by `dilate_cells` (the patch rule, per cell).
struct NearCorridor {
    columns: Vec<bool>,
    layers: Vec<bool>,
}

impl NearCorridor {
    fn new(b: &CorridorBox, win: Window) -> NearCorridor {
        let full = &b.full;
        let d = b.dilate_cells + RESAMPLE_MARGIN_CELLS;
        let columns = (0..win.ny * win.nx)
            .map(|n| {
                let (j, i) = ((win.j0 + n / win.nx) as f64, (win.i0 + n % win.nx) as f64);
                let x = [i - d, i + 1.0 + d].map(|v| full.origin[0] + v * full.dx);
                let y = [j - d, j + 1.0 + d].map(|v| full.origin[1] + v * full.dy);
                corridor::convex_meets_box(&b.poly, x, y)
            })
            .collect();
        let layers = (0..full.nz)
            .map(|k| b.meets_band(full.origin[2] + k as f64 * full.dz, full.dz))
            .collect();
        NearCorridor { columns, layers }
    }

    /// The FNO's `needed` mask of `patches` ((B, nz, ny, nx)).
    fn patch_masks(&self, patches: &[Patch], shape: [usize; 3], win: Window) -> Vec<bool> {
        let n: usize = shape.iter().product();
        let mut m = vec![false; patches.len() * n];
        for (b, p) in patches.iter().enumerate() {
            let [k0, j0, i0] = p.origin;
            for k in (0..shape[0]).filter(|&k| self.layers[k0 + k]) {
                for j in 0..shape[1] {
                    let src = (j0 - win.j0 + j) * win.nx + (i0 - win.i0);
                    let dst = b * n + (k * shape[1] + j) * shape[2];
                    m[dst..dst + shape[2]].copy_from_slice(&self.columns[src..src + shape[2]]);
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Features whose every value names its window cell and channel, so a misplaced copy shows.
    fn labelled(g: &Grid3) -> Vec<f32> {
        let c = features::N_CHANNELS;
        (0..g.len() * c)
            .map(|n| (n / c) as f32 + (n % c) as f32 / 100.0)
            .collect()
    }

    #[test]
    fn patch_inputs_carry_the_features_then_the_fetch_of_their_column() {
        let grid = Grid3 {
            nx: 7,
            ny: 5,
            nz: 4,
            dx: 4.0,
            dy: 4.0,
            dz: 1.5,
            origin: [0.0, 0.0, 0.0],
        };
        let window = Window {
            i0: 10,
            j0: 20,
            nx: 7,
            ny: 5,
        };
        let feats = labelled(&grid);
        let fetch: Vec<f32> = (0..window.nx * window.ny)
            .map(|n| 1000.0 + n as f32)
            .collect();
        let (origin, shape) = ([1, 21, 12], [2, 3, 4]);
        let c = features::N_CHANNELS;
        for with_fetch in [false, true] {
            let src = WindowInputs {
                features: &feats,
                grid: &grid,
                window,
                fetch_km: with_fetch.then_some(&fetch[..]),
            };
            let c_in = c + usize::from(with_fetch);
            let mut dst = vec![f32::NAN; shape.iter().product::<usize>() * c_in];
            src.fill_patch(origin, shape, &mut dst);
            for k in 0..shape[0] {
                for j in 0..shape[1] {
                    for i in 0..shape[2] {
                        let (kw, jw, iw) = (origin[0] + k, origin[1] - 20 + j, origin[2] - 10 + i);
                        let o = &dst[((k * shape[1] + j) * shape[2] + i) * c_in..][..c_in];
                        let cell = grid.idx(kw, jw, iw);
                        assert_eq!(&o[..c], &feats[cell * c..(cell + 1) * c]);
                        if with_fetch {
                            assert_eq!(o[c], fetch[jw * window.nx + iw]);
                        }
                    }
                }
            }
        }
    }
}
