"""The oracle guard of tests/oracles.py: a missing oracle skips, except in CI, where it fails."""

from pathlib import Path

import pytest

import oracles

ABSENT = "uascma_no_such_oracle"


def test_a_present_oracle_is_the_module():
    assert oracles.oracle("json", "a check").dumps([1]) == "[1]"


def test_a_missing_oracle_skips_with_the_reason(monkeypatch):
    monkeypatch.setattr(oracles, "REQUIRE", False)
    with pytest.raises(pytest.skip.Exception, match=f"{ABSENT} does not import.*the X check"):
        oracles.oracle(ABSENT, "the X check")


def test_a_missing_oracle_fails_when_required(monkeypatch):
    monkeypatch.setattr(oracles, "REQUIRE", True)
    with pytest.raises(pytest.fail.Exception, match="UASCMA_REQUIRE_ORACLES is set"):
        oracles.oracle(ABSENT, "the X check")


def test_ci_requires_the_oracles_before_the_readme_command():
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert "export UASCMA_REQUIRE_ORACLES=1" in ci
    assert ci.index("export UASCMA_REQUIRE_ORACLES=1") < ci.index("python3 -m venv .venv")
