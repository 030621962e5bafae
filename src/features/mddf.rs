//! Multi-directional distance features: free distance from each cell along a fan of rays to
//! the first building or the domain edge, computed by one O(N) sweep per direction.
//!
//! Sweep: in a 2D plane, a direction is stepped one cell at a time along its major axis
//! (the axis along which it moves fastest in cell units) and by t (|t| ≤ 1) cells along the
//! minor axis. The digital lines b = c + round(t·a), c ∈ ℤ, partition the plane's cells: each
//! cell lies on exactly one line. Walking a line from its far end backwards, a cell's distance
//! is one step plus the next cell's distance, half a step if the next cell is solid (the face
//! lies midway), or the exact distance to the domain boundary if the line leaves the domain
//! there. So each cell's value is the ray distance from the point (a, c + t·a), which lies on
//! the cell's own column within half a cell of its centre, sampling obstacles at every column
//! the ray crosses. Tests compare it with brute-force marching from the exact centre.

/// How the ray ends when it leaves the domain through a side: at the boundary (`Stop`, e.g.
/// the ground or the lateral domain edge) or never (`Open`, e.g. the sky above the top).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Stop,
    Open,
}

/// A 2D slice of the voxel grid: `solid[b * na + a]`, spacings in metres, and what each side
/// (a low, a high, b low, b high) does to a ray.
pub struct Plane<'a> {
    pub solid: &'a [u8],
    pub na: usize,
    pub nb: usize,
    pub sa: f64,
    pub sb: f64,
    pub sides: [Side; 4],
    /// Parallel sub-lines per cell across each direction (see [`sweep_with`]); 1 = one line.
    pub sublines: usize,
    /// Offset (cells, along a and b) of the point the digital lines are anchored at from the
    /// plane's centre; [0, 0] normally. A window cut from a larger plane passes the larger
    /// plane's centre here, so its lines are the larger plane's lines and, away from the
    /// window's edges, its distances are the same numbers (see `features::compute_window`).
    pub anchor: [f64; 2],
    /// Where rays from the cells a caller needs can go before the distance cap: when given,
    /// each line is walked only from its first to its last cell inside this region, and a
    /// walk that ends early treats the rest of the line as free (+∞). Values at cells whose
    /// capped rays stay inside the region are then unchanged; others are left unwritten (see
    /// [`Reach`]).
    pub reach: Option<&'a Reach>,
}

/// A superset of the cells reachable by capped rays from the needed cells, as intervals:
/// `a_cols[a]` is the range of b inside at column a, `b_rows[b]` the range of a at row b.
/// Built by the caller as the needed cells dilated by at least the distance cap plus a cell
/// along each axis, so a ray leaves it only after travelling farther than the cap.
#[derive(Debug, Clone, Default)]
pub struct Reach {
    pub a_cols: Vec<(i64, i64)>,
    pub b_rows: Vec<(i64, i64)>,
}

/// Scratch reused across directions of one plane, so sweeps do not allocate.
#[derive(Default)]
pub struct SweepScratch {
    lines: LineScratch,
    line: Vec<(u32, bool)>,
    line_lanes: Vec<(u32, LaneMask)>,
    /// Distance planes for callers that accumulate over many directions.
    pub dist: Vec<f32>,
    pub dist_back: Vec<f32>,
    /// The same for lane sweeps ([`sweep_pair_lanes`]).
    pub dist_lanes: Vec<[f32; RAY_LANES]>,
    pub dist_back_lanes: Vec<[f32; RAY_LANES]>,
}

/// Write into `out[b * na + a]` the free distance (metres, +∞ if the ray never stops) along
/// the unit direction (ca, cb) given in metres. Solid cells get 0.
pub fn sweep(plane: &Plane, dir: [f64; 2], out: &mut [f32], scratch: &mut SweepScratch) {
    let n = plane.na * plane.nb;
    assert_eq!(out.len(), n);
    let mut fwd = std::mem::take(&mut scratch.dist);
    let mut bwd = std::mem::take(&mut scratch.dist_back);
    fwd.resize(n + 1, 0.0);
    bwd.resize(n + 1, 0.0);
    sweep_pair(plane, dir, &mut fwd, &mut bwd, scratch);
    out.copy_from_slice(&fwd[..n]);
    scratch.dist = fwd;
    scratch.dist_back = bwd;
}

/// Distances along `dir` into `fwd[cell]` and along `−dir` into `bwd[cell]`, for every cell
/// `b * na + a`. Both slices hold na·nb + 1 values: the last is a scratch slot that receives
/// the writes of sub-lines a cell does not take its value from (so the walk needs no branch).
/// The two opposite directions share their lines, so each line is walked once for both.
pub fn sweep_pair(
    plane: &Plane,
    dir: [f64; 2],
    fwd: &mut [f32],
    bwd: &mut [f32],
    scratch: &mut SweepScratch,
) {
    let n = plane.na * plane.nb;
    assert!(
        fwd.len() == n + 1 && bwd.len() == n + 1,
        "sweep buffers hold na·nb + 1"
    );
    let (solid, mut line) = (plane.solid, std::mem::take(&mut scratch.line));
    for_each_line(plane, dir, &mut scratch.lines, |l| {
        // Gather the line once: the cell each position writes to (the scratch slot unless
        // this family owns the column) and whether it is solid.
        line.clear();
        line.extend(
            l.cells()
                .map(|(idx, target)| (target as u32, solid[idx] != 0)),
        );
        if l.dir_up {
            walk_up(&line, l.exit_up, l.half, l.step, fwd);
            walk_down(&line, l.exit_down, l.half, l.step, bwd);
        } else {
            walk_down(&line, l.exit_down, l.half, l.step, fwd);
            walk_up(&line, l.exit_up, l.half, l.step, bwd);
        }
    });
    scratch.line = line;
}

/// [`sweep_pair`] for [`RAY_LANES`] planes of the shape of `plane` at once: `mask[cell]` holds
/// one bit per plane (bit l: solid in plane l; `plane.solid` is not read), and `fwd[cell][l]`,
/// `bwd[cell][l]` receive plane l's distances, the same numbers as a sweep of that plane alone
/// (the scalar [`sweep_pair`] is the reference the tests hold it to). The planes share every
/// line, so the line geometry and the gather are paid once for all of them and the walk runs
/// in vector lanes (the vertical planes of neighbouring rows and the distinct layers of a grid,
/// `features::fan_into_lanes`).
pub fn sweep_pair_lanes(
    plane: &Plane,
    mask: &[LaneMask],
    dir: [f64; 2],
    fwd: &mut [[f32; RAY_LANES]],
    bwd: &mut [[f32; RAY_LANES]],
    scratch: &mut SweepScratch,
) {
    let n = plane.na * plane.nb;
    assert!(
        fwd.len() == n + 1 && bwd.len() == n + 1,
        "sweep buffers hold na·nb + 1"
    );
    assert_eq!(mask.len(), n, "one lane mask per cell");
    let mut line = std::mem::take(&mut scratch.line_lanes);
    for_each_line(plane, dir, &mut scratch.lines, |l| {
        line.clear();
        line.extend(l.cells().map(|(idx, target)| (target as u32, mask[idx])));
        if l.dir_up {
            walk_up_lanes(&line, l.exit_up, l.half, l.step, fwd);
            walk_down_lanes(&line, l.exit_down, l.half, l.step, bwd);
        } else {
            walk_down_lanes(&line, l.exit_down, l.half, l.step, fwd);
            walk_up_lanes(&line, l.exit_up, l.half, l.step, bwd);
        }
    });
    scratch.line_lanes = line;
}

/// Planes swept together by [`sweep_pair_lanes`] (8 f32 lanes, an AVX register; 16 measured
/// no faster on the vertical MDDF of city A).
pub const RAY_LANES: usize = 8;

/// One bit per plane of a lane sweep.
pub type LaneMask = u8;

/// Scratch of the line geometry, reused across directions.
#[derive(Default)]
pub struct LineScratch {
    offsets: Vec<i64>,
    family: Vec<u8>,
}

/// One digital line of a sweep, clipped to the reach region, with what its walks need.
pub struct Line<'a> {
    m: std::ops::Range<usize>,
    c: i64,
    q: u8,
    offs: &'a [i64],
    best: &'a [u8],
    stride_m: usize,
    stride_n: usize,
    dummy: usize,
    /// Distance added at the line's +m end (to the boundary, or +∞), and at its −m end.
    pub exit_up: f32,
    pub exit_down: f32,
    /// Whether `dir` travels toward +m (then `fwd` is the walk toward +m).
    pub dir_up: bool,
    /// Half a step and a step along the line, metres.
    pub half: f32,
    pub step: f32,
}

impl Line<'_> {
    /// (cell, target) of every position toward +m: the cell's index, and where the walk
    /// writes its value (the cell, or the scratch slot if another family owns the column).
    pub fn cells(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.m.clone().map(move |m| {
            let idx = m * self.stride_m + (self.c + self.offs[m]) as usize * self.stride_n;
            let target = if self.best[m] == self.q {
                idx
            } else {
                self.dummy
            };
            (idx, target)
        })
    }
}

/// Every line of the sweep along ±`dir`, in a fixed order (families, then lines).
fn for_each_line(
    plane: &Plane,
    dir: [f64; 2],
    scratch: &mut LineScratch,
    mut visit: impl FnMut(&Line),
) {
    let (na, nb) = (plane.na, plane.nb);
    let dummy = na * nb;
    // Direction in cell units per metre.
    let ua = dir[0] / plane.sa;
    let ub = dir[1] / plane.sb;
    let a_major = ua.abs() >= ub.abs();
    // Relabel axes so the major axis is "m" and the minor axis is "n".
    let (nm, nn, um, un) = if a_major {
        (na, nb, ua, ub)
    } else {
        (nb, na, ub, ua)
    };
    let (stride_m, stride_n) = if a_major { (1, na) } else { (na, 1) };
    let s = plane.sides;
    let (m_lo, m_hi, n_lo, n_hi) = if a_major {
        (s[0], s[1], s[2], s[3])
    } else {
        (s[2], s[3], s[0], s[1])
    };
    // `dir` travels toward +m when um ≥ 0; −dir travels the other way along the same lines.
    let dir_up = um >= 0.0;
    // Minor cells per +1 of the major index along the line.
    let tm = un / um;
    let step = 1.0 / um.abs(); // metres per major step
    let half = (0.5 * step) as f32;
    let step32 = step as f32;
    let side_dist = |steps: f64, side: Side| match side {
        Side::Stop => (steps.max(0.0) * step) as f32,
        Side::Open => f32::INFINITY,
    };

    // Line c holds the cells (m, c + offs[m]); offs is monotone in m. Lines are anchored at
    // the plane's centre and rounded half away from zero (an odd function), so turning or
    // mirroring the grid maps the family of lines onto itself: features then permute exactly.
    // With Q sub-lines, family q is shifted by q/Q cells across the direction; every family
    // partitions the cells, and each column m takes its values from the family whose line
    // passes nearest the cell centres there (within 1/(2Q) of a cell). The distance error of a
    // shifted ray grows like shift / slope on walls met at a glancing angle, so Q = 3 keeps it
    // within about a cell for the 32 default directions. Q must be odd: an even Q puts a
    // family exactly half a cell off, where rounding ties would break the turn symmetry.
    let m_centre = 0.5 * (nm as f64 - 1.0)
        + if a_major {
            plane.anchor[0]
        } else {
            plane.anchor[1]
        };
    let q_count = plane.sublines.max(1);
    let best = &mut scratch.family;
    best.clear();
    best.extend((0..nm).map(|m| {
        let x = tm * (m as f64 - m_centre);
        (0..q_count)
            .map(|q| {
                let y = x + q as f64 / q_count as f64;
                (q, (y - y.round()).abs())
            })
            .fold(
                (0, f64::INFINITY),
                |acc, (q, e)| if e < acc.1 { (q, e) } else { acc },
            )
            .0 as u8
    }));
    let increasing = tm >= 0.0;
    // Per major index, the minor range inside the reach region.
    let bounds: Option<&[(i64, i64)]> = plane.reach.map(|r| {
        let b = if a_major { &r.a_cols } else { &r.b_rows };
        assert_eq!(b.len(), nm, "reach intervals per major index");
        &b[..]
    });
    for q in 0..q_count {
        let shift = q as f64 / q_count as f64;
        let offs = &mut scratch.offsets;
        offs.clear();
        offs.extend((0..nm).map(|m| (tm * (m as f64 - m_centre) + shift).round() as i64));
        let offs = &scratch.offsets;
        let best = &scratch.family;
        let (omin, omax) = if increasing {
            (offs[0], offs[nm - 1])
        } else {
            (offs[nm - 1], offs[0])
        };
        for c in (-omax)..=(nn as i64 - 1 - omin) {
            // The contiguous range of m where the line is inside the plane: 0 ≤ c + offs[m] < nn.
            let (lo, hi) = if increasing {
                (
                    offs.partition_point(|&o| c + o < 0),
                    offs.partition_point(|&o| c + o < nn as i64),
                )
            } else {
                (
                    offs.partition_point(|&o| c + o >= nn as i64),
                    offs.partition_point(|&o| c + o >= 0),
                )
            };
            if lo >= hi {
                continue;
            }
            // Clip the line to its first and last cells inside the reach region.
            let (mut clo, mut chi) = (lo, hi);
            if let Some(bd) = bounds {
                let inside = |m: usize| {
                    let n = c + offs[m];
                    n >= bd[m].0 && n < bd[m].1
                };
                while clo < chi && !inside(clo) {
                    clo += 1;
                }
                while chi > clo && !inside(chi - 1) {
                    chi -= 1;
                }
                if clo >= chi {
                    continue;
                }
            }
            // Exact distances from the end cells' line points to the boundary the line leaves
            // through, walking toward +m from m = hi − 1 and toward −m from m = lo.
            let pn = |m: usize| c as f64 + tm * (m as f64 - m_centre) + shift;
            let exit_up = if chi < hi {
                f32::INFINITY
            } else {
                let (pm, pn) = ((hi - 1) as f64, pn(hi - 1));
                let to_n = if tm > 0.0 {
                    ((nn as f64 - 0.5 - pn) / tm, n_hi)
                } else if tm < 0.0 {
                    ((pn + 0.5) / -tm, n_lo)
                } else {
                    (f64::INFINITY, n_hi)
                };
                let to_m = (nm as f64 - 0.5 - pm, m_hi);
                let (st, sd) = if to_m.0 <= to_n.0 { to_m } else { to_n };
                side_dist(st, sd)
            };
            let exit_down = if clo > lo {
                f32::INFINITY
            } else {
                let (pm, pn) = (lo as f64, pn(lo));
                let to_n = if tm > 0.0 {
                    ((pn + 0.5) / tm, n_lo)
                } else if tm < 0.0 {
                    ((nn as f64 - 0.5 - pn) / -tm, n_hi)
                } else {
                    (f64::INFINITY, n_lo)
                };
                let to_m = (pm + 0.5, m_lo);
                let (st, sd) = if to_m.0 <= to_n.0 { to_m } else { to_n };
                side_dist(st, sd)
            };
            visit(&Line {
                m: clo..chi,
                c,
                q: q as u8,
                offs,
                best,
                stride_m,
                stride_n,
                dummy,
                exit_up,
                exit_down,
                dir_up,
                half,
                step: step32,
            });
        }
    }
}

// Distance = |m_ref − m| steps + off, where the reference is the next solid cell in the
// direction of travel (off = −½ step: the face lies midway) or the line's end (off = its exit
// distance). No value depends on the previous one's arithmetic, so the loop does not
// serialize on additions.

/// Walk a gathered line toward +m (from its last cell back to its first).
#[inline(always)]
fn walk_up(line: &[(u32, bool)], exit: f32, half: f32, step: f32, out: &mut [f32]) {
    let (mut m_ref, mut off) = ((line.len() - 1) as f32, exit);
    for (r, &(target, is_solid)) in line.iter().enumerate().rev() {
        let rf = r as f32;
        if is_solid {
            m_ref = rf;
            off = -half;
        }
        out[target as usize] = if is_solid {
            0.0
        } else {
            (m_ref - rf) * step + off
        };
    }
}

/// Walk a gathered line toward −m (from its first cell on to its last).
#[inline(always)]
fn walk_down(line: &[(u32, bool)], exit: f32, half: f32, step: f32, out: &mut [f32]) {
    let (mut m_ref, mut off) = (0f32, exit);
    for (r, &(target, is_solid)) in line.iter().enumerate() {
        let rf = r as f32;
        if is_solid {
            m_ref = rf;
            off = -half;
        }
        out[target as usize] = if is_solid {
            0.0
        } else {
            (rf - m_ref) * step + off
        };
    }
}

/// [`walk_up`] in [`RAY_LANES`] planes at once: bit l of a position's mask says whether it is
/// solid in plane l; each lane does the scalar walk's operations in the same order.
#[inline(always)]
fn walk_up_lanes(
    line: &[(u32, LaneMask)],
    exit: f32,
    half: f32,
    step: f32,
    out: &mut [[f32; RAY_LANES]],
) {
    let mut m_ref = [(line.len() - 1) as f32; RAY_LANES];
    let mut off = [exit; RAY_LANES];
    for (r, &(target, mask)) in line.iter().enumerate().rev() {
        out[target as usize] = lanes_step::<true>(r as f32, mask, half, step, &mut m_ref, &mut off);
    }
}

/// [`walk_down`] in [`RAY_LANES`] planes at once (see [`walk_up_lanes`]).
#[inline(always)]
fn walk_down_lanes(
    line: &[(u32, LaneMask)],
    exit: f32,
    half: f32,
    step: f32,
    out: &mut [[f32; RAY_LANES]],
) {
    let mut m_ref = [0f32; RAY_LANES];
    let mut off = [exit; RAY_LANES];
    for (r, &(target, mask)) in line.iter().enumerate() {
        out[target as usize] =
            lanes_step::<false>(r as f32, mask, half, step, &mut m_ref, &mut off);
    }
}

/// One position of a lane walk: solid lanes become the reference and give 0, the others
/// (m_ref − r) steps + off walking toward +m (`UP`), (r − m_ref) steps + off toward −m.
#[inline(always)]
fn lanes_step<const UP: bool>(
    rf: f32,
    mask: LaneMask,
    half: f32,
    step: f32,
    m_ref: &mut [f32; RAY_LANES],
    off: &mut [f32; RAY_LANES],
) -> [f32; RAY_LANES] {
    let mut value = [0f32; RAY_LANES];
    for l in 0..RAY_LANES {
        let solid = mask & (1 << l) != 0;
        m_ref[l] = if solid { rf } else { m_ref[l] };
        off[l] = if solid { -half } else { off[l] };
        let d = (if UP { m_ref[l] - rf } else { rf - m_ref[l] }) * step + off[l];
        value[l] = if solid { 0.0 } else { d };
    }
    value
}

/// Angles (radians) of `count` rays spaced uniformly around the circle, starting at 0.
pub fn fan(count: usize) -> Vec<f64> {
    (0..count)
        .map(|k| 2.0 * std::f64::consts::PI * k as f64 / count as f64)
        .collect()
}

/// Unit vectors of the fan. When `count` is a multiple of 4 the other quadrants are exact
/// quarter turns of the first, (x, y) → (−y, x), so a city turned by 90° sees bit-for-bit the
/// same rays.
pub fn fan_dirs(count: usize) -> Vec<[f64; 2]> {
    let angles = fan(count);
    if !count.is_multiple_of(4) {
        return angles.iter().map(|a| [a.cos(), a.sin()]).collect();
    }
    let q = count / 4;
    let mut dirs: Vec<[f64; 2]> = angles[..q].iter().map(|a| [a.cos(), a.sin()]).collect();
    dirs[0] = [1.0, 0.0];
    for k in q..count {
        let [x, y] = dirs[k - q];
        dirs.push([-y, x]);
    }
    dirs
}

/// Weights of the angular DFT that compresses a fan of distances into modes 0..=modes:
/// channel 0 is the mean, then (cos, sin) pairs of each mode, scaled by 2/K so a pure
/// cos(mφ) signal of amplitude A gives A. Returns `[channel][ray]`.
pub fn dft_weights(count: usize, modes: usize) -> Vec<Vec<f32>> {
    let angles = fan(count);
    let k = count as f64;
    let mut w = vec![angles.iter().map(|_| (1.0 / k) as f32).collect::<Vec<_>>()];
    for m in 1..=modes {
        w.push(
            angles
                .iter()
                .map(|&a| (2.0 / k * (m as f64 * a).cos()) as f32)
                .collect(),
        );
        w.push(
            angles
                .iter()
                .map(|&a| (2.0 / k * (m as f64 * a).sin()) as f32)
                .collect(),
        );
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_plane(seed: u64, na: usize, nb: usize, fill: f64) -> Vec<u8> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // Rectangles, so there are real walls rather than salt noise.
        let mut s = vec![0u8; na * nb];
        let count = ((na * nb) as f64 * fill / 12.0) as usize;
        for _ in 0..count {
            let a0 = rng.gen_range(0..na);
            let b0 = rng.gen_range(0..nb);
            let wa = rng.gen_range(1..5);
            let wb = rng.gen_range(1..5);
            for b in b0..(b0 + wb).min(nb) {
                for a in a0..(a0 + wa).min(na) {
                    s[b * na + a] = 1;
                }
            }
        }
        s
    }

    /// March the continuous ray from (a0, b0) (index units) in fine steps; stop at the first
    /// solid cell entered or at the boundary (per the sides).
    fn march(p: &Plane, a0: f64, b0: f64, dir: [f64; 2], h: f64) -> f64 {
        let (da, db) = (dir[0] / p.sa, dir[1] / p.sb);
        let mut s = 0.0;
        loop {
            s += h;
            let a = a0 + da * s;
            let b = b0 + db * s;
            let side = if a < -0.5 {
                Some(p.sides[0])
            } else if a >= p.na as f64 - 0.5 {
                Some(p.sides[1])
            } else if b < -0.5 {
                Some(p.sides[2])
            } else if b >= p.nb as f64 - 0.5 {
                Some(p.sides[3])
            } else {
                None
            };
            if let Some(side) = side {
                return match side {
                    Side::Stop => s,
                    Side::Open => f64::INFINITY,
                };
            }
            let (ia, ib) = ((a + 0.5).floor() as usize, (b + 0.5).floor() as usize);
            if p.solid[ib * p.na + ia] != 0 {
                return s;
            }
        }
    }

    /// March the ray from (a0, b0) sampling the cell at each whole major-axis step, as the
    /// sweep does; the distance to a solid cell is counted to the midpoint before it.
    fn march_columns(p: &Plane, a0: f64, b0: f64, dir: [f64; 2]) -> f64 {
        let (ua, ub) = (dir[0] / p.sa, dir[1] / p.sb);
        let a_major = ua.abs() >= ub.abs();
        let um = if a_major { ua.abs() } else { ub.abs() };
        let step = 1.0 / um;
        let (da, db) = (ua * step, ub * step);
        let mut k = 0.0;
        loop {
            k += 1.0;
            let (a, b) = (a0 + da * k, b0 + db * k);
            let ia = (a + 0.5).floor();
            let ib = (b + 0.5).floor();
            if ia < 0.0 || ib < 0.0 || ia >= p.na as f64 || ib >= p.nb as f64 {
                // Leave the domain: exact distance from the previous sample to the boundary.
                let (pa, pb) = (a - da, b - db);
                let ta = if da > 0.0 {
                    (p.na as f64 - 0.5 - pa) / da
                } else if da < 0.0 {
                    (pa + 0.5) / -da
                } else {
                    f64::INFINITY
                };
                let tb = if db > 0.0 {
                    (p.nb as f64 - 0.5 - pb) / db
                } else if db < 0.0 {
                    (pb + 0.5) / -db
                } else {
                    f64::INFINITY
                };
                let side = if ta <= tb {
                    if da > 0.0 { p.sides[1] } else { p.sides[0] }
                } else if db > 0.0 {
                    p.sides[3]
                } else {
                    p.sides[2]
                };
                return match side {
                    Side::Stop => (k - 1.0 + ta.min(tb)) * step,
                    Side::Open => f64::INFINITY,
                };
            }
            if p.solid[ib as usize * p.na + ia as usize] != 0 {
                return (k - 0.5) * step;
            }
        }
    }

    #[test]
    fn sweep_equals_column_marching_from_the_line_point() {
        let (na, nb) = (37, 29);
        for seed in 0..3 {
            let solid = random_plane(seed + 10, na, nb, 0.3);
            let p = Plane {
                solid: &solid,
                na,
                nb,
                sa: 4.0,
                sb: 1.5,
                sides: [Side::Stop, Side::Stop, Side::Stop, Side::Open],
                sublines: 1,
                anchor: [0.0; 2],
                reach: None,
            };
            let mut out = vec![0f32; na * nb];
            let mut sc = SweepScratch::default();
            for ang in fan(20) {
                let dir = [ang.cos(), ang.sin()];
                sweep(&p, dir, &mut out, &mut sc);
                let (ua, ub) = (dir[0] / p.sa, dir[1] / p.sb);
                for b in 0..nb {
                    for a in 0..na {
                        if solid[b * na + a] != 0 {
                            continue;
                        }
                        // The sweep's ray starts on the cell's line: offset e along the minor axis.
                        let (a0, b0) = if ua.abs() >= ub.abs() {
                            let x =
                                ub / ua.abs() * ua.signum() * (a as f64 - 0.5 * (na as f64 - 1.0));
                            (a as f64, b as f64 + x - x.round())
                        } else {
                            let x =
                                ua / ub.abs() * ub.signum() * (b as f64 - 0.5 * (nb as f64 - 1.0));
                            (a as f64 + x - x.round(), b as f64)
                        };
                        let want = march_columns(&p, a0, b0, dir);
                        let got = out[b * na + a] as f64;
                        if want.is_infinite() {
                            assert!(got.is_infinite(), "({a},{b}) {got}");
                        } else {
                            assert!(
                                (got - want).abs() < 1e-3 * want.max(1.0),
                                "ang {ang} ({a},{b}) {got} vs {want}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn quarter_turn_permutes_sweeps_exactly() {
        for (na, nb) in [(30, 22), (31, 23), (30, 23)] {
            let solid = random_plane(11, na, nb, 0.3);
            // Turn 90° counter-clockwise: (b, a) → (b', a') = (a, nb − 1 − b).
            let mut turned = vec![0u8; na * nb];
            for b in 0..nb {
                for a in 0..na {
                    turned[a * nb + (nb - 1 - b)] = solid[b * na + a];
                }
            }
            let p = Plane {
                solid: &solid,
                na,
                nb,
                sa: 4.0,
                sb: 4.0,
                sides: [Side::Stop; 4],
                sublines: 3,
                anchor: [0.0; 2],
                reach: None,
            };
            let p2 = Plane {
                solid: &turned,
                na: nb,
                nb: na,
                sa: 4.0,
                sb: 4.0,
                sides: [Side::Stop; 4],
                sublines: 3,
                anchor: [0.0; 2],
                reach: None,
            };
            let dirs = fan_dirs(32);
            let mut sc = SweepScratch::default();
            let (mut o1, mut o2) = (vec![0f32; na * nb], vec![0f32; na * nb]);
            for r in 0..32 {
                sweep(&p, dirs[r], &mut o1, &mut sc);
                sweep(&p2, dirs[(r + 8) % 32], &mut o2, &mut sc);
                for b in 0..nb {
                    for a in 0..na {
                        let x = o1[b * na + a];
                        let y = o2[a * nb + (nb - 1 - b)];
                        assert!(
                            (x - y).abs() <= 1e-4 * x.abs().max(1.0),
                            "{na}x{nb} ray {r} cell ({a},{b}): {x} vs {y}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn paired_sweep_equals_two_single_sweeps() {
        let (na, nb) = (41, 23);
        let solid = random_plane(7, na, nb, 0.3);
        for sides in [
            [Side::Stop; 4],
            [Side::Stop, Side::Open, Side::Stop, Side::Open],
        ] {
            let p = Plane {
                solid: &solid,
                na,
                nb,
                sa: 4.0,
                sb: 1.5,
                sides,
                sublines: 3,
                anchor: [0.0; 2],
                reach: None,
            };
            let mut sc = SweepScratch::default();
            let (mut f, mut b, mut f1, mut b1) = (
                vec![0f32; na * nb + 1],
                vec![0f32; na * nb + 1],
                vec![0f32; na * nb],
                vec![0f32; na * nb],
            );
            for dir in fan_dirs(20) {
                sweep_pair(&p, dir, &mut f, &mut b, &mut sc);
                sweep(&p, dir, &mut f1, &mut sc);
                sweep(&p, [-dir[0], -dir[1]], &mut b1, &mut sc);
                assert_eq!(f[..na * nb], f1[..], "forward {dir:?}");
                for (x, y) in b.iter().zip(&b1) {
                    assert!(
                        x == y || (x - y).abs() <= 1e-4 * y.abs(),
                        "backward {dir:?}: {x} vs {y}"
                    );
                }
            }
        }
    }

    /// Planes swept in lanes give each plane's own sweep, bit for bit (sub-lines, open
    /// and stopping sides, a reach region, all directions of a fan).
    #[test]
    fn lane_sweep_equals_one_sweep_per_plane() {
        let (na, nb) = (41, 23);
        let planes: Vec<Vec<u8>> = (0..RAY_LANES as u64)
            .map(|l| random_plane(100 + l, na, nb, 0.25))
            .collect();
        let mask: Vec<LaneMask> = (0..na * nb)
            .map(|c| (0..RAY_LANES).fold(0, |m, l| m | (LaneMask::from(planes[l][c]) << l)))
            .collect();
        let reach = Reach {
            a_cols: (0..na as i64).map(|a| (a % 5, nb as i64 - a % 3)).collect(),
            b_rows: (0..nb as i64).map(|b| (b % 4, na as i64 - 2)).collect(),
        };
        for with_reach in [false, true] {
            let plane = |solid| Plane {
                solid,
                na,
                nb,
                sa: 4.0,
                sb: 1.5,
                sides: [Side::Stop, Side::Stop, Side::Stop, Side::Open],
                sublines: 3,
                anchor: [1.5, 0.0],
                reach: with_reach.then_some(&reach),
            };
            let n = na * nb;
            let mut sc = SweepScratch::default();
            let (mut f8, mut b8) = (
                vec![[0f32; RAY_LANES]; n + 1],
                vec![[0f32; RAY_LANES]; n + 1],
            );
            let (mut f1, mut b1) = (vec![0f32; n + 1], vec![0f32; n + 1]);
            for dir in fan_dirs(20) {
                // Cells outside the reach stay unwritten in both (-1 here).
                f8.fill([-1.0; RAY_LANES]);
                b8.fill([-1.0; RAY_LANES]);
                sweep_pair_lanes(&plane(&planes[0]), &mask, dir, &mut f8, &mut b8, &mut sc);
                for (l, solid) in planes.iter().enumerate() {
                    f1.fill(-1.0);
                    b1.fill(-1.0);
                    sweep_pair(&plane(solid), dir, &mut f1, &mut b1, &mut sc);
                    for c in 0..n {
                        assert_eq!(f8[c][l].to_bits(), f1[c].to_bits(), "fwd {dir:?} {l} {c}");
                        assert_eq!(b8[c][l].to_bits(), b1[c].to_bits(), "bwd {dir:?} {l} {c}");
                    }
                }
            }
        }
    }

    #[test]
    fn axis_directions_are_exact() {
        let (na, nb) = (23, 17);
        let solid = random_plane(3, na, nb, 0.3);
        let p = Plane {
            solid: &solid,
            na,
            nb,
            sa: 4.0,
            sb: 1.5,
            sides: [Side::Stop, Side::Stop, Side::Stop, Side::Open],
            sublines: 1,
            anchor: [0.0; 2],
            reach: None,
        };
        let mut out = vec![0f32; na * nb];
        let mut sc = SweepScratch::default();
        for dir in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
            sweep(&p, dir, &mut out, &mut sc);
            for b in 0..nb {
                for a in 0..na {
                    if solid[b * na + a] != 0 {
                        continue;
                    }
                    let want = march(&p, a as f64, b as f64, dir, 1e-4);
                    let got = out[b * na + a] as f64;
                    if want.is_infinite() {
                        assert!(got.is_infinite());
                    } else {
                        assert!(
                            (got - want).abs() < 1e-2,
                            "dir {dir:?} ({a},{b}) {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    /// City-like plane: blocks of 6–14 cells separated by 3–5-cell streets, each block
    /// partly built up with rectangular buildings.
    fn blocky_plane(seed: u64, na: usize, nb: usize) -> Vec<u8> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut s = vec![0u8; na * nb];
        let mut b0 = 0;
        while b0 < nb {
            let bl = rng.gen_range(6..15);
            let mut a0 = 0;
            while a0 < na {
                let al = rng.gen_range(6..15);
                for _ in 0..3 {
                    let (wa, wb) = (rng.gen_range(3..=al), rng.gen_range(3..=bl));
                    let (oa, ob) = (rng.gen_range(0..=al - wa), rng.gen_range(0..=bl - wb));
                    for b in (b0 + ob)..(b0 + ob + wb).min(nb) {
                        for a in (a0 + oa)..(a0 + oa + wa).min(na) {
                            s[b * na + a] = 1;
                        }
                    }
                }
                a0 += al + rng.gen_range(3..6);
            }
            b0 += bl + rng.gen_range(3..6);
        }
        s
    }

    /// Fraction of air cells whose swept distance is within one cell length of continuous
    /// marching from the exact cell centre, over the 32 horizontal rays.
    fn agreement(solid: &[u8], na: usize, nb: usize) -> f64 {
        let p = Plane {
            solid,
            na,
            nb,
            sa: 4.0,
            sb: 4.0,
            sides: [Side::Stop; 4],
            sublines: 3,
            anchor: [0.0; 2],
            reach: None,
        };
        let (mut total, mut within) = (0usize, 0usize);
        let mut out = vec![0f32; na * nb];
        let mut sc = SweepScratch::default();
        for dir in fan_dirs(32) {
            sweep(&p, dir, &mut out, &mut sc);
            for b in 0..nb {
                for a in 0..na {
                    if solid[b * na + a] != 0 {
                        continue;
                    }
                    let want = march(&p, a as f64, b as f64, dir, 0.01);
                    total += 1;
                    if (out[b * na + a] as f64 - want).abs() <= 4.0 {
                        within += 1;
                    }
                }
            }
        }
        within as f64 / total as f64
    }

    #[test]
    fn city_like_planes_agree_with_brute_force() {
        let f: Vec<f64> = (0..3)
            .map(|s| agreement(&blocky_plane(s, 60, 50), 60, 50))
            .collect();
        eprintln!("MDDF within one cell of brute force on city-like planes: {f:?}");
        assert!(f.iter().all(|&x| x > 0.95), "{f:?}");
    }

    #[test]
    fn oblique_directions_within_one_cell_of_brute_force() {
        let (na, nb) = (40, 30);
        let mut total = 0usize;
        let mut within = 0usize;
        let mut within_c = 0usize;
        for seed in 0..4 {
            let solid = random_plane(seed, na, nb, 0.25);
            let p = Plane {
                solid: &solid,
                na,
                nb,
                sa: 4.0,
                sb: 4.0,
                sides: [Side::Stop; 4],
                sublines: 3,
                anchor: [0.0; 2],
                reach: None,
            };
            let mut out = vec![0f32; na * nb];
            let mut sc = SweepScratch::default();
            for ang in fan(32) {
                let dir = [ang.cos(), ang.sin()];
                sweep(&p, dir, &mut out, &mut sc);
                for b in 0..nb {
                    for a in 0..na {
                        if solid[b * na + a] != 0 {
                            assert_eq!(out[b * na + a], 0.0);
                            continue;
                        }
                        let want = march(&p, a as f64, b as f64, dir, 0.01);
                        let wc = march_columns(&p, a as f64, b as f64, dir);
                        let got = out[b * na + a] as f64;
                        if (got - wc).abs() <= 4.0 {
                            within_c += 1;
                        }
                        total += 1;
                        if (got - want).abs() <= 4.0 {
                            within += 1;
                        }
                    }
                }
            }
        }
        let frac = within as f64 / total as f64;
        eprintln!(
            "MDDF sweep within one cell of brute force: {:.4} of {total}; of column marching from the centre {:.4}",
            frac,
            within_c as f64 / total as f64
        );
        // Rays that graze a corner differ by more; see the module docs.
        assert!(frac > 0.88, "only {frac} within one cell");
    }

    #[test]
    fn dft_weights_recover_a_cosine() {
        let w = dft_weights(32, 3);
        let sig: Vec<f32> = fan(32)
            .iter()
            .map(|a| 5.0 + 2.0 * (2.0 * a).cos() as f32)
            .collect();
        let coef: Vec<f32> = w
            .iter()
            .map(|row| row.iter().zip(&sig).map(|(a, b)| a * b).sum())
            .collect();
        assert!((coef[0] - 5.0).abs() < 1e-5);
        assert!((coef[3] - 2.0).abs() < 1e-5); // cos of mode 2
        for (c, v) in coef.iter().enumerate() {
            if c != 0 && c != 3 {
                assert!(v.abs() < 1e-5, "channel {c} = {v}");
            }
        }
    }
}
