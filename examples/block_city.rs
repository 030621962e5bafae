//! Write a seeded random block city (height map + sidecar) for CFD benchmarks, standing in for
//! data/cities/ci.npy until that file exists:
//! `cargo run --release --example block_city -- OUT.npy SIZE_M [SEED]`.
//! Blocks of 5×5 cells (20 m at 4 m cells) separated by 3-cell (12 m) streets, each block
//! holding a building of 8–40 m with probability 0.7, and a 40 m building-free margin.

use geowind::city::HeightMap;
use rand::{Rng, SeedableRng};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: block_city OUT.npy SIZE_M [SEED]");
        std::process::exit(2);
    }
    let size: f64 = args[2].parse().expect("SIZE_M is a number");
    let seed: u64 = args
        .get(3)
        .map_or(1, |s| s.parse().expect("SEED is an integer"));
    let dx = 4.0;
    let n = (size / dx).round() as usize;
    let mut h = HeightMap::new(n, n, dx, dx);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (block, street, margin) = (5, 3, 10);
    let pitch = block + street;
    let mut j0 = margin;
    while j0 + block <= n - margin {
        let mut i0 = margin;
        while i0 + block <= n - margin {
            if rng.r#gen::<f64>() < 0.7 {
                let height: f32 = rng.gen_range(8.0..40.0);
                for j in j0..j0 + block {
                    for i in i0..i0 + block {
                        h.heights[j * n + i] = height;
                    }
                }
            }
            i0 += pitch;
        }
        j0 += pitch;
    }
    h.save(std::path::Path::new(&args[1]), serde_json::Map::new())
        .expect("writes the city");
    eprintln!(
        "wrote {} ({n} × {n} cells, max height {:.1} m)",
        args[1],
        h.max_height()
    );
}
