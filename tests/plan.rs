//! The planner end to end (RRT warm starts → NLP → post-check → selection) on small synthetic
//! cities and analytic winds, the behaviour checks of issue 4 (a)–(e), and `geowind plan`.

use geowind::city::{HeightMap, voxel::voxelize};
use geowind::energy::{J_PER_M_TO_WH_PER_KM, Vehicle};
use geowind::grid::Grid3;
use geowind::planner::{self, Candidate, PlannerConfig, Trajectory, Workspace};
use geowind::wind::Wind;
use geowind::windfield::{
    GridScalar, GridWind, Interpolation, ProfileWind, UniformWind, WindField, ZeroWind,
};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const CELL: f64 = 10.0;
const START: [f64; 3] = [100.0, 600.0, 75.0];
const GOAL: [f64; 3] = [1100.0, 600.0, 75.0];

/// A 1.2 km × 1.2 km city on 10 m cells with one low block in a corner, far off the route.
fn open_city() -> HeightMap {
    let mut h = HeightMap::new(120, 120, CELL, CELL);
    block(&mut h, [10, 20], [10, 20], 50.0);
    h
}

/// Street canyon: a row of 140 m towers (above the 120 m band) across x = 580–620 m, with one
/// 60 m wide street at y = 780–840 m; a second row of towers lines the street.
fn canyon_city() -> HeightMap {
    let mut h = HeightMap::new(120, 120, CELL, CELL);
    block(&mut h, [58, 62], [0, 78], 140.0);
    block(&mut h, [58, 62], [84, 120], 140.0);
    block(&mut h, [40, 56], [70, 77], 100.0);
    block(&mut h, [64, 80], [85, 92], 100.0);
    h
}

/// Columns i0..i1, rows j0..j1 (exclusive) get height `z`.
fn block(h: &mut HeightMap, i: [usize; 2], j: [usize; 2], z: f32) {
    for jj in j[0]..j[1] {
        for ii in i[0]..i[1] {
            h.heights[jj * h.nx + ii] = z;
        }
    }
}

struct Mission {
    cfg: PlannerConfig,
    vehicle: Vehicle,
    sdf: Option<GridScalar>,
    grid: Grid3,
}

impl Mission {
    fn new(h: &HeightMap) -> Mission {
        let vox = voxelize(h, 1.5, 150.0).unwrap();
        let sdf = vox.solid.iter().any(|&s| s != 0).then(|| {
            GridScalar::new(
                vox.grid,
                geowind::features::sdf::signed_distance(&vox),
                Interpolation::CatmullRom,
            )
            .unwrap()
        });
        Mission {
            cfg: PlannerConfig::default(),
            vehicle: Vehicle::default(),
            sdf,
            grid: vox.grid,
        }
    }

    fn workspace(&self) -> Workspace<'_> {
        Workspace::of_grid(&self.grid, self.sdf.as_ref())
    }

    /// All warm starts and the index of the chosen one.
    fn plan(
        &self,
        wind: &dyn WindField,
        start: [f64; 3],
        goal: [f64; 3],
        inits: usize,
        seed: u64,
    ) -> (Vec<Candidate>, usize) {
        let ws = self.workspace();
        let cands: Vec<Candidate> = (0..inits)
            .map(|r| {
                planner::run_candidate(
                    &self.cfg,
                    &self.vehicle,
                    wind,
                    &ws,
                    start,
                    goal,
                    seed,
                    r,
                    inits,
                )
            })
            .collect();
        let best = planner::best_candidate(&cands).unwrap_or_else(|| {
            panic!(
                "no feasible candidate: {:?}",
                cands.iter().map(|c| &c.error).collect::<Vec<_>>()
            )
        });
        (cands, best)
    }

    fn best(
        &self,
        wind: &dyn WindField,
        start: [f64; 3],
        goal: [f64; 3],
        inits: usize,
    ) -> Trajectory {
        let (c, k) = self.plan(wind, start, goal, inits, 7);
        c[k].trajectory.clone().unwrap()
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// (mean speed over the straight distance, Wh/km of straight distance).
fn speed_and_whkm(t: &Trajectory, start: [f64; 3], goal: [f64; 3]) -> (f64, f64) {
    let d = dist(start, goal);
    (d / t.duration(), t.energy / d * J_PER_M_TO_WH_PER_KM)
}

fn mean_z(t: &Trajectory) -> f64 {
    t.positions.iter().map(|p| p[2]).sum::<f64>() / t.positions.len() as f64
}

// ---------------------------------------------------------------- behaviour checks (a)–(e)

/// (b) Uniform 4 m/s along the route: close to the steady-flight optima of DESIGN.md §6;
/// tailwind faster and cheaper than still air, headwind slower and dearer. (a) is checked
/// through the CLI below, and here as the still-air reference.
#[test]
fn uniform_tail_and_headwind_match_the_closed_form_optima() {
    let m = Mission::new(&open_city());
    let still = m.best(&ZeroWind, START, GOAL, 2);
    let tail = m.best(&UniformWind([4.0, 0.0, 0.0]), START, GOAL, 2);
    let head = m.best(&UniformWind([-4.0, 0.0, 0.0]), START, GOAL, 2);
    let (v0, e0) = speed_and_whkm(&still, START, GOAL);
    let (vt, et) = speed_and_whkm(&tail, START, GOAL);
    let (vh, eh) = speed_and_whkm(&head, START, GOAL);
    eprintln!(
        "still {v0:.3} m/s {e0:.3} Wh/km; tail {vt:.3} m/s {et:.3} Wh/km; head {vh:.3} m/s {eh:.3} Wh/km"
    );
    assert!((13.2..=13.8).contains(&v0), "still-air speed {v0}");
    assert!((e0 - 12.12).abs() <= 0.03 * 12.12, "still air {e0} Wh/km");
    assert!((vt - 16.04).abs() <= 0.03 * 16.04, "tailwind speed {vt}");
    assert!((et - 9.22).abs() <= 0.035 * 9.22, "tailwind {et} Wh/km");
    assert!((vh - 11.18).abs() <= 0.03 * 11.18, "headwind speed {vh}");
    assert!((eh - 16.83).abs() <= 0.03 * 16.83, "headwind {eh} Wh/km");
    assert!(vt > v0 && et < e0, "tailwind must be faster and cheaper");
    assert!(vh < v0 && eh > e0, "headwind must be slower and dearer");
}

/// (c) Wind growing with height (power-law profile, westerly): flying east the planner climbs
/// into the stronger tailwind, flying west it descends out of the headwind.
#[test]
fn height_profile_makes_tailwinds_climb_and_headwinds_descend() {
    let m = Mission::new(&open_city());
    let wind = ProfileWind::power_law(Wind {
        speed: 4.0,
        dir_deg: 270.0,
    });
    let east = m.best(&wind, START, GOAL, 2);
    let west = m.best(&wind, GOAL, START, 2);
    let (zt, zh) = (mean_z(&east), mean_z(&west));
    eprintln!("profile: tailwind mean z {zt:.1} m, headwind mean z {zh:.1} m (start/goal 75 m)");
    assert!(zt > 85.0, "tailwind mean altitude {zt}");
    assert!(zh < 65.0, "headwind mean altitude {zh}");
}

/// A structured gridded "true" field on the city grid: shear with height, a cross-flow that
/// varies along x and a weak vertical component.
fn true_field(grid: &Grid3) -> GridWind {
    let mut data = Vec::with_capacity(grid.len() * 3);
    for k in 0..grid.nz {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let p = grid.centre(k, j, i);
                let u =
                    4.0 * (p[2].max(1.0) / 10.0).powf(0.15) * (1.0 + 0.3 * (p[1] / 150.0).sin());
                let v = 2.0 * (p[0] / 200.0).cos();
                let w = 0.3 * (p[0] / 120.0).sin() * (p[1] / 90.0).cos();
                data.extend([u as f32, v as f32, w as f32]);
            }
        }
    }
    GridWind::new(*grid, data, Interpolation::CatmullRom).unwrap()
}

/// (d) With the same warm starts, planning under the true field never costs more under that
/// field than planning with zero wind (beyond the solver tolerance). Tail, head, cross and
/// diagonal missions. This is a property of the optima, so it can fail where the two planners
/// end in different local minima; docs/planner.md records such a mission.
#[test]
fn planning_with_the_true_field_never_loses_to_agnostic() {
    let m = Mission::new(&canyon_city());
    let truth = true_field(&m.grid);
    let missions = [
        (START, GOAL),
        (GOAL, START),
        ([300.0, 100.0, 80.0], [300.0, 1100.0, 80.0]),
        ([1100.0, 150.0, 100.0], [150.0, 1050.0, 50.0]),
    ];
    for (s, g) in missions {
        let (ct, kt) = m.plan(&truth, s, g, 3, 3);
        let (ca, ka) = m.plan(&ZeroWind, s, g, 3, 3);
        let e_true = ct[kt]
            .trajectory
            .as_ref()
            .unwrap()
            .energy_under(&m.vehicle, &truth);
        let e_agn = ca[ka]
            .trajectory
            .as_ref()
            .unwrap()
            .energy_under(&m.vehicle, &truth);
        // Same warm starts: the RRT paths do not depend on the wind.
        for (a, b) in ct.iter().zip(&ca) {
            assert_eq!(a.rrt, b.rrt);
            let e = |c: &Candidate| {
                c.trajectory
                    .as_ref()
                    .map(|t| (t.energy_under(&m.vehicle, &truth) / 3600.0, t.iterations))
            };
            eprintln!(
                "  warm start {}: true plan {:?} {:?}, agnostic plan {:?} {:?}",
                a.index,
                e(a),
                a.error,
                e(b),
                b.error
            );
        }
        eprintln!(
            "{s:?} → {g:?}: true-field plan {:.3} Wh, agnostic plan {:.3} Wh under the true field ({:+.2} %)",
            e_true / 3600.0,
            e_agn / 3600.0,
            100.0 * (e_true - e_agn) / e_agn
        );
        assert!(e_true <= e_agn * (1.0 + 1e-4), "{e_true} J > {e_agn} J");
    }
}

/// Exact distance from p to the nearest building box of a height map, m.
fn exact_clearance(h: &HeightMap, p: [f64; 3]) -> f64 {
    let mut best = f64::INFINITY;
    for j in 0..h.ny {
        for i in 0..h.nx {
            let top = f64::from(h.at(j, i));
            if top <= 0.0 {
                continue;
            }
            let lo = [i as f64 * h.dx, j as f64 * h.dy, 0.0];
            let hi = [lo[0] + h.dx, lo[1] + h.dy, top];
            let d2: f64 = (0..3)
                .map(|c| (lo[c] - p[c]).max(0.0).max(p[c] - hi[c]).powi(2))
                .sum();
            best = best.min(d2);
        }
    }
    best.sqrt()
}

/// (e) A street-canyon city where the straight line is blocked by towers above the flight
/// band: a collision-free trajectory is found (checked against the exact building boxes, not
/// only the interpolated SDF the planner uses).
#[test]
fn street_canyon_route_is_found_and_collision_free() {
    let h = canyon_city();
    let m = Mission::new(&h);
    let ws = m.workspace();
    let sdf = m.sdf.as_ref().unwrap();
    // The direct line is blocked.
    assert!(sdf.sample([600.0, 600.0, 75.0]).0 < 0.0);
    let (c, k) = m.plan(&ZeroWind, START, GOAL, 4, 1);
    let t = c[k].trajectory.as_ref().unwrap();
    let report = planner::check::check(&m.cfg, &m.vehicle, &ZeroWind, &ws, t);
    assert!(report.feasible, "{:?}", report.violations);
    let mut worst = f64::INFINITY;
    for w in t.positions.windows(2) {
        let parts = (dist(w[0], w[1]) / 1.0).ceil() as usize;
        for s in 0..=parts {
            let al = s as f64 / parts as f64;
            let p = [0, 1, 2].map(|q| (1.0 - al) * w[0][q] + al * w[1][q]);
            worst = worst.min(exact_clearance(&h, p));
        }
    }
    let through_street = t
        .positions
        .iter()
        .any(|p| (580.0..=620.0).contains(&p[0]) && (780.0..=840.0).contains(&p[1]));
    eprintln!(
        "canyon: {} of {} warm starts feasible, length {:.1} m, min exact clearance {worst:.2} m \
         (planner SDF {:.2} m), through the street: {through_street}",
        c.iter().filter(|c| c.feasible()).count(),
        c.len(),
        t.path_length(),
        report.min_clearance_m.unwrap()
    );
    assert!(through_street);
    assert!(
        worst >= m.cfg.clearance - m.cfg.check.clearance_slack - 1.0,
        "min clearance {worst} m"
    );
    assert!(worst > 0.0);
}

/// Without a feasible way through (the goal in a closed courtyard of towers), the RRT budget
/// runs out: a numerical failure that says so, never a result.
#[test]
fn closed_courtyard_exhausts_the_rrt_budget() {
    let mut h = open_city();
    block(&mut h, [80, 100], [50, 52], 140.0);
    block(&mut h, [80, 100], [68, 70], 140.0);
    block(&mut h, [80, 82], [50, 70], 140.0);
    block(&mut h, [98, 100], [50, 70], 140.0);
    let mut m = Mission::new(&h);
    m.cfg.rrt.max_iterations = 300;
    let ws = m.workspace();
    let c = planner::run_candidate(
        &m.cfg,
        &m.vehicle,
        &ZeroWind,
        &ws,
        START,
        [900.0, 600.0, 75.0],
        0,
        0,
        1,
    );
    let e = c.error.unwrap();
    assert!(c.trajectory.is_none() && e.contains("RRT budget"), "{e}");
}

#[test]
fn warm_starts_differ_by_seed_and_stream_and_repeat_exactly() {
    let m = Mission::new(&canyon_city());
    let ws = m.workspace();
    let run = |seed, stream| {
        planner::rrt::plan(&m.cfg, &ws, START, GOAL, seed, stream)
            .unwrap()
            .0
    };
    assert_eq!(run(5, 1), run(5, 1));
    assert_ne!(run(5, 1), run(5, 2));
    assert_ne!(run(5, 1), run(6, 1));
    // Every edge of a warm start is free of buildings by d_clr.
    let p = run(5, 3);
    for w in p.windows(2) {
        for s in 0..=50 {
            let al = f64::from(s) / 50.0;
            let q = [0, 1, 2].map(|c| (1.0 - al) * w[0][c] + al * w[1][c]);
            assert!(m.sdf.as_ref().unwrap().sample(q).0 >= m.cfg.clearance - 1e-6);
        }
    }
}

/// Above the roofs the start sees the goal, so every RRT path is the same straight line; warm
/// starts 1..R then fly its track at cruise levels spread over the band (the middles of R − 1
/// equal layers), with ramps no steeper than `cruise_climb_deg`, and every edge stays free.
#[test]
fn spread_warm_starts_cruise_at_levels_over_the_flight_band() {
    let m = Mission::new(&open_city());
    let ws = m.workspace();
    let (lo, hi) = (m.cfg.z_min, m.cfg.z_max);
    let count = 10;
    let tan = m.cfg.rrt.cruise_climb_deg.to_radians().tan();
    for index in 0..count {
        let (path, stats) =
            planner::rrt::warm_start(&m.cfg, &ws, START, GOAL, 0, index, count).unwrap();
        assert_eq!(path[0], START);
        assert_eq!(*path.last().unwrap(), GOAL);
        if index == 0 {
            assert_eq!(stats.cruise_altitude_m, None);
            assert_eq!(path, vec![START, GOAL], "the straight line");
            continue;
        }
        let level = lo + (index as f64 - 0.5) / (count - 1) as f64 * (hi - lo);
        assert_eq!(stats.cruise_altitude_m, Some(level), "warm start {index}");
        assert!(
            (stats.length_m - path.windows(2).map(|w| dist(w[0], w[1])).sum::<f64>()).abs() < 1e-9
        );
        for p in &path[1..path.len() - 1] {
            assert!(
                (p[2] - level).abs() < 1e-9,
                "warm start {index}: {p:?} off {level} m"
            );
        }
        for w in path.windows(2) {
            let run = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            assert!(
                (w[1][2] - w[0][2]).abs() <= tan * run + 1e-9,
                "ramp too steep: {w:?}"
            );
        }
    }
    // The levels are the middles of 9 layers of 10 m: 35, 45, …, 115 m.
    let levels: Vec<f64> = (1..count)
        .map(|r| planner::rrt::cruise_level(&m.cfg, r, count).unwrap())
        .collect();
    assert_eq!(
        levels,
        (0..9).map(|k| 35.0 + 10.0 * k as f64).collect::<Vec<_>>()
    );
    // Off in the planner file: every warm start is the RRT path.
    let mut off = m.cfg;
    off.rrt.spread_altitudes = false;
    let (p, st) = planner::rrt::warm_start(&off, &ws, START, GOAL, 0, 3, count).unwrap();
    assert_eq!((p, st.cruise_altitude_m), (vec![START, GOAL], None));
}

/// A 60 m wall across the route blocks the cruise levels that would not clear it by d_clr plus
/// the RRT margin; those warm starts fall back to the RRT path, the higher ones cruise.
#[test]
fn blocked_cruise_levels_fall_back_to_the_rrt_path() {
    let mut h = open_city();
    block(&mut h, [58, 62], [0, 120], 60.0);
    let m = Mission::new(&h);
    let ws = m.workspace();
    let keep = m.cfg.clearance + m.cfg.rrt.margin;
    for index in 1..10 {
        let level = planner::rrt::cruise_level(&m.cfg, index, 10).unwrap();
        let (path, stats) =
            planner::rrt::warm_start(&m.cfg, &ws, START, GOAL, 0, index, 10).unwrap();
        if level < 60.0 + keep {
            assert_eq!(
                stats.cruise_altitude_m, None,
                "level {level} m crosses the wall"
            );
        } else {
            assert_eq!(stats.cruise_altitude_m, Some(level));
        }
        for p in &path {
            assert!(exact_clearance(&h, *p) >= m.cfg.clearance - 1e-6, "{p:?}");
        }
    }
}

/// Two basins: a head wind of 8 m/s above 60 m and 2 m/s below 45 m (smooth in between), so
/// from the straight line at 75 m the optimizer sees no vertical gradient at all. Warm start 0
/// stays high; a spread warm start finds the calm layer, and it is the one chosen.
#[test]
fn spread_warm_starts_find_a_calm_layer_the_straight_one_misses() {
    let m = Mission::new(&open_city());
    let g = m.grid;
    let mut data = Vec::with_capacity(g.len() * 3);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let z = g.centre(k, j, i)[2];
                let t = ((z - 45.0) / 15.0).clamp(0.0, 1.0);
                let s = t * t * (3.0 - 2.0 * t);
                data.extend([-(2.0 + 6.0 * s) as f32, 0.0, 0.0]);
            }
        }
    }
    let wind = GridWind::new(g, data, Interpolation::CatmullRom).unwrap();
    let (cands, best) = m.plan(&wind, START, GOAL, 10, 0);
    let t0 = cands[0].trajectory.as_ref().expect("warm start 0 solved");
    let tb = cands[best].trajectory.as_ref().unwrap();
    eprintln!(
        "warm start 0: {:.3} Wh at mean z {:.1} m; chosen {best}: {:.3} Wh at {:.1} m",
        t0.energy / 3600.0,
        mean_z(t0),
        tb.energy / 3600.0,
        mean_z(tb)
    );
    assert!(
        mean_z(t0) > 60.0,
        "warm start 0 left the upper basin: {}",
        mean_z(t0)
    );
    assert!(
        best != 0 && mean_z(tb) < 50.0,
        "chosen {best} at {}",
        mean_z(tb)
    );
    assert!(tb.energy < 0.9 * t0.energy);
}

/// A head wind of 4.0 m/s below 40 m, 4.6 m/s from 50 to 90 m and 4.3 m/s above 100 m: weak
/// altitude gradients (as in the predicted fields of city C) and two basins, the low one best.
fn two_basin_headwind(g: Grid3) -> GridWind {
    let step = |z: f64, z0: f64, z1: f64| {
        let t = ((z - z0) / (z1 - z0)).clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    };
    let mut data = Vec::with_capacity(g.len() * 3);
    for k in 0..g.nz {
        for _ in 0..g.ny * g.nx {
            let z = g.centre(k, 0, 0)[2];
            let u = 4.0 + 0.6 * step(z, 40.0, 50.0) - 0.3 * step(z, 90.0, 100.0);
            data.extend([-u as f32, 0.0, 0.0]);
        }
    }
    GridWind::new(g, data, Interpolation::CatmullRom).unwrap()
}

#[test]
fn altitude_tubes_keep_spread_warm_starts_at_their_levels() {
    let mut m = Mission::new(&open_city());
    let wind = two_basin_headwind(m.grid);
    let (tubed, best) = m.plan(&wind, START, GOAL, 10, 0);
    m.cfg.rrt.cruise_tube_m = 0.0;
    let (whole, best_whole) = m.plan(&wind, START, GOAL, 10, 0);
    let report = |c: &Candidate| {
        c.trajectory
            .as_ref()
            .map(|t| format!("{:.1} m {:.3} Wh", mean_z(t), t.energy / 3600.0))
            .unwrap_or_else(|| format!("{:?}", c.error))
    };
    for (a, b) in tubed.iter().zip(&whole) {
        eprintln!(
            "warm start {}: tube {} | band {}",
            a.index,
            report(a),
            report(b)
        );
    }
    let tb = tubed[best].trajectory.as_ref().unwrap();
    let wb = whole[best_whole].trajectory.as_ref().unwrap();
    eprintln!(
        "chosen: tube {best} {:.3} Wh at {:.1} m; band {best_whole} {:.3} Wh at {:.1} m",
        tb.energy / 3600.0,
        mean_z(tb),
        wb.energy / 3600.0,
        mean_z(wb)
    );
    // Warm start 0 has the whole band in both runs; the others only in the second.
    assert!(tubed[0].altitude_tube_m.is_none() && whole[0].altitude_tube_m.is_none());
    for c in &tubed[1..] {
        let level = c.rrt.as_ref().unwrap().cruise_altitude_m.unwrap();
        assert_eq!(c.altitude_tube_m, Some(15.0));
        let t = c
            .trajectory
            .as_ref()
            .expect("every spread warm start solved");
        // Cruise nodes stay within the tube around the level (ramps hold the ends nearer 75 m).
        let mid = &t.positions[t.positions.len() / 3..2 * t.positions.len() / 3];
        for p in mid {
            assert!(
                (p[2] - level).abs() <= 15.0 + 1e-6,
                "warm start {} at {} m left its tube around {level} m",
                c.index,
                p[2]
            );
        }
    }
    // The two lowest levels (35 and 45 m) end in the calm layer in their tubes; with the whole
    // band the barrier drags both up into the strong layer's basin first (the flaw the tubes
    // mend; with the whole band only a lucky warm start from high up reaches the calm layer).
    for r in [1, 2] {
        let (t, w) = (&tubed[r], &whole[r]);
        let (t, w) = (
            t.trajectory.as_ref().unwrap(),
            w.trajectory.as_ref().unwrap(),
        );
        assert!(mean_z(t) < 55.0, "tube {r} at {} m", mean_z(t));
        assert!(mean_z(w) > 60.0, "band {r} at {} m", mean_z(w));
        assert!(t.energy < 0.98 * w.energy);
    }
    assert!(mean_z(tb) < 55.0, "chosen {best} at {} m", mean_z(tb));
    assert!(
        tb.energy <= 1.001 * wb.energy,
        "tube {} J vs band {} J",
        tb.energy,
        wb.energy
    );
}

#[test]
fn corridor_mode_keeps_the_trajectory_inside_the_corridor() {
    let m = Mission::new(&open_city());
    let (s, g) = ([100.0, 300.0, 75.0], [1100.0, 900.0, 75.0]);
    let corridor = planner::Polygon::corridor(s, g, 0.2).unwrap();
    let ws = Workspace {
        corridor: Some(&corridor),
        ..m.workspace()
    };
    // A profile wind from the south-west pushes the optimum sideways; the corridor holds it.
    let wind = ProfileWind::power_law(Wind {
        speed: 6.0,
        dir_deg: 200.0,
    });
    let c = planner::run_candidate(&m.cfg, &m.vehicle, &wind, &ws, s, g, 0, 0, 1);
    assert!(c.feasible(), "{:?}", c.error);
    let hp = corridor.half_planes().unwrap();
    for p in &c.trajectory.unwrap().positions {
        for (n, b) in &hp {
            assert!(n[0] * p[0] + n[1] * p[1] <= b + 1e-4, "{p:?} outside");
        }
    }
}

// ---------------------------------------------------------------------------- the CLI

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
}

fn save_city(dir: &Path, name: &str, h: &HeightMap) -> PathBuf {
    let p = dir.join(name);
    h.save(&p, serde_json::Map::new()).unwrap();
    p
}

/// A field file on the grid `geowind plan` builds for `h` (dz 1.5 m to 150 m).
fn save_field(dir: &Path, name: &str, h: &HeightMap, f: impl Fn([f64; 3]) -> [f64; 3]) -> PathBuf {
    let g = voxelize(h, 1.5, 150.0).unwrap().grid;
    let mut data = Vec::with_capacity(g.len() * 3);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                data.extend(f(g.centre(k, j, i)).map(|v| v as f32));
            }
        }
    }
    let p = dir.join(name);
    geowind::io::npy::write(&p, &[g.nz, g.ny, g.nx, 3], &data).unwrap();
    p
}

fn run_plan(args: &[&str]) -> (i32, String, String) {
    // These tests predate the predicted default (ours, which needs a trained model); without a
    // --planning-wind they plan with the power-law profile.
    let mut args = args.to_vec();
    if !args.contains(&"--planning-wind") {
        args.extend_from_slice(&["--planning-wind", "profile"]);
    }
    let out = bin().arg("plan").args(&args).output().unwrap();
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    );
    assert!(!se.contains("panicked"), "panic: {se}");
    (out.status.code().unwrap_or(-1), so, se)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// (a) Still air, open straight route, through the CLI: mean speed 13.2–13.8 m/s and Wh/km
/// within 3 % of 12.12; plan.json has the documented fields; --cfd re-evaluates.
#[test]
fn cli_still_air_plan_and_json_fields() {
    let dir = tempfile::tempdir().unwrap();
    let h = open_city();
    let city = save_city(dir.path(), "open.npy", &h);
    let tail = save_field(dir.path(), "tail.npy", &h, |_| [4.0, 0.0, 0.0]);
    let out = dir.path().join("plan.json");
    let (code, stdout, stderr) = run_plan(&[
        "--city",
        s(&city),
        "--wind",
        "4,270",
        "--start",
        "100,600,75",
        "--goal",
        "1100,600,75",
        "--planning-wind",
        "agnostic",
        "--inits",
        "2",
        "--cfd",
        s(&tail),
        "--out",
        s(&out),
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let doc: Value = serde_json::from_str(&stdout).unwrap();
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc["nodes"], file["nodes"]);
    for key in [
        "method",
        "wind",
        "start",
        "goal",
        "feasible",
        "solver_status",
        "energy_wh",
        "wh_per_km",
        "duration_s",
        "length_m",
        "min_clearance_m",
        "cfd_energy_wh",
        "cfd_wh_per_km",
        "timings",
        "nodes",
        "check",
    ] {
        assert!(doc.get(key).is_some(), "plan.json lacks {key}");
    }
    assert_eq!(doc["method"], "agnostic");
    assert_eq!(doc["feasible"], true);
    // Two warm starts: the RRT path in the whole band, one spread level in its tube.
    let cands = doc["candidates"].as_array().unwrap();
    assert_eq!(cands[0]["altitude_tube_m"], Value::Null);
    assert_eq!(cands[0]["rrt"]["cruise_altitude_m"], Value::Null);
    assert_eq!(cands[1]["altitude_tube_m"], 15.0);
    assert_eq!(cands[1]["rrt"]["cruise_altitude_m"], 75.0);
    let node = &doc["nodes"][3];
    for key in ["t", "pos", "vel", "acc", "airspeed", "power_w"] {
        assert!(node.get(key).is_some(), "node lacks {key}");
    }
    let whkm = doc["wh_per_km"].as_f64().unwrap();
    let speed = 1000.0 / doc["duration_s"].as_f64().unwrap();
    eprintln!(
        "CLI still air: {speed:.3} m/s, {whkm:.3} Wh/km, under a 4 m/s tailwind {:.3} Wh/km",
        doc["cfd_wh_per_km"].as_f64().unwrap()
    );
    assert!((13.2..=13.8).contains(&speed), "{speed}");
    assert!((whkm - 12.12).abs() <= 0.03 * 12.12, "{whkm}");
    // The same trajectory in a tailwind: flown at the same ground speed, it needs less energy.
    assert!(doc["cfd_wh_per_km"].as_f64().unwrap() < whkm);
    let n = doc["nodes"].as_array().unwrap().len();
    assert_eq!(n, 40);
    // Planning against the gridded tailwind itself: the tailwind optimum (b), method "field".
    let (code, stdout, stderr) = run_plan(&[
        "--city",
        s(&city),
        "--wind",
        "4,270",
        "--start",
        "100,600,75",
        "--goal",
        "1100,600,75",
        "--planning-wind",
        s(&tail),
        "--inits",
        "1",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let doc: Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(doc["method"], "field");
    let whkm = doc["wh_per_km"].as_f64().unwrap();
    assert!((whkm - 9.22).abs() <= 0.035 * 9.22, "{whkm}");
}

/// The plan does not depend on how many worker processes run the warm starts.
#[test]
fn cli_plan_is_the_same_for_one_and_two_workers() {
    // Threads with the default linear solver, worker processes with MUMPS (docs/ipopt.md):
    // either way the plan must not depend on the worker count.
    let dir = tempfile::tempdir().unwrap();
    let city = save_city(dir.path(), "canyon.npy", &canyon_city());
    let mumps = dir.path().join("mumps.toml");
    std::fs::write(&mumps, "[ipopt]\nlinear_solver = \"mumps\"\n").unwrap();
    let run = |threads: &str, config: Option<&Path>| {
        let mut cmd = bin();
        cmd.args(["--threads", threads, "plan", "--city", s(&city)])
            .args([
                "--wind",
                "5,250",
                "--start",
                "100,600,75",
                "--goal",
                "1100,600,75",
            ])
            .args(["--inits", "3", "--seed", "42", "--json"])
            .args(["--planning-wind", "profile"]);
        if let Some(c) = config {
            cmd.args(["--config", s(c)]);
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut doc: Value = serde_json::from_slice(&out.stdout).unwrap();
        let workers = (
            doc["timings"]["workers"].clone(),
            doc["timings"]["workers_are"].clone(),
        );
        doc.as_object_mut().unwrap().remove("timings");
        for c in doc["candidates"].as_array_mut().unwrap() {
            c.as_object_mut().unwrap().remove("rrt_s");
        }
        (doc, workers)
    };
    for (config, kind) in [(None, "threads"), (Some(mumps.as_path()), "processes")] {
        let (one, w1) = run("1", config);
        let (two, w2) = run("2", config);
        assert_eq!(w1, (Value::from(1), Value::from(kind)));
        assert_eq!(w2, (Value::from(2), Value::from(kind)));
        assert_eq!(one, two, "{kind}");
        assert_eq!(one["method"], "profile");
        assert_eq!(one["feasible"], true);
    }
}

#[test]
fn cli_human_summary_names_every_quantity() {
    let dir = tempfile::tempdir().unwrap();
    let city = save_city(dir.path(), "open.npy", &open_city());
    let (code, stdout, stderr) = run_plan(&[
        "--city",
        s(&city),
        "--wind",
        "4,270",
        "--start",
        "100,600,75",
        "--goal",
        "1100,600,75",
        "--inits",
        "1",
        "--timings",
    ]);
    assert_eq!(code, 0, "{stderr}");
    for word in [
        "energy",
        "Wh/km",
        "duration",
        "length",
        "mean speed",
        "mean altitude",
        "min clearance",
        "SolveSucceeded",
        "time",
    ] {
        assert!(stdout.contains(word), "summary lacks {word}:\n{stdout}");
    }
    assert!(stderr.contains("warm start  0: RRT"), "{stderr}");
}

// ------------------------------------------------------------------------- bad input

/// Runs a plan that must fail; returns stderr.
fn plan_fails(city: &Path, extra: &[&str], start: &str, goal: &str) -> String {
    let mut args = vec![
        "--city",
        s(city),
        "--wind",
        "4,270",
        "--start",
        start,
        "--goal",
        goal,
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--inits", "2"]);
    let (code, _, stderr) = run_plan(&args);
    assert_ne!(code, 0, "should fail: {stderr}");
    stderr
}

#[test]
fn cli_bad_endpoints_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let city = save_city(dir.path(), "canyon.npy", &canyon_city());
    let ok = "100,600,75";
    let cases: [(&str, &str, &[&str]); 7] = [
        ("600,600,75", "--start", &["inside a building"]),
        // 3 m from the tower face at x = 580 m.
        (
            "577,600,75",
            "--start",
            &["from the nearest building", "clearance is 5"],
        ),
        ("1500,600,75", "--start", &["outside the flight space"]),
        (
            "100,600,10",
            "--start",
            &["outside the flight space", "z [30, 120]"],
        ),
        ("100,600,130", "--start", &["outside the flight space"]),
        ("100,nan,75", "--start", &["not a finite number"]),
        ("100,600", "--start", &["not three comma-separated numbers"]),
    ];
    for (bad, flag, needles) in cases {
        let e = plan_fails(&city, &[], bad, "1100,600,75");
        assert!(e.contains(flag), "{bad}: {e}");
        for n in needles {
            assert!(e.contains(n), "{bad}: expected '{n}' in: {e}");
        }
    }
    let e = plan_fails(&city, &[], ok, "600,300,75");
    assert!(
        e.contains("--goal") && e.contains("inside a building"),
        "{e}"
    );
    let e = plan_fails(&city, &["--planning-wind", "cfd"], ok, "1100,600,75");
    assert!(e.contains("--planning-wind"), "{e}");
    let e = plan_fails(&city, &["--inits", "0"], ok, "1100,600,75");
    assert!(e.contains("--inits"), "{e}");
    for r in ["-1", "1e-300", "11"] {
        let e = plan_fails(&city, &["--corridor", r], ok, "1100,600,75");
        assert!(
            e.contains("--corridor") && e.contains("between 0.001 and 10"),
            "{r}: {e}"
        );
    }
    let e = plan_fails(&city, &["--save-wind", "w.txt"], ok, "1100,600,75");
    assert!(e.contains("--save-wind") && e.contains(".npy"), "{e}");
    let args = ["--planning-wind", "agnostic", "--save-wind", "w.npy"];
    let e = plan_fails(&city, &args, ok, "1100,600,75");
    assert!(
        e.contains("--save-wind") && e.contains("nothing is predicted"),
        "{e}"
    );
}

#[test]
fn cli_bad_wind_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let small = HeightMap::new(30, 30, CELL, CELL);
    let city = save_city(dir.path(), "small.npy", &small);
    let (a, b) = ("50,150,75", "250,150,75");
    let nan = save_field(dir.path(), "nan.npy", &small, |p| {
        [
            if p[0] > 100.0 && p[0] < 110.0 {
                f64::NAN
            } else {
                1.0
            },
            0.0,
            0.0,
        ]
    });
    let e = plan_fails(&city, &["--planning-wind", s(&nan)], a, b);
    assert!(e.contains("NaN") && e.contains("nan.npy"), "{e}");
    let e = plan_fails(&city, &["--cfd", s(&nan)], a, b);
    assert!(e.contains("NaN"), "{e}");
    let other = HeightMap::new(20, 30, CELL, CELL);
    let mismatched = save_field(dir.path(), "other.npy", &other, |_| [1.0, 0.0, 0.0]);
    let e = plan_fails(&city, &["--planning-wind", s(&mismatched)], a, b);
    assert!(e.contains("city grid") && e.contains("other.npy"), "{e}");
    let e = plan_fails(&city, &["--planning-wind", "missing.npy"], a, b);
    assert!(e.contains("missing.npy"), "{e}");
    let e = plan_fails(&city, &["--wind", "nan,270"], a, b);
    assert!(e.contains("--wind"), "{e}");
}

#[test]
fn cli_no_path_within_the_rrt_budget_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = open_city();
    block(&mut h, [80, 100], [50, 52], 140.0);
    block(&mut h, [80, 100], [68, 70], 140.0);
    block(&mut h, [80, 82], [50, 70], 140.0);
    block(&mut h, [98, 100], [50, 70], 140.0);
    let city = save_city(dir.path(), "courtyard.npy", &h);
    let cfg = dir.path().join("planner.toml");
    std::fs::write(&cfg, "[rrt]\nmax_iterations = 200\n").unwrap();
    let e = plan_fails(&city, &["--config", s(&cfg)], "100,600,75", "900,600,75");
    assert!(
        e.contains("RRT budget") && e.contains("200 iterations"),
        "{e}"
    );
}

#[test]
fn cli_nan_in_the_city_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = HeightMap::new(30, 30, CELL, CELL);
    h.heights[31] = f32::NAN;
    let city = save_city(dir.path(), "nan_city.npy", &h);
    let e = plan_fails(&city, &[], "50,150,75", "250,150,75");
    assert!(e.contains("nan_city.npy") && e.contains("NaN"), "{e}");
}

/// The post-check flags a trajectory through a building and one over the vehicle limits.
#[test]
fn post_check_rejects_collisions_and_limit_violations() {
    let h = canyon_city();
    let m = Mission::new(&h);
    let ws = m.workspace();
    let (c, k) = m.plan(&ZeroWind, START, GOAL, 1, 1);
    let good = c[k].trajectory.clone().unwrap();
    assert!(planner::check::check(&m.cfg, &m.vehicle, &ZeroWind, &ws, &good).feasible);
    // Straight through the tower wall at x = 580–620 m, same timing.
    let mut through = good.clone();
    let n = through.positions.len();
    for (i, p) in through.positions.iter_mut().enumerate() {
        let s = i as f64 / (n - 1) as f64;
        *p = [0, 1, 2].map(|c| START[c] + s * (GOAL[c] - START[c]));
    }
    let r = planner::check::check(&m.cfg, &m.vehicle, &ZeroWind, &ws, &through);
    assert!(!r.feasible && r.min_clearance_m.unwrap() < 0.0);
    assert!(
        r.violations.iter().any(|v| v.contains("of a building")),
        "{:?}",
        r.violations
    );
    // The same path in a 30 m/s headwind exceeds the airspeed limit of 25 m/s.
    let r = planner::check::check(
        &m.cfg,
        &m.vehicle,
        &UniformWind([-30.0, 0.0, 0.0]),
        &ws,
        &good,
    );
    assert!(
        r.violations.iter().any(|v| v.contains("airspeed")),
        "{:?}",
        r.violations
    );
}

/// A solve Ipopt does not finish is never a plan: with 3 iterations allowed every warm start
/// stops at the iteration limit, and the command fails naming the status.
#[test]
fn cli_unsolved_candidates_are_never_returned() {
    let dir = tempfile::tempdir().unwrap();
    let city = save_city(dir.path(), "canyon.npy", &canyon_city());
    let cfg = dir.path().join("planner.toml");
    std::fs::write(&cfg, "[ipopt]\nmax_iter = 3\n").unwrap();
    let out = dir.path().join("plan.json");
    let e = plan_fails(
        &city,
        &["--config", s(&cfg), "--out", s(&out)],
        "100,600,75",
        "1100,600,75",
    );
    assert!(
        e.contains("MaximumIterationsExceeded") && e.contains("warm start 1"),
        "{e}"
    );
    assert!(!out.exists());
}
