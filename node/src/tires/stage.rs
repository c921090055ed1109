//! The tire stage: from a confirmed vehicle in a frame to its tires on the
//! deck.
//!
//! Per vehicle: the tire model on the vehicle's crop (the exported models
//! take one image per run, so crops are not batched); for each tire not
//! cut by the frame, its mask (looked at again on a crop around the tire
//! where the vehicle crop's mask is coarse, [`SecondPass`]); its contact
//! point ([`contact_point_on`], snapped to the image's tire–road edge);
//! contacts on another tire's mask left out ([`contact_on_another`]); each
//! point mapped to the deck with its covariance; the far side's tires left
//! out ([`super::side`]); the rest tracked within their vehicle and
//! numbered front to rear ([`super::track`]).

use std::time::Instant;

use deckwatch_proto::message::{StageTimings, TireObservation, WorldPoint};
use serde::{Deserialize, Serialize};

use super::contact::{contact_point_on, ContactPoint, EdgeSnap};
use super::hidden::contact_on_another;
use super::track::{TireSighting, TireTracks, VehicleMotion};
use crate::deck::mapping::DeckMapping;
use crate::detect::onnx::{ms, Run, YoloModel};
use crate::detect::yolo::{DecodeParams, Detection};
use crate::detect::DetectError;
use crate::image::{BoxXyxy, Mask, Region, Rgb};

/// Settings of the tire stage: the `[tires]` section of the node's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TireParams {
    /// Vehicle crops for the tire model grow the box by this share of its
    /// size on each side (default 0.1).
    pub crop_margin: f32,
    /// Uncertainty of a contact pixel (1σ, pixels, each axis), beside the
    /// mask's own (default 1.5).
    pub contact_sigma_px: f64,
    /// Uncertainty of a contact pixel from the mask's coarseness (1σ, in
    /// prototype cells, default 1): the mask is decoded from prototypes at
    /// a quarter of the tire model's input, so a cell spans `4 / scale`
    /// image pixels of the vehicle crop. Adds in quadrature to
    /// `contact_sigma_px`.
    pub contact_sigma_cells: f64,
    /// Run the tire model again on a crop around each tire whose mask cell
    /// spans more than this many image pixels ([`SecondPass`]; default 2,
    /// 0: never).
    pub second_pass_min_cell_px: f64,
    /// That crop grows the tire's box by this share of its size on each
    /// side (default 1).
    pub second_pass_margin: f32,
    /// Snap each mask's bottom outline to the image's tire–road edge within
    /// this share of the tire's height ([`EdgeSnap`]; default 0.1, 0:
    /// never).
    pub edge_snap_reach: f32,
    /// The rise in brightness (grey levels from one row to the next) that
    /// counts as that edge (default 4).
    pub edge_snap_min_step: f32,
    /// A tire matches its track of the previous frame within this share of
    /// its box width (default 0.6).
    pub tire_gate: f32,
    /// Publish only the tires on the side facing the camera
    /// ([`super::side`]; default true): the far side's are biased.
    pub near_side_only: bool,
    /// A contact point with another tire's mask this far below it in its
    /// column (or half as far), pixels, is hidden by that tire and left out
    /// ([`contact_on_another`]; default 2, 0 keeps them all).
    pub occlusion_probe_px: f32,
}

impl Default for TireParams {
    fn default() -> Self {
        Self {
            crop_margin: 0.1,
            contact_sigma_px: 1.5,
            contact_sigma_cells: 1.0,
            second_pass_min_cell_px: 2.0,
            second_pass_margin: 1.0,
            edge_snap_reach: 0.1,
            edge_snap_min_step: 4.0,
            tire_gate: 0.6,
            near_side_only: true,
            occlusion_probe_px: 2.0,
        }
    }
}

impl TireParams {
    /// The second look at coarse masks, unless off.
    pub fn second_pass(&self) -> Option<SecondPass> {
        (self.second_pass_min_cell_px > 0.0).then(|| SecondPass {
            min_cell_px: self.second_pass_min_cell_px,
            margin: self.second_pass_margin,
            ..SecondPass::default()
        })
    }

    /// The edge snap, unless off.
    pub fn edge_snap(&self) -> Option<EdgeSnap> {
        (self.edge_snap_reach > 0.0).then(|| EdgeSnap {
            reach: self.edge_snap_reach,
            min_step: self.edge_snap_min_step,
            ..EdgeSnap::default()
        })
    }
}

/// The tire model run again on a crop around one tire, when the vehicle
/// crop's mask is coarse: the model sees the vehicle crop at its input size
/// (160 px), so a truck 800 px wide gives mask cells of 20 image pixels,
/// while a crop around the tire alone gives cells of a few pixels. The tire
/// found again there (the detection that overlaps it most, IoU ≥
/// `min_iou`) replaces it; one that is not found keeps the first mask. It
/// costs a tire-model run per tire; crops tighter than 3× the box lose the
/// tire's context and now and then err by metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondPass {
    /// Look again only where a mask cell spans more image pixels than this.
    pub min_cell_px: f64,
    /// The crop grows the tire's box by this share of its size on each
    /// side.
    pub margin: f32,
    /// The detection found again must overlap the first this much (IoU).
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

/// A confirmed vehicle track matched in this frame.
#[derive(Debug, Clone, Copy)]
pub struct LiveVehicle {
    pub id: u64,
    pub bbox: BoxXyxy,
    pub score: f32,
    pub class: usize,
    /// The track's velocity, pixels a frame.
    pub velocity: (f32, f32),
}

/// A tire box this close to the frame's left, right or bottom edge (px)
/// is taken for cut by it.
const FRAME_CUT_PX: f32 = 2.0;

/// How far (px) the second look's box may reach beyond the first's across
/// the image and still be taken as the same tire ([`TireStage::look_again`]).
const WITHIN_PX: f32 = 2.0;

/// A tire found in this frame, before the near-side test.
#[derive(Debug, Clone)]
struct FoundTire {
    score: f32,
    sighting: TireSighting,
    /// Contact point, OpenCV pixels.
    pixel: [f64; 2],
    world: Option<WorldPoint>,
}

/// The tire stage of one camera, with its model and tire tracks.
pub struct TireStage {
    params: TireParams,
    decode: DecodeParams,
    second_pass: Option<SecondPass>,
    snap: Option<EdgeSnap>,
    model: YoloModel,
    tracks: TireTracks,
}

impl TireStage {
    /// The stage with tire segmenter `model`, decoded with `decode`.
    pub fn new(model: YoloModel, decode: DecodeParams, params: TireParams) -> Self {
        Self {
            second_pass: params.second_pass(),
            snap: params.edge_snap(),
            tracks: TireTracks::new(params.tire_gate),
            params,
            decode,
            model,
        }
    }

    /// The tires of vehicle `v` in frame `frame` (image `img`, deck mapping
    /// `mapping`), front axle first; `None` when the vehicle's crop is
    /// empty. Adds its time to `t`'s tire stages.
    pub fn vehicle(
        &mut self,
        img: &Rgb<'_>,
        mapping: &DeckMapping,
        frame: u64,
        v: &LiveVehicle,
        t: &mut StageTimings,
    ) -> Result<Option<Vec<TireObservation>>, DetectError> {
        let Some(region) = Region::around(&v.bbox, self.params.crop_margin, img.width, img.height)
        else {
            return Ok(None);
        };
        let run = self.model.run(img, region, &self.decode)?;
        t.tire_model += run.prepare_ms + run.infer_ms + run.decode_ms;
        let centre = ((v.bbox.x1 + v.bbox.x2) / 2.0, (v.bbox.y1 + v.bbox.y2) / 2.0);
        let travel = mapping.travel_direction(v.velocity, centre);
        let motion = VehicleMotion {
            centre,
            travel,
            world_travel: mapping.world_direction(travel, (centre.0, v.bbox.y2)),
        };
        let cell_px = self.model.layout().cell_px(&run.letterbox);
        let mut found = self.contacts(img, mapping, &run, cell_px, travel, t)?;

        let t0 = Instant::now();
        // The σ of the vehicle crop's cell, also for points found again
        // closer: near a camera their error does not shrink with the finer
        // cell.
        let sigma2 = self.params.contact_sigma_px.powi(2)
            + (self.params.contact_sigma_cells * cell_px).powi(2);
        for ft in &mut found {
            let [u, v] = ft.pixel;
            ft.world = mapping
                .map(u, v, [[sigma2, 0.0], [0.0, sigma2]])
                .map(|p| WorldPoint {
                    x: p.x,
                    y: p.y,
                    cov: p.cov,
                });
            ft.sighting.world = ft.world.as_ref().map(|w| [w.x, w.y]);
        }
        if self.params.near_side_only {
            found = self.near_side(v.id, mapping, found);
        }
        let sightings: Vec<TireSighting> = found.iter().map(|ft| ft.sighting).collect();
        let ids = self.tracks.assign(v.id, frame, motion, &sightings);
        let side = mapping.camera_side();
        let mut obs: Vec<TireObservation> = found
            .iter()
            .zip(ids)
            .map(|(ft, (tire, axle))| TireObservation {
                tire,
                axle,
                side,
                confidence: ft.score,
                pixel: ft.pixel,
                time_ns: None,
                world: ft.world,
            })
            .collect();
        obs.sort_by_key(|o| o.axle);
        t.world += ms(t0);
        Ok(Some(obs))
    }

    /// Keeps the tire tracks of the vehicle tracks `known` still knows.
    pub fn retain(&mut self, known: impl Fn(u64) -> bool) {
        self.tracks.retain(known);
    }

    /// The contact points of a vehicle crop's tires (`run`), in the order
    /// found, not yet on the deck: tires cut by the frame, without a mask
    /// or a contact point, or whose contact is on another tire, left out.
    fn contacts(
        &mut self,
        img: &Rgb<'_>,
        mapping: &DeckMapping,
        run: &Run,
        cell_px: f64,
        travel: (f32, f32),
        t: &mut StageTimings,
    ) -> Result<Vec<FoundTire>, DetectError> {
        let dims = (img.width, img.height);
        let mut found: Vec<(f32, ContactPoint, BoxXyxy, usize)> = Vec::new();
        // Every tire's mask, for the contacts hidden by another tire.
        let mut masks: Vec<Mask> = Vec::new();
        for d in &run.detections {
            if cut_by_the_frame(&d.bbox, dims) {
                continue;
            }
            // A coarse tire's first mask is decoded only when the second
            // look does not find it again.
            let mut mask = None;
            if let Some(sp) = self.second_pass.filter(|sp| cell_px > sp.min_cell_px) {
                let t0 = Instant::now();
                mask = self.look_again(img, &d.bbox, &sp)?;
                t.tire_model += ms(t0);
            }
            if mask.is_none() {
                let t0 = Instant::now();
                mask = self.model.mask(run, d, dims)?;
                t.masks += ms(t0);
            }
            let t0 = Instant::now();
            // The contact rule's tangent is the road's direction under the
            // tire, not the vehicle box's motion: near a camera the box
            // grows and leaves the image, and its centre's line to the
            // vanishing point is not the tire's.
            let at = ((d.bbox.x1 + d.bbox.x2) / 2.0, d.bbox.y2);
            let road = mapping.road_direction(at).unwrap_or(travel);
            let cp = mask
                .as_ref()
                .and_then(|m| contact_point_on(m, road, self.snap.as_ref().map(|s| (img, s))));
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
        Ok(found
            .into_iter()
            .map(|(score, cp, bbox, _)| {
                let (u, v) = cp.opencv();
                FoundTire {
                    score,
                    sighting: TireSighting {
                        edge: (cp.u, cp.v),
                        width: bbox.x2 - bbox.x1,
                        world: None,
                    },
                    pixel: [f64::from(u), f64::from(v)],
                    world: None,
                }
            })
            .collect())
    }

    /// The tire model on a crop around `tire` ([`SecondPass`]): the mask
    /// of the detection that overlaps it most; `None` when no detection
    /// overlaps it enough.
    fn look_again(
        &mut self,
        img: &Rgb<'_>,
        tire: &BoxXyxy,
        sp: &SecondPass,
    ) -> Result<Option<Mask>, DetectError> {
        let Some(region) = Region::around(tire, sp.margin, img.width, img.height) else {
            return Ok(None);
        };
        let run = self.model.run(img, region, &self.decode)?;
        let best = run
            .detections
            .iter()
            .map(|d| (d.bbox.iou(tire), d))
            .filter(|(iou, _)| *iou >= sp.min_iou)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, d)) = best else {
            return Ok(None);
        };
        // Within the first box across the image, the second is the same
        // tire, and may end short of its bottom (a box ending above a
        // half-hidden tire's bottom cuts its mask there): the mask is
        // decoded down to the lower of the two. Not otherwise: near a
        // camera the first box (coarse cells) often reaches 10–20 px below
        // the tire.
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
            return self.model.mask(&run, &deeper, dims);
        }
        self.model.mask(&run, d, dims)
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
        let near = self.tracks.near_side(vehicle, &lateral);
        tires
            .into_iter()
            .zip(near)
            .filter_map(|(ft, near)| near.then_some(ft))
            .collect()
    }
}

/// Whether a tire's box reaches the left, right or bottom edge of the
/// frame: the frame cuts the tire there, and the mask's outline along the
/// cut is the frame's, not the tire's, so such tires get no contact point.
fn cut_by_the_frame(b: &BoxXyxy, (width, height): (usize, usize)) -> bool {
    b.x1 <= FRAME_CUT_PX
        || b.x2 >= width as f32 - FRAME_CUT_PX
        || b.y2 >= height as f32 - FRAME_CUT_PX
}
