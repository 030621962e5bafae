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
