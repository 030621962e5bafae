//! `cargo bench --bench advection`: one semi-Lagrangian advection of a developed flow on an
//! 80 × 80 × 80 random block city (4 m × 4 m × 1.5 m cells, 4 m/s from 235°, so two inflow
//! sides), on every kernel this CPU has (`cfd::advection::Kernel`: scalar, AVX2, AVX-512),
//! side by side in one run. The kernels give the same bits; only their speed differs.

use criterion::{Criterion, criterion_group, criterion_main};
use geowind::cfd::advection::{Kernel, advect_with};
use geowind::cfd::solver::{Simulation, SolverSettings};
use geowind::wind::Wind;
use rand::{Rng, SeedableRng};

fn block_city(n: usize, nz: usize) -> Vec<u8> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut solid = vec![0u8; n * n * nz];
    // Blocks inside a 10-cell margin of open ground, as the solver's default margin.
    for _ in 0..(n * n / 80) {
        let (i0, j0) = (rng.gen_range(10..n - 20), rng.gen_range(10..n - 20));
        let (w, l) = (rng.gen_range(3..8), rng.gen_range(3..8));
        let top = rng.gen_range(5..30);
        for k in 0..top {
            for j in j0..j0 + l {
                for i in i0..i0 + w {
                    solid[(k * n + j) * n + i] = 1;
                }
            }
        }
    }
    solid
}

fn bench(c: &mut Criterion) {
    let (n, nz) = (80, 80);
    let solid = block_city(n, nz);
    let wind = Wind {
        speed: 4.0,
        dir_deg: 235.0,
    };
    let settings = SolverSettings {
        seed: 1,
        ..SolverSettings::default()
    };
    let mut sim = Simulation::new([n, n, nz], [4.0, 4.0, 1.5], &solid, wind, settings)
        .expect("the benchmark city is a valid domain");
    for _ in 0..20 {
        sim.step().expect("the benchmark flow steps");
    }
    let mut out = sim.vel.clone();
    let mut g = c.benchmark_group("advection_80x80x80");
    g.sample_size(10);
    for kernel in [Kernel::Scalar, Kernel::Avx2, Kernel::Avx512] {
        if !kernel.available() {
            eprintln!("advection: {kernel:?} is not available on this CPU");
            continue;
        }
        g.bench_function(format!("{kernel:?}"), |b| {
            b.iter(|| {
                advect_with(
                    kernel,
                    &sim.grid,
                    &sim.vel,
                    &sim.inflow,
                    sim.dt,
                    Default::default(),
                    &mut out,
                )
            })
        });
    }
    g.finish();
}

// No plots: criterion's plotters backend panics on machines without system fonts, and the
// numbers are what the docs quote.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
