//! `geowind features`: geometry features of a city in the reference-wind frame.

use crate::city;
use crate::error::Result;
use crate::features::{self, FeatureParams};
use crate::wind::Wind;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(
    long_about = "Compute the neural operator's input features for a city.\n\n\
The city's height map is rotated by the yaw Q_θ that turns the wind into +x (the reference-wind \
frame; DIR 270 needs no rotation), voxelized (dz = 1.5 m to 150 m by default), and the channels \
of docs/features.md are computed: occupancy, signed distance to buildings, height, and the \
compressed horizontal and vertical multi-directional distance features (MDDF).\n\n\
Output: OUT.npy float32 of shape (nz, ny, nx, 17) on the reference-frame grid, and OUT.json with \
the grid, the frame (rotation angle and centres), the channel names and the settings used."
)]
pub struct FeaturesArgs {
    /// City height map (.npy float32/float64, (ny, nx), metres above ground) or 3D occupancy
    /// (.npy bool/uint8, (nz, ny, nx)); spacing from the sidecar F.json.
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Background wind SPEED,DIR: m/s at 10 m, and the direction it comes from in degrees
    /// clockwise from north (270 = from the west). Only DIR affects features.
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Output feature volume (.npy); its sidecar .json is written beside it.
    #[arg(long, value_name = "OUT.npy")]
    pub out: Option<PathBuf>,
    /// Horizontal cell size in metres, overriding the sidecar (default 4 m without one).
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// Features config (TOML), default configs/features.toml (built in).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print how long each stage took.
    #[arg(long)]
    pub timings: bool,
}

pub fn run(a: FeaturesArgs) -> Result<()> {
    let wind = Wind::parse("--wind", &a.wind)?;
    let params = match &a.config {
        Some(p) => FeatureParams::from_file(p)?,
        None => FeatureParams::default(),
    };
    let t_load = std::time::Instant::now();
    let (c, notes) = city::load(&a.city, a.cell, params.dz_m)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let load_s = t_load.elapsed().as_secs_f64();
    let (f, tm) = features::for_city(&c, &wind, &params)?;
    let g = f.grid;
    eprintln!(
        "features: {} × {} × {} cells (nx × ny × nz), {} channels, frame rotated by {:.1}°",
        g.nx,
        g.ny,
        g.nz,
        features::N_CHANNELS,
        f.frame.theta.to_degrees()
    );
    let mut save_s = 0.0;
    if let Some(out) = &a.out {
        let t = std::time::Instant::now();
        f.save(out, &wind)?;
        save_s = t.elapsed().as_secs_f64();
        eprintln!("wrote {} and its sidecar", out.display());
    }
    if a.timings {
        eprintln!(
            "timings on {} threads (load {load_s:.3} s, save {save_s:.3} s):",
            rayon::current_num_threads()
        );
        eprint!("{tm}");
        if let Some(peak) = crate::memory::peak_rss_bytes() {
            eprintln!(
                "  peak memory      {:>8.2} GiB",
                peak as f64 / (1u64 << 30) as f64
            );
        }
    }
    Ok(())
}
