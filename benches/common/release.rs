//! The release build a bench runs as a user would: the cargo target folder the bench
//! itself runs from, and `miketalk` in it, built first if it is missing.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The cargo target folder: a bench runs as target/<profile>/deps/<name>-….
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the bench's path");
    exe.ancestors()
        .nth(3)
        .expect("target/<profile>/deps/")
        .to_path_buf()
}

/// target/release/miketalk, built first if it is missing.
pub fn release_binary(root: &Path, target: &Path) -> PathBuf {
    let binary = target.join("release/miketalk");
    if !binary.is_file() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--release", "--bin", "miketalk"])
            .current_dir(root)
            .status()
            .expect("running cargo build");
        assert!(status.success(), "cargo build --release failed");
    }
    binary
}
