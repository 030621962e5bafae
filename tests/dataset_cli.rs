//! `geowind dataset build` end to end on two tiny cities with a short CFD schedule.

use std::path::Path;
use std::process::Command;

fn geowind() -> Command {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
}

fn config(dir: &Path, spinup: f64) -> std::path::PathBuf {
    let p = dir.join("train.toml");
    std::fs::write(
        &p,
        format!(
            "[dataset]\ncell_m = 4.0\ncfd_seed = 0\ncfl = 1.5\ndivergence_tol = 1e-4\nmargin_m = 8.0\nspinup_flow_throughs = {spinup}\n\
             average_flow_throughs = 0.5\nmax_average_flow_throughs = 0.5\nmean_tol = 1.0\n\
             interior_edge_fraction = 0.2\ncities = [\n\
             {{ split = \"train\", style = \"midrise-grid\", size_m = [96], seed = 7 }},\n\
             {{ split = \"val\", style = \"suburban\", size_m = [96, 80], seed = 8 }},\n]\n\
             [trainer]\nlr = 0.01\n"
        ),
    )
    .unwrap();
    p
}

fn read_f32(p: &Path) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(p).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    (npy.shape().to_vec(), npy.into_vec::<f32>().unwrap())
}

fn read_u8(p: &Path) -> Vec<u8> {
    let bytes = std::fs::read(p).unwrap();
    npyz::NpyFile::new(&bytes[..])
        .unwrap()
        .into_vec::<u8>()
        .unwrap()
}

#[test]
fn builds_resumes_and_refuses_mixed_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(tmp.path(), 0.25);
    let out = tmp.path().join("ds");
    let run = |extra: &[&str]| {
        let mut c = geowind();
        c.args(["--threads", "2", "dataset", "build", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .args(extra);
        c.output().unwrap()
    };
    // First only one city: the manifest lists what is done.
    let o = run(&["--limit", "1", "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["cities"].as_array().unwrap().len(), 1);
    assert_eq!(m["format"], "geowind-dataset/1");
    assert_eq!(m["channels"].as_array().unwrap().len(), 17);

    // `dataset status` reads the state without building: the first city done, the second
    // not started, then (with a CFD log of the documented format in its folder) running.
    let status = || {
        let o = geowind()
            .args(["dataset", "status", "--jobs", "2", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let st = status();
    let line = |st: &str, name: &str| {
        st.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no line for {name}: {st}"))
            .to_string()
    };
    assert!(
        line(&st, "train_00_midrise-grid_s7").contains("done in"),
        "{st}"
    );
    assert!(
        line(&st, "val_01_suburban_s8").contains("not started"),
        "{st}"
    );
    assert!(st.contains("1 of 2 cities done"), "{st}");
    let second = out.join("cities/val_01_suburban_s8");
    std::fs::create_dir_all(&second).unwrap();
    std::fs::write(
        second.join("cfd.log.csv"),
        "step,time_s,phase,poisson_iterations\n1,0.5,spinup,4\n2,1.0,spinup,3\n",
    )
    .unwrap();
    let st = status();
    assert!(
        line(&st, "val_01_suburban_s8").contains("CFD step 2, spinup: 1 of at least"),
        "{st}"
    );
    assert!(!out.join("cities/val_01_suburban_s8/cfd.npy").exists());
    std::fs::remove_dir_all(&second).unwrap();

    // Then the rest; the first city is not rebuilt.
    let first = out.join("cities/train_00_midrise-grid_s7");
    let stamp = std::fs::metadata(first.join("target.npy"))
        .unwrap()
        .modified()
        .unwrap();
    let profile_out = tmp.path().join("model/profile.json");
    let o = run(&["--quiet", "--profile-out", profile_out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("[2/2] val_01_suburban_s8"), "{err}");
    assert!(
        !err.contains("[1/2]"),
        "the finished city was rebuilt: {err}"
    );
    assert_eq!(
        std::fs::metadata(first.join("target.npy"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let cities = m["cities"].as_array().unwrap();
    assert_eq!(cities.len(), 2);
    assert_eq!(cities[1]["split"], "val");
    assert_eq!(cities[1]["shape"], serde_json::json!([100, 20, 24]));

    // Arrays: target = CFD / 4, fluid = air with velocity, features on the same grid.
    for c in cities {
        let d = out.join(c["name"].as_str().unwrap());
        let d = out.join("cities").join(d.file_name().unwrap());
        let (fs, feat) = read_f32(&d.join("features.npy"));
        let (ts, target) = read_f32(&d.join("target.npy"));
        let (cs, cfd) = read_f32(&d.join("cfd.npy"));
        let fluid = read_u8(&d.join("fluid.npy"));
        assert_eq!(fs[..3], ts[..3]);
        assert_eq!(ts, cs);
        assert_eq!(fs[3], 17);
        for (t, v) in target.iter().zip(&cfd) {
            assert_eq!(*t, v / 4.0);
        }
        let mut n_fluid = 0;
        for (cell, &f) in fluid.iter().enumerate() {
            let occ = feat[cell * 17];
            let moving = target[3 * cell..3 * cell + 3].iter().any(|&v| v != 0.0);
            assert_eq!(f == 1, occ == 0.0 && moving, "cell {cell}");
            n_fluid += f as usize;
        }
        assert_eq!(c["fluid_cells"], n_fluid);
        // The flow goes with the wind (+x) above the canopy.
        let (ny, nx) = (ts[1] as usize, ts[2] as usize);
        let top = 3 * (99 * ny * nx + (ny / 2) * nx + nx / 2);
        assert!(target[top] > 0.8, "u/U_ref at 149 m = {}", target[top]);
    }

    // The profile baseline: from the train city only, increasing with height aloft.
    let p: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("profile.json")).unwrap()).unwrap();
    assert_eq!(p["format"], "geowind-profile/1");
    assert_eq!(
        p["source"]["cities"],
        serde_json::json!(["train_00_midrise-grid_s7"])
    );
    let u: Vec<f64> = serde_json::from_value(p["u_over_uref"].clone()).unwrap();
    assert_eq!(u.len(), 100);
    assert!(u.iter().all(|v| v.is_finite()));
    assert!(u[90] > u[40] && u[40] > 0.0, "{} {}", u[90], u[40]);
    assert_eq!(
        std::fs::read(&profile_out).unwrap(),
        std::fs::read(out.join("profile.json")).unwrap()
    );

    // Two cities at a time (one thread each) write the same files as one at a time.
    let out2 = tmp.path().join("ds_jobs2");
    let o = geowind()
        .args([
            "--threads",
            "2",
            "dataset",
            "build",
            "--jobs",
            "2",
            "--quiet",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out2.join("manifest.json")).unwrap()).unwrap();
    let names = |m: &serde_json::Value| -> Vec<String> {
        m["cities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["name"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(names(&m2), names(&m));
    for name in names(&m) {
        for f in [
            "city.npy",
            "cfd.npy",
            "features.npy",
            "target.npy",
            "fluid.npy",
        ] {
            let a = std::fs::read(out.join("cities").join(&name).join(f)).unwrap();
            let b = std::fs::read(out2.join("cities").join(&name).join(f)).unwrap();
            assert!(a == b, "{name}/{f} differs between --jobs 1 and --jobs 2");
        }
    }
    let p2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out2.join("profile.json")).unwrap()).unwrap();
    assert_eq!(p2["u_over_uref"], p["u_over_uref"]);

    // Other settings on the same folder are refused, naming the city record.
    let cfg2 = config(tmp.path(), 0.5);
    let o = geowind()
        .args(["dataset", "build", "--quiet", "--config"])
        .arg(&cfg2)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("done.json") && err.contains("other dataset settings"),
        "{err}"
    );
    assert!(err.contains("fix:"), "{err}");
}

#[test]
fn zero_jobs_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let o = geowind()
        .args(["dataset", "build", "--jobs", "0", "--out"])
        .arg(tmp.path().join("ds"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--jobs") && err.contains("fix:"), "{err}");
}

#[test]
fn status_of_a_missing_folder_and_a_broken_log_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(tmp.path(), 0.25);
    let status = |out: &Path| {
        geowind()
            .args(["dataset", "status", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let o = status(&tmp.path().join("no-such-build"));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--out") && err.contains("fix:"), "{err}");

    let out = tmp.path().join("ds");
    let city = out.join("cities/train_00_midrise-grid_s7");
    std::fs::create_dir_all(&city).unwrap();
    std::fs::write(city.join("cfd.log.csv"), "step,time_s,phase\nnot,a,step\n").unwrap();
    let o = status(&out);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cfd.log.csv") && err.contains("fix:"), "{err}");
}

#[test]
fn bad_configs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("bad.toml");
    std::fs::write(&p, "[dataset]\ncell_m = 4.0\n").unwrap();
    let o = geowind()
        .args(["dataset", "build", "--config"])
        .arg(&p)
        .arg("--out")
        .arg(tmp.path().join("ds"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("missing field"),
        "{err}"
    );
    let o = geowind()
        .args(["dataset", "build", "--config", "no/such.toml", "--out"])
        .arg(tmp.path().join("ds"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such.toml"));
}
