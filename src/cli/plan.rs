//! `geowind plan`: energy-optimal trajectory for one mission (DESIGN.md §7), and the hidden
//! `plan-worker` that runs some of its warm starts in another process.
//!
//! With the default linear solver (geowind's LDLᵀ, which keeps no global state) the R warm starts
//! run on `--threads` threads of this process. With `linear_solver = "mumps"` they are split over
//! `--threads` processes instead, because Ipopt 3.11's MUMPS is not thread-safe (docs/ipopt.md):
//! every process rebuilds the same setup from the same inputs (city, SDF, planning wind), runs
//! warm starts `r ≡ w (mod workers)`, and the parent merges them by index. Either way candidate r
//! depends only on (inputs, seed, r), and JSON carries every f64 exactly (serde_json's
//! float_roundtrip), so the plan is the same for any worker count.

use crate::city;
use crate::energy::{J_PER_M_TO_WH_PER_KM, Vehicle};
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::planner::{self, Candidate, PlannerConfig, Polygon, Trajectory, Workspace};
use crate::wind::Wind;
use crate::windfield::{GridScalar, GridWind, Interpolation, WindField, ZeroWind, check_same_grid};
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Instant;

#[derive(Args, Debug)]
#[command(
    long_about = "Plan a minimum-energy multirotor trajectory from --start to --goal through a city.\n\n\
R warm starts (--inits) are each refined by a trapezoidal-collocation NLP (Ipopt): warm start 0 \
is the RRT path through the flight band, the others fly its track at cruise levels spread over \
the band, each kept within ±15 m of its level (configs/planner.toml [rrt] spread_altitudes, \
cruise_tube_m; docs/planner.md). The NLP minimizes the \
rotor energy under the planning wind; the lowest-energy candidate that \
Ipopt solved and that passes a dense post-check (clearance, limits) is returned; a candidate \
that cuts a roof edge between clearance samples is first re-solved with denser samples \
(clearance_refinements, docs/planner.md). Warm starts run \
on --threads threads (worker processes with linear_solver = \"mumps\"); the result does not \
depend on their number.\n\n\
Planning winds: ours (the default: the neural operator's prediction for the mission corridor, \
`geowind predict`, with RRT and the optimizer restricted to that corridor; --full predicts the \
whole domain and leaves the planner unrestricted), profile (the model folder's profile.json \
table when it has one, else the power-law inflow profile of --wind, along its direction), \
agnostic (no wind), or a gridded field FILE.npy (nz, ny, nx, 3) on the city grid (e.g. CFD). \
--cfd re-evaluates the chosen trajectory's energy under a reference field (same nodes and time \
step). --compare plans the mission with ours, profile, agnostic (and the --cfd field) on the \
same warm starts and corridor and prints one table: each trajectory's energy in its own \
planning wind, flown through ours' predicted wind (the common yardstick) and, with --cfd, \
through the CFD.\n\n\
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
    /// Wind the planner optimizes against: ours (predicted), profile, agnostic, or FILE.npy.
    #[arg(
        long,
        value_name = "ours|profile|agnostic|FILE.npy",
        default_value = "ours"
    )]
    pub planning_wind: String,
    /// Model folder for --planning-wind ours (and its profile.json for profile).
    #[arg(long, value_name = "DIR", default_value_os_t = crate::predict::default_model_dir())]
    pub model: PathBuf,
    /// With ours: predict the whole domain and do not restrict the planner to a corridor.
    #[arg(long)]
    pub full: bool,
    /// Plan with ours, profile, agnostic (and --cfd) on the same warm starts; one table; with
    /// --out plan.json each plan goes to plan.METHOD.json.
    #[arg(long)]
    pub compare: bool,
    /// Reference wind field (.npy, (nz, ny, nx, 3)) to re-evaluate the chosen trajectory under.
    #[arg(long, value_name = "FILE.npy")]
    pub cfd: Option<PathBuf>,
    /// Number of RRT warm starts R (default: rrt.inits of the planner file, 10).
    #[arg(long, value_name = "R")]
    pub inits: Option<usize>,
    /// Seed of the RRT warm starts; warm start r uses stream r of it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Restrict the planner to the corridor of total width R·d_sg around the start–goal line
    /// (default 0.2 with --planning-wind ours or --compare, none otherwise).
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
    /// Also draw the plan's top view (`geowind render top`, docs/render.md) to this PNG.
    #[arg(long, value_name = "out.png")]
    pub png: Option<PathBuf>,
    /// Keep the predicted wind ("ours") in this .npy with its sidecar, as `geowind predict
    /// --out` writes it (otherwise it lives in a temporary folder removed at the end).
    #[arg(long, value_name = "wind.npy")]
    pub save_wind: Option<PathBuf>,
}

/// The wind the planner optimizes against: the neural operator's prediction (the default),
/// the height profile (the model's profile.json, else the power law), zero, or a field file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "file")]
pub enum PlanningWind {
    Agnostic,
    Profile,
    Field(PathBuf),
    /// The neural operator's prediction (`geowind predict`), written by the parent process to
    /// the file here (so that worker processes, with MUMPS, load it instead of predicting again).
    Ours(Option<PathBuf>),
}

impl PlanningWind {
    pub fn parse(text: &str) -> Result<Self> {
        match text {
            "agnostic" | "zero" => Ok(PlanningWind::Agnostic),
            "ours" => Ok(PlanningWind::Ours(None)),
            "profile" => Ok(PlanningWind::Profile),
            f if f.ends_with(".npy") => Ok(PlanningWind::Field(PathBuf::from(f))),
            other => Err(Error::bad_arg(
                "--planning-wind",
                format!("'{other}' is neither ours, profile, agnostic nor a .npy field"),
                "give --planning-wind ours, profile, agnostic or FIELD.npy",
            )),
        }
    }

    /// The method name in plan.json.
    pub fn method(&self) -> &'static str {
        match self {
            PlanningWind::Agnostic => "agnostic",
            PlanningWind::Profile => "profile",
            PlanningWind::Field(_) => "field",
            PlanningWind::Ours(_) => "ours",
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
    /// Model folder (ours, and profile.json for profile).
    model: PathBuf,
    /// Warm starts R of the mission (each one's cruise level depends on it).
    inits: usize,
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

/// The prediction ours plans in: its wall time (load to queryable field), stage timings,
/// patches run and the top layers it continued.
struct PredictionRun {
    seconds: f64,
    timings: crate::predict::Timings,
    patches: usize,
    top_continued: Option<crate::predict::TopContinuation>,
}

/// The mission as built from a [`Spec`]: config, vehicle, SDF, planning wind, workspace.
struct Setup {
    cfg: PlannerConfig,
    vehicle: Vehicle,
    grid: Grid3,
    sdf: Option<Arc<GridScalar>>,
    wind: Box<dyn WindField>,
    x_range: [f64; 2],
    y_range: [f64; 2],
    corridor: Option<Polygon>,
    /// Which height profile `profile` used: the model's profile.json table or the power law.
    profile: Option<serde_json::Value>,
    notes: Vec<String>,
    times: SetupTimes,
}

/// What the methods of one `plan` run share in this process: the city's grid and SDF (the same
/// city, cell and planner config for every method) and the predicted field, kept in memory
/// rather than rebuilt or read back from its file for each method. Worker processes (MUMPS)
/// build their own from the spec.
#[derive(Default)]
struct Shared {
    geometry: Option<(Grid3, Option<Arc<GridScalar>>, Vec<String>)>,
    ours: Option<Arc<GridWind>>,
}

impl Setup {
    fn prepare(spec: &Spec, shared: &mut Shared) -> Result<Setup> {
        let (cfg, vehicle) =
            planner::mission::settings(spec.config.as_deref(), spec.vehicle.as_deref())?;
        let fp = crate::features::FeatureParams::default();
        let t = Instant::now();
        let t_geometry;
        let (grid, sdf, notes) = match &shared.geometry {
            Some(g) => {
                t_geometry = Instant::now();
                g.clone()
            }
            None => {
                let (c, notes) = city::load(&spec.city, spec.cell, fp.dz_m)?;
                t_geometry = Instant::now();
                let (grid, sdf) = planner::mission::geometry(&c, &cfg)?;
                let g = (grid, sdf.map(Arc::new), notes);
                shared.geometry = Some(g.clone());
                g
            }
        };
        let load_city_s = t_geometry.duration_since(t).as_secs_f64();
        let geometry_s = t_geometry.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut notes = notes;
        let mut profile = None;
        let wind: Box<dyn WindField> = match &spec.planning {
            PlanningWind::Agnostic => Box::new(ZeroWind),
            PlanningWind::Profile => {
                let (w, source) = crate::windfield::profile_from_model(&spec.model, spec.wind)?;
                profile = Some(source);
                Box::new(w)
            }
            PlanningWind::Field(p) => Box::new(load_field(p, &grid, &spec.wind, &mut notes)?),
            PlanningWind::Ours(file) => match (&shared.ours, file) {
                (Some(f), _) => {
                    check_same_grid(f.grid(), &grid, "the predicted wind")?;
                    Box::new(f.clone())
                }
                (None, Some(p)) => Box::new(load_field(p, &grid, &spec.wind, &mut notes)?),
                (None, None) => {
                    return Err(Error::Numerical(
                        "internal: the predicted field was neither kept nor written before planning"
                            .into(),
                    ));
                }
            },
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
            profile,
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
            sdf: self.sdf.as_deref(),
            corridor: self.corridor.as_ref(),
        }
    }

    /// The warm starts `indices` on `threads` threads of this process (only with a linear
    /// solver that is safe in several threads at once; results in index order, the same as
    /// serial).
    fn run_threads(
        &self,
        spec: &Spec,
        indices: &[usize],
        threads: usize,
    ) -> Result<Vec<Candidate>> {
        use rayon::prelude::*;
        let ws = self.workspace();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| {
                Error::Numerical(format!("could not start {threads} planner threads: {e}"))
            })?;
        Ok(pool.install(|| {
            indices
                .par_iter()
                .map(|&r| self.candidate(&ws, spec, r))
                .collect()
        }))
    }

    fn run(&self, spec: &Spec, indices: &[usize]) -> Vec<Candidate> {
        let ws = self.workspace();
        indices
            .iter()
            .map(|&r| self.candidate(&ws, spec, r))
            .collect()
    }

    /// Warm start r of the mission (RRT, NLP, post-check).
    fn candidate(&self, ws: &Workspace<'_>, spec: &Spec, r: usize) -> Candidate {
        planner::run_candidate(
            &self.cfg,
            &self.vehicle,
            self.wind.as_ref(),
            ws,
            spec.start,
            spec.goal,
            spec.seed,
            r,
            spec.inits,
        )
    }
}

/// A gridded wind field on the city grid, with a note when its sidecar says it was made for
/// another background wind than --wind.
fn load_field(path: &Path, grid: &Grid3, wind: &Wind, notes: &mut Vec<String>) -> Result<GridWind> {
    let f = GridWind::from_npy(path, grid, Interpolation::CatmullRom)?;
    if let Some(note) = other_wind_note(path, wind)? {
        notes.push(note);
    }
    Ok(f)
}

/// A note when the sidecar of the field `path` records another background wind than --wind.
fn other_wind_note(path: &Path, wind: &Wind) -> Result<Option<String>> {
    Ok(
        crate::io::sidecar::recorded_wind_differs(path, wind)?.map(|w| {
            format!(
                "{} was computed for --wind {},{} but the mission says {},{}; it is used as is",
                path.display(),
                w.speed,
                w.dir_deg,
                wind.speed,
                wind.dir_deg
            )
        }),
    )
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
    let setup = Setup::prepare(&job.spec, &mut Shared::default())?;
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
    // Output folders are made as needed (the README's quick start writes into out/).
    for p in [a.out.as_ref(), a.png.as_ref(), a.save_wind.as_ref()]
        .into_iter()
        .flatten()
    {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
    }
    if let Some(png) = &a.png {
        crate::render::check_png_out("--png", png)?;
    }
    if let Some(w) = &a.save_wind {
        if w.extension().and_then(|e| e.to_str()) != Some("npy") {
            return Err(Error::bad_arg(
                "--save-wind",
                format!("{} does not end in .npy", w.display()),
                "give a .npy path, e.g. --save-wind out/A_wind.npy (its sidecar .json goes beside it)",
            ));
        }
        if !(a.compare || planning == PlanningWind::Ours(None)) {
            return Err(Error::bad_arg(
                "--save-wind",
                format!(
                    "the plan uses --planning-wind {}, so nothing is predicted",
                    a.planning_wind
                ),
                "plan with the predicted wind (the default) or --compare, or leave --save-wind out",
            ));
        }
    }
    if let Some(r) = a.corridor {
        crate::predict::corridor::check_ratio(r)?;
    }
    if a.inits == Some(0) {
        return Err(Error::bad_arg(
            "--inits",
            "0 warm starts cannot find a path",
            "give --inits 1 or more (default 10)",
        ));
    }
    // Corridor: ours plans in the corridor it predicted (default r = 0.2, DESIGN.md §5); a
    // comparison uses that corridor for every method, so all share the same warm starts.
    let uses_ours = a.compare || matches!(planning, PlanningWind::Ours(_));
    let corridor = if a.full {
        a.corridor
    } else if uses_ours {
        Some(a.corridor.unwrap_or(0.2))
    } else {
        a.corridor
    };
    // The number of warm starts comes from the config unless given; read it cheaply first.
    let cfg = match &a.config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    let inits = a.inits.unwrap_or(cfg.rrt.inits);
    let base = Spec {
        city: a.city.clone(),
        cell: a.cell,
        wind,
        start,
        goal,
        planning: planning.clone(),
        config: a.config.clone(),
        vehicle: a.vehicle.clone(),
        corridor,
        seed: a.seed,
        model: a.model.clone(),
        inits,
    };
    let workers = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, inits.max(1));
    // geowind's LDLᵀ keeps no global state, so its solves may share the process (no worker
    // setup to repeat); MUMPS's may not (docs/ipopt.md).
    let in_process = cfg.ipopt.linear_solver == crate::ipopt::LinearSolver::GeowindLdl;

    // Predict once here; this process's solves use the field in memory, worker processes
    // (MUMPS) load it from a file. The file (108 MB for city A) is written only when something
    // reads it: workers, --save-wind, the --png backdrop.
    let tmp = TempDir::new()?;
    let mut shared = Shared::default();
    let mut prediction: Option<PredictionRun> = None;
    let predicted = if uses_ours {
        let t = Instant::now();
        let model = crate::predict::load_model(&a.model)?;
        let fp = crate::features::FeatureParams::default();
        let (c, _) = city::load(&a.city, a.cell, fp.dz_m)?;
        let grid = city::to_voxels(&c, fp.dz_m, fp.top_m)?.grid;
        let region = match corridor {
            Some(r) if !a.full => {
                super::predict::check_inside("--start", start, &grid)?;
                super::predict::check_inside("--goal", goal, &grid)?;
                crate::predict::Region::Corridor(crate::predict::Corridor::new(
                    start,
                    goal,
                    r,
                    [cfg.z_min, cfg.z_max],
                )?)
            }
            _ => crate::predict::Region::Full,
        };
        let p = crate::predict::predict(
            &c,
            &wind,
            &model,
            &fp,
            &crate::predict::Options::new(region.clone()),
        )?;
        let backdrop = a.png.is_some() && a.cfd.is_none();
        let path = match &a.save_wind {
            Some(w) => Some(w.clone()),
            None if !in_process || backdrop => Some(tmp.path().join("ours.npy")),
            None => None,
        };
        if let Some(path) = &path {
            super::predict::save(path, &p, &wind, &a.model, &region)?;
        }
        if let Some(w) = &a.save_wind {
            eprintln!("plan: predicted wind → {}", w.display());
        }
        // The same field the file holds (f32 both ways), for this process's methods.
        let (timings, patches, top_continued) = (p.timings.clone(), p.patches_run, p.top_continued);
        shared.ours = Some(Arc::new(GridWind::from_prediction(
            p.grid,
            p.data,
            Interpolation::CatmullRom,
        )?));
        prediction = Some(PredictionRun {
            seconds: t.elapsed().as_secs_f64(),
            timings,
            patches,
            top_continued,
        });
        path
    } else {
        None
    };
    // The plan records the field's file only where it outlives the run (--save-wind) or a
    // worker reads it; in-process solves use `shared.ours`.
    let ours = PlanningWind::Ours(if in_process {
        a.save_wind.clone()
    } else {
        predicted.clone()
    });
    let mut methods: Vec<(String, PlanningWind)> = if a.compare {
        let mut m = vec![
            ("ours".to_string(), ours.clone()),
            ("profile".to_string(), PlanningWind::Profile),
            ("agnostic".to_string(), PlanningWind::Agnostic),
        ];
        if let Some(c) = &a.cfd {
            m.push(("cfd".to_string(), PlanningWind::Field(c.clone())));
        }
        m
    } else {
        let p = match planning {
            PlanningWind::Ours(_) => ours.clone(),
            other => other,
        };
        vec![(p.method().to_string(), p)]
    };
    // A --cfd field made for another wind: said once here, or by the run that plans in it.
    if let Some(c) = &a.cfd
        && !methods
            .iter()
            .any(|(_, p)| matches!(p, PlanningWind::Field(f) if f == c))
        && let Some(note) = other_wind_note(c, &base.wind)?
    {
        eprintln!("note: {note}");
    }
    let mut rows = Vec::new();
    let mut failure = None;
    for (label, planning) in methods.drain(..) {
        let spec = Spec {
            planning,
            ..base.clone()
        };
        let (mut doc, feasible, times, candidates, why) =
            match execute(&a, &spec, inits, workers, in_process, &mut shared, t_total) {
                Ok(r) => r,
                Err(e) if a.compare => {
                    rows.push((label, None, e.to_string()));
                    continue;
                }
                Err(e) => return Err(e),
            };
        // Only ours' plan waited on the prediction, so only its document and summary name it.
        let ours_prediction = match spec.planning {
            PlanningWind::Ours(_) => prediction.as_ref(),
            _ => None,
        };
        if let Some(run) = ours_prediction {
            doc["prediction"] = json!({
                "model": a.model,
                "patches": run.patches,
                "top_continued": run.top_continued,
                "seconds": run.seconds,
                "timings": run.timings,
                "corridor_r": if a.full { None } else { corridor },
            });
        }
        if let Some(out) = &a.out {
            let path = if a.compare {
                method_path(out, &label)
            } else {
                out.clone()
            };
            let text = serde_json::to_string_pretty(&doc).expect("plans serialize");
            std::fs::write(&path, text + "\n").map_err(|e| Error::io(&path, e))?;
            eprintln!("plan: {label} plan → {}", path.display());
        }
        if let Some(png) = &a.png {
            let path = if a.compare {
                method_path(png, &label)
            } else {
                png.clone()
            };
            // Context wind under every method's picture: the CFD when given, else ours.
            use crate::render::top::Context;
            let context = match (&a.cfd, &predicted) {
                (Some(c), _) => Some(Context {
                    path: c,
                    label: "CFD",
                    predicted: false,
                }),
                (None, Some(p)) => Some(Context {
                    path: p,
                    label: "ours (predicted)",
                    predicted: true,
                }),
                _ => None,
            };
            crate::render::top::render_plan(&doc, &a.city, a.cell, context, &path)?;
        }
        if a.compare {
            rows.push((label, Some(doc), why.unwrap_or_default()));
            continue;
        }
        if a.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&doc).expect("plans serialize")
            );
        } else {
            print_summary(&doc, &times, ours_prediction);
        }
        if a.timings {
            if let Some(run) = &prediction {
                let tm = &run.timings;
                eprintln!(
                    "prediction: {:.3} s ({} patches; rotate {:.3} s, features {:.3} s, FNO {:.3} s, blend {:.3} s, resample {:.3} s)",
                    run.seconds, run.patches, tm.rotate, tm.features, tm.fno, tm.blend, tm.resample
                );
            }
            eprint!("{}", times.detail(&candidates));
        }
        if !feasible {
            failure = why;
        }
    }
    if a.compare {
        print_compare(&rows, a.cfd.is_some());
        if rows
            .iter()
            .all(|(_, d, _)| d.as_ref().is_none_or(|d| d["feasible"] != true))
        {
            return Err(Error::Numerical(
                "no method found a feasible trajectory".into(),
            ));
        }
        return Ok(());
    }
    if let Some(why) = failure {
        return Err(Error::Numerical(why));
    }
    Ok(())
}

/// A private folder under the system temp dir for the predicted field the workers read,
/// removed when the plan ends.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<TempDir> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let p = std::env::temp_dir().join(format!("geowind-plan-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        Ok(TempDir(p))
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// plan.json → plan.METHOD.json.
fn method_path(out: &Path, method: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("plan".into(), |s| s.to_string_lossy().into_owned());
    let ext = out
        .extension()
        .map_or("json".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{method}.{ext}"))
}

fn print_compare(rows: &[(String, Option<serde_json::Value>, String)], cfd: bool) {
    // "in ours'": every trajectory flown through ours' prediction (present when ours ran).
    let in_ours = rows.iter().any(|(_, d, _)| {
        d.as_ref()
            .is_some_and(|d| d["ours_wind_wh_per_km"].is_number())
    });
    // (heading, unit, plan.json key, decimals); the optional energies only when present.
    let mut cols = vec![("planning", "Wh/km", "wh_per_km", 3)];
    if in_ours {
        cols.push(("in ours'", "Wh/km", "ours_wind_wh_per_km", 3));
    }
    if cfd {
        cols.push(("in CFD", "Wh/km", "cfd_wh_per_km", 3));
    }
    cols.extend([
        ("length", "m", "length_m", 1),
        ("duration", "s", "duration_s", 1),
        ("mean alt.", "m", "mean_altitude_m", 1),
    ]);
    let headings: String = cols.iter().map(|c| format!(" {:>10}", c.0)).collect();
    let units: String = cols.iter().map(|c| format!(" {:>10}", c.1)).collect();
    println!("{:<9} {:>8}{headings}", "method", "feasible");
    println!("{:<9} {:>8}{units}", "", "");
    for (label, doc, err) in rows {
        let Some(d) = doc else {
            println!("{label:<9} failed: {err}");
            continue;
        };
        let values: String = cols
            .iter()
            .map(|&(_, _, key, prec)| format!(" {:>10.prec$}", d[key].as_f64().unwrap_or(f64::NAN)))
            .collect();
        let feasible = if d["feasible"] == true { "yes" } else { "no" };
        println!("{label:<9} {feasible:>8}{values}");
    }
    println!("Wh per km of the straight start–goal distance:");
    println!("  planning  each method's trajectory in the wind it was planned with");
    if in_ours {
        println!(
            "  in ours'  every trajectory flown through ours' predicted wind{}",
            if cfd {
                ""
            } else {
                " (the common yardstick without --cfd)"
            }
        );
    }
    if cfd {
        println!("  in CFD    every trajectory flown through --cfd");
    }
}

/// Plan one mission: warm starts over `workers` threads (`in_process`, with a thread-safe
/// linear solver) or worker processes (MUMPS), the chosen candidate, its --cfd energy. Returns plan.json, whether it is feasible, the times, the candidates, and why it is
/// not feasible.
#[allow(clippy::type_complexity)]
#[allow(clippy::too_many_arguments)]
fn execute(
    a: &PlanArgs,
    spec: &Spec,
    inits: usize,
    workers: usize,
    in_process: bool,
    shared: &mut Shared,
    t_total: Instant,
) -> Result<(
    serde_json::Value,
    bool,
    Times,
    Vec<Candidate>,
    Option<String>,
)> {
    let (start, goal) = (spec.start, spec.goal);
    let spec = spec.clone();
    let processes = if in_process { 1 } else { workers };
    let shares: Vec<Vec<usize>> = (0..processes)
        .map(|w| (0..inits).filter(|r| r % processes == w).collect())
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
    let setup = match Setup::prepare(&spec, shared).and_then(|s| {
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
    let mut candidates = if in_process {
        setup.run_threads(&spec, &shares[0], workers)?
    } else {
        setup.run(&spec, &shares[0])
    };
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
        in_process,
    };
    // A comparison without --cfd still needs one yardstick: every method's trajectory flown
    // through ours' predicted wind, the best estimate of the real one at hand.
    let in_ours = match (a.compare, &shared.ours) {
        (true, Some(w)) => Some(traj.energy_under(&setup.vehicle, w.as_ref())),
        _ => None,
    };
    let doc = plan_json(&spec, &setup, &candidates, k, cfd.as_ref(), in_ours, &times);
    let feasible = cand.feasible();
    let why = (!feasible).then(|| {
        format!(
            "no feasible trajectory: the best solved candidate (warm start {}) fails the post-check: {}",
            cand.index,
            cand.check
                .as_ref()
                .map(|c| c.violations.join("; "))
                .unwrap_or_default()
        )
    });
    Ok((doc, feasible, times, candidates, why))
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
    /// Workers are threads of this process (else processes).
    in_process: bool,
}

impl Times {
    fn json(&self) -> serde_json::Value {
        json!({
            "workers": self.workers,
            "workers_are": if self.in_process { "threads" } else { "processes" },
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
        let mut s = if self.in_process {
            format!(
                "timings ({} planner thread{}):\n",
                self.workers,
                if self.workers == 1 { "" } else { "s" }
            )
        } else {
            format!(
                "timings ({} worker process{}):\n",
                self.workers,
                if self.workers == 1 { "" } else { "es" }
            )
        };
        for (w, t) in std::iter::once(&self.setup)
            .chain(&self.worker_setups)
            .enumerate()
        {
            let whose = if self.in_process {
                String::new()
            } else {
                format!(" of process {w}")
            };
            s += &format!(
                "  setup{whose}: load city {:.3} s, voxels + SDF {:.3} s, planning wind {:.3} s\n",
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
            let refined = match c.refinements {
                0 => String::new(),
                1 => ", 1 clearance refinement".to_string(),
                k => format!(", {k} clearance refinements"),
            };
            s += &format!(
                "  warm start {:2}: RRT {:.4} s ({} it.), NLP {:.4} s ({it} it.{refined}, {:.2} ms/it., callbacks {cb:.4} s, {st}), check {:.4} s\n",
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
    in_ours: Option<f64>,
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
            "altitude_tube_m": c.altitude_tube_m,
            "refinements": c.refinements,
            "error": c.error,
        })).collect::<Vec<_>>(),
        "timings": times.json(),
        "nodes": nodes,
    });
    if let Some(p) = &setup.profile {
        doc["profile"] = p.clone();
    }
    if let Some((path, e)) = cfd {
        doc["cfd"] = json!(path);
        doc["cfd_energy_wh"] = json!(e / 3600.0);
        doc["cfd_wh_per_km"] = json!(wh_per_km(*e));
    }
    if let Some(e) = in_ours {
        doc["ours_wind_energy_wh"] = json!(e / 3600.0);
        doc["ours_wind_wh_per_km"] = json!(wh_per_km(e));
    }
    doc
}

/// `prediction`: the prediction ours planned in, when this is ours' plan.
fn print_summary(doc: &serde_json::Value, times: &Times, prediction: Option<&PredictionRun>) {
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
    let predicted = prediction.map_or(String::new(), |p| {
        format!("prediction {:.3} s ({} patches), ", p.seconds, p.patches)
    });
    println!(
        "  time            {predicted}setup {:.3} s (city {:.3}, SDF {:.3}, wind {:.3}), warm starts {:.3} s on {} {} (RRT {:.3} s, NLP {:.3} s, check {:.3} s in total), total {:.3} s",
        times.setup.load_city_s + times.setup.geometry_s + times.setup.planning_wind_s,
        times.setup.load_city_s,
        times.setup.geometry_s,
        times.setup.planning_wind_s,
        times.candidates_wall_s,
        times.workers,
        match (times.in_process, times.workers) {
            (true, 1) => "thread",
            (true, _) => "threads",
            (false, 1) => "process",
            (false, _) => "processes",
        },
        times.rrt_s,
        times.nlp_s,
        times.check_s,
        times.total_s
    );
}
