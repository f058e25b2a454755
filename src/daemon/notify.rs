//! systemd's notification protocol (sd_notify): datagrams to `$NOTIFY_SOCKET`, a path or
//! an abstract socket (`@name`). Without the variable (not under systemd) it does nothing.

use std::os::unix::net::UnixDatagram;

/// Sends `state` (`READY=1`, `WATCHDOG=1`, `STOPPING=1` …); whether it was sent.
pub fn notify(state: &str) -> bool {
    let Some(socket) = std::env::var_os("NOTIFY_SOCKET") else {
        return false;
    };
    let Ok(datagram) = UnixDatagram::unbound() else {
        return false;
    };
    let bytes = socket.as_encoded_bytes();
    if let Some(name) = bytes.strip_prefix(b"@") {
        use std::os::linux::net::SocketAddrExt;
        let Ok(addr) = std::os::unix::net::SocketAddr::from_abstract_name(name) else {
            return false;
        };
        datagram.send_to_addr(state.as_bytes(), &addr).is_ok()
    } else {
        datagram.send_to(state.as_bytes(), &socket).is_ok()
    }
}

/// Whether systemd watches this process with a watchdog.
pub fn watchdog_enabled() -> bool {
    std::env::var_os("WATCHDOG_USEC").is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_reach_the_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let listener = UnixDatagram::bind(&path).unwrap();
        // SAFETY: this test is the only one touching NOTIFY_SOCKET.
        unsafe { std::env::set_var("NOTIFY_SOCKET", &path) };
        assert!(notify("READY=1"));
        let mut buf = [0u8; 64];
        let n = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"READY=1");
        // SAFETY: as above.
        unsafe { std::env::remove_var("NOTIFY_SOCKET") };
        assert!(!notify("READY=1"));
    }
}
