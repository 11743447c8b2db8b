import os
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "specs"

settings.register_profile("ci", max_examples=60, deadline=None)
settings.register_profile("dev", max_examples=40, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def vehicle_problem():
    from dqverify.io.spec import load_spec
    return load_spec(SPECS / "vehicle_reach_avoid.toml")


@pytest.fixture(scope="session")
def dcdc_problem():
    from dqverify.io.spec import load_spec
    return load_spec(SPECS / "dcdc_safety.toml")


@pytest.fixture(scope="session")
def vehicle_solution(vehicle_problem):
    from dqverify.pipeline import solve
    return solve(vehicle_problem)


@pytest.fixture(scope="session")
def dcdc_solution(dcdc_problem):
    from dqverify.pipeline import solve
    return solve(dcdc_problem)
