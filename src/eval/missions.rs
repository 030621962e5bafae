//! Mission sampling for the evaluation (DESIGN.md §8): start and goal in free space near the
//! horizontal domain boundary at the mission altitude, very short missions dropped.

use crate::windfield::GridScalar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Tailwind, headwind or crosswind by the relative mission angle ψ (DESIGN.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    Tail,
    Head,
    Cross,
}

impl Regime {
    pub const ALL: [Regime; 3] = [Regime::Tail, Regime::Head, Regime::Cross];

    /// |ψ| ≤ 45° tail, |ψ − 180°| ≤ 45° head, otherwise cross; ψ in degrees, any range.
    pub fn of(psi_deg: f64) -> Regime {
        let a = psi_deg.rem_euclid(360.0);
        let off = a.min(360.0 - a); // angle to the wind direction, 0..=180
        if off <= 45.0 {
            Regime::Tail
        } else if off >= 135.0 {
            Regime::Head
        } else {
            Regime::Cross
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Regime::Tail => "tail",
            Regime::Head => "head",
            Regime::Cross => "cross",
        }
    }
}

/// One sampled mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mission {
    pub index: usize,
    pub start: [f64; 3],
    pub goal: [f64; 3],
    /// Angle from the wind's blowing-toward direction d to the start→goal direction,
    /// counter-clockwise positive, degrees in (−180, 180].
    pub psi_deg: f64,
    pub regime: Regime,
    /// Horizontal start–goal distance, m.
    pub distance_m: f64,
}

/// The sampling rule (docs/eval.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SamplingRule {
    /// Mission altitude, m.
    pub altitude_m: f64,
    /// Endpoints lie on the rectangle this far inside the domain boundary, m.
    pub edge_inset_m: f64,
    /// Missions whose horizontal length is below this fraction of the shorter domain side are
    /// dropped.
    pub min_length_fraction: f64,
    /// An endpoint needs at least this SDF (free-space clearance), m.
    pub clearance_m: f64,
}

/// ψ of a start→goal direction under a wind blowing toward `d` (unit, horizontal).
pub fn relative_angle_deg(start: [f64; 3], goal: [f64; 3], d: [f64; 3]) -> f64 {
    let (sx, sy) = (goal[0] - start[0], goal[1] - start[1]);
    let cross = d[0] * sy - d[1] * sx;
    let dot = d[0] * sx + d[1] * sy;
    cross.atan2(dot).to_degrees()
}

/// A point uniformly distributed along the perimeter of the rectangle [x0, x1] × [y0, y1].
fn perimeter_point(rng: &mut ChaCha8Rng, x: [f64; 2], y: [f64; 2]) -> [f64; 2] {
    let (w, h) = (x[1] - x[0], y[1] - y[0]);
    let s = rng.gen_range(0.0..2.0 * (w + h));
    if s < w {
        [x[0] + s, y[0]]
    } else if s < w + h {
        [x[1], y[0] + (s - w)]
    } else if s < 2.0 * w + h {
        [x[1] - (s - w - h), y[1]]
    } else {
        [x[0], y[1] - (s - 2.0 * w - h)]
    }
}

/// `n` missions for a domain `x_range × y_range`, seeded. Endpoints are drawn one at a time
/// (uniform on the inset perimeter, rejected where the SDF at the mission altitude is below the
/// clearance); a pair is kept if it is long enough. Gives up after `200 n + 1000` draws and
/// returns what it has.
pub fn sample(
    n: usize,
    seed: u64,
    x_range: [f64; 2],
    y_range: [f64; 2],
    sdf: Option<&GridScalar>,
    wind_toward: [f64; 3],
    rule: &SamplingRule,
) -> Vec<Mission> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let xi = [
        x_range[0] + rule.edge_inset_m,
        x_range[1] - rule.edge_inset_m,
    ];
    let yi = [
        y_range[0] + rule.edge_inset_m,
        y_range[1] - rule.edge_inset_m,
    ];
    let min_len = rule.min_length_fraction * (x_range[1] - x_range[0]).min(y_range[1] - y_range[0]);
    let free = |p: [f64; 2]| {
        sdf.is_none_or(|s| s.sample([p[0], p[1], rule.altitude_m]).0 >= rule.clearance_m)
    };
    let mut out = Vec::with_capacity(n);
    let mut draws = 0usize;
    let endpoint = |rng: &mut ChaCha8Rng, draws: &mut usize| loop {
        *draws += 1;
        let p = perimeter_point(rng, xi, yi);
        if free(p) || *draws > 200 * n + 1000 {
            return p;
        }
    };
    while out.len() < n && draws <= 200 * n + 1000 {
        let a = endpoint(&mut rng, &mut draws);
        let b = endpoint(&mut rng, &mut draws);
        if !(free(a) && free(b)) {
            continue;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        if len < min_len {
            continue;
        }
        let start = [a[0], a[1], rule.altitude_m];
        let goal = [b[0], b[1], rule.altitude_m];
        let psi = relative_angle_deg(start, goal, wind_toward);
        out.push(Mission {
            index: out.len(),
            start,
            goal,
            psi_deg: psi,
            regime: Regime::of(psi),
            distance_m: len,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regimes_follow_design_section_2() {
        for (psi, r) in [
            (0.0, Regime::Tail),
            (45.0, Regime::Tail),
            (-45.0, Regime::Tail),
            (46.0, Regime::Cross),
            (-90.0, Regime::Cross),
            (134.0, Regime::Cross),
            (135.0, Regime::Head),
            (180.0, Regime::Head),
            (-170.0, Regime::Head),
            (315.0, Regime::Tail),
        ] {
            assert_eq!(Regime::of(psi), r, "psi {psi}");
        }
    }

    #[test]
    fn relative_angle_is_counter_clockwise_from_d() {
        let d = [1.0, 0.0, 0.0];
        let o = [0.0, 0.0, 75.0];
        assert!((relative_angle_deg(o, [1.0, 0.0, 75.0], d)).abs() < 1e-12);
        assert!((relative_angle_deg(o, [0.0, 1.0, 75.0], d) - 90.0).abs() < 1e-12);
        assert!((relative_angle_deg(o, [-1.0, 0.0, 75.0], d).abs() - 180.0).abs() < 1e-12);
        assert!((relative_angle_deg(o, [0.0, -1.0, 75.0], d) + 90.0).abs() < 1e-12);
    }

    #[test]
    fn missions_are_seeded_long_enough_and_on_the_inset_boundary() {
        let rule = SamplingRule {
            altitude_m: 75.0,
            edge_inset_m: 20.0,
            min_length_fraction: 0.5,
            clearance_m: 5.0,
        };
        let d = [1.0, 0.0, 0.0];
        let a = sample(64, 3, [0.0, 400.0], [0.0, 300.0], None, d, &rule);
        let b = sample(64, 3, [0.0, 400.0], [0.0, 300.0], None, d, &rule);
        let c = sample(64, 4, [0.0, 400.0], [0.0, 300.0], None, d, &rule);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.len(), 64);
        for m in &a {
            assert!(m.distance_m >= 150.0);
            for p in [m.start, m.goal] {
                let on_x = (p[0] - 20.0).abs() < 1e-9 || (p[0] - 380.0).abs() < 1e-9;
                let on_y = (p[1] - 20.0).abs() < 1e-9 || (p[1] - 280.0).abs() < 1e-9;
                assert!(on_x || on_y, "{p:?} not on the inset boundary");
                assert_eq!(p[2], 75.0);
            }
            assert_eq!(m.regime, Regime::of(m.psi_deg));
        }
        // All three regimes occur.
        for r in Regime::ALL {
            assert!(a.iter().any(|m| m.regime == r), "{r:?} missing");
        }
    }
}
