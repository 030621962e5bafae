//! Cost per query of the gridded-field interpolants (value + Jacobian), on a city-sized grid so
//! the cache behaviour is realistic: `cargo bench --bench windfield`.

use criterion::{Criterion, criterion_group, criterion_main};
use geowind::grid::Grid3;
use geowind::windfield::{GridWind, Interpolation, WindField};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // 300 × 300 × 80 cells × 3 components ≈ 86 MB of f32, like a 1.2 km block at 4 m / 1.5 m.
    let grid = Grid3 {
        nx: 300,
        ny: 300,
        nz: 80,
        dx: 4.0,
        dy: 4.0,
        dz: 1.5,
        origin: [0.0; 3],
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let data: Vec<f32> = (0..grid.len() * 3)
        .map(|_| rng.gen_range(-4.0..4.0))
        .collect();
    let ext = grid.extent();
    // Random points (cache-unfriendly) and a trajectory-like walk (what the planner does).
    let random: Vec<[f64; 3]> = (0..4096)
        .map(|_| {
            [
                rng.gen_range(0.0..ext[0]),
                rng.gen_range(0.0..ext[1]),
                rng.gen_range(30.0..ext[2]),
            ]
        })
        .collect();
    let walk: Vec<[f64; 3]> = (0..4096)
        .map(|i| {
            let s = i as f64 / 4096.0;
            [
                100.0 + 1000.0 * s,
                150.0 + 800.0 * s,
                75.0 + 20.0 * (6.0 * s).sin(),
            ]
        })
        .collect();
    for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
        let f = GridWind::new(grid, data.clone(), interp).unwrap();
        for (name, pts) in [("random", &random), ("walk", &walk)] {
            c.bench_function(&format!("{interp:?}/{name}/4096 queries"), |b| {
                b.iter(|| {
                    let mut acc = 0.0;
                    for &p in pts.iter() {
                        let (v, j) = f.sample(black_box(p));
                        acc += v[0] + j[0][0];
                    }
                    acc
                })
            });
        }
    }
}

// No plots: criterion's plotters backend panics on machines without system fonts, and the
// numbers are what the docs quote.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
