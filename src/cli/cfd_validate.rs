//! `geowind cfd-validate compare | rotate-city`: self-consistency checks of CFD fields
//! (yaw symmetry, seed noise floor, speed similarity). Protocol: docs/cfd-validation.md.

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
