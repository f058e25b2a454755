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

/// A phone set whose phones miketalk can map onto the paper's labels: Festival's two, and
/// the sets aligners and speech engines write (MFA, CMU, Polly, Azure, BAS, Praat users).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PhoneSet {
    /// US English (kal_diphone, cmu_us_*_arctic_hts): Festival's `radio_phones.scm`.
    Radio,
    /// British English (rab_diphone, gsw_diphone): Festival's `mrpa_phones.scm`.
    Mrpa,
    /// ARPAbet as CMUdict and MFA's English ARPA models write it: any case, stress digits
    /// 0/1/2 ignored (`IY1` is `iy`), but `AH0`, CMUdict's reduced vowel, is the schwa.
    Arpabet,
    /// Wells' SAMPA for English (BAS WebMAUS writes it): `@`, `I`, `i:`, `eI`, `tS` …
    Sampa,
    /// X-SAMPA: SAMPA's symbols plus its own (`r\`, `4`, ``3` ``, ``@` ``), as Polly's
    /// phoneme tables write them.
    XSampa,
    /// IPA, the English subset (MFA's IPA models write it): `ə`, `iː`, `t͡ʃ`, `ɹ` …
    Ipa,
}

/// What a phone of an unknown name stands for: the neutral, half-open schwa mouth, which
/// is the least visible mistake in the middle of speech (silence would close the lips).
pub const FALLBACK: Phoneme = Phoneme::Schwa;

struct Row {
    phoneme: Phoneme,
    label: &'static str,
    class: Class,
    radio: Phones,
    mrpa: Phones,
    arpabet: Phones,
    sampa: Phones,
    /// X-SAMPA's symbols that SAMPA lacks; an X-SAMPA lookup also takes the SAMPA column.
    xsampa: Phones,
    ipa: Phones,
}

/// The phones of one set that one label stands for.
type Phones = &'static [&'static str];

#[allow(clippy::too_many_arguments)]
const fn row(
    phoneme: Phoneme,
    label: &'static str,
    class: Class,
    radio: Phones,
    mrpa: Phones,
    arpabet: Phones,
    sampa: Phones,
    xsampa: Phones,
    ipa: Phones,
) -> Row {
    Row {
        phoneme,
        label,
        class,
        radio,
        mrpa,
        arpabet,
        sampa,
        xsampa,
        ipa,
    }
}

use Class::*;

/// The one table: each paper label, its class, and the phones of each set that it stands
/// for. General American merges the vowels of "body" and "father" (radio `aa`) and has no
/// centring diphthongs, so `o`, `e@`, `i@` and `u@` occur only in the British sets (mrpa,
/// SAMPA, IPA). Syllabic consonants and flaps map to their plain consonant; breaths and
/// MFA's spoken noise (`spn`, laughter or a cough: no phone to show) are silence.
///
/// ARPAbet is radio's ancestor and nearly its twin; where they part: CMUdict has no `ax`
/// and writes every reduced vowel as unstressed `AH0`, so `ah0` is the schwa and only
/// `AH1`/`AH2` are the "but" vowel; TIMIT's `ix`, `ux`, `eng` and the aligners' silences
/// (`sil`, `sp`) are ARPAbet's alone. The SAMPA and IPA columns hold phones with stress,
/// length, syllabicity and (IPA) aspiration, palatalization and tie bars stripped, which
/// lookup strips too: `iː` is `i`, `t͡ʃ` is `tʃ`, `"aI` is `aI`. MFA's IPA models write
/// `c`/`ɟ` for fronted k/g and `ʔ` for the glottal stop of "button", shown as the t it
/// replaces.
///
/// The IPA column also holds the phones of other languages espeak-ng speaks, where the lips
/// take an English phone's shape: French and German `y`, `ʏ`, `ø` and `œ` (rounded like
/// `u`, `ʊ`, `o` and `ɔ`), `ɥ` as `w`, the uvular `ʁ` as `g` and the fricatives `x`, `χ` as
/// `k`; nasal vowels are their oral vowel.
#[rustfmt::skip]
const TABLE: &[Row] = &[
    //                                             radio                   mrpa      arpabet                          SAMPA              X-SAMPA         IPA
    row(Phoneme::Ii,      "ii", Monophthong, &["iy"],                &["ii"],  &["iy"],                          &["i"],            &[],            &["i"]),
    row(Phoneme::I,       "i",  Monophthong, &["ih"],                &["i"],   &["ih", "ix"],                    &["I"],            &[],            &["ɪ", "ᵻ"]),
    row(Phoneme::E,       "e",  Monophthong, &["eh"],                &["e"],   &["eh"],                          &["e", "E"],       &[],            &["ɛ", "e"]),
    row(Phoneme::A,       "a",  Monophthong, &["ae"],                &["a"],   &["ae"],                          &["{"],            &[],            &["æ", "a"]),
    row(Phoneme::O,       "o",  Monophthong, &[],                    &["o"],   &[],                              &["Q"],            &[],            &["ɒ"]),
    row(Phoneme::Aa,      "aa", Monophthong, &["aa"],                &["aa"],  &["aa"],                          &["A"],            &[],            &["ɑ"]),
    row(Phoneme::Uh,      "uh", Monophthong, &["ah"],                &["uh"],  &["ah"],                          &["V"],            &[],            &["ʌ", "ɐ"]),
    row(Phoneme::Oo,      "oo", Monophthong, &["ao"],                &["oo"],  &["ao"],                          &["O"],            &[],            &["ɔ", "œ", "ɶ"]),
    row(Phoneme::U,       "u",  Monophthong, &["uh"],                &["u"],   &["uh"],                          &["U"],            &[],            &["ʊ", "ʏ"]),
    row(Phoneme::Uu,      "uu", Monophthong, &["uw"],                &["uu"],  &["uw", "ux"],                    &["u"],            &[],            &["u", "ʉ", "y"]),
    row(Phoneme::Schwa,   "@",  Monophthong, &["ax"],                &["@"],   &["ax", "ah0"],                   &["@"],            &[],            &["ə"]),
    row(Phoneme::Er,      "@@", Monophthong, &["er", "axr"],         &["@@"],  &["er", "axr"],                   &["3"],            &["3`", "@`"],  &["ɜ", "ɝ", "ɚ", "ɜ˞", "ə˞"]),
    row(Phoneme::Ou,      "ou", Diphthong,   &["ow"],                &["ou"],  &["ow"],                          &["@U", "oU"],     &[],            &["oʊ", "əʊ", "ow", "əw", "o", "ø"]),
    row(Phoneme::Ei,      "ei", Diphthong,   &["ey"],                &["ei"],  &["ey"],                          &["eI"],           &[],            &["eɪ", "ej"]),
    row(Phoneme::Au,      "au", Diphthong,   &["aw"],                &["au"],  &["aw"],                          &["aU"],           &[],            &["aʊ", "aw"]),
    row(Phoneme::Ai,      "ai", Diphthong,   &["ay"],                &["ai"],  &["ay"],                          &["aI"],           &[],            &["aɪ", "aj"]),
    row(Phoneme::Oi,      "oi", Diphthong,   &["oy"],                &["oi"],  &["oy"],                          &["OI"],           &[],            &["ɔɪ", "ɔj"]),
    row(Phoneme::Ea,      "e@", Diphthong,   &[],                    &["e@"],  &[],                              &["e@", "E@"],     &[],            &["eə", "ɛə"]),
    row(Phoneme::Ia,      "i@", Diphthong,   &[],                    &["i@"],  &[],                              &["I@"],           &[],            &["ɪə"]),
    row(Phoneme::Ua,      "u@", Diphthong,   &[],                    &["u@"],  &[],                              &["U@"],           &[],            &["ʊə"]),
    row(Phoneme::R,       "r",  Consonant,   &["r"],                 &["r"],   &["r"],                           &["r"],            &["r\\"],       &["ɹ", "r", "ɻ"]),
    row(Phoneme::L,       "l",  Consonant,   &["l", "el"],           &["l"],   &["l", "el"],                     &["l"],            &["5"],         &["l", "ɫ", "ʎ"]),
    row(Phoneme::W,       "w",  Consonant,   &["w"],                 &["w"],   &["w"],                           &["w"],            &[],            &["w", "ʍ", "ɥ"]),
    row(Phoneme::Y,       "y",  Consonant,   &["y"],                 &["y"],   &["y"],                           &["j"],            &[],            &["j"]),
    row(Phoneme::M,       "m",  Consonant,   &["m", "em"],           &["m"],   &["m", "em"],                     &["m"],            &[],            &["m", "ɱ"]),
    row(Phoneme::N,       "n",  Consonant,   &["n", "en", "nx"],     &["n"],   &["n", "en", "nx"],               &["n"],            &[],            &["n", "ɲ"]),
    row(Phoneme::Ng,      "ng", Consonant,   &["ng"],                &["ng"],  &["ng", "eng"],                   &["N"],            &[],            &["ŋ"]),
    row(Phoneme::B,       "b",  Consonant,   &["b"],                 &["b"],   &["b"],                           &["b"],            &[],            &["b"]),
    row(Phoneme::D,       "d",  Consonant,   &["d", "dx"],           &["d"],   &["d", "dx"],                     &["d"],            &["4"],         &["d", "ɾ"]),
    row(Phoneme::G,       "g",  Consonant,   &["g"],                 &["g"],   &["g"],                           &["g"],            &[],            &["ɡ", "g", "ɟ", "ʁ", "ʀ", "ɣ"]),
    row(Phoneme::P,       "p",  Consonant,   &["p"],                 &["p"],   &["p"],                           &["p"],            &[],            &["p"]),
    row(Phoneme::T,       "t",  Consonant,   &["t"],                 &["t"],   &["t"],                           &["t"],            &[],            &["t", "ʔ"]),
    row(Phoneme::K,       "k",  Consonant,   &["k"],                 &["k"],   &["k"],                           &["k"],            &[],            &["k", "c", "x", "χ"]),
    row(Phoneme::V,       "v",  Consonant,   &["v"],                 &["v"],   &["v"],                           &["v"],            &[],            &["v"]),
    row(Phoneme::Dh,      "dh", Consonant,   &["dh"],                &["dh"],  &["dh"],                          &["D"],            &[],            &["ð"]),
    row(Phoneme::Z,       "z",  Consonant,   &["z"],                 &["z"],   &["z"],                           &["z"],            &[],            &["z"]),
    row(Phoneme::Zh,      "zh", Consonant,   &["zh"],                &["zh"],  &["zh"],                          &["Z"],            &[],            &["ʒ"]),
    row(Phoneme::F,       "f",  Consonant,   &["f"],                 &["f"],   &["f"],                           &["f"],            &[],            &["f"]),
    row(Phoneme::Th,      "th", Consonant,   &["th"],                &["th"],  &["th"],                          &["T"],            &[],            &["θ"]),
    row(Phoneme::S,       "s",  Consonant,   &["s"],                 &["s"],   &["s"],                           &["s"],            &[],            &["s"]),
    row(Phoneme::Sh,      "sh", Consonant,   &["sh"],                &["sh"],  &["sh"],                          &["S"],            &[],            &["ʃ"]),
    row(Phoneme::H,       "h",  Consonant,   &["hh", "hv"],          &["h"],   &["hh", "hv"],                    &["h"],            &[],            &["h", "ç"]),
    row(Phoneme::Jh,      "jh", Consonant,   &["jh"],                &["jh"],  &["jh"],                          &["dZ"],           &[],            &["dʒ", "ʤ"]),
    row(Phoneme::Ch,      "ch", Consonant,   &["ch"],                &["ch"],  &["ch"],                          &["tS"],           &[],            &["tʃ", "ʧ"]),
    row(Phoneme::Silence, "sil", Silence,    &["pau", "h#", "brth"], &["#"],   &["sil", "sp", "spn", "pau", "h#"], &["sil", "<p:>"], &[],            &[]),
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
    /// ARPAbet is read in any case and without stress digits (`AH1` is `ah`, but `AH0` is
    /// the schwa); SAMPA, X-SAMPA and IPA without stress, length and the other marks that
    /// do not change the mouth (see [`TABLE`]).
    pub fn lookup(set: PhoneSet, phone: &str) -> Option<Phoneme> {
        let phone = phone.trim();
        let find = |key: &str| {
            TABLE
                .iter()
                .find(|r| set.columns(r).iter().any(|c| c.contains(&key)))
                .map(|r| r.phoneme)
        };
        match set {
            PhoneSet::Radio | PhoneSet::Mrpa => find(phone),
            PhoneSet::Arpabet => {
                let lower = phone.to_ascii_lowercase();
                find(&lower).or_else(|| find(lower.trim_end_matches(['0', '1', '2'])))
            }
            // As written first: BAS's pause `<p:>` has a colon that is no length mark.
            PhoneSet::Sampa | PhoneSet::XSampa => {
                find(phone).or_else(|| find(&strip(phone, SAMPA_MARKS)))
            }
            PhoneSet::Ipa => find(phone).or_else(|| find(&strip(phone, IPA_MARKS))),
        }
    }

    /// The labels of an IPA string that may hold several phones, as espeak-ng's phoneme
    /// events do (`ɔːɹ` is `oo` then `r`, `aɪɚ` is `ai` then `@@`): its marks stripped as
    /// [`Phoneme::lookup`] strips them, then at each point the longest phone the table
    /// knows. Empty for a string of marks alone; `None` if some part is no known phone.
    pub fn lookup_ipa_sequence(phone: &str) -> Option<Vec<Phoneme>> {
        let chars: Vec<char> = strip(phone.trim(), IPA_MARKS).chars().collect();
        let mut labels = Vec::new();
        let mut at = 0;
        while at < chars.len() {
            let (len, label) = (1..=chars.len() - at).rev().find_map(|len| {
                let piece: String = chars[at..at + len].iter().collect();
                Phoneme::lookup(PhoneSet::Ipa, &piece).map(|l| (len, l))
            })?;
            labels.push(label);
            at += len;
        }
        Some(labels)
    }

    /// Whether `phone` is silence in any set's spelling (`pau`, `sil`, `SIL`, `sp`, `#`,
    /// `<p:>` …), or empty: a timing file's pauses whatever its phone set.
    pub fn is_silence(phone: &str) -> bool {
        phone.trim().is_empty()
            || PhoneSet::ALL
                .iter()
                .any(|&set| Phoneme::lookup(set, phone) == Some(Phoneme::Silence))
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

/// SAMPA's marks that do not change the mouth: stress (`"`, `%`, `'`), length, syllabicity.
const SAMPA_MARKS: &[char] = &['"', '%', '\'', ':', '='];
/// IPA's: stress, length, tie bars, syllabic and non-syllabic marks, aspiration,
/// palatalization, labialization, velarization, nasalization, syllable breaks, dentals,
/// and espeak-ng's `-` after a vowel it may drop.
const IPA_MARKS: &[char] = &[
    'ˈ', 'ˌ', '\'', 'ː', 'ˑ', ':', '\u{361}', '\u{35C}', '\u{329}', '\u{32F}', 'ʰ', 'ʲ', 'ʷ', 'ˠ',
    '\u{303}', '.', '\u{32A}', '-',
];

fn strip(phone: &str, marks: &[char]) -> String {
    phone.chars().filter(|c| !marks.contains(c)).collect()
}

impl PhoneSet {
    /// Every set, in the order [`PhoneSet::detect`] prefers them on a tie: ARPAbet first,
    /// as most aligners and engines write it; SAMPA before X-SAMPA, its superset.
    pub const ALL: [PhoneSet; 6] = [
        PhoneSet::Arpabet,
        PhoneSet::Radio,
        PhoneSet::Mrpa,
        PhoneSet::Sampa,
        PhoneSet::XSampa,
        PhoneSet::Ipa,
    ];

    /// The phone set Festival calls `name` (its `PhoneSet` parameter), if miketalk maps it.
    pub fn from_festival_name(name: &str) -> Option<PhoneSet> {
        match name {
            "radio" => Some(PhoneSet::Radio),
            "mrpa" => Some(PhoneSet::Mrpa),
            _ => None,
        }
    }

    /// The set called `name` in any case: a [`PhoneSet::name`], or `arpa`, `cmu`, `xsampa`.
    pub fn from_name(name: &str) -> Option<PhoneSet> {
        let name = name.trim().to_ascii_lowercase();
        PhoneSet::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .or(match name.as_str() {
                "arpa" | "cmu" => Some(PhoneSet::Arpabet),
                "xsampa" => Some(PhoneSet::XSampa),
                _ => None,
            })
    }

    /// The set called `name` ([`PhoneSet::from_name`]), or the sentence that says it is
    /// unknown and names the sets there are.
    pub fn named(name: &str) -> Result<PhoneSet, String> {
        PhoneSet::from_name(name).ok_or_else(|| {
            let names: Vec<&str> = PhoneSet::ALL.iter().map(|s| s.name()).collect();
            format!(
                "unknown phone set {:?}: the sets are {}",
                crate::input::truncated(name, 40),
                names.join(", ")
            )
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            PhoneSet::Radio => "radio",
            PhoneSet::Mrpa => "mrpa",
            PhoneSet::Arpabet => "arpabet",
            PhoneSet::Sampa => "sampa",
            PhoneSet::XSampa => "x-sampa",
            PhoneSet::Ipa => "ipa",
        }
    }

    /// The set that knows the most of `phones` (silences aside, as every set has them),
    /// counting each occurrence; ties go to the earlier set of [`PhoneSet::ALL`].
    pub fn detect<'a>(phones: impl IntoIterator<Item = &'a str>) -> PhoneSet {
        let phones: Vec<&str> = phones
            .into_iter()
            .filter(|p| !Phoneme::is_silence(p))
            .collect();
        let known = |set: PhoneSet| {
            phones
                .iter()
                .filter(|p| Phoneme::lookup(set, p).is_some())
                .count()
        };
        // max_by_key keeps the last of equal maxima; reversing keeps the first.
        PhoneSet::ALL
            .into_iter()
            .rev()
            .max_by_key(|&set| known(set))
            .unwrap_or(PhoneSet::Arpabet)
    }

    /// The table's columns for this set: X-SAMPA takes SAMPA's symbols besides its own.
    fn columns(self, row: &Row) -> [Phones; 2] {
        match self {
            PhoneSet::Radio => [row.radio, &[]],
            PhoneSet::Mrpa => [row.mrpa, &[]],
            PhoneSet::Arpabet => [row.arpabet, &[]],
            PhoneSet::Sampa => [row.sampa, &[]],
            PhoneSet::XSampa => [row.xsampa, row.sampa],
            PhoneSet::Ipa => [row.ipa, &[]],
        }
    }

    /// Every phone of the set that the table knows.
    pub fn phones(self) -> impl Iterator<Item = &'static str> {
        TABLE
            .iter()
            .flat_map(move |r| self.columns(r).into_iter().flatten().copied())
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
        for set in PhoneSet::ALL {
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

    /// Asserts that each phone of `set` maps onto its paper label.
    fn assert_maps(set: PhoneSet, cases: &[(&str, &str)]) {
        for &(phone, label) in cases {
            assert_eq!(
                Phoneme::lookup(set, phone).map(Phoneme::label),
                Some(label),
                "{set} {phone}"
            );
        }
    }

    #[test]
    fn arpabet_ignores_case_and_stress_but_ah0_is_the_schwa() {
        let cases = [
            ("AH0", "@"),
            ("ah0", "@"),
            ("AH1", "uh"),
            ("AH2", "uh"),
            ("HH", "h"),
            ("ER0", "@@"),
            ("ER1", "@@"),
            ("IY1", "ii"),
            ("OW0", "ou"),
            ("Ch", "ch"),
            ("SPN", "sil"),
        ];
        assert_maps(PhoneSet::Arpabet, &cases);
        assert_eq!(Phoneme::lookup(PhoneSet::Arpabet, "AH3"), None);
    }

    #[test]
    fn sampa_and_x_sampa_examples() {
        let sampa = [
            ("@", "@"),
            ("I", "i"),
            ("i:", "ii"),
            ("\"eI", "ei"),
            ("aI", "ai"),
            ("@U", "ou"),
            ("tS", "ch"),
            ("dZ", "jh"),
            ("S", "sh"),
            ("Z", "zh"),
            ("T", "th"),
            ("D", "dh"),
            ("N", "ng"),
            ("3:", "@@"),
            ("<p:>", "sil"),
        ];
        assert_maps(PhoneSet::Sampa, &sampa);
        // X-SAMPA reads every SAMPA phone too, and its own.
        assert_maps(PhoneSet::XSampa, &sampa);
        let own = [("r\\", "r"), ("4", "d"), ("3`", "@@"), ("@`", "@@")];
        assert_maps(PhoneSet::XSampa, &own);
        for (phone, _) in own {
            assert_eq!(Phoneme::lookup(PhoneSet::Sampa, phone), None, "{phone}");
        }
    }

    #[test]
    fn ipa_ignores_stress_length_and_tie_bars() {
        let cases = [
            ("ə", "@"),
            ("ɪ", "i"),
            ("iː", "ii"),
            ("ˈeɪ", "ei"),
            ("ˌaɪ", "ai"),
            ("oʊ", "ou"),
            ("əʊ", "ou"),
            ("tʃ", "ch"),
            ("t͡ʃ", "ch"),
            ("dʒ", "jh"),
            ("ʃ", "sh"),
            ("ʒ", "zh"),
            ("θ", "th"),
            ("ð", "dh"),
            ("ŋ", "ng"),
            ("ɹ", "r"),
            ("r", "r"),
            ("ɾ", "d"),
            ("pʰ", "p"),
            ("n̩", "n"),
            ("ɡ", "g"),
            // Other languages' phones, as the lips make them: espeak-ng's French and
            // German rounded front vowels, nasal vowels, uvular r and velar fricative.
            ("y", "uu"),
            ("ʏ", "u"),
            ("ø", "ou"),
            ("œ̃", "oo"),
            ("ɑ̃", "aa"),
            ("ʁ", "g"),
            ("x", "k"),
            ("ɥ", "w"),
            ("ə-", "@"),
        ];
        assert_maps(PhoneSet::Ipa, &cases);
    }

    #[test]
    fn silence_in_any_spelling() {
        for s in [
            "pau", "sil", "SIL", "sp", "spn", "h#", "#", "", "  ", "<p:>",
        ] {
            assert!(Phoneme::is_silence(s), "{s:?}");
        }
        for s in ["p", "X", "ax", "@"] {
            assert!(!Phoneme::is_silence(s), "{s:?}");
        }
    }

    #[test]
    fn detect_picks_the_set_that_knows_most_ties_to_arpabet() {
        let arpabet = ["sil", "HH", "AH0", "L", "OW1", "sp"];
        assert_eq!(PhoneSet::detect(arpabet), PhoneSet::Arpabet);
        // Festival's radio labels are ARPAbet's too: a tie.
        assert_eq!(
            PhoneSet::detect(["pau", "hh", "ax", "l", "ow"]),
            PhoneSet::Arpabet
        );
        assert_eq!(
            PhoneSet::detect(["#", "h", "@", "l", "ou", "@@"]),
            PhoneSet::Mrpa
        );
        assert_eq!(PhoneSet::detect(["h", "@", "l", "@U"]), PhoneSet::Sampa);
        assert_eq!(
            PhoneSet::detect(["h", "@", "l", "oU", "r\\"]),
            PhoneSet::XSampa
        );
        assert_eq!(PhoneSet::detect(["h", "ə", "l", "oʊ"]), PhoneSet::Ipa);
        assert_eq!(PhoneSet::detect(["sil"]), PhoneSet::Arpabet);
    }

    #[test]
    fn set_names_round_trip() {
        for set in PhoneSet::ALL {
            assert_eq!(PhoneSet::from_name(set.name()), Some(set));
            assert_eq!(PhoneSet::from_name(&set.name().to_uppercase()), Some(set));
        }
        assert_eq!(PhoneSet::from_name("cmu"), Some(PhoneSet::Arpabet));
        assert_eq!(PhoneSet::from_name("xsampa"), Some(PhoneSet::XSampa));
        assert_eq!(PhoneSet::from_name("klingon"), None);
        assert_eq!(PhoneSet::from_festival_name("arpabet"), None);
    }

    #[test]
    fn unknown_phone_falls_back_without_panic() {
        assert_eq!(Phoneme::lookup(PhoneSet::Radio, "qq"), None);
        assert_eq!(Phoneme::from_phone(PhoneSet::Radio, "qq"), FALLBACK);
        assert_eq!(Phoneme::from_phone(PhoneSet::Mrpa, ""), FALLBACK);
        assert_eq!(Phoneme::from_phone(PhoneSet::Mrpa, "iy"), FALLBACK);
    }
}
