//! geowind's LDLᵀ ([`super::ldl`]) behind HSL MA27's Fortran interface, registered with
//! Ipopt's linear-solver loader (`LSL_setMA27`, declared in the `HSLLoader.h` that Debian's
//! coinor-libipopt-dev installs). Ipopt then drives it exactly as it drives MA27 when asked
//! for `linear_solver ma27`: MA27AD once per structure (here: the ordering and the workspace
//! sizes), MA27BD per factorization, MA27CD per right-hand side.
//!
//! Everything lives in the arrays Ipopt passes: the order in IKEEP, the factor in IW (its
//! integer part, behind a small header) and A (its reals), so the routines keep no state and
//! may run in several threads at once. No panic crosses into C: a caught one is reported as
//! an error flag (factorization) or a NaN solution (solve), which Ipopt treats as a failed
//! step.
//!
//! The argument lists follow the HSL MA27 documentation (and HSLLoader.h); only what Ipopt's
//! Ma27TSolverInterface reads is filled: INFO(1) flag, INFO(2) error detail, INFO(5)/(6)
//! storage estimates, INFO(12)/(13) compressions (always 0), INFO(15) negative eigenvalues.

use super::ldl;
use std::os::raw::{c_double, c_int};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Identifies a factor written by [`ma27bd`] in IW.
const MAGIC: c_int = 0x4757_4C44; // "GWLD"
/// IW header: magic, n, pivots, columns, L entries, max front, negative eigenvalues, spare.
const HEADER: usize = 8;

/// MA27ID: default controls. CNTL(1) = 0.1 is MA27's pivot threshold (Ipopt overrides it
/// with `ma27_pivtol`).
unsafe extern "C" fn ma27id(icntl: *mut c_int, cntl: *mut c_double) {
    // SAFETY: MA27's documented lengths, ICNTL(30) and CNTL(5), which Ipopt allocates.
    unsafe {
        std::slice::from_raw_parts_mut(icntl, 30).fill(0);
        let c = std::slice::from_raw_parts_mut(cntl, 5);
        c.fill(0.0);
        c[0] = 0.1;
        c[1] = 1.0;
    }
}

/// Entries of a triplet list as 0-based (row, column), or None if one is out of range.
fn triplets(n: usize, irn: &[c_int], icn: &[c_int]) -> Option<(Vec<usize>, Vec<usize>)> {
    let mut r = Vec::with_capacity(irn.len());
    let mut c = Vec::with_capacity(icn.len());
    for (&i, &j) in irn.iter().zip(icn) {
        if i < 1 || j < 1 || i as usize > n || j as usize > n {
            return None;
        }
        r.push(i as usize - 1);
        c.push(j as usize - 1);
    }
    Some((r, c))
}

/// MA27AD: analysis. Writes the elimination order to IKEEP(1..N) and the recommended real
/// and integer workspace sizes to INFO(5), INFO(6).
#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn ma27ad(
    n: *mut c_int,
    nz: *mut c_int,
    irn: *const c_int,
    icn: *const c_int,
    _iw: *mut c_int,
    _liw: *mut c_int,
    ikeep: *mut c_int,
    _iw1: *mut c_int,
    nsteps: *mut c_int,
    _iflag: *mut c_int,
    _icntl: *mut c_int,
    _cntl: *mut c_double,
    info: *mut c_int,
    ops: *mut c_double,
) {
    // SAFETY: MA27's documented argument lengths: IRN, ICN of NZ entries, IKEEP of 3N,
    // INFO(20); Ipopt allocates them so.
    unsafe {
        let info = std::slice::from_raw_parts_mut(info, 20);
        info.fill(0);
        let (n, nz) = (*n, *nz);
        if n < 1 || nz < 0 {
            info[0] = -1;
            return;
        }
        let (n, nz) = (n as usize, nz as usize);
        let irn = std::slice::from_raw_parts(irn, nz);
        let icn = std::slice::from_raw_parts(icn, nz);
        let ikeep = std::slice::from_raw_parts_mut(ikeep, 3 * n);
        let result = catch_unwind(AssertUnwindSafe(|| {
            let (r, c) = triplets(n, irn, icn)?;
            let order = ldl::order(n, &r, &c);
            let (l_entries, front) = ldl::symbolic_size(n, &r, &c, &order);
            Some((order, l_entries, front))
        }));
        match result {
            Ok(Some((order, l_entries, front))) => {
                for (k, &v) in order.iter().enumerate() {
                    ikeep[k] = v as c_int + 1;
                }
                ikeep[n..].fill(0);
                *nsteps = 1;
                let reals = 3 * n + l_entries;
                let ints = HEADER + 2 * n + n + 1 + l_entries;
                info[4] = reals.max(nz).min(c_int::MAX as usize) as c_int;
                info[5] = ints.min(c_int::MAX as usize) as c_int;
                *ops = (l_entries * front) as f64;
            }
            Ok(None) => info[0] = 1,
            Err(_) => info[0] = -99,
        }
    }
}

/// MA27BD: numerical factorization of the NZ values in A(1..NZ), in the order of IKEEP.
/// INFO(1) = 0 on success, −3 / −4 when LIW / LA is too small (INFO(2) the size needed),
/// 3 when the matrix is singular (INFO(2) its rank), −99 on an internal error.
#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn ma27bd(
    n: *mut c_int,
    nz: *mut c_int,
    irn: *const c_int,
    icn: *const c_int,
    a: *mut c_double,
    la: *mut c_int,
    iw: *mut c_int,
    liw: *mut c_int,
    ikeep: *mut c_int,
    _nsteps: *mut c_int,
    maxfrt: *mut c_int,
    _iw1: *mut c_int,
    _icntl: *mut c_int,
    cntl: *mut c_double,
    info: *mut c_int,
) {
    // SAFETY: as in ma27ad, plus A of LA reals and IW of LIW integers, as Ipopt allocates.
    unsafe {
        let info = std::slice::from_raw_parts_mut(info, 20);
        info.fill(0);
        let (nn, nnz, la, liw) = (*n, *nz, *la, *liw);
        if nn < 1 || nnz < 0 || la < nnz || liw < 0 {
            info[0] = -1;
            return;
        }
        let (n, nz, la, liw) = (nn as usize, nnz as usize, la as usize, liw as usize);
        let irn = std::slice::from_raw_parts(irn, nz);
        let icn = std::slice::from_raw_parts(icn, nz);
        let a = std::slice::from_raw_parts_mut(a, la);
        let iw = std::slice::from_raw_parts_mut(iw, liw);
        let ikeep = std::slice::from_raw_parts(ikeep, 3 * n);
        let pivot_tol = *cntl;
        let result = catch_unwind(AssertUnwindSafe(|| {
            let (r, c) = triplets(n, irn, icn)?;
            let order: Vec<usize> = ikeep[..n].iter().map(|&v| (v - 1) as usize).collect();
            Some(ldl::factor(n, &r, &c, &a[..nz], &order, pivot_tol))
        }));
        let f = match result {
            Ok(Some(Ok(f))) => f,
            Ok(Some(Err(s))) => {
                info[0] = 3;
                info[1] = s.rank as c_int;
                return;
            }
            Ok(None) => {
                info[0] = 1;
                return;
            }
            Err(_) => {
                info[0] = -99;
                return;
            }
        };
        let d = &f.data;
        let npiv = d.pivot_vars.len() / 2;
        let ncols = d.col_start.len() - 1;
        let nl = d.l_rows.len();
        let need_iw = HEADER + 2 * npiv + ncols + 1 + nl;
        let need_a = 3 * npiv + nl;
        if need_iw > liw || need_iw > c_int::MAX as usize {
            info[0] = -3;
            info[1] = need_iw.min(c_int::MAX as usize) as c_int;
            return;
        }
        if need_a > la {
            info[0] = -4;
            info[1] = need_a.min(c_int::MAX as usize) as c_int;
            return;
        }
        iw[..HEADER].copy_from_slice(&[
            MAGIC,
            n as c_int,
            npiv as c_int,
            ncols as c_int,
            nl as c_int,
            f.max_front as c_int,
            f.negative as c_int,
            0,
        ]);
        let mut at = HEADER;
        for part in [&d.pivot_vars[..], &d.col_start[..], &d.l_rows[..]] {
            iw[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        a[..3 * npiv].copy_from_slice(&d.d);
        a[3 * npiv..need_a].copy_from_slice(&d.l_vals);
        *maxfrt = f.max_front.max(1) as c_int;
        info[14] = f.negative as c_int;
        info[8] = nl as c_int;
    }
}

/// MA27CD: solve with the factor in A and IW, overwriting RHS(1..N) with the solution.
#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn ma27cd(
    n: *mut c_int,
    a: *mut c_double,
    la: *mut c_int,
    iw: *mut c_int,
    liw: *mut c_int,
    _w: *mut c_double,
    _maxfrt: *mut c_int,
    rhs: *mut c_double,
    _iw1: *mut c_int,
    _nsteps: *mut c_int,
    _icntl: *mut c_int,
    _cntl: *mut c_double,
) {
    // SAFETY: the arrays of the last ma27bd call, and RHS of N reals.
    unsafe {
        let n = (*n).max(0) as usize;
        let rhs = std::slice::from_raw_parts_mut(rhs, n);
        let a = std::slice::from_raw_parts(a, (*la).max(0) as usize);
        let iw = std::slice::from_raw_parts(iw, (*liw).max(0) as usize);
        let ok = catch_unwind(AssertUnwindSafe(|| match view(iw, a, n) {
            Some(v) => {
                v.solve(rhs);
                true
            }
            None => false,
        }));
        if !matches!(ok, Ok(true)) {
            rhs.fill(f64::NAN);
        }
    }
}

/// The factor stored in IW and A, if the header is intact.
fn view<'a>(iw: &'a [c_int], a: &'a [f64], n: usize) -> Option<ldl::FactorView<'a>> {
    let h = iw.get(..HEADER)?;
    if h[0] != MAGIC || h[1] as usize != n {
        return None;
    }
    let (npiv, ncols, nl) = (h[2] as usize, h[3] as usize, h[4] as usize);
    let mut at = HEADER;
    let mut take = |len: usize| {
        let s = iw.get(at..at + len);
        at += len;
        s
    };
    let pivot_vars = take(2 * npiv)?;
    let col_start = take(ncols + 1)?;
    let l_rows = take(nl)?;
    Some(ldl::FactorView {
        pivot_vars,
        d: a.get(..3 * npiv)?,
        col_start,
        l_rows,
        l_vals: a.get(3 * npiv..3 * npiv + nl)?,
    })
}

static REGISTER: std::sync::Once = std::sync::Once::new();

/// Make Ipopt's `linear_solver ma27` run geowind's LDLᵀ (idempotent, process-wide).
pub fn register() {
    REGISTER.call_once(|| {
        // SAFETY: the four routines have the argument lists of HSLLoader.h's ma27*_t types.
        unsafe { super::ffi::LSL_setMA27(ma27ad, ma27bd, ma27cd, ma27id) };
    });
}

/// Whether [`register`] has run in this process.
pub fn registered() -> bool {
    REGISTER.is_completed()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Fortran-interface round trip on a 4 × 4 indefinite matrix, 1-based lower triangle.
    #[test]
    fn analyse_factor_solve_through_the_ma27_interface() {
        // A = [[4, 1, 0, 0], [1, 0, 2, 0], [0, 2, -1, 1], [0, 0, 1, 3]]
        let mut n: c_int = 4;
        let mut nz: c_int = 7;
        let irn = [1, 2, 2, 3, 3, 4, 4];
        let icn = [1, 1, 2, 2, 3, 3, 4];
        let vals = [4.0, 1.0, 0.0, 2.0, -1.0, 1.0, 3.0];
        let mut icntl = [0; 30];
        let mut cntl = [0.0; 5];
        let mut info = [0; 20];
        let (mut nsteps, mut iflag, mut ops) = (0, 0, 0.0);
        let mut ikeep = [0; 12];
        let mut iw1 = [0; 8];
        let mut liw: c_int = 100;
        let mut iw = vec![0; 100];
        unsafe {
            ma27id(icntl.as_mut_ptr(), cntl.as_mut_ptr());
            ma27ad(
                &mut n,
                &mut nz,
                irn.as_ptr(),
                icn.as_ptr(),
                iw.as_mut_ptr(),
                &mut liw,
                ikeep.as_mut_ptr(),
                iw1.as_mut_ptr(),
                &mut nsteps,
                &mut iflag,
                icntl.as_mut_ptr(),
                cntl.as_mut_ptr(),
                info.as_mut_ptr(),
                &mut ops,
            );
        }
        assert_eq!(info[0], 0);
        assert!(nsteps >= 1 && info[4] >= 7 && info[5] > 0);
        // Too small an A first: −4 with the size needed.
        let mut la: c_int = 7;
        let mut a = vals.to_vec();
        let mut maxfrt = 0;
        let call_bd = |a: &mut Vec<f64>,
                       la: &mut c_int,
                       iw: &mut Vec<c_int>,
                       liw: &mut c_int,
                       info: &mut [c_int; 20],
                       maxfrt: &mut c_int,
                       cntl: &mut [f64; 5],
                       icntl: &mut [c_int; 30],
                       ikeep: &mut [c_int; 12]| unsafe {
            let (mut n, mut nz, mut ns, mut iw1) = (4, 7, 1, [0; 8]);
            ma27bd(
                &mut n,
                &mut nz,
                irn.as_ptr(),
                icn.as_ptr(),
                a.as_mut_ptr(),
                la,
                iw.as_mut_ptr(),
                liw,
                ikeep.as_mut_ptr(),
                &mut ns,
                maxfrt,
                iw1.as_mut_ptr(),
                icntl.as_mut_ptr(),
                cntl.as_mut_ptr(),
                info.as_mut_ptr(),
            );
        };
        call_bd(
            &mut a,
            &mut la,
            &mut iw,
            &mut liw,
            &mut info,
            &mut maxfrt,
            &mut cntl,
            &mut icntl,
            &mut ikeep,
        );
        assert_eq!(info[0], -4);
        let need = info[1];
        la = need;
        a = vals.to_vec();
        a.resize(need as usize, 0.0);
        call_bd(
            &mut a,
            &mut la,
            &mut iw,
            &mut liw,
            &mut info,
            &mut maxfrt,
            &mut cntl,
            &mut icntl,
            &mut ikeep,
        );
        assert_eq!(info[0], 0);
        // Eigenvalues of A: two negative? det and the dense check below decide.
        let dense = nalgebra::DMatrix::from_row_slice(
            4,
            4,
            &[
                4.0, 1.0, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 2.0, -1.0, 1.0, 0.0, 0.0, 1.0, 3.0,
            ],
        );
        let neg = nalgebra::SymmetricEigen::new(dense.clone())
            .eigenvalues
            .iter()
            .filter(|&&e| e < 0.0)
            .count();
        assert_eq!(info[14] as usize, neg);
        let b = [1.0, 2.0, 3.0, 4.0];
        let mut x = b;
        let mut w = [0.0; 8];
        unsafe {
            let (mut n, mut ns, mut iw1) = (4, 1, [0; 8]);
            ma27cd(
                &mut n,
                a.as_mut_ptr(),
                &mut la,
                iw.as_mut_ptr(),
                &mut liw,
                w.as_mut_ptr(),
                &mut maxfrt,
                x.as_mut_ptr(),
                iw1.as_mut_ptr(),
                &mut ns,
                icntl.as_mut_ptr(),
                cntl.as_mut_ptr(),
            );
        }
        let ax = &dense * nalgebra::DVector::from_column_slice(&x);
        for i in 0..4 {
            approx::assert_abs_diff_eq!(ax[i], b[i], epsilon = 1e-12);
        }
    }
}
