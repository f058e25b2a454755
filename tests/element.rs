//! The `miketalksrc` element: it registers with its pads and caps, plays in real
//! pipelines (timestamps, counts, EOS), writes an MP4 through gst-launch, refuses bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_check as gst_check;

use common::small_model;

const TEXT: &str = "Mama made a pie for Bob.";
/// The bound on every wait: generous, for a loaded two-core machine.
const DEADLINE: Duration = Duration::from_secs(90);

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstmiketalk::plugin::register_static().unwrap();
    });
}

fn source(props: &[(&str, &dyn ToValue)]) -> gst::Element {
    init();
    let mut builder = gst::ElementFactory::make("miketalksrc").name("s");
    for (name, value) in props {
        builder = builder.property(name, value.to_value());
    }
    builder.build().unwrap()
}

fn small_model_path() -> String {
    small_model().1.display().to_string()
}

/// Runs `f` on its own thread and fails the test if it takes longer than [`DEADLINE`].
fn within<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(DEADLINE)
        .unwrap_or_else(|_| panic!("{what} took longer than {DEADLINE:?}"))
}

/// The next EOS or error on `bus`, within [`DEADLINE`].
fn end_of(bus: &gst::Bus) -> gst::Message {
    bus.timed_pop_filtered(
        gst::ClockTime::from_nseconds(DEADLINE.as_nanos() as u64),
        &[gst::MessageType::Eos, gst::MessageType::Error],
    )
    .expect("EOS or an error within the deadline")
}

#[test]
fn registers_with_two_always_src_pads_and_their_caps() {
    let element = source(&[("text", &TEXT), ("model", &small_model_path())]);
    let factory = element.factory().unwrap();
    assert_eq!(factory.name(), "miketalksrc");
    assert_eq!(factory.metadata("klass"), Some("Source/Audio/Video"));
    for (name, media, format) in [
        ("video", "video/x-raw", "RGB"),
        ("audio", "audio/x-raw", "S16LE"),
    ] {
        let pad = element.static_pad(name).unwrap();
        assert_eq!(pad.direction(), gst::PadDirection::Src);
        let templ = pad.pad_template().unwrap();
        assert_eq!(templ.presence(), gst::PadPresence::Always);
        let s = templ.caps().structure(0).unwrap().to_owned();
        assert_eq!(s.name(), media);
        assert_eq!(s.get::<&str>("format").unwrap(), format);
    }
    assert_eq!(
        element.property::<String>("voice"),
        gstmiketalk::festival::DEFAULT_VOICE
    );
    assert_eq!(element.property::<u32>("fps"), 25);
    // Not live: each pad answers a latency query (GStreamer's default) with none.
    for name in ["video", "audio"] {
        let mut q = gst::query::Latency::new();
        assert!(element.static_pad(name).unwrap().query(&mut q), "{name}");
        assert_eq!(q.result(), (false, gst::ClockTime::ZERO, None));
    }

    // Played, each pad sends stream-start, caps for the model and voice, a TIME segment.
    let mut video = gst_check::Harness::with_element(&element, None, Some("video"));
    video.play();
    let first = within("the first frame", {
        let mut h = gst_check::Harness::with_element(
            &source(&[
                ("text", &TEXT),
                ("model", &small_model_path()),
                ("fps", &30u32),
            ]),
            None,
            Some("video"),
        );
        h.play();
        move || {
            let buffer = h.pull().unwrap();
            let caps = h.sinkpad().unwrap().current_caps().unwrap();
            (buffer.pts(), buffer.duration(), buffer.size(), caps)
        }
    });
    let (pts, duration, size, caps) = first;
    let s = caps.structure(0).unwrap();
    assert_eq!(s.name(), "video/x-raw");
    assert_eq!(s.get::<&str>("format").unwrap(), "RGB");
    assert_eq!(s.get::<i32>("width").unwrap(), 120);
    assert_eq!(s.get::<i32>("height").unwrap(), 96);
    assert_eq!(
        s.get::<gst::Fraction>("framerate").unwrap(),
        gst::Fraction::new(30, 1)
    );
    assert_eq!(pts, Some(gst::ClockTime::ZERO));
    assert_eq!(
        duration,
        Some(gst::ClockTime::SECOND.mul_div_floor(1, 30).unwrap())
    );
    assert_eq!(size, 120 * 96 * 3);

    let mut events = Vec::new();
    within("the video pad's first events", move || {
        while let Ok(e) = video.pull_event() {
            let done = e.type_() == gst::EventType::Segment;
            events.push(e);
            if done {
                break;
            }
        }
        let types: Vec<_> = events.iter().map(|e| e.type_()).collect();
        assert_eq!(
            types,
            [
                gst::EventType::StreamStart,
                gst::EventType::Caps,
                gst::EventType::Segment
            ]
        );
        let gst::EventView::Segment(segment) = events[2].view() else {
            unreachable!()
        };
        assert_eq!(segment.segment().format(), gst::Format::Time);
    });

    let audio = within("the first audio", || {
        let mut h = gst_check::Harness::with_element(
            &source(&[("text", &TEXT), ("model", &small_model_path())]),
            None,
            Some("audio"),
        );
        h.play();
        let buffer = h.pull().unwrap();
        let caps = h.sinkpad().unwrap().current_caps().unwrap();
        (buffer.offset(), buffer.pts(), caps)
    });
    let (offset, pts, caps) = audio;
    let s = caps.structure(0).unwrap();
    assert_eq!(s.name(), "audio/x-raw");
    assert_eq!(s.get::<&str>("format").unwrap(), "S16LE");
    assert_eq!(s.get::<&str>("layout").unwrap(), "interleaved");
    assert_eq!(s.get::<i32>("channels").unwrap(), 1);
    assert!(s.get::<i32>("rate").unwrap() >= 8000, "{caps}");
    assert_eq!((offset, pts), (0, Some(gst::ClockTime::ZERO)));
}

/// A buffer as a fakesink saw it: PTS, duration, offset, offset end.
type Stamps = (Option<gst::ClockTime>, Option<gst::ClockTime>, u64, u64);

/// What a fakesink saw: each buffer's timestamps and offsets, and whether EOS came.
#[derive(Default)]
struct Seen {
    buffers: Mutex<Vec<Stamps>>,
    eos: AtomicBool,
}

fn watch(sink: &gst::Element) -> Arc<Seen> {
    let seen = Arc::new(Seen::default());
    let s = Arc::clone(&seen);
    sink.connect("handoff", false, move |args| {
        let buffer = args[1].get::<gst::Buffer>().unwrap();
        s.buffers.lock().unwrap().push((
            buffer.pts(),
            buffer.duration(),
            buffer.offset(),
            buffer.offset_end(),
        ));
        None
    });
    let s = Arc::clone(&seen);
    sink.static_pad("sink").unwrap().add_probe(
        gst::PadProbeType::EVENT_DOWNSTREAM,
        move |_, info| {
            if let Some(gst::PadProbeData::Event(e)) = &info.data
                && e.type_() == gst::EventType::Eos
            {
                s.eos.store(true, Ordering::SeqCst);
            }
            gst::PadProbeReturn::Ok
        },
    );
    seen
}

#[test]
fn a_pipeline_gets_every_frame_at_k_over_fps_and_contiguous_audio_then_eos() {
    init();
    let path = small_model_path();
    let pipeline = gst::parse::launch(&format!(
        "miketalksrc text=\"{TEXT}\" model=\"{path}\" name=s \
         s.video ! fakesink name=v signal-handoffs=true sync=false \
         s.audio ! fakesink name=a signal-handoffs=true sync=false"
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let video = watch(&pipeline.by_name("v").unwrap());
    let audio = watch(&pipeline.by_name("a").unwrap());
    let bus = pipeline.bus().unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let msg = end_of(&bus);
    let rate = pipeline
        .by_name("a")
        .unwrap()
        .static_pad("sink")
        .unwrap()
        .current_caps()
        .unwrap()
        .structure(0)
        .unwrap()
        .get::<i32>("rate")
        .unwrap() as u64;
    pipeline.set_state(gst::State::Null).unwrap();
    assert!(matches!(msg.view(), gst::MessageView::Eos(_)), "{msg:?}");
    assert!(video.eos.load(Ordering::SeqCst) && audio.eos.load(Ordering::SeqCst));

    let frames = video.buffers.lock().unwrap();
    for (k, (pts, duration, _, _)) in frames.iter().enumerate() {
        let k = k as u64;
        let at = |k| gst::ClockTime::SECOND.mul_div_floor(k, 25).unwrap();
        assert_eq!(*pts, Some(at(k)), "frame {k}");
        assert_eq!(*duration, Some(at(k + 1) - at(k)), "frame {k}");
    }
    let chunks = audio.buffers.lock().unwrap();
    let mut next = 0;
    for (i, (pts, _, offset, end)) in chunks.iter().enumerate() {
        assert_eq!(
            *offset, next,
            "audio buffer {i} starts where the one before ended"
        );
        assert!(*end > *offset);
        assert_eq!(
            *pts,
            Some(gst::ClockTime::SECOND.mul_div_floor(*offset, rate).unwrap())
        );
        next = *end;
    }
    let seconds = next as f64 / rate as f64;
    assert!(seconds > 1.0, "{seconds} s of audio");
    let expected = seconds * 25.0;
    assert!(
        (frames.len() as f64 - expected).abs() <= 2.0,
        "{} frames for {seconds:.3} s of audio at 25 fps",
        frames.len()
    );
}

/// This build's folder, where libgstmiketalk.so is, for GStreamer's plugin path.
fn plugin_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_miketalk")).parent().unwrap();
    assert!(
        dir.join("libgstmiketalk.so").is_file(),
        "no libgstmiketalk.so in {}",
        dir.display()
    );
    dir.to_owned()
}

/// Runs a GStreamer tool with this build's plugin, a private registry, and a time limit.
fn gst_tool(registry: &Path, program: &str, args: &[&str]) -> Output {
    Command::new("timeout")
        .args(["-k", "5", &DEADLINE.as_secs().to_string(), program])
        .args(args)
        .env("GST_PLUGIN_PATH", plugin_dir())
        .env("GST_REGISTRY", registry.join("registry.bin"))
        .output()
        .unwrap()
}

#[test]
fn gst_launch_writes_an_mp4_with_x264_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let mp4 = dir.path().join("out.mp4");
    // One argument per word, as a shell passes them; gst-launch quotes each.
    let (text, model, location) = (
        format!("text={TEXT}"),
        format!("model={}", small_model_path()),
        format!("location={}", mp4.display()),
    );
    let description = [
        "miketalksrc",
        &text,
        &model,
        "name=s",
        "s.video",
        "!",
        "videoconvert",
        "!",
        "x264enc",
        "!",
        "h264parse",
        "!",
        "mp4mux",
        "name=m",
        "!",
        "filesink",
        &location,
        "s.audio",
        "!",
        "audioconvert",
        "!",
        "avenc_aac",
        "!",
        "m.",
    ];
    let launched = gst_tool(dir.path(), "gst-launch-1.0", &description);
    let log = String::from_utf8_lossy(&launched.stdout).into_owned()
        + &String::from_utf8_lossy(&launched.stderr);
    assert!(launched.status.success(), "{log}");
    assert!(log.contains("Got EOS"), "{log}");

    let uri = format!("file://{}", mp4.display());
    let found = gst_tool(dir.path(), "gst-discoverer-1.0", &[&uri]);
    let info = String::from_utf8_lossy(&found.stdout);
    assert!(found.status.success(), "{info}");
    assert!(info.contains("video #") && info.contains("H.264"), "{info}");
    assert!(info.contains("audio #") && info.contains("AAC"), "{info}");
    let duration = info
        .lines()
        .find_map(|l| l.trim().strip_prefix("Duration: "))
        .unwrap_or_else(|| panic!("no duration in {info}"));
    let seconds: f64 = duration
        .split(':')
        .fold(0.0, |acc, part| acc * 60.0 + part.parse::<f64>().unwrap());
    assert!(seconds > 1.0, "{duration}");
}

#[test]
fn gst_inspect_lists_the_element_honestly() {
    let dir = tempfile::tempdir().unwrap();
    let inspected = gst_tool(dir.path(), "gst-inspect-1.0", &["miketalksrc"]);
    let out = String::from_utf8_lossy(&inspected.stdout);
    assert!(inspected.status.success(), "{out}");
    for expected in [
        "MikeTalk talking face",
        "Source/Audio/Video",
        "Speaks a text with Festival",
        "SRC template: 'video'",
        "SRC template: 'audio'",
        "format: RGB",
        "format: S16LE",
        "Filename",
        "libgstmiketalk.so",
        "at most 1 MiB",
        "Range: 1 - 120 Default: 25",
        "Default: \"kal_diphone\"",
    ] {
        assert!(out.contains(expected), "no {expected:?} in:\n{out}");
    }
    for property in ["text", "location", "voice", "model", "fps"] {
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with(&format!("{property} "))),
            "no property {property} in:\n{out}"
        );
    }
}

/// Sets up `element` into two fakesinks and asks for PAUSED: the state change must fail
/// with an error from the element saying `expected`.
fn refuses(element: gst::Element, expected: &str) {
    let pipeline = gst::Pipeline::new();
    let (v, a) = (
        gst::ElementFactory::make("fakesink").build().unwrap(),
        gst::ElementFactory::make("fakesink").build().unwrap(),
    );
    pipeline.add_many([&element, &v, &a]).unwrap();
    element.link_pads(Some("video"), &v, None).unwrap();
    element.link_pads(Some("audio"), &a, None).unwrap();
    let bus = pipeline.bus().unwrap();
    let changed = within("a refused state change", {
        let pipeline = pipeline.clone();
        move || pipeline.set_state(gst::State::Paused)
    });
    assert!(changed.is_err(), "the state change succeeded: {changed:?}");
    let msg = end_of(&bus);
    let gst::MessageView::Error(err) = msg.view() else {
        panic!("not an error: {msg:?}");
    };
    assert_eq!(
        err.src().map(|s| s.name().to_string()).as_deref(),
        Some("s")
    );
    let message = err.error().to_string();
    assert!(
        message.contains(expected),
        "{message:?} does not say {expected:?}"
    );
    within("setting a refused pipeline to NULL", move || {
        pipeline.set_state(gst::State::Null).unwrap();
    });
}

#[test]
fn an_unspeakable_text_is_refused() {
    let element = source(&[("text", &"Привет мир"), ("model", &small_model_path())]);
    refuses(
        element,
        "the text has nothing Festival's English voices can speak",
    );
}

#[test]
fn a_missing_model_is_refused() {
    let element = source(&[("text", &TEXT), ("model", &"/nonexistent/face.mtm")]);
    refuses(element, "can't load the model /nonexistent/face.mtm");
}

#[test]
fn a_text_over_one_mebibyte_is_refused() {
    let text = "Bob ate a pie. ".repeat((1 << 20) / 15 + 1);
    assert!(text.len() > 1 << 20);
    let element = source(&[("text", &text), ("model", &small_model_path())]);
    refuses(element, "the text is larger than 1 MiB");
    // The same limit holds for a file.
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), &text).unwrap();
    let element = source(&[
        ("location", &file.path().display().to_string()),
        ("model", &small_model_path()),
    ]);
    refuses(element, "is larger than 1 MiB");
}

#[test]
fn stopping_while_prerolled_or_playing_returns_promptly() {
    init();
    let text = "Mama made a pie for Bob. ".repeat(40);
    let path = small_model_path();
    for target in [gst::State::Paused, gst::State::Playing] {
        let pipeline = gst::parse::launch(&format!(
            "miketalksrc text=\"{text}\" model=\"{path}\" name=s \
             s.video ! queue ! fakesink name=v sync=true s.audio ! fakesink sync=true"
        ))
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
        let bus = pipeline.bus().unwrap();
        pipeline.set_state(target).unwrap();
        // Prerolled: the sinks hold a buffer each and the render thread waits for room.
        let done = bus
            .timed_pop_filtered(
                gst::ClockTime::from_nseconds(DEADLINE.as_nanos() as u64),
                &[gst::MessageType::AsyncDone, gst::MessageType::Error],
            )
            .expect("prerolled within the deadline");
        assert!(
            matches!(done.view(), gst::MessageView::AsyncDone(_)),
            "{done:?}"
        );
        let started = Instant::now();
        within("stopping", move || pipeline.set_state(gst::State::Null)).unwrap();
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{:?}",
            started.elapsed()
        );
    }
}
