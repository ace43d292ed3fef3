//! Parametric sensitivities of a converged collocation solution by the implicit
//! function theorem (issue 14; MODEL.md 8): how the optimum z*(p) of
//! min J(z; p) s.t. g(z; p) = 0, z_L ≤ z ≤ z_U moves with the midsole
//! parameters p, without re-solving.
//!
//! At a KKT point with multipliers λ (IPOPT's convention: L = J + λᵀg, and
//! ∇J + ∇gᵀλ − z_L + z_U = 0 with bound multipliers z_L, z_U ≥ 0), with the active
//! bounds held as equalities, differentiating the KKT conditions in p gives
//!
//! ```text
//! [ ∇²_zz L   ∇_z gᵀ ] [ dz/dp ]     [ ∂(∇_z L)/∂p ]
//! [ ∇_z g     0      ] [ dλ/dp ] = − [ ∂g/∂p       ]      (free variables only)
//! ```
//!
//! K is the problem's exact Hessian (σ = 1, the solution's λ) and constraint
//! Jacobian; the right-hand sides come from the model's parameter partials
//! ([`ParametricDynamics`]): the dynamics rows through f(x_{i+1}; p), the
//! objective through the tracked GRF outputs y(x_i; p) (J depends on p explicitly
//! only there; effort and regularisation do not). K is factorised
//! once for all parameters. dJ*/dp = ∂L/∂p by the envelope theorem; the
//! derivative along the path, ∇J·dz/dp + ∂J/∂p, is returned as a check.
//!
//! Bounds: a variable with equal bounds is fixed and left out. Every other
//! variable stays in K with the curvature its bound multipliers add in IPOPT's
//! primal-dual system, Σ_j = z_L,j/(z_j − l_j) + z_U,j/(u_j − z_j), on the
//! diagonal (the sensitivity system of sIPOPT, Pirnay, López-Negrete & Biegler
//! 2012, at the final barrier parameter). For an active bound Σ_j ≈ z_L,j²/μ is
//! many decades above the Hessian, so dz_j/dp ≈ 0: the bound acts as an
//! equality. Removing active variables outright instead made K singular at
//! N = 100: a muscle that stays off over part of the cycle has its excitations
//! and activations at their bounds, and the backward Euler rows of its
//! activation then keep only the duration T as a free variable, several rows
//! with one column (LICQ fails; the bound multipliers there are degenerate).
//! With Σ those activations can still move by O(μ) and every row keeps its
//! columns. [`variable_status`] still classifies the variables (z_L,j > z_j − l_j:
//! at the lower bound) for the record. Constraint rows without any non-fixed
//! variable are dropped.
//!
//! K is solved by MUMPS's LDLᵀ (the factorisation IPOPT uses, [`super::mumps`]),
//! refined against K; where that fails, by a supernodal LBLᵀ of K with a small
//! shift of its multiplier block, refined (or BiCGSTAB preconditioned by it), and
//! last by a sparse LU ([`KktFactorization`]). The residual on K itself decides
//! whether a result is accepted.

use anyhow::{Context, Result, anyhow, bail, ensure};
use faer::Mat;
use faer::prelude::Solve;
use faer::sparse::{SparseColMat, Triplet};

use super::collocation::Collocation;
use super::solver::{Multipliers, Nlp};
use crate::model::{ParameterPartials, ParametricDynamics};

/// How a variable enters the sensitivity system.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VariableStatus {
    Free,
    /// Equal bounds.
    Fixed,
    AtLower,
    AtUpper,
}

/// Counts of [`VariableStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActiveSet {
    pub free: usize,
    pub fixed: usize,
    pub lower: usize,
    pub upper: usize,
    /// Constraint rows without a non-fixed variable (dropped from K).
    pub redundant_rows: usize,
}

/// The statuses of all variables (module documentation).
pub fn variable_status(z: &[f64], xl: &[f64], xu: &[f64], m: &Multipliers) -> Vec<VariableStatus> {
    (0..z.len())
        .map(|j| {
            if xl[j] == xu[j] {
                VariableStatus::Fixed
            } else if m.z_l[j] > z[j] - xl[j] {
                VariableStatus::AtLower
            } else if m.z_u[j] > xu[j] - z[j] {
                VariableStatus::AtUpper
            } else {
                VariableStatus::Free
            }
        })
        .collect()
}

/// Sensitivities of one solution with respect to every parameter of its dynamics.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    /// dz*/dp_k per parameter k (zero for fixed variables, O(μ) for bound-active ones).
    pub dz_dp: Vec<Vec<f64>>,
    /// dλ/dp_k per parameter.
    pub dlambda_dp: Vec<Vec<f64>>,
    /// dJ*/dp_k = ∂L/∂p_k (envelope theorem).
    pub dj_dp: Vec<f64>,
    /// ∇J·dz*/dp_k + ∂J/∂p_k, the same derivative along the path (a check).
    pub dj_dp_path: Vec<f64>,
    pub active: ActiveSet,
    /// Dimension of K (non-fixed variables + kept constraints).
    pub kkt_size: usize,
    /// max over k of ‖K d_k − r_k‖∞ / ‖r_k‖∞, on the unshifted K.
    pub kkt_residual: f64,
    /// Iterative refinement steps against K.
    pub refinements: usize,
    pub factorization: KktFactorization,
    /// ‖∇J + ∇gᵀλ − z_L + z_U‖∞ over the non-fixed variables (checks λ's convention).
    pub stationarity: f64,
    /// Wall time of the assembly (K and the right-hand sides) and of the factorisation
    /// and solve [s].
    pub assembly_seconds: f64,
    pub solve_seconds: f64,
    /// Negative pivots of MUMPS's LDLᵀ (the number of negative eigenvalues of K;
    /// equal to the number of kept constraint rows at a strict local minimum with
    /// LICQ); `None` when K was not solved by MUMPS.
    pub negative_pivots: Option<usize>,
    /// The problem's variable bounds (lower, upper): the solution path stays inside
    /// them, so [`path_derivative`] projects its steps onto them.
    pub bounds: (Vec<f64>, Vec<f64>),
}

/// How K was solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum KktFactorization {
    /// MUMPS's LDLᵀ with threshold pivoting ([`super::mumps`]), refined against K:
    /// the first choice. The others remain as fallbacks where MUMPS reports K
    /// singular or its refined residual stays above [`LBLT_ACCEPTED`].
    Mumps,
    /// Supernodal LBLᵀ (AMD ordering, Bunch–Kaufman pivoting within supernodes) of
    /// K with its multiplier block shifted by −[`DUAL_SHIFT`], refined against K.
    ShiftedLblt,
    /// The same factor as the preconditioner of BiCGSTAB on K, where plain
    /// refinement stalls (at W = 1 the shifted factor is too far from K for it to
    /// contract); `refinements` then counts the refinement and BiCGSTAB steps.
    PreconditionedBicgstab,
    /// Sparse LU with partial pivoting (COLAMD ordering): robust, but its fill on
    /// these saddle-point matrices makes it about 1000× slower at N = 100.
    Lu,
}

/// Refinement stops below this relative residual.
const REFINED_RESIDUAL: f64 = 1e-12;

/// The shift of K's multiplier block for the LBLᵀ: with a zero block, pivots
/// within a supernode can be exactly 0 (the factor is NaN); 1e-8 keeps them off 0
/// while the refinement still contracts fast (about 6× per step at N = 100; at
/// 1e-10 the refinement diverged, at 1e-6 it stalled).
const DUAL_SHIFT: f64 = 1e-8;

/// The LBLᵀ path is accepted at this relative residual (else the LU is used).
const LBLT_ACCEPTED: f64 = 1e-8;
const MAX_REFINEMENTS: usize = 30;
/// BiCGSTAB steps after a stalled refinement (each costs two solves with the
/// factor and two products with K for all right-hand sides at once).
const MAX_KRYLOV_STEPS: usize = 100;

/// The shifted LBLᵀ factor as a preconditioner in faer's operator interface:
/// applying it solves with the factor.
#[derive(Debug)]
struct LbltPreconditioner<'a>(faer::sparse::linalg::cholesky::IntranodeLbltRef<'a, usize, f64>);

impl faer::matrix_free::LinOp<f64> for LbltPreconditioner<'_> {
    fn apply_scratch(&self, rhs_ncols: usize, par: faer::Par) -> faer::dyn_stack::StackReq {
        self.0.symbolic().solve_in_place_scratch::<f64>(rhs_ncols, par)
    }
    fn nrows(&self) -> usize {
        self.0.symbolic().nrows()
    }
    fn ncols(&self) -> usize {
        self.0.symbolic().ncols()
    }
    fn apply(
        &self,
        mut out: faer::MatMut<'_, f64>,
        rhs: faer::MatRef<'_, f64>,
        par: faer::Par,
        stack: &mut faer::dyn_stack::MemStack,
    ) {
        out.copy_from(rhs);
        self.0.solve_in_place_with_conj(faer::Conj::No, out, par, stack);
    }
    fn conj_apply(
        &self,
        out: faer::MatMut<'_, f64>,
        rhs: faer::MatRef<'_, f64>,
        par: faer::Par,
        stack: &mut faer::dyn_stack::MemStack,
    ) {
        // real: the conjugate is the operator itself
        self.apply(out, rhs, par, stack);
    }
}

impl faer::matrix_free::Precond<f64> for LbltPreconditioner<'_> {}

/// Solve K d = r by the shifted LBLᵀ (K's first `nf` rows are the variables) with
/// iterative refinement, then, if that stalls above [`LBLT_ACCEPTED`], BiCGSTAB
/// preconditioned by the factor; `None` if the factor is not finite.
fn solve_lblt(
    entries: &[Triplet<usize, usize, f64>],
    dim: usize,
    nf: usize,
    rhs: &Mat<f64>,
) -> Option<(Mat<f64>, f64, usize, KktFactorization)> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::cholesky::{SymmetricOrdering, factorize_symbolic_cholesky};
    let mut shifted = entries.to_vec();
    shifted.extend((nf..dim).map(|i| Triplet::new(i, i, -DUAL_SHIFT)));
    let k = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &shifted).ok()?;
    let side = faer::Side::Lower;
    let symbolic = factorize_symbolic_cholesky(k.symbolic(), side, SymmetricOrdering::Amd, Default::default()).ok()?;
    let par = faer::Par::Seq;
    let mut values = vec![0.0; symbolic.len_val()];
    let mut subdiag = vec![0.0; dim];
    let (mut fwd, mut inv) = (vec![0usize; dim], vec![0usize; dim]);
    let mut buf =
        MemBuffer::try_new(symbolic.factorize_numeric_intranode_lblt_scratch::<f64>(par, Default::default())).ok()?;
    let factor = symbolic.factorize_numeric_intranode_lblt(
        &mut values,
        &mut subdiag,
        &mut fwd,
        &mut inv,
        k.as_ref(),
        side,
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    let mut solve_buf = MemBuffer::try_new(symbolic.solve_in_place_scratch::<f64>(rhs.ncols(), par)).ok()?;
    let (sol, rel, steps) = refined(entries, rhs, |m| {
        let mut x = m.clone();
        factor.solve_in_place_with_conj(faer::Conj::No, x.as_mut(), par, MemStack::new(&mut solve_buf));
        Ok(x)
    })
    .ok()?;
    if !rel.is_finite() {
        return None;
    }
    if rel <= LBLT_ACCEPTED {
        return Some((sol, rel, steps, KktFactorization::ShiftedLblt));
    }
    // Refinement stalled: a Krylov method with the same factor as preconditioner
    // converges where the fixed-point iteration does not, still without a new
    // factorisation. Started from the refined solution.
    let unshifted = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, entries).ok()?;
    let precond = LbltPreconditioner(factor);
    let identity = faer::matrix_free::IdentityPrecond { dim };
    let params = faer::matrix_free::bicgstab::BicgParams {
        initial_guess: faer::matrix_free::InitialGuessStatus::MaybeNonZero,
        rel_tolerance: REFINED_RESIDUAL,
        max_iters: MAX_KRYLOV_STEPS,
        ..Default::default()
    };
    let mut krylov_buf = MemBuffer::try_new(faer::matrix_free::bicgstab::bicgstab_scratch(
        &identity,
        &precond,
        unshifted.as_ref(),
        rhs.ncols(),
        par,
    ))
    .ok()?;
    let mut x = sol.clone();
    let mut iterations = 0;
    // NoConvergence leaves the last iterate in x; our own residual decides.
    if let Ok(info) = faer::matrix_free::bicgstab::bicgstab(
        x.as_mut(),
        &identity,
        &precond,
        unshifted.as_ref(),
        rhs.as_ref(),
        params,
        |_| {},
        par,
        MemStack::new(&mut krylov_buf),
    ) {
        iterations = info.iter_count;
    }
    let (_, krylov_rel) = residual(entries, &x, rhs);
    if krylov_rel < rel {
        let counted = if iterations > 0 { iterations } else { MAX_KRYLOV_STEPS };
        Some((x, krylov_rel, steps + counted, KktFactorization::PreconditionedBicgstab))
    } else {
        Some((sol, rel, steps, KktFactorization::ShiftedLblt))
    }
}

/// Solve K d = r by MUMPS's LDLᵀ with iterative refinement against K; the
/// factor's negative pivots are returned with the solution.
fn solve_mumps(
    entries: &[Triplet<usize, usize, f64>],
    dim: usize,
    rhs: &Mat<f64>,
) -> Result<(Mat<f64>, f64, usize, usize)> {
    let factor = super::mumps::MumpsFactor::new(entries, dim)?;
    let (sol, rel, steps) = refined(entries, rhs, |m| factor.solve(m))?;
    Ok((sol, rel, steps, factor.info.negative_pivots))
}

/// x = solve(r), then iterative refinement against K (`entries`): x += solve(r − K x)
/// while the relative residual falls, up to [`MAX_REFINEMENTS`] steps or
/// [`REFINED_RESIDUAL`]. Returns x, its relative residual and the steps taken.
fn refined(
    entries: &[Triplet<usize, usize, f64>],
    rhs: &Mat<f64>,
    mut solve: impl FnMut(&Mat<f64>) -> Result<Mat<f64>>,
) -> Result<(Mat<f64>, f64, usize)> {
    let mut sol = solve(rhs)?;
    let (mut res, mut rel) = residual(entries, &sol, rhs);
    let mut steps = 0;
    while rel.is_finite() && rel > REFINED_RESIDUAL && steps < MAX_REFINEMENTS {
        let next = &sol + &solve(&res)?;
        let (next_res, next_rel) = residual(entries, &next, rhs);
        if !(next_rel < rel) {
            break;
        }
        (sol, res, rel) = (next, next_res, next_rel);
        steps += 1;
    }
    Ok((sol, rel, steps))
}

/// Solve K d = r by sparse LU with one step of refinement.
fn solve_lu(entries: &[Triplet<usize, usize, f64>], dim: usize, rhs: &Mat<f64>) -> Result<(Mat<f64>, f64, usize)> {
    let kmat = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, entries)
        .map_err(|e| anyhow!("KKT matrix: {e:?}"))?;
    let lu = kmat.sp_lu().map_err(|e| anyhow!("KKT matrix is singular ({e:?}): no sensitivities at this point"))?;
    let sol = lu.solve(rhs);
    let (res, rel) = residual(entries, &sol, rhs);
    if rel > REFINED_RESIDUAL {
        let next = &sol + &lu.solve(&res);
        let (_, next_rel) = residual(entries, &next, rhs);
        if next_rel < rel {
            return Ok((next, next_rel, 1));
        }
    }
    Ok((sol, rel, 0))
}

/// IPOPT's `bound_relax_factor` (default, which the solver keeps): its iterates
/// keep this relative distance from the bounds; the returned z is projected back
/// onto them (`honor_original_bounds`), so the distance is restored here.
const BOUND_RELAX_FACTOR: f64 = 1e-8;

/// IPOPT treats |bound| ≥ 1e19 as no bound (`nlp_lower_bound_inf`).
const NO_BOUND: f64 = 1e19;

/// Σ_j = z_L,j / (z_j − l_j) + z_U,j / (u_j − z_j), the curvature the bound
/// multipliers add to ∇²L in IPOPT's primal-dual system, with the distances of
/// the relaxed bounds ([`BOUND_RELAX_FACTOR`]).
pub fn barrier_curvature(z: f64, l: f64, u: f64, z_l: f64, z_u: f64) -> f64 {
    let side = |bound: f64, dist: f64, mult: f64| {
        if bound.abs() >= NO_BOUND || mult == 0.0 {
            0.0
        } else {
            mult / (dist.max(0.0) + BOUND_RELAX_FACTOR * bound.abs().max(1.0))
        }
    };
    side(l, z - l, z_l) + side(u, u - z, z_u)
}

/// r − K d from K's triplets (independent of the factorisation) and
/// max over columns k of ‖K d_k − r_k‖∞ / ‖r_k‖∞ (∞ when d is not finite).
fn residual(entries: &[Triplet<usize, usize, f64>], d: &Mat<f64>, r: &Mat<f64>) -> (Mat<f64>, f64) {
    let (dim, np) = (r.nrows(), r.ncols());
    let mut res = r.clone();
    for e in entries {
        for k in 0..np {
            res[(e.row, k)] -= e.val * d[(e.col, k)];
        }
    }
    let mut worst: f64 = 0.0;
    for k in 0..np {
        let (mut big, mut scale) = (0.0f64, 0.0f64);
        for i in 0..dim {
            big = big.max(res[(i, k)].abs());
            scale = scale.max(r[(i, k)].abs());
        }
        let rel = if scale > 0.0 { big / scale } else { big };
        worst = worst.max(if rel.is_finite() { rel } else { f64::INFINITY });
    }
    if !(0..np).all(|k| (0..dim).all(|i| d[(i, k)].is_finite())) {
        worst = f64::INFINITY;
    }
    (res, worst)
}

/// The parameter derivatives of the problem's functions at z: ∂g/∂p_k (length m),
/// ∂(∇_z L)/∂p_k (length n), ∂J/∂p_k and ∂L/∂p_k.
struct ParameterTerms {
    g_p: Vec<Vec<f64>>,
    grad_l_p: Vec<Vec<f64>>,
    j_p: Vec<f64>,
    l_p: Vec<f64>,
}

fn parameter_terms<D: ParametricDynamics>(nlp: &Collocation<'_, D>, z: &[f64], lambda: &[f64]) -> ParameterTerms {
    let d = nlp.dynamics();
    let l = nlp.layout();
    let (nx, n, np, n_out) = (l.nx, l.n_intervals, d.n_params(), d.n_outputs());
    // GRF outputs and the tracking weights at the nodes 0…N−1 (independent of k)
    let mut y = vec![vec![0.0; n_out]; n];
    let mut dydx = vec![vec![0.0; n_out * nx]; n];
    let mut first = vec![vec![0.0; n_out]; n];
    let mut second = vec![vec![0.0; n_out]; n];
    for i in 0..n {
        d.outputs_at(&z[l.x(i)..l.x(i) + nx], &mut y[i], Some(&mut dydx[i]));
        nlp.tracking_output_weights(i, &y[i], &mut first[i], &mut second[i]);
    }
    let mut t = ParameterTerms {
        g_p: vec![vec![0.0; l.num_constraints()]; np],
        grad_l_p: vec![vec![0.0; l.num_variables()]; np],
        j_p: vec![0.0; np],
        l_p: vec![0.0; np],
    };
    let mut part = ParameterPartials::new(nx, n_out);
    for k in 0..np {
        let (g_p, grad) = (&mut t.g_p[k], &mut t.grad_l_p[k]);
        for node in 0..=n {
            let x0 = l.x(node);
            d.parameter_partials(&z[x0..x0 + nx], k, &mut part);
            // interval node−1 evaluates f at x_node (backward Euler, MODEL.md 8.2)
            if node > 0 {
                let row0 = l.dyn_row(node - 1);
                let mu = &lambda[row0..row0 + nx];
                for r in 0..nx {
                    g_p[row0 + r] = part.f[r];
                    t.l_p[k] += mu[r] * part.f[r];
                    if part.f[r] != 0.0 {
                        for c in 0..nx {
                            grad[x0 + c] += mu[r] * part.f_x[r * nx + c];
                        }
                    }
                }
            }
            // tracking of the outputs at nodes 0…N−1
            if node < n {
                for o in 0..n_out {
                    let (w1, w2, yp) = (first[node][o], second[node][o], part.y[o]);
                    if w2 == 0.0 {
                        continue;
                    }
                    t.j_p[k] += w1 * yp;
                    for c in 0..nx {
                        grad[x0 + c] += w2 * yp * dydx[node][o * nx + c] + w1 * part.y_x[o * nx + c];
                    }
                }
            }
        }
        t.l_p[k] += t.j_p[k];
    }
    t
}

/// The sensitivity system of a solution (module documentation): K on the free
/// variables and kept constraints as triplets (both triangles), the right-hand
/// sides, and the maps from the problem's variables and constraints to K's rows.
pub struct KktSystem {
    pub dim: usize,
    /// K's first rows are the non-fixed variables, the rest the kept constraints.
    pub n_variables: usize,
    pub entries: Vec<Triplet<usize, usize, f64>>,
    /// −∂(∇_z L)/∂p_k and −∂g/∂p_k in K's rows, one column per parameter.
    pub rhs: Mat<f64>,
    /// K's row of each variable (`usize::MAX` when fixed or at a bound).
    pub col: Vec<usize>,
    /// K's row of each constraint (`usize::MAX` when implied by the active bounds).
    pub row: Vec<usize>,
    pub active: ActiveSet,
    /// ∇J at z.
    pub grad: Vec<f64>,
    /// ‖∇J + ∇gᵀλ − z_L + z_U‖∞ over the non-fixed variables.
    pub stationarity: f64,
    /// ∂J/∂p_k and ∂L/∂p_k.
    pub j_p: Vec<f64>,
    pub l_p: Vec<f64>,
    /// The variable bounds (lower, upper).
    pub bounds: (Vec<f64>, Vec<f64>),
}

/// Assemble the [`KktSystem`] of the solution `z` (multipliers `m`) of `nlp`.
pub fn kkt_system<D: ParametricDynamics>(
    nlp: &mut Collocation<'_, D>,
    z: &[f64],
    m: &Multipliers,
) -> Result<KktSystem> {
    let (n, nc) = (nlp.num_variables(), nlp.num_constraints());
    ensure!(
        z.len() == n && m.lambda.len() == nc && m.z_l.len() == n,
        "solution and multipliers do not fit the problem"
    );
    let (mut xl, mut xu) = (vec![0.0; n], vec![0.0; n]);
    nlp.bounds(&mut xl, &mut xu);
    let status = variable_status(z, &xl, &xu, m);
    let mut active = ActiveSet::default();
    let mut col = vec![usize::MAX; n];
    let mut nf = 0;
    for (j, s) in status.iter().enumerate() {
        if *s != VariableStatus::Fixed {
            col[j] = nf;
            nf += 1;
        }
        match s {
            VariableStatus::Free => active.free += 1,
            VariableStatus::Fixed => active.fixed += 1,
            VariableStatus::AtLower => active.lower += 1,
            VariableStatus::AtUpper => active.upper += 1,
        }
    }
    // A constraint row whose variables are all fixed or at a bound (a periodicity
    // row u_N = Π u_0 with both excitations at 0) is implied by the active bounds:
    // keeping it would make K singular. It is dropped; its λ does not move.
    let j_structure = nlp.jacobian_structure().to_vec();
    let mut row = vec![usize::MAX; nc];
    for &(r, c) in &j_structure {
        if col[c] != usize::MAX {
            row[r] = 0;
        }
    }
    let mut kept = 0;
    for r in row.iter_mut() {
        if *r == 0 {
            *r = nf + kept;
            kept += 1;
        }
    }
    active.redundant_rows = nc - kept;
    let dim = nf + kept;

    // K from the exact Hessian (lower triangle, mirrored) and the Jacobian.
    let h_structure = nlp.hessian_structure().context("the problem has no exact Hessian")?.to_vec();
    let mut h_vals = vec![0.0; h_structure.len()];
    ensure!(nlp.hessian_values(z, 1.0, &m.lambda, &mut h_vals), "the problem has no exact Hessian");
    let mut j_vals = vec![0.0; j_structure.len()];
    nlp.jacobian_values(z, &mut j_vals);
    let mut entries: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(2 * (h_vals.len() + j_vals.len()));
    for (&(r, c), &v) in h_structure.iter().zip(&h_vals) {
        if col[r] != usize::MAX && col[c] != usize::MAX {
            entries.push(Triplet::new(col[r], col[c], v));
            if r != c {
                entries.push(Triplet::new(col[c], col[r], v));
            }
        }
    }
    for (&(r, c), &v) in j_structure.iter().zip(&j_vals) {
        if col[c] != usize::MAX {
            entries.push(Triplet::new(row[r], col[c], v));
            entries.push(Triplet::new(col[c], row[r], v));
        }
    }
    // The bounds through IPOPT's primal-dual barrier term (module documentation).
    for j in 0..n {
        if col[j] != usize::MAX {
            let sigma = barrier_curvature(z[j], xl[j], xu[j], m.z_l[j], m.z_u[j]);
            if sigma != 0.0 {
                entries.push(Triplet::new(col[j], col[j], sigma));
            }
        }
    }

    // Stationarity of the Lagrangian at z: checks the sign convention of λ.
    let mut grad = vec![0.0; n];
    nlp.gradient(z, &mut grad);
    let mut stat = grad.clone();
    for (&(r, c), &v) in j_structure.iter().zip(&j_vals) {
        stat[c] += v * m.lambda[r];
    }
    let stationarity =
        (0..n).filter(|&j| col[j] != usize::MAX).map(|j| (stat[j] - m.z_l[j] + m.z_u[j]).abs()).fold(0.0, f64::max);

    let terms = parameter_terms(nlp, z, &m.lambda);
    let np = terms.j_p.len();
    let mut rhs = Mat::<f64>::zeros(dim, np);
    for k in 0..np {
        for j in 0..n {
            if col[j] != usize::MAX {
                rhs[(col[j], k)] = -terms.grad_l_p[k][j];
            }
        }
        for r in 0..nc {
            if row[r] != usize::MAX {
                rhs[(row[r], k)] = -terms.g_p[k][r];
            } else if terms.g_p[k][r] != 0.0 {
                bail!("constraint {r} has no free variable but depends on parameter {k}: no sensitivities");
            }
        }
    }
    Ok(KktSystem {
        dim,
        n_variables: nf,
        entries,
        rhs,
        col,
        row,
        active,
        grad,
        stationarity,
        j_p: terms.j_p,
        l_p: terms.l_p,
        bounds: (xl, xu),
    })
}

/// The sensitivities of the solution `z` (multipliers `m`) of `nlp` with respect to
/// the parameters of its dynamics (module documentation). Errors if K is singular
/// or its solve is inaccurate.
pub fn parametric_sensitivity<D: ParametricDynamics>(
    nlp: &mut Collocation<'_, D>,
    z: &[f64],
    m: &Multipliers,
) -> Result<Sensitivity> {
    let t0 = std::time::Instant::now();
    let KktSystem { dim, n_variables, entries, rhs, col, row, active, grad, stationarity, j_p, l_p, bounds } =
        kkt_system(nlp, z, m)?;
    let (n, nc, np) = (col.len(), row.len(), j_p.len());
    let assembly_seconds = t0.elapsed().as_secs_f64();
    let mut negative_pivots = None;
    let mumps = match solve_mumps(&entries, dim, &rhs) {
        Ok((sol, rel, steps, negative)) if rel <= LBLT_ACCEPTED => {
            negative_pivots = Some(negative);
            Some((sol, rel, steps, KktFactorization::Mumps))
        }
        _ => None,
    };
    let (sol, kkt_residual, refinements, factorization) = match mumps {
        Some(solved) => solved,
        None => match solve_lblt(&entries, dim, n_variables, &rhs) {
            Some((sol, rel, steps, how)) if rel <= LBLT_ACCEPTED => (sol, rel, steps, how),
            _ => {
                let (sol, rel, steps) = solve_lu(&entries, dim, &rhs)?;
                (sol, rel, steps, KktFactorization::Lu)
            }
        },
    };
    let solve_seconds = t0.elapsed().as_secs_f64() - assembly_seconds;
    if !(kkt_residual <= 1e-6) {
        bail!(
            "the KKT solve is inaccurate (relative residual {kkt_residual:.2e}): K ({dim} rows, {active:?}) is singular \
             or ill-conditioned"
        );
    }

    let mut out = Sensitivity {
        dz_dp: Vec::with_capacity(np),
        dlambda_dp: Vec::with_capacity(np),
        dj_dp: l_p,
        dj_dp_path: Vec::with_capacity(np),
        active,
        kkt_size: dim,
        kkt_residual,
        refinements,
        factorization,
        stationarity,
        assembly_seconds,
        solve_seconds,
        negative_pivots,
        bounds,
    };
    for k in 0..np {
        let dz: Vec<f64> = (0..n).map(|j| if col[j] == usize::MAX { 0.0 } else { sol[(col[j], k)] }).collect();
        out.dj_dp_path.push(grad.iter().zip(&dz).map(|(g, d)| g * d).sum::<f64>() + j_p[k]);
        out.dz_dp.push(dz);
        out.dlambda_dp.push((0..nc).map(|r| if row[r] == usize::MAX { 0.0 } else { sol[(row[r], k)] }).collect());
    }
    Ok(out)
}

/// The derivative d/dp_k of a smooth function q(z, p) of the solution along the
/// solution path, d q(z*(p), p)/dp_k = ∇_z q · dz*/dp_k + ∂q/∂p_k, as a central
/// difference along the tangent (dz*/dp_k, e_k) with step `rel_step`·|p_k| (or
/// `rel_step` for p_k = 0). For q smooth in (z, p) it is exact to O(step²); no
/// solve is involved. `q` returns several values at once.
///
/// The two points are projected onto the variable bounds `(lower, upper)`: a
/// variable at its bound has a tangent of O(μ) (the barrier's, not zero), and a
/// step past the bound can leave q's domain (an excitation of −1e-20 makes the
/// Umberger rate's A^0.6 NaN). On the path such a variable stays at its bound.
/// A non-finite derivative is an error, never a value.
pub fn path_derivative(
    mut q: impl FnMut(&[f64], &[f64]) -> Result<Vec<f64>>,
    z: &[f64],
    p: &[f64],
    dz: &[f64],
    k: usize,
    rel_step: f64,
    (lower, upper): (&[f64], &[f64]),
) -> Result<Vec<f64>> {
    ensure!(lower.len() == z.len() && upper.len() == z.len(), "bounds do not fit the solution");
    let h = if p[k] == 0.0 { rel_step } else { rel_step * p[k].abs() };
    let at = |s: f64| -> (Vec<f64>, Vec<f64>) {
        let zs =
            z.iter().zip(dz).zip(lower.iter().zip(upper)).map(|((a, b), (l, u))| (a + s * b).max(*l).min(*u)).collect();
        let mut ps = p.to_vec();
        ps[k] += s;
        (zs, ps)
    };
    let (zp, pp) = at(h);
    let (zm, pm) = at(-h);
    let (a, b) = (q(&zp, &pp)?, q(&zm, &pm)?);
    let d: Vec<f64> = a.iter().zip(&b).map(|(a, b)| (a - b) / (2.0 * h)).collect();
    ensure!(d.iter().all(|v| v.is_finite()), "the path derivative for parameter {k} is not finite: {d:?}");
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// q(z, p) = p·z₀^0.6 + z₁ is undefined for z₀ < 0, like the Umberger rate's
    /// stimulation term at an excitation below its bound of 0.
    fn q(z: &[f64], p: &[f64]) -> Result<Vec<f64>> {
        Ok(vec![p[0] * z[0].powf(0.6) + z[1]])
    }

    #[test]
    fn a_path_derivative_stays_within_the_bounds() {
        // z₀ sits at its lower bound with a barrier-size tangent pointing out of it.
        let (z, p, dz) = ([0.0, 2.0], [3.0], [-1e-12, 0.5]);
        let bounds = ([0.0, -10.0], [5.0, 10.0]);
        let d = path_derivative(q, &z, &p, &dz, 0, 1e-5, (&bounds.0, &bounds.1)).unwrap();
        // Along the path z₀ stays at 0, so dq/dp = ∂q/∂z₁·dz₁ = 0.5. The − side
        // still sees z₀ = 3e-17 (its 0.6-th power is 1.2e-10), hence the tolerance.
        assert!((d[0] - 0.5).abs() < 1e-4, "{d:?}");
        // Without the projection the + side is evaluated at z₀ = −3e-17.
        let wide = ([-1.0, -10.0], [5.0, 10.0]);
        let err = path_derivative(q, &z, &p, &dz, 0, 1e-5, (&wide.0, &wide.1)).unwrap_err();
        assert!(err.to_string().contains("not finite"), "{err:#}");
    }

    #[test]
    fn an_interior_path_derivative_is_the_chain_rule() {
        let (z, p, dz) = ([0.25, 2.0], [3.0], [0.1, 0.5]);
        let bounds = ([0.0, -10.0], [5.0, 10.0]);
        let d = path_derivative(q, &z, &p, &dz, 0, 1e-5, (&bounds.0, &bounds.1)).unwrap();
        let exact = 0.25f64.powf(0.6) + 3.0 * 0.6 * 0.25f64.powf(-0.4) * 0.1 + 0.5;
        assert!((d[0] - exact).abs() < 1e-8, "{} vs {exact}", d[0]);
    }
}
