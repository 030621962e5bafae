//! `geowind city synth | info`.

use crate::city::{self, City};
use crate::error::Result;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum CityCmd {
    /// Print extent, cells, plan-area fraction, height statistics and the tallest building.
    Info(InfoArgs),
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// City height map (.npy, float32/float64, shape (ny, nx), metres above ground) or 3D
    /// occupancy (.npy, bool/uint8, shape (nz, ny, nx)); spacing from the sidecar F.json.
    pub city: PathBuf,
    /// Horizontal cell size in metres, overriding the sidecar (default 4 m without one).
    #[arg(long, value_name = "METRES")]
    pub cell: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: CityCmd) -> Result<()> {
    match cmd {
        CityCmd::Info(a) => info(a),
    }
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
        println!("{}", serde_json::to_string_pretty(&s).expect("stats serialize"));
    } else {
        println!("city              {}", a.city.display());
        println!("{s}");
    }
    Ok(())
}
