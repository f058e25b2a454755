//! `miketalk model …`: draw the placeholder, build a model from a manifest, describe one,
//! and draw its contact sheet.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Subcommand;

use super::Failure;
use super::output::save_png;
use crate::model::{self, FaceModel, placeholder::Recipe};

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Draw the viseme images of a placeholder recipe (models/placeholder/recipe.toml)
    /// and the manifest that `model build` takes.
    Draw {
        /// The recipe (default: the built-in placeholder recipe).
        recipe: Option<PathBuf>,
        /// The folder for the images and manifest.toml.
        #[arg(short, long, value_name = "DIR")]
        output: PathBuf,
    },
    /// Build a model: load the visemes of MANIFEST and compute the flows of every ordered
    /// pair, in parallel.
    Build {
        /// The manifest (TOML) naming each viseme's image and phonemes.
        manifest: PathBuf,
        /// The model file to write.
        #[arg(short, long, value_name = "MODEL")]
        output: PathBuf,
    },
    /// Describe a model: name, visemes and their phonemes, size, resolution (no MODEL:
    /// the default model).
    Info { model: Option<PathBuf> },
    /// Draw a labelled contact sheet of a model's visemes.
    Sheet {
        /// The model (default: the default model).
        model: Option<PathBuf>,
        #[arg(short, long, value_name = "SHEET.png")]
        output: PathBuf,
        /// Visemes per row.
        #[arg(long, default_value_t = 4)]
        columns: usize,
    },
}

impl From<model::Error> for Failure {
    fn from(e: model::Error) -> Failure {
        match e {
            model::Error::Write(..) => Failure::runtime(e),
            _ => Failure::input(e),
        }
    }
}

pub fn run(cmd: ModelCommand) -> Result<(), Failure> {
    match cmd {
        ModelCommand::Draw { recipe, output } => {
            let recipe = match recipe {
                Some(path) => Recipe::load(&path)?,
                None => Recipe::parse(model::placeholder::RECIPE, "the built-in recipe")?,
            };
            let manifest = recipe.draw_into(&output)?;
            println!("{}", manifest.display());
            Ok(())
        }
        ModelCommand::Build { manifest, output } => {
            super::output::check(&output)?;
            let started = Instant::now();
            let bar = progress_bar("computing flows");
            let model = model::build(&manifest, &bar)?;
            let bytes = model.save(&output)?;
            eprintln!(
                "built {}: {} visemes at {}×{}, {} flows, {:.1} MB, in {:.1} s",
                output.display(),
                model.visemes.len(),
                model.width,
                model.height,
                model.visemes.len() * (model.visemes.len() - 1),
                bytes as f64 / 1e6,
                started.elapsed().as_secs_f64()
            );
            Ok(())
        }
        ModelCommand::Info { model } => info(model.as_deref()),
        ModelCommand::Sheet {
            model,
            output,
            columns,
        } => {
            let model = load_model(
                model.as_deref(),
                &progress_bar("building the placeholder model"),
            )?;
            let sheet = model::sheet::contact_sheet(&model, columns).map_err(Failure::runtime)?;
            save_png(&sheet, &output)
        }
    }
}

/// A progress callback drawing a bar on stderr (where a person watches it).
pub fn progress_bar(what: &'static str) -> impl Fn(usize, usize) + Sync {
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} {bar:30} {pos}/{len} [{elapsed}, {eta} left]",
    ) {
        bar.set_style(style);
    }
    bar.set_message(what);
    move |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        if done == total {
            bar.finish_and_clear();
        }
    }
}

pub fn load_model(
    path: Option<&Path>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<FaceModel, Failure> {
    Ok(model::load_or_default(path, progress)?)
}

fn info(path: Option<&Path>) -> Result<(), Failure> {
    use std::io::Write;
    let shown = path.map_or_else(model::default_path, Path::to_owned);
    let m = load_model(path, &progress_bar("building the placeholder model"))?;
    let bytes = std::fs::metadata(&shown).map(|md| md.len()).unwrap_or(0);
    let mut out = std::io::stdout().lock();
    writeln!(out, "name: {}", m.name)?;
    if !m.description.is_empty() {
        writeln!(out, "description: {}", m.description)?;
    }
    writeln!(out, "file: {}", shown.display())?;
    writeln!(out, "resolution: {}×{}", m.width, m.height)?;
    writeln!(out, "size: {:.1} MB", bytes as f64 / 1e6)?;
    writeln!(out, "visemes: {}", m.visemes.len())?;
    for v in &m.visemes {
        let labels: Vec<&str> = v.phonemes.iter().map(|p| p.label()).collect();
        writeln!(out, "  {:<6} {}", v.name, labels.join(" "))?;
    }
    Ok(())
}
