//! The AIJ Case A validation run end to end: build the block on the grid, run the CFD with
//! the measured inflow (resumable through the run's checkpoint), sample the mean field at the
//! measurement points, score it (VDI 3783-9 hit rate, recirculation length) and write
//! `results.json` and the figures. CLI: `geowind cfd-validate measured` (src/cli/cfd_validate.rs).

use super::measured::{
    Block, CaseRun, CaseSettings, CentredField, Extent, Point, block_domain, hit_rate, log_law_z0,
    parse_aij_inflow, read_aij_points, reattachment, run_or_reuse,
};
use super::measured_figures::{Axes, Panel, Series, panels, scatter};
use super::profile::InflowProfile;
use crate::error::{Error, Result};
use crate::wind::Wind;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Relative deviation D of the hit rate (VDI 3783 Part 9).
pub const HIT_D: f64 = 0.25;
/// Absolute deviation W of the hit rate, as a fraction of the reference speed U_H.
pub const HIT_W: f64 = 0.03;
/// The guideline's acceptance: at least this fraction of points hit.
pub const HIT_GOAL: f64 = 0.66;

/// The AIJ Case A defaults: L = b = 20 m, 10 cells per b, domain x ∈ [−4 b, 8 b], y ∈ ±4 b, up
/// to 8 b (= 4 H) around the block centre; z₀ from the inflow below the roof; averaging in
/// windows of T/4 for 1–5 T after 1 T of spin-up.
pub fn aij_defaults() -> CaseSettings {
    let extent = Extent {
        upstream: 4.0,
        downstream: 8.0,
        lateral: 4.0,
        top: 8.0,
    };
    CaseSettings::with_geometry(20.0, 10.0, 10.0, extent)
}

/// The measured data of AIJ Case A: inflow (z in b, m/s) and the points of the three sections.
pub struct AijData {
    pub inflow: InflowProfile,
    pub points: Vec<Point>,
}

/// The files of the AIJ Case A distribution: the inflow sheet as CSV, the three result
/// sections as the `.txt` tables (the CSV of the z = 1.25 b sheet has a wrong z column; see
/// `measured::read_aij_points`).
pub const AIJ_FILES: [(&str, &str); 4] = [
    ("inflow", "CaseA_sheet1_Inflow.csv"),
    ("vertical y=0", "resultsVerSec.txt"),
    ("horizontal z=0.125b", "resultsHolSec0125.txt"),
    ("horizontal z=1.25b", "resultsHolSec1250.txt"),
];

pub fn load_aij(dir: &Path) -> Result<AijData> {
    if let Some((_, missing)) = AIJ_FILES.iter().find(|(_, f)| !dir.join(f).is_file()) {
        return Err(Error::bad_arg(
            "--data",
            format!("{} has no {missing}", dir.display()),
            "give the folder of the AIJ Case A data (../shared/data/validation/aij-case-a)",
        ));
    }
    let inflow_path = dir.join(AIJ_FILES[0].1);
    let text = std::fs::read_to_string(&inflow_path).map_err(|e| Error::io(&inflow_path, e))?;
    let inflow = parse_aij_inflow(&text).map_err(|why| {
        Error::bad_file(
            &inflow_path,
            why,
            "give the AIJ Case A inflow sheet as CSV (index,z/b,U,σu,σv,σw,k)",
        )
    })?;
    let mut points = Vec::new();
    for (section, file) in &AIJ_FILES[1..] {
        points.extend(read_aij_points(&dir.join(file), section)?);
    }
    Ok(AijData { inflow, points })
}

/// Our value and the measured one at a point, normalized by U_H.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Scored {
    pub section: String,
    pub pos_b: [f64; 3],
    pub obs: [f64; 3],
    pub pred: [f64; 3],
}

fn hits_json(s: &[&Scored], comp: usize, w: f64) -> Value {
    let p: Vec<f64> = s.iter().map(|s| s.pred[comp]).collect();
    let o: Vec<f64> = s.iter().map(|s| s.obs[comp]).collect();
    let (h, n, q) = hit_rate(&p, &o, HIT_D, w);
    json!({"hits": h, "points": n, "q": q})
}

/// Run (or reuse) the case and write `results.json` and the PNGs under `out_dir`.
pub fn run_aij(
    data: &AijData,
    st: &CaseSettings,
    out_dir: &Path,
    resume: bool,
    reuse: bool,
    progress: bool,
) -> Result<Value> {
    let b = st.length_m;
    let h = 2.0 * b;
    let (profile, amplitude) = st.inflow(&data.inflow, b);
    let u_h = profile.speed_at(h);
    let wind = Wind {
        speed: u_h,
        dir_deg: 270.0,
    };
    let (dx, dz) = (b / st.cells_per_l, b / st.dz_cells_per_l);
    let block = Block {
        x: [-0.5 * b, 0.5 * b],
        y: [-0.5 * b, 0.5 * b],
        h,
    };
    let domain = block_domain(b, st.extent, dx, dz, &[block])?;
    let z0 = match st.z0_m {
        Some(z) => z,
        None => log_law_z0(&profile, h).ok_or_else(|| {
            Error::Numerical("no log law fits the measured inflow below the roof".into())
        })?,
    };
    let field_path: PathBuf = out_dir.join("aij_a_cfd.npy");
    let t = domain.flow_through_s(&wind);
    let schedule = st.schedule(t);
    let solver = st.solver(z0, amplitude);
    let [nx, ny, nz] = domain.dims;
    eprintln!(
        "aij-a: b = {b} m, {nx} × {ny} × {nz} cells of {dx} × {dx} × {dz} m ({} cells per b, {} per H), \
         U_H = {u_h:.3} m/s, z0 = {z0:.4} m, flow-through {t:.1} s",
        st.cells_per_l,
        2.0 * st.dz_cells_per_l
    );
    let (run_sidecar, mean) = run_or_reuse(
        &CaseRun {
            label: "aij-a",
            source: "AIJ Case A 1:1:2 block (cfd::measured_case)",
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
    let sample_b = |p: [f64; 3]| {
        let v = field.sample([p[0] * b, p[1] * b, p[2] * b]);
        v.map(|c| c / u_h)
    };
    let scored: Vec<Scored> = data
        .points
        .iter()
        .map(|p| Scored {
            section: p.section.clone(),
            pos_b: p.pos_b,
            obs: p.obs.map(|c| c / u_h),
            pred: sample_b(p.pos_b),
        })
        .collect();
    let all: Vec<&Scored> = scored.iter().collect();
    let mut hits = serde_json::Map::new();
    for (name, comp) in [("U", 0), ("V", 1), ("W", 2)] {
        let mut m = serde_json::Map::new();
        m.insert("all".into(), hits_json(&all, comp, HIT_W));
        m.insert("all_W0.01".into(), hits_json(&all, comp, 0.01));
        for (section, _) in &AIJ_FILES[1..] {
            let sec: Vec<&Scored> = scored.iter().filter(|s| s.section == *section).collect();
            m.insert((*section).into(), hits_json(&sec, comp, HIT_W));
        }
        hits.insert(name.into(), Value::Object(m));
    }
    // Recirculation behind the building: first return of U to ≥ 0 along y = 0, z = 0.125 b,
    // behind the rear face at x = 0.5 b.
    let z_line = 0.125;
    let xs: Vec<f64> = (0..=750).map(|i| 0.5 + 0.01 * i as f64).collect();
    let us: Vec<f64> = xs.iter().map(|&x| sample_b([x, 0.0, z_line])[0]).collect();
    let ours_xr = reattachment(&xs, &us).map(|x| x - 0.5);
    let mut line: Vec<(f64, f64)> = scored
        .iter()
        .filter(|s| s.pos_b[1] == 0.0 && s.pos_b[2] == z_line && s.pos_b[0] > 0.5)
        .map(|s| (s.pos_b[0], s.obs[0]))
        .collect();
    line.sort_by(|a, b| a.0.total_cmp(&b.0));
    line.dedup_by(|a, b| a.0 == b.0);
    let (mx, mu): (Vec<f64>, Vec<f64>) = line.iter().copied().unzip();
    let measured_xr = reattachment(&mx, &mu).map(|x| x - 0.5);
    let figures = draw(&scored, &sample_b, &xs, &us, &line, out_dir)?;
    let q_u = hits["U"]["all"]["q"].as_f64().unwrap_or(f64::NAN);
    let results = json!({
        "case": "AIJ Case A: isolated 1:1:2 block (b × b × 2b), wind normal to a face",
        "scale": {"b_m": b, "H_m": h, "U_H_m_s": u_h, "normalization": "velocities / U_H, the measured inflow at z = H = 2b"},
        "grid": {"dims_xyz": domain.dims, "dx_m": dx, "dz_m": dz, "cells_per_b": st.cells_per_l, "cells_per_H_vertical": 2.0 * st.dz_cells_per_l, "extent_b": st.extent, "cells": domain.n_cells()},
        "settings": st.to_json(z0, t),
        "hit_rate": {"definition": "VDI 3783 Part 9: |P-O|/|O| <= D or |P-O| <= W, on velocities normalized by U_H", "D": HIT_D, "W": HIT_W, "goal_q": HIT_GOAL, "by_component": hits},
        "goal_met_U": q_u >= HIT_GOAL,
        "recirculation_length_b": {"definition": "from the rear face to where U first returns to >= 0 along y = 0, z = 0.125 b", "ours": ours_xr, "measured_interpolated": measured_xr},
        "run": run_sidecar,
        "field": field_path.display().to_string(),
        "figures": figures,
        "points": scored,
    });
    let json_path = out_dir.join("results.json");
    let text =
        serde_json::to_string_pretty(&results).map_err(|e| Error::Numerical(e.to_string()))?;
    std::fs::write(&json_path, text).map_err(|e| Error::io(&json_path, e))?;
    Ok(results)
}

/// Distinct values, sorted.
fn distinct(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

fn draw(
    scored: &[Scored],
    sample_b: &dyn Fn([f64; 3]) -> [f64; 3],
    xs: &[f64],
    us: &[f64],
    line: &[(f64, f64)],
    out_dir: &Path,
) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let vert: Vec<&Scored> = scored
        .iter()
        .filter(|s| s.section == AIJ_FILES[1].0)
        .collect();
    let stations = distinct(vert.iter().map(|s| s.pos_b[0]).collect());
    let zs: Vec<f64> = (1..=150).map(|i| 0.025 * i as f64).collect();
    let ps: Vec<Panel> = stations
        .iter()
        .map(|&x| Panel {
            title: format!("x/b = {x}"),
            line: zs
                .iter()
                .map(|&z| (sample_b([x, 0.0, z])[0], z))
                .filter(|p| p.0 != 0.0)
                .collect(),
            dots: vert
                .iter()
                .filter(|s| s.pos_b[0] == x)
                .map(|s| (s.obs[0], s.pos_b[2]))
                .collect(),
        })
        .collect();
    let axes = Axes {
        x: (-0.4, 1.4),
        y: (0.0, 3.75),
        x_desc: "U / U_H".into(),
        y_desc: "z / b".into(),
    };
    let p = out_dir.join("aij_a_vertical.png");
    panels(
        &p,
        "AIJ Case A, vertical section y = 0: U / U_H",
        5,
        &axes,
        &ps,
    )?;
    written.push(p.display().to_string());
    for (k, (section, z)) in [(AIJ_FILES[2].0, 0.125), (AIJ_FILES[3].0, 1.25)]
        .into_iter()
        .enumerate()
    {
        let sec: Vec<&Scored> = scored.iter().filter(|s| s.section == section).collect();
        let stations = distinct(sec.iter().map(|s| s.pos_b[0]).collect());
        let ys: Vec<f64> = (0..=100).map(|i| -2.5 + 0.025 * i as f64).collect();
        let ps: Vec<Panel> = stations
            .iter()
            .map(|&x| Panel {
                title: format!("x/b = {x}"),
                line: ys
                    .iter()
                    .map(|&y| (y, sample_b([x, y, z])[0]))
                    .filter(|p| p.1 != 0.0)
                    .collect(),
                dots: sec
                    .iter()
                    .filter(|s| s.pos_b[0] == x)
                    .map(|s| (s.pos_b[1], s.obs[0]))
                    .collect(),
            })
            .collect();
        let axes = Axes {
            x: (-2.5, 0.0),
            y: (-0.4, 1.2),
            x_desc: "y / b".into(),
            y_desc: "U / U_H".into(),
        };
        let p = out_dir.join(format!("aij_a_horizontal_{}.png", ["z0125", "z125"][k]));
        panels(
            &p,
            &format!("AIJ Case A, {section}: U / U_H"),
            5,
            &axes,
            &ps,
        )?;
        written.push(p.display().to_string());
    }
    let p = out_dir.join("aij_a_centreline.png");
    panels(
        &p,
        "AIJ Case A, behind the block: U / U_H at y = 0, z = 0.125 b",
        1,
        &Axes {
            x: (0.5, 8.0),
            y: (-0.4, 1.0),
            x_desc: "x / b (rear face at 0.5)".into(),
            y_desc: "U / U_H".into(),
        },
        &[Panel {
            title: String::new(),
            line: xs.iter().copied().zip(us.iter().copied()).collect(),
            dots: line.to_vec(),
        }],
    )?;
    written.push(p.display().to_string());
    let series: Vec<Series> = AIJ_FILES[1..]
        .iter()
        .map(|(section, _)| Series {
            label: section.to_string(),
            pairs: scored
                .iter()
                .filter(|s| s.section == *section)
                .map(|s| (s.obs[0], s.pred[0]))
                .collect(),
        })
        .collect();
    let p = out_dir.join("aij_a_scatter.png");
    scatter(
        &p,
        "AIJ Case A: U / U_H, ours against measured (band: D = 0.25, W = 0.03)",
        (-0.4, 1.4),
        HIT_D,
        HIT_W,
        &series,
    )?;
    written.push(p.display().to_string());
    Ok(written)
}
