//! `geowind city synth | info`.

use crate::city::{self, City, synth};
use crate::error::{Error, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum CityCmd {
    /// Print extent, cells, plan-area fraction, height statistics and the tallest building.
    Info(InfoArgs),
    /// Generate a synthetic city height map (F.npy + F.json) of a given urban style.
    #[command(
        long_about = "Generate a synthetic city: street blocks on oblique grids or irregular layouts, \
    filled with rectangular, L-shaped and courtyard buildings, parks and squares, rasterized to a \
    building height map.\n\n\
    Writes F.npy (float32 heights in metres above ground, shape (ny, nx), row j = south to north, \
    column i = west to east) and the sidecar F.json (dx, dy, origin [0,0,0], style, seed, size, \
    generator version). The same style, size, cell and seed give byte-identical files.\n\n\
    Example: geowind city synth --style midrise-grid --size 1200 --seed 1 --out city.npy"
    )]
    Synth(SynthArgs),
    /// Rasterize real buildings (GeoJSON footprints or CityJSON solids) into a height map.
    #[command(
        long_about = "Rasterize building footprints from a GeoJSON FeatureCollection into a \
    height map on a regular grid (cell-centre coverage; overlapping footprints take the maximum).\n\n\
    Polygon and MultiPolygon features with holes are read; other geometries are skipped. Roof \
    height, in order of preference: the `height` or `building:height` property (metres; strings \
    such as \"12 m\", \"12,5\" or \"40 ft\" are understood), else `building:levels` or \
    `levels` × 3 m, else --default-height.\n\n\
    WGS84 longitude/latitude (the GeoJSON default) is converted to a local east–north metric \
    frame on the tangent plane at the data's centre, recorded in the sidecar as `lonlat_origin`; \
    projected coordinates (a `crs` member, or values outside the lon/lat range) are taken as \
    metres as they are.\n\n\
    Example: geowind city import buildings.geojson --cell 4 --out city.npy"
    )]
    Import(ImportArgs),
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// GeoJSON FeatureCollection of building footprints, or a CityJSON file.
    pub input: PathBuf,
    /// Output height map (.npy); the sidecar .json is written beside it.
    #[arg(long, value_name = "F.npy")]
    pub out: PathBuf,
    /// Horizontal cell size in metres.
    #[arg(
        long,
        value_name = "METRES",
        default_value_t = 4.0,
        allow_hyphen_values = true
    )]
    pub cell: f64,
    /// Roof height for footprints with neither a height nor a level count, metres.
    #[arg(
        long,
        value_name = "METRES",
        default_value_t = 9.0,
        allow_hyphen_values = true
    )]
    pub default_height: f64,
    /// Open ground added around the footprints, metres.
    #[arg(
        long,
        value_name = "METRES",
        default_value_t = 20.0,
        allow_hyphen_values = true
    )]
    pub margin: f64,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// City height map (.npy, float32/float64, shape (ny, nx), metres above ground) or 3D
    /// occupancy (.npy, bool/uint8, shape (nz, ny, nx)); spacing from the sidecar F.json.
    pub city: PathBuf,
    /// Horizontal cell size in metres, overriding the sidecar (default 4 m without one).
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Urban style.
    #[arg(long, value_enum, value_name = "STYLE")]
    pub style: synth::Style,
    /// City size in metres, X or X,Y (east × north; one value makes a square), 40 m to 25 km.
    /// Rounded to a whole number of cells (a note says so).
    #[arg(long, value_name = "X[,Y]", allow_hyphen_values = true)]
    pub size: String,
    /// Random seed (a non-negative integer); each seed gives a different city of the style.
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub seed: u64,
    /// Output height map, a .npy path; the sidecar .json is written beside it.
    #[arg(long, value_name = "F.npy")]
    pub out: PathBuf,
    /// Horizontal cell size in metres (0.5 to 20).
    #[arg(
        long,
        value_name = "METRES",
        default_value_t = crate::grid::DEFAULT_DX,
        allow_hyphen_values = true
    )]
    pub cell: f64,
}

pub fn run(cmd: CityCmd) -> Result<()> {
    match cmd {
        CityCmd::Info(a) => info(a),
        CityCmd::Import(a) => import(a),
        CityCmd::Synth(a) => synth_cmd(a),
    }
}

fn synth_cmd(a: SynthArgs) -> Result<()> {
    if a.out.extension().is_none_or(|e| e != "npy") {
        return Err(Error::bad_arg(
            "--out",
            format!("{} does not end in .npy", a.out.display()),
            "name the output F.npy; its sidecar F.json is written beside it",
        ));
    }
    if let Some(dir) = a.out.parent()
        && !dir.as_os_str().is_empty()
        && !dir.is_dir()
    {
        return Err(Error::bad_arg(
            "--out",
            format!("folder {} does not exist", dir.display()),
            "create the folder first, or write somewhere else",
        ));
    }
    let (p, notes) = synth::SynthParams::new(a.style, &a.size, a.cell, a.seed)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let (hm, buildings) = synth::generate(&p)?;
    hm.save(&a.out, synth::sidecar_extra(&p, buildings))?;
    let s = city::stats::compute(&hm);
    println!(
        "wrote {} ({} city, seed {}, {} footprints)",
        a.out.display(),
        p.style.name(),
        p.seed,
        buildings
    );
    println!("{s}");
    Ok(())
}

fn info(a: InfoArgs) -> Result<()> {
    let (c, notes) = city::load(&a.city, a.cell, crate::grid::DEFAULT_DZ)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let h = match c {
        City::Heights(h) => h,
        City::Voxels(v) => city::voxel::heights_of(&v),
    };
    let s = city::stats::compute(&h);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&s).expect("stats serialize")
        );
    } else {
        println!("city              {}", a.city.display());
        println!("{s}");
    }
    Ok(())
}

fn import(a: ImportArgs) -> Result<()> {
    for (flag, v, lo) in [
        ("--cell", a.cell, f64::MIN_POSITIVE),
        ("--default-height", a.default_height, f64::MIN_POSITIVE),
        ("--margin", a.margin, 0.0),
    ] {
        if !(v.is_finite() && v >= lo) {
            return Err(Error::bad_arg(
                flag,
                format!("{v} is not a valid number of metres"),
                "give a positive value (the margin may be 0)",
            ));
        }
    }
    if a.out.extension().and_then(|e| e.to_str()) != Some("npy") {
        return Err(Error::bad_arg(
            "--out",
            format!("{} does not end in .npy", a.out.display()),
            "name the output like city.npy; its sidecar city.json is written beside it",
        ));
    }
    let opt = city::import::ImportOptions {
        cell: a.cell,
        default_height: a.default_height,
        margin: a.margin,
    };
    let (hm, imported) = city::import::import_file(&a.input, &opt)?;
    let mut extra = serde_json::Map::new();
    extra.insert("source_file".into(), a.input.display().to_string().into());
    extra.insert("generator".into(), "geowind city import".into());
    match &imported {
        city::import::Imported::GeoJson(r) => {
            extra.insert("footprints".into(), r.footprints.into());
            extra.insert(
                "heights".into(),
                serde_json::json!({
                    "from_height_property": r.from_height,
                    "from_levels_x3m": r.from_levels,
                    "from_default": r.from_default,
                    "default_m": a.default_height,
                }),
            );
            if let Some(o) = r.lonlat_origin {
                extra.insert("lonlat_origin".into(), serde_json::json!(o));
                extra.insert(
                    "projection".into(),
                    "local east-north tangent plane (WGS84) with (0, 0) at lonlat_origin".into(),
                );
            }
            println!(
                "imported {} footprints ({} skipped): heights from property {}, from levels × 3 m {}, default {} m for {}",
                r.footprints,
                r.skipped,
                r.from_height,
                r.from_levels,
                a.default_height,
                r.from_default
            );
            println!("roof heights {:.1}–{:.1} m", r.min_height, r.max_height);
            if let Some(o) = r.lonlat_origin {
                println!(
                    "lon/lat converted to local metres about lon {:.6}, lat {:.6}",
                    o[0], o[1]
                );
            }
        }
        city::import::Imported::CityJson(r) => {
            extra.insert("buildings".into(), r.buildings.into());
            extra.insert("roof_surfaces".into(), r.roof_surfaces.into());
            println!(
                "imported {} buildings: {} roof surfaces rasterized at their plane heights, {} buildings without roof semantics extruded",
                r.buildings, r.roof_surfaces, r.extruded
            );
        }
    }
    let crs = match &imported {
        city::import::Imported::GeoJson(r) => r.crs.as_ref(),
        city::import::Imported::CityJson(r) => r.crs.as_ref(),
    };
    if !extra.contains_key("projection") {
        extra.insert(
            "projection".into(),
            "input coordinates, metres, unchanged".into(),
        );
        if let Some(crs) = crs {
            extra.insert("crs".into(), crs.clone().into());
        }
    }
    hm.save(&a.out, extra)?;
    println!("wrote {} and its sidecar", a.out.display());
    println!("{}", city::stats::compute(&hm));
    Ok(())
}
