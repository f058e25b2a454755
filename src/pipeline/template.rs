//! Pipeline templates: gst-launch-style descriptions, one per file in `pipelines/`, with
//! named placeholders (`{output}`, `{host}`, `{port}` …) filled in at run time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::Error;

/// The templates shipped in `pipelines/`, built in so the binary works from anywhere;
/// a file of the same name in a pipelines folder found at run time takes precedence.
const BUILT_IN: &[(&str, &str)] = &[
    ("mp4", include_str!("../../pipelines/mp4.pipeline")),
    ("rtp", include_str!("../../pipelines/rtp.pipeline")),
    (
        "fakesink",
        include_str!("../../pipelines/fakesink.pipeline"),
    ),
    ("preview", include_str!("../../pipelines/preview.pipeline")),
    ("record", include_str!("../../pipelines/record.pipeline")),
    ("rtsp", include_str!("../../pipelines/rtsp.pipeline")),
    (
        "v4l2loopback",
        include_str!("../../pipelines/v4l2loopback.pipeline"),
    ),
    ("whep", include_str!("../../pipelines/whep.pipeline")),
    ("whip", include_str!("../../pipelines/whip.pipeline")),
];

/// The folders searched for `NAME.pipeline`: `$MIKETALK_PIPELINES`, then the project's
/// `pipelines/` folder.
fn search_path() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(dir) = std::env::var_os("MIKETALK_PIPELINES") {
        dirs.push(PathBuf::from(dir));
    }
    dirs.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("pipelines"));
    dirs
}

/// The names of the available templates.
pub fn names() -> Vec<String> {
    let mut names: Vec<String> = BUILT_IN.iter().map(|(n, _)| (*n).to_owned()).collect();
    for dir in search_path() {
        for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "pipeline")
                && let Some(stem) = path.file_stem().and_then(|s| s.to_str())
                && !names.iter().any(|n| n == stem)
            {
                names.push(stem.to_owned());
            }
        }
    }
    names.sort();
    names
}

/// The text of template `name`, without its comment lines.
pub fn load(name: &str) -> Result<String, Error> {
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        || name.is_empty()
    {
        return Err(Error::Template(format!("{name:?} is not a pipeline name")));
    }
    for dir in search_path() {
        if let Some(text) = read_template(&dir.join(format!("{name}.pipeline")))? {
            return Ok(text);
        }
    }
    BUILT_IN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| strip_comments(t))
        .ok_or_else(|| {
            Error::Template(format!(
                "no pipeline named {name:?}; there are {}",
                names().join(", ")
            ))
        })
}

/// The most a template file may hold; templates are a few lines.
const MAX_TEMPLATE_BYTES: u64 = 64 << 10;

/// The text of the template file at `path` without its comments, or `None` if there is
/// none. A file that is not a template (a device, binary data, any other text) is refused
/// by its name and why, never by quoting it: it may be a link to a secret.
fn read_template(path: &Path) -> Result<Option<String>, Error> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let shown = path.display();
    let refuse = |why: &str| Error::Template(format!("{shown} is not a pipeline template: {why}"));
    let unreadable = |e: std::io::Error| {
        let reason = e.to_string();
        let reason = reason
            .split(" (os error")
            .next()
            .unwrap_or(&reason)
            .to_owned();
        Error::Template(format!(
            "can't read the pipeline template {shown}: {reason}"
        ))
    };
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(unreadable(e)),
        Ok(meta) if !meta.is_file() => return Err(refuse("it is not a regular file")),
        Ok(_) => {}
    }
    // Without blocking, so that a FIFO swapped in since the check can't hang the open.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(unreadable)?;
    if !file.metadata().map_err(unreadable)?.is_file() {
        return Err(refuse("it is not a regular file"));
    }
    let mut bytes = Vec::new();
    file.take(MAX_TEMPLATE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(unreadable)?;
    if bytes.len() as u64 > MAX_TEMPLATE_BYTES {
        return Err(refuse(&format!(
            "it is larger than {} KiB",
            MAX_TEMPLATE_BYTES >> 10
        )));
    }
    let text = String::from_utf8(bytes).map_err(|_| refuse("it is not UTF-8 text"))?;
    let text = strip_comments(&text);
    let has_source = |name: &str| {
        text.contains(&format!("name={name}")) || text.contains(&format!("name=\"{name}\""))
    };
    let appsrc = text.contains("appsrc") && has_source("video") && has_source("audio");
    if !text.contains("miketalksrc") && !appsrc {
        return Err(refuse(
            "it has no `miketalksrc`, nor `appsrc name=video` and `appsrc name=audio`",
        ));
    }
    Ok(Some(text))
}

fn strip_comments(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Quotes `value` as one gst-launch property value.
pub fn quote(value: &str) -> String {
    let mut out = String::with_capacity(value.len() + 2);
    out.push('"');
    for c in value.chars() {
        if c == '"' || c == '\\' {
            out.push('\\');
        }
        out.push(c);
    }
    out.push('"');
    out
}

/// Fills the placeholders of `template` with `values` (quoted); a placeholder without a
/// value is an error naming it.
pub fn render(template: &str, values: &BTreeMap<&str, String>) -> Result<String, Error> {
    let mut out = String::with_capacity(template.len());
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        let Some(close) = after.find('}') else {
            return Err(Error::Template("a '{' without its '}'".into()));
        };
        let key = &after[..close];
        let value = values
            .get(key)
            .ok_or_else(|| Error::Template(format!("the pipeline needs a value for {{{key}}}")))?;
        out.push_str(&quote(value));
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The placeholders a template uses.
pub fn placeholders(template: &str) -> Vec<String> {
    let mut keys = Vec::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        let after = &rest[open + 1..];
        let Some(close) = after.find('}') else { break };
        keys.push(after[..close].to_owned());
        rest = &after[close + 1..];
    }
    keys
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_templates_load_and_name_the_source() {
        for name in [
            "mp4",
            "rtp",
            "fakesink",
            "preview",
            "record",
            "v4l2loopback",
            "whep",
            "whip",
        ] {
            let t = load(name).unwrap();
            assert!(
                t.contains("miketalksrc name=miketalk")
                    && t.contains("miketalk.video")
                    && t.contains("miketalk.audio"),
                "{name}"
            );
            assert!(!t.contains('#'), "{name} kept a comment");
        }
        assert_eq!(
            placeholders(&load("rtp").unwrap()),
            ["host", "port", "host", "audio_port"]
        );
        assert!(load("nope").unwrap_err().to_string().contains("mp4"));
        assert!(load("../etc/passwd").is_err());
    }

    #[test]
    fn values_are_quoted_and_missing_ones_named() {
        let mut values = BTreeMap::new();
        values.insert("output", r#"/tmp/a "b" \c.mp4"#.to_owned());
        let r = render("filesink location={output}", &values).unwrap();
        assert_eq!(r, r#"filesink location="/tmp/a \"b\" \\c.mp4""#);
        let err = render("udpsink host={host}", &values)
            .unwrap_err()
            .to_string();
        assert!(err.contains("{host}"), "{err}");
    }
}
