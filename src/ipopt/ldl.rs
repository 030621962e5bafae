//! Sparse symmetric indefinite LDLᵀ for Ipopt's KKT systems (docs/ipopt.md, "Linear solver").
//!
//! Why our own: the planner's KKT matrices are small (about 1 100 rows) and nearly banded in
//! time, and Debian's MUMPS spends most of its 1–1.5 ms per call on fixed costs (assembly,
//! index sorting, memory bookkeeping), 71 % of a warm start (docs/planner.md). This is a
//! *frontal* method (Irons 1970; Duff & Reid 1983, "The multifrontal solution of indefinite
//! sparse symmetric linear equations", ACM TOMS 9, for the pivoting rules): variables are
//! assembled one at a time in a bandwidth-reducing order (reverse Cuthill–McKee, George & Liu,
//! "Computer Solution of Large Sparse Positive Definite Systems", 1981, ch. 4) into a small
//! dense front, and a variable is eliminated once it is fully summed and its pivot passes
//! the threshold test |d| ≥ u · max|column| (u = Ipopt's `ma27_pivtol`, MA27's CNTL(1)).
//! A failing variable is tried as a 2×2 pivot with the fully summed variable it is most
//! strongly coupled to (Bunch–Kaufman style, MA27's 2×2 test), or delayed until later
//! eliminations change it. The inertia (number of negative eigenvalues, which Ipopt needs to
//! detect non-convexity) is read off D exactly (Sylvester's law of inertia).
//!
//! Dense rows (the trajectory NLP's single time step couples to every collocation row) are
//! ordered last, so they sit in the front as one extra row instead of widening the band.
//!
//! The factor is kept as flat arrays ([`FactorData`]) so the MA27 interface (`ma27.rs`) can
//! store it in the workspace arrays Ipopt hands it, with no state of its own (and so
//! thread-safe).

/// Marks a free front slot in `Front::slot`.
const NONE: u32 = u32::MAX;

/// The elimination order of a symmetric pattern: reverse Cuthill–McKee on the graph without
/// its dense rows, each connected component from a pseudo-peripheral start, then the dense
/// rows (fewest neighbours first).
///
/// `rows`, `cols` are 0-based entries (either triangle, duplicates and diagonal allowed).
pub fn order(n: usize, rows: &[usize], cols: &[usize]) -> Vec<usize> {
    let adj = adjacency(n, rows, cols);
    let degree: Vec<usize> = (0..n).map(|v| adj.neighbours(v).len()).collect();
    let mean = degree.iter().sum::<usize>() as f64 / n.max(1) as f64;
    let dense_limit = (10.0 * mean).max(40.0);
    let dense: Vec<bool> = degree.iter().map(|&d| d as f64 > dense_limit).collect();

    let mut visited = dense.clone();
    let mut cm = Vec::with_capacity(n);
    // Sparse degree (neighbours that are not dense), for the start and the BFS order.
    let sparse_degree: Vec<usize> = (0..n)
        .map(|v| adj.neighbours(v).iter().filter(|&&u| !dense[u]).count())
        .collect();
    let mut by_degree: Vec<usize> = (0..n).filter(|&v| !dense[v]).collect();
    by_degree.sort_by_key(|&v| (sparse_degree[v], v));
    let mut level = vec![usize::MAX; n];
    for &seed in &by_degree {
        if visited[seed] {
            continue;
        }
        let start = pseudo_peripheral(seed, &adj, &dense, &sparse_degree, &mut level);
        // Cuthill–McKee breadth-first search, neighbours by increasing degree.
        let first = cm.len();
        cm.push(start);
        visited[start] = true;
        let mut head = first;
        let mut next = Vec::new();
        while head < cm.len() {
            let v = cm[head];
            head += 1;
            next.clear();
            next.extend(adj.neighbours(v).iter().copied().filter(|&u| !visited[u]));
            next.sort_by_key(|&u| (sparse_degree[u], u));
            for &u in &next {
                visited[u] = true;
                cm.push(u);
            }
        }
    }
    cm.reverse();
    let mut tail: Vec<usize> = (0..n).filter(|&v| dense[v]).collect();
    tail.sort_by_key(|&v| (degree[v], v));
    cm.extend(tail);
    debug_assert_eq!(cm.len(), n);
    cm
}

/// A start vertex of large eccentricity in `seed`'s component (George & Liu's algorithm:
/// repeat BFS from a vertex of least degree in the last level while the depth grows).
fn pseudo_peripheral(
    seed: usize,
    adj: &Adjacency,
    dense: &[bool],
    degree: &[usize],
    level: &mut [usize],
) -> usize {
    let mut start = seed;
    let mut depth = 0usize;
    let mut queue = Vec::new();
    for _ in 0..8 {
        queue.clear();
        queue.push(start);
        level[start] = 0;
        let mut head = 0;
        while head < queue.len() {
            let v = queue[head];
            head += 1;
            for &u in adj.neighbours(v) {
                if !dense[u] && level[u] == usize::MAX {
                    level[u] = level[v] + 1;
                    queue.push(u);
                }
            }
        }
        let last = level[*queue.last().expect("start is queued")];
        let candidate = queue
            .iter()
            .copied()
            .filter(|&v| level[v] == last)
            .min_by_key(|&v| (degree[v], v))
            .expect("the last level is not empty");
        for &v in &queue {
            level[v] = usize::MAX;
        }
        if last <= depth {
            break;
        }
        depth = last;
        start = candidate;
    }
    start
}

/// Undirected adjacency (no self loops, no duplicates) in compressed form.
struct Adjacency {
    start: Vec<usize>,
    list: Vec<usize>,
}

impl Adjacency {
    fn neighbours(&self, v: usize) -> &[usize] {
        &self.list[self.start[v]..self.start[v + 1]]
    }
}

fn adjacency(n: usize, rows: &[usize], cols: &[usize]) -> Adjacency {
    let mut count = vec![0usize; n + 1];
    for (&r, &c) in rows.iter().zip(cols) {
        if r != c {
            count[r] += 1;
            count[c] += 1;
        }
    }
    let mut start = vec![0usize; n + 1];
    for v in 0..n {
        start[v + 1] = start[v] + count[v];
    }
    let mut fill = start.clone();
    let mut list = vec![0usize; start[n]];
    for (&r, &c) in rows.iter().zip(cols) {
        if r != c {
            list[fill[r]] = c;
            fill[r] += 1;
            list[fill[c]] = r;
            fill[c] += 1;
        }
    }
    // Sort and deduplicate each list in place, then compact.
    let mut out_start = vec![0usize; n + 1];
    let mut w = 0;
    for v in 0..n {
        let seg = &mut list[start[v]..start[v + 1]];
        seg.sort_unstable();
        let mut last = usize::MAX;
        let (s, e) = (start[v], start[v + 1]);
        out_start[v] = w;
        for t in s..e {
            let u = list[t];
            if u != last {
                list[w] = u;
                w += 1;
                last = u;
            }
        }
    }
    out_start[n] = w;
    list.truncate(w);
    Adjacency {
        start: out_start,
        list,
    }
}

/// Sizes the factorization will need in the symbolic model (no delayed pivots): entries of L
/// and the largest front. Delays can add to both; callers leave room.
pub fn symbolic_size(n: usize, rows: &[usize], cols: &[usize], order: &[usize]) -> (usize, usize) {
    let adj = adjacency(n, rows, cols);
    let mut in_front = vec![false; n];
    let mut done = vec![false; n];
    let mut front = 0usize;
    let (mut l_entries, mut max_front) = (0usize, 0usize);
    for &v in order {
        if !in_front[v] {
            in_front[v] = true;
            front += 1;
        }
        for &u in adj.neighbours(v) {
            if !done[u] && !in_front[u] {
                in_front[u] = true;
                front += 1;
            }
        }
        max_front = max_front.max(front);
        l_entries += front - 1;
        done[v] = true;
        in_front[v] = false;
        front -= 1;
    }
    (l_entries, max_front)
}

/// A factorization P A Pᵀ = L D Lᵀ as flat arrays (the layout `ma27.rs` stores in Ipopt's
/// workspaces). Pivot t is the variable `pivot_vars[2t]` (1×1, `pivot_vars[2t+1]` < 0) or
/// the pair of both (2×2); `d[3t..3t+3]` holds d (1×1) or (a, b, c) of [[a, b], [b, c]].
/// Column k of L (one per 1×1 pivot, two per 2×2, in elimination order) has the entries
/// `l_rows[col_start[k]..col_start[k+1]]` (variable indices) and the matching `l_vals`.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FactorData {
    pub pivot_vars: Vec<i32>,
    pub d: Vec<f64>,
    pub col_start: Vec<i32>,
    pub l_rows: Vec<i32>,
    pub l_vals: Vec<f64>,
}

/// Outcome of [`factor`].
#[derive(Debug, Clone, PartialEq)]
pub struct Factorization {
    pub data: FactorData,
    /// Negative eigenvalues of A.
    pub negative: usize,
    /// Largest number of variables in the front at once.
    pub max_front: usize,
    /// Pivot tests failed (a fully summed variable left waiting for later eliminations).
    pub delayed: usize,
    /// 2×2 pivots taken.
    pub two_by_two: usize,
}

/// No acceptable pivot is left for `n − rank` variables: A is (numerically) singular.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Singular {
    pub rank: usize,
}

/// The dense front: the variables assembled or touched but not yet eliminated, and their
/// partially reduced matrix (full symmetric storage, column-major, `cap` × `cap`).
struct Front {
    cap: usize,
    members: Vec<usize>,
    slot: Vec<u32>,
    m: Vec<f64>,
}

impl Front {
    fn new(n: usize) -> Self {
        let cap = 64;
        Front {
            cap,
            members: Vec::with_capacity(cap),
            slot: vec![NONE; n],
            m: vec![0.0; cap * cap],
        }
    }

    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.m[j * self.cap + i]
    }

    #[inline(always)]
    fn set_sym(&mut self, i: usize, j: usize, v: f64) {
        let cap = self.cap;
        self.m[j * cap + i] = v;
        self.m[i * cap + j] = v;
    }

    /// The slot of `var`, adding it (with a zero row and column) if it is not in the front.
    fn slot_of(&mut self, var: usize) -> usize {
        let s = self.slot[var];
        if s != NONE {
            return s as usize;
        }
        let s = self.members.len();
        if s == self.cap {
            let cap = 2 * self.cap;
            let mut m = vec![0.0; cap * cap];
            for j in 0..s {
                m[j * cap..j * cap + s].copy_from_slice(&self.m[j * self.cap..j * self.cap + s]);
            }
            self.m = m;
            self.cap = cap;
        }
        let cap = self.cap;
        self.m[s * cap..s * cap + s + 1].fill(0.0);
        for j in 0..s {
            self.m[j * cap + s] = 0.0;
        }
        self.members.push(var);
        self.slot[var] = s as u32;
        s
    }

    /// Take slot `s` out of the front, moving the last member into it.
    fn remove(&mut self, s: usize) {
        let last = self.members.len() - 1;
        let var = self.members[s];
        self.slot[var] = NONE;
        if s != last {
            let cap = self.cap;
            let moved = self.members[last];
            for i in 0..last {
                if i != s {
                    let v = self.m[last * cap + i];
                    self.m[s * cap + i] = v;
                    self.m[i * cap + s] = v;
                }
            }
            self.m[s * cap + s] = self.m[last * cap + last];
            self.members[s] = moved;
            self.slot[moved] = s as u32;
        }
        self.members.pop();
    }

    /// max |F[i][s]| over i not in `skip`.
    fn col_max(&self, s: usize, skip: [usize; 2]) -> f64 {
        let col = &self.m[s * self.cap..s * self.cap + self.members.len()];
        // Four independent running maxima (no NaN handling: a NaN entry fails the pivot test
        // anyway), so the loop is not one long dependency chain; the skipped rows are patched
        // out afterwards by recomputing without them only if they held the maximum.
        let mut acc = [0.0f64; 4];
        let mut chunks = col.chunks_exact(4);
        for c in &mut chunks {
            for k in 0..4 {
                let a = c[k].abs();
                acc[k] = if a > acc[k] { a } else { acc[k] };
            }
        }
        for (k, &v) in chunks.remainder().iter().enumerate() {
            let a = v.abs();
            acc[k] = if a > acc[k] { a } else { acc[k] };
        }
        let m = acc[0].max(acc[1]).max(acc[2].max(acc[3]));
        let skipped = |i: usize| i < col.len() && col[i].abs() >= m;
        if !skipped(skip[0]) && !skipped(skip[1]) {
            return m;
        }
        let mut m = 0.0f64;
        for (i, &v) in col.iter().enumerate() {
            if i != skip[0] && i != skip[1] {
                m = m.max(v.abs());
            }
        }
        m
    }
}

/// Factorize the symmetric matrix with entries (`rows[k]`, `cols[k]`, `vals[k]`) (0-based,
/// either triangle; duplicates are summed; an entry and its mirror must not both be given),
/// eliminating in `order` as far as the threshold `pivot_tol` allows.
pub fn factor(
    n: usize,
    rows: &[usize],
    cols: &[usize],
    vals: &[f64],
    order: &[usize],
    pivot_tol: f64,
) -> Result<Factorization, Singular> {
    // Columns of the full symmetric matrix: entry (r, c) is assembled by whichever of r and c
    // comes first in the order, so each off-diagonal entry is listed under that one only.
    let mut rank_of = vec![0usize; n];
    for (k, &v) in order.iter().enumerate() {
        rank_of[v] = k;
    }
    let mut diag = vec![0.0; n];
    let mut count = vec![0usize; n + 1];
    for (&r, &c) in rows.iter().zip(cols) {
        if r != c {
            count[if rank_of[r] < rank_of[c] { r } else { c }] += 1;
        }
    }
    let mut start = vec![0usize; n + 1];
    for v in 0..n {
        start[v + 1] = start[v] + count[v];
    }
    let mut fill = start.clone();
    let mut other = vec![0usize; start[n]];
    let mut value = vec![0.0; start[n]];
    for ((&r, &c), &a) in rows.iter().zip(cols).zip(vals) {
        if r == c {
            diag[r] += a;
        } else {
            let (first, second) = if rank_of[r] < rank_of[c] {
                (r, c)
            } else {
                (c, r)
            };
            other[fill[first]] = second;
            value[fill[first]] = a;
            fill[first] += 1;
        }
    }

    let u = pivot_tol.clamp(0.0, 0.5);
    let mut front = Front::new(n);
    let mut out = FactorData {
        pivot_vars: Vec::with_capacity(2 * n),
        d: Vec::with_capacity(3 * n),
        col_start: Vec::with_capacity(n + 1),
        l_rows: Vec::new(),
        l_vals: Vec::new(),
    };
    out.col_start.push(0);
    let mut stats = Stats::default();
    let mut pending: Vec<usize> = Vec::new();
    let mut scratch = Scratch::default();

    for &v in order {
        let s = front.slot_of(v);
        let d0 = front.at(s, s) + diag[v];
        front.set_sym(s, s, d0);
        for t in start[v]..start[v + 1] {
            let j = front.slot_of(other[t]);
            let s = front.slot[v] as usize;
            let a = front.at(j, s) + value[t];
            front.set_sym(j, s, a);
        }
        pending.push(v);
        eliminate_pending(
            &mut front,
            &mut pending,
            u,
            &mut out,
            &mut stats,
            &mut scratch,
        );
    }
    if !pending.is_empty() {
        return Err(Singular {
            rank: n - pending.len(),
        });
    }
    Ok(Factorization {
        data: out,
        negative: stats.negative,
        max_front: stats.max_front,
        delayed: stats.delayed,
        two_by_two: stats.two_by_two,
    })
}

#[derive(Default)]
struct Stats {
    negative: usize,
    max_front: usize,
    delayed: usize,
    two_by_two: usize,
}

#[derive(Default)]
struct Scratch {
    slots: Vec<usize>,
    a: Vec<f64>,
    b: Vec<f64>,
}

/// Eliminate every pending (fully summed) variable that has an acceptable pivot, newest first,
/// repeating while eliminations make earlier failures acceptable.
fn eliminate_pending(
    front: &mut Front,
    pending: &mut Vec<usize>,
    u: f64,
    out: &mut FactorData,
    stats: &mut Stats,
    scratch: &mut Scratch,
) {
    stats.max_front = stats.max_front.max(front.members.len());
    loop {
        let mut progress = false;
        let mut t = pending.len();
        while t > 0 {
            t -= 1;
            if t >= pending.len() {
                continue;
            }
            let p = pending[t];
            let s = front.slot[p] as usize;
            let d = front.at(s, s);
            let cmax = front.col_max(s, [s, usize::MAX]);
            if d != 0.0 && d.is_finite() && d.abs() >= u * cmax {
                pivot_1x1(front, s, out, stats, scratch);
                pending.swap_remove(t);
                progress = true;
                continue;
            }
            // 2×2 with the fully summed variable most strongly coupled to p.
            let partner = pending
                .iter()
                .enumerate()
                .filter(|&(k, _)| k != t)
                .map(|(k, &q)| (k, front.at(front.slot[q] as usize, s).abs()))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, coupling)) = partner
                && coupling > 0.0
            {
                let r = front.slot[pending[k]] as usize;
                if accept_2x2(front, s, r, u) {
                    pivot_2x2(front, s, r, out, stats, scratch);
                    let (hi, lo) = if k > t { (k, t) } else { (t, k) };
                    pending.swap_remove(hi);
                    pending.swap_remove(lo);
                    progress = true;
                    continue;
                }
            }
            stats.delayed += 1;
        }
        if !progress || pending.is_empty() {
            break;
        }
    }
}

/// MA27's test for a 2×2 pivot D on slots s, r: |D⁻¹| times the largest other entries of
/// the two columns stays within 1/u, so no entry of L exceeds 1/u.
fn accept_2x2(front: &Front, s: usize, r: usize, u: f64) -> bool {
    let (a, b, c) = (front.at(s, s), front.at(r, s), front.at(r, r));
    let det = a * c - b * b;
    if det == 0.0 || !det.is_finite() {
        return false;
    }
    let ms = front.col_max(s, [s, r]);
    let mr = front.col_max(r, [s, r]);
    let (e11, e12, e22) = ((c / det).abs(), (b / det).abs(), (a / det).abs());
    let lim = if u > 0.0 { 1.0 / u } else { f64::INFINITY };
    e11 * ms + e12 * mr <= lim && e12 * ms + e22 * mr <= lim
}

fn pivot_1x1(
    front: &mut Front,
    s: usize,
    out: &mut FactorData,
    stats: &mut Stats,
    sc: &mut Scratch,
) {
    let cap = front.cap;
    let len = front.members.len();
    let d = front.at(s, s);
    let dinv = 1.0 / d;
    // The pivot column, dense over the front (0 at the pivot itself), and its nonzero rows.
    sc.a.clear();
    sc.a.extend_from_slice(&front.m[s * cap..s * cap + len]);
    sc.a[s] = 0.0;
    sc.slots.clear();
    sc.slots.extend((0..len).filter(|&i| sc.a[i] != 0.0));
    // F[i][j] −= (F[i][s] F[j][s]) / d on the columns j where F[j][s] ≠ 0, every row at once
    // (contiguous, so it vectorizes). The product is formed as (f_i f_j) · (1/d), which is
    // the same number for (i, j) and (j, i), so the front stays exactly symmetric.
    for &j in &sc.slots {
        let fj = sc.a[j];
        let col = &mut front.m[j * cap..j * cap + len];
        for (c, &fi) in col.iter_mut().zip(&sc.a) {
            *c -= (fi * fj) * dinv;
        }
    }
    let var = front.members[s];
    out.pivot_vars.push(var as i32);
    out.pivot_vars.push(-1);
    out.d.extend_from_slice(&[d, 0.0, 0.0]);
    for &i in &sc.slots {
        out.l_rows.push(front.members[i] as i32);
        out.l_vals.push(sc.a[i] / d);
    }
    out.col_start.push(out.l_rows.len() as i32);
    if d < 0.0 {
        stats.negative += 1;
    }
    front.remove(s);
}

fn pivot_2x2(
    front: &mut Front,
    s: usize,
    r: usize,
    out: &mut FactorData,
    stats: &mut Stats,
    sc: &mut Scratch,
) {
    let cap = front.cap;
    let len = front.members.len();
    let (a, b, c) = (front.at(s, s), front.at(r, s), front.at(r, r));
    let det = a * c - b * b;
    sc.slots.clear();
    sc.a.clear();
    sc.b.clear();
    for i in 0..len {
        let (fs, fr) = (front.m[s * cap + i], front.m[r * cap + i]);
        if i != s && i != r && (fs != 0.0 || fr != 0.0) {
            sc.slots.push(i);
            sc.a.push(fs);
            sc.b.push(fr);
        }
    }
    // F[i][j] −= [F_is F_ir] D⁻¹ [F_js F_jr]ᵀ.
    for x in 0..sc.slots.len() {
        let i = sc.slots[x];
        let (fs, fr) = (sc.a[x], sc.b[x]);
        let ls = (c * fs - b * fr) / det;
        let lr = (a * fr - b * fs) / det;
        for y in 0..=x {
            let j = sc.slots[y];
            let v = front.m[j * cap + i] - (ls * sc.a[y] + lr * sc.b[y]);
            front.m[j * cap + i] = v;
            front.m[i * cap + j] = v;
        }
    }
    let (vs, vr) = (front.members[s], front.members[r]);
    out.pivot_vars.push(vs as i32);
    out.pivot_vars.push(vr as i32);
    out.d.extend_from_slice(&[a, b, c]);
    for x in 0..sc.slots.len() {
        out.l_rows.push(front.members[sc.slots[x]] as i32);
        out.l_vals.push((c * sc.a[x] - b * sc.b[x]) / det);
    }
    out.col_start.push(out.l_rows.len() as i32);
    for x in 0..sc.slots.len() {
        out.l_rows.push(front.members[sc.slots[x]] as i32);
        out.l_vals.push((a * sc.b[x] - b * sc.a[x]) / det);
    }
    out.col_start.push(out.l_rows.len() as i32);
    // Both eigenvalues of D are negative (det > 0, trace < 0), or one is (det < 0).
    stats.negative += if det < 0.0 {
        1
    } else if a + c < 0.0 {
        2
    } else {
        0
    };
    stats.two_by_two += 1;
    // Remove the higher slot first so the lower one keeps its index.
    front.remove(s.max(r));
    front.remove(s.min(r));
}

/// Borrowed view of a factor, from [`FactorData`] or from Ipopt's workspaces.
pub struct FactorView<'a> {
    pub pivot_vars: &'a [i32],
    pub d: &'a [f64],
    pub col_start: &'a [i32],
    pub l_rows: &'a [i32],
    pub l_vals: &'a [f64],
}

impl FactorData {
    pub fn view(&self) -> FactorView<'_> {
        FactorView {
            pivot_vars: &self.pivot_vars,
            d: &self.d,
            col_start: &self.col_start,
            l_rows: &self.l_rows,
            l_vals: &self.l_vals,
        }
    }
}

impl FactorView<'_> {
    /// Overwrite `x` (length n, original variable order) with A⁻¹ x.
    pub fn solve(&self, x: &mut [f64]) {
        let npiv = self.pivot_vars.len() / 2;
        let col = |k: usize| {
            let (s, e) = (self.col_start[k] as usize, self.col_start[k + 1] as usize);
            self.l_rows[s..e].iter().zip(&self.l_vals[s..e])
        };
        // L y = b.
        let mut k = 0;
        for t in 0..npiv {
            let p = self.pivot_vars[2 * t] as usize;
            let r = self.pivot_vars[2 * t + 1];
            let xp = x[p];
            for (&i, &l) in col(k) {
                x[i as usize] -= l * xp;
            }
            k += 1;
            if r >= 0 {
                let xr = x[r as usize];
                for (&i, &l) in col(k) {
                    x[i as usize] -= l * xr;
                }
                k += 1;
            }
        }
        // D z = y.
        for t in 0..npiv {
            let p = self.pivot_vars[2 * t] as usize;
            let r = self.pivot_vars[2 * t + 1];
            let d = &self.d[3 * t..3 * t + 3];
            if r < 0 {
                x[p] /= d[0];
            } else {
                let r = r as usize;
                let (a, b, c) = (d[0], d[1], d[2]);
                let det = a * c - b * b;
                let (yp, yr) = (x[p], x[r]);
                x[p] = (c * yp - b * yr) / det;
                x[r] = (a * yr - b * yp) / det;
            }
        }
        // Lᵀ x = z.
        for t in (0..npiv).rev() {
            let p = self.pivot_vars[2 * t] as usize;
            let r = self.pivot_vars[2 * t + 1];
            let dot = |k: usize, x: &[f64]| col(k).map(|(&i, &l)| l * x[i as usize]).sum::<f64>();
            if r >= 0 {
                k -= 2;
                let r = r as usize;
                let (sp, sr) = (dot(k, x), dot(k + 1, x));
                x[p] -= sp;
                x[r] -= sr;
            } else {
                k -= 1;
                let sp = dot(k, x);
                x[p] -= sp;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A KKT-like matrix [H, Jᵀ; J, 0] of a chain problem: H banded and indefinite, J with a
    /// few entries per row, one dense column coupling every constraint (like the time step).
    fn kkt(nv: usize, seed: u64) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nc = nv / 3;
        let n = nv + nc + 1;
        let (mut r, mut c, mut v) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..nv {
            r.push(i);
            c.push(i);
            v.push(rng.gen_range(-1.0..3.0));
            for j in i.saturating_sub(3)..i {
                r.push(i);
                c.push(j);
                v.push(rng.gen_range(-0.5..0.5));
            }
        }
        for k in 0..nc {
            for t in 0..3 {
                let var = (3 * k + t + rng.gen_range(0..2)).min(nv - 1);
                r.push(nv + k);
                c.push(var);
                v.push(rng.gen_range(0.5..2.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 });
            }
            r.push(n - 1);
            c.push(nv + k);
            v.push(rng.gen_range(-1.0..1.0));
        }
        r.push(n - 1);
        c.push(n - 1);
        v.push(0.3);
        (n, r, c, v)
    }

    fn dense(n: usize, r: &[usize], c: &[usize], v: &[f64]) -> nalgebra::DMatrix<f64> {
        let mut a = nalgebra::DMatrix::zeros(n, n);
        for ((&i, &j), &x) in r.iter().zip(c).zip(v) {
            a[(i, j)] += x;
            if i != j {
                a[(j, i)] += x;
            }
        }
        a
    }

    #[test]
    fn solves_and_counts_inertia_of_kkt_matrices() {
        for seed in 0..20 {
            let nv = 30 + 7 * seed as usize;
            let (n, r, c, v) = kkt(nv, seed);
            let ord = order(n, &r, &c);
            let mut sorted = ord.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "order is a permutation");
            let f = factor(n, &r, &c, &v, &ord, 1e-8).expect("nonsingular");
            let a = dense(n, &r, &c, &v);
            let eig = nalgebra::SymmetricEigen::new(a.clone()).eigenvalues;
            let neg = eig.iter().filter(|&&e| e < 0.0).count();
            assert_eq!(f.negative, neg, "seed {seed}: inertia");
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let b: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let mut x = b.clone();
            f.data.view().solve(&mut x);
            let ax = &a * nalgebra::DVector::from_vec(x.clone());
            let res = (0..n).map(|i| (ax[i] - b[i]).abs()).fold(0.0, f64::max);
            let cond = eig.iter().map(|e| e.abs()).fold(0.0, f64::max)
                / eig.iter().map(|e| e.abs()).fold(f64::INFINITY, f64::min);
            assert!(
                res < 1e-12 * cond.max(1.0),
                "seed {seed}: residual {res:e}, cond {cond:e}"
            );
        }
    }

    #[test]
    fn a_zero_diagonal_saddle_point_needs_delays_or_2x2_pivots() {
        // [[0, 1], [1, 0]] has no acceptable 1×1 pivot; [[0, 2, 0], [2, 1, 0], [0, 0, -3]].
        let f = factor(2, &[1], &[0], &[1.0], &[0, 1], 0.1).expect("2×2 pivot");
        assert_eq!((f.negative, f.two_by_two), (1, 1));
        let mut x = vec![3.0, 5.0];
        f.data.view().solve(&mut x);
        assert_eq!(x, vec![5.0, 3.0]);
        let f = factor(
            3,
            &[1, 1, 2],
            &[0, 1, 2],
            &[2.0, 1.0, -3.0],
            &[0, 1, 2],
            1e-8,
        )
        .unwrap();
        assert_eq!(f.negative, 2);
    }

    #[test]
    fn singular_matrices_are_reported() {
        // Rows 0 and 1 identical: [[1, 1], [1, 1]].
        let e = factor(2, &[0, 1, 1], &[0, 0, 1], &[1.0, 1.0, 1.0], &[0, 1], 1e-8).unwrap_err();
        assert_eq!(e.rank, 1);
        let e = factor(3, &[0], &[0], &[2.0], &[0, 1, 2], 1e-8).unwrap_err();
        assert_eq!(e.rank, 1);
    }

    #[test]
    fn order_puts_dense_rows_last_and_keeps_chains_narrow() {
        let (n, r, c, _) = kkt(300, 7);
        let ord = order(n, &r, &c);
        assert_eq!(*ord.last().unwrap(), n - 1, "the dense row is last");
        let (_, front) = symbolic_size(n, &r, &c, &ord);
        assert!(front < 30, "front {front}");
        let natural: Vec<usize> = (0..n).rev().collect();
        let (_, worst) = symbolic_size(n, &r, &c, &natural);
        assert!(
            worst > front,
            "reverse natural order front {worst} vs RCM {front}"
        );
    }
}
