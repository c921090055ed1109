//! Rendering speed: one 1280×720 frame of `t07` with the truck in view of
//! camera 4 (frame 40: the truck passes the camera), on one core, with a
//! global and with a 20 ms rolling shutter; and the H.264 encoding of that
//! frame.
//!
//! `cargo bench -p deckwatch-sim --bench render`

use criterion::{criterion_group, criterion_main, Criterion};
use openh264::formats::{RgbSliceU8, YUVBuffer};

use deckwatch_sim::record::{encoder, render_frame};
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

fn bench(c: &mut Criterion) {
    let scenario = Scenario::preset("t07").expect("t07 exists");
    let motions = scenario.motions();
    let rig = Rig::new(4, 1, DEFAULT_SWAY_DEG, 1280, 720).expect("camera 4 exists");
    let look = Look::default();
    let mut renderer = Renderer::new(rig.model);
    let mut k = 0;
    c.bench_function("render t07 cam04 frame 40 (1280x720)", |b| {
        b.iter(|| {
            k += 1;
            render_frame(&mut renderer, &rig, &motions, &look, 1, 40 + k % 2).rgb[0]
        })
    });
    let rolling = rig
        .clone()
        .with_sensor(deckwatch_proto::Sensor::rolling(20.0));
    c.bench_function(
        "render t07 cam04 frame 40 (1280x720), 20 ms rolling shutter",
        |b| {
            b.iter(|| {
                k += 1;
                render_frame(&mut renderer, &rolling, &motions, &look, 1, 40 + k % 2).rgb[0]
            })
        },
    );
    let rgb = render_frame(&mut renderer, &rig, &motions, &look, 1, 40)
        .rgb
        .clone();
    let mut enc = encoder(8_000_000).expect("encoder");
    let mut yuv = YUVBuffer::new(1280, 720);
    c.bench_function("encode one 1280x720 frame (H.264)", |b| {
        b.iter(|| {
            yuv.read_rgb8(RgbSliceU8::new(&rgb, (1280, 720)));
            enc.encode(&yuv)
                .map(|bits| bits.to_vec().len())
                .unwrap_or(0)
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
