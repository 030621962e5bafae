//! VTK XML writers (docs/export.md): wind fields and building occupancy as ImageData (`.vti`),
//! trajectories and building surfaces as PolyData (`.vtp`).
//!
//! Every file is written with `<AppendedData encoding="raw">` and `header_type="UInt64"`: each
//! array is an 8-byte little-endian byte count followed by its raw little-endian values. Raw
//! appended data is the fastest form for both writing and ParaView's reader (no base64, no
//! compression), and UInt64 headers keep arrays over 4 GiB valid. Everything before the `_`
//! marker is well-formed XML; the binary block after it is, by the format's design, not XML.

use crate::city::Voxels;
use crate::error::{Error, Result};
use crate::grid::{DEFAULT_DX, DEFAULT_DZ, Grid3};
use crate::io::{npy, sidecar::Sidecar};
use serde::Deserialize;
use std::borrow::Cow;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The values of one VTK DataArray, in the element type VTK will see. Float32 may borrow, so a
/// large wind field is written from the caller's buffer instead of a copy.
enum Values<'a> {
    F32(Cow<'a, [f32]>),
    F64(Vec<f64>),
    U8(Vec<u8>),
    I64(Vec<i64>),
}

impl Values<'_> {
    fn vtk_type(&self) -> &'static str {
        match self {
            Values::F32(_) => "Float32",
            Values::F64(_) => "Float64",
            Values::U8(_) => "UInt8",
            Values::I64(_) => "Int64",
        }
    }

    fn byte_len(&self) -> u64 {
        (match self {
            Values::F32(v) => v.len() * 4,
            Values::F64(v) => v.len() * 8,
            Values::U8(v) => v.len(),
            Values::I64(v) => v.len() * 8,
        }) as u64
    }

    /// Little-endian explicitly, so the file matches its `byte_order` on any host.
    fn write_le(&self, w: &mut impl Write) -> std::io::Result<()> {
        match self {
            Values::F32(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Values::F64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Values::U8(v) => w.write_all(v),
            Values::I64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
        }
    }
}

/// Builds the XML header while collecting the arrays for the appended block, so each
/// DataArray's `offset` is known when its element is written.
struct Doc<'a> {
    xml: String,
    arrays: Vec<Values<'a>>,
    offset: u64,
}

impl<'a> Doc<'a> {
    fn new(kind: &str) -> Self {
        let mut xml = String::from("<?xml version=\"1.0\"?>\n");
        xml.push_str(&format!(
            "<VTKFile type=\"{kind}\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n"
        ));
        Doc {
            xml,
            arrays: Vec::new(),
            offset: 0,
        }
    }

    fn line(&mut self, s: &str) {
        self.xml.push_str(s);
        self.xml.push('\n');
    }

    /// A DataArray element pointing into the appended block. `name` is ours (never user
    /// input), so it needs no XML escaping.
    fn array(&mut self, name: &str, components: usize, v: Values<'a>) {
        let name_attr = if name.is_empty() {
            String::new()
        } else {
            format!(" Name=\"{name}\"")
        };
        self.xml.push_str(&format!(
            "<DataArray type=\"{}\"{name_attr} NumberOfComponents=\"{components}\" format=\"appended\" offset=\"{}\"/>\n",
            v.vtk_type(),
            self.offset
        ));
        self.offset += 8 + v.byte_len();
        self.arrays.push(v);
    }

    /// Write to `out` through a temporary sibling and rename, so a failed export never leaves
    /// a truncated file under the name the user asked for.
    fn write(mut self, out: &Path) -> Result<()> {
        self.line("<AppendedData encoding=\"raw\">");
        let tmp = tmp_path(out);
        let res = (|| -> std::io::Result<()> {
            let f = std::fs::File::create(&tmp)?;
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            w.write_all(self.xml.as_bytes())?;
            // The underscore marks the start of the raw data; offsets count from the byte after it.
            w.write_all(b"_")?;
            for a in &self.arrays {
                w.write_all(&a.byte_len().to_le_bytes())?;
                a.write_le(&mut w)?;
            }
            w.write_all(b"\n</AppendedData>\n</VTKFile>\n")?;
            w.into_inner().map_err(|e| e.into_error())?.sync_all()
        })();
        if let Err(e) = res {
            let _ = std::fs::remove_file(&tmp);
            return Err(Error::io(out, e));
        }
        std::fs::rename(&tmp, out).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::io(out, e)
        })
    }
}

fn tmp_path(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".partial");
    out.with_file_name(name)
}

/// Numbers in attributes: Rust's shortest round-trip formatting, so reading the header back
/// gives exactly the f64 we used.
fn num(v: f64) -> String {
    format!("{v:?}")
}

/// ImageData with one point per cell centre: the `Piece`/`WholeExtent` and the geometry.
fn image_open(doc: &mut Doc, extent: [usize; 3], origin: [f64; 3], spacing: [f64; 3]) {
    let ext = format!(
        "0 {} 0 {} 0 {}",
        extent[0] - 1,
        extent[1] - 1,
        extent[2] - 1
    );
    let line = format!(
        "<ImageData WholeExtent=\"{ext}\" Origin=\"{} {} {}\" Spacing=\"{} {} {}\" Direction=\"1 0 0 0 1 0 0 0 1\">\n<Piece Extent=\"{ext}\">",
        num(origin[0]),
        num(origin[1]),
        num(origin[2]),
        num(spacing[0]),
        num(spacing[1]),
        num(spacing[2]),
    );
    doc.line(&line);
}

/// A wind field read from disk: its grid and `[nz][ny][nx][3]` f32 values, NaN kept.
pub struct WindVolume {
    pub grid: Grid3,
    pub data: Vec<f32>,
    /// Facts the user should know (assumed spacing).
    pub notes: Vec<String>,
    /// The note on NaN cells, if any: kept apart because a predicted field is NaN outside its
    /// corridor by design, and callers showing one leave it out.
    pub nan_note: Option<String>,
}

/// Read `path` (.npy (nz, ny, nx, 3)) and its sidecar. Unlike the planner's loader this keeps
/// NaN: a field predicted only on part of the city marks the rest NaN, and showing where that is
/// is part of the point of looking at it.
pub fn load_wind(path: &Path) -> Result<WindVolume> {
    // Estimate before reading: 8 bytes a value while converting from f64, then 4 for the f32
    // copy and 4 a cell for `speed` when writing.
    let header = npy::read_header(path)?;
    let values: u64 = header.shape.iter().map(|&s| s as u64).product();
    crate::memory::ensure_fits(
        &format!("exporting {}", path.display()),
        values
            .saturating_mul(12)
            .saturating_add(values.saturating_mul(4) / 3),
        "crop the field (fewer layers or a smaller area) before exporting",
    )?;
    // Empty shapes are refused by the reader.
    let arr = npy::read_vector_field(path, "a wind field")?;
    let s = &arr.shape;
    let mut notes = Vec::new();
    let sc = Sidecar::read_for(path)?;
    let (dx, dy, dz, origin) = match &sc {
        Some(sc) => {
            // Not `require_horizontal`: its fix suggests --cell, which `export --wind` lacks.
            let Some(dx) = sc.dx else {
                return Err(Error::bad_file(
                    &crate::io::sidecar::path_for(path),
                    "has no \"dx\" (horizontal cell size)",
                    "add \"dx\" (and \"dy\" if different) in metres, e.g. \"dx\": 4",
                ));
            };
            let dy = sc.dy.unwrap_or(dx);
            let dz = sc.dz.unwrap_or_else(|| {
                notes.push(format!(
                    "{}: sidecar has no \"dz\"; assuming {DEFAULT_DZ} m",
                    path.display()
                ));
                DEFAULT_DZ
            });
            let o = sc.origin.clone().unwrap_or_else(|| vec![0.0, 0.0, 0.0]);
            (dx, dy, dz, [o[0], o[1], o.get(2).copied().unwrap_or(0.0)])
        }
        None => {
            notes.push(format!(
                "{}: no sidecar {} found; assuming dx = dy = {DEFAULT_DX} m, dz = {DEFAULT_DZ} m, origin [0, 0, 0]",
                path.display(),
                crate::io::sidecar::path_for(path).display()
            ));
            (DEFAULT_DX, DEFAULT_DX, DEFAULT_DZ, [0.0; 3])
        }
    };
    let grid = Grid3 {
        nz: s[0],
        ny: s[1],
        nx: s[2],
        dx,
        dy,
        dz,
        origin,
    };
    let data: Vec<f32> = arr.data.into_iter().map(|v| v as f32).collect();
    let nan_cells = data
        .chunks_exact(3)
        .filter(|c| c.iter().any(|v| v.is_nan()))
        .count();
    let nan_note = (nan_cells > 0).then(|| {
        format!(
            "{}: {nan_cells} of {} cells are NaN (outside the predicted region); kept as NaN",
            path.display(),
            grid.len()
        )
    });
    Ok(WindVolume {
        grid,
        data,
        notes,
        nan_note,
    })
}

/// Write a wind field as ImageData with point data at the cell centres: Origin is the grid
/// origin plus half a cell, WholeExtent `0 nx-1 0 ny-1 0 nz-1`. Point data (not cell data) lets
/// ParaView interpolate, contour, glyph and trace streamlines directly. Arrays: `velocity`
/// (Float32 × 3, m/s) and `speed` (Float32, its magnitude; NaN where any component is NaN).
pub fn write_wind(out: &Path, grid: &Grid3, data: &[f32]) -> Result<()> {
    assert_eq!(data.len(), grid.len() * 3, "wind data matches its grid");
    let speed: Vec<f32> = data
        .chunks_exact(3)
        .map(|c| {
            let (u, v, w) = (c[0] as f64, c[1] as f64, c[2] as f64);
            (u * u + v * v + w * w).sqrt() as f32
        })
        .collect();
    let mut doc = Doc::new("ImageData");
    image_open(
        &mut doc,
        [grid.nx, grid.ny, grid.nz],
        grid.centre(0, 0, 0),
        [grid.dx, grid.dy, grid.dz],
    );
    doc.line("<PointData Scalars=\"speed\" Vectors=\"velocity\">");
    doc.array("velocity", 3, Values::F32(Cow::Borrowed(data)));
    doc.array("speed", 1, Values::F32(Cow::Owned(speed)));
    doc.line("</PointData>\n</Piece>\n</ImageData>");
    doc.write(out)
}

/// Write building occupancy as ImageData cell data: the points are the cell corners (Origin =
/// grid origin, WholeExtent `0 nx 0 ny 0 nz`), so each voxel is drawn as the box it occupies.
/// Array `occupancy` (UInt8, 1 = building, 0 = air).
pub fn write_occupancy(out: &Path, v: &Voxels) -> Result<()> {
    let g = &v.grid;
    let mut doc = Doc::new("ImageData");
    image_open(
        &mut doc,
        [g.nx + 1, g.ny + 1, g.nz + 1],
        g.origin,
        [g.dx, g.dy, g.dz],
    );
    doc.line("<CellData Scalars=\"occupancy\">");
    doc.array(
        "occupancy",
        1,
        Values::U8(v.solid.iter().map(|&s| u8::from(s != 0)).collect()),
    );
    doc.line("</CellData>\n</Piece>\n</ImageData>");
    doc.write(out)
}

/// Exposed voxel faces of the buildings as PolyData quads: every face between a solid voxel and
/// air or the domain's sides and top. Faces on the ground (k = 0, bottom) are left out because
/// nobody sees them. Corner points are shared through a lattice index, so neighbouring quads are
/// connected and ParaView's normals and edges look right.
pub fn write_surfaces(out: &Path, v: &Voxels) -> Result<()> {
    let g = &v.grid;
    let (nx, ny, nz) = (g.nx, g.ny, g.nz);
    let solid = |k: isize, j: isize, i: isize| -> bool {
        if k < 0 || j < 0 || i < 0 || k >= nz as isize || j >= ny as isize || i >= nx as isize {
            return false;
        }
        v.solid[g.idx(k as usize, j as usize, i as usize)] != 0
    };
    // Lattice corner (k, j, i) in 0..=n → point index, assigned on first use.
    let corner_id = |k: usize, j: usize, i: usize| (k * (ny + 1) + j) * (nx + 1) + i;
    let mut point_of: std::collections::HashMap<usize, i64> = std::collections::HashMap::new();
    let mut points: Vec<f64> = Vec::new();
    let mut conn: Vec<i64> = Vec::new();
    let mut push_corner = |k: usize, j: usize, i: usize, conn: &mut Vec<i64>| {
        let id = *point_of.entry(corner_id(k, j, i)).or_insert_with(|| {
            points.extend_from_slice(&[
                g.origin[0] + i as f64 * g.dx,
                g.origin[1] + j as f64 * g.dy,
                g.origin[2] + k as f64 * g.dz,
            ]);
            (points.len() / 3 - 1) as i64
        });
        conn.push(id);
    };
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if v.solid[g.idx(k, j, i)] == 0 {
                    continue;
                }
                let (ki, ji, ii) = (k as isize, j as isize, i as isize);
                // Each face's corners, counter-clockwise seen from outside (outward normal).
                let mut faces: Vec<[(usize, usize, usize); 4]> = Vec::new();
                if !solid(ki, ji, ii - 1) {
                    faces.push([(k, j, i), (k + 1, j, i), (k + 1, j + 1, i), (k, j + 1, i)]);
                }
                if !solid(ki, ji, ii + 1) {
                    let i1 = i + 1;
                    faces.push([
                        (k, j, i1),
                        (k, j + 1, i1),
                        (k + 1, j + 1, i1),
                        (k + 1, j, i1),
                    ]);
                }
                if !solid(ki, ji - 1, ii) {
                    faces.push([(k, j, i), (k, j, i + 1), (k + 1, j, i + 1), (k + 1, j, i)]);
                }
                if !solid(ki, ji + 1, ii) {
                    let j1 = j + 1;
                    faces.push([
                        (k, j1, i),
                        (k + 1, j1, i),
                        (k + 1, j1, i + 1),
                        (k, j1, i + 1),
                    ]);
                }
                if k > 0 && !solid(ki - 1, ji, ii) {
                    faces.push([(k, j, i), (k, j + 1, i), (k, j + 1, i + 1), (k, j, i + 1)]);
                }
                if !solid(ki + 1, ji, ii) {
                    let k1 = k + 1;
                    faces.push([
                        (k1, j, i),
                        (k1, j, i + 1),
                        (k1, j + 1, i + 1),
                        (k1, j + 1, i),
                    ]);
                }
                for f in faces {
                    for (a, b, c) in f {
                        push_corner(a, b, c, &mut conn);
                    }
                }
            }
        }
    }
    let n_quads = conn.len() / 4;
    let offsets: Vec<i64> = (1..=n_quads as i64).map(|q| 4 * q).collect();
    let mut doc = Doc::new("PolyData");
    doc.line("<PolyData>");
    doc.line(&format!(
        "<Piece NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{n_quads}\">",
        points.len() / 3
    ));
    doc.line("<Points>");
    doc.array("Points", 3, Values::F64(points));
    doc.line("</Points>\n<Polys>");
    doc.array("connectivity", 1, Values::I64(conn));
    doc.array("offsets", 1, Values::I64(offsets));
    doc.line("</Polys>\n</Piece>\n</PolyData>");
    doc.write(out)
}

/// One trajectory node of plan.json (docs/plan-format.md); `acc` and the other keys are not
/// exported.
#[derive(Debug, Clone, Deserialize)]
pub struct PlanNode {
    pub t: f64,
    pub pos: [f64; 3],
    pub vel: [f64; 3],
    pub airspeed: f64,
    pub power_w: f64,
}

#[derive(Deserialize)]
struct PlanFile {
    format: Option<String>,
    nodes: Vec<PlanNode>,
}

/// Read the nodes of a plan.json written by `geowind plan --out`.
pub fn load_plan(path: &Path) -> Result<Vec<PlanNode>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let fix = "give a plan written by `geowind plan --out plan.json` (docs/plan-format.md)";
    let p: PlanFile = serde_json::from_str(&text)
        .map_err(|e| Error::bad_file(path, format!("is not a readable plan ({e})"), fix))?;
    match p.format.as_deref() {
        Some("geowind-plan/1") => {}
        Some(f) => {
            return Err(Error::bad_file(
                path,
                format!("has format \"{f}\"; this version reads \"geowind-plan/1\""),
                fix,
            ));
        }
        None => {
            return Err(Error::bad_file(
                path,
                "has no \"format\" tag; a plan says \"format\": \"geowind-plan/1\"",
                fix,
            ));
        }
    }
    if p.nodes.is_empty() {
        return Err(Error::bad_file(path, "has no trajectory nodes", fix));
    }
    Ok(p.nodes)
}

/// Write trajectories as PolyData, one polyline (a VTK "line" cell) per plan, in the order
/// given. Point data per node: `time` (s), `speed` (ground speed ‖vel‖, m/s), `airspeed` (m/s),
/// `power` (W), `velocity` (m/s × 3). Cell data: `plan` (index of the plan, 0-based), so
/// ParaView can colour or threshold the lines apart.
pub fn write_plans(out: &Path, plans: &[Vec<PlanNode>]) -> Result<()> {
    let n_points: usize = plans.iter().map(|p| p.len()).sum();
    let nodes = || plans.iter().flatten();
    let points: Vec<f64> = nodes().flat_map(|n| n.pos).collect();
    let offsets: Vec<i64> = plans
        .iter()
        .scan(0i64, |acc, p| {
            *acc += p.len() as i64;
            Some(*acc)
        })
        .collect();
    let mut doc = Doc::new("PolyData");
    doc.line("<PolyData>");
    doc.line(&format!(
        "<Piece NumberOfPoints=\"{n_points}\" NumberOfVerts=\"0\" NumberOfLines=\"{}\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">",
        plans.len()
    ));
    doc.line("<PointData Scalars=\"power\" Vectors=\"velocity\">");
    doc.array("time", 1, Values::F64(nodes().map(|n| n.t).collect()));
    doc.array(
        "speed",
        1,
        Values::F64(
            nodes()
                .map(|n| n.vel.iter().map(|v| v * v).sum::<f64>().sqrt())
                .collect(),
        ),
    );
    doc.array(
        "airspeed",
        1,
        Values::F64(nodes().map(|n| n.airspeed).collect()),
    );
    doc.array(
        "power",
        1,
        Values::F64(nodes().map(|n| n.power_w).collect()),
    );
    doc.array(
        "velocity",
        3,
        Values::F64(nodes().flat_map(|n| n.vel).collect()),
    );
    doc.line("</PointData>\n<CellData Scalars=\"plan\">");
    doc.array("plan", 1, Values::I64((0..plans.len() as i64).collect()));
    doc.line("</CellData>\n<Points>");
    doc.array("Points", 3, Values::F64(points));
    doc.line("</Points>\n<Lines>");
    doc.array(
        "connectivity",
        1,
        Values::I64((0..n_points as i64).collect()),
    );
    doc.array("offsets", 1, Values::I64(offsets));
    doc.line("</Lines>\n</Piece>\n</PolyData>");
    doc.write(out)
}
