#![allow(clippy::unwrap_used)]

//! Training data: files where ultralytics expects them, labels that match
//! the pixels, the same bytes whatever the thread count.

mod common;
use common::tree;

use std::fs;
use std::path::Path;

use deckwatch_sim::labels::{write_labels, LabelJob};

fn job(out: &Path, threads: usize) -> LabelJob {
    LabelJob {
        out: out.to_path_buf(),
        count: 12,
        seed: 5,
        width: 640,
        height: 360,
        val_every: 4,
        threads,
    }
}

#[test]
fn labels_are_complete_valid_and_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let stats = write_labels(&job(a.path(), 1), &|| {}).unwrap();
    write_labels(&job(b.path(), 2), &|| {}).unwrap();
    assert_eq!(
        tree(a.path(), &["data.yaml"]),
        tree(b.path(), &["data.yaml"]),
        "output depends on the thread count"
    );
    assert_eq!(stats.scenes, 12);
    assert!(stats.vehicles >= 12, "{stats:?}");
    assert!(stats.tires >= 12, "{stats:?}");
    for model in ["vehicles", "tires"] {
        let yaml = fs::read_to_string(a.path().join(model).join("data.yaml")).unwrap();
        assert!(yaml.contains("train: images/train") && yaml.contains("val: images/val"));
        for split in ["train", "val"] {
            let images = a.path().join(model).join("images").join(split);
            let labels = a.path().join(model).join("labels").join(split);
            let mut n = 0;
            for e in fs::read_dir(&images).unwrap() {
                let img = e.unwrap().path();
                let stem = img.file_stem().unwrap().to_str().unwrap().to_string();
                let txt = fs::read_to_string(labels.join(format!("{stem}.txt"))).unwrap();
                for line in txt.lines() {
                    let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
                    let max_class = if model == "tires" { 0.0 } else { 2.0 };
                    assert!(
                        v[0] >= 0.0 && v[0] <= max_class && v[0].fract() == 0.0,
                        "{line}"
                    );
                    assert!(
                        v.len() >= 7 && v.len() % 2 == 1,
                        "a polygon of ≥3 points: {line}"
                    );
                    assert!(v[1..].iter().all(|&c| (0.0..=1.0).contains(&c)));
                }
                n += 1;
            }
            assert!(n > 0, "{model}/{split} is empty");
        }
    }
    // Scene 0, 4 and 8 are validation scenes.
    assert!(a.path().join("vehicles/images/val/s000004.png").exists());
    assert!(a.path().join("vehicles/images/train/s000005.png").exists());
}
