//! The MAVLink log protocol (mavlink.io "Log download", served as PX4's
//! `mavlink_log_handler` serves it): LOG_REQUEST_LIST → one LOG_ENTRY per
//! log, LOG_REQUEST_DATA → LOG_DATA (90 bytes each) for the range asked,
//! LOG_REQUEST_END stops a transfer, LOG_ERASE deletes every log. QGC's Log
//! Download page and MAVSDK's `log_files` plugin use it.
//!
//! The logs are the flight records' PX4 ULogs (`*.ulg` under `--log-dir`,
//! oldest first; ids 0.. in that order, as PX4 numbers them, fixed by the
//! last LOG_REQUEST_LIST). A transfer goes out in bursts of [`BURST`]
//! messages every [`BURST_PERIOD`] of wall time (at most 1.4 MB/s), so
//! telemetry and commands keep flowing during a download; clients re-request
//! what they missed, as over any lossy link. One transfer at a time, as PX4:
//! a new request replaces the current one.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, UNIX_EPOCH};

use mavlink::dialects::common::{
    MavMessage, LOG_DATA_DATA, LOG_ENTRY_DATA, LOG_ERASE_DATA, LOG_REQUEST_DATA_DATA,
    LOG_REQUEST_END_DATA, LOG_REQUEST_LIST_DATA,
};

use super::{Ctx, Dest, Link, PeerId, Sender};

/// LOG_DATA payload, bytes.
const CHUNK: usize = 90;
/// LOG_DATA messages per burst.
pub const BURST: usize = 16;
/// Wall time between bursts.
pub const BURST_PERIOD: Duration = Duration::from_millis(1);
/// The extension of the logs served.
pub const EXT: &str = "ulg";

/// One log as listed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub path: PathBuf,
    pub size: u32,
    /// Last modification, s since the Unix epoch (LOG_ENTRY.time_utc).
    pub time_utc: u32,
}

/// Every `*.ulg` in `dir`, oldest name first (names start with the UTC time).
pub fn list(dir: &Path) -> Vec<Entry> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<Entry> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == EXT))
        .filter_map(|e| {
            let md = e.metadata().ok()?;
            md.is_file().then(|| Entry {
                path: e.path(),
                size: u32::try_from(md.len()).unwrap_or(u32::MAX),
                time_utc: md
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_secs() as u32),
            })
        })
        .collect();
    v.sort_by(|a, b| a.path.cmp(&b.path));
    v
}

struct Transfer {
    to: PeerId,
    id: u16,
    file: File,
    /// Next offset to send and the end of the range (exclusive).
    ofs: u32,
    end: u32,
}

/// State of the log protocol.
#[derive(Default)]
pub struct LogServer {
    dir: Option<PathBuf>,
    /// The log being written (set by the daemon): LOG_ERASE leaves it.
    pub recording: Option<PathBuf>,
    /// Logs of finished flights whose last buffers are still on their way
    /// to the disk (set by the daemon): neither listed, so that no client
    /// downloads them short, nor erased.
    pub finishing: Vec<PathBuf>,
    entries: Option<Vec<Entry>>,
    transfer: Option<Transfer>,
    next: Option<Instant>,
}

impl LogServer {
    /// Serves the logs in `dir` (`None`: no records, no logs).
    pub fn new(dir: Option<PathBuf>) -> Self {
        Self {
            dir,
            ..Self::default()
        }
    }

    fn entries(&mut self) -> &[Entry] {
        if self.entries.is_none() {
            let mut all = self.dir.as_deref().map(list).unwrap_or_default();
            all.retain(|e| !self.finishing.contains(&e.path));
            self.entries = Some(all);
        }
        self.entries.as_deref().unwrap_or_default()
    }

    /// When the next burst is due, while a transfer runs.
    pub fn next_due(&self) -> Option<Instant> {
        self.transfer.as_ref().and(self.next)
    }

    /// True while a transfer is under way.
    pub fn busy(&self) -> bool {
        self.transfer.is_some()
    }
}

fn entry_msg(id: u16, n: u16, e: Option<&Entry>) -> MavMessage {
    MavMessage::LOG_ENTRY(LOG_ENTRY_DATA {
        id,
        num_logs: n,
        last_log_num: n.saturating_sub(1),
        time_utc: e.map_or(0, |e| e.time_utc),
        size: e.map_or(0, |e| e.size),
    })
}

pub fn handle_log_request_list(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &LOG_REQUEST_LIST_DATA,
) {
    link.logs.entries = None;
    let entries = link.logs.entries().to_vec();
    let n = u16::try_from(entries.len()).unwrap_or(u16::MAX);
    if n == 0 {
        // PX4 answers an empty list with one entry saying there are none.
        ctx.reply(s, entry_msg(0, 0, None));
        return;
    }
    let last = m.end.min(n - 1);
    for id in m.start..=last {
        ctx.reply(s, entry_msg(id, n, entries.get(id as usize)));
    }
}

pub fn handle_log_request_data(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &LOG_REQUEST_DATA_DATA,
) {
    let entry = link.logs.entries().get(m.id as usize).cloned();
    let opened = entry.and_then(|e| File::open(&e.path).ok().map(|f| (e, f)));
    let Some((e, file)) = opened else {
        // No such log (or it was erased): an empty LOG_DATA ends the
        // client's wait, as PX4 does.
        link.logs.transfer = None;
        ctx.reply(s, data_msg(m.id, m.ofs, &[]));
        return;
    };
    if m.ofs >= e.size {
        link.logs.transfer = None;
        ctx.reply(s, data_msg(m.id, m.ofs, &[]));
        return;
    }
    link.logs.transfer = Some(Transfer {
        to: s.peer,
        id: m.id,
        file,
        ofs: m.ofs,
        end: m.ofs.saturating_add(m.count).min(e.size),
    });
    link.logs.next = Some(ctx.now);
    tick(link, ctx);
}

pub fn handle_log_request_end(
    link: &mut Link,
    _ctx: &mut Ctx,
    _s: &Sender,
    _m: &LOG_REQUEST_END_DATA,
) {
    link.logs.transfer = None;
}

/// Deletes every log and the records of the same flight (`.tlog`, `.csv`),
/// as PX4 erases its log directory, except the flight being recorded.
pub fn handle_log_erase(link: &mut Link, _ctx: &mut Ctx, _s: &Sender, _m: &LOG_ERASE_DATA) {
    link.logs.transfer = None;
    let Some(dir) = link.logs.dir.clone() else {
        return;
    };
    for e in list(&dir) {
        if link.logs.recording.as_ref() == Some(&e.path) || link.logs.finishing.contains(&e.path) {
            continue;
        }
        for ext in [EXT, "tlog", "csv"] {
            let p = e.path.with_extension(ext);
            if let Err(err) = std::fs::remove_file(&p) {
                if err.kind() != std::io::ErrorKind::NotFound {
                    tracing::warn!("LOG_ERASE: {}: {err}", p.display());
                }
            }
        }
    }
    tracing::info!("logs erased in {}", dir.display());
    link.logs.entries = None;
}

fn data_msg(id: u16, ofs: u32, bytes: &[u8]) -> MavMessage {
    let mut data = [0u8; CHUNK];
    data[..bytes.len()].copy_from_slice(bytes);
    MavMessage::LOG_DATA(LOG_DATA_DATA {
        id,
        ofs,
        count: bytes.len() as u8,
        data,
    })
}

/// Sends the next burst of the current transfer, if one is due.
pub fn tick(link: &mut Link, ctx: &mut Ctx) {
    let srv = &mut link.logs;
    if srv.next.is_none_or(|t| ctx.now < t) {
        return;
    }
    let Some(t) = &mut srv.transfer else {
        return;
    };
    let mut done = false;
    if t.file.seek(SeekFrom::Start(t.ofs.into())).is_err() {
        done = true;
    }
    let mut buf = [0u8; CHUNK];
    for _ in 0..BURST {
        if done || t.ofs >= t.end {
            done = true;
            break;
        }
        let want = ((t.end - t.ofs) as usize).min(CHUNK);
        match t.file.read(&mut buf[..want]) {
            Ok(n) if n > 0 => {
                ctx.send(Dest::Peer(t.to), data_msg(t.id, t.ofs, &buf[..n]));
                t.ofs += n as u32;
            }
            // The file shrank or went away under us: stop; the client asks again.
            _ => done = true,
        }
    }
    if done || t.ofs >= t.end {
        srv.transfer = None;
        srv.next = None;
    } else {
        srv.next = Some(ctx.now + BURST_PERIOD);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_ulogs_oldest_first() {
        let dir = std::env::temp_dir().join(format!("quadsitl-logs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("20260102-000000-1.ulg"), [1u8; 10]).unwrap();
        std::fs::write(dir.join("20260101-000000-1.ulg"), [1u8; 5]).unwrap();
        std::fs::write(dir.join("20260101-000000-1.tlog"), [1u8; 5]).unwrap();
        let l = list(&dir);
        assert_eq!(l.len(), 2);
        assert!(l[0].path.ends_with("20260101-000000-1.ulg"));
        assert_eq!((l[0].size, l[1].size), (5, 10));
        assert!(l[0].time_utc > 1_700_000_000);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(list(&dir).is_empty());
    }

    #[test]
    fn a_log_still_being_written_out_is_not_listed() {
        let dir = std::env::temp_dir().join(format!("quadsitl-logs-fin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (done, late) = (
            dir.join("20260101-000000-1.ulg"),
            dir.join("20260102-000000-1.ulg"),
        );
        std::fs::write(&done, [1u8; 5]).unwrap();
        std::fs::write(&late, [1u8; 3]).unwrap();
        let mut srv = LogServer::new(Some(dir.clone()));
        srv.finishing = vec![late.clone()];
        assert_eq!(
            srv.entries().iter().map(|e| &e.path).collect::<Vec<_>>(),
            [&done]
        );
        // Listed at the next LOG_REQUEST_LIST after its writer is done.
        srv.finishing.clear();
        srv.entries = None;
        assert_eq!(srv.entries().len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
