//! The voice lines up with the face as decoders nobody here wrote play it: MP4 files and
//! recordings through ffmpeg and GStreamer's decodebin, RTP through a GStreamer receiver.

mod common;

use std::path::Path;
use std::process::Command;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use miketalk_core::festival::{Festival, Settings};

const TEXT: &str = "Mama made a pie for Bob.";

/// The MP4 tolerance of the issue: under a video frame by far, and what a viewer can't see.
const MP4_TOLERANCE_MS: f64 = 5.0;
/// RTP's: the receiver maps each stream to its clock from packet arrival, which jitters.
const RTP_TOLERANCE_MS: f64 = 20.0;

/// Festival's waveform of TEXT, from the library, which is what `say` speaks.
fn festival_waveform() -> (Vec<i16>, u32) {
    let mut festival = Festival::start(Settings::default()).unwrap();
    let u = festival.synthesize(TEXT).unwrap();
    (u.samples, u.sample_rate)
}

fn ms(samples: i64, rate: u32) -> f64 {
    samples as f64 * 1000.0 / f64::from(rate)
}

/// `miketalk say TEXT` through template `pipeline` into `out`.
fn say(pipeline: &str, out: &Path, data: &Path) {
    let (_, model) = common::small_model();
    common::ok(&common::run(
        &[
            "say",
            TEXT,
            "-o",
            out.to_str().unwrap(),
            "--pipeline",
            pipeline,
            "--model",
            model.to_str().unwrap(),
        ],
        data,
    ));
}

/// Decoded buffers, each at its running time: where a GStreamer player plays it.
type Timed = Arc<Mutex<Vec<(gst::ClockTime, Vec<i16>)>>>;

/// When `buffer` of `sample` plays: its running time in the sample's segment.
fn running_time(sample: &gst::Sample, buffer: &gst::BufferRef) -> gst::ClockTime {
    let segment = sample
        .segment()
        .unwrap()
        .downcast_ref::<gst::ClockTime>()
        .unwrap();
    segment.to_running_time(buffer.pts().unwrap()).unwrap()
}

/// An appsink collecting S16LE samples with their running times.
fn collecting_sink(name: &str, collected: &Timed) -> gst::Element {
    let sink = gst_app::AppSink::builder().name(name).sync(false).build();
    let c = Arc::clone(collected);
    sink.set_callbacks(
        gst_app::AppSinkCallbacks::builder()
            .new_sample(move |s| {
                let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                let buffer = sample.buffer().ok_or(gst::FlowError::Error)?;
                let rt = running_time(&sample, buffer);
                let map = buffer.map_readable().map_err(|_| gst::FlowError::Error)?;
                let samples = map
                    .chunks_exact(2)
                    .map(|b| i16::from_le_bytes([b[0], b[1]]))
                    .collect();
                c.lock().unwrap().push((rt, samples));
                Ok(gst::FlowSuccess::Ok)
            })
            .build(),
    );
    sink.upcast()
}

/// Timed buffers laid out on one track from running time `origin`, at `rate`; what plays
/// before `origin` is dropped.
fn lay_out(buffers: &[(gst::ClockTime, Vec<i16>)], origin: gst::ClockTime, rate: u32) -> Vec<i16> {
    let mut track = Vec::new();
    for (rt, samples) in buffers {
        let at =
            (rt.nseconds() as i128 - origin.nseconds() as i128) * i128::from(rate) / 1_000_000_000;
        for (k, &s) in samples.iter().enumerate() {
            let i = at + k as i128;
            if i < 0 {
                continue;
            }
            let i = i as usize;
            if track.len() <= i {
                track.resize(i + 1, 0);
            }
            track[i] = s;
        }
    }
    track
}

/// The file's audio as GStreamer's decodebin plays it: at its running time, which starts
/// at 0 with the file (the video's first frame is at 0 in these files).
fn decodebin_audio(path: &Path, rate: u32) -> Vec<i16> {
    gst::init().unwrap();
    let pipeline = gst::Pipeline::new();
    let src = gst::ElementFactory::make("filesrc")
        .property("location", path.to_str().unwrap())
        .build()
        .unwrap();
    let decode = gst::ElementFactory::make("decodebin").build().unwrap();
    pipeline.add_many([&src, &decode]).unwrap();
    src.link(&decode).unwrap();
    let collected: Timed = Arc::default();
    let p = pipeline.downgrade();
    let c = Arc::clone(&collected);
    decode.connect_pad_added(move |_, pad| {
        let Some(pipeline) = p.upgrade() else { return };
        let caps = pad.current_caps().unwrap();
        let name = caps.structure(0).unwrap().name().to_string();
        // The video is decoded too, so decodebin plays the file as a player does.
        let chain: Vec<gst::Element> = if name.starts_with("audio/") {
            let caps = gst::Caps::builder("audio/x-raw")
                .field("format", "S16LE")
                .field("channels", 1)
                .field("rate", rate as i32)
                .build();
            vec![
                gst::ElementFactory::make("audioconvert").build().unwrap(),
                gst::ElementFactory::make("audioresample").build().unwrap(),
                gst::ElementFactory::make("capsfilter")
                    .property("caps", caps)
                    .build()
                    .unwrap(),
                collecting_sink("a", &c),
            ]
        } else {
            vec![
                gst::ElementFactory::make("fakesink")
                    .property("sync", false)
                    .build()
                    .unwrap(),
            ]
        };
        pipeline.add_many(&chain).unwrap();
        gst::Element::link_many(&chain).unwrap();
        for e in &chain {
            e.sync_state_with_parent().unwrap();
        }
        pad.link(&chain[0].static_pad("sink").unwrap()).unwrap();
    });
    pipeline.set_state(gst::State::Playing).unwrap();
    let bus = pipeline.bus().unwrap();
    let msg = bus
        .timed_pop_filtered(
            gst::ClockTime::from_seconds(60),
            &[gst::MessageType::Eos, gst::MessageType::Error],
        )
        .expect("decodebin finished within 60 s");
    if let gst::MessageView::Error(e) = msg.view() {
        panic!("decodebin: {} ({:?})", e.error(), e.debug());
    }
    pipeline.set_state(gst::State::Null).unwrap();
    let buffers = collected.lock().unwrap();
    lay_out(&buffers, gst::ClockTime::ZERO, rate)
}

/// Writes TEXT through `template` and measures, with both decoders, where Festival's
/// waveform sits in the decoded audio.
fn mp4_is_aligned(template: &str) {
    let (reference, rate) = festival_waveform();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mp4");
    say(template, &out, dir.path());
    // The face's first frame at 0 for ffmpeg: the audio is measured against that origin,
    // so a fix that moved the picture instead of the voice fails here.
    let probe = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v",
            "-show_entries",
            "packet=pts_time",
        ])
        .args(["-of", "csv=p=0"])
        .arg(&out)
        .output()
        .unwrap();
    let first_frame: f64 = String::from_utf8_lossy(&probe.stdout)
        .lines()
        .filter_map(|l| l.trim().trim_end_matches(',').parse().ok())
        .fold(f64::INFINITY, f64::min);
    assert!(
        first_frame.abs() < 1e-3,
        "{template}: the first frame is at {first_frame} s"
    );
    let max_lag = i64::from(rate) / 5; // ±200 ms
    let mut report = Vec::new();
    for (decoder, decoded) in [
        ("ffmpeg", common::ffmpeg_audio(&out, rate)),
        ("decodebin", decodebin_audio(&out, rate)),
    ] {
        let (lag, corr) = common::align(&reference, &decoded, max_lag);
        eprintln!(
            "{template} via {decoder}: audio {:+.2} ms against Festival's waveform, correlation {corr:.3}",
            ms(lag, rate)
        );
        report.push((decoder, ms(lag, rate), corr));
    }
    for (decoder, offset, corr) in report {
        assert!(
            corr > 0.8,
            "{template} via {decoder}: no clear voice (correlation {corr:.3})"
        );
        assert!(
            offset.abs() <= MP4_TOLERANCE_MS,
            "{template} via {decoder}: the voice is {offset:+.2} ms off the face"
        );
    }
}

#[test]
fn mp4_audio_is_aligned_for_ffmpeg_and_decodebin() {
    mp4_is_aligned("mp4");
}

#[test]
fn recording_audio_is_aligned_for_ffmpeg_and_decodebin() {
    mp4_is_aligned("record");
}

/// RTP: both streams received on loopback by one GStreamer pipeline, as a receiver plays
/// them. Method: each jitterbuffer puts its packets on the receiver's clock (from their
/// arrival, smoothed by the RTP timestamps); the sender paces both streams against one
/// clock (sync=true), so a frame and a sample sent for the same moment land at the same
/// running time, whatever the network and encoder latency. On the receiver:
/// - video: frame n (in decoded order; loopback loses nothing) is the face at n/fps on the
///   phone timeline, so the video's origin is the median of running time − n/fps;
/// - audio: the decoded samples, laid out by running time, are cross-correlated with
///   Festival's waveform: its sample 0 plays at the audio's origin.
///
/// The difference of the origins is the offset a viewer sees, including the encoders'
/// delays (Opus has 6.5 ms of lookahead, which RTP can't signal).
#[test]
fn rtp_audio_and_video_are_aligned_at_a_receiver() {
    let (reference, rate) = festival_waveform();
    let fps = 25u32;
    gst::init().unwrap();
    let port = common::free_udp_port();
    // The template sends the audio two ports above the video.
    let audio_port = port + 2;
    let receiver = gst::parse::launch(&format!(
        "udpsrc address=127.0.0.1 port={port} caps=\"application/x-rtp,media=video,encoding-name=H264,payload=96,clock-rate=90000\" \
           ! rtpjitterbuffer ! rtph264depay ! h264parse ! avdec_h264 ! videoconvert ! video/x-raw,format=GRAY8 ! appsink name=v sync=false \
         udpsrc address=127.0.0.1 port={audio_port} caps=\"application/x-rtp,media=audio,encoding-name=OPUS,payload=97,clock-rate=48000\" \
           ! rtpjitterbuffer ! rtpopusdepay ! opusdec ! audioconvert ! audioresample \
           ! audio/x-raw,format=S16LE,channels=1,rate={rate} ! appsink name=a sync=false"
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let (tick, ticks) = mpsc::channel();
    let frames: Timed = Arc::default();
    let audio: Timed = Arc::default();
    for (name, store) in [("v", &frames), ("a", &audio)] {
        let sink = receiver
            .by_name(name)
            .unwrap()
            .downcast::<gst_app::AppSink>()
            .unwrap();
        let store = Arc::clone(store);
        let tick = Mutex::new(tick.clone());
        sink.set_callbacks(
            gst_app::AppSinkCallbacks::builder()
                .new_sample(move |s| {
                    let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                    let buffer = sample.buffer().ok_or(gst::FlowError::Error)?;
                    let rt = running_time(&sample, buffer);
                    let map = buffer.map_readable().map_err(|_| gst::FlowError::Error)?;
                    // Video frames are kept only by time: their pixels aren't needed.
                    let samples = if name == "a" {
                        map.chunks_exact(2)
                            .map(|b| i16::from_le_bytes([b[0], b[1]]))
                            .collect()
                    } else {
                        Vec::new()
                    };
                    store.lock().unwrap().push((rt, samples));
                    let _ = tick.lock().unwrap().send(());
                    Ok(gst::FlowSuccess::Ok)
                })
                .build(),
        );
    }
    receiver.set_state(gst::State::Playing).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let (_, model) = common::small_model();
    let sdp = dir.path().join("s.sdp");
    common::ok(&common::run(
        &[
            "say",
            TEXT,
            "--pipeline",
            "rtp",
            "--host",
            "127.0.0.1",
            "--port",
            &port.to_string(),
            "--sdp",
            sdp.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
        ],
        dir.path(),
    ));
    // Everything is sent once say exits; the receiver releases it after its jitterbuffer
    // latency. Wait (bounded) until the whole talk is decoded.
    let expected_frames = (reference.len() as u64 * u64::from(fps)).div_ceil(u64::from(rate));
    let audio_needed = reference.len();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let have_frames = frames.lock().unwrap().len() as u64;
        let have_audio: usize = audio.lock().unwrap().iter().map(|(_, s)| s.len()).sum();
        if have_frames >= expected_frames && have_audio >= audio_needed {
            break;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "received {have_frames}/{expected_frames} frames, {have_audio}/{audio_needed} samples"
        );
        let _ = ticks.recv_timeout(left);
    }
    receiver.set_state(gst::State::Null).unwrap();

    let frames = frames.lock().unwrap();
    let mut origins: Vec<i128> = frames
        .iter()
        .enumerate()
        .map(|(n, (rt, _))| rt.nseconds() as i128 - (n as i128 * 1_000_000_000 / i128::from(fps)))
        .collect();
    origins.sort_unstable();
    let video_origin = origins[origins.len() / 2];
    let spread = (origins[origins.len() * 9 / 10] - origins[origins.len() / 10]) as f64 / 1e6;

    let audio = audio.lock().unwrap();
    let first = audio[0].0;
    let track = lay_out(&audio, first, rate);
    let (lag, corr) = common::align(&reference, &track, i64::from(rate) / 5);
    let audio_origin =
        first.nseconds() as i128 + i128::from(lag) * 1_000_000_000 / i128::from(rate);
    let offset = (audio_origin - video_origin) as f64 / 1e6;
    eprintln!(
        "rtp: audio {offset:+.2} ms against video (correlation {corr:.3}, video timing spread {spread:.2} ms over {} frames)",
        frames.len()
    );
    assert!(
        corr > 0.8,
        "no clear voice received (correlation {corr:.3})"
    );
    assert!(
        offset.abs() <= RTP_TOLERANCE_MS,
        "over RTP the voice is {offset:+.2} ms off the face"
    );
}
