#!/usr/bin/env python3
"""Write the published JSON Schemas of metrics.json into docs/schemas/ (the API serves the same ones:
``GET /schemas/metrics.json`` for a job's artifact, ``GET /schemas/pipeline-metrics.json`` for the
CLI's ``--metrics`` file); a test checks that the two agree.
"""

import json
from pathlib import Path

from service.schemas import JobMetricsDocument, MetricsDocument

DOCS = Path(__file__).resolve().parent.parent / "docs" / "schemas"

if __name__ == "__main__":
    DOCS.mkdir(parents=True, exist_ok=True)
    for name, model in (("job-metrics", JobMetricsDocument), ("metrics", MetricsDocument)):
        path = DOCS / f"{name}.schema.json"
        path.write_text(json.dumps(model.model_json_schema(by_alias=True), indent=2) + "\n")
        print(f"wrote {path}")
