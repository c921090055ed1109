//! Stage 1 per frame (what the node does on every frame, models or not) on
//! a 1280×720 frame of `t07` camera 4 with sway, in the state the frames
//! before it left (templates from frame 0): all of the camera's landmark
//! corners tracked and the deck mapping fitted, from the RGB frame as
//! captured; and the motion test, which runs while no vehicle is tracked.
//! Frame 36 has the truck in view, frame 150 an empty deck.
//!
//! `cargo bench -p deckwatch-node --bench mapping`

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

use deckwatch_node::deck::mapping::{DeckMapper, MapperParams};
use deckwatch_node::image::Rgb;
use deckwatch_node::motion::{MotionGate, MotionParams};
use deckwatch_sim::record::render_frame;
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

fn bench(c: &mut Criterion) {
    let scen = Scenario::preset("t07").expect("t07");
    let motions = scen.motions();
    let rig = Rig::new(4, 1, DEFAULT_SWAY_DEG, 1280, 720).expect("camera 4");
    let cfg = rig.camera_config();
    let mut r = Renderer::new(rig.model);
    let mut render = |k| {
        render_frame(&mut r, &rig, &motions, &Look::default(), 1, k)
            .rgb
            .clone()
    };
    let f0 = render(0);
    let first = Rgb::new(1280, 720, &f0).expect("frame 0");
    let mut mapper = DeckMapper::new(&cfg, first, MapperParams::default()).expect("mapper");
    let mut gate = MotionGate::new(MotionParams::default());
    let mut g = c.benchmark_group("stage 1 (t07 cam04, 1280x720)");
    g.sample_size(50);
    let mut done = 0;
    for k in [36, 150] {
        // The frames before this one, through each benchmarked state.
        for j in done..k {
            let rgb = render(j);
            let img = Rgb::new(1280, 720, &rgb).expect("frame");
            let mapping = mapper.process(img);
            gate.update(img.into(), &mapping);
        }
        done = k;
        let rgb = render(k);
        let img = Rgb::new(1280, 720, &rgb).expect("frame");
        g.bench_function(
            format!("frame {k}: {} landmarks + mapping", cfg.landmarks.len()),
            |b| {
                b.iter_batched(
                    || mapper.clone(),
                    |mut m| m.process(img).trusted.len(),
                    BatchSize::SmallInput,
                )
            },
        );
        let mapping = mapper.clone().process(img);
        g.bench_function(format!("frame {k}: motion test"), |b| {
            b.iter_batched(
                || gate.clone(),
                |mut gate| gate.update(img.into(), &mapping).moving,
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
