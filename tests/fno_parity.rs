//! Rust forward pass vs the PyTorch reference (train/fno.py), on fixtures written by
//! train/make_fixtures.py. References were computed in float64 from the stored weights.

use geowind::fno::Fno;
use geowind::io::npy;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/fno")
        .join(name)
}

/// Same generator as `splitmix_input` in train/make_fixtures.py.
fn splitmix_input(n: usize, seed: u64) -> Vec<f32> {
    (1..=n as u64)
        .map(|i| {
            let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(seed);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let u = (z >> 40) as f64 / (1u64 << 24) as f64;
            (2.0 * u - 1.0) as f32
        })
        .collect()
}

/// Relative L2 error of `got` against `want`, measured on the deviation from the output-norm
/// means so a constant offset cannot make the match look better than it is.
fn rel_l2(got: &[f32], want: &[f64], mean: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len());
    let c = mean.len();
    let (mut err, mut norm) = (0f64, 0f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        err += (g as f64 - w).powi(2);
        norm += (w - mean[i % c] as f64).powi(2);
    }
    assert!(norm > 0.0);
    (err / norm).sqrt()
}

fn check(name: &str) -> f64 {
    let dir = fixture(name);
    let fno = Fno::load(&dir, true).expect("fixture model loads");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("fixture.json")).unwrap()).unwrap();
    let shape = fno.config.patch;
    let n: usize = shape.iter().product();
    let c = fno.config.in_channels;
    let input: Vec<f32> = if meta["input"] == "npy" {
        let a = npy::read_float(&dir.join("input.npy"), &[4], "fixture input").unwrap();
        assert_eq!(a.shape, vec![shape[0], shape[1], shape[2], c]);
        a.data.iter().map(|&v| v as f32).collect()
    } else {
        splitmix_input(n * c, meta["seed"].as_u64().unwrap())
    };
    let out = fno.forward_batch(&input, shape, 1).unwrap();
    let mean = fno.config.output_norm.as_ref().unwrap().mean.clone();
    let rel = if let Some(slices) = meta["z_slices"].as_array() {
        let want =
            npy::read_float(&dir.join("output_z_slices.npy"), &[4], "fixture output").unwrap();
        let plane = shape[1] * shape[2] * 3;
        let got: Vec<f32> = slices
            .iter()
            .flat_map(|z| {
                let z = z.as_u64().unwrap() as usize;
                out[z * plane..(z + 1) * plane].iter().copied()
            })
            .collect();
        rel_l2(&got, &want.data, &mean)
    } else {
        let want = npy::read_float(&dir.join("output.npy"), &[4], "fixture output").unwrap();
        assert_eq!(want.shape, vec![shape[0], shape[1], shape[2], 3]);
        rel_l2(&out, &want.data, &mean)
    };
    println!("{name}: rel L2 = {rel:.3e}");
    rel
}

#[test]
fn small_odd_patch_matches_pytorch() {
    assert!(check("small") <= 1e-5);
}

#[test]
fn clipped_modes_match_pytorch() {
    assert!(check("clip") <= 1e-5);
}

#[test]
fn paper_patch_f16_spectral_matches_pytorch() {
    assert!(check("patch45") <= 1e-5);
}

#[test]
fn wide_model_with_fused_lifting_matches_pytorch() {
    assert!(check("wide") <= 1e-5);
}
