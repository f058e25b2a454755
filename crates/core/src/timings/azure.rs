//! Azure Speech viseme events as JSON: `{"VisemeId":n,"AudioOffset":ticks}` records (the
//! Speech SDK's names in any case, or an `offset` in ms), start times only.

use serde_json::{Map, Value};

use super::{At, Error, Label, Mark, checked, json_records};
use crate::phoneme::{PhoneSet, Phoneme};

/// Microsoft's viseme ids for en-US (its "Map phonemes to visemes" table; the same as
/// SAPI's SPVISEMES), each shown as one phoneme it stands for: the first listed, or the
/// one whose mouth lies between the others' (1: ʌ between æ and ə).
const VISEMES: [Phoneme; 22] = [
    Phoneme::Silence, // 0 silence
    Phoneme::Uh,      // 1 æ ə ʌ
    Phoneme::Aa,      // 2 ɑ
    Phoneme::Oo,      // 3 ɔ
    Phoneme::E,       // 4 ɛ ʊ (SAPI: ey eh uh)
    Phoneme::Er,      // 5 ɝ
    Phoneme::Ii,      // 6 j i ɪ
    Phoneme::Uu,      // 7 w u
    Phoneme::Ou,      // 8 o
    Phoneme::Au,      // 9 aʊ
    Phoneme::Oi,      // 10 ɔɪ
    Phoneme::Ai,      // 11 aɪ
    Phoneme::H,       // 12 h
    Phoneme::R,       // 13 ɹ
    Phoneme::L,       // 14 l
    Phoneme::S,       // 15 s z
    Phoneme::Sh,      // 16 ʃ tʃ dʒ ʒ
    Phoneme::Dh,      // 17 ð
    Phoneme::F,       // 18 f v
    Phoneme::T,       // 19 d t n θ
    Phoneme::K,       // 20 k g ŋ
    Phoneme::P,       // 21 p b m
];

/// The Speech SDK's audio offset is in ticks of 100 ns.
const TICKS_PER_SECOND: f64 = 10_000_000.0;

pub fn read(
    text: &str,
    _set: Option<PhoneSet>,
    _warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    json_records(text, &["visemes", "events"])?
        .into_iter()
        .map(|(event, at)| viseme(&event, at))
        .collect()
}

fn viseme(event: &Value, at: At) -> Result<Mark, Error> {
    const EXPECTED: &str = "a viseme event with a VisemeId and an AudioOffset";
    let bad = || Error::malformed(at, EXPECTED, &event.to_string());
    let fields = event.as_object().ok_or_else(bad)?;
    let id = field(fields, &["visemeid", "viseme", "id"]).ok_or_else(bad)?;
    let start = if let Some(ticks) = field(fields, &["audiooffset", "audiooffsetticks", "ticks"]) {
        ticks.as_f64().ok_or_else(bad)? / TICKS_PER_SECOND
    } else {
        let ms = field(
            fields,
            &["offset", "offsetms", "audiooffsetms", "time", "timems"],
        );
        ms.and_then(Value::as_f64).ok_or_else(bad)? / 1000.0
    };
    let phoneme = id
        .as_u64()
        .and_then(|id| VISEMES.get(usize::try_from(id).ok()?).copied());
    Ok(Mark {
        name: id.to_string(),
        label: Label::Viseme(phoneme),
        start: checked(start, at)?,
        end: None,
        at,
    })
}

/// The value of the first of `names` that `fields` has, in any case and with or without
/// underscores (`VisemeId`, `visemeId`, `viseme_id`).
fn field<'a>(fields: &'a Map<String, Value>, names: &[&str]) -> Option<&'a Value> {
    names.iter().find_map(|name| {
        fields
            .iter()
            .find(|(k, _)| k.replace('_', "").eq_ignore_ascii_case(name))
            .map(|(_, v)| v)
    })
}

#[cfg(test)]
mod tests {
    use super::super::Format;
    use super::super::testing::*;

    #[test]
    fn sdk_events_in_ticks() {
        // VisemeReceived events of "Hello, Bob." logged as the C# SDK names them.
        let events = r#"[
  {"VisemeId": 0, "AudioOffset": 500000},
  {"VisemeId": 12, "AudioOffset": 1000000},
  {"VisemeId": 4, "AudioOffset": 1625000},
  {"VisemeId": 14, "AudioOffset": 2250000},
  {"VisemeId": 8, "AudioOffset": 2875000},
  {"VisemeId": 21, "AudioOffset": 5750000},
  {"VisemeId": 2, "AudioOffset": 6375000},
  {"VisemeId": 21, "AudioOffset": 7500000},
  {"VisemeId": 0, "AudioOffset": 8250000}
]"#;
        let t = timings(events, Format::Azure);
        assert_eq!(t.set, None);
        assert!(t.open_end);
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.05),
                ("sil", 0.05, 0.1),
                ("h", 0.1, 0.1625),
                ("e", 0.1625, 0.225),
                ("l", 0.225, 0.2875),
                ("ou", 0.2875, 0.575),
                ("p", 0.575, 0.6375),
                ("aa", 0.6375, 0.75),
                ("p", 0.75, 0.825),
                ("sil", 0.825, 0.925)
            ]
        );
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    }

    #[test]
    fn camel_case_ms_offsets_json_lines_and_a_wrapping_object() {
        let js = "{\"visemes\":[{\"visemeId\":21,\"audioOffset\":0},{\"visemeId\":0,\"audioOffset\":2000000}]}";
        assert_eq!(spans(&timings(js, Format::Azure))[..1], [("p", 0.0, 0.2)]);
        let ms = "{\"viseme_id\": 18, \"offset\": 50}\n{\"viseme_id\": 0, \"offset\": 120}\n";
        assert_eq!(
            spans(&timings(ms, Format::Azure))[..2],
            [("sil", 0.0, 0.05), ("f", 0.05, 0.12)]
        );
    }

    #[test]
    fn unknown_ids_warn_and_missing_fields_are_errors() {
        let t = timings(
            "[{\"VisemeId\":21,\"AudioOffset\":0},{\"VisemeId\":40,\"AudioOffset\":900000}]",
            Format::Azure,
        );
        assert_eq!(
            t.warnings,
            ["unknown azure visemes, shown as the @ viseme: \"40\" (once)"]
        );
        assert_eq!(
            error(
                "[{\"VisemeId\":21,\"AudioOffset\":0},{\"VisemeId\":3}]",
                Format::Azure
            ),
            "entry 2: expected a viseme event with a VisemeId and an AudioOffset, found \"{\\\"VisemeId\\\":3}\""
        );
        assert_eq!(error("[]", Format::Azure), "it holds no timings");
        assert_eq!(
            error("[{\"VisemeId\":1,", Format::Azure),
            "line 1: expected JSON, found \"[{\\\"VisemeId\\\":1,\""
        );
    }
}
