//! One time step of the fractional-step scheme: impose boundary values, advect
//! (semi-Lagrangian), diffuse (Smagorinsky LES + wall stress), balance the outflow mass, project.
//! The time step is fixed from a CFL number on the fastest expected speed.

use super::advection::advect;
use super::boundary::{self, Inflow, TopBoundary};
use super::les::{self, LesParams, LesState};
use super::mac::{Comp, MacGrid, Role, Velocity};
use super::poisson::SolveStats;
use super::profile::InflowProfile;
use super::projection::{self, Projection};
use crate::error::{Error, Result};
use crate::wind::Wind;
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Numerical settings of the solver; [`SolverSettings::default`] has those of `configs/cfd.toml`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverSettings {
    /// CFL number Δt·U_max/Δx on the horizontal spacing.
    pub cfl: f64,
    /// Smagorinsky constant C_s.
    pub smagorinsky: f64,
    /// Roughness length of ground and roofs, m.
    pub z0: f64,
    /// Inflow perturbation amplitude relative to the local profile speed.
    pub perturbation: f64,
    /// Pressure solve tolerance: max |∇·u|·Δx/U after projection.
    pub divergence_tol: f64,
    pub seed: u64,
    /// The advected-value interpolant (docs/cfd.md, "Advection"). The default is left out of
    /// the serialized settings (the solver version says which it is); validation runs can
    /// choose the monotone cubic of solver version 3 for comparison.
    #[serde(default, skip_serializing_if = "Interpolant::is_default")]
    pub interpolant: Interpolant,
    /// The top boundary; left out of the serialized settings when it is the default free-slip
    /// lid, so the settings (and checkpoint fingerprints) of earlier runs read the same.
    #[serde(default, skip_serializing_if = "TopBoundary::is_default")]
    pub top: TopBoundary,
}

impl Default for SolverSettings {
    /// The `[solver]` table of `configs/cfd.toml`, the roughness of the inflow profile
    /// ([`super::run::Z0_M`]), seed 0 and the default interpolant.
    fn default() -> Self {
        let d = &super::defaults::defaults().solver;
        SolverSettings {
            cfl: d.cfl,
            smagorinsky: d.smagorinsky,
            z0: super::run::Z0_M,
            perturbation: d.perturbation,
            divergence_tol: d.divergence_tol,
            seed: 0,
            interpolant: Interpolant::default(),
            top: super::defaults::defaults().domain.top_boundary,
        }
    }
}

/// How the semi-Lagrangian step reads the advected velocity at a departure point.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolant {
    /// Tensor-product Catmull–Rom cubic without slope limiting, clamped to the range of the
    /// 8 samples of the cell (`interp::clamped_cubic_3d`): keeps the extrema at samples that
    /// monotone slopes flatten. The solver's default since version 4.
    #[default]
    ClampedCubic,
    /// Tensor-product monotone cubic (Fritsch–Carlson limited slopes, SIMD kernels): the
    /// default up to solver version 3, kept for comparisons.
    MonotoneCubic,
}

impl Interpolant {
    pub fn is_default(&self) -> bool {
        *self == Interpolant::default()
    }

    /// For sidecars.
    pub fn describe(&self) -> &'static str {
        match self {
            Interpolant::ClampedCubic => {
                "semi-Lagrangian, RK2 back-trace, Catmull–Rom cubic clamped to the cell's corners"
            }
            Interpolant::MonotoneCubic => {
                "semi-Lagrangian, RK2 back-trace, monotone cubic (Fritsch–Carlson) interpolation"
            }
        }
    }
}

/// Speed-up over the inflow top speed the time step allows for (flow over roofs).
pub const SPEED_UP_ALLOWANCE: f64 = 1.5;
/// A field faster than this many times the inflow top speed has diverged.
const DIVERGED_FACTOR: f64 = 10.0;

#[derive(Clone, Copy, Debug, Default)]
pub struct StepReport {
    pub poisson: SolveStats,
    /// max |∇·u| after projection, 1/s.
    pub max_divergence: f64,
    /// Outflow mass correction applied before projection, m/s.
    pub outflow_correction: f64,
    /// Cells whose eddy viscosity hit the diffusion stability cap.
    pub viscosity_capped: usize,
    pub max_speed: f64,
    /// Wall seconds in advection, LES + diffusion, and projection.
    pub seconds: [f64; 3],
    /// CPU seconds of the whole process (all threads) in the same three phases; NaN where
    /// the process CPU clock cannot be read. Unlike wall time, these hardly depend on what
    /// else runs on the machine.
    pub cpu_seconds: [f64; 3],
}

/// CPU seconds (user + system, all threads) this process has used, from /proc/self/stat
/// (Linux, proc(5): fields 14 and 15, in clock ticks of 1/USER_HZ = 1/100 s on every Linux
/// ABI); NaN elsewhere.
pub fn process_cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // The command name (field 2) is in parentheses and may contain spaces; fields from 3 on
    // follow the last ')'.
    let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
        return f64::NAN;
    };
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let tick = |n: usize| fields.get(n - 3).and_then(|v| v.parse::<u64>().ok());
    match (tick(14), tick(15)) {
        (Some(u), Some(s)) => (u + s) as f64 / 100.0,
        _ => f64::NAN,
    }
}

fn divergence_tol_abs(s: &SolverSettings, wind: &Wind, g: &MacGrid) -> f64 {
    s.divergence_tol * wind.speed / g.dx.min(g.dy)
}

pub struct Simulation {
    pub grid: MacGrid,
    pub inflow: Inflow,
    pub vel: Velocity,
    scratch: Velocity,
    les_state: LesState,
    pub projection: Projection,
    pub les: LesParams,
    pub settings: SolverSettings,
    pub dt: f64,
    pub step: u64,
    pub time: f64,
    /// Fastest inflow speed in the domain's height, m/s: the speed at the top for the power
    /// law and increasing tables, the peak of a channel profile.
    pub top_speed: f64,
    pub wind: Wind,
}

impl Simulation {
    /// Set up the flow over `solid` (C-order [nz][ny][nx], 1 = building) on the given grid,
    /// starting from the inflow profile everywhere, made divergence-free.
    pub fn new(
        dims: [usize; 3],
        spacing: [f64; 3],
        solid: &[u8],
        wind: Wind,
        settings: SolverSettings,
    ) -> Result<Self> {
        Self::with_profile(dims, spacing, solid, wind, settings, None)
    }

    /// As [`Simulation::new`], with a prescribed inflow profile instead of the power law
    /// (`wind.speed` then only sets the scales: divergence tolerance, flow-through time).
    pub fn with_profile(
        dims: [usize; 3],
        spacing: [f64; 3],
        solid: &[u8],
        wind: Wind,
        settings: SolverSettings,
        profile: Option<InflowProfile>,
    ) -> Result<Self> {
        let [nx, ny, nz] = dims;
        let [dx, dy, dz] = spacing;
        if !(wind.speed.is_finite() && wind.speed > 0.0) {
            return Err(Error::bad_arg(
                "--wind",
                format!(
                    "speed {} m/s: the CFD needs a positive inflow speed",
                    wind.speed
                ),
                "give a speed above 0, e.g. --wind 4,270",
            ));
        }
        let sides = boundary::classify(wind.toward());
        let grid = MacGrid::new(nx, ny, nz, dx, dy, dz, solid, sides);
        let top_speed = match &profile {
            Some(p) => p.max_speed_below(nz as f64 * dz),
            None => wind.profile_speed(nz as f64 * dz),
        };
        let inflow =
            Inflow::with_table(&grid, &wind, settings.perturbation, settings.seed, profile);
        let dt = settings.cfl * dx.min(dy) / (SPEED_UP_ALLOWANCE * top_speed);
        let mut vel = Velocity::zeros(&grid);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(settings.seed ^ 0x005e_ed0f_1e1d);
        for c in Comp::ALL {
            let [ni, nj, nk] = grid.dims(c);
            let roles = grid.roles(c).to_vec();
            let data = vel.comp_mut(c);
            for k in 0..nk {
                for j in 0..nj {
                    for i in 0..ni {
                        let n = (k * nj + j) * ni + i;
                        if matches!(roles[n], Role::Open | Role::Outflow) {
                            let z = (k as f64 + c.offset()[2]) * dz;
                            let base = inflow.value_at(c, z);
                            let scale = inflow
                                .value_at(Comp::U, z)
                                .hypot(inflow.value_at(Comp::V, z));
                            data[n] = base
                                + settings.perturbation * scale * (2.0 * rng.r#gen::<f64>() - 1.0);
                        }
                    }
                }
            }
        }
        inflow.apply(&grid, &mut vel);
        if settings.top == TopBoundary::Open {
            boundary::impose_open_top(&grid, &mut vel);
        }
        boundary::correct_outflow_mass(&grid, &mut vel);
        let mut projection = Projection::new(&grid);
        let scratch = vel.clone();
        let les = LesParams {
            smagorinsky: settings.smagorinsky,
            z0: settings.z0,
        };
        let les_state = LesState::new(&grid, &les);
        let tol = divergence_tol_abs(&settings, &wind, &grid);
        projection.project(&grid, &mut vel, tol)?;
        Ok(Simulation {
            grid,
            inflow,
            vel,
            scratch,
            les_state,
            projection,
            les,
            settings,
            dt,
            step: 0,
            time: 0.0,
            top_speed,
            wind,
        })
    }

    /// Start again from the velocity `vel` (a precursor's flow interpolated to this grid,
    /// `precursor::prolong`): impose the boundary values, balance the outflow and project, as
    /// for the initial state of [`Simulation::new`]. Step and time stay where they are.
    pub fn restart_from(&mut self, vel: Velocity) -> Result<SolveStats> {
        let g = &self.grid;
        self.vel = vel;
        self.inflow.apply(g, &mut self.vel);
        if self.settings.top == TopBoundary::Open {
            boundary::impose_open_top(g, &mut self.vel);
        }
        boundary::correct_outflow_mass(g, &mut self.vel);
        let tol = self.divergence_tol_abs();
        self.projection
            .project(g, &mut self.vel, tol)
            .map_err(|e| Error::Numerical(format!("projecting the precursor's flow: {e}")))
    }

    /// The absolute divergence tolerance, 1/s.
    pub fn divergence_tol_abs(&self) -> f64 {
        divergence_tol_abs(&self.settings, &self.wind, &self.grid)
    }

    pub fn step(&mut self) -> Result<StepReport> {
        let g = &self.grid;
        let c0 = process_cpu_seconds();
        let t0 = Instant::now();
        self.inflow.advance(self.step, self.dt);
        self.inflow.apply(g, &mut self.vel);
        let open_top = self.settings.top == TopBoundary::Open;
        if open_top {
            // `apply` zeroed the fixed top faces; the back-traces see the open top's flux.
            boundary::impose_open_top(g, &mut self.vel);
        }
        advect(
            g,
            &self.vel,
            &self.inflow,
            self.dt,
            self.settings.interpolant,
            &mut self.scratch,
        );
        let t1 = Instant::now();
        let c1 = process_cpu_seconds();
        let capped = les::eddy_viscosity(g, &self.scratch, self.dt, &mut self.les_state);
        les::diffuse(
            g,
            &self.scratch,
            &mut self.les_state,
            &self.les,
            self.dt,
            &mut self.vel,
        );
        if open_top {
            boundary::impose_open_top(g, &mut self.vel);
        }
        boundary::prevent_backflow(g, &mut self.vel);
        let outflow_correction = boundary::correct_outflow_mass(g, &mut self.vel);
        let t2 = Instant::now();
        let c2 = process_cpu_seconds();
        let tol = self.divergence_tol_abs();
        let poisson = self
            .projection
            .project(g, &mut self.vel, tol)
            .map_err(|e| {
                Error::Numerical(format!("step {} (t = {:.1} s): {e}", self.step, self.time))
            })?;
        let t3 = Instant::now();
        let c3 = process_cpu_seconds();
        let max_speed = self.max_speed();
        if !max_speed.is_finite() || max_speed > DIVERGED_FACTOR * self.top_speed {
            return Err(Error::Numerical(format!(
                "the flow diverged at step {} (t = {:.1} s): max speed {max_speed:.3e} m/s against \
                 a fastest inflow of {:.2} m/s; lower --cfl",
                self.step, self.time, self.top_speed
            )));
        }
        self.step += 1;
        self.time += self.dt;
        Ok(StepReport {
            poisson,
            max_divergence: poisson.residual_max,
            outflow_correction,
            viscosity_capped: capped,
            max_speed,
            seconds: [
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t3 - t2).as_secs_f64(),
            ],
            cpu_seconds: [c1 - c0, c2 - c1, c3 - c2],
        })
    }

    /// max |u| over all faces of every component (NaN if any value is NaN).
    pub fn max_speed(&self) -> f64 {
        let m = |v: &[f64]| super::poisson::max_abs(v);
        if !self.vel.all_finite() {
            return f64::NAN;
        }
        m(&self.vel.u).max(m(&self.vel.v)).max(m(&self.vel.w))
    }

    pub fn max_divergence(&self) -> f64 {
        projection::max_divergence(&self.grid, &self.vel)
    }
}
