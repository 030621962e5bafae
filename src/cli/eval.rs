//! `geowind eval`: plan sampled missions with every method and fly them through the CFD wind.

use crate::error::{Error, Result};
use crate::eval::missions::SamplingRule;
use crate::eval::run::{EvalSpec, Method, OursWind};
use crate::eval::{self, EvalOptions, summary};
use crate::wind::Wind;
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(
    long_about = "The paper's decision-level evaluation (DESIGN.md §8).\n\n\
Samples missions (start and goal in free space near the horizontal domain boundary at 75 m, \
missions shorter than half the shorter side dropped; seeded), plans each with every method on \
the same warm starts (gt: the CFD field, ours: the model's predicted field, profile: the model's height-only \
profile, agnostic: zero wind), flies every chosen trajectory through the CFD field with the same nodes and Δt, and \
groups the missions by the relative wind angle ψ (tail |ψ| ≤ 45°, head |ψ − 180°| ≤ 45°, cross).\n\n\
Writes OUT/missions.jsonl (one line per mission × method), OUT/summary.md and OUT/summary.csv \
(Wh/km per regime and method, overhead vs gt, saving vs agnostic, share of the gt saving, flight \
statistics, failures) and OUT/run.json (the inputs). Resumable: rerun the same command and the \
missions already in missions.jsonl are skipped. Missions run in parallel in worker processes.\n\n\
Protocol and formats: docs/eval.md."
)]
pub struct EvalArgs {
    /// City height map (.npy), as for `plan`.
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// CFD field of the city at --wind (.npy (nz, ny, nx, 3) + sidecar), the ground truth; a
    /// field whose sidecar records another wind is refused.
    #[arg(long, value_name = "F_cfd.npy")]
    pub cfd: PathBuf,
    /// Background wind SPEED,DIR (m/s at 10 m, degrees the wind comes from).
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Number of missions.
    #[arg(long, value_name = "N", default_value_t = 256)]
    pub missions: usize,
    /// Warm starts per mission and method (the same for every method).
    #[arg(long, value_name = "R", default_value_t = 10)]
    pub inits: usize,
    /// Corridor width ratio r (RRT and optimizer kept in the corridor of width r·d_sg), or
    /// "full" for the whole domain.
    #[arg(long, value_name = "R|full", default_value = "0.2")]
    pub corridor: String,
    /// Methods, comma-separated: gt (the CFD), ours (the model's prediction), profile (the
    /// model's profile.json, else the power law), agnostic (zero wind).
    #[arg(long, value_name = "LIST", default_value = "gt,ours,profile,agnostic")]
    pub methods: String,
    /// Which prediction ours plans each mission in: "corridor", the mission's own corridor
    /// prediction at --corridor r, made at mission time as `geowind plan` makes it (one
    /// prediction per mission, its time in missions.jsonl's predict_s); or "full", one
    /// full-field prediction for every mission (faster; how evaluations before 25 Dec 2026
    /// ran). With --corridor full, ours plans in the full field either way.
    #[arg(long, value_name = "corridor|full", default_value = "corridor", value_parser = ["corridor", "full"])]
    pub ours_wind: String,
    /// Methods to plan again in the existing evaluation in --out, comma-separated: their rows
    /// are dropped and planned anew with this command's settings, the other methods' rows are
    /// kept (a method's row does not depend on the others'). With ours in the list,
    /// --ours-wind may differ from the recorded run (e.g. move an evaluation that planned ours
    /// in the full field to corridor predictions); with ours and profile, --model may too.
    /// Interrupted, it resumes as a plain rerun without --replan.
    #[arg(long, value_name = "LIST")]
    pub replan: Option<String>,
    /// Model folder for ours and profile.
    #[arg(long, value_name = "DIR", default_value_os_t = crate::predict::default_model_dir())]
    pub model: PathBuf,
    /// Seed of the mission sampler and the warm starts.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Worker processes (default: --threads, else all cores).
    #[arg(long, value_name = "N")]
    pub workers: Option<usize>,
    /// Planner settings (TOML), default configs/planner.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Vehicle parameters (TOML), default configs/vehicle.toml.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: EvalArgs, threads: Option<usize>) -> Result<()> {
    let wind = Wind::parse("--wind", &a.wind)?;
    let methods = Method::parse("--methods", &a.methods)?;
    let corridor = match a.corridor.as_str() {
        "full" | "none" => None,
        s => {
            let r: f64 = s.parse().map_err(|_| {
                Error::bad_arg(
                    "--corridor",
                    format!("'{s}' is neither a width ratio nor \"full\""),
                    "give e.g. --corridor 0.2, or --corridor full for the whole domain",
                )
            })?;
            Some(crate::predict::corridor::check_ratio(r)?)
        }
    };
    if a.missions == 0 || a.inits == 0 {
        return Err(Error::bad_arg(
            if a.missions == 0 {
                "--missions"
            } else {
                "--inits"
            },
            "0 is not enough",
            "give at least 1",
        ));
    }
    let replan = match &a.replan {
        Some(list) => Method::parse("--replan", list)?,
        None => Vec::new(),
    };
    if let Some(m) = replan.iter().find(|m| !methods.contains(m)) {
        return Err(Error::bad_arg(
            "--replan",
            format!("'{}' is not one of this evaluation's --methods", m.name()),
            "replan only methods listed in --methods",
        ));
    }
    crate::io::sidecar::require_field_wind("--cfd", &a.cfd, &wind)?;
    // Without a corridor there is only the full field to plan in (and run.json says so).
    let ours_wind = match a.ours_wind.as_str() {
        "corridor" if corridor.is_some() => OursWind::Corridor,
        _ => OursWind::Full,
    };
    let spec = EvalSpec {
        city: a.city,
        cfd: a.cfd,
        wind,
        methods: methods.clone(),
        inits: a.inits,
        corridor,
        seed: a.seed,
        config: a.config,
        vehicle: a.vehicle,
        ours_field: (methods.contains(&Method::Ours) && ours_wind == OursWind::Full)
            .then(|| a.out.join("ours_full.npy")),
        ours_wind,
        model: a.model,
    };
    let planner = match &spec.config {
        Some(p) => crate::planner::PlannerConfig::load(p)?,
        None => crate::planner::PlannerConfig::default(),
    };
    let workers = a
        .workers
        .or(threads)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = EvalOptions {
        out: a.out.clone(),
        missions: a.missions,
        workers,
        rule: SamplingRule {
            altitude_m: 75.0,
            edge_inset_m: 20.0,
            min_length_fraction: 0.5,
            clearance_m: planner.clearance + 2.0,
        },
        progress: !a.quiet && std::io::stderr().is_terminal(),
        replan,
    };
    let t = std::time::Instant::now();
    let (missions, rows) = eval::evaluate(&spec, &opts)?;
    let s = summary::summarize(&rows, &methods);
    let title = format!(
        "Evaluation: {} at {} m/s from {}°, corridor {}; ours planned in {}",
        spec.city.display(),
        wind.speed,
        wind.dir_deg,
        corridor.map_or("full".to_string(), |r| format!("r = {r}")),
        if spec.ours_field.is_some() {
            "one full-field prediction"
        } else {
            "each mission's corridor prediction"
        }
    );
    let md = s.markdown(&title);
    let md_path = a.out.join("summary.md");
    crate::io::write_atomic(&md_path, md.as_bytes())?;
    crate::io::write_atomic(&a.out.join("summary.csv"), s.csv().as_bytes())?;
    println!("{md}");
    eprintln!(
        "eval: {} missions × {} methods in {:.1} s; wrote {}",
        missions.len(),
        methods.len(),
        t.elapsed().as_secs_f64(),
        md_path.display()
    );
    Ok(())
}
