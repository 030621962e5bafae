//! geowind: energy-efficient UAV flight planning through cities with building-resolved wind
//! predicted by a neural operator. Modules follow the pipeline:
//!
//! - [`io`]: `.npy` arrays and JSON sidecars; [`grid`], [`wind`]: the shared conventions.
//! - [`city`]: building geometry: loading, synthetic cities, voxels, rotation into the wind frame.
//! - [`features`]: occupancy, SDF and MDDF, the model's input.
//! - [`cfd`]: the LES that makes ground-truth wind fields and training labels.
//! - [`cli`]: the `geowind` command line.

pub mod cfd;
pub mod city;
pub mod cli;
pub mod error;
pub mod features;
pub mod grid;
pub mod io;
pub mod memory;
pub mod wind;

pub use error::{Error, Result};
