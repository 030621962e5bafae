//! `geowind render top|profile|eval`: PNG figures (docs/render.md).

use crate::error::{Error, Result};
use crate::export::plan::PlanDoc;
use crate::render::{self, Heights, top};
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum RenderCmd {
    /// Top view: wind speed at an altitude, buildings by height, start/goal and trajectories.
    #[command(
        long_about = "Top view of a city as a PNG (docs/render.md): building footprints \
    in grey by roof height; with --wind-field the wind speed ‖u‖ at --altitude as a colour map on \
    open ground (NaN cells marked 'no data') and arrows of the horizontal wind on a coarse \
    lattice; every --plan drawn as its trajectory with start (circle) and goal (triangle), \
    coloured by method (legend) or by altitude (colour bar). Axes in metres of the city frame, \
    equal scale in x and y.\n\n\
    Example: geowind render top --city data/cities/A.npy --wind-field wind.npy --altitude 75 \
    --plan plan.json --plan plan_agnostic.json --out top.png"
    )]
    Top(TopArgs),
    /// Altitude and ground/air speed against along-track distance for several plans.
    #[command(
        long_about = "Two stacked panels as a PNG (docs/render.md): altitude above \
    ground (m), and ground speed (solid) and airspeed under the planning wind (dashed, m/s), \
    both against the distance flown along the trajectory (m); one colour per plan.\n\n\
    Example: geowind render profile --plan plan.json --plan plan_agnostic.json --out prof.png"
    )]
    Profile(ProfileArgs),
    /// Polar plots and Wh/km bars of an evaluation run (DIR/missions.jsonl).
    #[command(
        long_about = "From DIR/missions.jsonl (one JSON object per mission and method, \
    format in docs/render.md) write PREFIX_polar.png: mean altitude, ground speed and drag \
    against the relative wind angle ψ per method (means over 30° bins, 0° = tailwind at the \
    top, clockwise), and PREFIX_wh_per_km.png: mean CFD energy per km per regime and method \
    with ±1 s.d. whiskers. Infeasible missions are left out of both and counted.\n\n\
    Example: geowind render eval --dir out/eval --out out/eval/fig"
    )]
    Eval(EvalArgs),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ColorByArg {
    Method,
    Altitude,
}

#[derive(Args, Debug)]
pub struct TopArgs {
    /// City height map (.npy, (ny, nx)) or 3D occupancy (.npy, (nz, ny, nx)).
    #[arg(long, value_name = "F.npy")]
    pub city: PathBuf,
    /// Wind field (.npy, (nz, ny, nx, 3), m/s, with its sidecar) on the city's grid.
    #[arg(long, value_name = "W.npy")]
    pub wind_field: Option<PathBuf>,
    /// Altitude of the wind slice, metres above ground.
    #[arg(long, default_value_t = 75.0, allow_hyphen_values = true)]
    pub altitude: f64,
    /// Plan written by `geowind plan --out`; repeat to overlay several.
    #[arg(long, value_name = "P.json")]
    pub plan: Vec<PathBuf>,
    /// Colour trajectories by method (legend) or by altitude (colour bar).
    #[arg(long, value_enum, default_value_t = ColorByArg::Method)]
    pub color_by: ColorByArg,
    /// Horizontal cell size in metres, overriding the city's sidecar.
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub cell: Option<f64>,
    /// Title above the map [default: the city, the altitude and the number of plans].
    #[arg(long)]
    pub title: Option<String>,
    /// Pixels along the longer side of the map.
    #[arg(long, default_value_t = 720, value_name = "PX")]
    pub size: u32,
    /// Output image (.png).
    #[arg(long, value_name = "top.png")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ProfileArgs {
    /// Plan written by `geowind plan --out`; repeat for several.
    #[arg(long, value_name = "P.json", required = true)]
    pub plan: Vec<PathBuf>,
    /// Output image (.png).
    #[arg(long, value_name = "prof.png")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Evaluation folder holding missions.jsonl.
    #[arg(long, value_name = "EVAL_DIR")]
    pub dir: PathBuf,
    /// Prefix of the two images: PREFIX_polar.png and PREFIX_wh_per_km.png.
    #[arg(long, value_name = "PREFIX")]
    pub out: PathBuf,
}

pub fn run(c: RenderCmd) -> Result<()> {
    match c {
        RenderCmd::Top(a) => run_top(a),
        RenderCmd::Profile(a) => run_profile(a),
        RenderCmd::Eval(a) => run_eval(a),
    }
}

fn load_plans(paths: &[PathBuf]) -> Result<Vec<PlanDoc>> {
    paths.iter().map(|p| PlanDoc::load(p)).collect()
}

fn run_top(a: TopArgs) -> Result<()> {
    render::check_png_out("--out", &a.out)?;
    if !a.altitude.is_finite() {
        return Err(Error::bad_arg(
            "--altitude",
            format!("{} is not an altitude", a.altitude),
            "give metres above ground, e.g. --altitude 75",
        ));
    }
    if !(100..=4000).contains(&a.size) {
        return Err(Error::bad_arg(
            "--size",
            format!("{} px is outside 100–4000", a.size),
            "give the map's long side in pixels, e.g. --size 720",
        ));
    }
    let plans = load_plans(&a.plan)?;
    let (city, notes) = Heights::load(&a.city, a.cell)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let [ex, ey] = city.extent();
    for p in &plans {
        let outside = p
            .nodes
            .iter()
            .filter(|n| {
                let (x, y) = (n.pos[0] - city.origin[0], n.pos[1] - city.origin[1]);
                !(0.0..=ex).contains(&x) || !(0.0..=ey).contains(&y)
            })
            .count();
        if outside > 0 {
            eprintln!(
                "note: {}: {outside} of {} nodes lie outside the map of {} (a plan for another city?); they are not drawn",
                p.path.display(),
                p.nodes.len(),
                a.city.display()
            );
        }
    }
    let slice = match &a.wind_field {
        Some(w) => Some(top::wind_slice(w, &city, a.altitude, false)?),
        None => None,
    };
    let color_by = match a.color_by {
        ColorByArg::Method => top::ColorBy::Method,
        ColorByArg::Altitude => top::ColorBy::Altitude,
    };
    let title = match &slice {
        _ if a.title.is_some() => a.title.clone().unwrap_or_default(),
        Some(s) => format!(
            "{}: wind at {:.0} m above ground, {} plan(s)",
            a.city.display(),
            s.altitude,
            plans.len()
        ),
        None => format!("{}: buildings, {} plan(s)", a.city.display(), plans.len()),
    };
    let view = top::TopView {
        city: &city,
        wind: slice.as_ref(),
        plans: &plans,
        color_by,
        title,
    };
    let l = top::render(&view, &a.out, a.size)?;
    eprintln!(
        "render: top view {} × {} px, map x {}..{} y {}..{} px ({:.3} m/px) → {}",
        l.width,
        l.height,
        l.x0,
        l.x1,
        l.y0,
        l.y1,
        ex / (l.x1 - l.x0) as f64,
        a.out.display()
    );
    Ok(())
}

fn run_profile(a: ProfileArgs) -> Result<()> {
    render::check_png_out("--out", &a.out)?;
    let plans = load_plans(&a.plan)?;
    render::profile::render(&plans, &a.out)?;
    eprintln!(
        "render: profile of {} plan(s), {} × {} px → {}",
        plans.len(),
        render::profile::WIDTH,
        render::profile::HEIGHT,
        a.out.display()
    );
    Ok(())
}

fn run_eval(a: EvalArgs) -> Result<()> {
    if let Some(dir) = a.out.parent()
        && !dir.as_os_str().is_empty()
        && !dir.is_dir()
    {
        return Err(Error::bad_arg(
            "--out",
            format!("the folder {} does not exist", dir.display()),
            format!("create it first (mkdir -p {})", dir.display()),
        ));
    }
    let missions = render::eval::load(&a.dir)?;
    let infeasible = missions.iter().filter(|m| !m.feasible).count();
    let [polar, bars] = render::eval::render(&missions, &a.out)?;
    eprintln!(
        "render: {} missions ({} infeasible, left out) → {} and {}",
        missions.len(),
        infeasible,
        polar.display(),
        bars.display()
    );
    Ok(())
}
