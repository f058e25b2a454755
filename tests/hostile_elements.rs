//! Hostile input to the elements: a stream error, an application's EOS and state changes
//! never hang the `miketalk` filter; seeks are refused; FIFOs given as files are refused.

mod common;

use std::path::Path;
use std::sync::Once;
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;

/// The bound on every wait: generous, for a loaded two-core machine; what it guards
/// (a hang) never ends, and the fixed elements take well under 5 s.
const DEADLINE: Duration = Duration::from_secs(60);

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstmiketalk::register_static().unwrap();
    });
}

/// `pipeline` set to `state` within [`DEADLINE`], and how long that took.
fn set_state(
    pipeline: &gst::Pipeline,
    state: gst::State,
) -> (
    Result<gst::StateChangeSuccess, gst::StateChangeError>,
    Duration,
) {
    let pipeline = pipeline.clone();
    common::within(
        DEADLINE,
        &format!("setting the pipeline to {state:?}"),
        move || {
            let started = Instant::now();
            let changed = pipeline.set_state(state);
            (changed, started.elapsed())
        },
    )
}

/// The next message of one of `types` on `bus`, within [`DEADLINE`].
fn next(bus: &gst::Bus, types: &[gst::MessageType]) -> gst::Message {
    bus.timed_pop_filtered(
        gst::ClockTime::from_nseconds(DEADLINE.as_nanos() as u64),
        types,
    )
    .unwrap_or_else(|| panic!("none of {types:?} within {DEADLINE:?}"))
}

/// Fails the test with `msg` if it is an error.
fn no_error(msg: &gst::Message) {
    if let gst::MessageView::Error(e) = msg.view() {
        panic!(
            "an error from {:?}: {}",
            e.src().map(|s| s.name()),
            e.error()
        );
    }
}

fn pipeline(description: &str) -> gst::Pipeline {
    init();
    gst::parse::launch(description)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap()
}

/// A pipeline that reads `text` from a file through the filter into two fakesinks
/// (`sinks` their properties), and the folder holding the file.
fn filter_pipeline(text: &[u8], sinks: &str) -> (gst::Pipeline, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("script.txt");
    std::fs::write(&file, text).unwrap();
    let p = pipeline(&format!(
        "filesrc location=\"{}\" ! text/x-raw,format=utf8 ! miketalk name=m model=\"{}\" \
         m.video ! fakesink {sinks} m.audio ! fakesink {sinks}",
        file.display(),
        common::small_model_path()
    ));
    (p, dir)
}

/// Prerolls `pipeline` (PAUSED): each sink holds a buffer, and the element producing
/// for them waits for room.
fn preroll(pipeline: &gst::Pipeline) {
    let bus = pipeline.bus().unwrap();
    let (changed, _) = set_state(pipeline, gst::State::Paused);
    changed.unwrap();
    let msg = next(
        &bus,
        &[gst::MessageType::AsyncDone, gst::MessageType::Error],
    );
    no_error(&msg);
}

#[test]
fn the_filter_reaches_null_promptly_after_a_stream_error() {
    let (pipeline, _dir) = filter_pipeline(b"\xff\xfe", "");
    let bus = pipeline.bus().unwrap();
    let _ = set_state(&pipeline, gst::State::Playing);
    let msg = next(&bus, &[gst::MessageType::Error, gst::MessageType::Eos]);
    let gst::MessageView::Error(err) = msg.view() else {
        panic!("not an error: {msg:?}");
    };
    assert_eq!(
        err.src().map(|s| s.name().to_string()).as_deref(),
        Some("m")
    );
    assert!(err.error().to_string().contains("not UTF-8"), "{err:?}");
    // What gst-launch does after an error: the whole way down, with the pad tasks that
    // fed the error's stream still there. (gst-launch itself is not run: 1.22 quits its
    // main loop from a bus sync handler, and an error posted before the loop runs is
    // lost there, a hang of its own whatever the element does.)
    let (changed, took) = set_state(&pipeline, gst::State::Null);
    changed.unwrap();
    eprintln!("the filter went from the error to NULL in {took:?}");
    assert!(took < Duration::from_secs(10), "{took:?}");
}

#[test]
fn an_eos_from_the_application_drains_the_filter_and_ends() {
    let (pipeline, _dir) = filter_pipeline(b"Mama made a pie for Bob.\n", "sync=true");
    let bus = pipeline.bus().unwrap();
    // Prerolled, the filter's output waits for the sinks, which wait for PLAYING.
    preroll(&pipeline);
    // The EOS goes to the source (filesrc), which takes its stream lock to queue it: a
    // filter speaking on that thread would hold it until PLAYING, for ever here.
    let sent = common::within(DEADLINE, "sending EOS to the prerolled pipeline", {
        let pipeline = pipeline.clone();
        move || pipeline.send_event(gst::event::Eos::new())
    });
    assert!(sent, "the pipeline refused the EOS");
    let (changed, _) = set_state(&pipeline, gst::State::Playing);
    changed.unwrap();
    // Everything taken is spoken, then the end.
    let msg = next(&bus, &[gst::MessageType::Eos, gst::MessageType::Error]);
    no_error(&msg);
    let (changed, _) = set_state(&pipeline, gst::State::Null);
    changed.unwrap();
}

#[test]
fn stopping_a_prerolled_or_playing_filter_returns_promptly() {
    let text = "Mama made a pie for Bob. Bob ate the pie.\n".repeat(20);
    for target in [gst::State::Paused, gst::State::Playing] {
        let (pipeline, _dir) = filter_pipeline(text.as_bytes(), "sync=true");
        preroll(&pipeline);
        if target == gst::State::Playing {
            let (changed, _) = set_state(&pipeline, target);
            changed.unwrap();
        }
        // The render thread waits for room, the chain for the render thread, the pad
        // tasks for media or for the sinks.
        let (changed, took) = set_state(&pipeline, gst::State::Null);
        changed.unwrap();
        eprintln!("{target:?} → NULL in {took:?}");
        assert!(
            took < Duration::from_secs(10),
            "{target:?} → NULL: {took:?}"
        );
    }
}

#[test]
fn stopping_a_filter_waiting_for_more_text_returns_promptly() {
    // Text that comes when it comes (subtitles, a chat): no EOS after the first piece.
    let pipeline = pipeline(&format!(
        "appsrc name=text format=time caps=text/x-raw,format=utf8 ! miketalk name=m \
         model=\"{}\" m.video ! fakesink m.audio ! fakesink",
        common::small_model_path()
    ));
    let bus = pipeline.bus().unwrap();
    let (changed, _) = set_state(&pipeline, gst::State::Playing);
    changed.unwrap();
    let mut buffer = gst::Buffer::from_slice(b"Mama made a pie for Bob.".to_vec());
    buffer.get_mut().unwrap().set_pts(gst::ClockTime::ZERO);
    let pushed = pipeline
        .by_name("text")
        .unwrap()
        .emit_by_name::<gst::FlowReturn>("push-buffer", &[&buffer]);
    assert_eq!(pushed, gst::FlowReturn::Ok);
    // Spoken: the pad tasks have nothing left but to wait for the next text.
    loop {
        let msg = next(&bus, &[gst::MessageType::Element, gst::MessageType::Error]);
        no_error(&msg);
        if msg
            .structure()
            .is_some_and(|s| s.name() == "miketalk-utterance-end")
        {
            break;
        }
    }
    let (changed, took) = set_state(&pipeline, gst::State::Null);
    changed.unwrap();
    eprintln!("a filter waiting for text went to NULL in {took:?}");
    assert!(took < Duration::from_secs(10), "{took:?}");
}

/// Asserts that the prerolled `pipeline` refuses a flushing seek, on the pipeline and on
/// `element`'s video pad, and says it is not seekable.
fn refuses_seeks(pipeline: &gst::Pipeline, element: &str) {
    preroll(pipeline);
    let mut query = gst::query::Seeking::new(gst::Format::Time);
    if pipeline.query(&mut query) {
        assert!(!query.result().0, "the pipeline says it is seekable");
    }
    let seeked = common::within(DEADLINE, "a flushing seek", {
        let pipeline = pipeline.clone();
        move || {
            pipeline.seek_simple(
                gst::SeekFlags::FLUSH | gst::SeekFlags::KEY_UNIT,
                gst::ClockTime::from_seconds(1),
            )
        }
    });
    assert!(seeked.is_err(), "the seek was answered TRUE and ignored");
    let pad = pipeline
        .by_name(element)
        .unwrap()
        .static_pad("video")
        .unwrap();
    let seek = gst::event::Seek::new(
        1.0,
        gst::SeekFlags::FLUSH,
        gst::SeekType::Set,
        gst::ClockTime::from_seconds(1),
        gst::SeekType::None,
        gst::ClockTime::NONE,
    );
    assert!(
        !pad.send_event(seek.clone()),
        "{element}'s video pad took a seek"
    );
    let element = pipeline.by_name(element).unwrap();
    assert!(!element.send_event(seek), "{} took a seek", element.name());
    let (changed, _) = set_state(pipeline, gst::State::Null);
    changed.unwrap();
}

#[test]
fn miketalksrc_refuses_flushing_seeks_and_the_filter_passes_them_to_its_text_source() {
    let source = pipeline(&format!(
        "miketalksrc name=s text=\"Mama made a pie for Bob.\" model=\"{}\" \
         s.video ! fakesink s.audio ! fakesink",
        common::small_model_path()
    ));
    refuses_seeks(&source, "s");
    // The filter's seeks go to its text's source: filesrc, which cannot seek in time.
    let (filter, _dir) = filter_pipeline(b"Mama made a pie for Bob.\n", "");
    refuses_seeks(&filter, "m");
}

/// A FIFO at `path`, with no writer: opening it for reading blocks.
fn mkfifo(path: &Path) {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
}

/// Half a second of a 220 Hz tone: a 16 kHz mono 16-bit WAV.
fn wav(path: &Path) {
    let samples: Vec<i16> = (0..8000)
        .map(|i| ((i as f32 * 220.0 * std::f32::consts::TAU / 16000.0).sin() * 8000.0) as i16)
        .collect();
    let data = (samples.len() * 2) as u32;
    let mut bytes = Vec::new();
    bytes.extend_from_slice(b"RIFF");
    bytes.extend_from_slice(&(36 + data).to_le_bytes());
    bytes.extend_from_slice(b"WAVEfmt ");
    bytes.extend_from_slice(&16u32.to_le_bytes());
    bytes.extend_from_slice(&1u16.to_le_bytes()); // PCM
    bytes.extend_from_slice(&1u16.to_le_bytes()); // mono
    bytes.extend_from_slice(&16000u32.to_le_bytes());
    bytes.extend_from_slice(&32000u32.to_le_bytes());
    bytes.extend_from_slice(&2u16.to_le_bytes());
    bytes.extend_from_slice(&16u16.to_le_bytes());
    bytes.extend_from_slice(b"data");
    bytes.extend_from_slice(&data.to_le_bytes());
    for s in samples {
        bytes.extend_from_slice(&s.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

/// Sets up an element of `factory` named `name` with `props` into two fakesinks and asks
/// for PAUSED: the change must fail, within the deadline, with an error from the element
/// that says `expected`.
fn refuses(factory: &str, name: &str, props: &[(&str, String)], expected: &str) {
    init();
    let mut builder = gst::ElementFactory::make(factory).name(name);
    for (property, value) in props {
        builder = builder.property(property, value);
    }
    let element = builder.build().unwrap();
    let pipeline = gst::Pipeline::new();
    let sinks = [
        gst::ElementFactory::make("fakesink").build().unwrap(),
        gst::ElementFactory::make("fakesink").build().unwrap(),
    ];
    pipeline.add(&element).unwrap();
    for (pad, sink) in ["video", "audio"].into_iter().zip(&sinks) {
        pipeline.add(sink).unwrap();
        element.link_pads(Some(pad), sink, None).unwrap();
    }
    if factory == "miketalk" {
        // A filter needs an upstream to link; its text never comes.
        let src = gst::ElementFactory::make("appsrc").build().unwrap();
        pipeline.add(&src).unwrap();
        src.link(&element).unwrap();
    }
    let bus = pipeline.bus().unwrap();
    let (changed, took) = set_state(&pipeline, gst::State::Paused);
    assert!(changed.is_err(), "{props:?}: the state change succeeded");
    let msg = next(&bus, &[gst::MessageType::Error]);
    let gst::MessageView::Error(err) = msg.view() else {
        unreachable!()
    };
    assert_eq!(
        err.src().map(|s| s.name().to_string()).as_deref(),
        Some(name)
    );
    let message = err.error().to_string();
    assert!(
        message.contains(expected),
        "{props:?}: {message:?} does not say {expected:?}"
    );
    eprintln!("{props:?} refused in {took:?}: {message}");
    let (changed, _) = set_state(&pipeline, gst::State::Null);
    changed.unwrap();
}

#[test]
fn a_fifo_given_as_a_file_is_refused_without_hanging() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    mkfifo(&fifo);
    let speech = dir.path().join("speech.wav");
    wav(&speech);
    let fifo = fifo.display().to_string();
    let model = ("model", common::small_model_path());
    let expected = "it is a FIFO, not a regular file";
    refuses(
        "miketalksrc",
        "s",
        &[("location", fifo.clone()), model.clone()],
        expected,
    );
    refuses(
        "miketalksrc",
        "s",
        &[("audio-location", fifo.clone()), model.clone()],
        expected,
    );
    refuses(
        "miketalksrc",
        "s",
        &[
            ("audio-location", speech.display().to_string()),
            ("timings-location", fifo.clone()),
            model,
        ],
        expected,
    );
    refuses(
        "miketalksrc",
        "s",
        &[("text", "Mama made a pie.".into()), ("model", fifo.clone())],
        expected,
    );
    refuses("miketalk", "m", &[("model", fifo)], expected);
}
