//! The real-time factor of `say` to MP4: seconds of talking face written per wall-clock
//! second, Festival, morphing and encoding included, for a text of about a minute at the
//! default model's size (the placeholder at 360×288), and the time from the start to the
//! first frame reaching the file sink. A bench binary: the best of two runs of each, with
//! the mp4 template (trajectories, the default; dominance functions; no coarticulation) and, for the ratio, the earlier one
//! that let x264 encode RGB as 4:4:4, through the appsrc elements, without coarticulation;
//! and, once `scripts/build-franck.sh` has built it, with the real face by default.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use gstreamer::prelude::*;
use miketalk::pipeline::{Pipeline, template};
use miketalk_core::festival::{Festival, Settings};
use miketalk_core::model::{self, placeholder::Recipe};

#[path = "common/say_text.rs"]
mod say_text;
use say_text::TEXT;

/// The mp4 template before it asked for 4:2:0 High and faststart.
const RGB_444: &str = "appsrc name=video ! queue ! videoconvert ! x264enc speed-preset=ultrafast bframes=0 pass=qual quantizer=21 ! h264parse ! queue ! mp4mux name=mux ! filesink location={output}
appsrc name=audio ! queue ! audioconvert ! audioresample ! avenc_aac ! aacparse ! queue ! mux.";

fn main() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let recipe = Recipe::parse(model::placeholder::RECIPE, "recipe").expect("the recipe");
    let manifest = recipe.draw_into(dir.path()).expect("drawing");
    let model = Arc::new(model::build(&manifest, &|_, _| {}).expect("building the model"));
    // Interleaved, the best of two each: the first run also pays GStreamer's start-up.
    let mp4 = template::load("mp4").expect("mp4");
    let franck = model::models_dir().join(model::FRANCK);
    let franck = franck
        .is_file()
        .then(|| Arc::new(model::FaceModel::load(&franck).expect("loading the real face")));
    let (mut now, mut still, mut pairwise, mut before) = (0f64, 0f64, 0f64, 0f64);
    let (mut real, mut dominance) = (0f64, 0f64);
    for _ in 0..2 {
        if let Some(franck) = &franck {
            real = real.max(say(
                franck,
                &mp4,
                dir.path(),
                "mp4, franck",
                "trajectory",
                true,
            ));
        }
        now = now.max(say(&model, &mp4, dir.path(), "mp4", "trajectory", true));
        dominance = dominance.max(say(
            &model,
            &mp4,
            dir.path(),
            "mp4, dominance",
            "dominance",
            true,
        ));
        still = still.max(say(
            &model,
            &mp4,
            dir.path(),
            "mp4, no blinks or head motion",
            "trajectory",
            false,
        ));
        pairwise = pairwise.max(say(
            &model,
            &mp4,
            dir.path(),
            "mp4, no coarticulation",
            "none",
            true,
        ));
        before = before.max(say(
            &model,
            RGB_444,
            dir.path(),
            "mp4, RGB as 4:4:4",
            "none",
            true,
        ));
    }
    println!(
        "say/mp4: {:.2}x the speed of the 4:4:4 template without coarticulation (without coarticulation itself: {:.2}x); coarticulation at {:.2}x the speed without",
        now / before,
        pairwise / before,
        now / pairwise
    );
    println!(
        "say/mp4: trajectories (the default) at {:.2}x the speed of dominance functions",
        now / dominance
    );
    println!(
        "say/mp4: blinks and head motion at {:.2}x the speed of a still face",
        now / still
    );
    match franck {
        Some(_) => println!(
            "say/mp4: the real face at {:.2}x the placeholder's speed",
            real / now
        ),
        None => println!("say/mp4: the real face is not built (scripts/build-franck.sh): left out"),
    }
}

/// Writes the text through `template` with `coarticulation`, blinking and moving the head
/// if `alive`; the real-time factor.
fn say(
    model: &Arc<model::FaceModel>,
    template: &str,
    dir: &std::path::Path,
    label: &str,
    coarticulation: &str,
    alive: bool,
) -> f64 {
    let out = dir.join("talk.mp4");
    let fps: u32 = 25;

    let started = Instant::now();
    let festival = Festival::start(Settings::default()).expect("Festival");
    let mut values = BTreeMap::new();
    values.insert("output", out.display().to_string());
    let description =
        template::render(&template.replace("filesink", "filesink name=sink"), &values)
            .expect("rendering the template");
    let pipeline = Pipeline::new(&description).expect("the pipeline");
    let first = Arc::new(Mutex::new(None));
    {
        let first = Arc::clone(&first);
        let pad = pipeline
            .element("sink")
            .expect("the file sink")
            .static_pad("sink")
            .expect("its pad");
        pad.add_probe(gstreamer::PadProbeType::BUFFER, move |_, _| {
            first.lock().unwrap().get_or_insert_with(Instant::now);
            gstreamer::PadProbeReturn::Ok
        });
    }
    let source = pipeline.source();
    source.set_property("text", TEXT);
    source.set_property("fps", fps);
    source.set_property_from_str("coarticulation", coarticulation);
    if !alive {
        source.set_property("blinks", false);
        source.set_property("head-motion", 0.0f64);
    }
    source.provide(Arc::clone(model), festival);
    let summary = pipeline.run(&|_, _| {}).expect("the pipeline runs");
    let wall = started.elapsed().as_secs_f64();
    let seconds = summary.frames as f64 / f64::from(fps);
    let first = first
        .lock()
        .unwrap()
        .map(|t| (t - started).as_secs_f64() * 1e3)
        .unwrap_or(f64::NAN);
    println!(
        "say/{label}/360x288: {seconds:.1} s of video in {wall:.2} s: {:.1}x real time; first frame written after {first:.0} ms ({} frames, {} bytes)",
        seconds / wall,
        summary.frames,
        std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0)
    );
    seconds / wall
}
