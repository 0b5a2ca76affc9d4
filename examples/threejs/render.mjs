// Render light K of a shadowproof export twice with three.js (shadows on, off) into float
// render targets, and hand both linear RGBA pictures to the driver (drive.py).
//
// The export's glTF is +Y up with the scene under `shadowproof_world`; GLTFLoader keeps
// the node hierarchy, so the exported camera (`gltf.cameras[0]`) and lights arrive where
// camera.json says. Only light K is kept, no ambient, no environment: the shadowed picture
// over the unshadowed one is the light's visibility.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

// Clip-space slack when counting casters inside the shadow camera's frustum: vertices on
// the frustum's faces (the export's bounds touch the scene's bounding sphere) count as in.
const FRUSTUM_SLACK = 1e-6;

function base64(floats) {
  const bytes = new Uint8Array(floats.buffer);
  let text = "";
  const CHUNK = 0x8000;  // String.fromCharCode's argument count stays bounded
  for (let i = 0; i < bytes.length; i += CHUNK) {
    text += String.fromCharCode.apply(null, bytes.subarray(i, i + CHUNK));
  }
  return btoa(text);
}

// Per shadow-casting object (by its shadowproof name), how many of its vertices lie inside
// the light's shadow camera (directional and spot: one camera; a point light's six cube
// faces see all around, so null). Updates the shadow camera as three.js does per frame.
function casterVerticesInShadowCamera(scene, light) {
  if (light.isPointLight) return null;
  light.updateMatrixWorld(true);
  light.target.updateMatrixWorld(true);
  light.shadow.updateMatrices(light);
  const toTexture = light.shadow.matrix;  // bias * projection * view: inside is [0, 1]^3
  const counts = {};
  const p = new THREE.Vector3();
  scene.traverse((object) => {
    if (!object.isMesh || !object.castShadow) return;
    const name = shadowproofName(object);
    const count = counts[name] ??= { inside: 0, total: 0 };
    const positions = object.geometry.attributes.position;
    for (let i = 0; i < positions.count; i++) {
      p.fromBufferAttribute(positions, i).applyMatrix4(object.matrixWorld).applyMatrix4(toTexture);
      count.total += 1;
      if ([p.x, p.y, p.z].every((c) => c >= -FRUSTUM_SLACK && c <= 1 + FRUSTUM_SLACK)) {
        count.inside += 1;
      }
    }
  });
  return counts;
}

// The export's node extras (GLTFLoader's userData) of the node a mesh hangs from.
function nodeExtras(object) {
  for (let node = object; node; node = node.parent) {
    if (node.userData.shadowproof_object !== undefined) return node.userData;
  }
  return {};
}

function shadowproofName(object) {
  return nodeExtras(object).shadowproof_object ?? object.name;
}

function shadowCameraParameters(light) {
  const c = light.shadow.camera;
  const keys = c.isOrthographicCamera ? ["left", "right", "bottom", "top", "near", "far"]
                                      : ["fov", "near", "far"];
  return Object.fromEntries(keys.map((k) => [k, c[k]]));
}

// options: {gltf, camera (camera.json), light, mapSize, bias, normalBias, shadowType,
//           bounds: "export" | "default"}
export async function renderShadowPair(options) {
  const cameraJson = options.camera;
  const [width, height] = cameraJson.resolution;
  const gltf = await new GLTFLoader().loadAsync(options.gltf);
  const scene = gltf.scene;
  scene.background = null;
  const camera = gltf.cameras[0];
  camera.aspect = width / height;  // the export's aspectRatio; kept explicit
  camera.updateProjectionMatrix();

  const spec = cameraJson.lights[options.light];
  let light = null;
  const lights = [];
  scene.traverse((object) => { if (object.isLight) lights.push(object); });
  for (const candidate of lights) {
    // GLTFLoader keeps a node's glTF name in userData.name (its .name may get a "_1" when
    // the light and its node share a name, as the export's do).
    const named = [candidate, candidate.parent].some(
      (o) => o && (o.userData.name === spec.gltf_node || o.name === spec.gltf_node));
    if (named && light === null) light = candidate; else candidate.visible = false;
  }
  if (light === null) throw new Error(`no light named ${spec.gltf_node} in ${options.gltf}`);

  scene.traverse((object) => {
    if (!object.isMesh) return;
    object.castShadow = nodeExtras(object).casts_shadows !== false;  // extras: userData
    object.receiveShadow = true;
  });

  const renderer = new THREE.WebGLRenderer({ antialias: false, alpha: true,
                                             preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(width, height);
  renderer.setClearColor(0x000000, 0);
  renderer.shadowMap.enabled = true;
  renderer.shadowMap.type = THREE[options.shadowType];

  light.shadow.mapSize.set(options.mapSize, options.mapSize);
  light.shadow.bias = options.bias;
  light.shadow.normalBias = options.normalBias;
  scene.updateMatrixWorld(true);
  const defaultsSee = casterVerticesInShadowCamera(scene, light);  // updates the camera first
  const defaults = { shadow_camera: shadowCameraParameters(light),
                     caster_vertices_in_shadow_camera: defaultsSee };
  if (light.isDirectionalLight && options.bounds === "export") {
    // The node sits shadow_bounds.radius before the bounds' centre, looking at it.
    const r = spec.shadow_bounds.radius;
    Object.assign(light.shadow.camera, { left: -r, right: r, bottom: -r, top: r, near: 0, far: 2 * r });
    light.shadow.camera.updateProjectionMatrix();
  }
  const usedSees = casterVerticesInShadowCamera(scene, light);
  const used = { shadow_camera: shadowCameraParameters(light),
                 caster_vertices_in_shadow_camera: usedSees };

  // Float targets: linear radiance, no tone mapping, no output colour transform.
  const target = new THREE.WebGLRenderTarget(width, height,
    { type: THREE.FloatType, format: THREE.RGBAFormat, depthBuffer: true });
  const pictures = {};
  for (const [key, shadows] of [["on", true], ["off", false]]) {
    light.castShadow = shadows;
    renderer.shadowMap.needsUpdate = true;
    renderer.setRenderTarget(target);
    renderer.render(scene, camera);
    const pixels = new Float32Array(width * height * 4);
    renderer.readRenderTargetPixels(target, 0, 0, width, height, pixels);  // bottom row first
    pictures[key] = base64(pixels);
  }
  renderer.setRenderTarget(null);
  const gl = renderer.getContext();
  const result = {
    width, height, revision: THREE.REVISION,
    renderer: gl.getParameter(gl.getExtension("WEBGL_debug_renderer_info")?.UNMASKED_RENDERER_WEBGL
                              ?? gl.RENDERER),
    light: { type: light.type, name: light.name, intensity: light.intensity },
    camera_matrix_world: camera.matrixWorld.elements, camera_projection: camera.projectionMatrix.elements,
    defaults, used, on: pictures.on, off: pictures.off,
  };
  target.dispose();
  renderer.dispose();
  return result;
}
