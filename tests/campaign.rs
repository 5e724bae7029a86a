//! `quadsitl campaign` as SPEC §10 specifies it: rows equal `fly --json`,
//! the same files whatever `--jobs` and `--shard`, a killed campaign resumed
//! ends with every flight exactly once, a bad file exits 2 naming the field.
//! Small campaigns of a shortened hover, so the suite stays fast.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn quadsitl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadsitl"))
}

/// A fresh directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("quadsitl-campaign-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes a hover of `duration` s and a campaign over it into `d`.
fn campaign(d: &Path, duration: f64, seeds: u32) -> PathBuf {
    let hover = include_str!("../missions/hover.toml")
        .replace("duration_s = 20.0", &format!("duration_s = {duration}"))
        .replace("transient_s = 10.0", "transient_s = 2.0");
    assert!(hover.contains(&format!("duration_s = {duration}")));
    std::fs::write(d.join("short-hover.toml"), hover).unwrap();
    let file = d.join("c.toml");
    std::fs::write(
        &file,
        format!(
            r#"scenario = "short-hover.toml"
controllers = ["smdo-hinf", "pid"]
seeds = {seeds}
[params]
SIM_NOISE_VAR = 0.0001
[vary]
SIM_UNC_PCT = {{ uniform = [-20, 20] }}
SIM_WIND_N = {{ grid = [0, 1] }}
"#
        ),
    )
    .unwrap();
    file
}

fn run(args: &[&str]) -> Output {
    let out = quadsitl().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// flights.csv with the wall-clock columns blanked.
fn csv_without_wall(d: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(d.join("flights.csv")).unwrap();
    let mut rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let header = rows[0].clone();
    for col in ["wall_s", "rtf"] {
        let i = header.iter().position(|h| h == col).expect(col);
        for r in rows.iter_mut().skip(1) {
            r[i].clear();
        }
    }
    rows
}

fn summary(d: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn rows_equal_fly_json_and_do_not_depend_on_jobs() {
    let d = dir("jobs");
    let file = campaign(&d, 4.0, 3);
    let (a, b) = (d.join("j1"), d.join("j2"));
    run(&["campaign", s(&file), "--jobs", "1", "--out", s(&a)]);
    run(&["campaign", s(&file), "--jobs", "2", "--out", s(&b)]);
    let rows = csv_without_wall(&a);
    assert_eq!(rows.len(), 1 + 2 * 2 * 3);
    assert_eq!(rows, csv_without_wall(&b));
    assert_eq!(summary(&a), summary(&b));
    assert_eq!(
        &rows[0][..4],
        ["controller", "seed", "SIM_UNC_PCT", "SIM_WIND_N"]
    );

    // Every row is `fly --json` for its controller, seed and values.
    let header = &rows[0];
    for row in [&rows[1], &rows[5], &rows[12]] {
        let out = run(&[
            "fly",
            s(&d.join("short-hover.toml")),
            "--controller",
            &row[0],
            "--seed",
            &row[1],
            "--param",
            "SIM_NOISE_VAR=0.0001",
            "--param",
            &format!("SIM_UNC_PCT={}", row[2]),
            "--param",
            &format!("SIM_WIND_N={}", row[3]),
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let obj = v.as_object().unwrap();
        for (k, x) in obj {
            if k == "wall_s" || k == "rtf" {
                continue;
            }
            let i = header.iter().position(|h| h == k).expect(k);
            // The raw token: serde_json's default float parsing may be off
            // by an ulp, so compare what fly printed, character for character.
            let raw = std::str::from_utf8(&out.stdout).unwrap();
            let at = raw.find(&format!("\"{k}\":")).unwrap() + k.len() + 3;
            let token = &raw[at..at + raw[at..].find([',', '}']).unwrap()];
            let text = match x {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(t) => t.clone(),
                _ => token.to_string(),
            };
            assert_eq!(row[i], text, "column {k}");
        }
        // Nothing in the row that fly does not report, apart from the inputs.
        assert_eq!(header.len(), obj.len() + 3, "{header:?}");
    }

    let s1 = summary(&a);
    for c in ["smdo-hinf", "pid"] {
        assert_eq!(s1[c]["flights"], 6);
        assert_eq!(
            s1[c]["ok"].as_u64().unwrap() + s1[c]["failed"].as_u64().unwrap(),
            6
        );
        let m = &s1[c]["pos_rms_m"];
        let (lo, hi) = (
            m["ci95"][0].as_f64().unwrap(),
            m["ci95"][1].as_f64().unwrap(),
        );
        assert!(
            lo <= m["mean"].as_f64().unwrap() && m["mean"].as_f64().unwrap() <= hi,
            "{m}"
        );
        assert!(m["p50"].as_f64().unwrap() <= m["max"].as_f64().unwrap());
        assert!(s1[c].get("wall_s").is_none());
    }
    assert!(s1["smdo-hinf"]["diff"]["pid"]["pos_rms_m"]["ci95"].is_array());
    // One block per grid cell, in flight order, with the cell's value.
    let cells = s1["pid"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2);
    for (cell, wind) in cells.iter().zip([0.0, 1.0]) {
        assert_eq!(cell["SIM_WIND_N"], wind);
        assert_eq!(cell["flights"], 3);
        assert!(cell["pos_rms_m"]["mean"].is_f64());
    }
}

#[test]
fn shards_merged_equal_the_full_run() {
    let d = dir("shards");
    let file = campaign(&d, 3.0, 2);
    let full = d.join("full");
    run(&["campaign", s(&file), "--out", s(&full)]);
    let mut shards = Vec::new();
    for k in 1..=3 {
        let o = d.join(format!("s{k}"));
        run(&[
            "campaign",
            s(&file),
            "--shard",
            &format!("{k}/3"),
            "--out",
            s(&o),
        ]);
        shards.push(o);
    }
    let merged = d.join("merged");
    // Any order of the shard directories.
    run(&[
        "campaign",
        "merge",
        s(&shards[2]),
        s(&shards[0]),
        s(&shards[1]),
        "--out",
        s(&merged),
    ]);
    assert_eq!(csv_without_wall(&full), csv_without_wall(&merged));
    assert_eq!(summary(&full), summary(&merged));

    // A missing shard is refused, not merged into a short file.
    let out = quadsitl()
        .args([
            "campaign",
            "merge",
            s(&shards[0]),
            s(&shards[1]),
            "--out",
            s(&d.join("bad")),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("in none of the directories"));
}

#[test]
fn a_killed_campaign_resumes_with_every_flight_once() {
    let d = dir("kill");
    let file = campaign(&d, 20.0, 10);
    let total = 2 * 2 * 10;
    let out = d.join("out");
    let journal = out.join("journal.jsonl");
    let mut child = quadsitl()
        .args(["campaign", s(&file), "--jobs", "1", "--out", s(&out)])
        .spawn()
        .unwrap();
    let lines = |p: &Path| std::fs::read_to_string(p).map_or(0, |t| t.lines().count());
    let t0 = std::time::Instant::now();
    while lines(&journal) < 3 {
        assert!(t0.elapsed().as_secs() < 60, "no flight finished");
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before the kill"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = lines(&journal);
    assert!(before < total, "killed halfway: {before} of {total}");
    assert!(!out.join("flights.csv").exists());
    // A line cut short by the kill.
    let mut text = std::fs::read_to_string(&journal).unwrap();
    text += "{\"i\":39,\"row\":[[\"contr";
    std::fs::write(&journal, text).unwrap();

    let res = run(&["campaign", s(&file), "--jobs", "2", "--out", s(&out)]);
    let msg = String::from_utf8_lossy(&res.stderr);
    assert!(msg.contains(&format!("{before} resumed")), "{msg}");
    assert!(msg.contains(&format!("{} flown", total - before)), "{msg}");
    assert_eq!(lines(&journal), total);

    let clean = d.join("clean");
    run(&["campaign", s(&file), "--out", s(&clean)]);
    let rows = csv_without_wall(&out);
    assert_eq!(rows.len(), total + 1);
    assert_eq!(rows, csv_without_wall(&clean));
    let mut keys: Vec<_> = rows[1..].iter().map(|r| r[..4].to_vec()).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), total, "every flight exactly once");

    // A finished campaign run again flies nothing and writes the same.
    let again = run(&["campaign", s(&file), "--out", s(&out)]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("0 flown"));
    assert_eq!(rows, csv_without_wall(&out));
}

#[test]
fn a_bad_file_exits_2_naming_the_field() {
    let d = dir("bad");
    campaign(&d, 3.0, 1);
    for (body, field) in [
        ("scenario = \"hover\"\nseeds = \"many\"", "field seeds"),
        (
            "scenario = \"hover\"\ncontrollers = [\"lqr\"]",
            "field controllers[0]",
        ),
        (
            "scenario = \"hover\"\n[params]\nSIM_NOPE = 1",
            "field params.SIM_NOPE",
        ),
        (
            "scenario = \"hover\"\n[vary]\nSIM_MASS = { normal = [0.52, -1] }",
            "field vary.SIM_MASS.normal[1]",
        ),
        ("scenario = \"nowhere.toml\"", "field scenario"),
    ] {
        let f = d.join("bad.toml");
        std::fs::write(&f, body).unwrap();
        let out = quadsitl()
            .args(["campaign", s(&f), "--out", s(&d.join("o"))])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{body}: {err}");
        assert!(
            err.contains(field) && err.contains("bad.toml"),
            "{body}: {err}"
        );
    }
    // Another campaign's directory is refused rather than mixed.
    let file = campaign(&d, 3.0, 1);
    let o = d.join("mixed");
    run(&["campaign", s(&file), "--out", s(&o)]);
    let other = campaign(&d, 3.0, 2);
    let out = quadsitl()
        .args(["campaign", s(&other), "--out", s(&o)])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("another campaign"));
}

/// Splits one CSV line, honouring RFC 4180 quotes.
fn split_csv(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(ch) = chars.next() {
        match (ch, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(ch),
        }
    }
    out.push(cur);
    out
}

#[test]
fn failed_flights_are_rows_with_their_failure() {
    let d = dir("failed");
    campaign(&d, 3.0, 1);
    let file = d.join("f.toml");
    // Draws above 20 m/s are out of MPC_XY_CRUISE's range: those flights
    // cannot start and must still be rows, with the reason (a hover does not
    // use the cruise speed, so every flight in range flies).
    std::fs::write(
        &file,
        "scenario = \"short-hover.toml\"\ncontrollers = [\"pid\"]\nseeds = 8\n[vary]\nMPC_XY_CRUISE = { normal = [19, 2] }\n",
    )
    .unwrap();
    let out = d.join("o");
    let res = run(&["campaign", s(&file), "--out", s(&out)]);
    let text = std::fs::read_to_string(out.join("flights.csv")).unwrap();
    let rows: Vec<Vec<String>> = text.lines().map(split_csv).collect();
    let h = &rows[0];
    let col = |name: &str| h.iter().position(|c| c == name).expect(name);
    let (unc, ok, failure) = (col("MPC_XY_CRUISE"), col("ok"), col("failure"));
    assert_eq!(rows.len(), 9, "every flight is a row");
    let mut failed = 0;
    for r in &rows[1..] {
        assert_eq!(r.len(), h.len(), "{r:?}");
        let too_big = r[unc].parse::<f64>().unwrap() > 20.0;
        assert_eq!(r[ok] == "false", too_big, "{r:?}");
        if too_big {
            failed += 1;
            assert!(
                r[failure].contains("MPC_XY_CRUISE") && r[failure].contains("out of range"),
                "{r:?}"
            );
        } else {
            assert!(r[failure].is_empty());
        }
    }
    assert!(
        failed > 0 && failed < 8,
        "the seeds give both kinds: {failed} failed"
    );
    assert!(String::from_utf8_lossy(&res.stderr).contains(&format!("{failed} failed")));
    let sum = summary(&out);
    assert_eq!(sum["pid"]["failed"], failed);
    assert_eq!(sum["pid"]["ok"], 8 - failed);
}
