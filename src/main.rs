//! The `miketalk` binary: parses the command line, sets up logging, runs the command and
//! turns a failure into one line on stderr and an exit code.

use std::process::ExitCode;

use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let cli = match gstmiketalk::cli::parse(std::env::args_os().collect()) {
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
    match gstmiketalk::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) if f.is_broken_pipe() => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("miketalk: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
