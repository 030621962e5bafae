//! A safe wrapper around the Ipopt interior-point solver (C interface, Ipopt ≥ 3.11).
//!
//! Describe a problem  min f(x)  s.t.  g_L ≤ g(x) ≤ g_U,  x_L ≤ x ≤ x_U  by implementing [`Nlp`],
//! then call [`solve`]. Bounds of ±∞ (`f64::INFINITY`) mean "no bound". The Jacobian of g is
//! sparse: [`Nlp::jacobian_structure`] lists the (row, column) of every entry once, and
//! [`Nlp::jacobian_values`] fills the values in that order. Without a Hessian
//! ([`Nlp::hessian_structure`] returning `None`) Ipopt runs its limited-memory quasi-Newton
//! approximation.
//!
//! Callbacks never unwind into C: a panic inside one is caught, the solve is stopped at the next
//! iteration, and [`solve`] returns an error carrying the panic message. Solver outcomes
//! (converged, infeasible, iteration limit, …) come back as [`Status`]; use
//! [`Solution::into_success`] where anything but convergence must be an error.
//!
//! Thread safety: see docs/ipopt.md.

pub mod ffi;
pub mod ldl;
mod ma27;

pub use ma27::register as register_ldl;

use crate::error::{Error, Result};
use std::ffi::CString;
use std::os::raw::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};

/// A nonlinear program for Ipopt. Evaluation methods return `false` (or `None`) when the point
/// cannot be evaluated (Ipopt then shortens the step).
pub trait Nlp {
    fn num_variables(&self) -> usize;
    fn num_constraints(&self) -> usize;
    /// Fill x_L and x_U (length n).
    fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]);
    /// Fill g_L and g_U (length m). Equal entries make an equality constraint.
    fn constraint_bounds(&self, lower: &mut [f64], upper: &mut [f64]);
    /// Fill the starting point (length n).
    fn initial_point(&self, x: &mut [f64]);
    fn objective(&mut self, x: &[f64]) -> Option<f64>;
    fn objective_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> bool;
    fn constraints(&mut self, x: &[f64], g: &mut [f64]) -> bool;
    /// (row, column) of each structurally nonzero Jacobian entry, 0-based, each pair once.
    fn jacobian_structure(&self) -> Vec<(usize, usize)>;
    /// Jacobian values in the order of [`Nlp::jacobian_structure`].
    fn jacobian_values(&mut self, x: &[f64], values: &mut [f64]) -> bool;
    /// (row, column) with row ≥ column of the Lagrangian Hessian's lower triangle, or `None`
    /// to use the limited-memory approximation.
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        None
    }
    /// Values of obj_factor·∇²f + Σ_k λ_k ∇²g_k in the order of [`Nlp::hessian_structure`].
    fn hessian_values(
        &mut self,
        _x: &[f64],
        _obj_factor: f64,
        _lambda: &[f64],
        _values: &mut [f64],
    ) -> bool {
        false
    }
}

/// Ipopt's `ApplicationReturnStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Status {
    SolveSucceeded,
    SolvedToAcceptableLevel,
    InfeasibleProblemDetected,
    SearchDirectionBecomesTooSmall,
    DivergingIterates,
    UserRequestedStop,
    FeasiblePointFound,
    MaximumIterationsExceeded,
    RestorationFailed,
    ErrorInStepComputation,
    MaximumCpuTimeExceeded,
    NotEnoughDegreesOfFreedom,
    InvalidProblemDefinition,
    InvalidOption,
    InvalidNumberDetected,
    UnrecoverableException,
    NonIpoptExceptionThrown,
    InsufficientMemory,
    InternalError,
    /// A code this wrapper does not know (a newer Ipopt).
    Unknown(i32),
}

impl Status {
    pub fn from_code(code: i32) -> Self {
        use ffi::status::*;
        match code {
            SOLVE_SUCCEEDED => Status::SolveSucceeded,
            SOLVED_TO_ACCEPTABLE_LEVEL => Status::SolvedToAcceptableLevel,
            INFEASIBLE_PROBLEM_DETECTED => Status::InfeasibleProblemDetected,
            SEARCH_DIRECTION_BECOMES_TOO_SMALL => Status::SearchDirectionBecomesTooSmall,
            DIVERGING_ITERATES => Status::DivergingIterates,
            USER_REQUESTED_STOP => Status::UserRequestedStop,
            FEASIBLE_POINT_FOUND => Status::FeasiblePointFound,
            MAXIMUM_ITERATIONS_EXCEEDED => Status::MaximumIterationsExceeded,
            RESTORATION_FAILED => Status::RestorationFailed,
            ERROR_IN_STEP_COMPUTATION => Status::ErrorInStepComputation,
            MAXIMUM_CPUTIME_EXCEEDED => Status::MaximumCpuTimeExceeded,
            NOT_ENOUGH_DEGREES_OF_FREEDOM => Status::NotEnoughDegreesOfFreedom,
            INVALID_PROBLEM_DEFINITION => Status::InvalidProblemDefinition,
            INVALID_OPTION => Status::InvalidOption,
            INVALID_NUMBER_DETECTED => Status::InvalidNumberDetected,
            UNRECOVERABLE_EXCEPTION => Status::UnrecoverableException,
            NONIPOPT_EXCEPTION_THROWN => Status::NonIpoptExceptionThrown,
            INSUFFICIENT_MEMORY => Status::InsufficientMemory,
            INTERNAL_ERROR => Status::InternalError,
            other => Status::Unknown(other),
        }
    }

    /// Converged to the requested or to the acceptable tolerance.
    pub fn is_success(self) -> bool {
        matches!(
            self,
            Status::SolveSucceeded | Status::SolvedToAcceptableLevel
        )
    }
}

/// An option value for Ipopt.
#[derive(Debug, Clone, PartialEq)]
pub enum OptionValue {
    Num(f64),
    Int(i32),
    Str(String),
}

/// Ipopt options, applied in order. [`Options::default`] silences Ipopt's console output.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    entries: Vec<(String, OptionValue)>,
}

impl Default for Options {
    fn default() -> Self {
        Options::empty().int("print_level", 0).str("sb", "yes")
    }
}

impl Options {
    /// No options at all (Ipopt prints its banner and iteration log).
    pub fn empty() -> Self {
        Options {
            entries: Vec::new(),
        }
    }

    pub fn num(mut self, key: &str, value: f64) -> Self {
        self.entries.push((key.into(), OptionValue::Num(value)));
        self
    }

    pub fn int(mut self, key: &str, value: i32) -> Self {
        self.entries.push((key.into(), OptionValue::Int(value)));
        self
    }

    pub fn str(mut self, key: &str, value: &str) -> Self {
        self.entries
            .push((key.into(), OptionValue::Str(value.into())));
        self
    }

    fn has(&self, key: &str) -> bool {
        self.entries.iter().any(|(k, _)| k == key)
    }

    /// Whether the solve may run beside others in this process: the last `linear_solver`
    /// given is geowind's LDLᵀ (registered as "ma27" by [`Options::linear_solver`]; HSL's own
    /// MA27 is never loaded once it is registered).
    fn thread_safe(&self) -> bool {
        let last = self
            .entries
            .iter()
            .rev()
            .find(|(k, _)| k == "linear_solver");
        matches!(last, Some((_, OptionValue::Str(v))) if v == "ma27") && ma27::registered()
    }

    /// Factorize the KKT systems with `solver`.
    pub fn linear_solver(self, solver: LinearSolver) -> Self {
        match solver {
            LinearSolver::Mumps => self.str("linear_solver", "mumps"),
            LinearSolver::GeowindLdl => {
                register_ldl();
                // Ipopt would otherwise look for HSL's MC19 scaling in libhsl.so.
                self.str("linear_solver", "ma27")
                    .str("linear_system_scaling", "none")
            }
        }
    }
}

/// Sparse symmetric indefinite solver for Ipopt's KKT systems.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinearSolver {
    /// MUMPS 5 as Debian builds Ipopt with it (not safe in several threads at once).
    Mumps,
    /// geowind's frontal LDLᵀ ([`ldl`]) through Ipopt's MA27 interface.
    #[default]
    GeowindLdl,
}

/// The outcome of one solve.
#[derive(Debug, Clone)]
pub struct Solution {
    pub status: Status,
    /// Final iterate.
    pub x: Vec<f64>,
    pub objective: f64,
    /// g(x) at the final iterate.
    pub constraints: Vec<f64>,
    /// Constraint multipliers λ.
    pub constraint_multipliers: Vec<f64>,
    /// Ipopt iterations (restoration iterations included).
    pub iterations: usize,
}

impl Solution {
    /// The solution if Ipopt converged, otherwise a numerical-failure error naming the status.
    pub fn into_success(self, what: &str) -> Result<Solution> {
        if self.status.is_success() {
            Ok(self)
        } else {
            Err(Error::Numerical(format!(
                "{what}: Ipopt stopped with {:?} after {} iterations (objective {:.6e})",
                self.status, self.iterations, self.objective
            )))
        }
    }
}

struct Context<'a> {
    nlp: &'a mut dyn Nlp,
    n: usize,
    m: usize,
    jac_structure: Vec<(usize, usize)>,
    hess_structure: Vec<(usize, usize)>,
    panic_message: Option<String>,
    iterations: usize,
}

/// Run `body` on the context behind `user_data`, turning a panic into FALSE and a saved message.
fn guarded(user_data: ffi::UserDataPtr, body: impl FnOnce(&mut Context) -> bool) -> ffi::Bool {
    // SAFETY: `solve` passes a pointer to a live Context as user_data, and Ipopt calls back only
    // from inside IpoptSolve, on the calling thread, one callback at a time.
    let ctx = unsafe { &mut *(user_data as *mut Context) };
    if ctx.panic_message.is_some() {
        return ffi::FALSE;
    }
    match catch_unwind(AssertUnwindSafe(|| body(ctx))) {
        Ok(true) => ffi::TRUE,
        Ok(false) => ffi::FALSE,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "non-string panic payload".into());
            ctx.panic_message = Some(msg);
            ffi::FALSE
        }
    }
}

/// SAFETY (for the slice helpers): Ipopt passes arrays of the advertised lengths.
unsafe fn input<'a>(p: *const f64, len: usize) -> &'a [f64] {
    if len == 0 {
        &[]
    } else {
        unsafe { std::slice::from_raw_parts(p, len) }
    }
}

unsafe fn output<'a, T>(p: *mut T, len: usize) -> &'a mut [T] {
    if len == 0 {
        &mut []
    } else {
        unsafe { std::slice::from_raw_parts_mut(p, len) }
    }
}

extern "C" fn eval_f(
    _n: ffi::Index,
    x: *mut f64,
    _new_x: ffi::Bool,
    obj: *mut f64,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    guarded(user_data, |ctx| {
        let x = unsafe { input(x, ctx.n) };
        match ctx.nlp.objective(x) {
            Some(f) => {
                unsafe { *obj = f };
                true
            }
            None => false,
        }
    })
}

extern "C" fn eval_grad_f(
    _n: ffi::Index,
    x: *mut f64,
    _new_x: ffi::Bool,
    grad: *mut f64,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    guarded(user_data, |ctx| {
        let (x, grad) = unsafe { (input(x, ctx.n), output(grad, ctx.n)) };
        ctx.nlp.objective_gradient(x, grad)
    })
}

extern "C" fn eval_g(
    _n: ffi::Index,
    x: *mut f64,
    _new_x: ffi::Bool,
    _m: ffi::Index,
    g: *mut f64,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    guarded(user_data, |ctx| {
        let (x, g) = unsafe { (input(x, ctx.n), output(g, ctx.m)) };
        ctx.nlp.constraints(x, g)
    })
}

fn write_structure(pairs: &[(usize, usize)], rows: *mut ffi::Index, cols: *mut ffi::Index) {
    let (rows, cols) = unsafe { (output(rows, pairs.len()), output(cols, pairs.len())) };
    for (k, &(r, c)) in pairs.iter().enumerate() {
        rows[k] = r as ffi::Index;
        cols[k] = c as ffi::Index;
    }
}

extern "C" fn eval_jac_g(
    _n: ffi::Index,
    x: *mut f64,
    _new_x: ffi::Bool,
    _m: ffi::Index,
    _nele: ffi::Index,
    rows: *mut ffi::Index,
    cols: *mut ffi::Index,
    values: *mut f64,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    guarded(user_data, |ctx| {
        if values.is_null() {
            write_structure(&ctx.jac_structure, rows, cols);
            true
        } else {
            let nnz = ctx.jac_structure.len();
            let (x, values) = unsafe { (input(x, ctx.n), output(values, nnz)) };
            ctx.nlp.jacobian_values(x, values)
        }
    })
}

extern "C" fn eval_h(
    _n: ffi::Index,
    x: *mut f64,
    _new_x: ffi::Bool,
    obj_factor: f64,
    _m: ffi::Index,
    lambda: *mut f64,
    _new_lambda: ffi::Bool,
    _nele: ffi::Index,
    rows: *mut ffi::Index,
    cols: *mut ffi::Index,
    values: *mut f64,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    guarded(user_data, |ctx| {
        if values.is_null() {
            write_structure(&ctx.hess_structure, rows, cols);
            true
        } else {
            let nnz = ctx.hess_structure.len();
            let (x, lambda, values) =
                unsafe { (input(x, ctx.n), input(lambda, ctx.m), output(values, nnz)) };
            ctx.nlp.hessian_values(x, obj_factor, lambda, values)
        }
    })
}

#[allow(clippy::too_many_arguments)]
extern "C" fn intermediate(
    _alg_mod: ffi::Index,
    iter_count: ffi::Index,
    _obj: f64,
    _inf_pr: f64,
    _inf_du: f64,
    _mu: f64,
    _d_norm: f64,
    _reg: f64,
    _alpha_du: f64,
    _alpha_pr: f64,
    _ls: ffi::Index,
    user_data: ffi::UserDataPtr,
) -> ffi::Bool {
    // Returning FALSE after a callback panicked stops Ipopt with User_Requested_Stop.
    guarded(user_data, |ctx| {
        ctx.iterations = iter_count.max(0) as usize;
        true
    })
}

fn check_structure(pairs: &[(usize, usize)], rows: usize, cols: usize, what: &str) -> Result<()> {
    if let Some(&(r, c)) = pairs.iter().find(|&&(r, c)| r >= rows || c >= cols) {
        return Err(Error::Numerical(format!(
            "{what} entry ({r}, {c}) lies outside the {rows}×{cols} matrix"
        )));
    }
    Ok(())
}

fn to_index(v: usize, what: &str) -> Result<ffi::Index> {
    ffi::Index::try_from(v)
        .map_err(|_| Error::Numerical(format!("{what} = {v} exceeds Ipopt's int")))
}

/// Frees the Ipopt problem on every exit path.
struct ProblemHandle(ffi::IpoptProblem);

impl Drop for ProblemHandle {
    fn drop(&mut self) {
        // SAFETY: created by CreateIpoptProblem, freed exactly once here.
        unsafe { ffi::FreeIpoptProblem(self.0) }
    }
}

/// Serializes the Ipopt solves that use MUMPS: Ipopt 3.11 with MUMPS is not safe to run from
/// several threads at once (docs/ipopt.md). Solves with geowind's LDLᵀ do not take it.
static IPOPT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Solve `nlp` with `options`. Errors are setup problems (bad structure, rejected option) and
/// panics inside callbacks; every solver outcome, failures included, is a [`Solution`].
/// Concurrent calls from several threads run in parallel with [`LinearSolver::GeowindLdl`] and
/// wait for each other otherwise (see [`IPOPT_LOCK`]).
pub fn solve(nlp: &mut dyn Nlp, options: &Options) -> Result<Solution> {
    if options.thread_safe() {
        return solve_unlocked(nlp, options);
    }
    // A poisoned lock only means another solve panicked outside the callbacks; Ipopt holds no
    // state between solves, so carrying on is safe.
    let _guard = IPOPT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    solve_unlocked(nlp, options)
}

fn solve_unlocked(nlp: &mut dyn Nlp, options: &Options) -> Result<Solution> {
    let n = nlp.num_variables();
    let m = nlp.num_constraints();
    if n == 0 {
        return Err(Error::Numerical("the NLP has no variables".into()));
    }
    let (mut x_l, mut x_u) = (vec![0.0; n], vec![0.0; n]);
    nlp.variable_bounds(&mut x_l, &mut x_u);
    let (mut g_l, mut g_u) = (vec![0.0; m], vec![0.0; m]);
    nlp.constraint_bounds(&mut g_l, &mut g_u);
    let mut x = vec![0.0; n];
    nlp.initial_point(&mut x);
    let jac_structure = nlp.jacobian_structure();
    check_structure(&jac_structure, m, n, "Jacobian")?;
    let hess = nlp.hessian_structure();
    let limited_memory = hess.is_none();
    let hess_structure = hess.unwrap_or_default();
    check_structure(&hess_structure, n, n, "Hessian")?;
    if let Some(&(r, c)) = hess_structure.iter().find(|&&(r, c)| r < c) {
        return Err(Error::Numerical(format!(
            "Hessian entry ({r}, {c}) is above the diagonal; give the lower triangle (row ≥ column)"
        )));
    }

    // SAFETY: the arrays have the lengths given; Ipopt copies the bounds.
    let raw = unsafe {
        ffi::CreateIpoptProblem(
            to_index(n, "variables")?,
            x_l.as_mut_ptr(),
            x_u.as_mut_ptr(),
            to_index(m, "constraints")?,
            g_l.as_mut_ptr(),
            g_u.as_mut_ptr(),
            to_index(jac_structure.len(), "Jacobian entries")?,
            to_index(hess_structure.len(), "Hessian entries")?,
            0,
            eval_f,
            eval_g,
            eval_grad_f,
            eval_jac_g,
            eval_h,
        )
    };
    if raw.is_null() {
        return Err(Error::Numerical(
            "Ipopt rejected the problem definition (CreateIpoptProblem returned null)".into(),
        ));
    }
    let problem = ProblemHandle(raw);

    let mut all = options.clone();
    if limited_memory && !all.has("hessian_approximation") {
        all = all.str("hessian_approximation", "limited-memory");
    }
    for (key, value) in &all.entries {
        let bad = || Error::bad_arg("ipopt option", format!("'{key}' contains a NUL byte"), "");
        let k = CString::new(key.as_str()).map_err(|_| bad())?;
        // SAFETY: Ipopt reads the NUL-terminated strings and copies them.
        let ok = unsafe {
            match value {
                OptionValue::Num(v) => ffi::AddIpoptNumOption(problem.0, k.as_ptr() as *mut _, *v),
                OptionValue::Int(v) => ffi::AddIpoptIntOption(problem.0, k.as_ptr() as *mut _, *v),
                OptionValue::Str(v) => {
                    let v = CString::new(v.as_str()).map_err(|_| bad())?;
                    ffi::AddIpoptStrOption(problem.0, k.as_ptr() as *mut _, v.as_ptr() as *mut _)
                }
            }
        };
        if ok == ffi::FALSE {
            return Err(Error::bad_arg(
                "ipopt option",
                format!("Ipopt rejected option '{key}' = {value:?}"),
                "check the option name and value type in the Ipopt options reference",
            ));
        }
    }
    // SAFETY: problem is live; the callback has the header's signature.
    unsafe { ffi::SetIntermediateCallback(problem.0, intermediate) };

    let mut ctx = Context {
        nlp,
        n,
        m,
        jac_structure,
        hess_structure,
        panic_message: None,
        iterations: 0,
    };
    let mut g = vec![0.0; m];
    let mut mult_g = vec![0.0; m];
    let mut objective = f64::NAN;
    // SAFETY: all buffers have the lengths Ipopt expects; ctx outlives the call.
    let code = unsafe {
        ffi::IpoptSolve(
            problem.0,
            x.as_mut_ptr(),
            g.as_mut_ptr(),
            &mut objective,
            mult_g.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            &mut ctx as *mut Context as *mut c_void,
        )
    };
    drop(problem);
    if let Some(msg) = ctx.panic_message {
        return Err(Error::Numerical(format!(
            "an NLP callback panicked, solve aborted: {msg}"
        )));
    }
    Ok(Solution {
        status: Status::from_code(code),
        x,
        objective,
        constraints: g,
        constraint_multipliers: mult_g,
        iterations: ctx.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    /// Hock–Schittkowski problem 71:
    /// min x0 x3 (x0 + x1 + x2) + x2  s.t.  x0 x1 x2 x3 ≥ 25,  Σ x_i² = 40,  1 ≤ x ≤ 5.
    pub(crate) struct Hs071 {
        pub exact_hessian: bool,
    }

    impl Nlp for Hs071 {
        fn num_variables(&self) -> usize {
            4
        }
        fn num_constraints(&self) -> usize {
            2
        }
        fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower.fill(1.0);
            upper.fill(5.0);
        }
        fn constraint_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower.copy_from_slice(&[25.0, 40.0]);
            upper.copy_from_slice(&[f64::INFINITY, 40.0]);
        }
        fn initial_point(&self, x: &mut [f64]) {
            x.copy_from_slice(&[1.0, 5.0, 5.0, 1.0]);
        }
        fn objective(&mut self, x: &[f64]) -> Option<f64> {
            Some(x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2])
        }
        fn objective_gradient(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            g[0] = x[3] * (2.0 * x[0] + x[1] + x[2]);
            g[1] = x[0] * x[3];
            g[2] = x[0] * x[3] + 1.0;
            g[3] = x[0] * (x[0] + x[1] + x[2]);
            true
        }
        fn constraints(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            g[0] = x[0] * x[1] * x[2] * x[3];
            g[1] = x.iter().map(|v| v * v).sum();
            true
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            (0..2).flat_map(|r| (0..4).map(move |c| (r, c))).collect()
        }
        fn jacobian_values(&mut self, x: &[f64], v: &mut [f64]) -> bool {
            v[0] = x[1] * x[2] * x[3];
            v[1] = x[0] * x[2] * x[3];
            v[2] = x[0] * x[1] * x[3];
            v[3] = x[0] * x[1] * x[2];
            for c in 0..4 {
                v[4 + c] = 2.0 * x[c];
            }
            true
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            self.exact_hessian
                .then(|| (0..4).flat_map(|r| (0..=r).map(move |c| (r, c))).collect())
        }
        fn hessian_values(&mut self, x: &[f64], s: f64, l: &[f64], v: &mut [f64]) -> bool {
            // Lower triangle row by row: (0,0) (1,0) (1,1) (2,0) (2,1) (2,2) (3,0) … (3,3).
            v[0] = s * 2.0 * x[3] + l[1] * 2.0;
            v[1] = s * x[3] + l[0] * x[2] * x[3];
            v[2] = l[1] * 2.0;
            v[3] = s * x[3] + l[0] * x[1] * x[3];
            v[4] = l[0] * x[0] * x[3];
            v[5] = l[1] * 2.0;
            v[6] = s * (2.0 * x[0] + x[1] + x[2]) + l[0] * x[1] * x[2];
            v[7] = s * x[0] + l[0] * x[0] * x[2];
            v[8] = s * x[0] + l[0] * x[0] * x[1];
            v[9] = l[1] * 2.0;
            true
        }
    }

    pub(crate) const HS071_F: f64 = 17.014_017_3;
    pub(crate) const HS071_X: [f64; 4] = [1.0, 4.742_999_6, 3.821_149_9, 1.379_408_3];

    fn check_hs071(s: &Solution) {
        assert_eq!(s.status, Status::SolveSucceeded);
        assert_abs_diff_eq!(s.objective, HS071_F, epsilon = 1e-6);
        for (a, b) in s.x.iter().zip(HS071_X) {
            assert_abs_diff_eq!(*a, b, epsilon = 1e-5);
        }
        assert_abs_diff_eq!(s.constraints[1], 40.0, epsilon = 1e-7);
    }

    #[test]
    fn hs071_with_exact_hessian() {
        let s = solve(
            &mut Hs071 {
                exact_hessian: true,
            },
            &Options::default(),
        )
        .unwrap();
        eprintln!(
            "HS071 exact Hessian: f = {:.7}, x = {:?}, {} iterations",
            s.objective, s.x, s.iterations
        );
        check_hs071(&s);
        assert!(s.iterations > 0 && s.iterations < 30);
    }

    #[test]
    fn hs071_with_both_linear_solvers() {
        for ls in [LinearSolver::Mumps, LinearSolver::GeowindLdl] {
            let s = solve(
                &mut Hs071 {
                    exact_hessian: true,
                },
                &Options::default().linear_solver(ls),
            )
            .unwrap();
            eprintln!(
                "HS071 {ls:?}: f = {:.9}, {} iterations",
                s.objective, s.iterations
            );
            check_hs071(&s);
        }
    }

    #[test]
    fn hs071_with_limited_memory_hessian() {
        let s = solve(
            &mut Hs071 {
                exact_hessian: false,
            },
            &Options::default(),
        )
        .unwrap();
        eprintln!(
            "HS071 L-BFGS: f = {:.7}, x = {:?}, {} iterations",
            s.objective, s.x, s.iterations
        );
        check_hs071(&s);
    }

    /// x0 + x1 ≥ 3 with 0 ≤ x ≤ 1: no feasible point.
    struct Infeasible;

    impl Nlp for Infeasible {
        fn num_variables(&self) -> usize {
            2
        }
        fn num_constraints(&self) -> usize {
            1
        }
        fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower.fill(0.0);
            upper.fill(1.0);
        }
        fn constraint_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower[0] = 3.0;
            upper[0] = f64::INFINITY;
        }
        fn initial_point(&self, x: &mut [f64]) {
            x.fill(0.5);
        }
        fn objective(&mut self, x: &[f64]) -> Option<f64> {
            Some(x[0] * x[0] + x[1] * x[1])
        }
        fn objective_gradient(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            g[0] = 2.0 * x[0];
            g[1] = 2.0 * x[1];
            true
        }
        fn constraints(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            g[0] = x[0] + x[1];
            true
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            vec![(0, 0), (0, 1)]
        }
        fn jacobian_values(&mut self, _x: &[f64], v: &mut [f64]) -> bool {
            v.fill(1.0);
            true
        }
    }

    #[test]
    fn infeasible_problem_is_reported_as_failure() {
        let s = solve(&mut Infeasible, &Options::default()).unwrap();
        eprintln!(
            "infeasible: {:?} after {} iterations",
            s.status, s.iterations
        );
        assert!(!s.status.is_success(), "{:?}", s.status);
        let e = s.into_success("test").unwrap_err();
        assert!(e.to_string().contains("numerical failure"), "{e}");
    }

    struct Panics;

    impl Nlp for Panics {
        fn num_variables(&self) -> usize {
            1
        }
        fn num_constraints(&self) -> usize {
            0
        }
        fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower[0] = -1.0;
            upper[0] = 1.0;
        }
        fn constraint_bounds(&self, _lower: &mut [f64], _upper: &mut [f64]) {}
        fn initial_point(&self, x: &mut [f64]) {
            x[0] = 0.5;
        }
        fn objective(&mut self, x: &[f64]) -> Option<f64> {
            Some(x[0] * x[0])
        }
        fn objective_gradient(&mut self, _x: &[f64], _g: &mut [f64]) -> bool {
            panic!("gradient exploded on purpose")
        }
        fn constraints(&mut self, _x: &[f64], _g: &mut [f64]) -> bool {
            true
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            Vec::new()
        }
        fn jacobian_values(&mut self, _x: &[f64], _v: &mut [f64]) -> bool {
            true
        }
    }

    #[test]
    fn panic_in_callback_is_an_error_not_an_abort() {
        let e = solve(&mut Panics, &Options::default()).unwrap_err();
        assert!(e.to_string().contains("exploded on purpose"), "{e}");
    }

    /// A sparse problem big enough that MUMPS does real work:
    /// min Σ (x_i − sin i)²  s.t.  x_i² + x_{i+1}² ≤ 1, exact Hessian.
    struct Chain {
        n: usize,
    }

    impl Nlp for Chain {
        fn num_variables(&self) -> usize {
            self.n
        }
        fn num_constraints(&self) -> usize {
            self.n - 1
        }
        fn variable_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower.fill(-2.0);
            upper.fill(2.0);
        }
        fn constraint_bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower.fill(f64::NEG_INFINITY);
            upper.fill(1.0);
        }
        fn initial_point(&self, x: &mut [f64]) {
            x.fill(0.1);
        }
        fn objective(&mut self, x: &[f64]) -> Option<f64> {
            Some(
                x.iter()
                    .enumerate()
                    .map(|(i, v)| (v - (i as f64).sin()).powi(2))
                    .sum(),
            )
        }
        fn objective_gradient(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            for (i, v) in x.iter().enumerate() {
                g[i] = 2.0 * (v - (i as f64).sin());
            }
            true
        }
        fn constraints(&mut self, x: &[f64], g: &mut [f64]) -> bool {
            for i in 0..self.n - 1 {
                g[i] = x[i] * x[i] + x[i + 1] * x[i + 1];
            }
            true
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            (0..self.n - 1).flat_map(|i| [(i, i), (i, i + 1)]).collect()
        }
        fn jacobian_values(&mut self, x: &[f64], v: &mut [f64]) -> bool {
            for i in 0..self.n - 1 {
                v[2 * i] = 2.0 * x[i];
                v[2 * i + 1] = 2.0 * x[i + 1];
            }
            true
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            Some((0..self.n).map(|i| (i, i)).collect())
        }
        fn hessian_values(&mut self, _x: &[f64], s: f64, l: &[f64], v: &mut [f64]) -> bool {
            for i in 0..self.n {
                let left = if i > 0 { l[i - 1] } else { 0.0 };
                let right = if i < self.n - 1 { l[i] } else { 0.0 };
                v[i] = 2.0 * s + 2.0 * (left + right);
            }
            true
        }
    }

    /// Solve HS071 and Chain on `threads` threads, `rounds` times each, with `solver`, and
    /// count results that differ bitwise from a serial reference.
    fn parallel_mismatches(
        threads: usize,
        rounds: usize,
        solver: fn(&mut dyn Nlp, &Options) -> Result<Solution>,
        linear_solver: LinearSolver,
    ) -> usize {
        let opts = Options::default().linear_solver(linear_solver);
        let ref_hs = solve(
            &mut Hs071 {
                exact_hessian: true,
            },
            &opts,
        )
        .unwrap();
        let ref_chain = solve(&mut Chain { n: 2000 }, &opts).unwrap();
        assert_eq!(ref_chain.status, Status::SolveSucceeded);
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let (ref_hs, ref_chain, opts) = (&ref_hs, &ref_chain, &opts);
                    scope.spawn(move || {
                        let mut bad = 0;
                        for r in 0..rounds {
                            let s = if (t + r) % 2 == 0 {
                                solver(
                                    &mut Hs071 {
                                        exact_hessian: true,
                                    },
                                    opts,
                                )
                                .map(|s| s.x != ref_hs.x || s.status != ref_hs.status)
                            } else {
                                solver(&mut Chain { n: 2000 }, opts)
                                    .map(|s| s.x != ref_chain.x || s.status != ref_chain.status)
                            };
                            bad += usize::from(s.unwrap_or(true));
                        }
                        bad
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).sum()
        })
    }

    /// geowind-ldl solves run side by side without the lock (what `geowind plan` relies on
    /// for its threads) and must still match serial solves bit for bit.
    #[test]
    fn parallel_ldl_solves_without_the_lock_match_serial() {
        assert_eq!(
            parallel_mismatches(4, 10, solve, LinearSolver::GeowindLdl),
            0
        );
    }

    #[test]
    fn parallel_solves_through_the_lock_match_serial() {
        assert_eq!(parallel_mismatches(4, 10, solve, LinearSolver::Mumps), 0);
    }

    /// The experiment behind docs/ipopt.md: the same, bypassing the process-wide lock. It can
    /// crash the test process, so it runs only on request:
    /// `cargo test --lib ipopt::tests::experiment_unlocked -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn experiment_unlocked_parallel_solves() {
        let bad = parallel_mismatches(8, 50, solve_unlocked, LinearSolver::Mumps);
        eprintln!("unlocked parallel solves: {bad} of 400 differ from serial");
    }

    /// The same with geowind's LDLᵀ, which keeps no state outside Ipopt's arrays:
    /// `cargo test --release --lib ipopt::tests::experiment_unlocked_ldl -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn experiment_unlocked_ldl_parallel_solves() {
        let bad = parallel_mismatches(8, 50, solve_unlocked, LinearSolver::GeowindLdl);
        eprintln!("unlocked parallel solves with geowind-ldl: {bad} of 400 differ from serial");
        assert_eq!(bad, 0);
    }

    /// Heavier run of the locked path, for docs/ipopt.md:
    /// `cargo test --lib ipopt::tests::experiment_locked -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn experiment_locked_parallel_solves() {
        let bad = parallel_mismatches(8, 50, solve, LinearSolver::Mumps);
        eprintln!("locked parallel solves: {bad} of 400 differ from serial");
        assert_eq!(bad, 0);
    }

    #[test]
    fn unknown_option_is_rejected() {
        let opts = Options::default().num("no_such_option_xyz", 1.0);
        let e = solve(
            &mut Hs071 {
                exact_hessian: true,
            },
            &opts,
        )
        .unwrap_err();
        assert!(e.to_string().contains("no_such_option_xyz"), "{e}");
    }
}
