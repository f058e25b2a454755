//! The viseme timeline in formats animation tools already read: Rhubarb Lip Sync's JSON
//! (`mouthCues`, Preston Blair's mouth shapes A–H and X), Amazon Polly's speech marks
//! (JSON lines of `{"time", "type": "viseme", "value"}`), and a TSV of the model's own
//! visemes. One exporter per format behind one interface, as Rhubarb's own exporters.

use std::io::{self, Write};

use crate::phoneme::Phoneme;
use crate::speech::Utterance;

/// A stretch of time showing one mouth shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Cue {
    pub start: f64,
    pub end: f64,
    pub value: String,
}

/// The cues of a stream: each phone's shape from its start to its end, neighbours with
/// the same shape merged.
pub fn cues<'a>(
    utterances: impl IntoIterator<Item = &'a Utterance>,
    shape: &dyn Fn(Phoneme) -> String,
) -> Vec<Cue> {
    let mut out = Vec::new();
    for u in utterances {
        append_cues(&mut out, u, shape);
    }
    out
}

/// Adds the cues of the next utterance of a stream to `cues`.
pub fn append_cues(cues: &mut Vec<Cue>, u: &Utterance, shape: &dyn Fn(Phoneme) -> String) {
    let offset = u.start();
    for p in &u.phones {
        let value = shape(p.phoneme);
        let (start, end) = (offset + p.start, offset + p.end);
        match cues.last_mut() {
            Some(last) if last.value == value => last.end = end,
            _ => cues.push(Cue { start, end, value }),
        }
    }
}

/// Preston Blair's shapes as Rhubarb names them: A closed (m b p), B clenched teeth (most
/// consonants, ee), C open (e, a), D wide open (aa), E slightly rounded (oo, er), F
/// puckered (oo in boot, w), G upper teeth on the lower lip (f v), H tongue up (l), X rest.
pub fn rhubarb_shape(p: Phoneme) -> &'static str {
    use Phoneme::*;
    match p {
        P | B | M => "A",
        F | V => "G",
        L => "H",
        Th | Dh | T | D | N | S | Z | K | G | Ng | H | Y | Sh | Zh | Ch | Jh | R | Ii | I | Ia => {
            "B"
        }
        E | A | Uh | Schwa | Ei | Ea => "C",
        Aa | O | Ai | Au => "D",
        Er | Oo | Oi => "E",
        W | U | Uu | Ou | Ua => "F",
        Silence => "X",
    }
}

/// Amazon Polly's visemes for US English (its phoneme/viseme table).
pub fn polly_viseme(p: Phoneme) -> &'static str {
    use Phoneme::*;
    match p {
        P | B | M => "p",
        T | D | N | L => "t",
        Sh | Zh | Ch | Jh => "S",
        Th | Dh => "T",
        F | V => "f",
        K | G | Ng | H => "k",
        Y | Ii | I | Ia => "i",
        R => "r",
        S | Z => "s",
        W | U | Uu | Ua => "u",
        Schwa => "@",
        A | Aa | O | Ai | Au => "a",
        E | Ei | Ea => "e",
        Er | Uh => "E",
        Ou => "o",
        Oo | Oi => "O",
        Silence => "sil",
    }
}

/// One output format of a cue list.
pub trait Exporter {
    fn write(&self, cues: &[Cue], duration: f64, out: &mut dyn Write) -> io::Result<()>;
}

/// Rhubarb Lip Sync's JSON: `{"metadata": {"duration"}, "mouthCues": [{start, end, value}]}`.
pub struct Rhubarb;

impl Exporter for Rhubarb {
    fn write(&self, cues: &[Cue], duration: f64, out: &mut dyn Write) -> io::Result<()> {
        // Fields in Rhubarb's own order.
        #[derive(serde::Serialize)]
        struct MouthCue<'a> {
            start: f64,
            end: f64,
            value: &'a str,
        }
        #[derive(serde::Serialize)]
        struct Metadata {
            duration: f64,
        }
        #[derive(serde::Serialize)]
        #[serde(rename_all = "camelCase")]
        struct Document<'a> {
            metadata: Metadata,
            mouth_cues: Vec<MouthCue<'a>>,
        }
        let mouth_cues = cues
            .iter()
            .map(|c| MouthCue {
                start: round3(c.start),
                end: round3(c.end),
                value: &c.value,
            })
            .collect();
        let doc = Document {
            metadata: Metadata {
                duration: round3(duration),
            },
            mouth_cues,
        };
        serde_json::to_writer_pretty(&mut *out, &doc)?;
        writeln!(out)
    }
}

/// Polly speech marks: one JSON object a line, time in whole milliseconds.
pub struct Polly;

impl Exporter for Polly {
    fn write(&self, cues: &[Cue], _: f64, out: &mut dyn Write) -> io::Result<()> {
        for c in cues {
            let ms = (c.start * 1000.0).round() as u64;
            writeln!(
                out,
                "{}",
                serde_json::json!({ "time": ms, "type": "viseme", "value": c.value })
            )?;
        }
        Ok(())
    }
}

/// start, end and viseme a line, tab-separated, with a header.
pub struct Tsv;

impl Exporter for Tsv {
    fn write(&self, cues: &[Cue], _: f64, out: &mut dyn Write) -> io::Result<()> {
        writeln!(out, "start\tend\tviseme")?;
        for c in cues {
            writeln!(out, "{:.3}\t{:.3}\t{}", c.start, c.end, c.value)?;
        }
        Ok(())
    }
}

fn round3(t: f64) -> f64 {
    (t * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn utt(phones: &[(&str, f64, f64)]) -> Utterance {
        crate::speech::test_utterance(phones, 0)
    }

    #[test]
    fn every_phoneme_has_a_rhubarb_shape_and_a_polly_viseme() {
        let shapes = ["A", "B", "C", "D", "E", "F", "G", "H", "X"];
        let visemes = [
            "p", "t", "S", "T", "f", "k", "i", "r", "s", "u", "@", "a", "e", "E", "o", "O", "sil",
        ];
        for p in Phoneme::all() {
            assert!(shapes.contains(&rhubarb_shape(p)), "{p}");
            assert!(visemes.contains(&polly_viseme(p)), "{p}");
        }
        assert_eq!(rhubarb_shape(Phoneme::M), "A");
        assert_eq!(polly_viseme(Phoneme::Silence), "sil");
    }

    #[test]
    fn neighbouring_phones_of_one_shape_merge() {
        let u = utt(&[
            ("sil", 0.0, 0.2),
            ("m", 0.2, 0.3),
            ("b", 0.3, 0.35),
            ("aa", 0.35, 0.6),
            ("sil", 0.6, 1.0),
        ]);
        let c = cues([&u], &|p| rhubarb_shape(p).to_owned());
        let values: Vec<&str> = c.iter().map(|c| c.value.as_str()).collect();
        assert_eq!(values, ["X", "A", "D", "X"]);
        assert_eq!((c[1].start, c[1].end), (0.2, 0.35));
    }

    #[test]
    fn formats_parse_back() {
        let u = utt(&[
            ("sil", 0.0, 0.2),
            ("m", 0.2, 0.3),
            ("aa", 0.3, 0.6),
            ("sil", 0.6, 1.0),
        ]);
        let c = cues([&u], &|p| rhubarb_shape(p).to_owned());
        let mut out = Vec::new();
        Rhubarb.write(&c, 1.0, &mut out).unwrap();
        let doc: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(doc["mouthCues"][1]["value"], "A");
        assert_eq!(doc["mouthCues"][1]["start"], 0.2);
        assert_eq!(doc["metadata"]["duration"], 1.0);
        let c = cues([&u], &|p| polly_viseme(p).to_owned());
        let mut out = Vec::new();
        Polly.write(&c, 1.0, &mut out).unwrap();
        let marks: Vec<serde_json::Value> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(marks.len(), 4);
        assert_eq!(
            (marks[2]["time"].as_u64(), marks[2]["value"].as_str()),
            (Some(300), Some("a"))
        );
        assert!(marks.iter().all(|m| m["type"] == "viseme"));
    }
}
