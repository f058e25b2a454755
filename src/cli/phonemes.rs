//! `miketalk phonemes`: the phones and words a speech engine (Festival by default) speaks
//! a text with, as TSV or JSON, and optionally its audio as a WAV file.

use std::io::{self, BufWriter, IsTerminal, Seek, Write};
use std::path::{Path, PathBuf};

use super::output::Output;

use clap::{Args, ValueEnum};
use serde_json::json;

use super::{Failure, TextArgs, VoiceArgs, input, start_festival, text_progress};
use miketalk_core::speech::Utterance;
use miketalk_core::tts::{self, Speaker};

#[derive(Debug, Args)]
pub struct PhonemesArgs {
    #[command(flatten)]
    pub text: TextArgs,
    /// The speech engine: festival, espeak-ng or flite (see `say --tts`).
    #[arg(long, value_name = "NAME", default_value = "festival")]
    pub tts: String,
    #[command(flatten)]
    pub voice: VoiceArgs,
    /// Output format: tsv (a phone a line, with its word) or json (one object with
    /// `phones` and `words` arrays).
    #[arg(long, value_enum, default_value_t = Format::Tsv)]
    pub format: Format,
    /// Also write the synthesized audio to this WAV file.
    #[arg(long, value_name = "OUT.wav")]
    pub wav: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Tsv,
    Json,
}

pub fn run(args: PhonemesArgs) -> Result<(), Failure> {
    let engine = tts::Engine::from_name(&args.tts).map_err(Failure::input)?;
    let text = input::read_text(&args.text)?;
    let mut wav = args.wav.as_deref().map(WavOut::create).transpose()?;
    let (mut speaker, voice, phone_set) = start(engine, &args.voice)?;
    let mut out = BufWriter::new(io::stdout().lock());
    let mut export: Box<dyn Export> = match args.format {
        Format::Tsv => Box::new(Tsv),
        Format::Json => Box::new(Json::new()?),
    };
    // Only where a person watches stderr and the phones are not scrolling past on it.
    let progress = text_progress(
        "synthesizing",
        text.len() as u64,
        !io::stdout().is_terminal(),
    );
    let mut speech = tts::Speech::new(speaker.as_mut(), &text);
    let mut started = false;
    while let Some(utterance) = speech.next() {
        let utterance = utterance?;
        if !started {
            export.begin(&mut out, &voice, phone_set, utterance.sample_rate)?;
            started = true;
        }
        export.utterance(&mut out, &utterance)?;
        if let Some(wav) = wav.as_mut() {
            wav.write(&utterance)?;
        }
        progress.set_position(speech.consumed() as u64);
    }
    progress.finish_and_clear();
    if !started {
        return Err(Failure::input(
            "the text holds nothing Festival can speak (no letters or digits)",
        ));
    }
    export.finish(&mut out, speech.duration())?;
    out.flush()?;
    if let Some(wav) = wav {
        wav.finish()?;
    }
    Ok(())
}

/// The engine started with `--voice` (its own default where Festival's is given), its
/// voice's name and the phone set it names phones in.
fn start(
    engine: tts::Engine,
    voice: &VoiceArgs,
) -> Result<(Box<dyn Speaker>, String, &'static str), Failure> {
    if engine == tts::Engine::Festival {
        let festival = start_festival(voice)?;
        let (name, set) = (festival.voice().to_owned(), festival.phone_set().name());
        return Ok((Box::new(festival), name, set));
    }
    let given = &voice.voice;
    let given = (given != miketalk_core::festival::DEFAULT_VOICE).then_some(given.as_str());
    let speaker = engine.start(given)?;
    let set = match engine {
        tts::Engine::Flite => miketalk_core::phoneme::PhoneSet::Radio.name(),
        _ => miketalk_core::phoneme::PhoneSet::Ipa.name(),
    };
    Ok((
        speaker,
        given.unwrap_or(engine.default_voice()).to_owned(),
        set,
    ))
}

/// Times in the output are rounded to the microsecond, as Festival prints them.
fn round(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

/// One output format of the phone timeline.
trait Export {
    fn begin(
        &mut self,
        out: &mut dyn Write,
        voice: &str,
        phone_set: &str,
        sample_rate: u32,
    ) -> io::Result<()>;
    fn utterance(&mut self, out: &mut dyn Write, u: &Utterance) -> io::Result<()>;
    fn finish(&mut self, out: &mut dyn Write, duration: f64) -> io::Result<()>;
}

/// A phone a line, tab-separated, with the word it belongs to (empty for pauses).
struct Tsv;

impl Export for Tsv {
    fn begin(&mut self, out: &mut dyn Write, _: &str, _: &str, _: u32) -> io::Result<()> {
        writeln!(out, "start\tend\tphone\tlabel\tword")
    }

    fn utterance(&mut self, out: &mut dyn Write, u: &Utterance) -> io::Result<()> {
        let offset = u.start();
        let mut words = u.words.iter().peekable();
        for p in &u.phones {
            let mid = (p.start + p.end) / 2.0;
            while words.peek().is_some_and(|w| w.end < mid) {
                words.next();
            }
            let word = words
                .peek()
                .filter(|w| w.start <= mid)
                .map_or("", |w| w.text.as_str());
            writeln!(
                out,
                "{:.3}\t{:.3}\t{}\t{}\t{}",
                offset + p.start,
                offset + p.end,
                p.name,
                p.phoneme.label(),
                word
            )?;
        }
        Ok(())
    }

    fn finish(&mut self, _: &mut dyn Write, _: f64) -> io::Result<()> {
        Ok(())
    }
}

#[derive(serde::Serialize)]
struct JsonPhone<'a> {
    phone: &'a str,
    label: &'static str,
    start: f64,
    end: f64,
}

#[derive(serde::Serialize)]
struct JsonWord<'a> {
    word: &'a str,
    start: f64,
    end: f64,
}

/// One JSON object. Phones are written as they come; words wait in a spooled temporary
/// file (in memory up to a limit, then on disk), so memory stays bounded for any text.
struct Json {
    phones: usize,
    words: usize,
    spool: tempfile::SpooledTempFile,
}

impl Json {
    fn new() -> io::Result<Json> {
        Ok(Json {
            phones: 0,
            words: 0,
            spool: tempfile::spooled_tempfile(1 << 20),
        })
    }
}

impl Export for Json {
    fn begin(
        &mut self,
        out: &mut dyn Write,
        voice: &str,
        phone_set: &str,
        sample_rate: u32,
    ) -> io::Result<()> {
        write!(
            out,
            "{{\"voice\":{},\"phone_set\":{},\"sample_rate\":{sample_rate},\"phones\":[",
            json!(voice),
            json!(phone_set)
        )
    }

    fn utterance(&mut self, out: &mut dyn Write, u: &Utterance) -> io::Result<()> {
        let offset = u.start();
        for p in &u.phones {
            let sep = if self.phones == 0 { "" } else { "," };
            let phone = JsonPhone {
                phone: &p.name,
                label: p.phoneme.label(),
                start: round(offset + p.start),
                end: round(offset + p.end),
            };
            write!(out, "{sep}{}", serde_json::to_string(&phone)?)?;
            self.phones += 1;
        }
        for w in &u.words {
            let sep = if self.words == 0 { "" } else { "," };
            let word = JsonWord {
                word: &w.text,
                start: round(offset + w.start),
                end: round(offset + w.end),
            };
            write!(self.spool, "{sep}{}", serde_json::to_string(&word)?)?;
            self.words += 1;
        }
        Ok(())
    }

    fn finish(&mut self, out: &mut dyn Write, duration: f64) -> io::Result<()> {
        write!(out, "],\"words\":[")?;
        self.spool.rewind()?;
        io::copy(&mut self.spool, out)?;
        writeln!(out, "],\"duration\":{}}}", round(duration))
    }
}

/// The WAV file, written through an [`Output`] and opened once the sample rate is known.
struct WavOut {
    out: Output,
    writer: Option<hound::WavWriter<BufWriter<std::fs::File>>>,
}

impl WavOut {
    fn create(target: &Path) -> Result<WavOut, Failure> {
        Ok(WavOut {
            out: Output::create(target)?,
            writer: None,
        })
    }

    fn write(&mut self, u: &Utterance) -> Result<(), Failure> {
        if self.writer.is_none() {
            let spec = hound::WavSpec {
                channels: 1,
                sample_rate: u.sample_rate,
                bits_per_sample: 16,
                sample_format: hound::SampleFormat::Int,
            };
            let file = self.out.file().try_clone()?;
            self.writer = Some(
                hound::WavWriter::new(BufWriter::new(file), spec).map_err(|e| self.out.error(e))?,
            );
        }
        let Some(writer) = self.writer.as_mut() else {
            unreachable!("opened above")
        };
        let mut samples = writer.get_i16_writer(u.samples.len() as u32);
        for &s in &u.samples {
            samples.write_sample(s);
        }
        samples.flush().map_err(|e| self.out.error(e))
    }

    fn finish(self) -> Result<(), Failure> {
        if let Some(writer) = self.writer {
            writer.finalize().map_err(|e| self.out.error(e))?;
        }
        self.out.commit()
    }
}
