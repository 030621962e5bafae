//! `geowind plan`: energy-optimal trajectory for one mission (DESIGN.md §7), and the hidden
//! `plan-worker` that runs some of its warm starts in another process.
//!
//! Why processes: Ipopt 3.11's MUMPS is not thread-safe (docs/ipopt.md), so the R warm starts
//! are split over `--threads` processes. Every process rebuilds the same setup from the same
//! inputs (city, SDF, planning wind), runs warm starts `r ≡ w (mod workers)`, and the parent
//! merges them by index. Candidate r depends only on (inputs, seed, r) and JSON carries every
//! f64 exactly (serde_json's float_roundtrip), so the plan is the same for any worker count.

use crate::city;
use crate::energy::{J_PER_M_TO_WH_PER_KM, Vehicle};
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::planner::{self, Candidate, PlannerConfig, Polygon, Trajectory, Workspace};
use crate::wind::Wind;
use crate::windfield::{GridScalar, GridWind, Interpolation, ProfileWind, WindField, ZeroWind};
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

#[derive(Args, Debug)]
#[command(
    long_about = "Plan a minimum-energy multirotor trajectory from --start to --goal through a city.\n\n\
R RRT warm starts (--inits) in the flight band are each refined by a trapezoidal-collocation NLP \
(Ipopt) that minimizes the rotor energy under the planning wind; the lowest-energy candidate that \
Ipopt solved and that passes a dense post-check (clearance, limits) is returned. Warm starts run \
in --threads worker processes; the result does not depend on their number.\n\n\
Planning winds: agnostic (no wind), profile (the power-law inflow profile of --wind along its \
direction), or a gridded field FILE.npy (nz, ny, nx, 3) on the city grid (e.g. CFD). --cfd \
re-evaluates the chosen trajectory's energy under a reference field (same nodes and time step).\n\n\
Output: a summary on stdout (or JSON with --json); --out writes plan.json (docs/plan-format.md). \
Exit status 1 when no feasible trajectory is found."
)]
pub struct PlanArgs {
    /// City height map (.npy, (ny, nx), metres) or 3D occupancy (.npy, (nz, ny, nx)).
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Background wind SPEED,DIR: m/s at 10 m, direction it comes from (degrees from north).
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Start position x,y,z in metres (city frame: x east, y north, z up).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub start: String,
    /// Goal position x,y,z in metres.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub goal: String,
    /// Wind the planner optimizes against: agnostic, profile, or a field FILE.npy.
    #[arg(
        long,
        value_name = "agnostic|profile|FILE.npy",
        default_value = "profile"
    )]
    pub planning_wind: String,
    /// Reference wind field (.npy, (nz, ny, nx, 3)) to re-evaluate the chosen trajectory under.
    #[arg(long, value_name = "FILE.npy")]
    pub cfd: Option<PathBuf>,
    /// Number of RRT warm starts R (default: rrt.inits of the planner file, 10).
    #[arg(long, value_name = "R")]
    pub inits: Option<usize>,
    /// Seed of the RRT warm starts; warm start r uses stream r of it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Restrict the planner to the corridor of total width R·d_sg around the start–goal line.
    #[arg(long, value_name = "R", allow_hyphen_values = true)]
    pub corridor: Option<f64>,
    /// Write the plan as JSON to this file.
    #[arg(long, value_name = "plan.json")]
    pub out: Option<PathBuf>,
    /// Print the plan as JSON on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Print the time of each stage and each warm start on stderr.
    #[arg(long)]
    pub timings: bool,
    /// Planner parameters (TOML) laid over configs/planner.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Vehicle parameters (TOML) laid over configs/vehicle.toml.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Horizontal cell size in metres, overriding the city's sidecar.
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
}

/// The wind the planner optimizes against. A later issue adds the trained height profile and
/// the neural operator's prediction ("ours") as further variants here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "file")]
pub enum PlanningWind {
    Agnostic,
    Profile,
    Field(PathBuf),
}

impl PlanningWind {
    pub fn parse(text: &str) -> Result<Self> {
        match text {
            "agnostic" | "zero" => Ok(PlanningWind::Agnostic),
            "profile" => Ok(PlanningWind::Profile),
            f if f.ends_with(".npy") => Ok(PlanningWind::Field(PathBuf::from(f))),
            other => Err(Error::bad_arg(
                "--planning-wind",
                format!("'{other}' is neither agnostic, profile nor a .npy field"),
                "give --planning-wind agnostic, --planning-wind profile or --planning-wind FIELD.npy",
            )),
        }
    }

    /// The method name in plan.json.
    pub fn method(&self) -> &'static str {
        match self {
            PlanningWind::Agnostic => "agnostic",
            PlanningWind::Profile => "profile",
            PlanningWind::Field(_) => "field",
        }
    }
}

/// Everything a process needs to rebuild the mission; sent to workers as JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Spec {
    city: PathBuf,
    cell: Option<f64>,
    wind: Wind,
    start: [f64; 3],
    goal: [f64; 3],
    planning: PlanningWind,
    config: Option<PathBuf>,
    vehicle: Option<PathBuf>,
    corridor: Option<f64>,
    seed: u64,
}

#[derive(Serialize, Deserialize)]
struct Job {
    spec: Spec,
    indices: Vec<usize>,
}

#[derive(Serialize, Deserialize)]
struct Reply {
    candidates: Vec<Candidate>,
    setup: SetupTimes,
}

#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
struct SetupTimes {
    load_city_s: f64,
    geometry_s: f64,
    planning_wind_s: f64,
}

/// The mission as built from a [`Spec`]: config, vehicle, SDF, planning wind, workspace.
struct Setup {
    cfg: PlannerConfig,
    vehicle: Vehicle,
    grid: Grid3,
    sdf: Option<GridScalar>,
    wind: Box<dyn WindField>,
    x_range: [f64; 2],
    y_range: [f64; 2],
    corridor: Option<Polygon>,
    notes: Vec<String>,
    times: SetupTimes,
}

impl Setup {
    fn prepare(spec: &Spec) -> Result<Setup> {
        let cfg = match &spec.config {
            Some(p) => PlannerConfig::load(p)?,
            None => PlannerConfig::default(),
        };
        let vehicle = match &spec.vehicle {
            Some(p) => Vehicle::load(p)?,
            None => Vehicle::default(),
        };
        let fp = crate::features::FeatureParams::default();
        let t = Instant::now();
        let (c, notes) = city::load(&spec.city, spec.cell, fp.dz_m)?;
        let load_city_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        // The city grid is the feature grid (dz 1.5 m to 150 m), the grid wind fields of the
        // pipeline live on; the flight band must lie inside it.
        let vox = city::to_voxels(&c, fp.dz_m, fp.top_m)?;
        let grid = vox.grid;
        let top = grid.origin[2] + grid.extent()[2];
        if cfg.z_max > top {
            return Err(Error::bad_arg(
                "--config",
                format!(
                    "the flight band reaches z_max = {} m but the city grid ends at {top} m",
                    cfg.z_max
                ),
                "lower z_max in the planner file",
            ));
        }
        let sdf = if vox.solid.iter().any(|&s| s != 0) {
            let d = crate::features::sdf::signed_distance(&vox);
            Some(GridScalar::new(grid, d, Interpolation::CatmullRom)?)
        } else {
            // No buildings: no clearance constraints at all (the SDF would be +∞).
            None
        };
        let geometry_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut notes = notes;
        let wind: Box<dyn WindField> = match &spec.planning {
            PlanningWind::Agnostic => Box::new(ZeroWind),
            PlanningWind::Profile => Box::new(ProfileWind::power_law(spec.wind)),
            PlanningWind::Field(p) => Box::new(load_field(p, &grid, &spec.wind, &mut notes)?),
        };
        let planning_wind_s = t.elapsed().as_secs_f64();
        let e = grid.extent();
        let x_range = [grid.origin[0], grid.origin[0] + e[0]];
        let y_range = [grid.origin[1], grid.origin[1] + e[1]];
        let corridor = match spec.corridor {
            None => None,
            Some(r) => Some(Polygon::corridor(spec.start, spec.goal, r).ok_or_else(|| {
                Error::bad_arg(
                    "--corridor",
                    "start and goal coincide horizontally, so there is no corridor",
                    "leave --corridor out for a vertical mission",
                )
            })?),
        };
        Ok(Setup {
            cfg,
            vehicle,
            grid,
            sdf,
            wind,
            x_range,
            y_range,
            corridor,
            notes,
            times: SetupTimes {
                load_city_s,
                geometry_s,
                planning_wind_s,
            },
        })
    }

    fn workspace(&self) -> Workspace<'_> {
        Workspace {
            x_range: self.x_range,
            y_range: self.y_range,
            sdf: self.sdf.as_ref(),
            corridor: self.corridor.as_ref(),
        }
    }

    fn run(&self, spec: &Spec, indices: &[usize]) -> Vec<Candidate> {
        let ws = self.workspace();
        indices
            .iter()
            .map(|&r| {
                planner::run_candidate(
                    &self.cfg,
                    &self.vehicle,
                    self.wind.as_ref(),
                    &ws,
                    spec.start,
                    spec.goal,
                    spec.seed,
                    r,
                )
            })
            .collect()
    }
}

/// A gridded wind field on the city grid, with a note when its sidecar says it was made for
/// another background wind than --wind.
fn load_field(path: &Path, grid: &Grid3, wind: &Wind, notes: &mut Vec<String>) -> Result<GridWind> {
    let f = GridWind::from_npy(path, grid, Interpolation::CatmullRom)?;
    if let Some(sc) = crate::io::sidecar::Sidecar::read_for(path)?
        && let Some(w) = sc.wind
        && ((w.speed - wind.speed).abs() > 1e-9 || (w.dir_deg - wind.dir_deg).abs() > 1e-9)
    {
        notes.push(format!(
            "{} was computed for --wind {},{} but the mission says {},{}; it is used as is",
            path.display(),
            w.speed,
            w.dir_deg,
            wind.speed,
            wind.dir_deg
        ));
    }
    Ok(f)
}

pub(crate) fn parse_point(flag: &str, text: &str) -> Result<[f64; 3]> {
    let fix = format!("give {flag} X,Y,Z in metres, e.g. {flag} 100,600,75");
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(Error::bad_arg(
            flag,
            format!("'{text}' is not three comma-separated numbers"),
            fix,
        ));
    }
    let mut p = [0.0; 3];
    for (c, s) in parts.iter().enumerate() {
        p[c] = s
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                Error::bad_arg(flag, format!("'{s}' is not a finite number"), fix.clone())
            })?;
    }
    Ok(p)
}

fn spawn_worker(job: &Job) -> Result<Child> {
    let exe = std::env::current_exe()
        .map_err(|e| Error::Numerical(format!("cannot find the geowind executable: {e}")))?;
    let mut child = Command::new(&exe)
        .args(["--threads", "1", "plan-worker"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::io(&exe, e))?;
    let text = serde_json::to_vec(job).expect("jobs serialize");
    child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(&text)
        .map_err(|e| Error::io(&exe, e))?;
    Ok(child)
}

fn collect_worker(child: Child) -> Result<Reply> {
    let out = child
        .wait_with_output()
        .map_err(|e| Error::Numerical(format!("plan worker: {e}")))?;
    if !out.status.success() {
        return Err(Error::Numerical(format!(
            "a plan worker process failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    serde_json::from_slice(&out.stdout)
        .map_err(|e| Error::Numerical(format!("a plan worker sent an unreadable reply: {e}")))
}

/// `geowind plan-worker`: read a [`Job`] on stdin, print a [`Reply`] on stdout.
pub fn worker() -> Result<()> {
    let mut text = Vec::new();
    std::io::stdin()
        .read_to_end(&mut text)
        .map_err(|e| Error::io(Path::new("<stdin>"), e))?;
    let job: Job = serde_json::from_slice(&text)
        .map_err(|e| Error::Numerical(format!("plan-worker: bad job on stdin: {e}")))?;
    let setup = Setup::prepare(&job.spec)?;
    let reply = Reply {
        candidates: setup.run(&job.spec, &job.indices),
        setup: setup.times,
    };
    let out = serde_json::to_vec(&reply).expect("replies serialize");
    std::io::stdout()
        .write_all(&out)
        .map_err(|e| Error::io(Path::new("<stdout>"), e))
}

pub fn run(a: PlanArgs, threads: Option<usize>) -> Result<()> {
    let t_total = Instant::now();
    let wind = Wind::parse("--wind", &a.wind)?;
    let start = parse_point("--start", &a.start)?;
    let goal = parse_point("--goal", &a.goal)?;
    let planning = PlanningWind::parse(&a.planning_wind)?;
    if let Some(r) = a.corridor
        && !(r.is_finite() && r > 0.0)
    {
        return Err(Error::bad_arg(
            "--corridor",
            format!("{r} is not a positive width ratio"),
            "give the corridor width as a fraction of the start–goal distance, e.g. --corridor 0.2",
        ));
    }
    if a.inits == Some(0) {
        return Err(Error::bad_arg(
            "--inits",
            "0 warm starts cannot find a path",
            "give --inits 1 or more (default 10)",
        ));
    }
    let spec = Spec {
        city: a.city.clone(),
        cell: a.cell,
        wind,
        start,
        goal,
        planning: planning.clone(),
        config: a.config.clone(),
        vehicle: a.vehicle.clone(),
        corridor: a.corridor,
        seed: a.seed,
    };
    // The number of warm starts comes from the config unless given; read it cheaply first.
    let inits = match a.inits {
        Some(r) => r,
        None => match &a.config {
            Some(p) => PlannerConfig::load(p)?.rrt.inits,
            None => PlannerConfig::default().rrt.inits,
        },
    };
    let workers = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, inits.max(1));
    let shares: Vec<Vec<usize>> = (0..workers)
        .map(|w| (0..inits).filter(|r| r % workers == w).collect())
        .collect();
    // Start the workers first: their setup overlaps with ours.
    let mut children = Vec::new();
    for share in &shares[1..] {
        match spawn_worker(&Job {
            spec: spec.clone(),
            indices: share.clone(),
        }) {
            Ok(c) => children.push(c),
            Err(e) => {
                kill_all(children);
                return Err(e);
            }
        }
    }
    let setup = match Setup::prepare(&spec).and_then(|s| {
        let ws = s.workspace();
        planner::check_endpoint("--start", start, &s.cfg, &ws)?;
        planner::check_endpoint("--goal", goal, &s.cfg, &ws)?;
        if dist(start, goal) <= 0.0 {
            return Err(Error::bad_arg(
                "--goal",
                "start and goal coincide",
                "give a goal away from the start",
            ));
        }
        Ok(s)
    }) {
        Ok(s) => s,
        Err(e) => {
            kill_all(children);
            return Err(e);
        }
    };
    for n in &setup.notes {
        eprintln!("note: {n}");
    }
    let t_cands = Instant::now();
    let mut candidates = setup.run(&spec, &shares[0]);
    let mut worker_setups = Vec::new();
    for child in children {
        let reply = collect_worker(child)?;
        worker_setups.push(reply.setup);
        candidates.extend(reply.candidates);
    }
    candidates.sort_by_key(|c| c.index);
    let candidates_wall_s = t_cands.elapsed().as_secs_f64();

    let t_eval = Instant::now();
    let chosen = planner::best_candidate(&candidates).or_else(|| {
        // Nothing feasible: still describe the best solved trajectory, marked infeasible.
        candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| c.trajectory.is_some())
            .min_by(|x, y| {
                let e = |c: &Candidate| c.trajectory.as_ref().map_or(f64::INFINITY, |t| t.energy);
                e(x.1).total_cmp(&e(y.1))
            })
            .map(|(k, _)| k)
    });
    let Some(k) = chosen else {
        return Err(no_candidate_error(&candidates));
    };
    let cand = &candidates[k];
    let traj = cand
        .trajectory
        .as_ref()
        .expect("chosen candidates have one");
    let cfd = match &a.cfd {
        Some(p) => {
            let f = GridWind::from_npy(p, &setup.grid, Interpolation::CatmullRom)?;
            Some((p.clone(), traj.energy_under(&setup.vehicle, &f)))
        }
        None => None,
    };
    let eval_s = t_eval.elapsed().as_secs_f64();
    let times = Times {
        setup: setup.times,
        worker_setups,
        candidates_wall_s,
        rrt_s: candidates.iter().map(|c| c.rrt_s).sum(),
        nlp_s: candidates.iter().map(|c| c.nlp_s).sum(),
        check_s: candidates.iter().map(|c| c.check_s).sum(),
        eval_s,
        total_s: t_total.elapsed().as_secs_f64(),
        workers,
    };
    let doc = plan_json(&spec, &setup, &candidates, k, cfd.as_ref(), &times);
    let feasible = cand.feasible();
    if let Some(out) = &a.out {
        let text = serde_json::to_string_pretty(&doc).expect("plans serialize");
        std::fs::write(out, text + "\n").map_err(|e| Error::io(out, e))?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&doc).expect("plans serialize")
        );
    } else {
        print_summary(&doc, &times);
    }
    if a.timings {
        eprint!("{}", times.detail(&candidates));
    }
    if !feasible {
        return Err(Error::Numerical(format!(
            "no feasible trajectory: the best solved candidate (warm start {}) fails the post-check: {}",
            cand.index,
            cand.check
                .as_ref()
                .map(|c| c.violations.join("; "))
                .unwrap_or_default()
        )));
    }
    Ok(())
}

fn kill_all(children: Vec<Child>) {
    for mut c in children {
        let _ = c.kill();
        let _ = c.wait();
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Why no candidate produced a trajectory: the RRT's message when every RRT failed, else the
/// solver outcomes.
fn no_candidate_error(cands: &[Candidate]) -> Error {
    let rrt_failed: Vec<&Candidate> = cands.iter().filter(|c| c.rrt.is_none()).collect();
    if rrt_failed.len() == cands.len() {
        let why = cands[0].error.clone().unwrap_or_default();
        return Error::Numerical(format!(
            "all {} warm starts failed: {why}\n  fix: raise rrt.max_iterations, lower \"clearance\", \
             widen --corridor, or move start and goal",
            cands.len()
        ));
    }
    let mut lines: Vec<String> = cands
        .iter()
        .map(|c| {
            format!(
                "warm start {}: {}",
                c.index,
                c.error.as_deref().unwrap_or("no trajectory")
            )
        })
        .collect();
    lines.dedup();
    Error::Numerical(format!(
        "no warm start produced a solved trajectory:\n  {}",
        lines.join("\n  ")
    ))
}

struct Times {
    setup: SetupTimes,
    worker_setups: Vec<SetupTimes>,
    candidates_wall_s: f64,
    rrt_s: f64,
    nlp_s: f64,
    check_s: f64,
    eval_s: f64,
    total_s: f64,
    workers: usize,
}

impl Times {
    fn json(&self) -> serde_json::Value {
        json!({
            "workers": self.workers,
            "load_city_s": self.setup.load_city_s,
            "geometry_s": self.setup.geometry_s,
            "planning_wind_s": self.setup.planning_wind_s,
            "candidates_wall_s": self.candidates_wall_s,
            "rrt_s": self.rrt_s,
            "nlp_s": self.nlp_s,
            "check_s": self.check_s,
            "evaluate_s": self.eval_s,
            "total_s": self.total_s,
        })
    }

    fn detail(&self, cands: &[Candidate]) -> String {
        let mut s = format!(
            "timings ({} worker process{}):\n",
            self.workers,
            if self.workers == 1 { "" } else { "es" }
        );
        for (w, t) in std::iter::once(&self.setup)
            .chain(&self.worker_setups)
            .enumerate()
        {
            s += &format!(
                "  setup of process {w}: load city {:.3} s, voxels + SDF {:.3} s, planning wind {:.3} s\n",
                t.load_city_s, t.geometry_s, t.planning_wind_s
            );
        }
        for c in cands {
            let (it, st, cb) = c
                .trajectory
                .as_ref()
                .map_or((0, "-".to_string(), 0.0), |t| {
                    (
                        t.iterations,
                        format!("{:?}", t.status),
                        t.callback_times.total(),
                    )
                });
            s += &format!(
                "  warm start {:2}: RRT {:.4} s ({} it.), NLP {:.4} s ({it} it., {:.2} ms/it., callbacks {cb:.4} s, {st}), check {:.4} s\n",
                c.index,
                c.rrt_s,
                c.rrt.map_or(0, |r| r.iterations),
                c.nlp_s,
                if it > 0 {
                    1e3 * c.nlp_s / it as f64
                } else {
                    0.0
                },
                c.check_s
            );
        }
        s += &format!(
            "  warm starts wall {:.3} s (RRT {:.3} s + NLP {:.3} s + check {:.3} s summed over processes)\n  evaluate {:.3} s, total {:.3} s\n",
            self.candidates_wall_s, self.rrt_s, self.nlp_s, self.check_s, self.eval_s, self.total_s
        );
        s
    }
}

fn plan_json(
    spec: &Spec,
    setup: &Setup,
    cands: &[Candidate],
    k: usize,
    cfd: Option<&(PathBuf, f64)>,
    times: &Times,
) -> serde_json::Value {
    let c = &cands[k];
    let t: &Trajectory = c.trajectory.as_ref().expect("chosen candidates have one");
    let check = c.check.as_ref();
    let d = dist(spec.start, spec.goal);
    let wh_per_km = |e_j: f64| e_j / d * J_PER_M_TO_WH_PER_KM;
    let n = t.positions.len();
    let nodes: Vec<serde_json::Value> = (0..n)
        .map(|i| {
            let w = setup.wind.value(t.positions[i]);
            let s = setup.vehicle.node(t.velocities[i], t.accelerations[i], w);
            let va = s.air_velocity;
            json!({
                "t": t.dt * i as f64,
                "pos": t.positions[i],
                "vel": t.velocities[i],
                "acc": t.accelerations[i],
                "airspeed": (va[0] * va[0] + va[1] * va[1] + va[2] * va[2]).sqrt(),
                "power_w": s.power,
            })
        })
        .collect();
    let length = t.path_length();
    let mean_z = t.positions.iter().map(|p| p[2]).sum::<f64>() / n as f64;
    let mut doc = json!({
        "format": "geowind-plan/1",
        "method": spec.planning.method(),
        "planning_wind": spec.planning,
        "city": spec.city,
        "wind": spec.wind,
        "start": spec.start,
        "goal": spec.goal,
        "straight_distance_m": d,
        "feasible": c.feasible(),
        "solver_status": format!("{:?}", t.status),
        "iterations": t.iterations,
        "energy_wh": t.energy / 3600.0,
        "wh_per_km": wh_per_km(t.energy),
        "duration_s": t.duration(),
        "dt_s": t.dt,
        "length_m": length,
        "mean_speed_ms": length / t.duration(),
        "mean_altitude_m": mean_z,
        "min_clearance_m": check.and_then(|c| c.min_clearance_m),
        "check": check,
        "seed": spec.seed,
        "inits": cands.len(),
        "chosen_warm_start": c.index,
        "corridor": setup.corridor,
        "candidates": cands.iter().map(|c| json!({
            "index": c.index,
            "feasible": c.feasible(),
            "solver_status": c.trajectory.as_ref().map(|t| format!("{:?}", t.status)),
            "iterations": c.trajectory.as_ref().map(|t| t.iterations),
            "energy_wh": c.trajectory.as_ref().map(|t| t.energy / 3600.0),
            "rrt": c.rrt,
            "error": c.error,
        })).collect::<Vec<_>>(),
        "timings": times.json(),
        "nodes": nodes,
    });
    if let Some((path, e)) = cfd {
        doc["cfd"] = json!(path);
        doc["cfd_energy_wh"] = json!(e / 3600.0);
        doc["cfd_wh_per_km"] = json!(wh_per_km(*e));
    }
    doc
}

fn print_summary(doc: &serde_json::Value, times: &Times) {
    let f = |k: &str| doc[k].as_f64().unwrap_or(f64::NAN);
    let feasible = doc["feasible"].as_bool().unwrap_or(false);
    let ok = doc["candidates"]
        .as_array()
        .map_or(0, |c| c.iter().filter(|c| c["feasible"] == true).count());
    println!(
        "plan ({}): {} — warm start {} of {}, {}, {} iterations; {ok} of {} warm starts feasible",
        doc["method"].as_str().unwrap_or("?"),
        if feasible { "feasible" } else { "NOT FEASIBLE" },
        doc["chosen_warm_start"],
        doc["inits"],
        doc["solver_status"].as_str().unwrap_or("?"),
        doc["iterations"],
        doc["inits"],
    );
    println!(
        "  energy          {:10.3} Wh   ({:.3} Wh/km over the straight {:.1} m)",
        f("energy_wh"),
        f("wh_per_km"),
        f("straight_distance_m")
    );
    if doc.get("cfd_energy_wh").is_some() {
        println!(
            "  under --cfd     {:10.3} Wh   ({:.3} Wh/km)",
            f("cfd_energy_wh"),
            f("cfd_wh_per_km")
        );
    }
    println!("  duration        {:10.2} s", f("duration_s"));
    println!("  length          {:10.2} m", f("length_m"));
    println!("  mean speed      {:10.3} m/s", f("mean_speed_ms"));
    println!("  mean altitude   {:10.2} m", f("mean_altitude_m"));
    match doc["min_clearance_m"].as_f64() {
        Some(c) => println!("  min clearance   {c:10.2} m"),
        None => println!("  min clearance        (no buildings)"),
    }
    println!(
        "  time            setup {:.3} s (city {:.3}, SDF {:.3}, wind {:.3}), warm starts {:.3} s on {} process(es) (RRT {:.3} s, NLP {:.3} s, check {:.3} s in total), total {:.3} s",
        times.setup.load_city_s + times.setup.geometry_s + times.setup.planning_wind_s,
        times.setup.load_city_s,
        times.setup.geometry_s,
        times.setup.planning_wind_s,
        times.candidates_wall_s,
        times.workers,
        times.rrt_s,
        times.nlp_s,
        times.check_s,
        times.total_s
    );
}
