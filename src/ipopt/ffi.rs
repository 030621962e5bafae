//! Raw bindings to Ipopt's C interface (`coin/IpStdCInterface.h`, Ipopt 3.11), written by hand
//! from the installed header. Nothing here is safe to call directly: use [`super::solve`].

#![allow(non_camel_case_types)]

use std::os::raw::{c_char, c_int, c_void};

pub type Number = f64;
pub type Index = c_int;
pub type Int = c_int;
pub type Bool = c_int;
pub type UserDataPtr = *mut c_void;

pub const TRUE: Bool = 1;
pub const FALSE: Bool = 0;

/// Opaque `struct IpoptProblemInfo`.
#[repr(C)]
pub struct IpoptProblemInfo {
    _private: [u8; 0],
}
pub type IpoptProblem = *mut IpoptProblemInfo;

pub type Eval_F_CB = extern "C" fn(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    obj_value: *mut Number,
    user_data: UserDataPtr,
) -> Bool;

pub type Eval_Grad_F_CB = extern "C" fn(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    grad_f: *mut Number,
    user_data: UserDataPtr,
) -> Bool;

pub type Eval_G_CB = extern "C" fn(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    m: Index,
    g: *mut Number,
    user_data: UserDataPtr,
) -> Bool;

/// Called first with `values` null to ask for the structure (iRow, jCol), then with `x` to ask
/// for the values in that order.
pub type Eval_Jac_G_CB = extern "C" fn(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    m: Index,
    nele_jac: Index,
    i_row: *mut Index,
    j_col: *mut Index,
    values: *mut Number,
    user_data: UserDataPtr,
) -> Bool;

/// Same protocol as the Jacobian; lower triangle of the Lagrangian Hessian
/// obj_factor ∇²f + Σ λ_k ∇²g_k.
pub type Eval_H_CB = extern "C" fn(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    obj_factor: Number,
    m: Index,
    lambda: *mut Number,
    new_lambda: Bool,
    nele_hess: Index,
    i_row: *mut Index,
    j_col: *mut Index,
    values: *mut Number,
    user_data: UserDataPtr,
) -> Bool;

/// Called once per iteration; returning FALSE stops the solve with User_Requested_Stop.
pub type Intermediate_CB = extern "C" fn(
    alg_mod: Index,
    iter_count: Index,
    obj_value: Number,
    inf_pr: Number,
    inf_du: Number,
    mu: Number,
    d_norm: Number,
    regularization_size: Number,
    alpha_du: Number,
    alpha_pr: Number,
    ls_trials: Index,
    user_data: UserDataPtr,
) -> Bool;

/// `enum ApplicationReturnStatus` of `IpReturnCodes_inc.h`.
pub mod status {
    pub const SOLVE_SUCCEEDED: i32 = 0;
    pub const SOLVED_TO_ACCEPTABLE_LEVEL: i32 = 1;
    pub const INFEASIBLE_PROBLEM_DETECTED: i32 = 2;
    pub const SEARCH_DIRECTION_BECOMES_TOO_SMALL: i32 = 3;
    pub const DIVERGING_ITERATES: i32 = 4;
    pub const USER_REQUESTED_STOP: i32 = 5;
    pub const FEASIBLE_POINT_FOUND: i32 = 6;
    pub const MAXIMUM_ITERATIONS_EXCEEDED: i32 = -1;
    pub const RESTORATION_FAILED: i32 = -2;
    pub const ERROR_IN_STEP_COMPUTATION: i32 = -3;
    pub const MAXIMUM_CPUTIME_EXCEEDED: i32 = -4;
    pub const NOT_ENOUGH_DEGREES_OF_FREEDOM: i32 = -10;
    pub const INVALID_PROBLEM_DEFINITION: i32 = -11;
    pub const INVALID_OPTION: i32 = -12;
    pub const INVALID_NUMBER_DETECTED: i32 = -13;
    pub const UNRECOVERABLE_EXCEPTION: i32 = -100;
    pub const NONIPOPT_EXCEPTION_THROWN: i32 = -101;
    pub const INSUFFICIENT_MEMORY: i32 = -102;
    pub const INTERNAL_ERROR: i32 = -199;
}

unsafe extern "C" {
    /// Returns null if the problem is malformed (e.g. n < 1). Bounds arrays are copied.
    pub fn CreateIpoptProblem(
        n: Index,
        x_l: *mut Number,
        x_u: *mut Number,
        m: Index,
        g_l: *mut Number,
        g_u: *mut Number,
        nele_jac: Index,
        nele_hess: Index,
        index_style: Index,
        eval_f: Eval_F_CB,
        eval_g: Eval_G_CB,
        eval_grad_f: Eval_Grad_F_CB,
        eval_jac_g: Eval_Jac_G_CB,
        eval_h: Eval_H_CB,
    ) -> IpoptProblem;

    pub fn FreeIpoptProblem(ipopt_problem: IpoptProblem);

    pub fn AddIpoptStrOption(
        ipopt_problem: IpoptProblem,
        keyword: *mut c_char,
        val: *mut c_char,
    ) -> Bool;
    pub fn AddIpoptNumOption(
        ipopt_problem: IpoptProblem,
        keyword: *mut c_char,
        val: Number,
    ) -> Bool;
    pub fn AddIpoptIntOption(ipopt_problem: IpoptProblem, keyword: *mut c_char, val: Int) -> Bool;

    pub fn SetIntermediateCallback(
        ipopt_problem: IpoptProblem,
        intermediate_cb: Intermediate_CB,
    ) -> Bool;

    /// Returns an `ApplicationReturnStatus`; `g`, `obj_val` and the multipliers may be null.
    pub fn IpoptSolve(
        ipopt_problem: IpoptProblem,
        x: *mut Number,
        g: *mut Number,
        obj_val: *mut Number,
        mult_g: *mut Number,
        mult_x_l: *mut Number,
        mult_x_u: *mut Number,
        user_data: UserDataPtr,
    ) -> c_int;
}

/// HSL MA27's routines as Ipopt's linear-solver loader calls them (`HSLLoader.h`, installed
/// by coinor-libipopt-dev; Fortran calling convention: every argument by pointer).
pub type Ma27adFn = unsafe extern "C" fn(
    n: *mut c_int,
    nz: *mut c_int,
    irn: *const c_int,
    icn: *const c_int,
    iw: *mut c_int,
    liw: *mut c_int,
    ikeep: *mut c_int,
    iw1: *mut c_int,
    nsteps: *mut c_int,
    iflag: *mut c_int,
    icntl: *mut c_int,
    cntl: *mut f64,
    info: *mut c_int,
    ops: *mut f64,
);
pub type Ma27bdFn = unsafe extern "C" fn(
    n: *mut c_int,
    nz: *mut c_int,
    irn: *const c_int,
    icn: *const c_int,
    a: *mut f64,
    la: *mut c_int,
    iw: *mut c_int,
    liw: *mut c_int,
    ikeep: *mut c_int,
    nsteps: *mut c_int,
    maxfrt: *mut c_int,
    iw1: *mut c_int,
    icntl: *mut c_int,
    cntl: *mut f64,
    info: *mut c_int,
);
pub type Ma27cdFn = unsafe extern "C" fn(
    n: *mut c_int,
    a: *mut f64,
    la: *mut c_int,
    iw: *mut c_int,
    liw: *mut c_int,
    w: *mut f64,
    maxfrt: *mut c_int,
    rhs: *mut f64,
    iw1: *mut c_int,
    nsteps: *mut c_int,
    icntl: *mut c_int,
    cntl: *mut f64,
);
pub type Ma27idFn = unsafe extern "C" fn(icntl: *mut c_int, cntl: *mut f64);

unsafe extern "C" {
    /// Ipopt's linear-solver loader: use these routines for `linear_solver ma27` instead of
    /// loading them from libhsl.so.
    pub fn LSL_setMA27(ma27ad: Ma27adFn, ma27bd: Ma27bdFn, ma27cd: Ma27cdFn, ma27id: Ma27idFn);
}
