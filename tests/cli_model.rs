//! `geowind model info | run` end to end on the committed parity fixture.

use std::path::{Path, PathBuf};
use std::process::Command;

fn geowind(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn small() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fno/small")
}

#[test]
fn info_reports_architecture() {
    let (ok, out, err) = geowind(&["model", "info", small().to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(out.contains("gw-features-v1 (17 channels)"), "{out}");
    assert!(
        out.contains("parameters") && out.contains("size on disk"),
        "{out}"
    );
    let (ok, out, _) = geowind(&["model", "info", "--json", small().to_str().unwrap()]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["config"]["width"], 8);
}

#[test]
fn run_single_patch_and_batch() {
    let dir = tempfile::tempdir().unwrap();
    let model = small();
    let input = model.join("input.npy");
    let out1 = dir.path().join("one.npy");
    let (ok, _, err) = geowind(&[
        "model",
        "run",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--out",
        out1.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let got = geowind::io::npy::read_float(&out1, &[4], "out").unwrap();
    let want = geowind::io::npy::read_float(&model.join("output.npy"), &[4], "ref").unwrap();
    assert_eq!(got.shape, want.shape);
    let max = got
        .data
        .iter()
        .zip(&want.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-5, "max abs diff {max}");

    // The same patch twice as a batch gives the same answer twice.
    let x = geowind::io::npy::read_float(&input, &[4], "in").unwrap();
    let mut shape = vec![2];
    shape.extend(&x.shape);
    let twice: Vec<f32> = x.data.iter().chain(&x.data).map(|&v| v as f32).collect();
    let batch_in = dir.path().join("batch.npy");
    geowind::io::npy::write(&batch_in, &shape, &twice).unwrap();
    let out2 = dir.path().join("two.npy");
    let (ok, _, err) = geowind(&[
        "model",
        "run",
        "--model",
        model.to_str().unwrap(),
        "--input",
        batch_in.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let b = geowind::io::npy::read_float(&out2, &[5], "out").unwrap();
    assert_eq!(b.shape[0], 2);
    assert_eq!(&b.data[..got.data.len()], &got.data[..]);
    assert_eq!(&b.data[got.data.len()..], &got.data[..]);
}

#[test]
fn bad_inputs_fail_with_the_file_and_a_fix() {
    let dir = tempfile::tempdir().unwrap();
    let wrong = dir.path().join("wrong.npy");
    geowind::io::npy::write(&wrong, &[3, 3, 3, 5], &[0f32; 135]).unwrap();
    let out = dir.path().join("o.npy");
    let (ok, _, err) = geowind(&[
        "model",
        "run",
        "--model",
        small().to_str().unwrap(),
        "--input",
        wrong.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        err.contains("wrong.npy") && err.contains("5 channels") && err.contains("fix:"),
        "{err}"
    );

    let (ok, _, err) = geowind(&["model", "info", dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("config.json") && err.contains("fix:"), "{err}");
}
