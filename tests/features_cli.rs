//! `geowind features` end to end on the CI city: output shape, sidecar, and clear errors.

use std::path::Path;
use std::process::Command;

fn geowind(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .unwrap()
}

fn ci_city() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/cities/ci.npy")
        .display()
        .to_string()
}

#[test]
fn writes_features_and_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f.npy");
    let res = geowind(&[
        "features",
        "--city",
        &ci_city(),
        "--wind",
        "4,240",
        "--out",
        out.to_str().unwrap(),
        "--timings",
    ]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "{err}");
    for stage in [
        "voxelize",
        "SDF",
        "horizontal MDDF",
        "vertical MDDF",
        "peak memory",
    ] {
        assert!(err.contains(stage), "timings lack {stage}: {err}");
    }
    let h = geowind::io::npy::read_header(&out).unwrap();
    // A 30° turn enlarges the 60 × 60 city's bounding box; 100 layers of 1.5 m reach 150 m.
    assert_eq!(h.shape.len(), 4);
    assert_eq!((h.shape[0], h.shape[3]), (100, 17));
    assert!(h.shape[1] > 60 && h.shape[2] > 60, "{:?}", h.shape);
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("f.json")).unwrap()).unwrap();
    assert_eq!(sc["features_version"], "gw-features-v1");
    assert_eq!(sc["channels"].as_array().unwrap().len(), 17);
    assert_eq!(sc["wind"]["dir_deg"], 240.0);
    let theta = sc["frame"]["theta_rad"].as_f64().unwrap();
    assert!((theta.to_degrees() - (-30.0)).abs() < 1e-9, "{theta}");
}

#[test]
fn bad_arguments_are_clear_errors() {
    let city = ci_city();
    // Layers of 0.1 mm up to 150 m make the CI city's grid far too large for this machine.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("thin.toml");
    let default = include_str!("../configs/features.toml");
    std::fs::write(&cfg, default.replace("dz_m = 1.5", "dz_m = 0.0001")).unwrap();
    let cfg = cfg.to_str().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        default.replace("horizontal_rays = 32", "horizontal_rays = 4"),
    )
    .unwrap();
    let bad = bad.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["features", "--city", &city, "--wind", "4"], "--wind"),
        (
            &["features", "--city", &city, "--wind", "-3,270"],
            "speed -3 m/s is negative",
        ),
        (
            &["features", "--city", "/no/such/city.npy", "--wind", "4,270"],
            "/no/such/city.npy",
        ),
        (
            &[
                "features", "--city", &city, "--wind", "4,270", "--config", cfg,
            ],
            "GiB but only",
        ),
        (
            &[
                "features", "--city", &city, "--wind", "4,270", "--config", bad,
            ],
            "cannot resolve 3 angular modes",
        ),
    ];
    for (args, want) in cases {
        let res = geowind(args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(!res.status.success(), "{args:?} succeeded");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(err.contains(want), "{args:?}: expected '{want}' in {err}");
    }
}
