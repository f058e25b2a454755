//! `miketalk serve`: the long-running talking face. A live pipeline plays from the start
//! (the face at rest, silence), and speaks whatever text arrives over HTTP or, with
//! `--stdin`, each line of standard input.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Args;

use super::say::{PipelineArgs, build, describe, face_and_voice, stop_on_signals};
use super::{Failure, VoiceArgs};
use crate::daemon::{self, Daemon, Refusal};

#[derive(Debug, Args)]
#[command(
    after_help = "Options may also come from a TOML file given with --config (keys as the long \
    options, with underscores: listen, pipeline, output, host, port, device, model, voice, fps, lead_ms, queue, \
    token); options on the command line win. See systemd/miketalk.toml."
)]
pub struct ServeArgs {
    /// A TOML file of options (see below); the only place for the bearer token.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Requests must carry `Authorization: Bearer TOKEN` (set it in the --config file).
    #[arg(long, hide = true)]
    pub token: Option<String>,
    #[command(flatten)]
    pub voice: VoiceArgs,
    #[command(flatten)]
    pub out: PipelineArgs,
    /// The control API's address (HTTP/1.1, JSON).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8731")]
    pub listen: String,
    /// Where the rtsp pipeline's RTSP server listens (rtsp://ADDR:PORT/miketalk).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8554")]
    pub rtsp_listen: String,
    /// Speak each line of standard input instead of serving HTTP; exit once all is said.
    #[arg(long)]
    pub stdin: bool,
    /// The face model (default: the default model).
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// Frames per second.
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(1..=120))]
    pub fps: u32,
    /// How far ahead of real time the stream is produced, in milliseconds: what hides
    /// synthesis and encoding (the sources' latency).
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(40..=5000))]
    pub lead_ms: u64,
    /// On SIGTERM or Ctrl-C: cut what is being said, or finish saying it (and what is
    /// queued; systemd's TimeoutStopSec bounds the wait).
    #[arg(long, value_enum, default_value_t = OnStop::Cut)]
    pub on_stop: OnStop,
    /// How many texts may wait; beyond, requests are refused (HTTP 429).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub queue: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnStop {
    Cut,
    Finish,
}

pub fn run(args: ServeArgs) -> Result<(), Failure> {
    // A recording grows in place, so that whatever stops the daemon leaves a playable file.
    let (description, _) = describe(&args.out, true)?;
    let (model, festival, format) = face_and_voice(args.model.as_deref(), &args.voice, args.fps)?;
    let model = Arc::new(model);
    let voice = festival.voice().to_owned();
    eprintln!(
        "miketalk: the face {:?} ({}×{} at {} fps), the voice {voice}",
        model.name, model.width, model.height, args.fps
    );
    let pipeline = build(&args.out, &description, format)?;
    let server = if args.stdin {
        None
    } else {
        Some(daemon::http::bind(&args.listen).map_err(Failure::input)?)
    };
    let stop = stop_on_signals()?;
    let settings = daemon::Settings {
        fps: args.fps,
        lead: Duration::from_millis(args.lead_ms),
        queue: args.queue as usize,
    };
    let _rtsp = if args.out.pipeline_string.is_none() && args.out.pipeline == "rtsp" {
        let (host, port) = args
            .rtsp_listen
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h.to_owned(), p.parse::<u16>().ok()?)))
            .ok_or_else(|| Failure::input(format!("{:?} is not ADDR:PORT", args.rtsp_listen)))?;
        let server =
            daemon::rtsp::Server::start(&host, port, format.width, format.height, format.fps)
                .map_err(Failure::runtime)?;
        eprintln!(
            "miketalk: serving rtsp://{}{}",
            args.rtsp_listen,
            daemon::rtsp::PATH
        );
        Some(server)
    } else {
        None
    };
    let daemon = Daemon::start(festival, model, pipeline, settings);
    let token = Arc::new(std::sync::RwLock::new(args.token.clone()));
    let reload = Arc::new(std::sync::atomic::AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, Arc::clone(&reload))
        .map_err(|e| Failure::runtime(format!("can't handle SIGHUP: {e}")))?;
    let control = daemon.control.clone();
    if let Some(server) = server {
        eprintln!("miketalk: listening on http://{}", args.listen);
        let (stop, control, token) = (Arc::clone(&stop), control.clone(), Arc::clone(&token));
        std::thread::Builder::new()
            .name("http".into())
            .spawn(move || daemon::http::serve(server, control, voice, token, &stop))
            .map_err(|e| Failure::runtime(format!("can't start the control API: {e}")))?;
    } else {
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("stdin".into())
            .spawn(move || {
                for line in std::io::stdin().lock().lines() {
                    let Ok(line) = line else { break };
                    loop {
                        match control.say(&line, false) {
                            Ok(_) | Err(Refusal::Empty | Refusal::Unavailable) => break,
                            Err(Refusal::QueueFull) => {
                                std::thread::sleep(Duration::from_millis(50))
                            }
                        }
                    }
                }
                // All read: stop once all is said.
                loop {
                    let (s, _) = control.status.snapshot();
                    if s.speaking.is_none() && s.queued == 0 && control.idle() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                stop.store(true, Ordering::SeqCst);
            })
            .map_err(|e| Failure::runtime(format!("can't read standard input: {e}")))?;
    }
    while !stop.load(Ordering::Relaxed) && daemon.is_running() {
        if reload.swap(false, Ordering::SeqCst) {
            reload_config(args.config.as_deref(), &token);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if args.on_stop == OnStop::Finish {
        // The control API has stopped taking requests; say what was already taken.
        while daemon.is_running()
            && !(daemon.control.idle() && daemon.control.status.snapshot().0.speaking.is_none())
        {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let summary = daemon.stop().map_err(Failure::runtime)?;
    eprintln!(
        "miketalk: stopped after {} frames ({:.1} s)",
        summary.frames,
        summary.frames as f64 / f64::from(args.fps)
    );
    Ok(())
}

/// The keys a --config file may hold, each the long option of the same name.
const CONFIG_KEYS: &[&str] = &[
    "listen",
    "pipeline",
    "output",
    "host",
    "port",
    "device",
    "model",
    "voice",
    "fps",
    "lead_ms",
    "queue",
    "token",
    "sdp",
    "rtsp_listen",
    "on_stop",
];

/// The command line with the options of a `serve --config FILE` inserted before the
/// user's own (which, coming later, win). Other command lines come back as they are.
pub fn expand_config(args: Vec<std::ffi::OsString>) -> Result<Vec<std::ffi::OsString>, Failure> {
    if args.get(1).and_then(|a| a.to_str()) != Some("serve") {
        return Ok(args);
    }
    let Some(at) = args.iter().position(|a| a == "--config") else {
        return Ok(args);
    };
    let path = args
        .get(at + 1)
        .ok_or_else(|| Failure::input("--config needs a file"))?;
    let name = std::path::Path::new(path).display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input(format!("can't read {name}: {e}")))?;
    let table: toml::Table = toml::from_str(&text)
        .map_err(|e| Failure::input(format!("{name} is not valid TOML: {}", e.message())))?;
    let mut extra = Vec::new();
    for (key, value) in &table {
        if !CONFIG_KEYS.contains(&key.as_str()) {
            return Err(Failure::input(format!(
                "{name}: unknown option {key:?} (known: {})",
                CONFIG_KEYS.join(", ")
            )));
        }
        let value = match value {
            toml::Value::String(s) => s.clone(),
            toml::Value::Integer(i) => i.to_string(),
            other => {
                return Err(Failure::input(format!(
                    "{name}: {key} must be a string or a number, not {other}"
                )));
            }
        };
        extra.push(std::ffi::OsString::from(format!(
            "--{}",
            key.replace('_', "-")
        )));
        extra.push(value.into());
    }
    let mut out = args[..2].to_vec();
    out.extend(extra);
    out.extend(args[2..].iter().cloned());
    Ok(out)
}

/// SIGHUP: reads the --config file again and applies what can change while the stream
/// plays (the token); the rest takes a restart, which the log says.
fn reload_config(config: Option<&std::path::Path>, token: &std::sync::RwLock<Option<String>>) {
    let Some(path) = config else {
        tracing::warn!("SIGHUP: no --config file to reload");
        return;
    };
    let table = match std::fs::read_to_string(path)
        .map_err(|e| e.to_string())
        .and_then(|t| toml::from_str::<toml::Table>(&t).map_err(|e| e.message().to_owned()))
    {
        Ok(table) => table,
        Err(e) => {
            tracing::error!(
                "SIGHUP: can't reload {}: {e}; keeping the running settings",
                path.display()
            );
            return;
        }
    };
    let new = table
        .get("token")
        .and_then(|v| v.as_str())
        .map(str::to_owned);
    *token.write().unwrap_or_else(|e| e.into_inner()) = new;
    eprintln!(
        "miketalk: reloaded {} (the token; other options take a restart)",
        path.display()
    );
}
