"""Shared fixtures: the reference model, random states inside the joint limits."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import uvms.model as um
from uvms.params import read_toml


@pytest.fixture(scope="session")
def model() -> um.Model:
    return um.load_model()


@pytest.fixture(scope="session", params=um.list_models())
def any_model(request: pytest.FixtureRequest) -> um.Model:
    """Each shipped model (the reference's 6 joints, the BlueROV2 + Alpha 5's 4)."""
    return um.load_model(request.param)


@pytest.fixture
def data(model: um.Model) -> um.Data:
    """Scratch buffers of the test's own (the model holds none)."""
    return model.create_data()


@pytest.fixture(scope="session")
def reference_raw() -> dict:
    return read_toml(um.reference_params_path())


def variant(raw: dict, edit) -> um.Model:
    """A model from a deep copy of ``raw`` changed by ``edit(raw)``."""
    new = copy.deepcopy(raw)
    edit(new)
    return um.Model.from_table(new, "variant")


def random_state(model: um.Model, rng: np.random.Generator, speed: float = 0.5):
    """Random pose and attitude, joints inside limits, velocities, torques and a current up to 1 m/s."""
    xi = np.empty(model.nq)
    xi[0:3] = rng.uniform(-5, 5, 3)
    Q = rng.normal(size=4)
    xi[3:7] = Q / np.linalg.norm(Q)
    xi[7:] = rng.uniform(model.q_min, model.q_max)
    zeta = rng.normal(scale=speed, size=model.nv)
    tau = rng.normal(scale=200.0, size=model.nv)
    vc = rng.normal(size=3)
    vc *= rng.uniform(0, 1.0) / max(np.linalg.norm(vc), 1e-12)
    return xi, zeta, tau, vc


def pytest_configure(config: pytest.Config) -> None:
    """Before the workers start (pytest-xdist): the closed loop's kernels compiled once, on both cores.

    Else every worker compiles the same kernels at once in its first test, each at half speed, and
    its loop processes' fork server finds none to load (``server/loop_preload.py``). Compiles as
    ``uvms serve`` does: this process steps the loop while a helper process compiles the
    plant's half; both write into the same cache. A no-op when it is warm.
    """
    if hasattr(config, "workerinput") or (getattr(config.option, "numprocesses", None) or 0) < 2:
        return
    from server.startup import loop_cached, warm_loop

    if not loop_cached():
        warm_loop(helper=True)


# The modules that start servers, browsers and process pools take minutes each: run first, so that
# the workers (pytest-xdist, a module each) end together instead of one waiting for the last of them.
_SLOW_FIRST = ("server/", "web/", "test_readme_examples.py", "scenario/", "workspace/")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        path = item.nodeid.split("::", 1)[0].removeprefix("tests/")
        return next((i for i, head in enumerate(_SLOW_FIRST) if path.startswith(head)), len(_SLOW_FIRST))

    items.sort(key=rank)  # stable: the collection order within each rank
