//! The uniform cell-centred grid every field lives on (DESIGN.md §1): x east, y north, z up,
//! metres; cell (k, j, i) has its centre at origin + ((i+½)dx, (j+½)dy, (k+½)dz); arrays C-order
//! `[nz][ny][nx]`.

use serde::{Deserialize, Serialize};

/// Default horizontal spacing, metres (the paper's CFD resolution).
pub const DEFAULT_DX: f64 = 4.0;
/// Default vertical spacing, metres.
pub const DEFAULT_DZ: f64 = 1.5;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid3 {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    pub dx: f64,
    pub dy: f64,
    pub dz: f64,
    /// South-west ground corner of the grid in the city frame, metres.
    pub origin: [f64; 3],
}

impl Grid3 {
    pub fn len(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat C-order index of cell (k, j, i).
    #[inline]
    pub fn idx(&self, k: usize, j: usize, i: usize) -> usize {
        (k * self.ny + j) * self.nx + i
    }

    /// Centre of cell (k, j, i) in the city frame, metres.
    #[inline]
    pub fn centre(&self, k: usize, j: usize, i: usize) -> [f64; 3] {
        [
            self.origin[0] + (i as f64 + 0.5) * self.dx,
            self.origin[1] + (j as f64 + 0.5) * self.dy,
            self.origin[2] + (k as f64 + 0.5) * self.dz,
        ]
    }

    /// Physical extent (x, y, z) in metres.
    pub fn extent(&self) -> [f64; 3] {
        [
            self.nx as f64 * self.dx,
            self.ny as f64 * self.dy,
            self.nz as f64 * self.dz,
        ]
    }
}
