//! Child processes (Festival, the recognizer): waiting for one to exit without polling.

use std::process::Child;
use std::time::Duration;

use crossbeam_channel::RecvTimeoutError;

/// Waits up to `limit` for `child` to exit, blocked on the exit itself (a thread waits
/// for it without reaping, so the time out is the only deadline): its status once it
/// has, None if it still runs (it is left running, unreaped: a kill after reaches it and
/// no other process).
pub fn exit_within(
    child: &mut Child,
    limit: Duration,
) -> std::io::Result<Option<std::process::ExitStatus>> {
    if let Some(status) = child.try_wait()? {
        return Ok(Some(status));
    }
    let pid = child.id() as libc::id_t;
    let (exited, exit) = crossbeam_channel::bounded::<()>(1);
    std::thread::Builder::new()
        .name("child-exit".into())
        .spawn(move || {
            loop {
                // SAFETY: a zeroed siginfo_t is a valid out-parameter, written by waitid
                // only; WNOWAIT leaves the child to be reaped by its `Child`.
                let done = unsafe {
                    let mut info: libc::siginfo_t = std::mem::zeroed();
                    libc::waitid(libc::P_PID, pid, &mut info, libc::WEXITED | libc::WNOWAIT)
                };
                if done == 0
                    || std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted
                {
                    break;
                }
            }
            // It exited, or can't be waited for (already reaped): look at it.
            let _ = exited.send(());
        })?;
    match exit.recv_timeout(limit) {
        Ok(()) => child.try_wait(),
        Err(RecvTimeoutError::Timeout) => Ok(None),
        Err(RecvTimeoutError::Disconnected) => child.try_wait(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};

    /// A bound no test waits out: what ends each wait is an event, not the time.
    const FOREVER: Duration = Duration::from_secs(600);

    #[test]
    fn an_exit_ends_the_wait_and_a_running_child_is_left_running() {
        let mut done = Command::new("sh").args(["-c", "exit 3"]).spawn().unwrap();
        let status = exit_within(&mut done, FOREVER).unwrap().unwrap();
        assert_eq!(status.code(), Some(3));
        // `cat` runs until its stdin closes: no time passes for it to exit.
        let mut cat = Command::new("cat").stdin(Stdio::piped()).spawn().unwrap();
        assert!(exit_within(&mut cat, Duration::ZERO).unwrap().is_none());
        drop(cat.stdin.take());
        let status = exit_within(&mut cat, FOREVER).unwrap().unwrap();
        assert_eq!(status.code(), Some(0));
    }
}
