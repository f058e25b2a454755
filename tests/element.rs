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

const TEXT: &str = "Mama made a pie for Bob.";
/// The bound on every wait: generous, for a loaded two-core machine.
const DEADLINE: Duration = Duration::from_secs(90);

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstmiketalk::register_static().unwrap();
    });
}

/// An element of `factory` named `name`, with `props` set.
fn element(factory: &str, name: &str, props: &[(&str, &dyn ToValue)]) -> gst::Element {
    init();
    let mut builder = gst::ElementFactory::make(factory).name(name);
    for (name, value) in props {
        builder = builder.property(name, value.to_value());
    }
    builder.build().unwrap()
}

fn source(props: &[(&str, &dyn ToValue)]) -> gst::Element {
    element("miketalksrc", "s", props)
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
    let element = source(&[("text", &TEXT), ("model", &common::small_model_path())]);
    let factory = element.factory().unwrap();
    assert_eq!(factory.name(), "miketalksrc");
    assert_eq!(factory.metadata("klass"), Some("Source/Audio/Video"));
    for (name, media, formats) in [
        ("video", "video/x-raw", "{ (string)I420, (string)RGB }"),
        ("audio", "audio/x-raw", "S16LE"),
    ] {
        let pad = element.static_pad(name).unwrap();
        assert_eq!(pad.direction(), gst::PadDirection::Src);
        let templ = pad.pad_template().unwrap();
        assert_eq!(templ.presence(), gst::PadPresence::Always);
        let s = templ.caps().structure(0).unwrap().to_owned();
        assert_eq!(s.name(), media);
        let format = s.value("format").unwrap();
        let shown = format
            .get::<gst::List>()
            .map(|_| format.serialize().unwrap().to_string())
            .unwrap_or_else(|_| format.get::<String>().unwrap());
        assert_eq!(shown, formats);
    }
    assert_eq!(
        element.property::<String>("voice"),
        miketalk_core::festival::DEFAULT_VOICE
    );
    assert_eq!(element.property::<u32>("fps"), 25);
    // Not live: each pad answers a latency query (GStreamer's default) with none.
    for name in ["video", "audio"] {
        let mut q = gst::query::Latency::new();
        assert!(element.static_pad(name).unwrap().query(&mut q), "{name}");
        assert_eq!(q.result(), (false, gst::ClockTime::ZERO, None));
    }

    // Played, each pad sends stream-start, caps for the model and voice, a TIME segment.
    // Downstream taking anything gets I420 (BT.601); asking for RGB gets RGB.
    let mut video = gst_check::Harness::with_element(&element, None, Some("video"));
    video.play();
    let first = common::within(DEADLINE, "the first frame", {
        let mut h = gst_check::Harness::with_element(
            &source(&[
                ("text", &TEXT),
                ("model", &common::small_model_path()),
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
    assert_eq!(s.get::<&str>("format").unwrap(), "I420");
    assert_eq!(s.get::<&str>("colorimetry").unwrap(), "bt601");
    assert_eq!(s.get::<&str>("chroma-site").unwrap(), "mpeg2");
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
    assert_eq!(size, 120 * 96 * 3 / 2);
    let rgb = common::within(DEADLINE, "an RGB frame", || {
        let mut h = gst_check::Harness::with_element(
            &source(&[("text", &TEXT), ("model", &common::small_model_path())]),
            None,
            Some("video"),
        );
        h.set_sink_caps_str("video/x-raw,format=RGB");
        h.play();
        let buffer = h.pull().unwrap();
        let caps = h.sinkpad().unwrap().current_caps().unwrap();
        (buffer.size(), caps)
    });
    let s = rgb.1.structure(0).unwrap();
    assert_eq!(s.get::<&str>("format").unwrap(), "RGB");
    // RGB rows are padded to 4 bytes: 120 × 3 = 360 is a multiple of 4.
    assert_eq!(rgb.0, 120 * 96 * 3);

    let mut events = Vec::new();
    common::within(DEADLINE, "the video pad's first events", move || {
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

    let audio = common::within(DEADLINE, "the first audio", || {
        let mut h = gst_check::Harness::with_element(
            &source(&[("text", &TEXT), ("model", &common::small_model_path())]),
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
    let path = common::small_model_path();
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

/// Runs gst-launch-1.0 on `description` (one argument per word, as a shell passes them)
/// and reads the MP4 it wrote at `mp4` back with gst-discoverer-1.0: its report, and
/// its duration in seconds.
fn launch_mp4(dir: &Path, description: &[&str], mp4: &Path) -> (String, f64) {
    let launched = gst_tool(dir, "gst-launch-1.0", description);
    let log = String::from_utf8_lossy(&launched.stdout).into_owned()
        + &String::from_utf8_lossy(&launched.stderr);
    assert!(launched.status.success(), "{log}");
    assert!(log.contains("Got EOS"), "{log}");

    let uri = format!("file://{}", mp4.display());
    let found = gst_tool(dir, "gst-discoverer-1.0", &["-v", &uri]);
    let info = String::from_utf8_lossy(&found.stdout).into_owned();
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
    (info, seconds)
}

/// `miketalksrc` into x264enc with `x264` settings (none: its defaults, seconds of
/// lookahead), a muxer and default queues: the pipeline runs to the end.
fn gst_launch_source_to_mp4(x264: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let mp4 = dir.path().join("out.mp4");
    let (text, model, location) = (
        format!("text={TEXT}"),
        format!("model={}", common::small_model_path()),
        format!("location={}", mp4.display()),
    );
    let mut description = vec!["miketalksrc", &text, &model, "name=s", "s.video", "!"];
    description.extend(["queue", "!", "videoconvert", "!", "x264enc"]);
    description.extend(x264);
    description.extend(["!", "h264parse", "!", "mp4mux", "name=m", "!", "filesink"]);
    description.extend([
        location.as_str(),
        "s.audio",
        "!",
        "queue",
        "!",
        "audioconvert",
    ]);
    description.extend(["!", "avenc_aac", "!", "m."]);
    let (info, seconds) = launch_mp4(dir.path(), &description, &mp4);
    assert!(seconds > 1.0, "{seconds} s");
    // Negotiated I420 from the element: x264 writes 4:2:0, not 4:4:4.
    assert!(!info.contains("4:4:4"), "{info}");
}

#[test]
fn gst_launch_writes_an_mp4_with_x264_defaults() {
    gst_launch_source_to_mp4(&[]);
}

#[test]
fn gst_launch_writes_an_mp4_with_b_frames_and_a_long_lookahead() {
    gst_launch_source_to_mp4(&["bframes=3", "rc-lookahead=60"]);
}

/// EOS returned by downstream (identity's `eos-after`, no queue between) ends each pad with
/// an EOS event, as a base source does, and the other pad keeps flowing until it ends too:
/// the live idle face recorded for a number of frames is a whole MP4, and gst-launch exits.
#[test]
fn gst_launch_ends_a_live_recording_when_downstream_returns_eos() {
    let dir = tempfile::tempdir().unwrap();
    let mp4 = dir.path().join("idle.mp4");
    let (model, location) = (
        format!("model={}", common::small_model_path()),
        format!("location={}", mp4.display()),
    );
    let description = [
        "miketalksrc",
        "is-live=true",
        &model,
        "name=s",
        "s.video",
        "!",
        "identity",
        "eos-after=50",
        "!",
        "videoconvert",
        "!",
        "x264enc",
        "tune=zerolatency",
        "!",
        "h264parse",
        "!",
        "queue",
        "!",
        "mp4mux",
        "name=m",
        "!",
        "filesink",
        &location,
        "s.audio",
        "!",
        "identity",
        "eos-after=50",
        "!",
        "audioconvert",
        "!",
        "avenc_aac",
        "!",
        "aacparse",
        "!",
        "queue",
        "!",
        "m.",
    ];
    let (_, seconds) = launch_mp4(dir.path(), &description, &mp4);
    // 50 frames at the model's 25 fps.
    assert!((1.9..2.2).contains(&seconds), "{seconds} s");
}

#[test]
fn gst_inspect_lists_the_plugin_with_both_elements() {
    let dir = tempfile::tempdir().unwrap();
    // `--plugin`: the element `miketalk` (the filter) has the plugin's name.
    let inspected = gst_tool(dir.path(), "gst-inspect-1.0", &["--plugin", "miketalk"]);
    let out = String::from_utf8_lossy(&inspected.stdout);
    assert!(inspected.status.success(), "{out}");
    for expected in [
        "Plugin Details",
        "libgstmiketalk.so",
        "miketalksrc: MikeTalk talking face",
        "miketalk: MikeTalk text to talking face",
        "2 elements",
    ] {
        assert!(out.contains(expected), "no {expected:?} in:\n{out}");
    }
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
        "I420",
        "RGB",
        "format: S16LE",
        "Element Actions",
        "\"say\"",
        "\"interrupt\"",
        "Filename",
        "libgstmiketalk.so",
        "at most 1 MiB",
        "Range: 1 - 120 Default: 25",
        "Default: \"kal_diphone\"",
    ] {
        assert!(out.contains(expected), "no {expected:?} in:\n{out}");
    }
    for property in [
        "text",
        "location",
        "voice",
        "model",
        "fps",
        "is-live",
        "latency",
        "queue-size",
        "blinks",
        "head-motion",
        "seed",
    ] {
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with(&format!("{property} "))),
            "no property {property} in:\n{out}"
        );
    }
}

#[test]
fn the_enum_properties_list_their_values_and_a_bad_one_fails_at_parse_time() {
    let dir = tempfile::tempdir().unwrap();
    let inspected = gst_tool(dir.path(), "gst-inspect-1.0", &["miketalksrc"]);
    let out = String::from_utf8_lossy(&inspected.stdout);
    assert!(inspected.status.success(), "{out}");
    for (property, values) in [
        ("tts", &["festival", "espeak-ng", "flite"][..]),
        (
            "timings-format",
            &[
                "auto", "textgrid", "lab", "polly", "azure", "rhubarb", "tsv",
            ][..],
        ),
        (
            "phone-set",
            &[
                "auto", "radio", "mrpa", "arpabet", "sampa", "x-sampa", "ipa",
            ][..],
        ),
    ] {
        // gst-inspect prints an enum's values under the property, one `(N): nick` a line.
        let listed: Vec<&str> = out
            .lines()
            .skip_while(|l| !l.trim_start().starts_with(&format!("{property} ")))
            .skip(1)
            // Up to the next property, the only lines indented by two spaces.
            .take_while(|l| l.starts_with("   "))
            .filter_map(|l| {
                l.trim()
                    .strip_prefix('(')?
                    .split_once("): ")
                    .map(|(_, v)| v)
            })
            .map(|v| v.split_whitespace().next().unwrap_or(""))
            .collect();
        assert_eq!(listed, values, "{property}'s values in:\n{out}");
    }
    // A value that is not one of them: gst-launch refuses the description itself.
    let launched = gst_tool(
        dir.path(),
        "gst-launch-1.0",
        &[
            "miketalksrc",
            "tts=espeak-nope",
            "text=Hi.",
            "!",
            "fakesink",
        ],
    );
    let log = String::from_utf8_lossy(&launched.stderr).into_owned()
        + &String::from_utf8_lossy(&launched.stdout);
    assert!(!launched.status.success(), "{log}");
    assert!(
        log.contains("could not set property") && log.contains("espeak-nope"),
        "{log}"
    );
    assert!(!log.contains("Setting pipeline to PAUSED"), "{log}");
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
    let changed = common::within(DEADLINE, "a refused state change", {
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
    common::within(DEADLINE, "setting a refused pipeline to NULL", move || {
        pipeline.set_state(gst::State::Null).unwrap();
    });
}

#[test]
fn an_unspeakable_text_is_refused() {
    let element = source(&[
        ("text", &"Привет мир"),
        ("model", &common::small_model_path()),
    ]);
    refuses(element, "the text has nothing the English voices can speak");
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
    let element = source(&[("text", &text), ("model", &common::small_model_path())]);
    refuses(element, "the text is larger than 1 MiB");
    // The same limit holds for a file.
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), &text).unwrap();
    let element = source(&[
        ("location", &file.path().display().to_string()),
        ("model", &common::small_model_path()),
    ]);
    refuses(element, "is larger than 1 MiB");
}

#[test]
fn stopping_while_prerolled_or_playing_returns_promptly() {
    init();
    let text = "Mama made a pie for Bob. ".repeat(40);
    let path = common::small_model_path();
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
        common::within(DEADLINE, "stopping", move || {
            pipeline.set_state(gst::State::Null)
        })
        .unwrap();
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{:?}",
            started.elapsed()
        );
    }
}

/// The element messages of `bus` named `name`, each as its structure, until `until`
/// says the one it got is the last wanted; within [`DEADLINE`].
fn next_message(bus: &gst::Bus, name: &str) -> gst::Structure {
    let started = Instant::now();
    while started.elapsed() < DEADLINE {
        let Some(msg) = bus.timed_pop(gst::ClockTime::from_mseconds(100)) else {
            continue;
        };
        match msg.view() {
            gst::MessageView::Element(m) => {
                if let Some(s) = m.structure().filter(|s| s.name() == name) {
                    return s.to_owned();
                }
            }
            gst::MessageView::Error(e) => panic!("an error while waiting for {name}: {e:?}"),
            _ => {}
        }
    }
    panic!("no {name} within {DEADLINE:?}");
}

#[test]
fn live_it_rests_then_speaks_each_text_it_is_given_paced_on_the_clock() {
    init();
    let path = common::small_model_path();
    let pipeline = gst::parse::launch(&format!(
        "miketalksrc is-live=true latency=200 model=\"{path}\" name=s \
         s.video ! fakesink name=v signal-handoffs=true sync=true \
         s.audio ! fakesink name=a signal-handoffs=true sync=true"
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let video = watch(&pipeline.by_name("v").unwrap());
    let element = pipeline.by_name("s").unwrap();
    let bus = pipeline.bus().unwrap();
    // A live source: nothing to preroll.
    assert_eq!(
        pipeline.set_state(gst::State::Paused).unwrap(),
        gst::StateChangeSuccess::NoPreroll
    );
    pipeline.set_state(gst::State::Playing).unwrap();

    // The face rests before anything is said: frames flow with no text at all.
    common::within(DEADLINE, "idle frames", {
        let video = Arc::clone(&video);
        move || {
            while video.buffers.lock().unwrap().len() < 10 {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    });
    // The latency query: live, with the element's latency.
    let mut q = gst::query::Latency::new();
    assert!(element.static_pad("video").unwrap().query(&mut q));
    assert_eq!(
        q.result(),
        (
            true,
            gst::ClockTime::from_mseconds(200),
            Some(gst::ClockTime::from_mseconds(200))
        )
    );
    let mut q = gst::query::Latency::new();
    assert!(pipeline.query(&mut q));
    let (live, min, _) = q.result();
    assert!(live && min >= gst::ClockTime::from_mseconds(200), "{q:?}");

    // The say signal: an id, then the utterance's start and end on the bus.
    let id = element.emit_by_name::<u64>("say", &[&TEXT]);
    assert_eq!(id, 1);
    let start = next_message(&bus, "miketalk-utterance-start");
    assert_eq!(start.get::<u64>("id").unwrap(), 1);
    assert_eq!(start.get::<&str>("text").unwrap(), TEXT);
    let end = next_message(&bus, "miketalk-utterance-end");
    assert_eq!(end.get::<u64>("id").unwrap(), 1);
    assert_eq!(end.get::<&str>("outcome").unwrap(), "done");
    let (t0, t1) = (
        start.get::<gst::ClockTime>("stream-time").unwrap(),
        end.get::<gst::ClockTime>("stream-time").unwrap(),
    );
    assert!(t1 > t0 + gst::ClockTime::from_mseconds(1000), "{t0} → {t1}");

    // A text set while playing is spoken too; an interrupt cuts it.
    element.set_property("text", "Bob ate a pie. Then Mama made another pie for Bob.");
    let start = next_message(&bus, "miketalk-utterance-start");
    assert_eq!(start.get::<u64>("id").unwrap(), 2);
    element.emit_by_name::<()>("interrupt", &[]);
    let end = next_message(&bus, "miketalk-utterance-end");
    assert_eq!(
        (
            end.get::<u64>("id").unwrap(),
            end.get::<&str>("outcome").unwrap()
        ),
        (2, "interrupted")
    );

    // Paced on the pipeline clock: never ahead of the running time by more than the
    // latency and the frames in the pads' queues.
    let running = pipeline.current_running_time().unwrap();
    let frames = video.buffers.lock().unwrap();
    let ahead_limit = (running + gst::ClockTime::from_mseconds(200)).mseconds() * 25 / 1000 + 10;
    assert!(
        (frames.len() as u64) <= ahead_limit,
        "{} frames at {running}",
        frames.len()
    );
    // Contiguous: frame k at k/25 s, whatever was said.
    for (k, (pts, _, _, _)) in frames.iter().enumerate() {
        let at = gst::ClockTime::SECOND.mul_div_floor(k as u64, 25).unwrap();
        assert_eq!(*pts, Some(at), "frame {k}");
    }
    drop(frames);
    common::within(DEADLINE, "stopping a live pipeline", move || {
        pipeline.set_state(gst::State::Null)
    })
    .unwrap();
}

#[test]
fn not_live_the_say_signal_warns_and_refuses() {
    init();
    let path = common::small_model_path();
    let pipeline = gst::parse::launch(&format!(
        "miketalksrc text=\"{TEXT}\" model=\"{path}\" name=s \
         s.video ! fakesink sync=false s.audio ! fakesink sync=false"
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let bus = pipeline.bus().unwrap();
    pipeline.set_state(gst::State::Paused).unwrap();
    let element = pipeline.by_name("s").unwrap();
    assert_eq!(element.emit_by_name::<u64>("say", &[&"Hello."]), 0);
    let warning = bus
        .timed_pop_filtered(
            gst::ClockTime::from_nseconds(DEADLINE.as_nanos() as u64),
            &[gst::MessageType::Warning],
        )
        .expect("a warning");
    let gst::MessageView::Warning(w) = warning.view() else {
        unreachable!()
    };
    assert!(w.error().to_string().contains("is-live=true"), "{w:?}");
    pipeline.set_state(gst::State::Null).unwrap();
}

fn filter(props: &[(&str, &dyn ToValue)]) -> gst::Element {
    element("miketalk", "m", props)
}

fn text_buffer(text: &str, pts: Option<gst::ClockTime>) -> gst::Buffer {
    let mut buffer = gst::Buffer::from_slice(text.as_bytes().to_vec());
    buffer.get_mut().unwrap().set_pts(pts);
    buffer
}

#[test]
fn the_filter_speaks_each_text_buffer_from_its_pts_resting_in_between() {
    let element = filter(&[("model", &common::small_model_path())]);
    let bus = gst::Bus::new();
    element.set_bus(Some(&bus));
    let mut h = gst_check::Harness::with_element(&element, Some("sink"), Some("video"));
    h.set_src_caps_str("text/x-raw,format=utf8");
    h.play();
    let second = gst::ClockTime::from_seconds(4);
    assert_eq!(
        h.push(text_buffer(TEXT, Some(gst::ClockTime::ZERO))),
        Ok(gst::FlowSuccess::Ok)
    );
    assert_eq!(
        h.push(text_buffer("Bob ate it.", Some(second))),
        Ok(gst::FlowSuccess::Ok)
    );
    assert!(h.push_event(gst::event::Eos::new()));
    let frames = common::within(DEADLINE, "the filter's frames", move || {
        // Every frame, up to the EOS that ends the stream.
        let mut frames = Vec::new();
        while let Some(b) = h.pull_until_eos().expect("frames, then EOS") {
            frames.push(b.pts().unwrap());
        }
        frames
    });
    for (k, pts) in frames.iter().enumerate() {
        let at = gst::ClockTime::SECOND.mul_div_floor(k as u64, 25).unwrap();
        assert_eq!(*pts, at, "frame {k}: contiguous, the gap filled at rest");
    }
    assert!(frames.len() > 100 + 10, "{} frames", frames.len());
    // The utterances start at their PTS.
    let starts: Vec<gst::ClockTime> = std::iter::from_fn(|| bus.pop())
        .filter_map(|m| match m.view() {
            gst::MessageView::Element(e) => e
                .structure()
                .filter(|s| s.name() == "miketalk-utterance-start")
                .map(|s| s.get::<gst::ClockTime>("stream-time").unwrap()),
            _ => None,
        })
        .collect();
    assert_eq!(starts, [gst::ClockTime::ZERO, second]);
}

#[test]
fn the_filter_refuses_text_that_is_not_utf8_or_has_nothing_to_say() {
    for (bytes, expected) in [
        (&b"Bob \xff\xfe ate."[..], "not UTF-8"),
        (&b"   \n"[..], "without anything to speak"),
    ] {
        let element = filter(&[("model", &common::small_model_path())]);
        let bus = gst::Bus::new();
        element.set_bus(Some(&bus));
        let mut h = gst_check::Harness::with_element(&element, Some("sink"), Some("video"));
        h.set_src_caps_str("text/x-raw,format=utf8");
        h.play();
        let mut buffer = gst::Buffer::from_slice(bytes.to_vec());
        buffer.get_mut().unwrap().set_pts(gst::ClockTime::ZERO);
        let _ = h.push(buffer);
        h.push_event(gst::event::Eos::new());
        let msg = bus
            .timed_pop_filtered(
                gst::ClockTime::from_nseconds(DEADLINE.as_nanos() as u64),
                &[gst::MessageType::Error],
            )
            .unwrap_or_else(|| panic!("no error for {bytes:?}"));
        let gst::MessageView::Error(err) = msg.view() else {
            unreachable!()
        };
        assert_eq!(err.src().unwrap().name(), "m");
        assert!(
            err.error().to_string().contains(expected),
            "{:?} does not say {expected:?}",
            err.error()
        );
    }
}

#[test]
fn gst_launch_speaks_a_script_file_through_the_filter_into_an_mp4() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("script.txt");
    std::fs::write(
        &script,
        "Mama made a pie for Bob.\nBob ate the pie. Then he slept.\n",
    )
    .unwrap();
    let mp4 = dir.path().join("out.mp4");
    let (input, model, location) = (
        format!("location={}", script.display()),
        format!("model={}", common::small_model_path()),
        format!("location={}", mp4.display()),
    );
    let description = [
        "filesrc",
        &input,
        "!",
        "text/x-raw,format=utf8",
        "!",
        "miketalk",
        &model,
        "name=m",
        "m.video",
        "!",
        "queue",
        "!",
        "videoconvert",
        "!",
        "x264enc",
        "!",
        "h264parse",
        "!",
        "mp4mux",
        "name=mux",
        "!",
        "filesink",
        &location,
        "m.audio",
        "!",
        "queue",
        "!",
        "audioconvert",
        "!",
        "avenc_aac",
        "!",
        "mux.",
    ];
    let (info, seconds) = launch_mp4(dir.path(), &description, &mp4);
    // Three sentences of Festival speech.
    assert!(seconds > 3.0, "{seconds} s in {info}");
    assert!(!info.contains("4:4:4"), "{info}");
}

/// A flushing seek through the filter, as a text source upstream answers one: the seek
/// reaches upstream, which flushes, starts a segment at 10 s and sends its text there; the
/// face's frames after it follow the new segment from its start.
#[test]
fn a_flushing_seek_through_the_filter_restarts_its_frames_in_the_new_segment() {
    init();
    let filter = element(
        "miketalk",
        "m",
        &[
            ("model", &common::small_model_path()),
            ("blinks", &false),
            ("head-motion", &0f64),
        ],
    );
    let mut h = gst_check::Harness::with_element(&filter, Some("sink"), Some("video"));
    h.set_src_caps_str("text/x-raw,format=utf8");
    h.play();
    let text = |pts: gst::ClockTime| {
        let mut buffer = gst::Buffer::from_slice(b"Mama made a pie.".to_vec());
        buffer.get_mut().unwrap().set_pts(pts);
        buffer
    };
    let frame = gst::ClockTime::from_nseconds(40_000_000);
    let (mut h, before) = common::within(DEADLINE, "the frames before the seek", move || {
        h.push(text(gst::ClockTime::ZERO)).unwrap();
        let pts: Vec<_> = (0..5).map(|_| h.pull().unwrap().pts().unwrap()).collect();
        (h, pts)
    });
    assert_eq!(before, (0..5).map(|k| frame * k).collect::<Vec<_>>());

    let at = gst::ClockTime::from_seconds(10);
    let seek = gst::event::Seek::new(
        1.0,
        gst::SeekFlags::FLUSH,
        gst::SeekType::Set,
        at,
        gst::SeekType::None,
        gst::ClockTime::NONE,
    );
    assert!(
        h.push_upstream_event(seek),
        "the filter did not pass the seek on"
    );
    // Upstream got it (after the reconfigure events of the negotiation).
    let mut upstream = Vec::new();
    while let Some(e) = h.try_pull_upstream_event() {
        upstream.push(e);
    }
    assert!(
        upstream
            .iter()
            .any(|e| matches!(e.view(), gst::EventView::Seek(s) if s.get().3 == gst::GenericFormattedValue::from(at))),
        "upstream got {upstream:?}"
    );
    // Upstream answers it: a flush, a segment from 10 s, the text there.
    assert!(h.push_event(gst::event::FlushStart::new()));
    assert!(h.push_event(gst::event::FlushStop::new(true)));
    let mut segment = gst::FormattedSegment::<gst::ClockTime>::new();
    segment.set_start(at);
    segment.set_time(at);
    assert!(h.push_event(gst::event::Segment::new(&segment)));
    // What reached the harness before the flush, of the first text, is not looked at.
    while h.try_pull().is_some() {}
    let (mut h, after) = common::within(DEADLINE, "the frames after the seek", move || {
        h.push(text(at)).unwrap();
        let frames: Vec<_> = (0..5).map(|_| h.pull().unwrap()).collect();
        (h, frames)
    });
    let pts: Vec<_> = after.iter().map(|b| b.pts().unwrap()).collect();
    assert_eq!(pts, (0..5).map(|k| at + frame * k).collect::<Vec<_>>());
    assert!(after[0].flags().contains(gst::BufferFlags::DISCONT));
    assert!(!after[1].flags().contains(gst::BufferFlags::DISCONT));
    // Downstream was flushed too, and got the new segment.
    let mut events = Vec::new();
    while let Some(e) = h.try_pull_event() {
        events.push(e);
    }
    let flushed = events
        .iter()
        .position(|e| e.type_() == gst::EventType::FlushStop)
        .unwrap_or_else(|| panic!("no flush-stop downstream in {events:?}"));
    assert!(
        events[..flushed]
            .iter()
            .any(|e| e.type_() == gst::EventType::FlushStart),
        "{events:?}"
    );
    let segments: Vec<_> = events[flushed..]
        .iter()
        .filter_map(|e| match e.view() {
            gst::EventView::Segment(s) => s.segment().clone().downcast::<gst::ClockTime>().ok(),
            _ => None,
        })
        .collect();
    assert_eq!(segments.len(), 1, "{events:?}");
    assert_eq!(segments[0].start(), Some(at));
}
