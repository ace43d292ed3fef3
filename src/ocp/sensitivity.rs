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
//! only there; effort and regularisation do not). K is factorised once by a sparse
//! LU (faer) for all parameters. dJ*/dp = ∂L/∂p by the envelope theorem; the
//! derivative along the path, ∇J·dz/dp + ∂J/∂p, is returned as a check.
//!
//! Active bounds: a variable with equal bounds is fixed; a variable is at its
//! lower bound l_j (upper u_j) when its bound multiplier exceeds its distance to
//! that bound, z_L,j > z_j − l_j (z_U,j > u_j − z_j). At an interior-point optimum
//! z_L,j (z_j − l_j) ≈ μ is tiny, so one factor is far above the other: this
//! compares them without a scale. Constraint rows left without a free variable
//! are implied by the active bounds and dropped.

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
    /// Constraint rows implied by the active bounds (dropped from K).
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
    /// dz*/dp_k per parameter k (zero for fixed and active variables).
    pub dz_dp: Vec<Vec<f64>>,
    /// dλ/dp_k per parameter.
    pub dlambda_dp: Vec<Vec<f64>>,
    /// dJ*/dp_k = ∂L/∂p_k (envelope theorem).
    pub dj_dp: Vec<f64>,
    /// ∇J·dz*/dp_k + ∂J/∂p_k, the same derivative along the path (a check).
    pub dj_dp_path: Vec<f64>,
    pub active: ActiveSet,
    /// Dimension of K (free variables + kept constraints).
    pub kkt_size: usize,
    /// max over k of ‖K d_k − r_k‖∞ / ‖r_k‖∞.
    pub kkt_residual: f64,
    /// ‖∇J + ∇gᵀλ − z_L + z_U‖∞ over the free variables (checks λ's convention).
    pub stationarity: f64,
    /// Wall time of the assembly (K and the right-hand sides) and of the factorisation
    /// and solve [s].
    pub assembly_seconds: f64,
    pub solve_seconds: f64,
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

/// The sensitivities of the solution `z` (multipliers `m`) of `nlp` with respect to
/// the parameters of its dynamics (module documentation). Errors if K is singular
/// or its solve is inaccurate.
pub fn parametric_sensitivity<D: ParametricDynamics>(
    nlp: &mut Collocation<'_, D>,
    z: &[f64],
    m: &Multipliers,
) -> Result<Sensitivity> {
    let t0 = std::time::Instant::now();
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
    for (j, s) in status.iter().enumerate() {
        match s {
            VariableStatus::Free => {
                col[j] = active.free;
                active.free += 1;
            }
            VariableStatus::Fixed => active.fixed += 1,
            VariableStatus::AtLower => active.lower += 1,
            VariableStatus::AtUpper => active.upper += 1,
        }
    }
    let nf = active.free;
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
    let assembly_seconds = t0.elapsed().as_secs_f64();
    let kmat = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &entries)
        .map_err(|e| anyhow!("KKT matrix: {e:?}"))?;
    let lu = kmat.sp_lu().map_err(|e| anyhow!("KKT matrix is singular ({e:?}): no sensitivities at this point"))?;
    let sol = lu.solve(&rhs);
    let solve_seconds = t0.elapsed().as_secs_f64() - assembly_seconds;

    // ‖K d − r‖ from the triplets themselves (independent of the factorisation).
    let mut kd = Mat::<f64>::zeros(dim, np);
    for e in &entries {
        for k in 0..np {
            kd[(e.row, k)] += e.val * sol[(e.col, k)];
        }
    }
    let mut kkt_residual: f64 = 0.0;
    for k in 0..np {
        let (mut res, mut scale) = (0.0f64, 0.0f64);
        for i in 0..dim {
            res = res.max((kd[(i, k)] - rhs[(i, k)]).abs());
            scale = scale.max(rhs[(i, k)].abs());
        }
        let rel = if scale > 0.0 { res / scale } else { res };
        kkt_residual = kkt_residual.max(if rel.is_finite() { rel } else { f64::INFINITY });
    }
    // A numerically singular K gives no error from the LU but non-finite values
    // (which `max` above would skip).
    let finite = (0..np).all(|k| (0..dim).all(|i| sol[(i, k)].is_finite()));
    if !finite {
        kkt_residual = f64::INFINITY;
    }
    if !(kkt_residual <= 1e-6) {
        bail!(
            "the KKT solve is inaccurate (relative residual {kkt_residual:.2e}): K ({dim} rows, {active:?}) is singular \
             or ill-conditioned"
        );
    }

    let mut out = Sensitivity {
        dz_dp: Vec::with_capacity(np),
        dlambda_dp: Vec::with_capacity(np),
        dj_dp: terms.l_p.clone(),
        dj_dp_path: Vec::with_capacity(np),
        active,
        kkt_size: dim,
        kkt_residual,
        stationarity,
        assembly_seconds,
        solve_seconds,
    };
    for k in 0..np {
        let dz: Vec<f64> = (0..n).map(|j| if col[j] == usize::MAX { 0.0 } else { sol[(col[j], k)] }).collect();
        out.dj_dp_path.push(grad.iter().zip(&dz).map(|(g, d)| g * d).sum::<f64>() + terms.j_p[k]);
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
pub fn path_derivative(
    mut q: impl FnMut(&[f64], &[f64]) -> Result<Vec<f64>>,
    z: &[f64],
    p: &[f64],
    dz: &[f64],
    k: usize,
    rel_step: f64,
) -> Result<Vec<f64>> {
    let h = if p[k] == 0.0 { rel_step } else { rel_step * p[k].abs() };
    let at = |s: f64| -> (Vec<f64>, Vec<f64>) {
        let zs = z.iter().zip(dz).map(|(a, b)| a + s * b).collect();
        let mut ps = p.to_vec();
        ps[k] += s;
        (zs, ps)
    };
    let (zp, pp) = at(h);
    let (zm, pm) = at(-h);
    let (a, b) = (q(&zp, &pp)?, q(&zm, &pm)?);
    Ok(a.iter().zip(&b).map(|(a, b)| (a - b) / (2.0 * h)).collect())
}
