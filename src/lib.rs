//! geowind: energy-efficient UAV flight planning through cities with building-resolved wind
//! predicted by a neural operator. Modules follow the pipeline:
//!
//! - [`io`]: `.npy` arrays and JSON sidecars; [`grid`], [`wind`]: the shared conventions.
//! - [`city`]: building geometry: loading, synthetic cities, voxels, rotation into the wind frame.
//! - [`features`]: occupancy, SDF and MDDF, the model's input.
//! - [`cfd`]: the LES that makes ground-truth wind fields and training labels.
//! - [`fno`]: the Fourier neural operator that predicts wind on patches.
//! - [`energy`]: the multirotor power model and trapezoidal trajectory energy.
//! - [`windfield`]: planning wind fields and gridded scalars (SDF) with spatial derivatives.
//! - [`ipopt`]: a safe wrapper around the Ipopt NLP solver.
//! - [`planner`]: trapezoidal-collocation trajectory optimization of energy under wind.
//! - [`predict`]: mission-time wind: corridor patches of the FNO, blended, in the city frame.
//! - [`export`]: VTK files for ParaView (wind, buildings, trajectories); plan CSV, GeoJSON, QGC.
//! - [`render`]: PNG figures: top views, profiles, eval plots.
//! - [`cli`]: the `geowind` command line.

pub mod accuracy;
pub mod cfd;
pub mod city;
pub mod cli;
pub mod config;
pub mod dataset;
pub mod energy;
pub mod error;
pub mod eval;
pub mod export;
pub mod features;
pub mod fno;
pub mod grid;
pub mod io;
pub mod ipopt;
pub mod memory;
pub mod planner;
pub mod predict;
pub mod render;
pub mod wind;
pub mod windfield;

pub use error::{Error, Result};
