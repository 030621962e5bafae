//! `geowind dataset build`: the wind model's training set (docs/dataset.md).

use crate::dataset::{self, BuildOptions, config::DatasetConfig};
use crate::error::Result;
use clap::{Args, Subcommand};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum DatasetCmd {
    /// Build (or continue building) the training set of the wind model.
    Build(BuildArgs),
}

#[derive(Args, Debug)]
#[command(long_about = "Build the wind model's training set, city by city.\n\n\
For every city listed in the [dataset] table of the config: generate it with the synthetic \
city generator, simulate its wind with `geowind cfd` at the reference inflow (4 m/s from 270°), \
compute its features, and write OUT/cities/NAME/{city,cfd,features,target,fluid}.npy and \
done.json. OUT/manifest.json lists the finished cities (rewritten after each), OUT/profile.json \
holds the height-only profile baseline of the training cities.\n\n\
Resumable: finished cities are skipped, an interrupted CFD continues from its checkpoint, so \
rerunning the same command after an interruption continues where it stopped. Deterministic: the \
same config gives the same files. Layout and runtimes: docs/dataset.md.")]
pub struct BuildArgs {
    /// Config with a [dataset] table (other tables are ignored).
    #[arg(long, value_name = "FILE", default_value = "configs/train.toml")]
    pub config: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Build only the first N cities of the list.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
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

pub fn run(c: DatasetCmd) -> Result<()> {
    match c {
        DatasetCmd::Build(a) => {
            let cfg = DatasetConfig::load(&a.config)?;
            if a.jobs == 0 {
                return Err(crate::error::Error::bad_arg(
                    "--jobs",
                    "must be at least 1",
                    "give the number of cities to build at the same time, e.g. --jobs 2",
                ));
            }
            let opts = BuildOptions {
                out: a.out,
                progress: !a.quiet && a.jobs == 1 && std::io::stderr().is_terminal(),
                limit: a.limit,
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
