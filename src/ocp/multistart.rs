//! Multi-start (issue 18, MODEL.md 8.9 "local minima are as large as the
//! material effect"): the seeded perturbations of a chain's starting point.
//!
//! Start 1 of a (runner, material) chain is the subject's generic solution as it
//! is. Start s ≥ 2 is that solution perturbed by [`perturb`] with a random
//! stream of its own ([`start_seed`]: SHA-256 of the runner's cohort stream seed,
//! itself from (study seed, subject, model index), and s), so every material of
//! a runner gets the same perturbed start s and each start gives a paired
//! ΔE_met. A start depends only on its runner, its index and [`StartPerturbation`]'s
//! magnitudes: raising the number of starts K keeps starts 1…K_old.
//!
//! The rule, on the half cycle of nodes i = 0…N with phase φ_i = i/N and the
//! full-stride phase running over [0, 2) (the second half is the mirrored first,
//! MODEL.md 3.7), every draw ξ ~ U(−1, 1) in the order listed:
//!
//! 1. duration T' = T (1 + σ_T ξ_T); the motion is stretched in time, so the
//!    speeds q̇ (all but `pelvis_tx`'s) scale by T/T' and `pelvis_tx` by T'/T
//!    (its speed stays the prescribed v, MODEL.md 8.5);
//! 2. per joint j ∈ {hip, knee, ankle}, a smooth stride-periodic offset
//!    f_j(φ) = σ_q/2 Σ_{h=1,2} (a_jh cos hπφ + b_jh sin hπφ) (draws a_j1, b_j1,
//!    a_j2, b_j2), added to the right joint as f_j(φ) and to the left as
//!    f_j(φ + 1), so the mirror periodicity x_N = Π x_0 still holds; the joint
//!    speeds get the matching df_j/dt = f_j'(φ)/(N h) = f_j'(φ)/T';
//! 3. per muscle m (left and right alike), excitations and activations scaled
//!    by exp(σ_u ξ_m).
//!
//! Every value is then clipped to the gait bounds (MODEL.md 8.6). CE lengths and
//! the pelvis height and tilt are kept. The multipliers of the generic solution
//! are kept with the perturbed primal point (what the chain start does with
//! them is the continuation policy's, [`crate::ocp::continuation`]).

use super::collocation::Bounds;
use super::layout::Trajectory;
use crate::model::NU;
use crate::model::params::{NMUS_LEG, X_ACT, X_Q, X_QDOT};
use crate::model::symmetry::TRANSLATED_STATE;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, Uniform};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Index of the first right-leg joint (hip_flexion_r) in q; the left leg follows
/// three later (MODEL.md 3.3).
const RIGHT_HIP: usize = 3;
const JOINTS_PER_LEG: usize = 3;

/// Default magnitudes: T by up to ±5 %, joint offsets up to about ±3° per
/// harmonic pair, excitations by a factor e^±0.3 (0.74…1.35). Large enough to
/// leave the generic solution's basin on some problems, small enough that the
/// chain's first solve still converges like a warm start (the feet are moved by
/// centimetres, not into the ground).
pub const DURATION_REL: f64 = 0.05;
pub const ANGLE_RAD: f64 = 0.05;
pub const EXCITATION_LOG: f64 = 0.3;

/// One perturbed start: its index, its stream seed and the magnitudes (all of it
/// enters the key of the chain's first item, so a change re-solves that start).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPerturbation {
    /// Start index s ≥ 2 (start 1 is not perturbed and has none).
    pub start: u32,
    /// Hex of the 32-byte ChaCha20 seed ([`start_seed`]).
    pub seed: String,
    /// σ_T: relative change of the duration.
    pub duration_rel: f64,
    /// σ_q: joint offset amplitude [rad].
    pub angle_rad: f64,
    /// σ_u: log-scale of the excitation and activation factors.
    pub excitation_log: f64,
}

/// Seed of start `start`'s stream: SHA-256 over a domain tag, the runner's cohort
/// stream seed (32 bytes, [`crate::cohort::runner_seed`]) and the start index (u32 LE).
pub fn start_seed(runner_seed: &[u8; 32], start: u32) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(b"midsole/solve/start/v1");
    h.update(runner_seed);
    h.update(start.to_le_bytes());
    h.finalize().into()
}

impl StartPerturbation {
    /// Start `start` of the runner with cohort stream seed `runner_seed`, default
    /// magnitudes; `None` for start 1 (the generic solution itself).
    pub fn for_start(runner_seed: &[u8; 32], start: u32) -> Option<Self> {
        (start >= 2).then(|| StartPerturbation {
            start,
            seed: hex::encode(start_seed(runner_seed, start)),
            duration_rel: DURATION_REL,
            angle_rad: ANGLE_RAD,
            excitation_log: EXCITATION_LOG,
        })
    }
}

/// The random numbers of one start, drawn in the documented order.
struct Draws {
    duration: f64,
    /// Per joint: a_1, b_1, a_2, b_2.
    joints: [[f64; 4]; JOINTS_PER_LEG],
    muscles: [f64; NMUS_LEG],
}

fn draws(seed: &str) -> anyhow::Result<Draws> {
    let bytes: [u8; 32] = hex::decode(seed)?.try_into().map_err(|_| anyhow::anyhow!("start seed is not 32 bytes"))?;
    let mut rng = ChaCha20Rng::from_seed(bytes);
    let u = Uniform::new(-1.0, 1.0)?;
    let duration = u.sample(&mut rng);
    let joints = std::array::from_fn(|_| std::array::from_fn(|_| u.sample(&mut rng)));
    let muscles = std::array::from_fn(|_| u.sample(&mut rng));
    Ok(Draws { duration, joints, muscles })
}

/// f_j(φ) and df_j/dφ of step 2 for one joint's coefficients.
fn joint_offset(c: &[f64; 4], amplitude: f64, phase: f64) -> (f64, f64) {
    let (mut f, mut df) = (0.0, 0.0);
    for (h, ab) in c.chunks(2).enumerate() {
        let w = (h + 1) as f64 * std::f64::consts::PI;
        let (s, co) = (w * phase).sin_cos();
        f += ab[0] * co + ab[1] * s;
        df += w * (-ab[0] * s + ab[1] * co);
    }
    (0.5 * amplitude * f, 0.5 * amplitude * df)
}

/// The perturbed starting point of the module doc's rule, clipped to `bounds`.
pub fn perturb(t: &Trajectory, p: &StartPerturbation, bounds: &Bounds) -> anyhow::Result<Trajectory> {
    let d = draws(&p.seed)?;
    let n = t.n_intervals() as f64;
    let duration = (t.duration * (1.0 + p.duration_rel * d.duration)).clamp(bounds.t_lower, bounds.t_upper);
    let stretch = t.duration / duration;
    let mut out = t.clone();
    out.duration = duration;
    for (i, x) in out.x.iter_mut().enumerate() {
        let phase = i as f64 / n;
        for k in X_QDOT..X_QDOT + crate::model::NQ {
            if k - X_QDOT != TRANSLATED_STATE {
                x[k] *= stretch;
            }
        }
        x[X_Q + TRANSLATED_STATE] /= stretch;
        for (j, c) in d.joints.iter().enumerate() {
            for (leg, shift) in [(0, 0.0), (1, 1.0)] {
                let (f, df) = joint_offset(c, p.angle_rad, phase + shift);
                let q = RIGHT_HIP + leg * JOINTS_PER_LEG + j;
                x[X_Q + q] += f;
                x[X_QDOT + q] += df / duration;
            }
        }
        for m in 0..NU {
            x[X_ACT + m] *= (p.excitation_log * d.muscles[m % NMUS_LEG]).exp();
        }
        for (k, v) in x.iter_mut().enumerate() {
            *v = v.clamp(bounds.x_lower[k], bounds.x_upper[k]);
        }
    }
    for u in out.u.iter_mut() {
        for (m, v) in u.iter_mut().enumerate() {
            *v = (*v * (p.excitation_log * d.muscles[m % NMUS_LEG]).exp()).clamp(bounds.u_lower[m], bounds.u_upper[m]);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::NX;
    use crate::model::symmetry::{mirror_controls, mirror_state};
    use crate::ocp::collocation::gait_bounds;

    /// A half cycle that satisfies the mirror periodicity x_N = Π x_0 + vT e_x.
    fn periodic_trajectory(n: usize) -> Trajectory {
        let duration = 0.33;
        // knees flexed (their upper bound is 0), everything else inside its bounds
        let x0: Vec<f64> = (0..NX).map(|k| if k == 4 || k == 7 { -0.5 } else { 0.1 + 0.01 * k as f64 }).collect();
        let u0: Vec<f64> = (0..NU).map(|m| 0.05 + 0.01 * m as f64).collect();
        let mut x = vec![x0.clone(); n + 1];
        let mut u = vec![u0.clone(); n + 1];
        x[0][TRANSLATED_STATE] = 0.0;
        for (i, xi) in x.iter_mut().enumerate() {
            xi[TRANSLATED_STATE] = 3.5 * duration * i as f64 / n as f64;
            xi[X_QDOT + TRANSLATED_STATE] = 3.5;
        }
        let mut xn = mirror_state(&x[0]).to_vec();
        xn[TRANSLATED_STATE] = 3.5 * duration;
        x[n] = xn;
        u[n] = mirror_controls(&u[0]).to_vec();
        Trajectory { x, u, duration }
    }

    fn p(start: u32) -> StartPerturbation {
        StartPerturbation::for_start(&[7u8; 32], start).unwrap()
    }

    #[test]
    fn start_one_is_not_perturbed_and_streams_differ_by_start_and_runner() {
        assert!(StartPerturbation::for_start(&[7u8; 32], 1).is_none());
        assert_ne!(p(2).seed, p(3).seed);
        assert_ne!(StartPerturbation::for_start(&[8u8; 32], 2).unwrap().seed, p(2).seed);
        // A start is a function of its seed: the same inputs, the same point.
        let t = periodic_trajectory(20);
        assert_eq!(perturb(&t, &p(2), &gait_bounds()).unwrap(), perturb(&t, &p(2), &gait_bounds()).unwrap());
        assert_ne!(perturb(&t, &p(2), &gait_bounds()).unwrap(), perturb(&t, &p(3), &gait_bounds()).unwrap());
    }

    #[test]
    fn perturbation_keeps_the_mirror_periodicity_and_its_bounds() {
        let n = 20;
        let t = periodic_trajectory(n);
        let b = gait_bounds();
        for s in 2..8 {
            let q = perturb(&t, &p(s), &b).unwrap();
            let rel = q.duration / t.duration - 1.0;
            assert!(rel.abs() <= DURATION_REL && rel != 0.0, "start {s}: T changed by {rel}");
            let mut want = mirror_state(&q.x[0]).to_vec();
            want[TRANSLATED_STATE] += 3.5 * q.duration;
            for k in 0..NX {
                assert!((q.x[n][k] - want[k]).abs() < 1e-12, "start {s}: x_N[{k}] {} vs {}", q.x[n][k], want[k]);
            }
            let un = mirror_controls(&q.u[0]);
            assert!(q.u[n].iter().zip(un).all(|(a, b)| (a - b).abs() < 1e-12));
            // the joints moved, by at most the amplitude bound of two harmonics
            let moved = (0..=n).map(|i| (q.x[i][RIGHT_HIP] - t.x[i][RIGHT_HIP]).abs()).fold(0.0, f64::max);
            assert!(moved > 0.0 && moved <= 2.0 * ANGLE_RAD, "start {s}: hip moved {moved}");
            for x in &q.x {
                assert!(x.iter().enumerate().all(|(k, v)| *v >= b.x_lower[k] && *v <= b.x_upper[k]));
            }
        }
    }

    #[test]
    fn joint_speed_offset_is_the_time_derivative_of_the_angle_offset() {
        let c = [0.3, -0.7, 0.5, 0.2];
        let h = 1e-6;
        for phase in [0.0, 0.3, 1.2] {
            let (_, df) = joint_offset(&c, 0.05, phase);
            let fd = (joint_offset(&c, 0.05, phase + h).0 - joint_offset(&c, 0.05, phase - h).0) / (2.0 * h);
            assert!((df - fd).abs() < 1e-8, "{df} vs {fd}");
        }
    }
}
