//! `geowind city import` on hand-made GeoJSON with known answers, and on the real
//! OpenStreetMap extracts in ../shared/data/real-cities/ when they are present.

use geowind::city::{self, City};
use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .unwrap()
}

fn heights(path: &Path) -> city::HeightMap {
    match city::load(path, None, 1.5).unwrap().0 {
        City::Heights(h) => h,
        City::Voxels(_) => panic!("voxels"),
    }
}

#[test]
fn projected_polygon_with_hole_and_overlapping_multipolygon() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("b.geojson");
    // A 40 m square with a 16 m courtyard (12 m high), and a MultiPolygon whose 20 m wing
    // overlaps it; a point feature to skip. Projected metres (ETRS89 / UTM 33N).
    let doc = serde_json::json!({
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::25833"}},
        "features": [
            {"type": "Feature", "properties": {"height": "12 m"}, "geometry": {"type": "Polygon",
                "coordinates": [[[0,0],[40,0],[40,40],[0,40],[0,0]], [[12,12],[28,12],[28,28],[12,28],[12,12]]]}},
            {"type": "Feature", "properties": {"building:levels": "5"}, "geometry": {"type": "MultiPolygon",
                "coordinates": [[[[30,0],[50,0],[50,8],[30,8],[30,0]]]]}},
            {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [5, 5]}}
        ]
    });
    std::fs::write(&src, doc.to_string()).unwrap();
    let out = dir.path().join("b.npy");
    let o = run(&[
        "city",
        "import",
        src.to_str().unwrap(),
        "--margin",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(msg.contains("imported 2 footprints (1 skipped)"), "{msg}");
    let h = heights(&out);
    assert_eq!((h.nx, h.ny, h.origin), (13, 10, [0.0, 0.0]));
    let count = |v: f32| h.heights.iter().filter(|&&x| x == v).count();
    // 100 centres in the square − 16 in the courtyard − 6 taken by the taller wing.
    assert_eq!(count(12.0), 78);
    // The wing covers centres x ∈ {30..46}, y ∈ {2, 6}: 10 cells at 5 levels × 3 m.
    assert_eq!(count(15.0), 10);
    assert_eq!(h.at(4, 4), 0.0, "courtyard is open");
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(sc["crs"], "urn:ogc:def:crs:EPSG::25833");
    assert_eq!(sc["heights"]["from_levels_x3m"], 1);
}

#[test]
fn lonlat_square_has_its_metric_size() {
    // 0.001° × 0.001° at 52.5° N is 67.9 m east × 111.3 m north.
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("ll.geojson");
    let (lon, lat) = (13.4, 52.5);
    let doc = serde_json::json!({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates":
            [[[lon, lat], [lon + 0.001, lat], [lon + 0.001, lat + 0.001], [lon, lat + 0.001], [lon, lat]]]}}]});
    std::fs::write(&src, doc.to_string()).unwrap();
    let out = dir.path().join("ll.npy");
    let o = run(&[
        "city",
        "import",
        src.to_str().unwrap(),
        "--cell",
        "1",
        "--margin",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let h = heights(&out);
    let built = h.heights.iter().filter(|&&x| x == 9.0).count() as f64;
    assert!(
        (built - 67.9 * 111.3).abs() / built < 0.03,
        "{built} m² built"
    );
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    let o = sc["lonlat_origin"].as_array().unwrap();
    assert!((o[0].as_f64().unwrap() - 13.4005).abs() < 1e-9);
}

#[test]
fn bad_geojson_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("notjson.geojson", "{ nope", "is not valid JSON"),
        (
            "nofeatures.geojson",
            "{\"type\": \"Feature\"}",
            "has no \"features\" array",
        ),
        (
            "points.geojson",
            "{\"type\":\"FeatureCollection\",\"features\":[{\"type\":\"Feature\",\"geometry\":{\"type\":\"Point\",\"coordinates\":[1,2]}}]}",
            "has no Polygon or MultiPolygon features",
        ),
    ];
    for (name, text, want) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let out = dir.path().join("x.npy");
        let o = run(&[
            "city",
            "import",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(want) && err.contains(name),
            "{name}: {err}"
        );
        assert!(!out.exists(), "{name}: output written despite the error");
    }
}

#[test]
fn real_osm_extracts() {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real-cities");
    let berlin = shared.join("berlin-prenzlauerberg-osm.geojson");
    if !berlin.exists() {
        eprintln!("skipping: {} not present", berlin.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("berlin.npy");
    let o = run(&[
        "city",
        "import",
        berlin.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(msg.contains("imported 635 footprints"), "{msg}");
    let s = city::stats::compute(&heights(&out));
    // Prenzlauer Berg: perimeter blocks, roughly a quarter to a third of the plan built up.
    assert!(
        s.plan_area_fraction > 0.2 && s.plan_area_fraction < 0.4,
        "{s}"
    );
    assert!(s.max_height <= 22.0 + 1e-6, "{s}");
}

#[test]
fn cityjson_pitched_roof_and_transform() {
    // CityJSON 1.1 with a vertex transform: a 20 m × 8 m house, eaves at 6 m, ridge at 10 m
    // along y = 4 m, ground at z = 2 m. Two RoofSurfaces slope 1 m per metre across y.
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("house.city.json");
    // Vertices in millimetres, translated by (1000, 2000, 0) m.
    let v = |x: f64, y: f64, z: f64| {
        serde_json::json!([
            (x * 1000.0) as i64,
            (y * 1000.0) as i64,
            (z * 1000.0) as i64
        ])
    };
    let verts = vec![
        v(0.0, 0.0, 2.0),
        v(20.0, 0.0, 2.0),
        v(20.0, 8.0, 2.0),
        v(0.0, 8.0, 2.0), // ground 0-3
        v(0.0, 0.0, 8.0),
        v(20.0, 0.0, 8.0),
        v(20.0, 8.0, 8.0),
        v(0.0, 8.0, 8.0), // eaves 4-7
        v(0.0, 4.0, 12.0),
        v(20.0, 4.0, 12.0), // ridge 8-9
    ];
    let doc = serde_json::json!({
        "type": "CityJSON", "version": "1.1",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": [1000.0, 2000.0, 0.0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "vertices": verts,
        "CityObjects": {"house": {"type": "Building", "geometry": [{
            "type": "Solid", "lod": "2",
            "boundaries": [[ [[0, 3, 2, 1]], [[4, 5, 9, 8]], [[7, 8, 9, 6]],
                             [[0, 1, 5, 4]], [[1, 2, 6, 9, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 8, 7]] ]],
            "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
                          "values": [[0, 1, 1, 2, 2, 2, 2]]}
        }]}}
    });
    std::fs::write(&src, doc.to_string()).unwrap();
    let out = dir.path().join("house.npy");
    let o = run(&[
        "city",
        "import",
        src.to_str().unwrap(),
        "--cell",
        "1",
        "--margin",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let h = heights(&out);
    assert_eq!((h.nx, h.ny, h.origin), (20, 8, [1000.0, 2000.0]));
    // Cell centres y = 0.5 … 7.5: roof height above ground = 6 + (4 − |y − 4|).
    for j in 0..8 {
        let y = j as f64 + 0.5;
        let want = 6.0 + 4.0 - (y - 4.0).abs();
        assert!(
            (h.at(j, 10) as f64 - want).abs() < 1e-4,
            "row {j}: {} vs {want}",
            h.at(j, 10)
        );
    }
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(sc["roof_surfaces"], 2);
}

#[test]
fn real_cityjson_rotterdam() {
    let f = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/real-cities/rotterdam-delfshaven.city.json");
    if !f.exists() {
        eprintln!("skipping: {} not present", f.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.npy");
    let o = run(&[
        "city",
        "import",
        f.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(msg.contains("imported 853 buildings"), "{msg}");
    let s = city::stats::compute(&heights(&out));
    // The data's heights run 2.2–41 m above a base at z = 0.
    assert!(s.max_height > 35.0 && s.max_height < 42.0, "{s}");
}
