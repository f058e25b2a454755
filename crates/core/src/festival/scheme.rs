//! How miketalk talks to Festival's Scheme interpreter: text becomes a string literal that
//! the reader can only take as data, and the few forms miketalk sends are built here.

use unicode_normalization::UnicodeNormalization;
use unicode_normalization::char::is_combining_mark;

/// Renders `text` as a Scheme string literal whose contents Festival can only read as data.
///
/// The literal holds printable ASCII alone: `"` and `\` are escaped (the only two
/// characters SIOD's string reader treats specially), control characters and line breaks
/// become spaces, accented Latin letters lose their accents, typographic punctuation
/// becomes its ASCII twin, and whatever else Festival could not pronounce (emoji,
/// non-Latin scripts) becomes a space. No character sequence can end the literal early.
pub fn text_literal(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    out.push('"');
    for c in text.chars() {
        push_ascii(c, &mut out);
    }
    out.push('"');
    out
}

/// Why a text is refused when it holds nothing the voices can say: one sentence, used both
/// before synthesis (no letter or digit they could pronounce) and after (no phone came
/// back).
pub const UNSPEAKABLE: &str = "the text has nothing the English voices can speak: \
    it needs Latin letters or digits (English words, numbers)";

/// Whether `text`, once rendered by [`text_literal`], holds anything Festival would turn
/// into words. Festival 2.5 crashes on an utterance of punctuation alone, so such text is
/// never sent.
pub fn is_speakable(text: &str) -> bool {
    let mut buf = String::new();
    text.chars().any(|c| {
        buf.clear();
        push_ascii(c, &mut buf);
        buf.bytes().any(|b| b.is_ascii_alphanumeric())
    })
}

fn push_ascii(c: char, out: &mut String) {
    match c {
        '"' | '\\' => {
            out.push('\\');
            out.push(c);
        }
        ' '..='~' => out.push(c),
        c if c.is_control() || c.is_whitespace() => out.push(' '),
        '\u{2018}' | '\u{2019}' | '\u{201A}' | '\u{2032}' => out.push('\''),
        '\u{201C}' | '\u{201D}' | '\u{201E}' | '\u{00AB}' | '\u{00BB}' => out.push_str("\\\""),
        '\u{2010}'..='\u{2013}' => out.push('-'),
        '\u{2014}' | '\u{2015}' => out.push_str(", "),
        '\u{2026}' => out.push_str("..."),
        'ß' => out.push_str("ss"),
        'æ' => out.push_str("ae"),
        'Æ' => out.push_str("AE"),
        'œ' => out.push_str("oe"),
        'Œ' => out.push_str("OE"),
        'ø' => out.push('o'),
        'Ø' => out.push('O'),
        'ł' => out.push('l'),
        'Ł' => out.push('L'),
        'đ' | 'ð' => out.push('d'),
        'Đ' | 'Ð' => out.push('D'),
        'þ' => out.push_str("th"),
        'Þ' => out.push_str("Th"),
        c => {
            // An accented letter decomposes into its ASCII base and combining marks, a
            // compatibility form (full-width, ligature, fraction) into its plain letters.
            let mut any = false;
            for d in c.nfkd() {
                if d.is_ascii_alphanumeric() {
                    out.push(d);
                    any = true;
                } else if !is_combining_mark(d) {
                    out.push(' ');
                    any = true;
                }
            }
            if !any {
                out.push(' ');
            }
        }
    }
}

/// Renders a file path of miketalk's own (a temporary file) as a Scheme string literal.
/// Returns `None` when the path holds anything but printable ASCII, which
/// [`text_literal`] would alter.
pub fn path_literal(path: &std::path::Path) -> Option<String> {
    let s = path.to_str()?;
    if !s.bytes().all(|b| (b' '..=b'~').contains(&b)) {
        return None;
    }
    Some(text_literal(s))
}

/// Whether `name` can be a Festival voice: voice names become part of a function name
/// (`voice_NAME`), so only letters, digits and underscores are allowed.
pub fn is_voice_name(name: &str) -> bool {
    !name.is_empty() && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads a literal back the way SIOD's reader does: returns the string's contents and
    /// whatever follows the closing quote.
    fn read_back(literal: &str) -> (String, &str) {
        let mut chars = literal.char_indices();
        assert_eq!(chars.next(), Some((0, '"')));
        let mut out = String::new();
        while let Some((i, c)) = chars.next() {
            match c {
                '\\' => out.push(chars.next().expect("escape at end").1),
                '"' => return (out, &literal[i + 1..]),
                c => out.push(c),
            }
        }
        panic!("unterminated literal {literal:?}");
    }

    #[test]
    fn hostile_text_stays_inside_the_literal() {
        let hostile = [
            r#"") (system "touch /tmp/x") (""#,
            r#"\") (system \"touch /tmp/x\") (\""#,
            "hello\"\n(system \"touch /tmp/x\")\n\"",
            "trailing backslash \\",
            "\\\\\\\"",
            "nul \0 and eot \u{4} and esc \u{1b}",
            "“curly” «angled» „low“",
        ];
        for text in hostile {
            let lit = text_literal(text);
            let (contents, rest) = read_back(&lit);
            assert_eq!(rest, "", "{text:?} escaped the literal: {lit}");
            assert!(
                contents.bytes().all(|b| (b' '..=b'~').contains(&b)),
                "{lit}"
            );
        }
    }

    #[test]
    fn plain_text_is_unchanged() {
        let text = "It's 3.5 km (about 2 miles); isn't it?";
        assert_eq!(read_back(&text_literal(text)).0, text);
    }

    #[test]
    fn quotes_and_backslashes_survive_as_characters() {
        let (contents, _) = read_back(&text_literal(r#"say "hi" \o/"#));
        assert_eq!(contents, r#"say "hi" \o/"#);
    }

    #[test]
    fn non_ascii_is_transliterated_or_dropped() {
        let (contents, _) = read_back(&text_literal("Café naïve Straße — “ok”…\u{1F600}日本"));
        assert_eq!(contents, "Cafe naive Strasse ,  \"ok\"...   ");
    }

    #[test]
    fn compatibility_forms_become_plain_letters() {
        let (contents, _) = read_back(&text_literal("ＡＢＣ ﬁne ½"));
        assert_eq!(contents, "ABC fine 1 2");
    }

    #[test]
    fn speakable_needs_a_letter_or_digit() {
        assert!(is_speakable("a"));
        assert!(is_speakable("  42 "));
        assert!(is_speakable("é"));
        for text in [
            "",
            "   ",
            "!!!",
            "\"",
            "...",
            "(",
            "\u{1F600}",
            "日本語",
            "— …",
            "Привет мир",
            "שלום",
            "مرحبا",
            "你好世界",
            "٣ ٤",
        ] {
            assert!(!is_speakable(text), "{text:?}");
        }
    }

    #[test]
    fn voice_names_are_identifiers() {
        assert!(is_voice_name("kal_diphone"));
        assert!(is_voice_name("cmu_us_slt_arctic_hts"));
        for bad in ["", "kal diphone", "x)(system \"ls\")", "a-b", "é"] {
            assert!(!is_voice_name(bad), "{bad:?}");
        }
    }

    #[test]
    fn paths_outside_printable_ascii_are_refused() {
        assert_eq!(
            path_literal(std::path::Path::new("/tmp/a\"b.wav")).as_deref(),
            Some(r#""/tmp/a\"b.wav""#)
        );
        assert_eq!(path_literal(std::path::Path::new("/tmp/é.wav")), None);
    }
}
