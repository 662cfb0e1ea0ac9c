"""Config: validated on load, unknown keys and bad values named in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from deepnncar.config import load_config, resolve_track
from deepnncar.errors import UserError
from deepnncar.paths import configs_dir


def test_default_config_selects_the_simulated_hal() -> None:
    cfg = load_config()
    assert cfg.hal == "sim"
    assert cfg.actuation.steering_duty_range == (10.0, 20.0)
    assert cfg.lockstep.pipeline_time_ms["dw"] == 130.0


def test_every_shipped_config_loads() -> None:
    for path in configs_dir().glob("*.yaml"):
        load_config(path)


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("run:\n  sped_mps: 0.3\n", "key run.sped_mps: unknown key"),
        ("run:\n  speed_mps: fast\n", "key run.speed_mps"),
        ("run:\n  speed_mps: 3.0\n", "less than or equal to 1"),
        ("hal: moon\n", "key hal"),
        ("lane_detection:\n  blur_kernel: 4\n", "key lane_detection"),
        ("run: [1, 2\n", "not valid YAML"),
        ("- a\n- b\n", "top level must be a mapping"),
        ("car:\n  steering_duty_min: 10.5\n", "steering_duty_min is now actuation.steering_duty_range"),  # moved
    ],
)
def test_bad_config_is_one_line_naming_file_and_key(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(UserError) as err:
        load_config(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert needle in message


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no such file"):
        load_config(tmp_path / "nope.yaml")


def test_overrides_apply_over_the_file() -> None:
    cfg = load_config(overrides={"run.speed_mps": 0.45, "run.strategy": "fw"})
    assert cfg.run.speed_mps == 0.45 and cfg.run.strategy == "fw"
    with pytest.raises(UserError, match=r"key run\.speed_mps"):
        load_config(overrides={"run.speed_mps": -1})


def test_unknown_track_lists_the_known_ones() -> None:
    with pytest.raises(UserError, match="known tracks: track1, track1-kidney, track2, track3"):
        resolve_track("track9")


def _leaves(tree: object, prefix: str = "") -> dict[str, object]:
    if not isinstance(tree, dict):
        return {prefix: tree}
    return {k: v for key, sub in tree.items() for k, v in _leaves(sub, f"{prefix}.{key}" if prefix else key).items()}


def test_default_yaml_repeats_the_models_defaults_and_sets_nothing_else() -> None:
    """Defaults live once, in the config models: configs/default.yaml only documents them, so editing a value there
    without the model (or the model without the file) fails here, naming the key."""
    from deepnncar.config import Config

    shipped = _leaves(load_config(configs_dir() / "default.yaml").model_dump(mode="json"))
    models = _leaves(Config().model_dump(mode="json"))
    assert {k: (v, models.get(k)) for k, v in shipped.items() if models.get(k) != v} == {}


def test_every_shipped_yaml_parses_the_same_with_libyaml() -> None:
    """parse_yaml uses libyaml's safe loader where PyYAML has it (start-up, docs/results.md issue 13): on every config
    and track the project ships it gives what the pure-Python safe loader gives."""
    import yaml

    from deepnncar.config import parse_yaml
    from deepnncar.paths import configs_dir

    files = sorted(configs_dir().rglob("*.yaml"))
    assert len(files) >= 5
    for path in files:
        text = path.read_text()
        assert parse_yaml(text) == yaml.load(text, Loader=yaml.SafeLoader), path
