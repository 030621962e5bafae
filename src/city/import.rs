//! Real cities from GeoJSON building footprints: `geowind city import`.
//!
//! Polygon and MultiPolygon features (with holes) become footprints; each gets a roof height from
//! its properties (below); footprints are rasterized onto the city grid by cell-centre coverage,
//! overlaps taking the maximum. Coordinates in WGS84 longitude/latitude (RFC 7946, the GeoJSON
//! default) are converted to a local east–north metric frame about the data's centre, and the
//! georeference is recorded in the sidecar; coordinates in projected metres (a legacy `crs`
//! member, or values outside the lon/lat range) are taken as they are.

use super::HeightMap;
use super::footprint::{Building, P, rasterize, rasterize_with};
use crate::error::{Error, Result};
use serde_json::Value;
use std::path::Path;

/// Metres per storey when a height comes from a level count.
pub const METRES_PER_LEVEL: f64 = 3.0;

/// Where a footprint's height came from, for the import report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeightSource {
    /// `height` or `building:height`.
    Height,
    /// `building:levels` or `levels` × 3 m.
    Levels,
    /// Neither present or parseable: the default.
    Default,
}

/// Import settings.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Horizontal cell size, metres.
    pub cell: f64,
    /// Roof height for footprints with neither a height nor a level count, metres.
    pub default_height: f64,
    /// Open ground added around the footprints' bounding box, metres.
    pub margin: f64,
}

/// What an import found.
#[derive(Debug, Clone, Default)]
pub struct ImportReport {
    pub footprints: usize,
    pub from_height: usize,
    pub from_levels: usize,
    pub from_default: usize,
    /// Features skipped because they are not polygons (points, lines) or are degenerate.
    pub skipped: usize,
    pub lonlat: bool,
    /// Longitude/latitude of the local frame's origin (0, 0), when the input was lon/lat.
    pub lonlat_origin: Option<[f64; 2]>,
    /// The projected coordinate system named by the file, when not lon/lat.
    pub crs: Option<String>,
    pub min_height: f64,
    pub max_height: f64,
}

/// Parse a height such as `12`, `"12"`, `"12.5 m"`, `"12,5"` or `"40 ft"` into metres.
pub fn parse_height(v: &Value) -> Option<f64> {
    let h = match v {
        Value::Number(n) => n.as_f64()?,
        Value::String(s) => {
            let t = s.trim().to_ascii_lowercase().replace(',', ".");
            let (num, factor) = if let Some(x) = t.strip_suffix("ft") {
                (x, 0.3048)
            } else if let Some(x) = t.strip_suffix('\'') {
                (x, 0.3048)
            } else if let Some(x) = t
                .strip_suffix("meters")
                .or_else(|| t.strip_suffix("metres"))
            {
                (x, 1.0)
            } else if let Some(x) = t.strip_suffix('m') {
                (x, 1.0)
            } else {
                (t.as_str(), 1.0)
            };
            num.trim().parse::<f64>().ok()? * factor
        }
        _ => return None,
    };
    (h.is_finite() && h > 0.0).then_some(h)
}

fn parse_levels(v: &Value) -> Option<f64> {
    let l = match v {
        Value::Number(n) => n.as_f64()?,
        Value::String(s) => s.trim().replace(',', ".").parse::<f64>().ok()?,
        _ => return None,
    };
    (l.is_finite() && l > 0.0).then_some(l)
}

/// Roof height of a feature from its properties, and where it came from.
pub fn height_of(props: &Value, default_height: f64) -> (f64, HeightSource) {
    for key in ["height", "building:height"] {
        if let Some(h) = props.get(key).and_then(parse_height) {
            return (h, HeightSource::Height);
        }
    }
    for key in ["building:levels", "levels"] {
        if let Some(l) = props.get(key).and_then(parse_levels) {
            return (l * METRES_PER_LEVEL, HeightSource::Levels);
        }
    }
    (default_height, HeightSource::Default)
}

/// WGS84 lon/lat (degrees) → local east–north metres on the tangent plane at (lon0, lat0):
/// geodetic → ECEF → ENU (e.g. Hofmann-Wellenhof et al., *GNSS*, §10.2), on the ground (h = 0).
pub struct LocalTangentPlane {
    origin_ecef: [f64; 3],
    lon0: f64,
    lat0: f64,
}

impl LocalTangentPlane {
    const A: f64 = 6_378_137.0; // WGS84 semi-major axis, m
    const F: f64 = 1.0 / 298.257_223_563; // WGS84 flattening

    fn ecef(lon: f64, lat: f64) -> [f64; 3] {
        let e2 = Self::F * (2.0 - Self::F);
        let (sl, cl) = lat.to_radians().sin_cos();
        let (so, co) = lon.to_radians().sin_cos();
        let n = Self::A / (1.0 - e2 * sl * sl).sqrt();
        [n * cl * co, n * cl * so, n * (1.0 - e2) * sl]
    }

    pub fn new(lon0: f64, lat0: f64) -> Self {
        LocalTangentPlane {
            origin_ecef: Self::ecef(lon0, lat0),
            lon0: lon0.to_radians(),
            lat0: lat0.to_radians(),
        }
    }

    /// East and north offsets (m) of (lon, lat) from the origin.
    pub fn east_north(&self, lon: f64, lat: f64) -> P {
        let p = Self::ecef(lon, lat);
        let d = [
            p[0] - self.origin_ecef[0],
            p[1] - self.origin_ecef[1],
            p[2] - self.origin_ecef[2],
        ];
        let (sl, cl) = self.lat0.sin_cos();
        let (so, co) = self.lon0.sin_cos();
        [
            -so * d[0] + co * d[1],
            -sl * co * d[0] - sl * so * d[1] + cl * d[2],
        ]
    }
}

/// One feature's polygons as rings of raw coordinates.
fn polygons_of(geom: &Value) -> Option<Vec<Vec<Vec<P>>>> {
    let ring = |r: &Value| -> Option<Vec<P>> {
        let pts: Option<Vec<P>> = r
            .as_array()?
            .iter()
            .map(|c| {
                let c = c.as_array()?;
                Some([c.first()?.as_f64()?, c.get(1)?.as_f64()?])
            })
            .collect();
        let mut pts = pts?;
        // GeoJSON rings repeat the first point at the end; the rasterizer closes rings itself.
        if pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
        }
        (pts.len() >= 3).then_some(pts)
    };
    let polygon = |p: &Value| -> Option<Vec<Vec<P>>> {
        let rings: Vec<Vec<P>> = p.as_array()?.iter().filter_map(ring).collect();
        (!rings.is_empty()).then_some(rings)
    };
    match geom.get("type")?.as_str()? {
        "Polygon" => Some(vec![polygon(geom.get("coordinates")?)?]),
        "MultiPolygon" => {
            let ps: Vec<_> = geom
                .get("coordinates")?
                .as_array()?
                .iter()
                .filter_map(polygon)
                .collect();
            (!ps.is_empty()).then_some(ps)
        }
        _ => None,
    }
}

/// What an import read, by format.
#[derive(Debug, Clone)]
pub enum Imported {
    GeoJson(ImportReport),
    CityJson(CityJsonReport),
}

/// Read a GeoJSON FeatureCollection or a CityJSON file (told apart by its `"type"`).
pub fn import_file(path: &Path, opt: &ImportOptions) -> Result<(HeightMap, Imported)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| {
        Error::bad_file(
            path,
            format!("is not valid JSON ({e})"),
            "give building footprints as a GeoJSON FeatureCollection, or a CityJSON file",
        )
    })?;
    if doc.get("type").and_then(Value::as_str) == Some("CityJSON") {
        let (hm, r) = import_cityjson(&doc, path, opt)?;
        Ok((hm, Imported::CityJson(r)))
    } else {
        let (hm, r) = import_geojson(&doc, path, opt)?;
        Ok((hm, Imported::GeoJson(r)))
    }
}

/// A GeoJSON FeatureCollection of building footprints as a height map.
pub fn import_geojson(
    doc: &Value,
    path: &Path,
    opt: &ImportOptions,
) -> Result<(HeightMap, ImportReport)> {
    let features = doc
        .get("features")
        .and_then(Value::as_array)
        .ok_or_else(|| {
            Error::bad_file(
                path,
                "has no \"features\" array; it is not a GeoJSON FeatureCollection",
                "export the footprints as a GeoJSON FeatureCollection",
            )
        })?;
    let mut report = ImportReport::default();
    let mut raw: Vec<(Vec<Vec<P>>, f64)> = Vec::new();
    for f in features {
        let Some(polys) = f.get("geometry").and_then(polygons_of) else {
            report.skipped += 1;
            continue;
        };
        let props = f.get("properties").cloned().unwrap_or(Value::Null);
        let (h, src) = height_of(&props, opt.default_height);
        match src {
            HeightSource::Height => report.from_height += 1,
            HeightSource::Levels => report.from_levels += 1,
            HeightSource::Default => report.from_default += 1,
        }
        report.footprints += 1;
        for p in polys {
            raw.push((p, h));
        }
    }
    if raw.is_empty() {
        return Err(Error::bad_file(
            path,
            format!(
                "has no Polygon or MultiPolygon features ({} features skipped)",
                report.skipped
            ),
            "give building footprints as polygons",
        ));
    }
    let all = || raw.iter().flat_map(|(p, _)| p.iter().flatten());
    // A legacy `crs` member names the coordinate system; CRS84 and EPSG:4326 are lon/lat.
    let crs_name = doc
        .pointer("/crs/properties/name")
        .and_then(Value::as_str)
        .map(str::to_string);
    let crs_is_lonlat = crs_name.as_deref().is_none_or(|n| {
        let n = n.to_ascii_uppercase();
        n.ends_with("CRS84") || n.ends_with(":4326") || n.ends_with("::4326")
    });
    let in_range = all().all(|c| c[0].abs() <= 180.0 && c[1].abs() <= 90.0);
    report.lonlat = crs_is_lonlat && in_range;
    if !report.lonlat {
        report.crs = crs_name.clone();
    }
    let buildings: Vec<Building> = if report.lonlat {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for c in all() {
            lo = [lo[0].min(c[0]), lo[1].min(c[1])];
            hi = [hi[0].max(c[0]), hi[1].max(c[1])];
        }
        let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        report.lonlat_origin = Some(centre);
        let ltp = LocalTangentPlane::new(centre[0], centre[1]);
        raw.iter()
            .map(|(rings, h)| Building {
                rings: rings
                    .iter()
                    .map(|r| r.iter().map(|c| ltp.east_north(c[0], c[1])).collect())
                    .collect(),
                height: *h as f32,
            })
            .collect()
    } else {
        raw.iter()
            .map(|(rings, h)| Building {
                rings: rings.clone(),
                height: *h as f32,
            })
            .collect()
    };
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for c in buildings.iter().flat_map(|b| b.rings.iter().flatten()) {
        lo = [lo[0].min(c[0]), lo[1].min(c[1])];
        hi = [hi[0].max(c[0]), hi[1].max(c[1])];
    }
    let mut hm = grid_for(lo, hi, opt, path)?;
    rasterize(&buildings, &mut hm);
    let heights = buildings.iter().map(|b| b.height as f64);
    report.min_height = heights.clone().fold(f64::INFINITY, f64::min);
    report.max_height = heights.fold(0.0, f64::max);
    Ok((hm, report))
}

/// Grid origin and size covering `lo..hi` plus a margin, snapped to whole cells.
fn grid_for(lo: P, hi: P, opt: &ImportOptions, path: &Path) -> Result<HeightMap> {
    let origin = [
        ((lo[0] - opt.margin) / opt.cell).floor() * opt.cell,
        ((lo[1] - opt.margin) / opt.cell).floor() * opt.cell,
    ];
    let nx = (((hi[0] + opt.margin) - origin[0]) / opt.cell)
        .ceil()
        .max(1.0) as usize;
    let ny = (((hi[1] + opt.margin) - origin[1]) / opt.cell)
        .ceil()
        .max(1.0) as usize;
    if (nx as u64) * (ny as u64) > 400_000_000 {
        return Err(Error::bad_file(
            path,
            format!(
                "spans {:.0} m × {:.0} m: {nx} × {ny} cells is too many",
                hi[0] - lo[0],
                hi[1] - lo[1]
            ),
            "check the coordinates are metres or lon/lat, or use larger cells (--cell)",
        ));
    }
    crate::memory::ensure_fits(
        &format!("a {nx}×{ny} height map from {}", path.display()),
        (nx as u64) * (ny as u64) * 4,
        "use larger cells (--cell) or crop the input",
    )?;
    let mut hm = HeightMap::new(nx, ny, opt.cell, opt.cell);
    hm.origin = origin;
    Ok(hm)
}

/// What a CityJSON import found.
#[derive(Debug, Clone, Default)]
pub struct CityJsonReport {
    pub buildings: usize,
    pub roof_surfaces: usize,
    /// Buildings without RoofSurface semantics, extruded from their footprint to their top.
    pub extruded: usize,
    pub crs: Option<String>,
    pub max_height: f64,
}

/// A surface's semantic type in CityJSON 0.x (`[[{"type": …}, …]]` per shell) or ≥ 1.0
/// (`{"surfaces": […], "values": [[index, …]]}`).
fn surface_types(geom: &Value, shells: usize) -> Vec<Vec<Option<String>>> {
    let sem = geom.get("semantics");
    let name = |v: &Value| v.get("type").and_then(Value::as_str).map(str::to_string);
    let mut out = vec![Vec::new(); shells];
    match sem {
        Some(Value::Array(per_shell)) => {
            for (s, shell) in per_shell.iter().enumerate().take(shells) {
                out[s] = shell
                    .as_array()
                    .map_or(vec![], |v| v.iter().map(name).collect());
            }
        }
        Some(obj @ Value::Object(_)) => {
            let surfaces = obj.get("surfaces").and_then(Value::as_array);
            let values = obj.get("values").and_then(Value::as_array);
            if let (Some(surfaces), Some(values)) = (surfaces, values) {
                for (s, shell) in values.iter().enumerate().take(shells) {
                    out[s] = shell.as_array().map_or(vec![], |v| {
                        v.iter()
                            .map(|i| {
                                i.as_u64()
                                    .and_then(|i| surfaces.get(i as usize))
                                    .and_then(name)
                            })
                            .collect()
                    });
                }
            }
        }
        _ => {}
    }
    out
}

/// Read LoD1/LoD2 building solids from CityJSON into a roof-height map: every roof surface is
/// rasterized with the height of its plane at each cell centre, above the building's lowest
/// (ground) vertex; buildings without roof semantics are extruded from their footprint to
/// their highest vertex. Coordinates are taken as metres (a projected CRS, as CityJSON uses).
pub fn import_cityjson(
    doc: &Value,
    path: &Path,
    opt: &ImportOptions,
) -> Result<(HeightMap, CityJsonReport)> {
    let bad = |what: &str| {
        Error::bad_file(
            path,
            format!("is not CityJSON: {what}"),
            "give a CityJSON file (CityObjects, vertices)",
        )
    };
    let objects = doc
        .get("CityObjects")
        .and_then(Value::as_object)
        .ok_or_else(|| bad("no CityObjects"))?;
    let scale = doc.pointer("/transform/scale").and_then(Value::as_array);
    let translate = doc
        .pointer("/transform/translate")
        .and_then(Value::as_array);
    let tr = |a: Option<&Vec<Value>>, d: f64| -> [f64; 3] {
        let g = |k: usize| {
            a.and_then(|v| v.get(k))
                .and_then(Value::as_f64)
                .unwrap_or(d)
        };
        [g(0), g(1), g(2)]
    };
    let (sc, tl) = (tr(scale, 1.0), tr(translate, 0.0));
    let verts: Vec<[f64; 3]> = doc
        .get("vertices")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("no vertices"))?
        .iter()
        .map(|v| {
            let c = v.as_array()?;
            let g = |k: usize| c.get(k).and_then(Value::as_f64);
            Some([
                g(0)? * sc[0] + tl[0],
                g(1)? * sc[1] + tl[1],
                g(2)? * sc[2] + tl[2],
            ])
        })
        .collect::<Option<_>>()
        .ok_or_else(|| bad("a vertex is not three numbers"))?;
    let ring_of = |r: &Value| -> Option<Vec<[f64; 3]>> {
        r.as_array()?
            .iter()
            .map(|i| verts.get(i.as_u64()? as usize).copied())
            .collect()
    };
    // (rings in 3D, ground z, is roof) per surface, and footprints for roofless buildings.
    struct Surface {
        rings: Vec<Vec<[f64; 3]>>,
        base: f64,
        top: f64,
        roof: bool,
    }
    let mut surfaces = Vec::new();
    let mut report = CityJsonReport {
        crs: doc
            .pointer("/metadata/crs/epsg")
            .map(|e| format!("EPSG:{e}"))
            .or_else(|| {
                doc.pointer("/metadata/referenceSystem")
                    .and_then(Value::as_str)
                    .map(str::to_string)
            }),
        ..Default::default()
    };
    for obj in objects.values() {
        let ty = obj.get("type").and_then(Value::as_str).unwrap_or("");
        if !ty.starts_with("Building") {
            continue;
        }
        let Some(geoms) = obj.get("geometry").and_then(Value::as_array) else {
            continue;
        };
        // The most detailed geometry of the object.
        let Some(geom) = geoms.iter().max_by(|a, b| {
            let lod = |g: &Value| {
                g.get("lod")
                    .and_then(|l| l.as_f64().or_else(|| l.as_str()?.parse().ok()))
                    .unwrap_or(0.0)
            };
            lod(a).total_cmp(&lod(b))
        }) else {
            continue;
        };
        let shells: Vec<&Value> = match geom.get("type").and_then(Value::as_str) {
            Some("Solid") => geom
                .get("boundaries")
                .and_then(Value::as_array)
                .map_or(vec![], |v| v.iter().collect()),
            Some("MultiSurface") | Some("CompositeSurface") => {
                geom.get("boundaries").into_iter().collect()
            }
            _ => continue,
        };
        let types = surface_types(geom, shells.len());
        let mut polys: Vec<(Vec<Vec<[f64; 3]>>, bool)> = Vec::new();
        for (s, shell) in shells.iter().enumerate() {
            for (f, face) in shell.as_array().into_iter().flatten().enumerate() {
                let rings: Option<Vec<_>> = face
                    .as_array()
                    .map(|r| r.iter().filter_map(ring_of).collect());
                let Some(rings) = rings.filter(|r: &Vec<Vec<[f64; 3]>>| !r.is_empty()) else {
                    continue;
                };
                let roof = types
                    .get(s)
                    .and_then(|t| t.get(f))
                    .and_then(|t| t.as_deref())
                    == Some("RoofSurface");
                polys.push((rings, roof));
            }
        }
        let zs = polys
            .iter()
            .flat_map(|(r, _)| r.iter().flatten().map(|p| p[2]));
        let base = zs.clone().fold(f64::INFINITY, f64::min);
        let top = zs.fold(f64::NEG_INFINITY, f64::max);
        if !base.is_finite() {
            continue;
        }
        report.buildings += 1;
        let has_roof = polys.iter().any(|(_, r)| *r);
        if !has_roof {
            report.extruded += 1;
        }
        for (rings, roof) in polys {
            // Without roof semantics every face is projected and extruded to the top.
            if roof || !has_roof {
                surfaces.push(Surface {
                    rings,
                    base,
                    top,
                    roof,
                });
            }
        }
    }
    if surfaces.is_empty() {
        return Err(bad("no Building objects with surfaces"));
    }
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in surfaces.iter().flat_map(|s| s.rings.iter().flatten()) {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    let mut hm = grid_for(lo, hi, opt, path)?;
    for s in &surfaces {
        let flat: Vec<Vec<P>> = s
            .rings
            .iter()
            .map(|r| r.iter().map(|p| [p[0], p[1]]).collect())
            .collect();
        if s.roof {
            // Plane through the outer ring by Newell's method; skip near-vertical faces.
            let r = &s.rings[0];
            let mut n = [0.0f64; 3];
            let mut c = [0.0f64; 3];
            for k in 0..r.len() {
                let (a, b) = (r[k], r[(k + 1) % r.len()]);
                n[0] += (a[1] - b[1]) * (a[2] + b[2]);
                n[1] += (a[2] - b[2]) * (a[0] + b[0]);
                n[2] += (a[0] - b[0]) * (a[1] + b[1]);
                for d in 0..3 {
                    c[d] += a[d] / r.len() as f64;
                }
            }
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len == 0.0 || n[2].abs() < 0.05 * len {
                continue;
            }
            report.roof_surfaces += 1;
            let (base, top) = (s.base, s.top);
            rasterize_with(&flat, &mut hm, |x, y| {
                let z = c[2] - (n[0] * (x - c[0]) + n[1] * (y - c[1])) / n[2];
                (z.clamp(base, top) - base) as f32
            });
        } else {
            let h = (s.top - s.base) as f32;
            rasterize_with(&flat, &mut hm, |_, _| h);
        }
    }
    report.max_height = hm.max_height() as f64;
    Ok((hm, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn heights_from_strings_and_levels() {
        assert_eq!(parse_height(&json!("12 m")), Some(12.0));
        assert_eq!(parse_height(&json!("12,5")), Some(12.5));
        assert_eq!(parse_height(&json!(7)), Some(7.0));
        assert!((parse_height(&json!("40 ft")).unwrap() - 12.192).abs() < 1e-9);
        assert_eq!(parse_height(&json!("tall")), None);
        assert_eq!(parse_height(&json!(-3)), None);
        let (h, s) = height_of(&json!({"building:levels": "4"}), 9.0);
        assert_eq!((h, s), (12.0, HeightSource::Levels));
        let (h, s) = height_of(&json!({"height": "bad", "levels": 2}), 9.0);
        assert_eq!((h, s), (6.0, HeightSource::Levels));
        let (h, s) = height_of(&json!({"type": "school"}), 9.0);
        assert_eq!((h, s), (9.0, HeightSource::Default));
    }

    #[test]
    fn tangent_plane_distances() {
        // One millidegree of latitude at 52.5° N is 111.26 m on WGS84 (meridian arc).
        let ltp = LocalTangentPlane::new(13.4, 52.5);
        let n = ltp.east_north(13.4, 52.501);
        assert!((n[1] - 111.26).abs() < 0.05 && n[0].abs() < 1e-6, "{n:?}");
        // One millidegree of longitude: 111.32 cos(52.5°) ≈ 67.9 m.
        let e = ltp.east_north(13.401, 52.5);
        assert!((e[0] - 67.91).abs() < 0.05, "{e:?}");
    }
}
