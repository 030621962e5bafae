//! The forward pass. Internally a patch's activations are (x, z, y, channel) with x slowest:
//! pointwise layers do not care about point order, and with x outermost the x-axis transforms
//! are one wide GEMM each (see plan.rs for the spectral layouts). Inputs and outputs keep the
//! features file's (z, y, x, channel) order.

use super::kernels::{
    Packed, SharedOut, bias_gelu_rows_simd, combine_rows, gemm_batched, gemm_wide, mix_mode,
    mix_mode_f16, small_gemm,
};
use super::model::{Fno, FourierLayer, SpectralWeights};
use super::plan::Plan;
use crate::error::{Error, Result};
use half::slice::HalfFloatSliceExt;
use rayon::prelude::*;
use std::cell::RefCell;

/// Scratch buffers for one patch at a time; grown on first use and then reused, so running many
/// patches allocates nothing per patch.
#[derive(Default)]
pub struct Workspace {
    h: Vec<f32>,
    h_next: Vec<f32>,
    /// Spectrum after the x stage (kx, part, z, y, c), reused after the inverse z stage.
    s1: Vec<f32>,
    /// After the z stage (kx, kz, part, y, c), reused after the inverse y stage.
    s2: Vec<f32>,
    /// Kept modes (kx, kz, ky, part, c) before and after mixing.
    s3: Vec<f32>,
    s3_mixed: Vec<f32>,
    /// The input patch in internal order (x, z, y, C), for layer 0 with the fused lifting.
    input: Vec<f32>,
    /// Projection output in internal point order (x, z, y, out), or for a masked projection
    /// one row per needed point in `points` order.
    proj: Vec<f32>,
    /// A masked projection's needed points (internal indices) and their gathered latents.
    points: Vec<u32>,
    gathered: Vec<f32>,
}

fn sized(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

thread_local! {
    /// Projection hidden layer for one x-slice, per worker thread.
    static HIDDEN: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// One mode's spectral weights widened from f16, per worker thread.
    static MODE_F32: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// One block's x-inverse spectrum rows, per worker thread.
    static SPECTRUM_BLOCK: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Patches run together through each Fourier layer by `forward_batch`: the mixing step then
/// reads every spectral weight once per group instead of once per patch (at the paper config
/// the weights are 200 MB per layer, so a lone patch is memory-bound there).
pub const GROUP: usize = 4;

impl Fno {
    /// Check a patch shape and buffer length against the model.
    fn check_patch(&self, shape: [usize; 3], input_len: usize, patches: usize) -> Result<()> {
        let n: usize = shape.iter().product();
        let c = self.config.in_channels;
        if n == 0 {
            return Err(Error::bad_arg(
                "patch",
                format!("shape {shape:?} is empty"),
                "give a patch with at least one cell per axis",
            ));
        }
        if input_len != patches * n * c {
            return Err(Error::bad_arg(
                "patch",
                format!(
                    "{input_len} values for {patches} patch(es) of shape {shape:?} with {c} channels (expected {})",
                    patches * n * c
                ),
                "give (nz, ny, nx, C) patches in C order",
            ));
        }
        Ok(())
    }

    /// Run many patches of one shape: `input` is (B, nz, ny, nx, in_channels), the result is
    /// (B, nz, ny, nx, out_channels), both C order.
    pub fn forward_batch(
        &self,
        input: &[f32],
        shape: [usize; 3],
        patches: usize,
    ) -> Result<Vec<f32>> {
        let n: usize = shape.iter().product();
        let mut out = vec![0f32; patches * n * self.config.out_channels];
        self.forward_batch_into(input, shape, patches, &mut out, &mut Vec::new())?;
        Ok(out)
    }

    /// [`Fno::forward_batch`] into a caller's buffer, reusing the caller's workspaces (grown to
    /// at most [`GROUP`]) so repeated calls allocate nothing.
    pub fn forward_batch_into(
        &self,
        input: &[f32],
        shape: [usize; 3],
        patches: usize,
        out: &mut [f32],
        wss: &mut Vec<Workspace>,
    ) -> Result<()> {
        self.forward_batch_masked_into(input, shape, patches, None, out, wss)
    }

    /// [`Fno::forward_batch_into`] for a caller that reads only some outputs: `needed`
    /// ((B, nz, ny, nx), like the output without its channel axis) marks them. The Fourier
    /// layers are global within a patch and run whole; the projection MLP, about 30 % of a
    /// patch's work at the shipped width, runs only at needed points. They get the same
    /// values as without a mask (the MLP is per point); the others are NaN.
    pub fn forward_batch_masked_into(
        &self,
        input: &[f32],
        shape: [usize; 3],
        patches: usize,
        needed: Option<&[bool]>,
        out: &mut [f32],
        wss: &mut Vec<Workspace>,
    ) -> Result<()> {
        self.check_patch(shape, input.len(), patches)?;
        let n: usize = shape.iter().product();
        let (c_in, c_out) = (self.config.in_channels, self.config.out_channels);
        if out.len() != patches * n * c_out {
            return Err(Error::bad_arg(
                "output",
                format!(
                    "buffer holds {} values, needs {}",
                    out.len(),
                    patches * n * c_out
                ),
                "size it (B·nz·ny·nx·out_channels)",
            ));
        }
        if let Some(m) = needed
            && m.len() != patches * n
        {
            return Err(Error::bad_arg(
                "needed",
                format!("mask holds {} values, needs {}", m.len(), patches * n),
                "give one flag per point of every patch (B·nz·ny·nx)",
            ));
        }
        let want = GROUP.min(patches);
        if wss.len() < want {
            wss.resize_with(want, Workspace::default);
        }
        self.check_workspace_fits(shape, &wss[..want])?;
        for (g0, (xs, ys)) in input
            .chunks(GROUP * n * c_in)
            .zip(out.chunks_mut(GROUP * n * c_out))
            .enumerate()
        {
            let g = xs.len() / (n * c_in);
            let inputs: Vec<&[f32]> = xs.chunks_exact(n * c_in).collect();
            let mut outputs: Vec<&mut [f32]> = ys.chunks_exact_mut(n * c_out).collect();
            let masks: Option<Vec<&[bool]>> =
                needed.map(|m| m[g0 * GROUP * n..][..g * n].chunks_exact(n).collect());
            self.forward_group(
                &inputs,
                shape,
                &mut outputs,
                &mut wss[..g],
                masks.as_deref(),
            );
        }
        Ok(())
    }

    /// One patch (nz, ny, nx, in_channels) -> (nz, ny, nx, out_channels). Threads are used
    /// inside every stage, so one patch at a time keeps all cores busy.
    pub fn forward_into(
        &self,
        input: &[f32],
        shape: [usize; 3],
        out: &mut [f32],
        ws: &mut Workspace,
    ) -> Result<()> {
        self.check_patch(shape, input.len(), 1)?;
        let n: usize = shape.iter().product();
        if out.len() != n * self.config.out_channels {
            return Err(Error::bad_arg(
                "output",
                format!(
                    "buffer holds {} values, needs {}",
                    out.len(),
                    n * self.config.out_channels
                ),
                "size it (nz·ny·nx·out_channels)",
            ));
        }
        self.check_workspace_fits(shape, std::slice::from_ref(ws))?;
        self.forward_group(&[input], shape, &mut [out], std::slice::from_mut(ws), None);
        Ok(())
    }

    /// Before workspaces first grow for a shape, check they fit in memory, so an oversized
    /// patch is an error rather than an allocator abort.
    fn check_workspace_fits(&self, shape: [usize; 3], wss: &[Workspace]) -> Result<()> {
        let n: usize = shape.iter().product();
        let cfg = &self.config;
        let w = cfg.width.max(cfg.in_channels);
        if wss.iter().all(|ws| ws.h.len() >= n * cfg.width) {
            return Ok(());
        }
        let k = cfg.kept_modes(shape);
        // h, h_next, s1 (2·mx·n·W/nx), input and projection, plus the smaller spectra.
        let floats = 2 * n * w
            + 2 * k.x * (n / shape[2]) * w
            + n * (cfg.in_channels + cfg.out_channels)
            + 4 * k.x * k.z() * (shape[1] + k.y()) * w;
        let need = (floats * 4 * wss.len()) as u64;
        crate::memory::ensure_fits(
            &format!("FNO workspace for {} patch(es) of {shape:?}", wss.len()),
            need,
            "use smaller patches (the model's training patch is in config.json)",
        )
    }

    /// Patches of a checked shape, one workspace each, layer by layer in step.
    fn forward_group(
        &self,
        inputs: &[&[f32]],
        shape: [usize; 3],
        outputs: &mut [&mut [f32]],
        wss: &mut [Workspace],
        needed: Option<&[&[bool]]>,
    ) {
        let plan = self.plan(shape);
        for (input, ws) in inputs.iter().zip(wss.iter_mut()) {
            self.lift(input, shape, ws);
        }
        let (c_in, w) = (self.config.in_channels, self.config.width);
        for (l, layer) in self.layers.iter().enumerate() {
            let activate = l + 1 < self.layers.len();
            match self
                .fused_lifting
                .as_ref()
                .filter(|_| l == 0 && self.fuse_lifting)
            {
                Some(fused) => {
                    for (input, ws) in inputs.iter().zip(wss.iter_mut()) {
                        // `lift` left the input in internal order in ws.input.
                        let x = &ws.input[..input.len()];
                        spectral_forward(&plan, c_in, x, &mut ws.s1, &mut ws.s2, &mut ws.s3);
                    }
                    self.mix(&fused.spectral, c_in, &plan, wss, Some(&fused.zero_mode));
                }
                None => {
                    for ws in wss.iter_mut() {
                        spectral_forward(&plan, w, &ws.h, &mut ws.s1, &mut ws.s2, &mut ws.s3);
                    }
                    self.mix(&layer.spectral, w, &plan, wss, None);
                }
            }
            for ws in wss.iter_mut() {
                spectral_inverse_and_pointwise(layer, &plan, w, ws, activate);
                std::mem::swap(&mut ws.h, &mut ws.h_next);
            }
        }
        for (p, (out, ws)) in outputs.iter_mut().zip(wss.iter_mut()).enumerate() {
            self.project(shape, out, ws, needed.map(|m| m[p]));
        }
    }

    /// Lifting: the input reordered to the internal point order (kept in `ws.input` for the
    /// fused layer 0), then one small GEMM per block of points.
    fn lift(&self, input: &[f32], shape: [usize; 3], ws: &mut Workspace) {
        let n: usize = shape.iter().product();
        let (c_in, w) = (self.config.in_channels, self.config.width);
        to_internal_order(input, shape, c_in, sized(&mut ws.input, input.len()));
        let x = &ws.input[..input.len()];
        let h = sized(&mut ws.h, n * w);
        let lw = Packed::from_linear(&self.lift_w, w, c_in);
        const ROWS: usize = 256;
        h.par_chunks_mut(ROWS * w)
            .zip(x.par_chunks(ROWS * c_in))
            .for_each(|(hc, xc)| {
                small_gemm(xc.len() / c_in, xc, c_in, &lw, hc, w, false);
                bias_gelu_rows_simd(hc, &self.lift_b, false);
            });
    }

    /// Projection per block of points: (block × W) -> GELU(block × hidden) -> (block × out),
    /// then back to (z, y, x, out) order with bias and de-normalization. With `needed`
    /// ((nz, ny, nx)), only those points: their latents are gathered first, the others are NaN.
    fn project(
        &self,
        shape: [usize; 3],
        out: &mut [f32],
        ws: &mut Workspace,
        needed: Option<&[bool]>,
    ) {
        let [nz, ny, nx] = shape;
        let cfg = &self.config;
        let (w, c_out) = (cfg.width, cfg.out_channels);
        let n = nz * ny * nx;
        if let Some(mask) = needed {
            ws.points.clear();
            for x in 0..nx {
                for z in 0..nz {
                    for y in 0..ny {
                        if mask[(z * ny + y) * nx + x] {
                            ws.points.push(((x * nz + z) * ny + y) as u32);
                        }
                    }
                }
            }
            let m = ws.points.len();
            let h = &ws.h[..n * w];
            let gathered = sized(&mut ws.gathered, m * w);
            for (row, &p) in gathered.chunks_exact_mut(w).zip(&ws.points) {
                row.copy_from_slice(&h[p as usize * w..][..w]);
            }
            self.mlp(&ws.gathered[..m * w], sized(&mut ws.proj, m * c_out));
        } else {
            self.mlp(&ws.h[..n * w], sized(&mut ws.proj, n * c_out));
        }
        let (mean, std) = match &cfg.output_norm {
            Some(nm) => (nm.mean.clone(), nm.std.clone()),
            None => (vec![0.0; c_out], vec![1.0; c_out]),
        };
        let finish = |p: f32, c: usize| (p + self.proj2_b[c]) * std[c] + mean[c];
        if needed.is_some() {
            out.fill(f32::NAN);
            for (t, &p) in ws.points.iter().enumerate() {
                let p = p as usize;
                let (y, z, x) = (p % ny, (p / ny) % nz, p / (ny * nz));
                let dst = ((z * ny + y) * nx + x) * c_out;
                for c in 0..c_out {
                    out[dst + c] = finish(ws.proj[t * c_out + c], c);
                }
            }
            return;
        }
        let proj = &ws.proj[..n * c_out];
        out.par_chunks_mut(ny * nx * c_out)
            .enumerate()
            .for_each(|(z, oz)| {
                for y in 0..ny {
                    for x in 0..nx {
                        let src = ((x * nz + z) * ny + y) * c_out;
                        let dst = (y * nx + x) * c_out;
                        for c in 0..c_out {
                            oz[dst + c] = finish(proj[src + c], c);
                        }
                    }
                }
            });
    }

    /// The projection MLP W -> hidden (GELU) -> out on rows of latents, without the last bias.
    fn mlp(&self, h: &[f32], proj: &mut [f32]) {
        let cfg = &self.config;
        let (w, hid, c_out) = (cfg.width, cfg.projection_hidden, cfg.out_channels);
        let (p1, p2) = (
            Packed::from_linear(&self.proj1_w, hid, w),
            Packed::from_linear(&self.proj2_w, c_out, hid),
        );
        // Blocks of points small enough that the hidden activations stay in L1.
        const ROWS: usize = 64;
        proj.par_chunks_mut(ROWS * c_out)
            .zip(h.par_chunks(ROWS * w))
            .for_each(|(pc, hc)| {
                HIDDEN.with(|cell| {
                    let mut hidden = cell.borrow_mut();
                    let rows = hc.len() / w;
                    let hidden = sized(&mut hidden, rows * hid);
                    small_gemm(rows, hc, w, &p1, hidden, hid, false);
                    bias_gelu_rows_simd(hidden, &self.proj1_b, true);
                    small_gemm(rows, hidden, hid, &p2, pc, c_out, false);
                })
            });
    }

    /// Channel mixing, one W×W complex matrix per kept mode, applied to every patch of the
    /// group while that matrix is in cache.
    fn mix(
        &self,
        spectral: &SpectralWeights,
        w_in: usize,
        plan: &Plan,
        wss: &mut [Workspace],
        zero_mode: Option<&[f32]>,
    ) {
        let w = self.config.width;
        let modes = plan.kept.count();
        let ky = plan.kept.y();
        let kz = plan.kept.z();
        let m = self.config.modes;
        let mode_len = 2 * w_in * w;
        let (ins, outs): (Vec<&[f32]>, Vec<SharedOut>) = wss
            .iter_mut()
            .map(|ws| {
                let out = SharedOut::new(sized(&mut ws.s3_mixed, modes * 2 * w));
                (&ws.s3[..modes * 2 * w_in], out)
            })
            .unzip();
        let outs = &outs;
        (0..modes).into_par_iter().for_each(|mode| {
            let t = mode % ky;
            let s = (mode / ky) % kz;
            let kx = mode / (ky * kz);
            let (zs, ys) = (plan.z_slots[s], plan.y_slots[t]);
            let corner = zs.negative + 2 * ys.negative;
            let widx = ((corner * m.x + kx) * m.z + zs.weight_index) * m.y + ys.weight_index;
            let range = widx * mode_len..(widx + 1) * mode_len;
            let io = mode * 2 * w_in..(mode + 1) * 2 * w_in;
            let out_start = mode * 2 * w;
            let run = |wts: &[f32]| {
                for (x, o) in ins.iter().zip(outs) {
                    // SAFETY: each mode index writes only its own 2W-long range of each
                    // output buffer, which is `len` long and not otherwise borrowed here.
                    let o =
                        unsafe { std::slice::from_raw_parts_mut(o.get().add(out_start), 2 * w) };
                    mix_mode(&x[io.clone()], wts, o);
                }
            };
            match spectral {
                SpectralWeights::F32(wts) => run(&wts[range]),
                SpectralWeights::F16(wts) => {
                    let wts = &wts[range];
                    let mut all_done = true;
                    for (x, o) in ins.iter().zip(outs) {
                        // SAFETY: as in `run`.
                        let o = unsafe {
                            std::slice::from_raw_parts_mut(o.get().add(out_start), 2 * w)
                        };
                        all_done &= mix_mode_f16(&x[io.clone()], wts, o);
                    }
                    if !all_done {
                        // No F16C: widen one mode's weights (≤ 29 KB at W = 60) in L1.
                        MODE_F32.with(|cell| {
                            let mut buf = cell.borrow_mut();
                            let buf = sized(&mut buf, mode_len);
                            wts.convert_to_f32_slice(buf);
                            run(buf);
                        })
                    }
                }
            }
        });
        if let Some(z) = zero_mode {
            let n = plan.shape.iter().product::<usize>() as f32;
            for ws in wss.iter_mut() {
                // Mode 0 is the zero frequency (kx = 0 and the first z and y slots).
                for (o, b) in ws.s3_mixed[..2 * w].iter_mut().zip(z) {
                    *o += n * b;
                }
            }
        }
    }
}

/// The input patch (z, y, x, C) reordered to the internal (x, z, y, C).
fn to_internal_order(input: &[f32], shape: [usize; 3], c: usize, out: &mut [f32]) {
    let [nz, ny, nx] = shape;
    out.par_chunks_mut(nz * ny * c)
        .enumerate()
        .for_each(|(x, ox)| {
            for z in 0..nz {
                for y in 0..ny {
                    let src = ((z * ny + y) * nx + x) * c;
                    let dst = (z * ny + y) * c;
                    ox[dst..dst + c].copy_from_slice(&input[src..src + c]);
                }
            }
        });
}

/// Forward transforms of one patch's activations to its kept modes: x (real -> complex), then
/// z, then y, each pruned to the kept frequencies (layouts in plan.rs).
fn spectral_forward(
    plan: &Plan,
    w: usize,
    h: &[f32],
    s1: &mut Vec<f32>,
    s2: &mut Vec<f32>,
    s3: &mut Vec<f32>,
) {
    let [nz, ny, nx] = plan.shape;
    let (mx, kz, ky) = (plan.kept.x, plan.kept.z(), plan.kept.y());
    let q = ny * w; // one (y, c) plane
    let p = nz * q; // one x-slice
    let h = &h[..nx * p];
    let s1 = sized(s1, 2 * mx * p);
    gemm_wide(2 * mx, nx, p, &plan.fwd_x, h, 0.0, s1);
    let s2 = sized(s2, mx * kz * 2 * q);
    gemm_batched(2 * kz, 2 * nz, q, &plan.fwd_z, s1, s2);
    let s3 = sized(s3, mx * kz * ky * 2 * w);
    gemm_batched(2 * ky, 2 * ny, w, &plan.fwd_y, s2, s3);
}

/// h_next = act(K(h) + W·h + b): inverse y and z transforms of the mixed modes, the pointwise
/// path, and the x inverse (complex -> real) accumulated on top of it.
fn spectral_inverse_and_pointwise(
    layer: &FourierLayer,
    plan: &Plan,
    w: usize,
    ws: &mut Workspace,
    activate: bool,
) {
    let [nz, ny, nx] = plan.shape;
    let (mx, kz, ky) = (plan.kept.x, plan.kept.z(), plan.kept.y());
    let q = ny * w;
    let p = nz * q;
    let n = nz * ny * nx;
    let s2 = sized(&mut ws.s2, mx * kz * 2 * q);
    gemm_batched(
        2 * ny,
        2 * ky,
        w,
        &plan.inv_y,
        &ws.s3_mixed[..mx * kz * ky * 2 * w],
        s2,
    );
    let s1 = sized(&mut ws.s1, 2 * mx * p);
    gemm_batched(
        2 * nz,
        2 * kz,
        q,
        &plan.inv_z,
        &ws.s2[..mx * kz * 2 * q],
        s1,
    );

    // The pointwise path, the x inverse, bias and GELU fused per block of (z, y) rows: for
    // every x of the block, h_next = act(W·h + inv_x(x)·s1 + b), while the block's 2·mx
    // spectrum rows stay in L1.
    let h = &ws.h[..n * w];
    let s1 = &ws.s1[..2 * mx * p];
    let hn = sized(&mut ws.h_next, n * w);
    let pw = Packed::from_linear(&layer.point_w, w, w);
    const ROWS: usize = 16;
    let slab = nz * ny;
    let out = SharedOut::new(hn);
    (0..slab.div_ceil(ROWS)).into_par_iter().for_each(|b| {
        let r0 = b * ROWS;
        let (c0, len) = (r0 * w, ROWS.min(slab - r0) * w);
        SPECTRUM_BLOCK.with(|cell| {
            // The block's 2·mx spectrum rows, gathered once: in place they lie p floats apart,
            // a multiple of 4 KiB for the usual sizes, and would all contend for one L1 set.
            let mut sb = cell.borrow_mut();
            let sb = sized(&mut sb, 2 * mx * len);
            for (j, row) in sb.chunks_exact_mut(len).enumerate() {
                row.copy_from_slice(&s1[j * p + c0..j * p + c0 + len]);
            }
            for x in 0..nx {
                // SAFETY: block b writes only columns c0..c0+len of each of the nx rows of the
                // (nx × p) buffer `hn` (n·w long); blocks cover disjoint column ranges.
                let o = unsafe { std::slice::from_raw_parts_mut(out.get().add(x * p + c0), len) };
                small_gemm(
                    len / w,
                    &h[x * p + c0..x * p + c0 + len],
                    w,
                    &pw,
                    o,
                    w,
                    false,
                );
                combine_rows(o, &plan.inv_x[x * 2 * mx..(x + 1) * 2 * mx], sb, len);
                bias_gelu_rows_simd(o, &layer.point_b, activate);
            }
        })
    });
}

#[cfg(test)]
mod tests {
    use super::super::config::{CONFIG_FORMAT, FnoConfig, Modes};
    use super::super::model::SpectralPrecision;
    use super::*;
    use std::collections::HashMap;

    fn tiny_config(width: usize, modes: Modes) -> FnoConfig {
        FnoConfig {
            format: CONFIG_FORMAT.into(),
            features_version: "test".into(),
            in_channels: 2,
            out_channels: 3,
            width,
            modes,
            n_layers: 1,
            projection_hidden: 4,
            patch: [5, 6, 7],
            output_norm: None,
            base_profile: None,
            extra_inputs: Vec::new(),
        }
    }

    /// Spectral convolution straight from the definition, in f64: full 3D DFT sums at each kept
    /// frequency, complex mixing, and the half-spectrum inverse written out point by point.
    fn naive_spectral(
        cfg: &FnoConfig,
        spectral_file: &[f32],
        shape: [usize; 3],
        h: impl Fn(usize, usize, usize, usize) -> f64,
    ) -> Vec<f64> {
        use std::f64::consts::TAU;
        let [nz, ny, nx] = shape;
        let w = cfg.width;
        let m = cfg.modes;
        let k = cfg.kept_modes(shape);
        let zf: Vec<(usize, usize, usize)> = (0..k.z_pos)
            .map(|i| (i, 0, i))
            .chain((0..k.z_neg).map(|j| (nz - k.z_neg + j, 1, m.z - k.z_neg + j)))
            .collect();
        let yf: Vec<(usize, usize, usize)> = (0..k.y_pos)
            .map(|i| (i, 0, i))
            .chain((0..k.y_neg).map(|j| (ny - k.y_neg + j, 1, m.y - k.y_neg + j)))
            .collect();
        let mut out = vec![0f64; nz * ny * nx * w];
        for &(fz, cz, wz) in &zf {
            for &(fy, cy, wy) in &yf {
                for kx in 0..k.x {
                    let phase = |z: usize, y: usize, x: usize| {
                        TAU * (fz as f64 * z as f64 / nz as f64
                            + fy as f64 * y as f64 / ny as f64
                            + kx as f64 * x as f64 / nx as f64)
                    };
                    let mut xhat = vec![(0f64, 0f64); w];
                    for z in 0..nz {
                        for y in 0..ny {
                            for x in 0..nx {
                                let a = phase(z, y, x);
                                for (c, acc) in xhat.iter_mut().enumerate() {
                                    let v = h(z, y, x, c);
                                    acc.0 += v * a.cos();
                                    acc.1 -= v * a.sin();
                                }
                            }
                        }
                    }
                    let corner = cz + 2 * cy;
                    let weight = |i: usize, o: usize, part: usize| {
                        spectral_file[((((((corner * w + i) * w + o) * m.z + wz) * m.y + wy)
                            * m.x
                            + kx)
                            * 2)
                            + part] as f64
                    };
                    let mult = if kx == 0 || 2 * kx == nx { 1.0 } else { 2.0 };
                    for o in 0..w {
                        let (mut yr, mut yi) = (0f64, 0f64);
                        for (i, &(xr, xi)) in xhat.iter().enumerate() {
                            let (wr, wi) = (weight(i, o, 0), weight(i, o, 1));
                            yr += xr * wr - xi * wi;
                            yi += xr * wi + xi * wr;
                        }
                        for z in 0..nz {
                            for y in 0..ny {
                                for x in 0..nx {
                                    let a = phase(z, y, x);
                                    out[((z * ny + y) * nx + x) * w + o] += mult
                                        * (yr * a.cos() - yi * a.sin())
                                        / (nz * ny * nx) as f64;
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }

    fn check_layer_against_naive(shape: [usize; 3], modes: Modes) {
        let w = 3;
        let cfg = tiny_config(w, modes);
        let mut tensors = {
            let mut s = 1u64;
            random_tensors_for(&cfg, &mut s)
        };
        // Zero the pointwise path so the layer output is the spectral convolution alone.
        tensors
            .get_mut("layers.0.pointwise.weight")
            .unwrap()
            .fill(0.0);
        tensors
            .get_mut("layers.0.pointwise.bias")
            .unwrap()
            .fill(0.0);
        let spectral_file = tensors["layers.0.spectral.weight"].clone();
        let fno = Fno::from_tensors(cfg.clone(), tensors, SpectralPrecision::F32);
        let [nz, ny, nx] = shape;
        let hval = |z: usize, y: usize, x: usize, c: usize| {
            ((z * 7 + y * 3 + x * 5 + c * 11) % 13) as f64 / 6.0 - 1.0 + 0.1 * (x as f64).sin()
        };
        let mut ws = Workspace::default();
        let n = nz * ny * nx;
        ws.h = vec![0.0; n * w];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    for c in 0..w {
                        ws.h[((x * nz + z) * ny + y) * w + c] = hval(z, y, x, c) as f32;
                    }
                }
            }
        }
        let plan = fno.plan(shape);
        spectral_forward(&plan, w, &ws.h, &mut ws.s1, &mut ws.s2, &mut ws.s3);
        fno.mix(
            &fno.layers[0].spectral,
            w,
            &plan,
            std::slice::from_mut(&mut ws),
            None,
        );
        spectral_inverse_and_pointwise(&fno.layers[0], &plan, w, &mut ws, false);
        let want = naive_spectral(&cfg, &spectral_file, shape, hval);
        let (mut err, mut norm) = (0f64, 0f64);
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    for c in 0..w {
                        let got = ws.h_next[((x * nz + z) * ny + y) * w + c] as f64;
                        let e = want[((z * ny + y) * nx + x) * w + c];
                        err += (got - e).powi(2);
                        norm += e * e;
                    }
                }
            }
        }
        let rel = (err / norm).sqrt();
        assert!(
            norm > 0.0 && rel < 1e-5,
            "shape {shape:?} modes {modes:?}: rel L2 {rel}"
        );
    }

    fn random_tensors_for(cfg: &FnoConfig, state: &mut u64) -> HashMap<String, Vec<f32>> {
        // A tiny LCG keeps this test independent of the rand crate's streams.
        super::super::model::random_tensors(cfg, &mut |scale| {
            *state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (*state >> 40) as f32 / (1u64 << 24) as f32;
            (2.0 * u - 1.0) * scale.max(0.3)
        })
    }

    #[test]
    fn spectral_layer_matches_naive_dft_odd_shape() {
        check_layer_against_naive([5, 6, 7], Modes { z: 2, y: 2, x: 3 });
    }

    #[test]
    fn spectral_layer_matches_naive_dft_with_clipped_modes() {
        // Modes beyond what 4×5×6 holds: z keeps 2+2 (incl. Nyquist), y 3+2, x all 4 bins.
        check_layer_against_naive([4, 5, 6], Modes { z: 3, y: 4, x: 9 });
    }

    #[test]
    fn batch_equals_single_patches() {
        let cfg = tiny_config(4, Modes { z: 2, y: 2, x: 2 });
        let fno = Fno::random(cfg, 7, SpectralPrecision::F32);
        let shape = [3, 4, 5];
        let n = 60 * 2;
        let input: Vec<f32> = (0..2 * n)
            .map(|i| ((i * 37) % 17) as f32 / 8.0 - 1.0)
            .collect();
        let batch = fno.forward_batch(&input, shape, 2).unwrap();
        let second = fno.forward_batch(&input[n..], shape, 1).unwrap();
        assert_eq!(&batch[60 * 3..], &second[..]);
        assert!(fno.forward_batch(&input[1..], shape, 2).is_err());
    }

    /// A masked batch (several groups, so group offsets into the mask matter) gives exactly
    /// the unmasked values at needed points and NaN at the others.
    #[test]
    fn masked_projection_equals_the_full_one_at_needed_points() {
        let mut cfg = tiny_config(8, Modes { z: 2, y: 2, x: 2 });
        cfg.projection_hidden = 12;
        let fno = Fno::random(cfg, 11, SpectralPrecision::F32);
        let shape = [6, 5, 7];
        let n = 6 * 5 * 7;
        let patches = GROUP + 2;
        let c_in = fno.config.in_channels;
        let input: Vec<f32> = (0..patches * n * c_in)
            .map(|i| ((i * 37) % 23) as f32 / 11.0 - 1.0)
            .collect();
        let full = fno.forward_batch(&input, shape, patches).unwrap();
        let needed: Vec<bool> = (0..patches * n).map(|i| (i * 7) % 5 < 2).collect();
        let mut out = vec![0f32; full.len()];
        fno.forward_batch_masked_into(
            &input,
            shape,
            patches,
            Some(&needed),
            &mut out,
            &mut Vec::new(),
        )
        .unwrap();
        let c_out = fno.config.out_channels;
        for (p, &keep) in needed.iter().enumerate() {
            for c in 0..c_out {
                let (got, want) = (out[p * c_out + c], full[p * c_out + c]);
                if keep {
                    assert_eq!(got.to_bits(), want.to_bits(), "point {p} channel {c}");
                } else {
                    assert!(got.is_nan(), "point {p} channel {c}: {got}");
                }
            }
        }
        let short = &needed[1..];
        let err = fno
            .forward_batch_masked_into(
                &input,
                shape,
                patches,
                Some(short),
                &mut out,
                &mut Vec::new(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("mask holds"), "{err}");
    }

    #[test]
    fn fused_lifting_matches_plain_layer_zero() {
        for precision in [SpectralPrecision::F32, SpectralPrecision::F16] {
            let mut cfg = tiny_config(20, Modes { z: 2, y: 3, x: 2 });
            cfg.in_channels = 17;
            cfg.n_layers = 2;
            let mut fno = Fno::random(cfg, 3, precision);
            assert!(fno.fused_lifting.is_some());
            let shape = [5, 6, 7];
            let input: Vec<f32> = (0..210 * 17)
                .map(|i| ((i * 29) % 23) as f32 / 11.0 - 1.0)
                .collect();
            let fused = fno.forward_batch(&input, shape, 1).unwrap();
            fno.fuse_lifting = false;
            let plain = fno.forward_batch(&input, shape, 1).unwrap();
            let num: f32 = fused.iter().zip(&plain).map(|(a, b)| (a - b).powi(2)).sum();
            let den: f32 = plain.iter().map(|b| b * b).sum();
            assert!(
                (num / den).sqrt() < 1e-6,
                "{precision:?}: rel {}",
                (num / den).sqrt()
            );
        }
    }
}
