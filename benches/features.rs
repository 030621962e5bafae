//! `cargo bench --bench features`: the SDF and the MDDF sweeps on a 160 × 160 × 60 random
//! block city (a smaller stand-in for sample city A; `bench/features.sh` times A itself).

use criterion::{Criterion, criterion_group, criterion_main};
use geowind::city::{HeightMap, voxel};
use geowind::features::{self, FeatureParams, mddf, sdf};
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn city(n: usize) -> HeightMap {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut h = HeightMap::new(n, n, 4.0, 4.0);
    for _ in 0..(n * n / 60) {
        let (i0, j0) = (rng.gen_range(0..n), rng.gen_range(0..n));
        let (w, l) = (rng.gen_range(3..10), rng.gen_range(3..10));
        let z: f32 = rng.gen_range(6.0..60.0);
        for j in j0..(j0 + l).min(n) {
            for i in i0..(i0 + w).min(n) {
                h.heights[j * n + i] = z;
            }
        }
    }
    h
}

fn bench(c: &mut Criterion) {
    let params = FeatureParams {
        top_m: 90.0,
        ..FeatureParams::default()
    };
    let h = city(160);
    let vox = voxel::voxelize(&h, params.dz_m, params.top_m).unwrap();
    let mut g = c.benchmark_group("features_160x160x60");
    g.sample_size(10);
    g.bench_function("sdf", |b| b.iter(|| black_box(sdf::signed_distance(&vox))));
    let layer = &vox.solid[..160 * 160];
    let plane = mddf::Plane {
        solid: layer,
        na: 160,
        nb: 160,
        sa: 4.0,
        sb: 4.0,
        sides: [mddf::Side::Stop; 4],
        sublines: params.ray_sublines,
        anchor: [0.0; 2],
        reach: None,
    };
    let dirs = mddf::fan_dirs(32);
    let mut out = vec![0f32; 160 * 160];
    let mut scratch = mddf::SweepScratch::default();
    g.bench_function("mddf_sweep_one_layer_32_rays", |b| {
        b.iter(|| {
            for d in &dirs {
                mddf::sweep(&plane, *d, &mut out, &mut scratch);
            }
            black_box(&out);
        })
    });
    g.bench_function("all_channels", |b| {
        b.iter(|| black_box(features::compute(&vox, &params)))
    });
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
