//! A plan.json (docs/plan-format.md) as other tools read trajectories: CSV for spreadsheets and
//! scripts, a GeoJSON LineString for GIS, and a QGroundControl `.plan` mission for ground
//! stations. Also the plan reader the renderer shares.

use crate::city::import::LocalTangentPlane;
use crate::error::{Error, Result};
use crate::io::sidecar::Sidecar;
use serde::Deserialize;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// One trajectory node of plan.json.
#[derive(Debug, Clone, Deserialize)]
pub struct Node {
    pub t: f64,
    pub pos: [f64; 3],
    pub vel: [f64; 3],
    /// ‖v − w_p(x)‖ under the planning wind, m/s.
    pub airspeed: f64,
    /// Rotor power under the planning wind, W.
    pub power_w: f64,
}

/// The parts of a plan.json that rendering and export use.
#[derive(Debug, Clone)]
pub struct PlanDoc {
    pub path: PathBuf,
    /// Planning wind: `agnostic`, `profile`, `field`, … (the legend label).
    pub method: String,
    /// The `--city` path the plan was made for, as written in the plan.
    pub city: Option<PathBuf>,
    pub start: [f64; 3],
    pub goal: [f64; 3],
    pub feasible: Option<bool>,
    pub wh_per_km: Option<f64>,
    pub nodes: Vec<Node>,
}

#[derive(Deserialize)]
struct RawPlan {
    format: Option<String>,
    method: Option<String>,
    city: Option<String>,
    start: Option<[f64; 3]>,
    goal: Option<[f64; 3]>,
    feasible: Option<bool>,
    wh_per_km: Option<f64>,
    nodes: Vec<Node>,
}

const PLAN_FIX: &str =
    "give a plan written by `geowind plan --out plan.json` (docs/plan-format.md)";

impl PlanDoc {
    /// Read and check a plan.json: format tag, at least two nodes, finite numbers.
    pub fn load(path: &Path) -> Result<PlanDoc> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                Error::bad_file(path, "does not exist", PLAN_FIX)
            } else {
                Error::io(path, e)
            }
        })?;
        let v: Value = serde_json::from_str(&text)
            .map_err(|e| Error::bad_file(path, format!("is not valid JSON ({e})"), PLAN_FIX))?;
        Self::from_value(path, v)
    }

    /// Check and convert an in-memory plan document (as `geowind plan` builds it).
    pub fn from_value(path: &Path, v: Value) -> Result<PlanDoc> {
        let raw: RawPlan = serde_json::from_value(v).map_err(|e| {
            Error::bad_file(path, format!("is not a readable plan ({e})"), PLAN_FIX)
        })?;
        match raw.format.as_deref() {
            Some("geowind-plan/1") => {}
            Some(f) => {
                return Err(Error::bad_file(
                    path,
                    format!("has format \"{f}\"; this version reads \"geowind-plan/1\""),
                    PLAN_FIX,
                ));
            }
            None => {
                return Err(Error::bad_file(
                    path,
                    "has no \"format\" tag; a plan says \"format\": \"geowind-plan/1\"",
                    PLAN_FIX,
                ));
            }
        }
        if raw.nodes.len() < 2 {
            return Err(Error::bad_file(
                path,
                format!(
                    "has {} trajectory node(s); a trajectory needs at least 2",
                    raw.nodes.len()
                ),
                PLAN_FIX,
            ));
        }
        for (i, n) in raw.nodes.iter().enumerate() {
            let all = [n.t, n.airspeed, n.power_w]
                .into_iter()
                .chain(n.pos)
                .chain(n.vel);
            if all.into_iter().any(|x| !x.is_finite()) {
                return Err(Error::bad_file(
                    path,
                    format!("node {i} has a non-finite value"),
                    PLAN_FIX,
                ));
            }
        }
        let first = raw.nodes[0].pos;
        let last = raw.nodes[raw.nodes.len() - 1].pos;
        Ok(PlanDoc {
            path: path.to_path_buf(),
            method: raw.method.unwrap_or_else(|| "unknown".into()),
            city: raw.city.map(PathBuf::from),
            start: raw.start.unwrap_or(first),
            goal: raw.goal.unwrap_or(last),
            feasible: raw.feasible,
            wh_per_km: raw.wh_per_km,
            nodes: raw.nodes,
        })
    }

    /// Cumulative 3D distance along the node polyline, m (0 at the first node).
    pub fn along_track(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(self.nodes.len());
        let mut acc = 0.0;
        for (i, n) in self.nodes.iter().enumerate() {
            if i > 0 {
                let p = self.nodes[i - 1].pos;
                acc += ((n.pos[0] - p[0]).powi(2)
                    + (n.pos[1] - p[1]).powi(2)
                    + (n.pos[2] - p[2]).powi(2))
                .sqrt();
            }
            s.push(acc);
        }
        s
    }
}

/// Ground speed ‖v‖ of a node, m/s.
pub fn ground_speed(n: &Node) -> f64 {
    (n.vel[0].powi(2) + n.vel[1].powi(2) + n.vel[2].powi(2)).sqrt()
}

/// How the city frame relates to the Earth, read from the city's sidecar.
#[derive(Debug, Clone)]
pub enum Georef {
    /// WGS84 lon/lat (degrees) of the city frame's (0, 0), from `geowind city import`.
    LonLat { lon0: f64, lat0: f64 },
    /// Projected metres as the input had them, with the CRS name when the input gave one.
    Projected { crs: Option<String> },
    /// No georeference (synthetic city, hand-made height map, or the city could not be found).
    Local { why: String },
}

/// Georeference of the city a plan was made for: `city` if given, else the plan's `city`.
pub fn georef_of(plan: &PlanDoc, city: Option<&Path>) -> Result<Georef> {
    let Some(city) = city.map(Path::to_path_buf).or_else(|| plan.city.clone()) else {
        return Ok(Georef::Local {
            why: "the plan names no city".into(),
        });
    };
    if !city.exists() {
        return Ok(Georef::Local {
            why: format!(
                "the plan's city {} was not found (pass --city)",
                city.display()
            ),
        });
    }
    let Some(sc) = Sidecar::read_for(&city)? else {
        return Ok(Georef::Local {
            why: format!("the city {} has no sidecar", city.display()),
        });
    };
    if let Some(o) = sc.extra.get("lonlat_origin") {
        let pair = o
            .as_array()
            .filter(|a| a.len() == 2)
            .and_then(|a| Some([a[0].as_f64()?, a[1].as_f64()?]));
        return match pair {
            Some([lon0, lat0]) if lon0.abs() <= 180.0 && lat0.abs() < 90.0 => {
                Ok(Georef::LonLat { lon0, lat0 })
            }
            _ => Err(Error::bad_file(
                &crate::io::sidecar::path_for(&city),
                format!("\"lonlat_origin\" is {o}; it must be [longitude, latitude] in degrees"),
                "re-import the city with `geowind city import`, or fix lonlat_origin",
            )),
        };
    }
    if let Some(crs) = sc.extra.get("crs").and_then(Value::as_str) {
        return Ok(Georef::Projected {
            crs: Some(crs.to_string()),
        });
    }
    Ok(Georef::Local {
        why: format!(
            "the city {} has no georeference (no \"lonlat_origin\" in its sidecar)",
            city.display()
        ),
    })
}

/// Inverse of [`LocalTangentPlane::east_north`]: the WGS84 (lon, lat) in degrees, on the
/// ellipsoid, whose east–north offsets from (lon0, lat0) are (e, n) metres. Newton's method
/// on the forward map with a finite-difference Jacobian, started from the spherical
/// approximation; at city scale it converges to well below a millimetre in 3 steps.
pub fn lonlat_of(lon0: f64, lat0: f64, e: f64, n: f64) -> [f64; 2] {
    let ltp = LocalTangentPlane::new(lon0, lat0);
    const R: f64 = 6_371_000.0;
    let mut ll = [
        lon0 + (e / (R * lat0.to_radians().cos())).to_degrees(),
        lat0 + (n / R).to_degrees(),
    ];
    let h = 1e-6; // degrees, ≈ 0.1 m
    for _ in 0..8 {
        let f = ltp.east_north(ll[0], ll[1]);
        let r = [e - f[0], n - f[1]];
        if r[0].abs() < 1e-7 && r[1].abs() < 1e-7 {
            break;
        }
        let fx = ltp.east_north(ll[0] + h, ll[1]);
        let fy = ltp.east_north(ll[0], ll[1] + h);
        let j = [
            [(fx[0] - f[0]) / h, (fy[0] - f[0]) / h],
            [(fx[1] - f[1]) / h, (fy[1] - f[1]) / h],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        ll[0] += (j[1][1] * r[0] - j[0][1] * r[1]) / det;
        ll[1] += (-j[1][0] * r[0] + j[0][0] * r[1]) / det;
    }
    ll
}

/// CSV, one row per node: `t,x,y,z,vx,vy,vz,airspeed,power` (s, m, m/s, W). Values are
/// written with Rust's shortest round-trip formatting, so reading them back gives the same f64.
pub fn to_csv(plan: &PlanDoc) -> String {
    let mut s = String::from("t,x,y,z,vx,vy,vz,airspeed,power\n");
    for n in &plan.nodes {
        let row: Vec<String> = [n.t]
            .into_iter()
            .chain(n.pos)
            .chain(n.vel)
            .chain([n.airspeed, n.power_w])
            .map(|v| format!("{v}"))
            .collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// GeoJSON FeatureCollection with one Feature: a LineString with 3D positions. With a lon/lat
/// georeference the positions are [lon, lat, z] (RFC 7946 WGS84; z metres above ground);
/// otherwise [x, y, z] in the city frame and `properties.coordinates` says so.
pub fn to_geojson(plan: &PlanDoc, g: &Georef) -> Value {
    let (coords, note): (Vec<Value>, Value) = match g {
        Georef::LonLat { lon0, lat0 } => (
            plan.nodes
                .iter()
                .map(|n| {
                    let ll = lonlat_of(*lon0, *lat0, n.pos[0], n.pos[1]);
                    json!([ll[0], ll[1], n.pos[2]])
                })
                .collect(),
            json!("WGS84 longitude, latitude (degrees); altitude in metres above ground"),
        ),
        Georef::Projected { crs } => (
            plan.nodes
                .iter()
                .map(|n| json!([n.pos[0], n.pos[1], n.pos[2]]))
                .collect(),
            json!(format!(
                "projected metres of the city's input CRS ({}), not WGS84; altitude in metres above ground",
                crs.as_deref().unwrap_or("unnamed")
            )),
        ),
        Georef::Local { why } => (
            plan.nodes
                .iter()
                .map(|n| json!([n.pos[0], n.pos[1], n.pos[2]]))
                .collect(),
            json!(format!(
                "local city-frame metres (x east, y north, z up above ground), not WGS84: {why}"
            )),
        ),
    };
    let mut props = json!({
        "method": plan.method,
        "coordinates": note,
        "t": plan.nodes.iter().map(|n| n.t).collect::<Vec<_>>(),
        "ground_speed_ms": plan.nodes.iter().map(ground_speed).collect::<Vec<_>>(),
        "airspeed_ms": plan.nodes.iter().map(|n| n.airspeed).collect::<Vec<_>>(),
        "power_w": plan.nodes.iter().map(|n| n.power_w).collect::<Vec<_>>(),
        "source": plan.path.display().to_string(),
    });
    if let Some(w) = plan.wh_per_km {
        props["wh_per_km"] = json!(w);
    }
    if let Georef::Projected { crs: Some(c) } = g {
        props["crs"] = json!(c);
    }
    json!({
        "type": "FeatureCollection",
        "features": [{
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": props,
        }],
    })
}

/// MAV_CMD_NAV_WAYPOINT (MAVLink common.xml).
pub const MAV_CMD_NAV_WAYPOINT: u32 = 16;
/// MAV_CMD_DO_CHANGE_SPEED.
pub const MAV_CMD_DO_CHANGE_SPEED: u32 = 178;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT: lat/lon, altitude relative to home.
pub const MAV_FRAME_GLOBAL_RELATIVE_ALT: u32 = 3;
/// MAV_FRAME_MISSION: for commands without a position.
pub const MAV_FRAME_MISSION: u32 = 2;

/// A QGroundControl `.plan` (JSON, fileType "Plan", version 1; mission version 2), following
/// QGC's developer guide "Plan File Format". Home is the start's ground point; one
/// MAV_CMD_NAV_WAYPOINT (frame GLOBAL_RELATIVE_ALT, altitude = node z above ground) per node,
/// and before a waypoint a MAV_CMD_DO_CHANGE_SPEED (ground speed) whenever the ground speed
/// flown toward it differs from the last commanded one by more than `speed_step` m/s.
/// Only for a lon/lat georeference: a mission in made-up coordinates could fly anywhere.
pub fn to_qgc(plan: &PlanDoc, g: &Georef, speed_step: f64) -> std::result::Result<Value, String> {
    let (lon0, lat0) = match g {
        Georef::LonLat { lon0, lat0 } => (*lon0, *lat0),
        Georef::Projected { crs } => {
            return Err(format!(
                "the city's coordinates are projected metres ({}), not lon/lat; a QGroundControl mission needs WGS84 positions",
                crs.as_deref().unwrap_or("unnamed CRS")
            ));
        }
        Georef::Local { why } => return Err(why.clone()),
    };
    let ll = |p: [f64; 3]| lonlat_of(lon0, lat0, p[0], p[1]);
    let nodes = &plan.nodes;
    // Ground speed flown on the segment into node i: its length over Δt.
    let seg_speed = |i: usize| -> f64 {
        let (a, b) = (nodes[i - 1].pos, nodes[i].pos);
        let d = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
        let dt = nodes[i].t - nodes[i - 1].t;
        if dt > 0.0 { d / dt } else { 0.0 }
    };
    let mut items = Vec::new();
    let mut id = 1;
    let mut push = |items: &mut Vec<Value>, command: u32, frame: u32, params: [Value; 7]| {
        let mut it = json!({
            "type": "SimpleItem",
            "autoContinue": true,
            "command": command,
            "doJumpId": id,
            "frame": frame,
            "params": params,
        });
        if command == MAV_CMD_NAV_WAYPOINT {
            it["AMSLAltAboveTerrain"] = Value::Null;
            it["Altitude"] = it["params"][6].clone();
            it["AltitudeMode"] = json!(1); // relative to home
        }
        items.push(it);
        id += 1;
    };
    let mut commanded: Option<f64> = None;
    for (i, n) in nodes.iter().enumerate() {
        if i > 0 {
            let v = seg_speed(i);
            if commanded.is_none_or(|c| (v - c).abs() > speed_step) {
                // param1 speed type 1 = ground speed; param2 m/s; param3 throttle −1 = no change.
                push(
                    &mut items,
                    MAV_CMD_DO_CHANGE_SPEED,
                    MAV_FRAME_MISSION,
                    [
                        json!(1),
                        json!(v),
                        json!(-1),
                        json!(0),
                        json!(0),
                        json!(0),
                        json!(0),
                    ],
                );
                commanded = Some(v);
            }
        }
        let p = ll(n.pos);
        push(
            &mut items,
            MAV_CMD_NAV_WAYPOINT,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [
                json!(0),
                json!(0),
                json!(0),
                Value::Null,
                json!(p[1]),
                json!(p[0]),
                json!(n.pos[2]),
            ],
        );
    }
    let home = ll(plan.start);
    let cruise = nodes.iter().map(ground_speed).fold(0.0, f64::max);
    Ok(json!({
        "fileType": "Plan",
        "version": 1,
        "groundStation": "geowind",
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": cruise,
            "hoverSpeed": cruise,
            "plannedHomePosition": [home[1], home[0], 0.0],
            "items": items,
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_tangent_plane_round_trips() {
        let (lon0, lat0) = (13.41, 52.54);
        let ltp = LocalTangentPlane::new(lon0, lat0);
        for (e, n) in [
            (0.0, 0.0),
            (500.0, -300.0),
            (-1200.0, 900.0),
            (3000.0, 3000.0),
        ] {
            let ll = lonlat_of(lon0, lat0, e, n);
            let back = ltp.east_north(ll[0], ll[1]);
            assert!(
                (back[0] - e).abs() < 1e-6 && (back[1] - n).abs() < 1e-6,
                "{back:?}"
            );
        }
        // 1 km north is about 1/111.2 degree of latitude at 52.5° N (meridian arc, WGS84).
        let ll = lonlat_of(lon0, lat0, 0.0, 1000.0);
        assert!((ll[1] - lat0 - 1000.0 / 111_263.0).abs() < 2e-5, "{ll:?}");
    }
}
