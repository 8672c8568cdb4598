"""The README's examples run as written, against a live server."""

import re
import shutil
import subprocess
from pathlib import Path

import httpx
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
API_LINE = 'const api = "http://127.0.0.1:8000";'


def code_block(language: str, containing: str) -> str:
    blocks = re.findall(rf"```{language}\n(.*?)```", README.read_text(), re.S)
    return next(block for block in blocks if containing in block)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_the_javascript_stream_example_prints_progress_and_a_glb_url(live_server, tmp_path):
    example = code_block("javascript", "text/event-stream")
    with live_server() as server:
        script = tmp_path / "stream.mjs"  # a module: the example awaits at its top level
        script.write_text(example.replace(API_LINE, f'const api = "{server.url}";'))
        done = subprocess.run(["node", str(script)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        lines = done.stdout.splitlines()
        percents = [int(line.removesuffix(" %")) for line in lines if line.endswith(" %")]
        assert len(percents) >= 2 and percents == sorted(percents) and percents[-1] >= 90, lines
        url = lines[-1].removeprefix("GLB at ")
        assert lines[-1].startswith("GLB at ") and url.startswith(f"{server.url}/v1/jobs/"), lines
        assert httpx.get(url, timeout=30).content[:4] == b"glTF"


def test_the_python_client_example_makes_its_motions_and_files(live_server, tmp_path):
    import sys

    example = code_block("python", "from service.client import Client")
    assert '"http://127.0.0.1:8000"' in example
    with live_server() as server:
        script = tmp_path / "client_example.py"
        script.write_text(
            example.replace('"http://127.0.0.1:8000"', f'"{server.url}"')
            + "\nprint(len(motion.persons), clip.frames, [s.frames for s in clip.segments])\n"
        )
        done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["2", "140", "[80,", "60]"]
    assert (tmp_path / "jump.bvh").read_text().startswith("HIERARCHY")
