//! Interchange with other tools. [`vtk`]: VTK XML files (ImageData `.vti`, PolyData `.vtp`) for
//! ParaView and VisIt: wind fields, building occupancy and surfaces, planned trajectories.

pub mod vtk;
