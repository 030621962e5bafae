//! The staggered (MAC) grid of Harlow & Welch (1965): pressure at cell centres, each velocity
//! component at the centre of the cell faces normal to it. Cell (k, j, i) spans
//! [i·dx, (i+1)·dx] × [j·dy, (j+1)·dy] × [k·dz, (k+1)·dz] in domain coordinates (origin at the
//! south-west ground corner), so u(k, j, i) sits at (i·dx, (j+½)dy, (k+½)dz) for i = 0..=nx.

use super::boundary::SideKind;

/// What a face's normal velocity is governed by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Role {
    /// Held at zero: solid faces, ground, top (free slip), symmetry sides.
    Fixed = 0,
    /// Interior face between two fluid cells: advected, diffused, pressure-corrected.
    Open = 1,
    /// Boundary face where the wind enters: the inflow profile is imposed.
    Inflow = 2,
    /// Boundary face where the wind leaves: convective (advected) value, mass-corrected,
    /// pressure-corrected against p = 0 outside.
    Outflow = 3,
}

/// A velocity component, with its staggering.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Comp {
    U,
    V,
    W,
}

impl Comp {
    pub const ALL: [Comp; 3] = [Comp::U, Comp::V, Comp::W];

    /// Position of sample (0, 0, 0) in cell units: faces sit on the cell boundary along their
    /// own axis and at the cell centre along the others.
    #[inline]
    pub fn offset(self) -> [f64; 3] {
        match self {
            Comp::U => [0.0, 0.5, 0.5],
            Comp::V => [0.5, 0.0, 0.5],
            Comp::W => [0.5, 0.5, 0.0],
        }
    }

    #[inline]
    pub fn axis(self) -> usize {
        match self {
            Comp::U => 0,
            Comp::V => 1,
            Comp::W => 2,
        }
    }
}

#[derive(Clone, Debug)]
pub struct MacGrid {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    pub dx: f64,
    pub dy: f64,
    pub dz: f64,
    /// Fluid cells connected to the open sky; enclosed air pockets count as solid, because
    /// a pressure field there would be undetermined.
    pub fluid: Vec<bool>,
    /// Boundary kinds of the west, east, south and north sides.
    pub sides: [SideKind; 4],
    pub u_role: Vec<Role>,
    pub v_role: Vec<Role>,
    pub w_role: Vec<Role>,
}

/// Side order used everywhere: west, east, south, north.
pub const WEST: usize = 0;
pub const EAST: usize = 1;
pub const SOUTH: usize = 2;
pub const NORTH: usize = 3;

impl MacGrid {
    /// Build the grid from solid voxels `[nz][ny][nx]` (1 = building) and the side kinds.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        nx: usize,
        ny: usize,
        nz: usize,
        dx: f64,
        dy: f64,
        dz: f64,
        solid: &[u8],
        sides: [SideKind; 4],
    ) -> Self {
        assert_eq!(
            solid.len(),
            nx * ny * nz,
            "solid mask does not match the grid"
        );
        let fluid = connected_to_sky(nx, ny, nz, solid);
        let mut g = MacGrid {
            nx,
            ny,
            nz,
            dx,
            dy,
            dz,
            fluid,
            sides,
            u_role: Vec::new(),
            v_role: Vec::new(),
            w_role: Vec::new(),
        };
        g.assign_roles();
        g
    }

    #[inline]
    pub fn n_cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    #[inline]
    pub fn cell(&self, k: usize, j: usize, i: usize) -> usize {
        (k * self.ny + j) * self.nx + i
    }

    /// Sample counts (i, j, k) of a component's array.
    #[inline]
    pub fn dims(&self, c: Comp) -> [usize; 3] {
        match c {
            Comp::U => [self.nx + 1, self.ny, self.nz],
            Comp::V => [self.nx, self.ny + 1, self.nz],
            Comp::W => [self.nx, self.ny, self.nz + 1],
        }
    }

    #[inline]
    pub fn len(&self, c: Comp) -> usize {
        let d = self.dims(c);
        d[0] * d[1] * d[2]
    }

    #[inline]
    pub fn idx(&self, c: Comp, k: usize, j: usize, i: usize) -> usize {
        let d = self.dims(c);
        (k * d[1] + j) * d[0] + i
    }

    #[inline]
    pub fn spacing(&self) -> [f64; 3] {
        [self.dx, self.dy, self.dz]
    }

    #[inline]
    pub fn roles(&self, c: Comp) -> &[Role] {
        match c {
            Comp::U => &self.u_role,
            Comp::V => &self.v_role,
            Comp::W => &self.w_role,
        }
    }

    fn side_role(&self, side: usize, cell_fluid: bool) -> Role {
        if !cell_fluid {
            return Role::Fixed;
        }
        match self.sides[side] {
            SideKind::Inflow => Role::Inflow,
            SideKind::Outflow => Role::Outflow,
            SideKind::Symmetry => Role::Fixed,
        }
    }

    fn assign_roles(&mut self) {
        let (nx, ny, nz) = (self.nx, self.ny, self.nz);
        let f = |k: usize, j: usize, i: usize| self.fluid[(k * ny + j) * nx + i];
        let both = |a: bool, b: bool| if a && b { Role::Open } else { Role::Fixed };
        let mut u = vec![Role::Fixed; (nx + 1) * ny * nz];
        let mut v = vec![Role::Fixed; nx * (ny + 1) * nz];
        let mut w = vec![Role::Fixed; nx * ny * (nz + 1)];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..=nx {
                    u[(k * ny + j) * (nx + 1) + i] = if i == 0 {
                        self.side_role(WEST, f(k, j, 0))
                    } else if i == nx {
                        self.side_role(EAST, f(k, j, nx - 1))
                    } else {
                        both(f(k, j, i - 1), f(k, j, i))
                    };
                }
            }
            for j in 0..=ny {
                for i in 0..nx {
                    v[(k * (ny + 1) + j) * nx + i] = if j == 0 {
                        self.side_role(SOUTH, f(k, 0, i))
                    } else if j == ny {
                        self.side_role(NORTH, f(k, ny - 1, i))
                    } else {
                        both(f(k, j - 1, i), f(k, j, i))
                    };
                }
            }
        }
        // Ground (k = 0) and top (k = nz) stay Fixed: no flux through either.
        for k in 1..nz {
            for j in 0..ny {
                for i in 0..nx {
                    w[(k * ny + j) * nx + i] = both(f(k - 1, j, i), f(k, j, i));
                }
            }
        }
        self.u_role = u;
        self.v_role = v;
        self.w_role = w;
    }
}

/// Fluid cells reachable from the top layer through face neighbours (6-connectivity).
fn connected_to_sky(nx: usize, ny: usize, nz: usize, solid: &[u8]) -> Vec<bool> {
    let mut reached = vec![false; nx * ny * nz];
    let mut stack = Vec::new();
    let top = nz - 1;
    for j in 0..ny {
        for i in 0..nx {
            let c = (top * ny + j) * nx + i;
            if solid[c] == 0 {
                reached[c] = true;
                stack.push((top, j, i));
            }
        }
    }
    while let Some((k, j, i)) = stack.pop() {
        let mut visit = |k: usize, j: usize, i: usize| {
            let c = (k * ny + j) * nx + i;
            if solid[c] == 0 && !reached[c] {
                reached[c] = true;
                stack.push((k, j, i));
            }
        };
        if i > 0 {
            visit(k, j, i - 1);
        }
        if i + 1 < nx {
            visit(k, j, i + 1);
        }
        if j > 0 {
            visit(k, j - 1, i);
        }
        if j + 1 < ny {
            visit(k, j + 1, i);
        }
        if k > 0 {
            visit(k - 1, j, i);
        }
        if k + 1 < nz {
            visit(k + 1, j, i);
        }
    }
    reached
}

/// The three staggered velocity arrays.
#[derive(Clone, Debug, PartialEq)]
pub struct Velocity {
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub w: Vec<f64>,
}

impl Velocity {
    pub fn zeros(g: &MacGrid) -> Self {
        Velocity {
            u: vec![0.0; g.len(Comp::U)],
            v: vec![0.0; g.len(Comp::V)],
            w: vec![0.0; g.len(Comp::W)],
        }
    }

    #[inline]
    pub fn comp(&self, c: Comp) -> &[f64] {
        match c {
            Comp::U => &self.u,
            Comp::V => &self.v,
            Comp::W => &self.w,
        }
    }

    #[inline]
    pub fn comp_mut(&mut self, c: Comp) -> &mut Vec<f64> {
        match c {
            Comp::U => &mut self.u,
            Comp::V => &mut self.v,
            Comp::W => &mut self.w,
        }
    }

    /// Velocity at the centre of cell (k, j, i): the mean of the two faces on each axis.
    #[inline]
    pub fn at_centre(&self, g: &MacGrid, k: usize, j: usize, i: usize) -> [f64; 3] {
        [
            0.5 * (self.u[g.idx(Comp::U, k, j, i)] + self.u[g.idx(Comp::U, k, j, i + 1)]),
            0.5 * (self.v[g.idx(Comp::V, k, j, i)] + self.v[g.idx(Comp::V, k, j + 1, i)]),
            0.5 * (self.w[g.idx(Comp::W, k, j, i)] + self.w[g.idx(Comp::W, k + 1, j, i)]),
        ]
    }

    pub fn all_finite(&self) -> bool {
        self.u
            .iter()
            .chain(&self.v)
            .chain(&self.w)
            .all(|x| x.is_finite())
    }
}
