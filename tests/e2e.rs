//! End to end on loopback: a Table 5.1 scenario rendered on some cameras,
//! each replayed at full speed by its own real `deckwatch-node` process,
//! over real Zenoh, into a real `deckwatch-aggregator`; the fused output
//! scored against the truth, and the aggregator's fused Zenoh outputs
//! received by a subscriber here.
//!
//! In CI: `t07` on cameras 4 (N) and 6 (S), which look at the same stretch
//! of deck from the two shoulders — the chain works and its outputs agree;
//! and the accuracy bars on those two, on all 16 cameras of `t07` under a
//! rolling shutter of 20 ms readout, and on
//! `t09` (two trucks passing) on the two camera pairs at the middle of the
//! bridge (X = 42 and 58 m). On demand (`--ignored`, minutes): `t13` (a
//! lane change), whose bars are not met yet.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use deckwatch_aggregator::parquet::read_fused_parquet;
use deckwatch_aggregator::score::{score, ScoreParams};
use deckwatch_e2e::{tail, Rig};
use deckwatch_proto::fused::read_fused;
use deckwatch_proto::message::{
    fused_tires_key, fused_vehicles_key, FusedTiresMessage, PassageMessage,
};
use deckwatch_proto::truth::read_truth;
use deckwatch_proto::Sensor;
use deckwatch_testkit::{run_ok, workspace_binary, zenoh_loopback, Link};

/// Renders, replays and aggregates; returns what came out.
fn run_t07_cameras_4_and_6() -> Outcome {
    run_chain("t07", &[4, 6], None)
}

/// `scenario` on `cameras` through the chain; the score's coverage counts
/// the truth frames with the vehicle wholly in `covered_x`.
fn run_chain(scenario: &str, cameras: &[u32], covered_x: Option<(f64, f64)>) -> Outcome {
    run_chain_with(scenario, cameras, covered_x, Sensor::GLOBAL)
}

/// [`run_chain`] with every camera's row timing `sensor`.
fn run_chain_with(
    scenario: &str,
    cameras: &[u32],
    covered_x: Option<(f64, f64)>,
    sensor: Sensor,
) -> Outcome {
    let aggregator = workspace_binary("deckwatch-aggregator");
    let rig = Rig::render_with(scenario, cameras, sensor);
    let (dir, out, bridge) = (&rig.dir, &rig.render, &rig.bridge);
    let agg_out = dir.path().join("agg");
    let agg_cfg = rig.aggregator_config("aggregator", &agg_out);
    // A subscriber to the aggregator's fused outputs, as a digital twin
    // would be: it connects to the aggregator like the nodes.
    let sub_cfg = {
        let mut c = zenoh::Config::default();
        for (key, value) in zenoh_loopback(Link::Connect, rig.port) {
            c.insert_json5(key, &value).unwrap();
        }
        c
    };
    use zenoh::Wait;
    let session = zenoh::open(sub_cfg).wait().unwrap();
    let fused_tires = session
        .declare_subscriber(fused_tires_key(bridge))
        .wait()
        .unwrap();
    let fused_vehicles = session
        .declare_subscriber(fused_vehicles_key(bridge))
        .wait()
        .unwrap();
    run_ok(Command::new(&aggregator).arg("check-config").arg(&agg_cfg));
    let agg_log = dir.path().join("aggregator.log");
    let mut agg = rig.spawn_aggregator(&agg_cfg, &agg_log);
    let node_logs: Vec<(String, PathBuf)> = rig
        .cameras
        .iter()
        .map(|c| (c.clone(), dir.path().join(format!("node-{c}.log"))))
        .collect();
    let mut nodes: Vec<_> = (0..rig.cameras.len())
        .map(|i| rig.spawn_node(i, &node_logs[i].1))
        .collect();
    for (n, (camera, log)) in nodes.iter_mut().zip(&node_logs) {
        let status = n.wait_exit(Duration::from_secs(600));
        assert!(
            status.success(),
            "node {camera} failed ({status}); the end of {}:\n{}",
            log.display(),
            tail(log, 20)
        );
    }
    // Let the last messages arrive, then stop the aggregator: it writes
    // what it holds.
    std::thread::sleep(Duration::from_millis(1500));
    agg.terminate();
    let st = agg.wait_exit(Duration::from_secs(30));
    let log = std::fs::read_to_string(&agg_log).unwrap();
    assert!(st.success(), "aggregator: {st}\n{log}");

    let truth = read_truth(&out.join("truth.csv")).unwrap();
    let fused = read_fused(&agg_out.join("tires.csv")).unwrap();
    // The aggregator recorded what it received (kept for diagnosis with
    // DECKWATCH_E2E_KEEP, `agg/messages.jsonl`); merged again offline, the
    // same points.
    let offline = dir.path().join("agg-offline");
    let offline_cfg = rig.aggregator_config("aggregator-offline", &offline);
    run_ok(
        Command::new(&aggregator)
            .args(["merge", "--config"])
            .arg(&offline_cfg)
            .arg("--messages")
            .arg(agg_out.join("messages.jsonl")),
    );
    assert_eq!(
        std::fs::read_to_string(offline.join("tires.csv")).unwrap(),
        std::fs::read_to_string(agg_out.join("tires.csv")).unwrap(),
        "the offline merge of the recorded messages"
    );
    let passages = std::fs::read_to_string(agg_out.join("passages.csv")).unwrap();
    let published = Published {
        tires: fused_tires
            .drain()
            .map(|s| {
                FusedTiresMessage::decode(s.key_expr().as_str(), &s.payload().to_bytes()).unwrap()
            })
            .collect(),
        vehicles: fused_vehicles
            .drain()
            .map(|s| {
                PassageMessage::decode(s.key_expr().as_str(), &s.payload().to_bytes()).unwrap()
            })
            .collect(),
    };
    drop((fused_tires, fused_vehicles));
    session.close().wait().unwrap();
    // Every passage's own files hold what tires.csv holds for it.
    for m in &published.vehicles {
        let stem = agg_out
            .join("passages")
            .join(format!("vehicle-{}", m.vehicle));
        let own = read_fused_parquet(&stem.with_extension("parquet")).unwrap();
        let mine: Vec<_> = fused.iter().filter(|r| r.vehicle == m.vehicle).collect();
        assert_eq!(own.len(), mine.len(), "vehicle {}: points", m.vehicle);
        // tires.csv has micrometres; the Parquet file every bit.
        for (a, b) in own.iter().zip(&mine) {
            let same = (a.time_ns, a.axle, a.side, &a.class)
                == (b.time_ns, b.axle, b.side, &b.class)
                && [
                    a.x - b.x,
                    a.y - b.y,
                    a.sigma_x - b.sigma_x,
                    a.sigma_y - b.sigma_y,
                ]
                .iter()
                .all(|d| d.abs() <= 6e-7);
            assert!(
                same,
                "vehicle {}: parquet {a:?}, tires.csv {b:?}",
                m.vehicle
            );
        }
        let twelve = agg_out
            .join("passages")
            .join(format!("vehicle-{}-12.csv", m.vehicle));
        assert_eq!(twelve.is_file(), m.axles == 3, "{}", twelve.display());
    }
    let s = score(
        &truth,
        &fused,
        &ScoreParams {
            covered_x,
            ..ScoreParams::default()
        },
    );
    eprintln!("{}\n{passages}", s.table());
    if std::env::var_os("DECKWATCH_E2E_KEEP").is_some() {
        // Diagnostic: keep the streams, configs and outputs.
        eprintln!("kept {}", rig.dir.keep().display());
    }
    Outcome {
        fused: fused.len(),
        passages: passages.lines().count() - 1,
        published,
        score: s,
        log,
    }
}

struct Published {
    tires: Vec<FusedTiresMessage>,
    vehicles: Vec<PassageMessage>,
}

struct Outcome {
    fused: usize,
    passages: usize,
    published: Published,
    score: deckwatch_aggregator::score::Score,
    log: String,
}

/// The chain works: every process exits cleanly, the aggregator's messages
/// were all decoded and none was late, its passages are in `tires.csv`
/// and were published on `fused/tires` and `fused/vehicles` (the same
/// points), and the truck is among them.
#[test]
fn t07_cameras_4_and_6_reach_the_aggregator_and_are_written() {
    let o = run_t07_cameras_4_and_6();
    let done = o
        .log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["message"] == "done")
        .expect("the aggregator's done line");
    // 176 frames from each camera, every one believed, none late.
    assert_eq!(done["messages"], 352, "{}", o.log);
    assert_eq!(done["refused"], 0);
    assert_eq!(done["late"], 0);
    assert!(
        o.fused > 100 && o.passages >= 1,
        "{} points, {} passages",
        o.fused,
        o.passages
    );
    assert_eq!(o.score.truth_vehicles, 1);
    assert!(o.score.scored_frames > 50, "{}", o.score.table());
    let p = &o.published;
    assert_eq!(p.vehicles.len(), o.passages, "one passage record each");
    let points: usize = p.tires.iter().map(|m| m.points.len()).sum();
    assert_eq!(points, o.fused, "the published points are the written ones");
    let truck = p
        .vehicles
        .iter()
        .max_by_key(|m| m.points)
        .expect("a passage");
    assert_eq!(truck.direction, "E", "{truck:?}");
    assert!(
        (truck.speed_m_s - 80.0 / 3.6).abs() < 1.0,
        "80 km/h: {truck:?}"
    );
    assert_eq!(truck.cameras, ["cam04", "cam06"]);
}

/// The end-to-end bars: exactly the right number of vehicles, no
/// identity switch, coverage ≥ 98 % of the frames with a truck wholly on
/// the covered deck, per-frame maximum tire error ≤ 10 cm max and ≤ 5 cm
/// p95.
fn assert_bars(o: &Outcome, vehicles: usize) {
    let s = &o.score;
    let t = s.table();
    assert_eq!(s.truth_vehicles, vehicles, "{t}");
    assert_eq!(s.output_vehicles, vehicles, "one vehicle per truck\n{t}");
    assert_eq!(s.identity_switches, 0, "{t}");
    assert!(s.coverage >= 0.98, "coverage\n{t}");
    assert!(s.max_m <= 0.10 && s.p95_m <= 0.05, "errors\n{t}");
}

/// Met since the nodes snap each tire mask to the image's edge (p50 2.3,
/// p95 2.5, max 2.5 cm): about a minute on two cores.
#[test]
fn t07_cameras_4_and_6_meet_the_end_to_end_bars() {
    // The pair at X = 26 m sees whole trucks on X 26–70 m; coverage of the
    // whole run (a third of it) would fail whatever the merge did.
    assert_bars(&run_chain("t07", &[4, 6], Some((26.0, 70.0))), 1);
}

/// Under the rolling shutter of a Pi camera (20 ms readout), every tire
/// point at its own row's time: about 3 minutes on two cores.
#[test]
fn t07_on_all_16_cameras_under_a_rolling_shutter_meets_the_end_to_end_bars() {
    let all: Vec<u32> = (0..16).collect();
    let rolling = Sensor::rolling(20.0);
    assert_bars(&run_chain_with("t07", &all, Some((0.0, 122.0)), rolling), 1);
}

/// The two pairs at X = 42 and 58 m look east over about X 45–90 m; the
/// trucks pass each other there. Met since the nodes leave out the mask
/// columns without an image edge and the tires cut by the frame, and the
/// aggregator sends a track's stray tires to the vehicle they are on, and
/// leave out contacts hidden by another tire (p50 1.5, p95 2.8, max 4.8
/// cm): about 2 minutes on two cores.
#[test]
fn t09_on_the_middle_pairs_meets_the_end_to_end_bars() {
    assert_bars(&run_chain("t09", &[5, 7, 8, 10], Some((46.0, 88.0))), 2);
}

// Not met yet: each shoulder's cameras put `t13`'s truck 10–16 cm off
// along the deck, in opposite senses (see docs/node.md), so these run
// on demand.

/// `t13`'s truck changes from the N lane to the S lane at mid-bridge, in
/// view of the middle pairs.
#[test]
#[ignore = "minutes, and the end-to-end accuracy bars are not met yet; run with --ignored"]
fn t13_lane_change_on_the_middle_pairs_meets_the_end_to_end_bars() {
    assert_bars(&run_chain("t13", &[5, 7, 8, 10], Some((46.0, 88.0))), 1);
}

/// `t13` on the whole bridge.
#[test]
#[ignore = "minutes, and the end-to-end accuracy bars are not met yet; run with --ignored"]
fn t13_lane_change_on_all_16_cameras_meets_the_end_to_end_bars() {
    let all: Vec<u32> = (0..16).collect();
    assert_bars(&run_chain("t13", &all, Some((0.0, 122.0))), 1);
}
