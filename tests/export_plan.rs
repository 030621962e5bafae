//! `geowind export plan`: CSV, GeoJSON and QGroundControl missions written and parsed back:
//! columns and values, coordinate counts, lon/lat converted back to metres with the importer's
//! own tangent plane, mission item counts, commands, frames and speeds; a mission without a
//! georeference is refused.

use geowind::city::HeightMap;
use geowind::city::import::LocalTangentPlane;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn geowind(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .expect("geowind runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const LON0: f64 = 13.41;
const LAT0: f64 = 52.54;

/// A 400 m × 400 m city, georeferenced at (LON0, LAT0) like `city import` does, or not.
fn city(dir: &Path, georef: bool) -> PathBuf {
    let h = HeightMap::new(100, 100, 4.0, 4.0);
    let mut extra = serde_json::Map::new();
    if georef {
        extra.insert("lonlat_origin".into(), json!([LON0, LAT0]));
    }
    let p = dir.join(if georef { "geo.npy" } else { "local.npy" });
    h.save(&p, extra).unwrap();
    p
}

/// 21 nodes from (−150, −100, 40) east-north-east, 10 m/s for the first 10 segments then
/// 14 m/s, climbing to 60 m.
fn plan(dir: &Path, city: &Path) -> (PathBuf, Vec<[f64; 3]>) {
    let mut nodes = Vec::new();
    let mut pos = Vec::new();
    let (mut x, mut y, mut t) = (-150.0, -100.0, 0.0);
    let dt = 1.5;
    for i in 0..21 {
        let v = if i < 10 { 10.0 } else { 14.0 };
        let z = 40.0 + i as f64;
        let (vx, vy, vz) = (0.8 * v, 0.6 * v, 0.0);
        nodes.push(
            json!({"t": t, "pos": [x, y, z], "vel": [vx, vy, vz], "acc": [0, 0, 0],
            "airspeed": v + 0.25 * i as f64, "power_w": 250.0 + i as f64}),
        );
        pos.push([x, y, z]);
        // Next node: horizontal step at this node's speed, plus 1 m climb.
        let vn: f64 = if i + 1 < 10 { 10.0 } else { 14.0 };
        let h = (vn * dt).powi(2) - 1.0;
        x += 0.8 * h.sqrt();
        y += 0.6 * h.sqrt();
        t += dt;
    }
    let doc = json!({"format": "geowind-plan/1", "method": "profile", "city": s(city),
        "start": pos[0], "goal": pos[20], "wh_per_km": 7.25, "nodes": nodes});
    let p = dir.join("plan.json");
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    (p, pos)
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn csv_has_the_columns_and_every_node() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path(), false);
    let (p, pos) = plan(d.path(), &c);
    let out = d.path().join("plan.csv");
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&p),
        "--format",
        "csv",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,y,z,vx,vy,vz,airspeed,power"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 21);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 9);
        assert_eq!([r[1], r[2], r[3]], pos[i], "positions round-trip exactly");
        assert_eq!(r[8], 250.0 + i as f64);
        assert_eq!(r[7], if i < 10 { 10.0 } else { 14.0 } + 0.25 * i as f64);
        assert_eq!(r[0], 1.5 * i as f64);
    }
}

#[test]
fn geojson_lonlat_round_trips_and_local_is_labelled() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path(), true);
    let (p, pos) = plan(d.path(), &c);
    let out = d.path().join("plan.geojson");
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&p),
        "--format",
        "geojson",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = read_json(&out);
    assert_eq!(g["type"], "FeatureCollection");
    let f = &g["features"][0];
    assert_eq!(f["geometry"]["type"], "LineString");
    let coords = f["geometry"]["coordinates"].as_array().unwrap();
    assert_eq!(coords.len(), 21);
    let ltp = LocalTangentPlane::new(LON0, LAT0);
    for (c, p) in coords.iter().zip(&pos) {
        let c: Vec<f64> = c
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(c.len(), 3);
        assert!(
            (c[0] - LON0).abs() < 0.01 && (c[1] - LAT0).abs() < 0.01,
            "{c:?}"
        );
        let en = ltp.east_north(c[0], c[1]);
        assert!(
            (en[0] - p[0]).abs() < 1e-4 && (en[1] - p[1]).abs() < 1e-4,
            "{en:?} vs {p:?}"
        );
        assert_eq!(c[2], p[2]);
    }
    assert!(
        f["properties"]["coordinates"]
            .as_str()
            .unwrap()
            .contains("WGS84")
    );
    assert_eq!(f["properties"]["power_w"].as_array().unwrap().len(), 21);

    // Without a georeference: the same positions in metres, said so.
    let local = city(d.path(), false);
    let out2 = d.path().join("local.geojson");
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&p),
        "--city",
        s(&local),
        "--format",
        "geojson",
        "--out",
        s(&out2),
    ]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not lon/lat"));
    let g = read_json(&out2);
    let f = &g["features"][0];
    let c0: Vec<f64> = f["geometry"]["coordinates"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(c0, pos[0].to_vec());
    assert!(
        f["properties"]["coordinates"]
            .as_str()
            .unwrap()
            .contains("local")
    );
}

#[test]
fn qgc_mission_has_waypoints_and_speed_changes() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path(), true);
    let (p, pos) = plan(d.path(), &c);
    let out = d.path().join("mission.plan");
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&p),
        "--format",
        "qgc",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let q = read_json(&out);
    assert_eq!(q["fileType"], "Plan");
    assert_eq!(q["version"], 1);
    let m = &q["mission"];
    assert_eq!(m["version"], 2);
    let home = m["plannedHomePosition"].as_array().unwrap();
    assert_eq!(home.len(), 3);
    let items = m["items"].as_array().unwrap();
    let wps: Vec<&Value> = items.iter().filter(|i| i["command"] == 16).collect();
    let speeds: Vec<&Value> = items.iter().filter(|i| i["command"] == 178).collect();
    assert_eq!(wps.len(), 21);
    // One speed command before the first leg (10 m/s) and one where it becomes 14 m/s.
    assert_eq!(speeds.len(), 2, "{speeds:?}");
    assert!((speeds[0]["params"][1].as_f64().unwrap() - 10.0).abs() < 1e-9);
    assert!((speeds[1]["params"][1].as_f64().unwrap() - 14.0).abs() < 1e-9);
    assert_eq!(items.len(), 23);
    let ltp = LocalTangentPlane::new(LON0, LAT0);
    for (k, it) in items.iter().enumerate() {
        assert_eq!(it["type"], "SimpleItem");
        assert_eq!(it["doJumpId"], k as u64 + 1);
        assert_eq!(it["params"].as_array().unwrap().len(), 7);
    }
    for (w, p) in wps.iter().zip(&pos) {
        assert_eq!(w["frame"], 3, "altitude relative to home");
        let prm = w["params"].as_array().unwrap();
        let (lat, lon, alt) = (
            prm[4].as_f64().unwrap(),
            prm[5].as_f64().unwrap(),
            prm[6].as_f64().unwrap(),
        );
        let en = ltp.east_north(lon, lat);
        assert!((en[0] - p[0]).abs() < 1e-4 && (en[1] - p[1]).abs() < 1e-4);
        assert_eq!(alt, p[2]);
        assert_eq!(w["Altitude"], prm[6]);
    }
    // The speed change to 14 m/s comes right before the waypoint that ends the first fast leg.
    let idx = items
        .iter()
        .position(|i| i["command"] == 178 && i["params"][1].as_f64().unwrap() > 12.0)
        .unwrap();
    let wp_before = items[..idx].iter().filter(|i| i["command"] == 16).count();
    assert_eq!(wp_before, 10);
}

#[test]
fn qgc_without_georeference_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path(), false);
    let (p, _) = plan(d.path(), &c);
    let out = d.path().join("mission.plan");
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&p),
        "--format",
        "qgc",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("georeference") && e.contains("fix:"), "{e}");
    assert!(!out.exists());
    // A missing plan is named.
    let o = geowind(&[
        "export",
        "plan",
        "--plan",
        s(&d.path().join("none.json")),
        "--format",
        "csv",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none.json"));
}
