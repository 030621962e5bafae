//! Semi-Lagrangian advection (Stam 1999, "Stable Fluids", SIGGRAPH): every face value is
//! replaced by the value found at the point the flow carried to it one step ago. The departure
//! point is traced back with the second-order midpoint rule (RK2) on trilinearly interpolated
//! velocity, and the advected component is read there with the monotone cubic of [`interp`],
//! which keeps the scheme unconditionally stable, free of new extrema and far less diffusive
//! than trilinear reading.
//!
//! Departure points outside the domain behind an inflow side take the inflow profile; elsewhere
//! they are clamped to the nearest samples (zero normal gradient: outflow, symmetry, top).
//! Advecting the outflow faces the same way realizes the convective outflow condition
//! ∂u/∂t + U·∇u = 0.

use super::boundary::{Inflow, SideKind};
use super::interp::{cubic_3d, linear_3d};
use super::mac::{Comp, EAST, MacGrid, NORTH, Role, SOUTH, Velocity, WEST};
use rayon::prelude::*;

/// Reads the staggered velocity at arbitrary points of the domain.
pub struct Sampler<'a> {
    pub grid: &'a MacGrid,
    pub vel: &'a Velocity,
    pub inflow: &'a Inflow,
}

impl Sampler<'_> {
    /// Whether `p` lies beyond an inflow side.
    #[inline(always)]
    fn is_beyond_inflow(&self, p: [f64; 3]) -> bool {
        let g = self.grid;
        let lx = g.nx as f64 * g.dx;
        let ly = g.ny as f64 * g.dy;
        let enters = |side: usize| g.sides[side] == SideKind::Inflow;
        (p[0] < 0.0 && enters(WEST))
            || (p[0] > lx && enters(EAST))
            || (p[1] < 0.0 && enters(SOUTH))
            || (p[1] > ly && enters(NORTH))
    }

    /// The inflow value if `p` lies beyond an inflow side, else None.
    #[inline(always)]
    fn beyond_inflow(&self, c: Comp, p: [f64; 3]) -> Option<f64> {
        self.is_beyond_inflow(p)
            .then(|| self.inflow.value_at(c, p[2]))
    }

    #[inline(always)]
    fn index_of(&self, c: Comp, p: [f64; 3]) -> [f64; 3] {
        let o = c.offset();
        let h = self.grid.spacing();
        [p[0] / h[0] - o[0], p[1] / h[1] - o[1], p[2] / h[2] - o[2]]
    }

    #[inline(always)]
    pub fn linear(&self, c: Comp, p: [f64; 3]) -> f64 {
        if let Some(v) = self.beyond_inflow(c, p) {
            return v;
        }
        let dims = self.grid.dims(c);
        let data = self.vel.comp(c);
        linear_3d(data, dims, self.index_of(c, p))
    }

    #[inline(always)]
    pub fn cubic(&self, c: Comp, p: [f64; 3]) -> f64 {
        if let Some(v) = self.beyond_inflow(c, p) {
            return v;
        }
        let dims = self.grid.dims(c);
        let data = self.vel.comp(c);
        cubic_3d(data, dims, self.index_of(c, p))
    }

    /// Trilinear velocity at `p`. Same values as `linear` per component; the inflow test,
    /// which does not depend on the component, is made once.
    #[inline(always)]
    pub fn velocity(&self, p: [f64; 3]) -> [f64; 3] {
        if self.is_beyond_inflow(p) {
            return Comp::ALL.map(|c| self.inflow.value_at(c, p[2]));
        }
        let g = self.grid;
        // p / h is the same for the three components (only the staggering offset differs):
        // divide once instead of three times; `index_of` computes the same p / h − offset.
        let h = g.spacing();
        let q = [p[0] / h[0], p[1] / h[1], p[2] / h[2]];
        Comp::ALL.map(|c| {
            let o = c.offset();
            let f = [q[0] - o[0], q[1] - o[1], q[2] - o[2]];
            linear_3d(self.vel.comp(c), g.dims(c), f)
        })
    }
}

/// Advect `old` by itself over `dt` into `out` (same shapes). Faces that are not open or
/// outflow keep their boundary value.
pub fn advect(g: &MacGrid, old: &Velocity, inflow: &Inflow, dt: f64, out: &mut Velocity) {
    let s = Sampler {
        grid: g,
        vel: old,
        inflow,
    };
    let h = g.spacing();
    for c in Comp::ALL {
        let [ni, nj, _] = g.dims(c);
        let o = c.offset();
        let roles = g.roles(c);
        let src = old.comp(c);
        out.comp_mut(c)
            .par_chunks_mut(ni * nj)
            .enumerate()
            .for_each(|(k, plane)| {
                for j in 0..nj {
                    for i in 0..ni {
                        let n = (k * nj + j) * ni + i;
                        let local = j * ni + i;
                        if !matches!(roles[n], Role::Open | Role::Outflow) {
                            plane[local] = src[n];
                            continue;
                        }
                        let p = [
                            (i as f64 + o[0]) * h[0],
                            (j as f64 + o[1]) * h[1],
                            (k as f64 + o[2]) * h[2],
                        ];
                        let v1 = s.velocity(p);
                        let mid = [
                            p[0] - 0.5 * dt * v1[0],
                            p[1] - 0.5 * dt * v1[1],
                            p[2] - 0.5 * dt * v1[2],
                        ];
                        let v2 = s.velocity(mid);
                        let back = [p[0] - dt * v2[0], p[1] - dt * v2[1], p[2] - dt * v2[2]];
                        plane[local] = s.cubic(c, back);
                    }
                }
            });
    }
}
