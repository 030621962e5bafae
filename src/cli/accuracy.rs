//! `geowind accuracy`: how close predicted wind is to a CFD field (model card,
//! docs/accuracy.md): ours (the FNO pipeline), the height-only profile and zero wind, by the
//! relative L2 error of velocity and of wind speed over the CFD's fluid cells of the flight band.

use crate::accuracy::{
    FieldError, Selection, field_error, field_error_by_fetch, field_error_by_height,
};
use crate::city;
use crate::error::{Error, Result};
use crate::features::FeatureParams;
use crate::predict::{self, Options, Region, corridor::Corridor};
use crate::wind::Wind;
use crate::windfield::WindField;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(
    long_about = "Compare predicted wind with a CFD field of the same city and wind.\n\n\
Methods: ours (the neural-operator pipeline of `geowind predict`), profile (the model's \
height-only profile.json along the wind, else the power law) and zero. Cells: fluid in the CFD, \
centre in the band (default the flight band 30–120 m), and, with --start/--goal, inside the \
corridor's columns and predicted by ours; every method is scored on the same cells. Prints a \
table, then the mean wind speed, bias and error of ours and the profile per height slice \
(--slice) of the band and per strip across the wind by distance downwind of the city's upwind \
edge (--strip), which shows an error that grows with fetch; --json writes all three."
)]
pub struct AccuracyArgs {
    /// City height map (.npy).
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// CFD field of the city at --wind (.npy (nz, ny, nx, 3) + sidecar); a field whose sidecar
    /// records another wind is refused.
    #[arg(long, value_name = "F_cfd.npy")]
    pub cfd: PathBuf,
    /// Background wind SPEED,DIR (m/s at 10 m, degrees the wind comes from).
    #[arg(long, value_name = "SPEED,DIR", allow_hyphen_values = true)]
    pub wind: String,
    /// Model folder.
    #[arg(long, value_name = "DIR", default_value_os_t = predict::default_model_dir())]
    pub model: PathBuf,
    /// Mission start X,Y,Z (m): score only the corridor of this mission.
    #[arg(
        long,
        value_name = "X,Y,Z",
        allow_hyphen_values = true,
        requires = "goal"
    )]
    pub start: Option<String>,
    /// Mission goal X,Y,Z (m).
    #[arg(
        long,
        value_name = "X,Y,Z",
        allow_hyphen_values = true,
        requires = "start"
    )]
    pub goal: Option<String>,
    /// Corridor width ratio r.
    #[arg(long, value_name = "R", default_value_t = 0.2)]
    pub corridor: f64,
    /// Height band of the scored cells, LO,HI in metres.
    #[arg(long, value_name = "LO,HI", default_value = "30,120")]
    pub band: String,
    /// Height of the slices of the by-height table (m): mean speed and error per slice, to show
    /// where in the band a prediction is too fast or too slow.
    #[arg(long, value_name = "M", default_value_t = 15.0)]
    pub slice: f64,
    /// Width of the strips of the by-fetch table (m): mean speed and error per strip across
    /// the wind, by distance downwind of the city grid's upwind edge.
    #[arg(long, value_name = "M", default_value_t = 200.0)]
    pub strip: f64,
    /// Write the results as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(a: AccuracyArgs) -> Result<()> {
    let wind = Wind::parse("--wind", &a.wind)?;
    let band = super::parse_band("--band", &a.band)?;
    if !(a.slice.is_finite() && a.slice > 0.0) {
        return Err(Error::bad_arg(
            "--slice",
            format!("{} is not a positive height", a.slice),
            "give the slice height in metres, e.g. --slice 15",
        ));
    }
    if !(a.strip.is_finite() && a.strip > 0.0) {
        return Err(Error::bad_arg(
            "--strip",
            format!("{} is not a positive width", a.strip),
            "give the strip width in metres, e.g. --strip 200",
        ));
    }
    crate::io::sidecar::require_field_wind("--cfd", &a.cfd, &wind)?;
    let params = FeatureParams::default();
    let (c, notes) = city::load(&a.city, None, params.dz_m)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let vox = city::to_voxels(&c, params.dz_m, params.top_m)?;
    let grid = vox.grid;
    let reference = crate::io::npy::read_vector_field(&a.cfd, "the CFD field")?;
    if reference.shape[..3] != [grid.nz, grid.ny, grid.nx] {
        return Err(Error::bad_file(
            &a.cfd,
            format!(
                "has shape {:?} but the city grid is {} × {} × {} (nz, ny, nx)",
                reference.shape, grid.nz, grid.ny, grid.nx
            ),
            "give the CFD field of this city (geowind cfd --city ... --top 150)",
        ));
    }
    let reference: Vec<f32> = reference.data.iter().map(|&v| v as f32).collect();
    let model = predict::load_model(&a.model)?;
    let region = match (&a.start, &a.goal) {
        (Some(s), Some(g)) => {
            let s = crate::cli::plan::parse_point("--start", s)?;
            let g = crate::cli::plan::parse_point("--goal", g)?;
            Region::Corridor(Corridor::new(s, g, a.corridor, band)?)
        }
        _ => Region::Full,
    };
    let corridor_poly = match &region {
        Region::Corridor(c) => Some(c.polygon.clone()),
        Region::Full => None,
    };
    let t = std::time::Instant::now();
    let ours = predict::predict(&c, &wind, &model, &params, &Options::new(region))?;
    let predict_s = t.elapsed().as_secs_f64();
    // Columns scored: inside the corridor (if any); cells: also predicted by ours.
    let columns: Option<Vec<u8>> = corridor_poly.map(|poly| {
        let mut m = vec![0u8; grid.nx * grid.ny];
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let x = grid.origin[0] + (i as f64 + 0.5) * grid.dx;
                let y = grid.origin[1] + (j as f64 + 0.5) * grid.dy;
                m[j * grid.nx + i] = u8::from(poly.contains([x, y]));
            }
        }
        m
    });
    let mut scored_ref = reference.clone();
    for (r, p) in scored_ref
        .chunks_exact_mut(3)
        .zip(ours.data.chunks_exact(3))
    {
        if p.iter().any(|v| !v.is_finite()) {
            r.fill(0.0); // not predicted: leave it out for every method
        }
    }
    let sel = Selection {
        dims: [grid.nz, grid.ny, grid.nx],
        dz: grid.dz,
        band,
        columns: columns.as_deref(),
    };
    let (profile, profile_desc) = crate::windfield::profile_from_model(&a.model, wind)?;
    let mut prof = vec![0f32; reference.len()];
    for k in 0..grid.nz {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let p = [
                    grid.origin[0] + (i as f64 + 0.5) * grid.dx,
                    grid.origin[1] + (j as f64 + 0.5) * grid.dy,
                    grid.origin[2] + (k as f64 + 0.5) * grid.dz,
                ];
                let w = profile.value(p);
                let c = 3 * grid.idx(k, j, i);
                for a in 0..3 {
                    prof[c + a] = w[a] as f32;
                }
            }
        }
    }
    let zero = vec![0f32; reference.len()];
    let rows: Vec<(&str, FieldError)> = vec![
        ("ours", field_error(&ours.data, &scored_ref, &sel)),
        ("profile", field_error(&prof, &scored_ref, &sel)),
        ("zero", field_error(&zero, &scored_ref, &sel)),
    ];
    println!(
        "accuracy of {} against {} at {} m/s from {}° ({} cells, {}–{} m{})",
        a.model.display(),
        a.cfd.display(),
        wind.speed,
        wind.dir_deg,
        rows[0].1.cells,
        band[0],
        band[1],
        if columns.is_some() { ", corridor" } else { "" }
    );
    println!("| method | rel. L2 velocity | rel. L2 speed | RMSE (m/s) |");
    println!("|---|---:|---:|---:|");
    for (m, e) in &rows {
        println!(
            "| {m} | {:.4} | {:.4} | {:.3} |",
            e.rel_l2_velocity, e.rel_l2_speed, e.rmse
        );
    }
    let by_height: Vec<_> = [("ours", &ours.data), ("profile", &prof)]
        .into_iter()
        .map(|(m, f)| (m, field_error_by_height(f, &scored_ref, &sel, a.slice)))
        .collect();
    let toward = wind.toward();
    let by_fetch: Vec<_> = [("ours", &ours.data), ("profile", &prof)]
        .into_iter()
        .map(|(m, f)| {
            let strips = field_error_by_fetch(
                f,
                &scored_ref,
                &sel,
                [grid.dx, grid.dy],
                [toward[0], toward[1]],
                a.strip,
            );
            (m, strips)
        })
        .collect();
    let bias = |e: &FieldError| 100.0 * (e.mean_speed / e.mean_reference_speed - 1.0);
    let row = |label: String, o: &FieldError, p: &FieldError| {
        println!(
            "| {label} | {} | {:.2} | {:.2} | {:+.1} % | {:.3} | {:.2} | {:+.1} % | {:.3} |",
            o.cells,
            o.mean_reference_speed,
            o.mean_speed,
            bias(o),
            o.rel_l2_velocity,
            p.mean_speed,
            bias(p),
            p.rel_l2_velocity
        );
    };
    let header = |first: &str| {
        println!(
            "| {first} | cells | CFD | ours | ours' bias | ours' rel. L2 | profile | profile's bias | profile's rel. L2 |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    };
    println!();
    println!("by height (mean wind speed, m/s; bias = mean speed / CFD's − 1):");
    header("height (m)");
    for (o, p) in by_height[0].1.iter().zip(&by_height[1].1) {
        row(format!("{:.0}–{:.0}", o.lo_m, o.hi_m), &o.error, &p.error);
    }
    println!();
    println!(
        "by fetch (strips across the wind, metres downwind of the city's upwind edge; {}–{} m):",
        band[0], band[1]
    );
    header("downwind (m)");
    for (o, p) in by_fetch[0].1.iter().zip(&by_fetch[1].1) {
        row(format!("{:.0}–{:.0}", o.lo_m, o.hi_m), &o.error, &p.error);
    }
    eprintln!("predicted {} patches in {predict_s:.2} s", ours.patches_run);
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "city": a.city, "cfd": a.cfd, "model": a.model, "wind": wind, "band_m": band,
            "corridor": a.start.as_ref().map(|_| a.corridor),
            "profile": profile_desc, "predict_s": predict_s, "patches": ours.patches_run,
            "methods": rows.iter().map(|(m, e)| serde_json::json!({"method": m, "error": e})).collect::<Vec<_>>(),
            "slice_m": a.slice,
            "by_height": by_height.iter().map(|(m, s)| serde_json::json!({"method": m, "slices": s})).collect::<Vec<_>>(),
            "strip_m": a.strip,
            "by_fetch": by_fetch.iter().map(|(m, s)| serde_json::json!({"method": m, "strips": s})).collect::<Vec<_>>(),
        });
        crate::io::write_atomic(
            p,
            serde_json::to_string_pretty(&doc).expect("json").as_bytes(),
        )?;
    }
    Ok(())
}
