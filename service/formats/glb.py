"""glTF 2.0 binary (GLB) export: a skinned skeleton per person and one animation, via pygltflib.

glTF shares our conventions (metres, Y up, right-handed, +Z forward), so no axis change is needed.
Per person: a node named after the person (person_1, ...) holding that person's skeleton, so importers
that group skins by their common parent (Blender's) make one armature a person. Under it, 22 joint
nodes whose rest translations are the fitted bone offsets (rest rotations are the T-pose, identity), a
skin over them with inverse bind matrices of that rest pose; and at the scene's root (where the glTF
spec wants a skinned mesh's node: its own transform would be ignored) the person's body, a mesh of one
octahedron per bone with flat normals, rigidly skinned to the bone's parent joint so any viewer shows it.
Node names join the person and the joint with "_" (person_1_pelvis): three.js strips ":" "." "/" "[" "]"
from names, so only letters, digits and "_" survive every common loader. The animation drives the
pelvis translation and every joint rotation (LINEAR, times = frame / fps).
"""

from __future__ import annotations

import numpy as np
import pygltflib as gl

from model.kinematics import CHILDREN, fit_skeleton
from model.skeleton import BONES, JOINT_NAMES, NUM_JOINTS, forward_kinematics, matrix_to_axis_angle

PALETTE = (
    (0.85, 0.33, 0.24),
    (0.25, 0.5, 0.85),
    (0.3, 0.7, 0.35),
    (0.9, 0.7, 0.2),
    (0.6, 0.35, 0.75),
    (0.2, 0.7, 0.75),
    (0.85, 0.45, 0.65),
    (0.55, 0.55, 0.55),
)
RING_AT = 0.25  # where along the bone the octahedron is widest
RING_RADIUS = (0.12, 0.01, 0.04)  # fraction of the bone length, clipped to [min, max] metres
_COMPONENTS = {
    np.dtype(np.float32): gl.FLOAT,
    np.dtype(np.uint8): gl.UNSIGNED_BYTE,
    np.dtype(np.uint16): gl.UNSIGNED_SHORT,
}
_TYPES = {1: gl.SCALAR, 3: gl.VEC3, 4: gl.VEC4, 16: gl.MAT4}


def matrix_to_quaternion(matrix) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) unit quaternions in glTF order (x, y, z, w)."""
    rotvec = matrix_to_axis_angle(matrix)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    axis = rotvec / np.maximum(angle, 1e-12)
    return np.concatenate([axis * np.sin(angle / 2), np.cos(angle / 2)], -1)


def continuous(quaternions) -> np.ndarray:
    """Flip signs along time (axis 0) so consecutive quaternions lie in one hemisphere: glTF LINEAR
    interpolates q[t] -> q[t+1] literally, and q, -q are the same rotation."""
    q = np.array(quaternions)
    for t in range(1, len(q)):
        q[t] *= np.where(np.sum(q[t] * q[t - 1], -1, keepdims=True) < 0, -1.0, 1.0)
    return q


class Binary:
    """The single GLB buffer: appends arrays as 4-byte aligned buffer views with one accessor each."""

    def __init__(self, gltf: gl.GLTF2):
        self.gltf, self.chunks, self.size = gltf, [], 0

    def accessor(self, array, target=None, bounds=False) -> int:
        array = np.ascontiguousarray(array)
        data = array.tobytes()
        self.gltf.bufferViews.append(gl.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target))
        self.chunks.append(data + b"\0" * (-len(data) % 4))
        self.size += len(self.chunks[-1])
        flat = array.reshape(len(array), -1)
        self.gltf.accessors.append(
            gl.Accessor(
                bufferView=len(self.gltf.bufferViews) - 1,
                componentType=_COMPONENTS[array.dtype],
                count=len(array),
                type=_TYPES[flat.shape[1]],
                min=flat.min(0).tolist() if bounds else None,
                max=flat.max(0).tolist() if bounds else None,
            )
        )
        return len(self.gltf.accessors) - 1

    def finish(self) -> None:
        self.gltf.buffers.append(gl.Buffer(byteLength=self.size))
        self.gltf.set_binary_blob(b"".join(self.chunks))


def bone_octahedra(rest_positions, bones=BONES):
    """Triangles of one octahedron per bone (parent, child) of `bones`, unindexed so each face has its own
    normal: vertices (bones*8*3, 3), their outward face normals, and the joint skinning each vertex (the
    bone's parent). The bone's triangles come in pairs (ring, ring, child tip), (ring, ring, parent tip)."""
    vertices, owners = [], []
    low, high = RING_RADIUS[1:]
    for parent, child in bones:
        start, end = rest_positions[parent], rest_positions[child]
        length = np.linalg.norm(end - start)
        direction = (end - start) / length
        side = np.cross(direction, np.eye(3)[np.argmin(np.abs(direction))])
        side /= np.linalg.norm(side)
        up = np.cross(direction, side)  # (side, up, direction) is right-handed: the ring turns about it
        radius = np.clip(RING_RADIUS[0] * length, low, high)
        ring = [
            start + RING_AT * (end - start) + radius * (np.cos(a) * side + np.sin(a) * up)
            for a in np.arange(4) * np.pi / 2
        ]
        for i in range(4):  # counter-clockwise seen from outside
            a, b = ring[i], ring[(i + 1) % 4]
            vertices += [a, b, end, b, a, start]
        owners += [parent] * 24
    vertices = np.array(vertices)
    corners = vertices.reshape(-1, 3, 3)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return vertices, np.repeat(normals, 3, axis=0), np.array(owners)


def add_skin(
    gltf: gl.GLTF2, binary: Binary, name: str, first: int, bind_rotations, bind_positions, scale: float = 1.0
) -> int:
    """A skin over the joint nodes first, first + 1, ... in their bind pose (world rotations (J, 3, 3) and
    positions (J, 3), under a uniform world scale); returns its index."""
    inverse_bind = np.tile(np.eye(4), (len(bind_positions), 1, 1))
    inverse_bind[:, :3, :3] = np.swapaxes(bind_rotations, -1, -2)  # a rigid transform's inverse
    inverse_bind[:, :3, 3] = -np.einsum("jab,jb->ja", inverse_bind[:, :3, :3], bind_positions)
    if scale != 1.0:
        inverse_bind[:, :3] /= scale
    gltf.skins.append(
        gl.Skin(
            name=name,
            joints=list(range(first, first + len(inverse_bind))),
            skeleton=first,
            inverseBindMatrices=binary.accessor(np.swapaxes(inverse_bind, 1, 2).reshape(-1, 16).astype(np.float32)),
        )
    )
    return len(gltf.skins) - 1


def add_body(gltf: gl.GLTF2, binary: Binary, name: str, color, bind_positions, bones, skin: int) -> int:
    """The bone mesh of a skin (an octahedron a bone, rigidly skinned to its parent joint) as a node
    named name_body; returns the node."""
    vertices, normals, owners = bone_octahedra(bind_positions, bones)
    weights = np.zeros((len(vertices), 4), np.float32)
    weights[:, 0] = 1.0
    gltf.materials.append(
        gl.Material(
            name=name,
            doubleSided=True,
            pbrMetallicRoughness=gl.PbrMetallicRoughness(
                baseColorFactor=[*color, 1.0], metallicFactor=0.0, roughnessFactor=0.8
            ),
        )
    )
    index_type = np.uint8 if len(bind_positions) <= 256 else np.uint16
    attributes = gl.Attributes(
        POSITION=binary.accessor(vertices.astype(np.float32), gl.ARRAY_BUFFER, bounds=True),
        NORMAL=binary.accessor(normals.astype(np.float32), gl.ARRAY_BUFFER),
        JOINTS_0=binary.accessor(np.pad(owners[:, None], ((0, 0), (0, 3))).astype(index_type), gl.ARRAY_BUFFER),
        WEIGHTS_0=binary.accessor(weights, gl.ARRAY_BUFFER),
    )
    gltf.meshes.append(
        gl.Mesh(name=name, primitives=[gl.Primitive(attributes=attributes, material=len(gltf.materials) - 1)])
    )
    gltf.nodes.append(gl.Node(name=f"{name}_body", mesh=len(gltf.meshes) - 1, skin=skin))
    return len(gltf.nodes) - 1


def _add_skinned_skeleton(gltf: gl.GLTF2, binary: Binary, fit, name: str, color, joint_names) -> int:
    """The person's node, and under it the joint nodes in the T-pose (pelvis where it starts); their skin,
    and the bone mesh's node at the scene's root; returns the pelvis node, whose 22 joints follow it in
    JOINT_NAMES order."""
    person = len(gltf.nodes)
    gltf.nodes.append(gl.Node(name=name))
    first = len(gltf.nodes)
    bind = forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), fit.root[0], fit.offsets)[0]
    for j in range(NUM_JOINTS):
        gltf.nodes.append(
            gl.Node(
                name=f"{name}_{JOINT_NAMES[j]}" if joint_names is None else joint_names[j],
                children=[first + c for c in CHILDREN[j]],
                translation=(bind[0] if j == 0 else fit.offsets[j]).tolist(),
                rotation=[0.0, 0.0, 0.0, 1.0],
            )
        )
    skin = add_skin(gltf, binary, name, first, np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), bind)
    body = add_body(gltf, binary, name, color, bind, BONES, skin)
    gltf.nodes[person].children = [first]
    gltf.scenes[0].nodes += [person, body]
    return first


def _add_tracks(animation: gl.Animation, binary: Binary, fit, pelvis_node: int, times: int) -> None:
    """The pelvis translation and all 22 joint rotations, sampled at the `times` accessor."""
    quaternions = continuous(matrix_to_quaternion(fit.rotations))
    tracks = [(pelvis_node, "translation", fit.root)]
    tracks += [(pelvis_node + j, "rotation", quaternions[:, j]) for j in range(NUM_JOINTS)]
    for node, path, values in tracks:
        animation.samplers.append(
            gl.AnimationSampler(input=times, output=binary.accessor(values.astype(np.float32)), interpolation="LINEAR")
        )
        animation.channels.append(
            gl.AnimationChannel(
                sampler=len(animation.samplers) - 1, target=gl.AnimationChannelTarget(node=node, path=path)
            )
        )


def write_glb(persons, fps: float, names=None, rotation_hints=None, closing=None, joint_names=None) -> bytes:
    """persons: list of (T, 22, 3) joints (metres); names: one per person (default person_1, ...), used
    as the person nodes' names and the joint nodes' prefixes ("person_1_pelvis"); rotation_hints:
    optional list of (T, 21, 3, 3) predicted local rotations (see fit_skeleton); closing: optional list
    of each person's pose at the clip's end instant, (joints (22, 3), local rotations (21, 3, 3)): the
    animation's last key, at T / fps, so that it lasts the clip's whole duration. joint_names: a game
    rig's names of the 22 joints (service/formats/rigs.py), which name the joint nodes as they are, each
    person's under their own node; the model's own names are prefixed with the person's."""
    names = list(names or [f"person_{i + 1}" for i in range(len(persons))])
    hints = list(rotation_hints or [None] * len(persons))
    if closing is not None:
        persons = [np.concatenate([joints, end[None]]) for joints, (end, _) in zip(persons, closing)]
        hints = [None if hint is None else np.concatenate([hint, end[None]]) for hint, (_, end) in zip(hints, closing)]
    gltf = gl.GLTF2(asset=gl.Asset(generator="FreeMotion"), scene=0, scenes=[gl.Scene(name="scene", nodes=[])])
    binary = Binary(gltf)
    animation = gl.Animation(name="motion")
    times = {}  # one time accessor per clip length
    for index, (joints, name, hint) in enumerate(zip(persons, names, hints)):
        fit = fit_skeleton(joints, hint)
        pelvis_node = _add_skinned_skeleton(gltf, binary, fit, name, PALETTE[index % len(PALETTE)], joint_names)
        frames = len(fit.root)
        if frames not in times:
            times[frames] = binary.accessor((np.arange(frames) / fps).astype(np.float32), bounds=True)
        _add_tracks(animation, binary, fit, pelvis_node, times[frames])
    gltf.animations.append(animation)
    binary.finish()
    return b"".join(gltf.save_to_bytes())
