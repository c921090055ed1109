//! Phase 1 per frame on a Raspberry Pi's budget: tracking 8 landmarks and
//! solving the homography on a 1280×720 frame (`t07` camera 4, frame 36,
//! with sway), from templates taken in frame 0.
//!
//! `cargo bench -p deckwatch-node --bench mapping`

use criterion::{criterion_group, criterion_main, Criterion};

use deckwatch_node::deck::mapping::{DeckMapper, MapperParams};
use deckwatch_node::image::{rgb_to_gray, Gray};
use deckwatch_sim::record::render_frame;
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

fn bench(c: &mut Criterion) {
    let scen = Scenario::preset("t07").expect("t07");
    let motions = scen.motions();
    let rig = Rig::new(4, 1, DEFAULT_SWAY_DEG, 1280, 720).expect("camera 4");
    let mut cfg = rig.camera_config();
    // Eight landmarks spread over the view: corners of different bars.
    let step = (cfg.landmarks.len() / 8).max(1);
    cfg.landmarks = cfg
        .landmarks
        .iter()
        .step_by(step)
        .take(8)
        .cloned()
        .collect();
    let mut r = Renderer::new(rig.model);
    let (mut g0, mut g1) = (Vec::new(), Vec::new());
    rgb_to_gray(
        &render_frame(&mut r, &rig, &motions, &Look::default(), 1, 0).rgb,
        &mut g0,
    );
    rgb_to_gray(
        &render_frame(&mut r, &rig, &motions, &Look::default(), 1, 36).rgb,
        &mut g1,
    );
    let f0 = Gray::new(1280, 720, &g0).expect("frame 0");
    let f1 = Gray::new(1280, 720, &g1).expect("frame 36");
    let mapper = DeckMapper::new(&cfg, f0, MapperParams::default()).expect("mapper");
    c.bench_function("track 8 landmarks + homography (1280x720)", |b| {
        b.iter_batched(
            || mapper.clone(),
            |mut m| m.process(f1).trusted.len(),
            criterion::BatchSize::SmallInput,
        )
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50);
    targets = bench
}
criterion_main!(benches);
