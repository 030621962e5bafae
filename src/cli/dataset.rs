//! `geowind dataset build`: the wind model's training set (docs/dataset.md).

use crate::dataset::{self, BuildOptions, config::DatasetConfig};
use crate::error::Result;
use clap::{Args, Subcommand};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum DatasetCmd {
    // An attribute, not a doc comment: that would also reset BuildArgs' long_about.
    #[command(about = "Build (or continue building) the training set of the wind model")]
    Build(BuildArgs),
    /// Where a build stands: each city done, running (CFD step and phase) or not started, the
    /// share of the work done and the time left; builds nothing.
    Status(StatusArgs),
}

/// Which build: what `dataset build` and `dataset status` share.
#[derive(Args, Debug)]
pub struct Target {
    /// Config with a [dataset] table (other tables are ignored).
    #[arg(long, value_name = "FILE", default_value = "configs/train.toml")]
    pub config: PathBuf,
    /// The build's output folder (`build` creates it if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Only the first N cities of the list.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
}

#[derive(Args, Debug)]
pub struct StatusArgs {
    #[command(flatten)]
    pub target: Target,
    /// Cities the build runs at the same time, for the time left (as `dataset build --jobs`).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub jobs: usize,
}

#[derive(Args, Debug)]
#[command(long_about = "Build the wind model's training set, city by city.\n\n\
For every city listed in the [dataset] table of the config: generate it with the synthetic \
city generator, simulate its wind with `geowind cfd` at the reference inflow (4 m/s from 270°), \
compute its features, and write OUT/cities/NAME/{city,cfd,features,target,fluid}.npy and \
done.json. OUT/manifest.json lists the finished cities (rewritten after each), OUT/profile.json \
holds the height-only profile baseline of the training cities.\n\n\
Resumable: finished cities are skipped, an interrupted CFD continues from its checkpoint, so \
rerunning the same command after an interruption continues where it stopped. One build per \
folder: a running build holds OUT/build.lock (its process id), and a second build on the same \
folder is refused. Deterministic: the same config gives the same files. Layout and runtimes: docs/dataset.md.")]
pub struct BuildArgs {
    #[command(flatten)]
    pub target: Target,
    /// Also write the profile baseline to this file, e.g. data/models/default/profile.json.
    #[arg(long, value_name = "FILE")]
    pub profile_out: Option<PathBuf>,
    /// Hide the CFD progress bars (the one-line city progress still prints).
    #[arg(long)]
    pub quiet: bool,
    /// Cities to build at the same time, each on --threads / N worker threads (at least one).
    /// Two 1-thread cities give more cities per hour than one 2-thread city; the files are the
    /// same either way. Progress bars are hidden when N > 1.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub jobs: usize,
}

fn check_jobs(jobs: usize) -> Result<()> {
    if jobs == 0 {
        return Err(crate::error::Error::bad_arg(
            "--jobs",
            "must be at least 1",
            "give the number of cities to build at the same time, e.g. --jobs 2",
        ));
    }
    Ok(())
}

pub fn run(c: DatasetCmd) -> Result<()> {
    match c {
        DatasetCmd::Status(a) => {
            let t = a.target;
            let cfg = DatasetConfig::load(&t.config)?;
            check_jobs(a.jobs)?;
            if !t.out.is_dir() {
                return Err(crate::error::Error::bad_arg(
                    "--out",
                    format!("{} is not a folder", t.out.display()),
                    "give the folder `geowind dataset build --out` writes to, e.g. --out out/dataset",
                ));
            }
            let st = dataset::status(&cfg, &t.out, t.limit, dataset::threads_per_job(a.jobs))?;
            print!("{}", status_report(&st, a.jobs));
            Ok(())
        }
        DatasetCmd::Build(a) => {
            let cfg = DatasetConfig::load(&a.target.config)?;
            check_jobs(a.jobs)?;
            let opts = BuildOptions {
                out: a.target.out,
                progress: !a.quiet && a.jobs == 1 && std::io::stderr().is_terminal(),
                limit: a.target.limit,
                profile_out: a.profile_out,
                jobs: a.jobs,
            };
            let done = dataset::build(&cfg, &opts)?;
            println!(
                "{} of {} cities built in {}",
                done.len(),
                opts.limit.unwrap_or(cfg.cities.len()).min(cfg.cities.len()),
                opts.out.display()
            );
            Ok(())
        }
    }
}

/// The status as a table and a summary line.
fn status_report(st: &dataset::Status, jobs: usize) -> String {
    use dataset::{CityState, human_duration};
    let mut out = String::new();
    out.push_str(&format!(
        "{:<32} {:<5} {:<16} state\n",
        "city", "split", "CFD grid"
    ));
    for c in &st.cities {
        let [nx, ny, nz] = c.dims;
        let state = match &c.state {
            CityState::Done { wall_s, cfd_wall_s } => format!(
                "done in {} (CFD {})",
                human_duration(*wall_s),
                human_duration(*cfd_wall_s)
            ),
            CityState::CfdDone => "CFD done, features and arrays next".into(),
            CityState::Running { step, phase, sim_s } => format!(
                "CFD step {step}, {phase}: {sim_s:.0} of at least {:.0} simulated s ({:.0} %)",
                c.min_sim_s,
                100.0 * c.fraction_done()
            ),
            CityState::NotStarted => "not started".into(),
        };
        out.push_str(&format!(
            "{:<32} {:<5} {:<16} {state}\n",
            c.name,
            c.split,
            format!("{nx}×{ny}×{nz}")
        ));
    }
    let done = st
        .cities
        .iter()
        .filter(|c| matches!(c.state, CityState::Done { .. }))
        .count();
    let basis = match st.rate.basis {
        dataset::RateBasis::StepLogs { cities, overrun } => format!(
            "the median step times of {cities} CFD log(s), and {overrun:.2}× the minimum \
             schedule's steps as the finished cities took"
        ),
        dataset::RateBasis::Prior => "assumed: no CFD has logged enough steps yet".into(),
    };
    out.push_str(&format!(
        "{done} of {} cities done; {:.0} % of the CFD work (cells × steps of the minimum \
         schedules); about {} left with {jobs} job(s) at {:.2e} cell-updates/s per job ({basis})\n",
        st.cities.len(),
        100.0 * st.work_done() / st.total_work().max(f64::MIN_POSITIVE),
        human_duration(st.seconds_left(jobs)),
        st.rate.per_job,
    ));
    out
}
