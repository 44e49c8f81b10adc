// The 3D view: mesh.glb with orbit controls, the input and the completed points as overlays.
//
// Frames: glTF is in metres and Y-up. A c2r3d GLB keeps the scan's frame under a root node
// `scan_frame` whose matrix stands the scan's up direction on +Y, so the overlays (scan frame,
// scan units, `metrics.units`) are scaled to metres and given the same rotation (`toViewer`)
// before drawing. Everything is drawn relative to the mesh's bounding-box centre, computed in
// float64, so georeferenced coordinates (hundreds of km) stay precise in float32 GPU buffers.

import * as THREE from "./vendor/three/three.module.min.js";
import { OrbitControls } from "./vendor/three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "./vendor/three/addons/loaders/GLTFLoader.js";
import { colormap } from "./clouds.js";

export class Viewer {
  constructor(canvas) {
    this.canvas = canvas;
    // preserveDrawingBuffer: the e2e test and "save image" read the canvas back
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setClearColor(0x20242c);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.001, 1000);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = true;
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x444455, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.8);
    sun.position.set(1, 2, 1.5);
    this.camera.add(sun); // light follows the camera, so the side you look at is lit
    this.scene.add(this.camera);
    this.root = new THREE.Group();
    this.scene.add(this.root);
    this.layers = {}; // name -> Object3D
    this.centre = new THREE.Vector3();
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
    const loop = () => {
      this.controls.update();
      this.renderer.render(this.scene, this.camera);
      requestAnimationFrame(loop);
    };
    loop();
  }

  resize() {
    const w = this.canvas.clientWidth || 1, h = this.canvas.clientHeight || 1;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  clear() {
    for (const obj of Object.values(this.layers)) {
      this.root.remove(obj);
      obj.traverse((o) => {
        o.geometry?.dispose();
        (Array.isArray(o.material) ? o.material : [o.material]).forEach((m) => m?.dispose());
      });
    }
    this.layers = {};
  }

  /**
   * Show a GLB; returns its triangles in the centred metre frame (for distances):
   * { vertices: Float64Array (V*3), faces: Uint32Array (F*3), centre: [x, y, z] metres,
   *   toViewer: row-major 3x3 rotation, scan frame -> the viewer's Y-up frame }.
   */
  async showMesh(buffer) {
    this.clear();
    const gltf = await new GLTFLoader().parseAsync(buffer, "");
    const scene = gltf.scene; // node 0 only: coarser LODs hang off MSFT_lod, not the scene
    scene.updateMatrixWorld(true);
    const meshes = [];
    scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
    if (!meshes.length) throw new Error("mesh.glb has no mesh");
    const box = new THREE.Box3().setFromObject(scene);
    box.getCenter(this.centre);
    const material = new THREE.MeshStandardMaterial({
      color: 0xb8c4d6, roughness: 0.65, metalness: 0.05, side: THREE.DoubleSide,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1, // points on the surface stay visible
    });
    this.meshMaterial = material;
    for (const m of meshes) {
      m.material = material;
      if (!m.geometry.getAttribute("normal")) m.geometry.computeVertexNormals();
    }
    const group = new THREE.Group();
    group.add(scene); // keeps the nodes' own transforms (a far-away mesh has a translation)
    group.position.copy(this.centre).negate();
    this.#add("mesh", group);
    this.meshes = meshes;
    this.#frame(box);
    return { ...this.#triangles(meshes), centre: this.centre.toArray(), toViewer: upRotation(scene) };
  }

  /** A per-vertex scalar the GLB carries (e.g. `_distance_to_scan`), or null. */
  vertexScalar(name) {
    const attr = this.meshes?.[0]?.geometry.getAttribute(name);
    return attr ? attr.array : null;
  }

  /** Colour the mesh by its per-vertex scalar `name` over [0, max], or back to plain grey. */
  colourMesh(name, max) {
    for (const m of this.meshes || []) {
      const values = name && m.geometry.getAttribute(name);
      if (values) {
        const rgb = new Float32Array(values.count * 3);
        for (let i = 0; i < values.count; i++) rgb.set(colormap(values.getX(i) / (max || 1)), i * 3);
        m.geometry.setAttribute("color", new THREE.BufferAttribute(rgb, 3));
      }
    }
    this.meshMaterial.vertexColors = !!name;
    this.meshMaterial.color.set(name ? 0xffffff : 0xb8c4d6);
    this.meshMaterial.needsUpdate = true;
  }

  #triangles(meshes) {
    let nv = 0, nf = 0;
    for (const mesh of meshes) {
      nv += mesh.geometry.getAttribute("position").count;
      nf += mesh.geometry.getIndex()?.count ?? mesh.geometry.getAttribute("position").count;
    }
    const v = new Float64Array(nv * 3), faces = new Uint32Array(nf);
    let vo = 0, fo = 0;
    for (const mesh of meshes) {
      const pos = mesh.geometry.getAttribute("position");
      const m = mesh.matrixWorld.elements;
      for (let i = 0; i < pos.count; i++) {
        const x = pos.getX(i), y = pos.getY(i), z = pos.getZ(i), o = (vo + i) * 3;
        v[o] = m[0] * x + m[4] * y + m[8] * z + m[12] - this.centre.x;
        v[o + 1] = m[1] * x + m[5] * y + m[9] * z + m[13] - this.centre.y;
        v[o + 2] = m[2] * x + m[6] * y + m[10] * z + m[14] - this.centre.z;
      }
      const index = mesh.geometry.getIndex();
      const count = index ? index.count : pos.count;
      for (let j = 0; j < count; j++) faces[fo + j] = vo + (index ? index.getX(j) : j);
      vo += pos.count;
      fo += count;
    }
    return { vertices: v, faces };
  }

  #frame(box) {
    const size = box.getSize(new THREE.Vector3()).length() || 1;
    this.camera.near = size / 1000;
    this.camera.far = size * 100;
    this.camera.position.set(0.75 * size, 0.5 * size, 0.95 * size);
    this.camera.updateProjectionMatrix();
    this.controls.target.set(0, 0, 0);
    this.controls.update();
    this.pointSize = size / 200;
  }

  #add(name, obj) {
    if (this.layers[name]) this.root.remove(this.layers[name]);
    this.layers[name] = obj;
    this.root.add(obj);
  }

  /** Points given already centred in metres (Float64Array N*3); `color` a hex or null (then per-point colours). */
  showPoints(name, centred, { color = 0xffa64d, colors = null } = {}) {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(centred), 3));
    if (colors) geometry.setAttribute("color", new THREE.BufferAttribute(colors, 3));
    const material = new THREE.PointsMaterial({
      size: this.pointSize || 0.005, color: colors ? 0xffffff : color, vertexColors: !!colors, sizeAttenuation: true,
    });
    this.#add(name, new THREE.Points(geometry, material));
  }

  /** Colour the `name` points by distances (Float64Array N) over [0, max], or back to one colour. */
  colourPoints(name, distances, max, color = 0xffa64d) {
    const points = this.layers[name];
    if (!points) return;
    if (distances) {
      const rgb = new Float32Array(distances.length * 3);
      for (let i = 0; i < distances.length; i++) rgb.set(colormap(distances[i] / (max || 1)), i * 3);
      points.geometry.setAttribute("color", new THREE.BufferAttribute(rgb, 3));
      points.material.vertexColors = true;
      points.material.color.set(0xffffff);
    } else {
      points.geometry.deleteAttribute("color");
      points.material.vertexColors = false;
      points.material.color.set(color);
    }
    points.material.needsUpdate = true;
  }

  setVisible(name, visible) {
    if (this.layers[name]) this.layers[name].visible = visible;
  }

  has(name) {
    return !!this.layers[name];
  }
}

/** The rotation of a c2r3d GLB's `scan_frame` root (row-major 3x3); identity for other GLBs. */
function upRotation(scene) {
  const root = scene.getObjectByName("scan_frame");
  if (!root) return [1, 0, 0, 0, 1, 0, 0, 0, 1];
  root.updateMatrix();
  const e = root.matrix.elements; // column-major
  return [e[0], e[4], e[8], e[1], e[5], e[9], e[2], e[6], e[10]];
}
