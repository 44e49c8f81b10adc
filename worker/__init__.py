"""The job store, the Celery tasks and the worker process that runs reconstructions."""
