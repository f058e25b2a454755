//! `miketalk model …`: draw the placeholder, build a model from a manifest, describe one,
//! and draw its contact sheet.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Subcommand;

use super::Failure;
use super::output::save_png;
use miketalk_core::model::extract::{FrameList, Size};
use miketalk_core::model::manifest::Region;
use miketalk_core::model::{self, FaceModel, placeholder::Recipe};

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
    /// Prepare a model's visemes from a video of a face talking: align the frame listed
    /// for each viseme to the reference frame, blend its lower face onto the reference,
    /// and write the images with the manifest that `model build` takes.
    Extract {
        /// The video (anything GStreamer decodes).
        #[arg(long, value_name = "FILE")]
        video: PathBuf,
        /// The frame list (TOML): the reference frame, the face and mouth regions, and a
        /// frame for each viseme (see models/franck/frames.toml).
        #[arg(long, value_name = "FRAMES.toml")]
        frames: PathBuf,
        /// The folder for the images, manifest.toml and registration.tsv.
        #[arg(short, long, value_name = "DIR")]
        output: PathBuf,
        /// Keep only this part of the frame: X,Y,WIDTH,HEIGHT (overrides the list's crop).
        #[arg(long, value_name = "X,Y,W,H", value_parser = parse_region)]
        crop: Option<Region>,
        /// The images' size, WIDTHxHEIGHT (overrides the list's size; default: the crop's).
        #[arg(long, value_name = "WxH", value_parser = parse_size)]
        size: Option<Size>,
    },
    /// Measure a talker's head motion in a video: register each frame onto the frame
    /// list's reference as `extract` does, print each frame's pose (TSV) and, on stderr,
    /// its spread and speed.
    Motion {
        #[arg(long, value_name = "FILE")]
        video: PathBuf,
        #[arg(long, value_name = "FRAMES.toml")]
        frames: PathBuf,
        /// The first frame measured.
        #[arg(long, default_value_t = 0)]
        from: usize,
        /// The frame after the last measured (default: the video's end).
        #[arg(long)]
        to: Option<usize>,
        /// The video's frame rate, for the speeds.
        #[arg(long, default_value_t = 24.0)]
        fps: f64,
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
            model::Error::Write(..)
            | model::Error::Video(
                miketalk_core::video::Error::Init(_)
                | miketalk_core::video::Error::MissingElement(_),
            ) => Failure::runtime(e),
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
        ModelCommand::Extract {
            video,
            frames,
            output,
            crop,
            size,
        } => extract(&video, &frames, &output, crop, size),
        ModelCommand::Motion {
            video,
            frames,
            from,
            to,
            fps,
        } => motion(&video, &frames, from..to.unwrap_or(usize::MAX), fps),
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

/// The head's poses over `range` of `video`, and their spread and speed.
fn motion(
    video: &Path,
    frames: &Path,
    range: std::ops::Range<usize>,
    fps: f64,
) -> Result<(), Failure> {
    if !(fps > 0.0 && fps <= 1000.0) {
        return Err(Failure::input(format!("--fps {fps} is not a frame rate")));
    }
    let list = FrameList::load(frames)?;
    let bar = progress_bar("registering frames");
    let poses = model::extract::head_poses(&list, video, range, &bar)?;
    println!("frame\tdx\tdy\trotation_deg");
    for p in &poses {
        println!("{}\t{:.3}\t{:.3}\t{:.4}", p.frame, p.dx, p.dy, p.degrees);
    }
    if poses.len() < 2 {
        return Err(Failure::input(
            "fewer than two frames to measure".to_owned(),
        ));
    }
    let n = poses.len() as f64;
    let std = |f: &dyn Fn(&model::extract::HeadPose) -> f64| {
        let mean = poses.iter().map(f).sum::<f64>() / n;
        (poses.iter().map(|p| (f(p) - mean).powi(2)).sum::<f64>() / n).sqrt()
    };
    let steps: Vec<(f64, f64)> = poses
        .windows(2)
        .map(|w| {
            let shift = (w[1].dx - w[0].dx).hypot(w[1].dy - w[0].dy);
            (shift, (w[1].degrees - w[0].degrees).abs())
        })
        .collect();
    let mean = |i: usize| {
        steps
            .iter()
            .map(|s| if i == 0 { s.0 } else { s.1 })
            .sum::<f64>()
            / steps.len() as f64
    };
    let p99 = |i: usize| {
        let mut v: Vec<f64> = steps
            .iter()
            .map(|s| if i == 0 { s.0 } else { s.1 })
            .collect();
        v.sort_by(f64::total_cmp);
        v[(v.len() - 1) * 99 / 100]
    };
    eprintln!(
        "{} frames: position std x {:.2} px, y {:.2} px, rotation std {:.3}°; speed {:.2} px/s, {:.3}°/s (frame to frame, mean); 99th percentile step {:.2} px, {:.3}°",
        poses.len(),
        std(&|p| p.dx),
        std(&|p| p.dy),
        std(&|p| p.degrees),
        mean(0) * fps,
        mean(1) * fps,
        p99(0),
        p99(1)
    );
    Ok(())
}

fn extract(
    video: &Path,
    frames: &Path,
    output: &Path,
    crop: Option<Region>,
    size: Option<Size>,
) -> Result<(), Failure> {
    let mut list = FrameList::load(frames)?;
    list.crop = crop.or(list.crop);
    list.size = size.or(list.size);
    if !video.is_file() {
        return Err(Failure::input(format!(
            "can't read {}: no such file",
            video.display()
        )));
    }
    let started = Instant::now();
    let bar = progress_bar("aligning frames");
    let (manifest, reports) = model::extract::extract(&list, video, output, &bar)?;
    for r in &reports {
        eprintln!(
            "{:<6} frame {:>5}: shift ({:+.1}, {:+.1}) px, scale {:.3}, rotation {:+.2}°; \
             grey RMS {:.1} → {:.1}, residual {:.2} px, seam {:.1}",
            r.viseme,
            r.frame,
            r.shift.0,
            r.shift.1,
            r.transform.scale(),
            r.transform.rotation_degrees(),
            r.rms_before,
            r.rms_after,
            r.residual,
            r.seam
        );
    }
    let mean = reports.iter().map(|r| r.residual).sum::<f32>() / reports.len().max(1) as f32;
    let worst = reports.iter().map(|r| r.residual).fold(0.0, f32::max);
    let eyes = match reports.len() - list.visemes.len() {
        0 => String::new(),
        n => format!(" and {n} eye frames"),
    };
    eprintln!(
        "{} visemes{eyes} in {:.1} s; registration residual {mean:.2} px mean, {worst:.2} px worst",
        list.visemes.len(),
        started.elapsed().as_secs_f64()
    );
    println!("{}", manifest.display());
    Ok(())
}

/// `X,Y,W,H` (pixels) as a region.
fn parse_region(text: &str) -> Result<Region, String> {
    let r = super::parse_region(text)?;
    let n = |v: usize| u32::try_from(v).map_err(|_| "a number is too large".to_string());
    Ok(Region {
        x: n(r.x0)?,
        y: n(r.y0)?,
        width: n(r.width())?,
        height: n(r.height())?,
    })
}

/// `WIDTHxHEIGHT` as a size.
fn parse_size(text: &str) -> Result<Size, String> {
    let bad = || "expected WIDTHxHEIGHT, e.g. 360x288".to_string();
    let (w, h) = text.split_once(['x', '×']).ok_or_else(bad)?;
    let (width, height) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    Ok(Size { width, height })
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
    let at = |r: miketalk_core::flow::Rect| {
        format!("{}×{} at ({}, {})", r.width(), r.height(), r.x0, r.y0)
    };
    match &m.eyes {
        Some(eyes) => writeln!(out, "eyes: open, half, closed over {}", at(eyes.region))?,
        None => writeln!(out, "eyes: none (no blinks)")?,
    }
    match m.head {
        Some(head) => writeln!(out, "head: {}", at(head))?,
        None => writeln!(out, "head: none (no head motion)")?,
    }
    Ok(())
}
