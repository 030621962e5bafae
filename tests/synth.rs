//! `geowind city synth` through the binary: files, sidecar, determinism and error messages.

use std::process::Command;

fn geowind(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .expect("run geowind")
}

#[test]
fn small_city_files_sidecar_and_determinism() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.npy");
    let b = dir.path().join("b.npy");
    for out in [&a, &b] {
        let o = geowind(&[
            "city",
            "synth",
            "--style",
            "midrise-grid",
            "--size",
            "240,200",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("plan-area frac."), "{text}");
    }
    let (na, nb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(na, nb, "same inputs must give byte-identical heights");
    let (ja, jb) = (
        std::fs::read_to_string(a.with_extension("json")).unwrap(),
        std::fs::read_to_string(b.with_extension("json")).unwrap(),
    );
    assert_eq!(ja, jb);
    let sc: serde_json::Value = serde_json::from_str(&ja).unwrap();
    assert_eq!(sc["dx"], 4.0);
    assert_eq!(sc["dy"], 4.0);
    assert_eq!(sc["style"], "midrise-grid");
    assert_eq!(sc["seed"], 5);
    assert_eq!(sc["size"], serde_json::json!([240.0, 200.0]));
    assert!(sc["generator_version"].is_u64());
    // float32, C order, shape (ny, nx) = (50, 60): header then 3000 × 4 bytes.
    let header = String::from_utf8_lossy(&na[..128]);
    assert!(header.contains("'descr': '<f4'"), "{header}");
    assert!(header.contains("(50, 60"), "{header}");
    assert!(na.len() >= 3000 * 4);

    // `city info` reads it back.
    let o = geowind(&["city", "info", a.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let st: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let lp = st["plan_area_fraction"].as_f64().unwrap();
    assert!(lp > 0.1 && lp < 0.7, "λp {lp}");
    assert!(st["max_height"].as_f64().unwrap() <= 120.0);
}

#[test]
fn unknown_style_and_bad_size_name_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.npy");
    let out = out.to_str().unwrap();
    let o = geowind(&[
        "city", "synth", "--style", "downtown", "--size", "400", "--seed", "1", "--out", out,
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--style") && err.contains("midrise-grid"),
        "{err}"
    );

    let o = geowind(&[
        "city", "synth", "--style", "suburban", "--size", "-300", "--seed", "1", "--out", out,
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--size"), "{err}");

    let o = geowind(&[
        "city", "synth", "--style", "suburban", "--size", "400,abc", "--seed", "1", "--out", out,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--size: 'abc' is not a number of metres"),
        "{err}"
    );
    assert!(err.contains("fix:"), "{err}");

    let o = geowind(&[
        "city", "synth", "--style", "suburban", "--size", "400", "--seed", "1", "--out", out,
        "--cell", "-4",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--cell"));
    assert!(!std::path::Path::new(out).exists(), "no file on error");
}

#[test]
fn sample_ci_city_is_reproducible() {
    // data/cities/ci.npy must be what data/cities/README.md says made it.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ci.npy");
    let o = geowind(&[
        "city",
        "synth",
        "--style",
        "midrise-grid",
        "--size",
        "240",
        "--seed",
        "1006",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/cities");
    for (made, shipped) in [
        (out.clone(), data.join("ci.npy")),
        (out.with_extension("json"), data.join("ci.json")),
    ] {
        let (a, b) = (
            std::fs::read(&made).unwrap(),
            std::fs::read(&shipped).unwrap(),
        );
        // Report where they differ rather than dumping both files.
        let first = a.iter().zip(&b).position(|(x, y)| x != y);
        assert!(
            a.len() == b.len() && first.is_none(),
            "{} differs from a fresh run (lengths {} vs {}, first difference at byte {first:?}): \
             regenerate data/cities (see its README) after changing the generator or writer",
            shipped.display(),
            b.len(),
            a.len()
        );
    }
}

#[test]
fn size_is_rounded_to_whole_cells_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.npy");
    let o = geowind(&[
        "city",
        "synth",
        "--style",
        "suburban",
        "--size",
        "242,200",
        "--seed",
        "2",
        "--cell",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("note: --size: x = 242 m") && err.contains("244 m (61 cells)"),
        "{err}"
    );
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(sc["size"], serde_json::json!([244.0, 200.0]));
}
