"""The perturbation protocol's command-line options (shared by evaluate.py and replay.py)."""

import argparse

import pytest

from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.lifting.perturbation_arguments import (
    AddPerturbationArguments,
    PerturbationFromArguments,
)


def _Parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    AddPerturbationArguments(parser)
    return parser.parse_args(argv)


def test_given_ranges_replace_the_configs_and_the_rest_stay():
    base = PerturbationConfig()
    config = PerturbationFromArguments(_Parse(["--pose-noise-mm", "3", "--friction", "0.5,0.9"]),
                                       base)
    assert config.position_noise_m == pytest.approx(0.003)
    assert config.friction_range == [0.5, 0.9]
    assert config.mass_scale_range == base.mass_scale_range
    assert PerturbationFromArguments(_Parse([]), base) == base


@pytest.mark.parametrize("bad", ["0.9,0.5", "1", "low,high"])
def test_a_malformed_range_is_a_usage_error(bad, capsys):
    with pytest.raises(SystemExit) as exit_:
        _Parse(["--mass-scale", bad])
    assert exit_.value.code == 2
    assert "expected LOW,HIGH" in capsys.readouterr().err
