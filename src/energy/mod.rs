//! Quasi-steady multirotor power and trajectory energy (DESIGN.md §6; paper, appendix "Energy
//! Consumption Model", eqs. app_air_relative_velocity … app_trajectory_energy).
//!
//! Units: SI throughout. Velocities and wind in m/s, accelerations in m/s², forces in N, power
//! in W, time in s, energy in J (use [`J_PER_M_TO_WH_PER_KM`] for Wh/km).
//!
//! Per node, with ground velocity v, acceleration a and local wind w:
//! - v_a = v − w                                   (app_air_relative_velocity)
//! - D = −½ ρ C_d A_f ‖v_a‖ v_a                    (app_drag)
//! - T = m a − m g − D, g = (0, 0, −g)             (app_thrust_vector)
//! - t̂ = T / (‖T‖ + ε_T)                           (app_thrust_unit)
//! - v_c = v_a·t̂, v_ind = −½v_c + √((½v_c)² + ‖T‖/(2ρA))   (app_climb/induced_velocity)
//! - P = T·v_a + ‖T‖ v_ind + P_prof,hover (‖T‖/(m g))^{3/2}  (app_useful/induced/profile_power)
//! - E = Σ ½ (P_i + P_{i+1}) Δt                    (app_trajectory_energy)
//!
//! Smoothing, so an optimizer sees a C∞ function everywhere:
//! - ‖v_a‖ in the drag is replaced by √(‖v_a‖² + δ²). The relative drag error is δ²/(2‖v_a‖²):
//!   3·10⁻⁷ at cruise (13 m/s) for the default δ = 0.01 m/s; at zero airspeed the drag becomes a
//!   linear ½ρC_dA_f δ·v_a ≈ 10⁻³ N per m/s instead of having a kink.
//! - ‖T‖ is replaced by √(‖T‖² + ε_T²), which is > 0 so t̂, T^{3/2} and the square root in v_ind
//!   stay differentiable even in free fall. With ε_T = 10⁻⁶ N the change is below f64 resolution
//!   at any realistic thrust (hover needs 49 N).
//!
//! P depends on v and w only through v_a, so ∂P/∂w = −∂P/∂v. The gradient with respect to the
//! position comes from the wind field's spatial Jacobian: ∂P/∂x = (∂w/∂x)ᵀ ∂P/∂w.

use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::Path;

/// The shipped defaults (the paper's values), embedded so the binary works from any directory.
pub const DEFAULT_VEHICLE_TOML: &str = include_str!("../../configs/vehicle.toml");

/// 1 J/m = 1000 J/km = 1000/3600 Wh/km.
pub const J_PER_M_TO_WH_PER_KM: f64 = 1000.0 / 3600.0;

/// Vehicle and air parameters of the energy model.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Air density ρ, kg/m³.
    pub rho: f64,
    /// Drag coefficient C_d.
    pub drag_coefficient: f64,
    /// Frontal area A_f, m².
    pub frontal_area: f64,
    /// Mass m, kg.
    pub mass: f64,
    /// Total rotor disk area A, m².
    pub rotor_disk_area: f64,
    /// Gravity magnitude g, m/s².
    pub gravity: f64,
    /// Hover blade profile power P_prof,hover, W.
    pub profile_power_hover: f64,
    /// ε_T, N.
    pub thrust_epsilon: f64,
    /// δ, m/s.
    pub airspeed_smoothing: f64,
}

impl Default for Vehicle {
    fn default() -> Self {
        Vehicle::from_toml_str("", Path::new("configs/vehicle.toml"))
            .expect("the embedded configs/vehicle.toml is valid")
    }
}

/// Power at one node and its gradients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerGrad {
    /// P, W.
    pub power: f64,
    /// ∂P/∂v, W per m/s.
    pub d_velocity: [f64; 3],
    /// ∂P/∂a, W per m/s².
    pub d_acceleration: [f64; 3],
    /// ∂P/∂w, W per m/s (= −∂P/∂v).
    pub d_wind: [f64; 3],
}

/// Everything the power model computes at one node, for constraints that need T as well as P.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeState {
    pub air_velocity: [f64; 3],
    /// Thrust vector T, N.
    pub thrust: [f64; 3],
    /// Smoothed ‖T‖, N.
    pub thrust_magnitude: f64,
    pub power: f64,
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Vehicle {
    /// The shipped defaults with the keys of a user TOML text (if any) laid over them;
    /// `origin` names the user file in error messages.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let v: Vehicle =
            crate::config::overlay(DEFAULT_VEHICLE_TOML, Some((text, origin)), "vehicle file")?;
        v.validate(origin)?;
        Ok(v)
    }

    /// Load a user vehicle file; keys it omits keep their default values.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml_str(&text, path)
    }

    fn validate(&self, origin: &Path) -> Result<()> {
        let positive = [
            ("rho", self.rho),
            ("drag_coefficient", self.drag_coefficient),
            ("frontal_area", self.frontal_area),
            ("mass", self.mass),
            ("rotor_disk_area", self.rotor_disk_area),
            ("gravity", self.gravity),
            ("thrust_epsilon", self.thrust_epsilon),
            ("airspeed_smoothing", self.airspeed_smoothing),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::bad_file(
                    origin,
                    format!("\"{name}\" is {v}; it must be a positive finite number"),
                    format!("set \"{name}\" to a positive value (SI units)"),
                ));
            }
        }
        if !(self.profile_power_hover.is_finite() && self.profile_power_hover >= 0.0) {
            return Err(Error::bad_file(
                origin,
                format!(
                    "\"profile_power_hover\" is {}; it must be ≥ 0 W",
                    self.profile_power_hover
                ),
                "set \"profile_power_hover\" to the blade profile power in hover, in watts",
            ));
        }
        Ok(())
    }

    /// ½ ρ C_d A_f, kg/m.
    #[inline]
    fn drag_factor(&self) -> f64 {
        0.5 * self.rho * self.drag_coefficient * self.frontal_area
    }

    /// Air velocity, thrust and power at one node.
    pub fn node(&self, v: [f64; 3], a: [f64; 3], w: [f64; 3]) -> NodeState {
        let va = [v[0] - w[0], v[1] - w[1], v[2] - w[2]];
        let (thrust, tm) = self.thrust_of(va, a);
        let power = self.power_from(va, thrust, tm);
        NodeState {
            air_velocity: va,
            thrust,
            thrust_magnitude: tm,
            power,
        }
    }

    fn thrust_of(&self, va: [f64; 3], a: [f64; 3]) -> ([f64; 3], f64) {
        let k = self.drag_factor();
        let s = (dot(va, va) + self.airspeed_smoothing.powi(2)).sqrt();
        let m = self.mass;
        // T = m a − m g − D with g = (0,0,−g) and −D = k s v_a.
        let t = [
            m * a[0] + k * s * va[0],
            m * a[1] + k * s * va[1],
            m * a[2] + m * self.gravity + k * s * va[2],
        ];
        let tm = (dot(t, t) + self.thrust_epsilon.powi(2)).sqrt();
        (t, tm)
    }

    fn power_from(&self, va: [f64; 3], t: [f64; 3], tm: f64) -> f64 {
        let vc = dot(va, t) / (tm + self.thrust_epsilon);
        let r = (0.25 * vc * vc + tm / (2.0 * self.rho * self.rotor_disk_area)).sqrt();
        let v_ind = -0.5 * vc + r;
        let mg = self.mass * self.gravity;
        dot(t, va) + tm * v_ind + self.profile_power_hover * (tm / mg).powf(1.5)
    }

    /// P(v, a, w), W.
    pub fn power(&self, v: [f64; 3], a: [f64; 3], w: [f64; 3]) -> f64 {
        self.node(v, a, w).power
    }

    /// P and its analytic gradient with respect to v, a and w.
    pub fn power_grad(&self, v: [f64; 3], a: [f64; 3], w: [f64; 3]) -> PowerGrad {
        let va = [v[0] - w[0], v[1] - w[1], v[2] - w[2]];
        let (t, tm) = self.thrust_of(va, a);
        let eps = self.thrust_epsilon;
        let two_rho_a = 2.0 * self.rho * self.rotor_disk_area;
        let mg = self.mass * self.gravity;

        let denom = tm + eps;
        let va_t = dot(va, t);
        let vc = va_t / denom;
        let r = (0.25 * vc * vc + tm / two_rho_a).sqrt();
        let v_ind = -0.5 * vc + r;
        let profile = self.profile_power_hover * (tm / mg).powf(1.5);
        let power = va_t + tm * v_ind + profile;

        // Partial derivatives of the intermediate quantities.
        let dvind_dvc = -0.5 + vc / (4.0 * r);
        let dvind_dtm = 1.0 / (2.0 * two_rho_a * r);
        let dprof_dtm = 1.5 * self.profile_power_hover / mg * (tm / mg).sqrt();
        // Coefficient of ∂‖T‖/∂T = T/‖T‖ in ∂P/∂T.
        let through_tm = v_ind + tm * dvind_dtm + dprof_dtm;
        let c_vc = tm * dvind_dvc;

        // ∂P/∂T holding v_a fixed: v_a + through_tm·T/‖T‖ + c_vc·∂v_c/∂T, where
        // ∂v_c/∂T = v_a/(‖T‖+ε) − v_a·T/(‖T‖+ε)² · T/‖T‖.
        let mut dp_dt = [0.0; 3];
        for c in 0..3 {
            let dtm = t[c] / tm;
            let dvc = va[c] / denom - va_t / (denom * denom) * dtm;
            dp_dt[c] = va[c] + through_tm * dtm + c_vc * dvc;
        }
        // ∂P/∂v_a holding T fixed: T + c_vc·t̂.
        let mut dp_dva = [0.0; 3];
        for c in 0..3 {
            dp_dva[c] = t[c] + c_vc * t[c] / denom;
        }
        // T depends on v_a through −D: ∂T/∂v_a = k (s I + v_a v_aᵀ / s), symmetric.
        let k = self.drag_factor();
        let s = (dot(va, va) + self.airspeed_smoothing.powi(2)).sqrt();
        let va_dpdt = dot(va, dp_dt);
        for c in 0..3 {
            dp_dva[c] += k * (s * dp_dt[c] + va[c] * va_dpdt / s);
        }
        let m = self.mass;
        PowerGrad {
            power,
            d_velocity: dp_dva,
            d_acceleration: [m * dp_dt[0], m * dp_dt[1], m * dp_dt[2]],
            d_wind: [-dp_dva[0], -dp_dva[1], -dp_dva[2]],
        }
    }

    /// ‖T‖² (the raw, unsmoothed square, N²) and its gradients with respect to v and a; the
    /// gradient with respect to w is minus the one with respect to v. Used for the thrust limit
    /// ‖T‖ ≤ T_max, written squared so it is smooth.
    pub fn thrust_squared_grad(
        &self,
        v: [f64; 3],
        a: [f64; 3],
        w: [f64; 3],
    ) -> (f64, [f64; 3], [f64; 3]) {
        let va = [v[0] - w[0], v[1] - w[1], v[2] - w[2]];
        let (t, _) = self.thrust_of(va, a);
        let k = self.drag_factor();
        let s = (dot(va, va) + self.airspeed_smoothing.powi(2)).sqrt();
        let va_t = dot(va, t);
        // ∂‖T‖²/∂v_a = 2 (∂T/∂v_a)ᵀ T with ∂T/∂v_a = k (s I + v_a v_aᵀ / s).
        let d_v = [0, 1, 2].map(|c| 2.0 * k * (s * t[c] + va[c] * va_t / s));
        let d_a = [0, 1, 2].map(|c| 2.0 * self.mass * t[c]);
        (dot(t, t), d_v, d_a)
    }

    /// Hover power: v = a = w = 0.
    pub fn hover_power(&self) -> f64 {
        self.power([0.0; 3], [0.0; 3], [0.0; 3])
    }
}

/// Trapezoidal energy E = Σ ½ (P_i + P_{i+1}) Δt for a uniform step Δt (s), in J.
pub fn trapezoidal_energy(powers: &[f64], dt: f64) -> f64 {
    powers.windows(2).map(|p| 0.5 * (p[0] + p[1]) * dt).sum()
}

/// ∂E/∂P_i of the trapezoidal rule: Δt/2 at the ends, Δt inside (for N ≥ 2); ∂E/∂Δt = E/Δt.
pub fn trapezoidal_weight(i: usize, n: usize, dt: f64) -> f64 {
    if n < 2 {
        0.0
    } else if i == 0 || i == n - 1 {
        0.5 * dt
    } else {
        dt
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Energy per ground distance (J/m) of steady level flight at ground speed `ground` along +x
    /// with a uniform wind `wind_x` along +x.
    fn level_energy_per_metre(veh: &Vehicle, ground: f64, wind_x: f64) -> f64 {
        veh.power([ground, 0.0, 0.0], [0.0; 3], [wind_x, 0.0, 0.0]) / ground
    }

    /// Golden-section minimization of a unimodal f on [lo, hi].
    fn golden_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> (f64, f64) {
        let inv_phi = (5f64.sqrt() - 1.0) / 2.0;
        let mut c = hi - inv_phi * (hi - lo);
        let mut d = lo + inv_phi * (hi - lo);
        let (mut fc, mut fd) = (f(c), f(d));
        while hi - lo > 1e-9 {
            if fc < fd {
                hi = d;
                d = c;
                fd = fc;
                c = hi - inv_phi * (hi - lo);
                fc = f(c);
            } else {
                lo = c;
                c = d;
                fc = fd;
                d = lo + inv_phi * (hi - lo);
                fd = f(d);
            }
        }
        let x = 0.5 * (lo + hi);
        (x, f(x))
    }

    #[test]
    fn default_file_has_the_papers_values() {
        let v = Vehicle::default();
        assert_eq!(v.rho, 1.18);
        assert_eq!(v.drag_coefficient, 1.0);
        assert_eq!(v.frontal_area, 0.16);
        assert_eq!(v.mass, 5.0);
        assert_eq!(v.rotor_disk_area, 0.5);
        assert_eq!(v.gravity, 9.81);
        assert_eq!(v.profile_power_hover, 100.0);
    }

    #[test]
    fn hover_power_is_416_24_w() {
        let p = Vehicle::default().hover_power();
        eprintln!("hover power {p:.4} W");
        assert_abs_diff_eq!(p, 416.24, epsilon = 0.005);
    }

    #[test]
    fn level_flight_optima_match_closed_form_checks() {
        let veh = Vehicle::default();
        // (wind along the track, m/s; optimal ground speed, m/s; Wh/km) from DESIGN.md §6.
        for (wind, v_ref, whkm_ref) in [
            (0.0, 13.38, 12.12),
            (4.0, 16.04, 9.22),
            (-4.0, 11.18, 16.83),
        ] {
            let (v, e) = golden_min(|g| level_energy_per_metre(&veh, g, wind), 2.0, 40.0);
            let whkm = e * J_PER_M_TO_WH_PER_KM;
            eprintln!("wind {wind:+} m/s: optimum {v:.4} m/s, {whkm:.4} Wh/km");
            assert_abs_diff_eq!(v, v_ref, epsilon = 0.005);
            assert_abs_diff_eq!(whkm, whkm_ref, epsilon = 0.005);
        }
    }

    #[test]
    fn gradients_match_central_differences() {
        let veh = Vehicle::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let mut r3 = |s: f64| [0, 1, 2].map(|_| rng.gen_range(-s..s));
            let v = r3(20.0);
            let a = r3(6.0);
            let w = r3(8.0);
            let g = veh.power_grad(v, a, w);
            assert_abs_diff_eq!(g.power, veh.power(v, a, w), epsilon = 1e-9);
            for c in 0..3 {
                let bump = |x: [f64; 3], d: f64| {
                    let mut y = x;
                    y[c] += d;
                    y
                };
                let fd_v = (veh.power(bump(v, h), a, w) - veh.power(bump(v, -h), a, w)) / (2.0 * h);
                let fd_a = (veh.power(v, bump(a, h), w) - veh.power(v, bump(a, -h), w)) / (2.0 * h);
                let fd_w = (veh.power(v, a, bump(w, h)) - veh.power(v, a, bump(w, -h))) / (2.0 * h);
                for (an, fd) in [
                    (g.d_velocity[c], fd_v),
                    (g.d_acceleration[c], fd_a),
                    (g.d_wind[c], fd_w),
                ] {
                    let rel = (an - fd).abs() / fd.abs().max(1.0);
                    worst = worst.max(rel);
                }
            }
        }
        eprintln!("power gradient: worst relative FD error {worst:.2e}");
        assert!(worst < 1e-6, "worst relative FD error {worst:e}");
    }

    #[test]
    fn thrust_squared_gradient_matches_central_differences() {
        let veh = Vehicle::default();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let h = 1e-6;
        for _ in 0..100 {
            let mut r3 = |s: f64| [0, 1, 2].map(|_| rng.gen_range(-s..s));
            let (v, a, w) = (r3(20.0), r3(6.0), r3(8.0));
            let (t2, d_v, d_a) = veh.thrust_squared_grad(v, a, w);
            let tm = veh.node(v, a, w).thrust_magnitude;
            assert_abs_diff_eq!(t2.sqrt(), tm, epsilon = 1e-9);
            let f = |v: [f64; 3], a: [f64; 3]| veh.thrust_squared_grad(v, a, w).0;
            for c in 0..3 {
                let (mut vp, mut vm, mut ap, mut am) = (v, v, a, a);
                vp[c] += h;
                vm[c] -= h;
                ap[c] += h;
                am[c] -= h;
                let fd_v = (f(vp, a) - f(vm, a)) / (2.0 * h);
                let fd_a = (f(v, ap) - f(v, am)) / (2.0 * h);
                assert!((d_v[c] - fd_v).abs() < 1e-5 * fd_v.abs().max(1.0));
                assert!((d_a[c] - fd_a).abs() < 1e-5 * fd_a.abs().max(1.0));
            }
        }
    }

    #[test]
    fn smoothing_keeps_gradients_finite_at_singular_points() {
        let veh = Vehicle::default();
        // Zero airspeed (hover) and zero thrust (free fall: a = g).
        for (v, a) in [([0.0; 3], [0.0; 3]), ([0.0; 3], [0.0, 0.0, -9.81])] {
            let g = veh.power_grad(v, a, [0.0; 3]);
            assert!(g.power.is_finite());
            for c in 0..3 {
                assert!(g.d_velocity[c].is_finite() && g.d_acceleration[c].is_finite());
            }
        }
    }

    #[test]
    fn trapezoid_of_constant_power_is_power_times_duration() {
        let p = vec![416.24; 11];
        assert_abs_diff_eq!(trapezoidal_energy(&p, 0.5), 416.24 * 5.0, epsilon = 1e-9);
        let w: f64 = (0..11).map(|i| trapezoidal_weight(i, 11, 0.5)).sum();
        assert_abs_diff_eq!(w, 5.0, epsilon = 1e-12);
    }

    #[test]
    fn bad_vehicle_file_is_a_clear_error() {
        let text = DEFAULT_VEHICLE_TOML.replace("mass = 5.0", "mass = -5.0");
        let e = Vehicle::from_toml_str(&text, Path::new("v.toml")).unwrap_err();
        assert!(e.to_string().contains("\"mass\""), "{e}");
        let e = Vehicle::from_toml_str("rho_typo = 1.0", Path::new("v.toml")).unwrap_err();
        assert!(e.to_string().contains("v.toml"), "{e}");
        // A partial file overrides only what it names.
        let v = Vehicle::from_toml_str("mass = 6.5", Path::new("v.toml")).unwrap();
        assert_eq!((v.mass, v.rho), (6.5, 1.18));
    }
}
