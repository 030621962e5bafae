//! Energy-optimal trajectory refinement by trapezoidal collocation (DESIGN.md §7; paper,
//! appendix "Energy-Aware Path Planning", eqs. app_planning_variables … app_planning_time_bounds).
//!
//! Variables: per node i = 0..N−1 the position x_i (m), ground velocity v_i (m/s) and
//! acceleration a_i (m/s²), plus one uniform step Δt (s): 9N + 1 in all, laid out node by node
//! as [x_i, v_i, a_i] and Δt last.
//!
//! Objective: the trapezoidal energy E = Σ ½ (P_i + P_{i+1}) Δt under the planning wind w_p
//! (see [`crate::energy`]), divided by a fixed reference energy so Ipopt sees O(1) numbers.
//!
//! Constraints, in row order:
//! - collocation x_{i+1} = x_i + ½ (v_i + v_{i+1}) Δt and v_{i+1} = v_i + ½ (a_i + a_{i+1}) Δt;
//! - if an SDF is given: SDF(x_i) ≥ d_clr at every node and at K_seg interior samples
//!   (1−α_k) x_i + α_k x_{i+1}, α_k = k/(K_seg+1), of every segment;
//! - ‖v_i − w_p(x_i)‖² / v_max² ≤ 1, ‖a_i‖² / a_max² ≤ 1, ‖T_i‖² / T_max² ≤ 1 (squared and
//!   normalized so they are smooth and O(1)).
//!
//! - with [`Endpoints::Balanced`] only: (|v_0|² − |v_{N−1}|²) / v_max² = 0.
//!
//! Variable bounds: x_0 = start and x_{N−1} = goal (fixed), the horizontal domain box and the
//! flight band for every position, |a_i,c| ≤ a_max per component, Δt_min ≤ Δt ≤ Δt_max; with
//! [`Endpoints::Balanced`] also a = 0 and v_z = 0 at both ends.
//! All first derivatives are exact (the wind's and the SDF's spatial derivatives come from
//! their interpolants); the Hessian is Ipopt's limited-memory approximation.

use crate::energy::Vehicle;
use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::ipopt::{self, Nlp, Options, Status};
use crate::windfield::{GridScalar, WindField};
use serde::Deserialize;
use std::path::Path;

/// The shipped defaults, embedded so the binary works from any directory.
pub const DEFAULT_PLANNER_TOML: &str = include_str!("../../configs/planner.toml");

/// Ipopt settings of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpoptSettings {
    pub tol: f64,
    pub max_iter: i32,
    pub acceptable_tol: f64,
}

/// What the trajectory may do at its two ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Endpoints {
    /// The paper's setting: endpoint velocities and accelerations free within the vehicle
    /// limits. The optimizer may then start fast and end slow, gaining kinetic energy
    /// ½ m (|v_0|² − |v_{N−1}|²) that no one paid for (about 2 % on a 1 km route).
    Free,
    /// No free energy at the ends: a_0 = a_{N−1} = 0, no vertical velocity at either end, and
    /// equal speeds |v_0| = |v_{N−1}|, as for a cruise segment entered and left in steady flight.
    Balanced,
}

/// Planner parameters (configs/planner.toml documents each).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub nodes: usize,
    pub segment_samples: usize,
    pub clearance: f64,
    pub z_min: f64,
    pub z_max: f64,
    pub v_max: f64,
    pub a_max: f64,
    pub t_max: f64,
    pub dt_min: f64,
    pub dt_max: f64,
    pub initial_speed: f64,
    pub endpoints: Endpoints,
    pub ipopt: IpoptSettings,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig::from_toml_str("", Path::new("configs/planner.toml"))
            .expect("the embedded configs/planner.toml is valid")
    }
}

impl PlannerConfig {
    /// The shipped defaults with the keys of a user TOML text laid over them; `origin` names
    /// the user file in error messages.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let c: PlannerConfig =
            crate::config::overlay(DEFAULT_PLANNER_TOML, Some((text, origin)), "planner file")?;
        c.validate(origin)?;
        Ok(c)
    }

    /// Load a user planner file; keys it omits keep their default values.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml_str(&text, path)
    }

    fn validate(&self, origin: &Path) -> Result<()> {
        let bad = |problem: String, fix: &str| Err(Error::bad_file(origin, problem, fix));
        if self.nodes < 3 {
            return bad(
                format!("\"nodes\" is {}; the planner needs at least 3", self.nodes),
                "set \"nodes\" to e.g. 40",
            );
        }
        for (name, v) in [
            ("v_max", self.v_max),
            ("a_max", self.a_max),
            ("t_max", self.t_max),
            ("dt_min", self.dt_min),
            ("dt_max", self.dt_max),
            ("initial_speed", self.initial_speed),
            ("ipopt.tol", self.ipopt.tol),
            ("ipopt.acceptable_tol", self.ipopt.acceptable_tol),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(
                    format!("\"{name}\" is {v}; it must be a positive number"),
                    "give a positive value in SI units",
                );
            }
        }
        if !(self.clearance.is_finite() && self.clearance >= 0.0) {
            return bad(
                format!("\"clearance\" is {}; it must be ≥ 0 m", self.clearance),
                "set \"clearance\" to the margin from buildings in metres, e.g. 5",
            );
        }
        if !(self.z_min.is_finite() && self.z_max.is_finite() && self.z_min < self.z_max) {
            return bad(
                format!(
                    "flight band z_min = {} to z_max = {} m is empty",
                    self.z_min, self.z_max
                ),
                "set z_min < z_max, e.g. 30 and 120",
            );
        }
        if self.dt_min > self.dt_max {
            return bad(
                format!(
                    "dt_min = {} s exceeds dt_max = {} s",
                    self.dt_min, self.dt_max
                ),
                "set dt_min ≤ dt_max",
            );
        }
        if self.ipopt.max_iter < 1 {
            return bad(
                format!("\"ipopt.max_iter\" is {}", self.ipopt.max_iter),
                "allow at least one iteration, e.g. 1000",
            );
        }
        Ok(())
    }
}

/// Where the vehicle may fly: a horizontal box (the flight band comes from the config) and,
/// optionally, the signed distance to buildings (m, positive in free space).
#[derive(Clone, Copy)]
pub struct Workspace<'a> {
    pub x_range: [f64; 2],
    pub y_range: [f64; 2],
    pub sdf: Option<&'a GridScalar>,
}

impl<'a> Workspace<'a> {
    /// The horizontal extent of a city grid.
    pub fn of_grid(grid: &Grid3, sdf: Option<&'a GridScalar>) -> Self {
        let e = grid.extent();
        Workspace {
            x_range: [grid.origin[0], grid.origin[0] + e[0]],
            y_range: [grid.origin[1], grid.origin[1] + e[1]],
            sdf,
        }
    }
}

/// An optimized trajectory.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub positions: Vec<[f64; 3]>,
    pub velocities: Vec<[f64; 3]>,
    pub accelerations: Vec<[f64; 3]>,
    /// The uniform time step, s.
    pub dt: f64,
    /// Energy under the planning wind, J.
    pub energy: f64,
    pub status: Status,
    pub iterations: usize,
}

impl Trajectory {
    pub fn duration(&self) -> f64 {
        self.dt * (self.positions.len() - 1) as f64
    }

    /// Length of the polyline through the nodes, m.
    pub fn path_length(&self) -> f64 {
        self.positions.windows(2).map(|w| dist(w[0], w[1])).sum()
    }

    /// Energy of this trajectory (same nodes, velocities, accelerations and Δt) under another
    /// wind, e.g. the CFD field for evaluation (DESIGN.md §8), J.
    pub fn energy_under(&self, vehicle: &Vehicle, wind: &dyn WindField) -> f64 {
        let powers: Vec<f64> = (0..self.positions.len())
            .map(|i| {
                let w = wind.value(self.positions[i]);
                vehicle.power(self.velocities[i], self.accelerations[i], w)
            })
            .collect();
        crate::energy::trapezoidal_energy(&powers, self.dt)
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// `n` ≥ 2 points spaced uniformly in arc length along the non-empty polyline `path`, from its
/// first to its last point.
pub fn resample(path: &[[f64; 3]], n: usize) -> Vec<[f64; 3]> {
    assert!(
        !path.is_empty() && n >= 2,
        "resample needs a path and at least 2 points"
    );
    let cum: Vec<f64> = std::iter::once(0.0)
        .chain(path.windows(2).scan(0.0, |s, w| {
            *s += dist(w[0], w[1]);
            Some(*s)
        }))
        .collect();
    let total = *cum.last().unwrap_or(&0.0);
    (0..n)
        .map(|k| {
            let s = total * k as f64 / (n - 1) as f64;
            let seg = cum
                .partition_point(|&c| c <= s)
                .clamp(1, path.len().max(2) - 1);
            if path.len() == 1 {
                return path[0];
            }
            let (a, b) = (path[seg - 1], path[seg]);
            let len = cum[seg] - cum[seg - 1];
            let t = if len > 0.0 {
                ((s - cum[seg - 1]) / len).clamp(0.0, 1.0)
            } else {
                0.0
            };
            [0, 1, 2].map(|c| a[c] + t * (b[c] - a[c]))
        })
        .collect()
}

/// Indices into the variable vector.
#[inline]
fn ix(i: usize, c: usize) -> usize {
    9 * i + c
}
#[inline]
fn iv(i: usize, c: usize) -> usize {
    9 * i + 3 + c
}
#[inline]
fn ia(i: usize, c: usize) -> usize {
    9 * i + 6 + c
}

fn node(z: &[f64], base: usize) -> [f64; 3] {
    [z[base], z[base + 1], z[base + 2]]
}

/// The collocation NLP for one warm start.
struct CollocationNlp<'a> {
    cfg: &'a PlannerConfig,
    vehicle: &'a Vehicle,
    wind: &'a dyn WindField,
    workspace: &'a Workspace<'a>,
    start: [f64; 3],
    goal: [f64; 3],
    z0: Vec<f64>,
    /// Divides E so the objective is O(1).
    energy_scale: f64,
    alphas: Vec<f64>,
}

impl CollocationNlp<'_> {
    fn n(&self) -> usize {
        self.cfg.nodes
    }
    fn dt_index(&self) -> usize {
        9 * self.n()
    }
    fn weight(&self, i: usize) -> f64 {
        if i == 0 || i == self.n() - 1 {
            0.5
        } else {
            1.0
        }
    }
    fn balance_rows(&self) -> usize {
        usize::from(self.cfg.endpoints == Endpoints::Balanced)
    }
    fn sdf_rows(&self) -> usize {
        match self.workspace.sdf {
            Some(_) => self.n() + (self.n() - 1) * self.alphas.len(),
            None => 0,
        }
    }

    /// Every constraint value and Jacobian entry, in a fixed order independent of `z`, so the
    /// same walk gives both the sparsity structure and the values.
    // The component index c also picks the variable column, so index loops read best here.
    #[allow(clippy::needless_range_loop)]
    fn walk(
        &self,
        z: &[f64],
        mut value: impl FnMut(usize, f64),
        mut entry: impl FnMut(usize, usize, f64),
    ) {
        let n = self.n();
        let dt_i = self.dt_index();
        let dt = z[dt_i];
        let mut row = 0;
        // Collocation: position by velocity, then velocity by acceleration.
        for (outer, inner) in [
            (
                ix as fn(usize, usize) -> usize,
                iv as fn(usize, usize) -> usize,
            ),
            (iv, ia),
        ] {
            for i in 0..n - 1 {
                for c in 0..3 {
                    let (q0, q1) = (z[outer(i, c)], z[outer(i + 1, c)]);
                    let (d0, d1) = (z[inner(i, c)], z[inner(i + 1, c)]);
                    value(row, q1 - q0 - 0.5 * (d0 + d1) * dt);
                    entry(row, outer(i + 1, c), 1.0);
                    entry(row, outer(i, c), -1.0);
                    entry(row, inner(i, c), -0.5 * dt);
                    entry(row, inner(i + 1, c), -0.5 * dt);
                    entry(row, dt_i, -0.5 * (d0 + d1));
                    row += 1;
                }
            }
        }
        if let Some(sdf) = self.workspace.sdf {
            for i in 0..n {
                let (d, g) = sdf.sample(node(z, ix(i, 0)));
                value(row, d);
                for c in 0..3 {
                    entry(row, ix(i, c), g[c]);
                }
                row += 1;
            }
            for i in 0..n - 1 {
                let (p0, p1) = (node(z, ix(i, 0)), node(z, ix(i + 1, 0)));
                for &al in &self.alphas {
                    let p = [0, 1, 2].map(|c| (1.0 - al) * p0[c] + al * p1[c]);
                    let (d, g) = sdf.sample(p);
                    value(row, d);
                    for c in 0..3 {
                        entry(row, ix(i, c), (1.0 - al) * g[c]);
                    }
                    for c in 0..3 {
                        entry(row, ix(i + 1, c), al * g[c]);
                    }
                    row += 1;
                }
            }
        }
        let (v2, a2, t2) = (
            self.cfg.v_max.powi(2),
            self.cfg.a_max.powi(2),
            self.cfg.t_max.powi(2),
        );
        for i in 0..n {
            let (x, v, a) = (node(z, ix(i, 0)), node(z, iv(i, 0)), node(z, ia(i, 0)));
            let (w, jac) = self.wind.sample(x);
            let va = [v[0] - w[0], v[1] - w[1], v[2] - w[2]];
            // Airspeed: ∂/∂v = 2 v_a, ∂/∂x = −2 (∂w/∂x)ᵀ v_a.
            value(row, (va[0] * va[0] + va[1] * va[1] + va[2] * va[2]) / v2);
            for c in 0..3 {
                let dx: f64 = (0..3).map(|r| va[r] * jac[r][c]).sum();
                entry(row, ix(i, c), -2.0 * dx / v2);
            }
            for c in 0..3 {
                entry(row, iv(i, c), 2.0 * va[c] / v2);
            }
            row += 1;
            value(row, (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) / a2);
            for c in 0..3 {
                entry(row, ia(i, c), 2.0 * a[c] / a2);
            }
            row += 1;
            let (tt, d_v, d_a) = self.vehicle.thrust_squared_grad(v, a, w);
            value(row, tt / t2);
            for c in 0..3 {
                let dx: f64 = (0..3).map(|r| d_v[r] * jac[r][c]).sum();
                entry(row, ix(i, c), -dx / t2);
            }
            for c in 0..3 {
                entry(row, iv(i, c), d_v[c] / t2);
            }
            for c in 0..3 {
                entry(row, ia(i, c), d_a[c] / t2);
            }
            row += 1;
        }
        if self.cfg.endpoints == Endpoints::Balanced {
            let (v0, v1) = (node(z, iv(0, 0)), node(z, iv(n - 1, 0)));
            let sq = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            value(row, (sq(v0) - sq(v1)) / v2);
            for c in 0..3 {
                entry(row, iv(0, c), 2.0 * v0[c] / v2);
            }
            for c in 0..3 {
                entry(row, iv(n - 1, c), -2.0 * v1[c] / v2);
            }
            row += 1;
        }
        debug_assert_eq!(row, self.num_constraints());
    }

    /// E (J) and, if asked, its gradient in the variables.
    fn energy(&self, z: &[f64], mut grad: Option<&mut [f64]>) -> f64 {
        let dt = z[self.dt_index()];
        let mut weighted_power = 0.0;
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        for i in 0..self.n() {
            let (x, v, a) = (node(z, ix(i, 0)), node(z, iv(i, 0)), node(z, ia(i, 0)));
            let c = self.weight(i);
            match grad.as_deref_mut() {
                None => {
                    weighted_power += c * self.vehicle.power(v, a, self.wind.value(x));
                }
                Some(g) => {
                    let (w, jac) = self.wind.sample(x);
                    let pg = self.vehicle.power_grad(v, a, w);
                    weighted_power += c * pg.power;
                    for k in 0..3 {
                        let dx: f64 = (0..3).map(|r| pg.d_wind[r] * jac[r][k]).sum();
                        g[ix(i, k)] = c * dt * dx;
                        g[iv(i, k)] = c * dt * pg.d_velocity[k];
                        g[ia(i, k)] = c * dt * pg.d_acceleration[k];
                    }
                }
            }
        }
        if let Some(g) = grad {
            g[self.dt_index()] = weighted_power;
        }
        weighted_power * dt
    }
}

impl Nlp for CollocationNlp<'_> {
    fn num_variables(&self) -> usize {
        9 * self.n() + 1
    }

    fn num_constraints(&self) -> usize {
        6 * (self.n() - 1) + self.sdf_rows() + 3 * self.n() + self.balance_rows()
    }

    fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        lower.fill(f64::NEG_INFINITY);
        upper.fill(f64::INFINITY);
        let ws = self.workspace;
        let box_lo = [ws.x_range[0], ws.y_range[0], self.cfg.z_min];
        let box_hi = [ws.x_range[1], ws.y_range[1], self.cfg.z_max];
        for i in 0..self.n() {
            for c in 0..3 {
                let (lo, hi) = if i == 0 {
                    (self.start[c], self.start[c])
                } else if i == self.n() - 1 {
                    (self.goal[c], self.goal[c])
                } else {
                    (box_lo[c], box_hi[c])
                };
                lower[ix(i, c)] = lo;
                upper[ix(i, c)] = hi;
                lower[ia(i, c)] = -self.cfg.a_max;
                upper[ia(i, c)] = self.cfg.a_max;
            }
        }
        if self.cfg.endpoints == Endpoints::Balanced {
            for i in [0, self.n() - 1] {
                for c in 0..3 {
                    lower[ia(i, c)] = 0.0;
                    upper[ia(i, c)] = 0.0;
                }
                lower[iv(i, 2)] = 0.0;
                upper[iv(i, 2)] = 0.0;
            }
        }
        lower[self.dt_index()] = self.cfg.dt_min;
        upper[self.dt_index()] = self.cfg.dt_max;
    }

    fn constraint_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        let collocation = 6 * (self.n() - 1);
        let sdf_end = collocation + self.sdf_rows();
        let limits_end = sdf_end + 3 * self.n();
        for r in 0..lower.len() {
            if r < collocation || r >= limits_end {
                lower[r] = 0.0;
                upper[r] = 0.0;
            } else if r < sdf_end {
                lower[r] = self.cfg.clearance;
                upper[r] = f64::INFINITY;
            } else {
                lower[r] = f64::NEG_INFINITY;
                upper[r] = 1.0;
            }
        }
    }

    fn initial_point(&self, x: &mut [f64]) {
        x.copy_from_slice(&self.z0);
    }

    fn objective(&mut self, z: &[f64]) -> Option<f64> {
        let e = self.energy(z, None);
        e.is_finite().then_some(e / self.energy_scale)
    }

    fn objective_gradient(&mut self, z: &[f64], grad: &mut [f64]) -> bool {
        self.energy(z, Some(grad));
        grad.iter_mut().for_each(|g| *g /= self.energy_scale);
        grad.iter().all(|g| g.is_finite())
    }

    fn constraints(&mut self, z: &[f64], g: &mut [f64]) -> bool {
        self.walk(z, |r, v| g[r] = v, |_, _, _| {});
        g.iter().all(|v| v.is_finite())
    }

    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = Vec::new();
        self.walk(&self.z0, |_, _| {}, |r, c, _| s.push((r, c)));
        s
    }

    fn jacobian_values(&mut self, z: &[f64], values: &mut [f64]) -> bool {
        let mut k = 0;
        self.walk(
            z,
            |_, _| {},
            |_, _, v| {
                values[k] = v;
                k += 1;
            },
        );
        values.iter().all(|v| v.is_finite())
    }
}

fn check_endpoint(name: &str, p: [f64; 3], cfg: &PlannerConfig, ws: &Workspace) -> Result<()> {
    let inside = p[0] >= ws.x_range[0]
        && p[0] <= ws.x_range[1]
        && p[1] >= ws.y_range[0]
        && p[1] <= ws.y_range[1]
        && p[2] >= cfg.z_min
        && p[2] <= cfg.z_max;
    if !inside || p.iter().any(|v| !v.is_finite()) {
        return Err(Error::bad_arg(
            name,
            format!(
                "{p:?} m lies outside the flight space x {:?}, y {:?}, z [{}, {}]",
                ws.x_range, ws.y_range, cfg.z_min, cfg.z_max
            ),
            "give a point inside the domain and the flight band",
        ));
    }
    // A fixed endpoint too close to a building makes the NLP infeasible; say so up front.
    if let Some(sdf) = ws.sdf {
        let d = sdf.sample(p).0;
        if d < cfg.clearance {
            return Err(Error::bad_arg(
                name,
                format!(
                    "{p:?} m is {d:.2} m from the nearest building; the clearance is {} m",
                    cfg.clearance
                ),
                "move the point into open air or lower \"clearance\" in the planner file",
            ));
        }
    }
    Ok(())
}

/// Refine one warm start (a polyline from `start` to `goal`, e.g. an RRT path) into the
/// minimum-energy trajectory under `wind`. A solve that does not converge is an error.
pub fn optimize(
    cfg: &PlannerConfig,
    vehicle: &Vehicle,
    wind: &dyn WindField,
    workspace: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    warm_path: &[[f64; 3]],
) -> Result<Trajectory> {
    check_endpoint("start", start, cfg, workspace)?;
    check_endpoint("goal", goal, cfg, workspace)?;
    let n = cfg.nodes;
    let mut path: Vec<[f64; 3]> = Vec::with_capacity(warm_path.len() + 2);
    path.push(start);
    path.extend_from_slice(warm_path);
    path.push(goal);
    let pts = resample(&path, n);
    let length: f64 = pts.windows(2).map(|w| dist(w[0], w[1])).sum();
    if length <= 0.0 {
        return Err(Error::bad_arg(
            "goal",
            "start and goal coincide",
            "give a goal away from the start",
        ));
    }
    let dt0 = (length / ((n - 1) as f64 * cfg.initial_speed)).clamp(cfg.dt_min, cfg.dt_max);
    let mut z0 = vec![0.0; 9 * n + 1];
    for i in 0..n {
        let (lo, hi) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let steps = (hi - lo) as f64;
        for c in 0..3 {
            z0[ix(i, c)] = pts[i][c];
            z0[iv(i, c)] = (pts[hi][c] - pts[lo][c]) / (steps * dt0);
        }
    }
    if cfg.endpoints == Endpoints::Balanced {
        z0[iv(0, 2)] = 0.0;
        z0[iv(n - 1, 2)] = 0.0;
    }
    z0[9 * n] = dt0;
    let energy_scale = vehicle.hover_power() * dt0 * (n - 1) as f64;
    let alphas = (1..=cfg.segment_samples)
        .map(|k| k as f64 / (cfg.segment_samples + 1) as f64)
        .collect();
    let mut nlp = CollocationNlp {
        cfg,
        vehicle,
        wind,
        workspace,
        start,
        goal,
        z0,
        energy_scale,
        alphas,
    };
    let options = Options::default()
        .num("tol", cfg.ipopt.tol)
        .int("max_iter", cfg.ipopt.max_iter)
        .num("acceptable_tol", cfg.ipopt.acceptable_tol);
    let sol = ipopt::solve(&mut nlp, &options)?.into_success("trajectory optimization")?;
    let z = &sol.x;
    let energy = nlp.energy(z, None);
    Ok(Trajectory {
        positions: (0..n).map(|i| node(z, ix(i, 0))).collect(),
        velocities: (0..n).map(|i| node(z, iv(i, 0))).collect(),
        accelerations: (0..n).map(|i| node(z, ia(i, 0))).collect(),
        dt: z[9 * n],
        energy,
        status: sol.status,
        iterations: sol.iterations,
    })
}

#[cfg(test)]
mod tests;
