//! Splits long text into sentences, and over-long sentences into clauses, so that Festival
//! gets one utterance at a time and the first one is spoken before the last is read.

/// The longest chunk handed to Festival in one utterance, in bytes. Longer sentences are
/// cut at their last clause break (`,` `;` `:` or a dash) inside the limit, else at the last
/// space, else at the last character boundary.
pub const MAX_CHUNK_BYTES: usize = 300;

/// Abbreviations that end in a full stop without ending the sentence: titles and the like,
/// which precede a capitalised name. Lower case, without the stop.
const ABBREVIATIONS: &[&str] = &[
    "mr", "mrs", "ms", "dr", "prof", "sr", "jr", "st", "mt", "gen", "col", "capt", "lt", "sgt",
    "rev", "gov", "sen", "rep", "no", "nos", "fig", "vs", "etc", "approx", "dept", "inc", "ltd",
    "co", "corp", "jan", "feb", "mar", "apr", "jun", "jul", "aug", "sep", "sept", "oct", "nov",
    "dec",
];

/// An iterator over the sentences (or clauses) of a text, trimmed and never empty.
#[derive(Debug, Clone)]
pub struct Sentences<'a> {
    text: &'a str,
    pos: usize,
}

impl<'a> Sentences<'a> {
    pub fn new(text: &'a str) -> Self {
        Sentences { text, pos: 0 }
    }

    /// How many bytes of the text have been handed out so far.
    pub fn consumed(&self) -> usize {
        self.pos
    }
}

impl<'a> Iterator for Sentences<'a> {
    type Item = &'a str;

    fn next(&mut self) -> Option<&'a str> {
        let rest = &self.text[self.pos..];
        let start = self.pos + (rest.len() - rest.trim_start().len());
        if start == self.text.len() {
            self.pos = start;
            return None;
        }
        let window_end = floor_char_boundary(self.text, start + MAX_CHUNK_BYTES);
        let end = sentence_end(self.text, start, window_end)
            .unwrap_or_else(|| clause_end(self.text, start, window_end));
        self.pos = end;
        Some(self.text[start..end].trim_end())
    }
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    if i >= s.len() {
        return s.len();
    }
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn is_terminator(c: char) -> bool {
    matches!(c, '.' | '!' | '?' | '…')
}

fn is_closer(c: char) -> bool {
    matches!(c, '"' | '\'' | ')' | ']' | '}' | '’' | '”' | '»')
}

/// The end (exclusive) of the sentence starting at `start`, if it ends before `limit`
/// (or the text ends there).
fn sentence_end(text: &str, start: usize, limit: usize) -> Option<usize> {
    let bytes = text.as_bytes();
    let mut iter = text[start..]
        .char_indices()
        .map(|(i, c)| (start + i, c))
        .peekable();
    while let Some((i, c)) = iter.next() {
        if i >= limit {
            return None;
        }
        // A blank line ends a paragraph, and with it a sentence.
        if c == '\n' {
            let after = &text[i + 1..];
            let blank = after.trim_start_matches([' ', '\t', '\r']);
            if blank.starts_with('\n') {
                return Some(i);
            }
        }
        if !is_terminator(c) {
            continue;
        }
        let mut end = i + c.len_utf8();
        while let Some(&(j, d)) = iter.peek() {
            if is_terminator(d) || is_closer(d) {
                end = j + d.len_utf8();
                iter.next();
            } else {
                break;
            }
        }
        let next_is_space = end == text.len() || text[end..].starts_with(char::is_whitespace);
        if !next_is_space || end > limit && end != text.len() {
            continue;
        }
        if !ends_sentence(text, start, i, c, end) {
            continue;
        }
        debug_assert!(end <= bytes.len());
        return Some(end);
    }
    // The text ended inside the window: the rest is one sentence.
    (text.len() <= limit).then_some(text.len())
}

/// Whether the terminator `c` at `at` (its run ending at `end`) ends a sentence: not when
/// lower case follows (`"Why?" she asked`), nor when a full stop ends an abbreviation or
/// an initial.
fn ends_sentence(text: &str, start: usize, at: usize, c: char, end: usize) -> bool {
    let next = text[end..].trim_start().chars().next();
    if matches!(next, Some(n) if n.is_lowercase() || n.is_ascii_digit()) {
        return false;
    }
    if c != '.' {
        return true;
    }
    let dot = at;
    let word_start = text[start..dot]
        .rfind(char::is_whitespace)
        .map_or(start, |i| start + i + 1);
    let word = text[word_start..dot].trim_start_matches(|c: char| !c.is_alphanumeric());
    let lower = word.to_lowercase();
    let initials = !word.is_empty()
        && word
            .split('.')
            .all(|part| part.chars().count() == 1 && part.chars().all(char::is_alphabetic));
    !(initials || ABBREVIATIONS.contains(&lower.as_str()))
}

/// Where to cut a sentence that does not end before `limit`: after the last clause break,
/// else at the last space, else at `limit` itself (a char boundary).
fn clause_end(text: &str, start: usize, limit: usize) -> usize {
    let window = &text[start..limit];
    let mut last_clause = None;
    let mut last_space = None;
    let mut prev: Option<(usize, char)> = None;
    for (i, c) in window.char_indices() {
        if c.is_whitespace() {
            if let Some((p, pc)) = prev
                && matches!(pc, ',' | ';' | ':' | '-' | '–' | '—')
            {
                last_clause = Some(p + pc.len_utf8());
            }
            if i > 0 {
                last_space = Some(i);
            }
        }
        prev = Some((i, c));
    }
    let cut = last_clause.or(last_space).unwrap_or(window.len());
    // A cut must make progress even for a window of one wide character.
    let cut = if cut == 0 {
        window.chars().next().map_or(0, char::len_utf8)
    } else {
        cut
    };
    start + cut
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(text: &str) -> Vec<&str> {
        Sentences::new(text).collect()
    }

    #[test]
    fn splits_at_terminators() {
        assert_eq!(
            split("Hello world. How are you? Fine!  Thanks…"),
            ["Hello world.", "How are you?", "Fine!", "Thanks…"]
        );
    }

    #[test]
    fn keeps_closing_quotes_and_runs() {
        assert_eq!(
            split("He said \"stop.\" Then?! \"Why?\" she asked."),
            ["He said \"stop.\"", "Then?!", "\"Why?\" she asked."]
        );
    }

    #[test]
    fn abbreviations_initials_and_numbers_do_not_split() {
        assert_eq!(
            split("Dr. Smith met J. R. Jones at 3.30 p.m. today. The U.S.A. is big."),
            [
                "Dr. Smith met J. R. Jones at 3.30 p.m. today.",
                "The U.S.A. is big."
            ]
        );
        assert_eq!(split("Pi is 3.14159 roughly."), ["Pi is 3.14159 roughly."]);
        assert_eq!(split("Use e.g. this one."), ["Use e.g. this one."]);
    }

    #[test]
    fn blank_lines_end_sentences_single_newlines_do_not() {
        assert_eq!(
            split("A title\n\nThe text goes\non here"),
            ["A title", "The text goes\non here"]
        );
    }

    #[test]
    fn empty_and_whitespace_give_nothing() {
        assert!(split("").is_empty());
        assert!(split(" \n\t ").is_empty());
    }

    #[test]
    fn long_sentences_are_cut_at_clauses_then_spaces() {
        let clause = "one two three four five six seven eight nine ten, ";
        let text = clause.repeat(20);
        let parts = split(&text);
        assert!(parts.len() > 1);
        for p in &parts {
            assert!(p.len() <= MAX_CHUNK_BYTES, "{} bytes", p.len());
            assert!(p.ends_with(','), "{p:?} not cut at a clause break");
        }
        let words = "word ".repeat(200);
        for p in split(&words) {
            assert!(p.len() <= MAX_CHUNK_BYTES && p.ends_with("word"), "{p:?}");
        }
    }

    #[test]
    fn a_huge_word_is_cut_at_char_boundaries() {
        let text = "é".repeat(1000);
        let parts = split(&text);
        assert_eq!(parts.concat(), text);
        assert!(parts.iter().all(|p| p.len() <= MAX_CHUNK_BYTES));
    }

    #[test]
    fn nothing_is_lost() {
        let text = "First one. Second, with a clause; and more! ".repeat(500) + "tail";
        let joined: String = split(&text).join(" ");
        let squash = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
        assert_eq!(squash(&joined), squash(&text));
    }

    #[test]
    fn consumed_advances_lazily() {
        let text = "One. Two. Three.";
        let mut s = Sentences::new(text);
        assert_eq!(s.next(), Some("One."));
        assert_eq!(s.consumed(), 4);
        assert_eq!(s.by_ref().count(), 2);
        assert_eq!(s.consumed(), text.len());
    }

    #[test]
    fn a_megabyte_splits_quickly_into_bounded_chunks() {
        let text = "The quick brown fox jumps over the lazy dog. ".repeat(24_000);
        assert!(text.len() > 1_000_000);
        let n = Sentences::new(&text)
            .inspect(|s| assert!(s.len() <= MAX_CHUNK_BYTES))
            .count();
        assert_eq!(n, 24_000);
    }
}
