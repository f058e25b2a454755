//! Rhubarb Lip Sync's mouth cues, from its TSV export (`start<TAB>shape`, start times only)
//! or its JSON (`{"mouthCues":[{"start":…,"end":…,"value":"X"}]}`); X is silence.

use serde_json::Value;

use super::{At, Error, Label, Mark, checked, json_records, seconds};
use crate::phoneme::{PhoneSet, Phoneme};

/// Rhubarb's mouth shapes (its README), each shown as a phoneme that makes it: A closed
/// (p b m), B slightly open with clenched teeth (most consonants; t, whose teeth and lips
/// are those of the rest), C open (eh ae), D wide open (aa), E slightly rounded (ao er),
/// F puckered (uw ow w), G f v, H a long l, X rest.
fn shape(value: &str) -> Option<Phoneme> {
    Some(match value {
        "A" => Phoneme::P,
        "B" => Phoneme::T,
        "C" => Phoneme::E,
        "D" => Phoneme::Aa,
        "E" => Phoneme::Oo,
        "F" => Phoneme::Uu,
        "G" => Phoneme::F,
        "H" => Phoneme::L,
        "X" => Phoneme::Silence,
        _ => return None,
    })
}

/// Whether every line of `text` is a Rhubarb TSV cue: a time and one shape letter.
pub fn is_tsv(text: &str) -> bool {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty()).peekable();
    lines.peek().is_some()
        && lines.all(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            matches!(f[..], [t, s] if t.parse::<f64>().is_ok() && shape(s).is_some())
        })
}

pub fn read(
    text: &str,
    _set: Option<PhoneSet>,
    _warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    if text.trim_start().starts_with('{') {
        json(text)
    } else {
        tsv(text)
    }
}

fn tsv(text: &str) -> Result<Vec<Mark>, Error> {
    let mut marks = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let at = At::Line(i + 1);
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (start, value) = match fields[..] {
            [] => continue,
            [start, value] => (start, value),
            _ => return Err(Error::malformed(at, "\"start shape\"", line)),
        };
        marks.push(Mark {
            name: value.to_owned(),
            label: Label::Viseme(shape(value)),
            start: seconds(start, at)?,
            end: None,
            at,
        });
    }
    Ok(marks)
}

fn json(text: &str) -> Result<Vec<Mark>, Error> {
    const EXPECTED: &str = "a mouth cue with a start, an end and a value";
    json_records(text, &["mouthCues"])?
        .into_iter()
        .map(|(cue, at)| {
            let bad = || Error::malformed(at, EXPECTED, &cue.to_string());
            let start = cue.get("start").and_then(Value::as_f64).ok_or_else(bad)?;
            let end = cue.get("end").and_then(Value::as_f64).ok_or_else(bad)?;
            let value = cue.get("value").and_then(Value::as_str).ok_or_else(bad)?;
            Ok(Mark {
                name: value.to_owned(),
                label: Label::Viseme(shape(value)),
                start: checked(start, at)?,
                end: Some(checked(end, at)?),
                at,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::{Format, parse};

    #[test]
    fn tsv_cues_last_until_the_next() {
        // rhubarb -f tsv hello.wav, as it prints it.
        let cues = "0.00\tX\n0.12\tB\n0.20\tC\n0.41\tH\n0.50\tF\n0.65\tX\n";
        let t = parse(cues.as_bytes(), None, None).unwrap();
        assert_eq!(t.format, Format::Rhubarb);
        assert_eq!(t.set, None);
        assert!(t.open_end);
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.12),
                ("t", 0.12, 0.2),
                ("e", 0.2, 0.41),
                ("l", 0.41, 0.5),
                ("uu", 0.5, 0.65),
                ("sil", 0.65, 0.75)
            ]
        );
    }

    #[test]
    fn json_cues_have_ends() {
        // rhubarb -f json hello.wav
        let cues = r#"{
  "metadata": {
    "soundFile": "hello.wav",
    "duration": 0.82
  },
  "mouthCues": [
    { "start": 0.00, "end": 0.12, "value": "X" },
    { "start": 0.12, "end": 0.20, "value": "A" },
    { "start": 0.20, "end": 0.41, "value": "D" },
    { "start": 0.41, "end": 0.82, "value": "X" }
  ]
}"#;
        let t = parse(cues.as_bytes(), None, None).unwrap();
        assert_eq!(t.format, Format::Rhubarb);
        assert!(!t.open_end);
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.12),
                ("p", 0.12, 0.2),
                ("aa", 0.2, 0.41),
                ("sil", 0.41, 0.82)
            ]
        );
    }

    #[test]
    fn unknown_shapes_warn_and_bad_lines_are_errors() {
        let t = timings("0.00\tX\n0.10\tQ\n0.20\tX\n", Format::Rhubarb);
        assert_eq!(
            t.warnings,
            ["unknown rhubarb visemes, shown as the @ viseme: \"Q\" (once)"]
        );
        assert_eq!(
            error("0.00\tX\n0.10 A B\n", Format::Rhubarb),
            "line 2: expected \"start shape\", found \"0.10 A B\""
        );
        assert_eq!(
            error(
                "{\"mouthCues\":[{\"start\":0.0,\"value\":\"X\"}]}",
                Format::Rhubarb
            ),
            "entry 1: expected a mouth cue with a start, an end and a value, found \"{\\\"start\\\":0.0,\\\"value\\\":\\\"X\\\"}\""
        );
    }
}
