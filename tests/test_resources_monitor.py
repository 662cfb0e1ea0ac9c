"""Monitoring samples and their JSON-lines log."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deepnncar.errors import UserError
from deepnncar.resources.monitor import ResourceSample, SampleLog, read_cpu_percent, read_samples, write_samples

SAMPLES = [
    ResourceSample(t_s=0.0, cpu_percent=12.5, temperature_c=47.2, offloaded=False),
    ResourceSample(t_s=30.0, cpu_percent=95.0, temperature_c=62.0, offloaded=False),
    ResourceSample(t_s=60.0, cpu_percent=60.0, temperature_c=70.5, offloaded=True),
]


def test_round_trip_with_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "logs" / "rm.jsonl"
    with SampleLog(path) as log:
        for s in SAMPLES[:2]:
            log.append(s)
    with SampleLog(path) as log:  # appends, does not truncate
        log.append(SAMPLES[2])
    assert read_samples(path) == SAMPLES
    with path.open("a", encoding="utf-8") as f:
        f.write('{"t_s": 90.0, "cpu_perc')  # crash mid-write
    assert read_samples(path) == SAMPLES


def test_write_samples_is_readable(tmp_path: Path) -> None:
    path = tmp_path / "sim.jsonl"
    write_samples(path, SAMPLES)
    assert read_samples(path) == SAMPLES
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("not json", "not valid JSON"),
        ('{"t_s": 1, "cpu_percent": 1, "temperature_c": 50}', "missing offloaded"),
        ('{"t_s": 1, "cpu_percent": 101, "temperature_c": 50, "offloaded": false}', "outside 0-100"),
        ('{"t_s": 1, "cpu_percent": 1, "temperature_c": "hot", "offloaded": false}', "finite number"),
        ('{"t_s": 1, "cpu_percent": 1, "temperature_c": 50, "offloaded": 1}', "true or false"),
        ('{"t_s": 1, "cpu_percent": 1, "temperature_c": 50, "offloaded": false, "x": 2}', "unknown keys x"),
        ("[1, 2]", "JSON object"),
    ],
)
def test_bad_line_in_the_middle_names_file_and_line(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "bad.jsonl"
    good = json.dumps(SAMPLES[0].to_dict())
    path.write_text(f"{good}\n{line}\n{good}\n", encoding="utf-8")
    with pytest.raises(UserError) as e:
        read_samples(path)
    assert e.value.where == f"{path}:2"
    assert problem in e.value.problem


def test_missing_file_is_a_user_error(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="cannot read"):
        read_samples(tmp_path / "nope.jsonl")


def test_nan_is_not_written(tmp_path: Path) -> None:
    with SampleLog(tmp_path / "x.jsonl") as log, pytest.raises(ValueError):
        log.append(ResourceSample(t_s=0.0, cpu_percent=float("nan"), temperature_c=50.0, offloaded=False))


def test_read_cpu_percent_is_a_percentage() -> None:
    read_cpu_percent()
    value = read_cpu_percent()
    assert 0.0 <= value <= 100.0
