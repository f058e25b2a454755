//! Where miketalk keeps what it fetches and builds: the same folders the set-up scripts use.

use std::path::PathBuf;

/// The cache for fetched data (the FG-NET clip): `$MIKETALK_CACHE`, else
/// `$XDG_CACHE_HOME/miketalk`, else `~/.cache/miketalk`.
pub fn cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MIKETALK_CACHE") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("miketalk");
    }
    home().join(".cache").join("miketalk")
}

/// Data miketalk builds (models): `$MIKETALK_DATA`, else `$XDG_DATA_HOME/miketalk`, else
/// `~/.local/share/miketalk`.
pub fn data_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MIKETALK_DATA") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_DATA_HOME") {
        return PathBuf::from(dir).join("miketalk");
    }
    home().join(".local").join("share").join("miketalk")
}

/// The token `miketalk serve` generates when it listens beyond loopback with none
/// configured, and reuses on later starts.
pub fn daemon_token() -> PathBuf {
    data_dir().join("daemon-token")
}

/// The FG-NET talking-face clip, as `scripts/fetch-franck.sh` leaves it.
pub fn franck_clip() -> PathBuf {
    cache_dir().join("franck.mp4")
}

fn home() -> PathBuf {
    std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp"))
}
