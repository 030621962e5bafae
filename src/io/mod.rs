//! File formats geowind reads and writes: numpy `.npy` arrays and their JSON sidecars.

pub mod npy;
pub mod sidecar;
