//! `geowind export vtk`: wind fields, buildings and plans as VTK XML files for ParaView.

use crate::city;
use crate::error::{Error, Result};
use crate::export::vtk;
use clap::{ArgGroup, Args, Subcommand};
use std::path::{Path, PathBuf};

/// Top of the exported voxel grid, metres: the feature grid's height (configs/features.toml).
const DEFAULT_TOP: f64 = 150.0;

#[derive(Subcommand, Debug)]
pub enum ExportCmd {
    /// Write a wind field, a city's buildings, or planned trajectories as VTK XML for ParaView.
    #[command(long_about = "Write one input as a VTK XML file (docs/export.md):\n\n\
    --wind F.npy --out F.vti: ImageData, point data at the cell centres (Origin = grid origin + \
    half a cell): \"velocity\" (Float32 × 3, m/s) and \"speed\" (Float32); NaN cells stay NaN.\n\n\
    --city F.npy --out F_buildings.vti: ImageData cell data \"occupancy\" (UInt8, 1 = building) \
    on the voxel grid (--dz, up to --top); --surfaces F.vtp also writes the exposed voxel faces.\n\n\
    --plan plan.json [--plan other.json ...] --out plan.vtp: PolyData, one polyline per plan, \
    point data time, speed, airspeed, power, velocity.\n\n\
    Files use raw appended binary data (header_type UInt64, little endian).\n\n\
    Example: geowind export vtk --wind out/wind.npy --out out/wind.vti")]
    #[command(group(ArgGroup::new("input").required(true).args(["wind", "city", "plan"])))]
    Vtk(VtkArgs),
    /// Write a plan's trajectory as CSV, GeoJSON or a QGroundControl mission.
    #[command(
        long_about = "Write the trajectory of a plan.json (docs/export.md, \"Plans as \
    CSV, GeoJSON and QGroundControl missions\"):\n\n\
    csv: t,x,y,z,vx,vy,vz,airspeed,power per node (s, m, m/s, W; airspeed and power under the \
    planning wind, as plan.json stores them).\n\n\
    geojson: a LineString with [lon, lat, z] when the city's sidecar has a lon/lat georeference \
    (lonlat_origin, from `geowind city import`), else [x, y, z] in city metres with a note.\n\n\
    qgc: a QGroundControl .plan mission (waypoints at altitude relative to home, speed changes \
    where the ground speed changes by more than --speed-step); needs the lon/lat georeference.\n\n\
    Example: geowind export plan --plan plan.json --format geojson --out plan.geojson"
    )]
    Plan(PlanExportArgs),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanFormat {
    Csv,
    Geojson,
    Qgc,
}

#[derive(Args, Debug)]
pub struct PlanExportArgs {
    /// Plan written by `geowind plan --out`.
    #[arg(long, value_name = "P.json")]
    pub plan: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    pub format: PlanFormat,
    /// City whose sidecar holds the georeference [default: the plan's "city"].
    #[arg(long, value_name = "F.npy")]
    pub city: Option<PathBuf>,
    /// qgc: emit a speed change when the ground speed differs from the last by more than this, m/s.
    #[arg(
        long,
        default_value_t = 0.5,
        value_name = "M/S",
        allow_hyphen_values = true
    )]
    pub speed_step: f64,
    /// Output file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct VtkArgs {
    /// Wind field (.npy float32/float64, (nz, ny, nx, 3)); spacing and origin from its sidecar.
    #[arg(long, value_name = "F.npy")]
    pub wind: Option<PathBuf>,
    /// City height map (.npy, (ny, nx)) or 3D occupancy (.npy bool/uint8, (nz, ny, nx)).
    #[arg(long, value_name = "F.npy")]
    pub city: Option<PathBuf>,
    /// Plan written by `geowind plan --out`; repeat for several trajectories in one file.
    #[arg(long, value_name = "plan.json")]
    pub plan: Vec<PathBuf>,
    /// Output file: .vti for --wind and --city, .vtp for --plan.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// With --city: also write the buildings' exposed voxel faces as PolyData (.vtp).
    #[arg(long, value_name = "F.vtp")]
    pub surfaces: Option<PathBuf>,
    /// With --city: horizontal cell size in metres, overriding the sidecar.
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// With --city: vertical voxel size in metres [default: 1.5].
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub dz: Option<f64>,
    /// With --city: top of the voxel grid in metres above ground [default: 150].
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub top: Option<f64>,
}

pub fn run(c: ExportCmd) -> Result<()> {
    match c {
        ExportCmd::Vtk(a) => run_vtk(a),
        ExportCmd::Plan(a) => run_plan(a),
    }
}

fn run_plan(a: PlanExportArgs) -> Result<()> {
    use crate::export::plan as xp;
    if !(a.speed_step.is_finite() && a.speed_step >= 0.0) {
        return Err(Error::bad_arg(
            "--speed-step",
            format!("{} is not a speed difference", a.speed_step),
            "give m/s, 0 or more, e.g. --speed-step 0.5",
        ));
    }
    let plan = xp::PlanDoc::load(&a.plan)?;
    let g = xp::georef_of(&plan, a.city.as_deref())?;
    let text = match a.format {
        PlanFormat::Csv => xp::to_csv(&plan),
        PlanFormat::Geojson => {
            if let xp::Georef::Local { why } = &g {
                eprintln!("note: writing local city-frame metres, not lon/lat: {why}");
            }
            serde_json::to_string_pretty(&xp::to_geojson(&plan, &g)).expect("JSON serializes")
                + "\n"
        }
        PlanFormat::Qgc => match xp::to_qgc(&plan, &g, a.speed_step) {
            Ok(v) => serde_json::to_string_pretty(&v).expect("JSON serializes") + "\n",
            Err(why) => {
                return Err(Error::bad_arg(
                    "--format qgc",
                    format!("a QGroundControl mission needs a lon/lat georeference: {why}"),
                    "plan on a city imported from lon/lat GeoJSON (`geowind city import`), or pass \
                     --city with such a city; use --format csv or geojson for local coordinates",
                ));
            }
        },
    };
    let tmp = {
        let mut s = a.out.as_os_str().to_owned();
        s.push(".partial");
        PathBuf::from(s)
    };
    std::fs::write(&tmp, text).map_err(|e| Error::io(&a.out, e))?;
    std::fs::rename(&tmp, &a.out).map_err(|e| Error::io(&a.out, e))?;
    eprintln!(
        "export: {} nodes of {} as {} → {}",
        plan.nodes.len(),
        a.plan.display(),
        match a.format {
            PlanFormat::Csv => "CSV",
            PlanFormat::Geojson => "GeoJSON",
            PlanFormat::Qgc => "a QGroundControl mission",
        },
        a.out.display()
    );
    Ok(())
}

/// Check the extension before any work, so a typo does not produce a file ParaView would open
/// with the wrong reader.
fn want_ext(flag: &str, p: &Path, ext: &str, what: &str) -> Result<()> {
    let ok = p
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext));
    if ok {
        Ok(())
    } else {
        Err(Error::bad_arg(
            flag,
            format!("{} must end in .{ext} ({what})", p.display()),
            format!("name the output e.g. out.{ext}"),
        ))
    }
}

fn run_vtk(a: VtkArgs) -> Result<()> {
    // Refuse city-only options elsewhere rather than ignore them: a user who passes --dz with a
    // wind field expects it to do something. Checked here, not with clap's `requires`, which
    // did not reject `--wind F --dz 2` (clap 4.6) and would not print a fix line anyway.
    if a.city.is_none() {
        let given = [
            ("--surfaces", a.surfaces.is_some()),
            ("--cell", a.cell.is_some()),
            ("--dz", a.dz.is_some()),
            ("--top", a.top.is_some()),
        ];
        if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
            return Err(Error::bad_arg(
                flag,
                "applies only to --city",
                format!("leave {flag} out, or export a city with --city F.npy"),
            ));
        }
    }
    if let Some(w) = &a.wind {
        want_ext("--out", &a.out, "vti", "VTK ImageData")?;
        let f = vtk::load_wind(w)?;
        for n in f.notes.iter().chain(&f.nan_note) {
            eprintln!("note: {n}");
        }
        vtk::write_wind(&a.out, &f.grid, &f.data)?;
        let g = f.grid;
        eprintln!(
            "export: wind {} × {} × {} points (nx × ny × nz) → {}",
            g.nx,
            g.ny,
            g.nz,
            a.out.display()
        );
    } else if let Some(c) = &a.city {
        want_ext("--out", &a.out, "vti", "VTK ImageData")?;
        if let Some(s) = &a.surfaces {
            want_ext("--surfaces", s, "vtp", "VTK PolyData")?;
        }
        let dz = a.dz.unwrap_or(crate::grid::DEFAULT_DZ);
        let top = a.top.unwrap_or(DEFAULT_TOP);
        if !(dz.is_finite() && dz > 0.0) {
            return Err(Error::bad_arg(
                "--dz",
                format!("{dz} is not a positive cell height"),
                "give the vertical voxel size in metres, e.g. --dz 1.5",
            ));
        }
        if !(top.is_finite() && top > 0.0) {
            return Err(Error::bad_arg(
                "--top",
                format!("{top} is not a positive height"),
                "give the top of the voxel grid in metres, e.g. --top 150",
            ));
        }
        let (city, notes) = city::load(c, a.cell, dz)?;
        for n in notes {
            eprintln!("note: {n}");
        }
        let v = city::to_voxels(&city, dz, top)?;
        vtk::write_occupancy(&a.out, &v)?;
        let g = v.grid;
        eprintln!(
            "export: occupancy {} × {} × {} cells (nx × ny × nz) → {}",
            g.nx,
            g.ny,
            g.nz,
            a.out.display()
        );
        if let Some(s) = &a.surfaces {
            vtk::write_surfaces(s, &v)?;
            eprintln!("export: building surfaces → {}", s.display());
        }
    } else {
        want_ext("--out", &a.out, "vtp", "VTK PolyData")?;
        let plans = a
            .plan
            .iter()
            .map(|p| vtk::load_plan(p))
            .collect::<Result<Vec<_>>>()?;
        vtk::write_plans(&a.out, &plans)?;
        eprintln!(
            "export: {} trajectory line(s), {} points → {}",
            plans.len(),
            plans.iter().map(|p| p.len()).sum::<usize>(),
            a.out.display()
        );
    }
    Ok(())
}
