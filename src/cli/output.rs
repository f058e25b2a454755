//! Output files written beside their target under a temporary name and renamed once
//! complete, so a failure never leaves a partial file under the name asked for.

use std::path::{Path, PathBuf};

use super::{Failure, input::io_reason};

pub struct Output {
    target: PathBuf,
    file: tempfile::NamedTempFile,
}

impl Output {
    /// Opens the temporary file beside `target`, once [`check`] allows it.
    pub fn create(target: &Path) -> Result<Output, Failure> {
        let dir = check(target)?;
        let name = target.display();
        let file = tempfile::Builder::new()
            .prefix(".miketalk-")
            .suffix(".part")
            .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
            .tempfile_in(dir)
            .map_err(|e| Failure::input(format!("can't write {name}: {}", io_reason(&e))))?;
        Ok(Output {
            target: target.to_owned(),
            file,
        })
    }

    /// The temporary file's path, for writers that want a path.
    pub fn path(&self) -> &Path {
        self.file.path()
    }

    pub fn file(&self) -> &std::fs::File {
        self.file.as_file()
    }

    /// A failure to write, naming the target rather than the temporary file.
    pub fn error(&self, reason: impl std::fmt::Display) -> Failure {
        Failure::runtime(format!("can't write {}: {reason}", self.target.display()))
    }

    /// Renames the finished file onto its target.
    pub fn commit(self) -> Result<(), Failure> {
        let target = self.target.display().to_string();
        self.file.persist(&self.target).map_err(|e| {
            Failure::runtime(format!("can't write {target}: {}", io_reason(&e.error)))
        })?;
        Ok(())
    }
}

/// Checks, before any long work, that `target` can be written: its folder exists and it
/// is not a folder itself. Returns the folder.
pub fn check(target: &Path) -> Result<&Path, Failure> {
    let name = target.display();
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(Failure::input(format!(
            "can't write {name}: there is no folder {}",
            dir.display()
        )));
    }
    if target.is_dir() {
        return Err(Failure::input(format!(
            "can't write {name}: it is a folder"
        )));
    }
    Ok(dir)
}

/// Writes a PNG to `target` atomically.
pub fn save_png(image: &image::RgbImage, target: &Path) -> Result<(), Failure> {
    let out = Output::create(target)?;
    image
        .save_with_format(out.path(), image::ImageFormat::Png)
        .map_err(|e| out.error(e))?;
    out.commit()
}
