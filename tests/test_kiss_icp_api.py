"""KISS-ICP's private bindings that graphslam/registration.py relies on, checked by name.

pyproject pins kiss-icp to the versions known to expose them (1.0 … 1.3); when
an upgrade renames or re-signs one of them, this test says which.
"""

import inspect

import pytest
from kiss_icp.pybind import kiss_icp_pybind

from common.types import Pose2
from graphslam import registration
from graphslam.registration import PointMap, Registrar, RegistrationConfig
from tests.synthetic import scan_at

#: class -> methods and keyword arguments registration.py uses
PRIVATE_API = {
    "_Vector3dVector": {},
    "_VoxelHashMap": {
        "__init__": ("voxel_size", "max_distance", "max_points_per_voxel"),
        "_empty": (),
        "_clear": (),
        "_add_points": (),
        "_update": (),
        "_point_cloud": (),
    },
    "_Registration": {
        "__init__": ("max_num_iterations", "convergence_criterion", "max_num_threads"),
        "_align_points_to_map": ("points", "voxel_map", "initial_guess", "max_correspondance_distance", "kernel"),
    },
}


def test_every_private_name_registration_uses_is_listed_here():
    source = inspect.getsource(registration)
    used = {name for name in PRIVATE_API if f"kiss_icp_pybind.{name}" in source}
    assert used == set(PRIVATE_API), f"registration.py uses kiss_icp_pybind names not checked here: {used ^ set(PRIVATE_API)}"


@pytest.mark.parametrize("cls", list(PRIVATE_API))
def test_private_kiss_icp_bindings_still_exist_with_the_same_keywords(cls):
    import kiss_icp

    version = getattr(kiss_icp, "__version__", "?")
    binding = getattr(kiss_icp_pybind, cls, None)
    if binding is None:
        pytest.fail(f"kiss-icp {version}: kiss_icp.pybind.kiss_icp_pybind.{cls} is gone; graphslam/registration.py needs it")
    for method, keywords in PRIVATE_API[cls].items():
        function = getattr(binding, method, None)
        if function is None:
            pytest.fail(f"kiss-icp {version}: {cls}.{method} is gone; graphslam/registration.py calls it")
        missing = [k for k in keywords if f"{k}:" not in (function.__doc__ or "")]
        if missing:
            pytest.fail(f"kiss-icp {version}: {cls}.{method} no longer takes {missing}; graphslam/registration.py passes them")


def test_the_private_bindings_register_a_planar_scan():
    """The bindings behave as registration.py expects: a known motion in a synthetic room is found again."""
    config = RegistrationConfig()
    start, end = Pose2(-1.0, 0.0, 0.1), Pose2(-0.8, 0.1, 0.2)
    target = PointMap(config, radius=60.0)
    target.add(start.transform_points(scan_at(start, 0.0).points()))
    assert not target.empty() and len(target.points()) > 20
    registrar = Registrar(config)
    result = registrar.align(registrar.prepare(scan_at(end, 1.0).points()), target, end.compose(Pose2(0.06, -0.05, 0.04)))
    assert result.pose.distance(end) < 0.01 and abs(result.pose.theta - end.theta) < 0.01
