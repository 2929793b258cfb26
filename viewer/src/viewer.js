// The page of `twolayer view`: plays the avatar's glTF animation, orbits with the mouse and
// toggles the clothing layer. The GLB is embedded in the page (base64, in the element
// `#avatar-glb`), so the page is one self-contained file. The hash sets the initial state the
// same controls set: `#clothing=0` hides the clothing, `#time=S` holds the animation at S seconds,
// `#yaw=D` starts the camera D degrees around the subject.
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";

function decodeBase64(text) {
  const raw = atob(text.trim());
  const bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  return bytes.buffer;
}

function hashOptions() {
  const options = {};
  for (const part of location.hash.replace(/^#/, "").split("&")) {
    const [k, v] = part.split("=");
    if (k) options[k] = v ?? "";
  }
  return options;
}

const status = document.getElementById("status");
const canvas = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.outputColorSpace = THREE.SRGBColorSpace;
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1e2226);
const camera = new THREE.PerspectiveCamera(35, 1, 0.01, 100);
const controls = new OrbitControls(camera, canvas);
const clock = new THREE.Clock();
let mixer = null;
let playing = true;

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", resize);

// Frames the subject at `times` (seconds): the union of its boxes there, morph targets
// applied; `yaw` (degrees) turns the camera about the vertical axis.
function frameSubject(root, times, yaw) {
  const box = new THREE.Box3();
  for (const t of times) {
    if (mixer) mixer.setTime(t);
    root.updateMatrixWorld(true);
    box.union(new THREE.Box3().setFromObject(root, true));
  }
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3());
  const distance = (1.3 * Math.max(size.y, size.x / camera.aspect)) / (2 * Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2));
  const a = THREE.MathUtils.degToRad(yaw);
  camera.position.set(centre.x + distance * Math.sin(a), centre.y, centre.z + distance * Math.cos(a));
  controls.target.copy(centre);
  controls.update();
}

new GLTFLoader().parse(decodeBase64(document.getElementById("avatar-glb").textContent), "", (gltf) => {
  scene.add(gltf.scene);
  const clothing = gltf.scene.getObjectByName("clothing");
  const toggle = document.getElementById("clothing");
  const setClothing = (on) => {
    toggle.checked = on;
    if (clothing) clothing.visible = on;
  };
  toggle.addEventListener("change", () => setClothing(toggle.checked));
  const options = hashOptions();
  setClothing(options.clothing !== "0");
  if (gltf.animations.length > 0) {
    mixer = new THREE.AnimationMixer(gltf.scene);
    mixer.clipAction(gltf.animations[0]).play();
  }
  resize();
  // A held time: framed there; otherwise over the whole clip (eight times).
  const clip = gltf.animations[0];
  const held = options.time !== undefined ? [parseFloat(options.time)] : null;
  frameSubject(gltf.scene, held ?? (clip ? Array.from({ length: 8 }, (_, i) => (i / 7) * clip.duration) : [0]), parseFloat(options.yaw ?? "0"));
  if (mixer) mixer.setTime(0);
  if (options.time !== undefined && mixer) {
    playing = false;
    mixer.setTime(parseFloat(options.time));
  }
  const play = document.getElementById("play");
  play.textContent = playing ? "pause" : "play";
  play.addEventListener("click", () => {
    playing = !playing;
    play.textContent = playing ? "pause" : "play";
  });
  const duration = gltf.animations[0]?.duration ?? 0;
  status.textContent = `${gltf.animations.length ? duration.toFixed(2) + " s" : "no animation"}`;
  let frames = 0;
  renderer.setAnimationLoop(() => {
    const dt = clock.getDelta();
    if (mixer && playing) mixer.update(dt);
    controls.update();
    renderer.render(scene, camera);
    if (++frames === 3) document.body.dataset.ready = "1";
  });
}, (error) => {
  status.textContent = `cannot load the avatar: ${error.message ?? error}`;
});
