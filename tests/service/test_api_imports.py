"""The API process validates, estimates and queues without importing torch or open3d: the
method registry names its implementations lazily (``models.registry``), so an API image needs
neither (docs/service.md, "Deploy").
"""

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import sys, tempfile
    from pathlib import Path

    from fastapi.testclient import TestClient

    from service.app import create_app
    from tests.worker.helpers import write_scan
    from worker.settings import Settings

    folder = Path(tempfile.mkdtemp())
    settings = Settings(data_dir=folder, api_keys_required=False)
    app = create_app(settings, sender=lambda job_id: None)
    scan = write_scan(folder / "s.ply", n=400).read_bytes()
    with TestClient(app, base_url="http://localhost") as client:
        answers = [
            client.get("/methods").status_code,
            client.post("/estimate", files={"file": ("s.ply", scan)}).status_code,
            client.post("/reconstruct", files={"file": ("s.ply", scan)}).status_code,
            client.post("/reconstruct", files={"file": ("s.ply", scan)}, data={"method": "poisson"}).status_code,
            client.get("/jobs").status_code,
            client.get("/readyz").status_code,
        ]
    print(answers)
    print(sorted({"torch", "open3d"} & set(sys.modules)))
    """
)


def test_the_api_answers_submissions_without_importing_torch_or_open3d():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    answers, heavy = done.stdout.strip().splitlines()[-2:]
    assert answers.startswith("[200, 200, 202, 202, 200, ") and answers.endswith(("200]", "503]")), answers
    assert heavy == "[]", done.stdout
