//! `geowind cfd-validate measured` end to end on synthetic AIJ- and Martinuzzi-style data
//! folders (the real data are not in CI): a tiny run writes results.json with hit rates and
//! the PNG figures, `--reuse` scores the same field again identically, and bad arguments are
//! clear errors. The EPA case runs end to end in its module's unit tests.

use std::path::Path;
use std::process::Command;

fn data(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let mut inflow = String::from(",z/b,U(m/s),σu(m/s),σv(m/s),σw(m/s),k(m2/s2)\n");
    for z in [0.0625, 0.25, 0.5, 1.0, 2.0, 4.0, 7.5] {
        let u = 4.5 * (z / 2.0f64).powf(0.15);
        inflow += &format!(",{z},{u},{},0.5,0.4,0.5\n", 0.15 * u);
    }
    std::fs::write(dir.join("CaseA_sheet1_Inflow.csv"), inflow).unwrap();
    let table = |rows: &[[f64; 4]]| {
        let mut s = String::from(
            "#x/b    y/b     z/b     U       V       W       SigmaU  SigmaV  SigmaW  k\n",
        );
        for r in rows {
            s += &format!(
                "{} \t{} \t{} \t{} \t0.0 \t0.0 \t0.5 \t0.5 \t0.5 \t0.5\n",
                r[0], r[1], r[2], r[3]
            );
        }
        s
    };
    let vert = table(&[
        [-0.75, 0.0, 0.125, 0.2],
        [0.75, 0.0, 0.125, -0.6],
        [1.25, 0.0, 0.125, -0.7],
        [2.0, 0.0, 0.125, 0.2],
        [0.0, 0.0, 3.5, 5.4],
    ]);
    std::fs::write(dir.join("resultsVerSec.txt"), vert).unwrap();
    let hor = table(&[[-0.75, -1.5, 0.125, 3.1], [2.0, -2.0, 0.125, 3.3]]);
    std::fs::write(dir.join("resultsHolSec0125.txt"), &hor).unwrap();
    std::fs::write(dir.join("resultsHolSec1250.txt"), &hor).unwrap();
}

fn measured(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["--threads", "2", "cfd-validate", "measured", "--quiet"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_tiny_aij_run_writes_results_and_figures() {
    let tmp = std::env::temp_dir().join(format!("geowind_measured_{}", std::process::id()));
    let (d, out) = (tmp.join("data"), tmp.join("out"));
    data(&d);
    let (ds, os) = (d.to_str().unwrap(), out.to_str().unwrap());
    let fast = [
        "--case",
        "aij-a",
        "--data",
        ds,
        "--out",
        os,
        "--cells-per-b",
        "2",
        "--extent",
        "2,3,2,3",
        "--spinup",
        "0.2",
        "--average",
        "0.5",
    ];
    let o = measured(&fast);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let q = r["hit_rate"]["by_component"]["U"]["all"]["q"]
        .as_f64()
        .unwrap();
    assert!((0.0..=1.0).contains(&q));
    assert_eq!(r["hit_rate"]["by_component"]["U"]["all"]["points"], 9);
    assert_eq!(r["points"].as_array().unwrap().len(), 9);
    assert_eq!(r["grid"]["dims_xyz"], serde_json::json!([10, 8, 6]));
    for f in [
        "aij_a_vertical.png",
        "aij_a_horizontal_z0125.png",
        "aij_a_horizontal_z125.png",
        "aij_a_centreline.png",
        "aij_a_scatter.png",
        "aij_a_cfd.npy",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(!out.join("aij_a_cfd.ckpt").exists());
    // Scoring the same field again gives the same numbers.
    let mut again = fast.to_vec();
    again.push("--reuse");
    assert!(measured(&again).status.success());
    let r2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["points"], r2["points"]);
    assert_eq!(r["hit_rate"], r2["hit_rate"]);
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn bad_arguments_are_clear_errors() {
    let tmp = std::env::temp_dir().join(format!("geowind_measured_bad_{}", std::process::id()));
    let d = tmp.join("data");
    data(&d);
    let ds = d.to_str().unwrap();
    let os = tmp.join("out");
    let os = os.to_str().unwrap();
    for (args, needle) in [
        (vec!["--case", "nope", "--data", ds, "--out", os], "--case"),
        (
            vec!["--case", "epa", "--data", ds, "--out", os],
            "has no 7x11array.shp",
        ),
        (
            vec!["--case", "martinuzzi", "--data", ds, "--out", os],
            "has no mu__0101.dat",
        ),
        (
            vec![
                "--case",
                "aij-a",
                "--data",
                ds,
                "--out",
                os,
                "--perturbation",
                "lots",
            ],
            "--perturbation",
        ),
        (
            vec![
                "--case", "aij-a", "--data", ds, "--out", os, "--extent", "1,2,3",
            ],
            "--extent",
        ),
        (
            vec![
                "--case",
                "aij-a",
                "--data",
                ds,
                "--out",
                os,
                "--three-component",
            ],
            "--three-component",
        ),
        (
            vec![
                "--case",
                "aij-a",
                "--data",
                ds,
                "--out",
                os,
                "--smagorinsky",
                "0.9",
            ],
            "--smagorinsky",
        ),
        (
            vec!["--case", "aij-a", "--data", "/nonexistent/aij", "--out", os],
            "--data: /nonexistent/aij has no CaseA_sheet1_Inflow.csv",
        ),
    ] {
        let o = measured(&args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A Martinuzzi-style folder: the approach flow (mean and u'²) and three wake profiles.
fn cube_data(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let ys = [0.5, 2.0, 6.0, 12.0, 25.0, 38.0, 44.0, 48.0, 49.5];
    let write = |name: &str, what: &str, x: &str, z: &str, f: &dyn Fn(f64) -> f64| {
        let mut s = format!("# Profile of {what} at x/H={x} z/H={z}\n#   y (mm)  value\n");
        for y in ys {
            s += &format!("  {y:.3E}  {:.4E}\n", f(y));
        }
        std::fs::write(dir.join(name), s).unwrap();
    };
    let channel = |y: f64| 20.0 * (1.0 - ((y - 25.0) / 25.0).powi(2)).max(0.05).powf(0.15);
    write("mu__0101.dat", "u_m_vel.", "-3.0", " .0", &channel);
    write("fuu_0101.dat", "u2_comp.", "-3.0", " .0", &|y| {
        (0.1 * channel(y)).powi(2)
    });
    write("mu__0601.dat", "u_m_vel.", " 1.5", " .0", &|y| {
        channel(y) - 8.0
    });
    write("mv__0601.dat", "v_m_vel.", " 1.5", " .0", &|_| 0.5);
    write("mw__0201.dat", "w_m_vel.", "-1.0", " .0", &|_| 0.0);
}

#[test]
fn a_tiny_cube_run_writes_results_and_figures() {
    let tmp = std::env::temp_dir().join(format!("geowind_cube_{}", std::process::id()));
    let (d, out) = (tmp.join("data"), tmp.join("out"));
    cube_data(&d);
    let (ds, os) = (d.to_str().unwrap(), out.to_str().unwrap());
    let o = measured(&[
        "--case",
        "martinuzzi",
        "--data",
        ds,
        "--out",
        os,
        "--cells-per-b",
        "2",
        "--dz-cells-per-b",
        "4",
        "--extent",
        "3,4,1.5,2",
        "--spinup",
        "0.2",
        "--average",
        "0.3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    // 4 profiles of 9 points listed; the approach profile mu__0101 is scored apart.
    assert_eq!(r["points"].as_array().unwrap().len(), 36);
    let h = &r["hit_rate"]["by_component"];
    assert_eq!(h["U"]["all"]["points"], 9);
    assert_eq!(h["U"]["inflow_station"]["points"], 9);
    assert_eq!(h["V (vertical)"]["all"]["points"], 9);
    assert_eq!(h["W (spanwise)"]["all"]["points"], 9);
    assert_eq!(r["grid"]["dims_xyz"], serde_json::json!([14, 6, 8]));
    assert_eq!(r["reattachment_length_H"]["measured"], 1.612);
    for f in [
        "martinuzzi_U.png",
        "martinuzzi_V.png",
        "martinuzzi_floor.png",
        "martinuzzi_scatter.png",
        "martinuzzi_cfd.npy",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
