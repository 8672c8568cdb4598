"""A Motion in the format a request asked for: JSON, GLB, or BVH (a zip of one file per person)."""

from __future__ import annotations

import json

from export.bundle import Manifest
from model.inference import Chunk, Motion
from service.formats.bvh import write_bvh, write_bvh_zip
from service.formats.glb import write_glb
from service.formats.retarget import rig_files, rig_joints
from service.formats.rigs import RIGS
from service.formats.user_rig import UserRig

MEDIA_TYPES = {"json": "application/json", "glb": "model/gltf-binary", "bvh": "text/plain", "zip": "application/zip"}


def motion_json(motion: Motion, manifest: Manifest, rig: str = "smpl", user_rig: UserRig | None = None) -> dict:
    """The JSON answer; on a user's rig its joints' names, parents and world positions."""
    skeleton = manifest.skeleton
    names = list(skeleton.joint_names) if rig == "smpl" else list(RIGS[rig])
    parents, people = list(skeleton.parents), motion.joints
    if user_rig is not None:
        names, parents, people = list(user_rig.names), list(user_rig.parents), rig_joints(motion, user_rig)
    return {
        "id": motion.id,
        "fps": motion.fps,
        "frames": motion.frames,
        "joint_names": names,
        "parents": parents,
        "seed": motion.seed,
        **({"rig_id": user_rig.id} if user_rig is not None else {}),
        "persons": [
            {"text": text, "grounded_in": list(grounded_in), "joints": joints.tolist()}
            for text, grounded_in, joints in zip(motion.texts, motion.grounded_in, people)
        ],
        "targets": motion.targets,
        "contacts": motion.contacts,
        "turns": motion.turns,
        "heights": motion.heights,
        "segments": motion.segments,
        "timing": motion.timing,
    }


def chunk_json(chunk: Chunk, index: int, clip_frames: int) -> dict:
    return {
        "index": index,
        "last": chunk.first + chunk.frames == clip_frames,
        "first_frame": chunk.first,
        "frames": chunk.frames,
        "persons": [{"joints": joints.tolist()} for joints in chunk.joints],
    }


def encode(
    motion: Motion, fmt: str, manifest: Manifest, rig: str = "smpl", user_rig: UserRig | None = None
) -> tuple[bytes, str, str]:
    """(bytes, media type, file name) of the motion in one of the request formats, its skeleton's
    joints named as the rig names them (service/formats/rigs.py), or retargeted to a user's rig
    (service/formats/retarget.py)."""
    names = RIGS[rig]
    if fmt == "json":
        body = json.dumps(motion_json(motion, manifest, rig, user_rig), separators=(",", ":")).encode()
        return body, MEDIA_TYPES["json"], f"{motion.id}.json"
    if user_rig is not None:
        kind = "bvh" if fmt == "bvh" and len(motion.joints) == 1 else "zip" if fmt == "bvh" else "glb"
        return rig_files(motion, user_rig, fmt), MEDIA_TYPES[kind], f"{motion.id}.{kind}"
    if fmt == "glb":
        data = write_glb(
            motion.joints,
            motion.fps,
            rotation_hints=motion.rotations,
            closing=motion.closing,
            joint_names=None if rig == "smpl" else names,
        )
        return data, MEDIA_TYPES["glb"], f"{motion.id}.glb"
    if len(motion.joints) == 1:
        return (
            write_bvh(motion.joints[0], motion.fps, motion.rotations[0], names).encode(),
            MEDIA_TYPES["bvh"],
            f"{motion.id}.bvh",
        )
    return (
        write_bvh_zip(motion.joints, motion.fps, motion.rotations, joint_names=names),
        MEDIA_TYPES["zip"],
        f"{motion.id}.zip",
    )


def download_headers(fmt: str, filename: str) -> dict:
    """JSON answers inline; a file format is an attachment with its name."""
    return {} if fmt == "json" else {"Content-Disposition": f'attachment; filename="{filename}"'}
