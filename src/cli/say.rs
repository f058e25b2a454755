//! `miketalk say`: a text spoken by the talking face, through a pipeline template (an MP4
//! file by default) or any gst-launch description with a `miketalksrc` (or with
//! `appsrc name=video` and `appsrc name=audio`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use gstreamer::prelude::*;
use std::time::Instant;

use clap::Args;
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::{Handle as SignalsHandle, Signals};

use super::model::{load_model, progress_bar as build_progress};
use super::output::Output;
use super::{Failure, TextArgs, VoiceArgs, input, start_festival, text_progress};
use crate::pipeline::{self, Pipeline, template};
use miketalk_core::frame::Format;
use miketalk_core::tts;

#[derive(Debug, Args)]
pub struct SayArgs {
    /// The text to speak; `-` reads standard input. Not with --audio.
    #[arg(
        value_name = "TEXT",
        required_unless_present_any = ["file", "audio"],
        conflicts_with_all = ["audio", "recognize", "timings"]
    )]
    pub text: Option<String>,
    /// Read the text from a file (UTF-8; `-` for standard input). Not with --audio.
    #[arg(
        long,
        value_name = "PATH",
        conflicts_with_all = ["text", "audio", "recognize", "timings"]
    )]
    pub file: Option<PathBuf>,
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// The speech engine: festival, espeak-ng (a formant voice: robotic, fast, no Festival
    /// needed; its --voice is a language such as en-us, the default, or en-gb) or flite
    /// (Festival's kal voice in a library; --voice kal, kal16, awb, rms or slt).
    #[arg(
        long,
        value_name = "NAME",
        default_value = "festival",
        conflicts_with = "audio"
    )]
    pub tts: String,
    #[command(flatten)]
    pub voice: VoiceArgs,
    #[command(flatten)]
    pub out: PipelineArgs,
    /// The face model (default: the default model).
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// Frames per second.
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(1..=120))]
    pub fps: u32,
    /// How the mouth moves between visemes: trajectory solves the smoothest path through
    /// every phone's target, sentence by sentence; dominance mixes neighbouring visemes by
    /// their pull; none reaches each in full, as the paper's morph does.
    #[arg(long, value_enum, default_value_t)]
    pub coarticulation: super::Coarticulation,
    #[command(flatten)]
    pub life: super::LifeArgs,
}

/// A recording to give a face, instead of a text.
#[derive(Debug, Args)]
pub struct RecordingArgs {
    /// A recording (wav, mp3, ogg, m4a: any audio GStreamer decodes) to give a face instead
    /// of a text. Its audio goes into the output as it is; Festival does not run (so no
    /// --voice).
    #[arg(long, value_name = "FILE", conflicts_with = "voice")]
    pub audio: Option<PathBuf>,
    /// The recording's phones or visemes with their times: a Praat TextGrid, an HTK or
    /// Festival .lab, Polly speech marks, Azure viseme events, Rhubarb's TSV or JSON, or a
    /// TSV of start, end, phone. Without it the jaw follows the voice's loudness alone
    /// (closed in silence, opening as it grows louder; no consonant shapes, no rounding).
    #[arg(long, value_name = "FILE", requires = "audio")]
    pub timings: Option<PathBuf>,
    /// The timing file's format: textgrid, lab, polly, azure, rhubarb or tsv (default:
    /// told by its name and content).
    #[arg(long, value_name = "NAME", requires = "timings")]
    pub timings_format: Option<String>,
    /// The timing file's phone set: arpabet, radio, mrpa, sampa, x-sampa or ipa (default:
    /// the set that knows the most of its labels).
    #[arg(long, value_name = "NAME", requires = "timings")]
    pub phone_set: Option<String>,
    /// Recognize the recording's phones (US English) instead of reading a timing file: the
    /// lips close for m, b and p and round for oo, w and o, where loudness alone only moves
    /// the jaw. Needs pocketsphinx, which scripts/setup.sh --recognizer installs; noise and other
    /// languages make it guess worse, and it does not know the words.
    #[arg(long, requires = "audio", conflicts_with = "timings")]
    pub recognize: bool,
}

impl RecordingArgs {
    /// The recording at `--audio` made ready with its timings, each warning printed once
    /// as `warning: FILE: …`; bad input is one sentence and exit 2.
    pub fn voiced(
        &self,
        audio: &std::path::Path,
    ) -> Result<miketalk_core::recording::Voiced, Failure> {
        if self.recognize {
            return miketalk_core::recognize::voiced(audio).map_err(|e| {
                if e.is_bad_input() {
                    Failure::input(e)
                } else {
                    Failure::runtime(e)
                }
            });
        }
        let format = self
            .timings_format
            .as_deref()
            .map(miketalk_core::timings::Format::from_name)
            .transpose()
            .map_err(Failure::input)?;
        let set = self
            .phone_set
            .as_deref()
            .map(miketalk_core::phoneme::PhoneSet::named)
            .transpose()
            .map_err(Failure::input)?;
        let voiced = miketalk_core::recording::voiced(audio, self.timings.as_deref(), format, set)
            .map_err(Failure::input)?;
        let mut shown = std::collections::BTreeSet::new();
        for (file, warning) in &voiced.warnings {
            if shown.insert((file, warning)) {
                eprintln!("warning: {file}: {warning}");
            }
        }
        Ok(voiced)
    }
}

/// Where the stream goes: a pipeline template with its values, or a description.
#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// The file to write, for pipelines that write one (mp4). It appears once complete.
    #[arg(short, long, value_name = "OUT.mp4")]
    pub output: Option<PathBuf>,
    /// A template from pipelines/: mp4, rtp, preview, fakesink, whip; for serve also rtsp,
    /// record, v4l2loopback and whep; or one of your own.
    #[arg(long, default_value = "mp4", value_name = "NAME")]
    pub pipeline: String,
    /// Any gst-launch description with a `miketalksrc` (its text, voice, model and fps
    /// are set from these options), or with `appsrc name=video` (RGB) and
    /// `appsrc name=audio` (S16LE mono), instead of a template.
    #[arg(long, value_name = "DESCRIPTION", conflicts_with = "pipeline")]
    pub pipeline_string: Option<String>,
    /// Where the rtp pipeline sends to.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// The rtp pipeline's video port; audio goes to the port two above.
    #[arg(long, default_value_t = 5004)]
    pub port: u16,
    /// The v4l2loopback pipeline's device.
    #[arg(long, value_name = "DEVICE", default_value = "/dev/video10")]
    pub device: String,
    /// Where to write the rtp pipeline's SDP file.
    #[arg(long, value_name = "FILE", default_value = "miketalk.sdp")]
    pub sdp: PathBuf,
    /// The WHIP endpoint the whip pipeline pushes to (http:// or https://).
    #[arg(long, value_name = "URL", value_parser = whip_url)]
    pub whip_url: Option<String>,
    #[command(flatten)]
    pub ice: IceArgs,
}

/// Where WebRTC (the whep and whip pipelines) finds its ICE candidates. By default only
/// loopback, and no server is asked: nothing leaves the machine.
#[derive(Debug, Clone, Args)]
pub struct IceArgs {
    /// WebRTC: a STUN server, for the address a NAT maps this machine to
    /// (stun://HOST:PORT). None by default.
    #[arg(long, value_name = "URL", value_parser = stun_url)]
    pub stun: Option<String>,
    /// WebRTC: a TURN server to relay through where no direct path exists
    /// (turn://USER:PASSWORD@HOST:PORT, or turns://); may be repeated.
    #[arg(long, value_name = "URL", value_parser = turn_url)]
    pub turn: Vec<String>,
    /// WebRTC: an address of this machine that ICE offers candidates on; may be repeated;
    /// `any` for every address it has.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1", value_parser = ice_ip)]
    pub ice_ip: Vec<String>,
    /// WebRTC: the UDP ports ICE may take, MIN-MAX (a firewall's opening). Any by default.
    #[arg(long, value_name = "MIN-MAX", value_parser = ice_ports)]
    pub ice_ports: Option<(u16, u16)>,
}

impl IceArgs {
    pub fn ice(&self) -> crate::webrtc::Ice {
        crate::webrtc::Ice {
            addresses: if self.ice_ip.iter().any(|a| a == "any") {
                Vec::new()
            } else {
                self.ice_ip.clone()
            },
            stun: self.stun.clone(),
            turn: self.turn.clone(),
            ports: self.ice_ports,
        }
    }
}

/// A `--whip-url`: an http or https URL.
pub fn whip_url(text: &str) -> Result<String, String> {
    let rest = text
        .strip_prefix("https://")
        .or_else(|| text.strip_prefix("http://"))
        .ok_or("a WHIP endpoint is an http:// or https:// URL")?;
    if rest.is_empty() || rest.starts_with('/') || text.chars().any(|c| c.is_whitespace()) {
        return Err("the URL has no host".into());
    }
    Ok(text.to_owned())
}

fn server_url(text: &str, schemes: &[&str]) -> Result<String, String> {
    let ok = schemes.iter().any(|s| {
        text.strip_prefix(s)
            .and_then(|r| r.strip_prefix("://"))
            .is_some_and(|r| !r.is_empty())
    });
    if !ok || text.chars().any(|c| c.is_whitespace()) {
        return Err(format!("expected {}://HOST:PORT", schemes.join(":// or ")));
    }
    Ok(text.to_owned())
}

/// A `--stun` server.
pub fn stun_url(text: &str) -> Result<String, String> {
    server_url(text, &["stun", "stuns"])
}

/// A `--turn` server.
pub fn turn_url(text: &str) -> Result<String, String> {
    server_url(text, &["turn", "turns"])
}

/// An `--ice-ip`: an IP address, or `any`.
pub fn ice_ip(text: &str) -> Result<String, String> {
    if text == "any" || text.parse::<std::net::IpAddr>().is_ok() {
        Ok(text.to_owned())
    } else {
        Err("expected an IP address of this machine, or any".into())
    }
}

/// `--ice-ports MIN-MAX`.
pub fn ice_ports(text: &str) -> Result<(u16, u16), String> {
    let bad = || "expected MIN-MAX, two UDP ports with MIN <= MAX".to_owned();
    let (a, b) = text.split_once('-').ok_or_else(bad)?;
    let (min, max): (u16, u16) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if min == 0 || min > max {
        return Err(bad());
    }
    Ok((min, max))
}

/// The description of `args` with its placeholders filled, and the output file it
/// writes (if it has `{output}`), checked before any work. With `direct`, the file is
/// written in place as it grows (a recording) rather than renamed into place at the end.
pub fn describe(args: &PipelineArgs, direct: bool) -> Result<(String, Option<Output>), Failure> {
    let raw = match &args.pipeline_string {
        Some(s) => s.clone(),
        None => template::load(&args.pipeline).map_err(Failure::input)?,
    };
    let mut values = BTreeMap::new();
    let output = if template::placeholders(&raw).iter().any(|p| p == "output") {
        let target = args.output.as_deref().ok_or_else(|| {
            Failure::input(format!(
                "the {} pipeline writes a file: give it with -o",
                args.pipeline
            ))
        })?;
        if direct {
            super::output::check(target)?;
            values.insert("output", target.display().to_string());
            None
        } else {
            let out = Output::create(target)?;
            values.insert("output", out.path().display().to_string());
            Some(out)
        }
    } else {
        None
    };
    if !args
        .host
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || ".:-".contains(c))
        || args.host.is_empty()
    {
        return Err(Failure::input(format!(
            "{:?} is not a host name or address",
            args.host
        )));
    }
    let audio_port = args
        .port
        .checked_add(2)
        .ok_or_else(|| Failure::input("the port must leave room for audio two above it"))?;
    values.insert("host", args.host.clone());
    values.insert("port", args.port.to_string());
    values.insert("audio_port", audio_port.to_string());
    values.insert("device", args.device.clone());
    if let Some(url) = &args.whip_url {
        values.insert("whip_url", url.clone());
    } else if template::placeholders(&raw).iter().any(|p| p == "whip_url") {
        return Err(Failure::input(
            "the whip pipeline pushes to a WHIP endpoint: give it with --whip-url URL",
        ));
    }
    Ok((
        template::render(&raw, &values).map_err(Failure::input)?,
        output,
    ))
}

/// Builds the pipeline of `description`; for the rtp template, writes the SDP file that
/// describes its streams.
pub fn build(args: &PipelineArgs, description: &str) -> Result<Pipeline, Failure> {
    let pipeline = Pipeline::new(description).map_err(|e| match e {
        pipeline::Error::Parse(_) | pipeline::Error::NoSource(_) | pipeline::Error::Template(_) => {
            Failure::input(e)
        }
        _ => Failure::runtime(e),
    })?;
    let ice = args.ice.ice();
    for sink in pipeline.webrtc_sinks() {
        ice.apply(&sink);
    }
    if args.pipeline_string.is_none() && args.pipeline == "rtp" {
        let audio_port = args.port + 2;
        std::fs::write(&args.sdp, pipeline::sdp(&args.host, args.port, audio_port))
            .map_err(|e| Failure::runtime(format!("can't write {}: {e}", args.sdp.display())))?;
        eprintln!(
            "streaming to {}:{} (video) and {audio_port} (audio); open {}",
            args.host,
            args.port,
            args.sdp.display()
        );
    }
    Ok(pipeline)
}

/// What `say` gives a face: a text, or a recording made ready with its phones.
enum Said {
    Text(String),
    Recording(miketalk_core::recording::Voiced),
}

/// The model, a started Festival, and the media format they make at `fps`.
pub fn face_and_voice(
    model: Option<&std::path::Path>,
    voice: &VoiceArgs,
    fps: u32,
) -> Result<
    (
        miketalk_core::model::FaceModel,
        miketalk_core::festival::Festival,
        Format,
    ),
    Failure,
> {
    let model = load_model(model, &build_progress("building the placeholder model"))?;
    let mut festival = start_festival(voice)?;
    let format = Format {
        width: model.width,
        height: model.height,
        fps,
        sample_rate: festival.sample_rate()?,
    };
    Ok((model, festival, format))
}

/// The face (`model`, or the default) and a started speech engine for `serve`: the
/// engine, its voice's name and the streams' format at `fps`.
pub fn face_and_speaker(
    engine: tts::Engine,
    model: Option<&std::path::Path>,
    voice: &VoiceArgs,
    fps: u32,
) -> Result<
    (
        miketalk_core::model::FaceModel,
        Box<dyn tts::Speaker>,
        String,
        Format,
    ),
    Failure,
> {
    if engine == tts::Engine::Festival {
        let (model, festival, format) = face_and_voice(model, voice, fps)?;
        let name = festival.voice().to_owned();
        return Ok((model, Box::new(festival), name, format));
    }
    // Festival's default voice is what --voice says when it is not given.
    let asked = &voice.voice;
    let asked = (asked != miketalk_core::festival::DEFAULT_VOICE).then_some(asked.as_str());
    let mut speaker = engine.start(asked)?;
    let model = load_model(model, &build_progress("building the placeholder model"))?;
    let format = Format {
        width: model.width,
        height: model.height,
        fps,
        sample_rate: speaker.sample_rate()?,
    };
    let name = asked.unwrap_or(engine.default_voice()).to_owned();
    Ok((model, speaker, name, format))
}

/// Takes `signals` from the process (their default actions are replaced): they wait in
/// the returned iterator, from now on, until it is read.
pub fn catch_signals(signals: &[std::ffi::c_int]) -> Result<Signals, Failure> {
    Signals::new(signals).map_err(|e| Failure::runtime(format!("can't handle signals: {e}")))
}

/// Calls `heard` with each of `signals` (caught before, so that one that came meanwhile is
/// heard at once), on a thread of its own, which ends when the returned handle is closed.
pub fn on_signals(
    mut signals: Signals,
    mut heard: impl FnMut(std::ffi::c_int) + Send + 'static,
) -> Result<SignalsHandle, Failure> {
    let handle = signals.handle();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || signals.forever().for_each(&mut heard))
        .map_err(|e| Failure::runtime(format!("can't handle signals: {e}")))?;
    Ok(handle)
}

pub fn run(args: SayArgs) -> Result<(), Failure> {
    // First of all, so that a signal at any point ends the run the same way: nothing
    // left half-written.
    let signals = catch_signals(&[SIGINT, SIGTERM])?;
    let engine = tts::Engine::from_name(&args.tts).map_err(Failure::input)?;
    // A recording is read and checked before any output is made, as a text is.
    let speech = match &args.recording.audio {
        Some(audio) => Said::Recording(args.recording.voiced(audio)?),
        None => {
            let text = input::read_text(&TextArgs {
                text: args.text.clone(),
                file: args.file.clone(),
            })?;
            input::require_speakable(&text)?;
            Said::Text(text)
        }
    };
    let (description, output) = describe(&args.out, false)?;
    if let (None, Some(target)) = (&output, &args.out.output) {
        let pipeline = match args.out.pipeline_string {
            Some(_) => "the --pipeline-string".to_owned(),
            None => format!("the {} pipeline", args.out.pipeline),
        };
        return Err(Failure::input(format!(
            "-o {} would be ignored: {pipeline} writes no file there (a pipeline writes -o where it has {{output}}, as in filesink location={{output}})",
            target.display()
        )));
    }
    let (pipeline, bar) = match speech {
        Said::Text(text) if engine == tts::Engine::Festival => {
            let (model, festival, format) =
                face_and_voice(args.model.as_deref(), &args.voice, args.fps)?;
            let pipeline = build(&args.out, &description)?;
            pipeline.source().set_property("text", &text);
            pipeline
                .source()
                .provide(std::sync::Arc::new(model), festival);
            let bar = text_progress("rendering", text.len() as u64, output.is_some());
            (pipeline, (bar, format.fps))
        }
        Said::Text(text) => {
            // Festival's default voice is what --voice says when it is not given.
            let voice = &args.voice.voice;
            let voice = (voice != miketalk_core::festival::DEFAULT_VOICE).then_some(voice.as_str());
            let speaker = engine.start(voice)?;
            let model = load_model(
                args.model.as_deref(),
                &build_progress("building the placeholder model"),
            )?;
            let pipeline = build(&args.out, &description)?;
            pipeline.source().set_property("text", &text);
            pipeline
                .source()
                .provide_speaker(std::sync::Arc::new(model), speaker);
            let bar = text_progress("rendering", text.len() as u64, output.is_some());
            (pipeline, (bar, args.fps))
        }
        Said::Recording(voiced) => {
            let model = load_model(
                args.model.as_deref(),
                &build_progress("building the placeholder model"),
            )?;
            let pipeline = build(&args.out, &description)?;
            pipeline
                .source()
                .provide_recording(std::sync::Arc::new(model), voiced.utterance);
            // Progress is told in bytes of text: a recording has none.
            let bar = text_progress("rendering", 0, false);
            (pipeline, (bar, args.fps))
        }
    };
    let (bar, fps) = bar;
    let source = pipeline.source();
    source.set_property("fps", fps);
    source.set_property_from_str("coarticulation", args.coarticulation.nick());
    args.life.set_on(source.upcast_ref());
    let started = Instant::now();
    let stopper = pipeline.stopper();
    let signals = on_signals(signals, move |_| stopper.stop())?;
    let played = pipeline.run(&|done, _| bar.set_position(done));
    signals.close();
    bar.finish_and_clear();
    let summary = played.map_err(|e| match e {
        pipeline::Error::Input(_) => Failure::input(e),
        _ => Failure::runtime(e),
    })?;
    if summary.frames == 0 {
        return Err(Failure::runtime(
            "stopped before the first frame: nothing written",
        ));
    }
    let seconds = summary.frames as f64 / f64::from(fps);
    if let Some(out) = output {
        let name = args
            .out
            .output
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        out.commit()?;
        let note = if summary.stopped {
            " (stopped early)"
        } else {
            ""
        };
        eprintln!(
            "wrote {name}: {seconds:.2} s, {} frames at {} fps{note}, in {:.2} s",
            summary.frames,
            fps,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
