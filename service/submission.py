"""Glue between a parsed request and ``worker.submit``: turn form fields and staged files into
``JobRequest``s (validated by the schemas), then call the one submit function.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from models.errors import InvalidInput
from service.schemas import BatchCreate, EstimateInput, EstimatePublic, JobRestart, ReconstructCreate
from service.uploads import ParsedForm
from worker import jobs, submit
from worker.artifacts import ArtifactStore
from worker.settings import Settings
from worker.uploads import staged_from_upload

LIST_FIELDS = frozenset({"outputs"})


def options_from_fields(fields: dict[str, list[str]]) -> ReconstructCreate:
    """Form fields -> validated options (a repeated field is a list only where the schema takes one)."""
    values: dict = {}
    for name, items in fields.items():
        values[name] = items if name in LIST_FIELDS else items[-1]
    return ReconstructCreate.model_validate(values)


def _single_file(form: ParsedForm, name: str, required: bool) -> submit.StagedFile | None:
    files = form.files.get(name, [])
    if len(files) > 1:
        raise InvalidInput(
            f"send one {name!r} file per job (use POST /batches for many)", code="too_many_files"
        )
    if required and not files:
        raise InvalidInput(
            f"the multipart body needs a {name!r} file part (or an upload_id field)", code="missing_file"
        )
    return files[0] if files else None


def _one_scan(
    form: ParsedForm, session: Session, tenant: str
) -> tuple[ReconstructCreate, submit.StagedFile, submit.StagedFile | None]:
    """The form's options, its scan (a ``file`` part, or the committed upload it names) and its
    optional ``reference`` mesh: what ``/reconstruct`` and ``/estimate`` both take.
    """
    options = options_from_fields(form.fields)
    if options.upload_id:
        scan = staged_from_upload(jobs.get_upload(session, tenant, options.upload_id))
    else:
        required = _single_file(form, "file", required=True)
        assert required is not None  # required=True raises instead of answering None
        scan = required
    return options, scan, _single_file(form, "reference", required=False)


def job_from_form(
    form: ParsedForm,
    *,
    session: Session,
    store: ArtifactStore,
    send: submit.TaskSender,
    settings: Settings,
    tenant: str,
    idempotency_key: str | None,
) -> jobs.Job:
    """``POST /reconstruct``: the form's options and scan (or committed upload) -> one queued job;
    typed errors for bad options, files or an estimate over the limits.
    """
    options, scan, reference = _one_scan(form, session, tenant)
    job, _created = submit.submit_job(
        session,
        store,
        send,
        settings,
        tenant=tenant,
        request=options.to_request(),
        scan=scan,
        reference=reference,
        idempotency_key=idempotency_key,
    )
    return job


def estimate_from_form(
    form: ParsedForm, *, session: Session, store: ArtifactStore, settings: Settings, tenant: str
) -> EstimatePublic:
    """Every check of ``job_from_form`` and the pre-flight estimate, with nothing stored or sent."""
    options, scan, reference = _one_scan(form, session, tenant)
    request = options.to_request()
    prepared = submit.prepare(request, scan, reference, store, settings)
    return EstimatePublic(
        method=request.method,
        input=EstimateInput(
            filename=scan.filename,
            bytes=scan.size,
            format=prepared.info.format,
            points=prepared.info.points,
            parsed=prepared.info.parsed,
        ),
        estimate=prepared.estimate.as_dict(),
        limits={"memory_bytes": settings.worker_memory_bytes, "seconds": settings.task_time_limit},
    )


def batch_from_form(
    form: ParsedForm,
    *,
    session: Session,
    store: ArtifactStore,
    send: submit.TaskSender,
    settings: Settings,
    tenant: str,
    idempotency_key: str | None,
) -> jobs.Batch:
    """Multipart batch: every ``files`` (or ``file``) part is one job with the shared options."""
    fields = {k: v for k, v in form.fields.items() if k != "batch_metadata"}
    options = options_from_fields(fields)
    scans = form.files.get("files", []) + form.files.get("file", [])
    meta = ReconstructCreate.model_validate(
        {"metadata": (form.fields.get("batch_metadata") or [""])[-1]}
    ).metadata
    request = options.to_request()
    batch, _ = submit.submit_batch(
        session,
        store,
        send,
        settings,
        tenant=tenant,
        items=[(request, scan) for scan in scans],
        meta=meta,
        idempotency_key=idempotency_key,
    )
    return batch


def batch_from_manifest(
    body: BatchCreate,
    *,
    session: Session,
    store: ArtifactStore,
    send: submit.TaskSender,
    settings: Settings,
    tenant: str,
    idempotency_key: str | None,
) -> jobs.Batch:
    """JSON manifest batch: each item names a committed resumable upload and its own options."""
    items = [
        (item.to_request(), staged_from_upload(jobs.get_upload(session, tenant, item.upload_id)))
        for item in body.items
    ]
    batch, _ = submit.submit_batch(
        session,
        store,
        send,
        settings,
        tenant=tenant,
        items=items,
        meta=body.metadata,
        idempotency_key=idempotency_key,
    )
    return batch


def restart_from_body(
    job_id: str,
    body: JobRestart | None,
    *,
    session: Session,
    store: ArtifactStore,
    settings: Settings,
    tenant: str,
) -> jobs.Job:
    """``POST /jobs/{id}/restart``: the job's stored options with the body's changes, validated as
    a new ``/reconstruct`` would be (``ReconstructCreate``: types, bounds, scene conflicts such as
    crop with crop_box; then method, outputs and the pre-flight estimate), then re-queued.
    """
    job = jobs.get_job(session, tenant, job_id)
    changes = body.options() if body else {}
    stored = {k: v for k, v in job.options.items() if k in ReconstructCreate.model_fields}
    values = {**stored, "method": job.method, **changes}
    for name, value in changes.items():
        if value is None:  # back to /reconstruct's default
            values.pop(name)
    request = ReconstructCreate.model_validate(values).to_request()
    submit.check_restart(job, request, store, settings)
    return jobs.restart_job(session, tenant, job.id, request.options, replace=True, method=request.method)


def incoming_dir(settings: Settings):
    """Where request bodies are spooled before they become a job's input."""
    return settings.data_dir.resolve() / "incoming"
