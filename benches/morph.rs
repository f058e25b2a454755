//! The image synthesis per frame with realistic flows: the placeholder face's visemes drawn
//! at 360×288 and 640×480, flows computed as `model build` computes them; the pairwise
//! morph and the blends of two and three. Also the flow of one viseme pair at 360×288.

use miketalk_core::tts::Speaker;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group};
use miketalk_core::festival::{Festival, Settings};
use miketalk_core::flow::Rect;
use miketalk_core::flow::{self, Plane, SparseFlow};
use miketalk_core::life::head::Pose;
use miketalk_core::life::warp::{HeadPose, HeadWarp, PlaneAt, SLACK, Warper};
use miketalk_core::lipsync::{self, Coarticulation, Frame, Lipsync};
use miketalk_core::model;
use miketalk_core::model::placeholder::{self, Recipe};
use miketalk_core::morph::{Fill, Morpher, Settings as MorphSettings};
use miketalk_core::render::Renderer;
use std::sync::Arc;

#[path = "common/say_text.rs"]
mod say_text;
use say_text::TEXT;

/// Three visemes of the placeholder face (closed lips, wide open, rounded) drawn at
/// `width`×`height`, and the flows between each two, as `model build` computes them and
/// with their splat weights prepared, as a morpher keeps them.
fn visemes(width: u32, height: u32) -> (Vec<image::RgbImage>, Vec<SparseFlow>) {
    let recipe = Recipe::parse(placeholder::RECIPE, "recipe").unwrap();
    let mouth = |name: &str| {
        recipe
            .visemes
            .iter()
            .find(|v| v.name == name)
            .unwrap()
            .mouth
    };
    let images: Vec<_> = ["p", "aa", "oo"]
        .iter()
        .map(|n| placeholder::draw(width, height, &mouth(n)))
        .collect();
    let settings = flow::Settings::visemes();
    let lumas: Vec<Plane> = images.iter().map(Plane::luma).collect();
    let active = model::active_region(&lumas);
    let mut flows: Vec<SparseFlow> = (0..9)
        .map(|k| {
            let (i, j) = (k / 3, k % 3);
            if i == j {
                SparseFlow::none(width as usize, height as usize)
            } else {
                model::viseme_flow(&lumas[i], &lumas[j], active, &settings)
            }
        })
        .collect();
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        let (mut a, mut b) = (flows[i * 3 + j].clone(), flows[j * 3 + i].clone());
        miketalk_core::morph::prepare(&mut a, &mut b, &Default::default());
        (flows[i * 3 + j], flows[j * 3 + i]) = (a, b);
    }
    (images, flows)
}

/// Per frame, single image synthesis walking through a transition as a video does: the
/// paper's pairwise morph, the blend of two (the same morph through the coarticulated
/// path) and the blend of three.
fn morph(c: &mut Criterion) {
    let mut group = c.benchmark_group("morph");
    group
        .sample_size(50)
        .measurement_time(Duration::from_secs(5));
    for (w, h) in [(360u32, 288u32), (640, 480)] {
        let (images, flows) = visemes(w, h);
        let raw: Vec<&[u8]> = images.iter().map(|i| i.as_raw().as_slice()).collect();
        let lookup = |i: usize, j: usize| -> &SparseFlow { &flows[i * 3 + j] };
        let mut morpher = Morpher::new(w as usize, h as usize);
        let mut out = vec![0u8; (w * h * 3) as usize];
        let size = format!("{w}x{h}");
        let mut alpha = 0.0f32;
        group.bench_function(BenchmarkId::new("pairwise", &size), |bench| {
            bench.iter(|| {
                alpha = (alpha + 0.0731) % 1.0;
                let a = alpha.max(0.01);
                morpher.morph(raw[0], raw[1], &flows[1], &flows[3], a, &mut out);
            });
        });
        group.bench_function(BenchmarkId::new("blend2", &size), |bench| {
            bench.iter(|| {
                alpha = (alpha + 0.0731) % 1.0;
                let a = alpha.max(0.01);
                morpher.blend(&raw[..2], &[1.0 - a, a], &lookup, &mut out);
            });
        });
        group.bench_function(BenchmarkId::new("blend3", &size), |bench| {
            bench.iter(|| {
                alpha = (alpha + 0.0731) % 1.0;
                let a = 0.1 + 0.5 * alpha;
                morpher.blend(&raw, &[1.0 - a - 0.2, a, 0.2], &lookup, &mut out);
            });
        });
    }
    group.finish();
}

fn flow_pair(c: &mut Criterion) {
    let (images, _) = visemes(360, 288);
    let (la, lb) = (Plane::luma(&images[0]), Plane::luma(&images[1]));
    let mut group = c.benchmark_group("flow");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("viseme_pair/360x288", |bench| {
        bench.iter(|| flow::compute(&la, &lb, &flow::Settings::visemes()));
    });
    group.finish();
}

/// A head pose drawn on a 360×288 I420 picture (franck's head region), a new pose each
/// time so that the whole moving area is drawn, as it is while the head moves.
fn head_warp(c: &mut Criterion) {
    let (w, h) = (360, 288);
    let head = Rect {
        x0: 95,
        y0: 20,
        x1: 290,
        y1: 282,
    };
    let warp = Arc::new(HeadWarp::new(head, w, h));
    let (cw, ch) = (w / 2, h / 2);
    let planes = [
        PlaneAt {
            offset: 0,
            stride: w,
            half: false,
        },
        PlaneAt {
            offset: w * h,
            stride: cw,
            half: true,
        },
        PlaneAt {
            offset: w * h + cw * ch,
            stride: cw,
            half: true,
        },
    ];
    let n = w * h + 2 * cw * ch;
    // A picture with detail everywhere, so that no texel is like its neighbours.
    let source: Vec<u8> = (0..n + SLACK)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let mut out = vec![0; n];
    let mut warper = Warper::new();
    let mut k = 0u32;
    let mut group = c.benchmark_group("head");
    group.bench_function("warp_i420/360x288", |bench| {
        bench.iter(|| {
            // Poses as the head takes them while speaking: a few pixels and degrees.
            k = k.wrapping_add(1);
            let t = k as f32 * 0.1;
            let pose = Pose {
                dx: 6.0 * t.sin(),
                dy: 3.0 * (1.3 * t).cos(),
                degrees: 2.0 * (0.7 * t).sin(),
            };
            let at = HeadPose {
                warp: Arc::clone(&warp),
                pose,
            };
            warper.planes(&at, &source, &planes, None, &mut out);
        });
    });
    group.finish();
}

criterion_group!(benches, morph, flow_pair, head_warp);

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

/// `MORPH_DUMP=file cargo bench --bench morph`: renders every frame of say's text (the
/// default coarticulation, or none with `MORPH_COARTICULATION=none`) into `file`, raw RGB
/// one after the other, timing the frames (wall time) by how many visemes they blend; with `MORPH_REF=earlier-file` also compares them with an
/// earlier dump (max and mean absolute difference, PSNR), to keep a faster morph honest.
fn dump(path: &str) {
    let m = placeholder_model();
    let coarticulation = match std::env::var("MORPH_COARTICULATION").as_deref() {
        Ok("none") => Coarticulation::None,
        Ok("dominance") => Coarticulation::Dominance,
        _ => Coarticulation::Trajectory,
    };
    let frames = say_frames(&m, coarticulation);
    // The mouth alone: the face's life (blinks, head) is not the morph's cost.
    let mut renderer = Renderer::new(&m, 25, miketalk_core::life::Life::STILL);
    let mut all = Vec::new();
    let mut cost = [(0usize, Duration::ZERO); 4];
    for f in &frames {
        let n = f
            .mix
            .map_or(2, |mix| mix.weights.iter().filter(|w| **w > 0.0).count());
        let t = Instant::now();
        let rgb = renderer.draw(f);
        cost[n].1 += t.elapsed();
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
    if let Ok(path) = std::env::var("MORPH_TEARING") {
        tear_report(&path);
        return;
    }
    if let Ok(path) = std::env::var("MORPH_DUMP") {
        dump(&path);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

/// Luma of an RGB image over `r`, and its squared 4-neighbour Laplacian summed there: the
/// high-frequency energy that torn patches and ragged edges add.
fn laplacian_energy(rgb: &[u8], w: usize, r: Rect) -> f64 {
    let luma = |x: usize, y: usize| {
        let p = &rgb[(y * w + x) * 3..];
        0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])
    };
    let mut sum = 0.0;
    for y in r.y0 + 1..r.y1 - 1 {
        for x in r.x0 + 1..r.x1 - 1 {
            let l = 4.0 * luma(x, y)
                - luma(x - 1, y)
                - luma(x + 1, y)
                - luma(x, y - 1)
                - luma(x, y + 1);
            sum += l * l;
        }
    }
    sum
}

/// One transition frame's tearing: its high-frequency energy over the mouth against the
/// endpoints' interpolated at α (1 is as sharp as the visemes themselves, more is what the
/// morph tore).
struct Tear {
    score: f64,
    pair: (usize, usize),
    alpha: f32,
}

/// `MORPH_TEARING=picture.png cargo bench --bench morph`: every frame (α = 1/12 … 11/12)
/// of every viseme pair of the default face morphed with `settings`; the tearing of each.
fn tearing(m: &model::FaceModel, settings: MorphSettings, mouth: Rect) -> Vec<Tear> {
    let (w, h) = (m.width as usize, m.height as usize);
    let n = m.visemes.len();
    let mut morpher = Morpher::with_settings(w, h, settings);
    let mut out = vec![0u8; w * h * 3];
    let energy: Vec<f64> = m
        .visemes
        .iter()
        .map(|v| laplacian_energy(v.image.as_raw(), w, mouth))
        .collect();
    let mut tears = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            for k in 1..12 {
                let alpha = k as f32 / 12.0;
                morph_pair(&mut morpher, m, (i, j), alpha, &mut out);
                let e = laplacian_energy(&out, w, mouth);
                let between = (1.0 - f64::from(alpha)) * energy[i] + f64::from(alpha) * energy[j];
                tears.push(Tear {
                    score: e / between.max(1.0),
                    pair: (i, j),
                    alpha,
                });
            }
        }
    }
    tears
}

/// `settings` with what `MORPH_TRY` changes (see `Settings::with`), to try settings on
/// the tearing without a rebuild.
fn tried(settings: MorphSettings) -> MorphSettings {
    match std::env::var("MORPH_TRY") {
        Ok(spec) => settings
            .with(&spec)
            .unwrap_or_else(|e| panic!("MORPH_TRY: {e}")),
        Err(_) => settings,
    }
}

/// The tearing of the default face's transitions before (the scanline hole filling of the
/// paper) and after (the current settings), the worst pairs of each, and a picture of the
/// worst frames of the worst pairs, before above after, into `path` (not to be committed:
/// clip pixels).
fn tear_report(path: &str) {
    let m = model::FaceModel::load(&model::default_path()).expect("the default face loads");
    let (w, h) = (m.width as usize, m.height as usize);
    let n = m.visemes.len();
    let mut mouth = Rect {
        x0: w,
        y0: h,
        x1: 0,
        y1: 0,
    };
    for i in 0..n {
        for j in 0..n {
            mouth = mouth.union(&m.flow(i, j).reach);
        }
    }
    let mouth = mouth.dilate(2, w, h);
    // The morph as it was: scanline filling, consistency weighed at 1.
    let before = MorphSettings {
        fill: Fill::Rows,
        consistency: 1.0,
        ..MorphSettings::default()
    };
    let after = tried(MorphSettings::default());
    let name = |(i, j): (usize, usize)| format!("{}→{}", m.visemes[i].name, m.visemes[j].name);
    let mut worst_pairs = Vec::new();
    for (label, settings) in [("before", before), ("after", after)] {
        let tears = tearing(&m, settings, mouth);
        let mean = tears.iter().map(|t| t.score).sum::<f64>() / tears.len() as f64;
        let over = tears.iter().filter(|t| t.score > 1.25).count();
        // Each pair's worst frame, the worst pairs first.
        let mut pairs: Vec<&Tear> = Vec::new();
        for t in &tears {
            match pairs.iter_mut().find(|p| p.pair == t.pair) {
                Some(p) if p.score < t.score => *p = t,
                Some(_) => {}
                None => pairs.push(t),
            }
        }
        pairs.sort_by(|a, b| b.score.total_cmp(&a.score));
        println!(
            "tearing {label}: {} frames of {} pairs, mean {mean:.3}, {over} frames over 1.25; worst: {}",
            tears.len(),
            pairs.len(),
            pairs[..5]
                .iter()
                .map(|t| format!("{} at α {:.2}: {:.2}", name(t.pair), t.alpha, t.score))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if label == "before" {
            worst_pairs = pairs[..4].iter().map(|t| (t.pair, t.alpha)).collect();
        }
    }
    // The picture: the mouth of each worst frame, before (top row) and after (bottom), at
    // twice the size.
    let (cw, ch) = (mouth.width(), mouth.height());
    let mut sheet = image::RgbImage::new((cw * 2 * worst_pairs.len()) as u32, (ch * 4) as u32);
    for (row, settings) in [before, after].into_iter().enumerate() {
        let mut morpher = Morpher::with_settings(w, h, settings);
        let mut out = vec![0u8; w * h * 3];
        for (col, &((i, j), alpha)) in worst_pairs.iter().enumerate() {
            morph_pair(&mut morpher, &m, (i, j), alpha, &mut out);
            for y in 0..ch * 2 {
                for x in 0..cw * 2 {
                    let s = ((mouth.y0 + y / 2) * w + mouth.x0 + x / 2) * 3;
                    let px = image::Rgb([out[s], out[s + 1], out[s + 2]]);
                    sheet.put_pixel((col * cw * 2 + x) as u32, (row * ch * 2 + y) as u32, px);
                }
            }
        }
    }
    sheet.save(path).expect("writing the picture");
    println!(
        "{path}: {}, before (top) and after",
        worst_pairs
            .iter()
            .map(|(p, a)| format!("{} at α {a:.2}", name(*p)))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// The model's transition from viseme `i` to viseme `j` at `alpha`, into `out`.
fn morph_pair(
    morpher: &mut Morpher,
    m: &model::FaceModel,
    (i, j): (usize, usize),
    alpha: f32,
    out: &mut [u8],
) {
    let (a, b) = (&m.visemes[i].image, &m.visemes[j].image);
    morpher.morph(
        a.as_raw(),
        b.as_raw(),
        m.flow(i, j),
        m.flow(j, i),
        alpha,
        out,
    );
}
