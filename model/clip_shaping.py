"""What a game engine wants of a clip, done on a person's fitted skeleton after sampling: the motion in
place, a clip that loops, and the pose at exactly the duration asked for.

A clip of T frames at f fps lasts T / f seconds: frame k holds from k / f to (k + 1) / f. Its closing pose
is the pose at T / f, the frame that would come next. GLB keyframes are instants, so a GLB carries the
closing pose as its last key, and its animation lasts the whole duration. In a looped clip the closing
pose is the first pose again, carried along by the root's travel, so the clip repeats without a jump.

- in_place: the pelvis's horizontal travel is taken out, its sway kept. The travel is the pelvis path
  smoothed over a second, about a gait cycle. Heading, height and the pose are unchanged.
- looped: over the last part of the clip the pose is blended into the first frame's, with a smoothstep
  weight that reaches the first pose at the closing instant. The blended pose is the joints' local
  rotations, the pelvis's tilt and its height. The pelvis's heading and horizontal path go on as
  sampled, so a walk that turns keeps turning and a root-motion engine carries the travel from one
  loop to the next. In place, the heading and the path come back to the start as well.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from model.kinematics import SkeletonFit
from model.skeleton import axis_angle_to_matrix, matrix_to_axis_angle, rot_y

BLEND_SECONDS = 0.5  # how much of a looped clip's end is blended into its start (at most a third of it)


def in_place(fit: SkeletonFit, fps: int) -> SkeletonFit:
    root = fit.root.copy()
    window = max(1, min(fps, len(root)))
    padded = np.pad(root[:, [0, 2]], ((window // 2, window - 1 - window // 2), (0, 0)), mode="edge")
    trend = np.stack([np.convolve(padded[:, i], np.ones(window) / window, mode="valid") for i in range(2)], -1)
    root[:, [0, 2]] -= trend - trend[0]
    return replace(fit, root=root)


def heading(rotations) -> np.ndarray:
    """(..., 3, 3) global rotations -> (...) yaw about +Y of the rotated +Z, radians."""
    forward = rotations[..., :, 2]
    return np.arctan2(forward[..., 0], forward[..., 2])


def toward(rotations, targets, weights) -> np.ndarray:
    """Rotations turned a `weights` fraction of the way to `targets` (geodesic interpolation)."""
    relative = matrix_to_axis_angle(np.swapaxes(rotations, -1, -2) @ targets)
    return rotations @ axis_angle_to_matrix(relative * weights[..., None])


def closing_pose(fit: SkeletonFit, loop: bool, still: bool) -> SkeletonFit:
    """The one-frame fit of the pose at the clip's closing instant: the first pose carried along (loop;
    `still`, for a clip in place, also brings heading and path back to the start), or the last pose
    carried one frame on at its velocity."""
    rotations, root = fit.rotations, fit.root
    velocity = root[-1] - root[-2] if len(root) > 1 else np.zeros(3)
    if not loop:
        return replace(fit, rotations=rotations[-1:], root=(root[-1] + velocity)[None])
    yaw = np.unwrap(heading(rotations[:, 0]))
    turn = 0.0 if still or len(yaw) < 2 else (2 * yaw[-1] - yaw[-2]) - yaw[0]
    closing = rotations[0].copy()
    closing[0] = rot_y(turn) @ rotations[0, 0]
    position = root[0].copy() if still else root[-1] + velocity
    position[1] = root[0, 1]
    return replace(fit, rotations=closing[None], root=position[None])


def looped(fit: SkeletonFit, fps: int, still: bool) -> SkeletonFit:
    """The fit with its end blended into its closing pose (see closing_pose)."""
    frames = len(fit.root)
    blend = min(round(BLEND_SECONDS * fps), frames // 3)
    if blend < 1:
        return fit
    closing = closing_pose(fit, loop=True, still=still)
    ramp = np.arange(1, blend + 1) / (blend + 1)
    weights = ramp * ramp * (3 - 2 * ramp)  # smoothstep: no kink where the blend begins
    end = slice(frames - blend, frames)
    rotations, root = fit.rotations.copy(), fit.root.copy()
    locals_ = rotations[end, 1:]
    rotations[end, 1:] = toward(
        locals_,
        np.broadcast_to(closing.rotations[0, 1:], locals_.shape),
        np.repeat(weights[:, None], locals_.shape[1], 1),
    )
    # The pelvis: its tilt toward the closing tilt with its own heading kept (in place: the heading too).
    pelvis = rotations[end, 0]
    yaw = np.unwrap(heading(fit.rotations[:, 0]))[end]
    if still:  # back to the start's heading, the nearest way round
        start = heading(closing.rotations[0, 0])
        start += 2 * np.pi * np.round((yaw[-1] - start) / (2 * np.pi))
        yaw = yaw + weights * (start - yaw)
    own_heading = rot_y(yaw)
    closing_tilt = rot_y(-heading(closing.rotations[0, 0])) @ closing.rotations[0, 0]
    tilt = toward(
        np.swapaxes(rot_y(heading(pelvis)), -1, -2) @ pelvis, np.broadcast_to(closing_tilt, pelvis.shape), weights
    )
    rotations[end, 0] = own_heading @ tilt
    for axis in [0, 1, 2] if still else [1]:  # height; in place, the path too
        root[end, axis] += weights * (closing.root[0, axis] - root[end, axis])
    return replace(fit, rotations=rotations, root=root)


def shaped(fit: SkeletonFit, fps: int, loop: bool, still: bool) -> tuple[SkeletonFit, SkeletonFit]:
    """The fit as the request asks (in place, looped) and its closing pose."""
    if still:
        fit = in_place(fit, fps)
    if loop:
        fit = looped(fit, fps, still)
    return fit, closing_pose(fit, loop, still)
