//! Truncated DFT matrices for one patch shape, built once and shared by every patch of that
//! shape. With 12 of 45 frequencies kept per axis a pruned DFT as a small matrix product is
//! cheaper than a full FFT followed by discarding most of its output, and it runs at GEMM speed.
//!
//! Complex data is stored as split real planes with the part (re, im) index next to the axis
//! being transformed, so a complex transform is one real GEMM with the 2x2 block matrix
//! `[[Gr, -Gi], [Gi, Gr]]`, and every stage reads and writes with unit column strides.

use super::config::{FnoConfig, KeptModes};
use std::f64::consts::TAU;

/// One kept frequency on a full (two-sided) axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    /// Frequency index in 0..n (n - k for frequency -k).
    pub freq: usize,
    /// 0 for the positive corner, 1 for the negative one.
    pub negative: usize,
    /// Index into the stored weight's mode axis (0..m).
    pub weight_index: usize,
}

#[derive(Debug)]
pub struct Plan {
    pub shape: [usize; 3],
    pub kept: KeptModes,
    pub z_slots: Vec<Slot>,
    pub y_slots: Vec<Slot>,
    /// x forward, real -> complex: (2·mx × nx), rows (kx, part).
    pub fwd_x: Vec<f32>,
    /// z forward: (2·Kz × 2·nz), rows (slot, part_out), columns (part_in, z).
    pub fwd_z: Vec<f32>,
    /// y forward: (2·Ky × 2·ny), same arrangement.
    pub fwd_y: Vec<f32>,
    /// y inverse: (2·ny × 2·Ky), rows (part_out, y), columns (slot, part_in).
    pub inv_y: Vec<f32>,
    /// z inverse: (2·nz × 2·Kz).
    pub inv_z: Vec<f32>,
    /// x inverse, complex -> real with the whole 1/N scaling: (nx × 2·mx), columns (kx, part).
    pub inv_x: Vec<f32>,
}

fn slots(n: usize, pos: usize, neg: usize, m: usize) -> Vec<Slot> {
    let mut v: Vec<Slot> = (0..pos)
        .map(|k| Slot {
            freq: k,
            negative: 0,
            weight_index: k,
        })
        .collect();
    // Negative frequencies -neg..-1 are the last `neg` entries of the weight's m negative modes.
    v.extend((0..neg).map(|j| Slot {
        freq: n - neg + j,
        negative: 1,
        weight_index: m - neg + j,
    }));
    v
}

/// e^{sign·2πi·f·t/n}, with the product reduced mod n first so large indices stay accurate.
fn twiddle(f: usize, t: usize, n: usize, sign: f64) -> (f64, f64) {
    let a = TAU * ((f * t) % n) as f64 / n as f64;
    (a.cos(), sign * a.sin())
}

/// Real block form of a complex (rows × cols) matrix `g`, laid out by the given index maps.
fn real_block(
    rows: usize,
    cols: usize,
    g: impl Fn(usize, usize) -> (f64, f64),
    row_of: impl Fn(usize, usize) -> usize,
    col_of: impl Fn(usize, usize) -> usize,
) -> Vec<f32> {
    let ncols = 2 * cols;
    let mut out = vec![0f32; 4 * rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let (gr, gi) = g(r, c);
            out[row_of(r, 0) * ncols + col_of(c, 0)] = gr as f32;
            out[row_of(r, 0) * ncols + col_of(c, 1)] = -gi as f32;
            out[row_of(r, 1) * ncols + col_of(c, 0)] = gi as f32;
            out[row_of(r, 1) * ncols + col_of(c, 1)] = gr as f32;
        }
    }
    out
}

impl Plan {
    pub fn new(cfg: &FnoConfig, shape: [usize; 3]) -> Plan {
        let [nz, ny, nx] = shape;
        let kept = cfg.kept_modes(shape);
        let z_slots = slots(nz, kept.z_pos, kept.z_neg, cfg.modes.z);
        let y_slots = slots(ny, kept.y_pos, kept.y_neg, cfg.modes.y);
        let mx = kept.x;

        let mut fwd_x = vec![0f32; 2 * mx * nx];
        for k in 0..mx {
            for x in 0..nx {
                let (c, s) = twiddle(k, x, nx, -1.0);
                fwd_x[(2 * k) * nx + x] = c as f32;
                fwd_x[(2 * k + 1) * nx + x] = s as f32;
            }
        }
        let forward = |n: usize, sl: &[Slot]| {
            real_block(
                sl.len(),
                n,
                |r, t| twiddle(sl[r].freq, t, n, -1.0),
                |r, p| 2 * r + p,
                |t, p| p * n + t,
            )
        };
        let inverse = |n: usize, sl: &[Slot]| {
            real_block(
                n,
                sl.len(),
                |t, r| twiddle(sl[r].freq, t, n, 1.0),
                |t, p| p * n + t,
                |r, p| 2 * r + p,
            )
        };
        let fwd_z = forward(nz, &z_slots);
        let fwd_y = forward(ny, &y_slots);
        let inv_y = inverse(ny, &y_slots);
        let inv_z = inverse(nz, &z_slots);

        // Half-spectrum inverse: bins 0 < k < nx/2 stand for themselves and their conjugate
        // mirror (weight 2); the DC and Nyquist bins count once and their imaginary parts drop
        // out (sin = 0 there), as in a c2r FFT.
        let scale = 1.0 / (nz * ny * nx) as f64;
        let mut inv_x = vec![0f32; nx * 2 * mx];
        for x in 0..nx {
            for k in 0..mx {
                let mult = if k == 0 || 2 * k == nx { 1.0 } else { 2.0 };
                let (c, s) = twiddle(k, x, nx, 1.0);
                inv_x[x * 2 * mx + 2 * k] = (mult * scale * c) as f32;
                inv_x[x * 2 * mx + 2 * k + 1] = (-mult * scale * s) as f32;
            }
        }
        Plan {
            shape,
            kept,
            z_slots,
            y_slots,
            fwd_x,
            fwd_z,
            fwd_y,
            inv_y,
            inv_z,
            inv_x,
        }
    }
}
