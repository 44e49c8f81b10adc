"""The HTTP API: the FastAPI app, its routes, dependencies, error mapping and request-body handling."""
