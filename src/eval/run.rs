//! Planning the sampled missions with every method on identical warm starts and flying the
//! results through the CFD wind. Missions run in parallel in worker processes (`geowind
//! eval-worker`; chosen when Ipopt's MUMPS, which is not safe in several threads, was the only
//! linear solver, docs/ipopt.md; they work with either solver),
//! each loading the city, the SDF and the wind fields once and then planning the missions it is
//! sent, one per line.

use super::missions::{Mission, Regime};
use crate::city;
use crate::energy::Vehicle;
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::planner::{self, Candidate, PlannerConfig, Workspace, rrt::Polygon};
use crate::wind::Wind;
use crate::windfield::{GridScalar, GridWind, Interpolation, ProfileWind, WindField, ZeroWind};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

/// A planning wind of the comparison (DESIGN.md §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The CFD field itself: the ground truth.
    Gt,
    /// The neural operator's prediction (`geowind predict`).
    Ours,
    /// Height-only profile along the wind.
    Profile,
    /// Zero wind.
    Agnostic,
}

impl Method {
    /// A comma-separated list of method names, given with command-line flag `flag`.
    pub fn parse(flag: &str, list: &str) -> Result<Vec<Method>> {
        let mut out = Vec::new();
        for s in list.split(',').map(str::trim) {
            let m = match s {
                "gt" => Method::Gt,
                "profile" => Method::Profile,
                "agnostic" => Method::Agnostic,
                "ours" => Method::Ours,
                other => {
                    return Err(Error::bad_arg(
                        flag,
                        format!("'{other}' is not a method"),
                        "give a comma-separated list of gt, ours, profile, agnostic",
                    ));
                }
            };
            if !out.contains(&m) {
                out.push(m);
            }
        }
        Ok(out)
    }

    pub fn name(self) -> &'static str {
        match self {
            Method::Gt => "gt",
            Method::Ours => "ours",
            Method::Profile => "profile",
            Method::Agnostic => "agnostic",
        }
    }
}

/// Which prediction `ours` plans each mission in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OursWind {
    /// The mission's own corridor prediction at the run's --corridor r, as `geowind plan`
    /// makes it at mission time (one prediction per mission). A run without a corridor
    /// (`--corridor full`) is always `Full`.
    #[default]
    Corridor,
    /// One full-field prediction for every mission: faster, but its patch lattice is the
    /// standard one, not each corridor's, so inside a corridor it differs from what `plan`
    /// predicts by the patch-placement error (docs/predict.md, "Lattice"). Evaluations before
    /// 25 Dec 2026 planned ours this way.
    Full,
}

/// Everything a worker needs to rebuild the evaluation setup.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalSpec {
    pub city: PathBuf,
    pub cfd: PathBuf,
    pub wind: Wind,
    pub methods: Vec<Method>,
    pub inits: usize,
    /// Corridor width ratio r, or None for the whole domain.
    pub corridor: Option<f64>,
    pub seed: u64,
    pub config: Option<PathBuf>,
    pub vehicle: Option<PathBuf>,
    /// Model folder: its weights for `ours`, its profile.json for `profile`.
    pub model: PathBuf,
    /// The full-field prediction `ours` plans in when it plans in one (written by the parent
    /// before the workers start); None when each mission is predicted in its corridor.
    pub ours_field: Option<PathBuf>,
    /// Which prediction ours plans in. Absent in run.json of evaluations made before the
    /// choice existed, which all planned in the full field.
    #[serde(default = "full_field")]
    pub ours_wind: OursWind,
}

fn full_field() -> OursWind {
    OursWind::Full
}

/// One line of missions.jsonl: one mission planned with one method.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Row {
    pub mission: usize,
    pub method: Method,
    pub psi_deg: f64,
    pub regime: Regime,
    pub start: [f64; 3],
    pub goal: [f64; 3],
    /// Straight start–goal distance (3D), the denominator of every Wh/km.
    pub distance_m: f64,
    pub corridor: Option<f64>,
    pub feasible: bool,
    pub solver_status: Option<String>,
    pub iterations: Option<usize>,
    /// Warm starts that gave a feasible trajectory, of `inits`.
    pub inits_feasible: usize,
    pub inits: usize,
    pub planning_energy_wh: Option<f64>,
    pub cfd_energy_wh: Option<f64>,
    pub planning_wh_per_km: Option<f64>,
    pub cfd_wh_per_km: Option<f64>,
    pub length_m: Option<f64>,
    pub duration_s: Option<f64>,
    pub mean_altitude_m: Option<f64>,
    pub mean_ground_speed_ms: Option<f64>,
    /// Mean airspeed and aerodynamic drag ½ρC_dA_f|v_a|² over the nodes, in the CFD wind.
    pub mean_airspeed_ms: Option<f64>,
    pub mean_drag_n: Option<f64>,
    pub min_clearance_m: Option<f64>,
    /// Why no warm start was feasible (the first failure), when none was.
    pub failure: Option<String>,
    /// Wall seconds of this method's warm starts (RRT + NLP + check).
    pub plan_s: f64,
    /// Wall seconds of ours' corridor prediction for this mission (one thread), when ours
    /// plans in the mission's corridor prediction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predict_s: Option<f64>,
}

/// The loaded evaluation setup of one process.
pub struct Setup {
    spec: EvalSpec,
    cfg: PlannerConfig,
    vehicle: Vehicle,
    pub grid: Grid3,
    pub sdf: Option<GridScalar>,
    cfd: GridWind,
    ours: Option<GridWind>,
    /// What each mission's corridor prediction needs, when ours plans in one.
    predictor: Option<Predictor>,
    profile: ProfileWind,
}

/// The city, model and feature parameters of the corridor predictions.
struct Predictor {
    city: city::City,
    model: crate::fno::Fno,
    params: crate::features::FeatureParams,
    r: f64,
}

impl Predictor {
    /// The corridor prediction of mission `m`, as the planner reads it, and its wall seconds.
    fn wind(&self, spec: &EvalSpec, cfg: &PlannerConfig, m: &Mission) -> Result<(GridWind, f64)> {
        use crate::predict::{self, Corridor, Options, Region};
        let t = Instant::now();
        let c = Corridor::new(m.start, m.goal, self.r, [cfg.z_min, cfg.z_max])?;
        let opts = Options::new(Region::Corridor(c));
        let p = predict::predict(&self.city, &spec.wind, &self.model, &self.params, &opts)?;
        let w = GridWind::from_prediction(p.grid, p.data, Interpolation::CatmullRom)?;
        Ok((w, t.elapsed().as_secs_f64()))
    }
}

impl Setup {
    pub fn prepare(spec: &EvalSpec) -> Result<Setup> {
        let (cfg, vehicle) =
            planner::mission::settings(spec.config.as_deref(), spec.vehicle.as_deref())?;
        let fp = crate::features::FeatureParams::default();
        let (c, _notes) = city::load(&spec.city, None, fp.dz_m)?;
        let (grid, sdf) = planner::mission::geometry(&c, &cfg)?;
        let cfd = GridWind::from_npy(&spec.cfd, &grid, Interpolation::CatmullRom)?;
        let ours = match &spec.ours_field {
            Some(p) => Some(GridWind::from_npy(p, &grid, Interpolation::CatmullRom)?),
            None => None,
        };
        let predictor = match spec.corridor {
            Some(r)
                if spec.methods.contains(&Method::Ours) && spec.ours_wind == OursWind::Corridor =>
            {
                Some(Predictor {
                    model: crate::predict::load_model(&spec.model)?,
                    city: c,
                    params: fp,
                    r,
                })
            }
            _ => None,
        };
        let (profile, _) = crate::windfield::profile_from_model(&spec.model, spec.wind)?;
        Ok(Setup {
            spec: spec.clone(),
            cfg,
            vehicle,
            grid,
            sdf,
            cfd,
            ours,
            predictor,
            profile,
        })
    }

    pub fn planner_config(&self) -> &PlannerConfig {
        &self.cfg
    }

    pub fn ranges(&self) -> ([f64; 2], [f64; 2]) {
        let e = self.grid.extent();
        (
            [self.grid.origin[0], self.grid.origin[0] + e[0]],
            [self.grid.origin[1], self.grid.origin[1] + e[1]],
        )
    }

    fn wind_of(&self, m: Method) -> &dyn WindField {
        match m {
            Method::Gt => &self.cfd,
            Method::Ours => self
                .ours
                .as_ref()
                .expect("a full-field ours is loaded when no corridor prediction is made"),
            Method::Profile => &self.profile,
            Method::Agnostic => &ZeroWind,
        }
    }

    /// Plan one mission with `methods` (same warm starts: the RRT depends only on the mission,
    /// the seed and the warm-start index, never on the wind, so a method's row does not depend
    /// on which other methods are planned beside it) and evaluate each chosen trajectory under
    /// the CFD field.
    pub fn plan_mission(&self, m: &Mission, methods: &[Method]) -> Result<Vec<Row>> {
        let (x_range, y_range) = self.ranges();
        let corridor = self
            .spec
            .corridor
            .and_then(|r| Polygon::corridor(m.start, m.goal, r));
        let ws = Workspace {
            x_range,
            y_range,
            sdf: self.sdf.as_ref(),
            corridor: corridor.as_ref(),
        };
        // Each mission its own seed stream, shared by the methods.
        let seed = self
            .spec
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(m.index as u64);
        methods
            .iter()
            .map(|&method| {
                // Ours' corridor prediction is made at mission time, like `plan` makes it; its
                // time is recorded apart from the planning time.
                let predicted = match (&self.predictor, method) {
                    (Some(p), Method::Ours) => Some(p.wind(&self.spec, &self.cfg, m)?),
                    _ => None,
                };
                let t = Instant::now();
                let wind: &dyn WindField = match &predicted {
                    Some((w, _)) => w,
                    None => self.wind_of(method),
                };
                let cands: Vec<Candidate> = (0..self.spec.inits)
                    .map(|r| {
                        planner::run_candidate(
                            &self.cfg,
                            &self.vehicle,
                            wind,
                            &ws,
                            m.start,
                            m.goal,
                            seed,
                            r,
                            self.spec.inits,
                        )
                    })
                    .collect();
                let mut row = self.row(m, method, &cands, t.elapsed().as_secs_f64());
                row.predict_s = predicted.map(|(_, s)| s);
                Ok(row)
            })
            .collect()
    }

    fn row(&self, m: &Mission, method: Method, cands: &[Candidate], plan_s: f64) -> Row {
        let distance = ((m.goal[0] - m.start[0]).powi(2)
            + (m.goal[1] - m.start[1]).powi(2)
            + (m.goal[2] - m.start[2]).powi(2))
        .sqrt();
        let feasible: Vec<&Candidate> = cands.iter().filter(|c| c.feasible()).collect();
        let best = feasible.iter().min_by(|a, b| {
            let e = |c: &Candidate| c.trajectory.as_ref().map_or(f64::INFINITY, |t| t.energy);
            e(a).total_cmp(&e(b))
        });
        let mut row = Row {
            mission: m.index,
            method,
            psi_deg: m.psi_deg,
            regime: m.regime,
            start: m.start,
            goal: m.goal,
            distance_m: distance,
            corridor: self.spec.corridor,
            feasible: best.is_some(),
            solver_status: None,
            iterations: None,
            inits_feasible: feasible.len(),
            inits: cands.len(),
            planning_energy_wh: None,
            cfd_energy_wh: None,
            planning_wh_per_km: None,
            cfd_wh_per_km: None,
            length_m: None,
            duration_s: None,
            mean_altitude_m: None,
            mean_ground_speed_ms: None,
            mean_airspeed_ms: None,
            mean_drag_n: None,
            min_clearance_m: None,
            failure: None,
            plan_s,
            predict_s: None,
        };
        let Some(c) = best else {
            row.failure = cands.iter().find_map(|c| {
                c.error.clone().or_else(|| {
                    c.check
                        .as_ref()
                        .and_then(|k| k.violations.first().cloned())
                        .or_else(|| {
                            c.trajectory
                                .as_ref()
                                .map(|t| format!("Ipopt: {:?}", t.status))
                        })
                })
            });
            return row;
        };
        let t = c
            .trajectory
            .as_ref()
            .expect("feasible candidates have a trajectory");
        let wh = |j: f64| j / 3600.0;
        let per_km = |j: f64| wh(j) / (distance / 1000.0);
        let e_cfd = t.energy_under(&self.vehicle, &self.cfd);
        let n = t.positions.len() as f64;
        let v = &self.vehicle;
        let (mut air, mut drag) = (0.0, 0.0);
        for (p, vel) in t.positions.iter().zip(&t.velocities) {
            let w = self.cfd.value(*p);
            let va2: f64 = (0..3).map(|a| (vel[a] - w[a]).powi(2)).sum();
            air += va2.sqrt();
            drag += 0.5 * v.rho * v.drag_coefficient * v.frontal_area * va2;
        }
        row.solver_status = Some(format!("{:?}", t.status));
        row.iterations = Some(t.iterations);
        row.planning_energy_wh = Some(wh(t.energy));
        row.cfd_energy_wh = Some(wh(e_cfd));
        row.planning_wh_per_km = Some(per_km(t.energy));
        row.cfd_wh_per_km = Some(per_km(e_cfd));
        row.length_m = Some(t.path_length());
        row.duration_s = Some(t.duration());
        row.mean_altitude_m = Some(t.positions.iter().map(|p| p[2]).sum::<f64>() / n);
        row.mean_ground_speed_ms = Some(t.path_length() / t.duration());
        row.mean_airspeed_ms = Some(air / n);
        row.mean_drag_n = Some(drag / n);
        row.min_clearance_m = c.check.as_ref().and_then(|k| k.min_clearance_m);
        row
    }
}

/// One mission for a worker, with the methods still to plan for it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Task {
    pub mission: Mission,
    pub methods: Vec<Method>,
}

/// `geowind eval-worker`: the spec on the first stdin line, then one [`Task`] per line; one
/// line of rows (a JSON array) per task on stdout.
pub fn worker() -> Result<()> {
    let stdin = std::io::stdin();
    let mut lines = stdin.lock().lines();
    let bad = |e: String| Error::Numerical(format!("eval-worker: {e}"));
    let first = lines
        .next()
        .ok_or_else(|| bad("no spec on stdin".into()))?
        .map_err(|e| bad(e.to_string()))?;
    let spec: EvalSpec = serde_json::from_str(&first).map_err(|e| bad(e.to_string()))?;
    let setup = Setup::prepare(&spec)?;
    let mut out = std::io::stdout().lock();
    // Ready signal: the setup succeeded.
    writeln!(out, "ready").map_err(|e| Error::io(Path::new("<stdout>"), e))?;
    out.flush()
        .map_err(|e| Error::io(Path::new("<stdout>"), e))?;
    for line in lines {
        let line = line.map_err(|e| bad(e.to_string()))?;
        let t: Task = serde_json::from_str(&line).map_err(|e| bad(e.to_string()))?;
        let rows = setup.plan_mission(&t.mission, &t.methods)?;
        let text = serde_json::to_string(&rows).expect("rows serialize");
        writeln!(out, "{text}")
            .and_then(|_| out.flush())
            .map_err(|e| Error::io(Path::new("<stdout>"), e))?;
    }
    Ok(())
}

/// A worker process with its pipes.
pub struct Worker {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Worker {
    pub fn spawn(spec: &EvalSpec) -> Result<Worker> {
        let exe = std::env::current_exe()
            .map_err(|e| Error::Numerical(format!("cannot find the geowind executable: {e}")))?;
        let mut child = Command::new(&exe)
            .args(["--threads", "1", "eval-worker"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| Error::io(&exe, e))?;
        let mut stdin = child.stdin.take().expect("piped stdin");
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let text = serde_json::to_string(spec).expect("specs serialize");
        writeln!(stdin, "{text}").map_err(|e| Error::io(&exe, e))?;
        let mut w = Worker {
            child,
            stdin,
            stdout,
        };
        let mut line = String::new();
        w.stdout
            .read_line(&mut line)
            .map_err(|e| Error::io(&exe, e))?;
        if line.trim() != "ready" {
            let status = w.child.wait().ok();
            return Err(Error::Numerical(format!(
                "an eval worker could not set up the evaluation (exit {status:?}); its error is above"
            )));
        }
        Ok(w)
    }

    pub fn plan(&mut self, task: &Task) -> Result<Vec<Row>> {
        let m = &task.mission;
        let text = serde_json::to_string(task).expect("tasks serialize");
        let fail = |e: String| Error::Numerical(format!("eval worker: {e}"));
        writeln!(self.stdin, "{text}")
            .and_then(|_| self.stdin.flush())
            .map_err(|e| fail(e.to_string()))?;
        let mut line = String::new();
        self.stdout
            .read_line(&mut line)
            .map_err(|e| fail(e.to_string()))?;
        if line.is_empty() {
            return Err(fail(format!("mission {} ended the worker", m.index)));
        }
        serde_json::from_str(&line).map_err(|e| fail(format!("unreadable reply: {e}")))
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
