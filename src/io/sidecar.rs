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
                && !(v.is_finite() && v > 0.0)
            {
                return Err(Error::bad_file(
                    p,
                    format!("spacing \"{name}\" is {v}; it must be a positive number of metres"),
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
