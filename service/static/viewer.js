// The service's own viewer: a request form, its progress from the server-sent events of POST /v1/motions,
// and the returned GLB played with three.js (orbit controls, a timeline, downloads). Same origin as the
// API, so it needs no CORS. document.body.dataset.state says where it is (idle, generating, playing,
// error), for people reading the page and for tests.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { characterClip, personNames } from "./character.js";

const PELVIS_HEIGHT = 0.93; // metres: a standing adult's pelvis, the height a floor click's target gets
const $ = (id) => document.getElementById(id);
const canvas = $("scene");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xdfe3e8);
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 100);
camera.position.set(3.5, 2.6, 5.5);
const controls = new OrbitControls(camera, canvas);
controls.target.set(0, 0.9, 1);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(3, 6, 4);
scene.add(sun);
scene.add(new THREE.GridHelper(10, 20, 0x888888, 0xbbbbbb));
const floor = new THREE.Mesh(new THREE.PlaneGeometry(20, 20).rotateX(-Math.PI / 2),
                             new THREE.MeshBasicMaterial({ visible: false }));
scene.add(floor);
const markers = new THREE.Group();
scene.add(markers);

const timer = new THREE.Timer();
timer.connect(document); // no jump after the tab was hidden
let motion = null; // {root, mixers, actions, glb, body}: one mixer a figure
let character = null; // {glb, rig}: the user's own character, uploaded as a rig
let playing = true;

// The API key, where the server wants one, on every call.
function headers(extra = {}) {
  const key = $("api-key").value.trim();
  return key ? { ...extra, "X-API-Key": key } : extra;
}

function setState(state, message, isError = false) {
  document.body.dataset.state = state;
  $("status").textContent = message;
  $("status").classList.toggle("error", isError);
}

function resize() {
  const { clientWidth: width, clientHeight: height } = canvas;
  if (canvas.width !== Math.floor(width * renderer.getPixelRatio()) ||
      canvas.height !== Math.floor(height * renderer.getPixelRatio())) {
    renderer.setSize(width, height, false);
    camera.aspect = width / Math.max(height, 1);
    camera.updateProjectionMatrix();
  }
}

renderer.setAnimationLoop((timestamp) => {
  resize();
  timer.update(timestamp);
  const delta = timer.getDelta();
  if (motion && playing) {
    for (const mixer of motion.mixers) mixer.update(delta);
    $("time").value = motion.actions[0].time;
    $("clock").value = `${motion.actions[0].time.toFixed(2)} s`;
  }
  controls.update();
  renderer.render(scene, camera);
});

// The timeline's segments ({text, duration}), in order: none means the text and seconds above.
function segments() {
  return [...document.querySelectorAll("#segments .segment")].map((row) => ({
    text: row.querySelector(".segment-text").value,
    duration: Number(row.querySelector(".segment-seconds").value),
  }));
}

function totalDuration() {
  const timeline = segments();
  return timeline.length ? timeline.reduce((sum, s) => sum + s.duration, 0) : Number($("duration").value);
}

function addSegment() {
  const row = $("segment-row").content.firstElementChild.cloneNode(true);
  row.querySelector(".remove-segment").addEventListener("click", () => {
    row.remove();
    timelineChanged();
  });
  $("segments").append(row);
  timelineChanged();
  row.querySelector(".segment-text").focus();
}

// With segments the text and seconds are not sent, so the form stops asking for them.
function timelineChanged() {
  const timeline = segments().length > 0;
  $("text").required = !timeline;
  $("text").disabled = timeline;
  $("duration").disabled = timeline;
}

function requestBody(format) {
  let targets;
  try {
    targets = JSON.parse($("targets").value || "[]");
  } catch (error) {
    throw new Error(`Targets are not valid JSON: ${error.message}`);
  }
  const seedText = $("seed").value.trim();
  const timeline = segments();
  return {
    ...(timeline.length ? { segments: timeline } : { text: $("text").value, duration: Number($("duration").value) }),
    persons: Number($("persons").value),
    // The page draws the seed where none is given, so the downloads in other formats are the same motion.
    seed: seedText === "" ? Math.floor(Math.random() * 2 ** 31) : Number(seedText),
    targets,
    loop: $("loop").checked,
    in_place: $("in-place").checked,
    ...(character ? { rig_id: character.rig.id } : { rig: $("rig").value }),
    format,
  };
}

async function errorMessage(response) {
  try {
    const { error } = await response.json();
    const fields = (error.fields || []).map((f) => `${f.field}: ${f.rule}`).join("\n");
    return `${error.code}: ${fields || error.message}`;
  } catch {
    return `${response.status} ${response.statusText}`;
  }
}

// Server-sent events from a fetch body: blocks split by a blank line, "event:" and "data:" fields.
async function* serverSentEvents(response) {
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value.replace(/\r\n?/g, "\n");
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      let kind = "message";
      const data = [];
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) kind = line.slice(6).trim();
        else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
      }
      if (data.length) yield { kind, data: JSON.parse(data.join("\n")) };
    }
  }
}

async function generate(event) {
  event.preventDefault();
  let body;
  try {
    body = requestBody("glb");
  } catch (error) {
    setState("error", error.message, true);
    return;
  }
  $("generate").disabled = true;
  $("progress").value = 0;
  setState("generating", `Sending (seed ${body.seed})…`);
  try {
    const response = await fetch("/v1/motions", {
      method: "POST",
      headers: headers({ "Content-Type": "application/json", Accept: "text/event-stream" }),
      body: JSON.stringify(body),
    });
    if (!response.ok) throw new Error(await errorMessage(response));
    for await (const { kind, data } of serverSentEvents(response)) {
      if (kind === "queued") setState("generating", `Queued: ${data.position} ahead of you or next.`);
      else if (kind === "person") {
        const who = data.persons.length > 1 ? `all ${data.persons_total} persons` :
          `person ${data.persons[0] + 1} of ${data.persons_total}`;
        setState("generating", `Making ${who}…`);
      } else if (kind === "step") $("progress").value = data.fraction;
      else if (kind === "chunk") {
        setState("generating", `${data.first_frame + data.frames} frames made, the rest coming…`);
      }
      else if (kind === "error") throw new Error(`${data.error.code}: ${data.error.message}`);
      else if (kind === "result") {
        const glb = await fetch(data.url, { headers: headers() });
        if (!glb.ok) throw new Error(await errorMessage(glb));
        await show(await glb.arrayBuffer(), body);
        $("progress").value = 1;
        const parts = body.segments ? `, ${body.segments.length} segments` : "";
        setState("playing", `Seed ${body.seed}: ${body.persons} person(s), ${totalDuration()} s${parts}.`);
      }
    }
  } catch (error) {
    setState("error", error.message, true);
  } finally {
    $("generate").disabled = false;
  }
}

async function show(glb, body) {
  const loader = new GLTFLoader();
  const gltf = await loader.parseAsync(glb, "");
  let root = gltf.scene;
  let figures = [{ figure: gltf.scene, clip: gltf.animations[0] }];
  if (character && body.rig_id === character.rig.id) { // the user's character, a copy a person
    root = new THREE.Group();
    figures = [];
    for (const person of personNames(gltf)) {
      const figure = (await loader.parseAsync(character.glb, "")).scene;
      figures.push({ figure, clip: characterClip(gltf, person, figure) });
      root.add(figure);
    }
  }
  if (motion) scene.remove(motion.root);
  const mixers = figures.map(({ figure }) => new THREE.AnimationMixer(figure));
  const actions = figures.map(({ clip }, i) => mixers[i].clipAction(clip).play());
  motion = { root, mixers, actions, glb, body };
  scene.add(root);
  const duration = gltf.animations[0].duration;
  frame(root, (time) => { for (const mixer of mixers) mixer.setTime(time); }, duration);
  $("time").max = duration;
  for (const id of ["time", "play", "download-glb", "download-bvh", "download-json"]) $(id).disabled = false;
  playing = true;
  $("play").textContent = "Pause";
}

// The user's character file, uploaded as a rig: the motions that follow are made on it and played on it.
async function chooseCharacter() {
  const file = $("character").files[0];
  character = null;
  delete $("character").dataset.rigId;
  $("rig").disabled = false;
  if (!file) return;
  const glb = await file.arrayBuffer();
  const bytes = new Uint8Array(glb);
  let binary = "";
  for (let i = 0; i < bytes.length; i += 0x8000) binary += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  setState("idle", `Uploading ${file.name}…`);
  const response = await fetch("/v1/rigs", {
    method: "POST",
    headers: headers({ "Content-Type": "application/json" }),
    body: JSON.stringify({ format: "glb", data: btoa(binary) }),
  });
  if (!response.ok) {
    setState("error", `${file.name}: ${await errorMessage(response)}`, true);
    return;
  }
  const rig = await response.json();
  character = { glb, rig };
  $("character").dataset.rigId = rig.id;
  $("rig").disabled = true;
  setState("idle", `${file.name}: ${Object.keys(rig.mapped).length} joints mapped (${rig.convention}), ` +
                   `${rig.unmapped.length} keep their rest. Generate plays the motion on it.`);
}

// The camera looks at the box the figures' joints sweep over the whole clip, from the direction it had,
// near enough that the box fills the view: a walk's whole path is in sight, a standing pair fills it.
const FRAME_SAMPLES = 16; // clip times the box is measured at
const FRAME_MARGIN = 1.15; // room around the box
function frame(root, setTime, duration) {
  const box = new THREE.Box3();
  const point = new THREE.Vector3();
  for (let i = 0; i <= FRAME_SAMPLES; i++) {
    setTime((duration * i) / FRAME_SAMPLES);
    root.updateMatrixWorld(true);
    root.traverse((node) => { if (node.isBone) box.expandByPoint(node.getWorldPosition(point)); });
  }
  setTime(0);
  if (box.isEmpty()) return;
  box.min.y = Math.min(box.min.y, 0); // the feet's floor, and the head above the joints
  box.max.y += 0.15;
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const halfFov = THREE.MathUtils.degToRad(camera.fov) / 2;
  const fit = Math.min(halfFov, Math.atan(Math.tan(halfFov) * camera.aspect)); // the narrower of the two
  const direction = camera.position.clone().sub(controls.target).normalize();
  controls.target.copy(sphere.center);
  camera.position.copy(sphere.center).addScaledVector(direction, (FRAME_MARGIN * sphere.radius) / Math.sin(fit));
  controls.update();
}

// A download is named after its request: the text (a timeline's first) and the seed.
function downloadName(body, extension) {
  const text = body.text ?? body.segments[0].text;
  const words = text.toLowerCase().replace(/[^a-z0-9]+/g, "-").replace(/^-+|-+$/g, "").slice(0, 60) || "motion";
  return `${words}-seed${body.seed}.${extension}`;
}

function save(blob, filename) {
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = filename;
  link.click();
  setTimeout(() => URL.revokeObjectURL(link.href), 1000);
}

async function download(format) {
  if (format === "glb") {
    save(new Blob([motion.glb], { type: "model/gltf-binary" }), downloadName(motion.body, "glb"));
    return;
  }
  const response = await fetch("/v1/motions", {
    method: "POST",
    headers: headers({ "Content-Type": "application/json" }),
    body: JSON.stringify({ ...motion.body, format }),
  });
  if (!response.ok) {
    setState("error", await errorMessage(response), true);
    return;
  }
  const named = /filename="[^"]+\.([a-z]+)"/.exec(response.headers.get("content-disposition") || "");
  save(await response.blob(), downloadName(motion.body, named ? named[1] : format));
}

// A click on the floor (not an orbit drag) adds a pelvis target there, at the timeline's time.
let pressedAt = null;
canvas.addEventListener("pointerdown", (e) => { pressedAt = [e.clientX, e.clientY]; });
canvas.addEventListener("pointerup", (e) => {
  if (!$("pick").checked || !pressedAt || Math.hypot(e.clientX - pressedAt[0], e.clientY - pressedAt[1]) > 4) return;
  const rect = canvas.getBoundingClientRect();
  const pointer = new THREE.Vector2(((e.clientX - rect.left) / rect.width) * 2 - 1,
                                    -((e.clientY - rect.top) / rect.height) * 2 + 1);
  const raycaster = new THREE.Raycaster();
  raycaster.setFromCamera(pointer, camera);
  const [hit] = raycaster.intersectObject(floor);
  if (!hit) return;
  let targets;
  try {
    targets = JSON.parse($("targets").value || "[]");
  } catch (error) {
    setState("error", `Targets are not valid JSON: ${error.message}`, true);
    return;
  }
  const duration = totalDuration();
  const time = motion ? Math.min(Number($("time").value), duration) : duration;
  const round = (v) => Math.round(v * 100) / 100;
  targets.push({ person: Number($("target-person").value), joint: "pelvis", time: round(time),
                 position: [round(hit.point.x), PELVIS_HEIGHT, round(hit.point.z)] });
  $("targets").value = JSON.stringify(targets, null, 1);
  const marker = new THREE.Mesh(new THREE.SphereGeometry(0.05), new THREE.MeshBasicMaterial({ color: 0xff00aa }));
  marker.position.set(hit.point.x, 0.02, hit.point.z);
  markers.add(marker);
});

$("request").addEventListener("submit", generate);
$("add-segment").addEventListener("click", addSegment);
$("play").addEventListener("click", () => {
  playing = !playing;
  $("play").textContent = playing ? "Pause" : "Play";
});
$("time").addEventListener("input", () => {
  playing = false;
  $("play").textContent = "Play";
  for (const [i, action] of motion.actions.entries()) {
    action.time = Number($("time").value);
    motion.mixers[i].update(0);
  }
  $("clock").value = `${motion.actions[0].time.toFixed(2)} s`;
});
$("targets").addEventListener("change", () => markers.clear());
for (const format of ["glb", "bvh", "json"]) $(`download-${format}`).addEventListener("click", () => download(format));

async function loadCapabilities() {
  const response = await fetch("/v1/capabilities", { headers: headers() });
  if (!response.ok) {
    setState("error", `The service answers ${await errorMessage(response)}`, true);
    return;
  }
  const { limits } = await response.json();
  $("persons").max = limits.max_persons;
  $("duration").max = limits.max_duration;
  setState("idle", `Ready: up to ${limits.max_persons} persons, ${limits.max_duration} s.`);
}

$("api-key").addEventListener("change", loadCapabilities);
$("character").addEventListener("change", chooseCharacter);
loadCapabilities();
