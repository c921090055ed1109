//! Diagnosis: the merge rerun offline on camera messages recorded by the
//! end-to-end test (`DECKWATCH_E2E_KEEP=1` keeps the aggregator's `agg/messages.jsonl` and the
//! render), scored against the truth. Not a check: run it by hand,
//!
//! `DECKWATCH_RUN=/tmp/.tmpXXXX cargo test -p deckwatch-aggregator --test remerge -- --ignored --nocapture`
//!
//! `COVERED=46:88` scores only the stretch of deck the cameras cover (as
//! the end-to-end test does); `NO_SMOOTH=1` turns the smoothing off;
//! `OUT=tires.csv` writes the fused points.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use deckwatch_aggregator::align::{AlignParams, Aligner, Event};
use deckwatch_aggregator::chain::complete;
use deckwatch_aggregator::merge::{MergeParams, Merger};
use deckwatch_aggregator::score::{score, ScoreParams};
use deckwatch_aggregator::smooth::{SmoothParams, Smoother};
use deckwatch_proto::fused::write_fused;
use deckwatch_proto::message::TiresMessage;
use deckwatch_proto::truth::read_truth;

#[test]
#[ignore = "diagnosis on a kept end-to-end run: set DECKWATCH_RUN"]
fn remerge_a_kept_run() {
    let run = PathBuf::from(std::env::var("DECKWATCH_RUN").expect("DECKWATCH_RUN"));
    let text = std::fs::read_to_string(run.join("agg/messages.jsonl")).unwrap();
    let mut msgs: Vec<TiresMessage> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| TiresMessage::decode("messages.jsonl", l.as_bytes()).unwrap())
        .collect();
    msgs.sort_by_key(|m| (m.gps_ns, m.camera.clone()));
    let smooth = std::env::var_os("NO_SMOOTH").is_none();
    let params = MergeParams::default();
    let smoother = Smoother::new(
        SmoothParams {
            enabled: smooth,
            ..Default::default()
        },
        params.period_ns,
    );
    let systematic_sigma_m = params.systematic_sigma_m;
    let mut merger = Merger::new(params);
    let mut aligner = Aligner::new(AlignParams::default());
    let mut passages = Vec::new();
    for (i, m) in msgs.into_iter().enumerate() {
        for e in aligner.push(m, i as i64).unwrap() {
            if let Event::Message(m) = e {
                merger.push(&m);
            }
        }
    }
    for e in aligner.finish() {
        if let Event::Message(m) = e {
            merger.push(&m);
        }
    }
    passages.extend(
        merger
            .finish()
            .into_iter()
            .map(|p| complete(p, &smoother, systematic_sigma_m)),
    );
    let records: Vec<_> = passages.iter().flat_map(|p| p.records.clone()).collect();
    for p in &passages {
        eprintln!("{:?}", p.summary("b"));
    }
    if let Some(out) = std::env::var_os("OUT") {
        write_fused(std::path::Path::new(&out), &records).unwrap();
    }
    let truth = read_truth(&run.join("render/truth.csv")).unwrap();
    let covered_x = std::env::var("COVERED")
        .ok()
        .filter(|c| !c.is_empty())
        .map(|c| {
            let (a, b) = c.split_once(':').expect("COVERED=A:B");
            (a.parse().unwrap(), b.parse().unwrap())
        });
    let params = ScoreParams {
        covered_x,
        ..ScoreParams::default()
    };
    eprintln!("{}", score(&truth, &records, &params).table());
}
