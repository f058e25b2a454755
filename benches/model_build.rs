//! Building the default face, franck, from the FG-NET clip (extraction, then 240 flows on
//! all cores), and the placeholder model at 360×288 and at 640×480: wall time, size on
//! disk, and load time. A bench binary rather than criterion:
//! one build takes tens of seconds, so it is timed once per size.

use std::time::Instant;

use miketalk_core::model::{self, FaceModel, placeholder::Recipe};

fn timed_save_load(built: &FaceModel, dir: &std::path::Path) -> (u64, f64) {
    let path = dir.join("model.mtm");
    let bytes = built.save(&path).expect("saving");
    let started = Instant::now();
    let loaded = FaceModel::load(&path).expect("loading");
    assert_eq!(loaded.visemes.len(), built.visemes.len());
    (bytes, started.elapsed().as_secs_f64() * 1e3)
}

fn franck() {
    let clip = miketalk_core::paths::franck_clip();
    assert!(
        clip.is_file(),
        "{} is missing: run scripts/setup.sh",
        clip.display()
    );
    let list = model::extract::FrameList::load(std::path::Path::new("models/franck/frames.toml"))
        .expect("the frame list");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let started = Instant::now();
    let (manifest, reports) =
        model::extract::extract(&list, &clip, dir.path(), &|_, _| {}).expect("extracting");
    let extract_s = started.elapsed().as_secs_f64();
    let residuals: Vec<f32> = reports
        .iter()
        .filter(|r| r.frame != list.reference)
        .map(|r| r.residual)
        .collect();
    let mean = residuals.iter().sum::<f32>() / residuals.len() as f32;
    let worst = residuals.iter().copied().fold(0.0, f32::max);
    let grey = |f: fn(&model::extract::FrameReport) -> f32| {
        reports
            .iter()
            .filter(|r| r.frame != list.reference)
            .map(f)
            .sum::<f32>()
            / residuals.len() as f32
    };
    let started = Instant::now();
    let built = model::build(&manifest, &|_, _| {}).expect("building");
    let build_s = started.elapsed().as_secs_f64();
    let (bytes, load_ms) = timed_save_load(&built, dir.path());
    println!(
        "model_build/franck: extracted in {extract_s:.1} s (residual {mean:.2} px mean, {worst:.2} px worst; grey RMS {:.1} → {:.1}), built in {build_s:.1} s, {:.1} MB on disk, loaded in {load_ms:.0} ms",
        grey(|r| r.rms_before),
        grey(|r| r.rms_after),
        bytes as f64 / 1e6
    );
}

fn main() {
    // `cargo bench` passes --bench; any other argument filters nothing here.
    franck();
    for (w, h) in [(360u32, 288u32), (640, 480)] {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let mut recipe =
            Recipe::parse(model::placeholder::RECIPE, "recipe").expect("the shipped recipe");
        (recipe.width, recipe.height) = (w, h);
        let manifest = recipe.draw_into(dir.path()).expect("drawing the visemes");
        let started = Instant::now();
        let built = model::build(&manifest, &|_, _| {}).expect("building");
        let build_s = started.elapsed().as_secs_f64();
        let (bytes, load_ms) = timed_save_load(&built, dir.path());
        println!(
            "model_build/{w}x{h}: built in {build_s:.1} s on {} threads, {:.1} MB on disk, loaded in {load_ms:.0} ms",
            rayon::current_num_threads(),
            bytes as f64 / 1e6
        );
    }
}
