//! The `miketalk` binary: parses the command line, sets up logging, runs the command and
//! turns a failure into one line on stderr and an exit code.

use std::process::ExitCode;

use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    allocate_slices_with_malloc();
    let cli = match miketalk::cli::parse(std::env::args_os().collect()) {
        Ok(cli) => cli,
        Err(f) => {
            eprintln!("miketalk: {}", f.message);
            return ExitCode::from(f.code);
        }
    };
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match miketalk::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) if f.is_broken_pipe() => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("miketalk: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

/// GLib 2.74 (Debian 12's) keeps the small blocks GStreamer frees (buffers, events,
/// structures) in caches of its own and never gives them back: a daemon that had served
/// 50 WebRTC viewers kept 38 MB of theirs in use, and 70 MB resident, after they left.
/// GLib 2.76 and later allocate those blocks with malloc, which `G_SLICE=always-malloc`
/// has 2.74 do too. GLib reads it as it loads, before `main`: so `serve`, the one command
/// that runs for long, runs itself again with it set (same process, same arguments),
/// unless it is set already (systemd/miketalk@.service sets it). Every other command, and
/// `--help`, runs as it is.
fn allocate_slices_with_malloc() {
    use std::os::unix::process::CommandExt;
    if std::env::var_os("G_SLICE").is_some() {
        return;
    }
    let serving = std::env::args_os()
        .skip(1)
        .find(|a| !a.to_string_lossy().starts_with('-'))
        .is_some_and(|command| command == "serve");
    let help = std::env::args_os().any(|a| a == "--help" || a == "-h");
    if !serving || help {
        return;
    }
    let Ok(exe) = std::env::current_exe() else {
        return;
    };
    let mut args = std::env::args_os();
    let mut again = std::process::Command::new(exe);
    if let Some(name) = args.next() {
        again.arg0(name);
    }
    // Returns only if it could not run itself again (its file gone, say): then GLib's
    // caches stay, and nothing else changes.
    let _ = again.args(args).env("G_SLICE", "always-malloc").exec();
}
