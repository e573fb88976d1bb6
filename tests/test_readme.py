"""The README's two set-up commands (the tour's commands: tests/test_readme_tour.py)."""

from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text()


def test_readme_opens_with_the_two_commands():
    block = TEXT.split("## Two commands", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    lines = [ln for ln in block.splitlines() if ln and not ln.startswith("#")]
    assert lines[0].endswith(".venv/bin/uascma reproduce --quick --out reproduce")
    assert lines[1].endswith(".venv/bin/python -m pytest -q")
    ci = (README.parent / ".ci" / "run").read_text()
    assert lines[1] in ci  # CI runs exactly the README's test command
