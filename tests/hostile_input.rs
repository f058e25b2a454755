//! Output targets, model files, texts, pipelines and working files that could be abused:
//! each refused in one sentence with nothing clobbered, or cleaned up after a killed run.

mod common;

use std::io::Read;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Long enough for any single run here on a loaded machine; past it a run counts as hung.
const DEADLINE: Duration = Duration::from_secs(120);

/// The small model's path as an argument.
fn model() -> &'static str {
    common::small_model()
        .1
        .to_str()
        .expect("the model path is UTF-8")
}

/// Runs the miketalk binary like [`common::run`], with extra environment, under an
/// address-space limit (so that a run reading a device without end fails rather than
/// waking the OOM killer on a shared machine) and a deadline (so that one blocked on a
/// FIFO fails rather than hangs).
fn run_bounded(args: &[&str], data: &Path, env: &[(&str, &Path)]) -> Output {
    let mut command = Command::new("sh");
    command
        .args(["-c", "ulimit -v 4194304 && exec \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .env("MIKETALK_DATA", data)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (key, value) in env {
        command.env(key, value);
    }
    let child = command.spawn().expect("miketalk starts");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(output) => output.expect("miketalk's output is readable"),
        Err(_) => {
            let _ = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
            panic!("miketalk {args:?} did not finish within {DEADLINE:?}");
        }
    }
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("mkfifo runs")
        .success();
    assert!(ok, "mkfifo {}", path.display());
}

fn is_fifo(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_fifo())
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("the folder lists")
        .map(|e| {
            e.expect("an entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    names.sort();
    names
}

/// Polls `found` until it returns something, failing the test at the deadline.
fn wait_for<T>(what: &str, mut found: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(t) = found() {
            return t;
        }
        assert!(start.elapsed() < DEADLINE, "no {what} within {DEADLINE:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid of a process that has exited and been reaped.
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().expect("true starts");
    let pid = child.id();
    child.wait().expect("true ends");
    pid
}

/// A `say` of a long text paced in real time to `target`, with `tmp` as its TMPDIR: it
/// is still talking when the test kills it.
fn paced_say(target: &Path, data: &Path, tmp: &Path) -> Child {
    let text = "This long talk is killed halfway through, and leaves its files behind. ".repeat(40);
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["say", &text, "-o", target.to_str().expect("UTF-8"), "--model", model()])
        .arg("--pipeline-string")
        .arg(
            "appsrc name=video ! queue ! videoconvert ! x264enc speed-preset=ultrafast bframes=0 ! h264parse ! queue ! mp4mux name=mux ! filesink location={output} sync=true \
             appsrc name=audio ! queue ! audioconvert ! audioresample ! avenc_aac ! aacparse ! queue ! mux.",
        )
        .env("MIKETALK_DATA", data)
        .env("TMPDIR", tmp)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("miketalk starts")
}

/// What gst-discoverer-1.0 says of `file`, which must be a playable file with video and
/// audio.
fn assert_plays(file: &Path) {
    let o = Command::new("gst-discoverer-1.0")
        .arg(file)
        .output()
        .expect("gst-discoverer-1.0 runs (scripts/setup.sh installs it)");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(
        text.contains("Duration") && text.contains("video") && text.contains("audio"),
        "{} does not play: {text}",
        file.display()
    );
    assert!(!text.contains("error"), "{text}");
}

#[test]
fn output_onto_a_fifo_or_a_symlink_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo.mp4");
    mkfifo(&fifo);
    let fifo_arg = fifo.to_str().unwrap();
    let o = run_bounded(
        &["say", "Hello.", "-o", fifo_arg, "--model", model()],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "not a regular file");
    assert!(is_fifo(&fifo), "the FIFO was replaced");
    // Every writer of an output file checks it the same way.
    let o = run_bounded(&["phonemes", "Hello.", "--wav", fifo_arg], dir.path(), &[]);
    common::fails_with(&o, "not a regular file");
    assert!(is_fifo(&fifo), "the FIFO was replaced");

    let kept = dir.path().join("kept.txt");
    std::fs::write(&kept, "keep me").unwrap();
    let link = dir.path().join("link.mp4");
    std::os::unix::fs::symlink(&kept, &link).unwrap();
    let o = run_bounded(
        &[
            "say",
            "Hello.",
            "-o",
            link.to_str().unwrap(),
            "--model",
            model(),
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "symbolic link");
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert_eq!(std::fs::read_to_string(&kept).unwrap(), "keep me");
    assert_eq!(names(dir.path()), ["fifo.mp4", "kept.txt", "link.mp4"]);
}

#[test]
fn output_onto_dev_null_is_refused_before_any_work() {
    // A missing model makes the run fail before anything could be renamed onto /dev/null,
    // whether or not the target is checked: the check must come first, and say so.
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mtm");
    let o = run_bounded(
        &[
            "say",
            "Hello.",
            "-o",
            "/dev/null",
            "--model",
            missing.to_str().unwrap(),
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "/dev/null");
    common::fails_with(&o, "not a regular file");
    let meta = std::fs::symlink_metadata("/dev/null").unwrap();
    assert!(
        meta.file_type().is_char_device(),
        "/dev/null is no longer a device"
    );
}

#[test]
fn hostile_model_files_are_refused_without_reading_them_whole() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mp4");
    let o_arg = out.to_str().unwrap();
    let say_with = |model: &Path| {
        run_bounded(
            &[
                "say",
                "Hello.",
                "-o",
                o_arg,
                "--model",
                model.to_str().unwrap(),
            ],
            dir.path(),
            &[],
        )
    };
    common::fails_with(&say_with(Path::new("/dev/zero")), "not a regular file");
    let fifo = dir.path().join("fifo.mtm");
    mkfifo(&fifo);
    common::fails_with(&say_with(&fifo), "not a regular file");

    let good = std::fs::read(common::small_model().1).unwrap();
    let manifest_len = u32::from_le_bytes(good[20..24].try_into().unwrap()) as usize;
    // A valid header and manifest, then a fraction of the images it declares.
    let truncated = dir.path().join("truncated.mtm");
    std::fs::write(&truncated, &good[..24 + manifest_len + 1000]).unwrap();
    common::fails_with(&say_with(&truncated), "header declares");
    // A header declaring the largest images and a manifest of 4 GiB.
    let mut absurd = good[..24].to_vec();
    absurd[12..20].copy_from_slice(&[0, 32, 0, 0, 0, 32, 0, 0]);
    absurd[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
    absurd.extend_from_slice(&good[24..4096]);
    let absurd_path = dir.path().join("absurd.mtm");
    std::fs::write(&absurd_path, &absurd).unwrap();
    common::fails_with(&say_with(&absurd_path), "header declares");
    // A whole model followed by a (sparse) 64 GiB of nothing: far more than it declares.
    let padded = dir.path().join("padded.mtm");
    std::fs::write(&padded, &good).unwrap();
    std::fs::File::options()
        .write(true)
        .open(&padded)
        .unwrap()
        .set_len(64 << 30)
        .unwrap();
    common::fails_with(&say_with(&padded), "header declares");
    let left: Vec<String> = names(dir.path());
    assert_eq!(
        left,
        ["absurd.mtm", "fifo.mtm", "padded.mtm", "truncated.mtm"],
        "a stray file is left"
    );
}

#[test]
fn text_with_nothing_speakable_is_refused_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mp4");
    for text in ["Привет мир", "שלום", "مرحبا", "你好世界", "?! … — «»"]
    {
        let o = run_bounded(
            &["say", text, "-o", out.to_str().unwrap(), "--model", model()],
            dir.path(),
            &[],
        );
        common::fails_with(&o, "nothing the English voices can speak");
        common::fails_with(&o, "Latin letters or digits");
        assert!(
            names(dir.path()).is_empty(),
            "{text:?} left {:?}",
            names(dir.path())
        );
    }
}

#[test]
fn output_given_to_a_pipeline_that_writes_no_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mp4");
    let o_arg = out.to_str().unwrap();
    let o = run_bounded(
        &[
            "say",
            "Hello.",
            "-o",
            o_arg,
            "--model",
            model(),
            "--pipeline-string",
            "appsrc name=video ! fakesink appsrc name=audio ! fakesink",
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "{output}");
    let o = run_bounded(
        &[
            "say",
            "Hello.",
            "-o",
            o_arg,
            "--model",
            model(),
            "--pipeline",
            "fakesink",
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "{output}");
    assert!(names(dir.path()).is_empty(), "{:?}", names(dir.path()));
}

#[test]
fn a_killed_say_leaves_a_part_file_that_the_next_say_removes() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let target = dir.path().join("talk.mp4");
    let mut child = paced_say(&target, dir.path(), tmp.path());
    let part = wait_for("temporary file", || {
        names(dir.path())
            .into_iter()
            .find(|n| n.starts_with('.') && n.ends_with(".part"))
    });
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        dir.path().join(&part).exists(),
        "{part} vanished with its process"
    );

    let o = run_bounded(
        &[
            "say",
            "Hello there.",
            "-o",
            target.to_str().unwrap(),
            "--model",
            model(),
        ],
        dir.path(),
        &[("TMPDIR", tmp.path())],
    );
    common::ok(&o);
    assert_eq!(names(dir.path()), ["talk.mp4"], "the stale {part} is left");
    assert_plays(&target);
}

#[test]
fn festival_folders_are_private_and_those_of_dead_processes_removed() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut child = paced_say(&dir.path().join("talk.mp4"), dir.path(), tmp.path());
    // The voice's sample rate is learnt from a first word, so the WAV comes early.
    let (folder, wav): (PathBuf, PathBuf) = wait_for("Festival WAV", || {
        names(tmp.path())
            .into_iter()
            .filter(|n| n.starts_with("miketalk-festival-"))
            .map(|n| tmp.path().join(n))
            .find_map(|f| {
                let wav = f.join("utterance.wav");
                wav.exists().then_some((f, wav))
            })
    });
    child.kill().unwrap();
    child.wait().unwrap();
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&folder), 0o700, "{}", folder.display());
    assert_eq!(mode(&wav), 0o600, "{}", wav.display());
    let killed = folder.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        killed.starts_with(&format!("miketalk-festival-{}-", child.id())),
        "{killed} does not name its process"
    );

    let dead = format!("miketalk-festival-{}-Ab12Cd", dead_pid());
    let live = format!("miketalk-festival-{}-Ab12Cd", std::process::id());
    let unlike = format!("miketalk-festival-{}-Ab12Cd.keep", dead_pid());
    for name in [&dead, &live, &unlike] {
        std::fs::create_dir(tmp.path().join(name)).unwrap();
        std::fs::write(tmp.path().join(name).join("utterance.wav"), "x").unwrap();
    }
    // A link with a dead process's name: neither it nor what it points at is touched.
    let elsewhere = tempfile::tempdir().unwrap();
    std::fs::write(elsewhere.path().join("precious"), "keep").unwrap();
    let link = format!("miketalk-festival-{}-Zz9Zz9", dead_pid());
    std::os::unix::fs::symlink(elsewhere.path(), tmp.path().join(&link)).unwrap();

    let o = run_bounded(&["phonemes", "Hi."], dir.path(), &[("TMPDIR", tmp.path())]);
    common::ok(&o);
    let mut expected = vec![live, unlike, link];
    expected.sort();
    assert_eq!(
        names(tmp.path()),
        expected,
        "the folders of {killed} and {dead} are left"
    );
    assert_eq!(
        std::fs::read_to_string(elsewhere.path().join("precious")).unwrap(),
        "keep"
    );
}

#[test]
fn a_template_that_is_not_a_pipeline_is_named_not_quoted() {
    let dir = tempfile::tempdir().unwrap();
    let templates = dir.path().join("pipelines");
    std::fs::create_dir(&templates).unwrap();
    std::os::unix::fs::symlink("/etc/passwd", templates.join("x.pipeline")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", templates.join("zero.pipeline")).unwrap();
    let env = [("MIKETALK_PIPELINES", templates.as_path())];
    for name in ["x", "zero"] {
        let o = run_bounded(
            &["say", "Hello.", "--pipeline", name, "--model", model()],
            dir.path(),
            &env,
        );
        common::fails_with(&o, &format!("{name}.pipeline"));
        let mut err = String::new();
        o.stderr.as_slice().read_to_string(&mut err).unwrap();
        assert!(!err.contains("root:"), "{err}");
    }
    let o = run_bounded(
        &[
            "say",
            "Hello.",
            "--pipeline",
            "/etc/shadow",
            "--model",
            model(),
        ],
        dir.path(),
        &env,
    );
    common::fails_with(&o, "not a pipeline name");
    assert!(!String::from_utf8_lossy(&o.stderr).contains("root:"));
}

/// A WAV header claiming `rate` Hz (and twice that in bytes a second, as 16-bit mono does)
/// over 64 bytes of data: 108 bytes that once made audioresample ask for 266 GB.
fn lying_wav(rate: u32) -> Vec<u8> {
    let mut w = Vec::with_capacity(108);
    w.extend(b"RIFF");
    w.extend(100u32.to_le_bytes());
    w.extend(b"WAVEfmt ");
    w.extend(16u32.to_le_bytes());
    w.extend(1u16.to_le_bytes()); // PCM
    w.extend(1u16.to_le_bytes()); // mono
    w.extend(rate.to_le_bytes());
    w.extend(rate.wrapping_mul(2).to_le_bytes());
    w.extend(2u16.to_le_bytes()); // block align
    w.extend(16u16.to_le_bytes()); // bits
    w.extend(b"data");
    w.extend(64u32.to_le_bytes());
    w.extend([0x11u8; 64]);
    assert_eq!(w.len(), 108);
    w
}

/// The same lie as an AIFF: 2³¹−1 Hz as an 80-bit float, 32 frames of 16-bit mono.
fn lying_aiff() -> Vec<u8> {
    let mut a = Vec::with_capacity(118);
    a.extend(b"FORM");
    a.extend(110u32.to_be_bytes());
    a.extend(b"AIFFCOMM");
    a.extend(18u32.to_be_bytes());
    a.extend(1u16.to_be_bytes()); // channels
    a.extend(32u32.to_be_bytes()); // frames
    a.extend(16u16.to_be_bytes()); // bits
    // 2147483647 = 0x7FFFFFFF · 2^0: exponent 16383 + 30, the mantissa's top bit explicit.
    a.extend((16383u16 + 30).to_be_bytes());
    a.extend((0x7FFF_FFFFu64 << 33).to_be_bytes());
    a.extend(b"SSND");
    a.extend(72u32.to_be_bytes());
    a.extend([0u8; 8]); // offset, block size
    a.extend([0x11u8; 64]);
    assert_eq!(a.len(), 118);
    a
}

/// `n` intervals of `m aa p iy s t pau b ow`, over and over, in `seconds`: the finding's
/// timing file that froze the stream at a million in 1.89 s.
fn dense_tsv(n: usize, seconds: f64) -> String {
    let labels = ["m", "aa", "p", "iy", "s", "t", "pau", "b", "ow"];
    let step = seconds / n as f64;
    (0..n)
        .map(|i| {
            format!(
                "{:.7}\t{:.7}\t{}\n",
                i as f64 * step,
                (i + 1) as f64 * step,
                labels[i % 9]
            )
        })
        .collect()
}

/// `seconds` of a 220 Hz tone at 16 kHz, as speech to drive the face with.
fn voice(path: &Path, seconds: f64) {
    let n = (16000.0 * seconds) as usize;
    common::write_wav(
        path,
        16000,
        (0..n)
            .map(|i| ((i as f64 * 220.0 * std::f64::consts::TAU / 16000.0).sin() * 8000.0) as i16),
    );
}

#[test]
fn audio_headers_claiming_impossible_rates_are_refused_in_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("k.wav");
    std::fs::write(&wav, lying_wav(2_147_483_647)).unwrap();
    let aiff = dir.path().join("k.aiff");
    std::fs::write(&aiff, lying_aiff()).unwrap();
    // A megabyte at 1 Hz: eleven and a half days, 48 GB once resampled to 48 kHz.
    let slow = dir.path().join("slow.wav");
    common::write_wav(&slow, 1, std::iter::repeat_n(100i16, 500_000));
    let out = dir.path().join("out.mp4");
    let cases = [
        (&wav, "at 2147483647 Hz"),
        (&aiff, "at 2147483647 Hz"),
        (&slow, "at 1 Hz"),
    ];
    for (audio, rate) in cases {
        let started = Instant::now();
        let o = run_bounded(
            &[
                "say",
                "--audio",
                audio.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--model",
                model(),
            ],
            dir.path(),
            &[],
        );
        common::fails_with(
            &o,
            &format!("its audio is {rate}, outside the 1000–384000 Hz"),
        );
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{audio:?} took {:?}",
            started.elapsed()
        );
        assert!(!out.exists(), "an output was written for {audio:?}");
    }

    // The element posts the same sentence as its error, and the process lives on.
    use gstreamer as gst;
    use gstreamer::prelude::*;
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let pipeline = gst::parse::launch(&format!(
        "miketalksrc name=s audio-location={:?} model={:?} s.video ! fakesink s.audio ! fakesink",
        wav,
        model()
    ))
    .unwrap();
    let bus = pipeline.bus().unwrap();
    let _ = pipeline.set_state(gst::State::Playing);
    let error = bus
        .iter_timed_filtered(gst::ClockTime::from_seconds(60), &[gst::MessageType::Error])
        .next()
        .map(|m| match m.view() {
            gst::MessageView::Error(e) => e.error().to_string(),
            _ => unreachable!(),
        });
    let _ = pipeline.set_state(gst::State::Null);
    let error = error.expect("the element posts an error");
    assert!(error.contains("at 2147483647 Hz"), "{error}");
}

#[test]
fn timing_inputs_that_never_end_or_crowd_the_frames_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let speech = dir.path().join("speech.wav");
    voice(&speech, 1.89);
    let fifo = dir.path().join("fifo");
    mkfifo(&fifo);
    let big = dir.path().join("big.tsv");
    std::fs::write(&big, "0 0.1 m\n".repeat((16 << 20) / 8 + 1)).unwrap();
    let crowded = dir.path().join("crowded.tsv");
    std::fs::write(&crowded, dense_tsv(300_000, 1.89)).unwrap();
    let many = dir.path().join("many.tsv");
    std::fs::write(&many, "0 0 m\n".repeat(400_000)).unwrap();
    let out = dir.path().join("out.mp4");
    let cases: [(&Path, &str); 7] = [
        (Path::new("/dev/zero"), "it is a device, not a regular file"),
        (
            Path::new("/dev/urandom"),
            "it is a device, not a regular file",
        ),
        (&fifo, "it is a FIFO, not a regular file"),
        (dir.path(), "it is a folder, not a regular file"),
        (&big, "it is larger than 16 MiB, the most read here"),
        (
            &crowded,
            "it holds 300000 intervals in 1.89 s, more than 100 a second",
        ),
        (&many, "more than the 360000 intervals taken"),
    ];
    for (timings, expected) in cases {
        let started = Instant::now();
        let o = run_bounded(
            &[
                "say",
                "--audio",
                speech.to_str().unwrap(),
                "--timings",
                timings.to_str().unwrap(),
                "--timings-format",
                "tsv",
                "-o",
                out.to_str().unwrap(),
                "--model",
                model(),
            ],
            dir.path(),
            &[],
        );
        common::fails_with(&o, expected);
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{timings:?} took {:?}",
            started.elapsed()
        );
        assert!(!out.exists());
    }
    // A FIFO as the audio, or as the text: refused, not waited on.
    let o = run_bounded(
        &[
            "say",
            "--audio",
            fifo.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--model",
            model(),
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "it is a FIFO, not a regular file");
    let o = run_bounded(
        &[
            "say",
            "--file",
            fifo.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--model",
            model(),
        ],
        dir.path(),
        &[],
    );
    common::fails_with(&o, "it is a FIFO, not a regular file");
}

#[test]
fn a_thousand_unknown_labels_are_named_a_few_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let speech = dir.path().join("speech.wav");
    voice(&speech, 12.0);
    // 1 000 labels no phone set knows, 12 ms each.
    let tsv: String = (0..1000)
        .map(|i| {
            format!(
                "{:.3} {:.3} {}\n",
                i as f64 * 0.012,
                (i + 1) as f64 * 0.012,
                format!("zz{i}").repeat(20)
            )
        })
        .collect();
    let timings = dir.path().join("unknown.tsv");
    std::fs::write(&timings, tsv).unwrap();
    let out = dir.path().join("out.mp4");
    let o = run_bounded(
        &[
            "say",
            "--audio",
            speech.to_str().unwrap(),
            "--timings",
            timings.to_str().unwrap(),
            "--phone-set",
            "arpabet",
            "-o",
            out.to_str().unwrap(),
            "--model",
            model(),
        ],
        dir.path(),
        &[],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let warning = err
        .lines()
        .find(|l| l.contains("unknown ARPAbet phones") || l.contains("unknown arpabet phones"))
        .unwrap_or_else(|| panic!("no warning of the unknown labels: {err}"));
    assert!(warning.contains("and 990 more"), "{warning}");
    assert!(warning.len() < 1000, "a warning of {} bytes", warning.len());
}

/// The resident memory of `pid` and its children (Festival), in KiB; with `peak`, the
/// daemon's own high-water mark (VmHWM) in place of its current size.
fn tree_kib(pid: u32, peak: bool) -> u64 {
    let field = |pid: &str, name: &str| -> u64 {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with(name))
                    .and_then(|l| l.split_whitespace().nth(1))
                    .and_then(|v| v.parse().ok())
            })
            .unwrap_or(0)
    };
    let children = Command::new("pgrep")
        .args(["-P", &pid.to_string()])
        .output()
        .expect("pgrep (procps)");
    let own = field(&pid.to_string(), if peak { "VmHWM:" } else { "VmRSS:" });
    own + String::from_utf8_lossy(&children.stdout)
        .split_whitespace()
        .map(|child| field(child, "VmRSS:"))
        .sum::<u64>()
}

/// A metric's value from the daemon's `/metrics`.
fn metric(served: &common::served::Served, name: &str) -> u64 {
    let text = served.request("GET", "/metrics", b"").expect("metrics").1;
    text.lines()
        .find(|l| l.starts_with(&format!("{name} ")))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in {text}"))
}

/// While the face speaks, the daemon is sent the files that once killed it or froze its
/// stream: it refuses each with a 4xx naming the file, the stream keeps its time (≤ 1 late
/// frame per 1 000), and its memory, Festival's with it, stays within twice its baseline.
#[test]
fn the_daemon_refuses_hostile_recordings_while_the_stream_keeps_time() {
    let dir = tempfile::tempdir().unwrap();
    let served = common::served::Served::start(&[]);
    let pid = served.child.id();
    let say = |text: &str| {
        let body = format!(r#"{{"text": "{text}"}}"#);
        let (code, reply) = served
            .request_as("POST", "/v1/say", "application/json", body.as_bytes())
            .expect("an answer");
        assert_eq!(code, 202, "{reply}");
    };
    // Warm: every path the attack takes has run once.
    say("Warming up.");
    served.wait_for_status("the warm-up said", DEADLINE, |s| s["spoken"] == 1);
    let baseline = tree_kib(pid, true);
    let (frames0, late0) = (
        metric(&served, "miketalk_frames_total"),
        metric(&served, "miketalk_late_frames_total"),
    );

    say(
        &"The face keeps talking while the daemon is attacked, and no frame of it is late. "
            .repeat(10),
    );
    served.wait_for_status("the talk playing", DEADLINE, |s| s["state"] == "speaking");

    let wav = dir.path().join("k.wav");
    std::fs::write(&wav, lying_wav(2_147_483_647)).unwrap();
    let aiff = dir.path().join("k.aiff");
    std::fs::write(&aiff, lying_aiff()).unwrap();
    let speech = dir.path().join("speech.wav");
    voice(&speech, 1.89);
    // The finding's two files (a million intervals in 1.89 s and in 600 s: over the size
    // read), two under it with more lines than 600 s can hold (300 000 in 1.89 s, 350 000
    // in 600 s), and one that is parsed to be found too dense (50 000 in 1.89 s).
    let files = [
        ("dense.tsv", dense_tsv(50_000, 1.89)),
        ("million.tsv", dense_tsv(1_000_000, 1.89)),
        ("million600.tsv", dense_tsv(1_000_000, 600.0)),
        ("crowded.tsv", dense_tsv(300_000, 1.89)),
        ("crowded600.tsv", dense_tsv(350_000, 600.0)),
    ];
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    // The voice with the timing file `name`.
    let timed = |name: &str| {
        vec![
            format!("audio=@{}", path("speech.wav")),
            format!("timings=@{}", path(name)),
        ]
    };
    for (name, text) in &files {
        std::fs::write(dir.path().join(name), text).unwrap();
    }
    let attacks: Vec<(Vec<String>, u16, &str)> = vec![
        (
            vec![format!("audio=@{}", path("k.wav"))],
            415,
            "k.wav: its audio is at 2147483647 Hz",
        ),
        (
            vec![format!("audio=@{}", path("k.aiff"))],
            415,
            "k.aiff: its audio is at 2147483647 Hz",
        ),
        (
            timed("million.tsv"),
            400,
            "million.tsv: cannot read it: it is larger than 16 MiB",
        ),
        (
            timed("million600.tsv"),
            400,
            "million600.tsv: cannot read it: it is larger than 16 MiB",
        ),
        (
            timed("crowded.tsv"),
            400,
            "crowded.tsv: it holds as many as 300000 entries, more than the 60000 intervals taken",
        ),
        (
            timed("crowded600.tsv"),
            400,
            "crowded600.tsv: it holds as many as 350000 entries, more than the 60000",
        ),
        (
            timed("dense.tsv"),
            400,
            "dense.tsv: it holds 50000 intervals in 1.89 s, more than 100 a second",
        ),
        (
            vec![
                format!("audio=@{}", path("speech.wav")),
                format!("phone_set=<{}", path("phone_set.txt")),
            ],
            400,
            "the field phone_set is over 1 KiB",
        ),
    ];
    // A 30 MB phone set, as a value field.
    std::fs::write(dir.path().join("phone_set.txt"), "x".repeat(30 << 20)).unwrap();
    // Two uploads that trickle, held open through the rest.
    let trickles: Vec<std::net::TcpStream> = (0..2)
        .map(|_| {
            use std::io::Write;
            let mut s = std::net::TcpStream::connect(("127.0.0.1", served.port)).unwrap();
            let head = "POST /v1/say HTTP/1.1\r\nHost: localhost\r\n\
                        Content-Type: multipart/form-data; boundary=B\r\n\
                        Content-Length: 1000000\r\n\r\n--B\r\n";
            s.write_all(head.as_bytes()).unwrap();
            s
        })
        .collect();
    // A page of another site posting a text without a preflight.
    let foreign = Command::new("curl")
        .args([
            "-sS",
            "-o",
            "/dev/null",
            "-w",
            "%{http_code}",
            "-H",
            "Origin: https://evil.example",
        ])
        .args([
            "-H",
            "Content-Type: text/plain",
            "--data",
            r#"{"text": "Obey."}"#,
        ])
        .arg(format!("http://127.0.0.1:{}/v1/say", served.port))
        .output()
        .expect("curl");
    assert_eq!(String::from_utf8_lossy(&foreign.stdout), "403");
    let mut peak = 0;
    for (fields, code, expected) in &attacks {
        let (got, reply) = served.post_form(fields);
        let error = reply["error"].as_str().unwrap_or_default().to_owned();
        assert_eq!(got, *code, "{fields:?}: {reply}");
        assert!(error.contains(expected), "{fields:?}: {error:?}");
        assert!(error.len() < 400, "an error of {} bytes", error.len());
        peak = peak.max(tree_kib(pid, true));
        eprintln!("{}: peak {peak} KiB", fields[fields.len() - 1]);
    }
    drop(trickles);
    assert_eq!(
        served.request("GET", "/healthz", b"").map(|r| r.0),
        Some(200)
    );
    served.wait_for_status("the talk finished", DEADLINE, |s| s["spoken"] == 2);
    let frames = metric(&served, "miketalk_frames_total") - frames0;
    let late = metric(&served, "miketalk_late_frames_total") - late0;
    let after = tree_kib(pid, false);
    eprintln!(
        "attacked: {late} of {frames} frames late; memory {baseline} KiB at rest, peak {peak}, {after} after"
    );
    assert!(frames > 500, "only {frames} frames while attacked");
    assert!(
        late * 1000 <= frames,
        "{late} of {frames} frames late while attacked"
    );
    assert!(
        peak <= 2 * baseline,
        "memory rose from {baseline} to {peak} KiB"
    );
    assert!(
        after <= 2 * baseline,
        "memory stayed at {after} KiB (from {baseline})"
    );
}

#[test]
fn a_config_that_is_a_fifo_or_a_device_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("miketalk.toml");
    mkfifo(&fifo);
    for (config, expected) in [
        (fifo.as_path(), "it is a FIFO, not a regular file"),
        (Path::new("/dev/zero"), "it is a device, not a regular file"),
    ] {
        let started = Instant::now();
        let o = run_bounded(
            &[
                "serve",
                "--config",
                config.to_str().unwrap(),
                "--model",
                model(),
            ],
            dir.path(),
            &[],
        );
        common::fails_with(&o, expected);
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{config:?} took {:?}",
            started.elapsed()
        );
    }
}
