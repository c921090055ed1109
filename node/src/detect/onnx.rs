//! The ONNX Runtime shell: the library, sessions, model runs.
//!
//! `libonnxruntime.so` is loaded at run time from a configured path (the
//! PyPI `onnxruntime` wheel ships it for x86-64 and aarch64; see
//! `deploy/install-deps.sh`). ONNX Runtime allows one environment per
//! process: [`Runtime::load`] makes it once and hands out the same runtime
//! for the same library afterwards.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use ort::session::Session;
use ort::value::TensorRef;

use super::yolo::{
    decode, decode_mask, letterbox, DecodeParams, Detection, Layout, Letterbox, Task,
};
use super::DetectError;
use crate::image::{Mask, Region, Rgb};

/// The process's ONNX Runtime.
#[derive(Debug)]
pub struct Runtime {
    library: PathBuf,
    env: ort::environment::Environment,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

fn absolute(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    }
}

impl Runtime {
    /// Loads ONNX Runtime from `library` (once per process; a second call
    /// with another library is an error).
    pub fn load(library: &Path) -> Result<&'static Runtime, DetectError> {
        let library = absolute(library);
        let err = |message: String| DetectError::Runtime {
            path: library.clone(),
            message,
        };
        let _guard = LOADING.lock().map_err(|_| err("loader poisoned".into()))?;
        if let Some(rt) = RUNTIME.get() {
            return if rt.library == library {
                Ok(rt)
            } else {
                Err(err(format!(
                    "ONNX Runtime is already loaded from {} in this process",
                    rt.library.display()
                )))
            };
        }
        if !library.is_file() {
            return Err(err(
                "no such file (run deploy/install-deps.sh, or set the library path in the config)"
                    .into(),
            ));
        }
        let env = ort::init_from(&library)
            .map_err(|e| err(e.to_string()))?
            .with_name("deckwatch")
            .build()
            .map_err(|e| err(e.to_string()))?;
        Ok(RUNTIME.get_or_init(|| Runtime { library, env }))
    }

    /// The library this runtime was loaded from.
    pub fn library(&self) -> &Path {
        &self.library
    }
}

/// A YOLOv8 model (detection or segmentation) ready to run, with its
/// input buffer.
#[derive(Debug)]
pub struct YoloModel {
    path: PathBuf,
    session: Session,
    layout: Layout,
    input_name: String,
    output_names: Vec<String>,
    buffer: Vec<f32>,
}

/// The raw outputs of one run.
#[derive(Debug, Clone, Default)]
pub struct RawOutput {
    pub output0: Vec<f32>,
    pub protos: Vec<f32>,
}

impl YoloModel {
    /// Loads a model and checks it is a YOLOv8 model of the `task`
    /// expected, using `threads` intra-op threads.
    pub fn load(
        rt: &Runtime,
        path: &Path,
        task: Task,
        threads: usize,
    ) -> Result<Self, DetectError> {
        let err = |message: String| DetectError::Model {
            path: path.to_path_buf(),
            message,
        };
        if !path.is_file() {
            return Err(err("no such file".into()));
        }
        let session = Session::builder(&rt.env)
            .map_err(|e| err(e.to_string()))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| err(e.to_string()))?
            .commit_from_file(path)
            .map_err(|e| err(format!("not a loadable ONNX model: {e}")))?;
        let shape = |o: &ort::value::Outlet| -> Result<Vec<i64>, DetectError> {
            o.dtype()
                .tensor_shape()
                .map(|s| s.iter().copied().collect())
                .ok_or_else(|| err(format!("{} is not a tensor", o.name())))
        };
        let [input] = session.inputs() else {
            return Err(err(format!(
                "{} inputs; a YOLOv8 model has one image input",
                session.inputs().len()
            )));
        };
        let input_shape = shape(input)?;
        let outputs = session
            .outputs()
            .iter()
            .map(shape)
            .collect::<Result<Vec<_>, _>>()?;
        let (names, meta_task) = match session.metadata() {
            Ok(m) => (m.custom("names"), m.custom("task")),
            Err(_) => (None, None),
        };
        let layout = Layout::from_model(
            &input_shape,
            &outputs,
            names.as_deref(),
            meta_task.as_deref(),
        )
        .map_err(|m| err(format!("not a YOLOv8 model: {m}")))?;
        if layout.task != task {
            return Err(err(format!(
                "a {} model where a {task} model is expected",
                layout.task
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            input_name: input.name().to_string(),
            output_names: session
                .outputs()
                .iter()
                .map(|o| o.name().to_string())
                .collect(),
            session,
            layout,
            buffer: Vec::new(),
        })
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Letterboxes `region` of `img` into the model's input buffer.
    pub fn prepare(&mut self, img: &Rgb<'_>, region: Region) -> Result<Letterbox, DetectError> {
        letterbox(img, region, self.layout.input, &mut self.buffer).map_err(DetectError::Image)
    }

    /// Runs the model on the prepared input.
    pub fn infer(&mut self) -> Result<RawOutput, DetectError> {
        let err = |message: String| DetectError::Inference {
            path: self.path.clone(),
            message,
        };
        let (w, h) = self.layout.input;
        if self.buffer.len() != 3 * w * h {
            return Err(err("no input prepared".into()));
        }
        let tensor = TensorRef::from_array_view(([1usize, 3, h, w], self.buffer.as_slice()))
            .map_err(|e| err(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| err(e.to_string()))?;
        let mut raw = RawOutput::default();
        for (k, name) in self.output_names.iter().enumerate() {
            let (_, data) = outputs[name.as_str()]
                .try_extract_tensor::<f32>()
                .map_err(|e| err(format!("{name}: {e}")))?;
            if k == 0 {
                raw.output0 = data.to_vec();
            } else {
                raw.protos = data.to_vec();
            }
        }
        Ok(raw)
    }

    /// Decodes a run's detections (boxes in image coordinates).
    pub fn decode(
        &self,
        raw: &RawOutput,
        lb: &Letterbox,
        params: &DecodeParams,
    ) -> Result<Vec<Detection>, DetectError> {
        decode(&raw.output0, &self.layout, lb, params).map_err(|message| DetectError::Inference {
            path: self.path.clone(),
            message,
        })
    }

    /// Decodes a detection of `run` into its mask (segmentation models),
    /// clipped to an image of size `image`.
    pub fn mask(
        &self,
        run: &Run,
        det: &Detection,
        image: (usize, usize),
    ) -> Result<Option<Mask>, DetectError> {
        decode_mask(det, &run.output.protos, &self.layout, &run.letterbox, image).map_err(
            |message| DetectError::Inference {
                path: self.path.clone(),
                message,
            },
        )
    }

    /// The model on `region` of `img`: letterboxed, run, decoded with
    /// `params` (boxes in image coordinates), each step timed.
    pub fn run(
        &mut self,
        img: &Rgb<'_>,
        region: Region,
        params: &DecodeParams,
    ) -> Result<Run, DetectError> {
        let t0 = Instant::now();
        let letterbox = self.prepare(img, region)?;
        let prepare_ms = ms(t0);
        let t0 = Instant::now();
        let output = self.infer()?;
        let infer_ms = ms(t0);
        let t0 = Instant::now();
        let detections = self.decode(&output, &letterbox, params)?;
        Ok(Run {
            detections,
            output,
            letterbox,
            prepare_ms,
            infer_ms,
            decode_ms: ms(t0),
        })
    }

    /// Detections in `region` of `img` (boxes in image coordinates).
    pub fn detect(
        &mut self,
        img: &Rgb<'_>,
        region: Region,
        params: &DecodeParams,
    ) -> Result<Vec<Detection>, DetectError> {
        Ok(self.run(img, region, params)?.detections)
    }

    /// Detections with their masks (segmentation models).
    pub fn segment(
        &mut self,
        img: &Rgb<'_>,
        region: Region,
        params: &DecodeParams,
    ) -> Result<Vec<(Detection, Option<Mask>)>, DetectError> {
        let run = self.run(img, region, params)?;
        run.detections
            .iter()
            .map(|d| Ok((d.clone(), self.mask(&run, d, (img.width, img.height))?)))
            .collect()
    }
}

/// One run of a model on an image region ([`YoloModel::run`]): its
/// detections, what their masks are decoded from, and the milliseconds of
/// each step.
#[derive(Debug, Clone)]
pub struct Run {
    pub detections: Vec<Detection>,
    pub output: RawOutput,
    pub letterbox: Letterbox,
    pub prepare_ms: f64,
    pub infer_ms: f64,
    pub decode_ms: f64,
}

/// Milliseconds since `since`: how the stages' timings are taken.
pub fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}
