//! Flight records (SPEC §8): from arming to disarming, the daemon writes
//! under `--log-dir`
//!
//! - `<UTC time>-<sysid>.tlog`: every MAVLink frame sent (once, not per
//!   peer) and received, each preceded by a big-endian u64 wall-clock time
//!   in µs since the Unix epoch (the format of QGC, MAVProxy and pymavlink's
//!   `mavlogdump.py`);
//! - `<UTC time>-<sysid>.csv`: true state, measured state, reference,
//!   controller output, disturbance estimate and rotor speeds at 50 Hz of sim
//!   time, with the columns of `quadsitl fly --csv`;
//! - `<UTC time>-<sysid>.ulg`: a PX4 ULog ([`super::ulog`]) of the estimate,
//!   the reference, the rotor speeds and the mode at 50 Hz of sim time, with
//!   the parameters as they were at arming; the MAVLink log protocol
//!   (`crate::link::logs`) lists and serves these files, as PX4 does.
//!
//! A records directory that cannot be written is reported once and the
//! daemon flies on without records.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use super::spool::{Spool, SpoolFile};
use super::ulog::FlightLog;
use crate::flight::Vehicle;
use crate::frames::{Geo, Ltp};
use crate::sim::record::{write_row, CSV_HEADER};

/// CSV rows every this many physics steps (50 Hz at 1 kHz).
const CSV_EVERY: u64 = 20;

/// Bytes gathered before one message to the writer thread.
const BUFFER: usize = 64 * 1024;

struct Open {
    tlog: BufWriter<SpoolFile>,
    csv: BufWriter<SpoolFile>,
    ulog: FlightLog<BufWriter<SpoolFile>>,
    stem: PathBuf,
    spool: Spool,
}

/// Records of the current flight, if one is being recorded.
pub struct Records {
    dir: PathBuf,
    sysid: u8,
    home: Geo,
    open: Option<Open>,
    broken: bool,
    /// Writer threads of closed flights still finishing on a slow disk,
    /// with their ULog (not listed for download until complete); joined at
    /// shutdown so that every record is complete on exit.
    closing: Vec<(PathBuf, JoinHandle<()>)>,
}

/// `YYYYmmdd-HHMMSS` in UTC for a Unix time in seconds.
pub fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (proleptic Gregorian).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

impl Records {
    pub fn new(dir: &Path, sysid: u8, home: Geo) -> Self {
        Self {
            dir: dir.to_path_buf(),
            sysid,
            home,
            open: None,
            broken: false,
            closing: Vec::new(),
        }
    }

    pub fn recording(&self) -> bool {
        self.open.is_some()
    }

    /// The ULog being written, if a flight is being recorded.
    pub fn current_ulog(&self) -> Option<PathBuf> {
        self.open.as_ref().map(|o| o.stem.with_extension("ulg"))
    }

    /// Forgets the writers that have finished; true if one had (the set of
    /// [`Records::finishing_ulogs`] changed).
    pub fn reap(&mut self) -> bool {
        let n = self.closing.len();
        self.closing.retain(|(_, t)| !t.is_finished());
        self.closing.len() != n
    }

    /// ULogs of closed flights whose writer is still at work.
    pub fn finishing_ulogs(&self) -> impl Iterator<Item = &PathBuf> {
        self.closing.iter().map(|(p, _)| p)
    }

    fn start(&mut self, v: &Vehicle) {
        if self.broken {
            return;
        }
        let stem = self.dir.join(format!(
            "{}-{}",
            utc_stamp(now_us() / 1_000_000),
            self.sysid
        ));
        // The files are created and written by the spool's thread
        // (`super::spool`): the loop only hands it buffers.
        let res = Spool::create(
            ["tlog", "csv", "ulg"]
                .map(|e| stem.with_extension(e))
                .to_vec(),
        )
        .and_then(|spool| {
            let tlog = BufWriter::with_capacity(BUFFER, spool.file(0));
            let mut csv = BufWriter::with_capacity(BUFFER, spool.file(1));
            writeln!(csv, "{CSV_HEADER}")?;
            let ulog = FlightLog::new(
                BufWriter::with_capacity(BUFFER, spool.file(2)),
                v.status().time_us,
                v.params(),
                Ltp::new(self.home),
                self.sysid,
            )?;
            Ok((tlog, csv, ulog, spool))
        });
        match res {
            Ok((tlog, csv, ulog, spool)) => {
                tracing::info!("recording to {}.{{tlog,csv,ulg}}", stem.display());
                self.open = Some(Open {
                    tlog,
                    csv,
                    ulog,
                    stem,
                    spool,
                });
            }
            Err(e) => {
                tracing::warn!(
                    "--log-dir {}: cannot write flight records: {e}",
                    self.dir.display()
                );
                self.broken = true;
            }
        }
    }

    /// Closes the current records (disarm, shutdown). On an idle disk the
    /// files are complete when this returns; on a busy one their writer
    /// finishes on its own ([`super::spool::Spool::close`]).
    pub fn stop(&mut self) {
        if let Some(o) = self.open.take() {
            let Open {
                mut tlog,
                mut csv,
                mut ulog,
                stem,
                spool,
            } = o;
            let queued = tlog
                .flush()
                .and_then(|_| csv.flush())
                .and_then(|_| ulog.flush());
            drop((tlog, csv, ulog));
            let (failed, pending) = spool.close();
            self.closing
                .extend(pending.map(|t| (stem.with_extension("ulg"), t)));
            // The writer itself failed (an unwritable --log-dir shows here
            // first): said once, not again at every arming.
            self.broken |= failed.is_some();
            match (queued, failed) {
                (Ok(()), None) => tracing::info!("records closed: {}", stem.display()),
                (Err(e), _) => tracing::warn!("closing {}: {e}", stem.display()),
                (_, Some(e)) => tracing::warn!("closing {}: {e}", stem.display()),
            }
        }
    }

    /// Stops recording this flight after a failed write. Its writer is
    /// closed like a disarm's (joined at shutdown if the disk is slow); only
    /// a failure of the writer itself, not a disk that fell behind for a
    /// while, keeps the next flights from being recorded.
    fn abandon(&mut self, what: &str, e: &std::io::Error) {
        tracing::warn!("{what}: {e}; recording stopped");
        if let Some(Open {
            tlog,
            csv,
            ulog,
            spool,
            stem,
        }) = self.open.take()
        {
            drop((tlog, csv, ulog));
            let (failed, pending) = spool.close();
            self.closing
                .extend(pending.map(|t| (stem.with_extension("ulg"), t)));
            self.broken |= failed.is_some();
        }
    }

    /// Opens or closes records as the vehicle arms and disarms.
    pub fn follow(&mut self, v: &Vehicle) {
        match (v.status().armed, self.open.is_some()) {
            (true, false) => self.start(v),
            (false, true) => self.stop(),
            _ => {}
        }
    }

    /// Appends one frame to the tlog.
    pub fn frame(&mut self, bytes: &[u8]) {
        if let Some(o) = &mut self.open {
            let r = o
                .tlog
                .write_all(&now_us().to_be_bytes())
                .and_then(|_| o.tlog.write_all(bytes));
            if let Err(e) = r {
                self.abandon("tlog", &e);
            }
        }
    }

    /// A commander event (STATUSTEXT) as a ULog text line.
    pub fn event(&mut self, level: u8, t_us: u64, text: &str) {
        if let Some(o) = &mut self.open {
            if let Err(e) = o.ulog.text(level, t_us, text) {
                self.abandon("ulg", &e);
            }
        }
    }

    /// Appends a CSV row and a ULog sample after a physics step, every
    /// `CSV_EVERY` steps (50 Hz).
    pub fn step(&mut self, v: &Vehicle) {
        // The loop's own counter: the status snapshot is built on read.
        if !v.sim().steps.is_multiple_of(CSV_EVERY) {
            return;
        }
        if let Some(o) = &mut self.open {
            let r = write_row(&mut o.csv, &v.record_row()).and_then(|_| o.ulog.sample(v.status()));
            if let Err(e) = r {
                self.abandon("records", &e);
            }
        }
    }
}

impl Drop for Records {
    fn drop(&mut self) {
        self.stop();
        for (_, t) in self.closing.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000");
        assert_eq!(utc_stamp(1_797_157_445), "20261213-102405");
    }
}
