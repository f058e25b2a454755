//! Tests whose packets must not leave the machine (WebRTC: ICE would try every address it
//! finds) run in a network namespace of their own, which has only loopback: whatever they
//! send to any other address has no route. `unshare --net` needs root, as CI has.

use std::process::Command;

/// Set in the environment of what runs inside the namespace.
pub const INSIDE: &str = "MIKETALK_LOOPBACK_ONLY";

/// `exe`, to be run in a new network namespace with only loopback, brought up, and
/// [`INSIDE`] set.
pub fn unshare(exe: &std::path::Path) -> Command {
    let mut command = Command::new("unshare");
    command
        .args([
            "--net",
            "--",
            "sh",
            "-c",
            "ip link set lo up && exec \"$0\" \"$@\"",
        ])
        .arg(exe)
        // The run that started it, which its small model is shared with (common::small_model).
        .env(INSIDE, std::process::id().to_string());
    command
}

/// Runs test `name` of this test binary again, alone, in a new network namespace with
/// only loopback (brought up), and fails if it fails there. Returns true when called
/// inside that namespace (go on with the test), false outside (the test ran; stop).
pub fn loopback_only(name: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        let interfaces = interfaces();
        assert_eq!(interfaces, ["lo"], "the namespace has more than loopback");
        return true;
    }
    let exe = std::env::current_exe().unwrap();
    let output = unshare(&exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .output()
        .expect("unshare (util-linux)");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "{name} failed in its loopback-only network namespace (unshare --net needs root):\n\
         {stdout}\n{stderr}"
    );
    assert!(
        stdout.contains("1 passed"),
        "{name} did not run in the namespace:\n{stdout}\n{stderr}"
    );
    false
}

/// The network interfaces of this process's namespace.
fn interfaces() -> Vec<String> {
    let dev = std::fs::read_to_string("/proc/self/net/dev").unwrap();
    dev.lines()
        .skip(2)
        .filter_map(|l| l.split(':').next())
        .map(|n| n.trim().to_owned())
        .collect()
}
