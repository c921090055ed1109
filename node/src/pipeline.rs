//! One frame in, one `tires` message out: the stages composed.
//!
//! [`Pipeline::process`] is pure with respect to I/O — the frame and its
//! times come in, the message goes out, all state (the deck mapper, the
//! vehicle tracker, the tire tracks) lives in the [`Pipeline`] — so the
//! daemon, the tests and the benchmark run the same code.
//!
//! Per frame:
//!
//! 1. **deck** ([`DeckStage`]) — landmarks tracked, the pixel→deck mapping
//!    fitted ([`crate::deck::mapping`]);
//! 2. **vehicles** — the vehicle model on the whole frame
//!    ([`YoloModel::run`]), appearance and Deep SORT ([`crate::track`]);
//!    while no vehicle is tracked, skipped unless the motion test
//!    ([`crate::motion`]) finds the deck changed;
//! 3. **tires** — for each confirmed vehicle seen in this frame, its tires
//!    on the deck ([`TireStage`]).

use std::time::Instant;

use deckwatch_proto::message::{StageTimings, TireObservation, TiresMessage, VehicleObservation};
use deckwatch_proto::CameraConfig;

use crate::deck::mapping::{DeckMapper, DeckMapping, MapperParams};
use crate::detect::onnx::{ms, YoloModel};
use crate::detect::yolo::DecodeParams;
use crate::detect::DetectError;
use crate::frame::Frame;
use crate::image::{Region, Rgb};
use crate::motion::{MotionGate, MotionParams};
use crate::tires::stage::{LiveVehicle, TireParams, TireStage};
use crate::track::appearance::{ColourHistogram, Embedder};
use crate::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};

/// Settings of the per-frame pipeline.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PipelineParams {
    pub mapper: MapperParams,
    pub motion: MotionParams,
    /// Decoding of the vehicle model's output.
    pub vehicles: DecodeParams,
    pub deepsort: DeepSortParams,
    /// Decoding of the tire model's output.
    pub tire_decode: DecodeParams,
    pub tires: TireParams,
}

/// Why a frame could not be processed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error("frame {frame}: {message}")]
    Frame { frame: u64, message: String },
}

/// Stage 1: what must see every frame (landmark tracking follows motion
/// from frame to frame), cheap enough to run beside capture.
#[derive(Debug, Clone)]
pub struct DeckStage {
    camera: CameraConfig,
    params: MapperParams,
    mapper: Option<DeckMapper>,
}

/// One frame's stage-1 result, handed to [`Perception`].
#[derive(Debug, Clone)]
pub struct Mapped {
    pub mapping: DeckMapping,
    /// Milliseconds spent mapping.
    pub mapping_ms: f64,
}

impl DeckStage {
    pub fn new(camera: CameraConfig, params: MapperParams) -> Self {
        Self {
            camera,
            params,
            mapper: None,
        }
    }

    /// Maps one frame. The first frame also starts the landmark tracker
    /// (the camera config's landmark pixels refer to it).
    pub fn process(&mut self, img: &Rgb<'_>, frame: u64) -> Result<Mapped, PipelineError> {
        let frame_err = |message: String| PipelineError::Frame { frame, message };
        let t0 = Instant::now();
        let mapper = match &mut self.mapper {
            Some(m) => m,
            None => self.mapper.insert(
                DeckMapper::new(&self.camera, img, self.params)
                    .map_err(|e| frame_err(e.to_string()))?,
            ),
        };
        if (img.width, img.height) != (self.camera.width as usize, self.camera.height as usize) {
            return Err(frame_err(format!(
                "frame is {}x{} but camera {} is configured for {}x{}",
                img.width, img.height, self.camera.camera, self.camera.width, self.camera.height
            )));
        }
        let mapping = mapper.process(img);
        Ok(Mapped {
            mapping,
            mapping_ms: ms(t0),
        })
    }
}

/// Stage 2 for one camera, with its state: the motion test, the vehicle
/// model, Deep SORT.
pub struct Detection {
    motion: MotionParams,
    /// The motion test, run only while no vehicle is tracked (its verdict
    /// matters only then).
    gate: Option<MotionGate>,
    vehicle_decode: DecodeParams,
    vehicles: YoloModel,
    embedder: Box<dyn Embedder + Send>,
    tracker: DeepSort,
    /// Frames since the models last ran.
    since_models: u32,
}

/// Stage 2's result for one frame, handed to [`TireWork`].
#[derive(Debug, Clone, Default)]
pub struct Detected {
    /// The frame skipped the models (nothing moves on the deck and no
    /// vehicle is tracked).
    pub skipped: bool,
    /// The confirmed tracks matched in this frame.
    pub vehicles: Vec<LiveVehicle>,
    /// Every track Deep SORT still knows, lost ones included: the tire
    /// tracks of the others are dropped.
    pub known: Vec<u64>,
    /// Stage 2's timings (the motion test counts as mapping).
    pub timings: StageTimings,
}

/// Stage 3 for one camera, with its state: the tire model and the tire
/// tracks, and the message.
pub struct TireWork {
    camera: CameraConfig,
    /// The vehicle model's class names, by index.
    classes: Vec<String>,
    tires: TireStage,
}

/// Stages 2 and 3 for one camera: [`Detection`] then [`TireWork`]. The
/// daemon runs the two in different threads ([`Perception::into_parts`]);
/// the result is the same.
pub struct Perception {
    detection: Detection,
    tires: TireWork,
}

/// The camera node's per-frame processing: [`DeckStage`] then
/// [`Perception`]. The daemon runs the two in different threads
/// ([`Pipeline::into_stages`]); the result is the same.
pub struct Pipeline {
    deck: DeckStage,
    perception: Perception,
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
            deck: DeckStage::new(camera.clone(), params.mapper),
            perception: Perception {
                tires: TireWork {
                    camera,
                    classes: vehicles.layout().classes.clone(),
                    tires: TireStage::new(tires, params.tire_decode, params.tires),
                },
                detection: Detection {
                    motion: params.motion,
                    gate: params
                        .motion
                        .enabled
                        .then(|| MotionGate::new(params.motion)),
                    vehicle_decode: params.vehicles,
                    vehicles,
                    embedder: Box::new(ColourHistogram::default()),
                    tracker: DeepSort::new(params.deepsort),
                    since_models: 0,
                },
            },
        }
    }

    /// Replaces the appearance descriptor (e.g. a re-identification model).
    pub fn with_embedder(mut self, embedder: Box<dyn Embedder + Send>) -> Self {
        self.perception.detection.embedder = embedder;
        self
    }

    /// Processes one frame.
    pub fn process(&mut self, f: &Frame) -> Result<TiresMessage, PipelineError> {
        let m = self.deck.process(&f.image(), f.frame)?;
        self.perception.process(f, m)
    }

    /// The two stages, to run apart.
    pub fn into_stages(self) -> (DeckStage, Perception) {
        (self.deck, self.perception)
    }
}

impl Perception {
    /// Stages 2 and 3 of frame `f`, whose stage 1 is `mapped`.
    pub fn process(&mut self, f: &Frame, mapped: Mapped) -> Result<TiresMessage, PipelineError> {
        let d = self.detection.detect(f, &mapped.mapping)?;
        self.tires.process(f, mapped, d)
    }

    /// The two stages, to run apart.
    pub fn into_parts(self) -> (Detection, TireWork) {
        (self.detection, self.tires)
    }
}

impl TireWork {
    /// Stage 3 of frame `f`, whose stage 1 is `mapped` and stage 2 `d`:
    /// the tires of each vehicle, and the message.
    pub fn process(
        &mut self,
        f: &Frame,
        mapped: Mapped,
        d: Detected,
    ) -> Result<TiresMessage, PipelineError> {
        let img = f.image();
        let mut t = d.timings;
        t.mapping += mapped.mapping_ms;
        let mapping = mapped.mapping;
        let mut msg = TiresMessage::new(
            &self.camera.bridge,
            &self.camera.camera,
            f.frame,
            mapping.info(),
        );
        let stamp = f.stamp();
        msg.capture_ns = f.capture_ns;
        msg.gps_ns = stamp.gps_ns;
        msg.sync = stamp.sync;
        msg.gps_sigma_ns = stamp.sigma_ns;
        if d.skipped {
            msg.static_deck = true;
            msg.timings_ms = t;
            return Ok(msg);
        }
        for v in &d.vehicles {
            if let Some(mut tires) = self.tires.vehicle(&img, &mapping, f.frame, v, &mut t)? {
                for tire in &mut tires {
                    tire.time_ns = Some(self.row_time_ns(stamp.gps_ns, tire.pixel[1]));
                }
                msg.vehicles.push(self.observation(v, tires));
            }
        }
        self.tires.retain(|id| d.known.contains(&id));
        msg.timings_ms = t;
        Ok(msg)
    }

    /// When the row at `v` (pixels) of a frame stamped `frame_ns` was
    /// exposed ([`deckwatch_proto::Sensor::row_offset_ns`]).
    fn row_time_ns(&self, frame_ns: i64, v: f64) -> i64 {
        let rows = self.camera.height;
        frame_ns.saturating_add(self.camera.sensor.row_offset_ns(v, rows))
    }

    /// Vehicle `v` with its `tires` as the message carries it (box in
    /// OpenCV pixels, class by name).
    fn observation(&self, v: &LiveVehicle, tires: Vec<TireObservation>) -> VehicleObservation {
        let class = self
            .classes
            .get(v.class)
            .cloned()
            .unwrap_or_else(|| format!("class{}", v.class));
        VehicleObservation {
            track: v.id,
            class,
            confidence: v.score,
            bbox: [
                v.bbox.x1 - 0.5,
                v.bbox.y1 - 0.5,
                v.bbox.x2 - 0.5,
                v.bbox.y2 - 0.5,
            ],
            tires,
        }
    }
}

impl Detection {
    /// Stage 2 of frame `f` mapped as `mapping`: the motion test while no
    /// vehicle is tracked, then (unless it skips them) the vehicle model
    /// and Deep SORT.
    pub fn detect(&mut self, f: &Frame, mapping: &DeckMapping) -> Result<Detected, DetectError> {
        let img = f.image();
        let mut d = Detected::default();
        if self.skips_models(&img, mapping, &mut d.timings) {
            d.skipped = true;
            return Ok(d);
        }
        self.track_vehicles(&img, &mut d.timings)?;
        d.vehicles = self.live_vehicles();
        d.known = self.tracker.known_ids();
        Ok(d)
    }

    /// Whether this frame skips the models: with the motion gate, while
    /// nothing moves on the deck and no vehicle is tracked, but at least
    /// every `check_every` frames. The motion test's time counts as
    /// mapping (stage 1).
    fn skips_models(&mut self, img: &Rgb<'_>, mapping: &DeckMapping, t: &mut StageTimings) -> bool {
        let Some(gate) = self.gate.as_mut() else {
            return false;
        };
        self.since_models += 1;
        if self.tracker.tracks().is_empty() {
            let t0 = Instant::now();
            let moving = gate.update(img.into(), mapping).moving;
            t.mapping += ms(t0);
            if !moving && self.since_models < self.motion.check_every {
                return true;
            }
        } else {
            // The next test compares with the frame it is made on.
            gate.forget();
        }
        self.since_models = 0;
        false
    }

    /// Stage 2: the vehicle model on the whole frame, then Deep SORT.
    fn track_vehicles(&mut self, img: &Rgb<'_>, t: &mut StageTimings) -> Result<(), DetectError> {
        let run = self
            .vehicles
            .run(img, Region::whole(img), &self.vehicle_decode)?;
        t.preprocess = run.prepare_ms;
        t.vehicle_model = run.infer_ms;
        t.nms = run.decode_ms;
        let t0 = Instant::now();
        let boxes: Vec<_> = run.detections.iter().map(|d| d.bbox).collect();
        let features = self.embedder.embed(img, &boxes);
        let inputs = TrackInput::from_detections(&run.detections, features);
        self.tracker.update(&inputs);
        t.tracking = ms(t0);
        Ok(())
    }

    /// The confirmed vehicle tracks matched in this frame.
    fn live_vehicles(&self) -> Vec<LiveVehicle> {
        self.tracker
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
            .collect()
    }
}
