//! `.lab` label files: HTK/HTS (`start end label [score …]` in 100-ns units, full-context
//! labels reduced to their phone) and Festival's (a header to a `#` line, then end times).

use super::{At, Error, Label, Mark, seconds};
use crate::phoneme::PhoneSet;

/// HTK's time unit: 100 ns.
const HTK_UNITS_PER_SECOND: f64 = 10_000_000.0;

/// Whether `text` looks like a `.lab` file: Festival's header, or HTK's integer times.
pub fn is_lab(text: &str) -> bool {
    if festival_body(text).is_some() {
        return true;
    }
    let mut data = text.lines().filter(|l| !l.trim().is_empty());
    data.next().is_some_and(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        f.len() >= 3 && f[..2].iter().all(|x| x.parse::<u64>().is_ok())
    })
}

pub fn read(
    text: &str,
    _set: Option<PhoneSet>,
    _warnings: &mut Vec<String>,
) -> Result<Vec<Mark>, Error> {
    match festival_body(text) {
        Some(first) => festival(text, first),
        None => htk(text),
    }
}

/// The line index after Festival's header (`separator ;`, `nfields 1`, then `#`), if any.
fn festival_body(text: &str) -> Option<usize> {
    text.lines()
        .take(32)
        .position(|l| l.trim() == "#")
        .map(|i| i + 1)
}

/// Festival's `utt.save.segs`: `end colour label`, the end in seconds; each phone starts
/// where the one before ends, the first at 0.
fn festival(text: &str, first: usize) -> Result<Vec<Mark>, Error> {
    const EXPECTED: &str = "\"end colour phone\"";
    let mut marks = Vec::new();
    let mut start = 0.0;
    for (i, line) in text.lines().enumerate().skip(first) {
        let at = At::Line(i + 1);
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (end, name) = match fields[..] {
            [] => continue,
            // Some writers leave the colour out.
            [end, name] | [end, _, name, ..] => (end, name),
            _ => return Err(Error::malformed(at, EXPECTED, line)),
        };
        let end = seconds(end, at)?;
        marks.push(Mark {
            name: name.to_owned(),
            label: Label::Phone,
            start,
            end: Some(end),
            at,
        });
        start = end;
    }
    Ok(marks)
}

/// HTK's `start end label`: integer times are 100-ns units; a file with a decimal point
/// in its times is in seconds (WaveSurfer and Audacity write these too as `.lab`).
fn htk(text: &str) -> Result<Vec<Mark>, Error> {
    const EXPECTED: &str = "\"start end phone\"";
    let rows: Vec<(At, &str, Vec<&str>)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (At::Line(i + 1), l, l.split_whitespace().collect::<Vec<_>>()))
        .filter(|(_, _, f)| !f.is_empty())
        .collect();
    let in_seconds = rows
        .iter()
        .any(|(_, _, f)| f.iter().take(2).any(|x| x.contains(['.', 'e', 'E'])));
    let unit = if in_seconds {
        1.0
    } else {
        HTK_UNITS_PER_SECOND
    };
    rows.into_iter()
        .map(|(at, line, f)| {
            let [start, end, label, ..] = f[..] else {
                return Err(Error::malformed(at, EXPECTED, line));
            };
            Ok(Mark {
                name: phone_of(label).to_owned(),
                label: Label::Phone,
                start: seconds(start, at)? / unit,
                end: Some(seconds(end, at)? / unit),
                at,
            })
        })
        .collect()
}

/// The phone of an HTS full-context label (`x^pau-hh+ax=l@…`: the one between `-` and
/// `+`), or the label itself.
fn phone_of(label: &str) -> &str {
    let Some((left, rest)) = label.split_once('-') else {
        return label;
    };
    match rest.split_once('+') {
        Some((phone, _)) if left.contains('^') => phone,
        _ => label,
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::{Format, parse};
    use super::*;

    #[test]
    fn htk_times_are_100_ns_units_and_extra_columns_are_ignored() {
        let lab = "0 1200000 sil -512.3\n1200000 2000000 hh -80.1 HELLO\n2000000 2900000 ax\n2900000 4100000 l\n4100000 6500000 ow\n6500000 8200000 sil\n";
        let t = timings(lab, Format::Lab);
        assert_eq!(spans(&t), HELLO);
    }

    #[test]
    fn hts_full_context_labels_give_their_phone() {
        let lab = "0 1200000 x^x-pau+hh=ax@x_x/A:0_0_0/B:x-x-x@x-x&x-x#x-x$x-x!x-x;x-x|x\n\
            1200000 2000000 x^pau-hh+ax=l@1_2/A:0_0_0/B:1-0-2@1-1&1-2#1-1$1-1!0-1;0-1|0\n\
            2000000 2900000 pau^hh-ax+l=ow@2_1/A:0_0_0/B:1-0-2@1-1&1-2#1-1$1-1!0-1;0-1|0\n";
        let t = timings(lab, Format::Lab);
        let names: Vec<_> = t.phones.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["pau", "hh", "ax"]);
        assert_eq!(spans(&t)[2], ("@", 0.2, 0.29));
        assert_eq!(phone_of("a-b"), "a-b");
    }

    #[test]
    fn festival_lab_has_end_times_after_its_header() {
        // What `festival -b '(voice_kal_diphone)' '(set! utt (utt.synth (Utterance Text
        // "Hello, Bob.")))' '(utt.save.segs utt "hello.lab")'` writes.
        let lab = "#\n0.2200 100 pau\n0.2871 100 hh\n0.3294 100 ax\n0.4111 100 l\n0.5615 100 ow\n0.6692 100 b\n0.8341 100 aa\n0.9293 100 b\n1.1493 100 pau\n";
        assert!(is_lab(lab));
        let t = timings(lab, Format::Lab);
        assert_eq!(t.set, Some(PhoneSet::Arpabet));
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.22),
                ("h", 0.22, 0.2871),
                ("@", 0.2871, 0.3294),
                ("l", 0.3294, 0.4111),
                ("ou", 0.4111, 0.5615),
                ("b", 0.5615, 0.6692),
                ("aa", 0.6692, 0.8341),
                ("b", 0.8341, 0.9293),
                ("sil", 0.9293, 1.1493)
            ]
        );
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
        // EST's xlabel header before the `#`, and mrpa (rab_diphone) told from its labels.
        let rab = format!("separator ;\nnfields 1\n{lab}")
            .replace(" pau", " #")
            .replace(" hh", " h")
            .replace(" ax", " @")
            .replace(" ow", " ou");
        let t = parse(rab.as_bytes(), None, None).unwrap();
        assert_eq!(t.format, Format::Lab);
        assert_eq!(t.set, Some(PhoneSet::Mrpa));
        assert_eq!(spans(&t)[4], ("ou", 0.4111, 0.5615));
        assert_eq!(spans(&t)[8], ("sil", 0.9293, 1.1493));
    }

    #[test]
    fn seconds_lab_and_malformed_lines() {
        let t = timings("0.0 0.35 pau\n0.35 0.5 p\n", Format::Lab);
        assert_eq!(spans(&t), [("sil", 0.0, 0.35), ("p", 0.35, 0.5)]);
        assert_eq!(
            error("0 3500000 pau\n\n3500000 pau\n", Format::Lab),
            "line 3: expected \"start end phone\", found \"3500000 pau\""
        );
        assert_eq!(
            error("#\n0.2 125 pau\n0.3\n", Format::Lab),
            "line 3: expected \"end colour phone\", found \"0.3\""
        );
        assert_eq!(
            error("#\n0.2 125 pau\n0.1 125 k\n", Format::Lab),
            "line 3: it ends at 0.1 s, before it starts at 0.2 s"
        );
    }
}
