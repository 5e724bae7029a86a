//! Flight-record files written on a thread of their own, so that the disk
//! never stalls the control loop.
//!
//! A `write()` to a file on a busy disk can block for hundreds of
//! milliseconds (page-cache dirty throttling, journal commits): measured in
//! the soak (`sitl/soak.py`) as physics steps given up while other
//! processes wrote gigabytes. PX4's logger and ArduPilot's `AP_Logger` keep
//! file I/O off their control threads for the same reason.
//!
//! A [`Spool`] owns one writer thread per flight and the files it writes.
//! The loop side writes through [`SpoolFile`]s (wrap them in a
//! `BufWriter`): each flushed buffer becomes one message on a bounded
//! channel. When the disk falls so far behind that [`MAX_CHUNKS`] buffers
//! are queued, or the thread has failed to create or write a file, the
//! next write returns an error: the caller stops recording with a warning
//! rather than block the loop or grow without bound.

use std::fs::File;
use std::io::{self, Write};
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Buffers that may wait for the disk (with 64 KiB buffers, 16 MiB).
pub const MAX_CHUNKS: usize = 256;

/// How long [`Spool::close`] waits for the disk before leaving the thread
/// to finish on its own: long enough for an idle disk (well under 1 ms),
/// short enough to stay far below the pacer's 100 ms catch-up limit.
const CLOSE_WAIT: Duration = Duration::from_millis(20);

enum Chunk {
    Data(usize, Vec<u8>),
    Flush,
}

/// The first error the writer thread met, shown to the loop side.
type Failure = Arc<Mutex<Option<String>>>;

/// A set of files written by one background thread, in order.
pub struct Spool {
    tx: SyncSender<Chunk>,
    failure: Failure,
    done: Receiver<()>,
    thread: Option<JoinHandle<()>>,
}

/// One of a [`Spool`]'s files, as the loop side writes it.
pub struct SpoolFile {
    tx: SyncSender<Chunk>,
    failure: Failure,
    index: usize,
}

impl Spool {
    /// Starts the writer thread, which creates `paths` (in this order;
    /// [`Spool::file`]'s index is the position here).
    pub fn create(paths: Vec<PathBuf>) -> io::Result<Self> {
        let (tx, rx) = mpsc::sync_channel(MAX_CHUNKS);
        let (done_tx, done) = mpsc::sync_channel(1);
        let failure: Failure = Arc::default();
        let fail = failure.clone();
        let thread = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                if let Err(e) = write_all(&paths, rx) {
                    if let Ok(mut f) = fail.lock() {
                        f.get_or_insert(e);
                    }
                }
                let _ = done_tx.send(());
            })?;
        Ok(Self {
            tx,
            failure,
            done,
            thread: Some(thread),
        })
    }

    /// A writer for the file at `index` of the paths given to
    /// [`Spool::create`].
    pub fn file(&self, index: usize) -> SpoolFile {
        SpoolFile {
            tx: self.tx.clone(),
            failure: self.failure.clone(),
            index,
        }
    }

    /// Ends the spool after what was queued: waits a short while for the
    /// thread, which otherwise finishes on its own. Returns the thread's
    /// error, if any, and whether it had finished.
    ///
    /// The [`SpoolFile`]s must be dropped (or flushed and dropped) first:
    /// the thread ends when the last sender is gone.
    pub fn close(self) -> (Option<String>, Option<JoinHandle<()>>) {
        let Self {
            tx,
            failure,
            done,
            thread,
        } = self;
        drop(tx);
        let finished = match done.recv_timeout(CLOSE_WAIT) {
            Ok(()) | Err(RecvTimeoutError::Disconnected) => true,
            Err(RecvTimeoutError::Timeout) => false,
        };
        let error = failure.lock().ok().and_then(|f| f.clone());
        if finished {
            if let Some(t) = thread {
                let _ = t.join();
            }
            (error, None)
        } else {
            (error, thread)
        }
    }
}

fn write_all(paths: &[PathBuf], rx: Receiver<Chunk>) -> Result<(), String> {
    let mut files = Vec::with_capacity(paths.len());
    for p in paths {
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
        }
        files.push(File::create(p).map_err(|e| format!("{}: {e}", p.display()))?);
    }
    for chunk in rx {
        match chunk {
            Chunk::Data(i, bytes) => files[i]
                .write_all(&bytes)
                .map_err(|e| format!("{}: {e}", paths[i].display()))?,
            Chunk::Flush => {}
        }
    }
    Ok(())
}

impl SpoolFile {
    fn send(&self, chunk: Chunk) -> io::Result<()> {
        if let Some(e) = self.failure.lock().ok().and_then(|f| f.clone()) {
            return Err(io::Error::other(e));
        }
        match self.tx.try_send(chunk) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => Err(io::Error::other(format!(
                "the disk is too slow: {MAX_CHUNKS} buffers wait to be written"
            ))),
            Err(TrySendError::Disconnected(_)) => Err(io::Error::other("record writer stopped")),
        }
    }
}

impl Write for SpoolFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        self.send(Chunk::Data(self.index, buf.to_vec()))?;
        Ok(buf.len())
    }

    /// Surfaces a failure of the thread; the bytes themselves are written
    /// in order whenever the disk takes them.
    fn flush(&mut self) -> io::Result<()> {
        self.send(Chunk::Flush)
    }
}

/// The daemon's log on stderr, written by a thread of its own for the same
/// reason as the records: stderr is often a file (the Python launcher's) or
/// a pipe to a slow reader. Lines are handed over whole (the `tracing`
/// formatter writes each event with one `write_all`); when
/// [`MAX_LOG_LINES`] wait, further lines are dropped and counted, and the
/// count is written before the next line that gets through.
pub struct LogSink {
    tx: SyncSender<LogMsg>,
    dropped: Arc<std::sync::atomic::AtomicU64>,
}

/// Log lines that may wait for stderr.
pub const MAX_LOG_LINES: usize = 4096;

enum LogMsg {
    Line(Vec<u8>),
    Flush(SyncSender<()>),
}

/// One event's writer, made per event by the `tracing` formatter.
pub struct LogLine<'a>(&'a LogSink);

impl LogSink {
    /// Starts the thread that writes to `out` (stderr in the daemon).
    pub fn start(mut out: impl Write + Send + 'static) -> io::Result<Self> {
        let (tx, rx) = mpsc::sync_channel::<LogMsg>(MAX_LOG_LINES);
        let dropped = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let lost = dropped.clone();
        std::thread::Builder::new()
            .name("log".into())
            .spawn(move || {
                for m in rx {
                    match m {
                        LogMsg::Line(bytes) => {
                            let n = lost.swap(0, std::sync::atomic::Ordering::Relaxed);
                            if n > 0 {
                                let _ = writeln!(out, "({n} log lines dropped: stderr too slow)");
                            }
                            let _ = out.write_all(&bytes);
                        }
                        LogMsg::Flush(ack) => {
                            let _ = out.flush();
                            let _ = ack.send(());
                        }
                    }
                }
            })?;
        Ok(Self { tx, dropped })
    }

    /// A writer for one event.
    pub fn line(&self) -> LogLine<'_> {
        LogLine(self)
    }

    /// Waits (at most `wait`) until every line handed over so far is out:
    /// at exit, so that the last lines are not lost.
    pub fn flush(&self, wait: Duration) {
        // Not a blocking send: with stderr stalled the queue stays full, and
        // the daemon must still exit.
        let end = std::time::Instant::now() + wait;
        let (ack_tx, ack) = mpsc::sync_channel(1);
        let mut msg = LogMsg::Flush(ack_tx);
        loop {
            match self.tx.try_send(msg) {
                Ok(()) => break,
                Err(TrySendError::Full(m)) if std::time::Instant::now() < end => {
                    msg = m;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(_) => return,
            }
        }
        let _ = ack.recv_timeout(end.saturating_duration_since(std::time::Instant::now()));
    }
}

impl Write for LogLine<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.0.tx.try_send(LogMsg::Line(buf.to_vec())).is_err() {
            self.0
                .dropped
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::BufWriter;

    #[test]
    fn files_get_what_was_written_in_order() {
        let dir = std::env::temp_dir().join(format!("quadsitl-spool-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a"), dir.join("b"));
        let spool = Spool::create(vec![a.clone(), b.clone()]).unwrap();
        {
            let mut fa = BufWriter::with_capacity(16, spool.file(0));
            let mut fb = spool.file(1);
            for k in 0..1000u32 {
                write!(fa, "{k},").unwrap();
            }
            fb.write_all(b"bee").unwrap();
            fa.flush().unwrap();
        }
        let (err, pending) = spool.close();
        assert!(err.is_none());
        if let Some(t) = pending {
            t.join().unwrap();
        }
        let want: String = (0..1000u32).map(|k| format!("{k},")).collect();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), want);
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "bee");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A `Write` into shared memory, to read what the log thread wrote.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn log_lines_come_out_whole_and_in_order() {
        let out = Shared::default();
        let sink = LogSink::start(out.clone()).unwrap();
        for k in 0..100 {
            sink.line()
                .write_all(format!("line {k}\n").as_bytes())
                .unwrap();
        }
        sink.flush(Duration::from_secs(5));
        let want: String = (0..100).map(|k| format!("line {k}\n")).collect();
        assert_eq!(
            String::from_utf8(out.0.lock().unwrap().clone()).unwrap(),
            want
        );
    }

    #[test]
    fn a_stalled_stderr_drops_and_counts_instead_of_blocking() {
        // A writer that blocks until released, as a full pipe would.
        struct Stalled(Receiver<()>, Shared);
        impl Write for Stalled {
            fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
                let _ = self.0.recv();
                self.1.write(buf)
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let (release, gate) = mpsc::channel();
        let out = Shared::default();
        let sink = LogSink::start(Stalled(gate, out.clone())).unwrap();
        let t0 = std::time::Instant::now();
        for _ in 0..(MAX_LOG_LINES + 500) {
            sink.line().write_all(b"x\n").unwrap();
        }
        // Handing over never waited for the stalled writer.
        assert!(t0.elapsed() < Duration::from_secs(2));
        assert!(sink.dropped.load(std::sync::atomic::Ordering::Relaxed) >= 499);
        // Nor does the flush at exit, with the queue full: it gives up.
        let t1 = std::time::Instant::now();
        sink.flush(Duration::from_millis(200));
        assert!(t1.elapsed() < Duration::from_secs(1), "{:?}", t1.elapsed());
        for _ in 0..(2 * MAX_LOG_LINES + 1000) {
            let _ = release.send(());
        }
        // Once the backlog is out, a line gets through again.
        sink.flush(Duration::from_secs(5));
        sink.line().write_all(b"after\n").unwrap();
        sink.flush(Duration::from_secs(5));
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        assert!(
            text.contains("log lines dropped"),
            "{}",
            &text[text.len() - 60..]
        );
        assert!(text.ends_with("after\n"));
    }

    #[test]
    fn an_unwritable_file_is_reported_to_the_writer() {
        // A directory below a plain file cannot be created, even by root.
        let blocker =
            std::env::temp_dir().join(format!("quadsitl-spool-file-{}", std::process::id()));
        std::fs::write(&blocker, b"").unwrap();
        let spool = Spool::create(vec![blocker.join("x")]).unwrap();
        let mut f = spool.file(0);
        // The thread's failure reaches a later write or flush.
        let mut failed = false;
        for _ in 0..1000 {
            if f.write_all(b"x").and_then(|_| f.flush()).is_err() {
                failed = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(failed);
        drop(f);
        let (err, _) = spool.close();
        assert!(err.unwrap().contains("quadsitl-spool-file-"));
        std::fs::remove_file(&blocker).unwrap();
    }
}
