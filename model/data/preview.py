"""Stick-figure previews of a clip of any number of people: frames side by side in one PNG, or an
animated GIF. Pillow only, so the torch-free service can render what the model makes.

The perspective camera looks across the people's main spread from slightly in front of person 1, keeps
its direction and zoom for the whole clip and pans with the people, so travel shows against the floor
grid while everybody stays large. Each person
has a colour; their left limbs are drawn lighter than their right, and a grey disc on the floor grid
under each pelvis shows where they stand (and, by the gap to the feet, how high they jump).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from model.features import FEATURE_DIM, features_to_joints
from model.data.loaders import MODEL_FPS
from model.data.loaders.interhuman import load_clip
from model.skeleton import BONES, JOINT_INDEX, JOINT_NAMES, facing_direction, yaw_of_direction

PANEL = 360  # pixels, each frame is a square panel
PERSON_COLOURS = ((208, 62, 56), (44, 110, 200), (46, 150, 80), (226, 140, 20))
BACKGROUND, GRID, SHADOW, INK = (250, 250, 247), (214, 214, 208), (200, 200, 196), (40, 40, 40)
GRID_STEP = 0.5  # metres
FIELD_OF_VIEW = np.radians(40.0)
ELEVATION = np.radians(18.0)
FRONT_TURN = np.radians(30.0)  # how far the camera turns from the side view towards person 1's front
HEAD_RADIUS = 0.10  # metres
SHADOW_RADIUS = 0.22  # metres
NEAR = 0.2  # metres: floor lines are cut where they pass behind the camera
LEFT_JOINTS = frozenset(i for i, name in enumerate(JOINT_NAMES) if name.startswith("left_"))


@dataclass
class Scene:
    """What a preview shows: joints (T, 22, 3) per person in one frame, and the text."""

    joints: list[np.ndarray]
    scene_text: str
    person_texts: list[str]
    fps: int


# ---------------------------------------------------------------- sources
def scene_from_features(features: list[np.ndarray], scene_text: str, person_texts: list[str],
                        fps: int) -> Scene:
    for f in features:
        if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
            raise ValueError(f"expected (T, {FEATURE_DIM}) features, got {f.shape}")
    return Scene([features_to_joints(np.asarray(f, dtype=np.float64)) for f in features],
                 scene_text, person_texts, fps)


def scene_from_corpus(corpus_dir, clip_id: str) -> Scene:
    """Clip `clip_id` of an InterHuman-layout folder (this project's corpus or real InterHuman data),
    every person, at the model frame rate."""
    record = load_clip(corpus_dir, clip_id)
    texts = [lines[0] if lines else "" for lines in record.person_texts]
    return scene_from_features(record.features, record.scene_texts[0] if record.scene_texts else "", texts,
                               MODEL_FPS)


def scene_from_motion(path, scene_text: str = "") -> Scene:
    """A JSON motion as POST /v1/motions or `freemotion generate` writes it."""
    import json

    motion = json.loads(Path(path).read_text())
    texts = [person["text"] for person in motion["persons"]]
    return Scene([np.asarray(person["joints"], dtype=np.float64) for person in motion["persons"]],
                 scene_text or " / ".join(dict.fromkeys(texts)), texts, int(motion["fps"]))


def scene_from_generator(kind: str, seed: int, fps: int = MODEL_FPS) -> Scene:
    """A fresh clip of `kind`, canonicalised and featurised exactly as the corpus writer does."""
    from model.data.corpus.build import clip_features, find_generator  # the registries: only when asked for

    clip = find_generator(kind)(np.random.default_rng(seed), fps)
    return scene_from_features(clip_features(clip), clip.scene_text, clip.person_texts, fps)


# ---------------------------------------------------------------- camera
@dataclass
class Camera:
    eye: np.ndarray  # (3,)
    axes: np.ndarray  # (3, 3) rows: right, up, forward
    focal: float
    centre: np.ndarray  # (2,) pixel position of the optical axis

    def _local(self, points) -> np.ndarray:
        return (np.asarray(points, dtype=np.float64) - self.eye) @ self.axes.T

    def _pixels(self, local) -> np.ndarray:
        return self.centre + self.focal * np.stack([local[..., 0], -local[..., 1]], -1) / local[..., 2:3]

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) world points in front of the camera -> (..., 2) pixels and (...,) depth."""
        local = self._local(points)
        return self._pixels(local), local[..., 2]

    def segment(self, a, b):
        """Pixel end points of the world segment a-b cut to the part in front of the camera, or None."""
        la, lb = self._local(np.array([a, b]))
        if la[2] < NEAR and lb[2] < NEAR:
            return None
        if la[2] < NEAR or lb[2] < NEAR:
            cut = la + (lb - la) * (NEAR - la[2]) / (lb[2] - la[2])
            la, lb = (cut, lb) if la[2] < NEAR else (la, cut)
        return self._pixels(np.array([la, lb]))


def _view_yaw(joints: list[np.ndarray]) -> float:
    """Heading of the view direction (target -> eye): across the people's main spread, turned
    FRONT_TURN towards person 1's first-frame front; straight from that front when nobody travels."""
    front_yaw = float(yaw_of_direction(facing_direction(joints[0][0])))
    pelvis = np.concatenate([j[:, 0, [0, 2]] for j in joints])
    spread = pelvis - pelvis.mean(0)
    variance, axes = np.linalg.eigh(spread.T @ spread / len(spread))
    if np.sqrt(variance[-1]) < 0.25:
        return front_yaw + FRONT_TURN
    across = np.array([axes[1, -1], -axes[0, -1]])  # perpendicular to the main axis, as (x, z)
    side_yaw = float(np.arctan2(across[0], across[1]))
    turn = (front_yaw - side_yaw + np.pi) % (2 * np.pi) - np.pi
    if abs(turn) > np.pi / 2:  # look from the side person 1 faces
        side_yaw += np.pi
        turn = (front_yaw - side_yaw + np.pi) % (2 * np.pi) - np.pi
    return side_yaw + np.sign(turn or 1.0) * min(abs(turn), FRONT_TURN)


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing over axis 0 (edges held), so the camera glides instead of shaking."""
    radius = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    padded = np.concatenate([np.repeat(x[:1], radius, 0), x, np.repeat(x[-1:], radius, 0)])
    return np.stack([np.convolve(padded[:, i], kernel / kernel.sum(), "valid") for i in range(x.shape[1])], -1)


def fit_cameras(joints: list[np.ndarray], fps: int, width: int, height: int, margin: int = 24) -> list[Camera]:
    """One camera per frame: fixed direction, distance and zoom, panning with the people's (smoothed)
    centre so that travelling people stay large; every joint, and the floor under it, stays in view."""
    everyone = np.concatenate(joints, axis=1)  # (T, persons * 22, 3)
    points = np.concatenate([everyone, everyone * np.array([1.0, 0.0, 1.0])], axis=1)
    targets = _smooth(everyone[:, ::22].mean(1), sigma=max(1.0, 0.5 * fps))  # pelvis centroid
    targets[:, 1] = (points[..., 1].min() + points[..., 1].max()) / 2
    radius = max(float(np.linalg.norm(points - targets[:, None], axis=-1).max()), 0.5)
    yaw = _view_yaw(joints)
    towards_eye = np.array([np.sin(yaw) * np.cos(ELEVATION), np.sin(ELEVATION), np.cos(yaw) * np.cos(ELEVATION)])
    forward = -towards_eye
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    axes = np.stack([right, np.cross(right, forward), forward])
    eyes = targets + towards_eye * radius / np.sin(FIELD_OF_VIEW / 2)
    # Scale and shift the image plane so the projected points fill the panel (still a pinhole camera).
    pixels = np.concatenate([Camera(eye, axes, 1.0, np.zeros(2)).project(p)[0] for eye, p in zip(eyes, points)])
    low, high = pixels.min(0), pixels.max(0)
    focal = min((width - 2 * margin) / max(high[0] - low[0], 1e-6), (height - 2 * margin) / max(high[1] - low[1], 1e-6))
    centre = np.array([width / 2, height / 2]) - focal * (low + high) / 2
    return [Camera(eye, axes, focal, centre) for eye in eyes]


# ---------------------------------------------------------------- drawing
def _font(size: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _wrap(draw: ImageDraw.ImageDraw, text: str, font, width: int) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        candidate = f"{line} {word}".strip()
        if line and draw.textlength(candidate, font=font) > width:
            lines.append(line)
            candidate = word
        line = candidate
    return lines + [line] if line else lines


def _grid_lines(joints: list[np.ndarray]):
    """Floor segments on GRID_STEP lines covering the people's ground with one cell of margin."""
    points = np.concatenate([j.reshape(-1, 3) for j in joints])
    low = np.floor(points[:, [0, 2]].min(0) / GRID_STEP - 1) * GRID_STEP
    high = np.ceil(points[:, [0, 2]].max(0) / GRID_STEP + 1) * GRID_STEP
    for x in np.arange(low[0], high[0] + 1e-9, GRID_STEP):
        yield (x, 0.0, low[1]), (x, 0.0, high[1])
    for z in np.arange(low[1], high[1] + 1e-9, GRID_STEP):
        yield (low[0], 0.0, z), (high[0], 0.0, z)


def _lighter(colour, amount: float = 0.45):
    return tuple(int(c + (255 - c) * amount) for c in colour)


def _floor_disc(centre, radius: float, points: int = 20) -> np.ndarray:
    angles = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    return np.stack([centre[0] + radius * np.cos(angles), np.zeros(points), centre[2] + radius * np.sin(angles)], -1)


def draw_frame(camera: Camera, frame_joints: list[np.ndarray], grid) -> Image.Image:
    """One PANEL x PANEL image of one frame's people (each (22, 3))."""
    image = Image.new("RGB", (PANEL, PANEL), BACKGROUND)
    draw = ImageDraw.Draw(image)
    line_width = max(2, PANEL // 90)
    for a, b in grid:
        ends = camera.segment(a, b)
        if ends is not None:
            draw.line([tuple(p) for p in ends], fill=GRID, width=1)
    for joints in frame_joints:  # a shadow under the pelvis: where each person stands
        outline, _ = camera.project(_floor_disc(joints[0], SHADOW_RADIUS))
        draw.polygon([tuple(p) for p in outline], fill=SHADOW)
    # Painter's order over everybody's bones, far to near, so people in front cover those behind.
    strokes = []
    for person, joints in enumerate(frame_joints):
        pixels, depth = camera.project(joints)
        colour = PERSON_COLOURS[person % len(PERSON_COLOURS)]
        for parent, child in BONES:
            tint = _lighter(colour) if child in LEFT_JOINTS else colour
            strokes.append((depth[[parent, child]].mean(), "bone", pixels[[parent, child]], tint))
        head = JOINT_INDEX["head"]
        strokes.append((depth[head], "head", pixels[head], colour, camera.focal * HEAD_RADIUS / depth[head]))
    for stroke in sorted(strokes, key=lambda s: -s[0]):
        if stroke[1] == "bone":
            draw.line([tuple(p) for p in stroke[2]], fill=stroke[3], width=line_width + 1)
        else:
            centre, colour, radius = stroke[2], stroke[3], stroke[4]
            draw.ellipse([tuple(centre - radius), tuple(centre + radius)], fill=BACKGROUND, outline=colour,
                         width=line_width)
    return image


def _header(scene: Scene, width: int) -> Image.Image:
    """The scene text in ink, then each person's text in their colour, wrapped to `width`."""
    font = _font(15)
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    lines = [(line, INK) for line in _wrap(measure, scene.scene_text, font, width - 16)]
    for person, text in enumerate(scene.person_texts):
        if not text:
            continue
        colour = PERSON_COLOURS[person % len(PERSON_COLOURS)]
        lines += [(line, colour) for line in _wrap(measure, f"{person + 1}: {text}", font, width - 16)]
    line_height = 19
    header = Image.new("RGB", (width, 8 + line_height * len(lines) + 4), BACKGROUND)
    draw = ImageDraw.Draw(header)
    for row, (line, colour) in enumerate(lines):
        draw.text((8, 6 + row * line_height), line, fill=colour, font=font)
    return header


def _panels(scene: Scene, frame_indices, columns: int) -> list[Image.Image]:
    """One image per group of `columns` frames, each with the header above the panels."""
    cameras = fit_cameras(scene.joints, scene.fps, PANEL, PANEL)
    grid = list(_grid_lines(scene.joints))
    header = _header(scene, PANEL * columns)
    label_font = _font(13)
    images = []
    for start in range(0, len(frame_indices), columns):
        group = frame_indices[start:start + columns]
        image = Image.new("RGB", (PANEL * columns, header.height + PANEL), BACKGROUND)
        image.paste(header, (0, 0))
        for column, t in enumerate(group):
            panel = draw_frame(cameras[t], [j[t] for j in scene.joints], grid)
            draw = ImageDraw.Draw(panel)
            draw.text((8, PANEL - 20), f"{t / scene.fps:.2f} s", fill=INK, font=label_font)
            if column:  # a thin rule between panels
                draw.line([(0, 0), (0, PANEL)], fill=GRID, width=1)
            image.paste(panel, (column * PANEL, header.height))
        images.append(image)
    return images


def render_strip(scene: Scene, frames: int = 6) -> Image.Image:
    """`frames` evenly spaced frames, first to last, side by side."""
    total = len(scene.joints[0])
    indices = sorted(set(np.linspace(0, total - 1, min(frames, total)).round().astype(int).tolist()))
    return _panels(scene, indices, len(indices))[0]


def render_animation(scene: Scene) -> list[Image.Image]:
    """Every frame as its own image, for a GIF."""
    return _panels(scene, list(range(len(scene.joints[0]))), 1)


def save_preview(scene: Scene, path, frames: int = 6, gif: bool | None = None) -> Path:
    """Write a PNG strip, or an animated GIF when `gif` (default: when `path` ends in .gif)."""
    path = Path(path)
    if gif is None:
        gif = path.suffix.lower() == ".gif"
    if gif and path.suffix.lower() != ".gif":
        path = path.with_suffix(".gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    if gif:
        images = render_animation(scene)
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / scene.fps), loop=0,
                       optimize=True)
    else:
        render_strip(scene, frames).save(path, optimize=True)
    return path
