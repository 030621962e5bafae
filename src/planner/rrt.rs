//! RRT warm starts in the free flight space (DESIGN.md §7; paper, appendix "Energy-Aware Path
//! Planning", "Feasible Path Initialization with RRT").
//!
//! Free space: the horizontal domain box, the flight band, optionally a corridor polygon, and
//! SDF ≥ d_clr + margin (the margin keeps the warm start strictly inside the NLP's clearance
//! constraints). The extension length from a tree node is its own free radius SDF − d_clr,
//! clamped to [step_min, step_max]: long steps in the open, short ones near buildings. An edge
//! is accepted only if every checked point on it is free; points are checked by sphere tracing
//! on the SDF (the next check lies no farther than the free radius of the last one, times a
//! safety factor, and never more than `check_spacing` ahead), so thin walls cannot be jumped.
//! The search ends when a new node lies within its own step of the goal and sees it.
//!
//! The raw path is then shortcut (greedily: from each waypoint, jump to the farthest later
//! waypoint it sees) and its corners are cut (each corner replaced by points ¼ and ¾ of the way
//! along its two legs, when those legs stay free), so the NLP starts from a taut, smooth path.
//!
//! [`warm_start`] is what the planner calls: warm start 0 is that path; warm starts 1..R fly its
//! horizontal track at cruise levels spread over the flight band, so that the R warm starts do
//! not all collapse onto the one straight line the RRT returns whenever the start sees the goal.

use super::{PlannerConfig, Workspace, dist};
use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// RRT parameters (configs/planner.toml, table [rrt]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RrtSettings {
    /// Warm starts R.
    pub inits: usize,
    pub max_iterations: usize,
    pub goal_bias: f64,
    pub step_min: f64,
    pub step_max: f64,
    /// Extra clearance beyond d_clr the RRT keeps, m.
    pub margin: f64,
    /// Largest distance between clearance checks along an edge, m.
    pub check_spacing: f64,
    /// Random partial shortcuts tried after the greedy one.
    pub shortcut_tries: usize,
    /// Corner-cutting passes after shortcutting.
    pub smoothing_passes: usize,
    /// Warm starts 1..R cruise at altitudes spread evenly over the flight band (warm start 0
    /// keeps the RRT path); see [`warm_start`].
    pub spread_altitudes: bool,
    /// Climb and descent angle of those warm starts' ramps to and from their cruise level, deg.
    pub cruise_climb_deg: f64,
    /// Those warm starts are optimized with each node's altitude held within ± this of the warm
    /// start's altitude there (m; 0 = the whole flight band); see [`crate::planner::optimize_within`].
    pub cruise_tube_m: f64,
}

/// A simple polygon in the horizontal plane (vertices in order, either orientation, not
/// repeated at the end). The mission corridor of DESIGN.md §5 is one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Polygon {
    pub vertices: Vec<[f64; 2]>,
}

impl Polygon {
    /// Ω_task(r): the rectangle of total width r·d_sg centred on the horizontal start–goal
    /// segment, d_sg its length (DESIGN.md §5), extended by half its width past both ends so
    /// start and goal lie inside it rather than on its edge. None when start and goal coincide
    /// horizontally.
    pub fn corridor(start: [f64; 3], goal: [f64; 3], r: f64) -> Option<Polygon> {
        let (dx, dy) = (goal[0] - start[0], goal[1] - start[1]);
        let d = (dx * dx + dy * dy).sqrt();
        if !(d > 0.0 && r > 0.0 && r.is_finite()) {
            return None;
        }
        // Half width along the left normal.
        let h = 0.5 * r * d;
        let (nx, ny) = (-dy / d * h, dx / d * h);
        let (ex, ey) = (dx / d * h, dy / d * h);
        let (s0, g0) = ([start[0] - ex, start[1] - ey], [goal[0] + ex, goal[1] + ey]);
        Some(Polygon {
            vertices: vec![
                [s0[0] + nx, s0[1] + ny],
                [s0[0] - nx, s0[1] - ny],
                [g0[0] - nx, g0[1] - ny],
                [g0[0] + nx, g0[1] + ny],
            ],
        })
    }

    /// Point-in-polygon by counting edge crossings of a ray toward +x; boundary points count
    /// as inside up to rounding, which the clearance margin makes irrelevant.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let v = &self.vertices;
        let mut inside = false;
        for k in 0..v.len() {
            let (a, b) = (v[k], v[(k + 1) % v.len()]);
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] <= x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Axis-aligned bounding box: ([x_min, x_max], [y_min, y_max]).
    pub fn bbox(&self) -> ([f64; 2], [f64; 2]) {
        let mut x = [f64::INFINITY, f64::NEG_INFINITY];
        let mut y = x;
        for p in &self.vertices {
            x = [x[0].min(p[0]), x[1].max(p[0])];
            y = [y[0].min(p[1]), y[1].max(p[1])];
        }
        (x, y)
    }

    /// The half-planes a·(x, y) ≤ b of a convex polygon, or None if it is not convex (or
    /// degenerate). The NLP uses them as linear constraints.
    pub fn half_planes(&self) -> Option<Vec<([f64; 2], f64)>> {
        let v = &self.vertices;
        if v.len() < 3 {
            return None;
        }
        let area2: f64 = (0..v.len())
            .map(|k| {
                let (a, b) = (v[k], v[(k + 1) % v.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        if area2.abs() < 1e-12 {
            return None;
        }
        let orient = area2.signum();
        let mut out = Vec::with_capacity(v.len());
        for k in 0..v.len() {
            let (a, b, c) = (v[k], v[(k + 1) % v.len()], v[(k + 2) % v.len()]);
            let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
            if cross * orient < 0.0 {
                return None;
            }
            // Outward normal of edge a→b for a counter-clockwise polygon is (dy, −dx).
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = (ex * ex + ey * ey).sqrt();
            let n = [orient * ey / len, -orient * ex / len];
            out.push((n, n[0] * a[0] + n[1] * a[1]));
        }
        Some(out)
    }
}

/// What one RRT run did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RrtStats {
    pub iterations: usize,
    pub tree_nodes: usize,
    /// Waypoints of the raw tree path and after shortcutting and smoothing.
    pub raw_waypoints: usize,
    pub waypoints: usize,
    pub raw_length_m: f64,
    pub length_m: f64,
    /// The cruise level of an altitude-spread warm start ([`warm_start`]); None for the RRT
    /// path itself (warm start 0, or a level the buildings block).
    #[serde(default)]
    pub cruise_altitude_m: Option<f64>,
}

/// The free-space test shared by sampling, edge checks and smoothing.
struct FreeSpace<'a> {
    ws: &'a Workspace<'a>,
    lo: [f64; 3],
    hi: [f64; 3],
    /// d_clr + margin.
    keep: f64,
    check_spacing: f64,
}

impl<'a> FreeSpace<'a> {
    /// The flight band over the workspace's box, buildings kept d_clr + the RRT margin away.
    fn of(cfg: &PlannerConfig, ws: &'a Workspace<'a>) -> Self {
        FreeSpace {
            ws,
            lo: [ws.x_range[0], ws.y_range[0], cfg.z_min],
            hi: [ws.x_range[1], ws.y_range[1], cfg.z_max],
            keep: cfg.clearance + cfg.rrt.margin,
            check_spacing: cfg.rrt.check_spacing,
        }
    }

    /// Free radius at p: how far p is from leaving the free space through a building (∞ without
    /// an SDF), or a negative number if p is not free.
    fn radius(&self, p: [f64; 3]) -> f64 {
        if (0..3).any(|c| !(p[c] >= self.lo[c] && p[c] <= self.hi[c])) {
            return -1.0;
        }
        if let Some(poly) = self.ws.corridor
            && !poly.contains([p[0], p[1]])
        {
            return -1.0;
        }
        match self.ws.sdf {
            Some(sdf) => sdf.sample(p).0 - self.keep,
            None => f64::INFINITY,
        }
    }

    fn is_free(&self, p: [f64; 3]) -> bool {
        self.radius(p) >= 0.0
    }

    /// Every checked point of the segment a→b is free (a and b included).
    fn edge_free(&self, a: [f64; 3], b: [f64; 3]) -> bool {
        let len = dist(a, b);
        let mut s = 0.0;
        loop {
            let t = if len > 0.0 { (s / len).min(1.0) } else { 1.0 };
            let p = [0, 1, 2].map(|c| a[c] + t * (b[c] - a[c]));
            let r = self.radius(p);
            if r < 0.0 {
                return false;
            }
            if t >= 1.0 {
                return true;
            }
            // 0.8: the interpolated SDF is only approximately 1-Lipschitz.
            s += (0.8 * r).clamp(0.25, self.check_spacing);
        }
    }
}

/// One RRT warm start from `start` to `goal`, seeded with (`seed`, `stream`): returns the
/// shortcut and smoothed path including both endpoints.
pub fn plan(
    cfg: &PlannerConfig,
    ws: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    seed: u64,
    stream: u64,
) -> Result<(Vec<[f64; 3]>, RrtStats)> {
    let s = &cfg.rrt;
    let mut free = FreeSpace::of(cfg, ws);
    let (mut lo, mut hi) = (free.lo, free.hi);
    // An endpoint inside the margin band (but clear of d_clr) would block every edge from it;
    // the margin is a convenience for the NLP, so drop it rather than fail.
    if !(free.is_free(start) && free.is_free(goal)) {
        free.keep = cfg.clearance;
    }
    for (name, p) in [("start", start), ("goal", goal)] {
        if !free.is_free(p) {
            return Err(Error::bad_arg(
                name,
                format!(
                    "{p:?} m is not in the RRT's free space (inside the domain, the flight band{} \
                     and at least d_clr = {} m from buildings)",
                    if ws.corridor.is_some() {
                        ", the corridor"
                    } else {
                        ""
                    },
                    free.keep
                ),
                "move the point into open air, or lower \"clearance\" in the planner file",
            ));
        }
    }
    // Sample only where the corridor can be.
    if let Some(poly) = ws.corridor {
        let (bx, by) = poly.bbox();
        lo = [lo[0].max(bx[0]), lo[1].max(by[0]), lo[2]];
        hi = [hi[0].min(bx[1]), hi[1].min(by[1]), hi[2]];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    let step_at = |p: [f64; 3]| free.radius(p).clamp(s.step_min, s.step_max);

    let mut nodes = vec![start];
    let mut parent = vec![usize::MAX];
    let mut steps = vec![step_at(start)];
    let mut reached = None;
    // A start that sees the goal needs no tree.
    if free.edge_free(start, goal) {
        reached = Some(0);
    }
    let mut iterations = 0;
    while reached.is_none() && iterations < s.max_iterations {
        iterations += 1;
        let target = if rng.gen_bool(s.goal_bias.clamp(0.0, 1.0)) {
            goal
        } else {
            [0, 1, 2].map(|c| rng.gen_range(lo[c]..=hi[c]))
        };
        let (near, d) = nodes
            .iter()
            .enumerate()
            .map(|(k, &p)| (k, dist2(p, target)))
            .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
        let d = d.sqrt();
        if d <= 1e-9 {
            continue;
        }
        let q = nodes[near];
        let t = steps[near].min(d) / d;
        let new = [0, 1, 2].map(|c| q[c] + t * (target[c] - q[c]));
        if !free.edge_free(q, new) {
            continue;
        }
        let step = step_at(new);
        nodes.push(new);
        parent.push(near);
        steps.push(step);
        let k = nodes.len() - 1;
        if dist(new, goal) <= step.max(s.step_min) && free.edge_free(new, goal) {
            reached = Some(k);
        }
    }
    let Some(last) = reached else {
        return Err(Error::Numerical(format!(
            "no collision-free path from start to goal within the RRT budget of {} iterations \
             ({} tree nodes; clearance {} m + margin {} m, flight band {}–{} m{})",
            s.max_iterations,
            nodes.len(),
            cfg.clearance,
            s.margin,
            cfg.z_min,
            cfg.z_max,
            if ws.corridor.is_some() {
                ", inside the corridor"
            } else {
                ""
            }
        )));
    };
    let mut raw = vec![goal];
    let mut k = last;
    while k != usize::MAX {
        raw.push(nodes[k]);
        k = parent[k];
    }
    raw.reverse();
    let taut = random_shortcuts(&free, shortcut(&free, &raw), s.shortcut_tries, &mut rng);
    let path = smooth(&free, &taut, s.smoothing_passes);
    let stats = RrtStats {
        iterations,
        tree_nodes: nodes.len(),
        raw_waypoints: raw.len(),
        waypoints: path.len(),
        raw_length_m: path_length(&raw),
        length_m: path_length(&path),
        cruise_altitude_m: None,
    };
    Ok((path, stats))
}

fn path_length(p: &[[f64; 3]]) -> f64 {
    p.windows(2).map(|w| dist(w[0], w[1])).sum()
}

/// Cruise level of warm start `index` of `count` when altitudes are spread: warm starts
/// 1..count split the flight band into count − 1 equal layers and take their middles (35, 45,
/// …, 115 m for R = 10 and the 30–120 m band); warm start 0 has none.
pub fn cruise_level(cfg: &PlannerConfig, index: usize, count: usize) -> Option<f64> {
    if !cfg.rrt.spread_altitudes || index == 0 || index >= count {
        return None;
    }
    let layers = (count - 1) as f64;
    Some(cfg.z_min + (index as f64 - 0.5) / layers * (cfg.z_max - cfg.z_min))
}

/// Warm start `index` of `count` for a mission: the RRT path of seed stream `index`
/// ([`plan`]), and for index ≥ 1 (with `spread_altitudes`) the same horizontal track flown at
/// the warm start's [`cruise_level`], reached and left by straight ramps at `cruise_climb_deg`.
///
/// Why: in open air above the roofs the start sees the goal, and every RRT warm start is then
/// the same straight line at the start's altitude; the NLP refines each one into the same
/// local optimum, so R warm starts explore no more than one. Where a planning wind's vertical
/// gradient near that altitude is weak, the optimum a few tens of metres lower (or higher) is
/// never found. Spreading the warm starts over the band lets the multi-start see it. A level
/// whose path the buildings (or the corridor) block falls back to the RRT path.
pub fn warm_start(
    cfg: &PlannerConfig,
    ws: &Workspace,
    start: [f64; 3],
    goal: [f64; 3],
    seed: u64,
    index: usize,
    count: usize,
) -> Result<(Vec<[f64; 3]>, RrtStats)> {
    let (path, mut stats) = plan(cfg, ws, start, goal, seed, index as u64)?;
    let Some(level) = cruise_level(cfg, index, count) else {
        return Ok((path, stats));
    };
    match at_cruise_level(
        &FreeSpace::of(cfg, ws),
        &path,
        level,
        cfg.rrt.cruise_climb_deg,
    ) {
        Some(cruise) => {
            stats.waypoints = cruise.len();
            stats.length_m = path_length(&cruise);
            stats.cruise_altitude_m = Some(level);
            Ok((cruise, stats))
        }
        None => Ok((path, stats)),
    }
}

/// `path`'s horizontal track at altitude `level`: from the start a straight ramp at
/// `climb_deg` to `level`, the track's interior vertices at `level`, a ramp down (or up) to the
/// goal. None if the ramps do not fit in the track (they may take at most 80 % of it) or any
/// edge is not free.
fn at_cruise_level(
    free: &FreeSpace,
    path: &[[f64; 3]],
    level: f64,
    climb_deg: f64,
) -> Option<Vec<[f64; 3]>> {
    let n = path.len();
    if n < 2 || !(climb_deg > 0.0 && climb_deg < 90.0) {
        return None;
    }
    let mut s = vec![0.0; n];
    for k in 1..n {
        let (dx, dy) = (path[k][0] - path[k - 1][0], path[k][1] - path[k - 1][1]);
        s[k] = s[k - 1] + (dx * dx + dy * dy).sqrt();
    }
    let total = s[n - 1];
    let tan = climb_deg.to_radians().tan();
    let ramp_in = (level - path[0][2]).abs() / tan;
    let ramp_out = (level - path[n - 1][2]).abs() / tan;
    if !(total > 0.0 && ramp_in + ramp_out <= 0.8 * total) {
        return None;
    }
    // The track's horizontal position at arc length x.
    let at = |x: f64| {
        let k = s.partition_point(|&c| c <= x).clamp(1, n - 1);
        let len = s[k] - s[k - 1];
        let t = if len > 0.0 { (x - s[k - 1]) / len } else { 0.0 };
        let (p, q) = (path[k - 1], path[k]);
        [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
    };
    let (a, b) = (ramp_in, total - ramp_out);
    let mut out = vec![path[0]];
    let mut push = |p: [f64; 3]| {
        if dist(*out.last().expect("non-empty"), p) > 1e-6 {
            out.push(p);
        }
    };
    let [x, y] = at(a);
    push([x, y, level]);
    for k in 1..n - 1 {
        if s[k] > a && s[k] < b {
            push([path[k][0], path[k][1], level]);
        }
    }
    let [x, y] = at(b);
    push([x, y, level]);
    push(path[n - 1]);
    out.windows(2)
        .all(|w| free.edge_free(w[0], w[1]))
        .then_some(out)
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Greedy shortcut: from each kept waypoint jump to the farthest later one it sees.
fn shortcut(free: &FreeSpace, path: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut out = vec![path[0]];
    let mut i = 0;
    while i + 1 < path.len() {
        let mut j = path.len() - 1;
        while j > i + 1 && !free.edge_free(path[i], path[j]) {
            j -= 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

/// Random partial shortcuts: join two random points of the path (anywhere on its segments,
/// not only at waypoints) when the straight edge between them is free. This pulls the path
/// taut round corners the greedy pass cannot reach, since tree waypoints seldom sit at them.
fn random_shortcuts(
    free: &FreeSpace,
    mut path: Vec<[f64; 3]>,
    tries: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 3]> {
    for _ in 0..tries {
        if path.len() < 3 {
            break;
        }
        let cum: Vec<f64> = std::iter::once(0.0)
            .chain(path.windows(2).scan(0.0, |acc, w| {
                *acc += dist(w[0], w[1]);
                Some(*acc)
            }))
            .collect();
        let total = cum[cum.len() - 1];
        let (a, b) = (rng.gen_range(0.0..total), rng.gen_range(0.0..total));
        let (s0, s1) = (a.min(b), a.max(b));
        // Segment index and point at arc length s.
        let at = |s: f64| {
            let k = cum.partition_point(|&c| c <= s).clamp(1, path.len() - 1);
            let len = cum[k] - cum[k - 1];
            let t = if len > 0.0 {
                (s - cum[k - 1]) / len
            } else {
                0.0
            };
            let (p, q) = (path[k - 1], path[k]);
            (k, [0, 1, 2].map(|c| p[c] + t * (q[c] - p[c])))
        };
        let ((k0, p0), (k1, p1)) = (at(s0), at(s1));
        // Only worth it across at least one waypoint, and only if it shortens the path.
        if k0 == k1 || dist(p0, p1) >= s1 - s0 - 1e-9 || !free.edge_free(p0, p1) {
            continue;
        }
        let mut next = path[..k0].to_vec();
        next.push(p0);
        next.push(p1);
        next.extend_from_slice(&path[k1..]);
        path = next;
    }
    path
}

/// Corner cutting: each interior corner b of a→b→c is replaced by b + ¼(a − b) and
/// b + ¼(c − b) when the three new legs are free; otherwise b stays. Endpoints stay.
fn smooth(free: &FreeSpace, path: &[[f64; 3]], passes: usize) -> Vec<[f64; 3]> {
    let mut p = path.to_vec();
    for _ in 0..passes {
        if p.len() < 3 {
            break;
        }
        let mut out = vec![p[0]];
        for k in 1..p.len() - 1 {
            let (a, b, c) = (*out.last().expect("non-empty"), p[k], p[k + 1]);
            let q = [0, 1, 2].map(|i| b[i] + 0.25 * (a[i] - b[i]));
            let r = [0, 1, 2].map(|i| b[i] + 0.25 * (c[i] - b[i]));
            if free.edge_free(a, q) && free.edge_free(q, r) && free.edge_free(r, c) {
                out.push(q);
                out.push(r);
            } else {
                out.push(b);
            }
        }
        out.push(p[p.len() - 1]);
        p = out;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corridor_is_a_convex_rectangle_around_the_segment() {
        let c = Polygon::corridor([0.0, 0.0, 50.0], [100.0, 0.0, 50.0], 0.2).unwrap();
        // Width 20 m, extended 10 m past both ends.
        assert!(c.contains([50.0, 9.9]) && !c.contains([50.0, 10.1]));
        assert!(c.contains([-9.9, 0.0]) && !c.contains([-10.1, 0.0]));
        assert!(c.contains([0.0, 0.0]) && c.contains([100.0, 0.0]));
        let hp = c.half_planes().unwrap();
        assert_eq!(hp.len(), 4);
        for p in [[50.0, 9.9], [105.0, -5.0], [0.0, 0.0]] {
            assert!(
                hp.iter()
                    .all(|(n, b)| n[0] * p[0] + n[1] * p[1] <= b + 1e-9),
                "{p:?}"
            );
        }
        assert!(hp.iter().any(|(n, b)| n[0] * 50.0 + n[1] * 10.1 > *b));
        assert_eq!(c.bbox(), ([-10.0, 110.0], [-10.0, 10.0]));
        assert!(Polygon::corridor([1.0, 2.0, 30.0], [1.0, 2.0, 90.0], 0.2).is_none());
        // Clockwise order gives the same half-planes' verdicts; an L shape is not convex.
        let cw = Polygon {
            vertices: c.vertices.iter().rev().copied().collect(),
        };
        assert!(cw.half_planes().is_some() && cw.contains([50.0, 0.0]));
        let l = Polygon {
            vertices: vec![
                [0.0, 0.0],
                [2.0, 0.0],
                [2.0, 1.0],
                [1.0, 1.0],
                [1.0, 2.0],
                [0.0, 2.0],
            ],
        };
        assert!(l.half_planes().is_none());
        assert!(l.contains([0.5, 1.5]) && !l.contains([1.5, 1.5]));
    }
}
