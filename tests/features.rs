//! Feature invariants on small random cities: the DIR 270 path is the unrotated computation,
//! a city turned by an exact quarter turn with the wind turned alike gives identical features,
//! and turning the city alone permutes occupancy/SDF/height and phase-shifts the horizontal
//! MDDF modes exactly as the angular DFT predicts.

use geowind::city::{City, HeightMap, rotate, voxel};
use geowind::features::{self, FeatureParams, N_CHANNELS};
use geowind::wind::Wind;
use rand::{Rng, SeedableRng};

fn random_city(seed: u64, nx: usize, ny: usize) -> HeightMap {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut h = HeightMap::new(nx, ny, 4.0, 4.0);
    for _ in 0..(nx * ny / 30) {
        let (i0, j0) = (rng.gen_range(0..nx), rng.gen_range(0..ny));
        let (w, l) = (rng.gen_range(1..6), rng.gen_range(1..6));
        let z: f32 = rng.gen_range(3.0..40.0);
        for j in j0..(j0 + l).min(ny) {
            for i in i0..(i0 + w).min(nx) {
                h.heights[j * nx + i] = z;
            }
        }
    }
    h
}

fn small_params() -> FeatureParams {
    FeatureParams {
        top_m: 45.0,
        ..FeatureParams::default()
    }
}

#[test]
fn dir_270_is_bit_identical_to_the_unrotated_path() {
    let h = random_city(1, 37, 29);
    let p = small_params();
    let (f, _) = features::for_city(
        &City::Heights(h.clone()),
        &Wind {
            speed: 4.0,
            dir_deg: 270.0,
        },
        &p,
    )
    .unwrap();
    let vox = voxel::voxelize(&h, p.dz_m, p.top_m).unwrap();
    let (direct, _) = features::compute(&vox, &p);
    assert_eq!(f.grid, vox.grid);
    assert!(
        f.data
            .iter()
            .zip(&direct)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}

#[test]
fn quarter_turned_city_and_wind_give_identical_features() {
    let h = random_city(2, 31, 23);
    let p = small_params();
    let (base, _) = features::for_city(
        &City::Heights(h.clone()),
        &Wind {
            speed: 4.0,
            dir_deg: 270.0,
        },
        &p,
    )
    .unwrap();
    // Turn the city 90° counter-clockwise; the wind turns with it: from 270 to 180.
    for turns in 1..4 {
        let turned = rotate::rotate_quarter(&h, turns);
        let dir = (270.0 - 90.0 * turns as f64).rem_euclid(360.0);
        let (f, _) = features::for_city(
            &City::Heights(turned),
            &Wind {
                speed: 4.0,
                dir_deg: dir,
            },
            &p,
        )
        .unwrap();
        assert_eq!(
            (f.grid.nx, f.grid.ny, f.grid.nz),
            (base.grid.nx, base.grid.ny, base.grid.nz)
        );
        assert!(
            f.data
                .iter()
                .zip(&base.data)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{turns} quarter turns"
        );
    }
}

#[test]
fn turning_the_city_alone_permutes_features() {
    let h = random_city(3, 33, 27);
    let p = small_params();
    let g0 = voxel::voxelize(&h, p.dz_m, p.top_m).unwrap();
    let (f0, _) = features::compute(&g0, &p);
    let turned = rotate::rotate_quarter(&h, 1);
    let g1 = voxel::voxelize(&turned, p.dz_m, p.top_m).unwrap();
    let (f1, _) = features::compute(&g1, &p);
    let (nx, ny, nz) = (h.nx, h.ny, g0.grid.nz);
    let mut worst = 0f32;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                // A quarter turn counter-clockwise sends (j, i) to (j', i') = (i, ny − 1 − j).
                let a = &f0[g0.grid.idx(k, j, i) * N_CHANNELS..][..N_CHANNELS];
                let b = &f1[g1.grid.idx(k, i, ny - 1 - j) * N_CHANNELS..][..N_CHANNELS];
                assert_eq!(a[0], b[0]);
                assert!((a[1] - b[1]).abs() < 1e-6, "sdf");
                assert_eq!(a[2], b[2]);
                // Rays turn by +90°, so mode m gains the phase e^{i m π/2}.
                let want = [a[3], -a[5], a[4], -a[6], -a[7], a[9], -a[8]];
                for c in 0..7 {
                    worst = worst.max((b[3 + c] - want[c]).abs());
                }
            }
        }
    }
    assert!(worst < 1e-5, "horizontal MDDF off by {worst}");
}

#[test]
fn general_angle_rotation_keeps_buildings() {
    // A 30° turn resamples: the built volume is preserved to within the resampling error.
    let h = random_city(4, 40, 40);
    let p = small_params();
    let (f, _) = features::for_city(
        &City::Heights(h.clone()),
        &Wind {
            speed: 4.0,
            dir_deg: 240.0,
        },
        &p,
    )
    .unwrap();
    let solid: f64 = f.data.chunks(N_CHANNELS).map(|c| c[0] as f64).sum();
    let vox = voxel::voxelize(&h, p.dz_m, p.top_m).unwrap();
    let want: f64 = vox.solid.iter().map(|&s| s as f64).sum();
    assert!((solid - want).abs() / want < 0.05, "{solid} vs {want}");
    assert!(f.grid.nx > h.nx && f.grid.ny > h.ny);
}

#[test]
fn occupancy_city_matches_its_height_map_at_any_direction() {
    // A 3D-occupancy city that is just a voxelized height map must give the same features.
    let h = random_city(5, 30, 26);
    let p = small_params();
    let vox = voxel::voxelize(&h, p.dz_m, p.top_m).unwrap();
    for dir in [270.0, 180.0, 250.0] {
        let w = Wind {
            speed: 4.0,
            dir_deg: dir,
        };
        let (a, _) = features::for_city(&City::Heights(h.clone()), &w, &p).unwrap();
        let (b, _) = features::for_city(&City::Voxels(vox.clone()), &w, &p).unwrap();
        assert_eq!(a.grid, b.grid, "dir {dir}");
        assert!(
            a.data
                .iter()
                .zip(&b.data)
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "dir {dir}"
        );
    }
}
