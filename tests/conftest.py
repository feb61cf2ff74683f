"""Shared fixtures: plants built from the package's model files, and a fixture pre-grasp."""

import runpy
from pathlib import Path
from types import SimpleNamespace

import pytest
from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.robot import AddRobot
# Hooks: a test whose cameras cannot render (no EGL) is skipped with the reason, or fails in CI.
from system_requirements import pytest_runtest_call, pytest_runtest_setup  # noqa: F401

PREGRASPS_SMALL = Path(__file__).parent / "data" / "pregrasps_small.yaml"
REPO_ROOT = Path(__file__).resolve().parents[1]


def LoadScript(folder: str, name: str) -> SimpleNamespace:
    """The functions of ``{folder}/{name}.py``: apps and benchmarks are scripts, not a
    package, so they are run from their path (no sys.path change)."""
    return SimpleNamespace(**runpy.run_path(str(REPO_ROOT / folder / f"{name}.py"),
                                            run_name=name))


def LoadApp(name: str) -> SimpleNamespace:
    """The functions of ``apps/{name}.py``."""
    return LoadScript("apps", name)


def LoadBenchmark(name: str) -> SimpleNamespace:
    """The functions of ``benchmarks/{name}.py``."""
    return LoadScript("benchmarks", name)
CUBE_AND_CYLINDER = 4  # its index in PREGRASPS_SMALL


@pytest.fixture(scope="module")
def ray_cluster():
    """A 2-CPU Ray instance on 127.0.0.1 for one test module (this process is its driver);
    its GCS address, for other drivers. The module's tests are skipped without ray."""
    pytest.importorskip("ray", reason="ray is not installed (pip install 'mgdrake[ray]')")
    from mgdrake.executor import LOCAL_RAY
    from mgdrake.ray_executor import ImportRay
    ray = ImportRay(LOCAL_RAY)
    context = ray.init(num_cpus=2, include_dashboard=False)
    try:
        assert ray.util.get_node_ip_address() == "127.0.0.1"  # nothing listens outside
        yield context.address_info["gcs_address"]
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def pregrasp():
    """The cube + cylinder pre-grasp of ``tests/data/pregrasps_small.yaml``, which the
    model-based controller lifts."""
    return LoadPreGrasps(PREGRASPS_SMALL)[CUBE_AND_CYLINDER]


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
