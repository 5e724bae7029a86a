//! The `quadsitl` binary as other people's tests call it (SPEC §3): exit
//! codes, JSON fields, bad-input messages, determinism, README freshness.

use std::process::Command;

fn quadsitl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadsitl"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("quadsitl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn fly_json_has_the_spec_fields() {
    let out = quadsitl()
        .args(["fly", "hover", "--controller", "pid", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for f in [
        "scenario",
        "controller",
        "sim_s",
        "wall_s",
        "rtf",
        "pos_rms_m",
        "pos_max_m",
        "yaw_rms_rad",
        "settle_s",
        "shock_peak_m",
        "recovery_s",
        "rotor_max_rad_s",
        "saturated_frac",
        "rotor_hf_rms_rad_s",
        "rotor_tv_rad_s2",
        "airborne",
        "ok",
    ] {
        assert!(v.get(f).is_some(), "missing field {f} in {v}");
    }
    assert_eq!(v["ok"], true);
    assert_eq!(v["airborne"], true);
    assert!(v["rotor_hf_rms_rad_s"].as_f64().unwrap() >= 0.0, "{v}");
    assert_eq!(v["scenario"], "hover");
    assert!(v["shock_peak_m"].is_null(), "no shock in hover");
}

#[test]
fn max_error_fails_a_flight_that_ends_too_far_from_the_reference() {
    // PID's hover ends within micrometres of the set point, not within a
    // nanometre: with that bound the same flight is not ok, with 2 m it is.
    let fly = |max: &str| {
        quadsitl()
            .args([
                "fly",
                "hover",
                "--controller",
                "pid",
                "--json",
                "--max-error",
                max,
            ])
            .output()
            .unwrap()
    };
    let out = fly("0.000000001");
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], false);
    assert!(
        v["failure"].as_str().unwrap().contains("--max-error"),
        "{v}"
    );
    assert!(fly("2").status.success());
    let bad = fly("0");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--max-error"));
}

#[test]
fn same_seed_gives_bit_identical_csv() {
    let run = |seed: &str, file: &str| {
        let path = tmp(file);
        let st = quadsitl()
            .args([
                "fly",
                "circle",
                "--controller",
                "pid",
                "--seed",
                seed,
                "--csv",
            ])
            .arg(&path)
            .output()
            .unwrap();
        assert!(st.status.success());
        std::fs::read(path).unwrap()
    };
    let a = run("7", "a.csv");
    let b = run("7", "b.csv");
    let c = run("8", "c.csv");
    assert!(a.len() > 100_000, "CSV too short: {}", a.len());
    assert!(a == b, "same seed, different CSV");
    assert!(a != c, "different seeds, same CSV: noise is not seeded");
}

fn expect_bad_input(args: &[&str], needles: &[&str]) {
    let out = quadsitl().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: '{n}' not in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_scenario_files_exit_2_naming_file_and_field() {
    let missing = tmp("missing.toml");
    std::fs::write(
        &missing,
        "name = \"m\"\nduration_s = 5.0\n[initial]\npos = [0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let m = missing.to_str().unwrap();
    expect_bad_input(&["fly", m], &["missing.toml", "reference"]);

    let wrong = tmp("wrong.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/missions/hover.toml"))
        .unwrap()
        .replace("duration_s = 20.0", "duration_s = \"long\"");
    std::fs::write(&wrong, text).unwrap();
    expect_bad_input(
        &["fly", wrong.to_str().unwrap()],
        &["wrong.toml", "duration_s"],
    );

    let badparam = tmp("badparam.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/missions/hover.toml"))
        .unwrap()
        + "SIM_UNC_PCT = 500.0\n";
    std::fs::write(&badparam, text).unwrap();
    expect_bad_input(
        &["fly", badparam.to_str().unwrap()],
        &["badparam.toml", "SIM_UNC_PCT", "range"],
    );
}

#[test]
fn bad_usage_exits_2() {
    expect_bad_input(&["fly", "no-such-scenario"], &["no-such-scenario"]);
    expect_bad_input(&["fly", "hover", "--param", "SIM_NOPE=1"], &["SIM_NOPE"]);
    expect_bad_input(
        &["fly", "hover", "--param", "SIM_UNC_PCT=abc"],
        &["SIM_UNC_PCT"],
    );
    expect_bad_input(&["fly", "hover", "--controller", "lqr"], &["lqr"]);
}

#[test]
fn bad_run_options_exit_2_before_anything_binds() {
    // PX4 SITL's home variables are checked like --home.
    let out = quadsitl()
        .args(["run", "--speed", "max"])
        .env("PX4_HOME_LAT", "north")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("PX4_HOME_LAT") && err.contains("north"),
        "{err}"
    );
    expect_bad_input(&["run", "--speed", "fast"], &["--speed", "fast", "max"]);
    expect_bad_input(&["run", "--speed", "0"], &["--speed", "(0, 10000]"]);
    expect_bad_input(
        &["run", "--autopilot", "ardupilot"],
        &["--autopilot", "ardupilot", "px4, generic"],
    );
    expect_bad_input(
        &["run", "--controller", "lqr"],
        &["--controller", "lqr", "smdo-hinf, pid, se3"],
    );
    expect_bad_input(&["bench", "--controller", "lqr"], &["lqr"]);
    // 18570 + N must be a UDP port.
    expect_bad_input(
        &["run", "--instance", "70000"],
        &["--instance", "0..=46965"],
    );
    expect_bad_input(&["run", "--instance", "46966"], &["--instance", "46966"]);
    expect_bad_input(&["run", "--instance", "two"], &["--instance", "two"]);
    // Instance 300 has valid ports but no valid system id (1 + N > 250): the
    // daemon says so before binding its ports (18870 is held here, so a bind
    // first would fail with "cannot bind" instead). The accepted spellings
    // of --speed, --autopilot and --controller get that far.
    let _held = std::net::UdpSocket::bind("0.0.0.0:18870");
    expect_bad_input(
        &[
            "run",
            "--instance",
            "300",
            "--speed",
            "max",
            "--autopilot",
            "generic",
            "--controller",
            "se3",
        ],
        &["--instance 300", "MAV_SYS_ID"],
    );
}

#[test]
fn a_failed_flight_exits_1_with_reason_and_time() {
    // All four motors failed at 10 m: the vehicle falls and hits the ground.
    let file = tmp("fall.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/missions/hover.toml"))
        .unwrap()
        .replace("pos = [0.0, 0.0, 0.0]", "pos = [0.0, 0.0, 10.0]");
    std::fs::write(&file, text).unwrap();
    let out = quadsitl()
        .args([
            "fly",
            file.to_str().unwrap(),
            "--controller",
            "pid",
            "--param",
            "SIM_MOT_FAIL=15",
            "--json",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], false);
    assert!(v["failure"].as_str().unwrap().contains("crash"), "{v}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("t = "), "{err}");
}

#[test]
fn readme_parameter_table_is_fresh() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let begin = "<!-- params:begin (generated by `quadsitl params --markdown`; a test keeps it fresh) -->\n";
    let end = "<!-- params:end -->";
    let start = readme
        .find(begin)
        .expect("README lacks the params:begin marker")
        + begin.len();
    let stop = readme[start..]
        .find(end)
        .expect("README lacks the params:end marker")
        + start;
    let out = quadsitl().args(["params", "--markdown"]).output().unwrap();
    let fresh = String::from_utf8(out.stdout).unwrap();
    if std::env::var_os("UPDATE_README").is_some() && readme[start..stop] != fresh {
        let updated = format!("{}{}{}", &readme[..start], fresh, &readme[stop..]);
        std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"), updated).unwrap();
        return;
    }
    assert!(
        readme[start..stop] == fresh,
        "README's parameter section is stale: regenerate it with \
         `UPDATE_README=1 cargo test --release --test suite cli::readme`"
    );
}

#[test]
fn plot_writes_the_paper_figures_as_svg() {
    let path = tmp("hover.svg");
    let out = quadsitl()
        .args(["fly", "hover", "--controller", "pid", "--plot"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let svg = std::fs::read_to_string(path).unwrap();
    for title in [
        "position x",
        "position z",
        "roll vs reference",
        "yaw vs reference",
        "rotor speeds",
        "disturbance",
    ] {
        assert!(svg.contains(title), "no panel '{title}'");
    }
    assert!(svg.trim_end().ends_with("</svg>"));
}

#[test]
fn csv_header_and_rows_have_the_same_width() {
    let path = tmp("w.csv");
    let out = quadsitl()
        .args(["fly", "hover", "--controller", "pid", "--csv"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').count();
    assert_eq!(header, quadsitl::sim::record::CSV_COLUMNS);
    assert!(lines.all(|l| l.split(',').count() == header));
}

#[test]
fn bad_mission_files_stop_run_with_exit_2() {
    // Unreadable / malformed file: named, with the field.
    expect_bad_input(
        &["run", "--mission", "/nonexistent/x.plan"],
        &["--mission", "x.plan"],
    );
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/missions/circle.waypoints"
    ))
    .unwrap();
    // A valid file with an invalid item: a terrain frame (10) on row 1.
    let bad: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 2 {
                let mut f: Vec<&str> = l.split('\t').collect();
                f[2] = "10";
                f.join("\t")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let p = tmp("bad-frame.waypoints");
    std::fs::write(&p, bad + "\n").unwrap();
    expect_bad_input(
        &["run", "--mission", p.to_str().unwrap()],
        &["bad-frame.waypoints", "item 0", "frame 10"],
    );
}
