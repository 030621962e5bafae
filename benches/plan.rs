//! Planner benchmark (issue 4): one warm start (RRT + NLP) for a ~1.2 km mission over a
//! 1.2 km city (300 × 300 cells of 4 m, 100 layers of 1.5 m) with a gridded wind field, and
//! 10 warm starts through `geowind plan` on 1 and 2 worker processes.
//!
//! `cargo bench --bench plan` (add `-- --quick` for 3 instead of 10 in-process warm starts,
//! `-- --differenced-only` to skip the limited-memory Hessian and the CLI runs, e.g. under a
//! profiler; `-- --differenced-only --ldl-only` also skips MUMPS).
//! Prints wall and on-CPU time (the machine may be shared: wall time then includes waiting for
//! a core, CPU time does not), iterations, time per Ipopt iteration, and where the time goes.

use geowind::city::{HeightMap, voxel::voxelize};
use geowind::energy::Vehicle;
use geowind::grid::Grid3;
use geowind::planner::{self, HessianMode, PlannerConfig, Workspace};
use geowind::windfield::{GridScalar, GridWind, Interpolation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// On-CPU time of the calling thread (Linux schedstat), s.
fn thread_cpu() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

/// City blocks of 40 m × 40 m on a 60 m street grid, heights 12–110 m, one in ten a 140 m
/// tower (above the flight band), seeded.
fn city() -> HeightMap {
    let mut h = HeightMap::new(300, 300, 4.0, 4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    for bj in 0..20 {
        for bi in 0..20 {
            let z: f32 = if rng.gen_bool(0.1) {
                140.0
            } else {
                rng.gen_range(12.0..110.0)
            };
            if rng.gen_bool(0.25) {
                continue; // a park
            }
            for j in bj * 15 + 3..bj * 15 + 13 {
                for i in bi * 15 + 3..bi * 15 + 13 {
                    h.heights[j * 300 + i] = z;
                }
            }
        }
    }
    h
}

/// A westerly that follows the power law aloft, is slowed near buildings (by the SDF) and
/// swirls round them: cell-to-cell structure like a CFD mean field's.
fn wind(grid: &Grid3, sdf: &[f32]) -> Vec<f32> {
    let mut data = Vec::with_capacity(grid.len() * 3);
    for k in 0..grid.nz {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let p = grid.centre(k, j, i);
                let d = f64::from(sdf[grid.idx(k, j, i)]).clamp(0.0, 40.0) / 40.0;
                let u = 4.0 * (p[2] / 10.0).powf(0.15) * (0.3 + 0.7 * d);
                let v = 1.5 * (1.0 - d) * (p[0] / 37.0).sin();
                let w = 0.5 * (1.0 - d) * (p[1] / 29.0).cos();
                data.extend([u as f32, v as f32, w as f32]);
            }
        }
    }
    data
}

const START: [f64; 3] = [122.0, 242.0, 60.0];
const GOAL: [f64; 3] = [1082.0, 962.0, 80.0];

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let runs = if quick { 3 } else { 10 };
    let differenced_only = std::env::args().any(|a| a == "--differenced-only");
    let t = Instant::now();
    let h = city();
    let vox = voxelize(&h, 1.5, 150.0).unwrap();
    let sdf_data = geowind::features::sdf::signed_distance(&vox);
    let grid = vox.grid;
    let wind_data = wind(&grid, &sdf_data);
    let sdf = GridScalar::new(grid, sdf_data, Interpolation::CatmullRom).unwrap();
    let field = GridWind::new(grid, wind_data.clone(), Interpolation::CatmullRom).unwrap();
    let d = ((GOAL[0] - START[0]).powi(2) + (GOAL[1] - START[1]).powi(2)).sqrt();
    println!(
        "setup (city, voxels, SDF, wind) {:.2} s; mission {:.0} m horizontal over a {}×{}×{} grid",
        t.elapsed().as_secs_f64(),
        d,
        grid.nx,
        grid.ny,
        grid.nz
    );
    let ws = Workspace::of_grid(&grid, Some(&sdf));
    let veh = Vehicle::default();
    use geowind::ipopt::LinearSolver::{GeowindLdl, Mumps};
    let mut modes = vec![
        (HessianMode::Differenced, GeowindLdl),
        (HessianMode::Differenced, Mumps),
    ];
    if std::env::args().any(|a| a == "--ldl-only") {
        modes.pop();
    } else if !differenced_only {
        modes.push((HessianMode::LimitedMemory, GeowindLdl));
    }
    for &(mode, linear_solver) in &modes {
        let mut cfg = PlannerConfig {
            hessian: mode,
            ..PlannerConfig::default()
        };
        cfg.ipopt.linear_solver = linear_solver;
        let mut energies = Vec::new();
        let (mut wall, mut cpu, mut it, mut rrt, mut nlp, mut cb, mut ok) =
            (0.0, 0.0, 0, 0.0, 0.0, [0.0; 3], 0);
        let mut best = f64::INFINITY;
        for r in 0..runs {
            let (w0, c0) = (Instant::now(), thread_cpu());
            let c = planner::run_candidate(&cfg, &veh, &field, &ws, START, GOAL, 0, r, runs);
            wall += w0.elapsed().as_secs_f64();
            cpu += thread_cpu() - c0;
            rrt += c.rrt_s;
            nlp += c.nlp_s;
            if let Some(t) = &c.trajectory {
                it += t.iterations;
                cb[0] += t.callback_times.objective_s;
                cb[1] += t.callback_times.constraints_s;
                cb[2] += t.callback_times.hessian_s;
                if c.feasible() {
                    ok += 1;
                    best = best.min(t.energy);
                }
                energies.push(format!(
                    "{:.4}",
                    t.energy / d * geowind::energy::J_PER_M_TO_WH_PER_KM
                ));
            }
            if let Some(e) = &c.error {
                println!("  warm start {r}: {e}");
            }
        }
        let n = runs as f64;
        println!(
            "{mode:?} Hessian, {linear_solver:?}, {runs} warm starts in one process: {ok} feasible, best {:.3} Wh/km\n  \
             Wh/km per warm start: {}\n  \
             per warm start: wall {:.3} s, CPU {:.3} s; RRT {:.4} s, NLP {:.3} s, {:.0} Ipopt iterations, \
             {:.2} ms per iteration\n  \
             NLP split: objective {:.1} %, constraints + Jacobian {:.1} %, Hessian {:.1} %, Ipopt + linear solver {:.1} %",
            best / d * geowind::energy::J_PER_M_TO_WH_PER_KM,
            energies.join(" "),
            wall / n,
            cpu / n,
            rrt / n,
            nlp / n,
            it as f64 / n,
            1e3 * nlp / it.max(1) as f64,
            100.0 * cb[0] / nlp,
            100.0 * cb[1] / nlp,
            100.0 * cb[2] / nlp,
            100.0 * (nlp - cb.iter().sum::<f64>()) / nlp
        );
    }
    if differenced_only {
        return;
    }
    // 10 warm starts through the CLI, whose workers rebuild the setup from files.
    let dir = tempfile::tempdir().unwrap();
    let city_path = dir.path().join("city.npy");
    h.save(&city_path, serde_json::Map::new()).unwrap();
    let wind_path = dir.path().join("wind.npy");
    geowind::io::npy::write(&wind_path, &[grid.nz, grid.ny, grid.nx, 3], &wind_data).unwrap();
    for threads in ["1", "2"] {
        cli(threads, &city_path, &wind_path);
    }
}

fn cli(threads: &str, city: &Path, wind: &Path) {
    let fmt = |p: [f64; 3]| format!("{},{},{}", p[0], p[1], p[2]);
    let t = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["--threads", threads, "plan", "--city"])
        .arg(city)
        .args(["--wind", "4,270", "--planning-wind"])
        .arg(wind)
        .args(["--start", &fmt(START), "--goal", &fmt(GOAL)])
        .args(["--inits", "10", "--json"])
        .output()
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    if !out.status.success() {
        println!(
            "geowind plan failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        return;
    }
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tm = &doc["timings"];
    let f = |k: &str| tm[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "geowind plan --inits 10 --threads {threads}: warm starts {:.3} s wall (RRT {:.3} s + NLP {:.3} s \
         summed), setup {:.3} s (city {:.3}, SDF {:.3}, wind file {:.3}), process total {:.3} s, \
         command {wall:.3} s; {:.3} Wh/km",
        f("candidates_wall_s"),
        f("rrt_s"),
        f("nlp_s"),
        f("load_city_s") + f("geometry_s") + f("planning_wind_s"),
        f("load_city_s"),
        f("geometry_s"),
        f("planning_wind_s"),
        f("total_s"),
        doc["wh_per_km"].as_f64().unwrap_or(f64::NAN)
    );
}
