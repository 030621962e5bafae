//! Building-resolved urban wind: a large-eddy simulation of incompressible flow on a staggered
//! grid with buildings as solid voxels. It produces the ground-truth fields and the neural
//! operator's training labels. Method, parameters and sources: docs/cfd.md.
//!
//! - [`mac`]: the staggered grid, face roles and velocity storage.
//! - [`boundary`]: inflow/outflow/symmetry sides for any wind direction, perturbations, mass balance.
//! - [`interp`], [`advection`]: monotone cubic semi-Lagrangian advection.
//! - [`les`]: Smagorinsky eddy viscosity, diffusion and the log-law wall stress.
//! - [`poisson`], [`projection`]: multigrid-preconditioned CG pressure projection.
//! - [`solver`]: one time step; [`averaging`]: the converged time mean.
//! - [`checkpoint`]: resumable state; [`run`]: spin-up, averaging, output; [`precursor`]: the
//!   coarse-grid spin-up a run starts from.
//! - [`defaults`]: the default parameters of `configs/cfd.toml`.
//! - [`validate`]: yaw-symmetry and speed-similarity comparisons of finished fields.
//! - [`profile`]: a prescribed (measured) inflow profile; [`measured`]: validation cases against
//!   wind-tunnel data (AIJ Case A), hit rates and figures.

/// Version of the solver's numerics. Bump it with any change that alters results (a refactor
/// that stays bit-identical keeps it): the training-set builder records it and refuses to mix
/// labels of different versions, and every CFD sidecar carries it.
/// 1: the first solver; 2: a 40 m open-ground margin around the city; 3: backflow prevention
/// on outflow faces; 4: the advected value read with the clamped Catmull–Rom cubic instead of
/// the monotone cubic (`solver::Interpolant`); 5: the pressure solve's multigrid
/// preconditioner in f32 (CG and its stopping test stay f64: same tolerance, different bits).
pub const SOLVER_VERSION: u32 = 5;

/// The oldest solver version whose fields this one reproduces within float noise, so that
/// training labels and cached reference fields of versions `LABEL_VERSION..=SOLVER_VERSION`
/// may be used together. Version 5 reproduces version 4's CI-city field (same seed) to
/// ε_vec < 1e-6 (docs/cfd.md, "Pressure projection"); set it to SOLVER_VERSION with any change
/// that moves fields by more.
pub const LABEL_VERSION: u32 = 4;

/// Largest CFL number accepted from the command line or a dataset config (docs/cfd.md,
/// "Equations and time step": the default is 1.5, 3 was measured and not kept).
/// Semi-Lagrangian advection stays stable at any CFL, so nothing else would stop a run whose
/// spin-up and averaging windows are a handful of giant steps from "converging".
pub const MAX_CFL: f64 = 5.0;

pub mod advection;
pub mod averaging;
pub mod boundary;
pub mod checkpoint;
pub mod defaults;
pub mod interp;
pub mod les;
pub mod mac;
pub mod measured;
pub mod measured_array;
pub mod measured_case;
pub mod measured_cube;
pub mod measured_figures;
pub mod poisson;
pub mod precursor;
pub mod profile;
pub mod projection;
pub mod run;
pub mod solver;
pub mod validate;

#[cfg(test)]
mod tests;
