//! A complete CFD run: build the domain from a city, spin up, average to convergence,
//! checkpoint periodically, and write the mean field with a sidecar recording how it was made.

use super::averaging::Averager;
use super::boundary;
use super::checkpoint::{self, Header};
use super::profile::InflowProfile;
use super::solver::{Simulation, SolverSettings};
use crate::city::Voxels;
use crate::error::{Error, Result};
use crate::io::{npy, sidecar::Sidecar};
use crate::wind::Wind;
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Minimum domain height, m: the delivered field reaches at least this far.
pub const MIN_TOP: f64 = 150.0;
/// The domain top is at least this many times the tallest building above ground, so the
/// blockage of the free-slip lid stays small: `[domain] top_over_hmax` of configs/cfd.toml (4;
/// Franke et al. 2007, COST 732 best-practice guideline, recommend 5).
pub fn top_over_hmax() -> f64 {
    super::defaults::defaults().domain.top_over_hmax
}

/// Roughness length of ground and roofs, m: the z₀ whose log law has the local power-law
/// exponent 1/ln(z_ref/z₀) = 0.15 at z_ref = 10 m, matching the inflow profile.
pub const Z0_M: f64 = 0.0127;

/// Default building-free fetch added around the city on every side, m: `[domain] margin_m` of
/// configs/cfd.toml (40; docs/cfd.md, "Grid and domain"). Without it a building on the city's
/// edge meets the prescribed inflow head-on, and a notch between such a building and the edge
/// becomes a dead end that the inflow must leave upward as a jet (seen: 42 m/s in a 4 m/s
/// wind). COST 732 (Franke et al. 2007) recommends 5 H of fetch; 40 m (10 cells) is our cost
/// compromise that removes the jets.
pub fn default_margin_m() -> f64 {
    super::defaults::defaults().domain.margin_m
}

/// The simulation domain for one city.
#[derive(Clone, Debug)]
pub struct Domain {
    /// (nx, ny, nz) of the simulated grid, margins included.
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    /// South-west-bottom corner of the simulated grid (the city's origin minus the margin).
    pub origin: [f64; 3],
    /// Building-free cells added on each horizontal side: [west and east, south and north].
    pub margin: [usize; 2],
    /// C-order [nz][ny][nx], 1 = building.
    pub solid: Vec<u8>,
    /// Layers of the delivered field (its top is `delivered_nz · dz`).
    pub delivered_nz: usize,
    pub h_max: f64,
}

impl Domain {
    /// Extend the city's voxels with air up to the domain top: max(`top`, `top_over_hmax`·H_max)
    /// (4 by default, [`top_over_hmax`]), where `top` (≥ 150 m is not required) is the height
    /// the delivered field reaches, and with `margin_m` of open ground on every horizontal side
    /// (rounded up to whole cells).
    pub fn from_voxels(v: &Voxels, top: f64, margin_m: f64, top_over_hmax: f64) -> Result<Domain> {
        let g = v.grid;
        check_top_over_hmax(top_over_hmax)?;
        if !(margin_m.is_finite() && margin_m >= 0.0) {
            return Err(Error::bad_arg(
                "--margin",
                format!("{margin_m} is not a length of 0 m or more"),
                format!(
                    "give the fetch around the city in metres, e.g. --margin {}",
                    default_margin_m()
                ),
            ));
        }
        let margin = margin_cells(margin_m, [g.dx, g.dy]);
        let layer = g.nx * g.ny;
        let top_solid_layer = (0..g.nz)
            .rev()
            .find(|&k| v.solid[k * layer..(k + 1) * layer].iter().any(|&s| s != 0));
        let h_max = top_solid_layer.map_or(0.0, |k| (k + 1) as f64 * g.dz);
        if h_max >= top {
            return Err(Error::bad_arg(
                "--top",
                format!(
                    "the tallest building reaches {h_max:.1} m, at or above the domain top {top:.1} m"
                ),
                format!(
                    "give --top above {h_max:.0} m (the solver adds clearance to {top_over_hmax}×H_max itself)"
                ),
            ));
        }
        let delivered_nz = crate::city::voxel::layers_for(top, g.dz);
        let nz = domain_layers(top, h_max, g.dz, top_over_hmax).max(g.nz.min(delivered_nz));
        let (nx, ny) = (g.nx + 2 * margin[0], g.ny + 2 * margin[1]);
        ensure_fits(nx, ny, nz)?;
        let mut solid = vec![0u8; nx * ny * nz];
        for k in 0..g.nz.min(nz) {
            for j in 0..g.ny {
                let src = &v.solid[k * layer + j * g.nx..][..g.nx];
                let dst = (k * ny + j + margin[1]) * nx + margin[0];
                solid[dst..dst + g.nx].copy_from_slice(src);
            }
        }
        Ok(Domain {
            dims: [nx, ny, nz],
            spacing: [g.dx, g.dy, g.dz],
            origin: [
                g.origin[0] - margin[0] as f64 * g.dx,
                g.origin[1] - margin[1] as f64 * g.dy,
                g.origin[2],
            ],
            margin,
            solid,
            delivered_nz,
            h_max,
        })
    }

    /// (nx, ny) of the city inside the margins: the delivered field's horizontal size.
    pub fn city_dims(&self) -> [usize; 2] {
        [
            self.dims[0] - 2 * self.margin[0],
            self.dims[1] - 2 * self.margin[1],
        ]
    }

    pub fn n_cells(&self) -> usize {
        self.dims.iter().product()
    }

    /// Time for the wind at 10 m to cross the domain along d, s.
    pub fn flow_through_s(&self, wind: &Wind) -> f64 {
        let d = wind.toward();
        let len = d[0].abs() * self.dims[0] as f64 * self.spacing[0]
            + d[1].abs() * self.dims[1] as f64 * self.spacing[1];
        len / wind.speed
    }
}

/// Fail with a clear error if the solver's arrays for an nx × ny × nz grid would not fit in
/// memory (checked before anything that size is allocated).
pub fn ensure_fits(nx: usize, ny: usize, nz: usize) -> Result<()> {
    let cells = (nx as u64) * (ny as u64) * (nz as u64);
    crate::memory::ensure_fits(
        &format!("the CFD of a {nx}×{ny}×{nz} grid"),
        cells.saturating_mul(bytes_per_cell()),
        "crop the city, or use coarser cells (--cell, --dz)",
    )
}

/// Margin cells [x, y] for a fetch of `margin_m` metres on cells of `spacing` [dx, dy].
pub fn margin_cells(margin_m: f64, spacing: [f64; 2]) -> [usize; 2] {
    // The small slack keeps 40 m on 4 m cells at exactly 10 cells despite rounding.
    spacing.map(|d| ((margin_m / d) - 1e-9).ceil().max(0.0) as usize)
}

/// Layers of the simulated domain for a city of tallest building `h_max` and delivered `top`,
/// with the top at least `top_over_hmax`·H_max.
pub fn domain_layers(top: f64, h_max: f64, dz: f64, top_over_hmax: f64) -> usize {
    crate::city::voxel::layers_for(top.max(top_over_hmax * h_max), dz)
}

/// The domain top must clear the tallest building: a factor of 1 or less would put the lid
/// on the roofs.
pub fn check_top_over_hmax(f: f64) -> Result<()> {
    if f.is_finite() && f > 1.0 && f <= 20.0 {
        return Ok(());
    }
    Err(Error::bad_arg(
        "--top-over-hmax",
        format!(
            "{} is not a factor between 1 and 20 of the tallest building",
            crate::error::show_number(f)
        ),
        format!(
            "give the domain top as a multiple of the tallest building, e.g. --top-over-hmax {} (the default)",
            top_over_hmax()
        ),
    ))
}

/// Working memory of the solver per cell: velocity, scratch and mean (about 12 f64), pressure,
/// viscosity, face viscosity, divergence and the multigrid hierarchy with CG vectors; plus an
/// eighth of that for the coarse precursor's twin grid, alive beside the fine one
/// ([`super::precursor`]).
pub fn bytes_per_cell() -> u64 {
    let fine = 8 * 24 + super::poisson::Poisson::bytes_per_cell();
    fine + fine.div_ceil(8)
}

/// How long to simulate and when to stop.
#[derive(Clone, Debug)]
pub struct Schedule {
    /// Spin-up on the coarse twin grid before the fine one starts (`precursor`), s of
    /// simulated time; 0 for none.
    pub precursor_s: f64,
    /// Spin-up on the fine grid (after the precursor, if any), s.
    pub spinup_s: f64,
    /// Minimum averaging time, s.
    pub average_s: f64,
    /// Averaging gives up (with an error) after this long without convergence, s.
    pub max_average_s: f64,
    /// Convergence windows, s.
    pub window_s: f64,
    /// Relative change of the running mean between windows that counts as converged.
    pub mean_tol: f64,
}

impl Schedule {
    /// The `[schedule]` of configs/cfd.toml, in flow-through times T (domain length along d
    /// over the 10 m speed): a coarse precursor spin-up of 2 T, a fine spin-up of T/4, windows
    /// of T/4, at least 1 T and at most 5 T of averaging, 1 % tolerance.
    pub fn defaults(domain: &Domain, wind: &Wind) -> Schedule {
        let t = domain.flow_through_s(wind);
        let d = &super::defaults::defaults().schedule;
        Schedule {
            precursor_s: d.precursor_flow_throughs * t,
            spinup_s: d.spinup_flow_throughs * t,
            average_s: d.average_flow_throughs * t,
            max_average_s: d.max_average_flow_throughs * t,
            window_s: d.window_flow_throughs * t,
            mean_tol: d.mean_tol,
        }
    }
}

pub struct RunConfig {
    pub out: PathBuf,
    pub solver: SolverSettings,
    pub schedule: Schedule,
    pub resume: bool,
    pub progress: bool,
    /// Wall-clock seconds between checkpoints.
    pub checkpoint_every_s: f64,
    pub source_city: String,
}

/// Figures of a finished run, also written to the sidecar.
#[derive(Clone, Debug)]
pub struct Summary {
    pub steps: u64,
    pub dt: f64,
    pub simulated_s: f64,
    pub averaged_s: f64,
    pub final_mean_change: f64,
    pub poisson_iterations_mean: f64,
    pub poisson_iterations_max: usize,
    pub max_divergence_rel: f64,
    pub wall_s: f64,
    pub cell_updates_per_s: f64,
    pub precursor: Option<PrecursorReport>,
    pub sidecar: Value,
}

/// Counters carried through checkpoints.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct Counters {
    step: u64,
    time: f64,
    windows: u64,
    poisson_iterations_total: u64,
    poisson_iterations_max: usize,
    max_divergence_rel: f64,
    viscosity_capped_max: usize,
    outflow_correction_max: f64,
    /// The precursor's figures (None without one; kept through checkpoints for the sidecar).
    #[serde(default)]
    precursor: Option<PrecursorReport>,
}

/// What the coarse precursor did, for the sidecar and the closing line.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct PrecursorReport {
    pub dims_xyz: [usize; 3],
    pub spacing_m: [f64; 3],
    pub dt_s: f64,
    pub steps: u64,
    pub time_s: f64,
    pub poisson_iterations_mean: f64,
    /// CG iterations of the projection of the interpolated flow on the fine grid.
    pub restart_poisson_iterations: usize,
    pub wall_s: f64,
}

/// Spin the flow up on the domain's coarse twin for `cfg.schedule.precursor_s`, then start
/// `sim` from it (docs/cfd.md, "Precursor spin-up").
fn run_precursor(
    domain: &Domain,
    wind: Wind,
    cfg: &RunConfig,
    profile: Option<&InflowProfile>,
    sim: &mut Simulation,
) -> Result<PrecursorReport> {
    let started = Instant::now();
    let cg = super::precursor::coarsen(domain.dims, domain.spacing, &domain.solid);
    let mut coarse = Simulation::with_profile(
        cg.dims,
        cg.spacing,
        &cg.solid,
        wind,
        cfg.solver,
        profile.cloned(),
    )?;
    let steps = (cfg.schedule.precursor_s / coarse.dt).ceil() as u64;
    let bar = progress_bar(cfg.progress, steps, 0);
    let mut iterations = 0u64;
    for s in 0..steps {
        let rep = coarse.step().map_err(|e| match e {
            Error::Numerical(m) => Error::Numerical(format!("precursor (coarse grid): {m}")),
            e => e,
        })?;
        iterations += rep.poisson.iterations as u64;
        bar.set_position(s + 1);
        bar.set_message(format!(
            "precursor on {} × {} × {} cells t={:.0}s CG {} its",
            cg.dims[0], cg.dims[1], cg.dims[2], coarse.time, rep.poisson.iterations
        ));
    }
    bar.finish_and_clear();
    let vel = super::precursor::prolong(&coarse.grid, &coarse.vel, &sim.grid);
    let (dt_s, time_s) = (coarse.dt, coarse.time);
    // The twin's memory goes before the fine projection's scratch is touched.
    drop(coarse);
    let restart = sim.restart_from(vel)?;
    Ok(PrecursorReport {
        dims_xyz: cg.dims,
        spacing_m: cg.spacing,
        dt_s,
        steps,
        time_s,
        poisson_iterations_mean: iterations as f64 / steps.max(1) as f64,
        restart_poisson_iterations: restart.iterations,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

fn solid_hash(solid: &[u8]) -> String {
    // FNV-1a: a cheap fingerprint that a different city is not resumed from this checkpoint.
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in solid {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// Steps per phase from the schedule.
struct Steps {
    spinup: u64,
    window: u64,
    min_windows: u64,
    max_windows: u64,
}

fn steps_for(s: &Schedule, dt: f64) -> Steps {
    let n = |t: f64| (t / dt).ceil().max(1.0) as u64;
    let window = n(s.window_s);
    let min_windows = ((s.average_s / s.window_s).ceil() as u64).max(2);
    let max_windows = ((s.max_average_s / s.window_s).ceil() as u64).max(min_windows);
    Steps {
        spinup: (s.spinup_s / dt).ceil() as u64,
        window,
        min_windows,
        max_windows,
    }
}

/// Paths the run writes: the output, its temporary twin, the checkpoint and the log.
fn partial_path(out: &Path) -> PathBuf {
    out.with_extension("partial.npy")
}

/// Fail early if the output directory is not writable, before hours of simulation.
pub fn check_writable(out: &Path) -> Result<()> {
    let probe = partial_path(out);
    let fix = "choose an --out in a directory you can write to";
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        return Err(Error::bad_arg(
            "--out",
            format!("directory {} does not exist", dir.display()),
            fix,
        ));
    }
    std::fs::File::create(&probe).map_err(|e| {
        Error::bad_arg(
            "--out",
            format!("cannot write {} ({e})", probe.display()),
            fix,
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

pub fn execute(domain: &Domain, wind: Wind, cfg: &RunConfig) -> Result<Summary> {
    execute_with_profile(domain, wind, cfg, None)
}

/// As [`execute`], with a prescribed inflow profile instead of the power law (measured-data
/// validation, `cfd::measured`); `None` is exactly [`execute`].
pub fn execute_with_profile(
    domain: &Domain,
    wind: Wind,
    cfg: &RunConfig,
    profile: Option<&InflowProfile>,
) -> Result<Summary> {
    let started = Instant::now();
    check_writable(&cfg.out)?;
    let mut sim = Simulation::with_profile(
        domain.dims,
        domain.spacing,
        &domain.solid,
        wind,
        cfg.solver,
        profile.cloned(),
    )?;
    let steps = steps_for(&cfg.schedule, sim.dt);
    let mut avg = Averager::new(&sim.grid);
    let mut ctr = Counters::default();
    let fingerprint = json!({
        "solver_version": super::SOLVER_VERSION,
        "dims": domain.dims,
        "spacing": domain.spacing,
        "wind": wind,
        "solver": cfg.solver,
        "dt": sim.dt,
        "spinup_steps": steps.spinup,
        "window_steps": steps.window,
        "solid": solid_hash(&domain.solid),
    });
    let mut fingerprint = fingerprint;
    if cfg.schedule.precursor_s > 0.0 {
        // Only then, so that the checkpoints of runs without one keep their fingerprint.
        fingerprint["precursor_s"] = json!(cfg.schedule.precursor_s);
    }
    if let Some(p) = profile {
        fingerprint["inflow_profile"] = json!(p);
    }
    let ckpt_path = checkpoint::path_for(&cfg.out);
    let log_path = cfg.out.with_extension("log.csv");
    let mut resumed_from = None;
    if cfg.resume {
        if !ckpt_path.exists() {
            return Err(Error::bad_arg(
                "--resume",
                format!("no checkpoint {} to resume from", ckpt_path.display()),
                "run without --resume to start from the beginning",
            ));
        }
        let (header, arrays) = checkpoint::load(&ckpt_path)?;
        if header.fingerprint != fingerprint {
            return Err(Error::bad_file(
                &ckpt_path,
                "was written for a different city, wind or solver settings",
                "rerun with the same arguments as the interrupted run, or without --resume",
            ));
        }
        restore(&mut sim, &mut avg, &mut ctr, &header, arrays).ok_or_else(|| {
            Error::bad_file(
                &ckpt_path,
                "does not match this grid",
                "delete it and run again without --resume",
            )
        })?;
        resumed_from = Some(ctr.step);
    }
    if resumed_from.is_none() && cfg.schedule.precursor_s > 0.0 {
        ctr.precursor = Some(run_precursor(domain, wind, cfg, profile, &mut sim)?);
    }
    let mut log = open_log(&log_path, resumed_from.is_some())?;
    let total_steps = |windows: u64| steps.spinup + windows * steps.window;
    let bar = progress_bar(cfg.progress, total_steps(steps.min_windows), ctr.step);
    let u_scale_dx = wind.speed / domain.spacing[0].min(domain.spacing[1]);
    let mut last_ckpt = Instant::now();
    // Checkpoints are every `checkpoint_every_s`, or rarer when writing one takes long (a
    // 1.2 km city's is about 0.8 GB), so that writing them costs at most about 2 % of the run.
    let mut ckpt_every_s = cfg.checkpoint_every_s;
    let mut steps_this_session = 0u64;
    let mut change = f64::NAN;
    loop {
        let averaging = ctr.step >= steps.spinup;
        let rep = sim.step()?;
        steps_this_session += 1;
        ctr.step = sim.step;
        ctr.time = sim.time;
        ctr.poisson_iterations_total += rep.poisson.iterations as u64;
        ctr.poisson_iterations_max = ctr.poisson_iterations_max.max(rep.poisson.iterations);
        let div_rel = rep.max_divergence / u_scale_dx;
        ctr.max_divergence_rel = ctr.max_divergence_rel.max(div_rel);
        ctr.viscosity_capped_max = ctr.viscosity_capped_max.max(rep.viscosity_capped);
        ctr.outflow_correction_max = ctr.outflow_correction_max.max(rep.outflow_correction.abs());
        let mut window_change = None;
        if averaging {
            avg.add(&sim.grid, &sim.vel);
            if (ctr.step - steps.spinup).is_multiple_of(steps.window) {
                ctr.windows += 1;
                window_change = avg.close_window();
                if let Some(c) = window_change {
                    change = c;
                }
            }
        }
        writeln!(
            log,
            "{},{:.4},{},{},{:.3e},{:.3e},{:.4},{},{:.3},{:.3},{:.3},{:.2},{:.2},{:.2}",
            ctr.step,
            ctr.time,
            if averaging { "average" } else { "spinup" },
            rep.poisson.iterations,
            div_rel,
            rep.outflow_correction,
            rep.max_speed,
            window_change.map_or(String::new(), |c| format!("{c:.3e}")),
            rep.seconds[0],
            rep.seconds[1],
            rep.seconds[2],
            rep.cpu_seconds[0],
            rep.cpu_seconds[1],
            rep.cpu_seconds[2],
        )
        .and_then(|_| log.flush())
        .map_err(|e| Error::io(&log_path, e))?;
        bar.set_position(ctr.step);
        bar.set_message(format!(
            "{} t={:.0}s CG {} its{}",
            if averaging { "averaging" } else { "spin-up" },
            ctr.time,
            rep.poisson.iterations,
            if change.is_finite() {
                format!(" Δmean {:.2}%", 100.0 * change)
            } else {
                String::new()
            }
        ));
        let converged = window_change.is_some()
            && ctr.windows >= steps.min_windows
            && change < cfg.schedule.mean_tol;
        if converged {
            break;
        }
        let gave_up = window_change.is_some() && ctr.windows >= steps.max_windows;
        if gave_up || last_ckpt.elapsed().as_secs_f64() >= ckpt_every_s {
            let t = Instant::now();
            save_checkpoint(&ckpt_path, &fingerprint, &sim, &avg, &ctr)?;
            ckpt_every_s = cfg
                .checkpoint_every_s
                .max(CKPT_INTERVAL_PER_WRITE * t.elapsed().as_secs_f64());
            last_ckpt = Instant::now();
        }
        if gave_up {
            bar.abandon();
            return Err(Error::Numerical(format!(
                "the time mean did not converge: after {:.0} s of averaging it still changes by \
                 {:.2}% per {:.0} s window (tolerance {:.2}%); the state is saved in {}\n  fix: \
                 rerun the same command with --resume and a larger --max-average",
                ctr.time - steps.spinup as f64 * sim.dt,
                100.0 * change,
                cfg.schedule.window_s,
                100.0 * cfg.schedule.mean_tol,
                ckpt_path.display()
            )));
        }
        if ctr.windows >= steps.min_windows {
            bar.set_length(total_steps(ctr.windows + 1));
        }
    }
    bar.finish_and_clear();
    log.flush().map_err(|e| Error::io(&log_path, e))?;
    let wall_s = started.elapsed().as_secs_f64();
    let final_div_rel = sim.max_divergence() / u_scale_dx;
    let fl = boundary::fluxes(&sim.grid, &sim.vel);
    let averaged_s = (ctr.step - steps.spinup) as f64 * sim.dt;
    let cell_updates_per_s = (steps_this_session as f64 * domain.n_cells() as f64) / wall_s;
    let inflow_profile = match profile {
        Some(p) => {
            json!({"table": p, "note": "prescribed profile, linear between heights (cfd::profile)"})
        }
        None => json!("U(z) = SPEED (z/10 m)^0.15"),
    };
    let summary_json = json!({
        "solver_version": super::SOLVER_VERSION,
        "method": "LES, incompressible Navier–Stokes on a MAC grid (docs/cfd.md)",
        "advection": cfg.solver.interpolant.describe(),
        "turbulence": {"model": "Smagorinsky", "C_s": cfg.solver.smagorinsky, "wall_damping": "mixing length min(C_s Δ, κ d_wall), κ = 0.41"},
        "walls": {"ground_and_roofs": "log-law stress", "z0_m": cfg.solver.z0, "lateral": "no-slip"},
        "top_boundary": {"kind": cfg.solver.top, "description": cfg.solver.top.describe()},
        "pressure": {"solver": "multigrid-preconditioned CG", "tolerance_max_div_dx_over_U": cfg.solver.divergence_tol},
        "inflow": {"profile": inflow_profile, "perturbation": cfg.solver.perturbation, "perturbation_correlation_s": sim.inflow.correlation_s, "sides_wesn": sim.grid.sides},
        "cfl": cfg.solver.cfl,
        "seed": cfg.solver.seed,
        "threads": rayon::current_num_threads(),
        "domain": {"dims_xyz": domain.dims, "margin_cells_xy": domain.margin, "margin_m": domain.margin[0] as f64 * domain.spacing[0], "top_m": domain.dims[2] as f64 * domain.spacing[2], "delivered_top_m": domain.delivered_nz as f64 * domain.spacing[2], "h_max_m": domain.h_max},
        "precursor": ctr.precursor,
        "simulated": {"dt_s": sim.dt, "steps": ctr.step, "time_s": ctr.time, "spinup_s": steps.spinup as f64 * sim.dt, "averaged_s": averaged_s, "samples": avg.samples, "window_s": steps.window as f64 * sim.dt, "windows": ctr.windows},
        "convergence": {
            "mean_change_final": change,
            "mean_tolerance": cfg.schedule.mean_tol,
            "window_changes": avg.changes,
            "poisson_iterations_mean": ctr.poisson_iterations_total as f64 / ctr.step as f64,
            "poisson_iterations_max": ctr.poisson_iterations_max,
            "poisson_levels": sim.projection.poisson.n_levels(),
            "max_div_dx_over_U_final": final_div_rel,
            "max_div_dx_over_U_run": ctr.max_divergence_rel,
            "outflow_over_inflow_final": (fl.outflow + fl.top) / fl.inflow,
            "top_outflow_over_inflow_final": fl.top / fl.inflow,
            "outflow_correction_max_m_s": ctr.outflow_correction_max,
            "viscosity_capped_cells_max": ctr.viscosity_capped_max,
        },
        "performance": {"wall_s_this_session": wall_s, "cell_updates_per_s": cell_updates_per_s, "resumed_from_step": resumed_from},
        "city": cfg.source_city,
    });
    write_output(domain, &avg, wind, &cfg.out, summary_json.clone())?;
    // The result is safely written; the checkpoint has served its purpose.
    let _ = std::fs::remove_file(&ckpt_path);
    Ok(Summary {
        steps: ctr.step,
        dt: sim.dt,
        simulated_s: ctr.time,
        averaged_s,
        final_mean_change: change,
        poisson_iterations_mean: ctr.poisson_iterations_total as f64 / ctr.step as f64,
        poisson_iterations_max: ctr.poisson_iterations_max,
        max_divergence_rel: final_div_rel,
        wall_s,
        cell_updates_per_s,
        precursor: ctr.precursor.clone(),
        sidecar: summary_json,
    })
}

fn progress_bar(show: bool, len: u64, pos: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "cfd {elapsed_precise} [{bar:30}] {pos}/{len} steps, ETA {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(pos);
    bar
}

fn open_log(path: &Path, append: bool) -> Result<std::io::BufWriter<std::fs::File>> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(append)
        .truncate(!append)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let mut w = std::io::BufWriter::new(file);
    if !append {
        writeln!(
            w,
            "step,time_s,phase,poisson_iterations,max_div_dx_over_U,outflow_correction_m_s,max_speed_m_s,window_mean_change,advect_s,les_s,project_s,advect_cpu_s,les_cpu_s,project_cpu_s"
        )
        .map_err(|e| Error::io(path, e))?;
    }
    Ok(w)
}

/// Wall time between checkpoints is at least this many times the time one takes to write.
const CKPT_INTERVAL_PER_WRITE: f64 = 50.0;

fn save_checkpoint(
    path: &Path,
    fingerprint: &Value,
    sim: &Simulation,
    avg: &Averager,
    ctr: &Counters,
) -> Result<()> {
    let empty = Vec::new();
    let prev = avg.previous.as_ref().unwrap_or(&empty);
    let samples = [avg.samples as f64];
    let arrays: [(&str, &[f64]); 8] = [
        ("u", &sim.vel.u),
        ("v", &sim.vel.v),
        ("w", &sim.vel.w),
        ("phi", &sim.projection.phi),
        ("noise", &sim.inflow.noise),
        ("sum", &avg.sum),
        ("previous", prev),
        ("samples", &samples),
    ];
    let header = Header {
        fingerprint: fingerprint.clone(),
        state: json!({"counters": ctr, "changes": avg.changes}),
        arrays: arrays
            .iter()
            .map(|(n, a)| (n.to_string(), a.len()))
            .collect(),
    };
    let data: Vec<&[f64]> = arrays.iter().map(|(_, a)| *a).collect();
    checkpoint::save(path, &header, &data)
}

fn restore(
    sim: &mut Simulation,
    avg: &mut Averager,
    ctr: &mut Counters,
    header: &Header,
    mut arrays: Vec<Vec<f64>>,
) -> Option<()> {
    if arrays.len() != 8 {
        return None;
    }
    let same = |a: &Vec<f64>, b: &Vec<f64>| a.len() == b.len();
    let samples = arrays.pop()?;
    let prev = arrays.pop()?;
    let sum = arrays.pop()?;
    let noise = arrays.pop()?;
    let phi = arrays.pop()?;
    let w = arrays.pop()?;
    let v = arrays.pop()?;
    let u = arrays.pop()?;
    if !(same(&u, &sim.vel.u)
        && same(&v, &sim.vel.v)
        && same(&w, &sim.vel.w)
        && same(&phi, &sim.projection.phi)
        && same(&noise, &sim.inflow.noise)
        && same(&sum, &avg.sum))
    {
        return None;
    }
    *ctr = serde_json::from_value(header.state.get("counters")?.clone()).ok()?;
    avg.changes = serde_json::from_value(header.state.get("changes")?.clone()).ok()?;
    sim.vel.u = u;
    sim.vel.v = v;
    sim.vel.w = w;
    sim.projection.phi = phi;
    sim.inflow.noise = noise;
    sim.step = ctr.step;
    sim.time = ctr.time;
    avg.sum = sum;
    avg.previous = if prev.is_empty() { None } else { Some(prev) };
    avg.samples = *samples.first()? as u64;
    Some(())
}

/// The mean field, (nz, ny, nx, 3) f32 at cell centres up to the delivered top, written to a
/// temporary name with its sidecar and then renamed over the output.
fn write_output(domain: &Domain, avg: &Averager, wind: Wind, out: &Path, cfd: Value) -> Result<()> {
    let [full_nx, full_ny, _] = domain.dims;
    let [nx, ny] = domain.city_dims();
    let [mx, my] = domain.margin;
    let nz = domain.delivered_nz.min(domain.dims[2]);
    let mean = avg.mean();
    // Crop the margins: the field lies on the city's own grid.
    let mut field: Vec<f32> = Vec::with_capacity(3 * nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            let row = 3 * ((k * full_ny + j + my) * full_nx + mx);
            field.extend(mean[row..row + 3 * nx].iter().map(|&v| v as f32));
        }
    }
    if field.iter().any(|v| !v.is_finite()) {
        return Err(Error::Numerical(
            "the mean field contains NaN or infinity".into(),
        ));
    }
    let tmp = partial_path(out);
    npy::write(&tmp, &[nz, ny, nx, 3], &field)?;
    let mut extra = serde_json::Map::new();
    extra.insert("cfd".into(), cfd);
    Sidecar {
        dx: Some(domain.spacing[0]),
        dy: Some(domain.spacing[1]),
        dz: Some(domain.spacing[2]),
        origin: Some(vec![
            domain.origin[0] + mx as f64 * domain.spacing[0],
            domain.origin[1] + my as f64 * domain.spacing[1],
            domain.origin[2],
        ]),
        wind: Some(wind),
        source: Some("cfd".into()),
        extra,
    }
    .write_for(&tmp)?;
    let tmp_json = crate::io::sidecar::path_for(&tmp);
    let out_json = crate::io::sidecar::path_for(out);
    std::fs::rename(&tmp_json, &out_json).map_err(|e| Error::io(&out_json, e))?;
    std::fs::rename(&tmp, out).map_err(|e| Error::io(out, e))
}
