//! Empty: this package exists for its criterion bench, `step.rs`
//! (`cargo bench --bench step`), so that criterion is not a
//! dev-dependency of quadsitl itself (the root Cargo.toml says why).
