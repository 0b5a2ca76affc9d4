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

// Share of the shadow casters' vertices inside the light's shadow camera (directional and
// spot: one camera; point: the cube's six faces are always all around, so null).
function casterVerticesInShadowCamera(scene, light) {
  if (light.isPointLight) return null;
  light.updateMatrixWorld(true);
  light.target.updateMatrixWorld(true);
  light.shadow.updateMatrices(light);
  const toClip = light.shadow.matrix.clone();  // bias * projection * view: [0, 1] texture space
  let inside = 0, total = 0;
  const p = new THREE.Vector3();
  scene.traverse((object) => {
    if (!object.isMesh || !object.castShadow) return;
    const positions = object.geometry.attributes.position;
    for (let i = 0; i < positions.count; i++) {
      p.fromBufferAttribute(positions, i).applyMatrix4(object.matrixWorld).applyMatrix4(toClip);
      total += 1;
      if ([p.x, p.y, p.z].every((c) => c >= -FRUSTUM_SLACK && c <= 1 + FRUSTUM_SLACK)) inside += 1;
    }
  });
  return { inside, total, share: total ? inside / total : 1 };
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
    // GLTFLoader puts node extras in userData; casts_shadows false must not cast.
    let node = object;
    while (node && node.userData.casts_shadows === undefined) node = node.parent;
    object.castShadow = node ? node.userData.casts_shadows !== false : true;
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
  const defaults = { shadow_camera: shadowCameraParameters(light),
                     caster_vertices_in_shadow_camera: casterVerticesInShadowCamera(scene, light) };
  if (light.isDirectionalLight && options.bounds === "export") {
    // The node sits shadow_bounds.radius before the bounds' centre, looking at it.
    const r = spec.shadow_bounds.radius;
    Object.assign(light.shadow.camera, { left: -r, right: r, bottom: -r, top: r, near: 0, far: 2 * r });
    light.shadow.camera.updateProjectionMatrix();
  }
  const used = { shadow_camera: shadowCameraParameters(light),
                 caster_vertices_in_shadow_camera: casterVerticesInShadowCamera(scene, light) };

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
