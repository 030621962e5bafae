//! `geowind cfd` end to end: a tiny successful run, and every bad input a clear error with a
//! non-zero exit and nothing written under the output name.

use geowind::city::HeightMap;
use std::path::Path;
use std::process::Command;

fn tiny_city(dir: &Path) -> std::path::PathBuf {
    let mut h = HeightMap::new(10, 8, 8.0, 8.0);
    for j in 3..5 {
        for i in 3..5 {
            h.heights[j * 10 + i] = 12.0;
        }
    }
    let p = dir.join("city.npy");
    h.save(&p, serde_json::Map::new()).unwrap();
    p
}

fn cfd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["--threads", "2", "cfd", "--quiet"])
        .args(args)
        .output()
        .unwrap()
}

const FAST: [&str; 10] = [
    "--top",
    "60",
    "--dz",
    "3",
    "--spinup",
    "8",
    "--average",
    "8",
    "--mean-tol",
    "0.5",
];

#[test]
fn tiny_run_writes_field_sidecar_and_log() {
    let dir = tempfile::tempdir().unwrap();
    let city = tiny_city(dir.path());
    let out = dir.path().join("f.npy");
    let o = cfd(&[
        &[
            "--city",
            city.to_str().unwrap(),
            "--wind",
            "3,250",
            "--out",
            out.to_str().unwrap(),
        ][..],
        &FAST[..],
    ]
    .concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let a = geowind::io::npy::read_float(&out, &[4], "field").unwrap();
    assert_eq!(a.shape, vec![20, 8, 10, 3]);
    // Solid cells are zero; high up the air moves downwind (from 250°: toward +x and +y).
    let at = |k: usize, j: usize, i: usize| 3 * ((k * 8 + j) * 10 + i);
    assert_eq!(&a.data[at(0, 3, 3)..at(0, 3, 3) + 3], &[0.0, 0.0, 0.0]);
    let top = at(19, 4, 5);
    assert!(
        a.data[top] > 2.0 && a.data[top + 1] > 0.5,
        "{:?}",
        &a.data[top..top + 3]
    );
    let side = std::fs::read_to_string(dir.path().join("f.json")).unwrap();
    let sc: serde_json::Value = serde_json::from_str(&side).unwrap();
    assert_eq!(sc["source"], "cfd");
    assert!(
        sc["cfd"]["convergence"]["poisson_iterations_mean"]
            .as_f64()
            .unwrap()
            >= 0.0
    );
    // The default pressure tolerance, and the last projection met it.
    let tol = sc["cfd"]["pressure"]["tolerance_max_div_dx_over_U"]
        .as_f64()
        .unwrap();
    assert_eq!(
        tol,
        geowind::cfd::defaults::defaults().solver.divergence_tol
    );
    let final_div = sc["cfd"]["convergence"]["max_div_dx_over_U_final"]
        .as_f64()
        .unwrap();
    assert!(final_div <= tol, "{final_div} > {tol}");
    assert!(dir.path().join("f.log.csv").exists());
    assert!(
        !dir.path().join("f.ckpt").exists(),
        "checkpoint left after success"
    );
    assert!(!dir.path().join("f.partial.npy").exists());
    // The default lid: nothing leaves through the top, and the sidecar says which top it was.
    assert_eq!(sc["cfd"]["top_boundary"]["kind"], "free-slip");
    assert_eq!(
        sc["cfd"]["convergence"]["top_outflow_over_inflow_final"],
        0.0
    );
    // The default precursor ran on the twin grid (20 × 18 × 20 cells with the 40 m margin,
    // halved and rounded up) for the default two flow-through times (the domain is 199.6 m
    // long along 250°, so 2 T = 133.1 s at 3 m/s, rounded up to whole coarse steps of about
    // 4 s), and its figures are in the sidecar.
    let pre = &sc["cfd"]["precursor"];
    assert_eq!(pre["dims_xyz"], serde_json::json!([10, 9, 10]));
    let t = pre["time_s"].as_f64().unwrap();
    assert!((133.0..138.0).contains(&t), "{t}");
    assert!(pre["restart_poisson_iterations"].as_u64().unwrap() > 0);
}

fn assert_fails(args: &[&str], needle: &str, out: &Path) {
    let o = cfd(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!out.exists(), "{} written despite the error", out.display());
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let city = tiny_city(dir.path());
    let c = city.to_str().unwrap();
    let out = dir.path().join("f.npy");
    let o = out.to_str().unwrap();
    for wind in ["0,270", "-2,270", "nan,270", "inf,270"] {
        assert_fails(&["--city", c, "--wind", wind, "--out", o], "--wind", &out);
    }
    // The 12 m building does not fit under a 10 m domain.
    assert_fails(
        &["--city", c, "--wind", "4,270", "--out", o, "--top", "10"],
        "--top",
        &out,
    );
    let nowhere = dir.path().join("missing-dir/f.npy");
    assert_fails(
        &[
            "--city",
            c,
            "--wind",
            "4,270",
            "--out",
            nowhere.to_str().unwrap(),
        ],
        "--out",
        &nowhere,
    );
    // A CFL number far beyond the validated 1.5 would "converge" in a few giant steps.
    for pre in ["-1", "nan", "inf"] {
        assert_fails(
            &[
                "--city",
                c,
                "--wind",
                "4,270",
                "--out",
                o,
                "--precursor",
                pre,
            ],
            "--precursor",
            &out,
        );
    }
    for cfl in ["6", "1e300"] {
        assert_fails(
            &["--city", c, "--wind", "4,270", "--out", o, "--cfl", cfl],
            "--cfl",
            &out,
        );
    }
    // A top boundary that does not exist, and a lid on (or below) the roofs.
    assert_fails(
        &[
            "--city",
            c,
            "--wind",
            "4,270",
            "--out",
            o,
            "--top-boundary",
            "lid",
        ],
        "free-slip or open",
        &out,
    );
    for f in ["1", "0.5", "nan"] {
        assert_fails(
            &[
                "--city",
                c,
                "--wind",
                "4,270",
                "--out",
                o,
                "--top-over-hmax",
                f,
            ],
            "--top-over-hmax",
            &out,
        );
    }
    // 0.1 mm layers: far beyond any machine's memory, refused before allocating.
    assert_fails(
        &["--city", c, "--wind", "4,270", "--out", o, "--dz", "0.0001"],
        "GiB",
        &out,
    );
}
