//! Whole-solver tests: projection, mass balance, the empty-domain profile, determinism.

use super::boundary;
use super::solver::{Simulation, SolverSettings};
use crate::wind::Wind;

pub(crate) fn settings(seed: u64) -> SolverSettings {
    SolverSettings {
        divergence_tol: 1e-6,
        seed,
        ..SolverSettings::default()
    }
}

/// A 96 m × 80 m × 60 m domain at 4 m × 4 m × 2 m with an L-shaped building and a tower.
fn small_city() -> ([usize; 3], [f64; 3], Vec<u8>) {
    let (nx, ny, nz) = (24, 20, 30);
    let mut solid = vec![0u8; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let l_shape =
                    k < 8 && (6..12).contains(&i) && (5..15).contains(&j) && !(i >= 9 && j >= 9);
                let tower = k < 14 && (15..18).contains(&i) && (8..11).contains(&j);
                if l_shape || tower {
                    solid[(k * ny + j) * nx + i] = 1;
                }
            }
        }
    }
    ([nx, ny, nz], [4.0, 4.0, 2.0], solid)
}

#[test]
fn projection_is_divergence_free_and_mass_conserving() {
    let (dims, spacing, solid) = small_city();
    for dir in [270.0, 225.0, 110.0] {
        let wind = Wind {
            speed: 4.0,
            dir_deg: dir,
        };
        let mut sim = Simulation::new(dims, spacing, &solid, wind, settings(1)).unwrap();
        for _ in 0..5 {
            sim.step().unwrap();
        }
        let div_rel = sim.max_divergence() * spacing[0] / wind.speed;
        assert!(div_rel < 1e-5, "dir {dir}: max |div| dx/U = {div_rel:e}");
        let fl = boundary::fluxes(&sim.grid, &sim.vel);
        let imbalance = (fl.outflow - fl.inflow).abs() / fl.inflow;
        assert!(
            imbalance < 1e-3,
            "dir {dir}: outflow {} vs inflow {}",
            fl.outflow,
            fl.inflow
        );
        // Solid faces carry no flow.
        for (n, r) in sim.grid.u_role.iter().enumerate() {
            if *r == super::mac::Role::Fixed {
                assert_eq!(sim.vel.u[n], 0.0);
            }
        }
    }
}

/// An open top lets the air the buildings lift leave upward: the net flux through it is
/// positive, the outflow sides balance inflow against outflow plus top, and the field stays
/// divergence-free. Under the default lid nothing crosses the top.
#[test]
fn open_top_passes_the_lifted_air_and_keeps_the_mass_balance() {
    use super::boundary::TopBoundary;
    let (dims, spacing, solid) = small_city();
    // A low lid (36 m over a 28 m tower) makes the blockage large.
    let nz = 18;
    let solid = solid[..dims[0] * dims[1] * nz].to_vec();
    let dims = [dims[0], dims[1], nz];
    for dir in [270.0, 225.0] {
        let wind = Wind {
            speed: 4.0,
            dir_deg: dir,
        };
        let run = |top: TopBoundary| {
            let s = SolverSettings { top, ..settings(1) };
            let mut sim = Simulation::new(dims, spacing, &solid, wind, s).unwrap();
            for _ in 0..6 {
                sim.step().unwrap();
            }
            sim
        };
        let open = run(TopBoundary::Open);
        let div_rel = open.max_divergence() * spacing[0] / wind.speed;
        assert!(div_rel < 1e-5, "dir {dir}: max |div| dx/U = {div_rel:e}");
        let fl = boundary::fluxes(&open.grid, &open.vel);
        assert!(fl.top > 1e-3 * fl.inflow, "dir {dir}: top flux {}", fl.top);
        let imbalance = (fl.outflow + fl.top - fl.inflow).abs() / fl.inflow;
        assert!(imbalance < 1e-3, "dir {dir}: {fl:?}");
        let lid = run(TopBoundary::FreeSlip);
        let fl = boundary::fluxes(&lid.grid, &lid.vel);
        assert_eq!(fl.top, 0.0);
        assert!((fl.outflow - fl.inflow).abs() < 1e-3 * fl.inflow, "{fl:?}");
    }
}

#[test]
fn same_seed_gives_bit_identical_fields() {
    let (dims, spacing, solid) = small_city();
    let wind = Wind {
        speed: 3.0,
        dir_deg: 240.0,
    };
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Simulation::new(dims, spacing, &solid, wind, settings(seed)).unwrap();
            for _ in 0..4 {
                sim.step().unwrap();
            }
            sim.vel
        })
    };
    let a = run(2, 9);
    assert!(a == run(2, 9), "same seed and threads differ");
    // Reductions run in fixed chunk order, so the thread count does not matter either.
    assert!(a == run(1, 9), "thread count changed the result");
    assert!(a != run(2, 10), "the seed has no effect");
}

/// Empty domain: far from the inflow the mean streamwise profile keeps the power law (the
/// log-law ground stress with the matching z₀ neither accelerates nor stalls the flow).
#[test]
#[cfg_attr(debug_assertions, ignore = "slow in debug builds; run with --release")]
fn empty_domain_keeps_the_inflow_profile() {
    let (nx, ny, nz) = (24, 12, 50);
    let spacing = [8.0, 8.0, 3.0];
    let solid = vec![0u8; nx * ny * nz];
    let wind = Wind {
        speed: 4.0,
        dir_deg: 270.0,
    };
    let mut sim = Simulation::new([nx, ny, nz], spacing, &solid, wind, settings(3)).unwrap();
    let mut avg = super::averaging::Averager::new(&sim.grid);
    let flow_through = nx as f64 * spacing[0] / wind.speed;
    while sim.time < flow_through {
        sim.step().unwrap();
    }
    while sim.time < 1.5 * flow_through {
        sim.step().unwrap();
        avg.add(&sim.grid, &sim.vel);
    }
    let mean = avg.mean();
    let (i, j) = (nx / 2, ny / 2);
    for k in 0..nz {
        let z = (k as f64 + 0.5) * spacing[2];
        if !(10.0..=150.0).contains(&z) {
            continue;
        }
        let u = mean[3 * sim.grid.cell(k, j, i)];
        let want = wind.profile_speed(z);
        assert!(
            (u - want).abs() < 0.1 * want,
            "z = {z} m: u = {u:.3}, power law {want:.3}"
        );
    }
}

/// An interrupted run resumed from its checkpoint writes exactly the field an uninterrupted
/// run writes, with and without a precursor (a resumed run does not repeat it: the
/// checkpoint holds the fine flow it started).
#[test]
fn resumed_run_is_bit_identical() {
    use super::run::{Domain, RunConfig, Schedule, execute};
    let (dims, spacing, solid) = small_city();
    let domain = Domain {
        dims,
        spacing,
        origin: [0.0; 3],
        margin: [0, 0],
        solid,
        delivered_nz: dims[2],
        h_max: 28.0,
    };
    let wind = Wind {
        speed: 4.0,
        dir_deg: 200.0,
    };
    let dir = tempfile::tempdir().unwrap();
    for precursor_s in [0.0, 3.0] {
        let config =
            |name: &str, windows: f64, max_windows: f64, tol: f64, resume: bool| RunConfig {
                out: dir.path().join(format!("{precursor_s}_{name}")),
                solver: settings(5),
                schedule: Schedule {
                    precursor_s,
                    spinup_s: 2.0,
                    average_s: windows * 1.5,
                    max_average_s: max_windows * 1.5,
                    window_s: 1.5,
                    mean_tol: tol,
                },
                resume,
                progress: false,
                checkpoint_every_s: 1e9,
                source_city: "test".into(),
            };
        let path = |n: &str| dir.path().join(format!("{precursor_s}_{n}"));
        // Reference: three windows, any change accepted.
        let s = execute(&domain, wind, &config("ref.npy", 3.0, 3.0, 1.0, false)).unwrap();
        assert_eq!(s.precursor.is_some(), precursor_s > 0.0);
        // Interrupted: an unreachable tolerance stops it after two windows with a checkpoint.
        let err = execute(&domain, wind, &config("b.npy", 2.0, 2.0, 1e-30, false)).unwrap_err();
        assert!(err.to_string().contains("--resume"), "{err}");
        assert!(path("b.ckpt").exists());
        assert!(!path("b.npy").exists());
        let s = execute(&domain, wind, &config("b.npy", 3.0, 3.0, 1.0, true)).unwrap();
        // The precursor's figures survive the checkpoint for the sidecar.
        assert_eq!(s.precursor.is_some(), precursor_s > 0.0);
        let read = |n: &str| std::fs::read(path(n)).unwrap();
        assert!(read("ref.npy") == read("b.npy"), "resumed field differs");
        assert!(!path("b.ckpt").exists());
        // A resume against different settings is refused.
        execute(&domain, wind, &config("c.npy", 2.0, 2.0, 1e-30, false)).unwrap_err();
        let other = Wind { speed: 5.0, ..wind };
        let e = execute(&domain, other, &config("c.npy", 3.0, 3.0, 1.0, true)).unwrap_err();
        assert!(e.to_string().contains("different"), "{e}");
    }
    // The precursor changes the field (it is a different start), and a checkpoint of a run
    // without one is not resumed as a run with one.
    assert!(
        std::fs::read(dir.path().join("0_ref.npy")).unwrap()
            != std::fs::read(dir.path().join("3_ref.npy")).unwrap()
    );
}

/// The precursor's flow arrives on the fine grid divergence-free, with the boundary values
/// of the fine grid, and already carries the wake the coarse grid resolved.
#[test]
fn precursor_start_is_divergence_free_and_carries_the_wake() {
    let (dims, spacing, solid) = small_city();
    let wind = Wind {
        speed: 4.0,
        dir_deg: 270.0,
    };
    let mut sim = Simulation::new(dims, spacing, &solid, wind, settings(3)).unwrap();
    let cg = super::precursor::coarsen(dims, spacing, &solid);
    let mut coarse = Simulation::new(cg.dims, cg.spacing, &cg.solid, wind, settings(3)).unwrap();
    for _ in 0..20 {
        coarse.step().unwrap();
    }
    let g = sim.grid.clone();
    // Before: the power-law start, no wake two cells behind the tower at 10 m.
    let probe = |s: &Simulation| s.vel.at_centre(&g, 5, 9, 19)[0];
    let before = probe(&sim);
    let vel = super::precursor::prolong(&coarse.grid, &coarse.vel, &sim.grid);
    let stats = sim.restart_from(vel).unwrap();
    let after = probe(&sim);
    assert!(stats.iterations > 0);
    assert!(sim.max_divergence() <= sim.divergence_tol_abs() * (1.0 + 1e-9));
    assert!(
        after < 0.7 * before,
        "wake speed {after:.3} against the start's {before:.3} m/s"
    );
    // Solid faces carry nothing; the run goes on from here.
    for c in super::mac::Comp::ALL {
        for (v, r) in sim.vel.comp(c).iter().zip(g.roles(c)) {
            if *r == super::mac::Role::Fixed {
                assert_eq!(*v, 0.0);
            }
        }
    }
    sim.step().unwrap();
}

/// The wake behind a building is unsteady: its velocity fluctuates far more than the
/// undisturbed stream, which only carries the small inflow perturbations.
#[test]
#[cfg_attr(debug_assertions, ignore = "slow in debug builds; run with --release")]
fn wake_behind_a_tower_fluctuates() {
    // The small city with 10 cells (the default 40 m margin) of open ground downstream, so
    // the outflow side is not just 6 cells behind the tower.
    let (dims, spacing, solid) = small_city();
    let extra = 10;
    let nx = dims[0] + extra;
    let mut padded = vec![0u8; nx * dims[1] * dims[2]];
    for (row, src) in solid.chunks(dims[0]).enumerate() {
        padded[row * nx..row * nx + dims[0]].copy_from_slice(src);
    }
    let (dims, solid) = ([nx, dims[1], dims[2]], padded);
    let wind = Wind {
        speed: 4.0,
        dir_deg: 270.0,
    };
    let mut sim = Simulation::new(dims, spacing, &solid, wind, settings(2)).unwrap();
    let g = sim.grid.clone();
    // Two cells behind the tower (i 15..18, j 8..11, 28 m tall) at 10 m; the undisturbed
    // stream at 55 m near the inflow and over the middle of the domain (not in any wake).
    let probes = [g.cell(5, 9, 19), g.cell(27, 9, 2), g.cell(27, 9, 10)];
    let mut samples = vec![Vec::new(); probes.len()];
    for step in 0..90 {
        sim.step().unwrap();
        if step >= 30 {
            for (s, &c) in samples.iter_mut().zip(&probes) {
                let (k, rest) = (c / (g.nx * g.ny), c % (g.nx * g.ny));
                s.push(sim.vel.at_centre(&g, k, rest / g.nx, rest % g.nx)[0]);
            }
        }
    }
    let std = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let wake = std(&samples[0]);
    let free = std(&samples[1]).max(std(&samples[2]));
    eprintln!("u std: wake {wake:.3} m/s, free stream {free:.3} m/s");
    assert!(wake > 0.1 * wind.speed, "wake std {wake:.3} m/s");
    // Measured (solver version 3): wake 0.449, free stream 0.130 m/s (the 5 % inflow
    // perturbations). Before the downstream padding and backflow prevention the wake read
    // 0.587 m/s, inflated by air drawn in through the outflow 6 cells behind the tower.
    assert!(
        wake > 3.0 * free,
        "wake {wake:.3} vs free stream {free:.3} m/s"
    );
}

/// A building on the city's inflow edge with a notch open only to the inflow and the sky.
/// Without open ground in front, the prescribed inflow enters the notch and must leave it
/// upward as a jet; the default fetch lets it go around. The field is cropped back to the
/// city's grid and origin.
#[test]
fn fetch_margin_removes_the_inflow_jet_of_an_edge_building() {
    use super::run::{Domain, default_margin_m, top_over_hmax};
    let mut city = crate::city::HeightMap::new(16, 16, 4.0, 4.0);
    for j in 2..14 {
        for i in 0..6 {
            // The notch: columns 0–2 of rows 6–9 stay open.
            if !((6..10).contains(&j) && i < 3) {
                city.heights[j * 16 + i] = 30.0;
            }
        }
    }
    let vox = crate::city::voxel::voxelize(&city, 1.5, 60.0).unwrap();
    let wind = Wind {
        speed: 4.0,
        dir_deg: 270.0,
    };
    let max_speed = |margin_m: f64| {
        let d = Domain::from_voxels(&vox, 60.0, margin_m, top_over_hmax()).unwrap();
        let mut sim = Simulation::new(d.dims, d.spacing, &d.solid, wind, settings(3)).unwrap();
        (0..20)
            .map(|_| sim.step().unwrap().max_speed)
            .fold(0.0, f64::max)
    };
    let top_speed = wind.profile_speed(120.0);
    let (without, with) = (max_speed(0.0), max_speed(default_margin_m()));
    assert!(
        without > 3.0 * top_speed,
        "no jet without a margin: {without:.1} m/s"
    );
    assert!(with < 2.0 * top_speed, "jet with a margin: {with:.1} m/s");

    let d = Domain::from_voxels(&vox, 60.0, default_margin_m(), top_over_hmax()).unwrap();
    // The 30 m city's top is max(60 m, 4 × 30 m) = 120 m: 80 layers; 3 H is 90 m.
    assert_eq!(d.dims[2], 80);
    let low = Domain::from_voxels(&vox, 60.0, default_margin_m(), 3.0).unwrap();
    assert_eq!(low.dims[2], 60);
    for bad in [1.0, 0.5, f64::NAN, 50.0] {
        let e = Domain::from_voxels(&vox, 60.0, default_margin_m(), bad).unwrap_err();
        assert!(e.to_string().contains("--top-over-hmax"), "{e}");
    }
    assert_eq!(d.margin, [10, 10]);
    assert_eq!(d.city_dims(), [16, 16]);
    assert_eq!(&d.origin[..2], &[-40.0, -40.0]);
    // The city's solid cells sit inside the margin: row 3, column 0 is built.
    let nx = d.dims[0];
    assert_eq!(d.solid[(10 + 3) * nx + 10], 1);
    assert_eq!(d.solid[(10 + 3) * nx + 9], 0);
}

/// Kernel timing on a 240 m block city (not a test: run with
/// `cargo test --release --lib kernel_timing -- --ignored --nocapture`). One thread; the
/// minimum wall time over repetitions of each kernel, so other load on the machine mostly
/// drops out. Prints a checksum of the advected field and the CG iteration counts, which
/// must not change between builds.
#[test]
#[ignore]
fn kernel_timing() {
    use super::advection::advect;
    use std::time::Instant;
    let (nx, ny, nz) = (60, 60, 100);
    let mut solid = vec![0u8; nx * ny * nz];
    for bj in 0..7 {
        for bi in 0..7 {
            let h = 6 + (bi * 7 + bj * 13) % 21;
            for k in 0..h {
                for j in 2 + bj * 8..7 + bj * 8 {
                    for i in 2 + bi * 8..7 + bi * 8 {
                        solid[(k * ny + j) * nx + i] = 1;
                    }
                }
            }
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| {
        let wind = Wind {
            speed: 4.0,
            dir_deg: 235.0,
        };
        let mut sim =
            Simulation::new([nx, ny, nz], [4.0, 4.0, 1.5], &solid, wind, settings(3)).unwrap();
        let mut its = Vec::new();
        let mut proj = Vec::new();
        for _ in 0..16 {
            let r = sim.step().unwrap();
            its.push(r.poisson.iterations);
            proj.push(r.seconds[2] / r.poisson.iterations.max(1) as f64);
        }
        let mut out = sim.vel.clone();
        let mut best = f64::INFINITY;
        for _ in 0..8 {
            let t = Instant::now();
            advect(
                &sim.grid,
                &sim.vel,
                &sim.inflow,
                sim.dt,
                Default::default(),
                &mut out,
            );
            best = best.min(t.elapsed().as_secs_f64());
        }
        let sum: f64 = out.u.iter().chain(&out.v).chain(&out.w).sum();
        proj.sort_by(f64::total_cmp);
        println!(
            "advect min {:.4} s, projection per CG iteration min {:.5} median {:.5} s, \
             CG its {its:?}, checksum {sum:.17e}",
            best,
            proj[0],
            proj[proj.len() / 2]
        );
    });
}

/// The AVX-512 lane kernel of the advection (`advection::lanes`) against the scalar passes,
/// bit for bit, on a developed flow with two inflow sides (so lanes fall back to the scalar
/// code where the back-trace leaves the domain), roughened with noise and exact ±0.
#[test]
fn lane_advection_is_bit_identical_to_the_scalar_passes() {
    use super::advection::{Kernel, Sampler, advect_plane, advect_with};
    use super::mac::Comp;
    use rand::{Rng, SeedableRng};
    let kernels: Vec<Kernel> = [Kernel::Avx2, Kernel::Avx512]
        .into_iter()
        .filter(|k| k.available())
        .collect();
    if kernels.is_empty() {
        eprintln!("no AVX2 on this CPU: the lane kernels are not used, nothing to compare");
        return;
    }
    let (dims, spacing, solid) = small_city();
    let wind = Wind {
        speed: 4.0,
        dir_deg: 235.0,
    };
    let mut sim = Simulation::new(dims, spacing, &solid, wind, settings(5)).unwrap();
    for _ in 0..6 {
        sim.step().unwrap();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for c in Comp::ALL {
        for v in sim.vel.comp_mut(c) {
            match rng.gen_range(0..20) {
                0 => *v = 0.0,
                1 => *v = -0.0,
                2 => *v *= 6.0,
                _ => *v += rng.gen_range(-0.5..0.5),
            }
        }
    }
    let s = Sampler {
        grid: &sim.grid,
        vel: &sim.vel,
        inflow: &sim.inflow,
        interpolant: Default::default(),
    };
    let mut scalar = sim.vel.clone();
    for c in Comp::ALL {
        let [ni, nj, _] = sim.grid.dims(c);
        for (k, plane) in scalar.comp_mut(c).chunks_mut(ni * nj).enumerate() {
            advect_plane(&s, c, k, sim.dt, plane);
        }
    }
    for kernel in kernels {
        let mut wide = sim.vel.clone();
        advect_with(
            kernel,
            &sim.grid,
            &sim.vel,
            &sim.inflow,
            sim.dt,
            Default::default(),
            &mut wide,
        );
        let mut compared = 0;
        for c in Comp::ALL {
            for (a, b) in wide.comp(c).iter().zip(scalar.comp(c)) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{kernel:?}, component {c:?}: {a} against {b}"
                );
                compared += 1;
            }
        }
        assert!(compared > 40_000);
    }
}
