//! The JSON sidecar `F.json` beside `F.npy` (DESIGN.md §1): grid spacing, origin, and for fields
//! the wind, the source and the settings that made them. Unknown keys are kept, so tools that
//! add their own metadata do not lose it when geowind rewrites a file.

use crate::error::{Error, Result};
use crate::wind::Wind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Sidecar {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dx: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dy: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dz: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub origin: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind: Option<Wind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Everything else (solver settings, georeference, provenance).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// `F.npy` → `F.json`.
pub fn path_for(npy: &Path) -> PathBuf {
    npy.with_extension("json")
}

/// The background wind recorded in the sidecar of the field `npy` when it differs from `wind`
/// (speed to 1e-6 m/s, direction to 1e-6° modulo 360); `None` when they agree or the field has
/// no sidecar or records no wind (a field from another tool).
pub fn recorded_wind_differs(npy: &Path, wind: &Wind) -> Result<Option<Wind>> {
    let Some(w) = Sidecar::read_for(npy)?.and_then(|sc| sc.wind) else {
        return Ok(None);
    };
    let turn = (w.dir_deg - wind.dir_deg).rem_euclid(360.0);
    let same = (w.speed - wind.speed).abs() <= 1e-6 && turn.min(360.0 - turn) <= 1e-6;
    Ok((!same).then_some(w))
}

/// An error for a reference field (`flag` names it) whose sidecar says it was computed for
/// another background wind than `--wind`: scoring against it would compare two different
/// flows.
pub fn require_field_wind(flag: &str, npy: &Path, wind: &Wind) -> Result<()> {
    match recorded_wind_differs(npy, wind)? {
        None => Ok(()),
        Some(w) => Err(Error::bad_file(
            npy,
            format!(
                "was computed for {} m/s from {}° (its sidecar) but --wind is {},{}",
                w.speed, w.dir_deg, wind.speed, wind.dir_deg
            ),
            format!(
                "give {flag} a field computed at --wind {},{} (geowind cfd --city CITY --wind {},{}), \
                 or set --wind {},{} to match this one",
                wind.speed, wind.dir_deg, wind.speed, wind.dir_deg, w.speed, w.dir_deg
            ),
        )),
    }
}

/// The range of cell sizes accepted anywhere (metres): a millimetre (finer than any wind-tunnel
/// grid at model scale) to ten kilometres. Outside it a spacing is a unit mix-up (degrees,
/// kilometres) or garbage, and cell counts derived from it overflow.
pub const MIN_CELL_M: f64 = 1e-3;
pub const MAX_CELL_M: f64 = 1e4;

/// Whether `v` is a cell size in [`MIN_CELL_M`, `MAX_CELL_M`] metres.
pub fn plausible_cell_m(v: f64) -> bool {
    v.is_finite() && (MIN_CELL_M..=MAX_CELL_M).contains(&v)
}

impl Sidecar {
    /// Read the sidecar of `npy` if it exists; `Ok(None)` when there is none.
    pub fn read_for(npy: &Path) -> Result<Option<Sidecar>> {
        let p = path_for(npy);
        if !p.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let sc: Sidecar = serde_json::from_str(&text).map_err(|e| {
            Error::bad_file(
                &p,
                format!("is not a valid sidecar ({e})"),
                "write a JSON object such as {\"dx\":4,\"dy\":4,\"dz\":1.5,\"origin\":[0,0,0]}",
            )
        })?;
        sc.validate(&p)?;
        Ok(Some(sc))
    }

    fn validate(&self, p: &Path) -> Result<()> {
        for (name, v) in [("dx", self.dx), ("dy", self.dy), ("dz", self.dz)] {
            if let Some(v) = v
                && !plausible_cell_m(v)
            {
                return Err(Error::bad_file(
                    p,
                    format!(
                        "spacing \"{name}\" is {}; it must be a cell size in metres between {MIN_CELL_M} and {MAX_CELL_M}",
                        crate::error::show_number(v)
                    ),
                    format!("set \"{name}\" to the cell size in metres, e.g. 4"),
                ));
            }
        }
        if let Some(o) = &self.origin
            && (o.len() < 2 || o.len() > 3 || o.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::bad_file(
                p,
                format!("\"origin\" is {o:?}; it must be [x, y] or [x, y, z] in metres"),
                "set \"origin\" to the south-west ground corner, e.g. [0, 0, 0]",
            ));
        }
        Ok(())
    }

    /// Horizontal spacing, requiring it to be present. A sidecar that exists but omits spacing
    /// is an error: silently assuming 4 m could scale a city by the wrong factor.
    pub fn require_horizontal(&self, p: &Path) -> Result<(f64, f64)> {
        match (self.dx, self.dy) {
            (Some(dx), Some(dy)) => Ok((dx, dy)),
            (Some(dx), None) => Ok((dx, dx)),
            _ => Err(Error::bad_file(
                &path_for(p),
                "has no \"dx\" (horizontal cell size)",
                "add \"dx\" (and \"dy\" if different) in metres, or pass --cell",
            )),
        }
    }

    pub fn write_for(&self, npy: &Path) -> Result<()> {
        let p = path_for(npy);
        let text = serde_json::to_string_pretty(self).expect("sidecar serializes");
        std::fs::write(&p, text + "\n").map_err(|e| Error::io(&p, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_with_sidecar(dir: &Path, name: &str, sidecar: Option<&str>) -> PathBuf {
        let npy = dir.join(name);
        if let Some(text) = sidecar {
            std::fs::write(path_for(&npy), text).unwrap();
        }
        npy
    }

    #[test]
    fn recorded_wind_is_compared_modulo_a_full_turn() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let west = Wind::parse("--wind", "4,270").unwrap();
        let north = Wind::parse("--wind", "4,0").unwrap();
        let at = |s| field_with_sidecar(d, s, None);
        let rec = |name, w: &str| {
            field_with_sidecar(d, name, Some(&format!("{{\"dx\":4,\"wind\":{w}}}")))
        };
        // Agreeing winds, a direction a full turn away, and fields that record no wind.
        assert!(
            recorded_wind_differs(&rec("a.npy", r#"{"speed":4,"dir_deg":270}"#), &west)
                .unwrap()
                .is_none()
        );
        assert!(
            recorded_wind_differs(&rec("b.npy", r#"{"speed":4,"dir_deg":360}"#), &north)
                .unwrap()
                .is_none()
        );
        assert!(
            recorded_wind_differs(&at("none.npy"), &west)
                .unwrap()
                .is_none()
        );
        let plain = field_with_sidecar(d, "plain.npy", Some("{\"dx\":4}"));
        assert!(recorded_wind_differs(&plain, &west).unwrap().is_none());
        // Another direction or speed is reported, and refused where a reference is needed.
        let other = rec("c.npy", r#"{"speed":4,"dir_deg":225}"#);
        let w = recorded_wind_differs(&other, &west).unwrap().unwrap();
        assert_eq!((w.speed, w.dir_deg), (4.0, 225.0));
        let slow = rec("d.npy", r#"{"speed":2,"dir_deg":270}"#);
        assert!(recorded_wind_differs(&slow, &west).unwrap().is_some());
        let e = require_field_wind("--cfd", &other, &west)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.npy") && e.contains("225") && e.contains("fix:"),
            "{e}"
        );
        assert!(require_field_wind("--cfd", &plain, &west).is_ok());
    }
}
