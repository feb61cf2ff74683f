"""Every typed config and record rejects bad YAML with its own clear error."""

import pytest

from mgdrake.diffusion.config import DiffusionConfig, DiffusionError
from mgdrake.grasp.pregrasp import PreGrasp, PreGraspError
from mgdrake.lifting.controller_config import (
    ControllerConfigError,
    LiftControllerConfig,
)
from mgdrake.lifting.policy import PolicyCheckpointError, PolicyConfig
from mgdrake.scene import ScenarioError, TabletopScene
from mgdrake.typed_yaml import ConfigFileError, ReadConfigFile

BAD = {"syntax": "hidden_sizes: [1, 2", "unknown field": "no_such_field: 1",
       "wrong type": "seed: [1, 2]", "not a mapping": "- 1\n- 2\n"}
LOADERS = [(PolicyConfig, PolicyCheckpointError, "invalid PolicyConfig YAML"),
           (LiftControllerConfig, ControllerConfigError, "invalid lifting-controller YAML"),
           (DiffusionConfig, DiffusionError, "invalid diffusion config YAML"),
           (PreGrasp, PreGraspError, "invalid pre-grasp YAML"),
           (TabletopScene, ScenarioError, "invalid scene YAML")]


@pytest.mark.parametrize("kind", sorted(BAD))
@pytest.mark.parametrize("schema, error, message", LOADERS,
                         ids=lambda x: getattr(x, "__name__", ""))
def test_bad_yaml_raises_the_modules_error(schema, error, message, kind):
    text = BAD[kind]
    if kind == "wrong type":
        text = {PolicyConfig: "hidden_sizes: abc", LiftControllerConfig: "rate_hz: [1]",
                DiffusionConfig: "seed: [1, 2]", PreGrasp: "X_WH: 3",
                TabletopScene: "objects: 3"}[schema]
    with pytest.raises(error, match=message):
        schema.from_yaml(text)


def test_a_valid_config_round_trips():
    config = PolicyConfig(hidden_sizes=[8, 4])
    assert PolicyConfig.from_yaml(config.to_yaml()) == config


def test_a_missing_config_file_is_a_clear_error(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    assert ReadConfigFile(tmp_path / "config.yaml") == "seed: 1\n"
    with pytest.raises(ConfigFileError, match="missing.yaml: No such file or directory"):
        ReadConfigFile(tmp_path / "missing.yaml")
