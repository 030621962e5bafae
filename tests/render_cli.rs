//! `geowind render` and `geowind plan --png` end to end on a small synthetic city: the PNGs are
//! decoded (png crate) and checked for size, building greys at known buildings, the wind colour
//! of a known field, 'no data' where the field is NaN, trajectory pixels along the path, and
//! bar areas in proportion to the values; bad inputs fail with clear messages and no image.

use geowind::city::HeightMap;
use geowind::io::{npy, sidecar::Sidecar};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn geowind(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_geowind"))
        .args(args)
        .output()
        .expect("geowind runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A decoded RGB(A) image.
struct Img {
    w: u32,
    h: u32,
    ch: usize,
    px: Vec<u8>,
}

impl Img {
    fn read(p: &Path) -> Img {
        let dec = png::Decoder::new(std::fs::File::open(p).unwrap());
        let mut r = dec.read_info().expect("a valid PNG");
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        let ch = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            c => panic!("unexpected colour type {c:?}"),
        };
        buf.truncate(info.buffer_size());
        Img {
            w: info.width,
            h: info.height,
            ch,
            px: buf,
        }
    }

    fn at(&self, x: i32, y: i32) -> [u8; 3] {
        let o = (y as usize * self.w as usize + x as usize) * self.ch;
        [self.px[o], self.px[o + 1], self.px[o + 2]]
    }

    /// Whether any pixel within `r` of (x, y) is `c`.
    fn near(&self, x: i32, y: i32, r: i32, c: [u8; 3]) -> bool {
        (-r..=r).any(|dy| (-r..=r).any(|dx| self.at(x + dx, y + dy) == c))
    }

    /// Whether any pixel within `r` of (x, y) satisfies `f`.
    fn any_near(&self, x: i32, y: i32, r: i32, f: impl Fn([u8; 3]) -> bool) -> bool {
        (-r..=r).any(|dy| (-r..=r).any(|dx| f(self.at(x + dx, y + dy))))
    }

    fn count(&self, c: [u8; 3]) -> usize {
        self.px
            .chunks_exact(self.ch)
            .filter(|p| p[..3] == c)
            .count()
    }
}

/// 240 m × 160 m, 4 m cells: a 30 m tower at x 40–64, y 40–64 (the tallest) and a 9 m block at
/// x 160–184, y 100–124.
fn city(dir: &Path) -> PathBuf {
    let mut h = HeightMap::new(60, 40, 4.0, 4.0);
    for j in 10..16 {
        for i in 10..16 {
            h.heights[j * 60 + i] = 30.0;
        }
    }
    for j in 25..31 {
        for i in 40..46 {
            h.heights[j * 60 + i] = 9.0;
        }
    }
    let p = dir.join("city.npy");
    h.save(&p, Default::default()).unwrap();
    p
}

/// u = z / 10 m/s east, NaN for x ≥ 200 m; 20 layers of 5 m.
fn field(dir: &Path, nx: usize) -> PathBuf {
    let (nz, ny) = (20, 40);
    let mut d = vec![0f32; nz * ny * nx * 3];
    for k in 0..nz {
        let z = (k as f32 + 0.5) * 5.0;
        for j in 0..ny {
            for i in 0..nx {
                let o = ((k * ny + j) * nx + i) * 3;
                if i >= 50 {
                    d[o] = f32::NAN;
                    d[o + 1] = f32::NAN;
                    d[o + 2] = f32::NAN;
                } else {
                    d[o] = z / 10.0;
                }
            }
        }
    }
    let p = dir.join(format!("wind{nx}.npy"));
    npy::write(&p, &[nz, ny, nx, 3], &d).unwrap();
    Sidecar {
        dx: Some(4.0),
        dy: Some(4.0),
        dz: Some(5.0),
        origin: Some(vec![0.0, 0.0, 0.0]),
        ..Default::default()
    }
    .write_for(&p)
    .unwrap();
    p
}

/// A straight plan at y = 80 m from x 20 to 220 m, climbing from z0 to z1, 10 m/s.
fn plan(dir: &Path, name: &str, method: &str, z0: f64, z1: f64, speed: f64) -> PathBuf {
    let n = 41;
    let (x0, x1) = (20.0, 220.0);
    let dt = (x1 - x0) / speed / (n - 1) as f64;
    let nodes: Vec<_> = (0..n)
        .map(|i| {
            let f = i as f64 / (n - 1) as f64;
            json!({
                "t": i as f64 * dt,
                "pos": [x0 + f * (x1 - x0), 80.0, z0 + f * (z1 - z0)],
                "vel": [speed, 0.0, (z1 - z0) / (n - 1) as f64 / dt],
                "acc": [0.0, 0.0, 0.0],
                "airspeed": speed - 2.0,
                "power_w": 300.0,
            })
        })
        .collect();
    let doc = json!({
        "format": "geowind-plan/1",
        "method": method,
        "city": "city.npy",
        "start": [x0, 80.0, z0],
        "goal": [x1, 80.0, z1],
        "wh_per_km": 5.0,
        "nodes": nodes,
    });
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string(&doc).unwrap()).unwrap();
    p
}

/// The map rectangle the command reports: "map x X0..X1 y Y0..Y1 px".
fn map_rect(err: &str) -> [i32; 4] {
    let line = err.lines().find(|l| l.contains(" map x ")).expect(err);
    let nums: Vec<i32> = line
        .split(" map x ")
        .nth(1)
        .unwrap()
        .split(|c: char| !c.is_ascii_digit())
        .filter(|t| !t.is_empty())
        .take(4)
        .map(|t| t.parse().unwrap())
        .collect();
    [nums[0], nums[1], nums[2], nums[3]]
}

/// Pixel of city point (x, y) m in a 240 m × 160 m map.
fn pixel(r: [i32; 4], x: f64, y: f64) -> (i32, i32) {
    let px = r[0] as f64 + x / 240.0 * (r[1] - r[0]) as f64;
    let py = r[3] as f64 - y / 160.0 * (r[3] - r[2]) as f64;
    (px.round() as i32, py.round() as i32)
}

const BLUE: [u8; 3] = [0x1f, 0x77, 0xb4];
const ORANGE: [u8; 3] = [0xff, 0x7f, 0x0e];

#[test]
fn top_view_shows_buildings_by_height_and_the_path() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    let p = plan(d.path(), "p.json", "profile", 40.0, 40.0, 10.0);
    let out = d.path().join("top.png");
    let o = geowind(&[
        "render",
        "top",
        "--city",
        s(&c),
        "--plan",
        s(&p),
        "--size",
        "600",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = Img::read(&out);
    let r = map_rect(&stderr(&o));
    // Equal scale: 240 m × 160 m at 600 px on the long side.
    assert_eq!(r[1] - r[0], 600);
    assert_eq!(r[3] - r[2], 400);
    assert!(img.w as i32 > r[1] && img.h as i32 > r[3]);
    // The tallest building is the darkest grey, the 9 m block 30 % of the way to it.
    let (tx, ty) = pixel(r, 52.0, 52.0);
    assert_eq!(img.at(tx, ty), [60, 60, 60]);
    let (bx, by) = pixel(r, 172.0, 112.0);
    let g = img.at(bx, by);
    assert!(
        g[0] == g[1] && g[1] == g[2] && (168..=169).contains(&g[0]),
        "{g:?}"
    );
    // Open ground without a field is white.
    let (gx, gy) = pixel(r, 120.0, 20.0);
    assert_eq!(img.at(gx, gy), [255, 255, 255]);
    // The path at y = 80 m is drawn in the first method colour along its length.
    let on = (0..=16)
        .filter(|k| {
            let (x, y) = pixel(r, 40.0 + 10.0 * *k as f64, 80.0);
            img.near(x, y, 1, BLUE)
        })
        .count();
    assert_eq!(on, 17);
    // and nowhere near y = 20 m.
    let (x, y) = pixel(r, 120.0, 20.0);
    assert!(!img.near(x, y, 3, BLUE));
}

#[test]
fn top_view_colours_wind_speed_and_marks_no_data() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    let w = field(d.path(), 60);
    let out = d.path().join("wind.png");
    let o = geowind(&[
        "render",
        "top",
        "--city",
        s(&c),
        "--wind-field",
        s(&w),
        "--altitude",
        "80",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = Img::read(&out);
    let r = map_rect(&stderr(&o));
    // At 80 m, halfway between the layer centres 77.5 and 82.5 m: 8 m/s, the top of the
    // 0–8 m/s bar, i.e. the last viridis anchor.
    let speed_colour = [0xfd, 0xe7, 0x25];
    let (x, y) = pixel(r, 120.0, 30.0);
    assert!(img.near(x, y, 4, speed_colour));
    let (x, y) = pixel(r, 220.0, 30.0);
    assert_eq!(img.at(x, y), [0xff, 0xd7, 0xe0], "NaN cells are 'no data'");
    // Buildings stay grey over the wind.
    let (x, y) = pixel(r, 52.0, 52.0);
    assert_eq!(img.at(x, y), [60, 60, 60]);
    // Arrows: dark pixels on open ground (black strokes of the lattice).
    assert!(img.count([20, 20, 20]) > 100);
}

#[test]
fn top_view_by_altitude_and_several_plans() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    let p1 = plan(d.path(), "a.json", "profile", 40.0, 60.0, 10.0);
    let p2 = plan(d.path(), "b.json", "agnostic", 40.0, 40.0, 10.0);
    let by_method = d.path().join("m.png");
    let o = geowind(&[
        "render",
        "top",
        "--city",
        s(&c),
        "--plan",
        s(&p1),
        "--plan",
        s(&p2),
        "--out",
        s(&by_method),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = Img::read(&by_method);
    // Same path: the second plan is drawn over the first, both colours appear (legend too).
    assert!(img.count(ORANGE) > 100 && img.count(BLUE) > 20);

    let by_alt = d.path().join("alt.png");
    let o = geowind(&[
        "render",
        "top",
        "--city",
        s(&c),
        "--plan",
        s(&p1),
        "--color-by",
        "altitude",
        "--out",
        s(&by_alt),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img2 = Img::read(&by_alt);
    assert!(img2.w > img.w, "an extra colour bar");
    let r = map_rect(&stderr(&o));
    // Near the start (z ≈ 41 m of 40–60) the path is the dark end of plasma, near the goal the
    // bright end.
    let (x, y) = pixel(r, 30.0, 80.0);
    assert!(img2.any_near(x, y, 1, |a| a[2] > 120 && a[0] < 80 && a[1] < 40));
    let (x, y) = pixel(r, 205.0, 80.0);
    assert!(img2.any_near(x, y, 1, |b| b[0] > 200 && b[1] > 180 && b[2] < 100));
}

#[test]
fn profile_draws_every_plan() {
    let d = tempfile::tempdir().unwrap();
    let p1 = plan(d.path(), "a.json", "profile", 40.0, 60.0, 10.0);
    let p2 = plan(d.path(), "b.json", "agnostic", 40.0, 40.0, 14.0);
    let out = d.path().join("prof.png");
    let o = geowind(&[
        "render",
        "profile",
        "--plan",
        s(&p1),
        "--plan",
        s(&p2),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = Img::read(&out);
    assert_eq!((img.w, img.h), (900, 720));
    // Each plan: altitude line, ground-speed line, dashed airspeed, legend.
    assert!(img.count(BLUE) > 500, "{}", img.count(BLUE));
    assert!(img.count(ORANGE) > 500, "{}", img.count(ORANGE));
}

fn missions(dir: &Path) {
    // Method "a" uses twice the energy of "b" in every regime; one infeasible line of each.
    let mut lines = Vec::new();
    for k in 0..24 {
        let psi = 15.0 * k as f64;
        let regime = if psi <= 45.0 || psi >= 315.0 {
            "tail"
        } else if (135.0..=225.0).contains(&psi) {
            "head"
        } else {
            "cross"
        };
        let base = 8.0 + 4.0 * (1.0 - psi.to_radians().cos());
        for (m, f) in [("a", 2.0), ("b", 1.0)] {
            lines.push(
                json!({
                    "method": m, "psi_deg": psi, "regime": regime,
                    "cfd_wh_per_km": f * base, "mean_altitude_m": 40.0 + 10.0 * f,
                    "mean_ground_speed_ms": 10.0 + psi / 60.0, "mean_drag_n": 1.5 * f,
                    "feasible": true,
                })
                .to_string(),
            );
        }
    }
    lines.push(
        json!({"method": "a", "psi_deg": 0.0, "regime": "tail", "cfd_wh_per_km": null,
        "mean_altitude_m": null, "mean_ground_speed_ms": null, "mean_drag_n": null,
        "feasible": false})
        .to_string(),
    );
    std::fs::write(dir.join("missions.jsonl"), lines.join("\n") + "\n").unwrap();
}

#[test]
fn eval_polars_and_bars_in_proportion() {
    let d = tempfile::tempdir().unwrap();
    missions(d.path());
    let prefix = d.path().join("fig");
    let o = geowind(&["render", "eval", "--dir", s(d.path()), "--out", s(&prefix)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("49 missions (1 infeasible"),
        "{}",
        stderr(&o)
    );
    let polar = Img::read(&d.path().join("fig_polar.png"));
    assert_eq!((polar.w, polar.h), (1320, 520));
    assert!(polar.count(BLUE) > 300 && polar.count(ORANGE) > 300);
    let bars = Img::read(&d.path().join("fig_wh_per_km.png"));
    assert_eq!((bars.w, bars.h), (900, 560));
    // Bars of equal width: the area of "a" (blue) is twice that of "b" (orange); the legend
    // swatches (equal) and rounding to pixels keep it within a few per cent.
    let ratio = bars.count(BLUE) as f64 / bars.count(ORANGE) as f64;
    assert!((ratio - 2.0).abs() < 0.1, "ratio {ratio}");
}

#[test]
fn plan_png_draws_the_new_plan() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    let out = d.path().join("plan.json");
    let png = d.path().join("plan.png");
    let o = geowind(&[
        "plan",
        "--city",
        s(&c),
        "--wind",
        "4,270",
        "--start",
        "20,80,40",
        "--goal",
        "220,80,40",
        "--planning-wind",
        "agnostic",
        "--inits",
        "1",
        "--out",
        s(&out),
        "--png",
        s(&png),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = Img::read(&png);
    assert!(img.w > 600 && img.h > 400);
    assert!(img.count(BLUE) > 200);
    // A bad --png is refused before planning.
    let o = geowind(&[
        "plan",
        "--city",
        s(&c),
        "--wind",
        "4,270",
        "--start",
        "20,80,40",
        "--goal",
        "220,80,40",
        "--png",
        s(&d.path().join("plan.jpg")),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--png") && stderr(&o).contains(".png"),
        "{}",
        stderr(&o)
    );
}

fn fails(args: &[&str], words: &[&str]) {
    let o = geowind(args);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{e}");
    assert!(e.contains("fix:"), "{e}");
    for w in words {
        assert!(e.contains(w), "{args:?}: {w:?} not in {e}");
    }
}

#[test]
fn bad_inputs_fail_clearly_and_write_nothing() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    let out = d.path().join("x.png");
    let missing = d.path().join("nope.json");
    fails(
        &[
            "render",
            "top",
            "--city",
            s(&c),
            "--plan",
            s(&missing),
            "--out",
            s(&out),
        ],
        &["nope.json", "does not exist"],
    );
    let broken = d.path().join("broken.json");
    std::fs::write(&broken, "{\"format\": \"geowind-plan/1\", \"nodes\": [").unwrap();
    fails(
        &["render", "profile", "--plan", s(&broken), "--out", s(&out)],
        &["broken.json", "not valid JSON"],
    );
    let other = d.path().join("other.json");
    std::fs::write(&other, "{\"format\": \"other/2\", \"nodes\": []}").unwrap();
    fails(
        &["render", "profile", "--plan", s(&other), "--out", s(&out)],
        &["other.json", "geowind-plan/1"],
    );
    // A field on another grid (70 columns instead of 60).
    let w70 = field(d.path(), 70);
    fails(
        &[
            "render",
            "top",
            "--city",
            s(&c),
            "--wind-field",
            s(&w70),
            "--out",
            s(&out),
        ],
        &["different grid", "70 × 40", "60 × 40"],
    );
    // The field spans 0–100 m.
    let w = field(d.path(), 60);
    fails(
        &[
            "render",
            "top",
            "--city",
            s(&c),
            "--wind-field",
            s(&w),
            "--altitude",
            "150",
            "--out",
            s(&out),
        ],
        &["--altitude", "150", "0–100 m"],
    );
    // Eval: an empty folder, an empty file, a broken line.
    let e = d.path().join("eval");
    std::fs::create_dir(&e).unwrap();
    fails(
        &[
            "render",
            "eval",
            "--dir",
            s(&e),
            "--out",
            s(&d.path().join("f")),
        ],
        &["--dir", "no missions.jsonl"],
    );
    std::fs::write(e.join("missions.jsonl"), "\n").unwrap();
    fails(
        &[
            "render",
            "eval",
            "--dir",
            s(&e),
            "--out",
            s(&d.path().join("f")),
        ],
        &["missions.jsonl", "has no missions"],
    );
    std::fs::write(e.join("missions.jsonl"), "{\"method\": \"a\"}\n").unwrap();
    fails(
        &[
            "render",
            "eval",
            "--dir",
            s(&e),
            "--out",
            s(&d.path().join("f")),
        ],
        &["line 1", "psi_deg"],
    );
    // Output names.
    fails(
        &[
            "render",
            "top",
            "--city",
            s(&c),
            "--out",
            s(&d.path().join("x.jpg")),
        ],
        &["--out", ".png"],
    );
    fails(
        &[
            "render",
            "top",
            "--city",
            s(&c),
            "--out",
            s(&d.path().join("no/dir/x.png")),
        ],
        &["--out", "does not exist"],
    );
    assert!(!out.exists());
    let leftovers: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".png"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn nodes_outside_the_map_are_not_drawn_on_its_edge() {
    let d = tempfile::tempdir().unwrap();
    let c = city(d.path());
    // The same straight plan moved 1 km north, off the 160 m map.
    let p = plan(d.path(), "far.json", "profile", 40.0, 40.0, 10.0);
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("80.0,", "1080.0,")
        .replace("80.0]", "1080.0]");
    std::fs::write(&p, text).unwrap();
    let out = d.path().join("far.png");
    let o = geowind(&[
        "render",
        "top",
        "--city",
        s(&c),
        "--plan",
        s(&p),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("41 of 41 nodes lie outside"),
        "{}",
        stderr(&o)
    );
    // Only the legend swatch (22 × 3 px) carries the plan colour.
    assert!(Img::read(&out).count(BLUE) < 100);
}
