//! `miketalk visemes`: the viseme timeline of a text, as Rhubarb Lip Sync JSON, Amazon
//! Polly speech marks, or a TSV of the model's own visemes.

use std::io::{self, BufWriter, Write};
use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::model::{load_model, progress_bar};
use super::{Failure, TextArgs, VoiceArgs, input, start_festival};
use miketalk_core::lipsync::export::{self, Exporter};
use miketalk_core::phoneme::Phoneme;
use miketalk_core::tts::Speaker;

#[derive(Debug, Args)]
pub struct VisemesArgs {
    #[command(flatten)]
    pub text: TextArgs,
    #[command(flatten)]
    pub voice: VoiceArgs,
    /// rhubarb: Rhubarb Lip Sync JSON (mouth shapes A–H, X); polly: Amazon Polly viseme
    /// speech marks, one JSON object a line; tsv: the model's visemes.
    #[arg(long, value_enum, default_value_t = Format::Tsv)]
    pub format: Format,
    /// The model whose visemes the TSV names (default: the default model).
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Rhubarb,
    Polly,
    Tsv,
}

pub fn run(args: VisemesArgs) -> Result<(), Failure> {
    let text = input::read_text(&args.text)?;
    let shape: Box<dyn Fn(Phoneme) -> String> = match args.format {
        Format::Rhubarb => Box::new(|p| export::rhubarb_shape(p).to_owned()),
        Format::Polly => Box::new(|p| export::polly_viseme(p).to_owned()),
        Format::Tsv => {
            let model = load_model(
                args.model.as_deref(),
                &progress_bar("building the placeholder model"),
            )?;
            Box::new(move |p| match model.visemes_for(p) {
                (a, None) => model.visemes[a].name.clone(),
                (a, Some(b)) => format!("{}+{}", model.visemes[a].name, model.visemes[b].name),
            })
        }
    };
    let mut festival = start_festival(&args.voice)?;
    let mut speech = festival.speak(&text);
    let mut cues = Vec::new();
    for utterance in speech.by_ref() {
        export::append_cues(&mut cues, &utterance?, &shape);
    }
    if cues.is_empty() {
        return Err(Failure::input(
            "the text holds nothing Festival can speak (no letters or digits)",
        ));
    }
    let exporter: &dyn Exporter = match args.format {
        Format::Rhubarb => &export::Rhubarb,
        Format::Polly => &export::Polly,
        Format::Tsv => &export::Tsv,
    };
    let mut out = BufWriter::new(io::stdout().lock());
    exporter.write(&cues, speech.duration(), &mut out)?;
    out.flush()?;
    Ok(())
}
