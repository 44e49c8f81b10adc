"""The API's routers, one module per resource (jobs, batches, uploads, artifacts, health, UI)."""
