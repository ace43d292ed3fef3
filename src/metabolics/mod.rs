//! Performance measures of a simulated half gait cycle (P Sec. 2.2.4, MODEL.md 10):
//! muscular effort E_mus, mechanical cost E_mech (average positive CE power,
//! van den Bogert et al. 2012) and metabolic cost E_met from the Umberger et al.
//! (2003) / Umberger (2010) thermal model in the variant of the BioMAC-Sim-Toolbox
//! routine `getErate_Umberger` (MODEL.md 10.3).

pub mod curves;
pub mod measures;

use crate::model::MuscleParams;
use serde::{Deserialize, Serialize};

/// Aerobic scaling factor S of the Umberger model (1.5 aerobic, 1.0 anaerobic).
pub const AEROBIC_S: f64 = 1.5;

/// Heat and work rates of one muscle at one instant (MODEL.md 10.3 steps 1–9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnergyRates {
    /// Activation–maintenance heat rate [W/kg muscle].
    pub h_am: f64,
    /// Shortening/lengthening heat rate [W/kg muscle].
    pub h_sl: f64,
    /// Positive CE work rate [W/kg muscle] (negative work not subtracted, Umberger 2010).
    pub w_ce: f64,
    /// Muscle mass [kg].
    pub m_mus: f64,
    /// Total energy rate Ė = m (ḣ_AM + ḣ_SL + ẇ_CE) [W].
    pub e_dot: f64,
}

/// Umberger energy rate of muscle `p` with excitation `u`, activation `a`,
/// normalised CE length `lce` [L_opt], CE velocity `v` [L_opt/s] (negative when
/// shortening) and CE force `f_ce` [N] (MODEL.md 10.3; toolbox variant:
/// α_L = 0.3 α_S,ST, fast-twitch fibres recruited only above the slow-twitch
/// fraction, no floor on Ė).
pub fn umberger_rate(p: &MuscleParams, u: f64, a: f64, lce: f64, v: f64, f_ce: f64) -> EnergyRates {
    let s = AEROBIC_S;
    let ft = p.ft;
    // 1. stimulation measure
    let big_a = if u > a { u } else { 0.5 * (u + a) };
    // 2. isometric force-length factor (the CE force-length curve)
    let f_iso = (-((lce - 1.0) / p.width).powi(2)).exp();
    // 3. muscle mass
    let m_mus = p.mass();
    // 4. activation-maintenance heat
    let h_am0 = if a <= 1.0 - ft { 25.0 } else { 128.0 * ft + 25.0 };
    let mut h_am = s * big_a.powf(0.6) * h_am0;
    if lce > 1.0 {
        h_am *= 0.4 + 0.6 * f_iso;
    }
    // 5. shortening/lengthening heat coefficients
    let vmax_ft = p.v_max;
    let vmax_st = p.v_max / 2.5;
    let alpha_s_st = 100.0 / vmax_st;
    let alpha_s_ft = if a > 1.0 - ft { 153.0 / vmax_ft } else { 0.0 };
    let alpha_l = 0.3 * alpha_s_st;
    // 6.-7. nominal rate and its scaling
    let mut h_sl = if v > 0.0 {
        s * big_a * alpha_l * v
    } else {
        let st = (-alpha_s_st * v * (1.0 - ft)).min(100.0);
        s * big_a * big_a * (st - alpha_s_ft * v * ft)
    };
    if lce > 1.0 {
        h_sl *= f_iso;
    }
    // 8. CE work rate, positive part only
    let w_ce = (-f_ce * v * p.l_opt / m_mus).max(0.0);
    // 9. total
    EnergyRates { h_am, h_sl, w_ce, m_mus, e_dot: m_mus * (h_am + h_sl + w_ce) }
}

/// Per-node muscle quantities of the 16 muscles (MODEL.md 3.5 order), taken at
/// the collocation pairing used (node i+1 with (x_{i+1} − x_i)/h by default).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeMuscles {
    pub u: [f64; 16],
    pub a: [f64; 16],
    pub lce: [f64; 16],
    /// CE velocity [L_opt/s].
    pub lce_dot: [f64; 16],
    /// CE force [N].
    pub f_ce: [f64; 16],
}

/// Per single muscle (mean of right and left = one muscle's full-cycle value).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleMeasures {
    pub muscle: String,
    /// Mean activation [-].
    pub mean_activation: f64,
    /// Average positive CE power [W].
    pub e_mech: f64,
    /// Metabolic cost without basal rate [J/(kg m)].
    pub e_met: f64,
}

/// Cycle measures of one solution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleMeasures {
    /// Mean cubed excitation (= E_eff of the objective).
    pub e_mus: f64,
    /// Average positive CE power of all 16 muscles [W].
    pub e_mech: f64,
    pub e_mech_per_kg: f64,
    /// Metabolic cost incl. basal rate b [J/(kg m)].
    pub e_met: f64,
    /// Metabolic cost without b [J/(kg m)].
    pub e_met_no_basal: f64,
    pub muscles: Vec<MuscleMeasures>,
}

/// E_mus, E_mech and E_met of a half cycle (MODEL.md 10.1–10.3) from the muscle
/// quantities at `nodes` (N entries). `muscles` are the 8 right-leg parameter
/// sets (left identical), `basal` the toolbox's 1 W/kg.
/// `effort_u` holds the excitations of nodes 0..N−1 for E_mus (MODEL.md 8.3).
pub fn cycle_measures(
    muscles: &[MuscleParams],
    body_mass: f64,
    speed: f64,
    nodes: &[NodeMuscles],
    effort_u: &[[f64; 16]],
    basal: f64,
) -> CycleMeasures {
    assert_eq!(muscles.len(), 8, "expects the 8 right-leg muscle parameter sets");
    let n = nodes.len() as f64;
    let mut e_dot = [0.0f64; 16];
    let mut p_pos = [0.0f64; 16];
    let mut act = [0.0f64; 16];
    for nd in nodes {
        for m in 0..16 {
            let p = &muscles[m % 8];
            let r = umberger_rate(p, nd.u[m], nd.a[m], nd.lce[m], nd.lce_dot[m], nd.f_ce[m]);
            e_dot[m] += r.e_dot / n;
            // P_CE = −F_CE v_CE (MODEL.md 5.5), positive part averaged (10.2)
            p_pos[m] += (-nd.f_ce[m] * nd.lce_dot[m] * p.l_opt).max(0.0) / n;
            act[m] += nd.a[m] / n;
        }
    }
    let e_mus =
        effort_u.iter().map(|u| u.iter().map(|x| x * x * x).sum::<f64>() / 16.0).sum::<f64>() / effort_u.len() as f64;
    let e_mech: f64 = p_pos.iter().sum();
    let total_rate: f64 = e_dot.iter().sum();
    let muscles_out = (0..8)
        .map(|k| MuscleMeasures {
            muscle: muscles[k].name.clone(),
            mean_activation: 0.5 * (act[k] + act[k + 8]),
            e_mech: 0.5 * (p_pos[k] + p_pos[k + 8]),
            e_met: 0.5 * (e_dot[k] + e_dot[k + 8]) / (body_mass * speed),
        })
        .collect();
    CycleMeasures {
        e_mus,
        e_mech,
        e_mech_per_kg: e_mech / body_mass,
        e_met: (total_rate / body_mass + basal) / speed,
        e_met_no_basal: total_rate / body_mass / speed,
        muscles: muscles_out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelDefaults;

    fn muscle(name: &str) -> MuscleParams {
        ModelDefaults::builtin().muscles().into_iter().find(|m| m.name == name).unwrap()
    }

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    /// MODEL.md 10.3 check values of step 9.
    #[test]
    fn umberger_check_values() {
        let v = muscle("Vasti");
        let r = umberger_rate(&v, 0.6, 0.4, 0.81044, -1.0, 2189.04);
        close(r.m_mus, 2.75946, 1e-5);
        close(r.h_am, 27.6008, 1e-4);
        close(r.h_sl, 5.6250, 1e-4);
        close(r.w_ce, 73.7756, 1e-4);
        close(r.e_dot, 295.266, 1e-3);
        let r = umberger_rate(&v, 0.3, 0.5, 0.79152, 0.5, 3598.0);
        close(r.h_am, 21.6405, 1e-4);
        close(r.h_sl, 1.8750, 1e-4);
        close(r.w_ce, 0.0, 0.0);
        close(r.e_dot, 64.890, 1e-3);
        let s = muscle("Soleus");
        let r = umberger_rate(&s, 1.0, 0.9, 1.1, -2.0, 1200.0);
        close(r.m_mus, 0.93254, 1e-5);
        close(r.h_am, 75.4801, 1e-4);
        close(r.h_sl, 57.1184, 1e-4);
        close(r.w_ce, 141.5495, 1e-4);
        close(r.e_dot, 255.653, 1e-3);
    }

    /// Hand-computed cases for each branch of the model.
    #[test]
    fn umberger_branches_by_hand() {
        let v = muscle("Vasti"); // FT 0.5, w 0.627, Vmax 12
        // isometric, a ≤ 1 − FT, Lce = 1: only maintenance heat, 1.5·0.5^0.6·25
        let r = umberger_rate(&v, 0.5, 0.5, 1.0, 0.0, 3000.0);
        close(r.h_am, 1.5 * 0.5f64.powf(0.6) * 25.0, 1e-12);
        close(r.h_sl, 0.0, 1e-15);
        close(r.w_ce, 0.0, 1e-15);
        // above the slow-twitch fraction: h_AM0 = 128 FT + 25 = 89
        let r = umberger_rate(&v, 0.8, 0.8, 1.0, 0.0, 3000.0);
        close(r.h_am, 1.5 * 0.8f64.powf(0.6) * 89.0, 1e-12);
        // Lce above optimum scales maintenance by 0.4 + 0.6 F_iso
        let fiso = (-((1.2f64 - 1.0) / 0.627).powi(2)).exp();
        let r = umberger_rate(&v, 0.5, 0.5, 1.2, 0.0, 1000.0);
        close(r.h_am, 1.5 * 0.5f64.powf(0.6) * 25.0 * (0.4 + 0.6 * fiso), 1e-12);
        // lengthening: α_L v with A (not A²), α_L = 0.3·100/(12/2.5) = 6.25
        let r = umberger_rate(&v, 0.2, 0.4, 0.9, 2.0, 500.0);
        close(r.h_sl, 1.5 * 0.3 * 6.25 * 2.0, 1e-12); // A = (u + a)/2 = 0.3
        close(r.w_ce, 0.0, 0.0);
        // fast shortening with FT active: ST part capped at 100, FT part 153/12·|v|·FT
        let r = umberger_rate(&v, 1.0, 1.0, 0.9, -12.0, 100.0);
        let st = (100.0f64 / 4.8 * 12.0 * 0.5).min(100.0);
        close(r.h_sl, 1.5 * (st + 153.0 / 12.0 * 12.0 * 0.5), 1e-12);
        close(r.w_ce, 100.0 * 12.0 * v.l_opt / v.mass(), 1e-12);
    }

    /// A sinusoidal work loop: total energy is the node average of Ė, and E_mech is
    /// the average positive CE power; both checked against direct sums.
    #[test]
    fn work_loop_totals() {
        let ms = ModelDefaults::builtin().muscles();
        let n = 100;
        let nodes: Vec<NodeMuscles> = (0..n)
            .map(|i| {
                let ph = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                NodeMuscles {
                    u: [0.3 + 0.2 * ph.sin(); 16],
                    a: [0.3 + 0.2 * (ph - 0.3).sin(); 16],
                    lce: [1.0 + 0.1 * ph.cos(); 16],
                    lce_dot: [-0.1 * 2.0 * ph.sin(); 16],
                    f_ce: std::array::from_fn(|m| ms[m % 8].f_max * (0.3 + 0.2 * ph.sin())),
                }
            })
            .collect();
        let eu: Vec<[f64; 16]> = nodes.iter().map(|x| x.u).collect();
        let c = cycle_measures(&ms, 70.0, 3.5, &nodes, &eu, 1.0);
        let mut total = 0.0;
        let mut mech = 0.0;
        for nd in &nodes {
            for m in 0..16 {
                let p = &ms[m % 8];
                total += umberger_rate(p, nd.u[m], nd.a[m], nd.lce[m], nd.lce_dot[m], nd.f_ce[m]).e_dot;
                mech += (-nd.f_ce[m] * nd.lce_dot[m] * p.l_opt).max(0.0);
            }
        }
        close(c.e_met, (total / n as f64 / 70.0 + 1.0) / 3.5, 1e-12);
        close(c.e_mech, mech / n as f64, 1e-9);
        let per: f64 = c.muscles.iter().map(|m| 2.0 * m.e_met).sum();
        close(per, c.e_met_no_basal, 1e-12);
        assert!(c.e_mech > 0.0 && c.e_met > c.e_met_no_basal);
    }
}
