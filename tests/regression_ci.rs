//! CI regression on the CI city (issue 8): `plan` with the shipped model and a tiny `eval`
//! against its committed reference CFD, compared with golden values. Fails when an energy
//! drifts by more than TOLERANCE from its golden value, or when two methods whose golden
//! energies differ by more than TOLERANCE swap order: a change that silently degrades the
//! pipeline is caught. After an intended change, regenerate the golden file with
//! `UPDATE_GOLDEN=1 cargo test --release --test regression_ci` and commit it with the reason.

use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Relative tolerance on energies (Wh/km). The pipeline is deterministic on one machine;
/// this allows for other CPUs' floating-point paths (AVX2 vs AVX-512 kernels, MUMPS builds).
const TOLERANCE: f64 = 0.01;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn run(args: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Regime-by-method Wh/km from an eval's summary.csv.
fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let mut out = serde_json::Map::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let v: f64 = f[col("wh_per_km_mean")].parse().unwrap_or(f64::NAN);
        if v.is_finite() {
            out.insert(
                format!("{}/{}", f[col("regime")], f[col("method")]),
                json!(v),
            );
        }
    }
    Value::Object(out)
}

#[test]
fn plan_and_eval_on_the_ci_city_match_golden_values() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.json");
    let eval = tmp.path().join("eval");
    run(&[
        "--threads",
        "2",
        "plan",
        "--city",
        "data/cities/ci.npy",
        "--wind",
        "4,270",
        "--start",
        "20,100,75",
        "--goal",
        "220,140,75",
        "--inits",
        "4",
        "--out",
        plan.to_str().unwrap(),
        "--cfd",
        "data/cities/ci_cfd.npy",
    ]);
    run(&[
        "--threads",
        "2",
        "eval",
        "--city",
        "data/cities/ci.npy",
        "--cfd",
        "data/cities/ci_cfd.npy",
        "--wind",
        "4,270",
        "--missions",
        "8",
        "--inits",
        "2",
        "--quiet",
        "--out",
        eval.to_str().unwrap(),
    ]);
    let p: Value = serde_json::from_slice(&std::fs::read(&plan).unwrap()).unwrap();
    assert_eq!(p["feasible"], true);
    assert_eq!(p["method"], "ours");
    let mut now = summary(&eval);
    now["plan/ours/planning"] = p["wh_per_km"].clone();
    now["plan/ours/cfd"] = p["cfd_wh_per_km"].clone();
    let golden_path = repo("tests/golden/ci.json");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        let doc = json!({
            "note": "golden values of tests/regression_ci.rs (Wh/km); regenerate with UPDATE_GOLDEN=1",
            "values": now,
        });
        std::fs::write(
            &golden_path,
            serde_json::to_string_pretty(&doc).unwrap() + "\n",
        )
        .unwrap();
        return;
    }
    let golden: Value = serde_json::from_slice(&std::fs::read(&golden_path).unwrap()).unwrap();
    let g = golden["values"].as_object().unwrap();
    let mut drift = Vec::new();
    for (k, gv) in g {
        let gv = gv.as_f64().unwrap();
        match now[k].as_f64() {
            Some(v) if ((v - gv) / gv).abs() <= TOLERANCE => {}
            other => drift.push(format!("{k}: golden {gv:.4}, now {other:?}")),
        }
    }
    assert!(
        drift.is_empty(),
        "energies drifted beyond {TOLERANCE}:\n{}",
        drift.join("\n")
    );
    // Orderings: within each regime, methods clearly apart in the golden run stay in order.
    for (ka, ga) in g {
        for (kb, gb) in g {
            let (ra, rb) = (
                ka.rsplit_once('/').unwrap().0,
                kb.rsplit_once('/').unwrap().0,
            );
            let (ga, gb) = (ga.as_f64().unwrap(), gb.as_f64().unwrap());
            if ra == rb && !ka.starts_with("plan/") && ga < gb * (1.0 - TOLERANCE) {
                let (a, b) = (now[ka].as_f64().unwrap(), now[kb].as_f64().unwrap());
                assert!(
                    a < b,
                    "order flipped: {ka} {a} vs {kb} {b} (golden {ga} < {gb})"
                );
            }
        }
    }
}
