//! The fetch input of fetch-aware models (docs/model-format.md, `extra_inputs`): how far a
//! point lies downwind of the city's upwind edge, in km.
//!
//! Why: over a city the wind low down keeps slowing with the distance the air has travelled
//! over buildings, as the urban boundary layer deepens (docs/accuracy.md, "Where along the
//! wind"). A patch of 128 m and rays of 200 m cannot see that distance, so a model trained on
//! cities of one size returns their boundary layer everywhere. The fetch is measured from the
//! edge of the city grid, where the CFD's buildings start (its inflow lies a margin of open
//! ground upwind of it, the same for training and evaluation cities).

use crate::city::rotate::WindFrame;
use crate::grid::Grid3;

/// Name of the fetch input in a model's `extra_inputs`.
pub use crate::fno::config::FETCH_KM;

/// The city grid's rectangle in the reference (wind) frame, where the wind blows along +x.
#[derive(Debug, Clone, Copy)]
pub struct Fetch {
    corners: [[f64; 2]; 4],
}

impl Fetch {
    /// The rectangle of `city` (its horizontal extent, city frame) carried into the reference
    /// frame by `frame`.
    pub fn new(city: &Grid3, frame: &WindFrame) -> Fetch {
        let [ox, oy, _] = city.origin;
        let (w, l) = (city.nx as f64 * city.dx, city.ny as f64 * city.dy);
        // Snapped to 1 µm, so that a quarter turn (whose sin and cos are exact only to
        // 1e-16) gives the same corners as the index rotation of the city it stands for.
        let snap = |v: f64| (v * 1e6).round() / 1e6;
        Fetch {
            corners: [[ox, oy], [ox + w, oy], [ox + w, oy + l], [ox, oy + l]]
                .map(|p| frame.to_ref(p).map(snap)),
        }
    }

    /// The x (m, reference frame) where the line at reference-frame `y`, walked along +x,
    /// enters the rectangle; None when the line misses it.
    pub fn entry_x(&self, y: f64) -> Option<f64> {
        let mut entry: Option<f64> = None;
        for e in 0..4 {
            let (p, q) = (self.corners[e], self.corners[(e + 1) % 4]);
            if p[1] == q[1] || y < p[1].min(q[1]) || y > p[1].max(q[1]) {
                continue; // an edge along the wind, or one the line does not cross
            }
            let x = p[0] + (y - p[1]) * (q[0] - p[0]) / (q[1] - p[1]);
            entry = Some(entry.map_or(x, |e: f64| e.min(x)));
        }
        entry
    }

    /// Fetch (km) of a point at reference-frame x on a line entering at `entry` (from
    /// [`Fetch::entry_x`]): 0 upwind of the city and on lines that miss it.
    pub fn km(entry: Option<f64>, x: f64) -> f32 {
        entry.map_or(0.0, |e| ((x - e).max(0.0) / 1000.0) as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn city(nx: usize, ny: usize) -> Grid3 {
        Grid3 {
            nx,
            ny,
            nz: 1,
            dx: 4.0,
            dy: 4.0,
            dz: 1.5,
            origin: [0.0, 0.0, 0.0],
        }
    }

    /// Walk upwind (−x in the reference frame) from `p` in 1 cm steps for 1 km: the fetch is
    /// how far back the most upwind point inside the city rectangle (city frame) lies.
    fn brute_force_km(g: &Grid3, frame: &WindFrame, p: [f64; 2]) -> f64 {
        let (w, l) = (g.nx as f64 * g.dx, g.ny as f64 * g.dy);
        let inside = |x: f64| {
            let c = frame.to_city([x, p[1]]);
            (0.0..=w).contains(&c[0]) && (0.0..=l).contains(&c[1])
        };
        (0..100_000)
            .rev()
            .map(|n| n as f64 * 0.01)
            .find(|&s| inside(p[0] - s))
            .map_or(0.0, |s| s / 1000.0)
    }

    #[test]
    fn westerly_fetch_is_the_distance_from_the_west_edge() {
        let g = city(100, 50);
        let f = Fetch::new(&g, &WindFrame::identity([200.0, 100.0]));
        assert_eq!(f.entry_x(10.0), Some(0.0));
        assert_eq!(Fetch::km(f.entry_x(10.0), 250.0), 0.25);
        assert_eq!(Fetch::km(f.entry_x(10.0), -30.0), 0.0, "upwind of the city");
        assert_eq!(f.entry_x(-1.0), None, "south of the city");
        assert_eq!(Fetch::km(f.entry_x(-1.0), 50.0), 0.0);
    }

    #[test]
    fn rotated_fetch_equals_an_upwind_walk() {
        let g = city(60, 40); // 240 m × 160 m
        for theta_deg in [20.0f64, 45.0, 90.0, 135.0, 180.0, 250.0, 300.0] {
            let frame = WindFrame {
                theta: theta_deg.to_radians(),
                centre_city: [120.0, 80.0],
                centre_ref: [150.0, 150.0],
            };
            let f = Fetch::new(&g, &frame);
            let mut inside = 0;
            for &(x, y) in &[(150.0, 150.0), (60.0, 140.0), (230.0, 171.0), (149.0, 90.0)] {
                let want = brute_force_km(&g, &frame, [x, y]);
                inside += usize::from(want > 0.02);
                let got = Fetch::km(f.entry_x(y), x) as f64;
                assert!(
                    (got - want).abs() < 3e-5,
                    "θ {theta_deg}° at ({x}, {y}): {got} vs walk {want}"
                );
            }
            assert!(
                inside >= 2,
                "θ {theta_deg}°: too few points downwind of the edge"
            );
        }
    }

    #[test]
    fn a_quarter_turn_turns_the_fetch() {
        // From the south (DIR 180) the wind blows north: in the city frame the fetch of a
        // point is its distance from the south edge.
        let g = city(60, 40);
        let frame = WindFrame {
            theta: -std::f64::consts::FRAC_PI_2,
            centre_city: [120.0, 80.0],
            centre_ref: [80.0, 120.0],
        };
        let f = Fetch::new(&g, &frame);
        for &(cx, cy) in &[(10.0, 30.0), (200.0, 150.0), (120.0, 2.0)] {
            let p = frame.to_ref([cx, cy]);
            approx::assert_relative_eq!(
                Fetch::km(f.entry_x(p[1]), p[0]) as f64,
                cy / 1000.0,
                epsilon = 1e-6
            );
        }
    }
}
