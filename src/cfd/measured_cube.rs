//! The Martinuzzi & Tropea surface-mounted cube (ERCOFTAC / IAHR workshop case 6.3;
//! Martinuzzi & Tropea 1993, J. Fluids Eng. 115:85–92): a cube of side H on the floor of a
//! channel of height 2H, fully developed channel flow, Re_H ≈ 40 000. Run end to end like
//! AIJ Case A (`measured_case`): build the cube on the grid, run the CFD with the measured
//! approach profile at x = −3 H, sample the time mean at the measurement points, score it
//! (VDI 3783-9 hit rate, front separation and rear reattachment lengths) and write
//! `results.json` and the figures. CLI: `geowind cfd-validate measured --case martinuzzi`.
//!
//! The distribution's frame (readme.txt of the data folder): x streamwise with x = 0 at the
//! cube's front face, y wall-normal in mm from the floor, z spanwise from the centreline, in
//! H = 25 mm. Ours: x streamwise (wind from 270°, toward +x), y spanwise, z up. We run it at
//! full scale with y in mm read as metres × H_m / 25, speeds as measured.
//!
//! Limitation (docs/cfd-validation.md): our domain top is free-slip, so the channel's upper
//! wall is a symmetry plane at 2H; its boundary layer enters with the inflow profile only.

use super::measured::{
    Block, CaseRun, CaseSettings, CentredField, Extent, ScoredValue, log_law_z0, q_json,
    reattachment, run_or_reuse,
};
use super::measured_case::{HIT_D, HIT_GOAL, HIT_W};
use super::measured_figures::{Axes, Panel, Series, panels, scatter};
use super::profile::InflowProfile;
use crate::error::{Error, Result};
use crate::wind::Wind;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Cube side of the experiment, mm (the unit of the profiles' wall-normal coordinate).
pub const H_LAB_MM: f64 = 25.0;
/// Measured front separation ahead of the front face and rear reattachment behind the rear
/// face on the floor centreline, in H (Martinuzzi & Tropea 1993, oil-film visualization).
pub const MEASURED_XF_H: f64 = 1.04;
pub const MEASURED_XR_H: f64 = 1.612;
/// The approach-flow station, x/H: the inflow of the simulation.
pub const INFLOW_X_H: f64 = -3.0;

/// One measured profile: a component at (x/H, z/H) along the wall-normal coordinate.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Streamwise position from the front face and spanwise position from the centreline, H.
    pub x_h: f64,
    pub span_h: f64,
    /// Our component index: 0 streamwise, 1 spanwise, 2 vertical.
    pub comp: usize,
    /// (height in H, value in m/s or m²/s²).
    pub rows: Vec<(f64, f64)>,
}

/// Parse one `.dat` profile: a `# Profile of <name> at x/H=<x> z/H=<z>` header, a comment
/// line, then rows `y_mm value`. `comp` is the file's own component letter (u, v or w: the
/// distribution's streamwise, wall-normal, spanwise).
pub fn parse_profile(text: &str, comp_letter: char) -> std::result::Result<Profile, String> {
    let header = text
        .lines()
        .next()
        .filter(|l| l.starts_with('#'))
        .ok_or("has no '# Profile of … at x/H=… z/H=…' header")?;
    let after = |key: &str| -> std::result::Result<f64, String> {
        let at = header
            .find(key)
            .ok_or_else(|| format!("header has no {key}: {header}"))?;
        let rest = header[at + key.len()..].trim_start();
        let token: String = rest
            .chars()
            .take_while(|c| c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E'))
            .collect();
        token
            .parse::<f64>()
            .map_err(|_| format!("'{key}' is not followed by a number in: {header}"))
    };
    let (x_h, span_h) = (after("x/H=")?, after("z/H=")?);
    let comp = match comp_letter {
        'u' => 0,
        'w' => 1,
        'v' => 2,
        c => return Err(format!("unknown component letter '{c}'")),
    };
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| format!("line {} is not numbers: {line}", n + 1))?;
        if v.len() != 2 || !v.iter().all(|x| x.is_finite()) {
            return Err(format!("line {} has not two finite numbers: {line}", n + 1));
        }
        rows.push((v[0] / H_LAB_MM, v[1]));
    }
    if rows.is_empty() {
        return Err("has no data rows".into());
    }
    Ok(Profile {
        x_h,
        span_h,
        comp,
        rows,
    })
}

/// The measured data: mean-velocity profiles and the approach flow (heights in H, m/s).
pub struct CubeData {
    pub profiles: Vec<Profile>,
    pub inflow: InflowProfile,
}

fn read_profile(path: &Path, letter: char) -> Result<Profile> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_profile(&text, letter).map_err(|why| {
        Error::bad_file(
            path,
            why,
            "give the ERCOFTAC case 6.3 profiles as distributed (m?__XXZZ.dat, f??_XXZZ.dat)",
        )
    })
}

/// Load every `mu__*`, `mv__*`, `mw__*` profile of the folder, and the approach flow from
/// `mu__0101.dat` with its intensity √(u'²)/U from `fuu_0101.dat`.
pub fn load_cube(dir: &Path) -> Result<CubeData> {
    let missing = |f: &str| {
        Error::bad_arg(
            "--data",
            format!("{} has no {f}", dir.display()),
            "give the folder of the Martinuzzi–Tropea cube data \
             (../shared/data/validation/martinuzzi-cube)",
        )
    };
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n.len() == 12
                && n.starts_with('m')
                && n.ends_with(".dat")
                && n.as_bytes()[2..4] == *b"__"
        })
        .collect();
    names.sort();
    let mut profiles = Vec::new();
    for n in &names {
        let letter = n.as_bytes()[1] as char;
        profiles.push(read_profile(&dir.join(n), letter)?);
    }
    for f in ["mu__0101.dat", "fuu_0101.dat"] {
        if !dir.join(f).is_file() {
            return Err(missing(f));
        }
    }
    let mean = read_profile(&dir.join("mu__0101.dat"), 'u')?;
    let stress = read_profile(&dir.join("fuu_0101.dat"), 'u')?;
    if mean.rows.len() != stress.rows.len()
        || mean
            .rows
            .iter()
            .zip(&stress.rows)
            .any(|(a, b)| (a.0 - b.0).abs() > 1e-9)
    {
        let p = dir.join("fuu_0101.dat");
        return Err(Error::bad_file(
            &p,
            "its heights differ from mu__0101.dat's",
            "give the matching approach-flow files of the distribution",
        ));
    }
    let z = mean.rows.iter().map(|r| r.0).collect();
    let u: Vec<f64> = mean.rows.iter().map(|r| r.1).collect();
    let ti = stress
        .rows
        .iter()
        .zip(&u)
        .map(|(s, u)| s.1.max(0.0).sqrt() / u)
        .collect();
    let mut inflow = InflowProfile::new(z, u, Some(ti))?;
    // Cross intensities for a three-component inflow: the wall-normal v'² of the approach
    // station; the spanwise w'² is measured first at x/H = -1 (fww_0201), the nearest
    // upstream station, and is moved onto the approach heights.
    let (fvv, fww) = (dir.join("fvv_0101.dat"), dir.join("fww_0201.dat"));
    if fvv.is_file() && fww.is_file() {
        let sigma_on = |p: &Profile| {
            let (zs, vs): (Vec<f64>, Vec<f64>) =
                p.rows.iter().map(|r| (r.0, r.1.max(0.0).sqrt())).unzip();
            InflowProfile::resample(&zs, &vs, &inflow.z)
        };
        let vert = sigma_on(&read_profile(&fvv, 'v')?);
        let lat = sigma_on(&read_profile(&fww, 'w')?);
        let u = inflow.u.clone();
        let by_u = |s: Vec<f64>| s.iter().zip(&u).map(|(s, u)| s / u).collect();
        inflow = inflow.with_cross_intensity(by_u(lat), by_u(vert))?;
    }
    Ok(CubeData { profiles, inflow })
}

/// Bulk velocity of a channel of height `height` whose profile is `p` (zero at both walls),
/// by the trapezoidal rule over the table heights.
pub fn bulk_velocity(p: &InflowProfile, height: f64) -> f64 {
    let mut pts: Vec<(f64, f64)> = vec![(0.0, 0.0)];
    pts.extend(
        p.z.iter()
            .zip(&p.u)
            .filter(|(z, _)| **z < height)
            .map(|(z, u)| (*z, *u)),
    );
    pts.push((height, 0.0));
    let area: f64 = pts
        .windows(2)
        .map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0))
        .sum();
    area / height
}

/// The cube case's defaults: L = H = 25 m, 10 cells per H across and 16 up, domain x ∈ [−3H,
/// 10H] from the front face (the inflow at the approach station), y ∈ ±4.5 H, up to the channel
/// height 2H; z₀ from the approach flow below 0.3 H; CFL referred to the approach flow's peak;
/// averaging in windows of T/2 for 2–8 T after 2 T of spin-up.
pub fn cube_defaults() -> CaseSettings {
    let extent = Extent {
        upstream: -INFLOW_X_H,
        downstream: 10.0,
        lateral: 4.5,
        top: 2.0,
    };
    CaseSettings {
        spinup_t: 2.0,
        average_t: 2.0,
        max_average_t: 8.0,
        window_t: 0.5,
        ..CaseSettings::with_geometry(25.0, 10.0, 16.0, extent)
    }
}

const COMP_NAMES: [&str; 3] = ["U", "W (spanwise)", "V (vertical)"];

/// Run (or reuse) the case and write `results.json` and the PNGs under `out_dir`.
pub fn run_cube(
    data: &CubeData,
    st: &CaseSettings,
    out_dir: &Path,
    resume: bool,
    reuse: bool,
    progress: bool,
) -> Result<Value> {
    let h = st.length_m;
    let (profile, amplitude) = st.inflow(&data.inflow, h);
    let top = st.extent.top * h;
    let u_b = bulk_velocity(&profile, top);
    let peak = profile.u.iter().copied().fold(0.0, f64::max);
    let wind = Wind {
        speed: u_b,
        dir_deg: 270.0,
    };
    let (dx, dz) = (h / st.cells_per_l, h / st.dz_cells_per_l);
    // block_domain centres its x range on the origin with `upstream` ahead; the cube's front
    // face is at x = 0.
    let block = Block {
        x: [0.0, h],
        y: [-0.5 * h, 0.5 * h],
        h,
    };
    let domain = super::measured::block_domain(h, st.extent, dx, dz, &[block])?;
    let z0 = match st.z0_m {
        Some(z) => z,
        None => log_law_z0(&profile, 0.3 * h).ok_or_else(|| {
            Error::Numerical("no log law fits the approach flow below 0.3 H".into())
        })?,
    };
    let field_path: PathBuf = out_dir.join("martinuzzi_cfd.npy");
    let t = domain.flow_through_s(&wind);
    let schedule = st.schedule(t);
    let solver = st.solver(z0, amplitude);
    let [nx, ny, nz] = domain.dims;
    eprintln!(
        "martinuzzi: H = {h} m, {nx} × {ny} × {nz} cells of {dx} × {dx} × {dz} m ({} cells per H \
         across, {} up), U_b = {u_b:.3} m/s (peak {peak:.2}), z0 = {z0:.5} m, flow-through {t:.1} s",
        st.cells_per_l, st.dz_cells_per_l
    );
    let (run_sidecar, mean) = run_or_reuse(
        &CaseRun {
            label: "martinuzzi",
            source: "Martinuzzi & Tropea cube in a 2H channel (cfd::measured_cube)",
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
    let sample_h = |p: [f64; 3]| {
        field
            .sample([p[0] * h, p[1] * h, p[2] * h])
            .map(|c| c / u_b)
    };
    let scored: Vec<ScoredValue> = data
        .profiles
        .iter()
        .flat_map(|pr| {
            let station = format!("x/H={} z/H={}", pr.x_h, pr.span_h);
            pr.rows.iter().map(move |&(z, v)| {
                let pos_h = [pr.x_h, pr.span_h, z];
                ScoredValue {
                    station: station.clone(),
                    pos_h,
                    comp: pr.comp,
                    obs: v / u_b,
                    pred: sample_h(pos_h)[pr.comp],
                }
            })
        })
        .collect();
    // The approach station is the imposed inflow: scored apart, as a check of the inlet.
    let mut hits = serde_json::Map::new();
    for (comp, name) in COMP_NAMES.iter().enumerate() {
        let of = |inflow: bool| -> Vec<&ScoredValue> {
            scored
                .iter()
                .filter(|s| s.comp == comp && (s.pos_h[0] == INFLOW_X_H) == inflow)
                .collect()
        };
        let (wake, inlet) = (of(false), of(true));
        let below: Vec<&ScoredValue> = wake.iter().copied().filter(|s| s.pos_h[2] <= 1.5).collect();
        hits.insert(
            (*name).into(),
            json!({
                "all": q_json(&wake, HIT_D, HIT_W),
                "all_W0.01": q_json(&wake, HIT_D, 0.01),
                "z_up_to_1.5H": q_json(&below, HIT_D, HIT_W),
                "inflow_station": q_json(&inlet, HIT_D, HIT_W),
            }),
        );
    }
    // Separation ahead of and reattachment behind the cube on the floor centreline, at the
    // lowest cell centre.
    let z_line = 0.5 * dz / h;
    let xs_front: Vec<f64> = (0..=300).map(|i| INFLOW_X_H + 0.01 * i as f64).collect();
    let us_front: Vec<f64> = xs_front
        .iter()
        .map(|&x| sample_h([x, 0.0, z_line])[0])
        .collect();
    let ours_xf = xs_front
        .iter()
        .zip(&us_front)
        .position(|(_, &u)| u < 0.0)
        .map(|i| {
            if i == 0 {
                -xs_front[0]
            } else {
                let (x0, x1, u0, u1) = (xs_front[i - 1], xs_front[i], us_front[i - 1], us_front[i]);
                -(x0 + (x1 - x0) * u0 / (u0 - u1))
            }
        });
    let xs: Vec<f64> = (0..=800).map(|i| 1.0 + 0.01 * i as f64).collect();
    let us: Vec<f64> = xs.iter().map(|&x| sample_h([x, 0.0, z_line])[0]).collect();
    let ours_xr = reattachment(&xs, &us).map(|x| x - 1.0);
    // The measured profiles' lowest points behind the cube, for the centreline figure.
    let mut floor: Vec<(f64, f64)> = data
        .profiles
        .iter()
        .filter(|p| p.comp == 0 && p.span_h == 0.0 && p.x_h >= 1.0 && p.rows[0].0 < 0.1)
        .map(|p| (p.x_h, p.rows[0].1 / u_b))
        .collect();
    floor.sort_by(|a, b| a.0.total_cmp(&b.0));
    let figures = draw(&scored, &sample_h, &xs, &us, &floor, out_dir)?;
    let q_u = hits["U"]["all"]["q"].as_f64().unwrap_or(f64::NAN);
    let settings = st.to_json(z0, t);
    let results = json!({
        "case": "Martinuzzi & Tropea: surface-mounted cube H in a channel of height 2H (ERCOFTAC 6.3)",
        "scale": {"H_m": h, "U_b_m_s": u_b, "peak_inflow_m_s": peak, "normalization": "velocities / U_b, the bulk velocity of the approach profile over 0–2H"},
        "grid": {"dims_xyz": domain.dims, "dx_m": dx, "dz_m": dz, "cells_per_H": st.cells_per_l, "cells_per_H_vertical": st.dz_cells_per_l, "extent_H": st.extent, "cells": domain.n_cells(), "x_origin": "front face of the cube", "top": "free slip at 2H (the channel's upper wall is not modelled)"},
        "settings": settings,
        "hit_rate": {"definition": "VDI 3783 Part 9: |P-O|/|O| <= D or |P-O| <= W, on velocities normalized by U_b; the inflow station x/H = -3 is scored apart", "D": HIT_D, "W": HIT_W, "goal_q": HIT_GOAL, "by_component": hits},
        "goal_met_U": q_u >= HIT_GOAL,
        "front_separation_H": {"definition": "ahead of the front face, where U first turns negative along y = 0 at the lowest cell centre", "ours": ours_xf, "measured": MEASURED_XF_H},
        "reattachment_length_H": {"definition": "behind the rear face, where U first returns to >= 0 along y = 0 at the lowest cell centre", "ours": ours_xr, "measured": MEASURED_XR_H},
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

fn draw(
    scored: &[ScoredValue],
    sample_h: &dyn Fn([f64; 3]) -> [f64; 3],
    xs: &[f64],
    us: &[f64],
    floor: &[(f64, f64)],
    out_dir: &Path,
) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let zs: Vec<f64> = (0..=200).map(|i| 0.01 * i as f64).collect();
    for (comp, file, range) in [
        (0, "martinuzzi_U.png", (-0.8, 1.6)),
        (2, "martinuzzi_V.png", (-0.4, 0.4)),
    ] {
        let mut stations: Vec<(f64, f64)> = scored
            .iter()
            .filter(|s| s.comp == comp)
            .map(|s| (s.pos_h[0], s.pos_h[1]))
            .collect();
        stations.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.total_cmp(&b.0)));
        stations.dedup();
        let ps: Vec<Panel> = stations
            .iter()
            .map(|&(x, y)| Panel {
                title: format!("x/H = {x}, z/H = {y}"),
                line: zs
                    .iter()
                    .map(|&z| (sample_h([x, y, z])[comp], z))
                    .filter(|p| p.0 != 0.0)
                    .collect(),
                dots: scored
                    .iter()
                    .filter(|s| s.comp == comp && s.pos_h[0] == x && s.pos_h[1] == y)
                    .map(|s| (s.obs, s.pos_h[2]))
                    .collect(),
            })
            .collect();
        let axes = Axes {
            x: range,
            y: (0.0, 2.0),
            x_desc: format!("{} / U_b", COMP_NAMES[comp]),
            y_desc: "height / H".into(),
        };
        let p = out_dir.join(file);
        panels(
            &p,
            &format!(
                "Martinuzzi–Tropea cube: {} / U_b (z/H spanwise; the cube spans x/H = 0 to 1)",
                COMP_NAMES[comp]
            ),
            6,
            &axes,
            &ps,
        )?;
        written.push(p.display().to_string());
    }
    let p = out_dir.join("martinuzzi_floor.png");
    panels(
        &p,
        "Martinuzzi–Tropea cube, behind the cube: U / U_b on the floor centreline",
        1,
        &Axes {
            x: (1.0, 9.0),
            y: (-0.6, 1.0),
            x_desc: "x / H (rear face at 1)".into(),
            y_desc: "U / U_b".into(),
        },
        &[Panel {
            title: "line: lowest cell centre; dots: lowest measured point (y = 0.5 mm)".into(),
            line: xs.iter().copied().zip(us.iter().copied()).collect(),
            dots: floor.to_vec(),
        }],
    )?;
    written.push(p.display().to_string());
    let series: Vec<Series> = [(0usize, "U"), (2, "V (vertical)"), (1, "W (spanwise)")]
        .iter()
        .map(|&(comp, label)| Series {
            label: label.to_string(),
            pairs: scored
                .iter()
                .filter(|s| s.comp == comp && s.pos_h[0] != INFLOW_X_H)
                .map(|s| (s.obs, s.pred))
                .collect(),
        })
        .collect();
    let p = out_dir.join("martinuzzi_scatter.png");
    scatter(
        &p,
        "Martinuzzi–Tropea cube: ours against measured / U_b (band: D = 0.25, W = 0.03)",
        (-0.8, 1.6),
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

    const SAMPLE: &str = "# Profile of u_m_vel. at x/H=  .5 z/H=1.0\n\
        #   y (mm)    u_m_vel.(m/s)     3 points\n\
        \x20 2.550E+01  -1.106E+01\n\
        \x20 5.000E+01   2.000E+01\n";

    #[test]
    fn profile_header_and_rows_parse_in_units_of_h() {
        let p = parse_profile(SAMPLE, 'u').unwrap();
        assert_eq!((p.x_h, p.span_h, p.comp), (0.5, 1.0, 0));
        assert_eq!(p.rows, vec![(25.5 / 25.0, -11.06), (2.0, 20.0)]);
        // The distribution's v is wall-normal (our vertical, 2), its w spanwise (ours 1).
        assert_eq!(parse_profile(SAMPLE, 'v').unwrap().comp, 2);
        assert_eq!(parse_profile(SAMPLE, 'w').unwrap().comp, 1);
    }

    #[test]
    fn malformed_profiles_are_rejected_with_the_reason() {
        assert!(parse_profile("1 2\n", 'u').unwrap_err().contains("header"));
        let no_z = "# Profile of u at x/H=1.0\n1 2\n";
        assert!(parse_profile(no_z, 'u').unwrap_err().contains("z/H="));
        let bad_row = "# Profile of u at x/H=1.0 z/H= .0\n1 2 3\n";
        assert!(parse_profile(bad_row, 'u').unwrap_err().contains("line 2"));
        assert!(parse_profile(SAMPLE, 'q').is_err());
    }

    #[test]
    fn bulk_velocity_of_a_plug_and_a_parabola() {
        // Plug flow 1 m/s from just above the floor to just below the top: U_b → 1.
        let z: Vec<f64> = (1..1000).map(|i| i as f64 * 0.002).collect();
        let plug = InflowProfile::new(z.clone(), vec![1.0; z.len()], None).unwrap();
        assert!((bulk_velocity(&plug, 2.0) - 1.0).abs() < 3e-3);
        // Laminar channel U = 1.5 U_b (1 − (z − 1)²) on a height of 2: U_b = 1.
        let u: Vec<f64> = z
            .iter()
            .map(|z| 1.5 * (1.0 - (z - 1.0f64).powi(2)))
            .collect();
        let par = InflowProfile::new(z, u, None).unwrap();
        assert!((bulk_velocity(&par, 2.0) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn the_distributed_data_load_when_present() {
        let dir =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/validation/martinuzzi-cube");
        if !dir.join("mu__0101.dat").is_file() {
            eprintln!("skipped: {} not present", dir.display());
            return;
        }
        let d = load_cube(&dir).unwrap();
        assert!(d.profiles.len() >= 20);
        assert!(d.profiles.iter().any(|p| p.x_h == 8.0 && p.comp == 0));
        // The approach flow of a 2H channel: peak near mid-height, U_b between 0.7 and 1 of it.
        let ub = bulk_velocity(&d.inflow, 2.0);
        let peak = d.inflow.u.iter().copied().fold(0.0, f64::max);
        assert!(ub > 0.7 * peak && ub < peak, "U_b {ub}, peak {peak}");
    }
}
