//! `geowind predict`: the building-resolved wind of a city for one mission's corridor or for
//! the whole domain, from the trained neural operator (docs/predict.md).

use crate::city;
use crate::error::show_number;
use crate::error::{Error, Result};
use crate::features::FeatureParams;
use crate::grid::Grid3;
use crate::planner::PlannerConfig;
use crate::predict::{self, Corridor, Options, Prediction, Region};
use crate::wind::Wind;
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
#[command(
    long_about = "Predict the mean wind of a city with the Fourier neural operator.\n\n\
The city is rotated so the wind blows toward +x (the model's reference frame; DIR 270 needs no \
rotation), geometry features are computed over just the region the needed patches see, the model \
runs on the patches that meet the mission corridor (--start/--goal, total width --corridor × the \
start–goal distance, through the flight band) or on all of them (--full), overlaps are blended \
with raised-cosine weights, and the field is rotated back, resampled onto the city grid and \
scaled by SPEED / 4 m/s. In a corridor, the band's top layers (at most 12 m: 111–123 m for the default 30–120 m band) are continued from the \
layer below by the power law instead of by one more level of patches when no roof reaches them.\n\n\
Output: OUT.npy float32 (nz, ny, nx, 3) on the city grid (dz 1.5 m to 150 m), m/s, (u east, \
v north, w up); NaN in air cells outside the predicted region (the cells near the corridor, \
or everything with --full), 0 inside buildings; OUT.json records the grid, the wind, source \
\"fno\", the model and the corridor."
)]
pub struct PredictArgs {
    /// City height map (.npy, (ny, nx), metres) or 3D occupancy (.npy, (nz, ny, nx)).
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Background wind SPEED,DIR: m/s at 10 m, direction it comes from (degrees from north).
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Mission start x,y,z (m, city frame); with --goal selects the corridor.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Mission goal x,y,z (m).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Corridor total width as a fraction of the horizontal start–goal distance.
    #[arg(long, value_name = "R", allow_hyphen_values = true)]
    pub corridor: Option<f64>,
    /// Predict the whole domain instead of a corridor.
    #[arg(long)]
    pub full: bool,
    /// Model folder (config.json + weights.safetensors).
    #[arg(long, value_name = "DIR", default_value_os_t = predict::default_model_dir())]
    pub model: PathBuf,
    /// Output field (.npy); its sidecar .json is written beside it.
    #[arg(long, value_name = "wind.npy")]
    pub out: PathBuf,
    /// Print the time of each stage and the patch count on stderr.
    #[arg(long)]
    pub timings: bool,
    /// Horizontal cell size in metres, overriding the city's sidecar.
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// Planner parameters (TOML) whose flight band (z_min, z_max) bounds the corridor.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Check that a mission point lies over the city grid and inside its height.
pub(crate) fn check_inside(flag: &str, p: [f64; 3], g: &Grid3) -> Result<()> {
    let e = g.extent();
    let lo = g.origin;
    let inside = (0..3).all(|c| p[c] >= lo[c] && p[c] <= lo[c] + e[c]);
    if !inside {
        return Err(Error::bad_arg(
            flag,
            format!(
                "({}, {}, {}) m lies outside the city grid x {}..{} m, y {}..{} m, z {}..{} m",
                show_number(p[0]),
                show_number(p[1]),
                show_number(p[2]),
                lo[0],
                lo[0] + e[0],
                lo[1],
                lo[1] + e[1],
                lo[2],
                lo[2] + e[2]
            ),
            "give a point inside the city (city frame: x east, y north, z up, metres)",
        ));
    }
    Ok(())
}

/// The region from the flags; the city grid is used to check start and goal.
pub(crate) fn region(
    start: Option<&str>,
    goal: Option<&str>,
    corridor: Option<f64>,
    full: bool,
    band: [f64; 2],
    grid: &Grid3,
) -> Result<Region> {
    if full {
        if start.is_some() || goal.is_some() || corridor.is_some() {
            return Err(Error::bad_arg(
                "--full",
                "--full predicts the whole domain, so --start, --goal and --corridor do not apply",
                "give either --full or --start and --goal (with --corridor R)",
            ));
        }
        return Ok(Region::Full);
    }
    let (Some(s), Some(g)) = (start, goal) else {
        return Err(Error::bad_arg(
            if start.is_none() { "--start" } else { "--goal" },
            "a corridor needs both --start and --goal",
            "give --start X,Y,Z --goal X,Y,Z, or --full for the whole domain",
        ));
    };
    let s = super::plan::parse_point("--start", s)?;
    let g = super::plan::parse_point("--goal", g)?;
    check_inside("--start", s, grid)?;
    check_inside("--goal", g, grid)?;
    Ok(Region::Corridor(Corridor::new(
        s,
        g,
        corridor.unwrap_or(0.2),
        band,
    )?))
}

pub fn run(a: PredictArgs) -> Result<()> {
    let t_all = Instant::now();
    let wind = Wind::parse("--wind", &a.wind)?;
    if let Some(r) = a.corridor
        && !(r.is_finite() && r > 0.0)
    {
        return Err(Error::bad_arg(
            "--corridor",
            format!("{r} is not a positive width fraction"),
            "give the corridor's total width as a fraction of the start–goal distance, e.g. --corridor 0.2",
        ));
    }
    let cfg = match &a.config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    let params = FeatureParams::default();
    let t = Instant::now();
    let model = predict::load_model(&a.model)?;
    let load_model_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (c, notes) = city::load(&a.city, a.cell, params.dz_m)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let grid = city::to_voxels(&c, params.dz_m, params.top_m)?.grid;
    let load_city_s = t.elapsed().as_secs_f64();
    let region = region(
        a.start.as_deref(),
        a.goal.as_deref(),
        a.corridor,
        a.full,
        [cfg.z_min, cfg.z_max],
        &grid,
    )?;
    let p = predict::predict(&c, &wind, &model, &params, &Options::new(region.clone()))?;
    let t = Instant::now();
    save(&a.out, &p, &wind, &a.model, &region)?;
    let save_s = t.elapsed().as_secs_f64();
    eprintln!(
        "predicted {} of {} patches ({}×{}×{} cells each), {} of {} cells; wrote {}",
        p.patches_run,
        p.patches_total,
        p.patch_shape[0],
        p.patch_shape[1],
        p.patch_shape[2],
        p.predicted_cells(),
        p.grid.len(),
        a.out.display()
    );
    if let Some(c) = &p.top_continued {
        eprintln!(
            "  layers {:.1}–{:.1} m continued from the one below by the power-law profile instead of by one more level of patches",
            c.heights_m[0], c.heights_m[1]
        );
    }
    if a.timings {
        let tm = &p.timings;
        eprintln!(
            "timings on {} threads (load model {load_model_s:.3} s, load city {load_city_s:.3} s, save {save_s:.3} s):",
            rayon::current_num_threads()
        );
        for (name, s) in [
            ("rotate", tm.rotate),
            ("features", tm.features),
            ("FNO", tm.fno),
            ("blend", tm.blend),
            ("resample", tm.resample),
            ("total", tm.total()),
        ] {
            eprintln!("  {name:<10} {s:>8.3} s");
            if name == "features" {
                let f = &tm.feature_stages;
                eprintln!(
                    "    (SDF {:.3} s, horizontal MDDF {:.3} s, vertical MDDF {:.3} s, assemble {:.3} s)",
                    f.sdf, f.mddf_horizontal, f.mddf_vertical, f.assemble
                );
            }
        }
        eprintln!(
            "  patches    {} of {} (feature window {} × {} columns)",
            p.patches_run, p.patches_total, p.window[0], p.window[1]
        );
        eprintln!("  wall       {:>8.3} s", t_all.elapsed().as_secs_f64());
        if let Some(peak) = crate::memory::peak_rss_bytes() {
            eprintln!(
                "  peak memory {:>7.2} GiB",
                peak as f64 / (1u64 << 30) as f64
            );
        }
    }
    Ok(())
}

/// Write the field and its sidecar (source "fno", model, wind, corridor, patch count, and
/// `"outside_prediction": "nan"`, which lets `GridWind::from_npy` accept the NaN cells).
pub fn save(out: &Path, p: &Prediction, wind: &Wind, model: &Path, region: &Region) -> Result<()> {
    let g = &p.grid;
    crate::io::npy::write(out, &[g.nz, g.ny, g.nx, 3], &p.data)?;
    let mut extra = serde_json::Map::new();
    extra.insert("model".into(), model.display().to_string().into());
    extra.insert(
        "region".into(),
        match region {
            Region::Full => serde_json::json!({"kind": "full"}),
            Region::Corridor(c) => serde_json::json!({
                "kind": "corridor",
                "start": c.start,
                "goal": c.goal,
                "r": c.r,
                "band_m": c.band,
                "polygon": c.polygon.vertices,
            }),
        },
    );
    extra.insert("patches".into(), p.patches_run.into());
    extra.insert("patches_total".into(), p.patches_total.into());
    extra.insert("patch_shape".into(), serde_json::json!(p.patch_shape));
    let starts = |a: usize| serde_json::json!(p.lattice.axes[a].starts);
    extra.insert(
        "patch_starts".into(),
        serde_json::json!({"z": starts(0), "y": starts(1), "x": starts(2)}),
    );
    if let Some(c) = &p.top_continued {
        extra.insert(
            "top_continued".into(),
            serde_json::json!({
                "layers": c.layers,
                "heights_m": c.heights_m,
                "rule": "power law from the layer below (docs/predict.md, \"Top layers\")",
            }),
        );
    }
    extra.insert("outside_prediction".into(), "nan".into());
    crate::io::sidecar::Sidecar {
        dx: Some(g.dx),
        dy: Some(g.dy),
        dz: Some(g.dz),
        origin: Some(g.origin.to_vec()),
        wind: Some(*wind),
        source: Some("fno".into()),
        extra,
    }
    .write_for(out)
}
