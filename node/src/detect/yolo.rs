//! YOLOv8 around the model run: layout, letterbox, decoding, NMS, masks.
//!
//! Coordinates: boxes are in *edge* pixel coordinates, as YOLO labels and
//! ultralytics use them — pixel `(i, j)` covers `[i, i+1) × [j, j+1)`, so
//! its centre is `(i + 0.5, j + 0.5)`. Subtract 0.5 for the OpenCV
//! convention of the rest of deckwatch (centre of the top-left pixel at
//! `(0, 0)`).
//!
//! Letterboxing (specified exactly, so that the recipe's Python check and
//! this code feed the model the same tensor): scale `s = min(W/w, H/h)` for
//! a `w × h` image region and a `W × H` input, resized size
//! `⌊w·s + ½⌋ × ⌊h·s + ½⌋`, placed at `(⌊(W − w′)/2⌋, ⌊(H − h′)/2⌋)` on grey
//! 114; each resized pixel is the bilinear sample of the region at
//! `(x + ½)·w/w′ − ½` (clamped to the region), RGB, divided by 255, planar
//! (`[1, 3, H, W]`).

use std::fmt;

use crate::image::{greedy_nms, BoxXyxy, Mask, Region, Rgb};

/// What a YOLOv8 model predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// Boxes and classes: `output0 [1, 4 + nc, N]`.
    Detect,
    /// Plus 32 mask coefficients per box (`output0 [1, 4 + nc + 32, N]`)
    /// and prototypes `output1 [1, 32, H/4, W/4]`.
    Segment,
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Task::Detect => "detect",
            Task::Segment => "segment",
        })
    }
}

/// The shape of a YOLOv8 model's input and outputs, as data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    pub task: Task,
    /// Network input width and height.
    pub input: (usize, usize),
    /// Class names, by index.
    pub classes: Vec<String>,
    /// Candidate boxes per image (`N`).
    pub candidates: usize,
    /// Mask coefficients per box (0 for detection).
    pub mask_dim: usize,
    /// Prototype width and height (segmentation), `input / 4`.
    pub proto: (usize, usize),
}

/// Mask coefficients of YOLOv8-seg.
pub const MASK_DIM: usize = 32;

impl Layout {
    /// Rows of `output0`: box (4), class scores, mask coefficients.
    pub fn rows(&self) -> usize {
        4 + self.classes.len() + self.mask_dim
    }

    /// Image pixels spanned by one prototype cell of a mask decoded from
    /// an input placed by `lb` (the masks' resolution on the image).
    pub fn cell_px(&self, lb: &Letterbox) -> f64 {
        self.input.0 as f64 / self.proto.0.max(1) as f64 / lb.scale
    }

    /// The layout a model's shapes and metadata describe, checked for
    /// consistency. `input` is the input's shape, `outputs` the outputs'
    /// in order; `names` is ultralytics' `names` metadata
    /// (`{0: 'car', 1: 'truck'}`), `task` its `task` metadata.
    pub fn from_model(
        input: &[i64],
        outputs: &[Vec<i64>],
        names: Option<&str>,
        task: Option<&str>,
    ) -> Result<Self, String> {
        let [1, 3, h, w] = input else {
            return Err(format!(
                "input shape {input:?}: expected [1, 3, H, W] (one RGB image, static size)"
            ));
        };
        if *h <= 0 || *w <= 0 || h % 32 != 0 || w % 32 != 0 {
            return Err(format!(
                "input shape {input:?}: H and W must be positive multiples of 32"
            ));
        }
        let (h, w) = (*h as usize, *w as usize);
        let task = match (task, outputs.len()) {
            (Some("detect"), 1) | (None, 1) => Task::Detect,
            (Some("segment"), 2) | (None, 2) => Task::Segment,
            (t, n) => {
                return Err(format!(
                    "task {:?} with {n} outputs: expected a YOLOv8 detect model (1 output) or segment model (2 outputs)",
                    t.unwrap_or("(none)")
                ))
            }
        };
        let classes = match names {
            Some(n) => parse_names(n)?,
            None => Vec::new(),
        };
        let [1, rows, n] = outputs[0].as_slice() else {
            return Err(format!(
                "output0 shape {:?}: expected [1, 4 + classes{}, N]",
                outputs[0],
                if task == Task::Segment { " + 32" } else { "" }
            ));
        };
        let mask_dim = if task == Task::Segment { MASK_DIM } else { 0 };
        let nc = (*rows as usize)
            .checked_sub(4 + mask_dim)
            .filter(|&nc| nc > 0 && *rows > 0)
            .ok_or_else(|| format!("output0 has {rows} rows: too few for a {task} model"))?;
        let classes = if classes.is_empty() {
            (0..nc).map(|i| format!("class{i}")).collect()
        } else if classes.len() != nc {
            return Err(format!(
                "metadata names {} classes but output0 has {nc} class rows",
                classes.len()
            ));
        } else {
            classes
        };
        // Strides 8, 16, 32: one candidate per cell of each grid.
        let expected = (h / 8) * (w / 8) + (h / 16) * (w / 16) + (h / 32) * (w / 32);
        if *n as usize != expected {
            return Err(format!(
                "output0 has {n} candidates; a {w}×{h} YOLOv8 input gives {expected}"
            ));
        }
        let proto = if task == Task::Segment {
            let want = [1, MASK_DIM as i64, (h / 4) as i64, (w / 4) as i64];
            if outputs[1].as_slice() != want {
                return Err(format!(
                    "output1 shape {:?}: expected prototypes {want:?}",
                    outputs[1]
                ));
            }
            (w / 4, h / 4)
        } else {
            (0, 0)
        };
        Ok(Self {
            task,
            input: (w, h),
            classes,
            candidates: *n as usize,
            mask_dim,
            proto,
        })
    }
}

/// Parses ultralytics' `names` metadata, a Python dict literal
/// `{0: 'dump_truck', 1: 'box_truck'}`, into names by index.
pub fn parse_names(s: &str) -> Result<Vec<String>, String> {
    let body = s
        .trim()
        .strip_prefix('{')
        .and_then(|b| b.strip_suffix('}'))
        .ok_or_else(|| format!("names metadata {s:?} is not a {{index: 'name'}} dict"))?;
    let mut out: Vec<(usize, String)> = Vec::new();
    let mut rest = body.trim();
    while !rest.is_empty() {
        let (key, after) = rest
            .split_once(':')
            .ok_or_else(|| format!("names metadata {s:?}: missing ':'"))?;
        let idx: usize = key
            .trim()
            .parse()
            .map_err(|_| format!("names metadata {s:?}: bad index {key:?}"))?;
        let after = after.trim_start();
        let quote = after
            .chars()
            .next()
            .filter(|c| *c == '\'' || *c == '"')
            .ok_or_else(|| format!("names metadata {s:?}: name of {idx} is not quoted"))?;
        let end = after[1..]
            .find(quote)
            .ok_or_else(|| format!("names metadata {s:?}: unterminated name of {idx}"))?;
        out.push((idx, after[1..1 + end].to_string()));
        rest = after[end + 2..].trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    out.sort_by_key(|x| x.0);
    for (k, (i, _)) in out.iter().enumerate() {
        if *i != k {
            return Err(format!("names metadata {s:?}: indices are not 0, 1, 2, …"));
        }
    }
    Ok(out.into_iter().map(|x| x.1).collect())
}

/// How an image region was placed in the network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f64,
    /// Padding left and top, input pixels.
    pub left: usize,
    pub top: usize,
    /// The region's origin in the image.
    pub origin: (usize, usize),
}

impl Letterbox {
    /// Input (edge) coordinates → image (edge) coordinates.
    pub fn to_image(&self, x: f32, y: f32) -> (f32, f32) {
        (
            ((f64::from(x) - self.left as f64) / self.scale + self.origin.0 as f64) as f32,
            ((f64::from(y) - self.top as f64) / self.scale + self.origin.1 as f64) as f32,
        )
    }

    /// Image (edge) coordinates → input (edge) coordinates.
    pub fn to_input(&self, x: f32, y: f32) -> (f32, f32) {
        (
            ((f64::from(x) - self.origin.0 as f64) * self.scale + self.left as f64) as f32,
            ((f64::from(y) - self.origin.1 as f64) * self.scale + self.top as f64) as f32,
        )
    }
}

/// Letterboxes `region` of `img` into `out` (resized to `3 × H × W`, reused
/// between calls) for a `W × H` input; see the module docs for the rule.
pub fn letterbox(
    img: &Rgb<'_>,
    region: Region,
    input: (usize, usize),
    out: &mut Vec<f32>,
) -> Result<Letterbox, String> {
    let (iw, ih) = input;
    if region.width == 0
        || region.height == 0
        || region.x + region.width > img.width
        || region.y + region.height > img.height
    {
        return Err(format!(
            "region {region:?} is not inside the {}×{} image",
            img.width, img.height
        ));
    }
    let s = (iw as f64 / region.width as f64).min(ih as f64 / region.height as f64);
    let nw = ((region.width as f64 * s + 0.5).floor() as usize).clamp(1, iw);
    let nh = ((region.height as f64 * s + 0.5).floor() as usize).clamp(1, ih);
    let (left, top) = ((iw - nw) / 2, (ih - nh) / 2);
    let plane = iw * ih;
    out.clear();
    out.resize(3 * plane, 114.0 / 255.0);
    // Source columns and weights, once per row.
    let (rx, ry) = (
        region.width as f32 / nw as f32,
        region.height as f32 / nh as f32,
    );
    let taps = |d: usize, ratio: f32, n: usize| -> (usize, usize, f32) {
        let s = ((d as f32 + 0.5) * ratio - 0.5).clamp(0.0, (n - 1) as f32);
        let i0 = s.floor() as usize;
        (i0, (i0 + 1).min(n - 1), s - i0 as f32)
    };
    let cols: Vec<(usize, usize, f32)> = (0..nw).map(|x| taps(x, rx, region.width)).collect();
    let stride = img.width * 3;
    for y in 0..nh {
        let (y0, y1, fy) = taps(y, ry, region.height);
        let row0 = &img.data[(region.y + y0) * stride..][..stride];
        let row1 = &img.data[(region.y + y1) * stride..][..stride];
        let base = (top + y) * iw + left;
        for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
            let (a, b) = ((region.x + x0) * 3, (region.x + x1) * 3);
            for c in 0..3 {
                let top_v = f32::from(row0[a + c]) * (1.0 - fx) + f32::from(row0[b + c]) * fx;
                let bot_v = f32::from(row1[a + c]) * (1.0 - fx) + f32::from(row1[b + c]) * fx;
                out[c * plane + base + x] = (top_v * (1.0 - fy) + bot_v * fy) / 255.0;
            }
        }
    }
    Ok(Letterbox {
        scale: s,
        left,
        top,
        origin: (region.x, region.y),
    })
}

/// One detection, in image coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub bbox: BoxXyxy,
    pub score: f32,
    pub class: usize,
    /// Mask coefficients (segmentation models).
    pub coefficients: Vec<f32>,
}

/// Thresholds of decoding (thesis defaults: confidence 0.5, NMS IoU 0.7).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeParams {
    pub confidence: f32,
    pub iou: f32,
    /// Classes kept (all when empty).
    pub classes: Vec<usize>,
    pub max_detections: usize,
}

impl Default for DecodeParams {
    fn default() -> Self {
        Self {
            confidence: 0.5,
            iou: 0.7,
            classes: Vec::new(),
            max_detections: 300,
        }
    }
}

/// Decodes `output0` (`[1, rows, N]`, row-major): each candidate gets its
/// best allowed class (one label per box); those at or above the
/// confidence go through class-agnostic NMS (a vehicle scored as two kinds
/// of truck is one vehicle), best first; boxes are mapped back to the image.
pub fn decode(
    out0: &[f32],
    layout: &Layout,
    lb: &Letterbox,
    p: &DecodeParams,
) -> Result<Vec<Detection>, String> {
    let (rows, n) = (layout.rows(), layout.candidates);
    if out0.len() != rows * n {
        return Err(format!(
            "output0 has {} values; the layout needs {rows} × {n}",
            out0.len()
        ));
    }
    let nc = layout.classes.len();
    let at = |r: usize, i: usize| out0[r * n + i];
    let mut cands: Vec<(f32, usize, usize)> = Vec::new();
    for i in 0..n {
        let mut best = (f32::NEG_INFINITY, 0);
        for c in 0..nc {
            if !p.classes.is_empty() && !p.classes.contains(&c) {
                continue;
            }
            let s = at(4 + c, i);
            if s > best.0 {
                best = (s, c);
            }
        }
        if best.0 >= p.confidence {
            cands.push((best.0, best.1, i));
        }
    }
    // Best first; equal scores in candidate order.
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)));
    let boxes: Vec<BoxXyxy> = cands
        .iter()
        .map(|&(_, _, i)| {
            let (cx, cy, w, h) = (at(0, i), at(1, i), at(2, i), at(3, i));
            BoxXyxy {
                x1: cx - w / 2.0,
                y1: cy - h / 2.0,
                x2: cx + w / 2.0,
                y2: cy + h / 2.0,
            }
        })
        .collect();
    let mut out = Vec::new();
    for k in greedy_nms(&boxes, p.iou, p.max_detections) {
        let (score, class, i) = cands[k];
        let b = boxes[k];
        let (x1, y1) = lb.to_image(b.x1, b.y1);
        let (x2, y2) = lb.to_image(b.x2, b.y2);
        out.push(Detection {
            bbox: BoxXyxy { x1, y1, x2, y2 },
            score,
            class,
            coefficients: (0..layout.mask_dim).map(|m| at(4 + nc + m, i)).collect(),
        });
    }
    Ok(out)
}

/// Decodes a detection's mask from the prototypes (`[32, H/4, W/4]`,
/// row-major), only inside its box: the mask logit (coefficients ·
/// prototypes) is interpolated bilinearly at each image pixel's centre
/// (proto cell `k` covers input pixels `4k .. 4k + 4`) and squashed by the
/// sigmoid. `image` is the image's size, to clip the box.
pub fn decode_mask(
    det: &Detection,
    protos: &[f32],
    layout: &Layout,
    lb: &Letterbox,
    image: (usize, usize),
) -> Result<Option<Mask>, String> {
    let (pw, ph) = layout.proto;
    let md = layout.mask_dim;
    if md == 0 || det.coefficients.len() != md {
        return Err("mask decoding needs a segmentation model's coefficients".into());
    }
    if protos.len() != md * pw * ph {
        return Err(format!(
            "prototypes have {} values; the layout needs {md} × {ph} × {pw}",
            protos.len()
        ));
    }
    let b = &det.bbox;
    let x0 = b.x1.max(0.0).round() as usize;
    let y0 = b.y1.max(0.0).round() as usize;
    let x1 = (b.x2.max(0.0).round() as usize).min(image.0);
    let y1 = (b.y2.max(0.0).round() as usize).min(image.1);
    if x1 <= x0 || y1 <= y0 {
        return Ok(None);
    }
    let region = Region {
        x: x0,
        y: y0,
        width: x1 - x0,
        height: y1 - y0,
    };
    // Proto cells the box needs, with one cell of margin for interpolation.
    let to_proto = |x: f32, y: f32| {
        let (ix, iy) = lb.to_input(x, y);
        (ix / 4.0 - 0.5, iy / 4.0 - 0.5)
    };
    let (qa, qb) = (
        to_proto(x0 as f32, y0 as f32),
        to_proto(x1 as f32, y1 as f32),
    );
    let cx0 = (qa.0.floor().max(0.0) as usize).min(pw - 1);
    let cy0 = (qa.1.floor().max(0.0) as usize).min(ph - 1);
    let cx1 = (qb.0.ceil().max(0.0) as usize + 1).min(pw - 1);
    let cy1 = (qb.1.ceil().max(0.0) as usize + 1).min(ph - 1);
    let (gw, gh) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let mut logit = vec![0f32; gw * gh];
    for (m, &c) in det.coefficients.iter().enumerate() {
        let plane = &protos[m * pw * ph..][..pw * ph];
        for gy in 0..gh {
            let row = &plane[(cy0 + gy) * pw + cx0..][..gw];
            for (l, &v) in logit[gy * gw..][..gw].iter_mut().zip(row) {
                *l += c * v;
            }
        }
    }
    // The letterbox is axis-aligned: interpolation taps per column and per
    // row, once.
    let tap = |q: f32, lo: usize, hi: usize, n: usize| {
        let q = q.clamp(lo as f32, hi as f32) - lo as f32;
        let a = q.floor() as usize;
        (a, (a + 1).min(n - 1), q - a as f32)
    };
    let cols: Vec<(usize, usize, f32)> = (x0..x1)
        .map(|x| tap(to_proto(x as f32 + 0.5, 0.0).0, cx0, cx1, gw))
        .collect();
    let mut prob = Vec::with_capacity(region.width * region.height);
    for y in y0..y1 {
        let (ay, by, fy) = tap(to_proto(0.0, y as f32 + 0.5).1, cy0, cy1, gh);
        let (top_row, bot_row) = (&logit[ay * gw..][..gw], &logit[by * gw..][..gw]);
        for &(ax, bx, fx) in &cols {
            let top = top_row[ax] * (1.0 - fx) + top_row[bx] * fx;
            let bot = bot_row[ax] * (1.0 - fx) + bot_row[bx] * fx;
            let v = top * (1.0 - fy) + bot * fy;
            prob.push(1.0 / (1.0 + (-v).exp()));
        }
    }
    Ok(Some(Mask { region, prob }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ultralytics_names() {
        assert_eq!(
            parse_names("{0: 'dump_truck', 1: 'box_truck', 2: 'car'}").unwrap(),
            vec!["dump_truck", "box_truck", "car"]
        );
        assert_eq!(parse_names("{0: \"tire\"}").unwrap(), vec!["tire"]);
        assert!(parse_names("{1: 'a'}").is_err());
        assert!(parse_names("[0, 1]").is_err());
        assert!(parse_names("{0: tire}").is_err());
    }

    #[test]
    fn layouts_are_checked_against_shapes() {
        let det = Layout::from_model(
            &[1, 3, 320, 320],
            &[vec![1, 7, 2100]],
            Some("{0: 'a', 1: 'b', 2: 'c'}"),
            Some("detect"),
        )
        .unwrap();
        assert_eq!(det.classes.len(), 3);
        assert_eq!(det.rows(), 7);
        let seg = Layout::from_model(
            &[1, 3, 160, 160],
            &[vec![1, 37, 525], vec![1, 32, 40, 40]],
            Some("{0: 'tire'}"),
            Some("segment"),
        )
        .unwrap();
        assert_eq!((seg.mask_dim, seg.proto), (32, (40, 40)));
        // A detector where a segmenter is expected, wrong counts, bad input.
        assert!(Layout::from_model(
            &[1, 3, 320, 320],
            &[vec![1, 7, 2100]],
            None,
            Some("segment")
        )
        .is_err());
        assert!(Layout::from_model(&[1, 3, 320, 320], &[vec![1, 7, 2000]], None, None).is_err());
        assert!(Layout::from_model(
            &[1, 3, 320, 320],
            &[vec![1, 7, 2100]],
            Some("{0: 'a'}"),
            None
        )
        .is_err());
        assert!(Layout::from_model(&[1, 3, -1, -1], &[vec![1, 7, 2100]], None, None).is_err());
        assert!(Layout::from_model(
            &[1, 3, 160, 160],
            &[vec![1, 37, 525], vec![1, 32, 80, 80]],
            None,
            None
        )
        .is_err());
    }

    #[test]
    fn letterbox_places_and_maps_back() {
        // A 8×4 image into 8×8: scale 1, 2 rows of padding above.
        let data: Vec<u8> = (0..8 * 4 * 3).map(|i| (i % 251) as u8).collect();
        let img = Rgb::new(8, 4, &data).unwrap();
        let mut out = Vec::new();
        let lb = letterbox(&img, Region::whole(&img), (8, 8), &mut out).unwrap();
        assert_eq!((lb.scale, lb.left, lb.top), (1.0, 0, 2));
        assert_eq!(out.len(), 3 * 64);
        assert!((out[0] - 114.0 / 255.0).abs() < 1e-7);
        // Scale 1 copies pixels: row 0 of the image is input row 2.
        for x in 0..8 {
            for c in 0..3 {
                let want = f32::from(data[x * 3 + c]) / 255.0;
                assert!((out[c * 64 + 2 * 8 + x] - want).abs() < 1e-6);
            }
        }
        assert_eq!(lb.to_image(3.0, 2.0), (3.0, 0.0));
        assert_eq!(lb.to_input(3.0, 0.0), (3.0, 2.0));
        // A sub-region halved: its origin maps to the padding's corner.
        let region = Region {
            x: 2,
            y: 0,
            width: 4,
            height: 4,
        };
        let lb = letterbox(&img, region, (2, 2), &mut out).unwrap();
        assert_eq!((lb.scale, lb.left, lb.top), (0.5, 0, 0));
        assert_eq!(lb.to_image(0.0, 0.0), (2.0, 0.0));
        assert!(letterbox(
            &img,
            Region {
                x: 6,
                y: 0,
                width: 4,
                height: 4
            },
            (2, 2),
            &mut out
        )
        .is_err());
    }

    fn layout(nc: usize, n: usize) -> Layout {
        Layout {
            task: Task::Detect,
            input: (64, 64),
            classes: (0..nc).map(|i| format!("c{i}")).collect(),
            candidates: n,
            mask_dim: 0,
            proto: (0, 0),
        }
    }

    #[test]
    fn decode_keeps_the_best_of_overlapping_boxes_whatever_their_class() {
        // Three candidates: two overlapping (IoU ≈ 0.82) of different
        // classes, one apart; one below the confidence.
        let cands = [
            // cx, cy, w, h, score c0, score c1
            [20.0, 20.0, 10.0, 10.0, 0.9, 0.1],
            [20.5, 20.0, 10.0, 10.0, 0.2, 0.95],
            [50.0, 50.0, 8.0, 8.0, 0.6, 0.0],
            [10.0, 50.0, 8.0, 8.0, 0.4, 0.3],
        ];
        let n = cands.len();
        let mut out0 = vec![0f32; 6 * n];
        for (i, c) in cands.iter().enumerate() {
            for r in 0..6 {
                out0[r * n + i] = c[r];
            }
        }
        let lb = Letterbox {
            scale: 0.5,
            left: 0,
            top: 4,
            origin: (100, 0),
        };
        let d = decode(&out0, &layout(2, n), &lb, &DecodeParams::default()).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].class, d[0].score), (1, 0.95));
        assert_eq!(d[1].class, 0);
        // (50 − 4) / 0.5 … back in the image.
        assert!((d[1].bbox.x1 - (100.0 + 46.0 / 0.5)).abs() < 1e-4);
        assert!((d[1].bbox.y1 - (46.0 - 4.0) / 0.5).abs() < 1e-4);
        // A class filter drops class 1: the class-0 box survives instead.
        let only0 = DecodeParams {
            classes: vec![0],
            ..DecodeParams::default()
        };
        let d = decode(&out0, &layout(2, n), &lb, &only0).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].class, d[0].score), (0, 0.9));
        assert!(decode(&out0[1..], &layout(2, n), &lb, &DecodeParams::default()).is_err());
    }

    #[test]
    fn masks_follow_the_prototypes_inside_the_box_only() {
        // One prototype channel that is +8 on the left half of a 16×16
        // input (4×4 protos), −8 on the right; coefficient 1.
        let mut layout = layout(1, 1);
        layout.task = Task::Segment;
        layout.input = (16, 16);
        layout.mask_dim = 32;
        layout.proto = (4, 4);
        let mut protos = vec![0f32; 32 * 16];
        for y in 0..4 {
            for x in 0..4 {
                protos[y * 4 + x] = if x < 2 { 8.0 } else { -8.0 };
            }
        }
        let mut coefficients = vec![0f32; 32];
        coefficients[0] = 1.0;
        let det = Detection {
            bbox: BoxXyxy {
                x1: 2.0,
                y1: 2.0,
                x2: 14.0,
                y2: 10.0,
            },
            score: 0.9,
            class: 0,
            coefficients,
        };
        let lb = Letterbox {
            scale: 1.0,
            left: 0,
            top: 0,
            origin: (0, 0),
        };
        let m = decode_mask(&det, &protos, &layout, &lb, (16, 16))
            .unwrap()
            .unwrap();
        assert_eq!(
            m.region,
            Region {
                x: 2,
                y: 2,
                width: 12,
                height: 8
            }
        );
        assert!(m.at(3, 5) > 0.99 && m.at(12, 5) < 0.01);
        // The logit crosses zero between proto cells 1 and 2 (centres at
        // input x = 6 and 10): at x = 8, i.e. between pixels 7 and 8.
        assert!(m.at(7, 5) > 0.5 && m.at(8, 5) < 0.5);
        assert_eq!(m.at(0, 0), 0.0);
        assert_eq!(m.at(15, 5), 0.0);
    }
}
