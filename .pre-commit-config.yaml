# Mirrors `make lint` (the same tools from the locked .venv, so a commit is checked exactly as CI
# checks it): pre-commit install, after make setup.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: lint-imports
        name: import-linter contracts
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        always_run: true
      - id: mypy
        name: mypy (models, service, worker; pyproject.toml [tool.mypy])
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        always_run: true
      - id: licences
        name: no GPL/AGPL runtime dependency
        entry: .venv/bin/python scripts/check_licences.py
        language: system
        pass_filenames: false
        always_run: true
