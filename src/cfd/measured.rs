//! Validation of the CFD against wind-tunnel measurements: the case geometry, the measured
//! points and inflow, sampling of a finished field at the points, the VDI 3783-9 hit rate and
//! the recirculation length. Protocol and results: docs/cfd-validation.md ("Measured flows").
//!
//! Implemented case: AIJ benchmark Case A (Architectural Institute of Japan; Meng & Hibi 1998
//! experiment, Tominaga et al. 2008 guideline), an isolated 1:1:2 block of width b and height
//! 2b in a boundary layer, wind along +x, building centred at the origin. The measured data
//! are in units of b (positions) and m/s (velocities, U_H ≈ 4.5 m/s at the roof). We run it
//! at full scale (b in metres, speeds as measured): the LES with a log-law wall has no
//! Reynolds-number dependence at these scales besides the negligible molecular viscosity.

use super::profile::InflowProfile;
use super::run::Domain;
use crate::error::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// One measurement point: position in units of b, measured mean velocity (U, V, W) in m/s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    pub section: String,
    pub pos_b: [f64; 3],
    pub obs: [f64; 3],
}

/// Read an AIJ Case A result table: rows `x/b y/b z/b U V W σu σv σw k` (the distribution's
/// `results*.txt`, whitespace separated, `#` header) or the CSV export of the sheets with a
/// leading index column (velocities m/s). The `.txt` files are the ones to use: the CSV of
/// the z = 1.25 b sheet gives z/b = 0.125 in every row, while its `.txt` twin gives 1.250
/// (and its upstream values fit the vertical section at z = 1.25 b).
pub fn read_aij_points(path: &Path, section: &str) -> Result<Vec<Point>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_aij_points(&text, section).map_err(|why| {
        Error::bad_file(
            path,
            why,
            "give an AIJ Case A result table (x/b y/b z/b U V W ...)",
        )
    })
}

fn numbers(line: &str) -> Option<Vec<f64>> {
    line.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|c| !c.trim().is_empty())
        .map(|c| c.trim().parse::<f64>().ok())
        .collect()
}

/// The rows of an AIJ result sheet (see [`read_aij_points`]); non-numeric lines are headers.
pub fn parse_aij_points(text: &str, section: &str) -> std::result::Result<Vec<Point>, String> {
    let mut pts = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let Some(v) = numbers(line) else { continue };
        if v.is_empty() {
            continue;
        }
        // 10 columns: x y z U V W σu σv σw k; 11: the same behind an index.
        let o = match v.len() {
            10 => 0,
            11 => 1,
            n_cols => {
                return Err(format!(
                    "line {} has {n_cols} numbers, not 10 (x y z U V W σu σv σw k) or 11",
                    n + 1
                ));
            }
        };
        pts.push(Point {
            section: section.to_string(),
            pos_b: [v[o], v[o + 1], v[o + 2]],
            obs: [v[o + 3], v[o + 4], v[o + 5]],
        });
    }
    if pts.is_empty() {
        return Err("has no data rows".into());
    }
    Ok(pts)
}

/// The AIJ Case A inflow sheet as CSV (`index, z/b, U, σu, σv, σw, k`) as a profile in units of
/// b and m/s, with turbulence intensity σu/U and the cross intensities σv/U, σw/U.
pub fn parse_aij_inflow(text: &str) -> std::result::Result<InflowProfile, String> {
    let (mut z, mut u, mut ti) = (Vec::new(), Vec::new(), Vec::new());
    let (mut lat, mut vert) = (Vec::new(), Vec::new());
    for line in text.lines() {
        let Some(v) = numbers(line) else { continue };
        if v.len() < 4 {
            continue;
        }
        // Rows carry a leading index column only in some exports: z/b, U, σu are the last
        // three of the first four numbers when there are 7, the first three when there are 6.
        let o = if v.len() >= 7 { 1 } else { 0 };
        z.push(v[o]);
        u.push(v[o + 1]);
        ti.push(v[o + 2] / v[o + 1]);
        // σv (across, y) and σw (vertical), where the row has them.
        if v.len() >= o + 5 {
            lat.push(v[o + 3] / v[o + 1]);
            vert.push(v[o + 4] / v[o + 1]);
        }
    }
    let p = InflowProfile::new(z, u, Some(ti)).map_err(|e| e.to_string())?;
    if lat.len() == p.z.len() {
        p.with_cross_intensity(lat, vert).map_err(|e| e.to_string())
    } else {
        Ok(p)
    }
}

/// Hit rate after VDI 3783 Part 9 (2017): the fraction of points where the prediction P
/// meets the observation O within a relative deviation D or an absolute deviation W,
/// |P − O| / |O| ≤ D or |P − O| ≤ W. Returns (hits, points, q).
pub fn hit_rate(pred: &[f64], obs: &[f64], d: f64, w: f64) -> (usize, usize, f64) {
    assert_eq!(pred.len(), obs.len());
    let hits = pred
        .iter()
        .zip(obs)
        .filter(|&(&p, &o)| {
            let e = (p - o).abs();
            e <= w || e <= d * o.abs()
        })
        .count();
    let n = obs.len();
    (
        hits,
        n,
        if n == 0 {
            f64::NAN
        } else {
            hits as f64 / n as f64
        },
    )
}

/// Our value and the measured one of one velocity component at a point, both normalized by
/// the case's reference speed (cases that measure one component per profile).
#[derive(Clone, Debug, Serialize)]
pub struct ScoredValue {
    /// Station label, e.g. "x/H=1.5 z/H=0".
    pub station: String,
    /// Position (x streamwise, y spanwise, z up) in the case's length unit.
    pub pos_h: [f64; 3],
    /// 0 streamwise, 1 spanwise, 2 vertical.
    pub comp: usize,
    pub obs: f64,
    pub pred: f64,
}

/// `{"hits", "points", "q"}` of the VDI 3783-9 hit rate with D = `d`, W = `w` over `s`.
pub fn q_json(s: &[&ScoredValue], d: f64, w: f64) -> serde_json::Value {
    let p: Vec<f64> = s.iter().map(|s| s.pred).collect();
    let o: Vec<f64> = s.iter().map(|s| s.obs).collect();
    let (h, n, q) = hit_rate(&p, &o, d, w);
    serde_json::json!({"hits": h, "points": n, "q": q})
}

/// A cell-centred vector field (nz, ny, nx, 3) on a grid with the given origin (the grid's
/// south-west-bottom corner) and spacing.
pub struct CentredField<'a> {
    pub dims: [usize; 3],
    pub origin: [f64; 3],
    pub spacing: [f64; 3],
    pub data: &'a [f64],
}

impl<'a> CentredField<'a> {
    /// The mean field `data` of a run on `domain`.
    pub fn on(domain: &Domain, data: &'a [f64]) -> Self {
        CentredField {
            dims: domain.dims,
            origin: domain.origin,
            spacing: domain.spacing,
            data,
        }
    }

    /// Trilinear interpolation of the three components at `p` (m) between cell centres,
    /// clamped to the outermost centres; solid cells count with their value 0, so next to a
    /// wall the sample falls linearly toward it.
    pub fn sample(&self, p: [f64; 3]) -> [f64; 3] {
        let mut idx = [0usize; 3];
        let mut t = [0.0; 3];
        for a in 0..3 {
            let n = self.dims[a];
            let f = ((p[a] - self.origin[a]) / self.spacing[a] - 0.5).clamp(0.0, (n - 1) as f64);
            let i = (f.floor() as usize).min(n.saturating_sub(2));
            idx[a] = i;
            t[a] = if n > 1 { f - i as f64 } else { 0.0 };
        }
        let [nx, ny, nz] = self.dims;
        let mut out = [0.0; 3];
        for dk in 0..2 {
            for dj in 0..2 {
                for di in 0..2 {
                    let (i, j, k) = (
                        (idx[0] + di).min(nx - 1),
                        (idx[1] + dj).min(ny - 1),
                        (idx[2] + dk).min(nz - 1),
                    );
                    let wgt = [di, dj, dk]
                        .iter()
                        .zip(&t)
                        .map(|(&d, &t)| if d == 1 { t } else { 1.0 - t })
                        .product::<f64>();
                    let n = 3 * ((k * ny + j) * nx + i);
                    for (c, o) in out.iter_mut().enumerate() {
                        *o += wgt * self.data[n + c];
                    }
                }
            }
        }
        out
    }
}

/// Inflow perturbation amplitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Perturbation {
    /// The measured σ_u/U of each height.
    Measured,
    /// A fixed fraction of the local speed (the solver's default is 0.05).
    Fixed(f64),
}

/// Settings of a measured case's run. Lengths are in the case's scale L (the building width b
/// for AIJ Case A, the cube side H for the other two); each case module gives its defaults.
#[derive(Clone, Debug)]
pub struct CaseSettings {
    /// L at full scale, m.
    pub length_m: f64,
    /// Horizontal and vertical cells per L.
    pub cells_per_l: f64,
    pub dz_cells_per_l: f64,
    /// Domain extent in L; what it is measured from is the case's.
    pub extent: Extent,
    pub perturbation: Perturbation,
    /// Correlation length of the inflow perturbations in L (`None`: white in space).
    pub inflow_length_l: Option<f64>,
    /// Roughness length of ground and roofs, m; `None`: the case's rule.
    pub z0_m: Option<f64>,
    pub seed: u64,
    /// Smagorinsky constant C_s (the solver's 0.1; docs/cfd.md).
    pub smagorinsky: f64,
    /// Perturb the across-wind and vertical inflow too, with the measured σ_v, σ_w (needs
    /// `inflow_length_l`; docs/cfd.md, "three-component inflow").
    pub three_component: bool,
    /// The advected-value interpolant (the solver's default: the clamped cubic).
    pub interpolant: super::solver::Interpolant,
    /// Courant number, referred to the fastest inflow speed (the solver's rule).
    pub cfl: f64,
    /// Spin-up, minimum and maximum averaging, and the averaging window, in flow-through
    /// times; the window-to-window tolerance of the mean.
    pub spinup_t: f64,
    pub average_t: f64,
    pub max_average_t: f64,
    pub window_t: f64,
    pub mean_tol: f64,
}

impl CaseSettings {
    /// A case of this geometry with the shared run defaults: measured inflow intensity, white
    /// perturbations, the case's own z₀ rule, seed 0, C_s 0.1, the solver's interpolant,
    /// CFL 1.5, and a schedule of 1 T spin-up, 1–5 T of averaging in windows of T/4, 1 %.
    pub fn with_geometry(
        length_m: f64,
        cells_per_l: f64,
        dz_cells_per_l: f64,
        extent: Extent,
    ) -> Self {
        let d = super::defaults::defaults();
        CaseSettings {
            length_m,
            cells_per_l,
            dz_cells_per_l,
            extent,
            perturbation: Perturbation::Measured,
            inflow_length_l: None,
            z0_m: None,
            seed: 0,
            smagorinsky: d.solver.smagorinsky,
            three_component: false,
            interpolant: Default::default(),
            cfl: d.solver.cfl,
            spinup_t: d.schedule.spinup_without_precursor_flow_throughs,
            average_t: d.schedule.average_flow_throughs,
            max_average_t: d.schedule.max_average_flow_throughs,
            window_t: d.schedule.window_flow_throughs,
            mean_tol: d.schedule.mean_tol,
        }
    }

    /// The measured inflow at full scale (`scale` m per table unit) with this run's
    /// perturbation structure, and the solver's perturbation amplitude.
    pub fn inflow(&self, table: &InflowProfile, scale: f64) -> (InflowProfile, f64) {
        let mut profile = table.scaled(scale, 1.0);
        profile.length_scale = self.inflow_length_l.map(|l| l * self.length_m);
        if !self.three_component {
            profile.cross_intensity = None;
        }
        let amplitude = match self.perturbation {
            Perturbation::Measured => 0.05,
            Perturbation::Fixed(a) => {
                profile.intensity = None;
                a
            }
        };
        (profile, amplitude)
    }

    /// The schedule for a flow-through time of `t` s.
    pub fn schedule(&self, t: f64) -> super::run::Schedule {
        super::run::Schedule {
            precursor_s: 0.0,
            spinup_s: self.spinup_t * t,
            average_s: self.average_t * t,
            max_average_s: self.max_average_t.max(self.average_t) * t,
            window_s: self.window_t * t,
            mean_tol: self.mean_tol,
        }
    }

    /// Solver settings with roughness `z0` and perturbation amplitude `amplitude`.
    pub fn solver(&self, z0: f64, amplitude: f64) -> super::solver::SolverSettings {
        super::solver::SolverSettings {
            cfl: self.cfl,
            smagorinsky: self.smagorinsky,
            z0,
            perturbation: amplitude,
            divergence_tol: 1e-6,
            seed: self.seed,
            interpolant: self.interpolant,
            top: Default::default(),
        }
    }

    /// The settings block of a case's results.json.
    pub fn to_json(&self, z0: f64, flow_through_s: f64) -> serde_json::Value {
        serde_json::json!({
            "z0_m": z0,
            "perturbation": match self.perturbation {
                Perturbation::Measured => serde_json::json!("measured sigma_u/U of the inflow"),
                Perturbation::Fixed(a) => serde_json::json!(a),
            },
            "inflow_length_L": self.inflow_length_l,
            "seed": self.seed,
            "smagorinsky": self.smagorinsky,
            "three_component_inflow": self.three_component,
            "interpolant": self.interpolant,
            "cfl": self.cfl,
            "spinup_T": self.spinup_t,
            "average_T": self.average_t,
            "window_T": self.window_t,
            "mean_tol": self.mean_tol,
            "flow_through_s": flow_through_s,
        })
    }
}

/// What a measured case hands to the solver: its domain, reference wind, measured inflow,
/// settings and where the mean field goes.
pub struct CaseRun<'a> {
    /// Short name for the log lines, e.g. "aij-a".
    pub label: &'a str,
    /// The sidecar's description of the geometry.
    pub source: &'a str,
    pub domain: &'a Domain,
    pub wind: crate::wind::Wind,
    pub profile: &'a InflowProfile,
    pub solver: super::solver::SolverSettings,
    pub schedule: super::run::Schedule,
    pub field_path: &'a Path,
}

/// Run the case's CFD, or with `reuse` take the field already at its path, and read the mean
/// field back, checked against the grid. Returns the run's sidecar (`None` when reused) and
/// the field, (nz, ny, nx, 3) in C order.
pub fn run_or_reuse(
    c: &CaseRun,
    resume: bool,
    reuse: bool,
    progress: bool,
) -> Result<(Option<serde_json::Value>, Vec<f64>)> {
    let sidecar = if reuse && c.field_path.exists() {
        eprintln!("{}: reusing {}", c.label, c.field_path.display());
        None
    } else {
        let cfg = super::run::RunConfig {
            out: c.field_path.to_path_buf(),
            solver: c.solver,
            schedule: c.schedule.clone(),
            resume,
            progress,
            checkpoint_every_s: 60.0,
            source_city: c.source.into(),
        };
        let summary = super::run::execute_with_profile(c.domain, c.wind, &cfg, Some(c.profile))?;
        Some(summary.sidecar)
    };
    let what = format!("the {} mean field", c.label);
    let arr = crate::io::npy::read_vector_field(c.field_path, &what)?;
    let [nx, ny, nz] = c.domain.dims;
    if arr.shape[..3] != [nz, ny, nx] {
        return Err(Error::bad_file(
            c.field_path,
            format!(
                "has shape {:?}, not this grid's ({nz}, {ny}, {nx}, 3)",
                arr.shape
            ),
            "run without --reuse to recompute it for these settings",
        ));
    }
    Ok((sidecar, arr.data))
}

/// Extent of the computational domain around one building of width b at the origin, in b.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Extent {
    pub upstream: f64,
    pub downstream: f64,
    pub lateral: f64,
    pub top: f64,
}

/// An axis-aligned box [x0, x1] × [y0, y1] × [0, h], m.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Block {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub h: f64,
}

/// The simulation domain: x from −upstream·b to downstream·b, y within ±lateral·b, z up to
/// top·b, cells dx = dy and dz; a cell is solid when its centre lies inside a block.
pub fn block_domain(b: f64, ext: Extent, dx: f64, dz: f64, blocks: &[Block]) -> Result<Domain> {
    let cells = |len: f64, h: f64| (len / h).round().max(1.0) as usize;
    let nx = cells((ext.upstream + ext.downstream) * b, dx);
    let ny = cells(2.0 * ext.lateral * b, dx);
    let nz = cells(ext.top * b, dz);
    super::run::ensure_fits(nx, ny, nz)?;
    let origin = [-ext.upstream * b, -ext.lateral * b, 0.0];
    let mut solid = vec![0u8; nx * ny * nz];
    let mut h_max: f64 = 0.0;
    for k in 0..nz {
        let z = (k as f64 + 0.5) * dz;
        for j in 0..ny {
            let y = origin[1] + (j as f64 + 0.5) * dx;
            for i in 0..nx {
                let x = origin[0] + (i as f64 + 0.5) * dx;
                let inside = blocks
                    .iter()
                    .any(|bl| z < bl.h && x > bl.x[0] && x < bl.x[1] && y > bl.y[0] && y < bl.y[1]);
                if inside {
                    solid[(k * ny + j) * nx + i] = 1;
                    h_max = h_max.max((k + 1) as f64 * dz);
                }
            }
        }
    }
    Ok(Domain {
        dims: [nx, ny, nz],
        spacing: [dx, dx, dz],
        origin,
        margin: [0, 0],
        solid,
        delivered_nz: nz,
        h_max,
    })
}

/// Roughness length of the log law U = (u*/κ) ln(z/z₀) fitted by least squares to the profile
/// points at or below `z_max`, in the profile's length unit.
pub fn log_law_z0(p: &InflowProfile, z_max: f64) -> Option<f64> {
    let pts: Vec<(f64, f64)> =
        p.z.iter()
            .zip(&p.u)
            .filter(|&(&z, _)| z <= z_max)
            .map(|(&z, &u)| (z.ln(), u))
            .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let slope = sxy / sxx;
    (slope > 0.0).then(|| (mx - my / slope).exp())
}

/// Where the mean streamwise velocity along a line, sampled at increasing `x` with values
/// `u`, first turns from negative (reverse flow) to non-negative, by linear interpolation;
/// `None` if it never does.
pub fn reattachment(x: &[f64], u: &[f64]) -> Option<f64> {
    let mut seen_reverse = false;
    for i in 0..x.len() {
        if u[i] < 0.0 {
            seen_reverse = true;
        } else if seen_reverse && i > 0 {
            let (x0, x1, u0, u1) = (x[i - 1], x[i], u[i - 1], u[i]);
            return Some(x0 + (x1 - x0) * (-u0) / (u1 - u0));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_an_aij_result_sheet() {
        let text = ",x/b,y/b,z ,U(m/s),V(m/s),W(m/s),σu(m/s),σv(m/s),σw(m/s),k(m2/s2)\n\
                    1.0,-0.75,0.0,0.125,0.208,-0.088,-0.667,0.878,0.478,0.907,0.91\n\
                    2.0,0.75,-0.25,1.25,-0.641,-0.077,0.318,0.624,0.753,0.409,0.56\n";
        let p = parse_aij_points(text, "vertical").unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].pos_b, [-0.75, 0.0, 0.125]);
        assert_eq!(p[0].obs, [0.208, -0.088, -0.667]);
        assert_eq!(p[1].pos_b, [0.75, -0.25, 1.25]);
        assert_eq!(p[1].section, "vertical");
        let txt = "#x/b    y/b     z/b     U       V       W       SigmaU  SigmaV  SigmaW  k\n\
                   -0.750 \t0.000 \t1.250 \t1.514 \t0.091 \t0.061 \t0.601 \t0.624 \t0.537 \t0.519 \n\n\n";
        let t = parse_aij_points(txt, "h").unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].pos_b, [-0.75, 0.0, 1.25]);
        assert_eq!(t[0].obs, [1.514, 0.091, 0.061]);
        assert!(parse_aij_points(",x/b\n", "v").is_err());
        assert!(parse_aij_points("1,2,3\n", "v").is_err());
    }

    #[test]
    fn parses_the_aij_inflow_sheet() {
        let text = "\n,z/b,U(m/s),σu(m/s),σv(m/s),σw(m/s),k(m2/s2)\n\
                    ,0.0625,2.745,0.663,0.518,0.19,0.37\n,0.125,2.935,0.669,0.545,0.234,0.40\n";
        let p = parse_aij_inflow(text).unwrap();
        assert_eq!(p.z, vec![0.0625, 0.125]);
        assert_eq!(p.u, vec![2.745, 2.935]);
        let ti = p.intensity.unwrap();
        assert!((ti[0] - 0.663 / 2.745).abs() < 1e-15);
    }

    #[test]
    fn hit_rate_matches_a_hand_worked_example() {
        // O:  1.0   -0.5   0.02   2.0   0.1
        // P:  1.2   -0.7   0.04   1.0   0.2
        // |P−O|: 0.2 0.2 0.02 1.0 0.1 ; D|O| (D = 0.25): 0.25 0.125 0.005 0.5 0.025
        // hit by D: yes no no no no; hit by W = 0.03: no no yes no no → 2 of 5.
        let o = [1.0, -0.5, 0.02, 2.0, 0.1];
        let p = [1.2, -0.7, 0.04, 1.0, 0.2];
        let (h, n, q) = hit_rate(&p, &o, 0.25, 0.03);
        assert_eq!((h, n), (2, 5));
        assert!((q - 0.4).abs() < 1e-15);
        // W = 0.1 adds the last point (|P−O| = 0.1 within rounding of 0.2 − 0.1).
        assert_eq!(hit_rate(&p, &o, 0.25, 0.1 + 1e-12).0, 3);
        assert_eq!(hit_rate(&o, &o, 0.0, 0.0).0, 5);
    }

    #[test]
    fn trilinear_sampling_reproduces_a_linear_field_exactly() {
        // u = 1 + 2x − y + 0.5z, v = x y (bilinear, also exact), w = 3 at cell centres.
        let (dims, origin, spacing) = ([5, 4, 3], [-10.0, 2.0, 0.0], [2.0, 3.0, 1.5]);
        let mut data = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let x = origin[0] + (i as f64 + 0.5) * spacing[0];
                    let y = origin[1] + (j as f64 + 0.5) * spacing[1];
                    let z = (k as f64 + 0.5) * spacing[2];
                    data.extend([1.0 + 2.0 * x - y + 0.5 * z, x * y, 3.0]);
                }
            }
        }
        let f = CentredField {
            dims,
            origin,
            spacing,
            data: &data,
        };
        for p in [
            [-7.3, 5.1, 1.9],
            [-9.0, 3.5, 0.75],
            [-1.0, 12.5, 3.75],
            [-4.2, 8.8, 2.2],
        ] {
            let s = f.sample(p);
            let u = 1.0 + 2.0 * p[0] - p[1] + 0.5 * p[2];
            assert!((s[0] - u).abs() < 1e-12, "{s:?} vs {u}");
            assert!((s[1] - p[0] * p[1]).abs() < 1e-12);
            assert!((s[2] - 3.0).abs() < 1e-12);
        }
        // Outside the outermost centres the value is clamped.
        let s = f.sample([-20.0, 2.0, 0.0]);
        assert!((s[0] - (1.0 + 2.0 * -9.0 - 3.5 + 0.375)).abs() < 1e-12);
    }

    #[test]
    fn block_domain_voxelizes_by_cell_centres() {
        let b = 20.0;
        let ext = Extent {
            upstream: 2.0,
            downstream: 3.0,
            lateral: 2.0,
            top: 4.0,
        };
        let blocks = [Block {
            x: [-10.0, 10.0],
            y: [-10.0, 10.0],
            h: 40.0,
        }];
        let d = block_domain(b, ext, 5.0, 2.0, &blocks).unwrap();
        assert_eq!(d.dims, [20, 16, 40]);
        // Faces at −10 and 10 m: 4 × 4 cells across, 20 layers up.
        assert_eq!(d.solid.iter().filter(|&&s| s != 0).count(), 4 * 4 * 20);
        // On 4 m cells the centres at ±10 m lie on the block's faces and stay fluid.
        let d = block_domain(b, ext, 4.0, 2.0, &blocks).unwrap();
        assert_eq!(d.dims, [25, 20, 40]);
        assert_eq!(d.solid.iter().filter(|&&s| s != 0).count(), 4 * 4 * 20);
        assert_eq!(d.h_max, 40.0);
        assert_eq!(d.origin, [-40.0, -40.0, 0.0]);
    }

    #[test]
    fn log_law_fit_recovers_z0_and_reattachment_interpolates() {
        let z0: f64 = 0.01;
        let z = vec![0.5, 1.0, 2.0, 5.0, 10.0];
        let u = z.iter().map(|z| 0.5 * (z / z0).ln()).collect();
        let p = InflowProfile::new(z, u, None).unwrap();
        assert!((log_law_z0(&p, 10.0).unwrap() - z0).abs() < 1e-12);
        let x = [0.5, 1.0, 1.5, 2.0];
        assert_eq!(reattachment(&x, &[-1.0, -0.5, 0.5, 1.0]), Some(1.25));
        assert_eq!(reattachment(&x, &[1.0, 0.5, 0.5, 1.0]), None);
    }
}
