"""Independent readers of the exported formats, shared by the format and the service tests: pygltflib
decodes a GLB and its node hierarchy is evaluated here; bvhio does the forward kinematics of a BVH."""

import numpy as np
import pygltflib as gl
import pytest

from model.skeleton import JOINT_NAMES


def quaternion_to_matrix(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class GlbReader:
    """Decodes a GLB with pygltflib and evaluates its node hierarchy at animation frames."""

    DTYPES = {gl.FLOAT: np.float32, gl.UNSIGNED_SHORT: np.uint16, gl.UNSIGNED_BYTE: np.uint8}
    WIDTHS = {gl.SCALAR: 1, gl.VEC3: 3, gl.VEC4: 4, gl.MAT4: 16}

    def __init__(self, data: bytes):
        self.gltf = gl.GLTF2.load_from_bytes(data)
        self.blob = self.gltf.binary_blob()
        self.parent = {c: n for n, node in enumerate(self.gltf.nodes) for c in node.children}
        self.tracks = {}
        for animation in self.gltf.animations:
            for channel in animation.channels:
                sampler = animation.samplers[channel.sampler]
                assert sampler.interpolation == "LINEAR"
                self.tracks[channel.target.node, channel.target.path] = (
                    self.array(sampler.input),
                    self.array(sampler.output),
                )

    def array(self, index):
        accessor = self.gltf.accessors[index]
        view = self.gltf.bufferViews[accessor.bufferView]
        dtype, width = np.dtype(self.DTYPES[accessor.componentType]), self.WIDTHS[accessor.type]
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        values = np.frombuffer(self.blob, dtype, accessor.count * width, start)
        return values.reshape(accessor.count, width).astype(np.float64).squeeze(-1 if width == 1 else ())

    def local(self, node_index, frame=None):
        node = self.gltf.nodes[node_index]
        translation, rotation = np.array(node.translation or [0, 0, 0]), np.array(node.rotation or [0, 0, 0, 1])
        if frame is not None:
            for path in ("translation", "rotation"):
                if (node_index, path) in self.tracks:
                    value = self.tracks[node_index, path][1][frame]
                    translation, rotation = (value, rotation) if path == "translation" else (translation, value)
        matrix = np.eye(4)
        matrix[:3, :3], matrix[:3, 3] = quaternion_to_matrix(rotation / np.linalg.norm(rotation)), translation
        return matrix

    def world(self, node_index, frame=None):
        matrix = self.local(node_index, frame)
        while node_index in self.parent:
            node_index = self.parent[node_index]
            matrix = self.local(node_index, frame) @ matrix
        return matrix

    def skin_joints(self, skin_index: int) -> np.ndarray:
        """(F, 22, 3) world positions of one skin's joints at every animation frame."""
        nodes = self.gltf.skins[skin_index].joints
        frames = len(self.tracks[nodes[0], "translation"][0])
        return np.array([[self.world(n, f)[:3, 3] for n in nodes] for f in range(frames)])


def bvhio_world_positions(text: str, path, names=JOINT_NAMES) -> np.ndarray:
    """(F, joints, 3) metres: bvhio's own forward kinematics of the file, at the joints `names`."""
    bvhio = pytest.importorskip("bvhio")
    path.write_text(text)
    hierarchy = bvhio.readAsHierarchy(str(path))
    frames = []
    for frame in range(len(hierarchy.Keyframes)):
        hierarchy.loadPose(frame)
        world = {joint.Name: np.array(joint.PositionWorld) for joint, _, _ in hierarchy.layout()}
        frames.append([world[name] for name in names])
    return np.array(frames) / 100.0  # the files are in centimetres
