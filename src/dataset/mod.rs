//! The training set of the wind model (docs/dataset.md): synthetic cities, their CFD at the
//! reference wind, their features, and the arrays the trainer reads, built city by city so an
//! interrupted build continues where it stopped.

pub mod config;
pub mod lock;
pub mod profile;

use crate::cfd::run::{self as cfd_run, Domain, RunConfig, Schedule};
use crate::cfd::solver::SolverSettings;
use crate::city::{self, synth};
use crate::error::{Error, Result};
use crate::features::{self, CHANNELS, FEATURES_VERSION, FeatureParams, N_CHANNELS};
use crate::io::{npy, write_atomic};
use crate::wind::{DIR_REF, U_REF, Wind};
use config::{CitySpec, DatasetConfig};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const DATASET_FORMAT: &str = "geowind-dataset/1";
/// Flight band the trainer's validation metrics use, m (configs/planner.toml default).
pub const FLIGHT_BAND_M: [f64; 2] = [30.0, 120.0];
/// Cell-updates per second assumed for the first ETA, before any city of this build has
/// finished (docs/cfd.md, quiet 2-core machine).
const PRIOR_CELL_UPDATES_PER_S: f64 = 8.9e5;

/// What a finished city left behind (`cities/NAME/done.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CityRecord {
    pub name: String,
    pub spec: CitySpec,
    /// The settings that made the labels; a rebuild with other settings refuses to mix them.
    pub settings: Value,
    pub shape: [usize; 3],
    pub dx: f64,
    pub dy: f64,
    pub dz: f64,
    pub interior: [usize; 4],
    /// Cells that are air in the voxels but carry no CFD velocity (air pockets the solver
    /// treats as solid); they are marked solid in fluid.npy.
    pub enclosed_air_cells: usize,
    pub fluid_cells: usize,
    pub profile: profile::CityProfile,
    pub cfd: Value,
    /// Estimated work of the CFD (cells × steps) and its wall time, for the ETA.
    pub cfd_work: f64,
    pub cfd_wall_s: f64,
    pub wall_s: f64,
}

/// Everything that determines the labels besides the city itself.
fn settings(cfg: &DatasetConfig, params: &FeatureParams) -> Value {
    let mut s = json!({
        "cell_m": cfg.cell_m,
        "cfd_seed": cfg.cfd_seed,
        "cfl": cfg.cfl,
        "divergence_tol": cfg.divergence_tol,
        "margin_m": cfg.margin_m,
        "spinup_flow_throughs": cfg.spinup_flow_throughs,
        "average_flow_throughs": cfg.average_flow_throughs,
        "max_average_flow_throughs": cfg.max_average_flow_throughs,
        "mean_tol": cfg.mean_tol,
        "interior_edge_fraction": cfg.interior_edge_fraction,
        "features_version": FEATURES_VERSION,
        "cfd_label_version": crate::cfd::LABEL_VERSION,
        "features": params,
        "synth_generator_version": synth::GENERATOR_VERSION,
        "wind": {"speed": U_REF, "dir_deg": DIR_REF},
    });
    if cfg.precursor_flow_throughs > 0.0 {
        // Only then, so that the sets built before the precursor keep their settings.
        s["precursor_flow_throughs"] = json!(cfg.precursor_flow_throughs);
    }
    s
}

/// A city record's settings with the solver version it was built with replaced by the label
/// version it belongs to: records of solver versions `LABEL_VERSION..=SOLVER_VERSION` (which
/// give the same fields within float noise) match this build's settings.
fn label_settings(s: &Value) -> Value {
    let mut s = s.clone();
    if let Some(o) = s.as_object_mut()
        && let Some(v) = o.remove("cfd_solver_version")
    {
        let compatible = v.as_u64().is_some_and(|v| {
            (crate::cfd::LABEL_VERSION as u64..=crate::cfd::SOLVER_VERSION as u64).contains(&v)
        });
        o.insert(
            "cfd_label_version".into(),
            if compatible {
                crate::cfd::LABEL_VERSION.into()
            } else {
                v
            },
        );
    }
    s
}

pub struct BuildOptions {
    pub out: PathBuf,
    /// Show the CFD progress bars.
    pub progress: bool,
    /// Build only the first N cities of the list (the manifest lists what is done).
    pub limit: Option<usize>,
    /// Also write the profile baseline here (e.g. data/models/default/profile.json).
    pub profile_out: Option<PathBuf>,
    /// Cities built at the same time, each on its share of the worker threads. A 2-thread CFD
    /// runs at about 1.7× one thread, so two 1-thread cities give more cities per hour on 2
    /// cores; the files do not depend on it (the CFD is bit-identical for any thread count).
    pub jobs: usize,
}

fn city_dir(out: &Path, name: &str) -> PathBuf {
    out.join("cities").join(name)
}

fn read_record(path: &Path) -> Result<Option<CityRecord>> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map(Some).map_err(|e| {
        Error::bad_file(
            path,
            format!("is not a dataset city record ({e})"),
            "delete the city's folder so the build makes it again",
        )
    })
}

fn reference_wind() -> Wind {
    Wind {
        speed: U_REF,
        dir_deg: DIR_REF,
    }
}

/// The simulated domain and the solver settings of one city.
fn cfd_setup(
    cfg: &DatasetConfig,
    hm: &city::HeightMap,
    params: &FeatureParams,
) -> Result<(Domain, Schedule, SolverSettings)> {
    let vox = city::to_voxels(&city::City::Heights(hm.clone()), params.dz_m, params.top_m)?;
    let domain = Domain::from_voxels(
        &vox,
        params.top_m,
        cfg.margin_m,
        crate::cfd::run::top_over_hmax(),
    )?;
    let wind = reference_wind();
    let t = domain.flow_through_s(&wind);
    let mut schedule = Schedule::defaults(&domain, &wind);
    schedule.precursor_s = cfg.precursor_flow_throughs * t;
    schedule.spinup_s = cfg.spinup_flow_throughs * t;
    schedule.average_s = cfg.average_flow_throughs * t;
    schedule.max_average_s = cfg.max_average_flow_throughs.max(cfg.average_flow_throughs) * t;
    schedule.mean_tol = cfg.mean_tol;
    let solver = SolverSettings {
        cfl: cfg.cfl,
        divergence_tol: cfg.divergence_tol,
        seed: cfg.cfd_seed,
        ..SolverSettings::default()
    };
    Ok((domain, schedule, solver))
}

/// Cells × steps of the minimum schedule: the CFD's cost, for the ETA.
fn cfd_work(domain: &Domain, schedule: &Schedule, cfl: f64) -> f64 {
    let wind = reference_wind();
    let top = domain.dims[2] as f64 * domain.spacing[2];
    // Same Δt rule as the solver (docs/cfd.md): CFL·min(Δx, Δy) / (1.5·U(z_top)).
    let dt = cfl * domain.spacing[0].min(domain.spacing[1]) / (1.5 * wind.profile_speed(top));
    // The precursor's twin grid has an eighth of the cells and twice the time step.
    let precursor = schedule.precursor_s / 16.0;
    domain.n_cells() as f64 * (precursor + schedule.spinup_s + schedule.average_s) / dt
}

/// The city of a spec, with the sidecar metadata `city synth` would write.
fn generate_city(
    spec: &CitySpec,
    cell: f64,
) -> Result<(city::HeightMap, serde_json::Map<String, Value>)> {
    let style = synth::Style::from_name(&spec.style)?;
    let (p, _notes) = synth::SynthParams::new(style, &spec.size_arg(), cell, spec.seed)?;
    let (hm, buildings) = synth::generate(&p)?;
    Ok((hm, synth::sidecar_extra(&p, buildings)))
}

/// One city of the list, ready to build: its height map and sidecar metadata, CFD domain,
/// schedule and solver settings, and the CFD's work (cells × steps of the minimum schedule).
struct Planned {
    hm: city::HeightMap,
    meta: serde_json::Map<String, Value>,
    domain: Domain,
    schedule: Schedule,
    solver: SolverSettings,
    work: f64,
}

/// The first `n` cities of the list, generated and set up (well under a second each), for the
/// build and its ETA.
fn plan_cities(cfg: &DatasetConfig, params: &FeatureParams, n: usize) -> Result<Vec<Planned>> {
    let mut plans = Vec::with_capacity(n);
    for spec in &cfg.cities[..n] {
        let (hm, meta) = generate_city(spec, cfg.cell_m)?;
        let (domain, schedule, solver) = cfd_setup(cfg, &hm, params)?;
        let work = cfd_work(&domain, &schedule, cfg.cfl);
        plans.push(Planned {
            hm,
            meta,
            domain,
            schedule,
            solver,
            work,
        });
    }
    Ok(plans)
}

/// The finished-city records of the first `n` cities (None where not built), refusing records
/// made with other settings than `want`.
fn read_records(
    cfg: &DatasetConfig,
    out: &Path,
    want: &Value,
    n: usize,
) -> Result<Vec<Option<CityRecord>>> {
    let mut records = Vec::with_capacity(n);
    for (idx, spec) in cfg.cities[..n].iter().enumerate() {
        let path = city_dir(out, &spec.name(idx)).join("done.json");
        let rec = read_record(&path)?;
        if let Some(r) = &rec
            && label_settings(&r.settings) != *want
        {
            return Err(Error::bad_file(
                &path,
                "was built with other dataset settings than this config",
                "build into a new --out folder, or delete the city's folder to rebuild it",
            ));
        }
        records.push(rec);
    }
    Ok(records)
}

/// How fast one job gets through the CFD work (cells × steps of the minimum schedule).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    /// Minimum-schedule work per wall second of one job.
    pub per_job: f64,
    pub basis: RateBasis,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RateBasis {
    /// From the step times the CFD logs of this build record (`cities` logs; the median step of
    /// each, so pauses do not count), and `overrun`, the finished cities' steps over their
    /// minimum schedules (1 before any has finished).
    StepLogs { cities: usize, overrun: f64 },
    /// The prior of docs/cfd.md (no log with enough steps yet).
    Prior,
}

/// A city's CFD log (`cfd.log.csv`, docs/cfd.md), read once for its status and the rate.
struct CfdLog {
    path: PathBuf,
    text: String,
}

impl CfdLog {
    /// The log at `path`, None where there is none.
    fn read(path: PathBuf) -> Result<Option<CfdLog>> {
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        Ok(Some(CfdLog { path, text }))
    }

    /// The last step it records: (step, simulated s, phase); None before the first step.
    fn last_step(&self) -> Result<Option<(u64, f64, String)>> {
        // The header is the first line; the last non-empty line after it is the latest step.
        let Some(line) = self
            .text
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .filter(|l| !l.starts_with("step,"))
        else {
            return Ok(None);
        };
        let bad = || {
            Error::bad_file(
                &self.path,
                format!("has a line that is not a CFD log line: {line:?}"),
                "delete the file (the CFD rewrites it when it continues)",
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        let step = f.first().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        let sim = f.get(1).and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        let phase = f.get(2).ok_or_else(bad)?.to_string();
        Ok(Some((step, sim, phase)))
    }

    /// Steps with step times and their median (advection + LES + projection, wall s); None
    /// for fewer than 3 or a log without those columns.
    fn step_times(&self) -> Option<(usize, f64)> {
        let mut lines = self.text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let column = |name: &str| header.iter().position(|h| *h == name);
        let (a, l, p) = (column("advect_s")?, column("les_s")?, column("project_s")?);
        let mut walls: Vec<f64> = lines
            .filter_map(|line| {
                let f: Vec<&str> = line.split(',').collect();
                let get = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
                Some(get(a)? + get(l)? + get(p)?)
            })
            .collect();
        if walls.len() < 3 {
            return None;
        }
        walls.sort_by(f64::total_cmp);
        Some((walls.len(), walls[walls.len() / 2]))
    }
}

/// The rate of one job, measured on the CFD logs of the cities planned in `plans` (see
/// [`RateBasis::StepLogs`]), else the prior for `threads_per_job` threads.
fn job_rate(
    plans: &[Planned],
    records: &[Option<CityRecord>],
    logs: &[Option<CfdLog>],
    threads_per_job: usize,
) -> Rate {
    let mut step_rates = Vec::new();
    let mut overruns = Vec::new();
    for ((plan, rec), log) in plans.iter().zip(records).zip(logs) {
        let Some((steps, median)) = log.as_ref().and_then(CfdLog::step_times) else {
            continue;
        };
        let (cells, work) = (plan.domain.n_cells() as f64, plan.work);
        if median > 0.0 {
            step_rates.push(cells / median);
        }
        if rec.is_some() {
            overruns.push((steps as f64 * cells / work).max(1.0));
        }
    }
    if step_rates.is_empty() {
        return Rate {
            per_job: PRIOR_CELL_UPDATES_PER_S * threads_per_job as f64 / 2.0,
            basis: RateBasis::Prior,
        };
    }
    step_rates.sort_by(f64::total_cmp);
    let step_rate = step_rates[step_rates.len() / 2];
    let overrun = if overruns.is_empty() {
        1.0
    } else {
        overruns.iter().sum::<f64>() / overruns.len() as f64
    };
    Rate {
        per_job: step_rate / overrun,
        basis: RateBasis::StepLogs {
            cities: step_rates.len(),
            overrun,
        },
    }
}

/// Worker threads of each of `jobs` cities built at a time: the current pool's share, at least 1.
pub fn threads_per_job(jobs: usize) -> usize {
    (rayon::current_num_threads() / jobs.max(1)).max(1)
}

/// Build (or continue) the dataset.
pub fn build(cfg: &DatasetConfig, opts: &BuildOptions) -> Result<Vec<CityRecord>> {
    let params = FeatureParams::default();
    let want = settings(cfg, &params);
    std::fs::create_dir_all(opts.out.join("cities")).map_err(|e| Error::io(&opts.out, e))?;
    let _lock = lock::BuildLock::acquire(&opts.out)?;
    let n = opts.limit.unwrap_or(cfg.cities.len()).min(cfg.cities.len());
    let started = Instant::now();
    let plans = plan_cities(cfg, &params, n)?;
    let records = read_records(cfg, &opts.out, &want, n)?;
    let total_work: f64 = plans.iter().map(|p| p.work).sum();
    let jobs = opts.jobs.clamp(1, n.max(1));
    let threads_per_job = threads_per_job(jobs);
    let records = std::sync::Mutex::new(records);
    let lock = || records.lock().unwrap_or_else(|e| e.into_inner());
    // Cities are handed out in list order; each job builds one at a time on its own pool.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let work_on = |idx: usize| -> Result<()> {
        let spec = &cfg.cities[idx];
        let name = spec.name(idx);
        // The same estimate as `dataset status`: every city's share done (running ones from
        // their logs), minimum-schedule work per second of one job from the step times.
        let st = status_of(cfg, &opts.out, &plans, &lock(), threads_per_job)?;
        let plan = &plans[idx];
        let [nx, ny, nz] = plan.domain.dims;
        eprintln!(
            "dataset: [{}/{n}] {name}: CFD {nx} × {ny} × {nz} cells, about {} left for this city; \
             {:.0}% of the work done, about {} left in all",
            idx + 1,
            human_duration(plan.work * (1.0 - st.cities[idx].fraction_done()) / st.rate.per_job),
            100.0 * st.work_done() / total_work,
            human_duration(st.seconds_left(jobs)),
        );
        let rec = build_city(cfg, opts, &params, &want, spec, &name, plan)?;
        eprintln!(
            "dataset: [{}/{n}] {name} done in {} (CFD {})",
            idx + 1,
            human_duration(rec.wall_s),
            human_duration(rec.cfd_wall_s)
        );
        let mut records = lock();
        records[idx] = Some(rec);
        write_manifest(&opts.out, cfg, &records)?;
        // The baseline of the cities so far, so a partly built set has one too.
        let done: Vec<CityRecord> = records.iter().flatten().cloned().collect();
        if done.iter().any(|r| r.spec.split == "train") {
            baseline_profile(cfg, &done, params.dz_m)?.save(&opts.out.join("profile.json"))?;
        }
        Ok(())
    };
    // One job: cities in list order, each on `pool` (None: the caller's pool, so --threads is
    // used as given when there is one job).
    let job = |pool: Option<&rayon::ThreadPool>| -> Result<()> {
        use std::sync::atomic::Ordering::SeqCst;
        while !failed.load(SeqCst) {
            let idx = next.fetch_add(1, SeqCst);
            if idx >= n {
                break;
            }
            if lock()[idx].is_some() {
                continue;
            }
            let built = match pool {
                Some(pool) => pool.install(|| work_on(idx)),
                None => work_on(idx),
            };
            // After an error the other jobs finish their city and stop; it is reported.
            built.inspect_err(|_| failed.store(true, SeqCst))?;
        }
        Ok(())
    };
    if jobs == 1 {
        job(None)?;
    } else {
        let results: Vec<Result<()>> = std::thread::scope(|sc| {
            let handles: Vec<_> = (0..jobs)
                .map(|_| {
                    sc.spawn(|| {
                        let pool = rayon::ThreadPoolBuilder::new()
                            .num_threads(threads_per_job)
                            .build()
                            .map_err(|e| {
                                Error::Numerical(format!("cannot start a worker pool: {e}"))
                            })?;
                        job(Some(&pool))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(Error::Numerical("a build job panicked".into())))
                })
                .collect()
        });
        results.into_iter().collect::<Result<Vec<()>>>()?;
    }
    let records = records.into_inner().unwrap_or_else(|e| e.into_inner());
    write_manifest(&opts.out, cfg, &records)?;
    let done: Vec<CityRecord> = records.into_iter().flatten().collect();
    let prof = baseline_profile(cfg, &done, params.dz_m)?;
    prof.save(&opts.out.join("profile.json"))?;
    if let Some(p) = &opts.profile_out {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        prof.save(p)?;
    }
    eprintln!(
        "dataset: {} cities in {} ({} this session)",
        done.len(),
        opts.out.display(),
        human_duration(started.elapsed().as_secs_f64())
    );
    Ok(done)
}

/// Where one city of the list stands (`geowind dataset status`).
#[derive(Debug, Clone, PartialEq)]
pub enum CityState {
    /// Finished: done.json exists.
    Done {
        wall_s: f64,
        cfd_wall_s: f64,
    },
    /// The CFD field is written, the features and arrays are not yet.
    CfdDone,
    /// The CFD has logged `step` steps, `sim_s` simulated seconds, in `phase`.
    Running {
        step: u64,
        phase: String,
        sim_s: f64,
    },
    NotStarted,
}

/// One city's line of the status.
#[derive(Debug, Clone)]
pub struct CityStatus {
    pub name: String,
    pub split: String,
    pub dims: [usize; 3],
    /// Simulated seconds of the minimum schedule (spin-up plus minimum averaging).
    pub min_sim_s: f64,
    /// CFD work of the minimum schedule, cells × steps.
    pub work: f64,
    pub state: CityState,
}

impl CityStatus {
    /// Share of the city's CFD work done: 1 when its field exists, else the simulated time
    /// over the minimum schedule (at most 0.99: the averaging may run longer).
    pub fn fraction_done(&self) -> f64 {
        match &self.state {
            CityState::Done { .. } | CityState::CfdDone => 1.0,
            CityState::Running { sim_s, .. } => (sim_s / self.min_sim_s).clamp(0.0, 0.99),
            CityState::NotStarted => 0.0,
        }
    }
}

/// The state of a whole build.
#[derive(Debug, Clone)]
pub struct Status {
    pub cities: Vec<CityStatus>,
    pub rate: Rate,
}

impl Status {
    pub fn total_work(&self) -> f64 {
        self.cities.iter().map(|c| c.work).sum()
    }

    pub fn work_done(&self) -> f64 {
        self.cities.iter().map(|c| c.work * c.fraction_done()).sum()
    }

    /// Wall seconds left with `jobs` cities built at a time.
    pub fn seconds_left(&self, jobs: usize) -> f64 {
        (self.total_work() - self.work_done()) / (self.rate.per_job * jobs.max(1) as f64)
    }
}

/// Where the build into `out` of the first `limit` cities of `cfg` stands, without building
/// anything; `threads_per_job` sets the prior rate before any city has finished.
pub fn status(
    cfg: &DatasetConfig,
    out: &Path,
    limit: Option<usize>,
    threads_per_job: usize,
) -> Result<Status> {
    let params = FeatureParams::default();
    let want = settings(cfg, &params);
    let n = limit.unwrap_or(cfg.cities.len()).min(cfg.cities.len());
    let plans = plan_cities(cfg, &params, n)?;
    let records = read_records(cfg, out, &want, n)?;
    status_of(cfg, out, &plans, &records, threads_per_job)
}

/// The status of the planned cities given their records (the build's ETA and `status`).
fn status_of(
    cfg: &DatasetConfig,
    out: &Path,
    plans: &[Planned],
    records: &[Option<CityRecord>],
    threads_per_job: usize,
) -> Result<Status> {
    let logs = (0..plans.len())
        .map(|idx| CfdLog::read(city_dir(out, &cfg.cities[idx].name(idx)).join("cfd.log.csv")))
        .collect::<Result<Vec<_>>>()?;
    let rate = job_rate(plans, records, &logs, threads_per_job);
    let mut cities = Vec::with_capacity(plans.len());
    for (idx, (spec, (plan, (rec, log)))) in cfg.cities[..plans.len()]
        .iter()
        .zip(plans.iter().zip(records.iter().zip(&logs)))
        .enumerate()
    {
        let name = spec.name(idx);
        let dir = city_dir(out, &name);
        let state = if let Some(r) = rec {
            CityState::Done {
                wall_s: r.wall_s,
                cfd_wall_s: r.cfd_wall_s,
            }
        } else if dir.join("cfd.npy").exists() {
            CityState::CfdDone
        } else if let Some((step, sim_s, phase)) =
            log.as_ref().map(CfdLog::last_step).transpose()?.flatten()
        {
            CityState::Running { step, phase, sim_s }
        } else {
            CityState::NotStarted
        };
        cities.push(CityStatus {
            name,
            split: spec.split.clone(),
            dims: plan.domain.dims,
            min_sim_s: plan.schedule.spinup_s + plan.schedule.average_s,
            work: plan.work,
            state,
        });
    }
    Ok(Status { cities, rate })
}

fn baseline_profile(cfg: &DatasetConfig, done: &[CityRecord], dz: f64) -> Result<profile::Profile> {
    let train: Vec<(String, profile::CityProfile)> = done
        .iter()
        .filter(|r| r.spec.split == "train")
        .map(|r| (r.name.clone(), r.profile.clone()))
        .collect();
    profile::combine(&train, dz, U_REF, DIR_REF, cfg.interior_edge_fraction)
}

fn build_city(
    cfg: &DatasetConfig,
    opts: &BuildOptions,
    params: &FeatureParams,
    want: &Value,
    spec: &CitySpec,
    name: &str,
    plan: &Planned,
) -> Result<CityRecord> {
    let Planned {
        hm,
        meta,
        domain,
        schedule,
        solver,
        work,
    } = plan;
    let t0 = Instant::now();
    let dir = city_dir(&opts.out, name);
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let city_path = dir.join("city.npy");
    hm.save(&city_path, meta.clone())?;

    // CFD at the reference wind; an interrupted run resumes from its checkpoint.
    let cfd_path = dir.join("cfd.npy");
    let wind = reference_wind();
    let t_cfd = Instant::now();
    let cfd_sidecar = if cfd_path.exists() {
        crate::io::sidecar::Sidecar::read_for(&cfd_path)?
            .and_then(|s| s.extra.get("cfd").cloned())
            .unwrap_or(Value::Null)
    } else {
        let cfg_run = RunConfig {
            out: cfd_path.clone(),
            solver: *solver,
            schedule: schedule.clone(),
            resume: crate::cfd::checkpoint::path_for(&cfd_path).exists(),
            progress: opts.progress,
            checkpoint_every_s: 60.0,
            source_city: city_path.display().to_string(),
        };
        cfd_run::execute(domain, wind, &cfg_run)?.sidecar
    };
    let cfd_wall_s = t_cfd.elapsed().as_secs_f64();

    // Features at the reference wind (no rotation) on the same grid as the delivered field.
    let (f, _) = features::for_city(&city::City::Heights(hm.clone()), &wind, params)?;
    let g = f.grid;
    let field = npy::read_vector_field(&cfd_path, "the dataset's CFD field")?;
    if field.shape[..3] != [g.nz, g.ny, g.nx] {
        return Err(Error::Numerical(format!(
            "{}: CFD field {:?} and features {:?} are on different grids",
            cfd_path.display(),
            &field.shape[..3],
            [g.nz, g.ny, g.nx]
        )));
    }
    let cells = g.nx * g.ny * g.nz;
    let target: Vec<f32> = field.data.iter().map(|&v| (v / U_REF) as f32).collect();
    let mut fluid = vec![0u8; cells];
    let mut enclosed = 0usize;
    for c in 0..cells {
        let air = f.data[c * N_CHANNELS] == 0.0;
        let moving = target[3 * c..3 * c + 3].iter().any(|&v| v != 0.0);
        if air && moving {
            fluid[c] = 1;
        } else if air {
            enclosed += 1;
        }
    }
    npy::write(
        &dir.join("features.npy"),
        &[g.nz, g.ny, g.nx, N_CHANNELS],
        &f.data,
    )?;
    npy::write(&dir.join("target.npy"), &[g.nz, g.ny, g.nx, 3], &target)?;
    npy::write(&dir.join("fluid.npy"), &[g.nz, g.ny, g.nx], &fluid)?;
    let interior = profile::interior(g.nx, g.ny, cfg.interior_edge_fraction);
    let prof = profile::city_profile(&target, &fluid, [g.nz, g.ny, g.nx], interior);
    let rec = CityRecord {
        name: name.to_string(),
        spec: spec.clone(),
        settings: want.clone(),
        shape: [g.nz, g.ny, g.nx],
        dx: g.dx,
        dy: g.dy,
        dz: g.dz,
        interior,
        enclosed_air_cells: enclosed,
        fluid_cells: fluid.iter().map(|&v| v as usize).sum(),
        profile: prof,
        cfd: cfd_sidecar,
        cfd_work: *work,
        cfd_wall_s,
        wall_s: t0.elapsed().as_secs_f64(),
    };
    let text = serde_json::to_string_pretty(&rec).expect("record serializes");
    write_atomic(&dir.join("done.json"), text.as_bytes())?;
    Ok(rec)
}

fn write_manifest(out: &Path, cfg: &DatasetConfig, records: &[Option<CityRecord>]) -> Result<()> {
    let cities: Vec<Value> = records
        .iter()
        .flatten()
        .map(|r| {
            let rel = |f: &str| format!("cities/{}/{f}", r.name);
            let cfd = &r.cfd;
            json!({
                "name": r.name,
                "split": r.spec.split,
                "style": r.spec.style,
                "seed": r.spec.seed,
                "size_m": [r.shape[2] as f64 * r.dx, r.shape[1] as f64 * r.dy],
                "shape": r.shape,
                "dx": r.dx, "dy": r.dy, "dz": r.dz,
                "features": rel("features.npy"),
                "target": rel("target.npy"),
                "fluid": rel("fluid.npy"),
                "city": rel("city.npy"),
                "interior": r.interior,
                "fluid_cells": r.fluid_cells,
                "enclosed_air_cells": r.enclosed_air_cells,
                "cfd": {
                    "steps": cfd.pointer("/simulated/steps"),
                    "dt_s": cfd.pointer("/simulated/dt_s"),
                    "averaged_s": cfd.pointer("/simulated/averaged_s"),
                    "final_mean_change": cfd.pointer("/convergence/mean_change_final"),
                    "domain_dims_xyz": cfd.pointer("/domain/dims_xyz"),
                    "wall_s": r.cfd_wall_s,
                },
            })
        })
        .collect();
    let manifest = json!({
        "format": DATASET_FORMAT,
        "features_version": FEATURES_VERSION,
        "channels": CHANNELS,
        "u_ref": U_REF,
        "dir_ref": DIR_REF,
        "target": "time-mean CFD velocity (u, v, w) divided by u_ref (dimensionless), reference frame (wind from 270 = +x)",
        "flight_band_m": FLIGHT_BAND_M,
        "mirror": "y -> -y (flip axis 1), target v -> -v, features named mddf_h_s* change sign",
        "cities_listed_in_config": cfg.cities.len(),
        "cities": cities,
    });
    let text = serde_json::to_string_pretty(&manifest).expect("manifest serializes");
    write_atomic(&out.join("manifest.json"), text.as_bytes())
}

/// "2 h 05 min", "13 min", "40 s".
pub fn human_duration(s: f64) -> String {
    if !s.is_finite() {
        return "unknown".into();
    }
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{} min", (s + 30) / 60)
    } else {
        format!("{s} s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_times_are_the_median_of_a_log_so_a_paused_step_does_not_count() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("cfd.log.csv");
        let header = "step,time_s,phase,poisson_iterations,max_div_dx_over_U,\
                      outflow_correction_m_s,max_speed_m_s,window_mean_change,advect_s,les_s,\
                      project_s,advect_cpu_s,les_cpu_s,project_cpu_s";
        let mut text = format!("{header}\n");
        // Steps of 1 + 0.25 + 0.75 = 2 s, one of them 300 s (the build was paused in it).
        for (step, advect) in [(1, 1.0), (2, 1.0), (3, 299.0), (4, 1.0), (5, 1.0)] {
            text += &format!("{step},0.5,spinup,4,1e-4,0,6,,{advect},0.25,0.75,1,0.25,0.75\n");
        }
        std::fs::write(&log, &text).unwrap();
        let read = |p: &Path| CfdLog::read(p.to_path_buf()).unwrap();
        let full = read(&log).unwrap();
        assert_eq!(full.step_times(), Some((5, 2.0)));
        assert_eq!(full.last_step().unwrap(), Some((5, 0.5, "spinup".into())));
        // Too short a log gives no rate, a missing one no log.
        std::fs::write(
            &log,
            format!("{header}\n1,0.5,spinup,4,1e-4,0,6,,1,1,1,1,1,1\n"),
        )
        .unwrap();
        assert_eq!(read(&log).unwrap().step_times(), None);
        assert!(read(&dir.path().join("none.csv")).is_none());
    }

    #[test]
    fn records_of_label_compatible_solver_versions_match() {
        let want = json!({"cell_m": 4.0, "cfd_label_version": crate::cfd::LABEL_VERSION});
        for v in crate::cfd::LABEL_VERSION..=crate::cfd::SOLVER_VERSION {
            let old = json!({"cell_m": 4.0, "cfd_solver_version": v});
            assert_eq!(label_settings(&old), want, "solver version {v}");
        }
        let older = json!({"cell_m": 4.0, "cfd_solver_version": crate::cfd::LABEL_VERSION - 1});
        assert_ne!(label_settings(&older), want);
        // New records carry the label version already.
        assert_eq!(label_settings(&want), want);
    }

    #[test]
    fn a_record_of_another_pressure_tolerance_does_not_match() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train.toml"),
        )
        .unwrap();
        let mut cfg = DatasetConfig::from_toml_str(&text, Path::new("train.toml")).unwrap();
        let params = FeatureParams::default();
        let want = settings(&cfg, &params);
        assert_eq!(want["divergence_tol"], json!(cfg.divergence_tol));
        // A record written before the tolerance was a setting lacks the key (it ran at 1e-6).
        let mut before = want.clone();
        before.as_object_mut().unwrap().remove("divergence_tol");
        assert_ne!(label_settings(&before), want);
        cfg.divergence_tol = 1e-6;
        assert_ne!(label_settings(&settings(&cfg, &params)), want);
    }
}
