"""See the walk: a self-contained HTML 3-D player of a trial, and the same scene rendered to a video.

The scene of a C3D file (a trial as recorded, or a ``mobilebody kinematics`` output folder's ``outputs.c3d``):

- the measured markers (grey dots);
- every segment the file's model outputs hold as Vicon bones (``XXXO``/``XXXA``/``XXXL``/``XXXP``: origin and the
  anterior, lateral and proximal axis points): the long axis O→P as the bone, A and L as short frame ticks, one
  colour per model when several outputs are overlaid (Plug-in-Gait and MobileBody folders given together);
- the ground reactions: each plate's outline and, while it is loaded (> 20 N), the force vector from the COP
  (1 m per 1000 N);
- the paper's tibia device (``TIBM1``–``TIBM3``) as a triangle, where the trial has it;
- the gait events as ticks on the frame slider.

The HTML has no dependency (its JavaScript is written here: a canvas, an orbit camera, play/pause, speed, a frame
slider showing the C3D frame number as ``angles.csv`` counts it).  ``#frame=N`` in the address opens it paused at
file frame N (``&height=H``: a view H pixels high, whatever the window); the page writes what it drew into
``<pre id="status">`` (frame, projected joint centres, errors), which the tests read with headless Chromium.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..io import read_trial
from ..io._atomic import atomic_output
from ..io.vertical import to_z_up, vertical_axis
from ..kinematics.footup import TIBIA_DEVICE_MARKERS
from ..preprocess.gait import cycles, gait_events
from ..trial import Trial

__all__ = ["Scene", "scene_of", "scene_from", "write_viewer", "write_video", "project", "frame_target",
           "stills_figure", "stance_and_swing"]

_BONE = re.compile(r"^(.+)([OALP])$")
#: model colours in the order the outputs are given
_MODEL_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
_COLOUR_NAMES = ("blue", "red", "green", "purple")
#: metres of arrow per newton
FORCE_SCALE = 1.0 / 1000.0


@dataclass(frozen=True)
class Scene:
    """What the player draws, SI, +Z up, time first: markers ``(T, N, 3)``, per model its bones ``(T, B, 4, 3)``
    (O, A, L, P), the plates' corners ``(P, 4, 3)``, COP and force ``(T, P, 3)`` (NaN unloaded), events."""

    source: str
    rate: float
    first_frame: int
    marker_labels: tuple[str, ...]
    markers: np.ndarray
    models: tuple[tuple[str, tuple[str, ...], np.ndarray], ...]
    plate_corners: np.ndarray
    cop: np.ndarray
    force: np.ndarray
    events: tuple[tuple[int, str, str], ...]
    #: per side with the paper's tibia device, the indices of its three markers in ``markers``
    device: tuple[tuple[str, tuple[int, int, int]], ...] = ()

    @property
    def n_frames(self) -> int:
        return self.markers.shape[0]


def _trial(path: Path) -> Trial:
    path = Path(path)
    if path.is_dir():
        path = path / "outputs.c3d"
    trial = read_trial(path)
    return to_z_up(trial, vertical_axis(trial).axis)


def _bones_of(points: dict[str, np.ndarray], n_frames: int) -> tuple[tuple[str, ...], np.ndarray]:
    """The Vicon bones among named points (label → (T, 3)): names with all four of O/A/L/P and an origin seen at
    least once, and their points ``(T, B, 4, 3)``."""
    groups: dict[str, dict[str, np.ndarray]] = {}
    for label, values in points.items():
        match = _BONE.match(label)
        if match:
            groups.setdefault(match.group(1), {})[match.group(2)] = values
    names = tuple(sorted(n for n, parts in groups.items() if set(parts) == set("OALP")
                         and np.isfinite(parts["O"][:, 0]).any()))
    if not names:
        return (), np.zeros((n_frames, 0, 4, 3))
    return names, np.stack([np.stack([groups[n][k] for k in "OALP"], axis=1) for n in names], axis=1)


def _bones(trial: Trial) -> tuple[tuple[str, ...], np.ndarray]:
    return _bones_of({label: trial.markers[:, j] for j, label in enumerate(trial.labels)}, trial.n_frames)


def _device(labels: tuple[str, ...]) -> tuple[tuple[str, tuple[int, int, int]], ...]:
    found = []
    for side in "LR":
        names = [side + name for name in TIBIA_DEVICE_MARKERS]
        if all(n in labels for n in names):
            found.append((side, tuple(labels.index(n) for n in names)))
    return tuple(found)


def _ground_reactions(trial: Trial) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plates' corners ``(P, 4, 3)``, and COP and force at the marker rate ``(T, P, 3)``, NaN while unloaded."""
    plates = trial.force_plates_at_marker_rate() if trial.force_plates is not None else None
    if plates is None:
        return np.zeros((0, 4, 3)), np.zeros((trial.n_frames, 0, 3)), np.zeros((trial.n_frames, 0, 3))
    loaded = plates.force[..., 2:3] > CONTACT_THRESHOLD
    return plates.corners, np.where(loaded, plates.cop, np.nan), np.where(loaded, plates.force, np.nan)


def scene_of(*sources: str | Path) -> Scene:
    """The scene of one or several outputs of the same trial (C3D files or output folders): markers and plates
    from the first, the bones of each."""
    trials = [_trial(Path(s)) for s in sources]
    first = trials[0]
    bone_labels = {label for t in trials for name in _bones(t)[0] for label in (name + k for k in "OALP")}
    # markers: the measured ones (not the file's model outputs, nor the originals an output folder renamed)
    measured = [label for label in first.measured_labels if label not in bone_labels
                and not label.endswith("_input") and not label.startswith("CentreOf")]
    measured = [label for label in measured if np.isfinite(first.marker(label)[:, 0]).any()]
    markers = first.marker_set(measured) if measured else np.zeros((first.n_frames, 0, 3))
    models = []
    for k, (source, trial) in enumerate(zip(sources, trials)):
        names, bones = _bones(trial)
        if trial.n_frames != first.n_frames:
            bones = np.full((first.n_frames,) + bones.shape[1:], np.nan)
        models.append((Path(source).name or str(source), names, bones))
    corners, cop, force = _ground_reactions(first)
    events = tuple((int(e.frame), e.context, e.label) for e in first.events)
    return Scene(str(first.source), float(first.rate), int(first.first_frame), tuple(measured), markers,
                 tuple(models), corners, cop, force, events, _device(tuple(measured)))


def _rounded(values: np.ndarray) -> list:
    """Millimetre-rounded metres with None for NaN: the player's data, a tenth of the size of full floats."""
    values = np.round(np.asarray(values, dtype=float), 4)
    return np.where(np.isfinite(values), values, None).tolist()


def _document(scene: Scene) -> dict:
    return {"source": scene.source, "rate": scene.rate, "firstFrame": scene.first_frame,
            "markerLabels": list(scene.marker_labels), "markers": _rounded(scene.markers),
            "models": [{"name": name, "colour": _MODEL_COLOURS[k % len(_MODEL_COLOURS)], "bones": list(bones),
                        "points": _rounded(points)} for k, (name, bones, points) in enumerate(scene.models)],
            "plates": _rounded(scene.plate_corners), "cop": _rounded(scene.cop),
            "force": _rounded(scene.force * FORCE_SCALE),
            "events": [{"frame": f, "context": c, "label": label} for f, c, label in scene.events],
            "device": [list(indices) for _, indices in scene.device]}


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>MobileBody viewer: __TITLE__</title>
<style>
body { margin: 0; font: 13px sans-serif; background: #fff; color: #222; }
#bar { padding: 6px 10px; display: flex; gap: 10px; align-items: center; flex-wrap: wrap; }
#view { display: block; width: 100%; height: calc(100vh - 84px); background: #fff; cursor: grab; }
#events { position: relative; height: 14px; margin: 0 10px; }
#events span { position: absolute; top: 0; width: 2px; height: 12px; }
#status { display: none; }
input[type=range] { flex: 1; min-width: 200px; }
</style></head><body>
<div id="bar"><button id="play">Play</button>
<label>speed <select id="speed"><option>0.25</option><option>0.5</option><option selected>1</option>
<option>2</option></select></label>
<input id="slider" type="range" min="0" value="0" step="1"><span id="frame"></span>
<span id="legend"></span></div>
<div id="events"></div>
<canvas id="view"></canvas>
<pre id="status"></pre>
<script id="scene" type="application/json">__DATA__</script>
<script>
"use strict";
const errors = [];
window.addEventListener("error", e => { errors.push(String(e.message)); });
const S = JSON.parse(document.getElementById("scene").textContent);
const T = S.markers.length || (S.models.length ? S.models[0].points.length : 0);
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
const slider = document.getElementById("slider"), label = document.getElementById("frame");
slider.max = Math.max(T - 1, 0);
let frame = 0, playing = false, azimuth = -0.6, elevation = 0.25, distance = 3.2, last = null;
const hash = /frame=(\\d+)/.exec(location.hash);
if (hash) frame = Math.min(Math.max(parseInt(hash[1], 10) - S.firstFrame, 0), T - 1);
else playing = true;
const fixed = /height=(\\d+)/.exec(location.hash);      // a fixed view height: renders that repeat exactly
if (fixed) canvas.style.height = parseInt(fixed[1], 10) + "px";
function centre(k) {
  const pts = [];
  for (const p of S.markers[k] || []) if (p[0] !== null) pts.push(p);
  for (const m of S.models) for (const b of (m.points[k] || [])) if (b[0][0] !== null) pts.push(b[0]);
  if (!pts.length) return [0, 0, 0.9];
  const c = [0, 0, 0];
  for (const p of pts) { c[0] += p[0]; c[1] += p[1]; c[2] += p[2]; }
  return [c[0] / pts.length, c[1] / pts.length, 0.9];
}
function camera(k) {
  const c = centre(k), ca = Math.cos(azimuth), sa = Math.sin(azimuth), ce = Math.cos(elevation),
        se = Math.sin(elevation);
  const w = canvas.width, h = canvas.height, f = 1.2 * Math.min(w, h);
  return p => {
    const x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
    const u = -sa * x + ca * y, d = ca * ce * x + sa * ce * y + se * z, v = -ca * se * x - sa * se * y + ce * z;
    const depth = distance - d;
    return [w / 2 + f * u / depth, h / 2 - f * v / depth];
  };
}
function line(P, a, b, colour, width) {
  if (a === null || b === null || a[0] === null || b[0] === null) return;
  const p = P(a), q = P(b);
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]);
  ctx.stroke();
}
function axisTick(o, a) {   // the frame's A and L axes drawn a third of their length
  if (o[0] === null || a[0] === null) return null;
  return [o[0] + (a[0] - o[0]) / 3, o[1] + (a[1] - o[1]) / 3, o[2] + (a[2] - o[2]) / 3];
}
function draw() {
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(canvas.clientWidth * dpr); canvas.height = Math.round(canvas.clientHeight * dpr);
  ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  const P = camera(frame), joints = [];
  const c = centre(frame);
  ctx.globalAlpha = 0.5;
  for (let g = -3; g <= 3; g++) {
    line(P, [c[0] + g * 0.5, c[1] - 1.5, 0], [c[0] + g * 0.5, c[1] + 1.5, 0], "#dddddd", 1);
    line(P, [c[0] - 1.5, c[1] + g * 0.5, 0], [c[0] + 1.5, c[1] + g * 0.5, 0], "#dddddd", 1);
  }
  ctx.globalAlpha = 1.0;
  for (const plate of S.plates) for (let i = 0; i < 4; i++) line(P, plate[i], plate[(i + 1) % 4], "#888888", 1.5);
  const cop = S.cop[frame] || [], force = S.force[frame] || [];
  for (let i = 0; i < cop.length; i++) {
    if (cop[i][0] === null || force[i][0] === null) continue;
    line(P, cop[i], [cop[i][0] + force[i][0], cop[i][1] + force[i][1], cop[i][2] + force[i][2]], "#ff7f0e", 3);
  }
  for (const m of S.models) {
    const bones = m.points[frame] || [];
    for (let b = 0; b < bones.length; b++) {
      const [o, a, l, p] = bones[b];
      line(P, o, p, m.colour, 4);
      line(P, o, axisTick(o, a), "#e377c2", 1.5);
      line(P, o, axisTick(o, l), "#17becf", 1.5);
      if (o[0] !== null) joints.push([m.name, m.bones[b], P(o).map(v => Math.round(v))]);
    }
  }
  const now = S.markers[frame] || [];
  for (const d of S.device)
    for (let i = 0; i < 3; i++) line(P, now[d[i]], now[d[(i + 1) % 3]], "#2ca02c", 2.5);
  ctx.fillStyle = "#555555";
  for (const p of S.markers[frame] || []) {
    if (p[0] === null) continue;
    const q = P(p); ctx.beginPath(); ctx.arc(q[0], q[1], 3 * dpr, 0, 2 * Math.PI); ctx.fill();
  }
  slider.value = frame;
  label.textContent = "frame " + (S.firstFrame + frame) + " / " + (S.firstFrame + T - 1) + "  (" +
    (frame / S.rate).toFixed(2) + " s)";
  document.getElementById("status").textContent = JSON.stringify(
    {frame: S.firstFrame + frame, width: canvas.width, height: canvas.height, device: S.device.length,
     top: Math.round(canvas.getBoundingClientRect().top), joints: joints, errors: errors});
}
document.getElementById("legend").textContent = S.models.map(m => m.name).join(" / ");
const bar = document.getElementById("events");
for (const e of S.events) {
  const s = document.createElement("span");
  s.style.left = (100 * (e.frame - S.firstFrame) / Math.max(T - 1, 1)) + "%";
  s.style.background = e.context === "Left" ? "#d62728" : "#2ca02c";
  s.title = e.context + " " + e.label + " (frame " + e.frame + ")";
  bar.appendChild(s);
}
const button = document.getElementById("play");
function setPlaying(on) { playing = on; button.textContent = on ? "Pause" : "Play"; last = null; }
button.onclick = () => setPlaying(!playing);
slider.oninput = () => { setPlaying(false); frame = parseInt(slider.value, 10); draw(); };
let drag = null;
canvas.onmousedown = e => { drag = [e.clientX, e.clientY, azimuth, elevation]; };
window.onmouseup = () => { drag = null; };
window.onmousemove = e => {
  if (!drag) return;
  azimuth = drag[2] - (e.clientX - drag[0]) * 0.01;
  elevation = Math.max(-1.4, Math.min(1.4, drag[3] + (e.clientY - drag[1]) * 0.01));
  draw();
};
canvas.onwheel = e => { distance = Math.max(1.0, distance * Math.exp(e.deltaY * 0.001)); draw(); e.preventDefault(); };
function tick(now) {
  if (playing && T > 0) {
    if (last !== null) {
      const speed = parseFloat(document.getElementById("speed").value);
      frame = (frame + Math.max(1, Math.round((now - last) / 1000 * S.rate * speed))) % T;
    }
    last = now; draw();
  }
  requestAnimationFrame(tick);
}
setPlaying(playing);
draw();
requestAnimationFrame(tick);
</script></body></html>
"""


def write_viewer(scene: Scene, out: str | Path) -> Path:
    """Write the self-contained HTML player of ``scene``."""
    out = Path(out)
    data = json.dumps(_document(scene), separators=(",", ":")).replace("</", "<\\/")
    title = Path(scene.source).name.replace("<", "").replace("&", "")
    with atomic_output(out) as temporary:
        temporary.write_text(_PAGE.replace("__TITLE__", title).replace("__DATA__", data), encoding="utf-8")
    return out


def frame_target(scene: Scene, k: int) -> np.ndarray:
    """What the camera looks at in frame ``k`` (the player's too): the horizontal mean of the markers and the bone
    origins, 0.9 m up."""
    present = [scene.markers[k]] + [points[k, :, 0] for _, _, points in scene.models]
    stacked = np.concatenate([p for p in present if p.size]) if any(p.size for p in present) else np.zeros((0, 3))
    finite = stacked[np.isfinite(stacked).all(axis=1)]
    return np.array([*(finite[:, :2].mean(axis=0) if finite.size else (0.0, 0.0)), 0.9])


def project(points: np.ndarray, target: np.ndarray, azimuth: float = -0.6, elevation: float = 0.25,
            distance: float = 3.2, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """The player's camera in NumPy: lab points ``(..., 3)`` to pixel coordinates ``(..., 2)`` (the video's)."""
    w, h = size
    f = 1.2 * min(w, h)
    ca, sa, ce, se = np.cos(azimuth), np.sin(azimuth), np.cos(elevation), np.sin(elevation)
    x, y, z = np.moveaxis(np.asarray(points, dtype=float) - target, -1, 0)
    u = -sa * x + ca * y
    d = ca * ce * x + sa * ce * y + se * z
    v = -ca * se * x - sa * se * y + ce * z
    depth = distance - d
    return np.stack([w / 2 + f * u / depth, h / 2 - f * v / depth], axis=-1)


def _frame_image(scene: Scene, k: int, size: tuple[int, int], distance: float = 3.2) -> np.ndarray:
    import cv2

    w, h = size
    image = np.full((h, w, 3), 255, np.uint8)
    target = frame_target(scene, k)

    def segment(a, b, colour, width):
        if np.isfinite(a).all() and np.isfinite(b).all():
            p, q = project(np.stack([a, b]), target, distance=distance, size=size)
            cv2.line(image, tuple(int(v) for v in p), tuple(int(v) for v in q), colour, width, cv2.LINE_AA)

    for plate in scene.plate_corners:
        for i in range(4):
            segment(plate[i], plate[(i + 1) % 4], (136, 136, 136), 1)
    for p in range(scene.cop.shape[1]):
        segment(scene.cop[k, p], scene.cop[k, p] + scene.force[k, p] * FORCE_SCALE, (14, 127, 255), 2)
    for m, (_, _, points) in enumerate(scene.models):
        hexcolour = _MODEL_COLOURS[m % len(_MODEL_COLOURS)].lstrip("#")
        colour = tuple(int(hexcolour[i:i + 2], 16) for i in (4, 2, 0))          # BGR
        for o, a, lateral, prox in points[k]:
            segment(o, prox, colour, 3)
            segment(o, o + (a - o) / 3, (194, 119, 227), 1)
            segment(o, o + (lateral - o) / 3, (207, 190, 23), 1)
    for _, indices in scene.device:
        for i in range(3):
            segment(scene.markers[k, indices[i]], scene.markers[k, indices[(i + 1) % 3]], (44, 160, 44), 2)
    for q in project(scene.markers[k][np.isfinite(scene.markers[k]).all(axis=1)], target, distance=distance,
                     size=size):
        cv2.circle(image, (int(q[0]), int(q[1])), 3, (85, 85, 85), -1, cv2.LINE_AA)
    cv2.putText(image, f"frame {scene.first_frame + k}", (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)
    return image


def write_video(scene: Scene, out: str | Path, *, stride: int = 1, size: tuple[int, int] = (640, 480)) -> tuple[Path,
                                                                                                          int]:
    """Render every ``stride``-th frame off-screen into ``out`` (``.mp4``: MPEG-4 at the trial's rate / stride;
    ``.gif``: an animated GIF); returns the file and the number of frames written."""
    import cv2

    out = Path(out)
    frames = range(0, scene.n_frames, max(int(stride), 1))
    fps = scene.rate / max(int(stride), 1)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"{out}: video as .mp4 or .gif")
    with atomic_output(out) as temporary:
        if suffix == ".mp4":
            writer = cv2.VideoWriter(str(temporary.with_suffix(".mp4")), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
            if not writer.isOpened():
                raise OSError(f"{out}: no MPEG-4 encoder here; write a .gif instead")
            for k in frames:             # one image per video frame
                writer.write(_frame_image(scene, k, size))
            writer.release()
            temporary.with_suffix(".mp4").replace(temporary)
        else:
            from PIL import Image

            images = [Image.fromarray(_frame_image(scene, k, size)[..., ::-1]) for k in frames]
            images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)
    return out, len(frames)


def scene_from(trial: Trial, models: dict[str, dict[str, np.ndarray]]) -> Scene:
    """The scene of a trial in memory and its models' bone points (name → ``segment_points`` of a kinematics
    result: Vicon bone names → (T, 3))."""
    index = {name: _bones_of(dict(points), trial.n_frames) for name, points in models.items()}
    measured = [label for label in trial.measured_labels if np.isfinite(trial.marker(label)[:, 0]).any()]
    corners, cop, force = _ground_reactions(trial)
    return Scene(str(trial.source), float(trial.rate), int(trial.first_frame), tuple(measured),
                 trial.marker_set(measured) if measured else np.zeros((trial.n_frames, 0, 3)),
                 tuple((name, names, bones) for name, (names, bones) in index.items()), corners, cop, force,
                 tuple((int(e.frame), e.context, e.label) for e in trial.events), _device(tuple(measured)))


def stills_figure(scene: Scene, frames: dict[str, int], title: str):
    """A page of still frames of the scene (label → index into the trial), for the reports."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.27, 11.69))
    fig.suptitle(title, fontsize=11, weight="bold")
    for k, (label, index) in enumerate(frames.items()):
        ax = fig.add_subplot(len(frames), 1, k + 1)
        ax.imshow(_frame_image(scene, index, (800, 600), distance=2.2)[..., ::-1])
        ax.set_title(f"{label}: frame {scene.first_frame + index}", fontsize=9)
        ax.axis("off")
    legend = ", ".join(f"{name} ({_COLOUR_NAMES[m % len(_COLOUR_NAMES)]})" for m, (name, _, _) in
                       enumerate(scene.models))
    fig.text(0.5, 0.02, f"bones: {legend}; grey dots: markers; orange: ground reaction (1 m per 1000 N)",
             ha="center", fontsize=7)
    return fig


def stance_and_swing(trial: Trial, side: str = "L") -> dict[str, int]:
    """Frame indices a fifth (mid stance) and three quarters (mid swing) into ``side``'s first gait cycle (the
    trial's middle frames when it has none)."""
    spans = cycles(gait_events(trial), side)
    if not spans:
        middle = trial.n_frames // 2
        return {"mid trial": middle, "later": min(middle + int(0.5 * trial.rate), trial.n_frames - 1)}
    a, b = spans[0]
    return {"mid stance": int(a + 0.2 * (b - a)), "mid swing": int(a + 0.75 * (b - a))}
