//! City input against files written by numpy itself (tests/fixtures/make_npy_fixtures.py):
//! every supported layout reads the same values, and every bad input is a clear error that
//! names the file and exits non-zero.

use geowind::city::{self, City};
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/npy")
        .join(name)
}

fn heights(name: &str) -> city::HeightMap {
    match city::load(&fixture(name), None, 1.5).unwrap().0 {
        City::Heights(h) => h,
        City::Voxels(_) => panic!("{name} read as voxels"),
    }
}

#[test]
fn c_and_fortran_order_f32_f64_read_identically() {
    for name in [
        "heights_c_f32.npy",
        "heights_c_f64.npy",
        "heights_fortran_f32.npy",
        "heights_fortran_f64.npy",
        "heights_bigendian.npy",
    ] {
        let h = heights(name);
        assert_eq!((h.ny, h.nx), (3, 4), "{name}");
        for j in 0..3 {
            for i in 0..4 {
                assert_eq!(h.at(j, i), (10 * j + i) as f32, "{name} at ({j},{i})");
            }
        }
    }
}

#[test]
fn occupancy_bool_and_fortran_u8() {
    for name in ["occupancy_bool.npy", "occupancy_u8_fortran.npy"] {
        let (c, _) = city::load(&fixture(name), Some(4.0), 1.5).unwrap();
        let City::Voxels(v) = c else {
            panic!("{name} not voxels")
        };
        assert_eq!((v.grid.nz, v.grid.ny, v.grid.nx), (2, 3, 4));
        let solid: Vec<usize> = (0..v.solid.len()).filter(|&n| v.solid[n] != 0).collect();
        assert_eq!(
            solid,
            vec![v.grid.idx(0, 0, 1), v.grid.idx(1, 2, 3)],
            "{name}"
        );
    }
}

#[test]
fn sidecar_spacing_and_cell_override() {
    let h = heights("sidecar_good.npy");
    assert_eq!((h.dx, h.dy, h.origin), (2.0, 2.0, [100.0, 200.0]));
    let (c, notes) = city::load(&fixture("sidecar_good.npy"), Some(3.0), 1.5).unwrap();
    let City::Heights(h) = c else { panic!() };
    assert_eq!((h.dx, h.dy), (3.0, 3.0));
    assert!(notes.is_empty());
    // No sidecar: 4 m, and the user is told.
    let (c, notes) = city::load(&fixture("heights_c_f32.npy"), None, 1.5).unwrap();
    let City::Heights(h) = c else { panic!() };
    assert_eq!(h.dx, 4.0);
    assert!(notes[0].contains("assuming 4 m"), "{notes:?}");
}

/// Run `geowind city info FILE`, expect failure, and return stderr.
fn info_fails(name: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["city", "info"])
        .arg(fixture(name))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "{name} was accepted: {err}");
    assert_eq!(out.status.code(), Some(1), "{name}: {err}");
    assert!(!err.contains("panicked"), "{name} panicked: {err}");
    assert!(
        err.contains(name.trim_end_matches(".npy")),
        "{name}: message names no file: {err}"
    );
    assert!(err.contains("fix:"), "{name}: no fix given: {err}");
    err
}

#[test]
fn bad_inputs_are_clear_errors() {
    let cases = [
        ("bad_not_npy.npy", "not a readable .npy file"),
        ("bad_object.npy", "has dtype |O"),
        ("bad_int32.npy", "has dtype <i4"),
        ("bad_1d.npy", "has 1 dimensions"),
        ("bad_4d.npy", "has 4 dimensions"),
        ("bad_empty.npy", "is empty"),
        (
            "bad_nan.npy",
            "1 NaN/inf height value(s), first NaN at row 1, column 2",
        ),
        ("bad_inf.npy", "first inf at row 2, column 0"),
        (
            "bad_negative.npy",
            "1 negative height value(s), first -2.5 at row 0, column 3",
        ),
        ("bad_huge.npy", "GiB but only"),
        ("sidecar_missing.npy", "has no \"dx\""),
        ("sidecar_zero.npy", "spacing \"dx\" is 0"),
        ("sidecar_broken.npy", "is not a valid sidecar"),
        (
            "sidecar_tiny.npy",
            "spacing \"dx\" is 1e-300; it must be a cell size in metres between 0.001 and 10000",
        ),
        ("sidecar_vast.npy", "spacing \"dx\" is 1e300"),
        (
            "bad_tall.npy",
            "1 above 1000 m height value(s), first 1520 at row 2, column 1",
        ),
    ];
    for (name, want) in cases {
        let err = info_fails(name);
        assert!(err.contains(want), "{name}: expected '{want}' in: {err}");
    }
}

#[test]
fn missing_file_and_bad_flags() {
    let out = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["city", "info", "/nonexistent/city.npy"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("/nonexistent/city.npy") && err.contains("No such file"),
        "{err}"
    );

    let out = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["city", "info", "--cell", "-4"])
        .arg(fixture("heights_c_f32.npy"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--cell") && err.contains("-4 is not a cell size between 0.001 and 10000 m"),
        "{err}"
    );
}
