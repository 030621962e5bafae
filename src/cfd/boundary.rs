//! Boundary conditions for an arbitrary horizontal wind direction d.
//!
//! Each lateral side is classified by the sign of d·n_in (n_in its inward normal): the wind
//! enters (inflow: power-law profile imposed), leaves (outflow: convective value plus a global
//! mass correction), or runs parallel to it (symmetry: no normal flow, zero normal gradient).
//! The ground has no normal flow and gets a log-law wall stress (see `les`). The top is a
//! free-slip lid by default, or open ([`TopBoundary::Open`]: zero normal gradient, so air the
//! buildings lift can leave instead of speeding up under the lid). Inflow faces carry small
//! seeded AR(1) perturbations so the flow behind buildings is not artificially steady.

use super::mac::{Comp, EAST, MacGrid, NORTH, Role, SOUTH, Velocity, WEST};
use super::profile::InflowProfile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SideKind {
    Inflow,
    Outflow,
    Symmetry,
}

/// The condition at the domain top (docs/cfd.md, "Grid and domain").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TopBoundary {
    /// No normal flow, zero shear stress: the mass flux through the domain is fixed by the
    /// inflow, so the city's blockage speeds the flow up beneath the lid.
    #[default]
    FreeSlip,
    /// Zero normal gradient: each top face takes the vertical velocity of the face below, of
    /// either sign; the tangential components stay free slip (zero gradient). The outflow
    /// sides' mass correction balances the inflow against the outflow plus the net top flux,
    /// so blockage can lift air out of the domain instead of accelerating it. (Cutting the
    /// inflowing faces to 0, as the sides' backflow prevention does, rectifies the turbulent
    /// w into a spurious net outflow: measured in docs/cfd.md, "Grid and domain".)
    Open,
}

impl TopBoundary {
    pub fn is_default(&self) -> bool {
        *self == TopBoundary::default()
    }

    /// Its name in configs/cfd.toml and on the command line (the serde name).
    pub fn name(&self) -> &'static str {
        match self {
            TopBoundary::FreeSlip => "free-slip",
            TopBoundary::Open => "open",
        }
    }

    pub fn parse(flag: &str, s: &str) -> crate::error::Result<Self> {
        match [TopBoundary::FreeSlip, TopBoundary::Open]
            .into_iter()
            .find(|t| t.name() == s)
        {
            Some(t) => Ok(t),
            None => Err(crate::error::Error::bad_arg(
                flag,
                format!("{s:?} is not a top boundary"),
                "give free-slip or open",
            )),
        }
    }

    /// For sidecars.
    pub fn describe(&self) -> &'static str {
        match self {
            TopBoundary::FreeSlip => "free-slip lid (w = 0, zero shear)",
            TopBoundary::Open => {
                "open: zero normal gradient of w (either sign), zero shear, net flux in the outflow mass balance"
            }
        }
    }
}

/// Open top: every top face over a fluid cell takes the w of the face below it. The faces stay
/// `Role::Fixed` for the pressure (a prescribed flux, like an inflow face), so they are set
/// again after each phase that rewrites fixed faces ([`top_outflow`] gives their flux).
pub fn impose_open_top(g: &MacGrid, vel: &mut Velocity) {
    let (nx, ny, nz) = (g.nx, g.ny, g.nz);
    for j in 0..ny {
        for i in 0..nx {
            let top = g.idx(Comp::W, nz, j, i);
            let value = if g.fluid[g.cell(nz - 1, j, i)] {
                vel.w[g.idx(Comp::W, nz - 1, j, i)]
            } else {
                0.0
            };
            vel.w[top] = value;
        }
    }
}

/// Volume flux out through the top, m³/s (0 under a free-slip lid, whose faces are zero).
pub fn top_outflow(g: &MacGrid, vel: &Velocity) -> f64 {
    let first = g.idx(Comp::W, g.nz, 0, 0);
    vel.w[first..first + g.nx * g.ny].iter().sum::<f64>() * g.dx * g.dy
}

/// Inward unit normals of the west, east, south and north sides.
const INWARD: [[f64; 2]; 4] = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]];

/// A side within this angle of being parallel to the wind is a symmetry plane; otherwise the
/// sub-degree normal flux would make a near-empty inflow or outflow side.
pub const PARALLEL_TOLERANCE_DEG: f64 = 0.5;

/// Classify the west, east, south and north sides for the blowing-toward vector `d`.
pub fn classify(d: [f64; 3]) -> [SideKind; 4] {
    let eps = PARALLEL_TOLERANCE_DEG.to_radians().sin();
    INWARD.map(|n| {
        let s = d[0] * n[0] + d[1] * n[1];
        if s > eps {
            SideKind::Inflow
        } else if s < -eps {
            SideKind::Outflow
        } else {
            SideKind::Symmetry
        }
    })
}

/// The imposed inflow: the power-law profile along d with perturbations.
#[derive(Clone, Debug)]
pub struct Inflow {
    /// Blowing-toward unit vector.
    pub d: [f64; 3],
    /// Speed at 10 m, m/s.
    pub speed: f64,
    /// Power-law profile speed at each cell-centre height, m/s.
    pub profile: Vec<f64>,
    /// Perturbation amplitude relative to the local profile speed.
    pub amplitude: f64,
    /// Perturbation amplitude of each layer: `amplitude`, or the prescribed profile's
    /// turbulence intensity where it has one.
    pub layer_amplitude: Vec<f64>,
    /// A prescribed profile replacing the power law (`None`: the power law).
    pub table: Option<InflowProfile>,
    /// AR(1) correlation time of the perturbations, seconds.
    pub correlation_s: f64,
    pub seed: u64,
    /// Unit-variance perturbation state of every boundary face: west and east sides (nz × ny
    /// each), then south and north (nz × nx each); with a `lattice`, of its nodes instead.
    pub noise: Vec<f64>,
    /// Spatially correlated perturbations: the state lives on a coarse lattice of this spacing
    /// (m) on each side and is interpolated to the faces (`None`: one value per face, white in
    /// space, the default).
    pub lattice: Option<Lattice>,
    /// Three-component inflow: with a lattice and a table with across-wind and vertical
    /// intensities, `noise` holds two more lattices after the streamwise one, and the air
    /// beyond an inflow side carries the tangential perturbations σ_v ξ_v n + σ_w ξ_w ẑ
    /// (n the horizontal normal to d) into the domain ([`Inflow::transported_value`]).
    pub tangential: bool,
}

/// Node counts of the perturbation lattice on each side: spacing `l` m, nodes along z and
/// along the side, west/east then south/north.
#[derive(Clone, Copy, Debug)]
pub struct Lattice {
    pub l: f64,
    pub nz: usize,
    pub n_we: usize,
    pub n_sn: usize,
}

impl Lattice {
    fn new(g: &MacGrid, l: f64) -> Self {
        let nodes = |len: f64| (len / l).ceil() as usize + 2;
        Lattice {
            l,
            nz: nodes(g.nz as f64 * g.dz),
            n_we: nodes(g.ny as f64 * g.dy),
            n_sn: nodes(g.nx as f64 * g.dx),
        }
    }

    fn len(&self) -> usize {
        2 * self.nz * (self.n_we + self.n_sn)
    }
}

impl Inflow {
    pub fn new(g: &MacGrid, wind: &crate::wind::Wind, amplitude: f64, seed: u64) -> Self {
        Self::with_table(g, wind, amplitude, seed, None)
    }

    /// As [`Inflow::new`], with a prescribed profile `table` instead of the power law; where the
    /// table has a turbulence intensity it is the perturbation amplitude of that height.
    pub fn with_table(
        g: &MacGrid,
        wind: &crate::wind::Wind,
        amplitude: f64,
        seed: u64,
        table: Option<InflowProfile>,
    ) -> Self {
        let zc = |k: usize| (k as f64 + 0.5) * g.dz;
        let profile = (0..g.nz)
            .map(|k| match &table {
                Some(t) => t.speed_at(zc(k)),
                None => wind.profile_speed(zc(k)),
            })
            .collect();
        let layer_amplitude = (0..g.nz)
            .map(|k| {
                table
                    .as_ref()
                    .and_then(|t| t.intensity_at(zc(k)))
                    .unwrap_or(amplitude)
            })
            .collect();
        let lattice = table
            .as_ref()
            .and_then(|t| t.length_scale)
            .map(|l| Lattice::new(g, l));
        let tangential =
            lattice.is_some() && table.as_ref().is_some_and(|t| t.cross_intensity.is_some());
        let lattices = if tangential { 3 } else { 1 };
        let mut inflow = Inflow {
            d: wind.toward(),
            speed: wind.speed,
            profile,
            amplitude,
            layer_amplitude,
            table,
            // Frozen turbulence: an eddy of the lattice size passes in L / U.
            correlation_s: lattice.map_or(2.0, |la| la.l / wind.speed),
            seed,
            noise: vec![0.0; lattice.map_or(2 * g.nz * (g.nx + g.ny), |la| lattices * la.len())],
            lattice,
            tangential,
        };
        // A stationary start: draw the initial state from the AR(1) process's own distribution.
        let mut rng = inflow.rng(u64::MAX);
        for n in &mut inflow.noise {
            *n = gaussian(&mut rng);
        }
        inflow
    }

    /// One random stream per step, so a resumed run draws exactly the numbers an
    /// uninterrupted one would, without saving generator state.
    fn rng(&self, stream: u64) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::seed_from_u64(self.seed);
        r.set_stream(stream);
        r
    }

    /// Advance the perturbations by dt (step number `step` picks the random stream).
    pub fn advance(&mut self, step: u64, dt: f64) {
        let a = (-dt / self.correlation_s).exp();
        let b = (1.0 - a * a).sqrt();
        let mut rng = self.rng(step);
        for n in &mut self.noise {
            *n = a * *n + b * gaussian(&mut rng);
        }
    }

    /// Unperturbed inflow value of component `c` at height z (for samples outside the domain).
    pub fn value_at(&self, c: Comp, z: f64) -> f64 {
        let u = if let Some(t) = &self.table {
            t.speed_at(z)
        } else if z <= 0.0 {
            0.0
        } else {
            self.speed * (z / crate::wind::Z_REF).powf(crate::wind::PROFILE_ALPHA)
        };
        match c {
            Comp::U => u * self.d[0],
            Comp::V => u * self.d[1],
            Comp::W => 0.0,
        }
    }

    fn noise_at(&self, g: &MacGrid, side: usize, k: usize, along: usize) -> f64 {
        if let Some(la) = self.lattice {
            return self.lattice_noise_at(g, &la, side, k, along);
        }
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let base = match side {
            WEST => 0,
            EAST => nz * ny,
            SOUTH => 2 * nz * ny,
            _ => 2 * nz * ny + nz * nx,
        };
        let width = if side <= EAST { ny } else { nx };
        self.noise[base + k * width + along]
    }

    /// Bilinear interpolation of the lattice nodes to the face centre, divided by the root of
    /// the summed squared weights so the value keeps unit variance everywhere.
    fn lattice_noise_at(
        &self,
        g: &MacGrid,
        la: &Lattice,
        side: usize,
        k: usize,
        along: usize,
    ) -> f64 {
        let h = if side <= EAST { g.dy } else { g.dx };
        self.lattice_value(
            la,
            0,
            side,
            (k as f64 + 0.5) * g.dz,
            (along as f64 + 0.5) * h,
        )
    }

    /// Lattice `field` (0 streamwise, 1 across-wind, 2 vertical) of `side` at height z and
    /// distance `s` along the side, m: bilinear, normalized to unit variance.
    fn lattice_value(&self, la: &Lattice, field: usize, side: usize, z: f64, s: f64) -> f64 {
        let (width, base) = match side {
            WEST => (la.n_we, 0),
            EAST => (la.n_we, la.nz * la.n_we),
            SOUTH => (la.n_sn, 2 * la.nz * la.n_we),
            _ => (la.n_sn, 2 * la.nz * la.n_we + la.nz * la.n_sn),
        };
        let base = base + field * la.len();
        let fz = z.max(0.0) / la.l;
        let fs = s.max(0.0) / la.l;
        let (mz, ms) = (fz.floor() as usize, fs.floor() as usize);
        let (tz, ts) = (fz - mz as f64, fs - ms as f64);
        let node =
            |m: usize, n: usize| self.noise[base + m.min(la.nz - 1) * width + n.min(width - 1)];
        let w = [
            (1.0 - tz) * (1.0 - ts),
            (1.0 - tz) * ts,
            tz * (1.0 - ts),
            tz * ts,
        ];
        let v = w[0] * node(mz, ms)
            + w[1] * node(mz, ms + 1)
            + w[2] * node(mz + 1, ms)
            + w[3] * node(mz + 1, ms + 1);
        v / w.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// The value of component `c` that the air at `p` (m, beyond an inflow side) carries into
    /// the domain: [`Inflow::value_at`], plus the tangential perturbations of a
    /// three-component inflow. Used for the advected quantity; the back-trace velocity stays
    /// the mean inflow.
    pub fn transported_value(&self, g: &MacGrid, c: Comp, p: [f64; 3]) -> f64 {
        let base = self.value_at(c, p[2]);
        let (true, Some(la), Some(t)) = (self.tangential, self.lattice, self.table.as_ref()) else {
            return base;
        };
        let Some((lat, vert)) = t.cross_intensity_at(p[2]) else {
            return base;
        };
        let (lx, ly) = (g.nx as f64 * g.dx, g.ny as f64 * g.dy);
        let enters = |side: usize| g.sides[side] == SideKind::Inflow;
        let (side, along) = if p[0] < 0.0 && enters(WEST) {
            (WEST, p[1])
        } else if p[0] > lx && enters(EAST) {
            (EAST, p[1])
        } else if p[1] < 0.0 && enters(SOUTH) {
            (SOUTH, p[0])
        } else if p[1] > ly && enters(NORTH) {
            (NORTH, p[0])
        } else {
            return base;
        };
        let u = t.speed_at(p[2]);
        match c {
            Comp::W => base + u * vert * self.lattice_value(&la, 2, side, p[2], along),
            _ => {
                // n = d turned a quarter counter-clockwise: the across-wind direction.
                let n = [-self.d[1], self.d[0]];
                base + u * lat * self.lattice_value(&la, 1, side, p[2], along) * n[c.axis()]
            }
        }
    }

    /// Impose the boundary values: zero on fixed faces, the perturbed profile on inflow faces.
    /// Open and outflow faces are left as they are.
    pub fn apply(&self, g: &MacGrid, vel: &mut Velocity) {
        for c in Comp::ALL {
            let [ni, nj, nk] = g.dims(c);
            let roles = g.roles(c);
            let data = vel.comp_mut(c);
            for k in 0..nk {
                for j in 0..nj {
                    for i in 0..ni {
                        let n = (k * nj + j) * ni + i;
                        match roles[n] {
                            Role::Fixed => data[n] = 0.0,
                            Role::Inflow => {
                                let (side, along) = match c {
                                    Comp::U => (if i == 0 { WEST } else { EAST }, j),
                                    _ => (if j == 0 { SOUTH } else { NORTH }, i),
                                };
                                let dcomp = if c == Comp::U { self.d[0] } else { self.d[1] };
                                let pert = 1.0
                                    + self.layer_amplitude[k] * self.noise_at(g, side, k, along);
                                data[n] = self.profile[k] * dcomp * pert;
                            }
                            Role::Open | Role::Outflow => {}
                        }
                    }
                }
            }
        }
    }
}

/// Standard normal deviate by Box–Muller (deterministic given the stream).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.r#gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Volume fluxes through the boundary, m³/s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fluxes {
    /// Into the domain through inflow faces.
    pub inflow: f64,
    /// Out of the domain through outflow faces (net: backflow counts negative).
    pub outflow: f64,
    /// Total outflow face area, m².
    pub outflow_area: f64,
    /// Net flux out of the domain through the top (an open top; 0 under the lid).
    pub top: f64,
}

/// Visit every boundary face on the lateral sides with its outward sign, role and area.
fn for_each_lateral_face(g: &MacGrid, mut f: impl FnMut(Comp, usize, f64, Role, f64)) {
    let (ax, ay) = (g.dy * g.dz, g.dx * g.dz);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for (i, sign) in [(0, -1.0), (g.nx, 1.0)] {
                let n = g.idx(Comp::U, k, j, i);
                f(Comp::U, n, sign, g.u_role[n], ax);
            }
        }
        for i in 0..g.nx {
            for (j, sign) in [(0, -1.0), (g.ny, 1.0)] {
                let n = g.idx(Comp::V, k, j, i);
                f(Comp::V, n, sign, g.v_role[n], ay);
            }
        }
    }
}

pub fn fluxes(g: &MacGrid, vel: &Velocity) -> Fluxes {
    let mut fl = Fluxes::default();
    for_each_lateral_face(g, |c, n, sign, role, area| {
        let out = sign * vel.comp(c)[n] * area;
        match role {
            Role::Inflow => fl.inflow -= out,
            Role::Outflow => {
                fl.outflow += out;
                fl.outflow_area += area;
            }
            _ => {}
        }
    });
    fl.top = top_outflow(g, vel);
    fl
}

/// Backflow prevention on outflow faces: an advected or diffused normal velocity that points
/// into the domain is set to zero (the "inletOutlet" condition of OpenFOAM: zero gradient for
/// outflow, a fixed zero for inflow). Without it a building wake that reaches the outflow side
/// draws air in through the p = 0 boundary, and the inflowing air is advected further in, a
/// feedback seen as −13 m/s on outflow faces in a 4 m/s wind. Returns the faces clamped.
pub fn prevent_backflow(g: &MacGrid, vel: &mut Velocity) -> usize {
    let mut inward = Vec::new();
    for_each_lateral_face(g, |c, n, sign, role, _| {
        if role == Role::Outflow && sign * vel.comp(c)[n] < 0.0 {
            inward.push((c, n));
        }
    });
    for &(c, n) in &inward {
        vel.comp_mut(c)[n] = 0.0;
    }
    inward.len()
}

/// Shift every outflow face's outward velocity by one constant so the net outflow (with what
/// leaves through an open top) equals the inflow (an additive correction stays well defined
/// where the outflow has backflow or is near zero, unlike rescaling). Returns the correction,
/// m/s.
pub fn correct_outflow_mass(g: &MacGrid, vel: &mut Velocity) -> f64 {
    let fl = fluxes(g, vel);
    if fl.outflow_area == 0.0 {
        return 0.0;
    }
    let delta = (fl.inflow - fl.outflow - fl.top) / fl.outflow_area;
    let mut faces = Vec::new();
    for_each_lateral_face(g, |c, n, sign, role, _| {
        if role == Role::Outflow {
            faces.push((c, n, sign));
        }
    });
    for (c, n, sign) in faces {
        vel.comp_mut(c)[n] += sign * delta;
    }
    delta
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wind::Wind;
    use SideKind::*;

    fn sides(dir: f64) -> [SideKind; 4] {
        classify(
            Wind {
                speed: 4.0,
                dir_deg: dir,
            }
            .toward(),
        )
    }

    #[test]
    fn open_top_copies_the_vertical_velocity_from_below() {
        let (nx, ny, nz) = (3, 2, 4);
        let mut solid = vec![0u8; nx * ny * nz];
        // A column solid to the top: its top face stays closed.
        for k in 0..nz {
            solid[(k * ny + 1) * nx + 2] = 1;
        }
        let g = MacGrid::new(nx, ny, nz, 4.0, 4.0, 1.5, &solid, sides(270.0));
        let mut vel = Velocity::zeros(&g);
        for j in 0..ny {
            for i in 0..nx {
                vel.w[g.idx(Comp::W, nz - 1, j, i)] = if i == 0 { -0.1 } else { 0.2 };
                vel.w[g.idx(Comp::W, nz, j, i)] = 9.0;
            }
        }
        impose_open_top(&g, &mut vel);
        let top = |j: usize, i: usize| vel.w[g.idx(Comp::W, nz, j, i)];
        assert_eq!([top(0, 0), top(0, 1), top(0, 2)], [-0.1, 0.2, 0.2]);
        assert_eq!([top(1, 0), top(1, 1), top(1, 2)], [-0.1, 0.2, 0.0]);
        assert!((top_outflow(&g, &vel) - (3.0 * 0.2 - 2.0 * 0.1) * 16.0).abs() < 1e-12);
        for t in [TopBoundary::FreeSlip, TopBoundary::Open] {
            assert_eq!(TopBoundary::parse("--top-boundary", t.name()).unwrap(), t);
            // The names are the serde names configs/cfd.toml and the sidecars use.
            assert_eq!(serde_json::to_value(t).unwrap(), t.name());
        }
        let e = TopBoundary::parse("--top-boundary", "lid").unwrap_err();
        assert!(e.to_string().contains("free-slip or open"), "{e}");
    }

    #[test]
    fn cardinal_winds_enter_through_one_side() {
        // [west, east, south, north]
        assert_eq!(sides(270.0), [Inflow, Outflow, Symmetry, Symmetry]);
        assert_eq!(sides(90.0), [Outflow, Inflow, Symmetry, Symmetry]);
        assert_eq!(sides(180.0), [Symmetry, Symmetry, Inflow, Outflow]);
        assert_eq!(sides(0.0), [Symmetry, Symmetry, Outflow, Inflow]);
    }

    #[test]
    fn oblique_winds_enter_through_two_sides() {
        // From the south-west (225°) the wind blows north-east: enters west and south.
        assert_eq!(sides(225.0), [Inflow, Outflow, Inflow, Outflow]);
        assert_eq!(sides(45.0), [Outflow, Inflow, Outflow, Inflow]);
        assert_eq!(sides(300.0), [Inflow, Outflow, Outflow, Inflow]);
        assert_eq!(sides(100.0), [Outflow, Inflow, Inflow, Outflow]);
    }

    #[test]
    fn backflow_is_cut_only_on_outflow_faces() {
        // Wind from the south-west: outflow east (+u outward) and north (+v outward).
        let (nx, ny, nz) = (4, 3, 2);
        let g = MacGrid::new(
            nx,
            ny,
            nz,
            4.0,
            4.0,
            1.5,
            &vec![0; nx * ny * nz],
            sides(225.0),
        );
        let mut vel = Velocity::zeros(&g);
        let east_in = g.idx(Comp::U, 1, 1, nx); // inward on the east side: −u
        let east_out = g.idx(Comp::U, 0, 2, nx);
        let north_in = g.idx(Comp::V, 1, ny, 2);
        let west_inflow = g.idx(Comp::U, 1, 1, 0); // an inflow face keeps any value
        let interior = g.idx(Comp::U, 1, 1, 2);
        vel.u[east_in] = -1.5;
        vel.u[east_out] = 2.0;
        vel.v[north_in] = -0.5;
        vel.u[west_inflow] = -3.0;
        vel.u[interior] = -4.0;
        assert_eq!(prevent_backflow(&g, &mut vel), 2);
        assert_eq!(vel.u[east_in], 0.0);
        assert_eq!(vel.v[north_in], 0.0);
        assert_eq!(vel.u[east_out], 2.0);
        assert_eq!(vel.u[west_inflow], -3.0);
        assert_eq!(vel.u[interior], -4.0);
    }

    #[test]
    fn nearly_parallel_sides_are_symmetry_planes() {
        assert_eq!(sides(270.3), [Inflow, Outflow, Symmetry, Symmetry]);
        assert_eq!(sides(271.0), [Inflow, Outflow, Outflow, Inflow]);
    }

    #[test]
    fn lattice_perturbations_are_smooth_with_unit_variance_and_default_is_per_face() {
        let (nx, ny, nz) = (20, 24, 30);
        let solid = vec![0u8; nx * ny * nz];
        let wind = Wind {
            speed: 4.0,
            dir_deg: 270.0,
        };
        let g = MacGrid::new(nx, ny, nz, 2.0, 2.0, 2.0, &solid, classify(wind.toward()));
        let white = super::Inflow::new(&g, &wind, 0.05, 7);
        assert!(white.lattice.is_none());
        assert_eq!(white.noise.len(), 2 * nz * (nx + ny));
        assert_eq!(white.correlation_s, 2.0);
        let mut table = InflowProfile::new(vec![1.0, 100.0], vec![3.0, 5.0], None).unwrap();
        table.length_scale = Some(12.0);
        let inflow = super::Inflow::with_table(&g, &wind, 0.05, 7, Some(table));
        assert_eq!(inflow.correlation_s, 3.0);
        let la = inflow.lattice.unwrap();
        assert_eq!(inflow.noise.len(), la.len());
        // Over the west side: mean square near 1, neighbouring faces strongly correlated.
        let (mut sq, mut prod, mut n) = (0.0, 0.0, 0.0);
        for k in 0..nz {
            for j in 0..ny - 1 {
                let a = inflow.noise_at(&g, WEST, k, j);
                let b = inflow.noise_at(&g, WEST, k, j + 1);
                sq += a * a;
                prod += a * b;
                n += 1.0;
            }
        }
        assert!((0.4..2.0).contains(&(sq / n)), "mean square {}", sq / n);
        assert!(prod / sq > 0.8, "neighbour correlation {}", prod / sq);
        // The white default decorrelates between neighbouring faces.
        let (mut sq, mut prod) = (0.0, 0.0);
        for k in 0..nz {
            for j in 0..ny - 1 {
                let a = white.noise_at(&g, WEST, k, j);
                sq += a * a;
                prod += a * white.noise_at(&g, WEST, k, j + 1);
            }
        }
        assert!((prod / sq).abs() < 0.2);
    }

    #[test]
    fn three_component_inflow_carries_tangential_perturbations_of_the_measured_size() {
        let (nx, ny, nz) = (20, 40, 30);
        let solid = vec![0u8; nx * ny * nz];
        let wind = Wind {
            speed: 4.0,
            dir_deg: 270.0,
        };
        let g = MacGrid::new(nx, ny, nz, 2.0, 2.0, 2.0, &solid, classify(wind.toward()));
        let mut table = InflowProfile::new(vec![1.0, 100.0], vec![4.0, 4.0], None).unwrap();
        table.length_scale = Some(6.0);
        let plain = super::Inflow::with_table(&g, &wind, 0.05, 7, Some(table.clone()));
        let table = table
            .with_cross_intensity(vec![0.2, 0.2], vec![0.1, 0.1])
            .unwrap();
        let three = super::Inflow::with_table(&g, &wind, 0.05, 7, Some(table));
        assert!(three.tangential && !plain.tangential);
        let la = three.lattice.unwrap();
        assert_eq!(three.noise.len(), 3 * la.len());
        // The streamwise state is the same draw as without the tangential lattices.
        assert_eq!(&three.noise[..la.len()], &plain.noise[..]);
        let (mut sv, mut sw, mut n) = (0.0, 0.0, 0.0);
        for j in 0..ny {
            for k in 0..nz {
                let p = [-0.7, (j as f64 + 0.5) * 2.0, (k as f64 + 0.5) * 2.0];
                // Without cross intensities the transported value is the plain one.
                for c in Comp::ALL {
                    assert_eq!(plain.transported_value(&g, c, p), plain.value_at(c, p[2]));
                }
                // The streamwise component is not perturbed beyond the side, wind from 270°
                // (up to the rounding of d = (cos, sin) of 270°).
                let du = three.transported_value(&g, Comp::U, p) - three.value_at(Comp::U, p[2]);
                assert!(du.abs() < 1e-12, "{du}");
                sv += three.transported_value(&g, Comp::V, p).powi(2);
                sw += three.transported_value(&g, Comp::W, p).powi(2);
                n += 1.0;
            }
        }
        // RMS about σ = U·intensity: 0.8 m/s across, 0.4 m/s vertical (one random draw of
        // a few hundred lattice nodes).
        let (rv, rw) = ((sv / n).sqrt(), (sw / n).sqrt());
        assert!((0.5..1.1).contains(&rv), "lateral rms {rv}");
        assert!((0.25..0.55).contains(&rw), "vertical rms {rw}");
        // Inside the domain nothing changes.
        let inside = [10.0, 10.0, 10.0];
        assert_eq!(
            three.transported_value(&g, Comp::V, inside),
            three.value_at(Comp::V, inside[2])
        );
    }
}
