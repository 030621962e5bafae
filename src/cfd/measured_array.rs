//! The EPA wind-tunnel array of Brown, Lawson, DeCroix & Lee (2000): 7 rows × 11 columns of
//! cubes H = 150 mm, spaced H apart in both directions, in a neutral boundary layer
//! (U_H ≈ 2.8 m/s), mean U, V, W from a pulsed-wire anemometer. Run end to end like AIJ
//! Case A (`measured_case`): read the cubes from the shapefile, run the CFD with the measured
//! approach profile at X = −500 mm, sample the time mean at the measurement points, score it
//! (VDI 3783-9 hit rate by component and by traverse kind) and write `results.json` and the
//! figures. CLI: `geowind cfd-validate measured --case epa`.
//!
//! The data's frame is ours: X along the wind from the array's leading edge, Y across it from
//! the centreline (through the middle column), Z up, all in mm. We run at full scale with
//! 1 H = `h_m` metres and the speeds as measured.

use super::measured::{
    Block, CaseRun, CaseSettings, CentredField, Extent, ScoredValue, log_law_z0, q_json,
    run_or_reuse,
};
use super::measured_case::{HIT_D, HIT_GOAL, HIT_W};
use super::measured_figures::{Axes, Panel, Series, panels, scatter};
use super::profile::InflowProfile;
use crate::error::{Error, Result};
use crate::wind::Wind;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Cube side of the experiment, mm.
pub const H_LAB_MM: f64 = 150.0;
/// Roughness length of the array's smooth cubes and floor over H: the z₀ / H of the smooth
/// channel wall fitted in the Martinuzzi case (0.0025 m at H = 25 m). The approach flow's own
/// log-law fit (z₀ = 4.7 mm in the tunnel, 0.03 H) belongs to the upstream roughness blocks;
/// on the roofs it would be a 40 times larger wall stress at this grid.
pub const SMOOTH_Z0_OVER_H: f64 = 1e-4;

/// The approach-flow station X, mm: the inflow of the simulation.
pub const INFLOW_X_MM: f64 = -500.0;

/// A traverse of the distribution: vertical (z varies at fixed X, Y) or lateral (y varies
/// at fixed X, Z).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Traverse {
    Vertical,
    Lateral,
}

/// One measured mean value, mm and m/s, with σ/|mean| where the file gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct Reading {
    pub traverse: Traverse,
    pub pos_mm: [f64; 3],
    /// 0 U (along X), 1 V (along Y), 2 W (up).
    pub comp: usize,
    pub mean: f64,
    pub rms: f64,
}

fn number_after(line: &str, key: &str) -> Option<f64> {
    let at = line.find(key)?;
    let rest = line[at + key.len()..].trim_start();
    let token: String = rest
        .chars()
        .take_while(|c| c.is_ascii_digit() || matches!(c, '.' | '-' | '+'))
        .collect();
    token.parse().ok()
}

/// Parse one of `3DU.txt`, `3DV.txt`, `3DW.txt`: blocks separated by `****` lines, each with
/// a header naming the traverse (`,VERT,` or `,LAT,`) and its fixed coordinates (`X=…, Y=…`
/// for vertical, `X=…, Z=…` for lateral traverses), a column line starting with `z` or `y`,
/// then rows `coordinate mean rms rms/mean …`. NUL and CR bytes of the distribution are
/// ignored. Blocks whose header and column disagree are skipped and counted.
pub fn parse_readings(
    text: &str,
    comp: usize,
) -> std::result::Result<(Vec<Reading>, usize), String> {
    let clean: String = text.chars().filter(|&c| c != '\0' && c != '\r').collect();
    let mut out = Vec::new();
    let mut skipped = 0;
    for block in clean.split("****").skip(1) {
        let lines: Vec<&str> = block.lines().collect();
        let Some(kind_line) = lines.iter().position(|l| l.contains("3-D ARRAY")) else {
            continue;
        };
        let traverse = if lines[kind_line].contains(",VERT,") {
            Traverse::Vertical
        } else if lines[kind_line].contains(",LAT,") {
            Traverse::Lateral
        } else {
            skipped += 1;
            continue;
        };
        let Some(head) = lines[kind_line + 1..].iter().find(|l| l.contains("X=")) else {
            skipped += 1;
            continue;
        };
        // The fixed coordinates follow the line's last "X=": "X=-500, Y=0" or "X=225, Z=15".
        let tail = head.rsplit_once("X=").map_or("", |p| p.1);
        let x = number_after(tail, "");
        let (y_fixed, z_fixed) = (number_after(tail, "Y="), number_after(tail, "Z="));
        let Some(col) = lines.iter().position(|l| {
            let t = l.trim_start();
            t.starts_with("z ") || t.starts_with("y ")
        }) else {
            skipped += 1;
            continue;
        };
        let varies_z = lines[col].trim_start().starts_with('z');
        let fixed = match (traverse, varies_z, x, y_fixed, z_fixed) {
            (Traverse::Vertical, true, Some(x), Some(y), _) => Some((x, y)),
            (Traverse::Lateral, false, Some(x), _, Some(z)) => Some((x, z)),
            _ => None,
        };
        let Some((x, other)) = fixed else {
            skipped += 1;
            continue;
        };
        for l in &lines[col + 1..] {
            let v: Vec<f64> = l
                .split_whitespace()
                .map_while(|t| t.parse::<f64>().ok())
                .collect();
            if v.len() < 3 || !v[..3].iter().all(|a| a.is_finite()) {
                continue;
            }
            let pos_mm = if varies_z {
                [x, other, v[0]]
            } else {
                [x, v[0], other]
            };
            out.push(Reading {
                traverse,
                pos_mm,
                comp,
                mean: v[1],
                rms: v[2],
            });
        }
    }
    if out.is_empty() {
        return Err("has no readable measurement blocks".into());
    }
    Ok((out, skipped))
}

/// Average repeated readings of the same component at the same point and traverse kind.
pub fn merge_repeats(readings: &[Reading]) -> Vec<Reading> {
    let key = |r: &Reading| {
        let q = r.pos_mm.map(|v| (v * 10.0).round() as i64);
        (r.traverse, r.comp, q)
    };
    let mut groups: BTreeMap<_, (Reading, usize)> = BTreeMap::new();
    for r in readings {
        groups
            .entry(key(r))
            .and_modify(|(acc, n)| {
                acc.mean += r.mean;
                acc.rms += r.rms;
                *n += 1;
            })
            .or_insert((r.clone(), 1));
    }
    groups
        .into_values()
        .map(|(mut r, n)| {
            r.mean /= n as f64;
            r.rms /= n as f64;
            r
        })
        .collect()
}

/// Footprints of polygon records in an ESRI shapefile (`.shp`, shape type 5): each record's
/// bounding box [x0, y0, x1, y1] in the file's units. Layout after the ESRI Shapefile
/// Technical Description (1998): a 100-byte header, then records of a big-endian
/// (number, length in 16-bit words) header and little-endian content whose first fields
/// are the shape type and the box.
pub fn shapefile_boxes(bytes: &[u8]) -> std::result::Result<Vec<[f64; 4]>, String> {
    let be = |o: usize| -> std::result::Result<i32, String> {
        bytes
            .get(o..o + 4)
            .map(|b| i32::from_be_bytes(b.try_into().unwrap()))
            .ok_or_else(|| format!("ends inside a record header at byte {o}"))
    };
    if bytes.len() < 100 || be(0)? != 9994 {
        return Err("is not an ESRI shapefile (no file code 9994)".into());
    }
    let le_f64 = |o: usize| f64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
    let mut boxes = Vec::new();
    let mut off = 100;
    while off + 8 <= bytes.len() {
        let words = be(off + 4)?;
        let len = usize::try_from(words).map_err(|_| "negative record length".to_string())? * 2;
        let c = off + 8;
        if c + len > bytes.len() || len < 4 {
            return Err(format!("record at byte {off} runs past the end"));
        }
        let shape = i32::from_le_bytes(bytes[c..c + 4].try_into().unwrap());
        match shape {
            0 => {}
            5 | 15 | 25 if len >= 36 => boxes.push([
                le_f64(c + 4),
                le_f64(c + 12),
                le_f64(c + 20),
                le_f64(c + 28),
            ]),
            s => {
                return Err(format!(
                    "record at byte {off} has shape type {s}, not a polygon"
                ));
            }
        }
        off = c + len;
    }
    if boxes.is_empty() {
        return Err("has no polygons".into());
    }
    Ok(boxes)
}

/// The measured data: cube footprints (mm), readings and the approach flow (mm, m/s).
pub struct ArrayData {
    pub cubes_mm: Vec<[f64; 4]>,
    pub readings: Vec<Reading>,
    pub inflow: InflowProfile,
    /// Approach-flow readings left out of the inflow table (σ_u > |U|).
    pub inflow_dropped: usize,
    /// Blocks of the files skipped because their header and columns disagree.
    pub skipped_blocks: usize,
}

/// Load `7x11array.shp` (cm) and the `3DU/V/W.txt` tables, from `dir` or its
/// `BROWN2000/2.raw_data/` (the distribution's zip unpacked in place).
pub fn load_array(dir: &Path) -> Result<ArrayData> {
    let shp = dir.join("7x11array.shp");
    let raw = [dir.to_path_buf(), dir.join("BROWN2000/2.raw_data")]
        .into_iter()
        .find(|d| d.join("3DU.txt").is_file());
    let hint = "give a folder holding 7x11array.shp and the tables of BROWN2000.zip unpacked \
                in it, e.g. mkdir D && cp ../shared/data/validation/epa-7x11-array/7x11array.* D \
                && unzip -q ../shared/data/validation/epa-7x11-array/BROWN2000.zip -d D";
    if !shp.is_file() {
        return Err(Error::bad_arg(
            "--data",
            format!("{} has no 7x11array.shp", dir.display()),
            hint,
        ));
    }
    let Some(raw) = raw else {
        return Err(Error::bad_arg(
            "--data",
            format!(
                "{} has no 3DU.txt (nor BROWN2000/2.raw_data/3DU.txt)",
                dir.display()
            ),
            hint,
        ));
    };
    let bytes = std::fs::read(&shp).map_err(|e| Error::io(&shp, e))?;
    let cubes_mm: Vec<[f64; 4]> = shapefile_boxes(&bytes)
        .map_err(|why| Error::bad_file(&shp, why, "give the array's polygon shapefile"))?
        .into_iter()
        .map(|b| b.map(|v| 10.0 * v))
        .collect();
    let mut readings = Vec::new();
    let mut skipped_blocks = 0;
    for (comp, name) in ["3DU.txt", "3DV.txt", "3DW.txt"].iter().enumerate() {
        let p = raw.join(name);
        let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
        let (r, s) = parse_readings(&String::from_utf8_lossy(&bytes), comp).map_err(|why| {
            Error::bad_file(&p, why, "give the distribution's 3DU/3DV/3DW.txt tables")
        })?;
        readings.extend(r);
        skipped_blocks += s;
    }
    let readings = merge_repeats(&readings);
    let mut inflow: Vec<&Reading> = readings
        .iter()
        .filter(|r| {
            r.comp == 0
                && r.traverse == Traverse::Vertical
                && r.pos_mm[0] == INFLOW_X_MM
                && r.pos_mm[1] == 0.0
        })
        .collect();
    // Readings with σ_u > |U| (the 15 mm point: 12 % of its samples negative, in the wake of
    // the upstream roughness blocks) are not a mean profile to impose; they are left out.
    let inflow_all = inflow.len();
    inflow.retain(|r| r.rms <= r.mean.abs());
    let inflow_dropped = inflow_all - inflow.len();
    inflow.sort_by(|a, b| a.pos_mm[2].total_cmp(&b.pos_mm[2]));
    let p = raw.join("3DU.txt");
    if inflow.len() < 2 {
        return Err(Error::bad_file(
            &p,
            "has no vertical U profile at X = -500 mm, Y = 0 (the approach flow)",
            "give the distribution's 3DU.txt",
        ));
    }
    let z = inflow.iter().map(|r| r.pos_mm[2]).collect();
    let u: Vec<f64> = inflow.iter().map(|r| r.mean).collect();
    let ti = inflow
        .iter()
        .map(|r| r.rms / r.mean.abs().max(1e-9))
        .collect();
    let mut inflow = InflowProfile::new(z, u, Some(ti))
        .map_err(|e| Error::bad_file(&p, e.to_string(), "give the distribution's 3DU.txt"))?;
    // Cross intensities for a three-component inflow: σ_v, σ_w of the approach station's V
    // and W profiles, moved onto the U heights.
    let sigma = |comp: usize| -> Option<Vec<f64>> {
        let mut rows: Vec<(f64, f64)> = readings
            .iter()
            .filter(|r| {
                r.comp == comp
                    && r.traverse == Traverse::Vertical
                    && r.pos_mm[0] == INFLOW_X_MM
                    && r.pos_mm[1] == 0.0
            })
            .map(|r| (r.pos_mm[2], r.rms))
            .collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        (!rows.is_empty()).then(|| {
            let (zs, vs): (Vec<f64>, Vec<f64>) = rows.into_iter().unzip();
            InflowProfile::resample(&zs, &vs, &inflow.z)
        })
    };
    if let (Some(lat), Some(vert)) = (sigma(1), sigma(2)) {
        let u = inflow.u.clone();
        let by_u = |s: Vec<f64>| s.iter().zip(&u).map(|(s, u)| s / u).collect();
        inflow = inflow
            .with_cross_intensity(by_u(lat), by_u(vert))
            .map_err(|e| Error::bad_file(&p, e.to_string(), "give the distribution's tables"))?;
    }
    Ok(ArrayData {
        cubes_mm,
        readings,
        inflow,
        inflow_dropped,
        skipped_blocks,
    })
}

/// The array case's defaults: L = H = 15 m, 6 cells per H across and 8 up, domain X ∈
/// [−3.33 H, 22 H] from the array's leading edge (the inflow at X = −500 mm), Y ∈ ±12 H, up to
/// 8 H; smooth surfaces; averaging in windows of T/4 for 1–4 T after 1 T of spin-up.
pub fn array_defaults() -> CaseSettings {
    let extent = Extent {
        upstream: -INFLOW_X_MM / H_LAB_MM,
        downstream: 22.0,
        lateral: 12.0,
        top: 8.0,
    };
    // 8 cells per H across and 10 up: at 6 and 8 the street-canyon flow was too weak (U hit
    // rate 0.60); at this grid it meets the 0.66 goal (docs/cfd-validation.md, run I).
    CaseSettings {
        max_average_t: 4.0,
        ..CaseSettings::with_geometry(15.0, 8.0, 10.0, extent)
    }
}

const COMP_NAMES: [&str; 3] = ["U", "V", "W"];

fn traverse_name(t: Traverse) -> &'static str {
    match t {
        Traverse::Vertical => "vertical",
        Traverse::Lateral => "lateral",
    }
}

/// Run (or reuse) the case and write `results.json` and the PNGs under `out_dir`.
pub fn run_array(
    data: &ArrayData,
    st: &CaseSettings,
    out_dir: &Path,
    resume: bool,
    reuse: bool,
    progress: bool,
) -> Result<Value> {
    let h = st.length_m;
    let scale = h / H_LAB_MM;
    let (profile, amplitude) = st.inflow(&data.inflow, scale);
    let u_h = profile.speed_at(h);
    let wind = Wind {
        speed: u_h,
        dir_deg: 270.0,
    };
    let (dx, dz) = (h / st.cells_per_l, h / st.dz_cells_per_l);
    let blocks: Vec<Block> = data
        .cubes_mm
        .iter()
        .map(|b| Block {
            x: [b[0] * scale, b[2] * scale],
            y: [b[1] * scale, b[3] * scale],
            h,
        })
        .collect();
    let domain = super::measured::block_domain(h, st.extent, dx, dz, &blocks)?;
    let z0 = st.z0_m.unwrap_or(SMOOTH_Z0_OVER_H * h);
    // For the record: the approach flow's own roughness (not used on the array's surfaces).
    let z0_approach = log_law_z0(&profile, h);
    let field_path: PathBuf = out_dir.join("epa_cfd.npy");
    let t = domain.flow_through_s(&wind);
    let schedule = st.schedule(t);
    let solver = st.solver(z0, amplitude);
    let [nx, ny, nz] = domain.dims;
    eprintln!(
        "epa: {} cubes of H = {h} m, {nx} × {ny} × {nz} cells of {dx} × {dx} × {dz} m ({} cells \
         per H across, {} up), U_H = {u_h:.3} m/s, z0 = {z0:.4} m, flow-through {t:.1} s",
        blocks.len(),
        st.cells_per_l,
        st.dz_cells_per_l
    );
    let (run_sidecar, mean) = run_or_reuse(
        &CaseRun {
            label: "epa",
            source: "EPA 7 x 11 cube array, Brown et al. 2000 (cfd::measured_array)",
            domain: &domain,
            wind,
            profile: &profile,
            solver,
            schedule,
            field_path: &field_path,
        },
        resume,
        reuse,
        progress,
    )?;
    let field = CentredField::on(&domain, &mean);
    // Positions in H (mm / 150), velocities / U_H.
    let sample_h = |p: [f64; 3]| field.sample(p.map(|c| c * h)).map(|c| c / u_h);
    let inside_cube = |p: [f64; 3]| {
        data.cubes_mm
            .iter()
            .any(|b| p[2] < H_LAB_MM && p[0] > b[0] && p[0] < b[2] && p[1] > b[1] && p[1] < b[3])
    };
    let in_domain = |p: [f64; 3]| {
        let lo = domain.origin;
        (0..3).all(|a| {
            let v = p[a] * scale;
            v >= lo[a] && v <= lo[a] + domain.dims[a] as f64 * domain.spacing[a]
        })
    };
    let usable: Vec<&Reading> = data
        .readings
        .iter()
        .filter(|r| !inside_cube(r.pos_mm) && in_domain(r.pos_mm))
        .collect();
    let dropped = data.readings.len() - usable.len();
    let scored: Vec<(Traverse, ScoredValue)> = usable
        .iter()
        .map(|r| {
            let pos_h = r.pos_mm.map(|v| v / H_LAB_MM);
            let station = match r.traverse {
                Traverse::Vertical => format!("X={} Y={}", r.pos_mm[0], r.pos_mm[1]),
                Traverse::Lateral => format!("X={} Z={}", r.pos_mm[0], r.pos_mm[2]),
            };
            (
                r.traverse,
                ScoredValue {
                    station,
                    pos_h,
                    comp: r.comp,
                    obs: r.mean / u_h,
                    pred: sample_h(pos_h)[r.comp],
                },
            )
        })
        .collect();
    let inflow_x = INFLOW_X_MM / H_LAB_MM;
    let mut hits = serde_json::Map::new();
    for (comp, name) in COMP_NAMES.iter().enumerate() {
        let of = |f: &dyn Fn(&(Traverse, ScoredValue)) -> bool| -> Vec<&ScoredValue> {
            scored
                .iter()
                .filter(|s| s.1.comp == comp && s.1.pos_h[0] != inflow_x && f(s))
                .map(|s| &s.1)
                .collect()
        };
        let all = of(&|_| true);
        let vert = of(&|s| s.0 == Traverse::Vertical);
        let lat = of(&|s| s.0 == Traverse::Lateral);
        let within = of(&|s| s.1.pos_h[0] >= 0.0 && s.1.pos_h[0] <= 13.0);
        hits.insert(
            (*name).into(),
            json!({
                "all": q_json(&all, HIT_D, HIT_W),
                "all_W0.01": q_json(&all, HIT_D, 0.01),
                "vertical": q_json(&vert, HIT_D, HIT_W),
                "lateral": q_json(&lat, HIT_D, HIT_W),
                "within_array": q_json(&within, HIT_D, HIT_W),
            }),
        );
    }
    let figures = draw(&scored, &sample_h, out_dir)?;
    let q_u = hits["U"]["all"]["q"].as_f64().unwrap_or(f64::NAN);
    let mut settings = st.to_json(z0, t);
    settings["z0_approach_fit_m"] = json!(z0_approach);
    let results = json!({
        "case": "EPA wind tunnel: 7 x 11 array of cubes H, spaced H apart (Brown, Lawson, DeCroix & Lee 2000)",
        "scale": {"H_m": h, "U_H_m_s": u_h, "normalization": "velocities / U_H, the approach flow at z = H, X = -500 mm"},
        "grid": {"dims_xyz": domain.dims, "dx_m": dx, "dz_m": dz, "cells_per_H": st.cells_per_l, "cells_per_H_vertical": st.dz_cells_per_l, "extent_H": st.extent, "cells": domain.n_cells(), "x_origin": "leading edge of the array", "cubes": blocks.len()},
        "settings": settings,
        "hit_rate": {"definition": "VDI 3783 Part 9: |P-O|/|O| <= D or |P-O| <= W, on velocities normalized by U_H; repeated readings averaged; the inflow station X = -500 mm excluded", "D": HIT_D, "W": HIT_W, "goal_q": HIT_GOAL, "by_component": hits},
        "goal_met_U": q_u >= HIT_GOAL,
        "readings": {"total": data.readings.len(), "dropped_inside_cubes_or_outside_domain": dropped, "skipped_blocks": data.skipped_blocks, "inflow_readings_left_out_sigma_above_mean": data.inflow_dropped},
        "run": run_sidecar,
        "field": field_path.display().to_string(),
        "figures": figures,
        "points": scored.iter().map(|(t, s)| json!({"traverse": traverse_name(*t), "value": s})).collect::<Vec<_>>(),
    });
    let json_path = out_dir.join("results.json");
    let text =
        serde_json::to_string_pretty(&results).map_err(|e| Error::Numerical(e.to_string()))?;
    std::fs::write(&json_path, text).map_err(|e| Error::io(&json_path, e))?;
    Ok(results)
}

fn draw(
    scored: &[(Traverse, ScoredValue)],
    sample_h: &dyn Fn([f64; 3]) -> [f64; 3],
    out_dir: &Path,
) -> Result<Vec<String>> {
    let mut written = Vec::new();
    // Centreline vertical profiles of U: every station with at least 8 points, at most 24.
    let mut stations: BTreeMap<i64, Vec<&ScoredValue>> = BTreeMap::new();
    for (t, s) in scored {
        if *t == Traverse::Vertical && s.comp == 0 && s.pos_h[1] == 0.0 {
            stations
                .entry((s.pos_h[0] * H_LAB_MM).round() as i64)
                .or_default()
                .push(s);
        }
    }
    let mut chosen: Vec<(i64, Vec<&ScoredValue>)> =
        stations.into_iter().filter(|(_, v)| v.len() >= 8).collect();
    if chosen.len() > 24 {
        let step = chosen.len().div_ceil(24);
        chosen = chosen.into_iter().step_by(step).collect();
    }
    let zs: Vec<f64> = (1..=200).map(|i| 0.02 * i as f64).collect();
    let ps: Vec<Panel> = chosen
        .iter()
        .map(|(x_mm, pts)| {
            let x = *x_mm as f64 / H_LAB_MM;
            Panel {
                title: format!("X = {x_mm} mm ({x:.2} H)"),
                line: zs
                    .iter()
                    .map(|&z| (sample_h([x, 0.0, z])[0], z))
                    .filter(|p| p.0 != 0.0)
                    .collect(),
                dots: pts.iter().map(|s| (s.obs, s.pos_h[2])).collect(),
            }
        })
        .collect();
    let p = out_dir.join("epa_vertical_U.png");
    panels(
        &p,
        "EPA 7 × 11 array, centreline Y = 0: U / U_H (array from X = 0 to 13 H)",
        6,
        &Axes {
            x: (-0.6, 1.6),
            y: (0.0, 3.2),
            x_desc: "U / U_H".into(),
            y_desc: "z / H".into(),
        },
        &ps,
    )?;
    written.push(p.display().to_string());
    let series: Vec<Series> = COMP_NAMES
        .iter()
        .enumerate()
        .map(|(comp, label)| Series {
            label: label.to_string(),
            pairs: scored
                .iter()
                .filter(|s| s.1.comp == comp && s.1.pos_h[0] != INFLOW_X_MM / H_LAB_MM)
                .map(|s| (s.1.obs, s.1.pred))
                .collect(),
        })
        .collect();
    let p = out_dir.join("epa_scatter.png");
    scatter(
        &p,
        "EPA array: ours against measured / U_H (band: D = 0.25, W = 0.03)",
        (-0.6, 1.6),
        HIT_D,
        HIT_W,
        &series,
    )?;
    written.push(p.display().to_string());
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLOCKS: &str = "****\n3dpwau.004   CREATED ON 02/15/00\0\0\r\n 3 POINTS\n\n\
        LANL,3-D ARRAY,VERT,SPD=4m/s,TACH=420,X=0 AT LE OF BLDG\n\
        Y=0, PWA-FMF1,U-COMP,10s/s,120s,SPIRES,19mm ROUGHNESS BLOCK  X=-500, Y=0\n\n\
        \x20          z           U      u'&raw        u'/U\n\
        \x20         mm         m/s         m/s\n\n\
        \x20 .15000E+02  .18549E+00  .31941E+00  .17220E+01\n\
        \x20 .15000E+02  .20484E+00  .31646E+00  .15449E+01\n\
        \x20 .30000E+02  .14948E+01  .51868E+00  .34699E+00\n\
        \x20 .45000E+02  .18643E+01  .58693E+00  .31483E+00\n\
        \x20 .15000E+03  .28158E+01  .51200E+00  .18183E+00\n\n\
        ****\n3dpwau.102\n 1 POINTS\n\n\
        LANL,3-D ARRAY,LAT,SPD=4m/s,TACH=420,X=0 AT LE OF BLDG\n\
        PWA-FMF1,U-COMP,10s/s,120s,SPIRES,19mm ROUGHNESS BLOCK       X=225, Z=15\n\n\
        \x20          y           U      u'&raw        u'/U\n\
        \x20         mm         m/s         m/s\n\
        \x20-.75000E+02 -.84801E+00  .38265E+00  .45123E+00\n\
        ****\nx\n\nLANL,3-D ARRAY,LAT,SPD=4m/s\n\
        PWA-FMF1,U-COMP ROUGHNESS BLOCK        X=225, Y=0\n\
        \x20          z           U\n\
        \x20 .15000E+02 -.84801E+00  .38265E+00  .45123E+00\n";

    #[test]
    fn blocks_parse_with_their_fixed_coordinates_and_repeats_merge() {
        let (r, skipped) = parse_readings(BLOCKS, 0).unwrap();
        // The third block says LAT but varies z at a fixed Y: skipped.
        assert_eq!(skipped, 1);
        assert_eq!(r.len(), 6);
        assert_eq!(r[0].traverse, Traverse::Vertical);
        assert_eq!(r[0].pos_mm, [-500.0, 0.0, 15.0]);
        assert_eq!(r[5].traverse, Traverse::Lateral);
        assert_eq!(r[5].pos_mm, [225.0, -75.0, 15.0]);
        assert!((r[5].mean + 0.84801).abs() < 1e-12);
        let m = merge_repeats(&r);
        assert_eq!(m.len(), 5);
        let low = m.iter().find(|r| r.pos_mm == [-500.0, 0.0, 15.0]).unwrap();
        assert!((low.mean - 0.5 * (0.18549 + 0.20484)).abs() < 1e-12);
        assert!(parse_readings("nothing here", 0).is_err());
    }

    /// A shapefile written byte by byte after the specification: two square polygons.
    fn tiny_shapefile() -> Vec<u8> {
        let mut b = Vec::new();
        let square = |x0: f64, y0: f64, s: f64| -> Vec<u8> {
            let mut c = Vec::new();
            c.extend(5i32.to_le_bytes());
            for v in [x0, y0, x0 + s, y0 + s] {
                c.extend(v.to_le_bytes());
            }
            c.extend(1i32.to_le_bytes());
            c.extend(5i32.to_le_bytes());
            c.extend(0i32.to_le_bytes());
            for (x, y) in [
                (x0, y0),
                (x0, y0 + s),
                (x0 + s, y0 + s),
                (x0 + s, y0),
                (x0, y0),
            ] {
                c.extend(x.to_le_bytes());
                c.extend(y.to_le_bytes());
            }
            c
        };
        let recs = [square(0.0, -7.5, 15.0), square(30.0, -7.5, 15.0)];
        let total: usize = 100 + recs.iter().map(|r| 8 + r.len()).sum::<usize>();
        b.extend(9994i32.to_be_bytes());
        b.extend([0u8; 20]);
        b.extend(((total / 2) as i32).to_be_bytes());
        b.extend(1000i32.to_le_bytes());
        b.extend(5i32.to_le_bytes());
        b.extend([0u8; 64]);
        for (n, r) in recs.iter().enumerate() {
            b.extend(((n + 1) as i32).to_be_bytes());
            b.extend(((r.len() / 2) as i32).to_be_bytes());
            b.extend(r);
        }
        b
    }

    #[test]
    fn shapefile_boxes_are_read_and_damage_is_reported() {
        let b = tiny_shapefile();
        let boxes = shapefile_boxes(&b).unwrap();
        assert_eq!(boxes, vec![[0.0, -7.5, 15.0, 7.5], [30.0, -7.5, 45.0, 7.5]]);
        assert!(
            shapefile_boxes(&b[..150])
                .unwrap_err()
                .contains("past the end")
        );
        assert!(shapefile_boxes(&[0u8; 120]).unwrap_err().contains("9994"));
    }

    #[test]
    fn a_tiny_array_run_loads_the_folder_and_scores_every_reading() {
        let dir = std::env::temp_dir().join(format!("geowind_epa_{}", std::process::id()));
        let out = dir.join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(dir.join("7x11array.shp"), tiny_shapefile()).unwrap();
        std::fs::write(dir.join("3DU.txt"), BLOCKS).unwrap();
        for f in ["3DV.txt", "3DW.txt"] {
            std::fs::write(dir.join(f), BLOCKS.replace("U-COMP", "X-COMP")).unwrap();
        }
        let data = load_array(&dir).unwrap();
        // Shapefile in cm, cubes in mm.
        assert_eq!(data.cubes_mm[1], [300.0, -75.0, 450.0, 75.0]);
        // The merged 15 mm approach reading has σ_u > U: left out of the inflow table.
        assert_eq!(data.inflow_dropped, 1);
        assert_eq!(data.inflow.z, vec![30.0, 45.0, 150.0]);
        assert_eq!(data.readings.len(), 15);
        let st = CaseSettings {
            cells_per_l: 2.0,
            dz_cells_per_l: 2.0,
            extent: Extent {
                upstream: 3.4,
                downstream: 4.0,
                lateral: 1.5,
                top: 3.0,
            },
            spinup_t: 0.1,
            average_t: 0.2,
            max_average_t: 0.2,
            // A tiny grid's mean is not converged; the test is of the plumbing.
            mean_tol: 1.0,
            ..array_defaults()
        };
        let r = run_array(&data, &st, &out, false, false, false).unwrap();
        assert_eq!(r["grid"]["cubes"], 2);
        // 5 readings per component; the 4 at the inflow station X = -500 mm are listed in the
        // points but not scored.
        assert_eq!(r["points"].as_array().unwrap().len(), 15);
        assert_eq!(r["hit_rate"]["by_component"]["U"]["all"]["points"], 1);
        assert_eq!(r["hit_rate"]["by_component"]["U"]["lateral"]["points"], 1);
        for f in [
            "epa_cfd.npy",
            "epa_vertical_U.png",
            "epa_scatter.png",
            "results.json",
        ] {
            assert!(out.join(f).is_file(), "{f} missing");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_distributed_shapefile_holds_the_7_by_11_array() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/validation/epa-7x11-array/7x11array.shp");
        let Ok(bytes) = std::fs::read(&p) else {
            eprintln!("skipped: {} not present", p.display());
            return;
        };
        let boxes = shapefile_boxes(&bytes).unwrap();
        assert_eq!(boxes.len(), 77);
        // Cubes of 15 cm at a pitch of 30 cm: 7 distinct x, 11 distinct y.
        assert!(
            boxes
                .iter()
                .all(|b| (b[2] - b[0] - 15.0).abs() < 1e-9 && (b[3] - b[1] - 15.0).abs() < 1e-9)
        );
        let mut xs: Vec<i64> = boxes.iter().map(|b| b[0].round() as i64).collect();
        xs.sort();
        xs.dedup();
        assert_eq!(xs, vec![0, 30, 60, 90, 120, 150, 180]);
    }
}
