//! Festival front-end benchmarks: starting the process with its voice, and synthesizing
//! one 10-word sentence on a warm process (phones, words and audio read back).

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use miketalk_core::festival::{Festival, Settings};

const SENTENCE: &str = "The quick brown fox jumps over the lazy sleeping dog.";

fn startup(c: &mut Criterion) {
    let mut group = c.benchmark_group("festival");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("startup", |b| {
        b.iter(|| Festival::start(Settings::default()).expect("Festival starts"));
    });
    group.finish();
}

fn sentence(c: &mut Criterion) {
    for voice in ["kal_diphone", "cmu_us_slt_arctic_hts"] {
        let settings = Settings {
            voice: Some(voice.into()),
            ..Settings::default()
        };
        let mut festival = Festival::start(settings).expect("Festival starts");
        assert_eq!(festival.synthesize(SENTENCE).unwrap().words.len(), 10);
        let mut group = c.benchmark_group("festival");
        group
            .sample_size(20)
            .measurement_time(Duration::from_secs(10));
        group.bench_function(format!("sentence_10_words/{voice}"), |b| {
            b.iter(|| festival.synthesize(SENTENCE).expect("synthesis"));
        });
        group.finish();
    }
}

criterion_group!(benches, startup, sentence);
criterion_main!(benches);
