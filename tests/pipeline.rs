//! Real pipelines: the talking face into fakesink (frames and samples counted at the
//! sinks), into an MP4 read back with GStreamer, over RTP to a receiver on loopback, and
//! lip sync checked on the decoded video.

mod common;

use miketalk_core::tts::Speaker;
use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};

use gstreamer as gst;
use gstreamer::prelude::*;
use miketalk::pipeline::{Pipeline, template};
use miketalk_core::festival::{Festival, Settings};
use miketalk_core::phoneme::Phoneme;

use common::small_model;

fn miketalk(args: &[&str]) -> std::process::Output {
    let data = tempfile::tempdir().unwrap();
    Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .env("MIKETALK_DATA", data.path())
        .output()
        .unwrap()
}

const TEXT: &str = "Mama made a pie for Bob. Then he ate it.";

#[test]
fn fakesink_gets_every_frame_and_sample_with_exact_timestamps() {
    let (model, _) = small_model();
    let mut festival = Festival::start(Settings::default()).unwrap();
    // What Festival says, counted independently of the pipeline.
    let utterances: Vec<_> = festival.speak(TEXT).collect::<Result<_, _>>().unwrap();
    let rate = utterances[0].sample_rate;
    let samples: u64 = utterances.iter().map(|u| u.samples.len() as u64).sum();
    let fps: u32 = 25;
    let expected_frames = (samples * fps as u64).div_ceil(u64::from(rate));

    let pipeline = Pipeline::new(&template::load("fakesink").unwrap()).unwrap();
    let video_pts = Arc::new(Mutex::new(Vec::new()));
    let audio_samples = Arc::new(Mutex::new(0u64));
    {
        let pts = Arc::clone(&video_pts);
        pipeline
            .element("videosink")
            .unwrap()
            .connect("handoff", false, move |args| {
                let buffer = args[1].get::<gst::Buffer>().unwrap();
                pts.lock().unwrap().push((
                    buffer.pts().unwrap(),
                    buffer.duration().unwrap(),
                    buffer.size(),
                ));
                None
            });
        let count = Arc::clone(&audio_samples);
        pipeline
            .element("audiosink")
            .unwrap()
            .connect("handoff", false, move |args| {
                let buffer = args[1].get::<gst::Buffer>().unwrap();
                *count.lock().unwrap() += (buffer.size() / 2) as u64;
                None
            });
    }
    let source = pipeline.source();
    source.set_property("text", TEXT);
    source.set_property("fps", fps);
    source.provide(Arc::new(model.clone()), festival);
    let summary = pipeline.run(&|_, _| {}).unwrap();
    assert!(!summary.stopped);
    let pts = video_pts.lock().unwrap();
    assert_eq!(pts.len() as u64, expected_frames, "frames at the sink");
    assert_eq!(summary.frames, expected_frames);
    for (k, (t, d, size)) in pts.iter().enumerate() {
        let k = k as u64;
        let exact = gst::ClockTime::SECOND
            .mul_div_floor(k, u64::from(fps))
            .unwrap();
        let next = gst::ClockTime::SECOND
            .mul_div_floor(k + 1, u64::from(fps))
            .unwrap();
        assert_eq!(*t, exact, "frame {k}'s PTS");
        assert_eq!(*d, next - exact, "frame {k}'s duration");
        // I420, which the element offers first: a luma byte a pixel, a quarter each for
        // the two chroma planes.
        assert_eq!(*size, (model.width * model.height * 3 / 2) as usize);
    }
    assert_eq!(
        *audio_samples.lock().unwrap(),
        samples,
        "audio samples at the sink equal Festival's"
    );
}

/// What a decoded stream held: buffers, the earliest start and the latest end.
struct Stream {
    caps: String,
    buffers: u64,
    start: gst::ClockTime,
    end: gst::ClockTime,
}

/// Decodes an MP4 file and reports its video and its audio stream.
fn probe(path: &Path) -> (Stream, Stream) {
    gst::init().unwrap();
    let description = format!(
        "filesrc location={} ! qtdemux name=d \
         d.video_0 ! queue ! h264parse name=vp ! avdec_h264 ! fakesink name=v signal-handoffs=true \
         d.audio_0 ! queue ! aacparse name=ap ! avdec_aac ! fakesink name=a signal-handoffs=true",
        template::quote(path.to_str().unwrap())
    );
    let pipeline = gst::parse::launch(&description)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let count = |name: &str| {
        let stats = Arc::new(Mutex::new((
            0u64,
            gst::ClockTime::ZERO,
            gst::ClockTime::MAX,
        )));
        let s = Arc::clone(&stats);
        pipeline
            .by_name(name)
            .unwrap()
            .connect("handoff", false, move |args| {
                let b = args[1].get::<gst::Buffer>().unwrap();
                // On the timeline (running time), not in media time: the file's edit list
                // starts the audio 1024 samples into its media, past the AAC priming.
                let pad = args[2].get::<gst::Pad>().unwrap();
                let segment = pad.sticky_event::<gst::event::Segment>(0).unwrap();
                let segment = segment.segment().downcast_ref::<gst::ClockTime>().unwrap();
                let pts = segment
                    .to_running_time(b.pts().unwrap_or_default())
                    .unwrap_or_default();
                let mut s = s.lock().unwrap();
                s.0 += 1;
                s.1 = s.1.max(pts + b.duration().unwrap_or_default());
                s.2 = s.2.min(pts);
                None
            });
        stats
    };
    let (video, audio) = (count("v"), count("a"));
    pipeline.set_state(gst::State::Playing).unwrap();
    let bus = pipeline.bus().unwrap();
    let msg = bus.timed_pop_filtered(
        gst::ClockTime::from_seconds(60),
        &[gst::MessageType::Eos, gst::MessageType::Error],
    );
    assert!(
        matches!(
            msg.as_ref().map(|m| m.view()),
            Some(gst::MessageView::Eos(_))
        ),
        "{msg:?}"
    );
    let caps = |name: &str| {
        pipeline
            .by_name(name)
            .unwrap()
            .static_pad("sink")
            .unwrap()
            .current_caps()
            .unwrap()
            .structure(0)
            .unwrap()
            .name()
            .to_string()
    };
    let (vc, ac) = (caps("vp"), caps("ap"));
    pipeline.set_state(gst::State::Null).unwrap();
    let (v, a) = (*video.lock().unwrap(), *audio.lock().unwrap());
    (
        Stream {
            caps: vc,
            buffers: v.0,
            end: v.1,
            start: v.2,
        },
        Stream {
            caps: ac,
            buffers: a.0,
            end: a.1,
            start: a.2,
        },
    )
}

#[test]
fn say_writes_an_mp4_that_reads_back() {
    let (_, model_path) = small_model();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("talk.mp4");
    let o = miketalk(&[
        "say",
        TEXT,
        "-o",
        out.to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--fps",
        "25",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "only the finished file is left"
    );
    let (video, audio) = probe(&out);
    assert_eq!(video.caps, "video/x-h264");
    assert_eq!(audio.caps, "audio/mpeg");
    assert!(audio.buffers > 0);
    let (frames, video_end, audio_end) = (video.buffers, video.end, audio.end);
    // The frame count from Festival's own timing.
    let mut festival = Festival::start(Settings::default()).unwrap();
    let speech: Vec<_> = festival.speak(TEXT).collect::<Result<_, _>>().unwrap();
    let samples: u64 = speech.iter().map(|u| u.samples.len() as u64).sum();
    let expected = (samples * 25).div_ceil(u64::from(speech[0].sample_rate));
    assert_eq!(frames, expected);
    let frame = gst::ClockTime::SECOND / 25;
    // Both streams start at zero: lips and voice begin together.
    assert_eq!(video.start, gst::ClockTime::ZERO, "the first frame's time");
    assert!(audio.start < frame, "audio starts at {}", audio.start);
    let gap = if video_end > audio_end {
        video_end - audio_end
    } else {
        audio_end - video_end
    };
    assert!(
        gap <= frame,
        "video ends at {video_end}, audio at {audio_end}"
    );
}

#[test]
fn say_streams_rtp_to_a_receiver_on_loopback() {
    let (_, model_path) = small_model();
    let port = common::free_udp_port();
    let (receiver, decoded) = common::rtp_receiver(port);
    let dir = tempfile::tempdir().unwrap();
    let sdp = dir.path().join("talk.sdp");
    let o = miketalk(&[
        "say",
        "Hello over the network.",
        "--pipeline",
        "rtp",
        "--port",
        &port.to_string(),
        "--sdp",
        sdp.to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::thread::sleep(std::time::Duration::from_millis(300));
    receiver.set_state(gst::State::Null).unwrap();
    let frames = *decoded.lock().unwrap();
    assert!(frames >= 20, "the receiver decoded {frames} frames");
    let sdp = std::fs::read_to_string(sdp).unwrap();
    assert!(
        sdp.contains(&format!("m=video {port} RTP/AVP 96")) && sdp.contains("H264/90000"),
        "{sdp}"
    );
}

#[test]
fn lips_close_on_every_bilabial() {
    let (model, model_path) = small_model();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mama.mp4");
    let text = "mama made a pie for bob";
    let o = miketalk(&[
        "say",
        text,
        "-o",
        out.to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--fps",
        "25",
        // Frames are compared with the visemes pixel by pixel: eyes and head held still.
        "--blinks",
        "off",
        "--head-motion",
        "0",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut festival = Festival::start(Settings::default()).unwrap();
    let utterance = festival.synthesize(text).unwrap();
    let bilabials: Vec<f64> = utterance
        .phones
        .iter()
        .filter(|p| matches!(p.phoneme, Phoneme::M | Phoneme::P | Phoneme::B))
        .map(|p| (p.start + p.end) / 2.0)
        .collect();
    assert_eq!(bilabials.len(), 6, "m m m p b b");
    let indices: Vec<usize> = bilabials
        .iter()
        .map(|t| (t * 25.0).round() as usize)
        .collect();
    let frames = miketalk_core::video::read_frames(&out, &indices).unwrap();
    let closed = model.viseme_index("p").unwrap();
    for (t, frame) in bilabials.iter().zip(&frames) {
        let distance = |v: &image::RgbImage| -> u64 {
            frame
                .iter()
                .zip(v.iter())
                .map(|(a, b)| u64::from(a.abs_diff(*b)).pow(2))
                .sum()
        };
        let nearest = (0..model.visemes.len())
            .min_by_key(|&i| distance(&model.visemes[i].image))
            .unwrap();
        assert_eq!(
            model.visemes[nearest].name, model.visemes[closed].name,
            "at {t:.3} s the frame looks most like {}",
            model.visemes[nearest].name
        );
    }
}
