//! Post-check of an optimized trajectory, independent of what Ipopt reports: the node polyline
//! is sampled densely (≤ `spacing` m) against the SDF, the domain, the flight band and the
//! corridor, and every node against the vehicle limits and the collocation equations. The NLP
//! only sees clearance at nodes and K_seg samples per segment, so this is what catches a segment
//! that cuts a corner between samples.

use super::{PlannerConfig, Trajectory, Workspace, dist};
use crate::energy::Vehicle;
use crate::windfield::WindField;
use serde::{Deserialize, Serialize};

/// Post-check tolerances (configs/planner.toml, table [check]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckSettings {
    pub spacing: f64,
    pub clearance_slack: f64,
    pub limit_rel_tol: f64,
}

/// Worst values found along a trajectory, and whether they are within the limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckReport {
    pub feasible: bool,
    /// Points sampled along the polyline.
    pub samples: usize,
    /// Smallest interpolated SDF along the polyline, m (None without buildings), and where.
    pub min_clearance_m: Option<f64>,
    pub min_clearance_at: Option<[f64; 3]>,
    pub min_z_m: f64,
    pub max_z_m: f64,
    /// Largest airspeed |v − w_p(x)| (m/s), |a| (m/s²) and |T| (N) over the nodes.
    pub max_airspeed_ms: f64,
    pub max_acceleration_ms2: f64,
    pub max_thrust_n: f64,
    /// Largest collocation residuals: position (m) and velocity (m/s).
    pub max_position_defect_m: f64,
    pub max_velocity_defect_ms: f64,
    /// One line per violated limit (empty when feasible).
    pub violations: Vec<String>,
}

/// Check `t` against `cfg`'s limits in workspace `ws` under the planning wind `wind`.
pub fn check(
    cfg: &PlannerConfig,
    vehicle: &Vehicle,
    wind: &dyn WindField,
    ws: &Workspace,
    t: &Trajectory,
) -> CheckReport {
    let tol = cfg.check.limit_rel_tol;
    let mut violations = Vec::new();
    let mut samples = 0;
    let mut min_clr = f64::INFINITY;
    let mut min_at = None;
    let (mut min_z, mut max_z) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut outside = None;
    let pad = |range: [f64; 2]| tol * (range[1] - range[0]).abs().max(1.0);
    let (px, py, pz) = (
        pad(ws.x_range),
        pad(ws.y_range),
        pad([cfg.z_min, cfg.z_max]),
    );
    let half_planes = ws.corridor.and_then(|c| c.half_planes());
    for (i, w) in t.positions.windows(2).enumerate() {
        let parts = (dist(w[0], w[1]) / cfg.check.spacing).ceil().max(1.0) as usize;
        // The last segment also takes its end point.
        let last = if i + 2 == t.positions.len() {
            parts
        } else {
            parts - 1
        };
        for k in 0..=last {
            let al = k as f64 / parts as f64;
            let p = [0, 1, 2].map(|c| (1.0 - al) * w[0][c] + al * w[1][c]);
            samples += 1;
            if let Some(sdf) = ws.sdf {
                let d = sdf.sample(p).0;
                if d < min_clr {
                    min_clr = d;
                    min_at = Some(p);
                }
            }
            min_z = min_z.min(p[2]);
            max_z = max_z.max(p[2]);
            let in_box = p[0] >= ws.x_range[0] - px
                && p[0] <= ws.x_range[1] + px
                && p[1] >= ws.y_range[0] - py
                && p[1] <= ws.y_range[1] + py;
            let in_corridor = match (&half_planes, ws.corridor) {
                (Some(hp), _) => hp
                    .iter()
                    .all(|(n, b)| n[0] * p[0] + n[1] * p[1] <= b + px.max(py)),
                (None, Some(poly)) => poly.contains([p[0], p[1]]),
                (None, None) => true,
            };
            if outside.is_none() && !(in_box && in_corridor) {
                outside = Some(p);
            }
        }
    }
    if let Some(p) = outside {
        violations.push(format!(
            "leaves the domain{} at {p:?} m",
            if ws.corridor.is_some() {
                " or the corridor"
            } else {
                ""
            }
        ));
    }
    if ws.sdf.is_some() && min_clr < cfg.clearance - cfg.check.clearance_slack {
        violations.push(format!(
            "comes within {min_clr:.2} m of a building at {:?} m (clearance {} m, slack {} m)",
            min_at.unwrap_or_default(),
            cfg.clearance,
            cfg.check.clearance_slack
        ));
    }
    if min_z < cfg.z_min - pz || max_z > cfg.z_max + pz {
        violations.push(format!(
            "altitude {min_z:.2}–{max_z:.2} m leaves the flight band {}–{} m",
            cfg.z_min, cfg.z_max
        ));
    }
    let (mut max_air, mut max_acc, mut max_thr): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for i in 0..t.positions.len() {
        let w = wind.value(t.positions[i]);
        let s = vehicle.node(t.velocities[i], t.accelerations[i], w);
        max_air = max_air.max(norm(s.air_velocity));
        max_acc = max_acc.max(norm(t.accelerations[i]));
        max_thr = max_thr.max(norm(s.thrust));
    }
    for (name, value, limit, unit) in [
        ("airspeed", max_air, cfg.v_max, "m/s"),
        ("acceleration", max_acc, cfg.a_max, "m/s²"),
        ("thrust", max_thr, cfg.t_max, "N"),
    ] {
        if value > limit * (1.0 + tol) {
            violations.push(format!("{name} {value:.3} {unit} exceeds {limit} {unit}"));
        }
    }
    if !(t.dt >= cfg.dt_min * (1.0 - tol) && t.dt <= cfg.dt_max * (1.0 + tol)) {
        violations.push(format!(
            "time step {} s is outside [{}, {}] s",
            t.dt, cfg.dt_min, cfg.dt_max
        ));
    }
    let (mut dx_max, mut dv_max): (f64, f64) = (0.0, 0.0);
    let mut defect_bad = false;
    for i in 0..t.positions.len().saturating_sub(1) {
        let (x0, x1) = (t.positions[i], t.positions[i + 1]);
        let (v0, v1) = (t.velocities[i], t.velocities[i + 1]);
        let (a0, a1) = (t.accelerations[i], t.accelerations[i + 1]);
        let dx = norm([0, 1, 2].map(|c| x1[c] - x0[c] - 0.5 * (v0[c] + v1[c]) * t.dt));
        let dv = norm([0, 1, 2].map(|c| v1[c] - v0[c] - 0.5 * (a0[c] + a1[c]) * t.dt));
        dx_max = dx_max.max(dx);
        dv_max = dv_max.max(dv);
        // Relative to the step itself, with a floor of 1 m and 1 m/s.
        defect_bad |= dx > tol * dist(x0, x1).max(1.0) || dv > tol * dist(v0, v1).max(1.0);
    }
    if defect_bad {
        violations.push(format!(
            "collocation residuals {dx_max:.2e} m / {dv_max:.2e} m/s exceed the tolerance"
        ));
    }
    let all_finite = t
        .positions
        .iter()
        .chain(&t.velocities)
        .chain(&t.accelerations)
        .flatten()
        .all(|v| v.is_finite())
        && t.dt.is_finite()
        && t.energy.is_finite();
    if !all_finite {
        violations.push("contains non-finite values".into());
    }
    CheckReport {
        feasible: violations.is_empty(),
        samples,
        min_clearance_m: ws.sdf.map(|_| min_clr),
        min_clearance_at: min_at,
        min_z_m: min_z,
        max_z_m: max_z,
        max_airspeed_ms: max_air,
        max_acceleration_ms2: max_acc,
        max_thrust_n: max_thr,
        max_position_defect_m: dx_max,
        max_velocity_defect_ms: dv_max,
        violations,
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
