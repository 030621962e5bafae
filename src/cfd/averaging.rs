//! The time mean of the cell-centre velocity, accumulated after spin-up, and its convergence
//! test: averaging goes on in windows until the running mean changes by less than a tolerance
//! (relative L2 over fluid cells) from one window to the next.

use super::mac::{MacGrid, Velocity};
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq)]
pub struct Averager {
    /// Σ over samples of (u, v, w) at cell centres, interleaved per cell.
    pub sum: Vec<f64>,
    pub samples: u64,
    /// Running mean at the end of the previous window.
    pub previous: Option<Vec<f64>>,
    /// Relative change of the running mean at the end of each window after the first.
    pub changes: Vec<f64>,
}

impl Averager {
    pub fn new(g: &MacGrid) -> Self {
        Averager {
            sum: vec![0.0; 3 * g.n_cells()],
            samples: 0,
            previous: None,
            changes: Vec::new(),
        }
    }

    pub fn add(&mut self, g: &MacGrid, vel: &Velocity) {
        let (nx, ny) = (g.nx, g.ny);
        self.sum
            .par_chunks_mut(3 * nx * ny)
            .enumerate()
            .for_each(|(k, plane)| {
                for j in 0..ny {
                    for i in 0..nx {
                        if g.fluid[g.cell(k, j, i)] {
                            let c = vel.at_centre(g, k, j, i);
                            let o = 3 * (j * nx + i);
                            plane[o] += c[0];
                            plane[o + 1] += c[1];
                            plane[o + 2] += c[2];
                        }
                    }
                }
            });
        self.samples += 1;
    }

    pub fn mean(&self) -> Vec<f64> {
        let inv = 1.0 / self.samples.max(1) as f64;
        self.sum.par_iter().map(|s| s * inv).collect()
    }

    /// Close a window: the relative change of the running mean since the last window
    /// (None for the first window).
    pub fn close_window(&mut self) -> Option<f64> {
        let mean = self.mean();
        let change = self.previous.as_ref().map(|prev| {
            let diff: Vec<f64> = mean.iter().zip(prev).map(|(a, b)| a - b).collect();
            let num = super::poisson::dot(&diff, &diff);
            let den = super::poisson::dot(&mean, &mean);
            if den > 0.0 { (num / den).sqrt() } else { 0.0 }
        });
        if let Some(c) = change {
            self.changes.push(c);
        }
        self.previous = Some(mean);
        change
    }
}
