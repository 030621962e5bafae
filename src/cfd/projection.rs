//! Pressure projection (Chorin 1968; on the MAC grid as in Bridson, "Fluid Simulation for
//! Computer Graphics", ch. 5): solve −∇²φ = −∇·u* for φ = p·Δt/ρ and set u = u* − ∇φ on every
//! face the pressure acts on (open interior faces and outflow faces, against φ = 0 outside).
//! The solve stops when the divergence left in every fluid cell is below the tolerance.

use super::mac::{Comp, MacGrid, Role, Velocity};
use super::poisson::{Poisson, SolveStats};
use crate::error::Result;
use rayon::prelude::*;

pub struct Projection {
    pub poisson: Poisson,
    /// φ of the last solve, the next solve's initial guess.
    pub phi: Vec<f64>,
    rhs: Vec<f64>,
}

/// ∇·u in every fluid cell (0 elsewhere), 1/s.
pub fn divergence(g: &MacGrid, vel: &Velocity, out: &mut [f64]) {
    let (nx, ny) = (g.nx, g.ny);
    out.par_chunks_mut(nx * ny)
        .enumerate()
        .for_each(|(k, plane)| {
            for j in 0..ny {
                for i in 0..nx {
                    plane[j * nx + i] = if g.fluid[g.cell(k, j, i)] {
                        (vel.u[g.idx(Comp::U, k, j, i + 1)] - vel.u[g.idx(Comp::U, k, j, i)]) / g.dx
                            + (vel.v[g.idx(Comp::V, k, j + 1, i)] - vel.v[g.idx(Comp::V, k, j, i)])
                                / g.dy
                            + (vel.w[g.idx(Comp::W, k + 1, j, i)] - vel.w[g.idx(Comp::W, k, j, i)])
                                / g.dz
                    } else {
                        0.0
                    };
                }
            }
        });
}

/// max |∇·u| over fluid cells, 1/s.
pub fn max_divergence(g: &MacGrid, vel: &Velocity) -> f64 {
    let mut d = vec![0.0; g.n_cells()];
    divergence(g, vel, &mut d);
    super::poisson::max_abs(&d)
}

impl Projection {
    pub fn new(g: &MacGrid) -> Self {
        Projection {
            poisson: Poisson::new(g),
            phi: vec![0.0; g.n_cells()],
            rhs: vec![0.0; g.n_cells()],
        }
    }

    /// Make `vel` divergence-free to `tol_div` (1/s, max over fluid cells).
    pub fn project(&mut self, g: &MacGrid, vel: &mut Velocity, tol_div: f64) -> Result<SolveStats> {
        divergence(g, vel, &mut self.rhs);
        self.rhs.par_iter_mut().for_each(|b| *b = -*b);
        let stats = self.poisson.solve(&self.rhs, &mut self.phi, tol_div)?;
        self.correct(g, vel);
        Ok(stats)
    }

    /// u −= ∇φ on the faces the pressure acts on.
    fn correct(&self, g: &MacGrid, vel: &mut Velocity) {
        let phi = &self.phi;
        let cell = |k: usize, j: usize, i: usize| phi[g.cell(k, j, i)];
        for c in Comp::ALL {
            let [ni, nj, _] = g.dims(c);
            let h = g.spacing()[c.axis()];
            let roles = g.roles(c);
            vel.comp_mut(c)
                .par_chunks_mut(ni * nj)
                .enumerate()
                .for_each(|(k, plane)| {
                    for j in 0..nj {
                        for i in 0..ni {
                            let n = (k * nj + j) * ni + i;
                            let role = roles[n];
                            if !matches!(role, Role::Open | Role::Outflow) {
                                continue;
                            }
                            // Cells behind (−) and ahead (+) of the face along its axis; outside
                            // the domain the ghost value −φ puts φ = 0 on the face.
                            let (lo, hi) = match c {
                                Comp::U => (
                                    (i > 0).then(|| cell(k, j, i - 1)),
                                    (i < g.nx).then(|| cell(k, j, i)),
                                ),
                                Comp::V => (
                                    (j > 0).then(|| cell(k, j - 1, i)),
                                    (j < g.ny).then(|| cell(k, j, i)),
                                ),
                                Comp::W => (
                                    (k > 0).then(|| cell(k - 1, j, i)),
                                    (k < g.nz).then(|| cell(k, j, i)),
                                ),
                            };
                            let (a, b) = match (lo, hi) {
                                (Some(a), Some(b)) => (a, b),
                                (None, Some(b)) => (-b, b),
                                (Some(a), None) => (a, -a),
                                (None, None) => continue,
                            };
                            plane[j * ni + i] -= (b - a) / h;
                        }
                    }
                });
        }
    }
}
