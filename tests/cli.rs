//! The `miketalk` binary as a user runs it: output formats, input sources, and one clear
//! line with the right exit code for every kind of bad input.

use std::path::Path;
use std::process::{Command, Output, Stdio};

fn miketalk(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .output()
        .unwrap()
}

fn with_stdin(args: &[&str], input: &[u8]) -> Output {
    use std::io::Write;
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// A failure: the exit code, and the one line on stderr that says why.
fn failure(o: &Output) -> (i32, String) {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    assert!(err.starts_with("miketalk: "), "{err}");
    (o.status.code().unwrap(), err)
}

#[test]
fn hello_world_as_tsv() {
    let o = miketalk(&["phonemes", "Hello world"]);
    assert!(o.status.success(), "{o:?}");
    let out = stdout(&o);
    let mut lines = out.lines();
    assert_eq!(lines.next(), Some("start\tend\tphone\tlabel\tword"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split('\t').collect()).collect();
    let phones: Vec<&str> = rows.iter().map(|r| r[2]).collect();
    assert_eq!(
        phones,
        ["pau", "hh", "ax", "l", "ow", "w", "er", "l", "d", "pau"]
    );
    assert_eq!(rows[1][3], "h");
    assert_eq!(rows[1][4], "Hello");
    assert_eq!(rows[5][4], "world");
    assert_eq!(rows[0][4], "");
    assert_eq!(rows[0][0], "0.000");
}

#[test]
fn json_has_phones_words_and_a_consistent_duration() {
    let o = miketalk(&[
        "phonemes",
        "--format",
        "json",
        "One sentence. And another one!",
    ]);
    assert!(o.status.success(), "{o:?}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let phones = v["phones"].as_array().unwrap();
    let words = v["words"].as_array().unwrap();
    assert_eq!(v["voice"], "kal_diphone");
    assert_eq!(v["sample_rate"], 16000);
    let texts: Vec<&str> = words.iter().map(|w| w["word"].as_str().unwrap()).collect();
    assert_eq!(texts, ["One", "sentence", "And", "another", "one"]);
    let mut last_end = 0.0;
    for p in phones {
        let (start, end) = (p["start"].as_f64().unwrap(), p["end"].as_f64().unwrap());
        assert!((start - last_end).abs() < 1e-5, "gap before {p}");
        assert!(end >= start);
        assert!(p["phone"].is_string() && p["label"].is_string());
        last_end = end;
    }
    assert!((v["duration"].as_f64().unwrap() - last_end).abs() < 1e-5);
    // The second sentence's words come after the first sentence's audio.
    assert!(words[2]["start"].as_f64().unwrap() > words[1]["end"].as_f64().unwrap());
}

#[test]
fn text_from_stdin_and_from_a_file() {
    let o = with_stdin(&["phonemes", "-"], b"Hello world\n");
    assert!(o.status.success(), "{o:?}");
    assert_eq!(stdout(&o), stdout(&miketalk(&["phonemes", "Hello world"])));
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("text.txt");
    std::fs::write(&file, "Hello world").unwrap();
    let o = miketalk(&["phonemes", "--file", file.to_str().unwrap()]);
    assert_eq!(stdout(&o), stdout(&miketalk(&["phonemes", "Hello world"])));
    let o = with_stdin(&["phonemes", "--file", "-"], b"Hello world");
    assert_eq!(stdout(&o), stdout(&miketalk(&["phonemes", "Hello world"])));
}

#[test]
fn wav_output_matches_the_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("out.wav");
    let o = miketalk(&[
        "phonemes",
        "--format",
        "json",
        "--wav",
        wav.to_str().unwrap(),
        "First. Second one.",
    ]);
    assert!(o.status.success(), "{o:?}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let reader = hound::WavReader::open(&wav).unwrap();
    let spec = reader.spec();
    assert_eq!(
        (spec.channels, spec.sample_rate, spec.bits_per_sample),
        (1, 16000, 16)
    );
    let seconds = f64::from(reader.duration()) / 16000.0;
    assert!(
        (seconds - v["duration"].as_f64().unwrap()).abs() < 1e-4,
        "{seconds}"
    );
    // Only the finished file is left: no temporary beside it.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn bad_input_gets_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad_utf8 = dir.path().join("latin1.txt");
    std::fs::write(&bad_utf8, b"caf\xe9 au lait").unwrap();
    let bad = bad_utf8.to_str().unwrap();
    let folder = dir.path().to_str().unwrap();
    let wav_in_missing_dir = dir.path().join("no/such/dir/out.wav");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["phonemes", ""], "empty"),
        (vec!["phonemes", " \n\t "], "empty"),
        (vec!["phonemes", "--file", bad], "not valid UTF-8"),
        (
            vec!["phonemes", "--file", "/no/such/file.txt"],
            "No such file",
        ),
        (
            vec!["phonemes", "--file", folder],
            "it is a folder, not a regular file",
        ),
        (vec!["phonemes", "?!... ()"], "nothing Festival can speak"),
        (vec!["phonemes", "--voice", "nobody", "hi"], "not installed"),
        (
            vec!["phonemes", "--voice", "x) (system \"id\")", "hi"],
            "not installed",
        ),
        (vec!["phonemes", "--format", "xml", "hi"], "invalid value"),
        (
            vec![
                "phonemes",
                "--wav",
                wav_in_missing_dir.to_str().unwrap(),
                "hi",
            ],
            "no folder",
        ),
        (vec!["phonemes"], "required"),
        (vec!["nonsense"], "unrecognized subcommand"),
    ];
    for (args, expected) in cases {
        let o = miketalk(&args);
        if args.len() == 1 || args.contains(&"xml") {
            // clap's own usage errors: exit 2 with a usage block.
            assert_eq!(o.status.code(), Some(2), "{args:?}");
            assert!(
                String::from_utf8_lossy(&o.stderr).contains(expected),
                "{args:?}: {o:?}"
            );
            continue;
        }
        let (code, err) = failure(&o);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(expected), "{args:?}: {err}");
    }
    let o = with_stdin(&["phonemes", "-"], b"\xff\xfe\x00");
    let (code, err) = failure(&o);
    assert_eq!(code, 2);
    assert!(err.contains("standard input is not valid UTF-8"), "{err}");
}

#[test]
fn missing_festival_is_a_runtime_error_naming_the_package() {
    let o = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["phonemes", "hi"])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let (code, err) = failure(&o);
    assert_eq!(code, 1);
    assert!(
        err.contains("Festival is not installed") && err.contains("festvox-kallpc16k"),
        "{err}"
    );
}

#[test]
fn voices_lists_the_installed_voices() {
    let o = miketalk(&["voices"]);
    assert!(o.status.success(), "{o:?}");
    let out = stdout(&o);
    assert!(out.lines().any(|l| l == "kal_diphone  (default)"), "{out}");
    assert!(out.lines().any(|l| l == "cmu_us_slt_arctic_hts"), "{out}");
    let o = miketalk(&[
        "phonemes",
        "--voice",
        "cmu_us_slt_arctic_hts",
        "--format",
        "json",
        "Hi",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["voice"], "cmu_us_slt_arctic_hts");
    assert_ne!(v["sample_rate"], 16000);
}

#[test]
fn help_tells_the_options() {
    let o = miketalk(&["phonemes", "--help"]);
    assert!(o.status.success());
    let help = stdout(&o);
    for option in [
        "--format",
        "--wav",
        "--voice",
        "--file",
        "tsv",
        "json",
        "kal_diphone",
    ] {
        assert!(help.contains(option), "--help lacks {option}: {help}");
    }
}

#[test]
fn a_closed_pipe_is_not_an_error() {
    let text = "Say this. ".repeat(50);
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["phonemes", &text])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{o:?}");
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Peak resident memory of a running process, in KiB (`VmHWM`).
fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn a_long_text_streams_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("big.txt");
    let output = dir.path().join("big.tsv");
    let paragraph = "Mama made a pie for Bob. The quick brown fox jumps over the lazy dog! \
                     Is it 3.5 km to Dr. Smith's house? \u{1F600} Yes, it is; take the 10:15 bus.\n\n";
    // A quarter of a megabyte: 7 000 sentences, whose audio, were it all kept, would take
    // over half a gigabyte; the output is 6 MB.
    let text = paragraph.repeat(250_000 / paragraph.len() + 1);
    assert!(text.len() >= 250_000);
    std::fs::write(&input, &text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["phonemes", "--file", input.to_str().unwrap()])
        .stdout(std::fs::File::create(&output).unwrap())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut peak = 0;
    while child.try_wait().unwrap().is_none() {
        peak = peak.max(peak_rss_kib(pid).unwrap_or(0));
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = std::fs::read_to_string(&output).unwrap();
    let sentences = text.matches("Mama made").count();
    let rows = out.lines().filter(|l| l.ends_with("\tMama")).count();
    // Every paragraph was spoken: each "Mama" is four phones (m aa m ax).
    assert_eq!(rows, 4 * sentences, "not every sentence was spoken");
    let output_kib = out.len() as u64 / 1024;
    assert!(output_kib > 5_000, "{output_kib} KiB of output");
    // Memory holds the input and one sentence at a time, not every sentence's audio.
    eprintln!("peak RSS {peak} KiB for {output_kib} KiB of output");
    assert!(
        peak < 48 * 1024,
        "peak RSS {peak} KiB for {output_kib} KiB of output"
    );
    assert!(Path::new(&output).exists());
}
