//! Campaigns (`quadsitl campaign`, SPEC §10): a scenario or mission flown
//! for every controller × grid cell × seed of a campaign file, with
//! uniform/normal parameter draws per flight, on every core (rayon), each
//! flight exactly `quadsitl fly --json` for its controller, seed and
//! parameter values (the same [`crate::fly::fly`] / [`crate::fly::fly_mission`]).
//!
//! Output directory:
//! - `campaign.json`: which campaign (fingerprint), how many flights, which
//!   shard this directory holds;
//! - `journal.jsonl`: one line per finished flight (its index and row),
//!   appended and flushed as flights finish, in whatever order they finish.
//!   A restart reads it back (dropping a line cut short by a kill), flies
//!   only what is missing, and so ends with every flight exactly once;
//! - `flights.csv` and `summary.json`, written (atomically) once the shard is
//!   complete, rows in the campaign's fixed order whatever `--jobs` was.
//!
//! `--shard K/N` flies the K-th of N contiguous slices; `campaign merge`
//! joins the journals of complete shards into the directory one full run
//! would have written.

pub mod spec;
pub mod stats;
pub mod table;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::fly::{fly, fly_mission, FlyOptions};
pub use spec::{Campaign, Draw, Flight, Target};
use table::{Cell, Row};

pub const MANIFEST: &str = "campaign.json";
pub const JOURNAL: &str = "journal.jsonl";
pub const FLIGHTS_CSV: &str = "flights.csv";
pub const SUMMARY: &str = "summary.json";

/// Why a campaign could not run (exit 2: the input; exit 1: the machine).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CampaignError {
    #[error("{0}")]
    Input(String),
    #[error("{0}")]
    Io(String),
}

impl CampaignError {
    pub fn exit_code(&self) -> u8 {
        match self {
            CampaignError::Input(_) => 2,
            CampaignError::Io(_) => 1,
        }
    }
}

fn io(path: &Path, e: impl std::fmt::Display) -> CampaignError {
    CampaignError::Io(format!("{}: {e}", path.display()))
}

/// What a directory holds (`campaign.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub fingerprint: String,
    /// Flights of the whole campaign.
    pub flights: usize,
    /// Shard K of N (1-based); 1/1 for a full run or a merge.
    pub shard: [usize; 2],
    /// The flight indices of the shard, `first..end`.
    pub first: usize,
    pub end: usize,
    pub controllers: Vec<String>,
    pub varied: Vec<String>,
    /// Those of `varied` that are grids (`summary.json` has their cells).
    pub grid: Vec<String>,
}

/// `K/N` (1 <= K <= N).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard '{s}': expected K/N with 1 <= K <= N");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// The flight indices of shard `k` of `n` out of `total`.
pub fn shard_range(total: usize, (k, n): (usize, usize)) -> std::ops::Range<usize> {
    total * (k - 1) / n..total * k / n
}

/// Options of [`run`].
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Worker threads (>= 1).
    pub jobs: usize,
    pub shard: (usize, usize),
    pub out: PathBuf,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

/// Flies one flight; a flight that cannot even start (a draw out of a
/// parameter's range) is a failed row with the reason, never dropped.
pub fn fly_one(c: &Campaign, f: &Flight) -> Row {
    let mut overrides = c.params.clone();
    overrides.extend(f.values.iter().cloned());
    let opt = FlyOptions {
        controller: f.controller,
        overrides,
        seed: Some(f.seed),
        ..Default::default()
    };
    let (name, result) = match &c.target {
        Target::Scenario(sc) => (sc.name.clone(), fly(sc, &opt, None)),
        Target::Mission {
            name,
            mission,
            time_limit_s,
        } => (
            name.clone(),
            fly_mission(name, mission, &opt, *time_limit_s, None, None),
        ),
    };
    let controller = f.controller.to_string();
    let report = match result {
        Ok(r) => table::report_fields(&r),
        Err(e) => vec![
            ("scenario".into(), Cell::Text(name)),
            ("ok".into(), Cell::Bool(false)),
            ("failure".into(), Cell::Text(e.to_string())),
        ],
    };
    table::flight_row(&controller, f.seed, &f.values, report)
}

#[derive(Serialize, Deserialize)]
struct JournalLine {
    i: usize,
    row: Row,
}

/// Reads a journal; a last line cut short by a kill is dropped and the file
/// truncated to the last whole line so that appends start clean.
fn read_journal(path: &Path) -> Result<BTreeMap<usize, Row>, CampaignError> {
    let mut done = BTreeMap::new();
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(done),
        Err(e) => return Err(io(path, e)),
    };
    let mut good = 0;
    for line in text.split_inclusive(|b| *b == b'\n') {
        if !line.ends_with(b"\n") {
            break;
        }
        match serde_json::from_slice::<JournalLine>(line) {
            Ok(j) => {
                done.entry(j.i).or_insert(j.row);
                good += line.len();
            }
            Err(e) => {
                return Err(CampaignError::Input(format!(
                    "{}: byte {good}: not a journal line: {e}",
                    path.display()
                )))
            }
        }
    }
    if good < text.len() {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| io(path, e))?;
        f.set_len(good as u64).map_err(|e| io(path, e))?;
    }
    Ok(done)
}

fn write_atomic(path: &Path, text: &str) -> Result<(), CampaignError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

fn read_manifest(dir: &Path) -> Result<Option<Manifest>, CampaignError> {
    let path = dir.join(MANIFEST);
    match std::fs::read_to_string(&path) {
        Ok(t) => serde_json::from_str(&t)
            .map(Some)
            .map_err(|e| CampaignError::Input(format!("{}: {e}", path.display()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io(&path, e)),
    }
}

/// Writes `flights.csv` and `summary.json` of complete `rows`.
fn write_results(dir: &Path, m: &Manifest, rows: &[Row]) -> Result<(), CampaignError> {
    let cols = table::columns(rows);
    write_atomic(&dir.join(FLIGHTS_CSV), &table::to_csv(rows))?;
    let s = stats::summary(rows, &cols, &m.varied, &m.grid, &m.controllers);
    let text = serde_json::to_string_pretty(&s).expect("a summary serialises") + "\n";
    write_atomic(&dir.join(SUMMARY), &text)
}

/// What [`run`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Flights of the shard.
    pub flights: usize,
    /// Already in the journal at the start.
    pub resumed: usize,
    /// Flown by this run.
    pub flown: usize,
    /// Rows with `ok` false (of all the shard's flights).
    pub failed: usize,
}

/// Runs (or resumes) shard `o.shard` of campaign `c` into `o.out`.
pub fn run(c: &Campaign, o: &RunOptions) -> Result<Outcome, CampaignError> {
    let flights = c.flights();
    let range = shard_range(flights.len(), o.shard);
    let manifest = Manifest {
        fingerprint: c.fingerprint.clone(),
        flights: flights.len(),
        shard: [o.shard.0, o.shard.1],
        first: range.start,
        end: range.end,
        controllers: c.controllers.iter().map(|k| k.to_string()).collect(),
        varied: c.vary.iter().map(|(n, _)| n.clone()).collect(),
        grid: c
            .vary
            .iter()
            .filter(|(_, d)| matches!(d, Draw::Grid(_)))
            .map(|(n, _)| n.clone())
            .collect(),
    };
    std::fs::create_dir_all(&o.out).map_err(|e| io(&o.out, e))?;
    match read_manifest(&o.out)? {
        Some(m) if m == manifest => {}
        Some(m) => {
            return Err(CampaignError::Input(format!(
                "{}: holds another campaign or shard (fingerprint {}, shard {}/{}; this is {}, shard {}/{}): remove it or choose another --out",
                o.out.display(), m.fingerprint, m.shard[0], m.shard[1], manifest.fingerprint, o.shard.0, o.shard.1
            )))
        }
        None => {
            let text = serde_json::to_string_pretty(&manifest).expect("serialises") + "\n";
            write_atomic(&o.out.join(MANIFEST), &text)?;
        }
    }
    let jpath = o.out.join(JOURNAL);
    let mut done = read_journal(&jpath)?;
    if let Some(i) = done.keys().find(|i| !range.contains(i)) {
        return Err(CampaignError::Input(format!(
            "{}: flight {i} is not in shard {}/{}",
            jpath.display(),
            o.shard.0,
            o.shard.1
        )));
    }
    let resumed = done.len();
    let pending: Vec<usize> = range.clone().filter(|i| !done.contains_key(i)).collect();

    let journal = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&jpath)
        .map_err(|e| io(&jpath, e))?;
    let journal = Mutex::new(journal);
    let bar = if o.progress {
        let b = indicatif::ProgressBar::new(range.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} flights, {elapsed} elapsed, ETA {eta}",
            )
            .expect("a valid template"),
        );
        b.set_position(resumed as u64);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(o.jobs.max(1))
        .build()
        .map_err(|e| CampaignError::Io(format!("thread pool: {e}")))?;
    let new: Vec<Result<(usize, Row), CampaignError>> = pool.install(|| {
        pending
            .par_iter()
            // One flight per task: flights are long enough that stealing
            // single flights balances the cores best.
            .with_max_len(1)
            .map(|&i| {
                let row = fly_one(c, &flights[i]);
                let mut line = serde_json::to_string(&JournalLine {
                    i,
                    row: row.clone(),
                })
                .expect("serialises");
                line.push('\n');
                {
                    // One write per line, flushed: a kill leaves at most
                    // the last line short, which the restart drops.
                    let mut j = journal.lock().unwrap_or_else(|p| p.into_inner());
                    j.write_all(line.as_bytes())
                        .and_then(|_| j.flush())
                        .map_err(|e| io(&jpath, e))?;
                }
                bar.inc(1);
                Ok((i, row))
            })
            .collect()
    });
    bar.finish_and_clear();
    let flown = new.len();
    for r in new {
        let (i, row) = r?;
        done.insert(i, row);
    }
    let rows: Vec<Row> = done.into_values().collect();
    let failed = rows
        .iter()
        .filter(|r| !r.iter().any(|(k, c)| k == "ok" && *c == Cell::Bool(true)))
        .count();
    write_results(&o.out, &manifest, &rows)?;
    Ok(Outcome {
        flights: range.len(),
        resumed,
        flown,
        failed,
    })
}

/// Joins the journals of shards `dirs` of one campaign into `out`, which
/// then holds what a full run writes. Every flight must be there exactly
/// once.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<usize, CampaignError> {
    let mut first: Option<Manifest> = None;
    let mut rows: BTreeMap<usize, Row> = BTreeMap::new();
    for d in dirs {
        let m = read_manifest(d)?.ok_or_else(|| {
            CampaignError::Input(format!(
                "{}: no {MANIFEST}: not a campaign directory",
                d.display()
            ))
        })?;
        if let Some(f) = &first {
            if (
                &f.fingerprint,
                f.flights,
                &f.controllers,
                &f.varied,
                &f.grid,
            ) != (
                &m.fingerprint,
                m.flights,
                &m.controllers,
                &m.varied,
                &m.grid,
            ) {
                return Err(CampaignError::Input(format!(
                    "{}: another campaign (fingerprint {}, expected {})",
                    d.display(),
                    m.fingerprint,
                    f.fingerprint
                )));
            }
        }
        for (i, row) in read_journal(&d.join(JOURNAL))? {
            if !(m.first..m.end).contains(&i) {
                continue;
            }
            if rows.insert(i, row).is_some() {
                return Err(CampaignError::Input(format!(
                    "{}: flight {i} is also in another directory",
                    d.display()
                )));
            }
        }
        first.get_or_insert(m);
    }
    let mut m = first.ok_or_else(|| CampaignError::Input("merge: no directories".into()))?;
    let missing = (0..m.flights).filter(|i| !rows.contains_key(i)).count();
    if missing > 0 {
        return Err(CampaignError::Input(format!(
            "merge: {missing} of {} flights are in none of the directories (an incomplete or missing shard)",
            m.flights
        )));
    }
    (m.shard, m.first, m.end) = ([1, 1], 0, m.flights);
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    write_atomic(
        &out.join(MANIFEST),
        &(serde_json::to_string_pretty(&m).expect("serialises") + "\n"),
    )?;
    let mut journal = String::new();
    for (i, row) in &rows {
        journal += &serde_json::to_string(&JournalLine {
            i: *i,
            row: row.clone(),
        })
        .expect("serialises");
        journal.push('\n');
    }
    write_atomic(&out.join(JOURNAL), &journal)?;
    let rows: Vec<Row> = rows.into_values().collect();
    write_results(out, &m, &rows)?;
    Ok(rows.len())
}
