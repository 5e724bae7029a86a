//! Every integration test in one test binary (issue 16, docs/performance.md
//! "CI"): each `tests/<name>.rs` is a module here, so `cargo test --release
//! --test suite <name>::` runs one file's tests and a plain `cargo test`
//! runs them all concurrently in one process instead of 30 binaries one
//! after another, each linking the library and its generics again.
//!
//! `autotests = false` in Cargo.toml: a file in `tests/` is built only if it
//! is listed below or is a `[[test]]` of its own there (`link_flood`, which
//! measures its process's RSS), which `every_test_file_is_in_the_suite`
//! checks. A file
//! uses the shared client and helpers with `use crate::common;` (not `mod
//! common;`, which would compile a copy of them per file).

mod common;

mod analyze;
mod battery;
mod campaign;
mod chatter;
mod cli;
mod closed_loop_ekf;
mod closed_loop_paper;
mod closed_loop_pid;
mod estimator;
mod failsafes;
mod failure_injection;
mod fly_ok;
mod geofence;
mod link_fence;
mod link_flight;
mod link_fuzz;
mod link_lossy;
mod link_mission;
mod link_protocol;
mod link_sensors;
mod link_signing;
mod link_state;
mod missions;
mod one_path;
mod plant_invariants;
mod sticks;
mod stream_clock;
mod touchdown;
mod zbias;

/// A test file left out of the list above would silently never run.
#[test]
fn every_test_file_is_in_the_suite() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let listed = include_str!("suite.rs");
    let manifest = include_str!("../Cargo.toml");
    let mut missing = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("tests/ readable") {
        let path = entry.expect("tests/ entry").path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some(module) = name.strip_suffix(".rs") else {
            continue;
        };
        let own_target = manifest.contains(&format!("path = \"tests/{name}\""));
        if !own_target && !listed.contains(&format!("\nmod {module};\n")) {
            missing.push(name.to_string());
        }
    }
    assert!(
        missing.is_empty(),
        "{missing:?}: neither in tests/suite.rs nor a [[test]] in Cargo.toml: add `mod <name>;` to tests/suite.rs"
    );
}
