//! `miketalk say` as a user runs it: bad input refused in one line, no stray files, and
//! Ctrl-C or SIGTERM ending the stream with a finished, playable file.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn say(args: &[&str], data: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .arg("say")
        .args(args)
        .env("MIKETALK_DATA", data)
        .output()
        .unwrap()
}

fn small_model(dir: &Path) -> std::path::PathBuf {
    let recipe = miketalk_core::model::placeholder::RECIPE
        .replace("width = 360\nheight = 288", "width = 96\nheight = 72");
    let mut r = miketalk_core::model::placeholder::Recipe::parse(&recipe, "recipe").unwrap();
    r.width = 96;
    let manifest = r.draw_into(&dir.join("faces")).unwrap();
    let model = miketalk_core::model::build(&manifest, &|_, _| {}).unwrap();
    let path = dir.join("small.mtm");
    model.save(&path).unwrap();
    path
}

fn one_line_error(o: &Output, code: i32, expected: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        err.trim_end()
            .lines()
            .filter(|l| l.starts_with("miketalk:"))
            .count(),
        1,
        "{err:?}"
    );
    assert!(err.contains(expected), "expected {expected:?} in {err:?}");
}

#[test]
fn bad_say_input_is_refused_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let model = small_model(dir.path());
    let m = model.to_str().unwrap();
    let out = dir.path().join("out.mp4");
    let o = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, i32, &str)> = vec![
        (vec!["hi", "--model", m], 2, "give it with -o"),
        (
            vec!["hi", "-o", "/no/such/dir/x.mp4", "--model", m],
            2,
            "no folder",
        ),
        (
            vec!["hi", "-o", o, "--pipeline", "nope", "--model", m],
            2,
            "no pipeline named \"nope\"",
        ),
        (
            vec![
                "hi",
                "--pipeline-string",
                "videotestsrc ! fakesink",
                "--model",
                m,
            ],
            2,
            "no appsrc named \"video\"",
        ),
        (
            vec![
                "hi",
                "--pipeline-string",
                "appsrc name=video ! nosuchelement ! fakesink appsrc name=audio ! fakesink",
                "--model",
                m,
            ],
            1,
            "nosuchelement",
        ),
        (
            vec![
                "hi",
                "--pipeline-string",
                "appsrc name=video ! ! ! fakesink",
                "--model",
                m,
            ],
            2,
            "invalid",
        ),
        (vec!["", "-o", o, "--model", m], 2, "empty"),
        (
            vec!["hi", "-o", o, "--model", "/no/model.mtm"],
            2,
            "can't read",
        ),
        (
            vec!["hi", "-o", o, "--model", m, "--voice", "nobody"],
            2,
            "not installed",
        ),
        (
            vec!["hi", "--pipeline", "rtp", "--host", "a b;c", "--model", m],
            2,
            "not a host",
        ),
    ];
    for (args, code, expected) in cases {
        one_line_error(&say(&args, dir.path()), code, expected);
    }
    // A file the pipeline can't write: the error names the element; nothing is left.
    let locked = dir.path().join("locked");
    std::fs::create_dir(&locked).unwrap();
    let o = say(
        &[
            "hi",
            "--model",
            m,
            "--pipeline-string",
            "appsrc name=video ! fakesink appsrc name=audio ! queue ! wavenc ! filesink location=/proc/nope/x.wav",
        ],
        dir.path(),
    );
    one_line_error(&o, 1, "filesink");
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.contains(".part") && n != "out.mp4"),
        "stray files: {names:?}"
    );
}

#[test]
fn sigterm_finishes_a_playable_file() {
    let dir = tempfile::tempdir().unwrap();
    let model = small_model(dir.path());
    let out = dir.path().join("long.mp4");
    let text =
        "This is a long talk that will be cut short by a signal, and the file must still play. "
            .repeat(60);
    let mut child = Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(["say", &text, "-o", out.to_str().unwrap(), "--model", model.to_str().unwrap(), "--pipeline-string"])
        // Paced in real time (sync=true on the sink), so the signal lands mid-stream.
        .arg(
            "appsrc name=video ! queue ! videoconvert ! x264enc speed-preset=ultrafast bframes=0 ! h264parse ! queue ! mp4mux name=mux ! filesink location={output} sync=true \
             appsrc name=audio ! queue ! audioconvert ! audioresample ! audio/x-raw,rate=48000 ! avenc_aac ! aacparse ! queue ! mux.",
        )
        .env("MIKETALK_DATA", dir.path())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        child.try_wait().unwrap().is_none(),
        "still talking after 3 s"
    );
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{:?}: {err}", o.status);
    assert!(err.contains("stopped early"), "{err}");
    let frames = miketalk_core::video::Frames::open(&out).unwrap().count();
    // Cut after about 3 s of a talk of minutes: a finished file of the part spoken.
    assert!((25..400).contains(&frames), "{frames} frames");
}
