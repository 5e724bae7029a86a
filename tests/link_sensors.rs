//! The sensor suite and the estimator over MAVLink (`SIM_SENSORS=1`): the
//! raw sensors stream (HIGHRES_IMU, GPS_RAW_INT, SCALED_PRESSURE), the
//! estimator reports itself (ESTIMATOR_STATUS), telemetry carries the
//! estimate rather than the truth, and arming is refused with a reason until
//! the estimator has converged.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;
use quadsitl::params::Params;

fn sensors_on() -> Params {
    let mut p = Params::default();
    p.set("SIM_SENSORS", 1.0).unwrap();
    p
}

#[test]
fn arming_waits_for_the_estimator_and_raw_sensors_stream() {
    let (h, addr) = start_with(1.0, sensors_on());
    let mut c = Client::new(addr);
    // At once: the EKF is still aligning, so arming is refused and the
    // ground station is told why.
    let ack = c.command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ack.result, MavResult::MAV_RESULT_DENIED);
    c.pump(Duration::from_millis(200));
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("estimator not converged")),
        "{:?}",
        c.texts()
    );

    // Within a few seconds it converges and arming goes through.
    let end = Instant::now() + Duration::from_secs(20);
    let mut armed = false;
    while Instant::now() < end && !armed {
        c.pump(Duration::from_millis(500));
        let ack = c.command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        armed = ack.result == MavResult::MAV_RESULT_ACCEPTED;
    }
    assert!(armed, "the estimator never converged");

    // The raw sensors: an accelerometer at rest reads the specific force,
    // −g along body z in FRD; the GPS has a 3-D fix; the barometer reads
    // the ISA pressure near the home altitude.
    let imu = c
        .wait(Duration::from_secs(3), |m| match m {
            MavMessage::HIGHRES_IMU(d) => Some(d.clone()),
            _ => None,
        })
        .expect("HIGHRES_IMU streams");
    assert!((imu.zacc + 9.81).abs() < 0.3, "zacc {}", imu.zacc);
    assert!(imu.xacc.abs() < 0.3 && imu.yacc.abs() < 0.3, "{imu:?}");
    assert!(imu.xgyro.abs() < 0.05 && imu.zgyro.abs() < 0.05, "{imu:?}");
    let gps = c
        .wait(Duration::from_secs(3), |m| match m {
            MavMessage::GPS_RAW_INT(d) => Some(d.clone()),
            _ => None,
        })
        .expect("GPS_RAW_INT streams");
    assert_eq!(gps.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert!(gps.satellites_visible >= 6 && gps.eph < 500, "{gps:?}");
    let baro = c
        .wait(Duration::from_secs(3), |m| match m {
            MavMessage::SCALED_PRESSURE(d) => Some(d.clone()),
            _ => None,
        })
        .expect("SCALED_PRESSURE streams");
    assert!(
        baro.press_abs > 850.0 && baro.press_abs < 1013.25,
        "{baro:?}"
    );
    let est = c
        .wait(Duration::from_secs(3), |m| match m {
            MavMessage::ESTIMATOR_STATUS(d) => Some(d.clone()),
            _ => None,
        })
        .expect("ESTIMATOR_STATUS streams");
    assert!(est.flags.contains(
        EstimatorStatusFlags::ESTIMATOR_ATTITUDE | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS
    ));
    assert!(est.pos_horiz_ratio < 1.0 && est.vel_ratio < 1.0, "{est:?}");

    // Telemetry is the estimate: near the truth (GPS-grade), not the truth.
    let lp = c
        .wait(Duration::from_secs(3), |m| match m {
            MavMessage::LOCAL_POSITION_NED(d) => Some(d.clone()),
            _ => None,
        })
        .expect("LOCAL_POSITION_NED streams");
    let truth = h.status().truth.pos_enu;
    let dn = lp.x as f64 - truth.y;
    let de = lp.y as f64 - truth.x;
    let off = (dn * dn + de * de).sqrt();
    assert!(off < 5.0, "estimate {off} m from the truth");
    assert!(off > 1e-4, "telemetry shows the truth, not the estimate");
    h.stop();
}
