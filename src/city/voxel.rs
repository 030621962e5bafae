//! Height map → 3D occupancy on the standard grid. A cell is solid when its centre lies below
//! the roof of its column: (k + ½)·dz < h(j, i). This keeps the voxel volume unbiased
//! (a 10 m building on 1.5 m layers fills 7 layers: centres 0.75 … 9.75 m).

use super::{HeightMap, Voxels};
use crate::error::{Error, Result};
use crate::grid::Grid3;
use rayon::prelude::*;

/// Number of layers of thickness `dz` needed to reach `top` metres.
pub fn layers_for(top: f64, dz: f64) -> usize {
    ((top / dz) - 1e-9).ceil().max(1.0) as usize
}

pub fn voxelize(h: &HeightMap, dz: f64, top: f64) -> Result<Voxels> {
    if !(dz.is_finite() && dz > 0.0) {
        return Err(Error::bad_arg(
            "--dz",
            format!("{dz} is not a positive layer thickness"),
            "give the vertical cell size in metres, e.g. --dz 1.5",
        ));
    }
    if !(top.is_finite() && top > 0.0) {
        return Err(Error::bad_arg(
            "--top",
            format!("{top} is not a positive domain height"),
            "give the domain height in metres, e.g. --top 150",
        ));
    }
    let nz = layers_for(top, dz);
    let grid = Grid3 {
        nx: h.nx,
        ny: h.ny,
        nz,
        dx: h.dx,
        dy: h.dy,
        dz,
        origin: [h.origin[0], h.origin[1], 0.0],
    };
    crate::memory::ensure_fits(
        &format!("a {}×{}×{} voxel grid", grid.nx, grid.ny, grid.nz),
        grid.len() as u64,
        "lower --top, or use coarser cells (--cell, --dz)",
    )?;
    let layer = h.nx * h.ny;
    let mut solid = vec![0u8; grid.len()];
    solid
        .par_chunks_mut(layer)
        .enumerate()
        .for_each(|(k, out)| {
            let zc = ((k as f64 + 0.5) * dz) as f32;
            for (o, &hh) in out.iter_mut().zip(&h.heights) {
                *o = u8::from(zc < hh);
            }
        });
    Ok(Voxels { grid, solid })
}

/// Roof height of each column of a voxel city (top of its highest solid cell), for statistics.
pub fn heights_of(v: &Voxels) -> HeightMap {
    let g = &v.grid;
    let mut h = HeightMap::new(g.nx, g.ny, g.dx, g.dy);
    h.origin = [g.origin[0], g.origin[1]];
    for k in 0..g.nz {
        let top = ((k + 1) as f64 * g.dz) as f32;
        for j in 0..g.ny {
            for i in 0..g.nx {
                if v.solid[g.idx(k, j, i)] != 0 {
                    h.heights[j * g.nx + i] = top;
                }
            }
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_metre_building_fills_seven_layers() {
        let mut h = HeightMap::new(3, 2, 4.0, 4.0);
        h.heights[1] = 10.0;
        let v = voxelize(&h, 1.5, 15.0).unwrap();
        assert_eq!(v.grid.nz, 10);
        let col: Vec<u8> = (0..10).map(|k| v.solid[v.grid.idx(k, 0, 1)]).collect();
        assert_eq!(col, vec![1, 1, 1, 1, 1, 1, 1, 0, 0, 0]);
        assert_eq!(v.solid.iter().map(|&s| s as usize).sum::<usize>(), 7);
    }

    #[test]
    fn layers_reach_top() {
        assert_eq!(layers_for(150.0, 1.5), 100);
        assert_eq!(layers_for(150.1, 1.5), 101);
    }
}
