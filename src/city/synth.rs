//! Synthetic cities: `geowind city synth`.
//!
//! A city is laid out in continuous coordinates (metres, city frame of DESIGN.md §1) as street
//! blocks (convex polygons), each block is filled with building footprints (oriented rectangles,
//! L-shapes, courtyard rings), and the footprints are rasterized by cell-centre coverage, the
//! tallest footprint winning where they overlap. Open corridors (a river, wide avenues, main
//! streets) drop the footprints centred in them and are cleared afterwards.
//!
//! Determinism: the same inputs give byte-identical output on every platform. All randomness
//! comes from one ChaCha8 stream, and the transcendental functions used on random numbers are
//! evaluated with the series in [`dmath`] (only +, −, ×, ÷ and √, which IEEE 754 rounds exactly)
//! because the platform's libm may differ in the last bit.

use crate::city::HeightMap;
pub use crate::city::footprint::{Building, P, rasterize};
use crate::error::{Error, Result};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

/// Bump whenever the output for a given (style, size, seed, cell) changes.
pub const GENERATOR_VERSION: u32 = 1;
/// Tallest building generated, metres (the model domain reaches 150 m).
pub const HEIGHT_CAP: f64 = 120.0;
/// Smallest and largest accepted side length, metres.
pub const MIN_SIDE_M: f64 = 40.0;
pub const MAX_SIDE_M: f64 = 25_000.0;
/// Accepted horizontal cell sizes, metres.
pub const MIN_CELL_M: f64 = 0.5;
pub const MAX_CELL_M: f64 = 20.0;
/// Largest accepted grid (cells), about 400 MB of float32.
pub const MAX_CELLS: u64 = 100_000_000;

/// The urban styles `geowind city synth` can generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Style {
    /// Mid-rise perimeter blocks with courtyards on an oblique street grid, avenues, parks (λp ≈ 0.4, heights ≈ 15–30 m).
    MidriseGrid,
    /// Downtown: podiums, towers to 120 m and block-filling buildings on a tight grid (λp ≈ 0.45, median ≈ 35 m).
    DenseHighrise,
    /// Detached houses along gently curving streets, some apartments, shops and parks (λp ≈ 0.2, 5–12 m).
    Suburban,
    /// Old town: irregular blocks of varying orientation, narrow lanes, curved branching main streets, a central square (λp ≈ 0.45, 10–30 m).
    Irregular,
    /// Districts of the other styles with different grid angles, crossed by a river or a wide avenue.
    Mixed,
}

impl Style {
    pub const ALL: [Style; 5] = [
        Style::MidriseGrid,
        Style::DenseHighrise,
        Style::Suburban,
        Style::Irregular,
        Style::Mixed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Style::MidriseGrid => "midrise-grid",
            Style::DenseHighrise => "dense-highrise",
            Style::Suburban => "suburban",
            Style::Irregular => "irregular",
            Style::Mixed => "mixed",
        }
    }

    /// Parse a style name (as on the command line).
    pub fn from_name(s: &str) -> Result<Style> {
        Style::ALL
            .into_iter()
            .find(|st| st.name() == s)
            .ok_or_else(|| {
                Error::bad_arg(
                    "--style",
                    format!("'{s}' is not a known style"),
                    format!("use one of: {}", Style::ALL.map(|s| s.name()).join(", ")),
                )
            })
    }
}

/// Validated inputs of one synthetic city.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthParams {
    pub style: Style,
    pub nx: usize,
    pub ny: usize,
    pub cell: f64,
    pub seed: u64,
}

impl SynthParams {
    /// Validate user input. `size` is "X" or "X,Y" in metres. Sizes that are not whole
    /// multiples of `cell` are rounded to the nearest whole number of cells; the returned notes
    /// say so.
    pub fn new(
        style: Style,
        size: &str,
        cell: f64,
        seed: u64,
    ) -> Result<(SynthParams, Vec<String>)> {
        if !(cell.is_finite() && (MIN_CELL_M..=MAX_CELL_M).contains(&cell)) {
            return Err(Error::bad_arg(
                "--cell",
                format!(
                    "{cell} m is not a usable cell size (allowed {MIN_CELL_M} to {MAX_CELL_M} m)"
                ),
                "give the horizontal cell size in metres, e.g. --cell 4 (the default)",
            ));
        }
        let (sx, sy) = parse_size(size)?;
        let mut notes = Vec::new();
        let mut cells = |s: f64, axis: &str| -> usize {
            let n = (s / cell).round().max(1.0) as usize;
            let got = n as f64 * cell;
            if (got - s).abs() > 1e-9 * s.max(1.0) {
                // Shown to the millimetre: n·cell is often not exact in binary.
                let shown = (got * 1000.0).round() / 1000.0;
                notes.push(format!(
                    "--size: {axis} = {s} m is not a whole number of {cell} m cells; using {shown} m ({n} cells)"
                ));
            }
            n
        };
        let nx = cells(sx, "x");
        let ny = cells(sy, "y");
        if nx < 8 || ny < 8 {
            return Err(Error::bad_arg(
                "--size",
                format!("{sx} m × {sy} m is fewer than 8 cells of {cell} m along a side"),
                "make the city larger or the cells smaller",
            ));
        }
        let n = nx as u64 * ny as u64;
        if n > MAX_CELLS {
            return Err(Error::bad_arg(
                "--size",
                format!("{nx} × {ny} = {n} cells is more than the {MAX_CELLS} cells synth makes"),
                "make the city smaller or the cells coarser (e.g. --cell 4)",
            ));
        }
        Ok((
            SynthParams {
                style,
                nx,
                ny,
                cell,
                seed,
            },
            notes,
        ))
    }

    pub fn extent(&self) -> [f64; 2] {
        [self.nx as f64 * self.cell, self.ny as f64 * self.cell]
    }

    /// Rough peak memory of [`generate`], bytes: the grid, the corridor mask and the
    /// statistics' copy of the grid (12 bytes a cell) plus footprints (measured: about one per
    /// 200 m² of plan in the densest style, under 250 bytes each).
    pub fn memory_estimate(&self) -> u64 {
        let cells = self.nx as u64 * self.ny as u64;
        let [w, h] = self.extent();
        let footprints = ((w + 2.0 * MARGIN) * (h + 2.0 * MARGIN) / 200.0) as u64;
        cells * 12 + footprints * 250
    }
}

fn parse_size(s: &str) -> Result<(f64, f64)> {
    let bad = |problem: String| {
        Error::bad_arg(
            "--size",
            problem,
            "give the city size in metres as X or X,Y (east × north), e.g. --size 1200 or --size 1200,800",
        )
    };
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.is_empty() || parts.len() > 2 {
        return Err(bad(format!("'{s}' is not X or X,Y")));
    }
    let mut v = Vec::new();
    for p in &parts {
        let x: f64 = p
            .strip_suffix('m')
            .unwrap_or(p)
            .trim()
            .parse()
            .map_err(|_| bad(format!("'{p}' is not a number of metres")))?;
        if !x.is_finite() || x <= 0.0 {
            return Err(bad(format!("{p} is not a positive length")));
        }
        if x < MIN_SIDE_M {
            return Err(bad(format!(
                "{x} m is smaller than the {MIN_SIDE_M} m minimum side"
            )));
        }
        if x > MAX_SIDE_M {
            return Err(bad(format!(
                "{x} m is larger than the {MAX_SIDE_M} m maximum side"
            )));
        }
        v.push(x);
    }
    Ok((v[0], *v.last().unwrap()))
}

/// Generate the height map (and the number of building footprints placed).
pub fn generate(p: &SynthParams) -> Result<(HeightMap, usize)> {
    crate::memory::ensure_fits(
        "the synthetic city",
        p.memory_estimate(),
        "make the city smaller or the cells coarser (--size, --cell)",
    )?;
    let [w, h] = p.extent();
    let mut g = Gen::new(p.seed, p.style, w, h);
    g.city();
    g.drop_in_parks();
    // Footprints wholly in the margin beyond the edge do not count.
    g.buildings.retain(|b| {
        let [x0, x1, y0, y1] = poly_bbox(&b.rings[0]);
        x1 > 0.0 && x0 < w && y1 > 0.0 && y0 < h
    });
    // Corridors: footprints centred in one are left out, the rest are cut at its edge.
    let mut open = HeightMap::new(p.nx, p.ny, p.cell, p.cell);
    for c in &g.corridors {
        mark_corridor(&mut open, c, 1.0);
    }
    g.buildings.retain(|b| {
        let c = centroid(&b.rings[0]);
        let (i, j) = ((c[0] / p.cell).floor(), (c[1] / p.cell).floor());
        !(i >= 0.0
            && j >= 0.0
            && (i as usize) < p.nx
            && (j as usize) < p.ny
            && open.at(j as usize, i as usize) > 0.0)
    });
    let mut hm = HeightMap::new(p.nx, p.ny, p.cell, p.cell);
    rasterize(&g.buildings, &mut hm);
    for (h, &o) in hm.heights.iter_mut().zip(&open.heights) {
        if o > 0.0 {
            *h = 0.0;
        }
    }
    Ok((hm, g.buildings.len()))
}

/// Sidecar metadata describing how a city was made.
pub fn sidecar_extra(
    p: &SynthParams,
    buildings: usize,
) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    let [w, h] = p.extent();
    m.insert("generator".into(), "geowind city synth".into());
    m.insert("generator_version".into(), GENERATOR_VERSION.into());
    m.insert("style".into(), p.style.name().into());
    m.insert("seed".into(), p.seed.into());
    m.insert("size".into(), serde_json::json!([w, h]));
    m.insert("cell".into(), p.cell.into());
    m.insert("buildings".into(), buildings.into());
    m
}

// ---------------------------------------------------------------------------------------------
// Deterministic math.

/// exp, ln, sin, cos from basic IEEE operations only, so random draws are bit-identical on every
/// platform (libm implementations differ in the last place).
pub mod dmath {
    use std::f64::consts::{LN_2, SQRT_2, TAU};

    pub fn exp(x: f64) -> f64 {
        if x < -700.0 {
            return 0.0;
        }
        if x > 700.0 {
            return f64::INFINITY;
        }
        let k = (x / LN_2).round();
        let r = x - k * LN_2;
        let (mut term, mut sum) = (1.0, 1.0);
        for n in 1..=18 {
            term *= r / n as f64;
            sum += term;
        }
        sum * f64::from_bits(((k as i64 + 1023) as u64) << 52)
    }

    /// Natural log of a positive normal number (non-positive input gives −∞).
    pub fn ln(x: f64) -> f64 {
        if x <= 0.0 || !x.is_normal() {
            return f64::NEG_INFINITY;
        }
        let bits = x.to_bits();
        let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
        let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | (1023u64 << 52));
        if m > SQRT_2 {
            m /= 2.0;
            e += 1;
        }
        // ln m = 2 atanh(s), |s| ≤ 0.172.
        let s = (m - 1.0) / (m + 1.0);
        let s2 = s * s;
        let (mut term, mut sum) = (s, 0.0);
        for n in 0..16 {
            sum += term / (2 * n + 1) as f64;
            term *= s2;
        }
        2.0 * sum + e as f64 * LN_2
    }

    pub fn sin(x: f64) -> f64 {
        let r = x - (x / TAU).round() * TAU;
        let (mut term, mut sum) = (r, r);
        for n in 1..=16 {
            term *= -r * r / ((2 * n) * (2 * n + 1)) as f64;
            sum += term;
        }
        sum
    }

    pub fn cos(x: f64) -> f64 {
        let r = x - (x / TAU).round() * TAU;
        let (mut term, mut sum) = (1.0, 1.0);
        for n in 1..=16 {
            term *= -r * r / ((2 * n - 1) * (2 * n)) as f64;
            sum += term;
        }
        sum
    }
}

struct Rnd(ChaCha8Rng);

impl Rnd {
    fn f(&mut self) -> f64 {
        self.0.r#gen::<f64>()
    }
    fn u(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f()
    }
    fn chance(&mut self, p: f64) -> bool {
        self.f() < p
    }
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.f();
        let u2 = self.f();
        (-2.0 * dmath::ln(u1)).sqrt() * dmath::cos(TAU * u2)
    }
    fn lognormal(&mut self, median: f64, sigma: f64) -> f64 {
        median * dmath::exp(sigma * self.normal())
    }
    /// Pareto with scale `xm` and shape `alpha`, truncated to at most `cap` (inverse CDF, so no
    /// pile-up at the cap).
    fn pareto(&mut self, xm: f64, alpha: f64, cap: f64) -> f64 {
        let tail = dmath::exp(alpha * dmath::ln(xm / cap));
        let q = 1.0 - self.f() * (1.0 - tail);
        xm * dmath::exp(-dmath::ln(q) / alpha)
    }
    /// Index drawn with the given relative weights.
    fn pick(&mut self, weights: &[f64]) -> usize {
        let total: f64 = weights.iter().sum();
        let mut r = self.f() * total;
        for (k, &w) in weights.iter().enumerate() {
            if r < w {
                return k;
            }
            r -= w;
        }
        weights.len() - 1
    }
    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
}

/// A uniform number in [0, 1) from a hash of (salt, a, b): a random value shared by both sides
/// of a street without storing it.
fn hash01(salt: u64, a: u64, b: u64) -> f64 {
    let mut z =
        salt ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

fn round_h(h: f64, lo: f64, hi: f64) -> f32 {
    ((h.clamp(lo, hi.min(HEIGHT_CAP)) * 2.0).round() / 2.0) as f32
}

// ---------------------------------------------------------------------------------------------
// Geometry.

fn add(a: P, b: P) -> P {
    [a[0] + b[0], a[1] + b[1]]
}
fn sub(a: P, b: P) -> P {
    [a[0] - b[0], a[1] - b[1]]
}
fn mul(a: P, s: f64) -> P {
    [a[0] * s, a[1] * s]
}
fn dot(a: P, b: P) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn cross(a: P, b: P) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
fn norm(a: P) -> f64 {
    dot(a, a).sqrt()
}
fn unit(a: P) -> P {
    let n = norm(a);
    if n > 0.0 { mul(a, 1.0 / n) } else { [1.0, 0.0] }
}
/// Left normal: inward for the edges of a counter-clockwise polygon.
fn left(a: P) -> P {
    [-a[1], a[0]]
}
fn dir(angle: f64) -> P {
    [dmath::cos(angle), dmath::sin(angle)]
}

/// Signed area (positive for counter-clockwise rings).
pub fn area(poly: &[P]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|k| cross(poly[k], poly[(k + 1) % n]))
        .sum::<f64>()
        / 2.0
}

fn centroid(poly: &[P]) -> P {
    let n = poly.len();
    let a = area(poly);
    if a.abs() < 1e-9 {
        let s = poly.iter().fold([0.0, 0.0], |s, &p| add(s, p));
        return mul(s, 1.0 / n.max(1) as f64);
    }
    let (mut cx, mut cy) = (0.0, 0.0);
    for k in 0..n {
        let (p, q) = (poly[k], poly[(k + 1) % n]);
        let c = cross(p, q);
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    [cx / (6.0 * a), cy / (6.0 * a)]
}

/// Keep the part of `poly` where n·x ≥ c (Sutherland–Hodgman against one half-plane).
fn clip(poly: &[P], n: P, c: f64) -> Vec<P> {
    let mut out = Vec::with_capacity(poly.len() + 1);
    let len = poly.len();
    for k in 0..len {
        let (p, q) = (poly[k], poly[(k + 1) % len]);
        let (dp, dq) = (dot(n, p) - c, dot(n, q) - c);
        if dp >= 0.0 {
            out.push(p);
        }
        if (dp >= 0.0) != (dq >= 0.0) {
            let t = dp / (dp - dq);
            out.push(add(p, mul(sub(q, p), t)));
        }
    }
    out
}

/// Intersection of `poly` with the convex counter-clockwise polygon `region`.
fn clip_convex(poly: &[P], region: &[P]) -> Vec<P> {
    let mut out = poly.to_vec();
    let n = region.len();
    for k in 0..n {
        if out.len() < 3 {
            return Vec::new();
        }
        let (a, b) = (region[k], region[(k + 1) % n]);
        let e = sub(b, a);
        if norm(e) < 1e-9 {
            continue;
        }
        let nn = left(unit(e));
        out = clip(&out, nn, dot(nn, a));
    }
    if out.len() < 3 { Vec::new() } else { out }
}

/// The convex counter-clockwise polygon shrunk by `d` metres (every edge moved inward), or
/// None if nothing of useful size is left.
fn inset(poly: &[P], d: f64) -> Option<Vec<P>> {
    let mut out = poly.to_vec();
    let n = poly.len();
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        let e = sub(b, a);
        if norm(e) < 1e-9 {
            continue;
        }
        let nn = left(unit(e));
        out = clip(&out, nn, dot(nn, a) + d);
        if out.len() < 3 {
            return None;
        }
    }
    let out = dedup(out);
    (out.len() >= 3 && area(&out) > 4.0).then_some(out)
}

/// Drop vertices closer than 0.5 m to their predecessor (clipping leaves near-duplicates).
fn dedup(poly: Vec<P>) -> Vec<P> {
    let mut out: Vec<P> = Vec::with_capacity(poly.len());
    for p in poly {
        if out.last().is_none_or(|&q| norm(sub(p, q)) > 0.5) {
            out.push(p);
        }
    }
    while out.len() > 1 && norm(sub(out[0], *out.last().unwrap())) <= 0.5 {
        out.pop();
    }
    out
}

/// Unit direction of the longest edge.
fn longest_edge_dir(poly: &[P]) -> P {
    let n = poly.len();
    let mut best = ([1.0, 0.0], 0.0);
    for k in 0..n {
        let e = sub(poly[(k + 1) % n], poly[k]);
        if norm(e) > best.1 {
            best = (unit(e), norm(e));
        }
    }
    best.0
}

/// Map local coordinates (along `u`, along left(`u`)) from `origin` to the city frame.
fn local(origin: P, u: P, pts: &[(f64, f64)]) -> Vec<P> {
    let v = left(u);
    pts.iter()
        .map(|&(a, b)| add(origin, add(mul(u, a), mul(v, b))))
        .collect()
}

/// Oriented rectangle centred at `c` with half-sizes `a` (along `u`) and `b`.
fn rect(c: P, u: P, a: f64, b: f64) -> Vec<P> {
    local(c, u, &[(-a, -b), (a, -b), (a, b), (-a, b)])
}

/// Half extents of the projection of `poly` on `u` and on left(`u`), around `c`.
fn extents(poly: &[P], c: P, u: P) -> (f64, f64, f64, f64) {
    let v = left(u);
    let mut e = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &p in poly {
        let d = sub(p, c);
        let (a, b) = (dot(d, u), dot(d, v));
        e = (e.0.min(a), e.1.max(a), e.2.min(b), e.3.max(b));
    }
    e
}

/// An open band (river, avenue, main street) along a polyline, or a round square for a
/// single point.
#[derive(Debug, Clone)]
struct Corridor {
    pts: Vec<P>,
    half_width: f64,
}

fn dist_to_segment(p: P, a: P, b: P) -> f64 {
    let e = sub(b, a);
    let l2 = dot(e, e);
    let t = if l2 > 0.0 {
        (dot(sub(p, a), e) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(sub(p, add(a, mul(e, t))))
}

/// Set every cell whose centre lies in the corridor to `value`.
fn mark_corridor(hm: &mut HeightMap, c: &Corridor, value: f32) {
    let segs: Vec<(P, P)> = if c.pts.len() == 1 {
        vec![(c.pts[0], c.pts[0])]
    } else {
        c.pts.windows(2).map(|w| (w[0], w[1])).collect()
    };
    let hw = c.half_width;
    for (a, b) in segs {
        let i0 = ((a[0].min(b[0]) - hw - hm.origin[0]) / hm.dx)
            .floor()
            .max(0.0) as usize;
        let i1 = ((a[0].max(b[0]) + hw - hm.origin[0]) / hm.dx)
            .ceil()
            .max(0.0) as usize;
        let j0 = ((a[1].min(b[1]) - hw - hm.origin[1]) / hm.dy)
            .floor()
            .max(0.0) as usize;
        let j1 = ((a[1].max(b[1]) + hw - hm.origin[1]) / hm.dy)
            .ceil()
            .max(0.0) as usize;
        for j in j0..j1.min(hm.ny) {
            for i in i0..i1.min(hm.nx) {
                let p = [
                    hm.origin[0] + (i as f64 + 0.5) * hm.dx,
                    hm.origin[1] + (j as f64 + 0.5) * hm.dy,
                ];
                if dist_to_segment(p, a, b) <= hw {
                    hm.heights[j * hm.nx + i] = value;
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Layout.

struct District {
    /// Convex, counter-clockwise, already shrunk by half the border road.
    region: Vec<P>,
    /// Never `Mixed`.
    style: Style,
    angle: f64,
}

struct Gen {
    rng: Rnd,
    style: Style,
    w: f64,
    h: f64,
    salt: u64,
    buildings: Vec<Building>,
    corridors: Vec<Corridor>,
    /// Convex open spaces: footprints centred inside are dropped.
    parks: Vec<Vec<P>>,
}

/// Margin generated beyond the domain so blocks at the edge are complete, metres.
const MARGIN: f64 = 60.0;

fn bbox_poly(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<P> {
    vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
}

impl Gen {
    fn new(seed: u64, style: Style, w: f64, h: f64) -> Self {
        let mut rng = Rnd(ChaCha8Rng::seed_from_u64(seed));
        let salt = rng.next_u64();
        Gen {
            rng,
            style,
            w,
            h,
            salt,
            buildings: Vec::new(),
            corridors: Vec::new(),
            parks: Vec::new(),
        }
    }

    /// Leave out footprints centred in a park (parks are looked up through a coarse grid so
    /// huge cities stay fast).
    fn drop_in_parks(&mut self) {
        if self.parks.is_empty() {
            return;
        }
        const CELL: f64 = 500.0;
        let (kx, ky) = (
            ((self.w + 2.0 * MARGIN) / CELL).ceil() as usize + 1,
            ((self.h + 2.0 * MARGIN) / CELL).ceil() as usize + 1,
        );
        let key = |x: f64, y: f64| {
            let i = ((x + MARGIN) / CELL).floor().clamp(0.0, kx as f64 - 1.0) as usize;
            let j = ((y + MARGIN) / CELL).floor().clamp(0.0, ky as f64 - 1.0) as usize;
            j * kx + i
        };
        let mut grid: Vec<Vec<usize>> = vec![Vec::new(); kx * ky];
        for (n, p) in self.parks.iter().enumerate() {
            let [x0, x1, y0, y1] = poly_bbox(p);
            let (a, b) = (key(x0, y0), key(x1, y1));
            for j in a / kx..=b / kx {
                for i in a % kx..=b % kx {
                    grid[j * kx + i].push(n);
                }
            }
        }
        let parks = std::mem::take(&mut self.parks);
        self.buildings.retain(|b| {
            let c = centroid(&b.rings[0]);
            !grid[key(c[0], c[1])]
                .iter()
                .any(|&n| inside_convex(&parks[n], c))
        });
    }

    fn bounds(&self) -> Vec<P> {
        bbox_poly(-MARGIN, -MARGIN, self.w + MARGIN, self.h + MARGIN)
    }

    /// A grid angle in (0°, 90°) at least 8° away from the axes, so grids are never axis-aligned.
    fn oblique_angle(&mut self) -> f64 {
        self.rng.u(8.0, 82.0).to_radians()
    }

    /// An oblique angle differing from `from` by at least 15° (modulo 90°).
    fn other_angle(&mut self, from: f64) -> f64 {
        let mut a = self.oblique_angle();
        for _ in 0..32 {
            let d = (a - from).rem_euclid(PI / 2.0);
            if d.min(PI / 2.0 - d) >= 15f64.to_radians() {
                break;
            }
            a = self.oblique_angle();
        }
        a
    }

    fn push(&mut self, ring: Vec<P>, height: f32) {
        if ring.len() >= 3 && area(&ring).abs() > 8.0 {
            self.buildings.push(Building {
                rings: vec![ring],
                height,
            });
        }
    }

    fn city(&mut self) {
        match self.style {
            Style::Mixed => self.mixed(),
            s => {
                let districts = self.single_style_districts(s);
                for d in &districts {
                    self.district(d);
                }
                if s == Style::Irregular {
                    self.old_town_streets();
                }
            }
        }
    }

    /// Split `bounds` among `sites` (Voronoi cells), each shrunk by `border` for the road
    /// between districts.
    fn partition(&self, sites: &[P], border: f64) -> Vec<Vec<P>> {
        let b = self.bounds();
        sites
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let mut poly = b.clone();
                for (j, &t) in sites.iter().enumerate() {
                    if i != j && poly.len() >= 3 {
                        let n = unit(sub(s, t));
                        poly = clip(&poly, n, dot(n, mul(add(s, t), 0.5)) + border);
                    }
                }
                poly
            })
            .collect()
    }

    /// District sites on a jittered grid of about `spacing` metres, at least `min_k` a side
    /// where a side is 500 m or more.
    fn district_sites(&mut self, spacing: f64, min_k: usize) -> Vec<P> {
        let k = |side: f64| {
            let n = (side / spacing).round().max(1.0) as usize;
            if side >= 500.0 { n.max(min_k) } else { n }
        };
        let (kx, ky) = (k(self.w), k(self.h));
        let (cx, cy) = (self.w / kx as f64, self.h / ky as f64);
        let mut sites = Vec::new();
        for j in 0..ky {
            for i in 0..kx {
                sites.push([
                    (i as f64 + self.rng.u(0.25, 0.75)) * cx,
                    (j as f64 + self.rng.u(0.25, 0.75)) * cy,
                ]);
            }
        }
        sites
    }

    fn single_style_districts(&mut self, s: Style) -> Vec<District> {
        let whole = |g: &mut Gen, angle: f64| District {
            region: g.bounds(),
            style: s,
            angle,
        };
        match s {
            Style::MidriseGrid if self.w.min(self.h) >= 700.0 && self.rng.chance(0.6) => {
                // Two neighbourhoods with different grid angles, an avenue between them.
                let a0 = self.oblique_angle();
                let a1 = self.other_angle(a0);
                let c = [self.w / 2.0, self.h / 2.0];
                let t = dir(self.rng.u(0.0, TAU));
                let off = self.rng.u(0.15, 0.3) * self.w.min(self.h);
                let sites = [add(c, mul(t, off)), sub(c, mul(t, off))];
                let border = self.rng.u(10.0, 16.0);
                let regions = self.partition(&sites, border);
                regions
                    .into_iter()
                    .zip([a0, a1])
                    .map(|(region, angle)| District {
                        region,
                        style: s,
                        angle,
                    })
                    .collect()
            }
            Style::Suburban if self.w.min(self.h) >= 500.0 => {
                let sites = self.district_sites(450.0, 1);
                let border = self.rng.u(7.0, 10.0);
                let regions = self.partition(&sites, border);
                regions
                    .into_iter()
                    .map(|region| {
                        let angle = self.oblique_angle();
                        District {
                            region,
                            style: s,
                            angle,
                        }
                    })
                    .collect()
            }
            _ => {
                let a = self.oblique_angle();
                vec![whole(self, a)]
            }
        }
    }

    fn mixed(&mut self) {
        let spacing = self.rng.u(650.0, 850.0);
        // Even a small mixed city has several districts.
        let sites = self.district_sites(spacing, 2);
        let border = self.rng.u(8.0, 12.0);
        let regions = self.partition(&sites, border);
        let c = [self.w / 2.0, self.h / 2.0];
        let rmax = norm(c);
        for (region, site) in regions.into_iter().zip(sites) {
            let r = norm(sub(site, c)) / rmax;
            // Weights for midrise, dense, suburban, irregular: downtown and old town in the
            // centre, houses at the edge.
            let w: [f64; 4] = if r < 0.3 {
                [0.2, 0.45, 0.0, 0.35]
            } else if r < 0.65 {
                [0.55, 0.15, 0.2, 0.1]
            } else {
                [0.4, 0.0, 0.6, 0.0]
            };
            let style = [
                Style::MidriseGrid,
                Style::DenseHighrise,
                Style::Suburban,
                Style::Irregular,
            ][self.rng.pick(&w)];
            let angle = self.oblique_angle();
            self.district(&District {
                region,
                style,
                angle,
            });
        }
        // Large parks: buildings whose centre falls inside are left out.
        let n_parks = (self.w * self.h / 1.5e6).round().max(1.0) as usize;
        for _ in 0..n_parks {
            let c = [self.rng.u(0.1, 0.9) * self.w, self.rng.u(0.1, 0.9) * self.h];
            let (a, b) = (self.rng.u(70.0, 170.0), self.rng.u(50.0, 120.0));
            let u = dir(self.rng.u(0.0, PI));
            self.parks.push(rect(c, u, a, b));
        }
        // Always a river or a wide avenue; sometimes both.
        let r = self.rng.f();
        if r < 0.75 {
            self.river();
        }
        if r >= 0.5 {
            self.avenue();
        }
    }

    /// A meandering polyline entering on one side and leaving on the opposite one.
    fn meander(&mut self, wiggle_deg: f64, step: f64) -> Vec<P> {
        let c = [self.w / 2.0, self.h / 2.0];
        let heading = self.rng.u(0.0, TAU);
        let through = add(
            c,
            [
                self.rng.u(-0.2, 0.2) * self.w,
                self.rng.u(-0.2, 0.2) * self.h,
            ],
        );
        let reach = norm(c) + 2.0 * MARGIN;
        // Walk both ways from a point near the centre, so the line crosses the whole city.
        let half = |g: &mut Gen, h0: f64| {
            let mut pts = vec![through];
            let mut hd = h0;
            let mut p = through;
            while norm(sub(p, c)) < reach {
                hd += g.rng.normal() * wiggle_deg.to_radians();
                // Pull back toward the main heading so it does not loop.
                hd += 0.15 * (h0 - hd);
                p = add(p, mul(dir(hd), step));
                pts.push(p);
            }
            pts
        };
        let mut a = half(self, heading + PI);
        let b = half(self, heading);
        a.reverse();
        a.extend_from_slice(&b[1..]);
        a
    }

    fn river(&mut self) {
        let pts = self.meander(12.0, 40.0);
        // Water plus embankment promenades.
        let half_width = self.rng.u(25.0, 45.0) + self.rng.u(5.0, 10.0);
        self.corridors.push(Corridor { pts, half_width });
    }

    fn avenue(&mut self) {
        let pts = self.meander(2.0, 60.0);
        let half_width = self.rng.u(20.0, 28.0);
        self.corridors.push(Corridor { pts, half_width });
    }

    /// Curved, branching main streets radiating from an old-town square.
    fn old_town_streets(&mut self) {
        let c = [
            self.w * self.rng.u(0.35, 0.65),
            self.h * self.rng.u(0.35, 0.65),
        ];
        let square = self.rng.u(22.0, 38.0);
        self.corridors.push(Corridor {
            pts: vec![c],
            half_width: square,
        });
        let n = 3 + (self.rng.f() * 3.0) as usize;
        let base = self.rng.u(0.0, TAU);
        let mut stack: Vec<(P, f64, f64)> = (0..n)
            .map(|k| {
                (
                    c,
                    base + TAU * k as f64 / n as f64 + self.rng.u(-0.3, 0.3),
                    self.rng.u(6.0, 8.5),
                )
            })
            .collect();
        let mut count = 0;
        while let Some((start, h0, hw)) = stack.pop() {
            count += 1;
            let mut pts = vec![start];
            let (mut p, mut hd) = (start, h0);
            while (-MARGIN..self.w + MARGIN).contains(&p[0])
                && (-MARGIN..self.h + MARGIN).contains(&p[1])
                && pts.len() < 200
            {
                hd += self.rng.normal() * 7f64.to_radians();
                p = add(p, mul(dir(hd), 25.0));
                pts.push(p);
                if count < 12 && pts.len() > 4 && self.rng.chance(0.03) {
                    let side = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
                    stack.push((p, hd + side * self.rng.u(0.7, 1.3), hw * 0.8));
                }
            }
            self.corridors.push(Corridor {
                pts,
                half_width: hw,
            });
        }
    }

    fn district(&mut self, d: &District) {
        let style = d.style;
        let blocks = match style {
            Style::MidriseGrid => {
                self.grid_blocks(d, (60.0, 130.0), (50.0, 95.0), (11.0, 16.0), 0.12)
            }
            Style::DenseHighrise => {
                self.grid_blocks(d, (55.0, 120.0), (50.0, 100.0), (12.0, 20.0), 0.15)
            }
            Style::Suburban => {
                let su = self.rng.u(110.0, 170.0);
                let sv = self.rng.u(50.0, 62.0);
                let c = centroid(&d.region);
                self.lattice_blocks(
                    d,
                    &[(c, d.angle, su, sv)],
                    f64::INFINITY,
                    0.08,
                    false,
                    30.0,
                    650.0,
                    |h| 10.0 + 3.0 * h,
                )
            }
            Style::Irregular => {
                let [x0, x1, y0, y1] = poly_bbox(&d.region);
                // Quarters of ~260 m, each with its own block orientation and size, centred on a
                // jittered grid so no quarter is far larger than its neighbours.
                let spacing = 260.0;
                let kx = ((x1 - x0) / spacing).ceil().max(1.0) as usize;
                let ky = ((y1 - y0) / spacing).ceil().max(1.0) as usize;
                let mut subs = Vec::new();
                for j in 0..ky {
                    for i in 0..kx {
                        let c = [
                            x0 + (i as f64 + self.rng.u(0.2, 0.8)) * spacing,
                            y0 + (j as f64 + self.rng.u(0.2, 0.8)) * spacing,
                        ];
                        let a = self.rng.u(0.0, PI / 2.0);
                        let su = self.rng.u(55.0, 80.0);
                        let sv = su * self.rng.u(0.55, 0.85);
                        subs.push((c, a, su, sv));
                    }
                }
                let reach = 1.5 * spacing;
                self.lattice_blocks(d, &subs, reach, 0.22, true, 18.0, 380.0, |h| {
                    if h < 0.8 {
                        5.0 + 4.0 * h / 0.8
                    } else {
                        10.0 + 15.0 * (h - 0.8)
                    }
                })
            }
            Style::Mixed => unreachable!("mixed districts are of the other styles"),
        };
        for b in blocks {
            let b = clip_convex(&b, &d.region);
            if b.len() < 3 || area(&b) < 150.0 {
                continue;
            }
            match style {
                Style::MidriseGrid => self.fill_midrise(&b),
                Style::DenseHighrise => self.fill_dense(&b),
                Style::Suburban => self.fill_suburban(&b),
                Style::Irregular => self.fill_irregular(&b),
                Style::Mixed => {}
            }
        }
    }

    /// Rectangular blocks between streets of an oblique grid. Each street line gets its own
    /// width, some are avenues; block lengths vary.
    fn grid_blocks(
        &mut self,
        d: &District,
        block_u: (f64, f64),
        block_v: (f64, f64),
        street: (f64, f64),
        avenue_p: f64,
    ) -> Vec<Vec<P>> {
        let c = centroid(&d.region);
        let u = dir(d.angle);
        let (u0, u1, v0, v1) = extents(&d.region, c, u);
        let lines = |g: &mut Gen, lo: f64, hi: f64, len: (f64, f64)| {
            let mut out = Vec::new();
            let mut s = lo - g.rng.u(0.0, len.1);
            while s < hi {
                let l = g.rng.u(len.0, len.1);
                out.push((s, s + l));
                let w = if g.rng.chance(avenue_p) {
                    g.rng.u(28.0, 42.0)
                } else {
                    g.rng.u(street.0, street.1)
                };
                s += l + w;
            }
            out
        };
        let us = lines(self, u0, u1, block_u);
        let vs = lines(self, v0, v1, block_v);
        let mut blocks = Vec::with_capacity(us.len() * vs.len());
        for &(b0, b1) in &vs {
            for &(a0, a1) in &us {
                blocks.push(local(c, u, &[(a0, b0), (a1, b0), (a1, b1), (a0, b1)]));
            }
        }
        blocks
    }

    /// Irregular blocks: Voronoi cells of lattice points (one rotated, stretched, jittered lattice
    /// per sub-district, bent by a smooth warp so street rows curve), each cell shrunk by half of
    /// the street width shared with each neighbour (`street(h)` for a hash h in [0, 1)).
    /// Every point of a sub-district lies within `reach` of its centre (the lattice is only laid
    /// out there, so cost stays linear in the number of sub-districts).
    #[allow(clippy::too_many_arguments)]
    fn lattice_blocks(
        &mut self,
        d: &District,
        subs: &[(P, f64, f64, f64)],
        reach: f64,
        jitter: f64,
        brick: bool,
        warp_amp: f64,
        warp_len: f64,
        street: impl Fn(f64) -> f64,
    ) -> Vec<Vec<P>> {
        let smax = subs.iter().map(|s| s.2.max(s.3)).fold(0.0, f64::max);
        let [x0, x1, y0, y1] = poly_bbox(&d.region);
        let (x0, x1, y0, y1) = (
            x0 - 2.0 * smax,
            x1 + 2.0 * smax,
            y0 - 2.0 * smax,
            y1 + 2.0 * smax,
        );
        // Warp: a few long sine waves of random direction and phase.
        let waves: Vec<(P, f64, P)> = (0..3)
            .map(|_| {
                let k = mul(
                    dir(self.rng.u(0.0, TAU)),
                    TAU / (warp_len * self.rng.u(0.7, 1.3)),
                );
                let ph = self.rng.u(0.0, TAU);
                let disp = mul(dir(self.rng.u(0.0, TAU)), warp_amp / 3.0f64.sqrt());
                (k, ph, disp)
            })
            .collect();
        let warp = |p: P| {
            waves.iter().fold(p, |q, &(k, ph, disp)| {
                add(q, mul(disp, dmath::sin(dot(k, p) + ph)))
            })
        };
        let mut sites = Vec::new();
        for (n, &(c, a, su, sv)) in subs.iter().enumerate() {
            let u = dir(a);
            let (wx0, wx1) = ((c[0] - reach).max(x0), (c[0] + reach).min(x1));
            let (wy0, wy1) = ((c[1] - reach).max(y0), (c[1] + reach).min(y1));
            if wx1 <= wx0 || wy1 <= wy0 {
                continue;
            }
            let (u0, u1, v0, v1) = extents(&bbox_poly(wx0, wy0, wx1, wy1), c, u);
            let near: Vec<P> = subs
                .iter()
                .enumerate()
                .filter(|&(m, s)| m != n && norm(sub(s.0, c)) < 2.0 * reach + 1.0)
                .map(|(_, s)| s.0)
                .collect();
            let shift = if brick { self.rng.u(0.25, 0.75) } else { 0.0 };
            let (j0, j1) = ((v0 / sv).floor() as i64, (v1 / sv).ceil() as i64);
            let (i0, i1) = ((u0 / su).floor() as i64 - 1, (u1 / su).ceil() as i64 + 1);
            for j in j0..=j1 {
                // Offset alternate rows (brick bond) so streets do not run straight through.
                let row = if j % 2 == 0 { 0.0 } else { shift * su };
                for i in i0..=i1 {
                    let lu = i as f64 * su + row + self.rng.u(-jitter, jitter) * su;
                    let lv = j as f64 * sv + self.rng.u(-jitter, jitter) * sv;
                    let p = add(c, add(mul(u, lu), mul(left(u), lv)));
                    if p[0] < wx0 || p[0] > wx1 || p[1] < wy0 || p[1] > wy1 {
                        continue;
                    }
                    // Keep the point only in its own sub-district (nearest centre).
                    let mine = norm(sub(p, c));
                    if near.iter().any(|&o| norm(sub(p, o)) < mine) {
                        continue;
                    }
                    sites.push(warp(p));
                }
            }
        }
        let salt = self.salt ^ self.rng.next_u64();
        voronoi_blocks(&sites, smax, |i, j| {
            street(hash01(salt, i.min(j) as u64, i.max(j) as u64))
        })
    }

    // -----------------------------------------------------------------------------------------
    // Block filling.

    /// Buildings along the perimeter of a block: `front` is the building line (the block shrunk
    /// by the setback); parcels of depth `depth` and frontage drawn from `frontage` follow each
    /// edge, corner parcels are L-shaped where the corner is near square, and the inside stays
    /// open as the courtyard. Blocks too small for a courtyard become one building.
    #[allow(clippy::too_many_arguments)]
    fn perimeter(
        &mut self,
        front: &[P],
        depth: f64,
        frontage: (f64, f64),
        gap_p: f64,
        corners: bool,
        height: &mut dyn FnMut(&mut Rnd) -> f32,
    ) {
        if inset(front, depth + 4.0).is_none() {
            let h = height(&mut self.rng);
            self.push(front.to_vec(), h);
            return;
        }
        let n = front.len();
        let edge = |k: usize| {
            let e = sub(front[(k + 1) % n], front[k]);
            (unit(e), norm(e))
        };
        // arm_out[k]: length taken by the corner building at vertex k along edge k;
        // arm_in[k]: along edge k-1 (ending at vertex k).
        let mut arm_out = vec![0.0; n];
        let mut arm_in = vec![0.0; n];
        if corners {
            for k in 0..n {
                let (u1, l1) = edge((k + n - 1) % n);
                let (u2, l2) = edge(k);
                let cosang = dot(mul(u1, -1.0), u2);
                if !(-0.6..=0.45).contains(&cosang) || cross(u1, u2) <= 1e-6 {
                    continue;
                }
                let (n1, n2) = (left(u1), left(u2));
                // Inner corner: where the two back lines (depth behind each front edge) meet.
                let rhs = mul(sub(n2, n1), depth);
                let det = cross(u1, mul(u2, -1.0));
                let t = cross(rhs, mul(u2, -1.0)) / det;
                let ci = add(front[k], add(mul(n1, depth), mul(u1, t)));
                let need2 = dot(sub(ci, front[k]), u2);
                let need1 = -dot(sub(ci, front[k]), u1);
                let a2 = need2.max(0.0) + self.rng.u(frontage.0, frontage.1);
                let a1 = need1.max(0.0) + self.rng.u(frontage.0, frontage.1);
                if a1 > 0.45 * l1 || a2 > 0.45 * l2 {
                    continue;
                }
                let v = front[k];
                let p1 = add(v, mul(u2, a2));
                let p5 = sub(v, mul(u1, a1));
                let ring = vec![
                    v,
                    p1,
                    add(p1, mul(n2, depth)),
                    ci,
                    add(p5, mul(n1, depth)),
                    p5,
                ];
                let h = height(&mut self.rng);
                self.push(ring, h);
                arm_out[k] = a2;
                arm_in[k] = a1;
            }
        }
        for k in 0..n {
            let (u, l) = edge(k);
            let nn = left(u);
            let mut t = arm_out[k];
            let end = l - arm_in[(k + 1) % n];
            while end - t > 3.0 {
                let mut w = self.rng.u(frontage.0, frontage.1);
                if end - t - w < frontage.0 {
                    w = end - t;
                }
                if !self.rng.chance(gap_p) {
                    let dp = depth * self.rng.u(0.8, 1.0);
                    let a = add(front[k], mul(u, t));
                    let b = add(a, mul(u, w));
                    let h = height(&mut self.rng);
                    self.push(vec![a, b, add(b, mul(nn, dp)), add(a, mul(nn, dp))], h);
                }
                t += w;
            }
        }
    }

    /// A courtyard building: a ring between the building line and `depth` behind it.
    fn courtyard(&mut self, front: &[P], depth: f64, h: f32) {
        match inset(front, depth) {
            Some(inner) if area(&inner) > 80.0 => self.buildings.push(Building {
                rings: vec![front.to_vec(), inner],
                height: h,
            }),
            _ => self.push(front.to_vec(), h),
        }
    }

    /// A rectangle of half-sizes (a, b) along the block's longest edge at `c`, kept inside
    /// `within`.
    fn block_rect(&mut self, within: &[P], c: P, a: f64, b: f64, h: f32) {
        let u = longest_edge_dir(within);
        let r = clip_convex(&rect(c, u, a, b), within);
        self.push(r, h);
    }

    fn fill_midrise(&mut self, b: &[P]) {
        let med = self.rng.lognormal(19.0, 0.22).clamp(11.0, 32.0);
        let mut parcel = move |r: &mut Rnd| round_h(med * r.lognormal(1.0, 0.15), 6.0, 45.0);
        let kind = self.rng.pick(&[0.06, 0.02, 0.10, 0.07, 0.75]);
        let s = self.rng.u(0.0, 2.0);
        let Some(front) = inset(b, s) else { return };
        match kind {
            0 | 1 => {} // park, square
            2 => {
                let d = self.rng.u(12.0, 16.0);
                let h = parcel(&mut self.rng);
                self.courtyard(&front, d, h);
            }
            3 => {
                // Parallel slab blocks (post-war row housing).
                let u = longest_edge_dir(&front);
                let nn = left(u);
                let (lo, hi) = front
                    .iter()
                    .map(|&p| dot(nn, p))
                    .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
                let depth = self.rng.u(10.0, 13.0);
                let pitch = depth + self.rng.u(14.0, 22.0);
                let h = round_h(self.rng.lognormal(16.0, 0.2), 9.0, 30.0);
                let mut o = lo + 2.0;
                while o + depth <= hi {
                    let bar = clip(&clip(&front, nn, o), mul(nn, -1.0), -(o + depth));
                    if let Some(bar) = inset(&dedup(bar), 0.0) {
                        self.push(bar, h);
                    }
                    o += pitch;
                }
            }
            _ => {
                let d = self.rng.u(16.0, 22.0);
                self.perimeter(&front, d, (9.0, 22.0), 0.05, true, &mut parcel);
                if let Some(yard) = inset(&front, d + 5.0)
                    && area(&yard) > 600.0
                    && self.rng.chance(0.5)
                {
                    // A low rear building in the courtyard.
                    let c = centroid(&yard);
                    let (a, bb) = (self.rng.u(6.0, 14.0), self.rng.u(4.0, 8.0));
                    let h = round_h(self.rng.u(4.0, 9.0), 3.0, 12.0);
                    self.block_rect(&yard, c, a, bb, h);
                }
            }
        }
        if kind >= 2 && self.rng.chance(0.03) {
            let c = centroid(&front);
            let (a, bb) = (self.rng.u(9.0, 15.0), self.rng.u(9.0, 15.0));
            let h = round_h(self.rng.pareto(40.0, 2.5, 100.0), 40.0, 100.0);
            self.block_rect(&front, c, a, bb, h);
        }
    }

    fn fill_dense(&mut self, b: &[P]) {
        let med = self.rng.lognormal(38.0, 0.28).clamp(20.0, 70.0);
        let mut parcel = move |r: &mut Rnd| round_h(med * r.lognormal(1.0, 0.18), 12.0, 90.0);
        let kind = self.rng.pick(&[0.03, 0.02, 0.32, 0.33, 0.22, 0.08]);
        let s = self.rng.u(1.0, 4.0);
        let Some(front) = inset(b, s) else { return };
        let towers = |g: &mut Gen, within: &[P], n: usize| {
            for _ in 0..n {
                let c = add(
                    centroid(within),
                    [g.rng.u(-12.0, 12.0), g.rng.u(-12.0, 12.0)],
                );
                let (a, bb) = (g.rng.u(10.0, 17.0), g.rng.u(10.0, 17.0));
                let h = round_h(g.rng.pareto(55.0, 2.0, HEIGHT_CAP), 55.0, HEIGHT_CAP);
                g.block_rect(within, c, a, bb, h);
            }
        };
        match kind {
            0 | 1 => {} // plaza, pocket park
            2 => {
                // Podium with one or two towers.
                let hp = round_h(self.rng.u(18.0, 36.0), 10.0, 40.0);
                if area(&front) > 5000.0 && self.rng.chance(0.5) {
                    let d = self.rng.u(16.0, 22.0);
                    self.courtyard(&front, d, hp);
                } else {
                    self.push(front.clone(), hp);
                }
                let n = if area(&front) > 6000.0 { 2 } else { 1 };
                if let Some(inner) = inset(&front, 3.0) {
                    towers(self, &inner, n);
                }
            }
            3 => {
                let d = self.rng.u(14.0, 20.0);
                self.perimeter(&front, d, (12.0, 30.0), 0.03, true, &mut parcel);
                if self.rng.chance(0.15)
                    && let Some(inner) = inset(&front, 2.0)
                {
                    towers(self, &inner, 1);
                }
            }
            4 => {
                let h = parcel(&mut self.rng);
                self.push(front, h);
            }
            _ => {
                let h = parcel(&mut self.rng);
                let d = self.rng.u(14.0, 20.0);
                self.courtyard(&front, d, h);
            }
        }
    }

    fn fill_suburban(&mut self, b: &[P]) {
        let kind = self.rng.pick(&[0.05, 0.04, 0.08, 0.03, 0.80]);
        match kind {
            0 => {} // park
            1 => {
                // A shop or warehouse with parking around it.
                if let Some(f) = inset(b, self.rng.u(10.0, 18.0)) {
                    let c = centroid(&f);
                    let (a, bb) = (self.rng.u(15.0, 35.0), self.rng.u(12.0, 25.0));
                    let h = round_h(self.rng.u(5.0, 9.0), 4.0, 12.0);
                    self.block_rect(&f, c, a, bb, h);
                }
            }
            2 => {
                // Apartment slabs along the street.
                if let Some(front) = inset(b, self.rng.u(5.0, 8.0)) {
                    let mut h = |r: &mut Rnd| round_h(r.lognormal(11.0, 0.15), 8.0, 16.0);
                    let d = self.rng.u(10.0, 13.0);
                    self.perimeter(&front, d, (22.0, 40.0), 0.4, false, &mut h);
                }
            }
            3 => {
                // A school: a low courtyard building.
                if let Some(f) = inset(b, self.rng.u(8.0, 12.0)) {
                    let c = centroid(&f);
                    let (a, bb) = (self.rng.u(20.0, 30.0), self.rng.u(15.0, 22.0));
                    let r = clip_convex(&rect(c, longest_edge_dir(&f), a, bb), &f);
                    let h = round_h(self.rng.u(7.0, 10.0), 5.0, 12.0);
                    if r.len() >= 3 {
                        let d = self.rng.u(9.0, 12.0);
                        self.courtyard(&r, d, h);
                    }
                }
            }
            _ => self.houses(b),
        }
    }

    /// Detached houses facing every street edge of the block, with front and side yards.
    fn houses(&mut self, b: &[P]) {
        let s = self.rng.u(3.0, 6.0);
        let Some(front) = inset(b, s) else { return };
        let n = front.len();
        for k in 0..n {
            let a = front[k];
            let e = sub(front[(k + 1) % n], a);
            let (u, l) = (unit(e), norm(e));
            let nn = left(u);
            // Leave the corner to the neighbouring edges' houses: their depth (≤ 13 m) reaches
            // 13·cot(α/2) along this edge at a corner of interior angle α.
            let corner = |v: usize| {
                let (p, q, r) = (front[(v + n - 1) % n], front[v], front[(v + 1) % n]);
                let (u1, u2) = (unit(sub(q, p)), unit(sub(r, q)));
                let (c, s) = (dot(mul(u1, -1.0), u2), cross(u1, u2).max(0.05));
                (12.0 * (1.0 + c) / s).min(30.0)
            };
            let (m0, m1) = (corner(k), corner((k + 1) % n));
            let mut t = m0 + self.rng.u(0.0, 3.0);
            loop {
                let w = self.rng.u(11.0, 16.0);
                let dp = self.rng.u(10.0, 13.5);
                if t + w > l - m1 {
                    break;
                }
                let o = add(add(a, mul(u, t)), mul(nn, self.rng.u(0.0, 2.0)));
                let h = round_h(self.rng.lognormal(7.5, 0.18), 4.5, 12.0);
                let shape: Vec<(f64, f64)> = if self.rng.chance(0.25) {
                    // L-shaped house (wing or garage).
                    let (wa, da) = (w * self.rng.u(0.4, 0.6), dp * self.rng.u(0.45, 0.6));
                    vec![(0.0, 0.0), (w, 0.0), (w, da), (wa, da), (wa, dp), (0.0, dp)]
                } else {
                    vec![(0.0, 0.0), (w, 0.0), (w, dp), (0.0, dp)]
                };
                let ring = local(o, u, &shape);
                // Narrow or odd blocks: keep houses inside the building line.
                if ring.iter().all(|&p| inside_convex(&front, p)) {
                    self.push(ring, h);
                    if self.rng.chance(0.5) {
                        // Garage or shed in the back garden.
                        let (sw, sd) = (self.rng.u(4.0, 6.5), self.rng.u(5.0, 7.0));
                        let back = dp + self.rng.u(2.0, 5.0);
                        let x = self.rng.u(0.0, w - sw);
                        let shed = local(
                            o,
                            u,
                            &[
                                (x, back),
                                (x + sw, back),
                                (x + sw, back + sd),
                                (x, back + sd),
                            ],
                        );
                        if shed.iter().all(|&p| inside_convex(&front, p)) {
                            let hs = round_h(self.rng.u(2.5, 4.0), 2.5, 4.0);
                            self.push(shed, hs);
                        }
                    }
                }
                t += w + self.rng.u(2.5, 6.0);
            }
        }
    }

    fn fill_irregular(&mut self, b: &[P]) {
        let med = self.rng.lognormal(15.0, 0.25).clamp(8.0, 26.0);
        let mut parcel = move |r: &mut Rnd| round_h(med * r.lognormal(1.0, 0.18), 5.0, 35.0);
        let kind = self.rng.pick(&[0.04, 0.03, 0.02, 0.91]);
        let s = self.rng.u(0.0, 1.0);
        let Some(front) = inset(b, s) else { return };
        match kind {
            0 | 1 => {} // square, garden
            2 => {
                // A church on its square: nave along the block, a bell tower at one end.
                let u = longest_edge_dir(&front);
                let c = centroid(&front);
                let (a, bb) = (self.rng.u(14.0, 22.0), self.rng.u(7.0, 10.0));
                let h = round_h(self.rng.u(18.0, 28.0), 12.0, 30.0);
                self.block_rect(&front, c, a, bb, h);
                let t = add(c, mul(u, a - 4.0));
                let ht = round_h(self.rng.u(35.0, 60.0), 30.0, 60.0);
                self.block_rect(&front, t, 4.0, 4.0, ht);
            }
            _ => {
                let d = self.rng.u(10.0, 15.0);
                self.perimeter(&front, d, (6.0, 13.0), 0.04, true, &mut parcel);
                if let Some(yard) = inset(&front, d + 3.0)
                    && area(&yard) > 250.0
                    && self.rng.chance(0.5)
                {
                    let c = centroid(&yard);
                    let (a, bb) = (self.rng.u(4.0, 9.0), self.rng.u(3.0, 6.0));
                    let h = round_h(self.rng.u(5.0, 10.0), 3.0, 12.0);
                    self.block_rect(&yard, c, a, bb, h);
                }
            }
        }
    }
}

fn inside_convex(poly: &[P], p: P) -> bool {
    let n = poly.len();
    (0..n).all(|k| cross(sub(poly[(k + 1) % n], poly[k]), sub(p, poly[k])) >= -1e-9)
}

fn poly_bbox(poly: &[P]) -> [f64; 4] {
    poly.iter()
        .fold([f64::MAX, f64::MIN, f64::MAX, f64::MIN], |b, p| {
            [
                b[0].min(p[0]),
                b[1].max(p[0]),
                b[2].min(p[1]),
                b[3].max(p[1]),
            ]
        })
}

/// Voronoi cells of `sites`, each shrunk by half of `width(i, j)` along its bisector with
/// neighbour j, so a street of that width separates neighbouring blocks. `spacing` is the typical
/// site distance (neighbours are searched within a few of it).
fn voronoi_blocks(sites: &[P], spacing: f64, width: impl Fn(usize, usize) -> f64) -> Vec<Vec<P>> {
    if sites.is_empty() {
        return Vec::new();
    }
    let [x0, x1, y0, y1] = poly_bbox(sites);
    let cell = spacing;
    let nbx = ((x1 - x0) / cell).floor() as usize + 1;
    let nby = ((y1 - y0) / cell).floor() as usize + 1;
    let key = |p: P| {
        (
            (((p[0] - x0) / cell) as usize).min(nbx - 1),
            (((p[1] - y0) / cell) as usize).min(nby - 1),
        )
    };
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); nbx * nby];
    for (i, &p) in sites.iter().enumerate() {
        let (bx, by) = key(p);
        buckets[by * nbx + bx].push(i);
    }
    let r = 2usize;
    let mut out = Vec::with_capacity(sites.len());
    for (i, &s) in sites.iter().enumerate() {
        let (bx, by) = key(s);
        let half = 1.6 * spacing;
        let mut poly = rect(s, [1.0, 0.0], half, half);
        'outer: for yy in by.saturating_sub(r)..=(by + r).min(nby - 1) {
            for xx in bx.saturating_sub(r)..=(bx + r).min(nbx - 1) {
                for &j in &buckets[yy * nbx + xx] {
                    if j == i {
                        continue;
                    }
                    let t = sites[j];
                    let d = sub(s, t);
                    if norm(d) < 1e-6 {
                        continue;
                    }
                    let n = unit(d);
                    poly = clip(&poly, n, dot(n, mul(add(s, t), 0.5)) + width(i, j) / 2.0);
                    if poly.len() < 3 {
                        break 'outer;
                    }
                }
            }
        }
        let poly = dedup(poly);
        if poly.len() >= 3 && area(&poly) > 50.0 {
            out.push(poly);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::stats;

    fn city(style: Style, size: &str, seed: u64) -> HeightMap {
        let (p, _) = SynthParams::new(style, size, 4.0, seed).unwrap();
        generate(&p).unwrap().0
    }

    #[test]
    fn dmath_matches_std_closely() {
        for k in -40..40 {
            let x = k as f64 * 0.37;
            assert!((dmath::sin(x) - x.sin()).abs() < 1e-12, "sin {x}");
            assert!((dmath::cos(x) - x.cos()).abs() < 1e-12, "cos {x}");
            assert!((dmath::exp(x / 4.0) - (x / 4.0).exp()).abs() < 1e-12 * (x / 4.0).exp());
            let y = (k as f64 * 0.7).exp();
            assert!((dmath::ln(y) - y.ln()).abs() < 1e-12, "ln {y}");
        }
    }

    #[test]
    fn same_seed_same_city_other_seed_other_city() {
        let a = city(Style::Mixed, "400,320", 7);
        let b = city(Style::Mixed, "400,320", 7);
        let c = city(Style::Mixed, "400,320", 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!((a.nx, a.ny), (100, 80));
    }

    fn fnv1a(h: &HeightMap) -> u64 {
        h.heights
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .fold(0xcbf2_9ce4_8422_2325, |acc, b| {
                (acc ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            })
    }

    /// Pins the exact output, so a platform that computes differently (or a change to the
    /// generator that forgot to bump GENERATOR_VERSION) is caught.
    #[test]
    fn output_is_pinned_for_this_generator_version() {
        assert_eq!(
            GENERATOR_VERSION, 1,
            "update the pinned hashes with the version"
        );
        let got = [
            fnv1a(&city(Style::MidriseGrid, "240", 1006)),
            fnv1a(&city(Style::Mixed, "400,320", 7)),
            fnv1a(&city(Style::Irregular, "300", 3)),
        ];
        assert_eq!(
            got,
            [
                0x0661_5f92_bec9_1d71,
                0x7646_2453_b5d1_e8dc,
                0x2189_d0b0_c1fb_f1b5
            ],
            "{got:#x?}"
        );
    }

    fn raster(rings: Vec<Vec<P>>) -> usize {
        let mut hm = HeightMap::new(20, 20, 4.0, 4.0);
        rasterize(
            &[Building {
                rings,
                height: 10.0,
            }],
            &mut hm,
        );
        hm.heights.iter().filter(|&&h| h > 0.0).count()
    }

    #[test]
    fn l_shape_covers_known_cells() {
        // Arms 40 m × 12 m along x and y sharing a 12 m × 12 m corner: 10·3 + 3·10 − 3·3 cells.
        let l = vec![
            [0.0, 0.0],
            [40.0, 0.0],
            [40.0, 12.0],
            [12.0, 12.0],
            [12.0, 40.0],
            [0.0, 40.0],
        ];
        assert_eq!(raster(vec![l]), 51);
    }

    #[test]
    fn courtyard_ring_covers_known_cells() {
        // 40 m square with a 16 m courtyard: cell centres 14..26 m fall in the hole, 4 × 4 of them.
        let outer = bbox_poly(0.0, 0.0, 40.0, 40.0);
        let inner = bbox_poly(12.0, 12.0, 28.0, 28.0);
        assert_eq!(raster(vec![outer, inner]), 100 - 16);
    }

    #[test]
    fn rotated_rectangle_area_is_close() {
        let r = rect([40.0, 40.0], dir(0.5), 20.0, 10.0);
        let cells = raster(vec![r]) as f64 * 16.0;
        assert!((cells - 800.0).abs() < 80.0, "{cells}");
    }

    #[test]
    fn perimeter_block_has_l_corners_and_courtyard() {
        let mut g = Gen::new(3, Style::MidriseGrid, 200.0, 200.0);
        let front = rect([100.0, 100.0], dir(0.3), 60.0, 45.0);
        let mut h = |_: &mut Rnd| 20.0;
        g.perimeter(&front, 14.0, (10.0, 20.0), 0.0, true, &mut h);
        let ls = g.buildings.iter().filter(|b| b.rings[0].len() == 6).count();
        assert_eq!(ls, 4, "one L-shaped building per square corner");
        let mut hm = HeightMap::new(50, 50, 4.0, 4.0);
        rasterize(&g.buildings, &mut hm);
        // The block centre is courtyard, the ring is built.
        assert_eq!(hm.at(25, 25), 0.0);
        let built = hm.heights.iter().filter(|&&v| v > 0.0).count() as f64 * 16.0;
        let ring = 120.0 * 90.0 - (120.0 - 28.0) * (90.0 - 28.0);
        assert!((built - ring).abs() < 0.15 * ring, "{built} vs {ring}");
    }

    /// Dominant edge orientation (mod 90°) of the footprints, from the longest edges.
    fn dominant_angle_deg(g: &Gen) -> f64 {
        let mut hist = [0.0; 90];
        for b in &g.buildings {
            let r = &b.rings[0];
            for k in 0..r.len() {
                let e = sub(r[(k + 1) % r.len()], r[k]);
                let a = e[1].atan2(e[0]).to_degrees().rem_euclid(90.0);
                hist[(a as usize).min(89)] += norm(e);
            }
        }
        hist.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0 as f64
    }

    #[test]
    fn grids_are_not_axis_aligned() {
        for seed in 0..6 {
            for style in [Style::MidriseGrid, Style::DenseHighrise] {
                let mut g = Gen::new(seed, style, 500.0, 500.0);
                g.city();
                let a = dominant_angle_deg(&g);
                assert!((5.0..=85.0).contains(&a), "{style:?} seed {seed}: {a}°");
            }
        }
    }

    #[test]
    fn plan_area_fraction_and_heights_in_documented_ranges() {
        // (style, λp range, median height range) as documented in docs/cities.md, checked
        // per seed with a margin for 800 m cities.
        let cases = [
            (Style::MidriseGrid, (0.33, 0.46), (15.0, 25.0)),
            (Style::DenseHighrise, (0.40, 0.56), (28.0, 45.0)),
            (Style::Suburban, (0.15, 0.24), (5.0, 12.0)),
            (Style::Irregular, (0.38, 0.52), (11.0, 20.0)),
            (Style::Mixed, (0.18, 0.45), (10.0, 35.0)),
        ];
        for (style, lp, med) in cases {
            for seed in [11, 12, 13] {
                let h = city(style, "800", seed);
                let s = stats::compute(&h);
                assert!(
                    (lp.0..=lp.1).contains(&s.plan_area_fraction),
                    "{style:?} seed {seed}: λp {}",
                    s.plan_area_fraction
                );
                assert!(
                    (med.0..=med.1).contains(&s.p50_height),
                    "{style:?} seed {seed}: median {}",
                    s.p50_height
                );
                assert!(
                    s.max_height <= HEIGHT_CAP,
                    "{style:?}: max {}",
                    s.max_height
                );
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_flag() {
        let e = |s: &str, c: f64| {
            SynthParams::new(Style::Suburban, s, c, 1)
                .unwrap_err()
                .to_string()
        };
        assert!(e("-5", 4.0).starts_with("--size"));
        assert!(e("0,100", 4.0).starts_with("--size"));
        assert!(e("abc", 4.0).contains("not a number"));
        assert!(e("1,2,3", 4.0).starts_with("--size"));
        assert!(e("1e9", 4.0).contains("maximum"));
        assert!(e("20000", 1.0).contains("cells"));
        assert!(e("400", 0.0).starts_with("--cell"));
        assert!(e("400", f64::NAN).starts_with("--cell"));
        assert!(
            Style::from_name("downtown")
                .unwrap_err()
                .to_string()
                .contains("midrise-grid")
        );
        let (p, notes) = SynthParams::new(Style::Suburban, "402,400", 4.0, 1).unwrap();
        assert_eq!((p.nx, p.ny), (101, 100));
        assert_eq!(notes.len(), 1, "{notes:?}");
    }
}
