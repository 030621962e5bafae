use super::*;
use crate::energy::J_PER_M_TO_WH_PER_KM;
use crate::wind::Wind;
use crate::windfield::{Interpolation, ProfileWind, UniformWind, ZeroWind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn open_workspace() -> Workspace<'static> {
    Workspace {
        x_range: [0.0, 1200.0],
        y_range: [0.0, 1200.0],
        sdf: None,
        corridor: None,
    }
}

const START: [f64; 3] = [100.0, 600.0, 75.0];
const GOAL: [f64; 3] = [1100.0, 600.0, 75.0];

/// Plan the straight 1 km route under `wind`; return (mean ground speed, Wh/km, trajectory).
fn straight_route(wind: &dyn WindField, endpoints: Endpoints) -> (f64, f64, Trajectory) {
    let cfg = PlannerConfig {
        endpoints,
        ..PlannerConfig::default()
    };
    let veh = Vehicle::default();
    let ws = open_workspace();
    let t = optimize(&cfg, &veh, wind, &ws, START, GOAL, &[]).unwrap();
    // The reported energy is the trajectory's energy under the same wind.
    let again = t.energy_under(&veh, wind);
    assert!(
        (again - t.energy).abs() <= 1e-9 * t.energy,
        "{again} vs {}",
        t.energy
    );
    let d = dist(START, GOAL);
    let mean_speed = d / t.duration();
    let whkm = t.energy / d * J_PER_M_TO_WH_PER_KM;
    eprintln!(
        "{endpoints:?} endpoints: mean speed {mean_speed:.3} m/s, {whkm:.3} Wh/km, {} iterations, \
         dt {:.3} s, path {:.2} m",
        t.iterations,
        t.dt,
        t.path_length()
    );
    (mean_speed, whkm, t)
}

fn within(value: f64, reference: f64, rel: f64) -> bool {
    (value - reference).abs() <= rel * reference
}

/// Steady-flight optima of DESIGN.md §6: (wind along the route, ground speed, Wh/km).
const STEADY: [(f64, f64, f64); 3] = [
    (0.0, 13.38, 12.12),
    (4.0, 16.04, 9.22),
    (-4.0, 11.18, 16.83),
];

fn check_steady(k: usize, endpoints: Endpoints, tol: f64) -> Trajectory {
    let (wind, v_ref, whkm_ref) = STEADY[k];
    let (v, whkm, t) = straight_route(&UniformWind([wind, 0.0, 0.0]), endpoints);
    assert!(within(v, v_ref, tol), "mean speed {v} vs {v_ref}");
    assert!(within(whkm, whkm_ref, tol), "{whkm} vs {whkm_ref} Wh/km");
    t
}

#[test]
fn still_air_matches_the_steady_flight_optimum() {
    check_steady(0, Endpoints::Free, 0.03);
    let t = check_steady(0, Endpoints::Balanced, 0.005);
    assert!(
        t.positions
            .iter()
            .all(|p| (p[2] - 75.0).abs() < 0.5 && (p[1] - 600.0).abs() < 0.5)
    );
}

#[test]
fn tailwind_flies_faster_and_cheaper() {
    check_steady(1, Endpoints::Free, 0.03);
    check_steady(1, Endpoints::Balanced, 0.005);
}

#[test]
fn headwind_flies_slower_and_costs_more() {
    check_steady(2, Endpoints::Free, 0.03);
    check_steady(2, Endpoints::Balanced, 0.005);
}

/// Grid for a vertical round tower of radius `TOWER_R` at `TOWER_C`, taller than the band.
fn tower_sdf(interp: Interpolation) -> GridScalar {
    sampled_sdf(tower_distance, interp)
}

/// An exact signed distance sampled at the cell centres of a 600 × 300 × 150 m grid of 10 m cells.
fn sampled_sdf(distance: fn([f64; 3]) -> f64, interp: Interpolation) -> GridScalar {
    let g = Grid3 {
        nx: 60,
        ny: 30,
        nz: 15,
        dx: 10.0,
        dy: 10.0,
        dz: 10.0,
        origin: [0.0; 3],
    };
    let mut data = vec![0f32; g.len()];
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                data[g.idx(k, j, i)] = distance(g.centre(k, j, i)) as f32;
            }
        }
    }
    GridScalar::new(g, data, interp).unwrap()
}

const TOWER_C: [f64; 2] = [300.0, 150.0];
const TOWER_R: f64 = 40.0;

fn tower_distance(p: [f64; 3]) -> f64 {
    ((p[0] - TOWER_C[0]).powi(2) + (p[1] - TOWER_C[1]).powi(2)).sqrt() - TOWER_R
}

#[test]
fn derivatives_match_finite_differences() {
    // A height-dependent oblique wind (∂w/∂z only) with balanced endpoints, and a gridded wind
    // with a full Jacobian with free endpoints.
    let profile = ProfileWind::power_law(Wind {
        speed: 5.0,
        dir_deg: 300.0,
    });
    fd_check(&profile, Endpoints::Balanced);
    let g = Grid3 {
        nx: 60,
        ny: 30,
        nz: 15,
        dx: 10.0,
        dy: 10.0,
        dz: 10.0,
        origin: [0.0; 3],
    };
    let mut data = Vec::with_capacity(g.len() * 3);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let p = g.centre(k, j, i);
                data.push((3.0 + (p[0] / 60.0).sin() + 0.02 * p[2]) as f32);
                data.push((p[1] / 45.0).cos() as f32);
                data.push((0.3 * (p[0] / 80.0 + p[1] / 50.0).sin()) as f32);
            }
        }
    }
    let grid_wind = crate::windfield::GridWind::new(g, data, Interpolation::CatmullRom).unwrap();
    fd_check(&grid_wind, Endpoints::Free);
}

fn fd_check(wind: &dyn WindField, endpoints: Endpoints) {
    let cfg = PlannerConfig {
        nodes: 8,
        endpoints,
        ..PlannerConfig::default()
    };
    let veh = Vehicle::default();
    let sdf = tower_sdf(Interpolation::CatmullRom);
    let ws = Workspace {
        x_range: [0.0, 600.0],
        y_range: [0.0, 300.0],
        sdf: Some(&sdf),
        corridor: None,
    };
    let n = cfg.nodes;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut z0 = vec![0.0; 9 * n + 1];
    for i in 0..n {
        let s = i as f64 / (n - 1) as f64;
        let base = [50.0 + 500.0 * s, 230.0, 75.0];
        for c in 0..3 {
            z0[ix(i, c)] = base[c] + rng.gen_range(-10.0..10.0);
            z0[iv(i, c)] = [11.0, 1.0, 0.5][c] + rng.gen_range(-3.0..3.0);
            z0[ia(i, c)] = rng.gen_range(-2.0..2.0);
        }
    }
    z0[9 * n] = 3.0;
    let mut nlp = CollocationNlp {
        cfg: &cfg,
        vehicle: &veh,
        wind,
        workspace: &ws,
        start: node(&z0, 0),
        goal: node(&z0, ix(n - 1, 0)),
        z0: z0.clone(),
        energy_scale: 1e4,
        alphas: vec![0.25, 0.5, 0.75],
        half_planes: vec![([0.6, 0.8], 1e4), ([-1.0, 0.0], 0.0)],
        z_bounds: vec![[cfg.z_min, cfg.z_max]; n],
        timing: CallbackTimes::default(),
    };
    hessian_check(&mut nlp, &z0);
    let nv = nlp.num_variables();
    let m = nlp.num_constraints();
    let mut grad = vec![0.0; nv];
    assert!(nlp.objective_gradient(&z0, &mut grad));
    let structure = nlp.jacobian_structure();
    let mut values = vec![0.0; structure.len()];
    assert!(nlp.jacobian_values(&z0, &mut values));
    let mut dense = vec![0.0; m * nv];
    for (&(r, c), v) in structure.iter().zip(&values) {
        dense[r * nv + c] += v;
    }
    let h = 1e-6;
    let (mut worst_f, mut worst_g): (f64, f64) = (0.0, 0.0);
    let (mut gp, mut gm) = (vec![0.0; m], vec![0.0; m]);
    for j in 0..nv {
        let (mut zp, mut zm) = (z0.clone(), z0.clone());
        zp[j] += h;
        zm[j] -= h;
        let fd = (nlp.objective(&zp).unwrap() - nlp.objective(&zm).unwrap()) / (2.0 * h);
        worst_f = worst_f.max((fd - grad[j]).abs() / fd.abs().max(1e-3));
        nlp.constraints(&zp, &mut gp);
        nlp.constraints(&zm, &mut gm);
        for r in 0..m {
            let fd = (gp[r] - gm[r]) / (2.0 * h);
            let an = dense[r * nv + j];
            worst_g = worst_g.max((fd - an).abs() / fd.abs().max(1.0));
        }
    }
    eprintln!(
        "planner NLP ({endpoints:?}): worst FD error objective {worst_f:.2e}, constraints {worst_g:.2e}"
    );
    assert!(worst_f < 1e-5, "objective gradient error {worst_f:e}");
    assert!(worst_g < 1e-5, "constraint Jacobian error {worst_g:e}");
    // Each (row, column) appears once.
    let mut sorted = structure.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), structure.len());
}

#[test]
fn trajectory_keeps_clear_of_a_tower_across_segments() {
    let cfg = PlannerConfig {
        endpoints: Endpoints::Balanced,
        ..PlannerConfig::default()
    };
    let veh = Vehicle::default();
    let sdf = tower_sdf(Interpolation::CatmullRom);
    let ws = Workspace {
        x_range: [0.0, 600.0],
        y_range: [0.0, 300.0],
        sdf: Some(&sdf),
        corridor: None,
    };
    let (start, goal) = ([50.0, 150.0, 75.0], [550.0, 150.0, 75.0]);
    // A warm start that goes round the tower, as an RRT path would.
    let detour = [[250.0, 230.0, 75.0], [350.0, 230.0, 75.0]];
    let t = optimize(&cfg, &veh, &ZeroWind, &ws, start, goal, &detour).unwrap();
    let mut worst_interp = f64::INFINITY;
    let mut worst_exact = f64::INFINITY;
    for w in t.positions.windows(2) {
        for k in 0..=cfg.segment_samples + 1 {
            let al = k as f64 / (cfg.segment_samples + 1) as f64;
            let p = [0, 1, 2].map(|c| (1.0 - al) * w[0][c] + al * w[1][c]);
            worst_interp = worst_interp.min(sdf.sample(p).0);
            worst_exact = worst_exact.min(tower_distance(p));
        }
    }
    eprintln!(
        "tower: min SDF at nodes and samples {worst_interp:.4} m (exact distance {worst_exact:.4} m), \
         {:.2} Wh over {:.1} m, {} iterations",
        t.energy / 3600.0,
        t.path_length(),
        t.iterations
    );
    assert!(worst_interp >= cfg.clearance - 1e-6, "{worst_interp}");
    assert!(worst_exact >= cfg.clearance - 0.5, "{worst_exact}");
    // No trajectory beats steady flight at the best speed over its own length (1 % slack for
    // the discretization).
    let bound_wh = 0.99 * 12.12 * t.path_length() / 1000.0;
    assert!(
        t.energy / 3600.0 > bound_wh,
        "{} Wh < {bound_wh} Wh",
        t.energy / 3600.0
    );
}

#[test]
fn endpoint_outside_the_band_is_an_error() {
    let cfg = PlannerConfig::default();
    let e = optimize(
        &cfg,
        &Vehicle::default(),
        &ZeroWind,
        &open_workspace(),
        [100.0, 100.0, 10.0],
        GOAL,
        &[],
    )
    .unwrap_err();
    assert!(e.to_string().contains("start"), "{e}");
    let sdf = tower_sdf(Interpolation::CatmullRom);
    let ws = Workspace {
        x_range: [0.0, 600.0],
        y_range: [0.0, 300.0],
        sdf: Some(&sdf),
        corridor: None,
    };
    let inside_tower = [TOWER_C[0], TOWER_C[1], 75.0];
    let e = optimize(
        &cfg,
        &Vehicle::default(),
        &ZeroWind,
        &ws,
        [50.0, 150.0, 75.0],
        inside_tower,
        &[],
    )
    .unwrap_err();
    assert!(e.to_string().contains("inside a building"), "{e}");
}

#[test]
fn resample_spaces_points_evenly() {
    let path = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]];
    let r = resample(&path, 5);
    assert_eq!(r.len(), 5);
    for w in r.windows(2) {
        assert!((dist(w[0], w[1]) - 5.0).abs() < 1e-12);
    }
    assert_eq!(r[4], [10.0, 10.0, 0.0]);
}

#[test]
fn default_config_parses_and_bad_values_are_rejected() {
    let c = PlannerConfig::default();
    assert_eq!(c.nodes, 40);
    let c = PlannerConfig::from_toml_str(
        "nodes = 20\nendpoints = \"balanced\"\n[ipopt]\nmax_iter = 50",
        Path::new("p.toml"),
    )
    .unwrap();
    assert_eq!(
        (c.nodes, c.endpoints, c.ipopt.max_iter),
        (20, Endpoints::Balanced, 50)
    );
    assert_eq!((c.z_min, c.ipopt.tol), (30.0, 1e-7));
    let text = DEFAULT_PLANNER_TOML.replace("z_min = 30.0", "z_min = 130.0");
    let e = PlannerConfig::from_toml_str(&text, Path::new("p.toml")).unwrap_err();
    assert!(e.to_string().contains("flight band"), "{e}");
    // The barrier strategy and the warm-start spreading are settings of the file.
    assert_eq!(c.ipopt.mu_strategy, MuStrategy::Monotone);
    assert!(c.rrt.spread_altitudes && c.rrt.cruise_climb_deg == 20.0);
    assert_eq!(c.rrt.cruise_tube_m, 15.0);
    let c = PlannerConfig::from_toml_str(
        "[ipopt]\nmu_strategy = \"adaptive\"\n[rrt]\nspread_altitudes = false",
        Path::new("p.toml"),
    )
    .unwrap();
    assert_eq!(
        (c.ipopt.mu_strategy, c.rrt.spread_altitudes),
        (MuStrategy::Adaptive, false)
    );
    let e = PlannerConfig::from_toml_str("[ipopt]\nmu_strategy = \"probing\"", Path::new("p.toml"))
        .unwrap_err();
    assert!(e.to_string().contains("p.toml"), "{e}");
    let e = PlannerConfig::from_toml_str("[rrt]\ncruise_tube_m = -5.0", Path::new("p.toml"))
        .unwrap_err();
    assert!(e.to_string().contains("cruise_tube_m"), "{e}");
}

/// The experiment behind docs/windfield.md: does the C1 interpolant help the optimizer?
/// Same problems, trilinear vs Catmull-Rom for the SDF and for a gridded wind.
/// `cargo test --release --lib planner::tests::interpolation_experiment -- --ignored --nocapture`
#[test]
#[ignore]
fn interpolation_experiment() {
    use crate::windfield::GridWind;
    let veh = Vehicle::default();
    let cfg = PlannerConfig {
        endpoints: Endpoints::Balanced,
        ..PlannerConfig::default()
    };
    let report = |what: &str, interp: Interpolation, run: &dyn Fn() -> Result<Trajectory>| {
        let t0 = std::time::Instant::now();
        let r = run();
        let secs = t0.elapsed().as_secs_f64();
        match r {
            Ok(t) => eprintln!(
                "{what:5} {interp:?}: {:?}, {} iterations, {secs:.2} s, {:.4} Wh",
                t.status,
                t.iterations,
                t.energy / 3600.0
            ),
            Err(e) => eprintln!("{what:5} {interp:?}: failed after {secs:.2} s: {e}"),
        }
    };
    for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
        let sdf = tower_sdf(interp);
        let ws = Workspace {
            x_range: [0.0, 600.0],
            y_range: [0.0, 300.0],
            sdf: Some(&sdf),
            corridor: None,
        };
        let detour = [[250.0, 230.0, 75.0], [350.0, 230.0, 75.0]];
        report("tower", interp, &|| {
            optimize(
                &cfg,
                &veh,
                &ZeroWind,
                &ws,
                [50.0, 150.0, 75.0],
                [550.0, 150.0, 75.0],
                &detour,
            )
        });
    }
    // A smooth but structured wind on a 10 m grid: shear with height plus a horizontal swirl.
    let g = Grid3 {
        nx: 60,
        ny: 30,
        nz: 15,
        dx: 10.0,
        dy: 10.0,
        dz: 10.0,
        origin: [0.0; 3],
    };
    let mut data = Vec::with_capacity(g.len() * 3);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let p = g.centre(k, j, i);
                let (sx, sy) = ((p[0] / 90.0).sin(), (p[1] / 70.0).cos());
                data.push((4.0 * (p[2] / 100.0) + 2.0 * sy) as f32);
                data.push((2.0 * sx) as f32);
                data.push((0.5 * sx * sy) as f32);
            }
        }
    }
    let ws = Workspace {
        x_range: [0.0, 600.0],
        y_range: [0.0, 300.0],
        sdf: None,
        corridor: None,
    };
    for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
        let wind = GridWind::new(g, data.clone(), interp).unwrap();
        report("wind", interp, &|| {
            optimize(
                &cfg,
                &veh,
                &wind,
                &ws,
                [50.0, 150.0, 75.0],
                [550.0, 150.0, 75.0],
                &[],
            )
        });
    } // The same with cell-to-cell noise of ±0.5 m/s, closer to a turbulent CFD mean field.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let rough: Vec<f32> = data.iter().map(|v| v + rng.gen_range(-0.5..0.5)).collect();
    for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
        let wind = GridWind::new(g, rough.clone(), interp).unwrap();
        report("rough", interp, &|| {
            optimize(
                &cfg,
                &veh,
                &wind,
                &ws,
                [50.0, 150.0, 75.0],
                [550.0, 150.0, 75.0],
                &[],
            )
        });
    }
}

/// In the height profile (wind grows with z) the optimizer should climb for a tailwind and
/// descend into weaker wind for a headwind (the paper's observation), which needs ∂w/∂z.
#[test]
fn profile_wind_makes_tailwinds_climb_and_headwinds_descend() {
    let cfg = PlannerConfig {
        endpoints: Endpoints::Balanced,
        ..PlannerConfig::default()
    };
    let veh = Vehicle::default();
    let westerly = ProfileWind::power_law(Wind {
        speed: 4.0,
        dir_deg: 270.0,
    });
    let ws = open_workspace();
    let mean_z =
        |t: &Trajectory| t.positions.iter().map(|p| p[2]).sum::<f64>() / t.positions.len() as f64;
    let east = optimize(&cfg, &veh, &westerly, &ws, START, GOAL, &[]).unwrap();
    let west = optimize(&cfg, &veh, &westerly, &ws, GOAL, START, &[]).unwrap();
    let d = dist(START, GOAL);
    let (z_tail, z_head) = (mean_z(&east), mean_z(&west));
    let (e_tail, e_head) = (
        east.energy / d * J_PER_M_TO_WH_PER_KM,
        west.energy / d * J_PER_M_TO_WH_PER_KM,
    );
    eprintln!(
        "profile wind: tailwind mean z {z_tail:.1} m, {e_tail:.3} Wh/km; \
         headwind mean z {z_head:.1} m, {e_head:.3} Wh/km"
    );
    assert!(z_tail > 80.0, "tailwind mean altitude {z_tail}");
    assert!(z_head < 70.0, "headwind mean altitude {z_head}");
    // Compared with holding 75 m: the profile wind there is 4·7.5^0.15 ≈ 5.4 m/s.
    assert!(e_tail < 12.12 && e_head > 12.12);
}

/// The differenced Hessian against central differences of the analytic Lagrangian gradient
/// σ∇f + Jᵀλ, with random multipliers on every row.
fn hessian_check(nlp: &mut CollocationNlp, z0: &[f64]) {
    let nv = nlp.num_variables();
    let m = nlp.num_constraints();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let lambda: Vec<f64> = (0..m).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let sigma = 0.7;
    let structure = nlp.hessian_entries();
    let mut values = vec![0.0; structure.len()];
    assert!(nlp.hessian_values(z0, sigma, &lambda, &mut values));
    let mut dense = vec![0.0; nv * nv];
    for (&(r, c), v) in structure.iter().zip(&values) {
        assert!(r >= c, "({r}, {c}) above the diagonal");
        dense[r * nv + c] += v;
        if r != c {
            dense[c * nv + r] += v;
        }
    }
    let jac = nlp.jacobian_structure();
    let lagrangian_grad = |nlp: &mut CollocationNlp, z: &[f64]| {
        let mut g = vec![0.0; nv];
        assert!(nlp.objective_gradient(z, &mut g));
        g.iter_mut().for_each(|v| *v *= sigma);
        let mut jv = vec![0.0; jac.len()];
        assert!(nlp.jacobian_values(z, &mut jv));
        for (&(r, c), v) in jac.iter().zip(&jv) {
            g[c] += lambda[r] * v;
        }
        g
    };
    let h = 1e-5;
    let mut worst: f64 = 0.0;
    for j in 0..nv {
        let (mut zp, mut zm) = (z0.to_vec(), z0.to_vec());
        zp[j] += h;
        zm[j] -= h;
        let (gp, gm) = (lagrangian_grad(nlp, &zp), lagrangian_grad(nlp, &zm));
        for r in 0..nv {
            let fd = (gp[r] - gm[r]) / (2.0 * h);
            worst = worst.max((fd - dense[r * nv + j]).abs() / fd.abs().max(1.0));
        }
    }
    eprintln!("planner NLP: worst error of the differenced Hessian {worst:.2e}");
    assert!(worst < 1e-4, "Hessian error {worst:e}");
    let mut sorted = structure.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), structure.len());
}

/// Grid SDF of a square block (half-width `BLOCK_H` about `BLOCK_C`, taller than the band): a
/// sharp corner, where a straight segment between clearance samples cuts closest.
fn block_sdf() -> GridScalar {
    sampled_sdf(block_distance, Interpolation::CatmullRom)
}

const BLOCK_C: [f64; 2] = [300.0, 120.0];
const BLOCK_H: f64 = 40.0;

fn block_distance(p: [f64; 3]) -> f64 {
    let qx = (p[0] - BLOCK_C[0]).abs() - BLOCK_H;
    let qy = (p[1] - BLOCK_C[1]).abs() - BLOCK_H;
    let outside = (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt();
    outside + qx.max(qy).min(0.0)
}

#[test]
fn a_segment_that_cuts_a_corner_is_refined_until_it_clears() {
    // Few nodes and a single clearance sample per segment: the optimum pulled tight round the
    // block's corners meets d_clr at the samples and cuts inside it between them.
    let coarse = PlannerConfig {
        nodes: 12,
        segment_samples: 1,
        sample_spacing: 1000.0,
        clearance_refinements: 0,
        ..PlannerConfig::default()
    };
    let veh = Vehicle::default();
    let sdf = block_sdf();
    let ws = Workspace {
        x_range: [0.0, 600.0],
        y_range: [0.0, 300.0],
        sdf: Some(&sdf),
        corridor: None,
    };
    let (start, goal) = ([50.0, 120.0, 75.0], [550.0, 120.0, 75.0]);
    let wind = UniformWind([-4.0, 0.0, 0.0]);
    let plain = run_candidate(&coarse, &veh, &wind, &ws, start, goal, 7, 0, 1);
    let clearance = |c: &Candidate| c.check.as_ref().and_then(|k| k.min_clearance_m).unwrap();
    eprintln!(
        "unrefined: min clearance {:.3} m, {:?}",
        clearance(&plain),
        plain.error
    );
    assert!(
        !plain.feasible(),
        "the coarse samples must let a segment cut the corner"
    );
    assert!(clearance(&plain) < coarse.clearance - coarse.check.clearance_slack);
    assert_eq!(plain.refinements, 0);

    let refining = PlannerConfig {
        clearance_refinements: 4,
        ..coarse
    };
    let refined = run_candidate(&refining, &veh, &wind, &ws, start, goal, 7, 0, 1);
    let (e0, e1) = (
        plain.trajectory.as_ref().unwrap().energy,
        refined.trajectory.as_ref().unwrap().energy,
    );
    eprintln!(
        "refined {} times: min clearance {:.3} m, energy {:.3} → {:.3} Wh, {:?}",
        refined.refinements,
        clearance(&refined),
        e0 / 3600.0,
        e1 / 3600.0,
        refined.error
    );
    assert!(refined.feasible(), "{:?}", refined.error);
    assert!((1..=4).contains(&refined.refinements));
    assert!(clearance(&refined) >= refining.clearance - refining.check.clearance_slack);
    // The same warm start and path round the block, a little wider: a little more energy,
    // never a different route.
    assert!(e1 >= e0 && e1 <= 1.02 * e0, "{e0} → {e1}");
}
