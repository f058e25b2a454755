//! `miketalk serve`: the long-running talking face. A live pipeline plays from the start
//! (the face at rest, silence), and speaks whatever text arrives over HTTP or, with
//! `--stdin`, each line of standard input.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;
use clap::parser::{ArgMatches, ValueSource};
use gstreamer::prelude::*;
use serde::Deserialize;

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};

use super::say::{PipelineArgs, build, catch_signals, describe, face_and_speaker, on_signals};
use super::{Failure, VoiceArgs};
use crate::daemon::{self, Daemon, Refusal};
use miketalk_core::tts;

const FPS: std::ops::RangeInclusive<u64> = 1..=120;
const LEAD_MS: std::ops::RangeInclusive<u64> = 40..=5000;
const LEAD_DEFAULT_MS: u64 = 300;
/// WebRTC's lead: with 50 ms the browser decodes a request's first frame about 50 ms after
/// it entered the pipeline (`cargo bench --bench webrtc`), and no frame is late.
const LEAD_WEBRTC_MS: u64 = 50;
const QUEUE: std::ops::RangeInclusive<u64> = 1..=10_000;
const VIEWERS: std::ops::RangeInclusive<u64> = 1..=1000;

/// A whole number in `range`: the one check of `--fps`, `--lead-ms`, `--queue` and
/// `--max-viewers`, on the command line and in the --config file alike.
fn ranged(text: &str, range: &std::ops::RangeInclusive<u64>) -> Result<u64, String> {
    let v: u64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text} is not a whole number"))?;
    if !range.contains(&v) {
        return Err(format!(
            "{v} is outside {}..={}",
            range.start(),
            range.end()
        ));
    }
    Ok(v)
}

fn fps(text: &str) -> Result<u32, String> {
    ranged(text, &FPS).map(|v| v as u32)
}

fn lead_ms(text: &str) -> Result<u64, String> {
    ranged(text, &LEAD_MS)
}

fn queue(text: &str) -> Result<u64, String> {
    ranged(text, &QUEUE)
}

fn max_viewers(text: &str) -> Result<u64, String> {
    ranged(text, &VIEWERS)
}

/// A `--cors-origin`: scheme, host and port, as browsers send it in `Origin`.
fn origin(text: &str) -> Result<String, String> {
    let rest = text
        .strip_prefix("https://")
        .or_else(|| text.strip_prefix("http://"))
        .ok_or("an origin is http://HOST[:PORT] or https://HOST[:PORT]")?;
    if rest.is_empty() || rest.contains('/') || !rest.bytes().all(|b| b.is_ascii_graphic()) {
        return Err("an origin has no path: http://HOST[:PORT] or https://HOST[:PORT]".into());
    }
    Ok(text.to_owned())
}

/// An `--allowed-host`: a host name or address, with a port or not, as a Host header
/// names it.
fn allowed_host(text: &str) -> Result<String, String> {
    if text.is_empty() || text.contains(['/', '@']) || !text.bytes().all(|b| b.is_ascii_graphic()) {
        return Err("an allowed host is HOST or HOST:PORT, without a scheme or path".into());
    }
    Ok(text.to_owned())
}

#[derive(Debug, Args)]
#[command(
    after_help = "Options may also come from a TOML file given with --config (keys as the long \
    options, with underscores: listen, rtsp_listen, pipeline, output, host, port, device, sdp, model, \
    tts, voice, fps, coarticulation, blinks, head_motion, seed, lead_ms, queue, on_stop, whip_url, stun, \
    turn, ice_ip, ice_ports, max_viewers, cors_origin, allowed_host, token, whip_token); options on \
    the command line win. whip_token is the bearer token the whip pipeline gives its endpoint. \
    SIGHUP reloads the token from it. See systemd/miketalk.toml.\n\n\
    Without a token, a --listen address that is not loopback gets one generated at the first \
    start, kept (mode 0600) in the data folder ($MIKETALK_DATA, else $XDG_DATA_HOME/miketalk, \
    else ~/.local/share/miketalk) as daemon-token, named once, and used again on later starts.\n\n\
    POST /v1/say takes a text as Content-Type: application/json, a recording as \
    multipart/form-data. A POST from a web page is refused (403) unless the page is the \
    daemon's own or of a --cors-origin; a Host header that names neither the listen address, \
    localhost nor an --allowed-host is refused (421)."
)]
pub struct ServeArgs {
    /// A TOML file of options (see below); the only place for the bearer token.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Requests must carry `Authorization: Bearer TOKEN` (set it in the --config file).
    #[arg(long, hide = true, value_parser = Token::parse)]
    pub token: Option<Token>,
    /// The speech engine: festival, espeak-ng (its --voice a language: en-us, the default,
    /// fr, de, es and the rest of `miketalk voices --tts espeak-ng`) or flite (--voice kal,
    /// kal16, awb, rms or slt).
    #[arg(long, value_name = "NAME", default_value = "festival")]
    pub tts: String,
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
    #[arg(long, default_value_t = 25, value_parser = fps)]
    pub fps: u32,
    /// How the mouth moves between visemes: trajectory solves the smoothest path through
    /// every phone's target, sentence by sentence; dominance mixes neighbouring visemes by
    /// their pull; none reaches each in full, as the paper's morph does.
    #[arg(long, value_enum, default_value_t)]
    pub coarticulation: super::Coarticulation,
    #[command(flatten)]
    pub life: super::LifeArgs,
    /// The latency the live sources report, in milliseconds: how long the pipeline has to
    /// encode and send each frame after its time comes on the pipeline's clock. By default
    /// 300, and 50 for the whep and whip pipelines, whose one encoder takes a few
    /// milliseconds and whose viewers see every millisecond of it.
    #[arg(long, value_parser = lead_ms)]
    pub lead_ms: Option<u64>,
    /// On SIGTERM or Ctrl-C: cut what is being said, or finish saying it (and what is
    /// queued; systemd's TimeoutStopSec bounds the wait).
    #[arg(long, value_enum, default_value_t = OnStop::Cut)]
    pub on_stop: OnStop,
    /// How many texts may wait; beyond, requests are refused (HTTP 429).
    #[arg(long, default_value_t = 16, value_parser = queue)]
    pub queue: u64,
    /// The whep pipeline: how many WHEP viewers may watch at once; beyond, offers are
    /// refused (HTTP 503).
    #[arg(long, default_value_t = 64, value_parser = max_viewers)]
    pub max_viewers: u64,
    /// An origin (https://example.org) whose pages may post recordings (forms) to /v1/say
    /// and to /v1/interrupt, besides the daemon's own page, and use /v1/whep (which pages of
    /// any origin may use when none is given and a token guards it); may be repeated.
    #[arg(long, value_name = "ORIGIN", value_parser = origin)]
    pub cors_origin: Vec<String>,
    /// A host name (HOST, or HOST:PORT for that port only) the Host header of requests may
    /// name besides the listen address and localhost, as behind a proxy; may be repeated.
    /// Other names are refused (421), so that a page whose name was rebound to this
    /// address can't reach the API.
    #[arg(long, value_name = "HOST", value_parser = allowed_host)]
    pub allowed_host: Vec<String>,
    /// The bearer token the whip pipeline gives its endpoint (only from the --config file).
    #[arg(skip)]
    pub whip_token: Option<Token>,
    /// Whether the token came from the command line, which a reload leaves alone.
    #[arg(skip)]
    pub token_from_command_line: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OnStop {
    Cut,
    Finish,
}

pub fn run(args: ServeArgs) -> Result<(), Failure> {
    // A recording grows in place, so that whatever stops the daemon leaves a playable file.
    let (description, _) = describe(&args.out, true)?;
    let engine = tts::Engine::from_name(&args.tts).map_err(Failure::input)?;
    let (model, speaker, voice, format) =
        face_and_speaker(engine, args.model.as_deref(), &args.voice, args.fps)?;
    let model = Arc::new(model);
    eprintln!(
        "miketalk: the face {:?} ({}×{} at {} fps), the voice {voice}",
        model.name, model.width, model.height, args.fps
    );
    let pipeline = build(&args.out, &description)?;
    let sinks = pipeline.webrtc_sinks();
    let whip = sinks.iter().any(|s| s.name() == crate::webrtc::WHIP_SINK);
    if let Some(token) = &args.whip_token {
        sinks
            .iter()
            .for_each(|s| crate::webrtc::give_token(s, token.as_str()));
    }
    let whep = sinks
        .iter()
        .find(|s| s.name() == crate::webrtc::WHEP_SINK)
        .and_then(|sink| {
            let settings = crate::webrtc::whep::Settings {
                viewers: args.max_viewers as usize,
                ..Default::default()
            };
            crate::webrtc::whep::Whep::attach(sink, settings).map(Arc::new)
        });
    if whep.is_some() && args.stdin {
        return Err(Failure::input(
            "the whep pipeline serves its viewers on the control API: drop --stdin",
        ));
    }
    let server = if args.stdin {
        None
    } else {
        Some(daemon::http::bind(&args.listen).map_err(Failure::input)?)
    };
    // Taken now, so that one that comes while the daemon starts is heard once it runs.
    let signals = catch_signals(&[SIGTERM, SIGINT, SIGHUP])?;
    let settings = daemon::Settings {
        fps: args.fps,
        coarticulation: args.coarticulation.nick(),
        life: miketalk_core::life::Life {
            blinks: args.life.blinks == super::Switch::On,
            head_motion: args.life.head_motion,
            seed: args.life.seed,
            first_frame: 0,
        },
        lead: Duration::from_millis(args.lead_ms.unwrap_or(if sinks.is_empty() {
            LEAD_DEFAULT_MS
        } else {
            LEAD_WEBRTC_MS
        })),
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
    // Made (and those of killed daemons swept) before the API takes its first recording;
    // removed when `run` returns, however the daemon stops.
    let uploads = server
        .as_ref()
        .map(|_| daemon::upload::Folder::make())
        .transpose()
        .map_err(|e| Failure::runtime(format!("can't make a folder for recordings: {e}")))?;
    // A daemon others can reach is never left open for want of a token.
    let exposed = server
        .as_ref()
        .and_then(|s| s.address())
        .is_some_and(|a| !a.ip().is_loopback());
    let generated = match server.as_ref().and_then(|s| s.address()) {
        Some(address) if args.token.is_none() && !address.ip().is_loopback() => {
            Some(generated_token(address)?)
        }
        _ => None,
    };
    let daemon = Daemon::start(speaker, model, pipeline, settings);
    let token = Arc::new(std::sync::RwLock::new(
        args.token
            .as_ref()
            .map(|t| t.as_str().to_owned())
            .or_else(|| generated.clone()),
    ));
    // The signals, into a channel the main loop selects on.
    let (tx, heard) = crossbeam_channel::unbounded();
    let signals_handle = on_signals(signals, move |signal| {
        let _ = tx.send(signal);
    })?;
    let control = daemon.control.clone();
    // The control API's stop; standard input's lines, each taken once the last is queued.
    let (stop_http, http_stopped) = daemon::http::stop_channel();
    let (line_tx, lines) = crossbeam_channel::bounded::<String>(0);
    if let Some(server) = server {
        let listen = server
            .address()
            .map_or_else(|| args.listen.clone(), |a| a.to_string());
        eprintln!("miketalk: listening on http://{listen}");
        if whep.is_some() {
            eprintln!("miketalk: WHEP at http://{listen}/v1/whep; watch it at http://{listen}/");
        }
        let api = daemon::http::Api {
            control: control.clone(),
            voice,
            token: Arc::clone(&token),
            whep: whep.clone(),
            cors_origins: args.cors_origin.clone(),
            recordings: daemon::upload::Recordings::new(
                format.sample_rate,
                uploads
                    .as_ref()
                    .map(|f| f.path().to_owned())
                    .unwrap_or_default(),
            ),
            listen: server
                .address()
                .unwrap_or_else(|| std::net::SocketAddr::from(([127, 0, 0, 1], 0))),
            allowed_hosts: args.allowed_host.clone(),
        };
        std::thread::Builder::new()
            .name("http".into())
            .spawn(move || daemon::http::serve(server, api, http_stopped))
            .map_err(|e| Failure::runtime(format!("can't start the control API: {e}")))?;
        drop(line_tx);
    } else {
        std::thread::Builder::new()
            .name("stdin".into())
            .spawn(move || {
                for line in std::io::stdin().lock().lines() {
                    // Ends when the line can't be read, or the daemon takes no more.
                    let Ok(line) = line else { break };
                    if line_tx.send(line).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| Failure::runtime(format!("can't read standard input: {e}")))?;
    }
    let reload = || {
        reload_token(
            args.config.as_deref(),
            args.token_from_command_line,
            (generated.as_deref(), exposed),
            &token,
        )
    };
    // Standard input: the line waiting for room in the queue, and whether all is read.
    let mut waiting: Option<String> = None;
    let mut read = !args.stdin;
    let mut busy = false;
    // Whether a signal (or the end of standard input, all said) asked to stop.
    let mut asked = false;
    let never = crossbeam_channel::never();
    loop {
        if let Some(line) = waiting.take() {
            match control.say(line.as_str(), false) {
                Ok(_) | Err(Refusal::Empty) => {}
                Err(Refusal::Unavailable) => read = true,
                // Tried again when the requests next change (one is taken, or ends).
                Err(Refusal::QueueFull) => waiting = Some(line),
            }
        }
        let idle = control.idle();
        // Once all is said, what saying it took (a long recording, its timings) is given
        // back to the system, so that the idle daemon's size returns near its start.
        if busy && idle {
            daemon::trim();
        }
        busy = !idle;
        // All read and said (or failed: every request ends).
        if args.stdin && read && waiting.is_none() && idle {
            asked = true;
            break;
        }
        let next_line = if read || waiting.is_some() {
            &never
        } else {
            &lines
        };
        crossbeam_channel::select! {
            recv(heard) -> signal => match signal {
                Ok(SIGHUP) => reload(),
                _ => {
                    asked = true;
                    break;
                }
            },
            recv(daemon.events()) -> event => match event {
                Ok(daemon::Event::Changed) => {}
                _ => break,
            },
            recv(next_line) -> line => match line {
                Ok(line) => waiting = Some(line),
                Err(_) => read = true,
            },
        }
    }
    // The control API takes no more requests.
    let _ = stop_http.send(true);
    if asked {
        daemon::notify::notify(&[daemon::notify::State::Stopping]);
    }
    drop(lines);
    if asked && args.on_stop == OnStop::Finish {
        // Say what was already taken; a second signal cuts it.
        while daemon.is_running() && !daemon.control.idle() {
            crossbeam_channel::select! {
                recv(heard) -> signal => match signal {
                    Ok(SIGHUP) => reload(),
                    _ => break,
                },
                recv(daemon.events()) -> event => match event {
                    Ok(daemon::Event::Changed) => {}
                    _ => break,
                },
            }
        }
    }
    signals_handle.close();
    // Not asked to stop (no signal, input not all said): the stream ended by itself.
    let unasked = !asked;
    let summary = daemon.stop().map_err(|e| {
        let whip = match &e {
            crate::pipeline::Error::Element { element, message } => {
                crate::webrtc::whip_failure(element, message)
            }
            _ => None,
        };
        Failure::runtime(whip.unwrap_or_else(|| e.to_string()))
    })?;
    eprintln!(
        "miketalk: stopped after {} frames ({:.1} s)",
        summary.frames,
        summary.frames as f64 / f64::from(args.fps)
    );
    if unasked {
        // A non-zero exit, so that systemd restarts it (and, for WHIP, pushes again).
        if whip {
            let url = args.out.whip_url.as_deref().unwrap_or_default();
            return Err(Failure::runtime(format!(
                "the WHIP session with {url} ended (the endpoint closed it or stopped answering)"
            )));
        }
        return Err(Failure::runtime("the live stream ended by itself"));
    }
    Ok(())
}

/// A bearer token: printable ASCII without spaces, not empty. An empty or mistyped token
/// would silently change who may enter, so it is refused instead.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    pub fn parse(text: &str) -> Result<Token, String> {
        if text.is_empty() {
            return Err("the token is empty: remove it to serve without one".into());
        }
        if !text.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("the token must be printable ASCII without spaces".into());
        }
        Ok(Token(text.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(…)")
    }
}

impl<'de> Deserialize<'de> for Token {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Token, D::Error> {
        Token::parse(&String::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

/// A --config file: the long options of `serve`, typed, each optional. Every value is
/// checked while the file is read, by the parser that checks the same option on the command
/// line, so that a bad one is refused with its line.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    listen: Option<String>,
    rtsp_listen: Option<String>,
    pipeline: Option<String>,
    output: Option<PathBuf>,
    host: Option<String>,
    port: Option<u16>,
    device: Option<String>,
    sdp: Option<PathBuf>,
    model: Option<PathBuf>,
    tts: Option<String>,
    voice: Option<String>,
    #[serde(default, deserialize_with = "file::fps")]
    fps: Option<u32>,
    coarticulation: Option<super::Coarticulation>,
    blinks: Option<super::Switch>,
    #[serde(default, deserialize_with = "file::head_motion")]
    head_motion: Option<f32>,
    seed: Option<u64>,
    #[serde(default, deserialize_with = "file::lead_ms")]
    lead_ms: Option<u64>,
    #[serde(default, deserialize_with = "file::queue")]
    queue: Option<u64>,
    on_stop: Option<OnStop>,
    #[serde(default, deserialize_with = "file::whip_url")]
    whip_url: Option<String>,
    #[serde(default, deserialize_with = "file::stun")]
    stun: Option<String>,
    #[serde(default, deserialize_with = "file::turn")]
    turn: Option<Vec<String>>,
    #[serde(default, deserialize_with = "file::ice_ip")]
    ice_ip: Option<Vec<String>>,
    #[serde(default, deserialize_with = "file::ice_ports")]
    ice_ports: Option<(u16, u16)>,
    #[serde(default, deserialize_with = "file::max_viewers")]
    max_viewers: Option<u64>,
    #[serde(default, deserialize_with = "file::cors_origin")]
    cors_origin: Option<Vec<String>>,
    #[serde(default, deserialize_with = "file::allowed_host")]
    allowed_host: Option<Vec<String>>,
    token: Option<Token>,
    whip_token: Option<Token>,
}

/// The --config file's values read through the command line's parsers.
mod file {
    use serde::Deserialize;
    use serde::de::{Deserializer, Error};

    /// A value as the file writes it: text, or a number (whose text the parser reads).
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Text(String),
        Whole(i64),
        Real(f64),
    }

    fn read<T, E: Error>(
        key: &str,
        raw: Raw,
        parse: fn(&str) -> Result<T, String>,
    ) -> Result<T, E> {
        match raw {
            Raw::Text(text) => {
                parse(&text).map_err(|e| E::custom(format!("{key} = {text:?}: {e}")))
            }
            // A number's message starts with the number.
            Raw::Whole(n) => parse(&n.to_string()).map_err(|e| E::custom(format!("{key} = {e}"))),
            Raw::Real(x) => parse(&x.to_string()).map_err(|e| E::custom(format!("{key} = {e}"))),
        }
    }

    macro_rules! one {
        ($($name:ident: $parse:path => $t:ty;)*) => {$(
            pub fn $name<'de, D: Deserializer<'de>>(d: D) -> Result<Option<$t>, D::Error> {
                read(stringify!($name), Raw::deserialize(d)?, $parse).map(Some)
            }
        )*};
    }

    macro_rules! many {
        ($($name:ident: $parse:path;)*) => {$(
            pub fn $name<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<String>>, D::Error> {
                Vec::<Raw>::deserialize(d)?
                    .into_iter()
                    .map(|raw| read(stringify!($name), raw, $parse))
                    .collect::<Result<_, _>>()
                    .map(Some)
            }
        )*};
    }

    one! {
        fps: super::fps => u32;
        lead_ms: super::lead_ms => u64;
        queue: super::queue => u64;
        max_viewers: super::max_viewers => u64;
        head_motion: super::super::head_motion => f32;
        whip_url: super::super::say::whip_url => String;
        stun: super::super::say::stun_url => String;
        ice_ports: super::super::say::ice_ports => (u16, u16);
    }

    many! {
        turn: super::super::say::turn_url;
        ice_ip: super::super::say::ice_ip;
        cors_origin: super::origin;
        allowed_host: super::allowed_host;
    }
}

impl ConfigFile {
    pub fn load(path: &std::path::Path) -> Result<ConfigFile, String> {
        let name = path.display();
        // Regular and small: a FIFO or a device as the config would hang the start.
        let bytes = miketalk_core::input::read_limited(path, 1 << 20)
            .map_err(|e| format!("can't read {name}: {}", crate::cli::input::io_reason(&e)))?;
        let text = String::from_utf8(bytes).map_err(|_| format!("{name} is not UTF-8 text"))?;
        toml::from_str(&text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
            match line {
                Some(line) => format!("{name}, line {line}: {}", e.message().trim_end()),
                None => format!("{name}: {}", e.message().trim_end()),
            }
        })
    }
}

/// Resolves `serve`'s one configuration: each option the file gives and the command line
/// does not (`matches` says where each value came from) is set from the file, whose values
/// were checked as it was read. The rest of `serve` reads only the result.
pub fn apply_config(args: &mut ServeArgs, matches: &ArgMatches) -> Result<(), Failure> {
    let Some(path) = args.config.clone() else {
        args.token_from_command_line = args.token.is_some();
        return Ok(());
    };
    let file = ConfigFile::load(&path).map_err(Failure::input)?;
    let given = |id: &str| matches.value_source(id) == Some(ValueSource::CommandLine);
    macro_rules! fill {
        ($($value:expr => $target:expr, $id:literal;)*) => {$(
            if let Some(v) = $value
                && !given($id)
            {
                $target = v.into();
            }
        )*};
    }
    fill!(
        file.listen => args.listen, "listen";
        file.rtsp_listen => args.rtsp_listen, "rtsp_listen";
        file.pipeline => args.out.pipeline, "pipeline";
        file.output => args.out.output, "output";
        file.host => args.out.host, "host";
        file.port => args.out.port, "port";
        file.device => args.out.device, "device";
        file.sdp => args.out.sdp, "sdp";
        file.model => args.model, "model";
        file.tts => args.tts, "tts";
        file.voice => args.voice.voice, "voice";
        file.fps => args.fps, "fps";
        file.coarticulation => args.coarticulation, "coarticulation";
        file.blinks => args.life.blinks, "blinks";
        file.head_motion => args.life.head_motion, "head_motion";
        file.seed => args.life.seed, "seed";
        file.lead_ms => args.lead_ms, "lead_ms";
        file.queue => args.queue, "queue";
        file.on_stop => args.on_stop, "on_stop";
        file.stun => args.out.ice.stun, "stun";
        file.turn => args.out.ice.turn, "turn";
        file.ice_ip => args.out.ice.ice_ip, "ice_ip";
        file.max_viewers => args.max_viewers, "max_viewers";
        file.cors_origin => args.cors_origin, "cors_origin";
        file.allowed_host => args.allowed_host, "allowed_host";
    );
    if let Some(url) = file.whip_url
        && !given("whip_url")
    {
        args.out.whip_url = Some(url);
    }
    if let Some(ports) = file.ice_ports
        && !given("ice_ports")
    {
        args.out.ice.ice_ports = Some(ports);
    }
    args.whip_token = file.whip_token;
    args.token_from_command_line = given("token");
    if !args.token_from_command_line {
        args.token = file.token;
    }
    Ok(())
}

/// SIGHUP: reads the --config file again and applies what can change while the stream
/// plays (the token); the rest takes a restart, which the log says. A file that does not
/// parse, or whose token is not a valid one, changes nothing.
fn reload_token(
    config: Option<&std::path::Path>,
    from_command_line: bool,
    (generated, exposed): (Option<&str>, bool),
    token: &std::sync::RwLock<Option<String>>,
) {
    let Some(path) = config else {
        tracing::warn!("SIGHUP: no --config file to reload");
        return;
    };
    let file = match ConfigFile::load(path) {
        Ok(file) => file,
        Err(e) => {
            tracing::error!("SIGHUP: {e}; keeping the running settings");
            eprintln!("miketalk: SIGHUP: {e}; keeping the running settings");
            return;
        }
    };
    if from_command_line {
        eprintln!(
            "miketalk: reloaded {}: the token given on the command line stays",
            path.display()
        );
        return;
    }
    // A file without a token leaves the generated one, not none; and a daemon others can
    // reach keeps the one it runs with rather than be left open.
    let next = file
        .token
        .map(|t| t.as_str().to_owned())
        .or_else(|| generated.map(str::to_owned));
    if next.is_none() && exposed {
        eprintln!(
            "miketalk: reloaded {}: it has no token, and this daemon listens beyond loopback: \
             the running token stays",
            path.display()
        );
        return;
    }
    *token.write().unwrap_or_else(|e| e.into_inner()) = next;
    eprintln!(
        "miketalk: reloaded {} (the token; other options take a restart)",
        path.display()
    );
}

/// The token of a daemon that listens on `address`, not loopback, with none configured:
/// the one kept in [`miketalk_core::paths::daemon_token`], or a new one made and kept there
/// (mode 0600) and printed once, so that the operator can find it.
fn generated_token(address: std::net::SocketAddr) -> Result<String, Failure> {
    use std::io::{Read, Write};
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let path = miketalk_core::paths::daemon_token();
    let name = path.display();
    let fail = |e: std::io::Error| Failure::runtime(format!("can't keep a token in {name}: {e}"));
    if let Some(parent) = path.parent() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(parent)
            .map_err(fail)?;
    }
    let mut random = [0u8; 24];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut random))
        .map_err(fail)?;
    let made: String = random.iter().map(|b| format!("{b:02x}")).collect();
    // Written whole beside it, then linked into place: a kill or a full disk midway leaves
    // no empty token file for every later start to trip on, and the link refuses to
    // replace one another start made meanwhile.
    let parent = path.parent().unwrap_or(std::path::Path::new("."));
    let mut whole = tempfile::Builder::new()
        .prefix(".daemon-token-")
        .permissions(std::fs::Permissions::from_mode(0o600))
        .tempfile_in(parent)
        .map_err(fail)?;
    whole
        .write_all(format!("{made}\n").as_bytes())
        .and_then(|()| whole.as_file().sync_all())
        .map_err(fail)?;
    match std::fs::hard_link(whole.path(), &path) {
        Ok(()) => {
            // The token itself stays out of the log (the journal has readers of its own).
            eprintln!(
                "miketalk: {address} is not loopback and no token is configured: requests must \
                 carry Authorization: Bearer with the token generated and kept in {name}"
            );
            tracing::warn!("generated a token for {address}, kept in {name}");
            Ok(made)
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let meta = std::fs::symlink_metadata(&path).map_err(fail)?;
            // SAFETY: geteuid has no preconditions and can't fail.
            let me = unsafe { libc::geteuid() };
            if !meta.is_file() || meta.uid() != me || meta.mode() & 0o077 != 0 {
                return Err(Failure::runtime(format!(
                    "{name} must be a file of this user that only it can read (chmod 600 it)"
                )));
            }
            let text = miketalk_core::input::read_limited(&path, 1024).map_err(fail)?;
            let token = Token::parse(String::from_utf8_lossy(&text).trim())
                .map_err(|e| Failure::runtime(format!("{name}: {e}")))?;
            eprintln!(
                "miketalk: {address} is not loopback and no token is configured: requests must \
                 carry the token kept in {name}"
            );
            Ok(token.as_str().to_owned())
        }
        Err(e) => Err(fail(e)),
    }
}
