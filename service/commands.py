"""Service commands of the ``c2r3d`` CLI: ``serve``, ``worker``, ``keys create``, ``db upgrade``,
``db current``, ``submit``, ``submit-batch`` (the clients draw an upload bar, and with ``--wait`` a
job or batch progress bar, on stderr; stdout stays the JSON of the job or batch). ``service/cli.py`` calls ``register(app)``; heavy imports happen inside commands.
"""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

TERMINAL = ("succeeded", "failed", "cancelled")


def _settings(data_dir: Path | None = None, broker: str | None = None, db: str | None = None):
    from worker.settings import get_settings

    updates = {k: v for k, v in {"data_dir": data_dir, "broker_url": broker, "database_url": db}.items() if v}
    settings = get_settings()
    return settings.model_copy(update=updates) if updates else settings


def serve(
    host: Annotated[
        str, typer.Option(help="interface to listen on; anything but loopback requires API keys")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port of the API")] = 8000,
    data_dir: Annotated[
        Path | None, typer.Option(help="database, artifacts, uploads, broker (C2R3D_DATA_DIR)")
    ] = None,
    broker: Annotated[
        str | None, typer.Option(help="redis:// or amqp:// URL; default: an embedded broker")
    ] = None,
    db: Annotated[
        str | None, typer.Option(help="SQLAlchemy URL, e.g. postgresql://...; default: SQLite")
    ] = None,
) -> None:
    """Run the REST API and a worker on this machine (embedded broker + SQLite unless told otherwise)."""
    from service.embedded import serve as run
    from worker.logs import configure_logging

    settings = _settings(data_dir, broker, db)
    configure_logging(settings)
    run(settings, host=host, port=port, embedded_broker=broker is None)


def api(
    host: Annotated[str, typer.Option(help="interface to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port")] = 8000,
    proxy_headers: Annotated[
        bool, typer.Option(help="trust X-Forwarded-For/-Proto from the proxy in front (uvicorn's)")
    ] = False,
) -> None:
    """Run the REST API alone for scale-out (workers, broker and job store from the settings), with
    the settings' log level and format for the API's and uvicorn's own lines.
    """
    import uvicorn

    from service.app import create_app
    from worker.logs import configure_logging

    settings = _settings()
    configure_logging(settings)
    uvicorn.run(
        create_app(settings),
        host=host,
        port=port,
        proxy_headers=proxy_headers,
        log_config=None,  # uvicorn's loggers reach the root handler configure_logging installed
        log_level=settings.log_level,
    )


def worker(
    role: Annotated[
        str,
        typer.Option(help="all (reconstructions and a webhook pool), reconstruct, or webhooks"),
    ] = "all",
    queues: Annotated[str | None, typer.Option(help="comma-separated queues (default: the role's)")] = None,
    concurrency: Annotated[
        int | None, typer.Option(help="jobs at once (default: C2R3D_WORKER_CONCURRENCY)")
    ] = None,
    data_dir: Annotated[Path | None, typer.Option()] = None,
    broker: Annotated[str | None, typer.Option(help="default: C2R3D_BROKER_URL")] = None,
    db: Annotated[str | None, typer.Option(help="default: C2R3D_DATABASE_URL")] = None,
) -> None:
    """Run a worker for scale-out (Redis/RabbitMQ broker and PostgreSQL from settings or flags)."""
    from worker.logs import configure_logging
    from worker.main import ROLES, run_worker

    if role not in ROLES:
        raise typer.BadParameter(f"{role!r} is not one of {', '.join(ROLES)}", param_hint="--role")
    settings = _settings(data_dir, broker, db)
    configure_logging(settings)
    run_worker(
        settings,
        role=role,
        queues=queues.split(",") if queues else None,
        concurrency=concurrency,
    )


keys_app = typer.Typer(help="API keys (stored hashed; shown once).", no_args_is_help=True)


@keys_app.command("create")
def keys_create(
    tenant: Annotated[str, typer.Option(help="tenant the key belongs to")],
    data_dir: Annotated[Path | None, typer.Option()] = None,
    db: Annotated[str | None, typer.Option()] = None,
) -> None:
    """Create an API key for TENANT and print it (once)."""
    from worker import tenants
    from worker.db import init_db, session_scope

    settings = _settings(data_dir, None, db)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    init_db(settings.resolved_database_url)
    with session_scope(settings.resolved_database_url) as session:
        typer.echo(tenants.create_key(session, tenant))


db_app = typer.Typer(help="The job store's schema (Alembic migrations).", no_args_is_help=True)


@db_app.command("upgrade")
def db_upgrade(
    revision: Annotated[str, typer.Argument(help="target revision")] = "head",
    data_dir: Annotated[Path | None, typer.Option()] = None,
    db: Annotated[str | None, typer.Option(help="SQLAlchemy URL (default: C2R3D_DATABASE_URL)")] = None,
) -> None:
    """Migrate the job store to REVISION (default: the newest); safe to run while others start."""
    from worker.db import upgrade

    settings = _settings(data_dir, None, db)
    typer.echo(f"job store at revision {upgrade(settings.resolved_database_url, revision)}")


@db_app.command("current")
def db_current(
    data_dir: Annotated[Path | None, typer.Option()] = None,
    db: Annotated[str | None, typer.Option()] = None,
) -> None:
    """Print the job store's revision and the newest one; exit 1 when it is behind."""
    from worker.db import current_revision, head_revision

    settings = _settings(data_dir, None, db)
    current, head = current_revision(settings.resolved_database_url), head_revision()
    typer.echo(f"current {current or 'none'}, newest {head}")
    if current != head:
        raise typer.Exit(1)


def _client(server: str, key: str | None):
    import httpx

    headers = {"X-API-Key": key} if key else {}
    return httpx.Client(base_url=server.rstrip("/"), headers=headers, timeout=httpx.Timeout(30, read=600))


def _check(response) -> dict:
    if response.status_code >= 400:
        try:
            error = response.json()["error"]
            message = f"[{error['code']}] {error['message']}"
        except (ValueError, KeyError):
            message = response.text[:200]
        typer.echo(f"c2r3d: error: {response.status_code} {message}", err=True)
        raise typer.Exit(2)
    return response.json() if response.content else {}


class _ReadProgress:
    """A file that advances an upload bar as httpx reads it (everything else is the file's own)."""

    def __init__(self, fh, advance):
        self._fh, self._advance = fh, advance

    def read(self, size: int = -1) -> bytes:
        data = self._fh.read(size)
        self._advance(len(data))
        return data

    def __getattr__(self, name):
        return getattr(self._fh, name)


@contextmanager
def _upload_bar(paths: list[Path]):
    """An upload progress bar (bytes sent, rate) on stderr; yields ``wrap(file) -> file``."""
    from rich.console import Console
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TransferSpeedColumn

    total = sum(p.stat().st_size for p in paths)
    columns = (TextColumn("upload"), BarColumn(), DownloadColumn(), TransferSpeedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("upload", total=total)

        def wrap(fh):
            return _ReadProgress(fh, lambda n: bar.advance(task, n))

        yield wrap


def _wait(client, job_id: str, poll: float) -> dict:
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task("queued", total=1.0)
        while True:
            job = _check(client.get(f"/jobs/{job_id}"))
            bar.update(task, completed=job["progress"], description=f"{job['status']}: {job['stage']}")
            if job["status"] in TERMINAL:
                return job
            time.sleep(poll)


#: artifacts a job submitted with --format also writes beside its meshes
NON_MESH_OUTPUTS = ("metrics", "preview")


def _export_fields(formats: str | None, faces: int | None, lod: bool) -> dict[str, str]:
    """``--format/--faces/--lod`` as the API's form fields (``outputs`` = the formats + metrics and
    preview); an unknown format exits 2 before anything is uploaded.
    """
    from models.export import EXPORTERS

    fields: dict[str, str] = {}
    if formats:
        names = list(dict.fromkeys(f.strip().lower() for f in formats.split(",") if f.strip()))
        unknown = sorted(set(names) - set(EXPORTERS))
        if unknown or not names:
            typer.echo(
                f"c2r3d: error: [invalid_option] unknown formats {unknown or formats!r}; "
                f"valid: {','.join(sorted(EXPORTERS))}",
                err=True,
            )
            raise typer.Exit(2)
        fields["outputs"] = ",".join([*names, *NON_MESH_OUTPUTS])
    if faces is not None:
        fields["faces"] = str(faces)
    if lod:
        fields["lod"] = "true"
    return fields


def _main_mesh(fields: dict[str, str]) -> str:
    """The artifact ``--wait`` downloads: the first ``--format`` asked for (``mesh.glb`` without one)."""
    from worker.submit import OUTPUTS

    first = fields.get("outputs", "glb").split(",")[0]
    return OUTPUTS.get(first, "mesh.glb")


FormatOption = Annotated[
    str | None,
    typer.Option(
        "--format", help="mesh formats, comma-separated: glb,ply,obj,stl,usdz,usd (default: glb,ply)"
    ),
]
FacesOption = Annotated[int | None, typer.Option(help="face budget of mesh.<ext> (decimation)")]
LodOption = Annotated[bool, typer.Option("--lod", help="also write levels of detail (25 %, 5 %)")]


#: tries of one part of a resumable upload before the client gives up (the upload can be resumed)
PART_TRIES = 5


def _resumable_upload(client, scan: Path, part_bytes: int, upload_id: str | None) -> str:
    """Send SCAN by the resumable upload (create -> parts -> commit) and return its upload id; a
    part whose connection drops is sent again (up to ``PART_TRIES`` times, with backoff), and
    ``upload_id`` resumes an earlier upload of the same file after the parts it already holds.
    """
    import httpx

    size = scan.stat().st_size
    if upload_id:
        upload = _check(client.get(f"/uploads/{upload_id}"))
        if upload["size"] != size:
            typer.echo(
                f"c2r3d: error: upload {upload_id} is {upload['size']} bytes, {scan} is {size}", err=True
            )
            raise typer.Exit(2)
    else:
        upload = _check(client.post("/uploads", json={"filename": scan.name, "size": size}))
        typer.echo(f"upload {upload['id']} (resume with --upload-id {upload['id']})", err=True)
    if upload["status"] == "committed":
        return upload["id"]
    part = min(part_bytes, upload["part_size_limit"])
    stored = set(upload["parts"])
    with _upload_bar([scan]) as wrap, open(scan, "rb") as fh:
        counted = wrap(fh)
        for number, offset in enumerate(range(0, size, part), start=1):
            if number in stored:
                fh.seek(offset + part)
                counted._advance(min(part, size - offset))
                continue
            fh.seek(offset)
            data = counted.read(part)
            for attempt in range(1, PART_TRIES + 1):
                try:
                    _check(client.put(f"/uploads/{upload['id']}/parts/{number}", content=data))
                    break
                except httpx.TransportError as exc:
                    if attempt == PART_TRIES:
                        typer.echo(
                            f"c2r3d: error: part {number} failed {PART_TRIES} times ({exc}); "
                            f"resume with --upload-id {upload['id']}",
                            err=True,
                        )
                        raise typer.Exit(2) from None
                    time.sleep(min(2.0**attempt * 0.25, 10.0))
    _check(client.post(f"/uploads/{upload['id']}/commit"))
    return upload["id"]


def submit(
    scan: Annotated[Path, typer.Argument(exists=True, dir_okay=False)],
    server: Annotated[str, typer.Option(help="base URL of the service")] = "http://127.0.0.1:8000",
    method: Annotated[str | None, typer.Option()] = None,
    resolution: Annotated[int | None, typer.Option()] = None,
    formats: FormatOption = None,
    faces: FacesOption = None,
    lod: LodOption = False,
    key: Annotated[str | None, typer.Option(envvar="C2R3D_API_KEY", help="API key")] = None,
    wait: Annotated[bool, typer.Option(help="poll until the job ends, then download its mesh")] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            help="where --wait puts the mesh (default: SCAN's name with the mesh's suffix, in the working directory)"
        ),
    ] = None,
    resumable_above: Annotated[
        int, typer.Option(help="files larger than this many bytes go by the resumable upload")
    ] = 256 * 1024**2,
    part_bytes: Annotated[int, typer.Option(help="part size of the resumable upload")] = 64 * 1024**2,
    upload_id: Annotated[
        str | None, typer.Option(help="resume this earlier resumable upload of SCAN")
    ] = None,
) -> None:
    """Send SCAN to a C2R3D server; print the job (and with --wait, download its mesh).

    A large SCAN (``--resumable-above``) goes by the resumable upload, part by part, so a dropped
    connection re-sends one part, not the file; ``--upload-id`` resumes after a crash.
    """
    fields = {k: str(v) for k, v in {"method": method, "resolution": resolution}.items() if v is not None}
    fields.update(_export_fields(formats, faces, lod))
    with _client(server, key) as client:
        if upload_id or scan.stat().st_size > resumable_above:
            fields["upload_id"] = _resumable_upload(client, scan, part_bytes, upload_id)
            # form fields only, still multipart: a (None, value) part is a plain field in httpx
            job = _check(client.post("/reconstruct", files={k: (None, v) for k, v in fields.items()}))
        else:
            with _upload_bar([scan]) as wrap, open(scan, "rb") as fh:
                job = _check(client.post("/reconstruct", files={"file": (scan.name, wrap(fh))}, data=fields))
        if wait:
            job = _wait(client, job["id"], poll=0.5)
            if job["status"] == "succeeded":
                name = _main_mesh(fields)
                # the working directory, never the scan's folder (a scan store may be read-only or shared)
                target = out or Path.cwd() / (scan.stem + Path(name).suffix)
                target.write_bytes(_check_bytes(client.get(f"/jobs/{job['id']}/artifacts/{name}")))
                typer.echo(f"wrote {target}", err=True)
    typer.echo(json.dumps(job, indent=2))
    if job["status"] in ("failed", "cancelled"):
        raise typer.Exit(1)


def _check_bytes(response) -> bytes:
    if response.status_code >= 400:
        _check(response)
    return response.content


def _wait_batch(client, batch_id: str, poll: float) -> dict:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("batch", total=None)
        while True:
            batch = _check(client.get(f"/batches/{batch_id}"))
            done = sum(batch["counts"].get(state, 0) for state in TERMINAL)
            running = batch["counts"].get("running", 0)
            bar.update(task, total=batch["total"], completed=done, description=f"{running} running")
            if done >= batch["total"]:
                return batch
            time.sleep(poll)


def submit_batch(
    directory: Annotated[Path, typer.Argument(exists=True, file_okay=False)],
    server: Annotated[str, typer.Option()] = "http://127.0.0.1:8000",
    method: Annotated[str | None, typer.Option()] = None,
    formats: FormatOption = None,
    faces: FacesOption = None,
    lod: LodOption = False,
    pattern: Annotated[str, typer.Option(help="glob of the scans in DIRECTORY")] = "*.*",
    key: Annotated[str | None, typer.Option(envvar="C2R3D_API_KEY")] = None,
    wait: Annotated[bool, typer.Option(help="poll until every job ends (progress bar)")] = False,
    out: Annotated[
        Path | None, typer.Option(help="with --wait: download each job's mesh into this folder")
    ] = None,
) -> None:
    """Send every scan in DIRECTORY as one batch; print the batch (exit 1 if a job failed)."""
    scans = sorted(p for p in directory.glob(pattern) if p.is_file())
    if not scans:
        typer.echo(f"c2r3d: error: no files match {pattern} in {directory}", err=True)
        raise typer.Exit(2)
    fields = {"method": method} if method else {}
    fields.update(_export_fields(formats, faces, lod))
    handles = [open(p, "rb") for p in scans]  # noqa: SIM115  (closed below)
    try:
        with _client(server, key) as client:
            with _upload_bar(scans) as wrap:
                files = [("files", (p.name, wrap(fh))) for p, fh in zip(scans, handles)]
                batch = _check(client.post("/batches", files=files, data=fields))
            if wait:
                batch = _wait_batch(client, batch["id"], poll=0.5)
                if out is not None:
                    out.mkdir(parents=True, exist_ok=True)
                    name = _main_mesh(fields)
                    for job in batch["jobs"]:
                        if job["status"] == "succeeded":
                            target = out / (Path(job["input"]["filename"]).stem + Path(name).suffix)
                            target.write_bytes(
                                _check_bytes(client.get(f"/jobs/{job['id']}/artifacts/{name}"))
                            )
                            typer.echo(f"wrote {target}", err=True)
    finally:
        for fh in handles:
            fh.close()
    typer.echo(json.dumps(batch, indent=2))
    if wait and any(job["status"] in ("failed", "cancelled") for job in batch["jobs"]):
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add the service commands to the ``c2r3d`` Typer app."""
    app.command()(serve)
    app.command()(api)
    app.command()(worker)
    app.command()(submit)
    app.command("submit-batch")(submit_batch)
    app.add_typer(keys_app, name="keys")
    app.add_typer(db_app, name="db")
