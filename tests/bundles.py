"""Bundle copies for the tests that check a changed file is refused."""

import shutil
from pathlib import Path


def flipped_copy(bundle, tmp_path, name) -> Path:
    """A copy of `bundle` under tmp_path whose file `name` has one bit flipped (its size unchanged)."""
    copy = Path(shutil.copytree(bundle, tmp_path / "bundle"))
    data = bytearray((copy / name).read_bytes())
    data[len(data) // 2] ^= 0x01
    (copy / name).write_bytes(bytes(data))
    return copy
