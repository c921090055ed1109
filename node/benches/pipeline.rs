//! The per-frame pipeline's stages on a rendered `t07` frame of camera 4
//! with the truck in view, one intra-op thread, each stage alone:
//! letterbox, vehicle model, decoding + NMS, appearance + Deep SORT, tire
//! model (all confirmed vehicles' crops), masks, contact points, deck
//! mapping of the contact points; and phase 1 (all landmarks) for scale.
//!
//! `cargo bench -p deckwatch-node --bench pipeline` (needs the ONNX Runtime
//! library: `deploy/install-deps.sh`, or `DECKWATCH_ORT_LIB`).

use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

use deckwatch_node::deck::mapping::{DeckMapper, MapperParams};
use deckwatch_node::detect::onnx::{Runtime, YoloModel};
use deckwatch_node::detect::yolo::{DecodeParams, Task};
use deckwatch_node::image::{Region, Rgb};
use deckwatch_node::tires::contact::contact_point;
use deckwatch_node::track::appearance::{ColourHistogram, Embedder};
use deckwatch_node::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};
use deckwatch_sim::record::render_frame;
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn inputs(
    model: &mut YoloModel,
    emb: &mut ColourHistogram,
    img: &Rgb<'_>,
    params: &DecodeParams,
) -> Vec<TrackInput> {
    let dets = model
        .detect(img, Region::whole(img), params)
        .expect("vehicle model");
    let feats = emb.embed(img, &dets.iter().map(|d| d.bbox).collect::<Vec<_>>());
    TrackInput::from_detections(&dets, feats)
}

fn bench(c: &mut Criterion) {
    let lib = std::env::var_os("DECKWATCH_ORT_LIB").map_or_else(
        || repo().join(".deps/onnxruntime/libonnxruntime.so.1.31.1"),
        PathBuf::from,
    );
    let rt = Runtime::load(&lib).expect("ONNX Runtime (run deploy/install-deps.sh)");
    let mut vehicles =
        YoloModel::load(rt, &repo().join("models/vehicle-det.onnx"), Task::Detect, 1)
            .expect("vehicle model");
    let mut tires = YoloModel::load(rt, &repo().join("models/tire-seg.onnx"), Task::Segment, 1)
        .expect("tire model");
    let scen = Scenario::preset("t07").expect("t07");
    let motions = scen.motions();
    let rig = Rig::new(4, 1, DEFAULT_SWAY_DEG, 1280, 720).expect("camera 4");
    let look = Look::default();
    let mut r = Renderer::new(rig.model);
    let params = DecodeParams::default();
    let mut emb = ColourHistogram::default();
    // The frame where the vehicle model finds the largest vehicle, with the
    // tracker run over the frames before it.
    let frames: Vec<Vec<u8>> = (0..scen.frame_count())
        .map(|k| {
            render_frame(&mut r, &rig, &motions, &look, 1, k)
                .rgb
                .clone()
        })
        .collect();
    let mut best = (0usize, 0f32);
    for (k, rgb) in frames.iter().enumerate() {
        let img = Rgb::new(1280, 720, rgb).expect("frame");
        for d in vehicles
            .detect(&img, Region::whole(&img), &params)
            .expect("vehicle model")
        {
            if d.bbox.area() > best.1 {
                best = (k, d.bbox.area());
            }
        }
    }
    let k = best.0.max(3);
    let mut tracker = DeepSort::new(DeepSortParams::default());
    for rgb in &frames[k - 3..k] {
        let img = Rgb::new(1280, 720, rgb).expect("frame");
        let inp = inputs(&mut vehicles, &mut emb, &img, &params);
        tracker.update(&inp);
    }
    let img = Rgb::new(1280, 720, &frames[k]).expect("frame");
    // The mapping in the state the frames before this one left.
    let mut mapper = DeckMapper::new(
        &rig.camera_config(),
        Rgb::new(1280, 720, &frames[0]).expect("frame 0"),
        MapperParams::default(),
    )
    .expect("mapper");
    for rgb in &frames[..k] {
        mapper.process(Rgb::new(1280, 720, rgb).expect("frame"));
    }
    let mapping = mapper.clone().process(img);

    let mut g = c.benchmark_group(format!("pipeline t07 cam04 frame {k}"));
    g.sample_size(20);
    g.bench_function("preprocess (letterbox 320)", |b| {
        b.iter(|| {
            vehicles
                .prepare(&img, Region::whole(&img))
                .expect("letterbox")
        })
    });
    let lb = vehicles
        .prepare(&img, Region::whole(&img))
        .expect("letterbox");
    g.bench_function("vehicle model", |b| {
        b.iter(|| vehicles.infer().expect("run"))
    });
    let raw = vehicles.infer().expect("run");
    g.bench_function("decode + NMS", |b| {
        b.iter(|| vehicles.decode(&raw, &lb, &params).expect("decode"))
    });
    let inp = inputs(&mut vehicles, &mut emb, &img, &params);
    g.bench_function("appearance + Deep SORT", |b| {
        b.iter_batched(
            || tracker.clone(),
            |mut t| {
                let boxes: Vec<_> = inp.iter().map(|d| d.bbox).collect();
                let _ = emb.embed(&img, &boxes);
                t.update(&inp);
                t
            },
            BatchSize::SmallInput,
        )
    });
    tracker.update(&inp);
    let regions: Vec<Region> = tracker
        .tracks()
        .iter()
        .filter(|t| t.state == TrackState::Confirmed && t.time_since_update == 0)
        .filter_map(|t| Region::around(&t.bbox, 0.1, 1280, 720))
        .collect();
    assert!(!regions.is_empty(), "no confirmed vehicle in frame {k}");
    g.bench_function(format!("tire model ({} crops)", regions.len()), |b| {
        b.iter(|| {
            for &reg in &regions {
                tires.run(&img, reg, &params).expect("tire model");
            }
        })
    });
    let runs: Vec<_> = regions
        .iter()
        .map(|&reg| tires.run(&img, reg, &params).expect("tire model"))
        .collect();
    let n_tires: usize = runs.iter().map(|r| r.detections.len()).sum();
    g.bench_function(format!("masks ({n_tires} tires)"), |b| {
        b.iter(|| {
            for run in &runs {
                for d in &run.detections {
                    let _ = tires.mask(run, d, (1280, 720)).expect("mask");
                }
            }
        })
    });
    let masks: Vec<_> = runs
        .iter()
        .flat_map(|run| {
            run.detections
                .iter()
                .filter_map(|d| tires.mask(run, d, (1280, 720)).expect("mask"))
                .collect::<Vec<_>>()
        })
        .collect();
    g.bench_function("contact points", |b| {
        b.iter(|| {
            masks
                .iter()
                .filter_map(|m| contact_point(m, (1.0, 0.2)))
                .count()
        })
    });
    let points: Vec<_> = masks
        .iter()
        .filter_map(|m| contact_point(m, (1.0, 0.2)))
        .collect();
    g.bench_function("world points", |b| {
        b.iter(|| {
            points
                .iter()
                .filter_map(|p| {
                    let (u, v) = p.opencv();
                    mapping.map(f64::from(u), f64::from(v), [[1.0, 0.0], [0.0, 1.0]])
                })
                .count()
        })
    });
    g.bench_function(
        format!(
            "phase 1 mapping ({} landmarks)",
            rig.camera_config().landmarks.len()
        ),
        |b| {
            b.iter_batched(
                || mapper.clone(),
                |mut m| m.process(img).trusted.len(),
                BatchSize::SmallInput,
            )
        },
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
