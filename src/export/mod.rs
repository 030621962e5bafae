//! Interchange with other tools. [`vtk`]: VTK XML files (ImageData `.vti`, PolyData `.vtp`) for
//! ParaView and VisIt: wind fields, building occupancy and surfaces, planned trajectories.
//! [`plan`]: a plan's trajectory as CSV, GeoJSON and a QGroundControl mission.

pub mod plan;
pub mod vtk;
