//! `geowind eval`: the paper's decision-level evaluation (DESIGN.md §8, docs/eval.md). Sample
//! missions, plan each with every method on identical warm starts, fly every trajectory
//! through the CFD wind, and tabulate energy per km by regime.

pub mod missions;
pub mod run;
pub mod summary;

use crate::error::{Error, Result};
use missions::{Mission, SamplingRule};
use run::{EvalSpec, Method, Row, Setup, Task, Worker};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, mpsc};

pub struct EvalOptions {
    pub out: PathBuf,
    pub missions: usize,
    pub workers: usize,
    pub rule: SamplingRule,
    pub progress: bool,
    /// Methods to plan again in an existing evaluation (`--replan`): their rows are dropped
    /// and planned anew, the other methods' rows are kept, and the settings that only these
    /// methods depend on may differ from the recorded ones ([`replannable_keys`]).
    pub replan: Vec<Method>,
}

/// The spec keys whose change only the `replan`ned methods feel, so a replan may change them:
/// which prediction ours plans in (and the full-field file that goes with it) when ours is
/// replanned; the model folder when both of its users, ours and profile, are.
fn replannable_keys(replan: &[Method]) -> Vec<&'static str> {
    let mut keys = Vec::new();
    if replan.contains(&Method::Ours) {
        keys.extend(["ours_wind", "ours_field"]);
        if replan.contains(&Method::Profile) {
            keys.push("model");
        }
    }
    keys
}

/// What identifies a run; a resumed run must match it.
fn run_identity(spec: &EvalSpec, opts: &EvalOptions) -> Result<serde_json::Value> {
    // The effective planner and vehicle settings, not only the files named: a change of the
    // built-in defaults (e.g. how warm starts are made) must not be resumed into old rows.
    let (cfg, vehicle) =
        crate::planner::mission::settings(spec.config.as_deref(), spec.vehicle.as_deref())?;
    Ok(serde_json::json!({
        "format": "geowind-eval/1",
        "spec": spec,
        "missions": opts.missions,
        "rule": opts.rule,
        "planner": format!("{cfg:?}"),
        "vehicle": format!("{vehicle:?}"),
    }))
}

/// A run identity without its mission count (see `evaluate`) and without the spec `keys`.
fn without_mission_count(id: &serde_json::Value, keys: &[&str]) -> serde_json::Value {
    let mut id = id.clone();
    if let Some(o) = id.as_object_mut() {
        o.remove("missions");
        if let Some(s) = o.get_mut("spec").and_then(|s| s.as_object_mut()) {
            for k in keys {
                s.remove(*k);
            }
        }
    }
    id
}

/// Rows already in missions.jsonl. A torn last line (an interrupted write) is dropped and
/// the file cut back to the last complete line.
fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(Vec::new());
    };
    let mut rows = Vec::new();
    let mut good = 0usize;
    for line in text.split_inclusive('\n') {
        if !line.ends_with('\n') {
            break;
        }
        match serde_json::from_str::<Row>(line.trim()) {
            Ok(r) => rows.push(r),
            Err(e) => {
                return Err(Error::bad_file(
                    path,
                    format!("line {} is not an evaluation row ({e})", rows.len() + 1),
                    "delete the file (or the eval folder) to start the evaluation again",
                ));
            }
        }
        good += line.len();
    }
    if good < text.len() {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        f.set_len(good as u64).map_err(|e| Error::io(path, e))?;
    }
    Ok(rows)
}

/// Run (or continue) an evaluation; returns all rows, in mission order.
pub fn evaluate(spec: &EvalSpec, opts: &EvalOptions) -> Result<(Vec<Mission>, Vec<Row>)> {
    let id_path = opts.out.join("run.json");
    let id = run_identity(spec, opts)?;
    let resuming = id_path.exists();
    let mut old_id = serde_json::Value::Null;
    if resuming {
        let mut old: serde_json::Value = std::fs::read_to_string(&id_path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null);
        // Evaluations from before ours could plan in corridor predictions planned it in the
        // full field (EvalSpec::ours_wind's serde default).
        if let Some(s) = old.get_mut("spec").and_then(|s| s.as_object_mut()) {
            s.entry("ours_wind").or_insert_with(|| "full".into());
        }
        // The mission count may change: the sampler draws missions one after another from
        // the seed, so the first n of a larger run are the n of a smaller one, and a rerun
        // with another --missions grows (or summarizes a prefix of) the same evaluation.
        let keys = replannable_keys(&opts.replan);
        if without_mission_count(&old, &keys) != without_mission_count(&id, &keys) {
            return Err(Error::bad_file(
                &id_path,
                "belongs to an evaluation with other inputs or settings",
                "use a new --out folder, or delete this one to start over",
            ));
        }
        old_id = old;
    }
    // Loading here checks every input before any worker starts, and before anything is
    // written: a refused evaluation leaves no --out folder behind.
    let setup = Setup::prepare(&EvalSpec {
        ours_field: None,
        ..spec.clone()
    })?;
    if !resuming {
        std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    }
    // Written when new or when the mission count changed (its time stamps the run's start).
    if old_id != id {
        let text = serde_json::to_string_pretty(&id).expect("identity serializes");
        crate::io::write_atomic(&id_path, text.as_bytes())?;
    }
    let (xr, yr) = setup.ranges();
    let missions = missions::sample(
        opts.missions,
        spec.seed,
        xr,
        yr,
        setup.sdf.as_ref(),
        spec.wind.toward(),
        &opts.rule,
    );
    if missions.len() < opts.missions {
        eprintln!(
            "note: only {} of {} missions could be placed (free endpoints near the boundary at {} m, length ≥ {} of the shorter side)",
            missions.len(),
            opts.missions,
            opts.rule.altitude_m,
            opts.rule.min_length_fraction
        );
    }
    let rows_path = opts.out.join("missions.jsonl");
    let mut rows = read_rows(&rows_path)?;
    // Rows of missions beyond this run's count stay in the file but not in this summary.
    let mut beyond = Vec::new();
    rows.retain(|r| {
        let keep = r.mission < missions.len();
        if !keep {
            beyond.push(r.clone());
        }
        keep
    });
    for r in &rows {
        let m = &missions[r.mission];
        if r.start != m.start || r.goal != m.goal {
            return Err(Error::bad_file(
                &rows_path,
                format!(
                    "mission {} runs {:?} → {:?} but this evaluation samples {:?} → {:?} for it",
                    r.mission, r.start, r.goal, m.start, m.goal
                ),
                "use a new --out folder, or delete this one to start over",
            ));
        }
    }
    if !opts.replan.is_empty() && !resuming {
        eprintln!(
            "note: --replan: {} holds no evaluation yet, so every method is planned",
            opts.out.display()
        );
    } else if !opts.replan.is_empty() {
        // Dropped from the file too, before any new row is appended: an interrupted replan
        // resumes as a run whose missions lack those methods' rows.
        let before = rows.len() + beyond.len();
        rows.retain(|r| !opts.replan.contains(&r.method));
        beyond.retain(|r| !opts.replan.contains(&r.method));
        if rows.len() + beyond.len() < before {
            write_rows(&rows_path, rows.iter().chain(&beyond))?;
        }
        if opts.replan.contains(&Method::Ours) {
            // Rewritten by predict_ours for the prediction ours now plans in.
            let info = opts.out.join("prediction.json");
            if info.exists() {
                std::fs::remove_file(&info).map_err(|e| Error::io(&info, e))?;
            }
        }
    }
    // The methods each mission still lacks (a row per mission and method; a duplicate, which
    // only an edited file has, is dropped).
    let mut have: BTreeMap<usize, BTreeSet<Method>> = BTreeMap::new();
    rows.retain(|r| have.entry(r.mission).or_default().insert(r.method));
    let pending: Vec<Task> = missions
        .iter()
        .filter_map(|m| {
            let done = have.get(&m.index);
            let methods: Vec<Method> = spec
                .methods
                .iter()
                .copied()
                .filter(|x| done.is_none_or(|d| !d.contains(x)))
                .collect();
            (!methods.is_empty()).then_some(Task {
                mission: *m,
                methods,
            })
        })
        .collect();
    if spec.methods.contains(&Method::Ours) {
        predict_ours(spec, opts, &missions)?;
    }
    if !pending.is_empty() {
        drop(setup);
        let done = run_pending(spec, opts, &pending, &rows_path)?;
        rows.extend(done);
    }
    rows.sort_by_key(|r| (r.mission, r.method));
    beyond.sort_by_key(|r| (r.mission, r.method));
    // Rewrite in mission order (resumed runs append out of order otherwise).
    write_rows(&rows_path, rows.iter().chain(&beyond))?;
    Ok((missions, rows))
}

/// Replace missions.jsonl by `rows`, atomically.
fn write_rows<'a>(path: &Path, rows: impl Iterator<Item = &'a Row>) -> Result<()> {
    let mut text = String::new();
    for r in rows {
        text.push_str(&serde_json::to_string(r).expect("rows serialize"));
        text.push('\n');
    }
    crate::io::write_atomic(path, text.as_bytes())
}

fn run_pending(
    spec: &EvalSpec,
    opts: &EvalOptions,
    pending: &[Task],
    rows_path: &Path,
) -> Result<Vec<Row>> {
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(pending.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "eval [{bar:30}] {pos}/{len} missions, {elapsed} elapsed, ETA {eta}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let workers = opts.workers.clamp(1, pending.len());
    let queue = Mutex::new(
        pending
            .iter()
            .cloned()
            .collect::<std::collections::VecDeque<_>>(),
    );
    let (tx, rx) = mpsc::channel::<Result<Vec<Row>>>();
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(rows_path)
        .map_err(|e| Error::io(rows_path, e))?;
    let mut out = Vec::new();
    std::thread::scope(|s| -> Result<()> {
        for _ in 0..workers {
            let tx = tx.clone();
            let queue = &queue;
            s.spawn(move || {
                let mut w = match Worker::spawn(spec) {
                    Ok(w) => w,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                loop {
                    let next = queue.lock().expect("queue").pop_front();
                    let Some(m) = next else { break };
                    let r = w.plan(&m);
                    let stop = r.is_err();
                    if tx.send(r).is_err() || stop {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for r in rx {
            match r {
                Ok(rows) => {
                    for row in &rows {
                        let line = serde_json::to_string(row).expect("rows serialize");
                        writeln!(file, "{line}").map_err(|e| Error::io(rows_path, e))?;
                    }
                    file.flush().map_err(|e| Error::io(rows_path, e))?;
                    out.extend(rows);
                    bar.inc(1);
                }
                Err(e) => {
                    // Stop handing out work; the finished missions are saved for a resume.
                    queue.lock().expect("queue").clear();
                    bar.abandon();
                    return Err(e);
                }
            }
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    Ok(out)
}

/// The full-field prediction `ours` plans in when it plans in one (`spec.ours_field`, once
/// per evaluation, skipped when present), and the inference time of the full field and of the
/// corridor predictions of the first few missions at this run's corridor width, recorded in
/// OUT/prediction.json.
fn predict_ours(spec: &EvalSpec, opts: &EvalOptions, missions: &[Mission]) -> Result<()> {
    use crate::predict::{self, Options, Region, corridor::Corridor};
    let info_path = opts.out.join("prediction.json");
    if info_path.exists() && spec.ours_field.as_ref().is_none_or(|f| f.exists()) {
        return Ok(());
    }
    let params = crate::features::FeatureParams::default();
    let (c, _) = crate::city::load(&spec.city, None, params.dz_m)?;
    let model = predict::load_model(&spec.model)?;
    let t = std::time::Instant::now();
    let full = predict::predict(&c, &spec.wind, &model, &params, &Options::new(Region::Full))?;
    let full_s = t.elapsed().as_secs_f64();
    if let Some(field) = &spec.ours_field {
        crate::cli::predict::save(field, &full, &spec.wind, &spec.model, &Region::Full)?;
    }
    let mut corridor = serde_json::Value::Null;
    if let Some(r) = spec.corridor {
        let cfg = crate::planner::PlannerConfig::default();
        let (mut secs, mut patches) = (Vec::new(), Vec::new());
        for m in missions.iter().take(CORRIDOR_TIMING_MISSIONS) {
            let region =
                Region::Corridor(Corridor::new(m.start, m.goal, r, [cfg.z_min, cfg.z_max])?);
            let t = std::time::Instant::now();
            let p = predict::predict(&c, &spec.wind, &model, &params, &Options::new(region))?;
            secs.push(t.elapsed().as_secs_f64());
            patches.push(p.patches_run);
        }
        let n = secs.len().max(1) as f64;
        corridor = serde_json::json!({
            "r": r,
            "missions_timed": secs.len(),
            "mean_s": secs.iter().sum::<f64>() / n,
            "mean_patches": patches.iter().sum::<usize>() as f64 / n,
            "seconds": secs,
            "patches": patches,
        });
    }
    let info = serde_json::json!({
        "model": spec.model,
        "threads": rayon::current_num_threads(),
        "full": {"seconds": full_s, "patches": full.patches_run, "timings": full.timings},
        "corridor": corridor,
        "ours_planned_in": if spec.ours_field.is_some() { "the full-field prediction" } else { "each mission's corridor prediction" },
    });
    let text = serde_json::to_string_pretty(&info).expect("json");
    crate::io::write_atomic(&info_path, text.as_bytes())
}

/// Missions whose corridor prediction is timed for prediction.json.
const CORRIDOR_TIMING_MISSIONS: usize = 5;
