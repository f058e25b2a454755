//! The `miketalk` command line: argument definitions, input reading, and the mapping of
//! failures onto one-sentence messages and exit codes (2: bad usage or input, 1: runtime).

mod input;
mod model;
mod output;
mod phonemes;
mod say;
mod serve;
pub use serve::{ConfigFile, OnStop, ServeArgs, Token};
mod visemes;
mod visual;

use std::fmt;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use miketalk_core::festival::{self, Festival};

#[derive(Debug, Parser)]
#[command(
    name = "miketalk",
    version,
    about = "Text-to-audiovisual speech: a talking face reading text aloud (after MikeTalk, Ezzat & Poggio)",
    long_about = None,
    args_override_self = true
)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Speak TEXT with the talking face, or give a face to a recording (--audio): an MP4 file
    /// by default, or any pipeline.
    Say(say::SayArgs),
    /// Run the live talking face: a pipeline that keeps playing and speaks what it is sent.
    Serve(serve::ServeArgs),
    /// Print the phones (and words) Festival says TEXT with, with their start and end times.
    Phonemes(phonemes::PhonemesArgs),
    /// Print the viseme timeline of TEXT for animation tools (Rhubarb, Polly) or as TSV.
    Visemes(visemes::VisemesArgs),
    /// List the installed voices of a speech engine (Festival's by default), marking the
    /// default.
    Voices(VoicesArgs),
    /// Compute the optical flow from image A to image B (Middlebury .flo).
    Flow(visual::FlowArgs),
    /// Morph between two images, or two visemes of a model, at a given alpha.
    Morph(visual::MorphArgs),
    /// Build, inspect and draw face models.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Look at videos: numbered contact sheets of their frames.
    #[command(subcommand)]
    Video(VideoCommand),
}

#[derive(Debug, Subcommand)]
pub enum VideoCommand {
    /// Draw numbered frames of a video (every Nth) so a person can choose frames.
    Sheet {
        /// The video file (anything GStreamer decodes).
        video: PathBuf,
        /// Take every Nth frame.
        #[arg(long, default_value_t = 24, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
        every: usize,
        /// The first frame.
        #[arg(long, default_value_t = 0)]
        start: usize,
        /// How many frames.
        #[arg(long, default_value_t = 48, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=2000))]
        count: usize,
        /// Show only this part of each frame: X,Y,WIDTH,HEIGHT in pixels (the mouth, say).
        #[arg(long, value_name = "X,Y,W,H", value_parser = parse_region)]
        crop: Option<miketalk_core::flow::Rect>,
        /// Thumbnail size relative to the video (or the crop).
        #[arg(long, default_value_t = 0.5, value_parser = parse_scale)]
        scale: f32,
        /// Frames per row.
        #[arg(long, default_value_t = 8)]
        columns: usize,
        /// The PNG to write.
        #[arg(short, long, value_name = "SHEET.png")]
        output: PathBuf,
    },
}

/// Where the text comes from.
#[derive(Debug, Args)]
pub struct TextArgs {
    /// The text to speak; `-` reads standard input.
    #[arg(value_name = "TEXT", required_unless_present = "file")]
    pub text: Option<String>,
    /// Read the text from a file (UTF-8; `-` for standard input).
    #[arg(long, value_name = "PATH", conflicts_with = "text")]
    pub file: Option<PathBuf>,
}

/// How the mouth moves from viseme to viseme (`--coarticulation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coarticulation {
    /// The paper's: every viseme reached in full, a morph between two at a time.
    None,
    /// Dominance functions: up to three visemes mixed, short phones undershooting.
    Dominance,
    /// Lip trajectories solved per sentence: closures and open vowels reached, the
    /// tongue's consonants taking the shape of the vowels around them.
    #[default]
    Trajectory,
}

impl Coarticulation {
    /// The value of the elements' `coarticulation` property.
    pub fn nick(self) -> &'static str {
        match self {
            Coarticulation::None => "none",
            Coarticulation::Dominance => "dominance",
            Coarticulation::Trajectory => "trajectory",
        }
    }
}

/// On or off (`--blinks`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switch {
    #[default]
    On,
    Off,
}

/// How the face lives besides its mouth: blinks and head motion (`say` and `serve`).
#[derive(Debug, Clone, Args)]
pub struct LifeArgs {
    /// Whether the eyes blink, at a person's random intervals (with a model that has eye
    /// frames; the placeholder and franck do).
    #[arg(long, value_enum, default_value_t)]
    pub blinks: Switch,
    /// How much the head moves: 0 still, 1 as much as the real talker of the franck clip.
    #[arg(long, default_value_t = 1.0, value_name = "0..1", value_parser = head_motion)]
    pub head_motion: f32,
    /// The seed of the blinks and the head's motion: the same seed, the same face.
    #[arg(long, default_value_t = miketalk_core::life::DEFAULT_SEED)]
    pub seed: u64,
}

impl LifeArgs {
    /// Sets the source's `blinks`, `head-motion` and `seed`.
    pub fn set_on(&self, source: &gstreamer::Element) {
        use gstreamer::prelude::*;
        source.set_property("blinks", self.blinks == Switch::On);
        source.set_property("head-motion", f64::from(self.head_motion));
        source.set_property("seed", self.seed);
    }
}

/// A `--head-motion` from 0 to 1.
pub fn head_motion(text: &str) -> Result<f32, String> {
    let v: f32 = text
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!("{v} is outside 0..1"));
    }
    Ok(v)
}

#[derive(Debug, Args)]
pub struct VoiceArgs {
    /// The voice: Festival's (see `miketalk voices`), or with --tts another engine's (see
    /// `miketalk voices --tts NAME`).
    #[arg(long, value_name = "NAME", default_value = festival::DEFAULT_VOICE)]
    pub voice: String,
}

/// A failed command: what to tell the user, and the exit code.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub message: String,
}

impl Failure {
    pub fn input(message: impl fmt::Display) -> Failure {
        Failure {
            code: 2,
            message: message.to_string(),
        }
    }

    pub fn runtime(message: impl fmt::Display) -> Failure {
        Failure {
            code: 1,
            message: message.to_string(),
        }
    }

    /// A reader closed our output (`miketalk … | head`): not worth a message.
    pub fn is_broken_pipe(&self) -> bool {
        self.code == 0
    }
}

impl From<festival::Error> for Failure {
    fn from(e: festival::Error) -> Failure {
        if e.is_bad_input() {
            Failure::input(e)
        } else {
            Failure::runtime(e)
        }
    }
}

impl From<miketalk_core::tts::Error> for Failure {
    fn from(e: miketalk_core::tts::Error) -> Failure {
        if e.is_bad_input() {
            Failure::input(e)
        } else {
            Failure::runtime(e)
        }
    }
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Failure {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            Failure {
                code: 0,
                message: String::new(),
            }
        } else {
            Failure::runtime(format!("can't write the output: {e}"))
        }
    }
}

/// Parses a command line as clap does (printing help, version or a usage error and
/// exiting for those), with the options of `serve --config FILE` filled in from the file
/// wherever the command line does not give them.
pub fn parse(args: Vec<std::ffi::OsString>) -> Result<Cli, Failure> {
    use clap::{CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches_from(args);
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if let (Command::Serve(serve), Some(("serve", sub))) = (&mut cli.command, matches.subcommand())
    {
        serve::apply_config(serve, sub)?;
    }
    Ok(cli)
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Phonemes(args) => phonemes::run(args),
        Command::Say(args) => say::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Visemes(args) => visemes::run(args),
        Command::Voices(args) => voices(&args),
        Command::Flow(args) => visual::flow(args),
        Command::Morph(args) => visual::morph(args),
        Command::Model(cmd) => model::run(cmd),
        Command::Video(VideoCommand::Sheet {
            video,
            every,
            start,
            count,
            crop,
            scale,
            columns,
            output,
        }) => {
            output::check(&output)?;
            if !video.is_file() {
                return Err(Failure::input(format!(
                    "can't read {}: no such file",
                    video.display()
                )));
            }
            let layout = miketalk_core::video::SheetLayout {
                start,
                every,
                count,
                crop,
                scale,
                columns,
            };
            let sheet =
                miketalk_core::video::contact_sheet(&video, &layout).map_err(|e| match e {
                    miketalk_core::video::SheetError::Font(_) => Failure::runtime(e),
                    _ => Failure::input(e),
                })?;
            output::save_png(&sheet, &output)
        }
    }
}

/// `X,Y,W,H` (pixels) as a rectangle.
fn parse_region(text: &str) -> Result<miketalk_core::flow::Rect, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let numbers: Option<Vec<usize>> = parts.iter().map(|p| p.parse().ok()).collect();
    match numbers.as_deref() {
        Some(&[x, y, w, h])
            if (1..=1 << 15).contains(&w)
                && (1..=1 << 15).contains(&h)
                && x <= 1 << 15
                && y <= 1 << 15 =>
        {
            Ok(miketalk_core::flow::Rect {
                x0: x,
                y0: y,
                x1: x + w,
                y1: y + h,
            })
        }
        _ => Err(
            "expected X,Y,WIDTH,HEIGHT: four whole numbers up to 32768, the size above 0".into(),
        ),
    }
}

/// A thumbnail scale between 1/100 and 4.
fn parse_scale(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(s) if (0.01..=4.0).contains(&s) => Ok(s),
        _ => Err("expected a number from 0.01 to 4".into()),
    }
}

/// A bar of the text done, on stderr, drawn only when `show` and a person watches stderr.
fn text_progress(verb: &str, len: u64, show: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !show || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    let template =
        format!("{{spinner}} {verb} {{bytes}}/{{total_bytes}} of text [{{elapsed}}, {{eta}} left]");
    if let Ok(style) = indicatif::ProgressStyle::with_template(&template) {
        bar.set_style(style);
    }
    bar
}

fn start_festival(voice: &VoiceArgs) -> Result<Festival, Failure> {
    let settings = festival::Settings {
        voice: Some(voice.voice.clone()),
        ..Default::default()
    };
    Ok(Festival::start(settings)?)
}

#[derive(Debug, Args)]
pub struct VoicesArgs {
    /// The speech engine: festival, espeak-ng or flite.
    #[arg(long, value_name = "NAME", default_value = "festival")]
    pub tts: String,
}

fn voices(args: &VoicesArgs) -> Result<(), Failure> {
    use std::io::Write;
    let engine = miketalk_core::tts::Engine::from_name(&args.tts).map_err(Failure::input)?;
    match engine {
        miketalk_core::tts::Engine::EspeakNg => return espeak_voices(),
        miketalk_core::tts::Engine::Flite => return flite_voices(),
        miketalk_core::tts::Engine::Festival => {}
    }
    // Listing must work whichever voice is installed, so no particular one is asked for.
    let festival = Festival::start(festival::Settings::default())?;
    let mut out = std::io::stdout().lock();
    for voice in festival.voices() {
        let mark = if voice == festival::DEFAULT_VOICE {
            "  (default)"
        } else {
            ""
        };
        writeln!(out, "{voice}{mark}")?;
    }
    Ok(())
}

/// espeak-ng's voices: the language `--voice` takes, and the voice's name.
fn espeak_voices() -> Result<(), Failure> {
    use miketalk_core::tts::espeak;
    use std::io::Write;
    let voices = espeak::Engine::get()
        .map_err(miketalk_core::tts::Error::from)?
        .voices();
    let mut out = std::io::stdout().lock();
    for (language, name) in voices {
        let mark = if language == espeak::DEFAULT_VOICE {
            "  (default)"
        } else {
            ""
        };
        writeln!(out, "{language:<16}{name}{mark}")?;
    }
    Ok(())
}

/// Flite's voices that are installed, each tried.
fn flite_voices() -> Result<(), Failure> {
    use miketalk_core::tts::flite;
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    for voice in flite::VOICES {
        match flite::Flite::start(Some(voice)) {
            Ok(_) => {
                let mark = if *voice == flite::DEFAULT_VOICE {
                    "  (default)"
                } else {
                    ""
                };
                writeln!(out, "{voice}{mark}")?;
            }
            Err(e @ flite::Error::NotInstalled { .. }) => {
                return Err(miketalk_core::tts::Error::from(e).into());
            }
            Err(_) => {}
        }
    }
    Ok(())
}
