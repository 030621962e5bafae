//! Semi-Lagrangian advection (Stam 1999, "Stable Fluids", SIGGRAPH): every face value is
//! replaced by the value found at the point the flow carried to it one step ago. The departure
//! point is traced back with the second-order midpoint rule (RK2) on trilinearly interpolated
//! velocity, and the advected component is read there with a cubic of [`interp`]: the
//! Catmull–Rom cubic clamped to its cell's corners (the default since solver version 4) or the
//! monotone cubic (version 3). Both keep the scheme unconditionally stable and free of new
//! extrema, and are far less diffusive than trilinear reading.
//!
//! Departure points outside the domain behind an inflow side take the inflow profile; elsewhere
//! they are clamped to the nearest samples (zero normal gradient: outflow, symmetry, top).
//! Advecting the outflow faces the same way realizes the convective outflow condition
//! ∂u/∂t + U·∇u = 0.

use super::boundary::{Inflow, SideKind};
use super::interp::{clamped_cubic_3d, cubic_3d_in, linear_3d};
use super::mac::{Comp, EAST, MacGrid, NORTH, Role, SOUTH, Velocity, WEST};
use super::solver::Interpolant;
use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
mod lanes;

/// Reads the staggered velocity at arbitrary points of the domain.
pub struct Sampler<'a> {
    pub grid: &'a MacGrid,
    pub vel: &'a Velocity,
    pub inflow: &'a Inflow,
    pub interpolant: Interpolant,
}

impl Sampler<'_> {
    /// Whether `p` lies beyond an inflow side.
    #[inline(always)]
    fn is_beyond_inflow(&self, p: [f64; 3]) -> bool {
        let g = self.grid;
        let lx = g.nx as f64 * g.dx;
        let ly = g.ny as f64 * g.dy;
        let enters = |side: usize| g.sides[side] == SideKind::Inflow;
        (p[0] < 0.0 && enters(WEST))
            || (p[0] > lx && enters(EAST))
            || (p[1] < 0.0 && enters(SOUTH))
            || (p[1] > ly && enters(NORTH))
    }

    /// The inflow value if `p` lies beyond an inflow side, else None.
    #[inline(always)]
    fn beyond_inflow(&self, c: Comp, p: [f64; 3]) -> Option<f64> {
        self.is_beyond_inflow(p)
            .then(|| self.inflow.value_at(c, p[2]))
    }

    /// The value the air beyond an inflow side carries in (with the tangential perturbations
    /// of a three-component inflow), else None.
    #[inline(always)]
    fn transported_beyond_inflow(&self, c: Comp, p: [f64; 3]) -> Option<f64> {
        self.is_beyond_inflow(p)
            .then(|| self.inflow.transported_value(self.grid, c, p))
    }

    #[inline(always)]
    fn index_of(&self, c: Comp, p: [f64; 3]) -> [f64; 3] {
        let o = c.offset();
        let h = self.grid.spacing();
        [p[0] / h[0] - o[0], p[1] / h[1] - o[1], p[2] / h[2] - o[2]]
    }

    #[inline(always)]
    pub fn linear(&self, c: Comp, p: [f64; 3]) -> f64 {
        if let Some(v) = self.beyond_inflow(c, p) {
            return v;
        }
        let dims = self.grid.dims(c);
        let data = self.vel.comp(c);
        linear_3d(data, dims, self.index_of(c, p))
    }

    #[inline(always)]
    pub fn cubic(&self, c: Comp, p: [f64; 3]) -> f64 {
        self.cubic_in::<false>(c, p)
    }

    /// [`Sampler::cubic`]; `WIDE` only in code compiled with AVX2 (see `cubic_3d_in`).
    #[inline(always)]
    fn cubic_in<const WIDE: bool>(&self, c: Comp, p: [f64; 3]) -> f64 {
        if let Some(v) = self.transported_beyond_inflow(c, p) {
            return v;
        }
        let dims = self.grid.dims(c);
        let data = self.vel.comp(c);
        if self.interpolant == Interpolant::ClampedCubic {
            return clamped_cubic_3d(data, dims, self.index_of(c, p));
        }
        cubic_3d_in::<WIDE>(data, dims, self.index_of(c, p))
    }

    /// Trilinear velocity at `p`. Same values as `linear` per component; the inflow test,
    /// which does not depend on the component, is made once.
    #[inline(always)]
    pub fn velocity(&self, p: [f64; 3]) -> [f64; 3] {
        // Written out per component rather than with `[T; 3]::map`, whose closure the
        // compiler did not inline (an out-of-line call per component and point).
        if self.is_beyond_inflow(p) {
            let z = p[2];
            return [
                self.inflow.value_at(Comp::U, z),
                self.inflow.value_at(Comp::V, z),
                self.inflow.value_at(Comp::W, z),
            ];
        }
        let g = self.grid;
        // p / h is the same for the three components (only the staggering offset differs):
        // divide once instead of three times; `index_of` computes the same p / h − offset.
        let h = g.spacing();
        let q = [p[0] / h[0], p[1] / h[1], p[2] / h[2]];
        [
            self.linear_at(Comp::U, q),
            self.linear_at(Comp::V, q),
            self.linear_at(Comp::W, q),
        ]
    }

    /// Trilinear read of component `c` at q = p / h (the same index as `index_of`).
    #[inline(always)]
    fn linear_at(&self, c: Comp, q: [f64; 3]) -> f64 {
        let o = c.offset();
        let f = [q[0] - o[0], q[1] - o[1], q[2] - o[2]];
        linear_3d(self.vel.comp(c), self.grid.dims(c), f)
    }
}

/// Advect `old` by itself over `dt` into `out` (same shapes). Faces that are not open or
/// outflow keep their boundary value. Runs the fastest [`Kernel`] this CPU has; all give
/// bit-identical results.
pub fn advect(
    g: &MacGrid,
    old: &Velocity,
    inflow: &Inflow,
    dt: f64,
    interpolant: Interpolant,
    out: &mut Velocity,
) {
    advect_with(Kernel::best(), g, old, inflow, dt, interpolant, out)
}

/// The machine code the advection runs: the same floating-point operations in the same order
/// on every kernel (wider registers only hold more independent faces; no fused multiply–add
/// is enabled), so the result does not depend on the choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Baseline x86-64 / any architecture: one face after the other.
    Scalar,
    /// Four faces at once in AVX2 registers (`lanes::Avx2`), and the AVX2 interior block of
    /// the monotone cubic.
    Avx2,
    /// Eight faces at once in AVX-512 registers (`lanes::Avx512`).
    Avx512,
}

impl Kernel {
    /// The widest kernel this CPU runs.
    pub fn best() -> Kernel {
        if simd_available() {
            Kernel::Avx512
        } else if avx2_available() {
            Kernel::Avx2
        } else {
            Kernel::Scalar
        }
    }

    /// Whether this CPU has the features of the kernel.
    pub fn available(self) -> bool {
        match self {
            Kernel::Scalar => true,
            Kernel::Avx2 => avx2_available(),
            Kernel::Avx512 => simd_available(),
        }
    }
}

/// [`advect`] on a chosen kernel (a kernel the CPU lacks falls back to [`Kernel::Scalar`]).
pub fn advect_with(
    kernel: Kernel,
    g: &MacGrid,
    old: &Velocity,
    inflow: &Inflow,
    dt: f64,
    interpolant: Interpolant,
    out: &mut Velocity,
) {
    let s = Sampler {
        grid: g,
        vel: old,
        inflow,
        interpolant,
    };
    let kernel = if kernel.available() {
        kernel
    } else {
        Kernel::Scalar
    };
    for c in Comp::ALL {
        let [ni, nj, _] = g.dims(c);
        out.comp_mut(c)
            .par_chunks_mut(ni * nj)
            .enumerate()
            .for_each(|(k, plane)| match kernel {
                // SAFETY: `kernel.available()`: the CPU has the features these enable.
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx512 => unsafe { advect_plane_avx512(&s, c, k, dt, plane) },
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx2 => unsafe { advect_plane_avx2(&s, c, k, dt, plane) },
                _ => advect_plane(&s, c, k, dt, plane),
            });
    }
}

/// Whether this CPU has all the named features (false off x86-64).
macro_rules! cpu_has {
    ($($feature:tt),+) => {{
        #[cfg(target_arch = "x86_64")]
        {
            true $(&& std::arch::is_x86_feature_detected!($feature))+
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }};
}

/// Whether this CPU runs the AVX-512 kernels (advection lanes, multigrid rows).
pub fn simd_available() -> bool {
    cpu_has!("avx512f", "avx512dq", "avx512vl", "avx2")
}

/// Whether this CPU runs the AVX2 advection kernel.
pub fn avx2_available() -> bool {
    cpu_has!("avx2")
}

/// Lane backends of [`advect_plane_in`].
const NO_LANES: u8 = 0;
const AVX2_LANES: u8 = 1;
const AVX512_LANES: u8 = 2;

/// [`advect_plane`] compiled with AVX-512: eight faces at once, and the AVX2 interior block of
/// the monotone cubic (`interp::cubic_3d_in::<true>`).
///
/// # Safety
/// The CPU must support avx2, avx512f, avx512dq and avx512vl ([`simd_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
pub unsafe fn advect_plane_avx512(s: &Sampler, c: Comp, k: usize, dt: f64, plane: &mut [f64]) {
    advect_plane_in::<true, AVX512_LANES>(s, c, k, dt, plane)
}

/// [`advect_plane`] compiled with AVX2: four faces at once, and the AVX2 interior block of the
/// monotone cubic.
///
/// # Safety
/// The CPU must support avx2 ([`avx2_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub unsafe fn advect_plane_avx2(s: &Sampler, c: Comp, k: usize, dt: f64, plane: &mut [f64]) {
    advect_plane_in::<true, AVX2_LANES>(s, c, k, dt, plane)
}

/// Advect plane `k` of component `c` into `plane`.
///
/// Each row is done in three passes over its faces (velocity at the face, velocity at the
/// midpoint and the departure point, cubic read there) instead of one face after the other:
/// the work of one face is a long chain of dependent loads and arithmetic, and separate
/// passes let the processor overlap the chains of neighbouring faces. Every face gets the
/// same operations in the same order as before.
#[inline(always)]
pub fn advect_plane(s: &Sampler, c: Comp, k: usize, dt: f64, plane: &mut [f64]) {
    advect_plane_in::<false, NO_LANES>(s, c, k, dt, plane)
}

/// [`advect_plane`]; `WIDE` (AVX2 code) and `LANES` (a lane backend) only inside the entry
/// points compiled with those features.
#[inline(always)]
fn advect_plane_in<const WIDE: bool, const LANES: u8>(
    s: &Sampler,
    c: Comp,
    k: usize,
    dt: f64,
    plane: &mut [f64],
) {
    let g = s.grid;
    let h = g.spacing();
    let [ni, nj, _] = g.dims(c);
    let o = c.offset();
    let roles = g.roles(c);
    let src = s.vel.comp(c);
    #[cfg(target_arch = "x86_64")]
    let lanes_ok =
        LANES != NO_LANES && s.interpolant == Interpolant::ClampedCubic && lanes::supports(s);
    let mut faces: Vec<usize> = Vec::with_capacity(ni);
    let mut pos: Vec<[f64; 3]> = Vec::with_capacity(ni);
    let mut vel: Vec<[f64; 3]> = Vec::with_capacity(ni);
    for j in 0..nj {
        let row = &mut plane[j * ni..(j + 1) * ni];
        let first = (k * nj + j) * ni;
        faces.clear();
        pos.clear();
        vel.clear();
        for i in 0..ni {
            if matches!(roles[first + i], Role::Open | Role::Outflow) {
                faces.push(i);
            } else {
                row[i] = src[first + i];
            }
        }
        #[cfg(target_arch = "x86_64")]
        if lanes_ok {
            // SAFETY: LANES is only set inside the entry point compiled with that backend's
            // features, which the CPU has; the sampler uses the clamped cubic and the grid is
            // supported (`lanes_ok`); the faces are indices into this row.
            unsafe {
                if LANES == AVX512_LANES {
                    lanes::advect_faces::<lanes::Avx512>(s, c, j, k, dt, &faces, row);
                } else {
                    lanes::advect_faces::<lanes::Avx2>(s, c, j, k, dt, &faces, row);
                }
            }
            continue;
        }
        for &i in &faces {
            let p = face_point(h, o, [i, j, k]);
            pos.push(p);
            vel.push(s.velocity(p));
        }
        for (p, v) in pos.iter_mut().zip(vel.iter()) {
            *p = departure(s, *p, *v, dt);
        }
        for (&i, back) in faces.iter().zip(&pos) {
            row[i] = s.cubic_in::<WIDE>(c, *back);
        }
    }
}

/// Position of face (i, j, k) of a component with staggering offset `o`, m.
#[inline(always)]
fn face_point(h: [f64; 3], o: [f64; 3], [i, j, k]: [usize; 3]) -> [f64; 3] {
    [
        (i as f64 + o[0]) * h[0],
        (j as f64 + o[1]) * h[1],
        (k as f64 + o[2]) * h[2],
    ]
}

/// The RK2 departure point of the air at `p` with velocity `v1` there: back half a step to the
/// midpoint, then a whole step back with the midpoint's velocity.
#[inline(always)]
fn departure(s: &Sampler, p: [f64; 3], v1: [f64; 3], dt: f64) -> [f64; 3] {
    let mid = [
        p[0] - 0.5 * dt * v1[0],
        p[1] - 0.5 * dt * v1[1],
        p[2] - 0.5 * dt * v1[2],
    ];
    let v2 = s.velocity(mid);
    [p[0] - dt * v2[0], p[1] - dt * v2[1], p[2] - dt * v2[2]]
}

/// One face as the passes of [`advect_plane`] compute it (the same operations in the same
/// order): the lane kernel's fallback for faces whose back-trace leaves through an inflow side.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn advect_face(s: &Sampler, c: Comp, face: [usize; 3], dt: f64) -> f64 {
    let p = face_point(s.grid.spacing(), c.offset(), face);
    s.cubic(c, departure(s, p, s.velocity(p), dt))
}
