//! The patch lattice on the reference-frame grid (docs/predict.md, "Patch grid").
//!
//! Along each axis of n cells with the model's patch length p (config.json `patch`, (nz, ny, nx);
//! p is cut to n when the domain is shorter), neighbouring patches overlap by o = ⌊p/4⌋ cells,
//! so the stride is s = p − o. Patches start at 0, s, 2s, … (anchored at the reference grid's
//! origin) while they end inside the domain; the last one is shifted inward to end exactly at
//! the domain edge (its overlap with the previous one is then ≥ o). Vertically the lattice
//! covers the whole feature grid, 0 to `top_m` (150 m).

/// The lattice along one axis.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Axis {
    /// Cells along the axis.
    pub n: usize,
    /// Patch length (cells), min(model patch, n).
    pub len: usize,
    /// Nominal overlap of neighbours (cells), ⌊len/4⌋.
    pub overlap: usize,
    /// First cell of every patch, increasing.
    pub starts: Vec<usize>,
}

impl Axis {
    pub fn new(n: usize, patch: usize) -> Axis {
        Axis::with_phase(n, patch, 0)
    }

    /// The lattice shifted by `phase` cells (taken modulo the stride): patches start at 0 and
    /// then at phase, phase + s, phase + 2s, …, the last shifted inward to end at the domain
    /// edge. Phase 0 is the standard lattice. A corridor prediction picks the phase that
    /// needs the fewest patches for its corridor (docs/predict.md, step 3).
    pub fn with_phase(n: usize, patch: usize, phase: usize) -> Axis {
        let len = patch.min(n).max(1);
        let overlap = len / 4;
        let stride = len - overlap;
        let mut next = match phase % stride {
            0 => stride,
            p => p,
        };
        let mut starts = vec![0];
        while starts[starts.len() - 1] + len < n {
            starts.push(next.min(n - len));
            next += stride;
        }
        Axis {
            n,
            len,
            overlap,
            starts,
        }
    }

    /// The fewest patches at the nominal stride that cover cells lo..hi (clipped to the
    /// axis): the first starts at lo (or earlier if the axis ends first), the last is shifted
    /// to end at hi. Cells outside lo..hi may be left uncovered.
    pub fn covering(n: usize, patch: usize, lo: usize, hi: usize) -> Axis {
        let len = patch.min(n).max(1);
        let overlap = len / 4;
        let stride = len - overlap;
        let end = hi.min(n).max(lo.min(n - len) + len);
        let mut starts = vec![lo.min(n - len)];
        while starts[starts.len() - 1] + len < end {
            let next = starts[starts.len() - 1] + stride;
            starts.push(next.min(end - len));
        }
        Axis {
            n,
            len,
            overlap,
            starts,
        }
    }

    /// Distance between the starts of neighbouring patches (before the last shift).
    pub fn stride(&self) -> usize {
        self.len - self.overlap
    }

    /// Ramp lengths (cells) of the patch starting at `start` on its low and high sides: its
    /// overlap with the neighbour on that side, at most half the patch; 0 on a side at the
    /// domain edge. At the nominal stride both are the overlap o.
    pub fn ramps(&self, start: usize) -> [usize; 2] {
        let idx = self.starts.partition_point(|&s| s < start);
        let half = self.len / 2;
        let lo = if idx > 0 {
            (self.starts[idx - 1] + self.len - start).min(half)
        } else {
            0
        };
        let hi = if idx + 1 < self.starts.len() {
            (start + self.len - self.starts[idx + 1]).min(half)
        } else {
            0
        };
        [lo, hi]
    }

    /// Blending weight of each cell of the patch starting at `start`: a raised-cosine ramp
    /// 0.5 − 0.5 cos(π e / L) over the L = [`Axis::ramps`] cells next to a side that faces
    /// another patch (e the distance in cells from that side to the cell centre, so the weight
    /// is > 0 everywhere), 1 elsewhere and on sides at the domain edge. Two neighbours at the
    /// nominal stride then sum to exactly 1 across their overlap
    /// (cos(π e/o) + cos(π (o − e)/o) = 0); the last, shifted patch ramps over its larger
    /// overlap (up to half the patch), which only widens the hand-over.
    pub fn weights(&self, start: usize) -> Vec<f32> {
        let [lo, hi] = self.ramps(start);
        let ramp = |e: f64, l: usize| {
            if l == 0 || e >= l as f64 {
                1.0
            } else {
                0.5 - 0.5 * (std::f64::consts::PI * e / l as f64).cos()
            }
        };
        (0..self.len)
            .map(|t| (ramp(t as f64 + 0.5, lo) * ramp((self.len - t) as f64 - 0.5, hi)) as f32)
            .collect()
    }

    /// Hard-cut weights (1 on the patch's core, 0 outside): the core ends half an overlap
    /// inside each side that faces another patch, so the cores of neighbours at the nominal
    /// stride tile the axis. Used only to show what a seam looks like (tests, docs).
    pub fn hard_weights(&self, start: usize) -> Vec<f32> {
        let lo = if start > 0 { self.overlap / 2 } else { 0 };
        let hi = if start + self.len < self.n {
            self.len - (self.overlap - self.overlap / 2)
        } else {
            self.len
        };
        (0..self.len)
            .map(|t| if t >= lo && t < hi { 1.0 } else { 0.0 })
            .collect()
    }

    /// Cell-face positions (index of the cell just above the face) where patch contributions
    /// start, end, or hand over (patch sides and the middles of overlaps), inside the domain.
    pub fn boundaries(&self) -> Vec<usize> {
        let mut b = Vec::new();
        for &s in &self.starts {
            let [lo, hi] = self.ramps(s);
            for f in [
                s,
                s + self.len,
                s + self.overlap / 2,
                s + self.len - (self.overlap - self.overlap / 2),
                s + lo / 2,
                s + self.len - hi / 2,
            ] {
                if f > 0 && f < self.n {
                    b.push(f);
                }
            }
        }
        b.sort_unstable();
        b.dedup();
        b
    }
}

/// One patch: its first cell (k, j, i) on the reference grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Patch {
    pub origin: [usize; 3],
}

/// The lattice on an (nz, ny, nx) grid.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PatchGrid {
    /// Axes in (z, y, x) order.
    pub axes: [Axis; 3],
}

impl PatchGrid {
    pub fn new(grid: [usize; 3], patch: [usize; 3]) -> PatchGrid {
        PatchGrid::with_phase(grid, patch, [0; 3])
    }

    /// The lattice with each axis shifted by `phase` ((z, y, x), see [`Axis::with_phase`]).
    pub fn with_phase(grid: [usize; 3], patch: [usize; 3], phase: [usize; 3]) -> PatchGrid {
        PatchGrid {
            axes: [0, 1, 2].map(|a| Axis::with_phase(grid[a], patch[a], phase[a])),
        }
    }

    /// Patch shape (nz, ny, nx) every patch has.
    pub fn shape(&self) -> [usize; 3] {
        [self.axes[0].len, self.axes[1].len, self.axes[2].len]
    }

    /// Every patch, z slowest.
    pub fn all(&self) -> Vec<Patch> {
        let mut out = Vec::new();
        for &k in &self.axes[0].starts {
            for &j in &self.axes[1].starts {
                for &i in &self.axes[2].starts {
                    out.push(Patch { origin: [k, j, i] });
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every phase gives a lattice that starts at 0, increases strictly, ends at the edge and
    /// leaves no gap; phase 0 (and a whole stride) is the standard lattice.
    #[test]
    fn phased_lattices_cover_the_axis() {
        for n in [5, 31, 32, 33, 100, 300] {
            for p in [8, 16, 32] {
                let base = Axis::new(n, p);
                assert_eq!(Axis::with_phase(n, p, base.stride()), base);
                for phase in 0..base.stride() {
                    let a = Axis::with_phase(n, p, phase);
                    assert_eq!(a.starts[0], 0);
                    assert!(
                        a.starts
                            .windows(2)
                            .all(|w| w[0] < w[1] && w[1] <= w[0] + a.len)
                    );
                    assert_eq!(a.starts.last().unwrap() + a.len, n.max(a.len));
                    if phase > 0 && a.starts.len() > 1 {
                        assert_eq!(a.starts[1], phase.min(n - a.len), "n {n} p {p}");
                    }
                }
            }
        }
    }

    /// `covering` spans exactly lo..hi (or one patch where that is shorter), with the fewest
    /// patches at the nominal stride: the band 18..83 of 100 layers takes 3 patches of 32.
    #[test]
    fn covering_lattice_spans_the_range_with_the_fewest_patches() {
        let a = Axis::covering(100, 32, 18, 83);
        assert_eq!(a.starts, vec![18, 42, 51]);
        for (n, p, lo, hi) in [
            (100, 32, 0, 100),
            (100, 32, 90, 95),
            (60, 16, 5, 59),
            (20, 32, 3, 9),
        ] {
            let a = Axis::covering(n, p, lo, hi);
            let first = a.starts[0];
            let last = a.starts.last().unwrap() + a.len;
            assert!(
                first <= lo && last >= hi.min(n) && last <= n,
                "{n} {p} {lo} {hi}: {a:?}"
            );
            assert!(
                a.starts
                    .windows(2)
                    .all(|w| w[0] < w[1] && w[1] <= w[0] + a.stride())
            );
            let want = (hi.min(n).max(first + a.len) - first - a.len).div_ceil(a.stride()) + 1;
            assert_eq!(a.starts.len(), want, "{n} {p} {lo} {hi}");
        }
        assert_eq!(Axis::covering(100, 32, 0, 100), Axis::new(100, 32));
    }

    #[test]
    fn lattice_covers_and_ends_at_the_edge() {
        for n in 1..200 {
            for p in [1, 5, 16, 32, 45] {
                let a = Axis::new(n, p);
                assert_eq!(a.starts[0], 0);
                assert_eq!(*a.starts.last().unwrap() + a.len, n, "n {n} p {p}");
                for w in a.starts.windows(2) {
                    assert!(w[1] > w[0] && w[1] - w[0] <= a.len - a.overlap);
                }
            }
        }
        let a = Axis::new(100, 45);
        assert_eq!((a.overlap, a.starts.clone()), (11, vec![0, 34, 55]));
    }

    #[test]
    fn weights_are_a_partition_of_unity_at_the_nominal_stride() {
        let a = Axis::new(200, 32);
        let mut sum = vec![0f64; a.n];
        for &s in &a.starts[..a.starts.len() - 2] {
            for (t, w) in a.weights(s).iter().enumerate() {
                assert!(*w > 0.0);
                sum[s + t] += *w as f64;
            }
        }
        // Away from the shifted last patches every cell sums to 1.
        let end = a.starts[a.starts.len() - 3] + a.len - a.overlap;
        for (t, v) in sum.iter().enumerate().take(end) {
            assert!((v - 1.0).abs() < 1e-6, "cell {t}: {v}");
        }
        // Hard cores tile the same stretch exactly once.
        let mut cover = vec![0u32; a.n];
        for &s in &a.starts[..a.starts.len() - 2] {
            for (t, w) in a.hard_weights(s).iter().enumerate() {
                cover[s + t] += *w as u32;
            }
        }
        assert!(cover[..end].iter().all(|&c| c == 1));
    }
}
