"""The web page in a real browser: Playwright drives Debian's Chromium (headless) against a real
``c2r3d serve`` (embedded broker + SQLite) on a free loopback port.

Skipped, with the reason, when the playwright package or /usr/bin/chromium is missing or the
browser cannot start (Playwright's own browser downloads are never used). Screenshots go to
``$C2R3D_E2E_ARTIFACTS`` (default: a pytest tmp dir, printed) and, with
``C2R3D_UPDATE_SCREENSHOTS=1``, also to ``docs/screenshots/``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import trimesh
from PIL import Image

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
JOB_TIMEOUT_MS = 180_000

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(420)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def artifacts_dir(tmp_path_factory) -> Path:
    path = Path(os.environ.get("C2R3D_E2E_ARTIFACTS") or tmp_path_factory.mktemp("e2e-artifacts"))
    path.mkdir(parents=True, exist_ok=True)
    print(f"\ne2e artifacts in {path}")
    return path


def save_screenshot(png: bytes, name: str, artifacts_dir: Path) -> None:
    (artifacts_dir / name).write_bytes(png)
    if os.environ.get("C2R3D_UPDATE_SCREENSHOTS") == "1":
        (ROOT / "docs" / "screenshots").mkdir(parents=True, exist_ok=True)
        (ROOT / "docs" / "screenshots" / name).write_bytes(png)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """``c2r3d serve`` in its own process group; stopped (TERM, then KILL) in ``finally``.
    Yields (base URL, data directory).
    """
    tmp = tmp_path_factory.mktemp("serve")
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("C2R3D_")}
    env.update(PYTHONUNBUFFERED="1", C2R3D_DATA_DIR=str(tmp / "data"))
    exe = Path(sys.executable).with_name("c2r3d")
    argv = [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]
    argv += ["serve", "--host", "127.0.0.1", "--port", str(port), "--data-dir", str(tmp / "data")]
    log = open(tmp / "serve.log", "wb")  # noqa: SIM115  (closed in finally)
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                pytest.fail(
                    f"c2r3d serve exited with {proc.returncode}: {(tmp / 'serve.log').read_text()[-3000:]}"
                )
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            if time.monotonic() > deadline:
                pytest.fail(f"c2r3d serve not ready in 90 s: {(tmp / 'serve.log').read_text()[-3000:]}")
            time.sleep(0.3)
        yield base, tmp / "data"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        log.close()


@pytest.fixture(scope="module")
def server(served) -> str:
    return served[0]


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright Python package is not installed (pip install playwright)")
    if not CHROMIUM.exists():
        pytest.skip(f"Debian's chromium is not installed at {CHROMIUM} (apt-get install -y chromium)")
    with sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=60_000)
        except Exception as exc:  # any launch failure is an environment problem: say which
            pytest.skip(f"chromium at {CHROMIUM} failed to launch: {str(exc).splitlines()[0]}")
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(server + "/")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    yield page
    context.close()
    assert errors == [], f"uncaught errors in the page: {errors}"


def canvas_pixels(page) -> np.ndarray:
    png = page.locator("#viewer-canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float32)


def settled_pixels(page) -> np.ndarray:
    """The canvas after two animation frames (the render loop has drawn the latest state)."""
    page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    return canvas_pixels(page)


def changed_share(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels whose colour changed visibly (any channel by more than 24 of 255)."""
    return float((np.abs(a - b).max(axis=2) > 24).mean())


def test_ui_pre_selects_the_registry_default_and_offers_the_export_fields(page, server):
    from models.pipeline import DEFAULT_METHOD

    page.wait_for_function("document.querySelectorAll('#method option').length > 0")
    assert page.input_value("#method") == DEFAULT_METHOD
    for field in ("#units", "#up", "#faces", "#lod", "#formats input[value=stl]"):
        assert page.locator(field).count() == 1, field


def test_ui_scan_to_mesh_in_the_browser(page, server, artifacts_dir):
    methods = page.eval_on_selector_all("#method option", "els => els.map(e => e.value)")
    assert "poisson" in methods
    page.select_option("#method", "poisson")
    page.fill("#resolution", "32")
    page.set_input_files("#file-input", str(SAMPLES / "milk.pcd"))
    page.click("#submit-button")
    # the job list shows it, then it succeeds and the viewer loads mesh.glb
    page.wait_for_selector(".job[data-status]", timeout=30_000)
    page.wait_for_selector(".job[data-status=succeeded]", timeout=JOB_TIMEOUT_MS)
    page.wait_for_selector("#viewer[data-state=ready]", timeout=60_000)
    job_id = page.get_attribute("#viewer", "data-job-id")
    job = httpx.get(f"{server}/jobs/{job_id}").json()
    assert job["status"] == "succeeded"

    # the canvas shows something: a blank WebGL canvas is one clear colour
    with_points = settled_pixels(page)
    assert with_points.std() > 10, f"viewer canvas looks blank (pixel std {with_points.std():.2f})"
    save_screenshot(page.screenshot(full_page=True), "ui-job.png", artifacts_dir)

    # distances computed in the page agree with the service's own input fidelity: overlay and mesh
    # share one frame and unit (a wrong scale or offset would be off by orders of magnitude)
    mean_m = float(page.get_attribute("#distance-table", "data-mean-m"))
    server_mean = job["metrics"]["input_fidelity"]["mean"]  # milk.pcd is in metres
    assert 0.8 < mean_m / server_mean < 1.3, (mean_m, server_mean)
    assert page.is_enabled("#color-distance") and not page.is_hidden("#legend")

    # toggling the input-points overlay changes the picture, and nothing else does
    assert changed_share(settled_pixels(page), with_points) < 0.0005
    page.uncheck("#show-input")
    hidden = changed_share(settled_pixels(page), with_points)
    page.check("#show-input")
    page.uncheck("#color-distance")
    recoloured = changed_share(settled_pixels(page), with_points)
    print(f"changed pixels: input points hidden {hidden:.4f}, distance colours off {recoloured:.4f}")
    assert hidden > 0.005 and recoloured > 0.005
    assert page.is_hidden("#legend")
    page.check("#color-distance")

    # every artifact has a download button; the GLB downloads intact
    names = page.eval_on_selector_all("#downloads button", "els => els.map(e => e.dataset.artifact)")
    assert sorted(names) == sorted(a["name"] for a in job["artifacts"])
    with page.expect_download() as info:
        page.click('#downloads button[data-artifact="mesh.glb"]')
    glb = artifacts_dir / "mesh.glb"
    info.value.save_as(glb)
    sha = {a["name"]: a["sha256"] for a in job["artifacts"]}["mesh.glb"]
    assert hashlib.sha256(glb.read_bytes()).hexdigest() == sha
    mesh = trimesh.load(glb, file_type="glb", force="mesh")
    assert len(mesh.faces) > 100

    # metrics beside the viewer
    assert page.inner_text('#metrics-table tr[data-key="mesh.vertices"] td:last-child') == str(
        job["metrics"]["mesh"]["vertices"]
    )


def test_ui_bad_file_shows_the_api_error(page, server, artifacts_dir):
    garbage = bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8))
    expected = httpx.post(f"{server}/reconstruct", files={"file": ("garbage.bin", garbage)}).json()["error"]
    page.set_input_files(
        "#file-input", {"name": "garbage.bin", "mimeType": "application/octet-stream", "buffer": garbage}
    )
    page.click("#submit-button")
    page.wait_for_selector("#submit-error:not([hidden])", timeout=30_000)
    text = page.inner_text("#submit-error")
    assert text == f"415 {expected['code']}: {expected['message']}"
    save_screenshot(page.screenshot(), "ui-error.png", artifacts_dir)


def test_ui_several_files_make_one_batch_grouped_in_the_list(page, server, artifacts_dir):
    scans = [SAMPLES / "milk.pcd", SAMPLES / "4096_obj_06.pcd"]
    page.select_option("#method", "poisson")
    page.fill("#resolution", "32")
    page.set_input_files("#file-input", [str(s) for s in scans])
    page.click("#submit-button")
    group = page.locator(".batch").first
    group.wait_for(timeout=30_000)
    assert group.locator(".job").count() == 2
    page.wait_for_function(
        "() => [...document.querySelectorAll('.batch')][0]"
        ".querySelectorAll('.job[data-status=succeeded]').length === 2",
        timeout=JOB_TIMEOUT_MS,
    )
    assert "2 succeeded" in group.locator(".head").inner_text()
    save_screenshot(page.screenshot(), "ui-batch.png", artifacts_dir)


def test_ui_distance_code_on_a_known_mesh(page):
    """clouds.js in the browser: distances to a unit cube's triangles from points at known distances."""
    result = page.evaluate(
        """async () => {
          const { pointToMeshDistances } = await import('/ui/clouds.js');
          // unit cube [0,1]^3, 8 vertices, 12 triangles
          const v = new Float64Array([0,0,0, 1,0,0, 1,1,0, 0,1,0, 0,0,1, 1,0,1, 1,1,1, 0,1,1]);
          const f = new Uint32Array([0,2,1, 0,3,2, 4,5,6, 4,6,7, 0,1,5, 0,5,4,
                                     2,3,7, 2,7,6, 1,2,6, 1,6,5, 0,4,7, 0,7,3]);
          // face centre above the top (0.25), inside near a side (0.1), on a face, far corner
          const p = new Float64Array([0.5,0.5,1.25, 0.1,0.5,0.5, 0.3,0.7,0, 2,2,2]);
          return Array.from(pointToMeshDistances(p, v, f));
        }"""
    )
    np.testing.assert_allclose(result, [0.25, 0.1, 0.0, np.sqrt(3)], atol=1e-9)


def _job(job_id: str, status: str, **fields) -> dict:
    """A JobPublic-shaped row for the page (only what it reads)."""
    return {
        "id": job_id,
        "status": status,
        "stage": fields.pop("stage", status),
        "progress": fields.pop("progress", 0.0),
        "method": "poisson",
        "options": {"resolution": 64},
        "metadata": {},
        "batch_id": None,
        "input": {"filename": f"{job_id}.ply", "format": "ply", "bytes": 1000},
        "error": None,
        "timings": {},
        "metrics": {},
        "artifacts": [],
        **fields,
    }


def test_ui_job_list_shows_progress_failures_and_sends_the_key(page):
    """The job list as the API describes it (answers stubbed in the browser), and the key header."""
    rows = [
        _job("running1", "running", stage="reconstruct", progress=0.4),
        _job(
            "failed1",
            "failed",
            error={"code": "reconstruction_failed", "message": "poisson produced no surface", "details": {}},
        ),
    ]
    seen_keys: list[str | None] = []

    def jobs_route(route):
        seen_keys.append(route.request.headers.get("x-api-key"))
        route.fulfill(json={"data": rows, "count": len(rows), "next_cursor": None})

    page.route("**/jobs?limit=*", jobs_route)
    page.fill("#api-key", "secret-key-123")
    page.click("#key-save")
    page.wait_for_selector('.job[data-job-id="failed1"]', timeout=10_000)
    assert page.evaluate("sessionStorage.getItem('c2r3d.apiKey')") == "secret-key-123"
    assert seen_keys[-1] == "secret-key-123"
    running = page.locator('.job[data-job-id="running1"]')
    assert running.locator(".stage").inner_text() == "reconstruct 40%"
    assert running.locator("progress").get_attribute("value") is not None
    failed = page.locator('.job[data-job-id="failed1"] .job-error')
    assert failed.inner_text() == "reconstruction_failed: poisson produced no surface"
    page.click("#key-clear")
    assert page.evaluate("sessionStorage.getItem('c2r3d.apiKey')") is None


def test_ui_georeferenced_mesh_with_per_vertex_distances(page, tmp_path):
    """A job whose GLB sits at UTM-sized coordinates and carries ``_DISTANCE_TO_SCAN`` (answers
    stubbed in the browser): the page centres in float64, so points 2 cm off a 1 m sphere measure
    2 cm, not the ~0.5 m float32 step at 5e6 m; the mesh colours by its own distances.
    """
    from models.export.gltf import write_glb
    from models.structures import Mesh

    origin = np.array([500_000.0, 5_000_000.0, 100.0])
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    mesh = Mesh(
        vertices=sphere.vertices + origin,
        faces=np.asarray(sphere.faces, dtype=np.int64),
        vertex_attributes={"distance_to_scan": np.abs(sphere.vertices[:, 2]) * 0.01},
    )
    write_glb(mesh, tmp_path / "mesh.glb", {"units": "m"})
    glb = (tmp_path / "mesh.glb").read_bytes()
    directions = np.random.default_rng(1).normal(size=(2000, 3))
    points = origin + 1.02 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    xyz = "\n".join(f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in points).encode()
    job = _job(
        "geo1",
        "succeeded",
        stage="done",
        progress=1.0,
        input={"filename": "site.xyz", "format": "xyz", "bytes": len(xyz)},
        metrics={"units": "m", "mesh": {"vertices": len(mesh.vertices)}},
        artifacts=[
            {
                "name": "mesh.glb",
                "size": len(glb),
                "sha256": hashlib.sha256(glb).hexdigest(),
                "media_type": "model/gltf-binary",
                "url": "/jobs/geo1/artifacts/mesh.glb",
            }
        ],
    )
    page.route("**/reconstruct", lambda route: route.fulfill(status=202, json=job))
    page.route("**/jobs?limit=*", lambda route: route.fulfill(json={"data": [job], "count": 1}))
    page.route("**/jobs/geo1/artifacts/mesh.glb", lambda route: route.fulfill(body=glb))
    page.set_input_files("#file-input", {"name": "site.xyz", "mimeType": "text/plain", "buffer": xyz})
    page.click("#submit-button")
    page.wait_for_selector("#viewer[data-state=ready]", timeout=30_000)
    mean_m = float(page.get_attribute("#distance-table", "data-mean-m"))
    # 2 cm plus at most the facets' sagitta (~1 mm at this subdivision)
    assert 0.019 < mean_m < 0.0215, mean_m
    assert "input point" in page.inner_text("#legend-caption")
    coloured = settled_pixels(page)
    assert coloured.std() > 10
    # without the input overlay the legend describes the mesh's own per-vertex distances
    page.uncheck("#show-input")
    page.uncheck("#color-distance")
    plain = settled_pixels(page)
    page.check("#color-distance")
    assert changed_share(settled_pixels(page), plain) > 0.01


def _column_scan(positions: np.ndarray):
    """A standing column (8 x 8 x 30 cm on a 20 x 8 cm foot), Z-up, scanned from ``positions``."""
    from dataclasses import replace as dc_replace

    from models.data.scanner import SCANNER_PRESETS, scan_mesh_detailed

    column = trimesh.util.concatenate(
        [
            trimesh.creation.box(
                (0.08, 0.08, 0.30), trimesh.transformations.translation_matrix((0, 0, 0.17))
            ),
            trimesh.creation.box(
                (0.20, 0.08, 0.02), trimesh.transformations.translation_matrix((0.04, 0, 0.01))
            ),
        ]
    )
    config = dc_replace(SCANNER_PRESETS["tripod-2-views"], floor=False, max_rays=20_000, min_rays=10_000)
    return scan_mesh_detailed(column, config, seed=0, units="m", scanner_positions=positions).cloud


def _z_up_e57(path: Path) -> None:
    import pye57

    positions = np.array([[0.0, -1.0, 0.4], [0.9, 0.6, 0.4]])
    cloud = _column_scan(positions)
    with pye57.E57(str(path), mode="w") as e57:
        for k, origin in enumerate(positions):
            local = cloud.points[cloud.scan_index == k].astype(np.float64) - origin
            data = {f"cartesian{a}": local[:, i].copy() for i, a in enumerate("XYZ")}
            e57.write_scan_raw(data, rotation=np.array([1.0, 0, 0, 0]), translation=origin.astype(float))


def _y_down_camera_pcd(path: Path) -> None:
    camera = np.array([0.0, -0.8, 0.17])
    cloud = _column_scan(camera[None])
    p = cloud.points.astype(np.float64) - camera
    # optical frame: x right, y down, z forward (the camera looks along world +y)
    optical = np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1)
    body = "\n".join(f"{x:.5f} {y:.5f} {z:.5f}" for x, y, z in optical)
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(optical)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(optical)}\nDATA ascii\n{body}\n"
    )


def _silhouette(pixels: np.ndarray, border: int = 8) -> tuple[float, float]:
    """(height, width) in pixels of what differs from the viewer's clear colour 0x20242c, inside
    a ``border`` (the canvas's rounded corners show the page behind), stray pixels ignored.
    """
    inner = pixels[border:-border, border:-border]
    drawn = np.abs(inner - np.array([0x20, 0x24, 0x2C], dtype=np.float32)).max(axis=2) > 24
    rows, cols = np.nonzero(drawn)
    (top, bottom), (left, right) = np.percentile(rows, [0.5, 99.5]), np.percentile(cols, [0.5, 99.5])
    return float(bottom - top), float(right - left)


@pytest.mark.parametrize(
    "name,write,up,source",
    [
        ("column.e57", _z_up_e57, [0.0, 0.0, 1.0], "format"),
        ("column_camera.pcd", _y_down_camera_pcd, [0.0, -1.0, 0.0], "camera"),
    ],
)
def test_ui_z_up_e57_and_y_down_camera_pcd_open_upright(
    page, server, artifacts_dir, tmp_path, name, write, up, source
):
    scan = tmp_path / name
    write(scan)
    page.select_option("#method", "poisson")
    page.fill("#resolution", "48")
    page.set_input_files("#file-input", str(scan))
    page.click("#submit-button")
    page.wait_for_selector(f'.job[data-status=succeeded]:has-text("{name}")', timeout=JOB_TIMEOUT_MS)
    page.locator(f'.job:has-text("{name}")').first.click()
    page.wait_for_selector("#viewer[data-state=ready]", timeout=60_000)
    job = httpx.get(f"{server}/jobs/{page.get_attribute('#viewer', 'data-job-id')}").json()
    assert job["input"]["filename"] == name
    assert (job["metrics"]["up"]["up"], job["metrics"]["up"]["source"]) == (up, source)
    overlay = page.is_enabled("#show-input")  # the page parses PCD, not E57
    if overlay:
        page.uncheck("#show-input")
    page.evaluate("() => { document.querySelector('#legend').style.visibility = 'hidden'; }")
    height, width = _silhouette(settled_pixels(page))
    page.evaluate("() => { document.querySelector('#legend').style.visibility = ''; }")
    if overlay:
        page.check("#show-input")
    save_screenshot(
        page.locator("#viewer-canvas").screenshot(), f"ui-upright-{scan.suffix[1:]}.png", artifacts_dir
    )
    # a 30 cm column on an 8 cm base: upright it is much taller than wide on screen
    assert height > 1.5 * width, (height, width)
    if overlay:
        # the overlay was rotated with the mesh: the page's distances agree with the service's
        mean_m = float(page.get_attribute("#distance-table", "data-mean-m"))
        assert 0.5 < mean_m / job["metrics"]["input_fidelity"]["mean"] < 2.0


# last in the module on purpose: once a key exists, the shared server refuses key-less calls
def test_ui_with_api_keys_lists_jobs_only_after_the_key_is_entered(page, served):
    _base, data_dir = served
    exe = Path(sys.executable).with_name("c2r3d")
    argv = [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("C2R3D_")}
    key = subprocess.run(
        [*argv, "keys", "create", "--tenant", "station-3", "--data-dir", str(data_dir)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.strip()
    page.reload()
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    page.wait_for_selector("#jobs-error:not([hidden])", timeout=15_000)
    assert page.inner_text("#jobs-error").startswith("401 unauthorized")
    page.fill("#api-key", key)
    page.click("#key-save")
    page.wait_for_selector("#jobs-error", state="hidden", timeout=15_000)
    # the new tenant has no jobs yet; the local tenant's jobs are not shown to it
    page.wait_for_selector("#jobs li.muted", timeout=15_000)
    assert page.locator(".job").count() == 0
