//! Sensor faults of the simulated world (`SIM_GYRO_FAIL`, `SIM_ACC_FAIL`,
//! `SIM_BARO_FAIL`, `SIM_MAG_FAIL`; the GPS has `SIM_GPS_OFF`), as PX4
//! SITL's failure injection offers them: a sensor that is **off** delivers
//! nothing; one that is **stuck** keeps delivering its last good reading,
//! newly time-stamped, at its own rate. Applied to each sample as the suite
//! produces it (sim time in µs).
//!
//! The power module has `SIM_BAT_FAIL` ([`BatteryFault`]): what the
//! autopilot reads of the pack (remaining charge 0..1, terminal voltage V),
//! while the plant's pack drains on as it does.

/// State of one sensor (the parameter's value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SensorFault {
    #[default]
    Ok,
    Off,
    Stuck,
}

impl SensorFault {
    /// From a `SIM_*_FAIL` value: 0 ok, 1 off, 2 stuck.
    pub fn from_param(v: f64) -> Self {
        match v as u8 {
            1 => SensorFault::Off,
            2 => SensorFault::Stuck,
            _ => SensorFault::Ok,
        }
    }
}

/// A fault and the last good reading, for one sensor stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Faulty<S> {
    pub fault: SensorFault,
    last: Option<S>,
}

impl<S> Default for Faulty<S> {
    fn default() -> Self {
        Self {
            fault: SensorFault::Ok,
            last: None,
        }
    }
}

impl<S: Copy> Faulty<S> {
    /// Records a good reading that passed unchanged (the fast path of a
    /// sensor without a fault; what [`Self::apply`] does when `Ok`).
    #[inline]
    pub fn keep(&mut self, s: &S) {
        self.last = Some(*s);
    }

    /// What the sensor delivers instead of `sample` (the due reading, if
    /// any); `restamp` puts the current time on a repeated reading.
    pub fn apply(&mut self, sample: Option<S>, restamp: impl Fn(&mut S, &S)) -> Option<S> {
        let s = sample?;
        match self.fault {
            SensorFault::Ok => {
                self.last = Some(s);
                Some(s)
            }
            SensorFault::Off => None,
            SensorFault::Stuck => {
                let mut held = *self.last.get_or_insert(s);
                restamp(&mut held, &s);
                Some(held)
            }
        }
    }
}

/// The power module's fault (`SIM_BAT_FAIL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BatteryFault {
    #[default]
    Ok,
    /// Reads empty: 0 % and the empty pack's voltage (a collapsed pack).
    Off,
    /// Reads half the remaining charge, and the voltage that goes with it.
    Wrong,
}

impl BatteryFault {
    /// From a `SIM_BAT_FAIL` value: 0 ok, 1 off, 2 wrong.
    pub fn from_param(v: f64) -> Self {
        match v as u8 {
            1 => BatteryFault::Off,
            2 => BatteryFault::Wrong,
            _ => BatteryFault::Ok,
        }
    }

    /// What the power module reports of a pack of `cells` cells at
    /// `remaining` (0..1) and terminal `voltage` (V): (remaining, voltage).
    pub fn read(self, remaining: f64, voltage: f64, cells: f64) -> (f64, f64) {
        use crate::plant::battery::cell_ocv;
        // The load's sag (open circuit minus terminal) stays in the reading.
        let sag = cells * cell_ocv(remaining) - voltage;
        let at = |soc: f64| (soc, cells * cell_ocv(soc) - sag);
        match self {
            BatteryFault::Ok => (remaining, voltage),
            BatteryFault::Off => (0.0, cells * cell_ocv(0.0)),
            BatteryFault::Wrong => at(remaining * 0.5),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_battery_off_reads_empty_a_wrong_one_half_its_charge() {
        let ok = BatteryFault::from_param(0.0).read(0.8, 11.5, 3.0);
        assert_eq!(ok, (0.8, 11.5));
        let (r, v) = BatteryFault::from_param(1.0).read(0.8, 11.5, 3.0);
        assert_eq!(r, 0.0);
        assert!((v - 9.9).abs() < 1e-9, "{v}");
        let (r, v) = BatteryFault::from_param(2.0).read(0.8, 11.5, 3.0);
        assert_eq!(r, 0.4);
        assert!(v < 11.5 && v > 9.9, "{v}");
    }

    #[test]
    fn off_delivers_nothing_stuck_repeats_the_last_good_reading_with_new_times() {
        let stamp = |h: &mut (u64, f64), s: &(u64, f64)| h.0 = s.0;
        let mut f = Faulty::default();
        assert_eq!(f.apply(Some((1, 1.0)), stamp), Some((1, 1.0)));
        assert_eq!(f.apply(None, stamp), None, "nothing due");
        f.fault = SensorFault::Stuck;
        assert_eq!(f.apply(Some((2, 2.0)), stamp), Some((2, 1.0)));
        assert_eq!(f.apply(Some((3, 3.0)), stamp), Some((3, 1.0)));
        f.fault = SensorFault::Off;
        assert_eq!(f.apply(Some((4, 4.0)), stamp), None);
        f.fault = SensorFault::Ok;
        assert_eq!(f.apply(Some((5, 5.0)), stamp), Some((5, 5.0)));
        assert_eq!(SensorFault::from_param(2.0), SensorFault::Stuck);
        assert_eq!(SensorFault::from_param(1.0), SensorFault::Off);
        assert_eq!(SensorFault::from_param(0.0), SensorFault::Ok);
    }
}
