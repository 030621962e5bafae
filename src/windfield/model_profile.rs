//! The trained height-only profile baseline as a planning wind: a model folder's
//! `profile.json` (written by `geowind dataset build`, docs/dataset.md).

use super::{Profile, ProfileWind};
use crate::error::{Error, Result};
use crate::wind::Wind;
use serde::Deserialize;
use serde_json::json;
use std::path::Path;

/// The profile planning wind: the model folder's `profile.json` table (the mean streamwise
/// profile of the training CFD at U_ref, docs/plan-format.md) when there is one, else the
/// power law of DESIGN.md §2; with a description for plan.json.
pub fn profile_from_model(model: &Path, wind: Wind) -> Result<(ProfileWind, serde_json::Value)> {
    let path = model.join("profile.json");
    if !path.is_file() {
        return Ok((
            ProfileWind::power_law(wind),
            json!({"source": "power-law", "alpha": crate::wind::PROFILE_ALPHA, "z_ref_m": crate::wind::Z_REF}),
        ));
    }
    #[derive(Deserialize)]
    struct ProfileFile {
        format: String,
        u_ref: f64,
        #[serde(default)]
        dir_ref: Option<f64>,
        z_m: Vec<f64>,
        u_over_uref: Vec<f64>,
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let bad = |problem: String| {
        Error::bad_file(
            &path,
            problem,
            "write it as {\"format\":\"geowind-profile/1\",\"u_ref\":4,\"dir_ref\":270,\"z_m\":[...],\"u_over_uref\":[...]} (docs/plan-format.md), or remove it to use the power law",
        )
    };
    let f: ProfileFile =
        serde_json::from_str(&text).map_err(|e| bad(format!("is not a profile file ({e})")))?;
    if f.format != "geowind-profile/1" {
        return Err(bad(format!("has format '{}'", f.format)));
    }
    if !(f.u_ref.is_finite() && f.u_ref > 0.0) {
        return Err(bad(format!("u_ref = {} is not a positive speed", f.u_ref)));
    }
    // u_over_uref is speed / u_ref: a table at reference speed 1 scaled by U.
    let table =
        Profile::table(f.z_m.clone(), f.u_over_uref.clone()).map_err(|e| bad(e.to_string()))?;
    let w = ProfileWind::table(wind, table, 1.0)?;
    Ok((
        w,
        json!({"source": "table", "file": path, "u_ref": f.u_ref, "dir_ref": f.dir_ref, "points": f.z_m.len()}),
    ))
}
