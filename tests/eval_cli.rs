//! `geowind eval` end to end on a small synthetic city with a short CFD.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn geowind() -> Command {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
}

fn ok(c: &mut Command) -> std::process::Output {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

/// A 200 m city and a short CFD of it.
fn city_and_cfd(dir: &Path) -> (PathBuf, PathBuf) {
    let city = dir.join("c.npy");
    let cfd = dir.join("c_cfd.npy");
    ok(geowind()
        .args([
            "city", "synth", "--style", "suburban", "--size", "200", "--seed", "5", "--out",
        ])
        .arg(&city));
    ok(geowind()
        .args([
            "cfd",
            "--wind",
            "4,270",
            "--spinup",
            "20",
            "--average",
            "20",
            "--max-average",
            "20",
            "--mean-tol",
            "1",
            "--quiet",
            "--city",
        ])
        .arg(&city)
        .arg("--out")
        .arg(&cfd));
    (city, cfd)
}

fn fixture_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fno/patch16")
}

fn rows(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("missions.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            // Timings differ between runs; everything else must not. A prediction time is
            // kept as whether there is one (and it is positive).
            let o = v.as_object_mut().unwrap();
            o.remove("plan_s");
            if let Some(t) = o.get_mut("predict_s") {
                *t = Value::Bool(t.as_f64().is_some_and(|s| s > 0.0));
            }
            v
        })
        .collect()
}

#[test]
fn eval_plans_every_method_resumes_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let (city, cfd) = city_and_cfd(tmp.path());
    let eval_n = |out: &Path, missions: &str| {
        let mut c = geowind();
        c.args([
            "--threads",
            "2",
            "eval",
            "--wind",
            "4,270",
            "--missions",
            missions,
            "--inits",
            "2",
            "--quiet",
        ])
        .arg("--model")
        .arg(fixture_model())
        .arg("--city")
        .arg(&city)
        .arg("--cfd")
        .arg(&cfd)
        .arg("--out")
        .arg(out);
        c
    };
    let eval = |out: &Path| eval_n(out, "3");
    let a = tmp.path().join("a");
    let o = ok(&mut eval(&a));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(md.contains("## Energy per km"), "{md}");
    assert!(
        md.contains("corridor prediction, made at mission time"),
        "{md}"
    );
    let ra = rows(&a);
    assert_eq!(ra.len(), 12, "3 missions × 4 methods");
    for (i, r) in ra.iter().enumerate() {
        assert_eq!(r["mission"], i / 4);
        assert_eq!(r["method"], ["gt", "ours", "profile", "agnostic"][i % 4]);
        // ours runs a random-weight fixture model here: its plans need not be sensible.
        if r["feasible"] == true && r["method"] != "ours" {
            let e = r["cfd_wh_per_km"].as_f64().unwrap();
            assert!(e > 5.0 && e < 40.0, "{e} Wh/km");
            let d = r["distance_m"].as_f64().unwrap();
            let wh = r["cfd_energy_wh"].as_f64().unwrap();
            assert!((wh / (d / 1000.0) - e).abs() < 1e-9 * e);
            assert!(r["length_m"].as_f64().unwrap() >= d - 1e-6);
        }
    }
    // Planning under the truth is never worse in the truth than planning without wind, on
    // the same warm starts, up to the optimizer's local minima (compare the sums).
    let sum = |m: &str| -> f64 {
        ra.iter()
            .filter(|r| r["method"] == m && r["feasible"] == true)
            .map(|r| r["cfd_energy_wh"].as_f64().unwrap())
            .sum()
    };
    assert!(
        sum("gt") <= sum("agnostic") * 1.01,
        "gt {} agnostic {}",
        sum("gt"),
        sum("agnostic")
    );
    let csv = std::fs::read_to_string(a.join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 4);
    // Ours planned in each mission's corridor prediction (timed per mission); no full field
    // was saved for it, but prediction.json times both.
    assert!(!a.join("ours_full.npy").exists());
    for r in ra.iter().filter(|r| r["method"] == "ours") {
        assert_eq!(r["predict_s"], true, "{r}");
    }
    assert!(
        ra.iter()
            .filter(|r| r["method"] != "ours")
            .all(|r| r.get("predict_s").is_none())
    );
    let info: Value =
        serde_json::from_slice(&std::fs::read(a.join("prediction.json")).unwrap()).unwrap();
    assert!(info["full"]["patches"].as_u64().unwrap() >= 1);
    assert_eq!(info["corridor"]["r"], 0.2);
    assert_eq!(
        info["ours_planned_in"],
        "each mission's corridor prediction"
    );

    // --ours-wind full plans ours in one saved full-field prediction instead. Its ours rows
    // differ from the corridor's only through the patch lattice; the other methods agree.
    let f = tmp.path().join("f");
    ok(eval_n(&f, "1").args(["--ours-wind", "full"]));
    assert!(f.join("ours_full.npy").is_file());
    let rf = rows(&f);
    assert!(rf.iter().all(|r| r.get("predict_s").is_none()));
    for (x, y) in rf.iter().zip(&ra).filter(|(x, _)| x["method"] != "ours") {
        assert_eq!(x, y);
    }
    // A run.json from before the choice existed (no ours_wind) is a full-field evaluation: it
    // resumes as one and refuses to be continued as a corridor one.
    let id_path = f.join("run.json");
    let mut id: Value = serde_json::from_slice(&std::fs::read(&id_path).unwrap()).unwrap();
    id["spec"].as_object_mut().unwrap().remove("ours_wind");
    std::fs::write(&id_path, serde_json::to_string_pretty(&id).unwrap()).unwrap();
    ok(eval_n(&f, "1").args(["--ours-wind", "full"]));
    assert_eq!(rows(&f), rf);
    let o = eval_n(&f, "1").output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "a corridor run into a full-field folder"
    );
    // --replan ours moves that folder to corridor predictions: only ours is planned again
    // (the other rows stay as written, their timings too), and the result is the corridor
    // run's first mission.
    let raw = |d: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(d.join("missions.jsonl")).unwrap();
        text.lines()
            .filter(|l| !l.contains("\"method\":\"ours\""))
            .map(String::from)
            .collect()
    };
    let kept = raw(&f);
    assert_eq!(kept.len(), 3);
    // A settings change ours depends on is refused unless ours is replanned.
    let o = eval_n(&f, "1")
        .args(["--replan", "profile"])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "a corridor replan of profile only"
    );
    ok(eval_n(&f, "1").args(["--replan", "ours"]));
    assert_eq!(raw(&f), kept);
    assert_eq!(rows(&f), ra[..4].to_vec());
    let info: Value =
        serde_json::from_slice(&std::fs::read(f.join("prediction.json")).unwrap()).unwrap();
    assert_eq!(
        info["ours_planned_in"],
        "each mission's corridor prediction"
    );
    // Interrupted after the drop (ours rows gone, run.json already the corridor run's): a
    // plain rerun plans only the missing ours rows.
    let without_ours: String = raw(&f).iter().map(|l| format!("{l}\n")).collect();
    std::fs::write(f.join("missions.jsonl"), without_ours).unwrap();
    ok(&mut eval_n(&f, "1"));
    assert_eq!(raw(&f), kept);
    assert_eq!(rows(&f), ra[..4].to_vec());

    // Without a corridor ours can only plan in the full field, and run.json says so.
    let w = tmp.path().join("w");
    ok(eval_n(&w, "1").args(["--corridor", "full", "--methods", "ours"]));
    let id: Value = serde_json::from_slice(&std::fs::read(w.join("run.json")).unwrap()).unwrap();
    assert_eq!(id["spec"]["ours_wind"], "full");
    assert!(w.join("ours_full.npy").is_file());

    // Same inputs, another folder: identical rows.
    let b = tmp.path().join("b");
    ok(&mut eval(&b));
    assert_eq!(rows(&b), ra);

    // Interrupted: keep mission 0 and a torn line; the rerun completes to the same rows.
    let text = std::fs::read_to_string(b.join("missions.jsonl")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let torn = format!(
        "{}\n{}\n{}\n{}",
        lines[0],
        lines[1],
        lines[2],
        &lines[3][..20]
    );
    std::fs::write(b.join("missions.jsonl"), torn).unwrap();
    ok(&mut eval(&b));
    assert_eq!(rows(&b), ra);

    // Grown in place: 2 missions, then 3 into the same folder, plans only the third and gives
    // the rows of a 3-mission run; then 1 summarizes the first mission and keeps the others.
    let g = tmp.path().join("g");
    ok(&mut eval_n(&g, "2"));
    assert_eq!(rows(&g).len(), 8);
    ok(&mut eval_n(&g, "3"));
    assert_eq!(rows(&g), ra);
    let o = ok(&mut eval_n(&g, "1"));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(md.contains("\n1 missions; "), "{md}");
    assert_eq!(rows(&g), ra, "rows beyond --missions are kept");

    // Another seed into the same folder is refused.
    let o = eval(&b).args(["--seed", "9"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("run.json") && err.contains("fix:"), "{err}");

    // The same planner file, edited between runs (here: how warm starts are made), is another
    // evaluation too: the identity records the effective settings, not only the file's name.
    let cfg = tmp.path().join("planner.toml");
    std::fs::write(&cfg, "[rrt]\nspread_altitudes = true\n").unwrap();
    let c = tmp.path().join("c");
    ok(eval(&c).arg("--config").arg(&cfg));
    std::fs::write(&cfg, "[rrt]\nspread_altitudes = false\n").unwrap();
    let o = eval(&c).arg("--config").arg(&cfg).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("run.json") && err.contains("fix:"), "{err}");
}

#[test]
fn bad_eval_arguments_are_clear() {
    let tmp = tempfile::tempdir().unwrap();
    let city = tmp.path().join("c.npy");
    ok(geowind()
        .args([
            "city", "synth", "--style", "suburban", "--size", "120", "--seed", "5", "--out",
        ])
        .arg(&city));
    for (args, needle) in [
        (vec!["--corridor", "wide"], "--corridor"),
        (vec!["--corridor", "11"], "between 0.001 and 10"),
        (vec!["--methods", "gt,magic"], "--methods"),
        (vec!["--replan", "magic"], "--replan"),
        (
            vec!["--methods", "gt,ours", "--replan", "profile"],
            "--replan",
        ),
        (vec!["--missions", "0"], "--missions"),
        (vec!["--wind", "4"], "--wind"),
        (vec!["--wind", "400,270"], "faster than any wind on record"),
    ] {
        let mut c = geowind();
        c.args(["eval", "--cfd", "nowhere.npy", "--out"])
            .arg(tmp.path().join("o"))
            .arg("--city")
            .arg(&city);
        if !args.contains(&"--wind") {
            c.args(["--wind", "4,270"]);
        }
        let o = c.args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(needle) && err.contains("fix:"),
            "{args:?}: {err}"
        );
    }
    // A CFD file that does not exist, or one that is not a wind field (the height map itself),
    // is named and refused before anything is written.
    for (k, bad) in [PathBuf::from("nowhere.npy"), city.clone()]
        .iter()
        .enumerate()
    {
        let out = tmp.path().join(format!("o{k}"));
        let o = geowind()
            .args(["eval", "--wind", "4,270", "--missions", "2", "--inits", "1"])
            .arg("--cfd")
            .arg(bad)
            .arg("--out")
            .arg(&out)
            .arg("--city")
            .arg(&city)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{bad:?}");
        let name = bad.file_name().unwrap().to_string_lossy();
        assert!(String::from_utf8_lossy(&o.stderr).contains(&*name));
        assert!(!out.exists(), "a refused eval wrote its folder");
    }
}

/// A reference CFD field whose sidecar records another background wind than --wind: eval and
/// accuracy refuse it (their scores would compare two different flows), plan --cfd notes it
/// once, with or without --compare.
#[test]
fn a_cfd_field_of_another_wind_is_refused_or_noted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let city = root.join("data/cities/ci.npy");
    let cfd = root.join("data/cities/ci_cfd.npy"); // 4 m/s from 270°
    let tmp = tempfile::tempdir().unwrap();
    for wind in ["4,225", "2,270"] {
        let o = geowind()
            .args(["eval", "--missions", "1", "--wind", wind, "--city"])
            .arg(&city)
            .arg("--cfd")
            .arg(&cfd)
            .arg("--out")
            .arg(tmp.path().join("e"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "eval {wind}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("ci_cfd.npy")
                && err.contains("computed for 4 m/s from 270")
                && err.contains("fix:"),
            "{err}"
        );
        assert!(!tmp.path().join("e/missions.jsonl").exists());
        let o = geowind()
            .args(["accuracy", "--model"])
            .arg(fixture_model())
            .args(["--wind", wind, "--city"])
            .arg(&city)
            .arg("--cfd")
            .arg(&cfd)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "accuracy {wind}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("computed for 4 m/s from 270"));
    }
    for compare in [false, true] {
        let mut c = geowind();
        c.args([
            "plan",
            "--planning-wind",
            "agnostic",
            "--inits",
            "1",
            "--wind",
            "4,225",
        ])
        .args(["--start", "20,100,75", "--goal", "220,140,75", "--city"])
        .arg(&city)
        .arg("--cfd")
        .arg(&cfd);
        if compare {
            c.args(["--compare", "--model"]).arg(fixture_model());
        }
        let o = ok(&mut c);
        let err = String::from_utf8_lossy(&o.stderr);
        let notes = err
            .matches("was computed for --wind 4,270 but the mission says 4,225")
            .count();
        assert_eq!(notes, 1, "compare {compare}: {err}");
    }
}
