import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("check_licences", ROOT / "scripts" / "check_licences.py")
check_licences = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check_licences)


def test_gpl_and_agpl_are_copyleft_and_lgpl_is_not():
    assert check_licences.is_copyleft("GPL-3.0-or-later")
    assert check_licences.is_copyleft("GNU General Public License v3 (GPLv3)")
    assert check_licences.is_copyleft("AGPL-3.0-only")
    assert not check_licences.is_copyleft("LGPL-3.0-or-later")
    assert not check_licences.is_copyleft("GNU Library or Lesser General Public License (LGPL)")
    assert not check_licences.is_copyleft("MIT")


def test_no_runtime_dependency_is_under_the_gpl():
    closure = check_licences.runtime_closure()
    assert "fastapi" in closure and "torch" in closure
    assert "plyfile" not in closure  # GPL: test-only
    bad = {
        n: check_licences.licence_of(d)
        for n, d in closure.items()
        if check_licences.is_copyleft(check_licences.licence_of(d))
    }
    assert not bad
