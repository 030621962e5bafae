//! The solver's default parameters, read from the built-in `configs/cfd.toml`.

use serde::Deserialize;
use std::sync::OnceLock;

/// `configs/cfd.toml`, as built into the binary.
pub const DEFAULT_CFD_TOML: &str = include_str!("../../configs/cfd.toml");

/// The tables of `configs/cfd.toml`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CfdDefaults {
    pub solver: SolverDefaults,
    pub schedule: ScheduleDefaults,
    pub domain: DomainDefaults,
}

/// `[solver]`: see `solver::SolverSettings`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverDefaults {
    pub cfl: f64,
    pub smagorinsky: f64,
    pub perturbation: f64,
    pub divergence_tol: f64,
}

/// `[schedule]`, in flow-through times: see `run::Schedule`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleDefaults {
    pub precursor_flow_throughs: f64,
    pub spinup_flow_throughs: f64,
    /// The fine spin-up when the precursor is switched off (`--precursor 0`).
    pub spinup_without_precursor_flow_throughs: f64,
    pub average_flow_throughs: f64,
    pub max_average_flow_throughs: f64,
    pub window_flow_throughs: f64,
    pub mean_tol: f64,
}

/// `[domain]`: see `run::Domain`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainDefaults {
    pub margin_m: f64,
    pub top_over_hmax: f64,
    pub top_boundary: super::boundary::TopBoundary,
}

/// The built-in defaults (parsed once).
pub fn defaults() -> &'static CfdDefaults {
    static PARSED: OnceLock<CfdDefaults> = OnceLock::new();
    PARSED.get_or_init(|| {
        toml::from_str(DEFAULT_CFD_TOML).expect("the built-in configs/cfd.toml is valid")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_defaults_parse_into_usable_values() {
        let d = defaults();
        for v in [
            d.solver.cfl,
            d.solver.smagorinsky,
            d.solver.perturbation,
            d.solver.divergence_tol,
            d.schedule.spinup_flow_throughs,
            d.schedule.average_flow_throughs,
            d.schedule.window_flow_throughs,
            d.schedule.mean_tol,
            d.domain.top_over_hmax,
        ] {
            assert!(v.is_finite() && v > 0.0, "{v}");
        }
        assert!(d.domain.margin_m >= 0.0);
        crate::cfd::run::check_top_over_hmax(d.domain.top_over_hmax).unwrap();
        assert!(d.schedule.max_average_flow_throughs >= d.schedule.average_flow_throughs);
        assert!(d.schedule.window_flow_throughs <= d.schedule.average_flow_throughs);
    }
}
