"""The page's files as the API serves them (no browser): `/`, `/ui/...`, security headers, 404s,
and that every module the page imports is really shipped (a missing vendored file would only
show up as a blank page in a browser).
"""

from __future__ import annotations

import hashlib
import re

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.routes.ui import STATIC_DIR
from worker.settings import Settings

#: an import statement (line start, so doc comments quoting `from 'three'` do not count) of a bare name
BARE = re.compile(r"""^(?:import\b[^\n]*?|\}\s*)from\s*["']([^./"'][^"']*)["']""", re.M)
IMPORT = re.compile(r"""(?:\bfrom\s*|\bimport\s*\(?\s*)["'](\.{1,2}/[^"']+)["']""")


@pytest.fixture
def client(tmp_path):
    return TestClient(create_app(Settings(data_dir=tmp_path), sender=lambda job_id: None))


def test_index_is_the_page_with_a_strict_content_security_policy(client):
    r = client.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    assert '<script type="module" src="/ui/app.js">' in r.text
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-eval" not in csp and "http" not in csp
    assert r.headers["x-content-type-options"] == "nosniff"


def test_ui_file_modules_are_served_as_javascript(client):
    for path in ("/ui/app.js", "/ui/vendor/three/three.module.min.js"):
        r = client.get(path)
        assert r.status_code == 200, path
        assert r.headers["content-type"].startswith("text/javascript"), path


def test_ui_file_revalidation_answers_304_for_the_same_etag(client):
    first = client.get("/ui/app.js")
    etag = first.headers["etag"]
    again = client.get("/ui/app.js", headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    other = client.get("/ui/app.js", headers={"If-None-Match": '"stale"'})
    assert other.status_code == 200 and other.content == first.content


@pytest.mark.parametrize(
    "path", ["/ui/nope.js", "/ui/..%2f..%2fpyproject.toml", "/ui/%2e%2e/routes/ui.py", "/ui/vendor"]
)
def test_ui_file_outside_or_missing_answers_the_json_404(client, path):
    r = client.get(path)
    assert r.status_code == 404
    assert r.json()["error"]["code"] == "not_found"


def test_index_references_only_shipped_files():
    html = (STATIC_DIR / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="/ui/([^"]+)"', html)
    assert refs, "the page references no /ui/ file"
    missing = [r for r in refs if not (STATIC_DIR / r).is_file()]
    assert missing == []


def test_every_relative_import_of_the_page_resolves_to_a_shipped_file():
    checked = 0
    for js in STATIC_DIR.rglob("*.js"):
        for target in IMPORT.findall(js.read_text(encoding="utf-8")):
            assert (js.parent / target).resolve().is_file(), f"{js.relative_to(STATIC_DIR)} imports {target}"
            checked += 1
        # a bare specifier ('three') needs an import map, which the CSP forbids inline
        bare = BARE.findall(js.read_text(encoding="utf-8"))
        assert bare == [], f"{js.relative_to(STATIC_DIR)} imports bare {bare}"
    assert checked >= 10


def test_vendored_files_match_the_hashes_the_vendor_script_recorded():
    vendor = STATIC_DIR / "vendor" / "three"
    recorded = dict(
        (path.removeprefix("./"), digest)
        for digest, path in re.findall(
            r"^\s+([0-9a-f]{64})\s+(\S+)$", (vendor / "VENDORED.md").read_text(), re.M
        )
    )
    assert "three.module.min.js" in recorded and "addons/loaders/GLTFLoader.js" in recorded
    actual = {
        str(p.relative_to(vendor)): hashlib.sha256(p.read_bytes()).hexdigest() for p in vendor.rglob("*.js")
    }
    assert actual == recorded
