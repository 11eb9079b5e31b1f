//! Empty, beside this crate's build-dependencies, which are there only for feature
//! unification (see its Cargo.toml).

fn main() {}
