//! Decision-vector layout of the collocation NLP (MODEL.md 8.2, 8.7) and
//! trajectories in node form.
//!
//! Layout [PROPOSAL of MODEL.md 8.2]: the N+1 nodes are stored interleaved,
//! `(x_0, u_0, x_1, u_1, …, x_N, u_N)`, then the half-cycle duration T. The
//! speed v is a *constant* of the problem, not a variable: MODEL.md 8.2 allows
//! this ("equivalently a constant"), and it removes a fixed variable that IPOPT
//! would only eliminate again. So n = (nx+nu)(N+1) + 1 (6667 for N = 100,
//! MODEL.md 8.7). Constraints: N·nx dynamics rows (interval i = 0…N−1 at rows
//! i·nx…), then nx state-periodicity rows, then nu control-periodicity rows
//! (5066 for N = 100).

/// Index arithmetic of the decision vector and the constraint vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub nx: usize,
    pub nu: usize,
    /// Number of collocation intervals N (N+1 stored nodes).
    pub n_intervals: usize,
}

impl Layout {
    pub fn new(nx: usize, nu: usize, n_intervals: usize) -> Self {
        Self { nx, nu, n_intervals }
    }
    /// Variables per node, nx + nu.
    pub fn node_len(&self) -> usize {
        self.nx + self.nu
    }
    pub fn n_nodes(&self) -> usize {
        self.n_intervals + 1
    }
    /// Offset of x_i.
    pub fn x(&self, i: usize) -> usize {
        i * self.node_len()
    }
    /// Offset of u_i.
    pub fn u(&self, i: usize) -> usize {
        i * self.node_len() + self.nx
    }
    /// Index of T.
    pub fn t(&self) -> usize {
        self.n_nodes() * self.node_len()
    }
    pub fn num_variables(&self) -> usize {
        self.t() + 1
    }
    /// First row of the dynamics constraints of interval i (between nodes i and i+1).
    pub fn dyn_row(&self, i: usize) -> usize {
        i * self.nx
    }
    /// First row of the state-periodicity constraints.
    pub fn per_x_row(&self) -> usize {
        self.n_intervals * self.nx
    }
    /// First row of the control-periodicity constraints.
    pub fn per_u_row(&self) -> usize {
        self.per_x_row() + self.nx
    }
    pub fn num_constraints(&self) -> usize {
        self.per_u_row() + self.nu
    }
}

/// A discrete trajectory: states and controls at the N+1 nodes and the duration T.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// x_i, i = 0…N.
    pub x: Vec<Vec<f64>>,
    /// u_i, i = 0…N.
    pub u: Vec<Vec<f64>>,
    /// Half-cycle duration T [s].
    pub duration: f64,
}

impl Trajectory {
    pub fn n_intervals(&self) -> usize {
        self.x.len().saturating_sub(1)
    }

    /// Pack into a decision vector of `layout`. Panics if the shapes disagree
    /// (a programming error, not user input).
    pub fn pack(&self, layout: &Layout) -> Vec<f64> {
        assert_eq!(self.x.len(), layout.n_nodes(), "trajectory has {} nodes", self.x.len());
        let mut z = vec![0.0; layout.num_variables()];
        for i in 0..layout.n_nodes() {
            z[layout.x(i)..layout.x(i) + layout.nx].copy_from_slice(&self.x[i]);
            z[layout.u(i)..layout.u(i) + layout.nu].copy_from_slice(&self.u[i]);
        }
        z[layout.t()] = self.duration;
        z
    }

    /// Unpack a decision vector of `layout`.
    pub fn unpack(layout: &Layout, z: &[f64]) -> Self {
        let nodes = 0..layout.n_nodes();
        Self {
            x: nodes.clone().map(|i| z[layout.x(i)..layout.x(i) + layout.nx].to_vec()).collect(),
            u: nodes.map(|i| z[layout.u(i)..layout.u(i) + layout.nu].to_vec()).collect(),
            duration: z[layout.t()],
        }
    }

    /// Resample to `n_intervals` by linear interpolation in phase t/T over the
    /// N+1 nodes (used to warm-start a different N from a solution).
    pub fn resample(&self, n_intervals: usize) -> Self {
        let n_old = self.n_intervals();
        let interp = |v: &[Vec<f64>], i: usize| -> Vec<f64> {
            let s = i as f64 * n_old as f64 / n_intervals as f64;
            let k = (s.floor() as usize).min(n_old.saturating_sub(1));
            let w = s - k as f64;
            v[k].iter().zip(&v[k + 1]).map(|(a, b)| a + w * (b - a)).collect()
        };
        Self {
            x: (0..=n_intervals).map(|i| interp(&self.x, i)).collect(),
            u: (0..=n_intervals).map(|i| interp(&self.u, i)).collect(),
            duration: self.duration,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_model_md_8_7() {
        let l = Layout::new(50, 16, 100);
        assert_eq!(l.num_variables(), 6667);
        assert_eq!(l.num_constraints(), 5066);
        assert_eq!(l.u(3), 3 * 66 + 50);
    }

    #[test]
    fn pack_unpack_roundtrip_and_resample() {
        let l = Layout::new(2, 1, 4);
        let tr = Trajectory {
            x: (0..5).map(|i| vec![i as f64, 2.0 * i as f64]).collect(),
            u: (0..5).map(|i| vec![-(i as f64)]).collect(),
            duration: 0.3,
        };
        let z = tr.pack(&l);
        assert_eq!(Trajectory::unpack(&l, &z), tr);
        let r = tr.resample(8);
        assert_eq!(r.x.len(), 9);
        assert!((r.x[3][1] - 3.0).abs() < 1e-12);
        assert!((r.x[8][0] - 4.0).abs() < 1e-12);
    }
}
