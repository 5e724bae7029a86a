//! The `quadsitl` command line (SPEC §3): `run` (the daemon, default),
//! `fly`, `bench`, `params`, and `campaign` (SPEC §10).

use std::io::Write;
use std::process::ExitCode;
use std::str::FromStr;

use clap::{Parser, Subcommand};

use quadsitl::control::ControllerKind;
use quadsitl::daemon::Speed;
use quadsitl::fly::{
    fly, fly_mission_in, fly_recorded, plot_svg, FlyError, FlyOptions, MissionArea,
};
use quadsitl::link::{check_instance, Autopilot, MAX_INSTANCE};
use quadsitl::mission::{FileFormat, MissionFile};
use quadsitl::params::Params;
use quadsitl::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "quadsitl",
    version,
    about = "OS4 quadrotor SITL: SMDO + nonlinear H-infinity control, MAVLink v2 over UDP"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    /// `quadsitl [options]` is `quadsitl run [options]`.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// The MAVLink daemon (default): QGC on UDP 14550, MAVSDK on 14540.
    Run(RunArgs),
    /// Fly a scenario headless (no sockets, as fast as the CPU allows).
    Fly(FlyArgs),
    /// Fly a campaign file (scenario × controllers × seeds × varied
    /// parameters) on every core, or `campaign merge DIR... --out DIR`.
    Campaign(CampaignArgs),
    /// Measure the step cost and real-time factor of the full loop.
    Bench(BenchArgs),
    /// Linearise the paper's cascade about hover: closed-loop poles per axis and margins.
    Analyze(AnalyzeArgs),
    /// Print the parameter table.
    Params {
        /// Print the README's Markdown table instead.
        #[arg(long)]
        markdown: bool,
    },
}

#[derive(clap::Args)]
struct RunArgs {
    /// Sim-time / wall-time ratio in (0, 10000], or 'max' to free-run.
    #[arg(long, default_value = "1", value_name = "X|max", value_parser = Speed::from_str)]
    speed: Speed,
    /// Clock of the telemetry stream rates: 'sim' (simulation time, as PX4
    /// SITL in lockstep: the same samples per simulated second at any
    /// --speed) or 'wall' (the same samples per wall second; always so at
    /// --speed max).
    #[arg(long, value_enum, default_value_t = StreamClockArg::Sim)]
    stream_clock: StreamClockArg,
    /// Instance N: system id 1+N, every local UDP port +N (as PX4 SITL; above 9
    /// the API link sends to 14549).
    #[arg(long, default_value_t = 0, value_name = "N", value_parser = parse_instance)]
    instance: u16,
    /// udpin:HOST:PORT or udpout:HOST:PORT (repeatable; replaces the defaults).
    #[arg(long = "link", value_name = "URL")]
    links: Vec<String>,
    /// Firmware personality.
    #[arg(long, value_enum, default_value_t = Autopilot::Px4)]
    autopilot: Autopilot,
    /// Home (local origin) as LAT,LON,ALT_AMSL.
    #[arg(long, value_name = "LAT,LON,ALT", allow_hyphen_values = true)]
    home: Option<String>,
    /// Mission file to preload (QGC .plan or WPL 110).
    #[arg(long, value_name = "FILE")]
    mission: Option<std::path::PathBuf>,
    /// Parameter override NAME=VALUE (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// QGC .params file applied at start-up.
    #[arg(long = "params", value_name = "FILE")]
    params_file: Option<std::path::PathBuf>,
    /// Directory for flight records.
    #[arg(long, default_value = "logs", value_name = "DIR")]
    log_dir: std::path::PathBuf,
    /// Controller (default: smdo-hinf, the paper's).
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// What the vehicle keeps across restarts: parameters set over MAVLink
    /// and the last accepted mission [default: state/N/ for instance N].
    #[arg(long, value_name = "DIR", conflicts_with = "no_state")]
    state_dir: Option<std::path::PathBuf>,
    /// Keep nothing across restarts (throwaway runs).
    #[arg(long)]
    no_state: bool,
    /// MAVLink 2 signing secret key, 64 hex digits: outgoing messages are
    /// signed and unsigned ones refused per MAV_SIGN_CFG (kept in the state
    /// directory as signing.key).
    #[arg(long, value_name = "HEX")]
    signing_key: Option<String>,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
enum StreamClockArg {
    Sim,
    Wall,
}

/// `--instance`: a number whose ports fit (checked again by the daemon,
/// which refuses before binding anything).
fn parse_instance(s: &str) -> Result<u16, String> {
    let n: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': expected an instance number 0..={MAX_INSTANCE}"))?;
    check_instance(n).map_err(|e| e.to_string())
}

fn parse_home(s: &str) -> Result<quadsitl::link::Geo, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--home '{s}': expected LAT,LON,ALT_AMSL (numbers)"))?;
    match v[..] {
        [lat, lon, alt]
            if (-90.0..=90.0).contains(&lat)
                && (-180.0..=180.0).contains(&lon)
                && alt.is_finite() =>
        {
            Ok(quadsitl::link::Geo {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
            })
        }
        _ => Err(format!(
            "--home '{s}': expected LAT (-90..90),LON (-180..180),ALT_AMSL"
        )),
    }
}

/// `PX4_HOME_LAT`, `PX4_HOME_LON`, `PX4_HOME_ALT` from the environment over
/// `home`, as PX4 SITL reads them; each is optional, a bad one is an error.
fn px4_home_env(mut home: quadsitl::link::Geo) -> Result<quadsitl::link::Geo, String> {
    let read = |name: &str, lo: f64, hi: f64| -> Result<Option<f64>, String> {
        match std::env::var(name) {
            Err(_) => Ok(None),
            Ok(v) => match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() && (lo..=hi).contains(&x) => Ok(Some(x)),
                _ => Err(format!("{name}='{v}': expected a number in {lo}..{hi}")),
            },
        }
    };
    if let Some(x) = read("PX4_HOME_LAT", -90.0, 90.0)? {
        home.lat_deg = x;
    }
    if let Some(x) = read("PX4_HOME_LON", -180.0, 180.0)? {
        home.lon_deg = x;
    }
    if let Some(x) = read("PX4_HOME_ALT", -1000.0, 10_000.0)? {
        home.alt_m = x;
    }
    Ok(home)
}

fn run_config(a: &RunArgs) -> Result<quadsitl::daemon::Config, String> {
    let controller = a.controller.unwrap_or(ControllerKind::DEFAULT);
    let mut params = Params::default();
    if let Some(f) = &a.params_file {
        params.load_qgc_file(f)?;
    }
    for p in &a.params {
        params
            .set_assignment(p)
            .map_err(|e| format!("--param {p}: {e}"))?;
    }
    let mut cfg = quadsitl::daemon::Config::new(params, controller);
    cfg.speed = a.speed;
    cfg.wall_streams = a.stream_clock == StreamClockArg::Wall;
    cfg.instance = a.instance;
    cfg.log_dir = Some(a.log_dir.clone());
    cfg.state_dir = if a.no_state {
        None
    } else {
        Some(
            a.state_dir
                .clone()
                .unwrap_or_else(|| std::path::Path::new("state").join(a.instance.to_string())),
        )
    };
    if let Some(k) = &a.signing_key {
        cfg.signing_key =
            Some(quadsitl::link::signing::parse_key(k).map_err(|e| format!("--signing-key: {e}"))?);
    }
    cfg.autopilot = a.autopilot;
    if let Some(h) = &a.home {
        cfg.home = parse_home(h)?;
    } else {
        cfg.home = px4_home_env(cfg.home)?;
    }
    cfg.links = a
        .links
        .iter()
        .map(|l| {
            l.parse::<quadsitl::link::LinkUrl>()
                .map_err(|e| format!("--link: {e}"))
        })
        .collect::<Result<_, _>>()?;
    if let Some(path) = &a.mission {
        // Loaded and validated here so that a bad file stops the start
        // (exit 2) with the file, item and field named.
        let file = MissionFile::load(path).map_err(|e| format!("--mission: {e}"))?;
        quadsitl::link::mission::validate_for(&file.items, cfg.home)
            .map_err(|e| format!("--mission {}: {e}", path.display()))?;
        quadsitl::mission::fence::parse_fence(&file.fence, cfg.home)
            .map_err(|e| format!("--mission {}: geoFence: {e}", path.display()))?;
        quadsitl::mission::fence::parse_rally(&file.rally, cfg.home)
            .map_err(|e| format!("--mission {}: rallyPoints: {e}", path.display()))?;
        cfg.mission = Some(file.all_items());
    }
    Ok(cfg)
}

fn cmd_run(a: RunArgs) -> ExitCode {
    // Off the loop thread (`daemon::spool::LogSink`): a slow stderr must not
    // stall the control loop. Leaked: the subscriber lives as long as the
    // process, and the sink is flushed before every return below.
    let sink: &'static quadsitl::daemon::spool::LogSink =
        match quadsitl::daemon::spool::LogSink::start(std::io::stderr()) {
            Ok(s) => Box::leak(Box::new(s)),
            Err(e) => {
                eprintln!("quadsitl run: cannot start the log thread: {e}");
                return ExitCode::FAILURE;
            }
        };
    {
        use tracing_subscriber::layer::SubscriberExt;
        use tracing_subscriber::util::SubscriberInitExt;
        tracing_subscriber::fmt()
            .with_max_level(tracing::Level::TRACE)
            .with_writer(move || sink.line())
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .finish()
            .with(log_filter())
            .init();
    }
    let code = run_daemon(a);
    sink.flush(std::time::Duration::from_secs(2));
    code
}

/// The log filter from `RUST_LOG` (`info`, `quadsitl::link=debug,warn`, …:
/// a default level and per-target levels, as `tracing_subscriber::filter::Targets`
/// reads them); `info` when it is unset or does not parse.
fn log_filter() -> tracing_subscriber::filter::Targets {
    std::env::var("RUST_LOG")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            tracing_subscriber::filter::Targets::new().with_default(tracing::Level::INFO)
        })
}

fn run_daemon(a: RunArgs) -> ExitCode {
    let cfg = match run_config(&a) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("quadsitl run: {e}");
            return ExitCode::from(2);
        }
    };
    match quadsitl::daemon::run(cfg) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ quadsitl::daemon::DaemonError::Bind { .. })
        | Err(e @ quadsitl::daemon::DaemonError::Config(_)) => {
            eprintln!("quadsitl run: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("quadsitl run: {e}");
            ExitCode::from(1)
        }
    }
}

#[derive(clap::Args)]
struct FlyArgs {
    /// Scenario name (hover, sinusoid, sinusoid-lscaled, sinusoid-noshock, circle, circle-quiet), a scenario file (.toml), or a mission file (.plan, .waypoints).
    scenario: String,
    /// Controller.
    #[arg(long, value_enum, default_value_t = ControllerKind::DEFAULT)]
    controller: ControllerKind,
    /// Seed of every random stream (overrides SIM_SEED).
    #[arg(long)]
    seed: Option<u64>,
    /// Parameter override NAME=VALUE (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// Print one JSON object instead of the human summary.
    #[arg(long)]
    json: bool,
    /// Write the time series to this CSV file.
    #[arg(long, value_name = "FILE")]
    csv: Option<std::path::PathBuf>,
    /// Write every N-th physics step to the CSV.
    #[arg(long, default_value_t = 10, value_name = "N")]
    csv_every: u64,
    /// Draw the paper's figures (position, attitude, rotors, disturbance) to this SVG file.
    #[arg(long, value_name = "FILE")]
    plot: Option<std::path::PathBuf>,
    /// A flight that ends farther than M metres from the reference is not ok.
    #[arg(long, default_value_t = quadsitl::fly::DEFAULT_MAX_ERROR_M, value_name = "M")]
    max_error: f64,
    /// Missions: sim-time limit, s (not complete by then = failed).
    #[arg(long, default_value_t = quadsitl::fly::MISSION_TIME_LIMIT_S, value_name = "S")]
    time_limit: f64,
}

#[derive(clap::Args)]
struct CampaignArgs {
    /// FILE.toml, or `merge DIR...` to join shard directories.
    #[arg(required = true, value_name = "FILE.toml | merge DIR...")]
    args: Vec<String>,
    /// Worker threads (default: every core).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Fly only slice K of N (1-based).
    #[arg(long, value_name = "K/N", value_parser = quadsitl::campaign::parse_shard)]
    shard: Option<(usize, usize)>,
    /// Output directory (default campaigns/<file stem>/; required for merge).
    #[arg(long, value_name = "DIR")]
    out: Option<std::path::PathBuf>,
}

#[derive(clap::Args)]
struct AnalyzeArgs {
    /// Parameter override NAME=VALUE (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
}

/// `quadsitl analyze`: exit 0 for a design that may fly, 1 for one the
/// start-up check refuses (with the reason on stderr), 2 for bad input.
fn cmd_analyze(a: AnalyzeArgs) -> ExitCode {
    let mut params = Params::default();
    for p in &a.params {
        if let Err(e) = params.set_assignment(p) {
            eprintln!("quadsitl analyze: --param {p}: {e}");
            return ExitCode::from(2);
        }
    }
    match quadsitl::sim::analyze::analyze(&params, true) {
        Ok(r) => {
            println!("{}", r.summary());
            match r.refusal(&params) {
                None => {
                    println!("accepted");
                    ExitCode::SUCCESS
                }
                Some(why) => {
                    println!("refused: {why}");
                    eprintln!("quadsitl analyze: refused: {why}");
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            eprintln!("quadsitl analyze: refused: {e}");
            ExitCode::from(1)
        }
    }
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Controller.
    #[arg(long, value_enum, default_value_t = ControllerKind::DEFAULT)]
    controller: ControllerKind,
    /// Scenario to fly.
    #[arg(long, default_value = "circle")]
    scenario: String,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: u32,
    /// The floor binary (`../shared/perf/floor`, built): run it in turn with
    /// each repetition, for the same flight length, and print the ratio of
    /// the best real-time factors.
    #[arg(long, value_name = "PATH")]
    against: Option<std::path::PathBuf>,
}

fn parse_overrides(list: &[String]) -> Result<Vec<(String, f64)>, String> {
    list.iter()
        .map(|s| {
            let mut probe = Params::default();
            probe
                .set_assignment(s)
                .map_err(|e| format!("--param {s}: {e}"))?;
            let (n, v) = s.split_once('=').expect("checked by set_assignment");
            Ok((
                n.trim().to_string(),
                v.trim().parse::<f64>().expect("checked"),
            ))
        })
        .collect()
}

fn cmd_fly(a: FlyArgs) -> ExitCode {
    let bad = |msg: String| {
        eprintln!("quadsitl fly: {msg}");
        ExitCode::from(2)
    };
    let controller = a.controller;
    let overrides = match parse_overrides(&a.params) {
        Ok(o) => o,
        Err(e) => return bad(e),
    };
    // A mission file by extension (a built-in scenario name never has one).
    let path = std::path::Path::new(&a.scenario);
    let mission = match FileFormat::of(path) {
        Some(_) => match MissionFile::load(path).and_then(|f| Ok((f.validate(&a.scenario)?, f))) {
            Ok(m) => Some(m),
            Err(e) => return bad(e.to_string()),
        },
        None => None,
    };
    let sc = match &mission {
        Some(_) => None,
        None => match Scenario::load(&a.scenario) {
            Ok(s) => Some(s),
            Err(e) => return bad(e),
        },
    };
    let name = path
        .file_name()
        .map_or(a.scenario.clone(), |n| n.to_string_lossy().into_owned());
    if !(a.time_limit.is_finite() && a.time_limit > 0.0) {
        return bad(format!(
            "--time-limit: expected a positive number of seconds, found {}",
            a.time_limit
        ));
    }
    if !(a.max_error.is_finite() && a.max_error > 0.0) {
        return bad(format!(
            "--max-error: expected a positive distance in metres, found {}",
            a.max_error
        ));
    }
    let opt = FlyOptions {
        controller,
        overrides,
        seed: a.seed,
        csv_every: a.csv_every,
        max_error_m: a.max_error,
    };
    // A .plan's geofence and rally points, enforced as the daemon does.
    let area = match &mission {
        Some((m, f)) => match MissionArea::of(f, m, &opt) {
            Ok(area) => area,
            Err(e) => return bad(format!("{}: {e}", a.scenario)),
        },
        None => MissionArea::default(),
    };
    let mut file = match &a.csv {
        Some(path) => match std::fs::File::create(path) {
            Ok(f) => Some(std::io::BufWriter::new(f)),
            Err(e) => return bad(format!("{}: cannot create: {e}", path.display())),
        },
        None => None,
    };
    let csv = file.as_mut().map(|f| f as &mut dyn Write);
    let mut samples = Vec::new();
    let want_plot = a.plot.is_some();
    let result = match (&mission, &sc) {
        (Some((m, _)), _) => {
            // Sample the mission flight at 100 Hz for the plot.
            let mut record = |v: &quadsitl::flight::Vehicle, r: &quadsitl::msg::Reference| {
                if want_plot && v.sim().steps.is_multiple_of(10) {
                    samples.push(v.row_with(r));
                }
            };
            fly_mission_in(&name, m, &area, &opt, a.time_limit, csv, Some(&mut record))
        }
        (None, Some(sc)) => fly_recorded(sc, &opt, csv, want_plot.then_some(&mut samples)),
        (None, None) => return bad(format!("{}: nothing to fly", a.scenario)),
    };
    if let Some(mut f) = file {
        if let Err(e) = f.flush() {
            return bad(format!("--csv: {e}"));
        }
    }
    let report = match result {
        Ok(r) => r,
        Err(FlyError::Io(e)) => return bad(format!("--csv: {e}")),
        Err(e) => return bad(e.to_string()),
    };
    if let Some(path) = &a.plot {
        let title = format!("{} with {}", report.scenario, report.controller);
        if let Err(e) = std::fs::write(path, plot_svg(&title, &samples)) {
            return bad(format!("{}: cannot write: {e}", path.display()));
        }
    }
    let text = if a.json {
        serde_json::to_string(&report).expect("report serialises")
    } else {
        report.summary()
    };
    // A closed pipe (`| head`) is the reader's choice, not an error worth a panic.
    let _ = writeln!(std::io::stdout().lock(), "{text}");
    if report.ok {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "quadsitl fly: flight failed at t = {:.3} s: {}",
            report.failure_t.unwrap_or(0.0),
            report.failure.as_deref().unwrap_or("unknown")
        );
        ExitCode::from(1)
    }
}

fn cmd_campaign(a: CampaignArgs) -> ExitCode {
    use quadsitl::campaign;
    let fail = |e: campaign::CampaignError| {
        eprintln!("quadsitl campaign: {e}");
        ExitCode::from(e.exit_code())
    };
    let bad = |msg: String| fail(campaign::CampaignError::Input(msg));
    if a.args[0] == "merge" {
        if a.jobs.is_some() || a.shard.is_some() {
            return bad("merge takes no --jobs or --shard".into());
        }
        let Some(out) = &a.out else {
            return bad("merge: --out DIR is required".into());
        };
        let dirs: Vec<_> = a.args[1..].iter().map(std::path::PathBuf::from).collect();
        return match campaign::merge(&dirs, out) {
            Ok(n) => {
                eprintln!(
                    "quadsitl campaign: merged {n} flights into {}",
                    out.display()
                );
                ExitCode::SUCCESS
            }
            Err(e) => fail(e),
        };
    }
    if a.args.len() != 1 {
        return bad(format!(
            "expected one campaign file, found {} arguments",
            a.args.len()
        ));
    }
    let path = std::path::Path::new(&a.args[0]);
    let c = match campaign::Campaign::load(path) {
        Ok(c) => c,
        Err(e) => return bad(e),
    };
    if a.jobs == Some(0) {
        return bad("--jobs: expected at least 1".into());
    }
    let jobs = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = path
            .file_stem()
            .map_or("campaign".into(), |s| s.to_string_lossy());
        std::path::Path::new("campaigns").join(stem.as_ref())
    });
    let opt = campaign::RunOptions {
        jobs,
        shard: a.shard.unwrap_or((1, 1)),
        out: out.clone(),
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let wall = std::time::Instant::now();
    match campaign::run(&c, &opt) {
        Ok(o) => {
            eprintln!(
                "quadsitl campaign: {} flights ({} resumed, {} flown, {} failed) in {:.2} s wall with {jobs} jobs: {}",
                o.flights,
                o.resumed,
                o.flown,
                o.failed,
                wall.elapsed().as_secs_f64(),
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}

fn cmd_bench(a: BenchArgs) -> ExitCode {
    let controller = a.controller;
    let sc = match Scenario::load(&a.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("quadsitl bench: {e}");
            return ExitCode::from(2);
        }
    };
    let opt = FlyOptions {
        controller,
        ..Default::default()
    };
    let mut best: Option<quadsitl::fly::FlightReport> = None;
    let mut floor_best: Option<f64> = None;
    for _ in 0..a.repeat.max(1) {
        // Alternating the two keeps a shared machine's load changes from
        // favouring either.
        if let Some(path) = &a.against {
            match run_floor(path, sc.duration_s) {
                Ok(rtf) => floor_best = Some(floor_best.map_or(rtf, |b: f64| b.max(rtf))),
                Err(e) => {
                    eprintln!("quadsitl bench: --against {}: {e}", path.display());
                    return ExitCode::from(2);
                }
            }
        }
        match fly(&sc, &opt, None) {
            Ok(r) => {
                if best.as_ref().is_none_or(|b| r.wall_s < b.wall_s) {
                    best = Some(r);
                }
            }
            Err(e) => {
                eprintln!("quadsitl bench: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let r = best.expect("at least one run");
    let steps = r.sim_s * Params::default().get("SIM_RATE_HZ");
    println!(
        "bench: {} with {} ({}), {:.0} physics steps at {} Hz",
        sc.name,
        r.controller,
        if r.ok { "ok" } else { "FAILED" },
        steps,
        Params::default().get("SIM_RATE_HZ")
    );
    println!(
        "  step cost {:.0} ns per physics step (full loop: plant RK4, sensors, controller, mixer)",
        r.wall_s / steps * 1e9
    );
    println!(
        "  real-time factor {:.0}x (best of {})",
        r.rtf,
        a.repeat.max(1)
    );
    if let Some(f) = floor_best {
        println!(
            "  floor {:.0}x (best of {}, alternated): ratio {:.2}",
            f,
            a.repeat.max(1),
            r.rtf / f
        );
    }
    ExitCode::SUCCESS
}

/// Runs the floor binary for `secs` of simulated flight with noise and
/// returns its real-time factor (its output: `floor_ns_per_step X rtf Y ...`).
fn run_floor(path: &std::path::Path, secs: f64) -> Result<f64, String> {
    let out = std::process::Command::new(path)
        .arg(format!("{secs}"))
        .arg("1")
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!("exited with {}", out.status));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut words = text.split_whitespace();
    words
        .by_ref()
        .find(|w| *w == "rtf")
        .and_then(|_| words.next())
        .and_then(|v| v.parse::<f64>().ok())
        .ok_or_else(|| format!("no 'rtf <x>' in its output: {}", text.trim()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        None => cmd_run(cli.run),
        Some(Cmd::Run(a)) => cmd_run(a),
        Some(Cmd::Fly(a)) => cmd_fly(a),
        Some(Cmd::Bench(a)) => cmd_bench(a),
        Some(Cmd::Campaign(a)) => cmd_campaign(a),
        Some(Cmd::Analyze(a)) => cmd_analyze(a),
        Some(Cmd::Params { markdown }) => {
            if markdown {
                print!("{}", Params::table_markdown());
            } else {
                print!("{}", Params::table_text());
            }
            ExitCode::SUCCESS
        }
    }
}
