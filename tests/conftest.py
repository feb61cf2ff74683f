"""Shared fixtures: plants built from the package's model files."""

import pytest
from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig

from mgdrake.station import AddRobot


@pytest.fixture(scope="session")
def floating_diagram():
    """(diagram, plant): a finalized SAP plant and its SceneGraph with the table and the
    floating hand."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=0.01, discrete_contact_approximation="sap", contact_model="point"), builder)
    AddRobot(plant, hand="floating")
    plant.Finalize()
    return builder.Build(), plant
