//! Sub-grid turbulence and walls.
//!
//! Eddy viscosity of Smagorinsky (1963, Mon. Weather Rev. 91:99): ν_t = ℓ²|S̄|, |S̄| = √(2 S̄ᵢⱼS̄ᵢⱼ),
//! with the mixing length ℓ = min(C_s Δ, κ d_wall), Δ = (Δx Δy Δz)^⅓, C_s = 0.1 (the value
//! commonly used for sheared and wall-bounded flows; Deardorff 1970, Pope "Turbulent Flows"
//! §13.4) and κ = 0.41. The wall cap (Mason & Thomson 1992, J. Fluid Mech. 242:51) keeps ℓ
//! from exceeding the distance to the nearest wall.
//!
//! Momentum diffusion ∂u/∂t = ∇·((ν + ν_t)∇u) is explicit on each staggered component (the
//! ∇·(ν_t ∇uᵀ) part is dropped: it vanishes for constant ν_t and is small next to the
//! resolved transport). Lateral building walls act as no-slip through their zero face values.
//! Horizontal walls (ground, roofs) instead get the log-law wall stress τ = ρ u*², u* = κ U_p /
//! ln(z_p/z₀) at the first face height z_p = Δz/2, applied implicitly (Schumann 1975, J. Comput.
//! Phys. 18:376), because the 1.5 m first cell is far above the viscous sublayer.

use super::mac::{Comp, MacGrid, Role, Velocity};
use rayon::prelude::*;

pub const KARMAN: f64 = 0.41;
/// Kinematic viscosity of air, m²/s.
pub const NU_AIR: f64 = 1.5e-5;
/// FTCS stability bound ν Δt Σ 1/h² ≤ ½, with margin.
const DIFFUSION_NUMBER: f64 = 0.45;

#[derive(Clone, Copy, Debug)]
pub struct LesParams {
    pub smagorinsky: f64,
    /// Aerodynamic roughness of ground and roofs, m.
    pub z0: f64,
}

/// The LES's arrays: the eddy viscosity of the step, the mixing length of every cell (fixed by
/// the geometry, so computed once) and a face-viscosity buffer reused by the three components.
pub struct LesState {
    /// Eddy viscosity at cell centres (0 in solids), m²/s.
    pub nu: Vec<f64>,
    /// ℓ = min(C_s Δ, κ d_wall) of every fluid cell (0 in solids), m.
    mixing_len: Vec<f64>,
    face_nu: Vec<f64>,
}

impl LesState {
    pub fn new(g: &MacGrid, p: &LesParams) -> Self {
        let (nx, ny) = (g.nx, g.ny);
        let delta = (g.dx * g.dy * g.dz).cbrt();
        let mut mixing_len = vec![0.0; g.n_cells()];
        mixing_len
            .par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, plane)| {
                for j in 0..ny {
                    for i in 0..nx {
                        if g.fluid[g.cell(k, j, i)] {
                            plane[j * nx + i] =
                                (p.smagorinsky * delta).min(KARMAN * wall_distance(g, k, j, i));
                        }
                    }
                }
            });
        LesState {
            nu: vec![0.0; g.n_cells()],
            mixing_len,
            face_nu: Vec::new(),
        }
    }
}

/// Smagorinsky eddy viscosity at cell centres into `state.nu` (0 in solids), capped at the
/// explicit diffusion stability limit for `dt`. Returns the number of capped cells.
pub fn eddy_viscosity(g: &MacGrid, vel: &Velocity, dt: f64, state: &mut LesState) -> usize {
    let (nx, ny, nz) = (g.nx, g.ny, g.nz);
    let mixing_len = &state.mixing_len;
    let nu = &mut state.nu;
    let nu_cap =
        DIFFUSION_NUMBER / (dt * (1.0 / (g.dx * g.dx) + 1.0 / (g.dy * g.dy) + 1.0 / (g.dz * g.dz)));
    let capped: usize = nu
        .par_chunks_mut(nx * ny)
        .enumerate()
        .map(|(k, plane)| {
            let mut capped = 0;
            let interior_plane = k >= 1 && k + 1 < nz && nx >= 3;
            for j in 0..ny {
                let fast = interior_plane && j >= 1 && j + 1 < ny;
                for i in 0..nx {
                    let c = g.cell(k, j, i);
                    if !g.fluid[c] {
                        plane[j * nx + i] = 0.0;
                        continue;
                    }
                    let g3 = if fast && i >= 1 && i + 1 < nx {
                        interior_gradient(g, vel, k, j, i)
                    } else {
                        gradient(g, vel, k, j, i)
                    };
                    let ss = strain_sum(&g3);
                    let strain = (2.0 * ss).sqrt();
                    let len = mixing_len[c];
                    let mut v = NU_AIR + len * len * strain;
                    if v > nu_cap {
                        v = nu_cap;
                        capped += 1;
                    }
                    plane[j * nx + i] = v;
                }
            }
            capped
        })
        .sum();
    capped
}

/// The velocity gradient g3[axis][comp] = ∂u_comp/∂x_axis at fluid cell (k, j, i): centred
/// differences of cell-centre velocity, one-sided at the domain edge, and the diagonal from
/// the cell's own faces.
fn gradient(g: &MacGrid, vel: &Velocity, k: usize, j: usize, i: usize) -> [[f64; 3]; 3] {
    let (nx, ny, nz) = (g.nx, g.ny, g.nz);
    let h = g.spacing();
    let centre = |k: usize, j: usize, i: usize| vel.at_centre(g, k, j, i);
    let grad = |axis: usize| -> [f64; 3] {
        let (n, pos) = [(nx, i), (ny, j), (nz, k)][axis];
        let lo = pos.saturating_sub(1);
        let hi = (pos + 1).min(n - 1);
        if hi == lo {
            return [0.0; 3];
        }
        let at = |q: usize| match axis {
            0 => centre(k, j, q),
            1 => centre(k, q, i),
            _ => centre(q, j, i),
        };
        let (a, b) = (at(lo), at(hi));
        let span = (hi - lo) as f64 * h[axis];
        [
            (b[0] - a[0]) / span,
            (b[1] - a[1]) / span,
            (b[2] - a[2]) / span,
        ]
    };
    let mut g3 = [grad(0), grad(1), grad(2)];
    g3[0][0] = (vel.u[g.idx(Comp::U, k, j, i + 1)] - vel.u[g.idx(Comp::U, k, j, i)]) / g.dx;
    g3[1][1] = (vel.v[g.idx(Comp::V, k, j + 1, i)] - vel.v[g.idx(Comp::V, k, j, i)]) / g.dy;
    g3[2][2] = (vel.w[g.idx(Comp::W, k + 1, j, i)] - vel.w[g.idx(Comp::W, k, j, i)]) / g.dz;
    g3
}

/// S̄ᵢⱼS̄ᵢⱼ of the gradient g3 (S̄ = (g3 + g3ᵀ)/2), summed row by row.
fn strain_sum(g3: &[[f64; 3]; 3]) -> f64 {
    let mut ss = 0.0;
    for (a, row) in g3.iter().enumerate() {
        for (b, col) in g3.iter().enumerate() {
            let s = 0.5 * (row[b] + col[a]);
            ss += s * s;
        }
    }
    ss
}

/// [`gradient`] at a cell whose six neighbours all exist: the same differences over the same
/// 2h spans, with direct indices instead of its bounds logic, and without the centred
/// differences of the diagonal that the face differences replace.
#[inline(always)]
fn interior_gradient(g: &MacGrid, vel: &Velocity, k: usize, j: usize, i: usize) -> [[f64; 3]; 3] {
    let (nx, ny) = (g.nx, g.ny);
    let iu = g.idx(Comp::U, k, j, i);
    let iv = g.idx(Comp::V, k, j, i);
    let iw = g.idx(Comp::W, k, j, i);
    let (u, v, w) = (&vel.u[..], &vel.v[..], &vel.w[..]);
    // Strides of the three face arrays along x, y, z.
    let su = [1, nx + 1, (nx + 1) * ny];
    let sv = [1, nx, nx * (ny + 1)];
    let sw = [1, nx, nx * ny];
    // Cell-centre components (`Velocity::at_centre`) of the neighbour d cells away along an
    // axis (stride of that axis in each face array).
    let cu = |o: isize| {
        let a = (iu as isize + o) as usize;
        0.5 * (u[a] + u[a + 1])
    };
    let cv = |o: isize| {
        let a = (iv as isize + o) as usize;
        0.5 * (v[a] + v[a + nx])
    };
    let cw = |o: isize| {
        let a = (iw as isize + o) as usize;
        0.5 * (w[a] + w[a + nx * ny])
    };
    let h = g.spacing();
    let span = [2.0 * h[0], 2.0 * h[1], 2.0 * h[2]];
    let mut g3 = [[0.0f64; 3]; 3];
    // Along x: ∂v/∂x, ∂w/∂x from the cells at i ± 1.
    g3[0][1] = (cv(sv[0] as isize) - cv(-(sv[0] as isize))) / span[0];
    g3[0][2] = (cw(sw[0] as isize) - cw(-(sw[0] as isize))) / span[0];
    // Along y: ∂u/∂y, ∂w/∂y.
    g3[1][0] = (cu(su[1] as isize) - cu(-(su[1] as isize))) / span[1];
    g3[1][2] = (cw(sw[1] as isize) - cw(-(sw[1] as isize))) / span[1];
    // Along z: ∂u/∂z, ∂v/∂z.
    g3[2][0] = (cu(su[2] as isize) - cu(-(su[2] as isize))) / span[2];
    g3[2][1] = (cv(sv[2] as isize) - cv(-(sv[2] as isize))) / span[2];
    g3[0][0] = (u[iu + 1] - u[iu]) / g.dx;
    g3[1][1] = (v[iv + nx] - v[iv]) / g.dy;
    g3[2][2] = (w[iw + nx * ny] - w[iw]) / g.dz;
    g3
}

/// Distance from the centre of fluid cell (k, j, i) to the ground or the nearest face of a
/// face-adjacent solid cell; far from walls only the ground counts.
fn wall_distance(g: &MacGrid, k: usize, j: usize, i: usize) -> f64 {
    let mut d = (k as f64 + 0.5) * g.dz;
    let solid = |k: usize, j: usize, i: usize| !g.fluid[g.cell(k, j, i)];
    if (i > 0 && solid(k, j, i - 1)) || (i + 1 < g.nx && solid(k, j, i + 1)) {
        d = d.min(0.5 * g.dx);
    }
    if (j > 0 && solid(k, j - 1, i)) || (j + 1 < g.ny && solid(k, j + 1, i)) {
        d = d.min(0.5 * g.dy);
    }
    if k > 0 && solid(k - 1, j, i) {
        d = d.min(0.5 * g.dz);
    }
    if k + 1 < g.nz && solid(k + 1, j, i) {
        d = d.min(0.5 * g.dz);
    }
    d
}

/// Viscosity at the faces of component `c` into `out` (resized; every value is written): the
/// mean of the (fluid) cells beside each face.
fn face_viscosity(g: &MacGrid, c: Comp, nu: &[f64], out: &mut Vec<f64>) {
    let [ni, nj, nk] = g.dims(c);
    out.resize(ni * nj * nk, 0.0);
    out.par_chunks_mut(ni * nj)
        .enumerate()
        .for_each(|(k, plane)| {
            for j in 0..nj {
                for i in 0..ni {
                    let (mut s, mut n) = (0.0, 0);
                    let mut add = |k: usize, j: usize, i: usize| {
                        let c = g.cell(k, j, i);
                        if g.fluid[c] {
                            s += nu[c];
                            n += 1;
                        }
                    };
                    match c {
                        Comp::U => {
                            if i > 0 {
                                add(k, j, i - 1);
                            }
                            if i < g.nx {
                                add(k, j, i);
                            }
                        }
                        Comp::V => {
                            if j > 0 {
                                add(k, j - 1, i);
                            }
                            if j < g.ny {
                                add(k, j, i);
                            }
                        }
                        Comp::W => {
                            if k > 0 {
                                add(k - 1, j, i);
                            }
                            if k < g.nz {
                                add(k, j, i);
                            }
                        }
                    }
                    plane[j * ni + i] = if n > 0 { s / n as f64 } else { 0.0 };
                }
            }
        });
}

/// One explicit diffusion step with viscosity `state.nu` (cell centres) from `vel` into `out`,
/// then the wall stress on horizontal surfaces. Non-open faces are copied.
pub fn diffuse(
    g: &MacGrid,
    vel: &Velocity,
    state: &mut LesState,
    p: &LesParams,
    dt: f64,
    out: &mut Velocity,
) {
    let zp = 0.5 * g.dz;
    let log_coeff = (KARMAN / (zp / p.z0).ln()).powi(2);
    let h = g.spacing();
    let mut nuf = std::mem::take(&mut state.face_nu);
    for c in Comp::ALL {
        face_viscosity(g, c, &state.nu, &mut nuf);
        let nuf = &nuf[..];
        let [ni, nj, nk] = g.dims(c);
        let roles = g.roles(c);
        let src = vel.comp(c);
        out.comp_mut(c)
            .par_chunks_mut(ni * nj)
            .enumerate()
            .for_each(|(k, plane)| {
                for j in 0..nj {
                    for i in 0..ni {
                        let n = (k * nj + j) * ni + i;
                        let f = src[n];
                        if !matches!(roles[n], Role::Open | Role::Outflow) {
                            plane[j * ni + i] = f;
                            continue;
                        }
                        let mut acc = 0.0;
                        // Axis neighbours; absent ones (domain edge) carry no flux: symmetry,
                        // free-slip top, zero-gradient outflow.
                        let pos = [i, j, k];
                        let dims = [ni, nj, nk];
                        let stride = [1, ni, ni * nj];
                        let mut horizontal_wall_below = false;
                        for axis in 0..3 {
                            let coef = 1.0 / (h[axis] * h[axis]);
                            for up in [false, true] {
                                let m = if up {
                                    if pos[axis] + 1 >= dims[axis] {
                                        continue;
                                    }
                                    n + stride[axis]
                                } else {
                                    if pos[axis] == 0 {
                                        continue;
                                    }
                                    n - stride[axis]
                                };
                                // Tangential components over a roof use the wall stress below.
                                if axis == 2 && !up && c != Comp::W && roles[m] == Role::Fixed {
                                    horizontal_wall_below = true;
                                    continue;
                                }
                                acc += 0.5 * (nuf[n] + nuf[m]) * (src[m] - f) * coef;
                            }
                        }
                        let mut value = f + dt * acc;
                        if c != Comp::W && (k == 0 || horizontal_wall_below) {
                            let speed = horizontal_speed(g, vel, c, k, j, i);
                            value /= 1.0 + dt * log_coeff * speed / g.dz;
                        }
                        plane[j * ni + i] = value;
                    }
                }
            });
    }
    state.face_nu = nuf;
}

/// Horizontal speed at a u or v face: the face value and the mean of the four nearest faces
/// of the other horizontal component.
fn horizontal_speed(g: &MacGrid, vel: &Velocity, c: Comp, k: usize, j: usize, i: usize) -> f64 {
    let (own, other) = match c {
        Comp::U => {
            let own = vel.u[g.idx(Comp::U, k, j, i)];
            let mut s = 0.0;
            let mut n = 0;
            for ii in [i.saturating_sub(1), i.min(g.nx - 1)] {
                for jj in [j, j + 1] {
                    s += vel.v[g.idx(Comp::V, k, jj, ii)];
                    n += 1;
                }
            }
            (own, s / n as f64)
        }
        _ => {
            let own = vel.v[g.idx(Comp::V, k, j, i)];
            let mut s = 0.0;
            let mut n = 0;
            for jj in [j.saturating_sub(1), j.min(g.ny - 1)] {
                for ii in [i, i + 1] {
                    s += vel.u[g.idx(Comp::U, k, jj, ii)];
                    n += 1;
                }
            }
            (own, s / n as f64)
        }
    };
    (own * own + other * other).sqrt()
}
