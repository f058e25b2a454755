//! The Scheme functions miketalk defines in Festival, and the parsing of the lines they print.

use crate::phoneme::{PhoneSet, Phoneme};
use crate::speech::{Phone, Utterance, Word};

/// Sent once per process. `mt.say` synthesizes a Text utterance and prints its Segment
/// and Word relations; it first tokenizes on a throw-away utterance, because Festival 2.5
/// crashes on text that yields no words. `mt.done` ends every reply and flushes stdout.
pub const PREAMBLE: &str = r#"(define (mt.done id) (format t "MT-DONE %d\n" id) (fflush nil))
(define (mt.words text)
  (let ((u (eval (list 'Utterance 'Text text))))
    (Initialize u) (Text u) (Token_POS u) (Token u)
    (utt.relation.items u 'Word)))
(define (mt.say id text wav)
  (if (null (mt.words text))
      (format t "MT-EMPTY %d\n" id)
      (let ((u (utt.synth (eval (list 'Utterance 'Text text)))))
        (utt.save.wave u wav 'riff)
        (mapcar (lambda (s) (format t "MT-SEG %f %s\n" (item.feat s "end") (item.name s)))
                (utt.relation.items u 'Segment))
        (mapcar (lambda (w) (format t "MT-WORD %f %f %s\n"
                                    (item.feat w "word_start") (item.feat w "word_end") (item.name w)))
                (utt.relation.items u 'Word))
        (format t "MT-OK %d\n" id))))
(format t "MT-VOICES %l\n" (voice.list))
(mt.done 0)
"#;

/// What a reply lacked.
#[derive(Debug)]
pub struct Missing(pub String);

pub struct Parsed {
    pub phones: Vec<Phone>,
    pub words: Vec<Word>,
}

/// The installed voices, from `MT-VOICES (a b c)`.
pub fn parse_voices(lines: &[String]) -> Result<Vec<String>, Missing> {
    let list = lines
        .iter()
        .find_map(|l| l.strip_prefix("MT-VOICES "))
        .ok_or_else(|| Missing("Festival did not list its voices".into()))?;
    let inner = list.trim().trim_start_matches('(').trim_end_matches(')');
    Ok(inner
        .split_whitespace()
        .filter(|v| *v != "nil")
        .map(str::to_owned)
        .collect())
}

/// The voice's phone set, from `MT-PHONESET radio`.
pub fn parse_phone_set(lines: &[String]) -> Result<String, Missing> {
    lines
        .iter()
        .find_map(|l| l.strip_prefix("MT-PHONESET "))
        .map(|s| s.trim().to_owned())
        .ok_or_else(|| Missing("Festival could not load the voice".into()))
}

/// The phones and words of reply `id`; `None` if Festival found no words in the text.
pub fn parse_utterance(
    lines: &[String],
    id: u64,
    set: PhoneSet,
) -> Result<Option<Parsed>, Missing> {
    let ok = format!("MT-OK {id}");
    let empty = format!("MT-EMPTY {id}");
    if lines.contains(&empty) {
        return Ok(None);
    }
    if !lines.contains(&ok) {
        return Err(Missing("Festival's reply ended early".into()));
    }
    let mut phones = Vec::new();
    let mut words = Vec::new();
    let mut previous_end = 0.0;
    for line in lines {
        if let Some(rest) = line.strip_prefix("MT-SEG ") {
            let (end, name) = split_time(rest).ok_or_else(|| malformed(line))?;
            // A segment starts where the one before it ended; Festival stores ends only.
            let start = previous_end;
            let end = end.max(start);
            phones.push(Phone {
                phoneme: Phoneme::from_phone(set, name),
                name: name.to_owned(),
                start,
                end,
            });
            previous_end = end;
        } else if let Some(rest) = line.strip_prefix("MT-WORD ") {
            let (start, rest) = split_time(rest).ok_or_else(|| malformed(line))?;
            let (end, text) = split_time(rest).ok_or_else(|| malformed(line))?;
            words.push(Word {
                text: text.to_owned(),
                start,
                end: end.max(start),
            });
        }
    }
    if phones.is_empty() {
        return Err(Missing("Festival returned no phones".into()));
    }
    Ok(Some(Parsed { phones, words }))
}

fn malformed(line: &str) -> Missing {
    Missing(format!("malformed line {line:?}"))
}

/// Splits `"0.220000 rest of line"` into the time and the rest.
fn split_time(s: &str) -> Option<(f64, &str)> {
    let (time, rest) = s.split_once(' ')?;
    let time: f64 = time.parse().ok()?;
    time.is_finite().then_some((time.max(0.0), rest))
}

/// Festival's diphone voices write a little audio past the end of the last segment (the
/// final diphone's second half, ~20 ms for kal_diphone); the HTS voices end exactly there.
/// The audio is what is heard, so the timeline follows it: the closing silence is stretched
/// (or shortened) to end with the audio, which keeps every spoken phone where it was.
pub fn reconcile_tail(utterance: &mut Utterance) {
    let duration = utterance.duration();
    if let Some(last) = utterance.phones.last_mut() {
        if last.phoneme == Phoneme::Silence && duration > last.start {
            last.end = duration;
        } else if (last.end - duration).abs() > 0.010 {
            tracing::warn!(
                "Festival's phones end at {:.3} s but its audio at {duration:.3} s",
                last.end
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(s: &str) -> Vec<String> {
        s.lines().map(str::to_owned).collect()
    }

    #[test]
    fn parses_voices() {
        let l = lines("noise\nMT-VOICES (cmu_us_slt_arctic_hts kal_diphone)");
        assert_eq!(
            parse_voices(&l).unwrap(),
            ["cmu_us_slt_arctic_hts", "kal_diphone"]
        );
        assert!(parse_voices(&lines("MT-VOICES nil")).unwrap().is_empty());
        assert!(parse_voices(&lines("nothing")).is_err());
    }

    #[test]
    fn parses_segments_and_words() {
        let reply = lines(
            "MT-SEG 0.220000 pau\nMT-SEG 0.309652 hh\nMT-SEG 0.494148 ax\nMT-SEG 0.7 pau\n\
             MT-WORD 0.220000 0.494148 ha ha\nMT-OK 7",
        );
        let p = parse_utterance(&reply, 7, PhoneSet::Radio)
            .unwrap()
            .unwrap();
        let names: Vec<_> = p
            .phones
            .iter()
            .map(|p| (p.name.as_str(), p.phoneme.label()))
            .collect();
        assert_eq!(
            names,
            [("pau", "sil"), ("hh", "h"), ("ax", "@"), ("pau", "sil")]
        );
        assert_eq!(p.phones[0].start, 0.0);
        assert_eq!(p.phones[1].start, 0.22);
        assert_eq!(p.phones[2].end, 0.494148);
        assert_eq!(
            p.words,
            [Word {
                text: "ha ha".into(),
                start: 0.22,
                end: 0.494148
            }]
        );
    }

    #[test]
    fn empty_wrong_id_and_malformed_replies() {
        assert!(
            parse_utterance(&lines("MT-EMPTY 3"), 3, PhoneSet::Radio)
                .unwrap()
                .is_none()
        );
        assert!(parse_utterance(&lines("MT-SEG 0.1 pau\nMT-OK 2"), 3, PhoneSet::Radio).is_err());
        assert!(parse_utterance(&lines("MT-SEG x pau\nMT-OK 3"), 3, PhoneSet::Radio).is_err());
        assert!(parse_utterance(&lines("MT-SEG NaN pau\nMT-OK 3"), 3, PhoneSet::Radio).is_err());
        assert!(parse_utterance(&lines("MT-OK 3"), 3, PhoneSet::Radio).is_err());
    }

    #[test]
    fn times_never_run_backwards() {
        let reply = lines("MT-SEG 0.3 pau\nMT-SEG 0.2 hh\nMT-OK 1");
        let p = parse_utterance(&reply, 1, PhoneSet::Radio)
            .unwrap()
            .unwrap();
        assert_eq!((p.phones[1].start, p.phones[1].end), (0.3, 0.3));
    }

    #[test]
    fn tail_silence_follows_the_audio() {
        let mut u = Utterance {
            text: String::new(),
            phones: vec![Phone {
                name: "pau".into(),
                phoneme: Phoneme::Silence,
                start: 0.5,
                end: 0.98,
            }],
            words: Vec::new(),
            sample_rate: 100,
            samples: vec![0; 100],
            offset: 0,
        };
        reconcile_tail(&mut u);
        assert_eq!(u.phones[0].end, 1.0);
    }
}
