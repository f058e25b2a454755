//! `miketalk flow`, `morph` and `model …` as a user runs them, on images the project draws
//! itself, with one clear line and exit code 2 for every kind of bad input.

mod common;

use std::path::{Path, PathBuf};

use common::{fails_with, ok, run};

/// A small version of the placeholder face, drawn by `miketalk model draw` from a recipe.
fn drawn(dir: &Path) -> PathBuf {
    let recipe = miketalk_core::model::placeholder::RECIPE
        .replace("width = 360\nheight = 288", "width = 120\nheight = 96");
    assert_ne!(recipe, miketalk_core::model::placeholder::RECIPE);
    let path = dir.join("recipe.toml");
    std::fs::write(&path, recipe).unwrap();
    let out = ok(&run(
        &[
            "model",
            "draw",
            path.to_str().unwrap(),
            "-o",
            dir.join("faces").to_str().unwrap(),
        ],
        dir,
    ));
    assert_eq!(
        out.trim(),
        dir.join("faces/manifest.toml").to_str().unwrap()
    );
    dir.join("faces")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn flow_writes_a_flo_file_and_a_picture() {
    let dir = tempfile::tempdir().unwrap();
    let faces = drawn(dir.path());
    let (a, b) = (faces.join("p.png"), faces.join("aa.png"));
    let (flo, pic) = (dir.path().join("p_aa.flo"), dir.path().join("p_aa.png"));
    ok(&run(
        &["flow", s(&a), s(&b), "-o", s(&flo), "--visualize", s(&pic)],
        dir.path(),
    ));
    let flow = miketalk_core::flow::flo::read(&mut std::fs::File::open(&flo).unwrap()).unwrap();
    assert_eq!((flow.width, flow.height), (120, 96));
    assert!(
        flow.max_magnitude() > 2.0,
        "the mouth opens: {}",
        flow.max_magnitude()
    );
    let picture = image::open(&pic).unwrap();
    assert_eq!((picture.width(), picture.height()), (120, 96));
}

#[test]
fn morph_of_two_images_and_of_two_visemes() {
    let dir = tempfile::tempdir().unwrap();
    let faces = drawn(dir.path());
    let (a, b) = (faces.join("p.png"), faces.join("aa.png"));
    let out = dir.path().join("half.png");
    ok(&run(
        &["morph", s(&a), s(&b), "--alpha", "0.5", "-o", s(&out)],
        dir.path(),
    ));
    let half = image::open(&out).unwrap().to_rgb8();
    let (ia, ib) = (
        image::open(&a).unwrap().to_rgb8(),
        image::open(&b).unwrap().to_rgb8(),
    );
    assert_eq!(half.dimensions(), ia.dimensions());
    assert!(half != ia && half != ib);
    ok(&run(
        &["morph", s(&a), s(&b), "--alpha", "0", "-o", s(&out)],
        dir.path(),
    ));
    assert!(
        image::open(&out).unwrap().to_rgb8() == ia,
        "α = 0 is the first image"
    );

    let model = dir.path().join("small.mtm");
    let built = run(
        &[
            "model",
            "build",
            s(&faces.join("manifest.toml")),
            "-o",
            s(&model),
        ],
        dir.path(),
    );
    ok(&built);
    assert!(String::from_utf8_lossy(&built.stderr).contains("16 visemes at 120×96, 240 flows"));
    ok(&run(
        &[
            "morph",
            "--model",
            s(&model),
            "--from",
            "p",
            "--to",
            "aa",
            "--alpha",
            "1",
            "-o",
            s(&out),
        ],
        dir.path(),
    ));
    assert!(
        image::open(&out).unwrap().to_rgb8() == ib,
        "α = 1 is the second viseme"
    );
    let info = ok(&run(&["model", "info", s(&model)], dir.path()));
    assert!(
        info.contains("name: placeholder")
            && info.contains("resolution: 120×96")
            && info.contains("visemes: 16"),
        "{info}"
    );
    assert!(info.lines().any(|l| l.trim() == "p      p b m"), "{info}");
    let sheet = dir.path().join("sheet.png");
    ok(&run(
        &[
            "model",
            "sheet",
            s(&model),
            "-o",
            s(&sheet),
            "--columns",
            "4",
        ],
        dir.path(),
    ));
    let sheet = image::open(&sheet).unwrap();
    assert!(sheet.width() > 4 * 120 && sheet.height() > 4 * 96);
}

#[test]
fn the_default_model_is_built_on_first_use_and_fits_the_budget() {
    let data = tempfile::tempdir().unwrap();
    let info = ok(&run(&["model", "info"], data.path()));
    let file = data.path().join("models/placeholder.mtm");
    assert!(
        info.contains(&format!("file: {}", file.display())),
        "{info}"
    );
    assert!(
        info.contains("resolution: 360×288") && info.contains("visemes: 16"),
        "{info}"
    );
    let bytes = std::fs::metadata(&file).unwrap().len();
    assert!(
        bytes <= 40_000_000,
        "the 16-viseme 360×288 model takes {bytes} bytes"
    );
    // Second use loads it rather than building it again.
    let again = run(&["model", "info"], data.path());
    ok(&again);
    assert!(!String::from_utf8_lossy(&again.stderr).contains("building"));
}

#[test]
fn bad_input_to_the_visual_commands() {
    let dir = tempfile::tempdir().unwrap();
    let faces = drawn(dir.path());
    let a = faces.join("p.png");
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not an image").unwrap();
    let small = dir.path().join("small.png");
    image::RgbImage::new(10, 10).save(&small).unwrap();
    let junk_model = dir.path().join("junk.mtm");
    std::fs::write(&junk_model, "MIKETALK and then nonsense").unwrap();
    let out = dir.path().join("out.png");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["flow", s(&a), "/no/such.png", "-o", "x.flo"],
            "no such file",
        ),
        (vec!["flow", s(&a), s(&text), "-o", "x.flo"], "can't read"),
        (
            vec!["flow", s(&a), s(&small), "-o", "x.flo"],
            "need one size",
        ),
        (
            vec!["flow", s(&a), s(&a), "-o", "/no/dir/x.flo"],
            "no folder",
        ),
        (
            vec!["morph", s(&a), s(&a), "--alpha", "1.5", "-o", s(&out)],
            "outside 0..1",
        ),
        (
            vec![
                "morph",
                "--model",
                s(&junk_model),
                "--from",
                "p",
                "--to",
                "aa",
                "-o",
                s(&out),
            ],
            "damaged or truncated",
        ),
        (
            vec![
                "morph",
                "--model",
                "/no/model.mtm",
                "--from",
                "p",
                "--to",
                "aa",
                "-o",
                s(&out),
            ],
            "can't read",
        ),
        (vec!["model", "info", s(&a)], "not a miketalk model"),
        (
            vec!["model", "build", s(&text), "-o", "m.mtm"],
            "not a valid manifest",
        ),
        (
            vec!["model", "draw", s(&text), "-o", s(dir.path())],
            "not a valid manifest",
        ),
    ];
    for (args, expected) in cases {
        let o = run(&args, dir.path());
        if expected == "outside 0..1" {
            assert_eq!(o.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&o.stderr).contains(expected));
            continue;
        }
        fails_with(&o, expected);
    }
    let model = dir.path().join("m.mtm");
    ok(&run(
        &[
            "model",
            "build",
            s(&faces.join("manifest.toml")),
            "-o",
            s(&model),
        ],
        dir.path(),
    ));
    fails_with(
        &run(
            &[
                "morph",
                "--model",
                s(&model),
                "--from",
                "p",
                "--to",
                "zz",
                "-o",
                s(&out),
            ],
            dir.path(),
        ),
        "no viseme named \"zz\"",
    );
    assert!(!out.exists(), "no output after a failure");
}

#[test]
fn every_command_has_help() {
    let dir = tempfile::tempdir().unwrap();
    for (args, mentions) in [
        (vec!["flow", "--help"], vec!["--visualize", ".flo"]),
        (
            vec!["morph", "--help"],
            vec!["--alpha", "--model", "--from", "--to"],
        ),
        (
            vec!["model", "--help"],
            vec!["build", "info", "sheet", "draw"],
        ),
        (
            vec!["model", "build", "--help"],
            vec!["MANIFEST", "--output"],
        ),
        (vec!["model", "sheet", "--help"], vec!["--columns"]),
    ] {
        let help = ok(&run(&args, dir.path()));
        for m in mentions {
            assert!(help.contains(m), "{args:?} help lacks {m}: {help}");
        }
    }
}

#[test]
fn video_sheet_numbers_the_frames_of_a_real_clip() {
    let dir = tempfile::tempdir().unwrap();
    let clip = common::franck_clip();
    let sheet = dir.path().join("frames.png");
    let args = [
        "video",
        "sheet",
        s(&clip),
        "--every",
        "24",
        "--start",
        "100",
        "--count",
        "12",
        "--scale",
        "0.25",
        "--columns",
        "4",
    ];
    let mut args: Vec<&str> = args.to_vec();
    args.extend(["-o", s(&sheet)]);
    ok(&run(&args, dir.path()));
    let image = image::open(&sheet).unwrap();
    // 12 thumbnails of 90×72 in 4 columns and 3 rows, with gaps and number bands.
    assert!(
        image.width() >= 4 * 90 && image.width() < 4 * 90 + 40,
        "{}",
        image.width()
    );
    assert!(
        image.height() >= 3 * 72 && image.height() < 3 * (72 + 30) + 20,
        "{}",
        image.height()
    );
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, "not a video").unwrap();
    fails_with(
        &run(
            &["video", "sheet", "/no/clip.mp4", "-o", s(&sheet)],
            dir.path(),
        ),
        "no such file",
    );
    fails_with(
        &run(&["video", "sheet", s(&notes), "-o", s(&sheet)], dir.path()),
        "can't decode",
    );
    fails_with(
        &run(
            &[
                "video",
                "sheet",
                s(&clip),
                "--start",
                "999999",
                "--count",
                "1",
                "-o",
                s(&sheet),
            ],
            dir.path(),
        ),
        "has no frame 999999",
    );

    // A crop shows that part of the frame, at full size with --scale 1.
    let crop = |c: &str| {
        run(
            &[
                "video",
                "sheet",
                s(&clip),
                "--start",
                "4620",
                "--count",
                "1",
                "--crop",
                c,
                "--scale",
                "1",
                "-o",
                s(&sheet),
            ],
            dir.path(),
        )
    };
    ok(&crop("150,170,100,80"));
    let shown = image::open(&sheet).unwrap().to_rgb8();
    let frame = &common::franck_frames(&[4620])[0];
    let (mut diff, mut n) = (0u64, 0u64);
    for y in 0..80 {
        for x in 0..100 {
            let (a, b) = (
                shown.get_pixel(4 + x, 4 + y),
                frame.get_pixel(150 + x, 170 + y),
            );
            diff += (0..3).map(|c| u64::from(a[c].abs_diff(b[c]))).sum::<u64>();
            n += 3;
        }
    }
    assert!(
        diff as f64 / (n as f64) < 1.0,
        "the crop is not the frame's part"
    );
    fails_with(&crop("300,250,100,80"), "reaches outside the 360×288 frame");
}
