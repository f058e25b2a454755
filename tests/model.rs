//! Face models: building from a manifest, the model file's round trip, and clear errors
//! for truncated, damaged and foreign files.

use std::path::{Path, PathBuf};

use miketalk_core::model::{self, FaceModel, placeholder::Recipe};
use miketalk_core::phoneme::Phoneme;

/// The shipped placeholder recipe at a small size, drawn and built into `dir`.
fn small_model(dir: &Path) -> (FaceModel, PathBuf) {
    let mut recipe = Recipe::parse(model::placeholder::RECIPE, "recipe").unwrap();
    (recipe.width, recipe.height) = (120, 96);
    let manifest = recipe.draw_into(&dir.join("visemes")).unwrap();
    let built = model::build(&manifest, &|_, _| {}).unwrap();
    let path = dir.join("small.mtm");
    built.save(&path).unwrap();
    (built, path)
}

#[test]
fn a_model_survives_the_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let (built, path) = small_model(dir.path());
    let loaded = FaceModel::load(&path).unwrap();
    assert_eq!(loaded.name, "placeholder");
    assert_eq!((loaded.width, loaded.height), (120, 96));
    assert_eq!(loaded.visemes.len(), 16);
    let n = loaded.visemes.len();
    for (a, b) in built.visemes.iter().zip(&loaded.visemes) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.phonemes, b.phonemes);
        assert!(a.image == b.image, "viseme {} image changed", a.name);
    }
    let mut moving = vec![false; n * n];
    for from in 0..n {
        for to in 0..n {
            let (a, b) = (built.flow(from, to), loaded.flow(from, to));
            assert_eq!(a.rect, b.rect, "{from}→{to}");
            // Quantized to 1/32 px: within half a step.
            for (x, y) in a.u.iter().chain(&a.v).zip(b.u.iter().chain(&b.v)) {
                assert!(
                    (x - y).abs() <= 1.0 / 64.0 + 1e-6,
                    "{from}→{to}: {x} vs {y}"
                );
            }
            moving[from * n + to] = !a.rect.is_empty();
        }
    }
    // Every pair of distinct mouth shapes has a flow between them, one way at least: two
    // shapes under a pixel apart at this size (th and ii) keep motion one way only, the
    // other's under the stillness threshold once the flow is smoothed.
    let linked = (0..n)
        .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
        .filter(|&(a, b)| moving[a * n + b] || moving[b * n + a])
        .count();
    assert_eq!(linked, n * (n - 1) / 2);
    assert!(
        !moving.iter().step_by(n + 1).any(|&m| m),
        "a shape moves to itself"
    );
}

#[test]
fn flows_stay_where_the_visemes_differ() {
    let dir = tempfile::tempdir().unwrap();
    let (m, _) = small_model(dir.path());
    let p = m.viseme_index("p").unwrap();
    let aa = m.viseme_index("aa").unwrap();
    let flow = m.flow(p, aa);
    // The mouth is in the lower half, centred: the eyes and hair never move.
    assert!(flow.rect.y0 > 96 / 3, "{:?}", flow.rect);
    assert!(flow.rect.x0 > 10 && flow.rect.x1 < 110, "{:?}", flow.rect);
    // Opening the mouth moves the lower lip and jaw down.
    let (u, v) = flow.at(60, 78);
    assert!(v > 1.0 && u.abs() < v, "flow at the lower lip: ({u}, {v})");
}

#[test]
fn phonemes_find_their_visemes_and_diphthongs_glide() {
    let dir = tempfile::tempdir().unwrap();
    let (m, _) = small_model(dir.path());
    let name = |i: usize| m.visemes[i].name.as_str();
    let (b, none) = m.visemes_for(Phoneme::B);
    assert_eq!((name(b), none), ("p", None));
    let (ai, none) = m.visemes_for(Phoneme::Ai);
    assert_eq!((name(ai), none), ("ai", None));
    // "ei" has no viseme of its own: e, then the viseme of i.
    let (first, second) = m.visemes_for(Phoneme::Ei);
    assert_eq!((name(first), second.map(name)), ("e", Some("ii")));
    assert_eq!(name(m.silence()), "sil");
    assert!(
        m.viseme_index("nope")
            .unwrap_err()
            .to_string()
            .contains("has no viseme named")
    );
}

#[test]
fn damaged_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (_, path) = small_model(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let write = |name: &str, data: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, data).unwrap();
        p
    };
    for cut in [0, 5, 8, 12, 30, 1000, bytes.len() / 2, bytes.len() - 1] {
        let p = write("cut.mtm", &bytes[..cut]);
        let err = FaceModel::load(&p).unwrap_err().to_string();
        assert!(
            err.contains("damaged or truncated") || err.contains("not a miketalk model"),
            "cut at {cut}: {err}"
        );
    }
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 3] ^= 0x40;
    let err = FaceModel::load(&write("flipped.mtm", &flipped))
        .unwrap_err()
        .to_string();
    assert!(err.contains("checksum"), "{err}");
    let err = FaceModel::load(&write("photo.mtm", b"\x89PNG\r\n\x1a\n...."))
        .unwrap_err()
        .to_string();
    assert!(err.contains("not a miketalk model"), "{err}");
    let mut future = bytes.clone();
    future[8..12].copy_from_slice(&99u32.to_le_bytes());
    let err = FaceModel::load(&write("future.mtm", &future))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("version 99") && err.contains("rebuild"),
        "{err}"
    );
    let err = FaceModel::load(&dir.path().join("absent.mtm"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("can't read"), "{err}");
}

#[test]
fn bad_manifests_are_refused_before_any_flow() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = dir.path().join("manifest.toml");
    std::fs::write(
        &manifest,
        "name = \"x\"\n[[viseme]]\nname = \"a\"\nimage = \"a.png\"\nphonemes = [\"sil\"]\n",
    )
    .unwrap();
    let err = model::build(&manifest, &|_, _| {}).unwrap_err().to_string();
    assert!(err.contains("at least two visemes"), "{err}");
    let mut recipe = Recipe::parse(model::placeholder::RECIPE, "recipe").unwrap();
    (recipe.width, recipe.height) = (64, 48);
    let manifest = recipe.draw_into(dir.path()).unwrap();
    std::fs::remove_file(dir.path().join("k.png")).unwrap();
    let err = model::build(&manifest, &|_, _| {}).unwrap_err().to_string();
    assert!(err.contains("k.png"), "{err}");
    image::RgbImage::new(10, 10)
        .save(dir.path().join("k.png"))
        .unwrap();
    let err = model::build(&manifest, &|_, _| {}).unwrap_err().to_string();
    assert!(err.contains("one size"), "{err}");
}
