//! `geowind export vtk` end to end: small inputs written, exported, and read back: the XML
//! header parsed (roxmltree), extents, origin and spacing checked, the raw appended block decoded
//! and compared to the input; bad inputs fail with a clear message and write nothing.

use geowind::city::HeightMap;
use geowind::io::{npy, sidecar::Sidecar};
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

/// A VTK XML file split into its parsed header and its raw appended block.
struct Vtk {
    header: String,
    /// Bytes after the `_` marker, where array offsets count from.
    data: Vec<u8>,
}

impl Vtk {
    fn read(p: &Path) -> Vtk {
        let bytes = std::fs::read(p).unwrap();
        let tag = b"<AppendedData encoding=\"raw\">";
        let at = bytes
            .windows(tag.len())
            .position(|w| w == tag)
            .expect("has an AppendedData element");
        let us = at + bytes[at..].iter().position(|&b| b == b'_').unwrap();
        // Everything before the marker must be well-formed XML once the open elements are closed.
        let header = String::from_utf8(bytes[..us].to_vec()).expect("header is UTF-8")
            + "</AppendedData></VTKFile>";
        roxmltree::Document::parse(&header).expect("header is well-formed XML");
        assert!(bytes.ends_with(b"</AppendedData>\n</VTKFile>\n"));
        Vtk {
            header,
            data: bytes[us + 1..].to_vec(),
        }
    }

    fn doc(&self) -> roxmltree::Document<'_> {
        roxmltree::Document::parse(&self.header).unwrap()
    }

    fn attr(&self, elem: &str, name: &str) -> String {
        let d = self.doc();
        let n = d
            .descendants()
            .find(|n| n.has_tag_name(elem))
            .unwrap_or_else(|| panic!("no <{elem}>"));
        n.attribute(name)
            .unwrap_or_else(|| panic!("<{elem}> has no {name}"))
            .to_string()
    }

    /// The raw bytes of the DataArray called `name`, with its type and component count.
    fn array(&self, name: &str) -> (String, usize, &[u8]) {
        let d = self.doc();
        let n = d
            .descendants()
            .find(|n| n.has_tag_name("DataArray") && n.attribute("Name") == Some(name))
            .unwrap_or_else(|| panic!("no DataArray {name}"));
        assert_eq!(n.attribute("format"), Some("appended"));
        let off: usize = n.attribute("offset").unwrap().parse().unwrap();
        let len = u64::from_le_bytes(self.data[off..off + 8].try_into().unwrap()) as usize;
        let comps = n.attribute("NumberOfComponents").unwrap().parse().unwrap();
        (
            n.attribute("type").unwrap().to_string(),
            comps,
            &self.data[off + 8..off + 8 + len],
        )
    }

    fn f32s(&self, name: &str) -> (usize, Vec<f32>) {
        let (t, c, b) = self.array(name);
        assert_eq!(t, "Float32", "{name}");
        (
            c,
            b.chunks_exact(4)
                .map(|x| f32::from_le_bytes(x.try_into().unwrap()))
                .collect(),
        )
    }

    fn f64s(&self, name: &str) -> (usize, Vec<f64>) {
        let (t, c, b) = self.array(name);
        assert_eq!(t, "Float64", "{name}");
        (
            c,
            b.chunks_exact(8)
                .map(|x| f64::from_le_bytes(x.try_into().unwrap()))
                .collect(),
        )
    }

    fn i64s(&self, name: &str) -> Vec<i64> {
        let (t, _, b) = self.array(name);
        assert_eq!(t, "Int64", "{name}");
        b.chunks_exact(8)
            .map(|x| i64::from_le_bytes(x.try_into().unwrap()))
            .collect()
    }
}

fn floats(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|v| v.parse().unwrap()).collect()
}

fn partials(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".partial"))
        .collect()
}

/// A (2, 3, 4, 3) field with distinct values and one NaN cell, on a shifted, anisotropic grid.
fn write_wind(dir: &Path, sidecar: bool) -> (PathBuf, Vec<f32>) {
    let (nz, ny, nx) = (2, 3, 4);
    let mut data: Vec<f32> = (0..nz * ny * nx * 3)
        .map(|n| n as f32 * 0.25 - 3.0)
        .collect();
    // Cell (k, j, i) = (1, 2, 0): outside the predicted region.
    let c = ((ny + 2) * nx) * 3;
    data[c..c + 3].fill(f32::NAN);
    let p = dir.join("wind.npy");
    npy::write(&p, &[nz, ny, nx, 3], &data).unwrap();
    if sidecar {
        Sidecar {
            dx: Some(2.0),
            dy: Some(3.0),
            dz: Some(1.5),
            origin: Some(vec![10.0, 20.0, 5.0]),
            ..Default::default()
        }
        .write_for(&p)
        .unwrap();
    }
    (p, data)
}

#[test]
fn wind_round_trips_with_nan_kept() {
    let dir = tempfile::tempdir().unwrap();
    let (p, data) = write_wind(dir.path(), true);
    let out = dir.path().join("wind.vti");
    let o = geowind(&["export", "vtk", "--wind", s(&p), "--out", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("1 of 24 cells are NaN"), "{err}");
    let v = Vtk::read(&out);
    assert_eq!(v.attr("VTKFile", "type"), "ImageData");
    assert_eq!(v.attr("VTKFile", "header_type"), "UInt64");
    assert_eq!(v.attr("VTKFile", "byte_order"), "LittleEndian");
    assert_eq!(v.attr("ImageData", "WholeExtent"), "0 3 0 2 0 1");
    assert_eq!(v.attr("Piece", "Extent"), "0 3 0 2 0 1");
    // Points at cell centres: origin + half a cell.
    assert_eq!(floats(&v.attr("ImageData", "Origin")), [11.0, 21.5, 5.75]);
    assert_eq!(floats(&v.attr("ImageData", "Spacing")), [2.0, 3.0, 1.5]);
    let (c, vel) = v.f32s("velocity");
    assert_eq!(c, 3);
    assert_eq!(vel.len(), data.len());
    for (a, b) in vel.iter().zip(&data) {
        assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
    }
    let (c, speed) = v.f32s("speed");
    assert_eq!(c, 1);
    assert_eq!(speed.len(), 24);
    for (sp, w) in speed.iter().zip(data.chunks_exact(3)) {
        let want = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        assert!(
            (sp.is_nan() && want.is_nan()) || (sp - want).abs() <= 1e-5 * want.max(1.0),
            "{sp} vs {want}"
        );
    }
    assert_eq!(speed.iter().filter(|x| x.is_nan()).count(), 1);
    assert!(partials(dir.path()).is_empty());
}

#[test]
fn wind_without_sidecar_assumes_defaults_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let (p, _) = write_wind(dir.path(), false);
    let out = dir.path().join("w.vti");
    let o = geowind(&["export", "vtk", "--wind", s(&p), "--out", s(&out)]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no sidecar"));
    let v = Vtk::read(&out);
    assert_eq!(floats(&v.attr("ImageData", "Origin")), [2.0, 2.0, 0.75]);
    assert_eq!(floats(&v.attr("ImageData", "Spacing")), [4.0, 4.0, 1.5]);
}

fn fails(args: &[&str], needle: &str) {
    let o = geowind(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} should fail");
    assert!(err.contains(needle), "{args:?}: {err}");
    // Our errors exit 1 and start "error:"; clap's usage errors exit 2.
    assert!(err.contains("error:"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_wind_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("o.vti");
    let two = d.join("two.npy");
    npy::write(&two, &[1, 2, 2, 2], &[0f32; 8]).unwrap();
    fails(
        &["export", "vtk", "--wind", s(&two), "--out", s(&out)],
        "3 components",
    );
    let rank3 = d.join("r3.npy");
    npy::write(&rank3, &[1, 2, 3], &[0f32; 6]).unwrap();
    fails(
        &["export", "vtk", "--wind", s(&rank3), "--out", s(&out)],
        "r3.npy",
    );
    let (p, _) = write_wind(d, true);
    fails(
        &[
            "export",
            "vtk",
            "--wind",
            s(&p),
            "--out",
            s(&d.join("o.vtp")),
        ],
        "must end in .vti",
    );
    fails(
        &[
            "export",
            "vtk",
            "--wind",
            s(&d.join("missing.npy")),
            "--out",
            s(&out),
        ],
        "missing.npy",
    );
    // Exactly one input kind.
    fails(&["export", "vtk", "--out", s(&out)], "required");
    fails(
        &[
            "export",
            "vtk",
            "--wind",
            s(&p),
            "--city",
            s(&p),
            "--out",
            s(&out),
        ],
        "cannot be used with",
    );
    let nodx = d.join("nodx.npy");
    npy::write(&nodx, &[1, 1, 1, 3], &[0f32; 3]).unwrap();
    std::fs::write(d.join("nodx.json"), r#"{"dz": 1.5}"#).unwrap();
    fails(
        &["export", "vtk", "--wind", s(&nodx), "--out", s(&out)],
        "nodx.json: has no \"dx\"",
    );
    // City-only options are refused with a wind field rather than silently ignored.
    fails(
        &[
            "export",
            "vtk",
            "--wind",
            s(&p),
            "--out",
            s(&out),
            "--dz",
            "2",
        ],
        "applies only to --city",
    );
    assert!(!out.exists());
    assert!(partials(d).is_empty());
}

#[test]
fn city_occupancy_and_surfaces() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 3 × 2 columns: one 1.5 m building (one voxel) at (j, i) = (0, 1), one 3 m at (1, 2).
    let mut h = HeightMap::new(3, 2, 4.0, 5.0);
    h.origin = [100.0, 200.0];
    h.heights = vec![0.0, 1.5, 0.0, 0.0, 0.0, 3.0];
    let p = d.join("city.npy");
    h.save(&p, Default::default()).unwrap();
    let out = d.join("city_buildings.vti");
    let surf = d.join("city_buildings.vtp");
    let o = geowind(&[
        "export",
        "vtk",
        "--city",
        s(&p),
        "--out",
        s(&out),
        "--top",
        "6",
        "--surfaces",
        s(&surf),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = Vtk::read(&out);
    // Cell data: points are the cell corners, 4 layers of 1.5 m reach 6 m.
    assert_eq!(v.attr("ImageData", "WholeExtent"), "0 3 0 2 0 4");
    assert_eq!(floats(&v.attr("ImageData", "Origin")), [100.0, 200.0, 0.0]);
    assert_eq!(floats(&v.attr("ImageData", "Spacing")), [4.0, 5.0, 1.5]);
    let (t, c, occ) = v.array("occupancy");
    assert_eq!((t.as_str(), c), ("UInt8", 1));
    let mut want = vec![0u8; 4 * 2 * 3];
    let idx = |k: usize, j: usize, i: usize| (k * 2 + j) * 3 + i;
    want[idx(0, 0, 1)] = 1;
    want[idx(0, 1, 2)] = 1;
    want[idx(1, 1, 2)] = 1;
    assert_eq!(occ, want.as_slice());
    // Agrees with the library's voxelization.
    let (city, _) = geowind::city::load(&p, None, 1.5).unwrap();
    let vox = geowind::city::to_voxels(&city, 1.5, 6.0).unwrap();
    assert_eq!(occ, vox.solid.as_slice());

    let sv = Vtk::read(&surf);
    assert_eq!(sv.attr("VTKFile", "type"), "PolyData");
    // One-voxel building: 4 sides + roof; two-voxel tower: 8 sides + roof. No ground faces.
    assert_eq!(sv.attr("Piece", "NumberOfPolys"), "14");
    // Corners: 8 for the single voxel, 12 for the stacked pair, less the 2 of the vertical edge
    // at (108, 205) that the diagonal neighbours share.
    assert_eq!(sv.attr("Piece", "NumberOfPoints"), "18");
    let conn = sv.i64s("connectivity");
    assert_eq!(conn.len(), 14 * 4);
    assert_eq!(
        sv.i64s("offsets"),
        (1..=14).map(|q| 4 * q).collect::<Vec<i64>>()
    );
    let (c, pts) = sv.f64s("Points");
    assert_eq!((c, pts.len()), (3, 54));
    for p in pts.chunks_exact(3) {
        assert!(
            (104.0..=112.0).contains(&p[0]) && (200.0..=210.0).contains(&p[1]),
            "{p:?}"
        );
        assert!([0.0, 1.5, 3.0].contains(&p[2]), "{p:?}");
    }
    // The roof of the one-voxel building is the quad at z = 1.5 over x 104..108, y 200..205.
    let roof = conn.chunks_exact(4).any(|q| {
        q.iter().all(|&id| {
            let p = &pts[3 * id as usize..3 * id as usize + 3];
            p[2] == 1.5 && (104.0..=108.0).contains(&p[0]) && (200.0..=205.0).contains(&p[1])
        })
    });
    assert!(roof);
}

#[test]
fn bad_city_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = d.join("city.npy");
    HeightMap::new(2, 2, 4.0, 4.0)
        .save(&p, Default::default())
        .unwrap();
    let out = d.join("b.vti");
    fails(
        &[
            "export",
            "vtk",
            "--city",
            s(&p),
            "--out",
            s(&out),
            "--dz",
            "0",
        ],
        "--dz",
    );
    fails(
        &[
            "export",
            "vtk",
            "--city",
            s(&p),
            "--out",
            s(&out),
            "--top",
            "-1",
        ],
        "--top",
    );
    fails(
        &[
            "export",
            "vtk",
            "--city",
            s(&p),
            "--out",
            s(&out),
            "--surfaces",
            s(&d.join("s.vti")),
        ],
        "must end in .vtp",
    );
    let bad = d.join("nan.npy");
    npy::write(&bad, &[1, 2], &[f32::NAN, 1.0]).unwrap();
    fails(
        &["export", "vtk", "--city", s(&bad), "--out", s(&out)],
        "NaN",
    );
    assert!(!out.exists());
}

/// (t, pos, vel, airspeed, power_w) of one node.
type Node = (f64, [f64; 3], [f64; 3], f64, f64);

fn write_plan(p: &Path, nodes: &[Node]) {
    let nodes: Vec<_> = nodes
        .iter()
        .map(|(t, pos, vel, air, pw)| {
            serde_json::json!({"t": t, "pos": pos, "vel": vel, "acc": [0.0, 0.0, 0.0],
                "airspeed": air, "power_w": pw})
        })
        .collect();
    let doc = serde_json::json!({"format": "geowind-plan/1", "energy_wh": 1.0, "nodes": nodes});
    std::fs::write(p, doc.to_string()).unwrap();
}

#[test]
fn plans_become_polylines() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = d.join("a.json");
    let b = d.join("b.json");
    write_plan(
        &a,
        &[
            (0.0, [0.0, 0.0, 30.0], [3.0, 4.0, 0.0], 5.5, 300.0),
            (2.0, [6.0, 8.0, 30.0], [3.0, 4.0, 0.0], 6.0, 310.0),
            (4.0, [12.0, 16.0, 31.0], [0.0, 0.0, 2.0], 2.5, 420.5),
        ],
    );
    write_plan(
        &b,
        &[
            (0.0, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0], 1.0, 200.0),
            (1.5, [2.0, 2.0, 3.0], [0.0, 0.0, 0.0], 0.0, 190.0),
        ],
    );
    let out = d.join("plan.vtp");
    let o = geowind(&[
        "export",
        "vtk",
        "--plan",
        s(&a),
        "--plan",
        s(&b),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = Vtk::read(&out);
    assert_eq!(v.attr("VTKFile", "type"), "PolyData");
    assert_eq!(v.attr("Piece", "NumberOfPoints"), "5");
    assert_eq!(v.attr("Piece", "NumberOfLines"), "2");
    assert_eq!(v.i64s("connectivity"), [0, 1, 2, 3, 4]);
    assert_eq!(v.i64s("offsets"), [3, 5]);
    assert_eq!(v.i64s("plan"), [0, 1]);
    let (c, pts) = v.f64s("Points");
    assert_eq!(c, 3);
    assert_eq!(
        pts,
        [
            0.0, 0.0, 30.0, 6.0, 8.0, 30.0, 12.0, 16.0, 31.0, 1.0, 2.0, 3.0, 2.0, 2.0, 3.0
        ]
    );
    assert_eq!(v.f64s("time").1, [0.0, 2.0, 4.0, 0.0, 1.5]);
    assert_eq!(v.f64s("speed").1, [5.0, 5.0, 2.0, 1.0, 0.0]);
    assert_eq!(v.f64s("airspeed").1, [5.5, 6.0, 2.5, 1.0, 0.0]);
    assert_eq!(v.f64s("power").1, [300.0, 310.0, 420.5, 200.0, 190.0]);
    let (c, vel) = v.f64s("velocity");
    assert_eq!((c, vel.len()), (3, 15));
    assert_eq!(&vel[6..9], &[0.0, 0.0, 2.0]);
}

#[test]
fn bad_plans_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("p.vtp");
    let good = d.join("good.json");
    write_plan(&good, &[(0.0, [0.0; 3], [0.0; 3], 0.0, 100.0)]);
    let notjson = d.join("notjson.json");
    std::fs::write(&notjson, "nodes: []").unwrap();
    fails(
        &["export", "vtk", "--plan", s(&notjson), "--out", s(&out)],
        "not a readable plan",
    );
    let untagged = d.join("untagged.json");
    std::fs::write(
        &untagged,
        r#"{"nodes": [{"t": 0, "pos": [0,0,0], "vel": [0,0,0], "airspeed": 0, "power_w": 1}]}"#,
    )
    .unwrap();
    fails(
        &["export", "vtk", "--plan", s(&untagged), "--out", s(&out)],
        "\"format\"",
    );
    let empty = d.join("empty.json");
    std::fs::write(&empty, r#"{"format": "geowind-plan/1", "nodes": []}"#).unwrap();
    fails(
        &["export", "vtk", "--plan", s(&empty), "--out", s(&out)],
        "no trajectory nodes",
    );
    let nopower = d.join("nopower.json");
    std::fs::write(&nopower, r#"{"format": "geowind-plan/1", "nodes": [{"t": 0, "pos": [0,0,0], "vel": [0,0,0], "airspeed": 0}]}"#).unwrap();
    fails(
        &["export", "vtk", "--plan", s(&nopower), "--out", s(&out)],
        "power_w",
    );
    // One bad file among good ones: nothing is written.
    fails(
        &[
            "export",
            "vtk",
            "--plan",
            s(&good),
            "--plan",
            s(&empty),
            "--out",
            s(&out),
        ],
        "empty.json",
    );
    fails(
        &[
            "export",
            "vtk",
            "--plan",
            s(&good),
            "--out",
            s(&d.join("p.vti")),
        ],
        "must end in .vtp",
    );
    assert!(!out.exists());
}
