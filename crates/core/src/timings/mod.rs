//! Timing files in: the phones of a recording or of another speech engine with their times,
//! read from what aligners and engines write (TextGrid, .lab, Polly, Azure, Rhubarb, TSV).
//!
//! Each format has a small reader of its own that turns the file into [`Mark`]s, labels
//! with times as written; what every format needs afterwards is done once, here: the
//! phone set is named or detected, labels map onto the paper's phonemes, and the marks
//! become a sorted, gapless run of [`Phone`]s, with a warning for each repair.

mod azure;
mod lab;
mod polly;
mod rhubarb;
mod text;
mod textgrid;
mod tsv;

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use crate::phoneme::{FALLBACK, PhoneSet, Phoneme};
use crate::speech::Phone;

/// How long the last mark of a format that gives only start times lasts, until
/// [`Timings::fit`] closes it at the audio's end.
pub const OPEN_END: f64 = 0.1;
/// How far the timings may overrun the audio before they are taken for another file's, and
/// how far they may fall short of it before the silence added is worth a warning.
pub const FIT_TOLERANCE: f64 = 0.5;
/// The largest timing file read: an hour's phones and words in the wordiest format fill
/// under half of it.
pub const MAX_BYTES: u64 = 16 << 20;
/// The most intervals a second of the timings may hold: speech has 10–20 phones a second,
/// and no aligner marks finer than its 10 ms frames. A denser file is refused: it would
/// cost the lip sync more per frame than a live stream has.
pub const MOST_PER_SECOND: usize = 100;
/// The most intervals a file may hold: an hour at [`MOST_PER_SECOND`]. Checked on the text
/// before it is parsed, so that a small file of many tiny lines costs no more memory.
pub const MOST_INTERVALS: usize = MOST_PER_SECOND * 3600;
/// Intervals shorter than this are merged into the next: half the 10 ms frame of the
/// aligners, an eighth of a video frame at 25 fps.
pub const SHORTEST: f64 = 0.005;
/// Gaps and overlaps below this are rounding in the file (times printed to 0.1 ms or
/// coarser), closed without a warning; a frame lasts 33 ms.
const ROUNDING: f64 = 1e-4;

/// A timing file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Praat TextGrid, long or short form (the Montreal Forced Aligner, WebMAUS).
    TextGrid,
    /// HTK/HTS label files (100-ns units) and Festival's `.lab` (end times in seconds).
    Lab,
    /// Amazon Polly speech marks (JSON lines of visemes, or of phonemes).
    Polly,
    /// Azure Speech viseme events (JSON: viseme ids with audio offsets).
    Azure,
    /// Rhubarb Lip Sync's mouth cues (its TSV or JSON export).
    Rhubarb,
    /// Plain `start end phone` lines in seconds.
    Tsv,
}

impl Format {
    pub const ALL: [Format; 6] = [
        Format::TextGrid,
        Format::Lab,
        Format::Polly,
        Format::Azure,
        Format::Rhubarb,
        Format::Tsv,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Format::TextGrid => "textgrid",
            Format::Lab => "lab",
            Format::Polly => "polly",
            Format::Azure => "azure",
            Format::Rhubarb => "rhubarb",
            Format::Tsv => "tsv",
        }
    }

    /// The format called `name` in any case (a `--timings-format` value).
    pub fn from_name(name: &str) -> Result<Format, Error> {
        Format::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(name.trim()))
            .ok_or_else(|| {
                Error::new(ErrorKind::UnknownFormat {
                    name: crate::input::truncated(name, 40),
                })
            })
    }

    /// The format of the file at `path` holding `text`: by its extension, where one says
    /// it, else by its content (JSON and text files are sniffed either way).
    pub fn detect(path: &Path, text: &str) -> Option<Format> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("textgrid") => Some(Format::TextGrid),
            // .rec: what HTK's HVite writes, start end phone score.
            Some("lab" | "rec") => Some(Format::Lab),
            Some("json" | "jsonl" | "marks") => sniff_json(text),
            Some("tsv" | "txt") => Format::sniff(text).or(Some(Format::Tsv)),
            _ => Format::sniff(text),
        }
    }

    /// The format of `text` by its content alone.
    pub fn sniff(text: &str) -> Option<Format> {
        let trimmed = text.trim_start();
        if trimmed
            .lines()
            .next()
            .is_some_and(|l| l.contains("ooTextFile"))
        {
            return Some(Format::TextGrid);
        }
        if trimmed.starts_with(['{', '[']) {
            return sniff_json(text);
        }
        if rhubarb::is_tsv(text) {
            return Some(Format::Rhubarb);
        }
        if lab::is_lab(text) {
            return Some(Format::Lab);
        }
        tsv::is_tsv(text).then_some(Format::Tsv)
    }

    fn reader(self) -> Reader {
        match self {
            Format::TextGrid => textgrid::read,
            Format::Lab => lab::read,
            Format::Polly => polly::read,
            Format::Azure => azure::read,
            Format::Rhubarb => rhubarb::read,
            Format::Tsv => tsv::read,
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

fn sniff_json(text: &str) -> Option<Format> {
    let lower = text.to_ascii_lowercase();
    if lower.contains("\"mouthcues\"") {
        Some(Format::Rhubarb)
    } else if lower.contains("visemeid") || lower.contains("viseme_id") {
        Some(Format::Azure)
    } else if lower.contains("\"type\"") && lower.contains("\"time\"") {
        Some(Format::Polly)
    } else {
        None
    }
}

/// A format's reader: the file's text (and the phone set, if named) to its marks, with
/// any warning of its own.
type Reader = fn(&str, Option<PhoneSet>, &mut Vec<String>) -> Result<Vec<Mark>, Error>;

/// Where in a file something is: a line, or an entry of a JSON array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum At {
    Line(usize),
    Entry(usize),
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            At::Line(n) => write!(f, "line {n}"),
            At::Entry(n) => write!(f, "entry {n}"),
        }
    }
}

/// What a mark's label is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Label {
    /// A phone of the file's phone set, or silence in any spelling.
    Phone,
    /// A mouth shape of the format, mapped by its reader (`None`: a shape it does not know).
    Viseme(Option<Phoneme>),
}

/// One timed label as a reader found it, before the checks all formats share.
#[derive(Debug)]
struct Mark {
    name: String,
    label: Label,
    start: f64,
    /// `None`: it lasts until the next mark starts (formats that give start times only).
    end: Option<f64>,
    at: At,
}

/// A timing file's phones, ready to drive the face.
#[derive(Debug, Clone, PartialEq)]
pub struct Timings {
    /// Sorted, each starting where the one before ends, from 0 s; silence fills the gaps
    /// (a filled gap's phone has an empty name).
    pub phones: Vec<Phone>,
    /// What was repaired or guessed, one sentence each; the phones are meaningful anyway.
    pub warnings: Vec<String>,
    pub format: Format,
    /// The phone set the labels were read in, named or detected; `None` for formats of
    /// visemes (Polly's visemes, Azure, Rhubarb).
    pub set: Option<PhoneSet>,
    /// The format gave the last phone no end: it lasts [`OPEN_END`] until
    /// [`Timings::fit`] closes it at the audio's end.
    pub open_end: bool,
}

/// What is wrong with a timing file, as the end of one sentence that [`Error`] begins
/// with the file and line.
#[derive(Debug, thiserror::Error)]
pub enum ErrorKind {
    #[error("cannot read it: {0}")]
    Io(#[from] std::io::Error),
    #[error("it is neither UTF-8 nor UTF-16 text ({detail}); save it as UTF-8")]
    Encoding { detail: String },
    #[error("unknown timing format {name:?}: the formats are {}", format_names())]
    UnknownFormat { name: String },
    #[error(
        "cannot tell its timing format from its name or content: name one of {}",
        format_names()
    )]
    Undetected,
    #[error("expected {expected}, found {found:?}")]
    Malformed {
        expected: &'static str,
        found: String,
    },
    #[error("{0}")]
    BadTime(String),
    #[error("it holds no timings")]
    Empty,
    #[error(
        "it holds {count} intervals in {seconds:.2} s, more than {} a second: \
         no speech is that dense",
        MOST_PER_SECOND
    )]
    TooDense { count: usize, seconds: f64 },
    #[error(
        "it holds as many as {count} entries, more than the {most} intervals taken \
         ({} s of speech at {} a second)",
        most / MOST_PER_SECOND,
        MOST_PER_SECOND
    )]
    TooMany { count: usize, most: usize },
    #[error(
        "the timings last {timings:.2} s, {:.2} s longer than the audio ({audio:.2} s): is it the timing file of this audio?",
        timings - audio
    )]
    TooLong { timings: f64, audio: f64 },
}

fn format_names() -> String {
    Format::ALL.map(Format::name).join(", ")
}

/// A timing file that cannot be read: what is wrong, and where.
#[derive(Debug)]
pub struct Error {
    pub file: Option<String>,
    pub at: Option<At>,
    pub kind: ErrorKind,
}

impl Error {
    fn new(kind: ErrorKind) -> Error {
        Error {
            file: None,
            at: None,
            kind,
        }
    }

    fn at(at: At, kind: ErrorKind) -> Error {
        Error {
            at: Some(at),
            ..Error::new(kind)
        }
    }

    /// `found` is cut to its first line and 60 characters: it may be the rest of a file.
    fn malformed(at: At, expected: &'static str, found: &str) -> Error {
        let found = found.trim().lines().next().unwrap_or("");
        let mut cut: String = found.chars().take(60).collect();
        if cut.len() < found.len() {
            cut.push('…');
        }
        Error::at(
            at,
            ErrorKind::Malformed {
                expected,
                found: cut,
            },
        )
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.file, self.at) {
            (Some(file), Some(at)) => write!(f, "{file} {at}: {}", self.kind),
            (Some(file), None) => write!(f, "{file}: {}", self.kind),
            (None, Some(at)) => write!(f, "{at}: {}", self.kind),
            (None, None) => write!(f, "{}", self.kind),
        }
    }
}

// No source(): the sentence already holds the I/O error's own, and a chain would say it twice.
impl std::error::Error for Error {}

/// Reads the timing file at `path`; `format` and `set` are detected when not given.
pub fn read(path: &Path, format: Option<Format>, set: Option<PhoneSet>) -> Result<Timings, Error> {
    read_within(path, (format, set), 3600)
}

/// [`read`] for audio of at most `seconds`: a file with room for more intervals than that
/// many seconds of speech can hold is refused before it is parsed.
pub fn read_within(
    path: &Path,
    (format, set): (Option<Format>, Option<PhoneSet>),
    seconds: u64,
) -> Result<Timings, Error> {
    let named = |mut e: Error| {
        e.file = Some(path.display().to_string());
        e
    };
    let bytes =
        crate::input::read_limited(path, MAX_BYTES).map_err(|e| named(Error::new(e.into())))?;
    let text = text::decode(&bytes).map_err(named)?;
    let format = format
        .or_else(|| Format::detect(path, &text))
        .ok_or_else(|| named(Error::new(ErrorKind::Undetected)))?;
    let most = MOST_PER_SECOND
        .saturating_mul(seconds as usize)
        .min(MOST_INTERVALS);
    from_text(&text, format, set, most).map_err(named)
}

/// Reads a timing file's bytes (UTF-8 or UTF-16); `format` and `set` are detected when
/// not given, the format by content alone.
pub fn parse(
    bytes: &[u8],
    format: Option<Format>,
    set: Option<PhoneSet>,
) -> Result<Timings, Error> {
    let text = text::decode(bytes)?;
    let format = format
        .or_else(|| Format::sniff(&text))
        .ok_or_else(|| Error::new(ErrorKind::Undetected))?;
    from_text(&text, format, set, MOST_INTERVALS)
}

fn from_text(
    text: &str,
    format: Format,
    set: Option<PhoneSet>,
    most: usize,
) -> Result<Timings, Error> {
    let count = most_intervals(text, format);
    if count > most {
        return Err(Error::new(ErrorKind::TooMany { count, most }));
    }
    let mut warnings = Vec::new();
    let marks = (format.reader())(text, set, &mut warnings)?;
    finish(marks, format, set, warnings)
}

/// At least as many intervals as `text` can hold in `format`, counted without parsing it:
/// its lines, or for JSON its objects and values; for a TextGrid, whose reader takes its
/// words wherever the lines break, its quoted labels or its words (eleven an interval in
/// the long form), whichever says more.
fn most_intervals(text: &str, format: Format) -> usize {
    let count = |of: &[u8]| text.bytes().filter(|b| of.contains(b)).count();
    match format {
        Format::TextGrid => (count(b"\"") / 2).max(text.split_ascii_whitespace().count() / 11),
        // An entry has at least two fields, a time and a value.
        Format::Polly | Format::Azure => count(b"{,") / 2,
        Format::Rhubarb if text.trim_start().starts_with(['{', '[']) => count(b"{,") / 2,
        Format::Lab | Format::Rhubarb | Format::Tsv => count(b"\n"),
    }
}

/// Seconds from a field of the file: a finite number, not negative.
fn seconds(field: &str, at: At) -> Result<f64, Error> {
    let value: f64 = field.trim().parse().map_err(|_| {
        Error::at(
            at,
            ErrorKind::BadTime(format!(
                "the time {:?} is not a number",
                crate::input::truncated(field.trim(), 20)
            )),
        )
    })?;
    checked(value, at)
}

/// `value` if it is a time: finite and not negative.
fn checked(value: f64, at: At) -> Result<f64, Error> {
    if !value.is_finite() {
        Err(Error::at(
            at,
            ErrorKind::BadTime(format!("the time {value} is not a number")),
        ))
    } else if value < 0.0 {
        Err(Error::at(
            at,
            ErrorKind::BadTime(format!("the time {} is negative", shown(value))),
        ))
    } else {
        Ok(value)
    }
}

/// The latest time a file may give, in seconds (eleven days): so that every time a
/// sentence prints is a few digits.
const LATEST: f64 = 1e6;

/// A time from a file for a sentence, in a few characters whatever its size.
fn shown(value: f64) -> String {
    if value.abs() < LATEST {
        format!("{value}")
    } else {
        format!("{value:e}")
    }
}

/// The records of a JSON timing file, each with its place: the entries of an array, or of
/// the array under one of `keys` (any case) in an object, or one object per line.
fn json_records(text: &str, keys: &[&str]) -> Result<Vec<(serde_json::Value, At)>, Error> {
    use serde_json::Value;
    let entries = |items: Vec<Value>| {
        items
            .into_iter()
            .enumerate()
            .map(|(i, v)| (v, At::Entry(i + 1)))
            .collect()
    };
    let whole = serde_json::from_str::<Value>(text);
    let lines = || {
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
    };
    match whole {
        Ok(Value::Array(items)) => Ok(entries(items)),
        Ok(Value::Object(mut object)) => {
            let key = object
                .keys()
                .find(|k| keys.iter().any(|key| k.eq_ignore_ascii_case(key)))
                .cloned();
            match key.and_then(|k| object.remove(&k)) {
                Some(Value::Array(items)) => Ok(entries(items)),
                _ => Ok(vec![(Value::Object(object), At::Line(1))]),
            }
        }
        Ok(other) => Err(Error::malformed(
            At::Line(1),
            "a JSON array or object",
            &other.to_string(),
        )),
        Err(_) if lines().count() > 1 => lines()
            .map(|(i, line)| {
                let at = At::Line(i + 1);
                serde_json::from_str(line)
                    .map(|v| (v, at))
                    .map_err(|_| Error::malformed(at, "a JSON object", line))
            })
            .collect(),
        Err(e) => {
            let line = text.lines().nth(e.line().saturating_sub(1)).unwrap_or("");
            Err(Error::malformed(At::Line(e.line().max(1)), "JSON", line))
        }
    }
}

/// The checks and repairs every format shares: see the module's header.
fn finish(
    mut marks: Vec<Mark>,
    format: Format,
    set: Option<PhoneSet>,
    mut warnings: Vec<String>,
) -> Result<Timings, Error> {
    if marks.is_empty() {
        return Err(Error::new(ErrorKind::Empty));
    }
    // Checked before anything per mark is built: the span is the marks' own, so a dense
    // file is refused whatever audio it comes with.
    let span = marks
        .iter()
        .map(|m| m.end.unwrap_or(m.start))
        .fold(0.0, f64::max);
    if marks.len() as f64 > MOST_PER_SECOND as f64 * span.max(1.0) {
        return Err(Error::new(ErrorKind::TooDense {
            count: marks.len(),
            seconds: span,
        }));
    }
    for m in &marks {
        // In seconds here, whatever unit the file counts in.
        if let Some(late) = [Some(m.start), m.end]
            .into_iter()
            .flatten()
            .find(|&t| t > LATEST)
        {
            return Err(Error::at(
                m.at,
                ErrorKind::BadTime(format!(
                    "the time {} s is past {LATEST} s, later than any recording",
                    shown(late)
                )),
            ));
        }
        if let Some(end) = m.end.filter(|&end| end < m.start) {
            return Err(Error::at(
                m.at,
                ErrorKind::BadTime(format!(
                    "it ends at {end} s, before it starts at {} s",
                    m.start
                )),
            ));
        }
    }
    // Some exactly when there are phones to read in it: formats of visemes have none.
    let mut labels = marks
        .iter()
        .filter(|m| m.label == Label::Phone)
        .map(|m| m.name.as_str())
        .peekable();
    let set = labels
        .peek()
        .is_some()
        .then(|| set.unwrap_or_else(|| PhoneSet::detect(labels)));

    if let Some(i) = (1..marks.len()).find(|&i| marks[i].start < marks[i - 1].start) {
        warnings.push(format!(
            "the intervals are not in time order ({} starts before {}): sorted by start time",
            marks[i].at,
            marks[i - 1].at
        ));
        marks.sort_by(|a, b| a.start.total_cmp(&b.start));
    }

    let (phones, unknown) = to_phones(&marks, set);
    let open_end = marks.last().is_some_and(|m| m.end.is_none());
    if !unknown.counts.is_empty() {
        let what = match set {
            Some(set) => format!("{set} phones"),
            None => format!("{format} visemes"),
        };
        warnings.push(unknown.warning(&what));
    }

    let phones = merged(seamless(phones, &mut warnings), &mut warnings);
    if phones.iter().all(|p| p.phoneme == Phoneme::Silence) {
        warnings.push("it holds nothing but silence: the face will not speak".to_owned());
    }
    Ok(Timings {
        phones,
        warnings,
        format,
        set,
        open_end,
    })
}

/// The sorted marks as phones, each lasting to its end or to the next mark's start (the
/// last, if open, [`OPEN_END`]), with the labels that map onto no phoneme.
fn to_phones(marks: &[Mark], set: Option<PhoneSet>) -> (Vec<(Phone, At)>, Unknown) {
    let mut unknown = Unknown::default();
    let mut phones = Vec::with_capacity(marks.len());
    for (i, m) in marks.iter().enumerate() {
        let phoneme = match (m.label, set) {
            (Label::Viseme(Some(p)), _) => p,
            (Label::Viseme(None), _) => unknown.note(&m.name),
            (Label::Phone, _) if Phoneme::is_silence(&m.name) => Phoneme::Silence,
            // Not from_phone, which logs: the caller shows the file's warning, and a log
            // line beside it would say the same thing twice.
            (Label::Phone, Some(set)) => {
                Phoneme::lookup(set, &m.name).unwrap_or_else(|| unknown.note(&m.name))
            }
            // Not reached: there is a set whenever there are phones.
            (Label::Phone, None) => unknown.note(&m.name),
        };
        let end = m
            .end
            .or_else(|| marks.get(i + 1).map(|next| next.start))
            .unwrap_or(m.start + OPEN_END);
        phones.push((
            Phone {
                name: m.name.clone(),
                phoneme,
                start: m.start,
                end,
            },
            m.at,
        ));
    }
    (phones, unknown)
}

/// Phones the set does not know, with how often each occurs, for one warning.
#[derive(Default)]
struct Unknown {
    counts: BTreeMap<String, usize>,
}

impl Unknown {
    fn note(&mut self, name: &str) -> Phoneme {
        *self.counts.entry(name.to_owned()).or_default() += 1;
        FALLBACK
    }

    /// The warning naming the most frequent few (each cut short), and how many more.
    fn warning(&self, what: &str) -> String {
        const SHOWN: usize = 10;
        let mut by_count: Vec<(&String, &usize)> = self.counts.iter().collect();
        by_count.sort_by(|a, b| b.1.cmp(a.1));
        let mut list = by_count
            .iter()
            .take(SHOWN)
            .map(|(name, n)| {
                let name = crate::input::truncated(name, 20);
                match n {
                    1 => format!("{name:?} (once)"),
                    n => format!("{name:?} ({n} times)"),
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        if by_count.len() > SHOWN {
            list += &format!(" and {} more", by_count.len() - SHOWN);
        }
        format!(
            "unknown {what}, shown as the {} viseme: {list}",
            FALLBACK.label(),
        )
    }
}

/// The sorted phones as a run from 0 s without gaps or overlaps: an overlap clips the
/// earlier phone, a gap becomes silence; a warning names each repair but rounding's.
fn seamless(phones: Vec<(Phone, At)>, warnings: &mut Vec<String>) -> Vec<Phone> {
    let mut out: Vec<Phone> = Vec::with_capacity(phones.len() + 1);
    let mut overlaps = Vec::new();
    let mut gaps = Vec::new();
    let silence = |start, end| Phone {
        name: String::new(),
        phoneme: Phoneme::Silence,
        start,
        end,
    };
    for (mut phone, at) in phones {
        let prev_end = out.last().map_or(0.0, |p| p.end);
        let jump = phone.start - prev_end;
        if jump > ROUNDING {
            // Before the first phone, the file simply starts late (Polly, Azure and
            // Rhubarb mark from the first sound): the audio's start is silent.
            if !out.is_empty() {
                gaps.push(format!("{jump:.3} s before {at}"));
            }
            out.push(silence(prev_end, phone.start));
        } else if let Some(prev) = out.last_mut() {
            if jump < -ROUNDING {
                overlaps.push(format!("{at} by {:.3} s", -jump));
            }
            prev.end = phone.start;
        } else {
            phone.start = 0.0;
        }
        phone.end = phone.end.max(phone.start);
        out.push(phone);
    }
    // A clipped or zero-length phone covers no frame.
    out.retain(|p| p.end > p.start);
    if !overlaps.is_empty() {
        warnings.push(format!(
            "{} overlapping intervals, each clipping the one before: {}",
            overlaps.len(),
            summary(&overlaps)
        ));
    }
    if !gaps.is_empty() {
        warnings.push(format!(
            "{} gaps between intervals filled with silence: {}",
            gaps.len(),
            summary(&gaps)
        ));
    }
    out
}

/// The seamless phones with each interval shorter than [`SHORTEST`] merged into the next
/// (the last into the one before), so that no phone is shorter: a run of tiny intervals
/// becomes one phone, the last of the run's.
fn merged(phones: Vec<Phone>, warnings: &mut Vec<String>) -> Vec<Phone> {
    let mut out: Vec<Phone> = Vec::with_capacity(phones.len());
    // The start of a run of intervals too short to stand alone, and the run's last.
    let mut run: Option<(f64, Phone)> = None;
    let mut count = 0usize;
    for mut phone in phones {
        let from = run.as_ref().map_or(phone.start, |r| r.0);
        if phone.end - from < SHORTEST {
            // A gap the seams filled is no interval of the file's.
            count += usize::from(!phone.name.is_empty());
            run = Some((from, phone));
            continue;
        }
        phone.start = from;
        run = None;
        out.push(phone);
    }
    if let Some((from, mut last)) = run {
        match out.last_mut() {
            Some(before) => before.end = last.end,
            // Nothing long enough to take the run: its last interval stands for all of it.
            None => {
                last.start = from;
                out.push(last);
            }
        }
    }
    if count > 0 {
        warnings.push(format!(
            "{count} intervals shorter than {} ms merged into the next",
            (SHORTEST * 1000.0).round()
        ));
    }
    out
}

/// The first few items of a list, and how many more there are.
fn summary(items: &[String]) -> String {
    const SHOWN: usize = 3;
    let mut s = items[..items.len().min(SHOWN)].join(", ");
    if items.len() > SHOWN {
        s += &format!(" and {} more", items.len() - SHOWN);
    }
    s
}

impl Timings {
    /// The end of the last phone, or for an open end its start (its end is unknown).
    pub fn duration(&self) -> f64 {
        match self.phones.last() {
            Some(last) if self.open_end => last.start,
            Some(last) => last.end,
            None => 0.0,
        }
    }

    /// Fits the timings to audio lasting `audio_seconds`: an open end closes at the audio's
    /// end, a shortfall is padded with silence (a warning if over [`FIT_TOLERANCE`]), an
    /// overrun clipped with a warning, or an error if over [`FIT_TOLERANCE`].
    pub fn fit(&mut self, audio_seconds: f64) -> Result<(), Error> {
        let audio = audio_seconds;
        if !(audio.is_finite() && audio >= 0.0) {
            return Err(Error::new(ErrorKind::BadTime(format!(
                "the audio's length {audio} s is not a time"
            ))));
        }
        let timings = self.duration();
        if timings > audio + FIT_TOLERANCE {
            return Err(Error::new(ErrorKind::TooLong { timings, audio }));
        }
        if timings > audio + ROUNDING {
            self.warnings.push(format!(
                "the timings last {timings:.3} s, {:.3} s longer than the audio: clipped at its end",
                timings - audio
            ));
        }
        self.phones.retain(|p| p.start < audio);
        if let Some(last) = self.phones.last_mut()
            && (self.open_end || last.end > audio)
        {
            last.end = audio;
        }
        self.open_end = false;
        let end = self.phones.last().map_or(0.0, |p| p.end);
        if audio - end > ROUNDING {
            if audio - end > FIT_TOLERANCE {
                self.warnings.push(format!(
                    "the timings end {:.3} s before the audio does: silence until its end",
                    audio - end
                ));
            }
            self.phones.push(Phone {
                name: String::new(),
                phoneme: Phoneme::Silence,
                start: end,
                end: audio,
            });
        }
        Ok(())
    }
}

/// Fixtures' helpers for the readers' tests.
#[cfg(test)]
mod testing {
    use super::*;

    /// `text` read as `format` with the set detected; panics with the error if it fails.
    pub fn timings(text: &str, format: Format) -> Timings {
        parse(text.as_bytes(), Some(format), None).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The error reading `text` as `format`, as its one sentence.
    pub fn error(text: &str, format: Format) -> String {
        match parse(text.as_bytes(), Some(format), None) {
            Ok(t) => panic!("read without error: {:?}", t.phones),
            Err(e) => e.to_string(),
        }
    }

    /// "hello" as the fixtures of several formats time it, from one alignment.
    pub const HELLO: [(&str, f64, f64); 6] = [
        ("sil", 0.0, 0.12),
        ("h", 0.12, 0.2),
        ("@", 0.2, 0.29),
        ("l", 0.29, 0.41),
        ("ou", 0.41, 0.65),
        ("sil", 0.65, 0.82),
    ];

    /// The phones as (paper label, start, end), times rounded to 0.1 ms.
    pub fn spans(t: &Timings) -> Vec<(&'static str, f64, f64)> {
        let round = |x: f64| (x * 1e4).round() / 1e4;
        t.phones
            .iter()
            .map(|p| (p.phoneme.label(), round(p.start), round(p.end)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;

    #[test]
    fn format_names_round_trip_and_unknown_names_list_them() {
        for f in Format::ALL {
            assert_eq!(Format::from_name(f.name()).ok(), Some(f));
            assert_eq!(Format::from_name(&f.name().to_uppercase()).ok(), Some(f));
        }
        let e = Format::from_name("srt").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown timing format \"srt\": the formats are textgrid, lab, polly, azure, rhubarb, tsv"
        );
    }

    #[test]
    fn detect_by_extension_then_content() {
        let p = Path::new;
        assert_eq!(Format::detect(p("a.TextGrid"), ""), Some(Format::TextGrid));
        assert_eq!(Format::detect(p("a.lab"), ""), Some(Format::Lab));
        let polly = "{\"time\":6,\"type\":\"viseme\",\"value\":\"p\"}\n";
        assert_eq!(Format::detect(p("a.marks"), polly), Some(Format::Polly));
        assert_eq!(Format::detect(p("a.json"), polly), Some(Format::Polly));
        let azure = "[{\"VisemeId\":0,\"AudioOffset\":500000}]";
        assert_eq!(Format::detect(p("a.json"), azure), Some(Format::Azure));
        let cues = "{\"mouthCues\":[{\"start\":0.0,\"end\":0.1,\"value\":\"X\"}]}";
        assert_eq!(Format::detect(p("a.json"), cues), Some(Format::Rhubarb));
        assert_eq!(Format::detect(p("a.json"), "{}"), None);
        assert_eq!(
            Format::detect(p("a.tsv"), "0.00\tX\n0.05\tB\n"),
            Some(Format::Rhubarb)
        );
        assert_eq!(
            Format::detect(p("a.txt"), "0.0\t0.2\tpau\n"),
            Some(Format::Tsv)
        );
        assert_eq!(Format::detect(p("a.txt"), "hello"), Some(Format::Tsv));
        assert_eq!(Format::detect(p("a"), "0 2500000 sil\n"), Some(Format::Lab));
        assert_eq!(Format::detect(p("a"), "hello"), None);
    }

    #[test]
    fn unknown_phones_are_counted_once_each_and_shown_as_the_fallback() {
        let t = timings(
            "0.0 0.1 sil\n0.1 0.2 QQ\n0.2 0.3 k\n0.3 0.4 QQ\n0.4 0.5 ZZ\n",
            Format::Tsv,
        );
        assert_eq!(t.set, Some(PhoneSet::Arpabet));
        assert_eq!(t.phones[1].phoneme, FALLBACK);
        assert_eq!(t.phones[1].name, "QQ");
        let w: Vec<_> = t
            .warnings
            .iter()
            .filter(|w| w.contains("unknown"))
            .collect();
        assert_eq!(
            w,
            ["unknown arpabet phones, shown as the @ viseme: \"QQ\" (2 times), \"ZZ\" (once)"]
        );
    }

    #[test]
    fn unsorted_marks_are_sorted_with_a_warning() {
        let t = timings("0.2 0.3 k\n0.0 0.2 sil\n0.3 0.5 ae\n", Format::Tsv);
        assert_eq!(
            spans(&t),
            [("sil", 0.0, 0.2), ("k", 0.2, 0.3), ("a", 0.3, 0.5)]
        );
        assert!(
            t.warnings
                .iter()
                .any(|w| w.contains("not in time order (line 2 starts before line 1)")),
            "{:?}",
            t.warnings
        );
    }

    #[test]
    fn overlaps_clip_and_gaps_fill_with_warnings_saying_where() {
        let t = timings("0.0 0.25 sil\n0.2 0.3 k\n0.5 0.6 ae\n", Format::Tsv);
        assert_eq!(
            spans(&t),
            [
                ("sil", 0.0, 0.2),
                ("k", 0.2, 0.3),
                ("sil", 0.3, 0.5),
                ("a", 0.5, 0.6)
            ]
        );
        assert!(
            t.warnings
                .iter()
                .any(|w| w
                    == "1 overlapping intervals, each clipping the one before: line 2 by 0.050 s"),
            "{:?}",
            t.warnings
        );
        assert!(t.warnings.iter().any(|w| w == "1 gaps between intervals filled with silence: 0.200 s before line 3"), "{:?}", t.warnings);
    }

    #[test]
    fn rounding_is_closed_silently_and_a_late_start_is_silence() {
        let t = timings("0.3 0.40001 k\n0.4 0.5 ae\n", Format::Tsv);
        assert_eq!(
            spans(&t),
            [("sil", 0.0, 0.3), ("k", 0.3, 0.4), ("a", 0.4, 0.5)]
        );
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    }

    #[test]
    fn empty_is_an_error_and_only_silence_a_warning() {
        assert_eq!(error("", Format::Tsv), "it holds no timings");
        assert_eq!(error("# nothing\n", Format::Tsv), "it holds no timings");
        let t = timings("0 0.5 sil\n0.5 1.0 sp\n", Format::Tsv);
        assert_eq!(spans(&t), [("sil", 0.0, 0.5), ("sil", 0.5, 1.0)]);
        assert_eq!(
            t.warnings,
            ["it holds nothing but silence: the face will not speak"]
        );
    }

    #[test]
    fn intervals_shorter_than_the_shortest_are_merged_into_the_next() {
        // A 4 ms burst before a vowel, three 1 ms slivers, and a 3 ms tail.
        let text = "0 0.1 pau\n0.1 0.104 t\n0.104 0.3 aa\n0.3 0.301 k\n0.301 0.302 s\n\
                    0.302 0.303 t\n0.303 0.5 m\n0.5 0.503 ax\n";
        let t = timings(text, Format::Tsv);
        assert_eq!(
            spans(&t),
            [("sil", 0.0, 0.1), ("aa", 0.1, 0.3), ("m", 0.3, 0.503)]
        );
        assert!(
            t.warnings
                .contains(&"5 intervals shorter than 5 ms merged into the next".to_owned()),
            "{:?}",
            t.warnings
        );
        // Nothing but slivers: the last stands for them all.
        let t = timings("0 0.002 m\n0.002 0.004 aa\n", Format::Tsv);
        assert_eq!(spans(&t), [("aa", 0.0, 0.004)]);
    }

    #[test]
    fn files_denser_than_speech_are_refused_before_their_phones_are_built() {
        let dense: String = (0..250)
            .map(|i| format!("{} {} m\n", i as f64 * 0.008, (i + 1) as f64 * 0.008))
            .collect();
        assert_eq!(
            error(&dense, Format::Tsv),
            "it holds 250 intervals in 2.00 s, more than 100 a second: no speech is that dense"
        );
        // A TextGrid on one line: counted by its labels, not its lines.
        let one_line = format!(
            "File type = \"ooTextFile\" \"TextGrid\" 0 1 <exists> 1 \"IntervalTier\" \"phones\" \
             0 1 {n} {}",
            "0 0.00001 \"\" ".repeat(MOST_INTERVALS + 1),
            n = MOST_INTERVALS + 1
        );
        let e = error(&one_line, Format::TextGrid);
        assert!(e.starts_with("it holds as many as "), "{e}");
        let many = "0 0 m\n".repeat(MOST_INTERVALS + 1);
        assert_eq!(
            error(&many, Format::Tsv),
            format!(
                "it holds as many as {} entries, more than the {MOST_INTERVALS} intervals taken \
                 (3600 s of speech at 100 a second)",
                MOST_INTERVALS + 1
            )
        );
        let unknown: String = (0..50)
            .map(|i| format!("{} {} qq{i}\n", i as f64 * 0.02, (i + 1) as f64 * 0.02))
            .collect();
        let t = parse(
            unknown.as_bytes(),
            Some(Format::Tsv),
            Some(PhoneSet::Arpabet),
        )
        .unwrap();
        let warning = t
            .warnings
            .iter()
            .find(|w| w.starts_with("unknown"))
            .unwrap();
        assert!(warning.ends_with(" and 40 more"), "{warning}");
    }

    #[test]
    fn huge_times_are_refused_in_a_few_characters() {
        let huge = format!("0 1{} m\n", "0".repeat(300));
        assert_eq!(
            error(&huge, Format::Tsv),
            "line 1: the time 1e300 s is past 1000000 s, later than any recording"
        );
        assert_eq!(
            error(&format!("0 {} m\n", "x".repeat(5000)), Format::Tsv),
            format!(
                "line 1: the time \"{}… and 4980 more characters\" is not a number",
                "x".repeat(20)
            )
        );
    }

    #[test]
    fn bad_times_are_errors_with_their_line() {
        assert_eq!(
            error("0 0.1 sil\n0.1 x k\n", Format::Tsv),
            "line 2: the time \"x\" is not a number"
        );
        assert_eq!(
            error("0 NaN sil\n", Format::Tsv),
            "line 1: the time NaN is not a number"
        );
        assert_eq!(
            error("0 0.1 sil\n-0.1 0.2 k\n", Format::Tsv),
            "line 2: the time -0.1 is negative"
        );
        assert_eq!(
            error("0 0.1 sil\n0.3 0.2 k\n", Format::Tsv),
            "line 2: it ends at 0.2 s, before it starts at 0.3 s"
        );
    }

    #[test]
    fn read_names_the_file_in_its_errors() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("speech.lab");
        std::fs::write(&path, "0 3500000 pau\n3500000 pau\n").expect("write");
        let e = read(&path, None, None).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{} line 2: expected \"start end phone\", found \"3500000 pau\"",
                path.display()
            )
        );
        let missing = dir.path().join("missing.lab");
        let e = read(&missing, None, None).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: cannot read it: ", missing.display())),
            "{e}"
        );
    }

    #[test]
    fn every_cut_of_every_format_reads_or_errs_without_panic() {
        let files = [
            "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\nxmin = 0\nxmax = 0.3\ntiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n        class = \"IntervalTier\"\n        name = \"phones\"\n        xmin = 0\n        xmax = 0.3\n        intervals: size = 2\n        intervals [1]:\n            xmin = 0\n            xmax = 0.1\n            text = \"\"\n        intervals [2]:\n            xmin = 0.1\n            xmax = 0.3\n            text = \"tʃ\"\n",
            "#\n0.2200 100 pau\n0.2871 100 hh\n",
            "0 1200000 x^x-pau+hh=ax@x_x/A:0_0_0\n1200000 2000000 hh -80.1\n",
            "{\"time\":6,\"type\":\"viseme\",\"value\":\"k\"}\n{\"time\":74,\"type\":\"viseme\",\"value\":\"E\"}\n",
            "[{\"VisemeId\": 0, \"AudioOffset\": 500000}, {\"VisemeId\": 21, \"AudioOffset\": 900000}]",
            "{\"mouthCues\":[{\"start\":0.0,\"end\":0.1,\"value\":\"X\"}]}",
            "0.00\tX\n0.12\tB\n",
            "start\tend\tphone\n0\t0.1\tsil\n0.1\t0.3\tAH0\n",
        ];
        let mut read = 0;
        for file in files {
            let cuts = (0..=file.len()).filter(|&i| file.is_char_boundary(i));
            for cut in cuts {
                let bytes = &file.as_bytes()[..cut];
                for format in Format::ALL.map(Some).into_iter().chain([None]) {
                    if let Ok(mut t) = parse(bytes, format, None) {
                        assert!(!t.phones.is_empty());
                        // A cut may leave a time (`0.2200 100` as TSV) that overruns: an
                        // error then, never a panic.
                        let _ = t.fit(1.0);
                        assert_eq!(t.phones[0].start, 0.0);
                        assert!(t.phones.windows(2).all(|w| w[0].end == w[1].start));
                        read += 1;
                    }
                }
            }
        }
        // The whole files, at least, read.
        assert!(read >= 2 * files.len(), "{read}");
    }

    #[test]
    fn fit_closes_pads_clips_or_refuses() {
        // An open end closes at the audio's end without a warning.
        let mut t = timings("0.00\tX\n0.10\tA\n0.30\tX\n", Format::Rhubarb);
        assert!(t.open_end);
        t.fit(1.0).expect("fits");
        assert!(!t.open_end);
        assert_eq!(
            spans(&t),
            [("sil", 0.0, 0.1), ("p", 0.1, 0.3), ("sil", 0.3, 1.0)]
        );
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);

        // Short by 0.2 s: padded silently; by 1 s: padded with a warning.
        let mut t = timings("0 0.5 k\n", Format::Tsv);
        t.fit(0.7).expect("fits");
        assert_eq!(spans(&t), [("k", 0.0, 0.5), ("sil", 0.5, 0.7)]);
        assert!(t.warnings.is_empty());
        let mut t = timings("0 0.5 k\n", Format::Tsv);
        t.fit(1.5).expect("fits");
        assert_eq!(spans(&t), [("k", 0.0, 0.5), ("sil", 0.5, 1.5)]);
        assert_eq!(
            t.warnings,
            ["the timings end 1.000 s before the audio does: silence until its end"]
        );

        // Long by 0.3 s: clipped with a warning; by more than 0.5 s: an error.
        let mut t = timings("0 0.5 k\n0.5 1.3 ae\n", Format::Tsv);
        t.fit(1.0).expect("fits");
        assert_eq!(spans(&t), [("k", 0.0, 0.5), ("a", 0.5, 1.0)]);
        assert_eq!(
            t.warnings,
            ["the timings last 1.300 s, 0.300 s longer than the audio: clipped at its end"]
        );
        let mut t = timings("0 0.5 k\n0.5 2.0 ae\n", Format::Tsv);
        let e = t.fit(1.0).unwrap_err().to_string();
        assert_eq!(
            e,
            "the timings last 2.00 s, 1.00 s longer than the audio (1.00 s): is it the timing file of this audio?"
        );
        assert!(t.fit(f64::NAN).is_err());
    }
}
