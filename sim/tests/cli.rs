#![allow(clippy::unwrap_used)]

//! The command line as a newcomer meets it.

use std::process::Command;

use deckwatch_testkit::{run_exit, run_ok};

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_deckwatch-sim"))
}

#[test]
fn list_shows_the_thirteen_presets_and_sixteen_cameras() {
    let out = run_ok(sim().arg("list"));
    let text = String::from_utf8(out.stdout).unwrap();
    for i in 1..=13 {
        assert!(text.contains(&format!("t{i:02}")), "{text}");
    }
    for i in 0..16 {
        assert!(text.contains(&format!("cam{i:02}")), "{text}");
    }
}

#[test]
fn bad_arguments_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // `render ARGS --out DIR`, which must exit 2; its stderr.
    let render = |args: &[&str]| {
        let out = run_exit(
            sim().arg("render").args(args).arg("--out").arg(dir.path()),
            2,
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    assert!(render(&["--scenario", "t99"]).contains("unknown scenario \"t99\""));
    assert!(render(&["--cameras", "4,16"]).contains("camera 16 does not exist"));
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[[vehicle]]\nclass = \"car\"\ndirection = \"E\"\nspeed_kmh = 500\nlane = \"N\"\n").unwrap();
    let err = render(&["--scenario", bad.to_str().unwrap()]);
    assert!(
        err.contains("bad.toml") && err.contains("vehicle[0].speed_kmh"),
        "{err}"
    );
}

#[test]
fn renders_a_scenario_file_at_low_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("car.toml");
    std::fs::write(
        &scen,
        "name = \"fast-car\"\n[[vehicle]]\nclass = \"car\"\ndirection = \"W\"\nspeed_kmh = 150\nlane = \"N\"\nstart_x_m = 40.0\n",
    )
    .unwrap();
    let out_dir = dir.path().join("out");
    let out = run_ok(
        sim()
            .args([
                "render",
                "--cameras",
                "0",
                "--width",
                "320",
                "--height",
                "180",
                "--scenario",
            ])
            .arg(&scen)
            .arg("--out")
            .arg(&out_dir),
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("cam00"));
    let s = deckwatch_proto::stream::RecordedStream::open(&out_dir.join("cam00")).unwrap();
    // 40 m + 4.5 m at 150 km/h: 1.068 s → 33 frames.
    assert_eq!(s.manifest.frame_count, 33);
    assert!(
        !out_dir.join("truth12_v1.csv").exists(),
        "a car has no 12-column table"
    );
}
