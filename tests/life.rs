//! Blinks and head motion on the placeholder face (no clip needed): the schedule's rate
//! and durations, eyes that close in rendered frames, a head that moves smoothly inside
//! its mask only, the model file's eye frames, and the flags and properties.

mod common;

use miketalk_core::life::warp::HeadWarp;
use miketalk_core::life::{Life, blink};
use miketalk_core::lipsync::Frame;
use miketalk_core::model::{FaceModel, extract::ellipse_mask};
use miketalk_core::render::Renderer;

const FPS: u32 = 25;

fn rest(model: &FaceModel, index: u64) -> Frame {
    let s = model.silence();
    Frame {
        index,
        from: s,
        to: s,
        alpha: 0.0,
        mix: None,
    }
}

/// Frames 0..n of the resting face with `life`.
fn frames(model: &FaceModel, life: Life, n: u64) -> Vec<Vec<u8>> {
    let mut r = Renderer::new(model, FPS, life);
    (0..n).map(|k| r.draw(&rest(model, k)).to_vec()).collect()
}

#[test]
fn blinks_come_10_to_25_a_minute_each_150_to_400_ms() {
    for seed in [0, 1, 7, 12, 99, 12345] {
        let ten_minutes = 600_000_000;
        let all: Vec<blink::Blink> = blink::blinks(seed)
            .take_while(|b| b.start_us < ten_minutes)
            .collect();
        let per_minute = all.len() as f64 / 10.0;
        assert!(
            (10.0..=25.0).contains(&per_minute),
            "seed {seed}: {per_minute} a minute"
        );
        for b in &all {
            let ms = b.duration_us() as f64 / 1000.0;
            assert!((150.0..=400.0).contains(&ms), "seed {seed}: {ms} ms");
            assert!(b.close_us < b.open_us, "seed {seed}: {b:?}");
        }
        // Not a metronome: the gaps vary.
        let gaps: Vec<u64> = all
            .windows(2)
            .map(|w| w[1].start_us - w[0].end_us())
            .collect();
        let (lo, hi) = (gaps.iter().min().unwrap(), gaps.iter().max().unwrap());
        assert!(hi - lo > 2_000_000, "seed {seed}: gaps {lo}..{hi} µs");
        // The same for the seed, every time; another seed differs.
        assert_eq!(blink::blinks(seed).take(20).collect::<Vec<_>>(), all[..20]);
        assert_ne!(
            blink::blinks(seed + 1).take(20).collect::<Vec<_>>(),
            all[..20]
        );
    }
}

#[test]
fn the_eyes_close_in_rendered_frames_and_never_with_blinks_off() {
    let (model, _) = common::small_model();
    let eyes = model.eyes.as_ref().expect("the placeholder has eye frames");
    let still = model.visemes[model.silence()].image.as_raw();
    let blinking = Life {
        head_motion: 0.0,
        ..Life::default()
    };
    // 20 s: at least three blinks at any rate of 10 a minute or more.
    let shown = frames(model, blinking, 20 * u64::from(FPS));
    let w = model.width as usize;
    let r = eyes.region;
    let eye_change = |f: &[u8]| -> u64 {
        let mut sum = 0;
        for y in r.y0..r.y1 {
            for x in r.x0..r.x1 {
                for c in 0..3 {
                    let i = (y * w + x) * 3 + c;
                    sum += u64::from(f[i].abs_diff(still[i]));
                }
            }
        }
        sum
    };
    let changes: Vec<u64> = shown.iter().map(|f| eye_change(f)).collect();
    let closed_frames = changes.iter().filter(|&&c| c > 0).count();
    assert!(
        closed_frames >= 6,
        "{closed_frames} frames with the eyes moved"
    );
    // Most frames show the open eyes exactly; only the eye region ever changes.
    assert!(closed_frames < shown.len() / 4, "{closed_frames}");
    for f in &shown {
        for (i, (a, b)) in f.iter().zip(still).enumerate() {
            let (x, y) = ((i / 3) % w, (i / 3) / w);
            if a != b {
                assert!(
                    x >= r.x0 && x < r.x1 && y >= r.y0 && y < r.y1,
                    "({x}, {y}) changed"
                );
            }
        }
    }
    // At the most closed frame the eyes look like the closed frame, not the open one.
    let k = (0..shown.len()).max_by_key(|&k| changes[k]).unwrap();
    let (rw, rh) = (r.width(), r.height());
    let mask = ellipse_mask(rw, rh, eyes.feather);
    let (mut to_closed, mut to_open) = (0u64, 0u64);
    for y in 0..rh {
        for x in 0..rw {
            if mask.data[y * rw + x] < 1.0 {
                continue;
            }
            for c in 0..3 {
                let f = shown[k][((r.y0 + y) * w + r.x0 + x) * 3 + c];
                to_closed += u64::from(f.abs_diff(eyes.images[2][(y * rw + x) * 3 + c]));
                to_open += u64::from(f.abs_diff(eyes.images[0][(y * rw + x) * 3 + c]));
            }
        }
    }
    assert!(
        to_closed * 3 < to_open,
        "closed {to_closed}, open {to_open}"
    );
    // Off: every frame is the rest face itself.
    let off = frames(model, Life::STILL, 20 * u64::from(FPS));
    assert!(off.iter().all(|f| f.as_slice() == still.as_slice()));
}

#[test]
fn the_head_moves_smoothly_inside_its_mask_only() {
    let (model, _) = common::small_model();
    let head = model.head.expect("the placeholder has a head region");
    let still = model.visemes[model.silence()].image.as_raw();
    let moving = Life {
        blinks: false,
        ..Life::default()
    };
    let shown = frames(model, moving, 30 * u64::from(FPS));
    let (w, h) = (model.width as usize, model.height as usize);
    // Where the warp's mask is not 0: the face, and the falloff around it into the
    // background and the neck; the image's edges are never in it.
    let warp = HeadWarp::new(head, w, h);
    let inside = |x: usize, y: usize| warp.moves(x, y);
    assert!(!inside(0, h / 2) && !inside(w / 2, h - 1) && !inside(w - 1, 0));
    assert!(inside((head.x0 + head.x1) / 2, (head.y0 + head.y1) / 2));
    let mut moved = 0;
    for f in &shown {
        let mut differs = false;
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                let same = f[i..i + 3] == still[i..i + 3];
                differs |= !same;
                let border = x == 0 || y == 0 || x == w - 1 || y == h - 1;
                assert!(same || (inside(x, y) && !border), "({x}, {y}) changed");
            }
        }
        moved += usize::from(differs);
    }
    assert!(moved > shown.len() / 2, "the head moved in {moved} frames");
    // Smooth: a frame differs from the one before far less than from frames seconds away.
    let mean_diff = |a: &[u8], b: &[u8]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from(x.abs_diff(*y)))
            .sum::<f64>()
            / a.len() as f64
    };
    let step = shown
        .windows(2)
        .map(|p| mean_diff(&p[0], &p[1]))
        .fold(0.0, f64::max);
    let far = (0..shown.len() - 100)
        .step_by(25)
        .map(|k| mean_diff(&shown[k], &shown[k + 100]))
        .fold(0.0, f64::max);
    assert!(
        step < 0.5 * far,
        "frame to frame {step:.3}, 4 s apart {far:.3}"
    );
    // Seeded: the same frames again; another seed moves otherwise.
    assert_eq!(frames(model, moving, 50), shown[..50]);
    let other = frames(model, Life { seed: 77, ..moving }, 50);
    assert_ne!(other, shown[..50]);
}

#[test]
fn the_model_file_keeps_the_eyes_and_refuses_the_old_version() {
    let (model, path) = common::small_model();
    let loaded = FaceModel::load(path).unwrap();
    let (a, b) = (model.eyes.as_ref().unwrap(), loaded.eyes.as_ref().unwrap());
    assert_eq!(a.region, b.region);
    assert_eq!(a.feather, b.feather);
    assert_eq!(a.images, b.images);
    // (At 120×96 the lids move less than the quarter pixel a model keeps, so these flows
    // are empty; at 360×288 they reach 1.7–2.8 px.)
    for (f, g) in a.flows.iter().zip(&b.flows) {
        assert_eq!((f.rect, f.width, f.height), (g.rect, g.width, g.height));
        assert!(
            f.u.iter()
                .zip(&g.u)
                .all(|(x, y)| (x - y).abs() <= 1.0 / 64.0)
        );
        assert!(
            f.v.iter()
                .zip(&g.v)
                .all(|(x, y)| (x - y).abs() <= 1.0 / 64.0)
        );
    }
    assert_ne!(
        a.images[0], a.images[2],
        "the closed eyes differ from the open"
    );
    assert_eq!(model.head, loaded.head);
    // The same bytes with the version of the format before eye frames, CRC made right.
    let mut bytes = std::fs::read(path).unwrap();
    bytes[8..12].copy_from_slice(&1u32.to_le_bytes());
    let n = bytes.len() - 4;
    let crc = crc32fast::hash(&bytes[..n]);
    bytes[n..].copy_from_slice(&crc.to_le_bytes());
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old.mtm");
    std::fs::write(&old, &bytes).unwrap();
    let err = FaceModel::load(&old).unwrap_err().to_string();
    assert!(
        err.contains("format version 1") && err.contains("rebuild it"),
        "{err}"
    );
}

#[test]
fn say_takes_the_life_flags_and_refuses_bad_ones() {
    let (_, model) = common::small_model();
    let data = tempfile::tempdir().unwrap();
    let out = data.path().join("still.mp4");
    let m = model.to_str().unwrap();
    let o = common::run(
        &[
            "say",
            "Hello there.",
            "--model",
            m,
            "-o",
            out.to_str().unwrap(),
            "--blinks",
            "off",
            "--head-motion",
            "0.5",
            "--seed",
            "3",
        ],
        data.path(),
    );
    common::ok(&o);
    let frames = miketalk_core::video::Frames::open(&out).unwrap().count();
    assert!(frames > 10, "{frames} frames");
    let o = common::run(
        &["say", "Hi.", "--model", m, "--head-motion", "2"],
        data.path(),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("outside 0..1"), "{err}");
    let o = common::run(
        &["say", "Hi.", "--model", m, "--blinks", "maybe"],
        data.path(),
    );
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn both_elements_have_the_life_properties() {
    gstreamer::init().unwrap();
    gstmiketalk::register_static().unwrap();
    for name in ["miketalksrc", "miketalk"] {
        let e = gstreamer::ElementFactory::make(name).build().unwrap();
        use gstreamer::prelude::*;
        assert!(e.property::<bool>("blinks"));
        assert_eq!(e.property::<f64>("head-motion"), 1.0);
        e.set_property("blinks", false);
        e.set_property("head-motion", 0.25f64);
        e.set_property("seed", 5u64);
        assert!(!e.property::<bool>("blinks"));
        assert_eq!(e.property::<f64>("head-motion"), 0.25);
        assert_eq!(e.property::<u64>("seed"), 5);
    }
}

#[test]
fn the_idle_live_stream_blinks_as_say_would_for_the_seed() {
    use gstreamer as gst;
    use gstreamer::prelude::*;
    use gstreamer_app as gst_app;
    gst::init().unwrap();
    gstmiketalk::register_static().unwrap();
    let (model, path) = common::small_model();
    // The seed whose first blink comes soonest, so the stream is short.
    let (seed, first) = (0..200u64)
        .map(|s| (s, blink::blinks(s).next().unwrap()))
        .min_by_key(|(_, b)| b.start_us)
        .unwrap();
    let last = first.end_us() * u64::from(FPS) / 1_000_000 + 2;
    let pipeline = gst::parse::launch(&format!(
        "miketalksrc is-live=true model=\"{}\" seed={seed} head-motion=0 name=s \
         s.video ! video/x-raw,format=RGB ! appsink name=v sync=false \
         s.audio ! fakesink sync=false",
        path.display()
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let sink = pipeline
        .by_name("v")
        .unwrap()
        .downcast::<gst_app::AppSink>()
        .unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let life = Life {
        seed,
        head_motion: 0.0,
        ..Life::default()
    };
    let mut renderer = Renderer::new(model, FPS, life);
    let still = model.visemes[model.silence()].image.as_raw();
    let mut blinked = 0;
    loop {
        let sample = sink
            .try_pull_sample(gst::ClockTime::from_seconds(10))
            .expect("a frame within 10 s");
        let buffer = sample.buffer().unwrap();
        let k = buffer.pts().unwrap().nseconds() * u64::from(FPS) / 1_000_000_000;
        let shown = buffer.map_readable().unwrap();
        assert!(
            shown.as_slice() == renderer.draw(&rest(model, k)),
            "frame {k} differs from say's"
        );
        blinked += usize::from(shown.as_slice() != still.as_slice());
        if k >= last {
            break;
        }
    }
    pipeline.set_state(gst::State::Null).unwrap();
    assert!(blinked >= 3, "{blinked} frames of the first blink");
}
