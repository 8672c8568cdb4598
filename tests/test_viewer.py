"""The web viewer in a real browser: Debian's Chromium driven by Playwright (its pip package, with
executable_path; Playwright's own browser download cannot work offline). Skipped where Chromium is absent;
.ci/run installs it. Marked slow: `pytest -m slow` runs it, as .ci/run does after the default suite."""

import base64
import io
import json
import shutil
import zipfile

import numpy as np
import pytest
from PIL import Image
from rig_builder import glb_rig
from servers import Server

from model.skeleton import JOINT_NAMES

CHROMIUM = shutil.which("chromium")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.server,
    pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)"),
]
# Headless and offline: WebGL on the CPU (SwiftShader), and none of Chromium's own calls home.
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SEED = 7


@pytest.fixture(scope="module")
def browser():
    """One server and one Chromium for the module's tests, a fresh page each."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with Server(max_persons=3) as server, sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        browser.server_url = server.url
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    page = browser.new_page(viewport={"width": 1100, "height": 700}, accept_downloads=True)
    page.messages = []
    page.on("console", lambda message: page.messages.append((message.type, message.text)))
    page.on("pageerror", lambda error: page.messages.append(("pageerror", str(error))))
    page.goto(browser.server_url + "/")  # redirects to /viewer/
    page.wait_for_selector("body[data-state=idle]", timeout=30_000)
    yield page
    page.close()


def figure_masks(png: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Where the first person's colour (red-orange) and the second's (blue) are in a screenshot: the
    background is grey, the grid grey, the form grey and white."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (r - g > 50) & (r - b > 50), (b - r > 50) & (b - g > 15)


def figure_pixels(png: bytes) -> tuple[int, int]:
    return tuple(int(mask.sum()) for mask in figure_masks(png))


def figure_height(png: bytes) -> float:
    """The rows the figures span, as a fraction of the screenshot's height."""
    first, second = figure_masks(png)
    rows = np.flatnonzero((first | second).any(axis=1))
    return 0.0 if not len(rows) else (rows[-1] - rows[0] + 1) / Image.open(io.BytesIO(png)).height


def test_the_viewer_generates_shows_the_figures_and_downloads(page, tmp_path):
    empty = figure_pixels(page.locator("#scene").screenshot())
    assert empty == (0, 0)  # only the floor grid before a motion
    page.fill("#seed", str(SEED))
    with page.expect_request(lambda request: request.url.endswith("/v1/motions")) as sent:
        page.click("#generate")
    assert sent.value.headers["accept"] == "text/event-stream"
    page.wait_for_selector("body[data-state=playing]", timeout=60_000)
    assert page.locator("#progress").evaluate("bar => bar.value") == 1
    page.wait_for_timeout(500)  # a few frames of the animation
    shot = page.locator("#scene").screenshot()
    (tmp_path / "viewer.png").write_bytes(shot)
    first, second = figure_pixels(shot)
    assert first > 300 and second > 300, (first, second, tmp_path / "viewer.png")
    assert figure_height(shot) > 0.4, tmp_path / "viewer.png"  # the camera frames the pair
    # The timeline moves the figures: two times, two pictures.
    page.locator("#time").evaluate("range => { range.value = 0.1; range.dispatchEvent(new Event('input')); }")
    early = page.locator("#scene").screenshot()
    page.locator("#time").evaluate("range => { range.value = 3.5; range.dispatchEvent(new Event('input')); }")
    assert page.locator("#scene").screenshot() != early

    with page.expect_download() as glb:
        page.click("#download-glb")
    assert glb.value.path().read_bytes()[:4] == b"glTF"
    with page.expect_download() as bvh:
        page.click("#download-bvh")
    with zipfile.ZipFile(bvh.value.path()) as archive:
        assert archive.namelist() == ["person_1.bvh", "person_2.bvh"]
    with page.expect_download() as motion_json:
        page.click("#download-json")
    assert json.loads(motion_json.value.path().read_text())["seed"] == SEED
    named = [download.value.suggested_filename for download in (glb, bvh, motion_json)]
    assert named == [f"two-people-shake-hands-seed{SEED}.{extension}" for extension in ("glb", "zip", "json")]
    errors = [message for message in page.messages if message[0] in ("error", "pageerror")]
    assert not errors, errors


def test_a_floor_click_adds_a_pelvis_target_that_the_request_carries(page):
    page.fill("#persons", "1")
    page.check("#pick")
    box = page.locator("#scene").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.75)
    (target,) = json.loads(page.input_value("#targets"))
    assert target["person"] == 0 and target["joint"] == "pelvis" and target["time"] == 4
    x, y, z = target["position"]
    assert abs(x) < 3 and 0 < z < 8 and y > 0.8  # on the floor in front of the camera, at pelvis height
    with page.expect_request(lambda request: request.url.endswith("/v1/motions")) as sent:
        page.click("#generate")
    assert json.loads(sent.value.post_data)["targets"] == [target]
    page.wait_for_selector("body[data-state=playing]", timeout=60_000)


def test_a_timeline_of_segments_is_sent_and_played_whole(page):
    page.fill("#persons", "1")
    page.fill("#seed", str(SEED))
    for text, seconds in (("a person walks forward", "2"), ("a person waves", "2.5"), ("a person sits down", "1")):
        page.click("#add-segment")
        page.locator("#segments .segment-text").last.fill(text)
        page.locator("#segments .segment-seconds").last.fill(seconds)
    page.locator("#segments .remove-segment").last.click()
    assert page.is_disabled("#text") and page.is_disabled("#duration")
    with page.expect_request(lambda request: request.url.endswith("/v1/motions")) as sent:
        page.click("#generate")
    body = json.loads(sent.value.post_data)
    assert body["segments"] == [
        {"text": "a person walks forward", "duration": 2},
        {"text": "a person waves", "duration": 2.5},
    ]
    assert "text" not in body and "duration" not in body
    page.wait_for_selector("body[data-state=playing]", timeout=60_000)
    assert "2 segments" in page.text_content("#status")
    assert float(page.get_attribute("#time", "max")) == pytest.approx(4.5, abs=0.06)
    page.locator("#segments .remove-segment").last.click()
    page.locator("#segments .remove-segment").last.click()
    assert not page.is_disabled("#text")  # no segments: the text and seconds again


def test_a_bad_request_shows_the_servers_reason(page):
    page.fill("#persons", "9")  # over this server's max_persons
    page.evaluate("document.getElementById('persons').removeAttribute('max')")
    page.click("#generate")
    page.wait_for_selector("body[data-state=error]", timeout=30_000)
    assert "persons" in page.text_content("#status")
    page.fill("#persons", "1")
    page.fill("#targets", "[not json")
    page.click("#generate")
    assert "not valid JSON" in page.text_content("#status")


def test_three_js_finds_every_joint_by_its_documented_name(page):
    """three.js r187's own GLTFLoader, in the page, on a two-person GLB of the service: each joint node
    keeps its name (three.js strips ':' '.' '/' '[' ']' from names, which ours do not have)."""
    found = page.evaluate("""async () => {
        const { GLTFLoader } = await import("three/addons/loaders/GLTFLoader.js");
        const response = await fetch("/v1/motions", {method: "POST", headers: {"Content-Type": "application/json"},
            body: JSON.stringify({text: "two people shake hands", persons: 2, steps: 5, format: "glb"})});
        const gltf = await new GLTFLoader().parseAsync(await response.arrayBuffer(), "");
        const names = [];
        gltf.scene.traverse((node) => { if (node.isBone) names.push(node.name); });
        const wrist = gltf.scene.getObjectByName("person_2_right_wrist");
        return {names, wrist: wrist ? wrist.type : null, duration: gltf.animations[0].duration,
                persons: gltf.scene.children.map((node) => node.name)};
    }""")
    assert sorted(found["names"]) == sorted(f"person_{k}_{name}" for k in (1, 2) for name in JOINT_NAMES)
    assert found["wrist"] == "Bone" and found["persons"] == ["person_1", "person_1_body", "person_2", "person_2_body"]
    assert found["duration"] == pytest.approx(4.0)


def green_pixels(png: bytes) -> int:
    """Pixels of the test character's colour (tests/rig_builder.py CHARACTER_COLOUR)."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return int(((rgb[..., 1] - rgb[..., 0] > 60) & (rgb[..., 1] - rgb[..., 2] > 40)).sum())


def test_three_js_plays_the_glb_on_the_rig_and_on_the_users_character_where_the_json_puts_it(page):
    """three.js r187's GLTFLoader and AnimationMixer, in the page: the motion's GLB on an uploaded rig (the
    test rig: an A-pose, bones along X, rest rotations, an armature scaled 0.01), and the same motion played
    on the uploaded character itself by the viewer's own characterClip, put every joint where the JSON does."""
    character = base64.b64encode(glb_rig("mixamo")).decode()
    found = page.evaluate(
        """async (character) => {
        const THREE = await import("three");
        const { GLTFLoader } = await import("three/addons/loaders/GLTFLoader.js");
        const { characterClip } = await import("/viewer/character.js");
        const post = (path, body) => fetch(path, {method: "POST", headers: {"Content-Type": "application/json"},
                                                  body: JSON.stringify(body)});
        const rig = await (await post("/v1/rigs", {format: "glb", data: character})).json();
        const request = {text: "a person walks forward", seed: 3, duration: 2, steps: 10, rig_id: rig.id};
        const served = await (await post("/v1/motions", request)).json();
        const loader = new GLTFLoader();
        const file = await (await post("/v1/motions", {...request, format: "glb"})).arrayBuffer();
        const gltf = await loader.parseAsync(file, "");
        const bytes = Uint8Array.from(atob(character), (c) => c.charCodeAt(0));
        const figure = (await loader.parseAsync(bytes.buffer, "")).scene;
        const players = [[gltf.scene, gltf.animations[0]], [figure, characterClip(gltf, "person_1", figure)]];
        const frames = [0, 9, 23, 39];
        const point = new THREE.Vector3();
        const positions = players.map(([root, clip]) => {
            const mixer = new THREE.AnimationMixer(root);
            mixer.clipAction(clip).play();
            return frames.map((frame) => {
                mixer.setTime(frame / served.fps);
                root.updateMatrixWorld(true);
                return served.joint_names.map((name) => {
                    const node = root.getObjectByName(THREE.PropertyBinding.sanitizeNodeName(name));
                    return node ? node.getWorldPosition(point).toArray() : null;
                });
            });
        });
        return {frames, positions, joints: frames.map((frame) => served.persons[0].joints[frame]),
                names: served.joint_names};
    }""",
        character,
    )
    assert "mixamorig:LeftHandIndex3" in found["names"]
    for positions in found["positions"]:
        error = np.linalg.norm(np.array(positions, dtype=float) - np.array(found["joints"]), axis=-1)
        assert error.max() < 0.01, error.max()
    errors = [message for message in page.messages if message[0] in ("error", "pageerror")]
    assert not errors, errors


def test_the_viewer_plays_the_motion_on_a_users_character(page, tmp_path):
    path = tmp_path / "hero.glb"
    path.write_bytes(glb_rig("ue5"))
    page.set_input_files("#character", str(path))
    page.wait_for_selector("#character[data-rig-id]", timeout=30_000)
    assert "22 joints mapped (ue)" in page.text_content("#status") and page.is_disabled("#rig")
    page.fill("#persons", "1")
    page.fill("#seed", str(SEED))
    page.fill("#text", "a person walks forward")
    with page.expect_request(lambda request: request.url.endswith("/v1/motions")) as sent:
        page.click("#generate")
    body = json.loads(sent.value.post_data)
    assert body["rig_id"] == page.get_attribute("#character", "data-rig-id") and "rig" not in body
    page.wait_for_selector("body[data-state=playing]", timeout=60_000)
    page.locator("#time").evaluate("range => { range.value = 0.2; range.dispatchEvent(new Event('input')); }")
    early = page.locator("#scene").screenshot()
    (tmp_path / "character.png").write_bytes(early)
    assert green_pixels(early) > 300, tmp_path / "character.png"
    page.locator("#time").evaluate("range => { range.value = 3.0; range.dispatchEvent(new Event('input')); }")
    assert page.locator("#scene").screenshot() != early
    errors = [message for message in page.messages if message[0] in ("error", "pageerror")]
    assert not errors, errors
