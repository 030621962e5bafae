//! `geowind accuracy` on a small city with a short CFD and the random-weight fixture model.

use std::path::Path;
use std::process::Command;

fn geowind() -> Command {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
}

#[test]
fn scores_ours_profile_and_zero_on_the_same_cells() {
    let tmp = tempfile::tempdir().unwrap();
    let city = tmp.path().join("c.npy");
    let cfd = tmp.path().join("c_cfd.npy");
    let run = |c: &mut Command| {
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    run(geowind()
        .args([
            "city", "synth", "--style", "suburban", "--size", "160", "--seed", "3", "--out",
        ])
        .arg(&city));
    run(geowind()
        .args([
            "cfd",
            "--wind",
            "4,270",
            "--spinup",
            "10",
            "--average",
            "10",
        ])
        .args([
            "--max-average",
            "10",
            "--mean-tol",
            "1",
            "--quiet",
            "--city",
        ])
        .arg(&city)
        .arg("--out")
        .arg(&cfd));
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fno/patch16");
    let json = tmp.path().join("acc.json");
    let o = run(geowind()
        .args(["accuracy", "--wind", "4,270", "--city"])
        .arg(&city)
        .arg("--cfd")
        .arg(&cfd)
        .arg("--model")
        .arg(&model)
        .arg("--json")
        .arg(&json));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("| zero | 1.0000 | 1.0000 |"), "{out}");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let m = doc["methods"].as_array().unwrap();
    assert_eq!(m.len(), 3);
    let cells: Vec<u64> = m
        .iter()
        .map(|e| e["error"]["cells"].as_u64().unwrap())
        .collect();
    assert!(
        cells[0] > 1000 && cells.iter().all(|&c| c == cells[0]),
        "{cells:?}"
    );
    // The power-law profile is a fair first guess above a suburb: far better than zero.
    let prof = m[1]["error"]["rel_l2_velocity"].as_f64().unwrap();
    assert!(prof < 0.5, "profile rel-L2 {prof}");

    // The by-height table: 15 m slices of 30–120 m, each method's slices hold every scored cell
    // and the CFD's mean speed is the same for both methods.
    assert!(out.contains("| 30–45 |"), "{out}");
    assert_eq!(doc["slice_m"].as_f64(), Some(15.0));
    let by_height = doc["by_height"].as_array().unwrap();
    assert_eq!(by_height.len(), 2);
    for method in by_height {
        let slices = method["slices"].as_array().unwrap();
        assert_eq!(slices.len(), 6, "{method}");
        let n: u64 = slices
            .iter()
            .map(|s| s["error"]["cells"].as_u64().unwrap())
            .sum();
        assert_eq!(n, cells[0]);
        assert_eq!(slices[0]["lo_m"].as_f64(), Some(30.0));
        assert_eq!(slices[5]["hi_m"].as_f64(), Some(120.0));
    }
    let reference_speed = |m: usize, s: usize| {
        by_height[m]["slices"][s]["error"]["mean_reference_speed"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(reference_speed(0, 2), reference_speed(1, 2));

    // The by-fetch table: 200 m strips across the westerly, by distance downwind of the
    // city's west edge; a 160 m city is one strip, holding every scored cell.
    assert!(out.contains("by fetch"), "{out}");
    assert_eq!(doc["strip_m"].as_f64(), Some(200.0));
    for method in doc["by_fetch"].as_array().unwrap() {
        let strips = method["strips"].as_array().unwrap();
        assert_eq!(strips.len(), 1, "{method}");
        assert_eq!(strips[0]["error"]["cells"].as_u64(), Some(cells[0]));
        assert_eq!(strips[0]["lo_m"].as_f64(), Some(0.0));
    }

    // A corridor scores fewer cells.
    let o = run(geowind()
        .args([
            "accuracy",
            "--wind",
            "4,270",
            "--start",
            "20,80,75",
            "--goal",
            "140,80,75",
        ])
        .arg("--city")
        .arg(&city)
        .arg("--cfd")
        .arg(&cfd)
        .arg("--model")
        .arg(&model));
    let out = String::from_utf8_lossy(&o.stdout);
    let n: u64 = out
        .split(" cells")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap();
    assert!(n < cells[0], "{n} vs {}", cells[0]);

    // Bad input.
    for (flag, value) in [("--band", "120,30"), ("--slice", "0"), ("--strip", "nan")] {
        let o = geowind()
            .args(["accuracy", "--wind", "4,270", flag, value, "--city"])
            .arg(&city)
            .arg("--cfd")
            .arg(&cfd)
            .arg("--model")
            .arg(&model)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{flag} {value}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(flag));
    }
    let o = geowind()
        .args(["accuracy", "--wind", "4,270", "--cfd"])
        .arg(&city)
        .arg("--city")
        .arg(&city)
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "a height map is not a wind field");
}
