#!/usr/bin/env python3
"""Training recipe for deckwatch's two models, on simulator data, offline, on CPU.

Steps (each can be run alone; `all` runs them in order):

  dataset   deckwatch-sim labels -> WORK/data (seeded; checksum written)
  recover   the committed ONNX models -> the weights of the stage they were
            exported from, for `train` to go on from (not part of `all`)
  train     ultralytics, from the yaml (no pretrained weights), resumable
  val       ultralytics val on the held-out split -> metrics
  export    ONNX -> models/vehicle-det.onnx, models/tire-seg.onnx
  check     the ONNX models in onnxruntime on Table 5.1 test renders
            (t07 cameras 4 and 6, t09 all cameras): recall of visible tires
  quantize  static int8 (QDQ) copies of the ONNX models, calibrated on the
            training split -> models/*-int8.onnx; then `val --int8` and
            `check --int8` measure them beside the fp32 files, and
            `speed` times both in onnxruntime (not part of `all`)

Everything writes under WORK (default: $DECKWATCH_TRAIN or ~/deckwatch-train),
outside the repository; only the ONNX files and models/metrics.json are meant
to be committed.
"""

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MODELS = REPO / "models"

# Dataset: the "labels" domain of the simulator's RNG is disjoint from every
# render domain, and scenes are random placements, never the Table 5.1
# presets; this seed is additionally unused by any test or preset render.
LABEL_SEED = 1001
SCENES = 800
WIDTH, HEIGHT = 1280, 720
VAL_EVERY = 10

# Training runs in stages: stage 1 from the yaml (random weights), every
# later stage a fresh schedule (warm-up, decay, mosaic closing) that starts
# from the previous stage's last weights. A stage is one ultralytics run
# (resumable on its own); stages let a CPU-bound budget be spent in pieces
# without changing what an earlier, already-exported stage was.
# `exported` is the stage the committed ONNX file was exported from; `recover`
# rebuilds that stage's weights from it, so that a later stage can start from
# the committed model when its training runs are gone.
VEHICLE = dict(name="vehicle-det", cfg="yolov8n.yaml", data="vehicles", imgsz=320, stages=[25, 20, 25], batch=16,
               exported=3)
TIRE = dict(name="tire-seg", cfg="yolov8n-seg.yaml", data="tires", imgsz=160, stages=[30, 25, 30], batch=16,
            exported=3)
SEED = 0


def work_dir() -> Path:
    return Path(os.environ.get("DECKWATCH_TRAIN", Path.home() / "deckwatch-train")).resolve()


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def offline_env() -> None:
    w = work_dir()
    for k, v in {
        "YOLO_OFFLINE": "1",
        "YOLO_AUTOINSTALL": "False",
        "YOLO_CONFIG_DIR": str(w / "yolo-config"),
        "MPLCONFIGDIR": str(w / "mpl-config"),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
    }.items():
        os.environ.setdefault(k, v)
        if k.endswith("DIR"):
            Path(os.environ[k]).mkdir(parents=True, exist_ok=True)


def sim_binary() -> Path:
    subprocess.run(["cargo", "build", "--release", "-p", "deckwatch-sim"], cwd=REPO, check=True)
    return REPO / "target" / "release" / "deckwatch-sim"


def tree_checksum(root: Path) -> str:
    """SHA-256 over (relative path, bytes) of every file, in path order,
    leaving out data.yaml (it holds the absolute path of the data set)."""
    h = hashlib.sha256()
    for p in sorted(x for x in root.rglob("*") if x.is_file() and x.name != "data.yaml"):
        h.update(str(p.relative_to(root)).encode())
        h.update(b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


def step_dataset(args) -> None:
    data = work_dir() / "data"
    if data.exists():
        shutil.rmtree(data)
    sim = sim_binary()
    cmd = [str(sim), "labels", "--out", str(data), "--count", str(args.scenes), "--seed", str(LABEL_SEED),
           "--width", str(WIDTH), "--height", str(HEIGHT), "--val-every", str(VAL_EVERY)]
    log(" ".join(cmd))
    subprocess.run(cmd, check=True)
    digest = tree_checksum(data)
    (work_dir() / "dataset.sha256").write_text(digest + "\n")
    log(f"dataset checksum {digest}")


def model_spec(which: str) -> dict:
    return {"vehicle": VEHICLE, "tire": TIRE}[which]


def run_dir(spec: dict, stage: int | None = None) -> Path:
    """The run directory of a stage (1-based; default: the last stage)."""
    stage = len(spec["stages"]) if stage is None else stage
    suffix = "" if stage == 1 else f"-s{stage}"
    return work_dir() / "runs" / (spec["name"] + suffix)


def final_weights(spec: dict) -> Path:
    return run_dir(spec) / "weights" / "last.pt"


def stage_done(run: Path, epochs: int) -> bool:
    """A stage is done when its results table has all its epochs."""
    results = run / "results.csv"
    if not results.exists():
        return False
    return len(results.read_text().strip().splitlines()) - 1 >= epochs


RECOVERED = "recovered.json"
# Images whose activations set the recovered batch-norm statistics.
CALIBRATION_IMAGES = 64


def step_recover(args) -> None:
    """Rebuilds the training weights of the stage a committed ONNX file was
    exported from (`exported`), so that training can go on from the committed
    model once its runs are gone.

    The export fuses each convolution with its batch norm (W' = W*g/s,
    b' = beta - g*m/s); g and W cannot be told apart again, so the rebuilt
    model takes W' as its convolution and a batch norm that gives back the
    fused function exactly in eval mode: with m and v the mean and variance
    of the convolution's output over training images, running statistics
    (m, v), weight sqrt(v + eps) and bias b' + m. The same choice keeps train
    mode, which normalises with batch statistics, close to it. The rebuilt
    model is checked against the ONNX file in onnxruntime; the optimiser's
    state is not recoverable, so the next stage starts a fresh schedule, as
    every stage does."""
    offline_env()
    import ast

    import cv2
    import numpy as np
    import onnx
    import torch
    from onnx import numpy_helper
    from ultralytics.nn.modules import Conv
    from ultralytics.nn.tasks import DetectionModel, SegmentationModel

    for which in args.models:
        spec = model_spec(which)
        onnx_path = MODELS / f"{spec['name']}.onnx"
        run = run_dir(spec, spec["exported"])
        last = run / "weights" / "last.pt"
        if last.exists() and not (run / RECOVERED).exists():
            raise SystemExit(f"{last}: a trained run of stage {spec['exported']} exists; recover replaces only its own")
        if not onnx_path.is_file():
            raise SystemExit(f"{onnx_path}: no such model to recover from")
        proto = onnx.load(str(onnx_path))
        meta = {p.key: p.value for p in proto.metadata_props}
        if "names" not in meta:
            raise SystemExit(f"{onnx_path}: no class names in its metadata (not an ultralytics export)")
        names = ast.literal_eval(meta["names"])
        fused = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in proto.graph.initializer}
        kind = SegmentationModel if spec["cfg"].endswith("-seg.yaml") else DetectionModel
        torch.manual_seed(SEED)
        model = kind(spec["cfg"], nc=len(names), verbose=False).float().eval()
        model.names = names

        # Every state entry must come from the file: straight (plain
        # convolutions, the head's last layers, DFL, the mask prototypes'
        # upsampling), or from a fused convolution (conv + bn).
        state = model.state_dict()
        convs = {name: m for name, m in model.named_modules() if isinstance(m, Conv) and hasattr(m, "bn")}
        taken, missing = set(), []
        with torch.no_grad():
            for name, m in convs.items():
                w, b = fused.get(f"{name}.conv.weight"), fused.get(f"{name}.conv.bias")
                if w is None or b is None or w.shape != m.conv.weight.shape:
                    continue  # its state entries stay untaken: missing below
                m.conv.weight.copy_(w)
                # The fused function exactly, before calibration: bn(z) = z + b'.
                m.bn.running_mean.zero_()
                m.bn.running_var.fill_(1.0)
                m.bn.weight.fill_((1.0 + m.bn.eps) ** 0.5)
                m.bn.bias.copy_(b)
                taken.update(f"{name}.{k}" for k in ("conv.weight", "bn.weight", "bn.bias", "bn.running_mean",
                                                     "bn.running_var", "bn.num_batches_tracked"))
            for key, t in state.items():
                if key in taken:
                    continue
                if key in fused and fused[key].shape == t.shape:
                    t.copy_(fused[key])
                    taken.add(key)
                elif not key.endswith("num_batches_tracked"):
                    missing.append(key)
        if missing:
            raise SystemExit(f"{onnx_path}: no fused weights for {len(missing)} entries of {spec['cfg']}, "
                             f"e.g. {missing[:5]}")

        # Batch-norm statistics from the training images the stage saw.
        size = spec["imgsz"]
        images = sorted((work_dir() / "data" / spec["data"] / "images" / "train").glob("*.png"))[:CALIBRATION_IMAGES]
        if not images:
            raise SystemExit(f"no training images under {work_dir() / 'data' / spec['data']}: run `dataset` first")
        batch = torch.from_numpy(np.concatenate([letterbox(cv2.imread(str(p))[:, :, ::-1], size)[0] for p in images]))
        sums = {name: [0.0, 0.0, 0] for name in convs}
        hooks = []
        for name, m in convs.items():
            def hook(_mod, _inp, out, acc=sums[name]):
                z = out.double()
                acc[0] = acc[0] + z.sum(dim=(0, 2, 3))
                acc[1] = acc[1] + (z * z).sum(dim=(0, 2, 3))
                acc[2] += z.shape[0] * z.shape[2] * z.shape[3]
            hooks.append(m.conv.register_forward_hook(hook))
        with torch.no_grad():
            for i in range(0, len(batch), 16):
                model(batch[i:i + 16])
        for h in hooks:
            h.remove()
        with torch.no_grad():
            for name, m in convs.items():
                s, ss, n = sums[name]
                mean = s / n
                var = (ss / n - mean * mean).clamp(min=0.0)
                bias = m.bn.bias.double().clone()
                m.bn.running_mean.copy_(mean.float())
                m.bn.running_var.copy_(var.float())
                m.bn.weight.copy_((var + m.bn.eps).sqrt().float())
                m.bn.bias.copy_((bias + mean).float())

        # The rebuilt model must compute what the ONNX file computes.
        sess = ort_session(onnx_path)
        worst = 0.0
        with torch.no_grad():
            for x in batch[:8]:
                want = sess.run(None, {sess.get_inputs()[0].name: x[None].numpy()})
                # eval mode: (output0, raw) for detect, ((output0, protos), raw) for seg
                got = model(x[None])[0]
                got = list(got) if isinstance(got, (tuple, list)) else [got]
                for w, g in zip(want, got):
                    worst = max(worst, float(np.abs(w - g.numpy()).max() / max(1.0, np.abs(w).max())))
        if worst > 1e-4:
            raise SystemExit(f"{onnx_path}: the rebuilt model differs from the file by {worst:.2e} (relative)")

        last.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"model": model, "train_args": {"data": str(work_dir() / "data" / spec["data"] / "data.yaml"),
                                                   "imgsz": size, "task": meta.get("task")}}, last)
        record = {"onnx": str(onnx_path.relative_to(REPO)),
                  "onnx_sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
                  "calibration_images": len(images), "max_relative_difference": worst}
        (run / RECOVERED).write_text(json.dumps(record, indent=2) + "\n")
        log(f"{spec['name']} stage {spec['exported']}: recovered from {onnx_path.name} into {last} "
            f"(largest relative difference to onnxruntime {worst:.1e})")


def step_train(args) -> None:
    offline_env()
    from ultralytics import YOLO

    for which in args.models:
        spec = model_spec(which)
        # A recovered stage and those before it are in its weights already.
        first = 1
        if (run_dir(spec, spec["exported"]) / RECOVERED).exists():
            first = spec["exported"] + 1
            log(f"{spec['name']}: stages 1-{spec['exported']} recovered from the committed model")
        for stage, epochs in enumerate(spec["stages"], start=1):
            if stage < first:
                continue
            run = run_dir(spec, stage)
            last = run / "weights" / "last.pt"
            if stage_done(run, epochs) and not args.restart:
                log(f"{spec['name']} stage {stage}: done ({epochs} epochs)")
                continue
            if last.exists() and not args.restart:
                log(f"{spec['name']} stage {stage}: resuming from {last}")
                YOLO(str(last)).train(resume=True)
                continue
            # `pretrained` is what ultralytics initialises the weights from:
            # nothing (random) for stage 1, the previous stage's for the rest.
            if stage == 1:
                start, init = spec["cfg"], False
            else:
                start = str(run_dir(spec, stage - 1) / "weights" / "last.pt")
                init = start
            log(f"{spec['name']} stage {stage}: {epochs} epochs at {spec['imgsz']} px from {start}")
            YOLO(start).train(
                data=str(work_dir() / "data" / spec["data"] / "data.yaml"),
                imgsz=spec["imgsz"], epochs=epochs, batch=spec["batch"],
                device=args.device, workers=0, amp=False, pretrained=init, seed=SEED, deterministic=True,
                project=str(work_dir() / "runs"), name=run.name, exist_ok=True,
                plots=False, val=False, verbose=False,
            )


def step_val(args) -> None:
    offline_env()
    from ultralytics import YOLO

    metrics_path = MODELS / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    for which in args.models:
        spec = model_spec(which)
        weights = onnx_path(spec, args) if args.onnx or args.int8 else final_weights(spec)
        task = "segment" if spec["cfg"].endswith("-seg.yaml") else "detect"
        r = YOLO(str(weights), task=task).val(
            data=str(work_dir() / "data" / spec["data"] / "data.yaml"), imgsz=spec["imgsz"],
            device=args.device, workers=0, split="val", plots=False, verbose=False,
            batch=1 if weights.suffix == ".onnx" else spec["batch"],
            project=str(work_dir() / "runs"), name=run_dir(spec).name + "-val", exist_ok=True,
        )
        m = {"box": {"P": r.box.mp, "R": r.box.mr, "mAP50": r.box.map50, "mAP50-95": r.box.map}}
        if hasattr(r, "seg"):
            m["mask"] = {"P": r.seg.mp, "R": r.seg.mr, "mAP50": r.seg.map50, "mAP50-95": r.seg.map}
        key = "val-int8" if args.int8 else ("val-onnx" if args.onnx else "val")
        metrics.setdefault(spec["name"], {})[key] = m
        log(f"{spec['name']}: {json.dumps(m)}")
    digest = work_dir() / "dataset.sha256"
    if digest.exists():
        metrics["dataset_sha256"] = digest.read_text().strip()
    metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")


def step_export(args) -> None:
    offline_env()
    from ultralytics import YOLO

    for which in args.models:
        spec = model_spec(which)
        weights = final_weights(spec)
        out = YOLO(str(weights)).export(format="onnx", imgsz=spec["imgsz"], simplify=True, dynamic=False)
        dest = MODELS / f"{spec['name']}.onnx"
        shutil.copyfile(out, dest)
        log(f"{dest}: {dest.stat().st_size / 1e6:.1f} MB")


# ---------------------------------------------------------------- check step


def ort_session(path: Path):
    """An onnxruntime CPU session with one intra-op thread (the node's setting)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def letterbox(rgb, size):
    """Letterboxes an RGB uint8 image into a [1, 3, size, size] float32 tensor.

    The rule is deckwatch's (node/src/detect/yolo.rs), exactly: scale
    s = min(size/w, size/h), resized size floor(w*s + 0.5) x floor(h*s + 0.5)
    centred (floor) on grey 114, bilinear samples at (x + 0.5) * w/w' - 0.5
    clamped to the image, RGB / 255, in float32 with the same operation order,
    so that the Rust node feeds the model the same tensor."""
    import math
    import numpy as np

    h, w = rgb.shape[:2]
    s = min(size / w, size / h)
    nw = min(max(int(math.floor(w * s + 0.5)), 1), size)
    nh = min(max(int(math.floor(h * s + 0.5)), 1), size)
    left, top = (size - nw) // 2, (size - nh) // 2

    def taps(n_dst, n_src):
        ratio = np.float32(n_src) / np.float32(n_dst)
        src = ((np.arange(n_dst, dtype=np.float32) + np.float32(0.5)) * ratio - np.float32(0.5))
        src = np.clip(src, np.float32(0), np.float32(n_src - 1))
        i0 = np.floor(src).astype(np.int64)
        return i0, np.minimum(i0 + 1, n_src - 1), (src - i0.astype(np.float32)).astype(np.float32)

    x0, x1, fx = taps(nw, w)
    y0, y1, fy = taps(nh, h)
    img = rgb.astype(np.float32)
    one = np.float32(1)
    fx3 = fx[None, :, None]
    top_v = img[y0][:, x0] * (one - fx3) + img[y0][:, x1] * fx3
    bot_v = img[y1][:, x0] * (one - fx3) + img[y1][:, x1] * fx3
    fy3 = fy[:, None, None]
    resized = (top_v * (one - fy3) + bot_v * fy3) / np.float32(255)
    out = np.full((size, size, 3), np.float32(114) / np.float32(255), dtype=np.float32)
    out[top:top + nh, left:left + nw] = resized
    x = out.transpose(2, 0, 1)[None]
    return np.ascontiguousarray(x), s, left, top


def crop_region(box, margin, width, height):
    """Whole pixels around a box grown by `margin` of its size (deckwatch's Region::around)."""
    import math

    x1, y1, x2, y2 = box
    mx, my = margin * (x2 - x1), margin * (y2 - y1)
    cx1, cy1 = max(0, math.floor(x1 - mx)), max(0, math.floor(y1 - my))
    cx2, cy2 = min(width, max(0, math.ceil(x2 + mx))), min(height, max(0, math.ceil(y2 + my)))
    return cx1, cy1, cx2, cy2


def nms(boxes, scores, iou):
    import numpy as np

    order = np.argsort(-scores, kind="stable")
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        xx1 = np.maximum(boxes[i, 0], boxes[order[1:], 0])
        yy1 = np.maximum(boxes[i, 1], boxes[order[1:], 1])
        xx2 = np.minimum(boxes[i, 2], boxes[order[1:], 2])
        yy2 = np.minimum(boxes[i, 3], boxes[order[1:], 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        area = lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        union = area(boxes[[i]]) + area(boxes[order[1:]]) - inter
        order = order[1:][inter / np.maximum(union, 1e-9) <= iou]
    return keep


def step_check(args) -> None:
    import cv2
    import numpy as np

    sim = sim_binary()
    renders = work_dir() / "check"
    jobs = [("t07", [4, 6]), ("t09", list(range(16)))]
    for scen, cams in jobs:
        out = renders / scen
        if not (out / "truth.csv").exists():
            subprocess.run([str(sim), "render", "--scenario", scen, "--cameras", ",".join(map(str, cams)),
                            "--out", str(out)], check=True)
    veh = ort_session(onnx_path(VEHICLE, args))
    tire = ort_session(onnx_path(TIRE, args))
    vsize, tsize = VEHICLE["imgsz"], TIRE["imgsz"]
    results = {}
    for scen, cams in jobs:
        for cam in cams:
            d = renders / scen / f"cam{cam:02d}"
            truth = {}
            with open(d / "truth_pixels.csv") as f:
                next(f)
                for line in f:
                    c = line.strip().split(",")
                    if c[11] == "1":
                        truth.setdefault(int(c[0]), []).append((float(c[8]), float(c[9])))
            cap = cv2.VideoCapture(str(d / "video.h264"))
            frame_no, seen, found = 0, 0, 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                pts = truth.get(frame_no, [])
                frame_no += 1
                if not pts:
                    continue
                tires = []
                rgb = img[:, :, ::-1]
                for d in vehicle_boxes(veh, rgb, vsize):
                    cx1, cy1, cx2, cy2 = crop_region(d["box"], 0.1, rgb.shape[1], rgb.shape[0])
                    if cx2 - cx1 < 8 or cy2 - cy1 < 8:
                        continue
                    for t in vehicle_boxes(tire, rgb[cy1:cy2, cx1:cx2], tsize, seg=True):
                        a, b, c2, e = t["box"]
                        tires.append((a + cx1, b + cy1, c2 + cx1, e + cy1))
                for (u, v) in pts:
                    seen += 1
                    # The contact point is on the tire's outline: a tire box
                    # grown by 2 px must contain it.
                    if any(a - 2 <= u <= c2 + 2 and b - 2 <= v <= e + 2 for (a, b, c2, e) in tires):
                        found += 1
            results[f"{scen}/cam{cam:02d}"] = {"visible": seen, "detected": found,
                                               "recall": found / seen if seen else None}
            log(f"{scen} cam{cam:02d}: {found}/{seen} visible tires detected")
    metrics_path = MODELS / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    metrics["check-int8" if args.int8 else "check"] = results
    metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")


def vehicle_boxes(session, rgb, size, seg=False, conf=0.5, iou=0.7):
    """YOLOv8 detections on an RGB image: dicts with box (x1, y1, x2, y2 in the
    image's edge coordinates), score, class and, for seg models, the mask
    coefficients; one label per box, class-agnostic NMS, best first."""
    import numpy as np

    x, s, left, top = letterbox(rgb, size)
    out = session.run(None, {session.get_inputs()[0].name: x})[0][0]  # [4+nc(+32), N]
    n_extra = 32 if seg else 0
    nc = out.shape[0] - 4 - n_extra
    cls = out[4:4 + nc]
    scores = cls.max(axis=0)
    classes = cls.argmax(axis=0)
    keep = np.nonzero(scores >= conf)[0]
    if keep.size == 0:
        return []
    b = out[:4, keep].T
    xyxy = np.stack([b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2], 1)
    res = []
    for i in nms(xyxy, scores[keep], iou):
        x1, y1, x2, y2 = (float(v) for v in xyxy[i])
        res.append({
            "box": ((x1 - left) / s, (y1 - top) / s, (x2 - left) / s, (y2 - top) / s),
            "score": float(scores[keep][i]),
            "class": int(classes[keep][i]),
            "coefficients": out[4 + nc:, keep[i]].tolist() if seg else [],
        })
    return res


# ------------------------------------------------------------ int8 models

# Training images the int8 activation ranges are calibrated on (spread over
# the split).
QUANT_IMAGES = 200


def onnx_path(spec: dict, args) -> Path:
    """The committed ONNX file of a model, or its int8 copy with --int8."""
    return MODELS / (spec["name"] + ("-int8" if getattr(args, "int8", False) else "") + ".onnx")


def step_quantize(args) -> None:
    import cv2
    import onnx
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    for which in args.models:
        spec = model_spec(which)
        src = MODELS / f"{spec['name']}.onnx"
        dst = onnx_path(spec, argparse.Namespace(int8=True))
        images = sorted((work_dir() / "data" / spec["data"] / "images" / "train").glob("*.png"))
        if not images:
            sys.exit(f"no training images under {work_dir() / 'data'}: run the dataset step first")
        pick = images[:: max(1, len(images) // QUANT_IMAGES)][:QUANT_IMAGES]

        class Reader(CalibrationDataReader):
            def __init__(self):
                self.files = iter(pick)

            def get_next(self):
                f = next(self.files, None)
                if f is None:
                    return None
                return {"images": letterbox(cv2.imread(str(f))[:, :, ::-1], spec["imgsz"])[0]}

        pre = work_dir() / f"{spec['name']}-preprocessed.onnx"
        quant_pre_process(str(src), str(pre))
        model = onnx.load(str(pre))
        # The head's decoding (box distribution, sigmoid scores, the concat of
        # boxes in pixels with scores in 0-1, the mask prototypes' output)
        # stays in float: one int8 scale cannot hold both ranges. Its
        # convolutions are quantized like the rest.
        head = max(int(n.name.split("/")[1].split(".")[1]) for n in model.graph.node
                   if n.name.startswith("/model.") and n.name.split("/")[1].split(".")[1].isdigit())
        exclude = [n.name for n in model.graph.node
                   if n.name.startswith(f"/model.{head}/") and n.op_type != "Conv"]
        quantize_static(str(pre), str(dst), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=exclude)
        # Keep the export's metadata (names, task, imgsz, stride): the node checks it.
        q, orig = onnx.load(str(dst)), onnx.load(str(src))
        del q.metadata_props[:]
        q.metadata_props.extend(orig.metadata_props)
        onnx.save(q, str(dst))
        log(f"{dst}: {dst.stat().st_size / 1e6:.1f} MB, calibrated on {len(pick)} training images, "
            f"{len(exclude)} head nodes left in float")


def step_speed(args) -> None:
    """Median milliseconds per run of each model, fp32 and int8, one thread."""
    import numpy as np

    metrics_path = MODELS / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    rng = np.random.default_rng(0)
    for which in args.models:
        spec = model_spec(which)
        x = rng.random((1, 3, spec["imgsz"], spec["imgsz"]), dtype=np.float32)
        sessions = {k: ort_session(onnx_path(spec, argparse.Namespace(int8=k == "int8"))) for k in ("fp32", "int8")}
        times = {k: [] for k in sessions}
        for _ in range(5):
            for k in sessions:
                sessions[k].run(None, {"images": x})
        for _ in range(args.runs):
            for k, sess in sessions.items():  # interleaved
                t = time.perf_counter()
                sess.run(None, {"images": x})
                times[k].append(1e3 * (time.perf_counter() - t))
        res = {k: float(np.median(v)) for k, v in times.items()}
        metrics.setdefault(spec["name"], {})["ms_per_run"] = res
        log(f"{spec['name']}: fp32 {res['fp32']:.2f} ms, int8 {res['int8']:.2f} ms (median of {args.runs}, "
            f"one thread, interleaved)")
    metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("step", choices=["dataset", "recover", "train", "val", "export", "check", "quantize", "speed",
                                    "all"])
    p.add_argument("--onnx", action="store_true", help="val: the committed ONNX files instead of the weights")
    p.add_argument("--int8", action="store_true", help="val, check: the int8 ONNX files")
    p.add_argument("--runs", type=int, default=200, help="speed: timed runs of each model")
    p.add_argument("--models", nargs="+", default=["vehicle", "tire"], choices=["vehicle", "tire"])
    p.add_argument("--scenes", type=int, default=SCENES)
    p.add_argument("--restart", action="store_true", help="train from scratch even if a run exists")
    p.add_argument("--device", default="cpu", help="torch device for train and val: cpu (default) or a GPU index such as 0")
    args = p.parse_args()
    steps = ["dataset", "train", "val", "export", "check"] if args.step == "all" else [args.step]
    for s in steps:
        log(f"step {s}")
        globals()[f"step_{s}"](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
