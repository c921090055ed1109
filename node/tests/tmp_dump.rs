#![allow(clippy::unwrap_used)]
use deckwatch_sim::mesh::decode_id;
use deckwatch_sim::record::{pixel_truth, render_frame};
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};
#[test]
fn dump() {
    let cam = 4;
    let scenario = Scenario::preset("t07").unwrap();
    let motions = scenario.motions();
    let rig = Rig::new(cam, 1, DEFAULT_SWAY_DEG, 1280, 720).unwrap();
    let mut renderer = Renderer::new(rig.model);
    let look = Look::default();
    for k in [50u64, 57, 64] {
        let img = render_frame(&mut renderer, &rig, &motions, &look, 1, k).clone();
        let t = rig.frame_time(k);
        for p in pixel_truth(&rig, k, t, &motions, &img) {
            if !p.visible || p.side != rig.mount.side || p.axle != 0 {
                continue;
            }
            let (u, v) = (p.u.unwrap(), p.v.unwrap());
            eprintln!("frame {k} truth ({u:.2}, {v:.2})");
            let (u0, v0) = (u.round() as usize, v.round() as usize);
            for y in v0 - 5..v0 + 4 {
                let mut line = format!("{y:4} ");
                for x in u0 - 7..u0 + 8 {
                    let i = y * img.width + x;
                    let g = (0.299 * img.rgb[3 * i] as f32
                        + 0.587 * img.rgb[3 * i + 1] as f32
                        + 0.114 * img.rgb[3 * i + 2] as f32) as u32;
                    let c = match decode_id(img.id[i]) {
                        Some((_, Some(_))) => 'T',
                        Some((_, None)) => 'B',
                        None => '.',
                    };
                    let s = if img.shadow[i] > 0 { 's' } else { ' ' };
                    line += &format!("{g:3}{c}{s}");
                }
                eprintln!("{line}");
            }
        }
    }
}
