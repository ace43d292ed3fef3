//! Left/right mirror operators Π_x and Π_u (MODEL.md 3.7), used by the
//! periodicity constraint (P Eq. 6) and for mirrored data.

use super::params::{NMUS_LEG, NU, NX, X_ACT, X_LCE};

/// π of MODEL.md 3.7: `(Π_x x)_k = x[STATE_MIRROR[k]]`. An involution; fixes
/// the first three coordinates (pelvis_tx, pelvis_ty, pelvis_tilt) and their velocities.
pub const STATE_MIRROR: [usize; NX] = {
    let mut p = [0usize; NX];
    let mut k = 0;
    while k < NX {
        p[k] = k;
        k += 1;
    }
    // q and q̇ blocks: 3↔6, 4↔7, 5↔8 and 12↔15, 13↔16, 14↔17
    let mut j = 0;
    while j < 3 {
        p[3 + j] = 6 + j;
        p[6 + j] = 3 + j;
        p[12 + j] = 15 + j;
        p[15 + j] = 12 + j;
        j += 1;
    }
    // CE lengths 18+m ↔ 26+m and activations 34+m ↔ 42+m
    let mut m = 0;
    while m < 8 {
        p[X_LCE + m] = X_LCE + NMUS_LEG + m;
        p[X_LCE + NMUS_LEG + m] = X_LCE + m;
        p[X_ACT + m] = X_ACT + NMUS_LEG + m;
        p[X_ACT + NMUS_LEG + m] = X_ACT + m;
        m += 1;
    }
    p
};

/// Π_u: u_m ↔ u_{m+8}.
pub const CONTROL_MIRROR: [usize; NU] = {
    let mut p = [0usize; NU];
    let mut m = 0;
    while m < 8 {
        p[m] = m + 8;
        p[m + 8] = m;
        m += 1;
    }
    p
};

/// Index of `pelvis_tx`, the state translated by v·T in the periodicity condition.
pub const TRANSLATED_STATE: usize = 0;

/// Π_x x.
pub fn mirror_state(x: &[f64]) -> [f64; NX] {
    std::array::from_fn(|k| x[STATE_MIRROR[k]])
}

/// Π_u u.
pub fn mirror_controls(u: &[f64]) -> [f64; NU] {
    std::array::from_fn(|k| u[CONTROL_MIRROR[k]])
}

/// A full stride, nodes 0…2N, from a simulated half cycle x_0…x_N: by the
/// periodicity condition x_N = Π_x x_0 + vT e_x (P Eq. 6, MODEL.md 8.5) the second
/// half is the first one mirrored (MODEL.md 3.7) and moved forward by vT, so node
/// N + i is Π_x x_i + vT e_x. vT is read off the half cycle as x_N − x_0 of `pelvis_tx`.
pub fn full_stride(half: &[[f64; NX]]) -> Vec<[f64; NX]> {
    let Some((first, last)) = half.first().zip(half.last()) else {
        return Vec::new();
    };
    let shift = last[TRANSLATED_STATE] - first[TRANSLATED_STATE];
    let mirrored = half.iter().skip(1).map(|x| {
        let mut m = mirror_state(x);
        m[TRANSLATED_STATE] += shift;
        m
    });
    half.iter().copied().chain(mirrored).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirrors_are_involutions_fixing_pelvis_tx() {
        for k in 0..NX {
            assert_eq!(STATE_MIRROR[STATE_MIRROR[k]], k);
        }
        for k in 0..NU {
            assert_eq!(CONTROL_MIRROR[CONTROL_MIRROR[k]], k);
            assert_ne!(CONTROL_MIRROR[k], k);
        }
        assert_eq!(STATE_MIRROR[TRANSLATED_STATE], TRANSLATED_STATE);
        assert_eq!(STATE_MIRROR[4], 7);
        assert_eq!(STATE_MIRROR[13], 16);
        assert_eq!(STATE_MIRROR[20], 28);
        assert_eq!(STATE_MIRROR[49], 41);
    }

    #[test]
    fn full_stride_continues_with_the_mirrored_half_moved_by_vt() {
        // a half cycle of 3 nodes whose last node is the mirrored first one moved by 1.2 m
        let x0: [f64; NX] = std::array::from_fn(|k| k as f64 * 0.01);
        let x1: [f64; NX] = std::array::from_fn(|k| 1.0 + k as f64 * 0.02);
        let mut x2 = mirror_state(&x0);
        x2[TRANSLATED_STATE] += 1.2;
        let s = full_stride(&[x0, x1, x2]);
        assert_eq!(s.len(), 5);
        assert_eq!(s[2], x2);
        let mut m1 = mirror_state(&x1);
        m1[TRANSLATED_STATE] += 1.2;
        assert_eq!(s[3], m1);
        // the stride closes: node 2N is node 0 moved by 2vT
        let mut closed = x0;
        closed[TRANSLATED_STATE] += 2.4;
        assert!(s[4].iter().zip(&closed).all(|(a, b)| (a - b).abs() < 1e-12));
        assert!(full_stride(&[]).is_empty());
    }
}
