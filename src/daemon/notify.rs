//! systemd's notification protocol (sd_notify), through the `sd-notify` crate: datagrams
//! to `$NOTIFY_SOCKET`, a path or an abstract socket (`@name`). Without the variable (not
//! under systemd) it does nothing.

pub use sd_notify::NotifyState as State;

/// Sends `states` (`Ready`, `Watchdog`, `Stopping`, `Status(…)` …); whether they were sent.
pub fn notify(states: &[State]) -> bool {
    std::env::var_os("NOTIFY_SOCKET").is_some() && sd_notify::notify(states).is_ok()
}

/// Whether systemd watches this process with a watchdog.
pub fn watchdog_enabled() -> bool {
    sd_notify::watchdog_enabled().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixDatagram;

    #[test]
    fn states_reach_the_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let listener = UnixDatagram::bind(&path).unwrap();
        // SAFETY: this test is the only one touching NOTIFY_SOCKET.
        unsafe { std::env::set_var("NOTIFY_SOCKET", &path) };
        assert!(notify(&[State::Ready, State::Status("speaking")]));
        let mut buf = [0u8; 64];
        let n = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"READY=1\nSTATUS=speaking\n");
        // SAFETY: as above.
        unsafe { std::env::remove_var("NOTIFY_SOCKET") };
        assert!(!notify(&[State::Ready]));
    }
}
