//! Files a killed miketalk leaves behind (temporary outputs, Festival's working folders):
//! their names carry the owning process id, so that a later run can tell them stale.

use std::ffi::OsStr;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// How many random characters tempfile puts in a name (its default).
pub const RANDOM_LEN: usize = 6;

/// What a sweep may remove: regular files or folders, never anything else.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    File,
    Folder,
}

/// Whether process `pid` exists. Without a readable /proc nothing can be told dead, so
/// every process counts as alive and nothing is removed.
pub fn alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return true;
    }
    proc.join(pid.to_string()).exists()
}

/// The pid in `name` if it is exactly `PREFIX PID - RANDOM SUFFIX`, RANDOM being
/// [`RANDOM_LEN`] ASCII letters and digits.
pub fn pid_in(name: &[u8], prefix: &[u8], suffix: &[u8]) -> Option<u32> {
    let rest = name.strip_prefix(prefix)?.strip_suffix(suffix)?;
    let split = rest.len().checked_sub(RANDOM_LEN + 1)?;
    let (pid, random) = rest.split_at(split);
    let random = random.strip_prefix(b"-")?;
    if pid.is_empty()
        || !pid.iter().all(u8::is_ascii_digit)
        || !random.iter().all(u8::is_ascii_alphanumeric)
    {
        return None;
    }
    std::str::from_utf8(pid).ok()?.parse().ok()
}

/// Removes the entries of `dir` that `pid_of` gives the pid of a process no longer
/// running, if they are of `kind` (a link is never followed nor removed) and owned by
/// this process's user. Best effort: what can't be removed stays, unreported but logged.
pub fn sweep(dir: &Path, kind: Kind, pid_of: impl Fn(&OsStr) -> Option<u32>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    // SAFETY: geteuid has no preconditions and can't fail.
    let me = unsafe { libc::geteuid() };
    let own = std::process::id();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = pid_of(&name) else { continue };
        if pid == own || alive(pid) {
            continue;
        }
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let removed = match kind {
            Kind::File if meta.file_type().is_file() && meta.uid() == me => {
                std::fs::remove_file(&path)
            }
            // remove_dir_all removes links inside the folder without following them.
            Kind::Folder if meta.file_type().is_dir() && meta.uid() == me => {
                std::fs::remove_dir_all(&path)
            }
            _ => continue,
        };
        match removed {
            Ok(()) => tracing::info!("removed {}, left by process {pid}", path.display()),
            Err(e) => tracing::debug!("can't remove {}: {e}", path.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_exact_pattern_yields_a_pid() {
        let p = |n: &str| pid_in(n.as_bytes(), b"miketalk-festival-", b"");
        assert_eq!(p("miketalk-festival-123-aB3dE9"), Some(123));
        for bad in [
            "miketalk-festival-123-aB3dE",
            "miketalk-festival-123-aB3dE9x",
            "miketalk-festival--aB3dE9",
            "miketalk-festival-12a-aB3dE9",
            "miketalk-festival-123_aB3dE9",
            "miketalk-festival-123-aB3d.9",
            "miketalk-festival-aB3dE9",
            "xmiketalk-festival-123-aB3dE9",
            "miketalk-festival-99999999999999999999-aB3dE9",
        ] {
            assert_eq!(p(bad), None, "{bad}");
        }
    }

    #[test]
    fn this_process_is_alive_and_a_reaped_child_is_not() {
        assert!(alive(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(!alive(pid));
    }
}
