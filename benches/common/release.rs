//! The release build a bench runs as a user would: the cargo target folder the bench
//! itself runs from, and `miketalk` in it, built first if it is missing; and the running
//! of it and of the measuring scripts, whose JSON the benches read.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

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

/// Runs a command to success; its standard output.
pub fn run(command: &mut Command) -> Vec<u8> {
    let out = command
        .output()
        .unwrap_or_else(|e| panic!("running {command:?}: {e}"));
    assert!(
        out.status.success(),
        "{command:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

pub fn read_json(path: &Path) -> Value {
    let text =
        fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}
