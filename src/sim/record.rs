//! The loop's time series, one schema for every writer: the headless runner
//! (`quadsitl fly --csv`, plots) and the daemon's flight records write the
//! same columns from the same [`loop_row`]. One row per sample: sim time (s),
//! true and measured state (ENU m, m/s, ZYX Euler rad, FLU rad/s), the
//! reference, the attitude reference, rotor commands (rad/s), the wrench
//! set-point, the SMDO's disturbance estimate and the injected disturbance;
//! then the flight stack's columns (zero for a bare [`Sim`], filled in by
//! `flight::Vehicle::record_row`): `failsafe`, the failsafe in control
//! (0 none, 1 GCS link, 2 offboard, 3 GPS, 4 battery, 5 RC, 6 geofence:
//! `flight::failsafe::Trigger::code`), and `fence_breaches`, the geofence
//! breaches so far (a row where it grows is a breach).

use std::io::Write;

use super::Sim;
use crate::msg::Reference;

/// CSV header of the time series.
pub const CSV_HEADER: &str = "t,x,y,z,vx,vy,vz,roll,pitch,yaw,p,q,r,\
m_x,m_y,m_z,m_vx,m_vy,m_vz,m_roll,m_pitch,m_yaw,m_p,m_q,m_r,\
ref_x,ref_y,ref_z,ref_vx,ref_vy,ref_vz,ref_ax,ref_ay,ref_az,ref_yaw,\
att_ref_roll,att_ref_pitch,att_ref_yaw,w1,w2,w3,w4,thrust_sp,tau_x_sp,tau_y_sp,tau_z_sp,\
dist_x,dist_y,dist_z,inj_ax,inj_ay,inj_az,inj_mx,inj_my,inj_mz,saturated,\
failsafe,fence_breaches";

/// Number of columns of [`CSV_HEADER`] and of a [`loop_row`].
pub const CSV_COLUMNS: usize = 58;

/// Index of the `failsafe` column (then `fence_breaches`).
pub const FAILSAFE_COLUMN: usize = 56;

/// One sample of the loop, in [`CSV_HEADER`] order.
pub type Row = [f64; CSV_COLUMNS];

/// The current loop state as one row of the time series.
pub fn loop_row(sim: &Sim, r: &Reference) -> Row {
    let s = &sim.plant.state;
    let m = &sim.meas;
    let o = &sim.out;
    let mut row: Row = [0.0; CSV_COLUMNS];
    let mut k = 0;
    let mut put = |v: f64| {
        row[k] = v;
        k += 1;
    };
    put(sim.time());
    for st in [s, m] {
        for v in [st.pos_enu, st.vel_enu, st.euler, st.omega_flu] {
            v.iter().for_each(|x| put(*x));
        }
    }
    for v in [r.pos_enu, r.vel_enu, r.acc_enu] {
        v.iter().for_each(|x| put(*x));
    }
    put(r.yaw);
    o.att_ref.iter().for_each(|x| put(*x));
    o.rotor_cmd.iter().for_each(|x| put(*x));
    put(o.wrench_sp.thrust);
    o.wrench_sp.torque_flu.iter().for_each(|x| put(*x));
    o.dist_est.iter().for_each(|x| put(*x));
    // The injected disturbance as an acceleration on the true mass: what the
    // observer's estimate should mirror (with opposite sign convention e = r − p).
    let d = &sim.plant.disturbance;
    (d.last_force / sim.plant.params.mass)
        .iter()
        .for_each(|x| put(*x));
    d.last_torque.iter().for_each(|x| put(*x));
    put(o.saturated as u8 as f64);
    // No flight stack here: no failsafe, no fence.
    put(0.0);
    put(0.0);
    debug_assert_eq!(k, CSV_COLUMNS);
    row
}

/// Writes one CSV row of the current loop state.
pub fn write_csv_row(w: &mut dyn Write, sim: &Sim, r: &Reference) -> std::io::Result<()> {
    write_row(w, &loop_row(sim, r))
}

/// Writes one CSV row.
pub fn write_row(w: &mut dyn Write, row: &Row) -> std::io::Result<()> {
    for (i, v) in row.iter().enumerate() {
        if i > 0 {
            w.write_all(b",")?;
        }
        write!(w, "{v}")?;
    }
    w.write_all(b"\n")
}
