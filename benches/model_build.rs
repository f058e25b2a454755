//! Building the placeholder model (16 visemes, 240 flows, all cores) at 360×288 and at
//! 640×480: wall time, size on disk, and load time. A bench binary rather than criterion:
//! one build takes tens of seconds, so it is timed once per size.

use std::time::Instant;

use miketalk::model::{self, FaceModel, placeholder::Recipe};

fn main() {
    // `cargo bench` passes --bench; any other argument filters nothing here.
    for (w, h) in [(360u32, 288u32), (640, 480)] {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let mut recipe =
            Recipe::parse(model::placeholder::RECIPE, "recipe").expect("the shipped recipe");
        (recipe.width, recipe.height) = (w, h);
        let manifest = recipe.draw_into(dir.path()).expect("drawing the visemes");
        let started = Instant::now();
        let built = model::build(&manifest, &|_, _| {}).expect("building");
        let build_s = started.elapsed().as_secs_f64();
        let path = dir.path().join("model.mtm");
        let bytes = built.save(&path).expect("saving");
        let started = Instant::now();
        let loaded = FaceModel::load(&path).expect("loading");
        let load_ms = started.elapsed().as_secs_f64() * 1e3;
        assert_eq!(loaded.visemes.len(), 16);
        println!(
            "model_build/{w}x{h}: built in {build_s:.1} s on {} threads, {:.1} MB on disk, loaded in {load_ms:.0} ms",
            rayon::current_num_threads(),
            bytes as f64 / 1e6
        );
    }
}
