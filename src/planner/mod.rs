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
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod check;
pub mod mission;
pub mod rrt;

pub use check::{CheckReport, CheckSettings};
pub use rrt::{Polygon, RrtSettings, RrtStats};

/// The shipped defaults, embedded so the binary works from any directory.
pub const DEFAULT_PLANNER_TOML: &str = include_str!("../../configs/planner.toml");

/// Ipopt settings of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpoptSettings {
    pub tol: f64,
    pub max_iter: i32,
    pub acceptable_tol: f64,
    pub mu_init: f64,
    /// Barrier parameter update (Ipopt "mu_strategy"): "monotone" or "adaptive".
    pub mu_strategy: MuStrategy,
    /// KKT factorization: "geowind-ldl" or "mumps" (docs/ipopt.md).
    pub linear_solver: ipopt::LinearSolver,
}

/// Ipopt's barrier parameter update rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MuStrategy {
    /// Fiacco–McCormick: μ decreases after each barrier subproblem (Ipopt's default).
    Monotone,
    /// μ chosen each iteration from the complementarity (Nocedal, Wächter and Waltz 2009).
    Adaptive,
}

impl MuStrategy {
    fn ipopt_name(self) -> &'static str {
        match self {
            MuStrategy::Monotone => "monotone",
            MuStrategy::Adaptive => "adaptive",
        }
    }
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

/// How Ipopt gets the Hessian of the Lagrangian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HessianMode {
    /// Ipopt's limited-memory quasi-Newton (L-BFGS) approximation.
    LimitedMemory,
    /// The sparse Hessian assembled from central differences of the analytic gradients, block
    /// by block (each node's 9 variables, each segment's clearance samples, and the exact
    /// bilinear Δt terms). See docs/planner.md for why this is the default.
    Differenced,
}

/// Planner parameters (configs/planner.toml documents each).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub nodes: usize,
    pub segment_samples: usize,
    pub sample_spacing: f64,
    pub clearance_refinements: usize,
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
    pub hessian: HessianMode,
    pub ipopt: IpoptSettings,
    pub rrt: RrtSettings,
    pub check: CheckSettings,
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
            ("sample_spacing", self.sample_spacing),
            ("rrt.step_min", self.rrt.step_min),
            ("rrt.step_max", self.rrt.step_max),
            ("rrt.check_spacing", self.rrt.check_spacing),
            ("check.spacing", self.check.spacing),
            ("check.limit_rel_tol", self.check.limit_rel_tol),
            ("ipopt.tol", self.ipopt.tol),
            ("ipopt.acceptable_tol", self.ipopt.acceptable_tol),
            ("ipopt.mu_init", self.ipopt.mu_init),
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
        if self.rrt.inits < 1 || self.rrt.max_iterations < 1 {
            return bad(
                format!(
                    "\"rrt.inits\" = {} and \"rrt.max_iterations\" = {} must both be ≥ 1",
                    self.rrt.inits, self.rrt.max_iterations
                ),
                "set e.g. inits = 10 and max_iterations = 20000 in [rrt]",
            );
        }
        if !(0.0..=1.0).contains(&self.rrt.goal_bias) || self.rrt.step_min > self.rrt.step_max {
            return bad(
                format!(
                    "\"rrt.goal_bias\" = {} must lie in [0, 1] and step_min = {} ≤ step_max = {}",
                    self.rrt.goal_bias, self.rrt.step_min, self.rrt.step_max
                ),
                "set e.g. goal_bias = 0.1, step_min = 4, step_max = 60 in [rrt]",
            );
        }
        if !(self.rrt.cruise_tube_m.is_finite() && self.rrt.cruise_tube_m >= 0.0) {
            return bad(
                format!(
                    "\"rrt.cruise_tube_m\" is {}; it must be ≥ 0 m",
                    self.rrt.cruise_tube_m
                ),
                "set e.g. cruise_tube_m = 15 in [rrt], or 0 for the whole flight band",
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
    /// Corridor mode (DESIGN.md §5): the RRT samples and the NLP keeps every node inside this
    /// polygon (which must then be convex).
    pub corridor: Option<&'a Polygon>,
}

impl<'a> Workspace<'a> {
    /// The horizontal extent of a city grid.
    pub fn of_grid(grid: &Grid3, sdf: Option<&'a GridScalar>) -> Self {
        let e = grid.extent();
        Workspace {
            x_range: [grid.origin[0], grid.origin[0] + e[0]],
            y_range: [grid.origin[1], grid.origin[1] + e[1]],
            sdf,
            corridor: None,
        }
    }
}

/// An optimized trajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// Seconds spent in the NLP callbacks, the rest of a solve being Ipopt and MUMPS.
    #[serde(default)]
    pub callback_times: CallbackTimes,
}

/// Time spent in each kind of NLP callback, s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CallbackTimes {
    /// Objective and its gradient.
    pub objective_s: f64,
    /// Constraints and their Jacobian.
    pub constraints_s: f64,
    /// The differenced Hessian.
    pub hessian_s: f64,
}

impl CallbackTimes {
    fn add(&mut self, which: usize, since: std::time::Instant) {
        let dt = since.elapsed().as_secs_f64();
        match which {
            0 => self.objective_s += dt,
            1 => self.constraints_s += dt,
            _ => self.hessian_s += dt,
        }
    }

    pub fn total(&self) -> f64 {
        self.objective_s + self.constraints_s + self.hessian_s
    }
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

/// Central-difference steps for the differenced Hessian: positions (m), and velocities and
/// accelerations (m/s, m/s²). Small against a 4 m cell and a 10 m/s speed, large enough that
/// rounding in the gradients (~1e-16 relative) stays below 1e-9.
const FD_STEP_X: f64 = 1e-3;
const FD_STEP_VA: f64 = 1e-4;

/// Multipliers of the terms of one node's share of the Lagrangian.
struct NodeWeights {
    obj: f64,
    air: f64,
    acc: f64,
    thr: f64,
    sdf: f64,
    bal: f64,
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
    /// Corridor half-planes a·(x, y) ≤ b, applied to every interior node.
    half_planes: Vec<([f64; 2], f64)>,
    /// Per node altitude bounds (m), inside the flight band: the band itself, or a tube
    /// around the warm start ([`optimize_within`]).
    z_bounds: Vec<[f64; 2]>,
    timing: CallbackTimes,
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
    fn corridor_rows(&self) -> usize {
        self.half_planes.len() * (self.n() - 2)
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
        // Corridor: linear, and the segment samples are convex combinations of nodes, so
        // nodes inside a convex corridor keep the whole polyline inside.
        for i in 1..n - 1 {
            for (a, _) in &self.half_planes {
                value(row, a[0] * z[ix(i, 0)] + a[1] * z[ix(i, 1)]);
                entry(row, ix(i, 0), a[0]);
                entry(row, ix(i, 1), a[1]);
                row += 1;
            }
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

    /// Row of the first clearance row, of the first limit row (airspeed, |a|, |T| per node) and
    /// of the balance row.
    fn row_offsets(&self) -> (usize, usize, usize) {
        let sdf0 = 6 * (self.n() - 1);
        let lim0 = sdf0 + self.sdf_rows();
        (sdf0, lim0, lim0 + 3 * self.n() + self.corridor_rows())
    }

    /// Gradient in one node's [x, v, a] of that node's share of the Lagrangian:
    /// `wt.obj`·P + λ_air·|v_a|²/v_max² + λ_acc·|a|²/a_max² + λ_thr·|T|²/T_max² +
    /// `wt.bal`·|v|²/v_max². Differencing it gives the node's Hessian block; the curvature of
    /// the node's clearance term λ_sdf·SDF(x) is added from `sdf_hessian`. The wind and its
    /// Jacobian at the node's position are passed in, so that perturbing only v or a reuses them.
    fn node_lagrangian_grad(
        &self,
        y: &[f64; 9],
        wt: &NodeWeights,
        (w, jac): ([f64; 3], crate::windfield::Jacobian),
    ) -> [f64; 9] {
        let (v, a) = ([y[3], y[4], y[5]], [y[6], y[7], y[8]]);
        let (v2, a2, t2) = (
            self.cfg.v_max.powi(2),
            self.cfg.a_max.powi(2),
            self.cfg.t_max.powi(2),
        );
        let mut g = [0.0; 9];
        // Wind-side gradient d (∂/∂w) maps to positions through the Jacobian: ∂/∂x = Jᵀ d.
        let mut d_w = [0.0; 3];
        if wt.obj != 0.0 {
            let pg = self.vehicle.power_grad(v, a, w);
            for c in 0..3 {
                d_w[c] += wt.obj * pg.d_wind[c];
                g[3 + c] += wt.obj * pg.d_velocity[c];
                g[6 + c] += wt.obj * pg.d_acceleration[c];
            }
        }
        let va = [v[0] - w[0], v[1] - w[1], v[2] - w[2]];
        for c in 0..3 {
            g[3 + c] += wt.air * 2.0 * va[c] / v2 + wt.bal * 2.0 * v[c] / v2;
            d_w[c] -= wt.air * 2.0 * va[c] / v2;
            g[6 + c] += wt.acc * 2.0 * a[c] / a2;
        }
        if wt.thr != 0.0 {
            let (_, dv, da) = self.vehicle.thrust_squared_grad(v, a, w);
            for c in 0..3 {
                g[3 + c] += wt.thr * dv[c] / t2;
                d_w[c] -= wt.thr * dv[c] / t2;
                g[6 + c] += wt.thr * da[c] / t2;
            }
        }
        for c in 0..3 {
            g[c] = (0..3).map(|r| d_w[r] * jac[r][c]).sum();
        }
        g
    }

    /// `scale` times the symmetrized Hessian of the interpolated SDF at `p`, by central
    /// differences of its gradient. Not the interpolant's analytic second derivative:
    /// Catmull-Rom is only C¹, and the differences (1 mm steps) smooth its jump across cell
    /// faces. With the analytic one the benchmark took 91 instead of 85 iterations
    /// (docs/planner.md).
    fn sdf_hessian(&self, p: [f64; 3], scale: f64) -> [[f64; 3]; 3] {
        let sdf = self.workspace.sdf.expect("only called with an SDF");
        let mut h = [[0.0; 3]; 3];
        for c in 0..3 {
            let (mut pp, mut pm) = (p, p);
            pp[c] += FD_STEP_X;
            pm[c] -= FD_STEP_X;
            let (gp, gm) = (sdf.sample(pp).1, sdf.sample(pm).1);
            for r in 0..3 {
                h[r][c] = (gp[r] - gm[r]) / (2.0 * FD_STEP_X);
            }
        }
        let mut out = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                out[r][c] = 0.5 * scale * (h[r][c] + h[c][r]);
            }
        }
        out
    }

    /// Lower-triangle structure of the Lagrangian Hessian: each node's 9×9 block, each
    /// segment's (x_{i+1}, x_i) block when there are clearance samples, and the Δt row.
    fn hessian_entries(&self) -> Vec<(usize, usize)> {
        let n = self.n();
        let mut s = Vec::new();
        for i in 0..n {
            for r in 0..9 {
                for c in 0..=r {
                    s.push((9 * i + r, 9 * i + c));
                }
            }
        }
        if self.workspace.sdf.is_some() && !self.alphas.is_empty() {
            for i in 0..n - 1 {
                for r in 0..3 {
                    for c in 0..3 {
                        s.push((ix(i + 1, r), ix(i, c)));
                    }
                }
            }
        }
        for j in 0..9 * n {
            s.push((self.dt_index(), j));
        }
        s
    }

    // Index loops mirror the block layout of the structure.
    #[allow(clippy::needless_range_loop)]
    fn hessian_fill(&self, z: &[f64], obj_factor: f64, lambda: &[f64], values: &mut [f64]) {
        let n = self.n();
        let dt = z[self.dt_index()];
        let (sdf0, lim0, bal_row) = self.row_offsets();
        let seg_blocks = self.workspace.sdf.is_some() && !self.alphas.is_empty();
        // Segment clearance samples: their SDF Hessians feed both nodes' x blocks and the
        // cross block.
        let mut node_xx = vec![[[0.0; 3]; 3]; n];
        let mut cross = vec![[[0.0; 3]; 3]; n.saturating_sub(1)];
        if seg_blocks {
            let kseg = self.alphas.len();
            for i in 0..n - 1 {
                let (p0, p1) = (node(z, ix(i, 0)), node(z, ix(i + 1, 0)));
                for (k, &al) in self.alphas.iter().enumerate() {
                    let lam = lambda[sdf0 + n + i * kseg + k];
                    if lam == 0.0 {
                        continue;
                    }
                    let p = [0, 1, 2].map(|c| (1.0 - al) * p0[c] + al * p1[c]);
                    let h = self.sdf_hessian(p, lam);
                    for r in 0..3 {
                        for c in 0..3 {
                            node_xx[i][r][c] += (1.0 - al) * (1.0 - al) * h[r][c];
                            node_xx[i + 1][r][c] += al * al * h[r][c];
                            cross[i][r][c] += al * (1.0 - al) * h[r][c];
                        }
                    }
                }
            }
        }
        let mut k = 0;
        let mut dt_row = vec![0.0; 9 * n];
        for i in 0..n {
            let bal = if self.cfg.endpoints == Endpoints::Balanced {
                let l = lambda[bal_row];
                if i == 0 {
                    l
                } else if i == n - 1 {
                    -l
                } else {
                    0.0
                }
            } else {
                0.0
            };
            let obj_node = obj_factor * self.weight(i) / self.energy_scale;
            let wt = NodeWeights {
                obj: obj_node * dt,
                air: lambda[lim0 + 3 * i],
                acc: lambda[lim0 + 3 * i + 1],
                thr: lambda[lim0 + 3 * i + 2],
                sdf: if self.workspace.sdf.is_some() {
                    lambda[sdf0 + i]
                } else {
                    0.0
                },
                bal,
            };
            let mut y = [0.0; 9];
            y.copy_from_slice(&z[9 * i..9 * i + 9]);
            let x = [y[0], y[1], y[2]];
            // The node's clearance curvature comes from `sdf_hessian`, so the differenced part
            // leaves it out; perturbing v or a keeps x, so those 12 of the 18 gradient
            // evaluations reuse the wind sampled at x.
            if wt.sdf != 0.0 {
                let h = self.sdf_hessian(x, wt.sdf);
                for r in 0..3 {
                    for c in 0..3 {
                        node_xx[i][r][c] += h[r][c];
                    }
                }
            }
            let at_x = self.wind.sample(x);
            let mut cols = [[0.0; 9]; 9];
            for j in 0..9 {
                let h = if j < 3 { FD_STEP_X } else { FD_STEP_VA };
                let (mut yp, mut ym) = (y, y);
                yp[j] += h;
                ym[j] -= h;
                let wind_at = |q: &[f64; 9]| {
                    if j < 3 {
                        self.wind.sample([q[0], q[1], q[2]])
                    } else {
                        at_x
                    }
                };
                let gp = self.node_lagrangian_grad(&yp, &wt, wind_at(&yp));
                let gm = self.node_lagrangian_grad(&ym, &wt, wind_at(&ym));
                for r in 0..9 {
                    cols[j][r] = (gp[r] - gm[r]) / (2.0 * h);
                }
            }
            for r in 0..9 {
                for c in 0..=r {
                    let mut v = 0.5 * (cols[c][r] + cols[r][c]);
                    if r < 3 {
                        v += node_xx[i][r][c];
                    }
                    values[k] = v;
                    k += 1;
                }
            }
            // ∂²(obj)/∂Δt∂y_i = c_i ∇P_i / E_s: the node gradient with only the objective
            // weight, at unit Δt.
            let only_obj = NodeWeights {
                obj: obj_node,
                air: 0.0,
                acc: 0.0,
                thr: 0.0,
                sdf: 0.0,
                bal: 0.0,
            };
            let gp = self.node_lagrangian_grad(&y, &only_obj, at_x);
            dt_row[9 * i..9 * i + 9].copy_from_slice(&gp);
        }
        if seg_blocks {
            for blk in &cross {
                for r in 0..3 {
                    for c in 0..3 {
                        values[k] = blk[r][c];
                        k += 1;
                    }
                }
            }
        }
        // Collocation rows q_{i+1} − q_i − ½ (d_i + d_{i+1}) Δt are bilinear in (d, Δt).
        for (first_row, inner) in [(0, iv as fn(usize, usize) -> usize), (3 * (n - 1), ia)] {
            for i in 0..n - 1 {
                for c in 0..3 {
                    let lam = lambda[first_row + 3 * i + c];
                    dt_row[inner(i, c)] -= 0.5 * lam;
                    dt_row[inner(i + 1, c)] -= 0.5 * lam;
                }
            }
        }
        values[k..k + 9 * n].copy_from_slice(&dt_row);
        debug_assert_eq!(k + 9 * n, values.len());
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
        6 * (self.n() - 1)
            + self.sdf_rows()
            + 3 * self.n()
            + self.corridor_rows()
            + self.balance_rows()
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
                } else if c == 2 {
                    (self.z_bounds[i][0], self.z_bounds[i][1])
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
        let corridor_end = limits_end + self.corridor_rows();
        for r in 0..lower.len() {
            if r < collocation || r >= corridor_end {
                lower[r] = 0.0;
                upper[r] = 0.0;
            } else if r < sdf_end {
                lower[r] = self.cfg.clearance;
                upper[r] = f64::INFINITY;
            } else if r < limits_end {
                lower[r] = f64::NEG_INFINITY;
                upper[r] = 1.0;
            } else {
                lower[r] = f64::NEG_INFINITY;
                upper[r] = self.half_planes[(r - limits_end) % self.half_planes.len()].1;
            }
        }
    }

    fn initial_point(&self, x: &mut [f64]) {
        x.copy_from_slice(&self.z0);
    }

    fn objective(&mut self, z: &[f64]) -> Option<f64> {
        let t = std::time::Instant::now();
        let e = self.energy(z, None);
        self.timing.add(0, t);
        e.is_finite().then_some(e / self.energy_scale)
    }

    fn objective_gradient(&mut self, z: &[f64], grad: &mut [f64]) -> bool {
        let t = std::time::Instant::now();
        self.energy(z, Some(grad));
        grad.iter_mut().for_each(|g| *g /= self.energy_scale);
        self.timing.add(0, t);
        grad.iter().all(|g| g.is_finite())
    }

    fn constraints(&mut self, z: &[f64], g: &mut [f64]) -> bool {
        let t = std::time::Instant::now();
        self.walk(z, |r, v| g[r] = v, |_, _, _| {});
        self.timing.add(1, t);
        g.iter().all(|v| v.is_finite())
    }

    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = Vec::new();
        self.walk(&self.z0, |_, _| {}, |r, c, _| s.push((r, c)));
        s
    }

    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        (self.cfg.hessian == HessianMode::Differenced).then(|| self.hessian_entries())
    }

    fn hessian_values(
        &mut self,
        z: &[f64],
        obj_factor: f64,
        lambda: &[f64],
        values: &mut [f64],
    ) -> bool {
        let t = std::time::Instant::now();
        self.hessian_fill(z, obj_factor, lambda, values);
        self.timing.add(2, t);
        values.iter().all(|v| v.is_finite())
    }

    fn jacobian_values(&mut self, z: &[f64], values: &mut [f64]) -> bool {
        let t = std::time::Instant::now();
        let mut k = 0;
        self.walk(
            z,
            |_, _| {},
            |_, _, v| {
                values[k] = v;
                k += 1;
            },
        );
        self.timing.add(1, t);
        values.iter().all(|v| v.is_finite())
    }
}

/// Check that a mission endpoint is finite, inside the domain and the flight band, and at
/// least d_clr from every building; the error names the flag (`--start`, `--goal`).
pub fn check_endpoint(name: &str, p: [f64; 3], cfg: &PlannerConfig, ws: &Workspace) -> Result<()> {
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
        if d < 0.0 {
            return Err(Error::bad_arg(
                name,
                format!(
                    "{p:?} m lies inside a building ({:.2} m below its surface)",
                    -d
                ),
                "move the point into open air, at least \"clearance\" metres from buildings",
            ));
        }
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
/// minimum-energy trajectory under `wind`, anywhere in the flight band. A solve that does not
/// converge is an error.
pub fn optimize(
    cfg: &PlannerConfig,
    vehicle: &Vehicle,
    wind: &dyn WindField,
    workspace: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    warm_path: &[[f64; 3]],
) -> Result<Trajectory> {
    optimize_within(cfg, vehicle, wind, workspace, start, goal, warm_path, None)
}

/// [`optimize`], with each node's altitude held within ± `altitude_tube` m of the warm start's
/// altitude at that node (and inside the band) when given.
///
/// Why: the energy's altitude gradient is weak (a few % of the power over the band), while
/// Ipopt's log barrier on the band bounds, μ (1/(z − z_min) − 1/(z_max − z)) per node at
/// μ₀ = 0.1, is not; in the whole band every warm start is dragged to one basin near the band's
/// middle before μ is small (docs/planner.md, "Altitude tubes"). In a tube centred on the warm
/// start that pull is centred on the warm start's own level, so warm starts at different levels
/// end at different levels, and best-of-R picks among them. The warm start itself is inside
/// the tube, so the tube never makes a solvable warm start infeasible.
#[allow(clippy::too_many_arguments)]
pub fn optimize_within(
    cfg: &PlannerConfig,
    vehicle: &Vehicle,
    wind: &dyn WindField,
    workspace: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    warm_path: &[[f64; 3]],
    altitude_tube: Option<f64>,
) -> Result<Trajectory> {
    let solved = solve_warm_start(
        cfg,
        vehicle,
        wind,
        workspace,
        start,
        goal,
        warm_path,
        altitude_tube,
    );
    solved.map(|(_, t)| t)
}

/// [`optimize_within`], also handing back the NLP it solved, so that a clearance refinement
/// can re-solve the same problem from the trajectory.
#[allow(clippy::too_many_arguments)]
fn solve_warm_start<'a>(
    cfg: &'a PlannerConfig,
    vehicle: &'a Vehicle,
    wind: &'a dyn WindField,
    workspace: &'a Workspace<'a>,
    start: [f64; 3],
    goal: [f64; 3],
    warm_path: &[[f64; 3]],
    altitude_tube: Option<f64>,
) -> Result<(CollocationNlp<'a>, Trajectory)> {
    let mut nlp = collocation_nlp(
        cfg,
        vehicle,
        wind,
        workspace,
        start,
        goal,
        warm_path,
        altitude_tube,
    )?;
    let t = solve_collocation(&mut nlp, cfg.ipopt.mu_init)?;
    Ok((nlp, t))
}

/// Ipopt's initial barrier parameter for a clearance refinement (see refine_clearance).
const REFINE_MU_INIT: f64 = 1e-3;

/// Re-solve a trajectory whose straight segments cut closer to a building than the
/// post-check allows: the same NLP (warm path, altitude tube and corridor of the first solve),
/// started from `previous`, with 2^`round` times as many clearance samples per segment as the
/// first solve's `first_samples`, and none more than sample_spacing / 2^`round` m apart along
/// the longest of its own segments (the first solve spaced them along the warm start, and the
/// optimizer may stretch a segment or slide one past a roof edge between samples). This is the
/// exchange step of semi-infinite programming: the constraint SDF ≥ d_clr holds along the whole
/// segment, and a finer sample set approximates it better (Hettich & Kortanek, SIAM Review 35,
/// 1993).
fn refine_clearance(
    nlp: &mut CollocationNlp,
    previous: &Trajectory,
    round: u32,
    first_samples: usize,
) -> Result<Trajectory> {
    let (cfg, n) = (nlp.cfg, nlp.cfg.nodes);
    for i in 0..n {
        for c in 0..3 {
            nlp.z0[ix(i, c)] = previous.positions[i][c];
            nlp.z0[iv(i, c)] = previous.velocities[i][c];
            nlp.z0[ia(i, c)] = previous.accelerations[i][c];
        }
    }
    nlp.z0[9 * n] = previous.dt;
    let longest = previous
        .positions
        .windows(2)
        .map(|w| dist(w[0], w[1]))
        .fold(0.0, f64::max);
    // The first solve's samples stay among the new ones.
    let scale = 1usize << round.min(16);
    let spacing = cfg.sample_spacing / scale as f64;
    let k_seg = ((first_samples + 1) * scale - 1).max((longest / spacing).ceil() as usize - 1);
    nlp.alphas = (1..=k_seg).map(|k| k as f64 / (k_seg + 1) as f64).collect();
    // The start is a converged solution: a small initial barrier keeps Ipopt near it instead
    // of pushing it back to the middle of its bounds and re-solving from there.
    let mut t = solve_collocation(nlp, REFINE_MU_INIT.min(cfg.ipopt.mu_init))?;
    t.iterations += previous.iterations;
    Ok(t)
}

/// The collocation NLP of a warm start (start, `warm_path`, goal): its initial point, clearance
/// samples, corridor half-planes and altitude bounds.
#[allow(clippy::too_many_arguments)]
fn collocation_nlp<'a>(
    cfg: &'a PlannerConfig,
    vehicle: &'a Vehicle,
    wind: &'a dyn WindField,
    workspace: &'a Workspace<'a>,
    start: [f64; 3],
    goal: [f64; 3],
    warm_path: &[[f64; 3]],
    altitude_tube: Option<f64>,
) -> Result<CollocationNlp<'a>> {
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
    // Speed profile of the warm start: the still-air cruise speed plus the mean wind component
    // along the path (the steady optimum moves by roughly that much: 13.4 → 16.0 m/s in a
    // 4 m/s tailwind), flown at constant speed so the uniform Δt fits equal arc-length spacing.
    let along: f64 = pts
        .windows(2)
        .map(|w| {
            let d = dist(w[0], w[1]);
            if d <= 0.0 {
                return 0.0;
            }
            let m = [0, 1, 2].map(|c| 0.5 * (w[0][c] + w[1][c]));
            let wv = wind.value(m);
            (0..3).map(|c| wv[c] * (w[1][c] - w[0][c])).sum::<f64>()
        })
        .sum::<f64>()
        / length;
    let speed0 = (cfg.initial_speed + along).clamp(2.0, 0.8 * cfg.v_max);
    let dt0 = (length / ((n - 1) as f64 * speed0)).clamp(cfg.dt_min, cfg.dt_max);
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
    let half_planes = match workspace.corridor {
        None => Vec::new(),
        Some(poly) => poly.half_planes().ok_or_else(|| {
            Error::bad_arg(
                "corridor",
                "the corridor polygon is not convex; the optimizer needs a convex corridor",
                "pass a convex polygon, e.g. the rectangle of --corridor R",
            )
        })?,
    };
    // Enough samples that none is more than sample_spacing from the next: past a building edge a
    // straight segment whose samples are s apart can dip d_clr − √(d_clr² − s²/4) below the
    // clearance between them (0.4 m for s = 4 m, d_clr = 5 m).
    let seg_len = length / (n - 1) as f64;
    let k_seg = cfg
        .segment_samples
        .max((seg_len / cfg.sample_spacing).ceil() as usize - 1);
    let alphas = (1..=k_seg).map(|k| k as f64 / (k_seg + 1) as f64).collect();
    let z_bounds = pts
        .iter()
        .map(|p| match altitude_tube {
            Some(h) if h > 0.0 => [
                (p[2] - h).clamp(cfg.z_min, cfg.z_max),
                (p[2] + h).clamp(cfg.z_min, cfg.z_max),
            ],
            _ => [cfg.z_min, cfg.z_max],
        })
        .collect();
    Ok(CollocationNlp {
        cfg,
        vehicle,
        wind,
        workspace,
        start,
        goal,
        z0,
        energy_scale,
        alphas,
        half_planes,
        z_bounds,
        timing: CallbackTimes::default(),
    })
}

/// Solve a collocation NLP with the planner's Ipopt settings; a solve that does not converge
/// is an error.
fn solve_collocation(nlp: &mut CollocationNlp, mu_init: f64) -> Result<Trajectory> {
    let (cfg, n) = (nlp.cfg, nlp.cfg.nodes);
    let options = Options::default()
        .num("tol", cfg.ipopt.tol)
        .int("max_iter", cfg.ipopt.max_iter)
        .num("acceptable_tol", cfg.ipopt.acceptable_tol)
        .num("mu_init", mu_init)
        .str("mu_strategy", cfg.ipopt.mu_strategy.ipopt_name())
        .linear_solver(cfg.ipopt.linear_solver);
    let sol = ipopt::solve(nlp, &options)?.into_success("trajectory optimization")?;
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
        callback_times: nlp.timing,
    })
}

/// One warm start's outcome: its RRT path, the optimized trajectory (only if Ipopt reported
/// success), the post-check, and why it failed if it did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Candidate {
    pub index: usize,
    pub rrt: Option<RrtStats>,
    pub trajectory: Option<Trajectory>,
    pub check: Option<CheckReport>,
    pub error: Option<String>,
    /// The altitude tube the NLP kept this warm start in (m, ± around it), if any.
    #[serde(default)]
    pub altitude_tube_m: Option<f64>,
    /// Clearance refinements the trajectory went through (re-solves with denser clearance
    /// samples; at most `clearance_refinements` of the planner file).
    #[serde(default)]
    pub refinements: usize,
    /// Seconds spent in the RRT, the NLP and the post-check.
    pub rrt_s: f64,
    pub nlp_s: f64,
    pub check_s: f64,
}

impl Candidate {
    /// Solved (or acceptably solved) by Ipopt and passed the post-check.
    pub fn feasible(&self) -> bool {
        self.trajectory
            .as_ref()
            .is_some_and(|t| t.status.is_success())
            && self.check.as_ref().is_some_and(|c| c.feasible)
    }
}

/// Warm start `index` of the `count` of a mission ([`rrt::warm_start`]: RRT on seed stream
/// `index` of `seed`, at a spread cruise level for index ≥ 1), then the NLP, then the
/// post-check. Depends only on its arguments, so candidates can run anywhere (threads,
/// worker processes) and in any order with the same results.
#[allow(clippy::too_many_arguments)]
pub fn run_candidate(
    cfg: &PlannerConfig,
    vehicle: &Vehicle,
    wind: &dyn WindField,
    ws: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    seed: u64,
    index: usize,
    count: usize,
) -> Candidate {
    let mut c = Candidate {
        index,
        rrt: None,
        trajectory: None,
        check: None,
        error: None,
        altitude_tube_m: None,
        refinements: 0,
        rrt_s: 0.0,
        nlp_s: 0.0,
        check_s: 0.0,
    };
    let t0 = std::time::Instant::now();
    let path = rrt::warm_start(cfg, ws, start, goal, seed, index, count);
    c.rrt_s = t0.elapsed().as_secs_f64();
    let path = match path {
        Ok((p, stats)) => {
            c.rrt = Some(stats);
            p
        }
        Err(e) => {
            c.error = Some(e.to_string());
            return c;
        }
    };
    let t1 = std::time::Instant::now();
    let interior = &path[1..path.len() - 1];
    // Warm starts at a spread cruise level are optimized in a tube around it (see
    // optimize_within); warm start 0 and fallbacks to the RRT path get the whole band.
    let tube = c
        .rrt
        .as_ref()
        .and_then(|s| s.cruise_altitude_m)
        .map(|_| cfg.rrt.cruise_tube_m)
        .filter(|&h| h > 0.0);
    c.altitude_tube_m = tube;
    let solved = solve_warm_start(cfg, vehicle, wind, ws, start, goal, interior, tube);
    c.nlp_s = t1.elapsed().as_secs_f64();
    match solved {
        Ok((mut nlp, mut t)) => {
            let first_samples = nlp.alphas.len();
            let t2 = std::time::Instant::now();
            let mut report = check::check(cfg, vehicle, wind, ws, &t);
            c.check_s = t2.elapsed().as_secs_f64();
            // A solve that cut a roof edge between clearance samples is re-solved from where it
            // ended with samples twice as dense each round (refine_clearance), rather than
            // dropped: the low candidates, which pass closest to roofs, are the good ones in
            // head wind.
            let mut refine_error = None;
            while !report.feasible
                && clearance_violated(cfg, &report)
                && c.refinements < cfg.clearance_refinements
            {
                c.refinements += 1;
                let t3 = std::time::Instant::now();
                // The NLP's callback times keep adding up over its solves.
                let refined = refine_clearance(&mut nlp, &t, c.refinements as u32, first_samples);
                c.nlp_s += t3.elapsed().as_secs_f64();
                let refined = match refined {
                    Ok(r) => r,
                    Err(e) => {
                        refine_error = Some(format!("clearance refinement {}: {e}", c.refinements));
                        break;
                    }
                };
                let t4 = std::time::Instant::now();
                report = check::check(cfg, vehicle, wind, ws, &refined);
                c.check_s += t4.elapsed().as_secs_f64();
                t = refined;
            }
            if !report.feasible {
                c.error = Some(format!(
                    "post-check failed: {}{}",
                    report.violations.join("; "),
                    refine_error.map_or(String::new(), |e| format!(" ({e})"))
                ));
            }
            c.check = Some(report);
            c.trajectory = Some(t);
        }
        Err(e) => c.error = Some(e.to_string()),
    }
    c
}

/// The post-check found the trajectory closer to a building than d_clr − slack.
fn clearance_violated(cfg: &PlannerConfig, report: &CheckReport) -> bool {
    report
        .min_clearance_m
        .is_some_and(|d| d < cfg.clearance - cfg.check.clearance_slack)
}

/// Index (into `cands`) of the lowest planning-energy feasible candidate; ties go to the
/// lower warm-start index, so the choice does not depend on the order candidates finished in.
pub fn best_candidate(cands: &[Candidate]) -> Option<usize> {
    let key = |c: &Candidate| {
        (
            c.trajectory.as_ref().map_or(f64::INFINITY, |t| t.energy),
            c.index,
        )
    };
    cands
        .iter()
        .enumerate()
        .filter(|(_, c)| c.feasible())
        .min_by(|a, b| key(a.1).partial_cmp(&key(b.1)).expect("finite energies"))
        .map(|(k, _)| k)
}

#[cfg(test)]
mod tests;
