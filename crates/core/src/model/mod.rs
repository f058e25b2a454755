//! Face models (paper §6): "a collection of viseme imagery and the set of optical flow
//! vectors defining the morph transition paths from every viseme to every other viseme".

mod build;
pub mod extract;
mod file;
pub mod manifest;
pub mod placeholder;
pub mod sheet;

use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::flow::{Rect, SparseFlow};
use crate::phoneme::Phoneme;
pub use build::{BuildProgress, active_region, build, viseme_flow};
pub use file::{FORMAT_VERSION, MAGIC};
pub use manifest::Manifest;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Manifest(#[from] manifest::Error),
    #[error("can't read {0}: {1}")]
    Read(String, String),
    #[error("can't write {0}: {1}")]
    Write(String, String),
    #[error("{0} is not a miketalk model (no MIKETALK header)")]
    Foreign(String),
    #[error(
        "{0} is a model of format version {1}; this miketalk reads version {FORMAT_VERSION}: rebuild it with `miketalk model build`"
    )]
    Version(String, u32),
    #[error("{0} is damaged or truncated ({1})")]
    Corrupt(String, String),
    #[error(
        "image {0} is {1}×{2}, but the model's first image is {3}×{4}: all visemes need one size"
    )]
    Size(String, u32, u32, u32, u32),
    #[error("model {0:?} has no viseme named {1:?}; it has {2}")]
    NoViseme(String, String, String),
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Video(#[from] crate::video::Error),
}

/// One viseme of a model: a name, its image, and the phonemes it stands for.
#[derive(Debug, Clone)]
pub struct Viseme {
    pub name: String,
    pub phonemes: Vec<Phoneme>,
    pub image: RgbImage,
}

impl Viseme {
    /// The viseme a manifest entry describes, with its image. Labels were checked when
    /// the manifest was validated.
    pub fn new(entry: &manifest::VisemeEntry, image: RgbImage) -> Viseme {
        let phonemes = entry
            .phonemes
            .iter()
            .filter_map(|l| Phoneme::from_label(l))
            .collect();
        Viseme {
            name: entry.name.clone(),
            phonemes,
            image,
        }
    }
}

/// The eyes of a model, for blinks (paper §7): three frames of the eye region (open,
/// half-closed, closed), cut to the region, and the flows between neighbours, blended over
/// the frame through the ellipse inscribed in the region.
#[derive(Debug, Clone)]
pub struct Eyes {
    pub region: Rect,
    /// Width of the ellipse's soft edge, pixels.
    pub feather: f32,
    /// Open, half-closed, closed: RGB over the region.
    pub images: [Vec<u8>; 3],
    /// Open→half, half→open, half→closed, closed→half, over the region.
    pub flows: [SparseFlow; 4],
}

impl Eyes {
    /// The (from, to) images of each of [`Eyes::flows`].
    pub const PAIRS: [(usize, usize); 4] = [(0, 1), (1, 0), (1, 2), (2, 1)];
}

/// A talking face: visemes of one size and the flows of every ordered pair, with the eyes
/// that blink and the region of the head that moves, when the model has them.
#[derive(Debug, Clone)]
pub struct FaceModel {
    pub name: String,
    pub description: String,
    pub width: u32,
    pub height: u32,
    pub visemes: Vec<Viseme>,
    /// Row-major n×n, `flows[from * n + to]`; the diagonal is empty.
    flows: Vec<SparseFlow>,
    pub eyes: Option<Eyes>,
    /// The head, which head motion moves inside the ellipse inscribed in it.
    pub head: Option<Rect>,
}

impl FaceModel {
    pub(crate) fn new(
        name: String,
        description: String,
        visemes: Vec<Viseme>,
        flows: Vec<SparseFlow>,
        eyes: Option<Eyes>,
        head: Option<Rect>,
    ) -> FaceModel {
        let (width, height) = visemes.first().map_or((0, 0), |v| v.image.dimensions());
        FaceModel {
            name,
            description,
            width,
            height,
            visemes,
            flows,
            eyes,
            head,
        }
    }

    /// The flow from viseme `from` to viseme `to` (indices).
    pub fn flow(&self, from: usize, to: usize) -> &SparseFlow {
        &self.flows[from * self.visemes.len() + to]
    }

    pub fn viseme_index(&self, name: &str) -> Result<usize, Error> {
        self.visemes
            .iter()
            .position(|v| v.name == name)
            .ok_or_else(|| {
                let names: Vec<&str> = self.visemes.iter().map(|v| v.name.as_str()).collect();
                Error::NoViseme(self.name.clone(), name.to_owned(), names.join(", "))
            })
    }

    /// The viseme that stands for `phoneme`, or the two a diphthong glides between.
    pub fn visemes_for(&self, phoneme: Phoneme) -> (usize, Option<usize>) {
        let find = |p: Phoneme| self.visemes.iter().position(|v| v.phonemes.contains(&p));
        if let Some(i) = find(phoneme) {
            return (i, None);
        }
        if let Some((a, b)) = phoneme.glide()
            && let (Some(i), Some(j)) = (find(a), find(b))
        {
            return (i, Some(j));
        }
        // A validated model covers everything; fall back to silence, then the first.
        (find(Phoneme::Silence).unwrap_or(0), None)
    }

    /// The viseme of silence (rest).
    pub fn silence(&self) -> usize {
        self.visemes_for(Phoneme::Silence).0
    }

    pub fn load(path: &Path) -> Result<FaceModel, Error> {
        file::load(path)
    }

    pub fn save(&self, path: &Path) -> Result<u64, Error> {
        file::save(self, path)
    }
}

/// Where built models live: `$MIKETALK_DATA/models`, else `$XDG_DATA_HOME/miketalk/models`,
/// else `~/.local/share/miketalk/models`.
pub fn models_dir() -> PathBuf {
    crate::paths::data_dir().join("models")
}

/// The real face's file name in [`models_dir`], as `scripts/build-franck.sh` builds it.
pub const FRANCK: &str = "franck.mtm";

/// The default model's path: the real face (`franck.mtm`) once it is built, else the
/// placeholder face.
pub fn default_path() -> PathBuf {
    let dir = models_dir();
    let franck = dir.join(FRANCK);
    if franck.is_file() {
        franck
    } else {
        dir.join("placeholder.mtm")
    }
}

/// Loads the model at `path`, or the default model. When no model has been built yet the
/// placeholder face is drawn and built first (once; it is then kept in [`models_dir`]).
pub fn load_or_default(path: Option<&Path>, progress: BuildProgress) -> Result<FaceModel, Error> {
    if let Some(path) = path {
        return FaceModel::load(path);
    }
    let path = default_path();
    if path.file_name() != Some(FRANCK.as_ref()) {
        tracing::warn!(
            "the real face is not built ({} is missing): using the drawn placeholder face; scripts/setup.sh builds it",
            models_dir().join(FRANCK).display()
        );
    }
    if path.is_file() {
        match FaceModel::load(&path) {
            // The placeholder is miketalk's own: one of an older format is drawn again.
            Err(Error::Version(..)) if path.file_name() != Some(FRANCK.as_ref()) => {
                tracing::warn!(
                    "{} is of an older format: building the placeholder face again",
                    path.display()
                );
            }
            loaded => return loaded,
        }
    } else {
        tracing::warn!(
            "no model is built yet: building the placeholder face into {}",
            path.display()
        );
    }
    let recipe =
        placeholder::Recipe::parse(placeholder::RECIPE, "the built-in placeholder recipe")?;
    let scratch = tempfile::tempdir()
        .map_err(|e| Error::Write("a temporary folder".into(), e.to_string()))?;
    let manifest = recipe.draw_into(scratch.path())?;
    let model = build(&manifest, progress)?;
    let dir = models_dir();
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::Write(dir.display().to_string(), e.to_string()))?;
    model.save(&path)?;
    Ok(model)
}
