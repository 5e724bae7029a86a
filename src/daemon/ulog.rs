//! A PX4 ULog writer (the `.ulg` format of PX4's logger, read by pyulog,
//! PlotJuggler and Flight Review; format described in PX4's
//! `docs/en/dev_log/ulog_file_format.md`), and the topics the daemon logs.
//!
//! A file is the 16-byte header (magic `ULog\x01\x12\x35`, version 1, start
//! time in µs), the flag-bits message, then definitions (formats, info,
//! parameters, subscriptions) and data. Every message is a `u16` payload
//! length, a `u8` type and the payload, little-endian and packed. Data
//! messages carry a topic's fields in the order of its format, the first
//! being `uint64_t timestamp` (µs of sim time since the daemon started, as
//! PX4's `hrt_absolute_time`).
//!
//! The topics use PX4's names and field names (frames NED/FRD as PX4's),
//! so Flight Review and PlotJuggler's PX4 layouts find them:
//! `vehicle_local_position` and `vehicle_attitude` (the estimate),
//! `vehicle_angular_velocity`, `vehicle_global_position`,
//! `vehicle_local_position_setpoint` (the reference), `actuator_outputs`
//! (rotor speeds in rad/s, not PWM), `actuator_motors` (rotor speed / limit,
//! 0..1) and `vehicle_status` (arming state, PX4 `nav_state` and
//! `failsafe`; ours: `failsafe_trigger`, the failsafe in control as the
//! flight-record CSV's `failsafe` column codes it, and `fence_breaches`).

use std::io::{self, Write};

use crate::flight::{FlightMode, VehicleStatus};
use crate::frames::{enu_to_ned, quat_ned_frd, rates_flu_to_frd, yaw_enu_to_ned, Ltp};
use crate::params::Params;

/// First seven bytes of every ULog file; the eighth is the version.
pub const MAGIC: [u8; 7] = *b"ULog\x01\x12\x35";
/// The file format version written.
pub const VERSION: u8 = 1;

/// Writes ULog messages to `W` (buffer it: every message is one small write).
pub struct ULogWriter<W: Write> {
    w: W,
    formats: Vec<(&'static str, usize)>,
    subscribed: u16,
}

/// A subscribed topic: its message id and payload size without the timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sub {
    pub id: u16,
    pub size: usize,
}

/// Size in bytes of a ULog field type (`float`, `uint8_t[4]`, ...).
fn type_size(ty: &str) -> usize {
    let (base, n) = match ty.split_once('[') {
        Some((b, rest)) => (b, rest.trim_end_matches(']').parse().unwrap_or(0)),
        None => (ty, 1),
    };
    let one = match base {
        "int8_t" | "uint8_t" | "bool" | "char" => 1,
        "int16_t" | "uint16_t" => 2,
        "int32_t" | "uint32_t" | "float" => 4,
        "int64_t" | "uint64_t" | "double" => 8,
        _ => 0,
    };
    one * n
}

impl<W: Write> ULogWriter<W> {
    /// Writes the file header and the flag bits (no flags, no appended data).
    pub fn new(mut w: W, start_us: u64) -> io::Result<Self> {
        w.write_all(&MAGIC)?;
        w.write_all(&[VERSION])?;
        w.write_all(&start_us.to_le_bytes())?;
        let mut s = Self {
            w,
            formats: Vec::new(),
            subscribed: 0,
        };
        s.message(b'B', &[0u8; 8 + 8 + 24])?;
        Ok(s)
    }

    fn message(&mut self, kind: u8, payload: &[u8]) -> io::Result<()> {
        let len = u16::try_from(payload.len())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "ULog message too long"))?;
        self.w.write_all(&len.to_le_bytes())?;
        self.w.write_all(&[kind])?;
        self.w.write_all(payload)
    }

    /// Defines topic `name`: a `uint64_t timestamp` then `fields` (type, name).
    pub fn format(&mut self, name: &'static str, fields: &[(&str, &str)]) -> io::Result<()> {
        let mut text = format!("{name}:uint64_t timestamp;");
        let mut size = 0;
        for (ty, field) in fields {
            let s = type_size(ty);
            if s == 0 {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("ULog type {ty} of {name}.{field}"),
                ));
            }
            size += s;
            text.push_str(&format!("{ty} {field};"));
        }
        self.formats.push((name, size));
        self.message(b'F', text.as_bytes())
    }

    fn key_value(&mut self, kind: u8, key: &str, value: &[u8]) -> io::Result<()> {
        let k = key.as_bytes();
        let mut p = Vec::with_capacity(1 + k.len() + value.len());
        p.push(k.len() as u8);
        p.extend_from_slice(k);
        p.extend_from_slice(value);
        self.message(kind, &p)
    }

    /// An information message with a string value (`sys_name`, `ver_hw`...).
    pub fn info_str(&mut self, key: &str, value: &str) -> io::Result<()> {
        self.key_value(
            b'I',
            &format!("char[{}] {key}", value.len()),
            value.as_bytes(),
        )
    }

    /// An information message with an `int32_t` value.
    pub fn info_i32(&mut self, key: &str, value: i32) -> io::Result<()> {
        self.key_value(b'I', &format!("int32_t {key}"), &value.to_le_bytes())
    }

    /// A parameter's value at start (`float` or `int32_t`, as PX4 logs them).
    pub fn param(&mut self, name: &str, value: f64, int: bool) -> io::Result<()> {
        if int {
            self.key_value(
                b'P',
                &format!("int32_t {name}"),
                &(value as i32).to_le_bytes(),
            )
        } else {
            self.key_value(
                b'P',
                &format!("float {name}"),
                &(value as f32).to_le_bytes(),
            )
        }
    }

    /// Subscribes to a defined topic (instance 0); data then uses the
    /// returned id.
    pub fn subscribe(&mut self, name: &str) -> io::Result<Sub> {
        let size = self
            .formats
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, s)| *s)
            .ok_or_else(|| {
                io::Error::new(io::ErrorKind::InvalidInput, format!("no format {name}"))
            })?;
        let id = self.subscribed;
        self.subscribed += 1;
        let mut p = vec![0u8];
        p.extend_from_slice(&id.to_le_bytes());
        p.extend_from_slice(name.as_bytes());
        self.message(b'A', &p)?;
        Ok(Sub { id, size })
    }

    /// One sample of a topic: `fields` holds the packed fields after the
    /// timestamp, exactly as many bytes as the format says.
    pub fn data(&mut self, sub: Sub, timestamp_us: u64, fields: &[u8]) -> io::Result<()> {
        if fields.len() != sub.size {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "ULog topic {}: {} bytes for a {}-byte format",
                    sub.id,
                    fields.len(),
                    sub.size
                ),
            ));
        }
        let mut p = Vec::with_capacity(2 + 8 + fields.len());
        p.extend_from_slice(&sub.id.to_le_bytes());
        p.extend_from_slice(&timestamp_us.to_le_bytes());
        p.extend_from_slice(fields);
        self.message(b'D', &p)
    }

    /// A logged text line (`L`), `level` as PX4's ('0' emergency .. '7' debug).
    pub fn log_text(&mut self, level: u8, timestamp_us: u64, text: &str) -> io::Result<()> {
        let mut p = vec![level];
        p.extend_from_slice(&timestamp_us.to_le_bytes());
        p.extend_from_slice(text.as_bytes());
        self.message(b'L', &p)
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

/// Packs fields little-endian, in format order.
#[derive(Default)]
struct Pack(Vec<u8>);

impl Pack {
    fn f(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&(v as f32).to_le_bytes());
        self
    }
    fn fs(self, vs: &[f64]) -> Self {
        vs.iter().fold(self, |p, v| p.f(*v))
    }
    fn d(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
}

/// PX4's `vehicle_status.nav_state` for a mode (NAVIGATION_STATE_*; the
/// mode table's column).
pub fn nav_state(m: FlightMode) -> u8 {
    m.info().px4_nav_state
}

/// The daemon's topics: definitions once, then one sample of each per
/// [`FlightLog::sample`].
pub struct FlightLog<W: Write> {
    w: ULogWriter<W>,
    subs: [Sub; 8],
    ltp: Ltp,
}

const LOCAL_POSITION: &[(&str, &str)] = &[
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float", "heading"),
    ("bool", "xy_valid"),
    ("bool", "z_valid"),
    ("bool", "v_xy_valid"),
    ("bool", "v_z_valid"),
];
const ATTITUDE: &[(&str, &str)] = &[("float[4]", "q")];
const ANGULAR_VELOCITY: &[(&str, &str)] = &[("float[3]", "xyz")];
const GLOBAL_POSITION: &[(&str, &str)] = &[("double", "lat"), ("double", "lon"), ("float", "alt")];
/// In PX4's field order (`vehicle_local_position_setpoint.msg`).
const SETPOINT: &[(&str, &str)] = &[
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "yaw"),
    ("float", "yawspeed"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float[3]", "acceleration"),
];
const ACTUATOR_OUTPUTS: &[(&str, &str)] = &[("uint32_t", "noutputs"), ("float[16]", "output")];
const ACTUATOR_MOTORS: &[(&str, &str)] = &[("float[12]", "control")];
const STATUS: &[(&str, &str)] = &[
    ("uint8_t", "arming_state"),
    ("uint8_t", "nav_state"),
    ("bool", "failsafe"),
    ("uint8_t", "failsafe_trigger"),
    ("uint32_t", "fence_breaches"),
];

/// The topics in subscription order (the order of `FlightLog::subs`).
const TOPICS: [(&str, &[(&str, &str)]); 8] = [
    ("vehicle_local_position", LOCAL_POSITION),
    ("vehicle_attitude", ATTITUDE),
    ("vehicle_angular_velocity", ANGULAR_VELOCITY),
    ("vehicle_global_position", GLOBAL_POSITION),
    ("vehicle_local_position_setpoint", SETPOINT),
    ("actuator_outputs", ACTUATOR_OUTPUTS),
    ("actuator_motors", ACTUATOR_MOTORS),
    ("vehicle_status", STATUS),
];

impl<W: Write> FlightLog<W> {
    /// Header, information (`sys_name`, `ver_hw`, `ver_sw`, `sys_uuid`,
    /// `time_ref_utc`), every parameter, and the topics' definitions.
    pub fn new(w: W, start_us: u64, params: &Params, ltp: Ltp, sysid: u8) -> io::Result<Self> {
        let mut w = ULogWriter::new(w, start_us)?;
        for (name, fields) in TOPICS {
            w.format(name, fields)?;
        }
        w.info_str("sys_name", "quadsitl")?;
        w.info_str("ver_hw", "SITL")?;
        w.info_str("ver_sw", env!("CARGO_PKG_VERSION"))?;
        w.info_str("sys_uuid", &format!("quadsitl-{sysid}"))?;
        w.info_i32("time_ref_utc", 0)?;
        for (i, def) in crate::params::table::PARAMS.iter().enumerate() {
            let v = params.get_index(i).unwrap_or(def.default);
            w.param(
                def.name,
                v,
                def.kind == crate::params::table::ParamType::Int,
            )?;
        }
        let mut subs = [Sub { id: 0, size: 0 }; 8];
        for (s, (name, _)) in subs.iter_mut().zip(TOPICS) {
            *s = w.subscribe(name)?;
        }
        Ok(Self { w, subs, ltp })
    }

    /// One sample of every topic from the published status.
    pub fn sample(&mut self, st: &VehicleStatus) -> io::Result<()> {
        let t = st.time_us;
        let m = &st.measured;
        let p = enu_to_ned(&m.pos_enu);
        let v = enu_to_ned(&m.vel_enu);
        let valid = st.nav.as_ref().is_none_or(|n| !n.gps_off);
        let lp = Pack::default()
            .fs(&[p.x, p.y, p.z, v.x, v.y, v.z, yaw_enu_to_ned(m.euler.z)])
            .u8(valid as u8)
            .u8(1)
            .u8(valid as u8)
            .u8(1);
        self.w.data(self.subs[0], t, &lp.0)?;
        self.w.data(
            self.subs[1],
            t,
            &Pack::default().fs(&quat_ned_frd(&m.euler)).0,
        )?;
        let w = rates_flu_to_frd(&m.omega_flu);
        self.w
            .data(self.subs[2], t, &Pack::default().fs(&[w.x, w.y, w.z]).0)?;
        let g = self.ltp.to_geo(&m.pos_enu);
        self.w.data(
            self.subs[3],
            t,
            &Pack::default().d(g.lat_deg).d(g.lon_deg).f(g.alt_m).0,
        )?;
        // Without a reference (motors off) PX4 logs no setpoint; NaN says so.
        let (rp, rv, ra, yaw, yaw_rate) = match &st.reference {
            Some(r) => (
                enu_to_ned(&r.pos_enu),
                enu_to_ned(&r.vel_enu),
                enu_to_ned(&r.acc_enu),
                yaw_enu_to_ned(r.yaw),
                -r.yaw_rate,
            ),
            None => {
                let n = nalgebra::Vector3::repeat(f64::NAN);
                (n, n, n, f64::NAN, f64::NAN)
            }
        };
        let sp = Pack::default().fs(&[
            rp.x, rp.y, rp.z, yaw, yaw_rate, rv.x, rv.y, rv.z, ra.x, ra.y, ra.z,
        ]);
        self.w.data(self.subs[4], t, &sp.0)?;
        let mut out = [0.0; 16];
        out[..4].copy_from_slice(&st.rotor_speed);
        self.w
            .data(self.subs[5], t, &Pack::default().u32(4).fs(&out).0)?;
        let mut ctl = [f64::NAN; 12];
        for (c, w) in ctl.iter_mut().zip(st.rotor_speed) {
            *c = if st.rotor_max > 0.0 {
                w / st.rotor_max
            } else {
                0.0
            };
        }
        self.w.data(self.subs[6], t, &Pack::default().fs(&ctl).0)?;
        // PX4's arming_state: 1 standby, 2 armed.
        let status = Pack::default()
            .u8(if st.armed { 2 } else { 1 })
            .u8(nav_state(st.mode))
            .u8(st.failsafe.is_some() as u8)
            .u8(st.failsafe.map_or(0, |(t, _)| t.code()))
            .u32(st.fence_breaches);
        self.w.data(self.subs[7], t, &status.0)
    }

    /// A commander event as a logged line ('6' info, '4' warning, '2' critical).
    pub fn text(&mut self, level: u8, t_us: u64, text: &str) -> io::Result<()> {
        self.w.log_text(level, t_us, text)
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Splits a ULog body (after the 16-byte header) into (type, payload).
    fn messages(b: &[u8]) -> Vec<(u8, Vec<u8>)> {
        let mut out = Vec::new();
        let mut i = 16;
        while i < b.len() {
            let n = u16::from_le_bytes([b[i], b[i + 1]]) as usize;
            out.push((b[i + 2], b[i + 3..i + 3 + n].to_vec()));
            i += 3 + n;
        }
        assert_eq!(i, b.len(), "messages end exactly at the end of the file");
        out
    }

    #[test]
    fn writer_format() {
        let mut buf = Vec::new();
        {
            let mut w = ULogWriter::new(&mut buf, 1234).unwrap();
            w.format("t", &[("float", "x"), ("uint8_t[3]", "a")])
                .unwrap();
            w.info_str("sys_name", "quadsitl").unwrap();
            w.param("MPC_XY_CRUISE", 5.0, false).unwrap();
            let s = w.subscribe("t").unwrap();
            assert_eq!(s, Sub { id: 0, size: 7 });
            w.data(s, 99, &[0, 0, 128, 63, 1, 2, 3]).unwrap();
            assert!(w.data(s, 100, &[0; 6]).is_err(), "short sample refused");
            assert!(w.subscribe("nope").is_err());
            assert!(w.format("u", &[("quaternion", "q")]).is_err());
        }
        assert_eq!(&buf[..7], b"ULog\x01\x12\x35");
        assert_eq!(buf[7], 1);
        assert_eq!(u64::from_le_bytes(buf[8..16].try_into().unwrap()), 1234);
        let m = messages(&buf);
        assert_eq!(m[0].0, b'B');
        assert_eq!(m[0].1.len(), 40);
        assert_eq!(
            m[1],
            (b'F', b"t:uint64_t timestamp;float x;uint8_t[3] a;".to_vec())
        );
        let key = "char[8] sys_name";
        let mut info = vec![key.len() as u8];
        info.extend_from_slice(key.as_bytes());
        info.extend_from_slice(b"quadsitl");
        assert_eq!(m[2], (b'I', info));
        let mut param = vec!["float MPC_XY_CRUISE".len() as u8];
        param.extend_from_slice(b"float MPC_XY_CRUISE");
        param.extend_from_slice(&5.0f32.to_le_bytes());
        assert_eq!(m[3], (b'P', param));
        assert_eq!(m[4], (b'A', vec![0, 0, 0, b't']));
        let mut d = vec![0, 0];
        d.extend_from_slice(&99u64.to_le_bytes());
        d.extend_from_slice(&[0, 0, 128, 63, 1, 2, 3]);
        assert_eq!(m[5], (b'D', d));
        assert_eq!(m.len(), 6);
    }

    #[test]
    fn flight_log_samples_match_their_formats() {
        let params = Params::default();
        let ltp = Ltp::new(crate::daemon::DEFAULT_HOME);
        let mut v =
            crate::flight::Vehicle::new(params.clone(), crate::control::ControllerKind::DEFAULT)
                .unwrap();
        let mut buf = Vec::new();
        {
            let mut log = FlightLog::new(&mut buf, 0, &params, ltp, 1).unwrap();
            for _ in 0..3 {
                let _ = v.step(true);
                log.sample(v.status()).unwrap();
            }
            log.text(b'6', 5, "armed").unwrap();
        }
        let m = messages(&buf);
        let count = |k: u8| m.iter().filter(|(t, _)| *t == k).count();
        assert_eq!(count(b'F'), TOPICS.len());
        assert_eq!(count(b'A'), TOPICS.len());
        assert_eq!(count(b'D'), 3 * TOPICS.len());
        assert_eq!(count(b'P'), crate::params::table::PARAMS.len());
        assert_eq!(count(b'L'), 1);
        // Every data message is 2 (id) + 8 (timestamp) + the format's size.
        let sizes: Vec<usize> = TOPICS
            .iter()
            .map(|(_, f)| f.iter().map(|(t, _)| type_size(t)).sum())
            .collect();
        for (_, p) in m.iter().filter(|(t, _)| *t == b'D') {
            let id = u16::from_le_bytes([p[0], p[1]]) as usize;
            assert_eq!(p.len(), 10 + sizes[id]);
        }
        // Definitions come before the first data message.
        let first_d = m.iter().position(|(t, _)| *t == b'D').unwrap();
        assert!(m[..first_d].iter().all(|(t, _)| *t != b'D'));
        assert!(m[first_d..].iter().all(|(t, _)| *t == b'D' || *t == b'L'));
    }
}
