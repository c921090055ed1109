//! Randomised training data with exact YOLO segmentation labels.
//!
//! Each scene puts a camera somewhere on the bridge (height 4–7 m, yaw
//! 15–45° towards the road, looking east or west, pitch 20–40°, vertical
//! field of view 45–55°) and 1–4 vehicles (dump trucks, box trucks, cars)
//! in random lanes and positions in its view, with random paint, sun
//! direction, intensity, ambient share and colour, road tone and texture,
//! sensor noise and blur. Labels come from the renderer's object-id buffer,
//! so they are exact to the pixel, occlusion included.
//!
//! ```text
//! OUT/
//!   labels.toml                        seed, count, what the domain is
//!   vehicles/data.yaml                 classes: 0 dump_truck, 1 box_truck, 2 car
//!   vehicles/images/{train,val}/s000123.png
//!   vehicles/labels/{train,val}/s000123.txt   "class x1 y1 x2 y2 …" (normalised polygon)
//!   tires/data.yaml                    classes: 0 tire
//!   tires/images/{train,val}/s000123_v1.png   crop around vehicle 1 of scene 123
//!   tires/labels/{train,val}/s000123_v1.txt
//! ```
//!
//! **Kept apart from test data.** All randomness here comes from the
//! `"labels"` domain of [`Rng`] (scene `i` of seed `s` is stream `i` of
//! `Rng::new("labels", s, i)`), which shares no stream with the domains test
//! renders use (`"sway"`, `"camera-clock"`, `"sensor-noise"`), whatever the
//! numbers; and scenes are random placements, never the Table 5.1 presets
//! or their camera layout (which is at fixed X, 5 m, 30°/30°).

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use anyhow::{Context, Result};
use deckwatch_proto::{Pose, VehicleClass};

use crate::bridge::{DECK_LENGTH, LANE_N_Y, LANE_S_Y};
use crate::camera::{CameraModel, CameraPose};
use crate::mesh::{decode_id, VehicleInstance};
use crate::record::write_png;
use crate::render::{Look, Renderer};
use crate::rng::Rng;
use crate::vehicle::{VehiclePose, VehicleSpec};

#[derive(Debug, Clone)]
pub struct LabelJob {
    pub out: PathBuf,
    pub count: u64,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    /// Scene `i` is in the validation split when `i % val_every == 0`.
    pub val_every: u64,
    pub threads: usize,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LabelStats {
    pub scenes: u64,
    pub vehicles: u64,
    pub crops: u64,
    pub tires: u64,
}

/// Smallest visible vehicle labelled, in pixels of mask area.
pub const MIN_VEHICLE_PIXELS: usize = 150;
/// Smallest visible tire labelled, in pixels of mask area.
pub const MIN_TIRE_PIXELS: usize = 12;
/// Vehicles shorter than this (box height, pixels) get no tire crop.
pub const MIN_CROP_HEIGHT: usize = 32;
/// Margin added around a vehicle's box for its crop, as a share of the box.
pub const CROP_MARGIN: f64 = 0.1;
/// How far ahead of the camera, along the bridge, vehicles are placed (m).
/// Out to where a test camera (5 m up, pitched 30°) loses a truck at the
/// top of its frame: its tires are seen to about 66 m, the body cut off
/// first. With vehicles only up to 45 m ahead the detector saw no such
/// far, cut trucks, and missed them: on `t07` camera 4, 76 of the 86
/// visible tires not found were at 40–70 m in frames where no vehicle was
/// found at all.
pub const VEHICLE_AHEAD_M: (f64, f64) = (4.0, 70.0);

/// A randomised scene: camera, vehicles and look.
#[derive(Debug, Clone)]
pub struct LabelScene {
    pub model: CameraModel,
    pub pose: Pose,
    pub vehicles: Vec<(VehicleSpec, VehiclePose, [[f32; 3]; 4])>,
    pub look: Look,
    pub noise_seed: u64,
}

fn random_colour(rng: &mut Rng) -> [f32; 3] {
    let base = rng.range(20.0, 235.0);
    std::array::from_fn(|_| (base + rng.range(-60.0, 60.0)).clamp(5.0, 250.0) as f32)
}

/// Draws scene `index` of the training domain with seed `seed`.
pub fn random_scene(seed: u64, index: u64, width: u32, height: u32) -> LabelScene {
    let mut rng = Rng::new("labels", seed, index);
    let vfov = rng.range(45.0, 55.0);
    let model = CameraModel::from_vfov(width, height, vfov);
    let north = rng.chance(0.5);
    let east = rng.chance(0.5);
    let yaw_mag = rng.range(15.0, 45.0);
    // Towards the road: N cameras turn south, S cameras north.
    let towards_road = if north { -yaw_mag } else { yaw_mag };
    let yaw = if east {
        towards_road
    } else {
        180.0 - towards_road
    };
    let cam_x = rng.range(0.0, DECK_LENGTH);
    let pose = Pose {
        position: [
            cam_x,
            if north { 1.0 } else { -1.0 } * rng.range(5.6, 7.0),
            rng.range(4.0, 7.0),
        ],
        yaw_deg: yaw,
        pitch_deg: rng.range(20.0, 40.0),
        roll_deg: rng.range(-1.0, 1.0),
    };
    let look_dir = if east { 1.0 } else { -1.0 };
    let n_vehicles = 1 + rng.below(4) as usize;
    let mut vehicles: Vec<(VehicleSpec, VehiclePose, [[f32; 3]; 4])> = Vec::new();
    let mut attempts = 0;
    while vehicles.len() < n_vehicles && attempts < 40 {
        attempts += 1;
        let class = match rng.below(4) {
            0 | 1 => VehicleClass::DumpTruck,
            2 => VehicleClass::BoxTruck,
            _ => VehicleClass::Car,
        };
        let spec = VehicleSpec::for_class(class);
        let lane_y = match rng.below(3) {
            0 => 0.0,
            1 => LANE_N_Y,
            _ => LANE_S_Y,
        } + rng.range(-0.6, 0.6);
        let heading = if rng.chance(0.5) {
            0.0
        } else {
            std::f64::consts::PI
        } + rng.range(-0.05, 0.05);
        let x = cam_x + look_dir * rng.range(VEHICLE_AHEAD_M.0, VEHICLE_AHEAD_M.1);
        let clash = vehicles.iter().any(|(s, p, _)| {
            (p.x - x).abs() < (s.length + spec.length) / 2.0 + 0.5
                && (p.y - lane_y).abs() < (s.width + spec.width) / 2.0 + 0.2
        });
        if clash {
            continue;
        }
        let mut paint = spec.default_paint();
        paint[0] = random_colour(&mut rng);
        paint[1] = if rng.chance(0.3) {
            paint[0]
        } else {
            random_colour(&mut rng)
        };
        paint[2] = std::array::from_fn(|_| rng.range(20.0, 70.0) as f32);
        let pose = VehiclePose {
            x,
            y: lane_y,
            heading,
            rolled: rng.range(0.0, 100.0),
        };
        vehicles.push((spec, pose, paint));
    }
    let grey = rng.range(35.0, 95.0) as f32;
    let tint = rng.range(-4.0, 4.0) as f32;
    let look = Look {
        sun_azimuth_deg: rng.range(0.0, 360.0),
        sun_elevation_deg: rng.range(25.0, 75.0),
        sun_rgb: [
            255.0,
            rng.range(225.0, 255.0) as f32,
            rng.range(190.0, 250.0) as f32,
        ],
        intensity: rng.range(0.75, 1.25) as f32,
        ambient: rng.range(0.3, 0.55) as f32,
        road_rgb: [grey + tint, grey, grey - tint],
        road_texture: rng.range(0.0, 12.0) as f32,
        texture_seed: rng.next_u64(),
        noise_sigma: rng.range(0.0, 5.0) as f32,
        blur_px: if rng.chance(0.5) {
            0.0
        } else {
            rng.range(0.2, 1.5) as f32
        },
    };
    LabelScene {
        model,
        pose,
        vehicles,
        look,
        noise_seed: rng.next_u64(),
    }
}

/// Pixels of one instance, as row spans.
#[derive(Debug, Clone, Default)]
pub struct Spans {
    /// (row, min column, max column), rows ascending.
    pub rows: Vec<(usize, usize, usize)>,
    pub area: usize,
}

impl Spans {
    pub fn bbox(&self) -> Option<(usize, usize, usize, usize)> {
        let first = self.rows.first()?;
        let last = self.rows.last()?;
        let u0 = self.rows.iter().map(|r| r.1).min()?;
        let u1 = self.rows.iter().map(|r| r.2).max()?;
        Some((u0, first.0, u1, last.0))
    }

    /// The outline as a polygon in pixel-edge coordinates: down the left
    /// edges of the rows, back up the right edges — exact for shapes whose
    /// rows are contiguous — simplified to within `tol` pixels.
    pub fn polygon(&self, tol: f64) -> Vec<[f64; 2]> {
        let mut pts = Vec::with_capacity(self.rows.len() * 4);
        for &(v, u0, _) in &self.rows {
            pts.push([u0 as f64, v as f64]);
            pts.push([u0 as f64, v as f64 + 1.0]);
        }
        for &(v, _, u1) in self.rows.iter().rev() {
            pts.push([u1 as f64 + 1.0, v as f64 + 1.0]);
            pts.push([u1 as f64 + 1.0, v as f64]);
        }
        simplify_closed(&pts, tol)
    }
}

/// Douglas–Peucker on a closed polygon.
fn simplify_closed(pts: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    if pts.len() <= 4 {
        return pts.to_vec();
    }
    // Split at the point farthest from the first to simplify two open chains.
    let far = (1..pts.len())
        .max_by(|&a, &b| {
            let d = |i: usize| (pts[i][0] - pts[0][0]).powi(2) + (pts[i][1] - pts[0][1]).powi(2);
            d(a).total_cmp(&d(b))
        })
        .unwrap_or(pts.len() / 2);
    let mut keep = vec![false; pts.len()];
    keep[0] = true;
    keep[far] = true;
    let mut stack = vec![(0, far), (far, pts.len())];
    while let Some((a, b)) = stack.pop() {
        let pa = pts[a];
        let pb = pts[b % pts.len()];
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let len = (dx * dx + dy * dy).sqrt().max(1e-12);
        let mut best = (0.0, None);
        for (i, p) in pts.iter().enumerate().take(b).skip(a + 1) {
            let d = ((p[0] - pa[0]) * dy - (p[1] - pa[1]) * dx).abs() / len;
            if d > best.0 {
                best = (d, Some(i));
            }
        }
        if let (d, Some(i)) = best {
            if d > tol {
                keep[i] = true;
                stack.push((a, i));
                stack.push((i, b));
            }
        }
    }
    pts.iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(p, _)| *p)
        .collect()
}

/// Collects row spans of every object id within a window.
fn spans_by_id(
    ids: &[u16],
    width: usize,
    window: (usize, usize, usize, usize),
    mut want: impl FnMut(u16) -> Option<usize>,
    n: usize,
) -> Vec<Spans> {
    let mut out = vec![Spans::default(); n];
    let (u0, v0, u1, v1) = window;
    for v in v0..=v1 {
        for u in u0..=u1 {
            let Some(k) = want(ids[v * width + u]) else {
                continue;
            };
            let s = &mut out[k];
            s.area += 1;
            match s.rows.last_mut() {
                Some(r) if r.0 == v => {
                    r.1 = r.1.min(u);
                    r.2 = r.2.max(u);
                }
                _ => s.rows.push((v, u, u)),
            }
        }
    }
    out
}

fn label_line(
    class: usize,
    poly: &[[f64; 2]],
    origin: (usize, usize),
    size: (usize, usize),
) -> String {
    let mut s = class.to_string();
    for p in poly {
        let x = ((p[0] - origin.0 as f64) / size.0 as f64).clamp(0.0, 1.0);
        let y = ((p[1] - origin.1 as f64) / size.1 as f64).clamp(0.0, 1.0);
        s.push_str(&format!(" {x:.6} {y:.6}"));
    }
    s
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Renders and writes scene `index`; returns its counts.
pub fn write_scene(job: &LabelJob, index: u64) -> Result<LabelStats> {
    let scene = random_scene(job.seed, index, job.width, job.height);
    let mut renderer = Renderer::new(scene.model);
    let inst: Vec<VehicleInstance<'_>> = scene
        .vehicles
        .iter()
        .map(|(spec, pose, paint)| VehicleInstance {
            spec,
            pose: *pose,
            paint: *paint,
        })
        .collect();
    let image = renderer.render(
        &CameraPose::from_pose(&scene.pose),
        &inst,
        &scene.look,
        scene.noise_seed,
    );
    let (w, h) = (image.width, image.height);
    let split = if index.is_multiple_of(job.val_every) {
        "val"
    } else {
        "train"
    };
    let name = format!("s{index:06}");
    let mut stats = LabelStats {
        scenes: 1,
        ..LabelStats::default()
    };
    let nv = scene.vehicles.len();
    let vehicle_spans = spans_by_id(
        &image.id,
        w,
        (0, 0, w - 1, h - 1),
        |id| decode_id(id).map(|(v, _)| v),
        nv,
    );
    let mut lines = Vec::new();
    let vdir = job.out.join("vehicles");
    let tdir = job.out.join("tires");
    for (v, spans) in vehicle_spans.iter().enumerate() {
        if spans.area < MIN_VEHICLE_PIXELS {
            continue;
        }
        stats.vehicles += 1;
        lines.push(label_line(
            scene.vehicles[v].0.class.index(),
            &spans.polygon(1.0),
            (0, 0),
            (w, h),
        ));
        let Some((bu0, bv0, bu1, bv1)) = spans.bbox() else {
            continue;
        };
        if bv1 - bv0 + 1 < MIN_CROP_HEIGHT {
            continue;
        }
        let mu = ((bu1 - bu0) as f64 * CROP_MARGIN) as usize;
        let mv = ((bv1 - bv0) as f64 * CROP_MARGIN) as usize;
        let win = (
            bu0.saturating_sub(mu),
            bv0.saturating_sub(mv),
            (bu1 + mu).min(w - 1),
            (bv1 + mv).min(h - 1),
        );
        let (cw, ch) = (win.2 - win.0 + 1, win.3 - win.1 + 1);
        // Every tire visible in the crop, of this vehicle or another.
        let n_tire_slots = nv * 16;
        let tires = spans_by_id(
            &image.id,
            w,
            win,
            |id| match decode_id(id) {
                Some((vv, Some((axle, left)))) => Some(vv * 16 + axle * 2 + usize::from(!left)),
                _ => None,
            },
            n_tire_slots,
        );
        let tire_lines: Vec<String> = tires
            .iter()
            .filter(|s| s.area >= MIN_TIRE_PIXELS)
            .map(|s| label_line(0, &s.polygon(0.8), (win.0, win.1), (cw, ch)))
            .collect();
        let mut crop = Vec::with_capacity(cw * ch * 3);
        for row in win.1..=win.3 {
            crop.extend_from_slice(&image.rgb[(row * w + win.0) * 3..(row * w + win.2 + 1) * 3]);
        }
        let cname = format!("{name}_v{v}");
        write_png(
            &tdir.join("images").join(split).join(format!("{cname}.png")),
            cw,
            ch,
            &crop,
        )?;
        let mut text = tire_lines.join("\n");
        if !text.is_empty() {
            text.push('\n');
        }
        write_text(
            &tdir.join("labels").join(split).join(format!("{cname}.txt")),
            &text,
        )?;
        stats.crops += 1;
        stats.tires += tire_lines.len() as u64;
    }
    write_png(
        &vdir.join("images").join(split).join(format!("{name}.png")),
        w,
        h,
        &image.rgb,
    )?;
    let mut text = lines.join("\n");
    if !text.is_empty() {
        text.push('\n');
    }
    write_text(
        &vdir.join("labels").join(split).join(format!("{name}.txt")),
        &text,
    )?;
    Ok(stats)
}

/// Writes the whole data set: both splits of both models, `data.yaml` files
/// and `labels.toml`. Scenes render in parallel; the files do not depend on
/// the number of threads.
pub fn write_labels(job: &LabelJob, on_scene: &(dyn Fn() + Sync)) -> Result<LabelStats> {
    for model in ["vehicles", "tires"] {
        for kind in ["images", "labels"] {
            for split in ["train", "val"] {
                let d = job.out.join(model).join(kind).join(split);
                fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
            }
        }
    }
    let root =
        fs::canonicalize(&job.out).with_context(|| format!("resolving {}", job.out.display()))?;
    let names: Vec<String> = VehicleClass::ALL
        .iter()
        .map(|c| format!("  {}: {}", c.index(), c))
        .collect();
    for (model, names) in [
        ("vehicles", names.join("\n")),
        ("tires", "  0: tire".to_string()),
    ] {
        let yaml = format!(
            "# written by deckwatch-sim labels\npath: {}\ntrain: images/train\nval: images/val\nnames:\n{names}\n",
            root.join(model).display()
        );
        write_text(&job.out.join(model).join("data.yaml"), &yaml)?;
    }
    write_text(
        &job.out.join("labels.toml"),
        &format!(
            "# written by deckwatch-sim labels {}\ndomain = \"labels\"\nseed = {}\ncount = {}\nwidth = {}\nheight = {}\nval_every = {}\n",
            env!("CARGO_PKG_VERSION"),
            job.seed,
            job.count,
            job.width,
            job.height,
            job.val_every
        ),
    )?;
    let next = AtomicU64::new(0);
    let total = Mutex::new(Ok(LabelStats::default()));
    std::thread::scope(|s| {
        for _ in 0..job.threads.max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= job.count {
                    break;
                }
                let r = write_scene(job, i);
                on_scene();
                let Ok(mut t) = total.lock() else { break };
                match (&mut *t, r) {
                    (Ok(acc), Ok(st)) => {
                        acc.scenes += st.scenes;
                        acc.vehicles += st.vehicles;
                        acc.crops += st.crops;
                        acc.tires += st.tires;
                    }
                    (Ok(_), Err(e)) => *t = Err(e),
                    (Err(_), _) => break,
                }
            });
        }
    });
    total
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a label worker panicked"))?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_span_polygon_of_an_l_shape_is_exact() {
        // Rows 0–1: columns 0–3; rows 2–3: columns 0–1.
        let s = Spans {
            rows: vec![(0, 0, 3), (1, 0, 3), (2, 0, 1), (3, 0, 1)],
            area: 12,
        };
        let poly = s.polygon(0.1);
        let area: f64 = (0..poly.len())
            .map(|i| {
                let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            .abs()
            / 2.0;
        assert!((area - 12.0).abs() < 1e-9, "{poly:?}");
        assert_eq!(s.bbox(), Some((0, 0, 3, 3)));
    }

    #[test]
    fn scenes_are_seeded() {
        let a = random_scene(3, 7, 640, 360);
        let b = random_scene(3, 7, 640, 360);
        assert_eq!(a.pose, b.pose);
        assert_eq!(a.vehicles.len(), b.vehicles.len());
        assert_ne!(random_scene(3, 8, 640, 360).pose, a.pose);
    }
}
