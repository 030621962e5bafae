//! Planning wind fields w_p(x) and gridded scalar fields (the SDF), queried at arbitrary points
//! with their spatial derivatives, because the planner's gradient needs ∂P/∂x = (∂w/∂x)ᵀ ∂P/∂w
//! and ∂SDF/∂x.
//!
//! Everything is in the city frame (DESIGN.md §1): x east, y north, z up, metres, m/s.
//! Gridded data are cell-centred: cell (k, j, i) holds the value at
//! origin + ((i+½)dx, (j+½)dy, (k+½)dz); vector fields are C-order `[nz][ny][nx][3]`.
//!
//! Implementations: [`ZeroWind`] (the wind-agnostic baseline), [`ProfileWind`] (height-only,
//! along the blowing-toward direction d), [`GridWind`] (a 3D field from an array, e.g. CFD or
//! the neural operator). [`GridScalar`] uses the same interpolants for scalar volumes.
//!
//! Out-of-domain queries are clamped: each coordinate is clamped to the span of the cell
//! centres along its axis, so the field is extended as a constant beyond the outermost centres
//! and the derivative along a clamped axis is zero there. This keeps the planner's
//! evaluations finite and consistent (value and derivative describe the same function); the
//! planner's box bounds are what keep trajectories inside the domain.

pub mod model_profile;
pub use model_profile::profile_from_model;

use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::io::npy;
use crate::io::sidecar::Sidecar;
use crate::wind::{PROFILE_ALPHA, Wind, Z_REF};
use std::path::Path;

/// `jacobian[r][c]` = ∂w_r/∂x_c, 1/s.
pub type Jacobian = [[f64; 3]; 3];

/// A wind field that can be sampled anywhere with its spatial Jacobian.
pub trait WindField: Send + Sync {
    /// Wind (m/s) at `p` (m) and its Jacobian ∂w_r/∂x_c.
    fn sample(&self, p: [f64; 3]) -> ([f64; 3], Jacobian);

    /// Wind only, for evaluation where derivatives are not needed.
    fn value(&self, p: [f64; 3]) -> [f64; 3] {
        self.sample(p).0
    }
}

/// A shared field (one gridded field planned under by several methods of one run).
impl<T: WindField + ?Sized> WindField for std::sync::Arc<T> {
    fn sample(&self, p: [f64; 3]) -> ([f64; 3], Jacobian) {
        (**self).sample(p)
    }

    fn value(&self, p: [f64; 3]) -> [f64; 3] {
        (**self).value(p)
    }
}

/// No wind: the wind-agnostic planning baseline.
#[derive(Debug, Clone, Copy, Default)]
pub struct ZeroWind;

impl WindField for ZeroWind {
    fn sample(&self, _p: [f64; 3]) -> ([f64; 3], Jacobian) {
        ([0.0; 3], [[0.0; 3]; 3])
    }
}

/// The same wind everywhere (used by tests and for steady-flight checks).
#[derive(Debug, Clone, Copy)]
pub struct UniformWind(pub [f64; 3]);

impl WindField for UniformWind {
    fn sample(&self, _p: [f64; 3]) -> ([f64; 3], Jacobian) {
        (self.0, [[0.0; 3]; 3])
    }
}

/// Below this height the power-law profile, whose slope is infinite at z = 0, is continued
/// linearly down to zero at the ground. Far below the 30–120 m flight band.
pub const PROFILE_Z_FLOOR: f64 = 1.0;

/// Speed as a function of height.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// U(z) = speed · (z / z_ref)^alpha (DESIGN.md §2).
    PowerLaw { speed: f64, z_ref: f64, alpha: f64 },
    /// Tabulated speeds at strictly increasing heights, interpolated by a C1 cubic Hermite
    /// spline with Catmull-Rom (centred-difference) slopes; constant beyond the end heights.
    Table { z: Vec<f64>, speed: Vec<f64> },
}

impl Profile {
    /// A tabulated profile, checked: at least two finite points, heights strictly increasing.
    pub fn table(z: Vec<f64>, speed: Vec<f64>) -> Result<Self> {
        let bad = |problem: String| {
            Error::bad_arg(
                "wind profile",
                problem,
                "give at least two (height, speed) pairs with strictly increasing heights",
            )
        };
        if z.len() != speed.len() || z.len() < 2 {
            return Err(bad(format!(
                "{} heights and {} speeds",
                z.len(),
                speed.len()
            )));
        }
        if z.iter().chain(&speed).any(|v| !v.is_finite()) {
            return Err(bad("a height or speed is not finite".into()));
        }
        if z.windows(2).any(|w| w[1] <= w[0]) {
            return Err(bad(format!("heights {z:?} are not strictly increasing")));
        }
        Ok(Profile::Table { z, speed })
    }

    /// U(z) and dU/dz.
    pub fn speed_and_slope(&self, z: f64) -> (f64, f64) {
        match self {
            Profile::PowerLaw {
                speed,
                z_ref,
                alpha,
            } => {
                if z >= PROFILE_Z_FLOOR {
                    let u = speed * (z / z_ref).powf(*alpha);
                    (u, alpha * u / z)
                } else if z > 0.0 {
                    let u_floor = speed * (PROFILE_Z_FLOOR / z_ref).powf(*alpha);
                    (u_floor * z / PROFILE_Z_FLOOR, u_floor / PROFILE_Z_FLOOR)
                } else {
                    (0.0, 0.0)
                }
            }
            Profile::Table { z: zs, speed } => hermite_table(zs, speed, z),
        }
    }
}

/// Catmull-Rom slope at table point i (one-sided at the ends).
fn table_slope(z: &[f64], s: &[f64], i: usize) -> f64 {
    let n = z.len();
    let (a, b) = if i == 0 {
        (0, 1)
    } else if i == n - 1 {
        (n - 2, n - 1)
    } else {
        (i - 1, i + 1)
    };
    (s[b] - s[a]) / (z[b] - z[a])
}

fn hermite_table(z: &[f64], s: &[f64], q: f64) -> (f64, f64) {
    let n = z.len();
    if q <= z[0] {
        return (s[0], 0.0);
    }
    if q >= z[n - 1] {
        return (s[n - 1], 0.0);
    }
    let i = z
        .partition_point(|&zi| zi <= q)
        .saturating_sub(1)
        .min(n - 2);
    let h = z[i + 1] - z[i];
    let t = (q - z[i]) / h;
    let (m0, m1) = (table_slope(z, s, i) * h, table_slope(z, s, i + 1) * h);
    let (t2, t3) = (t * t, t * t * t);
    let value = (2.0 * t3 - 3.0 * t2 + 1.0) * s[i]
        + (t3 - 2.0 * t2 + t) * m0
        + (-2.0 * t3 + 3.0 * t2) * s[i + 1]
        + (t3 - t2) * m1;
    let slope = ((6.0 * t2 - 6.0 * t) * s[i]
        + (3.0 * t2 - 4.0 * t + 1.0) * m0
        + (-6.0 * t2 + 6.0 * t) * s[i + 1]
        + (3.0 * t2 - 2.0 * t) * m1)
        / h;
    (value, slope)
}

/// Height-only wind along the horizontal blowing-toward direction d: w(x) = scale · U(z) · d.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileWind {
    pub toward: [f64; 3],
    pub profile: Profile,
    /// Multiplies the profile; U/U_ref for a table measured at the reference speed.
    pub scale: f64,
}

impl ProfileWind {
    /// The inflow power law of DESIGN.md §2: U(z) = SPEED · (z / 10 m)^0.15 along d.
    pub fn power_law(wind: Wind) -> Self {
        ProfileWind {
            toward: wind.toward(),
            profile: Profile::PowerLaw {
                speed: wind.speed,
                z_ref: Z_REF,
                alpha: PROFILE_ALPHA,
            },
            scale: 1.0,
        }
    }

    /// A tabulated profile measured at inflow speed `u_table` (e.g. the mean profile of the
    /// reference-speed CFD), rescaled to `wind.speed` (mean-flow similarity) along d.
    pub fn table(wind: Wind, profile: Profile, u_table: f64) -> Result<Self> {
        if !(u_table.is_finite() && u_table > 0.0) {
            return Err(Error::bad_arg(
                "wind profile",
                format!("table reference speed {u_table} m/s is not positive"),
                "give the inflow speed the table was measured at, e.g. 4",
            ));
        }
        Ok(ProfileWind {
            toward: wind.toward(),
            profile,
            scale: wind.speed / u_table,
        })
    }
}

impl WindField for ProfileWind {
    fn sample(&self, p: [f64; 3]) -> ([f64; 3], Jacobian) {
        let (u, du_dz) = self.profile.speed_and_slope(p[2]);
        let d = self.toward;
        let s = self.scale;
        let value = [s * u * d[0], s * u * d[1], s * u * d[2]];
        let mut jac = [[0.0; 3]; 3];
        for r in 0..3 {
            jac[r][2] = s * du_dz * d[r];
        }
        (value, jac)
    }
}

/// How gridded data are interpolated between cell centres. Catmull-Rom is the default because
/// the optimizer needs continuous derivatives: on a rough wind field the trilinear planner hit
/// Ipopt's iteration limit where Catmull-Rom converged in 80 iterations (docs/windfield.md).
/// Trilinear is about 1.6–4.4× cheaper per query and is enough where no derivatives are used
/// (re-evaluating a planned trajectory's energy).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    /// 8 taps. Continuous values, derivatives jump at cell-centre planes.
    Trilinear,
    /// Tensor-product Catmull-Rom cubic convolution, 64 taps. Interpolating, C1 (continuous
    /// derivatives), exact for linear data (edges use linearly extrapolated ghost values).
    #[default]
    CatmullRom,
}

/// Up to six (index, weight, d weight / d coordinate) taps along one axis: four cubic taps,
/// two of which may be ghosts folded onto the two nearest interior values.
#[derive(Clone, Copy)]
struct AxisTaps {
    n: usize,
    idx: [usize; 6],
    w: [f64; 6],
    dw: [f64; 6],
}

impl AxisTaps {
    fn push(&mut self, i: usize, w: f64, dw: f64) {
        self.idx[self.n] = i;
        self.w[self.n] = w;
        self.dw[self.n] = dw;
        self.n += 1;
    }

    /// Taps for coordinate `x` (m) on an axis of `n` centres starting at `first_centre`.
    fn new(x: f64, first_centre: f64, spacing: f64, n: usize, interp: Interpolation) -> Self {
        let mut taps = AxisTaps {
            n: 0,
            idx: [0; 6],
            w: [0.0; 6],
            dw: [0.0; 6],
        };
        if n == 1 {
            taps.push(0, 1.0, 0.0);
            return taps;
        }
        let u_raw = (x - first_centre) / spacing;
        let last = (n - 1) as f64;
        // NaN falls into the clamp branch and lands on index 0, never out of bounds.
        let inside = u_raw > 0.0 && u_raw < last;
        let u = if inside {
            u_raw
        } else {
            u_raw.clamp(0.0, last)
        };
        let u = if u.is_nan() { 0.0 } else { u };
        let i0 = (u.floor() as usize).min(n - 2);
        let t = u - i0 as f64;
        // Zero derivative where clamped: the extended field is constant there.
        let dscale = if inside { 1.0 / spacing } else { 0.0 };
        match interp {
            Interpolation::Trilinear => {
                taps.push(i0, 1.0 - t, -dscale);
                taps.push(i0 + 1, t, dscale);
            }
            Interpolation::CatmullRom => {
                let (t2, t3) = (t * t, t * t * t);
                let w = [
                    0.5 * (-t3 + 2.0 * t2 - t),
                    0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
                    0.5 * (-3.0 * t3 + 4.0 * t2 + t),
                    0.5 * (t3 - t2),
                ];
                let dw = [
                    0.5 * (-3.0 * t2 + 4.0 * t - 1.0) * dscale,
                    0.5 * (9.0 * t2 - 10.0 * t) * dscale,
                    0.5 * (-9.0 * t2 + 8.0 * t + 1.0) * dscale,
                    0.5 * (3.0 * t2 - 2.0 * t) * dscale,
                ];
                for (o, (&wk, &dwk)) in w.iter().zip(&dw).enumerate() {
                    let i = i0 as isize + o as isize - 1;
                    if i < 0 {
                        // Ghost f(−1) = 2 f(0) − f(1).
                        taps.push(0, 2.0 * wk, 2.0 * dwk);
                        taps.push(1, -wk, -dwk);
                    } else if i as usize >= n {
                        // Ghost f(n) = 2 f(n−1) − f(n−2).
                        taps.push(n - 1, 2.0 * wk, 2.0 * dwk);
                        taps.push(n - 2, -wk, -dwk);
                    } else {
                        taps.push(i as usize, wk, dwk);
                    }
                }
            }
        }
        taps
    }
}

/// `C` interleaved f32 components on a cell-centred grid.
#[derive(Debug, Clone)]
struct Lattice<const C: usize> {
    grid: Grid3,
    data: Vec<f32>,
    interp: Interpolation,
}

impl<const C: usize> Lattice<C> {
    fn new(grid: Grid3, data: Vec<f32>, interp: Interpolation, what: &str) -> Result<Self> {
        let spacing = [grid.dx, grid.dy, grid.dz];
        if spacing.iter().any(|d| !(d.is_finite() && *d > 0.0))
            || grid.origin.iter().any(|o| !o.is_finite())
        {
            return Err(Error::bad_arg(
                what,
                format!(
                    "grid spacing {spacing:?} m or origin {:?} m is not valid",
                    grid.origin
                ),
                "give positive, finite cell sizes and a finite origin",
            ));
        }
        if grid.is_empty() || data.len() != grid.len() * C {
            return Err(Error::bad_arg(
                what,
                format!(
                    "{} values for a {}×{}×{} grid with {C} component(s) (need {})",
                    data.len(),
                    grid.nz,
                    grid.ny,
                    grid.nx,
                    grid.len() * C
                ),
                "give one value per cell and component, C-order [nz][ny][nx][component]",
            ));
        }
        Ok(Lattice { grid, data, interp })
    }

    fn eval(&self, p: [f64; 3]) -> ([f64; C], [[f64; 3]; C]) {
        let g = &self.grid;
        let tx = AxisTaps::new(p[0], g.origin[0] + 0.5 * g.dx, g.dx, g.nx, self.interp);
        let ty = AxisTaps::new(p[1], g.origin[1] + 0.5 * g.dy, g.dy, g.ny, self.interp);
        let tz = AxisTaps::new(p[2], g.origin[2] + 0.5 * g.dz, g.dz, g.nz, self.interp);
        if tx.n == 4 && ty.n == 4 && tz.n == 4 {
            self.accumulate::<true>(&tx, &ty, &tz)
        } else {
            self.accumulate::<false>(&tx, &ty, &tz)
        }
    }

    /// Σ over the tensor product of the taps. `INTERIOR` (4 taps per axis, no ghost taps):
    /// the same sums in the same order with fixed trip counts and one bounds check, so the
    /// loops unroll; bit-identical to the general form (`interior_fast_path_is_bit_identical`).
    fn accumulate<const INTERIOR: bool>(
        &self,
        tx: &AxisTaps,
        ty: &AxisTaps,
        tz: &AxisTaps,
    ) -> ([f64; C], [[f64; 3]; C]) {
        let g = &self.grid;
        let (nx, ny, nz) = if INTERIOR {
            (4, 4, 4)
        } else {
            (tx.n, ty.n, tz.n)
        };
        if INTERIOR {
            // Interior taps increase along each axis, so this is the largest index read.
            let last = ((tz.idx[3] * g.ny + ty.idx[3]) * g.nx + tx.idx[3]) * C + C - 1;
            assert!(last < self.data.len());
        }
        let mut value = [0.0; C];
        let mut grad = [[0.0; 3]; C];
        for a in 0..nz {
            for b in 0..ny {
                let row = (tz.idx[a] * g.ny + ty.idx[b]) * g.nx;
                let wzy = tz.w[a] * ty.w[b];
                let dz_wy = tz.dw[a] * ty.w[b];
                let wz_dy = tz.w[a] * ty.dw[b];
                for c in 0..nx {
                    let base = (row + tx.idx[c]) * C;
                    let w = wzy * tx.w[c];
                    let dx = wzy * tx.dw[c];
                    let dy = wz_dy * tx.w[c];
                    let dz = dz_wy * tx.w[c];
                    for k in 0..C {
                        let f = f64::from(if INTERIOR {
                            // SAFETY: at most `last`, asserted above.
                            unsafe { *self.data.get_unchecked(base + k) }
                        } else {
                            self.data[base + k]
                        });
                        value[k] += w * f;
                        grad[k][0] += dx * f;
                        grad[k][1] += dy * f;
                        grad[k][2] += dz * f;
                    }
                }
            }
        }
        (value, grad)
    }
}

/// Check that a field's grid is the city's grid (same shape, spacing and origin).
pub fn check_same_grid(field: &Grid3, city: &Grid3, what: &str) -> Result<()> {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + a.abs().max(b.abs()));
    let fix = "resample the field onto the city grid, or give the city it was computed for";
    if (field.nz, field.ny, field.nx) != (city.nz, city.ny, city.nx) {
        return Err(Error::bad_arg(
            what,
            format!(
                "field has nz×ny×nx = {}×{}×{} cells but the city grid has {}×{}×{}",
                field.nz, field.ny, field.nx, city.nz, city.ny, city.nx
            ),
            fix,
        ));
    }
    for (name, a, b) in [
        ("dx", field.dx, city.dx),
        ("dy", field.dy, city.dy),
        ("dz", field.dz, city.dz),
    ] {
        if !close(a, b) {
            return Err(Error::bad_arg(
                what,
                format!("field spacing {name} = {a} m but the city grid has {b} m"),
                fix,
            ));
        }
    }
    if (0..3).any(|c| !close(field.origin[c], city.origin[c])) {
        return Err(Error::bad_arg(
            what,
            format!(
                "field origin {:?} m differs from the city grid origin {:?} m",
                field.origin, city.origin
            ),
            fix,
        ));
    }
    Ok(())
}

/// Sidecar key of a field whose NaN values mark cells outside a prediction
/// (`"outside_prediction": "nan"`, written by `geowind predict`; docs/predict.md).
pub const NAN_MARKER_KEY: &str = "outside_prediction";

/// A gridded wind field, `[nz][ny][nx][3]` f32 (m/s), times a constant `scale`.
#[derive(Debug, Clone)]
pub struct GridWind {
    lattice: Lattice<3>,
    scale: f64,
}

impl GridWind {
    /// Wrap C-order `[nz][ny][nx][3]` data on `grid`.
    pub fn new(grid: Grid3, data: Vec<f32>, interp: Interpolation) -> Result<Self> {
        Ok(GridWind {
            lattice: Lattice::new(grid, data, interp, "wind field")?,
            scale: 1.0,
        })
    }

    /// A predicted field (`geowind predict`, NaN outside the prediction) as the planner reads
    /// it: the NaN cells as 0 m/s, the convention of a marked field file ([`NAN_MARKER_KEY`]).
    /// Converted in place, not copied: fresh memory is slow (docs/benchmarks.md).
    pub fn from_prediction(grid: Grid3, data: Vec<f32>, interp: Interpolation) -> Result<Self> {
        let data = data
            .into_iter()
            .map(|v| if v.is_nan() { 0.0 } else { v })
            .collect();
        GridWind::new(grid, data, interp)
    }

    /// Multiply the field by `s`, e.g. U/U_ref for a reference-speed prediction.
    pub fn scaled(mut self, s: f64) -> Self {
        self.scale *= s;
        self
    }

    pub fn grid(&self) -> &Grid3 {
        &self.lattice.grid
    }

    /// Load `path` (.npy, shape (nz, ny, nx, 3)) for the city on `city`. A sidecar, when present,
    /// must give the city's spacing and origin; without one the array is taken to lie on the
    /// city grid, so only its shape is checked.
    pub fn from_npy(path: &Path, city: &Grid3, interp: Interpolation) -> Result<Self> {
        let arr = npy::read_vector_field(path, "a wind field")?;
        let s = &arr.shape;
        let mut grid = Grid3 {
            nz: s[0],
            ny: s[1],
            nx: s[2],
            ..*city
        };
        // A predicted field (`geowind predict`) marks the air cells outside its patches NaN
        // and says so in its sidecar; only then are NaNs accepted, and read as 0 m/s.
        let mut nan_marked = false;
        if let Some(sc) = Sidecar::read_for(path)? {
            nan_marked = sc.extra.get(NAN_MARKER_KEY).and_then(|v| v.as_str()) == Some("nan");
            grid.dx = sc.dx.unwrap_or(city.dx);
            grid.dy = sc.dy.or(sc.dx).unwrap_or(city.dy);
            grid.dz = sc.dz.unwrap_or(city.dz);
            if let Some(o) = &sc.origin {
                grid.origin = [o[0], o[1], o.get(2).copied().unwrap_or(0.0)];
            }
        }
        check_same_grid(&grid, city, &path.display().to_string())?;
        // A NaN would silently poison every interpolated value near it.
        let bad = arr.data.iter().filter(|v| !v.is_finite()).count();
        let first_bad = if nan_marked {
            arr.data.iter().position(|v| v.is_infinite())
        } else {
            arr.data.iter().position(|v| !v.is_finite())
        };
        if let Some(first) = first_bad {
            let cell = first / 3;
            let (k, j, i) = (
                cell / (grid.nx * grid.ny),
                (cell / grid.nx) % grid.ny,
                cell % grid.nx,
            );
            return Err(Error::bad_file(
                path,
                format!(
                    "has {bad} NaN/inf wind value(s), the first at cell (k, j, i) = ({k}, {j}, {i})"
                ),
                "fill the missing values (e.g. 0 inside buildings) before saving, or, for a field \
                 with unpredicted cells, set \"outside_prediction\": \"nan\" in its sidecar",
            ));
        }
        let data = arr
            .data
            .into_iter()
            .map(|v| if v.is_nan() { 0.0 } else { v as f32 })
            .collect();
        GridWind::new(grid, data, interp)
    }
}

impl WindField for GridWind {
    fn sample(&self, p: [f64; 3]) -> ([f64; 3], Jacobian) {
        let (mut v, mut j) = self.lattice.eval(p);
        if self.scale != 1.0 {
            for (vr, jr) in v.iter_mut().zip(j.iter_mut()) {
                *vr *= self.scale;
                jr.iter_mut().for_each(|d| *d *= self.scale);
            }
        }
        (v, j)
    }
}

/// A gridded scalar volume `[nz][ny][nx]` (e.g. the SDF in metres) with its gradient.
#[derive(Debug, Clone)]
pub struct GridScalar {
    lattice: Lattice<1>,
}

impl GridScalar {
    pub fn new(grid: Grid3, data: Vec<f32>, interp: Interpolation) -> Result<Self> {
        Ok(GridScalar {
            lattice: Lattice::new(grid, data, interp, "scalar field")?,
        })
    }

    pub fn grid(&self) -> &Grid3 {
        &self.lattice.grid
    }

    /// Value at `p` and its gradient.
    pub fn sample(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let (v, g) = self.lattice.eval(p);
        (v[0], g[0])
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn interior_fast_path_is_bit_identical() {
        use rand::{Rng, SeedableRng};
        let grid = super::Grid3 {
            nx: 9,
            ny: 8,
            nz: 7,
            dx: 4.0,
            dy: 4.0,
            dz: 1.5,
            origin: [10.0, -3.0, 0.0],
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let data: Vec<f32> = (0..grid.len() * 3)
            .map(|_| rng.r#gen::<f32>() - 0.5)
            .collect();
        let lat =
            super::Lattice::<3>::new(grid, data, super::Interpolation::CatmullRom, "t").unwrap();
        let mut interior = 0;
        for _ in 0..2000 {
            let p = [
                rng.gen_range(5.0..50.0),
                rng.gen_range(-8.0..32.0),
                rng.gen_range(-1.0..12.0),
            ];
            let g = &lat.grid;
            let tx = super::AxisTaps::new(p[0], g.origin[0] + 0.5 * g.dx, g.dx, g.nx, lat.interp);
            let ty = super::AxisTaps::new(p[1], g.origin[1] + 0.5 * g.dy, g.dy, g.ny, lat.interp);
            let tz = super::AxisTaps::new(p[2], g.origin[2] + 0.5 * g.dz, g.dz, g.nz, lat.interp);
            interior += usize::from(tx.n == 4 && ty.n == 4 && tz.n == 4);
            let (v, d) = lat.eval(p);
            let (w, e) = lat.accumulate::<false>(&tx, &ty, &tz);
            for k in 0..3 {
                assert_eq!(v[k].to_bits(), w[k].to_bits(), "value at {p:?}");
                for a in 0..3 {
                    assert_eq!(d[k][a].to_bits(), e[k][a].to_bits(), "gradient at {p:?}");
                }
            }
        }
        assert!(interior > 200, "{interior} interior samples");
    }

    use super::*;
    use approx::assert_abs_diff_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn grid() -> Grid3 {
        Grid3 {
            nx: 7,
            ny: 6,
            nz: 5,
            dx: 4.0,
            dy: 3.0,
            dz: 1.5,
            origin: [10.0, -20.0, 0.0],
        }
    }

    /// An affine vector field w = b + M x sampled at cell centres.
    fn affine(g: &Grid3) -> (Vec<f32>, [f64; 3], Jacobian) {
        // Dyadic values: exactly representable in f32 at the sampled points.
        let b = [1.5, -0.25, 0.125];
        let m = [
            [0.25, -0.5, 0.125],
            [0.0625, 0.5, -0.25],
            [-0.125, 0.25, 0.5],
        ];
        let mut data = Vec::with_capacity(g.len() * 3);
        for k in 0..g.nz {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let x = g.centre(k, j, i);
                    for r in 0..3 {
                        data.push((b[r] + (0..3).map(|c| m[r][c] * x[c]).sum::<f64>()) as f32);
                    }
                }
            }
        }
        (data, b, m)
    }

    fn random_inside(rng: &mut ChaCha8Rng, g: &Grid3) -> [f64; 3] {
        let lo = g.centre(0, 0, 0);
        let hi = g.centre(g.nz - 1, g.ny - 1, g.nx - 1);
        [0, 1, 2].map(|c| rng.gen_range(lo[c]..hi[c]))
    }

    #[test]
    fn both_interpolants_reproduce_linear_fields_exactly() {
        let g = grid();
        let (data, b, m) = affine(&g);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
            let f = GridWind::new(g, data.clone(), interp).unwrap();
            for _ in 0..500 {
                let p = random_inside(&mut rng, &g);
                let (v, jac) = f.sample(p);
                for r in 0..3 {
                    let exact = b[r] + (0..3).map(|c| m[r][c] * p[c]).sum::<f64>();
                    assert_abs_diff_eq!(v[r], exact, epsilon = 1e-9);
                    for c in 0..3 {
                        assert_abs_diff_eq!(jac[r][c], m[r][c], epsilon = 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let g = grid();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let data: Vec<f32> = (0..g.len() * 3).map(|_| rng.gen_range(-5.0..5.0)).collect();
        let h = 1e-5;
        for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
            let f = GridWind::new(g, data.clone(), interp).unwrap();
            let mut worst: f64 = 0.0;
            for _ in 0..500 {
                let p = random_inside(&mut rng, &g);
                let (_, jac) = f.sample(p);
                for c in 0..3 {
                    let (mut pp, mut pm) = (p, p);
                    pp[c] += h;
                    pm[c] -= h;
                    let (vp, vm) = (f.value(pp), f.value(pm));
                    for r in 0..3 {
                        worst = worst.max((jac[r][c] - (vp[r] - vm[r]) / (2.0 * h)).abs());
                    }
                }
            }
            eprintln!("{interp:?}: worst |J − FD| = {worst:.2e} 1/s");
            // Trilinear kinks at cell planes; seeded points never land within h of one.
            assert!(worst < 1e-5, "{interp:?}: {worst:e}");
        }
    }

    #[test]
    fn catmull_rom_derivative_is_continuous_across_cell_planes() {
        let g = grid();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let data: Vec<f32> = (0..g.len()).map(|_| rng.gen_range(-5.0..5.0)).collect();
        let plane_x = g.centre(0, 0, 3)[0];
        let p = |x: f64| [x, -12.3, 3.1];
        let cr = GridScalar::new(g, data.clone(), Interpolation::CatmullRom).unwrap();
        let jump_cr = (cr.sample(p(plane_x + 1e-9)).1[0] - cr.sample(p(plane_x - 1e-9)).1[0]).abs();
        assert!(jump_cr < 1e-6, "C1 jump {jump_cr}");
        let tl = GridScalar::new(g, data, Interpolation::Trilinear).unwrap();
        let jump_tl = (tl.sample(p(plane_x + 1e-9)).1[0] - tl.sample(p(plane_x - 1e-9)).1[0]).abs();
        assert!(
            jump_tl > 1e-3,
            "trilinear is expected to kink here, jump {jump_tl}"
        );
    }

    #[test]
    fn interpolants_hit_the_cell_centre_values() {
        let g = grid();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let data: Vec<f32> = (0..g.len()).map(|_| rng.gen_range(-5.0..5.0)).collect();
        for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
            let f = GridScalar::new(g, data.clone(), interp).unwrap();
            for (k, j, i) in [(0, 0, 0), (2, 3, 4), (4, 5, 6), (1, 5, 0)] {
                let v = f.sample(g.centre(k, j, i)).0;
                assert_abs_diff_eq!(v, f64::from(data[g.idx(k, j, i)]), epsilon = 1e-6);
            }
        }
    }

    #[test]
    fn out_of_domain_queries_clamp_with_zero_normal_derivative() {
        let g = grid();
        let (data, _, _) = affine(&g);
        for interp in [Interpolation::Trilinear, Interpolation::CatmullRom] {
            let f = GridWind::new(g, data.clone(), interp).unwrap();
            let edge = g.centre(2, 0, 3);
            let outside = [edge[0], edge[1] - 50.0, edge[2]];
            let (v_out, j_out) = f.sample(outside);
            let (v_edge, _) = f.sample(edge);
            for r in 0..3 {
                assert_abs_diff_eq!(v_out[r], v_edge[r], epsilon = 1e-9);
                assert_eq!(j_out[r][1], 0.0);
            }
            let (v, _) = f.sample([f64::NAN, 0.0, 0.0]);
            assert!(v.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn mismatched_grid_is_a_clear_error() {
        let city = grid();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.npy");
        let wrong = Grid3 { nx: 8, ..city };
        let zeros = vec![0f32; wrong.len() * 3];
        npy::write(&p, &[wrong.nz, wrong.ny, wrong.nx, 3], &zeros).unwrap();
        let e = GridWind::from_npy(&p, &city, Interpolation::Trilinear).unwrap_err();
        assert!(e.to_string().contains("5×6×8"), "{e}");

        let zeros = vec![0f32; city.len() * 3];
        npy::write(&p, &[city.nz, city.ny, city.nx, 3], &zeros).unwrap();
        std::fs::write(
            dir.path().join("w.json"),
            r#"{"dx":2,"dy":3,"dz":1.5,"origin":[10,-20,0]}"#,
        )
        .unwrap();
        let e = GridWind::from_npy(&p, &city, Interpolation::Trilinear).unwrap_err();
        assert!(e.to_string().contains("dx = 2"), "{e}");

        std::fs::write(
            dir.path().join("w.json"),
            r#"{"dx":4,"dy":3,"dz":1.5,"origin":[0,0,0]}"#,
        )
        .unwrap();
        let e = GridWind::from_npy(&p, &city, Interpolation::Trilinear).unwrap_err();
        assert!(e.to_string().contains("origin"), "{e}");

        std::fs::write(
            dir.path().join("w.json"),
            r#"{"dx":4,"dy":3,"dz":1.5,"origin":[10,-20,0]}"#,
        )
        .unwrap();
        let f = GridWind::from_npy(&p, &city, Interpolation::CatmullRom).unwrap();
        assert_eq!(f.grid(), &city);

        let e = GridWind::new(city, vec![0.0; 5], Interpolation::Trilinear).unwrap_err();
        assert!(e.to_string().contains("5 values"), "{e}");
        let flat = Grid3 { dz: 0.0, ..city };
        let e = GridScalar::new(flat, vec![0.0; flat.len()], Interpolation::Trilinear).unwrap_err();
        assert!(e.to_string().contains("spacing"), "{e}");
    }

    #[test]
    fn power_law_profile_follows_design_formula() {
        let wind = Wind {
            speed: 4.0,
            dir_deg: 270.0,
        };
        let f = ProfileWind::power_law(wind);
        let (v, jac) = f.sample([0.0, 0.0, 75.0]);
        let u = 4.0 * 7.5f64.powf(0.15);
        assert_abs_diff_eq!(v[0], u, epsilon = 1e-12);
        assert_abs_diff_eq!(v[1], 0.0, epsilon = 1e-12);
        let h = 1e-5;
        let fd = (f.value([0.0, 0.0, 75.0 + h])[0] - f.value([0.0, 0.0, 75.0 - h])[0]) / (2.0 * h);
        assert_abs_diff_eq!(jac[0][2], fd, epsilon = 1e-8);
        // Southerly: blows north.
        let s = ProfileWind::power_law(Wind {
            speed: 2.0,
            dir_deg: 180.0,
        });
        let v = s.value([0.0, 0.0, 10.0]);
        assert_abs_diff_eq!(v[1], 2.0, epsilon = 1e-12);
        assert_eq!(s.value([0.0, 0.0, -1.0]), [0.0; 3]);
    }

    #[test]
    fn table_profile_is_exact_on_linear_data_and_scaled() {
        let z = vec![0.0, 10.0, 25.0, 60.0, 120.0];
        let speed: Vec<f64> = z.iter().map(|z| 1.0 + 0.02 * z).collect();
        let table = Profile::table(z, speed).unwrap();
        let wind = Wind {
            speed: 8.0,
            dir_deg: 270.0,
        };
        let f = ProfileWind::table(wind, table, 4.0).unwrap();
        for zq in [3.0, 17.5, 59.0, 100.0] {
            let (v, jac) = f.sample([0.0, 0.0, zq]);
            assert_abs_diff_eq!(v[0], 2.0 * (1.0 + 0.02 * zq), epsilon = 1e-12);
            assert_abs_diff_eq!(jac[0][2], 2.0 * 0.02, epsilon = 1e-12);
        }
        // Clamped above the table.
        assert_abs_diff_eq!(f.value([0.0, 0.0, 500.0])[0], 2.0 * 3.4, epsilon = 1e-12);
        assert!(Profile::table(vec![0.0, 0.0], vec![1.0, 2.0]).is_err());
    }

    #[test]
    fn table_profile_slope_matches_differences_on_curved_data() {
        let z: Vec<f64> = vec![2.0, 5.0, 10.0, 20.0, 40.0, 80.0, 150.0];
        let speed: Vec<f64> = z
            .iter()
            .map(|z: &f64| (z / 10.0).powf(0.15) * 4.0)
            .collect();
        let p = Profile::table(z, speed).unwrap();
        let h = 1e-6;
        for zq in [3.0, 7.7, 33.0, 149.0] {
            let (_, s) = p.speed_and_slope(zq);
            let fd = (p.speed_and_slope(zq + h).0 - p.speed_and_slope(zq - h).0) / (2.0 * h);
            assert_abs_diff_eq!(s, fd, epsilon = 1e-6);
        }
    }
}
