"""``uascma fly``: JSON summary, outputs, and exit code 2 on bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from uascma.cli import main
from uascma.hifi.config import default_config_path

KEYS = {"exit_status", "flight_time_s", "distance_m", "energy_wh", "min_voltage_v",
        "max_tracking_error_m", "final_soc", "wall_s", "realtime_factor",
        "spall_time_s", "jam_time_s", "jam_detected_s", "detected_rotor"}  # faults layer


def test_fly_json(capsys):
    assert main(["fly", "--battery", "G", "--seed", "1", "--wind-speed", "0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == KEYS
    assert doc["exit_status"] == "completed"
    assert doc["max_tracking_error_m"] < 1.0


def test_fly_out_writes_histories_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["fly", "--battery", "M", "--seed", "0", "--out", str(out)]) == 0
    for name in ("flight.json", "log.csv", "seconds.csv", "path_3d.png", "map_top.png",
                 "timeseries.png", "faults.png"):
        assert (out / name).stat().st_size > 0, name
    header = (out / "seconds.csv").read_text().splitlines()[0]
    assert "t_eod_s" in header and "t_remaining_s" in header
    assert "completed" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--battery", "X"], "battery health"),
        (["--wind-speed", "-1"], "--wind-speed: -1 is outside [0, 60]"),
    ],
)
def test_fly_bad_input_exit_2(args, needle, capsys):
    assert main(["fly", "--seed", "0", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_fly_start_inside_building_exit_2(tmp_path, capsys):
    text = default_config_path().read_text().replace(
        "start_lon_deg = -74.00209\nstart_lat_deg = 40.741562",
        "start_lon_deg = -73.98566\nstart_lat_deg = 40.74844")
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["fly", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "route.start" in err and "Empire State Building" in err


def test_docs_python_example_runs(capsys):
    """The Python example of docs/hifi.md runs as written."""
    doc = (Path(__file__).parents[2] / "docs" / "hifi.md").read_text()
    code = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    exec(compile(code, "docs/hifi.md", "exec"), {})
    out = capsys.readouterr().out
    assert "ExitStatus" in out and "plan switched to emergency" in out
