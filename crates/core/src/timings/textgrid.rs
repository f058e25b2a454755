//! Praat TextGrids, long and short form: the tier named `phones` (as the Montreal Forced
//! Aligner names it, or WebMAUS's `MAU`), else the interval tier whose labels map best.
//!
//! Both forms hold the same numbers, strings and `<flags>` in the same order; the long form
//! only adds labels (`xmin =`, `intervals [3]:`) between them. So one tokenizer that drops
//! the labels reads both, as Praat's own reader does.

use super::{At, Error, ErrorKind, Label, Mark, checked};
use crate::phoneme::{PhoneSet, Phoneme};

pub fn read(
    text: &str,
    set: Option<PhoneSet>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    let mut tiers = tiers(text)?;
    tiers.retain(|t| !t.marks.is_empty());
    let named = tiers.iter().position(|t| {
        let name = t.name.trim().to_lowercase();
        name == "phones" || name == "phone" || name == "mau" || name.ends_with(" - phones")
    });
    let chosen = match named {
        Some(i) => i,
        None => {
            let best = (0..tiers.len()).max_by(|&a, &b| {
                score(&tiers[a], set)
                    .partial_cmp(&score(&tiers[b], set))
                    // Equal scores: the earlier tier, as max_by keeps the last maximum.
                    .unwrap_or(std::cmp::Ordering::Equal)
                    .then(b.cmp(&a))
            });
            let Some(best) = best else {
                return Err(Error::new(ErrorKind::Empty));
            };
            if tiers.len() > 1 {
                warnings.push(format!(
                    "no tier is named \"phones\": read tier {:?}, whose labels are most like phones",
                    tiers[best].name
                ));
            }
            best
        }
    };
    Ok(tiers.swap_remove(chosen).marks)
}

/// How much of a tier's labels are phones: the share of its non-silent labels that the
/// set (named, or the tier's best) knows, then how many there are.
fn score(tier: &Tier, set: Option<PhoneSet>) -> (f64, usize) {
    let labels: Vec<&str> = tier
        .marks
        .iter()
        .map(|m| m.name.as_str())
        .filter(|l| !Phoneme::is_silence(l))
        .collect();
    let set = set.unwrap_or_else(|| PhoneSet::detect(labels.iter().copied()));
    let known = labels
        .iter()
        .filter(|l| Phoneme::lookup(set, l).is_some())
        .count();
    (known as f64 / labels.len().max(1) as f64, known)
}

struct Tier {
    name: String,
    marks: Vec<Mark>,
}

/// Every interval tier of the TextGrid, with its intervals as marks; point tiers are read
/// past.
fn tiers(text: &str) -> Result<Vec<Tier>, Error> {
    const HEADER: &str = "File type = \"ooTextFile\"";
    // Checked before the tokens, so that another format's file is told as such.
    let first = text.lines().enumerate().find(|(_, l)| !l.trim().is_empty());
    match first {
        Some((_, line)) if line.contains("\"ooTextFile") => {}
        Some((i, line)) => return Err(Error::malformed(At::Line(i + 1), HEADER, line)),
        None => return Err(Error::new(ErrorKind::Empty)),
    }
    let mut c = Cursor::new(tokenize(text)?);
    c.string(HEADER)?;
    let (class, at) = c.string("the object class \"TextGrid\"")?;
    if class != "TextGrid" {
        return Err(Error::malformed(
            at,
            "the object class \"TextGrid\"",
            &class,
        ));
    }
    c.number("the TextGrid's xmin")?;
    c.number("the TextGrid's xmax")?;
    let count = match c.next("<exists> or <absent>")? {
        (Token::Flag(f), _) if f == "<exists>" => c.count("the number of tiers")?,
        (Token::Flag(f), _) if f == "<absent>" => 0,
        (t, at) => return Err(Error::malformed(at, "<exists> or <absent>", &t.text())),
    };
    let mut tiers = Vec::new();
    for _ in 0..count {
        let (class, at) = c.string("a tier's class")?;
        let (name, _) = c.string("a tier's name")?;
        c.number("a tier's xmin")?;
        c.number("a tier's xmax")?;
        let n = c.count("a tier's number of intervals")?;
        match class.as_str() {
            "IntervalTier" => {
                let mut marks = Vec::new();
                for _ in 0..n {
                    let (start, at) = c.number("an interval's xmin")?;
                    let (end, end_at) = c.number("an interval's xmax")?;
                    let (label, _) = c.string("an interval's text")?;
                    marks.push(Mark {
                        name: label.trim().to_owned(),
                        label: Label::Phone,
                        start: checked(start, at)?,
                        end: Some(checked(end, end_at)?),
                        at,
                    });
                }
                tiers.push(Tier { name, marks });
            }
            "TextTier" => {
                for _ in 0..n {
                    c.number("a point's time")?;
                    c.string("a point's mark")?;
                }
            }
            _ => {
                return Err(Error::malformed(
                    at,
                    "\"IntervalTier\" or \"TextTier\"",
                    &class,
                ));
            }
        }
    }
    Ok(tiers)
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Number(f64, String),
    Str(String),
    Flag(String),
}

impl Token {
    /// The token as the file wrote it, for an error.
    fn text(&self) -> String {
        match self {
            Token::Number(_, raw) => raw.clone(),
            Token::Str(s) => format!("\"{s}\""),
            Token::Flag(f) => f.clone(),
        }
    }
}

/// The long form's labels: words, `=`, and anything ending in `:` (`item []:`,
/// `intervals [2]:`, `intervals:`) or in brackets.
fn is_label(run: &str) -> bool {
    const WORDS: &[&str] = &[
        "File",
        "type",
        "Object",
        "class",
        "xmin",
        "xmax",
        "tiers?",
        "size",
        "item",
        "name",
        "intervals",
        "points",
        "text",
        "mark",
        "number",
        "time",
    ];
    run == "=" || run.ends_with(':') || run.starts_with('[') || WORDS.contains(&run)
}

fn tokenize(text: &str) -> Result<Vec<(Token, At)>, Error> {
    let mut tokens = Vec::new();
    let mut line = 1;
    let mut chars = text.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            if c == '\n' {
                line += 1;
            }
            chars.next();
        } else if c == '!' {
            // A comment, to the end of the line.
            while chars.next_if(|&c| c != '\n').is_some() {}
        } else if c == '"' {
            let at = At::Line(line);
            chars.next();
            let mut s = String::new();
            loop {
                match chars.next() {
                    // A doubled quote is a quote inside the text.
                    Some('"') if chars.next_if_eq(&'"').is_some() => s.push('"'),
                    Some('"') => break,
                    Some(c) => {
                        if c == '\n' {
                            line += 1;
                        }
                        s.push(c);
                    }
                    None => {
                        return Err(Error::malformed(at, "a closing quote", &format!("\"{s}")));
                    }
                }
            }
            tokens.push((Token::Str(s), at));
        } else {
            let mut run = String::new();
            while let Some(c) = chars.next_if(|&c| !c.is_whitespace() && c != '"') {
                run.push(c);
            }
            let at = At::Line(line);
            if let Ok(x) = run.parse::<f64>() {
                tokens.push((Token::Number(x, run), at));
            } else if run.starts_with('<') && run.ends_with('>') {
                tokens.push((Token::Flag(run), at));
            } else if !is_label(&run) {
                return Err(Error::malformed(
                    at,
                    "a number, a quoted text or a label",
                    &run,
                ));
            }
        }
    }
    Ok(tokens)
}

struct Cursor {
    tokens: std::vec::IntoIter<(Token, At)>,
    last: At,
}

impl Cursor {
    fn new(tokens: Vec<(Token, At)>) -> Cursor {
        Cursor {
            tokens: tokens.into_iter(),
            last: At::Line(1),
        }
    }

    fn next(&mut self, what: &'static str) -> Result<(Token, At), Error> {
        match self.tokens.next() {
            Some((t, at)) => {
                self.last = at;
                Ok((t, at))
            }
            None => Err(Error::malformed(self.last, what, "the end of the file")),
        }
    }

    fn number(&mut self, what: &'static str) -> Result<(f64, At), Error> {
        match self.next(what)? {
            (Token::Number(x, _), at) => Ok((x, at)),
            (t, at) => Err(Error::malformed(at, what, &t.text())),
        }
    }

    fn count(&mut self, what: &'static str) -> Result<usize, Error> {
        match self.next(what)? {
            (Token::Number(_, raw), at) => {
                raw.parse().map_err(|_| Error::malformed(at, what, &raw))
            }
            (t, at) => Err(Error::malformed(at, what, &t.text())),
        }
    }

    fn string(&mut self, what: &'static str) -> Result<(String, At), Error> {
        match self.next(what)? {
            (Token::Str(s), at) => Ok((s, at)),
            (t, at) => Err(Error::malformed(at, what, &t.text())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::{Format, parse};
    use crate::phoneme::PhoneSet;

    /// "hello", aligned by MFA 3 with its english_us_arpa model, as it writes it.
    const MFA_LONG: &str = r#"File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0 
xmax = 0.82 
tiers? <exists> 
size = 2 
item []: 
    item [1]:
        class = "IntervalTier" 
        name = "words" 
        xmin = 0 
        xmax = 0.82 
        intervals: size = 3 
        intervals [1]:
            xmin = 0 
            xmax = 0.12 
            text = "" 
        intervals [2]:
            xmin = 0.12 
            xmax = 0.65 
            text = "hello" 
        intervals [3]:
            xmin = 0.65 
            xmax = 0.82 
            text = "" 
    item [2]:
        class = "IntervalTier" 
        name = "phones" 
        xmin = 0 
        xmax = 0.82 
        intervals: size = 6 
        intervals [1]:
            xmin = 0 
            xmax = 0.12 
            text = "" 
        intervals [2]:
            xmin = 0.12 
            xmax = 0.2 
            text = "HH" 
        intervals [3]:
            xmin = 0.2 
            xmax = 0.29 
            text = "AH0" 
        intervals [4]:
            xmin = 0.29 
            xmax = 0.41 
            text = "L" 
        intervals [5]:
            xmin = 0.41 
            xmax = 0.65 
            text = "OW1" 
        intervals [6]:
            xmin = 0.65 
            xmax = 0.82 
            text = "sil" 
"#;

    #[test]
    fn mfa_long_form_reads_the_phones_tier() {
        let t = timings(MFA_LONG, Format::TextGrid);
        assert_eq!(t.set, Some(PhoneSet::Arpabet));
        assert_eq!(spans(&t), HELLO);
        assert_eq!(t.phones[2].name, "AH0");
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    }

    #[test]
    fn short_form_with_a_point_tier_and_doubled_quotes() {
        // Praat's "Save as short text file": a word tier, a point tier, an IPA tier not
        // named "phones", picked because its labels map.
        let short = "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\n0\n0.5\n<exists>\n3\n\
            \"IntervalTier\"\n\"words\"\n0\n0.5\n1\n0\n0.5\n\"say \"\"ah\"\"\"\n\
            \"TextTier\"\n\"beats\"\n0\n0.5\n1\n0.25\n\"x\"\n\
            \"IntervalTier\"\n\"segments\"\n0\n0.5\n3\n0\n0.1\n\"\"\n0.1\n0.3\n\"s\"\n0.3\n0.5\n\"eɪ\"\n";
        let t = timings(short, Format::TextGrid);
        assert_eq!(t.set, Some(PhoneSet::Ipa));
        assert_eq!(
            spans(&t),
            [("sil", 0.0, 0.1), ("s", 0.1, 0.3), ("ei", 0.3, 0.5)]
        );
        assert_eq!(
            t.warnings,
            [
                "no tier is named \"phones\": read tier \"segments\", whose labels are most like phones"
            ]
        );
    }

    #[test]
    fn utf16_as_praat_saves_it() {
        let mut bytes = vec![0xFF, 0xFE];
        let text = MFA_LONG.replace("\"AH0\"", "\"ə\"");
        bytes.extend(text.encode_utf16().flat_map(u16::to_le_bytes));
        let t = parse(&bytes, Some(Format::TextGrid), Some(PhoneSet::Arpabet)).unwrap();
        // ə is no ARPAbet phone: shown as the fallback with a warning.
        assert_eq!(t.phones[2].name, "ə");
        assert!(
            t.warnings[0].starts_with("unknown arpabet phones"),
            "{:?}",
            t.warnings
        );
        let t = parse(&bytes, None, None).unwrap();
        assert_eq!(t.format, Format::TextGrid);
    }

    #[test]
    fn malformed_textgrids_name_the_line() {
        let bad = MFA_LONG.replace("xmax = 0.29 ", "xmax = abc ");
        assert_eq!(
            error(&bad, Format::TextGrid),
            "line 43: expected a number, a quoted text or a label, found \"abc\""
        );
        let cut = &MFA_LONG[..MFA_LONG.find("intervals [5]").unwrap()];
        assert_eq!(
            error(cut, Format::TextGrid),
            "line 48: expected an interval's xmin, found \"the end of the file\""
        );
        assert_eq!(
            error(
                "File type = \"ooTextFile\"\nObject class = \"TextGrid",
                Format::TextGrid
            ),
            "line 2: expected a closing quote, found \"\\\"TextGrid\""
        );
        assert_eq!(
            error("0 1 sil\n", Format::TextGrid),
            "line 1: expected File type = \"ooTextFile\", found \"0 1 sil\""
        );
        let backwards = MFA_LONG.replace("xmax = 0.41 ", "xmax = 0.25 ");
        assert_eq!(
            error(&backwards, Format::TextGrid),
            "line 46: it ends at 0.25 s, before it starts at 0.29 s"
        );
    }
}
