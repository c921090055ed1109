//! One frame in, one `tires` message out: the four phases composed.
//!
//! [`Pipeline::process`] is pure with respect to I/O — the frame and its
//! times come in, the message goes out, all state (the deck mapper, the
//! vehicle tracker, the tire tracks) lives in the [`Pipeline`] — so the
//! daemon, the tests and the benchmark run the same code.
//!
//! Per frame:
//!
//! 1. **mapping** — landmarks tracked, the pixel→deck mapping fitted
//!    ([`crate::deck::mapping`]);
//! 2. **vehicles** — letterbox (`preprocess`), the vehicle model
//!    (`vehicle_model`), decoding and NMS (`nms`), appearance and Deep SORT
//!    (`tracking`);
//! 3. **tires** — for each confirmed vehicle seen in this frame, the tire
//!    model on its crop (`tire_model`; the exported models take one image
//!    per run, so crops are not batched), masks inside each tire box
//!    (`masks`), contact points (`contact`);
//! 4. **world** — contact points mapped to the deck with their covariance
//!    (`world`); the far side's tires, seen under the body, left out
//!    ([`crate::tires::side`]); the rest tracked within their vehicle,
//!    numbered front to rear along the direction of travel, and given the
//!    side of the deck the camera looks at them from.
//!
//! Axle numbers are the tire's rank, front first, among the tires of the
//! vehicle tracked in this camera so far; a vehicle entering the view rear
//! first may renumber as its front tires appear (the aggregator, which sees
//! the whole vehicle across cameras, assigns the final axle).

use std::collections::HashMap;
use std::time::Instant;

use deckwatch_proto::message::{
    MappingInfo, MappingState, StageTimings, TireObservation, TiresMessage, VehicleObservation,
    WorldPoint,
};
use deckwatch_proto::{CameraConfig, Side, SyncState};

use crate::deck::mapping::{DeckMapper, DeckMapping, MapperParams, Quality};
use crate::deck::pyramid::{rgb_to_gray, Gray};
use crate::detect::onnx::YoloModel;
use crate::detect::yolo::{BoxXyxy, DecodeParams, Detection, Mask, Region, Rgb};
use crate::detect::DetectError;
use crate::motion::{MotionGate, MotionParams};
use crate::tires::contact::{contact_point_on, ContactPoint, EdgeSnap};
use crate::tires::hidden::{contact_on_another, hidden_behind};
use crate::tires::hub::{hub_centre, HubParams};
use crate::tires::side::NearSide;
use crate::tires::silhouette::{Drawing, Sampling, TireShape};
use crate::track::appearance::{ColourHistogram, Embedder};
use crate::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};

/// Settings of the per-frame pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    pub mapper: MapperParams,
    pub vehicles: DecodeParams,
    pub tires: DecodeParams,
    pub deepsort: DeepSortParams,
    /// Vehicle crops for the tire model grow the box by this share of its
    /// size on each side.
    pub crop_margin: f32,
    /// Uncertainty of a contact pixel (1σ, pixels, each axis), beside the
    /// mask's own (`contact_sigma_cells`).
    pub contact_sigma_px: f64,
    /// Uncertainty of a contact pixel from the mask's coarseness (1σ, in
    /// prototype cells: the mask is decoded from prototypes at a quarter
    /// of the tire model's input, so a cell spans `4 / scale` image pixels
    /// of the vehicle crop, 20 px for a crop 800 px wide into a 160 px
    /// input). The two add in quadrature. With the defaults (1.5 px, 1
    /// cell), on the recorded end-to-end runs of `t07`, `t09` and `t13`,
    /// 92–98 % of the points within 10 m of a camera are in their 90 %
    /// ellipse (with 1 px and 0.3 cells, 59–67 %: the near tires' masks
    /// are off by tens of pixels), 96–100 % at 10–40 m, 81–91 % at
    /// 40–50 m.
    pub contact_sigma_cells: f64,
    /// A second, closer look at each tire whose mask is coarse
    /// ([`SecondPass`]); `None` keeps the vehicle crop's masks.
    pub second_pass: Option<SecondPass>,
    /// Snap each mask's bottom outline to the image's tire–road edge
    /// ([`EdgeSnap`]); `None` takes the mask's outline as it is.
    pub edge_snap: Option<EdgeSnap>,
    /// The deck side the sun shines from, where known (`None`: overcast,
    /// or not known): a camera on that shoulder sees the tires' sunlit
    /// faces, whose own shadow the edge snap must not follow
    /// ([`crate::tires::contact::SHADOW_REACH`]). Off by default: on
    /// `t07` (sun from the N) it took camera 4's world error within 30 m
    /// from p95 11.0 to 9.2 cm and the fused output on 16 cameras from
    /// p95 / max 3.0 / 3.3 to 1.6 / 1.6 cm, but `t09`'s middle pairs from
    /// 2.9 / 6.1 to 6.0 / 6.8 cm, past the 5 cm bar (`node/README.md`,
    /// "The sunlit face").
    pub sun_side: Option<Side>,
    /// Place each contact point along the road under the tire's hub
    /// ([`crate::tires::hub`]); `None` (the default) keeps the support
    /// point's own. On: `t09`'s middle pairs from p95 / max 7.2 / 15.3 to
    /// 6.6 / 10.2 cm, but the `t13` lane change from 15.3 / 15.8 to
    /// 31.2 / 43.5 cm with a gap in the output (`node/README.md`).
    pub hub: Option<HubParams>,
    /// Take the contact rule's own error out of each point: the tire drawn
    /// standing where the point maps, and the rule's point on that drawing
    /// against the drawn contact ([`crate::tires::silhouette`]); `None`
    /// (the default) keeps the rule's point. It takes the simulator's
    /// exact masks to within ±2.5 cm along the deck, but on the tire
    /// model's masks it helps `t09` and costs `t07` camera 6 (within
    /// 30 m p95 9.6 → 10.4 cm; `node/README.md`, "Drawing the tire").
    pub drawn_tire: Option<DrawnTire>,
    /// A tire matches its track of the previous frame within this share of
    /// its box width.
    pub tire_gate: f32,
    /// Publish only the tires on the side facing the camera
    /// ([`crate::tires::side`]).
    pub near_side_only: bool,
    /// The contact σ of a tire whose box meets that of a tire lower in the
    /// image, of the same vehicle, is this many times the others'
    /// ([`crate::tires::hidden`]); 1 (the default) treats them alike.
    /// With the current models 4 takes `t09`'s middle pairs from p95 15.5
    /// to 10.3 cm and `t07` on 16 cameras from 4.3 to 7.9 cm: it unmasks
    /// the models' own bias on each shoulder (`node/README.md`).
    pub hidden_sigma_factor: f64,
    /// A contact point with another tire's mask this far below it in its
    /// column (or half as far), pixels, is hidden by that tire and left
    /// out ([`crate::tires::hidden::contact_on_another`]); 0 keeps them
    /// all.
    pub occlusion_probe_px: f32,
    /// Skip the models on frames where nothing moves on the deck and no
    /// vehicle is tracked ([`crate::motion`]); `None` runs them always.
    pub motion: Option<MotionParams>,
    /// With `motion`, run the models at least every this many frames.
    pub check_every: u32,
}

impl Default for PipelineParams {
    fn default() -> Self {
        Self {
            mapper: MapperParams::default(),
            vehicles: DecodeParams::default(),
            tires: DecodeParams::default(),
            deepsort: DeepSortParams::default(),
            crop_margin: 0.1,
            contact_sigma_px: 1.5,
            contact_sigma_cells: 1.0,
            second_pass: Some(SecondPass::default()),
            edge_snap: Some(EdgeSnap::default()),
            sun_side: None,
            hub: None,
            drawn_tire: None,
            tire_gate: 0.6,
            near_side_only: true,
            hidden_sigma_factor: 1.0,
            occlusion_probe_px: 2.0,
            motion: Some(MotionParams::default()),
            check_every: 15,
        }
    }
}

/// The tire model run again on a crop around one tire, when the vehicle
/// crop's mask is coarse: the model sees the vehicle crop at its input size
/// (160 px), so a truck 800 px wide gives mask cells of 20 image pixels,
/// while a crop around the tire alone gives cells of a few pixels. The
/// tire found again there (the detection that overlaps it most, IoU ≥
/// `min_iou`) replaces it; one that is not found keeps the first mask.
///
/// The defaults look again at nearly every tire (cells over 2 px), on a
/// crop three times the tire's box: far off too, where a truck's crop
/// gives cells of 4–5 px and the tire's own about 1.5. End to end on `t07`
/// (all 16 cameras; cameras 4 and 6) that took the per-frame maximum tire
/// error's p95 from 5.4 to 4.3 cm and from 6.6 to 5.0 cm, against looking
/// again only at cells over 6 px on crops 4× the box (`node/README.md`).
/// It costs a tire-model run per tire, the tire stage's time about 2.5×:
/// `min_cell_px = 6`, `margin = 1.5` is the cheaper setting. Crops
/// tighter than 3× the box (margin 0.6) lose the tire's context and now
/// and then err by metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondPass {
    /// Look again only where a mask cell spans more image pixels than this.
    pub min_cell_px: f64,
    /// The crop grows the tire's box by this share of its size on each
    /// side.
    pub margin: f32,
    pub min_iou: f32,
}

impl Default for SecondPass {
    fn default() -> Self {
        Self {
            min_cell_px: 2.0,
            margin: 1.0,
            min_iou: 0.5,
        }
    }
}

/// A decoded frame with its times.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub image: Rgb<'a>,
    pub frame: u64,
    pub capture_ns: i64,
    pub gps_ns: i64,
    pub sync: SyncState,
    pub gps_sigma_ns: u64,
}

/// Why a frame could not be processed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error("frame {frame}: {message}")]
    Frame { frame: u64, message: String },
}

/// A confirmed vehicle matched in this frame.
#[derive(Debug, Clone, Copy)]
struct LiveVehicle {
    id: u64,
    bbox: BoxXyxy,
    score: f32,
    class: usize,
    velocity: (f32, f32),
}

/// A tire found in this frame.
#[derive(Debug, Clone)]
struct FoundTire {
    score: f32,
    /// Contact point, edge coordinates, and the tire box's width.
    edge: (f32, f32),
    width: f32,
    /// Contact point, OpenCV pixels, and on the deck.
    pixel: [f64; 2],
    world: Option<WorldPoint>,
}

#[derive(Debug, Clone)]
struct TireTrack {
    id: u32,
    /// Last contact pixel (edge coordinates) and box width.
    pixel: (f32, f32),
    width: f32,
    /// Position along the direction of travel (deck metres when mapped).
    along: f64,
    last_frame: u64,
}

#[derive(Debug, Clone, Default)]
struct VehicleTires {
    tracks: Vec<TireTrack>,
    next_id: u32,
    /// Box centre in the last frame seen, to carry tire pixels along.
    centre: (f32, f32),
    /// The line of the side facing the camera.
    near: NearSide,
}

/// Phase 1 and the motion test: what must see every frame (landmark
/// tracking follows motion from frame to frame), cheap enough to run
/// beside capture.
pub struct DeckStage {
    camera: CameraConfig,
    params: MapperParams,
    mapper: Option<DeckMapper>,
    gray: Vec<u8>,
    motion: Option<MotionGate>,
}

/// One frame's phase-1 result, handed to [`Perception`].
#[derive(Debug, Clone)]
pub struct Mapped {
    pub mapping: DeckMapping,
    /// Whether the deck changed since the previous frame (always `true`
    /// without a motion gate).
    pub moving: bool,
    /// Milliseconds spent (grey conversion, mapping, motion test).
    pub mapping_ms: f64,
}

impl DeckStage {
    pub fn new(camera: CameraConfig, params: MapperParams, motion: Option<MotionParams>) -> Self {
        Self {
            camera,
            params,
            mapper: None,
            gray: Vec::new(),
            motion: motion.map(MotionGate::new),
        }
    }

    /// Maps one frame. The first frame also starts the landmark tracker
    /// (the camera config's landmark pixels refer to it).
    pub fn process(&mut self, img: &Rgb<'_>, frame: u64) -> Result<Mapped, PipelineError> {
        let frame_err = |message: String| PipelineError::Frame { frame, message };
        let t0 = Instant::now();
        rgb_to_gray(img.data, &mut self.gray);
        let gray = Gray::new(img.width, img.height, &self.gray)
            .ok_or_else(|| frame_err("image size does not match its data".into()))?;
        let mapper = match &mut self.mapper {
            Some(m) => m,
            None => self.mapper.insert(
                DeckMapper::new(&self.camera, gray, self.params)
                    .map_err(|e| frame_err(e.to_string()))?,
            ),
        };
        let mapping = mapper.process(gray);
        let moving = match &mut self.motion {
            Some(gate) => gate.update(gray, &mapping).moving,
            None => true,
        };
        Ok(Mapped {
            mapping,
            moving,
            mapping_ms: ms(t0),
        })
    }
}

/// Phases 2–4 for one camera, with their state: models, Deep SORT, tire
/// tracks.
pub struct Perception {
    params: PipelineParams,
    camera: CameraConfig,
    vehicles: YoloModel,
    tires: YoloModel,
    embedder: Box<dyn Embedder + Send>,
    tracker: DeepSort,
    tire_tracks: HashMap<u64, VehicleTires>,
    /// Frames since the models last ran.
    since_models: u32,
}

/// The camera node's per-frame processing: [`DeckStage`] then
/// [`Perception`]. The daemon runs the two in different threads
/// ([`Pipeline::into_stages`]); the result is the same.
pub struct Pipeline {
    deck: DeckStage,
    perception: Perception,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// A pipeline for `camera` with the two models (a detector and a tire
    /// segmenter, loaded by the caller) and the built-in appearance
    /// descriptor.
    pub fn new(
        camera: CameraConfig,
        vehicles: YoloModel,
        tires: YoloModel,
        params: PipelineParams,
    ) -> Self {
        Self {
            deck: DeckStage::new(camera.clone(), params.mapper, params.motion),
            perception: Perception {
                tracker: DeepSort::new(params.deepsort),
                params,
                camera,
                vehicles,
                tires,
                embedder: Box::new(ColourHistogram::default()),
                tire_tracks: HashMap::new(),
                since_models: 0,
            },
        }
    }

    /// Replaces the appearance descriptor (e.g. a re-identification model).
    pub fn with_embedder(mut self, embedder: Box<dyn Embedder + Send>) -> Self {
        self.perception.embedder = embedder;
        self
    }

    /// Processes one frame.
    pub fn process(&mut self, f: &Frame<'_>) -> Result<TiresMessage, PipelineError> {
        let m = self.deck.process(&f.image, f.frame)?;
        self.perception.process(f, m)
    }

    /// The two stages, to run apart.
    pub fn into_stages(self) -> (DeckStage, Perception) {
        (self.deck, self.perception)
    }
}

impl Perception {
    /// Phases 2–4 of a frame whose phase 1 is `mapped`.
    pub fn process(
        &mut self,
        f: &Frame<'_>,
        mapped: Mapped,
    ) -> Result<TiresMessage, PipelineError> {
        let img = &f.image;
        let mut t = StageTimings {
            mapping: mapped.mapping_ms,
            ..StageTimings::default()
        };
        let mapping = mapped.mapping;
        let mut msg = TiresMessage::new(
            &self.camera.bridge,
            &self.camera.camera,
            f.frame,
            mapping_info(&mapping),
        );
        msg.capture_ns = f.capture_ns;
        msg.gps_ns = f.gps_ns;
        msg.sync = f.sync;
        msg.gps_sigma_ns = f.gps_sigma_ns;
        if self.params.motion.is_some() {
            self.since_models += 1;
            if !mapped.moving
                && self.tracker.tracks().is_empty()
                && self.since_models < self.params.check_every
            {
                msg.static_deck = true;
                msg.timings_ms = t;
                return Ok(msg);
            }
        }
        self.since_models = 0;

        // 2. Vehicles.
        let t0 = Instant::now();
        let lb = self.vehicles.prepare(img, Region::whole(img))?;
        t.preprocess = ms(t0);
        let t0 = Instant::now();
        let raw = self.vehicles.infer()?;
        t.vehicle_model = ms(t0);
        let t0 = Instant::now();
        let dets = self.vehicles.decode(&raw, &lb, &self.params.vehicles)?;
        t.nms = ms(t0);
        let t0 = Instant::now();
        let boxes: Vec<_> = dets.iter().map(|d| d.bbox).collect();
        let features = self.embedder.embed(img, &boxes);
        let inputs = TrackInput::from_detections(&dets, features);
        self.tracker.update(&inputs);
        t.tracking = ms(t0);

        // 3 and 4. Tires of every confirmed vehicle seen in this frame.
        let side = camera_side(&mapping);
        let snap = self.params.edge_snap.map(|s| EdgeSnap {
            sunlit: self.params.sun_side == Some(side),
            ..s
        });
        let mut vehicles = Vec::new();
        // What the tire stage needs of each confirmed vehicle seen now (the
        // loop below borrows the models mutably, so not the tracks).
        let live: Vec<LiveVehicle> = self
            .tracker
            .tracks()
            .iter()
            .filter(|tr| tr.state == TrackState::Confirmed && tr.time_since_update == 0)
            .map(|tr| LiveVehicle {
                id: tr.id,
                bbox: tr.bbox,
                score: tr.score,
                class: tr.class(),
                velocity: tr.velocity(),
            })
            .collect();
        for tr in &live {
            let Some(region) =
                Region::around(&tr.bbox, self.params.crop_margin, img.width, img.height)
            else {
                continue;
            };
            let t0 = Instant::now();
            let lb = self.tires.prepare(img, region)?;
            let raw = self.tires.infer()?;
            let tire_dets = self.tires.decode(&raw, &lb, &self.params.tires)?;
            t.tire_model += ms(t0);
            let centre = (
                (tr.bbox.x1 + tr.bbox.x2) / 2.0,
                (tr.bbox.y1 + tr.bbox.y2) / 2.0,
            );
            let travel = travel_direction(&mapping, tr.velocity, centre);
            let bottom = (centre.0, tr.bbox.y2);
            let along_dir = world_direction(&mapping, travel, bottom);
            let dims = (img.width, img.height);
            let cell_px = self.tires.layout().cell_px(&lb);
            let mut found = Vec::new();
            // Every tire's mask, for the contacts hidden by another tire.
            let mut masks: Vec<Mask> = Vec::new();
            for d in &tire_dets {
                if cut_by_the_frame(&d.bbox, dims) {
                    continue;
                }
                // A coarse tire's first mask is decoded only when the
                // second look does not find it again.
                let mut mask = None;
                if let Some(sp) = self
                    .params
                    .second_pass
                    .filter(|sp| cell_px > sp.min_cell_px)
                {
                    let t0 = Instant::now();
                    mask = self.look_again(img, &d.bbox, &sp)?;
                    t.tire_model += ms(t0);
                }
                if mask.is_none() {
                    let t0 = Instant::now();
                    mask = self.tires.mask(d, &raw, &lb, dims)?;
                    t.masks += ms(t0);
                }
                let t0 = Instant::now();
                // The contact rule's tangent is the road's direction under
                // the tire, not the vehicle box's motion: near a camera the
                // box grows and leaves the image, and its centre's line to
                // the vanishing point is not the tire's.
                let at = ((d.bbox.x1 + d.bbox.x2) / 2.0, d.bbox.y2);
                let road = road_direction(&mapping, at).unwrap_or(travel);
                let cp = mask
                    .as_ref()
                    .and_then(|m| contact_point_on(m, road, snap.as_ref().map(|s| (img, s))));
                let cp = match (cp, &self.params.drawn_tire) {
                    (Some(c), Some(dt)) => Some(drawn_out(&mapping, c, road, side, dt)),
                    _ => cp,
                };
                let cp = match (cp, &mask, &self.params.hub) {
                    (Some(c), Some(m), Some(hp)) => Some(
                        under_hub(&mapping, img, m, c, road, hp, d.bbox.x2 - d.bbox.x1)
                            .unwrap_or(c),
                    ),
                    _ => cp,
                };
                t.contact += ms(t0);
                if let Some(m) = mask {
                    if let Some(cp) = cp {
                        found.push((d.score, cp, d.bbox, masks.len()));
                    }
                    masks.push(m);
                }
            }
            if self.params.occlusion_probe_px > 0.0 {
                let t0 = Instant::now();
                found.retain(|&(_, cp, _, own)| {
                    let others = masks
                        .iter()
                        .enumerate()
                        .filter_map(|(k, m)| (k != own).then_some(m));
                    !contact_on_another((cp.u, cp.v), others, self.params.occlusion_probe_px)
                });
                t.contact += ms(t0);
            }
            let t0 = Instant::now();
            // The σ of the vehicle crop's cell, also for points found again
            // closer: within 10 m of a camera their error (4–5 px median
            // on t07) does not shrink with the finer cell.
            let sigma2 = self.params.contact_sigma_px.powi(2)
                + (self.params.contact_sigma_cells * cell_px).powi(2);
            // Only when hidden tires are weighted apart (off by default).
            let hidden = if self.params.hidden_sigma_factor > 1.0 {
                let boxes: Vec<BoxXyxy> = found.iter().map(|f| f.2).collect();
                hidden_behind(&boxes, 0.0)
            } else {
                vec![false; found.len()]
            };
            let mut tires = Vec::new();
            for ((score, cp, bbox, _), hidden) in found.iter().zip(hidden) {
                let (u, v) = cp.opencv();
                let s2 = if hidden {
                    sigma2 * self.params.hidden_sigma_factor.powi(2)
                } else {
                    sigma2
                };
                let world = mapping
                    .map(f64::from(u), f64::from(v), [[s2, 0.0], [0.0, s2]])
                    .map(|p| WorldPoint {
                        x: p.x,
                        y: p.y,
                        cov: p.cov,
                    });
                tires.push(FoundTire {
                    score: *score,
                    edge: (cp.u, cp.v),
                    width: bbox.x2 - bbox.x1,
                    pixel: [f64::from(u), f64::from(v)],
                    world,
                });
            }
            if self.params.near_side_only {
                tires = self.near_side(tr.id, &mapping, tires);
            }
            let ids = self.assign_tires(tr.id, f.frame, centre, travel, along_dir, &tires);
            let mut obs: Vec<TireObservation> = tires
                .iter()
                .zip(ids)
                .map(|(ft, (tire, axle))| TireObservation {
                    tire,
                    axle,
                    side,
                    confidence: ft.score,
                    pixel: ft.pixel,
                    world: ft.world,
                })
                .collect();
            obs.sort_by_key(|o| o.axle);
            t.world += ms(t0);
            let class = self
                .vehicles
                .layout()
                .classes
                .get(tr.class)
                .cloned()
                .unwrap_or_else(|| format!("class{}", tr.class));
            vehicles.push(VehicleObservation {
                track: tr.id,
                class,
                confidence: tr.score,
                bbox: [
                    tr.bbox.x1 - 0.5,
                    tr.bbox.y1 - 0.5,
                    tr.bbox.x2 - 0.5,
                    tr.bbox.y2 - 0.5,
                ],
                tires: obs,
            });
        }
        // A lost track may be recovered: its tires keep their ids.
        let tracker = &self.tracker;
        self.tire_tracks.retain(|&id, _| tracker.knows(id));

        msg.vehicles = vehicles;
        msg.timings_ms = t;
        Ok(msg)
    }

    /// The tire model on a crop around `tire` ([`SecondPass`]): the mask
    /// of the detection that overlaps it most; `None` when no detection
    /// overlaps it enough. On `t09` camera 5 a second box ended 6 px above
    /// a half-hidden tire's bottom, which the first box reached, and its
    /// mask, cut there, put the point 1.1 m off along the road.
    fn look_again(
        &mut self,
        img: &Rgb<'_>,
        tire: &BoxXyxy,
        sp: &SecondPass,
    ) -> Result<Option<Mask>, DetectError> {
        let Some(region) = Region::around(tire, sp.margin, img.width, img.height) else {
            return Ok(None);
        };
        let lb = self.tires.prepare(img, region)?;
        let raw = self.tires.infer()?;
        let dets = self.tires.decode(&raw, &lb, &self.params.tires)?;
        let best = dets
            .iter()
            .map(|d| (d.bbox.iou(tire), d))
            .filter(|(iou, _)| *iou >= sp.min_iou)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, d)) = best else {
            return Ok(None);
        };
        // Within the first box across the image, the second is the same
        // tire, and may end short of its bottom: the mask is decoded down
        // to the lower of the two. Not otherwise: near a camera the first
        // box (coarse cells) often reaches 10–20 px below the tire.
        let within = d.bbox.x1 >= tire.x1 - WITHIN_PX && d.bbox.x2 <= tire.x2 + WITHIN_PX;
        let dims = (img.width, img.height);
        if within && tire.y2 > d.bbox.y2 {
            let deeper = Detection {
                bbox: BoxXyxy {
                    y2: tire.y2,
                    ..d.bbox
                },
                ..d.clone()
            };
            return self.tires.mask(&deeper, &raw, &lb, dims);
        }
        self.tires.mask(d, &raw, &lb, dims)
    }

    /// The tires of `vehicle` on the side facing the camera.
    fn near_side(
        &mut self,
        vehicle: u64,
        mapping: &DeckMapping,
        tires: Vec<FoundTire>,
    ) -> Vec<FoundTire> {
        let Some(camera_y) = mapping.camera_centre().map(|c| c[1]) else {
            return tires;
        };
        let lateral: Vec<Option<f64>> = tires
            .iter()
            .map(|ft| ft.world.as_ref().map(|w| (w.y - camera_y).abs()))
            .collect();
        let near = self
            .tire_tracks
            .entry(vehicle)
            .or_default()
            .near
            .classify(&lateral);
        tires
            .into_iter()
            .zip(near)
            .filter_map(|(ft, near)| near.then_some(ft))
            .collect()
    }

    /// Matches a vehicle's tires in this frame to its tire tracks (nearest
    /// contact pixel after the vehicle's own motion, within the gate),
    /// starts tracks for the rest, and numbers the axles front to rear.
    /// Returns (tire id, axle) per tire.
    fn assign_tires(
        &mut self,
        vehicle: u64,
        frame: u64,
        centre: (f32, f32),
        travel: (f32, f32),
        world_travel: Option<[f64; 2]>,
        tires: &[FoundTire],
    ) -> Vec<(u32, u32)> {
        let vt = self.tire_tracks.entry(vehicle).or_default();
        let shift = if vt.tracks.is_empty() {
            (0.0, 0.0)
        } else {
            (centre.0 - vt.centre.0, centre.1 - vt.centre.1)
        };
        vt.centre = centre;
        let gate = self.params.tire_gate;
        let mut taken = vec![false; vt.tracks.len()];
        let mut ids = Vec::with_capacity(tires.len());
        // Greedy nearest match, closest pairs first.
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (i, ft) in tires.iter().enumerate() {
            let (p, w) = (ft.edge, ft.width);
            for (k, tt) in vt.tracks.iter().enumerate() {
                let (px, py) = (tt.pixel.0 + shift.0, tt.pixel.1 + shift.1);
                let d = ((p.0 - px).powi(2) + (p.1 - py).powi(2)).sqrt();
                if d <= gate * w.max(tt.width) {
                    pairs.push((d, i, k));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut assigned: Vec<Option<usize>> = vec![None; tires.len()];
        for (_, i, k) in pairs {
            if assigned[i].is_none() && !taken[k] {
                assigned[i] = Some(k);
                taken[k] = true;
            }
        }
        let (tx, ty) = travel;
        let tl = (tx * tx + ty * ty).sqrt().max(1e-6);
        for (i, ft) in tires.iter().enumerate() {
            let (p, w, world) = (ft.edge, ft.width, &ft.world);
            // Along the travel direction: on the deck when mapped, in the
            // image otherwise.
            let along = match (world, world_travel) {
                (Some(wp), Some(d)) => wp.x * d[0] + wp.y * d[1],
                _ => f64::from(p.0 * tx / tl + p.1 * ty / tl),
            };
            let k = match assigned[i] {
                Some(k) => k,
                None => {
                    vt.tracks.push(TireTrack {
                        id: vt.next_id,
                        pixel: p,
                        width: w,
                        along,
                        last_frame: frame,
                    });
                    vt.next_id += 1;
                    vt.tracks.len() - 1
                }
            };
            let tt = &mut vt.tracks[k];
            tt.pixel = p;
            tt.width = w;
            tt.along = along;
            tt.last_frame = frame;
            ids.push(tt.id);
        }
        // Tracks unseen for a second are dropped.
        vt.tracks
            .retain(|tt| frame.saturating_sub(tt.last_frame) <= 30);
        // Axles: rank along the travel direction, front (largest) first.
        let mut order: Vec<(f64, u32)> = vt.tracks.iter().map(|tt| (tt.along, tt.id)).collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0));
        ids.iter()
            .map(|&id| {
                let axle = order.iter().position(|o| o.1 == id).unwrap_or(0) as u32;
                (id, axle)
            })
            .collect()
    }
}

/// How [`PipelineParams::drawn_tire`] draws a tire.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DrawnTire {
    pub shape: TireShape,
    pub sampling: Sampling,
}

/// `cp` less the contact rule's own error on a tire drawn standing where
/// it maps ([`Drawing::without_rule_error`]), the tire's outer face towards the
/// camera's shoulder `side`.
fn drawn_out(
    mapping: &DeckMapping,
    cp: ContactPoint,
    road: (f32, f32),
    side: Side,
    dt: &DrawnTire,
) -> ContactPoint {
    let outward = match side {
        Side::N => 1.0,
        Side::S => -1.0,
    };
    let drawing = Drawing {
        project: &|x, y, h| mapping.project_above(x, y, h),
        outward,
        shape: dt.shape,
        travel: road,
        sampling: dt.sampling,
    };
    let (u, v) = cp.opencv();
    let (u, v) = drawing.without_rule_error((f64::from(u), f64::from(v)), &|u, v| {
        mapping.map(u, v, [[0.0; 2]; 2]).map(|p| (p.x, p.y))
    });
    ContactPoint {
        u: (u + 0.5) as f32,
        v: (v + 0.5) as f32,
        ..cp
    }
}

/// Which side of the deck the camera sees tires on: its own shoulder's.
fn camera_side(mapping: &DeckMapping) -> Side {
    match mapping.camera_centre() {
        Some(c) if c[1] < 0.0 => Side::S,
        _ => Side::N,
    }
}

/// The image direction a vehicle travels in at `centre`: the tracker's
/// velocity when it moves by at least a pixel a frame, otherwise the image
/// of the deck's X axis there (vehicles drive along the bridge).
fn travel_direction(mapping: &DeckMapping, velocity: (f32, f32), centre: (f32, f32)) -> (f32, f32) {
    if velocity.0.hypot(velocity.1) >= 1.0 {
        return velocity;
    }
    let deck = mapping.map(f64::from(centre.0), f64::from(centre.1), [[0.0; 2]; 2]);
    if let Some(p) = deck {
        if let (Some(a), Some(b)) = (mapping.project(p.x, p.y), mapping.project(p.x + 1.0, p.y)) {
            return ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
        }
    }
    (1.0, 0.0)
}

/// Contact point `c` moved along its support line to under the tire's hub
/// ([`crate::tires::hub`]): where the image of the vertical through the
/// hub's centre meets the line. `None` without a hub, a mapping, or when
/// the move would be more than a quarter of the tire's width.
fn under_hub(
    mapping: &DeckMapping,
    img: &Rgb<'_>,
    mask: &Mask,
    c: ContactPoint,
    road: (f32, f32),
    params: &HubParams,
    width: f32,
) -> Option<ContactPoint> {
    let hub = hub_centre(mask, img, params)?;
    let (u, v) = c.opencv();
    let g = mapping.map(f64::from(u), f64::from(v), [[0.0; 2]; 2])?;
    let foot = mapping.project(g.x, g.y)?;
    let top = mapping.project_above(g.x, g.y, 1.0)?;
    let vertical = ((top.0 - foot.0) as f32, (top.1 - foot.1) as f32);
    let moved = c.on_line_through(road, hub, vertical)?;
    ((moved.u - c.u).hypot(moved.v - c.v) <= 0.25 * width).then_some(moved)
}

/// The image of the deck's X axis at pixel `at`: the road's direction
/// under a tire there (vehicles drive along the bridge; a lane change's
/// yaw of a few degrees is left out); `None` where the mapping cannot say.
fn road_direction(mapping: &DeckMapping, at: (f32, f32)) -> Option<(f32, f32)> {
    let p = mapping.map(f64::from(at.0), f64::from(at.1), [[0.0; 2]; 2])?;
    let a = mapping.project(p.x, p.y)?;
    let b = mapping.project(p.x + 1.0, p.y)?;
    Some(((b.0 - a.0) as f32, (b.1 - a.1) as f32))
}

/// The deck direction (unit) of image direction `travel` at pixel `at`.
fn world_direction(mapping: &DeckMapping, travel: (f32, f32), at: (f32, f32)) -> Option<[f64; 2]> {
    let l = travel.0.hypot(travel.1).max(1e-6);
    let step = 10.0 / l;
    let a = mapping.map(f64::from(at.0), f64::from(at.1), [[0.0; 2]; 2])?;
    let b = mapping.map(
        f64::from(at.0 + travel.0 * step),
        f64::from(at.1 + travel.1 * step),
        [[0.0; 2]; 2],
    )?;
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let n = dx.hypot(dy);
    (n > 1e-9).then(|| [dx / n, dy / n])
}

fn mapping_info(m: &DeckMapping) -> MappingInfo {
    MappingInfo {
        state: match m.quality {
            Quality::Good => MappingState::Good,
            Quality::Degraded => MappingState::Degraded,
            Quality::Lost => MappingState::Lost,
        },
        landmarks: m.trusted.len() as u32,
        rms_px: m.rms_px(),
        held_frames: m.held_frames,
    }
}

/// A tire box this close to the frame's left, right or bottom edge (px)
/// is taken for cut by it.
const FRAME_CUT_PX: f32 = 2.0;

/// How far (px) the second look's box may reach beyond the first's across
/// the image and still be taken as the same tire ([`Perception::look_again`]).
const WITHIN_PX: f32 = 2.0;

/// Whether a tire's box reaches the left, right or bottom edge of the
/// frame: the frame cuts the tire there, and the mask's outline along the
/// cut is the frame's, not the tire's. Such tires get no contact point: on
/// `t09`, the tires of trucks entering a camera's view under it had their
/// contact points on the frame's bottom row, 20–55 cm off along the deck
/// at 2–4 σ, where the other points are within 0.5 σ.
fn cut_by_the_frame(b: &BoxXyxy, (width, height): (usize, usize)) -> bool {
    b.x1 <= FRAME_CUT_PX
        || b.x2 >= width as f32 - FRAME_CUT_PX
        || b.y2 >= height as f32 - FRAME_CUT_PX
}
