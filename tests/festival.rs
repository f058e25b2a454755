//! The Festival front end against a real Festival process: timing, audio, hostile text,
//! voices, phone sets, the sentence stream, and recovery from a killed or hung process.

use miketalk_core::tts::Speaker;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use miketalk_core::festival::{Error, Festival, Settings};
use miketalk_core::phoneme::{PhoneSet, Phoneme};

fn festival() -> Festival {
    Festival::start(Settings::default()).expect("Festival starts with its default voice")
}

fn with_voice(voice: &str) -> Festival {
    Festival::start(Settings {
        voice: Some(voice.into()),
        ..Settings::default()
    })
    .unwrap_or_else(|e| panic!("voice {voice}: {e}"))
}

fn rms(samples: &[i16]) -> f64 {
    if samples.is_empty() {
        return 0.0;
    }
    (samples.iter().map(|&s| f64::from(s).powi(2)).sum::<f64>() / samples.len() as f64).sqrt()
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} {pid}");
}

#[test]
fn hello_world_phones_words_and_audio() {
    let mut f = festival();
    assert_eq!(f.voice(), "kal_diphone");
    assert_eq!(f.phone_set(), PhoneSet::Radio);
    let u = f.synthesize("Hello world").unwrap();
    let names: Vec<&str> = u.phones.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        ["pau", "hh", "ax", "l", "ow", "w", "er", "l", "d", "pau"]
    );
    let labels: Vec<&str> = u.phones.iter().map(|p| p.phoneme.label()).collect();
    assert_eq!(
        labels,
        ["sil", "h", "@", "l", "ou", "w", "@@", "l", "d", "sil"]
    );
    let words: Vec<&str> = u.words.iter().map(|w| w.text.as_str()).collect();
    assert_eq!(words, ["Hello", "world"]);
    assert_eq!(u.sample_rate, 16_000);
    // Phones tile the utterance: each starts where the last ended.
    assert_eq!(u.phones[0].start, 0.0);
    for pair in u.phones.windows(2) {
        assert_eq!(pair[0].end, pair[1].start);
        assert!(pair[1].end > pair[1].start, "{:?}", pair[1]);
    }
    // Words span their phones: "hello" starts after the leading pause, "world" ends before the last.
    assert_eq!(u.words[0].start, u.phones[1].start);
    assert_eq!(u.words[1].end, u.phones[8].end);
}

#[test]
fn phones_end_with_the_audio_and_silence_is_silent() {
    for voice in ["kal_diphone", "cmu_us_slt_arctic_hts"] {
        let mut f = with_voice(voice);
        for text in [
            "Hi.",
            "Mama made a pie for Bob.",
            "How much wood would a woodchuck chuck if a woodchuck could chuck wood?",
        ] {
            let u = f.synthesize(text).unwrap();
            let last = u.phones.last().unwrap();
            assert!(
                (last.end - u.duration()).abs() <= 0.010,
                "{voice} {text:?}: last phone ends at {} s, audio at {} s",
                last.end,
                u.duration()
            );
            // The timeline matches the sound: the leading pause is far quieter than speech.
            let rate = f64::from(u.sample_rate);
            let at = |t: f64| ((t * rate) as usize).min(u.samples.len());
            let lead = &u.phones[0];
            assert_eq!(lead.phoneme, Phoneme::Silence);
            let speech_start = at(u.phones[1].start);
            let speech_end = at(u.phones[u.phones.len() - 2].end);
            let quiet = rms(&u.samples[..at(lead.end * 0.8)]);
            let loud = rms(&u.samples[speech_start..speech_end]);
            assert!(
                loud > 20.0 * quiet.max(1.0),
                "{voice} {text:?}: speech rms {loud}, pause rms {quiet}"
            );
        }
    }
}

#[test]
fn the_hts_voice_works() {
    let mut f = with_voice("cmu_us_slt_arctic_hts");
    assert_eq!(f.phone_set(), PhoneSet::Radio);
    let u = f.synthesize("Thank you very much.").unwrap();
    assert!(u.sample_rate >= 16_000);
    assert_eq!(u.words.len(), 4);
    assert!(u.phones.iter().any(|p| p.phoneme == Phoneme::Th));
}

#[test]
fn every_phone_of_festivals_phone_sets_maps() {
    // Walk the phone sets as Festival itself defines them, not as our table lists them.
    let script = "(require 'mrpa_phones)\n\
        (define (mt.list set) (PhoneSet.select set)\n\
          (format t \"SET %s %l\\n\" set (mapcar car (car (cdr (car (PhoneSet.description '(phones))))))))\n\
        (mt.list 'radio)\n(mt.list 'mrpa)\n(fflush nil)\n";
    let out = run_festival_script(script);
    let mut seen = 0;
    for line in out.lines() {
        let Some(rest) = line.strip_prefix("SET ") else {
            continue;
        };
        let (name, list) = rest.split_once(' ').unwrap();
        let set = PhoneSet::from_festival_name(name).unwrap();
        let phones: Vec<&str> = list.trim_matches(['(', ')']).split_whitespace().collect();
        assert!(phones.len() > 40, "{name}: {phones:?}");
        for phone in phones {
            assert!(
                Phoneme::lookup(set, phone).is_some(),
                "{name} phone {phone} has no paper label"
            );
        }
        seen += 1;
    }
    assert_eq!(seen, 2, "Festival listed both phone sets: {out}");
}

fn run_festival_script(script: &str) -> String {
    use std::io::Write;
    let mut child = Command::new("festival")
        .arg("--pipe")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(script.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

const HOSTILE: &[&str] = &[
    r#"") (system "touch MARKER") (""#,
    r#"\") (system \"touch MARKER\") (\""#,
    "hello\"\n(system \"touch MARKER\")\n(format t \"",
    "(system \"touch MARKER\")",
    "'(system \"touch MARKER\") `(,(system \"touch MARKER\"))",
    "end with a backslash \\",
    "\\\") (system \"touch MARKER\") ; \\",
    "x\u{0}\") (system \"touch MARKER\")",
    "ctrl-d \u{4}\") (system \"touch MARKER\")",
    "“smart”\") (system \"touch MARKER\") ; ”",
    "\")\n(mt.done 999999)\n(system \"touch MARKER\")\n(\"",
    "#.(system \"touch MARKER\")",
];

#[test]
fn hostile_text_is_spoken_never_run() {
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("marker");
    let marker_str = marker.to_str().unwrap();
    let mut f = festival();
    for template in HOSTILE {
        let text = template.replace("MARKER", marker_str);
        let result = f.synthesize(&text);
        assert!(result.is_ok(), "{text:?}: {:?}", result.err());
        assert!(!marker.exists(), "Festival ran code from {text:?}");
        // The conversation is still in step: the next sentence gets its own reply.
        let u = f.synthesize("Still here").unwrap();
        let words: Vec<&str> = u.words.iter().map(|w| w.text.as_str()).collect();
        assert_eq!(words, ["Still", "here"], "after {text:?}");
    }
    assert_eq!(f.restarts(), 0, "a hostile text crashed Festival");
}

#[test]
fn the_marker_check_can_fail() {
    // The control for the test above: the same command, given to Festival as code, runs.
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("marker");
    run_festival_script(&format!("(system \"touch {}\")\n", marker.display()));
    assert!(marker.exists());
}

#[test]
fn odd_text_is_spoken_or_skipped() {
    let mut f = festival();
    let cases = [
        ("", 0),
        ("   \n\t", 0),
        ("!!! ... ,,, ((( )))", 0),
        ("\u{1F600}\u{1F680}", 0),
        ("日本語のテキスト", 0),
        ("Call 555-1234 on 12/25/2026, Dr. Smith.", 5),
        ("Café déjà vu, naïve", 3),
        ("$5 and 10% of 3.14", 4),
    ];
    for (text, min_words) in cases {
        let u = f
            .synthesize(text)
            .unwrap_or_else(|e| panic!("{text:?}: {e}"));
        assert!(u.words.len() >= min_words, "{text:?}: {:?}", u.words);
        assert_eq!(u.is_empty(), min_words == 0, "{text:?}");
    }
    assert_eq!(f.restarts(), 0);
}

#[test]
fn a_long_text_streams_sentence_by_sentence_on_one_timeline() {
    let mut f = festival();
    let text = "The first sentence is short. The second one is a little longer than that. \
                Is this the third? Yes, and this is the fourth and last one.";
    let mut speech = f.speak(text);
    let first = speech.next().unwrap().unwrap();
    // Lazy: only the first sentence has been synthesized.
    assert_eq!(speech.speaker().requests(), 1);
    assert!(speech.consumed() < text.len() / 2);
    assert_eq!(first.text, "The first sentence is short.");
    assert_eq!(first.offset, 0);
    let mut expected_offset = first.samples.len() as u64;
    let mut count = 1;
    for u in speech.by_ref() {
        let u = u.unwrap();
        assert_eq!(
            u.offset, expected_offset,
            "{:?} starts where the last ended",
            u.text
        );
        expected_offset += u.samples.len() as u64;
        count += 1;
    }
    assert_eq!(count, 4);
    assert_eq!(speech.samples(), expected_offset);
}

#[test]
fn unknown_voice_is_a_clear_input_error() {
    for voice in ["no_such_voice", "kal_diphone) (system \"ls\""] {
        let err = Festival::start(Settings {
            voice: Some(voice.into()),
            ..Settings::default()
        })
        .err()
        .expect("an unknown voice fails");
        assert!(err.is_bad_input());
        let msg = err.to_string();
        assert!(
            msg.contains("is not installed") && msg.contains("kal_diphone"),
            "{msg}"
        );
    }
}

#[test]
fn missing_festival_names_the_package() {
    let settings = Settings {
        program: "/nonexistent/festival".into(),
        ..Settings::default()
    };
    let err = Festival::start(settings)
        .err()
        .expect("no Festival, no start");
    assert!(matches!(err, Error::NotInstalled { .. }));
    assert!(err.to_string().contains("festvox-kallpc16k"), "{err}");
}

#[test]
fn a_killed_festival_is_restarted() {
    let mut f = festival();
    f.synthesize("Before the kill").unwrap();
    let pid = f.pid().unwrap();
    signal(pid, "-KILL");
    std::thread::sleep(Duration::from_millis(100));
    let u = f.synthesize("After the kill").unwrap();
    assert_eq!(u.words.len(), 3);
    assert_eq!(f.restarts(), 1);
    assert_ne!(f.pid(), Some(pid));
}

#[test]
fn death_mid_utterance_fails_that_utterance_only() {
    let mut f = festival();
    let pid = f.pid().unwrap();
    // Stopped, Festival takes the request but never answers; killed, it never will.
    signal(pid, "-STOP");
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        signal(pid, "-KILL");
    });
    let err = f
        .synthesize("This sentence is cut short")
        .expect_err("a dead Festival fails");
    killer.join().unwrap();
    assert!(matches!(err, Error::Died { .. }), "{err}");
    assert!(err.to_string().contains("signal 9"), "{err}");
    let u = f.synthesize("The next one works").unwrap();
    assert_eq!(u.words.len(), 4);
    assert_eq!(f.restarts(), 1);
}

#[test]
fn a_hung_festival_times_out_and_is_replaced() {
    let settings = Settings {
        timeout: Duration::from_millis(500),
        ..Settings::default()
    };
    let mut f = Festival::start(settings).unwrap();
    let pid = f.pid().unwrap();
    signal(pid, "-STOP");
    let err = f
        .synthesize("Nobody answers this")
        .expect_err("a hung Festival times out");
    assert!(matches!(err, Error::Timeout(_)), "{err}");
    // The hung process is gone, not left stopped.
    assert!(!Path::new(&format!("/proc/{pid}")).exists() || proc_state(pid) == Some('Z'));
    let u = f.synthesize("But this one is answered").unwrap();
    assert_eq!(u.words.len(), 5);
    assert_eq!(f.restarts(), 1);
}

fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit(')').next()?.trim().chars().next()
}

/// Resident memory of process `pid`, in KiB.
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn collecting_festivals_garbage_keeps_its_memory_at_its_baseline() {
    // Each arm: a few sentences to warm up, then 60 more; the growth of Festival's RSS.
    let growth = |collect: bool| {
        let mut festival = Festival::start(Settings::default()).unwrap();
        let sentence =
            |i: usize| format!("Sentence {i} says a few more words than the last one did.");
        for i in 0..5 {
            festival.synthesize(&sentence(i)).unwrap();
            festival.collect_garbage().unwrap();
        }
        let pid = festival.pid().unwrap();
        let start = rss_kib(pid);
        for i in 0..60 {
            festival.synthesize(&sentence(i)).unwrap();
            if collect {
                festival.collect_garbage().unwrap();
            }
        }
        assert_eq!(festival.pid(), Some(pid), "Festival was restarted");
        rss_kib(pid).saturating_sub(start)
    };
    let (without, with) = (growth(false), growth(true));
    eprintln!("Festival's RSS grew {without} KiB without collection, {with} KiB with");
    // The control: without collection the heap does grow, so the check below can fail.
    assert!(
        without > 20_000,
        "grew only {without} KiB without collection"
    );
    assert!(
        with < without / 4,
        "grew {with} KiB with collection, {without} without"
    );
}
