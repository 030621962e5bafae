//! `geowind cfd-validate compare | rotate-city`: self-consistency checks of CFD fields
//! (yaw symmetry, seed noise floor, speed similarity). Protocol: docs/cfd-validation.md.

use crate::cfd::measured::{CaseSettings, Extent, Perturbation};
use crate::cfd::solver::Interpolant;
use crate::cfd::validate::{self, Field};
use crate::city::{self, City, rotate::rotate_quarter};
use crate::error::{Error, Result};
use crate::io::{npy, sidecar::Sidecar};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Subcommand, Debug)]
pub enum CfdValidateCmd {
    /// Compare two CFD fields over the fluid cells of a height band.
    #[command(
        long_about = "Compare field A against the reference field B over the cells that are \
    fluid in both (nonzero vector) with centres in the band.\n\n\
    Prints eps_vec = ‖w̃_B − w̃_A‖₂ / ‖w̃_B‖₂ with w̃ = w / U (U the speed in each sidecar; for equal \
    speeds the plain relative L2 difference), the mean and largest angle between w̃_A and w̃_B in \
    degrees, the cell count and the count of band cells solid in only one field.\n\n\
    --a-quarter-turns Q: A was computed on the city rotated by Q × 90° counter-clockwise (see \
    rotate-city) with the wind direction reduced by Q × 90°; A is rotated back (indices and \
    vectors) before comparing.\n\n\
    Example (yaw symmetry): geowind cfd-validate compare --a rot_4_180.npy --a-quarter-turns 1 \
    --b ci_4_270.npy"
    )]
    Compare(CompareArgs),
    /// Write a city rotated by quarter turns counter-clockwise (exact index permutation).
    RotateCity(RotateArgs),
    /// Run a wind-tunnel case and score the CFD against its measurements.
    #[command(
        long_about = "Build a measured case on the grid, run the CFD with the measured inflow \
    profile, sample the time mean at the measurement points (trilinear) and write OUT/results.json \
    (hit rates after VDI 3783-9 with D = 0.25, W = 0.03 U_H; recirculation length; every point) and \
    PNG profiles. An interrupted run continues with --resume; \
    --reuse scores an existing field without running.\n\n\
    Cases: aij-a (AIJ Case A, the 1:1:2 block; field OUT/aij_a_cfd.npy) and martinuzzi (the \
    Martinuzzi & Tropea cube in a 2H channel, ERCOFTAC 6.3; field OUT/martinuzzi_cfd.npy, \
    velocities / the bulk velocity U_b) and epa (the EPA 7 × 11 cube array of Brown et al. 2000; \
    field OUT/epa_cfd.npy).\n\n\
    Example: geowind cfd-validate measured --case aij-a --data /work/shared/data/validation/aij-case-a \
    --out out/aij-a"
    )]
    Measured(Box<MeasuredArgs>),
}

#[derive(Args, Debug)]
pub struct MeasuredArgs {
    /// The case: aij-a, martinuzzi or epa.
    #[arg(long, value_name = "CASE")]
    pub case: String,
    /// Folder with the case's measured data (aij-a: the sheets of AIJ Case A; martinuzzi:
    /// the m???_XXZZ.dat and f???_XXZZ.dat profiles of ERCOFTAC case 6.3; epa: a folder with
    /// 7x11array.shp and BROWN2000.zip unpacked, see docs/cfd-validation.md).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The case's length scale b at full scale, metres: the building width for aij-a
    /// (default 20), the cube side H for martinuzzi (default 25) and epa (default 15).
    #[arg(long, value_name = "METRES")]
    pub b: Option<f64>,
    /// Horizontal cells per b (default 10; 8 for epa).
    #[arg(long, value_name = "N")]
    pub cells_per_b: Option<f64>,
    /// Vertical cells per b (default: as --cells-per-b for aij-a, 16 for martinuzzi, 10 for
    /// epa).
    #[arg(long, value_name = "N")]
    pub dz_cells_per_b: Option<f64>,
    /// Inflow perturbation amplitude: "measured" (σu/U of the inflow sheet) or a fraction.
    #[arg(long, value_name = "measured|FRACTION", default_value = "measured")]
    pub perturbation: String,
    /// Correlation length of the inflow perturbations in b, across the inflow plane (and
    /// L / U_H in time); default: white in space, as in geowind cfd.
    #[arg(long, value_name = "B")]
    pub inflow_length: Option<f64>,
    /// Roughness length of ground and roof in metres (default: log-law fit of the measured
    /// inflow below the roof for aij-a, below 0.3 H for martinuzzi; smooth, 1e-4 H, for epa).
    #[arg(long, value_name = "METRES")]
    pub z0: Option<f64>,
    /// Domain extent in b: UPSTREAM,DOWNSTREAM,LATERAL,TOP (default 4,8,4,8 for aij-a, from
    /// the building centre; 3,10,4.5,2 for martinuzzi, from the cube's front face, the top
    /// being the channel height; 3.33,22,12,8 for epa, from the array's leading edge, the
    /// inflow at X = -500 mm).
    #[arg(long, value_name = "U,D,L,T")]
    pub extent: Option<String>,
    /// Spin-up, flow-through times (default 1 for aij-a, 2 for martinuzzi).
    #[arg(long, value_name = "T")]
    pub spinup: Option<f64>,
    /// Minimum averaging, flow-through times (default 1 for aij-a, 2 for martinuzzi).
    #[arg(long, value_name = "T")]
    pub average: Option<f64>,
    /// Seed of the inflow perturbations.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Perturb the across-wind and vertical inflow components too, with the measured σ_v and
    /// σ_w (needs --inflow-length; docs/cfd.md, "three-component inflow").
    #[arg(long)]
    pub three_component: bool,
    /// Advected-value interpolant: clamped-cubic (Catmull–Rom clamped to the cell's corners,
    /// geowind cfd's since solver version 4) or monotone-cubic (version 3's), for comparisons.
    #[arg(long, value_name = "NAME", default_value = "clamped-cubic")]
    pub interpolant: String,
    /// Courant number of the step (geowind cfd's default 1.5; for the cube case referred to
    /// the approach flow's peak), for sensitivity studies.
    #[arg(long, value_name = "C", default_value_t = 1.5)]
    pub cfl: f64,
    /// Smagorinsky constant C_s, for sensitivity studies (geowind cfd always uses 0.1).
    #[arg(long, value_name = "CS", default_value_t = 0.1)]
    pub smagorinsky: f64,
    /// Continue an interrupted run from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Score the existing field in OUT without running the CFD.
    #[arg(long)]
    pub reuse: bool,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Field to test (.npy float32 (nz, ny, nx, 3) with sidecar).
    #[arg(long, value_name = "A.npy")]
    pub a: PathBuf,
    /// Reference field (.npy float32 (nz, ny, nx, 3) with sidecar).
    #[arg(long, value_name = "B.npy")]
    pub b: PathBuf,
    /// A was computed on the city rotated by this many quarter turns CCW; rotate it back.
    #[arg(
        long,
        value_name = "Q",
        default_value_t = 0,
        allow_hyphen_values = true
    )]
    pub a_quarter_turns: i32,
    /// Height band LO,HI in metres (cell centres).
    #[arg(long, value_name = "LO,HI", default_value = "30,120")]
    pub band: String,
}

#[derive(Args, Debug)]
pub struct RotateArgs {
    /// City height map (.npy (ny, nx) with sidecar).
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Quarter turns counter-clockwise.
    #[arg(
        long,
        value_name = "Q",
        default_value_t = 1,
        allow_hyphen_values = true
    )]
    pub quarter_turns: i32,
    /// Output height map (.npy + sidecar).
    #[arg(long, value_name = "OUT.npy")]
    pub out: PathBuf,
}

pub fn run(cmd: CfdValidateCmd) -> Result<()> {
    match cmd {
        CfdValidateCmd::Compare(a) => compare(a),
        CfdValidateCmd::RotateCity(a) => rotate_city(a),
        CfdValidateCmd::Measured(a) => measured(*a),
    }
}

fn measured(a: MeasuredArgs) -> Result<()> {
    use crate::cfd::{measured_array as array, measured_case as aij, measured_cube as cube};
    let (case, defaults) = match a.case.as_str() {
        "aij-a" => (Case::Aij, aij::aij_defaults()),
        "martinuzzi" => (Case::Cube, cube::cube_defaults()),
        "epa" => (Case::Array, array::array_defaults()),
        other => {
            return Err(Error::bad_arg(
                "--case",
                format!("{other}: not a case here"),
                "give --case aij-a, martinuzzi or epa",
            ));
        }
    };
    let st = settings(&a, defaults)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let progress = !a.quiet;
    let r = match case {
        Case::Aij => {
            let data = aij::load_aij(&a.data)?;
            aij::run_aij(&data, &st, &a.out, a.resume, a.reuse, progress)?
        }
        Case::Cube => {
            let data = cube::load_cube(&a.data)?;
            cube::run_cube(&data, &st, &a.out, a.resume, a.reuse, progress)?
        }
        Case::Array => {
            let data = array::load_array(&a.data)?;
            array::run_array(&data, &st, &a.out, a.resume, a.reuse, progress)?
        }
    };
    print_summary(case, &r);
    println!("wrote {}", a.out.join("results.json").display());
    Ok(())
}

#[derive(Clone, Copy, PartialEq)]
enum Case {
    Aij,
    Cube,
    Array,
}

/// The case's defaults with the flags given on the command line, checked.
fn settings(a: &MeasuredArgs, mut st: CaseSettings) -> Result<CaseSettings> {
    let pos = |flag: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(Error::bad_arg(
                flag,
                format!("{v} is not positive"),
                "give a positive number",
            ))
        }
    };
    if let Some(b) = a.b {
        st.length_m = pos("--b", b)?;
    }
    if let Some(n) = a.cells_per_b {
        st.cells_per_l = pos("--cells-per-b", n)?;
        // AIJ Case A's vertical cells follow the horizontal ones unless given.
        if a.case == "aij-a" {
            st.dz_cells_per_l = st.cells_per_l;
        }
    }
    if let Some(n) = a.dz_cells_per_b {
        st.dz_cells_per_l = pos("--dz-cells-per-b", n)?;
    }
    if let Some(t) = a.spinup {
        st.spinup_t = pos("--spinup", t)?;
    }
    if let Some(t) = a.average {
        st.average_t = pos("--average", t)?;
    }
    st.perturbation = if a.perturbation == "measured" {
        Perturbation::Measured
    } else {
        match a.perturbation.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Perturbation::Fixed(v),
            _ => {
                return Err(Error::bad_arg(
                    "--perturbation",
                    format!("{} is neither \"measured\" nor a fraction", a.perturbation),
                    "give --perturbation measured or e.g. --perturbation 0.05",
                ));
            }
        }
    };
    if let Some(text) = a.extent.as_deref() {
        let ext: Vec<f64> = text
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == 4 && v.iter().all(|x| x.is_finite() && *x > 0.0))
            .ok_or_else(|| {
                Error::bad_arg(
                    "--extent",
                    format!("{text} is not four positive numbers"),
                    "give UPSTREAM,DOWNSTREAM,LATERAL,TOP in b, e.g. --extent 4,8,4,8",
                )
            })?;
        st.extent = Extent {
            upstream: ext[0],
            downstream: ext[1],
            lateral: ext[2],
            top: ext[3],
        };
    }
    st.inflow_length_l = a
        .inflow_length
        .map(|l| pos("--inflow-length", l))
        .transpose()?;
    if a.three_component && a.inflow_length.is_none() {
        return Err(Error::bad_arg(
            "--three-component",
            "needs correlated perturbations, and --inflow-length is not given",
            "add e.g. --inflow-length 1 (one b)",
        ));
    }
    st.three_component = a.three_component;
    if !(a.smagorinsky.is_finite() && (0.0..=0.5).contains(&a.smagorinsky)) {
        return Err(Error::bad_arg(
            "--smagorinsky",
            format!("{} is not a constant between 0 and 0.5", a.smagorinsky),
            "give e.g. --smagorinsky 0.1 (the solver's default)",
        ));
    }
    st.smagorinsky = a.smagorinsky;
    st.cfl = pos("--cfl", a.cfl)?;
    st.interpolant = match a.interpolant.as_str() {
        "clamped-cubic" => Interpolant::ClampedCubic,
        "monotone-cubic" => Interpolant::MonotoneCubic,
        other => {
            return Err(Error::bad_arg(
                "--interpolant",
                format!("{other}: not an interpolant"),
                "give --interpolant clamped-cubic or monotone-cubic",
            ));
        }
    };
    st.z0_m = a.z0;
    st.seed = a.seed;
    Ok(st)
}

fn print_hits(h: &serde_json::Value, names: &[&str]) {
    for c in names {
        println!(
            "hit rate {c}: q = {:.3} ({} of {} points; W = 0.01: q = {:.3})",
            h[c]["all"]["q"].as_f64().unwrap_or(f64::NAN),
            h[c]["all"]["hits"],
            h[c]["all"]["points"],
            h[c]["all_W0.01"]["q"].as_f64().unwrap_or(f64::NAN),
        );
    }
}

/// The case's hit rates and lengths, from its results.json value.
fn print_summary(case: Case, r: &serde_json::Value) {
    let h = &r["hit_rate"]["by_component"];
    let q = |c: &str, part: &str| h[c][part]["q"].as_f64().unwrap_or(f64::NAN);
    match case {
        Case::Aij => {
            print_hits(h, &["U", "V", "W"]);
            for (section, _) in &crate::cfd::measured_case::AIJ_FILES[1..] {
                println!("  U, {section}: q = {:.3}", q("U", section));
            }
            let xr = &r["recirculation_length_b"];
            println!(
                "recirculation length behind the rear face: ours {} b, measured {} b",
                xr["ours"], xr["measured_interpolated"]
            );
        }
        Case::Cube => {
            print_hits(h, &["U", "V (vertical)", "W (spanwise)"]);
            println!(
                "  U up to 1.5 H: q = {:.3}; at the inflow station: q = {:.3}",
                q("U", "z_up_to_1.5H"),
                q("U", "inflow_station"),
            );
            for (what, key) in [
                (
                    "front separation ahead of the front face",
                    "front_separation_H",
                ),
                ("reattachment behind the rear face", "reattachment_length_H"),
            ] {
                println!(
                    "{what}: ours {} H, measured {} H",
                    r[key]["ours"], r[key]["measured"]
                );
            }
        }
        Case::Array => {
            print_hits(h, &["U", "V", "W"]);
            for part in ["vertical", "lateral", "within_array"] {
                println!(
                    "  U, {part}: q = {:.3} ({} points)",
                    q("U", part),
                    h["U"][part]["points"]
                );
            }
        }
    }
}

fn read_field(path: &Path) -> Result<(Field, f64)> {
    let arr = npy::read_vector_field(path, "a CFD field")?;
    let sc = Sidecar::read_for(path)?.ok_or_else(|| {
        Error::bad_file(
            path,
            "has no sidecar .json",
            "keep the .json that geowind cfd wrote beside the field",
        )
    })?;
    let missing = |what: &str| {
        Error::bad_file(
            &crate::io::sidecar::path_for(path),
            format!("has no {what}"),
            "give a field written by geowind cfd",
        )
    };
    let dz = sc.dz.ok_or_else(|| missing("\"dz\""))?;
    let speed = sc.wind.ok_or_else(|| missing("\"wind\""))?.speed;
    Ok((
        Field {
            nz: arr.shape[0],
            ny: arr.shape[1],
            nx: arr.shape[2],
            dz,
            data: arr.data,
        },
        speed,
    ))
}

fn compare(args: CompareArgs) -> Result<()> {
    let [lo, hi] = super::parse_band("--band", &args.band)?;
    let (a, u_a) = read_field(&args.a)?;
    let (b, u_b) = read_field(&args.b)?;
    let a = validate::rotate_field_quarter(&a, -args.a_quarter_turns);
    if (a.nx, a.ny, a.nz) != (b.nx, b.ny, b.nz) || a.dz != b.dz {
        return Err(Error::bad_arg(
            "--a",
            format!(
                "grid {} × {} × {} (dz {}) after rotating back differs from --b's {} × {} × {} (dz {})",
                a.nx, a.ny, a.nz, a.dz, b.nx, b.ny, b.nz, b.dz
            ),
            "compare fields of the same city (and give --a-quarter-turns for a rotated one)",
        ));
    }
    let c = validate::compare(&a, u_a, &b, u_b, lo, hi);
    if c.cells == 0 {
        return Err(Error::bad_arg(
            "--band",
            format!("no fluid cell of the fields has its centre in {lo}–{hi} m"),
            "choose a band inside the fields' height",
        ));
    }
    println!("a: {} (U = {u_a} m/s)", args.a.display());
    println!("b: {} (U = {u_b} m/s)", args.b.display());
    println!("band: {lo}–{hi} m, fluid cells: {}", c.cells);
    println!("mask_mismatch: {}", c.mask_mismatch);
    println!("eps_vec: {:.6}", c.eps_vec);
    println!("alpha_mean_deg: {:.4}", c.alpha_mean_deg);
    println!("alpha_max_deg: {:.4}", c.alpha_max_deg);
    Ok(())
}

fn rotate_city(args: RotateArgs) -> Result<()> {
    let (c, notes) = city::load(&args.city, None, crate::grid::DEFAULT_DZ)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let City::Heights(h) = c else {
        return Err(Error::bad_file(
            &args.city,
            "is 3D occupancy; only height maps can be rotated here",
            "give a (ny, nx) height map",
        ));
    };
    let r = rotate_quarter(&h, args.quarter_turns);
    let mut extra = serde_json::Map::new();
    extra.insert(
        "rotated_from".into(),
        args.city.display().to_string().into(),
    );
    extra.insert("quarter_turns_ccw".into(), args.quarter_turns.into());
    r.save(&args.out, extra)?;
    println!(
        "{}: {} × {} cells, rotated {} × 90° counter-clockwise",
        args.out.display(),
        r.nx,
        r.ny,
        args.quarter_turns
    );
    Ok(())
}
