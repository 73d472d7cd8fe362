"""The parameter files are read with libyaml's safe loader (``paramspec.YAML_LOADER``, 20x faster: every graph
worker reads three of them) and mean exactly what PyYAML's pure-Python safe loader reads from them."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fishuav_dynamics.core.paramspec import YAML_LOADER, ConfigError, read_ros_params_yaml

ROOT = Path(__file__).resolve().parents[1]
PARAMETER_FILES = sorted((ROOT / "config").rglob("*.yaml"))


def test_libyaml_is_what_reads_them_here():
    assert YAML_LOADER is yaml.CSafeLoader  # the wheel ships libyaml; the fallback is only for builds without it


@pytest.mark.parametrize("path", PARAMETER_FILES, ids=lambda p: p.name)
def test_each_parameter_file_means_the_same_to_both_loaders(path: Path):
    text = path.read_text()
    assert repr(yaml.load(text, Loader=YAML_LOADER)) == repr(yaml.load(text, Loader=yaml.SafeLoader))  # noqa: S506


def test_the_safe_loader_stays_safe_and_a_broken_file_names_itself(tmp_path: Path):
    hostile = tmp_path / "hostile.yaml"
    hostile.write_text("/**:\n  ros__parameters:\n    x: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match="hostile.yaml is not valid YAML"):
        read_ros_params_yaml(hostile)
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**:\n  ros__parameters:\n    swarm: {n: 3\n")
    with pytest.raises(ConfigError, match="broken.yaml is not valid YAML"):
        read_ros_params_yaml(broken)
