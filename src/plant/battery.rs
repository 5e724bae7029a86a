//! The flight battery: a LiPo pack of `SIM_BAT_CELLS` cells and
//! `SIM_BAT_CAP_MAH`, drained by the electrical power the rotors draw.
//!
//! Mechanical power is the rotors' drag torque times their speed,
//! P_mech = Σ d Ω_i³ (the same d as the yaw row of the mixer); the
//! electrical power is P_mech / `SIM_BAT_EFF` (motor and ESC efficiency) plus
//! the avionics' `SIM_BAT_AVION_W`. The pack is an open-circuit voltage
//! that follows the state of charge (a piecewise-linear LiPo curve per cell)
//! behind an internal resistance `SIM_BAT_R_OHM`, so the current solves
//! P = (E − I R) I. Stepped at the physics rate; SI units (V, A, W, C).
//! `SIM_BAT_CAP_MAH = 0` is an infinite battery (the paper's scenarios).

use crate::params::Params;

/// LiPo open-circuit voltage per cell against state of charge (0..1):
/// a typical discharge curve at low rate (flat 3.7–3.9 V plateau, knee
/// below 10 %).
const OCV_CURVE: [(f64, f64); 8] = [
    (0.00, 3.30),
    (0.05, 3.50),
    (0.10, 3.60),
    (0.20, 3.70),
    (0.50, 3.80),
    (0.80, 3.95),
    (0.95, 4.10),
    (1.00, 4.20),
];

/// Open-circuit voltage of one cell at state of charge `soc`, V.
pub fn cell_ocv(soc: f64) -> f64 {
    let soc = soc.clamp(0.0, 1.0);
    for w in OCV_CURVE.windows(2) {
        let ((s0, v0), (s1, v1)) = (w[0], w[1]);
        if soc <= s1 {
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0);
        }
    }
    OCV_CURVE[OCV_CURVE.len() - 1].1
}

/// The simulated pack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    /// Capacity, C (0: infinite).
    capacity_c: f64,
    cells: f64,
    r_ohm: f64,
    efficiency: f64,
    avionics_w: f64,
    /// Charge drawn so far, C.
    pub drawn_c: f64,
    /// Terminal voltage and current of the last step, V, A.
    pub voltage: f64,
    pub current: f64,
}

impl Battery {
    pub fn new(p: &Params) -> Self {
        let mut b = Self {
            capacity_c: 0.0,
            cells: 0.0,
            r_ohm: 0.0,
            efficiency: 1.0,
            avionics_w: 0.0,
            drawn_c: 0.0,
            voltage: 0.0,
            current: 0.0,
        };
        b.apply_params(p);
        b.voltage = b.open_circuit();
        b
    }

    /// Re-reads the pack's parameters (the charge drawn is kept).
    pub fn apply_params(&mut self, p: &Params) {
        self.capacity_c = p.get("SIM_BAT_CAP_MAH") * 3.6;
        self.cells = p.get("SIM_BAT_CELLS");
        self.r_ohm = p.get("SIM_BAT_R_OHM");
        self.efficiency = p.get("SIM_BAT_EFF");
        self.avionics_w = p.get("SIM_BAT_AVION_W");
    }

    /// Cells in series.
    pub fn cells(&self) -> u8 {
        self.cells as u8
    }

    /// False for the infinite battery of the paper's scenarios.
    pub fn finite(&self) -> bool {
        self.capacity_c > 0.0
    }

    /// State of charge, 0..1 (1 for the infinite battery).
    pub fn remaining(&self) -> f64 {
        if !self.finite() {
            return 1.0;
        }
        (1.0 - self.drawn_c / self.capacity_c).clamp(0.0, 1.0)
    }

    /// Open-circuit pack voltage now, V.
    pub fn open_circuit(&self) -> f64 {
        self.cells * cell_ocv(self.remaining())
    }

    /// Electrical power the rotors at `omega` (rad/s) and the avionics draw,
    /// W, for rotor drag factor `kd` (N m s²).
    pub fn power(&self, kd: f64, omega: &[f64; 4]) -> f64 {
        let mech: f64 = omega.iter().map(|w| kd * w * w * w.abs()).sum();
        mech / self.efficiency + self.avionics_w
    }

    /// One step of `dt` s drawing `power_w`.
    pub fn step(&mut self, power_w: f64, dt: f64) {
        let e = self.open_circuit();
        // P = (E − I R) I; the smaller root is the physical one. Beyond the
        // pack's maximum power (E²/4R) it delivers that maximum.
        let disc = (e * e - 4.0 * self.r_ohm * power_w).max(0.0);
        self.current = if self.r_ohm > 0.0 {
            (e - disc.sqrt()) / (2.0 * self.r_ohm)
        } else if e > 0.0 {
            power_w / e
        } else {
            0.0
        };
        self.voltage = e - self.current * self.r_ohm;
        if self.finite() {
            self.drawn_c += self.current * dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cell_curve_is_monotonic_from_empty_to_full() {
        assert_eq!(cell_ocv(1.0), 4.2);
        assert_eq!(cell_ocv(0.0), 3.3);
        let mut last = 0.0;
        for k in 0..=100 {
            let v = cell_ocv(k as f64 / 100.0);
            assert!(v >= last);
            last = v;
        }
    }

    #[test]
    fn current_and_voltage_satisfy_the_power_balance() {
        let mut p = Params::default();
        p.set("SIM_BAT_CAP_MAH", 2200.0).unwrap();
        let mut b = Battery::new(&p);
        b.step(60.0, 0.001);
        assert!((b.voltage * b.current - 60.0).abs() < 1e-9);
        assert!(b.voltage < b.open_circuit());
        // 1 h at 2.2 A empties 2200 mAh.
        let mut c = Battery::new(&p);
        let i = 2.2;
        let e = c.open_circuit();
        let power = (e - i * c.r_ohm) * i;
        c.step(power, 1.0);
        assert!((c.drawn_c - 2.2).abs() < 1e-9);
    }
}
