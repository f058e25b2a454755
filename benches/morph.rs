//! The morph, single-threaded, per frame, with realistic flows: the placeholder face's
//! closed-lips and wide-open visemes drawn at 640×480 and 1280×720, flows computed as
//! `model build` computes them. Also the flow of one viseme pair at 360×288.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use gstmiketalk::flow::{self, Plane};
use gstmiketalk::model;
use gstmiketalk::model::placeholder::{self, Recipe};
use gstmiketalk::morph::Morpher;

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
criterion_main!(benches);
