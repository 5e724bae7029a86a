//! What the vehicle keeps across restarts (SPEC §10 `--state-dir`), as PX4
//! SITL keeps its rootfs: `params.params` (QGC `.params` text: every
//! parameter set over MAVLink, or restored from the file, whose value
//! differs from its default) and `mission.plan` (the last accepted mission,
//! QGC plan format).
//!
//! Every write goes to a temporary file in the same directory, is flushed
//! and then renamed over the old one, so a crash leaves either the old or
//! the new file, never half of one. `params.params` ends with an
//! [`END_MARK`] line, so a file cut short at a line boundary is still seen
//! as truncated. A file that cannot be read back is reported (the returned
//! notes, which the daemon logs and sends as STATUSTEXT to every new peer)
//! and renamed `*.bad`; the daemon then starts on defaults for that file
//! only, and the other file is restored as usual.
//!
//! Command-line parameters (`--param`, `--params`) apply on top of the
//! restored ones and are not written unless a client sets them again over
//! MAVLink: the state is what the vehicle was told, not how it was started.
//!
//! Files are written on the daemon's loop right after the change that
//! caused them (a PARAM_SET, an accepted upload, a clear); they are small
//! (a 2000-item plan is under 1 MB).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::math::geo::Geodetic;
use crate::mission::{MissionFile, MissionItem};
use crate::params::{ParamType, Params, PARAMS};

/// File of the parameters.
pub const PARAMS_FILE: &str = "params.params";
/// File of the mission.
pub const MISSION_FILE: &str = "mission.plan";
/// File of the MAVLink 2 signing key and last timestamp (mode 0600): the
/// 32-byte key then the timestamp as 8 bytes little-endian, as PX4's
/// `mavlink-signing-key.bin`.
pub const SIGNING_FILE: &str = "signing.key";
/// Last accepted signing timestamp per stream: lines `LINK SYSID COMPID TS`.
pub const STREAMS_FILE: &str = "signing.streams";
/// A signing stream (link id, system, component) and its last timestamp.
pub type Stream = ((u8, u32, u8), u64);

/// Length of [`SIGNING_FILE`].
const SIGNING_LEN: usize = 40;

/// Last line of a complete `params.params`.
pub const END_MARK: &str = "# end of quadsitl state";

/// A state directory (created on the first write, not before: a daemon that
/// refuses its configuration leaves nothing behind).
#[derive(Debug, Clone)]
pub struct StateDir {
    dir: PathBuf,
    /// Parameters the state holds (table index → value): restored from
    /// the file or set over MAVLink since.
    kept: BTreeMap<usize, f64>,
}

/// What a start found in the state directory.
#[derive(Debug, Default)]
pub struct Restored {
    /// Parameters restored (name, value), in table order.
    pub params: Vec<(&'static str, f64)>,
    /// The stored mission, if any.
    pub mission: Option<Vec<MissionItem>>,
    /// Problems to report (a file set aside, a value refused).
    pub notes: Vec<String>,
}

impl StateDir {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            kept: BTreeMap::new(),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Reads both files; applies the parameters to `params`, except those
    /// `params` already holds a non-default value for (the command line
    /// wins). Corrupt files are renamed `*.bad` and named in the notes.
    pub fn restore(&mut self, params: &mut Params) -> Restored {
        let mut r = Restored::default();
        let pp = self.path(PARAMS_FILE);
        match std::fs::read_to_string(&pp) {
            Ok(text) => match parse_params(&text) {
                Ok(list) => {
                    for (name, value) in list {
                        let Some(def) = Params::def(name) else {
                            continue;
                        };
                        if params.get(name) != def.default {
                            r.notes.push(format!(
                                "{}: {name} given on the command line, stored {value} not used",
                                pp.display()
                            ));
                            continue;
                        }
                        match params.set(name, value) {
                            Ok(i) => {
                                self.kept.insert(i, params.get(name));
                                r.params.push((PARAMS[i].name, params.get(name)));
                            }
                            // A value the table no longer accepts (a range
                            // narrowed in a new version): that one only.
                            Err(e) => r
                                .notes
                                .push(format!("{}: {name} not restored: {e}", pp.display())),
                        }
                    }
                }
                Err(why) => r.notes.push(set_aside(&pp, &why)),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => r.notes.push(format!("{}: cannot read: {e}", pp.display())),
        }
        let mp = self.path(MISSION_FILE);
        if mp.exists() {
            match MissionFile::load(&mp) {
                Ok(f) => r.mission = Some(f.all_items()),
                Err(e) => r.notes.push(set_aside(&mp, &e.to_string())),
            }
        }
        r
    }

    /// Notes that parameter `index` was set to `value` over MAVLink.
    pub fn keep_param(&mut self, index: usize, value: f64) {
        self.kept.insert(index, value);
    }

    /// Writes `params.params` (atomically).
    pub fn save_params(&self, sysid: u8) -> std::io::Result<()> {
        write_atomic(&self.path(PARAMS_FILE), &params_text(&self.kept, sysid))
    }

    /// Reads `signing.key`: the key and last timestamp, `None` when there is
    /// no file. A file of the wrong length is set aside (the report is the
    /// error) and the daemon starts without a key.
    pub fn load_signing(&self) -> Result<Option<([u8; 32], u64)>, String> {
        let p = self.path(SIGNING_FILE);
        match std::fs::read(&p) {
            Ok(b) if b.len() == SIGNING_LEN => {
                let mut key = [0u8; 32];
                key.copy_from_slice(&b[..32]);
                let mut ts = [0u8; 8];
                ts.copy_from_slice(&b[32..]);
                Ok(Some((key, u64::from_le_bytes(ts))))
            }
            Ok(b) => Err(set_aside(
                &p,
                &format!("{} bytes, expected {SIGNING_LEN}", b.len()),
            )),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("{}: cannot read: {e}", p.display())),
        }
    }

    /// Writes `signing.key` (atomically, mode 0600), or removes it when
    /// there is no key.
    pub fn save_signing(&self, key: Option<&[u8; 32]>, timestamp: u64) -> std::io::Result<()> {
        let p = self.path(SIGNING_FILE);
        let Some(key) = key else {
            for f in [p, self.path(STREAMS_FILE)] {
                match std::fs::remove_file(&f) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
                    _ => {}
                }
            }
            return Ok(());
        };
        let mut b = key.to_vec();
        b.extend(timestamp.to_le_bytes());
        write_atomic_mode(&p, &b, 0o600)
    }

    /// Reads `signing.streams` (none when absent or unreadable: a bad line
    /// only loses replay protection across this restart, and is reported).
    pub fn load_streams(&self) -> (Vec<Stream>, Option<String>) {
        let p = self.path(STREAMS_FILE);
        let Ok(text) = std::fs::read_to_string(&p) else {
            return (Vec::new(), None);
        };
        let mut v = Vec::new();
        for line in text.lines() {
            let c: Vec<&str> = line.split_whitespace().collect();
            let parsed = match c[..] {
                [l, s, k, t] => (|| {
                    Some((
                        (l.parse().ok()?, s.parse().ok()?, k.parse().ok()?),
                        t.parse().ok()?,
                    ))
                })(),
                _ => None,
            };
            match parsed {
                Some(x) => v.push(x),
                None => return (v, Some(set_aside(&p, &format!("bad line '{line}'")))),
            }
        }
        (v, None)
    }

    /// Writes `signing.streams` (atomically, mode 0600).
    pub fn save_streams(&self, streams: &[Stream]) -> std::io::Result<()> {
        let mut t = String::new();
        for ((l, s, k), ts) in streams {
            t.push_str(&format!("{l} {s} {k} {ts}\n"));
        }
        write_atomic_mode(&self.path(STREAMS_FILE), t.as_bytes(), 0o600)
    }

    /// Writes `mission.plan` (atomically) from mission, fence and rally items
    /// (each item's type says which), or removes it when there are none.
    pub fn save_mission(&self, items: &[MissionItem], home: Geodetic) -> std::io::Result<()> {
        let p = self.path(MISSION_FILE);
        if items.is_empty() {
            return match std::fs::remove_file(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
                _ => Ok(()),
            };
        }
        let f = MissionFile::from_all(home, items);
        write_atomic(&p, &f.to_text(crate::mission::FileFormat::Plan))
    }
}

/// Renames a corrupt file to `*.bad`; returns the report.
fn set_aside(path: &Path, why: &str) -> String {
    let mut bad = path.as_os_str().to_owned();
    bad.push(".bad");
    let bad = PathBuf::from(bad);
    match std::fs::rename(path, &bad) {
        Ok(()) => format!(
            "State file {} is corrupt ({why}); set aside as {}, starting on defaults for it",
            path.display(),
            bad.display()
        ),
        Err(e) => format!(
            "State file {} is corrupt ({why}) and could not be set aside: {e}",
            path.display()
        ),
    }
}

/// The `.params` text of the kept parameters that differ from their default.
pub fn params_text(kept: &BTreeMap<usize, f64>, sysid: u8) -> String {
    let mut s = String::from(
        "# Onboard parameters for Vehicle 1 (quadsitl state)\n#\n# Vehicle-Id Component-Id Name Value Type\n",
    );
    for (&i, &v) in kept {
        let Some(def) = PARAMS.get(i) else {
            continue;
        };
        if v == def.default {
            continue;
        }
        // MAV_PARAM_TYPE: 9 REAL32, 6 INT32 (QGC's column). A float prints
        // as the shortest text that reads back to the same f32.
        let (text, kind) = match def.kind {
            ParamType::Float => (format!("{}", v as f32), 9),
            ParamType::Int => (format!("{}", v as i64), 6),
        };
        s.push_str(&format!("{sysid}\t1\t{}\t{text}\t{kind}\n", def.name));
    }
    s.push_str(END_MARK);
    s.push('\n');
    s
}

/// Parses a state `params.params`: every line a comment or `sysid compid
/// NAME VALUE TYPE`, the last one [`END_MARK`].
pub fn parse_params(text: &str) -> Result<Vec<(&'static str, f64)>, String> {
    if text.lines().last().map(str::trim) != Some(END_MARK) {
        return Err("truncated: no end mark".into());
    }
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        let [_, _, name, value, _] = cols[..] else {
            return Err(format!("line {}: expected 5 columns", n + 1));
        };
        let def = Params::def(name).ok_or_else(|| format!("line {}: unknown {name}", n + 1))?;
        let v: f64 = value
            .parse()
            .map_err(|_| format!("line {}: {name}: '{value}' is not a number", n + 1))?;
        out.push((def.name, v));
    }
    Ok(out)
}

/// Temporary file, flush, then rename over `path` (creating the directory).
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    write_atomic_mode(path, text.as_bytes(), 0o644)
}

/// [`write_atomic`] of bytes, the file created with permissions `mode`
/// (Unix; the temporary file has them before any byte is written).
fn write_atomic_mode(path: &Path, bytes: &[u8], mode: u32) -> std::io::Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    {
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create(true).truncate(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.mode(mode);
        }
        #[cfg(not(unix))]
        let _ = mode;
        let mut f = o.open(&tmp)?;
        #[cfg(unix)]
        {
            // An old temporary file keeps its mode through `open`.
            use std::os::unix::fs::PermissionsExt;
            f.set_permissions(std::fs::Permissions::from_mode(mode))?;
        }
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadsitl-state-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn params_round_trip_and_defaults_are_not_written() {
        let d = tmpdir("rt");
        let mut s = StateDir::new(&d);
        let mut p = Params::default();
        for (name, v) in [
            ("MIS_TAKEOFF_ALT", 3.3),
            ("MAV_SYS_ID", 7.0),
            (
                "MPC_XY_CRUISE",
                Params::def("MPC_XY_CRUISE").unwrap().default,
            ),
        ] {
            let i = p.set(name, v).unwrap();
            s.keep_param(i, p.get(name));
        }
        s.save_params(1).unwrap();
        let text = std::fs::read_to_string(d.join(PARAMS_FILE)).unwrap();
        assert!(!text.contains("MPC_XY_CRUISE"), "{text}");
        let mut q = Params::default();
        let r = StateDir::new(&d).restore(&mut q);
        assert!(r.notes.is_empty(), "{:?}", r.notes);
        assert_eq!(r.params.len(), 2);
        assert_eq!(q, p, "every changed value comes back bit-identical");
        // The command line wins over the stored value, and says so.
        let mut cli = Params::default();
        cli.set("MIS_TAKEOFF_ALT", 9.0).unwrap();
        let r = StateDir::new(&d).restore(&mut cli);
        assert_eq!(cli.get("MIS_TAKEOFF_ALT"), 9.0);
        assert_eq!(cli.get("MAV_SYS_ID"), 7.0);
        assert_eq!(r.notes.len(), 1, "{:?}", r.notes);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn signing_key_round_trip_mode_and_corruption() {
        let d = tmpdir("sign");
        let s = StateDir::new(&d);
        assert_eq!(s.load_signing(), Ok(None));
        s.save_signing(Some(&[9; 32]), 1234567).unwrap();
        assert_eq!(s.load_signing(), Ok(Some(([9; 32], 1234567))));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let m = std::fs::metadata(d.join(SIGNING_FILE))
                .unwrap()
                .permissions();
            assert_eq!(m.mode() & 0o777, 0o600);
        }
        std::fs::write(d.join(SIGNING_FILE), [1u8; 20]).unwrap();
        let e = s.load_signing().unwrap_err();
        assert!(e.contains("signing.key.bad"), "{e}");
        assert_eq!(s.load_signing(), Ok(None));
        s.save_streams(&[((1, 255, 190), 77), ((0, 2, 1), 5)])
            .unwrap();
        assert_eq!(
            s.load_streams(),
            (vec![((1, 255, 190), 77), ((0, 2, 1), 5)], None)
        );
        s.save_signing(Some(&[9; 32]), 1).unwrap();
        s.save_signing(None, 0).unwrap();
        assert!(!d.join(SIGNING_FILE).exists() && !d.join(STREAMS_FILE).exists());
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn truncated_params_are_set_aside_and_the_mission_survives() {
        let d = tmpdir("trunc");
        let mut s = StateDir::new(&d);
        let mut p = Params::default();
        s.keep_param(p.set("MIS_TAKEOFF_ALT", 4.0).unwrap(), 4.0);
        s.keep_param(p.set("MPC_XY_CRUISE", 3.0).unwrap(), 3.0);
        s.save_params(1).unwrap();
        let home = Geodetic {
            lat_deg: 46.5,
            lon_deg: 6.5,
            alt_m: 400.0,
        };
        let mut it = MissionItem::new(0, 3, 16);
        it.x = 465_001_000;
        it.y = 65_001_000;
        it.z = 10.0;
        // A plan has no `current` column: the reader marks item 0, as QGC.
        it.current = 1;
        s.save_mission(&[it], home).unwrap();
        // Cut at a line boundary: only the end mark tells.
        let pp = d.join(PARAMS_FILE);
        let text = std::fs::read_to_string(&pp).unwrap();
        let cut: Vec<&str> = text.lines().take(4).collect();
        std::fs::write(&pp, cut.join("\n") + "\n").unwrap();
        let mut q = Params::default();
        let r = StateDir::new(&d).restore(&mut q);
        assert_eq!(r.notes.len(), 1, "{:?}", r.notes);
        assert!(r.notes[0].contains("params.params.bad"), "{}", r.notes[0]);
        assert!(d.join("params.params.bad").exists() && !pp.exists());
        assert_eq!(q, Params::default(), "defaults, not half a file");
        assert_eq!(r.mission, Some(vec![it]), "the other file is not lost");
        // A corrupt plan is set aside the same way.
        let mp = d.join(MISSION_FILE);
        let plan = std::fs::read_to_string(&mp).unwrap();
        std::fs::write(&mp, &plan[..plan.len() / 2]).unwrap();
        let r = StateDir::new(&d).restore(&mut Params::default());
        assert!(r.mission.is_none());
        assert!(d.join("mission.plan.bad").exists() && !mp.exists());
        // Clearing the mission removes the file.
        s.save_mission(&[it], home).unwrap();
        s.save_mission(&[], home).unwrap();
        assert!(!mp.exists());
        std::fs::remove_dir_all(&d).ok();
    }
}
