//! `geowind cfd`: the time-averaged building-resolved wind of a city.

use crate::cfd::MAX_CFL;
use crate::cfd::boundary::TopBoundary;
use crate::cfd::defaults::defaults;
use crate::cfd::run::{self, Domain, RunConfig, Schedule};
use crate::cfd::solver::SolverSettings;
use crate::city;
use crate::error::{Error, Result};
use crate::wind::Wind;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(
    long_about = "Simulate the wind through a city with a large-eddy simulation and write \
its time mean.\n\n\
The city is voxelized (dz = 1.5 m by default) and simulated on its own grid up to \
max(--top, --top-over-hmax × the tallest building), with --margin of open ground around it. The wind enters through every side it blows into with the \
profile U(z) = SPEED·(z/10 m)^0.15 and leaves through the others. After a spin-up the velocity \
is averaged until its running mean changes by less than --mean-tol between windows. The \
spin-up starts on a grid twice as coarse (--precursor), whose flow is interpolated to the fine \
grid for a short fine spin-up (--spinup).\n\n\
Output: OUT.npy float32 (nz, ny, nx, 3) with (u east, v north, w up) in m/s at cell centres up \
to --top (solid cells 0), OUT.json with every setting and convergence figure, OUT.log.csv with \
one line per step. OUT.ckpt holds a checkpoint while running (deleted on success); after an \
interruption, rerun the same command with --resume.\n\n\
Method and sources: docs/cfd.md."
)]
pub struct CfdArgs {
    /// City height map (.npy float32/float64 (ny, nx), metres) or 3D occupancy (.npy uint8/bool
    /// (nz, ny, nx)); spacing from the sidecar F.json.
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Background wind SPEED,DIR: m/s at 10 m, and the direction it comes from in degrees
    /// clockwise from north (270 = from the west).
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Output mean velocity (.npy); the sidecar .json and log .log.csv are written beside it.
    #[arg(long, value_name = "OUT.npy")]
    pub out: PathBuf,
    /// Height the delivered field reaches, metres.
    #[arg(
        long,
        value_name = "METRES",
        default_value_t = 150.0,
        allow_hyphen_values = true
    )]
    pub top: f64,
    /// Spin-up on a grid twice as coarse on every axis before the fine grid starts, simulated
    /// seconds; 0 for none (default: two flow-through times T, T the domain length along the
    /// wind over SPEED; a coarse T costs about a sixteenth of a fine one).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub precursor: Option<f64>,
    /// Spin-up on the fine grid before averaging, simulated seconds (default: T/4 after the
    /// precursor, T without one).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub spinup: Option<f64>,
    /// Minimum averaging time, simulated seconds (default: one flow-through time).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub average: Option<f64>,
    /// Averaging gives up with an error after this long (default: five flow-through times).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub max_average: Option<f64>,
    /// Convergence tolerance: relative change of the running mean between windows of a
    /// quarter flow-through time.
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = defaults().schedule.mean_tol,
        allow_hyphen_values = true
    )]
    pub mean_tol: f64,
    /// Seed of the inflow perturbations; the same seed and thread count give identical output.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// CFL number of the time step (semi-Lagrangian advection is stable above 1).
    #[arg(
        long,
        value_name = "C",
        default_value_t = defaults().solver.cfl,
        allow_hyphen_values = true
    )]
    pub cfl: f64,
    /// Pressure-solve tolerance: max |∇·u|·Δx/U over fluid cells after each projection.
    #[arg(
        long,
        value_name = "TOL",
        default_value_t = defaults().solver.divergence_tol,
        allow_hyphen_values = true
    )]
    pub div_tol: f64,
    /// Horizontal cell size in metres, overriding the sidecar (default 4 m without one).
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// Vertical cell size in metres, for height-map cities.
    #[arg(long, value_name = "METRES", default_value_t = crate::grid::DEFAULT_DZ, allow_hyphen_values = true)]
    pub dz: f64,
    /// Building-free ground added around the city on every side, metres, so buildings on the
    /// city's edge do not meet the prescribed inflow head-on; the output is cropped back to the
    /// city's grid.
    #[arg(long, value_name = "METRES", default_value_t = defaults().domain.margin_m, allow_hyphen_values = true)]
    pub margin: f64,
    /// The domain top is at least this many times the tallest building (above --top when
    /// that is higher): the clearance that keeps the lid's blockage small (docs/cfd.md).
    #[arg(long, value_name = "FACTOR", default_value_t = defaults().domain.top_over_hmax, allow_hyphen_values = true)]
    pub top_over_hmax: f64,
    /// Condition at the domain top: free-slip (a lid: no flow through it) or open (zero
    /// normal gradient, so air the buildings lift can leave; docs/cfd.md).
    #[arg(long, value_name = "KIND", default_value_t = defaults().domain.top_boundary.name().to_string())]
    pub top_boundary: String,
    /// Continue an interrupted run from OUT.ckpt.
    #[arg(long)]
    pub resume: bool,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn positive(flag: &str, v: f64, fix: &str) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::bad_arg(
            flag,
            format!("{v} is not a positive number"),
            fix,
        ))
    }
}

pub fn run(a: CfdArgs) -> Result<()> {
    let wind = Wind::parse("--wind", &a.wind)?;
    if wind.speed <= 0.0 {
        return Err(Error::bad_arg(
            "--wind",
            format!(
                "speed {} m/s: the CFD needs a positive inflow speed",
                wind.speed
            ),
            "give a speed above 0, e.g. --wind 4,270",
        ));
    }
    positive(
        "--top",
        a.top,
        "give the field height in metres, e.g. --top 150",
    )?;
    positive(
        "--dz",
        a.dz,
        "give the vertical cell size in metres, e.g. --dz 1.5",
    )?;
    positive("--cfl", a.cfl, "give a CFL number such as 1.5")?;
    if a.cfl > MAX_CFL {
        return Err(Error::bad_arg(
            "--cfl",
            format!(
                "{} is above {MAX_CFL}: each step would carry the flow across more than {MAX_CFL} cells, and the averaging windows would hold a few steps each",
                crate::error::show_number(a.cfl)
            ),
            "give a CFL number up to 5; the solver is validated at the default 1.5 (docs/cfd.md)",
        ));
    }
    positive("--mean-tol", a.mean_tol, "give a fraction such as 0.01")?;
    positive("--div-tol", a.div_tol, "give a tolerance such as 1e-4")?;
    for (flag, v) in [
        ("--spinup", a.spinup),
        ("--average", a.average),
        ("--max-average", a.max_average),
    ] {
        if let Some(v) = v {
            positive(flag, v, "give a time in simulated seconds")?;
        }
    }
    if let Some(v) = a.precursor
        && !(v.is_finite() && v >= 0.0)
    {
        return Err(Error::bad_arg(
            "--precursor",
            format!("{v} is not a time of 0 s or more"),
            "give the coarse spin-up in simulated seconds, or 0 for none",
        ));
    }
    let top_boundary = TopBoundary::parse("--top-boundary", &a.top_boundary)?;
    run::check_top_over_hmax(a.top_over_hmax)?;
    run::check_writable(&a.out)?;
    let (c, notes) = city::load(&a.city, a.cell, a.dz)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    if let city::City::Heights(h) = &c {
        // Check the whole solver's memory before voxelizing, which allocates a grid itself.
        let nz = run::domain_layers(a.top, h.max_height() as f64, a.dz, a.top_over_hmax);
        let [mx, my] = run::margin_cells(a.margin.max(0.0), [h.dx, h.dy]);
        run::ensure_fits(h.nx + 2 * mx, h.ny + 2 * my, nz)?;
    }
    let vox = city::to_voxels(&c, a.dz, a.top)?;
    let domain = Domain::from_voxels(&vox, a.top, a.margin, a.top_over_hmax)?;
    let mut schedule = Schedule::defaults(&domain, &wind);
    if let Some(s) = a.precursor {
        schedule.precursor_s = s;
        if s == 0.0 {
            schedule.spinup_s = defaults().schedule.spinup_without_precursor_flow_throughs
                * domain.flow_through_s(&wind);
        }
    }
    if let Some(s) = a.spinup {
        schedule.spinup_s = s;
    }
    if let Some(s) = a.average {
        schedule.average_s = s;
        schedule.max_average_s = schedule.max_average_s.max(s);
    }
    if let Some(s) = a.max_average {
        schedule.max_average_s = s.max(schedule.average_s);
    }
    schedule.mean_tol = a.mean_tol;
    let solver = SolverSettings {
        cfl: a.cfl,
        divergence_tol: a.div_tol,
        seed: a.seed,
        top: top_boundary,
        ..SolverSettings::default()
    };
    let [nx, ny, nz] = domain.dims;
    eprintln!(
        "cfd: {nx} × {ny} × {nz} cells ({:.0} × {:.0} × {:.0} m, city plus {:.0} m of open ground \
         on each side), tallest building {:.1} m, {} threads",
        nx as f64 * domain.spacing[0],
        ny as f64 * domain.spacing[1],
        nz as f64 * domain.spacing[2],
        domain.margin[0] as f64 * domain.spacing[0],
        domain.h_max,
        rayon::current_num_threads()
    );
    let cfg = RunConfig {
        out: a.out.clone(),
        solver,
        schedule,
        resume: a.resume,
        progress: !a.quiet,
        checkpoint_every_s: 60.0,
        source_city: a.city.display().to_string(),
    };
    let s = run::execute(&domain, wind, &cfg)?;
    if let Some(p) = &s.precursor {
        eprintln!(
            "cfd: precursor on {} × {} × {} cells: {} steps of {:.3} s ({:.0} s simulated), CG \
             {:.1} its/step, {:.1} s wall; its flow projected onto the fine grid in {} CG its",
            p.dims_xyz[0],
            p.dims_xyz[1],
            p.dims_xyz[2],
            p.steps,
            p.dt_s,
            p.time_s,
            p.poisson_iterations_mean,
            p.wall_s,
            p.restart_poisson_iterations
        );
    }
    eprintln!(
        "cfd: {} steps of {:.3} s ({:.0} s simulated, {:.0} s averaged, mean change {:.2}%), \
         CG {:.1} its/step (max {}), max |div|·dx/U {:.1e}, {:.1} s wall, {:.2e} cell-updates/s",
        s.steps,
        s.dt,
        s.simulated_s,
        s.averaged_s,
        100.0 * s.final_mean_change,
        s.poisson_iterations_mean,
        s.poisson_iterations_max,
        s.max_divergence_rel,
        s.wall_s,
        s.cell_updates_per_s
    );
    if let Some(peak) = crate::memory::peak_rss_bytes() {
        eprintln!(
            "cfd: peak memory {:.2} GiB",
            peak as f64 / (1u64 << 30) as f64
        );
    }
    eprintln!("wrote {} and its sidecar", a.out.display());
    Ok(())
}
