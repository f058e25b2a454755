//! The morph, single-threaded, per frame, with realistic flows: the placeholder face's
//! closed-lips and wide-open visemes drawn at 640×480 and 1280×720, flows computed as
//! `model build` computes them. Also the flow of one viseme pair at 360×288.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group};
use gstmiketalk::festival::{Festival, Settings};
use gstmiketalk::flow::{self, Plane};
use gstmiketalk::lipsync::{self, Coarticulation, Frame, Lipsync};
use gstmiketalk::model;
use gstmiketalk::model::placeholder::{self, Recipe};
use gstmiketalk::morph::Morpher;
use gstmiketalk::render::Renderer;

#[path = "common/say_text.rs"]
mod say_text;
use say_text::TEXT;

fn pair(width: u32, height: u32) -> (image::RgbImage, image::RgbImage) {
    let recipe = Recipe::parse(placeholder::RECIPE, "recipe").unwrap();
    let mouth = |name: &str| {
        recipe
            .visemes
            .iter()
            .find(|v| v.name == name)
            .unwrap()
            .mouth
    };
    (
        placeholder::draw(width, height, &mouth("p")),
        placeholder::draw(width, height, &mouth("aa")),
    )
}

fn morph(c: &mut Criterion) {
    let mut group = c.benchmark_group("morph");
    group
        .sample_size(50)
        .measurement_time(Duration::from_secs(5));
    for (w, h) in [(640u32, 480u32), (1280, 720)] {
        let (a, b) = pair(w, h);
        let settings = flow::Settings::visemes();
        let (la, lb) = (Plane::luma(&a), Plane::luma(&b));
        let active = model::active_region(&[la.clone(), lb.clone()]);
        let mut c0 = model::viseme_flow(&la, &lb, active, &settings);
        let mut c1 = model::viseme_flow(&lb, &la, active, &settings);
        gstmiketalk::morph::prepare(&mut c0, &mut c1, &Default::default());
        let mut morpher = Morpher::new(w as usize, h as usize);
        let mut out = vec![0u8; (w * h * 3) as usize];
        let mut alpha = 0.0f32;
        group.bench_function(BenchmarkId::new("frame", format!("{w}x{h}")), |bench| {
            bench.iter(|| {
                // Walk through the transition, as a video does.
                alpha = (alpha + 0.0731) % 1.0;
                morpher.morph(a.as_raw(), b.as_raw(), &c0, &c1, alpha.max(0.01), &mut out);
            });
        });
    }
    group.finish();
}

fn flow_pair(c: &mut Criterion) {
    let (a, b) = pair(360, 288);
    let (la, lb) = (Plane::luma(&a), Plane::luma(&b));
    let mut group = c.benchmark_group("flow");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("viseme_pair/360x288", |bench| {
        bench.iter(|| flow::compute(&la, &lb, &flow::Settings::visemes()));
    });
    group.finish();
}

criterion_group!(benches, morph, flow_pair);

/// The placeholder model at 360×288, built once and kept under target/ (building it takes
/// most of a minute).
fn placeholder_model() -> model::FaceModel {
    let path = std::path::Path::new("target/morph-bench-placeholder.mtm");
    if let Ok(m) = model::FaceModel::load(path) {
        return m;
    }
    let dir = tempfile::tempdir().expect("a temporary folder");
    let recipe = Recipe::parse(placeholder::RECIPE, "recipe").expect("the recipe");
    let manifest = recipe.draw_into(dir.path()).expect("drawing");
    let m = model::build(&manifest, &|_, _| {}).expect("building the model");
    m.save(path).expect("saving the model");
    m
}

/// Every frame of say's text, coarticulated or not.
fn say_frames(m: &model::FaceModel, coarticulation: Coarticulation) -> Vec<Frame> {
    let mut festival = Festival::start(Settings::default()).expect("Festival");
    let utterances: Vec<_> = festival
        .speak(TEXT)
        .map(|u| u.expect("Festival speaks"))
        .collect();
    let sync = Lipsync::new(25, m.silence()).coarticulated(coarticulation);
    lipsync::frames_of(sync, &utterances, &|p| m.visemes_for(p))
}

/// CPU time of this thread: with two cores shared, wall time says more of the others.
fn thread_time() -> Duration {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec for the call to fill.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
}

/// `MORPH_DUMP=file cargo bench --bench morph`: renders every frame of say's text (the
/// default coarticulation, or none with `MORPH_COARTICULATION=none`) into `file`, raw RGB one after the other, timing the frames (CPU time) by
/// how many visemes they blend; with `MORPH_REF=earlier-file` also compares them with an
/// earlier dump (max and mean absolute difference, PSNR), to keep a faster morph honest.
fn dump(path: &str) {
    let m = placeholder_model();
    if std::env::var("MORPH_STATS").is_ok() {
        stats(&m);
    }
    let coarticulation = match std::env::var("MORPH_COARTICULATION").as_deref() {
        Ok("none") => Coarticulation::None,
        _ => Coarticulation::Dominance,
    };
    let frames = say_frames(&m, coarticulation);
    let mut renderer = Renderer::new(&m);
    let mut all = Vec::new();
    let mut cost = [(0usize, Duration::ZERO); 4];
    for f in &frames {
        let n = f
            .mix
            .map_or(2, |mix| mix.weights.iter().filter(|w| **w > 0.0).count());
        let t = thread_time();
        let rgb = renderer.draw(f);
        cost[n].1 += thread_time() - t;
        cost[n].0 += 1;
        all.extend_from_slice(rgb);
    }
    for (n, (count, time)) in cost.iter().enumerate().skip(1) {
        if *count > 0 {
            println!(
                "{n} visemes: {count} frames, {:.3} ms a frame",
                time.as_secs_f64() * 1e3 / *count as f64
            );
        }
    }
    let total: Duration = cost.iter().map(|c| c.1).sum();
    println!(
        "{} frames, {:.3} ms a frame",
        frames.len(),
        total.as_secs_f64() * 1e3 / frames.len() as f64
    );
    std::fs::write(path, &all).expect("writing the frames");
    if let Ok(reference) = std::env::var("MORPH_REF") {
        let old = std::fs::read(&reference).expect("reading the earlier frames");
        assert_eq!(old.len(), all.len(), "the earlier dump has other frames");
        let (mut max, mut sum, mut sq) = (0u8, 0u64, 0f64);
        for (a, b) in old.iter().zip(&all) {
            let d = a.abs_diff(*b);
            max = max.max(d);
            sum += u64::from(d);
            sq += f64::from(d) * f64::from(d);
        }
        let n = all.len() as f64;
        let mse = sq / n;
        println!(
            "against {reference}: max |diff| {max}, mean {:.4}, PSNR {:.1} dB",
            sum as f64 / n,
            10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
        );
    }
}

fn main() {
    if let Ok(path) = std::env::var("MORPH_DUMP") {
        dump(&path);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
#[allow(dead_code)]
fn stats(m: &model::FaceModel) {
    let n = m.visemes.len();
    for i in 0..n {
        for j in 0..n {
            let f = m.flow(i, j);
            let moving =
                f.u.iter()
                    .zip(&f.v)
                    .filter(|(u, v)| **u != 0.0 || **v != 0.0)
                    .count();
            eprintln!(
                "{i}->{j}: rect {}x{} reach {}x{} moving {moving}",
                f.rect.width(),
                f.rect.height(),
                f.reach.width(),
                f.reach.height()
            );
        }
    }
}
