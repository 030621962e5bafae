//! The mission-time prediction pipeline (docs/predict.md) on small random cities with the
//! random-weight 16³ fixture model tests/fixtures/fno/patch16: windowed features equal the
//! whole-domain features, DIR 270 takes the unrotated path, yaw covariance under exact quarter
//! turns, linearity in U, corridor = full inside the corridor, the seam metric, NaN handling in
//! the planner's field loader, and the CLI's messages for bad input.

use geowind::city::{City, HeightMap, rotate, voxel};
use geowind::features::{self, FeatureParams, N_CHANNELS, Needed, Window};
use geowind::fno::Fno;
use geowind::grid::Grid3;
use geowind::predict::{self, Corridor, Options, Prediction, Region, Taper};
use geowind::wind::Wind;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::process::Command;

const MODEL: &str = "tests/fixtures/fno/patch16";
const BAND: [f64; 2] = [10.0, 40.0];

fn random_city(seed: u64, nx: usize, ny: usize) -> HeightMap {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut h = HeightMap::new(nx, ny, 4.0, 4.0);
    for _ in 0..(nx * ny / 30) {
        let (i0, j0) = (rng.gen_range(0..nx), rng.gen_range(0..ny));
        let (w, l) = (rng.gen_range(1..6), rng.gen_range(1..6));
        let z: f32 = rng.gen_range(3.0..40.0);
        for j in j0..(j0 + l).min(ny) {
            for i in i0..(i0 + w).min(nx) {
                h.heights[j * nx + i] = z;
            }
        }
    }
    h
}

/// 30 layers (45 m) and a 40 m distance cap keep the tests small; the pipeline reads both from
/// the parameters, so the windowing margin (cap + 2 cells) shrinks with them.
fn params() -> FeatureParams {
    FeatureParams {
        top_m: 45.0,
        distance_cap_m: 40.0,
        ..FeatureParams::default()
    }
}

fn model() -> Fno {
    predict::load_model(Path::new(MODEL)).unwrap()
}

fn run(h: &HeightMap, wind: Wind, region: Region, taper: Taper) -> Prediction {
    run_on(h, wind, region, taper, None)
}

fn run_on(
    h: &HeightMap,
    wind: Wind,
    region: Region,
    taper: Taper,
    lattice: Option<predict::PatchGrid>,
) -> Prediction {
    run_model(&model(), h, wind, region, taper, lattice)
}

fn run_model(
    m: &Fno,
    h: &HeightMap,
    wind: Wind,
    region: Region,
    taper: Taper,
    lattice: Option<predict::PatchGrid>,
) -> Prediction {
    let mut o = Options::new(region);
    o.taper = taper;
    o.keep_reference = true;
    o.lattice = lattice;
    predict::predict(&City::Heights(h.clone()), &wind, m, &params(), &o).unwrap()
}

fn wind(speed: f64, dir_deg: f64) -> Wind {
    Wind { speed, dir_deg }
}

/// A random city of `dims` (nx, ny) cells rotated into the reference frame of a wind from
/// `dir`, and its whole-domain features.
fn rotated_city_features(
    seed: u64,
    dims: [usize; 2],
    dir: f64,
    p: &FeatureParams,
) -> (geowind::city::Voxels, Vec<f32>) {
    let h = random_city(seed, dims[0], dims[1]);
    let (rv, _) = features::reference_voxels(&City::Heights(h), &wind(4.0, dir), p, true).unwrap();
    let (full, _) = features::compute(&rv.voxels, p);
    (rv.voxels, full)
}

/// The columns [i_lo, i_hi) × [j_lo, j_hi) of window `w` (window indices) whose features must
/// equal the full domain's: all but `margin` cells from every side cut inside the domain
/// (`dims` = the domain's nx, ny); a side on the domain's edge keeps its cells.
fn exact_range(w: Window, dims: [usize; 2], margin: usize) -> ([usize; 2], [usize; 2]) {
    let range = |start: usize, len: usize, n: usize| {
        let lo = if start == 0 { 0 } else { margin };
        let hi = len - if start + len == n { 0 } else { margin };
        [lo, hi]
    };
    (range(w.i0, w.nx, dims[0]), range(w.j0, w.ny, dims[1]))
}

/// Window cell (k, j, i) of `data` on `wg` equals cell (k, j + j0, i + i0) of the whole-domain
/// `full` on `g`, bit for bit in every channel.
#[allow(clippy::too_many_arguments)]
fn assert_window_cell_is_full_cell(
    data: &[f32],
    wg: &Grid3,
    full: &[f32],
    g: &Grid3,
    w: Window,
    [k, j, i]: [usize; 3],
    dir: f64,
) {
    let a = &data[wg.idx(k, j, i) * N_CHANNELS..][..N_CHANNELS];
    let b = &full[g.idx(k, j + w.j0, i + w.i0) * N_CHANNELS..][..N_CHANNELS];
    for c in 0..N_CHANNELS {
        assert_eq!(
            a[c].to_bits(),
            b[c].to_bits(),
            "DIR {dir}, window {w:?}, cell ({k}, {j}, {i}), channel {c}: {} vs {}",
            a[c],
            b[c]
        );
    }
}

#[test]
fn windowed_features_equal_full_features() {
    let p = params();
    for (seed, dir) in [(1u64, 270.0), (2, 250.0), (3, 180.0)] {
        let (vox, full) = rotated_city_features(seed, [83, 67], dir, &p);
        let vox = &vox;
        let g = vox.grid;
        let margin = (p.distance_cap_m / g.dx).ceil() as usize + 2;
        // A window cut on all four sides, and one touching the domain's low corner.
        for w in [
            Window {
                i0: 17,
                j0: 11,
                nx: g.nx - 17 - 9,
                ny: g.ny - 11 - 13,
            },
            Window {
                i0: 0,
                j0: 0,
                nx: 2 * margin + 5,
                ny: 2 * margin + 3,
            },
        ] {
            let (wg, data, _) = features::compute_window(vox, w, &p).unwrap();
            assert_eq!(wg.origin[0], g.origin[0] + w.i0 as f64 * g.dx);
            let ([ilo, ihi], [jlo, jhi]) = exact_range(w, [g.nx, g.ny], margin);
            let mut compared = 0;
            for k in 0..g.nz {
                for j in jlo..jhi {
                    for i in ilo..ihi {
                        assert_window_cell_is_full_cell(&data, &wg, &full, &g, w, [k, j, i], dir);
                        compared += 1;
                    }
                }
            }
            assert!(compared > 0);
        }
    }
}

/// Features of only some cells of a window (a diagonal band and scattered short runs of
/// columns, in a range of layers, as a corridor's patches make) equal the whole-domain features
/// there bit for bit, and are 0 in the other cells; rays are walked only within the cap of the
/// needed columns.
#[test]
fn needed_column_features_equal_full_features() {
    let p = params();
    for (seed, dir) in [(5u64, 270.0), (6, 250.0), (7, 180.0), (8, 135.0)] {
        let (vox, full) = rotated_city_features(seed, [97, 71], dir, &p);
        let vox = &vox;
        let g = vox.grid;
        let margin = (p.distance_cap_m / g.dx).ceil() as usize + 2;
        for w in [
            Window {
                i0: 13,
                j0: 7,
                nx: g.nx - 13 - 5,
                ny: g.ny - 7 - 11,
            },
            Window {
                i0: 0,
                j0: 0,
                nx: g.nx,
                ny: g.ny,
            },
        ] {
            let ([ilo, ihi], [jlo, jhi]) = exact_range(w, [g.nx, g.ny], margin);
            assert!(
                ihi > ilo + 8 && jhi > jlo + 4,
                "window {w:?} too small to test"
            );
            let span = ihi - ilo;
            // Layers 2..nz−3 only: the planes below and above must come out 0.
            let layers = (2, g.nz - 3);
            let mut needed = Needed {
                rows: vec![Vec::new(); w.ny],
                layers: Some(layers),
            };
            for j in jlo..jhi {
                let t = j - jlo;
                if t % 7 == 3 {
                    continue; // a row with nothing needed
                }
                let a = ilo + (t * 3) % (span - 6);
                let mut r = vec![(a, (a + 6).min(ihi))];
                if t % 5 == 0 && a > ilo + 3 {
                    r.insert(0, (ilo, ilo + 2));
                }
                needed.rows[j] = r;
            }
            let (wg, data, _) = features::compute_window_needed(vox, w, &p, Some(&needed)).unwrap();
            let mut compared = 0;
            for k in 0..g.nz {
                for j in 0..w.ny {
                    for i in 0..w.nx {
                        let a = &data[wg.idx(k, j, i) * N_CHANNELS..][..N_CHANNELS];
                        let is_needed = needed.rows[j].iter().any(|&(s, e)| i >= s && i < e)
                            && (layers.0..layers.1).contains(&k);
                        if !is_needed {
                            assert!(a.iter().all(|&v| v == 0.0), "cell ({k}, {j}, {i}) not 0");
                            continue;
                        }
                        assert_window_cell_is_full_cell(&data, &wg, &full, &g, w, [k, j, i], dir);
                        compared += 1;
                    }
                }
            }
            assert!(compared > 0);
        }
    }
}

#[test]
fn dir_270_takes_the_unrotated_path_exactly() {
    let h = random_city(4, 40, 36);
    let p = run(&h, wind(4.0, 270.0), Region::Full, Taper::RaisedCosine);
    let r = p.reference.as_ref().unwrap();
    let vox = voxel::voxelize(&h, 1.5, 45.0).unwrap();
    assert_eq!(r.full, vox.grid);
    assert_eq!(p.grid, vox.grid);
    assert_eq!(r.offset, [0, 0]);
    // At U = U_ref the city field is the reference-frame field, bit for bit.
    for (a, b) in p.data.iter().zip(&r.data) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    assert_eq!(p.predicted_cells(), p.grid.len());
}

/// A residual model (config.base_profile) predicts the same network output plus its base
/// profile at each fluid cell's height, along the wind: at DIR 270 the city field minus the
/// plain model's is (u(z), 0, w(z)) · U/U_ref in every predicted fluid cell and 0 in buildings.
#[test]
fn residual_model_adds_its_base_profile() {
    let h = random_city(5, 40, 36);
    let plain = model();
    let mut residual = model();
    let base = geowind::fno::BaseProfile {
        dz: 3.0,
        u: (0..15).map(|k| 1.0 + 0.2 * k as f32).collect(),
        w: (0..15).map(|k| 0.01 * k as f32).collect(),
    };
    residual.config.base_profile = Some(base.clone());
    let o = Options::new(Region::Full);
    let city = City::Heights(h.clone());
    let w = wind(6.0, 270.0);
    let a = predict::predict(&city, &w, &plain, &params(), &o).unwrap();
    let b = predict::predict(&city, &w, &residual, &params(), &o).unwrap();
    let g = a.grid;
    let vox = voxel::voxelize(&h, 1.5, 45.0).unwrap();
    let mut fluid = 0;
    for k in 0..g.nz {
        let want = base.at((k as f64 + 0.5) * g.dz).map(|v| v * 1.5);
        for c in k * g.nx * g.ny..(k + 1) * g.nx * g.ny {
            for (d, &w_d) in want.iter().enumerate() {
                let diff = b.data[3 * c + d] - a.data[3 * c + d];
                let expect = if vox.solid[c] != 0 { 0.0 } else { w_d };
                assert!(
                    (diff - expect).abs() <= 1e-5,
                    "cell {c} comp {d}: {diff} vs {expect}"
                );
            }
            fluid += usize::from(vox.solid[c] == 0);
        }
    }
    assert!(fluid > g.len() / 2);
}

/// The prediction for a city turned by `q` quarter turns counter-clockwise, turned back onto
/// the original grid (index rotation by −q and the vector rotated by −q·90°).
fn unturn(p: &Prediction, q: i32, orig: &Grid3) -> Vec<f32> {
    let g = p.grid;
    let mut out = vec![f32::NAN; p.data.len()];
    for k in 0..g.nz {
        for j2 in 0..g.ny {
            for i2 in 0..g.nx {
                let (nx, ny) = (orig.nx, orig.ny);
                let (j, i) = match q.rem_euclid(4) {
                    0 => (j2, i2),
                    1 => (ny - 1 - i2, j2),
                    2 => (ny - 1 - j2, nx - 1 - i2),
                    _ => (i2, nx - 1 - j2),
                };
                let s = 3 * g.idx(k, j2, i2);
                let (u, v) = (p.data[s], p.data[s + 1]);
                // Turning a vector back by −q·90°.
                let (u0, v0) = match q.rem_euclid(4) {
                    0 => (u, v),
                    1 => (v, -u),
                    2 => (-u, -v),
                    _ => (-v, u),
                };
                let d = 3 * orig.idx(k, j, i);
                out[d] = u0;
                out[d + 1] = v0;
                out[d + 2] = p.data[s + 2];
            }
        }
    }
    out
}

/// `m`'s prediction for the wind from `dir` over `h` equals, bit for bit, its prediction over
/// `h` turned by each quarter turn with the wind turned alike, turned back.
fn assert_quarter_turns_exact(m: &Fno, h: &HeightMap, dir: f64) {
    let a = run_model(
        m,
        h,
        wind(4.0, dir),
        Region::Full,
        Taper::RaisedCosine,
        None,
    );
    for q in 1..4 {
        let hq = rotate::rotate_quarter(h, q);
        let dq = (dir - 90.0 * q as f64).rem_euclid(360.0);
        let b = run_model(
            m,
            &hq,
            wind(4.0, dq),
            Region::Full,
            Taper::RaisedCosine,
            None,
        );
        let back = unturn(&b, q, &a.grid);
        let worst = a
            .data
            .iter()
            .zip(&back)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert_eq!(
            worst, 0.0,
            "DIR {dir}, {q} quarter turn(s): max difference {worst}"
        );
    }
}

#[test]
fn yaw_covariance_is_exact_for_quarter_turns() {
    let h = random_city(5, 38, 31);
    for dir in [270.0, 180.0, 0.0, 90.0] {
        assert_quarter_turns_exact(&model(), &h, dir);
    }
}

#[test]
fn yaw_covariance_at_a_general_angle_within_interpolation_error() {
    // DIR 250 on the city and DIR 160 on the city turned by 90°: both resample the city by
    // nearest cell (different samples) and the field bilinearly, so they agree only to
    // interpolation error. Reported as the relative L2 difference over the fluid cells.
    let h = random_city(6, 48, 44);
    let a = run(&h, wind(4.0, 250.0), Region::Full, Taper::RaisedCosine);
    let hq = rotate::rotate_quarter(&h, 1);
    let b = run(&hq, wind(4.0, 160.0), Region::Full, Taper::RaisedCosine);
    let back = unturn(&b, 1, &a.grid);
    let (mut num, mut den) = (0f64, 0f64);
    for (x, y) in a.data.iter().zip(&back) {
        num += ((x - y) as f64).powi(2);
        den += (*x as f64).powi(2);
    }
    let rel = (num / den).sqrt();
    // Against the spread between two different directions, which is what a broken rotation
    // would look like.
    let c = run(&h, wind(4.0, 200.0), Region::Full, Taper::RaisedCosine);
    let (mut num2, mut den2) = (0f64, 0f64);
    for (x, y) in a.data.iter().zip(&c.data) {
        num2 += ((x - y) as f64).powi(2);
        den2 += (*x as f64).powi(2);
    }
    let rel_other = (num2 / den2).sqrt();
    eprintln!(
        "general-angle yaw covariance: relative L2 {rel:.2e}; DIR 250 vs 200: {rel_other:.3}"
    );
    assert!(rel < 0.1, "relative L2 {rel}");
    assert!(rel < 0.5 * rel_other, "{rel} vs {rel_other}");
}

#[test]
fn prediction_is_linear_in_speed() {
    let h = random_city(7, 36, 30);
    let a = run(&h, wind(4.0, 250.0), Region::Full, Taper::RaisedCosine);
    for s in [2.0, 3.0, 8.0] {
        let b = run(&h, wind(s, 250.0), Region::Full, Taper::RaisedCosine);
        for (x, y) in a.data.iter().zip(&b.data) {
            let want = x * (s / 4.0) as f32;
            assert!(
                (want - y).abs() <= 1e-6 * want.abs().max(1.0),
                "{want} vs {y}"
            );
        }
    }
}

#[test]
fn corridor_and_full_agree_inside_the_corridor() {
    let h = random_city(8, 90, 80);
    let mut phases = Vec::new();
    for dir in [270.0, 250.0, 135.0] {
        let w = wind(4.0, dir);
        let c = Corridor::new([30.0, 40.0, 20.0], [330.0, 120.0, 30.0], 0.2, BAND).unwrap();
        let cor = run(&h, w, Region::Corridor(c.clone()), Taper::RaisedCosine);
        // The corridor picks its lattice (horizontal phase, band levels); the full field on
        // that lattice must agree.
        let lattice = Some(cor.lattice.clone());
        let full = run_on(&h, w, Region::Full, Taper::RaisedCosine, lattice);
        assert!(
            cor.patches_run < full.patches_run,
            "DIR {dir}: the corridor selects fewer patches"
        );
        let g = full.grid;
        let (mut inside, mut worst) = (0usize, 0f32);
        for k in 0..g.nz {
            let z = g.centre(k, 0, 0)[2];
            if !(BAND[0]..=BAND[1]).contains(&z) {
                continue;
            }
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let p = g.centre(k, j, i);
                    if !c.polygon.contains([p[0], p[1]]) {
                        continue;
                    }
                    inside += 1;
                    let n = 3 * g.idx(k, j, i);
                    for d in 0..3 {
                        let (a, b) = (full.data[n + d], cor.data[n + d]);
                        assert!(b.is_finite(), "DIR {dir}: NaN inside the corridor");
                        worst = worst.max((a - b).abs());
                    }
                }
            }
        }
        assert!(inside > 1000);
        // Same patches, same weights, bit-identical windowed features: exactly equal.
        assert_eq!(
            worst, 0.0,
            "DIR {dir}: corridor vs full differ by {worst} m/s"
        );
        // Outside the predicted patches the corridor field is NaN in air, 0 in buildings.
        assert!(cor.predicted_cells() < full.predicted_cells());
        phases.push(cor.lattice.clone());
    }
    // Shifted lattices are exercised, not only the standard one.
    let standard = |l: &predict::PatchGrid| {
        let dims = [l.axes[0].n, l.axes[1].n, l.axes[2].n];
        predict::PatchGrid::new(dims, l.shape())
    };
    assert!(phases.iter().any(|l| l.axes[1..] != standard(l).axes[1..]));
    // Vertically only the levels that cover the dilated band run.
    assert!(phases.iter().all(|l| l.axes[0].starts[0] > 0));
}

/// A corridor whose dilated band needs one more patch level for at most one overlap of
/// layers (band 10–32 m: layers 4–24, levels at 4 and 8 of 16 with overlap 4) drops that
/// level when no roof reaches the top layers, and continues them from the layer below by the
/// power law; below the dropped level's first layer the field is the one with every level.
#[test]
fn top_layers_continue_the_layer_below_by_the_power_law() {
    let band = [10.0, 32.0];
    let mut h = random_city(12, 90, 80);
    h.heights.iter_mut().for_each(|z| *z = z.min(20.0));
    let c = Corridor::new([30.0, 40.0, 20.0], [330.0, 120.0, 20.0], 0.2, band).unwrap();
    let w = wind(4.0, 270.0);
    let predict_with = |h: &HeightMap, continue_top: bool| {
        let mut o = Options::new(Region::Corridor(c.clone()));
        o.continue_top = continue_top;
        predict::predict(&City::Heights(h.clone()), &w, &model(), &params(), &o).unwrap()
    };
    let (cont, every) = (predict_with(&h, true), predict_with(&h, false));
    assert_eq!(every.lattice.axes[0].starts, [4, 8]);
    assert_eq!(cont.lattice.axes[0].starts, [4]);
    assert_eq!(cont.patches_run * 2, every.patches_run);
    let top = cont.top_continued.expect("the top layers are continued");
    assert_eq!(top.layers, [20, 24]);
    assert_eq!(top.heights_m, [30.0, 36.0]);
    assert!(every.top_continued.is_none());
    // The same cells hold a value: every continued cell had one below it.
    assert_eq!(cont.predicted_cells(), every.predicted_cells());
    let g = cont.grid;
    let (mut continued, mut changed) = (0, 0);
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let n = 3 * g.idx(k, j, i);
                let (a, b) = (&cont.data[n..n + 3], &every.data[n..n + 3]);
                if k < 8 {
                    // Below the dropped level's first layer only the first level ever spoke.
                    for d in 0..3 {
                        assert!(a[d] == b[d] || (a[d].is_nan() && b[d].is_nan()));
                    }
                } else if (20..24).contains(&k) && a[0].is_finite() {
                    let below = &cont.data[n - 3 * g.nx * g.ny..][..3];
                    let zc = |k: usize| g.centre(k, 0, 0)[2];
                    let r = (zc(k) / zc(k - 1)).powf(geowind::wind::PROFILE_ALPHA);
                    for d in 0..3 {
                        approx::assert_relative_eq!(
                            a[d] as f64,
                            below[d] as f64 * r,
                            max_relative = 1e-6,
                            epsilon = 1e-7
                        );
                    }
                    continued += 1;
                    changed += usize::from(a != b);
                }
            }
        }
    }
    assert!(continued > 1000, "{continued} continued cells");
    assert!(
        changed > continued / 2,
        "the continuation is not the dropped level's field"
    );
    // A roof reaching the layer below the continued ones keeps the level.
    let (i, j) = (40, 20);
    h.heights[j * h.nx + i] = 30.0;
    let tower = predict_with(&h, true);
    assert!(tower.top_continued.is_none());
    assert_eq!(tower.lattice.axes[0].starts, [4, 8]);
}

/// The fixture's architecture with one more input, the fetch (km), and random weights.
fn fetch_model() -> Fno {
    let mut cfg = model().config.clone();
    cfg.in_channels = N_CHANNELS + 1;
    cfg.extra_inputs = vec![predict::fetch::FETCH_KM.into()];
    Fno::random(cfg, 11, geowind::fno::SpectralPrecision::F32)
}

#[test]
fn fetch_aware_model_turns_with_the_city_and_agrees_in_the_corridor() {
    let m = fetch_model();
    let h = random_city(5, 38, 31);
    // The fetch is measured from the city's own upwind edge, so it turns with the city:
    // quarter turns stay exact.
    for dir in [270.0, 180.0] {
        assert_quarter_turns_exact(&m, &h, dir);
    }
    // Corridor and full field on the corridor's lattice agree exactly at a general angle:
    // the windowed input carries each column's own fetch.
    let h = random_city(8, 90, 80);
    let c = Corridor::new([30.0, 40.0, 20.0], [330.0, 120.0, 30.0], 0.2, BAND).unwrap();
    let w = wind(4.0, 250.0);
    let corridor = Region::Corridor(c.clone());
    let cor = run_model(&m, &h, w, corridor, Taper::RaisedCosine, None);
    let lattice = Some(cor.lattice.clone());
    let full = run_model(&m, &h, w, Region::Full, Taper::RaisedCosine, lattice);
    let g = full.grid;
    let mut inside = 0;
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let p = g.centre(k, j, i);
                if !(BAND[0]..=BAND[1]).contains(&p[2]) || !c.polygon.contains([p[0], p[1]]) {
                    continue;
                }
                inside += 1;
                let n = 3 * g.idx(k, j, i);
                assert_eq!(
                    &full.data[n..n + 3],
                    &cor.data[n..n + 3],
                    "cell ({k}, {j}, {i})"
                );
            }
        }
    }
    assert!(inside > 1000);
}

#[test]
fn blended_field_has_no_seams() {
    // Roofs below 18 m (layer 12): a roof level is a genuine jump of the flow, and the
    // vertical patch boundaries lie at layers 12–28 here, so lower roofs keep the metric about
    // seams only (docs/predict.md).
    let mut h = random_city(9, 70, 64);
    h.heights.iter_mut().for_each(|z| *z *= 0.45);
    let mut ratios = Vec::new();
    for taper in [Taper::RaisedCosine, Taper::Hard] {
        let p = run(&h, wind(4.0, 270.0), Region::Full, taper);
        let r = p.reference.as_ref().unwrap();
        let s = predict::seam_metric(
            &r.data,
            [r.grid.nz, r.grid.ny, r.grid.nx],
            &r.patches,
            &r.solid,
        );
        eprintln!("{taper:?}: {s:?}");
        ratios.push(s.ratio);
    }
    // Blended: no boundary plane jumps more than 1.6× the planes beside it (1.49
    // measured). The hard cut (the same patch predictions without blending) shows what a seam
    // is (2.17 measured).
    assert!(ratios[0] < 1.6, "blended seam ratio {}", ratios[0]);
    assert!(
        ratios[1] > ratios[0],
        "hard cut {} vs blended {}",
        ratios[1],
        ratios[0]
    );
}

#[test]
fn blending_removes_synthetic_seams() {
    // Patches that predict a smooth field (gradient 0.01 m/s per cell) plus their own constant
    // offset of ±0.1 m/s (ten cells' worth of gradient): the hard cut shows a jump of about
    // 0.1 m/s on the hand-over planes (ratio ≈ 10); the raised-cosine blend spreads it over the
    // overlap, so each face carries at most (π/2)·0.2/L of it (L = 8-cell ramps for 32-cell
    // patches), and the ratio stays below 1.5.
    use geowind::predict::blend::Blender;
    let dims = [8, 100, 90];
    let grid = predict::PatchGrid::new(dims, [8, 32, 32]);
    let solid = vec![0u8; dims.iter().product()];
    let mut ratios = Vec::new();
    for taper in [Taper::RaisedCosine, Taper::Hard] {
        let mut b = Blender::new(dims, [0, 0]);
        for (n, p) in grid.all().into_iter().enumerate() {
            let off = if n % 2 == 0 { 0.1 } else { -0.1 };
            let s = grid.shape();
            let mut v = vec![0f32; 3 * s.iter().product::<usize>()];
            for k in 0..s[0] {
                for j in 0..s[1] {
                    for i in 0..s[2] {
                        let (jj, ii) = ((p.origin[1] + j) as f32, (p.origin[2] + i) as f32);
                        let c = 3 * ((k * s[1] + j) * s[2] + i);
                        v[c] = 0.01 * ii + off;
                        v[c + 1] = 0.01 * jj;
                        v[c + 2] = 0.0;
                    }
                }
            }
            b.add(&grid, taper, p, &v);
        }
        let f = b.finish(&solid);
        let s = predict::seam_metric(&f, dims, &grid, &solid);
        eprintln!("synthetic {taper:?}: {s:?}");
        ratios.push(s.ratio);
    }
    assert!(ratios[0] < 1.5, "blended {}", ratios[0]);
    assert!(ratios[1] > 5.0, "hard cut {}", ratios[1]);
}

#[test]
fn planner_loader_accepts_nan_only_when_marked() {
    use geowind::windfield::{GridWind, Interpolation, WindField};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npy");
    let h = random_city(10, 90, 80);
    let w = wind(4.0, 270.0);
    let c = Corridor::new([30.0, 40.0, 20.0], [330.0, 120.0, 30.0], 0.2, BAND).unwrap();
    let region = Region::Corridor(c);
    let p = run(&h, w, region.clone(), Taper::RaisedCosine);
    assert!(p.predicted_cells() < p.grid.len());
    geowind::cli::predict::save(&out, &p, &w, Path::new(MODEL), &region).unwrap();
    let f = GridWind::from_npy(&out, &p.grid, Interpolation::CatmullRom).unwrap();
    assert!(f.value([180.0, 80.0, 25.0]).iter().all(|v| v.is_finite()));
    // Without the marker the same NaNs are refused.
    let side = dir.path().join("w.json");
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    j.as_object_mut().unwrap().remove("outside_prediction");
    std::fs::write(&side, j.to_string()).unwrap();
    let e = GridWind::from_npy(&out, &p.grid, Interpolation::CatmullRom).unwrap_err();
    assert!(e.to_string().contains("NaN"), "{e}");
}

fn cli(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn cli_writes_a_field_and_explains_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let city = dir.path().join("c.npy");
    random_city(11, 60, 50)
        .save(&city, serde_json::Map::new())
        .unwrap();
    let out = dir.path().join("w.npy");
    let out_s = out.to_str().unwrap();
    let city_s = city.to_str().unwrap();
    let base = [
        "predict", "--city", city_s, "--wind", "4,250", "--model", MODEL, "--out", out_s,
    ];
    let (ok, err) = cli(&[
        &base[..],
        &["--start", "20,20,50", "--goal", "200,180,60", "--timings"],
    ]
    .concat());
    assert!(ok, "{err}");
    assert!(err.contains("FNO") && err.contains("patches"), "{err}");
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("w.json")).unwrap()).unwrap();
    assert_eq!(side["source"], "fno");
    assert_eq!(side["region"]["kind"], "corridor");
    assert_eq!(side["region"]["r"], 0.2);
    assert!(side["patches"].as_u64().unwrap() > 0);
    let hdr = geowind::io::npy::read_header(&out).unwrap();
    assert_eq!(hdr.shape, vec![100, 50, 60, 3]);

    let cases: [(&[&str], &str); 4] = [
        (&["--start", "-5,20,50", "--goal", "200,180,60"], "--start"),
        (
            &[
                "--start",
                "20,20,50",
                "--goal",
                "200,180,60",
                "--corridor",
                "0",
            ],
            "--corridor",
        ),
        (&["--full", "--start", "20,20,50"], "--full"),
        (&["--start", "20,20,50"], "--goal"),
    ];
    for (extra, flag) in cases {
        let mut args: Vec<&str> = base.to_vec();
        args.extend_from_slice(extra);
        let (ok, err) = cli(&args);
        assert!(!ok, "{extra:?} should fail");
        assert!(
            err.contains(flag) && err.contains("fix"),
            "{extra:?}: {err}"
        );
    }
    let (_, err) = cli(&[
        "predict",
        "--city",
        city_s,
        "--wind",
        "4,250",
        "--out",
        out_s,
        "--full",
        "--model",
        "no/such/model",
    ]);
    assert!(
        err.contains("no/such/model") && err.contains("train"),
        "{err}"
    );
}

#[test]
fn plan_uses_the_prediction_and_compares_methods() {
    let dir = tempfile::tempdir().unwrap();
    let city = dir.path().join("c.npy");
    let mut h = HeightMap::new(70, 60, 4.0, 4.0);
    // Two low blocks beside the route.
    for j in 10..20 {
        for i in 20..30 {
            h.heights[j * 70 + i] = 20.0;
        }
    }
    h.save(&city, serde_json::Map::new()).unwrap();
    let out = dir.path().join("plan.json");
    let saved = dir.path().join("kept").join("ours_wind.npy");
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["plan", "--city", city.to_str().unwrap(), "--wind", "4,250"])
        .args([
            "--start",
            "20,120,60",
            "--goal",
            "260,120,60",
            "--inits",
            "2",
        ])
        .args([
            "--model",
            MODEL,
            "--compare",
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--save-wind", saved.to_str().unwrap()])
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{stderr}");
    // --save-wind keeps the prediction the plan used: the file `geowind predict` writes for
    // the same mission, named in the plan of "ours".
    let alone = dir.path().join("alone.npy");
    let o2 = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args([
            "predict",
            "--city",
            city.to_str().unwrap(),
            "--wind",
            "4,250",
        ])
        .args([
            "--start",
            "20,120,60",
            "--goal",
            "260,120,60",
            "--model",
            MODEL,
        ])
        .args(["--out", alone.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    assert_eq!(
        std::fs::read(&saved).unwrap(),
        std::fs::read(&alone).unwrap()
    );
    let ours: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("plan.ours.json")).unwrap())
            .unwrap();
    assert_eq!(ours["planning_wind"]["file"], saved.to_str().unwrap());
    for m in ["ours", "profile", "agnostic"] {
        assert!(stdout.contains(m), "{stdout}");
        let p = dir.path().join(format!("plan.{m}.json"));
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(doc["method"], m);
        // Every method plans in the same corridor (r = 0.2 by default).
        assert_eq!(doc["corridor"]["vertices"].as_array().unwrap().len(), 4);
        if m == "ours" {
            assert!(doc["prediction"]["patches"].as_u64().unwrap() > 0);
        }
        if m == "profile" {
            assert_eq!(doc["profile"]["source"], "power-law");
        }
        // Every trajectory is also flown through ours' predicted wind, the comparison's
        // yardstick without --cfd; ours' own is its planning energy.
        let in_ours = doc["ours_wind_wh_per_km"].as_f64().unwrap();
        assert!(in_ours.is_finite() && in_ours > 0.0, "{m}: {in_ours}");
        if m == "ours" {
            let own = doc["wh_per_km"].as_f64().unwrap();
            assert!((in_ours - own).abs() <= 1e-6 * own, "{in_ours} vs {own}");
        }
    }
    assert!(stdout.contains("in ours'"), "{stdout}");
    // Without --save-wind (and no --png backdrop) the prediction stays in memory: the plan is
    // the same, and its document names no file (a temporary one would be gone by then).
    let lone = dir.path().join("lone.json");
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["plan", "--city", city.to_str().unwrap(), "--wind", "4,250"])
        .args(["--start", "20,120,60", "--goal", "260,120,60"])
        .args(["--inits", "2", "--model", MODEL])
        .args(["--out", lone.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lone: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&lone).unwrap()).unwrap();
    assert_eq!(lone["planning_wind"]["kind"], "ours");
    assert!(lone["planning_wind"]["file"].is_null(), "{lone}");
    assert_eq!(lone["energy_wh"], ours["energy_wh"]);
    // Its summary's time line counts the prediction it waited on, with the patches run.
    let summary = String::from_utf8_lossy(&o.stdout);
    let patches = lone["prediction"]["patches"].as_u64().unwrap();
    assert!(
        summary.contains(&format!(" s ({patches} patches), setup ")),
        "{summary}"
    );
    // A model folder with profile.json: `profile` plans with that table (speed U·u_over_uref).
    let m2 = dir.path().join("model");
    std::fs::create_dir(&m2).unwrap();
    for f in ["config.json", "weights.safetensors"] {
        std::fs::copy(Path::new(MODEL).join(f), m2.join(f)).unwrap();
    }
    std::fs::write(
        m2.join("profile.json"),
        r#"{"format":"geowind-profile/1","u_ref":4.0,"dir_ref":270.0,"z_m":[0.75,30,60,90,150],"u_over_uref":[0.1,0.6,0.8,0.9,1.0]}"#,
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(["plan", "--city", city.to_str().unwrap(), "--wind", "8,270"])
        .args([
            "--start",
            "20,120,60",
            "--goal",
            "260,120,60",
            "--inits",
            "1",
        ])
        .args([
            "--planning-wind",
            "profile",
            "--model",
            m2.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["profile"]["source"], "table");
    // At 60 m the table gives 8 · 0.8 = 6.4 m/s toward +x: airspeed = |v − (6.4, 0, 0)|.
    for n in doc["nodes"].as_array().unwrap() {
        let (p, v) = (&n["pos"], &n["vel"]);
        if (p[2].as_f64().unwrap() - 60.0).abs() < 1e-6 {
            let va = [
                v[0].as_f64().unwrap() - 6.4,
                v[1].as_f64().unwrap(),
                v[2].as_f64().unwrap(),
            ];
            let a = (va[0] * va[0] + va[1] * va[1] + va[2] * va[2]).sqrt();
            assert!((a - n["airspeed"].as_f64().unwrap()).abs() < 1e-6);
        }
    }

    // The default planning wind is ours; with no model folder the error says how to get one
    // (GEOWIND_MODEL names a missing one: otherwise the checkout's shipped model is found).
    let o = Command::new(env!("CARGO_BIN_EXE_geowind"))
        .current_dir(dir.path())
        .env("GEOWIND_MODEL", dir.path().join("data/models/default"))
        .args(["plan", "--city", city.to_str().unwrap(), "--wind", "4,250"])
        .args(["--start", "20,120,60", "--goal", "260,120,60"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("--model") && e.contains("data/models/default"),
        "{e}"
    );
}

/// Without --model, an installed binary run from any directory finds the shipped model of the
/// checkout it was built from; GEOWIND_MODEL overrides that, and a missing folder is named.
#[test]
fn default_model_is_found_from_any_directory() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let city = repo.join("data/cities/ci.npy");
    let dir = std::env::temp_dir().join(format!("gw-default-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |env: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_geowind"));
        c.current_dir(&dir).env_remove("GEOWIND_MODEL");
        if let Some(v) = env {
            c.env("GEOWIND_MODEL", v);
        }
        let o = c
            .args(["--threads", "1", "predict", "--city"])
            .arg(&city)
            .args(["--wind", "4,270", "--full", "--out", "w.npy"])
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (ok, err) = run(None);
    assert!(ok, "{err}");
    let side = std::fs::read_to_string(dir.join("w.json")).unwrap();
    assert!(side.contains("data/models/default"), "{side}");
    let fixture = repo.join(MODEL);
    let (ok, err) = run(Some(fixture.to_str().unwrap()));
    assert!(ok, "{err}");
    let side = std::fs::read_to_string(dir.join("w.json")).unwrap();
    assert!(side.contains("patch16"), "{side}");
    let (ok, err) = run(Some("/nonexistent/model"));
    assert!(
        !ok && err.contains("/nonexistent/model") && err.contains("GEOWIND_MODEL"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A full prediction at a general angle skips the patches in the empty corners of the rotated
/// city's bounding box: fewer patches, the same city field bit for bit (a cell's blend only
/// involves the patches covering it).
#[test]
fn full_prediction_skips_patches_outside_the_city_exactly() {
    // Large enough against the 16-cell patches for whole patches to fit in the corners.
    let h = random_city(11, 150, 140);
    let city = City::Heights(h);
    for dir in [250.0, 225.0, 300.0] {
        let w = wind(4.0, dir);
        let skip =
            predict::predict(&city, &w, &model(), &params(), &Options::new(Region::Full)).unwrap();
        let mut o = Options::new(Region::Full);
        o.keep_outside_patches = true;
        let all = predict::predict(&city, &w, &model(), &params(), &o).unwrap();
        assert_eq!(all.patches_run, all.patches_total);
        assert!(
            skip.patches_run < all.patches_run,
            "DIR {dir}: {} of {} patches",
            skip.patches_run,
            all.patches_run
        );
        assert_eq!(skip.data.len(), all.data.len());
        for (a, b) in skip.data.iter().zip(&all.data) {
            assert_eq!(a.to_bits(), b.to_bits(), "DIR {dir}");
        }
        assert_eq!(skip.predicted_cells(), skip.grid.len());
    }
}
