//! Plain `start end phone` lines in seconds, separated by tabs, commas or spaces (Audacity's
//! label export is one); `#` comments and a `start end phone` header line are skipped.

use super::{At, Error, Label, Mark, seconds};
use crate::phoneme::PhoneSet;

/// Whether `text`'s first data line is two numbers and a label.
pub fn is_tsv(text: &str) -> bool {
    data(text)
        .next()
        .is_some_and(|(_, _, f)| f.len() >= 3 && f[..2].iter().all(|x| x.parse::<f64>().is_ok()))
}

pub fn read(
    text: &str,
    _set: Option<PhoneSet>,
    _warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    data(text)
        .map(|(at, line, fields)| {
            let [start, end, name, ..] = fields[..] else {
                return Err(Error::malformed(at, "\"start end phone\"", line));
            };
            Ok(Mark {
                name: name.to_owned(),
                label: Label::Phone,
                start: seconds(start, at)?,
                end: Some(seconds(end, at)?),
                at,
            })
        })
        .collect()
}

/// The data lines with their fields: no blank or `#` lines, no header.
fn data(text: &str) -> impl Iterator<Item = (At, &str, Vec<&str>)> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| (At::Line(i + 1), l, fields(l)))
        .enumerate()
        .filter(|(n, (_, _, f))| !(*n == 0 && is_header(f)))
        .map(|(_, row)| row)
}

/// A line's fields: split at tabs or commas where it has them (so a label may be empty, or
/// hold a space), else at spaces.
fn fields(line: &str) -> Vec<&str> {
    let line = line.trim_end_matches(['\r', '\n']);
    if line.contains('\t') {
        line.split('\t').map(str::trim).collect()
    } else if line.contains(',') {
        line.split(',').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

fn is_header(fields: &[&str]) -> bool {
    fields
        .first()
        .is_some_and(|f| f.eq_ignore_ascii_case("start") || f.eq_ignore_ascii_case("begin"))
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::{Format, parse};
    use crate::phoneme::PhoneSet;

    #[test]
    fn tabs_commas_and_spaces_with_header_and_comments() {
        let expected = [("sil", 0.0, 0.12), ("h", 0.12, 0.2), ("@", 0.2, 0.29)];
        let tabs = "# hello, by hand\nstart\tend\tphone\n0.000\t0.120\t\n0.120\t0.200\thh\n0.200\t0.290\tax\n";
        assert_eq!(spans(&timings(tabs, Format::Tsv)), expected);
        let commas = "start,end,phone\n0,0.12,sil\n0.12,0.2,HH\n0.2,0.29,AH0\n";
        assert_eq!(spans(&timings(commas, Format::Tsv)), expected);
        let spaces = "0 0.12 pau\r\n0.12 0.2 hh\r\n0.2 0.29 ax\r\n";
        let t = parse(spaces.as_bytes(), None, None).unwrap();
        assert_eq!(t.format, Format::Tsv);
        assert_eq!(spans(&t), expected);
    }

    #[test]
    fn a_named_set_is_used_and_malformed_lines_name_theirs() {
        let t = parse(
            b"0 0.1 @\n0.1 0.3 i:\n",
            Some(Format::Tsv),
            Some(PhoneSet::Sampa),
        )
        .unwrap();
        assert_eq!(t.set, Some(PhoneSet::Sampa));
        assert_eq!(spans(&t), [("@", 0.0, 0.1), ("ii", 0.1, 0.3)]);
        assert_eq!(
            error("start end phone\n0 0.1 sil\n\n0.35 pau\n", Format::Tsv),
            "line 4: expected \"start end phone\", found \"0.35 pau\""
        );
    }
}
