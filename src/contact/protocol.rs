//! The Instron test protocol of P Sec. 2.1.1: materials, foot regions, the ten
//! load setups of P Tab. 1 (MODEL.md 12.2) and the haversine load pattern
//! (MODEL.md 12.3, proposal adopted).

use crate::ingest::recording::{N_SETUPS, Region};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One load setup of P Tab. 1: peak force `f_max_n` [N] reached at `t_load_s`
/// [s] after onset, back to zero at `t_unload_s` [s] after onset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoadSetup {
    pub region: Region,
    pub id: u32,
    pub f_max_n: f64,
    pub t_load_s: f64,
    pub t_unload_s: f64,
}

/// P Tab. 1 (MODEL.md 12.2), rows 1..=10: (F_max [N], t_load [ms], t_unload [ms]).
const RF_TABLE: [(f64, f64, f64); 10] = [
    (1800.0, 35.0, 95.0),
    (900.0, 35.0, 95.0),
    (1350.0, 35.0, 95.0),
    (1800.0, 35.0, 95.0),
    (2250.0, 35.0, 95.0),
    (2700.0, 35.0, 95.0),
    (3600.0, 35.0, 95.0),
    (1800.0, 26.0, 71.0),
    (1800.0, 44.0, 119.0),
    (1800.0, 100.0, 200.0),
];
const FF_TABLE: [(f64, f64, f64); 10] = [
    (2000.0, 100.0, 200.0),
    (1000.0, 100.0, 200.0),
    (1500.0, 100.0, 200.0),
    (2000.0, 100.0, 200.0),
    (2500.0, 100.0, 200.0),
    (3000.0, 100.0, 200.0),
    (4000.0, 100.0, 200.0),
    (2000.0, 35.0, 95.0),
    (2000.0, 75.0, 150.0),
    (2000.0, 125.0, 250.0),
];

impl LoadSetup {
    /// Setup `id` (1..=10) of `region` from P Tab. 1; `None` outside 1..=10.
    pub fn get(region: Region, id: u32) -> Option<LoadSetup> {
        let table = match region {
            Region::Rf => &RF_TABLE,
            Region::Ff => &FF_TABLE,
        };
        let (f_max_n, t_load_ms, t_unload_ms) = *table.get((id as usize).checked_sub(1)?)?;
        Some(LoadSetup { region, id, f_max_n, t_load_s: t_load_ms * 1e-3, t_unload_s: t_unload_ms * 1e-3 })
    }

    /// All ten setups of a region in table order.
    pub fn all(region: Region) -> impl Iterator<Item = LoadSetup> {
        (1..=N_SETUPS).filter_map(move |id| LoadSetup::get(region, id))
    }

    /// Short name such as "RF-1".
    pub fn name(&self) -> String {
        format!("{}-{}", self.region.label(), self.id)
    }

    /// Programmed force [N] at time `t` [s] after onset: the haversine-smoothed
    /// triangle of MODEL.md 12.3 (zero slope at start, peak and end).
    pub fn force(&self, t: f64) -> f64 {
        if t <= 0.0 || t >= self.t_unload_s {
            0.0
        } else if t <= self.t_load_s {
            self.f_max_n * hav(PI * t / self.t_load_s)
        } else {
            self.f_max_n * (1.0 - hav(PI * (t - self.t_load_s) / (self.t_unload_s - self.t_load_s)))
        }
    }

    /// Time after onset [s] at which the programmed force first reaches the
    /// fraction `frac` (0..1) of F_max: the inverse of the loading haversine,
    /// t = (t_load/π)·2·asin(√frac). Used to place the programmed onset from a
    /// measured threshold crossing (MODEL.md 12.4 alignment).
    pub fn time_to_fraction(&self, frac: f64) -> f64 {
        let frac = frac.clamp(0.0, 1.0);
        self.t_load_s / PI * 2.0 * frac.sqrt().asin()
    }
}

/// hav θ = sin²(θ/2) = (1 − cos θ)/2.
#[inline]
fn hav(theta: f64) -> f64 {
    0.5 * (1.0 - theta.cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_rows_and_pattern() {
        let rf8 = LoadSetup::get(Region::Rf, 8).unwrap();
        assert_eq!(rf8.f_max_n, 1800.0);
        assert!((rf8.t_load_s - 0.026).abs() < 1e-15 && (rf8.t_unload_s - 0.071).abs() < 1e-15);
        let ff10 = LoadSetup::get(Region::Ff, 10).unwrap();
        assert_eq!(ff10.f_max_n, 2000.0);
        assert!((ff10.t_load_s - 0.125).abs() < 1e-15 && (ff10.t_unload_s - 0.25).abs() < 1e-15);
        assert!(LoadSetup::get(Region::Rf, 0).is_none() && LoadSetup::get(Region::Ff, 11).is_none());
        let s = LoadSetup::get(Region::Rf, 1).unwrap();
        assert_eq!(s.force(0.0), 0.0);
        assert!((s.force(0.035) - 1800.0).abs() < 1e-9);
        assert!((s.force(0.0175) - 900.0).abs() < 1e-9);
        assert!((s.force(0.065) - 900.0).abs() < 1e-9);
        assert_eq!(s.force(0.095), 0.0);
        let t = s.time_to_fraction(0.05);
        assert!((s.force(t) - 90.0).abs() < 1e-9);
    }
}
