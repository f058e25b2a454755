//! The daemon's latency from a request (a 10-word sentence) to its first frame entering
//! the pipeline, over 15 requests a second apart, each interrupting the last; the live
//! stream goes to a fakesink at the default model's size. Also: late frames.

use std::sync::Arc;
use std::time::Duration;

use miketalk::pipeline::{Pipeline, template};
use miketalk_core::festival::{Festival, Settings};
use miketalk_core::model::{self, placeholder::Recipe};

fn main() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let recipe = Recipe::parse(model::placeholder::RECIPE, "recipe").expect("the recipe");
    let manifest = recipe.draw_into(dir.path()).expect("drawing");
    let model = Arc::new(model::build(&manifest, &|_, _| {}).expect("building the model"));
    let festival = Festival::start(Settings::default()).expect("Festival");
    let pipeline =
        Pipeline::new(&template::load("fakesink").expect("fakesink")).expect("the pipeline");
    let daemon =
        miketalk::daemon::Daemon::start(Box::new(festival), model, pipeline, Default::default());
    std::thread::sleep(Duration::from_millis(500));
    for _ in 0..15 {
        daemon
            .control
            .say(
                "The quick brown fox jumps over the lazy sleeping dog.",
                true,
            )
            .expect("accepted");
        std::thread::sleep(Duration::from_secs(1));
    }
    let median = daemon.control.median_latency().expect("latencies") * 1e3;
    let metrics = daemon.control.prometheus(None);
    let late = metrics
        .lines()
        .find(|l| l.starts_with("miketalk_late_frames_total"))
        .unwrap_or("")
        .to_owned();
    daemon.stop().expect("stopping");
    println!(
        "serve_latency: median {median:.0} ms from POST to the first frame entering the pipeline; {late}"
    );
}
