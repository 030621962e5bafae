//! The `geowind` command line: one subcommand per pipeline stage.

pub mod accuracy;
pub mod cfd;
pub mod cfd_validate;
pub mod city;
pub mod dataset;
pub mod eval;
pub mod export;
pub mod features;
pub mod model;
pub mod plan;
pub mod predict;
pub mod render;

use crate::error::{Error, Result};
use clap::{Parser, Subcommand};

/// A height band `LO,HI` in metres with LO < HI (`--band` of `accuracy` and `cfd-validate`).
pub(crate) fn parse_band(flag: &str, text: &str) -> Result<[f64; 2]> {
    let bad = || {
        Error::bad_arg(
            flag,
            format!("{text:?} is not LO,HI in metres with LO < HI"),
            format!("e.g. {flag} 30,120"),
        )
    };
    let parts: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad())?;
    match parts[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && lo < hi => Ok([lo, hi]),
        _ => Err(bad()),
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "geowind",
    version,
    about = "Energy-efficient UAV flight planning through cities with building-resolved wind",
    long_about = "geowind predicts the building-resolved 3D wind in a city from its building geometry \
and a background wind, and plans energy-efficient multirotor trajectories through it.\n\n\
Conventions: x east, y north, z up, metres; --wind SPEED,DIR gives the speed (m/s) at 10 m and the \
direction the wind comes FROM in degrees clockwise from north (270 = westerly, blowing toward +x)."
)]
pub struct Cli {
    /// Worker threads for parallel work (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
// Subcommands whose Args struct carries a long_about name their one-line about in an attribute,
// not a doc comment: a variant's doc comment also resets long_about, hiding the struct's.
pub enum Command {
    /// Make, inspect and convert city geometry.
    #[command(subcommand)]
    City(city::CityCmd),
    #[command(
        about = "Compute geometry features (occupancy, SDF, MDDF) in the reference-wind frame"
    )]
    Features(features::FeaturesArgs),
    /// Inspect, run and time the wind model (Fourier neural operator).
    #[command(subcommand)]
    Model(model::ModelCmd),
    #[command(
        about = "Predict the building-resolved wind for a mission corridor or the whole city (FNO)"
    )]
    Predict(predict::PredictArgs),
    #[command(about = "Plan a minimum-energy trajectory from start to goal under a planning wind")]
    Plan(plan::PlanArgs),
    /// Internal: run some of `plan`'s warm starts (job as JSON on stdin, reply on stdout).
    #[command(hide = true)]
    PlanWorker,
    #[command(about = "Simulate the building-resolved mean wind of a city (LES), the ground truth")]
    Cfd(cfd::CfdArgs),
    #[command(
        about = "Score predicted wind (ours, profile, zero) against a CFD field: relative L2 errors"
    )]
    Accuracy(accuracy::AccuracyArgs),
    #[command(
        about = "Evaluate planning methods on sampled missions under the CFD wind (the paper's tables)"
    )]
    Eval(eval::EvalArgs),
    /// Internal: plan missions for `eval` (spec, then one mission per line on stdin).
    #[command(hide = true)]
    EvalWorker,
    /// Build the wind model's training set (synthetic cities, CFD labels, features).
    #[command(subcommand)]
    Dataset(dataset::DatasetCmd),
    /// Export fields, buildings and plans for other tools (VTK for ParaView).
    #[command(subcommand)]
    Export(export::ExportCmd),
    /// Check CFD fields against each other: yaw symmetry, seed noise, speed similarity.
    #[command(subcommand)]
    CfdValidate(cfd_validate::CfdValidateCmd),
    /// Draw PNG figures: top views of wind and plans, altitude/speed profiles, eval plots.
    #[command(subcommand)]
    Render(render::RenderCmd),
}

/// Run the CLI; returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!(
                "error: --threads: 0 is not a thread count\n  fix: give --threads 1 or more, or leave it out to use all cores"
            );
            return 2;
        }
        // Only fails if a pool already exists, which cannot happen this early.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
    let result = match cli.command {
        Command::City(c) => city::run(c),
        Command::Features(a) => features::run(a),
        Command::Model(c) => model::run(c),
        Command::Predict(a) => predict::run(a),
        Command::Plan(a) => plan::run(a, cli.threads),
        Command::PlanWorker => plan::worker(),
        Command::Cfd(a) => cfd::run(a),
        Command::Dataset(c) => dataset::run(c),
        Command::Eval(a) => eval::run(a, cli.threads),
        Command::Accuracy(a) => accuracy::run(a),
        Command::EvalWorker => crate::eval::run::worker(),
        Command::Export(c) => export::run(c),
        Command::CfdValidate(c) => cfd_validate::run(c),
        Command::Render(c) => render::run(c),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// `geowind help CMD` shows the Args struct's long_about (a variant doc comment once hid it).
    #[test]
    fn subcommands_keep_their_long_help() {
        let cli = Cli::command();
        for (path, opening) in [
            (&["plan"][..], "Plan a minimum-energy multirotor trajectory"),
            (&["eval"], "The paper's decision-level evaluation"),
            (&["cfd"], "Simulate the wind through a city"),
            (&["predict"], "Predict the mean wind of a city"),
            (
                &["features"],
                "Compute the neural operator's input features",
            ),
            (&["accuracy"], "Compare predicted wind with a CFD field"),
            (&["dataset", "build"], "Build the wind model's training set"),
            (&["city", "synth"], "Generate a synthetic city"),
        ] {
            let mut cmd = &cli;
            for name in path {
                cmd = cmd.find_subcommand(name).unwrap();
            }
            let long = cmd.get_long_about().map(|s| s.to_string());
            assert!(
                long.as_deref().is_some_and(|s| s.starts_with(opening)),
                "{path:?}: long help {long:?}"
            );
            assert!(cmd.get_about().is_some(), "{path:?} has no one-line help");
        }
    }
}
