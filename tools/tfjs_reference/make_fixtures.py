"""Write the TF.js reference fixtures for tests/stages/detect/tfjs/test_graph.py (needs Node; never run by tests).

    (cd tools/tfjs_reference && npm ci)        # @tensorflow/tfjs, pure-JS CPU backend
    .venv/bin/python tools/tfjs_reference/make_fixtures.py

Inputs, all 512x512 RGB uint8 (stored as PNG) so the comparison is of the model and not of a resize:
  render_a, render_b  simulator views (scenes 11 and 12) picked, among views aimed at furniture, for the
                      highest plausible-label score (picked with the torch runner; the reference is TF.js)
  noise               seeded uniform noise
  gradient            ramps, rings and hard edges
plus render_small, render_a's pose at 320x240: TF.js resizes it to 512x512 (tf.image.resizeBilinear,
default args, as human does) before the model, so it checks `centernet_raw` end to end, and resize.npz:
tf.image.resizeBilinear of a small image in all three modes.

Per input <name>.npz holds the TF.js outputs: detections (100, 6); wh (128, 128, 4); keypoints as
kp_max (128, 128, max over classes) and kp_val at the fixed flat indices kp_idx (keeping the files small).
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from stages.detect.assets import NPM_VERSION, centernet_model_json  # noqa: E402
from stages.detect.centernet_model import COCO_LABELS, DETECTIONS, KEYPOINTS, OUTPUTS, WH, load_centernet  # noqa: E402
from tools.reference_check import FIXTURES, INDOOR_LABELS  # noqa: E402

KP_SAMPLES = 8192
SIZE = 512
RESIZE_SIZES = ((61, 45), (50, 83), (24, 32), (1, 7))
RESIZE_MODES = {"legacy": (False, False), "align": (True, False), "half": (False, True)}


def candidate_poses(scene, grid) -> list:
    """Poses 1.4 to 3 m from each object, facing it, on free cells; deterministic order."""
    from stages.sim.kinematics import Pose

    poses = []
    for obj in sorted(scene.objects, key=lambda o: o.object_id):
        ox, _, oz = obj.position
        for d in (1.4, 2.0, 2.8):
            for k in range(8):
                a = k * math.pi / 4
                x, z = ox + d * math.cos(a), oz + d * math.sin(a)
                if grid.navigable(x, z):
                    poses.append((obj.category, Pose(x, z, math.atan2(-(ox - x), -(oz - z)), -0.12)))
    return poses


def best_render(seed: int, model, exclude: str | None = None) -> tuple[np.ndarray, dict]:
    """The view of scene `seed` with the highest indoor-label score (torch runner; label not `exclude`)."""
    from stages.detect.centernet_model import centernet_raw
    from stages.sim.assets.catalogue import load_catalogue
    from stages.sim.render import CameraConfig, Renderer
    from stages.sim.scenegen import generate_scene
    from stages.sim.scenes import navgrid_of

    scene = generate_scene(seed, load_catalogue())
    grid = navgrid_of(scene)
    renderer = Renderer(scene, CameraConfig(SIZE, SIZE), threads=2)
    indoor = [COCO_LABELS.index(label) for label in INDOOR_LABELS if label != exclude]
    best = (-1.0, None, None, None)
    for category, pose in candidate_poses(scene, grid)[::3]:
        rgb = renderer.render(pose, masks=False).rgb
        det = centernet_raw(model, rgb)
        ok = np.isin(det[:, 5].astype(int), indoor)
        score = float(det[ok, 4].max()) if ok.any() else 0.0
        if score > best[0]:
            best = (score, rgb, pose, (category, COCO_LABELS[int(det[ok][np.argmax(det[ok, 4]), 5])]))
    score, rgb, pose, (category, label) = best
    info = {"scene_seed": seed, "pose": [pose.x, pose.z, pose.yaw, pose.pitch], "aimed_at": category,
            "torch_best_label": label, "torch_best_score": score}
    return rgb, info


def render_at(seed: int, pose_xyzp: list[float], size: tuple[int, int]) -> np.ndarray:
    from stages.sim.assets.catalogue import load_catalogue
    from stages.sim.kinematics import Pose
    from stages.sim.render import CameraConfig, Renderer
    from stages.sim.scenegen import generate_scene

    scene = generate_scene(seed, load_catalogue())
    return Renderer(scene, CameraConfig(size[1], size[0]), threads=2).render(Pose(*pose_xyzp), masks=False).rgb


def gradient_image() -> np.ndarray:
    """Smooth ramps, rings, a checkerboard and saturated blocks: exercises 0 and 255 and hard edges."""
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    r = np.hypot(x - 300, y - 200)
    img = np.stack([x / (SIZE - 1) * 255, y / (SIZE - 1) * 255, 127.5 + 127.5 * np.sin(r / 9.0)], axis=-1)
    img[40:140, 350:480] = (255, 255, 255)
    img[380:470, 40:200] = (0, 0, 0)
    checker = ((x // 16 + y // 16) % 2 == 0)[..., None]
    img[300:460, 300:460] = np.where(checker[300:460, 300:460], 230.0, 20.0)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def run_node(job: dict, tmp: Path) -> dict:
    if shutil.which("node") is None:
        sys.exit("error: node not found (install Node.js 20)")
    if not (HERE / "node_modules" / "@tensorflow" / "tfjs").exists():
        sys.exit(f"error: run `npm ci` in {HERE} first")
    (tmp / "job.json").write_text(json.dumps(job))
    got = subprocess.run(["node", "reference.js", str(tmp / "job.json")], cwd=HERE, capture_output=True, text=True)
    print(got.stdout.strip())
    if got.returncode != 0:
        sys.exit(f"error: node reference.js failed:\n{got.stderr[-2000:]}")
    return json.loads((Path(job["out_dir"]) / "shapes.json").read_text())


def read_f32(path: Path, shape: list[int]) -> np.ndarray:
    return np.fromfile(path, dtype="<f4").reshape(shape)


def main() -> int:
    model = load_centernet()
    FIXTURES.mkdir(parents=True, exist_ok=True)
    images: dict[str, np.ndarray] = {}
    info: dict[str, dict] = {}
    images["render_a"], info["render_a"] = best_render(11, model)
    images["render_b"], info["render_b"] = best_render(12, model, exclude=info["render_a"]["torch_best_label"])
    images["noise"] = np.random.default_rng(1234).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    info["noise"] = {"kind": "uniform noise, numpy default_rng(1234).integers(0, 256)"}
    images["gradient"] = gradient_image()
    info["gradient"] = {"kind": "ramps, rings, checkerboard, saturated blocks"}
    small = render_at(11, info["render_a"]["pose"], (240, 320))
    info["render_small"] = {**info["render_a"], "size": [240, 320], "resized_by": "tf.image.resizeBilinear"}
    resize_src = np.random.default_rng(7).integers(0, 256, (48, 64, 3), dtype=np.uint8)

    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        inputs = []
        for name, rgb in [*images.items(), ("render_small", small)]:
            rgb.astype(np.float32).tofile(tmp / f"{name}.f32")
            entry = {"name": name, "file": str(tmp / f"{name}.f32"), "shape": [1, *rgb.shape]}
            if rgb.shape[:2] != (SIZE, SIZE):
                entry["resize"] = [SIZE, SIZE]
            inputs.append(entry)
        resize_src.astype(np.float32).tofile(tmp / "resize_src.f32")
        resizes = [{"name": f"{mode}_{h}x{w}", "file": str(tmp / "resize_src.f32"), "shape": [1, 48, 64, 3],
                    "size": [h, w], "alignCorners": ac, "halfPixelCenters": hp}
                   for mode, (ac, hp) in RESIZE_MODES.items() for h, w in RESIZE_SIZES]
        job = {"model": str(centernet_model_json()), "outputs": list(OUTPUTS), "inputs": inputs,
               "resizes": resizes, "out_dir": str(tmp / "out")}
        shapes = run_node(job, tmp)
        out = tmp / "out"
        kp_idx = np.sort(np.random.default_rng(2024).choice(128 * 128 * 80, KP_SAMPLES, replace=False)).astype(np.int32)
        for name in [*images, "render_small"]:
            got = {o: read_f32(out / f"{name}.{o.replace('/', '_')}.f32", shapes[f"{name}.{o.replace('/', '_')}"])
                   for o in OUTPUTS}
            kp = got[KEYPOINTS][0]
            arrays = {"detections": got[DETECTIONS][0]}
            if name != "render_small":
                arrays.update(wh=got[WH][0], kp_max=kp.max(axis=-1), kp_idx=kp_idx, kp_val=kp.reshape(-1)[kp_idx])
            np.savez_compressed(FIXTURES / f"{name}.npz", **arrays)
            top = arrays["detections"][0]
            print(f"{name}: top detection {COCO_LABELS[int(top[5])]} {top[4]:.3f}")
        for name, rgb in [*images.items(), ("render_small", small)]:
            cv2.imwrite(str(FIXTURES / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        np.savez_compressed(FIXTURES / "resize.npz", src=resize_src,
                            **{r["name"]: read_f32(out / f"{r['name']}.f32", shapes[r["name"]])[0] for r in resizes})
        model_sha = hashlib.sha256(centernet_model_json().with_suffix(".bin").read_bytes()).hexdigest()
        meta = {"generator": "tools/tfjs_reference/make_fixtures.py", "tfjs": shapes["tfjs"],
                "tfjs_backend": shapes["backend"], "human": NPM_VERSION, "centernet_bin_sha256": model_sha,
                "kp_samples": KP_SAMPLES, "images": info,
                "resize_modes": {k: {"alignCorners": a, "halfPixelCenters": h} for k, (a, h) in RESIZE_MODES.items()}}
        (FIXTURES / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    total = sum(p.stat().st_size for p in FIXTURES.iterdir())
    print(f"fixtures in {FIXTURES}: {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
