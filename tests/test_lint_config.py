"""The pre-commit hooks run what `make lint` runs, so a commit is checked as CI checks it."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _make_lint_commands() -> list[str]:
    text = (ROOT / "Makefile").read_text()
    body = re.search(r"^lint:.*\n((?:\t.*\n)+)", text, re.MULTILINE).group(1)
    return [line.strip().replace("$(BIN)/", ".venv/bin/") for line in body.splitlines()]


def test_every_make_lint_command_is_a_pre_commit_hook_and_nothing_else():
    config = yaml.safe_load((ROOT / ".pre-commit-config.yaml").read_text())
    hooks = [hook for repo in config["repos"] for hook in repo["hooks"]]
    entries = sorted(
        hook["entry"] + ("" if hook.get("pass_filenames", True) is False else " .") for hook in hooks
    )
    assert entries == sorted(_make_lint_commands())
