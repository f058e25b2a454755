//! Output files written beside their target under a temporary name and renamed once
//! complete, so a failure never leaves a partial file under the name asked for.

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

use super::{Failure, input::io_reason};
use miketalk_core::leftovers;

pub struct Output {
    target: PathBuf,
    file: tempfile::NamedTempFile,
}

impl Output {
    /// Opens the temporary file beside `target`, once [`check`] allows it, after removing
    /// the temporary files that killed runs left in that folder.
    pub fn create(target: &Path) -> Result<Output, Failure> {
        let dir = check(target)?;
        let name = target.display();
        leftovers::sweep(dir, leftovers::Kind::File, |n| part_pid(n.as_bytes()));
        let base = target.file_name().unwrap_or(OsStr::new("out"));
        // `.NAME.miketalk-PID-RANDOM.part`: hidden, tied to the target, and telling a
        // later run whether the process writing it is still there.
        let mut prefix = std::ffi::OsString::from(".");
        prefix.push(base);
        prefix.push(format!("{PART_MARK}{}-", std::process::id()));
        let file = tempfile::Builder::new()
            .prefix(&prefix)
            .suffix(PART_SUFFIX)
            .rand_bytes(leftovers::RANDOM_LEN)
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

    /// Renames the finished file onto its target, if the target is still a regular file
    /// or absent: it may have been replaced during the work.
    pub fn commit(self) -> Result<(), Failure> {
        let target = self.target.display().to_string();
        refuse_non_regular(&self.target)?;
        self.file.persist(&self.target).map_err(|e| {
            Failure::runtime(format!("can't write {target}: {}", io_reason(&e.error)))
        })?;
        Ok(())
    }
}

/// Checks, before any long work, that `target` can be written: its folder exists, and
/// it is absent or a regular file (which is replaced). Returns the folder.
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
    refuse_non_regular(target)?;
    Ok(dir)
}

/// Refuses a `target` that exists and is not a regular file. A link is refused whatever
/// it points at: renaming onto it would replace the link, and writing through it would
/// write wherever it points.
fn refuse_non_regular(target: &Path) -> Result<(), Failure> {
    let name = target.display();
    let meta = match std::fs::symlink_metadata(target) {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            return Err(Failure::input(format!(
                "can't write {name}: {}",
                io_reason(&e)
            )));
        }
    };
    let kind = meta.file_type();
    let what = if kind.is_file() {
        return Ok(());
    } else if kind.is_dir() {
        return Err(Failure::input(format!(
            "can't write {name}: it is a folder"
        )));
    } else if kind.is_symlink() {
        "a symbolic link"
    } else if kind.is_fifo() {
        "a FIFO"
    } else if kind.is_char_device() || kind.is_block_device() {
        "a device"
    } else if kind.is_socket() {
        "a socket"
    } else {
        "something else"
    };
    Err(Failure::input(format!(
        "can't write {name}: it is {what}, not a regular file, and miketalk replaces only regular files"
    )))
}

/// Marks miketalk's temporary files, before the pid.
const PART_MARK: &str = ".miketalk-";
const PART_SUFFIX: &str = ".part";

/// The pid in a temporary file's name `.NAME.miketalk-PID-RANDOM.part`.
fn part_pid(name: &[u8]) -> Option<u32> {
    let mark = PART_MARK.as_bytes();
    let at = name.windows(mark.len()).rposition(|w| w == mark)?;
    // The name before the mark: a dot and at least one character.
    if at < 2 || name[0] != b'.' {
        return None;
    }
    leftovers::pid_in(&name[at..], mark, PART_SUFFIX.as_bytes())
}

/// Writes a PNG to `target` atomically.
pub fn save_png(image: &image::RgbImage, target: &Path) -> Result<(), Failure> {
    let out = Output::create(target)?;
    image
        .save_with_format(out.path(), image::ImageFormat::Png)
        .map_err(|e| out.error(e))?;
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_carry_the_pid() {
        assert_eq!(part_pid(b".talk.mp4.miketalk-4242-aB3dE9.part"), Some(4242));
        assert_eq!(part_pid(b".a.miketalk-b.miketalk-7-aB3dE9.part"), Some(7));
        for bad in [
            &b".miketalk-4242-aB3dE9.part"[..],
            b"talk.mp4.miketalk-4242-aB3dE9.part",
            b".talk.mp4.miketalk-4242-aB3dE9.part.mp4",
            b".talk.mp4.miketalk-4242-aB3dE9",
            b".talk.mp4.miketalk--aB3dE9.part",
        ] {
            assert_eq!(part_pid(bad), None, "{}", String::from_utf8_lossy(bad));
        }
    }

    #[test]
    fn a_target_replaced_during_the_work_is_not_renamed_over() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.mp4");
        let out = Output::create(&target).unwrap();
        let name = out
            .path()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert_eq!(
            part_pid(name.as_bytes()),
            Some(std::process::id()),
            "{name}"
        );
        let elsewhere = dir.path().join("elsewhere");
        std::fs::write(&elsewhere, "keep").unwrap();
        std::os::unix::fs::symlink(&elsewhere, &target).unwrap();
        let err = out.commit().unwrap_err();
        assert_eq!(err.code, 2);
        assert!(err.message.contains("symbolic link"), "{}", err.message);
        assert!(
            std::fs::symlink_metadata(&target)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&elsewhere).unwrap(), "keep");
    }
}
