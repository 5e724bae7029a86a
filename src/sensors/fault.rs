//! Sensor faults of the simulated world (`SIM_GYRO_FAIL`, `SIM_ACC_FAIL`,
//! `SIM_BARO_FAIL`, `SIM_MAG_FAIL`; the GPS has `SIM_GPS_OFF`), as PX4
//! SITL's failure injection offers them: a sensor that is **off** delivers
//! nothing; one that is **stuck** keeps delivering its last good reading,
//! newly time-stamped, at its own rate. Applied to each sample as the suite
//! produces it (sim time in µs).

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

#[cfg(test)]
mod tests {
    use super::*;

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
