"""Every typed config and record rejects bad YAML with its own clear error."""

import re

import pytest

from mgdrake.diffusion.config import DiffusionConfig, DiffusionError
from mgdrake.grasp.pregrasp import PreGrasp, PreGraspError
from mgdrake.lifting.controller_config import (
    ControllerConfigError,
    LiftControllerConfig,
)
from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
from mgdrake.lifting.policy import PolicyCheckpointError, PolicyConfig
from mgdrake.pipeline.run import LoadPipelineScenario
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


# One NaN or infinity per loader, where the program or the simulation would only meet it later.
NON_FINITE = {PolicyConfig: ("rate_hz: .nan", "rate_hz is nan"),
              LiftControllerConfig: ("rate_hz: .inf", "rate_hz is inf"),
              DiffusionConfig: ("train: {learning_rate: -.inf}", "train.learning_rate is -inf"),
              PreGrasp: ("palm_translation: [0, .nan, 0]", r"palm_translation\[1\] is nan"),
              TabletopScene: ("objects: [{name: cube, translation: [0, 0, .inf]}]",
                              r"objects\[0\].translation\[2\] is inf")}


@pytest.mark.parametrize("schema, error, message", LOADERS,
                         ids=lambda x: getattr(x, "__name__", ""))
def test_nan_or_infinity_is_refused_at_load(schema, error, message):
    text, place = NON_FINITE[schema]
    with pytest.raises(error, match=f"{message}: {place}: every number must be finite"):
        schema.from_yaml(text)


def test_a_pregrasp_file_with_nan_is_refused_at_load(pregrasp, tmp_path):
    path = tmp_path / "pregrasps.yaml"
    SavePreGrasps(path, [pregrasp])
    assert LoadPreGrasps(path)  # the saved file loads, and with one NaN it does not
    path.write_text(re.sub(r"q: \[[^,]+,", "q: [.nan,", path.read_text(), count=1))
    with pytest.raises(PreGraspError, match=r"pregrasps.yaml: invalid pre-grasp YAML: "
                                            r"pregrasps\[0\].q\[0\] is nan"):
        LoadPreGrasps(path)


def test_a_pipeline_scenario_with_an_infinity_is_refused_at_load():
    with pytest.raises(ScenarioError, match=r"lift.lift_height_m is inf: every number"):
        LoadPipelineScenario("Default", text="{lift: {lift_height_m: .inf}}")


def test_a_valid_config_round_trips():
    config = PolicyConfig(hidden_sizes=[8, 4])
    assert PolicyConfig.from_yaml(config.to_yaml()) == config


def test_a_missing_config_file_is_a_clear_error(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    assert ReadConfigFile(tmp_path / "config.yaml") == "seed: 1\n"
    with pytest.raises(ConfigFileError, match="missing.yaml: No such file or directory"):
        ReadConfigFile(tmp_path / "missing.yaml")
