//! Amazon Polly speech marks: JSON lines of `{"time":ms,"type":"viseme","value":"p"}`, start
//! times only; phoneme marks, where present, are read instead of visemes.

use serde_json::Value;

use super::{Error, Label, Mark, checked, json_records};
use crate::phoneme::{PhoneSet, Phoneme};

/// Polly's visemes (its developer guide, "Visemes and Amazon Polly", and the English (US)
/// phoneme table), each shown as a paper phoneme it stands for. Where a viseme covers
/// several phonemes: `e` is only eɪ's; `E` is both ɛ and ɝ, shown as ɛ, the commoner.
/// `l` is not in Polly's list but some of its tables give it.
const VISEMES: &[(&str, Phoneme)] = &[
    ("p", Phoneme::P),
    ("t", Phoneme::T),
    ("S", Phoneme::Sh),
    ("T", Phoneme::Th),
    ("f", Phoneme::F),
    ("k", Phoneme::K),
    ("i", Phoneme::Ii),
    ("r", Phoneme::R),
    ("s", Phoneme::S),
    ("u", Phoneme::Uu),
    ("@", Phoneme::Schwa),
    ("a", Phoneme::Aa),
    ("e", Phoneme::Ei),
    ("E", Phoneme::E),
    ("o", Phoneme::Oo),
    ("O", Phoneme::O),
    ("l", Phoneme::L),
    ("sil", Phoneme::Silence),
];

pub fn read(
    text: &str,
    _set: Option<PhoneSet>,
    _warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    let mut visemes = Vec::new();
    let mut phonemes = Vec::new();
    for (mark, at) in json_records(text, &[])? {
        let kind = mark.get("type").and_then(Value::as_str);
        let expected = "a speech mark with a time, a type and a value";
        let (Some(kind), Some(time), Some(value)) = (
            kind,
            mark.get("time").and_then(Value::as_f64),
            mark.get("value").and_then(Value::as_str),
        ) else {
            return Err(Error::malformed(at, expected, &mark.to_string()));
        };
        let label = match kind {
            "viseme" => Label::Viseme(VISEMES.iter().find(|v| v.0 == value).map(|v| v.1)),
            "phoneme" => Label::Phone,
            // word, sentence, ssml: text, not mouth.
            _ => continue,
        };
        let mark = Mark {
            name: value.to_owned(),
            label,
            start: checked(time, at)? / 1000.0,
            end: None,
            at,
        };
        match label {
            Label::Phone => phonemes.push(mark),
            Label::Viseme(_) => visemes.push(mark),
        }
    }
    Ok(if phonemes.is_empty() {
        visemes
    } else {
        phonemes
    })
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::{Format, parse};
    use crate::phoneme::PhoneSet;

    /// `aws polly synthesize-speech --output-format json --speech-mark-types
    /// '["word","viseme"]' --text "Hello, Bob."`, as Polly writes it.
    const MARKS: &str = r#"{"time":6,"type":"word","start":0,"end":5,"value":"Hello"}
{"time":6,"type":"viseme","value":"k"}
{"time":74,"type":"viseme","value":"E"}
{"time":143,"type":"viseme","value":"t"}
{"time":205,"type":"viseme","value":"o"}
{"time":436,"type":"viseme","value":"sil"}
{"time":580,"type":"word","start":7,"end":10,"value":"Bob"}
{"time":580,"type":"viseme","value":"p"}
{"time":652,"type":"viseme","value":"a"}
{"time":760,"type":"viseme","value":"p"}
{"time":830,"type":"viseme","value":"sil"}
"#;

    #[test]
    fn visemes_start_where_marked_and_end_at_the_next() {
        let t = timings(MARKS, Format::Polly);
        assert_eq!(t.set, None);
        assert!(t.open_end);
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.006),
                ("k", 0.006, 0.074),
                ("e", 0.074, 0.143),
                ("t", 0.143, 0.205),
                ("oo", 0.205, 0.436),
                ("sil", 0.436, 0.58),
                ("p", 0.58, 0.652),
                ("aa", 0.652, 0.76),
                ("p", 0.76, 0.83),
                ("sil", 0.83, 0.93)
            ]
        );
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    }

    #[test]
    fn phoneme_marks_win_over_visemes() {
        let marks = format!(
            "{MARKS}{{\"time\":6,\"type\":\"phoneme\",\"value\":\"h\"}}\n{{\"time\":74,\"type\":\"phoneme\",\"value\":\"@\"}}\n{{\"time\":143,\"type\":\"phoneme\",\"value\":\"l\"}}\n{{\"time\":205,\"type\":\"phoneme\",\"value\":\"oU\"}}\n"
        );
        let t = parse(marks.as_bytes(), None, Some(PhoneSet::XSampa)).unwrap();
        assert_eq!(t.format, Format::Polly);
        assert_eq!(t.set, Some(PhoneSet::XSampa));
        let labels: Vec<_> = t.phones.iter().map(|p| p.phoneme.label()).collect();
        assert_eq!(labels, ["sil", "h", "@", "l", "ou"]);
    }

    #[test]
    fn unknown_visemes_warn_and_bad_lines_are_errors() {
        let t = timings(
            "{\"time\":0,\"type\":\"viseme\",\"value\":\"p\"}\n{\"time\":50,\"type\":\"viseme\",\"value\":\"Q\"}\n",
            Format::Polly,
        );
        assert_eq!(
            t.warnings,
            ["unknown polly visemes, shown as the @ viseme: \"Q\" (once)"]
        );
        assert_eq!(
            error(
                "{\"time\":0,\"type\":\"viseme\",\"value\":\"p\"}\n{\"time\":50,\"type\":\"viseme\"\n",
                Format::Polly
            ),
            "line 2: expected a JSON object, found \"{\\\"time\\\":50,\\\"type\\\":\\\"viseme\\\"\""
        );
        assert_eq!(
            error(
                "{\"time\":-5,\"type\":\"viseme\",\"value\":\"p\"}\n",
                Format::Polly
            ),
            "line 1: the time -5 is negative"
        );
        assert_eq!(
            error(
                "{\"time\":0,\"type\":\"word\",\"value\":\"Hi\"}\n",
                Format::Polly
            ),
            "it holds no timings"
        );
    }
}
