//! A model's manifest (TOML): its name and its visemes, each with an image and the paper
//! phoneme labels it stands for. `model build` turns it into a model file.
//!
//! ```toml
//! name = "placeholder"
//! [[viseme]]
//! name = "p"
//! image = "p.png"
//! phonemes = ["p", "b", "m"]
//!
//! # Optional: eye frames for blinks, and the head that head motion moves.
//! head = { x = 80, y = 10, width = 200, height = 262 }
//! [eyes]
//! region = { x = 110, y = 90, width = 140, height = 50 }   # the ellipse in it is blended
//! open = "sil.png"
//! half = "eyes-half.png"
//! closed = "eyes-closed.png"
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::phoneme::{Class, Phoneme};

/// A rectangle of pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub name: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// The head's region, which head motion moves (the ellipse inscribed in it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head: Option<Region>,
    #[serde(rename = "viseme")]
    pub visemes: Vec<VisemeEntry>,
    /// The eye frames blinks are made of.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eyes: Option<EyesEntry>,
}

/// A model's eye frames: open, half-closed and closed, whole images of the model's size
/// of which the ellipse inscribed in `region` is used.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EyesEntry {
    pub region: Region,
    /// Width of the ellipse's soft edge, pixels.
    #[serde(default = "default_eye_feather")]
    pub feather: f32,
    /// The images, relative to the manifest (none in a model file, which holds them).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub open: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub half: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub closed: String,
}

fn default_eye_feather() -> f32 {
    6.0
}

impl EyesEntry {
    pub fn images(&self) -> [&str; 3] {
        [&self.open, &self.half, &self.closed]
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VisemeEntry {
    pub name: String,
    /// The image file, relative to the manifest.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub image: String,
    /// Paper labels (Figure 1), `sil` for silence.
    pub phonemes: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("can't read {0}: {1}")]
    Read(String, String),
    #[error("{0} is not a valid manifest: {1}")]
    Parse(String, String),
    #[error("{0}")]
    Invalid(String),
}

impl Manifest {
    /// A manifest naming each viseme's image `NAME.png`, from (name, phonemes) pairs.
    pub fn with_png_images<'a>(
        name: &str,
        description: &str,
        visemes: impl Iterator<Item = (&'a str, &'a [String])>,
    ) -> Manifest {
        Manifest {
            name: name.to_owned(),
            description: description.to_owned(),
            visemes: visemes
                .map(|(name, phonemes)| VisemeEntry {
                    name: name.to_owned(),
                    image: format!("{name}.png"),
                    phonemes: phonemes.to_vec(),
                })
                .collect(),
            head: None,
            eyes: None,
        }
    }

    pub fn load(path: &Path) -> Result<Manifest, Error> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::Read(name.clone(), e.to_string()))?;
        let manifest: Manifest =
            toml::from_str(&text).map_err(|e| Error::Parse(name, e.message().to_owned()))?;
        manifest.validate()?;
        Ok(manifest)
    }

    /// The image of each viseme, as a path beside the manifest.
    pub fn image_paths(&self, manifest_path: &Path) -> Vec<PathBuf> {
        let dir = manifest_path.parent().unwrap_or(Path::new("."));
        self.visemes.iter().map(|v| dir.join(&v.image)).collect()
    }

    /// Checks what a model needs: unique viseme names, known labels each claimed once, a
    /// silence viseme, every consonant and monophthong covered, and every diphthong
    /// either covered or made of two covered monophthongs.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |m: String| Err(Error::Invalid(m));
        if self.visemes.len() < 2 {
            return bad(format!("model {:?} needs at least two visemes", self.name));
        }
        if self.visemes.len() > 64 {
            return bad(format!(
                "model {:?} has {} visemes; at most 64 are allowed",
                self.name,
                self.visemes.len()
            ));
        }
        let mut owner: Vec<Option<&str>> = vec![None; Phoneme::all().count()];
        for (i, v) in self.visemes.iter().enumerate() {
            if v.name.is_empty() || v.name.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return bad(format!(
                    "viseme {} has an empty or blank-containing name {:?}",
                    i + 1,
                    v.name
                ));
            }
            if self.visemes[..i].iter().any(|o| o.name == v.name) {
                return bad(format!("viseme name {:?} is used twice", v.name));
            }
            if v.phonemes.is_empty() {
                return bad(format!("viseme {:?} stands for no phoneme", v.name));
            }
            for label in &v.phonemes {
                let Some(p) = Phoneme::from_label(label) else {
                    return bad(format!(
                        "viseme {:?}: {label:?} is not a phoneme label of the paper",
                        v.name
                    ));
                };
                if let Some(other) = owner[p as usize] {
                    return bad(format!(
                        "phoneme {label} belongs to both viseme {other:?} and {:?}",
                        v.name
                    ));
                }
                owner[p as usize] = Some(&v.name);
            }
        }
        let covered = |p: Phoneme| owner[p as usize].is_some();
        for p in Phoneme::all() {
            let ok = match (p.class(), p.glide()) {
                (Class::Diphthong, Some((a, b))) => covered(p) || (covered(a) && covered(b)),
                _ => covered(p),
            };
            if !ok {
                return bad(format!("no viseme stands for phoneme {}", p.label()));
            }
        }
        if let Some(eyes) = &self.eyes {
            if eyes.region.width < 4 || eyes.region.height < 4 {
                return bad(format!(
                    "the eye region of model {:?} is {}×{}: it needs at least 4×4 pixels",
                    self.name, eyes.region.width, eyes.region.height
                ));
            }
            if !(1.0..=64.0).contains(&eyes.feather) {
                return bad(format!(
                    "the eyes' feather is {} px; it must be from 1 to 64",
                    eyes.feather
                ));
            }
        }
        if let Some(head) = &self.head
            && (head.width < 8 || head.height < 8)
        {
            return bad(format!(
                "the head region of model {:?} is {}×{}: it needs at least 8×8 pixels",
                self.name, head.width, head.height
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sixteen() -> Manifest {
        let groups: &[(&str, &[&str])] = &[
            ("sil", &["sil"]),
            ("p", &["p", "b", "m"]),
            ("f", &["f", "v"]),
            ("th", &["th", "dh"]),
            ("t", &["t", "d", "n", "l", "s", "z"]),
            ("k", &["k", "g", "ng", "h", "y"]),
            ("sh", &["sh", "zh", "ch", "jh", "r", "w"]),
            ("ii", &["ii", "i"]),
            ("e", &["e"]),
            ("a", &["a"]),
            ("aa", &["aa", "o"]),
            ("uh", &["uh", "@", "@@"]),
            ("oo", &["oo"]),
            ("uu", &["u", "uu"]),
            ("ou", &["ou"]),
            ("ai", &["ai"]),
        ];
        Manifest {
            name: "test".into(),
            description: String::new(),
            visemes: groups
                .iter()
                .map(|(n, ps)| VisemeEntry {
                    name: (*n).into(),
                    image: format!("{n}.png"),
                    phonemes: ps.iter().map(|p| (*p).into()).collect(),
                })
                .collect(),
            head: None,
            eyes: None,
        }
    }

    #[test]
    fn the_papers_sixteen_are_valid() {
        let m = sixteen();
        assert_eq!(m.visemes.len(), 16);
        m.validate().unwrap();
        let text = toml::to_string(&m).unwrap();
        assert_eq!(toml::from_str::<Manifest>(&text).unwrap(), m);
    }

    #[test]
    fn gaps_and_clashes_are_named() {
        let mut m = sixteen();
        m.visemes[1].phonemes.retain(|p| p != "b");
        assert!(m.validate().unwrap_err().to_string().contains("phoneme b"));
        let mut m = sixteen();
        m.visemes[2].phonemes.push("m".into());
        assert!(m.validate().unwrap_err().to_string().contains("both"));
        let mut m = sixteen();
        m.visemes[3].phonemes.push("zz".into());
        assert!(
            m.validate()
                .unwrap_err()
                .to_string()
                .contains("not a phoneme label")
        );
        let mut m = sixteen();
        m.visemes[4].name = "p".into();
        assert!(m.validate().unwrap_err().to_string().contains("twice"));
        // A diphthong needs its own viseme or both halves: drop `a`, and `ai`/`au` lose theirs.
        let mut m = sixteen();
        m.visemes.remove(15);
        m.visemes[9].phonemes.clear();
        assert!(m.validate().is_err());
    }

    #[test]
    fn unknown_fields_are_refused() {
        let err = toml::from_str::<Manifest>("name = \"x\"\ncolour = 3\nviseme = []").unwrap_err();
        assert!(err.message().contains("unknown field"));
    }
}
