//! `miketalk model extract` on the FG-NET clip with the project's frame list: visemes
//! aligned to the reference frame, identical to it outside the mouth, distinct inside;
//! registration measured against a known move of a real frame; a model built from the
//! clip becoming the default; and one clear line for each kind of bad input.

mod common;

use std::path::Path;
use std::process::Output;

use common::{fails_with, franck_clip, franck_frames, ok, run};
use miketalk_core::flow::Plane;
use miketalk_core::model::extract::{FrameList, mouth_mask, registration_weight, warp_rgb};
use miketalk_core::register::{Affine, Motion, register};

const FRAMES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/franck/frames.toml");

fn extract(out: &Path, extra: &[&str]) -> Output {
    let clip = franck_clip();
    let mut args = vec![
        "model",
        "extract",
        "--video",
        clip.to_str().unwrap(),
        "--frames",
        FRAMES,
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    run(&args, out)
}

#[test]
fn visemes_share_the_reference_outside_the_mouth_and_differ_inside() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("franck");
    let o = extract(&out, &[]);
    let manifest_path = ok(&o);
    assert_eq!(
        manifest_path.trim(),
        out.join("manifest.toml").to_str().unwrap()
    );
    let manifest = miketalk_core::model::Manifest::load(&out.join("manifest.toml")).unwrap();
    assert_eq!(manifest.visemes.len(), 16);

    let list = FrameList::load(Path::new(FRAMES)).unwrap();
    let reference = &franck_frames(&[list.reference])[0];
    let (w, h) = reference.dimensions();
    let mask = mouth_mask(w as usize, h as usize, &list.mouth, list.feather);
    let images: Vec<image::RgbImage> = manifest
        .image_paths(&out.join("manifest.toml"))
        .iter()
        .map(|p| image::open(p).unwrap().to_rgb8())
        .collect();
    let rest = manifest
        .visemes
        .iter()
        .position(|v| v.name == "sil")
        .unwrap();
    for (v, image) in manifest.visemes.iter().zip(&images) {
        assert_eq!(image.dimensions(), (w, h), "{}", v.name);
        // Outside the mask every viseme is the reference frame, pixel for pixel.
        let outside_differs = image
            .pixels()
            .zip(reference.pixels())
            .zip(&mask.data)
            .filter(|((a, b), m)| **m == 0.0 && a != b)
            .count();
        assert_eq!(
            outside_differs, 0,
            "viseme {} changed outside the mouth",
            v.name
        );
        // Inside, each is its own mouth.
        if v.name != "sil" {
            let (mut sum, mut n) = (0.0f64, 0usize);
            for ((a, b), m) in image.pixels().zip(images[rest].pixels()).zip(&mask.data) {
                if *m >= 1.0 {
                    sum += (0..3)
                        .map(|c| (f64::from(a[c]) - f64::from(b[c])).abs())
                        .sum::<f64>();
                    n += 3;
                }
            }
            let mean = sum / n as f64;
            assert!(
                mean > 3.0,
                "viseme {} is the rest mouth ({mean:.2} grey levels apart)",
                v.name
            );
        }
    }

    // Inside the mouth each image is its own frame, aligned: nearer to that frame than to
    // any other viseme's (frames swapped or misaligned would fail this).
    let weight = registration_weight(
        w as usize,
        h as usize,
        &list.face,
        &list.mouth,
        list.feather,
    );
    let luma = Plane::luma(reference);
    let chosen = ["p", "aa", "uu", "ii"];
    let aligned: Vec<image::RgbImage> = chosen
        .iter()
        .map(|name| {
            let v = list.visemes.iter().find(|v| v.name == *name).unwrap();
            let frame = &franck_frames(&[v.frame])[0];
            let fit = register(&luma, &Plane::luma(frame), &weight, Motion::Similarity);
            warp_rgb(frame, &fit.transform)
        })
        .collect();
    let inner_difference = |a: &image::RgbImage, b: &image::RgbImage| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for ((p, q), m) in a.pixels().zip(b.pixels()).zip(&mask.data) {
            if *m >= 1.0 {
                sum += (0..3)
                    .map(|c| (f64::from(p[c]) - f64::from(q[c])).abs())
                    .sum::<f64>();
                n += 3;
            }
        }
        sum / n as f64
    };
    for (k, name) in chosen.iter().enumerate() {
        let i = manifest
            .visemes
            .iter()
            .position(|v| v.name == *name)
            .unwrap();
        let own = inner_difference(&images[i], &aligned[k]);
        // Up to the light correction: frames filmed far in time from the reference are
        // corrected most.
        eprintln!("{name}: {own:.1} grey levels from its own aligned frame");
        assert!(
            own < 15.0,
            "{name}: {own:.1} grey levels from its own aligned frame"
        );
        for (j, other) in chosen.iter().enumerate() {
            if j != k {
                let theirs = inner_difference(&images[i], &aligned[j]);
                assert!(
                    own < theirs,
                    "{name} is nearer {other}'s frame ({own:.1} vs {theirs:.1})"
                );
            }
        }
    }

    // The registration report: one line per viseme, each frame brought much nearer the
    // reference, and little motion left on the upper face.
    let table = std::fs::read_to_string(out.join("registration.tsv")).unwrap();
    let rows: Vec<Vec<&str>> = table
        .lines()
        .skip(1)
        .map(|l| l.split('\t').collect())
        .collect();
    assert_eq!(rows.len(), 16, "{table}");
    let header: Vec<&str> = table.lines().next().unwrap().split('\t').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (before, after, residual) = (col("rms_before"), col("rms_after"), col("residual_px"));
    for row in &rows {
        let num = |k: usize| row[k].parse::<f64>().unwrap();
        if row[0] != "sil" {
            assert!(num(after) < 0.5 * num(before), "{row:?}");
        }
        assert!(
            num(residual) < 3.0,
            "registration residual too large: {row:?}"
        );
    }
}

/// `image` moved by `t`: the result at x is `image` at t⁻¹(x), so registering the result
/// onto `image`… is registering `image` onto the result: `t` maps `image`'s coordinates
/// into the result's.
fn moved(image: &Plane, t: &Affine, gain: f32) -> Plane {
    let inv = t.inverse().unwrap();
    let mut out = Plane::new(image.width, image.height);
    for y in 0..image.height {
        for x in 0..image.width {
            let (sx, sy) = inv.apply(x as f64, y as f64);
            out.data[y * image.width + x] = gain * image.bicubic(sx as f32, sy as f32);
        }
    }
    out
}

#[test]
fn registration_recovers_a_known_move_of_a_real_frame() {
    let list = FrameList::load(Path::new(FRAMES)).unwrap();
    let reference = Plane::luma(&franck_frames(&[list.reference])[0]);
    let (w, h) = (reference.width, reference.height);
    let weight = registration_weight(w, h, &list.face, &list.mouth, list.feather);
    let f = list.face;
    let (x0, y0) = (f64::from(f.x), f64::from(f.y));
    let (x1, y1) = (x0 + f64::from(f.width), y0 + f64::from(f.height));
    // Head moves of the size the clip has: a lean, a tilt, a shift of a tenth of the frame.
    let moves = [
        Affine::similarity(1.03, 4.0, 205.0, 150.0, 9.0, -6.0),
        Affine::similarity(0.97, -6.0, 205.0, 150.0, -24.0, 15.0),
        Affine::translation(31.0, -12.5),
    ];
    for truth in moves {
        let image = moved(&reference, &truth, 0.9);
        let fit = register(&reference, &image, &weight, Motion::Similarity);
        let err = fit.transform.distance(&truth, x0, y0, x1, y1);
        eprintln!("{truth:?}: worst corner of the face region off by {err:.3} px");
        assert!(err < 0.1, "off by {err:.3} px: {fit:?}");
        assert!((fit.gain - 1.0 / 0.9).abs() < 0.02, "{fit:?}");
    }
}

#[test]
fn a_model_built_from_the_clip_becomes_the_default() {
    let data = tempfile::tempdir().unwrap();
    let visemes = data.path().join("visemes");
    // Small images keep the build quick; the crop is the head, as a user might want it.
    ok(&extract(
        &visemes,
        &["--crop", "100,60,200,220", "--size", "100x110"],
    ));
    let first = image::open(visemes.join("sil.png")).unwrap();
    assert_eq!((first.width(), first.height()), (100, 110));

    // Before: the placeholder, and a message saying why.
    let o = run(&["model", "info"], data.path());
    let info = ok(&o);
    assert!(info.contains("name: placeholder"), "{info}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the real face is not built"), "{err}");

    let models = data.path().join("models");
    let model = models.join(miketalk_core::model::FRANCK);
    ok(&run(
        &[
            "model",
            "build",
            visemes.join("manifest.toml").to_str().unwrap(),
            "-o",
            model.to_str().unwrap(),
        ],
        data.path(),
    ));
    let o = run(&["model", "info"], data.path());
    let info = ok(&o);
    assert!(info.contains("name: franck"), "{info}");
    assert!(info.contains(model.to_str().unwrap()), "{info}");
    assert!(info.contains("resolution: 100×110"), "{info}");
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // say renders with it: the MP4 has the real face's size.
    let mp4 = data.path().join("hello.mp4");
    ok(&run(
        &["say", "Hello.", "-o", mp4.to_str().unwrap()],
        data.path(),
    ));
    let frame = miketalk_core::video::read_frames(&mp4, &[0])
        .unwrap()
        .remove(0);
    assert_eq!(frame.dimensions(), (100, 110));
}

#[test]
fn bad_frame_lists_and_videos_get_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let clip = franck_clip();
    let clip = clip.to_str().unwrap();
    let out = d.join("out");
    let out = out.to_str().unwrap();
    let text = std::fs::read_to_string(FRAMES).unwrap();
    let write = |name: &str, body: String| {
        let p = d.join(name);
        std::fs::write(&p, body).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let list = |p: &str, video: &str| {
        run(
            &[
                "model", "extract", "--video", video, "--frames", p, "-o", out,
            ],
            d,
        )
    };

    fails_with(&list(FRAMES, "/nonexistent.mp4"), "no such file");
    fails_with(
        &list("/nonexistent.toml", clip),
        "can't read /nonexistent.toml",
    );
    let not_video = write("notes.mp4", "not a video\n".repeat(100));
    fails_with(&list(FRAMES, &not_video), "can't decode");
    let late = write("late.toml", text.replace("frame = 3808", "frame = 99999"));
    fails_with(&list(&late, clip), "fewer than 100000 frames");
    let wide = write(
        "wide.toml",
        text.replace("mouth = { x = 160,", "mouth = { x = 300,"),
    );
    fails_with(&list(&wide, clip), "the mouth region 94×88 at (300, 180)");
    let face = text
        .lines()
        .find(|l| l.starts_with("face = "))
        .unwrap()
        .to_owned();
    let inside = write(
        "inside.toml",
        text.replace(
            &face,
            "face = { x = 190, y = 210, width = 20, height = 20 }",
        ),
    );
    fails_with(
        &list(&inside, clip),
        "leaves almost nothing outside the mouth",
    );
    let unknown = write("unknown.toml", format!("colour = 3\n{text}"));
    fails_with(&list(&unknown, clip), "unknown field");
    let gap = write(
        "gap.toml",
        text.replace("phonemes = [\"f\", \"v\"]", "phonemes = [\"f\"]"),
    );
    fails_with(&list(&gap, clip), "phoneme v");
    let feather = write(
        "feather.toml",
        text.replace("feather = 10", "feather = 500"),
    );
    fails_with(&list(&feather, clip), "feather is 500 px");
    let hard = write("hard.toml", text.replace("feather = 10", "feather = 0"));
    fails_with(&list(&hard, clip), "feather is 0 px");
    let path = write(
        "path.toml",
        text.replace("name = \"aa\"", "name = \"../aa\""),
    );
    fails_with(&list(&path, clip), "would not make a file name");
    let crop = |c: &str| text.replace("feather = 10", &format!("feather = 10\ncrop = {c}"));
    let tall = write(
        "tall.toml",
        crop("{ x = 0, y = 0, width = 8, height = 300 }"),
    );
    fails_with(&list(&tall, clip), "reaches outside");
    let narrow = write(
        "narrow.toml",
        crop("{ x = 0, y = 0, width = 8, height = 200 }"),
    );
    fails_with(&list(&narrow, clip), "size 8×200 is out of range");
    let zero = write("zero.toml", text.replace("width = 94,", "width = 0,"));
    fails_with(
        &list(&zero, clip),
        "the mouth region 0×88 at (160, 180) is empty",
    );
    fails_with(
        &run(
            &[
                "model", "extract", "--video", clip, "--frames", FRAMES, "-o", out, "--size", "3x3",
            ],
            d,
        ),
        "size 3×3",
    );
    // A malformed option is a usage error, told the way clap tells them.
    let o = run(
        &[
            "model", "extract", "--video", clip, "--frames", FRAMES, "-o", out, "--crop", "1,2",
        ],
        d,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected X,Y,WIDTH,HEIGHT"));
}

/// The median colour of `image` over `band` (x0, x1, y0, y1 in reference pixels), over the
/// pixels inside the mouth mask's inner half that are skin in both it and `rest` (red over
/// blue: not the blue background beside the jaw).
fn band_colour(
    image: &image::RgbImage,
    rest: &image::RgbImage,
    mask: &Plane,
    band: (u32, u32, u32, u32),
) -> [f64; 3] {
    let mut values: [Vec<u8>; 3] = Default::default();
    for y in band.2..band.3 {
        for x in band.0..band.1 {
            let (p, q) = (image.get_pixel(x, y), rest.get_pixel(x, y));
            let skin = |p: &image::Rgb<u8>| i32::from(p[2]) < i32::from(p[0]) - 10;
            if mask.at(x as usize, y as usize) >= 0.5 && skin(p) && skin(q) {
                for c in 0..3 {
                    values[c].push(p[c]);
                }
            }
        }
    }
    values.map(|mut v| {
        assert!(v.len() >= 40, "too few skin pixels in {band:?}");
        v.sort_unstable();
        f64::from(v[v.len() / 2])
    })
}

/// The light correction of the composite leaves the skin around the mouth the rest face's
/// tone in every viseme (issue 24: the skin below the lips of m/b/p was paler). Bands of
/// skin beside the mouth corners and below the lower lip, inside the mask, outside every
/// viseme's lips, compared with the rest viseme's by their median colour. Before the
/// correction was fitted on skin only, p's chin was (−9, +4, +12) off the rest's (redder
/// light gone, bluer: paler) and the worst band was 43 grey levels off; now every cheek
/// band is within 12 and every chin band within 12, or, for the visemes that drop the jaw
/// (a, aa, ai: the band is then the shadow under the lower lip, not the same skin), within
/// 0.012 in chromaticity. 12 grey levels: frames filmed 2 s from the reference (uu, ou)
/// differ from it by up to 9 on their own, in stubble and shading.
#[test]
fn no_viseme_changes_the_skin_tone_around_the_mouth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("franck");
    ok(&extract(&out, &[]));
    let list = FrameList::load(Path::new(FRAMES)).unwrap();
    let open = |p: &str| image::open(out.join(p)).unwrap().to_rgb8();
    let rest = open("sil.png");
    let (w, h) = rest.dimensions();
    let mask = mouth_mask(w as usize, h as usize, &list.mouth, list.feather);
    let bands = [
        ("chin", (195, 221, 240, 256)),
        ("left cheek", (166, 177, 208, 232)),
        ("right cheek", (238, 246, 206, 226)),
    ];
    let chroma = |c: &[f64; 3]| {
        let sum = c.iter().sum::<f64>();
        [c[0] / sum, c[1] / sum]
    };
    let mut failures = Vec::new();
    for v in &list.visemes {
        let image = open(&format!("{}.png", v.name));
        for (band, at) in bands {
            let (mine, theirs) = (
                band_colour(&image, &rest, &mask, at),
                band_colour(&rest, &rest, &mask, at),
            );
            let worst = (0..3)
                .map(|c| (mine[c] - theirs[c]).abs())
                .fold(0.0, f64::max);
            let (a, b) = (chroma(&mine), chroma(&theirs));
            let tone = (a[0] - b[0]).abs().max((a[1] - b[1]).abs());
            eprintln!(
                "{:4} {band:11}: {:+4} {:+4} {:+4} grey levels, chromaticity {tone:.4}",
                v.name,
                mine[0] - theirs[0],
                mine[1] - theirs[1],
                mine[2] - theirs[2]
            );
            let jaw_dropped = band == "chin" && ["a", "aa", "ai"].contains(&v.name.as_str());
            if (jaw_dropped && tone > 0.012) || (!jaw_dropped && worst > 12.0) {
                failures.push(format!("{} {band}: {mine:?} against {theirs:?}", v.name));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
