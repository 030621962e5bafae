//! Building footprints as polygons and their rasterization onto a height map by cell-centre
//! coverage. Shared by the synthetic-city generator and the GeoJSON/CityJSON importers.

use super::HeightMap;

/// A point in the city frame, metres.
pub type P = [f64; 2];

/// A building footprint: one or more rings combined by the even–odd rule (a courtyard building
/// is an outer ring and an inner ring), with one roof height.
#[derive(Debug, Clone, PartialEq)]
pub struct Building {
    pub rings: Vec<Vec<P>>,
    pub height: f32,
}

/// Burn footprints into `hm`: a cell takes the height of the tallest footprint covering its
/// centre (existing heights are kept where they are taller).
pub fn rasterize(buildings: &[Building], hm: &mut HeightMap) {
    for b in buildings {
        rasterize_with(&b.rings, hm, |_, _| b.height);
    }
}

/// Burn one polygon (rings combined by the even–odd rule) into `hm` with a height that may vary
/// over it (a sloped roof): every cell whose centre (x, y) lies inside takes
/// max(existing, height(x, y)).
pub fn rasterize_with(rings: &[Vec<P>], hm: &mut HeightMap, height: impl Fn(f64, f64) -> f32) {
    let (ox, oy, dx, dy) = (hm.origin[0], hm.origin[1], hm.dx, hm.dy);
    let mut xs: Vec<f64> = Vec::new();
    let (mut y0, mut y1) = (f64::MAX, f64::MIN);
    for p in rings.iter().flatten() {
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    // Rows whose centre lies within [y0, y1].
    let j0 = ((y0 - oy) / dy - 0.5).ceil().max(0.0);
    let j1 = ((y1 - oy) / dy - 0.5).floor().min(hm.ny as f64 - 1.0);
    if j1 < j0 {
        return;
    }
    for j in j0 as usize..=j1 as usize {
        let y = oy + (j as f64 + 0.5) * dy;
        xs.clear();
        for ring in rings {
            let n = ring.len();
            for k in 0..n {
                let (a, c) = (ring[k], ring[(k + 1) % n]);
                if (a[1] > y) != (c[1] > y) {
                    xs.push(a[0] + (y - a[1]) * (c[0] - a[0]) / (c[1] - a[1]));
                }
            }
        }
        xs.sort_by(f64::total_cmp);
        // Even–odd: centres in [x0, x1) of each crossing pair are inside.
        for pair in xs.chunks_exact(2) {
            let i0 = ((pair[0] - ox) / dx - 0.5).ceil().max(0.0);
            let i1 = (((pair[1] - ox) / dx - 0.5).ceil() - 1.0).min(hm.nx as f64 - 1.0);
            if i1 < i0 {
                continue;
            }
            let row = j * hm.nx;
            for i in i0 as usize..=i1 as usize {
                let h = height(ox + (i as f64 + 0.5) * dx, y);
                let c = &mut hm.heights[row + i];
                *c = c.max(h);
            }
        }
    }
}
