//! `miketalk flow` and `miketalk morph`: the visual core on images a user gives.

use std::path::{Path, PathBuf};

use clap::Args;
use image::RgbImage;

use super::Failure;
use super::model::{load_model, progress_bar};
use super::output::{Output, check, save_png};
use miketalk_core::flow::{self, SparseFlow};
use miketalk_core::morph::Morpher;

#[derive(Debug, Args)]
pub struct FlowArgs {
    /// The image the flow starts from.
    pub a: PathBuf,
    /// The image it goes to: A(x) ≈ B(x + F(x)).
    pub b: PathBuf,
    /// The flow, in the Middlebury .flo format.
    #[arg(short, long, value_name = "OUT.flo")]
    pub output: PathBuf,
    /// Also draw the flow as a colour-wheel picture.
    #[arg(long, value_name = "OUT.png")]
    pub visualize: Option<PathBuf>,
}

#[derive(Debug, Args)]
#[command(
    after_help = "Either give two images (flows are computed on the fly), or --from and --to \
    with viseme names of a model (--model, else the default model)."
)]
pub struct MorphArgs {
    /// The first image (α = 0).
    #[arg(required_unless_present = "from", requires = "b")]
    pub a: Option<PathBuf>,
    /// The second image (α = 1).
    #[arg(conflicts_with_all = ["from", "to"])]
    pub b: Option<PathBuf>,
    /// How far from the first image to the second, 0 to 1.
    #[arg(long, default_value_t = 0.5, value_parser = parse_alpha)]
    pub alpha: f32,
    /// The morph, as PNG.
    #[arg(short, long, value_name = "OUT.png")]
    pub output: PathBuf,
    /// The model whose visemes to morph (default: the default model).
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// The viseme to start from (see `miketalk model info`).
    #[arg(long, requires = "to", value_name = "VISEME")]
    pub from: Option<String>,
    /// The viseme to go to.
    #[arg(long, requires = "from", value_name = "VISEME")]
    pub to: Option<String>,
}

fn parse_alpha(s: &str) -> Result<f32, String> {
    let a: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if (0.0..=1.0).contains(&a) {
        Ok(a)
    } else {
        Err(format!("{a} is outside 0..1"))
    }
}

/// Reads an image a user named: a missing or unreadable file is bad input.
pub fn read_image(path: &Path) -> Result<RgbImage, Failure> {
    let name = path.display();
    if !path.is_file() {
        return Err(Failure::input(format!("can't read {name}: no such file")));
    }
    let image = image::open(path).map_err(|e| Failure::input(format!("can't read {name}: {e}")))?;
    Ok(image.to_rgb8())
}

fn read_pair(a: &Path, b: &Path) -> Result<(RgbImage, RgbImage), Failure> {
    let (ia, ib) = (read_image(a)?, read_image(b)?);
    if ia.dimensions() != ib.dimensions() {
        return Err(Failure::input(format!(
            "{} is {}×{} but {} is {}×{}: the images need one size",
            a.display(),
            ia.width(),
            ia.height(),
            b.display(),
            ib.width(),
            ib.height()
        )));
    }
    Ok((ia, ib))
}

pub fn flow(args: FlowArgs) -> Result<(), Failure> {
    let (a, b) = read_pair(&args.a, &args.b)?;
    let out = Output::create(&args.output)?;
    if let Some(path) = &args.visualize {
        check(path)?;
    }
    let field = flow::between(&a, &b, &flow::Settings::default());
    flow::flo::write(&field, &mut std::io::BufWriter::new(out.file())).map_err(|e| out.error(e))?;
    out.commit()?;
    if let Some(path) = &args.visualize {
        save_png(&flow::visualize::colour_wheel(&field), path)?;
    }
    Ok(())
}

pub fn morph(args: MorphArgs) -> Result<(), Failure> {
    check(&args.output)?;
    let (a, b, c0, c1) = match (&args.a, &args.b, &args.from, &args.to) {
        (Some(a), Some(b), None, None) => {
            let (a, b) = read_pair(a, b)?;
            let settings = flow::Settings::visemes();
            let mut c0 = SparseFlow::from_dense(&flow::between(&a, &b, &settings), 0.0);
            let mut c1 = SparseFlow::from_dense(&flow::between(&b, &a, &settings), 0.0);
            miketalk_core::morph::prepare(&mut c0, &mut c1, &Default::default());
            (a, b, c0, c1)
        }
        (None, None, Some(from), Some(to)) => {
            let model = load_model(
                args.model.as_deref(),
                &progress_bar("building the placeholder model"),
            )?;
            let (i, j) = (
                model.viseme_index(from).map_err(Failure::input)?,
                model.viseme_index(to).map_err(Failure::input)?,
            );
            let (a, b) = (
                model.visemes[i].image.clone(),
                model.visemes[j].image.clone(),
            );
            (a, b, model.flow(i, j).clone(), model.flow(j, i).clone())
        }
        _ => {
            return Err(Failure::input(
                "give two images, or --from and --to visemes, not both",
            ));
        }
    };
    let (w, h) = (a.width() as usize, a.height() as usize);
    let mut out = RgbImage::new(a.width(), a.height());
    Morpher::new(w, h).morph(a.as_raw(), b.as_raw(), &c0, &c1, args.alpha, &mut out);
    save_png(&out, &args.output)
}
