//! The paper's phoneme labels (Figure 1) and the one table that maps Festival's phone sets
//! onto them: radio for the US English voices, mrpa for the British ones.

use std::fmt;
use std::sync::Mutex;

/// A phoneme label of the paper's recorded corpus (Figure 1), plus silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Phoneme {
    // Monophthongs.
    Ii,
    I,
    E,
    A,
    O,
    Aa,
    Uh,
    Oo,
    U,
    Uu,
    Schwa,
    Er,
    // Diphthongs.
    Ou,
    Ei,
    Au,
    Ai,
    Oi,
    Ea,
    Ia,
    Ua,
    // Consonants.
    R,
    L,
    W,
    Y,
    M,
    N,
    Ng,
    B,
    D,
    G,
    P,
    T,
    K,
    V,
    Dh,
    Z,
    Zh,
    F,
    Th,
    S,
    Sh,
    H,
    Jh,
    Ch,
    Silence,
}

/// The three groups of Figure 1, and silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    Monophthong,
    Diphthong,
    Consonant,
    Silence,
}

/// A Festival phone set whose phones miketalk can map onto the paper's labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PhoneSet {
    /// US English (kal_diphone, cmu_us_*_arctic_hts): Festival's `radio_phones.scm`.
    Radio,
    /// British English (rab_diphone, gsw_diphone): Festival's `mrpa_phones.scm`.
    Mrpa,
}

/// What a phone of an unknown name stands for: the neutral, half-open schwa mouth, which
/// is the least visible mistake in the middle of speech (silence would close the lips).
pub const FALLBACK: Phoneme = Phoneme::Schwa;

struct Row {
    phoneme: Phoneme,
    label: &'static str,
    class: Class,
    radio: &'static [&'static str],
    mrpa: &'static [&'static str],
}

const fn row(
    phoneme: Phoneme,
    label: &'static str,
    class: Class,
    radio: &'static [&'static str],
    mrpa: &'static [&'static str],
) -> Row {
    Row {
        phoneme,
        label,
        class,
        radio,
        mrpa,
    }
}

use Class::*;

/// The one table: each paper label, its class, and the phones of each set that it stands
/// for. General American merges the vowels of "body" and "father" (radio `aa`) and has no
/// centring diphthongs, so `o`, `e@`, `i@` and `u@` occur only in mrpa. Radio's syllabic
/// consonants and flaps map to their plain consonant; breaths are silence.
#[rustfmt::skip]
const TABLE: &[Row] = &[
    row(Phoneme::Ii,      "ii", Monophthong, &["iy"],             &["ii"]),
    row(Phoneme::I,       "i",  Monophthong, &["ih"],             &["i"]),
    row(Phoneme::E,       "e",  Monophthong, &["eh"],             &["e"]),
    row(Phoneme::A,       "a",  Monophthong, &["ae"],             &["a"]),
    row(Phoneme::O,       "o",  Monophthong, &[],                 &["o"]),
    row(Phoneme::Aa,      "aa", Monophthong, &["aa"],             &["aa"]),
    row(Phoneme::Uh,      "uh", Monophthong, &["ah"],             &["uh"]),
    row(Phoneme::Oo,      "oo", Monophthong, &["ao"],             &["oo"]),
    row(Phoneme::U,       "u",  Monophthong, &["uh"],             &["u"]),
    row(Phoneme::Uu,      "uu", Monophthong, &["uw"],             &["uu"]),
    row(Phoneme::Schwa,   "@",  Monophthong, &["ax"],             &["@"]),
    row(Phoneme::Er,      "@@", Monophthong, &["er", "axr"],      &["@@"]),
    row(Phoneme::Ou,      "ou", Diphthong,   &["ow"],             &["ou"]),
    row(Phoneme::Ei,      "ei", Diphthong,   &["ey"],             &["ei"]),
    row(Phoneme::Au,      "au", Diphthong,   &["aw"],             &["au"]),
    row(Phoneme::Ai,      "ai", Diphthong,   &["ay"],             &["ai"]),
    row(Phoneme::Oi,      "oi", Diphthong,   &["oy"],             &["oi"]),
    row(Phoneme::Ea,      "e@", Diphthong,   &[],                 &["e@"]),
    row(Phoneme::Ia,      "i@", Diphthong,   &[],                 &["i@"]),
    row(Phoneme::Ua,      "u@", Diphthong,   &[],                 &["u@"]),
    row(Phoneme::R,       "r",  Consonant,   &["r"],              &["r"]),
    row(Phoneme::L,       "l",  Consonant,   &["l", "el"],        &["l"]),
    row(Phoneme::W,       "w",  Consonant,   &["w"],              &["w"]),
    row(Phoneme::Y,       "y",  Consonant,   &["y"],              &["y"]),
    row(Phoneme::M,       "m",  Consonant,   &["m", "em"],        &["m"]),
    row(Phoneme::N,       "n",  Consonant,   &["n", "en", "nx"],  &["n"]),
    row(Phoneme::Ng,      "ng", Consonant,   &["ng"],             &["ng"]),
    row(Phoneme::B,       "b",  Consonant,   &["b"],              &["b"]),
    row(Phoneme::D,       "d",  Consonant,   &["d", "dx"],        &["d"]),
    row(Phoneme::G,       "g",  Consonant,   &["g"],              &["g"]),
    row(Phoneme::P,       "p",  Consonant,   &["p"],              &["p"]),
    row(Phoneme::T,       "t",  Consonant,   &["t"],              &["t"]),
    row(Phoneme::K,       "k",  Consonant,   &["k"],              &["k"]),
    row(Phoneme::V,       "v",  Consonant,   &["v"],              &["v"]),
    row(Phoneme::Dh,      "dh", Consonant,   &["dh"],             &["dh"]),
    row(Phoneme::Z,       "z",  Consonant,   &["z"],              &["z"]),
    row(Phoneme::Zh,      "zh", Consonant,   &["zh"],             &["zh"]),
    row(Phoneme::F,       "f",  Consonant,   &["f"],              &["f"]),
    row(Phoneme::Th,      "th", Consonant,   &["th"],             &["th"]),
    row(Phoneme::S,       "s",  Consonant,   &["s"],              &["s"]),
    row(Phoneme::Sh,      "sh", Consonant,   &["sh"],             &["sh"]),
    row(Phoneme::H,       "h",  Consonant,   &["hh", "hv"],       &["h"]),
    row(Phoneme::Jh,      "jh", Consonant,   &["jh"],             &["jh"]),
    row(Phoneme::Ch,      "ch", Consonant,   &["ch"],             &["ch"]),
    row(Phoneme::Silence, "sil", Silence,    &["pau", "h#", "brth"], &["#"]),
];

impl Phoneme {
    /// Every label, in the order of Figure 1 (monophthongs, diphthongs, consonants), then silence.
    pub fn all() -> impl Iterator<Item = Phoneme> {
        TABLE.iter().map(|r| r.phoneme)
    }

    fn row(self) -> &'static Row {
        // The table holds exactly one row per variant, in declaration order (a test checks).
        &TABLE[self as usize]
    }

    /// The paper's transcription label: `ii`, `@@`, `e@`, `sh` …; `sil` for silence.
    pub fn label(self) -> &'static str {
        self.row().label
    }

    pub fn class(self) -> Class {
        self.row().class
    }

    /// A diphthong as the two monophthongs it glides between, for models that give it no
    /// viseme of its own: `ai` is `a` then `i`, `ou` is `oo` then `u`, `e@` is `e` then `@` …
    pub fn glide(self) -> Option<(Phoneme, Phoneme)> {
        use Phoneme::*;
        Some(match self {
            Ou => (Oo, U),
            Ei => (E, I),
            Au => (A, U),
            Ai => (A, I),
            Oi => (Oo, I),
            Ea => (E, Schwa),
            Ia => (I, Schwa),
            Ua => (U, Schwa),
            _ => return None,
        })
    }

    /// The phoneme whose paper label is `label`.
    pub fn from_label(label: &str) -> Option<Phoneme> {
        TABLE.iter().find(|r| r.label == label).map(|r| r.phoneme)
    }

    /// Maps a phone of `set` onto its paper label; `None` if the set has no such phone.
    pub fn lookup(set: PhoneSet, phone: &str) -> Option<Phoneme> {
        TABLE
            .iter()
            .find(|r| set.phones_of(r).contains(&phone))
            .map(|r| r.phoneme)
    }

    /// Like [`Phoneme::lookup`], but an unknown phone becomes [`FALLBACK`] with a warning
    /// (logged once per phone name, so a long text does not flood the log).
    pub fn from_phone(set: PhoneSet, phone: &str) -> Phoneme {
        if let Some(p) = Phoneme::lookup(set, phone) {
            return p;
        }
        static WARNED: Mutex<Vec<String>> = Mutex::new(Vec::new());
        let mut warned = WARNED.lock().unwrap_or_else(|e| e.into_inner());
        if !warned.iter().any(|w| w == phone) {
            tracing::warn!(
                "unknown {set} phone {phone:?}: shown as the {} viseme",
                FALLBACK.label()
            );
            warned.push(phone.to_owned());
        }
        FALLBACK
    }
}

impl fmt::Display for Phoneme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

impl PhoneSet {
    /// The phone set Festival calls `name` (its `PhoneSet` parameter), if miketalk maps it.
    pub fn from_festival_name(name: &str) -> Option<PhoneSet> {
        match name {
            "radio" => Some(PhoneSet::Radio),
            "mrpa" => Some(PhoneSet::Mrpa),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            PhoneSet::Radio => "radio",
            PhoneSet::Mrpa => "mrpa",
        }
    }

    fn phones_of(self, row: &Row) -> &'static [&'static str] {
        match self {
            PhoneSet::Radio => row.radio,
            PhoneSet::Mrpa => row.mrpa,
        }
    }

    /// Every phone of the set that the table knows.
    pub fn phones(self) -> impl Iterator<Item = &'static str> {
        TABLE
            .iter()
            .flat_map(move |r| self.phones_of(r).iter().copied())
    }
}

impl fmt::Display for PhoneSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn table_has_one_row_per_variant_in_order() {
        for (i, r) in TABLE.iter().enumerate() {
            assert_eq!(r.phoneme as usize, i, "row {i} ({}) out of order", r.label);
        }
        assert_eq!(TABLE.len(), Phoneme::Silence as usize + 1);
    }

    #[test]
    fn figure_one_counts() {
        let count = |c| Phoneme::all().filter(|p| p.class() == c).count();
        assert_eq!(count(Class::Monophthong), 12);
        assert_eq!(count(Class::Diphthong), 8);
        assert_eq!(count(Class::Consonant), 24);
        assert_eq!(count(Class::Silence), 1);
    }

    #[test]
    fn labels_are_unique_and_round_trip() {
        let labels: HashSet<_> = Phoneme::all().map(Phoneme::label).collect();
        assert_eq!(labels.len(), TABLE.len());
        for p in Phoneme::all() {
            assert_eq!(Phoneme::from_label(p.label()), Some(p));
        }
    }

    #[test]
    fn no_phone_maps_twice_within_a_set() {
        for set in [PhoneSet::Radio, PhoneSet::Mrpa] {
            let mut seen = HashSet::new();
            for phone in set.phones() {
                assert!(
                    seen.insert(phone),
                    "{set} phone {phone} appears in two rows"
                );
            }
        }
    }

    #[test]
    fn mrpa_is_the_papers_notation() {
        // Olive et al.'s labels, which the paper uses, are mrpa's: every non-silence
        // mrpa phone maps onto the label of the same name.
        for phone in PhoneSet::Mrpa.phones().filter(|p| *p != "#") {
            assert_eq!(
                Phoneme::lookup(PhoneSet::Mrpa, phone).map(Phoneme::label),
                Some(phone)
            );
        }
    }

    #[test]
    fn radio_examples_from_figure_one() {
        // bead, father, bird, boat, head, then (a flap) and a syllabic n.
        let cases = [
            ("iy", "ii"),
            ("aa", "aa"),
            ("er", "@@"),
            ("ow", "ou"),
            ("hh", "h"),
            ("dx", "d"),
            ("en", "n"),
            ("pau", "sil"),
        ];
        for (phone, label) in cases {
            assert_eq!(Phoneme::from_phone(PhoneSet::Radio, phone).label(), label);
        }
    }

    #[test]
    fn every_diphthong_glides_between_monophthongs() {
        for p in Phoneme::all() {
            match (p.class(), p.glide()) {
                (Class::Diphthong, Some((a, b))) => {
                    assert_eq!(
                        (a.class(), b.class()),
                        (Class::Monophthong, Class::Monophthong),
                        "{p}"
                    );
                }
                (Class::Diphthong, None) => panic!("diphthong {p} has no glide"),
                (_, glide) => assert_eq!(glide, None, "{p}"),
            }
        }
    }

    #[test]
    fn unknown_phone_falls_back_without_panic() {
        assert_eq!(Phoneme::lookup(PhoneSet::Radio, "qq"), None);
        assert_eq!(Phoneme::from_phone(PhoneSet::Radio, "qq"), FALLBACK);
        assert_eq!(Phoneme::from_phone(PhoneSet::Mrpa, ""), FALLBACK);
        assert_eq!(Phoneme::from_phone(PhoneSet::Mrpa, "iy"), FALLBACK);
    }
}
