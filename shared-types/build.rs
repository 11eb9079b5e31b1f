//! Empty, beside shared-types' build-dependencies, which are there only for feature
//! unification (see the workspace Cargo.toml), as in cargo-hakari's workspace-hack crates.

fn main() {}
